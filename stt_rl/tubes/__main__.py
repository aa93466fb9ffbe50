"""python -m stt_rl.tubes synth SPEC.toml -o tube.json [--shape rect|ball] [--basis ...] [--plot tube.png]
python -m stt_rl.tubes verify TUBE.json SPEC.toml
python -m stt_rl.tubes plot TUBE.json SPEC.toml -o fig.png

Settings come from the spec file's optional [tube] table (same names as synthesize's keyword
arguments), then from the command line.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib
from pathlib import Path

from .tube import TubeInfeasibleError, TubeTimeoutError, load


def _tube_table(path) -> dict:
    try:
        doc = tomllib.loads(Path(path).read_text())
    except (OSError, tomllib.TOMLDecodeError):
        return {}
    return dict(doc.get("tube", {}))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m stt_rl.tubes", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("synth", help="synthesize a tube for a spec")
    s.add_argument("spec")
    s.add_argument("-o", "--out", required=True)
    s.add_argument("--shape", choices=["rect", "ball"])
    s.add_argument("--variables", help="comma-separated tube variables")
    s.add_argument("--basis", choices=["bspline", "bernstein"])
    s.add_argument("--degree", type=int)
    s.add_argument("--segments", type=int)
    s.add_argument("--eta", help="minimum width/radius: a number or JSON {var: width}")
    s.add_argument("--dt", type=float)
    s.add_argument("--time-limit", type=float)
    s.add_argument("--set", action="append", default=[], metavar="KEY=JSON",
                   help="any other synthesize() keyword, e.g. --set smoothness=0.1")
    s.add_argument("--plot", help="also write a figure")
    v = sub.add_parser("verify", help="certified margin of a tube for a spec")
    v.add_argument("tube")
    v.add_argument("spec")
    v.add_argument("--dt", type=float)
    p = sub.add_parser("plot", help="figure of a tube")
    p.add_argument("tube")
    p.add_argument("spec", nargs="?")
    p.add_argument("-o", "--out", required=True)
    a = ap.parse_args(argv)

    if a.cmd == "synth":
        from .synthesize import synthesize

        kw = _tube_table(a.spec)
        for k in ("shape", "basis", "degree", "segments", "dt"):
            if getattr(a, k) is not None:
                kw[k] = getattr(a, k)
        if a.variables:
            kw["variables"] = [x.strip() for x in a.variables.split(",") if x.strip()]
        if a.eta is not None:
            kw["eta"] = json.loads(a.eta)
        if a.time_limit is not None:
            kw["time_limit"] = a.time_limit
        for item in a.set:
            key, _, val = item.partition("=")
            kw[key.strip().replace("-", "_")] = json.loads(val)
        t0 = time.perf_counter()
        try:
            tube = synthesize(a.spec, **kw)
        except (TubeInfeasibleError, TubeTimeoutError, ValueError) as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        dt_total = time.perf_counter() - t0
        tube.save(a.out)
        m = tube.meta["synthesis"]
        print(f"{a.out}: {tube}")
        print(f"solve {m['time_solve_s']:.3f} s (build {m['time_build_s']:.3f} s, verify "
              f"{m['time_verify_s']:.3f} s, total {dt_total:.3f} s); {m['binaries']} binaries, "
              f"{m['constraints']} constraints; certified margin {tube.margin:.4g}")
        if a.plot:
            from .plot import plot_tube

            plot_tube(tube, a.spec, a.plot)
            print(f"figure: {a.plot}")
        return 0
    if a.cmd == "verify":
        from .verify import verify

        tube = load(a.tube)
        m = verify(tube, a.spec, dt=a.dt)
        print(f"certified margin {m:.6g} ({'valid' if m > 0 else 'NOT valid'})")
        return 0 if m > 0 else 1
    if a.cmd == "plot":
        from .plot import plot_tube

        plot_tube(load(a.tube), a.spec, a.out)
        print(f"figure: {a.out}")
        return 0
    return 2


if __name__ == "__main__":
    sys.exit(main())
