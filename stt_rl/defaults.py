"""The defaults of a run: every key a config leaves out (None), chosen from the spec, the tube
and the env (README, "Defaults"). A minimal config (env name, spec, tube shape, out_dir) trains
with these:

- aids: tube starts 0.9 (0 with a sparse reward, which judges the whole trajectory), from the
  planned reference's states where the tube has one; tube features when the policy is time-aware,
  with a (3 dt, 10 dt) lookahead and the reference's input; the policy a correction to the
  reference's TVLQR tracker where the tube carries its gains; training episodes of max(1 s, 30 dt);
- sac.gamma: 1 - dt' / 3 s, clipped to [0.9, 0.999] (``sac.trainer.default_gamma``);
- with the reference's tracker: the actor's mean head starts at zero and the critic learns alone
  until the first evaluation (sac.actor_zero_init, sac.actor_starts);
- sac.obs_offset / obs_scale: the centre and half-range of the initial set, the tube's bounds and
  the reference;
- reward.gains: about 1 at the tube's centre (1 / (d x median half-width), 1 / median radius);
- run.total_steps 2000 x the horizon's steps in [400k, 4M], run.eval_every max(6400, 16 x steps).
"""
from __future__ import annotations

import dataclasses

import numpy as np

from envs.aids import reference_arrays, reference_tracker, tube_table
from stt_rl.config import Config
from stt_rl.sac.trainer import default_gamma

__all__ = ["choose"]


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
    normalization, the reward's gains, the evaluation cadence and the budget. Explicit values
    stay; the caller validates the result (``stt_rl.task.resolve``)."""
    horizon = float(spec.horizon)
    K = int(round(horizon / dt))
    history_free = cfg.reward.kind != "sparse"
    c, h, _ = tube_table(tube, dt, K)
    ref = reference_arrays(tube, names, dt, K)
    has_ref = ref is not None
    a, sc, r, run = cfg.aids, cfg.sac, cfg.reward, cfg.run
    pick = lambda v, d: d if v is None else v  # noqa: E731
    starts = pick(a.tube_starts, 0.9 if history_free else 0.0)
    features = pick(a.tube_features, bool(sc.time_aware))
    a = dataclasses.replace(
        a, tube_starts=starts, tube_features=features,
        tube_starts_reference=pick(a.tube_starts_reference, has_ref and starts > 0),
        tube_lookahead=pick(a.tube_lookahead, (3 * dt, 10 * dt) if features else ()),
        reference_input=pick(a.reference_input, has_ref and features),
        reference_feedback=pick(a.reference_feedback, a.action_repeat == 1
                                and reference_tracker(tube, names, dt, K) is not None),
        episode_length=pick(a.episode_length, min(horizon, max(1.0, 30 * dt)) if history_free else 0.0))
    gamma = pick(sc.gamma, default_gamma(dt * a.action_repeat))
    lo, hi, informed = _ranges(spec, tube.variables, names, c, h, ref)
    half = np.maximum(0.5 * (hi - lo), np.where(informed, 1e-3, 1.0))
    run = dataclasses.replace(run, total_steps=pick(run.total_steps, int(np.clip(2000 * K, 400_000, 4_000_000))),
                              eval_every=pick(run.eval_every, max(6400, 16 * K)))
    residual = bool(a.reference_feedback)
    sc = dataclasses.replace(sc, actor_starts=pick(sc.actor_starts, int(run.eval_every) if residual else 0),
                             actor_zero_init=pick(sc.actor_zero_init, residual))
    sc = dataclasses.replace(sc, gamma=gamma,
                             obs_offset=pick(sc.obs_offset, tuple(float(v) for v in 0.5 * (hi + lo))),
                             obs_scale=pick(sc.obs_scale, tuple(float(v) for v in half)))
    if r.gains is None and r.kind == "tube":
        med = np.maximum(np.median(h, axis=0), 1e-6)
        gains = (1.0 / float(med[0]),) if tube.shape == "ball" else tuple(float(v) for v in 1.0 / (len(med) * med))
        r = dataclasses.replace(r, gains=gains)
    return cfg.replace(aids=a, sac=sc, reward=r, run=run)
