"""Analytic dynamics against scipy's solve_ivp, and the action maps.

Tolerance (CASES.md): one step within 1e-4 relative of the exact flow with the input held:
||x_step - x_exact|| <= 1e-4 * max(||x_exact||, 1), checked in float64 (jax.enable_x64), plus a
float32 check at 1e-5 * max(||x_exact||, 1) + 1e-5 (float32 rounding of O(10) states is ~1e-6).
Measured worst cases are in the module docstrings of envs/cartpole.py and envs/spacecraft.py.
"""
import importlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, strategies as st
from scipy.integrate import solve_ivp

import envs
from envs import cartpole, spacecraft, turtlebot

REL = 1e-4


def _unicycle_rhs(t, s, u):
    return [u[0] * np.cos(s[2]), u[0] * np.sin(s[2]), u[1]]


def _cartpole_rhs(t, s, u, g=9.8, m_c=1.0, m_p=0.1, l=0.5):
    x, xd, th, thd = s
    m = m_c + m_p
    thdd = (g * np.sin(th) - np.cos(th) * (u[0] + m_p * l * thd**2 * np.sin(th)) / m) / (
        l * (4.0 / 3.0 - m_p * np.cos(th) ** 2 / m))
    xdd = (u[0] + m_p * l * (thd**2 * np.sin(th) - thdd * np.cos(th))) / m
    return [xd, xdd, thd, thdd]


def _spacecraft_rhs(t, w, u, J=(200.0, 200.0, 100.0)):
    j1, j2, j3 = J
    return [((j2 - j3) * w[1] * w[2] + u[0]) / j1, ((j3 - j1) * w[2] * w[0] + u[1]) / j2,
            ((j1 - j2) * w[0] * w[1] + u[2]) / j3]


CASES = {
    # name: (rhs, state sampler low/high, dt)
    "turtlebot": (_unicycle_rhs, ([0, 0, -2 * np.pi], [30, 20, 2 * np.pi]), 0.1),
    "cartpole": (_cartpole_rhs, ([-6, -10, -2 * np.pi, -15], [6, 10, 2 * np.pi, 15]), 0.02),
    "spacecraft": (_spacecraft_rhs, ([-5, -5, -5], [5, 5, 5]), 0.1),
}


def _samples(name, n, seed=0):
    rng = np.random.default_rng(seed)
    lo, hi = CASES[name][1]
    xs = rng.uniform(lo, hi, (n, len(lo)))
    acts = rng.uniform(-1, 1, (n, envs.dynamics(name).action_size))
    acts[:4] = np.sign(acts[:4])  # corners of the action box: the extreme inputs
    return xs, acts


def _exact(name, x, u):
    rhs, _, dt = CASES[name]
    return solve_ivp(rhs, (0.0, dt), x, args=(u,), rtol=1e-10, atol=1e-12, method="DOP853").y[:, -1]


@pytest.mark.parametrize("name", list(CASES))
def test_step_matches_solve_ivp_float64(name):
    env = envs.dynamics(name)
    xs, acts = _samples(name, 24)
    with jax.enable_x64(True):
        us = np.asarray(env.input_set.to_physical(acts), np.float64)
        flow = jax.jit(jax.vmap(env.flow))
        got = np.asarray(flow(jnp.asarray(xs, jnp.float64), jnp.asarray(us, jnp.float64)))
        assert got.dtype == np.float64
    for x, u, g in zip(xs, us, got):
        ex = _exact(name, x, u)
        assert np.linalg.norm(g - ex) <= REL * max(np.linalg.norm(ex), 1.0), (name, x, u, g, ex)


@pytest.mark.parametrize("name", list(CASES))
def test_step_matches_solve_ivp_float32(name):
    env = envs.dynamics(name)
    xs, acts = _samples(name, 24, seed=1)
    us = np.asarray(env.input_set.to_physical(acts), np.float64)
    got = np.asarray(jax.jit(jax.vmap(env.flow))(jnp.asarray(xs, jnp.float32), jnp.asarray(us, jnp.float32)))
    assert got.dtype == np.float32
    for x, u, g in zip(xs, us, got):
        ex = _exact(name, x.astype(np.float32).astype(np.float64), u.astype(np.float32))
        assert np.linalg.norm(g - ex) <= 1e-5 * max(np.linalg.norm(ex), 1.0) + 1e-5, (name, g, ex)


def test_unicycle_omega_zero_is_exact_and_gradients_finite():
    x = jnp.array([1.0, 2.0, 0.3])
    for om in [0.0, 1e-9, -1e-6, 1e-3, 1e-2 + 1e-7]:
        u = jnp.array([4.0, om])
        got = np.asarray(turtlebot.unicycle_flow(x, u, 0.1), np.float64)
        ex = _exact("turtlebot", np.asarray(x, np.float64), np.asarray(u, np.float64))
        assert np.allclose(got, ex, atol=1e-6), (om, got, ex)
    grad = jax.grad(lambda u: jnp.sum(turtlebot.unicycle_flow(x, u, 0.1)))(jnp.array([4.0, 0.0]))
    assert np.all(np.isfinite(grad))


# -- action maps ---------------------------------------------------------------------------

_action = st.floats(-3.0, 3.0, allow_nan=False, width=32)


@given(st.lists(_action, min_size=2, max_size=2))
def test_box_map_inside_turtlebot_box(a):
    env = envs.dynamics("turtlebot")
    u = np.asarray(env.input_set.to_physical(jnp.asarray(a, jnp.float32)))
    assert np.all(np.abs(u) <= np.array([15.0, 15.0]) + 1e-5)


@given(st.lists(_action, min_size=3, max_size=3))
def test_ball_map_inside_ball(a):
    env = envs.dynamics("spacecraft")
    u = np.asarray(env.input_set.to_physical(jnp.asarray(a, jnp.float32)))
    assert np.linalg.norm(u) <= 700.0 * (1 + 1e-6)
    assert np.all(np.isfinite(u))


def test_ball_map_reaches_boundary_and_center():
    ball = envs.dynamics("spacecraft").input_set
    rng = np.random.default_rng(0)
    a = rng.uniform(-1, 1, (1000, 3))
    a[np.arange(1000), rng.integers(0, 3, 1000)] = rng.choice([-1.0, 1.0], 1000)  # on the cube's surface
    n = np.linalg.norm(np.asarray(ball.to_physical(a)), axis=-1)
    assert np.allclose(n, 700.0, rtol=1e-5)
    # onto: every direction and radius is hit (u/|u| follows a/|a|, |u| = 700 ||a||_inf)
    u0 = np.asarray(ball.to_physical(np.zeros(3)))
    assert np.all(u0 == 0)
    g = jax.grad(lambda a: jnp.sum(ball.to_physical(a)))(jnp.zeros(3))
    assert np.all(np.isfinite(g))
    target = np.array([300.0, -200.0, 100.0])
    # preimage: direction of target, inf-norm |target| / 700
    a_star = (target / np.linalg.norm(target)) * (np.linalg.norm(target) / 700.0) / np.abs(target / np.linalg.norm(target)).max()
    assert np.allclose(np.asarray(ball.to_physical(a_star)), target, rtol=1e-5)


def test_box_map_cartpole_extremes():
    box = envs.dynamics("cartpole").input_set
    assert np.allclose(np.asarray(box.to_physical(np.array([[-1.0], [1.0], [0.0], [7.0]]))).ravel(),
                       [-20, 20, 0, 20])


@pytest.mark.parametrize("name", ["cartpole", "spacecraft"])
def test_rk4_on_components_equals_rk4_on_the_stacked_state(name):
    from envs.base import rk4, rk4_components
    mod = importlib.import_module(f"envs.{name}")
    cfg = envs.config(name)
    p = dict(g=cfg.g, m_c=cfg.m_c, m_p=cfg.m_p, l=cfg.l) if name == "cartpole" else dict(J=tuple(cfg.J))
    env = envs.dynamics(name)
    x = 2.0 * jax.random.normal(jax.random.PRNGKey(0), (256, env.n_state))
    u = env.input_set.to_physical(jax.random.uniform(jax.random.PRNGKey(1), (256, env.action_size),
                                                     minval=-1.0, maxval=1.0))
    stacked = rk4(lambda s, a: mod.derivative(s, a, **p), x, u, cfg.dt, 2)
    parts = rk4_components(lambda s, a: mod.derivative_components(s, a, **p), x, u, cfg.dt, 2)
    np.testing.assert_allclose(np.asarray(parts), np.asarray(stacked), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(env.flow(x, u)), np.asarray(
        rk4(lambda s, a: mod.derivative(s, a, **p), x, u, cfg.dt, 1)), rtol=1e-5, atol=1e-5)
