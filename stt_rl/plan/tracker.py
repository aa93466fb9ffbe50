"""The reference's tracker, u = sat(u*(t) - c K(t) (x - x*(t))): the gains K (of four TVLQR
families) and their scale c chosen by the worst closed loop from the initial set.

    ref, report = tune_gains(ref, spec, system, until="paper")

The TVLQR gains K (``lqr.tvlqr``) answer small errors about the reference. From the edge of the
initial set the errors are not small and the inputs saturate, and a tracker that pulls back hard
can overshoot: on the 60 s patrol of the spec suite the unicycle's tracker, turning at its rate
limit, met the spec from 99.8% of 1000 starts (worst robustness -0.094) and, with K halved, from
all of them (worst 0.131). So the gains are scaled by each c in ``SCALES``, the closed loop is
run from the corners of the initial box and random states in it (the drift envelope's starts,
``funnel``), and the spec's robustness (the monitor's) is judged on every run: the scale with the
largest worst case is kept (ties, within ``TIE`` or ``TIE_SHARE``: the one nearest 1). The drift envelope, and so
the tube, is then built around the chosen tracker's runs, and the training corrects that tracker
(``aids.reference_feedback``).

The gains themselves come in four families, each scaled and judged so. The planner's TVLQR
weighs the states by 1 / s^2 with s the warm start's scales (``reference.state_scales``), which
weigh a small variable far above a large one whatever the spec asks of them; from an initial set
as wide as the spec's margin such a tracker may never remove the error in the large one (the
held-out ``cp_implies_slow_cart``: the cart's 0.1 m of initial spread kept up to the goal, the
spec met from 91.4% of 1000 starts). The other three are TVLQRs along the reference with
s = e^a r^(1-a) (``WEIGHINGS``): r the reference's own range, e what the spec tolerates
(Bryson's rule: e_i = rho / max |c_i| over the atoms that read variable i, rho the reference's
robustness, c_i its coefficient there, 1 in a region; r_i where no atom reads it), a in
{0, 0.5, 1}. On that spec the tolerances' TVLQR meets it from 100% of 1000 starts (worst 0.049
against the reference's 0.077); where the spec's tolerance is far below a variable's range the
same weights saturate the input and diverge (the upright cart-poles), and the worst case keeps
another family. Ties go to the planner's gains, then to the order of ``WEIGHINGS``.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from stt_rl.stl import robustness as monitor
from stt_rl.stl.formula import Abs, InRegion, Linear, subformulas

from .ahead import Ahead
from .funnel import _initial_states  # the drift envelope's starts
from .lqr import FD_STEP, closed_loop, tvlqr
from .system import input_ratio

__all__ = ["SCALES", "WEIGHINGS", "Judge", "tune_gains", "tolerance_scales", "weight_scales", "retrack"]

SCALES = (0.25, 0.5, 1.0, 2.0)
"""The gain scales tried (1: the TVLQR's own gains)."""
TIE = 1e-3
"""Worst-case robustness within this of the best counts as a tie (in the spec's units), or within
``TIE_SHARE`` of the reference's robustness where that is more."""
TIE_SHARE = 0.05
"""A tracker other than the planner's gains at the scale nearest 1 must gain more than this share
of the reference's robustness in the worst case: a gain that small is not worth gains nearer the
edge of their stability (the quick-start spec on the MJX robot: the tolerances' gains at 0.5 kept
0.709 on the driven-unicycle model against the planner's 0.700, diverged at 1, and on MuJoCo
itself lost a corner of the initial set at -7.6)."""


WEIGHINGS = (("range", 0.0), ("mixed", 0.5), ("tolerance", 1.0))
"""The TVLQR families tried beside the planner's own gains: state weights 1 / s^2 with
s = e^a r^(1-a), e the spec's tolerances and r the reference's range (``weight_scales``)."""


def _coefficients(spec, names) -> np.ndarray:
    """The largest |coefficient| of each state over the spec's atoms (1 in a region; 0: unread)."""
    coef = np.zeros(len(names))
    for f in subformulas(spec.formula):
        if isinstance(f, (Linear, Abs)):
            for v, c in f.terms:
                coef[names.index(v)] = max(coef[names.index(v)], abs(c))
        elif isinstance(f, InRegion):
            for v in f.region.variables:
                coef[names.index(v)] = max(coef[names.index(v)], 1.0)
    return coef


def _half_range(states) -> np.ndarray:
    """Half the range of each state component along ``states`` [T+1, n], at least 1e-3: the
    central-difference steps' and the retracked TVLQR's scales."""
    return np.maximum(np.ptp(np.asarray(states, np.float64), axis=0) / 2, 1e-3)


def _range(ref, system) -> np.ndarray:
    """The reference's half range, at least the initial set's width (float64)."""
    return np.maximum(_half_range(ref.states), system.init_hi - system.init_lo)


def tolerance_scales(spec, ref, system) -> np.ndarray:
    """The errors e [n] the spec tolerates about ``ref`` (module docstring): its robustness over
    the largest coefficient of each state in the spec's atoms (1 in a region), and for a state no
    atom reads the reference's range there (half of it, at least the initial set's width)."""
    coef = _coefficients(spec, tuple(system.state_names))
    rho = max(float(ref.robustness), 1e-3)
    return np.where(coef > 0, rho / np.maximum(coef, 1e-12), _range(ref, system)).astype(np.float32)


def weight_scales(spec, ref, system, a: float) -> np.ndarray:
    """s = e^a r^(1-a) [n]: the tolerances e (``tolerance_scales``) and the reference's range r
    mixed geometrically (a = 0: the range, 1: the tolerances)."""
    e = tolerance_scales(spec, ref, system).astype(np.float64)
    return (e ** a * _range(ref, system) ** (1 - a)).astype(np.float32)


class Judge:
    """``tune_gains``' one program for (spec, system, T steps, until, starts, seed, scales,
    weighings): the families' TVLQRs along the reference (their Jacobians by central differences,
    as the planner's) and every closed loop from the initial set, judged by the monitor. The
    reference is its argument, so it can compile before the reference is planned (``compile``,
    on the planner's compile thread); otherwise it compiles when first called."""

    def __init__(self, spec, system, T: int, *, until: str = "paper", starts: int = 64, seed: int = 1,
                 scales=SCALES, weighings=WEIGHINGS):
        names = tuple(system.state_names)
        idx = np.asarray([names.index(v) for v in spec.variables])
        dt, svars, f = float(system.dt), tuple(spec.variables), spec.formula
        self.system, self.scales, self.weighings = system, tuple(scales), tuple(weighings)
        self.x0s = np.asarray(_initial_states(system, starts, seed), np.float32)
        n, m, W = system.n, system.m, len(self.weighings)

        def judge(X, U, K0, Qs, R, hx, hu, cs, x0s):
            Ks = K0[None]
            if W:
                Kw = jax.vmap(lambda Q: tvlqr(system.step, X, U, Q, R, hx, hu))(Qs)
                Ks = jnp.concatenate([Ks, Kw], 0)

            def one(K, c, x0):
                xs, _ = closed_loop(system, X, U, c * K, x0, 1.0)
                r = monitor(f, xs[:, idx], dt, variables=svars, until=until)
                return jnp.where(jnp.isfinite(r), r, -jnp.inf)
            return Ks, jax.vmap(lambda K: jax.vmap(lambda c: jax.vmap(lambda x0: one(K, c, x0))(x0s))(cs))(Ks)

        f32 = lambda *shape: jax.ShapeDtypeStruct(shape, jnp.float32)  # noqa: E731
        T = self.steps = int(T)
        self._program = Ahead(judge, (f32(T + 1, n), f32(T, m), f32(T, m, n), f32(W, n, n), f32(m, m), f32(n),
                                      f32(m), f32(len(self.scales)), f32(*self.x0s.shape)))
        self.compile = self._program.compile  # now (once; another caller waits for it)

    def __call__(self, X, U, K0, Qs, R, hx, hu):
        return self._program(X, U, K0, Qs, R, hx, hu, self.scales, self.x0s)


def tune_gains(ref, spec, system, *, until: str = "paper", starts: int = 64, seed: int = 1,
               scales=SCALES, weighings=WEIGHINGS, lqr_q: float = 1.0, lqr_r: float = 0.1,
               judge: Judge | None = None):
    """``ref`` (a ``plan.Reference``) with the gains, of its own and of each TVLQR family of
    ``weighings`` ((name, a): state weights ``lqr_q`` / ``weight_scales(a)``^2, inputs ``lqr_r`` /
    limit^2), each scaled by the c of ``scales``, whose closed loops from the initial set (corners
    and ``starts`` random states) keep the largest worst-case robustness of ``spec`` (ties: its
    own gains first, then the order of ``weighings``, then the scale nearest 1), and a report:
    {"scale", "gains" (the family: "planner" or a weighing's name), "starts", "worst": {label:
    worst robustness}, "satisfied": {label: share of the runs that satisfy}}, labels "c" for its
    own gains and "name c" for a weighing's, "chosen_worst" (the kept tracker's worst) and
    "worst_start" (the start it was found from). ``judge``: the program for these settings, perhaps
    compiled already (``Judge``); made here when None or for another system."""
    T = np.asarray(ref.inputs).shape[0]
    if judge is None or judge.system is not system or judge.steps != T:
        judge = Judge(spec, system, T, until=until, starts=starts, seed=seed, scales=scales, weighings=weighings)
    scales, weighings = judge.scales, judge.weighings
    fam_names = ["planner"] + [w for w, _ in weighings]
    ul = system.input_scale()
    span = _half_range(ref.states).astype(np.float32)
    Qs = np.stack([lqr_q * np.diag(1.0 / weight_scales(spec, ref, system, a).astype(np.float64) ** 2)
                   for _, a in weighings]) if weighings else np.zeros((0, system.n, system.n))
    R = lqr_r * np.diag(1.0 / ul.astype(np.float64) ** 2)
    Ks, rho = judge(ref.states, ref.inputs, ref.gains, Qs, R, FD_STEP * span, FD_STEP * ul)
    Ks, rho = np.asarray(Ks, np.float32), np.asarray(rho, np.float64)  # rho [families, len(scales), runs]
    worst = rho.min(-1)
    best = float(worst.max())
    near_one = sorted(range(len(scales)), key=lambda i: abs(np.log(scales[i])))
    tie = max(TIE, TIE_SHARE * abs(float(ref.robustness)))
    fam, pick = next((j, i) for j in range(len(fam_names)) for i in near_one if worst[j, i] >= best - tie)
    c = float(scales[pick])
    label = lambda j, s: f"{s:g}" if j == 0 else f"{fam_names[j]} {s:g}"  # noqa: E731
    every = [(j, i, s) for j in range(len(fam_names)) for i, s in enumerate(scales)]
    worst_run = int(np.argmin(rho[fam, pick]))
    report = {"scale": c, "gains": fam_names[fam], "starts": int(rho.shape[-1]),
              "chosen_worst": float(worst[fam, pick]),
              "worst_start": [float(v) for v in judge.x0s[worst_run]],
              "worst": {label(j, s): float(worst[j, i]) for j, i, s in every},
              "satisfied": {label(j, s): float(np.mean(rho[j, i] > 0)) for j, i, s in every}}
    if c == 1.0 and fam == 0:
        return ref, report
    return ref._replace(gains=np.asarray(c * Ks[fam], np.float32)), report


def retrack(ref, system, settings):
    """(ref, system) for the tracker where the system plans on one model and is tracked on
    another (``System.track_step``: the same dynamics at its full limits where the plan kept a
    share of them for the feedback, e.g. the MJX turtlebot's accelerations): the reference's
    inputs are the commands that fly its states on the tracking model (``System.track_inputs``)
    and its TVLQR gains are that model's. Unchanged where the system has one model."""
    if system.track_step is None:
        return ref, system
    tracking = system._replace(step=system.track_step, track_step=None, track_inputs=None)
    X = np.asarray(ref.states, np.float32)
    U = np.asarray(system.saturate(jnp.asarray(system.track_inputs(X, np.asarray(ref.inputs, np.float32)))))
    s = _half_range(X).astype(np.float32)
    ul = system.input_scale()
    K = tvlqr(tracking.step, jnp.asarray(X), jnp.asarray(U), settings.lqr_q * np.diag(1.0 / s ** 2),
              settings.lqr_r * np.diag(1.0 / ul ** 2), FD_STEP * s, FD_STEP * ul)
    ref = ref._replace(inputs=U.astype(np.float64), gains=np.asarray(K),
                       peak_input_ratio=float(np.max(input_ratio(system.input_set, U))))
    return ref, tracking
