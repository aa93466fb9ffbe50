"""Literals thinner than the tube (stt_rl.tubes.thin): the automatic eta fitted to them, and the
MILP's infeasibility naming tube.eta where an explicit one leaves a literal no room."""
import math

import pytest
from hypothesis import given, settings, strategies as st

from stt_rl.stl import parse, spec_from_dict
from stt_rl.tubes import TubeInfeasibleError, synthesize, verify
from stt_rl.tubes.thin import ROOM_SHARE, fitted_eta, thin_literals


def _f(text):
    return parse(text, ("a", "b", "c"))


coef = st.floats(-3, 3).filter(lambda v: abs(v) > 0.05)


@settings(max_examples=100, deadline=None)
@given(coef, coef, st.floats(0.001, 1.0), st.floats(0.001, 0.5), st.floats(0.001, 0.5), st.booleans())
def test_the_fitted_eta_leaves_each_slab_room(ca, cb, bound, ea, eb, negated):
    text = f"{ca:.4f}*a + {cb:.4f}*b"
    lit = f"abs({text}) <= {bound:.4f}"
    f = _f(f"F[0,1] !({lit})" if negated else f"G[0,1] (c >= 0) & F[0,1] ({lit})")
    ca, cb, bound = (float(f"{v:.4f}") for v in (ca, cb, bound))
    rect = fitted_eta(f, ("a", "b", "c"), "rect", (ea, eb, 0.3))
    ball = fitted_eta(f, ("a", "b", "c"), "ball", ea)
    assert rect[2] == 0.3 and all(r <= e + 1e-12 for r, e in zip(rect, (ea, eb)))  # never wider
    assert ball <= ea + 1e-12
    if negated:  # a negated slab holds outside it: room enough
        assert rect == (ea, eb, 0.3) and ball == ea
        return
    # a rect tube of the minimum widths spans sum |c_i| eta_i of c.x: at most ROOM_SHARE of 2b
    assert abs(ca) * rect[0] + abs(cb) * rect[1] <= ROOM_SHARE * 2 * bound * (1 + 1e-9)
    # a ball's diameter at most ROOM_SHARE of the slab's thickness 2b / ||c||
    assert 2 * ball <= ROOM_SHARE * 2 * bound / math.hypot(ca, cb) * (1 + 1e-9)
    if abs(ca) * ea + abs(cb) * eb <= ROOM_SHARE * 2 * bound:
        assert rect == (ea, eb, 0.3)  # room enough: unchanged


def test_the_fitted_eta_fits_boxes_and_balls_of_the_tube_variables_only():
    spec = spec_from_dict({"variables": ["a", "b", "c"], "horizon": 2.0, "formula": "F[0,1] in(B) & F[1,2] in(R) & G[0,2] in(Far)",
                           "regions": {"B": {"a": [0, 0.1], "b": [0, 5]}, "R": {"center": {"a": 1, "b": 1}, "radius": 0.05},
                                       "Far": {"c": [0, 0.01]}}})
    rect = fitted_eta(spec.formula, ("a", "b"), "rect", (0.5, 0.5))
    assert rect[0] <= ROOM_SHARE * 0.1 + 1e-12                    # the box's narrow side
    assert math.hypot(*rect) <= ROOM_SHARE * 2 * 0.05 + 1e-9      # the ball holds the narrowest box
    assert fitted_eta(spec.formula, ("a", "b"), "ball", 0.5) == pytest.approx(0.5 * ROOM_SHARE * 0.1)


def test_a_thin_slab_gets_a_tube_with_the_automatic_eta_and_a_clear_error_with_a_set_one():
    # hold the direction b = 2 a to within 0.05 (0.045 thick): thinner than a ball of the
    # automatic radius of the ranges (0.02 / 1.5 of 4.5)
    spec = spec_from_dict({"variables": ["a", "b"], "horizon": 4.0,
                           "formula": "F[1,3] G[0,1] (abs(2*a - b) <= 0.05 & b >= 1) & G[0,4] (abs(a) <= 2 & abs(b) <= 2)",
                           "initial": {"a": [0.1, 0.2], "b": [0.1, 0.2]}})
    tube = synthesize(spec, shape="ball", dt=0.1)
    assert tube.margin > 0 and verify(tube, spec) == pytest.approx(tube.margin, abs=1e-6)
    with pytest.raises(TubeInfeasibleError) as e:
        synthesize(spec, shape="ball", dt=0.1, eta=0.06)
    msg = str(e.value)
    assert ("note: abs(2*a - b) <= 0.05 holds on a set thinner than the tube's minimum width (a ball's "
            "radius eta = 0.06; at most 0.0224 fits): lower tube.eta") in msg
    with pytest.raises(TubeInfeasibleError) as e:  # a rect tube: the widths' spread 2 eta_a + eta_b
        synthesize(spec, shape="rect", dt=0.1, eta={"a": 0.04, "b": 0.04})
    assert "the widths eta: a 0.04, at most 0.0333 fits, b 0.04, at most 0.0333 fits" in str(e.value)


def test_thin_literals_skip_negated_ones_and_other_variables():
    class St:
        shape, eta, variables = "ball", 0.1, ("a", "b")
    notes = thin_literals([_f("G[0,1] !(abs(a) <= 0.01) & F[0,1] abs(c) <= 0.01 & F[0,1] abs(b) <= 0.05")], St)
    assert len(notes) == 1 and "abs(b) <= 0.05" in notes[0]
