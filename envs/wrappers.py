"""Wrappers, one concern each. Attribute lookup falls through to the wrapped env, so `env.dt`,
`env.horizon`, `env.state_names`, `env.input_limit`, `env.num_steps` work through any stack.

The canonical stack (what `envs.make` builds, innermost first):

    DynamicsEnv -> Disturbance -> TubeReward -> TimeAugmentation -> EpisodeLength
                -> NonFiniteGuard -> AutoReset

The training aids (tube starts, tube features, the training episode limit, action repeat) are
wrappers too, in `envs.aids`; `stt_rl.task` composes the training run's stack.

Every wrapper keeps the contract: `obs[..., :n]` is the physical state, `info["step"]` the clock.
All work on one environment and under `jax.vmap`; `AutoReset` also takes a batched env (`Vmap`),
where it resets with one `lax.cond` per batch instead of a select per environment.
"""
from __future__ import annotations

import functools
from typing import Any, Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from envs.interface import Env, State
from envs.interface import Wrapper as _Wrapper

from envs.base import DynamicsEnv, state_indices


def sum_last(x):
    """Sum over a small static last axis as unrolled adds: XLA fuses these into the step's loop,
    where a reduce would split it (measured: a reduce in the guard cost 2x throughput)."""
    acc = x[..., 0]
    for i in range(1, x.shape[-1]):
        acc = acc + x[..., i]
    return acc


class Wrapper(_Wrapper):
    """The interface's wrapper (brax's, envs.interface): forwards reset/step/sizes, and any other attribute, to `self.env`."""


def raw_key(rng):
    """A raw uint32 key from a typed or raw PRNG key (raw keys select cleanly under jnp.where)."""
    if jnp.issubdtype(rng.dtype, jax.dtypes.prng_key):
        return jax.random.key_data(rng)
    return rng


def select(pred, a, b):
    """Per-leaf `jnp.where(pred, a, b)` over two pytrees, with a scalar or leading-batch `pred`."""
    def sel(x, y):
        p = jnp.reshape(pred, pred.shape + (1,) * (x.ndim - pred.ndim))
        return jnp.where(p, x, y)
    return jax.tree.map(sel, a, b)


def per_variable(value, names: Sequence[str], what: str) -> np.ndarray:
    """A scalar, a sequence in `names` order, or a {name: value} dict (missing names get 0)."""
    if isinstance(value, Mapping):
        unknown = sorted(set(value) - set(names))
        if unknown:
            raise ValueError(f"{what}: unknown variables {unknown}; valid: {tuple(names)}")
        return np.asarray([float(value.get(n, 0.0)) for n in names], np.float32)
    arr = np.broadcast_to(np.asarray(value, np.float32), (len(names),)).copy()
    return arr


class TimeAugmentation(Wrapper):
    """Appends t / t_f to the observation (the time-aware state of the paper, normalized)."""

    def _augment(self, state: State) -> State:
        tau = state.info["step"].astype(jnp.float32) * np.float32(self.env.dt / self.env.horizon)
        return state.replace(obs=jnp.concatenate([state.obs, tau[..., None]], axis=-1))

    def reset(self, rng):
        """The wrapped reset(rng), t / t_f appended to its observation."""
        return self._augment(self.env.reset(rng))

    def step(self, state, action):
        """The wrapped step(state, action), t / t_f appended to its observation."""
        return self._augment(self.env.step(state, action))

    @property
    def observation_size(self) -> int:
        """The wrapped observation size plus one (the time)."""
        return self.env.observation_size + 1


class TubeReward(Wrapper):
    """Adds the paper's tube reward, read from a Tube's `at(t)` inside the jitted step.

    rect (eq. reward_rect): sum_i k_i min(x_i - l_i(t), u_i(t) - x_i).
    ball (eq. reward_sph):  k (r(t) - ||x - c(t)||_2).
    `tube.variables` are matched by name to `env.state_names`. at="next" scores the post-step state
    x_{t+1} at t+1 (so the last state x_T is scored and the reward depends on the action);
    at="current" scores x_t at t, as Alg. 1 line 9 of the paper (the reward ignores the action).
    evaluate="table" (default) tabulates tube.at(k dt) for k = 0..num_steps at construction and
    looks the step's row up; "direct" calls tube.at(t) inside the step (any t, costlier for
    B-spline/Bernstein tubes). Both give tube.at's values at the step's time.
    """

    def __init__(self, env: Env, tube: Any, gains: Any = 1.0, at: str = "next",
                 evaluate: str = "table"):
        super().__init__(env)
        if evaluate not in ("table", "direct"):
            raise ValueError(f"TubeReward evaluate= must be 'table' or 'direct', got {evaluate!r}")
        self.evaluate = evaluate
        if at not in ("next", "current"):
            raise ValueError(f"TubeReward at= must be 'next' or 'current', got {at!r}")
        idx = state_indices(tube.variables, env.state_names)
        shape = tube.shape
        self.tube = tube
        self.at = at
        self._idx = tuple(int(i) for i in idx)
        d = len(self._idx)
        if shape == "rect":
            self._gains = per_variable(gains, tuple(tube.variables), "reward_gains")
        else:
            g = np.asarray(gains, np.float32)
            if g.size != 1:
                raise ValueError(f"a ball tube takes one scalar gain k, got {gains!r}")
            self._gains = np.float32(g.reshape(()))
        self._d = d
        if evaluate == "table":
            # The reward only ever reads the tube at t = k dt, k = 0..num_steps: tabulate those once
            # (exactly tube.at(k dt)), so a step costs one small lookup whatever the tube's basis.
            steps = np.arange(int(env.num_steps) + 1, dtype=np.float32) * np.float32(env.dt)
            a, b = tube.at(jnp.asarray(steps))
            self._table = (np.asarray(a, np.float32), np.asarray(b, np.float32))

    def tube_reward(self, obs, step):
        """r'(x, t) for the state in obs (physical part first) at time step * dt."""
        if self.evaluate == "table":
            k = jnp.clip(step, 0, self._table[0].shape[0] - 1)
            a, b = jnp.asarray(self._table[0])[k], jnp.asarray(self._table[1])[k]
        else:
            a, b = self.tube.at(step.astype(jnp.float32) * np.float32(self.env.dt))
        # Per-component static slices, no stack and no gather: XLA fuses them into the step.
        xs = [obs[..., i] for i in self._idx]
        if self.tube.shape == "rect":
            lo, hi = a, b
            k = self._gains
            terms = [k[j] * jnp.minimum(x - lo[..., j], hi[..., j] - x) for j, x in enumerate(xs)]
            return functools.reduce(jnp.add, terms)
        center, radius = a, b
        sq = [jnp.square(x - center[..., j]) for j, x in enumerate(xs)]
        return self._gains * (radius - jnp.sqrt(functools.reduce(jnp.add, sq)))

    def step(self, state, action):
        """The wrapped step(state, action), its reward plus the tube reward (module doc)."""
        new = self.env.step(state, action)
        scored = new if self.at == "next" else state
        r = self.tube_reward(scored.obs, scored.info["step"])
        return new.replace(reward=new.reward + r.astype(new.reward.dtype))


class EpisodeLength(Wrapper):
    """Truncates at `num_steps` (default round(horizon / dt)): done = 1, info["truncation"] = 1."""

    def __init__(self, env: Env, num_steps: int | None = None):
        super().__init__(env)
        self._num_steps = int(num_steps) if num_steps is not None else int(env.num_steps)

    @property
    def num_steps(self) -> int:
        """Steps of an episode: the truncation step."""
        return self._num_steps

    def reset(self, rng):
        """The wrapped reset(rng) with info['truncation'] = 0."""
        state = self.env.reset(rng)
        state.info["truncation"] = jnp.zeros_like(state.reward)
        return state

    def step(self, state, action):
        """The wrapped step(state, action), done and truncated at num_steps."""
        new = self.env.step(state, action)
        at_end = new.info["step"] >= self._num_steps
        trunc = jnp.where(at_end, 1.0 - new.done, 0.0).astype(new.reward.dtype)
        info = dict(new.info)
        info["truncation"] = trunc
        return new.replace(done=jnp.where(at_end, jnp.ones_like(new.done), new.done), info=info)


class NonFiniteGuard(Wrapper):
    """A NaN/inf observation terminates the episode and is counted.

    The offending step is undone: its pipeline state and observation are replaced by the last finite
    ones (so `AutoReset` above, or the user, resets from a finite state), done = 1, truncation = 0,
    and metrics["nonfinite"] (NaN/inf terminations since `reset`) grows by one. Its reward is
    ``nonfinite_reward - |r_last| * steps_left``: r_last is the reward of the step that reached the
    last finite state, steps_left the steps of the episode (``num_steps``) still to go. So the
    blow-up is never worth more than the rest of the episode spent at the last finite state's reward
    (when that reward is negative, outside a tube), nor less costly than losing it (when it is
    positive, inside a tube): a policy cannot escape a negative reward by making the dynamics diverge.
    """

    def __init__(self, env: Env, nonfinite_reward: float = 0.0):
        super().__init__(env)
        self.nonfinite_reward = float(nonfinite_reward)

    def reset(self, rng):
        """The wrapped reset(rng) with metrics['nonfinite'] = 0."""
        state = self.env.reset(rng)
        state.metrics["nonfinite"] = jnp.zeros_like(state.reward)
        return state

    def step(self, state, action):
        """The wrapped step(state, action), undone and ended where the observation is not finite."""
        new = self.env.step(state, action)
        # One sum is non-finite iff some entry is (barring float32 overflow of the sum itself).
        # The reward is not part of the test: it is finite whenever the state is (the tube is
        # finite), and testing it makes XLA:CPU re-evaluate the tube in every output's fusion.
        bad = ~jnp.isfinite(sum_last(new.obs))
        if bad.ndim == 0:
            return self._undo(bad, state, new)
        # Batched (under `Vmap`): one reduction, and the repair only when some env needs it, so
        # the common path does not re-evaluate the step inside every output's select.
        return jax.lax.cond(jnp.any(bad), lambda n: self._undo(bad, state, n), lambda n: n, new)

    def _undo(self, bad, state, new):
        info = dict(new.info)
        if "truncation" in info:
            info["truncation"] = jnp.where(bad, 0.0, info["truncation"]).astype(info["truncation"].dtype)
        metrics = dict(new.metrics)
        metrics["nonfinite"] = state.metrics["nonfinite"] + bad.astype(new.reward.dtype)
        left = jnp.maximum(int(self.env.num_steps) - state.info["step"], 1).astype(new.reward.dtype)
        last = jnp.nan_to_num(state.reward.astype(new.reward.dtype), nan=0.0, posinf=0.0, neginf=0.0)
        worst = jnp.asarray(self.nonfinite_reward, new.reward.dtype) - jnp.abs(last) * left
        return new.replace(
            pipeline_state=select(bad, state.pipeline_state, new.pipeline_state),
            obs=select(bad, state.obs, new.obs),
            reward=jnp.where(bad, worst, new.reward),
            done=jnp.where(bad, jnp.ones_like(new.done), new.done),
            metrics=metrics, info=info)


class AutoReset(Wrapper):
    """When an episode ends, replaces the state by a fresh reset drawn from the episode's rng.

    Unlike brax's AutoResetWrapper (which restores the cached first state), every episode starts
    from a new random initial state. The returned state keeps the ended step's reward, done,
    truncation and metrics; info["final_obs"] holds the observation before the reset (what a
    critic bootstraps from at truncation); info["step"] restarts at 0.
    On a batched env (`Vmap` below) the reset runs inside one lax.cond(any(done)).
    """

    def reset(self, rng):
        """The wrapped reset(rng) with info['final_obs'] its observation."""
        state = self.env.reset(rng)
        state.info["final_obs"] = state.obs
        return state

    def _merge(self, done, new, fresh):
        info = dict(new.info)
        info["final_obs"] = new.obs
        info["step"] = jnp.where(done, fresh.info["step"], new.info["step"])
        info["rng"] = select(done, fresh.info["rng"], new.info["rng"])
        return new.replace(pipeline_state=select(done, fresh.pipeline_state, new.pipeline_state),
                           obs=select(done, fresh.obs, new.obs), info=info)

    def step(self, state, action):
        """The wrapped step(state, action), an ended episode replaced by a fresh reset."""
        new = self.env.step(state, action)
        done = new.done > 0
        if done.ndim == 0:
            return self._merge(done, new, self.env.reset(new.info["rng"]))

        def with_reset(new):
            return self._merge(done, new, self.env.reset(new.info["rng"]))

        def without(new):
            info = dict(new.info)
            info["final_obs"] = new.obs
            return new.replace(info=info)

        return jax.lax.cond(jnp.any(done), with_reset, without, new)


class Disturbance(Wrapper):
    """Bounded, seeded additive disturbance: x_{t+1} = f(x_t, u_t) + w_t, w_t ~ U[-b, b]^n.

    b is per state variable (scalar, sequence or {name: b}); w is drawn from the episode's rng, so
    a reset key fixes the whole disturbance sequence. Must wrap the `DynamicsEnv` directly, since it
    rewrites the physical state.
    """

    def __init__(self, env: Env, bound: Any):
        if not isinstance(env, DynamicsEnv):
            raise TypeError("Disturbance must wrap the bare DynamicsEnv (envs.dynamics(...)) directly")
        super().__init__(env)
        self.bound = per_variable(bound, env.state_names, "disturbance")
        if np.any(self.bound < 0):
            raise ValueError(f"disturbance bounds must be >= 0, got {self.bound}")

    def step(self, state, action):
        """The wrapped step(state, action), the disturbance w added to the new state."""
        new = self.env.step(state, action)
        rng, key = jax.random.split(new.info["rng"])
        w = jax.random.uniform(key, new.obs.shape, jnp.float32, -self.bound, self.bound)
        new = self.env.replace_physical_state(new, new.obs + w)
        info = dict(new.info)
        info["rng"] = rng
        info["disturbance"] = w
        return new.replace(info=info)

    def reset(self, rng):
        """The wrapped reset(rng) with info['disturbance'] = 0."""
        state = self.env.reset(rng)
        state.info["disturbance"] = jnp.zeros_like(state.obs)
        return state


class Vmap(Wrapper):
    """A batch of `num_envs` environments: reset(rng) splits one key, step takes [B, m] actions."""

    def __init__(self, env: Env, num_envs: int):
        super().__init__(env)
        self.num_envs = int(num_envs)

    def reset(self, rng):
        """num_envs resets: from one key `rng` split, or from a [num_envs] batch of keys."""
        rng = raw_key(rng)
        keys = jax.random.split(rng, self.num_envs) if rng.ndim == 1 else rng
        return jax.vmap(self.env.reset)(keys)

    def step(self, state, action):
        """The wrapped step vmapped over a batch of states and [num_envs, m] actions."""
        return jax.vmap(self.env.step)(state, action)
