"""Tube synthesis: STL spec -> MILP on basis coefficients -> Tube, certified by verify().

Soundness argument (what makes every trajectory inside the tube satisfy the formula):

1. The formula is put in negation normal form; each literal becomes a conjunction/disjunction of
   affine functionals ``g(t) = alpha . P(t) + beta`` of the tube's functions P (rect: lower and
   upper bounds; ball: centre and radius) such that ``g(t) >= m`` implies the literal's robustness
   is >= m at every point of Gamma(t) (worst case over the box / ball; exact for linear atoms and
   boxes, a sound polyhedral approximation for Euclidean balls).
2. "g >= m for all t in [s, e]" is imposed on the Bernstein coefficients of g restricted to
   [s, e] (split at the knots and into cells): by the convex-hull property this is a sufficient
   condition in continuous time, not only at samples.
3. Temporal operators compile recursively on time *intervals*: "phi holds at every time of I".
   G[a,b] shifts the interval. F[a,b], U[a,b], R[a,b] and | choose witnesses with binaries
   (big-M with bounds from the variable ranges). An eventually witness is a window of length
   ``dt`` inside every [t+a, t+b] of its chunk of I, so it contains a sample of *any* sampling
   with period <= dt, whatever its phase. When [a,b] is shorter than dt, the witness is a sample
   time k*dt (valid for samplings whose grid contains k*dt: period dt/n, phase 0).
4. The initial set lies in Gamma(0); widths (rect) / the radius (ball) are >= eta everywhere.

The solver maximises the margin m minus a smoothness regulariser (L1 of second differences of the
coefficients, scaled by the variable ranges) plus an optional capped width reward. The result is
re-checked by ``verify`` (which does not reuse these constraints) and refused if its margin <= 0.
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import scipy.sparse as sp
from scipy.optimize import Bounds, LinearConstraint, milp

from stt_rl.stl import formula as fm

from .basis import Basis, _cell_edges
from .tube import Tube, TubeInfeasibleError, TubeTimeoutError

__all__ = ["synthesize", "SynthesisSettings", "as_spec", "TubeInfeasibleError", "TubeTimeoutError"]

_TOL = 1e-9


# --------------------------------------------------------------------------- spec handling

@dataclass(frozen=True)
class _SpecView:
    variables: tuple
    horizon: float
    formula: Any
    regions: dict
    initial: dict
    text: str
    source: Any = None


def _region_from_toml(name, d, variables):
    if not isinstance(d, Mapping) or not d:
        raise ValueError(f"region {name}: expected a table of intervals or center/radius")
    if "center" in d or "radius" in d:
        c = d.get("center")
        if not isinstance(c, Mapping) or "radius" not in d:
            raise ValueError(f"region {name}: a ball needs center = {{...}} and radius")
        for v in c:
            if v not in variables:
                raise ValueError(f"region {name} uses unknown variable {v!r} (variables: {list(variables)})")
        return fm.Ball(tuple((k, float(v)) for k, v in c.items()), float(d["radius"]))
    for v, iv in d.items():
        if v not in variables:
            raise ValueError(f"region {name} uses unknown variable {v!r} (variables: {list(variables)})")
        if not (isinstance(iv, (list, tuple)) and len(iv) == 2):
            raise ValueError(f"region {name}: {v} must be [lo, hi]")
    return fm.Box(tuple((v, float(iv[0]), float(iv[1])) for v, iv in d.items()))


def _load_fallback(path) -> _SpecView:
    """Minimal TOML reader used only while stt_rl.stl has no load_spec."""
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib

    from stt_rl.stl import parse

    text = Path(path).read_text()
    d = tomllib.loads(text)
    s = d.get("spec")
    if s is None:
        raise ValueError(f"{path}: no [spec] table")
    variables = tuple(s["variables"])
    regions = {k: _region_from_toml(k, v, variables) for k, v in s.get("regions", {}).items()}
    f = parse(s["formula"], variables=variables, regions=regions)
    init = {k: (float(v[0]), float(v[1])) for k, v in s.get("initial", {}).items()}
    return _SpecView(variables, float(s["horizon"]), f, regions, init, text, str(path))


def as_spec(spec) -> Any:
    """A Spec (stt_rl.stl.spec), a path to a spec TOML file, or anything with the Spec attributes."""
    if isinstance(spec, (str, Path)):
        try:
            from stt_rl.stl import load_spec  # type: ignore[attr-defined]
        except ImportError:
            return _load_fallback(spec)
        return load_spec(spec)
    for k in ("variables", "horizon", "formula"):
        if not hasattr(spec, k):
            raise TypeError(f"spec must be a Spec or a path to a spec file; {type(spec).__name__} has no {k!r}")
    return spec


def spec_initial(spec) -> dict:
    return dict(getattr(spec, "initial", None) or {})


# --------------------------------------------------------------------------- settings

@dataclass(frozen=True)
class SynthesisSettings:
    """Everything that determines the MILP, recorded in the tube file."""

    shape: str = "rect"
    variables: tuple = ()
    basis: str = "bspline"
    degree: int = 3
    segments: int = 0            # 0: automatic (about one knot span per second, 8..40)
    cell: float = 0.0            # hull-cell length (s); 0: span/2
    or_cell: float = 0.0         # pieces on which a disjunction over an interval picks one disjunct; 0: span
    eta: Any = 0.0               # minimum width (rect, per variable or one number) / radius (ball)
    dt: float = 0.1              # sampling period the witnesses are valid for
    max_witnesses: int = 6       # candidate witness windows per eventually/until chunk
    smoothness: float = 0.05     # weight of the L1 second-difference regulariser
    width_weight: float = 0.0    # weight of the L1 pull of the widths (rect) / radius (ball) to target_width
    target_width: Any = 0.0      # preferred width per variable (rect) or radius (ball); 0: none
    time_limit: float = 30.0     # MILP wall-clock limit (s)
    mip_gap: float = 0.02
    keep_margin: float = 0.9     # phase 2 (smoothness, width) keeps this fraction of the best margin
    until: str = "paper"
    bounds: Any = None           # {var: (lo, hi)} ranges for the tube functions; None: from the spec

    def to_json(self) -> dict:
        out = {}
        for k in self.__dataclass_fields__:
            v = getattr(self, k)
            out[k] = list(v) if isinstance(v, tuple) else v
        return out


# --------------------------------------------------------------------------- literals -> affine functionals

@dataclass
class _Lit:
    alpha: np.ndarray   # over the tube functions
    beta: float
    label: str


class _Geom:
    """Worst cases of literals over Gamma(t), as affine functionals of the tube's functions."""

    def __init__(self, shape: str, tvars: tuple):
        self.shape, self.tvars = shape, tvars
        self.d = len(tvars)
        self.idx = {v: i for i, v in enumerate(tvars)}
        self.nf = 2 * self.d if shape == "rect" else self.d + 1

    def _i(self, name, label):
        if name not in self.idx:
            raise ValueError(
                f"the formula's atom {label} reads variable {name!r}, which the tube does not "
                f"constrain (tube variables: {list(self.tvars)}); pass variables=[...] including it")
        return self.idx[name]

    def linear(self, terms, b, label) -> _Lit:
        """Worst case over Gamma(t) of sum c*x - b."""
        alpha = np.zeros(self.nf)
        a = np.zeros(self.d)
        for name, c in terms:
            a[self._i(name, label)] += c
        if self.shape == "rect":
            alpha[: self.d] = np.maximum(a, 0.0)
            alpha[self.d:] = np.minimum(a, 0.0)
        else:
            alpha[: self.d] = a
            alpha[self.d] = -np.linalg.norm(a)
        return _Lit(alpha, -float(b), label)

    def literal(self, f, neg: bool):
        label = str(fm.Not(f) if neg else f)
        if isinstance(f, fm.Linear):
            ge = f.op in (">=", ">")
            if ge != neg:   # sum c x >= b
                return self.linear(f.terms, f.bound, label)
            return self.linear(tuple((n, -c) for n, c in f.terms), -f.bound, label)
        if isinstance(f, fm.Abs):
            le = f.op in ("<=", "<")
            a, o, c = f.terms, f.offset, f.bound
            na = tuple((n, -k) for n, k in a)
            if le != neg:  # |a x + o| <= c  ==  (-a x >= o - c) & (a x >= -o - c), exact
                return ("and", [self.linear(na, o - c, label), self.linear(a, -o - c, label)])
            return ("or", [self.linear(a, c - o, label), self.linear(na, c + o, label)])
        if isinstance(f, fm.InRegion):
            return self.region(f.name, f.region, neg, label)
        raise TypeError(f"not an atom: {f!r}")

    def region(self, name, reg, neg, label):
        if isinstance(reg, fm.Box):
            faces_in, faces_out = [], []
            for v, lo, hi in reg.bounds:
                faces_in += [self.linear(((v, 1.0),), lo, label), self.linear(((v, -1.0),), -hi, label)]
                faces_out += [self.linear(((v, -1.0),), -lo, label), self.linear(((v, 1.0),), hi, label)]
            return ("or", faces_out) if neg else ("and", faces_in)
        # Euclidean ball
        names = [v for v, _ in reg.center]
        c0 = np.array([c for _, c in reg.center])
        ii = [self._i(v, label) for v in names]
        k, R = len(names), reg.radius
        if neg:  # separated by a hyperplane with unit normal u: u.(x - c0) >= R  =>  ||x-c0|| >= R
            lits = [self.linear(tuple(zip(names, u)), float(u @ c0) + R, label) for u in _unit_dirs(k)]
            return ("or", lits)
        lits = []
        if self.shape == "ball":  # ||c - c0|| <= R - r - m via an inscribed polytope {D w <= kappa rho}
            D, kap = _inner_dirs(k)
            for u in D:
                alpha = np.zeros(self.nf)
                alpha[ii] = -u / kap
                alpha[self.d] = -1.0
                lits.append(_Lit(alpha, R + float(u @ c0) / kap, label))
        else:  # farthest corner: v_i = max(c0_i - l_i, u_i - c0_i); ||v|| <= R - m
            D, kap = _orthant_dirs(k)
            for u in D:
                for choice in range(2 ** k):
                    alpha = np.zeros(self.nf)
                    beta = kap * R
                    for j in range(k):
                        if (choice >> j) & 1:   # u_j * (upper - c0)
                            alpha[self.d + ii[j]] -= u[j]
                            beta += u[j] * c0[j]
                        else:                   # u_j * (c0 - lower)
                            alpha[ii[j]] += u[j]
                            beta -= u[j] * c0[j]
                    lits.append(_Lit(alpha / kap, beta / kap, label))
        return ("and", lits)


def _unit_dirs(k):
    if k == 1:
        return [np.array([1.0]), np.array([-1.0])]
    if k == 2:
        th = np.arange(16) * (2 * np.pi / 16)
        return list(np.stack([np.cos(th), np.sin(th)], 1))
    import itertools
    out = [np.array(s, float) for s in itertools.product((-1, 0, 1), repeat=k) if any(s)]
    return [u / np.linalg.norm(u) for u in out]


def _inner_dirs(k):
    """Directions D and kappa with {w: D w <= kappa rho} inside the ball of radius rho."""
    if k == 1:
        return np.array([[1.0], [-1.0]]), 1.0
    if k == 2:
        N = 16
        th = np.arange(N) * (2 * np.pi / N)
        return np.stack([np.cos(th), np.sin(th)], 1), math.cos(math.pi / N)
    import itertools
    D = np.array(list(itertools.product((-1.0, 1.0), repeat=k))) / math.sqrt(k)
    return D, 1.0 / math.sqrt(k)   # the cross-polytope ||w||_1 <= rho


def _orthant_dirs(k):
    """Non-negative directions D and kappa with {w >= 0: D w <= kappa rho} inside the ball."""
    if k == 1:
        return np.array([[1.0]]), 1.0
    if k == 2:
        n = 5
        th = np.arange(n) * (np.pi / 2 / (n - 1))
        return np.stack([np.cos(th), np.sin(th)], 1), math.cos(np.pi / 4 / (n - 1))
    return np.ones((1, k)) / math.sqrt(k), 1.0 / math.sqrt(k)


# --------------------------------------------------------------------------- compiler

@dataclass
class _Con:
    lit: _Lit
    s: float
    e: float
    act: int | None
    group: int


class _Compiler:
    def __init__(self, geom: _Geom, basis: Basis, cell: float, dt: float, max_w: int, until: str,
                 or_cell: float):
        self.geom, self.basis, self.cell, self.dt = geom, basis, cell, dt
        self.or_cell = or_cell
        self.max_w, self.until = max_w, until
        self.T = basis.horizon
        self.cons: list[_Con] = []
        self.nbin = 0
        self.sums: list[tuple[list[int], int | None]] = []
        self.zero: list[int] = []
        self.false_groups: list[int] = []
        self._lits: dict = {}

    def bins(self, k: int, act: int | None) -> list[int]:
        z = list(range(self.nbin, self.nbin + k))
        self.nbin += k
        self.sums.append((z, act))
        return z

    def _lit_tree(self, f, neg):
        key = (f, neg)
        if key not in self._lits:
            self._lits[key] = self.geom.literal(f, neg)
        return self._lits[key]

    def _check_window(self, s, e, f):
        if e > self.T + 1e-9 * max(1.0, self.T):
            raise ValueError(f"the spec's horizon {self.T:g} s is shorter than the formula needs: "
                             f"{f} is evaluated up to t = {e:g} s")

    def node(self, f, s, e, act, g):
        self._check_window(s, e, f)
        if isinstance(f, _Lit):
            self.cons.append(_Con(f, s, e, act, g))
        elif isinstance(f, tuple):  # ("and"|"or", children) from a literal
            kind, ch = f
            if kind == "and":
                for c in ch:
                    self.node(c, s, e, act, g)
            else:
                self._or(ch, s, e, act, g)
        elif isinstance(f, fm.TrueF):
            pass
        elif isinstance(f, fm.FalseF):
            if act is None:
                self.false_groups.append(g)
            else:
                self.zero.append(act)
        elif isinstance(f, fm.Not):
            self.node(self._lit_tree(f.arg, True), s, e, act, g)
        elif fm.is_atom(f):
            self.node(self._lit_tree(f, False), s, e, act, g)
        elif isinstance(f, fm.And):
            for c in f.args:
                self.node(c, s, e, act, g)
        elif isinstance(f, fm.Or):
            self._or(list(f.args), s, e, act, g)
        elif isinstance(f, fm.Always):
            self.node(f.arg, s + f.a, e + f.b, act, g)
        elif isinstance(f, fm.Eventually):
            for cs, ce, wins in self._witness_plan(s, e, f.a, f.b, f):
                for z, (w0, w1) in zip(self.bins(len(wins), act), wins):
                    self.node(f.arg, w0, w1, z, g)
        elif isinstance(f, fm.Until):
            for cs, ce, wins in self._witness_plan(s, e, f.a, f.b, f):
                lo = cs + f.a if self.until == "paper" else cs
                for z, (w0, w1) in zip(self.bins(len(wins), act), wins):
                    self.node(f.rhs, w0, w1, z, g)
                    self.node(f.lhs, lo, w1, z, g)
        elif isinstance(f, fm.Release):
            # for all t1: rhs(t1) or lhs at some t2 <= t1 (sound for both until conventions)
            for cs, ce, wins in self._witness_plan(s, e, f.a, f.b, f):
                zs = self.bins(len(wins) + 1, act)
                self.node(f.rhs, cs + f.a, ce + f.b, zs[0], g)
                for z, (w0, w1) in zip(zs[1:], wins):
                    self.node(f.lhs, w0, w1, z, g)
                    self.node(f.rhs, cs + f.a, w1, z, g)
        elif isinstance(f, fm.Implies):
            self.node(fm.nnf(f), s, e, act, g)
        else:
            raise TypeError(f"cannot compile {f!r}")

    def _or(self, children, s, e, act, g):
        # on an interval, each cell picks its own disjunct (sound: one holds on the whole cell)
        edges = [s, e] if e - s <= 1e-12 else _cell_edges(self.basis, s, e, self.or_cell)
        for a, c in zip(edges[:-1], edges[1:]):
            for z, ch in zip(self.bins(len(children), act), children):
                self.node(ch, a, c, z, g)

    def _samples_in(self, lo, hi):
        dt = self.dt
        k0, k1 = math.ceil(lo / dt - _TOL), math.floor(hi / dt + _TOL)
        return [k * dt for k in range(k0, k1 + 1)]

    def _witness_plan(self, s, e, a, b, f):
        """Chunks [cs, ce] of [s, e] with candidate witness windows inside every [t+a, t+b]."""
        w = self.dt
        if (b - a) - (e - s) >= w - 1e-12:
            chunks = [(s, e)]
        elif b - a > w:
            L = (b - a) - w
            n = max(1, math.ceil((e - s) / L - 1e-9))
            ed = np.linspace(s, e, n + 1)
            chunks = list(zip(ed[:-1], ed[1:]))
        else:  # window shorter than dt: sample-time witnesses from sample-time chunks
            pts = [s] if e - s <= 1e-12 else self._samples_in(s, e)
            chunks = [(p, p) for p in pts]
        plan = []
        for cs, ce in chunks:
            r0, r1 = ce + a, cs + b
            if r1 - r0 >= w - 1e-12:
                n = max(1, min(self.max_w, int(math.floor((r1 - r0 - w) / w + 1e-9)) + 1))
                st = np.linspace(r0, r1 - w, n) if n > 1 else np.array([r0 + 0.5 * (r1 - r0 - w)])
                wins = [(float(x), float(min(x + w, r1))) for x in st]
            else:
                pts = self._samples_in(r0, r1)
                if not pts:
                    raise ValueError(
                        f"{f}: the window [{r0:g}, {r1:g}] s holds no sample time k*dt for dt = "
                        f"{self.dt:g} s; use a smaller dt (synthesize(..., dt=...))")
                if len(pts) > self.max_w:
                    pts = [pts[i] for i in np.linspace(0, len(pts) - 1, self.max_w).round().astype(int)]
                wins = [(p, p) for p in pts]
            plan.append((cs, ce, wins))
        return plan


# --------------------------------------------------------------------------- ranges

def _ranges(spec, f, tvars, init, bounds):
    lo = {v: math.inf for v in tvars}
    hi = {v: -math.inf for v in tvars}

    def put(v, x):
        if v in lo and math.isfinite(x):
            lo[v], hi[v] = min(lo[v], x), max(hi[v], x)

    regs = dict(getattr(spec, "regions", None) or {})
    regs.update(f.regions)
    for r in regs.values():
        if isinstance(r, fm.Box):
            for v, a, b in r.bounds:
                put(v, a), put(v, b)
        else:
            for v, c in r.center:
                put(v, c - r.radius), put(v, c + r.radius)
    for v, (a, b) in init.items():
        put(v, a), put(v, b)
    for node in fm.subformulas(f):
        if isinstance(node, fm.Linear) and len(node.terms) == 1:
            (v, c), = node.terms
            put(v, node.bound / c)
        elif isinstance(node, fm.Abs) and len(node.terms) == 1:
            (v, c), = node.terms
            put(v, (node.bound - node.offset) / c), put(v, (-node.bound - node.offset) / c)
    out = {}
    for v in tvars:
        if bounds and v in bounds:
            out[v] = (float(bounds[v][0]), float(bounds[v][1]))
            continue
        if not math.isfinite(lo[v]):
            raise ValueError(f"cannot bound tube variable {v!r}: no region, initial set or atom "
                             f"mentions it; pass bounds={{{v!r}: (lo, hi)}}")
        ext = max(hi[v] - lo[v], 1e-3 * max(1.0, abs(lo[v])))
        out[v] = (lo[v] - 0.1 * ext, hi[v] + 0.1 * ext)
    return out


def _per_var(x, tvars, name):
    if isinstance(x, Mapping):
        unknown = set(x) - set(tvars) - {"radius"}
        if unknown:
            raise ValueError(f"{name} names variables the tube does not have: {sorted(unknown)}")
        return np.array([float(x.get(v, 0.0)) for v in tvars])
    return np.full(len(tvars), float(x))


def _groups(f):
    if isinstance(f, fm.And):
        return list(f.args)
    return [f]


# --------------------------------------------------------------------------- MILP

class _Model:
    """Variables: [P (n_coef * nf, column-major by function), m, z (binaries), aux...]."""

    def __init__(self, comp: _Compiler, geom: _Geom, basis: Basis, ranges, eta, init, st: SynthesisSettings):
        self.comp, self.geom, self.basis, self.st = comp, geom, basis, st
        n, nf, d = basis.n_coef, geom.nf, geom.d
        tv = geom.tvars
        self.n, self.nf = n, nf
        rlo = np.array([ranges[v][0] for v in tv])
        rhi = np.array([ranges[v][1] for v in tv])
        ext = rhi - rlo
        # bounds on the tube functions' coefficients
        if geom.shape == "rect":
            flo, fhi = np.concatenate([rlo, rlo]), np.concatenate([rhi, rhi])
            fscale = np.concatenate([ext, ext])
        else:
            flo = np.concatenate([rlo, [float(np.max(eta))]])
            fhi = np.concatenate([rhi, [0.5 * float(np.max(ext))]])
            fscale = np.concatenate([ext, [float(np.max(ext))]])
        self.flo, self.fhi = flo, fhi
        self.m_hi = float(np.max(ext))
        self.m_lo = 1e-6
        lb = np.repeat(flo, n).astype(float)
        ub = np.repeat(fhi, n).astype(float)
        # initial set inside Gamma(0): the value at t = 0 is the first coefficient (clamped bases)
        if init:
            ilo = np.array([init[v][0] for v in tv])
            ihi = np.array([init[v][1] for v in tv])
            if geom.shape == "rect":
                for i in range(d):
                    ub[i * n] = min(ub[i * n], ilo[i])
                    lb[(d + i) * n] = max(lb[(d + i) * n], ihi[i])
            else:
                ctr = 0.5 * (ilo + ihi)
                for i in range(d):
                    lb[i * n] = ub[i * n] = ctr[i]
                lb[d * n] = max(lb[d * n], 0.5 * float(np.linalg.norm(ihi - ilo)) * (1 + 1e-9))
            bad = np.nonzero(lb > ub + 1e-12)[0]
            if len(bad):
                j = bad[0] // n
                v = tv[j % d] if j < nf - (geom.shape == "ball") else "radius"
                raise ValueError(f"the initial set {init} does not fit the variable range of {v}: "
                                 f"{ranges.get(v, '')}; pass bounds=...")
        lb, ub = self._tighten(comp, basis, lb, ub)
        self.clb, self.cub = lb.reshape(nf, n), ub.reshape(nf, n)
        self.nP = n * nf
        self.im = self.nP
        self.ib = self.nP + 1
        nb = comp.nbin
        self.nb = nb
        cols = [lb, [self.m_lo], np.zeros(nb)]
        colsu = [ub, [self.m_hi], np.ones(nb)]
        for zi in comp.zero:
            colsu[2][zi] = 0.0
        obj = [np.zeros(self.nP), [-1.0], np.zeros(nb)]
        integ = [np.zeros(self.nP), [0], np.ones(nb)]
        rows: list = []  # (A coo parts, lb, ub)
        self.nvar = self.ib + nb
        # smoothness: s >= +-(D2 P_j) / scale_j
        A_parts, lbs, ubs = [], [], []
        self._row = 0

        def add(r, c, v, lo_, hi_):
            A_parts.append((np.asarray(r) + self._row, np.asarray(c), np.asarray(v)))
            lbs.append(lo_), ubs.append(hi_)
            self._row += len(lo_)

        self._add = add
        if st.smoothness > 0 and n >= 3:
            k = n - 2
            ns = k * nf
            i0 = self.nvar
            self.nvar += ns
            cols.append(np.zeros(ns)), colsu.append(np.full(ns, np.inf))
            obj.append(np.full(ns, st.smoothness / ns)), integ.append(np.zeros(ns))
            for j in range(nf):
                for sign in (1.0, -1.0):
                    r = np.repeat(np.arange(k), 4)
                    base = j * n + np.arange(k)
                    c = np.stack([base, base + 1, base + 2, np.full(k, i0 + j * k) + np.arange(k)], 1).ravel()
                    v = np.tile([-sign / fscale[j], 2 * sign / fscale[j], -sign / fscale[j], 1.0], k)
                    add(r, c, v, np.zeros(k), np.full(k, np.inf))
        # minimum width (rect): control points of upper - lower >= eta (convex hull => everywhere)
        if geom.shape == "rect":
            for i in range(d):
                r = np.repeat(np.arange(n), 2)
                c = np.stack([i * n + np.arange(n), (d + i) * n + np.arange(n)], 1).ravel()
                v = np.tile([-1.0, 1.0], n)
                add(r, c, v, np.full(n, eta[i]), np.full(n, np.inf))
        # width tracking: |width control point - target| (L1), so free stretches settle at the
        # target width and constrained ones shrink as needed
        tw = st._tw
        if st.width_weight > 0 and np.any(tw > 0):
            fun = [(i, tw[i]) for i in range(d) if tw[i] > 0] if geom.shape == "rect" else [(0, tw[0])]
            nw = n * len(fun)
            i0 = self.nvar
            self.nvar += nw
            cols.append(np.zeros(nw))
            colsu.append(np.full(nw, np.inf))
            obj.append(np.concatenate([np.full(n, st.width_weight / (nw * cap)) for _, cap in fun]))
            integ.append(np.zeros(nw))
            for q, (i, cap) in enumerate(fun):
                wc = i0 + q * n + np.arange(n)
                for sign in (1.0, -1.0):   # e >= sign * (width - cap)
                    if geom.shape == "rect":
                        r = np.repeat(np.arange(n), 3)
                        c = np.stack([(d + i) * n + np.arange(n), i * n + np.arange(n), wc], 1).ravel()
                        v = np.tile([-sign, sign, 1.0], n)
                    else:
                        r = np.repeat(np.arange(n), 2)
                        c = np.stack([d * n + np.arange(n), wc], 1).ravel()
                        v = np.tile([-sign, 1.0], n)
                    add(r, c, v, np.full(n, -sign * cap), np.full(n, np.inf))
        # binaries: sum of children >= parent (or >= 1)
        for zs, act in comp.sums:
            r = np.zeros(len(zs) + (act is not None), int)
            c = np.array(zs + ([act] if act is not None else [])) + self.ib
            v = np.array([1.0] * len(zs) + ([-1.0] if act is not None else []))
            add(r, c, v, np.array([0.0 if act is not None else 1.0]), np.array([np.inf]))
        # the formula's constraints
        self.con_rows = []
        for con in comp.cons:
            H = basis.hull_rows(con.s, con.e, comp.cell)
            lit = con.lit
            nz = np.nonzero(lit.alpha)[0]
            rr = H.shape[0]
            # big-M per row from the coefficient bounds (hull rows are convex combinations)
            gmin = np.full(rr, lit.beta)
            for j in nz:
                a = lit.alpha[j]
                gmin += a * (H @ (self.clb[j] if a > 0 else self.cub[j]))
            M = np.maximum(self.m_hi - gmin, 0.0) + 1e-3 * self.m_hi
            ri = np.broadcast_to(np.arange(rr)[None, :, None], (len(nz), rr, n)).ravel()
            ci = (nz[:, None, None] * n + np.arange(n)[None, None, :] + 0 * np.arange(rr)[None, :, None]).ravel()
            vi = (lit.alpha[nz][:, None, None] * H[None]).ravel()
            r_extra = [np.arange(rr)]
            c_extra = [np.full(rr, self.im)]
            v_extra = [np.full(rr, -1.0)]
            lo_ = np.full(rr, -lit.beta)
            if con.act is not None:
                r_extra.append(np.arange(rr)), c_extra.append(np.full(rr, self.ib + con.act))
                v_extra.append(-M)
                lo_ = lo_ - M
            self.con_rows.append((self._row, rr, M))
            add(np.concatenate([ri] + r_extra), np.concatenate([ci] + c_extra),
                np.concatenate([vi] + v_extra), lo_, np.full(rr, np.inf))
        self.lb = np.concatenate(cols)
        self.ub = np.concatenate(colsu)
        self.c = np.concatenate(obj)
        self.integrality = np.concatenate(integ)
        if A_parts:
            r = np.concatenate([p[0] for p in A_parts])
            c = np.concatenate([p[1] for p in A_parts])
            v = np.concatenate([p[2] for p in A_parts])
            self.A = sp.csr_matrix((v, (r, c)), shape=(self._row, self.nvar))
        else:
            self.A = sp.csr_matrix((0, self.nvar))
        self.A_lb = np.concatenate(lbs) if lbs else np.zeros(0)
        self.A_ub = np.concatenate(ubs) if ubs else np.zeros(0)

    @staticmethod
    def _tighten(comp, basis, lb, ub):
        """Interval propagation of the unconditional constraints onto the coefficients whose
        support lies inside the constraint's window (sound: it only shrinks the search space; it
        keeps control points near the curve and makes the big-M constants tight)."""
        n = basis.n_coef
        lb, ub = lb.copy(), ub.copy()
        nf = len(lb) // n
        flo = lb.reshape(nf, n).min(1)
        fhi = ub.reshape(nf, n).max(1)
        kn = basis.knots
        p = basis.degree
        if basis.kind == "bspline":
            sup = np.stack([kn[:n], kn[p + 1: p + 1 + n]], 1)
        else:
            sup = np.tile([0.0, basis.horizon], (n, 1))
        for con in comp.cons:
            if con.act is not None or con.e - con.s <= 1e-12:
                continue
            inside = np.nonzero((sup[:, 0] >= con.s - 1e-9) & (sup[:, 1] <= con.e + 1e-9))[0]
            if not len(inside):
                continue
            a = con.lit.alpha
            nz = np.nonzero(a)[0]
            top = np.where(a > 0, a * fhi, a * flo)  # max of each term
            for j in nz:
                rest = float(np.sum(top[nz]) - top[j])
                bound = (1e-6 - con.lit.beta - rest) / a[j]
                idx = j * n + inside
                if a[j] > 0:
                    lb[idx] = np.maximum(lb[idx], bound)
                else:
                    ub[idx] = np.minimum(ub[idx], bound)
        return lb, np.maximum(ub, lb)

    def solve(self, time_limit):
        """Two phases: (1) the MILP for the margin alone (a max-min problem, which HiGHS solves
        fast), (2) with the binaries fixed, the LP for the full objective (margin, smoothness,
        width) keeping at least ``keep_margin`` of the phase-1 margin."""
        t0 = time.perf_counter()
        cons = [LinearConstraint(self.A, self.A_lb, self.A_ub)] if self.A.shape[0] else []
        opts = {"time_limit": float(time_limit), "mip_rel_gap": self.st.mip_gap,
                "disp": bool(os.environ.get("STT_RL_MILP_LOG")), "presolve": True}
        c1 = np.zeros_like(self.c)
        c1[self.im] = -1.0
        has_reg = bool(np.any(self.c[self.ib + self.nb:] != 0))
        res = milp(c1 if has_reg else self.c, integrality=self.integrality,
                   bounds=Bounds(self.lb, self.ub), constraints=cons, options=opts)
        if res.x is None or not has_reg:
            return res
        m1 = float(res.x[self.im])
        lb, ub = self.lb.copy(), self.ub.copy()
        zb = slice(self.ib, self.ib + self.nb)
        lb[zb] = ub[zb] = np.round(res.x[zb])
        lb[self.im] = max(self.m_lo, self.st.keep_margin * m1)
        left = max(1.0, float(time_limit) - (time.perf_counter() - t0))
        res2 = milp(self.c, integrality=np.zeros_like(self.integrality), bounds=Bounds(lb, ub),
                    constraints=cons, options={**opts, "time_limit": left})
        return res2 if res2.x is not None else res

    def coefs(self, x):
        P = x[: self.nP].reshape(self.nf, self.n).T  # (n, nf)
        d = self.geom.d
        if self.geom.shape == "rect":
            return P[:, :d], P[:, d:]
        return P[:, :d], P[:, d]

    def diagnose(self, time_limit, forbid=()):
        """Elastic re-solve: one slack per top-level conjunct; the ones that must give way
        (``forbid``: conjuncts that get no slack, to find the other side of a conflict)."""
        comp = self.comp
        ng = max([c.group for c in comp.cons], default=-1) + 1
        if ng == 0:
            return []
        A = self.A.tolil(copy=True)
        A.resize((A.shape[0], self.nvar + ng))
        for (r0, rr, M), con in zip(self.con_rows, comp.cons):
            for r in range(r0, r0 + rr):
                A[r, self.nvar + con.group] = 1.0
        lb = np.concatenate([self.lb, np.zeros(ng)])
        ub = np.concatenate([self.ub, np.full(ng, 10 * self.m_hi + 10)])
        for gi in forbid:
            ub[self.nvar + gi] = 0.0
        ub[self.im] = lb[self.im]  # margin fixed at its floor
        c = np.concatenate([np.zeros(self.nvar), np.ones(ng)])
        integ = np.concatenate([self.integrality, np.zeros(ng)])
        res = milp(c, integrality=integ, bounds=Bounds(lb, ub),
                   constraints=[LinearConstraint(A.tocsr(), self.A_lb, self.A_ub)],
                   options={"time_limit": float(time_limit), "disp": False, "mip_rel_gap": 1e-2})
        if res.x is None:
            return None
        slack = res.x[self.nvar:]
        out = []
        for gi in np.nonzero(slack > 1e-6)[0]:
            # the time window of this group's constraints that are violated without the slack
            x = res.x.copy()
            x[self.nvar + gi] = 0.0
            viol = (A.tocsr() @ x) < self.A_lb - 1e-7
            ts = [(con.s, con.e, con.lit.label) for (r0, rr, M), con in zip(self.con_rows, comp.cons)
                  if con.group == gi and viol[r0:r0 + rr].any()]
            if ts:
                s0, e0 = min(t[0] for t in ts), max(t[1] for t in ts)
                labs = sorted({t[2] for t in ts})
            else:
                s0 = e0 = float("nan")
                labs = []
            out.append((int(gi), float(slack[gi]), s0, e0, labs))
        return out


# --------------------------------------------------------------------------- entry point

def synthesize(spec, *, shape: str = "rect", variables=None, basis: str = "bspline", degree: int | None = None,
               segments: int | None = None, cell: float | None = None, or_cell: float | None = None, eta=None, dt: float = 0.1,
               max_witnesses: int = 6, smoothness: float = 0.05, width_weight: float = 0.0,
               target_width=0.0, time_limit: float = 30.0, mip_gap: float = 0.02, keep_margin: float = 0.9, until: str = "paper",
               bounds: Mapping | None = None, verify: bool = True) -> Tube:
    """Synthesize a tube Gamma such that every trajectory inside it satisfies the spec.

    spec: a Spec, or a path to a spec TOML file. shape: "rect" (box) or "ball".
    variables: the state variables the tube constrains (default: those the formula reads, in the
    spec's order). basis: "bspline" (clamped, uniform, C^(degree-1)) or "bernstein" (one global
    polynomial, the paper's form). degree: default 3 (bspline) / 6 (bernstein). segments: knot
    spans of the B-spline (default: about one per second, 8..40). cell: length of the hull cells
    (default: half a span; the convex-hull bound is tighter with smaller cells).
    eta: minimum width per variable (rect; a number or {var: width}) or minimum radius (ball);
    default 2% of each variable's range. dt: the sampling period the guarantee is for (see module
    doc). smoothness: weight of the L1 second-difference regulariser. width_weight, target_width:
    pull widths (rect) or the radius (ball) towards target_width where the spec leaves room. time_limit (s), mip_gap: MILP solver settings; the MILP
    maximises the margin, then an LP with the binaries fixed optimises margin - smoothness + width
    keeping at least keep_margin of that margin.
    until: "paper" or "standard" until semantics. bounds: {var: (lo, hi)} ranges for the tube
    (default: the spec's regions, initial set and atom thresholds, padded by 10%).

    Returns a Tube with ``tube.margin`` = verify(tube, spec) > 0: every trajectory x with
    x(t) in Gamma(t) has robustness >= margin under the monitor sampled at k*dt (and at k*dt/n).
    Raises TubeInfeasibleError (naming the conjuncts and windows in conflict), TubeTimeoutError,
    or ValueError for bad input.
    """
    t_start = time.perf_counter()
    spec = as_spec(spec)
    if shape not in ("rect", "ball"):
        raise ValueError(f"shape must be 'rect' or 'ball', got {shape!r}")
    if until not in ("paper", "standard"):
        raise ValueError(f"until must be 'paper' or 'standard', got {until!r}")
    if not (dt > 0 and math.isfinite(dt)):
        raise ValueError(f"dt must be positive, got {dt}")
    svars = tuple(spec.variables)
    T = float(spec.horizon)
    f0 = spec.formula
    f = fm.nnf(f0)
    if f0.horizon > T + 1e-9 * max(1.0, T):
        raise ValueError(f"the spec's horizon {T:g} s is shorter than the formula's horizon "
                         f"{f0.horizon:g} s")
    for name, r in dict(getattr(spec, "regions", None) or {}).items() | f.regions.items():
        unknown = sorted(r.variables - set(svars))
        if unknown:
            raise ValueError(f"region {name} is over unknown variables {unknown} (spec variables: {list(svars)})")
        if isinstance(r, fm.Box):
            for v, lo, hi in r.bounds:
                if not hi > lo:
                    raise ValueError(f"region {name} is empty: {v} in [{lo:g}, {hi:g}] has no interior")
        elif not r.radius > 0:
            raise ValueError(f"region {name} is empty: radius {r.radius:g}")
    unknown = sorted(f.variables - set(svars))
    if unknown:
        raise ValueError(f"the formula reads unknown variables {unknown} (spec variables: {list(svars)})")
    if variables is None:
        tvars = tuple(v for v in svars if v in f.variables)
    else:
        tvars = tuple(variables)
        bad = [v for v in tvars if v not in svars]
        if bad:
            raise ValueError(f"tube variables {bad} are not spec variables {list(svars)}")
        if len(set(tvars)) != len(tvars):
            raise ValueError(f"tube variables list a name twice: {list(tvars)}")
    if not tvars:
        raise ValueError("the tube has no variables (the formula reads none); pass variables=[...]")
    init_all = spec_initial(spec)
    init = {}
    if init_all:
        missing = [v for v in tvars if v not in init_all]
        if missing:
            raise ValueError(f"the initial set does not bound tube variables {missing}")
        for v in tvars:
            lo, hi = init_all[v]
            if not lo <= hi:
                raise ValueError(f"the initial set is empty: {v} in [{lo:g}, {hi:g}]")
            init[v] = (float(lo), float(hi))
    # basis
    if degree is None:
        degree = 6 if basis == "bernstein" else 3
    if basis == "bernstein":
        segments = 1
    elif segments is None or segments == 0:
        segments = int(min(40, max(8, round(T))))
    B = Basis(basis, int(degree), int(segments), T)
    if cell is None or cell == 0:
        cell = B.span / 2 if basis == "bspline" else T / max(8, 4 * int(degree))
    if or_cell is None or or_cell == 0:
        or_cell = B.span if basis == "bspline" else 2 * cell
    ranges = _ranges(spec, f, tvars, init, bounds)
    ext = np.array([ranges[v][1] - ranges[v][0] for v in tvars])
    if eta is None:
        eta_v = 0.02 * (ext / 1.5) if shape == "rect" else np.full(len(tvars), 0.02 * float(np.min(ext)) / 1.5)
    elif shape == "ball":
        if isinstance(eta, Mapping):
            raise ValueError("a ball tube has one radius: eta must be a number")
        eta_v = np.full(len(tvars), float(eta))
    else:
        eta_v = _per_var(eta, tvars, "eta")
    if np.any(eta_v <= 0):
        raise ValueError(f"eta must be > 0, got {eta_v.tolist()}")
    tw = _per_var(target_width, tvars, "target_width") if shape == "rect" else np.full(len(tvars), float(
        target_width if not isinstance(target_width, Mapping) else target_width.get("radius", 0.0)))
    st = SynthesisSettings(shape, tvars, basis, int(degree), int(segments), float(cell), float(or_cell),
                           eta_v.tolist() if shape == "rect" else float(eta_v[0]), float(dt),
                           int(max_witnesses), float(smoothness), float(width_weight),
                           tw.tolist(), float(time_limit), float(mip_gap), float(keep_margin), until,
                           None if bounds is None else {k: list(v) for k, v in bounds.items()})
    object.__setattr__(st, "_tw", tw)

    geom = _Geom(shape, tvars)
    comp = _Compiler(geom, B, float(cell), float(dt), int(max_witnesses), until, float(or_cell))
    groups = _groups(f)
    for gi, g in enumerate(groups):
        comp.node(g, 0.0, 0.0, None, gi)
    if comp.false_groups:
        names = "; ".join(str(groups[g]) for g in sorted(set(comp.false_groups)))
        raise TubeInfeasibleError(f"no tube can satisfy the spec: these conjuncts are false: {names}",
                                  [(str(groups[g]), (0.0, T)) for g in sorted(set(comp.false_groups))])
    if init:
        _check_initial(comp, geom, init, groups)
        _prune_initial(comp, geom, init)
    t_compiled = time.perf_counter()
    model = _Model(comp, geom, B, ranges, eta_v, init, st)
    t_built = time.perf_counter()
    res = model.solve(time_limit)
    t_solved = time.perf_counter()
    if res.x is None:
        if res.status == 1:
            raise TubeTimeoutError(
                f"the MILP solver reached time_limit={time_limit:g} s without finding a tube "
                f"({model.nb} binaries, {model.A.shape[0]} constraints). Raise it with "
                f"synthesize(..., time_limit=...) or `--time-limit` on the CLI, or make the problem "
                f"smaller (fewer segments, max_witnesses, a coarser cell)")
        _raise_infeasible(model, groups, st, init, time_limit)
    lower_or_c, upper_or_r = model.coefs(res.x)
    meta = {
        "spec": {"text": getattr(spec, "text", None) or str(f0), "formula": str(f0),
                 "source": None if getattr(spec, "source", None) is None else str(spec.source),
                 "variables": list(svars), "horizon": T},
        "dt": float(dt),
        "until": until,
        "synthesis": {
            "settings": st.to_json(),
            "solver": "scipy.optimize.milp (HiGHS)",
            "status": int(res.status), "optimal": bool(res.status == 0),
            "objective": float(res.fun), "milp_margin": float(res.x[model.im]),
            "binaries": int(model.nb), "constraints": int(model.A.shape[0]), "variables": int(model.nvar),
            "time_compile_s": t_compiled - t_start, "time_build_s": t_built - t_compiled,
            "time_solve_s": t_solved - t_built,
        },
    }
    tube = Tube.from_numpy(shape, tvars, B, (lower_or_c, upper_or_r), float("nan"), meta)
    if not verify:
        return tube
    from .verify import verify as _verify

    margin = float(_verify(tube, spec, dt=dt, until=until))
    meta["synthesis"]["time_verify_s"] = time.perf_counter() - t_solved
    meta["synthesis"]["time_total_s"] = time.perf_counter() - t_start
    if not margin > 0:
        raise TubeInfeasibleError(
            f"the solver's tube (MILP margin {res.x[model.im]:.3g}) failed independent verification "
            f"with margin {margin:.3g}; this is a bug or a numerical problem: try a smaller cell", [])
    return tube.with_margin(margin, meta)


def _check_initial(comp, geom, init, groups):
    """A literal required at t = 0 unconditionally must hold on the whole initial set."""
    tv = geom.tvars
    lo = np.array([init[v][0] for v in tv])
    hi = np.array([init[v][1] for v in tv])
    if geom.shape == "rect":
        P0 = np.concatenate([lo, hi])
    else:
        P0 = np.concatenate([0.5 * (lo + hi), [0.5 * np.linalg.norm(hi - lo)]])
    for con in comp.cons:
        if con.act is None and con.s <= 1e-12:
            g = float(con.lit.alpha @ P0 + con.lit.beta)
            if g <= 0:
                raise ValueError(
                    f"the initial set {init} cannot lie inside a valid tube: {con.lit.label} must "
                    f"hold at t = 0 on all of it (conjunct {groups[con.group]}), but its worst case "
                    f"over the initial set is {g:.4g}")


def _prune_initial(comp, geom, init):
    """Gamma(0) contains the initial set, so a conditional literal at t = 0 that fails on the
    initial set can never be chosen: fix its binary to 0 (implied, so sound; it removes branches
    such as the !S side of S -> ... when the tube starts on S)."""
    tv = geom.tvars
    lo = np.array([init[v][0] for v in tv])
    hi = np.array([init[v][1] for v in tv])
    P0 = (np.concatenate([lo, hi]) if geom.shape == "rect"
          else np.concatenate([0.5 * (lo + hi), [0.5 * np.linalg.norm(hi - lo)]]))
    for con in comp.cons:
        if con.act is not None and con.s <= 1e-12 and float(con.lit.alpha @ P0 + con.lit.beta) <= 1e-6:
            comp.zero.append(con.act)


def _raise_infeasible(model, groups, st, init, time_limit):
    diag = model.diagnose(time_limit)
    ctx = (f"shape={st.shape}, basis={st.basis} degree {st.degree} x {st.segments}, eta={st.eta}, "
           f"dt={st.dt}")
    if not diag:
        raise TubeInfeasibleError(
            "no tube satisfies the spec with these settings (" + ctx + "); the conflict involves "
            "the minimum width, the initial set or the variable ranges rather than one conjunct"
            + ("" if diag is not None else " (diagnosis timed out)"), [])
    # the other side of the conflict: forbid slack on the culprits, see who gives way instead
    other = model.diagnose(time_limit, forbid=[g[0] for g in diag]) or []
    known = {g[0] for g in diag}
    diag = diag + [g for g in other if g[0] not in known]
    parts, culprits = [], []
    for gi, slack, s0, e0, labs in diag:
        win = f"[{s0:g}, {e0:g}] s" if math.isfinite(s0) else "its window"
        lit = f" (literals {', '.join(labs[:4])})" if labs else ""
        parts.append(f"  - {groups[gi]}: violated on {win} by up to {slack:.3g}{lit}")
        culprits.append((str(groups[gi]), (s0, e0)))
    others = " with the initial set and minimum width" if init else " with the minimum width"
    raise TubeInfeasibleError(
        "no tube satisfies the spec (" + ctx + "). These sub-formulas cannot hold together" + others
        + ":\n" + "\n".join(parts), culprits)
