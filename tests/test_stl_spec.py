"""Parser errors, spec files, the three case-study specs and the check CLI."""
from pathlib import Path

import numpy as np
import pytest

from stt_rl.stl import (
    And, Abs, Box, Ball, Linear, SpecError, G, F, U, R, inside, box, ball, var, load_spec,
    parse, robustness, spec_from_toml, satisfied,
)
from stt_rl.stl.cli import main as cli_main

DATA = Path(__file__).parent / "data"
SAMPLES = Path(__file__).parent.parent / "experiments" / "samples"
REGIONS = {"S": box(x=(0, 30), y=(0, 20)), "G": box(x=(1, 2), y=(1, 2))}
VARS = ("x", "y", "theta")

# (text, expected message fragment, line, col)
MALFORMED = [
    ("", "expected a formula, found end of input", 1, 1),
    ("G[0,1", "expected ']' to close the interval", 1, 6),
    ("G[2,1] x > 0", "the start must not exceed the end", 1, 2),
    ("G[-1,2] x > 0", "the start must be >= 0", 1, 2),
    ("G x > 1", "expected an interval '[a,b]' after 'G'", 1, 3),
    ("x >= 1 U y > 2", "expected an interval '[a,b]' after 'U'", 1, 10),
    ("G[0 1] x > 0", "expected ',' or ':' between the two ends", 1, 5),
    ("G[0,y] x > 0", "expected a number for the end of the interval", 1, 5),
    ("x >", "expected a number or a variable, found end of input", 1, 4),
    ("(x > 1", "expected ')' to close the '(' at column 1", 1, 7),
    ("x > 1)", "unbalanced ')'", 1, 6),
    ("in(Q)", "unknown region 'Q' (regions: G, S)", 1, 4),
    ("in S", "expected '(' after 'in'", 1, 4),
    ("in(S", "expected ')' to close 'in('", 1, 5),
    ("z >= 1", "unknown variable 'z' (variables: x, y, theta)", 1, 1),
    ("x >= 1 &", "expected a formula, found end of input", 1, 9),
    ("x == 1", "'==' is not supported", 1, 3),
    ("x*y > 1", "product of two variables is not linear", 1, 2),
    ("x/y > 1", "division by a variable is not linear", 1, 2),
    ("x/0 > 1", "division by zero", 1, 2),
    ("x > 1 y > 2", "expected an operator (& | -> U R) or end of input, found 'y'", 1, 7),
    ("1 < x > 0", "a chained comparison must go one way", 1, 7),
    ("1 <= x <= 2 <= 3", "at most two operators", 1, 13),
    ("abs(x) + 1 < 2", "abs(...) cannot be added to", 1, 8),
    ("abs(x) <= y", "abs(...) can only be compared with a constant", 1, 8),
    ("abs(x <= 1", "expected ')' to close 'abs(' at column 4", 1, 7),
    ("x $ 1", "unexpected character '$'", 1, 3),
    ("x", "expected a comparison operator", 1, 2),
    ("3", "expected a comparison operator (>=, >, <=, <) after the number", 1, 2),
    ("G[0,1]", "expected a formula, found end of input", 1, 7),
    ("x >= G", "expected a number or a variable, found 'G'", 1, 6),
    ("x >= 1 &\n  (y <= ", "expected a number or a variable, found end of input", 2, 9),
    ("!", "expected a formula, found end of input", 1, 2),
    ("x >= 1 -> ", "expected a formula", 1, 11),
    ("x >= true", "expected a number or a variable, found the keyword 'true'", 1, 6),
]


@pytest.mark.parametrize("text,message,line,col", MALFORMED)
def test_malformed_formula(text, message, line, col):
    with pytest.raises(SpecError) as ei:
        parse(text, variables=VARS, regions=REGIONS)
    e = ei.value
    assert isinstance(e, ValueError)
    assert message in e.message, e.message
    assert (e.line, e.col) == (line, col), str(e)
    assert f"line {line}, column {col}" in str(e)


def test_precedence_and_forms():
    x, y = var("x"), var("y")
    p, q, r = x >= 1, y >= 2, x <= 3
    assert parse("G[0,1] x >= 1 & y >= 2") == G(0, 1, p) & q
    assert parse("!x >= 1 & y >= 2") == ~p & q
    assert parse("x >= 1 U[0,2] y >= 2 & x <= 3") == U(0, 2, p, q) & r
    assert parse("x >= 1 | y >= 2 & x <= 3") == p | (q & r)
    assert parse("x >= 1 -> y >= 2 -> x <= 3") == p >> (q >> r)
    assert parse("x >= 1 | y >= 2 -> x <= 3") == (p | q) >> r
    assert parse("x >= 1 U[0,1] y >= 2 R[0,2] x <= 3") == R(0, 2, U(0, 1, p, q), r)
    assert parse("always[0,1] not x >= 1 and eventually[1,2] (y >= 2 or true)") == \
        G(0, 1, ~p) & F(1, 2, q | True)
    assert parse("-6 <= x <= 6") == And((x >= -6, x <= 6))
    assert parse("0.5*x - y < 2") == (0.5 * x - y < 2)
    assert parse("2 * (x - y) / 4 + 1 >= 3") == (0.5 * x - 0.5 * y >= 2)
    assert parse("abs(theta) <= pi/12") == (abs(var("theta")) <= np.pi / 12)
    assert parse("abs(theta) <= 15 deg") == parse("abs(theta) <= pi/12")
    assert parse("1e-3 > abs(x - 1)") == Abs((("x", 1.0),), -1.0, "<", 1e-3)
    assert parse("x && y >= 1e-3 || false".replace("x &&", "x >= 0 &&")) == \
        ((x >= 0) & (y >= 1e-3)) | False
    assert parse("in(S)", regions=REGIONS) == inside("S", REGIONS["S"])
    assert parse("(x + y) >= 1") == (x + y >= 1)


TURTLE = """[spec]
variables = ["x", "y", "theta"]
horizon = 35.0
formula = "G[0,35] in(S) & G[15,20] in(G1) & F[33,35] in(G2) & G[0,20] !in(O1) & G[20,30] !in(O2)"
[spec.regions]
S  = { x = [0, 30], y = [0, 20] }
G1 = { x = [16, 19], y = [10, 13] }
G2 = { x = [25, 30], y = [1, 4] }
O1 = { x = [10, 12], y = [0, 15] }
O2 = { x = [22, 23], y = [6, 7] }
B = { center = { x = 5, y = 5 }, radius = 1.0 }
[spec.initial]
x = [1, 3]
y = [1, 3]
theta = [-0.785, 0.785]
"""


def test_spec_from_toml():
    s = spec_from_toml(TURTLE, source="t.toml")
    assert s.variables == VARS and s.horizon == 35.0
    assert s.regions["B"] == Ball((("x", 5.0), ("y", 5.0)), 1.0)
    assert s.regions["S"] == Box((("x", 0.0, 30.0), ("y", 0.0, 20.0)))
    assert s.initial == {"x": (1.0, 3.0), "y": (1.0, 3.0), "theta": (-0.785, 0.785)}
    assert s.formula.horizon == 35.0 and s.source == "t.toml"
    assert hash(s) == hash(spec_from_toml(TURTLE))


# (replace this, with that, expected message fragment, key)
BAD_SPECS = [
    ('variables = ["x", "y", "theta"]', 'variables = ["x", "y"]', "unknown variable 'theta'",
     "spec.initial.theta"),
    ("G1 = { x = [16, 19]", "G1 = { x = [19, 16]", "empty interval [19, 16]", "spec.regions.G1.x"),
    ("O2 = { x = [22, 23]", "O2 = { q = [22, 23]", "unknown variable 'q'", "spec.regions.O2.q"),
    ("horizon = 35.0", "horizon = 30.0", "shorter than the formula's horizon 35",
     "spec.horizon"),
    ("horizon = 35.0", 'horizon = "long"', "expected a number", "spec.horizon"),
    ("horizon = 35.0\n", "", "missing key 'horizon'", "spec.horizon"),
    ("horizon = 35.0", "horizon = 35.0\nhorizn = 3", "unknown key(s) ['horizn']", "spec.horizn"),
    ("x = [1, 3]", "x = [3, 1]", "empty interval [3, 1] for initial x", "spec.initial.x"),
    ("x = [1, 3]", "x = [1, 2, 3]", "expected [lo, hi]", "spec.initial.x"),
    ("radius = 1.0", "radius = -1.0", "ball radius must be > 0", "spec.regions.B.radius"),
    ('variables = ["x", "y", "theta"]', 'variables = ["x", "G", "theta"]', "reserved word",
     "spec.variables"),
    ('variables = ["x", "y", "theta"]', 'variables = ["x", "x", "theta"]', "listed twice",
     "spec.variables"),
]


@pytest.mark.parametrize("old,new,message,key", BAD_SPECS)
def test_bad_spec_names_the_key(old, new, message, key, tmp_path):
    assert old in TURTLE
    p = tmp_path / "bad.toml"
    p.write_text(TURTLE.replace(old, new, 1))
    with pytest.raises(SpecError) as ei:
        load_spec(p)
    e = ei.value
    assert message in e.message, str(e)
    assert e.key == key, str(e)
    assert str(p) in str(e)


def test_formula_error_points_into_the_file(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text(TURTLE.replace("G[15,20] in(G1)", "G[15,20] in(G7)"))
    with pytest.raises(SpecError) as ei:
        load_spec(p)
    e = ei.value
    assert "unknown region 'G7'" in e.message
    line = TURTLE.splitlines()[3]
    assert e.line == 4 and e.col == line.index("G1)") + 1, str(e)
    assert e.key == "spec.formula" and str(p) in str(e)
    # an escaped quote before the error shifts the file column, not the formula one
    p.write_text(TURTLE.replace('formula = "G[0,35]', 'formula = "\\u0047[0,35]')
                 .replace("in(O2)", "in(O2"))
    with pytest.raises(SpecError) as ei:
        load_spec(p)
    line = p.read_text().splitlines()[3]
    assert ei.value.line == 4 and ei.value.col == line.rindex('"') + 1, str(ei.value)
    # a multi-line formula reports the position inside the formula and the key
    p.write_text(TURTLE.replace('formula = "G[0,35] in(S) &', 'formula = """G[0,35] in(S) &\n')
                 .replace('!in(O2)"', '!in(O3)"""'))
    with pytest.raises(SpecError) as ei:
        load_spec(p)
    assert ei.value.line == 2 and ei.value.key == "spec.formula", str(ei.value)
    # invalid TOML
    p.write_text("[spec\nvariables = 1")
    with pytest.raises(SpecError, match="invalid TOML"):
        load_spec(p)
    p.write_text("[other]\nx = 1")
    with pytest.raises(SpecError, match=r"missing table \[spec\]"):
        load_spec(p)


@pytest.mark.parametrize("case", ["turtlebot", "cartpole", "spacecraft"])
def test_case_studies_sign(case):
    spec = load_spec(DATA / f"stl_{case}.toml")
    d = np.load(SAMPLES / f"{case}.npz")
    assert list(d["names"]) == list(spec.variables)
    for until in ("paper", "standard"):
        rho = np.asarray(robustness(spec, d["states"], float(d["dt"]), until=until))
        assert rho[0] > 0 > rho[1], rho
    assert satisfied(spec, d["states"], float(d["dt"])).tolist() == [True, False]


def test_case_study_formulas():
    phi2 = load_spec(DATA / "stl_cartpole.toml").formula
    assert phi2.horizon == 20.0
    x = var("x")
    assert phi2.args[0] == G(0, 20, (x >= -6) & (x <= 6))
    assert phi2.args[1] == G(5, 20, abs(var("theta")) <= np.pi / 12)
    phi3 = load_spec(DATA / "stl_spacecraft.toml")
    assert phi3.initial == {"w1": (0.0, 0.6), "w2": (0.0, 0.6), "w3": (0.4, 1.0)}
    # outside S the implication holds vacuously
    X = np.full((1, 151, 3), 5.0, np.float32)
    assert float(robustness(phi3, X, 0.1)[0]) > 0


def test_check_cli(capsys):
    spec = str(DATA / "stl_turtlebot.toml")
    assert cli_main(["check", spec, str(SAMPLES / "turtlebot.npz")]) == 1
    out = capsys.readouterr().out
    assert "SAT" in out and "VIOLATED" in out and "1/2 satisfy" in out
    assert cli_main(["check", spec, str(SAMPLES / "turtlebot_sat.csv"), "--until", "standard"]) == 0
    assert cli_main(["check", spec, str(SAMPLES / "turtlebot_sat.csv"), "--dt", "0.05"]) == 2
    assert "missing" in capsys.readouterr().err
