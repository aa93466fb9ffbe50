"""Bases on [0, horizon]: a global Bernstein polynomial (the paper's form) and a clamped uniform
B-spline (C^(degree-1) continuous; degree 3 gives C2, degree 2 gives C1).

Both are handled as *piecewise Bernstein* polynomials: for knot span k, a fixed matrix
``S[k]`` (shape ``(degree+1, n_coef)``) maps the basis coefficients to the Bernstein coefficients
of the polynomial on that span. Everything else follows from that one representation:

- evaluation (numpy or jax) is a span lookup plus a degree-p Bernstein vector: fixed size, jit-able;
- the Bernstein coefficients of the restriction to any sub-interval [u, v] of a span are
  ``D(u, v) @ S[k]`` (de Casteljau subdivision / blossoming, exact), so a lower bound that
  holds for all of them holds for the function on all of [u, v] (convex-hull property).

On span k only the coefficients k..k+degree act (the B-spline's local support), so ``S[k]`` is
also kept as its band: a ``(degree+1, degree+1)`` block and the index of its first coefficient.
Long horizons with thousands of spans use the bands (memory linear in the number of spans);
bases of up to ``DENSE_MAX_COEF`` coefficients evaluate through the dense rows, as they always
have, so the committed tubes' numbers stay bit for bit what they were.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

__all__ = ["Basis", "subdivision_matrix", "bernstein_matrix", "DENSE_MAX_COEF"]

KINDS = ("bernstein", "bspline")
# Above this many coefficients, evaluation and hull rows go through the bands, never through
# (..., n_coef) dense rows: those grow with the square of the number of spans.
DENSE_MAX_COEF = 256


def bernstein_matrix(s: np.ndarray, p: int) -> np.ndarray:
    """``B[..., i] = C(p, i) s^i (1-s)^(p-i)`` for s in [0, 1]."""
    s = np.asarray(s, dtype=np.float64)[..., None]
    i = np.arange(p + 1)
    binom = np.array([math.comb(p, k) for k in range(p + 1)], dtype=np.float64)
    return binom * s**i * (1.0 - s) ** (p - i)


@lru_cache(maxsize=65536)
def subdivision_matrix(p: int, u: float, v: float) -> np.ndarray:
    """Row i: Bernstein coefficient i of the restriction of a degree-p Bernstein polynomial on
    [0, 1] to [u, v], as a linear combination of the original coefficients (the blossom at
    (u^(p-i), v^i)). Each row is a convex combination when 0 <= u <= v <= 1."""
    out = np.empty((p + 1, p + 1))
    eye = np.eye(p + 1)
    for i in range(p + 1):
        b = eye
        for s in (v,) * i + (u,) * (p - i):
            b = (1.0 - s) * b[:-1] + s * b[1:]
        out[i] = b[0]
    out.setflags(write=False)
    return out


@dataclass(frozen=True)
class Basis:
    """A scalar function space on [0, horizon]; a tube has one coefficient column per function.

    kind: "bernstein" (one global polynomial, ``segments`` must be 1) or "bspline" (clamped,
    uniform knots, ``segments`` knot spans).
    """

    kind: str
    degree: int
    segments: int
    horizon: float

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"basis must be one of {KINDS}, got {self.kind!r}")
        if int(self.degree) != self.degree or self.degree < 1:
            raise ValueError(f"degree must be an integer >= 1, got {self.degree}")
        if int(self.segments) != self.segments or self.segments < 1:
            raise ValueError(f"segments must be an integer >= 1, got {self.segments}")
        if self.kind == "bernstein" and self.segments != 1:
            raise ValueError("a global Bernstein basis has exactly one segment")
        if not (math.isfinite(self.horizon) and self.horizon > 0):
            raise ValueError(f"horizon must be positive and finite, got {self.horizon}")
        object.__setattr__(self, "degree", int(self.degree))
        object.__setattr__(self, "segments", int(self.segments))
        object.__setattr__(self, "horizon", float(self.horizon))

    # ------------------------------------------------------------------ structure
    @property
    def n_coef(self) -> int:
        return self.degree + self.segments if self.kind == "bspline" else self.degree + 1

    @property
    def span(self) -> float:
        return self.horizon / self.segments

    @property
    def breakpoints(self) -> np.ndarray:
        return np.linspace(0.0, self.horizon, self.segments + 1)

    @property
    def knots(self) -> np.ndarray:
        """Full knot vector (B-spline) or [0]*(p+1) + [T]*(p+1) (Bernstein)."""
        p = self.degree
        return np.concatenate([np.zeros(p), self.breakpoints, np.full(p, self.horizon)])

    def to_dict(self) -> dict:
        return {"kind": self.kind, "degree": self.degree, "segments": self.segments,
                "horizon": self.horizon, "knots": self.knots.tolist()}

    @staticmethod
    def from_dict(d: dict) -> "Basis":
        return Basis(d["kind"], int(d["degree"]), int(d["segments"]), float(d["horizon"]))

    def span_matrices(self) -> np.ndarray:
        """``S[k]`` maps coefficients to the Bernstein coefficients on span k: (K, p+1, n)."""
        return _span_matrices(self)

    def span_bands(self) -> tuple[np.ndarray, np.ndarray]:
        """The nonzero band of every ``S[k]``: blocks (K, p+1, p+1) and, per span, the index of the
        first coefficient the block acts on (K,): ``S[k][:, first[k]:first[k]+p+1] = blocks[k]``."""
        return _span_bands(self)

    @property
    def dense(self) -> bool:
        """Whether evaluation goes through dense design rows (small bases) or the bands."""
        return self.n_coef <= DENSE_MAX_COEF

    # ------------------------------------------------------------------ numpy evaluation
    def _locate(self, t):
        t = np.clip(np.asarray(t, dtype=np.float64), 0.0, self.horizon)
        k = np.clip(np.floor(t / self.span).astype(np.int64), 0, self.segments - 1)
        s = np.clip(t / self.span - k, 0.0, 1.0)
        return k, s

    def design(self, t) -> np.ndarray:
        """Rows of values: ``design(t) @ coef`` is the function at t. Shape t.shape + (n,)."""
        if not self.dense:
            return self._scatter(*self._band_weights(t, False))
        k, s = self._locate(t)
        B = bernstein_matrix(s, self.degree)  # (..., p+1)
        return np.einsum("...p,...pn->...n", B, self.span_matrices()[k])

    def design_derivative(self, t) -> np.ndarray:
        """Rows of first derivatives, like ``design``."""
        if not self.dense:
            return self._scatter(*self._band_weights(t, True))
        k, s = self._locate(t)
        p = self.degree
        S = self.span_matrices()[k]  # (..., p+1, n)
        dS = p * (S[..., 1:, :] - S[..., :-1, :]) / self.span
        B = bernstein_matrix(s, p - 1)
        return np.einsum("...p,...pn->...n", B, dS)

    def values(self, t, coef: np.ndarray, derivative: bool = False) -> np.ndarray:
        """The function(s) with coefficients ``coef`` ((n,) or (n, d)) at times t (float64), or
        their derivatives: ``design(t) @ coef`` without the dense rows for large bases."""
        coef = np.asarray(coef, dtype=np.float64)
        if self.dense:
            W = self.design_derivative(t) if derivative else self.design(np.asarray(t, dtype=np.float64))
            return W @ coef
        W, idx = self._band_weights(t, derivative)
        return np.einsum("...q,...q->...", W, coef[idx]) if coef.ndim == 1 else \
            np.einsum("...q,...qd->...d", W, coef[idx])

    def _band_weights(self, t, derivative: bool):
        """Weights (..., p+1) on the coefficients idx (..., p+1) that act at t."""
        k, s = self._locate(t)
        p = self.degree
        blocks, first = self.span_bands()
        S = blocks[k]  # (..., p+1, p+1)
        if derivative:
            W = np.einsum("...p,...pq->...q", bernstein_matrix(s, p - 1),
                          p * (S[..., 1:, :] - S[..., :-1, :]) / self.span)
        else:
            W = np.einsum("...p,...pq->...q", bernstein_matrix(s, p), S)
        return W, first[k][..., None] + np.arange(p + 1)

    def _scatter(self, W, idx) -> np.ndarray:
        out = np.zeros(W.shape[:-1] + (self.n_coef,))
        np.put_along_axis(out, idx, W, axis=-1)
        return out

    def hull_rows(self, s: float, e: float, cell: float | None = None) -> np.ndarray:
        """Bernstein coefficients (rows, linear in the basis coefficients) of the restriction to
        [s, e], split at the knots and into cells of length <= ``cell``. min over rows of
        ``rows @ c`` <= min over t in [s, e] of the function (convex hull property)."""
        return _hull_rows(self, float(s), float(e), None if cell is None else float(cell))

    def hull_band(self, s: float, e: float, cell: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``hull_rows`` as bands: rows (R, p+1) and, per row, its first coefficient (R,): row r
        acts on coefficients first[r] .. first[r]+p. The same numbers as ``hull_rows``."""
        return _hull_band(self, float(s), float(e), None if cell is None else float(cell))

    def hull_row_count(self, s: float, e: float, cell: float | None = None) -> int:
        """How many rows ``hull_rows(s, e, cell)`` has, without building them."""
        T = self.horizon
        s, e = sorted((max(0.0, min(float(s), T)), max(0.0, min(float(e), T))))
        if e - s <= 1e-12 * max(1.0, T):
            return 1
        return (len(_cell_edges(self, s, e, cell)) - 1) * (self.degree + 1)


def _bspline_design(x, knots, p):
    # scipy.interpolate loads in ~0.2 s; only bases that are built need it, not every import
    from scipy.interpolate import BSpline

    return BSpline.design_matrix(x, knots, p)


@lru_cache(maxsize=64)
def _span_matrices(b: Basis) -> np.ndarray:
    p, K, n = b.degree, b.segments, b.n_coef
    if b.kind == "bernstein":
        S = np.eye(n)[None]
    elif not b.dense:
        blocks, first = _span_bands(b)
        S = np.zeros((K, p + 1, n))
        for k in range(K):
            S[k][:, first[k]:first[k] + p + 1] = blocks[k]
    else:
        knots = b.knots
        # collocation inside each span: exact up to rounding (the span is one polynomial)
        s_loc = (np.arange(p + 1) + 0.5) / (p + 1)
        Binv = np.linalg.inv(bernstein_matrix(s_loc, p))
        S = np.empty((K, p + 1, n))
        for k in range(K):
            x = b.breakpoints[k] + s_loc * b.span
            D = _bspline_design(x, knots, p).toarray()
            S[k] = Binv @ D
        S[np.abs(S) < 1e-14] = 0.0
    S.setflags(write=False)
    return S


@lru_cache(maxsize=64)
def _span_bands(b: Basis) -> tuple[np.ndarray, np.ndarray]:
    p, K = b.degree, b.segments
    first = np.arange(K) if b.kind == "bspline" else np.zeros(1, dtype=np.int64)
    if b.dense:  # sliced from the dense matrices: the very same numbers
        S = _span_matrices(b)
        blocks = np.stack([S[k][:, first[k]:first[k] + p + 1] for k in range(K)])
    else:
        s_loc = (np.arange(p + 1) + 0.5) / (p + 1)
        Binv = np.linalg.inv(bernstein_matrix(s_loc, p))
        blocks = np.empty((K, p + 1, p + 1))
        for k in range(K):
            x = b.breakpoints[k] + s_loc * b.span
            D = _bspline_design(x, b.knots, p)[:, k:k + p + 1].toarray()
            blocks[k] = Binv @ D
        blocks[np.abs(blocks) < 1e-14] = 0.0
    blocks.setflags(write=False)
    first.setflags(write=False)
    return blocks, first


def _cell_edges(b: Basis, s: float, e: float, cell: float | None) -> np.ndarray:
    bp = b.breakpoints
    inner = bp[(bp > s) & (bp < e)]
    edges = np.unique(np.concatenate([[s, e], inner]))
    if cell is not None and cell > 0:
        out = [edges[:1]]
        for a, c in zip(edges[:-1], edges[1:]):
            m = max(1, int(math.ceil((c - a) / cell - 1e-9)))
            out.append(np.linspace(a, c, m + 1)[1:])
        edges = np.concatenate(out)
    return edges


@lru_cache(maxsize=16384)
def _hull_rows(b: Basis, s: float, e: float, cell: float | None) -> np.ndarray:
    if not b.dense:
        rows = b._scatter(*_band_index(*_hull_band(b, s, e, cell), b.degree))
        rows.setflags(write=False)
        return rows
    T = b.horizon
    s, e = max(0.0, min(s, T)), max(0.0, min(e, T))
    if e < s:
        s, e = e, s
    if e - s <= 1e-12 * max(1.0, T):
        rows = b.design(np.array([s]))
        rows.setflags(write=False)
        return rows
    S = b.span_matrices()
    rows = np.concatenate([subdivision_matrix(b.degree, u, v) @ S[k] for k, u, v in _pieces(b, s, e, cell)],
                          axis=0)
    rows.setflags(write=False)
    return rows


def _band_index(rows, first, p):
    return rows, first[:, None] + np.arange(p + 1)


def _pieces(b: Basis, s: float, e: float, cell: float | None):
    """(span k, u, v) of every cell of [s, e] (split at the knots and into cells <= cell)."""
    edges = _cell_edges(b, s, e, cell)
    h = b.span
    for a, c in zip(edges[:-1], edges[1:]):
        k = min(b.segments - 1, max(0, int(math.floor(0.5 * (a + c) / h))))
        u = min(1.0, max(0.0, (a - k * h) / h))
        v = min(1.0, max(0.0, (c - k * h) / h))
        yield k, round(u, 15), round(v, 15)


@lru_cache(maxsize=16384)
def _hull_band(b: Basis, s: float, e: float, cell: float | None) -> tuple[np.ndarray, np.ndarray]:
    p = b.degree
    blocks, first = _span_bands(b)
    T = b.horizon
    s, e = max(0.0, min(s, T)), max(0.0, min(e, T))
    if e < s:
        s, e = e, s
    if b.dense:  # the band of the dense rows: the very same numbers
        H = _hull_rows(b, s, e, cell)
        if e - s <= 1e-12 * max(1.0, T):
            k = min(b.segments - 1, int(b._locate(np.array([s]))[0][0]))
            fr = np.full(1, first[k])
        else:
            fr = np.repeat([first[k] for k, _, _ in _pieces(b, s, e, cell)], p + 1)
        rows = np.take_along_axis(H, fr[:, None] + np.arange(p + 1), axis=1)
    elif e - s <= 1e-12 * max(1.0, T):
        W, idx = b._band_weights(np.array([s]), False)
        rows, fr = W, idx[:, 0]
    else:
        parts = [(subdivision_matrix(p, u, v) @ blocks[k], k) for k, u, v in _pieces(b, s, e, cell)]
        rows = np.concatenate([r for r, _ in parts], axis=0)
        fr = np.repeat([first[k] for _, k in parts], p + 1)
    rows = np.ascontiguousarray(rows)
    rows.setflags(write=False)
    fr = np.asarray(fr, dtype=np.int64)
    fr.setflags(write=False)
    return rows, fr
