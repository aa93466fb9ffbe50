"""Negation normal form: negations pushed down to the atoms, implications rewritten."""
from __future__ import annotations

from .nodes import (
    FALSE, TRUE, Always, And, Eventually, FalseF, Formula, Implies, Not, Or, Release, TrueF,
    Until, is_atom,
)

__all__ = ["nnf"]


def nnf(f: Formula) -> Formula:
    """Negation normal form of ``f``: every negation pushed down to the atoms (``Not`` wraps
    only atoms) and ``->`` rewritten as ``|``. Robustness is unchanged, node for node, the depth
    never grows, and the variables ``f`` records (``signal_variables``) are kept."""
    g = _nnf(f, False)
    if getattr(f, "signal_variables", None) is not None:
        g = g.with_variables(f.signal_variables)
    return g


def _nnf(f: Formula, neg: bool) -> Formula:
    if isinstance(f, TrueF):
        return FALSE if neg else TRUE
    if isinstance(f, FalseF):
        return TRUE if neg else FALSE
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
