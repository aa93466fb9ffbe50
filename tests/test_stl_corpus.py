"""A malformed-input corpus for the STL package, run in process.

Formula texts go through ``parse``, spec files through ``load_spec``, tables through
``spec_from_dict`` and trajectory files and command lines through ``stl check``'s ``main(argv)``.
Each case asserts either a clean SpecError (exit 2 from the CLI) whose message names the culprit
(the line and column for formula text, the key for TOML, the file for files) or a correct
result. None may raise anything else: no RecursionError, UnicodeDecodeError or traceback.
"""
from pathlib import Path

import numpy as np
import pytest

from stt_rl.stl import (
    MAX_DEPTH, MAX_SAMPLES, Always, And, Ball, Box, Eventually, Not, SpecError, Until, box,
    load_spec, parse, robustness, samples_needed, spec_from_dict, var,
)
from stt_rl.stl.cli import main as cli_main

DATA = Path(__file__).parent / "data"
SAMPLES = Path(__file__).parent.parent / "experiments" / "samples"
VARS = ("x", "y", "theta")
REGIONS = {"S": box(x=(0, 30), y=(0, 20)), "G": box(x=(1, 2), y=(1, 2)),
           "Z": Box((("z", 0.0, 1.0),))}


def _col_of(text: str, needle: str, nth: int = 0) -> int:
    """1-based column of the nth occurrence of needle in a one-line text."""
    i = -1
    for _ in range(nth + 1):
        i = text.index(needle, i + 1)
    return i + 1


# --------------------------------------------------------------------------- formula text

BOMB_PARENS = "(" * 150 + "x >= 1" + ")" * 150
BOMB_NOT = "!" * 5000 + "x >= 1"
BOMB_G = "G[0,1]" * 2000 + " x >= 1"
BOMB_F = "F[0:1]" * 101 + " x >= 1"
BOMB_UNTIL = "x >= 1" + " U[0,1] y >= 1" * 150
BOMB_IMPLIES = " -> ".join(["x >= 1"] * 150)
BOMB_ARITH = "(" * 150 + "x" + ")" * 150 + " >= 1"
BOMB_ABS = "abs(" * 150 + "x" + ")" * 150 + " <= 1"
BOMB_OPEN = "(" * 100_000
BOMB_MIXED = "G[0,1] (" * 120 + "x >= 1" + ")" * 120

# (text, message fragment, line, column)
FORMULA_ERRORS = [
    # where a formula should start
    ("", "expected a formula, found end of input", 1, 1),
    ("   ", "expected a formula, found end of input", 1, 4),
    (")", "expected a formula", 1, 1),
    ("& x >= 1", "expected a formula", 1, 1),
    ("-> x >= 1", "expected a formula", 1, 1),
    ("U[0,1] x >= 1", "expected a formula", 1, 1),
    ("]", "expected a formula", 1, 1),
    ("!", "expected a formula, found end of input", 1, 2),
    ("G[0,1]", "expected a formula, found end of input", 1, 7),
    ("F[0,1] & x >= 1", "expected a formula", 1, 8),
    ("x >= 1 &", "expected a formula, found end of input", 1, 9),
    ("x >= 1 | ", "expected a formula, found end of input", 1, 10),
    ("x >= 1 -> ", "expected a formula", 1, 11),
    ("x >= 1 & & y >= 1", "expected a formula", 1, 10),
    ("x >= 1 U[0,1]", "expected a formula, found end of input", 1, 14),
    ("true false", "expected an operator (& | -> U R) or end of input, found 'false'", 1, 6),
    ("x > 1 y > 2", "expected an operator (& | -> U R) or end of input, found 'y'", 1, 7),
    # intervals
    ("G x > 1", "expected an interval '[a,b]' after 'G'", 1, 3),
    ("x >= 1 U y > 2", "expected an interval '[a,b]' after 'U'", 1, 10),
    ("x >= 1 R y > 2", "expected an interval '[a,b]' after 'R'", 1, 10),
    ("always x >= 1", "expected an interval '[a,b]' after 'G'", 1, 8),
    ("G[", "expected a number for the start of the interval, found end of input", 1, 3),
    ("G[0", "expected ',' or ':' between the two ends", 1, 4),
    ("G[0,", "expected a number for the end of the interval, found end of input", 1, 5),
    ("G[0,1", "expected ']' to close the interval", 1, 6),
    ("G[0 1] x > 0", "expected ',' or ':' between the two ends", 1, 5),
    ("G[0;1] x > 0", "unexpected character ';'", 1, 4),
    ("G[1:] x >= 1", "expected a number for the end of the interval, found ']'", 1, 5),
    ("G[:1] x >= 1", "expected a number for the start of the interval, found ':'", 1, 3),
    ("G[,1] x >= 1", "expected a number for the start of the interval, found ','", 1, 3),
    ("G[] x >= 1", "expected a number for the start of the interval, found ']'", 1, 3),
    ("G[2,1] x > 0", "the start must not exceed the end", 1, 2),
    ("G[2:1] x > 0", "interval [2,1]: the start must not exceed the end", 1, 2),
    ("F[5s:1s] x > 0", "interval [5,1]: the start must not exceed the end", 1, 2),
    ("G[-1,2] x > 0", "the start must be >= 0", 1, 2),
    ("G[-1:2] x > 0", "the start must be >= 0", 1, 2),
    ("G[0,y] x > 0", "expected a number for the end of the interval, found an expression", 1, 5),
    ("G[0,1e30] x > 0", "the end is out of range: times must lie in [0, 1e6] s", 1, 2),
    ("G[0:2e6s] x > 0", "the end is out of range", 1, 2),
    ("G[0,1e400] x > 0", "number 1e400 is out of range", 1, 5),
    ("G[0,inf] x > 0", "'inf' is not allowed: numbers must be finite", 1, 5),
    ("G[nan,1] x > 0", "'nan' is not allowed", 1, 3),
    ("G[0, 5 deg] x > 0", "'deg' is an angle", 1, 8),
    ("G[0:5 m] x > 0", "expected ']' to close the interval, found 'm'", 1, 7),
    ("G[0:5s:6] x > 0", "expected ']' to close the interval, found ':'", 1, 7),
    ("G[0,1,2] x > 0", "expected ']' to close the interval, found ','", 1, 6),
    ("G[0,1]] x > 0", "expected a formula", 1, 7),
    ("x >= 1 U[0:1 y >= 1", "expected ']' to close the interval, found 'y'", 1, 14),
    ("x >= 1 U[0,1)", "expected ']' to close the interval, found ')'", 1, 13),
    # comparisons and arithmetic
    ("x", "expected a comparison operator", 1, 2),
    ("3", "expected a comparison operator (>=, >, <=, <) after the number", 1, 2),
    ("x >", "expected a number or a variable, found end of input", 1, 4),
    ("x == 1", "'==' is not supported", 1, 3),
    ("x != 1", "'!=' is not supported", 1, 3),
    ("x = 1", "'=' is not supported", 1, 3),
    ("x => 1", "'=' is not supported", 1, 3),
    ("1 < x > 0", "a chained comparison must go one way", 1, 7),
    ("1 <= x <= 2 <= 3", "at most two operators", 1, 13),
    ("x*y > 1", "product of two variables is not linear", 1, 2),
    ("x/y > 1", "division by a variable is not linear", 1, 2),
    ("x/0 > 1", "division by zero", 1, 2),
    ("x >= G", "expected a number or a variable, found 'G'", 1, 6),
    ("x >= true", "expected a number or a variable, found the keyword 'true'", 1, 6),
    ("x >= in", "found the keyword 'in'", 1, 6),
    ("x <= inf", "'inf' is not allowed: numbers must be finite", 1, 6),
    ("x <= -Infinity", "'Infinity' is not allowed", 1, 7),
    ("x <= NaN", "'NaN' is not allowed", 1, 6),
    ("x <= 1e39", "number 1e39 is out of range: numbers must be finite, with |v| <= 3.4e38",
     1, 6),
    ("x >= -1e39", "number 1e39 is out of range", 1, 7),
    ("x <= 1e400", "number 1e400 is out of range", 1, 6),
    ("x <= 1e38 * 10", "comparison bound: 1e+39 is out of range", 1, 3),
    ("1e20 * 1e20 * x >= 1", "coefficient of x: 1e+40 is out of range", 1, 17),
    ("abs(x) + 1 < 2", "abs(...) cannot be added to", 1, 8),
    ("2 * abs(x) < 2", "abs(...) cannot be scaled", 1, 3),
    ("-abs(x) <= 1", "abs(...) cannot be negated", 1, 1),
    ("abs(x) <= y", "abs(...) can only be compared with a constant", 1, 8),
    ("abs(x) <= abs(y)", "abs(...) can only be compared with a constant", 1, 8),
    ("abs(abs(x)) <= 1", "nested abs(...) is not linear", 1, 5),
    ("abs(x <= 1", "expected ')' to close 'abs(' at column 4", 1, 7),
    ("abs x <= 1", "expected '(' after 'abs'", 1, 5),
    ("(x + 1 >= 2", "expected ')' to close the '(' at column 1", 1, 12),
    # names
    ("z >= 1", "unknown variable 'z' (variables: x, y, theta)", 1, 1),
    ("x >= 1 & q <= 2", "unknown variable 'q'", 1, 10),
    ("in(Q)", "unknown region 'Q' (regions: G, S, Z)", 1, 4),
    ("in(Z)", "region 'Z' reads z, which are not among the variables (x, y, theta)", 1, 4),
    ("in S", "expected '(' after 'in'", 1, 4),
    ("in(S", "expected ')' to close 'in('", 1, 5),
    ("!" * 101 + "x >= 1", "nested more than 100 levels deep", 1, 1),
    ("in()", "expected a region name, found ')'", 1, 4),
    ("in(1)", "expected a region name", 1, 4),
    # characters
    ("x $ 1", "unexpected character '$'", 1, 3),
    ("x >= 1 # a comment", "unexpected character '#'", 1, 8),
    ("\u03b8 >= 1", "unexpected character '\u03b8'", 1, 1),
    ("x >= 1;", "unexpected character ';'", 1, 7),
    ("x >= 1\x00", "unexpected character '\\x00'", 1, 7),
    # parentheses and positions over several lines
    ("(x > 1", "expected ')' to close the '(' at column 1", 1, 7),
    ("x > 1)", "unbalanced ')'", 1, 6),
    ("((x > 1)", "expected ')' to close the '(' at column 1", 1, 9),
    ("x >= 1 &\n  (y <= ", "expected a number or a variable, found end of input", 2, 9),
    ("x >= 1\n& y >= 2\n& G[3,1] y >= 0", "the start must not exceed the end", 3, 4),
    # depth bombs: a clean error at the place where the limit is passed
    (BOMB_PARENS, "too many nested parentheses: more than 100 levels (the limit)", 1, 101),
    (BOMB_ARITH, "too many nested parentheses: more than 100 levels", 1, 101),
    (BOMB_OPEN, "too many nested parentheses", 1, 101),
    (BOMB_ABS, "too many nested parentheses", 1, 4 * 100 + 4),
    (BOMB_NOT, "the formula is nested more than 100 levels deep (the limit)", 1, 5000 - 100),
    (BOMB_G, "nested more than 100 levels deep", 1, 6 * (2000 - 100) + 1),
    (BOMB_F, "nested more than 100 levels deep", 1, 7),  # the second F makes level 101
    (BOMB_UNTIL, "nested more than 100 levels deep", 1, _col_of(BOMB_UNTIL, "U", 99)),
    (BOMB_IMPLIES, "nested more than 100 levels deep", 1, _col_of(BOMB_IMPLIES, "->", 49)),
    (BOMB_MIXED, "too many nested parentheses", 1, _col_of(BOMB_MIXED, "(", 100)),
]


@pytest.mark.parametrize("text,message,line,col", FORMULA_ERRORS,
                         ids=[repr(t[:24]) for t, *_ in FORMULA_ERRORS])
def test_formula_error(text, message, line, col):
    with pytest.raises(SpecError) as ei:
        parse(text, variables=VARS, regions=REGIONS)
    e = ei.value
    assert message in e.message, e.message
    assert (e.line, e.col) == (line, col), str(e)
    assert f"line {line}, column {col}" in str(e).splitlines()[0]


x, y = var("x"), var("y")
P = x >= 1

# (text, the formula it must parse to)
FORMULA_RESULTS = [
    ("G[0:5] x >= 1", Always(0, 5, P)),
    ("F[1.5:2] x >= 1", Eventually(1.5, 2, P)),
    ("x >= 1 U[0:3] y >= 2", Until(0, 3, P, y >= 2)),
    ("G[0s:5s] x >= 1", Always(0, 5, P)),
    ("G[500ms:2s] x >= 1", Always(0.5, 2, P)),
    ("G[0 s : 1500 us] x >= 1", Always(0, 1.5e-3, P)),
    ("G[0:2ns] x >= 1", Always(0, 2e-9, P)),
    ("always[0:5] x >= 1", Always(0, 5, P)),
    ("G[0:5] G[1,2] x >= 1", Always(0, 5, Always(1, 2, P))),
    ("G[0:2*500ms] x >= 1", Always(0, 1, P)),
    ("!" * 100 + "x >= 1", None),  # 100 negations: depth 100, the limit
    ("!!x >= 1", Not(Not(P))),
    ("(" * 100 + "x >= 1" + ")" * 100, P),
    ("(" * 100 + "x" + ")" * 100 + " >= 1", P),
    ("-" * 1000 + "x >= 1", P),  # unary signs are a loop: any number of them
    ("x <= 3.4e38", x <= 3.4e38),
    ("x >= 1e-300", x >= 1e-300),
    ("G[0,1e6] x >= 1", Always(0, 1e6, P)),
    ("x >= 1" + " & x >= 1" * 5000, And((P,) * 5001)),  # flat: depth 2, however long
    ("s >= 1 & G[0,1s] s >= 2", None),  # 's' is a variable outside an interval
]


@pytest.mark.parametrize("text,expected", FORMULA_RESULTS,
                         ids=[repr(t[:24]) for t, _ in FORMULA_RESULTS])
def test_formula_result(text, expected):
    names = VARS + ("s",)
    f = parse(text, variables=names, regions=REGIONS)
    if expected is not None:
        assert f == expected
    assert f.depth <= MAX_DEPTH and f.signal_variables == names
    assert parse(str(f), variables=names, regions=REGIONS) == f


def test_depth_limit_exactly():
    """The limit is 100 levels: 99 G's over an atom pass, 100 do not (depth counts the atom)."""
    assert parse("G[0,1]" * 99 + " x >= 1").depth == MAX_DEPTH
    with pytest.raises(SpecError, match="more than 100 levels"):
        parse("G[0,1]" * 100 + " x >= 1")
    with pytest.raises(ValueError, match="more than 100 levels"):  # the builder too
        f = P
        for _ in range(MAX_DEPTH):
            f = Always(0, 1, f)


# (kwargs of parse, message fragment, key)
API_ERRORS = [
    (dict(regions={"A": {"x": [1, 0]}}), "empty interval [1, 0] for x in region A", "regions.A.x"),
    (dict(regions={"A": {"q": [0, 1]}}), "unknown variable 'q'", "regions.A.q"),
    (dict(regions={"A": {"center": {"x": 0}}}), "needs both 'center' and 'radius'", "regions.A"),
    (dict(regions={"A": {"radius": 1.0}}), "'center' is missing", "regions.A"),
    (dict(regions={"A": {"center": {"x": 0}, "radius": 0}}), "radius must be > 0",
     "regions.A.radius"),
    (dict(regions={"A": {"center": {"x": 0}, "radius": -1}}), "radius must be > 0",
     "regions.A.radius"),
    (dict(regions={"A": {"center": {"q": 0}, "radius": 1}}), "unknown variable 'q'",
     "regions.A.center.q"),
    (dict(regions={"A": {"center": {"x": 0}, "radius": 1, "x": [0, 1]}}),
     "a ball has only 'center' and 'radius'", "regions.A"),
    (dict(regions={"A": {"center": [0, 1], "radius": 1}}), "ball center must be a table",
     "regions.A.center"),
    (dict(regions={"A": [0, 1]}), "a region is a table", "regions.A"),
    (dict(regions={"A": {}}), "a region is a table", "regions.A"),
    (dict(regions={"A": {"x": [0, "a"]}}), "expected a number, got str 'a'", "regions.A.x"),
    (dict(regions={"A": {"x": [0]}}), "expected [lo, hi] for x in region A", "regions.A.x"),
    (dict(regions={"A": {"x": [0, 1e300]}}), "1e+300 is out of range", "regions.A.x"),
    (dict(regions={"A": {"x": [float("-inf"), 1]}}), "-inf is out of range", "regions.A.x"),
    (dict(regions={"A": {"x": [float("nan"), 1]}}), "nan is not a number", "regions.A.x"),
    (dict(regions={"A": {"x": [True, 1]}}), "expected a number, got bool", "regions.A.x"),
    (dict(regions={"A": {"center": {"x": 1e39}, "radius": 1}}), "out of range",
     "regions.A.center.x"),
    (dict(regions={"1A": {"x": [0, 1]}}), "region name '1A' is not an identifier", "regions.1A"),
    (dict(regions=[("A", {"x": [0, 1]})]), "expected a table of regions", "regions"),
    (dict(variables="xy"), "expected a list of variable names, got the string 'xy'",
     "variables"),
    (dict(variables=["x", "x"]), "variable(s) listed twice: ['x']", "variables"),
    (dict(variables=["G", "x"]), "'G' is a reserved word", "variables"),
    (dict(variables=["x", "nan"]), "'nan' is a reserved word", "variables"),
    (dict(variables=[]), "expected a non-empty list of variable names", "variables"),
    (dict(variables=[1, 2]), "expected a non-empty list of variable names (strings)",
     "variables"),
    (dict(variables=["x y"]), "variable name 'x y' is not an identifier", "variables"),
    (dict(variables=3), "expected a non-empty list of variable names, got int", "variables"),
]


@pytest.mark.parametrize("kwargs,message,key", API_ERRORS,
                         ids=[m[:30] for _, m, _ in API_ERRORS])
def test_parse_arguments(kwargs, message, key):
    kwargs = {"variables": ("x", "y"), **kwargs}
    with pytest.raises(SpecError) as ei:
        parse("x >= 0", **kwargs)
    assert message in ei.value.message, str(ei.value)
    assert ei.value.key == key, str(ei.value)
    assert f"key '{key}'" in str(ei.value)


def test_parse_rejects_a_non_string():
    with pytest.raises(TypeError, match="formula text must be a str"):
        parse(b"x >= 1")


# --------------------------------------------------------------------------- spec files

MINI = """[spec]
variables = ["x", "y"]
horizon = 10.0
formula = "G[0,10] in(S) & F[5,10] in(B)"
[spec.initial]
x = [1, 2]
y = [1, 2]
[spec.regions]
S = { x = [0, 10], y = [0, 10] }
B = { center = { x = 5, y = 5 }, radius = 1.0 }
"""

# (replace this, with that, message fragment, key)
SPEC_ERRORS = [
    # every key, with the wrong type
    ('variables = ["x", "y"]', 'variables = "x"', "got the string 'x'", "spec.variables"),
    ('variables = ["x", "y"]', "variables = [1, 2]", "variable names (strings)", "spec.variables"),
    ('variables = ["x", "y"]', "variables = []", "non-empty list", "spec.variables"),
    ('variables = ["x", "y"]', "variables = { x = 1 }", "got dict", "spec.variables"),
    ('variables = ["x", "y"]', 'variables = ["x", "y", "inf"]', "reserved word",
     "spec.variables"),
    ("horizon = 10.0", 'horizon = "long"', "expected a number, got str 'long'", "spec.horizon"),
    ("horizon = 10.0", "horizon = true", "expected a number, got bool True", "spec.horizon"),
    ("horizon = 10.0", "horizon = [10]", "expected a number, got list", "spec.horizon"),
    ('formula = "G[0,10] in(S) & F[5,10] in(B)"', "formula = 3", "expected a string, got int",
     "spec.formula"),
    ('formula = "G[0,10] in(S) & F[5,10] in(B)"', 'formula = ["G"]',
     "expected a string, got list", "spec.formula"),
    ("S = { x = [0, 10], y = [0, 10] }", "S = 3", "a region is a table", "spec.regions.S"),
    ("S = { x = [0, 10], y = [0, 10] }", 'S = { x = "a" }', "expected [lo, hi] for x in region S",
     "spec.regions.S.x"),
    ("S = { x = [0, 10], y = [0, 10] }", "S = { x = [0] }", "expected [lo, hi]",
     "spec.regions.S.x"),
    ("S = { x = [0, 10], y = [0, 10] }", "S = { x = [0, 1, 2] }", "expected [lo, hi]",
     "spec.regions.S.x"),
    ("S = { x = [0, 10], y = [0, 10] }", 'S = { x = [0, "10"] }', "got str '10'",
     "spec.regions.S.x"),
    ("S = { x = [0, 10], y = [0, 10] }", "S = {}", "a region is a table", "spec.regions.S"),
    ("center = { x = 5, y = 5 }", "center = 3", "ball center must be a table",
     "spec.regions.B.center"),
    ("center = { x = 5, y = 5 }", 'center = { x = "a" }', "expected a number, got str",
     "spec.regions.B.center.x"),
    ("radius = 1.0", 'radius = "r"', "expected a number, got str", "spec.regions.B.radius"),
    ("radius = 1.0", "radius = [1]", "expected a number, got list", "spec.regions.B.radius"),
    ("[spec.initial]\nx = [1, 2]\ny = [1, 2]\n", "initial = 3\n", "got int", "spec.initial"),
    ("x = [1, 2]\ny = [1, 2]", 'x = "a"\ny = [1, 2]', "expected [lo, hi] for initial x",
     "spec.initial.x"),
    ("x = [1, 2]\ny = [1, 2]", "x = [1]\ny = [1, 2]", "expected [lo, hi]", "spec.initial.x"),
    ("x = [1, 2]\ny = [1, 2]", "x = [true, 2]\ny = [1, 2]", "got bool", "spec.initial.x"),
    ("[spec.initial]\nx = [1, 2]\ny = [1, 2]\n", 'initial = "B"\n', "must name a box region",
     "spec.initial"),
    ("[spec.initial]\nx = [1, 2]\ny = [1, 2]\n", 'initial = "Nope"\n', "(box regions: S)",
     "spec.initial"),
    # bad values
    ("S = { x = [0, 10]", "S = { x = [10, 0]", "empty interval [10, 0] for x in region S",
     "spec.regions.S.x"),
    ("radius = 1.0", "radius = 0", "radius must be > 0, got 0 (the ball is empty)",
     "spec.regions.B.radius"),
    ("radius = 1.0", "radius = -1.0", "radius must be > 0", "spec.regions.B.radius"),
    ("radius = 1.0", "radius = inf", "inf is out of range", "spec.regions.B.radius"),
    ("radius = 1.0", "radius = nan", "nan is not a number", "spec.regions.B.radius"),
    ("S = { x = [0, 10]", "S = { q = [0, 10]", "unknown variable 'q' (variables: x, y)",
     "spec.regions.S.q"),
    ("center = { x = 5, y = 5 }", "center = { x = 5, q = 5 }", "unknown variable 'q'",
     "spec.regions.B.center.q"),
    ("center = { x = 5, y = 5 }, radius = 1.0", "radius = 1.0", "'center' is missing",
     "spec.regions.B"),
    ("center = { x = 5, y = 5 }, radius = 1.0", "center = { x = 5, y = 5 }", "'radius' is missing",
     "spec.regions.B"),
    ("radius = 1.0 }", "radius = 1.0, x = [0, 1] }", "a ball has only 'center' and 'radius'",
     "spec.regions.B"),
    ("S = { x = [0, 10]", "S = { x = [0, 1e300]", "1e+300 is out of range: numbers must be finite",
     "spec.regions.S.x"),
    ("S = { x = [0, 10]", "S = { x = [-inf, 10]", "-inf is out of range", "spec.regions.S.x"),
    ("S = { x = [0, 10]", "S = { x = [nan, 10]", "nan is not a number", "spec.regions.S.x"),
    ("S = { x = [0, 10]", "S = { x = [0, 10000000000000000000000000000000000000000000]",
     "out of range", "spec.regions.S.x"),
    ("center = { x = 5", "center = { x = 1e39", "1e+39 is out of range",
     "spec.regions.B.center.x"),
    ("x = [1, 2]\ny", "x = [2, 1]\ny", "empty interval [2, 1] for initial x", "spec.initial.x"),
    ("x = [1, 2]\ny", "x = [1, 1e300]\ny", "out of range", "spec.initial.x"),
    ("x = [1, 2]\ny = [1, 2]", "x = [1, 2]\nq = [1, 2]", "unknown variable 'q' in the initial set",
     "spec.initial.q"),
    ("horizon = 10.0", "horizon = 0", "horizon must be > 0 and at most 1e6 seconds, got 0",
     "spec.horizon"),
    ("horizon = 10.0", "horizon = -1.0", "horizon must be > 0", "spec.horizon"),
    ("horizon = 10.0", "horizon = 1e30", "at most 1e6 seconds, got 1e+30", "spec.horizon"),
    ("horizon = 10.0", "horizon = inf", "inf is out of range", "spec.horizon"),
    ("horizon = 10.0", "horizon = nan", "nan is not a number", "spec.horizon"),
    ("horizon = 10.0", "horizon = 5.0", "horizon 5 s is shorter than the formula's horizon 10 s",
     "spec.horizon"),
    # names and keys
    ("horizon = 10.0", "horizon = 10.0\nhorizn = 3", "unknown key(s) ['horizn']; valid keys",
     "spec.horizn"),
    ("horizon = 10.0\n", "", "missing key 'horizon'", "spec.horizon"),
    ('variables = ["x", "y"]\n', "", "missing key 'variables'", "spec.variables"),
    ('formula = "G[0,10] in(S) & F[5,10] in(B)"\n', "", "missing key 'formula'", "spec.formula"),
    ("S = { x", "1S = { x", "region name '1S' is not an identifier", "spec.regions.1S"),
    ('variables = ["x", "y"]', 'variables = ["x", "x"]', "listed twice", "spec.variables"),
    ('variables = ["x", "y"]', 'variables = ["x", "y", "pi"]', "reserved word", "spec.variables"),
]


def _spec_file(tmp_path, text: str, name: str = "spec.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


@pytest.mark.parametrize("old,new,message,key", SPEC_ERRORS,
                         ids=[f"{k}:{m[:25]}" for _, _, m, k in SPEC_ERRORS])
def test_spec_file_error(old, new, message, key, tmp_path):
    assert old in MINI
    p = _spec_file(tmp_path, MINI.replace(old, new, 1))
    with pytest.raises(SpecError) as ei:
        load_spec(p)
    e = ei.value
    assert message in e.message, str(e)
    assert e.key == key, str(e)
    assert str(p) in str(e) and f"key '{key}'" in str(e)


# (replace this, with that, message fragment, line, the culprit's text in that line or None)
SPEC_POSITIONS = [
    ("horizon = 10.0", "horizon = 10.0\nhorizon = 11.0", "invalid TOML: Cannot overwrite", 4, None),
    ("B = {", "S = {", "invalid TOML: Cannot overwrite", 10, None),
    ("[spec.initial]", "[spec]\n[spec.initial]", "invalid TOML: Cannot declare", 5, None),
    ("horizon = 10.0", "horizon = 10.0.0", "invalid TOML", 3, None),
    ("[spec.regions]", "[spec.regions", "invalid TOML", 8, None),
    ("in(B)", "in(Q)", "unknown region 'Q' (regions: B, S)", 4, "Q)"),
    ("G[0,10]", "G[0:10", "expected ']' to close the interval", 4, "in(S)"),
    ("F[5,10]", "F[5,1e30]", "the end is out of range", 4, "[5,1e30]"),
    ("in(S) &", "in(S) & x <= 1e39 &", "number 1e39 is out of range", 4, "1e39"),
    ('"G[0,10] in(S)', '"' + "(" * 101 + "G[0,10] in(S)" + ")" * 101, "too many nested parentheses",
     4, "(" * 101 + "G"),
    ('"G[0,10]', '"\\u0047[0:10', "expected ']' to close the interval", 4, "in(S)"),
]


@pytest.mark.parametrize("old,new,message,line,culprit", SPEC_POSITIONS,
                         ids=[m[:30] for _, _, m, _, _ in SPEC_POSITIONS])
def test_spec_file_position(old, new, message, line, culprit, tmp_path):
    assert old in MINI
    text = MINI.replace(old, new, 1)
    p = _spec_file(tmp_path, text)
    with pytest.raises(SpecError) as ei:
        load_spec(p)
    e = ei.value
    assert message in e.message, str(e)
    assert e.line == line, str(e)
    if culprit is not None:
        col = text.splitlines()[line - 1].index(culprit) + 1
        if culprit.startswith("(" * 101):
            col += 100  # the 101st parenthesis
        assert e.col == col and e.key == "spec.formula", str(e)
    assert str(p) in str(e)


# (file contents as bytes, message fragment)
SPEC_FILES = [
    (b"", "the spec file is empty"),
    (b"   \n\n\t\n", "the spec file is empty"),
    (MINI.replace("S = {", "# caf\xe9\nS = {").encode("latin-1"),
     "not UTF-8 text (byte 0xe9 at offset"),
    (b"\xff\xfe[\x00s\x00p\x00e\x00c\x00]\x00", "not UTF-8 text (byte 0xff at offset 0)"),
    (bytes(range(256)), "not UTF-8 text"),
    (b"\x00\x01\x02\x03[spec]", "invalid TOML"),
    (b"PK\x03\x04" + b"\x00" * 40, "invalid TOML"),
    (b"x = " + b"[" * 5000 + b"]" * 5000, "invalid TOML: arrays or tables nested too deeply"),
    (b"x = " + b"{a = " * 3000 + b"1" + b"}" * 3000, "invalid TOML"),
    (b"[spec]\nvariables = [\"x\"]\nhorizon = 1.0\nformula = \"" + b"!" * 5000 + b"x >= 1\"",
     "nested more than 100 levels deep"),
    (b"spec = 1", "expected a table, got int"),
    (b"[spec]", "missing key 'variables'"),
    (b"[other]\nx = 1", "missing table [spec] (found: other)"),
]


@pytest.mark.parametrize("raw,message", SPEC_FILES, ids=[m[:30] for _, m in SPEC_FILES])
def test_spec_file_bytes(raw, message, tmp_path):
    p = tmp_path / "spec.toml"
    p.write_bytes(raw)
    with pytest.raises(SpecError) as ei:
        load_spec(p)
    assert message in str(ei.value), str(ei.value)
    assert str(p) in str(ei.value)


def test_spec_file_is_a_directory_or_missing(tmp_path):
    for p, message in [(tmp_path, "cannot read spec file: Is a directory"),
                       (tmp_path / "nope.toml", "cannot read spec file: No such file")]:
        with pytest.raises(SpecError) as ei:
            load_spec(p)
        assert message in str(ei.value) and str(p) in str(ei.value)


def test_spec_file_results(tmp_path):
    """Odd but valid files load to the right spec."""
    s = load_spec(_spec_file(tmp_path, "\ufeff" + MINI))  # a UTF-8 byte-order mark
    assert s.variables == ("x", "y") and s.regions["B"] == Ball((("x", 5.0), ("y", 5.0)), 1.0)
    s = load_spec(_spec_file(tmp_path, MINI.replace("G[0,10]", "G[0s:10s]")))
    assert s.formula.args[0] == Always(0, 10, s.formula.args[0].arg)
    s = load_spec(_spec_file(tmp_path, MINI.replace("[spec.initial]\nx = [1, 2]\ny = [1, 2]\n",
                                                    'initial = "S"\n')))
    assert s.initial == {"x": (0.0, 10.0), "y": (0.0, 10.0)}
    s = load_spec(_spec_file(tmp_path, MINI.replace("S = { x = [0, 10], y = [0, 10] }",
                                                    "S = { y = [0, 10], x = [0, 10] }")))
    assert s.regions["S"] == Box((("x", 0.0, 10.0), ("y", 0.0, 10.0)))  # the variables' order
    assert s.formula.signal_variables == ("x", "y")


# --------------------------------------------------------------------------- spec_from_dict

TABLE = {"variables": ["x", "y"], "horizon": 10.0, "formula": "G[0,10] in(S)",
         "regions": {"S": {"x": [0, 10], "y": [0, 10]}}, "initial": {"x": [1, 2]}}

# (changes to the table, message fragment, key)
TABLE_ERRORS = [
    ({"horizon": "10"}, "expected a number, got str", "spec.horizon"),
    ({"horizon": 10 ** 400}, "out of range", "spec.horizon"),
    ({"formula": "G[0,10] in(Q)"}, "unknown region 'Q'", "spec.formula"),
    ({"regions": {"S": {"x": [10, 0]}}}, "empty interval", "spec.regions.S.x"),
    ({"regions": "S"}, "expected a table of regions", "spec.regions"),
    ({"initial": {"x": [2, 1]}}, "empty interval", "spec.initial.x"),
    ({"variables": ("x", "y"), "formula": "z >= 0"}, "unknown variable 'z'", "spec.formula"),
    ({"extra": 1}, "unknown key(s) ['extra']", "spec.extra"),
]


@pytest.mark.parametrize("change,message,key", TABLE_ERRORS,
                         ids=[m[:30] for _, m, _ in TABLE_ERRORS])
def test_spec_from_dict_names_its_source(change, message, key):
    src = "configs/train_mine.toml"
    with pytest.raises(SpecError) as ei:
        spec_from_dict({**TABLE, **change}, source=src)
    e = ei.value
    assert message in e.message and e.key == key, str(e)
    assert e.path == src and str(e).startswith(src), str(e)


def test_spec_from_dict_forms():
    """The call forms in use keep working, and a table that is no table is an error."""
    s = spec_from_dict(TABLE)
    assert s.source is None and s.formula.signal_variables == ("x", "y")
    assert spec_from_dict(TABLE, text="G[0,10] in(S)") == s
    boxed = spec_from_dict({**TABLE, "regions": {"S": box(x=(0, 10), y=(0, 10))}})
    assert boxed.regions == s.regions
    with pytest.raises(SpecError, match="expected a table, got list"):
        spec_from_dict([1, 2], source="c.toml")
    # an inline [spec] of a training config: positions inside that file
    toml_text = '[run]\nseed = 0\n[spec]\nformula = "G[0,10] in(Q)"\n'
    with pytest.raises(SpecError) as ei:
        spec_from_dict({**TABLE, "formula": "G[0,10] in(Q)"}, source="c.toml",
                       toml_text=toml_text)
    assert (ei.value.line, ei.value.col, ei.value.path) == (4, 23, "c.toml"), str(ei.value)


# --------------------------------------------------------------------------- stl check

SPEC = str(DATA / "stl_turtlebot.toml")   # phi1: reads x and y, not theta; 351 samples at 0.1 s
STATES = np.load(SAMPLES / "turtlebot.npz")["states"]  # [2, 351, 3]: one SAT, one VIOLATED
NAMES = np.array(["x", "y", "theta"])


def _check(capsys, *argv):
    code = cli_main(["check", *map(str, argv)])
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return code, out, err


def _npz(tmp_path, name="t.npz", **arrays):
    p = tmp_path / name
    np.savez(p, **arrays)
    return p


def _write(tmp_path, name, data):
    p = tmp_path / name
    (p.write_bytes if isinstance(data, bytes) else p.write_text)(data)
    return p


# (how to make the trajectory file from tmp_path, extra arguments, message fragment)
CLI_ERRORS = [
    (lambda t: _npz(t, states=np.zeros((0, 351, 3)), dt=0.1), [], "no trajectories"),
    (lambda t: _npz(t, states=np.zeros((2, 0, 3)), dt=0.1), [], "no samples"),
    (lambda t: _npz(t, states=np.zeros((2, 351, 2)), dt=0.1), [],
     "trajectories have 2 columns, the spec has 3 variables"),
    (lambda t: _npz(t, states=STATES[..., :2], dt=0.1, names=np.array(["x", "theta"])), [],
     "no column for variable(s) ['y']"),
    (lambda t: _npz(t, states=STATES, dt=0.1, names=np.array(["x", "y"])), [],
     "names has 2 entries but the states have 3 columns"),
    (lambda t: _npz(t, states=STATES, dt=0.1, names=np.arange(3)), [],
     "names must be a list of strings"),
    (lambda t: _npz(t, states=np.zeros((1, 2, 351, 3)), dt=0.1), [],
     "states must be [N, T, n] or [T, n], got shape (1, 2, 351, 3)"),
    (lambda t: _npz(t, states=np.zeros(351), dt=0.1), [], "got shape (351,)"),
    (lambda t: _npz(t, states=np.array([["a", "b", "c"]]), dt=0.1), [],
     "states must be numbers, got dtype <U1"),
    (lambda t: _npz(t, states=np.zeros((1, 351, 3), complex), dt=0.1), [],
     "states must be numbers"),
    (lambda t: _npz(t), [], "no 'states' array (arrays: none)"),
    (lambda t: _npz(t, a=np.zeros(3), b=np.zeros(3)), [], "no 'states' array (arrays: a, b)"),
    (lambda t: _npz(t, states=STATES), [], "no dt or times in the file; pass --dt"),
    (lambda t: _npz(t, states=STATES, dt=0.0), [], "dt must be a positive number of seconds"),
    (lambda t: _npz(t, states=STATES, dt=-0.1), [], "dt must be a positive number"),
    (lambda t: _npz(t, states=STATES, dt=np.array([0.1, 0.2])), [], "dt must be one number"),
    (lambda t: _npz(t, states=STATES, times=np.r_[0:351] ** 2.0), [],
     "times are not evenly spaced"),
    (lambda t: _npz(t, states=STATES, times=np.arange(10) * 0.1), [],
     "times must have one entry per sample (351)"),
    (lambda t: _npz(t, states=STATES, dt=0.1), ["--dt", "nan"],
     "--dt: dt must be a positive number of seconds, got nan"),
    (lambda t: _npz(t, states=STATES, dt=0.1), ["--dt", "0"], "--dt: dt must be a positive"),
    (lambda t: _npz(t, states=STATES, dt=0.1), ["--dt", "0.05"],
     "needs 701 at dt = 0.05 s: 350 sample(s) missing"),
    (lambda t: _npz(t, states=STATES, dt=0.1), ["--dt", "1e-9"],
     "more than the limit of 10,000,000"),
    (lambda t: _npz(t, states=STATES[:, :300], dt=0.1), [], "needs 351"),
    (lambda t: _write(t, "t.npz", b"garbage, not a zip"), [], "not a .npz file"),
    (lambda t: _write(t, "t.npz", b"PK\x03\x04broken zip"), [], "not a readable .npz file"),
    (lambda t: _write(t, "t.npz", b""), [], "not a .npz file"),
    (lambda t: _write(t, "t.txt", "x,y,theta\n1,2,3\n"), [], "expected a .npz or .csv file"),
    (lambda t: t / "missing.npz", [], "no such file"),
    (lambda t: (t / "d.npz").mkdir() or t / "d.npz", [], "is a directory"),
    (lambda t: _write(t, "t.csv", ""), [], "empty file; expected a header row"),
    (lambda t: _write(t, "t.csv", "t,x,y,theta\n"), [], "no samples: the file has only the header"),
    (lambda t: _write(t, "t.csv", "t,x,y,theta\n0,1,2,3\n0.1,1,2\n"), [],
     "line 3: expected 4 values (the header's columns), found 3"),
    (lambda t: _write(t, "t.csv", "t,x,y,theta\n0,1,two,3\n"), [],
     "line 2, column 'y': 'two' is not a number"),
    (lambda t: _write(t, "t.csv", "0,1,2,3\n0.1,1,2,3\n"), [],
     "the first row must name the columns, found numbers"),
    (lambda t: _write(t, "t.csv", "t,x,x,theta\n0,1,2,3\n"), [], "must name every column once"),
    (lambda t: _write(t, "t.csv", b"t,x\xff\n0,1\n"), [], "not UTF-8 text (byte 0xff"),
    (lambda t: _write(t, "t.csv", b"t,x,y\x00\n0,1,2\n"), [], "a binary file, not CSV text"),
    (lambda t: _write(t, "t.csv", 't,x,"y\n0,1,2\n'), [], "not valid CSV"),
    (lambda t: _write(t, "t.csv", 't,x,"y"z\n0,1,2\n'), [], "line 1: not valid CSV"),
    (lambda t: _write(t, "t.csv", "t,x,y,theta\n0,1,2,3\n0.1,1,2,3\n0.5,1,2,3\n"), [],
     "times are not evenly spaced"),
    (lambda t: _write(t, "t.csv", "x,y,theta\n1,2,3\n"), [], "no dt or times in the file"),
]


@pytest.mark.parametrize("make,extra,message", CLI_ERRORS, ids=[m[:30] for _, _, m in CLI_ERRORS])
def test_check_bad_trajectories(make, extra, message, tmp_path, capsys):
    p = make(tmp_path)
    code, out, err = _check(capsys, SPEC, p, *extra)
    assert code == 2, out + err
    assert message in err, err
    assert len(err.strip().splitlines()) == 1 and err.startswith("error: ")
    if message.startswith("--dt"):
        return
    assert str(p) in err or "spec" in message, err


@pytest.mark.parametrize("argv,message", [
    ([], "the following arguments are required"),
    (["check", SPEC], "the following arguments are required: traj"),
    (["verify", SPEC, "t.npz"], "invalid choice: 'verify'"),
    (["check", SPEC, "t.npz", "--until", "rtamt"], "invalid choice: 'rtamt'"),
    (["check", SPEC, "t.npz", "--dt", "fast"], "invalid float value: 'fast'"),
    (["check", "/nonexistent/spec.toml", "t.npz"], "cannot read spec file"),
    (["check", str(DATA), "t.npz"], "Is a directory"),
], ids=["no-args", "no-traj", "bad-cmd", "bad-until", "bad-dt", "no-spec", "spec-dir"])
def test_check_bad_command_lines(argv, message, capsys):
    code = cli_main(argv)
    err = capsys.readouterr().err
    assert code == 2 and message in err, err


def test_check_bad_spec_file(tmp_path, capsys):
    p = _spec_file(tmp_path, MINI.replace("radius = 1.0", "radius = -1.0"))
    t = _npz(tmp_path, states=STATES[..., :2], dt=0.1)
    code, _, err = _check(capsys, p, t)
    assert code == 2 and "key 'spec.regions.B.radius'" in err and str(p) in err


def _verdicts(out: str) -> list[str]:
    return [line.split()[-1] if "(" not in line else line.split("(")[0].split()[-1]
            for line in out.splitlines() if line.lstrip().startswith("[")]


def test_check_nonfinite(tmp_path, capsys):
    """NaN, inf and beyond-float32 states are NONFINITE, not VIOLATED with robustness nan."""
    bad = np.repeat(STATES[:1], 5, axis=0).astype(np.float64)  # five copies of the SAT one
    bad[1, 5, 0] = np.nan                                  # NaN in x, read by phi1
    bad[2, 7, 1] = np.inf                                  # inf in y
    bad[3, 9, 1] = 1e39                                    # finite in float64, inf in float32
    bad[4, 5, 2] = np.nan                                  # NaN in theta, which phi1 never reads
    code, out, _ = _check(capsys, SPEC, _npz(tmp_path, states=bad, dt=0.1, names=NAMES))
    assert code == 1
    assert _verdicts(out) == ["SAT", "NONFINITE", "NONFINITE", "NONFINITE", "SAT"], out
    assert "x is nan at sample 5" in out and "y is inf at sample 7" in out
    assert "2/5 satisfy the spec (3 NONFINITE)" in out and "nan  NONFINITE" not in out


def test_check_results(tmp_path, capsys):
    """Good files in every accepted form give the right verdicts and exit codes."""
    code, out, _ = _check(capsys, SPEC, _npz(tmp_path, states=STATES, dt=0.1, names=NAMES))
    assert code == 1 and _verdicts(out) == ["SAT", "VIOLATED"]
    assert "1/2 satisfy the spec (1 VIOLATED)" in out
    code, out, _ = _check(capsys, SPEC, _npz(tmp_path, states=STATES[:1], dt=0.1))
    assert code == 0 and _verdicts(out) == ["SAT"]
    # one [T, n] trajectory under another name, with times instead of dt
    code, out, _ = _check(capsys, SPEC, _npz(tmp_path, traj=STATES[0], times=np.arange(351) * 0.1))
    assert code == 0 and "1 trajectories x 351 samples, dt = 0.1 s" in out
    # a .npy array saved under an .npz name, dt from the command line
    p = tmp_path / "a.npy"
    np.save(p, STATES)
    code, out, _ = _check(capsys, SPEC, p.rename(tmp_path / "a.NPZ"), "--dt", "0.1")
    assert code == 1 and _verdicts(out) == ["SAT", "VIOLATED"]
    # CSV with a time column, a BOM, blank lines and spaces
    rows = "\n".join(f" {k * 0.1:.1f} , {a}, {b}, {c}" for k, (a, b, c) in enumerate(STATES[0]))
    code, out, _ = _check(capsys, SPEC, _write(tmp_path, "t.csv", "\ufefft, x, y, theta\n\n"
                                               + rows + "\n\n"))
    assert code == 0 and _verdicts(out) == ["SAT"]
    assert cli_main(["check", "--help"]) == 0
    capsys.readouterr()


def test_samples_needed_bound():
    """The monitor refuses, before allocating, a formula that needs more than MAX_SAMPLES."""
    assert MAX_SAMPLES == 10_000_000
    assert samples_needed(Always(0, 1e5, P), 0.1) == 1_000_001
    f = Always(0, 1e6, P)
    with pytest.raises(ValueError, match="needs 1e[+]09 samples at dt = 0.001 s, more than the "
                                         "limit of 10,000,000"):
        samples_needed(f, 1e-3)
    with pytest.raises(ValueError, match="more than the limit"):
        samples_needed(f, 1e-320)  # horizon/dt overflows to inf: still the same clean error
    with pytest.raises(ValueError, match="more than the limit"):
        robustness(f, np.zeros((10, 1), np.float32), 1e-3, variables=("x",))
    assert samples_needed(Not(P), 1e-9) == 1
