"""The warm start's MILP (plan._warm_start_milp): first within plan.WARM_START_S, its best
solution so far taken; with none by then, again with the whole time limit; a time limit at or
under the cap is the user's own (one solve)."""
import pytest

from stt_rl import plan
from stt_rl.tubes.errors import TubeTimeoutError


@pytest.fixture()
def calls(monkeypatch):
    seen = []

    def fake(spec, *, shape, verify, time_limit=None, **kw):
        seen.append(time_limit)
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
    assert seen == [plan.WARM_START_S]


def test_the_whole_limit_when_the_cap_finds_nothing(calls):
    seen, fake = calls
    fake.fail_first = True
    assert plan._warm_start_milp("spec", "rect", {"dt": 0.1, "time_limit": 60.0}) == "tube"
    assert seen == [plan.WARM_START_S, 60.0]


def test_a_short_limit_is_the_users(calls):
    seen, fake = calls
    fake.fail_first = True
    with pytest.raises(TubeTimeoutError):
        plan._warm_start_milp("spec", "rect", {"dt": 0.1, "time_limit": 2.0})
    assert seen == [2.0]
