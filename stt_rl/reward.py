"""Reward selection by config: the paper's tube reward, and the baselines of the comparison.

- ``"tube"`` (default): the STT reward of the paper (eq. 6/7), computed by ``envs`` from the tube
  (``envs.make(..., tube=tube, reward_gains=...)``). Here: only the keyword arguments.
- ``"funnel"``: Saxena, Gorantla and Jagtap (RA-L 2024): ``r = rho(x_t, t) - gamma_L(t)`` with an
  exponentially rising lower funnel ``gamma_L(t) = (-g0 - g_inf) exp(-l t) + g_inf``. ``rho(x, t)``
  is the spec's *instantaneous* robustness at time t: every temporal operator whose window covers t
  contributes its operand's robustness at x (G and F alike: the funnel asks for the operand over the
  whole window), operators whose windows do not cover t contribute nothing. Clipped above at
  ``max(g0, g_inf)`` so that inactive phases do not dominate the return.
- ``"sparse"``: 0 at every step but the last, where it is the spec's robustness over the episode
  (the env keeps the episode's states in ``info["history"]``).

The monitor (stt_rl.stl.robustness in evaluate) judges every kind; none of these judge themselves.
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from stt_rl.stl.formula import (
    Abs, Always, And, Ball, Box, Eventually, FalseF, Implies, InRegion, Linear, Not, Or, Release,
    TrueF, Until, nnf,
)

__all__ = ["KINDS", "env_overrides", "wrap", "instant_robustness", "FunnelReward", "SparseRobustness",
           "gamma_lower"]

KINDS = ("tube", "funnel", "sparse")
_BIG = 1e6


def env_overrides(reward_cfg, tube) -> dict:
    """Keyword arguments of ``envs.make`` for the chosen reward."""
    if reward_cfg.kind not in KINDS:
        raise ValueError(f"reward.kind={reward_cfg.kind!r}; choose one of {KINDS}")
    if reward_cfg.kind != "tube":
        return {}
    kw = {"tube": tube}
    if reward_cfg.gains:
        g = tuple(reward_cfg.gains)
        kw["reward_gains"] = g[0] if len(g) == 1 else g
    return kw


def wrap(env, reward_cfg, spec, until: str = "paper"):
    """Wrap a (non-auto-resetting) env with the baseline reward, if the config asks for one."""
    if reward_cfg.kind == "funnel":
        env = FunnelReward(env, spec, reward_cfg.funnel_gamma0, reward_cfg.funnel_gamma_inf,
                           reward_cfg.funnel_rate)
    elif reward_cfg.kind == "sparse":
        env = SparseRobustness(env, spec, until)
    if reward_cfg.scale != 1.0 or reward_cfg.floor is not None:
        env = Scaled(env, reward_cfg.scale, reward_cfg.floor)
    return env


def gamma_lower(t, gamma0: float, gamma_inf: float, rate: float):
    return (-gamma0 - gamma_inf) * jnp.exp(-rate * t) + gamma_inf


def _atom(f, x, index):
    if isinstance(f, TrueF):
        return jnp.full(x.shape[:-1], _BIG)
    if isinstance(f, FalseF):
        return jnp.full(x.shape[:-1], -_BIG)
    if isinstance(f, Linear):
        lhs = sum(c * x[..., index[v]] for v, c in f.terms)
        return lhs - f.bound if f.op in (">=", ">") else f.bound - lhs
    if isinstance(f, Abs):
        e = jnp.abs(sum(c * x[..., index[v]] for v, c in f.terms) + f.offset)
        return e - f.bound if f.op in (">=", ">") else f.bound - e
    if isinstance(f, InRegion):
        r = f.region
        if isinstance(r, Box):
            faces = [jnp.minimum(x[..., index[v]] - lo, hi - x[..., index[v]]) for v, lo, hi in r.bounds]
            return jnp.min(jnp.stack(faces, -1), -1)
        if isinstance(r, Ball):
            d = jnp.stack([x[..., index[v]] - c for v, c in r.center], -1)
            return r.radius - jnp.linalg.norm(d, axis=-1)
    raise TypeError(f"not an atom: {f!r}")


def instant_robustness(formula, x, t, variables):
    """rho(x, t): the spec's robustness at one state and time, temporal windows taken as gates."""
    index = {v: i for i, v in enumerate(variables)}
    big = jnp.full(jnp.shape(x)[:-1], _BIG)

    def active(lo, hi):
        return (t >= lo - 1e-6) & (t <= hi + 1e-6)

    def ev(f, off):
        if isinstance(f, Not):
            return -_atom(f.arg, x, index)
        if isinstance(f, And):
            return jnp.min(jnp.stack([ev(a, off) for a in f.args], -1), -1)
        if isinstance(f, Or):
            return jnp.max(jnp.stack([ev(a, off) for a in f.args], -1), -1)
        if isinstance(f, Implies):  # nnf removes these; kept for safety
            return jnp.maximum(-ev(f.lhs, off), ev(f.rhs, off))
        if isinstance(f, (Always, Eventually)):
            return jnp.where(active(off + f.a, off + f.b), ev(f.arg, off + f.a), big)
        if isinstance(f, (Until, Release)):
            lhs = jnp.where(active(off, off + f.b), ev(f.lhs, off), big)
            rhs = jnp.where(active(off + f.a, off + f.b), ev(f.rhs, off + f.a), big)
            return jnp.minimum(lhs, rhs)
        return _atom(f, x, index)

    return ev(nnf(formula), 0.0)


try:
    from envs.wrappers import Wrapper as _Wrapper
except Exception:  # envs not importable: the brax wrapper does the same forwarding
    from brax.envs.base import Wrapper as _Wrapper


def _signal_index(env, spec):
    names = tuple(env.state_names)
    missing = [v for v in spec.variables if v not in names]
    if missing:
        raise ValueError(f"spec variables {missing} are not in the env's state {names}")
    return np.asarray([names.index(v) for v in spec.variables])


def _time(env, state):
    return state.info["step"].astype(jnp.float32) * np.float32(env.dt)


class FunnelReward(_Wrapper):
    def __init__(self, env, spec, gamma0, gamma_inf, rate):
        super().__init__(env)
        self.spec = spec
        self.idx = _signal_index(env, spec)
        self.g0, self.ginf, self.rate = float(gamma0), float(gamma_inf), float(rate)
        self.rho_max = max(self.g0, self.ginf, 1e-3)

    def _reward(self, state):
        x = state.obs[..., self.idx]
        t = _time(self.env, state)
        rho = instant_robustness(self.spec.formula, x, t, tuple(self.spec.variables))
        return jnp.minimum(rho, self.rho_max) - gamma_lower(t, self.g0, self.ginf, self.rate)

    def reset(self, rng):
        return self.env.reset(rng)

    def step(self, state, action):
        s = self.env.step(state, action)
        return s.replace(reward=self._reward(s).astype(jnp.float32))


class SparseRobustness(_Wrapper):
    def __init__(self, env, spec, until="paper"):
        super().__init__(env)
        self.spec = spec
        self.until = until
        self.idx = _signal_index(env, spec)
        self.T = int(getattr(env, "num_steps", round(env.horizon / env.dt)))

    def reset(self, rng):
        s = self.env.reset(rng)
        h = jnp.zeros((self.T + 1, len(self.idx)), jnp.float32).at[0].set(s.obs[..., self.idx])
        return s.replace(info={**s.info, "history": h})

    def step(self, state, action):
        from stt_rl import stl

        s = self.env.step(state, action)
        k = jnp.clip(s.info["step"], 0, self.T)
        h = state.info["history"].at[k].set(s.obs[..., self.idx])
        rob = stl.robustness(self.spec.formula, h, float(self.env.dt),
                             variables=tuple(self.spec.variables), until=self.until, jit=False)
        last = s.info["step"] >= self.T
        rob = jnp.clip(jnp.nan_to_num(rob), -_BIG, _BIG)
        return s.replace(reward=jnp.where(last, rob, 0.0).astype(jnp.float32),
                         info={**s.info, "history": h})


class Scaled(_Wrapper):
    """r = max(scale * r, floor) (floor None: no bound). The floor saturates the signed distance far
    outside the tube, so the critic's targets stay bounded (a runaway cart or a spinning pendulum
    no longer dominates them)."""

    def __init__(self, env, scale, floor=None):
        super().__init__(env)
        self.scale = float(scale)
        self.floor = None if floor is None else float(floor)

    def reset(self, rng):
        return self.env.reset(rng)

    def step(self, state, action):
        s = self.env.step(state, action)
        r = s.reward * self.scale
        if self.floor is not None:
            r = jnp.maximum(r, jnp.asarray(self.floor, r.dtype))
        return s.replace(reward=r)
