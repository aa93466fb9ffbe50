"""Differential-drive robot as a unicycle: exact flow for (v, omega) held over a step."""
from __future__ import annotations

import jax.numpy as jnp

from envs.base import AnalyticEnv
from envs.config import TurtlebotConfig
from envs.inputs import BoxInput
from envs.registry import register

STATE_NAMES = ("x", "y", "theta")
DEFAULT_SUBSTEPS = {"analytic": 1, "mjx": 20}


def _sinc(phi):
    """sin(phi)/phi, finite with finite gradients at phi = 0 (double-where, Taylor near 0)."""
    small = jnp.abs(phi) < 1e-2
    safe = jnp.where(small, 1.0, phi)
    p2 = phi * phi
    return jnp.where(small, 1.0 - p2 / 6.0 * (1.0 - p2 / 20.0), jnp.sin(safe) / safe)


def unicycle_flow(x, u, dt: float):
    """Exact solution after dt of the unicycle with constant (v, omega).

    With phi = omega dt / 2: sin(th + 2 phi) - sin(th) = 2 cos(th + phi) sin(phi), so the chord is
    v dt sinc(phi) along the heading th + phi. No division by omega, so omega -> 0 is exact and safe.
    """
    px, py, th = x[..., 0], x[..., 1], x[..., 2]
    v, om = u[..., 0], u[..., 1]
    phi = (0.5 * dt) * om
    chord = (v * dt) * _sinc(phi)
    mid = th + phi
    return jnp.stack([px + chord * jnp.cos(mid), py + chord * jnp.sin(mid), th + 2.0 * phi], axis=-1)


def input_set(cfg: TurtlebotConfig) -> BoxInput:
    return BoxInput.symmetric((cfg.v_max, cfg.omega_max))


def analytic(cfg: TurtlebotConfig) -> AnalyticEnv:
    n = cfg.substeps or DEFAULT_SUBSTEPS["analytic"]
    h = cfg.dt / n

    def flow(x, u):
        for _ in range(n):  # exact either way; sub-steps only matter to a user who wants them
            x = unicycle_flow(x, u, h)
        return x

    return AnalyticEnv(flow, name="turtlebot", state_names=STATE_NAMES, input_set=input_set(cfg),
                       dt=cfg.dt, horizon=cfg.horizon, initial=cfg.initial)


# The MJX factory is named by text, resolved when first used: envs.mjx builds on this module.
register("turtlebot", analytic=analytic, mjx="envs.mjx:turtlebot", config=TurtlebotConfig)
