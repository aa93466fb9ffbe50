"""A trained controller, loaded for inference: ``pi = load_policy(DIR)``, ``u = pi(x, t)``.

DIR is what ``python -m stt_rl.export RUN_DIR -o DIR`` wrote (``policy.json`` says what each file
holds). ``pi`` maps physical states x [B, n] (the state order of ``pi.state_names``) at times t [B]
(seconds from the start of the task) to the deterministic action's physical input u [B, m], inside
the input set (``pi.input_set``); a single state x [n] at a scalar t gives u [m]. It rebuilds the
observation the actor was trained on from (x, t): the step k = round(t / dt) clipped to
[0, num_steps], the time feature k dt / t_f, the tube features of step k (with
``aids.tube_features``), the state normalization, then the actor's mean squashed by tanh and mapped
onto the input set (with ``aids.reference_feedback``, added to the planned reference's TVLQR
tracker, u*(k) - K(k) (x - x*(k)), and projected onto the input set). The run held each action for ``pi.action_repeat`` steps of dt: a controller
that does the same calls pi every ``pi.action_repeat * pi.dt`` seconds.

This module needs jax and numpy only (no trainer, flax, optax, orbax, brax or MuJoCo), so a
controller runs where the training stack is not installed. Three backends evaluate the network:
"jax" (default: the parameters and tables of ``policy.npz`` in jitted jax, the trained actor's
numbers), "numpy" (the same code in numpy: nothing to compile, within float32 rounding of the
actor) and "export" (the ``jax.export`` artifact ``policy.jaxexport``; jax's deserializer also
needs the ``flatbuffers`` package). The exporter checks all three against the trained actor before
it writes DIR.
"""
from __future__ import annotations

import json
import os
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax import export as jax_export

__all__ = ["load_policy", "Policy", "PolicyError", "step_of", "BACKENDS", "POLICY_FILE", "ARRAYS_FILE", "EXPORT_FILE",
           "SCHEMA", "SCHEMA_VERSION"]

POLICY_FILE = "policy.json"
ARRAYS_FILE = "policy.npz"
EXPORT_FILE = "policy.jaxexport"
SCHEMA = "stt-rl/policy"
SCHEMA_VERSION = 1
_LN_EPS = 1e-6  # flax.linen.LayerNorm's epsilon, which the actor was trained with


class PolicyError(ValueError):
    """A directory that holds no exported policy, or one this stt-rl cannot read."""


def _read(directory: str) -> dict:
    path = os.path.join(directory, POLICY_FILE)
    if not os.path.isdir(directory):
        raise PolicyError(f"{directory}: no such directory (python -m stt_rl.export RUN_DIR -o DIR writes one)")
    if not os.path.isfile(path):
        raise PolicyError(f"{directory}: not an exported policy (no {POLICY_FILE}); "
                          f"python -m stt_rl.export RUN_DIR -o DIR writes one")
    try:
        with open(path, encoding="utf-8") as f:
            meta = json.load(f)
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise PolicyError(f"{path}: not readable as JSON: {e}") from None
    if not isinstance(meta, dict) or meta.get("schema") != SCHEMA:
        raise PolicyError(f"{path}: not an stt-rl policy file (schema {SCHEMA!r} expected)")
    if meta.get("schema_version") != SCHEMA_VERSION:
        raise PolicyError(f"{path}: schema_version {meta.get('schema_version')!r}; this stt-rl reads "
                          f"version {SCHEMA_VERSION}")
    return meta


# --------------------------------------------------------------------------- the observation
# Every function below is written once for both array modules: `xp` is numpy (concrete inputs:
# no compilation, microseconds a call) or jax.numpy (under jit, traceable).


def _time_part(part: dict, arrays: dict) -> Callable:
    scale = np.float32(part["scale"])  # dt / t_f, rounded to float32 as TimeAugmentation does
    return lambda xp, x, k: (k.astype(np.float32) * scale)[..., None]


def _tube_part(part: dict, arrays: dict) -> Callable:
    pre = f"obs/{part['name']}/"
    index = np.asarray(arrays[pre + "index"], np.int32)
    centre, half, rate, ahead = (np.asarray(arrays[pre + k], np.float32) for k in ("centre", "half", "rate", "ahead"))
    ff = np.asarray(arrays.get(pre + "feedforward", np.zeros((1, 0))), np.float32)
    clip = np.float32(part["clip"])

    def features(xp, x, k):  # envs.aids.tube_features
        e = (x[..., index] - xp.asarray(centre)[k]) / xp.asarray(half)[k]
        parts = [xp.clip(e, -clip, clip), xp.asarray(rate)[k]]
        if ahead.shape[-1]:
            parts.append(xp.clip(xp.asarray(ahead)[k], -clip, clip))
        if ff.shape[-1]:  # the planned reference's input, a function of k alone
            parts.append(xp.broadcast_to(xp.asarray(ff)[k], e.shape[:-1] + ff.shape[-1:]))
        return xp.concatenate(parts, axis=-1)

    return features


# How each observation part of policy.json is rebuilt (envs.aids.OBSERVATION_PARTS names them).
_PARTS = {"time": _time_part, "tube_features": _tube_part}


def _observation(meta: dict, arrays: dict) -> Callable:
    """obs(xp, x, k) of policy.json's observation parts."""
    parts = meta["observation"]["parts"]
    if not parts or parts[0]["name"] != "state":
        raise PolicyError(f"{POLICY_FILE}: observation.parts must start with the state")
    unknown = [p["name"] for p in parts[1:] if p["name"] not in _PARTS]
    if unknown:
        raise PolicyError(f"{POLICY_FILE}: observation part {unknown[0]!r} is not known to this stt-rl "
                          f"(known: {', '.join(_PARTS)}); load it with exported=True")
    builders = [_PARTS[p["name"]](p, arrays) for p in parts[1:]]
    return lambda xp, x, k: xp.concatenate([x] + [b(xp, x, k) for b in builders], axis=-1)


def step_of(t, dt: float, num_steps: int, xp=jnp):
    """The step k = round(t / dt) of times t (seconds), clipped to [0, num_steps], int32."""
    return xp.clip(xp.round(t / np.float32(dt)).astype(np.int32), 0, int(num_steps))


# --------------------------------------------------------------------------- the actor


def _layers(arrays: dict, hidden: int, layer_norm: bool) -> list:
    """[(kernel, bias, ln_scale, ln_bias) per hidden layer] + [(kernel, bias)] of the head, from
    the flax names of the actor's MLP (Dense_i, LayerNorm_i)."""
    pre = "actor/params/MLP_0/"
    try:
        get = lambda name: np.asarray(arrays[pre + name], np.float32)
        out = []
        for i in range(hidden):
            ln = (get(f"LayerNorm_{i}/scale"), get(f"LayerNorm_{i}/bias")) if layer_norm else (None, None)
            out.append((get(f"Dense_{i}/kernel"), get(f"Dense_{i}/bias")) + ln)
        out.append((get(f"Dense_{hidden}/kernel"), get(f"Dense_{hidden}/bias")))
    except KeyError as e:
        raise PolicyError(f"{ARRAYS_FILE}: missing the actor parameter {e.args[0]}") from None
    return out


def _rsqrt(xp, v):
    return jax.lax.rsqrt(v) if xp is jnp else np.float32(1.0) / np.sqrt(v)


def _actor(meta: dict, arrays: dict) -> Callable:
    """a(xp, features): the actor's mean action squashed into [-1, 1]^m (stt_rl.sac.networks.Actor)."""
    net = meta["network"]
    layers = _layers(arrays, len(net["hidden_sizes"]), bool(net["layer_norm"]))
    m = int(net["action_size"])
    if layers[-1][0].shape[-1] != 2 * m:  # the head is [mean, log_std]
        raise PolicyError(f"{ARRAYS_FILE}: the actor's head has {layers[-1][0].shape[-1]} outputs, "
                          f"expected {2 * m} for {m} inputs")
    eps = np.float32(_LN_EPS)

    def act(xp, h):
        for kernel, bias, ln_scale, ln_bias in layers[:-1]:
            h = h @ kernel + bias
            if ln_scale is not None:  # flax's LayerNorm: fast variance, then scale and bias
                mu = xp.mean(h, axis=-1, keepdims=True)
                var = xp.maximum(np.float32(0.0), xp.mean(h * h, axis=-1, keepdims=True) - mu * mu)
                h = (h - mu) * (_rsqrt(xp, var + eps) * ln_scale) + ln_bias
            h = xp.maximum(h, np.float32(0.0))
        kernel, bias = layers[-1]
        return xp.tanh((h @ kernel + bias)[..., :m])

    return act


def _features(meta: dict) -> Callable:
    """The networks' input from an observation (stt_rl.sac.features.make_features)."""
    net, n = meta["network"], len(meta["state_names"])
    off = np.asarray(net["obs_offset"] or np.zeros(n), np.float32)
    scale = np.asarray(net["obs_scale"] or np.ones(n), np.float32)
    identity = not net["obs_offset"] and not net["obs_scale"]
    time_aware = bool(net["time_aware"])

    def features(xp, obs):
        x = obs[..., :n] if identity else (obs[..., :n] - off) / scale
        return xp.concatenate([x, obs[..., n:]], axis=-1) if time_aware else x

    return features


def _input_map(spec: dict) -> Callable:
    """envs.inputs' map of actions in [-1, 1]^m onto the input set described by `spec`."""
    if spec["kind"] == "box":
        lo, hi = np.asarray(spec["low"], np.float32), np.asarray(spec["high"], np.float32)
        mid, half = np.float32(0.5) * (hi + lo), np.float32(0.5) * (hi - lo)
        return lambda xp, a: mid + half * xp.clip(a, np.float32(-1.0), np.float32(1.0))
    if spec["kind"] == "ball":
        radius = np.float32(spec["radius"])

        def ball(xp, a):  # envs.inputs.BallInput.to_physical
            a = xp.clip(a, np.float32(-1.0), np.float32(1.0))
            n2sq = xp.sum(a * a, axis=-1, keepdims=True)
            ninf = xp.max(xp.abs(a), axis=-1, keepdims=True)
            nonzero = n2sq > 0
            inv_n2 = xp.where(nonzero, xp.reciprocal(xp.sqrt(xp.where(nonzero, n2sq, np.float32(1.0)))),
                              np.float32(0.0))
            return (radius * ninf * inv_n2) * a

        return ball
    raise PolicyError(f"{POLICY_FILE}: input set of kind {spec['kind']!r} is not known to this stt-rl")


# --------------------------------------------------------------------------- the policy


BACKENDS = ("jax", "numpy", "export")


class Policy:
    """u = pi(x, t): a trained controller (module doc). Attributes: state_names, input_set (the
    input set as policy.json describes it), dt, horizon, num_steps, action_repeat, action_size,
    backend, meta (all of policy.json), directory.

    numpy in, numpy out: states and times given as numpy arrays, lists or floats are evaluated
    by the backend and come back as a numpy array. jax in, jax out: jax arrays (or tracers, under
    jit or vmap) go through the jax function and come back as a jax array."""

    def __init__(self, directory: str, meta: dict, backend: str, concrete_fn: Callable, jax_fn: Callable):
        self.directory = directory
        self.meta = meta
        self.backend = backend
        self.state_names = tuple(meta["state_names"])
        self.input_set = dict(meta["input"])
        self.dt = float(meta["dt"])
        self.horizon = float(meta["horizon"])
        self.num_steps = int(meta["num_steps"])
        self.action_repeat = int(meta.get("action_repeat", 1))
        self.action_size = int(meta["network"]["action_size"])
        self._concrete, self._jax = concrete_fn, jax_fn

    def __call__(self, x, t):
        """u [B, m] (or [m]) for states x [B, n] (or [n]) in the order of state_names at times
        t [B] (or a scalar, shared by the batch) in seconds."""
        use_jax = isinstance(x, jax.Array) or isinstance(t, jax.Array)
        xp = jnp if use_jax else np
        x, t = xp.asarray(x, np.float32), xp.asarray(t, np.float32)
        n = len(self.state_names)
        if x.ndim not in (1, 2) or x.shape[-1] != n:
            raise ValueError(f"x must be [n] or [B, n] with n = {n} (the state {', '.join(self.state_names)}), "
                             f"got shape {tuple(x.shape)}")
        single = x.ndim == 1
        xb = x[None] if single else x
        if t.ndim > 1 or (t.ndim == 1 and t.shape[0] != xb.shape[0]):
            raise ValueError(f"t must be a scalar or [B] with B = {xb.shape[0]} (one time a state), "
                             f"got shape {tuple(t.shape)}")
        u = (self._jax if use_jax else self._concrete)(xb, xp.broadcast_to(t, (xb.shape[0],)))
        return u[0] if single else u

    def __repr__(self) -> str:
        src = self.meta.get("source", {})
        return (f"Policy({self.directory!r}: {len(self.state_names)} states -> {self.action_size} inputs, "
                f"dt {self.dt:g} s, horizon {self.horizon:g} s, from {src.get('env_steps', '?')} env steps, "
                f"backend {self.backend})")


def _saturate(spec: dict) -> Callable:
    """The projection onto the input set (envs.inputs' ``saturate``)."""
    if spec["kind"] == "box":
        lo, hi = np.asarray(spec["low"], np.float32), np.asarray(spec["high"], np.float32)
        return lambda xp, u: xp.clip(u, lo, hi)
    radius = np.float32(spec["radius"])

    def ball(xp, u):
        n = xp.sqrt(xp.sum(u * u, axis=-1, keepdims=True))
        return u * xp.minimum(np.float32(1.0), radius / xp.maximum(n, np.float32(1e-30)))

    return ball


def _feedback(meta: dict, arrays: dict, to_input: Callable) -> Callable:
    """u(xp, x, k, a): the action's input, or with policy.json's ``feedback`` the planned
    reference's tracker corrected by it (envs.aids.tracked_input)."""
    if not meta.get("feedback"):
        return lambda xp, x, k, a: to_input(xp, a)
    try:
        X, U, G = (np.asarray(arrays[f"feedback/{key}"], np.float32) for key in ("states", "inputs", "gains"))
    except KeyError as e:
        raise PolicyError(f"{ARRAYS_FILE}: missing the tracker's array {e.args[0]}") from None
    sat = _saturate(meta["input"])
    last = X.shape[0] - 1

    def u(xp, x, k, a):
        k = xp.clip(k, 0, last)
        e = x - xp.asarray(X)[k]
        u_fb = xp.asarray(U)[k] - xp.einsum("...mn,...n->...m", xp.asarray(G)[k], e)
        centre = to_input(xp, xp.zeros(a.shape[-1:], np.float32))
        return sat(xp, sat(xp, u_fb) + to_input(xp, a) - centre)

    return u


def _from_arrays(directory: str, meta: dict, backend: str) -> tuple[Callable, Callable]:
    path = os.path.join(directory, ARRAYS_FILE)
    try:
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError) as e:
        raise PolicyError(f"{path}: not readable: {e}") from None
    obs = _observation(meta, arrays)
    features, act = _features(meta), _actor(meta, arrays)
    to_input = _feedback(meta, arrays, _input_map(meta["input"]))
    dt, K = float(meta["dt"]), int(meta["num_steps"])

    def pi(xp, x, t):
        k = step_of(t, dt, K, xp)
        return to_input(xp, x, k, act(xp, features(xp, obs(xp, x, k))))

    jitted = jax.jit(lambda x, t: pi(jnp, x, t))
    if backend == "numpy":
        return (lambda x, t: pi(np, x, t)), jitted
    return (lambda x, t: np.asarray(jitted(x, t))), jitted


def _from_export(directory: str) -> tuple[Callable, Callable]:
    path = os.path.join(directory, EXPORT_FILE)
    if not os.path.isfile(path):
        raise PolicyError(f"{directory}: no {EXPORT_FILE} (the jax.export artifact)")
    try:
        with open(path, "rb") as f:
            exported = jax_export.deserialize(bytearray(f.read()))
    except ImportError as e:
        raise PolicyError(f"{path}: jax.export's deserializer needs the flatbuffers package "
                          f"(pip install flatbuffers): {e}") from None
    except Exception as e:  # a corrupt or incompatible artifact: jax raises assorted errors
        raise PolicyError(f"{path}: jax.export could not read it ({type(e).__name__}: {e}); "
                          f"load_policy(DIR) with the jax or numpy backend uses {ARRAYS_FILE}") from None
    call = jax.jit(exported.call)
    return (lambda x, t: np.asarray(call(x, t))), call


def load_policy(directory: str | os.PathLike, *, backend: str = "jax") -> Policy:
    """The controller u = pi(x, t) exported into `directory` (module doc). `backend`: "jax" (the
    parameters of policy.npz in jitted jax: the trained actor's numbers; each new batch size
    compiles once, ~0.3 s on a CPU), "numpy" (the same in numpy: nothing to compile, within
    float32 rounding of the actor, ~1e-6 of the input range) or "export" (the jax.export artifact,
    policy.jaxexport; needs flatbuffers). A directory that holds no exported policy is a PolicyError."""
    if backend not in BACKENDS:
        raise ValueError(f"backend={backend!r}; choose one of {', '.join(BACKENDS)}")
    directory = os.fspath(directory)
    meta = _read(directory)
    fns = _from_export(directory) if backend == "export" else _from_arrays(directory, meta, backend)
    return Policy(directory, meta, backend, *fns)
