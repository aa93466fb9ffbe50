"""Issue 17's frictions of the STL package, each fixed: the TOML form of regions in ``parse``,
formulas that remember their variables, rtamt's interval syntax; and the depth limit leaves
Python's stack room for a deep caller."""
import inspect

import numpy as np
import pytest

from stt_rl.stl import (
    MAX_DEPTH, Always, Ball, Box, SpecError, Until, ball, box, load_spec, nnf, parse,
    robustness, satisfied, spec_from_toml, var,
)

VARS = ("x", "y")


def test_parse_takes_the_toml_form_of_regions():
    f = parse("in(A) & !in(B)", variables=VARS,
              regions={"A": {"y": [0, 2], "x": [0, 1]}, "B": {"center": {"x": 5}, "radius": 2}})
    g = parse("in(A) & !in(B)", variables=VARS,
              regions={"A": box(x=(0, 1), y=(0, 2)), "B": ball({"x": 5}, 2)})
    assert f == g and f.regions["A"] == Box((("x", 0.0, 1.0), ("y", 0.0, 2.0)))
    assert f.regions["B"] == Ball((("x", 5.0),), 2.0)
    assert parse("in(A)", regions={"A": {"x": [0, 1]}}).regions["A"] == box(x=(0, 1))


def test_region_errors_match_spec_files(tmp_path):
    """The same region is refused with the same message from parse and from a spec file."""
    p = tmp_path / "s.toml"
    p.write_text('[spec]\nvariables = ["x", "y"]\nhorizon = 1.0\nformula = "in(A)"\n'
                 "[spec.regions]\nA = { x = [1, 0] }\n")
    with pytest.raises(SpecError) as from_file:
        load_spec(p)
    with pytest.raises(SpecError) as from_parse:
        parse("in(A)", variables=VARS, regions={"A": {"x": [1, 0]}})
    assert from_file.value.message == from_parse.value.message
    assert (from_file.value.key, from_parse.value.key) == ("spec.regions.A.x", "regions.A.x")


def test_parsed_formula_remembers_its_variables():
    f = parse("G[0,1] x >= 0.5 & F[0,1] y <= 0", variables=VARS)
    assert f.signal_variables == VARS
    sig = np.zeros((3, 11, 2), np.float32)
    sig[0, :, 0], sig[0, :, 1] = 1.0, -1.0
    rho = robustness(f, sig, 0.1)  # no variables= again
    np.testing.assert_allclose(rho, [0.5, -0.5, -0.5])
    # an explicit variables= still wins: here the columns come in the other order
    np.testing.assert_allclose(robustness(f, sig[..., ::-1], 0.1, variables=("y", "x")), rho)
    assert satisfied(f, sig, 0.1).tolist() == [True, False, False]
    assert nnf(parse("!(x >= 0 -> y >= 0)", variables=VARS)).signal_variables == VARS
    assert load_spec_formula().signal_variables == ("x", "y", "theta")


def load_spec_formula():
    return spec_from_toml('[spec]\nvariables = ["x", "y", "theta"]\nhorizon = 1.0\n'
                          'formula = "G[0,1] x >= 0"\n').formula


def test_remembered_variables_take_no_part_in_equality():
    """Equality and hashing ignore them: the same formula from the builder, or parsed against
    other variables, is equal, and a jit cache keyed by formulas is shared."""
    f = parse("G[0,1] x >= 0", variables=VARS)
    g = Always(0, 1, var("x") >= 0)
    h = parse("G[0,1] x >= 0", variables=("x", "y", "z"))
    assert f == g == h and hash(f) == hash(g) == hash(h) and len({f, g, h}) == 1
    assert g.signal_variables is None and h.signal_variables == ("x", "y", "z")
    assert parse(str(f), variables=VARS) == f  # str still parses back
    with pytest.raises(Exception):
        f.signal_variables = None  # frozen


def test_builder_formulas_ask_for_variables():
    g = Until(0, 1, var("x") >= 0, var("y") >= 0)
    with pytest.raises(TypeError, match="robustness needs variables=.*records them"):
        robustness(g, np.zeros((11, 2)), 0.1)
    np.testing.assert_allclose(robustness(g.with_variables(VARS), np.ones((11, 2)), 0.1), 1.0)
    with pytest.raises(ValueError, match="reads y, which are not among the variables"):
        g.with_variables(("x",))
    with pytest.raises(ValueError, match="twice"):
        g.with_variables(("x", "y", "x"))


def test_rtamt_intervals():
    """rtamt writes intervals [a:b], with optional units s, ms, us, ns on each end."""
    for text, ref in [("G[0:5] x >= 0", "G[0,5] x >= 0"), ("F[1.5:2] x >= 0", "F[1.5,2] x >= 0"),
                      ("x >= 0 U[0:3] y >= 0", "x >= 0 U[0,3] y >= 0"),
                      ("always[0s:5s] x >= 0", "G[0,5] x >= 0"),
                      ("F[250ms:0.5] x >= 0", "F[0.25,0.5] x >= 0"),
                      ("x >= 0 R[10us:20us] y >= 0", "x >= 0 R[1e-5,2e-5] y >= 0")]:
        assert parse(text, variables=VARS) == parse(ref, variables=VARS), text


def _deep(n, fn):
    return fn() if n == 0 else _deep(n - 1, fn)


def test_limits_leave_stack_room():
    """Inputs at the limits parse, print, normalise and evaluate (jit included) from a caller
    already 250 frames deep: the walks use a fraction of Python's recursion limit."""
    base = len(inspect.stack(0))
    # [0,0] windows keep the compiled functions small: the depth is the point, not the work
    texts = ["(" * MAX_DEPTH + "x >= 1" + ")" * MAX_DEPTH,
             "G[0,0]" * (MAX_DEPTH - 1) + " x >= 1",
             " -> ".join(["x >= 1"] * MAX_DEPTH),
             "G[0,0] (x >= 0 & " * 49 + "F[0,0.1] x >= 1" + ")" * 49]

    def walk(text):
        f = parse(text, variables=VARS)
        assert parse(str(f), variables=VARS) == f and nnf(f).depth <= f.depth
        sig = np.full((1, int(round(f.horizon / 0.1)) + 1, 2), 2.0, np.float32)
        return float(robustness(f, sig, 0.1)[0])

    for text in texts:
        assert _deep(250 - base, lambda: walk(text)) == 1.0
