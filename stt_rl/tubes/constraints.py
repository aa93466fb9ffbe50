"""Formulas -> constraints: each literal of the negation normal form as affine functionals of the
tube's functions (worst case over Gamma(t)), and the temporal operators as those functionals
required on time windows, chosen among by binaries.

1. A literal becomes a conjunction/disjunction of affine functionals ``g(t) = alpha . P(t) + beta``
   of the tube's functions P (rect: lower and upper bounds; ball: centre and radius) such that
   ``g(t) >= m`` implies the literal's robustness is >= m at every point of Gamma(t) (exact for
   linear atoms and boxes, a sound polyhedral approximation for Euclidean balls).
2. Temporal operators compile recursively on time *intervals*: "phi holds at every time of I".
   G[a,b] shifts the interval. F[a,b], U[a,b], R[a,b] and | choose witnesses with binaries. An
   eventually witness is a window of length ``dt`` inside every [t+a, t+b] of its chunk of I, so
   it contains a sample of *any* sampling with period <= dt, whatever its phase. When [a,b] is
   shorter than dt, the witness is a sample time k*dt (valid for samplings whose grid contains
   k*dt: period dt/n, phase 0).
3. The top-level conjuncts are the groups the infeasibility diagnosis names.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from stt_rl.stl import formula as fm

from .basis import Basis, _cell_edges
from .errors import TubeSizeError
from .settings import MAX_BINARIES, MAX_ROWS

__all__ = ["Lit", "Geom", "Con", "Compiler", "groups"]

_TOL = 1e-9


@dataclass
class Lit:
    """``alpha . P(t) + beta >= m`` implies the literal ``label`` has robustness >= m on Gamma(t)."""

    alpha: np.ndarray   # over the tube functions
    beta: float
    label: str


class Geom:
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

    def linear(self, terms, b, label) -> Lit:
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
        return Lit(alpha, -float(b), label)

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
                lits.append(Lit(alpha, R + float(u @ c0) / kap, label))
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
                    lits.append(Lit(alpha / kap, beta / kap, label))
        return ("and", lits)


def _unit_dirs(k):
    if k == 1:
        return [np.array([1.0]), np.array([-1.0])]
    if k == 2:
        th = np.arange(16) * (2 * np.pi / 16)
        return list(np.stack([np.cos(th), np.sin(th)], 1))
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


@dataclass
class Con:
    """The literal ``lit`` on every time of [s, e], when binary ``act`` is 1 (always when None);
    ``group`` is the top-level conjunct it comes from."""

    lit: Lit
    s: float
    e: float
    act: int | None
    group: int


class Compiler:
    """Compiles a formula (``node``) into literal windows ``cons`` and binaries: each entry
    (zs, act) of ``sums`` means "sum of zs >= act" (>= 1 when act is None); ``zero`` lists the
    binaries fixed to 0, with the reason in ``zero_why``."""

    def __init__(self, geom: Geom, basis: Basis, cell: float, dt: float, max_w: int, until: str,
                 or_cell: float, room: float = 0.0):
        self.geom, self.basis, self.cell, self.dt = geom, basis, cell, dt
        self.room = float(room)
        self.or_cell = or_cell
        self.max_w, self.until = max_w, until
        self.T = basis.horizon
        self.cons: list[Con] = []
        self.nbin = 0
        self.rows = 0
        self.sums: list[tuple[list[int], int | None]] = []
        self.sum_groups: list[int] = []
        self.zero: list[int] = []
        self.zero_why: dict[int, str] = {}
        self.false_groups: list[int] = []
        self._lits: dict = {}

    def reserve(self, k: int, g: int) -> None:
        """Refuse k more binaries over ``MAX_BINARIES`` before compiling what needs them."""
        if self.nbin + k > MAX_BINARIES:
            raise TubeSizeError(
                f"the formula needs more than {MAX_BINARIES} binaries (witness windows and "
                f"disjunct choices; conjunct {g + 1} is where it went over); use a larger dt, "
                f"or_cell or a smaller max_witnesses, or a simpler formula")

    def bins(self, k: int, act: int | None, g: int) -> list[int]:
        self.reserve(k, g)
        z = list(range(self.nbin, self.nbin + k))
        self.nbin += k
        self.sums.append((z, act))
        self.sum_groups.append(g)
        return z

    def _add(self, con: Con) -> None:
        self.rows += self.basis.hull_row_count(con.s, con.e, self.cell)
        if self.rows > MAX_ROWS:
            raise TubeSizeError(
                f"the MILP would have more than {MAX_ROWS} rows of hull constraints (conjunct "
                f"{con.group + 1} is where it went over); use fewer segments or a larger cell")
        self.cons.append(con)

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
        if isinstance(f, Lit):
            self._add(Con(f, s, e, act, g))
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
                self.zero_why[act] = "false"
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
            for cs, ce, wins in self._witness_plan(s, e, f.a, f.b, f, g):
                for z, (w0, w1) in zip(self.bins(len(wins), act, g), wins):
                    self.node(f.arg, w0, w1, z, g)
        elif isinstance(f, fm.Until):
            for cs, ce, wins in self._witness_plan(s, e, f.a, f.b, f, g):
                lo = cs + f.a if self.until == "paper" else cs
                for z, (w0, w1) in zip(self.bins(len(wins), act, g), wins):
                    self.node(f.rhs, w0, w1, z, g)
                    self.node(f.lhs, lo, w1, z, g)
        elif isinstance(f, fm.Release):
            # for all t1: rhs(t1) or lhs at some t2 <= t1 (sound for both until conventions)
            for cs, ce, wins in self._witness_plan(s, e, f.a, f.b, f, g):
                zs = self.bins(len(wins) + 1, act, g)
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
        self.reserve((len(edges) - 1) * len(children), g)
        for a, c in zip(edges[:-1], edges[1:]):
            for z, ch in zip(self.bins(len(children), act, g), children):
                self.node(ch, a, c, z, g)

    def _samples_in(self, lo, hi):
        dt = self.dt
        k0, k1 = math.ceil(lo / dt - _TOL), math.floor(hi / dt + _TOL)
        return [k * dt for k in range(k0, k1 + 1)]

    def _witness_plan(self, s, e, a, b, f, g):
        """Chunks [cs, ce] of [s, e] with candidate witness windows inside every [t+a, t+b]: each
        chunk at most (b - a)(1 - room) long, and b - a - dt, leaving its witnesses a range."""
        w = self.dt
        longest = min((b - a) - w, (b - a) * (1.0 - self.room))
        if longest >= (e - s) - 1e-12:
            chunks = [(s, e)]
        elif b - a > w:
            L = longest
            n = max(1, math.ceil((e - s) / L - 1e-9))
            ed = np.linspace(s, e, n + 1)
            chunks = list(zip(ed[:-1], ed[1:]))
        else:  # window shorter than dt: sample-time witnesses from sample-time chunks
            pts = [s] if e - s <= 1e-12 else self._samples_in(s, e)
            chunks = [(p, p) for p in pts]
        self.reserve(len(chunks), g)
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


def groups(f) -> list:
    """The top-level conjuncts of ``f``: what the infeasibility diagnosis names."""
    if isinstance(f, fm.And):
        return list(f.args)
    return [f]


def gamma0(geom: Geom, init) -> np.ndarray:
    """The tube functions at t = 0 of the smallest Gamma(0) that holds the initial box."""
    lo = np.array([init[v][0] for v in geom.tvars])
    hi = np.array([init[v][1] for v in geom.tvars])
    if geom.shape == "rect":
        return np.concatenate([lo, hi])
    return np.concatenate([0.5 * (lo + hi), [0.5 * np.linalg.norm(hi - lo)]])


def initial_conflict(comp: Compiler, geom: Geom, init) -> tuple[Con, float] | None:
    """A literal required at t = 0 unconditionally that fails somewhere on the initial set
    (Gamma(0) holds it, so no tube can satisfy it), with its worst case there; or None."""
    P0 = gamma0(geom, init)
    for con in comp.cons:
        if con.act is None and con.s <= 1e-12:
            g = float(con.lit.alpha @ P0 + con.lit.beta)
            if g <= 0:
                return con, g
    return None


def prune_initial(comp: Compiler, geom: Geom, init) -> None:
    """Gamma(0) contains the initial set, so a conditional literal at t = 0 that fails on the
    initial set can never be chosen: fix its binary to 0 (implied, so sound; it removes branches
    such as the !S side of S -> ... when the tube starts on S)."""
    P0 = gamma0(geom, init)
    for con in comp.cons:
        if con.act is not None and con.s <= 1e-12 and float(con.lit.alpha @ P0 + con.lit.beta) <= 1e-6:
            comp.zero.append(con.act)
            comp.zero_why.setdefault(con.act, f"{con.lit.label} at t = 0")
