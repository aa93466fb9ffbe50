"""The planner's step: the input held over several env steps, the reference flown at the env's dt.

    k = hold_of(system.dt, steps, settings.plan_step)      # 2 for the cart-pole's 0.02 s
    coarse = held(system, k)                                # one step = k env steps, u held
    expander = Expander(system, k, steps, lqr_q, lqr_r)      # compiled ahead
    ref = expand(plan_reference(spec, coarse, guess[::k], ...), expander, scales, robustness)

A plan's cost grows with its number of steps (the receding-horizon MPPI scores every sample on the
whole signal; each iLQR iteration is a pass over it), and an env with a short step (the
cart-pole's 0.02 s: 1500 steps over 30 s) gets plans far longer than its motions need. Planned
with each input held over k env steps (a zero-order hold, as the env itself holds its input over
dt), the coarse plan is an exact plan of the env: its inputs flown at the env's dt, each held k
steps from the coarse state before it, give the coarse states and the states between them. The fine
reference (states, inputs and the planner's TVLQR gains at dt) is what the tracker, the tube and
the training see, and the monitor judges it there; ``plan.plan_tube`` plans at the env's own dt
where the coarse plan misses the spec or no tube around it certifies.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from .ahead import Ahead
from .lqr import FD_STEP, tvlqr
from .system import System

__all__ = ["hold_of", "held", "Expander", "expand", "UNROLL"]

UNROLL = 2
"""Holds of up to this many env steps are unrolled in the planner's programs; longer ones loop."""


def hold_of(dt: float, steps: int, plan_step: float) -> int:
    """The env steps k an input is held over: the largest k with k dt <= ``plan_step`` (1e-6
    slack) that divides ``steps``; 1 where dt is already that long (or ``plan_step`` <= 0)."""
    most = int(np.floor(float(plan_step) / float(dt) + 1e-6)) if plan_step > 0 else 1
    return next(k for k in range(max(most, 1), 0, -1) if int(steps) % k == 0)


def held(system: System, k: int) -> System:
    """``system`` with one step made of ``k`` of its own, the input held (dt k times as long). The
    tracker's model stays the fine system's (``System.track_step`` cleared here)."""
    if int(k) == 1:
        return system
    step, k = system.step, int(k)

    def held_step(x, u):
        if k > UNROLL:  # a loop: the planner's programs keep one step's size (an MJX step, a fine dt)
            return lax.fori_loop(0, k, lambda _, y: step(y, u), x)
        for _ in range(k):  # unrolled: a loop inside the planner's scans costs more
            x = step(x, u)
        return x

    return system._replace(step=held_step, dt=float(system.dt) * k, track_step=None, track_inputs=None)


class Expander:
    """One program for (system, k, T fine steps): the coarse reference (states [T/k+1, n], inputs
    [T/k, m]) at the env's dt -- from each coarse state, k - 1 env steps with its input held (each
    segment starts on the plan: an open-loop replay of a pole balanced for 30 s would diverge
    from it on float rounding alone) -- and the TVLQR gains along it (the planner's weights,
    ``lqr.tvlqr`` by central differences), compiled ahead on the planner's compile thread
    (``compile``, module ahead) or when first called."""

    def __init__(self, system: System, k: int, T: int, lqr_q: float, lqr_r: float):
        self.system, self.k, self.steps = system, int(k), int(T)
        k, ul = self.k, system.input_scale()
        Rm = (lqr_r * np.diag(1.0 / ul.astype(np.float64) ** 2)).astype(np.float32)
        hu = (FD_STEP * ul).astype(np.float32)

        def run(Xc, Uc, s):
            def segment(x, u):
                if k > UNROLL:
                    _, ys = lax.scan(lambda y, _: (system.step(y, u),) * 2, x, None, length=k - 1)
                    return jnp.concatenate([x[None], ys], 0)  # [k, n]
                out = [x]
                for _ in range(k - 1):
                    out.append(system.step(out[-1], u))
                return jnp.stack(out)

            X = jnp.concatenate([jax.vmap(segment)(Xc[:-1], Uc).reshape(-1, system.n), Xc[-1:]], 0)
            U = jnp.repeat(Uc, k, axis=0)
            Q = lqr_q * jnp.diag(1.0 / s ** 2)
            return X, U, tvlqr(system.step, X, U, Q, Rm, FD_STEP * s, hu)

        f32 = lambda *shape: jax.ShapeDtypeStruct(shape, jnp.float32)  # noqa: E731
        Tc = self.steps // k
        self._program = Ahead(run, (f32(Tc + 1, system.n), f32(Tc, system.m), f32(system.n)))
        self.compile = self._program.compile

    def __call__(self, Xc, Uc, s):
        return self._program(Xc, Uc, s)


def expand(ref, expander: Expander | None, scales, robustness) -> "Reference":  # noqa: F821
    """The coarse reference ``ref`` (planned on ``held(system, k)``) at the env's dt
    (``expander``'s program; None: ``ref`` itself): the states between its own, its inputs each
    held k steps, the planner's TVLQR gains along them (state scales ``scales``, the planner's),
    and ``robustness(states)`` (the monitor's, on the fine states) as its robustness."""
    if expander is None:
        return ref
    X, U, K = expander(ref.states, ref.inputs, scales)
    X = np.asarray(X, np.float64)
    dt = float(ref.t[1] - ref.t[0]) / expander.k
    return ref._replace(t=np.arange(X.shape[0]) * dt, states=X, inputs=np.asarray(U, np.float64),
                        gains=np.asarray(K), robustness=float(robustness(X)))
