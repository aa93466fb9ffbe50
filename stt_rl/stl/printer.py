"""Formula -> text that ``parse`` reads back to an equal formula (given the same regions).

Parentheses are added exactly where the parser's precedence needs them (see parser.py); atoms
under ``!``, ``G`` and ``F`` are parenthesised too, for the reader.
"""
from __future__ import annotations

from .formula import (
    Abs, Always, And, Eventually, FalseF, Formula, Implies, InRegion, Linear, Not, Or, Release,
    TrueF, Until, _num, _terms_str,
)

__all__ = ["to_text"]

# Binding strength, loosest first; a child is parenthesised when weaker than its slot needs.
_IMPLIES, _OR, _AND, _UNTIL, _UNARY, _ATOM = range(6)


def _level(f: Formula) -> int:
    if isinstance(f, Implies):
        return _IMPLIES
    if isinstance(f, Or):
        return _OR
    if isinstance(f, And):
        return _AND
    if isinstance(f, (Until, Release)):
        return _UNTIL
    if isinstance(f, (Not, Always, Eventually)):
        return _UNARY
    return _ATOM


def _wrap(f: Formula, need: int, comparisons_too: bool = False) -> str:
    s = to_text(f)
    if _level(f) < need or (comparisons_too and isinstance(f, (Linear, Abs))):
        return f"({s})"
    return s


def _interval(a: float, b: float) -> str:
    return f"[{_num(a)},{_num(b)}]"


def to_text(f: Formula) -> str:
    """The formula in the spec language."""
    if isinstance(f, TrueF):
        return "true"
    if isinstance(f, FalseF):
        return "false"
    if isinstance(f, Linear):
        return f"{_terms_str(f.terms)} {f.op} {_num(f.bound)}"
    if isinstance(f, Abs):
        return f"abs({_terms_str(f.terms, f.offset)}) {f.op} {_num(f.bound)}"
    if isinstance(f, InRegion):
        return f"in({f.name})"
    if isinstance(f, Not):
        return "!" + _wrap(f.arg, _UNARY, True)
    if isinstance(f, Always):
        return f"G{_interval(f.a, f.b)} " + _wrap(f.arg, _UNARY, True)
    if isinstance(f, Eventually):
        return f"F{_interval(f.a, f.b)} " + _wrap(f.arg, _UNARY, True)
    if isinstance(f, (Until, Release)):
        op = "U" if isinstance(f, Until) else "R"
        # Left-associative: the left operand may itself be an until, the right one may not.
        return (f"{_wrap(f.lhs, _UNTIL, True)} {op}{_interval(f.a, f.b)} "
                f"{_wrap(f.rhs, _UNARY, True)}")
    if isinstance(f, And):
        return " & ".join(_wrap(a, _AND + 1) for a in f.args)
    if isinstance(f, Or):
        return " | ".join(_wrap(a, _OR + 1) for a in f.args)
    if isinstance(f, Implies):
        # Right-associative: a -> (b -> c) prints bare, (a -> b) -> c keeps its parentheses.
        return f"{_wrap(f.lhs, _IMPLIES + 1)} -> {_wrap(f.rhs, _IMPLIES)}"
    raise TypeError(f"not a formula: {f!r}")
