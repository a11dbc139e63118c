"""Closed curves from the first <path> of an SVG document (svgpathtools parses the `d` data)."""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from typing import Any

import numpy as np
from numpy.typing import NDArray

from curve_env.curves.base import Curve
from curve_env.curves.parametric import MAX_STEP, SAGITTA
from curve_env.curves.validate import MAX_VERTICES, CurveError, check_coordinates, shown

MAX_PATH_DATA = 300_000
"""longest accepted `d` attribute [characters]; parsing it stays well under a second"""
_PROBE = 64
"""samples per segment used to measure its length and curvature"""


def svg_curve(text: str, *, where: str, scale: float, name: str = "svg", **kwargs: Any) -> Curve:
    """Curve from SVG `text`: the first <path>'s `d`, mapped by the `transform` attributes of
    the path and its ancestors, times `scale` [m / unit], y flipped so it points up
    (y_m = (canvas height - y) * scale when the canvas height is known, else -y * scale).

    The path must be one closed subpath (ending with Z, or ending where it starts). Lines keep
    their end points exactly; curved segments are sampled to within about 1e-7 m, and the number
    of vertices this needs is checked against MAX_VERTICES before any is sampled.
    """
    from svgpathtools import Line, parse_path

    if re.search(r"<!(DOCTYPE|ENTITY)", text, flags=re.IGNORECASE):
        raise CurveError(f"{where}: DOCTYPE/ENTITY declarations are not accepted")
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise CurveError(f"{where}: not well-formed XML: {exc}") from exc
    parents = {child: parent for parent in root.iter() for child in parent}
    elem = next((e for e in root.iter() if _tag(e) == "path"), None)
    if elem is None:
        raise CurveError(f"{where}: no <path> element")
    d = elem.get("d")
    if not d or not d.strip():
        raise CurveError(f"{where}: the first <path> has no 'd' attribute")
    if len(d) > MAX_PATH_DATA:
        raise CurveError(f"{where}: path data is {len(d)} characters, more than {MAX_PATH_DATA}")
    tf = _transform(elem, parents, where)  # (3, 3) SVG user units of the path -> of the canvas
    try:
        path = parse_path(d)
    except Exception as exc:  # svgpathtools raises assorted errors on malformed path data
        raise CurveError(f"{where}: cannot parse path data: {exc}") from exc
    segments = [s for s in path if s.start != s.end or not isinstance(s, Line)]
    if not segments:
        raise CurveError(f"{where}: the path is empty")
    if len(path.continuous_subpaths()) > 1:
        raise CurveError(f"{where}: the path has more than one subpath (M commands)")
    lin, shift = tf[:2, :2], tf[:2, 2]
    ends = np.array(
        [[s.start.real, s.start.imag] for s in segments]
        + [[segments[-1].end.real, segments[-1].end.imag]]
    )
    check_coordinates(ends * scale, f"{where}: path point")
    ends = ends @ lin.T + shift
    check_coordinates(ends * scale, f"{where}: transformed path point")
    extent = float(np.ptp(ends, axis=0).max())
    gap = float(np.linalg.norm(ends[-1] - ends[0]))
    if gap > 1e-9 * max(extent, 1.0):
        raise CurveError(
            f"{where}: the path is open: it ends at {_xy(segments[-1].end)} but starts at "
            f"{_xy(segments[0].start)} (add Z to close it)"
        )
    # The largest stretch of the transform bounds how much it enlarges gaps and sagittas.
    stretch = float(np.linalg.norm(lin, 2))
    counts = [_vertex_count(s, scale * stretch, Line) for s in segments]
    total = sum(counts)
    if total > MAX_VERTICES:
        raise CurveError(
            f"{where}: the path needs more than {MAX_VERTICES} vertices "
            f"({len(segments)} segments, at least {total} vertices)"
        )
    pts = np.concatenate([_sample(s, n) for s, n in zip(segments, counts)])  # (n, 2) SVG units
    pts = pts @ lin.T + shift
    height = _canvas_height(root)
    pts[:, 1] = (0.0 if height is None else height) - pts[:, 1]
    return Curve(pts * scale, name=name, **kwargs)


def _tag(elem: ET.Element) -> str:
    return elem.tag.rsplit("}", 1)[-1]


def _transform(
    elem: ET.Element, parents: dict[ET.Element, ET.Element], where: str
) -> NDArray[np.float64]:
    """The product (3, 3) of the `transform` attributes from the root down to `elem`."""
    from svgpathtools.parser import parse_transform

    tf = np.identity(3)
    node: ET.Element | None = elem
    while node is not None:
        if node is not elem and _tag(node) == "svg" and node in parents:
            raise CurveError(f"{where}: the path is inside a nested <svg> (not supported)")
        if "transform" in (node.get("style") or ""):
            raise CurveError(f"{where}: a CSS transform in a 'style' attribute is not supported")
        attr = node.get("transform")
        if attr is not None:
            try:
                tf = parse_transform(attr, strict=True) @ tf
            except (ValueError, TypeError, IndexError) as exc:
                raise CurveError(
                    f"{where}: invalid transform {shown(attr)} on <{_tag(node)}>: {exc}"
                ) from exc
        node = parents.get(node)
    det = float(np.linalg.det(tf[:2, :2])) if np.isfinite(tf).all() else math.nan
    if not (math.isfinite(det) and abs(det) > 1e-12):
        raise CurveError(f"{where}: the transform {shown(tf.round(6).tolist())} is not invertible")
    return tf


def _xy(z: complex) -> str:
    return f"({z.real:g}, {z.imag:g})"


def _vertex_count(seg: Any, scale: float, line_type: type) -> int:
    """Vertices `seg` needs for t in [0, 1): 1 for a line (its start); for a curve, spacing h
    [m] with h^2 / (8 R) <= SAGITTA and h <= MAX_STEP at `scale` [m / unit]; at most
    MAX_VERTICES + 1 (enough to exceed the cap)."""
    if isinstance(seg, line_type):
        return 1
    t = np.linspace(0.0, 1.0, _PROBE + 1)
    z = np.asarray(seg.point(t), dtype=complex) * scale
    p = np.stack([z.real, z.imag], axis=1)
    d = np.diff(p, axis=0)
    ell = np.linalg.norm(d, axis=1)
    length = float(ell.sum())
    if not (math.isfinite(length) and length > 0):
        return 0
    keep = ell > 1e-12 * length
    dk, lk = d[keep], ell[keep]
    turn = np.abs(
        np.arctan2(dk[:-1, 0] * dk[1:, 1] - dk[:-1, 1] * dk[1:, 0], (dk[:-1] * dk[1:]).sum(axis=1))
    )
    kmax = float(np.max(turn / (0.5 * (lk[:-1] + lk[1:])), initial=0.0))
    h = min(MAX_STEP, math.sqrt(8.0 * SAGITTA / max(kmax, 1e-12)))
    return int(min(MAX_VERTICES + 1, max(2, math.ceil(length / h))))


def _sample(seg: Any, n: int) -> NDArray[np.float64]:
    """`n` points (n, 2) [SVG units] of `seg` at t = k / n (a line's start exactly)."""
    if n == 1:
        return np.array([[seg.start.real, seg.start.imag]])
    z = np.asarray(seg.point(np.arange(n) / n), dtype=complex)
    return np.stack([z.real, z.imag], axis=1)


def _canvas_height(root: ET.Element) -> float | None:
    """Canvas height [SVG units] from viewBox (min-y + height) or a plain numeric height."""
    box = root.get("viewBox")
    if box:
        vals = re.split(r"[\s,]+", box.strip())
        try:
            if len(vals) == 4:
                h = float(vals[1]) + float(vals[3])
                return h if math.isfinite(h) else None
        except ValueError:
            return None
    height = root.get("height")
    if height:
        try:
            h = float(height)
        except ValueError:
            return None
        return h if math.isfinite(h) else None
    return None
