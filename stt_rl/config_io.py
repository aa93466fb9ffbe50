"""TOML in and out for frozen config dataclasses: typed fields, ``section.key=value`` overrides,
and TOML text that reads back to the same values. ``stt_rl.config`` applies it to the run config.

A field's annotation is its type: ``str``, ``int``, ``float``, ``bool``, ``dict`` (a TOML table),
``tuple[T, ...]`` (a TOML array) and unions of these with ``None`` (``Optional``).
"""
from __future__ import annotations

import dataclasses
import math
import os
import re
import tomllib
import types
import typing
from typing import Any

__all__ = ["ConfigError", "Bound", "bound", "check_bound", "check_fields", "coerce", "type_name", "build_section",
           "parse_override", "read_toml", "toml_literal", "dumps_tables"]


class ConfigError(ValueError):
    """A config that cannot be used: unknown key, wrong type, bad override syntax, or a setting
    that contradicts another; the message names the key."""


class Bound(typing.NamedTuple):
    """The values a numeric key may take: lo/hi (None: unbounded), each open or closed; every
    number must also be finite. `nonempty`: a list key needs at least one entry."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    nonempty: bool = False

    def __str__(self) -> str:
        lo, hi = _num(self.lo), _num(self.hi)
        if self.lo is not None and self.hi is not None:
            return f"in {'(' if self.lo_open else '['}{lo}, {hi}{')' if self.hi_open else ']'}"
        if self.lo is not None:
            return f"{'>' if self.lo_open else '>='} {lo}"
        if self.hi is not None:
            return f"{'<' if self.hi_open else '<='} {hi}"
        return ""


def _num(x) -> str:
    if x is None:
        return ""
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e16 else f"{x:g}"


_BOUND = re.compile(r"^\s*(?:(>=|>|<=|<)\s*(\S+)|([\[(])\s*(\S+?)\s*,\s*(\S+?)\s*([\])])|finite)\s*(nonempty)?\s*$")


def bound(text: str) -> Bound:
    """A Bound from its text: ``"> 0"``, ``">= 1"``, ``"<= 0"``, ``"(0, 1]"``, ``"[0, 1]"`` or
    ``"finite"``, optionally followed by ``nonempty`` (a list key)."""
    m = _BOUND.match(text)
    if not m:
        raise ValueError(f"not a bound: {text!r}")
    op, x, lb, lo, hi, rb, nonempty = m.groups()
    ne = nonempty is not None
    if op in (">", ">="):
        return Bound(lo=float(x), lo_open=op == ">", nonempty=ne)
    if op in ("<", "<="):
        return Bound(hi=float(x), hi_open=op == "<", nonempty=ne)
    if lb:
        return Bound(float(lo), float(hi), lb == "(", rb == ")", ne)
    return Bound(nonempty=ne)


def check_bound(where: str, value, b: Bound) -> None:
    """A ConfigError naming `where` (the key) unless `value` lies within `b`: a number (int or
    float, finite), each entry of a list, each number of a table; None and strings pass (None is
    "chosen by the run")."""
    if value is None or isinstance(value, (str, bool)):
        return
    if isinstance(value, (list, tuple)):
        if b.nonempty and not value:
            raise ConfigError(f"{where}: expected at least one entry, got []")
        for i, v in enumerate(value):
            check_bound(f"{where}[{i}]", v, b)
        return
    if isinstance(value, dict):
        for k, v in value.items():
            check_bound(f"{where}.{k}", v, b)
        return
    if not isinstance(value, (int, float)):
        return
    kind = "an integer" if isinstance(value, int) else "a finite number"
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{where}: expected {kind}{' ' + str(b) if str(b) else ''}, got {value!r}")
    lo_bad = b.lo is not None and (value <= b.lo if b.lo_open else value < b.lo)
    hi_bad = b.hi is not None and (value >= b.hi if b.hi_open else value > b.hi)
    if lo_bad or hi_bad:
        raise ConfigError(f"{where}: expected {kind} {b}, got {value!r}")


def check_fields(where: str, values: dict, cls, bounds: dict | None = None) -> None:
    """A ConfigError naming ``where.key`` unless each value of `values` fits the field `key` of
    the dataclass `cls` (another module's config, e.g. an env's): a number field takes a finite
    number within ``bounds[key]`` (an int field an integer), a str field a string, a bool field a
    bool. Keys `cls` lacks and fields of other types are left to `cls`'s own checks."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    for k, v in values.items():
        if k not in names or v is None:
            continue
        args = set(typing.get_args(hints[k])) or {hints[k]}
        at = f"{where}.{k}"
        if args & {int, float}:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError(f"{at}: expected a number, got {type(v).__name__} {v!r}")
            if float not in args and not float(v).is_integer():
                raise ConfigError(f"{at}: expected an integer, got {v!r}")
            check_bound(at, float(v) if float in args else v, (bounds or {}).get(k, Bound()))
        elif str in args and not isinstance(v, str):
            raise ConfigError(f"{at}: expected a string, got {type(v).__name__} {v!r}")
        elif bool in args and not isinstance(v, bool):
            raise ConfigError(f"{at}: expected true or false, got {type(v).__name__} {v!r}")


def _is_union(tp) -> bool:
    return typing.get_origin(tp) in (typing.Union, types.UnionType)


def type_name(tp) -> str:
    """A user-facing name of the annotation `tp` ("int", "list of float", "float or table")."""
    if tp is type(None):
        return "none"
    if _is_union(tp):
        return " or ".join(type_name(a) for a in typing.get_args(tp))
    if typing.get_origin(tp) is tuple:
        return f"list of {type_name(typing.get_args(tp)[0])}"
    if tp is dict:
        return "table"
    return getattr(tp, "__name__", str(tp))


def coerce(where: str, tp, value):
    """`value` checked against the annotation `tp` and returned in its canonical form (a list
    becomes a tuple, an int a float where a float is asked); a ConfigError naming `where` (the
    key) otherwise."""
    if _is_union(tp):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        for a in args:
            if a is type(None):
                continue
            try:
                return coerce(where, a, value)
            except ConfigError:
                pass
        raise ConfigError(f"{where}: expected {type_name(tp)}, got {type(value).__name__} {value!r}")
    if typing.get_origin(tp) is tuple:
        elem = typing.get_args(tp)[0]
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected {type_name(tp)}, got {type(value).__name__} {value!r}")
        return tuple(coerce(f"{where}[{i}]", elem, v) for i, v in enumerate(value))
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected bool (true/false), got {type(value).__name__} {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer() and math.isfinite(value):
                return int(value)
            raise ConfigError(f"{where}: expected int, got {type(value).__name__} {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected float, got {type(value).__name__} {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected str, got {type(value).__name__} {value!r}")
        return value
    if tp is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table, got {type(value).__name__} {value!r}")
        return dict(value)
    raise TypeError(f"unsupported config type {tp} at {where}")


def build_section(cls, name: str, values: dict, base=None):
    """`base` (default: ``cls()``) with the keys of `values` set, each checked against its field's
    annotation; `name` is the section's name in messages. An unknown key lists the valid ones."""
    hints = typing.get_type_hints(cls)
    valid = [f.name for f in dataclasses.fields(cls)]
    kw = {}
    for k, v in values.items():
        if k not in hints:
            raise ConfigError(f"unknown key {name}.{k}; valid keys of [{name}]: {', '.join(valid)}")
        kw[k] = coerce(f"{name}.{k}", hints[k], v)
    return dataclasses.replace(base if base is not None else cls(), **kw)


_OVERRIDE = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)\.([A-Za-z_][A-Za-z0-9_]*)((?:\.[A-Za-z0-9_]+)*)=(.*)$", re.S)


def parse_override(text: str) -> tuple[str, str, tuple[str, ...], Any]:
    """``"sac.hidden_sizes=[64,64]"`` -> ("sac", "hidden_sizes", (), (64, 64)): section, key,
    sub-keys (``env.overrides.mass=2`` -> ("mass",)) and the value, a TOML literal or a bare word
    (a string)."""
    m = _OVERRIDE.match(text.strip())
    if not m:
        raise ConfigError(
            f"bad override {text!r}: expected section.key=value, e.g. sac.num_envs=4096 or "
            "sac.hidden_sizes=[256,256]"
        )
    sec, key, sub, raw = m.group(1), m.group(2), m.group(3), m.group(4).strip()
    if raw == "":
        raise ConfigError(f"bad override {text!r}: no value after '='")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        if re.fullmatch(r"[A-Za-z0-9_./:\-+~]+", raw) and raw[0] not in "[{\"'":
            value = raw  # a bare word: a string (a path, a name)
        else:
            raise ConfigError(f"bad override {text!r}: {raw!r} is not a TOML value") from None
    return sec, key, tuple(s for s in sub.split(".") if s), value


def read_toml(path: str | os.PathLike) -> dict:
    """The parsed TOML file at `path`; a one-line ConfigError naming the file when it is missing,
    a directory, unreadable, not UTF-8 or not TOML."""
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except OSError as e:
        raise ConfigError(f"{path}: cannot read the config: {e.strerror or e}") from None
    try:
        return tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as e:
        raise ConfigError(f"{path}: not a UTF-8 text file (byte {e.start})") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: {e}") from None


def toml_literal(v) -> str:
    """`v` (bool, int, float, str, list, tuple or dict of these) as a TOML literal."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_literal(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {toml_literal(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else toml_literal(k)


def dumps_tables(tables: dict[str, dict], header: str = "") -> str:
    """TOML text of {table: {key: value}}; None values are left out (they are the defaults)."""
    lines = [header] if header else []
    for sec, values in tables.items():
        lines.append(f"\n[{sec}]")
        lines += [f"{k} = {toml_literal(v)}" for k, v in values.items() if v is not None]
    return "\n".join(lines) + "\n"
