"""Constant formulas: whether a formula holds on every signal, or on none, by folding ``true``
and ``false`` through it.

    constant_value(parse("G[0,1] (x >= 1) -> true"))   # True: it holds whatever the signal
    constant_value(parse("F[0,2] false & x >= 1"))     # False: no signal satisfies it
    constant_value(parse("F[0,2] x >= 1"))             # None: it depends on the signal

A formula whose value is constant has robustness +inf (or -inf) on every signal, so a tube, a
reward and a trained controller have nothing to do. The usual cause is precedence: ``->`` binds
loosest, so ``a & b -> true`` is ``(a & b) -> true``. The folding is exact for the Boolean
connectives and for G and F (their windows are never empty), and conservative for U and R: it
returns None where the value would depend on the until convention.
"""
from __future__ import annotations

import sys

from .errors import SpecError
from .nodes import (Always, And, Eventually, FalseF, Formula, Implies, Not, Or, Release, TrueF,
                    Until)

__all__ = ["constant_value", "check_constant"]


def constant_value(f: Formula) -> bool | None:
    """True if ``f`` holds on every signal, False if on none, None if that depends on the signal
    (every atom is taken to depend on it)."""
    if isinstance(f, TrueF):
        return True
    if isinstance(f, FalseF):
        return False
    if isinstance(f, Not):
        v = constant_value(f.arg)
        return None if v is None else not v
    if isinstance(f, (And, Or)):
        vals = [constant_value(a) for a in f.args]
        stop = isinstance(f, Or)  # the value that decides: true for Or, false for And
        if stop in vals:
            return stop
        return (not stop) if all(v is (not stop) for v in vals) else None
    if isinstance(f, Implies):
        lhs, rhs = constant_value(f.lhs), constant_value(f.rhs)
        if lhs is False or rhs is True:
            return True
        return False if (lhs is True and rhs is False) else None
    if isinstance(f, (Always, Eventually)):
        return constant_value(f.arg)  # a window [a, b] with a <= b always holds a sample
    if isinstance(f, Until):
        lhs, rhs = constant_value(f.lhs), constant_value(f.rhs)
        if rhs is False:
            return False  # no t1 where rhs holds
        return True if (rhs is True and lhs is True) else None
    if isinstance(f, Release):
        lhs, rhs = constant_value(f.lhs), constant_value(f.rhs)
        if rhs is True:
            return True  # rhs holds throughout
        return False if (rhs is False and lhs is False) else None
    return None  # an atom


def check_constant(spec, note=None) -> None:
    """A ``SpecError`` (key spec.formula) where the spec's formula holds on no signal; a line to
    ``note`` (default: stderr) where it holds on every signal, since that leaves nothing to
    satisfy."""
    v = constant_value(spec.formula)
    if v is False:
        raise SpecError("the formula holds on no signal: with true and false folded through it, it is "
                        "false", key="spec.formula", path=spec.source)
    if v is True:
        print("note: the formula holds on every signal (with true and false folded through it, it is "
              "true), so there is nothing to satisfy; check the operators' precedence: -> binds "
              "loosest, so 'a & b -> c' is '(a & b) -> c'", file=note or sys.stderr)
