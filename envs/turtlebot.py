"""Differential-drive robot as a unicycle: exact flow for (v, omega) held over a step."""
from __future__ import annotations

import jax.numpy as jnp

from envs.base import AnalyticEnv
from envs.config import TurtlebotConfig
from envs.inputs import BoxInput
from envs.registry import register

STATE_NAMES = ("x", "y", "theta")
MJX_STATE_NAMES = STATE_NAMES + ("v", "omega")  # the MJX robot: its speeds are state (envs.mjx.turtlebot)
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


def _soft_clip(x, cap, knee: float = 0.8):
    """x up to knee * cap in size, then bending smoothly (C1) onto cap."""
    k = knee * cap
    over = jnp.abs(x) - k
    bent = k + (cap - k) * jnp.tanh(jnp.maximum(over, 0.0) / (cap - k))
    return jnp.where(over > 0, jnp.sign(x) * bent, x)


def driven_unicycle_flow(x, u, dt: float, *, track: float, wheel_accel: float, lateral_accel: float):
    """One step of the unicycle driven through its wheels: the model the planner uses for the
    MJX robot (state (x, y, theta, v, omega), input the commanded (v, omega)).

    Each wheel's rim speed s = v -+ omega b / 2 moves to its command within the step, the
    change capped at ``wheel_accel`` x dt (smoothly, from 80% of it: below that it is the
    command exactly, so a reference whose changes stay there is flown by commanding its next
    speeds). The commanded turn rate is capped the same way at ``lateral_accel`` / |v|, the
    centripetal acceleration the wheels' friction holds without skidding. Position and
    heading follow the exact unicycle flow at the step's mean (v, omega)."""
    half = 0.5 * track
    step = wheel_accel * dt
    pose, v, om = x[..., :3], x[..., 3], x[..., 4]
    wc = _soft_clip(u[..., 1], lateral_accel / jnp.sqrt(v * v + 0.25))
    sl = v - om * half + _soft_clip(u[..., 0] - wc * half - (v - om * half), step)
    sr = v + om * half + _soft_clip(u[..., 0] + wc * half - (v + om * half), step)
    v1, om1 = 0.5 * (sl + sr), (sr - sl) / track
    pose = unicycle_flow(pose, jnp.stack([0.5 * (v + v1), 0.5 * (om + om1)], -1), dt)
    return jnp.concatenate([pose, jnp.stack([v1, om1], -1)], -1)


def driven_inputs(states, inputs):
    """The commands that fly a driven-unicycle trajectory whose speed changes are below the
    caps' knees: its next speeds (v, omega)_{k+1} [T, 2] (``inputs`` [T, 2], the planned ones,
    only for the shape)."""
    return states[1:, 3:5].reshape(inputs.shape)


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
