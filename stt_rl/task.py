"""The run assembled in one place: spec -> tube -> env -> wrappers -> reward -> trainer -> evaluator.

    cfg = load_config("experiments/cartpole.toml", ["run.seed=1"])   # config.load + the rules
    task = build_task(cfg, run_dir)           # spec, tube, evaluation env, training env
    trainer = build_trainer(cfg, task.train_env)
    evaluate, times = build_evaluator(cfg, task, trainer)

The env stack (``make_env``), innermost first:

    envs.dynamics -> Disturbance -> TubeStarts* -> reward (reward.REWARDS[kind], Scaled)
        -> TimeAugmentation -> EpisodeLength -> NonFiniteGuard -> TubeFeatures
        -> TrainingEpisodeLimit* -> ActionRepeat*

(* training only). The evaluation env starts at t = 0 in the spec's initial set and runs the full
horizon; it keeps the tube features, which the policy reads. The trainer steps the training env
without auto-reset (it resets finished environments after storing their transitions).

A run directory keeps the tube it trained on (``tube.json``) and what it was made for
(``run.json``: a hash of the spec and the resolved ``[tube]`` settings). ``build_task`` with a run
directory reuses that tube only if both match the config; ``fresh_run_dir`` refuses a directory
that already holds a run. The train and evaluate CLIs (``stt_rl.train``, ``stt_rl.evaluate``),
the baselines, the report and the benchmarks all build their runs here.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import sys
import time
import tomllib
from typing import Any, NamedTuple

import jax
import numpy as np
from jax.experimental.compilation_cache import compilation_cache

import envs
from envs.aids import (ActionRepeat, TrainingEpisodeLimit, TubeFeatures, TubeStarts, reference_arrays,
                       tube_table)
from envs.base import state_indices
from envs.wrappers import Disturbance, EpisodeLength, NonFiniteGuard, TimeAugmentation
from stt_rl import config as config_mod
from stt_rl import config_io
from stt_rl import plan, reward, sac, stl, tubes
from stt_rl.config import Config, ConfigError, TubeConfig
from stt_rl.evaluator import make_evaluator
from stt_rl.sac.trainer import default_gamma
from stt_rl.stl import SpecError
from stt_rl.tubes import TubeInfeasibleError, TubeTimeoutError

__all__ = ["Task", "load_config", "validate", "resolve", "spec_of", "env_config", "tube_settings",
           "tube_of", "plan_settings",
           "make_env", "build_task", "chunk_iterations", "build_trainer", "build_evaluator",
           "fresh_run_dir", "run_record", "save_run_tube", "use_compile_cache", "TUBE_FILE", "RUN_FILE",
           "USER_ERRORS", "error_line"]

TUBE_FILE = "tube.json"
RUN_FILE = "run.json"
PLAN_KEYS = ("plan", "input_fraction", "margin_share")
SYNTHESIS_KEYS = tuple(k for k in TubeConfig.__dataclass_fields__ if k not in ("path",) + PLAN_KEYS)
# env.overrides that the run itself sets: a second place to give them would be ambiguous.
_RUN_OWNED = {"tube": "the tube is [tube]", "reward_gains": "set reward.gains",
              "auto_reset": "the trainer resets finished episodes itself",
              "time_feature": "the time-aware observation is part of every run"}


# What a user's input can cause while a run is built: the CLIs print error_line(e) and exit 2.
USER_ERRORS = (ConfigError, SpecError, TubeInfeasibleError, TubeTimeoutError, plan.PlanInfeasibleError)


def error_line(e: BaseException) -> str:
    """The one-line message of a user error `e` (one of USER_ERRORS), with its kind first."""
    kind = "spec" if isinstance(e, SpecError) else "tube" if isinstance(e, USER_ERRORS[2:]) else "config"
    return f"{kind} error: {e}"


class Task(NamedTuple):
    """What a run trains and is judged on: the spec, its tube, the evaluation env (starts in the
    initial set, full horizon), the training env (with the training aids of [aids]) and the
    resolved config."""

    spec: Any
    tube: Any
    env: Any
    train_env: Any
    config: Any = None
    """The run's config with every default chosen (``resolve``): what the trainer and the
    evaluator are built from."""


# --------------------------------------------------------------------------- the config's rules


def load_config(path, overrides=()) -> Config:
    """The config of the TOML file `path` with the ``section.key=value`` `overrides`, its types
    (``config.load``) and the rules between its settings (``validate``) checked."""
    cfg = config_mod.load(path, overrides)
    validate(cfg)
    return cfg


def validate(cfg: Config) -> None:
    """Every key's range (``config.check``; the tube's synthesis keys by
    ``tubes.SynthesisSettings``) and the rules that span settings, each a ConfigError naming the
    keys. `cfg`: the run config (None values are left to ``resolve``, which validates again)."""
    config_mod.check(cfg)
    s, t, a, r = cfg.spec, cfg.tube, cfg.aids, cfg.reward
    if cfg.env.backend not in envs.BACKENDS:
        raise ConfigError(f"env.backend = {cfg.env.backend!r}; choose one of {', '.join(envs.BACKENDS)}")
    if cfg.run.seed + cfg.sac.num_seeds - 1 > 2**32 - 1:
        raise ConfigError(f"run.seed + sac.num_seeds - 1 must be < 2**32 (a seed is 32 bits), got "
                          f"{cfg.run.seed} + {cfg.sac.num_seeds} - 1")
    if t.shape is None or t.shape in ("rect", "ball"):
        _check_synthesis_keys(cfg)
    if r.kind not in reward.REWARDS:
        raise ConfigError(f"reward.kind = {r.kind!r}; choose one of {', '.join(reward.KINDS)}")
    if s.formula and s.path:
        raise ConfigError("give either spec.path or an inline spec.formula, not both")
    if not s.formula and not s.path:
        raise ConfigError("the config needs a spec: spec.path (a spec TOML) or spec.formula")
    inline = [k for k in ("variables", "regions", "initial") if getattr(s, k)]
    if s.path and (inline or s.horizon is not None):
        keys = ", ".join(f"spec.{k}" for k in inline + (["horizon"] if s.horizon is not None else []))
        raise ConfigError(f"{keys}: only for an inline spec (spec.formula); spec.path reads them from its file")
    for key, v in (("spec.until", s.until), ("tube.until", t.until)):
        if v is not None and v not in stl.UNTIL_CONVENTIONS:
            raise ConfigError(f"{key} = {v!r}; choose one of {', '.join(stl.UNTIL_CONVENTIONS)}")
    if t.shape is not None and t.shape not in ("rect", "ball"):
        raise ConfigError(f"tube.shape = {t.shape!r}; choose 'rect' or 'ball'")
    for k, why in _RUN_OWNED.items():
        if k in cfg.env.overrides:
            raise ConfigError(f"env.overrides.{k}: not an override of a training run ({why})")
    _check_env_overrides(cfg)
    # Aids left out (None) are chosen by `resolve`, which validates its result again.
    if a.tube_starts is not None and not 0.0 <= a.tube_starts <= 1.0:
        raise ConfigError(f"aids.tube_starts is a probability in [0, 1], got {a.tube_starts}")
    if not 0.0 <= a.tube_starts_shrink <= 1.0:
        raise ConfigError(f"aids.tube_starts_shrink must be in [0, 1], got {a.tube_starts_shrink}")
    for key in ("tube_starts_rates", "tube_starts_window", "tube_starts_reference"):
        if getattr(a, key) and a.tube_starts is not None and not a.tube_starts > 0:
            raise ConfigError(f"aids.{key} needs aids.tube_starts > 0 (it shapes the tube starts)")
    w = a.tube_starts_window
    if w and (len(w) != 2 or not 0.0 <= w[0] < w[1]):
        raise ConfigError(f"aids.tube_starts_window must be [a, b] seconds with 0 <= a < b, got {list(w)}")
    if a.episode_length is not None and not (a.episode_length >= 0 and math.isfinite(a.episode_length)):
        raise ConfigError(f"aids.episode_length must be >= 0 seconds (0: off), got {a.episode_length}")
    if r.kind == "sparse":
        for key in ("tube_starts", "episode_length"):
            if (getattr(a, key) or 0) > 0:
                raise ConfigError(f"aids.{key} needs a history-free reward: reward.kind = 'sparse' scores "
                                  "the whole episode from t = 0, at the horizon")
    if a.tube_features and not cfg.sac.time_aware:
        raise ConfigError("aids.tube_features needs sac.time_aware = true (the tube features carry t)")
    for key in ("tube_lookahead", "reference_input"):
        if getattr(a, key) and a.tube_features is False:
            raise ConfigError(f"aids.{key} needs aids.tube_features = true")
    if any(not d > 0 for d in a.tube_lookahead or ()):
        raise ConfigError(f"aids.tube_lookahead: each entry is a time ahead in seconds > 0, got {list(a.tube_lookahead)}")
    if not 0.0 < t.input_fraction <= 1.0:
        raise ConfigError(f"tube.input_fraction is a share of the input set in (0, 1], got {t.input_fraction}")
    if not 0.0 < t.margin_share < 1.0:
        raise ConfigError(f"tube.margin_share must be in (0, 1), got {t.margin_share}")
    if cfg.sac.gamma is not None and not 0.0 < cfg.sac.gamma <= 1.0:
        raise ConfigError(f"sac.gamma must be in (0, 1], got {cfg.sac.gamma}")
    if a.action_repeat < 1:
        raise ConfigError(f"aids.action_repeat must be an integer >= 1, got {a.action_repeat}")
    n, b, d = cfg.sac.num_envs, cfg.sac.batch_size, cfg.sac.num_devices
    if d and (n % d or b % d):
        raise ConfigError(f"sac.num_devices={d} must divide sac.num_envs={n} and sac.batch_size={b}")
    if n > 0 and cfg.sac.buffer_size // n < 2:
        raise ConfigError(f"sac.buffer_size={cfg.sac.buffer_size} holds fewer than 2 steps of sac.num_envs={n}")


# Ranges of env.overrides fields that every env's config has (envs.config.EnvConfig); any other
# number field (a model parameter) must be finite.
_ENV_BOUNDS = {"dt": config_mod.bound("> 0"), "horizon": config_mod.bound("> 0"),
               "substeps": config_mod.bound(">= 1")}


def _check_env_overrides(cfg: Config) -> None:
    """env.overrides against the fields of the env's config (``config_io.check_fields``), where
    env.name is registered now (an env.factory's system is checked by envs.config once loaded)."""
    try:
        defaults = envs.registration(cfg.env.name).config()
    except ValueError:
        return  # env_config names the unknown env
    config_io.check_fields("env.overrides", cfg.env.overrides, type(defaults), _ENV_BOUNDS)


def _check_synthesis_keys(cfg: Config) -> None:
    """The [tube] synthesis keys (over the spec file's [tube] table) as ``tubes.SynthesisSettings``
    checks them, before anything is synthesized."""
    kw = {k: v for k, v in _spec_file_tube(cfg).items() if k != "dt"}
    kw.update({k: getattr(cfg.tube, k) for k in SYNTHESIS_KEYS if getattr(cfg.tube, k) is not None})
    try:
        tubes.SynthesisSettings.from_mapping(kw)
    except tubes.TubeSettingsError as e:
        raise ConfigError(f"tube.{e.key}: {e.message}") from None


# --------------------------------------------------------------------------- spec and tube


def _config_text_for(cfg: Config, formula: str) -> str | None:
    """The config file's text when its [spec].formula is the run's (so a parse error points at
    its line and column), else None."""
    if not cfg.source or not os.path.isfile(cfg.source):
        return None
    with open(cfg.source, "rb") as f:
        raw = f.read()
    try:
        text = raw.decode("utf-8")
        same = tomllib.loads(text).get("spec", {}).get("formula") == formula
    except (UnicodeDecodeError, tomllib.TOMLDecodeError):
        return None
    return text if same else None


def spec_of(cfg: Config):
    """The run's Spec: the inline [spec] (errors name the config file and key) or spec.path."""
    s = cfg.spec
    if s.formula:
        d = {"variables": list(s.variables), "horizon": s.horizon, "formula": s.formula,
             "regions": s.regions, "initial": s.initial}
        return stl.spec_from_dict({k: v for k, v in d.items() if v is not None}, text=s.formula,
                                  source=cfg.source, toml_text=_config_text_for(cfg, s.formula))
    if not s.path:
        raise ConfigError("the config needs a spec: spec.path (a spec TOML) or spec.formula")
    if not os.path.isfile(s.path):
        raise ConfigError(f"spec.path: no such file: {s.path}")
    return stl.load_spec(s.path)


def _spec_file_tube(cfg: Config) -> dict:
    """The [tube] table of the spec file (spec.path), if it has one, its keys checked."""
    if not cfg.spec.path:
        return {}
    try:
        table = tomllib.loads(open(cfg.spec.path, encoding="utf-8").read()).get("tube", {})
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return {}  # the spec loader reports an unreadable spec file
    unknown = sorted(set(table) - set(SYNTHESIS_KEYS))
    if unknown:
        raise ConfigError(f"{cfg.spec.path}: [tube].{unknown[0]}: unknown synthesis setting; "
                          f"valid: {', '.join(SYNTHESIS_KEYS)}")
    return dict(table)


def tube_settings(cfg: Config, env_dt: float) -> dict:
    """The keyword arguments of ``stt_rl.tubes.synthesize`` for the run: the spec file's [tube]
    table, overridden by the config's [tube] keys; ``dt`` the config's, else `env_dt` (the env's
    step: the guarantee is for the monitor's sampling period), ``until`` the config's, else
    ``spec.until``."""
    kw = {k: v for k, v in _spec_file_tube(cfg).items() if k != "dt"}
    kw.update({k: getattr(cfg.tube, k) for k in SYNTHESIS_KEYS if getattr(cfg.tube, k) is not None})
    kw.setdefault("dt", float(env_dt))
    kw.setdefault("until", cfg.spec.until)
    return kw


def plan_settings(cfg: Config) -> dict:
    """What the planned tube depends on besides the synthesis settings: tube.plan and its keys."""
    return {k: getattr(cfg.tube, k) for k in PLAN_KEYS}


def tube_of(cfg: Config, spec, env_dt: float, env_cfg=None):
    """The run's Tube: tube.path loaded (its shape checked against tube.shape); else, with
    tube.plan, planned for the run's system (``stt_rl.plan.plan_tube``: a reference within
    tube.input_fraction of the input set, the MILP with ``tube_settings(cfg, env_dt)`` as its
    warm start, a certified tube around it); else the MILP tube alone. `env_cfg`: the env's
    config (``env_config``), needed to plan."""
    if cfg.tube.path:
        if not os.path.isfile(cfg.tube.path):
            raise ConfigError(f"tube.path: no such file: {cfg.tube.path}")
        try:
            tube = tubes.load(cfg.tube.path)
        except (ValueError, KeyError, TypeError) as e:
            raise ConfigError(f"tube.path: {cfg.tube.path} is not a tube file: {e}") from None
        if cfg.tube.shape is not None and tube.shape != cfg.tube.shape:
            raise ConfigError(f"tube.shape = {cfg.tube.shape!r}, but tube.path holds a {tube.shape} tube")
        return tube
    kw = tube_settings(cfg, env_dt)
    t0 = time.time()
    try:
        if cfg.tube.plan and env_cfg is not None:
            tube = _planned_tube(cfg, spec, kw, env_cfg)
        else:
            tube = tubes.synthesize(spec, **kw)
    except (plan.PlanInfeasibleError, TubeInfeasibleError, TubeTimeoutError):
        raise
    except (ValueError, TypeError) as e:
        raise ConfigError(f"[tube]: {e}") from None
    how = "planned" if cfg.tube.plan and env_cfg is not None else "synthesized"
    print(f"tube: {how} {tube!r} in {time.time() - t0:.1f} s", file=sys.stderr)
    return tube


def _planned_tube(cfg: Config, spec, kw: dict, env_cfg):
    """``plan.plan_tube`` for the run's system: its analytic model where it has one (a plan
    through contact dynamics on a CPU is slow), else its backend's."""
    reg = envs.registration(cfg.env.name)
    backend = "analytic" if reg.analytic is not None else cfg.env.backend
    bare = envs.dynamics(cfg.env.name, backend, _config=env_cfg)
    milp = {k: v for k, v in kw.items() if k not in ("shape", "variables", "until")}
    settings = plan.PlanSettings(input_fraction=float(cfg.tube.input_fraction), seed=int(cfg.run.seed))
    return plan.plan_tube(spec, bare, shape=kw.get("shape", "rect"), variables=kw.get("variables"),
                          settings=settings, until=kw.get("until", "paper"),
                          margin_share=float(cfg.tube.margin_share), milp=milp)


def _spec_digest(spec) -> str:
    doc = {"formula": str(spec.formula), "variables": list(spec.variables),
           "horizon": repr(float(spec.horizon)),
           "regions": {k: repr(v) for k, v in sorted(dict(spec.regions or {}).items())},
           "initial": {k: [repr(float(a)), repr(float(b))] for k, (a, b) in sorted(dict(spec.initial or {}).items())}}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def run_record(cfg: Config, spec, env_dt: float) -> dict:
    """What a run directory's tube was made for (``run.json``): the sha256 of the spec (formula,
    variables, horizon, regions, initial set) and the tube's source (tube.path or the resolved
    synthesis settings), as JSON values."""
    tube = {"path": cfg.tube.path} if cfg.tube.path else {"settings": tube_settings(cfg, env_dt),
                                                          "plan": plan_settings(cfg)}
    return json.loads(json.dumps({"schema": "stt-rl/run", "schema_version": 1,
                                  "spec_sha256": _spec_digest(spec), "tube": tube}))


def _run_tube(cfg: Config, spec, env_cfg, run_dir: str | None):
    """The tube of a run directory if it holds one made for this spec and these settings (an
    error if it was made for others), else a new one, saved there with its record."""
    env_dt = env_cfg.dt
    if run_dir is None:
        return tube_of(cfg, spec, env_dt, env_cfg)
    saved, rec_path = os.path.join(run_dir, TUBE_FILE), os.path.join(run_dir, RUN_FILE)
    want = run_record(cfg, spec, env_dt)
    if not os.path.exists(saved):
        tube = tube_of(cfg, spec, env_dt, env_cfg)
        save_run_tube(run_dir, tube, want)
        return tube
    try:
        with open(rec_path) as f:
            have = json.load(f)
    except (OSError, ValueError):
        raise ConfigError(f"{run_dir} holds a {TUBE_FILE} but no record of what it was made for "
                          f"({RUN_FILE}): start the run in a new run.out_dir") from None
    for key, what in (("spec_sha256", "spec"), ("tube", "[tube] settings")):
        if have.get(key) != want[key]:
            raise ConfigError(f"{run_dir}: its {TUBE_FILE} was made for another {what} than the config's "
                              f"(recorded in {RUN_FILE}); start the run in a new run.out_dir")
    return tubes.load(saved)


def save_run_tube(run_dir: str, tube, record: dict) -> None:
    """Write `tube` to RUN_DIR/tube.json and `record` (``run_record``) to RUN_DIR/run.json."""
    tube.save(os.path.join(run_dir, TUBE_FILE))
    with open(os.path.join(run_dir, RUN_FILE), "w") as f:
        json.dump(record, f, indent=1)


def fresh_run_dir(run_dir: str) -> None:
    """A ConfigError if `run_dir` already holds a run (a tube, checkpoints or metrics): a fresh
    run never trains on, or writes over, what another left there."""
    held = [n for n in (TUBE_FILE, "metrics.csv") if os.path.exists(os.path.join(run_dir, n))]
    ck = os.path.join(run_dir, "checkpoints")
    if os.path.isdir(ck) and os.listdir(ck):
        held.append("checkpoints/")
    if held:
        raise ConfigError(f"run.out_dir: {run_dir} already holds a run ({', '.join(held)}): resume it with "
                          f"--resume {run_dir}, or set another run.out_dir")


# --------------------------------------------------------------------------- the env stack


def load_env_factory(cfg: Config) -> None:
    """Register the system that env.factory names (``envs.load_factory``), if any; its name
    must be env.name."""
    if not cfg.env.factory:
        return
    try:
        reg = envs.load_factory(cfg.env.factory)
    except ValueError as e:
        raise ConfigError(f"env.factory: {e}") from None
    if reg.name != cfg.env.name:
        raise ConfigError(f"env.name = {cfg.env.name!r}, but env.factory = {cfg.env.factory!r} "
                          f"registers {reg.name!r}: set env.name = {reg.name!r}")


def env_config(cfg: Config, spec):
    """The env's config (``envs.config``): its defaults, the spec's horizon and initial set,
    env.dt, then env.overrides (env.factory is loaded first)."""
    load_env_factory(cfg)
    kw: dict = {"horizon": float(spec.horizon)}
    if spec.initial:
        kw["initial"] = {k: tuple(v) for k, v in spec.initial.items()}
    if cfg.env.dt is not None:
        kw["dt"] = cfg.env.dt
    kw.update(cfg.env.overrides)
    try:
        return envs.config(cfg.env.name, **kw)
    except ValueError as e:
        raise ConfigError(f"env.name: {e}") from None
    except TypeError as e:
        raise ConfigError(f"env.overrides: {e}") from None


def _state_scale(cfg: Config, state_names) -> np.ndarray:
    n = len(state_names)
    for key in ("obs_offset", "obs_scale"):
        v = getattr(cfg.sac, key)
        if v and len(v) != n:
            raise ConfigError(f"sac.{key} has {len(v)} entries; the state {tuple(state_names)} has {n}")
    return np.asarray(cfg.sac.obs_scale, np.float32) if cfg.sac.obs_scale else np.ones(n, np.float32)


# --------------------------------------------------------------------------- defaults




def _ranges(spec, tube, names, dt: float, K: int):
    """(lo, hi, informed) per state variable: over the initial set, the tube's bounds and the
    planned reference at the steps; `informed` where more than the initial set bounds it."""
    lo = np.asarray([min(spec.initial.get(v, (0.0, 0.0))) for v in names], np.float64)
    hi = np.asarray([max(spec.initial.get(v, (0.0, 0.0))) for v in names], np.float64)
    informed = np.zeros(len(names), bool)
    c, h, _ = tube_table(tube, dt, K)
    for j, v in enumerate(tube.variables):
        i = names.index(v)
        lo[i], hi[i] = min(lo[i], float(np.min(c[:, j] - h[:, j]))), max(hi[i], float(np.max(c[:, j] + h[:, j])))
        informed[i] = True
    ref = reference_arrays(tube, names, dt, K)
    if ref is not None:
        lo, hi = np.minimum(lo, ref[0].min(0)), np.maximum(hi, ref[0].max(0))
        informed[:] = True
    return lo, hi, informed


def resolve(cfg: Config, spec, tube, env_cfg) -> Config:
    """`cfg` with every key it left to the run (None) chosen from the spec, the tube and the
    env (README, "Defaults"): the training aids, the discount, the observation's normalization,
    the reward's gains, the evaluation cadence and the budget. Explicit values stay."""
    import dataclasses as dc

    dt, horizon = float(env_cfg.dt), float(spec.horizon)
    K = int(round(horizon / dt))
    names = tuple(envs.dynamics(cfg.env.name, cfg.env.backend, _config=env_cfg).state_names)
    history_free = cfg.reward.kind != "sparse"
    has_ref = reference_arrays(tube, names, dt, K) is not None
    a, sc, r, run = cfg.aids, cfg.sac, cfg.reward, cfg.run
    pick = lambda v, d: d if v is None else v  # noqa: E731
    starts = pick(a.tube_starts, 0.9 if history_free else 0.0)
    features = pick(a.tube_features, bool(sc.time_aware))
    a = dc.replace(a, tube_starts=starts, tube_features=features,
                   tube_starts_reference=pick(a.tube_starts_reference, has_ref and starts > 0),
                   tube_lookahead=pick(a.tube_lookahead, (3 * dt, 10 * dt) if features else ()),
                   reference_input=pick(a.reference_input, has_ref and features),
                   episode_length=pick(a.episode_length,
                                       min(horizon, max(1.0, 30 * dt)) if history_free else 0.0))
    gamma = pick(sc.gamma, default_gamma(dt * a.action_repeat))
    lo, hi, informed = _ranges(spec, tube, names, dt, K)
    half = np.maximum(0.5 * (hi - lo), np.where(informed, 1e-3, 1.0))
    sc = dc.replace(sc, gamma=gamma,
                    obs_offset=pick(sc.obs_offset, tuple(float(v) for v in 0.5 * (hi + lo))),
                    obs_scale=pick(sc.obs_scale, tuple(float(v) for v in half)))
    if r.gains is None and r.kind == "tube":
        _, h, _ = tube_table(tube, dt, K)
        med = np.maximum(np.median(h, axis=0), 1e-6)
        gains = (1.0 / float(med[0]),) if tube.shape == "ball" else tuple(float(v) for v in 1.0 / (len(med) * med))
        r = dc.replace(r, gains=gains)
    run = dc.replace(run, total_steps=pick(run.total_steps, int(np.clip(2000 * K, 400_000, 4_000_000))),
                     eval_every=pick(run.eval_every, max(6400, 16 * K)))
    out = cfg.replace(aids=a, sac=sc, reward=r, run=run)
    validate(out)
    return out


def make_env(cfg: Config, spec, tube, *, training: bool, env_cfg=None):
    """The run's env stack (module doc) for `spec` and `tube`: the training env (`training`: with
    tube starts, the episode limit and action repeat) or the evaluation env. `env_cfg`: the env's
    config (default ``env_config(cfg, spec)``)."""
    a = cfg.aids
    env_cfg = env_cfg if env_cfg is not None else env_config(cfg, spec)
    env = envs.dynamics(cfg.env.name, cfg.env.backend, _config=env_cfg)
    if env_cfg.disturbance is not None:
        env = Disturbance(env, env_cfg.disturbance)
    ref = reference_arrays(tube, env.state_names, env.dt, env.num_steps, env.input_set)
    if training and a.tube_starts > 0:
        if a.tube_starts_reference and ref is None:
            raise ConfigError("aids.tube_starts_reference: the tube carries no planned reference "
                              "(plan it with tube.plan = true)")
        try:
            env = TubeStarts(env, tube, a.tube_starts, a.tube_starts_shrink, a.tube_starts_rates,
                             a.tube_starts_window, ref[0] if a.tube_starts_reference else None)
        except ValueError as e:
            raise ConfigError(f"aids.tube_starts: {e}") from None
    try:
        env = reward.wrap(env, cfg.reward, spec=spec, tube=tube, until=cfg.spec.until,
                          at=env_cfg.reward_at, evaluate=env_cfg.tube_evaluate)
    except ValueError as e:
        raise ConfigError(f"reward.kind = {cfg.reward.kind!r}: {e}") from None
    env = NonFiniteGuard(EpisodeLength(TimeAugmentation(env)))
    if a.tube_features:
        if a.reference_input and ref is None:
            raise ConfigError("aids.reference_input: the tube carries no planned reference "
                              "(plan it with tube.plan = true)")
        scale = _state_scale(cfg, env.state_names)[state_indices(tube.variables, env.state_names)]
        env = TubeFeatures(env, tube, a.tube_lookahead, scale, ref[1] if a.reference_input else None)
    if training and a.episode_length > 0:
        env = TrainingEpisodeLimit(env, max(1, int(round(a.episode_length / float(env.dt)))))
    if training and a.action_repeat > 1:
        env = ActionRepeat(env, a.action_repeat)
    return env


def build_task(cfg: Config, run_dir: str | None = None) -> Task:
    """Spec, tube and the evaluation and training envs of `cfg` (``validate``d here too). With
    `run_dir` (a resume, an evaluation), its tube is reused if it was made for this spec and
    [tube] (an error if not); if it has none, the new tube is saved there with its record."""
    validate(cfg)
    spec = spec_of(cfg)
    env_cfg = env_config(cfg, spec)
    tube = _run_tube(cfg, spec, env_cfg, run_dir)
    cfg = resolve(cfg, spec, tube, env_cfg)
    env = make_env(cfg, spec, tube, training=False, env_cfg=env_cfg)
    train_env = make_env(cfg, spec, tube, training=True, env_cfg=env_cfg)
    return Task(spec, tube, env, train_env, cfg)


# --------------------------------------------------------------------------- trainer, evaluator


def chunk_iterations(cfg: Config) -> int:
    """Vectorised env steps per training chunk: run.log_every (else run.eval_every) env steps,
    over num_envs and the action repeat."""
    every = cfg.run.log_every or cfg.run.eval_every
    return max(1, math.ceil(every / (cfg.sac.num_envs * cfg.aids.action_repeat)))


def build_trainer(cfg: Config, train_env, devices=None):
    """The SAC trainer of cfg.sac for `train_env` (``stt_rl.sac.make_train``), in chunks of
    ``chunk_iterations(cfg)``; `devices`: those of the data axis (default: as sac.num_devices)."""
    _state_scale(cfg, train_env.state_names)
    if cfg.sac.num_devices > len(jax.devices()):
        raise ConfigError(f"sac.num_devices={cfg.sac.num_devices}, but only {len(jax.devices())} devices")
    return sac.make_train(cfg.sac, train_env, chunk_iterations=chunk_iterations(cfg), devices=devices)


def build_evaluator(cfg: Config, task: Task, trainer, *, episodes: int | None = None,
                    keep_trajectories: bool = False):
    """``stt_rl.evaluator.make_evaluator`` of the run: `trainer`'s policy on the evaluation env of
    `task`, judged on its spec with spec.until, `episodes` rollouts (default run.eval_episodes),
    the action held as the training env holds it. Returns (evaluate(params, key), times)."""
    return make_evaluator(task.env, trainer.policy, task.spec, task.tube,
                          episodes=int(episodes or cfg.run.eval_episodes), until=cfg.spec.until,
                          keep_trajectories=keep_trajectories, action_repeat=trainer.action_repeat)


# --------------------------------------------------------------------------- compile cache


def use_compile_cache(enabled: bool = True, directory: str | None = None) -> str | None:
    """Switch JAX's persistent compilation cache on (`enabled`, run.compile_cache) or off; returns
    the folder in use. The folder is `directory` (the CLIs' --compile-cache), else
    $JAX_COMPILATION_CACHE_DIR, else ~/.cache/stt-rl/xla; never a config's, since loading from it
    runs native code. Functions that compile in over 0.2 s are stored there, keyed by their
    program, shapes, flags and jax version."""
    if not enabled:
        jax.config.update("jax_enable_compilation_cache", False)
        compilation_cache.reset_cache()
        return None
    if directory:
        path, where = directory, "--compile-cache"
    elif os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        path, where = os.environ["JAX_COMPILATION_CACHE_DIR"], "$JAX_COMPILATION_CACHE_DIR"
    else:
        path, where = os.path.join("~", ".cache", "stt-rl", "xla"), "the compile cache"
    path = os.path.abspath(os.path.expanduser(path))
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as e:
        raise ConfigError(f"{where}: cannot create {path}: {e.strerror}") from None
    if not os.access(path, os.W_OK):
        raise ConfigError(f"{where}: {path} is not writable")
    jax.config.update("jax_enable_compilation_cache", True)
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.2)
    compilation_cache.reset_cache()  # JAX decides once per process whether to use the cache: decide again
    return path
