"""A tube around a planned reference, as wide as the spec allows, certified by ``tubes.verify``.

    tube = tube_around(ref, spec, system, shape="rect", variables=("x", "theta"))

1. **The drift envelope.** From the corners of the initial set and random states in it, the
   system follows the reference with the TVLQR it carries (saturated at the full input set);
   e(t) is the largest distance of these closed-loop runs from the tube's centre (per variable
   for a box, Euclidean for a ball). It starts at the initial set's half-width, so Gamma(0)
   holds the whole initial set, and shrinks as the runs converge onto the reference.
2. **The room.** Gamma(t) = centre(t) +- (e(t) + beta), with the centre a least-squares
   B-spline fit of the reference and beta, one number in the spec's robustness units, the
   largest (bisection) for which ``tubes.verify`` still certifies ``margin_share`` of the
   reference's robustness. For a box, beta is added to every variable: a literal a.x >= b
   loses at most ||a||_1 beta of robustness over the box, so the widths are fair to the spec.
3. **Soundness** comes from ``tubes.verify`` alone (exact worst cases over Gamma(t), the monitor
   at dt and on a finer grid), as for the MILP's tubes: the tube's ``margin`` is its verdict.
"""
from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np
from scipy import sparse
from scipy.sparse import linalg as splinalg

from stt_rl.tubes.basis import Basis
from stt_rl.tubes.tube import Tube
from stt_rl.tubes.verify import verify
from stt_rl.xla import compile_options

from .lqr import closed_loop

__all__ = ["drift_envelope", "tube_around"]


def _initial_states(system, count: int, seed: int) -> np.ndarray:
    """The initial box's corners (up to 64 of them) and ``count`` uniform draws in it."""
    lo, hi = system.init_lo, system.init_hi
    free = [i for i in range(system.n) if hi[i] > lo[i]]
    corners = []
    for bits in itertools.islice(itertools.product((0, 1), repeat=len(free)), 64):
        x = system.x0.copy()
        for i, b in zip(free, bits):
            x[i] = hi[i] if b else lo[i]
        corners.append(x)
    rnd = np.random.default_rng(seed).uniform(lo, hi, (count, system.n))
    return np.concatenate([np.asarray(corners, np.float32).reshape(-1, system.n), rnd], 0)


def drift_envelope(ref, system, idx, shape: str, centre, *, count: int = 32, seed: int = 0):
    """e [T+1, d] (rect) or [T+1] (ball): how far closed-loop runs from the initial set stray
    from ``centre`` [T+1, d] (the tube's centre at the samples) in the tube variables ``idx``,
    the reference itself included."""
    return _stray(_runs(ref, system, idx, count, seed), shape, centre)


def _stray(z, shape: str, centre) -> np.ndarray:
    """``drift_envelope`` of the runs z [R, T+1, d] (``_runs``) about ``centre``."""
    dev = np.abs(z - centre[None])
    if shape == "ball":
        return np.max(np.linalg.norm(dev, axis=-1), 0)
    return np.max(dev, 0)


def _runs(ref, system, idx, count: int, seed: int) -> np.ndarray:
    """[R, T+1, d]: the closed-loop runs from the initial set (``_initial_states``) and the
    reference, in the variables ``idx`` (a run that diverged: inf)."""
    X = jnp.asarray(ref.states, jnp.float32)
    U = jnp.asarray(ref.inputs, jnp.float32)
    K = jnp.asarray(ref.gains, jnp.float32)
    x0s = jnp.asarray(_initial_states(system, count, seed))
    xs, _ = jax.jit(jax.vmap(lambda x0: closed_loop(system, X, U, K, x0, 1.0)),
                    compiler_options=compile_options("plan", "cpu"))(x0s)
    z = np.concatenate([np.asarray(xs)[..., idx], ref.states[None, :, idx]], 0)
    return np.where(np.isfinite(z), z, np.inf)


class _LeastSquares:
    """Least-squares fits on ``basis`` at the fixed times ``t`` (each time's squared error times
    its ``weights``, default 1): ``fit(values [len(t), d])`` -> coefficients [n_coef, d], the
    same solution as numpy's lstsq (the minimum-norm one where the times are fewer than the
    coefficients). A B-spline's design rows have degree + 1 nonzeros,
    so the normal equations are banded: factorized once (sparse LU), each fit is a pair of
    triangular solves instead of a dense SVD (1.9 s a fit at 600 spans)."""

    def __init__(self, basis: Basis, t: np.ndarray, weights: np.ndarray | None = None):
        self.root = None if weights is None else np.sqrt(np.asarray(weights, np.float64))
        design = basis.design(t)
        self.design = sparse.csr_matrix(design if self.root is None else design * self.root[:, None])
        self.under = self.design.shape[0] < self.design.shape[1]
        M = self.design @ self.design.T if self.under else self.design.T @ self.design
        try:
            self.lu = splinalg.splu(sparse.csc_matrix(M))
        except RuntimeError:  # singular normal equations (too few distinct times): the SVD
            self.lu = None

    def fit(self, values: np.ndarray) -> np.ndarray:
        values = np.asarray(values, np.float64)
        if self.root is not None:  # weighted rows: sqrt(w) times both sides
            values = values * self.root.reshape(-1, *([1] * (values.ndim - 1)))
        if self.lu is not None:
            if self.under:
                c = self.design.T @ self.lu.solve(values)
            else:
                c = self.lu.solve(np.asarray(self.design.T @ values))
            c = np.asarray(c).reshape(self.design.shape[1], *values.shape[1:])
            if np.all(np.isfinite(c)):
                return c
        return np.linalg.lstsq(self.design.toarray(), values, rcond=None)[0]


SHARP_MIDPOINTS = 1e-3
"""Weight of the midpoints against the samples in ``tube_around``'s second centre fit: the
samples' fit nearly exact, the midpoints settling the spline's freedom between them."""

START_COEFS = 16
"""The width spline's first coefficients (about 13 knot spans from t = 0), where the funnel drops
from the initial set's half-width, are fitted tightest by a small LP (``_Above``), where the fit is
more than ``START_SLACK`` of the target's size above it there."""
START_SLACK = 0.05


class _Above:
    """Coefficients of a spline that lies on or above a target [len(t), d] (linearly
    interpolated between the times t) on a grid 10x finer than t: a least-squares fit, each
    coefficient lifted by the largest shortfall within its basis function's support (a
    B-spline's basis is non-negative and sums to 1, so lifting every coefficient active at a
    point by at least the shortfall there lifts the curve there by at least as much). Local: a
    target that jumps (the funnel from a wide initial set at t = 0) lifts the curve near the
    jump only, where one lift of every coefficient by the worst shortfall widened the whole tube
    (the held-out cp_wide_start_upright: no certified tube).

    No coefficient exceeds the target's maximum over its basis function's support, so the curve
    never rises above the target's local maximum (a B-spline lies in the convex hull of its
    active coefficients): lifted, the least-squares fit of the funnel's drop overshot the initial
    set's half-width by 30% at t = 0, and a tube that wide there left the spec (an initial set
    0.5 m from a wall: G in(W) violated at t = 0; no certified tube). Where capping leaves a
    shortfall, the coefficients there are lifted again under the cap, and those still short
    are set to it (every active coefficient at its cap is at least the target at that point).
    The fits and the fine grid's rows are made once."""

    def __init__(self, basis: Basis, t: np.ndarray):
        self.t, self.ls = t, _LeastSquares(basis, t)
        self.tf = np.linspace(t[0], t[-1], 10 * (len(t) - 1) + 1)
        self.fine = sparse.csr_matrix(basis.design(self.tf))
        support = sparse.csr_matrix(self.fine.T > 0)  # [coefficients, fine points]
        self.rows, self.starts = support.indices, support.indptr[:-1]
        self.empty = np.diff(support.indptr) == 0
        self._start = None  # the start's LP rows, made at the first call

    def _support_max(self, values: np.ndarray) -> np.ndarray:
        """[coefficients, d]: the max of ``values`` [fine points, d] over each basis function's
        support (0 where it has no fine point)."""
        out = np.maximum.reduceat(values[self.rows], np.minimum(self.starts, len(self.rows) - 1), axis=0)
        out[self.empty] = 0.0
        return out

    def __call__(self, target: np.ndarray) -> np.ndarray:
        c = self.ls.fit(target)
        want = np.stack([np.interp(self.tf, self.t, target[:, j]) for j in range(target.shape[1])], -1)
        cap = self._support_max(want)
        c = np.minimum(c + self._support_max(np.maximum(want - self.fine @ c, 0.0)), cap)
        for _ in range(3):
            short = np.maximum(want - self.fine @ c, 0.0)  # [fine points, d]
            if not np.any(short > 0):
                break
            c = np.minimum(c + self._support_max(short), cap)
        short = self._support_max(np.maximum(want - self.fine @ c, 0.0)) > 0
        c = np.where(short, cap, c)
        return self._tightest_start(c, want, cap) + 1e-6

    def _tightest_start(self, c: np.ndarray, want: np.ndarray, cap: np.ndarray) -> np.ndarray:
        """``c`` with its first ``START_COEFS`` coefficients made the tightest that keep the curve
        on or above the target (a small LP per column: the least area, each coefficient within
        [0, cap], the later ones fixed). The funnel's drop from the initial set's half-width at
        t = 0 is steeper than a cubic of one-sample spans follows, and the lifted fit stays wide
        for several spans after it (a ball over (x, y, theta) from a 1.1-wide initial set: 1.06
        at 0.1 s where the envelope is 0.42, a heading bound violated there). ``c`` is feasible,
        so the LP is; where it fails, ``c`` is kept."""
        from scipy.optimize import linprog  # noqa: PLC0415 -- loaded by the MILP already

        if self._start is None:
            k = min(START_COEFS, c.shape[0])
            rows = np.unique(self.fine[:, :k].nonzero()[0])
            A = self.fine[rows]
            self._start = (k, rows, A[:, :k], A[:, k:], np.asarray(A[:, :k].sum(axis=0)).ravel())
        k, rows, A_loc, A_fix, area = self._start
        if rows.size == 0:
            return c
        # Already tight (a target with no steep drop there): nothing to gain.
        above = A_loc @ c[:k] + A_fix @ c[k:] - want[rows]
        if not np.any(above > START_SLACK * np.max(np.abs(want[rows]), axis=0, initial=0.0) + 1e-9):
            return c
        out = c.copy()
        for j in range(c.shape[1]):
            rhs = want[rows, j] - A_fix @ c[k:, j]
            res = linprog(area, A_ub=-A_loc, b_ub=-rhs, bounds=list(zip(np.zeros(k), cap[:k, j])), method="highs")
            if res.status == 0 and np.all(A_loc @ res.x >= rhs - 1e-9):
                out[:k, j] = res.x
        return out


def tube_around(ref, spec, system, *, shape: str, variables, until: str = "paper",
                margin_share: float = 0.3, span: float | None = None, max_room: float | None = None,
                funnel_time: float | None = None, seed: int = 0) -> Tube:
    """The widest certified tube around ``ref`` (a ``plan.Reference``) for ``spec``, of
    ``shape`` "rect" or "ball" over ``variables``. ``margin_share``: the share of the
    reference's robustness the tube must keep (its certified margin is at least that);
    ``span``: the B-spline's knot span in seconds (default: one sample, dt);
    0.5 s); ``max_room``: a cap on beta (default: the reference's robustness);
    ``funnel_time``: the time constant t_c of the funnel that caps the drift envelope (default
    5% of the horizon, at least 5 steps, halved down to one step while the envelope alone keeps
    less than the target margin). Raises ValueError
    when no certified tube exists around it (``ref.robustness <= 0``, or the envelope alone
    violates the spec)."""
    rho = float(ref.robustness)
    if not rho > 0:
        raise ValueError(f"the reference does not satisfy the spec (robustness {rho:.4g})")
    names = tuple(system.state_names)
    idx = np.asarray([names.index(v) for v in variables])
    t = np.asarray(ref.t, np.float64)
    T = len(t) - 1
    horizon = float(t[-1])
    dt = float(system.dt)
    span = span or dt
    basis = Basis("bspline", 3, max(1, int(np.ceil(horizon / span - 1e-9))), horizon)
    # The fit sees every sample and the midpoints (linearly interpolated) to stay close between.
    tf = np.sort(np.concatenate([t, 0.5 * (t[1:] + t[:-1])]))
    xr = ref.states[:, idx]
    xf = np.stack([np.interp(tf, t, xr[:, j]) for j in range(len(idx))], -1)
    above = _Above(basis, t)
    half0 = 0.5 * (system.init_hi - system.init_lo)[idx]
    half0 = np.asarray(np.linalg.norm(half0)) if shape == "ball" else half0
    meta = {
        "spec": {"text": getattr(spec, "text", "") or str(spec.formula), "formula": str(spec.formula),
                 "variables": list(spec.variables), "horizon": float(spec.horizon)},
        "dt": dt, "until": until,
    }
    target = margin_share * rho
    runs = _runs(ref, system, idx, 32, seed)  # drift_envelope's, for either centre

    def widest(c_coef):
        """(the widest certified (tube, margin) about the centre spline c_coef or None, the
        margin of its envelope alone)."""
        c_t = basis.design(t) @ c_coef
        # The reference's own distance from the fitted centre, and how far closed-loop runs from
        # the initial set stray, capped by a funnel h0 exp(-t / t_c) from the initial set's
        # half-width h0: a run the TVLQR cannot hold (a swing-up from a corner) must not blow the
        # tube up, and the tube must still hold the whole initial set at t = 0.
        fit_err = np.abs(xr - c_t)
        fit_err = np.linalg.norm(fit_err, axis=-1) if shape == "ball" else fit_err
        drift = _stray(runs, shape, c_t)

        def envelope(t_c: float) -> np.ndarray:
            cap = half0 * np.exp(-t / t_c)[:, None] if shape == "rect" else half0 * np.exp(-t / t_c)
            e = np.maximum(fit_err, np.minimum(drift, np.maximum(cap, fit_err)))
            e[0] = np.maximum(e[0], half0)
            return e

        def make(env, beta: float) -> Tube:
            w = env + beta
            w_coef = above(w if w.ndim > 1 else w[:, None])
            coefs = (c_coef - w_coef, c_coef + w_coef) if shape == "rect" else (c_coef, w_coef[:, 0])
            return Tube.from_numpy(shape, tuple(variables), basis, coefs, float("nan"), meta)

        hi = float(max_room if max_room is not None else rho)
        # A funnel that the spec cannot afford (an obstacle or a narrow passage near the initial
        # set) is tightened: the faster the funnel, the sooner the policy must converge onto the
        # reference, down to a time constant of one step.
        t_c = funnel_time if funnel_time is not None else max(5 * dt, 0.05 * horizon)
        while True:
            env = envelope(t_c)
            tube = make(env, 0.0)
            m0 = float(verify(tube, spec, dt=dt, until=until))
            if m0 >= target or t_c <= dt or funnel_time is not None:
                break
            t_c = max(dt, 0.5 * t_c)
        if not m0 >= target:
            return ((tube, m0) if m0 > 0 else None), m0
        best, lo = (tube, m0), 0.0
        for _ in range(10):
            mid = 0.5 * (lo + hi)
            tb = make(env, mid)
            m = float(verify(tb, spec, dt=dt, until=until))
            if m >= target:
                best, lo = (tb, m), mid
            else:
                hi = mid
        return best, m0

    best, m0 = widest(_LeastSquares(basis, tf).fit(xf))
    if m0 < target:
        # The fit's error where the reference turns sharply (a bang-bang reversal at a window's
        # threshold) costs the box twice its size: a centre through the samples themselves
        # (the midpoints weighted SHARP_MIDPOINTS) where the fit's envelope misses the target.
        weights = np.where(np.isin(tf, t), 1.0, SHARP_MIDPOINTS)
        sharp, m1 = widest(_LeastSquares(basis, tf, weights).fit(xf))
        if m1 > m0:
            best, m0 = sharp, m1
    if best is None:
        raise ValueError(
            f"no certified tube around the reference: its drift envelope alone leaves margin "
            f"{m0:.4g} (the reference's robustness is {rho:.4g})")
    tube, margin = best
    return tube.with_margin(margin, dict(tube.meta))
