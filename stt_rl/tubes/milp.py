"""The tube MILP: the compiled constraints on the basis coefficients, solved by HiGHS
(scipy.optimize.milp), and the diagnosis of an infeasible one.

- "g >= m for all t in [s, e]" is imposed on the Bernstein coefficients of g restricted to the
  cells of [s, e] (basis.hull_band): by the convex-hull property a sufficient condition in
  continuous time. A conditional one is relaxed by big-M, with M from the coefficient bounds.
- The initial set lies in Gamma(0) (the first coefficient of a clamped basis is the value at 0);
  widths (rect) / the radius (ball) are >= eta at every control point, hence everywhere.
- The solver maximises the margin m; then, with the binaries fixed, an LP trades at most
  1 - keep_margin of it for smoothness (L1 of second differences, scaled by the ranges) and the
  pull of the widths towards target_width.

The diagnosis of an infeasible MILP, in order: choices that no option can satisfy (every
disjunct or witness of a conjunct needs ``false``, or a literal at t = 0 the initial set
violates: found by propagating the fixed binaries, no solve); then an elastic re-solve with one
slack per top-level conjunct, which names the conjuncts that must give way and their windows.

scipy.optimize is imported where a solve starts: its import costs ~1 s of every start-up, and a
run on a saved tube (tube.path) never solves.
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from stt_rl.stl import formula as fm

from .basis import Basis
from .constraints import Compiler, Geom, gamma0
from .errors import TubeInfeasibleError, TubeSettingsError, TubeTimeoutError
from .settings import SynthesisSettings
from .thin import thin_literals

__all__ = ["Model", "Diagnosis", "diagnose", "unsatisfiable_choices", "infeasible_error",
           "timeout_error", "initial_error", "false_error", "choice_error"]

TIME_LIMIT = 1   # scipy.optimize.milp status: iteration or time limit reached
INFEASIBLE = 2


class Model:
    """Variables: [P (n_coef * nf, column-major by function), m, z (binaries), aux...]."""

    def __init__(self, comp: Compiler, geom: Geom, basis: Basis, st: SynthesisSettings, init):
        self.comp, self.geom, self.basis, self.st = comp, geom, basis, st
        n, nf, d = basis.n_coef, geom.nf, geom.d
        tv = geom.tvars
        self.n, self.nf = n, nf
        ranges = st.bounds
        eta = np.asarray(st.eta, dtype=float) if geom.shape == "rect" else np.full(d, float(st.eta))
        tw = (np.asarray(st.target_width, dtype=float) if geom.shape == "rect"
              else np.full(d, float(st.target_width)))
        rlo = np.array([ranges[v][0] for v in tv])
        rhi = np.array([ranges[v][1] for v in tv])
        ext = rhi - rlo
        _check_eta(geom, tv, eta, ext)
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
                raise TubeSettingsError(
                    "bounds", f"the initial set {init} does not fit the range of {v}: "
                              f"{ranges.get(v, '(half the widest range)')}; widen bounds")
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
        self.nvar = self.ib + nb
        # smoothness: s >= +-(D2 P_j) / scale_j
        A_parts, lbs, ubs = [], [], []
        self._row = 0

        def add(r, c, v, lo_, hi_):
            A_parts.append((np.asarray(r) + self._row, np.asarray(c), np.asarray(v)))
            lbs.append(lo_), ubs.append(hi_)
            self._row += len(lo_)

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
        # the formula's constraints, on the bands of the hull rows (each row acts on p+1
        # consecutive coefficients, so the matrix stays linear in the number of spans)
        self.con_rows = []
        for con in comp.cons:
            rows, first = basis.hull_band(con.s, con.e, comp.cell)
            lit = con.lit
            nz = np.nonzero(lit.alpha)[0]
            rr, q = rows.shape
            idx = first[:, None] + np.arange(q)
            # big-M per row from the coefficient bounds (hull rows are convex combinations)
            gmin = np.full(rr, lit.beta)
            # small bases: the dense product, whose rounding (and so HiGHS's path to its optimum
            # among near-ties) is the one the committed tubes were made with
            H = basis.hull_rows(con.s, con.e, comp.cell) if basis.dense else None
            for j in nz:
                a = lit.alpha[j]
                bound = self.clb[j] if a > 0 else self.cub[j]
                gmin += a * (H @ bound if H is not None else np.einsum("rq,rq->r", rows, bound[idx]))
            M = np.maximum(self.m_hi - gmin, 0.0) + 1e-3 * self.m_hi
            ri = np.broadcast_to(np.arange(rr)[None, :, None], (len(nz), rr, q)).ravel()
            ci = (nz[:, None, None] * n + idx[None]).ravel()
            vi = (lit.alpha[nz][:, None, None] * rows[None]).ravel()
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
            sup0, sup1 = kn[:n], kn[p + 1: p + 1 + n]
        else:
            sup0, sup1 = np.zeros(n), np.full(n, basis.horizon)
        for con in comp.cons:
            if con.act is not None or con.e - con.s <= 1e-12:
                continue
            # both support ends are sorted: the coefficients inside [s, e] are one range
            i0 = int(np.searchsorted(sup0, con.s - 1e-9, side="left"))
            i1 = int(np.searchsorted(sup1, con.e + 1e-9, side="right"))
            if i1 <= i0:
                continue
            a = con.lit.alpha
            nz = np.nonzero(a)[0]
            top = np.where(a > 0, a * fhi, a * flo)  # max of each term
            for j in nz:
                rest = float(np.sum(top[nz]) - top[j])
                bound = (1e-6 - con.lit.beta - rest) / a[j]
                idx = slice(j * n + i0, j * n + i1)
                if a[j] > 0:
                    lb[idx] = np.maximum(lb[idx], bound)
                else:
                    ub[idx] = np.minimum(ub[idx], bound)
        return lb, np.maximum(ub, lb)

    @property
    def rows(self) -> int:
        return int(self.A.shape[0])

    def solve(self, time_limit):
        """Two phases: (1) the MILP for the margin alone (a max-min problem, which HiGHS solves
        fast), (2) with the binaries fixed, the LP for the full objective (margin, smoothness,
        width) keeping at least ``keep_margin`` of the phase-1 margin."""
        from scipy.optimize import Bounds, LinearConstraint, milp  # noqa: PLC0415 (module doc)
        t0 = time.perf_counter()
        cons = [LinearConstraint(self.A, self.A_lb, self.A_ub)] if self.A.shape[0] else []
        opts = {"time_limit": float(time_limit), "mip_rel_gap": self.st.mip_gap,
                "disp": bool(os.environ.get("STT_RL_MILP_LOG")), "presolve": True}
        if self.st.node_limit:
            opts["node_limit"] = int(self.st.node_limit)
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
        """The tube's coefficient arrays in a solution x: (lower, upper) or (center, radius)."""
        P = x[: self.nP].reshape(self.nf, self.n).T  # (n, nf)
        d = self.geom.d
        if self.geom.shape == "rect":
            return P[:, :d], P[:, d:]
        return P[:, :d], P[:, d]


def _check_eta(geom, tv, eta, ext):
    if geom.shape == "rect":
        for v, e, x in zip(tv, eta, ext):
            if e > x:
                raise TubeSettingsError("eta", f"the minimum width {e:g} of {v} is wider than its "
                                               f"range ({x:g}); lower eta or widen bounds")
    elif eta[0] > 0.5 * float(np.max(ext)):
        raise TubeSettingsError("eta", f"the minimum radius {eta[0]:g} is over half the widest range "
                                       f"({float(np.max(ext)):g}); lower eta or widen bounds")


# --------------------------------------------------------------------------- diagnosis

@dataclass
class Diagnosis:
    """The elastic re-solve: ``status`` (scipy.optimize.milp's), and per conjunct that must give
    way (group, slack, window start, window end, literal labels)."""

    status: int
    groups: list

    @property
    def timed_out(self) -> bool:
        return self.status == TIME_LIMIT


def diagnose(model: Model, time_limit: float, forbid=()) -> Diagnosis:
    """Elastic re-solve: one slack per top-level conjunct; the ones that must give way
    (``forbid``: conjuncts that get no slack, to find the other side of a conflict)."""
    comp = model.comp
    ng = max([c.group for c in comp.cons], default=-1) + 1
    if ng == 0:
        return Diagnosis(0, [])
    A = model.A.tolil(copy=True)
    A.resize((A.shape[0], model.nvar + ng))
    for (r0, rr, M), con in zip(model.con_rows, comp.cons):
        for r in range(r0, r0 + rr):
            A[r, model.nvar + con.group] = 1.0
    lb = np.concatenate([model.lb, np.zeros(ng)])
    ub = np.concatenate([model.ub, np.full(ng, 10 * model.m_hi + 10)])
    for gi in forbid:
        ub[model.nvar + gi] = 0.0
    ub[model.im] = lb[model.im]  # margin fixed at its floor
    c = np.concatenate([np.zeros(model.nvar), np.ones(ng)])
    integ = np.concatenate([model.integrality, np.zeros(ng)])
    Acsr = A.tocsr()
    from scipy.optimize import Bounds, LinearConstraint, milp  # noqa: PLC0415 (module doc)
    res = milp(c, integrality=integ, bounds=Bounds(lb, ub),
               constraints=[LinearConstraint(Acsr, model.A_lb, model.A_ub)],
               options={"time_limit": float(time_limit), "disp": False, "mip_rel_gap": 1e-2})
    if res.x is None:
        return Diagnosis(int(res.status), [])
    slack = res.x[model.nvar:]
    out = []
    for gi in np.nonzero(slack > 1e-6)[0]:
        # the time window of this group's constraints that are violated without the slack
        x = res.x.copy()
        x[model.nvar + gi] = 0.0
        viol = (Acsr @ x) < model.A_lb - 1e-7
        ts = [(con.s, con.e, con.lit.label) for (r0, rr, M), con in zip(model.con_rows, comp.cons)
              if con.group == gi and viol[r0:r0 + rr].any()]
        if ts:
            s0, e0 = min(t[0] for t in ts), max(t[1] for t in ts)
            labs = sorted({t[2] for t in ts})
        else:
            s0 = e0 = float("nan")
            labs = []
        out.append((int(gi), float(slack[gi]), s0, e0, labs))
    return Diagnosis(int(res.status), out)


def unsatisfiable_choices(comp: Compiler) -> list[tuple[int, list[str]]]:
    """Conjuncts none of whose options can be chosen: propagate the binaries fixed to 0 (a
    choice whose every option is 0 is 0 itself) up to the top-level choices. Returns
    (group, reasons: why its options are 0) per such conjunct; sound, no solve."""
    zero = set(comp.zero)
    changed = True
    while changed:
        changed = False
        for zs, act in comp.sums:
            if act is not None and act not in zero and all(z in zero for z in zs):
                zero.add(act)
                changed = True
    group_of = {z: g for (zs, _), g in zip(comp.sums, comp.sum_groups) for z in zs}
    out = {}
    for (zs, act), g in zip(comp.sums, comp.sum_groups):
        if act is None and all(z in zero for z in zs) and g not in out:
            out[g] = sorted({why for z, why in comp.zero_why.items() if group_of.get(z) == g})
    return sorted(out.items())


def _context(st: SynthesisSettings) -> str:
    return (f"shape={st.shape}, basis={st.basis} degree {st.degree} x {st.segments}, eta={_fmt(st.eta)}, "
            f"dt={st.dt:g}")


def _fmt(x) -> str:
    if isinstance(x, (tuple, list)):
        return "[" + ", ".join(f"{v:.4g}" for v in x) + "]"
    return f"{x:.4g}"


def false_error(groups, false_groups, horizon) -> TubeInfeasibleError:
    """Conjuncts that compile to ``false`` outright."""
    names = "; ".join(str(groups[g]) for g in sorted(set(false_groups)))
    return TubeInfeasibleError(f"no tube can satisfy the spec: these conjuncts are false: {names}",
                               [(str(groups[g]), (0.0, horizon)) for g in sorted(set(false_groups))])


def initial_error(groups, con, worst, init, geom: Geom | None = None) -> TubeInfeasibleError:
    """A literal required at t = 0 that fails on the initial set (for a ball tube, ``geom``'s: on
    the smallest ball that holds the initial box, Gamma(0) of ``initial_conflict``, which the
    message names)."""
    if geom is not None and geom.shape == "ball":
        radius = float(gamma0(geom, init)[-1])
        where = (f"on the smallest ball that holds the initial set {init} (radius {radius:.4g} over "
                 f"({', '.join(geom.tvars)}), a ball tube's Gamma(0))")
        hint = (". The ball is wider than the box it holds, in every variable: a rect tube (tube.shape = "
                "\"rect\"), a ball over fewer variables (tube.variables) or a smaller initial set may fit")
    else:
        where, hint = f"on all of the initial set {init}", ""
    return TubeInfeasibleError(
        f"no tube can satisfy the spec: {con.lit.label} must hold at t = 0 {where} (conjunct "
        f"{groups[con.group]}), but its worst case there is {worst:.4g}{hint}",
        [(str(groups[con.group]), (0.0, 0.0))])


def choice_error(groups, unsat, init) -> TubeInfeasibleError:
    """Conjuncts with no option left (``unsatisfiable_choices``)."""
    parts = []
    for g, why in unsat:
        reasons = []
        at0 = [w for w in why if w.endswith("at t = 0")]
        if at0:
            reasons.append(f"{', '.join(at0[:4])}, which the initial set {init} violates")
        if "false" in why:
            reasons.append("`false`")
        need = " or ".join(reasons) if reasons else "options that are excluded"
        parts.append(f"  - {groups[g]}: every way to satisfy it needs {need}")
    return TubeInfeasibleError(
        "no tube satisfies the spec: these sub-formulas cannot hold:\n" + "\n".join(parts),
        [(str(groups[g]), (0.0, 0.0)) for g, _ in unsat])


def timeout_error(model: Model, time_limit: float) -> TubeTimeoutError:
    """The solver hit its time limit (or its node limit, where the settings give one) before it
    found a tube."""
    nodes = f" or node_limit={model.st.node_limit}" if model.st.node_limit else ""
    return TubeTimeoutError(
        f"the MILP solver reached time_limit={time_limit:g} s{nodes} without finding a tube "
        f"({model.nb} binaries, {model.rows} constraints). Raise it with "
        f"synthesize(..., time_limit=...) or `--time-limit` on the CLI, or make the problem "
        f"smaller (fewer segments, max_witnesses, a coarser cell)")


def infeasible_error(model: Model, groups, st: SynthesisSettings, init, time_limit) -> TubeInfeasibleError:
    """The MILP is infeasible: the elastic diagnosis names the conjuncts in conflict, or says
    why it could not."""
    diag = diagnose(model, time_limit)
    ctx = _context(st)
    if not diag.groups:
        if diag.timed_out:
            why = (f"the diagnosis (an elastic re-solve) reached the time limit of {time_limit:g} s "
                   "before it found which sub-formulas conflict")
        elif diag.status == INFEASIBLE:
            why = ("even with every conjunct relaxed there is no tube: the conflict is between the "
                   "minimum width eta, the initial set and the variable ranges (bounds); it "
                   "could not be narrowed to sub-formulas")
        else:
            why = "the diagnosis could not find which sub-formulas conflict"
        return TubeInfeasibleError(f"no tube satisfies the spec with these settings ({ctx}): {why}", [])
    # the other side of the conflict: forbid slack on the culprits, see who gives way instead
    known = {g[0] for g in diag.groups}
    ng = max([c.group for c in model.comp.cons], default=-1) + 1
    other = [] if len(known) == ng else diagnose(model, time_limit, forbid=sorted(known)).groups
    found = diag.groups + [g for g in other if g[0] not in known]
    parts, culprits = [], []
    for gi, slack, s0, e0, labs in found:
        win = f"[{s0:g}, {e0:g}] s" if math.isfinite(s0) else "its window"
        lit = f" (literals {', '.join(labs[:4])})" if labs else ""
        parts.append(f"  - {groups[gi]}: violated on {win} by up to {slack:.3g}{lit}")
        culprits.append((str(groups[gi]), (s0, e0)))
    others = " with the initial set and minimum width" if init else " with the minimum width"
    parts += [f"  note: {u} asks its left side until its negation: a tube has a width, so on its way "
              "from one to the other it straddles the boundary, where neither holds; give the right "
              "side a region apart from the left's, or write G over the left side and F over the right"
              for u in _complementary_untils([groups[g[0]] for g in found])]
    parts += thin_literals([groups[g[0]] for g in found], st)
    return TubeInfeasibleError(
        "no tube satisfies the spec (" + ctx + "). These sub-formulas cannot hold together" + others
        + ":\n" + "\n".join(parts), culprits)


def _complementary_untils(formulas) -> list:
    """The until (release) nodes of the NNF `formulas` whose right side is the negation of
    their left side (or of one conjunct of it), inner ones first, each once."""
    found: list = []
    for u in (g for f in formulas for g in fm.subformulas(f) if isinstance(g, (fm.Until, fm.Release))):
        left = u.lhs.args if isinstance(u.lhs, fm.And) else (u.lhs,)
        if any(fm.nnf(fm.Not(c)) == u.rhs for c in left) and u not in found:
            found.append(u)
    return found
