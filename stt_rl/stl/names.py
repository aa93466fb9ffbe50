"""Names in the spec language: the reserved words, identifiers and the list of variables."""
from __future__ import annotations

import re
from typing import Any, Iterable

from .errors import SpecError

__all__ = ["RESERVED", "NONFINITE_WORDS", "is_identifier", "read_variables"]

RESERVED = frozenset(
    "G F U R always eventually until release not and or implies true false in abs pi".split()
)
# Spellings of non-finite numbers (any case): never a variable, so `x <= inf` is an error, not
# a comparison with a variable called inf.
NONFINITE_WORDS = frozenset({"inf", "infinity", "nan"})
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


def is_identifier(name: Any) -> bool:
    """Whether ``name`` is a str that the formula text can spell as a name."""
    return isinstance(name, str) and _IDENT.match(name) is not None


def read_variables(vs: Any, key: str, path: str | None = None) -> tuple[str, ...]:
    """The names of the signal's components, in order, checked: ``vs`` is a non-empty list of
    distinct identifiers, none of them reserved. SpecError naming ``key`` (and ``path``)."""
    if isinstance(vs, str):
        raise SpecError(f"expected a list of variable names, got the string {vs!r} "
                        f"(write [{vs!r}])", key=key, path=path)
    if not isinstance(vs, Iterable) or isinstance(vs, dict):
        raise SpecError(f"expected a non-empty list of variable names, got {type(vs).__name__}",
                        key=key, path=path)
    vs = list(vs)
    if not vs or not all(isinstance(v, str) for v in vs):
        raise SpecError("expected a non-empty list of variable names (strings)", key=key,
                        path=path)
    for v in vs:
        if not is_identifier(v):
            raise SpecError(f"variable name {v!r} is not an identifier", key=key, path=path)
        if v in RESERVED or v.lower() in NONFINITE_WORDS:
            raise SpecError(f"variable name {v!r} is a reserved word of the spec language",
                            key=key, path=path)
    if len(set(vs)) != len(vs):
        dup = sorted({v for v in vs if vs.count(v) > 1})
        raise SpecError(f"variable(s) listed twice: {dup}", key=key, path=path)
    return tuple(vs)
