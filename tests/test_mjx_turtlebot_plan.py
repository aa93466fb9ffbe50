"""The MJX turtlebot through the planned path: its state (x, y, theta, v, omega), the driven
unicycle the planner plans on (envs.turtlebot.driven_unicycle_flow) against a plain reference
implementation and against MuJoCo itself, and the quick start's spec planned for it and flown by
the reference's tracker on the MJX robot.

The driven model's claims: each wheel's rim speed reaches its command within a step when the
change is below 80% of wheel_accel x dt, never changes by more than wheel_accel x dt, and the
commanded turn rate is capped at lateral_accel / |v|; MuJoCo's robot (servo torque, wheel
inertia, friction contacts) follows it within 0.3 m and 0.1 rad over 2 s of commands inside
those limits (measured 0.16 m and 0.044 rad)."""
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import envs
from envs.turtlebot import driven_inputs, driven_unicycle_flow
from stt_rl import plan, stl, tubes
from stt_rl.stl import spec_from_toml

ROOT = Path(__file__).resolve().parents[1]
TRACK, A, LAT, DT = 0.5, 14.0, 14.0, 0.1


def _soft_clip_ref(x, cap, knee=0.8):
    k = knee * cap
    if abs(x) <= k:
        return x
    return math.copysign(k + (cap - k) * math.tanh((abs(x) - k) / (cap - k)), x)


def _driven_ref(x, u):
    """The driven unicycle written out one float at a time (the docstring's equations)."""
    px, py, th, v, om = map(float, x)
    wc = _soft_clip_ref(float(u[1]), LAT / math.sqrt(v * v + 0.25))
    h = TRACK / 2
    sl = v - om * h + _soft_clip_ref(float(u[0]) - wc * h - (v - om * h), A * DT)
    sr = v + om * h + _soft_clip_ref(float(u[0]) + wc * h - (v + om * h), A * DT)
    v1, om1 = (sl + sr) / 2, (sr - sl) / TRACK
    vm, wm = (v + v1) / 2, (om + om1) / 2
    if abs(wm) < 1e-9:
        px, py = px + vm * DT * math.cos(th), py + vm * DT * math.sin(th)
    else:  # the exact arc
        px += vm / wm * (math.sin(th + wm * DT) - math.sin(th))
        py -= vm / wm * (math.cos(th + wm * DT) - math.cos(th))
    return np.array([px, py, th + wm * DT, v1, om1])


_flow = jax.jit(lambda x, u: driven_unicycle_flow(x, u, DT, track=TRACK, wheel_accel=A, lateral_accel=LAT))
speed = st.floats(-12, 12, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(st.floats(-3, 3), st.floats(-3, 3), st.floats(-math.pi, math.pi), speed, st.floats(-6, 6), speed,
       st.floats(-12, 12))
def test_driven_flow_matches_the_written_out_model(px, py, th, v, om, vc, wc):
    x, u = np.array([px, py, th, v, om], np.float32), np.array([vc, wc], np.float32)
    got = np.asarray(_flow(jnp.asarray(x), jnp.asarray(u)), np.float64)
    want = _driven_ref(x, u)
    assert np.all(np.abs(got - want) <= 2e-3 * (1 + np.abs(want))), (got, want)
    # No rim speed changes by more than the cap, and commands inside the knee are reached.
    rims = lambda s: np.array([s[3] - s[4] * TRACK / 2, s[3] + s[4] * TRACK / 2])  # noqa: E731
    assert np.all(np.abs(rims(got) - rims(x)) <= A * DT + 1e-3)


def test_commands_inside_the_knee_are_its_next_speeds():
    rng = np.random.default_rng(0)
    x = np.array([1.0, 2.0, 0.3, 2.0, 0.5], np.float32)
    states = [x]
    for _ in range(20):  # small changes: each rim speed moves by less than 0.8 A DT
        target = states[-1][3:5] + rng.uniform(-0.3, 0.3, 2).astype(np.float32) * [1.0, 0.5]
        states.append(np.asarray(_flow(jnp.asarray(states[-1]), jnp.asarray(target))))
    X = np.stack(states)
    U = driven_inputs(X, np.zeros((20, 2), np.float32))
    np.testing.assert_allclose(U, X[1:, 3:5])
    replay = [X[0]]
    for u in U:
        replay.append(np.asarray(_flow(jnp.asarray(replay[-1]), jnp.asarray(u))))
    np.testing.assert_allclose(np.stack(replay), X, atol=1e-4)


@pytest.fixture(scope="module")
def mjx_env():
    return envs.dynamics("turtlebot", "mjx", initial={"x": (2, 2), "y": (3, 3), "theta": (0.3, 0.3)})


def test_mjx_state_is_pose_and_speeds(mjx_env):
    env = mjx_env
    assert env.state_names == ("x", "y", "theta", "v", "omega")
    assert env.initial["v"] == (0.0, 0.0) and env.initial["omega"] == (0.0, 0.0)
    # Written with the wheels rolling, read back unchanged.
    x = jnp.asarray([1.0, -2.0, 0.7, 3.0, -1.5])
    qpos, qvel = env.state_map.write(jnp.asarray(env.mj_model.qpos0, jnp.float32),
                                     jnp.zeros(env.mj_model.nv, jnp.float32), x)
    np.testing.assert_allclose(np.asarray(env.state_map.read(qpos, qvel)), np.asarray(x), atol=1e-6)
    # The limits read from the MJCF: 2 x 25 N m over the wheels' and chassis' inertia, < mu g.
    assert 13.0 < env.wheel_accel < 1.5 * 9.81 and abs(env.lateral_accel - 1.5 * 9.81) < 1e-6


def test_mujoco_follows_the_driven_model_inside_its_limits(mjx_env):
    # MuJoCo's C engine on the same MJCF (the MJX pipeline's physics, without its compile):
    # commands that ramp the speed and turn inside the caps, 2 s.
    env = mjx_env
    m = env.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = m.qpos0
    d.qpos[0], d.qpos[1], d.qpos[3] = 2.0, 3.0, 0.3
    mujoco.mj_forward(m, d)
    x = np.array([2.0, 3.0, 0.3, 0.0, 0.0], np.float32)
    errs = []
    for k in range(20):
        u = np.array([min(0.9 * (k + 1), 6.0), 1.2 if k >= 8 else 0.0], np.float32)
        d.ctrl[:] = np.asarray(env._to_ctrl(jnp.asarray(u)))
        for _ in range(env.substeps):
            mujoco.mj_step(m, d)
        x = np.asarray(env.tracking_flow(jnp.asarray(x), jnp.asarray(u)))
        got = np.asarray(env.state_map.read(jnp.asarray(d.qpos), jnp.asarray(d.qvel)))
        errs.append([np.linalg.norm(got[:2] - x[:2]), abs(got[2] - x[2]), abs(got[3] - x[3]), abs(got[4] - x[4])])
    errs = np.max(errs, 0)
    # measured: 0.16 m, 0.044 rad, 0.012 m/s, 0.002 rad/s (the yaw lags as the turn starts)
    assert np.all(errs < [0.3, 0.1, 0.05, 0.05]), errs
    assert got[0] > 7.0 and got[2] > 1.0  # it did drive and turn


def test_quickstart_spec_planned_for_the_mjx_robot_and_flown_on_it():
    spec = spec_from_toml((ROOT / "experiments" / "quickstart.toml").read_text())
    env = envs.dynamics("turtlebot", "mjx", initial=dict(spec.initial), horizon=float(spec.horizon))
    tube = plan.plan_tube(spec, env, shape="ball")
    ref = tube.meta["reference"]
    assert ref["state_names"] == ["x", "y", "theta", "v", "omega"]
    X, U, K = (np.asarray(ref[k]) for k in ("states", "inputs", "gains"))
    assert K.shape == (U.shape[0], 2, 5)
    # Planned at a share of the accelerations: every rim speed change inside the tracking
    # model's knee, so the reference's commands are its next speeds.
    rims = np.stack([X[:, 3] - X[:, 4] * env.track / 2, X[:, 3] + X[:, 4] * env.track / 2], -1)
    assert np.abs(np.diff(rims, axis=0)).max() <= 0.8 * env.wheel_accel * env.dt + 1e-3
    np.testing.assert_allclose(U, X[1:, 3:5], atol=1e-5)
    assert tubes.verify(tube, spec) > 0
    # The tracker on the MJX robot from the initial box's centre and corners: the centre and
    # nearly every corner satisfy the spec, none far off (measured: 7 or 8 of 8 corners, the
    # worst -0.02; the policy trains the rest). The corners are the hardest starts: a 5 s spec
    # with 1.4 m and 45 degrees to make up around an obstacle.
    lo, hi = env._init_lo, env._init_hi
    corners = jnp.asarray([[a, b, c, 0, 0] for a in (lo[0], hi[0]) for b in (lo[1], hi[1]) for c in (lo[2], hi[2])]
                          + [list(0.5 * (lo + hi))], jnp.float32)
    Xj, Uj, Kj = (jnp.asarray(a, jnp.float32) for a in (X, U, K))

    def fly(x0):
        def body(d, k):
            u = env.input_set.saturate(Uj[k] - Kj[k] @ (env.physical_state(d) - Xj[k]))
            d = env.pipeline_step(d, u)
            return d, env.physical_state(d)

        _, xs = jax.lax.scan(body, env.init_pipeline(x0), jnp.arange(U.shape[0]))
        return jnp.concatenate([x0[None], xs], 0)

    xs = np.asarray(jax.jit(jax.vmap(fly))(corners))
    rho = np.asarray(stl.robustness(spec.formula, xs[..., :3], env.dt, variables=tuple(spec.variables)))
    assert rho[-1] > 0 and np.sum(rho[:-1] > 0) >= 7 and rho.min() > -0.1, rho
