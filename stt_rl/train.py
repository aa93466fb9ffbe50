"""Train a time-aware SAC policy for an STL spec: ``python -m stt_rl.train CONFIG [key=value ...]``.

    python -m stt_rl.train experiments/quickstart.toml sac.num_envs=256 run.seed=3
    python -m stt_rl.train --resume runs/quickstart           # continue from the last checkpoint

Synthesizes (or loads) the tube, builds the environment with the chosen reward, and trains in
jitted chunks of ``run.log_every`` transitions (default ``run.eval_every``). The run directory gets
the resolved ``config.toml``, ``tube.json``, ``metrics.csv``, TensorBoard events (``tb/``), orbax
checkpoints (``checkpoints/``: the last ``run.keep_checkpoints`` and the best), and at the end
``eval.json``/``eval.md``/``eval.npz`` and figures from a final evaluation of the best checkpoint.

Resuming restores everything (parameters, optimizer states, buffer, env states, rng keys,
counters) and truncates ``metrics.csv`` to the checkpoint, so the rows that follow are the same
as those of an uninterrupted run (up to the wall-clock columns).
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import os
import sys
import time
import tomllib
import types
from concurrent.futures import ThreadPoolExecutor
from typing import Any, NamedTuple

T_START = time.time()

import jax
import jax.numpy as jnp
import numpy as np

from stt_rl import config as config_mod

__all__ = ["Task", "build_task", "build_trainer", "load_spec", "train", "main", "METRIC_COLUMNS"]

METRIC_COLUMNS = (
    "env_steps", "wall_time_s", "eval_satisfaction", "eval_robustness_mean", "eval_robustness_min",
    "eval_tube_fraction", "eval_input_ratio_max", "critic_loss", "actor_loss", "alpha_loss",
    "alpha", "q_mean", "entropy", "reward_mean", "episode_return", "episodes", "updates",
    "steps_per_s", "updates_per_s",
)
WALL_COLUMNS = ("wall_time_s", "steps_per_s", "updates_per_s")
# seeds.csv (sac.num_seeds > 1): one row per seed and evaluation
SEED_COLUMNS = ("env_steps", "wall_time_s", "seed", "eval_satisfaction", "eval_robustness_mean",
                "eval_robustness_min")


class Task(NamedTuple):
    """The spec, its tube, the evaluation env (starts in the initial set) and the training env
    (the same, or with ``sac.tube_starts`` its starts spread along the tube)."""

    spec: Any
    tube: Any
    env: Any
    train_env: Any = None


def load_spec(path: str):
    """A Spec from a spec TOML (stt_rl.stl.load_spec when present, else a local reader)."""
    from stt_rl import stl

    if hasattr(stl, "load_spec"):
        return stl.load_spec(path)
    # Local fallback with the Spec fields of docs/INTERNALS.md.
    with open(path, "rb") as f:
        d = tomllib.load(f)["spec"]
    regions = {}
    for name, r in d.get("regions", {}).items():
        if "center" in r:
            regions[name] = stl.Ball(tuple((k, float(v)) for k, v in r["center"].items()), float(r["radius"]))
        else:
            regions[name] = stl.Box(tuple((k, float(v[0]), float(v[1])) for k, v in r.items()))
    variables = tuple(d["variables"])
    formula = stl.parse(d["formula"], variables=variables, regions=regions)
    initial = {k: (float(v[0]), float(v[1])) for k, v in d.get("initial", {}).items()}
    return types.SimpleNamespace(variables=variables, horizon=float(d.get("horizon", formula.horizon)),
                                 formula=formula, regions=regions, initial=initial,
                                 text=d["formula"], source=str(path))


def spec_of(cfg):
    """The run's Spec: inline ([spec] formula, variables, ...) or from spec.path."""
    from stt_rl import stl

    if cfg.spec.formula:
        if cfg.spec.path:
            raise config_mod.ConfigError("give either spec.path or an inline spec.formula, not both")
        d = {"variables": list(cfg.spec.variables), "horizon": cfg.spec.horizon,
             "formula": cfg.spec.formula, "regions": cfg.spec.regions, "initial": cfg.spec.initial}
        return stl.spec_from_dict({k: v for k, v in d.items() if v is not None}, text=cfg.spec.formula)
    if not cfg.spec.path:
        raise config_mod.ConfigError("the config needs a spec: spec.path (a spec TOML) or spec.formula")
    if not os.path.isfile(cfg.spec.path):
        raise config_mod.ConfigError(f"spec.path: no such file: {cfg.spec.path}")
    return load_spec(cfg.spec.path)


def _tube(cfg, spec, run_dir):
    from stt_rl import tubes

    saved = os.path.join(run_dir, "tube.json") if run_dir else None
    if saved and os.path.exists(saved):
        return tubes.load(saved)  # resume/evaluate: exactly the tube the run trained on
    if cfg.tube.path:
        if not os.path.isfile(cfg.tube.path):
            raise config_mod.ConfigError(f"tube.path: no such file: {cfg.tube.path}")
        tube = tubes.load(cfg.tube.path)
    else:
        import envs

        kw = dict(cfg.tube.options)
        if "dt" not in kw:  # the tube's guarantee holds at the env's sampling period
            env_kw = {k: v for k, v in cfg.env.overrides.items() if k in ("dt",)}
            kw["dt"] = float(cfg.env.dt if cfg.env.dt is not None else envs.config(cfg.env.name, **env_kw).dt)
        for k in ("basis", "degree"):
            v = getattr(cfg.tube, k)
            if v is not None:
                kw[k] = v
        t0 = time.time()
        tube = tubes.synthesize(spec, shape=cfg.tube.shape, **kw)
        print(f"tube: synthesized {tube!r} in {time.time() - t0:.1f} s", file=sys.stderr)
    if saved:
        tube.save(saved)
    return tube


def build_task(cfg, run_dir: str | None = None) -> Task:
    """Spec, tube and the training/evaluation env (no auto-reset: the trainer resets)."""
    import envs
    from stt_rl import reward

    spec = spec_of(cfg)
    tube = _tube(cfg, spec, run_dir)
    kw = dict(auto_reset=False, time_feature=True, horizon=float(spec.horizon))
    if spec.initial:
        kw["initial"] = {k: tuple(v) for k, v in spec.initial.items()}
    if cfg.env.dt is not None:
        kw["dt"] = cfg.env.dt
    kw.update(reward.env_overrides(cfg.reward, tube))
    kw.update(cfg.env.overrides)
    env = reward.wrap(envs.make(cfg.env.name, backend=cfg.env.backend, **kw), cfg.reward, spec,
                      cfg.spec.until)
    train_env = env
    for key in ("tube_starts_rates", "tube_starts_window"):
        if getattr(cfg.sac, key) and not cfg.sac.tube_starts > 0:
            raise config_mod.ConfigError(f"sac.{key} needs sac.tube_starts > 0 (it shapes the tube starts)")
    if cfg.sac.tube_starts > 0:
        if cfg.reward.kind == "sparse":
            raise config_mod.ConfigError(
                "sac.tube_starts needs a history-free reward: reward.kind = 'sparse' scores the whole "
                "episode from t = 0")
        try:
            starts = envs.make(cfg.env.name, backend=cfg.env.backend, tube_starts=cfg.sac.tube_starts,
                               tube_starts_shrink=cfg.sac.tube_starts_shrink,
                               tube_starts_rates=cfg.sac.tube_starts_rates,
                               tube_starts_window=cfg.sac.tube_starts_window, start_tube=tube, **kw)
        except ValueError as e:
            raise config_mod.ConfigError(f"sac.tube_starts: {e}") from None
        train_env = reward.wrap(starts, cfg.reward, spec, cfg.spec.until)
    if cfg.sac.train_episode_length:
        from envs.wrappers import TrainingEpisodeLimit
        L = cfg.sac.train_episode_length
        if not L > 0:
            raise config_mod.ConfigError(f"sac.train_episode_length must be > 0 seconds (0: off), got {L}")
        if cfg.reward.kind == "sparse":
            raise config_mod.ConfigError(
                "sac.train_episode_length needs a history-free reward: reward.kind = 'sparse' pays only "
                "at the horizon, which a shortened episode does not reach")
        train_env = TrainingEpisodeLimit(train_env, max(1, int(round(L / float(env.dt)))))
    return Task(spec, tube, env, train_env)


def build_trainer(cfg, env, tube=None):
    from stt_rl import sac

    try:
        return sac.make_train(cfg, env, tube=tube)
    except ValueError as e:
        if "sac." in str(e):
            raise config_mod.ConfigError(str(e)) from None
        raise


# --------------------------------------------------------------------------- metrics file


def _read_rows(path):
    if not os.path.exists(path):
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _truncate_metrics(path, env_steps: int, columns=METRIC_COLUMNS):
    rows = [r for r in _read_rows(path) if int(float(r["env_steps"])) <= env_steps]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns)
        w.writeheader()
        w.writerows(rows)


def _fmt(v):
    if v is None:
        return ""
    if isinstance(v, float):
        return "" if math.isnan(v) else repr(v)
    return str(v)


def _eta(seconds):
    if not math.isfinite(seconds):
        return "?"
    seconds = int(seconds)
    return f"{seconds // 3600}h{seconds % 3600 // 60:02d}m" if seconds >= 3600 else f"{seconds // 60}m{seconds % 60:02d}s"


# --------------------------------------------------------------------------- training


def _eval_key(seed: int, env_steps: int):
    # From the step alone: the same evaluation whether the run was resumed or not.
    return jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(seed), 0xE7A1), env_steps)


def _import_tensorboard():
    from tensorboardX import SummaryWriter
    return SummaryWriter


def train(cfg, run_dir: str, *, resume: bool = False, t_start: float | None = None) -> dict:
    from stt_rl import checkpoint as ckpt
    from stt_rl.evaluate import make_evaluator, summarize

    t_start = T_START if t_start is None else t_start
    os.makedirs(run_dir, exist_ok=True)
    cfg_path = os.path.join(run_dir, "config.toml")
    lead = jax.process_index() == 0  # multi-host: one process writes the files, all checkpoint
    if not resume and lead:
        with open(cfg_path, "w") as f:
            f.write(config_mod.dumps(cfg))
    # TensorBoard's import (~0.2-1.3 s) runs in a thread, under the tube synthesis and the XLA
    # compilations (which release the GIL); the writer is first needed after the first chunk.
    tb_pool = tb_import = None
    if cfg.run.tensorboard and lead:
        tb_pool = ThreadPoolExecutor(1, thread_name_prefix="stt-rl-tensorboard")
        tb_import = tb_pool.submit(_import_tensorboard)
    task = build_task(cfg, run_dir)
    trainer = build_trainer(cfg, task.train_env, task.tube)
    N = cfg.sac.num_envs
    per_chunk = trainer.env_steps_per_chunk
    eval_every_chunks = max(1, math.ceil(cfg.run.eval_every / per_chunk))
    total_chunks = max(1, math.ceil(cfg.run.total_steps / per_chunk))
    evaluate, _ = make_evaluator(task.env, trainer.policy, task.spec, task.tube,
                                 episodes=cfg.run.eval_episodes, until=cfg.spec.until,
                                 action_repeat=trainer.action_repeat)
    mgr = ckpt.Checkpointer(os.path.join(run_dir, "checkpoints"), cfg.run.keep_checkpoints)
    metrics_path = os.path.join(run_dir, "metrics.csv")
    seeds_path = os.path.join(run_dir, "seeds.csv") if trainer.num_seeds > 1 else None

    wall_offset = 0.0
    if resume:
        state, step = mgr.restore(trainer, which="last")
        meta = mgr.meta(step)
        chunk = int(meta["chunk"])
        wall_offset = float(meta.get("wall_time_s") or 0.0)
        if lead:
            _truncate_metrics(metrics_path, chunk * per_chunk)
            if seeds_path and os.path.exists(seeds_path):
                _truncate_metrics(seeds_path, chunk * per_chunk, SEED_COLUMNS)
        print(f"resumed {run_dir} at {chunk * per_chunk:,} env steps", file=sys.stderr)
        last_sat = meta.get("eval_satisfaction")
    else:
        state = trainer.init(jax.random.PRNGKey(cfg.run.seed))
        chunk = 0
        if lead:
            with open(metrics_path, "w", newline="") as f:
                csv.DictWriter(f, fieldnames=METRIC_COLUMNS).writeheader()
            if seeds_path:
                with open(seeds_path, "w", newline="") as f:
                    csv.DictWriter(f, fieldnames=SEED_COLUMNS).writeheader()
        last_sat = None

    writer = None

    t_run = time.time()
    wall = lambda: wall_offset + time.time() - t_start
    t_prev, upd_prev, chunk_start = time.time(), None, chunk
    reached = False
    while chunk < total_chunks:
        state, m = trainer.train_chunk(state)
        chunk += 1
        env_steps = chunk * per_chunk
        m = {k: float(np.mean(np.asarray(v))) for k, v in jax.device_get(m).items()}
        now = time.time()
        dt_chunk = max(now - t_prev, 1e-9)
        t_prev = now
        updates = m["updates"]
        row = {k: m.get(k) for k in METRIC_COLUMNS}
        row["env_steps"] = env_steps
        row["steps_per_s"] = per_chunk / dt_chunk
        row["updates_per_s"] = (updates - upd_prev) / dt_chunk if upd_prev is not None else (
            cfg.sac.updates_per_step * trainer.chunk_iterations / dt_chunk if updates > 0 else 0.0)
        upd_prev = updates
        is_eval = chunk % eval_every_chunks == 0 or chunk == total_chunks
        meta = {"chunk": chunk, "env_steps": env_steps}
        if is_eval:
            sums = [summarize(jax.device_get(evaluate(trainer.seed_params(state, s),
                                                       _eval_key(cfg.run.seed, env_steps))))
                    for s in range(trainer.num_seeds)]
            ev = {k: float(np.mean([s[k] for s in sums])) for k in
                  ("satisfaction", "robustness_mean", "robustness_min", "input_ratio_max")}
            ev["tube_fraction"] = float(np.mean([s.get("tube_fraction_mean", math.nan) for s in sums]))
            sat_all = min(s["satisfaction"] for s in sums)
            row.update(eval_satisfaction=ev["satisfaction"], eval_robustness_mean=ev["robustness_mean"],
                       eval_robustness_min=ev["robustness_min"], eval_tube_fraction=ev["tube_fraction"],
                       eval_input_ratio_max=ev["input_ratio_max"])
            last_sat = ev["satisfaction"]
            reached = sat_all >= 1.0
        row["wall_time_s"] = wall()
        if lead:
            with open(metrics_path, "a", newline="") as f:
                csv.DictWriter(f, fieldnames=METRIC_COLUMNS).writerow({k: _fmt(row[k]) for k in METRIC_COLUMNS})
            if seeds_path and is_eval:  # seed i is run.seed + i
                with open(seeds_path, "a", newline="") as f:
                    w = csv.DictWriter(f, fieldnames=SEED_COLUMNS)
                    for i, sm in enumerate(sums):
                        w.writerow({"env_steps": env_steps, "wall_time_s": _fmt(row["wall_time_s"]),
                                    "seed": cfg.run.seed + i, "eval_satisfaction": _fmt(float(sm["satisfaction"])),
                                    "eval_robustness_mean": _fmt(float(sm["robustness_mean"])),
                                    "eval_robustness_min": _fmt(float(sm["robustness_min"]))})
        if tb_import is not None and writer is None:
            writer = tb_import.result()(os.path.join(run_dir, "tb"),
                                        purge_step=chunk_start * per_chunk if resume else None)
        if writer is not None:
            for k in METRIC_COLUMNS[1:]:
                v = row.get(k)
                if v is not None and not (isinstance(v, float) and math.isnan(v)):
                    writer.add_scalar(k, v, env_steps)
            writer.flush()
        # The row goes first: a kill between the two leaves a row past the last checkpoint, which
        # --resume truncates; the other order could lose the checkpoint's own row.
        if is_eval:
            meta.update(eval_satisfaction=row["eval_satisfaction"],
                        eval_robustness_mean=row["eval_robustness_mean"],
                        eval_episodes=cfg.run.eval_episodes, wall_time_s=row["wall_time_s"])
            mgr.save(chunk, state, meta)
        if cfg.run.progress and lead:
            done_frac = chunk / total_chunks
            rate = (chunk - chunk_start) * per_chunk / max(time.time() - t_run, 1e-9)
            eta = (total_chunks - chunk) * per_chunk / rate if rate > 0 else math.inf
            sat = "-" if last_sat is None else f"{100 * last_sat:.1f}%"
            print(f"[{100 * done_frac:5.1f}%] {env_steps:>12,} / {total_chunks * per_chunk:,} steps | "
                  f"{row['steps_per_s']:8,.0f} steps/s | {row['updates_per_s']:7,.0f} upd/s | "
                  f"ETA {_eta(eta)} | sat {sat} | return {m['episode_return']:.3g} | "
                  f"alpha {m['alpha']:.3g}", file=sys.stderr, flush=True)
        if reached and cfg.run.stop_at_satisfaction:
            print(f"spec satisfied on every evaluation rollout at {env_steps:,} env steps, "
                  f"{row['wall_time_s']:.1f} s after the start", file=sys.stderr)
            break
    if writer is not None:
        writer.close()
    if tb_pool is not None:
        tb_pool.shutdown()
    mgr.close()
    return {"env_steps": chunk * per_chunk, "reached_satisfaction": reached, "wall_time_s": wall()}


def use_compile_cache(setting: str) -> str | None:
    """Point JAX's persistent compilation cache at ``run.compile_cache`` ("auto", a directory, or
    "" for off); returns the directory in use. Functions that compile in over 0.2 s are stored
    there, keyed by their program, shapes, flags and jax version."""
    from jax.experimental.compilation_cache import compilation_cache as cc

    if setting == "":
        jax.config.update("jax_enable_compilation_cache", False)
        cc.reset_cache()
        return None
    if setting == "auto":
        path = os.environ.get("JAX_COMPILATION_CACHE_DIR") or os.path.join("~", ".cache", "stt-rl", "xla")
    else:
        path = setting
    path = os.path.abspath(os.path.expanduser(path))
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as e:
        raise config_mod.ConfigError(f"run.compile_cache: cannot create {path}: {e.strerror}") from None
    if not os.access(path, os.W_OK):
        raise config_mod.ConfigError(f"run.compile_cache: {path} is not writable")
    jax.config.update("jax_enable_compilation_cache", True)
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.2)
    cc.reset_cache()  # JAX decides once per process whether to use the cache: decide again
    return path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m stt_rl.train",
        description="Train a time-aware SAC policy for an STL spec (see stt_rl/config.py for keys).",
    )
    p.add_argument("config", nargs="?", help="config TOML (experiments/*.toml)")
    p.add_argument("overrides", nargs="*", help="section.key=value overrides, e.g. sac.num_envs=4096")
    p.add_argument("--resume", metavar="RUN_DIR", help="continue the run in RUN_DIR from its last checkpoint")
    p.add_argument("--no-eval", action="store_true", help="skip the final evaluation and figures")
    p.add_argument("--distributed", action="store_true",
                   help="call jax.distributed.initialize() first (multi-host: run the same command on "
                        "every host; on SLURM/Open MPI/TPU the cluster is auto-detected)")
    p.add_argument("--coordinator", default=None, help="with --distributed: host:port of process 0")
    p.add_argument("--num-processes", type=int, default=None, help="with --distributed")
    p.add_argument("--process-id", type=int, default=None, help="with --distributed")
    a = p.parse_args(argv)
    if a.distributed:
        jax.distributed.initialize(coordinator_address=a.coordinator, num_processes=a.num_processes,
                                   process_id=a.process_id)
    from stt_rl.stl.errors import SpecError
    from stt_rl.tubes.tube import TubeInfeasibleError, TubeTimeoutError

    try:
        if a.resume:
            extra = ([a.config] if a.config else []) + a.overrides
            if extra:
                p.error("--resume takes no config or overrides: the run's config.toml is used")
            run_dir = a.resume
            cfg = config_mod.load(os.path.join(run_dir, "config.toml"))
        else:
            if not a.config:
                p.error("a CONFIG file (or --resume RUN_DIR) is required")
            cfg = config_mod.load(a.config, a.overrides)
            run_dir = cfg.run.out_dir
            ck = os.path.join(run_dir, "checkpoints")
            if os.path.isdir(ck) and os.listdir(ck):
                p.error(f"{run_dir} already holds a run: resume it with --resume {run_dir}, or set run.out_dir")
        use_compile_cache(cfg.run.compile_cache)
        result = train(cfg, run_dir, resume=bool(a.resume))
    except config_mod.ConfigError as e:
        print(f"config error: {e}", file=sys.stderr)
        return 2
    except SpecError as e:
        print(f"spec error: {e}", file=sys.stderr)
        return 2
    except (TubeInfeasibleError, TubeTimeoutError) as e:
        print(f"tube error: {e}", file=sys.stderr)
        return 2
    if not a.no_eval and jax.process_index() == 0:
        from stt_rl.evaluate import evaluate_run
        s = evaluate_run(run_dir, figures=cfg.run.figures)
        try:
            from stt_rl import plot
            if cfg.run.figures:
                plot.learning_curves(run_dir)
        except Exception as e:
            print(f"warning: learning-curve figure failed: {type(e).__name__}: {e}", file=sys.stderr)
        print(
            f"{run_dir}: {result['env_steps']:,} env steps in {result['wall_time_s']:.1f} s; "
            f"final evaluation ({s['episodes']} rollouts, best checkpoint): satisfaction "
            f"{100 * s['satisfaction']:.1f}%, robustness mean {s['robustness_mean']:.4g} "
            f"(min {s['robustness_min']:.4g}), peak input {s['input_ratio_max']:.3f} x limit",
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
