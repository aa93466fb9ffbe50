"""The reward table: ``reward.kind`` -> a function that puts that reward on the env.

- ``"tube"`` (default): the STT reward of the paper (eq. 6/7), the signed distance to the tube
  boundary (``envs.wrappers.TubeReward``, gains ``reward.gains``).
- ``"funnel"``: Saxena, Gorantla and Jagtap (RA-L 2024): ``r = rho(x_t, t) - gamma_L(t)`` with an
  exponentially rising lower funnel ``gamma_L(t) = (-g0 - g_inf) exp(-l t) + g_inf``. ``rho(x, t)``
  is the spec's *instantaneous* robustness at time t: every temporal operator whose window covers t
  contributes its operand's robustness at x (G and F alike: the funnel asks for the operand over the
  whole window), operators whose windows do not cover t contribute nothing. Clipped above at
  ``max(g0, g_inf)`` so that inactive phases do not dominate the return.
- ``"sparse"``: 0 at every step but the last, where it is the spec's robustness over the episode
  (the env keeps the episode's states in ``info["history"]``).

Every entry of ``REWARDS`` takes ``(env, reward_cfg, *, spec, tube, until, at, evaluate)`` and
returns the env with its reward; ``wrap`` looks the kind up and adds ``reward.scale`` and
``reward.floor`` (one ``Scaled`` wrapper). The wrapped env is the physical one (under the time
feature and the horizon), so the reward reads the state and ``info["step"]``.

The monitor (``stt_rl.stl.robustness`` in the evaluator) judges every kind; none of these judge
themselves.
"""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from envs.base import state_indices
from envs.wrappers import TubeReward, Wrapper
from stt_rl import stl
from stt_rl.stl.formula import (
    Abs, Always, And, Ball, Box, Eventually, FalseF, Implies, InRegion, Linear, Not, Or, Release,
    TrueF, Until, nnf,
)

__all__ = ["KINDS", "REWARDS", "wrap", "instant_robustness", "FunnelReward", "SparseRobustness",
           "Scaled", "gamma_lower"]

_BIG = 1e6


def tube_reward(env, rc, *, spec=None, tube, until="paper", at="next", evaluate="table"):
    """The paper's tube reward on `env`: ``TubeReward(tube, gains, at, evaluate)``, with the
    gains of `rc` (a RewardConfig; empty: 1). `spec` and `until` are not used."""
    g = tuple(rc.gains) if rc.gains else (1.0,)
    return TubeReward(env, tube, g[0] if len(g) == 1 else g, at, evaluate)


def funnel_reward(env, rc, *, spec, tube=None, until="paper", at="next", evaluate="table"):
    """The funnel reward of `spec` with the funnel parameters of `rc`; the tube is not used."""
    return FunnelReward(env, spec, rc.funnel_gamma0, rc.funnel_gamma_inf, rc.funnel_rate)


def sparse_reward(env, rc, *, spec, tube=None, until="paper", at="next", evaluate="table"):
    """The spec's robustness (semantics `until`) at the episode's last step; the tube is not used."""
    return SparseRobustness(env, spec, until)


REWARDS = {"tube": tube_reward, "funnel": funnel_reward, "sparse": sparse_reward}
KINDS = tuple(REWARDS)


def wrap(env, rc, *, spec, tube, until: str = "paper", at: str = "next", evaluate: str = "table"):
    """`env` with the reward ``rc.kind`` (`rc`: a RewardConfig) from ``REWARDS``, then
    ``rc.scale`` and ``rc.floor``. `spec`, `tube`: the run's; `until`: the monitor's until
    semantics (sparse); `at`, `evaluate`: the tube reward's ``TubeReward`` options."""
    if rc.kind not in REWARDS:
        raise ValueError(f"reward.kind={rc.kind!r}; choose one of {KINDS}")
    env = REWARDS[rc.kind](env, rc, spec=spec, tube=tube, until=until, at=at, evaluate=evaluate)
    if rc.scale != 1.0 or rc.floor is not None:
        env = Scaled(env, rc.scale, rc.floor)
    return env


def gamma_lower(t, gamma0: float, gamma_inf: float, rate: float):
    """The funnel's lower bound at time t (s): (-gamma0 - gamma_inf) exp(-rate t) + gamma_inf."""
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
    """rho(x, t): the robustness of `formula` at the states x [..., len(variables)] (in the order
    of `variables`) and time t (s), its temporal windows taken as gates."""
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


def _time(env, state):
    return state.info["step"].astype(jnp.float32) * np.float32(env.dt)


class FunnelReward(Wrapper):
    """r = min(rho(x, t), rho_max) - gamma_L(t), rho the spec's instant robustness (module doc)."""

    def __init__(self, env, spec, gamma0, gamma_inf, rate):
        super().__init__(env)
        self.spec = spec
        self.idx = state_indices(spec.variables, env.state_names)
        self.g0, self.ginf, self.rate = float(gamma0), float(gamma_inf), float(rate)
        self.rho_max = max(self.g0, self.ginf, 1e-3)

    def _reward(self, state):
        x = state.obs[..., self.idx]
        t = _time(self.env, state)
        rho = instant_robustness(self.spec.formula, x, t, tuple(self.spec.variables))
        return jnp.minimum(rho, self.rho_max) - gamma_lower(t, self.g0, self.ginf, self.rate)

    def reset(self, rng):
        """The wrapped reset(rng)."""
        return self.env.reset(rng)

    def step(self, state, action):
        """The wrapped step(state, action) with the funnel reward of the new state."""
        s = self.env.step(state, action)
        return s.replace(reward=self._reward(s).astype(jnp.float32))


class SparseRobustness(Wrapper):
    """r = the spec's robustness over the episode at its last step (the horizon), 0 before."""

    def __init__(self, env, spec, until="paper"):
        super().__init__(env)
        self.spec = spec
        self.until = until
        self.idx = state_indices(spec.variables, env.state_names)
        self.T = int(getattr(env, "num_steps", round(env.horizon / env.dt)))

    def reset(self, rng):
        """The wrapped reset(rng), the history holding x0."""
        s = self.env.reset(rng)
        h = jnp.zeros((self.T + 1, len(self.idx)), jnp.float32).at[0].set(s.obs[..., self.idx])
        return s.replace(info={**s.info, "history": h})

    def step(self, state, action):
        """The wrapped step(state, action): the history grows; the reward is the robustness at the last step."""
        s = self.env.step(state, action)
        k = jnp.clip(s.info["step"], 0, self.T)
        h = state.info["history"].at[k].set(s.obs[..., self.idx])
        rob = stl.robustness(self.spec.formula, h, float(self.env.dt),
                             variables=tuple(self.spec.variables), until=self.until, jit=False)
        last = s.info["step"] >= self.T
        rob = jnp.clip(jnp.nan_to_num(rob), -_BIG, _BIG)
        return s.replace(reward=jnp.where(last, rob, 0.0).astype(jnp.float32),
                         info={**s.info, "history": h})


class Scaled(Wrapper):
    """r = max(scale * r, floor) (floor None: no bound). The floor saturates the signed distance far
    outside the tube, so the critic's targets stay bounded (a runaway cart or a spinning pendulum
    no longer dominates them)."""

    def __init__(self, env, scale, floor=None):
        super().__init__(env)
        self.scale = float(scale)
        self.floor = None if floor is None else float(floor)

    def reset(self, rng):
        """The wrapped reset(rng)."""
        return self.env.reset(rng)

    def step(self, state, action):
        """The wrapped step(state, action) with its reward scaled and floored."""
        s = self.env.step(state, action)
        r = s.reward * self.scale
        if self.floor is not None:
            r = jnp.maximum(r, jnp.asarray(self.floor, r.dtype))
        return s.replace(reward=r)
