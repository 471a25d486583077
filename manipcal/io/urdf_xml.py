"""Editing a URDF's XML in place: joint origins read and written, the text kept as the source has it.

Only the elements a caller changes are rewritten; the prolog (declaration, comments), the root's
start tag with its namespace declarations and the way empty elements are closed are copied from
the source text (:func:`urdf_text`).
"""
from __future__ import annotations

import io
import re
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin


def floats(text: str | None, default) -> np.ndarray:
    """The numbers of an attribute such as ``xyz="0 0 1"``, ``default`` when it is absent."""
    return np.array([float(v) for v in text.split()] if text else default, dtype=float)


def origin_matrix(joint: ET.Element) -> np.ndarray:
    """A joint's ``<origin>`` as a 4x4 matrix: Trans(xyz) R(rpy), R = Rz(y) Ry(p) Rx(r) (URDF)."""
    o = joint.find("origin")
    M = np.eye(4)
    if o is not None:
        M[:3, 3] = floats(o.get("xyz"), [0.0, 0.0, 0.0])
        M[:3, :3] = pin.rpy.rpyToMatrix(*floats(o.get("rpy"), [0.0, 0.0, 0.0]))
    return M


def set_origin(joint: ET.Element, M: np.ndarray) -> None:
    """Write ``M`` into the joint's ``<origin>`` (created after ``<child>`` when missing)."""
    o = joint.find("origin")
    if o is None:
        o = ET.Element("origin")
        kids = list(joint)
        at = next((k + 1 for k, c in enumerate(kids) if c.tag == "child"), len(kids))
        joint.insert(at, o)
        o.tail = kids[at - 1].tail if at > 0 else joint.text
    fmt = lambda v: " ".join(repr(float(x)) for x in v)  # noqa: E731 - repr: exact doubles
    o.set("xyz", fmt(M[:3, 3]))
    o.set("rpy", fmt(pin.rpy.matrixToRpy(M[:3, :3])))


def parse_urdf(text: str) -> ET.Element:
    """The root element of a URDF's text, comments kept, namespace prefixes registered."""
    for _, (prefix, uri) in ET.iterparse(io.StringIO(text), events=("start-ns",)):
        if prefix:
            ET.register_namespace(prefix, uri)
    parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))
    return ET.fromstring(text, parser=parser)


def urdf_text(text: str, root: ET.Element) -> str:
    """The edited tree as text, with the source's prolog and root start tag kept verbatim.

    ElementTree drops what precedes the root (declaration, comments) and namespace declarations
    it does not use; copying the source up to the end of the root's start tag keeps them. Empty
    elements are closed as the source closes them (``<a/>`` or ElementTree's ``<a />``).
    """
    out = ET.tostring(root, encoding="unicode")
    if text.count(" />") <= text.count("/>") // 2:  # the source closes empty tags as <a/>, not <a />
        out = re.sub(r"<!--.*?-->|( />)", lambda m: "/>" if m.group(1) else m.group(0), out, flags=re.S)
    src = re.compile(r"<!--.*?-->|<\?.*?\?>|<!DOCTYPE[^>]*>|(<%s\b[^>]*>)" % re.escape(root.tag), re.S)
    m = next((m for m in src.finditer(text) if m.group(1)), None)
    new = re.match(r"<%s\b[^>]*>" % re.escape(root.tag), out)
    if m is None or new is None or m.group(1).endswith("/>") != new.group(0).endswith("/>"):
        return out + "\n"  # pragma: no cover - unusual layouts: ElementTree's own start tag
    return text[: m.end(1)] + out[new.end():] + "\n"
