"""The defaults of a run: every key a config leaves out (None), chosen from the spec, the tube
and the env (README, "Defaults"). A minimal config (env name, spec, tube shape, out_dir) trains
with these:

- aids: tube starts 0.9, 0.5 with the reference's tracker (0 with a sparse reward, which judges the whole trajectory), from the
  planned reference's states where the tube has one; tube features when the policy is time-aware,
  with a (3 dt, 10 dt) lookahead and the reference's input; the policy a correction to the
  reference's TVLQR tracker where the tube carries its gains; training episodes of max(1 s, 30 dt);
- sac.gamma: 1 - dt' / 3 s, clipped to [0.9, 0.999] (``default_gamma``);
- with the reference's tracker: the actor's mean head starts at zero and the critic learns alone
  until the first evaluation (sac.actor_zero_init, sac.actor_starts);
- sac.obs_offset / obs_scale: the centre and half-range of the initial set, the tube's bounds and
  the reference;
- reward.gains: about 1 at the tube's centre (1 / (d x median half-width), 1 / median radius);
  with the tracker, the updates' rewards normalized by the warm-up's mean |r| (sac.reward_normalize);
- run.total_steps 2000 x the horizon's steps in [400k, 4M], run.eval_every max(6400, 16 x steps);
- sac.num_envs, batch_size, updates_per_step, learning_rate, buffer_size, learning_starts: the
  values of the preset (sac.preset, ``PRESETS``), which also scales the budget and spaces the
  evaluations (``preset_steps``); "auto" is AUTO_ON_GPU ("gpu") on a GPU backend, else "cpu".

The SAC trainer imports this module (the presets and ``default_gamma``, for a SACConfig handed
to it directly), so it imports nothing of the env stack at module level (``choose`` does).
"""
from __future__ import annotations

import dataclasses

import jax
import numpy as np

from stt_rl.config import Config
from stt_rl.config_io import ConfigError

__all__ = ["choose", "PRESETS", "PRESET_KEYS", "PRESET_CHOICES", "preset_name", "check_preset", "apply_preset",
           "preset_steps", "preset_line", "default_gamma", "GAMMA_HORIZON_S"]

# sac.preset: the values of the SAC keys a config leaves out (None), and two rules of the run's
# defaults (``preset_steps``): run.total_steps' default times budget_scale, run.eval_every's at
# least eval_vector_steps vector steps (num_envs x aids.action_repeat env steps each). One table,
# to be retuned from GPU measurements (README, "Defaults").
PRESETS = {
    # today's defaults: the settings that trained the case studies on the 2-core CPU
    "cpu": {"num_envs": 64, "batch_size": 256, "updates_per_step": 8, "learning_rate": 1e-3,
            "buffer_size": 500_000, "learning_starts": 3200, "eval_vector_steps": 0, "budget_scale": 1},
    # one GPU, massively parallel off-policy RL (FastTD3, Parallel Q-Learning): 4x the envs,
    # 4x the batch (the CPU's replay ratio, 32), 8 updates per vector step; evaluations at least
    # 32 vector steps apart, the budget 4x. Measured on one H100 (README, "Scaling to a GPU"):
    # where SAC corrects the planned tracker (the default), 3 of 3 seeds at 100% in 87-113 s on
    # the gain-0 cart-pole against 2 of 3 (95, 135 s) with "cpu", and a tie on tb_xy_only
    # (58.5-70.3 s against 58.0-69.1 s), so "auto" takes it there (AUTO_ON_GPU). Slower to 100%
    # than "cpu" on the paper-style turtlebot, SAC from scratch with no tracker (47.0 s against
    # 26.8 s: 2.6M-6.5M env steps against 0.6M-0.9M). The first row tried (1024 envs, batch 2048,
    # a 1M buffer, 64 vector steps, 16x) was slower on both cases it ran.
    "gpu": {"num_envs": 256, "batch_size": 1024, "updates_per_step": 8, "learning_rate": 1e-3,
            "buffer_size": 500_000, "learning_starts": 4096, "eval_vector_steps": 32, "budget_scale": 4},
}
PRESET_KEYS = ("num_envs", "batch_size", "updates_per_step", "learning_rate", "buffer_size", "learning_starts")
"""The SACConfig keys a preset fills (the rest of a PRESETS row are rules of the run's defaults)."""
PRESET_CHOICES = ("auto", *PRESETS)
GPU_BACKENDS = ("gpu", "cuda", "rocm")  # jax.default_backend() names that "auto" takes for a GPU
AUTO_ON_GPU = "gpu"
"""The row "auto" takes on a GPU: "gpu", which trained SAC's correction of the planned tracker
as fast or faster, and on more seeds, than "cpu" on one H100 (the comment of PRESETS; README,
"Scaling to a GPU or several")."""
GAMMA_HORIZON_S = 3.0
"""The default discount looks about this far ahead: gamma = 1 - (transition's dt) / 3 s."""


def default_gamma(step_dt: float) -> float:
    """The discount when ``sac.gamma`` is left out: 1 - step_dt / GAMMA_HORIZON_S, clipped to
    [0.9, 0.999]; `step_dt` is one transition's time (dt times the action repeat)."""
    return float(np.clip(1.0 - float(step_dt) / GAMMA_HORIZON_S, 0.9, 0.999))


def preset_name(preset: str) -> str:
    """The PRESETS row of sac.preset `preset`: "auto" is AUTO_ON_GPU where JAX's default backend
    is a GPU, else "cpu"; an unknown name is a ConfigError naming the key."""
    check_preset(preset)
    if preset == "auto":
        return AUTO_ON_GPU if jax.default_backend() in GPU_BACKENDS else "cpu"
    return preset


def check_preset(preset: str) -> None:
    """A ConfigError naming sac.preset where `preset` is not one of PRESET_CHOICES."""
    if preset not in PRESET_CHOICES:
        raise ConfigError(f"sac.preset = {preset!r}; choose one of {', '.join(PRESET_CHOICES)}")


def apply_preset(sc):
    """`sc` (a SACConfig) with its preset resolved (``preset_name``) and each of PRESET_KEYS it
    left out (None) taken from that preset; explicit values stay."""
    name = preset_name(getattr(sc, "preset", "auto"))
    fill = {k: PRESETS[name][k] for k in PRESET_KEYS if getattr(sc, k) is None}
    return dataclasses.replace(sc, **fill, **({"preset": name} if hasattr(sc, "preset") else {}))


def preset_steps(name: str, total_steps: int, eval_every: int, vector_step: int,
                 given_total: int | None = None) -> tuple[int, int]:
    """(run.total_steps, run.eval_every) of preset `name` from the CPU rule's (`vector_step`:
    env steps per vectorised step, num_envs x aids.action_repeat): the budget `given_total`, else
    `total_steps` x budget_scale; evaluations at least eval_vector_steps vector steps apart, but
    not beyond the budget. The "cpu" row keeps both."""
    p = PRESETS[name]
    total = int(given_total) if given_total is not None else int(total_steps) * int(p["budget_scale"])
    return total, max(int(eval_every), min(int(p["eval_vector_steps"]) * int(vector_step), total))


def preset_line(given, resolved) -> str:
    """The run log's line on the preset of `resolved` (a resolved Config; `given`: the config
    before): which one ("auto" says why) and the keys it gave, those `given` left out."""
    picked = resolved.sac.preset
    why = f" (auto: JAX's backend is {jax.default_backend()!r})" if given.sac.preset == "auto" else ""
    took = [f"{k}={getattr(resolved.sac, k)}" for k in PRESET_KEYS if getattr(given.sac, k) is None]
    took += [f"run.{k}={getattr(resolved.run, k)}" for k in ("total_steps", "eval_every")
             if getattr(given.run, k) is None and picked != "cpu"]
    return f"sac.preset: {picked}{why}; " + (f"from it: {', '.join(took)}" if took else
                                             "the config gives every key it sets")


def _ranges(spec, tube_vars, names, c: np.ndarray, h: np.ndarray, ref):
    """(lo, hi, informed) per state variable: over the initial set, the tube's bounds (centre c
    and half-widths h at the steps, in ``tube_vars``) and the planned reference `ref` (or None);
    `informed` where more than the initial set bounds it."""
    lo = np.asarray([min(spec.initial.get(v, (0.0, 0.0))) for v in names], np.float64)
    hi = np.asarray([max(spec.initial.get(v, (0.0, 0.0))) for v in names], np.float64)
    informed = np.zeros(len(names), bool)
    for j, v in enumerate(tube_vars):
        i = names.index(v)
        lo[i], hi[i] = min(lo[i], float(np.min(c[:, j] - h[:, j]))), max(hi[i], float(np.max(c[:, j] + h[:, j])))
        informed[i] = True
    if ref is not None:
        lo, hi = np.minimum(lo, ref[0].min(0)), np.maximum(hi, ref[0].max(0))
        informed[:] = True
    return lo, hi, informed


def choose(cfg: Config, spec, tube, dt: float, names: tuple) -> Config:
    """`cfg` with every key it left to the run (None) chosen from the spec, the tube (`dt`: the
    env's step) and the env's state `names`: the training aids, the discount, the observation's
    normalization, the reward's gains, the evaluation cadence and the budget, and the SAC keys
    of sac.preset (``apply_preset``, ``preset_steps``). Explicit values stay; the caller
    validates the result (``stt_rl.task.resolve``)."""
    from envs.aids import reference_arrays, reference_tracker, tube_table

    horizon = float(spec.horizon)
    K = int(round(horizon / dt))
    history_free = cfg.reward.kind != "sparse"
    c, h, _ = tube_table(tube, dt, K)
    ref = reference_arrays(tube, names, dt, K)
    has_ref = ref is not None
    a, sc, r, run = cfg.aids, apply_preset(cfg.sac), cfg.reward, cfg.run
    pick = lambda v, d: d if v is None else v  # noqa: E731
    feedback = pick(a.reference_feedback, a.action_repeat == 1 and reference_tracker(tube, names, dt, K) is not None)
    # with the tracker, where it is already right inside the tube, half the episodes start in the
    # initial set, whose starts it misses (README, "Defaults")
    starts = pick(a.tube_starts, (0.5 if feedback else 0.9) if history_free else 0.0)
    features = pick(a.tube_features, bool(sc.time_aware))
    a = dataclasses.replace(
        a, tube_starts=starts, tube_features=features,
        tube_starts_reference=pick(a.tube_starts_reference, has_ref and starts > 0),
        tube_lookahead=pick(a.tube_lookahead, (3 * dt, 10 * dt) if features else ()),
        reference_input=pick(a.reference_input, has_ref and features),
        reference_feedback=feedback,
        episode_length=pick(a.episode_length, min(horizon, max(1.0, 30 * dt)) if history_free else 0.0))
    gamma = pick(sc.gamma, default_gamma(dt * a.action_repeat))
    lo, hi, informed = _ranges(spec, tube.variables, names, c, h, ref)
    half = np.maximum(0.5 * (hi - lo), np.where(informed, 1e-3, 1.0))
    total, every = preset_steps(sc.preset, int(np.clip(2000 * K, 400_000, 4_000_000)), max(6400, 16 * K),
                                sc.num_envs * a.action_repeat, run.total_steps)
    run = dataclasses.replace(run, total_steps=pick(run.total_steps, total), eval_every=pick(run.eval_every, every))
    residual = bool(a.reference_feedback)
    sc = dataclasses.replace(sc, actor_starts=pick(sc.actor_starts, int(run.eval_every) if residual else 0),
                             actor_zero_init=pick(sc.actor_zero_init, residual),
                             reward_normalize=pick(sc.reward_normalize, residual))
    sc = dataclasses.replace(sc, gamma=gamma,
                             obs_offset=pick(sc.obs_offset, tuple(float(v) for v in 0.5 * (hi + lo))),
                             obs_scale=pick(sc.obs_scale, tuple(float(v) for v in half)))
    if r.gains is None and r.kind == "tube":
        med = np.maximum(np.median(h, axis=0), 1e-6)
        gains = (1.0 / float(med[0]),) if tube.shape == "ball" else tuple(float(v) for v in 1.0 / (len(med) * med))
        r = dataclasses.replace(r, gains=gains)
    return cfg.replace(aids=a, sac=sc, reward=r, run=run)
