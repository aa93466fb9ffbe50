"""Smooth robustness: the monitor's semantics with every min and max replaced by a soft one.

    rho_tau = soft_robustness(formula, signal, dt, names, tau)    # [..., T, n] -> [...]

``softmin_tau(a) = -tau log sum exp(-a / tau)`` and ``softmax_tau(a) = tau log sum exp(a / tau)``
(Pant, Abbas and Mangharam 2017; STLCG, Leung et al. 2020): differentiable everywhere, with a
gradient that spreads over the near-critical samples instead of one, and equal to the monitor's
robustness as tau -> 0 (``softmin`` is below ``min`` by at most ``tau log w`` over w terms).
It is the planner's objective, never a judge: the plan is checked by the monitor
(``stt_rl.stl.robustness``) with the hard semantics.

With a temperature, a window is reduced densely: one gather of the [T, w] window samples and one
log-sum-exp over them (a running one, ``cumlogsumexp``, for until), which XLA compiles and
differentiates in a handful of operations whatever the formula's windows (the doubling scheme's
many slices made the gradient's compilation the planner's main cost). At temperature 0 (the
monitor's max/min, used where no gradient is needed) windows use O(T log w) doubling on disjoint
power-of-two blocks.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from stt_rl.stl.formula import Always, And, Eventually, Implies, Not, Or, Release, Until, is_atom
from stt_rl.stl.robustness import _Eval, samples_needed

__all__ = ["soft_robustness", "softmin", "softmax"]


def softmin(a, b, tau: float):
    """Soft minimum of two arrays: ``-tau log(exp(-a/tau) + exp(-b/tau))``; the minimum for a
    temperature of (the Python number) 0."""
    if isinstance(tau, (int, float)) and tau == 0:
        return jnp.minimum(a, b)
    return -tau * jnp.logaddexp(-a / tau, -b / tau)


def softmax(a, b, tau: float):
    """Soft maximum of two arrays: ``tau log(exp(a/tau) + exp(b/tau))``; the maximum for a
    temperature of 0."""
    if isinstance(tau, (int, float)) and tau == 0:
        return jnp.maximum(a, b)
    return tau * jnp.logaddexp(a / tau, b / tau)


def _fit(x, start: int, n: int, fill: float):
    """``x[..., start : start + n]`` padded with ``fill`` past the end."""
    T = x.shape[-1]
    y = x[..., min(start, T): min(start + n, T)]
    if y.shape[-1] < n:
        y = jnp.concatenate([y, jnp.full(x.shape[:-1] + (n - y.shape[-1],), fill, x.dtype)], -1)
    return y


def _gather(x, ka: int, w: int, out_len: int, fill: float):
    """[..., out_len, w]: x[..., k + ka + j] for j < w, ``fill`` past the end (one gather)."""
    p = _fit(x, ka, out_len + w - 1, fill)
    idx = np.arange(out_len)[:, None] + np.arange(w)[None, :]
    return p[..., idx]


def _soft_window(x, ka: int, kb: int, out_len: int, tau, sign: float):
    """Dense soft min (sign = -1) or max (sign = +1) of x over [k + ka, k + kb]."""
    w = kb - ka + 1
    ident = -sign * jnp.inf
    if w <= 0:
        return jnp.full(x.shape[:-1] + (out_len,), ident, x.dtype)
    v = _gather(x, ka, w, out_len, ident)
    return sign * tau * jax.nn.logsumexp(sign * v / tau, axis=-1)


def _soft_until(r1, r2, ka: int, kb: int, out_len: int, tau):
    """Dense soft ``max_{j<w} min(r2[k+ka+j], min_{i<j} r1[k+ka+i])`` (a running soft min)."""
    w = kb - ka + 1
    if w <= 0:
        return jnp.full(r1.shape[:-1] + (out_len,), -jnp.inf, r1.dtype)
    v1 = _gather(r1, ka, w, out_len, jnp.inf)
    v2 = _gather(r2, ka, w, out_len, -jnp.inf)
    # min over i < j of r1: the running soft min over the window's first j samples (+inf at j = 0)
    run = -tau * jax.lax.cumlogsumexp(-v1 / tau, axis=v1.ndim - 1)
    run = jnp.concatenate([jnp.full(run.shape[:-1] + (1,), jnp.inf, run.dtype), run[..., :-1]], -1)
    inner = softmin(v2, run, tau)
    return tau * jax.nn.logsumexp(inner / tau, axis=-1)


def _window(x, ka: int, kb: int, out_len: int, op, identity: float):
    """``out[k] = op over x[k+ka .. k+kb]`` for a soft ``op``, on the binary digits of the
    window's length (disjoint blocks)."""
    w = kb - ka + 1
    if w <= 0:
        return jnp.full(x.shape[:-1] + (out_len,), identity, x.dtype)
    p = _fit(x, ka, out_len + w - 1, identity)
    acc, offset, span = None, 0, 1
    while span <= w:
        if w & span:
            block = p[..., offset: offset + out_len]
            acc = block if acc is None else op(acc, block)
            offset += span
        if 2 * span > w:
            break
        p = op(p[..., :-span], p[..., span:])
        span *= 2
    return acc


def _until(r1, r2, ka: int, kb: int, out_len: int, tau: float):
    """Soft ``max_{k1} min(r2[k1], min_{k2 in [k+ka, k1)} r1[k2])`` (windows.window_until with
    soft reductions)."""
    w = kb - ka + 1
    if w <= 0:
        return jnp.full(r1.shape[:-1] + (out_len,), -jnp.inf, r1.dtype)
    n = out_len + w - 1
    M, m = _fit(r2, ka, n, -jnp.inf), _fit(r1, ka, n, jnp.inf)
    lo = lambda a, b: softmin(a, b, tau)  # noqa: E731
    hi = lambda a, b: softmax(a, b, tau)  # noqa: E731
    acc_M = acc_m = None
    offset, span = 0, 1
    while span <= w:
        if w & span:
            bM, bm = M[..., offset: offset + out_len], m[..., offset: offset + out_len]
            if acc_M is None:
                acc_M, acc_m = bM, bm
            else:
                acc_M, acc_m = hi(acc_M, lo(acc_m, bM)), lo(acc_m, bm)
            offset += span
        if 2 * span > w:
            break
        M = hi(M[..., :-span], lo(m[..., :-span], M[..., span:]))
        m = lo(m[..., :-span], m[..., span:])
        span *= 2
    return acc_M


class _SoftEval(_Eval):
    """The monitor's evaluator with soft and/or/temporal operators (atoms are exact)."""

    def __init__(self, x, dt: float, names, until: str, tau: float, known=None, big: float = 1e4,
                 since=None):
        super().__init__(x, dt, names, until)
        self.tau = tau  # may be traced (annealed inside a scan)
        self.known, self.big, self.since = known, big, since

    def _fold(self, op, xs):
        out = xs[0]
        for x in xs[1:]:
            out = op(out, x, self.tau)
        return out

    @property
    def hard(self) -> bool:
        return isinstance(self.tau, (int, float)) and self.tau == 0

    def _eval(self, f, L: int, start: int):
        tau = self.tau
        if isinstance(f, And):
            return self._fold(softmin, [self(a, L, start) for a in f.args])
        if isinstance(f, Or):
            return self._fold(softmax, [self(a, L, start) for a in f.args])
        if isinstance(f, Implies):
            return softmax(-self(f.lhs, L, start), self(f.rhs, L, start), tau)
        if isinstance(f, (Always, Eventually)):
            ka, kb, cs, Lc = self._child(f, L, start)
            r = self(f.arg, Lc, cs)
            if not self.hard:
                return _soft_window(r, ka, kb, L, tau, -1.0 if isinstance(f, Always) else 1.0)
            if isinstance(f, Always):
                return _window(r, ka, kb, L, jnp.minimum, jnp.inf)
            return _window(r, ka, kb, L, jnp.maximum, -jnp.inf)
        if isinstance(f, (Until, Release)):
            ka, kb, cs, Lc = self._child(f, L, start, lead=self.until != "paper")
            r1, r2 = self(f.lhs, Lc, cs), self(f.rhs, Lc, cs)
            if isinstance(f, Release):
                return -self._until(-r1, -r2, ka, kb, L)
            return self._until(r1, r2, ka, kb, L)
        r = super()._eval(f, L, start)
        if self.known is not None and (is_atom(f) or isinstance(f, Not)):
            # An optimistic future: every literal after sample `known` is satisfied by `big`
            # (and before `since`: an optimistic past).
            k = jnp.arange(start, start + L)
            out = k > self.known
            if self.since is not None:
                out = out | (k < self.since)
            r = jnp.where(out, self.big, r)
        return r

    def _until(self, r1, r2, ka, kb, L):
        until = _until if self.hard else _soft_until
        if self.until == "paper":
            return until(r1, softmin(r1, r2, self.tau), ka, kb, L, self.tau)
        u = until(r1, r2, ka, kb, L, self.tau)
        if ka <= 0:
            return u
        before = (_window(r1, 0, ka - 1, L, jnp.minimum, jnp.inf) if self.hard
                  else _soft_window(r1, 0, ka - 1, L, self.tau, -1.0))
        return softmin(before, u, self.tau)


def soft_robustness(formula, signal, dt: float, names, tau: float, until: str = "paper", *,
                    known=None, big: float = 1e4, since=None):
    """Smooth robustness at t = 0 of ``formula`` on ``signal`` [..., T, n] (components named
    ``names``, sampled every ``dt`` s) at temperature ``tau`` (same units as the robustness).
    ``formula`` must be in negation normal form (``nnf``) when ``known`` is given.

    ``known`` (an int, may be traced): only samples 0..known count; every literal after them
    scores ``big``, an optimistic future, so the value is the robustness of the spec *so far*
    (monotone: every operator of a formula in negation normal form is monotone in its
    literals). ``since`` (with ``known``; may be traced): the literals before it score ``big``
    too, so only samples since..known count (a window's own robustness, whatever the past
    did). Returns [...]. Jit- and grad-friendly; the signal must cover the horizon."""
    x = jnp.asarray(signal)
    need = samples_needed(formula, dt)
    if x.shape[-2] < need:
        raise ValueError(f"signal has {x.shape[-2]} samples, the formula needs {need}")
    return _SoftEval(x, float(dt), tuple(names), until, tau, known, big, since)(formula, 1)[..., 0]
