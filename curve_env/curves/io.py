"""load(path_or_spec) and save(curve, path): JSON, CSV, SVG files, spec dicts, built-in names."""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path
from typing import Any

from curve_env import files
from curve_env.curves import builtin
from curve_env.curves.base import Curve
from curve_env.curves.bspline import bspline
from curve_env.curves.polyline import polyline
from curve_env.curves.validate import MAX_VERTICES, CurveError, check_count, real, shown

MAX_FILE_BYTES = 20_000_000
"""largest curve file read [bytes]"""
MAX_JSON_NESTS = 2 * MAX_VERTICES + 1000
"""most '[' and '{' in a JSON file: one per point and per speed-profile knot, and a few more"""
MAX_NAME = 200
"""longest accepted curve name [characters] (names appear in every error message)"""
SVG_SCALE = 0.001
"""default SVG scale: one user unit is 1 mm [m / unit]"""

_COMMON = {"type", "name", "speed_profile", "spacing", "closed"}
_KEYS: dict[str, set[str]] = {
    "bspline": {"control_points", "points", "degree"},
    "polyline": {"points"},
    "implicit": {"expression", "bounds", "resolution"},
    "circle": {"center", "radius"},
    "ellipse": {"center", "semi_axes", "angle"},
    "rounded_rectangle": {"center", "size", "corner_radius"},
    "builtin": {"params"},
    "svg": {"path", "scale"},
}
"""type -> keys allowed besides the common ones"""


def load(
    path_or_spec: Curve | str | os.PathLike | dict[str, Any],
    *,
    arena: tuple[float, float] = (2.0, 1.5),
    robot_radius: float = 0.035,
) -> Curve:
    """A curve from a `Curve` (returned as is), a built-in name, a spec dict, or a .json / .csv /
    .svg file, checked for robots of `robot_radius` [m] in `arena` (width, height) [m].

    Files (also an svg spec's 'path') must be regular files of at most MAX_FILE_BYTES, and a
    curve has at most `validate.MAX_VERTICES` points; both are checked before any other work.
    Raises `CurveError` (a ValueError) naming the defect and where it is.
    """
    if isinstance(path_or_spec, Curve):
        return path_or_spec
    if isinstance(path_or_spec, dict):
        curve = from_spec(path_or_spec, where="spec")
    elif isinstance(path_or_spec, str) and path_or_spec in builtin.available():
        curve = builtin.make(path_or_spec)
    elif isinstance(path_or_spec, (str, os.PathLike)):
        curve = _load_file(Path(path_or_spec))
    else:
        raise CurveError(
            f"expected a Curve, built-in name, spec dict or path, got {type(path_or_spec).__name__}"
        )
    curve.check_for_robots(arena=arena, robot_radius=robot_radius)
    return curve


def save(curve: Curve, path: str | os.PathLike) -> None:
    """Write `curve.to_spec()` as JSON to `path`; `load(path)` rebuilds the same curve."""
    Path(path).write_text(
        json.dumps(curve.to_spec(), indent=1, allow_nan=False) + "\n", encoding="utf-8"
    )


def _read_text(path: Path) -> str:
    """The text of a curve file (`curve_env.files.read_text`: regular files only, at most
    MAX_FILE_BYTES, UTF-8), neither binary nor empty."""
    try:
        text = files.read_text(path, MAX_FILE_BYTES, shown(path.name))
    except ValueError as exc:
        raise CurveError(str(exc)) from exc
    if "\x00" in text:
        raise CurveError(f"{path.name}: binary data (NUL byte at {text.index(chr(0))})")
    if not text.strip():
        raise CurveError(f"{path.name}: the file is empty")
    return text


def _load_file(path: Path) -> Curve:
    suffix = path.suffix.lower()
    if suffix not in (".json", ".csv", ".svg"):
        raise CurveError(f"{path.name}: unknown file type {suffix!r}; expected .json, .csv or .svg")
    text = _read_text(path)
    if suffix == ".json":
        nests = text.count("[") + text.count("{")
        if nests > MAX_JSON_NESTS:  # counted before parsing builds that many Python objects
            raise CurveError(
                f"{path.name}: {nests} JSON arrays/objects, more than {MAX_JSON_NESTS} "
                f"(curves have at most {MAX_VERTICES} points)"
            )
        try:
            spec = json.loads(text, parse_constant=_reject_constant, parse_int=_json_int)
        except json.JSONDecodeError as exc:
            raise CurveError(
                f"{path.name}: invalid JSON at line {exc.lineno} column {exc.colno}: {exc.msg}"
            ) from exc
        except RecursionError as exc:
            raise CurveError(f"{path.name}: JSON nested too deeply") from exc
        if not isinstance(spec, dict):
            raise CurveError(f"{path.name}: expected a JSON object, got {type(spec).__name__}")
        return from_spec(spec, where=path.name, base_dir=path.parent)
    if suffix == ".csv":
        return polyline(_read_csv(text, path.name), name=path.stem)
    from curve_env.curves.svg import svg_curve

    return svg_curve(text, where=path.name, name=path.stem, scale=SVG_SCALE)


def _reject_constant(name: str) -> float:
    raise CurveError(f"non-finite number {name} in JSON")


def _json_int(digits: str) -> int | float:
    """JSON integers past 18 digits become floats (inf past the float range), so the checks of
    the key they belong to reject them by name instead of int conversion overflowing."""
    return int(digits) if len(digits) <= 18 else float(digits)


def _read_csv(text: str, where: str) -> list[list[float]]:
    """Rows [x, y] of CSV `text` (LF, CRLF or CR line ends), at most MAX_VERTICES of them."""
    rows: list[list[float]] = []
    lines = text.splitlines()
    check_count(sum(1 for line in lines if line.strip()) - 1, where)  # the first may be a header
    reader = csv.reader(lines)
    try:
        for lineno, row in enumerate(reader, start=1):
            cells = [c.strip() for c in row]
            if not cells or all(c == "" for c in cells):
                continue
            if len(cells) != 2:
                raise CurveError(
                    f"{where}: line {lineno}: expected 2 columns x,y, got {len(cells)}"
                )
            try:
                xy = [float(c) for c in cells]
            except ValueError as exc:
                if not rows and lineno == 1:
                    continue  # a header line
                raise CurveError(f"{where}: line {lineno}: not a number: {shown(row)}") from exc
            if not all(math.isfinite(c) for c in xy):
                raise CurveError(f"{where}: line {lineno}: non-finite coordinate {shown(cells)}")
            rows.append(xy)
    except csv.Error as exc:  # e.g. a field longer than csv.field_size_limit()
        raise CurveError(f"{where}: line {reader.line_num + 1}: malformed CSV: {exc}") from exc
    return rows


def from_spec(spec: dict[str, Any], where: str = "spec", base_dir: Path | None = None) -> Curve:
    """Build a curve from a spec dict (the JSON format); `where` names the source in errors."""
    kind = spec.get("type")
    if kind not in _KEYS:
        raise CurveError(f"{where}: 'type' must be one of {sorted(_KEYS)}, got {shown(kind)}")
    allowed = _COMMON | _KEYS[kind] | ({"name"} if kind == "builtin" else set())
    unknown = sorted(str(k) for k in spec if k not in allowed)
    if unknown:
        raise CurveError(
            f"{where}: unknown key(s) {unknown} for type {kind!r}; allowed: {sorted(allowed)}"
        )
    if "closed" in spec and spec["closed"] is not True:
        raise CurveError(
            f"{where}: 'closed' is {shown(spec['closed'])}: only closed curves are supported"
        )
    name = spec.get("name", kind if kind != "builtin" else None)
    if not isinstance(name, str) or not 0 < len(name) <= MAX_NAME:
        raise CurveError(
            f"{where}: 'name' must be a string of 1 to {MAX_NAME} characters, got {shown(name)}"
        )
    common = {"name": name, "spec": spec}
    for key in ("spacing", "speed_profile"):
        if key in spec:
            common[key] = spec[key]
    if "spacing" in common:
        _positive(common["spacing"], f"{where}: 'spacing'")
    try:
        return _build(kind, spec, common, where, base_dir)
    except CurveError as exc:
        if str(exc).startswith(where):
            raise
        raise CurveError(f"{where}: {exc}") from exc


def _build(
    kind: str, spec: dict[str, Any], common: dict[str, Any], where: str, base_dir: Path | None
) -> Curve:
    if kind == "polyline":
        return polyline(_required(spec, "points", where), **common)
    if kind == "bspline":
        return bspline(
            spec.get("control_points"),
            points=spec.get("points"),
            degree=spec.get("degree", 3),
            **common,
        )
    if kind in ("circle", "ellipse", "rounded_rectangle"):
        params = {k: spec[k] for k in _KEYS[kind] if k in spec}
        return getattr(builtin, kind)(**params, **common)
    if kind == "builtin":
        params = spec.get("params", {})
        if not isinstance(params, dict):
            raise CurveError(f"'params' must be an object, got {type(params).__name__}")
        extra = {k: common[k] for k in ("spacing", "speed_profile") if k in common}
        twice = sorted(set(params) & (set(extra) | {"name"}))
        if twice:
            raise CurveError(
                f"'params' repeats {twice}: give each either at the top level or in 'params'"
            )
        return builtin.make(common["name"], **params, **extra)
    if kind == "implicit":
        from curve_env.curves.implicit import implicit

        params = {k: spec[k] for k in ("bounds", "resolution") if k in spec}
        return implicit(_required(spec, "expression", where), **params, **common)
    from curve_env.curves.svg import svg_curve

    file = _required(spec, "path", where)
    if not isinstance(file, str):
        raise CurveError(f"'path' must be a string, got {type(file).__name__}")
    path = Path(file) if base_dir is None or Path(file).is_absolute() else base_dir / file
    scale = spec.get("scale", SVG_SCALE)
    _positive(scale, f"{where}: 'scale'")
    try:
        text = _read_text(path)
    except CurveError as exc:
        raise CurveError(f"'path': {exc}") from exc
    return svg_curve(text, where=path.name, scale=float(scale), **common)


def _required(spec: dict[str, Any], key: str, where: str) -> Any:
    if key not in spec:
        raise CurveError(f"{where}: missing key {key!r} for type {spec['type']!r}")
    return spec[key]


def _positive(value: Any, where: str) -> None:
    if real(value, where) <= 0:
        raise CurveError(f"{where} must be a positive number of metres, got {shown(value)}")
