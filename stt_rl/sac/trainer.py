"""The time-aware SAC trainer (the paper's Algorithm 1) as one jitted, sharded training chunk.

    trainer = make_train(sac_config, env, chunk_iterations=100)
    state = trainer.init(jax.random.PRNGKey(0))
    state, metrics = trainer.train_chunk(state)  # K iterations of Algorithm 1, on device

One iteration steps the ``num_envs`` environments with the stochastic policy (uniform random
actions during warm-up), inserts the transitions into the ring buffer, auto-resets finished
environments, then runs ``updates_per_step`` gradient updates (critics, actor, temperature, Polyak
targets; ``stt_rl.sac.update``) as a nested ``lax.scan``. ``train_chunk`` is a ``lax.scan`` over K
such iterations, jitted with its state donated, so nothing syncs to the host inside a chunk.

The trainer knows SAC and the env interface only: the observation is ``[x, t / t_f, extra...]``
(``features.make_features`` normalizes x), ``env.state_names`` gives n, and an env that holds each
action for k steps says so in ``env.action_repeat`` (``envs.aids.ActionRepeat``), which the env-step
counts use.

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
from typing import Any, Callable, NamedTuple

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax import lax
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

# The defaults of a SACConfig handed over with keys left out (None): sac.preset's values
# (apply_preset) and the discount (default_gamma), as a run resolves them (stt_rl.task.resolve).
from stt_rl.defaults import apply_preset, default_gamma
from stt_rl.xla import compile_options

from . import buffer as rb
from .features import make_features
from .networks import Actor, TwinCritic, squashed_sample
from .update import METRICS, Batch, Learner, SACParams, sac_update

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
    # the factor on the rewards the updates learn from: 1 / mean |r| of the warm-up's transitions
    # with sac.reward_normalize (0 until the first update sets it), else 1
    reward_scale: jax.Array


class Trainer(NamedTuple):
    """What ``make_train`` returns: the jitted init and chunk, and what callers read around them."""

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
    action_repeat: int = 1  # env steps per transition (env.action_repeat)
    # (key) -> init(key).actor_params alone, a far smaller program: what an evaluation at 0 env
    # steps needs (the run judges the reference's tracker while init compiles)
    init_actor: Callable | None = None

    def policy(self, actor_params, obs, key=None):
        """The action in [-1, 1] of the actor `actor_params` at observations `obs`: the mean, or
        a sample when ``key`` is given."""
        mean, log_std = self.actor.apply(actor_params, self.features(obs))
        if key is None:
            return jnp.tanh(mean)
        return squashed_sample(mean, log_std, jax.random.normal(key, mean.shape))[0]

    def seed_params(self, state: TrainState, seed: int = 0):
        """The actor parameters of seed `seed` of `state` (the leading seed axis dropped)."""
        return jax.tree.map(lambda x: x[seed], state.actor_params)

    @property
    def transitions_per_chunk(self) -> int:
        """Transitions per chunk: chunk_iterations x num_envs."""
        return self.chunk_iterations * self.config.num_envs

    @property
    def env_steps_per_chunk(self) -> int:
        """Env steps (of dt) per chunk: transitions times the action repeat."""
        return self.transitions_per_chunk * self.action_repeat


def choose_devices(num_envs: int, batch_size: int, requested: int = 0):
    """The devices of the "data" axis: the first `requested` (0: the most that divide `num_envs`
    and `batch_size`)."""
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


def _local_slice(x, size: int, axis: int = 0):
    """This device's block of a globally drawn array (along ``axis``)."""
    start = lax.axis_index(AXIS) * size
    return lax.dynamic_slice_in_dim(x, start, size, axis=axis)


def make_train(cfg, env, *, chunk_iterations: int, devices=None) -> Trainer:
    """The SAC trainer of `cfg` (a SACConfig) for a brax-style `env` without auto-reset whose
    observation is ``[x, t / t_f, extra...]``. `chunk_iterations`: vectorised env steps per
    ``train_chunk`` call; `devices`: those of the "data" mesh axis (default: ``choose_devices``).
    With ``env.action_repeat`` = k (``envs.aids.ActionRepeat``) each transition is k env steps.
    The keys of sac.preset that `cfg` leaves out (None) are the preset's (``apply_preset``).
    """
    cfg = apply_preset(cfg)
    k_rep = int(getattr(env, "action_repeat", 1))
    K = int(chunk_iterations)
    if K < 1:
        raise ValueError(f"chunk_iterations must be >= 1, got {chunk_iterations!r}")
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
    features = make_features(cfg, len(env.state_names))
    feat_size = int(jax.eval_shape(features, jax.ShapeDtypeStruct((obs_size,), jnp.float32)).shape[-1])
    actor = Actor(m, tuple(cfg.hidden_sizes), cfg.layer_norm)
    critic = TwinCritic(tuple(cfg.hidden_sizes), cfg.layer_norm)
    target_entropy = float(-m if cfg.target_entropy is None else cfg.target_entropy)
    start_updates = max(cfg.learning_starts, B)
    normalize = bool(getattr(cfg, "reward_normalize", None))
    actor_starts = int(getattr(cfg, "actor_starts", None) or 0)

    def make_opt():
        tx = optax.adam(cfg.learning_rate)
        if cfg.max_grad_norm > 0:
            tx = optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), tx)
        return tx

    actor_tx, critic_tx, alpha_tx = make_opt(), make_opt(), optax.adam(cfg.learning_rate)
    gamma = default_gamma(float(env.dt) * k_rep) if cfg.gamma is None else float(cfg.gamma)
    learner = Learner(actor, critic, actor_tx, critic_tx, alpha_tx, gamma, cfg.tau, target_entropy,
                      float(getattr(cfg, "actor_reg", 0.0)))

    env_reset = jax.vmap(env.reset)
    env_step = jax.vmap(env.step)

    # ------------------------------------------------------------------ init (global view)

    def actor_one(k_actor):
        actor_params = actor.init(k_actor, jnp.zeros((1, feat_size), jnp.float32))
        if getattr(cfg, "actor_zero_init", None):
            actor_params = zero_mean_head(actor_params, m)
        return actor_params

    def init_one(key):
        k_actor, k_critic, k_env, k_run = jax.random.split(key, 4)
        f = jnp.zeros((1, feat_size), jnp.float32)
        a = jnp.zeros((1, m), jnp.float32)
        actor_params = actor_one(k_actor)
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
            reward_scale=jnp.asarray(0.0 if normalize else 1.0, jnp.float32),
        )

    def seed_keys(key):
        return jnp.stack([jax.random.fold_in(key, i) for i in range(S)])

    def init_global(key):
        return jax.vmap(init_one)(seed_keys(key))

    def init_actor_global(key):
        return jax.vmap(lambda k: actor_one(jax.random.split(k, 4)[0]))(seed_keys(key))

    abstract = jax.eval_shape(init_global, jax.random.PRNGKey(0))
    specs = _state_specs(abstract)
    shardings = jax.tree.map(lambda s: NamedSharding(mesh, s), specs)
    platform = devices[0].platform
    init = jax.jit(init_global, out_shardings=shardings, compiler_options=compile_options("init", platform))
    init_actor = jax.jit(init_actor_global, out_shardings=shardings.actor_params,
                         compiler_options=compile_options("init", platform))

    # ------------------------------------------------------------------ one update (local view)

    def update(carry, xs):
        params, data, train_actor, scale = carry
        row, col, eps_pi, eps_next = xs
        obs, act, rew, disc, nobs = layout.unpack(rb.gather(data, row, col))
        batch = Batch(features(obs), act, rew * scale, disc, features(nobs))
        params, metrics = sac_update(learner, params, batch, eps_pi, eps_next,
                                     lambda x: lax.pmean(x, AXIS), train_actor)
        return (params, data, train_actor, scale), metrics

    def warmup_scale(buf: rb.Buffer):
        """1 / mean |r| over the filled rows of every device's buffer shard (1 where that is 0)."""
        r = jnp.abs(layout.unpack(buf.data)[2])  # [rows, envs here]
        filled = (jnp.arange(r.shape[0]) < buf.filled)[:, None]
        total = lax.psum(jnp.sum(jnp.where(filled, r, 0.0)), AXIS)
        mean = total / jnp.maximum(buf.filled * N, 1).astype(jnp.float32)
        return jnp.where(mean > 1e-8, 1.0 / jnp.maximum(mean, 1e-8), 1.0).astype(jnp.float32)

    def updates_block(ts: TrainState, key):
        k_coord, k_pi, k_next = jax.random.split(key, 3)
        row, col = rb.sample_coords(k_coord, ts.buffer.filled, B, N, shape=(G,))
        row, col = _local_slice(row, B_l, 1), _local_slice(col, B_l, 1) - lax.axis_index(AXIS) * N_l
        eps_pi = _local_slice(jax.random.normal(k_pi, (G, B, m)), B_l, 1)
        eps_next = _local_slice(jax.random.normal(k_next, (G, B, m)), B_l, 1)
        params = SACParams(ts.actor_params, ts.critic_params, ts.target_critic_params, ts.log_alpha,
                           ts.actor_opt, ts.critic_opt, ts.alpha_opt)
        # sac.actor_starts: the critic learns alone before it (a burn-in); 0: no such phase
        train_actor = True if actor_starts <= 0 else ts.step * N > actor_starts
        carry = (params, ts.buffer.data, train_actor, ts.reward_scale)
        (p, _, _, _), metrics = lax.scan(update, carry, (row, col, eps_pi, eps_next))
        ts = ts.replace(actor_params=p.actor, critic_params=p.critic, target_critic_params=p.target_critic,
                        log_alpha=p.log_alpha, actor_opt=p.actor_opt, critic_opt=p.critic_opt,
                        alpha_opt=p.alpha_opt, updates=ts.updates + G)
        return ts, {k: jnp.mean(v) for k, v in metrics.items()}

    def skip_updates(ts: TrainState, key):
        return ts, {k: jnp.zeros((), jnp.float32) for k in METRICS}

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
        # episodes the env's NaN guard ended (envs.wrappers.NonFiniteGuard counts them since reset)
        guard = nxt.metrics.get("nonfinite")
        blown = finished * (guard > 0) if guard is not None else jnp.zeros_like(finished)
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
        if normalize:  # set once, at the first update, from the warm-up's transitions
            ts = ts.replace(reward_scale=lax.cond(can_update & (ts.reward_scale <= 0), warmup_scale,
                                                  lambda b: ts.reward_scale, buf))
        ts, um = lax.cond(can_update, updates_block, skip_updates, ts, k_upd)
        stats = dict(
            reward=lax.pmean(jnp.mean(reward), AXIS),
            episodes=lax.psum(jnp.sum(finished), AXIS),
            nonfinite=lax.psum(jnp.sum(blown), AXIS),
            return_sum=lax.psum(jnp.sum(finished * ep_ret), AXIS),
            updated=can_update.astype(jnp.float32),
            **um,
        )
        return ts, stats

    def chunk_one(ts: TrainState):
        ts, st = lax.scan(iteration, ts, None, length=K)
        w = st["updated"]
        nw = jnp.maximum(jnp.sum(w), 1.0)
        out = {k: jnp.sum(st[k] * w) / nw for k in METRICS}
        out["reward_mean"] = jnp.mean(st["reward"])
        out["episodes"] = jnp.sum(st["episodes"])
        out["nonfinite"] = jnp.sum(st["nonfinite"])  # of those, ended by non-finite states
        out["episode_return"] = jnp.sum(st["return_sum"]) / jnp.maximum(out["episodes"], 1.0)
        out["updates"] = ts.updates.astype(jnp.float32)
        out["reward_scale"] = ts.reward_scale
        return ts, out

    def chunk_local(ts: TrainState):
        if S == 1:  # no vmap: keeps lax.cond a real branch instead of a select
            ts, out = chunk_one(jax.tree.map(lambda x: x[0], ts))
            return jax.tree.map(lambda x: x[None], (ts, out))
        return jax.vmap(chunk_one)(ts)

    sharded = jax.shard_map(
        chunk_local, mesh=mesh, in_specs=(specs,), out_specs=(specs, P()), check_vma=False
    )
    train_chunk = jax.jit(sharded, donate_argnums=0, compiler_options=compile_options("chunk", platform))

    return Trainer(
        init=init, init_actor=init_actor, train_chunk=train_chunk, chunk_iterations=K, config=cfg, env=env, mesh=mesh,
        actor=actor, critic=critic, features=features, state_shardings=shardings, num_seeds=S,
        action_repeat=k_rep,
    )


def _state_specs(abstract: TrainState):
    """PartitionSpecs: env axis sharded over "data" (after the seed axis), the rest replicated."""
    rep = jax.tree.map(lambda _: P(), abstract)
    env = jax.tree.map(lambda _: P(None, AXIS), abstract.env_state)
    buf = rb.Buffer(P(None, None, AXIS), P(), P())
    return rep.replace(env_state=env, buffer=buf, episode_return=P(None, AXIS))


def zero_mean_head(actor_params, m: int):
    """`actor_params` with the mean half of the actor's head (its kernel's first m columns and
    bias entries) zero: the initial deterministic action is tanh(0) = 0 everywhere."""
    def zero(path, v):
        names = [str(getattr(k, "key", k)) for k in path]
        dense = [n for n in names if n.startswith("Dense_")]
        return v.at[..., :m].set(0.0) if dense and dense[-1] == _head_name(actor_params) else v

    return jax.tree_util.tree_map_with_path(zero, actor_params)


def _head_name(actor_params) -> str:
    """The last Dense layer's name in the actor's MLP (Dense_{len(hidden_sizes)})."""
    mlp = actor_params["params"]["MLP_0"]
    return max((k for k in mlp if k.startswith("Dense_")), key=lambda k: int(k.split("_")[1]))
