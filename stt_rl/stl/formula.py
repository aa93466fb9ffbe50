"""STL formulas: immutable, hashable syntax trees with static intervals.

The grammar follows the seed paper (eq. 2), extended with the derived operators:

    phi := true | false | p | !phi | phi & phi | phi | phi | phi -> phi
         | G[a,b] phi | F[a,b] phi | phi U[a,b] phi | phi R[a,b] phi

Predicates ``p`` are linear comparisons ``sum c*x  op  b`` (``Linear``), absolute values
``|sum c*x + d|  op  b`` (``Abs``) and region memberships ``in(REGION)`` (``InRegion``) for
boxes and balls. Intervals ``[a, b]`` are in seconds, with ``0 <= a <= b``.

Every node is a frozen dataclass, so formulas hash and compare structurally: they can be static
arguments to ``jax.jit`` and keys of caches.

Builder API (makes the same trees as the parser)::

    x, y = var("x"), var("y")
    phi = G(0, 35, inside("S", box(x=(0, 30), y=(0, 20)))) & F(33, 35, x >= 25)
    psi = (2 * x - y < 1) >> ~(abs(var("th")) <= 0.2)
    rho = U(0, 5, x >= 0, y >= 1) | R(0, 5, x >= 0, y >= 1)

Python's chained comparisons (``-6 <= x <= 6``) cannot build a conjunction, so atoms refuse
``bool()``; write ``(-6 <= x) & (x <= 6)`` or ``between(x, -6, 6)``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Iterator, Mapping, Union

__all__ = [
    "Formula", "TrueF", "FalseF", "Linear", "Abs", "InRegion", "Region", "Box", "Ball",
    "Not", "And", "Or", "Implies", "Always", "Eventually", "Until", "Release",
    "nnf", "Expr", "var", "const", "between", "inside", "box", "ball",
    "G", "F", "U", "R", "always", "eventually", "until", "release",
    "conj", "disj", "implies", "TRUE", "FALSE", "OPS", "is_atom", "subformulas",
]

OPS = (">=", ">", "<=", "<")
_FLIP = {">=": "<=", ">": "<", "<=": ">=", "<": ">"}
Terms = tuple[tuple[str, float], ...]


def _num(v: float) -> str:
    """Shortest text that parses back to exactly ``v`` (integers without a trailing .0)."""
    v = float(v)
    if v == 0.0:
        return "0"
    if v.is_integer() and abs(v) < 1e15:
        return str(int(v))
    return repr(v)


def _canon_terms(terms) -> Terms:
    """Merge repeated variables, drop zero coefficients, sort by name: one form per expression."""
    acc: dict[str, float] = {}
    for name, c in terms:
        if not isinstance(name, str) or not name:
            raise ValueError(f"variable names must be non-empty strings, got {name!r}")
        acc[name] = acc.get(name, 0.0) + float(c)
    out = tuple(sorted((n, c) for n, c in acc.items() if c != 0.0))
    for n, c in out:
        if not math.isfinite(c):
            raise ValueError(f"coefficient of {n} is not finite: {c}")
    return out


def _terms_str(terms: Terms, offset: float = 0.0) -> str:
    parts: list[str] = []
    for i, (name, c) in enumerate(terms):
        neg = c < 0
        mag = abs(c)
        body = name if mag == 1.0 else f"{_num(mag)}*{name}"
        if i == 0:
            parts.append(("-" if neg else "") + body)
        else:
            parts.append((" - " if neg else " + ") + body)
    if offset != 0.0 or not parts:
        if not parts:
            parts.append(_num(offset))
        else:
            parts.append((" - " if offset < 0 else " + ") + _num(abs(offset)))
    return "".join(parts)


def _check_interval(a, b) -> tuple[float, float]:
    a, b = float(a), float(b)
    if not (math.isfinite(a) and math.isfinite(b)):
        raise ValueError(f"interval [{a}, {b}] must be finite")
    if a < 0:
        raise ValueError(f"interval [{_num(a)}, {_num(b)}]: the start must be >= 0")
    if a > b:
        raise ValueError(f"interval [{_num(a)}, {_num(b)}]: the start must not exceed the end")
    return a, b


def _as_formula(x) -> "Formula":
    if isinstance(x, Formula):
        return x
    if isinstance(x, bool):
        return TRUE if x else FALSE
    raise TypeError(f"expected a Formula, got {type(x).__name__}: {x!r}")


# --------------------------------------------------------------------------- regions


@dataclass(frozen=True)
class Box:
    """Axis-aligned box ``lo_i <= x_i <= hi_i``; robustness is the signed inside-distance."""

    bounds: tuple[tuple[str, float, float], ...]

    def __post_init__(self):
        b = tuple((str(n), float(lo), float(hi)) for n, lo, hi in self.bounds)
        names = [n for n, _, _ in b]
        if not b:
            raise ValueError("a box needs at least one variable")
        if len(set(names)) != len(names):
            raise ValueError(f"box lists a variable twice: {names}")
        for n, lo, hi in b:
            if math.isnan(lo) or math.isnan(hi):
                raise ValueError(f"box bound of {n} is NaN")
            if lo > hi:
                raise ValueError(f"box is empty: {n} in [{_num(lo)}, {_num(hi)}] has lo > hi")
        object.__setattr__(self, "bounds", b)

    @property
    def variables(self) -> frozenset[str]:
        return frozenset(n for n, _, _ in self.bounds)

    def __str__(self) -> str:
        return "box(" + ", ".join(f"{n}=[{_num(lo)}, {_num(hi)}]" for n, lo, hi in self.bounds) + ")"


@dataclass(frozen=True)
class Ball:
    """Euclidean ball ``||x - c|| <= r``; robustness is ``r - ||x - c||``."""

    center: tuple[tuple[str, float], ...]
    radius: float

    def __post_init__(self):
        c = tuple((str(n), float(v)) for n, v in self.center)
        names = [n for n, _ in c]
        if not c:
            raise ValueError("a ball needs at least one variable")
        if len(set(names)) != len(names):
            raise ValueError(f"ball lists a variable twice: {names}")
        r = float(self.radius)
        if not (r >= 0 and math.isfinite(r)):
            raise ValueError(f"ball radius must be finite and >= 0, got {self.radius}")
        for n, v in c:
            if not math.isfinite(v):
                raise ValueError(f"ball center {n} = {v} is not finite")
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "radius", r)

    @property
    def variables(self) -> frozenset[str]:
        return frozenset(n for n, _ in self.center)

    def __str__(self) -> str:
        cs = ", ".join(f"{n}={_num(v)}" for n, v in self.center)
        return f"ball(center=({cs}), radius={_num(self.radius)})"


Region = Union[Box, Ball]


def box(**bounds: tuple[float, float]) -> Box:
    """``box(x=(0, 30), y=(0, 20))``."""
    return Box(tuple((n, lo, hi) for n, (lo, hi) in bounds.items()))


def ball(center: Mapping[str, float], radius: float) -> Ball:
    """``ball({"x": 5, "y": 5}, 1.0)``."""
    return Ball(tuple(center.items()), radius)


# --------------------------------------------------------------------------- formulas


class Formula:
    """Base class of all STL formula nodes. Use ``&``, ``|``, ``~`` and ``>>`` (implies)."""

    __slots__ = ()

    def __and__(self, other) -> "And":
        return conj(self, _as_formula(other))

    def __rand__(self, other) -> "And":
        return conj(_as_formula(other), self)

    def __or__(self, other) -> "Or":
        return disj(self, _as_formula(other))

    def __ror__(self, other) -> "Or":
        return disj(_as_formula(other), self)

    def __invert__(self) -> "Not":
        return Not(self)

    def __rshift__(self, other) -> "Implies":
        return Implies(self, _as_formula(other))

    @property
    def children(self) -> tuple["Formula", ...]:
        return ()

    @cached_property
    def horizon(self) -> float:
        """Seconds of signal after t = 0 that the robustness at t = 0 reads."""
        return max((c.horizon for c in self.children), default=0.0)

    @cached_property
    def variables(self) -> frozenset[str]:
        """Names of the signal components the formula reads."""
        out: frozenset[str] = frozenset()
        for c in self.children:
            out |= c.variables
        return out

    @cached_property
    def regions(self) -> dict[str, Region]:
        """The named regions the formula refers to."""
        out: dict[str, Region] = {}
        for c in self.children:
            out.update(c.regions)
        return out

    def __str__(self) -> str:
        from .printer import to_text

        return to_text(self)


@dataclass(frozen=True, eq=True, repr=False)
class _Node(Formula):
    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self}>"


@dataclass(frozen=True, repr=False)
class TrueF(_Node):
    """The constant true (robustness +inf)."""


@dataclass(frozen=True, repr=False)
class FalseF(_Node):
    """The constant false (robustness -inf)."""


TRUE = TrueF()
FALSE = FalseF()


class _Atom:
    """Mixin: atoms made by comparisons refuse bool(), so a chained comparison cannot silently
    drop half of itself."""

    def __bool__(self):
        raise TypeError(
            "an STL atom has no truth value; a chained comparison like `a <= x <= b` must be "
            "written `(a <= x) & (x <= b)` or `between(x, a, b)` in Python (the parser accepts it)"
        )


@dataclass(frozen=True, repr=False)
class Linear(_Atom, _Node):
    """Predicate ``sum c*var  op  bound``; robustness ``lhs - bound`` (>=, >) or ``bound - lhs``."""

    terms: Terms
    op: str
    bound: float

    def __post_init__(self):
        if self.op not in OPS:
            raise ValueError(f"comparison must be one of {OPS}, got {self.op!r}")
        object.__setattr__(self, "terms", _canon_terms(self.terms))
        b = float(self.bound)
        if not math.isfinite(b):
            raise ValueError(f"bound must be finite, got {self.bound}")
        object.__setattr__(self, "bound", b)

    @cached_property
    def variables(self) -> frozenset[str]:
        return frozenset(n for n, _ in self.terms)


@dataclass(frozen=True, repr=False)
class Abs(_Atom, _Node):
    """Predicate ``|sum c*var + offset|  op  bound``."""

    terms: Terms
    offset: float
    op: str
    bound: float

    def __post_init__(self):
        if self.op not in OPS:
            raise ValueError(f"comparison must be one of {OPS}, got {self.op!r}")
        object.__setattr__(self, "terms", _canon_terms(self.terms))
        for k in ("offset", "bound"):
            v = float(getattr(self, k))
            if not math.isfinite(v):
                raise ValueError(f"{k} must be finite, got {v}")
            object.__setattr__(self, k, v)

    @cached_property
    def variables(self) -> frozenset[str]:
        return frozenset(n for n, _ in self.terms)


@dataclass(frozen=True, repr=False)
class InRegion(_Node):
    """Predicate ``x in REGION`` for a named box or ball."""

    name: str
    region: Region

    def __post_init__(self):
        if not isinstance(self.region, (Box, Ball)):
            raise TypeError(f"region must be a Box or Ball, got {type(self.region).__name__}")

    @cached_property
    def variables(self) -> frozenset[str]:
        return self.region.variables

    @cached_property
    def regions(self) -> dict[str, Region]:
        return {self.name: self.region}


@dataclass(frozen=True, repr=False)
class Not(_Node):
    arg: Formula

    def __post_init__(self):
        _as_formula(self.arg)

    @property
    def children(self):
        return (self.arg,)


@dataclass(frozen=True, repr=False)
class _Nary(_Node):
    """A Boolean connective over two or more formulas (And, Or)."""

    args: tuple[Formula, ...]
    _builder = ""  # the builder that takes any number of arguments, for the error message

    def __post_init__(self):
        args = tuple(self.args)
        if len(args) < 2:
            raise ValueError(f"{type(self).__name__} needs at least two arguments "
                             f"(use {self._builder}() for any number)")
        for a in args:
            _as_formula(a)
        object.__setattr__(self, "args", args)

    @property
    def children(self):
        return self.args


@dataclass(frozen=True, repr=False)
class And(_Nary):
    _builder = "conj"


@dataclass(frozen=True, repr=False)
class Or(_Nary):
    _builder = "disj"


@dataclass(frozen=True, repr=False)
class Implies(_Node):
    lhs: Formula
    rhs: Formula

    def __post_init__(self):
        _as_formula(self.lhs), _as_formula(self.rhs)

    @property
    def children(self):
        return (self.lhs, self.rhs)


@dataclass(frozen=True, repr=False)
class _Unary(_Node):
    a: float
    b: float
    arg: Formula

    def __post_init__(self):
        a, b = _check_interval(self.a, self.b)
        object.__setattr__(self, "a", a)
        object.__setattr__(self, "b", b)
        _as_formula(self.arg)

    @property
    def children(self):
        return (self.arg,)

    @cached_property
    def horizon(self) -> float:
        return self.b + self.arg.horizon


@dataclass(frozen=True, repr=False)
class Always(_Unary):
    """``G[a,b] phi``: phi holds at every t1 in [t+a, t+b]."""


@dataclass(frozen=True, repr=False)
class Eventually(_Unary):
    """``F[a,b] phi``: phi holds at some t1 in [t+a, t+b]."""


@dataclass(frozen=True, repr=False)
class _Binary(_Node):
    a: float
    b: float
    lhs: Formula
    rhs: Formula

    def __post_init__(self):
        a, b = _check_interval(self.a, self.b)
        object.__setattr__(self, "a", a)
        object.__setattr__(self, "b", b)
        _as_formula(self.lhs), _as_formula(self.rhs)

    @property
    def children(self):
        return (self.lhs, self.rhs)

    @cached_property
    def horizon(self) -> float:
        return self.b + max(self.lhs.horizon, self.rhs.horizon)


@dataclass(frozen=True, repr=False)
class Until(_Binary):
    """``lhs U[a,b] rhs``: rhs at some t1 in [t+a, t+b], lhs until then (see robustness.py for the
    two conventions)."""


@dataclass(frozen=True, repr=False)
class Release(_Binary):
    """``lhs R[a,b] rhs``, the dual of until: ``!(!lhs U[a,b] !rhs)``."""


def is_atom(f: Formula) -> bool:
    """Predicates and constants: the leaves of the tree."""
    return isinstance(f, (TrueF, FalseF, Linear, Abs, InRegion))


def subformulas(f: Formula) -> Iterator[Formula]:
    """All nodes, children before parents."""
    for c in f.children:
        yield from subformulas(c)
    yield f


# --------------------------------------------------------------------------- builders


def conj(*args: Formula) -> Formula:
    """Conjunction of any number of formulas, flattening nested Ands (``conj()`` is true)."""
    flat: list[Formula] = []
    for a in args:
        a = _as_formula(a)
        flat.extend(a.args if isinstance(a, And) else (a,))
    if not flat:
        return TRUE
    return flat[0] if len(flat) == 1 else And(tuple(flat))


def disj(*args: Formula) -> Formula:
    """Disjunction of any number of formulas, flattening nested Ors (``disj()`` is false)."""
    flat: list[Formula] = []
    for a in args:
        a = _as_formula(a)
        flat.extend(a.args if isinstance(a, Or) else (a,))
    if not flat:
        return FALSE
    return flat[0] if len(flat) == 1 else Or(tuple(flat))


def implies(lhs: Formula, rhs: Formula) -> Implies:
    return Implies(_as_formula(lhs), _as_formula(rhs))


def G(a: float, b: float, phi: Formula) -> Always:
    """Always on [a, b]."""
    return Always(a, b, _as_formula(phi))


def F(a: float, b: float, phi: Formula) -> Eventually:
    """Eventually on [a, b]."""
    return Eventually(a, b, _as_formula(phi))


def U(a: float, b: float, lhs: Formula, rhs: Formula) -> Until:
    """``lhs U[a,b] rhs``."""
    return Until(a, b, _as_formula(lhs), _as_formula(rhs))


def R(a: float, b: float, lhs: Formula, rhs: Formula) -> Release:
    """``lhs R[a,b] rhs``."""
    return Release(a, b, _as_formula(lhs), _as_formula(rhs))


always, eventually, until, release = G, F, U, R


def inside(name: str, region: Region) -> InRegion:
    """``in(name)`` for the given box or ball."""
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
    """A linear expression ``sum c*var + offset``; comparing it with a number makes an atom."""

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
        return _terms_str(self.terms, self.offset)


@dataclass(frozen=True)
class AbsExpr(_Comparisons):
    """``abs(expr)``; compare it with a number to make an ``Abs`` atom."""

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
    return Expr((), float(v))


def between(e: Expr, lo: float, hi: float) -> And:
    """``lo <= e <= hi``, the same tree the parser makes from the chained comparison."""
    e = Expr._lift(e)
    return And((e >= lo, e <= hi))


# --------------------------------------------------------------------------- normal form


def nnf(f: Formula) -> Formula:
    """Negation normal form: push every negation down to the atoms (``Not`` wraps only atoms)
    and rewrite ``->`` as ``|``. Robustness is unchanged, node for node."""
    return _nnf(f, False)


def _nnf(f: Formula, neg: bool) -> Formula:
    if isinstance(f, TrueF):
        return FALSE if neg else f
    if isinstance(f, FalseF):
        return TRUE if neg else f
    if is_atom(f):
        return Not(f) if neg else f
    if isinstance(f, Not):
        return _nnf(f.arg, not neg)
    if isinstance(f, (And, Or)):
        args = tuple(_nnf(a, neg) for a in f.args)
        return (Or if isinstance(f, And) == neg else And)(args)
    if isinstance(f, Implies):
        # a -> b == !a | b;  !(a -> b) == a & !b
        if neg:
            return And((_nnf(f.lhs, False), _nnf(f.rhs, True)))
        return Or((_nnf(f.lhs, True), _nnf(f.rhs, False)))
    if isinstance(f, Always):
        return (Eventually if neg else Always)(f.a, f.b, _nnf(f.arg, neg))
    if isinstance(f, Eventually):
        return (Always if neg else Eventually)(f.a, f.b, _nnf(f.arg, neg))
    if isinstance(f, Until):
        return (Release if neg else Until)(f.a, f.b, _nnf(f.lhs, neg), _nnf(f.rhs, neg))
    if isinstance(f, Release):
        return (Until if neg else Release)(f.a, f.b, _nnf(f.lhs, neg), _nnf(f.rhs, neg))
    raise TypeError(f"not a formula: {f!r}")
