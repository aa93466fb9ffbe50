"""Cart-pole with Florian's (2007) corrected equations, theta = 0 upright, RK4 sub-steps."""
from __future__ import annotations

import jax.numpy as jnp

from envs.base import AnalyticEnv, on_stacked, rk4_platform
from envs.config import CartpoleConfig
from envs.inputs import BoxInput
from envs.registry import register

STATE_NAMES = ("x", "x_dot", "theta", "theta_dot")
# One RK4 step of 0.02 s is already within 1e-4 relative of the exact flow: measured against
# solve_ivp (DOP853, rtol 1e-12) in float64 over |x|<=6, |x_dot|<=10, |theta|<=2 pi, |theta_dot|<=15,
# |F|<=20: worst error 8e-7 of ||x|| and 4e-5 of the step's increment (2 sub-steps: 5e-8, 2e-6).
# MJX: MuJoCo's RK4 at the same dt is the same classical RK4 step, equal to the analytic one to float32
# rounding (1e-6 over 200 random-input steps), so one MuJoCo step per env step (4 cost 4x, no gain).
DEFAULT_SUBSTEPS = {"analytic": 1, "mjx": 1}


def derivative_components(s, u, *, g, m_c, m_p, l):
    """(x, x_dot, theta, theta_dot)' from the state's components (a tuple of arrays)."""
    _, xd, th, thd = s
    f = u[..., 0]
    m = m_c + m_p
    sin, cos = jnp.sin(th), jnp.cos(th)
    thdd = (g * sin - cos * (f + m_p * l * thd * thd * sin) / m) / (l * (4.0 / 3.0 - m_p * cos * cos / m))
    xdd = (f + m_p * l * (thd * thd * sin - thdd * cos)) / m
    return xd, xdd, thd, thdd


def derivative(s, u, *, g, m_c, m_p, l):
    """x' = f(x, u) on a stacked state [..., 4]."""
    return on_stacked(lambda c, a: derivative_components(c, a, g=g, m_c=m_c, m_p=m_p, l=l), s, u)


def input_set(cfg: CartpoleConfig) -> BoxInput:
    return BoxInput.symmetric((cfg.f_max,))


def analytic(cfg: CartpoleConfig) -> AnalyticEnv:
    n = cfg.substeps or DEFAULT_SUBSTEPS["analytic"]
    p = dict(g=cfg.g, m_c=cfg.m_c, m_p=cfg.m_p, l=cfg.l)

    def flow(x, u):
        return rk4_platform(lambda s, a: derivative_components(s, a, **p), x, u, cfg.dt, n)

    return AnalyticEnv(flow, name="cartpole", state_names=STATE_NAMES, input_set=input_set(cfg),
                       dt=cfg.dt, horizon=cfg.horizon, initial=cfg.initial)


# The MJX factory is named by text, resolved when first used: envs.mjx builds on this module.
register("cartpole", analytic=analytic, mjx="envs.mjx:cartpole", config=CartpoleConfig)
