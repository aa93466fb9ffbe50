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
    # 20 steps of each, then 60 of reversing straight: how long the chatter takes to die out
    # depends on the CPU's float rounding (about 15 steps on one machine, 35 on an AMD EPYC).
    acts = jnp.asarray(np.repeat(np.array([[1, 0], [1, 1], [1, -1], [-1, 1], [-1, 0]], np.float32),
                                 [20, 20, 20, 20, 60], 0))
    s = env.reset(jax.random.PRNGKey(0))

    def body(s, a):
        s = env.step(s, a)
        return s, (s.obs, s.pipeline_state.qpos[2])

    _, (x, z) = jax.jit(lambda s: jax.lax.scan(body, s, acts))(s)
    x, z = np.asarray(x), np.asarray(z)
    assert np.all(np.isfinite(x)) and np.abs(z).max() < 0.5
    assert np.abs(z[:20]).max() < 0.01 and np.abs(z[-10:]).max() < 0.01
    speed = np.linalg.norm(x[19, :2] - x[18, :2]) / env.dt  # after 2 s of full speed ahead
    assert abs(speed - 15.0) < 0.5, speed
    assert abs(x[19, 2]) < 0.05  # straight: no yaw


# -- any MJCF model through envs.mjx.from_mjcf ---------------------------------------------------

ARM = """
<mujoco model="arm">
  <option timestep="0.005" gravity="0 0 -9.81">
    <flag contact="disable"/>  <!-- no collision pipeline to compile: the test is about the mapping -->
  </option>
  <worldbody>
    <body name="upper" pos="0 0 1">
      <joint name="shoulder" type="hinge" axis="0 1 0" damping="0.1"/>
      <geom type="capsule" fromto="0 0 0 0.5 0 0" size="0.04" mass="1"/>
      <body name="lower" pos="0.5 0 0">
        <joint name="elbow" type="hinge" axis="0 1 0" damping="0.1"/>
        <geom type="capsule" fromto="0 0 0 0.4 0 0" size="0.03" mass="0.5"/>
      </body>
    </body>
    <body name="puck" pos="2 0 0.1">
      <freejoint name="puck"/>
      <geom type="sphere" size="0.1" mass="0.2"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="tau_elbow" joint="elbow" ctrlrange="-2 2"/>
    <motor name="tau_shoulder" joint="shoulder" ctrlrange="-5 4"/>
    <motor name="free_motor" joint="elbow"/>
  </actuator>
</mujoco>
"""
ARM_INITIAL = {"shoulder": (-0.1, 0.1), "elbow": (0.2, 0.2), "shoulder_dot": (0, 0), "elbow_dot": (0, 0)}


@pytest.fixture(scope="module")
def arm_xml(tmp_path_factory):
    path = tmp_path_factory.mktemp("mjcf") / "arm.xml"
    path.write_text(ARM)
    return path


def test_from_mjcf_two_link_arm(arm_xml):
    from envs.mjx import from_mjcf

    env = from_mjcf(arm_xml, state=["shoulder", "elbow"], inputs=["tau_shoulder", "tau_elbow"],
                    dt=0.02, substeps=2, horizon=1.0, initial=ARM_INITIAL)
    assert env.state_names == ("shoulder", "elbow", "shoulder_dot", "elbow_dot")
    assert env.name == "arm" and env.backend == "mjx" and env.num_steps == 50
    assert env.input_set.low == (-5.0, -2.0) and env.input_set.high == (4.0, 2.0)  # ctrlrange, input order
    assert env.mj_model.opt.timestep == pytest.approx(0.01)

    @jax.jit  # one compilation: reset, 5 steps at full torque (u = (4, -2) N m), a state written back
    def run(key):
        s0 = env.reset(key)
        s = jax.lax.scan(lambda s, _: (env.step(s, jnp.array([1.0, -1.0])), None), s0, None, length=5)[0]
        s2 = env.replace_physical_state(s, jnp.array([0.3, -0.3, 1.0, 2.0]))
        return s0, s, env.physical_state(s2.pipeline_state)

    s0, s, back = run(jax.random.PRNGKey(1))
    x0, x = np.asarray(s0.obs), np.asarray(s.obs)
    assert -0.1 <= x0[0] <= 0.1 and x0[1] == pytest.approx(0.2) and np.all(x0[2:] == 0)
    np.testing.assert_allclose(np.asarray(s0.pipeline_state.qpos[:2]), x0[:2], atol=1e-7)
    assert np.all(np.isfinite(x)) and not np.allclose(x, x0)
    np.testing.assert_allclose(np.asarray(s.info["u"]), [4.0, -2.0])
    ctrl = np.asarray(s.pipeline_state.ctrl)
    np.testing.assert_allclose(ctrl, [-2.0, 4.0, 0.0])  # into the named actuators' slots, 0 elsewhere
    np.testing.assert_allclose(x, np.concatenate([s.pipeline_state.qpos[:2], s.pipeline_state.qvel[:2]]))
    # the state written back (a disturbance, a tube start) lands in qpos/qvel
    np.testing.assert_allclose(np.asarray(back), [0.3, -0.3, 1.0, 2.0], atol=1e-6)


def test_from_mjcf_explicit_state_and_errors(arm_xml):
    from envs.mjx import from_mjcf

    kw = dict(dt=0.02, horizon=0.1)
    env = from_mjcf(arm_xml, state={"q": "elbow", "w": "elbow.vel", "spin": "puck.vel[5]"},
                    inputs=["tau_elbow"], initial={"q": (0, 0), "w": (1, 1), "spin": (3, 3)}, **kw)
    assert env.state_names == ("q", "w", "spin") and env.input_set.high == (2.0,)
    s = jax.jit(env.reset)(jax.random.PRNGKey(0))  # compiled: op by op, MJX's forward is slower
    assert float(s.pipeline_state.qvel[-1]) == pytest.approx(3.0)  # the puck's free-joint wz
    assert float(s.pipeline_state.qpos[5]) == pytest.approx(1.0)  # its quaternion: qpos0, not zeros
    with pytest.raises(ValueError, match="no joint 'wrist'; its joints: shoulder, elbow, puck"):
        from_mjcf(arm_xml, state=["wrist"], initial={}, **kw)
    with pytest.raises(ValueError, match="'puck' is a free joint with 7 pos coordinates; name one"):
        from_mjcf(arm_xml, state=["puck"], initial={}, **kw)
    with pytest.raises(ValueError, match="has 6 vel coordinates"):
        from_mjcf(arm_xml, state={"a": "puck.vel[6]"}, initial={}, **kw)
    with pytest.raises(ValueError, match="actuators \\['free_motor'\\] have no ctrlrange"):
        from_mjcf(arm_xml, state=["elbow"], initial={}, **kw)
    with pytest.raises(ValueError, match="no actuator \\['nope'\\]"):
        from_mjcf(arm_xml, state=["elbow"], inputs=["nope"], initial={}, **kw)
    with pytest.raises(FileNotFoundError, match="MJCF file not found"):
        from_mjcf(arm_xml.parent / "none.xml", state=["elbow"], initial={}, **kw)


def test_an_mjcf_system_registers_for_the_mjx_backend(arm_xml):
    import dataclasses

    from envs import registry
    from envs.config import EnvConfig
    from envs.mjx import from_mjcf

    @dataclasses.dataclass(frozen=True)
    class ArmConfig(EnvConfig):
        dt: float = 0.02
        horizon: float = 0.2
        initial: dict = dataclasses.field(default_factory=lambda: dict(ARM_INITIAL))

    saved = dict(registry._REGISTRY)
    try:
        envs.register("arm", config=ArmConfig, mjx=lambda cfg: from_mjcf(
            arm_xml, state=["shoulder", "elbow"], inputs=["tau_shoulder", "tau_elbow"], dt=cfg.dt,
            horizon=cfg.horizon, initial=cfg.initial))
        env = envs.dynamics("arm", "mjx", horizon=0.4)  # stepping it: test_from_mjcf_two_link_arm
        assert env.backend == "mjx" and env.num_steps == 20 and env.state_names[-1] == "elbow_dot"
        assert envs.registration("arm").backends == ("mjx",)
    finally:
        registry._REGISTRY.clear()
        registry._REGISTRY.update(saved)
