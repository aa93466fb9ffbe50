"""sac.preset=cpu against sac.preset=gpu (``stt_rl.defaults.PRESETS``): the `preset` phase of
benchmarks/gpu/run.sh, and its summary.

    python benchmarks/gpu/preset_compare.py --compare CPU.json GPU.json   # two time_to_satisfaction JSONs
    python benchmarks/gpu/preset_compare.py --overrides gpu experiments/paper/spacecraft.toml ...

``--compare A B``: per case (a config's name in both files), the median wall time to 100% of
each (``median_s``: from the training command's start, seeds that never got there infinite), the
median time after compilation (each run's time to 100% less its imports, build, tube, tracing
and compilation phases, from its ``timings``; else ``median_s`` less those of
``phases_median_s``), and the ratios A / B (above 1: B is faster).

``--overrides NAME CONFIG...``: the ``section.key=value`` overrides, one a line, that run the
configs with preset NAME's values although they pin their [sac] keys (the paper-style configs
do, so ``sac.preset`` alone would change nothing there): ``sac.preset=NAME``, each key of
``PRESET_KEYS`` from the table, and, where the preset spaces the evaluations
(``eval_vector_steps``), ``run.eval_every`` at least that many vector steps and at least every
config's own cadence.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks.spec_suite.suite import _median  # noqa: E402  (the suite's: None when empty or not finite)

STARTUP = ("imports", "build", "tube", "tracing", "compilation")
"""The phases (``stt_rl.timings``) before and beside training that "after compilation" leaves out."""


def after_compilation(row: dict):
    """The median over a config's runs (a time_to_satisfaction row) of the time to 100% less the
    start-up phases; a run that never got there counts as infinite (None if that is the median)."""
    runs = row.get("runs") or []
    if runs and all(r.get("timings") for r in runs):
        return _median([r["time_to_satisfaction_s"] - sum(r["timings"]["phases_s"].get(k, 0.0) for k in STARTUP)
                        if r.get("reached") else math.inf for r in runs])
    ph, med = row.get("phases_median_s") or {}, row.get("median_s")
    return None if med is None or not ph else med - sum(ph.get(k, 0.0) for k in STARTUP)


def _ratio(a, b):
    return a / b if a is not None and b is not None and b > 0 else None


def compare(a: dict, b: dict) -> list[dict]:
    """Per case of both time_to_satisfaction results `a` and `b` (in `a`'s order): name, the
    median times to 100% and after compilation of each, and their ratios a / b."""
    rows_b = {r["name"]: r for r in b.get("configs", [])}
    out = []
    for ra in a.get("configs", []):
        rb = rows_b.get(ra["name"])
        if rb is None:
            continue
        ta, tb = ra.get("median_s"), rb.get("median_s")
        ca, cb = after_compilation(ra), after_compilation(rb)
        out.append({"name": ra["name"], "a_median_s": ta, "b_median_s": tb, "ratio": _ratio(ta, tb),
                    "a_after_compile_s": ca, "b_after_compile_s": cb, "ratio_after_compile": _ratio(ca, cb),
                    "a_reached": f"{ra.get('reached')}/{ra.get('seeds')}",
                    "b_reached": f"{rb.get('reached')}/{rb.get('seeds')}"})
    return out


def format_table(rows: list[dict], a_name: str = "A", b_name: str = "B") -> str:
    f = lambda v: "-" if v is None else f"{v:.1f}"  # noqa: E731
    g = lambda v: "-" if v is None else f"{v:.2f}"  # noqa: E731
    w = max(12, len(a_name) + 8, len(b_name) + 8)
    head = (f"{'case':14s} {a_name + ' s':>{w}s} {b_name + ' s':>{w}s} {'ratio':>6s} "
            f"{a_name + ' train s':>{w}s} {b_name + ' train s':>{w}s} {'ratio':>6s} {'reached':>9s}")
    lines = [head, "(median time to 100%; 'train': after imports, build, tube, tracing and compilation; "
                   f"ratio {a_name} / {b_name})"]
    for r in rows:
        lines.append(f"{r['name']:14s} {f(r['a_median_s']):>{w}s} {f(r['b_median_s']):>{w}s} {g(r['ratio']):>6s} "
                     f"{f(r['a_after_compile_s']):>{w}s} {f(r['b_after_compile_s']):>{w}s} "
                     f"{g(r['ratio_after_compile']):>6s} {r['a_reached'] + ' ' + r['b_reached']:>9s}")
    return "\n".join(lines)


def overrides(name: str, configs) -> list[str]:
    """The overrides that run `configs` with preset `name`'s values (module doc)."""
    from stt_rl import config as config_mod
    from stt_rl.defaults import PRESET_KEYS, PRESETS, preset_name

    name = preset_name(name)
    p = PRESETS[name]
    out = [f"sac.preset={name}"] + [f"sac.{k}={p[k]!r}" for k in PRESET_KEYS]
    if p["eval_vector_steps"] > 0:
        cfgs = [config_mod.load(c) for c in configs]
        every = max([p["eval_vector_steps"] * p["num_envs"] * c.aids.action_repeat for c in cfgs]
                    + [c.run.eval_every for c in cfgs if c.run.eval_every is not None])
        out.append(f"run.eval_every={every}")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--compare", nargs=2, metavar=("A.json", "B.json"), help="two time_to_satisfaction results")
    g.add_argument("--overrides", nargs="+", metavar=("NAME", "CONFIG"), help="a preset and the configs")
    ap.add_argument("--json", default=None, help="with --compare: also write the rows here")
    a = ap.parse_args(argv)
    if a.overrides:
        if len(a.overrides) < 2:
            ap.error("--overrides NAME CONFIG...: name the preset and at least one config")
        print("\n".join(overrides(a.overrides[0], a.overrides[1:])))
        return 0
    paths = [Path(x) for x in a.compare]
    for p in paths:
        if not p.is_file():
            ap.error(f"no such file {p}")
    rows = compare(*(json.loads(p.read_text()) for p in paths))
    names = [p.stem.replace("time_to_satisfaction_", "").replace("preset_", "") for p in paths]
    names = [n[:-4] if n.endswith("_gpu") and len(n) > 4 else n for n in names]  # cpu_gpu -> cpu
    print(format_table(rows, *names))
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
