"""Environments for stt-rl: turtlebot, cartpole and spacecraft, as analytic JAX and as MJX.

    env = envs.make("cartpole", tube=tube, reward_gains=(1.0, 2.0))        # analytic, full stack
    env = envs.make("spacecraft", backend="mjx", dt=0.1, disturbance=0.01)
    bare = envs.dynamics("turtlebot", v_max=10.0)                            # no wrappers
    env = envs.wrap(bare, envs.config("turtlebot", tube=tube))               # the standard stack

Every environment has brax's `Env` interface (envs.interface: reset(rng), step(state, action),
observation_size, action_size) without importing brax; actions live in [-1, 1]^m and are mapped onto the physical input set.
"""
from __future__ import annotations

import importlib.resources
import os
import pathlib

from envs import config as _config
from envs import aids, wrappers
from envs.base import AnalyticEnv, DynamicsEnv, rk4
from envs.config import CartpoleConfig, EnvConfig, SpacecraftConfig, TurtlebotConfig
from envs.inputs import BallInput, BoxInput

from envs import turtlebot, cartpole, spacecraft  # noqa: E402,F401  (each registers itself)
from envs.registry import (BACKENDS, FactoryError, Registration, load_factory, register,  # noqa: E402
                           registration)
from envs.registry import names as _registry_names  # noqa: E402

ASSETS_ENV = "STT_RL_ASSETS"


def __getattr__(name: str):
    if name == "NAMES":  # a read-only view of the registry, as it is now
        return _registry_names()
    raise AttributeError(f"module 'envs' has no attribute {name!r}")


def assets_dir() -> pathlib.Path:
    """The folder of the built-in MJCF models: $STT_RL_ASSETS if set, else the installed package
    data `envs.assets` (the repository's top-level assets/ folder, mapped there by pyproject)."""
    env = os.environ.get(ASSETS_ENV)
    if env:
        path = pathlib.Path(env)
    else:
        try:
            path = pathlib.Path(str(importlib.resources.files("envs.assets").joinpath("cartpole.xml"))).parent
        except ModuleNotFoundError:  # a source tree on sys.path, not installed
            path = pathlib.Path(__file__).resolve().parent.parent / "assets"
    if not (path / "cartpole.xml").is_file():
        where = f"${ASSETS_ENV}" if env else "the installed package"
        raise FileNotFoundError(f"MJCF assets not found in {path} (from {where}): reinstall stt-rl, or "
                                f"point {ASSETS_ENV} at a folder holding turtlebot.xml, cartpole.xml "
                                "and spacecraft.xml")
    return path


def config(name: str, **overrides) -> EnvConfig:
    """The default config of the registered env `name` with `overrides` (its fields) applied."""
    return _config.apply_overrides(registration(name).config(), overrides)


def dynamics(name: str, backend: str = "analytic", **overrides) -> DynamicsEnv:
    """The bare dynamics env `name` on `backend` (obs = x, reward 0, never done), from its
    registered factory; `overrides` are fields of its config. Wrap it with `wrap` or by hand."""
    reg = registration(name)
    factory = reg.factory(backend)
    cfg = overrides.pop("_config", None) or config(name, **overrides)
    env = factory(cfg)
    if not isinstance(env, DynamicsEnv):
        raise TypeError(f"the {backend} factory of {name!r} returned a {type(env).__name__}, "
                        "not an envs.DynamicsEnv")
    return env


def wrap(env: DynamicsEnv, cfg: EnvConfig, num_envs: int | None = None):
    """The standard wrapper stack over a bare env, as `cfg` asks (see envs.wrappers): disturbance,
    tube reward, time, episode length, NaN guard, auto-reset. `env`: from `dynamics`; `cfg`: its
    EnvConfig. The training aids (`envs.aids`) are not part of it: `stt_rl.task` adds them.

    With num_envs, the env is batched (`wrappers.Vmap`) below the NaN guard and the auto-reset,
    which then act once per batch (one lax.cond) instead of a select per environment: the fast
    path for training (about 2x the throughput of vmapping the per-env stack).
    """
    if cfg.disturbance is not None:
        env = wrappers.Disturbance(env, cfg.disturbance)
    if cfg.tube is not None:
        env = wrappers.TubeReward(env, cfg.tube, cfg.reward_gains, cfg.reward_at, cfg.tube_evaluate)
    if cfg.time_feature:
        env = wrappers.TimeAugmentation(env)
    env = wrappers.EpisodeLength(env)
    if num_envs is not None:
        env = wrappers.Vmap(env, num_envs)
    env = wrappers.NonFiniteGuard(env)
    if cfg.auto_reset:
        env = wrappers.AutoReset(env)
    return env


def make(name: str, backend: str = "analytic", *, num_envs: int | None = None, **overrides):
    """The wrapped brax Env `name` (in NAMES) on `backend` (in BACKENDS): one environment, or with
    `num_envs` a batch of them (reset(key) -> [num_envs] states, step takes [num_envs, m] actions).
    `overrides` are fields of the env's config class (dt, horizon, initial, substeps, tube,
    reward_gains, reward_at, tube_evaluate, disturbance, auto_reset, time_feature, and model
    parameters)."""
    cfg = config(name, **overrides)
    return wrap(dynamics(name, backend, _config=cfg), cfg, num_envs)


__all__ = [
    "make", "dynamics", "wrap", "config", "assets_dir", "wrappers", "aids", "NAMES", "BACKENDS",
    "register", "registration", "load_factory", "Registration", "FactoryError",
    "DynamicsEnv", "AnalyticEnv", "rk4", "BoxInput", "BallInput",
    "EnvConfig", "TurtlebotConfig", "CartpoleConfig", "SpacecraftConfig",
]
