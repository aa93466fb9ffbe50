"""Formula -> text that ``parse`` reads back to an equal formula (given the same regions).

Parentheses are added exactly where the parser's precedence needs them (see parser.py); atoms
under ``!``, ``G`` and ``F`` are parenthesised too, for the reader. The printer dispatches on
each node's ``kind``, so it needs none of the node classes (they print themselves through it).
At most one pair of parentheses is added per level of the tree, so the text of a formula within
the depth limit parses back within the parser's nesting limit.
"""
from __future__ import annotations

from .numeric import fmt_num

__all__ = ["to_text", "terms_text"]

# Binding strength, loosest first; a child is parenthesised when weaker than its slot needs.
_IMPLIES, _OR, _AND, _UNTIL, _UNARY, _ATOM = range(6)
_LEVEL = {"implies": _IMPLIES, "or": _OR, "and": _AND, "until": _UNTIL, "release": _UNTIL,
          "not": _UNARY, "always": _UNARY, "eventually": _UNARY}


def terms_text(terms, offset: float = 0.0) -> str:
    """``sum c*var + offset`` as text: ``terms`` is ``((name, c), ...)``."""
    parts: list[str] = []
    for i, (name, c) in enumerate(terms):
        neg = c < 0
        mag = abs(c)
        body = name if mag == 1.0 else f"{fmt_num(mag)}*{name}"
        if i == 0:
            parts.append(("-" if neg else "") + body)
        else:
            parts.append((" - " if neg else " + ") + body)
    if offset != 0.0 or not parts:
        if not parts:
            parts.append(fmt_num(offset))
        else:
            parts.append((" - " if offset < 0 else " + ") + fmt_num(abs(offset)))
    return "".join(parts)


def _wrap(f, need: int, comparisons_too: bool = False) -> str:
    s = to_text(f)
    if _LEVEL.get(f.kind, _ATOM) < need or (comparisons_too and f.kind in ("linear", "abs")):
        return f"({s})"
    return s


def _interval(a: float, b: float) -> str:
    return f"[{fmt_num(a)},{fmt_num(b)}]"


def to_text(f) -> str:
    """The formula ``f`` in the spec language."""
    k = getattr(f, "kind", None)
    if k == "true":
        return "true"
    if k == "false":
        return "false"
    if k == "linear":
        return f"{terms_text(f.terms)} {f.op} {fmt_num(f.bound)}"
    if k == "abs":
        return f"abs({terms_text(f.terms, f.offset)}) {f.op} {fmt_num(f.bound)}"
    if k == "in":
        return f"in({f.name})"
    if k == "not":
        return "!" + _wrap(f.arg, _UNARY, True)
    if k in ("always", "eventually"):
        return f"{'G' if k == 'always' else 'F'}{_interval(f.a, f.b)} " + _wrap(f.arg, _UNARY, True)
    if k in ("until", "release"):
        op = "U" if k == "until" else "R"
        # Left-associative: the left operand may itself be an until, the right one may not.
        return (f"{_wrap(f.lhs, _UNTIL, True)} {op}{_interval(f.a, f.b)} "
                f"{_wrap(f.rhs, _UNARY, True)}")
    if k == "and":
        return " & ".join(_wrap(a, _AND + 1) for a in f.args)
    if k == "or":
        return " | ".join(_wrap(a, _OR + 1) for a in f.args)
    if k == "implies":
        # Right-associative: a -> (b -> c) prints bare, (a -> b) -> c keeps its parentheses.
        return f"{_wrap(f.lhs, _IMPLIES + 1)} -> {_wrap(f.rhs, _IMPLIES)}"
    raise TypeError(f"not a formula: {f!r}")
