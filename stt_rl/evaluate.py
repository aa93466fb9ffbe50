"""Evaluation: deterministic rollouts of a policy, judged by the STL monitor on the spec.

    python -m stt_rl.evaluate RUN_DIR [--episodes N] [--out FILE.npz] [--checkpoint best|last|STEP]

N rollouts of the policy mean from random initial states (the env draws them from the spec's
initial set), over the full horizon, without auto-reset, as one jitted ``lax.scan``. For each: the
robustness of the *spec* on the states (``stt_rl.stl.robustness``; the tube never judges), whether
it is satisfied (robustness > 0), the fraction of samples inside the tube, and the peak input
against its limit (box: max_i |u_i - mid_i| / half_i; ball: ||u||_2 / radius; <= 1 keeps the limit).
Writes ``eval.json``, ``eval.md``, figures and an ``.npz`` with states [N,T+1,n], actions [N,T,m],
inputs [N,T,m] (physical), times [T+1], robustness [N].
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["make_evaluator", "rollout", "tube_inside", "input_ratio", "summarize", "evaluate_run", "main"]


def num_steps(env) -> int:
    n = getattr(env, "num_steps", None)
    return int(n) if n is not None else int(round(float(env.horizon) / float(env.dt)))


def state_size(env) -> int:
    return len(env.state_names)


def rollout(env, policy: Callable, params, keys, steps: int, action_repeat: int = 1):
    """Deterministic rollouts, one per key: dict of states/actions/inputs/rewards, episode-major.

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
    _, (x, a, u, r) = jax.lax.scan(body, (s0, held0), jnp.arange(steps))
    states = jnp.concatenate([s0.obs[None, :, :n], x], axis=0)
    tr = lambda z: jnp.swapaxes(z, 0, 1)
    return dict(states=tr(states), actions=tr(a), inputs=tr(u), rewards=tr(r))


def _indices(names, state_names):
    missing = [v for v in names if v not in state_names]
    if missing:
        raise ValueError(f"variables {missing} are not in the env's state {tuple(state_names)}")
    return np.asarray([list(state_names).index(v) for v in names])


def tube_inside(tube, states, times, state_names):
    """[N, T+1] bool: the state is inside the tube at each sample."""
    x = states[..., _indices(tube.variables, state_names)]
    if tube.shape == "rect":
        lo, hi = tube.at(times)
        return jnp.all((x >= lo) & (x <= hi), axis=-1)
    c, r = tube.at(times)
    return jnp.linalg.norm(x - c, axis=-1) <= r


def input_ratio(input_set, inputs):
    """[N] peak input over its limit: <= 1 means the limit held at every step."""
    if input_set is None:
        return jnp.max(jnp.abs(inputs), axis=(-2, -1))
    if getattr(input_set, "kind", "box") == "ball":
        return jnp.max(jnp.linalg.norm(inputs, axis=-1), axis=-1) / float(input_set.radius)
    lo = np.asarray(input_set.low, np.float32)
    hi = np.asarray(input_set.high, np.float32)
    mid, half = 0.5 * (hi + lo), 0.5 * (hi - lo)
    return jnp.max(jnp.abs(inputs - mid) / half, axis=(-2, -1))


def make_evaluator(env, policy: Callable, spec, tube=None, *, episodes: int = 1000,
                   until: str = "paper", keep_trajectories: bool = False, action_repeat: int = 1):
    """A jitted ``evaluate(params, key) -> dict`` of per-episode measures (and trajectories).
    ``action_repeat``: the policy's sampling period in env steps (``rollout``)."""
    from stt_rl import stl

    steps = num_steps(env)
    dt = float(env.dt)
    names = tuple(env.state_names)
    spec_vars = tuple(spec.variables)
    idx = _indices(spec_vars, names)
    times = jnp.arange(steps + 1, dtype=jnp.float32) * dt
    input_set = getattr(env, "input_limit", None)

    def evaluate(params, key):
        keys = jax.random.split(key, episodes)
        tr = rollout(env, policy, params, keys, steps, action_repeat)
        signal = tr["states"][..., idx]
        rob = stl.robustness(spec.formula, signal, dt, variables=spec_vars, until=until, jit=False)
        out = dict(
            robustness=rob,
            satisfied=rob > 0,
            input_ratio=input_ratio(input_set, tr["inputs"]),
            finite=jnp.all(jnp.isfinite(tr["states"]), axis=(-2, -1)),
            episode_return=jnp.sum(tr["rewards"], axis=-1),
        )
        if tube is not None:
            out["tube_fraction"] = jnp.mean(tube_inside(tube, tr["states"], times, names), axis=-1)
        if keep_trajectories:
            out.update(tr)
        return out

    return jax.jit(evaluate), np.asarray(times)


def summarize(res: dict) -> dict:
    """Scalars of an evaluation (the per-episode arrays of ``make_evaluator``)."""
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


def _markdown(summary: dict, title: str) -> str:
    lines = [f"# {title}", "", "| measure | value |", "|---|---|"]
    for k, v in summary.items():
        if isinstance(v, float):
            v = f"{v:.4g}"
        lines.append(f"| {k} | {v} |")
    return "\n".join(lines) + "\n"


def evaluate_run(run_dir: str, *, episodes: int | None = None, out: str | None = None,
                 checkpoint: str = "best", seed: int | None = None, figures: bool = True) -> dict:
    """Evaluate the policy stored in ``run_dir``: writes eval.json, eval.md, figures, the npz."""
    from stt_rl import checkpoint as ckpt
    from stt_rl import config as config_mod
    from stt_rl.train import build_task, build_trainer

    cfg = config_mod.load(os.path.join(run_dir, "config.toml"))
    task = build_task(cfg, run_dir=run_dir)
    trainer = build_trainer(cfg, task.train_env, task.tube)  # the trained state's env pytree
    mgr = ckpt.Checkpointer(os.path.join(run_dir, "checkpoints"), cfg.run.keep_checkpoints)
    state, step = mgr.restore(trainer, which=checkpoint)
    step_meta = mgr.meta(step)
    mgr.close()
    episodes = int(episodes or cfg.run.final_eval_episodes)
    evaluate, times = make_evaluator(task.env, trainer.policy, task.spec, task.tube,
                                     episodes=episodes, until=cfg.spec.until, keep_trajectories=True,
                                     action_repeat=trainer.action_repeat)
    key = jax.random.PRNGKey(cfg.run.seed if seed is None else seed)
    key = jax.random.fold_in(key, 0x5EED)
    summaries = []
    results = []
    for s in range(trainer.num_seeds):
        res = jax.device_get(evaluate(trainer.seed_params(state, s), key))
        results.append(res)
        summaries.append(summarize(res))
    summary = dict(summaries[0])
    summary.update(run_dir=os.path.abspath(run_dir), checkpoint=checkpoint,
                   checkpoint_env_steps=int(step_meta.get("env_steps", step)),
                   checkpoint_eval_satisfaction=step_meta.get("eval_satisfaction"),
                   env=cfg.env.name, backend=cfg.env.backend, reward=cfg.reward.kind,
                   time_aware=cfg.sac.time_aware)
    if trainer.num_seeds > 1:
        summary["per_seed"] = summaries
    with open(os.path.join(run_dir, "eval.json"), "w") as f:
        json.dump(summary, f, indent=1)
    with open(os.path.join(run_dir, "eval.md"), "w") as f:
        f.write(_markdown({k: v for k, v in summary.items() if k != "per_seed"},
                          f"Evaluation of {os.path.basename(os.path.abspath(run_dir))}"))
    res = results[0]
    npz = out or os.path.join(run_dir, "eval.npz")
    np.savez_compressed(
        npz, states=res["states"], actions=res["actions"], inputs=res["inputs"], times=times,
        robustness=res["robustness"], satisfied=res["satisfied"],
        tube_fraction=res.get("tube_fraction", np.zeros(0)), input_ratio=res["input_ratio"],
    )
    if figures:
        try:
            from stt_rl import plot
            plot.evaluation_figures(run_dir, res, times, task, trainer)
        except Exception as e:  # figures must never lose the report
            print(f"warning: figures failed: {type(e).__name__}: {e}", file=sys.stderr)
    return summary


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m stt_rl.evaluate", description=__doc__.split("\n\n")[0])
    p.add_argument("run_dir")
    p.add_argument("--episodes", type=int, default=None, help="rollouts (default: run.final_eval_episodes)")
    p.add_argument("--out", default=None, help="trajectories .npz (default: RUN_DIR/eval.npz)")
    p.add_argument("--checkpoint", default="best", help="best, last, or an env-step count")
    p.add_argument("--seed", type=int, default=None, help="rng seed of the initial states")
    p.add_argument("--no-figures", action="store_true")
    a = p.parse_args(argv)
    from stt_rl import config as config_mod
    from stt_rl.train import use_compile_cache

    try:  # the run's compile cache: what its final evaluation compiled loads from there
        use_compile_cache(config_mod.load(os.path.join(a.run_dir, "config.toml")).run.compile_cache)
    except config_mod.ConfigError as e:
        print(f"config error: {e}", file=sys.stderr)
        return 2
    s = evaluate_run(a.run_dir, episodes=a.episodes, out=a.out, checkpoint=a.checkpoint,
                     seed=a.seed, figures=not a.no_figures)
    print(f"satisfaction {100 * s['satisfaction']:.1f}% over {s['episodes']} rollouts, "
          f"robustness mean {s['robustness_mean']:.4g} (min {s['robustness_min']:.4g}), "
          f"peak input {s['input_ratio_max']:.3f} x limit"
          + (f", in tube {100 * s['tube_fraction_mean']:.1f}% of the time" if "tube_fraction_mean" in s else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
