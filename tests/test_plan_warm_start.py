"""The warm start's MILP (plan._warm_start_milp): first with plan.WARM_START_NODES nodes, its
best solution so far taken; with none by then, again to the MILP's own limits; a node limit the
settings give is theirs (one solve)."""
import pytest

from stt_rl import plan
from stt_rl.tubes.errors import TubeTimeoutError


@pytest.fixture()
def calls(monkeypatch):
    seen = []

    def fake(spec, *, shape, verify, node_limit=None, **kw):
        seen.append(node_limit)
        assert verify is False and shape == "rect" and kw == {"dt": 0.1}
        if fake.fail_first and len(seen) == 1:
            raise TubeTimeoutError("no solution yet")
        return "tube"

    fake.fail_first = False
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
