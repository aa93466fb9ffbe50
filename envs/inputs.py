"""Input sets, and the maps from normalized actions in [-1, 1]^m onto them.

The policy acts in [-1, 1]^m (a tanh-squashed Gaussian); the environment owns the physical input set.
Both maps clip the action first, so an out-of-range action still lands inside the set.
"""
from __future__ import annotations

import dataclasses
from typing import Sequence

import jax.numpy as jnp
import numpy as np


@dataclasses.dataclass(frozen=True)
class BoxInput:
    """The box low <= u <= high, reached by the affine map u = mid + half * a."""

    low: tuple[float, ...]
    high: tuple[float, ...]
    kind = "box"

    def __post_init__(self):
        object.__setattr__(self, "low", tuple(float(v) for v in np.atleast_1d(self.low)))
        object.__setattr__(self, "high", tuple(float(v) for v in np.atleast_1d(self.high)))
        if len(self.low) != len(self.high) or any(h <= l for l, h in zip(self.low, self.high)):
            raise ValueError(f"BoxInput needs low < high elementwise, got {self.low}, {self.high}")

    @classmethod
    def symmetric(cls, bounds: Sequence[float]) -> "BoxInput":
        b = tuple(float(v) for v in bounds)
        return cls(tuple(-v for v in b), b)

    @property
    def dim(self) -> int:
        return len(self.low)

    def to_physical(self, action):
        a = jnp.clip(jnp.asarray(action, jnp.float32), -1.0, 1.0)
        lo = np.asarray(self.low, np.float32)
        hi = np.asarray(self.high, np.float32)
        return (0.5 * (hi + lo)) + (0.5 * (hi - lo)) * a

    def saturate(self, u):
        """u projected onto the box (clipped per input)."""
        return jnp.clip(u, np.asarray(self.low, np.float32), np.asarray(self.high, np.float32))

    def to_action(self, u):
        """The action in [-1, 1]^m that `to_physical` maps onto u (u saturated first)."""
        lo, hi = np.asarray(self.low, np.float32), np.asarray(self.high, np.float32)
        return (self.saturate(u) - 0.5 * (hi + lo)) / (0.5 * (hi - lo))

    def contains(self, u, tol: float = 1e-5):
        u = jnp.asarray(u)
        return jnp.all((u >= np.asarray(self.low) - tol) & (u <= np.asarray(self.high) + tol), axis=-1)

    def describe(self) -> dict:
        return {"kind": "box", "low": list(self.low), "high": list(self.high)}


@dataclasses.dataclass(frozen=True)
class BallInput:
    """The Euclidean ball ||u||_2 <= radius in R^dim.

    Radial map u = radius * a * ||a||_inf / ||a||_2: it sends the cube's shell of inf-norm s onto the
    sphere of radius s * radius, so it is onto the whole ball, lands inside it for every action, is
    continuous (u -> 0 as a -> 0) and differentiable except on the cube's diagonals' kinks and at 0.
    """

    radius: float
    dim: int
    kind = "ball"

    def to_physical(self, action):
        a = jnp.clip(jnp.asarray(action, jnp.float32), -1.0, 1.0)
        n2sq = jnp.sum(a * a, axis=-1, keepdims=True)
        ninf = jnp.max(jnp.abs(a), axis=-1, keepdims=True)
        nonzero = n2sq > 0
        # Double-where keeps both the value and the gradient finite at a = 0.
        inv_n2 = jnp.where(nonzero, jnp.reciprocal(jnp.sqrt(jnp.where(nonzero, n2sq, 1.0))), 0.0)
        return (self.radius * ninf * inv_n2) * a

    def saturate(self, u):
        """u projected onto the ball (scaled radially where ||u|| > radius)."""
        n = jnp.sqrt(jnp.sum(u * u, axis=-1, keepdims=True))
        return u * jnp.minimum(1.0, self.radius / jnp.maximum(n, 1e-30))

    def to_action(self, u):
        """The action in [-1, 1]^m that `to_physical` maps onto u (u saturated first):
        a = v ||v||_2 / ||v||_inf with v = u / radius (0 at u = 0)."""
        v = self.saturate(u) / np.float32(self.radius)
        n2 = jnp.sqrt(jnp.sum(v * v, axis=-1, keepdims=True))
        ninf = jnp.max(jnp.abs(v), axis=-1, keepdims=True)
        nonzero = ninf > 0
        return jnp.clip(v * jnp.where(nonzero, n2 / jnp.where(nonzero, ninf, 1.0), 0.0), -1.0, 1.0)

    def contains(self, u, tol: float = 1e-4):
        return jnp.linalg.norm(jnp.asarray(u), axis=-1) <= self.radius * (1 + tol)

    def describe(self) -> dict:
        return {"kind": "ball", "radius": float(self.radius), "dim": int(self.dim)}
