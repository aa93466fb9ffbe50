"""The system a planner sees: one step of the env's own dynamics, its input set and its start.

    sys = system_of(env, spec, input_fraction=0.85)
    x1 = sys.step(x0, sys.bounded(z))       # z unconstrained -> u inside 85% of the input set

``step`` is the environment's flow (``AnalyticEnv.flow``: the physical state after one ``dt`` with
the input held), else the model of itself it gives the planner (``env.planning_flow``, e.g. the
MJX turtlebot's driven unicycle), else for any other ``DynamicsEnv`` its pipeline step from a
state built out of the physical state. ``bounded`` is a smooth map of R^m onto the interior of
the input set scaled by ``input_fraction`` about its centre, so a planned input never exceeds
that share of the limit.
"""
from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax.numpy as jnp
import numpy as np

__all__ = ["System", "system_of", "input_ratio"]


class System(NamedTuple):
    """A planning model: ``step(x [n], u [m]) -> x'`` and the pieces the planner needs."""

    step: Callable
    state_names: tuple
    dt: float
    input_set: Any           # envs.inputs.BoxInput or BallInput
    fraction: float          # share of the input set the plan may use
    init_lo: np.ndarray      # the initial box over the whole state [n]
    init_hi: np.ndarray
    track_step: Callable | None = None    # the model the tracker is built on, if not ``step``
    track_inputs: Callable | None = None  # (states [T+1, n], inputs [T, m]) -> its commands
    start: np.ndarray | None = None       # where the reference starts, if not the box's centre

    @property
    def n(self) -> int:
        return len(self.state_names)

    @property
    def m(self) -> int:
        return int(self.input_set.dim)

    @property
    def x0(self) -> np.ndarray:
        """Where the reference starts: ``start`` where set (the re-plan from the worst start,
        ``plan.plan_tube``), else the centre of the initial box."""
        if self.start is not None:
            return np.asarray(self.start, np.float32)
        return 0.5 * (self.init_lo + self.init_hi)

    def bounded(self, z, fraction: float | None = None):
        """Input in physical units inside ``fraction`` (default: the plan's) of the input set."""
        f = self.fraction if fraction is None else fraction
        s = self.input_set
        if s.kind == "ball":
            return (f * s.radius) * z / jnp.sqrt(1.0 + jnp.sum(z * z, -1, keepdims=True))
        lo, hi = np.asarray(s.low, np.float32), np.asarray(s.high, np.float32)
        return 0.5 * (hi + lo) + (0.5 * f) * (hi - lo) * jnp.tanh(z)

    def unbounded(self, u, fraction: float | None = None):
        """An inverse of ``bounded``, for inputs strictly inside the set (clipped to 99% of it)."""
        f = self.fraction if fraction is None else fraction
        s = self.input_set
        u = np.asarray(u, np.float64)
        if s.kind == "ball":
            v = u / (f * s.radius)
            n = np.linalg.norm(v, axis=-1, keepdims=True)
            v = v * np.minimum(1.0, 0.99 / np.maximum(n, 1e-12))
            return v / np.sqrt(1.0 - np.sum(v * v, -1, keepdims=True))
        lo, hi = np.asarray(s.low), np.asarray(s.high)
        a = (u - 0.5 * (hi + lo)) / (0.5 * f * (hi - lo))
        return np.arctanh(np.clip(a, -0.99, 0.99))

    def unbounded_jnp(self, u, fraction: float | None = None):
        """``unbounded`` in JAX (traceable): z with bounded(z) = u, u clipped to 99.5% of the set."""
        f = self.fraction if fraction is None else fraction
        s = self.input_set
        if s.kind == "ball":
            v = u / (f * s.radius)
            n = jnp.linalg.norm(v, axis=-1, keepdims=True)
            v = v * jnp.minimum(1.0, 0.995 / jnp.maximum(n, 1e-12))
            return v / jnp.sqrt(1.0 - jnp.sum(v * v, -1, keepdims=True))
        lo, hi = np.asarray(s.low, np.float32), np.asarray(s.high, np.float32)
        a = (u - 0.5 * (hi + lo)) / (0.5 * f * (hi - lo))
        return jnp.arctanh(jnp.clip(a, -0.995, 0.995))

    def saturate(self, u, fraction: float = 1.0):
        """Project u onto ``fraction`` of the input set (clip a box; scale a ball radially)."""
        s = self.input_set
        if s.kind == "ball":
            r = fraction * s.radius
            n = jnp.linalg.norm(u, axis=-1, keepdims=True)
            return u * jnp.minimum(1.0, r / jnp.maximum(n, 1e-12))
        lo, hi = np.asarray(s.low, np.float32), np.asarray(s.high, np.float32)
        mid, half = 0.5 * (hi + lo), 0.5 * (hi - lo) * fraction
        return jnp.clip(u, mid - half, mid + half)

    def input_scale(self) -> np.ndarray:
        """Per-input half-range (box) or the radius (ball), for normalizing u."""
        s = self.input_set
        if s.kind == "ball":
            return np.full(self.m, float(s.radius), np.float32)
        return 0.5 * (np.asarray(s.high, np.float32) - np.asarray(s.low, np.float32))


def input_ratio(input_set, u) -> np.ndarray:
    """Input over its limit per step (box: max_i |u_i - mid_i| / half_i; ball: ||u|| / r)."""
    u = np.asarray(u, np.float64)
    if input_set.kind == "ball":
        return np.linalg.norm(u, axis=-1) / float(input_set.radius)
    lo, hi = np.asarray(input_set.low), np.asarray(input_set.high)
    return np.max(np.abs(u - 0.5 * (hi + lo)) / (0.5 * (hi - lo)), axis=-1)


def _step_of(env) -> Callable:
    for name in ("flow", "planning_flow"):  # the env's own flow, else a model it gives the planner
        flow = getattr(env, name, None)
        if callable(flow):
            return flow
    # Any other DynamicsEnv (MJX): a pipeline state built from the physical state, one step.
    return lambda x, u: env.physical_state(env.pipeline_step(env.init_pipeline(x), u))


def system_of(env, spec=None, *, input_fraction: float = 0.85) -> System:
    """The planning model of a bare env (``envs.dynamics(...)``): its step, input set and the
    initial box, taken from ``spec.initial`` where it bounds a variable, else from the env."""
    if not 0.0 < float(input_fraction) <= 1.0:
        raise ValueError(f"input_fraction must be in (0, 1], got {input_fraction}")
    names = tuple(env.state_names)
    initial = dict(getattr(env, "initial", {}) or {})
    if spec is not None:
        initial.update({k: tuple(v) for k, v in (getattr(spec, "initial", None) or {}).items()})
    missing = [v for v in names if v not in initial]
    if missing:
        raise ValueError(f"the initial set does not bound the state variables {missing}")
    lo = np.asarray([float(np.min(initial[v])) for v in names], np.float32)
    hi = np.asarray([float(np.max(initial[v])) for v in names], np.float32)
    track = getattr(env, "tracking_flow", None) if getattr(env, "flow", None) is None else None
    return System(_step_of(env), names, float(env.dt), env.input_set, float(input_fraction), lo, hi,
                  track, getattr(env, "tracking_inputs", None) if track is not None else None)
