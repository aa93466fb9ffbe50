"""The reward table (stt_rl.reward.REWARDS): the tube reward, the funnel and sparse baselines, the
scale and floor, and where the task puts the reward in the env stack."""
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs import wrappers as W
from stt_rl import config as C
from stt_rl import reward, stl
from stt_rl.task import build_task, load_config

QS = load_config("tests/data/quickstart_fixed.toml")


def _task(kind, tmp_path):
    cfg = C.apply_overrides(QS, [f"reward.kind={kind}"])
    return cfg, build_task(cfg)


def _episode(env, key, steps):
    s = env.reset(key)
    rewards, xs = [], [s.obs[:3]]
    step = jax.jit(env.step)
    for k in range(steps):
        s = step(s, jnp.array([0.5, 0.1 * (k % 3 - 1)]))
        rewards.append(float(s.reward))
        xs.append(s.obs[:3])
    return np.asarray(rewards), jnp.stack(xs), s


def test_sparse_reward_is_the_spec_robustness_at_the_end(tmp_path):
    cfg, task = _task("sparse", tmp_path)
    T = task.env.num_steps
    r, xs, s = _episode(task.env, jax.random.PRNGKey(0), T)
    assert np.all(r[:-1] == 0.0)
    rob = stl.robustness(task.spec.formula, xs, task.env.dt, variables=task.spec.variables)
    np.testing.assert_allclose(r[-1], float(rob), rtol=1e-5, atol=1e-6)
    assert float(s.info["truncation"]) == 1.0


def test_funnel_reward(tmp_path):
    cfg, task = _task("funnel", tmp_path)
    r, xs, _ = _episode(task.env, jax.random.PRNGKey(1), 10)
    rc = cfg.reward
    t = np.arange(1, 11) * task.env.dt
    rho = np.asarray([float(reward.instant_robustness(task.spec.formula, xs[k + 1], t[k],
                                                      task.spec.variables)) for k in range(10)])
    ref = np.minimum(rho, max(rc.funnel_gamma0, rc.funnel_gamma_inf)) - np.asarray(
        reward.gamma_lower(t, rc.funnel_gamma0, rc.funnel_gamma_inf, rc.funnel_rate))
    np.testing.assert_allclose(r, ref, rtol=1e-5, atol=1e-5)


def test_instant_robustness_gates_windows():
    x = stl.var("x")
    phi = stl.G(0, 1, x >= 1.0) & stl.F(2, 3, x <= 0.0)
    f = lambda v, t: float(reward.instant_robustness(phi, jnp.array([v]), t, ("x",)))
    assert f(3.0, 0.5) == pytest.approx(2.0)      # only G[0,1] active
    assert f(3.0, 2.5) == pytest.approx(-3.0)     # only F[2,3] active
    assert f(3.0, 1.5) >= 1e5                      # nothing active


def _layers(env):
    out = []
    while env is not None:
        out.append(type(env).__name__)
        env = getattr(env, "env", None)
    return out


@pytest.mark.parametrize("kind, cls", [("tube", "TubeReward"), ("funnel", "FunnelReward"),
                                       ("sparse", "SparseRobustness")])
def test_the_table_puts_each_reward_under_the_time_feature(kind, cls, tmp_path):
    assert set(reward.REWARDS) == set(reward.KINDS) == {"tube", "funnel", "sparse"}
    cfg = C.apply_overrides(QS, [f"reward.kind={kind}", "reward.scale=0.5"])
    layers = _layers(build_task(cfg).env)
    # the reward and its scale sit on the physical env, under the time feature and the NaN guard
    assert layers.index("NonFiniteGuard") < layers.index("TimeAugmentation") < layers.index("Scaled") \
        < layers.index(cls) < layers.index("AnalyticEnv")


def test_tube_reward_gains_and_unknown_kind():
    task = build_task(QS)
    bare = envs.dynamics("turtlebot")
    env = reward.wrap(bare, dataclasses.replace(QS.reward, gains=(2.0,)), spec=task.spec, tube=task.tube)
    assert isinstance(env, W.TubeReward) and float(env._gains) == 2.0
    with pytest.raises(ValueError, match="reward.kind"):
        reward.wrap(bare, dataclasses.replace(QS.reward, kind="dense"), spec=task.spec, tube=task.tube)
    with pytest.raises(C.ConfigError, match="reward.kind = 'dense'"):
        load_config("tests/data/quickstart_fixed.toml", ["reward.kind=dense"])


def test_reward_floor_bounds_the_scaled_tube_reward(tmp_path):
    base = C.apply_overrides(QS, ["reward.scale=0.5"])
    floored = C.apply_overrides(QS, ["reward.scale=0.5", "reward.floor=-2.0"])
    r0, _, _ = _episode(build_task(base).env, jax.random.PRNGKey(2), 40)
    r1, _, _ = _episode(build_task(floored).env, jax.random.PRNGKey(2), 40)
    assert np.any(r0 < -2.0) and np.any(r0 > -2.0)  # the floor binds on some steps, not all
    np.testing.assert_allclose(r1, np.maximum(r0, -2.0), rtol=1e-6)
