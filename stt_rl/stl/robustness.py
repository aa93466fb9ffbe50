"""Quantitative STL semantics (the seed paper's eq. 3) in JAX, on sampled signals.

Sampling: sample ``k`` of a signal is at time ``k*dt``. An interval ``[a, b]`` covers the
samples with ``a <= k*dt <= b`` up to a tolerance of ``1e-9*dt``, i.e. the offsets
``ceil(a/dt - 1e-9) .. floor(b/dt + 1e-9)``; an interval that covers no sample makes F (and U)
``-inf`` and G (and R) ``+inf``.

Robustness (classic max/min semantics):

- ``x >= b``: ``x - b``; ``x <= b``: ``b - x`` (strict and non-strict score the same);
  ``abs(e) <= b``: ``b - |e|``; a box: the signed inside-distance, min over faces; a ball
  ``r - ||x - c||``; true/false: +inf/-inf.
- ``!``: negation; ``&``/``|``: min/max; ``a -> b``: ``max(-rho_a, rho_b)``.
- ``F[a,b]``/``G[a,b]``: max/min of the operand over ``[t+a, t+b]``.
- ``phi1 U[a,b] phi2``, ``until="paper"`` (the seed paper's Boolean definition; eq. 3f there
  swaps phi1 and phi2, a typo):
  ``max_{t1 in [t+a,t+b]} min(rho2(t1), min_{t2 in [t+a, t1]} rho1(t2))``.
  ``until="standard"`` (Maler-Nickovic / Donze, as in rtamt):
  ``max_{t1 in [t+a,t+b]} min(rho2(t1), min_{t2 in [t, t1)} rho1(t2))``.
- ``phi1 R[a,b] phi2`` is the dual: ``-rho(!phi1 U[a,b] !phi2)``, in either convention.

``robustness`` needs the whole horizon: a signal shorter than the formula needs is an error, and
so is a formula that needs more than ``MAX_SAMPLES`` (1e7) samples at the given dt (checked
before anything that size is made: a horizon of 1e6 s at dt = 1 ms is a slip, not a task).
``robustness_trace`` gives the robustness at every sample; near the end its windows are
clipped to the signal (min/max over the samples that exist), so only the values whose windows
fit inside the signal are the true robustness.
"""
from __future__ import annotations

import math
from typing import Sequence, Union

import jax
import jax.numpy as jnp
import numpy as np

from .nodes import (
    Abs, Always, And, Eventually, FalseF, Formula, Implies, InRegion, Linear, Not, Or, Release,
    TrueF, Until,
)
from .regions import Ball, Box
from .windows import window_max, window_min, window_until

__all__ = ["robustness", "robustness_trace", "satisfied", "samples_needed", "interval_samples",
           "UNTIL_CONVENTIONS", "MAX_SAMPLES"]

UNTIL_CONVENTIONS = ("paper", "standard")
MAX_SAMPLES = 10_000_000  # 40 MB a float32 component; past it, a finer dt is almost surely a slip
_TOL = 1e-9


def interval_samples(a: float, b: float, dt: float) -> tuple[int, int]:
    """Sample offsets ``(ka, kb)`` that the interval ``[a, b]`` (seconds) covers at step ``dt``
    (empty if ka > kb)."""
    return math.ceil(a / dt - _TOL), math.floor(b / dt + _TOL)


def _last_index(f: Formula, dt: float) -> int:
    if isinstance(f, (Always, Eventually, Until, Release)):
        return interval_samples(f.a, f.b, dt)[1] + max(_last_index(c, dt) for c in f.children)
    return max((_last_index(c, dt) for c in f.children), default=0)


def _too_many(n: float, formula: Formula, dt: float) -> ValueError:
    return ValueError(
        f"the formula (horizon {formula.horizon:g} s) needs {n:.4g} samples at dt = {dt:g} s, "
        f"more than the limit of {MAX_SAMPLES:,}: use a larger dt or a shorter horizon")


def samples_needed(formula: Formula, dt: float) -> int:
    """Samples of a signal at step ``dt`` (seconds) that the robustness of ``formula`` at t = 0
    reads: ``floor(horizon/dt + 1e-9) + 1``, interval by interval. A count over
    ``MAX_SAMPLES`` is a ValueError, raised before anything that size is allocated."""
    dt = float(dt)
    if not (dt > 0 and math.isfinite(dt)):
        raise ValueError(f"dt must be a positive number of seconds, got {dt}")
    # horizon/dt bounds the exact count (plus the tolerance per level), and stays a float
    # where the count would not fit an integer.
    rough = formula.horizon / dt
    if not rough <= MAX_SAMPLES:
        raise _too_many(rough, formula, dt)
    n = _last_index(formula, dt) + 1
    if n > MAX_SAMPLES:
        raise _too_many(n, formula, dt)
    return n


def _names(formula, variables) -> tuple[str, ...]:
    if variables is None:
        if isinstance(formula, Formula):
            variables = formula.signal_variables
        elif hasattr(formula, "formula") and hasattr(formula, "variables"):
            variables = formula.variables
    if variables is None:
        raise TypeError("robustness needs variables=: the names of the signal's components, "
                        "in order (a sequence of str or a Spec). A formula from "
                        "parse(text, variables=...) or f.with_variables(...) records them")
    spec_vars = getattr(variables, "variables", None)
    if spec_vars is not None and not isinstance(variables, (str, Formula)):
        variables = spec_vars
    if isinstance(variables, str):
        variables = (variables,)
    names = tuple(str(v) for v in variables)
    if len(set(names)) != len(names):
        raise ValueError(f"variables lists a name twice: {names}")
    return names


def _formula_of(formula) -> Formula:
    if isinstance(formula, Formula):
        return formula
    inner = getattr(formula, "formula", None)
    if isinstance(inner, Formula):
        return inner
    raise TypeError(f"expected a Formula or a Spec, got {type(formula).__name__}")


def _check(formula: Formula, T: int, n: int, dt: float, names: tuple[str, ...], until: str):
    if until not in UNTIL_CONVENTIONS:
        raise ValueError(f"until must be one of {UNTIL_CONVENTIONS}, got {until!r}")
    if not (dt > 0 and math.isfinite(dt)):
        raise ValueError(f"dt must be a positive number of seconds, got {dt}")
    if n != len(names):
        raise ValueError(f"signal has {n} components (last axis) but variables names "
                         f"{len(names)}: {names}")
    missing = sorted(formula.variables - set(names))
    if missing:
        raise ValueError(f"formula reads variable(s) {', '.join(missing)}, which the signal does "
                         f"not have (variables: {', '.join(names)})")


class _Eval:
    """One evaluation: node traces on ``L`` samples from sample ``start``, shared subformulas
    computed once. An operand is evaluated only on the samples its operator's windows read
    (from ``start + a``): a goal at [25, 26] s reads its operand over [25, 26 + b], not from 0."""

    def __init__(self, x: jnp.ndarray, dt: float, names: tuple[str, ...], until: str, xp=jnp):
        self.x = x  # [..., T, n]
        self.xp = xp  # jax.numpy, or numpy (backend="numpy")
        self.T = x.shape[-2]
        self.dt = dt
        self.index = {n: i for i, n in enumerate(names)}
        self.until = until
        self.memo: dict = {}

    def comp(self, name: str, L: int, start: int = 0) -> jnp.ndarray:
        return self.x[..., start:start + L, self.index[name]]

    def lin(self, terms, L: int, start: int = 0) -> jnp.ndarray:
        out = self.xp.zeros(self.x.shape[:-2] + (L,), self.x.dtype)
        for name, c in terms:
            out = out + c * self.comp(name, L, start)
        return out

    def const(self, v: float, L: int) -> jnp.ndarray:
        return self.xp.full(self.x.shape[:-2] + (L,), v, self.x.dtype)

    def __call__(self, f: Formula, L: int, start: int = 0) -> jnp.ndarray:
        key = (f, start, L)
        if key not in self.memo:
            self.memo[key] = self._eval(f, L, start)
        return self.memo[key]

    def _child(self, f, L: int, start: int, lead: bool = False) -> tuple[int, int, int, int]:
        """(ka, kb, cs, Lc): the operand of the temporal operator ``f`` evaluated on ``Lc``
        samples from ``cs``, and f's window offsets [ka, kb] relative to ``cs``. The operand is
        read from ``start + a`` (from ``start`` with ``lead``: the standard until's phi1 before
        the window)."""
        ka, kb = interval_samples(f.a, f.b, self.dt)
        shift = 0 if lead or ka > kb else max(ka, 0)
        cs = start + shift
        return ka - shift, kb - shift, cs, max(0, min(self.T - cs, L + max(kb, 0) - shift))

    def _eval(self, f: Formula, L: int, start: int) -> jnp.ndarray:
        if isinstance(f, TrueF):
            return self.const(math.inf, L)
        if isinstance(f, FalseF):
            return self.const(-math.inf, L)
        if isinstance(f, Linear):
            lhs = self.lin(f.terms, L, start)
            return lhs - f.bound if f.op in (">=", ">") else f.bound - lhs
        if isinstance(f, Abs):
            mag = self.xp.abs(self.lin(f.terms, L, start) + f.offset)
            return mag - f.bound if f.op in (">=", ">") else f.bound - mag
        if isinstance(f, InRegion):
            return self.region(f.region, L, start)
        if isinstance(f, Not):
            return -self(f.arg, L, start)
        if isinstance(f, And):
            return _fold(self.xp.minimum, [self(a, L, start) for a in f.args])
        if isinstance(f, Or):
            return _fold(self.xp.maximum, [self(a, L, start) for a in f.args])
        if isinstance(f, Implies):
            return self.xp.maximum(-self(f.lhs, L, start), self(f.rhs, L, start))
        if isinstance(f, (Always, Eventually)):
            ka, kb, cs, Lc = self._child(f, L, start)
            r = self(f.arg, Lc, cs)
            return (window_min if isinstance(f, Always) else window_max)(r, ka, kb, L, self.xp)
        if isinstance(f, (Until, Release)):
            ka, kb, cs, Lc = self._child(f, L, start, lead=self.until != "paper")
            r1, r2 = self(f.lhs, Lc, cs), self(f.rhs, Lc, cs)
            if isinstance(f, Release):  # phi1 R phi2 = !(!phi1 U !phi2)
                return -self.until_op(-r1, -r2, ka, kb, L)
            return self.until_op(r1, r2, ka, kb, L)
        raise TypeError(f"not a formula: {f!r}")

    def until_op(self, r1, r2, ka: int, kb: int, L: int) -> jnp.ndarray:
        if self.until == "paper":
            # phi1 on [t+a, t1] closed: fold rho1(t1) into rho2(t1), then phi1 on [t+a, t1).
            return window_until(r1, self.xp.minimum(r1, r2), ka, kb, L, self.xp)
        # standard: phi1 on [t, t1) = [t, t+a) and [t+a, t1); min distributes over the max.
        w = window_until(r1, r2, ka, kb, L, self.xp)
        if ka <= 0:
            return w
        return self.xp.minimum(window_min(r1, 0, ka - 1, L, self.xp), w)

    def region(self, region, L: int, start: int = 0) -> jnp.ndarray:
        if isinstance(region, Box):
            faces = []
            for name, lo, hi in region.bounds:
                v = self.comp(name, L, start)
                faces.append(self.xp.minimum(v - lo, hi - v))
            return _fold(self.xp.minimum, faces)
        if isinstance(region, Ball):
            sq = sum((self.comp(n, L, start) - c) ** 2 for n, c in region.center)
            # sqrt has an infinite slope at 0: keep the gradient finite at the centre.
            pos = sq > 0
            xp = self.xp
            dist = xp.where(pos, xp.sqrt(xp.where(pos, sq, 1.0)), 0.0).astype(sq.dtype)
            return region.radius - dist
        raise TypeError(f"not a region: {region!r}")


def _fold(op, xs):
    out = xs[0]
    for x in xs[1:]:
        out = op(out, x)
    return out


def _impl(signal, formula: Formula, dt: float, names: tuple[str, ...], until: str, trace: bool, xp=jnp):
    x = xp.asarray(signal)
    if not xp.issubdtype(x.dtype, xp.floating):
        x = x.astype(xp.float32)
    if x.ndim < 2:
        raise ValueError(f"signal must be [..., T, n], got shape {x.shape}")
    T, n = x.shape[-2], x.shape[-1]
    _check(formula, T, n, dt, names, until)
    need = samples_needed(formula, dt)
    if T < need:
        raise ValueError(
            f"signal has {T} samples but the formula (horizon {formula.horizon:g} s at dt = "
            f"{dt:g} s) needs {need}: {need - T} sample(s) missing")
    ev = _Eval(x, dt, names, until, xp)
    if trace:
        return ev(formula, T)
    return ev(formula, 1)[..., 0]


_jitted = jax.jit(_impl, static_argnames=("formula", "dt", "names", "until", "trace"))


BACKENDS = ("jax", "numpy")


def _run(formula, signal, dt, variables, until, trace, jit, backend="jax"):
    f = _formula_of(formula)
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    names = _names(formula, variables)
    try:
        dt = float(dt)
    except (TypeError, jax.errors.ConcretizationTypeError) as e:
        raise TypeError("dt must be a Python number (it fixes the sampling, so it is static)") from e
    if backend == "numpy":
        x = np.asarray(signal)
        if x.dtype == np.float64 and not jax.config.jax_enable_x64:
            x = x.astype(np.float32)  # as jnp.asarray makes it: the same values either way
        return _impl(x, formula=f, dt=dt, names=names, until=until, trace=trace, xp=np)
    fn = _jitted if jit else _impl
    return fn(signal, formula=f, dt=dt, names=names, until=until, trace=trace)


def robustness(formula: Union[Formula, "Spec"], signal, dt: float, *,  # noqa: F821
               variables: Union[Sequence[str], "Spec", None] = None, until: str = "paper",
               jit: bool = True, backend: str = "jax") -> jax.Array:
    """Robustness at t = 0 of ``formula`` on ``signal [..., T, n]`` sampled every ``dt`` s.

    ``formula``: a Formula or a Spec. ``variables`` names the last axis of the signal (a
    sequence of names or a Spec); it may be left out for a Spec, and for a formula that records
    its variables (``parse(text, variables=...)``, ``f.with_variables(...)``). ``until``:
    "paper" or "standard" (module docstring). Returns ``[...]``. Jit-compiled once per
    (formula, dt, variables, until, shape) unless ``jit=False``; also works inside ``jax.jit``
    and ``jax.vmap``. ``backend="numpy"``: evaluated with NumPy on the host instead, compiling
    nothing (a one-shot check of a host array: the planner's judgements, ``tubes.verify``), a
    NumPy array of the same values. A formula that needs more than ``MAX_SAMPLES`` samples at
    ``dt`` is a ValueError, as is a signal shorter than it needs.
    """
    return _run(formula, signal, dt, variables, until, False, jit, backend)


def robustness_trace(formula: Union[Formula, "Spec"], signal, dt: float, *,  # noqa: F821
                     variables: Union[Sequence[str], "Spec", None] = None, until: str = "paper",
                     jit: bool = True, backend: str = "jax") -> jax.Array:
    """Robustness of ``formula`` at every sample of ``signal [..., T, n]``, ``[..., T]``; windows
    past the end are clipped to the signal. The arguments are those of ``robustness``."""
    return _run(formula, signal, dt, variables, until, True, jit, backend)


def satisfied(formula: Union[Formula, "Spec"], signal, dt: float, *,  # noqa: F821
              variables: Union[Sequence[str], "Spec", None] = None, until: str = "paper",
              jit: bool = True, backend: str = "jax") -> jax.Array:
    """``robustness(formula, signal, dt, ...) > 0``: whether each signal satisfies the formula."""
    return robustness(formula, signal, dt, variables=variables, until=until, jit=jit, backend=backend) > 0
