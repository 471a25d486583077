"""Scene code shared by the arm and the base inspections: the meshcat / matplotlib imports with
their hint, the static page (:class:`StaticWindow`), colours, meshes, camera and legend HTML.

:mod:`manipcal.viz.arm` (arms, the ``inspect`` CLI) and :mod:`manipcal.viz.base` (bases) both
build on it; neither imports the other's internals.
"""
from __future__ import annotations

import base64
import html as _html
from pathlib import Path

import numpy as np

from ..errors import MissingDependency

__all__ = ["VIEWER_HINT", "ViewerMissing", "StaticWindow", "static_visualizer", "colours_from_values", "viridis",
           "nice_magnification", "balls_mesh", "tubes_mesh", "ribbon_mesh", "merge_meshes", "floor_grid",
           "set_mesh", "set_camera", "legend_html", "swatch", "import_meshcat", "import_pyplot",
           "MEASURED_RGB", "NOMINAL_RGB", "CALIBRATED_RGB"]

#: One line telling what to install when the viewer cannot be imported.
VIEWER_HINT = "the 3-D viewer needs meshcat and Pinocchio's visualiser: pip install meshcat"

#: The error colour scale, matplotlib's viridis: perceptually ordered, readable in grey, and free
#: of the robot's orange (the browser test counts orange pixels).
COLOURMAP = "viridis"
#: Stops of the legend's CSS gradient (0, 1/8, ..., 1 of the scale).
_CSS_STOPS = 9


def viridis(t) -> np.ndarray:
    """RGB in 0..1 of matplotlib's viridis at ``t`` in 0..1 (clipped), shape (N,) -> (N, 3)."""
    import matplotlib   # imported here: the scene does not otherwise need it

    t = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), 0.0, 1.0)
    return np.asarray(matplotlib.colormaps[COLOURMAP](t))[:, :3]

#: Colours of the point sets [RGB 0..1].
MEASURED_RGB = (0.08, 0.08, 0.08)
NOMINAL_RGB = (0.86, 0.08, 0.35)
CALIBRATED_RGB = (0.10, 0.55, 0.95)


class ViewerMissing(MissingDependency):
    """meshcat (or Pinocchio's meshcat visualiser, or matplotlib for plots) is not installed."""


def import_meshcat():
    try:
        import meshcat  # noqa: F401
        import meshcat.geometry  # noqa: F401
        import meshcat.animation  # noqa: F401
        import meshcat.transformations  # noqa: F401
    except ImportError as exc:
        raise ViewerMissing(f"{VIEWER_HINT} ({exc})") from None
    return meshcat


def import_pyplot():
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise ViewerMissing(f"the plots need matplotlib: pip install matplotlib ({exc})") from None
    return plt


# --------------------------------------------------------------------------- static page

class StaticWindow:
    """A meshcat ``ViewerWindow`` without a server: records the scene for a static page.

    ``meshcat.Visualizer(window=StaticWindow())`` accepts every drawing command; the scene tree
    is kept exactly as meshcat 0.3.2's zmq server keeps it (``set_object`` replaces an object and
    clears its properties, ``delete`` removes a subtree), and :meth:`html` writes the page the
    server's ``get_scene`` would write, with the commands decoded synchronously (in order) rather
    than through ``fetch`` and an optional overlay (legend) above the canvas.
    """

    def __init__(self):
        import_meshcat()
        from meshcat.servers.tree import SceneTree

        self._new_tree = SceneTree
        self.tree = SceneTree()
        self.web_url = None
        self.zmq_url = None
        self.server_proc = None

    def send(self, command) -> None:
        import umsgpack
        from meshcat.servers.tree import find_node

        data = command.lower()
        cmd = data["type"]
        path = [p for p in data["path"].split("/") if p]
        blob = umsgpack.packb(data)
        node = find_node(self.tree, path)
        if cmd == "set_transform":
            node.transform = blob
        elif cmd == "set_object":
            node.object = blob
            node.properties = []
        elif cmd == "set_property":
            node.properties.append(blob)
        elif cmd == "set_animation":
            node.animation = blob
        elif cmd == "delete":
            if path:
                parent = find_node(self.tree, path[:-1])
                parent.pop(path[-1], None)
            else:
                self.tree = self._new_tree()
        else:
            raise ValueError(f"StaticWindow: unsupported meshcat command {cmd!r}")

    def get_scene(self) -> str:
        """The static page (meshcat's ``Visualizer.static_html`` calls this)."""
        return self.html()

    def get_image(self):  # pragma: no cover - needs a browser connected to a server
        raise RuntimeError("a static scene has no browser attached; open the page to see it")

    def close(self) -> None:
        pass

    def _blobs(self):
        from meshcat.servers.tree import walk

        for node in walk(self.tree):
            if node.object is not None:
                yield node.object
            yield from node.properties
            if node.transform is not None:
                yield node.transform
            if node.animation is not None:
                yield node.animation

    def html(self, overlay: str = "", title: str = "manipcal inspect") -> str:
        """The self-contained page: meshcat's viewer script, the scene, ``overlay`` (HTML)."""
        import meshcat

        js = (Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js").read_text(encoding="utf-8")
        cmds = "\n".join(f'run("{base64.b64encode(b).decode("ascii")}");' for b in self._blobs())
        return f"""<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>{_html.escape(title)}</title>
<style>
body {{ margin: 0; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
#manipcal-overlay {{ position: absolute; left: 10px; top: 10px; z-index: 10; max-width: 330px;
  background: rgba(255, 255, 255, 0.88); border-radius: 6px; padding: 8px 10px;
  font: 13px/1.35 sans-serif; color: #111; }}
#manipcal-overlay h1 {{ font-size: 15px; margin: 0 0 4px 0; }}
#manipcal-overlay .sw {{ display: inline-block; width: 12px; height: 12px; margin-right: 6px;
  vertical-align: -1px; border: 1px solid #555; }}
#manipcal-overlay .bar {{ height: 14px; border: 1px solid #555; margin-top: 3px; }}
#manipcal-overlay .ticks {{ display: flex; justify-content: space-between; font-size: 12px; }}
#manipcal-overlay .small {{ font-size: 11.5px; color: #333; }}
</style></head>
<body>
<div id="meshcat-pane"></div>
{overlay}
<script>
{js}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
function run(b64) {{
  var s = atob(b64), a = new Uint8Array(s.length);
  for (var i = 0; i < s.length; i++) a[i] = s.charCodeAt(i);
  viewer.handle_command_bytearray(a);
}}
{cmds}
</script>
</body>
</html>
"""


def static_visualizer():
    """A ``meshcat.Visualizer`` drawing into a :class:`StaticWindow` (no server, no process).

    Returns
    -------
    vis : meshcat.Visualizer
    window : StaticWindow
        ``window.html(overlay)`` gives the page.
    """
    meshcat = import_meshcat()
    window = StaticWindow()
    return meshcat.Visualizer(window=window), window


# --------------------------------------------------------------------------- geometry helpers

def colours_from_values(values, vmax: float) -> np.ndarray:
    """Viridis colours of ``values`` on the scale 0..``vmax`` (clipped).

    Parameters
    ----------
    values : ndarray, shape (N,)
    vmax : float
        Value drawn in the top colour (yellow); must be positive.

    Returns
    -------
    ndarray, shape (N, 3), RGB in 0..1
    """
    return viridis(np.asarray(values, dtype=float) / float(vmax))


def _css_gradient() -> str:
    stops = ", ".join(f"rgb({int(r * 255)},{int(g * 255)},{int(b * 255)}) {100 * k / (_CSS_STOPS - 1):.1f}%"
                      for k, (r, g, b) in enumerate(viridis(np.linspace(0.0, 1.0, _CSS_STOPS))))
    return f"linear-gradient(to right, {stops})"


def _css_rgb(rgb) -> str:
    return "rgb(" + ",".join(str(int(255 * c)) for c in rgb) + ")"


def nice_magnification(lengths, target: float) -> float:
    """A round factor (1, 2, 5 x 10^k) that draws the 95th percentile of ``lengths`` about ``target`` long.

    Parameters
    ----------
    lengths : ndarray, shape (N,) [m]
    target : float [m]

    Returns
    -------
    float
        1.0 when every length is zero.
    """
    p95 = float(np.percentile(np.asarray(lengths, dtype=float), 95)) if len(lengths) else 0.0
    if not p95 > 0:
        return 1.0
    raw = target / p95
    k = np.floor(np.log10(raw))
    for m in (5.0, 2.0, 1.0):
        if m * 10 ** k <= raw:
            return float(m * 10 ** k)
    return float(10 ** k)  # pragma: no cover - m = 1 always fits


_ICO_T = (1 + 5 ** 0.5) / 2
_ICO_V = np.array([[-1, _ICO_T, 0], [1, _ICO_T, 0], [-1, -_ICO_T, 0], [1, -_ICO_T, 0],
                   [0, -1, _ICO_T], [0, 1, _ICO_T], [0, -1, -_ICO_T], [0, 1, -_ICO_T],
                   [_ICO_T, 0, -1], [_ICO_T, 0, 1], [-_ICO_T, 0, -1], [-_ICO_T, 0, 1]]) / np.hypot(1, _ICO_T)
_ICO_F = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
                   [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
                   [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]])


def balls_mesh(centres, radius: float, colours):
    """One triangle mesh of small icosahedra (cheaper than one sphere object per point).

    Parameters
    ----------
    centres : ndarray, shape (N, 3) [m]
    radius : float [m]
    colours : ndarray, shape (N, 3) or (3,), RGB 0..1

    Returns
    -------
    vertices : ndarray, shape (12 N, 3); faces : ndarray, shape (20 N, 3); vertex_colours : (12 N, 3)
    """
    c = np.asarray(centres, dtype=float).reshape(-1, 3)
    col = np.broadcast_to(np.asarray(colours, dtype=float), (len(c), 3))
    v = (c[:, None, :] + radius * _ICO_V[None]).reshape(-1, 3)
    f = (_ICO_F[None] + 12 * np.arange(len(c))[:, None, None]).reshape(-1, 3)
    return v, f, np.repeat(col, 12, axis=0)


def tubes_mesh(starts, ends, radius: float, colours):
    """Thin triangular prisms from ``starts`` to ``ends`` (lines wider than WebGL's 1 px).

    Parameters
    ----------
    starts, ends : ndarray, shape (N, 3) [m]
    radius : float [m]
    colours : ndarray, shape (N, 3) or (3,), RGB 0..1

    Returns
    -------
    vertices : ndarray, shape (6 N, 3); faces : ndarray, shape (8 N, 3); vertex_colours : (6 N, 3)
    """
    a = np.asarray(starts, dtype=float).reshape(-1, 3)
    b = np.asarray(ends, dtype=float).reshape(-1, 3)
    col = np.broadcast_to(np.asarray(colours, dtype=float), (len(a), 3))
    d = b - a
    length = np.linalg.norm(d, axis=1, keepdims=True)
    u = np.where(length > 0, d / np.where(length > 0, length, 1.0), [[0.0, 0.0, 1.0]])
    helper = np.where(np.abs(u[:, [2]]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    e1 = np.cross(u, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(u, e1)
    ang = 2 * np.pi * np.arange(3) / 3
    ring = radius * (np.cos(ang)[None, :, None] * e1[:, None] + np.sin(ang)[None, :, None] * e2[:, None])
    v = np.concatenate([a[:, None] + ring, b[:, None] + ring], axis=1).reshape(-1, 3)   # (N*6, 3)
    one = np.array([[0, 1, 4], [0, 4, 3], [1, 2, 5], [1, 5, 4], [2, 0, 3], [2, 3, 5], [0, 2, 1], [3, 4, 5]])
    f = (one[None] + 6 * np.arange(len(a))[:, None, None]).reshape(-1, 3)
    return v, f, np.repeat(col, 6, axis=0)


def ribbon_mesh(xy, width: float, z: float, colour):
    """A flat strip of ``width`` along a planar path at height ``z`` (a path wider than 1 px).

    Parameters
    ----------
    xy : ndarray, shape (T, 2) [m]
    width : float [m]
    z : float [m]
    colour : sequence of 3 floats, RGB 0..1

    Returns
    -------
    vertices : ndarray, shape (2 T, 3); faces : ndarray, shape (2 (T - 1), 3); vertex_colours
    """
    p = np.asarray(xy, dtype=float)
    d = np.gradient(p, axis=0) if len(p) > 1 else np.array([[1.0, 0.0]])
    n = np.stack([-d[:, 1], d[:, 0]], axis=1)
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.where(norm > 0, n / np.where(norm > 0, norm, 1.0), [[0.0, 1.0]])
    left, right = p + 0.5 * width * n, p - 0.5 * width * n
    v = np.empty((2 * len(p), 3))
    v[0::2, :2], v[1::2, :2], v[:, 2] = left, right, z
    k = 2 * np.arange(len(p) - 1)
    f = np.concatenate([np.stack([k, k + 1, k + 2], 1), np.stack([k + 1, k + 3, k + 2], 1)])
    return v, f, np.tile(np.asarray(colour, dtype=float), (len(v), 1))


def merge_meshes(meshes):
    """One ``(vertices, faces, vertex_colours)`` mesh from several (face indices shifted)."""
    meshes = list(meshes)
    offsets = np.cumsum([0] + [len(m[0]) for m in meshes[:-1]])
    return (np.concatenate([m[0] for m in meshes]), np.concatenate([m[1] + o for m, o in zip(meshes, offsets)]),
            np.concatenate([m[2] for m in meshes]))


def floor_grid(vis, lo, hi, step: float, width: float = 0.002) -> None:
    """A floor grid of ``step`` [m] over the rectangle ``lo``..``hi`` (x, y) at z = 0, in place of
    meshcat's 20 m grid (1 px lines, which headless renderers drop near the camera)."""
    lo = np.floor(np.asarray(lo, dtype=float) / step) * step
    hi = np.ceil(np.asarray(hi, dtype=float) / step) * step
    grey = (0.62, 0.64, 0.7)
    lines = [ribbon_mesh(np.array([[gx, lo[1]], [gx, hi[1]]]), width, 0.0, grey)
             for gx in np.arange(lo[0], hi[0] + 1e-9, step)]
    lines += [ribbon_mesh(np.array([[lo[0], gy], [hi[0], gy]]), width, 0.0, grey)
              for gy in np.arange(lo[1], hi[1] + 1e-9, step)]
    set_mesh(vis["floor_grid"], merge_meshes(lines))
    vis["/Grid"].set_property("visible", False)


def set_mesh(node, mesh, opacity: float = 1.0) -> None:
    """Put a ``(vertices, faces, vertex_colours)`` mesh at a meshcat node, unlit (true colours)."""
    import meshcat.geometry as mg

    v, f, c = mesh
    if len(f) == 0:
        node.delete()
        return
    material = mg.MeshBasicMaterial(vertexColors=True, opacity=opacity)
    node.set_object(mg.TriangularMeshGeometry(v, f, color=c), material)


def set_camera(vis, position, target=(0.0, 0.0, 0.0)) -> None:
    """Point meshcat's default camera from ``position`` at ``target`` (world frame, z up) [m].

    meshcat 0.3.2 orbits about the origin of the scene, so the scene root (``vis``) is moved by
    ``-target`` (with meshcat's floor grid and axes) and the camera placed at ``position - target``;
    the coordinates of the nodes stay those of the scene.
    """
    import meshcat.transformations as tf

    target = np.asarray(target, dtype=float)
    rel = np.asarray(position, dtype=float) - target
    shift = tf.translation_matrix(-target)
    for node in (vis, vis["/Grid"], vis["/Axes"]):   # meshcat's grid and triad move with the scene
        node.set_transform(shift)
    # the camera lives in a y-up frame under /Cameras/default/rotated: world (x, y, z) -> (x, z, -y)
    vis["/Cameras/default/rotated/<object>"].set_property("position", [float(rel[0]), float(rel[2]), float(-rel[1])])


# --------------------------------------------------------------------------- legend

def legend_html(title: str, rows: list[str], bar: tuple[float, str] | None = None, notes: list[str] = ()) -> str:
    """The overlay: a title, legend rows (HTML), an optional colour bar (vmax, label), notes."""
    parts = [f"<div id='manipcal-overlay'><h1>{_html.escape(title)}</h1>"]
    parts += [f"<div>{r}</div>" for r in rows]
    if bar is not None:
        vmax, label = bar
        ticks = "".join(f"<span>{v:.3g}</span>" for v in np.linspace(0, vmax, 5))
        parts.append(f"<div style='margin-top:6px'>{_html.escape(label)}</div>"
                     f"<div class='bar' style='background:{_css_gradient()}'></div><div class='ticks'>{ticks}</div>")
    parts += [f"<div class='small'>{n}</div>" for n in notes]
    parts.append("</div>")
    return "\n".join(parts)


def swatch(rgb, text: str) -> str:
    return f"<span class='sw' style='background:{_css_rgb(rgb)}'></span>{text}"

