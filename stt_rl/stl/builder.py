"""The builder API: Python expressions that make the same trees as the parser.

::

    x, y = var("x"), var("y")
    phi = G(0, 35, inside("S", box(x=(0, 30), y=(0, 20)))) & F(33, 35, x >= 25)
    psi = (2 * x - y < 1) >> ~(abs(var("th")) <= 0.2)
    rho = U(0, 5, x >= 0, y >= 1) | R(0, 5, x >= 0, y >= 1)

Python's chained comparisons (``-6 <= x <= 6``) cannot build a conjunction, so atoms refuse
``bool()``; write ``(-6 <= x) & (x <= 6)`` or ``between(x, -6, 6)``. A built formula records
no variables: give them to ``robustness(..., variables=...)`` or ``f.with_variables(...)``.
"""
from __future__ import annotations

from dataclasses import dataclass

from .nodes import (
    Abs, Always, And, Eventually, Formula, Implies, InRegion, Linear, Release, Terms, Until,
    _as_formula, _canon_terms,
)
from .printer import terms_text
from .regions import Region

__all__ = ["Expr", "AbsExpr", "var", "const", "between", "inside", "G", "F", "U", "R",
           "always", "eventually", "until", "release", "implies"]


def implies(lhs: Formula, rhs: Formula) -> Implies:
    """``lhs -> rhs``."""
    return Implies(_as_formula(lhs), _as_formula(rhs))


def G(a: float, b: float, phi: Formula) -> Always:
    """Always on [a, b] (seconds): ``phi`` at every instant of the window."""
    return Always(a, b, _as_formula(phi))


def F(a: float, b: float, phi: Formula) -> Eventually:
    """Eventually on [a, b] (seconds): ``phi`` at some instant of the window."""
    return Eventually(a, b, _as_formula(phi))


def U(a: float, b: float, lhs: Formula, rhs: Formula) -> Until:
    """``lhs U[a,b] rhs``: ``rhs`` at some t1 in [a, b], ``lhs`` until then."""
    return Until(a, b, _as_formula(lhs), _as_formula(rhs))


def R(a: float, b: float, lhs: Formula, rhs: Formula) -> Release:
    """``lhs R[a,b] rhs``, the dual of until."""
    return Release(a, b, _as_formula(lhs), _as_formula(rhs))


always, eventually, until, release = G, F, U, R


def inside(name: str, region: Region) -> InRegion:
    """``in(name)`` for the given box or ball ``region``."""
    return InRegion(name, region)


class _Comparisons:
    """``expr >= o`` and friends build atoms through ``self._cmp(op, o)``."""

    def __ge__(self, o):
        return self._cmp(">=", o)

    def __gt__(self, o):
        return self._cmp(">", o)

    def __le__(self, o):
        return self._cmp("<=", o)

    def __lt__(self, o):
        return self._cmp("<", o)


@dataclass(frozen=True)
class Expr(_Comparisons):
    """A linear expression ``sum c*var + offset`` (``terms``, ``offset``); comparing it with a
    number makes an atom."""

    terms: Terms = ()
    offset: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "terms", _canon_terms(self.terms))
        object.__setattr__(self, "offset", float(self.offset))

    @staticmethod
    def _lift(x) -> "Expr":
        if isinstance(x, Expr):
            return x
        if isinstance(x, (int, float)) and not isinstance(x, bool):
            return Expr((), float(x))
        raise TypeError(f"cannot use {type(x).__name__} in a linear expression")

    def __add__(self, o):
        o = Expr._lift(o)
        return Expr(self.terms + o.terms, self.offset + o.offset)

    __radd__ = __add__

    def __neg__(self):
        return Expr(tuple((n, -c) for n, c in self.terms), -self.offset)

    def __sub__(self, o):
        return self + (-Expr._lift(o))

    def __rsub__(self, o):
        return Expr._lift(o) + (-self)

    def __mul__(self, k):
        if isinstance(k, Expr):
            if k.terms and self.terms:
                raise TypeError("product of two variables is not linear")
            k, e = (k.offset, self) if not k.terms else (self.offset, k)
            return e * k
        k = float(k)
        return Expr(tuple((n, c * k) for n, c in self.terms), self.offset * k)

    __rmul__ = __mul__

    def __truediv__(self, k):
        if isinstance(k, Expr):
            if k.terms:
                raise TypeError("division by a variable is not linear")
            k = k.offset
        return self * (1.0 / float(k))

    def _cmp(self, op: str, o):
        d = self - Expr._lift(o)  # d op 0
        return Linear(d.terms, op, -d.offset)

    def __abs__(self):
        return AbsExpr(self)

    def __str__(self) -> str:
        return terms_text(self.terms, self.offset)


@dataclass(frozen=True)
class AbsExpr(_Comparisons):
    """``abs(inner)``; compare it with a number to make an ``Abs`` atom."""

    inner: Expr

    def _cmp(self, op: str, o):
        if isinstance(o, (Expr, AbsExpr)):
            if isinstance(o, AbsExpr) or o.terms:
                raise TypeError("abs(expr) can only be compared with a constant")
            o = o.offset
        return Abs(self.inner.terms, self.inner.offset, op, float(o))


def var(name: str) -> Expr:
    """The signal component ``name`` as a linear expression."""
    return Expr(((name, 1.0),), 0.0)


def const(v: float) -> Expr:
    """The constant ``v`` as a linear expression."""
    return Expr((), float(v))


def between(e: Expr, lo: float, hi: float) -> And:
    """``lo <= e <= hi``, the same tree the parser makes from the chained comparison."""
    e = Expr._lift(e)
    return And((e >= lo, e <= hi))
