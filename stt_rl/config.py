"""Run configuration: frozen dataclasses, one per TOML section, with defaults and docstrings.

    cfg = load("experiments/quickstart.toml", ["sac.num_envs=256", "run.seed=3"])
    cfg.sac.num_envs  # 256

Overrides are ``section.key=value`` with the value parsed as a TOML literal (``3``, ``1e-3``,
``true``, ``"mjx"``, ``[256, 256]``; a bare word that is not a TOML literal is taken as a string).
Table-valued keys take dotted sub-keys: ``env.overrides.mass=2.0``. An unknown section or key is an
error that lists the valid ones; a value of the wrong type is an error that names the key.

Paths inside a config file (``spec.path``, ``tube.path``) are relative to that file; paths given
on the command line are relative to the current directory, and so is ``run.out_dir``.
"""
from __future__ import annotations

import dataclasses
import math
import os
import re
import tomllib
import typing
from dataclasses import dataclass, field
from typing import Any, Optional

__all__ = [
    "Config", "EnvConfig", "SpecConfig", "TubeConfig", "RewardConfig", "SACConfig", "RunConfig",
    "ConfigError", "load", "from_dict", "apply_overrides", "to_dict", "dumps", "parse_override",
]


class ConfigError(ValueError):
    """A config that cannot be used: unknown key, wrong type, bad override syntax."""


@dataclass(frozen=True)
class EnvConfig:
    """[env]: which environment, and constructor overrides for ``envs.make``."""

    name: str = "turtlebot"
    """Environment name for ``envs.make`` (turtlebot, cartpole, spacecraft)."""
    backend: str = "analytic"
    """"analytic" (closed-form JAX) or "mjx"."""
    dt: Optional[float] = None
    """Control step in seconds; None keeps the environment's default."""
    overrides: dict = field(default_factory=dict)
    """Further keyword arguments for ``envs.make`` (e.g. a disturbance bound)."""


@dataclass(frozen=True)
class SpecConfig:
    """[spec]: the STL specification the run must satisfy."""

    path: str = ""
    """Spec TOML (see DESIGN.md); relative to the config file. Or give the spec inline below."""
    variables: tuple[str, ...] = ()
    """Inline spec: the state variables, in order (used when ``formula`` is set)."""
    horizon: Optional[float] = None
    """Inline spec: t_f in seconds."""
    formula: str = ""
    """Inline spec: the STL formula text (spec language of DESIGN.md)."""
    regions: dict = field(default_factory=dict)
    """Inline spec: named regions, as in a spec file's [spec.regions]."""
    initial: dict = field(default_factory=dict)
    """Inline spec: the initial box, as in a spec file's [spec.initial]."""
    until: str = "paper"
    """Until semantics for the monitor: "paper" or "standard"."""


@dataclass(frozen=True)
class TubeConfig:
    """[tube]: load a tube, or synthesize one from the spec."""

    path: str = ""
    """A tube JSON to load; empty to synthesize from the spec."""
    shape: str = "rect"
    """"rect" (hyper-rectangle) or "ball" (spherical) tube."""
    basis: Optional[str] = None
    """Basis of the tube's curves, passed to ``stt_rl.tubes.synthesize`` (None: its default)."""
    degree: Optional[int] = None
    """Degree of the tube's curves (None: the synthesizer's default)."""
    options: dict = field(default_factory=dict)
    """Further keyword arguments for ``stt_rl.tubes.synthesize``."""


@dataclass(frozen=True)
class RewardConfig:
    """[reward]: which reward the agent is trained on (the monitor always judges the spec)."""

    kind: str = "tube"
    """"tube" (the paper's STT reward), "funnel" (r = rho(x) - gamma_L(t)) or "sparse"
    (the spec's robustness at the end of the episode, 0 before)."""
    gains: tuple[float, ...] = ()
    """Per-dimension tube gains k_i (empty: the environment's default)."""
    funnel_gamma0: float = 1.0
    """Funnel: gamma_L(0) = -funnel_gamma0 (how negative robustness may be at t = 0)."""
    funnel_gamma_inf: float = 0.05
    """Funnel: the limit of gamma_L(t) as t grows (a small positive robustness)."""
    funnel_rate: float = 0.5
    """Funnel: exponential rate l of gamma_L(t) = (-g0 - g_inf) exp(-l t) + g_inf, per second."""
    scale: float = 1.0
    """Multiplies the reward (all kinds)."""
    floor: Optional[float] = None
    """A lower bound on the per-step reward, after the scale: r = max(r, floor) (None: none)."""


@dataclass(frozen=True)
class SACConfig:
    """[sac]: the time-aware Soft Actor-Critic."""

    num_envs: int = 128
    """Parallel environments, stepped together (sharded over devices)."""
    batch_size: int = 256
    """Transitions per gradient update (global, over all devices)."""
    updates_per_step: int = 16
    """Gradient updates per vectorised env step, i.e. per num_envs transitions (as in brax)."""
    action_repeat: int = 1
    """Hold each action for this many env steps (the controller's sampling period is
    action_repeat * dt): one transition spans them, its reward is their sum, and gamma discounts
    per transition. Evaluation holds the mean action the same way; the monitor still judges every
    dt sample."""
    hidden_sizes: tuple[int, ...] = (256, 256)
    """Widths of the actor's and critics' hidden layers."""
    layer_norm: bool = False
    """Layer norm after each hidden Dense layer."""
    learning_rate: float = 3e-4
    """Adam step size for actor, critics and temperature."""
    gamma: float = 0.99
    """Discount factor."""
    tau: float = 0.005
    """Polyak rate of the target critics."""
    buffer_size: int = 1_000_000
    """Replay capacity in transitions (rounded down to a multiple of num_envs)."""
    learning_starts: int = 10_000
    """Transitions collected with uniform random actions before the policy acts and learns."""
    target_entropy: Optional[float] = None
    """Target entropy of the temperature loss; None: -action_size."""
    init_alpha: float = 1.0
    """Initial temperature."""
    max_grad_norm: float = 0.0
    """Clip gradients to this global norm; 0 turns clipping off."""
    time_aware: bool = True
    """Feed t / t_f (the last observation entry) to actor and critics; false drops it (ablation)."""
    obs_offset: tuple[float, ...] = ()
    """Subtracted from the physical state before the networks (empty: 0)."""
    obs_scale: tuple[float, ...] = ()
    """The physical state is divided by this after the offset (empty: 1)."""
    tube_features: bool = False
    """Also feed the networks the normalized tube error (x_i - c_i(t)) / h_i(t) and the tube centre's
    rate c_i'(t), per tube dimension: functions of [x, t], in the tube's coordinates."""
    tube_lookahead: tuple[float, ...] = ()
    """With tube_features: also the centre's move ahead, (c_i(t + d) - c_i(t)) / h_i(t) for each
    d (seconds) here, clipped at the horizon: where the tube goes next, as a tracking controller's
    preview of its reference (still a function of t alone)."""
    tube_starts: float = 0.0
    """Probability that a training episode starts at a random time t0, inside the tube at t0
    (reference state initialization; ``envs.wrappers.TubeStarts``), instead of at t = 0 in the
    initial set. Evaluation always starts from the initial set. 0 turns it off."""
    tube_starts_shrink: float = 0.5
    """Tube starts are drawn inside the tube shrunk about its centre by this factor."""
    tube_starts_rates: bool = False
    """Tube starts also set the rate of each tube variable v (the state variable v_dot) to the tube
    centre's rate at t0, so that the whole start state follows the tube (needs such variables)."""
    tube_starts_window: tuple[float, ...] = ()
    """[a, b] seconds: tube starts draw their time t0 in [a, b] (empty: anywhere in the horizon)."""
    train_episode_length: float = 0.0
    """Seconds: training episodes end after this long, wherever they started, as a truncation (the
    critic bootstraps there); evaluation episodes always run the full horizon. 0: full episodes."""
    num_seeds: int = 1
    """Independent seeds trained at once with vmap (seed i uses run.seed + i)."""
    num_devices: int = 0
    """Devices of the "data" mesh axis; 0: the most of jax.devices() (all hosts after
    jax.distributed.initialize()) that divides num_envs and batch_size."""


@dataclass(frozen=True)
class RunConfig:
    """[run]: length, evaluation, output."""

    total_steps: int = 1_000_000
    """Training length in env steps summed over environments (transitions x sac.action_repeat)."""
    seed: int = 0
    """Seed of everything: networks, exploration, env resets, evaluation."""
    eval_every: int = 100_000
    """Evaluate (and checkpoint) every this many env steps."""
    eval_episodes: int = 1000
    """Deterministic rollouts per evaluation."""
    final_eval_episodes: int = 1000
    """Rollouts of the final evaluation (eval.json)."""
    out_dir: str = "runs/run"
    """Run directory (relative to the current directory)."""
    keep_checkpoints: int = 3
    """Keep the last k checkpoints (plus the best, by satisfaction then robustness)."""
    stop_at_satisfaction: bool = False
    """Stop at the first evaluation that satisfies the spec on every rollout."""
    log_every: int = 0
    """Progress/metrics granularity in env steps (0: eval_every). Divides eval_every."""
    progress: bool = True
    """Print a progress line to stderr after each chunk."""
    tensorboard: bool = True
    """Write TensorBoard events to the run directory."""
    figures: bool = True
    """Draw figures at the end of the run."""
    compile_cache: str = "auto"
    """JAX's persistent compilation cache for ``python -m stt_rl.train``: a directory, "auto"
    ($JAX_COMPILATION_CACHE_DIR if set, else ~/.cache/stt-rl/xla) or "" (off). A rerun whose
    compiled functions have the same shapes and settings (another seed, a resume) loads them
    instead of compiling again."""


@dataclass(frozen=True)
class Config:
    env: EnvConfig = field(default_factory=EnvConfig)
    spec: SpecConfig = field(default_factory=SpecConfig)
    tube: TubeConfig = field(default_factory=TubeConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    sac: SACConfig = field(default_factory=SACConfig)
    run: RunConfig = field(default_factory=RunConfig)

    def replace(self, **sections) -> "Config":
        return dataclasses.replace(self, **sections)


SECTIONS: dict[str, type] = {f.name: f.default_factory for f in dataclasses.fields(Config)}  # type: ignore[misc]
_PATH_KEYS = {("spec", "path"), ("tube", "path")}


# --------------------------------------------------------------------------- type checking


def _type_name(tp) -> str:
    if tp is type(None):
        return "none"
    origin = typing.get_origin(tp)
    if origin is typing.Union:
        return " or ".join(_type_name(a) for a in typing.get_args(tp))
    if origin is tuple:
        return f"list of {_type_name(typing.get_args(tp)[0])}"
    return getattr(tp, "__name__", str(tp))


def _coerce(where: str, tp, value):
    """Check ``value`` against annotation ``tp``; returns the canonical value or raises."""
    origin = typing.get_origin(tp)
    if origin is typing.Union:
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(where, a, value)
            except ConfigError as e:
                errors.append(e)
        raise ConfigError(f"{where}: expected {_type_name(tp)}, got {type(value).__name__} {value!r}")
    if origin is tuple:
        (elem, _) = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected {_type_name(tp)}, got {type(value).__name__} {value!r}")
        return tuple(_coerce(f"{where}[{i}]", elem, v) for i, v in enumerate(value))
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


def _hints(cls) -> dict:
    return typing.get_type_hints(cls)


def _build_section(name: str, values: dict, base=None):
    cls = SECTIONS[name]
    hints = _hints(cls)
    valid = [f.name for f in dataclasses.fields(cls)]
    kw = {}
    for k, v in values.items():
        if k not in hints:
            raise ConfigError(
                f"unknown key {name}.{k}; valid keys of [{name}]: {', '.join(valid)}"
            )
        kw[k] = _coerce(f"{name}.{k}", hints[k], v)
    base = base if base is not None else cls()
    return dataclasses.replace(base, **kw)


def from_dict(d: dict, *, base_dir: str | os.PathLike | None = None, base: Config | None = None) -> Config:
    """Build a Config from a nested dict (a parsed TOML file); paths resolve against base_dir."""
    base = base if base is not None else Config()
    sections = {}
    for sec, values in d.items():
        if sec not in SECTIONS:
            raise ConfigError(f"unknown section [{sec}]; valid sections: {', '.join(SECTIONS)}")
        if not isinstance(values, dict):
            raise ConfigError(f"[{sec}] must be a table, got {type(values).__name__}")
        values = dict(values)
        if base_dir is not None:
            for s, k in _PATH_KEYS:
                if s == sec and values.get(k):
                    values[k] = _resolve(values[k], base_dir)
        sections[sec] = _build_section(sec, values, getattr(base, sec))
    return base.replace(**sections)


def _resolve(path, base_dir) -> str:
    if not isinstance(path, str):
        return path  # the type check reports it
    p = os.path.expanduser(path)
    return p if os.path.isabs(p) else os.path.normpath(os.path.join(os.fspath(base_dir), p))


_OVERRIDE = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)\.([A-Za-z_][A-Za-z0-9_]*)((?:\.[A-Za-z0-9_]+)*)=(.*)$", re.S)


def parse_override(text: str) -> tuple[str, str, tuple[str, ...], Any]:
    """``"sac.hidden_sizes=[64,64]"`` -> ("sac", "hidden_sizes", (), (64, 64))."""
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
        if re.fullmatch(r"[A-Za-z0-9_./:\-+~]+", raw) and not raw[0] in "[{\"'":
            value = raw  # a bare word: a string (a path, a name)
        else:
            raise ConfigError(f"bad override {text!r}: {raw!r} is not a TOML value") from None
    subkeys = tuple(s for s in sub.split(".") if s)
    return sec, key, subkeys, value


def apply_overrides(cfg: Config, overrides) -> Config:
    for text in overrides:
        sec, key, subkeys, value = parse_override(text)
        if sec not in SECTIONS:
            raise ConfigError(f"unknown section {sec!r} in {text!r}; valid sections: {', '.join(SECTIONS)}")
        section = getattr(cfg, sec)
        if subkeys:
            hints = _hints(SECTIONS[sec])
            if key in hints and hints[key] is dict:
                table = dict(getattr(section, key))
                node = table
                for s in subkeys[:-1]:
                    node[s] = dict(node.get(s, {}))
                    node = node[s]
                node[subkeys[-1]] = value
                value = table
            else:
                raise ConfigError(f"{sec}.{key} is not a table: {text!r} cannot set a sub-key")
        cfg = cfg.replace(**{sec: _build_section(sec, {key: value}, section)})
    return cfg


def load(path: str | os.PathLike | None = None, overrides=()) -> Config:
    """Load a TOML config (or the defaults when ``path`` is None) and apply CLI overrides."""
    cfg = Config()
    if path is not None:
        with open(path, "rb") as f:
            try:
                data = tomllib.load(f)
            except tomllib.TOMLDecodeError as e:
                raise ConfigError(f"{path}: {e}") from None
        cfg = from_dict(data, base_dir=os.path.dirname(os.path.abspath(path)))
    return apply_overrides(cfg, overrides)


def to_dict(cfg: Config) -> dict:
    out = {}
    for sec in SECTIONS:
        s = getattr(cfg, sec)
        out[sec] = {f.name: getattr(s, f.name) for f in dataclasses.fields(s)}
    return out


# --------------------------------------------------------------------------- writing TOML


def _lit(v) -> str:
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
        return "[" + ", ".join(_lit(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_lit(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else _lit(k)


def dumps(cfg: Config) -> str:
    """TOML text that ``load`` reads back to the same Config (None values are left out)."""
    lines = ["# resolved stt-rl config"]
    for sec, values in to_dict(cfg).items():
        lines.append(f"\n[{sec}]")
        for k, v in values.items():
            if v is None:
                continue
            lines.append(f"{k} = {_lit(v)}")
    return "\n".join(lines) + "\n"
