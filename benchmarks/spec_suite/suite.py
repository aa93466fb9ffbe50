"""The spec suite's runner: trains every suite spec from its minimal config with the defaults, on
several seeds, each run a ``python -m stt_rl.train`` subprocess with a wall-clock budget, and
reports per spec and seed:

- the tube time, from the run's tube.json: the synthesizer's ``synthesis.time_total_s`` (or the
  sum of its ``time_*_s`` parts) plus any planning/reference timing recorded outside it, with the
  keys used listed in ``tube_time_keys``; and the trainer's own "tube: ... in X s" log line
  (``tube_time_log_s``), the whole tube step as the command saw it;
- the satisfaction judged by the STL monitor: the final evaluation's eval.json ``satisfaction``
  (its rollouts, 1000 by default) and the last ``eval_satisfaction`` in metrics.csv;
- the time to 100%: the ``wall_time_s`` (the trainer's clock, from the command's start, imports,
  tube and compilation included) of the first metrics.csv row with ``eval_satisfaction >= 1``;
- the peak input over its limit: eval.json ``input_ratio_max`` (else the last evaluation's).

A run still training at the budget is killed and counts as "not reached"; one that reached 100%
in time gets ``--final-eval-grace`` more seconds for its final evaluation. ``--vmap-seeds`` trains
the seeds in one process (``sac.num_seeds``; per-seed evaluations from its seeds.csv and the
``per_seed`` entries of its eval.json), for a GPU.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path
from typing import Any, Sequence

from benchmarks.spec_suite.runs import as_float, read_eval, read_metrics, read_seeds, read_tube, tube_time_from_log

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
SPECS_DIR = HERE / "specs"
DEFAULT_OUT = ROOT / "benchmarks" / "results" / "spec_suite.json"
DEFAULT_RUNS = ROOT / "runs" / "spec_suite"
QUICK_SPEC = "spacecraft_spinup_axis3"
# --quick: the whole path (tube, JIT, a few chunks of training, evaluations, final evaluation)
# in well under a minute on 2 cores; it is not expected to reach 100%.
QUICK_OVERRIDES = (
    "run.total_steps=2048", "run.eval_every=1024", "run.eval_episodes=16", "run.final_eval_episodes=16",
    "sac.num_envs=16", "sac.learning_starts=256", "sac.buffer_size=4096", "sac.batch_size=64",
    "sac.updates_per_step=1", "sac.hidden_sizes=[32,32]", "run.tensorboard=false", "run.figures=false",
)
QUICK_BUDGET_S = 300.0  # only a hung run meets it: the quick run takes 20-90 s on a (loaded) 2-core CPU
STATUSES = ("reached", "not reached", "failed")


# --------------------------------------------------------------------------- specs


def list_specs() -> list[str]:
    """The suite's spec names (the configs in specs/, without .toml), sorted."""
    return sorted(p.stem for p in SPECS_DIR.glob("*.toml"))


def spec_info(name: str) -> dict:
    """Env name, horizon and formula of a suite config."""
    doc = tomllib.loads((SPECS_DIR / f"{name}.toml").read_text())
    return {"env": doc["env"]["name"], "horizon_s": float(doc["spec"]["horizon"]),
            "formula": doc["spec"]["formula"], "tube_shape": doc.get("tube", {}).get("shape")}


# --------------------------------------------------------------------------- running


def run_process(cmd: Sequence[str], log_path: Path, metrics_csv: Path, *, budget_s: float,
                final_eval_grace_s: float) -> dict:
    """Run ``cmd`` (its own process group) with its output in ``log_path``; kill it at
    ``budget_s`` unless metrics.csv shows 100% already, then at ``budget_s + final_eval_grace_s``."""
    t0 = time.time()
    killed = None
    with open(log_path, "w") as log:
        proc = subprocess.Popen(list(cmd), stdout=log, stderr=subprocess.STDOUT, cwd=str(ROOT),
                                start_new_session=True)
        try:
            while proc.poll() is None:
                el = time.time() - t0
                if el > budget_s:
                    reached = read_metrics(metrics_csv)["reached"]
                    if not reached or el > budget_s + final_eval_grace_s:
                        killed = "final-eval grace" if reached else "budget"
                        _kill(proc)
                        break
                time.sleep(0.5)
        except BaseException:  # Ctrl-C: take the training process down with us
            _kill(proc)
            raise
    return {"returncode": proc.returncode, "killed": killed, "process_wall_s": time.time() - t0}


def _kill(proc: subprocess.Popen) -> None:
    for sig, wait in ((signal.SIGTERM, 10.0), (signal.SIGKILL, 10.0)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=wait)
            return
        except subprocess.TimeoutExpired:
            continue


def train_command(name: str, seed: int, run_dir: Path, overrides: Sequence[str], compile_cache: Path | None,
                  num_seeds: int = 1) -> list[str]:
    cmd = [sys.executable, "-m", "stt_rl.train"]
    if compile_cache is not None:  # the train CLI's option; run.compile_cache only switches it on or off
        cmd += ["--compile-cache", str(compile_cache)]
    cmd += [str(SPECS_DIR / f"{name}.toml"), f"run.seed={seed}", f"run.out_dir={run_dir}",
            "run.stop_at_satisfaction=true"]
    if num_seeds > 1:
        cmd.append(f"sac.num_seeds={num_seeds}")
    return cmd + list(overrides)


def _status(rec: dict) -> str:
    if rec["reached"]:
        return "reached"
    if rec["killed"] or rec["returncode"] == 0:
        return "not reached"
    return "failed"


def _error_line(log: str) -> str | None:
    lines = [ln for ln in log.splitlines() if ln.strip()]
    for ln in reversed(lines):
        if re.match(r"^(config|spec|tube) error:|^\w*Error\b|^error:", ln):
            return ln[:500]
    return lines[-1][:500] if lines else None


def run_spec(name: str, seeds: Sequence[int], runs_dir: Path, overrides: Sequence[str], *, budget_s: float,
             final_eval_grace_s: float, vmap_seeds: bool, cache: str) -> list[dict]:
    """Train spec ``name`` on ``seeds`` (one process each, or one for all with vmap_seeds)."""
    groups = [list(seeds)] if vmap_seeds else [[s] for s in seeds]
    if vmap_seeds and list(seeds) != list(range(seeds[0], seeds[0] + len(seeds))):
        raise ValueError(f"--vmap-seeds needs consecutive seeds (seed i is run.seed + i), got {list(seeds)}")
    shared_cache = runs_dir / f"{name}.xla"
    if cache == "shared":
        shutil.rmtree(shared_cache, ignore_errors=True)
    recs = []
    for group in groups:
        tag = f"seed{group[0]}" if len(group) == 1 else f"seeds{group[0]}-{group[-1]}"
        run_dir = runs_dir / f"{name}_{tag}"
        shutil.rmtree(run_dir, ignore_errors=True)
        if cache == "cold":
            xla = runs_dir / f"{name}_{tag}.xla"
            shutil.rmtree(xla, ignore_errors=True)
        else:
            xla = shared_cache
        run_dir.parent.mkdir(parents=True, exist_ok=True)
        cmd = train_command(name, group[0], run_dir, overrides, xla, num_seeds=len(group))
        log_path = runs_dir / f"{name}_{tag}.log"
        proc = run_process(cmd, log_path, run_dir / "metrics.csv", budget_s=budget_s,
                           final_eval_grace_s=final_eval_grace_s)
        if cache == "cold":  # of no use after the run; the run directory (checkpoints too) stays
            shutil.rmtree(xla, ignore_errors=True)
        log = log_path.read_text(errors="replace") if log_path.is_file() else ""
        tube = read_tube(run_dir / "tube.json")
        tube["tube_time_log_s"] = tube_time_from_log(log)
        ev = read_eval(run_dir / "eval.json")
        whole = read_metrics(run_dir / "metrics.csv")
        per = read_seeds(run_dir / "seeds.csv", group) if len(group) > 1 else {group[0]: whole}
        for i, s in enumerate(group):
            m = dict(per[s])
            e = ev
            if ev is not None and len(group) > 1:
                ps = ev.get("per_seed") or []
                e = ps[i] if i < len(ps) else None
            rec = {"seed": s, "command": " ".join(shlex.quote(c) for c in cmd), "run_dir": str(run_dir),
                   **proc, **m, **tube,
                   "final_satisfaction": as_float((e or {}).get("satisfaction")),
                   "final_episodes": (e or {}).get("episodes"),
                   "final_robustness_mean": as_float((e or {}).get("robustness_mean")),
                   "final_robustness_min": as_float((e or {}).get("robustness_min")),
                   "input_ratio_max": as_float((e or {}).get("input_ratio_max")),
                   "input_ratio_source": "eval.json" if e is not None else "metrics.csv"}
            if rec["input_ratio_max"] is None:
                rec["input_ratio_max"] = whole.get("last_eval_input_ratio_max")
            if len(group) > 1:
                rec["vmapped_seeds"] = len(group)
            rec["status"] = _status(rec)
            if rec["status"] == "failed":
                rec["error"] = _error_line(log)
                rec["log_tail"] = log[-3000:]
            recs.append(rec)
            t = rec["time_to_100_s"]
            print(f"{name} seed {s}: " + (f"100% at {t:.1f} s ({rec['env_steps_at_100']:,} env steps)"
                                          if rec["reached"] else f"{rec['status']} (last evaluation "
                                          f"{_pct(rec['last_eval_satisfaction'])}"
                                          + (f", killed at the {rec['killed']}" if rec["killed"] else "")
                                          + (f": {rec['error']}" if rec.get("error") else "") + ")")
                  + f"; tube {_s(rec['tube_time_s'])}; process {proc['process_wall_s']:.1f} s",
                  file=sys.stderr, flush=True)
    return recs


# --------------------------------------------------------------------------- summary and report


def _median(xs: Sequence[float]) -> float | None:
    xs = sorted(xs)
    if not xs:
        return None
    n = len(xs)
    m = xs[n // 2] if n % 2 else 0.5 * (xs[n // 2 - 1] + xs[n // 2])
    return m if math.isfinite(m) else None


def summarize(runs: list[dict]) -> dict:
    """Seeds at 100%, the median time to 100% (a seed not at 100% counts as infinite), its range,
    the median tube time, the lowest final satisfaction and the highest peak input."""
    times = [r["time_to_100_s"] if r["reached"] else math.inf for r in runs]
    done = [t for t in times if math.isfinite(t)]
    tube = [r["tube_time_s"] for r in runs if r.get("tube_time_s") is not None]
    sat = [r["final_satisfaction"] if r["final_satisfaction"] is not None else r["last_eval_satisfaction"]
           for r in runs]
    peak = [r["input_ratio_max"] for r in runs if r["input_ratio_max"] is not None]
    return {"seeds": len(runs), "seeds_at_100": len(done), "failed": sum(r["status"] == "failed" for r in runs),
            "time_to_100_median_s": _median(times), "time_to_100_min_s": min(done) if done else None,
            "time_to_100_max_s": max(done) if done and len(done) == len(times) else None,
            "tube_time_median_s": _median(tube),
            "satisfaction_min": min((s for s in sat if s is not None), default=None),
            "input_ratio_max": max(peak, default=None)}


def _pct(v) -> str:
    return "-" if v is None else f"{100 * v:.1f}%"


def _s(v) -> str:
    return "-" if v is None else f"{v:.1f} s"


def machine_info() -> dict:
    """Platform, CPU, and jax's version, backend and devices (asked of a subprocess, so this
    process never holds an accelerator while the training runs do)."""
    info: dict[str, Any] = {"host": platform.node(), "platform": platform.platform(), "python": platform.python_version(),
                            "cpu_count": os.cpu_count(), "date": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    try:
        with open("/proc/cpuinfo") as f:
            info["cpu_model"] = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), None)
    except OSError:
        info["cpu_model"] = None
    try:
        info["loadavg"] = list(os.getloadavg())
    except OSError:
        pass
    probe = ("import json, jax; d = jax.devices(); print(json.dumps({'jax': jax.__version__, "
             "'backend': jax.default_backend(), 'devices': [f'{x.platform}:{x.device_kind}' for x in d]}))")
    try:
        r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, cwd=str(ROOT))
        info.update(json.loads(r.stdout.strip().splitlines()[-1]))
    except (subprocess.SubprocessError, ValueError, IndexError, OSError) as e:
        info.update(jax=None, backend=None, devices=[], jax_probe_error=f"{type(e).__name__}: {e}"[:300])
    return info


def markdown(result: dict) -> str:
    m = result["machine"]
    lines = [
        f"# Spec suite{' (quick)' if result['quick'] else ''}",
        "",
        f"- command: `{result['command']}`",
        f"- when: {m.get('date')}; {result['wall_s']:.0f} s in all",
        f"- machine: {m.get('cpu_model')}, {m.get('cpu_count')} cores, {m.get('platform')}"
        + (f", load {m['loadavg'][0]:.2f} at the start" if m.get("loadavg") else ""),
        f"- jax {m.get('jax')}, backend {m.get('backend')}, devices {', '.join(m.get('devices') or []) or '-'}",
        f"- seeds {','.join(map(str, result['seeds']))}"
        + (" trained together in one process (sac.num_seeds)" if result["vmap_seeds"] else ", one process each")
        + f"; budget {result['budget_s']:g} s per run; compile cache {result['compile_cache']}"
        + (f"; {result['jobs']} specs at a time" if result.get("jobs", 1) > 1 else "")
        + (f"; overrides `{' '.join(result['overrides'])}`" if result["overrides"] else "; the configs' defaults"),
    ]
    if result.get("complete") is False:
        lines.append(f"- partial: {len(result['specs'])} specs so far (the suite was still running or was stopped)")
    if result.get("reread"):
        lines.append(f"- joined from {len(result['reread']['from'])} results files, the tube times read again from "
                     f"the run directories (`--reread`)")
    lines += [
        "",
        "Time to 100%: from the command's start (imports, tube, compilation included) to the first "
        "evaluation in which the STL monitor finds every rollout satisfied. Satisfaction: the final "
        "evaluation (best checkpoint), else the last one. Peak input: over the input limit.",
        "",
        "| spec | env | horizon | seeds at 100% | time to 100%, median (min-max) | tube time | "
        "satisfaction (lowest seed) | peak input / limit |",
        "|---|---|---:|---|---|---:|---:|---:|",
    ]
    for s in result["specs"]:
        u = s["summary"]
        rng = ""
        if u["time_to_100_min_s"] is not None:
            hi = u["time_to_100_max_s"]
            rng = f" ({u['time_to_100_min_s']:.1f}-{hi:.1f})" if hi is not None else f" ({u['time_to_100_min_s']:.1f}-)"
        med = "not reached" if u["time_to_100_median_s"] is None else f"{u['time_to_100_median_s']:.1f} s"
        fail = f", {u['failed']} failed" if u["failed"] else ""
        peak = "-" if u["input_ratio_max"] is None else f"{u['input_ratio_max']:.3f}"
        lines.append(f"| {s['name']} | {s['env']} | {s['horizon_s']:g} s | {u['seeds_at_100']} of {u['seeds']}{fail} "
                     f"| {med}{rng} | {_s(u['tube_time_median_s'])} | {_pct(u['satisfaction_min'])} | {peak} |")
    failed = [(s["name"], r) for s in result["specs"] for r in s["runs"] if r["status"] == "failed"]
    if failed:
        lines += ["", "Failed runs:", ""]
        lines += [f"- {n} seed {r['seed']}: {(r.get('error') or '').replace('|', '/')}" for n, r in failed]
    return "\n".join(lines) + "\n"


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def reread(paths: Sequence[str], out: Path) -> dict:
    """Results files joined (a later file's spec replaces an earlier one's) with each run's tube
    time read again from its run directory (``runs.read_tube``), summaries and markdown redone."""
    results = [json.loads(Path(f).read_text()) for f in paths]
    specs: dict[str, dict] = {}
    for res in results:
        for sp in res["specs"]:
            for r in sp["runs"]:
                tube = Path(r.get("run_dir") or "") / "tube.json"
                if tube.is_file():
                    r.update(read_tube(tube))
            sp["summary"] = summarize(sp["runs"])
            specs[sp["name"]] = sp
    result = dict(results[0])
    result["specs"] = [specs[n] for n in list_specs() if n in specs]
    result["reread"] = {"from": [str(f) for f in paths], "commands": [r["command"] for r in results],
                        "wall_s": [r["wall_s"] for r in results]}
    result["wall_s"] = sum(r["wall_s"] for r in results)
    result["command"] = " ; ".join(r["command"] for r in results)
    result["counts"] = _counts(result["specs"])
    result.pop("complete", None)  # a join of files, partial ones among them: the reread line says what it is
    return write_results(result, out)


def _counts(specs: list[dict]) -> dict:
    """How many runs ended in each of STATUSES."""
    return {k: sum(r["status"] == k for s in specs for r in s["runs"]) for k in STATUSES}


def write_results(result: dict, out: Path, quiet: bool = False) -> dict:
    """`result` as JSON at `out` and its markdown table beside it (.md), each replaced atomically;
    the table printed too unless ``quiet`` (the partial results written after each spec)."""
    result = _jsonable(result)
    out.parent.mkdir(parents=True, exist_ok=True)
    md = markdown(result)
    for path, text in ((out, json.dumps(result, indent=1) + "\n"), (out.with_suffix(".md"), md)):
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(text)
        os.replace(tmp, path)
    if not quiet:
        print(md)
        print(f"wrote {out} and {out.with_suffix('.md')}", file=sys.stderr)
    return result


# --------------------------------------------------------------------------- CLI


def main(argv: Sequence[str] | None = None) -> dict:
    doc = getattr(sys.modules.get("benchmarks.spec_suite"), "__doc__", None) or __doc__
    p = argparse.ArgumentParser(prog="python -m benchmarks.spec_suite", description=doc.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=doc)
    p.add_argument("--quick", action="store_true",
                   help=f"smoke run: {QUICK_SPEC} only, tiny settings, one seed, a {QUICK_BUDGET_S:g} s budget")
    p.add_argument("--seeds", default="", help="comma list of seeds (default 0,1,2; --quick: 0)")
    p.add_argument("--only", default="", help="comma list of spec names (default: the whole suite)")
    p.add_argument("--budget-s", type=float, default=None,
                   help="wall-clock seconds per run before it is killed as 'not reached' (default 300)")
    p.add_argument("--final-eval-grace-s", type=float, default=180.0,
                   help="extra seconds for the final evaluation of a run at 100%% before the budget")
    p.add_argument("--jobs", type=int, default=1,
                   help="specs trained at the same time (default 1; on a machine with many cores and one GPU, "
                        "several runs share it: the timings then hold for that sharing)")
    p.add_argument("--vmap-seeds", action="store_true", help="train the seeds in one process (sac.num_seeds), for a GPU")
    p.add_argument("--override", action="append", default=[], metavar="KEY=VALUE",
                   help="config override for every run, e.g. sac.num_envs=256 (repeatable)")
    p.add_argument("--compile-cache", choices=("cold", "shared"), default="cold",
                   help="cold: every run compiles from scratch; shared: the runs of a spec share one cache")
    p.add_argument("--runs-dir", default=None, help=f"run directories (default {DEFAULT_RUNS.relative_to(ROOT)}; "
                                                    "--quick: a temporary folder)")
    p.add_argument("--out", default=None, help=f"results JSON (default {DEFAULT_OUT.relative_to(ROOT)}; --quick: a "
                                               "temporary file); the markdown table goes next to it (.md)")
    p.add_argument("--list", action="store_true", help="list the suite's specs and exit")
    p.add_argument("--reread", nargs="+", default=None, metavar="RESULTS_JSON",
                   help="train nothing: read these results files' run directories again (the tube times, "
                        "after a fix of the reader), a later file's spec replacing an earlier one's, and "
                        "write them together to --out")
    a = p.parse_args(argv)
    if a.reread:
        if not a.out:
            p.error("--reread needs --out")
        return reread(a.reread, Path(a.out))
    names = list_specs()
    if a.list:
        for n in names:
            i = spec_info(n)
            print(f"{n:42s} {i['env']:11s} {i['horizon_s']:5g} s  {i['formula']}")
        return {"specs": names}
    only = [s for s in a.only.split(",") if s]
    unknown = [s for s in only if s not in names]
    if unknown:
        p.error(f"--only: unknown spec(s) {unknown}; the suite has: {', '.join(names)}")
    try:
        seeds = [int(s) for s in a.seeds.split(",") if s.strip()] or ([0] if a.quick else [0, 1, 2])
    except ValueError:
        p.error(f"--seeds: expected a comma list of integers, got {a.seeds!r}")
    if a.vmap_seeds and seeds != list(range(seeds[0], seeds[0] + len(seeds))):
        p.error(f"--vmap-seeds: the seeds must be consecutive (seed i is run.seed + i), got {a.seeds}")
    budget = a.budget_s if a.budget_s is not None else (QUICK_BUDGET_S if a.quick else 300.0)
    if not budget > 0:
        p.error(f"--budget-s must be > 0, got {budget:g}")
    if a.jobs < 1:
        p.error(f"--jobs must be >= 1, got {a.jobs}")
    for o in a.override:
        if "=" not in o or "." not in o.split("=", 1)[0]:
            p.error(f"--override {o!r}: expected section.key=value, e.g. sac.num_envs=256")
    selected = only or ([QUICK_SPEC] if a.quick else names)
    overrides = (list(QUICK_OVERRIDES) if a.quick else []) + list(a.override)
    tmp = Path(tempfile.mkdtemp(prefix="spec_suite_")) if a.quick else None
    runs_dir = Path(a.runs_dir) if a.runs_dir else (tmp / "runs" if tmp else DEFAULT_RUNS)
    out = Path(a.out) if a.out else (tmp / "spec_suite_quick.json" if tmp else DEFAULT_OUT)
    t0 = time.time()
    machine = machine_info()

    def one(n: str) -> dict:
        runs = run_spec(n, seeds, runs_dir, overrides, budget_s=budget, final_eval_grace_s=a.final_eval_grace_s,
                        vmap_seeds=a.vmap_seeds, cache=a.compile_cache)
        return {"name": n, "config": str((SPECS_DIR / f"{n}.toml").relative_to(ROOT)), **spec_info(n),
                "summary": summarize(runs), "runs": runs}

    command = "python -m benchmarks.spec_suite " + " ".join(shlex.quote(x) for x in (argv if argv is not None
                                                                                       else sys.argv[1:]))

    def result_of(specs: list[dict], complete: bool) -> dict:
        order = {n: i for i, n in enumerate(selected)}
        specs = sorted(specs, key=lambda s: order[s["name"]])
        return {
            "benchmark": "spec_suite", "schema_version": 1, "quick": a.quick, "command": command,
            "complete": complete, "seeds": seeds, "jobs": a.jobs, "budget_s": budget,
            "final_eval_grace_s": a.final_eval_grace_s, "vmap_seeds": a.vmap_seeds,
            "compile_cache": a.compile_cache, "overrides": overrides, "wall_s": time.time() - t0, "machine": machine,
            "summary": {s["name"]: f"{s['summary']['seeds_at_100']}/{s['summary']['seeds']} at 100%, median "
                        + ("not reached" if s["summary"]["time_to_100_median_s"] is None
                           else f"{s['summary']['time_to_100_median_s']:.1f} s") for s in specs},
            "counts": _counts(specs),
            "specs": specs,
        }

    specs: list[dict] = []

    def done(spec: dict) -> None:  # the results so far, written after every spec: a killed suite keeps them
        specs.append(spec)
        if len(specs) < len(selected):
            write_results(result_of(specs, complete=False), out, quiet=True)

    try:
        if a.jobs == 1:
            for n in selected:
                done(one(n))
        else:  # each run is a subprocess: threads only wait on them
            from concurrent.futures import ThreadPoolExecutor, as_completed
            with ThreadPoolExecutor(a.jobs) as pool:
                for f in as_completed([pool.submit(one, n) for n in selected]):
                    done(f.result())
    finally:
        if tmp and not a.runs_dir:
            shutil.rmtree(tmp / "runs", ignore_errors=True)
    result = result_of(specs, complete=True)
    return write_results(result, out)
