"""Tokens of the spec language, and errors placed at a position in the formula text."""
from __future__ import annotations

import re
from dataclasses import dataclass

from .errors import SpecError

__all__ = ["Tok", "tokenize", "line_col", "error_at"]

_WORD_OPS = {"not": "!", "and": "&", "or": "|", "implies": "->", "always": "G",
             "eventually": "F", "until": "U", "release": "R"}

_TOKEN = re.compile(
    r"""
    (?P<ws>[ \t\r\n]+)
  | (?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)
  | (?P<id>[A-Za-z_][A-Za-z0-9_]*)
  | (?P<op>->|>=|<=|==|!=|&&|\|\||[<>!&|()\[\],:+\-*/~=])
    """,
    re.VERBOSE,
)


@dataclass(frozen=True)
class Tok:
    """One token: its ``kind``, its ``text`` (operators in symbol form) and position ``pos``."""

    kind: str   # num, id, op, eof
    text: str
    pos: int    # offset into the text
    raw: str = ""  # the source spelling (word operators become their symbol in .text)

    def describe(self) -> str:
        """The token as an error message shows it."""
        if self.kind == "eof":
            return "end of input"
        return f"'{self.text}'"


def tokenize(text: str) -> list[Tok]:
    """The tokens of the formula ``text``, ending with an ``eof`` token; SpecError at an
    unexpected character."""
    toks: list[Tok] = []
    i = 0
    while i < len(text):
        m = _TOKEN.match(text, i)
        if m is None:
            raise error_at(text, i, f"unexpected character {text[i]!r}")
        kind = m.lastgroup
        if kind != "ws":
            t = m.group()
            if kind == "op" and t in ("&&", "||"):
                t = t[0]
            if kind == "id" and t in _WORD_OPS:
                kind, t = "op", _WORD_OPS[t]
            elif kind == "id" and t in ("G", "F", "U", "R"):
                kind = "op"
            toks.append(Tok(kind, t, i, m.group()))
        i = m.end()
    toks.append(Tok("eof", "", len(text)))
    return toks


def line_col(text: str, pos: int) -> tuple[int, int, str]:
    """(line, column, the line's text) of the offset ``pos`` in ``text``, both 1-based."""
    line = text.count("\n", 0, pos) + 1
    start = text.rfind("\n", 0, pos) + 1
    end = text.find("\n", pos)
    return line, pos - start + 1, text[start: end if end >= 0 else len(text)]


def error_at(text: str, pos: int, message: str) -> SpecError:
    """A SpecError with ``message`` at the offset ``pos`` of the formula ``text``."""
    line, col, snippet = line_col(text, pos)
    err = SpecError(message, line=line, col=col, snippet=snippet)
    err.pos = pos  # offset into the formula text, for mapping into a file
    return err
