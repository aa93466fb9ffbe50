"""Sliding-window min/max and the windowed until, in O(T log w), along the last axis.

The functions work on JAX and NumPy arrays alike (``xp``: the array module, ``jax.numpy`` by
default; ``numpy`` for a one-shot check on the host that compiles nothing). All read ``x[..., k + ka : k + kb + 1]`` for output index ``k``; samples past the end
of ``x`` do not exist (the window is clipped to the signal), which is the same as padding with
the identity of the reduction (+inf for min, -inf for max).

The scheme is doubling: level ``j`` holds the reduction over blocks ``[s, s + 2^j)``; a window
of length ``w`` is covered by blocks taken from the binary digits of ``w``. No T x T masks,
memory O(T) per live level, and every step is an elementwise min/max, so gradients are those of
``jnp.minimum`` / ``jnp.maximum`` (defined almost everywhere, never NaN).
"""
from __future__ import annotations

import math

import jax.numpy as jnp

__all__ = ["window_min", "window_max", "window_until"]


def _fit(x: jnp.ndarray, start: int, n: int, fill: float, xp=jnp) -> jnp.ndarray:
    """``x[..., start : start + n]`` with ``fill`` where that runs past the end of ``x``."""
    T = x.shape[-1]
    y = x[..., min(start, T): min(start + n, T)]
    missing = n - y.shape[-1]
    if missing > 0:
        pad = xp.full(x.shape[:-1] + (missing,), fill, dtype=x.dtype)
        y = xp.concatenate([y, pad], axis=-1)
    return y


def _window_reduce(x, ka: int, kb: int, out_len: int, op, identity: float, xp):
    w = kb - ka + 1
    if w <= 0:
        return xp.full(x.shape[:-1] + (out_len,), identity, dtype=x.dtype)
    # p[s] reduces x[s + ka : s + ka + 2^j]; the two overlapping blocks of the largest power of
    # two that fits cover the window exactly (min and max are idempotent).
    p = _fit(x, ka, out_len + w - 1, identity, xp)
    span = 1
    while 2 * span <= w:
        p = op(p[..., :-span], p[..., span:])
        span *= 2
    return op(p[..., :out_len], p[..., w - span: w - span + out_len])


def window_min(x: jnp.ndarray, ka: int, kb: int, out_len: int, xp=jnp) -> jnp.ndarray:
    """``out[k] = min_{j in [k+ka, k+kb]} x[j]`` for ``k < out_len`` (+inf on an empty window)."""
    return _window_reduce(x, ka, kb, out_len, xp.minimum, math.inf, xp)


def window_max(x: jnp.ndarray, ka: int, kb: int, out_len: int, xp=jnp) -> jnp.ndarray:
    """``out[k] = max_{j in [k+ka, k+kb]} x[j]`` for ``k < out_len`` (-inf on an empty window)."""
    return _window_reduce(x, ka, kb, out_len, xp.maximum, -math.inf, xp)


def window_until(r1: jnp.ndarray, r2: jnp.ndarray, ka: int, kb: int, out_len: int, xp=jnp) -> jnp.ndarray:
    """``out[k] = max_{k1 in [k+ka, k+kb]} min(r2[k1], min_{k2 in [k+ka, k1)} r1[k2])``.

    The "phi1 before t1" part of an until over one window, starting at the window's start.
    Block ``[s, s + 2^j)`` keeps ``M`` (the best until value inside it) and ``m`` (the min of
    r1 over it); two adjacent blocks compose as ``M = max(M_l, min(m_l, M_r))``,
    ``m = min(m_l, m_r)``. The window is tiled left to right by the binary digits of its length.
    """
    w = kb - ka + 1
    if w <= 0:
        return xp.full(r1.shape[:-1] + (out_len,), -math.inf, dtype=r1.dtype)
    n = out_len + w - 1
    M = _fit(r2, ka, n, -math.inf, xp)
    m = _fit(r1, ka, n, math.inf, xp)
    acc_M = acc_m = None
    offset = 0
    span = 1
    while span <= w:
        if w & span:
            bM = M[..., offset: offset + out_len]
            bm = m[..., offset: offset + out_len]
            if acc_M is None:
                acc_M, acc_m = bM, bm
            else:
                acc_M = xp.maximum(acc_M, xp.minimum(acc_m, bM))
                acc_m = xp.minimum(acc_m, bm)
            offset += span
        if 2 * span > w:
            break
        # next level: blocks of 2*span from two adjacent blocks of span
        M = xp.maximum(M[..., :-span], xp.minimum(m[..., :-span], M[..., span:]))
        m = xp.minimum(m[..., :-span], m[..., span:])
        span *= 2
    return acc_M
