"""Tube files: the JSON that ``Tube.save`` writes, read back with every field checked.

A file that cannot be a tube (missing, not UTF-8, not JSON, another schema or schema version,
fields of the wrong type or shape, non-finite numbers, a malformed reference) raises one
``TubeFileError`` naming the file and the field.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .basis import KINDS, Basis
from .errors import TubeFileError
from .tube import COEF_NAMES, SCHEMA, SCHEMA_VERSION, SHAPES, Tube

__all__ = ["load", "from_dict", "check_reference", "is_plan_reference"]

_CORE = ("schema", "schema_version", "shape", "variables", "basis", "coefficients", "margin")


def _is_int(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_num(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _array(x, key: str, path, ndim: int, what: str) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise TubeFileError(path, f"expected {what} of numbers", key) from None
    if a.ndim != ndim or a.size == 0:
        raise TubeFileError(path, f"expected {what}, got an array of shape {list(a.shape)}", key)
    if not np.all(np.isfinite(a)):
        raise TubeFileError(path, "holds a non-finite number (nan or inf)", key)
    return a


def _basis(d, path) -> Basis:
    if not isinstance(d, Mapping):
        raise TubeFileError(path, "expected a table {kind, degree, segments, horizon}", "basis")
    for k in ("kind", "degree", "segments", "horizon"):
        if k not in d:
            raise TubeFileError(path, "missing", f"basis.{k}")
    if d["kind"] not in KINDS:
        raise TubeFileError(path, f"expected one of {list(KINDS)}, got {d['kind']!r}", "basis.kind")
    for k in ("degree", "segments"):
        if not _is_int(d[k]) or d[k] < 1:
            raise TubeFileError(path, f"expected an integer >= 1, got {d[k]!r}", f"basis.{k}")
    h = d["horizon"]
    if not _is_num(h) or not (math.isfinite(h) and h > 0):
        raise TubeFileError(path, f"expected a positive number of seconds, got {h!r}", "basis.horizon")
    try:
        return Basis(d["kind"], d["degree"], d["segments"], float(h))
    except ValueError as e:
        raise TubeFileError(path, str(e), "basis") from None


def is_plan_reference(ref: Any) -> bool:
    """Whether ``meta["reference"]`` is the planner's form (states and inputs against time),
    which plots draw; older tube files keep other notes under that key, left as they are."""
    return isinstance(ref, Mapping) and any(k in ref for k in ("states", "inputs", "state_names"))


def check_reference(ref: Any, path=None) -> None:
    """Check the shape of ``meta["reference"]``: times t [N+1], state_names [n], states
    [N+1][n], inputs [N][m], input_set (box low/high or ball radius/dim), and the numbers
    peak_input_ratio and robustness when given. Raises TubeFileError naming the field."""
    key = "reference"
    if not isinstance(ref, Mapping):
        raise TubeFileError(path, "expected a table", key)
    for k in ("t", "state_names", "states", "inputs", "input_set"):
        if k not in ref:
            raise TubeFileError(path, "missing", f"{key}.{k}")
    t = _array(ref["t"], f"{key}.t", path, 1, "a list of times")
    if len(t) < 2 or np.any(np.diff(t) <= 0):
        raise TubeFileError(path, "expected at least 2 increasing times", f"{key}.t")
    names = ref["state_names"]
    if not (isinstance(names, list) and names and all(isinstance(n, str) for n in names)):
        raise TubeFileError(path, "expected a non-empty list of names", f"{key}.state_names")
    x = _array(ref["states"], f"{key}.states", path, 2, f"a [{len(t)}][{len(names)}] list")
    if x.shape != (len(t), len(names)):
        raise TubeFileError(path, f"expected shape [{len(t)}, {len(names)}] (times x state_names), "
                                  f"got {list(x.shape)}", f"{key}.states")
    u = _array(ref["inputs"], f"{key}.inputs", path, 2, "a [steps][inputs] list")
    if u.shape[0] != len(t) - 1:
        raise TubeFileError(path, f"expected {len(t) - 1} rows (one per step), got {u.shape[0]}",
                            f"{key}.inputs")
    m = u.shape[1]
    s = ref["input_set"]
    k = f"{key}.input_set"
    if not isinstance(s, Mapping) or s.get("kind") not in ("box", "ball"):
        raise TubeFileError(path, 'expected {"kind": "box", "low": [...], "high": [...]} or '
                                  '{"kind": "ball", "radius": r, "dim": m}', k)
    if s["kind"] == "box":
        lo = _array(s.get("low"), k + ".low", path, 1, f"a list of {m} numbers")
        hi = _array(s.get("high"), k + ".high", path, 1, f"a list of {m} numbers")
        if lo.shape != (m,) or hi.shape != (m,):
            raise TubeFileError(path, f"low and high need {m} numbers (one per input)", k)
        if np.any(hi <= lo):
            raise TubeFileError(path, "expected low < high for every input", k)
    else:
        r, dim = s.get("radius"), s.get("dim")
        if not _is_num(r) or not (math.isfinite(r) and r > 0):
            raise TubeFileError(path, f"expected a positive radius, got {r!r}", k + ".radius")
        if dim != m:
            raise TubeFileError(path, f"expected dim = {m} (the inputs' width), got {dim!r}", k + ".dim")
    for k2 in ("peak_input_ratio", "robustness"):
        if k2 in ref and not _is_num(ref[k2]):
            raise TubeFileError(path, f"expected a number, got {ref[k2]!r}", f"{key}.{k2}")


def from_dict(d: Any, path=None) -> Tube:
    """The Tube a parsed tube file describes (``path`` only names the file in errors)."""
    if not isinstance(d, Mapping):
        raise TubeFileError(path, f"not a tube file: expected a JSON object, got {type(d).__name__}")
    if d.get("schema") != SCHEMA:
        raise TubeFileError(path, f"not a tube file: schema is {d.get('schema')!r}, expected {SCHEMA!r}",
                            "schema")
    v = d.get("schema_version")
    if v != SCHEMA_VERSION or not _is_int(v):
        raise TubeFileError(path, f"schema_version {v!r}; this version of stt-rl reads {SCHEMA_VERSION}",
                            "schema_version")
    for k in _CORE[2:6]:
        if k not in d:
            raise TubeFileError(path, "missing", k)
    shape = d["shape"]
    if shape not in SHAPES:
        raise TubeFileError(path, f"expected one of {list(SHAPES)}, got {shape!r}", "shape")
    variables = d["variables"]
    if not (isinstance(variables, list) and variables and all(isinstance(x, str) for x in variables)):
        raise TubeFileError(path, "expected a non-empty list of variable names", "variables")
    if len(set(variables)) != len(variables):
        raise TubeFileError(path, f"a name is listed twice: {variables}", "variables")
    basis = _basis(d["basis"], path)
    coefficients = d["coefficients"]
    names = COEF_NAMES[shape]
    if not isinstance(coefficients, Mapping):
        raise TubeFileError(path, f"expected a table {{{', '.join(names)}}}", "coefficients")
    n, dim = basis.n_coef, len(variables)
    coefs = []
    for k in names:
        key = f"coefficients.{k}"
        if k not in coefficients:
            raise TubeFileError(path, f"missing (a {shape} tube has {' and '.join(names)})", key)
        want = (n,) if k == "radius" else (n, dim)
        c = _array(coefficients[k], key, path, len(want), f"a {'x'.join(map(str, want))} array")
        if c.shape != want:
            raise TubeFileError(path, f"expected shape {list(want)} ({n} coefficients of the "
                                      f"{basis.kind} basis{'' if k == 'radius' else f' x {dim} variables'}),"
                                      f" got {list(c.shape)}", key)
        coefs.append(c)
    m = d.get("margin")
    if m is not None and not _is_num(m):
        raise TubeFileError(path, f"expected a number or null, got {m!r}", "margin")
    meta = {k: val for k, val in d.items() if k not in _CORE}
    dt = meta.get("dt")
    if dt is not None and (not _is_num(dt) or not (math.isfinite(dt) and dt > 0)):
        raise TubeFileError(path, f"expected a positive number of seconds, got {dt!r}", "dt")
    until = meta.get("until")
    if until is not None and until not in ("paper", "standard"):
        raise TubeFileError(path, f"expected 'paper' or 'standard', got {until!r}", "until")
    if is_plan_reference(meta.get("reference")):
        check_reference(meta["reference"], path)
    return Tube.from_numpy(shape, variables, basis, coefs, float("nan") if m is None else float(m), meta)


def load(path) -> Tube:
    """Read a tube written by ``Tube.save``. Raises TubeFileError for a file that is not one."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except IsADirectoryError:
        raise TubeFileError(p, "is a directory, not a tube file") from None
    except OSError as e:
        raise TubeFileError(p, f"cannot read: {e.strerror or e}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise TubeFileError(p, f"not UTF-8 text (byte 0x{raw[e.start]:02x} at offset {e.start}): "
                               "expected a tube JSON") from None
    try:
        d = json.loads(text)
    except json.JSONDecodeError as e:
        what = "empty" if not text.strip() else f"not JSON: {e.msg} (line {e.lineno}, column {e.colno})"
        raise TubeFileError(p, f"{what}; expected a tube JSON written by `python -m stt_rl.tubes synth`") from None
    except RecursionError:
        raise TubeFileError(p, "not a tube file: JSON nested too deeply") from None
    return from_dict(d, p)
