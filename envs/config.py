"""Environment configs: frozen dataclasses whose defaults are the case studies (docs/case_studies.md).

`envs.make(name, **overrides)` replaces fields of these; an unknown key is an error that lists the
valid ones. Fields common to every environment live in `EnvConfig`.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping, Optional


def _box(**kw):
    return dataclasses.field(default_factory=lambda: {k: tuple(v) for k, v in kw.items()})


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """Settings every environment has.

    dt: seconds per environment step. horizon: episode length t_f in seconds (steps = horizon/dt).
    initial: the initial box {variable: (lo, hi)}; x0 is drawn uniformly from it at every reset.
    substeps: integrator sub-steps per step (analytic RK4) or MuJoCo steps per step (mjx);
      None picks the backend's default (`default_substeps`).
    tube: a `stt_rl.tubes.Tube` (or anything with its `shape`/`variables`/`at`): adds the tube reward.
      Without a tube the reward is 0.
    reward_gains: k per tube dimension (rect; a scalar is broadcast) or the scalar k (ball).
    reward_at: "next" scores the post-step state x_{t+1} at time t+1 (default); "current" scores the
      pre-step state x_t at time t, literally Alg. 1 line 9 of the paper.
    tube_evaluate: "table" (tube.at(k dt) tabulated once, looked up per step) or "direct".
    disturbance: None, or the bound b (scalar, per-variable sequence or {variable: b}) of the additive
      disturbance w ~ U[-b, b] added to the post-step state; seeded by the episode's rng.
    auto_reset: reset to a fresh random initial state when an episode ends.
    time_feature: append t / t_f to the observation (the time-aware SAC needs it).
    """

    dt: float = 0.1
    horizon: float = 10.0
    initial: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    substeps: Optional[int] = None
    tube: Any = None
    reward_gains: Any = 1.0
    reward_at: str = "next"
    tube_evaluate: str = "table"
    disturbance: Any = None
    auto_reset: bool = True
    time_feature: bool = True


@dataclasses.dataclass(frozen=True)
class TurtlebotConfig(EnvConfig):
    """Unicycle x' = v cos(theta), y' = v sin(theta), theta' = omega; (v, omega) in a box.

    v_max, omega_max: input bounds (m/s, rad/s). The mjx backend reads wheel radius and track from
    assets/turtlebot.xml.
    """

    dt: float = 0.1
    horizon: float = 35.0
    initial: Mapping[str, Any] = _box(x=(1.0, 3.0), y=(1.0, 3.0), theta=(-math.pi / 4, math.pi / 4))
    v_max: float = 15.0
    omega_max: float = 15.0


@dataclasses.dataclass(frozen=True)
class CartpoleConfig(EnvConfig):
    """Florian (2007) cart-pole, theta = 0 upright; force F in [-f_max, f_max] N.

    g (m/s^2), m_c cart mass, m_p pole mass (kg), l pole half-length (m), uniform rod.
    """

    dt: float = 0.02
    horizon: float = 20.0
    initial: Mapping[str, Any] = _box(x=(-0.1, 0.1), x_dot=(-0.05, 0.05),
                                      theta=(math.pi - 0.1, math.pi + 0.1), theta_dot=(-0.05, 0.05))
    g: float = 9.8
    m_c: float = 1.0
    m_p: float = 0.1
    l: float = 0.5
    f_max: float = 20.0


@dataclasses.dataclass(frozen=True)
class SpacecraftConfig(EnvConfig):
    """Euler's rotational equations, body angular velocity (w1, w2, w3); torque ||u||_2 <= u_max.

    J: principal inertias (kg m^2).
    """

    dt: float = 0.1
    horizon: float = 15.0
    initial: Mapping[str, Any] = _box(w1=(0.0, 0.6), w2=(0.0, 0.6), w3=(0.4, 1.0))
    J: tuple = (200.0, 200.0, 100.0)
    u_max: float = 700.0


def apply_overrides(config, overrides: Mapping[str, Any]):
    """`config` (an EnvConfig) with the fields in `overrides` replaced; an unknown field is a
    TypeError that lists the valid ones."""
    valid = [f.name for f in dataclasses.fields(config)]
    unknown = sorted(set(overrides) - set(valid))
    if unknown:
        raise TypeError(f"unknown {type(config).__name__} keys {unknown}; valid keys: {valid}")
    return dataclasses.replace(config, **overrides)
