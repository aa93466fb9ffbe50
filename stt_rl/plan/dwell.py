"""A stronger spec to plan for: every eventuality met early in its window and held for a while.

    strong = dwell_spec(spec, delta=0.1, slack=0.5)
    # F[a,b] phi  ->  F[a, b - slack (b - a) - delta] G[0, delta] phi

A reference that satisfies F[a,b] phi at a single sample in the window's last step -- it
crosses a goal that the system cannot hold, just in time -- leaves a policy no slack: tracking
it a little late or a little off the crossing misses the goal, and the certified tube around it
must squeeze the whole crossing into that one sample. Planning for the stronger version makes
the reference meet phi on consecutive samples (``delta``) and before the last ``slack`` share of
the window, so a policy that lags it still meets the spec itself.

``dwell`` rewrites the formula in negation normal form: every F[a,b] phi with b - a >= delta
becomes F[a, max(a, b - slack (b - a) - delta)] G[0, delta] phi (windows shorter than delta are
kept). The result implies the original (at every t its robustness is no larger), so a tube
certified for it satisfies the original; the caller certifies the tube for the original spec
again with ``tubes.verify``.
"""
from __future__ import annotations

import dataclasses

from stt_rl.stl.formula import Always, And, Eventually, Not, Or, Release, Until, is_atom, nnf

__all__ = ["dwell", "dwell_spec"]


def dwell(formula, delta: float, slack: float = 0.0):
    """``formula`` with each eventuality F[a,b] phi (negation normal form) that spans at least
    ``delta`` seconds made F[a, max(a, b - slack (b - a) - delta)] G[0, delta] phi (module doc);
    ``slack`` in [0, 1)."""
    if not delta > 0:
        raise ValueError(f"dwell: delta must be positive, got {delta!r}")
    if not 0.0 <= slack < 1.0:
        raise ValueError(f"dwell: slack must be in [0, 1), got {slack!r}")

    def walk(f):
        if is_atom(f) or isinstance(f, Not):  # in negation normal form, Not wraps only atoms
            return f
        if isinstance(f, (And, Or)):
            return type(f)(tuple(walk(a) for a in f.args))
        if isinstance(f, Eventually):
            arg = walk(f.arg)
            if f.b - f.a >= delta - 1e-9:
                end = round(f.b - slack * (f.b - f.a) - delta, 9)
                return Eventually(f.a, max(f.a, end), Always(0.0, delta, arg))
            return Eventually(f.a, f.b, arg)
        if isinstance(f, Always):
            return Always(f.a, f.b, walk(f.arg))
        if isinstance(f, (Until, Release)):
            return type(f)(f.a, f.b, walk(f.lhs), walk(f.rhs))
        return f  # true, false

    g = walk(nnf(formula))
    if getattr(formula, "signal_variables", None) is not None:
        g = g.with_variables(formula.signal_variables)
    return g


def dwell_spec(spec, delta: float, slack: float = 0.0):
    """``spec`` (a ``Spec``) with its formula made ``dwell(formula, delta, slack)``; its text
    names the rewrite."""
    f = dwell(spec.formula, delta, slack)
    return dataclasses.replace(spec, formula=f, text=f"{f}  (dwell {delta:g} s, slack {slack:g}, of: "
                                                      f"{spec.text or spec.formula})")
