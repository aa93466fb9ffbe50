"""The reference planned again from the tracker's worst start.

    tube = replan_from_worst(plan_from, tube, times=2)
    tube = plan_whole(plan_for, spec, dwell=0.1, slack=0.5, dt=0.1, times=2)

One reference serves every start of the initial set: its tracker (``tracker.tune_gains``) pulls
each closed loop onto it. On an unstable system with a wide initial set, a reference planned
from the set's centre may leave its tracker too little input to catch the far corner (held-out
``cp_recover_tilt``: a pole leaning 0.3-0.5 rad and falling at up to 0.5 rad/s; the closed loop
from the worst start diverged, robustness -395). Planned from that corner instead, the
reference is the hard start's own plan, and the easier starts converge onto it (worst +0.098).
So where the chosen tracker misses the spec from some start of the judge's, the whole plan is
made again from the worst of them, and the tube whose tracker keeps the larger worst case wins.
"""
from __future__ import annotations

import functools
import sys
from typing import Callable

from stt_rl.tubes.errors import TubeInfeasibleError, TubeTimeoutError

from .dwell import plan_with_dwell
from .errors import PlanInfeasibleError

__all__ = ["replan_from_worst", "tracker_worst", "plan_whole"]


def tracker_worst(tube) -> tuple[float, list | None]:
    """(worst robustness of the chosen tracker's closed loops, the start it came from) of a
    planned tube (its ``meta["reference"]["tracker"]``); (inf, None) for a tube with no tracker
    report."""
    tr = (tube.meta.get("reference") or {}).get("tracker") or {}
    if "chosen_worst" not in tr:
        return float("inf"), None
    return float(tr["chosen_worst"]), tr.get("worst_start")


def replan_from_worst(plan_from: Callable, tube, times: int = 2, note=None):
    """``tube``, or a tube ``plan_from(start)`` planned from its tracker's worst start where that
    tracker misses the spec from some start (worst robustness <= 0), up to ``times`` times while
    each keeps a larger worst case. ``plan_from(start)``: the whole plan (the dwell's attempt
    included) with the reference starting at ``start``. A plan that fails there keeps the
    tube before it. Each attempt is a line to ``note`` (default: stderr); the kept tube's meta
    records the starts planned from (``meta["plan"]["replanned_from"]``)."""
    say = note or (lambda line: print(line, file=sys.stderr))
    starts: list = []
    for _ in range(int(times)):
        worst, start = tracker_worst(tube)
        if worst > 0 or start is None:
            break
        head = ("note: the reference's tracker misses the spec from a start of the initial set (worst "
                f"robustness {worst:.4g} from (" + ", ".join(f"{v:.4g}" for v in start) + "))")
        try:
            alt = plan_from(start)
        except (PlanInfeasibleError, TubeInfeasibleError, TubeTimeoutError) as e:
            say(f"{head}; a plan from that start failed too ({str(e).splitlines()[0]})")
            break
        alt_worst, _ = tracker_worst(alt)
        say(f"{head}; planned again from that start: worst {alt_worst:.4g}"
            + ("" if alt_worst > worst else ", not kept"))
        if not alt_worst > worst:
            break
        starts.append([float(v) for v in start])
        tube = alt
    if starts:
        meta = dict(tube.meta)
        meta["plan"] = dict(meta.get("plan") or {}, replanned_from=starts)
        tube = tube.with_margin(tube.margin, meta)
    return tube


def plan_whole(plan_for: Callable, spec, *, dwell: float, slack: float, dt: float, until: str = "paper",
               times: int = 2):
    """The whole plan of a training run: ``plan_with_dwell`` (where ``dwell`` > 0 seconds; else
    ``plan_for(spec)``) from the initial set's centre, then ``replan_from_worst`` up to ``times``
    times. ``plan_for(spec, reference=None, variables=None, start=None, attempt=False)``: one ``plan_tube``."""
    def plan_from(start=None):
        at = functools.partial(plan_for, start=start)
        return at(spec) if dwell <= 0 else plan_with_dwell(at, spec, dwell, slack, dt, until)

    return replan_from_worst(plan_from, plan_from(), times)
