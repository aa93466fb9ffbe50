"""``python -m stt_rl.stl check SPEC.toml TRAJ.(npz|csv) [--dt DT] [--until paper|standard]``

Prints the robustness of every trajectory in TRAJ and whether it satisfies the spec.

- ``.npz``: ``states`` ([N, T, n] or [T, n]; the first array if there is no ``states``),
  optional ``names`` (column names, matched to the spec's variables), ``dt`` or ``times``.
  The output of ``python -m stt_rl.evaluate`` is of this form.
- ``.csv``: one trajectory, a header row naming the columns; a ``t`` or ``time`` column gives dt.

Exit status: 0 when every trajectory satisfies the spec, 1 when one violates it, 2 on an error.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

import numpy as np

from .errors import SpecError
from .robustness import UNTIL_CONVENTIONS, robustness
from .spec import Spec, load_spec

__all__ = ["main", "load_trajectories"]


def _select(states: np.ndarray, names, spec: Spec, path: str) -> np.ndarray:
    if names is None:
        if states.shape[-1] != len(spec.variables):
            raise ValueError(f"{path}: trajectories have {states.shape[-1]} columns, the spec has "
                             f"{len(spec.variables)} variables {spec.variables}; add column names")
        return states
    names = [str(n) for n in names]
    missing = [v for v in spec.variables if v not in names]
    if missing:
        raise ValueError(f"{path}: no column for variable(s) {missing} (columns: {names})")
    return states[..., [names.index(v) for v in spec.variables]]


def _dt_from_times(t: np.ndarray, path: str) -> float:
    t = np.asarray(t, dtype=np.float64).reshape(-1) if np.ndim(t) == 1 else np.asarray(t)[0]
    d = np.diff(t)
    if d.size == 0 or not np.allclose(d, d[0], rtol=1e-6, atol=1e-9) or d[0] <= 0:
        raise ValueError(f"{path}: times are not evenly spaced; pass --dt")
    return float(d[0])


def load_trajectories(path: str | Path, spec: Spec, dt: float | None = None):
    """Returns ``(states [N, T, n] in the spec's variable order, dt)``."""
    p = Path(path)
    if p.suffix == ".npz":
        with np.load(p, allow_pickle=False) as d:
            key = "states" if "states" in d.files else d.files[0]
            states = np.asarray(d[key], dtype=np.float64)
            names = d["names"].tolist() if "names" in d.files else None
            if dt is None and "dt" in d.files:
                dt = float(d["dt"])
            if dt is None and "times" in d.files:
                dt = _dt_from_times(d["times"], str(p))
    elif p.suffix == ".csv":
        with open(p, encoding="utf-8") as fh:
            header = [h.strip() for h in fh.readline().strip().split(",")]
        data = np.loadtxt(p, delimiter=",", skiprows=1, ndmin=2)
        tcol = next((i for i, h in enumerate(header) if h in ("t", "time")), None)
        if tcol is not None:
            if dt is None:
                dt = _dt_from_times(data[:, tcol], str(p))
        states, names = data, header
    else:
        raise ValueError(f"{p}: expected a .npz or .csv file")
    if states.ndim == 2:
        states = states[None]
    if dt is None:
        raise ValueError(f"{p}: no dt or times in the file; pass --dt")
    return _select(states, names, spec, str(p)), float(dt)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m stt_rl.stl",
                                 description="STL spec tools: check trajectories against a spec.")
    sub = ap.add_subparsers(dest="cmd", required=True)
    ck = sub.add_parser("check", help="robustness of trajectories, SAT or VIOLATED")
    ck.add_argument("spec", help="spec file (TOML)")
    ck.add_argument("traj", help="trajectories (.npz or .csv)")
    ck.add_argument("--dt", type=float, default=None, help="sample time in s (else from the file)")
    ck.add_argument("--until", choices=UNTIL_CONVENTIONS, default="paper")
    args = ap.parse_args(argv)
    try:
        spec = load_spec(args.spec)
        states, dt = load_trajectories(args.traj, spec, args.dt)
        rho = np.asarray(robustness(spec, states.astype(np.float32), dt, until=args.until))
    except (SpecError, ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"spec      {args.spec}: {spec.formula}")
    print(f"signal    {args.traj}: {states.shape[0]} trajectories x {states.shape[1]} samples, "
          f"dt = {dt:g} s, until = {args.until}")
    for i, r in enumerate(rho):
        print(f"  [{i}]  robustness {r: .6g}  {'SAT' if r > 0 else 'VIOLATED'}")
    n_ok = int((rho > 0).sum())
    print(f"{n_ok}/{rho.size} satisfy the spec")
    return 0 if n_ok == rho.size else 1
