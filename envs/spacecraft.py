"""Rotating rigid body: Euler's equations J w' = (J w) x w + u, torque in a Euclidean ball."""
from __future__ import annotations

import jax.numpy as jnp

from envs.base import AnalyticEnv, on_stacked, rk4_platform
from envs.config import SpacecraftConfig
from envs.inputs import BallInput
from envs.registry import register

STATE_NAMES = ("w1", "w2", "w3")
# One RK4 step of 0.1 s is within 1e-4 relative of the exact flow: measured against solve_ivp
# (DOP853, rtol 1e-12) in float64 over |w_i| <= 5 rad/s, ||u|| <= 700: worst error 8e-6 of ||w||
# and 4e-5 of the step's increment (2 sub-steps: 3e-7, 2e-6).
# MJX: MuJoCo's RK4 at the same dt is the same classical RK4 step, equal to the analytic one to float32
# rounding (1e-6 over 200 random-input steps), so one MuJoCo step per env step (4 cost 4x, no gain).
DEFAULT_SUBSTEPS = {"analytic": 1, "mjx": 1}


def derivative_components(w, u, *, J):
    """Euler's equations, omega' from omega's components (a tuple of arrays)."""
    j1, j2, j3 = (float(v) for v in J)
    w1, w2, w3 = w
    return (((j2 - j3) * w2 * w3 + u[..., 0]) * (1.0 / j1),
            ((j3 - j1) * w3 * w1 + u[..., 1]) * (1.0 / j2),
            ((j1 - j2) * w1 * w2 + u[..., 2]) * (1.0 / j3))


def derivative(w, u, *, J):
    """omega' = f(omega, u) on a stacked state [..., 3]."""
    return on_stacked(lambda c, a: derivative_components(c, a, J=J), w, u)


def input_set(cfg: SpacecraftConfig) -> BallInput:
    return BallInput(float(cfg.u_max), 3)


def analytic(cfg: SpacecraftConfig) -> AnalyticEnv:
    n = cfg.substeps or DEFAULT_SUBSTEPS["analytic"]
    J = tuple(cfg.J)

    def flow(x, u):
        return rk4_platform(lambda s, a: derivative_components(s, a, J=J), x, u, cfg.dt, n)

    return AnalyticEnv(flow, name="spacecraft", state_names=STATE_NAMES, input_set=input_set(cfg),
                       dt=cfg.dt, horizon=cfg.horizon, initial=cfg.initial)


# The MJX factory is named by text, resolved when first used: envs.mjx builds on this module.
register("spacecraft", analytic=analytic, mjx="envs.mjx:spacecraft", config=SpacecraftConfig)
