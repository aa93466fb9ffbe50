"""TubeStarts (reference state initialization along the tube): where the starts land, their clock,
the share of them, and that training-only starts leave the evaluation env alone."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs import wrappers as W
from stt_rl import config as C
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


def _cartpole_starts(**kw):
    """(base env, tube, start steps k, start observations) of B cart-pole resets with tube starts."""
    base = envs.make("cartpole", auto_reset=False)
    tube = _rect_tube(base.horizon)
    s = _resets(envs.make("cartpole", tube=tube, auto_reset=False, **kw))
    return base, tube, np.asarray(s.info["step"]), np.asarray(s.obs)


@pytest.mark.parametrize("shrink", [0.5, 1.0])
def test_rect_starts_lie_in_the_shrunk_tube_at_their_time(shrink):
    base, tube, k, obs = _cartpole_starts(tube_starts=0.6, tube_starts_shrink=shrink)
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
    env = envs.make("turtlebot", tube=tube, tube_starts=1.0, tube_starts_shrink=0.5, auto_reset=False)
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
    env = envs.make("spacecraft", tube=_spacecraft_tube(), tube_starts=1.0, auto_reset=False)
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


def test_probability_zero_is_the_plain_reset_and_bad_settings_fail():
    tube = _rect_tube(envs.make("cartpole").horizon)
    plain = envs.make("cartpole", tube=tube, auto_reset=False)
    assert not _has(plain, W.TubeStarts)
    with pytest.raises(ValueError, match="needs a tube"):
        envs.make("cartpole", tube_starts=0.5)
    with pytest.raises(ValueError, match="probability"):
        envs.make("cartpole", tube=tube, tube_starts=1.5)
    with pytest.raises(ValueError, match="shrink"):
        envs.make("cartpole", tube=tube, tube_starts=0.5, tube_starts_shrink=2.0)


def _has(env, cls):
    while env is not None:
        if isinstance(env, cls):
            return True
        env = getattr(env, "env", None)
    return False


def test_train_task_uses_tube_starts_and_evaluation_does_not(tmp_path):
    from stt_rl.train import build_task

    cfg = C.load("experiments/quickstart.toml", ["sac.tube_starts=0.5", f"run.out_dir={tmp_path}"])
    task = build_task(cfg, str(tmp_path))
    assert _has(task.train_env, W.TubeStarts) and not _has(task.env, W.TubeStarts)
    # same state pytree: the trainer's checkpoints restore into either
    a = jax.eval_shape(task.env.reset, jax.random.PRNGKey(0))
    b = jax.eval_shape(task.train_env.reset, jax.random.PRNGKey(0))
    assert jax.tree.structure(a) == jax.tree.structure(b)
    with pytest.raises(C.ConfigError, match="tube_starts"):
        build_task(C.load("experiments/quickstart.toml", ["sac.tube_starts=0.5", "reward.kind=sparse"]),
                   str(tmp_path / "sparse"))


def test_rates_start_at_the_tube_centres_rate():
    base, tube, k, obs = _cartpole_starts(tube_starts=1.0, tube_starts_rates=True)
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


def test_rates_need_rate_variables_and_tube_starts(tmp_path):
    base = envs.make("turtlebot", auto_reset=False)
    with pytest.raises(ValueError, match="no rate variable"):
        envs.make("turtlebot", tube=_ball_tube(base.horizon), tube_starts=1.0, tube_starts_rates=True)
    from stt_rl.train import build_task
    with pytest.raises(C.ConfigError, match="tube_starts_rates"):
        build_task(C.load("experiments/quickstart.toml", ["sac.tube_starts_rates=true", f"run.out_dir={tmp_path}"]),
                   str(tmp_path))


def test_window_draws_the_start_times_inside_it():
    base, tube, k, obs = _cartpole_starts(tube_starts=1.0, tube_starts_window=(0.5, 2.0))
    t0 = k * base.dt
    assert t0.min() >= 0.5 - 1e-6 and t0.max() <= 2.0 + 1e-6
    # uniform over the window's 76 steps: both ends are drawn
    assert t0.min() < 0.55 and t0.max() > 1.95
    for bad in ((2.0, 1.0), (-1.0, 1.0), (1.0,), (0.0, 0.001)):
        with pytest.raises(ValueError, match="tube_starts_window"):
            envs.make("cartpole", tube=tube, tube_starts=1.0, tube_starts_window=bad)


def test_train_episode_length_limits_training_episodes_only(tmp_path):
    from stt_rl.train import build_task
    cfg = C.load("experiments/quickstart.toml", ["sac.train_episode_length=1.5", f"run.out_dir={tmp_path}"])
    task = build_task(cfg, str(tmp_path))
    assert task.train_env.max_steps == round(1.5 / task.env.dt)
    assert not hasattr(task.env, "max_steps")  # evaluation: the full horizon
    with pytest.raises(C.ConfigError, match="train_episode_length"):
        build_task(C.load("experiments/quickstart.toml", ["sac.train_episode_length=-1.0",
                                                          f"run.out_dir={tmp_path}"]), str(tmp_path))
    with pytest.raises(C.ConfigError, match="history-free"):
        build_task(C.load("experiments/quickstart.toml", ["sac.train_episode_length=1.0", "reward.kind=sparse",
                                                          f"run.out_dir={tmp_path}"]), str(tmp_path))
