"""The run assembled in one place: spec -> tube -> env -> wrappers -> reward -> trainer -> evaluator.

    cfg = load_config("experiments/paper/cartpole.toml", ["run.seed=1"])   # config.load + the rules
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

import json
import math
import os
import sys
import time
import tomllib
from typing import Any, NamedTuple

import jax
import numpy as np

import envs
from envs.aids import (ActionRepeat, ReferenceFeedback, TrainingEpisodeLimit, TubeFeatures, TubeStarts,
                       reference_arrays, reference_tracker)
from envs.base import fill_initial, state_indices
from envs.wrappers import Disturbance, EpisodeLength, NonFiniteGuard, TimeAugmentation
from stt_rl import config as config_mod
from stt_rl import config_io
from stt_rl import defaults, plan, reward, sac, stl, tubes
from stt_rl.compile_cache import use_compile_cache
from stt_rl.rundir import RUN_FILE, TUBE_FILE, fresh_run_dir, save_run_tube, spec_digest
from stt_rl.config import Config, ConfigError, TubeConfig
from stt_rl.evaluator import make_evaluator
from stt_rl.stl import SpecError
from stt_rl.stl.constant import check_constant
from stt_rl.tubes import TubeInfeasibleError, TubeTimeoutError

__all__ = ["Task", "load_config", "validate", "resolve", "spec_of", "env_config", "tube_settings",
           "tube_of", "plan_settings",
           "make_env", "build_task", "chunk_iterations", "build_trainer", "build_evaluator",
           "fresh_run_dir", "run_record", "save_run_tube", "use_compile_cache", "TUBE_FILE", "RUN_FILE",
           "USER_ERRORS", "error_line"]

DWELL_SLACK = 0.5  # tube.dwell_slack's default: each eventuality met in the first half of its window
PLAN_KEYS = ("plan", "input_fraction", "margin_share", "widen", "dwell", "dwell_slack")
SYNTHESIS_KEYS = tuple(k for k in TubeConfig.__dataclass_fields__ if k not in ("path",) + PLAN_KEYS)
# env.overrides that the run itself sets: a second place to give them would be ambiguous.
_RUN_OWNED = {"tube": "the tube is [tube]", "reward_gains": "set reward.gains",
              "auto_reset": "the trainer resets finished episodes itself",
              "time_feature": "the time-aware observation is part of every run"}


# What a user's input can cause while a run is built: the CLIs print error_line(e) and exit 2.
USER_ERRORS = (ConfigError, SpecError, TubeInfeasibleError, TubeTimeoutError, plan.PlanInfeasibleError)


def error_line(e: BaseException) -> str:
    """The one-line message of a user error `e` (one of USER_ERRORS), with its kind first (an
    error class may name its own: ``kind``)."""
    kind = getattr(type(e), "kind", None) or (
        "spec" if isinstance(e, SpecError) else "tube" if isinstance(e, USER_ERRORS[2:]) else "config")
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
    # Each key's own range is config.check's (above); these are the rules between keys. Aids
    # left out (None) are chosen by `resolve`, which validates its result again.
    for key in ("tube_starts_rates", "tube_starts_window", "tube_starts_reference"):
        if getattr(a, key) and a.tube_starts is not None and not a.tube_starts > 0:
            raise ConfigError(f"aids.{key} needs aids.tube_starts > 0 (it shapes the tube starts)")
    w = a.tube_starts_window
    if w and (len(w) != 2 or not 0.0 <= w[0] < w[1]):
        raise ConfigError(f"aids.tube_starts_window must be [a, b] seconds with 0 <= a < b, got {list(w)}")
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
    if a.reference_feedback and a.action_repeat > 1:
        raise ConfigError(f"aids.reference_feedback needs aids.action_repeat = 1 (the tracker's feedback "
                          f"acts every step; got {a.action_repeat})")
    defaults.check_preset(cfg.sac.preset)
    n, b, d = cfg.sac.num_envs, cfg.sac.batch_size, cfg.sac.num_devices  # None: the preset's (resolve)
    if d and n is not None and b is not None and (n % d or b % d):
        raise ConfigError(f"sac.num_devices={d} must divide sac.num_envs={n} and sac.batch_size={b}")
    if n and cfg.sac.buffer_size is not None and cfg.sac.buffer_size // n < 2:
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
    """What the planned tube depends on besides the synthesis settings: tube.plan and its keys
    (tube.widen only when on, tube.dwell and dwell_slack only when set, so run directories from
    before they were keys still resume)."""
    return {k: getattr(cfg.tube, k) for k in PLAN_KEYS
            if (k != "widen" or cfg.tube.widen) and getattr(cfg.tube, k) is not None}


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
    """``plan.plan_tube`` for the run's system: the model its backend gives the planner
    (``env.planning_flow``: the MJX turtlebot's driven unicycle, whose speeds are state), else
    its analytic model where it has one (a plan through contact dynamics on a CPU is slow),
    else its backend's."""
    reg = envs.registration(cfg.env.name)
    bare = envs.dynamics(cfg.env.name, cfg.env.backend, _config=env_cfg)
    if cfg.env.backend != "analytic" and getattr(bare, "planning_flow", None) is None and reg.analytic is not None:
        bare = envs.dynamics(cfg.env.name, "analytic", _config=env_cfg)
    milp = {k: v for k, v in kw.items() if k not in ("shape", "variables", "until")}
    settings = plan.PlanSettings(input_fraction=float(cfg.tube.input_fraction), seed=int(cfg.run.seed))
    until = kw.get("until", "paper")

    def plan_for(s, reference=None, variables=None, start=None, attempt=False):
        return plan.plan_tube(s, bare, shape=kw.get("shape", "rect"), variables=variables or kw.get("variables"),
                              settings=settings, until=until, margin_share=float(cfg.tube.margin_share),
                              milp=milp, widen=bool(cfg.tube.widen), reference=reference, start=start,
                              attempt=attempt)

    seconds = float(env_cfg.dt) if cfg.tube.dwell is None else float(cfg.tube.dwell)
    slack = DWELL_SLACK if cfg.tube.dwell_slack is None else float(cfg.tube.dwell_slack)
    return plan.plan_whole(plan_for, spec, dwell=seconds, slack=slack, dt=float(env_cfg.dt), until=until,
                           times=settings.replan)


def run_record(cfg: Config, spec, env_dt: float) -> dict:
    """What a run directory's tube was made for (``run.json``): the sha256 of the spec (formula,
    variables, horizon, regions, initial set) and the tube's source (tube.path or the resolved
    synthesis settings), as JSON values."""
    tube = {"path": cfg.tube.path} if cfg.tube.path else {"settings": tube_settings(cfg, env_dt),
                                                          "plan": plan_settings(cfg)}
    return json.loads(json.dumps({"schema": "stt-rl/run", "schema_version": 1,
                                  "spec_sha256": spec_digest(spec), "tube": tube}))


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
    if cfg.env.dt is not None:
        kw["dt"] = cfg.env.dt
    kw.update(cfg.env.overrides)
    try:
        base = envs.config(cfg.env.name, **kw)
        if spec.initial and "initial" not in cfg.env.overrides:
            kw["initial"] = fill_initial(spec.initial, dict(base.initial), cfg.env.name)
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


def resolve(cfg: Config, spec, tube, env_cfg) -> Config:
    """`cfg` with every key it left to the run (None) chosen from the spec, the tube and the
    env (``stt_rl.defaults.choose``; README, "Defaults"), validated again. Explicit values stay."""
    names = tuple(envs.dynamics(cfg.env.name, cfg.env.backend, _config=env_cfg).state_names)
    out = defaults.choose(cfg, spec, tube, float(env_cfg.dt), names)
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
    if a.reference_feedback:
        tracker = reference_tracker(tube, env.state_names, env.dt, env.num_steps)
        if tracker is None:
            raise ConfigError("aids.reference_feedback: the tube carries no planned reference with its "
                              "TVLQR gains (plan it with tube.plan = true)")
        env = ReferenceFeedback(env, tracker)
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


def build_task(cfg: Config, run_dir: str | None = None, mark=None) -> Task:
    """Spec, tube and the evaluation and training envs of `cfg` (``validate``d here too). With
    `run_dir` (a resume, an evaluation), its tube is reused if it was made for this spec and
    [tube] (an error if not); if it has none, the new tube is saved there with its record.
    `mark(phase)`: called as "build" before the tube and as "tube" after it (stt_rl.timings)."""
    mark = mark or (lambda phase: None)
    validate(cfg)
    spec = spec_of(cfg)
    check_constant(spec)
    env_cfg = env_config(cfg, spec)
    mark("build")
    tube = _run_tube(cfg, spec, env_cfg, run_dir)
    mark("tube")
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
