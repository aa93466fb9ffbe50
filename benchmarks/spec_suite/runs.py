"""Reading a training run's directory: metrics.csv (and seeds.csv for vmapped seeds), tube.json
and eval.json, defensively (a run killed at its budget leaves some of them missing or partial)."""
from __future__ import annotations

import csv
import json
import math
import re
from pathlib import Path
from typing import Any, Sequence

__all__ = ["read_metrics", "read_seeds", "read_tube", "tube_time_from_log", "read_eval", "as_float"]


def as_float(s) -> float | None:
    """A finite float from a CSV/JSON field, else None."""
    try:
        v = float(s)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def read_metrics(metrics_csv: Path) -> dict:
    """The first metrics row with eval_satisfaction >= 1 (its wall_time_s and env_steps), the last
    evaluation's satisfaction and peak input, and how many evaluations there were."""
    out: dict[str, Any] = {"reached": False, "time_to_100_s": None, "env_steps_at_100": None, "evaluations": 0,
                           "last_eval_satisfaction": None, "last_eval_input_ratio_max": None,
                           "last_env_steps": None, "last_wall_time_s": None}
    if not metrics_csv.is_file():
        return out
    with open(metrics_csv, newline="") as f:
        for row in csv.DictReader(f):
            out["last_env_steps"] = _int(row.get("env_steps"))
            out["last_wall_time_s"] = as_float(row.get("wall_time_s"))
            sat = as_float(row.get("eval_satisfaction"))
            if sat is None:
                continue
            out["evaluations"] += 1
            out["last_eval_satisfaction"] = sat
            out["last_eval_input_ratio_max"] = as_float(row.get("eval_input_ratio_max"))
            if sat >= 1.0 and not out["reached"]:
                out.update(reached=True, time_to_100_s=as_float(row.get("wall_time_s")),
                           env_steps_at_100=_int(row.get("env_steps")))
    return out


def read_seeds(seeds_csv: Path, seeds: Sequence[int]) -> dict[int, dict]:
    """read_metrics per seed of a vmapped run, from its seeds.csv (no input column there)."""
    out = {s: {"reached": False, "time_to_100_s": None, "env_steps_at_100": None, "evaluations": 0,
               "last_eval_satisfaction": None} for s in seeds}
    if not seeds_csv.is_file():
        return out
    with open(seeds_csv, newline="") as f:
        for row in csv.DictReader(f):
            s = _int(row.get("seed"))
            sat = as_float(row.get("eval_satisfaction"))
            if s not in out or sat is None:
                continue
            o = out[s]
            o["evaluations"] += 1
            o["last_eval_satisfaction"] = sat
            if sat >= 1.0 and not o["reached"]:
                o.update(reached=True, time_to_100_s=as_float(row.get("wall_time_s")),
                         env_steps_at_100=_int(row.get("env_steps")))
    return out


def _int(s) -> int | None:
    v = as_float(s)
    return None if v is None else int(v)


def _time_leaves(d, path=()):
    """(dotted key, seconds) of every numeric leaf named like a timing (time_*_s, *_time_s,
    *_seconds) in a tube file's metadata; arrays are skipped."""
    if isinstance(d, dict):
        for k, v in d.items():
            yield from _time_leaves(v, path + (str(k),))
    elif isinstance(d, (int, float)) and not isinstance(d, bool) and path:
        k = path[-1]
        if re.fullmatch(r"time(_\w+)?_s|\w+_time_s|\w*seconds|\w+_s_total", k) and math.isfinite(d):
            yield ".".join(path), float(d)


def read_tube(tube_json: Path) -> dict:
    """Tube time and margin from a run's tube.json, read defensively. A planned tube
    (``stt_rl.plan``: its ``plan.time_total_s`` covers the MILP warm start, the reference and
    the tube around it) gives that total; otherwise the synthesizer's ``synthesis.time_total_s``
    (else the sum of its other ``synthesis.time_*_s``) plus every timing outside ``synthesis``
    whose key path names a plan or a reference."""
    out: dict[str, Any] = {"tube_time_s": None, "tube_time_keys": [], "tube_timings": {}, "tube_margin": None}
    try:
        d = json.loads(tube_json.read_text())
    except (OSError, ValueError):
        return out
    out["tube_margin"] = as_float(d.get("margin"))
    meta = {k: v for k, v in d.items() if k not in ("coefficients", "basis")}
    timings = dict(_time_leaves(meta))
    out["tube_timings"] = timings
    keys: list[str] = []
    if "plan.time_total_s" in timings:  # the whole planned tube, its MILP included
        out["tube_time_s"], out["tube_time_keys"] = timings["plan.time_total_s"], ["plan.time_total_s"]
        return out
    if "synthesis.time_total_s" in timings:
        keys.append("synthesis.time_total_s")
    else:
        keys += [k for k in timings if k.startswith("synthesis.")]
    planning = [k for k in timings if not k.startswith("synthesis.")
                and re.search(r"plan|reference|planner", k)]
    # a planner that reports its own total: do not add its parts as well
    totals = [k for k in planning if re.search(r"total", k)]
    keys += totals or planning
    if keys:
        out["tube_time_s"] = sum(timings[k] for k in keys)
        out["tube_time_keys"] = keys
    return out


_TUBE_LOG = re.compile(r"^tube:.*?\bin ([0-9.]+) s\b", re.M)


def tube_time_from_log(log: str) -> float | None:
    """The trainer's "tube: synthesized ... in X s" line (the last one), seconds."""
    m = _TUBE_LOG.findall(log)
    return float(m[-1]) if m else None


def read_eval(eval_json: Path) -> dict | None:
    try:
        return json.loads(eval_json.read_text())
    except (OSError, ValueError):
        return None
