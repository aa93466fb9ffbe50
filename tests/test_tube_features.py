"""aids.tube_features: the observation gains the normalized tube error, the centre's rate and its
move ahead, computed from (x, step) alone (envs.aids.tube_features), against a direct reference
from tube.at; the wrapper and the task put them where the networks read them."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, strategies as st

import envs
from envs import aids as A
from stt_rl import config as C
from stt_rl import task as T
from stt_rl.sac import make_features
from stt_rl.tubes.basis import Basis
from stt_rl.tubes.tube import Tube

ENV = envs.make("cartpole", auto_reset=False)
RNG = np.random.default_rng(4)
_C = RNG.normal(size=(6, 2)).astype(np.float32)
RECT = Tube.from_numpy("rect", ("x", "theta"), Basis("bernstein", 5, 1, ENV.horizon), (_C - 0.4, _C + 0.6))
SCALE = np.asarray([5.0, 2.0], np.float32)  # obs_scale of x and theta
TABLE = A.feature_table(RECT, ENV.dt, ENV.num_steps, ENV.state_names, rate_scale=SCALE)
LOOK = A.feature_table(RECT, ENV.dt, ENV.num_steps, ENV.state_names, (0.1, 1.0), SCALE)


def _at(t):
    return (np.asarray(v, np.float64) for v in RECT.at(jnp.asarray(t, jnp.float32)))


@given(k=st.integers(0, ENV.num_steps), x=st.lists(st.floats(-3, 3), min_size=4, max_size=4))
def test_rect_features_match_the_tube_at_the_step_time(k, x):
    x = np.asarray(x, np.float32)
    f = np.asarray(A.tube_features(TABLE, jnp.asarray(x), jnp.int32(k)))
    assert f.shape == (TABLE.size,) == (2 + 2,)
    lo, hi = _at(k * ENV.dt)
    e = (x[[0, 2]] - (lo + hi) / 2) / ((hi - lo) / 2)
    np.testing.assert_allclose(f[:2], np.clip(e, -10, 10), rtol=1e-4, atol=1e-4)
    # the centre's rate against a central difference of the tube itself
    h = 1e-2
    t = np.clip(k * ENV.dt, h, ENV.horizon - h)
    (a1, b1), (a0, b0) = _at(t + h), _at(t - h)
    rate = ((a1 + b1) - (a0 + b0)) / 4 / h
    np.testing.assert_allclose(f[2:4], rate / SCALE, rtol=0.05, atol=0.05)


@given(k=st.integers(0, ENV.num_steps), x=st.lists(st.floats(-3, 3), min_size=4, max_size=4))
def test_lookahead_is_the_centres_move_ahead_over_the_half_width(k, x):
    x = np.asarray(x, np.float32)
    f = np.asarray(A.tube_features(LOOK, jnp.asarray(x), jnp.int32(k)))
    assert f.shape == (4 + 2 * 2,)
    np.testing.assert_array_equal(f[:4], np.asarray(A.tube_features(TABLE, jnp.asarray(x), jnp.int32(k))))
    lo, hi = _at(k * ENV.dt)
    for j, d in enumerate((0.1, 1.0)):
        ka = min(k + int(round(d / ENV.dt)), ENV.num_steps)  # clipped at the horizon
        la, ha = _at(ka * ENV.dt)
        want = ((la + ha) / 2 - (lo + hi) / 2) / ((hi - lo) / 2)
        np.testing.assert_allclose(f[4 + 2 * j: 6 + 2 * j], np.clip(want, -10, 10), rtol=1e-4, atol=1e-4)


def test_features_of_time_equal_those_of_the_step():
    """An exported policy has (x, t): feature_step(t) gives the step the env used."""
    k = np.arange(ENV.num_steps + 1)
    t = k.astype(np.float32) * np.float32(ENV.dt)
    np.testing.assert_array_equal(np.asarray(A.feature_step(TABLE, jnp.asarray(t))), k)
    x = jnp.asarray(RNG.normal(size=(k.size, 4)), jnp.float32)
    features = jax.jit(lambda x, t: A.tube_features(LOOK, x, A.feature_step(LOOK, t)))
    np.testing.assert_array_equal(np.asarray(features(x, jnp.asarray(t))),
                                  np.asarray(A.tube_features(LOOK, x, jnp.asarray(k, jnp.int32))))


def test_ball_table_and_errors():
    env = envs.make("turtlebot", auto_reset=False)
    c = RNG.normal(size=(4, 2)).astype(np.float32)
    ball = Tube.from_numpy("ball", ("x", "y"), Basis("bernstein", 3, 1, env.horizon),
                           (c, np.full(4, 1.5, np.float32)))
    centre, half, rate = A.tube_table(ball, env.dt, env.num_steps)
    assert centre.shape == half.shape == rate.shape == (env.num_steps + 1, 2)
    np.testing.assert_allclose(half, 1.5, rtol=1e-5)
    table = A.feature_table(ball, env.dt, env.num_steps, env.state_names)
    x = jnp.asarray([centre[10, 0] + 0.75, centre[10, 1], 0.3], jnp.float32)
    np.testing.assert_allclose(np.asarray(A.tube_features(table, x, jnp.int32(10)))[:2], [0.5, 0.0], atol=1e-4)
    with pytest.raises(ValueError, match="> 0"):
        A.feature_table(ball, env.dt, env.num_steps, env.state_names, (0.0,))
    with pytest.raises(ValueError, match="not in the state"):
        A.feature_table(ball, env.dt, env.num_steps, ("a", "b"))


def test_wrapper_appends_the_features_after_the_time():
    env = A.TubeFeatures(ENV, RECT, (0.1, 1.0), SCALE)
    assert env.observation_size == ENV.observation_size + LOOK.size
    s = jax.jit(env.reset)(jax.random.PRNGKey(0))
    s = jax.jit(env.step)(s, jnp.array([0.3]))
    base = jax.jit(ENV.step)(jax.jit(ENV.reset)(jax.random.PRNGKey(0)), jnp.array([0.3]))
    np.testing.assert_array_equal(np.asarray(s.obs[:5]), np.asarray(base.obs))  # [x, t / t_f] first
    want = A.tube_features(LOOK, base.obs[:4], base.info["step"])
    np.testing.assert_array_equal(np.asarray(s.obs[5:]), np.asarray(want))


def test_task_composes_features_the_networks_read():
    cfg = T.load_config("experiments/paper/cartpole.toml")
    task = T.build_task(cfg)
    assert isinstance(task.env, A.TubeFeatures)  # the policy reads them in evaluation too
    n = len(task.env.state_names)
    s = task.env.reset(jax.random.PRNGKey(1))
    f = make_features(cfg.sac, n)(s.obs)
    off, scale = np.asarray(cfg.sac.obs_offset), np.asarray(cfg.sac.obs_scale)
    np.testing.assert_allclose(np.asarray(f[:n]), (np.asarray(s.obs[:n]) - off) / scale, rtol=1e-6)
    np.testing.assert_array_equal(np.asarray(f[n:]), np.asarray(s.obs[n:]))  # t, then the features
    idx = list(task.env.table.index)
    np.testing.assert_allclose(task.env.table.rate * scale[idx],
                               A.tube_table(task.tube, task.env.dt, task.env.num_steps)[2], rtol=1e-6)
    for bad, msg in ((["aids.tube_features=false", "aids.tube_lookahead=[0.1]"], "needs aids.tube_features"),
                     (["sac.time_aware=false"], "needs sac.time_aware"),
                     (["aids.tube_lookahead=[0.0]"], "> 0")):
        with pytest.raises(C.ConfigError, match=msg):
            T.load_config("experiments/paper/cartpole.toml", bad)
