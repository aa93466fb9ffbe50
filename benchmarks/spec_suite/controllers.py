"""Hand-made controllers that show a suite spec is feasible: each follows a timed reference under
the env's own dynamics (``envs.dynamics(name).flow``) and inside the input limits.

They are evidence for ``check_feasible.py``, not baselines: a reference is written by hand per spec
(waypoints in time), and the controller only has to track it.

- ``min_jerk``: rest-to-rest minimum-jerk segments through timed waypoints (position, velocity,
  acceleration), the usual smooth reference; a waypoint repeated is a hold.
- turtlebot: each step's arc is aimed at where the reference goes next (the unicycle's exact
  flow moves along the chord of an arc), inputs clipped to the box.
- spacecraft: computed torque on Euler's equations, u = J (w_ref' + k e) - (J w) x w, scaled back
  into the ball ||u|| <= u_max.
- cart-pole: an energy-pumping swing-up that may only finish on the theta = 0 side (the spec's
  upright, not 2 pi), caught by an LQR that then tracks a minimum-jerk cart move, with the pole
  leaning by atan(a_ref / g) and the force feedforward (m_c + m_p) a_ref.
"""
from __future__ import annotations

from typing import Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg

__all__ = ["min_jerk", "simulate", "unicycle_tracker", "spacecraft_tracker", "spacecraft_reference_torque",
           "cartpole_lqr_gain", "cartpole_controller", "Rollout"]


class Rollout(NamedTuple):
    states: jax.Array   # [N, T+1, n]
    inputs: jax.Array   # [N, T, m], physical units


def min_jerk(times: Sequence[float], points: jax.Array, t: jax.Array):
    """Reference (p, p', p'') at time ``t`` through waypoints ``points [K, d]`` reached at
    ``times [K]`` (increasing), at rest at each; before times[0] and after times[-1] it holds."""
    tk = jnp.asarray(times, jnp.float32)
    i = jnp.clip(jnp.searchsorted(tk, t, side="right") - 1, 0, len(times) - 2)
    t0, t1 = tk[i], tk[i + 1]
    h = t1 - t0
    tau = jnp.clip((t - t0) / h, 0.0, 1.0)
    inside = (t >= t0) & (t <= t1)
    s = tau ** 3 * (10 - 15 * tau + 6 * tau ** 2)
    ds = jnp.where(inside, 30 * tau ** 2 * (1 - tau) ** 2 / h, 0.0)
    dds = jnp.where(inside, 60 * tau * (1 - tau) * (1 - 2 * tau) / h ** 2, 0.0)
    p0, p1 = points[i], points[i + 1]
    return p0 + (p1 - p0) * s, (p1 - p0) * ds, (p1 - p0) * dds


def simulate(flow: Callable, policy: Callable, x0: jax.Array, steps: int, dt: float, carry0=0.0) -> Rollout:
    """Roll ``policy(x, t, carry, x0) -> (u, carry)`` through ``flow(x, u)`` from each row of
    ``x0 [N, n]`` for ``steps`` steps of ``dt``."""

    def one(x_init):
        def body(c, k):
            x, carry = c
            u, carry = policy(x, k * dt, carry, x_init)
            return (flow(x, u), carry), (x, u)

        (xT, _), (xs, us) = jax.lax.scan(body, (x_init, jnp.asarray(carry0, jnp.float32)),
                                         jnp.arange(steps, dtype=jnp.float32))
        return jnp.concatenate([xs, xT[None]], 0), us

    states, inputs = jax.jit(jax.vmap(one))(jnp.asarray(x0, jnp.float32))
    return Rollout(states, inputs)


# --------------------------------------------------------------------------- turtlebot


def unicycle_tracker(times, points, *, v_max: float, omega_max: float, dt: float, gain: float = 0.5):
    """Track the (x, y) waypoints ``points [K, 2]`` at ``times``; the first waypoint is replaced
    by the start position. Each step aims the chord of its arc (the exact unicycle flow moves
    along theta + omega dt / 2) at the displacement D = p_ref(t + dt) - p_ref(t) + gain (p_ref(t) - p),
    driving backwards when that needs less turning, and sizes v so the chord is |D| long."""
    pts = jnp.asarray(points, jnp.float32)

    def policy(x, t, carry, x0):
        wp = pts.at[0].set(x0[:2])
        p_now = min_jerk(times, wp, t)[0]
        p_next = min_jerk(times, wp, t + dt)[0]
        D = p_next - p_now + gain * (p_now - x[:2])
        length = jnp.linalg.norm(D)
        e = jnp.angle(jnp.exp(1j * (jnp.arctan2(D[1], D[0]) - x[2])))
        back = jnp.abs(e) > jnp.pi / 2
        e = jnp.where(back, jnp.angle(jnp.exp(1j * (e - jnp.pi))), e)
        om = jnp.clip(2.0 * e / dt, -omega_max, omega_max)
        miss = e - 0.5 * om * dt                  # chord direction left unmet by a saturated turn
        half = 0.5 * om * dt
        sinc = jnp.where(jnp.abs(half) < 1e-6, 1.0, jnp.sin(half) / jnp.where(jnp.abs(half) < 1e-6, 1.0, half))
        v = jnp.where(back, -1.0, 1.0) * length * jnp.maximum(jnp.cos(miss), 0.0) / (dt * sinc)
        return jnp.stack([jnp.clip(v, -v_max, v_max), om]), carry

    return policy


# --------------------------------------------------------------------------- spacecraft


def spacecraft_tracker(times, points, *, J: Sequence[float], u_max: float, gain: float = 4.0):
    """Computed torque along the rate waypoints ``points [K, 3]`` (the first replaced by w(0))."""
    pts = jnp.asarray(points, jnp.float32)
    Jv = jnp.asarray(J, jnp.float32)

    def policy(w, t, carry, w0):
        wp = pts.at[0].set(w0)
        w_ref, dw_ref, _ = min_jerk(times, wp, t)
        u = Jv * (dw_ref + gain * (w_ref - w)) - jnp.cross(Jv * w, w)
        n = jnp.linalg.norm(u)
        return u * jnp.minimum(1.0, u_max / jnp.maximum(n, 1e-9)), carry

    return policy


def spacecraft_reference_torque(times, points, J, t):
    """||J w' - (J w) x w|| along the reference itself (no feedback): the torque the plan needs."""
    Jv = jnp.asarray(J, jnp.float32)
    w, dw, _ = jax.vmap(lambda s: min_jerk(times, jnp.asarray(points, jnp.float32), s))(t)
    return jnp.linalg.norm(Jv * dw - jnp.cross(Jv * w, w), axis=-1)


# --------------------------------------------------------------------------- cart-pole


def cartpole_lqr_gain(flow: Callable, dt: float, q=(1.0, 1.0, 30.0, 1.0), r: float = 0.05) -> np.ndarray:
    """Discrete LQR gain K [4] of the flow linearized at the upright rest (u = -K s)."""
    z = jnp.zeros(4, jnp.float32)
    A = np.asarray(jax.jacfwd(lambda s: flow(s, jnp.zeros(1)))(z), np.float64)
    B = np.asarray(jax.jacfwd(lambda u: flow(z, u))(jnp.zeros(1)), np.float64)
    Q, R = np.diag(q), np.array([[r]])
    P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    return np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)[0]


def cartpole_controller(times, x_points, K, *, f_max: float, g: float, m_c: float, m_p: float,
                        l: float, pump_center: float = 0.0, pump_gain: float = 20.0,
                        track_gain: tuple = (4.0, 3.0), catch: float = 0.35, upright: bool = False):
    """Swing up (unless ``upright``), then track the cart waypoints ``x_points [K]`` at ``times``.

    carry = 1 once the LQR has caught the pole (latched). The swing-up pumps the pole's energy
    E = (2/3) m_p l^2 theta'^2 + m_p g l (cos theta - 1) towards 0 (upright) while it swings
    towards theta = 0, and only to -0.3 m_p g l while it swings towards 2 pi, so it cannot go over
    on the wrong side; a PD term holds the cart near ``pump_center``.
    """
    xp = jnp.asarray(x_points, jnp.float32)[:, None]
    Kv = jnp.asarray(K, jnp.float32)
    M = m_c + m_p

    def policy(s, t, caught, s0):
        x, xd, th, thd = s[0], s[1], s[2], s[3]
        xr, vr, ar = (v[0] for v in min_jerk(times, xp, t))
        # jerk of the reference, by a finite difference of its acceleration
        ar2 = min_jerk(times, xp, t + 1e-3)[2][0]
        jr = (ar2 - ar) / 1e-3
        th_ref = jnp.arctan(ar / g)
        thd_ref = jr / g
        err = jnp.stack([x - xr, xd - vr, th - th_ref, thd - thd_ref])
        f_lqr = M * ar - Kv @ err
        E = (2.0 / 3.0) * m_p * l * l * thd * thd + m_p * g * l * (jnp.cos(th) - 1.0)
        e_target = jnp.where(thd < 0, 0.0, -0.3 * m_p * g * l)
        dir_ = jnp.sign(thd * jnp.cos(th) + 1e-6)
        f_pump = -f_max * jnp.clip(pump_gain * (e_target - E), -1.0, 1.0) * dir_
        f_pump = f_pump - track_gain[0] * (x - pump_center) - track_gain[1] * xd
        now = jnp.where(upright, 1.0, jnp.maximum(caught, (jnp.abs(th) < catch).astype(jnp.float32)))
        f = jnp.where(now > 0, f_lqr, f_pump)
        return jnp.clip(f, -f_max, f_max)[None], now

    return policy
