"""The reference's tracker, u = sat(u*(t) - c K(t) (x - x*(t))): the gain scale c chosen by the
worst closed loop from the initial set.

    ref, report = tune_gains(ref, spec, system, until="paper")

The TVLQR gains K (``lqr.tvlqr``) answer small errors about the reference. From the edge of the
initial set the errors are not small and the inputs saturate, and a tracker that pulls back hard
can overshoot: on the 60 s patrol of the spec suite the unicycle's tracker, turning at its rate
limit, met the spec from 99.8% of 1000 starts (worst robustness -0.094) and, with K halved, from
all of them (worst 0.131). So the gains are scaled by each c in ``SCALES``, the closed loop is
run from the corners of the initial box and random states in it (the drift envelope's starts,
``funnel``), and the spec's robustness (the monitor's) is judged on every run: the scale with the
largest worst case is kept (ties, within ``TIE``: the one nearest 1). The drift envelope, and so
the tube, is then built around the chosen tracker's runs, and the training corrects that tracker
(``aids.reference_feedback``).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from stt_rl.stl import robustness as monitor

from .funnel import _initial_states  # the drift envelope's starts
from .lqr import FD_STEP, closed_loop, tvlqr
from .system import input_ratio

__all__ = ["SCALES", "tune_gains", "retrack"]

SCALES = (0.25, 0.5, 1.0, 2.0)
"""The gain scales tried (1: the TVLQR's own gains)."""
TIE = 1e-3
"""Worst-case robustness within this of the best counts as a tie (in the spec's units)."""


def tune_gains(ref, spec, system, *, until: str = "paper", starts: int = 64, seed: int = 1,
               scales=SCALES):
    """``ref`` (a ``plan.Reference``) with its gains scaled by the c of ``scales`` whose closed
    loops from the initial set (corners and ``starts`` random states) keep the largest worst-case
    robustness of ``spec``, and a report: {"scale", "worst": {c: worst robustness}, "satisfied":
    {c: share of the runs that satisfy}}."""
    names = tuple(system.state_names)
    idx = jnp.asarray([names.index(v) for v in spec.variables])
    X = jnp.asarray(ref.states, jnp.float32)
    U = jnp.asarray(ref.inputs, jnp.float32)
    K = jnp.asarray(ref.gains, jnp.float32)
    x0s = jnp.asarray(_initial_states(system, starts, seed))
    cs = jnp.asarray(scales, jnp.float32)
    dt, svars, f = float(system.dt), tuple(spec.variables), spec.formula

    @jax.jit
    def judge(cs, x0s):
        def one(c, x0):
            xs, _ = closed_loop(system, X, U, c * K, x0, 1.0)
            r = monitor(f, xs[:, idx], dt, variables=svars, until=until)
            return jnp.where(jnp.isfinite(r), r, -jnp.inf)
        return jax.vmap(lambda c: jax.vmap(lambda x0: one(c, x0))(x0s))(cs)

    rho = np.asarray(judge(cs, x0s), np.float64)  # [len(scales), runs]
    worst = rho.min(1)
    best = float(worst.max())
    near_one = sorted(range(len(scales)), key=lambda i: abs(np.log(scales[i])))
    pick = next(i for i in near_one if worst[i] >= best - TIE)
    c = float(scales[pick])
    report = {"scale": c, "starts": int(rho.shape[1]),
              "worst": {f"{s:g}": float(w) for s, w in zip(scales, worst)},
              "satisfied": {f"{s:g}": float(np.mean(r > 0)) for s, r in zip(scales, rho)}}
    if c == 1.0:
        return ref, report
    return ref._replace(gains=np.asarray(c * np.asarray(ref.gains), np.float32)), report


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
    s = np.maximum(np.ptp(X, axis=0) / 2, 1e-3).astype(np.float32)
    ul = system.input_scale()
    K = tvlqr(tracking.step, jnp.asarray(X), jnp.asarray(U), settings.lqr_q * np.diag(1.0 / s ** 2),
              settings.lqr_r * np.diag(1.0 / ul ** 2), FD_STEP * s, FD_STEP * ul)
    ref = ref._replace(inputs=U.astype(np.float64), gains=np.asarray(K),
                       peak_input_ratio=float(np.max(input_ratio(system.input_set, U))))
    return ref, tracking
