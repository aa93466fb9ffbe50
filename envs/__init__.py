"""Environments for stt-rl: turtlebot, cartpole and spacecraft, as analytic JAX and as MJX.

    env = envs.make("cartpole", tube=tube, reward_gains=(1.0, 2.0))        # analytic, full stack
    env = envs.make("spacecraft", backend="mjx", dt=0.1, disturbance=0.01)
    bare = envs.dynamics("turtlebot", v_max=10.0)                            # no wrappers
    env = envs.wrap(bare, envs.config("turtlebot", tube=tube))               # the standard stack

Every environment is a brax `Env` (reset(rng), step(state, action), observation_size,
action_size); actions live in [-1, 1]^m and are mapped onto the physical input set.
"""
from __future__ import annotations

import os
import pathlib

from envs import config as _config
from envs import wrappers
from envs.base import AnalyticEnv, DynamicsEnv, rk4
from envs.config import CartpoleConfig, EnvConfig, SpacecraftConfig, TurtlebotConfig
from envs.inputs import BallInput, BoxInput

NAMES = ("turtlebot", "cartpole", "spacecraft")
BACKENDS = ("analytic", "mjx")
_CONFIGS = {"turtlebot": TurtlebotConfig, "cartpole": CartpoleConfig, "spacecraft": SpacecraftConfig}


def assets_dir() -> pathlib.Path:
    """The repository's assets/ folder (MJCF models), or $STT_RL_ASSETS if set."""
    env = os.environ.get("STT_RL_ASSETS")
    path = pathlib.Path(env) if env else pathlib.Path(__file__).resolve().parent.parent / "assets"
    if not (path / "cartpole.xml").is_file():
        raise FileNotFoundError(
            f"MJCF assets not found in {path}: install the project editable from its repository "
            "(pip install -e .) or point STT_RL_ASSETS at the assets/ folder")
    return path


def _module(name: str):
    if name not in NAMES:
        raise ValueError(f"unknown environment {name!r}; choose one of {NAMES}")
    import importlib
    return importlib.import_module(f"envs.{name}")


def config(name: str, **overrides) -> EnvConfig:
    """The default config of `name` (CASES.md values) with `overrides` applied."""
    _module(name)
    return _config.apply_overrides(_CONFIGS[name](), overrides)


def dynamics(name: str, backend: str = "analytic", **overrides) -> DynamicsEnv:
    """The bare dynamics env (obs = x, reward 0, never done); wrap it with `wrap` or by hand."""
    cfg = overrides.pop("_config", None) or config(name, **overrides)
    mod = _module(name)
    if backend == "analytic":
        return mod.analytic(cfg)
    if backend == "mjx":
        from envs import mjx as _mjx
        return _mjx.make_mjx(name, cfg)
    raise ValueError(f"unknown backend {backend!r}; choose one of {BACKENDS}")


def wrap(env: DynamicsEnv, cfg: EnvConfig, num_envs: int | None = None):
    """The standard wrapper stack over a bare env, as `cfg` asks (see envs.wrappers).

    With num_envs, the env is batched (`wrappers.Vmap`) below the NaN guard and the auto-reset,
    which then act once per batch (one lax.cond) instead of a select per environment: the fast
    path for training (about 2x the throughput of vmapping the per-env stack).
    """
    if cfg.disturbance is not None:
        env = wrappers.Disturbance(env, cfg.disturbance)
    if cfg.tube_starts > 0:
        start_tube = cfg.start_tube if cfg.start_tube is not None else cfg.tube
        if start_tube is None:
            raise ValueError("tube_starts > 0 needs a tube (tube= or start_tube=) to draw the starts from")
        env = wrappers.TubeStarts(env, start_tube, cfg.tube_starts, cfg.tube_starts_shrink,
                                  cfg.tube_starts_rates, cfg.tube_starts_window)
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
    """`name` in NAMES, `backend` in BACKENDS; `overrides` are fields of the env's config class
    (dt, horizon, initial, substeps, tube, reward_gains, reward_at, disturbance, tube_starts,
    tube_starts_shrink, tube_starts_rates, tube_starts_window, start_tube, auto_reset, time_feature,
    and model parameters). Returns the wrapped brax Env: one environment, or with num_envs a batch of them (reset(key) -> [num_envs] states, step takes [num_envs, m] actions)."""
    cfg = config(name, **overrides)
    return wrap(dynamics(name, backend, _config=cfg), cfg, num_envs)


__all__ = [
    "make", "dynamics", "wrap", "config", "assets_dir", "wrappers", "NAMES", "BACKENDS",
    "DynamicsEnv", "AnalyticEnv", "rk4", "BoxInput", "BallInput",
    "EnvConfig", "TurtlebotConfig", "CartpoleConfig", "SpacecraftConfig",
]
