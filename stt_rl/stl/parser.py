"""The spec language: text -> Formula.

Syntax (symbolic and word forms are the same operator; intervals in seconds)::

    G[a,b] phi      always[a,b] phi
    F[a,b] phi      eventually[a,b] phi
    phi U[a,b] psi  phi until[a,b] psi
    phi R[a,b] psi  phi release[a,b] psi
    !phi            not phi
    phi & psi       phi and psi
    phi | psi       phi or psi
    phi -> psi      phi implies psi
    true  false

Atoms: linear comparisons ``x >= 16``, ``0.5*x - y < 2``, chained ``-6 <= x <= 6`` (one
direction only; it makes the conjunction of the two comparisons), ``abs(theta) <= pi/12``,
and region membership ``in(REGION)``. Numbers: ``3``, ``-1.5``, ``1e-3``, ``pi``, ``15 deg``
(degrees to radians), and constant arithmetic with ``+ - * /`` and parentheses.

Precedence, tightest first:

    1. ``!`` / ``not``                       (prefix)
    2. ``G[a,b]`` ``F[a,b]`` and words       (prefix; the operand is the following unary
                                              expression, so ``G[0,1] p & q`` is ``(G[0,1] p) & q``)
    3. ``U[a,b]`` ``R[a,b]`` and words       (binary, left-associative)
    4. ``&`` / ``and``                        (n-ary)
    5. ``|`` / ``or``                         (n-ary)
    6. ``->`` / ``implies``                   (right-associative)

Comparisons bind tighter than all of these, so ``!x >= 3`` is ``!(x >= 3)``. Reserved words
cannot be variable names: G F U R always eventually until release not and or implies true false
in abs pi.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Iterable, Mapping

from .errors import SpecError
from .formula import (
    Abs, Always, And, Eventually, FALSE, Formula, Implies, InRegion, Linear, Not, Or, Region,
    Release, TRUE, Until, _FLIP, _num,
)

__all__ = ["parse", "RESERVED"]

RESERVED = frozenset(
    "G F U R always eventually until release not and or implies true false in abs pi".split()
)
_WORD_OPS = {"not": "!", "and": "&", "or": "|", "implies": "->", "always": "G",
             "eventually": "F", "until": "U", "release": "R"}

_TOKEN = re.compile(
    r"""
    (?P<ws>[ \t\r\n]+)
  | (?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)
  | (?P<id>[A-Za-z_][A-Za-z0-9_]*)
  | (?P<op>->|>=|<=|==|!=|&&|\|\||[<>!&|()\[\],+\-*/~=])
    """,
    re.VERBOSE,
)


@dataclass(frozen=True)
class _Tok:
    kind: str   # num, id, op, eof
    text: str
    pos: int    # offset into the text
    raw: str = ""  # the source spelling (word operators become their symbol in .text)

    def describe(self) -> str:
        if self.kind == "eof":
            return "end of input"
        return f"'{self.text}'"


def _tokenize(text: str) -> list[_Tok]:
    toks: list[_Tok] = []
    i = 0
    while i < len(text):
        m = _TOKEN.match(text, i)
        if m is None:
            raise _error(text, i, f"unexpected character {text[i]!r}")
        kind = m.lastgroup
        if kind != "ws":
            t = m.group()
            if kind == "op" and t in ("&&", "||"):
                t = t[0]
            if kind == "id" and t in _WORD_OPS:
                kind, t = "op", _WORD_OPS[t]
            elif kind == "id" and t in ("G", "F", "U", "R"):
                kind = "op"
            toks.append(_Tok(kind, t, i, m.group()))
        i = m.end()
    toks.append(_Tok("eof", "", len(text)))
    return toks


def _line_col(text: str, pos: int) -> tuple[int, int, str]:
    line = text.count("\n", 0, pos) + 1
    start = text.rfind("\n", 0, pos) + 1
    end = text.find("\n", pos)
    return line, pos - start + 1, text[start: end if end >= 0 else len(text)]


def _error(text: str, pos: int, message: str) -> SpecError:
    line, col, snippet = _line_col(text, pos)
    err = SpecError(message, line=line, col=col, snippet=snippet)
    err.pos = pos  # offset into the formula text, for mapping into a file
    return err


class _Lin:
    """A linear expression during parsing: terms and a constant."""

    __slots__ = ("terms", "const")

    def __init__(self, terms: dict[str, float] | None = None, const: float = 0.0):
        self.terms = dict(terms or {})
        self.const = float(const)

    def is_const(self) -> bool:
        return not any(c != 0.0 for c in self.terms.values())

    def add(self, o: "_Lin", sign: float) -> "_Lin":
        t = dict(self.terms)
        for n, c in o.terms.items():
            t[n] = t.get(n, 0.0) + sign * c
        return _Lin(t, self.const + sign * o.const)

    def scale(self, k: float) -> "_Lin":
        return _Lin({n: c * k for n, c in self.terms.items()}, self.const * k)


class _AbsVal:
    __slots__ = ("inner",)

    def __init__(self, inner: _Lin):
        self.inner = inner


class _Parser:
    def __init__(self, text: str, variables, regions):
        self.text = text
        self.toks = _tokenize(text)
        self.i = 0
        self.variables = None if variables is None else tuple(variables)
        self.regions = dict(regions or {})

    # -- helpers
    @property
    def tok(self) -> _Tok:
        return self.toks[self.i]

    def peek(self, k: int = 1) -> _Tok:
        return self.toks[min(self.i + k, len(self.toks) - 1)]

    def at(self, *texts: str) -> bool:
        return self.tok.kind == "op" and self.tok.text in texts

    def fail(self, expected: str, tok: _Tok | None = None) -> SpecError:
        tok = tok or self.tok
        return _error(self.text, tok.pos, f"expected {expected}, found {tok.describe()}")

    def expect(self, text: str, what: str | None = None) -> _Tok:
        if not self.at(text):
            raise self.fail(what or f"'{text}'")
        t = self.tok
        self.i += 1
        return t

    # -- grammar
    def parse(self) -> Formula:
        if self.tok.kind == "eof":
            raise self.fail("a formula")
        f = self.implies()
        if self.tok.kind != "eof":
            if self.at(")"):
                raise _error(self.text, self.tok.pos, "unbalanced ')': no '(' to close")
            raise self.fail("an operator (& | -> U R) or end of input")
        return f

    def implies(self) -> Formula:
        lhs = self.disj()
        if self.at("->"):
            self.i += 1
            return Implies(lhs, self.implies())
        return lhs

    def disj(self) -> Formula:
        args = [self.conj()]
        while self.at("|"):
            self.i += 1
            args.append(self.conj())
        return args[0] if len(args) == 1 else Or(tuple(args))

    def conj(self) -> Formula:
        args = [self.until()]
        while self.at("&"):
            self.i += 1
            args.append(self.until())
        return args[0] if len(args) == 1 else And(tuple(args))

    def until(self) -> Formula:
        lhs = self.unary()
        while self.at("U", "R"):
            op = self.tok.text
            self.i += 1
            a, b = self.interval(op)
            rhs = self.unary()
            lhs = (Until if op == "U" else Release)(a, b, lhs, rhs)
        return lhs

    def unary(self) -> Formula:
        if self.at("!", "~"):
            self.i += 1
            return Not(self.unary())
        if self.at("G", "F"):
            op = self.tok.text
            self.i += 1
            a, b = self.interval(op)
            return (Always if op == "G" else Eventually)(a, b, self.unary())
        return self.primary()

    def interval(self, op: str) -> tuple[float, float]:
        if not self.at("["):
            raise self.fail(f"an interval '[a,b]' after '{op}'")
        start = self.tok
        self.i += 1
        a = self.number("the start of the interval")
        self.expect(",", "',' between the two ends of the interval")
        b = self.number("the end of the interval")
        self.expect("]", "']' to close the interval")
        if a < 0:
            raise _error(self.text, start.pos,
                         f"interval [{_num(a)},{_num(b)}]: the start must be >= 0")
        if a > b:
            raise _error(self.text, start.pos,
                         f"interval [{_num(a)},{_num(b)}]: the start must not exceed the end (a <= b)")
        return a, b

    def number(self, what: str) -> float:
        tok = self.tok
        if tok.kind == "eof" or self.at(",", "]", ")"):
            raise self.fail(f"a number for {what}")
        e = self.arith()
        if not isinstance(e, _Lin) or not e.is_const():
            raise _error(self.text, tok.pos, f"expected a number for {what}, found an expression "
                                             "with variables")
        if not math.isfinite(e.const):
            raise _error(self.text, tok.pos, f"{what} must be finite")
        return e.const

    def primary(self) -> Formula:
        tok = self.tok
        if tok.kind == "id" and tok.text == "true":
            self.i += 1
            return TRUE
        if tok.kind == "id" and tok.text == "false":
            self.i += 1
            return FALSE
        if tok.kind == "id" and tok.text == "in":
            return self.region()
        if self.at("("):
            return self.paren()
        if tok.kind in ("num", "id") or self.at("-", "+"):
            return self.comparison()
        if tok.kind == "eof":
            raise self.fail("a formula")
        raise self.fail("a formula (an atom, '(', '!', G, F, true or false)")

    def paren(self) -> Formula:
        """'(' is a parenthesised formula or the start of a comparison like ``(x + y) / 2 >= 1``.
        Try the formula first; fall back to the comparison; report whichever got further."""
        start = self.i
        open_tok = self.tok
        try:
            self.i += 1
            f = self.implies()
            if not self.at(")"):
                raise self.fail(f"')' to close the '(' at column {self._col(open_tok)}")
            self.i += 1
            if not (self.at("+", "-", "*", "/") or self._at_cmp()):
                return f
            err_formula = None
        except SpecError as e:
            err_formula = e
        self.i = start
        try:
            return self.comparison()
        except SpecError as e:
            if err_formula is None or getattr(e, "pos", 0) >= getattr(err_formula, "pos", 0):
                raise
            raise err_formula from None

    def _col(self, tok: _Tok) -> int:
        return _line_col(self.text, tok.pos)[1]

    def _at_cmp(self) -> bool:
        return self.at(">=", ">", "<=", "<", "==", "!=", "=")

    def region(self) -> Formula:
        self.i += 1
        self.expect("(", "'(' after 'in'")
        tok = self.tok
        # Any identifier names a region here, keywords included (CASES.md has a region G).
        name = tok.raw
        if tok.kind == "eof" or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
            raise self.fail("a region name")
        if name not in self.regions:
            known = ", ".join(sorted(self.regions)) or "none are defined"
            raise _error(self.text, tok.pos, f"unknown region '{name}' (regions: {known})")
        self.i += 1
        self.expect(")", "')' to close 'in('")
        return InRegion(name, self.regions[name])

    def comparison(self) -> Formula:
        first = self.tok
        lhs = self.arith()
        if not self._at_cmp():
            if isinstance(lhs, _Lin) and lhs.is_const() and first.kind == "num":
                raise self.fail("a comparison operator (>=, >, <=, <) after the number")
            raise self.fail("a comparison operator (>=, >, <=, <)")
        atoms = []
        ops = []
        while self._at_cmp():
            optok = self.tok
            if optok.text in ("==", "!=", "="):
                raise _error(self.text, optok.pos, f"'{optok.text}' is not supported: expected "
                                                   "one of >=, >, <=, <")
            self.i += 1
            rhs = self.arith()
            ops.append(optok)
            atoms.append(self.atom(lhs, optok, rhs))
            lhs = rhs
        if len(ops) > 2:
            raise _error(self.text, ops[2].pos, "a chained comparison has at most two operators")
        if len(ops) == 2 and (ops[0].text[0] != ops[1].text[0]):
            raise _error(self.text, ops[1].pos,
                         f"a chained comparison must go one way (found '{ops[0].text}' then "
                         f"'{ops[1].text}')")
        return atoms[0] if len(atoms) == 1 else And(tuple(atoms))

    def atom(self, lhs, optok: _Tok, rhs) -> Formula:
        op = optok.text
        if isinstance(lhs, _AbsVal) or isinstance(rhs, _AbsVal):
            if isinstance(lhs, _AbsVal) and isinstance(rhs, _AbsVal):
                raise _error(self.text, optok.pos, "abs(...) can only be compared with a constant")
            if isinstance(rhs, _AbsVal):
                lhs, rhs, op = rhs, lhs, _FLIP[op]
            if not rhs.is_const():
                raise _error(self.text, optok.pos, "abs(...) can only be compared with a constant")
            inner = lhs.inner
            return Abs(tuple(inner.terms.items()), inner.const, op, rhs.const)
        if lhs.is_const() and not rhs.is_const():
            lhs, rhs, op = rhs, lhs, _FLIP[op]  # keep the variables on the left: -6 <= x is x >= -6
        d = lhs.add(rhs, -1.0)  # d op 0
        if not math.isfinite(d.const):
            raise _error(self.text, optok.pos, "comparison bound is not finite")
        return Linear(tuple(d.terms.items()), op, -d.const)

    # -- constant and linear arithmetic
    def arith(self):
        e = self.term()
        while self.at("+", "-"):
            optok = self.tok
            sign = 1.0 if optok.text == "+" else -1.0
            self.i += 1
            rhs = self.term()
            if isinstance(e, _AbsVal) or isinstance(rhs, _AbsVal):
                raise _error(self.text, optok.pos, "abs(...) cannot be added to; compare it with "
                                                   "a constant")
            e = e.add(rhs, sign)
        return e

    def term(self):
        e = self.factor()
        while self.at("*", "/"):
            optok = self.tok
            self.i += 1
            rhs = self.factor()
            if isinstance(e, _AbsVal) or isinstance(rhs, _AbsVal):
                raise _error(self.text, optok.pos, "abs(...) cannot be scaled; compare it with a "
                                                   "constant")
            if optok.text == "*":
                if not e.is_const() and not rhs.is_const():
                    raise _error(self.text, optok.pos, "product of two variables is not linear")
                e = rhs.scale(e.const) if e.is_const() else e.scale(rhs.const)
            else:
                if not rhs.is_const():
                    raise _error(self.text, optok.pos, "division by a variable is not linear")
                if rhs.const == 0.0:
                    raise _error(self.text, optok.pos, "division by zero")
                e = e.scale(1.0 / rhs.const)
        return e

    def factor(self):
        tok = self.tok
        if self.at("-"):
            self.i += 1
            e = self.factor()
            if isinstance(e, _AbsVal):
                raise _error(self.text, tok.pos, "abs(...) cannot be negated; compare it with a "
                                                 "constant")
            return e.scale(-1.0)
        if self.at("+"):
            self.i += 1
            return self.factor()
        if tok.kind == "num":
            self.i += 1
            v = float(tok.text)
            if self.tok.kind == "id" and self.tok.text == "deg":
                self.i += 1
                v = math.radians(v)
            return _Lin({}, v)
        if tok.kind == "id":
            if tok.text == "pi":
                self.i += 1
                return _Lin({}, math.pi)
            if tok.text == "abs":
                self.i += 1
                open_tok = self.expect("(", "'(' after 'abs'")
                inner = self.arith()
                if isinstance(inner, _AbsVal):
                    raise _error(self.text, open_tok.pos + 1, "nested abs(...) is not linear")
                self.expect(")", f"')' to close 'abs(' at column {self._col(open_tok)}")
                return _AbsVal(inner)
            if tok.text in RESERVED:
                raise _error(self.text, tok.pos,
                             f"expected a number or a variable, found the keyword '{tok.text}'")
            if self.variables is not None and tok.text not in self.variables:
                known = ", ".join(self.variables) or "none"
                raise _error(self.text, tok.pos,
                             f"unknown variable '{tok.text}' (variables: {known})")
            self.i += 1
            return _Lin({tok.text: 1.0})
        if self.at("("):
            self.i += 1
            e = self.arith()
            self.expect(")", f"')' to close the '(' at column {self._col(tok)}")
            return e
        if tok.kind == "eof":
            raise self.fail("a number or a variable")
        raise self.fail("a number or a variable")


def parse(text: str, variables: Iterable[str] | None = None,
          regions: Mapping[str, Region] | None = None) -> Formula:
    """Parse a formula of the spec language.

    ``variables``: the allowed variable names (None allows any name that is not reserved).
    ``regions``: name -> Box/Ball for ``in(NAME)``. Raises ``SpecError`` (a ValueError) with
    ``.line``, ``.col`` and what was expected.
    """
    if not isinstance(text, str):
        raise TypeError(f"formula text must be a str, got {type(text).__name__}")
    return _Parser(text, variables, regions).parse()
