"""The reference planned again from the tracker's worst start (plan.replan_from_worst), and the
planner's ``start`` (where the reference starts)."""
import numpy as np
import pytest

import envs
from stt_rl import plan, stl
from stt_rl.plan.replan import tracker_worst


class _Tube:
    def __init__(self, worst, start=(0.0, 1.0), name="t"):
        self.name, self.margin = name, 0.1
        self.meta = {"reference": {"tracker": {"chosen_worst": worst, "worst_start": list(start)}}, "plan": {}}

    def with_margin(self, margin, meta):
        t = _Tube(0.0, name=self.name)
        t.margin, t.meta = margin, meta
        return t


def test_a_tracker_that_meets_the_spec_everywhere_is_kept_without_a_second_plan():
    def plan_from(start):
        raise AssertionError("no second plan where every start is met")
    t = _Tube(0.05)
    assert plan.replan_from_worst(plan_from, t, 2, note=lambda s: None) is t


def test_the_plan_from_the_worst_start_replaces_one_whose_tracker_misses_and_is_recorded():
    calls, notes = [], []
    later = {(-1.0, 2.0): _Tube(-0.2, start=(3.0, 4.0), name="second"), (3.0, 4.0): _Tube(0.09, name="third")}

    def plan_from(start):
        calls.append(tuple(start))
        return later[tuple(start)]
    out = plan.replan_from_worst(plan_from, _Tube(-395.0, start=(-1.0, 2.0)), 2, note=notes.append)
    assert calls == [(-1.0, 2.0), (3.0, 4.0)]  # again from the second plan's own worst start
    assert out.name == "third" and tracker_worst(out)[0] == 0.09
    assert out.meta["plan"]["replanned_from"] == [[-1.0, 2.0], [3.0, 4.0]]
    assert len(notes) == 2 and "-395" in notes[0] and "(-1, 2)" in notes[0] and "planned again" in notes[0]


def test_at_most_times_plans_and_a_worse_one_is_not_kept():
    notes = []
    first = _Tube(-0.3, start=(1.0, 1.0))
    out = plan.replan_from_worst(lambda s: _Tube(-0.5), first, 2, note=notes.append)
    assert out is first and "not kept" in notes[0] and len(notes) == 1
    n = []
    out = plan.replan_from_worst(lambda s: _Tube(-0.1 + 0.01 * len(n)), _Tube(-0.3), 1, note=n.append)
    assert tracker_worst(out)[0] == pytest.approx(-0.1) and len(n) == 1  # times = 1: one more plan


def test_a_plan_that_fails_from_the_worst_start_keeps_the_tube_before_it():
    def plan_from(start):
        raise plan.PlanInfeasibleError("no plan within 85% of the input limits satisfies the spec\n  - x", (), -0.4)
    notes = []
    first = _Tube(-0.2)
    assert plan.replan_from_worst(plan_from, first, 2, note=notes.append) is first
    assert "failed too" in notes[0] and "no plan within 85%" in notes[0]


def test_the_whole_plan_from_the_centre_then_from_the_worst_start():
    """plan_whole (dwell 0: the spec itself): the first plan from the centre (start None), the
    second from its tracker's worst start, with the same spec."""
    seen = []

    def plan_for(s, reference=None, variables=None, start=None):
        seen.append((s, start))
        return _Tube(-1.0, start=(7.0, 8.0)) if start is None else _Tube(0.2)
    out = plan.plan_whole(plan_for, "spec", dwell=0.0, slack=0.5, dt=0.1, times=2)
    assert seen == [("spec", None), ("spec", [7.0, 8.0])]
    assert tracker_worst(out)[0] == 0.2 and out.meta["plan"]["replanned_from"] == [[7.0, 8.0]]


def test_a_tube_without_a_tracker_report_is_kept():
    t = _Tube(0.0)
    t.meta = {}
    assert plan.replan_from_worst(lambda s: 1 / 0, t, 2) is t and tracker_worst(t) == (float("inf"), None)


def test_the_planner_start_must_be_a_state_in_the_initial_set():
    env = envs.dynamics("spacecraft")
    spec = stl.spec_from_toml('''
        [spec]
        variables = ["w1", "w2", "w3"]
        horizon = 3.0
        formula = "F[1,3] (w1 >= 0.2)"
        initial = { w1 = [0, 0.1], w2 = [0, 0.1], w3 = [0, 0.1] }
    ''')
    with pytest.raises(ValueError, match="not a state in the initial set"):
        plan.plan_tube(spec, env, start=[0.5, 0.0, 0.0])
    with pytest.raises(ValueError, match="not a state in the initial set"):
        plan.plan_tube(spec, env, start=[0.05, 0.0])
    system = plan.system_of(env, spec)
    np.testing.assert_allclose(system.x0, [0.05, 0.05, 0.05])
    np.testing.assert_allclose(system._replace(start=np.asarray([0.1, 0.0, 0.1])).x0, [0.1, 0.0, 0.1])
