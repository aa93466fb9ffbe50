"""sac.tube_features: the networks' input gains the normalized tube error and the centre's rate,
computed from [x, t] alone, against a direct reference."""
import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, strategies as st

import envs
from stt_rl.config import SACConfig
from stt_rl.sac.trainer import make_features, tube_table
from stt_rl.tubes.basis import Basis
from stt_rl.tubes.tube import Tube

ENV = envs.make("cartpole", auto_reset=False)
RNG = np.random.default_rng(4)
_C = RNG.normal(size=(6, 2)).astype(np.float32)
RECT = Tube.from_numpy("rect", ("x", "theta"), Basis("bernstein", 5, 1, ENV.horizon), (_C - 0.4, _C + 0.6))
CFG = SACConfig(obs_offset=(0.0, 0.0, 1.57, 0.0), obs_scale=(5.0, 5.0, 2.0, 8.0), tube_features=True)
FEAT = make_features(CFG, ENV.observation_size, RECT, ENV)


@given(k=st.integers(0, ENV.num_steps), x=st.lists(st.floats(-3, 3), min_size=4, max_size=4))
def test_rect_features_match_the_tube_at_the_observation_time(k, x):
    obs = np.asarray(x + [k * ENV.dt / ENV.horizon], np.float32)
    f = np.asarray(FEAT(jnp.asarray(obs)))
    assert f.shape == (5 + 2 + 2,)
    np.testing.assert_allclose(f[:4], (obs[:4] - np.asarray(CFG.obs_offset)) / np.asarray(CFG.obs_scale),
                               rtol=1e-5, atol=1e-6)
    assert f[4] == pytest.approx(obs[4])
    lo, hi = (np.asarray(v, np.float64) for v in RECT.at(jnp.asarray(k * ENV.dt, jnp.float32)))
    e = (obs[[0, 2]] - (lo + hi) / 2) / ((hi - lo) / 2)
    np.testing.assert_allclose(f[5:7], np.clip(e, -10, 10), rtol=1e-4, atol=1e-4)
    # the centre's rate against a central difference of the tube itself
    h = 1e-2
    t = np.clip(k * ENV.dt, h, ENV.horizon - h)
    a1, b1 = (np.asarray(v, np.float64) for v in RECT.at(jnp.asarray(t + h, jnp.float32)))
    a0, b0 = (np.asarray(v, np.float64) for v in RECT.at(jnp.asarray(t - h, jnp.float32)))
    rate = ((a1 + b1) - (a0 + b0)) / 4 / h
    np.testing.assert_allclose(f[7:9], rate / np.asarray(CFG.obs_scale)[[0, 2]], rtol=0.05, atol=0.05)


def test_ball_tube_table_and_errors():
    env = envs.make("turtlebot", auto_reset=False)
    c = RNG.normal(size=(4, 2)).astype(np.float32)
    ball = Tube.from_numpy("ball", ("x", "y"), Basis("bernstein", 3, 1, env.horizon),
                           (c, np.full(4, 1.5, np.float32)))
    centre, half, rate = tube_table(ball, env.dt, env.num_steps)
    assert centre.shape == half.shape == rate.shape == (env.num_steps + 1, 2)
    np.testing.assert_allclose(half, 1.5, rtol=1e-5)
    f = make_features(dataclasses.replace(CFG, obs_offset=(), obs_scale=()), env.observation_size, ball, env)
    obs = jnp.asarray([centre[10, 0] + 0.75, centre[10, 1], 0.3, 10 * env.dt / env.horizon], jnp.float32)
    np.testing.assert_allclose(np.asarray(f(obs))[4:6], [0.5, 0.0], atol=1e-4)
    with pytest.raises(ValueError, match="time_aware"):
        make_features(dataclasses.replace(CFG, time_aware=False), ENV.observation_size, RECT, ENV)
    with pytest.raises(ValueError, match="needs the tube"):
        make_features(CFG, ENV.observation_size)
    plain = make_features(dataclasses.replace(CFG, tube_features=False), ENV.observation_size)
    assert plain(jnp.zeros(5)).shape == (5,)


LOOK = dataclasses.replace(CFG, tube_lookahead=(0.1, 1.0))
FEAT_LOOK = make_features(LOOK, ENV.observation_size, RECT, ENV)


@given(k=st.integers(0, ENV.num_steps), x=st.lists(st.floats(-3, 3), min_size=4, max_size=4))
def test_lookahead_is_the_centres_move_ahead_over_the_half_width(k, x):
    obs = np.asarray(x + [k * ENV.dt / ENV.horizon], np.float32)
    f = np.asarray(FEAT_LOOK(jnp.asarray(obs)))
    assert f.shape == (5 + 2 + 2 + 2 * 2,)
    np.testing.assert_allclose(f[:9], np.asarray(FEAT(jnp.asarray(obs))), rtol=1e-6, atol=1e-6)
    lo, hi = (np.asarray(v, np.float64) for v in RECT.at(jnp.asarray(k * ENV.dt, jnp.float32)))
    for j, d in enumerate((0.1, 1.0)):
        ka = min(k + int(round(d / ENV.dt)), ENV.num_steps)  # clipped at the horizon
        la, ha = (np.asarray(v, np.float64) for v in RECT.at(jnp.asarray(ka * ENV.dt, jnp.float32)))
        want = ((la + ha) / 2 - (lo + hi) / 2) / ((hi - lo) / 2)
        np.testing.assert_allclose(f[9 + 2 * j: 11 + 2 * j], np.clip(want, -10, 10), rtol=1e-4, atol=1e-4)


def test_lookahead_errors():
    with pytest.raises(ValueError, match="needs sac.tube_features"):
        make_features(dataclasses.replace(LOOK, tube_features=False), ENV.observation_size, RECT, ENV)
    with pytest.raises(ValueError, match="> 0"):
        make_features(dataclasses.replace(LOOK, tube_lookahead=(0.0,)), ENV.observation_size, RECT, ENV)
