"""Fixed figure layouts for the report's plots: margins in inches, measured once, one draw per PNG.

matplotlib's ``fig.tight_layout()`` and ``savefig(bbox_inches="tight")`` each measure every text
of the figure before the real draw (a tick update of every axis and a layout of every tick label
per pass), and at the draw itself every axis label and title is placed by measuring the tick
labels again; on the 17 plots of an 800-pose calibration that cost more than the drawing. The
report's plots are laid out here instead, before their one draw:

* :func:`grid` makes a figure whose axes have a given size [in] and margins [in] around them;
  :meth:`GridLayout.set_margins` changes the margins later, the axes keeping their size (the
  figure grows or shrinks around them);
* :meth:`GridLayout.place_labels` (:func:`place_axis_labels`) puts each axis label beside its
  tick labels, measured by the renderer's font metrics once the limits are final (the locators
  and formatters run once, as the draw runs them: a margin that fits whatever the data's scale,
  log axes' ``10^k`` labels included), and returns the room they take;
* :func:`set_title` puts a title at a fixed height, raised above the y axis's offset text;
* :func:`legend_depth` measures how far a legend below the axes reaches, to leave it room;
* :func:`wrap` breaks a title into lines that fit a width.

The draw then places nothing: what it draws is where these put it.
"""
from __future__ import annotations

import textwrap
from dataclasses import dataclass, replace

import numpy as np

__all__ = ["Margins", "GridLayout", "grid", "tick_label_size", "place_axis_labels", "set_title", "top_margin",
           "suptitle_top", "legend_depth", "text_size", "line_height", "wrap", "EDGE"]

#: Air between the outermost text and the figure's edge [in].
EDGE = 0.08
#: matplotlib's title pad (``axes.titlepad``, 6 pt) [in].
_TITLE_PAD = 6 / 72
#: Mean advance of a DejaVu Sans character in ems, for wrapping (lowercase 0.55-0.6, digits 0.64;
#: a wrapped line may come out a few per cent wider than asked: callers leave that room).
_CHAR_EM = 0.62


@dataclass(frozen=True)
class Margins:
    """Space around and between the axes of a grid [in]."""

    left: float = 0.8
    right: float = 0.25
    bottom: float = 0.6
    top: float = 0.3
    wspace: float = 0.0
    hspace: float = 0.0


@dataclass
class GridLayout:
    """A figure's grid of equal axes, ``axes_w x axes_h`` [in] each, with ``margins`` [in]."""

    fig: object
    nrows: int
    ncols: int
    axes_w: float
    axes_h: float
    margins: Margins

    def apply(self) -> None:
        """Size the figure to the axes and margins and place the axes."""
        m = self.margins
        width = m.left + m.right + self.ncols * self.axes_w + (self.ncols - 1) * m.wspace
        height = m.bottom + m.top + self.nrows * self.axes_h + (self.nrows - 1) * m.hspace
        self.fig.set_size_inches(width, height)
        # matplotlib's wspace / hspace are fractions of the mean axes width / height
        self.fig.subplots_adjust(left=m.left / width, right=1 - m.right / width, bottom=m.bottom / height,
                                 top=1 - m.top / height, wspace=m.wspace / self.axes_w,
                                 hspace=m.hspace / self.axes_h)

    def set_margins(self, **margins) -> None:
        """Change some margins [in]; the axes keep their size, the figure's size follows."""
        self.margins = replace(self.margins, **margins)
        self.apply()

    def place_labels(self, axes) -> tuple[np.ndarray, np.ndarray]:
        """:func:`place_axis_labels` of every axes of the grid (their limits and formats final).

        Returns
        -------
        bottom, left : ndarray, shape (nrows, ncols) [in]
            The room each axes' x and y tick labels and labels take below and left of it (0 for
            an axes switched off).
        """
        axes = np.asarray(axes).reshape(self.nrows, self.ncols)
        bottom, left = np.zeros(axes.shape), np.zeros(axes.shape)
        for k, ax in np.ndenumerate(axes):
            if ax.axison:
                bottom[k], left[k] = place_axis_labels(ax, self.axes_w, self.axes_h)
        return bottom, left

    @property
    def size(self) -> tuple[float, float]:
        """The figure's width and height [in]."""
        w, h = self.fig.get_size_inches()
        return float(w), float(h)


def grid(plt, nrows: int, ncols: int, axes_w: float, axes_h: float, margins: Margins, **subplots_kw):
    """A figure of ``nrows x ncols`` axes, each ``axes_w x axes_h`` [in], with ``margins`` [in].

    Parameters
    ----------
    plt : module
        ``matplotlib.pyplot``.
    nrows, ncols : int
    axes_w, axes_h : float [in]
    margins : Margins [in]
    **subplots_kw
        Passed to ``plt.subplots`` (``sharey=True``...); ``squeeze`` is False.

    Returns
    -------
    fig : Figure
    axes : ndarray of Axes, shape (nrows, ncols)
    layout : GridLayout
        To change the margins once the texts are known (:meth:`GridLayout.set_margins`).
    """
    fig, axes = plt.subplots(nrows, ncols, squeeze=False, **subplots_kw)
    layout = GridLayout(fig, nrows, ncols, axes_w, axes_h, margins)
    layout.apply()
    return fig, axes, layout


def text_size(fig, text: str, fontsize) -> tuple[float, float]:
    """Width and height [in] of a one-line ``text`` (mathtext too) as ``fig``'s renderer lays it
    out at ``fontsize``: the width of its glyphs, the height of a line (matplotlib's text boxes
    are a line high: that of "lp", or the formula's)."""
    from matplotlib import cbook
    from matplotlib.font_manager import FontProperties

    renderer = fig.canvas.get_renderer()
    prop = FontProperties(size=fontsize)
    math = cbook.is_math_text(text)
    w, h, d = renderer.get_text_width_height_descent(text, prop, ismath=math)
    if not math:
        _, h, d = renderer.get_text_width_height_descent("lp", prop, ismath=False)
    return w / renderer.dpi, h / renderer.dpi


def tick_label_size(ax, axis: str = "y") -> tuple[float, float]:
    """Width of the widest and height of the tallest tick label (major and minor) that ``ax``
    will draw on ``axis`` [in] (0, 0 without any).

    The view limits are settled first (autoscaling), the locators and formatters run once, as
    the draw runs them (the formatters decide there which minor ticks of a log axis get a label),
    and the labels are measured at the axis's tick label size.
    """
    a = ax.yaxis if axis == "y" else ax.xaxis
    lo, hi = sorted(a.get_view_interval())
    size = a.get_major_ticks(1)[0].label1.get_fontsize()   # (get_majorticklabels would update every tick)
    labels = set()
    # a tick a hair outside the view is drawn too (matplotlib keeps it within a rounding margin)
    tol = 1e-10 * max(abs(lo), abs(hi), 1e-300)
    for locs, fmt in ((a.get_majorticklocs(), a.get_major_formatter()),
                      (a.get_minorticklocs(), a.get_minor_formatter())):
        locs = np.asarray(locs, dtype=float)
        # formatted as the draw formats them (all the locator's ticks: they set the offset and
        # the precision), measured where drawn
        labels.update(s for v, s in zip(locs, fmt.format_ticks(locs) if len(locs) else [])
                      if s and lo - tol <= v <= hi + tol)
    sizes = [text_size(ax.figure, s, size) for s in labels]
    return max((w for w, _ in sizes), default=0.0), max((h for _, h in sizes), default=0.0)


def place_axis_labels(ax, axes_w: float, axes_h: float) -> tuple[float, float]:
    """Place ``ax``'s x and y labels beside its tick labels where matplotlib's draw would (the
    tick length, its pad and ``axes.labelpad`` away), measured once now, and return the room
    they take. The draw leaves a label so placed where it is.

    Parameters
    ----------
    ax : Axes
        Its limits and tick formats final.
    axes_w, axes_h : float
        The axes' size [in].

    Returns
    -------
    bottom, left : float
        Room below and left of the axes [in] that the x and y tick labels and labels take.
    """
    import matplotlib as mpl

    rc = mpl.rcParams
    out = []
    for axis, extent in (("x", 1), ("y", 0)):
        a = ax.xaxis if axis == "x" else ax.yaxis
        tick = (rc[f"{axis}tick.major.size"] + rc[f"{axis}tick.major.pad"]) / 72.0
        shown = a.get_major_ticks(1)[0].label1.get_visible()   # (an inner panel of shared axes: hidden)
        room = tick + (tick_label_size(ax, axis)[extent] if shown else 0.0)
        label = a.get_label()
        if label.get_text():
            pad = rc["axes.labelpad"] / 72.0
            if axis == "x":   # the label's top below the tick labels
                a.set_label_coords(0.5, -(room + pad) / axes_h)
            else:             # the (vertical) label's right side left of them
                a.set_label_coords(-(room + pad) / axes_w, 0.5)
            room += pad + line_height(label.get_fontsize(), label.get_text().count("\n") + 1)
        out.append(room)
    return out[0], out[1]


def set_title(ax, text: str, fontsize: float, axes_h: float) -> float:
    """``ax``'s title at a fixed height, matplotlib's pad above the axes, raised one line when
    the y axis prints an offset text (``1e-3``) at its top, which it would otherwise cover.

    A title placed so is not re-placed at the draw (matplotlib's placement measures every tick
    label of the axes for it: a third of the draw of a small panel).

    Returns
    -------
    float
        How far it was raised [in].
    """
    fmt = ax.yaxis.get_major_formatter()
    locs = ax.yaxis.get_majorticklocs()
    raised = 0.0
    if len(locs):
        fmt.format_ticks(locs)          # sets the offset the draw prints
        if fmt.get_offset():
            raised = line_height(10)
    ax.set_title(text, fontsize=fontsize, y=1.0 + raised / axes_h)
    return raised


def top_margin(ax, fontsize: float, extra_lines: int = 0, extra_fontsize: float | None = None,
               raised: float = 0.0) -> float:
    """The top margin [in] that holds ``ax``'s title (its lines at ``fontsize``, ``raised`` [in]
    by :func:`set_title`) and ``extra_lines`` more at ``extra_fontsize`` (a figure title)."""
    title = ax.get_title()
    h = (line_height(fontsize, title.count("\n") + 1) + _TITLE_PAD + raised) if title else 0.0
    if extra_lines:
        h += line_height(extra_fontsize or fontsize, extra_lines) + _TITLE_PAD
    return h + EDGE


def suptitle_top(fig, text: str, fontsize: float) -> None:
    """A figure title ``text`` at the top of ``fig`` (its size final), :data:`EDGE` below the edge."""
    h = float(fig.get_size_inches()[1])
    fig.suptitle(text, fontsize=fontsize, y=1 - EDGE / h, va="top")


def legend_depth(legend, ax) -> float:
    """How far below ``ax``'s bottom edge a legend placed there reaches [in] (its frame and its
    pad from the anchor included)."""
    fig = legend.figure
    renderer = fig.canvas.get_renderer()
    return (ax.get_window_extent(renderer).y0 - legend.get_window_extent(renderer).y0) / fig.dpi


def line_height(fontsize: float, lines: int = 1) -> float:
    """Height [in] of ``lines`` lines of text at ``fontsize`` [pt] (matplotlib's 1.2 line spacing)."""
    return lines * 1.2 * fontsize / 72.0


def wrap(text: str, width_in: float, fontsize: float, indent: str = "") -> str:
    """``text`` broken into lines about ``width_in`` [in] wide at ``fontsize`` [pt] (by a mean
    character width, :data:`_CHAR_EM`)."""
    chars = max(10, int(width_in * 72.0 / (_CHAR_EM * fontsize)))
    return textwrap.fill(text, chars, subsequent_indent=indent)
