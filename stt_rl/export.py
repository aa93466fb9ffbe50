"""Export a run's trained controller for inference:
``python -m stt_rl.export RUN_DIR [--checkpoint best|last|ENV_STEPS] -o DIR [--onnx]``.

The actor of a checkpoint of RUN_DIR (default: the best) becomes ``u = pi(x, t)``: physical
states x [B, n] in the env's state order at times t [B] in seconds to the deterministic (mean)
action's physical input u [B, m], inside the input set. DIR gets:

- ``policy.json``: what the controller is and was trained for: state names, dt, horizon, the input
  set, the observation's parts (time feature, tube features with their lookahead), the
  normalization, the network, the action repeat, the spec, the tube, the source run and
  checkpoint (env steps, its evaluation satisfaction), the stt-rl and jax versions, the files, and
  the exporter's own agreement check;
- ``policy.jaxexport``: pi serialized with ``jax.export`` (symbolic batch size, lowered for the CPU
  and CUDA, the parameters inside);
- ``policy.npz``: the actor's parameters under their flax names (``actor/params/MLP_0/Dense_0/
  kernel``, ...) and the tables of the observation's parts (``obs/tube_features/centre``, ...),
  which ``stt_rl.load_policy`` evaluates with jax and numpy alone;
- ``actor/``: the actor's parameters as an orbax checkpoint (``load_actor_params(DIR)``), for flax;
- ``tube.json``: the tube the policy was trained on (``stt_rl.tubes.load``);
- with ``--onnx``: ``policy.onnx``, pi converted by jax2onnx (inputs x [B, n] and t [B], output
  u [B, m]; the ``[onnx]`` extra: jax2onnx and onnxruntime, which checks it).

pi is built from the trainer's own code: the observation by the env stack's wrappers
(``envs.aids.observation``), the network input by ``Trainer.features``, the action by
``Trainer.policy``, the input by the env's input map (with ``aids.reference_feedback``, the
reference's tracker plus the action's correction, ``envs.aids.tracked_input``). Before it returns, the exporter checks that
``load_policy(DIR)`` and the jax.export artifact agree with it on random (x, t).
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import platform
import shutil
import sys
from typing import Any, Callable

import jax
import jax.numpy as jnp
import jaxlib
import numpy as np
import orbax.checkpoint as ocp
from jax import export as jax_export

from envs import aids
from envs.base import initial_box
from stt_rl import __version__
from stt_rl import checkpoint as ckpt
from stt_rl import policy as policy_mod
from stt_rl import task as task_mod
from stt_rl.config import ConfigError
from stt_rl.evaluate import _checkpoint_step

__all__ = ["export_run", "policy_function", "sample_points", "load_actor_params", "ExportError",
           "main", "ACTOR_DIR", "TUBE_FILE", "ONNX_FILE", "PLATFORMS", "CHECK_TOLERANCE"]

ACTOR_DIR = "actor"
TUBE_FILE = "tube.json"
ONNX_FILE = "policy.onnx"
PLATFORMS = ("cpu", "cuda")
# On the normalized action (u over the input set's half-range): a few float32 roundings.
CHECK_TOLERANCE = 1e-5


class ExportError(RuntimeError):
    """An export that does not reproduce the trained actor (its check failed)."""


# --------------------------------------------------------------------------- the controller


def policy_function(task, trainer, params) -> Callable:
    """pi(x [B, n], t [B]) -> u [B, m]: the actor `params` of `trainer` on the evaluation env of
    `task`, its observation rebuilt from (x, t) by the env's wrappers at the step
    k = round(t / dt) clipped to [0, num_steps], its mean action mapped onto the input set."""
    env = task.env
    observe = aids.observation(env)
    dt, num_steps = float(env.dt), int(env.num_steps)
    fb = feedback_of(env)
    to_input = env.input_limit.to_physical

    def pi(x, t):
        k = policy_mod.step_of(t, dt, num_steps)
        a = trainer.policy(params, observe(x, k))
        return to_input(a) if fb is None else fb.input_of(x, k, a)

    return pi


def feedback_of(env):
    """The ``envs.aids.ReferenceFeedback`` in `env`'s stack, or None."""
    while env is not None:
        if isinstance(env, aids.ReferenceFeedback):
            return env
        env = getattr(env, "env", None)
    return None


def sample_points(task, key, count: int, *, obs_scale=None):
    """`count` random (x [count, n], t [count]) for checking a controller: x uniform over the
    initial set and the tube's extent, widened by a quarter of the span (at least +-1, or +-1
    `obs_scale` entry); t uniform over [-0.05, 1.05] t_f, past both ends of the horizon."""
    env, tube = task.env, task.tube
    names = tuple(env.state_names)
    lo, hi = (np.asarray(v, np.float64) for v in initial_box(env.initial, names))
    times = np.linspace(0.0, float(env.horizon), 64, dtype=np.float32)
    a, b = (np.asarray(v, np.float64) for v in tube.at(jnp.asarray(times)))
    if tube.shape == "rect":
        t_lo, t_hi = a.min(0), b.max(0)
    else:
        t_lo, t_hi = (a - b[:, None]).min(0), (a + b[:, None]).max(0)
    for j, v in enumerate(tube.variables):
        i = names.index(v)
        lo[i], hi[i] = min(lo[i], t_lo[j]), max(hi[i], t_hi[j])
    unit = np.ones(len(names)) if obs_scale is None or not len(obs_scale) else np.asarray(obs_scale, np.float64)
    pad = np.maximum(0.25 * (hi - lo), unit)
    k_x, k_t = jax.random.split(key)
    x = jax.random.uniform(k_x, (int(count), len(names)), jnp.float32, lo - pad, hi + pad)
    h = float(env.horizon)
    t = jax.random.uniform(k_t, (int(count),), jnp.float32, -0.05 * h, 1.05 * h)
    return np.asarray(x), np.asarray(t)


def _normalized_gap(u, v, input_set: dict) -> float:
    """max |u - v| over the input set's half-range (box) or radius (ball)."""
    if input_set["kind"] == "box":
        half = 0.5 * (np.asarray(input_set["high"], np.float64) - np.asarray(input_set["low"], np.float64))
    else:
        half = float(input_set["radius"])
    return float(np.max(np.abs(np.asarray(u, np.float64) - np.asarray(v, np.float64)) / half))


# --------------------------------------------------------------------------- what policy.json says


def _region(r) -> dict:
    if hasattr(r, "bounds"):
        return {v: [float(lo), float(hi)] for v, lo, hi in r.bounds}
    return {"center": {v: float(c) for v, c in r.center}, "radius": float(r.radius)}


def _spec(spec, until: str) -> dict:
    """The spec as a spec file's [spec] table (stt_rl.stl.spec_from_dict reads it back)."""
    return {"variables": list(spec.variables), "horizon": float(spec.horizon),
            "formula": str(spec.text or spec.formula),
            "regions": {k: _region(r) for k, r in dict(spec.regions or {}).items()},
            "initial": {k: [float(a), float(b)] for k, (a, b) in dict(spec.initial or {}).items()},
            "until": until}


def _parts(cfg, env) -> tuple[list[dict], dict]:
    """policy.json's observation parts and the arrays of policy.npz they read."""
    out, arrays = [], {}
    for name, size, w in aids.observation_parts(env):
        part: dict[str, Any] = {"name": name, "size": int(size)}
        if name == "state":
            part["variables"] = list(env.state_names)
        elif name == "time":
            part.update(scale=float(w.env.dt / w.env.horizon), value="k * dt / horizon")
        elif name == "tube_features":
            tb = w.table
            n = len(env.state_names)
            scale = np.asarray(cfg.sac.obs_scale, np.float64) if cfg.sac.obs_scale else np.ones(n)
            part.update(variables=[env.state_names[i] for i in tb.index],
                        lookahead=[float(d) for d in cfg.aids.tube_lookahead],
                        rate_scale=[float(v) for v in scale[tb.index]], clip=float(aids.FEATURE_CLIP),
                        reference_input=bool(tb.feedforward.shape[-1]),
                        value="per tube variable e = (x - c(k)) / h(k), then c'(k) / rate_scale, "
                              "then (c(k + lookahead) - c(k)) / h(k) per lookahead, e and the moves "
                              "clipped; then the planned reference's input u*(k) over its limit")
            for key in ("index", "centre", "half", "rate", "ahead", "feedforward"):
                arrays[f"obs/{name}/{key}"] = np.asarray(getattr(tb, key))
        else:  # a part added to envs.aids.OBSERVATION_PARTS needs its data here and in stt_rl.policy
            raise ExportError(f"observation part {name!r}: the exporter does not know what it needs")
        out.append(part)
    return out, arrays


def _flat(params) -> dict:
    """{"actor/params/MLP_0/Dense_0/kernel": array, ...} of a flax parameter tree."""
    flat, _ = jax.tree_util.tree_flatten_with_path(params)
    return {"actor/" + "/".join(str(getattr(k, "key", k)) for k in path): np.asarray(v) for path, v in flat}


def _source(run_dir: str, which: str, step: int, meta: dict, seed_index: int) -> dict:
    out = {"run_dir": os.path.abspath(run_dir), "checkpoint": which, "checkpoint_chunk": int(step),
           "env_steps": int(meta.get("env_steps", step)), "eval_satisfaction": meta.get("eval_satisfaction"),
           "eval_robustness_mean": meta.get("eval_robustness_mean"), "eval_episodes": meta.get("eval_episodes"),
           "seed_index": int(seed_index)}
    try:  # the run's final report, where it judged this very checkpoint
        with open(os.path.join(run_dir, "eval.json")) as f:
            ev = json.load(f)
        if int(ev.get("checkpoint_env_steps", -1)) == out["env_steps"]:
            out["final_eval"] = {k: ev.get(k) for k in ("satisfaction", "episodes", "robustness_mean",
                                                        "robustness_min", "input_ratio_max")}
    except (OSError, ValueError, TypeError):
        pass
    return out


# --------------------------------------------------------------------------- writing DIR


def _prepare(out_dir: str) -> None:
    """An empty or new directory, or an earlier export (its files are replaced)."""
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        raise ConfigError(f"-o {out_dir}: exists and is not a directory")
    if os.path.isdir(out_dir) and os.listdir(out_dir) and not os.path.isfile(os.path.join(out_dir, policy_mod.POLICY_FILE)):
        raise ConfigError(f"-o {out_dir}: holds files but no exported policy; choose an empty or new directory")
    try:
        os.makedirs(out_dir, exist_ok=True)
    except OSError as e:
        raise ConfigError(f"-o {out_dir}: cannot create it: {e.strerror}") from None
    if os.path.isdir(os.path.join(out_dir, ACTOR_DIR)):
        shutil.rmtree(os.path.join(out_dir, ACTOR_DIR))
    if os.path.isfile(os.path.join(out_dir, ONNX_FILE)):  # an earlier export's, not this one's
        os.remove(os.path.join(out_dir, ONNX_FILE))


def _serialize(pi: Callable, n: int) -> tuple[bytes, tuple[str, ...], int]:
    """pi exported with a symbolic batch size B, for PLATFORMS (the default one alone if this
    jaxlib cannot lower for all of them)."""
    b, = jax_export.symbolic_shape("B")
    args = (jax.ShapeDtypeStruct((b, n), jnp.float32), jax.ShapeDtypeStruct((b,), jnp.float32))
    try:
        exp = jax_export.export(jax.jit(pi), platforms=PLATFORMS)(*args)
    except (ValueError, NotImplementedError):
        exp = jax_export.export(jax.jit(pi))(*args)
    try:
        data = exp.serialize()
    except ImportError as e:
        raise ExportError(f"jax.export's serializer needs the flatbuffers package (pip install flatbuffers): {e}") from None
    return bytes(data), tuple(exp.platforms), int(exp.calling_convention_version)


_NO_ONNX = "--onnx needs jax2onnx (and onnxruntime to check it): pip install 'stt-rl[onnx]'"


def _onnx(pi: Callable, n: int, m: int, path: str) -> dict:
    """pi converted to ONNX by jax2onnx (symbolic batch B) and written to `path`."""
    import jax2onnx  # the optional [onnx] extra, only for --onnx (its first conversion takes ~20 s)

    model = jax2onnx.to_onnx(pi, [("B", n), ("B",)], input_names=["x", "t"], output_names=["u"])
    with open(path, "wb") as f:
        f.write(model.SerializeToString())
    return {"file": os.path.basename(path), "inputs": [f"x f32[B, {n}]", "t f32[B]"], "output": f"u f32[B, {m}]",
            "opset": int(model.opset_import[0].version), "ops": sorted({node.op_type for node in model.graph.node})}


def _onnx_outputs(path: str, x, t):
    """u of the ONNX model at `path` run by onnxruntime, or None without onnxruntime."""
    try:
        import onnxruntime
    except ImportError:
        return None
    session = onnxruntime.InferenceSession(path, providers=["CPUExecutionProvider"])
    return session.run(["u"], {"x": np.asarray(x, np.float32), "t": np.asarray(t, np.float32)})[0]


def load_actor_params(out_dir: str):
    """The actor's flax parameters of an export DIR, from its orbax checkpoint (``actor/``):
    ``stt_rl.sac.networks.Actor(m, hidden_sizes, layer_norm).apply(params, features)``."""
    path = os.path.abspath(os.path.join(out_dir, ACTOR_DIR))
    if not os.path.isdir(path):
        raise policy_mod.PolicyError(f"{out_dir}: no {ACTOR_DIR}/ (the actor's orbax checkpoint)")
    with ocp.StandardCheckpointer() as c:
        return c.restore(path)


def _check(out_dir: str, pi: Callable, task, cfg, count: int, seed: int) -> dict:
    """How far load_policy(DIR) (numpy, jax), the jax.export artifact and the ONNX model (where
    written, with onnxruntime) are from pi on `count` random (x, t)."""
    x, t = sample_points(task, jax.random.PRNGKey(seed), count, obs_scale=cfg.sac.obs_scale)
    want = np.asarray(jax.jit(pi)(x, t))
    input_set = task.env.input_limit.describe()
    got = {f"load_policy_{b}": policy_mod.load_policy(out_dir, backend=b)(x, t) for b in policy_mod.BACKENDS}
    onnx_path = os.path.join(out_dir, ONNX_FILE)
    if os.path.isfile(onnx_path):
        u = _onnx_outputs(onnx_path, x, t)
        if u is not None:
            got["onnxruntime"] = u
    gaps = {name: _normalized_gap(u, want, input_set) for name, u in got.items()}
    result = {"samples": int(count), "seed": int(seed), "tolerance": CHECK_TOLERANCE,
              "max_normalized_gap": gaps, "passed": all(g <= CHECK_TOLERANCE for g in gaps.values())}
    if not result["passed"]:
        raise ExportError(f"{out_dir}: the exported policy differs from the trained actor by "
                          f"{max(gaps.values()):.3g} of the input range (tolerance {CHECK_TOLERANCE:g}): {gaps}")
    return result


def export_run(run_dir: str, out_dir: str, *, checkpoint: str = "best", seed_index: int = 0,
               check_samples: int = 1000, onnx: bool = False) -> dict:
    """Export the actor of `run_dir` at `checkpoint` ("best", "last" or an env-step count; seed
    `seed_index` of a multi-seed run) into `out_dir` (module doc), also as ONNX with `onnx`,
    checked on `check_samples` random (x, t). Returns policy.json's content."""
    if not os.path.isfile(os.path.join(run_dir, "config.toml")):
        raise ConfigError(f"{run_dir}: not a run directory (no config.toml)")
    if onnx and importlib.util.find_spec("jax2onnx") is None:
        raise ConfigError(_NO_ONNX)
    cfg = task_mod.load_config(os.path.join(run_dir, "config.toml"))
    task = task_mod.build_task(cfg, run_dir=run_dir)
    cfg = task.config  # every default chosen (task.resolve)
    trainer = task_mod.build_trainer(cfg, task.train_env)  # the checkpoint's pytree
    mgr = ckpt.Checkpointer(os.path.join(run_dir, "checkpoints"), cfg.run.keep_checkpoints)
    try:
        if mgr.latest_step() is None:
            raise ConfigError(f"{run_dir}: no checkpoint to export (checkpoints/ is empty)")
        state, step = mgr.restore(trainer, which=_checkpoint_step(mgr, str(checkpoint)))
        step_meta = mgr.meta(step)
    finally:
        mgr.close()
    if not 0 <= seed_index < trainer.num_seeds:
        raise ConfigError(f"--seed-index {seed_index}: the run has {trainer.num_seeds} seed(s)")
    params = jax.device_get(trainer.seed_params(state, seed_index))
    del state  # the buffer and the critics go no further
    env = task.env
    pi = policy_function(task, trainer, params)
    parts, arrays = _parts(cfg, env)
    arrays.update(_flat(params))
    fb = feedback_of(env)
    if fb is not None:
        for key in ("states", "inputs", "gains"):
            arrays[f"feedback/{key}"] = np.asarray(getattr(fb.tracker, key))

    _prepare(out_dir)
    data, platforms, ccv = _serialize(pi, len(env.state_names))
    with open(os.path.join(out_dir, policy_mod.EXPORT_FILE), "wb") as f:
        f.write(data)
    np.savez(os.path.join(out_dir, policy_mod.ARRAYS_FILE), **arrays)
    with ocp.StandardCheckpointer() as c:
        c.save(os.path.abspath(os.path.join(out_dir, ACTOR_DIR)), params)
    task.tube.save(os.path.join(out_dir, TUBE_FILE))
    onnx_meta = _onnx(pi, len(env.state_names), int(env.action_size), os.path.join(out_dir, ONNX_FILE)) if onnx else None

    n, m = len(env.state_names), int(env.action_size)
    meta = {
        "schema": policy_mod.SCHEMA, "schema_version": policy_mod.SCHEMA_VERSION,
        "state_names": list(env.state_names), "dt": float(env.dt), "horizon": float(env.horizon),
        "num_steps": int(env.num_steps), "action_repeat": int(trainer.action_repeat),
        "input": env.input_limit.describe(),
        "call": {"x": f"[B, {n}] float32, the state in state_names order",
                 "t": "[B] float32 seconds (or a scalar)", "u": f"[B, {m}] float32, the physical input",
                 "step": "k = round(t / dt), clipped to [0, num_steps]",
                 "hold": "each u held for action_repeat steps of dt, as in training"},
        "observation": {"size": int(env.observation_size), "parts": parts},
        "network": {"input": "[(x - obs_offset) / obs_scale, the other parts]" if cfg.sac.time_aware
                    else "(x - obs_offset) / obs_scale (time-unaware)",
                    "time_aware": bool(cfg.sac.time_aware),
                    "obs_offset": [float(v) for v in cfg.sac.obs_offset],
                    "obs_scale": [float(v) for v in cfg.sac.obs_scale],
                    "hidden_sizes": [int(h) for h in cfg.sac.hidden_sizes], "layer_norm": bool(cfg.sac.layer_norm),
                    "activation": "relu", "action_size": m, "output": "tanh(mean), mapped onto the input set",
                    "parameters": int(sum(np.size(v) for v in jax.tree.leaves(params)))},
        "feedback": None if fb is None else {
            "kind": "tvlqr", "arrays": ["feedback/states", "feedback/inputs", "feedback/gains"],
            "value": "u = sat(sat(u*(k) - K(k) (x - x*(k))) + (to_input(a) - to_input(0))): the actor's "
                     "action a corrects the planned reference's TVLQR tracker; sat projects onto the input set"},
        "spec": _spec(task.spec, cfg.spec.until),
        "tube": {"file": TUBE_FILE, "shape": task.tube.shape, "variables": list(task.tube.variables),
                 "margin": float(task.tube.margin)},
        "env": {"name": cfg.env.name, "backend": cfg.env.backend},
        "source": _source(run_dir, str(checkpoint), step, step_meta, seed_index),
        "versions": {"stt_rl": __version__, "jax": jax.__version__, "jaxlib": jaxlib.__version__,
                     "python": platform.python_version()},
        "files": {"function": policy_mod.EXPORT_FILE, "arrays": policy_mod.ARRAYS_FILE,
                  "actor": ACTOR_DIR + "/", "tube": TUBE_FILE},
        "function": {"file": policy_mod.EXPORT_FILE, "format": "jax.export (jax.export.deserialize)",
                     "platforms": list(platforms), "calling_convention_version": ccv,
                     "args": [f"x f32[B, {n}]", "t f32[B]"], "result": f"u f32[B, {m}]"},
    }
    if onnx_meta is not None:
        meta["files"]["onnx"] = ONNX_FILE
        meta["onnx"] = onnx_meta
    path = os.path.join(out_dir, policy_mod.POLICY_FILE)
    _write_json(path, meta)
    meta["check"] = _check(out_dir, pi, task, cfg, check_samples, seed=int(cfg.run.seed))
    _write_json(path, meta)
    return meta


def _write_json(path: str, doc: dict) -> None:
    def clean(v):
        return None if isinstance(v, float) and not math.isfinite(v) else v
    doc = json.loads(json.dumps(doc, default=clean), parse_constant=lambda _: None)
    with open(path, "w", encoding="utf-8") as f:
        json.dump(doc, f, indent=1)
        f.write("\n")


def main(argv=None) -> int:
    """The export CLI on `argv` (default sys.argv[1:]); exit code 0, or 2 on a user error."""
    p = argparse.ArgumentParser(prog="python -m stt_rl.export", description=__doc__.split("\n\n")[0])
    p.add_argument("run_dir", help="a run directory (python -m stt_rl.train writes one)")
    p.add_argument("-o", "--out", required=True, help="the export directory (new, empty, or an earlier export)")
    p.add_argument("--checkpoint", default="best", help="best, last, or the env-step count of a checkpoint")
    p.add_argument("--seed-index", type=int, default=0, help="which seed of a multi-seed run (default 0)")
    p.add_argument("--onnx", action="store_true",
                   help=f"also write {ONNX_FILE} (jax2onnx; the [onnx] extra: pip install 'stt-rl[onnx]')")
    p.add_argument("--check-samples", type=int, default=1000,
                   help="random (x, t) on which the export is checked against the actor (default 1000)")
    a = p.parse_args(argv)
    if a.check_samples < 1:
        p.error(f"--check-samples must be >= 1, got {a.check_samples}")
    try:
        meta = export_run(a.run_dir, a.out, checkpoint=a.checkpoint, seed_index=a.seed_index,
                          check_samples=a.check_samples, onnx=a.onnx)
    except (task_mod.USER_ERRORS + (policy_mod.PolicyError,)) as e:
        print(f"export: {task_mod.error_line(e) if isinstance(e, task_mod.USER_ERRORS) else e}", file=sys.stderr)
        return 2
    except ExportError as e:
        print(f"export: {e}", file=sys.stderr)
        return 1
    src, chk = meta["source"], meta["check"]
    print(f"wrote {a.out}: pi(x, t) of {src['env_steps']:,} env steps (checkpoint {src['checkpoint']}, "
          f"eval satisfaction {src['eval_satisfaction']}), {meta['network']['parameters']:,} parameters; "
          f"agrees with the actor on {chk['samples']} random (x, t) to "
          f"{max(chk['max_normalized_gap'].values()):.2g} of the input range")
    return 0


if __name__ == "__main__":
    sys.exit(main())
