"""The wrapper stack: shapes, dtypes, jit+vmap at 1024, tube reward, episode length, auto-reset,
NaN handling, disturbance, attribute delegation, config errors."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs import aids as A
from envs import wrappers as W


class RectTube:
    """Stand-in rect tube: lower/upper linear in t (closed form)."""
    shape = "rect"

    def __init__(self, variables, lo0, hi0, slope):
        self.variables = tuple(variables)
        self.lo0, self.hi0, self.slope = (np.asarray(v, np.float32) for v in (lo0, hi0, slope))

    def at(self, t):
        t = jnp.asarray(t, jnp.float32)[..., None]
        return self.lo0 + self.slope * t, self.hi0 + self.slope * t


class BallTube:
    shape = "ball"

    def __init__(self, variables, c0, v, r0):
        self.variables = tuple(variables)
        self.c0, self.v, self.r0 = np.asarray(c0, np.float32), np.asarray(v, np.float32), float(r0)

    def at(self, t):
        t = jnp.asarray(t, jnp.float32)
        return self.c0 + self.v * t[..., None], self.r0 + 0.1 * t


@pytest.fixture(scope="module")
def cartpole_env():
    tube = RectTube(("x", "theta"), (-1.0, 2.0), (1.0, 4.0), (0.1, 0.0))
    return envs.make("cartpole", tube=tube, reward_gains=(2.0, 3.0)), tube


@pytest.mark.parametrize("name,n,m", [("turtlebot", 3, 2), ("cartpole", 4, 1), ("spacecraft", 3, 3)])
def test_shapes_dtypes_and_vmap_1024(name, n, m):
    env = envs.make(name)
    assert env.observation_size == n + 1 and env.action_size == m
    keys = jax.random.split(jax.random.PRNGKey(0), 1024)
    s = jax.jit(jax.vmap(env.reset))(keys)
    a = jax.random.uniform(jax.random.PRNGKey(1), (1024, m), minval=-1, maxval=1)
    s2 = jax.jit(jax.vmap(env.step))(s, a)
    assert s2.obs.shape == (1024, n + 1) and s2.obs.dtype == jnp.float32
    assert s2.reward.shape == (1024,) and s2.reward.dtype == jnp.float32
    assert s2.done.shape == (1024,) and s2.info["u"].shape == (1024, m)
    assert np.allclose(s2.obs[:, -1], env.dt / env.horizon)
    assert np.all(env.input_limit.contains(s2.info["u"]))
    # initial states inside the initial box, and different per key
    lo, hi = env.unwrapped._init_lo, env.unwrapped._init_hi
    assert np.all((s.obs[:, :n] >= lo) & (s.obs[:, :n] <= hi))
    assert len(np.unique(np.asarray(s.obs[:, 0]))) > 1000


def test_attributes_reach_through_every_wrapper(cartpole_env):
    env, _ = cartpole_env
    assert env.dt == 0.02 and env.horizon == 20.0 and env.num_steps == 1000
    assert env.state_names == ("x", "x_dot", "theta", "theta_dot")
    assert env.input_limit.describe() == {"kind": "box", "low": [-20.0], "high": [20.0]}
    assert envs.make("spacecraft").input_limit.describe()["radius"] == 700.0
    assert envs.make("cartpole", num_envs=4).state_names[0] == "x"


def _reward_rect(x, lo, hi, k):
    return np.sum(k * np.minimum(x - lo, hi - x))


@pytest.mark.parametrize("at", ["next", "current"])
@pytest.mark.parametrize("evaluate", ["table", "direct"])
def test_rect_tube_reward(at, evaluate):
    tube = RectTube(("theta", "x"), (2.0, -1.0), (4.0, 1.0), (0.0, 0.1))
    env = envs.make("cartpole", tube=tube, reward_gains={"x": 2.0, "theta": 3.0}, reward_at=at,
                    tube_evaluate=evaluate)
    s = env.reset(jax.random.PRNGKey(0))
    step = jax.jit(env.step)
    for _ in range(3):
        prev = s
        s = step(s, jnp.array([0.5]))
        scored, k = (s, s.info["step"]) if at == "next" else (prev, prev.info["step"])
        x = np.asarray(scored.obs)
        lo, hi = (np.asarray(v) for v in tube.at(k * 0.02))
        want = _reward_rect(np.array([x[2], x[0]]), lo, hi, np.array([3.0, 2.0]))
        assert np.isclose(float(s.reward), want, rtol=1e-5, atol=1e-5)


def test_ball_tube_reward():
    tube = BallTube(("x", "y"), (2.0, 2.0), (0.5, 0.2), 1.5)
    env = envs.make("turtlebot", tube=tube, reward_gains=4.0)
    s = env.reset(jax.random.PRNGKey(3))
    s = jax.jit(env.step)(s, jnp.array([0.3, -0.2]))
    c, r = (np.asarray(v) for v in tube.at(0.1))
    want = 4.0 * (r - np.linalg.norm(np.asarray(s.obs[:2]) - c))
    assert np.isclose(float(s.reward), want, rtol=1e-5)
    with pytest.raises(ValueError, match="scalar"):
        envs.make("turtlebot", tube=tube, reward_gains=(1.0, 2.0))
    with pytest.raises(ValueError, match="are not in the state"):
        envs.make("turtlebot", tube=BallTube(("x", "q"), (0, 0), (0, 0), 1.0))


def test_real_tube_reward_matches_tube_at():
    from stt_rl.tubes.basis import Basis
    from stt_rl.tubes.tube import Tube
    rng = np.random.default_rng(0)
    basis = Basis("bernstein", 5, 1, 15.0)
    c = rng.normal(size=(6, 3)).astype(np.float32)
    tube = Tube.from_numpy("rect", ("w1", "w2", "w3"), basis, (c - 1.0, c + 1.0))
    for evaluate in ("table", "direct"):
        env = envs.make("spacecraft", tube=tube, reward_gains=(1.0, 2.0, 3.0), tube_evaluate=evaluate)
        s = env.reset(jax.random.PRNGKey(0))
        step = jax.jit(env.step)
        for _ in range(4):
            s = step(s, jnp.array([0.1, -0.4, 0.9]))
        lo, hi = (np.asarray(v) for v in tube.at(jnp.float32(0.4)))
        want = _reward_rect(np.asarray(s.obs[:3]), lo, hi, np.array([1.0, 2.0, 3.0]))
        assert np.isclose(float(s.reward), want, rtol=1e-5, atol=1e-5), evaluate


def test_no_tube_reward_is_zero():
    env = envs.make("turtlebot")
    s = jax.jit(env.step)(env.reset(jax.random.PRNGKey(0)), jnp.ones(2))
    assert float(s.reward) == 0.0


def _rollout(env, s, n, m):
    def body(s, i):
        a = jnp.sin(jnp.arange(m) + 0.37 * i)
        s = env.step(s, a)
        return s, (s.obs, s.done, s.info["truncation"], s.info["final_obs"], s.info["step"])
    return jax.lax.scan(body, s, jnp.arange(n))


def test_episode_length_and_fresh_auto_reset():
    env = envs.make("spacecraft", horizon=1.0)  # 10 steps
    assert env.num_steps == 10
    s0 = env.reset(jax.random.PRNGKey(0))
    _, (obs, done, trunc, final_obs, steps) = jax.jit(lambda s: _rollout(env, s, 35, 3))(s0)
    ends = np.flatnonzero(np.asarray(done))
    assert list(ends) == [9, 19, 29]
    assert np.all(np.asarray(trunc)[ends] == 1) and np.asarray(trunc).sum() == 3
    assert np.all(np.asarray(steps)[ends] == 0) and np.all(np.asarray(obs)[ends, -1] == 0)
    assert np.allclose(np.asarray(final_obs)[ends, -1], 1.0)  # final_obs is the t = t_f state
    starts = np.asarray(obs)[ends, :3]
    assert len({tuple(np.round(x, 6)) for x in starts}) == 3  # a fresh random state every episode
    lo, hi = env.unwrapped._init_lo, env.unwrapped._init_hi
    assert np.all((starts >= lo) & (starts <= hi))


def test_batched_env_matches_per_env_stack():
    B = 8
    keys = jax.random.split(jax.random.PRNGKey(5), B)
    single = envs.make("cartpole", horizon=0.1)
    batched = envs.make("cartpole", horizon=0.1, num_envs=B)
    s1 = jax.vmap(single.reset)(keys)
    s2 = batched.reset(keys)
    a = jnp.linspace(-1, 1, B)[:, None]
    for _ in range(12):  # crosses two auto-resets
        s1 = jax.jit(jax.vmap(single.step))(s1, a)
        s2 = jax.jit(batched.step)(s2, a)
        np.testing.assert_allclose(np.asarray(s1.obs), np.asarray(s2.obs), rtol=1e-6)
        np.testing.assert_array_equal(np.asarray(s1.done), np.asarray(s2.done))


@pytest.mark.parametrize("batched", [False, True])
def test_nonfinite_state_ends_episode_and_is_counted(batched):
    base = envs.dynamics("cartpole")

    class Poison(W.Wrapper):  # a NaN appears in env 0 at step 3
        def step(self, state, action):
            new = self.env.step(state, action)
            bad = (new.info["step"] == 3) & (action[0] > 0.5)
            return new.replace(obs=jnp.where(bad, jnp.nan, new.obs))

    cfg = envs.config("cartpole")
    env = envs.wrap(Poison(base), cfg, num_envs=4 if batched else None)
    keys = jax.random.split(jax.random.PRNGKey(0), 4)
    s = env.reset(keys) if batched else jax.vmap(env.reset)(keys)
    step = jax.jit(env.step if batched else jax.vmap(env.step))
    a = jnp.array([[1.0], [0.0], [0.0], [0.0]])
    for i in range(5):
        s = step(s, a)
        assert np.all(np.isfinite(np.asarray(s.obs))) and np.all(np.isfinite(np.asarray(s.reward)))
        if i == 2:
            assert list(np.asarray(s.done)) == [1, 0, 0, 0]
            assert float(s.info["truncation"][0]) == 0.0
            assert float(s.obs[0, -1]) == 0.0  # auto-reset to a fresh state at t = 0
    assert list(np.asarray(s.metrics["nonfinite"])) == [1, 0, 0, 0]


def test_disturbance_bounded_and_seeded():
    bound = {"w1": 0.01, "w2": 0.02, "w3": 0.0}
    clean = envs.dynamics("spacecraft")
    dist = envs.make("spacecraft", disturbance=bound, time_feature=False, auto_reset=False)
    s = dist.reset(jax.random.PRNGKey(0))
    step = jax.jit(dist.step)
    ws = []
    for _ in range(20):
        x_before = s.obs
        s = step(s, jnp.array([0.2, 0.1, -0.3]))
        ws.append(np.asarray(s.info["disturbance"]))
        # w is the gap between the disturbed and the clean step
        clean_x = clean.flow(x_before, clean.input_set.to_physical(jnp.array([0.2, 0.1, -0.3])))
        np.testing.assert_allclose(np.asarray(s.obs - clean_x), ws[-1], atol=1e-5)
    ws = np.array(ws)
    assert np.all(np.abs(ws) <= np.array([0.01, 0.02, 0.0]) + 1e-9)
    assert ws[:, 0].std() > 1e-3 and np.all(ws[:, 2] == 0)
    s2 = dist.reset(jax.random.PRNGKey(0))
    s2 = step(s2, jnp.array([0.2, 0.1, -0.3]))
    np.testing.assert_array_equal(np.asarray(s2.info["disturbance"]), ws[0])
    s3 = step(dist.reset(jax.random.PRNGKey(1)), jnp.array([0.2, 0.1, -0.3]))
    assert not np.allclose(np.asarray(s3.info["disturbance"]), ws[0])
    with pytest.raises(TypeError, match="bare"):
        W.Disturbance(W.TimeAugmentation(clean), 0.1)


def test_overrides_and_errors():
    env = envs.make("cartpole", dt=0.01, horizon=2.0, f_max=5.0, substeps=3,
                    initial={"x": (0, 0), "x_dot": (0, 0), "theta": (0.1, 0.1), "theta_dot": (0, 0)})
    assert env.dt == 0.01 and env.num_steps == 200
    s = env.reset(jax.random.PRNGKey(0))
    assert np.allclose(np.asarray(s.obs[:4]), [0, 0, 0.1, 0])
    s = env.step(s, jnp.array([1.0]))
    assert float(s.info["u"][0]) == 5.0
    with pytest.raises(TypeError, match="valid keys"):
        envs.make("cartpole", mass=1.0)
    with pytest.raises(ValueError, match=r"no interval for \['x_dot', 'theta', 'theta_dot'\]"):
        envs.make("cartpole", initial={"x": (0, 1)})
    with pytest.raises(ValueError, match="unknown environment"):
        envs.make("pendulum")
    with pytest.raises(ValueError, match="backend"):
        envs.make("cartpole", backend="brax")


@pytest.mark.parametrize("k", [1, 3, 4])
def test_action_repeat_is_k_held_steps_with_summed_reward(cartpole_env, k):
    env, _ = cartpole_env  # 1000 steps of 0.02 s; tube reward on
    rep = A.ActionRepeat(env, k)
    assert rep.action_repeat == k and rep.dt == env.dt  # attributes still reach through
    s0 = env.reset(jax.random.PRNGKey(3))
    a = jnp.array([0.37])
    ref, total = s0, 0.0
    for _ in range(k):
        ref = env.step(ref, a)
        total += float(ref.reward)
    got = jax.jit(rep.step)(s0, a)
    np.testing.assert_allclose(np.asarray(got.obs), np.asarray(ref.obs), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(float(got.reward), total, rtol=1e-5)
    assert int(got.info["step"]) == k


def test_action_repeat_stops_at_the_end_of_the_episode():
    env = envs.make("spacecraft", horizon=1.0, auto_reset=False)  # 10 steps
    rep = A.ActionRepeat(env, 4)
    s = env.reset(jax.random.PRNGKey(0))
    a = jnp.array([0.1, -0.2, 0.3])
    step = jax.jit(rep.step)
    rewards = []
    for _ in range(3):  # 4 + 4 + the last 2 steps
        s = step(s, a)
        rewards.append(float(s.reward))
    assert int(s.info["step"]) == 10 and float(s.done) == 1.0 and float(s.info["truncation"]) == 1.0
    ref = env.reset(jax.random.PRNGKey(0))
    tail = 0.0
    for i in range(10):
        ref = env.step(ref, a)
        tail += float(ref.reward) if i >= 8 else 0.0
    np.testing.assert_allclose(np.asarray(s.obs), np.asarray(ref.obs), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(rewards[-1], tail, rtol=1e-5, atol=1e-6)


def test_action_repeat_rejects_bad_values(cartpole_env):
    for bad in (0, -1, 2.5):
        with pytest.raises(ValueError, match="action repeat"):
            A.ActionRepeat(cartpole_env[0], bad)


def test_training_episode_limit_truncates_by_episode_age():
    env = envs.make("spacecraft", horizon=1.0, auto_reset=False)  # 10 steps
    lim = A.TrainingEpisodeLimit(env, 4)
    s = lim.reset(jax.random.PRNGKey(0))
    a = jnp.zeros(3)
    step = jax.jit(lim.step)
    flags = []
    for _ in range(4):
        s = step(s, a)
        flags.append((float(s.done), float(s.info["truncation"]), int(s.info["age"])))
    assert flags == [(0.0, 0.0, 1), (0.0, 0.0, 2), (0.0, 0.0, 3), (1.0, 1.0, 4)]
    # an episode started late (a tube start at step 8) still ends at the horizon first
    late = s.replace(info={**s.info, "step": jnp.int32(8), "age": jnp.int32(0)})
    late = step(step(late, a), a)
    assert int(late.info["step"]) == 10 and float(late.done) == 1.0 and float(late.info["truncation"]) == 1.0
    with pytest.raises(ValueError, match="episode limit"):
        A.TrainingEpisodeLimit(env, 0)
