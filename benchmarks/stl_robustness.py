"""Throughput of STL robustness: stt_rl.stl against stljax, same formulas and data, same run.

    python benchmarks/stl_robustness.py            # phi1 B=1024 T=351; nested B=1024 T=2000
    python benchmarks/stl_robustness.py --quick    # tiny sizes, a smoke test

Each timing is a warm-up call (compiles) and then the median of --reps calls, each ended by
``block_until_ready``. stljax evaluates one signal at a time (``vmap`` over the batch) and builds
T x T masks (its until a stack of them), so it runs in chunks of --stljax-chunk trajectories;
when its memory per trajectory is too large for the whole batch it is timed on
--stljax-max trajectories and its throughput is reported per trajectory, marked "extrapolated".
Writes benchmarks/results/stl_robustness.json (or --out).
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
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from stt_rl.stl import (
    Always, And, Box, Eventually, InRegion, Linear, Not, Or, Until, interval_samples, parse,
    robustness, robustness_trace, box,
)

PHI1 = "G[0,35] in(S) & G[15,20] in(G1) & F[33,35] in(G2) & G[0,20] !in(O1) & G[20,30] !in(O2)"
PHI1_REGIONS = {
    "S": box(x=(0, 30), y=(0, 20)), "G1": box(x=(16, 19), y=(10, 13)),
    "G2": box(x=(25, 30), y=(1, 4)), "O1": box(x=(10, 12), y=(0, 15)),
    "O2": box(x=(22, 23), y=(6, 7)),
}
NESTED = "F[0,50] G[0,20] (x >= 5 | y <= 8) & (x <= 20 U[0,30] y >= 12)"


def _timeit(fn, reps: int) -> float:
    jax.block_until_ready(fn())  # warm-up: compile
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def _signals(B: int, T: int, n: int, seed: int) -> np.ndarray:
    """Smooth random walks around the turtlebot workspace."""
    rng = np.random.default_rng(seed)
    steps = rng.normal(0.0, 0.3, size=(B, T, n))
    start = rng.uniform(0, 20, size=(B, 1, n))
    return (start + np.cumsum(steps, axis=1)).astype(np.float32)


# ---------------------------------------------------------------- stljax translation

def _to_stljax(f, names, dt):
    """The same formula in stljax 1.1.x (intervals in samples)."""
    import stljax.formula as S

    idx = {n: i for i, n in enumerate(names)}

    def pred(terms):
        terms = tuple(terms)
        return S.Predicate("+".join(n for n, _ in terms),
                           lambda s, terms=terms: sum(c * s[..., idx[n]] for n, c in terms))

    def go(g):
        if isinstance(g, Linear):
            p = pred(g.terms)
            return (S.GreaterThan(p, g.bound) if g.op in (">=", ">") else S.LessThan(p, g.bound))
        if isinstance(g, InRegion) and isinstance(g.region, Box):
            faces = []
            for n, lo, hi in g.region.bounds:
                p = pred(((n, 1.0),))
                faces += [S.GreaterThan(p, lo), S.LessThan(p, hi)]
            out = faces[0]
            for q in faces[1:]:
                out = S.And(out, q)
            return out
        if isinstance(g, Not):
            return S.Negation(go(g.arg))
        if isinstance(g, (And, Or)):
            op = S.And if isinstance(g, And) else S.Or
            out = go(g.args[0])
            for a in g.args[1:]:
                out = op(out, go(a))
            return out
        if isinstance(g, (Always, Eventually)):
            ka, kb = interval_samples(g.a, g.b, dt)
            return (S.Always if isinstance(g, Always) else S.Eventually)(go(g.arg), interval=[ka, kb])
        if isinstance(g, Until):
            ka, kb = interval_samples(g.a, g.b, dt)
            return S.Until(go(g.lhs), go(g.rhs), interval=[ka, kb])
        raise NotImplementedError(type(g).__name__)

    return go(f)


def _stljax_version() -> str | None:
    try:
        from importlib.metadata import version

        return version("stljax")
    except Exception:
        return None


# ---------------------------------------------------------------- cases

def bench_case(name, formula, names, dt, B, T, reps, stljax_chunk, stljax_max, seed=0):
    X = jnp.asarray(_signals(B, T, len(names), seed))
    row = {"case": name, "formula": str(formula), "B": B, "T": T, "dt": dt}
    t = _timeit(lambda: robustness(formula, X, dt, variables=names), reps)
    row["ours_rho0_s"] = t
    row["ours_rho0_traj_per_s"] = B / t
    t = _timeit(lambda: robustness_trace(formula, X, dt, variables=names), reps)
    row["ours_trace_s"] = t
    row["ours_trace_traj_per_s"] = B / t
    ours = {u: np.asarray(robustness(formula, X, dt, variables=names, until=u))
            for u in ("paper", "standard")}

    if _stljax_version() is None:
        row["stljax"] = "not installed (pip install stljax==1.1.3)"
        return row
    phi = _to_stljax(formula, names, dt)
    one = jax.jit(jax.vmap(lambda s: phi.robustness(s)))
    nb = min(B, stljax_max)
    chunk = min(stljax_chunk, nb)
    Xs = X[:nb]

    def run_stljax():
        return [one(Xs[i:i + chunk]) for i in range(0, nb - nb % chunk, chunk)]

    try:
        t = _timeit(run_stljax, reps)
        done = (nb // chunk) * chunk
        vals = np.concatenate([np.asarray(v) for v in run_stljax()])
        row["stljax_s_measured"] = t
        row["stljax_traj_measured"] = done
        row["stljax_traj_per_s"] = done / t
        row["stljax_extrapolated"] = done < B
        # stljax's until asks phi1 on [t, t1] (t1 included): for U[0,b] that is our "paper"
        # convention. G and F agree exactly.
        for u in ("paper", "standard"):
            row[f"max_abs_diff_vs_ours_{u}"] = float(np.max(np.abs(vals - ours[u][:done])))
        row["speedup_rho0"] = row["ours_rho0_traj_per_s"] / row["stljax_traj_per_s"]
        row["speedup_trace"] = row["ours_trace_traj_per_s"] / row["stljax_traj_per_s"]
    except Exception as e:  # out of memory, or an API change
        row["stljax"] = f"failed: {type(e).__name__}: {str(e)[:200]}"
    return row


def main(argv: Sequence[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="tiny sizes (smoke test)")
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--nested-dt", type=float, default=1.0,
                    help="dt of the nested case (stljax's until needs O(T^2 w) memory)")
    ap.add_argument("--stljax-chunk", type=int, default=16)
    ap.add_argument("--stljax-max", type=int, default=64,
                    help="most trajectories stljax is timed on (the rest is extrapolated)")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "stl_robustness.json"))
    args = ap.parse_args(argv)

    B = 8 if args.quick else args.batch
    T1, T2 = 351, (200 if args.quick else 2000)
    reps = 2 if args.quick else args.reps
    phi1 = parse(PHI1, variables=("x", "y", "theta"), regions=PHI1_REGIONS)
    nested = parse(NESTED, variables=("x", "y"))
    if args.quick:
        nested = parse("F[0,5] G[0,2] (x >= 5 | y <= 8) & (x <= 20 U[0,3] y >= 12)",
                       variables=("x", "y"))
    rows = [
        bench_case("phi1", phi1, ("x", "y", "theta"), 0.1, B, T1, reps,
                   args.stljax_chunk, B if args.quick else args.stljax_max * 4),
        bench_case("nested", nested, ("x", "y"), args.nested_dt, B, T2, reps,
                   min(args.stljax_chunk, 2), 4 if args.quick else args.stljax_max // 4),
    ]
    dev = jax.devices()[0]
    result = {
        "machine": {"processor": platform.processor(), "platform": platform.platform(),
                    "cpu_count": os.cpu_count(), "python": sys.version.split()[0],
                    "jax": jax.__version__, "device": f"{dev.platform}:{dev.device_kind}",
                    "stljax": _stljax_version()},
        "quick": args.quick, "reps": reps, "cases": rows,
    }
    print(f"{'case':8} {'B':>5} {'T':>5} {'ours rho(0) traj/s':>19} {'ours trace traj/s':>18} "
          f"{'stljax traj/s':>14} {'x (rho0)':>9} {'x (trace)':>9}")
    for r in rows:
        sj = r.get("stljax_traj_per_s")
        print(f"{r['case']:8} {r['B']:5d} {r['T']:5d} {r['ours_rho0_traj_per_s']:19.1f} "
              f"{r['ours_trace_traj_per_s']:18.1f} "
              + (f"{sj:14.1f} {r['speedup_rho0']:9.1f} {r['speedup_trace']:9.1f}"
                 + ("  (stljax extrapolated)" if r["stljax_extrapolated"] else "")
                 if sj else f"{r.get('stljax', '')}"))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    print(f"wrote {out}")
    return result


if __name__ == "__main__":
    main()
