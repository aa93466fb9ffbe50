"""The one error type of the spec language: where it went wrong and what was expected."""
from __future__ import annotations

__all__ = ["SpecError"]


class SpecError(ValueError):
    """A malformed formula or spec file.

    ``line`` and ``col`` are 1-based. For a formula read from a file they are the position in
    the file when the formula is a one-line string, and otherwise the position inside the
    formula text, with ``key`` naming the TOML key that holds it.
    """

    def __init__(self, message: str, *, line: int | None = None, col: int | None = None,
                 path: str | None = None, key: str | None = None, snippet: str | None = None):
        self.message = message
        self.line = line
        self.col = col
        self.path = path
        self.key = key
        self.snippet = snippet  # the source line the position refers to, for the caret display
        super().__init__(self._render())

    def _render(self) -> str:
        where = []
        if self.path:
            where.append(str(self.path))
        if self.line is not None:
            where.append(f"line {self.line}, column {self.col}")
        if self.key:
            where.append(f"key '{self.key}'")
        head = (": ".join([", ".join(where), self.message]) if where else self.message)
        if self.snippet is not None and self.col is not None:
            head += "\n    " + self.snippet + "\n    " + " " * (self.col - 1) + "^"
        return head

    def __str__(self) -> str:
        return self._render()

    def relocated(self, *, line: int | None, col: int | None, path: str | None = None,
                  key: str | None = None, snippet: str | None = None) -> "SpecError":
        """The same error, placed inside a file."""
        return SpecError(self.message, line=line, col=col, path=path, key=key, snippet=snippet)
