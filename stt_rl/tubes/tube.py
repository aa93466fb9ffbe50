"""The spatiotemporal tube Gamma(t): a box or a ball over some state variables, whose bounds are
functions in a basis on [0, horizon] (basis.py). A jax pytree: coefficient arrays are leaves,
everything else is static, so a tube can be closed over or passed into jitted code."""
from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from .basis import Basis
from .errors import TubeFileError, TubeInfeasibleError, TubeTimeoutError

__all__ = ["Tube", "SCHEMA", "SCHEMA_VERSION", "SHAPES", "COEF_NAMES", "TubeInfeasibleError",
           "TubeTimeoutError", "TubeFileError"]

SCHEMA = "stt-rl/tube"
SCHEMA_VERSION = 1
SHAPES = ("rect", "ball")
COEF_NAMES = {"rect": ("lower", "upper"), "ball": ("center", "radius")}


def _bern_jnp(s, p: int):
    i = jnp.arange(p + 1, dtype=s.dtype)
    binom = jnp.asarray([math.comb(p, k) for k in range(p + 1)], dtype=s.dtype)
    s = s[..., None]
    return binom * s**i * (1.0 - s) ** (p - i)


@functools.partial(jax.jit, static_argnums=(0, 3))
def _eval_jit(b: Basis, coefs, t, deriv: bool):
    """gamma(t) from the coefficients: one compiled function per (basis, t shape), so evaluating a
    tube on concrete times (tables, plots) costs one dispatch, not a compile per jnp op."""
    p, K, h = b.degree, b.segments, b.span
    t = jnp.clip(jnp.asarray(t, dtype=jnp.float32), 0.0, b.horizon)
    k = jnp.clip(jnp.floor(t / h).astype(jnp.int32), 0, K - 1)
    s = jnp.clip(t / h - k.astype(t.dtype), 0.0, 1.0)
    if b.dense:
        S = jnp.asarray(b.span_matrices(), dtype=jnp.float32)  # (K, p+1, n)
    else:  # the band of each span: (K, p+1, p+1), acting on coefficients first[k]..first[k]+p
        blocks, first = b.span_bands()
        S = jnp.asarray(blocks, dtype=jnp.float32)
    if deriv:
        S = p * (S[:, 1:] - S[:, :-1]) / h
        B = _bern_jnp(s, p - 1)
    else:
        B = _bern_jnp(s, p)
    W = jnp.einsum("...q,...qn->...n", B, S[k])  # basis weights at t
    if not b.dense:
        idx = jnp.asarray(first)[k][..., None] + jnp.arange(p + 1)
        return tuple(jnp.einsum("...q,...q->...", W, c[idx]) if c.ndim == 1
                     else jnp.einsum("...q,...qd->...d", W, c[idx]) for c in coefs)

    def ev(c):
        return jnp.einsum("...n,n...->...", W, c) if c.ndim == 1 else W @ c

    return tuple(ev(c) for c in coefs)


@jax.tree_util.register_pytree_node_class
class Tube:
    """Gamma(t) = prod_i [lower_i(t), upper_i(t)] (shape "rect") or B(center(t), radius(t)) ("ball").

    ``coefs`` holds the leaves: rect -> (lower [n, d], upper [n, d]); ball -> (center [n, d],
    radius [n]), n = basis.n_coef. ``margin`` is the certified robustness lower bound
    (see verify.py), ``meta`` a JSON-able dict (spec text, settings, timings), kept static.
    """

    def __init__(self, shape: str, variables, basis: Basis, coefs, margin: float = float("nan"),
                 meta: dict | None = None):
        self.shape = shape
        self.variables = tuple(variables)
        self.basis = basis
        self.coefs = tuple(coefs)
        self.margin = float(margin)
        self._meta = json.dumps(meta or {}, sort_keys=True)

    # ------------------------------------------------------------------ pytree
    def tree_flatten(self):
        return self.coefs, (self.shape, self.variables, self.basis, self.margin, self._meta)

    @classmethod
    def tree_unflatten(cls, aux, leaves):
        obj = object.__new__(cls)
        obj.shape, obj.variables, obj.basis, obj.margin, obj._meta = aux
        obj.coefs = tuple(leaves)
        return obj

    @staticmethod
    def from_numpy(shape, variables, basis, coefs, margin=float("nan"), meta=None) -> "Tube":
        if shape not in SHAPES:
            raise ValueError(f"shape must be one of {SHAPES}, got {shape!r}")
        return Tube(shape, variables, basis, tuple(jnp.asarray(np.asarray(c), jnp.float32) for c in coefs),
                    margin, meta)

    @property
    def meta(self) -> dict:
        return json.loads(self._meta)

    @property
    def horizon(self) -> float:
        return self.basis.horizon

    @property
    def dim(self) -> int:
        return len(self.variables)

    def with_margin(self, margin: float, meta: dict | None = None) -> "Tube":
        return Tube(self.shape, self.variables, self.basis, self.coefs, margin,
                    self.meta if meta is None else meta)

    # ------------------------------------------------------------------ evaluation (jax)
    def _eval(self, t, deriv: bool):
        return _eval_jit(self.basis, self.coefs, t, deriv)

    def at(self, t):
        """rect: (lower [..., d], upper [..., d]); ball: (center [..., d], radius [...]).
        t (seconds) is clipped to [0, horizon]."""
        return self._eval(t, False)

    def derivative(self, t):
        """d/dt of ``at(t)``, same structure (one-sided at the ends and, for degree-1 splines, at knots)."""
        return self._eval(t, True)

    # ------------------------------------------------------------------ numpy (float64) evaluation
    def coefs_np(self):
        return tuple(np.asarray(c, dtype=np.float64) for c in self.coefs)

    def at_np(self, t):
        """float64 evaluation of the (float32) coefficients: the function verify certifies."""
        t = np.asarray(t, dtype=np.float64)
        if self.basis.dense:  # one design matrix for all the functions
            W = self.basis.design(t)
            return tuple(W @ c for c in self.coefs_np())
        return tuple(self.basis.values(t, c) for c in self.coefs_np())

    def derivative_np(self, t):
        """float64 d/dt of ``at_np``."""
        t = np.asarray(t, dtype=np.float64)
        if self.basis.dense:
            W = self.basis.design_derivative(t)
            return tuple(W @ c for c in self.coefs_np())
        return tuple(self.basis.values(t, c, derivative=True) for c in self.coefs_np())

    # ------------------------------------------------------------------ io
    def to_dict(self) -> dict:
        c = self.coefs_np()
        names = COEF_NAMES[self.shape]
        return {
            "schema": SCHEMA,
            "schema_version": SCHEMA_VERSION,
            "shape": self.shape,
            "variables": list(self.variables),
            "basis": self.basis.to_dict(),
            "coefficients": {k: v.tolist() for k, v in zip(names, c)},
            "margin": None if math.isnan(self.margin) else self.margin,
            **self.meta,
        }

    def save(self, path) -> None:
        """Write the tube as JSON (read it back with ``stt_rl.tubes.load``)."""
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(json.dumps(self.to_dict(), indent=1) + "\n")

    def __repr__(self) -> str:
        b = self.basis
        return (f"Tube({self.shape} over {self.variables}, {b.kind} degree {b.degree} x {b.segments} "
                f"on [0, {b.horizon:g}] s, margin {self.margin:.4g})")
