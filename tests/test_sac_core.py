"""SAC core on a tiny tube-tracking task: it learns, the buffer inserts in place, truncation
bootstraps, checkpoints round-trip, the time feature is dropped for the ablation."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs.aids import ActionRepeat
from stt_rl.config import SACConfig
from stt_rl.evaluator import rollout
from stt_rl.sac import buffer as rb
from stt_rl.sac import make_train, squashed_sample
from stt_rl.sac.toy import BandTracking

CFG = SACConfig(num_envs=16, batch_size=64, updates_per_step=2, hidden_sizes=(32, 32),
                buffer_size=20_000, learning_starts=640, learning_rate=3e-3)


@pytest.fixture(scope="module")
def env():
    return BandTracking()


@pytest.fixture(scope="module")
def trained(env):
    tr = make_train(CFG, env, chunk_iterations=80)
    state = tr.init(jax.random.PRNGKey(0))
    history = []
    for _ in range(8):
        state, m = tr.train_chunk(state)
        history.append(jax.device_get(m))
    return tr, state, history


def band_satisfaction(env, tr, params, n=200):
    steps = env.steps
    out = rollout(env, tr.policy, params, jax.random.split(jax.random.PRNGKey(7), n), steps)
    x = np.asarray(out["states"][..., 0])
    t = np.arange(steps + 1) * env.dt
    lo, hi = env.band(t)
    inside = (x >= np.asarray(lo)) & (x <= np.asarray(hi))
    return float(np.mean(np.all(inside, axis=1))), np.asarray(out["inputs"])


def test_learns_to_stay_in_the_band(env, trained):
    tr, state, history = trained
    sat, inputs = band_satisfaction(env, tr, tr.seed_params(state))
    assert sat == 1.0, f"satisfaction {sat}"
    assert np.max(np.abs(inputs)) <= env.u_max + 1e-6
    # learning happened: alpha tuned down, returns improved
    assert history[-1]["alpha"][0] < history[1]["alpha"][0]
    assert history[-1]["episode_return"][0] > history[0]["episode_return"][0]


def test_counters(trained):
    tr, state, _ = trained
    assert int(state.step[0]) == 8 * 80
    warm = CFG.learning_starts // CFG.num_envs
    assert int(state.updates[0]) == (8 * 80 - warm + 1) * CFG.updates_per_step
    assert int(state.buffer.filled[0]) == 8 * 80


def test_insert_is_in_place_under_donation():
    buf = rb.init(1000, 8, 5)
    fn = jax.jit(rb.insert, donate_argnums=0)
    hlo = fn.lower(buf, jnp.ones((8, 5))).compile().as_text()
    assert "dynamic-update-slice" in hlo or "dynamic_update_slice" in hlo
    # the output aliases the donated input: no O(capacity) copy
    assert "input_output_alias" in hlo or "may-alias" in hlo or "must-alias" in hlo
    ptr = buf.data.unsafe_buffer_pointer()
    out = fn(buf, jnp.ones((8, 5)))
    assert out.data.unsafe_buffer_pointer() == ptr
    assert int(out.position) == 1 and float(out.data[0].sum()) == 40.0


def test_ring_wraps():
    buf = rb.init(3, 2, 1)
    for i in range(5):
        buf = rb.insert(buf, jnp.full((2, 1), float(i)))
    assert int(buf.position) == 2 and int(buf.filled) == 3
    np.testing.assert_array_equal(np.asarray(buf.data[:, 0, 0]), [3.0, 4.0, 2.0])


def test_sampling_uniform_and_stratified():
    row, col = rb.sample_coords(jax.random.PRNGKey(0), jnp.int32(10), 64, 16, shape=(500,))
    row, col = np.asarray(row), np.asarray(col)
    assert row.min() == 0 and row.max() == 9
    # sample j draws from env slice j: with 16 envs and 64 samples, 4 samples per env
    np.testing.assert_array_equal(col // 1, np.broadcast_to(np.arange(64) // 4, col.shape))
    row, col = rb.sample_coords(jax.random.PRNGKey(1), jnp.int32(5), 4, 16, shape=(1000,))
    counts = np.bincount(np.asarray(col).ravel(), minlength=16)
    assert counts.min() > 0.7 * counts.mean()
    for j in range(4):
        assert set(np.unique(np.asarray(col)[:, j])) == set(range(4 * j, 4 * j + 4))


def test_squashed_logprob_matches_change_of_variables():
    mean, log_std = jnp.array([[0.3, -1.0]]), jnp.array([[-0.5, 0.2]])
    eps = jnp.array([[0.7, -0.4]])
    a, logp = squashed_sample(mean, log_std, eps)
    pre = mean + jnp.exp(log_std) * eps
    ref = jax.scipy.stats.norm.logpdf(pre, mean, jnp.exp(log_std)) - jnp.log(1 - jnp.tanh(pre) ** 2)
    np.testing.assert_allclose(logp, ref.sum(-1), rtol=1e-5)
    np.testing.assert_allclose(a, jnp.tanh(pre))


def test_truncation_is_not_terminal(env, trained):
    tr, state, _ = trained
    layout = rb.Layout(env.observation_size, env.action_size)
    data = np.asarray(state.buffer.data[0])[: int(state.buffer.filled[0])]
    obs, act, rew, disc, nobs = layout.unpack(data)
    # the last transition of the episode reached the horizon: discount stays 1 (bootstrap), and
    # the stored next observation is the true one at t = t_f, not the reset state
    assert np.all(disc == 1.0)
    np.testing.assert_allclose(nobs[env.steps - 1, :, 1], 1.0)
    np.testing.assert_allclose(obs[env.steps - 1, :, 1], (env.steps - 1) / env.steps, rtol=1e-6)
    # the env was reset afterwards: 8 * 80 steps are 16 whole episodes
    np.testing.assert_allclose(np.asarray(state.env_state.obs[0][:, 1]), 0.0)
    np.testing.assert_allclose(obs[env.steps, :, 1], 0.0)


def test_time_unaware_drops_the_time_input(env):
    import dataclasses
    tr = make_train(dataclasses.replace(CFG, time_aware=False), env, chunk_iterations=2)
    state = tr.init(jax.random.PRNGKey(0))
    k = state.actor_params["params"]["MLP_0"]["Dense_0"]["kernel"]
    assert k.shape[-2] == env.observation_size - 1
    obs = jnp.array([[0.1, 0.0], [0.1, 0.9]])
    a = tr.policy(tr.seed_params(state), obs)
    np.testing.assert_allclose(a[0], a[1])


def test_checkpoint_round_trip(env, trained, tmp_path):
    from stt_rl.checkpoint import Checkpointer

    tr, state, _ = trained
    before = jax.device_get(state)
    mgr = Checkpointer(tmp_path / "ck", keep=2)
    mgr.save(3, state, {"eval_satisfaction": 0.5, "eval_robustness_mean": 0.1, "chunk": 3})
    mgr.save(4, state, {"eval_satisfaction": 1.0, "eval_robustness_mean": -0.1, "chunk": 4})
    mgr.save(5, state, {"eval_satisfaction": 0.9, "eval_robustness_mean": 0.3, "chunk": 5})
    mgr.save(6, state, {"eval_satisfaction": 0.2, "eval_robustness_mean": 0.3, "chunk": 6})
    assert sorted(mgr.steps()) == [4, 5, 6]  # last 2 + the best
    assert mgr.best_step() == 4 and mgr.latest_step() == 6
    restored, step = mgr.restore(tr, which="last")
    assert step == 6 and mgr.meta(6)["chunk"] == 6
    jax.tree.map(lambda a, b: np.testing.assert_array_equal(np.asarray(a), np.asarray(b)),
                 before, jax.device_get(restored))
    # a restored state trains on exactly as the original would
    s1, m1 = tr.train_chunk(restored)
    mgr.close()
    s2, m2 = tr.train_chunk(jax.device_put(before, tr.state_shardings))
    np.testing.assert_array_equal(np.asarray(m1["critic_loss"]), np.asarray(m2["critic_loss"]))


def test_num_seeds_vmaps(env):
    import dataclasses
    tr = make_train(dataclasses.replace(CFG, num_seeds=2, learning_starts=64), env, chunk_iterations=8)
    state = tr.init(jax.random.PRNGKey(0))
    state, m = tr.train_chunk(state)
    assert m["critic_loss"].shape == (2,)
    assert not np.allclose(np.asarray(m["critic_loss"][0]), np.asarray(m["critic_loss"][1]))
    assert state.buffer.data.shape[0] == 2


def test_soft_target_bootstraps_unless_terminal(trained):
    from stt_rl.sac import losses

    tr, state, _ = trained
    ap = tr.seed_params(state)
    cp = jax.tree.map(lambda x: x[0], state.target_critic_params)
    nobs = jnp.array([[0.3, 1.0], [0.3, 1.0]])  # t = t_f: a truncated step
    eps = jnp.zeros((2, 1))
    y = losses.soft_target(tr.actor, tr.critic, ap, cp, nobs, jnp.array([0.5, 0.5]),
                           jnp.array([1.0, 0.0]), eps, 0.1, 0.99)
    assert float(y[1]) == pytest.approx(0.5)          # terminal: no bootstrap
    mean, log_std = tr.actor.apply(ap, nobs)
    a, logp = squashed_sample(mean, log_std, eps)
    v = jnp.min(tr.critic.apply(cp, nobs, a), axis=0) - 0.1 * logp
    assert float(y[0]) == pytest.approx(0.5 + 0.99 * float(v[0]), rel=1e-5)


def test_action_repeat_holds_actions_and_counts_env_steps(env):
    tr = make_train(CFG, ActionRepeat(env, 3), chunk_iterations=5)  # the trainer reads env.action_repeat
    assert tr.action_repeat == 3 and tr.env_steps_per_chunk == 3 * tr.transitions_per_chunk
    state = tr.init(jax.random.PRNGKey(0))
    state, _ = tr.train_chunk(state)
    # each transition spans 3 env steps: the clock of every env moved by 15 steps
    np.testing.assert_allclose(np.asarray(state.env_state.obs[0][:, 1]), 15 * env.dt / env.horizon, rtol=1e-5)
    out = rollout(env, tr.policy, tr.seed_params(state), jax.random.split(jax.random.PRNGKey(1), 4),
                  10, action_repeat=3)
    a = np.asarray(out["actions"])  # [episodes, steps, m]
    held = a[:, [0, 0, 0, 3, 3, 3, 6, 6, 6, 9]]
    np.testing.assert_array_equal(a, held)
    assert not np.allclose(a[:, 0], a[:, 3])  # the policy did act again at step 3
    assert make_train(CFG, env, chunk_iterations=2).action_repeat == 1


def _one_update(trained, seed: int):
    """(learner, params of seed 0 of the trained state, a random batch of 32, eps_pi, eps_next)
    for one sac_update by hand."""
    import optax

    from stt_rl.sac import Batch, Learner, SACParams

    tr, state, _ = trained
    first = lambda t: jax.tree.map(lambda x: x[0], t)  # noqa: E731
    p = SACParams(first(state.actor_params), first(state.critic_params), first(state.target_critic_params),
                  state.log_alpha[0], first(state.actor_opt), first(state.critic_opt), first(state.alpha_opt))
    k = jax.random.split(jax.random.PRNGKey(seed), 5)
    B = 32
    batch = Batch(jax.random.normal(k[0], (B, 2)), jnp.tanh(jax.random.normal(k[1], (B, 1))),
                  jax.random.normal(k[2], (B,)), jnp.ones((B,)), jax.random.normal(k[3], (B, 2)))
    eps_pi, eps_next = jax.random.normal(k[4], (2, B, 1))
    learner = Learner(tr.actor, tr.critic, optax.adam(CFG.learning_rate), optax.adam(CFG.learning_rate),
                      optax.adam(CFG.learning_rate), 0.97, CFG.tau, -1.0)
    return learner, p, batch, eps_pi, eps_next


def test_sac_update_matches_the_losses_by_hand(env, trained):
    """One sac_update: the critic, actor and temperature losses it reports are those of
    stt_rl.sac.losses on the same batch, and the targets move by tau towards the new critics."""
    from stt_rl.sac import losses, sac_update

    tr, _, _ = trained
    learner, p, batch, eps_pi, eps_next = _one_update(trained, 5)
    new, m = sac_update(learner, p, batch, eps_pi, eps_next)
    alpha = jnp.exp(p.log_alpha)
    y = losses.soft_target(tr.actor, tr.critic, p.actor, p.target_critic, batch.next_obs, batch.reward,
                           batch.discount, eps_next, alpha, 0.97)
    c_loss, q_mean = losses.critic_loss(tr.critic, p.critic, batch.obs, batch.action, y)
    a_loss, logp = losses.actor_loss(tr.actor, tr.critic, p.actor, new.critic, batch.obs, eps_pi, alpha)
    np.testing.assert_allclose(float(m["critic_loss"]), float(c_loss), rtol=1e-6)
    np.testing.assert_allclose(float(m["q_mean"]), float(q_mean), rtol=1e-6)
    np.testing.assert_allclose(float(m["actor_loss"]), float(a_loss), rtol=1e-5)
    np.testing.assert_allclose(float(m["entropy"]), -float(jnp.mean(logp)), rtol=1e-5)
    np.testing.assert_allclose(float(m["alpha_loss"]),
                               float(losses.alpha_loss(p.log_alpha, logp, -1.0)), rtol=1e-5, atol=1e-7)
    jax.tree.map(lambda t, t0, c: np.testing.assert_allclose(np.asarray(t), np.asarray(t0 + CFG.tau * (c - t0)),
                                                             rtol=1e-6, atol=1e-7),
                 new.target_critic, p.target_critic, new.critic)


def test_actor_reg_adds_the_pull_towards_the_zero_action(env, trained):
    """losses.actor_loss(reg): the loss without it plus reg |Q| E[|tanh(mu)|^2] (numpy, |Q| the
    batch's mean of min_i Q_i); sac_update with Learner.actor_reg reports that loss, and the pull's
    gradient moves the mean towards zero (a critic that ignores the action leaves only it)."""
    from stt_rl.sac import losses, sac_update

    tr, _, _ = trained
    learner, p, batch, eps_pi, eps_next = _one_update(trained, 7)
    alpha, reg = jnp.exp(p.log_alpha), 0.3
    base, _ = losses.actor_loss(tr.actor, tr.critic, p.actor, p.critic, batch.obs, eps_pi, alpha)
    got, _ = losses.actor_loss(tr.actor, tr.critic, p.actor, p.critic, batch.obs, eps_pi, alpha, reg)
    mean, log_std = tr.actor.apply(p.actor, batch.obs)
    a = np.tanh(np.asarray(mean) + np.exp(np.asarray(log_std)) * np.asarray(eps_pi))
    q = np.min(np.asarray(tr.critic.apply(p.critic, batch.obs, jnp.asarray(a))), axis=0)
    want = float(base) + reg * np.mean(np.abs(q)) * np.mean(np.sum(np.tanh(np.asarray(mean)) ** 2, axis=-1))
    np.testing.assert_allclose(float(got), want, rtol=1e-5)
    _, m = sac_update(learner._replace(actor_reg=reg), p, batch, eps_pi, eps_next)
    new = sac_update(learner._replace(actor_reg=reg), p, batch, eps_pi, eps_next)[0]
    a_loss, _ = losses.actor_loss(tr.actor, tr.critic, p.actor, new.critic, batch.obs, eps_pi, alpha, reg)
    np.testing.assert_allclose(float(m["actor_loss"]), float(a_loss), rtol=1e-5)

    flat = lambda params, obs, act: jnp.ones((2,) + act.shape[:-1])  # noqa: E731 -- Q = 1 whatever the action
    critic = type("Flat", (), {"apply": staticmethod(flat)})()
    grad = jax.grad(lambda ap: losses.actor_loss(tr.actor, critic, ap, None, batch.obs, eps_pi, 0.0, reg)[0])(p.actor)
    stepped = jax.tree.map(lambda w, g: w - 1e-2 * g, p.actor, grad)
    before = np.mean(np.tanh(np.asarray(tr.actor.apply(p.actor, batch.obs)[0])) ** 2)
    after = np.mean(np.tanh(np.asarray(tr.actor.apply(stepped, batch.obs)[0])) ** 2)
    assert before > 1e-4 and after < before


def test_a_critic_burn_in_keeps_the_actor_and_the_temperature(env, trained):
    """sac_update(train_actor=False) (sac.actor_starts) moves the critic exactly as a full update
    does and leaves the actor, its optimizer and the temperature as they were."""
    from stt_rl.sac import sac_update

    learner, p, batch, eps_pi, eps_next = _one_update(trained, 6)
    full, _ = sac_update(learner, p, batch, eps_pi, eps_next)
    held, _ = jax.jit(lambda f: sac_update(learner, p, batch, eps_pi, eps_next, train_actor=f))(jnp.asarray(False))
    same = lambda a, b: jax.tree.map(lambda u, v: np.testing.assert_array_equal(np.asarray(u), np.asarray(v)), a, b)  # noqa: E731
    same(held.actor, p.actor)
    same(held.actor_opt, p.actor_opt)
    same(held.log_alpha, p.log_alpha)
    jax.tree.map(lambda u, v: np.testing.assert_allclose(np.asarray(u), np.asarray(v), rtol=1e-5, atol=1e-6),
                 held.critic, full.critic)
    assert not np.allclose(np.asarray(jax.tree.leaves(full.actor)[0]), np.asarray(jax.tree.leaves(p.actor)[0]))


def test_actor_starts_and_a_zero_mean_head(env):
    """sac.actor_zero_init: the initial deterministic action is 0 everywhere; sac.actor_starts:
    the actor has not moved before that many transitions, and has after them."""
    import dataclasses

    cfg = dataclasses.replace(CFG, actor_zero_init=True, actor_starts=16 * 80)
    tr = make_train(cfg, env, chunk_iterations=40)
    state = tr.init(jax.random.PRNGKey(1))
    obs = jax.random.normal(jax.random.PRNGKey(2), (64, env.observation_size))
    a0 = np.asarray(tr.policy(tr.seed_params(state), obs))
    assert np.all(a0 == 0.0)
    # init_actor: init's own actor parameters (what the run judges at 0 env steps) from a smaller program
    jax.tree.map(np.testing.assert_array_equal, jax.device_get(tr.init_actor(jax.random.PRNGKey(1))),
                 jax.device_get(state.actor_params))
    state, _ = tr.train_chunk(state)  # 640 transitions: updates from 640, the actor from 1280
    assert int(state.updates[0]) > 0
    np.testing.assert_array_equal(np.asarray(tr.policy(tr.seed_params(state), obs)), a0)
    state, _ = tr.train_chunk(state)  # 1280: an evaluation here still judges the initial actor
    np.testing.assert_array_equal(np.asarray(tr.policy(tr.seed_params(state), obs)), a0)
    state, _ = tr.train_chunk(state)
    assert np.any(np.asarray(tr.policy(tr.seed_params(state), obs)) != 0.0)


def test_default_gamma_looks_three_seconds_ahead():
    from stt_rl.sac.trainer import default_gamma

    assert default_gamma(0.1) == pytest.approx(1 - 0.1 / 3)
    assert default_gamma(0.001) == 0.999 and default_gamma(1.0) == 0.9  # clipped to [0.9, 0.999]


def test_reward_normalize_sets_the_scale_once_from_the_warm_up(env):
    """sac.reward_normalize: at the first update the trainer fixes reward_scale = 1 / mean |r| of
    the transitions then in the buffer (the warm-up's), and keeps it; off, the scale stays 1."""
    import dataclasses

    tr = make_train(dataclasses.replace(CFG, reward_normalize=True), env, chunk_iterations=40)
    state = tr.init(jax.random.PRNGKey(3))
    assert float(state.reward_scale[0]) == 0.0  # not set before the first update
    state, m = tr.train_chunk(state)  # 40 x 16 = 640 transitions: the first update at the last
    layout = rb.Layout(env.observation_size, env.action_size)
    filled = int(state.buffer.filled[0])
    r = np.asarray(layout.unpack(state.buffer.data[0, :filled])[2])
    want = 1.0 / np.mean(np.abs(r))
    np.testing.assert_allclose(float(state.reward_scale[0]), want, rtol=1e-5)
    np.testing.assert_allclose(float(m["reward_scale"][0]), want, rtol=1e-5)
    state, _ = tr.train_chunk(state)  # more data, the same scale
    np.testing.assert_allclose(float(state.reward_scale[0]), want, rtol=1e-5)
    off = make_train(CFG, env, chunk_iterations=2).init(jax.random.PRNGKey(3))
    assert float(off.reward_scale[0]) == 1.0
