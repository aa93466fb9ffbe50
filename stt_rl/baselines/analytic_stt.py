"""The analytic, approximation-free STT controller (Das, Choudhury, Jagtap), as a baseline.

Per dimension i of a rect tube [l_i(t), u_i(t)] (docs/case_studies.md, the spacecraft):

    e_i   = (x_i - (l_i + u_i)/2) / ((u_i - l_i)/2)        normalized error, in (-1, 1) inside
    eps_i = ln((1 + e_i) / (1 - e_i))                        transformed error
    xi_i  = 4 / ((u_i - l_i)(1 - e_i^2))                     its gain, d eps / d x
    u_i   = -k xi_i eps_i                                    the input on the i-th actuated axis

The law assumes x_i' = f_i(x) + g_i(x) u_i with g_i > 0: the tube's dimensions are the actuated
states themselves (fully actuated, control-affine, relative degree one). That holds for the
spacecraft (state omega, input torque, tube over (w1, w2, w3)); it does not for the cart-pole
(one force for a tube over x and theta: underactuated, relative degree two) nor for the turtlebot
(unicycle: (v, omega) do not move (x, y) independently: non-holonomic). Those raise
`NotApplicableError`. For any other env the applicability is checked numerically (the input
Jacobian of one step over the tube dimensions must be diagonal with a positive diagonal).

The input is NOT clipped: the controller's premise is unbounded input, and its peak ||u|| against
the env's input limit is what this baseline reports. `saturate=True` projects it onto the input
set instead, to see whether the spec still holds. It is a continuous-time law: it is applied with a
zero-order hold of `control_dt` (default 1 ms, the env dt / 100 on the spacecraft), integrated by
the env's own RK4 flow at that step. At the env's 0.1 s it is unstable (the loop gain per step is
~k dt / (J w) >> 1), which is why the hold is short.

The controller is singular on the tube boundary (|e| -> 1). e is clipped to +-(1 - e_guard) and
each clipped sample is counted (`guard_hits`): a state on or outside the boundary still gets a
finite (huge) input towards the centre, never a NaN.

    python -m stt_rl.baselines.analytic_stt experiments/specs/phi3.toml \
        --tube experiments/tubes/phi3.json --episodes 1000 --out analytic_phi3.json

The first argument is a spec TOML or an experiment config (stt_rl.config); with a config the env,
dt and the tube (tube.path, else synthesized as ``stt_rl.task`` does, as a rect tube) come from it.
"""
from __future__ import annotations

import argparse
import importlib
import inspect
import json
import os
import sys
import time
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

import envs
from envs.base import state_indices
from stt_rl import stl, tubes
from stt_rl import task as task_mod
from stt_rl.config import Config, ConfigError, SpecConfig
from stt_rl.config_io import read_toml
from stt_rl.evaluator import tube_inside

__all__ = ["NotApplicableError", "AnalyticSTT", "controller", "check_applicable", "rollout",
           "evaluate", "summarize", "load_problem", "main", "NOT_APPLICABLE"]


class NotApplicableError(ValueError):
    """The analytic STT controller does not apply to this env / tube pair."""


# Known envs where the law cannot apply, with the reason (checked before any numerics).
NOT_APPLICABLE = {
    "cartpole": ("the cart-pole is underactuated: one force F drives the tube's two dimensions "
                 "(x, theta), each through a second-order (relative degree two) chain; the analytic "
                 "STT law needs one input per tube dimension acting on that state's derivative"),
    "turtlebot": ("the turtlebot is non-holonomic: (v, omega) move (x, y) only along the heading "
                  "theta, so the tube's position dimensions are not directly actuated; the analytic "
                  "STT law needs x_i' = f_i(x) + g_i(x) u_i with one input per tube dimension"),
}


@dataclass(frozen=True)
class AnalyticSTT:
    """The per-dimension law over a rect tube. `index[i]` is the state index of tube dimension i,
    which input i drives (`input_index[i]`)."""

    tube: Any
    index: tuple[int, ...]
    input_index: tuple[int, ...]
    input_dim: int
    k: float = 100.0
    e_guard: float = 1e-6

    def __call__(self, x, t):
        """(u [..., m], clipped [...] bool: some |e_i| reached the guard) for states x at time t."""
        lo, hi = self.tube.at(t)
        xs = x[..., jnp.asarray(self.index)]
        half = 0.5 * (hi - lo)
        e = (xs - 0.5 * (hi + lo)) / half
        bound = 1.0 - self.e_guard
        clipped = jnp.any(jnp.abs(e) >= bound, axis=-1)
        e = jnp.clip(e, -bound, bound)
        eps = jnp.log1p(e) - jnp.log1p(-e)  # ln((1+e)/(1-e)), accurate for small e
        xi = 4.0 / ((hi - lo) * (1.0 - e * e))
        v = -self.k * xi * eps
        u = jnp.zeros(x.shape[:-1] + (self.input_dim,), x.dtype)
        u = u.at[..., jnp.asarray(self.input_index)].set(v.astype(x.dtype))
        return u, clipped


def _bare_env(env_name: str, **overrides):
    return envs.dynamics(env_name, "analytic", **overrides)


def check_applicable(env, tube, *, samples: int = 16, tol: float = 0.05, seed: int = 0):
    """The input index that drives each tube dimension, or NotApplicableError saying why not.

    Numerical test for envs not in NOT_APPLICABLE: at `samples` states of the initial box and times
    of the tube, the Jacobian B = d x_tube(t + dt) / d u of one step at u = 0 must be square (after
    dropping inputs that move no tube dimension) with a positive diagonal that dominates each row
    (off-diagonal / diagonal <= tol) once the inputs are put in the matching order.
    """
    name = getattr(env, "name", "?")
    if name in NOT_APPLICABLE:
        raise NotApplicableError(f"analytic STT controller on {name!r}: {NOT_APPLICABLE[name]}")
    if getattr(tube, "shape", None) != "rect":
        raise NotApplicableError(f"the analytic STT controller is per dimension of a rect tube; got a "
                                 f"{getattr(tube, 'shape', None)!r} tube")
    if not hasattr(env, "flow"):
        raise NotApplicableError(f"env {name!r} ({getattr(env, 'backend', '?')} backend) has no analytic "
                                 "flow(x, u); use the analytic backend")
    try:
        idx = state_indices(tube.variables, env.state_names)
    except ValueError as e:
        raise NotApplicableError(str(e)) from None
    m = int(env.action_size)
    d = len(idx)
    rng = np.random.default_rng(seed)
    lo0, hi0 = (np.asarray(a, np.float32) for a in (env._init_lo, env._init_hi))
    xs = rng.uniform(lo0, hi0, size=(samples, len(env.state_names))).astype(np.float32)
    jac = jax.vmap(jax.jacfwd(lambda x, u: env.flow(x, u)[idx], argnums=1), in_axes=(0, None))
    B = np.asarray(jac(jnp.asarray(xs), jnp.zeros((m,), jnp.float32)), np.float64)  # [S, d, m]
    scale = np.max(np.abs(B), axis=(0, 1))
    used = np.nonzero(scale > 1e-9 * max(scale.max(), 1e-30))[0]
    if len(used) != d:
        raise NotApplicableError(
            f"analytic STT controller on {name!r}: {len(used)} input(s) move the {d} tube dimensions "
            f"{tube.variables} within one step; the law needs exactly one input per dimension "
            "(fully actuated, control-affine)")
    Bu = B[:, :, used]
    order = np.argmax(np.abs(Bu).mean(axis=0), axis=1)  # the input driving each tube dimension
    if len(set(order.tolist())) != d:
        raise NotApplicableError(f"analytic STT controller on {name!r}: no one-to-one map from inputs "
                                 f"to tube dimensions {tube.variables} (input Jacobian {Bu.mean(0)})")
    Bo = Bu[:, :, order]
    diag = np.einsum("sii->si", Bo)
    off = np.abs(Bo).sum(axis=2) - np.abs(diag)
    if np.any(diag <= 0) or np.any(off > tol * diag):
        raise NotApplicableError(
            f"analytic STT controller on {name!r}: the tube dimensions {tube.variables} are not each "
            f"driven by their own input with a positive gain (input Jacobian of a step at u = 0, "
            f"mean over samples: {np.round(Bo.mean(0), 6).tolist()})")
    return tuple(int(used[j]) for j in order)


def controller(env, tube, *, k: float = 100.0, e_guard: float = 1e-6) -> AnalyticSTT:
    """The analytic STT law for `env` (a bare analytic env) over the rect `tube`."""
    inputs = check_applicable(env, tube)
    index = tuple(int(i) for i in state_indices(tube.variables, env.state_names))
    return AnalyticSTT(tube, index, inputs,
                       int(env.action_size), float(k), float(e_guard))


def _saturate(input_set, u):
    if getattr(input_set, "kind", "box") == "ball":
        n = jnp.linalg.norm(u, axis=-1, keepdims=True)
        return u * jnp.minimum(1.0, float(input_set.radius) / jnp.maximum(n, 1e-30))
    return jnp.clip(u, np.asarray(input_set.low, np.float32), np.asarray(input_set.high, np.float32))


def _derivative(env_name: str, cfg):
    """The env's continuous dynamics x' = f(x, u) (envs.<name>.derivative with the config's
    parameters), or None when the module has none."""
    mod = importlib.import_module(f"envs.{env_name}")
    f = getattr(mod, "derivative", None)
    if f is None:
        return None
    params = [q.name for q in inspect.signature(f).parameters.values() if q.kind == q.KEYWORD_ONLY]
    kw = {q: getattr(cfg, q) for q in params}
    return lambda x, u: f(x, u, **kw)


def _rk4_step(f, x, u, h):
    hh = h[..., None]
    k1 = f(x, u)
    k2 = f(x + 0.5 * hh * k1, u)
    k3 = f(x + 0.5 * hh * k2, u)
    k4 = f(x + hh * k3, u)
    return x + (hh / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)


def rollout(env_name: str, tube, x0, *, dt: float, horizon: float, control_dt: float | None = None,
            k: float = 100.0, e_guard: float = 1e-6, saturate: bool = False, env_overrides=None,
            stiffness: float = 0.5, max_substeps: int = 20_000):
    """Closed-loop rollouts of the analytic law from the states x0 [N, n], unclipped input.

    The law is a continuous-time feedback whose local loop gain L = k g xi^2 (1 + |e eps|) grows
    without bound at the tube boundary (g: the input gain of the axis). It is applied with a
    zero-order hold of h = min(control_dt, stiffness / L) (control_dt default dt / 100): a fixed
    hold near the boundary would be an unstable discretization, not the controller. Each hold is
    integrated by one RK4 step of the env's continuous dynamics (envs.<name>.derivative: the bare
    physics, which takes any input, not only the [-1, 1] actions of the public env). Without such
    a function the env's own flow at control_dt is used, fixed step.

    Returns numpy arrays: states [N, T+1, n] at the samples k*dt (the monitor's signal), inputs
    [N, T, m] (the input at each sample time), u_peak [N] (max ||u||_2 over every hold),
    u_peak_late [N] (the same over t >= 1 s, after the initial transient), guard_hits [N] (holds
    where some |e_i| reached the guard), left_tube [N] (some hold started outside the tube),
    holds [N] (control steps taken), times [T+1].
    """
    env_overrides = dict(env_overrides or {})
    steps = int(round(horizon / dt))
    h_max = float(control_dt) if control_dt else dt / 100.0
    cfg = envs.config(env_name, dt=dt, horizon=horizon, **env_overrides)
    coarse = envs.dynamics(env_name, "analytic", _config=cfg)
    law = controller(coarse, tube, k=k, e_guard=e_guard)
    input_set = coarse.input_set
    idx = jnp.asarray(law.index)
    f = _derivative(env_name, cfg)
    # input gain g_i of each tube axis: the step Jacobian's diagonal is ~ g_i dt
    m = int(coarse.action_size)
    B = jax.jacfwd(lambda u: coarse.flow(jnp.asarray(coarse._init_lo), u)[idx])(jnp.zeros((m,), jnp.float32))
    g = np.abs(np.asarray(B)[np.arange(len(law.index)), np.asarray(law.input_index)]) / dt
    g = jnp.asarray(g, jnp.float32)
    if f is None:
        fine = envs.dynamics(env_name, "analytic", **{**env_overrides, "dt": h_max, "horizon": horizon})

    def inside(x, t):
        lo, hi = tube.at(t)
        xs = x[..., idx]
        return jnp.all((xs >= lo) & (xs <= hi), axis=-1)

    def control(x, t):
        u, clipped = law(x, t)
        if saturate:
            return _saturate(input_set, u), clipped, jnp.linalg.norm(u)
        return u, clipped, jnp.linalg.norm(u)

    def loop_gain(x, t):
        lo, hi = tube.at(t)
        e_raw = (x[..., idx] - 0.5 * (hi + lo)) / (0.5 * (hi - lo))
        e = jnp.clip(e_raw, -1 + e_guard, 1 - e_guard)
        xi = 4.0 / ((hi - lo) * (1.0 - e * e))
        eps = jnp.log1p(e) - jnp.log1p(-e)
        # at the guard the law is constant in x (e is clipped): no stiffness there
        live = jnp.abs(e_raw) < 1 - e_guard
        return jnp.max(jnp.where(live, k * g * xi * xi * (1.0 + jnp.abs(e * eps)), 0.0), axis=-1)

    def one_episode(x0):
        def coarse_step(carry, i):
            t_end = (i + 1).astype(jnp.float32) * np.float32(dt)

            def cond(c):
                return (c[1] < t_end - 1e-7) & (c[7] < max_substeps)

            def body(c):
                x, t, peak, late, hits, left, n, j = c
                u, clipped, raw = control(x, t)
                un = jnp.linalg.norm(u)
                peak = jnp.maximum(peak, un)
                late = jnp.where(t >= 1.0, jnp.maximum(late, un), late)
                hits = hits + clipped.astype(jnp.int32)
                left = left | ~inside(x, t)
                if f is None:
                    x = fine.flow(x, u)
                    t = t + np.float32(h_max)
                else:
                    # saturation scales the law by limit/||u_raw||, and its loop gain with it
                    gain = loop_gain(x, t) * jnp.minimum(1.0, un / jnp.maximum(raw, 1e-30))
                    h = jnp.minimum(jnp.minimum(np.float32(h_max), stiffness / jnp.maximum(gain, 1e-30)), t_end - t)
                    x = _rk4_step(f, x, u, h)
                    t = jnp.where(t_end - t - h < 1e-7, t_end, t + h)
                return x, t, peak, late, hits, left, n + 1, j + 1

            x = carry[0]
            u0 = control(x, carry[1])[0]
            out = jax.lax.while_loop(cond, body, carry[:7] + (jnp.zeros((), jnp.int32),))
            # at the cap (a state pinned at the boundary), finish the interval in one hold, and say so
            x, t = out[0], out[1]
            short = t < t_end - 1e-7
            u = control(x, t)[0]
            x = jnp.where(short, _rk4_step(f, x, u, t_end - t) if f is not None else fine.flow(x, u), x)
            return (x, t_end) + out[2:7] + (carry[7] + short.astype(jnp.int32),), (x, u0)

        z = jnp.zeros((), jnp.float32)
        i0 = jnp.zeros((), jnp.int32)
        init = (x0, z, z, z, i0, jnp.zeros((), bool), i0, i0)
        (x, t, peak, late, hits, left, n, caps), (xs, us) = jax.lax.scan(coarse_step, init, jnp.arange(steps))
        _, clipped_end, _ = control(x, t)
        hits = hits + clipped_end.astype(jnp.int32)
        left = left | ~inside(x, t)
        states = jnp.concatenate([x0[None], xs], axis=0)
        return states, us, peak, late, hits, left, n, caps

    run = jax.jit(jax.vmap(one_episode))
    states, inputs, peak, late, hits, left, n, caps = jax.device_get(run(jnp.asarray(x0, jnp.float32)))
    return dict(states=np.asarray(states), inputs=np.asarray(inputs), u_peak=np.asarray(peak),
                u_peak_late=np.asarray(late), guard_hits=np.asarray(hits), left_tube=np.asarray(left),
                holds=np.asarray(n), cap_hits=np.asarray(caps), times=np.arange(steps + 1) * dt, control_dt=h_max,
                law=law, input_set=input_set, state_names=tuple(coarse.state_names),
                adaptive=f is not None, max_substeps=max_substeps)


def initial_states(spec, state_names: Sequence[str], episodes: int, seed: int = 0,
                   env_initial: Mapping | None = None):
    """N states drawn uniformly from the spec's initial box (the env's default box fills gaps)."""
    lo, hi = [], []
    for v in state_names:
        iv = (spec.initial or {}).get(v) or (env_initial or {}).get(v)
        if iv is None:
            raise ValueError(f"the initial set gives no interval for {v!r}")
        lo.append(float(iv[0]))
        hi.append(float(iv[-1]))
    key = jax.random.PRNGKey(seed)
    return np.asarray(jax.random.uniform(key, (episodes, len(state_names)), jnp.float32,
                                         np.float32(lo), np.float32(hi)))


def evaluate(spec, tube, env_name: str, *, episodes: int = 100, seed: int = 0, dt: float | None = None,
             k: float = 100.0, control_dt: float | None = None, e_guard: float = 1e-6,
             saturate: bool = False, until: str = "paper", env_overrides=None,
             keep_trajectories: bool = False) -> dict:
    """Rollouts of the analytic law over `tube` on the env `env_name` from `episodes` states of the
    spec's initial set (rng `seed`), judged by the STL monitor on `spec` (semantics `until`) at
    `dt` (default the env's); `k`, `control_dt`, `e_guard`, `saturate`, `env_overrides`: as in
    ``rollout``. Returns the summary (``summarize``), with the arrays under "_arrays" when
    `keep_trajectories`."""
    env_overrides = dict(env_overrides or {})
    base = _bare_env(env_name, **env_overrides)
    dt = float(dt or base.dt)
    horizon = float(spec.horizon)
    x0 = initial_states(spec, base.state_names, episodes, seed, base.initial)
    t0 = time.time()
    tr = rollout(env_name, tube, x0, dt=dt, horizon=horizon, control_dt=control_dt, k=k,
                 e_guard=e_guard, saturate=saturate, env_overrides=env_overrides)
    wall = time.time() - t0
    names = tr["state_names"]
    sidx = state_indices(spec.variables, names)
    signal = jnp.asarray(tr["states"][..., sidx])
    rob = np.asarray(stl.robustness(spec.formula, signal, dt, variables=tuple(spec.variables), until=until))
    inside = np.asarray(tube_inside(tube, jnp.asarray(tr["states"]), jnp.asarray(tr["times"], jnp.float32),
                                    names))
    res = dict(robustness=rob, satisfied=rob > 0, u_peak=tr["u_peak"], u_peak_late=tr["u_peak_late"],
               guard_hits=tr["guard_hits"], left_tube=tr["left_tube"], holds=tr["holds"], cap_hits=tr["cap_hits"],
               tube_fraction=inside.mean(axis=-1),
               finite=np.all(np.isfinite(tr["states"]), axis=(-2, -1)))
    if keep_trajectories:
        res.update(states=tr["states"], inputs=tr["inputs"], times=tr["times"], x0=x0)
    meta = dict(env=env_name, episodes=int(episodes), seed=int(seed), k=float(k), dt=dt,
                control_dt=float(tr["control_dt"]), adaptive_hold=bool(tr["adaptive"]), e_guard=float(e_guard),
                saturate=bool(saturate), until=until, input_set=tr["input_set"].describe(),
                input_index=list(tr["law"].input_index), tube_variables=list(tube.variables),
                rollout_wall_s=wall)
    return summarize(res, tr["input_set"], meta) | ({"_arrays": res} if keep_trajectories else {})


def _limit(input_set) -> float:
    if getattr(input_set, "kind", "box") == "ball":
        return float(input_set.radius)
    return float(np.linalg.norm(np.maximum(np.abs(input_set.low), np.abs(input_set.high))))


def summarize(res: Mapping, input_set, meta: Mapping | None = None) -> dict:
    """Scalars of the rollout arrays `res` against the limit of `input_set`, after `meta`."""
    rob = np.asarray(res["robustness"], np.float64)
    peak = np.asarray(res["u_peak"], np.float64)
    limit = _limit(input_set)
    out = dict(meta or {})
    out.update(
        satisfaction=float(np.mean(res["satisfied"])),
        robustness_mean=float(np.mean(rob)),
        robustness_min=float(np.min(rob)),
        tube_fraction_mean=float(np.mean(res["tube_fraction"])),
        always_in_tube=float(np.mean(np.asarray(res["tube_fraction"]) >= 1.0)),
        always_in_tube_every_hold=float(np.mean(~np.asarray(res["left_tube"]))),
        u_peak_max=float(np.max(peak)),
        u_peak_late_max=float(np.max(res["u_peak_late"])),
        u_peak_median=float(np.median(peak)),
        u_peak_p05=float(np.percentile(peak, 5)),
        u_limit=limit,
        input_ratio_max=float(np.max(peak) / limit),
        input_limit_kept=bool(np.all(peak <= limit * (1 + 1e-4))),
        episodes_over_limit=float(np.mean(peak > limit * (1 + 1e-4))),
        guard_hits_total=int(np.sum(res["guard_hits"])),
        episodes_with_guard_hits=int(np.sum(np.asarray(res["guard_hits"]) > 0)),
        nonfinite_episodes=int(np.sum(~np.asarray(res["finite"]))),
        holds_mean=float(np.mean(res["holds"])),
        holds_max=int(np.max(res["holds"])),
        hold_cap_hits=int(np.sum(res["cap_hits"])),
    )
    return out


# --------------------------------------------------------------------------- problem loading

def _env_for_spec(spec) -> str:
    for name in envs.NAMES:
        names = envs.dynamics(name).state_names
        if set(spec.variables) <= set(names) and len(spec.variables) == len(names):
            return name
    raise ValueError(f"no environment has the state {tuple(spec.variables)}; pass --env")


def load_problem(path: str, *, tube_path: str | None = None, env_name: str | None = None):
    """(spec, tube, env_name, dt, env_overrides, until) from `path`, a spec TOML or an experiment
    config; `tube_path` and `env_name` override what it gives. Without a tube file the tube is
    synthesized by ``stt_rl.task.tube_settings`` (the spec file's [tube], the config's), as a rect."""
    doc = read_toml(path)
    is_config = any(s in doc for s in ("env", "sac", "aids", "run", "reward")) or \
        ("spec" in doc and "formula" not in doc["spec"] and "path" in doc["spec"])
    if is_config:
        cfg = task_mod.load_config(path)
        spec = task_mod.spec_of(cfg)
        env_name = env_name or cfg.env.name
        overrides = {k: v for k, v in cfg.env.overrides.items()
                     if k not in ("disturbance", "reward_at", "tube_evaluate")}
        tube_path = tube_path or cfg.tube.path or None
    else:
        cfg = Config(spec=SpecConfig(path=path))
        spec = stl.load_spec(path)
        try:
            env_name = env_name or _env_for_spec(spec)
        except ValueError as e:
            raise ConfigError(f"{path}: {e}") from None
        overrides = {}
    dt = cfg.env.dt
    if tube_path:
        tube = tubes.load(tube_path)
    else:
        env_dt = dt or envs.config(env_name, **{k: v for k, v in overrides.items() if k == "dt"}).dt
        t0 = time.time()
        tube = tubes.synthesize(spec, **{**task_mod.tube_settings(cfg, env_dt), "shape": "rect"})
        print(f"tube: synthesized {tube!r} in {time.time() - t0:.1f} s", file=sys.stderr)
    return spec, tube, env_name, dt, overrides, cfg.spec.until


def main(argv=None) -> dict:
    """The CLI on `argv`: evaluate the law, print a summary line, write --out/--npz; returns the
    report (exit code 3 when the law does not apply)."""
    p = argparse.ArgumentParser(prog="python -m stt_rl.baselines.analytic_stt",
                                description="The analytic approximation-free STT controller on a rect tube: "
                                            "satisfaction, robustness, tube fraction and peak input.")
    p.add_argument("problem", help="spec TOML (experiments/specs/*.toml) or experiment config (experiments/*.toml)")
    p.add_argument("--tube", help="tube JSON (default: the config's tube.path, else synthesized from the spec)")
    p.add_argument("--env", help="environment (default: the config's, or the one whose state the spec names)")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--k", type=float, default=100.0, help="gain k (the paper's: 100)")
    p.add_argument("--control-dt", type=float, default=None, help="zero-order hold of the law (default dt/100)")
    p.add_argument("--e-guard", type=float, default=1e-6, help="|e| is clipped to 1 - e_guard")
    p.add_argument("--saturate", action="store_true", help="project u onto the env's input set")
    p.add_argument("--out", help="report JSON")
    p.add_argument("--npz", help="also write trajectories (states, inputs, times) here")
    a = p.parse_args(argv)
    try:
        spec, tube, env_name, dt, overrides, until = load_problem(a.problem, tube_path=a.tube, env_name=a.env)
    except task_mod.USER_ERRORS as e:
        print(task_mod.error_line(e), file=sys.stderr)
        raise SystemExit(2)
    try:
        rep = evaluate(spec, tube, env_name, episodes=a.episodes, seed=a.seed, dt=dt, k=a.k,
                       control_dt=a.control_dt, e_guard=a.e_guard, saturate=a.saturate, until=until,
                       env_overrides=overrides, keep_trajectories=bool(a.npz))
    except NotApplicableError as e:
        print(f"not applicable: {e}", file=sys.stderr)
        raise SystemExit(3)
    arrays = rep.pop("_arrays", None)
    rep.update(problem=a.problem, tube=a.tube, spec=spec.text)
    if a.npz and arrays is not None:
        np.savez_compressed(a.npz, **{k: v for k, v in arrays.items()})
    text = json.dumps(rep, indent=1)
    if a.out:
        os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
        with open(a.out, "w") as f:
            f.write(text + "\n")
    print(f"analytic STT on {env_name} ({rep['episodes']} rollouts, k={a.k:g}, hold {rep['control_dt']:g} s"
          f"{', saturated' if a.saturate else ', unclipped'}): satisfaction {100 * rep['satisfaction']:.1f}%, "
          f"robustness mean {rep['robustness_mean']:.4g} (min {rep['robustness_min']:.4g}), "
          f"always in tube {100 * rep['always_in_tube']:.1f}%, peak ||u|| {rep['u_peak_max']:.4g} "
          f"(median {rep['u_peak_median']:.4g}; after t = 1 s {rep['u_peak_late_max']:.4g}) vs limit {rep['u_limit']:g}, "
          f"guard hits {rep['guard_hits_total']}")
    return rep


if __name__ == "__main__":
    main()
