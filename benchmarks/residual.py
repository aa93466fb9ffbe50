"""Where the reference's tracker alone misses the spec: does SAC's correction reach 100%?

    python benchmarks/residual.py --config benchmarks/spec_suite/heldout/tb_any_heading_near_walls.toml
    python benchmarks/residual.py --config benchmarks/spec_suite/heldout/tb_xy_only.toml --plan blend=0 \
        --plan replan=0 --variant - --variant "sac.reward_normalize=false aids.tube_starts=0.9" --jobs 4
    python benchmarks/residual.py --config CFG --tracker-gain 0.3 --out OUT.json --keep RUNS_DIR

Each (config, variant) pair is one training run of the config (a minimal config: the defaults do
the rest) with the variant's ``section.key=value`` overrides ("-": none), ``--seeds`` seeds vmapped
in one process, each run in its own process (``--jobs`` at a time). The tracker is made to miss
where it would not: ``--plan KEY=VALUE`` overrides a field of the planner's ``PlanSettings``
(``blend=0 replan=0``: the planner before the warm start's blend and the re-plan from the worst
start), ``--tracker-gain G`` scales the TVLQR gains K(t) the policy's correction is added to (the
tube stays the one planned for the full gains, so the weakened tracker leaves it). Reported per
run: the tracker's satisfaction at 0 env steps, the seeds at 100% over the evaluation's rollouts,
each seed's time and env steps to its first 100% and its best satisfaction, the run's wall time
and its checkpoint time. The README's "Training the correction" rows come from this command.
"""
from __future__ import annotations

import argparse
import contextlib
import csv
import json
import os
import shlex
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def summarize(run_dir: str, seeds: int) -> dict:
    """The per-seed first 100% and best satisfaction of a finished (or killed) run in `run_dir`
    (``time_to_satisfaction.satisfaction_by_seed``), the tracker's satisfaction at 0 env steps."""
    from benchmarks.time_to_satisfaction import satisfaction_by_seed

    path = os.path.join(run_dir, "seeds.csv" if seeds > 1 else "metrics.csv")
    by = satisfaction_by_seed(path, seed_column=seeds > 1)
    start = [o["start_satisfaction"] for o in by.values() if o["start_satisfaction"] is not None]
    out = {"tracker_satisfaction": start[0] if start else None,
           "seeds": {s: {"best": o["best_satisfaction"], "first_100_env_steps": o["env_steps_at_satisfaction"],
                         "first_100_s": o["time_to_satisfaction_s"]}
                     for s, o in by.items() if o["evaluations"]}}
    out["seeds_at_100"] = sum(d["first_100_s"] is not None for d in out["seeds"].values())
    rows = list(csv.DictReader(open(path))) if os.path.exists(path) else []
    out["last_env_steps"] = int(float(rows[-1]["env_steps"])) if rows else 0
    timings = os.path.join(run_dir, "timings.json")
    if os.path.exists(timings):
        t = json.load(open(timings))
        out["checkpoints_s"], out["total_s"] = t.get("phases_s", {}).get("checkpoints"), t.get("total_s")
    return out


def _one(args) -> None:
    """One run in this process: the patches, then the train CLI."""
    from stt_rl import task as task_mod
    from benchmarks.tracker_alone import _plan_overrides, planner_overrides
    from envs.aids import Tracker

    if args.tracker_gain != 1.0:
        made_tracker = task_mod.reference_tracker

        def weakened(*a, **kw):
            tr = made_tracker(*a, **kw)
            return None if tr is None else Tracker(tr.states, tr.inputs, (tr.gains * args.tracker_gain).astype(tr.gains.dtype))

        task_mod.reference_tracker = weakened  # what the env stack's ReferenceFeedback gets
    from stt_rl.train import main
    over = [] if args.variant[0] == "-" else shlex.split(args.variant[0])
    with planner_overrides(_plan_overrides(args.plan)):
        rc = main([args.config[0], f"run.out_dir={args.run_dir}", f"sac.num_seeds={args.seeds}",
                   "run.progress=false", "run.tensorboard=false", *over])
    sys.exit(rc)


def run_pair(i: int, config: str, variant: str, args, work: str) -> dict:
    """Train `config` with `variant` (pair `i`) in a process of its own; its summary."""
    tag = f"{i:03d}_{os.path.splitext(os.path.basename(config))[0]}"
    run_dir = os.path.join(work, tag)
    cmd = [sys.executable, os.path.abspath(__file__), "--one", "--config", config, "--variant", variant,
           "--seeds", str(args.seeds), "--tracker-gain", str(args.tracker_gain), "--run-dir", run_dir]
    for p in args.plan:
        cmd += ["--plan", p]
    t0 = time.time()
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=args.timeout, cwd=ROOT)
        rc, tail = r.returncode, (r.stderr or "")[-600:]
    except subprocess.TimeoutExpired:
        rc, tail = "timeout", ""
    row = {"config": config, "variant": variant, "plan": args.plan, "tracker_gain": args.tracker_gain,
           "rc": rc, "wall_s": round(time.time() - t0, 1), **summarize(run_dir, args.seeds)}
    if rc != 0:
        row["log_tail"] = tail
    print(json.dumps({k: row[k] for k in ("config", "variant", "rc", "wall_s", "tracker_satisfaction", "seeds_at_100")}),
          flush=True)
    return row


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", action="append", required=True, help="a minimal training config (repeatable)")
    p.add_argument("--variant", action="append", help='overrides "section.key=value ..." ("-": none; repeatable)')
    p.add_argument("--plan", action="append", default=[], help="a PlanSettings field KEY=VALUE for every tube")
    p.add_argument("--tracker-gain", type=float, default=1.0, help="scale of the TVLQR gains (default 1)")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--jobs", type=int, default=1)
    p.add_argument("--timeout", type=float, default=900.0, help="seconds a run (default 900)")
    p.add_argument("--out", help="results JSON")
    p.add_argument("--keep", help="keep the run directories under this folder (default: a temporary one)")
    p.add_argument("--one", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--run-dir", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    args.variant = args.variant or ["-"]
    if args.one:
        _one(args)
    with (contextlib.nullcontext(args.keep) if args.keep else tempfile.TemporaryDirectory()) as work:
        pairs = [(c, v) for c in args.config for v in args.variant]
        with ThreadPoolExecutor(max(args.jobs, 1)) as pool:
            rows = list(pool.map(lambda icv: run_pair(icv[0], *icv[1], args, work), enumerate(pairs)))
    if args.out:
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        import jax
        with open(args.out, "w") as f:
            json.dump({"machine": {"backend": jax.default_backend(), "devices": [str(d) for d in jax.devices()],
                                   "cpus": os.cpu_count()}, "rows": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
