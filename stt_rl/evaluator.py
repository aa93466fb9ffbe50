"""The evaluator: deterministic rollouts of a policy, judged by the STL monitor on the spec.

N rollouts of the policy mean from random initial states (the env draws them from the spec's
initial set), over the full horizon, without auto-reset, as one jitted ``lax.scan``. For each: the
robustness of the *spec* on the states (``stt_rl.stl.robustness``; the tube never judges), whether
it is satisfied (robustness > 0, and no non-finite state: an episode the env's NaN guard had to
repair is counted in ``nonfinite_episodes`` and never satisfied), the fraction of samples inside the tube, and the peak input
against its limit (box: max_i |u_i - mid_i| / half_i; ball: ||u||_2 / radius; <= 1 keeps the limit).
``stt_rl.evaluate`` runs it on a run directory; ``stt_rl.task.build_evaluator`` builds it for a run.
"""
from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from envs.base import state_indices
from stt_rl import stl
from stt_rl.xla import compile_options

__all__ = ["make_evaluator", "TRAJECTORY_KEYS", "rollout", "tube_inside", "input_ratio", "summarize", "num_steps",
           "state_size"]


def num_steps(env) -> int:
    """Steps of one episode of `env`: its num_steps, else round(horizon / dt)."""
    n = getattr(env, "num_steps", None)
    return int(n) if n is not None else int(round(float(env.horizon) / float(env.dt)))


def state_size(env) -> int:
    """n, the length of `env`'s physical state."""
    return len(env.state_names)


def rollout(env, policy: Callable, params, keys, steps: int, action_repeat: int = 1):
    """Deterministic rollouts of `policy(params, obs)` on `env`, one per key of `keys`, for
    `steps` steps: dict of states [N, T+1, n], actions, inputs (physical) and rewards, episode-major,
    and, where `env` has the NaN guard (``envs.wrappers.NonFiniteGuard``), nonfinite [N]: how
    often it undid a non-finite state (the states recorded are its repaired ones).

    With ``action_repeat`` = k the policy acts at steps 0, k, 2k, ... and its action is held in
    between (a controller of period k dt); the states are still recorded every step.
    """
    s0 = jax.vmap(env.reset)(keys)
    n = state_size(env)
    k = int(action_repeat)

    def body(carry, i):
        s, held = carry
        if k == 1:
            a = policy(params, s.obs)
        else:  # a real branch (scalar predicate): the policy runs once per k steps
            a = jax.lax.cond(i % k == 0, lambda o: policy(params, o).astype(held.dtype),
                             lambda o: held, s.obs)
        s = jax.vmap(env.step)(s, a)
        return (s, a), (s.obs[..., :n], a, s.info["u"], s.reward)

    held0 = jnp.zeros((keys.shape[0], int(env.action_size)), jnp.float32)
    (last, _), (x, a, u, r) = jax.lax.scan(body, (s0, held0), jnp.arange(steps))
    states = jnp.concatenate([s0.obs[None, :, :n], x], axis=0)
    tr = lambda z: jnp.swapaxes(z, 0, 1)
    out = dict(states=tr(states), actions=tr(a), inputs=tr(u), rewards=tr(r))
    if "nonfinite" in last.metrics:
        out["nonfinite"] = last.metrics["nonfinite"]
    return out


def tube_inside(tube, states, times, state_names):
    """[N, T+1] bool: whether states [N, T+1, n] (in `state_names` order) are inside `tube` at
    `times` [T+1] (s)."""
    x = states[..., state_indices(tube.variables, state_names)]
    if tube.shape == "rect":
        lo, hi = tube.at(times)
        return jnp.all((x >= lo) & (x <= hi), axis=-1)
    c, r = tube.at(times)
    return jnp.linalg.norm(x - c, axis=-1) <= r


def input_ratio(input_set, inputs):
    """[N] peak of the physical `inputs` [N, T, m] over the limit of `input_set` (box: per-axis
    half-range about the centre; ball: radius; None: max |u|): <= 1 means the limit held."""
    if input_set is None:
        return jnp.max(jnp.abs(inputs), axis=(-2, -1))
    if getattr(input_set, "kind", "box") == "ball":
        return jnp.max(jnp.linalg.norm(inputs, axis=-1), axis=-1) / float(input_set.radius)
    lo = np.asarray(input_set.low, np.float32)
    hi = np.asarray(input_set.high, np.float32)
    mid, half = 0.5 * (hi + lo), 0.5 * (hi - lo)
    return jnp.max(jnp.abs(inputs - mid) / half, axis=(-2, -1))


# What ``make_evaluator(keep_trajectories=True)`` adds to the per-episode measures.
TRAJECTORY_KEYS = ("states", "actions", "inputs", "rewards")


def make_evaluator(env, policy: Callable, spec, tube=None, *, episodes: int = 1000,
                   until: str = "paper", keep_trajectories: bool = False, action_repeat: int = 1):
    """A jitted ``evaluate(params, key) -> dict`` of per-episode measures (and trajectories), and
    the sample times [T+1]. `env`: the evaluation env (no auto-reset, starts in the initial set);
    `policy(params, obs)`: the action; `spec`: judged by the STL monitor with `until` semantics;
    `tube`: for the tube fraction (None: left out); `episodes`: rollouts per call;
    `keep_trajectories`: also return them; `action_repeat`: the policy's sampling period in env
    steps (``rollout``)."""
    steps = num_steps(env)
    dt = float(env.dt)
    names = tuple(env.state_names)
    spec_vars = tuple(spec.variables)
    idx = state_indices(spec_vars, names)
    times = jnp.arange(steps + 1, dtype=jnp.float32) * dt
    input_set = getattr(env, "input_limit", None)

    def evaluate(params, key):
        keys = jax.random.split(key, episodes)
        tr = rollout(env, policy, params, keys, steps, action_repeat)
        signal = tr["states"][..., idx]
        rob = stl.robustness(spec.formula, signal, dt, variables=spec_vars, until=until, jit=False)
        # An episode is finite only if the NaN guard never had to repair it: the monitor judged
        # the repaired states, so such an episode never counts as satisfied.
        finite = jnp.all(jnp.isfinite(tr["states"]), axis=(-2, -1))
        if "nonfinite" in tr:
            finite = finite & (tr.pop("nonfinite") == 0)
        out = dict(
            robustness=rob,
            satisfied=(rob > 0) & finite,
            input_ratio=input_ratio(input_set, tr["inputs"]),
            finite=finite,
            episode_return=jnp.sum(tr["rewards"], axis=-1),
        )
        if tube is not None:
            out["tube_fraction"] = jnp.mean(tube_inside(tube, tr["states"], times, names), axis=-1)
        if keep_trajectories:
            out.update(tr)
        return out

    return jax.jit(evaluate, compiler_options=compile_options("evaluator", jax.default_backend())), np.asarray(times)


def summarize(res: dict) -> dict:
    """Scalars of an evaluation from `res`, the per-episode arrays of ``make_evaluator``."""
    rob = np.asarray(res["robustness"], np.float64)
    sat = np.asarray(res["satisfied"])
    ratio = np.asarray(res["input_ratio"], np.float64)
    out = {
        "episodes": int(rob.shape[-1]),
        "satisfaction": float(np.mean(sat)),
        "robustness_mean": float(np.mean(rob)),
        "robustness_min": float(np.min(rob)),
        "robustness_max": float(np.max(rob)),
        "input_ratio_max": float(np.max(ratio)),
        "input_limit_kept": bool(np.all(ratio <= 1.0 + 1e-4)),
        "episode_return_mean": float(np.mean(res["episode_return"])),
        "nonfinite_episodes": int(np.sum(~np.asarray(res["finite"]))),
    }
    if "tube_fraction" in res:
        tf = np.asarray(res["tube_fraction"], np.float64)
        out["tube_fraction_mean"] = float(np.mean(tf))
        out["tube_fraction_min"] = float(np.min(tf))
        out["always_in_tube"] = float(np.mean(tf >= 1.0))
    return out
