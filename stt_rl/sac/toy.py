"""Tiny analytic environments for tests and benchmarks of the trainer (not case studies).

``BandTracking``: a single integrator x' = u, |u| <= u_max, that must stay inside a time-varying
band around c(t) = amp * sin(freq * t), over a fixed horizon. Observation [x, t/t_f], tube-style
reward ``k * min(x - lower, upper - x)``. Small enough that SAC solves it in seconds.

``Unicycle``: x' = v cos(theta), y' = v sin(theta), theta' = omega with the exact constant-input
flow, inputs in [-15, 15]^2, dt = 0.1, horizon 350 steps, reward -distance to a moving point: the
throughput benchmark's stand-in for the turtlebot.

Both follow the envs contract: no auto-reset, ``info["truncation"]`` at the horizon,
``info["u"]`` the physical input, ``state_names``, ``dt``, ``horizon`` (seconds).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State


class BandTracking(Env):
    """x' = u in a band around amp sin(freq t) (module doc); `steps` of `dt`, |u| <= u_max."""

    state_names = ("x",)

    def __init__(self, dt=0.1, steps=40, amp=1.5, freq=0.5, half_width=0.3, u_max=1.0, x0=0.2):
        self.dt, self.steps = float(dt), int(steps)
        self.horizon = self.dt * self.steps
        self.amp, self.freq, self.half_width, self.u_max, self.x0 = amp, freq, half_width, u_max, x0

    def band(self, t):
        c = self.amp * jnp.sin(self.freq * t)
        return c - self.half_width, c + self.half_width

    def _obs(self, x, k):
        return jnp.concatenate([x, jnp.asarray(k / self.steps, jnp.float32)[None]])

    def reset(self, rng):
        x = jax.random.uniform(rng, (1,), minval=-self.x0, maxval=self.x0)
        k = jnp.zeros((), jnp.int32)
        info = {"k": k, "truncation": jnp.zeros(()), "u": jnp.zeros((1,))}
        return State(None, self._obs(x, k), jnp.zeros(()), jnp.zeros(()), {}, info)

    def step(self, state, action):
        u = self.u_max * jnp.clip(action, -1.0, 1.0)
        x = state.obs[:1] + self.dt * u
        k = state.info["k"] + 1
        lo, hi = self.band(k * self.dt)
        reward = jnp.minimum(x - lo, hi - x)[0] / self.half_width
        trunc = (k >= self.steps).astype(jnp.float32)
        info = {"k": k, "truncation": trunc, "u": u}
        return State(None, self._obs(x, k), reward, trunc, state.metrics, info)

    @property
    def observation_size(self):
        return 2

    @property
    def action_size(self):
        return 1

    @property
    def backend(self):
        return "analytic"


class Unicycle(Env):
    """The unicycle with the exact flow, reward -distance to a moving point (module doc)."""

    state_names = ("x", "y", "theta")

    def __init__(self, dt=0.1, steps=350, u_max=15.0):
        self.dt, self.steps, self.u_max = float(dt), int(steps), float(u_max)
        self.horizon = self.dt * self.steps

    def _obs(self, s, k):
        return jnp.concatenate([s, jnp.asarray(k / self.steps, jnp.float32)[None]])

    def reset(self, rng):
        lo = jnp.array([1.0, 1.0, -0.785])
        hi = jnp.array([3.0, 3.0, 0.785])
        s = jax.random.uniform(rng, (3,), minval=lo, maxval=hi)
        k = jnp.zeros((), jnp.int32)
        info = {"k": k, "truncation": jnp.zeros(()), "u": jnp.zeros((2,))}
        return State(None, self._obs(s, k), jnp.zeros(()), jnp.zeros(()), {}, info)

    def step(self, state, action):
        u = self.u_max * jnp.clip(action, -1.0, 1.0)
        v, w = u[0], u[1]
        x, y, th = state.obs[0], state.obs[1], state.obs[2]
        th1 = th + w * self.dt
        small = jnp.abs(w) < 1e-6
        w_safe = jnp.where(small, 1.0, w)
        dx = jnp.where(small, v * jnp.cos(th) * self.dt, v / w_safe * (jnp.sin(th1) - jnp.sin(th)))
        dy = jnp.where(small, v * jnp.sin(th) * self.dt, -v / w_safe * (jnp.cos(th1) - jnp.cos(th)))
        s = jnp.stack([x + dx, y + dy, th1])
        k = state.info["k"] + 1
        t = k * self.dt
        goal = jnp.stack([15.0 + 10.0 * jnp.cos(0.2 * t), 10.0 + 8.0 * jnp.sin(0.2 * t)])
        reward = -jnp.linalg.norm(s[:2] - goal) / 10.0
        trunc = (k >= self.steps).astype(jnp.float32)
        info = {"k": k, "truncation": trunc, "u": u}
        return State(None, self._obs(s, k), reward, trunc, state.metrics, info)

    @property
    def observation_size(self):
        return 4

    @property
    def action_size(self):
        return 2

    @property
    def backend(self):
        return "analytic"
