"""TubeStarts (reference state initialization along the tube, envs.aids): where the starts land,
their clock, the share of them, and that training-only starts leave the evaluation env alone."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs import aids as A
from stt_rl import config as C
from stt_rl import task as T
from stt_rl.tubes.basis import Basis
from stt_rl.tubes.tube import Tube

B = 2048


def _rect_tube(horizon):
    rng = np.random.default_rng(1)
    c = rng.normal(size=(5, 2)).astype(np.float32)
    return Tube.from_numpy("rect", ("x", "theta"), Basis("bernstein", 4, 1, horizon), (c - 0.5, c + 0.7))


def _ball_tube(horizon):
    rng = np.random.default_rng(2)
    c = rng.normal(size=(5, 2)).astype(np.float32) + 5.0
    return Tube.from_numpy("ball", ("x", "y"), Basis("bernstein", 4, 1, horizon),
                           (c, np.abs(rng.normal(size=5)).astype(np.float32) + 0.5))


def _resets(env, seed=0):
    return jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(seed), B))


def _with_starts(name, tube, **kw):
    """The standard stack of `name` with TubeStarts(tube, **kw) on the bare dynamics, below the
    tube reward, as stt_rl.task composes it."""
    cfg = envs.config(name, tube=tube, auto_reset=False)
    return envs.wrap(A.TubeStarts(envs.dynamics(name, _config=cfg), tube, **kw), cfg)


def _cartpole_starts(**kw):
    """(base env, tube, start steps k, start observations) of B cart-pole resets with tube starts."""
    base = envs.make("cartpole", auto_reset=False)
    tube = _rect_tube(base.horizon)
    s = _resets(_with_starts("cartpole", tube, **kw))
    return base, tube, np.asarray(s.info["step"]), np.asarray(s.obs)


@pytest.mark.parametrize("shrink", [0.5, 1.0])
def test_rect_starts_lie_in_the_shrunk_tube_at_their_time(shrink):
    base, tube, k, obs = _cartpole_starts(prob=0.6, shrink=shrink)
    moved = k > 0
    # the share of tube starts is the probability (binomial, 2048 draws: 5 sigma is about 0.055)
    assert abs(moved.mean() - 0.6) < 0.06
    assert k.min() >= 0 and k.max() <= base.num_steps - 1
    # the time feature tells the agent where in the episode it starts
    np.testing.assert_allclose(obs[:, -1], k * base.dt / base.horizon, rtol=1e-5, atol=1e-6)
    lo, hi = (np.asarray(v) for v in tube.at(jnp.asarray(k[moved] * np.float32(base.dt))))
    c, h = (lo + hi) / 2, (hi - lo) / 2
    x = obs[moved][:, [0, 2]]  # x, theta
    assert np.all(np.abs(x - c) <= shrink * h + 1e-4)
    # uniform in the box: the draws fill it (not all at the centre)
    assert np.abs((x - c) / (shrink * h)).max() > 0.95
    # the other variables come from the initial set; the t = 0 starts are the usual ones
    init = base.initial
    for i, name in ((1, "x_dot"), (3, "theta_dot")):
        assert np.all((obs[:, i] >= init[name][0] - 1e-6) & (obs[:, i] <= init[name][1] + 1e-6))
    for i, name in enumerate(("x", "x_dot", "theta", "theta_dot")):
        v = obs[~moved][:, i]
        assert np.all((v >= init[name][0] - 1e-6) & (v <= init[name][1] + 1e-6))


def test_ball_starts_lie_in_the_shrunk_ball():
    base = envs.make("turtlebot", auto_reset=False)
    tube = _ball_tube(base.horizon)
    env = _with_starts("turtlebot", tube, prob=1.0, shrink=0.5)
    s = _resets(env)
    k = np.asarray(s.info["step"])
    assert k.min() >= 1
    c, r = (np.asarray(v) for v in tube.at(jnp.asarray(k * np.float32(base.dt))))
    d = np.linalg.norm(np.asarray(s.obs)[:, :2] - c, axis=-1)
    assert np.all(d <= 0.5 * r.reshape(-1) + 1e-4)
    # uniform in the disc: about a quarter of the draws inside half the radius
    assert 0.2 < np.mean(d <= 0.25 * r.reshape(-1)) < 0.3
    # the tube reward at the start's own time is positive (inside), and stepping keeps the clock
    s1 = jax.jit(jax.vmap(env.step))(s, jnp.zeros((B, 2)))
    np.testing.assert_array_equal(np.asarray(s1.info["step"]), k + 1)


def test_episodes_from_tube_starts_end_at_the_horizon():
    env = _with_starts("spacecraft", _spacecraft_tube(), prob=1.0)
    s = _resets(env)
    k = np.asarray(s.info["step"])
    step = jax.jit(jax.vmap(env.step))
    a = jnp.zeros((B, 3))
    n = env.num_steps
    for i in range(n):
        s = step(s, a)
        done = np.asarray(s.done) > 0
        # an episode that starts at step k ends after n - k steps, truncated (not a failure)
        np.testing.assert_array_equal(done, k + i + 1 >= n)
        if done.all():
            break
    assert np.all(np.asarray(s.info["truncation"]) == 1.0)


def _spacecraft_tube():
    h = envs.make("spacecraft").horizon
    rng = np.random.default_rng(3)
    c = rng.normal(size=(4, 3)).astype(np.float32)
    return Tube.from_numpy("rect", ("w1", "w2", "w3"), Basis("bernstein", 3, 1, h), (c - 0.3, c + 0.3))


def test_bad_settings_fail():
    tube = _rect_tube(envs.make("cartpole").horizon)
    plain = envs.make("cartpole", tube=tube, auto_reset=False)
    assert not _has(plain, A.TubeStarts)  # envs.make has no training aids
    with pytest.raises(ValueError, match="probability"):
        _with_starts("cartpole", tube, prob=1.5)
    with pytest.raises(ValueError, match="shrink"):
        _with_starts("cartpole", tube, prob=0.5, shrink=2.0)


def _has(env, cls):
    while env is not None:
        if isinstance(env, cls):
            return True
        env = getattr(env, "env", None)
    return False


def test_train_task_uses_tube_starts_and_evaluation_does_not():
    cfg = T.load_config("tests/data/quickstart_fixed.toml", ["aids.tube_starts=0.5"])
    task = T.build_task(cfg)
    assert _has(task.train_env, A.TubeStarts) and not _has(task.env, A.TubeStarts)
    # same state pytree: the trainer's checkpoints restore into either
    a = jax.eval_shape(task.env.reset, jax.random.PRNGKey(0))
    b = jax.eval_shape(task.train_env.reset, jax.random.PRNGKey(0))
    assert jax.tree.structure(a) == jax.tree.structure(b)
    with pytest.raises(C.ConfigError, match="aids.tube_starts needs a history-free reward"):
        T.load_config("tests/data/quickstart_fixed.toml", ["aids.tube_starts=0.5", "reward.kind=sparse"])


def test_rates_start_at_the_tube_centres_rate():
    base, tube, k, obs = _cartpole_starts(prob=1.0, rates=True)
    # reference: the centre's rate by central differences of tube.at on the step grid
    dt = np.float32(base.dt)
    t = np.arange(base.num_steps + 1, dtype=np.float32) * dt
    lo, hi = (np.asarray(v, np.float64) for v in tube.at(jnp.asarray(t)))
    rate = np.gradient((lo + hi) / 2, float(dt), axis=0)
    np.testing.assert_allclose(obs[:, 1], rate[k, 0], rtol=1e-4, atol=1e-4)  # x_dot <- c_x'
    np.testing.assert_allclose(obs[:, 3], rate[k, 1], rtol=1e-4, atol=1e-4)  # theta_dot <- c_theta'
    # positions still inside the shrunk tube at t0
    c, h = ((lo + hi) / 2)[k], ((hi - lo) / 2)[k]
    assert np.all(np.abs(obs[:, [0, 2]] - c) <= 0.5 * h + 1e-4)


def test_rates_need_rate_variables_and_tube_starts():
    base = envs.make("turtlebot", auto_reset=False)
    with pytest.raises(ValueError, match="no rate variable"):
        _with_starts("turtlebot", _ball_tube(base.horizon), prob=1.0, rates=True)
    with pytest.raises(C.ConfigError, match="aids.tube_starts_rates needs aids.tube_starts > 0"):
        T.load_config("tests/data/quickstart_fixed.toml", ["aids.tube_starts_rates=true"])
    # the turtlebot has no v_dot: an error of the config, found when the run is built
    with pytest.raises(C.ConfigError, match="aids.tube_starts: tube_starts_rates"):
        T.build_task(T.load_config("tests/data/quickstart_fixed.toml", ["aids.tube_starts=0.5",
                                                                    "aids.tube_starts_rates=true"]))


def test_window_draws_the_start_times_inside_it():
    base, tube, k, obs = _cartpole_starts(prob=1.0, window=(0.5, 2.0))
    t0 = k * base.dt
    assert t0.min() >= 0.5 - 1e-6 and t0.max() <= 2.0 + 1e-6
    # uniform over the window's 76 steps: both ends are drawn
    assert t0.min() < 0.55 and t0.max() > 1.95
    for bad in ((2.0, 1.0), (-1.0, 1.0), (1.0,), (0.0, 0.001)):
        with pytest.raises(ValueError, match="tube_starts_window"):
            _with_starts("cartpole", tube, prob=1.0, window=bad)


def test_episode_length_limits_training_episodes_only():
    cfg = T.load_config("tests/data/quickstart_fixed.toml", ["aids.episode_length=1.5"])
    task = T.build_task(cfg)
    assert task.train_env.max_steps == round(1.5 / task.env.dt)
    assert not hasattr(task.env, "max_steps")  # evaluation: the full horizon
    with pytest.raises(C.ConfigError, match="aids.episode_length"):
        T.load_config("tests/data/quickstart_fixed.toml", ["aids.episode_length=-1.0"])
    with pytest.raises(C.ConfigError, match="history-free"):
        T.load_config("tests/data/quickstart_fixed.toml", ["aids.episode_length=1.0", "reward.kind=sparse"])
