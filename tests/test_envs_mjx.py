"""MJX backends against the analytic models on the same input sequences.

Tolerances: cart-pole and spacecraft are the same rigid-body ODEs and, by default, the same
classical RK4 step (MuJoCo's RK4 at dt vs ours), so they agree to float32 rounding: 1e-4 absolute
over 200 random-input steps (measured 1e-6 and 2.5e-5). With 4 MuJoCo sub-steps of dt/4 they
still agree to 1e-3 over 30 steps.
The wheeled robot moves through wheel-ground contact: from rest and at every input change its
wheels need time to spin the chassis up (|a| <= mu g = 15 m/s^2, servo lag), and the contact is
soft, so it is compared on a smooth input (v ramps to 2 m/s, omega to 0.5 rad/s) with a tolerance
of 0.15 m in position and 0.05 rad in heading after 3 s (measured in the docstring's run below).
"""
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import envs


@pytest.mark.parametrize("name", envs.NAMES)
def test_mjcf_loads_in_plain_mujoco(name):
    m = mujoco.MjModel.from_xml_path(str(envs.assets_dir() / f"{name}.xml"))
    d = mujoco.MjData(m)
    mujoco.mj_step(m, d)
    assert m.nu == {"turtlebot": 2, "cartpole": 1, "spacecraft": 3}[name]


def _compare(name, acts, **kw):
    ea = envs.dynamics(name, **kw)
    em = envs.dynamics(name, "mjx", **kw)
    key = jax.random.PRNGKey(0)
    sa, sm = ea.reset(key), em.reset(key)

    def roll(env, s):
        def body(s, a):
            s = env.step(s, a)
            return s, s.obs
        return jax.lax.scan(body, s, acts)[1]

    return np.asarray(jax.jit(lambda s: roll(ea, s))(sa)), np.asarray(jax.jit(lambda s: roll(em, s))(sm))


@pytest.mark.parametrize("name", ["cartpole", "spacecraft"])
def test_mjx_matches_analytic_rigid(name):
    rng = np.random.default_rng(0)
    m = envs.dynamics(name).action_size
    acts = jnp.asarray(rng.uniform(-1, 1, (200, m)).astype(np.float32))
    ta, tm = _compare(name, acts)
    assert np.max(np.abs(ta - tm)) < 1e-4, np.max(np.abs(ta - tm), axis=0)
    ta, tm = _compare(name, acts[:30], substeps=4)
    assert np.max(np.abs(ta - tm)) < 1e-3, np.max(np.abs(ta - tm), axis=0)


def test_mjx_turtlebot_tracks_unicycle():
    n = 30  # 3 s
    ramp = np.clip(np.arange(n) / 10.0, 0, 1)
    acts = jnp.asarray(np.stack([ramp * 2.0 / 15.0, ramp * 0.5 / 15.0], -1).astype(np.float32))
    ta, tm = _compare("turtlebot", acts, initial={"x": (2, 2), "y": (3, 3), "theta": (0.3, 0.3)})
    pos_err = np.linalg.norm(ta[:, :2] - tm[:, :2], axis=-1)
    assert pos_err.max() < 0.15, pos_err
    assert np.abs(ta[:, 2] - tm[:, 2]).max() < 0.05
    assert np.linalg.norm(ta[-1, :2] - ta[0, :2]) > 3.0  # it did move


def test_mjx_full_stack_vmap():
    env = envs.make("spacecraft", backend="mjx", num_envs=2, horizon=0.2)
    s = env.reset(jax.random.PRNGKey(0))
    step = jax.jit(env.step)
    for _ in range(3):
        s = step(s, jnp.ones((2, 3)))
    assert s.obs.shape == (2, 4) and np.all(np.isfinite(np.asarray(s.obs)))
    assert np.all(np.asarray(s.info["step"]) == 1)  # auto-reset after 2 steps


def test_mjx_turtlebot_stays_planar_and_finite_at_the_input_limits():
    # Full-speed commands: straight, spinning both ways, reversing. The chassis moves in the
    # plane (it used to pitch over and tumble on a free joint, then go non-finite), and the states
    # stay finite. Turning at 15 rad/s at 15 m/s asks for 225 m/s^2 of centripetal acceleration
    # against mu g = 14.7: the wheels skid, and their contacts chatter (the chassis hops by up to
    # about 0.4 m on its vertical slide at 5 ms steps); bounded, and flat again when driving straight.
    env = envs.dynamics("turtlebot", "mjx", initial={"x": (2, 2), "y": (3, 3), "theta": (0.0, 0.0)})
    acts = jnp.asarray(np.repeat(np.array([[1, 0], [1, 1], [1, -1], [-1, 1], [-1, 0]], np.float32), 20, 0))
    s = env.reset(jax.random.PRNGKey(0))

    def body(s, a):
        s = env.step(s, a)
        return s, (s.obs, s.pipeline_state.qpos[2])

    _, (x, z) = jax.jit(lambda s: jax.lax.scan(body, s, acts))(s)
    x, z = np.asarray(x), np.asarray(z)
    assert np.all(np.isfinite(x)) and np.abs(z).max() < 0.5
    assert np.abs(z[:20]).max() < 0.01 and np.abs(z[-5:]).max() < 0.01
    speed = np.linalg.norm(x[19, :2] - x[18, :2]) / env.dt  # after 2 s of full speed ahead
    assert abs(speed - 15.0) < 0.5, speed
    assert abs(x[19, 2]) < 0.05  # straight: no yaw
