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
from curve_env.curves.validate import CurveError, check_coordinates

MAX_VERTICES = 200_000
"""vertex cap for a sampled SVG path"""
MAX_PATH_DATA = 300_000
"""longest accepted `d` attribute [characters]; parsing it stays well under a second"""
_PROBE = 64
"""samples per segment used to measure its length and curvature"""


def svg_curve(text: str, *, where: str, scale: float, name: str = "svg", **kwargs: Any) -> Curve:
    """Curve from SVG `text`: the first <path>'s `d`, times `scale` [m / unit], y flipped so it
    points up (y_m = (canvas height - y) * scale when the canvas height is known, else -y * scale).

    The path must be one closed subpath (ending with Z, or ending where it starts). Lines keep
    their end points exactly; curved segments are sampled to within about 1e-7 m.
    """
    from svgpathtools import Line, parse_path

    if re.search(r"<!(DOCTYPE|ENTITY)", text, flags=re.IGNORECASE):
        raise CurveError(f"{where}: DOCTYPE/ENTITY declarations are not accepted")
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise CurveError(f"{where}: not well-formed XML: {exc}") from exc
    elem = next((e for e in root.iter() if e.tag.rsplit("}", 1)[-1] == "path"), None)
    if elem is None:
        raise CurveError(f"{where}: no <path> element")
    d = elem.get("d")
    if not d or not d.strip():
        raise CurveError(f"{where}: the first <path> has no 'd' attribute")
    if len(d) > MAX_PATH_DATA:
        raise CurveError(f"{where}: path data is {len(d)} characters, more than {MAX_PATH_DATA}")
    try:
        path = parse_path(d)
    except Exception as exc:  # svgpathtools raises assorted errors on malformed path data
        raise CurveError(f"{where}: cannot parse path data: {exc}") from exc
    segments = [s for s in path if s.start != s.end or not isinstance(s, Line)]
    if not segments:
        raise CurveError(f"{where}: the path is empty")
    if len(path.continuous_subpaths()) > 1:
        raise CurveError(f"{where}: the path has more than one subpath (M commands)")
    ends = np.array(
        [[s.start.real, s.start.imag] for s in segments]
        + [[segments[-1].end.real, segments[-1].end.imag]]
    )
    check_coordinates(ends * scale, f"{where}: path point")
    extent = float(np.ptp(ends, axis=0).max())
    gap = abs(segments[-1].end - segments[0].start)
    if gap > 1e-9 * max(extent, 1.0):
        raise CurveError(
            f"{where}: the path is open: it ends at {_xy(segments[-1].end)} but starts at "
            f"{_xy(segments[0].start)} (add Z to close it)"
        )
    pts = np.concatenate([_sample_segment(s, scale, Line) for s in segments])  # (n, 2) SVG units
    if len(pts) > MAX_VERTICES:
        raise CurveError(f"{where}: the path needs {len(pts)} vertices, more than {MAX_VERTICES}")
    height = _canvas_height(root)
    pts[:, 1] = (0.0 if height is None else height) - pts[:, 1]
    return Curve(pts * scale, name=name, **kwargs)


def _xy(z: complex) -> str:
    return f"({z.real:g}, {z.imag:g})"


def _sample_segment(seg: Any, scale: float, line_type: type) -> NDArray[np.float64]:
    """Points (k, 2) [SVG units] of `seg` for t in [0, 1): the start for a line; for a curve,
    spacing h [m] with h^2 / (8 R) <= SAGITTA and h <= MAX_STEP."""
    if isinstance(seg, line_type):
        return np.array([[seg.start.real, seg.start.imag]])
    t = np.linspace(0.0, 1.0, _PROBE + 1)
    z = np.asarray(seg.point(t), dtype=complex) * scale
    p = np.stack([z.real, z.imag], axis=1)
    d = np.diff(p, axis=0)
    ell = np.linalg.norm(d, axis=1)
    length = float(ell.sum())
    if not (math.isfinite(length) and length > 0):
        return np.empty((0, 2))
    keep = ell > 1e-12 * length
    dk, lk = d[keep], ell[keep]
    turn = np.abs(
        np.arctan2(dk[:-1, 0] * dk[1:, 1] - dk[:-1, 1] * dk[1:, 0], (dk[:-1] * dk[1:]).sum(axis=1))
    )
    kmax = float(np.max(turn / (0.5 * (lk[:-1] + lk[1:])), initial=0.0))
    h = min(MAX_STEP, math.sqrt(8.0 * SAGITTA / max(kmax, 1e-12)))
    n = min(MAX_VERTICES, max(2, math.ceil(length / h)))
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
