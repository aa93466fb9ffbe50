"""A gymnasium view of an stt-rl environment, for other RL libraries (the [gym] extra).

    from stt_rl.gym import GymEnv, make_gym_env
    env = GymEnv(task.train_env, features)           # a gymnasium.Env
    make = make_gym_env(task.train_env, features)     # a constructor; every env it makes shares
    venv = DummyVecEnv([make] * 8)                    # one compiled reset and step

The env is one of ours (brax-style, pure JAX: `envs.make`, or `stt_rl.task.build_task`'s), without
auto-reset. Actions are Box(-1, 1)^m, mapped onto the physical input set by the env; observations
are `features(obs)` (default: the obs itself, [x, t / t_f, ...]); the reward is the env's (the tube
reward). An episode ends at the horizon (truncated) or on a non-finite state (terminated).
"""
from __future__ import annotations

import functools
from typing import Callable, NamedTuple

try:
    import gymnasium
    from gymnasium import spaces
except ImportError as e:  # pragma: no cover - the optional extra
    raise ImportError("stt_rl.gym needs gymnasium: pip install 'stt-rl[gym]'") from e
import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["GymEnv", "make_gym_env", "compile_env"]


class Compiled(NamedTuple):
    """The env's jitted reset(key) -> (state, obs) and step(state, a) -> (state, obs, r, done,
    truncation), and the observation and action sizes."""

    reset: Callable
    step: Callable
    obs_dim: int
    act_dim: int


def compile_env(env, features: Callable | None = None) -> Compiled:
    """Jit `env`'s reset and step once, with observations `features(obs)` (default: obs)."""
    features = features or (lambda o: o)

    def reset(key):
        s = env.reset(key)
        return s, features(s.obs)

    def step(state, action):
        s = env.step(state, action)
        trunc = s.info.get("truncation", jnp.zeros_like(s.done))
        return s, features(s.obs), s.reward, s.done, trunc

    obs = jax.eval_shape(features, jax.ShapeDtypeStruct((env.observation_size,), jnp.float32))
    return Compiled(jax.jit(reset), jax.jit(step), int(obs.shape[-1]), int(env.action_size))


class GymEnv(gymnasium.Env):
    """`env` (one of ours) as a gymnasium.Env; `features` maps its obs to what the agent sees,
    `seed` seeds the initial states (reset(seed=...) reseeds). `compiled`: share another
    instance's `compile_env(env, features)`."""

    metadata = {"render_modes": []}

    def __init__(self, env, features: Callable | None = None, seed: int = 0, compiled: Compiled | None = None):
        self._c = compiled or compile_env(env, features)
        self.observation_space = spaces.Box(-np.inf, np.inf, (self._c.obs_dim,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (self._c.act_dim,), np.float32)
        self._key = jax.random.PRNGKey(seed)
        self._state = None

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if seed is not None:
            self._key = jax.random.PRNGKey(seed)
        self._key, k = jax.random.split(self._key)
        self._state, obs = self._c.reset(k)
        return np.asarray(obs), {}

    def step(self, action):
        self._state, obs, r, done, trunc = self._c.step(self._state, jnp.asarray(action, jnp.float32))
        obs, r, done, trunc = jax.device_get((obs, r, done, trunc))
        truncated = bool(trunc > 0)
        terminated = bool(done > 0) and not truncated
        return np.asarray(obs), float(r), terminated, truncated, {}


def make_gym_env(env, features: Callable | None = None, seed: int = 0) -> Callable[[], GymEnv]:
    """A no-argument constructor of `GymEnv(env, features, seed)`; the envs it makes share one
    compiled reset and step (a vectorized env of n of them compiles once)."""
    return functools.partial(GymEnv, env, features, seed, compile_env(env, features))
