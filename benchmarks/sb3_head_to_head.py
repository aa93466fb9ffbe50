"""Head-to-head with Stable-Baselines3 SAC (PyTorch, CPU) on our tasks (issue 7 item 3).

Requirements (the [h2h] extra): ``pip install torch==2.13.0 stable-baselines3 gymnasium``
(torch 2.13.0 is the CPU build; tested with stable-baselines3 2.9.2, gymnasium 1.4.0).

    python benchmarks/sb3_head_to_head.py                                # turtlebot + spacecraft configs
    python benchmarks/sb3_head_to_head.py --configs experiments/paper/spacecraft.toml --ours-s 95
    python benchmarks/sb3_head_to_head.py --quick                        # quickstart task, 30 s budget

SB3 gets exactly our task: the env is ``stt_rl.task.build_task(config)``'s training env -- the
same dynamics, tube (loaded or synthesized as our run does), tube reward, time-augmented
observation, horizon, initial set and training aids (``aids.tube_starts``, ``aids.tube_features``)
-- behind a gymnasium wrapper (`stt_rl.gym.GymEnv`), and the network sees the same features as ours
(``sac.obs_offset``/``obs_scale`` and t/t_f, via ``stt_rl.sac.make_features``).
Its SAC takes the config's network widths, learning rate, gamma, tau, batch size, buffer size,
learning starts and initial temperature; the rest is SB3's usual SAC (one env, one gradient step
per env step: ``--n-envs`` and ``--gradient-steps`` change that; torch on one thread, which ran
20x faster than two on this 2-core machine for these small networks: ``--torch-threads``). Every ``--eval-every`` env steps
its deterministic actor (copied into a JAX function) is judged by our evaluator
(``stt_rl.evaluator.make_evaluator``: ``run.eval_episodes`` rollouts, the STL monitor on the spec),
the same judge as our runs. It stops at the first 100% evaluation or when the time budget is spent.

The clock starts before the task is built (tube synthesis, JIT of the env and evaluator, SB3's set
up are in it; the imports of torch and jax are not, a few seconds in SB3's favour). The budget is
``--budget-s``, by default 10x our time to satisfaction (``--ours-s``, else the median of
benchmarks/results/time_to_satisfaction.json for a config of the same name: cold starts, every XLA
compilation in the time), else 600 s. The speedup is also given against our warm-cache time
(time_to_satisfaction_warm.json, where it exists).
Writes benchmarks/results/sb3_head_to_head[_quick].json (or --out).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from pathlib import Path
from typing import Sequence

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
DEFAULT_CONFIGS = ("experiments/paper/turtlebot.toml", "experiments/paper/spacecraft.toml")
QUICK_CONFIG = "experiments/quickstart.toml"
DEFAULT_BUDGET_S = 600.0


def make_gym_env(task_env, features, seed: int = 0):
    """The gymnasium wrapper of our env, now in the package: ``stt_rl.gym.make_gym_env``."""
    _gym()
    from stt_rl.gym import make_gym_env as make  # stt_rl.gym imports gymnasium, an optional extra

    return make(task_env, features, seed)


def _gym():
    try:
        import gymnasium
        import stable_baselines3
        import torch
    except ImportError as e:  # pragma: no cover
        raise SystemExit(f"sb3_head_to_head needs torch, stable-baselines3 and gymnasium: "
                         f"pip install torch==2.13.0 stable-baselines3 gymnasium ({e})")
    return gymnasium, stable_baselines3, torch


def jax_policy_from_sb3(model, features):
    """(policy(params, obs) -> action in [-1, 1], params): SB3's deterministic SAC actor in JAX."""
    import jax.numpy as jnp
    import torch

    actor = model.actor
    layers = []
    for m in actor.latent_pi:
        if isinstance(m, torch.nn.Linear):
            layers.append("linear")
        elif isinstance(m, torch.nn.ReLU):
            layers.append("relu")
        else:
            raise TypeError(f"unexpected layer {m} in SB3's actor")

    def params():
        lin = [m for m in actor.latent_pi if isinstance(m, torch.nn.Linear)] + [actor.mu]
        return [(jnp.asarray(m.weight.detach().cpu().numpy()), jnp.asarray(m.bias.detach().cpu().numpy()))
                for m in lin]

    def policy(p, obs):
        x = features(obs)
        i = 0
        for kind in layers:
            if kind == "linear":
                w, b = p[i]
                x = x @ w.T + b
                i += 1
            else:
                x = jnp.maximum(x, 0.0)
        w, b = p[i]
        return jnp.tanh(x @ w.T + b)

    return policy, params


def ours_time(config: str, which: str = "cold") -> float | None:
    """Our median time to satisfaction for a config of this name, from the committed
    time_to_satisfaction.json (cold: every compilation in the time) or _warm.json (the compile
    cache filled by an earlier run)."""
    path = HERE / "results" / ("time_to_satisfaction.json" if which == "cold" else "time_to_satisfaction_warm.json")
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
    except ValueError:
        return None
    for row in data.get("configs", []):
        if row.get("name") == Path(config).stem and row.get("median_s"):
            return float(row["median_s"])
    return None


def run(config: str, *, overrides: Sequence[str], seed: int, budget_s: float, eval_every: int | None,
        eval_episodes: int | None, n_envs: int, gradient_steps: int, learning_starts: int | None,
        torch_threads: int = 1) -> dict:
    import jax

    _, sb3, torch = _gym()
    # torch loads its optimizer machinery lazily (seconds): a one-time import, kept off the clock as
    # jax's and torch's own imports are
    torch.optim.Adam([torch.zeros(1, requires_grad=True)])
    t0 = time.time()
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv

    from stt_rl import task as task_mod
    from stt_rl.evaluator import make_evaluator, summarize
    from stt_rl.sac import make_features

    torch.set_num_threads(torch_threads)
    torch.manual_seed(seed)
    cfg = task_mod.load_config(config, list(overrides) + [f"run.seed={seed}"])
    task = task_mod.build_task(cfg)
    cfg = task.config  # every default chosen (task.resolve)
    features = make_features(cfg.sac, len(task.env.state_names))
    Gym = make_gym_env(task.train_env, features, seed)  # the training starts ours gets (aids.tube_starts)
    venv = DummyVecEnv([(lambda i=i: _seeded(Gym, seed * 1000 + i)) for i in range(n_envs)])
    s = cfg.sac
    model = sb3.SAC(
        "MlpPolicy", venv, learning_rate=s.learning_rate, buffer_size=int(s.buffer_size),
        learning_starts=int(learning_starts if learning_starts is not None else s.learning_starts),
        batch_size=int(s.batch_size), tau=s.tau, gamma=s.gamma, train_freq=1, gradient_steps=gradient_steps,
        ent_coef=f"auto_{s.init_alpha}", target_entropy="auto" if s.target_entropy is None else s.target_entropy,
        policy_kwargs=dict(net_arch=list(s.hidden_sizes)), seed=seed, device="cpu", verbose=0,
    )
    policy, get_params = jax_policy_from_sb3(model, lambda o: o)  # obs fed to SB3 are features already
    ev_episodes = int(eval_episodes or cfg.run.eval_episodes)
    evaluate, _ = make_evaluator(task.env, lambda p, obs: policy(p, features(obs)), task.spec, task.tube,
                                 episodes=ev_episodes, until=cfg.spec.until)
    every = int(eval_every or cfg.run.eval_every)
    every = max(every // n_envs, 1) * n_envs
    evals: list[dict] = []
    state = {"reached": None}

    class Judge(BaseCallback):
        def _on_step(self) -> bool:
            steps = self.num_timesteps
            over = time.time() - t0 >= budget_s
            if steps % every and not over:
                return True
            key = jax.random.fold_in(jax.random.PRNGKey(seed), steps)
            sm = summarize(jax.device_get(evaluate(get_params(), key)))
            row = {"env_steps": int(steps), "wall_time_s": time.time() - t0,
                   **{k: sm[k] for k in ("satisfaction", "robustness_mean", "robustness_min", "input_ratio_max")},
                   "tube_fraction": sm.get("tube_fraction_mean")}
            evals.append(row)
            print(f"  sb3 {Path(config).stem} seed {seed}: {steps:,} steps, {row['wall_time_s']:.1f} s, "
                  f"satisfaction {100 * row['satisfaction']:.1f}%", file=sys.stderr, flush=True)
            if row["satisfaction"] >= 1.0:
                state["reached"] = row
                return False
            return not over

    total = int(cfg.run.total_steps) * 100  # the budget, not the step count, ends the run
    model.learn(total_timesteps=total, callback=Judge())
    wall = time.time() - t0
    last = evals[-1] if evals else None
    return {
        "seed": seed, "reached": state["reached"] is not None,
        "time_to_satisfaction_s": state["reached"]["wall_time_s"] if state["reached"] else None,
        "env_steps_at_satisfaction": state["reached"]["env_steps"] if state["reached"] else None,
        "final_satisfaction": last["satisfaction"] if last else None,
        "best_satisfaction": max((e["satisfaction"] for e in evals), default=None),
        "env_steps": int(model.num_timesteps), "wall_s": wall,
        "env_steps_per_s": model.num_timesteps / wall if wall > 0 else None,
        "gradient_steps": int(getattr(model, "_n_updates", 0)),
        "evaluations": evals,
    }


def _seeded(Gym, s):
    env = Gym()
    env.reset(seed=s)
    return env


def main(argv: Sequence[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    p.add_argument("--configs", default="", help=f"comma list of experiment configs (default: {', '.join(DEFAULT_CONFIGS)})")
    p.add_argument("--quick", action="store_true", help=f"{QUICK_CONFIG}, 30 s budget, small evaluations (smoke)")
    p.add_argument("--seeds", default="0", help="comma list of seeds")
    p.add_argument("--budget-s", type=float, default=None, help="SB3's wall-clock budget per run")
    p.add_argument("--ours-s", type=float, default=None, help="our time to satisfaction; the budget is 10x it")
    p.add_argument("--eval-every", type=int, default=None, help="env steps between evaluations (default run.eval_every)")
    p.add_argument("--eval-episodes", type=int, default=None, help="rollouts per evaluation (default run.eval_episodes)")
    p.add_argument("--n-envs", type=int, default=1, help="SB3 environments (DummyVecEnv)")
    p.add_argument("--gradient-steps", type=int, default=1, help="SB3 gradient steps per env step")
    p.add_argument("--learning-starts", type=int, default=None, help="default: the config's sac.learning_starts")
    p.add_argument("--torch-threads", type=int, default=1,
                   help="torch intra-op threads (1: fastest for these small networks; 2 ran 20x slower here)")
    p.add_argument("--override", action="append", default=[], metavar="KEY=VALUE", help="config override (repeatable)")
    p.add_argument("--out", default=None)
    a = p.parse_args(argv)
    if a.quick:
        configs = [c for c in a.configs.split(",") if c] or [QUICK_CONFIG]
    else:
        configs = [c for c in a.configs.split(",") if c] or [c for c in DEFAULT_CONFIGS if (ROOT / c).is_file()]
        if not configs:
            p.error(f"none of {DEFAULT_CONFIGS} exists yet: pass --configs")
    configs = [str(ROOT / c) if not os.path.isabs(c) and not os.path.exists(c) else c for c in configs]
    seeds = [int(s) for s in a.seeds.split(",") if s]
    _, sb3, torch = _gym()
    import gymnasium
    import jax

    rows = []
    for c in configs:
        ours = a.ours_s if a.ours_s is not None else ours_time(c)
        ours_warm = None if a.ours_s is not None else ours_time(c, "warm")
        budget = a.budget_s if a.budget_s is not None else (30.0 if a.quick else
                                                            (10.0 * ours if ours else DEFAULT_BUDGET_S))
        runs = []
        for s in seeds:
            r = run(c, overrides=a.override, seed=s, budget_s=budget,
                    eval_every=a.eval_every or (1000 if a.quick else None),
                    eval_episodes=a.eval_episodes or (64 if a.quick else None), n_envs=a.n_envs,
                    gradient_steps=a.gradient_steps, torch_threads=a.torch_threads,
                    learning_starts=a.learning_starts if a.learning_starts is not None else (500 if a.quick else None))
            runs.append(r)
            print(f"{Path(c).stem} seed {s}: SB3 " + (f"reached 100% at {r['time_to_satisfaction_s']:.1f} s"
                                                      if r["reached"] else
                                                      f"at {100 * (r['final_satisfaction'] or 0):.1f}% after "
                                                      f"{r['wall_s']:.1f} s (budget {budget:.0f} s)")
                  + f", {r['env_steps']:,} env steps ({r['env_steps_per_s']:.0f}/s)", file=sys.stderr)
        times = [r["time_to_satisfaction_s"] for r in runs]
        med = float(np.median([t if t is not None else math.inf for t in times]))
        rows.append({
            "config": os.path.relpath(c, ROOT), "name": Path(c).stem, "budget_s": budget, "ours_s": ours,
            "sb3_reached": sum(r["reached"] for r in runs), "seeds": len(runs),
            "sb3_median_time_to_satisfaction_s": med if math.isfinite(med) else None,
            "sb3_final_satisfaction_median": float(np.median([r["final_satisfaction"] or 0.0 for r in runs])),
            "speedup_ours_vs_sb3": (med / ours) if ours and math.isfinite(med) else None,
            "speedup_lower_bound": (budget / ours) if ours and not math.isfinite(med) else None,
            "ours_warm_s": ours_warm,
            "speedup_warm": (med / ours_warm) if ours_warm and math.isfinite(med) else None,
            "runs": runs,
        })
    result = {
        "benchmark": "sb3_head_to_head", "quick": a.quick, "time": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "machine": {"host": platform.node(), "cpu_count": os.cpu_count(), "platform": platform.platform(),
                    "loadavg": list(os.getloadavg()) if hasattr(os, "getloadavg") else None},
        "versions": {"torch": torch.__version__, "stable_baselines3": sb3.__version__,
                     "gymnasium": gymnasium.__version__, "jax": jax.__version__},
        "settings": {"n_envs": a.n_envs, "gradient_steps": a.gradient_steps, "torch_threads": a.torch_threads,
                 "overrides": a.override},
        "summary": {r["name"]: (f"SB3 100% in {r['sb3_median_time_to_satisfaction_s']:.1f} s"
                                if r["sb3_median_time_to_satisfaction_s"] is not None else
                                f"SB3 {100 * r['sb3_final_satisfaction_median']:.1f}% after {r['budget_s']:.0f} s")
                    + (f" vs ours {r['ours_s']:.1f} s" if r["ours_s"] else "")
                    + (f" ({r['ours_warm_s']:.1f} s with a warm compile cache)" if r["ours_warm_s"] else "")
                    for r in rows},
        "configs": rows,
    }
    out = Path(a.out) if a.out else HERE / "results" / f"sb3_head_to_head{'_quick' if a.quick else ''}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1) + "\n")
    for name, line in result["summary"].items():
        print(f"{name}: {line}")
    print(f"wrote {out}", file=sys.stderr)
    return result


if __name__ == "__main__":
    main()
