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

Intervals are ``[a,b]`` or rtamt's ``[a:b]``, and each end may carry rtamt's time units
``s``, ``ms``, ``us``, ``ns`` (``G[0:500ms]`` is ``G[0,0.5]``); without a unit it is seconds.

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

Comparisons bind tighter than all of these, so ``!x >= 3`` is ``!(x >= 3)``. Reserved words:
``names.RESERVED``, and inf, infinity, nan in any case. Limits (docs/spec_language.md): at most
``MAX_DEPTH`` (100) levels of nesting and of parentheses; prefix operators, unary signs and the
binary operators are read by loops, so only parentheses recurse (five Python frames a level) and
no text can exhaust Python's stack. Numbers are finite float32 numbers, times at most 1e6 s.
"""
from __future__ import annotations

import math
import re
from typing import Iterable, Mapping

from .errors import SpecError
from .lexer import Tok, error_at, line_col, tokenize
from .names import NONFINITE_WORDS, RESERVED, read_variables
from .nodes import (
    FALSE, MAX_DEPTH, TRUE, Abs, Always, And, Eventually, Formula, Implies, InRegion, Linear,
    Not, Or, Release, Until, _FLIP,
)
from .numeric import MAX_SECONDS, TIME_RANGE, VALUE_RANGE, fmt_num, range_problem
from .regions import Region, regions_from

__all__ = ["parse", "RESERVED", "TIME_UNITS"]

_BINARY = {"|": 0, "&": 1, "U": 2, "R": 2}  # precedence: | loosest
# rtamt's units of interval ends, as counts a second: 10us is 10 / 1e6 s, the float nearest 1e-5
TIME_UNITS = {"s": 1.0, "ms": 1e3, "us": 1e6, "ns": 1e9}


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


class _Pending:
    """An n-ary ``&`` or ``|`` being collected: its first operator token and its operands."""

    __slots__ = ("tok", "args")

    def __init__(self, tok: Tok, args: list):
        self.tok, self.args = tok, args


class _AbsVal:
    __slots__ = ("inner",)

    def __init__(self, inner: _Lin):
        self.inner = inner


class _Parser:
    def __init__(self, text: str, variables: tuple[str, ...] | None,
                 regions: dict[str, Region]):
        self.text = text
        self.toks = tokenize(text)
        self.i = 0
        self.variables = variables
        self.regions = regions
        self.parens = 0            # open parentheses, against MAX_DEPTH
        self.in_interval = False   # interval ends take time units

    # -- helpers
    @property
    def tok(self) -> Tok:
        return self.toks[self.i]

    def at(self, *texts: str) -> bool:
        return self.tok.kind == "op" and self.tok.text in texts

    def fail(self, expected: str, tok: Tok | None = None) -> SpecError:
        tok = tok or self.tok
        return error_at(self.text, tok.pos, f"expected {expected}, found {tok.describe()}")

    def expect(self, text: str, what: str | None = None) -> Tok:
        if not self.at(text):
            raise self.fail(what or f"'{text}'")
        t = self.tok
        self.i += 1
        return t

    def make(self, tok: Tok, cls, *args) -> Formula:
        """A node, with the checks of its constructor (depth, ranges) placed at ``tok``."""
        try:
            return cls(*args)
        except ValueError as e:
            raise error_at(self.text, tok.pos, str(e)) from None

    def open(self, tok: Tok) -> None:
        """Enter the parenthesis ``tok``: each level costs a few Python frames, so they are
        bounded like the tree's depth."""
        self.parens += 1
        if self.parens > MAX_DEPTH:
            raise error_at(self.text, tok.pos, f"too many nested parentheses: more than "
                                             f"{MAX_DEPTH} levels (the limit)")

    # -- grammar
    def parse(self) -> Formula:
        if self.tok.kind == "eof":
            raise self.fail("a formula")
        f = self.implies()
        if self.tok.kind != "eof":
            if self.at(")"):
                raise error_at(self.text, self.tok.pos, "unbalanced ')': no '(' to close")
            raise self.fail("an operator (& | -> U R) or end of input")
        return f

    def implies(self) -> Formula:
        operands = [self.binary()]
        arrows = []
        while self.at("->"):
            arrows.append(self.tok)
            self.i += 1
            operands.append(self.binary())
        f = operands.pop()
        for tok, lhs in zip(reversed(arrows), reversed(operands)):  # right-associative
            f = self.make(tok, Implies, lhs, f)
        return f

    def binary(self) -> Formula:
        """``|``, ``&``, ``U`` and ``R`` by precedence with explicit stacks, so any mix of them
        costs one Python frame: ``|`` loosest, then ``&`` (both n-ary), then ``U`` and ``R``
        (left-associative)."""
        operands: list = [self.unary()]
        ops: list[tuple[int, Tok, tuple[float, float] | None]] = []
        while self.tok.kind == "op" and self.tok.text in _BINARY:
            tok = self.tok
            prec = _BINARY[tok.text]
            self.i += 1
            ab = self.interval(tok.text) if tok.text in ("U", "R") else None
            while ops and ops[-1][0] >= prec:
                self.reduce(operands, ops)
            ops.append((prec, tok, ab))
            operands.append(self.unary())
        while ops:
            self.reduce(operands, ops)
        return self.finish(operands[0])

    def reduce(self, operands: list, ops: list) -> None:
        _, tok, ab = ops.pop()
        rhs = self.finish(operands.pop())
        lhs = operands.pop()
        if ab is not None:
            cls = Until if tok.text == "U" else Release
            operands.append(self.make(tok, cls, *ab, self.finish(lhs), rhs))
        elif isinstance(lhs, _Pending) and lhs.tok.text == tok.text:
            lhs.args.append(rhs)
            operands.append(lhs)
        else:
            operands.append(_Pending(tok, [self.finish(lhs), rhs]))

    def finish(self, x) -> Formula:
        if isinstance(x, _Pending):
            return self.make(x.tok, And if x.tok.text == "&" else Or, tuple(x.args))
        return x

    def unary(self) -> Formula:
        prefixes = []
        while self.at("!", "~", "G", "F"):
            tok = self.tok
            self.i += 1
            prefixes.append((tok, self.interval(tok.text) if tok.text in ("G", "F") else None))
        f = self.primary()
        for tok, ab in reversed(prefixes):
            if ab is None:
                f = self.make(tok, Not, f)
            else:
                f = self.make(tok, Always if tok.text == "G" else Eventually, *ab, f)
        return f

    def interval(self, op: str) -> tuple[float, float]:
        if not self.at("["):
            raise self.fail(f"an interval '[a,b]' after '{op}' (every temporal operator needs "
                            "a bounded interval, in seconds)")
        start = self.tok
        self.i += 1
        a = self.time("the start of the interval")
        if not self.at(",", ":"):
            raise self.fail("',' or ':' between the two ends of the interval")
        self.i += 1
        b = self.time("the end of the interval")
        self.expect("]", "']' to close the interval")
        shown = f"[{fmt_num(a)},{fmt_num(b)}]"
        if a < 0:
            raise error_at(self.text, start.pos, f"interval {shown}: the start must be >= 0")
        if a > b:
            raise error_at(self.text, start.pos,
                         f"interval {shown}: the start must not exceed the end (a <= b)")
        if b > MAX_SECONDS:
            raise error_at(self.text, start.pos, f"interval {shown}: the end is out of range: "
                                               f"{TIME_RANGE}")
        return a, b

    def time(self, what: str) -> float:
        self.in_interval = True
        try:
            return self.number(what)
        finally:
            self.in_interval = False

    def number(self, what: str) -> float:
        tok = self.tok
        if tok.kind == "eof" or self.at(",", ":", "]", ")"):
            raise self.fail(f"a number for {what}")
        e = self.arith()
        if not isinstance(e, _Lin) or not e.is_const():
            raise error_at(self.text, tok.pos, f"expected a number for {what}, found an expression "
                                             "with variables")
        problem = range_problem(e.const)
        if problem:
            raise error_at(self.text, tok.pos, f"{what}: {problem}")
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
        start, parens = self.i, self.parens
        open_tok = self.tok
        try:
            self.open(open_tok)
            self.i += 1
            f = self.implies()
            if not self.at(")"):
                raise self.fail(f"')' to close the '(' at column {self._col(open_tok)}")
            self.i += 1
            self.parens = parens
            if not (self.at("+", "-", "*", "/") or self._at_cmp()):
                return f
            err_formula = None
        except SpecError as e:
            err_formula = e
        self.i, self.parens = start, parens
        try:
            return self.comparison()
        except SpecError as e:
            if err_formula is None or getattr(e, "pos", 0) >= getattr(err_formula, "pos", 0):
                raise
            raise err_formula from None

    def _col(self, tok: Tok) -> int:
        return line_col(self.text, tok.pos)[1]

    def _at_cmp(self) -> bool:
        return self.at(">=", ">", "<=", "<", "==", "!=", "=")

    def region(self) -> Formula:
        in_tok = self.tok
        self.i += 1
        self.expect("(", "'(' after 'in'")
        tok = self.tok
        # Any identifier names a region here, keywords included (CASES.md has a region G).
        name = tok.raw
        if tok.kind == "eof" or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
            raise self.fail("a region name")
        if name not in self.regions:
            known = ", ".join(sorted(self.regions)) or "none are defined"
            raise error_at(self.text, tok.pos, f"unknown region '{name}' (regions: {known})")
        region = self.regions[name]
        if self.variables is not None:
            missing = sorted(region.variables - set(self.variables))
            if missing:
                raise error_at(self.text, tok.pos,
                             f"region '{name}' reads {', '.join(missing)}, which are not among "
                             f"the variables ({', '.join(self.variables)})")
        self.i += 1
        self.expect(")", "')' to close 'in('")
        return self.make(in_tok, InRegion, name, region)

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
                raise error_at(self.text, optok.pos, f"'{optok.text}' is not supported: expected "
                                                   "one of >=, >, <=, <")
            self.i += 1
            rhs = self.arith()
            ops.append(optok)
            atoms.append(self.atom(lhs, optok, rhs))
            lhs = rhs
        if len(ops) > 2:
            raise error_at(self.text, ops[2].pos, "a chained comparison has at most two operators")
        if len(ops) == 2 and (ops[0].text[0] != ops[1].text[0]):
            raise error_at(self.text, ops[1].pos,
                         f"a chained comparison must go one way (found '{ops[0].text}' then "
                         f"'{ops[1].text}')")
        return atoms[0] if len(atoms) == 1 else self.make(first, And, tuple(atoms))

    def atom(self, lhs, optok: Tok, rhs) -> Formula:
        op = optok.text
        if isinstance(lhs, _AbsVal) or isinstance(rhs, _AbsVal):
            only_const = "abs(...) can only be compared with a constant"
            if isinstance(lhs, _AbsVal) and isinstance(rhs, _AbsVal):
                raise error_at(self.text, optok.pos, only_const)
            if isinstance(rhs, _AbsVal):
                lhs, rhs, op = rhs, lhs, _FLIP[op]
            if not rhs.is_const():
                raise error_at(self.text, optok.pos, only_const)
            inner = lhs.inner
            return self.make(optok, Abs, tuple(inner.terms.items()), inner.const, op, rhs.const)
        if lhs.is_const() and not rhs.is_const():
            lhs, rhs, op = rhs, lhs, _FLIP[op]  # keep the variables on the left: -6 <= x is x >= -6
        d = lhs.add(rhs, -1.0)  # d op 0
        return self.make(optok, Linear, tuple(d.terms.items()), op, -d.const)

    # -- constant and linear arithmetic
    def arith(self):
        e = self.term()
        while self.at("+", "-"):
            optok = self.tok
            sign = 1.0 if optok.text == "+" else -1.0
            self.i += 1
            rhs = self.term()
            if isinstance(e, _AbsVal) or isinstance(rhs, _AbsVal):
                raise error_at(self.text, optok.pos, "abs(...) cannot be added to; compare it with "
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
                raise error_at(self.text, optok.pos, "abs(...) cannot be scaled; compare it with a "
                                                   "constant")
            if optok.text == "*":
                if not e.is_const() and not rhs.is_const():
                    raise error_at(self.text, optok.pos, "product of two variables is not linear")
                e = rhs.scale(e.const) if e.is_const() else e.scale(rhs.const)
            else:
                if not rhs.is_const():
                    raise error_at(self.text, optok.pos, "division by a variable is not linear")
                if rhs.const == 0.0:
                    raise error_at(self.text, optok.pos, "division by zero")
                e = e.scale(1.0 / rhs.const)
        return e

    def factor(self):
        signs = []  # a run of unary signs, read by a loop: `- - - x` needs no recursion
        while self.at("-", "+"):
            signs.append(self.tok)
            self.i += 1
        e = self.signless_factor()
        neg = [t for t in signs if t.text == "-"]
        if neg and isinstance(e, _AbsVal):
            raise error_at(self.text, neg[0].pos, "abs(...) cannot be negated; compare it with a "
                                                "constant")
        return e.scale(-1.0) if len(neg) % 2 else e

    def signless_factor(self):
        tok = self.tok
        if tok.kind == "num":
            self.i += 1
            v = float(tok.text)
            if range_problem(v):
                raise error_at(self.text, tok.pos, f"number {tok.text} is out of range: "
                                                   f"{VALUE_RANGE}")
            nxt = self.tok
            if nxt.kind == "id" and nxt.text == "deg":
                if self.in_interval:
                    raise error_at(self.text, nxt.pos, "'deg' is an angle; the ends of an interval "
                                                     "are times (s, ms, us, ns, or no unit)")
                self.i += 1
                v = math.radians(v)
            elif nxt.kind == "id" and self.in_interval and nxt.text in TIME_UNITS:
                self.i += 1
                v /= TIME_UNITS[nxt.text]
            return _Lin({}, v)
        if tok.kind == "id":
            return self.name(tok)
        if self.at("("):
            self.open(tok)
            self.i += 1
            e = self.arith()
            self.expect(")", f"')' to close the '(' at column {self._col(tok)}")
            self.parens -= 1
            return e
        raise self.fail("a number or a variable")

    def name(self, tok: Tok):
        if tok.text == "pi":
            self.i += 1
            return _Lin({}, math.pi)
        if tok.text == "abs":
            self.i += 1
            open_tok = self.expect("(", "'(' after 'abs'")
            self.open(open_tok)
            inner = self.arith()
            if isinstance(inner, _AbsVal):
                raise error_at(self.text, open_tok.pos + 1, "nested abs(...) is not linear")
            self.expect(")", f"')' to close 'abs(' at column {self._col(open_tok)}")
            self.parens -= 1
            return _AbsVal(inner)
        if tok.text in RESERVED:
            raise error_at(self.text, tok.pos,
                         f"expected a number or a variable, found the keyword '{tok.text}'")
        known = self.variables
        if tok.text.lower() in NONFINITE_WORDS and (known is None or tok.text not in known):
            raise error_at(self.text, tok.pos, f"'{tok.text}' is not allowed: numbers must be "
                                             "finite")
        if known is not None and tok.text not in known:
            raise error_at(self.text, tok.pos,
                         f"unknown variable '{tok.text}' (variables: {', '.join(known) or 'none'})")
        self.i += 1
        return _Lin({tok.text: 1.0})


def parse(text: str, variables: Iterable[str] | None = None,
          regions: Mapping[str, Region | Mapping] | None = None) -> Formula:
    """Parse the formula ``text`` of the spec language.

    ``variables``: the names of the signal's components, in order (None allows any name that
    is not reserved). The formula records them (``f.signal_variables``), so ``robustness``
    needs no ``variables=`` for it. ``regions``: name -> a Box or Ball, or its TOML form
    (``{"x": [0, 1]}``, ``{"center": {"x": 0}, "radius": 1}``), for ``in(NAME)``.
    Raises ``SpecError`` (a ValueError) with ``.line``, ``.col`` and what was expected, or with
    ``.key`` for a bad variable list or region.
    """
    if not isinstance(text, str):
        raise TypeError(f"formula text must be a str, got {type(text).__name__}")
    names = None if variables is None else read_variables(variables, "variables")
    table = regions_from(regions, names, key="regions")
    f = _Parser(text, names, table).parse()
    return f if names is None else f.with_variables(names)
