"""Evaluate a run: ``python -m stt_rl.evaluate RUN_DIR [--episodes N] [--out FILE.npz]
[--checkpoint best|last|ENV_STEPS] [--compile-cache DIR]``.

The run's policy (a checkpoint of RUN_DIR) on N deterministic rollouts from the spec's initial set
over the full horizon, judged by the STL monitor (``stt_rl.evaluator``; the run is rebuilt by
``stt_rl.task`` from RUN_DIR/config.toml, on the tube the run trained on). Writes ``eval.json``,
``eval.md``, figures and an ``.npz`` with states [N,T+1,n], actions [N,T,m], inputs [N,T,m]
(physical), times [T+1], robustness [N].
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Any, Callable, NamedTuple

import jax
import numpy as np

from stt_rl import checkpoint as ckpt
from stt_rl import plot
from stt_rl import task as task_mod
from stt_rl.config import ConfigError
from stt_rl.evaluator import input_ratio, make_evaluator, rollout, summarize, tube_inside  # noqa: F401

__all__ = ["evaluate_run", "main", "make_evaluator", "rollout", "tube_inside", "input_ratio", "summarize"]


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line (``PROG: error: ...; see PROG --help``) with
    exit code 2, as every user error of the CLIs."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}; see {self.prog} --help\n")


def _markdown(summary: dict, title: str) -> str:
    """A markdown table of the scalars of `summary`, under the heading `title`."""
    lines = [f"# {title}", "", "| measure | value |", "|---|---|"]
    for k, v in summary.items():
        if isinstance(v, float):
            v = f"{v:.4g}"
        lines.append(f"| {k} | {v} |")
    return "\n".join(lines) + "\n"


def checkpoint_choice(which) -> str | int:
    """`which` of ``--checkpoint``: "best", "last" (or "latest"), or an env-step count (an
    integer >= 0, returned as int); a ConfigError naming the option otherwise."""
    text = str(which).strip()
    if text in ("best", "last", "latest"):
        return text
    try:
        want = int(text)
    except ValueError:
        raise ConfigError(f"--checkpoint {which}: expected best, last or the env-step count of a "
                          "checkpoint (an integer, as in metrics.csv's env_steps)") from None
    if want < 0:
        raise ConfigError(f"--checkpoint {which}: an env-step count is >= 0")
    return want


def _checkpoint_step(mgr, which):
    """"best", "last", or the env-step count of a checkpoint -> what ``Checkpointer.restore``
    takes (the chunk its step is numbered by)."""
    want = checkpoint_choice(which)
    if isinstance(want, str):
        return want
    have = {}
    for s in mgr.steps():
        try:
            have[int(mgr.meta(s).get("env_steps", -1))] = s
        except (ckpt.CheckpointError, TypeError, ValueError):
            continue  # an unreadable checkpoint holds no env-step count to match
    if want not in have:
        raise ConfigError(f"--checkpoint {which}: no checkpoint at {want} env steps; there are "
                          f"{', '.join(str(k) for k in sorted(have)) or 'none'}")
    return have[want]


def _check_output(option: str, path: str) -> None:
    """A ConfigError naming `option` unless a file can be written at `path` (nothing is left
    behind: an existing file is opened for appending, a new one removed again)."""
    if os.path.isdir(path):
        raise ConfigError(f"{option} {path}: is a directory; expected a file name (.npz)")
    existed = os.path.exists(path)
    try:
        with open(path, "ab"):
            pass
    except OSError as e:
        raise ConfigError(f"{option} {path}: cannot write there: {e.strerror or e}") from None
    if not existed:
        os.remove(path)


class EvalSession(NamedTuple):
    """A run as its training process built it: the task, the trainer, the evaluator (jitted,
    keeping trajectories) with its times, its rollout count, and the final training state with
    its checkpoint's step. ``evaluate_run`` in the same process reuses them instead of building
    the run again (and of restoring that checkpoint)."""

    task: Any
    trainer: Any
    evaluate: Callable
    times: Any
    episodes: int
    state: Any
    step: int


def evaluate_run(run_dir: str, *, episodes: int | None = None, out: str | None = None,
                 checkpoint: str = "best", seed: int | None = None, figures: bool = True,
                 session: EvalSession | None = None) -> dict:
    """Evaluate the policy stored in `run_dir` at `checkpoint` ("best", "last" or an env-step
    count) on `episodes` rollouts (default run.final_eval_episodes) from initial states of rng
    `seed` (default run.seed): writes eval.json, eval.md, figures (`figures`) and the npz (`out`,
    default RUN_DIR/eval.npz); returns the summary. `session`: the run as the training process
    built it (``stt_rl.train.train``'s result), reused where it evaluates as many rollouts."""
    cfg = task_mod.load_config(os.path.join(run_dir, "config.toml"))
    if out is not None:
        if os.path.isdir(out):
            raise ConfigError(f"--out {out}: is a directory; expected a file name (.npz)")
        out = out if out.endswith(".npz") else out + ".npz"  # as numpy names it
        _check_output("--out", out)
    # The checkpoint is found before the run is rebuilt: a run without one fails at once.
    mgr = ckpt.Checkpointer(os.path.join(run_dir, "checkpoints"), cfg.run.keep_checkpoints, create=False)
    try:
        if not mgr.steps():
            raise ConfigError(f"{run_dir}: no checkpoint to evaluate (checkpoints/ holds none); "
                              f"train it first, or --resume {run_dir}")
        which = _checkpoint_step(mgr, checkpoint)
        episodes = int(episodes or cfg.run.final_eval_episodes)
        if session is not None and session.episodes != episodes:
            session = None
        if session is not None:
            task, trainer = session.task, session.trainer
        else:
            task = task_mod.build_task(cfg, run_dir=run_dir)
            trainer = task_mod.build_trainer(cfg, task.train_env)  # the trained state's env pytree
        cfg = task.config  # every default chosen (task.resolve)
        target = {"best": mgr.best_step, "last": mgr.latest_step}.get(which, lambda: which)()
        if session is not None and target == session.step == mgr.latest_step():
            state, step = session.state, session.step  # the checkpoint's state, still in memory
        else:
            state, step = mgr.restore(trainer, which=which)
        step_meta = mgr.meta(step)
    finally:
        mgr.close()
    if session is not None:
        evaluate, times = session.evaluate, session.times
    else:
        evaluate, times = task_mod.build_evaluator(cfg, task, trainer, episodes=episodes, keep_trajectories=True)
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
            plot.evaluation_figures(run_dir, res, times, task, trainer)
        except Exception as e:  # figures must never lose the report
            print(f"warning: figures failed: {type(e).__name__}: {e}", file=sys.stderr)
    return summary


def main(argv=None) -> int:
    """The evaluate CLI on `argv` (default sys.argv[1:]); exit code 0, or 2 on a user error."""
    p = OneLineParser(prog="python -m stt_rl.evaluate", description=__doc__.split("\n\n")[0])
    p.add_argument("run_dir")
    p.add_argument("--episodes", type=int, default=None, help="rollouts (default: run.final_eval_episodes)")
    p.add_argument("--out", default=None, help="trajectories .npz (default: RUN_DIR/eval.npz)")
    p.add_argument("--checkpoint", default="best",
                   help="best, last, or the env-step count of a checkpoint (metrics.csv's env_steps)")
    p.add_argument("--seed", type=int, default=None, help="rng seed of the initial states")
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("--compile-cache", metavar="DIR", default=None,
                   help="JAX's compilation cache folder (default: $JAX_COMPILATION_CACHE_DIR, else "
                        "~/.cache/stt-rl/xla); the run's config only switches it on or off")
    a = p.parse_args(argv)
    if a.episodes is not None and a.episodes < 1:
        p.error(f"--episodes must be >= 1, got {a.episodes}")
    if a.seed is not None and not 0 <= a.seed < 2**32:
        p.error(f"--seed must be in [0, 2**32), got {a.seed}")
    try:
        checkpoint_choice(a.checkpoint)
    except ConfigError as e:
        p.error(str(e))
    if not os.path.isfile(os.path.join(a.run_dir, "config.toml")):
        why = "no such directory" if not os.path.exists(a.run_dir) else (
            "not a directory" if not os.path.isdir(a.run_dir) else "no config.toml")
        print(f"config error: RUN_DIR {a.run_dir}: not a run directory ({why})", file=sys.stderr)
        return 2
    try:
        cfg = task_mod.load_config(os.path.join(a.run_dir, "config.toml"))
        task_mod.use_compile_cache(cfg.run.compile_cache, a.compile_cache)
        s = evaluate_run(a.run_dir, episodes=a.episodes, out=a.out, checkpoint=a.checkpoint,
                         seed=a.seed, figures=not a.no_figures)
    except task_mod.USER_ERRORS as e:
        print(task_mod.error_line(e), file=sys.stderr)
        return 2
    if s["nonfinite_episodes"]:
        print(f"warning: non-finite states in {s['nonfinite_episodes']} of {s['episodes']} rollouts "
              "(the NaN guard repaired them; they count as unsatisfied): check env.dt and the model "
              "parameters", file=sys.stderr)
    print(f"satisfaction {100 * s['satisfaction']:.1f}% over {s['episodes']} rollouts, "
          f"robustness mean {s['robustness_mean']:.4g} (min {s['robustness_min']:.4g}), "
          f"peak input {s['input_ratio_max']:.3f} x limit"
          + (f", in tube {100 * s['tube_fraction_mean']:.1f}% of the time" if "tube_fraction_mean" in s else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
