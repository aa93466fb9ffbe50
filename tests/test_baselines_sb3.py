"""The Stable-Baselines3 head-to-head's pieces: the gymnasium wrapper of our env and the JAX copy
of SB3's actor that our evaluator judges. Skipped without torch / stable-baselines3 / gymnasium."""
from __future__ import annotations

import os
import sys

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")
pytest.importorskip("gymnasium")

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


@pytest.fixture(scope="module")
def task():
    from stt_rl import task as task_mod
    from stt_rl.sac import make_features

    cfg = task_mod.load_config(os.path.join(ROOT, "tests", "data", "quickstart_fixed.toml"))
    t = task_mod.build_task(cfg)
    return cfg, t, make_features(cfg.sac, len(t.env.state_names))


def test_gym_wrapper_is_a_gymnasium_env(task):
    from gymnasium.utils.env_checker import check_env

    from benchmarks.sb3_head_to_head import make_gym_env

    cfg, t, features = task
    env = make_gym_env(t.env, features, seed=0)()
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=3)
    assert obs.shape == env.observation_space.shape
    assert obs[-1] == 0.0  # t / t_f
    n = 0
    while True:
        obs, r, term, trunc, _ = env.step(env.action_space.sample())
        n += 1
        assert np.isfinite(r)
        if term or trunc:
            break
    assert trunc and not term and n == t.env.num_steps  # the horizon ends the episode


def test_jax_actor_matches_sb3(task):
    import jax.numpy as jnp
    from stable_baselines3 import SAC

    from benchmarks.sb3_head_to_head import jax_policy_from_sb3, make_gym_env

    cfg, t, features = task
    env = make_gym_env(t.env, features, seed=0)()
    model = SAC("MlpPolicy", env, policy_kwargs=dict(net_arch=[32, 32]), device="cpu", seed=0)
    policy, params = jax_policy_from_sb3(model, lambda o: o)
    obs = np.stack([env.observation_space.sample() for _ in range(16)]).astype(np.float32)
    ours = np.asarray(policy(params(), jnp.asarray(obs)))
    theirs, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(ours, theirs, atol=1e-5)
