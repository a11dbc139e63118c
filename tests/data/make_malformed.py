"""Write the malformed-curve corpus: tests/data/malformed/* plus MANIFEST.json.

Every file must make `curve_env.curves.load` raise ValueError; MANIFEST.json maps each file name to
a word its error message must contain (case-insensitive), so the message names the defect.
Run from anywhere: `python tests/data/make_malformed.py` (deterministic output).
"""

from __future__ import annotations

import json
import math
import random
import shutil
from pathlib import Path

OUT = Path(__file__).resolve().parent / "malformed"

files: dict[str, bytes] = {}
expect: dict[str, str] = {}


def add(name: str, content: str | bytes, word: str) -> None:
    """Register file `name` whose load error must mention `word`."""
    if name in files:
        raise SystemExit(f"duplicate corpus name {name}")
    files[name] = content.encode("utf-8") if isinstance(content, str) else content
    expect[name] = word


def spec(file: str, word: str, **fields: object) -> None:
    add(file + ".json", json.dumps(fields), word)


def raw_json(name: str, text: str, word: str) -> None:
    add(name + ".json", text, word)


def circle_points(cx: float, cy: float, r: float, n: int = 24) -> list[list[float]]:
    return [
        [cx + r * math.cos(2 * math.pi * k / n), cy + r * math.sin(2 * math.pi * k / n)]
        for k in range(n)
    ]


SQUARE = [[0.5, 0.5], [1.5, 0.5], [1.5, 1.0], [0.5, 1.0]]
BOWTIE = [[0.4, 0.4], [1.6, 1.1], [1.6, 0.4], [0.4, 1.1]]
EIGHT = [
    [1.0 + 0.6 * math.sin(2 * math.pi * k / 40), 0.75 + 0.4 * math.sin(4 * math.pi * k / 40)]
    for k in range(40)
]
# A U-shaped loop whose two arms pass 4 cm apart (closer than a 7 cm robot diameter).
NEAR_TOUCH = [
    [0.3, 0.3],
    [1.7, 0.3],
    [1.7, 0.71],
    [0.6, 0.71],
    [0.6, 0.75],
    [1.7, 0.75],
    [1.7, 1.2],
    [0.3, 1.2],
]
# Two lobes joined by a smooth waist only about 4 cm wide.
DUMBBELL = [
    [0.3, 0.4],
    [0.9, 0.745],
    [1.1, 0.745],
    [1.7, 0.4],
    [1.7, 1.1],
    [1.1, 0.755],
    [0.9, 0.755],
    [0.3, 1.1],
]
rng = random.Random(20240501)

# ---------------------------------------------------------------- JSON: syntax, encoding, structure
add("empty.json", b"", "empty")
add("whitespace.json", "  \n\t \n", "empty")
raw_json("truncated", '{"type": "polyline", "points": [[0.5, 0.5], [1.5', "invalid json")
raw_json("truncated_object", '{"type": "circle", "radius": 0.4', "invalid json")
raw_json("trailing_comma", '{"type": "circle", "radius": 0.4,}', "invalid json")
raw_json("single_quotes", "{'type': 'circle'}", "invalid json")
raw_json("top_level_list", "[[0.5, 0.5], [1.5, 0.5], [1.0, 1.0]]", "object")
raw_json("top_level_string", '"circle"', "object")
raw_json("top_level_null", "null", "object")
raw_json("top_level_number", "3.5", "object")
raw_json("deep_nesting", "[" * 100_000 + "]" * 100_000, "json")
add("latin1.json", '{"type": "circle", "name": "café", "radius": 0.4}'.encode("latin-1"), "utf-8")
add("utf16.json", '{"type": "circle", "radius": 0.4}'.encode("utf-16"), "utf-8")
add("binary.json", bytes(rng.randrange(256) for _ in range(512)), "utf-8")
add("nul_bytes.json", b'{"type": "circle"\x00\x00}', "binary")
raw_json(
    "nan_token",
    '{"type": "polyline", "points": [[0.5, 0.5], [1.5, NaN], [1.0, 1.0]]}',
    "non-finite",
)
raw_json(
    "infinity_token",
    '{"type": "polyline", "points": [[0.5, 0.5], [Infinity, 0.5], [1.0, 1.0]]}',
    "non-finite",
)
raw_json(
    "overflow_1e999",
    '{"type": "polyline", "points": [[0.5, 0.5], [1e999, 0.5], [1.0, 1.0]]}',
    "non-finite",
)
add("unknown_extension.txt", json.dumps({"type": "circle"}), "file type")

# ---------------------------------------------------------------- JSON: keys and types
spec("missing_type", "type", points=SQUARE)
spec("unknown_type", "type", type="nurbs", points=SQUARE)
spec("type_not_string", "type", type=3, points=SQUARE)
spec("unknown_key", "unknown key", type="polyline", points=SQUARE, colour="red")
spec("unknown_key_circle", "unknown key", type="circle", radius=0.4, centre=[1, 0.75])
spec("closed_false", "closed", type="polyline", points=SQUARE, closed=False)
spec("closed_string", "closed", type="polyline", points=SQUARE, closed="yes")
spec("name_not_string", "name", type="polyline", points=SQUARE, name=123)
spec("name_empty", "name", type="polyline", points=SQUARE, name="")
spec("spacing_negative", "spacing", type="polyline", points=SQUARE, spacing=-0.2)
spec("spacing_zero", "spacing", type="polyline", points=SQUARE, spacing=0)
spec("spacing_string", "spacing", type="polyline", points=SQUARE, spacing="wide")
spec("spacing_bool", "spacing", type="polyline", points=SQUARE, spacing=True)
spec("profile_word", "speed_profile", type="polyline", points=SQUARE, speed_profile="fast")
spec(
    "profile_negative", "speed_profile", type="polyline", points=SQUARE, speed_profile=[[0.0, -1.0]]
)
spec(
    "profile_zero",
    "speed_profile",
    type="polyline",
    points=SQUARE,
    speed_profile=[[0.0, 0.0], [1.0, 1.0]],
)
spec(
    "profile_repeated_u",
    "speed_profile",
    type="polyline",
    points=SQUARE,
    speed_profile=[[0.0, 1.0], [0.0, 2.0]],
)
spec(
    "profile_beyond_length",
    "speed_profile",
    type="polyline",
    points=SQUARE,
    speed_profile=[[10.0, 1.0]],
)
spec("profile_text", "speed_profile", type="polyline", points=SQUARE, speed_profile=[["a", 1.0]])
spec("profile_empty", "speed_profile", type="polyline", points=SQUARE, speed_profile=[])
spec("profile_dict", "speed_profile", type="polyline", points=SQUARE, speed_profile={"0": 1})

# ---------------------------------------------------------------- JSON: polyline points
spec("points_missing", "points", type="polyline")
spec("points_string", "points", type="polyline", points="0.5,0.5 1.5,0.5 1,1")
spec("points_dict", "points", type="polyline", points={"x": [0.5, 1.5, 1.0], "y": [0.5, 0.5, 1.0]})
spec("points_flat", "points", type="polyline", points=[0.5, 0.5, 1.5, 0.5, 1.0, 1.0])
spec("points_empty", "points", type="polyline", points=[])
spec("points_one", "at least", type="polyline", points=[[1.0, 1.0]])
spec("points_two", "at least", type="polyline", points=[[0.5, 0.5], [1.5, 0.5]])
spec(
    "points_three_coords",
    "points[0]",
    type="polyline",
    points=[[0.5, 0.5, 0], [1.5, 0.5, 0], [1.0, 1.0, 0]],
)
spec("points_ragged", "points[1]", type="polyline", points=[[0.5, 0.5], [1.5], [1.0, 1.0]])
spec(
    "points_text_coord", "points[1]", type="polyline", points=[[0.5, 0.5], ["1.5", 0.5], [1.0, 1.0]]
)
spec(
    "points_null_coord", "points[2]", type="polyline", points=[[0.5, 0.5], [1.5, 0.5], [None, 1.0]]
)
spec(
    "points_bool_coord", "points[0]", type="polyline", points=[[True, 0.5], [1.5, 0.5], [1.0, 1.0]]
)
spec(
    "points_nested", "points[0]", type="polyline", points=[[[0.5, 0.5]], [[1.5, 0.5]], [[1.0, 1.0]]]
)
spec("points_huge", "exceeds", type="polyline", points=[[0.5, 0.5], [1e300, 0.5], [1.0, 1.0]])
spec("points_1e7", "exceeds", type="polyline", points=[[0.5, 0.5], [1e7, 0.5], [1.0, 1.0]])
spec(
    "points_negative_huge",
    "exceeds",
    type="polyline",
    points=[[0.5, 0.5], [1.5, -1e300], [1.0, 1.0]],
)
spec(
    "duplicate_consecutive",
    "duplicate",
    type="polyline",
    points=[[0.5, 0.5], [1.5, 0.5], [1.5, 0.5], [1.0, 1.0]],
)
spec("duplicate_all", "duplicate", type="polyline", points=[[1.0, 1.0]] * 5)
spec("collinear", "folds back", type="polyline", points=[[0.5, 0.5], [1.0, 0.5], [1.5, 0.5]])
spec(
    "sliver_triangle",
    "zero area",
    type="polyline",
    points=[[0.5, 0.5], [1.5, 0.5], [1.0, 0.5000001]],
)
spec(
    "fold_back",
    "folds back",
    type="polyline",
    points=[[0.5, 0.5], [1.5, 0.5], [1.0, 0.5], [1.0, 1.0]],
)
spec("figure_eight", "intersects", type="polyline", points=EIGHT)
spec("bowtie", "intersects", type="polyline", points=BOWTIE)
spec("near_touching_lobes", "nearly touches", type="polyline", points=NEAR_TOUCH)
spec("tiny_triangle", "curvature", type="polyline", points=[[1.0, 1.0], [1.02, 1.0], [1.01, 1.02]])
spec("outside_arena", "arena", type="polyline", points=[[2.5, 0.5], [3.5, 0.5], [3.0, 1.0]])
spec("outside_margin", "arena", type="polyline", points=[[0.01, 0.5], [1.5, 0.5], [1.0, 1.0]])
spec(
    "negative_coords", "arena", type="polyline", points=[[-1.0, -1.0], [-0.5, -1.0], [-0.75, -0.5]]
)
spec(
    "millimetre_units",
    "arena",
    type="polyline",
    points=[[500, 500], [1500, 500], [1500, 1000], [500, 1000]],
)

# ---------------------------------------------------------------- JSON: B-splines
spec("bspline_no_points", "exactly one", type="bspline")
spec("bspline_both", "exactly one", type="bspline", control_points=SQUARE, points=SQUARE)
spec("bspline_too_few", "at least", type="bspline", control_points=SQUARE[:3])
spec("bspline_degree_zero", "degree", type="bspline", control_points=SQUARE, degree=0)
spec("bspline_degree_big", "degree", type="bspline", control_points=SQUARE, degree=9)
spec("bspline_degree_float", "degree", type="bspline", control_points=SQUARE, degree=2.5)
spec("bspline_degree_string", "degree", type="bspline", control_points=SQUARE, degree="3")
spec(
    "bspline_degree_too_high_for_points",
    "at least",
    type="bspline",
    control_points=SQUARE,
    degree=5,
)
spec(
    "bspline_huge",
    "exceeds",
    type="bspline",
    control_points=[[0.5, 0.5], [1e300, 0.5], [1.5, 1.0], [0.5, 1.0]],
)
raw_json(
    "bspline_nan",
    '{"type": "bspline", "control_points": [[0.5, 0.5], [NaN, 0.5], [1.5, 1.0], [0.5, 1.0]]}',
    "non-finite",
)
raw_json(
    "bspline_1e999",
    '{"type": "bspline", "points": [[0.5, 0.5], [1e999, 0.5], [1.5, 1.0], [0.5, 1.0]]}',
    "non-finite",
)
spec(
    "bspline_duplicate",
    "duplicate",
    type="bspline",
    control_points=[[0.5, 0.5], [1.5, 0.5], [1.5, 0.5], [1.5, 1.0], [0.5, 1.0]],
)
spec("bspline_figure_eight", "intersects", type="bspline", control_points=EIGHT[::2])
spec("bspline_interp_figure_eight", "intersects", type="bspline", points=EIGHT[::2])
spec(
    "bspline_collinear",
    "folds back",
    type="bspline",
    control_points=[[0.5, 0.5], [1.0, 0.5], [1.5, 0.5], [1.2, 0.5]],
)
spec(
    "bspline_tight_bend",
    "curvature",
    type="bspline",
    control_points=[[0.5, 0.5], [1.5, 0.5], [1.5, 0.52], [0.5, 0.52], [0.4, 0.51]],
)
spec("bspline_outside", "arena", type="bspline", control_points=[[x + 5, y] for x, y in SQUARE])
spec("bspline_near_touch", "nearly touches", type="bspline", control_points=DUMBBELL)

# ---------------------------------------------------------------- JSON: circles, built-ins
spec("circle_tiny", "curvature", type="circle", center=[1.0, 0.75], radius=0.02)
spec("circle_outside", "arena", type="circle", center=[3.0, 3.0], radius=0.3)
spec("circle_too_big", "arena", type="circle", center=[1.0, 0.75], radius=0.8)
spec("circle_negative", "radius", type="circle", radius=-0.4)
spec("circle_zero", "radius", type="circle", radius=0)
spec("circle_string", "radius", type="circle", radius="0.4")
spec("circle_center_short", "center", type="circle", center=[1.0], radius=0.4)
spec("circle_center_text", "center", type="circle", center="middle", radius=0.4)
spec("ellipse_axes_negative", "semi_axes", type="ellipse", semi_axes=[0.5, -0.2])
spec("ellipse_thin", "curvature", type="ellipse", semi_axes=[0.7, 0.1])
spec(
    "rounded_rectangle_corner",
    "corner_radius",
    type="rounded_rectangle",
    size=[1.0, 0.6],
    corner_radius=0.4,
)
spec("builtin_unknown", "unknown built-in", type="builtin", name="moebius")
spec("builtin_no_name", "name", type="builtin")
spec(
    "builtin_unknown_param",
    "unknown parameter",
    type="builtin",
    name="circle",
    params={"colour": "red"},
)
spec("builtin_params_list", "params", type="builtin", name="circle", params=[0.4])
spec("builtin_bad_param", "radius", type="builtin", name="circle", params={"radius": "big"})
spec("builtin_tiny", "curvature", type="builtin", name="circle", params={"radius": 0.01})
spec(
    "builtin_flower_amplitude",
    "amplitude",
    type="builtin",
    name="flower",
    params={"amplitude": 0.6},
)
spec("builtin_flower_petals", "petals", type="builtin", name="flower", params={"petals": 2.5})
spec(
    "builtin_flower_sharp",
    "curvature",
    type="builtin",
    name="flower",
    params={"petals": 12, "amplitude": 0.1},
)

# ---------------------------------------------------------------- JSON: implicit expressions
UNSAFE = {
    "import": ("__import__('os').system('echo hacked')", "not allowed"),
    "attribute": ("x.real + y", "attribute"),
    "lambda": ("(lambda: 1)() + x", "not allowed"),
    "subscript": ("x[0] + y", "subscript"),
    "open_call": ("open('/etc/passwd') + x", "open"),
    "eval_call": ("eval('x') + y", "eval"),
    "generator": ("sum(x for x in y)", "sum"),
    "conditional": ("x if y else 1", "ifexp"),
    "compare": ("x < y", "compare"),
    "boolean": ("x and y", "boolop"),
    "dict": ("{} or x", "boolop"),
    "string_const": ("'a' * x", "constant"),
    "complex_const": ("1j * x + y", "constant"),
    "true_const": ("True + x", "constant"),
    "matmul": ("x @ y", "matmult"),
    "floordiv": ("x // y", "floordiv"),
    "modulo": ("x % y", "mod"),
    "bitxor": ("x ^ y", "bitxor"),
    "invert": ("~x + y", "invert"),
    "unknown_name": ("z + x", "unknown name"),
    "dunder_name": ("__builtins__ + x", "unknown name"),
    "sqrt_two_args": ("sqrt(x, y)", "arguments"),
    "min_one_arg": ("min(x) + y", "arguments"),
    "keyword_arg": ("sin(x=1) + y", "keyword"),
    "walrus": ("(z := x) + y", "namedexpr"),
    "starred": ("max(*x)", "starred"),
    "syntax_error": ("x +* y", "syntax"),
    "unbalanced": ("(x + y", "syntax"),
    "statement": ("import os", "syntax"),
    "empty": ("", "empty"),
    "blank": ("   ", "empty"),
    "no_xy": ("pi - 3", "neither"),
    "too_long": ("x + " * 5000 + "y", "characters"),
    "deep_unary": ("-" * 3000 + "x + y", "nested"),
    "power_tower": ("(x-1)**2 + (y-0.75)**2 - 0.16 + 10**10**10", "exponent"),
    "huge_exponent": ("x**1e300 + y", "exponent"),
    "literal_400_digits": ("x + y - " + "1" * 400, "constant"),
    "literal_5000_digits": ("x + y - " + "1" * 5000, "digits"),
    "literal_1e400": ("x + y - 1e400", "constant"),
    "many_operations": ("(x-1)**2 + (y-0.75)**2 - 0.16" + " + 0*sin(x)" * 880, "operations"),
}
for key, (expression, word) in UNSAFE.items():
    spec(f"expr_{key}", word, type="implicit", expression=expression)
spec("expr_not_string", "string", type="implicit", expression=["x", "y"])
spec("expr_missing", "expression", type="implicit")
spec("implicit_no_curve", "exactly one", type="implicit", expression="x**2 + y**2 + 1")
spec(
    "implicit_two_circles",
    "exactly one",
    type="implicit",
    expression="min((x-0.5)**2 + (y-0.75)**2 - 0.04, (x-1.5)**2 + (y-0.75)**2 - 0.04)",
)
spec("implicit_open_line", "not closed", type="implicit", expression="x - 1")
spec("implicit_nan_region", "not finite", type="implicit", expression="sqrt(x - 1) - 0.2")
spec("implicit_division_by_zero", "not finite", type="implicit", expression="1 / (x - 1) - 5")
spec("implicit_overflow", "not finite", type="implicit", expression="exp(1000 * x) - 1")
spec(
    "implicit_lemniscate",
    "zero",
    type="implicit",
    expression="((x-1)**2 + (y-0.75)**2)**2 - 2 * 0.3025 * ((x-1)**2 - (y-0.75)**2)",
)
spec("implicit_tiny", "curvature", type="implicit", expression="(x-1)**2 + (y-0.75)**2 - 0.0004")
spec(
    "implicit_bounds_short",
    "bounds",
    type="implicit",
    expression="(x-1)**2 + (y-0.75)**2 - 0.16",
    bounds=[0, 0, 2],
)
spec(
    "implicit_bounds_inverted",
    "bounds",
    type="implicit",
    expression="(x-1)**2 + (y-0.75)**2 - 0.16",
    bounds=[2, 0, 0, 1.5],
)
spec(
    "implicit_bounds_text",
    "bounds",
    type="implicit",
    expression="(x-1)**2 + (y-0.75)**2 - 0.16",
    bounds="arena",
)
spec(
    "implicit_resolution_small",
    "resolution",
    type="implicit",
    expression="(x-1)**2 + (y-0.75)**2 - 0.16",
    resolution=3,
)
spec(
    "implicit_resolution_huge",
    "resolution",
    type="implicit",
    expression="(x-1)**2 + (y-0.75)**2 - 0.16",
    resolution=10**9,
)
spec(
    "implicit_resolution_too_costly",
    "resolution",
    type="implicit",
    expression="(x-1)**2 + (y-0.75)**2 - 0.16" + " + 0*sin(x)" * 50,
    resolution=2000,
)
spec(
    "implicit_resolution_float",
    "resolution",
    type="implicit",
    expression="(x-1)**2 + (y-0.75)**2 - 0.16",
    resolution=100.5,
)


# ---------------------------------------------------------------- huge integers, repeated keys
BIG = "1" + "0" * 400  # a JSON integer beyond the float range (int -> float overflows)
LONG = "1" * 5000  # beyond Python's 4300-digit limit for int(str)
CIRCLE_AT = '{"type": "circle", "radius": @}'
CIRCLE_SPACING_AT = '{"type": "circle", "radius": 0.4, "spacing": @}'
raw_json("spacing_huge_int", CIRCLE_SPACING_AT.replace("@", BIG), "spacing")
raw_json("spacing_5000_digits", CIRCLE_SPACING_AT.replace("@", LONG), "spacing")
raw_json("radius_huge_int", CIRCLE_AT.replace("@", BIG), "radius")
raw_json("radius_negative_huge_int", CIRCLE_AT.replace("@", "-" + BIG), "radius")
raw_json(
    "builtin_param_huge_int",
    '{"type": "builtin", "name": "flower", "params": {"amplitude": @}}'.replace("@", BIG),
    "amplitude",
)
raw_json(
    "ellipse_angle_huge_int",
    '{"type": "ellipse", "semi_axes": [0.5, 0.3], "angle": @}'.replace("@", BIG),
    "angle",
)
raw_json(
    "polyline_coordinate_huge_int",
    '{"type": "polyline", "points": [[@, 0.5], [1.5, 0.5], [1.0, 1.0]]}'.replace("@", BIG),
    "coordinate",
)
raw_json(
    "implicit_bounds_huge_int",
    '{"type": "implicit", "expression": "(x-1)**2 + (y-0.75)**2 - 0.16",'
    ' "bounds": [0, 0, @, 1.5]}'.replace("@", BIG),
    "bounds",
)
raw_json(
    "speed_profile_huge_int",
    '{"type": "circle", "radius": 0.4, "speed_profile": [[0, @]]}'.replace("@", BIG),
    "speed_profile",
)
raw_json("degree_5000_digits", json.dumps({"type": "bspline", "points": SQUARE, "degree": 0})
         .replace('"degree": 0', '"degree": ' + LONG), "degree")
spec(
    "builtin_spacing_twice",
    "spacing",
    type="builtin",
    name="circle",
    spacing=0.2,
    params={"spacing": 0.3},
)
spec("name_too_long", "name", type="circle", name="c" * 1000)
spec("builtin_name_in_params", "name", type="builtin", name="circle", params={"name": "x"})
spec(
    "builtin_profile_twice",
    "speed_profile",
    type="builtin",
    name="circle",
    speed_profile="density",
    params={"speed_profile": "density"},
)


# ---------------------------------------------------------------- CSV
def csv_rows(rows: list[list[float]]) -> str:
    return "".join(f"{x!r},{y!r}\n" for x, y in rows)


add("csv_empty.csv", b"", "empty")
add("csv_header_only.csv", "x,y\n", "at least")
add("csv_two_points.csv", "x,y\n0.5,0.5\n1.5,0.5\n", "at least")
add("csv_three_columns.csv", "0.5,0.5,0\n1.5,0.5,0\n1.0,1.0,0\n", "columns")
add("csv_one_column.csv", "0.5\n1.5\n1.0\n", "columns")
add("csv_text_cell.csv", "x,y\n0.5,0.5\n1.5,abc\n1.0,1.0\n", "not a number")
add("csv_nan.csv", "0.5,0.5\n1.5,nan\n1.0,1.0\n", "non-finite")
add("csv_inf.csv", "0.5,0.5\ninf,0.5\n1.0,1.0\n", "non-finite")
add("csv_huge.csv", "0.5,0.5\n1e300,0.5\n1.0,1.0\n", "exceeds")
add("csv_semicolon.csv", "0.5;0.5\n1.5;0.5\n1.0;1.0\n", "columns")
add("csv_figure_eight.csv", csv_rows(EIGHT), "intersects")
add("csv_bowtie.csv", csv_rows(BOWTIE), "intersects")
add("csv_duplicate.csv", csv_rows([[0.5, 0.5], [1.5, 0.5], [1.5, 0.5], [1.0, 1.0]]), "duplicate")
add("csv_collinear.csv", csv_rows([[0.5, 0.5], [1.0, 0.5], [1.5, 0.5], [1.2, 0.5]]), "folds back")
add("csv_near_touch.csv", csv_rows(NEAR_TOUCH), "nearly touches")
add("csv_outside.csv", csv_rows([[x + 3, y] for x, y in SQUARE]), "arena")
add("csv_tiny.csv", csv_rows(circle_points(1.0, 0.75, 0.02)), "curvature")
add("csv_latin1.csv", "x,y,é\n".encode("latin-1") + b"0.5,0.5\n", "utf-8")
add("csv_binary.csv", bytes(rng.randrange(256) for _ in range(300)), "utf-8")
add("csv_header_late.csv", "0.5,0.5\nx,y\n1.5,0.5\n1.0,1.0\n", "not a number")
add("csv_truncated.csv", "0.5,0.5\n1.5,0.5\n1.0,", "not a number")


# ---------------------------------------------------------------- SVG
def svg(d: str | None, extra: str = "", viewbox: str = "0 0 2000 1500") -> str:
    path = "<path/>" if d is None else f'<path d="{d}"/>'
    return f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="{viewbox}">{extra}{path}</svg>'


add("svg_empty.svg", b"", "empty")
add("svg_not_xml.svg", "this is not svg at all", "xml")
add("svg_truncated.svg", svg("M 500 500 L 1500 500 L 1000 1000 Z")[:60], "xml")
add(
    "svg_no_path.svg",
    '<svg xmlns="http://www.w3.org/2000/svg"><rect width="5" height="5"/></svg>',
    "no <path>",
)
add("svg_path_no_d.svg", svg(None), "'d'")
add("svg_empty_d.svg", svg(""), "'d'")
add("svg_open.svg", svg("M 500 500 L 1500 500 L 1000 1000"), "open")
add("svg_open_curve.svg", svg("M 500 500 C 800 100 1200 100 1500 500 S 1200 1200 900 1000"), "open")
add("svg_garbage_d.svg", svg("M 1 2 Q"), "path data")
add("svg_letters_d.svg", svg("hello world"), "path data")
add("svg_nan_d.svg", svg("M nan 500 L 1500 500 L 1000 1000 Z"), "path data")
add("svg_huge.svg", svg("M 500 500 L 1e300 500 L 1000 1000 Z"), "exceeds")
add("svg_inf.svg", svg("M 500 500 L 1e999 500 L 1000 1000 Z"), "non-finite")
add(
    "svg_two_subpaths.svg",
    svg("M 500 500 L 900 500 L 700 800 Z M 1100 500 L 1500 500 L 1300 800 Z"),
    "subpath",
)
add("svg_bowtie.svg", svg("M 400 400 L 1600 1100 L 1600 400 L 400 1100 Z"), "intersects")
add(
    "svg_figure_eight.svg",
    svg("M 1000 750 C 1300 300 1700 700 1000 750 C 300 800 700 1200 1000 750 Z"),
    "",
)
add("svg_line_back.svg", svg("M 500 500 L 1500 500 Z"), "")
add("svg_tiny.svg", svg("M 1000 750 A 10 10 0 1 1 1020 750 A 10 10 0 1 1 1000 750 Z"), "curvature")
add("svg_outside.svg", svg("M 5000 500 L 6000 500 L 5500 1000 Z"), "arena")
add(
    "svg_entity_bomb.svg",
    '<?xml version="1.0"?><!DOCTYPE lolz [<!ENTITY lol "lol">'
    '<!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">]><svg><path d="&lol2;"/></svg>',
    "doctype",
)
add(
    "svg_latin1.svg",
    svg("M 500 500 L 1500 500 L 1000 1000 Z", extra="<title>café</title>").encode("latin-1"),
    "utf-8",
)
add("svg_binary.svg", bytes(rng.randrange(256) for _ in range(400)), "utf-8")
add(
    "svg_near_touch.svg",
    svg("M " + " L ".join(f"{x * 1000:g} {1500 - y * 1000:g}" for x, y in NEAR_TOUCH) + " Z"),
    "nearly touches",
)
# Each curved segment would need up to the vertex cap: the total is checked before any sampling.
for kind, seg in (("quad", "Q 100000 100000 200000 0 Q 100000 100000 0 0"),
                  ("cubic", "C 50000 90000 150000 90000 200000 0 C 150000 90000 50000 90000 0 0"),
                  ("arc", "A 100000 100000 0 0 1 200000 0 A 100000 100000 0 0 0 0 0")):
    add(f"svg_{kind}_bomb.svg", svg("M 0 0 " + " ".join([seg] * 200) + " Z"), "vertices")
SQUARE_D = "M 500 500 L 1500 500 L 1500 1000 L 500 1000 Z"
add(  # the translation moves it out of the arena: ignoring it would accept a wrong curve
    "svg_transform_outside.svg",
    svg(None).replace("<path/>", f'<g transform="translate(5000 0)"><path d="{SQUARE_D}"/></g>'),
    "arena",
)
add(
    "svg_transform_scaled_outside.svg",
    svg(None).replace("<path/>", f'<path transform="scale(3)" d="{SQUARE_D}"/>'),
    "arena",
)
add(
    "svg_transform_invalid.svg",
    svg(None).replace("<path/>", f'<path transform="rotate(abc)" d="{SQUARE_D}"/>'),
    "transform",
)
add(
    "svg_transform_singular.svg",
    svg(None).replace("<path/>", f'<g transform="scale(1 0)"><path d="{SQUARE_D}"/></g>'),
    "transform",
)
add(
    "svg_css_transform.svg",
    svg(None).replace("<path/>", f'<path style="transform: rotate(9deg)" d="{SQUARE_D}"/>'),
    "transform",
)
add(
    "svg_nested_svg.svg",
    svg(None).replace("<path/>", f'<svg x="3000"><path d="{SQUARE_D}"/></svg>'),
    "nested",
)
spec("svg_spec_missing_file", "cannot read", type="svg", path="does_not_exist.svg")
spec("svg_spec_directory", "regular file", type="svg", path=".")
spec("svg_spec_scale_huge_int", "scale", type="svg", path="svg_open.svg", scale=10**400)
spec("svg_spec_bad_scale", "scale", type="svg", path="svg_open.svg", scale=-1)
spec("svg_spec_path_number", "path", type="svg", path=3)


def main() -> None:
    if OUT.exists():
        shutil.rmtree(OUT)
    OUT.mkdir(parents=True)
    for name, content in files.items():
        (OUT / name).write_bytes(content)
    (OUT / "MANIFEST.json").write_text(
        json.dumps(expect, indent=1, sort_keys=True) + "\n", encoding="utf-8"
    )
    print(f"wrote {len(files)} files to {OUT}")


if __name__ == "__main__":
    main()
