"""stt_rl.plan: dynamics-aware tubes -- a reference the system can fly, and a tube around it.

    tube = plan_tube(spec, envs.dynamics("cartpole"), shape="rect")

The MILP synthesizer (``stt_rl.tubes.synthesize``) knows the spec but not the system, so its
tube may ask for motions the system cannot make within its input limits (hold a spacecraft's
rates where the gyroscopic torque alone exceeds the limit; tilt a cart-pole's pole within a band
no swing-up fits). Here, when the system is known:

1. the MILP tube's centre is the warm start (it settles the spec's logic);
2. ``plan_reference`` finds (x*(t), u*(t)) under the env's own step with every input inside
   ``input_fraction`` of the input set, satisfying the spec with a margin (receding-horizon
   MPPI, then iLQR on the smooth robustness; modules mpc, ilqr, smooth), each input held over
   several env steps where the env's step is shorter than ``PlanSettings.plan_step`` and the
   reference then flown at the env's dt (module hold);
3. ``tune_gains`` picks the reference's tracker among four TVLQR families (the planner's and
   three weighted by the reference's range and the spec's tolerances), each scaled, by the
   worst-case robustness of its closed loops from the initial set (module tracker);
4. ``tube_around`` builds the widest tube around x*(t) that ``tubes.verify`` certifies
   (module funnel).

The tube file records the reference (states, inputs, TVLQR gains, its robustness and peak input) and the
planner's settings and timings. A spec the system cannot satisfy within its limits raises
``PlanInfeasibleError``, naming the sub-formulas and windows the best plan missed.
"""
from __future__ import annotations

import dataclasses
import sys
import time

import numpy as np

from stt_rl.stl.formula import And, Or, nnf, subformulas
from stt_rl.tubes.errors import TubeInfeasibleError, TubeTimeoutError
from stt_rl.tubes.settings import MAX_SEGMENTS, auto_segments, initial_box, tube_variables, variable_ranges
from stt_rl.tubes.synthesize import synthesize
from stt_rl.xla import on_host

from . import room
from .dwell import plan_with_dwell, robustness_on
from .errors import PlanInfeasibleError
from .funnel import tube_around
from .hold import Expander, expand, held, hold_of
from .reference import _TEMPORAL, PlanSettings, Programs, Reference, plan_reference, state_scales
from .replan import plan_whole, replan_from_worst
from .system import System, input_ratio, system_of
from .tracker import Judge, retrack, tune_gains

__all__ = ["plan_tube", "plan_reference", "tube_around", "system_of", "PlanSettings", "Reference",
           "System", "PlanInfeasibleError", "warm_start", "plan_with_dwell", "replan_from_worst",
           "plan_whole"]


WARM_START_NODES = 1500
"""Branch-and-bound nodes the warm start's MILP gets before its best solution so far is taken:
the warm start needs the MILP's logic (which region, which side, when), not a proven optimum, and
HiGHS finds its solutions early and spends the rest proving them (a 30 s passage: the optimum at
node 313, the proof at 8584, 15.4 s; the 50 s door shuttle: 2% off the optimum at node 1146, the
proof at 3194). A node limit, not a time limit: the same warm start on every machine. With no
solution by then, the MILP runs on (``WARM_START_TIME_LIMIT``)."""


WARM_START_TIME_LIMIT = 90.0
"""Seconds the warm start's MILP gets after its node limit, where the config sets no
``tube.time_limit`` (the synthesizer's own default is 30 s): a 1938-binary MILP (a three-stop
tour between four disks) found its tube within 30 s on the 2-core CPU and none on a GPU host's
CPU, four runs at a time there; the warm start has no other way to a plan."""


FINER_KNOTS = 4
"""The warm start's second MILP, where the first finds no tube: this many times the knot spans
(each at least two env steps) and ranges padded by half their width on each side."""
FINER_WITNESS_ROOM = 0.5
"""And half of each eventually's window left to its witness (tubes.SynthesisSettings.witness_room,
unless the config sets it): G[0,12] F[0,2.5] (x >= 9) & G[0,12] F[0,2.5] (x <= 5) compiled with
one witness slot per 2.4 s chunk put both recurrences' slots at the same times."""


def _warm_start_milp(spec, shape: str, kw: dict, attempt: bool = False):
    """The MILP tube (uncertified) whose centre is the warm start: its best solution after
    ``WARM_START_NODES`` nodes, where it has one by then (module constant). Where it finds none
    with the automatic knots and ranges, once more with finer knots and wider ranges
    (``FINER_KNOTS``): the MILP's tube holds each literal over whole hull cells, so a spec that
    swings a variable both ways within a short window (G[0,10] F[0,3] w1 >= 0.5 and the same
    for w1 <= -0.5) has no tube with 1 s knots held inside its thresholds, and one with 0.25 s
    knots and room to overshoot; and with room for each witness (``FINER_WITNESS_ROOM``). The
    error is the first MILP's. ``attempt``: only the node limit
    (a planning aid's spec, ``plan_with_dwell``'s stronger one: where that MILP finds no tube in
    the node limit, the spec's own plan is made instead of a full solve; a 1938-binary MILP for
    a three-stop disk tour ran its whole 30 s time limit there)."""
    try:
        return _milp(spec, shape, kw, attempt)
    except TubeInfeasibleError as first:
        finer = _finer_settings(spec, kw)
        if finer is None:
            raise
        try:
            return _milp(spec, shape, finer, attempt)
        except (TubeInfeasibleError, TubeTimeoutError):
            raise first from None


def _milp(spec, shape: str, kw: dict, attempt: bool = False):
    if not kw.get("node_limit"):
        try:
            return synthesize(spec, shape=shape, verify=False, **{**kw, "node_limit": WARM_START_NODES})
        except TubeTimeoutError:
            if attempt:
                raise
        # the full solve, with the warm start's own time limit unless the config sets one
        kw = {"time_limit": WARM_START_TIME_LIMIT, **kw}
    return synthesize(spec, shape=shape, verify=False, **kw)


def _finer_settings(spec, kw: dict) -> dict | None:
    """``kw`` with ``FINER_KNOTS`` times the automatic knot spans and the automatic ranges padded
    by half their width, or None where the caller set either (its settings are kept)."""
    if kw.get("segments") or kw.get("bounds") or kw.get("basis", "bspline") != "bspline":
        return None
    f = spec.formula
    tvars = tube_variables(spec, f, kw.get("variables"))
    dt, T = float(kw["dt"]), float(spec.horizon)
    K = auto_segments(f, T, dt)
    finer = min(FINER_KNOTS * K, max(K, int(T / (2 * dt))), MAX_SEGMENTS)
    if finer <= K:
        return None
    ranges = variable_ranges(f, tvars, initial_box(spec, tvars), None)
    bounds = {v: [lo - 0.5 * (hi - lo), hi + 0.5 * (hi - lo)] for v, (lo, hi) in ranges.items()}
    return {"witness_room": FINER_WITNESS_ROOM, **kw, "segments": finer, "bounds": bounds}


BLEND_INSET = 0.1
"""The blended warm start stays this share of the tube's width (radius) inside its boundary."""


def warm_start(spec, system: System, tube, steps: int, blend: float = 0.0) -> np.ndarray:
    """[steps+1, n]: the reference's start (``system.x0``), then the MILP tube's centre in its
    variables and the initial set's centre in the others (a state path, not a trajectory: the
    planner makes it one). With ``blend`` > 0 (seconds) the path in the tube's variables leaves
    the start as a first-order lag of that time constant towards the centre, clipped to within
    ``BLEND_INSET`` of the tube's boundary, so it stays in the MILP's certified tube
    (``PlanSettings.blend``)."""
    names = tuple(system.state_names)
    t = np.arange(steps + 1) * system.dt
    a, b = tube.at_np(t)
    centre = 0.5 * (a + b) if tube.shape == "rect" else a
    guess = np.tile(0.5 * (system.init_lo + system.init_hi), (steps + 1, 1)).astype(np.float64)
    k = np.asarray([names.index(v) for v in tube.variables], int)
    guess[:, k] = centre
    guess[0] = system.x0
    if blend > 0:
        gain = 1.0 - np.exp(-float(system.dt) / float(blend))
        p = guess[0, k].copy()
        for j in range(1, steps + 1):
            p = p + gain * (centre[j] - p)
            if tube.shape == "rect":
                inset = BLEND_INSET * (b[j] - a[j])
                p = np.clip(p, a[j] + inset, b[j] - inset)
            else:
                d = p - a[j]
                r = (1.0 - BLEND_INSET) * float(np.ravel(b[j])[0])
                norm = float(np.linalg.norm(d))
                if norm > r:
                    p = a[j] + d * (r / norm)
            guess[j, k] = p
    return guess




def _window(f) -> tuple[float, float]:
    if isinstance(f, _TEMPORAL):
        return float(f.a), float(f.b)
    return 0.0, 0.0


def _culprits(spec, ref: Reference, until: str) -> list[tuple[str, tuple[float, float], float]]:
    """The sub-formulas of the spec (negation normal form) that the plan violates: through a
    conjunction each violated conjunct's, through a disjunction with atemporal disjuncts (an
    implication's negated antecedent, false at t = 0) its temporal ones'; a violated formula
    with none more specific is its own culprit."""
    def walk(f, r: float) -> list:
        if r > 0:
            return []
        out = []
        if isinstance(f, And):
            out = [c for p in f.args for c in walk(p, _robustness(spec, ref, until, p))]
        elif isinstance(f, Or):
            # The disjunction fails, so every disjunct does: the temporal ones are what missed.
            timed = [p for p in f.args if any(isinstance(g, _TEMPORAL) for g in subformulas(p))]
            if timed and len(timed) < len(f.args):
                g = timed[0] if len(timed) == 1 else Or(tuple(timed))
                out = walk(g, _robustness(spec, ref, until, g))
        return out or [(str(f), _window(f), r)]

    f = nnf(spec.formula)
    return walk(f, _robustness(spec, ref, until, f))


def plan_tube(spec, env, *, shape: str = "rect", variables=None, settings: PlanSettings = PlanSettings(),
              until: str = "paper", margin_share: float = 0.3, milp: dict | None = None,
              widen: bool = False, reference: Reference | None = None, start=None, attempt: bool = False):
    """A tube for ``spec`` that ``env`` (a bare ``envs.dynamics(...)`` env, or anything with
    ``flow`` or the pipeline methods, ``state_names``, ``dt``, ``input_set``) can track within
    ``settings.input_fraction`` of its input set. ``shape``: "rect" or "ball"; ``variables``:
    the tube's (default: those the formula reads); ``milp``: settings for the warm-start MILP
    (``tubes.synthesize`` keywords); ``widen``: let the tube out to the spec's room around the
    reference, time by time (``room.widen``). Returns a certified ``Tube`` whose meta holds the
    reference. Raises ``PlanInfeasibleError`` when no plan satisfies the spec, and the MILP's
    errors (``TubeInfeasibleError``...) when the spec is infeasible even without dynamics.
    ``reference``: a reference planned already (for a stronger spec: ``plan_with_dwell``), used
    as it is -- no MILP, no planning -- when it satisfies ``spec`` (with ``variables``, the tube's).
    ``start``: the state [n] the reference starts from, in the initial set (default: its centre;
    ``replan_from_worst`` plans from the tracker's worst start). ``attempt``: ``spec`` is a
    planning aid (``plan_with_dwell``'s stronger spec): its warm start's MILP gets only its node
    limit (``_warm_start_milp``), its planner no retries (``PlanSettings.retries``)."""
    with on_host():  # the planner's programs: tiny sequential work (stt_rl.xla.on_host)
        tube = _plan_tube(spec, env, shape=shape, variables=variables, settings=settings, until=until,
                          margin_share=margin_share, milp=milp, widen=widen, reference=reference, start=start,
                          attempt=attempt)
    return host_tube(tube)


def host_tube(tube):
    """``tube`` with its coefficients as arrays of the default device (made from numpy), where
    they were made on the host's CPU under ``on_host``."""
    return type(tube).from_numpy(tube.shape, tube.variables, tube.basis, tube.coefs_np(), tube.margin, tube.meta)


def _robustness(spec, ref: Reference, until: str, formula=None) -> float:
    """The monitor's robustness of ``spec`` (or of ``formula``, over its variables) on the
    reference's states."""
    return robustness_on(spec, ref.state_names, ref.states, ref.t[1] - ref.t[0], until, formula)


def _missed(e: PlanInfeasibleError) -> str:
    """What a plan that failed missed, in a few words."""
    if e.reference is not None:  # the planner's error (plan_tube raises the tube's without one)
        return f"no plan met the spec (best robustness {e.best:.4g})"
    return "no tube around its reference certified"


def _plan_tube(spec, env, **kw):
    pending: list = []  # the programs' compile thread, if any: not left running past the tube
    info: dict = {}
    try:
        try:
            return _plan_tube_steps(spec, env, pending=pending, info=info, **kw)
        except PlanInfeasibleError as e:
            # Planned with the input held over several env steps (PlanSettings.plan_step): where
            # that misses, the plan at the env's own dt (a planning aid's spec excepted; the MILP's
            # errors are the spec's, whatever the step).
            if info.get("hold", 1) == 1 or kw.get("attempt"):
                raise
            print(f"note: planned with a {info['step']:g} s step, {_missed(e)}; planning again at the env's dt",
                  file=sys.stderr)
            return _plan_tube_steps(spec, env, pending=pending, info={}, hold=1, **kw)
    finally:
        for t in pending:
            t.join()


def _plan_tube_steps(spec, env, *, shape, variables, settings, until, margin_share, milp, widen, reference=None,
                     start=None, attempt=False, pending, info, hold=None):
    t_start = time.perf_counter()
    if attempt:  # a planning aid's spec: no retries either (the spec's own plan has them)
        settings = dataclasses.replace(settings, retries=0)
    system = system_of(env, spec, input_fraction=settings.input_fraction)
    if start is not None:
        start = np.asarray(start, np.float32).reshape(-1)
        if start.shape != (system.n,) or not np.all((start >= system.init_lo) & (start <= system.init_hi)):
            raise ValueError(f"start {start.tolist()} is not a state in the initial set "
                             f"[{system.init_lo.tolist()}, {system.init_hi.tolist()}] of {tuple(system.state_names)}")
        system = system._replace(start=start)
    dt = system.dt
    steps = int(round(float(spec.horizon) / dt))
    # The planner's step: each input held over k env steps (module hold), the reference then
    # flown at the env's dt; the warm start's MILP samples at that step too (a 30 s cart-pole
    # tour's dwell spec: 7.9 s at 0.02 s, 2.7 s at 0.04 s).
    k = info["hold"] = 1 if reference is not None else hold_of(dt, steps, settings.plan_step) if hold is None \
        else int(hold)
    info["step"] = k * dt
    psys = held(system, k)
    kw = dict(milp or {})
    kw["dt"] = max(float(kw.get("dt", dt)), k * dt)
    kw.setdefault("until", until)
    if variables is not None:
        kw["variables"] = tuple(variables)
    missing = [v for v in spec.variables if v not in system.state_names]
    if missing:
        raise ValueError(f"the spec's variables {missing} are not states of the system "
                         f"{tuple(system.state_names)}")

    def fine_robustness(X):
        return robustness_on(spec, system.state_names, X, dt, until)

    if reference is None:
        # The planner's iLQR compiles on a thread while the MILP solves (HiGHS lets go of the
        # GIL): what the warm start sets is its arguments (reference.Programs).
        programs = Programs(spec, psys, settings, steps // k, until)
        judge = Judge(spec, system, steps, until=until)  # the tracker's, compiled on the same thread
        expander = Expander(system, k, steps, settings.lqr_q, settings.lqr_r) if k > 1 else None
        # Joined once the tube is done or failed: a compile still running when the process
        # exits after an error (the MILP's) aborts it.
        pending.append(programs.start(after=(judge.compile,) + ((expander.compile,) if expander else ())))
        coarse = _warm_start_milp(spec, shape, kw, attempt)
        t_milp = time.perf_counter()
        tvars = tuple(coarse.variables)
        guess = warm_start(spec, system, coarse, steps, settings.blend)[::k].astype(np.float32)
        scales = state_scales(guess, psys)  # the planner's own (plan_reference), for the fine gains

        def planned(st):
            r = plan_reference(spec, psys, guess, st, tracked=tvars, until=until, programs=programs)
            return expand(r, expander, scales, fine_robustness)

        ref = planned(settings)
    else:
        t_milp = time.perf_counter()
        judge = None
        tvars = tuple(variables) if variables is not None else tuple(spec.variables)
        ref = reference._replace(robustness=_robustness(spec, reference, until))
    t_plan = time.perf_counter()
    if not ref.robustness > 0:
        culprits = _culprits(spec, ref, until)
        lines = "\n".join(f"  - {c}: window [{w[0]:g}, {w[1]:g}] s, robustness {r:.4g} on the best plan"
                          for c, w, r in culprits) or "  - (no single conjunct: their conjunction)"
        raise PlanInfeasibleError(
            f"no plan within {100 * settings.input_fraction:g}% of the input limits satisfies the "
            f"spec (best robustness {ref.robustness:.4g}, peak input {ref.peak_input_ratio:.3f} "
            f"of the limit). Not met:\n{lines}", culprits, ref.robustness, reference=ref, variables=tvars)
    marks = []

    def around(ref):
        """The tracker's gains: of four TVLQR families, each scaled, the one whose closed loops
        from the initial set keep the most robustness in the worst case (module tracker); then
        the certified tube around its runs (ValueError where none certifies)."""
        ref, sys_t = retrack(ref, system, settings)  # the tracker's own model, where it has one
        ref, tracking = tune_gains(ref, spec, sys_t, until=until, lqr_q=settings.lqr_q, lqr_r=settings.lqr_r,
                                   judge=judge)
        marks.append(time.perf_counter())
        return ref, sys_t, tracking, tube_around(ref, spec, sys_t, shape=shape, variables=tvars, until=until,
                                                 margin_share=margin_share)

    try:
        ref, system, tracking, tube = around(ref)
    except ValueError as e:  # the reference satisfies the spec, but no tube around it certifies
        # Plans from other seeds (PlanSettings.retries): a slew near the torque limit planned at
        # robustness 0.0099 from one seed, its tracker's closed loops outside the spec, and with
        # room from another.
        for j in range(settings.retries if reference is None else 0):
            seed = settings.seed + 100 * (j + 1)
            print(f"note: {e}; planning again from seed {seed}", file=sys.stderr)
            alt = planned(dataclasses.replace(settings, seed=seed))
            if not alt.robustness > 0:
                continue
            try:
                ref, system, tracking, tube = around(alt)
                break
            except ValueError:
                continue
        else:
            raise PlanInfeasibleError(f"{e}; tube.plan = false gives the MILP's tube alone", (), ref.robustness) from None
    t_track = marks[-1]
    if widen:
        tube = room.widen(tube, spec, ref.states, ref.state_names, dt=dt, target=margin_share * ref.robustness,
                          until=until)
    t_tube = time.perf_counter()
    meta = dict(tube.meta)
    meta["reference"] = {
        "t": np.round(ref.t, 9).tolist(), "state_names": list(ref.state_names),
        "states": ref.states.astype(np.float32).tolist(), "inputs": ref.inputs.astype(np.float32).tolist(),
        # The TVLQR along it, u = u*(t) - K(t) (x - x*(t)) (the drift envelope's tracker): the
        # training's default controller under the policy's correction (aids.reference_feedback).
        "gains": ref.gains.astype(np.float32).tolist(),
        "input_set": system.input_set.describe(), "peak_input_ratio": ref.peak_input_ratio,
        "robustness": ref.robustness, "input_fraction": settings.input_fraction,
        "tracker": tracking,
    }
    meta["plan"] = {
        "settings": {k: (list(v) if isinstance(v, tuple) else v)
                     for k, v in dataclasses.asdict(settings).items()},
        "margin_share": margin_share, "widen": widen, "milp_margin_uncertified": None, "step_s": k * dt,
        "time_milp_s": t_milp - t_start, "time_plan_s": t_plan - t_milp,
        "time_tracker_s": t_track - t_plan, "time_tube_s": t_tube - t_track, "time_total_s": t_tube - t_start,
    }
    meta["synthesis"] = {"method": "stt_rl.plan (reference + certified tube around it)",
                         "time_total_s": t_tube - t_start, "settings": {"dt": dt, "until": until}}
    return tube.with_margin(tube.margin, meta)
