"""stt_rl.plan.room: the spec's room around a reference, and the tube let out to it."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stt_rl.plan.room import literals, room_profile, widen
from stt_rl.stl import spec_from_toml
from stt_rl.tubes.basis import Basis
from stt_rl.tubes.tube import Tube
from stt_rl.tubes.verify import verify


def _spec(formula: str, horizon: float = 2.0, initial=None):
    initial = initial or {"x": [-0.1, 0.1], "y": [-0.1, 0.1]}
    init = ", ".join(f"{k} = [{a}, {b}]" for k, (a, b) in initial.items())
    return spec_from_toml(f'[spec]\nvariables = ["x", "y"]\nhorizon = {horizon}\nformula = "{formula}"\n'
                      f'initial = {{ {init} }}\n'
                      'regions = { A = { x = [2, 3], y = [-1, 1] }, O = { x = [0.8, 1.2], y = [0.5, 2] } }\n')


def test_literals_are_the_distinct_atoms_in_negation_normal_form():
    s = _spec("G[0,2](x <= 3) & !F[0,2] in(O) & (F[1,2] in(A) | F[1,2](y >= 5)) & G[0,1](x <= 3)")
    got = {str(l) for l in literals(s.formula)}
    assert got == {"x <= 3", "!in(O)", "in(A)", "y >= 5"}


@settings(max_examples=12)
@given(a=st.floats(-3, 3), b=st.floats(-3, 3), c=st.floats(-2, 2),
       x=st.floats(-1, 1), y=st.floats(-1, 1))
def test_room_of_a_linear_literal_is_its_box_clearance(a, b, c, x, y):
    # a x + b y <= c holds on the box of half-width beta around (x, y) iff
    # a x + b y + (|a| + |b|) beta <= c: the room is (c - a x - b y) / (|a| + |b|).
    if abs(a) + abs(b) < 1e-2:
        return
    s = _spec(f"G[0,2]({a:.4f} * x + {b:.4f} * y <= {c:.4f})")
    states = np.tile([x, y], (21, 1))
    room = room_profile(s, states, ("x", "y"), ("x", "y"), 0.1)
    a, b, c = round(a, 4), round(b, 4), round(c, 4)
    slack = c - (a * x + b * y)
    # A variable the literal does not read (coefficient 0) gets no bound from it.
    want = np.where(np.asarray([a, b]) != 0, slack / (abs(a) + abs(b)), np.inf)
    if slack > 1e-4:
        np.testing.assert_allclose(room, np.broadcast_to(want, room.shape), rtol=1e-4, atol=1e-4)
    elif slack < -1e-4:  # false there: no bound from it
        assert np.all(np.isinf(room))


def test_room_follows_the_reference_and_ignores_false_literals():
    s = _spec("G[0,2] !in(O) & F[1,2] in(A)")
    t = np.arange(21) * 0.1
    states = np.stack([1.25 * t, np.zeros_like(t)], -1)  # along y = 0, under O, into A at the end
    room = room_profile(s, states, ("x", "y"), ("x", "y"), 0.1)
    # Under O (x in [0.8, 1.2]) the clearance is O's bottom face, 0.5 away; in A, A's faces.
    under = (states[:, 0] >= 0.8) & (states[:, 0] <= 1.2)
    np.testing.assert_allclose(room[under, 1], 0.5, atol=1e-5)
    assert np.all(np.isfinite(room))
    in_a = states[:, 0] > 2.0
    np.testing.assert_allclose(room[in_a, 0], np.minimum(states[in_a, 0] - 2.0, 3.0 - states[in_a, 0]), atol=1e-4)
    # The minimum over a window never exceeds the room itself.
    sm = room_profile(s, states, ("x", "y"), ("x", "y"), 0.1, smooth_s=0.3)
    assert np.all(sm <= room + 1e-9)


def test_widen_keeps_the_certificate_and_only_widens():
    # A narrow box (half-width 0.1) around the origin in a room |x|, |y| <= 1 with an obstacle
    # O up to the right: the widened tube's half-widths grow to the room the spec leaves, and
    # verify still certifies it.
    s = _spec("G[0,2](abs(x) <= 1 & abs(y) <= 1) & G[0,2] !in(O)")
    basis = Basis("bspline", 3, 20, 2.0)
    n = basis.n_coef
    centre = np.zeros((n, 2))
    tube = Tube.from_numpy("rect", ("x", "y"), basis, (centre - 0.1, centre + 0.1))
    tube = tube.with_margin(float(verify(tube, s, dt=0.1)))
    assert tube.margin > 0.3
    states = np.zeros((21, 2))
    wide = widen(tube, s, states, ("x", "y"), dt=0.1, target=0.2)
    m = float(verify(wide, s, dt=0.1))
    assert m >= 0.9 * 0.2 - 1e-6 and abs(m - wide.margin) < 1e-6
    tf = np.linspace(0, 2, 201)
    lo2, hi2 = wide.at_np(tf)
    lo1, hi1 = tube.at_np(tf)
    assert np.all(lo2 <= lo1 + 1e-5) and np.all(hi2 >= hi1 - 1e-5)  # only wider
    assert wide.meta["widened"]["lambda"] > 0
    # O's nearest face (x = 0.8) is 0.8 away, the walls 1: the room is 0.8 less the kept 0.2,
    # in both variables (O reads both).
    np.testing.assert_allclose(hi2, 0.6, atol=0.02)


def test_plan_tube_widens_a_turtlebot_tube_in_the_open():
    # plan_tube(widen=True): the same reference, a certified tube at least as wide everywhere and
    # wider away from the obstacle; the tube file records it.
    import envs
    from stt_rl import stl
    from stt_rl.plan import PlanSettings, plan_tube
    spec = stl.spec_from_dict({"variables": ["x", "y", "theta"], "horizon": 3.0,
                               "formula": "G[0,3] !in(O) & F[2,3] in(G)",
                               "regions": {"O": {"x": [1.5, 2.5], "y": [-1, 1.2]}, "G": {"x": [4, 5], "y": [-0.5, 0.5]}},
                               "initial": {"x": [0, 0.4], "y": [0, 0.4], "theta": [-0.2, 0.2]}})
    env = envs.dynamics("turtlebot", horizon=3.0)
    fast = PlanSettings(restarts=1, samples=64, mppi_iterations=2, refine_iterations=15, stride=0.3)
    tube = plan_tube(spec, env, shape="ball", settings=fast, widen=True)
    assert tube.meta["plan"]["widen"] is True
    assert float(verify(tube, spec)) == pytest.approx(tube.margin, abs=1e-6) and tube.margin > 0
    t = np.asarray(tube.meta["reference"]["t"])
    X = np.asarray(tube.meta["reference"]["states"])[:, :2]
    c, r = tube.at_np(t)
    assert np.all(np.linalg.norm(X - c, axis=-1) <= r + 1e-4)  # it holds the reference
    # Before the goal, in the open: the obstacle and the goal's faces leave room.
    assert tube.meta["widened"]["lambda"] > 0
    assert tube.meta["widened"]["uniform_margin"] >= tube.margin
