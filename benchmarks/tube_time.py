"""The planned tube's time per spec-suite spec, cold: each spec in a fresh process, as a user's
``python -m stt_rl.train`` gets it (no persistent compile cache unless --compile-cache).

For every ``benchmarks/spec_suite/specs/*.toml`` a child process imports stt_rl (timed apart),
then builds the run's tube exactly as the trainer does (``task.tube_of``: the MILP warm start,
the reference plan, the certified tube around it) and reports per phase -- MILP, plan,
tube-around -- its wall and CPU (user + sys) time and how much of the wall time went to JAX's
compilation (tracing, lowering, XLA backend compile; ``jax.monitoring`` events) and the count of
compiled programs, the rest being execution. Also the reference's robustness, the tube's certified
margin and the reference's peak input over its limit, and the machine's load average before and
after. Writes benchmarks/results/tube_time_cpu.json; ``--baseline FILE`` (an earlier output of
this script) adds that run's numbers per spec as ``baseline``.

    python -m benchmarks.tube_time [--specs NAME,...] [--out FILE] [--baseline FILE] [--quick]

``--quick`` (the smoke test, ``python -m benchmarks --quick``): one spec, QUICK_SPEC.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SPECS = ROOT / "benchmarks" / "spec_suite" / "specs"
DEFAULT_OUT = ROOT / "benchmarks" / "results" / "tube_time_cpu.json"
QUICK_SPEC = "spacecraft_spinup_axis3"  # the quickest to plan
COMPILE_EVENTS = {"/jax/core/compile/jaxpr_trace_duration": "trace",
                  "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower",
                  "/jax/core/compile/backend_compile_duration": "compile"}


def _clock() -> tuple[float, float]:
    t = os.times()
    return time.perf_counter(), t.user + t.system


def child(spec_path: str) -> dict:
    """Build one spec's tube in this (fresh) process; the phases' times as a dict."""
    w0, c0 = _clock()
    import jax

    events: list[tuple[float, str, float]] = []

    def listen(name, dur, **_):
        if name in COMPILE_EVENTS:
            events.append((time.perf_counter(), COMPILE_EVENTS[name], float(dur)))

    jax.monitoring.register_event_duration_secs_listener(listen)
    from stt_rl import plan, task
    import stt_rl.plan as plan_pkg

    w1, c1 = _clock()
    marks: dict[str, tuple] = {}

    def timed(name, fn):
        def run(*a, **k):
            start = _clock()
            try:
                return fn(*a, **k)
            finally:
                marks[name] = (start, _clock())
        return run

    # The phases are plan_tube's three calls; wrapping them times each one, nothing else changes.
    plan_pkg.synthesize = timed("milp", plan_pkg.synthesize)
    plan_pkg.plan_reference = timed("plan", plan_pkg.plan_reference)
    plan_pkg.tube_around = timed("tube_around", plan_pkg.tube_around)
    cfg = task.load_config(spec_path)
    spec = task.spec_of(cfg)
    env_cfg = task.env_config(cfg, spec)
    w2, c2 = _clock()
    error = None
    try:
        tube = task.tube_of(cfg, spec, env_cfg.dt, env_cfg)
    except plan.PlanInfeasibleError as e:
        tube, error = None, str(e)
    w3, c3 = _clock()
    phases = {}
    for name, ((ws, cs), (we, ce)) in marks.items():
        inside = [(kind, d) for t, kind, d in events if ws <= t <= we]
        comp = {k: sum(d for kind, d in inside if kind == k) for k in ("trace", "lower", "compile")}
        compile_s = sum(comp.values())
        phases[name] = {"wall_s": we - ws, "cpu_s": ce - cs, "compile_s": compile_s,
                        "execute_s": max(0.0, we - ws - compile_s), "programs": sum(1 for k, _ in inside if k == "compile"),
                        **{f"{k}_s": v for k, v in comp.items() if k != "compile"},
                        "xla_compile_s": comp["compile"]}
    out = {"spec": Path(spec_path).stem, "env": cfg.env.name, "dt": float(env_cfg.dt),
           "horizon": float(spec.horizon), "steps": int(round(float(spec.horizon) / float(env_cfg.dt))),
           "import_wall_s": w1 - w0, "import_cpu_s": c1 - c0, "setup_wall_s": w2 - w1,
           "tube_wall_s": w3 - w2, "tube_cpu_s": c3 - c2,
           "compile_s": sum(d for t, _, d in events if w2 <= t <= w3),
           "programs": sum(1 for t, k, _ in events if w2 <= t <= w3 and k == "compile"),
           "phases": phases, "error": error}
    if tube is not None:
        ref = tube.meta.get("reference", {})
        out.update({"robustness": ref.get("robustness"), "margin": float(tube.margin),
                    "peak_input_ratio": ref.get("peak_input_ratio"), "planned": bool(ref)})
    return out


def _run_one(path: Path, timeout: float, cache: str | None) -> dict:
    env = dict(os.environ)
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    if cache:
        env["JAX_COMPILATION_CACHE_DIR"] = cache
        env["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    try:
        p = subprocess.run([sys.executable, "-m", "benchmarks.tube_time", "--child", str(path)], cwd=ROOT,
                           env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"spec": path.stem, "error": f"timed out after {timeout:g} s"}
    rec = {"spec": path.stem, "error": f"exit {p.returncode}: {p.stderr.strip().splitlines()[-1:]}"}
    for line in p.stdout.splitlines():
        if line.startswith("TUBE_TIME "):
            rec = json.loads(line[len("TUBE_TIME "):])
    rec["process_wall_s"] = time.perf_counter() - t0
    rec["load_before"], rec["load_after"] = list(load0), list(os.getloadavg())
    return rec


def _row(r: dict) -> str:
    if "tube_wall_s" not in r:
        return f"{r['spec']:40} {r.get('error')}"
    ph = r["phases"]
    get = lambda k, f: ph.get(k, {}).get(f, float("nan"))  # noqa: E731
    rob = r.get("robustness")
    return (f"{r['spec']:40} {r['tube_wall_s']:6.1f} {r['tube_cpu_s']:6.1f} {get('milp', 'wall_s'):5.1f} "
            f"{get('plan', 'wall_s'):5.1f} {get('tube_around', 'wall_s'):5.1f} {r['compile_s']:5.1f} "
            f"{r['programs']:4d} {rob if rob is not None else float('nan'):7.3f} {r.get('margin', float('nan')):7.3f} "
            f"{r.get('peak_input_ratio') or float('nan'):5.2f} {r['load_before'][0]:4.1f}")


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--specs", help="comma-separated spec names (default: every suite spec)")
    ap.add_argument("--out", default=str(DEFAULT_OUT))
    ap.add_argument("--baseline", help="an earlier output of this script, joined per spec as 'baseline'")
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds per spec (default 600)")
    ap.add_argument("--compile-cache", help="a persistent compile cache folder (default: none, cold)")
    ap.add_argument("--quick", action="store_true", help=f"smoke run: {QUICK_SPEC} only")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.quick:
        if a.specs:
            ap.error("--quick plans one spec; leave out --specs")
        a.specs = QUICK_SPEC
    if a.child:
        print("TUBE_TIME " + json.dumps(child(a.child)), flush=True)
        return {}
    paths = sorted(SPECS.glob("*.toml"))
    if a.specs:
        want = [s.strip() for s in a.specs.split(",") if s.strip()]
        unknown = sorted(set(want) - {p.stem for p in paths})
        if unknown:
            ap.error(f"--specs: no such suite spec: {', '.join(unknown)}")
        paths = [p for p in paths if p.stem in want]
    base = {}
    if a.baseline:
        base = {r["spec"]: r for r in json.loads(Path(a.baseline).read_text())["results"]}
    print(f"{'spec':40} {'tube':>6} {'cpu':>6} {'milp':>5} {'plan':>5} {'tube~':>5} {'comp':>5} "
          f"{'prog':>4} {'rho':>7} {'margin':>7} {'peak':>5} {'load':>4}")
    rows = []
    for p in paths:
        r = _run_one(p, a.timeout, a.compile_cache)
        if p.stem in base:
            b = base[p.stem]
            r["baseline"] = {k: b.get(k) for k in ("tube_wall_s", "tube_cpu_s", "compile_s", "programs",
                                                   "robustness", "margin", "peak_input_ratio", "phases",
                                                   "load_before", "error")}
        rows.append(r)
        print(_row(r), flush=True)
    import jax

    out = {"benchmark": "tube_time", "quick": a.quick, "time": time.strftime("%Y-%m-%dT%H:%M:%S"),
           "machine": {"cores": os.cpu_count(), "python": platform.python_version(),
                       "platform": platform.platform(), "jax": jax.__version__},
           "compile_cache": a.compile_cache, "results": rows,
           "note": "each spec in a fresh process; tube = task.tube_of (MILP + plan + tube around); "
                   "wall and CPU (user+sys) seconds; compile = JAX tracing + lowering + XLA compile "
                   "inside the phase, execute = the rest of its wall time; import excluded "
                   "(import_wall_s); load = 1-min load average before the spec (2-core machine)"}
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {a.out}")
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
