"""``python -m stt_rl.stl check SPEC.toml TRAJ.(npz|csv) [--dt DT] [--until paper|standard]``

Prints the robustness of every trajectory in TRAJ and whether it satisfies the spec.

- ``.npz``: ``states`` ([N, T, n] or [T, n]): the array ``states``, or else the file's only
  array besides ``names``, ``dt`` and ``times``; optional ``names`` (the n column names,
  matched to the spec's variables; without them the columns are the spec's variables in order),
  ``dt`` (seconds) or ``times`` ([T] or [N, T], evenly spaced). The output of
  ``python -m stt_rl.evaluate`` is of this form. A ``.npy`` array saved under an ``.npz`` name
  is read as ``states``.
- ``.csv``: one trajectory: a header row naming the columns, then one row per sample; a ``t``
  or ``time`` column gives dt.

``--dt`` overrides the file's dt. Each trajectory is

- SAT: robustness > 0;
- VIOLATED: robustness <= 0;
- NONFINITE: a state the spec reads, among the samples its horizon needs, is NaN or infinite
  (or beyond the float32 range, which the monitor computes in), so there is no robustness.

Exit status:

- 0: every trajectory is SAT;
- 1: at least one is VIOLATED or NONFINITE;
- 2: bad input, with a one-line message naming the file and what was expected: a bad command
  line, a spec file that does not load, or a trajectory file that cannot be read, holds no
  trajectory or no sample, has the wrong shape or columns, or has too few samples or no dt.
"""
from __future__ import annotations

import argparse
import csv
import io
import math
import sys
from pathlib import Path
from typing import Sequence

import numpy as np

from .errors import SpecError
from .robustness import UNTIL_CONVENTIONS, robustness, samples_needed
from .spec import Spec, load_spec

__all__ = ["main", "load_trajectories", "TrajectoryError"]

_META = ("names", "dt", "times")


class TrajectoryError(ValueError):
    """A trajectory file that cannot be used: the message names the file and what is wrong."""


def _check_dt(dt, where: str) -> float:
    try:
        dt = float(dt)
    except (TypeError, ValueError):
        raise TrajectoryError(f"{where}: dt must be a number of seconds, got {dt!r}") from None
    if not (dt > 0 and math.isfinite(dt)):
        raise TrajectoryError(f"{where}: dt must be a positive number of seconds, got {dt:g}")
    return dt


def _dt_from_times(t, T: int, path: str) -> float:
    t = np.asarray(t)
    if not (np.issubdtype(t.dtype, np.integer) or np.issubdtype(t.dtype, np.floating)):
        raise TrajectoryError(f"{path}: times must be numbers, got dtype {t.dtype}")
    t = t.astype(np.float64)
    if t.ndim == 2:
        t = t[0] if t.shape[0] else t.reshape(-1)
    if t.ndim != 1 or t.shape[0] != T:
        raise TrajectoryError(f"{path}: times must have one entry per sample ({T}), got shape "
                              f"{np.shape(t)}")
    d = np.diff(t)
    if d.size == 0 or not np.all(np.isfinite(d)) or d[0] <= 0 or \
            not np.allclose(d, d[0], rtol=1e-6, atol=1e-9):
        raise TrajectoryError(f"{path}: times are not evenly spaced and increasing; pass --dt")
    return float(d[0])


def _names(raw, n: int, path: str) -> list[str]:
    raw = np.asarray(raw)
    if raw.dtype.kind not in "US" or raw.ndim != 1:
        raise TrajectoryError(f"{path}: names must be a list of strings, got dtype {raw.dtype} "
                              f"and shape {raw.shape}")
    names = [x.decode() if isinstance(x, bytes) else str(x) for x in raw.tolist()]
    if len(names) != n:
        raise TrajectoryError(f"{path}: names has {len(names)} entries but the states have {n} "
                              "columns")
    return names


def _read_npz(p: Path):
    """(states, names or None, dt or None, times or None) from an .npz (or .npy) file."""
    with open(p, "rb") as fh:  # our handle: numpy leaks its own when a corrupt archive fails
        magic = fh.read(6)
        fh.seek(0)
        if not (magic.startswith(b"PK") or magic == b"\x93NUMPY"):
            raise TrajectoryError(f"{p}: not a .npz file (neither a zip archive of arrays nor a "
                                  ".npy array)")
        try:
            obj = np.load(fh, allow_pickle=False)
            if isinstance(obj, np.ndarray):
                return obj, None, None, None
            files = list(obj.files)
            key = "states" if "states" in files else None
            if key is None:
                rest = [f for f in files if f not in _META]
                if len(rest) != 1:
                    found = ", ".join(files) or "none"
                    raise TrajectoryError(f"{p}: no 'states' array (arrays: {found}); expected "
                                          "states [N, T, n] or [T, n]")
                key = rest[0]
            with obj:
                states = np.asarray(obj[key])
                names = obj["names"] if "names" in files else None
                dt = obj["dt"] if "dt" in files else None
                times = obj["times"] if "times" in files else None
        except TrajectoryError:
            raise
        except Exception as e:  # a corrupt or hostile archive: zip, zlib, pickle, format errors
            raise TrajectoryError(f"{p}: not a readable .npz file ({type(e).__name__}: "
                                  f"{e})") from None
    if dt is not None:
        if np.size(dt) != 1:
            raise TrajectoryError(f"{p}: dt must be one number, got shape {np.shape(dt)}")
        dt = _check_dt(np.asarray(dt).reshape(()).item(), str(p))
    return states, names, dt, times


def _read_csv(p: Path):
    """(states [T, n], names, dt or None) from a CSV file with a header row."""
    raw = p.read_bytes()
    try:
        text = raw.decode("utf-8").removeprefix("\ufeff")
    except UnicodeDecodeError as e:
        raise TrajectoryError(f"{p}: not UTF-8 text (byte 0x{raw[e.start]:02x} at offset "
                              f"{e.start}); expected CSV") from None
    if "\x00" in text:
        raise TrajectoryError(f"{p}: a binary file, not CSV text")
    reader = csv.reader(io.StringIO(text), strict=True)
    rows = []
    try:
        for row in reader:
            if any(c.strip() for c in row):
                rows.append((reader.line_num, [c.strip() for c in row]))
    except csv.Error as e:
        raise TrajectoryError(f"{p} line {reader.line_num}: not valid CSV ({e})") from None
    if not rows:
        raise TrajectoryError(f"{p}: empty file; expected a header row naming the columns")
    _, header = rows[0]
    if all(_is_number(c) for c in header):
        raise TrajectoryError(f"{p} line 1: the first row must name the columns, found numbers")
    if any(not h for h in header) or len(set(header)) != len(header):
        raise TrajectoryError(f"{p} line 1: the header must name every column once, got "
                              f"{header}")
    if len(rows) == 1:
        raise TrajectoryError(f"{p}: no samples: the file has only the header row")
    data = np.empty((len(rows) - 1, len(header)), dtype=np.float64)
    for i, (ln, row) in enumerate(rows[1:]):
        if len(row) != len(header):
            raise TrajectoryError(f"{p} line {ln}: expected {len(header)} values (the header's "
                                  f"columns), found {len(row)}")
        for j, cell in enumerate(row):
            try:
                data[i, j] = float(cell)
            except ValueError:
                raise TrajectoryError(f"{p} line {ln}, column '{header[j]}': {cell!r} is not a "
                                      "number") from None
    tcol = next((i for i, h in enumerate(header) if h in ("t", "time")), None)
    dt = None if tcol is None else _dt_from_times(data[:, tcol], data.shape[0], str(p))
    return data, header, dt


def _is_number(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def _select(states: np.ndarray, names, spec: Spec, path: str) -> np.ndarray:
    if names is None:
        if states.shape[-1] != len(spec.variables):
            raise TrajectoryError(f"{path}: trajectories have {states.shape[-1]} columns, the spec "
                                  f"has {len(spec.variables)} variables {spec.variables}; add "
                                  "column names")
        return states
    missing = [v for v in spec.variables if v not in names]
    if missing:
        raise TrajectoryError(f"{path}: no column for variable(s) {missing} (columns: {names})")
    return states[..., [names.index(v) for v in spec.variables]]


def load_trajectories(path: str | Path, spec: Spec, dt: float | None = None):
    """The trajectories in the file ``path`` for ``spec``: ``(states [N, T, n] float64 in the
    spec's variable order, dt)``; ``dt`` (seconds) overrides the file's. Raises
    TrajectoryError (a ValueError) naming the file, or OSError when it cannot be read."""
    p = Path(path)
    if not p.exists():
        raise TrajectoryError(f"{p}: no such file")
    if p.is_dir():
        raise TrajectoryError(f"{p}: is a directory; expected a .npz or .csv file")
    suffix = p.suffix.lower()
    if suffix == ".npz":
        states, names, file_dt, times = _read_npz(p)
    elif suffix == ".csv":
        states, names, file_dt = _read_csv(p)
        times = None
    else:
        raise TrajectoryError(f"{p}: expected a .npz or .csv file")
    if states.dtype.kind not in "biuf":
        raise TrajectoryError(f"{p}: states must be numbers, got dtype {states.dtype}")
    if states.ndim not in (2, 3):
        raise TrajectoryError(f"{p}: states must be [N, T, n] or [T, n], got shape {states.shape}")
    states = states.astype(np.float64)
    if states.ndim == 2:
        states = states[None]
    N, T, n = states.shape
    if N == 0:
        raise TrajectoryError(f"{p}: no trajectories (states has shape {states.shape})")
    if T == 0:
        raise TrajectoryError(f"{p}: the trajectories have no samples (states has shape "
                              f"{states.shape})")
    if names is not None and not isinstance(names, list):
        names = _names(names, n, str(p))
    if dt is not None:
        dt = _check_dt(dt, "--dt")
    elif file_dt is not None:
        dt = file_dt
    elif times is not None:
        dt = _dt_from_times(times, T, str(p))
    else:
        raise TrajectoryError(f"{p}: no dt or times in the file; pass --dt")
    return _select(states, names, spec, str(p)), dt


def _nonfinite(x: np.ndarray, spec: Spec, need: int) -> list[str | None]:
    """Per trajectory, why the states the spec reads are not all finite, or None."""
    cols = [i for i, v in enumerate(spec.variables) if v in spec.formula.variables]
    out: list[str | None] = []
    for traj in x[:, :need]:
        bad = np.argwhere(~np.isfinite(traj[:, cols]))
        if bad.size == 0:
            out.append(None)
            continue
        k, j = bad[0]
        v = traj[k, cols[j]]
        out.append(f"{spec.variables[cols[j]]} is {v} at sample {k}")
    return out


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m stt_rl.stl",
                                 description="STL spec tools: check trajectories against a spec.")
    sub = ap.add_subparsers(dest="cmd", required=True)
    ck = sub.add_parser("check", help="robustness of trajectories: SAT, VIOLATED or NONFINITE",
                        description="Exit status: 0 all SAT, 1 some VIOLATED or NONFINITE, "
                                    "2 bad input.")
    ck.add_argument("spec", help="spec file (TOML)")
    ck.add_argument("traj", help="trajectories (.npz or .csv)")
    ck.add_argument("--dt", type=float, default=None, help="sample time in s (else from the file)")
    ck.add_argument("--until", choices=UNTIL_CONVENTIONS, default="paper")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """The command line ``argv`` (default: sys.argv[1:]); returns the exit status."""
    try:
        args = _parser().parse_args(argv)
    except SystemExit as e:  # argparse has printed the usage error (2) or the help (0)
        return int(e.code or 0)
    try:
        spec = load_spec(args.spec)
        states, dt = load_trajectories(args.traj, spec, args.dt)
        try:
            need = samples_needed(spec.formula, dt)
        except ValueError as e:
            raise TrajectoryError(f"{args.traj}: {e}") from None
        if states.shape[1] < need:
            raise TrajectoryError(
                f"{args.traj}: the trajectories have {states.shape[1]} samples, but the spec "
                f"(horizon {spec.formula.horizon:g} s) needs {need} at dt = {dt:g} s: "
                f"{need - states.shape[1]} sample(s) missing")
        with np.errstate(over="ignore"):  # beyond float32 is inf, reported as NONFINITE
            x = states.astype(np.float32)
        why = _nonfinite(x, spec, need)
        clean = np.where(np.array([w is None for w in why])[:, None, None], x, 0.0)
        rho = np.asarray(robustness(spec, clean, dt, until=args.until, backend="numpy"))
    except (SpecError, ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"spec      {args.spec}: {spec.formula}")
    print(f"signal    {args.traj}: {states.shape[0]} trajectories x {states.shape[1]} samples, "
          f"dt = {dt:g} s, until = {args.until}")
    counts = {"SAT": 0, "VIOLATED": 0, "NONFINITE": 0}
    for i, (r, w) in enumerate(zip(rho, why)):
        if w is None and np.isnan(r):
            w = "the robustness is nan (the arithmetic overflowed float32)"
        verdict = "NONFINITE" if w is not None else ("SAT" if r > 0 else "VIOLATED")
        counts[verdict] += 1
        shown = f"{r: .6g}" if w is None else "      n/a"
        print(f"  [{i}]  robustness {shown}  {verdict}" + (f" ({w})" if w else ""))
    tail = ", ".join(f"{v} {k}" for k, v in counts.items() if k != "SAT" and v)
    print(f"{counts['SAT']}/{rho.size} satisfy the spec" + (f" ({tail})" if tail else ""))
    return 0 if counts["SAT"] == rho.size else 1
