"""STL formula nodes: immutable, hashable syntax trees with static intervals.

Every node is a frozen dataclass, so formulas hash and compare structurally: they can be static
arguments to ``jax.jit`` and keys of caches. Each node checks itself when built:

- its numbers are finite float32 numbers and its intervals lie in [0, MAX_SECONDS] s;
- it nests at most ``MAX_DEPTH`` levels deep. The depth counts the operators on the longest path
  from the root to an atom, the atom included; a negated atom is one literal, as in negation
  normal form, so ``nnf`` never deepens a formula. Every recursive walk (printing, nnf,
  robustness, horizon, the tube compiler) runs far inside Python's recursion limit there.

``signal_variables`` (keyword only, default None) records the names of the signal's components,
in order, that a formula was parsed against (``parse(text, variables=...)``), so that
``robustness`` needs no ``variables=`` for it. It takes no part in equality or hashing: two
formulas that mean the same compare equal wherever they came from (the builder makes formulas
without it), and jit caches keyed by formulas are shared.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Iterable, Iterator

from .numeric import MAX_SECONDS, check_time, check_value, fmt_num
from .printer import to_text
from .regions import Ball, Box, Region

__all__ = [
    "Formula", "TrueF", "FalseF", "Linear", "Abs", "InRegion", "Not", "And", "Or", "Implies",
    "Always", "Eventually", "Until", "Release", "TRUE", "FALSE", "OPS", "MAX_DEPTH", "is_atom",
    "subformulas", "conj", "disj",
]

MAX_DEPTH = 100
OPS = (">=", ">", "<=", "<")
_FLIP = {">=": "<=", ">": "<", "<=": ">=", "<": ">"}
Terms = tuple[tuple[str, float], ...]


def _canon_terms(terms) -> Terms:
    """Merge repeated variables, drop zero coefficients, sort by name: one form per expression."""
    acc: dict[str, float] = {}
    for name, c in terms:
        if not isinstance(name, str) or not name:
            raise ValueError(f"variable names must be non-empty strings, got {name!r}")
        acc[name] = acc.get(name, 0.0) + float(c)
    out = tuple(sorted((n, c) for n, c in acc.items() if c != 0.0))
    for n, c in out:
        check_value(c, f"coefficient of {n}")
    return out


def _check_interval(a, b) -> tuple[float, float]:
    a, b = float(a), float(b)
    if not (math.isfinite(a) and math.isfinite(b)):
        raise ValueError(f"interval [{a}, {b}] must be finite")
    if a < 0:
        raise ValueError(f"interval [{fmt_num(a)}, {fmt_num(b)}]: the start must be >= 0")
    if a > b:
        raise ValueError(f"interval [{fmt_num(a)}, {fmt_num(b)}]: the start must not exceed "
                         "the end")
    check_time(b, f"interval [{fmt_num(a)}, {fmt_num(b)}]: the end")
    return a, b


def _as_formula(x) -> "Formula":
    if isinstance(x, Formula):
        return x
    if isinstance(x, bool):
        return TRUE if x else FALSE
    raise TypeError(f"expected a Formula, got {type(x).__name__}: {x!r}")


def _check_signal(names, reads: frozenset[str]) -> tuple[str, ...]:
    if isinstance(names, str):
        names = (names,)
    names = tuple(names)
    for n in names:
        if not isinstance(n, str) or not n:
            raise ValueError(f"variable names must be non-empty strings, got {n!r}")
    if len(set(names)) != len(names):
        raise ValueError(f"variables lists a name twice: {names}")
    missing = sorted(reads - set(names))
    if missing:
        raise ValueError(f"the formula reads {', '.join(missing)}, which are not among the "
                         f"variables ({', '.join(names)})")
    return names


class Formula:
    """Base class of all STL formula nodes. Use ``&``, ``|``, ``~`` and ``>>`` (implies)."""

    __slots__ = ()
    kind = ""  # the node's name, for walkers that need none of the classes (the printer)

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
    def depth(self) -> int:
        """Levels of nesting: operators from the root to the deepest atom, the atom included
        (a negated atom counts once)."""
        return 1 + max((c.depth for c in self.children), default=0)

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

    def with_variables(self, variables: Iterable[str]) -> "Formula":
        """The same formula, recording ``variables`` (the signal's component names, in order)
        for ``robustness``; they must include every variable the formula reads."""
        return replace(self, signal_variables=tuple(variables))

    def __str__(self) -> str:
        return to_text(self)


@dataclass(frozen=True, eq=True, repr=False)
class _Node(Formula):
    signal_variables: tuple[str, ...] | None = field(default=None, kw_only=True, compare=False)

    def __post_init__(self):
        # Children are complete when a parent is built, so these are O(1) and never recurse.
        if self.depth > MAX_DEPTH:
            raise ValueError(f"the formula is nested more than {MAX_DEPTH} levels deep "
                             "(the limit)")
        if self.horizon > MAX_SECONDS:
            raise ValueError(f"the formula's horizon {fmt_num(self.horizon)} s is out of range: "
                             "it must be at most 1e6 s")
        self.variables, self.regions  # noqa: B018 -- computed now, while the children's are cached
        if self.signal_variables is not None:
            object.__setattr__(self, "signal_variables",
                               _check_signal(self.signal_variables, self.variables))

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self}>"


@dataclass(frozen=True, repr=False)
class TrueF(_Node):
    """The constant true (robustness +inf)."""

    kind = "true"


@dataclass(frozen=True, repr=False)
class FalseF(_Node):
    """The constant false (robustness -inf)."""

    kind = "false"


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


def _check_op(op) -> None:
    if op not in OPS:
        raise ValueError(f"comparison must be one of {OPS}, got {op!r}")


@dataclass(frozen=True, repr=False)
class Linear(_Atom, _Node):
    """Predicate ``sum c*var  op  bound``; robustness ``lhs - bound`` (>=, >) or ``bound - lhs``.

    ``terms``: ``((name, c), ...)``; ``op``: one of OPS; ``bound``: a number.
    """

    terms: Terms
    op: str
    bound: float
    kind = "linear"

    def __post_init__(self):
        _check_op(self.op)
        object.__setattr__(self, "terms", _canon_terms(self.terms))
        object.__setattr__(self, "bound", check_value(self.bound, "comparison bound"))
        super().__post_init__()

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
    kind = "abs"

    def __post_init__(self):
        _check_op(self.op)
        object.__setattr__(self, "terms", _canon_terms(self.terms))
        object.__setattr__(self, "offset", check_value(self.offset, "abs offset"))
        object.__setattr__(self, "bound", check_value(self.bound, "comparison bound"))
        super().__post_init__()

    @cached_property
    def variables(self) -> frozenset[str]:
        return frozenset(n for n, _ in self.terms)


@dataclass(frozen=True, repr=False)
class InRegion(_Node):
    """Predicate ``x in REGION`` for a named box or ball (``name``, ``region``)."""

    name: str
    region: Region
    kind = "in"

    def __post_init__(self):
        if not isinstance(self.region, (Box, Ball)):
            raise TypeError(f"region must be a Box or Ball, got {type(self.region).__name__}")
        super().__post_init__()

    @cached_property
    def variables(self) -> frozenset[str]:
        return self.region.variables

    @cached_property
    def regions(self) -> dict[str, Region]:
        return {self.name: self.region}


@dataclass(frozen=True, repr=False)
class Not(_Node):
    """``!arg``."""

    arg: Formula
    kind = "not"

    def __post_init__(self):
        _as_formula(self.arg)
        super().__post_init__()

    @property
    def children(self):
        return (self.arg,)

    @cached_property
    def depth(self) -> int:
        return self.arg.depth + (0 if is_atom(self.arg) else 1)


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
        super().__post_init__()

    @property
    def children(self):
        return self.args


@dataclass(frozen=True, repr=False)
class And(_Nary):
    """``args[0] & args[1] & ...``."""

    _builder = "conj"
    kind = "and"


@dataclass(frozen=True, repr=False)
class Or(_Nary):
    """``args[0] | args[1] | ...``."""

    _builder = "disj"
    kind = "or"


@dataclass(frozen=True, repr=False)
class Implies(_Node):
    """``lhs -> rhs``."""

    lhs: Formula
    rhs: Formula
    kind = "implies"

    def __post_init__(self):
        _as_formula(self.lhs), _as_formula(self.rhs)
        super().__post_init__()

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
        super().__post_init__()

    @property
    def children(self):
        return (self.arg,)

    @cached_property
    def horizon(self) -> float:
        return self.b + self.arg.horizon


@dataclass(frozen=True, repr=False)
class Always(_Unary):
    """``G[a,b] arg``: arg holds at every t1 in [t+a, t+b]."""

    kind = "always"


@dataclass(frozen=True, repr=False)
class Eventually(_Unary):
    """``F[a,b] arg``: arg holds at some t1 in [t+a, t+b]."""

    kind = "eventually"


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
        super().__post_init__()

    @property
    def children(self):
        return (self.lhs, self.rhs)

    @cached_property
    def horizon(self) -> float:
        return self.b + max(self.lhs.horizon, self.rhs.horizon)


@dataclass(frozen=True, repr=False)
class Until(_Binary):
    """``lhs U[a,b] rhs``: rhs at some t1 in [t+a, t+b], lhs until then (see robustness.py for
    the two conventions)."""

    kind = "until"


@dataclass(frozen=True, repr=False)
class Release(_Binary):
    """``lhs R[a,b] rhs``, the dual of until: ``!(!lhs U[a,b] !rhs)``."""

    kind = "release"


def is_atom(f: Formula) -> bool:
    """Whether ``f`` is a predicate or a constant: a leaf of the tree."""
    return isinstance(f, (TrueF, FalseF, Linear, Abs, InRegion))


def subformulas(f: Formula) -> Iterator[Formula]:
    """All nodes of ``f``, children before parents (post-order, left to right)."""
    out: list[Formula] = []
    stack: list[tuple[Formula, bool]] = [(f, False)]
    while stack:
        node, expanded = stack.pop()
        if expanded:
            out.append(node)
            continue
        stack.append((node, True))
        stack.extend((c, False) for c in reversed(node.children))
    yield from out


def conj(*args: Formula) -> Formula:
    """Conjunction of any number of formulas ``args``, flattening nested Ands (``conj()`` is
    true)."""
    flat: list[Formula] = []
    for a in args:
        a = _as_formula(a)
        flat.extend(a.args if isinstance(a, And) else (a,))
    if not flat:
        return TRUE
    return flat[0] if len(flat) == 1 else And(tuple(flat))


def disj(*args: Formula) -> Formula:
    """Disjunction of any number of formulas ``args``, flattening nested Ors (``disj()`` is
    false)."""
    flat: list[Formula] = []
    for a in args:
        a = _as_formula(a)
        flat.extend(a.args if isinstance(a, Or) else (a,))
    if not flat:
        return FALSE
    return flat[0] if len(flat) == 1 else Or(tuple(flat))
