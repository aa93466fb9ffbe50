"""Bases on [0, horizon]: a global Bernstein polynomial (the paper's form) and a clamped uniform
B-spline (C^(degree-1) continuous; degree 3 gives C2, degree 2 gives C1).

Both are handled as *piecewise Bernstein* polynomials: for knot span k, a fixed matrix
``S[k]`` (shape ``(degree+1, n_coef)``) maps the basis coefficients to the Bernstein coefficients
of the polynomial on that span. Everything else follows from that one representation:

- evaluation (numpy or jax) is a span lookup plus a degree-p Bernstein vector: fixed size, jit-able;
- the Bernstein coefficients of the restriction to any sub-interval [u, v] of a span are
  ``D(u, v) @ S[k]`` (de Casteljau subdivision / blossoming, exact), so a lower bound that
  holds for all of them holds for the function on all of [u, v] (convex-hull property).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

__all__ = ["Basis", "subdivision_matrix", "bernstein_matrix"]

KINDS = ("bernstein", "bspline")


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

    # ------------------------------------------------------------------ numpy evaluation
    def _locate(self, t):
        t = np.clip(np.asarray(t, dtype=np.float64), 0.0, self.horizon)
        k = np.clip(np.floor(t / self.span).astype(np.int64), 0, self.segments - 1)
        s = np.clip(t / self.span - k, 0.0, 1.0)
        return k, s

    def design(self, t) -> np.ndarray:
        """Rows of values: ``design(t) @ coef`` is the function at t. Shape t.shape + (n,)."""
        k, s = self._locate(t)
        B = bernstein_matrix(s, self.degree)  # (..., p+1)
        return np.einsum("...p,...pn->...n", B, self.span_matrices()[k])

    def design_derivative(self, t) -> np.ndarray:
        k, s = self._locate(t)
        p = self.degree
        S = self.span_matrices()[k]  # (..., p+1, n)
        dS = p * (S[..., 1:, :] - S[..., :-1, :]) / self.span
        B = bernstein_matrix(s, p - 1)
        return np.einsum("...p,...pn->...n", B, dS)

    def hull_rows(self, s: float, e: float, cell: float | None = None) -> np.ndarray:
        """Bernstein coefficients (rows, linear in the basis coefficients) of the restriction to
        [s, e], split at the knots and into cells of length <= ``cell``. min over rows of
        ``rows @ c`` <= min over t in [s, e] of the function (convex hull property)."""
        return _hull_rows(self, float(s), float(e), None if cell is None else float(cell))


@lru_cache(maxsize=64)
def _span_matrices(b: Basis) -> np.ndarray:
    p, K, n = b.degree, b.segments, b.n_coef
    if b.kind == "bernstein":
        S = np.eye(n)[None]
    else:
        from scipy.interpolate import BSpline

        knots = b.knots
        # collocation inside each span: exact up to rounding (the span is one polynomial)
        s_loc = (np.arange(p + 1) + 0.5) / (p + 1)
        Binv = np.linalg.inv(bernstein_matrix(s_loc, p))
        S = np.empty((K, p + 1, n))
        for k in range(K):
            x = b.breakpoints[k] + s_loc * b.span
            D = BSpline.design_matrix(x, knots, p).toarray()
            S[k] = Binv @ D
        S[np.abs(S) < 1e-14] = 0.0
    S.setflags(write=False)
    return S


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
    T = b.horizon
    s, e = max(0.0, min(s, T)), max(0.0, min(e, T))
    if e < s:
        s, e = e, s
    if e - s <= 1e-12 * max(1.0, T):
        rows = b.design(np.array([s]))
        rows.setflags(write=False)
        return rows
    edges = _cell_edges(b, s, e, cell)
    S = b.span_matrices()
    p, h = b.degree, b.span
    blocks = []
    for a, c in zip(edges[:-1], edges[1:]):
        k = min(b.segments - 1, max(0, int(math.floor(0.5 * (a + c) / h))))
        u = min(1.0, max(0.0, (a - k * h) / h))
        v = min(1.0, max(0.0, (c - k * h) / h))
        blocks.append(subdivision_matrix(p, round(u, 15), round(v, 15)) @ S[k])
    rows = np.concatenate(blocks, axis=0)
    rows.setflags(write=False)
    return rows
