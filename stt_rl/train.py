"""Train a time-aware SAC policy for an STL spec: ``python -m stt_rl.train CONFIG [key=value ...]``.

    python -m stt_rl.train experiments/quickstart.toml sac.num_envs=256 run.seed=3
    python -m stt_rl.train --resume runs/quickstart           # continue from the last checkpoint

The run is assembled by ``stt_rl.task`` (spec, tube, env stack with reward and training aids,
trainer, evaluator); this module runs it: jitted chunks of ``run.log_every`` env steps (default
``run.eval_every``), evaluations, checkpoints and the metrics files. The run directory gets the
resolved ``config.toml``, ``tube.json`` with ``run.json``, ``metrics.csv``, TensorBoard events
(``tb/``), orbax checkpoints (the last ``run.keep_checkpoints`` evaluations whose save did not
find the previous one still writing, the best, the run's last), and at the end ``eval.json``/
``eval.md``/``eval.npz`` and figures from a final evaluation of the best checkpoint. Resuming
restores everything (parameters, optimizer states, buffer, env states, rng keys, counters) and
truncates ``metrics.csv`` to the checkpoint, so the rows that follow are the same as those of an
uninterrupted run (up to the wall-clock columns).
"""
from __future__ import annotations

import csv
import json
import math
import os
import sys
import time
from concurrent.futures import ThreadPoolExecutor

T_START = time.time()

import jax
import numpy as np

from stt_rl import checkpoint as ckpt
from stt_rl import config as config_mod
from stt_rl import plot
from stt_rl import task as task_mod
from stt_rl import timings
from stt_rl.rundir import check_out_dir, resume_state
from stt_rl.evaluate import EvalSession, OneLineParser, evaluate_run
from stt_rl.evaluator import TRAJECTORY_KEYS, summarize

__all__ = ["train", "main", "check_out_dir", "METRIC_COLUMNS", "SEED_COLUMNS", "WALL_COLUMNS", "TIMINGS_FILE"]

TIMINGS_FILE = "timings.json"  # the run's phases (stt_rl.timings), written at its end

METRIC_COLUMNS = (
    "env_steps", "wall_time_s", "eval_satisfaction", "eval_robustness_mean", "eval_robustness_min", "eval_tube_fraction",
    "eval_input_ratio_max", "critic_loss", "actor_loss", "alpha_loss", "alpha", "q_mean", "entropy", "reward_mean",
    "episode_return", "episodes", "updates", "reward_scale", "steps_per_s", "updates_per_s", "nonfinite", "eval_nonfinite")
WALL_COLUMNS = ("wall_time_s", "steps_per_s", "updates_per_s")
# The run ends with a DivergedError once the NaN guard has ended more than this share of its
# training episodes (at least MIN_EPISODES of them) or of an evaluation's rollouts.
DIVERGED_SHARE = 0.5
MIN_EPISODES = 20
# seeds.csv (sac.num_seeds > 1): one row per seed and evaluation
SEED_COLUMNS = ("env_steps", "wall_time_s", "seed", "eval_satisfaction", "eval_robustness_mean",
                "eval_robustness_min")


# --------------------------------------------------------------------------- metrics file


def _read_rows(path):
    if not os.path.exists(path):
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _row_steps(path, i: int, row: dict) -> float:
    try:
        return float(row["env_steps"])
    except (KeyError, TypeError, ValueError):
        raise config_mod.ConfigError(f"{path}, row {i}: env_steps is {row.get('env_steps')!r}, not a "
                                     "number (the file was edited?)") from None


def _truncate_metrics(path, env_steps: int, columns=METRIC_COLUMNS):
    rows = [r for i, r in enumerate(_read_rows(path), 2) if _row_steps(path, i, r) <= env_steps]
    rows = [{k: v for k, v in r.items() if k in columns} for r in rows]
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


def _guard_note(m: dict, row: dict) -> str:
    """The progress line's warning when the NaN guard ended episodes in the chunk."""
    notes = []
    if m.get("nonfinite", 0.0) > 0:
        notes.append(f"{m['nonfinite']:.0f} of {m['episodes']:.0f} training episodes")
    if (row.get("eval_nonfinite") or 0) > 0:
        notes.append(f"{row['eval_nonfinite']:.0f} evaluation rollouts")
    return f" | warning: non-finite states ended {' and '.join(notes)}" if notes else ""


def _eval_key(seed: int, env_steps: int):
    # From the step alone: the same evaluation whether the run was resumed or not.
    return jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(seed), 0xE7A1), env_steps)


def _measures(res: dict) -> dict:
    """The per-episode measures of an evaluation's result, without its trajectories (they stay
    on the device)."""
    return {k: v for k, v in res.items() if k not in TRAJECTORY_KEYS}


def _import_tensorboard():
    # Lazy, in a thread (see train): tensorboardX's import costs 0.2-1.3 s of the start-up.
    from tensorboardX import SummaryWriter
    return SummaryWriter


class DivergedError(config_mod.ConfigError):
    """The dynamics blew up: the NaN guard ended most episodes (a too large env.dt, model
    parameters that make the system singular)."""

    kind = "run"


def _diverged(what: str, blown: float, total: float, env_steps: int) -> DivergedError:
    return DivergedError(
        f"the dynamics blew up: non-finite states ended {blown:.0f} of {total:.0f} {what} by "
        f"{env_steps:,} env steps (the NaN guard); check env.dt and the model parameters "
        f"(env.overrides)")


def _ready(future, clock):
    """Wait for the evaluator's compilation (once); None after."""
    if future is not None:
        clock.mark("logging")
        future.result()
        clock.mark("compilation", "evaluator")
    return None


def _summaries(evaluate, trainer, actor, key, clock) -> list:
    """Each seed's policy (`actor`, seed axis first) evaluated from the starts drawn by `key`."""
    with clock.phase("evaluation", "evaluator"):
        return [summarize(jax.device_get(_measures(evaluate(jax.tree.map(lambda x: x[s], actor), key))))
                for s in range(trainer.num_seeds)]


def _evaluation(row: dict, evaluate, trainer, actor, cfg, env_steps: int, clock):
    """Evaluate every seed's policy (`actor`: the actor parameters, ``run.eval_episodes``
    rollouts judged by the monitor) into `row`'s eval_ columns; returns (per-seed summaries,
    every seed at 100%). With
    ``run.stop_at_satisfaction`` a second evaluation from other initial states must agree (a
    policy failing 1 start in 1000 passes one evaluation 37% of the time, two 14%)."""
    key = _eval_key(cfg.run.seed, env_steps)
    sums = _summaries(evaluate, trainer, actor, key, clock)
    mean = lambda k: float(np.mean([s.get(k, math.nan) for s in sums]))  # noqa: E731
    row.update(eval_satisfaction=mean("satisfaction"), eval_robustness_mean=mean("robustness_mean"),
               eval_robustness_min=mean("robustness_min"), eval_tube_fraction=mean("tube_fraction_mean"),
               eval_input_ratio_max=mean("input_ratio_max"), eval_nonfinite=mean("nonfinite_episodes"))
    row["env_steps"] = env_steps
    reached = min(s["satisfaction"] for s in sums) >= 1.0
    if reached and cfg.run.stop_at_satisfaction:
        again = min(s["satisfaction"] for s in _summaries(evaluate, trainer, actor, jax.random.fold_in(key, 1), clock))
        if again < 1.0:
            print(f"an evaluation from other initial states found {100 * again:.1f}% satisfied: training on",
                  file=sys.stderr)
        reached = again >= 1.0
    return sums, reached


def _write_rows(metrics_path: str, seeds_path, row: dict, sums, seed: int) -> None:
    """Append `row` to metrics.csv, and with an evaluation's per-seed `sums` their rows to
    seeds.csv (seed i is run.seed + i)."""
    with open(metrics_path, "a", newline="") as f:
        csv.DictWriter(f, fieldnames=METRIC_COLUMNS).writerow({k: _fmt(row[k]) for k in METRIC_COLUMNS})
    if seeds_path and sums is not None:
        with open(seeds_path, "a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=SEED_COLUMNS)
            for i, sm in enumerate(sums):
                w.writerow({"env_steps": row["env_steps"], "wall_time_s": _fmt(row["wall_time_s"]),
                            "seed": seed + i, "eval_satisfaction": _fmt(float(sm["satisfaction"])),
                            "eval_robustness_mean": _fmt(float(sm["robustness_mean"])),
                            "eval_robustness_min": _fmt(float(sm["robustness_min"]))})


def _save(mgr, chunk: int, state, meta: dict, row: dict, cfg, clock, required: bool = True) -> None:
    """Checkpoint `state` at `chunk` with its evaluation in the meta (the best is chosen by it); one
    not `required` (the run's last) is skipped while the last is written, unless it is a new best."""
    meta = dict(meta, eval_satisfaction=row["eval_satisfaction"], eval_robustness_mean=row["eval_robustness_mean"],
                eval_episodes=cfg.run.eval_episodes, wall_time_s=row["wall_time_s"])
    with clock.phase("checkpoints"):
        mgr.save(chunk, state, meta, required=required)


def write_timings(run_dir: str, clock: timings.PhaseClock) -> dict:
    """The summary of `clock` (``stt_rl.timings``), written to the run's TIMINGS_FILE."""
    s = clock.summary()
    if jax.process_index() == 0 and os.path.isdir(run_dir):
        with open(os.path.join(run_dir, TIMINGS_FILE), "w") as f:
            json.dump(s, f, indent=1)
    return s


def train(cfg, run_dir: str, *, resume: bool = False, t_start: float | None = None,
          clock: timings.PhaseClock | None = None, prepare=()) -> dict:
    """Train the run of `cfg` (a Config) in `run_dir`: a fresh run (refused if the directory
    already holds one) or, with `resume`, the continuation of the run there from its last
    checkpoint. `t_start`: the clock's zero (default: this module's import); `clock`: the phase
    clock to go on with (default: a new one from `t_start`, its first phase "start"); `prepare`:
    callables run in a thread under the training (the final evaluation's imports). Returns
    env_steps, reached_satisfaction, wall_time_s, timings (the phases, also in TIMINGS_FILE) and
    the session ``evaluate_run`` may reuse (None unless it evaluates as many rollouts)."""
    t_start = T_START if t_start is None else t_start
    if clock is None:
        clock = timings.PhaseClock(t_start)
        clock.mark("start")
    check_out_dir(run_dir, "--resume" if resume else "run.out_dir")
    if not resume:
        task_mod.fresh_run_dir(run_dir)
    ck_dir = os.path.join(run_dir, "checkpoints")
    if os.path.exists(ck_dir) and not os.path.isdir(ck_dir):
        raise config_mod.ConfigError(f"{ck_dir} is a file, not the run's checkpoint directory")
    lead = jax.process_index() == 0  # multi-host: one process writes the files, all checkpoint
    # TensorBoard's import (~0.2-1.3 s) runs in a thread, under the tube synthesis and the XLA
    # compilations (which release the GIL); the writer is first needed after the first chunk.
    tb_pool = tb_import = None
    if cfg.run.tensorboard and lead:
        tb_pool = ThreadPoolExecutor(1, thread_name_prefix="stt-rl-tensorboard")
        tb_import = tb_pool.submit(_import_tensorboard)
    # A fresh run writes its files once the run is built: a start that fails leaves the
    # directory as it was, free for the corrected config.
    task = task_mod.build_task(cfg, run_dir if resume else None, clock.mark)
    given, cfg = cfg, task.config  # every default chosen (task.resolve)
    trainer = task_mod.build_trainer(cfg, task.train_env)
    # With as many rollouts as the final evaluation's, it keeps the trajectories and serves it too.
    same_eval = cfg.run.eval_episodes == cfg.run.final_eval_episodes
    evaluate, eval_times = task_mod.build_evaluator(cfg, task, trainer, keep_trajectories=same_eval)
    os.makedirs(run_dir, exist_ok=True)  # check_out_dir found where it can be made
    if not resume and lead:
        print(task_mod.defaults.preset_line(given, cfg), file=sys.stderr)  # config.toml records it
        with open(os.path.join(run_dir, "config.toml"), "w") as f:
            f.write(config_mod.dumps(cfg))
        task_mod.save_run_tube(run_dir, task.tube, task_mod.run_record(cfg, task.spec, task.env.dt))
    per_chunk = trainer.env_steps_per_chunk
    eval_every_chunks = max(1, math.ceil(cfg.run.eval_every / per_chunk))
    total_chunks = max(1, math.ceil(cfg.run.total_steps / per_chunk))
    mgr = ckpt.Checkpointer(ck_dir, cfg.run.keep_checkpoints)
    metrics_path = os.path.join(run_dir, "metrics.csv")
    seeds_path = os.path.join(run_dir, "seeds.csv") if trainer.num_seeds > 1 else None
    clock.mark("build")

    # Start-up: the programs are traced and lowered here (Python, under the GIL), then XLA
    # compiles them two at a time in threads (three at once on the 2-core CPU: the spacecraft
    # 31.1 s to 100% against 24.7 s two at a time, median of 3 seeds, idle).
    compile_pool = ThreadPoolExecutor(2, thread_name_prefix="stt-rl-compile")
    key = jax.random.PRNGKey(cfg.run.seed)
    abstract = jax.tree.map(lambda a, sh: jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=sh),
                            jax.eval_shape(trainer.init, key), trainer.state_shardings)
    # The policy starts as the planned reference's tracker (aids.reference_feedback, a zero
    # correction): judged before any training; a run that stops there never traces the chunk.
    judge_start = not resume and bool(cfg.aids.reference_feedback and cfg.sac.actor_zero_init)
    lower_chunk = lambda: compile_pool.submit(trainer.train_chunk.lower(abstract).compile)  # noqa: E731
    # Else the chunk first: its compilation is the longest, and the others fit beside it.
    chunk_ready = None if judge_start and cfg.run.stop_at_satisfaction else lower_chunk()
    # The judgement needs only init's actor, from a far smaller program (on one H100 init took
    # 5-7 s to compile, the evaluator 0.4 s); init compiles under the judgement.
    actor_ready = compile_pool.submit(trainer.init_actor.lower(key).compile) if judge_start else None
    # The evaluator's parameters: one seed's actor, laid out as the state's (replicated).
    params = jax.tree.map(lambda a, sh: jax.ShapeDtypeStruct(a.shape[1:], a.dtype, sharding=sh),
                          abstract.actor_params, trainer.state_shardings.actor_params)
    eval_ready = compile_pool.submit(
        evaluate.lower(params, jax.eval_shape(_eval_key, cfg.run.seed, 0)).compile)
    init_ready = None if resume else compile_pool.submit(trainer.init.lower(key).compile)
    clock.mark("build")
    wall_offset = 0.0
    state = None
    reached = False
    if resume:
        try:
            state, chunk, meta = resume_state(mgr, trainer, run_dir, per_chunk)
        except ckpt.CheckpointError:
            mgr.close()
            raise
        clock.mark("checkpoints", "restore")
    if state is not None:
        wall_offset = float(meta.get("wall_time_s") or 0.0)
        if lead:
            _truncate_metrics(metrics_path, chunk * per_chunk)
            if seeds_path and os.path.exists(seeds_path):
                _truncate_metrics(seeds_path, chunk * per_chunk, SEED_COLUMNS)
        print(f"resumed {run_dir} at {chunk * per_chunk:,} env steps", file=sys.stderr)
        last_sat = meta.get("eval_satisfaction")
    wall = lambda: wall_offset + time.time() - t_start  # noqa: E731
    if judge_start:  # (a fresh run) the tracker judged before init: the time to 100% is stamped here
        actor_init = actor_ready.result()
        clock.mark("compilation", "init")
        actor = jax.block_until_ready(actor_init(key))
        clock.mark("build", "init")
        eval_ready = _ready(eval_ready, clock)
        row = {k: None for k in METRIC_COLUMNS}
        sums, reached = _evaluation(row, evaluate, trainer, actor, cfg, 0, clock)
        row["wall_time_s"] = wall()
    if state is None:
        if init_ready is None:  # a resume that found no checkpoint: a fresh start after all
            init_ready = compile_pool.submit(trainer.init.lower(key).compile)
        init = init_ready.result()
        clock.mark("compilation", "init")
        state = jax.block_until_ready(init(key))
        clock.mark("build", "init")
        chunk = 0
        for path, cols in ((metrics_path, METRIC_COLUMNS), (seeds_path, SEED_COLUMNS)):
            if lead and path:
                with open(path, "w", newline="") as f:
                    csv.DictWriter(f, fieldnames=cols).writeheader()
        last_sat = None
    if judge_start:
        last_sat = row["eval_satisfaction"]
        if lead:
            _write_rows(metrics_path, seeds_path, row, sums, cfg.run.seed)
        _save(mgr, 0, state, {"chunk": 0, "env_steps": 0}, row, cfg, clock)
        print(f"the reference's tracker alone (the policy's zero correction): satisfaction "
              f"{100 * last_sat:.1f}% over {cfg.run.eval_episodes} rollouts", file=sys.stderr)
    stop = reached and cfg.run.stop_at_satisfaction
    if chunk_ready is None and not stop:
        chunk_ready = lower_chunk()
    if chunk_ready is not None:
        chunk_ready.result()
        clock.mark("compilation", "chunk")
    for f in prepare:  # Python under the chunks' XLA work, which releases the GIL
        compile_pool.submit(f)

    writer = None
    t_run = time.time()
    t_prev, upd_prev, chunk_start = time.time(), None, chunk
    episodes_seen = blown_seen = 0.0
    if stop:
        print(f"spec satisfied on every evaluation rollout before training, "
              f"{row['wall_time_s']:.1f} s after the start", file=sys.stderr)
    while chunk < total_chunks and not stop:
        with clock.phase("training", "chunk"):
            state, m = trainer.train_chunk(state)
            m = {k: float(np.mean(np.asarray(v))) for k, v in jax.device_get(m).items()}
        chunk += 1
        env_steps = chunk * per_chunk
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
            eval_ready = _ready(eval_ready, clock)
            sums, reached = _evaluation(row, evaluate, trainer, state.actor_params, cfg, env_steps, clock)
            last_sat = row["eval_satisfaction"]
        row["wall_time_s"] = wall()
        if lead:
            _write_rows(metrics_path, seeds_path, row, sums if is_eval else None, cfg.run.seed)
        if tb_import is not None and writer is None:
            writer = tb_import.result()(os.path.join(run_dir, "tb"),
                                        purge_step=chunk_start * per_chunk if resume else None)
        if writer is not None:
            for k in METRIC_COLUMNS[1:]:
                v = row.get(k)
                if v is not None and not (isinstance(v, float) and math.isnan(v)):
                    writer.add_scalar(k, v, env_steps)
            writer.flush()
        episodes_seen += m["episodes"]
        blown_seen += m.get("nonfinite", 0.0)
        diverged = (_diverged("training episodes", blown_seen, episodes_seen, env_steps)
                    if episodes_seen >= MIN_EPISODES and blown_seen > DIVERGED_SHARE * episodes_seen else
                    _diverged("evaluation rollouts", row["eval_nonfinite"], cfg.run.eval_episodes, env_steps)
                    if is_eval and row["eval_nonfinite"] > DIVERGED_SHARE * cfg.run.eval_episodes else None)
        if diverged is not None:
            for c in [c for c in (writer, mgr) if c is not None]:
                c.close()
            raise diverged
        # The row goes first: a kill between the two leaves a row past the last checkpoint (--resume
        # truncates it); the other order could lose the checkpoint's own row. The run's last is kept.
        last = chunk == total_chunks or (reached and cfg.run.stop_at_satisfaction)
        if is_eval:
            _save(mgr, chunk, state, meta, row, cfg, clock, last)
        if cfg.run.progress and lead:
            done_frac = chunk / total_chunks
            rate = (chunk - chunk_start) * per_chunk / max(time.time() - t_run, 1e-9)
            eta = (total_chunks - chunk) * per_chunk / rate if rate > 0 else math.inf
            sat = "-" if last_sat is None else f"{100 * last_sat:.1f}%"
            print(f"[{100 * done_frac:5.1f}%] {env_steps:>12,} / {total_chunks * per_chunk:,} steps | "
                  f"{row['steps_per_s']:8,.0f} steps/s | {row['updates_per_s']:7,.0f} upd/s | "
                  f"ETA {_eta(eta)} | sat {sat} | return {m['episode_return']:.3g} | "
                  f"alpha {m['alpha']:.3g}" + _guard_note(m, row), file=sys.stderr, flush=True)
        if reached and cfg.run.stop_at_satisfaction:
            print(f"spec satisfied on every evaluation rollout at {env_steps:,} env steps, "
                  f"{row['wall_time_s']:.1f} s after the start", file=sys.stderr)
            break
    clock.mark("logging")
    compile_pool.shutdown(wait=False)
    if writer is not None:
        writer.close()
    if tb_pool is not None:
        tb_pool.shutdown(wait=False)  # a run that never wrote an event leaves the import to finish
    clock.mark("logging")
    mgr.close()  # waits for the last checkpoint's write
    clock.mark("checkpoints")
    # The final evaluation (evaluate_run) reuses the run and, with as many rollouts, the evaluator.
    session = EvalSession(task, trainer, evaluate, eval_times, cfg.run.eval_episodes, state, chunk) if same_eval else None
    return {"env_steps": chunk * per_chunk, "reached_satisfaction": reached, "wall_time_s": wall(),
            "timings": write_timings(run_dir, clock), "session": session}


def main(argv=None) -> int:
    """The train CLI on `argv` (default sys.argv[1:]); exit code 0, or 2 on a user error."""
    p = OneLineParser(
        prog="python -m stt_rl.train",
        description="Train a time-aware SAC policy for an STL spec (see stt_rl/config.py for keys).",
    )
    p.add_argument("config", nargs="?", help="config TOML (experiments/*.toml)")
    p.add_argument("overrides", nargs="*", help="section.key=value overrides, e.g. sac.num_envs=4096")
    p.add_argument("--resume", metavar="RUN_DIR", help="continue the run in RUN_DIR from its last checkpoint")
    p.add_argument("--no-eval", action="store_true", help="skip the final evaluation and figures")
    p.add_argument("--compile-cache", metavar="DIR", default=None,
                   help="JAX's compilation cache folder (default: $JAX_COMPILATION_CACHE_DIR, else "
                        "~/.cache/stt-rl/xla); run.compile_cache only switches it on or off")
    p.add_argument("--distributed", action="store_true",
                   help="call jax.distributed.initialize() first (multi-host: run the same command on "
                        "every host; on SLURM/Open MPI/TPU the cluster is auto-detected)")
    p.add_argument("--coordinator", default=None, help="with --distributed: host:port of process 0")
    p.add_argument("--num-processes", type=int, default=None, help="with --distributed")
    p.add_argument("--process-id", type=int, default=None, help="with --distributed")
    clock = timings.PhaseClock(T_START)
    clock.mark("imports")
    a = p.parse_intermixed_args(argv)  # options may stand between the overrides
    if a.resume and (a.config or a.overrides):
        p.error("--resume takes no config or overrides: the run's config.toml is used")
    if not a.resume and not a.config:
        p.error("a CONFIG file (or --resume RUN_DIR) is required")
    if a.distributed:
        jax.distributed.initialize(coordinator_address=a.coordinator, num_processes=a.num_processes,
                                   process_id=a.process_id)
    try:
        if a.resume:
            run_dir = a.resume
            if not os.path.isfile(os.path.join(run_dir, "config.toml")):
                raise config_mod.ConfigError(f"--resume {run_dir}: not a run directory (no config.toml)")
            cfg = task_mod.load_config(os.path.join(run_dir, "config.toml"))
        else:
            cfg = task_mod.load_config(a.config, a.overrides)
            run_dir = cfg.run.out_dir
        task_mod.use_compile_cache(cfg.run.compile_cache, a.compile_cache)
        # matplotlib's import (0.8 s) under the training rather than in the final evaluation
        prepare = (plot.import_pyplot,) if not a.no_eval and cfg.run.figures and jax.process_index() == 0 else ()
        result = train(cfg, run_dir, resume=bool(a.resume), clock=clock, prepare=prepare)
        if not a.no_eval and jax.process_index() == 0:
            s = evaluate_run(run_dir, figures=cfg.run.figures, session=result["session"])
            clock.mark("final_evaluation")
    except task_mod.USER_ERRORS as e:
        print(task_mod.error_line(e), file=sys.stderr)
        return 2
    finally:
        clock.close()
    if not a.no_eval and jax.process_index() == 0:
        try:
            if cfg.run.figures:
                plot.learning_curves(run_dir)
        except Exception as e:
            print(f"warning: learning-curve figure failed: {type(e).__name__}: {e}", file=sys.stderr)
        clock.mark("final_evaluation")
    if jax.process_index() == 0:
        timings.log(write_timings(run_dir, clock))
    if not a.no_eval and jax.process_index() == 0:
        print(
            f"{run_dir}: {result['env_steps']:,} env steps in {result['wall_time_s']:.1f} s; "
            f"final evaluation ({s['episodes']} rollouts, best checkpoint): satisfaction "
            f"{100 * s['satisfaction']:.1f}%, robustness mean {s['robustness_mean']:.4g} "
            f"(min {s['robustness_min']:.4g}), peak input {s['input_ratio_max']:.3f} x limit",
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
