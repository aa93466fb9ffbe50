"""Run configuration: frozen dataclasses, one per TOML section, with defaults and docstrings.

    cfg = load("experiments/quickstart.toml", ["sac.num_envs=256", "run.seed=3"])
    cfg.sac.num_envs  # 256

Overrides are ``section.key=value``, the value a TOML literal (``3``, ``1e-3``, ``true``, ``"mjx"``,
``[256, 256]``; a bare word that is not one is a string); table-valued keys take dotted sub-keys
(``env.overrides.mass=2.0``). An unknown section or key is an error listing the valid ones, a key
of an earlier version one naming its new place, a value of the wrong type one naming the key.

Paths inside a config file (``spec.path``, ``tube.path``) are relative to that file; paths given
on the command line are relative to the current directory, and so is ``run.out_dir``.
"""
from __future__ import annotations

import dataclasses
import os
import typing
from dataclasses import dataclass, field
from typing import Optional, Union

from stt_rl.config_io import (ConfigError, bound, build_section, check_bound, dumps_tables, parse_override,
                              read_toml)

__all__ = ["Config", "EnvConfig", "SpecConfig", "TubeConfig", "RewardConfig", "SACConfig", "AidsConfig",
           "RunConfig", "ConfigError", "MOVED", "SECTIONS", "BOUNDS", "load", "from_dict", "apply_overrides",
           "check", "to_dict", "dumps", "parse_override"]


@dataclass(frozen=True)
class EnvConfig:
    """[env]: which environment, and constructor overrides for ``envs.make``."""

    name: str = "turtlebot"
    """Environment name for ``envs.make``: turtlebot, cartpole, spacecraft, or a registered name
    (``envs.register``, or ``factory`` below)."""
    factory: str = ""
    """Bring your own system: ``"pkg.module:attr"`` or ``"path/to/file.py:attr"`` (relative to the
    config file), loaded with ``envs.load_factory`` before the env is built; ``attr`` is a
    registration or an ``analytic(cfg)`` callable. ``name`` must then be its name (or left out)."""
    backend: str = "analytic"
    """"analytic" (closed-form JAX) or "mjx"."""
    dt: Optional[float] = None
    """Control step in seconds; None keeps the environment's default."""
    overrides: dict = field(default_factory=dict)
    """Fields of the env's config (``envs.config``): model parameters, ``horizon``, ``initial``,
    ``substeps``, ``disturbance`` (a bound), ``reward_at``, ``tube_evaluate``."""


@dataclass(frozen=True)
class SpecConfig:
    """[spec]: the STL specification the run must satisfy."""

    path: str = ""
    """A spec TOML (README, "Write your own spec"), relative to the config file; or give the spec
    inline with the keys below."""
    variables: tuple[str, ...] = ()
    """Inline spec: the state variables, in order (used when ``formula`` is set)."""
    horizon: Optional[float] = None
    """Inline spec: t_f in seconds."""
    formula: str = ""
    """Inline spec: the STL formula text (README, "Write your own spec")."""
    regions: dict = field(default_factory=dict)
    """Inline spec: named regions, as in a spec file's [spec.regions]."""
    initial: dict = field(default_factory=dict)
    """Inline spec: the initial box, as in a spec file's [spec.initial]."""
    until: str = "paper"
    """Until semantics for the monitor: "paper" or "standard"."""


@dataclass(frozen=True)
class TubeConfig:
    """[tube]: load a tube (``path``), or synthesize one from the spec with these settings.

    The synthesis keys are those of a spec file's ``[tube]`` table (the fields of
    ``stt_rl.tubes.SynthesisSettings``). A key left out takes the value of the ``[tube]`` table of
    the spec file named by ``spec.path``, if it has one, else the synthesizer's default; so this
    table overrides the spec file's. Two keys default to the run's instead: ``dt`` to the env's step
    (the tube's guarantee holds at the sampling period the monitor judges), and ``until`` to
    ``spec.until``. With ``path`` the tube is loaded as it is: the synthesis keys are not used
    (``tube.path=...`` on the command line replaces a config's synthesized tube).
    """

    path: str = ""
    """A tube JSON to load (relative to the config file); empty: synthesize from the spec."""
    shape: Optional[str] = None
    """"rect" (hyper-rectangle) or "ball" (spherical) tube; with ``path``, checked against the file."""
    variables: Optional[tuple[str, ...]] = None
    """The state variables the tube constrains (default: those the formula reads)."""
    basis: Optional[str] = None
    """"bspline" or "bernstein" curves."""
    degree: Optional[int] = None
    """Degree of the tube's curves (3 for a B-spline, 6 for Bernstein)."""
    segments: Optional[int] = None
    """Knot spans of the B-spline (default: about one per second, 8..40)."""
    cell: Optional[float] = None
    """Length of the convex-hull cells in seconds (default: half a span)."""
    or_cell: Optional[float] = None
    """Pieces (s) on which a disjunction over an interval picks one disjunct (default: a span)."""
    eta: Optional[Union[float, dict]] = None
    """Minimum width (rect: a number or {variable: width}) or radius (ball)."""
    dt: Optional[float] = None
    """The sampling period the guarantee is for (default: the env's dt)."""
    max_witnesses: Optional[int] = None
    """Candidate witness windows per eventually/until chunk."""
    witness_room: Optional[float] = None
    """Share of an eventually/until window left to its witness (default 0; 0.5 in the planner's retry)."""
    smoothness: Optional[float] = None
    """Weight of the L1 second-difference regulariser."""
    width_weight: Optional[float] = None
    """Weight of the pull of the widths (rect) or the radius (ball) towards ``target_width``."""
    target_width: Optional[Union[float, dict]] = None
    """Preferred width per variable (rect) or radius (ball) where the spec leaves room."""
    time_limit: Optional[float] = None
    """MILP wall-clock limit in seconds."""
    node_limit: Optional[int] = None
    """MILP branch-and-bound nodes after which its best solution is taken (0: no limit)."""
    mip_gap: Optional[float] = None
    """Relative MILP gap at which the solver stops."""
    keep_margin: Optional[float] = None
    """The smoothing LP keeps this fraction of the best margin."""
    until: Optional[str] = None
    """Until semantics the tube is certified for (default: ``spec.until``)."""
    bounds: Optional[dict] = None
    """{variable: [lo, hi]} ranges of the tube functions (default: from the spec)."""
    plan: bool = True
    """Dynamics-aware tube (``stt_rl.plan``): plan a reference the system can fly within
    ``input_fraction`` of its input set, warm started from the MILP tube's centre, and certify
    the widest tube around it. false: the MILP tube alone (the dynamics ignored)."""
    input_fraction: float = 0.85
    """With ``plan``: the share of the input set the reference may use (the rest: feedback's)."""
    margin_share: float = 0.3
    """With ``plan``: the planned tube keeps at least this share of the reference's robustness as
    its certified margin, 0.9 of it once widened (the rest is width)."""
    widen: bool = True
    """With ``plan``: let the tube out, time by time, to the room the spec leaves around the
    reference (wide in open space, narrow in a slot; ``stt_rl.plan.room``), certified again. false:
    one room everywhere, as narrow as the tightest moment (a needle of a reward for SAC)."""
    dwell: Optional[float] = None
    """With ``plan``: plan the reference for a stronger spec -- every eventuality F[a,b] phi met
    before the last ``dwell_slack`` share of its window and held ``dwell`` seconds
    (``stt_rl.plan.dwell``) -- and certify the tube for the spec itself, so a policy that lags
    the reference still meets the spec; where no plan meets the stronger spec, plan for the spec.
    None: one env step; 0: off."""
    dwell_slack: Optional[float] = None
    """With ``dwell``: the share of each eventuality's window left free at its end (None: 0.5)."""


@dataclass(frozen=True)
class RewardConfig:
    """[reward]: which reward the agent is trained on (the monitor always judges the spec)."""

    kind: str = "tube"
    """"tube" (the paper's STT reward), "funnel" (r = rho(x) - gamma_L(t)) or "sparse"
    (the spec's robustness at the end of the episode, 0 before)."""
    gains: Optional[tuple[float, ...]] = None
    """Per-dimension tube gains k_i (rect) or the one gain k (ball). Default: k_i = 1 / (d median_t
    h_i(t)) (rect, d dimensions), 1 / median_t r(t) (ball): 1 at the centre. [] keeps the env's (1)."""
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
    """[sac]: the time-aware Soft Actor-Critic's own hyper-parameters (``stt_rl.sac.make_train``).
    The keys marked (preset) default to the preset's value (``stt_rl.defaults.PRESETS``)."""

    preset: str = "auto"
    """"cpu" (the case studies' 2-core CPU settings), "gpu" (more envs, a larger batch, a longer
    budget) or "auto" (``defaults.AUTO_ON_GPU``). It fills only the keys a config leaves out."""
    num_envs: Optional[int] = None
    """Parallel environments, stepped together (sharded over devices) (preset)."""
    batch_size: Optional[int] = None
    """Transitions per gradient update (global, over all devices) (preset)."""
    updates_per_step: Optional[int] = None
    """Gradient updates per vectorised env step, i.e. per num_envs transitions (preset)."""
    hidden_sizes: tuple[int, ...] = (128, 128)
    """Widths of the actor's and critics' hidden layers."""
    layer_norm: bool = False
    """Layer norm after each hidden Dense layer."""
    learning_rate: Optional[float] = None
    """Adam step size for actor, critics and temperature (preset)."""
    gamma: Optional[float] = None
    """Discount per transition. Default: 1 - dt' / 3 s (dt' = dt x aids.action_repeat) clipped to
    [0.9, 0.999]: the agent looks about 3 s ahead whatever dt is."""
    tau: float = 0.005
    """Polyak rate of the target critics."""
    buffer_size: Optional[int] = None
    """Replay capacity in transitions (rounded down to a multiple of num_envs) (preset)."""
    learning_starts: Optional[int] = None
    """Transitions collected with uniform random actions before the policy acts and learns (preset)."""
    target_entropy: Optional[float] = None
    """Target entropy of the temperature loss; None: -action_size."""
    init_alpha: float = 1.0
    """Initial temperature."""
    actor_starts: Optional[int] = None
    """Transitions before the actor and the temperature first update (the critic's burn-in); 0: from
    learning_starts. Default: run.eval_every with aids.reference_feedback, else 0."""
    actor_zero_init: Optional[bool] = None
    """The actor's mean head starts at zero (a zero first action). Default: aids.reference_feedback."""
    reward_normalize: Optional[bool] = None
    """The updates learn from r / mean |r| of the warm-up's transitions, fixed at the first update
    (reward_scale): unit-size rewards whatever the tube's width. Default: aids.reference_feedback."""
    actor_reg: float = 0.0
    """beta of a pull towards the zero action, beta |Q| E[|tanh(mu)|^2] in the actor's loss; 0: off."""
    max_grad_norm: float = 0.0
    """Clip gradients to this global norm; 0 turns clipping off."""
    time_aware: bool = True
    """Feed t / t_f (the observation entry after the state) to actor and critics; false drops it
    (the ablation; the tube features go with it)."""
    obs_offset: Optional[tuple[float, ...]] = None
    """Subtracted from the physical state before the networks. Default: the middle of each state
    variable's range over the tube, the planned reference and the initial set; [] for 0."""
    obs_scale: Optional[tuple[float, ...]] = None
    """The physical state is divided by this after the offset. Default: half of that range (at
    least 1 where only the initial set bounds a variable); [] for 1."""
    num_seeds: int = 1
    """Independent seeds trained at once with vmap (seed i uses run.seed + i)."""
    num_devices: int = 0
    """Devices of the "data" mesh axis; 0: the most of jax.devices() (all hosts after
    jax.distributed.initialize()) that divides num_envs and batch_size."""


@dataclass(frozen=True)
class AidsConfig:
    """[aids]: training aids (``envs.aids``, composed by ``stt_rl.task``). A key left out is
    chosen by ``stt_rl.task.resolve`` from the spec, the tube and the env (README, "Defaults").
    None changes what the policy is judged on: the evaluation env starts at t = 0 in the spec's
    initial set, runs the full horizon at dt, and the STL monitor decides."""

    tube_starts: Optional[float] = None
    """Probability that a training episode starts at a random time t0 inside the tube (``envs.aids.
    TubeStarts``), not at t = 0 in the initial set; 0: off. Default with a history-free reward (tube,
    funnel): 0.9, or 0.5 where the policy corrects the tracker (aids.reference_feedback); else 0."""
    tube_starts_shrink: float = 0.5
    """Tube starts are drawn inside the tube shrunk about its centre by this factor, in [0, 1]."""
    tube_starts_rates: bool = False
    """Tube starts also set the rate of each tube variable v (the state variable v_dot) to the tube
    centre's rate at t0, so that the whole start state follows the tube (needs such variables)."""
    tube_starts_reference: Optional[bool] = None
    """Tube starts take the state variables the tube does not constrain (velocities, a heading)
    from the tube's planned reference at t0 (each jittered within the initial set's half-width x
    tube_starts_shrink), so that a start mid-manoeuvre has the manoeuvre's speed. Default: on
    when the tube carries a reference (``tube.plan``)."""
    tube_starts_window: tuple[float, ...] = ()
    """[a, b] seconds: tube starts draw their time t0 in [a, b] (empty: anywhere in the horizon)."""
    tube_features: Optional[bool] = None
    """The observation also carries the normalized tube error (x_i - c_i(t)) / h_i(t) and the tube
    centre's rate c_i'(t) (over sac.obs_scale_i), per tube dimension: functions of [x, t], in the
    tube's coordinates (``envs.aids.TubeFeatures``). Needs sac.time_aware. Default: sac.time_aware."""
    tube_lookahead: Optional[tuple[float, ...]] = None
    """With tube_features: also the centre's move ahead, (c_i(t + d) - c_i(t)) / h_i(t) for each
    d (seconds) here, clipped at the horizon: where the tube goes next, as a tracking controller's
    preview of its reference (still a function of t alone). Default: [3 dt, 10 dt]."""
    reference_input: Optional[bool] = None
    """With tube_features: also the planned reference's input u*(t) over its limit, a function of
    t alone (the feed-forward a tracking controller adds its feedback to). Default: on when the
    tube carries a reference."""
    reference_feedback: Optional[bool] = None
    """The policy's action is a correction to the planned reference's own tracker: the input is
    sat(sat(u*(t) - K(t) (x - x*(t))) + u_pi), with the TVLQR gains K the tube file records
    (``envs.aids.ReferenceFeedback``; residual policy learning). Part of the controller: the
    evaluation and an exported policy apply it too. Needs aids.action_repeat = 1. Default: on
    when the tube carries a reference with its gains (``tube.plan``)."""
    episode_length: Optional[float] = None
    """Seconds: training episodes end after this long, wherever they started, as a truncation (the
    critic bootstraps there); evaluation episodes always run the full horizon. 0: full episodes.
    Default: max(1 s, 30 dt), at most the horizon, with a history-free reward; else 0."""
    action_repeat: int = 1
    """Hold each action for this many env steps (the controller's sampling period is action_repeat *
    dt): one transition spans them, its reward is their sum, and gamma discounts per transition.
    Evaluation holds the mean action the same way; the monitor still judges every dt sample."""


@dataclass(frozen=True)
class RunConfig:
    """[run]: length, evaluation, output."""

    total_steps: Optional[int] = None
    """Training length in env steps summed over environments (transitions x aids.action_repeat).
    Default: 2000 x the horizon's steps, clipped to [400k, 4M] (a cap: see stop_at_satisfaction),
    times the sac.preset's budget_scale (``stt_rl.defaults.PRESETS``; cpu 1)."""
    seed: int = 0
    """Seed of everything: networks, exploration, env resets, evaluation."""
    eval_every: Optional[int] = None
    """Evaluate (and checkpoint) every this many env steps. Default: max(6400, 16 x the horizon's
    steps), an evaluation then costing about a tenth of the training between two on a CPU, and at
    least the preset's eval_vector_steps vector steps (num_envs x aids.action_repeat env steps)."""
    eval_episodes: int = 1000
    """Deterministic rollouts per evaluation."""
    final_eval_episodes: int = 1000
    """Rollouts of the final evaluation (eval.json)."""
    out_dir: str = "runs/run"
    """Run directory (relative to the current directory)."""
    keep_checkpoints: int = 3
    """Keep the last k checkpoints (plus the best, by satisfaction then robustness)."""
    stop_at_satisfaction: bool = True
    """Stop at an evaluation that satisfies the spec on every rollout, if one from other starts agrees."""
    log_every: int = 0
    """Progress/metrics granularity in env steps (0: eval_every). Divides eval_every."""
    progress: bool = True
    """Print a progress line to stderr after each chunk."""
    tensorboard: bool = True
    """Write TensorBoard events to the run directory."""
    figures: bool = True
    """Draw figures at the end of the run."""
    compile_cache: bool = True
    """Use JAX's persistent compilation cache (the train and evaluate CLIs): a rerun whose compiled
    functions have the same shapes and settings (another seed, a resume) loads them instead of
    compiling again. Only on or off here: the folder is ``--compile-cache DIR``, else
    $JAX_COMPILATION_CACHE_DIR, else ~/.cache/stt-rl/xla (``stt_rl.task.use_compile_cache``)."""


@dataclass(frozen=True)
class Config:
    """The run config: one field per TOML table, and the file it was read from (``source``)."""

    env: EnvConfig = field(default_factory=EnvConfig)
    spec: SpecConfig = field(default_factory=SpecConfig)
    tube: TubeConfig = field(default_factory=TubeConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    sac: SACConfig = field(default_factory=SACConfig)
    aids: AidsConfig = field(default_factory=AidsConfig)
    run: RunConfig = field(default_factory=RunConfig)
    source: Optional[str] = field(default=None, compare=False)
    """The TOML file this config was loaded from (None: built in code); errors name it."""

    def replace(self, **sections) -> "Config":
        """A copy with the given sections (or ``source``) replaced."""
        return dataclasses.replace(self, **sections)


SECTIONS: dict[str, type] = {f.name: f.default_factory for f in dataclasses.fields(Config)  # type: ignore[misc]
                             if f.name != "source"}
_PATH_KEYS = {("spec", "path"), ("tube", "path")}

# Keys of earlier versions, and where they went: a config that still has one gets an error
# that names the new key instead of "unknown key".
MOVED = {("sac", k): f"aids.{k}" for k in ("tube_starts", "tube_starts_shrink", "tube_starts_rates",
                                           "tube_starts_window", "tube_features", "tube_lookahead",
                                           "action_repeat")}
MOVED["sac", "train_episode_length"] = "aids.episode_length"


# The range of every numeric key (each entry of a list key); a float key not listed must still be
# finite. None ("chosen by stt_rl.task.resolve") is always valid, and the resolved values are
# checked again (``check``, from ``stt_rl.task.validate``). The tube's synthesis keys are
# checked by ``stt_rl.tubes.SynthesisSettings`` (also from ``validate``), the cross-key rules by
# ``validate`` itself.
BOUNDS = {sec: {k: bound(v) for k, v in rules.items()} for sec, rules in {
    "env": {"dt": "> 0"},
    "spec": {"horizon": "> 0"},
    "tube": {"input_fraction": "(0, 1]", "margin_share": "(0, 1)", "dwell": ">= 0",
             "dwell_slack": "[0, 1)"},
    "reward": {"gains": "> 0", "funnel_gamma0": ">= 0", "funnel_rate": "> 0", "scale": "> 0"},
    "sac": {"num_envs": ">= 1", "batch_size": ">= 1", "updates_per_step": ">= 1",
            "hidden_sizes": ">= 1 nonempty", "learning_rate": "> 0", "gamma": "(0, 1]",
            "tau": "(0, 1]", "buffer_size": ">= 1", "learning_starts": ">= 0", "init_alpha": "> 0",
            "max_grad_norm": ">= 0", "obs_scale": "> 0", "num_seeds": ">= 1", "num_devices": ">= 0",
            "actor_starts": ">= 0", "actor_reg": ">= 0"},
    "aids": {"tube_starts": "[0, 1]", "tube_starts_shrink": "[0, 1]", "tube_starts_window": ">= 0",
             "tube_lookahead": "> 0", "episode_length": ">= 0", "action_repeat": ">= 1"},
    "run": {"total_steps": ">= 1", "seed": "[0, 4294967295]", "eval_every": ">= 1",
            "eval_episodes": ">= 1", "final_eval_episodes": ">= 1", "keep_checkpoints": ">= 1",
            "log_every": ">= 0"},
}.items()}
_FINITE = bound("finite")
_CHECKED_ELSEWHERE = {"tube", "env.overrides"}  # tubes.SynthesisSettings; the env's own config


def _check_value(sec: str, key: str, value) -> None:
    """A ConfigError naming ``sec.key`` unless `value` is within the key's BOUNDS (finite, at least)."""
    b = BOUNDS.get(sec, {}).get(key)
    if b is None and (sec in _CHECKED_ELSEWHERE or f"{sec}.{key}" in _CHECKED_ELSEWHERE):
        return
    check_bound(f"{sec}.{key}", value, b or _FINITE)


def check(cfg: "Config") -> None:
    """Every key of `cfg` within its BOUNDS (a ConfigError naming the first that is not)."""
    for sec in SECTIONS:
        section = getattr(cfg, sec)
        for f in dataclasses.fields(section):
            _check_value(sec, f.name, getattr(section, f.name))


def _check_key(sec: str, key: str, value) -> None:
    """The errors of keys that moved or changed meaning, before the generic type check."""
    if (sec, key) in MOVED:
        raise ConfigError(f"{sec}.{key} has moved to {MOVED[sec, key]} (the training aids have "
                          f"their own table, [aids])")
    if (sec, key) == ("tube", "options"):
        raise ConfigError("tube.options is gone: give the synthesis settings as keys of [tube] "
                          "itself, as in a spec file's [tube] table (e.g. width_weight = 1.0)")
    if (sec, key) == ("run", "compile_cache") and not isinstance(value, bool):
        raise ConfigError(f"run.compile_cache: true or false, got {value!r}; a config only switches "
                          "the cache on or off: its folder is set by --compile-cache DIR or "
                          "$JAX_COMPILATION_CACHE_DIR (default ~/.cache/stt-rl/xla)")


def _section(name: str, values: dict, base=None):
    for k, v in values.items():
        _check_key(name, k, v)
    out = build_section(SECTIONS[name], name, values, base)
    for k in values:
        _check_value(name, k, getattr(out, k))
    return out


def from_dict(d: dict, *, base_dir: str | os.PathLike | None = None, base: Config | None = None) -> Config:
    """A Config from a nested dict `d` (a parsed TOML file) over `base` (default: the defaults);
    paths resolve against `base_dir`."""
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
            f = values.get("factory") if sec == "env" else None
            if isinstance(f, str) and ".py:" in f:  # a file's path, relative to this config
                path, attr = f.rsplit(":", 1)
                values["factory"] = f"{_resolve(path, base_dir)}:{attr}"
        sections[sec] = _section(sec, values, getattr(base, sec))
    return base.replace(**sections)


def _resolve(path, base_dir) -> str:
    if not isinstance(path, str):
        return path  # the type check reports it
    p = os.path.expanduser(path)
    return p if os.path.isabs(p) else os.path.normpath(os.path.join(os.fspath(base_dir), p))


def _takes_table(tp) -> bool:
    return tp is dict or dict in typing.get_args(tp)


def apply_overrides(cfg: Config, overrides) -> Config:
    """`cfg` with the ``section.key=value`` strings of `overrides` applied in order
    (``section.table.sub=value`` sets one entry of a table-valued key)."""
    for text in overrides:
        sec, key, subkeys, value = parse_override(text)
        if sec not in SECTIONS:
            raise ConfigError(f"unknown section {sec!r} in {text!r}; valid sections: {', '.join(SECTIONS)}")
        section = getattr(cfg, sec)
        if subkeys:
            _check_key(sec, key, {})
            hints = typing.get_type_hints(SECTIONS[sec])
            if key not in hints or not _takes_table(hints[key]):
                raise ConfigError(f"{sec}.{key} is not a table: {text!r} cannot set a sub-key")
            current = getattr(section, key)
            table = dict(current) if isinstance(current, dict) else {}
            node = table
            for s in subkeys[:-1]:
                node[s] = dict(node.get(s, {}))
                node = node[s]
            node[subkeys[-1]] = value
            value = table
        cfg = cfg.replace(**{sec: _section(sec, {key: value}, section)})
    return cfg


def load(path: str | os.PathLike | None = None, overrides=()) -> Config:
    """The config of the TOML file `path` (the defaults when None) with the CLI `overrides`
    (``section.key=value`` strings) applied. Types only: ``stt_rl.task.load_config`` also checks
    the rules between settings."""
    cfg = Config()
    if path is not None:
        data = read_toml(path)
        try:
            cfg = from_dict(data, base_dir=os.path.dirname(os.path.abspath(path)))
        except ConfigError as e:
            raise ConfigError(f"{os.fspath(path)}: {e}") from None
        cfg = cfg.replace(source=os.fspath(path))
    return apply_overrides(cfg, overrides)


def to_dict(cfg: Config) -> dict:
    """{section: {key: value}} of every field of `cfg`."""
    return {sec: {f.name: getattr(getattr(cfg, sec), f.name) for f in dataclasses.fields(getattr(cfg, sec))}
            for sec in SECTIONS}


def dumps(cfg: Config) -> str:
    """TOML text that ``load`` reads back to the same Config (None values are left out)."""
    return dumps_tables(to_dict(cfg), "# resolved stt-rl config")
