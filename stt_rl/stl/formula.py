"""STL formulas: immutable, hashable syntax trees with static intervals (one import for all).

The grammar follows the seed paper (eq. 2), extended with the derived operators:

    phi := true | false | p | !phi | phi & phi | phi | phi | phi -> phi
         | G[a,b] phi | F[a,b] phi | phi U[a,b] phi | phi R[a,b] phi

Predicates ``p`` are linear comparisons ``sum c*x  op  b`` (``Linear``), absolute values
``|sum c*x + d|  op  b`` (``Abs``) and region memberships ``in(REGION)`` (``InRegion``) for
boxes and balls. Intervals ``[a, b]`` are in seconds, with ``0 <= a <= b``.

The pieces live in their own modules, and this one gathers their names:

- ``nodes``: the node dataclasses, the depth limit, ``conj``/``disj``, ``subformulas``;
- ``regions``: ``Box``, ``Ball`` and their TOML form;
- ``builder``: ``var``, ``G``, ``F``, ... (Python expressions that make the parser's trees);
- ``nnf``: negation normal form;
- ``numeric``: the range of numbers and times, and their shortest text.
"""
from __future__ import annotations

from .builder import (
    AbsExpr, Expr, F, G, R, U, always, between, const, eventually, implies, inside, release,
    until, var,
)
from .nnf import nnf
from .nodes import (
    FALSE, MAX_DEPTH, OPS, TRUE, Abs, Always, And, Eventually, FalseF, Formula, Implies,
    InRegion, Linear, Not, Or, Release, TrueF, Until, _FLIP, conj, disj, is_atom, subformulas,
)  # _FLIP, _num and _terms_str: the names older importers of this module use
from .numeric import FLOAT32_MAX, MAX_SECONDS
from .numeric import fmt_num as _num  # noqa: F401
from .printer import terms_text as _terms_str  # noqa: F401
from .regions import Ball, Box, Region, ball, box

__all__ = [
    "Formula", "TrueF", "FalseF", "Linear", "Abs", "InRegion", "Region", "Box", "Ball",
    "Not", "And", "Or", "Implies", "Always", "Eventually", "Until", "Release",
    "nnf", "Expr", "AbsExpr", "var", "const", "between", "inside", "box", "ball",
    "G", "F", "U", "R", "always", "eventually", "until", "release",
    "conj", "disj", "implies", "TRUE", "FALSE", "OPS", "is_atom", "subformulas",
    "MAX_DEPTH", "MAX_SECONDS", "FLOAT32_MAX",
]
