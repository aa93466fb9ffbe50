"""The time-aware SAC trainer (the paper's Algorithm 1) as one jitted, sharded training chunk.

    trainer = make_train(config, env)          # config: a Config or its SACConfig
    state = trainer.init(jax.random.PRNGKey(0))
    state, metrics = trainer.train_chunk(state)  # K iterations of Algorithm 1, on device

One iteration steps the ``num_envs`` environments with the stochastic policy (uniform random
actions during warm-up), inserts the transitions into the ring buffer, auto-resets finished
environments, then runs ``updates_per_step`` gradient updates (critics, actor, temperature, Polyak
targets) as a nested ``lax.scan``. ``train_chunk`` is a ``lax.scan`` over K such iterations, jitted
with its state donated, so nothing syncs to the host inside a chunk.

Reaching the horizon is a truncation, not a terminal state: the target bootstraps with
``gamma * V(s')`` unless the environment reports a true termination (``done`` without
``info["truncation"]``). The environment is stepped without auto-reset; the transition, with the
true next observation, is recorded first and finished environments are reset afterwards.

Data parallelism: the env axis (environments, buffer columns, episode statistics) is sharded over
a 1-D ``jax.sharding.Mesh`` with axis "data"; parameters and optimizer states are replicated. The
chunk runs under ``shard_map``; every device draws from its own buffer shard and the gradients are
averaged with ``lax.pmean``, so each update uses the mean gradient over the global batch. The
random numbers are drawn for the global batch and sliced per device, so a run on D devices follows
the single-device run up to floating-point reduction order. Several seeds (``sac.num_seeds``) are a
leading axis of every leaf of the TrainState, vmapped inside the chunk.
"""
from __future__ import annotations

import math
from functools import partial
from typing import Any, Callable, NamedTuple

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax import lax
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

from . import buffer as rb
from . import losses
from envs.wrappers import tube_indices, tube_table  # noqa: F401 (tube_table: re-exported)

from .networks import Actor, TwinCritic, squashed_sample

AXIS = "data"


class TrainState(flax.struct.PyTreeNode):
    """Everything a run needs to continue bit-for-bit: every leaf has a leading seed axis."""

    actor_params: Any
    critic_params: Any
    target_critic_params: Any
    log_alpha: jax.Array
    actor_opt: Any
    critic_opt: Any
    alpha_opt: Any
    buffer: rb.Buffer
    env_state: Any
    episode_return: jax.Array  # [envs] running return of the current episodes
    key: jax.Array
    step: jax.Array  # vectorised env steps taken (transitions = step * num_envs)
    updates: jax.Array  # gradient updates taken


class Trainer(NamedTuple):
    init: Callable  # (key) -> TrainState
    train_chunk: Callable  # (TrainState) -> (TrainState, metrics dict of [seeds] arrays)
    chunk_iterations: int  # vectorised env steps per chunk
    config: Any  # the SACConfig
    env: Any
    mesh: Mesh
    actor: Actor
    critic: TwinCritic
    features: Callable  # obs -> network input
    state_shardings: Any
    num_seeds: int
    action_repeat: int = 1  # env steps per transition (sac.action_repeat)

    def policy(self, actor_params, obs, key=None):
        """Deterministic (mean) action in [-1, 1], or a sample when ``key`` is given."""
        mean, log_std = self.actor.apply(actor_params, self.features(obs))
        if key is None:
            return jnp.tanh(mean)
        return squashed_sample(mean, log_std, jax.random.normal(key, mean.shape))[0]

    def seed_params(self, state: TrainState, seed: int = 0):
        return jax.tree.map(lambda x: x[seed], state.actor_params)

    @property
    def transitions_per_chunk(self) -> int:
        return self.chunk_iterations * self.config.num_envs

    @property
    def env_steps_per_chunk(self) -> int:
        """Env steps (of dt) per chunk: transitions times the action repeat."""
        return self.transitions_per_chunk * self.action_repeat


def choose_devices(num_envs: int, batch_size: int, requested: int = 0):
    # jax.devices() spans every process after jax.distributed.initialize(): one global mesh, so
    # the gradient pmean runs over all hosts. On one host it is the local devices.
    devices = jax.devices()
    if requested:
        if requested > len(devices):
            raise ValueError(f"sac.num_devices={requested} but only {len(devices)} devices")
        if num_envs % requested or batch_size % requested:
            raise ValueError(
                f"sac.num_devices={requested} must divide sac.num_envs={num_envs} and "
                f"sac.batch_size={batch_size}"
            )
        return devices[:requested]
    d = len(devices)
    while num_envs % d or batch_size % d:
        d -= 1
    return devices[:d]


def make_features(cfg, obs_size: int, tube=None, env=None) -> Callable:
    """Network input from an observation [x, t/t_f]: optional static scaling, optional time.

    With ``cfg.tube_features`` (needs the tube and the env, for its state names, dt and steps) the
    input also holds, per tube dimension i, the normalized tube error e_i = (x_i - c_i(t)) / h_i(t)
    (the analytic STT controller's e; |e_i| < 1 inside a rect tube) and the centre's rate
    c_i'(t) / obs_scale_i, and for each d in ``cfg.tube_lookahead`` the centre's move ahead
    (c_i(t + d) - c_i(t)) / h_i(t). All are functions of [x, t]: the policy still sees only the
    state and the time, in coordinates of the tube.
    """
    n = obs_size - 1
    off = np.zeros(n, np.float32) if not cfg.obs_offset else np.asarray(cfg.obs_offset, np.float32)
    scale = np.ones(n, np.float32) if not cfg.obs_scale else np.asarray(cfg.obs_scale, np.float32)
    if off.shape != (n,) or scale.shape != (n,):
        raise ValueError(f"sac.obs_offset/obs_scale must have {n} entries (the physical state)")
    identity = not cfg.obs_offset and not cfg.obs_scale
    table = None
    if getattr(cfg, "tube_features", False):
        if not cfg.time_aware:
            raise ValueError("sac.tube_features needs sac.time_aware = true (the tube features carry t)")
        if tube is None or env is None:
            raise ValueError("sac.tube_features needs the tube and the env")
        idx = tube_indices(tube, env.state_names)
        K = int(env.num_steps)
        c, h, rate = tube_table(tube, float(env.dt), K)
        h = np.maximum(h, 1e-6)
        ahead = []
        for d in getattr(cfg, "tube_lookahead", ()) or ():
            if not float(d) > 0:
                raise ValueError(f"sac.tube_lookahead: each entry is a time ahead in seconds > 0, got {d}")
            j = np.minimum(np.arange(K + 1) + int(round(float(d) / float(env.dt))), K)
            ahead.append((c[j] - c) / h)
        ahead = np.concatenate(ahead, -1) if ahead else np.zeros((K + 1, 0), np.float32)
        table = (idx, K, c, h, rate / scale[idx], ahead.astype(np.float32))
    elif getattr(cfg, "tube_lookahead", ()):
        raise ValueError("sac.tube_lookahead needs sac.tube_features = true")

    def features(obs):
        x = obs[..., :n]
        if not identity:
            x = (x - off) / scale
        if not cfg.time_aware:
            return x
        parts = [x, obs[..., n:]]
        if table is not None:
            idx, K, c, h, rate, ahead = table
            k = jnp.clip(jnp.round(obs[..., n] * K).astype(jnp.int32), 0, K)
            e = (obs[..., idx] - jnp.asarray(c)[k]) / jnp.asarray(h)[k]
            parts += [jnp.clip(e, -10.0, 10.0), jnp.asarray(rate)[k]]
            if ahead.shape[-1]:
                parts.append(jnp.clip(jnp.asarray(ahead)[k], -10.0, 10.0))
        return jnp.concatenate(parts, axis=-1)

    return features


def _local_slice(x, size: int, axis: int = 0):
    """This device's block of a globally drawn array (along ``axis``)."""
    start = lax.axis_index(AXIS) * size
    return lax.dynamic_slice_in_dim(x, start, size, axis=axis)


def make_train(config, env, *, chunk_iterations: int | None = None, devices=None, tube=None) -> Trainer:
    """Build the SAC trainer for a brax-style ``env`` (no auto-reset; obs = [x, t/t_f]).

    ``chunk_iterations`` is the number of vectorised env steps per ``train_chunk`` call (default:
    ``run.log_every`` or ``run.eval_every`` of a full Config, divided by ``num_envs`` and
    ``sac.action_repeat``). ``tube``: the run's tube, for ``sac.tube_features``. With
    ``sac.action_repeat`` = k > 1 each transition holds its action for k steps of ``env``
    (``envs.wrappers.ActionRepeat``).
    """
    run_cfg = getattr(config, "run", None)
    cfg = getattr(config, "sac", config)
    k_rep = getattr(cfg, "action_repeat", 1)
    if int(k_rep) != k_rep or k_rep < 1:
        raise ValueError(f"sac.action_repeat must be an integer >= 1, got {k_rep!r}")
    k_rep = int(k_rep)
    if k_rep > 1:
        from envs.wrappers import ActionRepeat
        env = ActionRepeat(env, k_rep)
    if chunk_iterations is None:
        if run_cfg is None:
            raise ValueError("chunk_iterations is required when config is a SACConfig")
        every = run_cfg.log_every or run_cfg.eval_every
        chunk_iterations = max(1, math.ceil(every / (cfg.num_envs * k_rep)))
    K = int(chunk_iterations)
    N, B, G, S = cfg.num_envs, cfg.batch_size, cfg.updates_per_step, cfg.num_seeds
    devices = devices if devices is not None else choose_devices(N, B, cfg.num_devices)
    D = len(devices)
    if N % D or B % D:
        raise ValueError(f"{D} devices must divide num_envs={N} and batch_size={B}")
    N_l, B_l = N // D, B // D
    mesh = Mesh(np.asarray(devices), (AXIS,))

    obs_size = int(env.observation_size)
    m = int(env.action_size)
    rows = cfg.buffer_size // N
    if rows < 2:
        raise ValueError(f"sac.buffer_size={cfg.buffer_size} holds fewer than 2 steps of {N} envs")
    layout = rb.Layout(obs_size, m)
    features = make_features(cfg, obs_size, tube, env)
    feat_size = int(jax.eval_shape(features, jax.ShapeDtypeStruct((obs_size,), jnp.float32)).shape[-1])
    actor = Actor(m, tuple(cfg.hidden_sizes), cfg.layer_norm)
    critic = TwinCritic(tuple(cfg.hidden_sizes), cfg.layer_norm)
    target_entropy = float(-m if cfg.target_entropy is None else cfg.target_entropy)
    start_updates = max(cfg.learning_starts, B)

    def make_opt():
        tx = optax.adam(cfg.learning_rate)
        if cfg.max_grad_norm > 0:
            tx = optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), tx)
        return tx

    actor_tx, critic_tx, alpha_tx = make_opt(), make_opt(), optax.adam(cfg.learning_rate)

    env_reset = jax.vmap(env.reset)
    env_step = jax.vmap(env.step)

    # ------------------------------------------------------------------ init (global view)

    def init_one(key):
        k_actor, k_critic, k_env, k_run = jax.random.split(key, 4)
        f = jnp.zeros((1, feat_size), jnp.float32)
        a = jnp.zeros((1, m), jnp.float32)
        actor_params = actor.init(k_actor, f)
        critic_params = critic.init(k_critic, f, a)
        log_alpha = jnp.asarray(math.log(cfg.init_alpha), jnp.float32)
        env_state = env_reset(jax.random.split(k_env, N))
        return TrainState(
            actor_params=actor_params,
            critic_params=critic_params,
            target_critic_params=critic_params,
            log_alpha=log_alpha,
            actor_opt=actor_tx.init(actor_params),
            critic_opt=critic_tx.init(critic_params),
            alpha_opt=alpha_tx.init(log_alpha),
            buffer=rb.init(rows, N, layout.features),
            env_state=env_state,
            episode_return=jnp.zeros((N,), jnp.float32),
            key=k_run,
            step=jnp.zeros((), jnp.int32),
            updates=jnp.zeros((), jnp.int32),
        )

    def init_global(key):
        keys = jnp.stack([jax.random.fold_in(key, i) for i in range(S)])
        return jax.vmap(init_one)(keys)

    abstract = jax.eval_shape(init_global, jax.random.PRNGKey(0))
    specs = _state_specs(abstract)
    shardings = jax.tree.map(lambda s: NamedSharding(mesh, s), specs)
    init = jax.jit(init_global, out_shardings=shardings)

    # ------------------------------------------------------------------ one update (local view)

    def update(carry, xs):
        ap, cp, tp, log_alpha, a_opt, c_opt, al_opt, data = carry
        row, col, eps_pi, eps_next = xs
        obs, act, rew, disc, nobs = layout.unpack(rb.gather(data, row, col))
        f, nf = features(obs), features(nobs)
        alpha = jnp.exp(log_alpha)

        y = losses.soft_target(actor, critic, ap, tp, nf, rew, disc, eps_next, alpha, cfg.gamma)

        (c_loss, q_mean), c_grad = jax.value_and_grad(
            lambda p: losses.critic_loss(critic, p, f, act, y), has_aux=True)(cp)
        c_grad = lax.pmean(c_grad, AXIS)
        c_upd, c_opt = critic_tx.update(c_grad, c_opt, cp)
        cp = optax.apply_updates(cp, c_upd)

        (a_loss, logp), a_grad = jax.value_and_grad(
            lambda p: losses.actor_loss(actor, critic, p, cp, f, eps_pi, alpha), has_aux=True)(ap)
        a_grad = lax.pmean(a_grad, AXIS)
        a_upd, a_opt = actor_tx.update(a_grad, a_opt, ap)
        ap = optax.apply_updates(ap, a_upd)

        al_loss, al_grad = jax.value_and_grad(losses.alpha_loss)(log_alpha, logp, target_entropy)
        al_grad = lax.pmean(al_grad, AXIS)
        al_upd, al_opt = alpha_tx.update(al_grad, al_opt, log_alpha)
        log_alpha = optax.apply_updates(log_alpha, al_upd)

        tp = jax.tree.map(lambda t, c: t + cfg.tau * (c - t), tp, cp)
        metrics = dict(
            critic_loss=c_loss,
            actor_loss=a_loss,
            alpha_loss=al_loss,
            alpha=alpha,
            q_mean=q_mean,
            entropy=-jnp.mean(logp),
        )
        metrics = lax.pmean(metrics, AXIS)
        return (ap, cp, tp, log_alpha, a_opt, c_opt, al_opt, data), metrics

    metric_names = ("critic_loss", "actor_loss", "alpha_loss", "alpha", "q_mean", "entropy")

    def updates_block(ts: TrainState, key):
        k_coord, k_pi, k_next = jax.random.split(key, 3)
        row, col = rb.sample_coords(k_coord, ts.buffer.filled, B, N, shape=(G,))
        row, col = _local_slice(row, B_l, 1), _local_slice(col, B_l, 1) - lax.axis_index(AXIS) * N_l
        eps_pi = _local_slice(jax.random.normal(k_pi, (G, B, m)), B_l, 1)
        eps_next = _local_slice(jax.random.normal(k_next, (G, B, m)), B_l, 1)
        carry = (ts.actor_params, ts.critic_params, ts.target_critic_params, ts.log_alpha,
                 ts.actor_opt, ts.critic_opt, ts.alpha_opt, ts.buffer.data)
        carry, metrics = lax.scan(update, carry, (row, col, eps_pi, eps_next))
        ap, cp, tp, log_alpha, a_opt, c_opt, al_opt, _ = carry
        ts = ts.replace(actor_params=ap, critic_params=cp, target_critic_params=tp,
                        log_alpha=log_alpha, actor_opt=a_opt, critic_opt=c_opt, alpha_opt=al_opt,
                        updates=ts.updates + G)
        return ts, {k: jnp.mean(v) for k, v in metrics.items()}

    def skip_updates(ts: TrainState, key):
        return ts, {k: jnp.zeros((), jnp.float32) for k in metric_names}

    # ------------------------------------------------------------------ one iteration (local view)

    def iteration(ts: TrainState, _):
        key, k_act, k_rand, k_reset, k_upd = jax.random.split(ts.key, 5)
        es = ts.env_state
        obs = es.obs
        mean, log_std = actor.apply(ts.actor_params, features(obs))
        eps = _local_slice(jax.random.normal(k_act, (N, m)), N_l)
        a_pol, _ = squashed_sample(mean, log_std, eps)
        a_rand = _local_slice(jax.random.uniform(k_rand, (N, m), minval=-1.0, maxval=1.0), N_l)
        warm = ts.step * N < cfg.learning_starts
        action = jnp.where(warm, a_rand, a_pol)

        nxt = env_step(es, action)
        done = nxt.done > 0.5
        trunc = nxt.info.get("truncation", jnp.zeros_like(nxt.done)) > 0.5
        terminal = done & ~trunc
        reward = jnp.nan_to_num(nxt.reward.astype(jnp.float32), nan=0.0, posinf=0.0, neginf=0.0)
        next_obs = jnp.where(jnp.isfinite(nxt.obs), nxt.obs, 0.0)
        row = layout.pack(obs, action, reward, 1.0 - terminal.astype(jnp.float32), next_obs)
        buf = rb.insert(ts.buffer, row)

        ep_ret = ts.episode_return + reward
        finished = done.astype(jnp.float32)
        reset_keys = _local_slice(jax.random.split(k_reset, N), N_l)

        def do_reset(s):
            fresh = env_reset(reset_keys)
            return jax.tree.map(
                lambda f, x: jnp.where(done.reshape(done.shape + (1,) * (x.ndim - 1)), f, x), fresh, s
            )

        es = lax.cond(jnp.any(done), do_reset, lambda s: s, nxt)
        ts = ts.replace(
            env_state=es, buffer=buf, episode_return=jnp.where(done, 0.0, ep_ret),
            key=key, step=ts.step + 1,
        )
        can_update = buf.filled * N >= start_updates
        ts, um = lax.cond(can_update, updates_block, skip_updates, ts, k_upd)
        stats = dict(
            reward=lax.pmean(jnp.mean(reward), AXIS),
            episodes=lax.psum(jnp.sum(finished), AXIS),
            return_sum=lax.psum(jnp.sum(finished * ep_ret), AXIS),
            updated=can_update.astype(jnp.float32),
            **um,
        )
        return ts, stats

    def chunk_one(ts: TrainState):
        ts, st = lax.scan(iteration, ts, None, length=K)
        w = st["updated"]
        nw = jnp.maximum(jnp.sum(w), 1.0)
        out = {k: jnp.sum(st[k] * w) / nw for k in metric_names}
        out["reward_mean"] = jnp.mean(st["reward"])
        out["episodes"] = jnp.sum(st["episodes"])
        out["episode_return"] = jnp.sum(st["return_sum"]) / jnp.maximum(out["episodes"], 1.0)
        out["updates"] = ts.updates.astype(jnp.float32)
        return ts, out

    def chunk_local(ts: TrainState):
        if S == 1:  # no vmap: keeps lax.cond a real branch instead of a select
            ts, out = chunk_one(jax.tree.map(lambda x: x[0], ts))
            return jax.tree.map(lambda x: x[None], (ts, out))
        return jax.vmap(chunk_one)(ts)

    sharded = jax.shard_map(
        chunk_local, mesh=mesh, in_specs=(specs,), out_specs=(specs, P()), check_vma=False
    )
    train_chunk = jax.jit(sharded, donate_argnums=0)

    return Trainer(
        init=init, train_chunk=train_chunk, chunk_iterations=K, config=cfg, env=env, mesh=mesh,
        actor=actor, critic=critic, features=features, state_shardings=shardings, num_seeds=S,
        action_repeat=k_rep,
    )


def _state_specs(abstract: TrainState):
    """PartitionSpecs: env axis sharded over "data" (after the seed axis), the rest replicated."""
    rep = jax.tree.map(lambda _: P(), abstract)
    env = jax.tree.map(lambda _: P(None, AXIS), abstract.env_state)
    buf = rb.Buffer(P(None, None, AXIS), P(), P())
    return rep.replace(env_state=env, buffer=buf, episode_return=P(None, AXIS))
