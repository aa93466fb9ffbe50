"""The files the tubes CLI takes a spec from: a spec file, or a training config (a file with
[env]/[run]/... tables and an inline [spec] or a spec.path). Both may carry the same flat
[tube] table: the SynthesisSettings fields, plus ``path`` (the tube JSON a training run loads
instead of synthesizing; synth itself ignores it).

For a training config the settings are layered as the training run layers them, so that
``synth CONFIG`` makes the tube the run would: the [tube] table of the spec file that spec.path
names (without its dt), then the config's own [tube] table; ``dt`` left out is the environment's
step (env.dt, env.overrides.dt or the named environment's default: the guarantee is for the
sampling period the monitor judges), and ``until`` left out is spec.until.
Every problem is a ``SourceError`` naming the file and the key.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from stt_rl.stl.spec import Spec, spec_from_dict, spec_from_toml

from .errors import TubeSettingsError
from .settings import SETTING_KEYS, SynthesisSettings

__all__ = ["TubeSource", "SourceError", "read_source", "TUBE_KEYS"]

TUBE_KEYS = ("path",) + SETTING_KEYS
_CONFIG_TABLES = ("env", "run", "sac", "reward", "aids", "eval", "tube_starts")
_CONFIG_SPEC_KEYS = ("path", "until")   # [spec] keys of a training config that are not the spec's


class SourceError(ValueError):
    """A spec or config file the tubes CLI cannot use; the message names the file and key."""


@dataclass(frozen=True)
class TubeSource:
    """What a spec or config file says about a tube: the spec, the [tube] settings and what
    the file implies (``implied``: dt and until of a training config)."""

    path: str
    kind: str                      # "spec" or "config"
    spec: Spec
    settings: SynthesisSettings    # as layered for the file (see the module doc)
    table: dict = field(default_factory=dict)
    implied: dict = field(default_factory=dict)
    tube_path: str | None = None


def _where(path, key=None) -> str:
    return f"{path}: key '{key}'" if key else str(path)


def read_text(path) -> str:
    """The UTF-8 text of a file, with a one-line SourceError for anything else."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except IsADirectoryError:
        raise SourceError(f"{p}: is a directory; expected a spec or config TOML file") from None
    except OSError as e:
        raise SourceError(f"{p}: cannot read: {e.strerror or e}") from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise SourceError(f"{p}: not UTF-8 text (byte 0x{raw[e.start]:02x} at offset {e.start}); "
                          "expected a spec or config TOML file") from None


def _toml(text: str, path) -> dict:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        m = re.search(r"\(at line (\d+), column (\d+)\)", str(e))
        msg = re.sub(r"\s*\(at line \d+, column \d+\)", "", str(e))
        where = f", line {m.group(1)}, column {m.group(2)}" if m else ""
        raise SourceError(f"{path}{where}: invalid TOML: {msg}") from None
    except RecursionError:
        raise SourceError(f"{path}: invalid TOML: nested too deeply") from None


def _tube_table(doc: Mapping, path) -> tuple[dict, str | None]:
    table = doc.get("tube", {})
    if not isinstance(table, Mapping):
        raise SourceError(f"{_where(path, 'tube')}: expected a table [tube] of synthesis settings")
    table = dict(table)
    if "options" in table:
        raise SourceError(
            f"{_where(path, 'tube.options')}: [tube] is flat: write each setting as its own key "
            f"of [tube] (e.g. width_weight = 1.0), not inside options = {{...}}")
    for k in table:
        if k not in TUBE_KEYS:
            raise SourceError(f"{_where(path, f'tube.{k}')}: unknown key; valid keys: {', '.join(TUBE_KEYS)}")
    tp = table.pop("path", None)
    if tp is not None and not isinstance(tp, str):
        raise SourceError(f"{_where(path, 'tube.path')}: expected a path (a string), got {tp!r}")
    return table, tp


def _is_config(doc: Mapping) -> bool:
    spec = doc.get("spec")
    return any(k in doc for k in _CONFIG_TABLES) or (isinstance(spec, Mapping) and "path" in spec)


def _config_spec(doc: Mapping, text: str, path: Path) -> tuple[Spec, dict]:
    """The config's spec, and the [tube] table of the spec file it names ({} for an inline spec)."""
    spec = doc.get("spec")
    if not isinstance(spec, Mapping):
        raise SourceError(f"{_where(path, 'spec')}: a training config needs a [spec] table: "
                          "spec.path (a spec TOML) or an inline spec (variables, horizon, formula)")
    if "path" in spec:
        sp = spec["path"]
        if not isinstance(sp, str) or not sp:
            raise SourceError(f"{_where(path, 'spec.path')}: expected a path (a string), got {sp!r}")
        inline = sorted(set(spec) - set(_CONFIG_SPEC_KEYS))
        if inline:
            raise SourceError(f"{_where(path, 'spec.path')}: give either spec.path or an inline spec, "
                              f"not both (inline keys: {inline})")
        target = Path(sp) if Path(sp).is_absolute() else path.parent / sp
        if not target.exists():
            raise SourceError(f"{_where(path, 'spec.path')}: no such file: {target}")
        spec_text = read_text(target)
        table, _ = _tube_table(_toml(spec_text, target), target)
        return spec_from_toml(spec_text, source=str(target)), {k: v for k, v in table.items() if k != "dt"}
    inline = {k: v for k, v in spec.items() if k not in _CONFIG_SPEC_KEYS}
    return spec_from_dict(inline, text=str(inline.get("formula", "")), source=str(path), toml_text=text), {}


def _env_dt(doc: Mapping, path) -> float | None:
    """The environment's step a training config implies (None: the config names no env)."""
    env = doc.get("env", {})
    if not isinstance(env, Mapping):
        raise SourceError(f"{_where(path, 'env')}: expected a table [env]")
    overrides = env.get("overrides", {})
    if not isinstance(overrides, Mapping):
        raise SourceError(f"{_where(path, 'env.overrides')}: expected a table")
    for key, dt in (("env.dt", env.get("dt")), ("env.overrides.dt", overrides.get("dt"))):
        if dt is not None:
            if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not dt > 0:
                raise SourceError(f"{_where(path, key)}: expected a positive number of seconds, got {dt!r}")
            return float(dt)
    name = env.get("name")
    if name is None:
        return None
    if not isinstance(name, str):
        raise SourceError(f"{_where(path, 'env.name')}: expected an environment name, got {name!r}")
    # envs loads the dynamics (jax, brax): only a config that leaves dt to its env needs it
    import envs

    try:
        return float(envs.config(name).dt)
    except (KeyError, ValueError) as e:
        raise SourceError(f"{_where(path, 'env.name')}: {e}") from None


def read_source(path) -> TubeSource:
    """Read a spec file or a training config (see the module doc). Raises SourceError, or the
    spec loader's SpecError (which names the file, line and key)."""
    p = Path(path)
    text = read_text(p)
    doc = _toml(text, p)
    table, tube_path = _tube_table(doc, p)
    implied: dict[str, Any] = {}
    spec_table: dict[str, Any] = {}
    if _is_config(doc):
        kind = "config"
        spec, spec_table = _config_spec(doc, text, p)
        until = doc["spec"].get("until")
        if until is not None and "until" not in spec_table:
            implied["until"] = until
        if "dt" not in table:
            dt = _env_dt(doc, p)
            if dt is not None:
                implied["dt"] = dt
    else:
        kind = "spec"
        if "spec" not in doc:
            raise SourceError(f"{_where(p, 'spec')}: missing table [spec] (found: "
                              f"{', '.join(doc) or 'nothing'}); expected a spec file or a training config")
        spec = spec_from_toml(text, source=str(p))
    try:
        base = SynthesisSettings().replace(**implied)
    except TubeSettingsError as e:
        key = "spec.until" if e.key == "until" else "env.dt"
        raise SourceError(f"{_where(p, key)}: {e.message}") from None
    if spec_table:
        try:
            base = base.replace(**spec_table)
        except TubeSettingsError as e:
            raise SourceError(f"{_where(spec.source, 'tube.' + e.key)}: {e.message}") from None
    try:
        settings = base.replace(**table)
    except TubeSettingsError as e:
        raise SourceError(f"{_where(p, 'tube.' + e.key)}: {e.message}") from None
    return TubeSource(str(p), kind, spec, settings, table, implied, tube_path)
