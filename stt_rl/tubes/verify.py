"""Independent check of a tube against a spec: worst case of every literal over Gamma(t), then
the STL monitor (stt_rl.stl.robustness) on those worst-case signals.

Nothing here reuses the synthesizer's constraints or its polyhedral approximations: the worst
cases are the exact geometric ones (box: per face; ball: support function / nearest and farthest
points), except "outside a box" for a ball tube, which uses the sound lower bound
phi(c) - r (the face-violation phi is 1-Lipschitz). Each NNF literal l_k is replaced by a fresh
atom ``z_k >= 0`` and its signal by the worst-case values; robustness is monotone in atom values,
so for every trajectory x with x(t) in Gamma(t) at the samples, rho(x) >= rho(worst case).

The monitor runs twice: at the tube's sampling period dt, and on a grid n >= 10 times finer
(and at least 10 samples per synthesis cell), refused before any array is built when that grid
is over ``settings.MAX_SAMPLES``. The returned margin is the smaller of the two, so it
is a lower bound for both samplings. Values are rounded *down* to float32 before the monitor
(which only takes min, max and negations), so the float32 result is a sound bound.
"""
from __future__ import annotations

import math

import numpy as np

from stt_rl.stl import UNTIL_CONVENTIONS, robustness
from stt_rl.stl import formula as fm
from stt_rl.stl.spec import as_spec

from .errors import TubeSettingsError
from .settings import check_samples, grid_samples, verification_grid
from .tube import Tube

__all__ = ["verify", "literal_worst_cases", "substitute_literals"]


def substitute_literals(f):
    """NNF formula -> (formula over fresh variables z0.., list of literals). Each literal
    (atom or negated atom) becomes ``z_k >= 0``."""
    lits: dict = {}

    def sub(g):
        if isinstance(g, (fm.TrueF, fm.FalseF)):
            return g
        if fm.is_atom(g) or isinstance(g, fm.Not):
            if g not in lits:
                lits[g] = len(lits)
            return fm.Linear(((f"z{lits[g]}", 1.0),), ">=", 0.0)
        if isinstance(g, fm.And):
            return fm.And(tuple(sub(a) for a in g.args))
        if isinstance(g, fm.Or):
            return fm.Or(tuple(sub(a) for a in g.args))
        if isinstance(g, fm.Always):
            return fm.Always(g.a, g.b, sub(g.arg))
        if isinstance(g, fm.Eventually):
            return fm.Eventually(g.a, g.b, sub(g.arg))
        if isinstance(g, fm.Until):
            return fm.Until(g.a, g.b, sub(g.lhs), sub(g.rhs))
        if isinstance(g, fm.Release):
            return fm.Release(g.a, g.b, sub(g.lhs), sub(g.rhs))
        raise TypeError(f"not in negation normal form: {g!r}")

    out = sub(f)
    return out, sorted(lits, key=lits.get)


def _affine_range(tube: Tube, vals, terms, offset, label):
    """min and max over Gamma(t) of sum c*x + offset: arrays [T]."""
    idx = {v: i for i, v in enumerate(tube.variables)}
    a = np.zeros(len(idx))
    for n, c in terms:
        if n not in idx:
            raise ValueError(f"the formula's atom {label} reads {n!r}, which the tube "
                             f"{list(tube.variables)} does not constrain")
        a[idx[n]] += c
    if tube.shape == "rect":
        L, U = vals
        lo = L @ np.maximum(a, 0) + U @ np.minimum(a, 0)
        hi = U @ np.maximum(a, 0) + L @ np.minimum(a, 0)
    else:
        C, R = vals
        mid, rad = C @ a, np.linalg.norm(a) * R
        lo, hi = mid - rad, mid + rad
    return lo + offset, hi + offset


def _cols(tube, names, label):
    idx = {v: i for i, v in enumerate(tube.variables)}
    bad = [n for n in names if n not in idx]
    if bad:
        raise ValueError(f"the formula's atom {label} reads {bad}, which the tube "
                         f"{list(tube.variables)} does not constrain")
    return [idx[n] for n in names]


def _worst(tube: Tube, vals, lit) -> np.ndarray:
    neg = isinstance(lit, fm.Not)
    f = lit.arg if neg else lit
    label = str(lit)
    if isinstance(f, fm.Linear):
        lo, hi = _affine_range(tube, vals, f.terms, 0.0, label)
        ge = f.op in (">=", ">")
        if ge != neg:
            return lo - f.bound
        return f.bound - hi
    if isinstance(f, fm.Abs):
        lo, hi = _affine_range(tube, vals, f.terms, f.offset, label)
        le = f.op in ("<=", "<")
        maxabs = np.maximum(np.abs(lo), np.abs(hi))
        minabs = np.where((lo <= 0) & (hi >= 0), 0.0, np.minimum(np.abs(lo), np.abs(hi)))
        if le != neg:       # rho = c - |e|
            return f.bound - maxabs
        return minabs - f.bound   # rho = |e| - c
    if isinstance(f, fm.InRegion):
        reg = f.region
        if isinstance(reg, fm.Box):
            names = [v for v, _, _ in reg.bounds]
            ii = _cols(tube, names, label)
            blo = np.array([b[1] for b in reg.bounds])
            bhi = np.array([b[2] for b in reg.bounds])
            if tube.shape == "rect":
                L, U = vals[0][:, ii], vals[1][:, ii]
            else:
                C, R = vals[0][:, ii], vals[1][:, None]
                L, U = C - R, C + R
            if not neg:
                return np.min(np.minimum(L - blo, bhi - U), axis=1)
            if tube.shape == "rect":
                x = np.clip(0.5 * (blo + bhi), L, U)   # per-dimension minimiser of the face violation
                return np.max(np.maximum(blo - x, x - bhi), axis=1)
            C = vals[0][:, ii]
            phi = np.max(np.maximum(blo - C, C - bhi), axis=1)
            return phi - vals[1]
        names = [v for v, _ in reg.center]
        ii = _cols(tube, names, label)
        c0 = np.array([c for _, c in reg.center])
        R0 = reg.radius
        if tube.shape == "rect":
            L, U = vals[0][:, ii], vals[1][:, ii]
            if not neg:
                far = np.maximum(np.abs(L - c0), np.abs(U - c0))
                return R0 - np.linalg.norm(far, axis=1)
            near = np.clip(c0, L, U) - c0
            return np.linalg.norm(near, axis=1) - R0
        dist = np.linalg.norm(vals[0][:, ii] - c0, axis=1)
        return (R0 - dist - vals[1]) if not neg else (dist - vals[1] - R0)
    raise TypeError(f"not a literal: {lit!r}")


def literal_worst_cases(tube: Tube, lits, t) -> np.ndarray:
    """[len(t), len(lits)]: the worst case of each literal's robustness over Gamma(t)."""
    vals = tube.at_np(np.asarray(t, dtype=np.float64))
    if not lits:
        return np.zeros((len(t), 0))
    return np.stack([_worst(tube, vals, l) for l in lits], axis=1)


def _round_down_f32(z: np.ndarray) -> np.ndarray:
    z32 = z.astype(np.float32)
    return np.where(z32.astype(np.float64) > z, np.nextafter(z32, np.float32(-np.inf)), z32)


def verify(tube: Tube, spec, *, dt: float | None = None, until: str | None = None,
           oversample: int | None = None) -> float:
    """Certified margin of ``tube`` for ``spec`` (a Spec or a spec file; > 0 means valid): a lower
    bound on the robustness of every trajectory inside the tube, for the monitor sampled at k*dt
    and at k*dt/oversample. dt and until default to the ones the tube was synthesized for;
    oversample to max(10, 10 samples per hull cell). Raises ValueError (TubeSizeError over the
    sample bound) for a tube that does not fit the spec."""
    spec = as_spec(spec)
    meta = tube.meta
    dt = dt if dt is not None else meta.get("dt", 0.1)
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not (math.isfinite(dt) and dt > 0):
        raise TubeSettingsError("dt", f"expected a positive number of seconds, got {dt!r}")
    dt = float(dt)
    until = until or meta.get("until", "paper")
    if until not in UNTIL_CONVENTIONS:
        raise TubeSettingsError("until", f"expected one of {list(UNTIL_CONVENTIONS)}, got {until!r}")
    extra = [v for v in tube.variables if v not in spec.variables]
    if extra:
        raise ValueError(f"the tube constrains {extra}, which are not spec variables "
                         f"{list(spec.variables)}: it was made for another spec")
    f = fm.nnf(spec.formula)
    T = float(spec.horizon)
    if f.horizon > tube.horizon + 1e-9 * max(1.0, T):
        raise ValueError(f"the tube covers [0, {tube.horizon:g}] s but the formula needs "
                         f"{f.horizon:g} s")
    fz, lits = substitute_literals(f)
    names = tuple(f"z{k}" for k in range(len(lits))) or ("z0",)
    if oversample is None:
        cell = (meta.get("synthesis", {}).get("settings", {}) or {}).get("cell") or tube.basis.span / 2
        oversample, _ = verification_grid(f.horizon, dt, float(cell))
    check_samples(f.horizon, dt, int(oversample))
    margins = []
    for h in (dt, dt / int(oversample)):
        n = grid_samples(f.horizon, h)
        t = np.arange(n) * h
        _check_not_empty(tube, t)
        z = literal_worst_cases(tube, lits, t) if lits else np.zeros((n, 1))
        z = _round_down_f32(z)
        r = robustness(fz, z, h, variables=names, until=until, backend="numpy")  # nothing to compile
        margins.append(float(r))
    return min(margins)


def _check_not_empty(tube: Tube, t) -> None:
    """Gamma(t) must not be empty at the samples: an empty tube holds no trajectory, and its
    "margin" would certify nothing."""
    a, b = tube.at_np(t)
    bad = np.nonzero(np.any(b < a, axis=-1))[0] if tube.shape == "rect" else np.nonzero(b < 0)[0]
    if len(bad):
        what = "lower > upper" if tube.shape == "rect" else "radius < 0"
        raise ValueError(f"the tube is empty at t = {t[bad[0]]:g} s ({what}): not a valid tube")
