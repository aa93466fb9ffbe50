"""Tube synthesis time for the three case studies (experiments/specs/phi{1,2,3}.toml).

For each case: the cold time (first call in this process: includes the jit compilation of the
verifier's monitor) and the median of N warm runs (default 5; --quick: 3). Prints a table and
writes benchmarks/results/tube_synthesis.json with the machine's details.

    python benchmarks/tube_synthesis.py [--quick] [--runs N] [--out FILE]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
CASES = {"phi1": "turtlebot, ball over (x, y)", "phi2": "cart-pole, rect over (x, theta)",
         "phi3": "spacecraft, rect over (w1, w2, w3)"}
PAPER_S = {"phi1": 60.0, "phi2": 25.0, "phi3": 0.91}


def _machine() -> dict:
    import jax
    import numpy as np
    import scipy

    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "platform": platform.platform(), "numpy": np.__version__, "scipy": scipy.__version__,
            "jax": jax.__version__}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="3 warm runs instead of 5")
    ap.add_argument("--runs", type=int)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "tube_synthesis.json"))
    a = ap.parse_args(argv)
    runs = a.runs or (3 if a.quick else 5)
    from stt_rl.tubes import synthesize

    rows = []
    for name, what in CASES.items():
        path = ROOT / "experiments" / "specs" / f"{name}.toml"
        kw = dict(tomllib.loads(path.read_text()).get("tube", {}))
        t0 = time.perf_counter()
        tube = synthesize(path, **kw)
        cold = time.perf_counter() - t0
        warm, solve = [], []
        for _ in range(runs):
            t0 = time.perf_counter()
            tube = synthesize(path, **kw)
            warm.append(time.perf_counter() - t0)
            solve.append(tube.meta["synthesis"]["time_solve_s"])
        m = tube.meta["synthesis"]
        rows.append({"case": name, "what": what, "cold_s": cold, "warm_median_s": statistics.median(warm),
                     "warm_s": warm, "solve_median_s": statistics.median(solve), "margin": tube.margin,
                     "binaries": m["binaries"], "constraints": m["constraints"],
                     "basis": f"{tube.basis.kind} degree {tube.basis.degree} x {tube.basis.segments}",
                     "paper_s": PAPER_S[name]})
    out = {"benchmark": "tube_synthesis", "runs": runs, "machine": _machine(),
           "time": time.strftime("%Y-%m-%dT%H:%M:%S"), "results": rows,
           "note": "warm = whole synthesize() call: compile, MILP (HiGHS), verify; cold adds the "
                   "verifier's jit compilation"}
    hdr = f"{'case':5} {'what':36} {'cold s':>7} {'warm s':>7} {'solve s':>8} {'margin':>7} {'bin':>4} {'paper s':>8}"
    print(hdr)
    print("-" * len(hdr))
    for r in rows:
        print(f"{r['case']:5} {r['what']:36} {r['cold_s']:7.3f} {r['warm_median_s']:7.3f} "
              f"{r['solve_median_s']:8.3f} {r['margin']:7.4f} {r['binaries']:4d} {r['paper_s']:8.2f}")
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {a.out}")
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
    sys.exit(0)
