"""The environment interface: brax's `Env`/`State`/`Wrapper`, without importing brax.

An env has `reset(rng) -> State`, `step(state, action) -> State`, `observation_size`,
`action_size`, `backend` and `unwrapped`; a `State` is a pytree with the fields of brax's
(pipeline_state, obs, reward, done, metrics, info) and its `replace`. brax's own classes live in
`brax.envs.base`, whose import loads every brax env and MuJoCo's MJX (1.5-2 s of a cold start);
an analytic run needs none of that. The two are interchangeable by duck typing: these wrappers
drive a brax env, and brax's wrappers drive these envs.
"""
from __future__ import annotations

import abc
from typing import Any, Dict, Optional

import jax
from flax import struct

__all__ = ["State", "Env", "Wrapper"]


@struct.dataclass
class State:
    """One step of an environment: the physics' own state, the observation, the reward of the step
    that led here, done (1.0 at an episode's end), and dicts of metrics and info."""

    pipeline_state: Optional[Any]
    obs: jax.Array
    reward: jax.Array
    done: jax.Array
    metrics: Dict[str, jax.Array] = struct.field(default_factory=dict)
    info: Dict[str, Any] = struct.field(default_factory=dict)


class Env(abc.ABC):
    """reset/step and the sizes of the observation and action vectors."""

    @abc.abstractmethod
    def reset(self, rng: jax.Array) -> State:
        """The initial state drawn from `rng`."""

    @abc.abstractmethod
    def step(self, state: State, action: jax.Array) -> State:
        """The state one step after `state` under `action`."""

    @property
    @abc.abstractmethod
    def observation_size(self) -> int:
        """Length of the observation vector."""

    @property
    @abc.abstractmethod
    def action_size(self) -> int:
        """Length of the action vector."""

    @property
    @abc.abstractmethod
    def backend(self) -> str:
        """The physics backend ("analytic", "mjx", ...)."""

    @property
    def unwrapped(self) -> "Env":
        """The innermost env (itself, for an env that wraps nothing)."""
        return self


class Wrapper(Env):
    """An env around `env`: reset, step, the sizes and any other attribute are forwarded to it."""

    def __init__(self, env: Env):
        self.env = env

    def reset(self, rng: jax.Array) -> State:
        return self.env.reset(rng)

    def step(self, state: State, action: jax.Array) -> State:
        return self.env.step(state, action)

    @property
    def observation_size(self) -> int:
        return self.env.observation_size

    @property
    def action_size(self) -> int:
        return self.env.action_size

    @property
    def unwrapped(self) -> Env:
        return self.env.unwrapped

    @property
    def backend(self) -> str:
        return self.unwrapped.backend

    def __getattr__(self, name):
        if name == "__setstate__":  # unpickling looks it up before self.env exists
            raise AttributeError(name)
        return getattr(self.env, name)
