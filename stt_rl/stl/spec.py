"""Spec files: TOML -> ``Spec`` (the format is in docs/spec_language.md).

```toml
[spec]
variables = ["x", "y", "theta"]          # the state components, in order
horizon = 35.0                           # seconds, >= the formula's horizon
formula = "G[0,35] in(S) & F[33,35] in(G2)"
[spec.regions]                           # box: one [lo, hi] per variable; ball: center + radius
S  = { x = [0, 30], y = [0, 20] }
B  = { center = { x = 5, y = 5 }, radius = 1.0 }
[spec.initial]                           # the initial set: a box; unlisted variables are free
x = [1, 3]
```

``initial`` may also name a box region (``initial = "S"``). Every error is a ``SpecError``
naming the file and the key; formula errors point at the line and column in the file.
"""
from __future__ import annotations

import math
import re
try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the same parser, from PyPI
    import tomli as tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from .errors import SpecError
from .names import read_variables
from .nodes import Formula
from .numeric import MAX_SECONDS, fmt_num, read_interval, read_number
from .parser import parse
from .regions import Box, Region, regions_from

__all__ = ["Spec", "load_spec", "spec_from_dict", "spec_from_toml"]

_SPEC_KEYS = ("variables", "horizon", "formula", "regions", "initial")
_TOL = 1e-9


@dataclass(frozen=True)
class Spec:
    """An STL task: the formula, the names of the signal's components, the horizon, the named
    regions and the initial set (a box, variable -> (lo, hi))."""

    variables: tuple[str, ...]
    horizon: float
    formula: Formula
    regions: dict[str, Region] = field(default_factory=dict)
    initial: dict[str, tuple[float, float]] = field(default_factory=dict)
    text: str = ""
    source: str | None = None

    def __hash__(self) -> int:
        return hash((self.variables, self.horizon, self.formula))

    def initial_box(self) -> tuple[tuple[float, float], ...]:
        """(lo, hi) per variable in order; unlisted variables are unbounded."""
        return tuple(self.initial.get(v, (-math.inf, math.inf)) for v in self.variables)


def _err(msg: str, key: str, path) -> SpecError:
    return SpecError(msg, key=key, path=None if path is None else str(path))


def _formula_location(toml_text: str) -> tuple[int, int, str, dict[int, int]] | None:
    """Where the formula string sits in the file, if it is a one-line string under [spec]:
    (line, column of its first character, the line, decoded index -> column offset)."""
    lines = toml_text.splitlines()
    table = None
    for ln, line in enumerate(lines, start=1):
        s = line.strip()
        if s.startswith("["):
            table = s.strip("[] \t").split("#")[0].strip()
            continue
        m = re.match(r'\s*(spec\.)?formula\s*=\s*("|\')', line)
        if not m or (table != "spec" and not (table is None and m.group(1))):
            continue
        q = m.group(2)
        start = m.end()
        if line[start - 1: start + 2] in ('"""', "'''"):
            return None  # multi-line: positions stay relative to the formula
        cols: dict[int, int] = {}
        i, k = start, 0
        while i < len(line) and line[i] != q:
            cols[k] = i - start
            if q == '"' and line[i] == "\\":
                nxt = line[i + 1: i + 2]
                i += {"u": 6, "U": 10}.get(nxt, 2)
            else:
                i += 1
            k += 1
        cols[k] = i - start  # the end of the formula (a parse error at end of input)
        return ln, start + 1, line, cols
    return None


def spec_from_dict(data: Mapping[str, Any], *, text: str = "", source: str | None = None,
                   toml_text: str | None = None) -> Spec:
    """Build a ``Spec`` from the ``[spec]`` table ``data`` (already parsed from TOML).

    ``source``: the file the table came from (a spec file, or a training config with an inline
    ``[spec]``), which every SpecError names. ``toml_text``: that file's text, so that a formula
    error points at its line and column there. ``text`` is accepted for older callers and
    unused: ``Spec.text`` is the formula's text. Regions may be TOML tables or Box/Ball objects.
    """
    path = None if source is None else str(source)
    if not isinstance(data, Mapping):
        raise _err(f"expected a table, got {type(data).__name__}", "spec", path)
    unknown = sorted(map(str, set(data) - set(_SPEC_KEYS)))
    if unknown:
        raise _err(f"unknown key(s) {unknown}; valid keys are {list(_SPEC_KEYS)}",
                   f"spec.{unknown[0]}", path)
    for k in ("variables", "horizon", "formula"):
        if k not in data:
            raise _err(f"missing key '{k}'", f"spec.{k}", path)

    variables = read_variables(data["variables"], "spec.variables", path)

    horizon = read_number(data["horizon"], "spec.horizon", path)
    if not 0 < horizon <= MAX_SECONDS:
        raise _err(f"horizon must be > 0 and at most 1e6 seconds, got "
                   f"{fmt_num(horizon)}", "spec.horizon", path)

    regions = regions_from(data.get("regions", {}), variables, key="spec.regions", path=path)

    raw_init = data.get("initial", {})
    initial: dict[str, tuple[float, float]] = {}
    if isinstance(raw_init, str):
        r = regions.get(raw_init)
        if not isinstance(r, Box):
            boxes = ", ".join(n for n, v in regions.items() if isinstance(v, Box)) or "none"
            raise _err(f"initial = {raw_init!r} must name a box region (box regions: {boxes})",
                       "spec.initial", path)
        initial = {n: (lo, hi) for n, lo, hi in r.bounds}
    elif isinstance(raw_init, Mapping):
        for n, v in raw_init.items():
            if n not in variables:
                raise _err(f"unknown variable '{n}' in the initial set (variables: "
                           f"{', '.join(variables)})", f"spec.initial.{n}", path)
            initial[n] = read_interval(v, f"spec.initial.{n}", path, what=f"initial {n}")
        initial = {n: initial[n] for n in variables if n in initial}
    else:
        raise _err("expected a table { x = [lo, hi], ... } or the name of a box region, got "
                   f"{type(raw_init).__name__}", "spec.initial", path)

    ftext = data["formula"]
    if not isinstance(ftext, str):
        raise _err(f"expected a string, got {type(ftext).__name__}", "spec.formula", path)
    try:
        formula = parse(ftext, variables=variables, regions=regions)
    except SpecError as e:
        loc = _formula_location(toml_text) if toml_text is not None else None
        pos = getattr(e, "pos", None)
        if loc is not None and pos is not None and pos in loc[3] and "\n" not in ftext:
            ln, col0, line, cols = loc
            raise e.relocated(line=ln, col=col0 + cols[pos], path=path, key="spec.formula",
                              snippet=line) from None
        raise e.relocated(line=e.line, col=e.col, path=path, key="spec.formula",
                          snippet=e.snippet) from None

    if formula.horizon > horizon * (1 + _TOL) + _TOL:
        raise _err(f"horizon {fmt_num(horizon)} s is shorter than the formula's horizon "
                   f"{fmt_num(formula.horizon)} s", "spec.horizon", path)
    return Spec(variables, horizon, formula, regions, initial, text=ftext, source=source)


def spec_from_toml(toml_text: str, source: str | None = None) -> Spec:
    """Parse ``toml_text``, the text of a spec file; ``source`` names it in errors."""
    if not toml_text.strip():
        raise SpecError("the spec file is empty: expected a [spec] table", key="spec", path=source)
    try:
        doc = tomllib.loads(toml_text)
    except tomllib.TOMLDecodeError as e:
        m = re.search(r"\(at line (\d+), column (\d+)\)", str(e))
        msg = re.sub(r"\s*\(at line \d+, column \d+\)", "", str(e))
        raise SpecError(f"invalid TOML: {msg}", line=int(m.group(1)) if m else None,
                        col=int(m.group(2)) if m else None, path=source) from None
    except RecursionError:  # tomllib recurses once per nested array or inline table
        raise SpecError("invalid TOML: arrays or tables nested too deeply", path=source) from None
    if "spec" not in doc:
        raise _err(f"missing table [spec] (found: {', '.join(doc) or 'nothing'})", "spec", source)
    return spec_from_dict(doc["spec"], text=toml_text, source=source, toml_text=toml_text)


def load_spec(path: str | Path) -> Spec:
    """Read the spec file at ``path`` (TOML, see the module docstring). Every error, a file that
    cannot be read or is not UTF-8 text included, is a SpecError naming the file."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as e:
        raise SpecError(f"cannot read spec file: {e.strerror or e}", path=str(p)) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise SpecError(f"not UTF-8 text (byte 0x{raw[e.start]:02x} at offset {e.start}): a spec "
                        "file is TOML, which is UTF-8", path=str(p)) from None
    return spec_from_toml(text.removeprefix("\ufeff"), source=str(p))


def as_spec(spec: "Spec | str | Path") -> Spec:
    """``spec`` itself when it is a Spec (or has the Spec attributes variables, horizon and
    formula), else the spec file at that path, read with errors that name the file: one that
    cannot be read or is not UTF-8 text is a SpecError too."""
    if isinstance(spec, (str, Path)):
        p = Path(spec)
        try:
            raw = p.read_bytes()
        except OSError as e:
            raise SpecError(f"cannot read spec file: {e.strerror or e}", path=str(p)) from None
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as e:
            raise SpecError(f"not UTF-8 text (byte 0x{raw[e.start]:02x} at offset {e.start})",
                            path=str(p)) from None
        return spec_from_toml(text, source=str(p))
    for k in ("variables", "horizon", "formula"):
        if not hasattr(spec, k):
            raise TypeError(f"spec must be a Spec or a path to a spec file; {type(spec).__name__} "
                            f"has no {k!r}")
    return spec
