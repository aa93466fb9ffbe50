"""The warm start's MILP (plan._warm_start_milp): first with plan.WARM_START_NODES nodes, its
best solution so far taken; with none by then, again with plan.WARM_START_TIME_LIMIT (or the
settings' own time limit); a node limit the settings give is theirs (one solve); a planning aid's
attempt stops at the node limit."""
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from stt_rl import plan
from stt_rl.tubes.errors import TubeTimeoutError


@pytest.fixture()
def calls(monkeypatch):
    seen = []

    def fake(spec, *, shape, verify, node_limit=None, time_limit=None, **kw):
        seen.append(node_limit)
        fake.time_limits.append(time_limit)
        assert verify is False and shape == "rect" and kw == {"dt": 0.1}
        if fake.fail_first and len(seen) == 1:
            raise TubeTimeoutError("no solution yet")
        return "tube"

    fake.fail_first, fake.time_limits = False, []
    monkeypatch.setattr(plan, "synthesize", fake)
    return seen, fake


def test_the_cap_first(calls):
    seen, _ = calls
    assert plan._warm_start_milp("spec", "rect", {"dt": 0.1}) == "tube"
    assert seen == [plan.WARM_START_NODES]


def test_the_own_limits_when_the_cap_finds_nothing(calls):
    seen, fake = calls
    fake.fail_first = True
    assert plan._warm_start_milp("spec", "rect", {"dt": 0.1}) == "tube"
    assert seen == [plan.WARM_START_NODES, None]
    assert fake.time_limits == [None, plan.WARM_START_TIME_LIMIT]  # the warm start's own, not 30 s
    seen.clear(), fake.time_limits.clear()
    assert plan._warm_start_milp("spec", "rect", {"dt": 0.1, "time_limit": 5.0}) == "tube"
    assert fake.time_limits == [5.0, 5.0]  # the settings' own time limit


def test_an_attempt_stops_at_the_node_limit(calls):
    seen, fake = calls
    fake.fail_first = True
    with pytest.raises(TubeTimeoutError):
        plan._warm_start_milp("spec", "rect", {"dt": 0.1}, attempt=True)
    assert seen == [plan.WARM_START_NODES]


def test_an_attempt_s_finer_knots_stop_at_the_node_limit_too(monkeypatch):
    # The stronger spec's MILP infeasible with the automatic knots, its finer-knots MILP with no
    # tube in the node limit: the attempt ends there (the first error), with no full solve of
    # the finer MILP (tb_bell_dash_implication's attempt spent 59 s in one).
    from stt_rl.tubes.errors import TubeInfeasibleError

    seen = []

    def fake(spec, shape, kw, attempt=False):
        seen.append(("finer" if "segments" in kw else "auto", attempt))
        if "segments" not in kw:
            raise TubeInfeasibleError("no tube with the automatic knots")
        raise TubeTimeoutError("no tube within the node limit")

    monkeypatch.setattr(plan, "_milp", fake)
    monkeypatch.setattr(plan, "_finer_settings", lambda spec, kw: {**kw, "segments": 64})
    with pytest.raises(TubeInfeasibleError, match="automatic knots"):
        plan._warm_start_milp("spec", "rect", {"dt": 0.1}, attempt=True)
    assert seen == [("auto", True), ("finer", True)]
    seen.clear()
    with pytest.raises(TubeInfeasibleError):
        plan._warm_start_milp("spec", "rect", {"dt": 0.1})
    assert seen == [("auto", False), ("finer", False)]  # the spec's own: its finer MILP solves in full


def test_a_node_limit_of_the_settings_is_theirs(calls):
    seen, fake = calls
    fake.fail_first = True
    with pytest.raises(TubeTimeoutError):
        plan._warm_start_milp("spec", "rect", {"dt": 0.1, "node_limit": 50})
    assert seen == [50]


def test_node_limit_is_a_checked_setting_handed_to_the_solver():
    from pathlib import Path

    from stt_rl.stl import spec_from_toml
    from stt_rl.tubes import synthesize
    from stt_rl.tubes.errors import TubeSettingsError
    from stt_rl.tubes.settings import SynthesisSettings

    for bad in (-1, 1.5, True):
        with pytest.raises(TubeSettingsError, match="node_limit"):
            SynthesisSettings(node_limit=bad)
    spec = spec_from_toml((Path(__file__).resolve().parents[1] / "experiments" / "quickstart.toml").read_text())
    free = synthesize(spec, shape="ball", dt=0.1, verify=False)
    capped = synthesize(spec, shape="ball", dt=0.1, verify=False, node_limit=100000)
    assert capped.meta["synthesis"]["settings"]["node_limit"] == 100000
    assert capped.meta["synthesis"]["milp_margin"] == pytest.approx(free.meta["synthesis"]["milp_margin"])


def test_a_node_limit_is_named_in_the_timeout_error():
    import types

    from stt_rl.tubes.milp import timeout_error
    from stt_rl.tubes.settings import SynthesisSettings

    model = lambda st: types.SimpleNamespace(st=st, nb=12, rows=34)  # noqa: E731
    capped = str(timeout_error(model(SynthesisSettings(node_limit=1500)), 30.0))
    assert "time_limit=30 s or node_limit=1500 without finding a tube" in capped
    assert "node_limit" not in str(timeout_error(model(SynthesisSettings()), 30.0))


OSCILLATE = """[spec]
variables = ["w1", "w2", "w3"]
horizon = 13.0
formula = "G[0,10] F[0,3] (w1 >= 0.5) & G[0,10] F[0,3] (w1 <= -0.5)"
initial = { w1 = [-0.1, 0.1], w2 = [-0.1, 0.1], w3 = [-0.1, 0.1] }
"""


def test_no_tube_with_the_automatic_knots_then_finer_knots_and_wider_ranges():
    """A spec that swings w1 both ways in every 3 s window has no MILP tube with the automatic
    1 s knots inside its thresholds' ranges (the real MILP, not a stub), and one with
    FINER_KNOTS times the knots and ranges padded by half their width; settings the caller gave
    are kept, and the first MILP's error stands."""
    from stt_rl.stl import spec_from_toml
    from stt_rl.tubes import synthesize
    from stt_rl.tubes.errors import TubeInfeasibleError
    from stt_rl.tubes.settings import auto_segments
    spec = spec_from_toml(OSCILLATE)
    with pytest.raises(TubeInfeasibleError):
        synthesize(spec, shape="rect", dt=0.1, verify=False)
    tube = plan._warm_start_milp(spec, "rect", {"dt": 0.1})
    assert tube.basis.segments == plan.FINER_KNOTS * auto_segments(spec.formula, 13.0, 0.1)
    with pytest.raises(TubeInfeasibleError):
        plan._warm_start_milp(spec, "rect", {"dt": 0.1, "segments": 13})


SHUTTLE = """[spec]
variables = ["x", "y", "theta"]
horizon = 15.0
formula = "G[0,12] F[0,2.5] (x >= 9) & G[0,12] F[0,2.5] (x <= 5) & G[0,15] in(W)"
regions = { W = { x = [0, 14], y = [0, 8] } }
initial = { x = [6, 8], y = [3, 5], theta = [-0.5, 0.5] }
"""


def test_two_recurrences_with_one_window_get_room_for_their_witnesses():
    """G[0,12] F[0,2.5] of two exclusive literals (held-out tb_short_window_shuttle): chunked as
    long as the window allows (2.4 s), each chunk has one 0.1 s witness slot, the same for both,
    so no tube has them, even with the finer knots; with plan.FINER_WITNESS_ROOM of the window
    left to the witnesses the warm start's second MILP finds one, and tubes.verify certifies it."""
    from stt_rl.stl import spec_from_toml
    from stt_rl.tubes import synthesize, verify
    from stt_rl.tubes.errors import TubeInfeasibleError
    spec = spec_from_toml(SHUTTLE)
    finer = plan._finer_settings(spec, {"dt": 0.1})
    assert finer["witness_room"] == plan.FINER_WITNESS_ROOM
    with pytest.raises(TubeInfeasibleError):
        synthesize(spec, shape="rect", verify=False, **{**finer, "witness_room": 0.0})
    tube = plan._warm_start_milp(spec, "rect", {"dt": 0.1})
    assert tube.basis.segments == finer["segments"]
    assert float(verify(tube, spec, dt=0.1)) > 0
    # a room the config sets is kept
    assert plan._finer_settings(spec, {"dt": 0.1, "witness_room": 0.2})["witness_room"] == 0.2


# ------------------------------------------------------------------ the blended warm start's path

class _Tube:
    """A stand-in for a MILP tube: ``at_np(t)`` gives (a, b) = the box [lo, hi] or the ball
    (centre, radius) at the times t, from tables over the steps."""

    def __init__(self, shape, a, b):
        self.shape, self.variables, self._a, self._b = shape, ("x", "y"), np.asarray(a), np.asarray(b)

    def at_np(self, t):
        return self._a, self._b


def _system(x0, dt=0.1):
    """A start x0 off the initial box's centre (a reference planned from another start)."""
    import types
    return types.SimpleNamespace(x0=np.asarray(x0, np.float64), dt=dt, state_names=("x", "y", "theta"),
                                 init_lo=np.asarray([-1.0, -1.0, 0.1]), init_hi=np.asarray([1.0, 1.0, 0.7]))


@settings(max_examples=40, deadline=None)
@given(st.floats(-3, 3), st.floats(-3, 3), st.floats(0.1, 2.0), st.sampled_from(["rect", "ball"]),
       st.floats(0.05, 1.0))
def test_blended_warm_start_starts_at_the_initial_state_and_stays_in_the_tube(cx, cy, half, shape, tau):
    """The blended path starts at x0, moves towards the tube's centre as a first-order lag of
    time constant ``blend`` (each step at most the lag's share of the way), never leaves the tube
    shrunk by BLEND_INSET, and reaches the centre where the tube is still; blend = 0 is the centre
    itself (the MILP's path)."""
    steps = 80
    centre = np.tile([cx, cy], (steps + 1, 1))
    if shape == "rect":
        a, b = centre - half, centre + half
    else:
        a, b = centre, np.full((steps + 1, 1), half)
    tube = _Tube(shape, a, b)
    x0 = [0.0, 0.0, 0.3]
    system = _system(x0)
    plain = plan.warm_start(None, system, tube, steps)
    np.testing.assert_allclose(plain[1:, :2], centre[1:], atol=1e-9)
    # the variables the tube does not name: the start, then the initial box's centre
    np.testing.assert_allclose(plain[:, 2], [0.3] + [0.4] * steps)
    g = plan.warm_start(None, system, tube, steps, blend=tau)
    np.testing.assert_allclose(g[0], x0, atol=1e-12)
    np.testing.assert_allclose(g[:, 2], plain[:, 2])
    p = g[1:, :2]
    if shape == "rect":
        inset = plan.BLEND_INSET * (b - a)[1:]
        assert np.all(p >= a[1:] + inset - 1e-9) and np.all(p <= b[1:] - inset + 1e-9)
    else:
        assert np.all(np.linalg.norm(p - a[1:], axis=1) <= (1 - plan.BLEND_INSET) * half + 1e-9)
    # Each step takes the lag's share of the way to the (still) centre, and the clip, a
    # projection onto a convex set holding the centre, only brings it nearer.
    gain = 1 - math.exp(-0.1 / tau)
    d = np.linalg.norm(g[:, :2] - centre, axis=1)
    bound = (1 - gain) ** np.arange(steps + 1) * d[0]
    assert np.all(d <= bound + 1e-9)

