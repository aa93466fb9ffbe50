"""Time to satisfaction: wall-clock from the training command's start to its first evaluation
that satisfies the spec on every rollout (issue 6 item 2), median over seeds and their spread.

    python benchmarks/time_to_satisfaction.py                         # the case-study configs, seeds 0,1,2
    python benchmarks/time_to_satisfaction.py --configs experiments/spacecraft.toml --seeds 0,1,2,3,4
    python benchmarks/time_to_satisfaction.py --quick                 # tiny quickstart run, one seed (smoke)

Each run is its own process, exactly what a user types:
``python -m stt_rl.train CONFIG run.stop_at_satisfaction=true run.seed=S run.out_dir=... [overrides]``
(with ``--no-eval``: the final evaluation comes after the measured moment). The time is the
``wall_time_s`` of the first row of the run's ``metrics.csv`` with ``eval_satisfaction == 1.0``:
the trainer's clock, which starts when ``stt_rl.train`` is imported, before jax is, so it includes
the imports, the tube synthesis, every JIT compilation and every evaluation. ``process_wall_s`` is
the whole process as seen from here (interpreter start to exit). A seed that never gets there
within the config's ``run.total_steps`` counts as infinite (null in the JSON) in the median.

Each run also reports its phases (``timings``: the run's ``timings.json``, ``stt_rl.timings``):
imports, build (config, spec, env), tube, tracing, XLA compilation (split by program: init,
chunk, evaluator), training, evaluation, checkpoints, logging; they partition the trainer's clock
up to the end of training, so they sum to ``timings.total_s``, a little past the first 100%
(the satisfying row's checkpoint). Each config's ``phases_median_s`` is their median over seeds.

``--compile-cache cold`` (default): each run gets a fresh, empty compile-cache folder (the train
CLI's ``--compile-cache DIR``), so
every XLA compilation is in its time, as in a first run on a new machine. ``warm``: the runs share
one folder per config, filled first by an untimed run of the first seed (``warmup`` in the JSON);
the timed runs then load the compiled functions (the rerun of a config, another seed, a resume).

``--vmap-seeds``: one process per config trains all the seeds at once (``sac.num_seeds``, vmapped;
seed i is ``run.seed + i``, so the seeds must be consecutive) and stops when every seed is at
100%; a seed's time is the first evaluation at which it alone is at 100% (``seeds.csv``). The
seeds then share the process's clock and the device, which on a GPU costs them little.

Default configs: experiments/{turtlebot,cartpole,spacecraft}.toml, those that exist (else the
quickstart). Writes benchmarks/results/time_to_satisfaction[_quick].json (or --out).
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import platform
import resource
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Sequence

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
CASES = ("turtlebot", "cartpole", "spacecraft")
QUICKSTART = ROOT / "experiments" / "quickstart.toml"
# --quick: a run that exercises the whole path (synthesis, JIT, training, evaluation) in ~15 s;
# it is not expected to reach satisfaction.
QUICK_OVERRIDES = (
    "run.total_steps=4096", "run.eval_every=2048", "run.eval_episodes=16", "run.final_eval_episodes=16",
    "sac.num_envs=16", "sac.learning_starts=512", "sac.buffer_size=10000",
    "run.tensorboard=false", "run.figures=false",
)


def default_configs() -> list[str]:
    found = [str(ROOT / "experiments" / f"{c}.toml") for c in CASES if (ROOT / "experiments" / f"{c}.toml").is_file()]
    return found or [str(QUICKSTART)]


def _no_satisfaction() -> dict:
    return {"reached": False, "time_to_satisfaction_s": None, "env_steps_at_satisfaction": None,
            "evaluations": 0, "last_eval_satisfaction": None, "last_wall_time_s": None,
            "best_satisfaction": None, "start_satisfaction": None}


def satisfaction_by_seed(csv_path: Path, seed_column: bool = False) -> dict:
    """Per seed ("0" without ``seed_column``: a metrics.csv; else a vmapped run's seeds.csv): the
    first row with eval_satisfaction == 1 (its wall_time_s and env_steps), the last and the best
    evaluation's satisfaction, the one at 0 env steps (the tracker's judgement), the count of
    evaluations and the last wall time."""
    out: dict = {}
    if not Path(csv_path).is_file():
        return out
    with open(csv_path, newline="") as f:
        for row in csv.DictReader(f):
            o = out.setdefault(row.get("seed", "0") if seed_column else "0", _no_satisfaction())
            if row.get("wall_time_s"):
                o["last_wall_time_s"] = float(row["wall_time_s"])
            s = row.get("eval_satisfaction")
            if not s:
                continue
            sat, steps = float(s), int(float(row["env_steps"]))
            o["evaluations"] += 1
            o["last_eval_satisfaction"] = sat
            o["best_satisfaction"] = sat if o["best_satisfaction"] is None else max(o["best_satisfaction"], sat)
            if steps == 0 and o["start_satisfaction"] is None:
                o["start_satisfaction"] = sat
            if sat >= 1.0 and not o["reached"]:
                o.update(reached=True, time_to_satisfaction_s=float(row["wall_time_s"]),
                         env_steps_at_satisfaction=steps)
    return out


def first_satisfaction(metrics_csv: Path) -> dict:
    """``satisfaction_by_seed`` of one run's metrics.csv."""
    return satisfaction_by_seed(metrics_csv).get("0", _no_satisfaction())


def run_seed(config: str, seed: int, run_dir: Path, overrides: Sequence[str], *, timeout: float | None,
             final_eval: bool, compile_cache: Path | None = None) -> dict:
    """One timed run. ``compile_cache``: its compile-cache folder (the train CLI's
    ``--compile-cache``; default: a fresh one next to the run directory, emptied first: a cold
    start)."""
    if run_dir.exists():
        shutil.rmtree(run_dir)
    if compile_cache is None:
        compile_cache = run_dir.parent / f"{run_dir.name}.xla"
        shutil.rmtree(compile_cache, ignore_errors=True)
    cmd = [sys.executable, "-m", "stt_rl.train", config, "run.stop_at_satisfaction=true", f"run.seed={seed}",
           f"run.out_dir={run_dir}", "--compile-cache", str(compile_cache), *overrides]
    if not final_eval:
        cmd.append("--no-eval")
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    log_path = run_dir.parent / f"{run_dir.name}.log"
    t0, load0 = time.time(), _load()
    cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    with open(log_path, "w") as log:
        try:
            rc = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=str(ROOT), timeout=timeout).returncode
        except subprocess.TimeoutExpired:
            rc = "timeout"
    wall = time.time() - t0
    cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    rec = {"seed": seed, "command": " ".join(shlex.quote(c) for c in cmd), "returncode": rc,
           "process_wall_s": wall,
           "process_cpu_s": (cpu1.ru_utime - cpu0.ru_utime) + (cpu1.ru_stime - cpu0.ru_stime),
           "loadavg_1min": [load0, _load()], **first_satisfaction(run_dir / "metrics.csv"),
           "timings": read_timings(run_dir)}
    if rc != 0:
        rec["log_tail"] = log_path.read_text()[-3000:]
    return rec


def _load() -> float | None:
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else None


def read_timings(run_dir: Path) -> dict | None:
    """The run's phases (its timings.json: phases_s, total_s, compile_s by program), or None."""
    try:
        return json.loads((run_dir / "timings.json").read_text())
    except (OSError, ValueError):
        return None


def median_phases(runs: list[dict]) -> dict | None:
    """Per phase (and per compiled program, as compilation.<program>), the median over `runs`
    of their timings; None when no run has them."""
    tims = [r["timings"] for r in runs if r.get("timings")]
    if not tims:
        return None
    keys = {k: None for t in tims for k in t["phases_s"]}
    out = {k: _median([t["phases_s"].get(k, 0.0) for t in tims]) for k in keys}
    progs = {k: None for t in tims for k in t.get("compile_s", {})}
    out.update({f"compilation.{k}": _median([t["compile_s"].get(k, 0.0) for t in tims]) for k in progs})
    out["total"] = _median([t["total_s"] for t in tims])
    return {k: round(v, 3) for k, v in out.items() if v is not None}


def first_satisfaction_per_seed(seeds_csv: Path, seeds: Sequence[int]) -> list[dict]:
    """first_satisfaction for each seed of a vmapped run, from its seeds.csv."""
    by = satisfaction_by_seed(seeds_csv, seed_column=True)
    return [{"seed": s, **by.get(str(s), _no_satisfaction())} for s in seeds]


def run_vmapped(config: str, seeds: Sequence[int], run_dir: Path, overrides: Sequence[str], *,
                timeout: float | None, final_eval: bool, compile_cache: Path | None = None) -> list[dict]:
    if list(seeds) != list(range(seeds[0], seeds[0] + len(seeds))):
        raise ValueError(f"--vmap-seeds needs consecutive seeds, got {list(seeds)}")
    rec = run_seed(config, seeds[0], run_dir, [*overrides, f"sac.num_seeds={len(seeds)}"],
                   timeout=timeout, final_eval=final_eval, compile_cache=compile_cache)
    per = first_satisfaction_per_seed(run_dir / "seeds.csv", seeds)
    shared = {k: rec[k] for k in ("command", "returncode", "process_wall_s", "timings") if k in rec}
    return [{**p, **shared, "vmapped_seeds": len(seeds)} for p in per]


def _median(xs):
    xs = sorted(xs)
    n = len(xs)
    if n == 0:
        return None
    m = xs[n // 2] if n % 2 else 0.5 * (xs[n // 2 - 1] + xs[n // 2])
    return None if not math.isfinite(m) else m


def summarize_config(runs: list[dict]) -> dict:
    times = [r["time_to_satisfaction_s"] if r["reached"] else math.inf for r in runs]
    finite = [t for t in times if math.isfinite(t)]
    return {
        "seeds": len(runs), "reached": len(finite),
        "median_s": _median(times),
        "min_s": min(finite) if finite else None,
        "max_s": max(times) if finite and len(finite) == len(times) else (None if not finite else math.inf),
        "spread_s": (max(finite) - min(finite)) if finite and len(finite) == len(times) else None,
        "times_s": [None if not math.isfinite(t) else t for t in times],
        "phases_median_s": median_phases(runs),
    }


def main(argv: Sequence[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    p.add_argument("--quick", action="store_true", help="quickstart config, tiny overrides, one seed (smoke)")
    p.add_argument("--configs", default="", help="comma list of experiment configs (default: the case studies)")
    p.add_argument("--seeds", default="", help="comma list of seeds (default 0,1,2; --quick: 0)")
    p.add_argument("--override", action="append", default=[], metavar="KEY=VALUE",
                   help="extra config override for every run (repeatable)")
    p.add_argument("--runs-dir", default="", help="keep the run directories here (default: a temporary folder)")
    p.add_argument("--timeout", type=float, default=None, help="seconds per run")
    p.add_argument("--final-eval", action="store_true", help="let each run do its final evaluation too")
    p.add_argument("--vmap-seeds", action="store_true",
                   help="train the seeds together in one process per config (sac.num_seeds)")
    p.add_argument("--compile-cache", choices=("cold", "warm"), default="cold",
                   help="cold: every run compiles from scratch; warm: an untimed first run fills the "
                        "persistent compilation cache that the timed runs load")
    p.add_argument("--out", default=None, help="results JSON")
    a = p.parse_args(argv)
    configs = [c for c in a.configs.split(",") if c] or ([str(QUICKSTART)] if a.quick else default_configs())
    seeds = [int(s) for s in a.seeds.split(",") if s] or ([0] if a.quick else [0, 1, 2])
    overrides = (list(QUICK_OVERRIDES) if a.quick else []) + list(a.override)
    for c in configs:
        if not Path(c).is_file():
            p.error(f"no such config {c}")
    tmp = None
    runs_dir = Path(a.runs_dir) if a.runs_dir else Path(tmp := tempfile.mkdtemp(prefix="tts_"))
    rows = []
    stems = [Path(c).stem for c in configs]
    try:
        for c in configs:
            # a config's name: its file's stem, with its folder's where two share one
            # (experiments/spacecraft.toml and experiments/paper/spacecraft.toml)
            stem = Path(c).stem if stems.count(Path(c).stem) == 1 else f"{Path(c).parent.name}_{Path(c).stem}"
            runs = []
            cache, warmup = None, None
            if a.compile_cache == "warm":
                cache = runs_dir / f"{stem}.xla"
                shutil.rmtree(cache, ignore_errors=True)
                warm = [*overrides, f"sac.num_seeds={len(seeds)}"] if a.vmap_seeds else list(overrides)
                warmup = run_seed(c, seeds[0], runs_dir / f"{stem}_warmup", warm, timeout=a.timeout,
                                  final_eval=False, compile_cache=cache)
                warmup = {k: warmup[k] for k in ("command", "returncode", "process_wall_s",
                                                 "time_to_satisfaction_s") if k in warmup}
                print(f"{stem} warm-up (untimed): process {warmup['process_wall_s']:.1f} s", file=sys.stderr)
            if a.vmap_seeds:
                recs = run_vmapped(c, seeds, runs_dir / f"{stem}_seeds", overrides, timeout=a.timeout,
                                   final_eval=a.final_eval, compile_cache=cache)
            else:
                recs = (run_seed(c, s, runs_dir / f"{stem}_seed{s}", overrides, timeout=a.timeout,
                                 final_eval=a.final_eval, compile_cache=cache) for s in seeds)
            for rec in recs:
                s = rec["seed"]
                t = rec["time_to_satisfaction_s"]
                print(f"{stem} seed {s}: " + (f"100% at {t:.1f} s ({rec['env_steps_at_satisfaction']:,} env steps)"
                                              if rec["reached"] else
                                              f"not reached (last eval {rec['last_eval_satisfaction']}, "
                                              f"rc {rec['returncode']})") + f"; process {rec['process_wall_s']:.1f} s",
                      file=sys.stderr, flush=True)
                if rec.get("timings"):
                    ph = rec["timings"]["phases_s"]
                    print("  " + ", ".join(f"{k} {v:.1f}" for k, v in ph.items() if v >= 0.05)
                          + f"; compile by program {rec['timings']['compile_s']}; cpu "
                          f"{rec.get('process_cpu_s', 0):.1f} s; load {rec.get('loadavg_1min')}",
                          file=sys.stderr, flush=True)
                runs.append(rec)
            rows.append({"config": os.path.relpath(c, ROOT), "name": stem, **summarize_config(runs),
                         **({"warmup": warmup} if warmup else {}), "runs": runs})
    finally:
        if tmp:
            shutil.rmtree(tmp, ignore_errors=True)
    try:
        import jax
        jax_v, device = jax.__version__, f"{len(jax.devices())} x {jax.devices()[0].device_kind}"
    except Exception:  # pragma: no cover
        jax_v, device = None, None
    result = {
        "benchmark": "time_to_satisfaction", "quick": a.quick, "seeds": seeds, "overrides": overrides,
        "compile_cache": a.compile_cache,
        "vmapped_seeds": a.vmap_seeds,
        "machine": {"host": platform.node(), "cpu_count": os.cpu_count(), "platform": platform.platform(),
                    "loadavg": list(os.getloadavg()) if hasattr(os, "getloadavg") else None},
        "jax": jax_v, "device": device, "time": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "summary": {r["name"]: (f"{r['median_s']:.1f} s" if r["median_s"] is not None else "not reached")
                    + f" ({r['reached']}/{r['seeds']} seeds)" for r in rows},
        "configs": rows,
    }
    print(f"{'config':28s} {'seeds':>5s} {'reached':>7s} {'median s':>9s} {'min s':>7s} {'max s':>7s}")
    for r in rows:
        f = lambda v: "-" if v is None else ("inf" if v == math.inf else f"{v:.1f}")
        print(f"{r['name']:28s} {r['seeds']:5d} {r['reached']:7d} {f(r['median_s']):>9s} {f(r['min_s']):>7s} "
              f"{f(r['max_s']):>7s}")
    name = "time_to_satisfaction" + ("_warm" if a.compile_cache == "warm" else "") + ("_quick" if a.quick else "")
    out = Path(a.out) if a.out else HERE / "results" / f"{name}.json"
    out.parent.mkdir(parents=True, exist_ok=True)

    def clean(x):
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, list):
            return [clean(v) for v in x]
        return None if isinstance(x, float) and not math.isfinite(x) else x

    out.write_text(json.dumps(clean(result), indent=1) + "\n")
    print(f"wrote {out}", file=sys.stderr)
    return clean(result)


if __name__ == "__main__":
    main()
