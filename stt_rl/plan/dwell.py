"""A stronger spec to plan for: every eventuality met early in its window and held for a while.

    strong = dwell_spec(spec, delta=0.1, slack=0.5)
    # F[a,b] phi  ->  F[a, b - slack (b - a) - delta] G[0, delta] phi

A reference that satisfies F[a,b] phi at a single sample in the window's last step -- it
crosses a goal that the system cannot hold, just in time -- leaves a policy no slack: tracking
it a little late or a little off the crossing misses the goal, and the certified tube around it
must squeeze the whole crossing into that one sample. Planning for the stronger version makes
the reference meet phi on consecutive samples (``delta``) and before the last ``slack`` share of
the window, so a policy that lags it still meets the spec itself.

``dwell`` rewrites the formula in negation normal form: every F[a,b] phi with b - a >= delta
becomes F[a, max(a, b - slack (b - a) - delta)] G[0, delta] phi (windows shorter than delta are
kept). Only eventualities outside every other temporal operator are rewritten (reached
through conjunctions and disjunctions of the negation normal form): in G F the stronger version
asks for a visit every period, and on the suite's G F specs it cost most of the planned margin.
The result implies the original (at every t its robustness is no larger), so a tube
certified for it satisfies the original; the caller certifies the tube for the original spec
again with ``tubes.verify``.
"""
from __future__ import annotations

import dataclasses
import sys
import time
from typing import Callable

import numpy as np

from stt_rl.stl import robustness as monitor
from stt_rl.stl.formula import Always, And, Eventually, Or, nnf
from stt_rl.tubes.errors import TubeInfeasibleError, TubeTimeoutError
from stt_rl.tubes.verify import verify
from stt_rl.xla import on_host

from .errors import PlanInfeasibleError

__all__ = ["dwell", "dwell_spec", "plan_with_dwell", "robustness_on", "REUSE_SHARE"]

# The stronger spec's best plan serves the spec itself when its robustness there is at least this
# share of how far it missed the stronger one (a plan that missed by far more than it meets the
# spec by is a poor reference: the spec's own plan is made instead).
REUSE_SHARE = 0.25


def dwell(formula, delta: float, slack: float = 0.0):
    """``formula`` with each eventuality F[a,b] phi (negation normal form) that spans at least
    ``delta`` seconds made F[a, max(a, b - slack (b - a) - delta)] G[0, delta] phi (module doc),
    outside every other temporal operator (nested ones, as in G F, are kept); ``slack`` in [0, 1)."""
    if not delta > 0:
        raise ValueError(f"dwell: delta must be positive, got {delta!r}")
    if not 0.0 <= slack < 1.0:
        raise ValueError(f"dwell: slack must be in [0, 1), got {slack!r}")

    def walk(f):
        # Only eventualities outside every other temporal operator: under G (a recurrence, G F)
        # the stronger version asks for a visit every period, and on the spec suite's G F specs it
        # cost most of the planned margin (a shuttle's 0.031 -> 0.005) for nothing to gain.
        if isinstance(f, (And, Or)):
            return type(f)(tuple(walk(a) for a in f.args))
        if isinstance(f, Eventually) and f.b - f.a >= delta - 1e-9:
            end = round(f.b - slack * (f.b - f.a) - delta, 9)
            return Eventually(f.a, max(f.a, end), Always(0.0, delta, f.arg))
        return f  # an atom, a temporal operator's scope, true, false

    g = walk(nnf(formula))
    if getattr(formula, "signal_variables", None) is not None:
        g = g.with_variables(formula.signal_variables)
    return g


def dwell_spec(spec, delta: float, slack: float = 0.0):
    """``spec`` (a ``Spec``) with its formula made ``dwell(formula, delta, slack)``; its text
    names the rewrite."""
    f = dwell(spec.formula, delta, slack)
    return dataclasses.replace(spec, formula=f, text=f"{f}  (dwell {delta:g} s, slack {slack:g}, of: "
                                                      f"{spec.text or spec.formula})")


def plan_with_dwell(plan_for: Callable, spec, seconds: float, slack: float, dt: float,
                    until: str = "paper", note=None):
    """The tube ``plan_for(dwell_spec(spec, seconds, slack))`` (a planned Tube), certified by
    ``tubes.verify`` for `spec` itself -- its margin and meta those for `spec`, the stronger
    spec's in ``meta["plan"]["dwell"]` -- or, where no plan meets the stronger spec (a plan or
    MILP error), ``plan_for(spec)`` after a line to `note` (default: stderr). The stronger spec
    is planned with ``attempt=True`` (``plan_tube``: its warm start's MILP gets only its node
    limit). `dt`: the
    reference's sampling period, for its robustness on `spec`."""
    strong = dwell_spec(spec, seconds, slack)
    if str(strong.formula) == str(nnf(spec.formula)):  # no eventuality to strengthen
        return plan_for(spec)
    t0 = time.perf_counter()
    try:
        tube = plan_for(strong, attempt=True)
    except (PlanInfeasibleError, TubeInfeasibleError, TubeTimeoutError) as e:
        # The error's first line, and its first culprit where it lists them ("...:" then "  - ...").
        lines = str(e).splitlines()
        # A plan may meet the stronger spec yet leave no certified tube around it.
        met = isinstance(e, PlanInfeasibleError) and e.best > 0
        if isinstance(e, PlanInfeasibleError):
            why = (f"its best plan meets it at robustness {e.best:.4g}, but no tube around that plan "
                   "certifies" if met else f"best robustness {e.best:.4g}")
        else:
            why = lines[0] + (" " + lines[1].strip()[2:] if lines[0].endswith(":") and len(lines) > 1 else "")
        head = (f"note: no {'certified tube' if met else 'plan'} meets the spec with each eventuality held "
                f"{seconds:g} s before the last {slack:g} of its window ({why})")
        best = getattr(e, "reference", None)
        if best is not None:
            # The best plan for the stronger spec, if it satisfies the spec itself: its tube, with
            # no second plan (which would compile the planner's programs again).
            try:
                tube = plan_for(spec, reference=best, variables=e.variables)
            except (PlanInfeasibleError, TubeInfeasibleError, TubeTimeoutError):
                pass
            else:
                r = tube.meta["reference"]["robustness"]
                if r >= REUSE_SHARE * max(abs(e.best), r):
                    print(f"{head}; its best plan meets the spec itself (robustness {r:.4g}): the tube "
                          "around it", file=note or sys.stderr)
                    meta = dict(tube.meta)
                    meta["plan"] = {**meta["plan"], "dwell": {"seconds": seconds, "slack": slack,
                                                              "planned_for": str(strong.formula),
                                                              "reference_robustness_planned_for": e.best,
                                                              "met": False}}
                    return _timed(tube.with_margin(tube.margin, meta), t0)
        print(f"{head}; planning for the spec itself", file=note or sys.stderr)
        return _timed(plan_for(spec), t0)
    with on_host():
        margin = float(verify(tube, spec))
    if not margin > 0:  # cannot happen for a sound verify: the stronger spec implies the spec
        raise PlanInfeasibleError(f"the tube planned with a dwell is not certified for the spec "
                                  f"(margin {margin:.4g})", (), float("nan"))
    meta = dict(tube.meta)
    meta["spec"] = {**meta.get("spec", {}), "text": spec.text or str(spec.formula), "formula": str(spec.formula)}
    ref = dict(meta["reference"])
    meta["plan"] = {**meta["plan"], "dwell": {"seconds": seconds, "slack": slack, "planned_for": str(strong.formula),
                                              "margin_planned_for": tube.margin,
                                              "reference_robustness_planned_for": ref["robustness"]}}
    with on_host():
        ref["robustness"] = robustness_on(spec, ref["state_names"], ref["states"], dt, until)
    meta["reference"] = ref
    return _timed(tube.with_margin(margin, meta), t0)


def robustness_on(spec, state_names, states, dt: float, until: str = "paper", formula=None) -> float:
    """The monitor's robustness of ``formula`` (default: the spec's; one over the spec's
    variables) on ``states`` [T+1, n], named ``state_names`` and sampled every ``dt`` s."""
    names = list(state_names)
    x = np.asarray(states, np.float32)[:, [names.index(v) for v in spec.variables]]
    f = spec.formula if formula is None else formula
    return float(monitor(f, x, float(dt), variables=tuple(spec.variables), until=until, backend="numpy"))


def _timed(tube, t0: float):
    """``tube`` with its meta's total times (plan and synthesis) made the whole of
    ``plan_with_dwell`` since ``t0``: both attempts where the first failed (the last one's own
    total kept as ``time_last_attempt_s``)."""
    meta = dict(tube.meta)
    total = time.perf_counter() - t0
    plan = dict(meta.get("plan", {}))
    plan["time_last_attempt_s"] = plan.get("time_total_s")
    plan["time_total_s"] = total
    meta["plan"] = plan
    meta["synthesis"] = {**meta.get("synthesis", {}), "time_total_s": total}
    return tube.with_margin(tube.margin, meta)
