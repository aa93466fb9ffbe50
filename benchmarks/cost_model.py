"""Cost model of SAC training: how the time grows with num_envs, horizon, width and updates per step,
against the physical limit (the FLOPs of one update over the device's peak).

    python benchmarks/cost_model.py [--quick] [--gpu-sizes] [--out FILE] [--plot FILE]
                                    [--env turtlebot] [--peak-tflops X] [--axes num_envs,updates,width,horizon]

Measured (``stt_rl.sac.make_train`` on ``envs.make(env, auto_reset=False)``, analytic; float32;
one axis at a time around the base point num_envs=128, batch 256, 16 updates per vectorised env
step, (256, 256) MLPs; each point its own trainer, timed over whole jitted chunks after warm-up
chunks that compile it and fill the buffer past one batch, so every timed iteration updates; every
rate is from the fastest of the timed calls, as the 2-core machine may be shared, with the median
and the load average kept beside it):

- num_envs axis: env steps/s, updates/s, seconds per chunk, first chunk (compile + run). Beside
  it (at every point) the same compiled trainer before ``learning_starts``: chunks without
  updates, the cost of collection alone (policy forward, env step, buffer insert, resets).
  Fits: t_iter = c + d * N, for training and for collection alone.
- updates_per_step axis: the same; fit t_iter = a + b * G (b: seconds per update, a: per iteration).
- width axis: hidden sizes (w, w); seconds per update against the FLOP-peak bound.
- horizon axis: episode length H steps (``horizon=H*dt``): (a) training throughput (only the
  reset frequency changes: expected flat); (b) one evaluation, ``stt_rl.evaluator.make_evaluator``
  over E rollouts of H steps with the STL monitor, on phi1 (experiments/specs/phi1.toml) with its
  time intervals scaled to the horizon and a random degree-6 Bernstein ball tube over (x, y) (tube
  reward in the env, tube fraction in the evaluation); the monitor alone is timed too.

The ceiling: bare updates with no env and no buffer, in one jitted ``lax.scan`` of many steps over
a bank of 8 pre-drawn batches: (1) critic-shaped, MLP (obs+act) -> w -> w -> 1, MSE, fwd + bwd +
optax.adam; (2) SAC-shaped, the trainer's own update (stt_rl.sac.losses: soft target, twin critic,
actor, temperature, Polyak; Adam: ``stt_rl.sac.update.sac_update``, the function the trainer calls),
minus the buffer gather and the pmean. Ratio = trainer
updates/s over each ceiling (the target: within 2x of it).

FLOPs of one SAC update: analytic (matmuls only, 2*in*out per layer per sample; see
``sac_update_flops`` for what each pass costs) and XLA's ``cost_analysis()`` of one jitted update.
Achieved FLOP/s = FLOPs per update * updates/s, against the peak: ``--peak-tflops``, else a table by
``device_kind`` (GPU: fp32 and TF32 tensor, dense; JAX's default matmul precision uses TF32), else
for the CPU an estimate, cores * GHz * FLOP/cycle (64 with AVX-512, 32 with AVX2 FMA).

Writes benchmarks/results/cost_model[_quick].json and a 2x2 figure next to it (.png; ``--plot``).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
if ROOT not in sys.path:  # python benchmarks/cost_model.py
    sys.path.insert(0, ROOT)

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

BASE = dict(num_envs=128, batch_size=256, updates_per_step=16, width=256, depth=2)
QUICK_BASE = dict(num_envs=16, batch_size=32, updates_per_step=2, width=32, depth=2)
AXES = ("num_envs", "updates", "width", "horizon")

# Sweep sizes per profile. updates_target: gradient updates per timed chunk (chunk_iterations =
# ceil(updates_target / G)); collect_chunks: chunks timed before updates start; min_time_s / reps:
# each point is timed over at least min_reps chunks and min_time_s seconds, at most max_reps.
SIZES = {
    "cpu": dict(num_envs=[32, 128, 1024, 8192], updates=[1, 4, 16, 64], width=[64, 128, 256, 512],
                horizon_train=[50, 350, 1400], horizon_eval=[50, 100, 200, 350, 700, 1400],
                eval_episodes=256, ceiling_batches=[256, 1024], ceiling_steps=64,
                updates_target=64, collect_chunks=10, min_time_s=1.0, min_reps=3, max_reps=5,
                buffer_size=1_000_000),
    "gpu": dict(num_envs=[256, 1024, 4096, 16384, 65536], updates=[1, 2, 4, 8, 16, 32, 64],
                width=[64, 128, 256, 512, 1024], horizon_train=[50, 350, 3500],
                horizon_eval=[50, 100, 350, 1000, 3500], eval_episodes=1000,
                ceiling_batches=[256, 1024, 4096], ceiling_steps=1000,
                updates_target=512, collect_chunks=8, min_time_s=1.0, min_reps=3, max_reps=10,
                buffer_size=1_000_000),
    "quick": dict(num_envs=[16, 32], updates=[1, 2], width=[16, 32], horizon_train=[20, 350],
                  horizon_eval=[20, 40], eval_episodes=16, ceiling_batches=[32], ceiling_steps=8,
                  updates_target=4, collect_chunks=2, min_time_s=0.0, min_reps=1, max_reps=1,
                  buffer_size=10_000),
}

# Dense peak TFLOP/s by device kind (substring, first match): fp32 on the CUDA cores, TF32 on the
# tensor cores (NVIDIA data sheets; the sparse figures are twice these).
GPU_PEAKS = (
    ("H100 PCIe", {"fp32": 51.0, "tf32": 378.0}),
    ("H100 NVL", {"fp32": 60.0, "tf32": 418.0}),
    ("H100", {"fp32": 67.0, "tf32": 495.0}),  # SXM
    ("H200", {"fp32": 67.0, "tf32": 495.0}),
    ("GH200", {"fp32": 67.0, "tf32": 495.0}),
    ("A100", {"fp32": 19.5, "tf32": 156.0}),
    ("L40S", {"fp32": 91.6, "tf32": 183.0}),
    ("L4", {"fp32": 30.3, "tf32": 60.0}),
)


# --------------------------------------------------------------------------- FLOP counting


def mlp_flops(sizes, batch: int = 1) -> int:
    """Matmul FLOPs of one forward pass of an MLP with layer sizes ``sizes`` (input first, output
    last) over ``batch`` samples: 2 * in * out per layer per sample (a multiply and an add)."""
    sizes = [int(s) for s in sizes]
    return int(batch) * sum(2 * a * b for a, b in zip(sizes[:-1], sizes[1:]))


def sac_update_flops(feat_size: int, action_size: int, hidden, batch: int, num_critics: int = 2) -> dict:
    """Analytic matmul FLOPs of one SAC gradient update (``stt_rl.sac.update.sac_update``).

    With F_a = actor forward (feat -> hidden -> 2m) and F_c = one critic forward
    (feat + m -> hidden -> 1), both over the batch, a forward costs F, a backward that needs the
    weight gradients 2F (dW and dx for every layer), a backward that needs only the input
    gradients F. The update does:

    - soft target: actor forward on s' and the target critics' forward: F_a + 2 F_c;
    - critic step: the twin critics, forward + full backward: 2 * 3 F_c;
    - actor step: actor forward + full backward (3 F_a), the twin critics' forward and their
      backward to the action only (2 * 2 F_c).

    Total 4 F_a + 12 F_c (elementwise work -- Adam, tanh, log-probs, Polyak -- is not counted).
    """
    hidden = [int(h) for h in hidden]
    fa = mlp_flops([feat_size, *hidden, 2 * action_size], batch)
    fc = mlp_flops([feat_size + action_size, *hidden, 1], batch)
    k = num_critics
    parts = {"target": fa + k * fc, "critic_step": k * 3 * fc, "actor_step": 3 * fa + k * 2 * fc}
    return {**parts, "total": sum(parts.values()), "actor_forward": fa, "critic_forward": fc}


def critic_update_flops(in_size: int, hidden, batch: int) -> int:
    """One bare critic-shaped update: forward + full backward of in -> hidden -> 1: 3 F."""
    return 3 * mlp_flops([in_size, *hidden, 1], batch)


def xla_cost(fn, *args) -> dict:
    """XLA's cost analysis of ``jax.jit(fn)(*args)``: {"flops", "bytes_accessed"} (None if absent).
    ``cost_analysis()`` returns a dict, or a list of dicts in older jax, or None."""
    out = {"flops": None, "bytes_accessed": None}
    try:
        ca = jax.jit(fn).lower(*args).compile().cost_analysis()
    except Exception as e:  # pragma: no cover - backend without cost analysis
        out["error"] = f"{type(e).__name__}: {e}"[:200]
        return out
    if isinstance(ca, (list, tuple)):
        ca = ca[0] if ca else None
    if not ca:
        return out
    for key, name in (("flops", "flops"), ("bytes accessed", "bytes_accessed")):
        v = ca.get(key)
        if v is not None and float(v) >= 0:
            out[name] = float(v)
    return out


# --------------------------------------------------------------------------- the device's peak


def _cpuinfo() -> dict:
    info = {"mhz": [], "flags": set(), "model": None}
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                k, _, v = line.partition(":")
                k = k.strip()
                if k == "cpu MHz":
                    info["mhz"].append(float(v))
                elif k == "flags" and not info["flags"]:
                    info["flags"] = set(v.split())
                elif k == "model name" and info["model"] is None:
                    info["model"] = v.strip()
    except (OSError, ValueError):
        pass
    return info


def device_peak(peak_tflops: float | None = None) -> dict:
    """The peak to compare with: {"tflops", "kind", "source", "estimate", "table"}."""
    dev = jax.devices()[0]
    kind = getattr(dev, "device_kind", dev.platform)
    precision = getattr(jax.config, "jax_default_matmul_precision", None)
    if peak_tflops:
        return {"tflops": float(peak_tflops), "kind": kind, "source": "--peak-tflops", "estimate": False,
                "table": {"given": float(peak_tflops)}}
    if dev.platform == "gpu":
        for sub, table in GPU_PEAKS:
            if sub.lower() in kind.lower():
                # f32 matmuls run on TF32 tensor cores unless the precision is raised.
                use = "fp32" if str(precision).lower() in ("highest", "float32", "f32_f32_f32") else "tf32"
                return {"tflops": table[use], "kind": kind, "estimate": False, "table": dict(table),
                        "source": f"data sheet, {sub}, dense {use} (jax_default_matmul_precision={precision})"}
        return {"tflops": None, "kind": kind, "source": "unknown GPU: pass --peak-tflops", "estimate": False,
                "table": {}}
    if dev.platform == "cpu":
        ci = _cpuinfo()
        try:
            cores = len(os.sched_getaffinity(0))
        except AttributeError:  # pragma: no cover
            cores = os.cpu_count() or 1
        ghz = (max(ci["mhz"]) / 1000.0) if ci["mhz"] else 2.0
        fl = ci["flags"]
        per_cycle, isa = ((64, "AVX-512: 2 FMA x 16 fp32") if "avx512f" in fl else
                          (32, "AVX2: 2 FMA x 8 fp32") if {"avx2", "fma"} <= fl else
                          (16, "AVX") if "avx" in fl else (8, "SSE"))
        tf = cores * ghz * per_cycle / 1000.0
        return {"tflops": tf, "kind": kind, "estimate": True,
                "table": {"cores": cores, "ghz": ghz, "fp32_flop_per_cycle": per_cycle, "cpu": ci["model"]},
                "source": f"estimate: {cores} cores x {ghz:.2f} GHz x {per_cycle} FLOP/cycle ({isa}); "
                          "vCPUs that are hyperthreads of one core share its FMA units, and XLA may not "
                          "use the widest vectors"}
    return {"tflops": None, "kind": kind, "source": "unknown device: pass --peak-tflops", "estimate": False,
            "table": {}}


# --------------------------------------------------------------------------- timing helpers


def _load():
    try:
        return os.getloadavg()[0]
    except OSError:  # pragma: no cover
        return None


def _block(x):
    return jax.block_until_ready(x)


def _time_calls(call, state, min_time: float, min_reps: int, max_reps: int):
    """Call ``state = call(state)`` until min_reps and min_time are reached (at most max_reps)."""
    times = []
    while len(times) < max(1, min_reps) or (sum(times) < min_time and len(times) < max_reps):
        t0 = time.perf_counter()
        state = _block(call(state))
        times.append(time.perf_counter() - t0)
    return state, times


def _make_env(name: str, **kw):
    import envs

    return envs.make(name, auto_reset=False, **kw)


def trainer_point(env, *, num_envs: int, batch_size: int, updates_per_step: int, width: int, depth: int,
                  sz: dict, collect: bool = False) -> dict:
    """Time one trainer configuration: env steps/s, updates/s, s per chunk, first chunk (compile).

    With ``collect``, ``learning_starts`` is set past the first ``1 + collect_chunks`` chunks, so
    the same compiled trainer first runs chunks without updates (policy forward, env step, buffer
    insert, resets: the cost of collection alone, timed as ``collect_*``), then with them.
    """
    from stt_rl.config import SACConfig
    from stt_rl.sac import make_train

    N, B, G = int(num_envs), int(batch_size), int(updates_per_step)
    K = max(2, math.ceil(sz["updates_target"] / max(G, 1)))
    nc = int(sz["collect_chunks"]) if collect else 0
    # filled * N >= starts first holds at the first iteration after the 1 + nc collection chunks.
    starts = max(B, (1 + nc) * K * N + 1) if collect else B
    cfg = SACConfig(num_envs=N, batch_size=B, updates_per_step=G, hidden_sizes=(int(width),) * depth,
                    learning_starts=starts, buffer_size=max(int(sz["buffer_size"]), starts + 4 * K * N))
    tr = make_train(cfg, env, chunk_iterations=K)
    state = _block(tr.init(jax.random.PRNGKey(0)))
    box = {"state": state}

    def call(_):
        box["state"], box["m"] = tr.train_chunk(box["state"])
        return box["m"]

    t0 = time.perf_counter()
    call(None)
    _block(box["m"])
    first = time.perf_counter() - t0
    row = dict(num_envs=N, batch_size=B, updates_per_step=G, width=int(width), depth=depth, chunk_iterations=K)
    if collect:
        ctimes = []
        for _ in range(nc):
            t0 = time.perf_counter()
            _block(call(None))
            ctimes.append(time.perf_counter() - t0)
        if float(box["m"]["updates"][0]) != 0:
            print("  warning: updates during the collection chunks", file=sys.stderr)
        tc = float(min(ctimes))
        row.update(collect_chunks=nc, collect_s_per_chunk=tc, collect_s_per_chunk_median=float(np.median(ctimes)),
                   collect_s_per_iteration=tc / K, collect_env_steps_per_s=K * N / tc,
                   collect_chunk_times_s=ctimes)
    # Untimed chunks until one runs all its K * G updates (the buffer holds a batch throughout).
    warm = 0
    while warm < 20:
        u0 = float(box["m"]["updates"][0])
        _block(call(None))
        warm += 1
        if float(box["m"]["updates"][0]) - u0 >= K * G - 0.5:
            break
    u0 = float(box["m"]["updates"][0])
    _, times = _time_calls(call, None, sz["min_time_s"], sz["min_reps"], sz["max_reps"])
    upd_per_chunk = (float(box["m"]["updates"][0]) - u0) / len(times)
    if abs(upd_per_chunk - K * G) > 0.5:
        print(f"  warning: {upd_per_chunk:.0f} updates per chunk, expected {K * G}", file=sys.stderr)
    t = float(min(times))
    row.update(timed_chunks=len(times), s_per_chunk=t, s_per_chunk_median=float(np.median(times)), chunk_times_s=times,
               s_per_iteration=t / K, env_steps_per_s=K * N / t, updates_per_s=upd_per_chunk / t,
               updates_per_chunk=upd_per_chunk, s_per_update=t / max(upd_per_chunk, 1.0),
               first_chunk_s=first, warmup_chunks=warm, devices=int(np.asarray(tr.mesh.devices).size),
               loadavg_1min=_load())
    row["compile_s_est"] = max(first - (row.get("collect_s_per_chunk") or t), 0.0)
    if collect:
        row["collect_share"] = min(row["collect_s_per_iteration"] / row["s_per_iteration"], 1.0)
    return row


# --------------------------------------------------------------------------- bare ceilings


def _bank(key, batch: int, shapes: dict, n: int = 8):
    keys = jax.random.split(key, len(shapes))
    return {k: jax.random.normal(kk, (n, batch) + tuple(s), jnp.float32) for kk, (k, s) in zip(keys, shapes.items())}


def _scan_loop(step, steps: int, n_bank: int = 8):
    """jit(carry, bank) -> carry after ``steps`` updates, batch i taken from bank[i % n_bank]."""

    def loop(carry, bank):
        def body(c, i):
            batch = jax.tree.map(lambda x: x[i % n_bank], bank)
            return step(c, batch), None

        carry, _ = jax.lax.scan(body, carry, jnp.arange(steps))
        return carry

    return jax.jit(loop, donate_argnums=0)


def make_critic_update(in_size: int, hidden, lr: float = 3e-4):
    """Bare critic-shaped update: MLP in -> hidden -> 1, MSE, grad, Adam."""
    import optax

    from stt_rl.sac.networks import MLP

    net = MLP(tuple(hidden), 1)
    tx = optax.adam(lr)

    def init(key):
        p = net.init(key, jnp.zeros((1, in_size), jnp.float32))
        return (p, tx.init(p))

    def step(carry, batch):
        p, opt = carry

        def loss(p):
            q = net.apply(p, batch["x"])[..., 0]
            return jnp.mean((q - batch["y"][..., 0]) ** 2)

        g = jax.grad(loss)(p)
        upd, opt = tx.update(g, opt, p)
        return (optax.apply_updates(p, upd), opt)

    return init, step, {"x": (in_size,), "y": (1,)}


def make_sac_update(feat_size: int, action_size: int, hidden, lr: float = 3e-4, gamma: float = 0.99,
                    tau: float = 0.005):
    """The trainer's SAC update (``stt_rl.sac.update.sac_update``, the same function) on
    pre-drawn batches of network inputs: no buffer gather, no pmean."""
    import optax

    from stt_rl.sac import Batch, Learner, SACParams, sac_update
    from stt_rl.sac.networks import Actor, TwinCritic

    m = action_size
    actor, critic = Actor(m, tuple(hidden)), TwinCritic(tuple(hidden))
    learner = Learner(actor, critic, optax.adam(lr), optax.adam(lr), optax.adam(lr), gamma, tau, float(-m))

    def init(key):
        ka, kc = jax.random.split(key)
        f, a = jnp.zeros((1, feat_size), jnp.float32), jnp.zeros((1, m), jnp.float32)
        ap, cp = actor.init(ka, f), critic.init(kc, f, a)
        la = jnp.zeros((), jnp.float32)
        tp = jax.tree.map(jnp.copy, cp)  # its own buffers: the loop donates the carry
        return SACParams(ap, cp, tp, la, learner.actor_tx.init(ap), learner.critic_tx.init(cp),
                         learner.alpha_tx.init(la))

    def step(params, b):
        rew = b["rew"][..., 0]
        batch = Batch(b["f"], jnp.tanh(b["act"]), rew, jnp.ones_like(rew), b["nf"])
        return sac_update(learner, params, batch, b["eps_pi"], b["eps_next"])[0]

    shapes = {"f": (feat_size,), "nf": (feat_size,), "act": (m,), "rew": (1,), "eps_pi": (m,), "eps_next": (m,)}
    return init, step, shapes


def ceiling_point(kind: str, *, feat_size: int, action_size: int, width: int, depth: int, batch: int,
                  sz: dict) -> dict:
    """Updates/s of a bare update (kind "critic" or "sac") in one jitted scan; with XLA's FLOPs."""
    hidden = (int(width),) * depth
    if kind == "critic":
        init, step, shapes = make_critic_update(feat_size + action_size, hidden)
        analytic = critic_update_flops(feat_size + action_size, hidden, batch)
    else:
        init, step, shapes = make_sac_update(feat_size, action_size, hidden)
        analytic = sac_update_flops(feat_size, action_size, hidden, batch)["total"]
    bank = _bank(jax.random.PRNGKey(1), batch, shapes)
    carry = init(jax.random.PRNGKey(0))
    one = jax.tree.map(lambda x: x[0], bank)
    xla = xla_cost(step, carry, one)
    S = int(sz["ceiling_steps"])
    loop = _scan_loop(step, S)
    t0 = time.perf_counter()
    carry = _block(loop(carry, bank))
    first = time.perf_counter() - t0
    carry, times = _time_calls(lambda c: loop(c, bank), carry, sz["min_time_s"], sz["min_reps"], sz["max_reps"])
    t = float(min(times))
    return dict(kind=kind, batch_size=int(batch), width=int(width), depth=depth, steps_per_call=S,
                timed_calls=len(times), s_per_call=t, s_per_call_median=float(np.median(times)),
                updates_per_s=S / t, s_per_update=t / S, first_call_s=first, loadavg_1min=_load(),
                flops_analytic=analytic, flops_xla=xla["flops"], bytes_accessed_xla=xla["bytes_accessed"])


# --------------------------------------------------------------------------- horizon: spec, tube, eval


def scaled_spec(steps: int, dt: float):
    """phi1 (experiments/specs/phi1.toml) over a horizon of ``steps`` samples: its time intervals
    scaled from 35 s to steps * dt (rounded to samples), the same regions and initial set."""
    import tomllib

    from stt_rl import stl

    with open(os.path.join(ROOT, "experiments", "specs", "phi1.toml"), "rb") as f:
        d = tomllib.load(f)["spec"]
    T0 = float(d["horizon"])
    s = lambda sec: f"{round(sec / T0 * steps) * dt:.10g}"  # noqa: E731
    T = s(T0)
    formula = (f"G[0,{T}] in(S) & G[{s(15)},{s(20)}] in(G1) & F[{s(33)},{T}] in(G2) & "
               f"G[0,{s(20)}] !in(O1) & G[{s(20)},{s(30)}] !in(O2)")
    data = {"variables": d["variables"], "horizon": steps * dt, "formula": formula,
            "regions": d["regions"], "initial": d.get("initial", {})}
    return stl.spec_from_dict(data, text=formula)


def random_ball_tube(horizon: float, variables=("x", "y")):
    """A degree-6 Bernstein ball tube with random coefficients (as in env_throughput)."""
    from stt_rl.tubes import Basis, Tube

    rng = np.random.default_rng(0)
    c = rng.normal(size=(7, len(variables))).astype(np.float32)
    return Tube.from_numpy("ball", tuple(variables), Basis("bernstein", 6, 1, float(horizon)),
                           (c + 5.0, np.abs(rng.normal(size=7)).astype(np.float32) + 1.0))


def eval_point(env_name: str, steps: int, *, width: int, depth: int, episodes: int, sz: dict) -> dict:
    """Time one evaluation (E rollouts of ``steps`` steps + the STL monitor) and the monitor alone."""
    import envs
    from envs.base import state_indices

    from stt_rl import stl
    from stt_rl.config import SACConfig
    from stt_rl.evaluator import make_evaluator
    from stt_rl.sac import make_train

    dt = float(envs.config(env_name).dt)
    if env_name == "turtlebot":
        spec = scaled_spec(steps, dt)
        tube = random_ball_tube(steps * dt)
        env = _make_env(env_name, horizon=steps * dt, tube=tube,
                        initial={k: tuple(v) for k, v in spec.initial.items()})
    else:  # a generic spec over the first state variable
        env0 = _make_env(env_name, horizon=steps * dt)
        v = env0.state_names[0]
        T = f"{steps * dt:.10g}"
        text = f"G[0,{T}] ({v} <= 1000000) & F[{(steps // 2) * dt:.10g},{T}] ({v} >= -1000000)"
        spec = stl.spec_from_dict({"variables": list(env0.state_names), "horizon": steps * dt,
                                   "formula": text}, text=text)
        tube, env = None, env0
    cfg = SACConfig(num_envs=1, batch_size=1, hidden_sizes=(int(width),) * depth, buffer_size=2,
                    learning_starts=1)
    tr = make_train(cfg, env, chunk_iterations=1)  # for its policy; the actor is initialised alone
    params = tr.actor.init(jax.random.PRNGKey(0), jnp.zeros((1, int(env.observation_size)), jnp.float32))
    evaluate, _ = make_evaluator(env, tr.policy, spec, tube, episodes=int(episodes))
    key = jax.random.PRNGKey(7)
    t0 = time.perf_counter()
    res = _block(evaluate(params, key))
    first = time.perf_counter() - t0
    sat = float(np.mean(np.asarray(res["satisfied"])))
    _, times = _time_calls(lambda _: evaluate(params, key), None, sz["min_time_s"], sz["min_reps"], sz["max_reps"])
    t = float(min(times))
    # The monitor alone, on random signals of the same shape.
    idx = state_indices(spec.variables, env.state_names)
    sig = jax.random.normal(jax.random.PRNGKey(3), (int(episodes), steps + 1, len(idx)), jnp.float32)
    mon = jax.jit(lambda s: stl.robustness(spec.formula, s, dt, variables=tuple(spec.variables), jit=False))
    _block(mon(sig))
    _, mt = _time_calls(lambda _: mon(sig), None, sz["min_time_s"] / 2, sz["min_reps"], sz["max_reps"])
    tm = float(min(mt))
    return dict(horizon_steps=int(steps), horizon_s=steps * dt, episodes=int(episodes), width=int(width),
                eval_s=t, eval_s_median=float(np.median(times)), first_eval_s=first,
                compile_s_est=max(first - t, 0.0), loadavg_1min=_load(),
                rollout_steps_per_s=episodes * steps / t, monitor_s=tm, monitor_share=tm / t,
                satisfaction=sat, formula=spec.text, tube="random Bernstein ball, degree 6" if tube else None)


# --------------------------------------------------------------------------- fits and summary


def _fit(x, y):
    """Least-squares y = a + b x: (a, b), or (None, None) with fewer than 2 distinct x."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if len(set(x.tolist())) < 2:
        return None, None
    b, a = np.polyfit(x, y, 1)
    return float(a), float(b)


def _frac(flops, rate, peak_tflops):
    if flops is None or rate is None or not peak_tflops:
        return None
    return flops * rate / (peak_tflops * 1e12)


# --------------------------------------------------------------------------- figure


def plot(res: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from matplotlib.ticker import NullFormatter

    def xticks(ax, xs):
        xs = sorted(set(xs))
        if xs:
            ax.set_xticks(xs)
            ax.set_xticklabels([f"{x:g}" for x in xs], fontsize=8)
            ax.xaxis.set_minor_formatter(NullFormatter())

    ax_ = res["axes"]
    fig, axs = plt.subplots(2, 2, figsize=(11, 8.5))
    base = res["base"]
    peak = res["peak"]["tflops"]
    sac_ceil = res["summary"].get("sac_ceiling_updates_per_s")
    crit_ceil = res["summary"].get("critic_ceiling_updates_per_s")

    a = axs[0, 0]
    rows = ax_.get("num_envs", [])
    if rows:
        n = [r["num_envs"] for r in rows]
        a.loglog(n, [r["env_steps_per_s"] for r in rows], "o-", label="env steps/s (training)")
        a.loglog(n, [r["updates_per_s"] for r in rows], "s-", label="updates/s (training)")
        a.loglog(n, [r["collect_env_steps_per_s"] for r in rows], "^--", label="env steps/s, collection alone")
        if sac_ceil:
            a.axhline(sac_ceil, color="gray", ls=":", label="bare SAC update ceiling (updates/s)")
        xticks(a, n)
        a.legend(fontsize=8)
    a.set_xlabel("num_envs")
    a.set_ylabel("per second")
    a.set_title(f"num_envs (G={base['updates_per_step']}, batch {base['batch_size']}, width {base['width']})")

    a = axs[0, 1]
    rows = ax_.get("updates_per_step", [])
    if rows:
        g = [r["updates_per_step"] for r in rows]
        a.loglog(g, [r["updates_per_s"] for r in rows], "s-", label="trainer updates/s")
        a.loglog(g, [r["env_steps_per_s"] for r in rows], "o-", alpha=0.6, label="trainer env steps/s")
        if sac_ceil:
            a.axhline(sac_ceil, color="C3", ls="--", label="ceiling: bare SAC update")
        if crit_ceil:
            a.axhline(crit_ceil, color="gray", ls=":", label="ceiling: bare critic update")
        xticks(a, g)
        a.legend(fontsize=8)
    a.set_xlabel("updates_per_step G")
    a.set_ylabel("per second")
    a.set_title(f"updates per env step (num_envs {base['num_envs']})")

    a = axs[1, 0]
    rows = ax_.get("width", [])
    if rows:
        w = [r["width"] for r in rows]
        a.loglog(w, [r["s_per_update"] * 1e3 for r in rows], "s-", label="trainer, s/update (incl. env)")
        cw = res["ceiling"].get("sac_by_width", [])
        if cw:
            a.loglog([r["width"] for r in cw], [r["s_per_update"] * 1e3 for r in cw], "d--",
                     label="bare SAC update")
        if peak:
            fl = [res["flops"]["by_width"][str(x)]["analytic"] for x in w]
            a.loglog(w, [f / (peak * 1e12) * 1e3 for f in fl], "k:",
                     label=f"FLOP bound at {peak:.3g} TFLOP/s" + (" (est.)" if res["peak"]["estimate"] else ""))
        xticks(a, w)
        a.legend(fontsize=8)
    a.set_xlabel("hidden width (2 layers)")
    a.set_ylabel("ms per update")
    a.set_title(f"network width (batch {base['batch_size']})")

    a = axs[1, 1]
    rows = ax_.get("horizon_eval", [])
    if rows:
        h = [r["horizon_steps"] for r in rows]
        a.loglog(h, [r["eval_s"] for r in rows], "o-", label=f"evaluation, {rows[0]['episodes']} rollouts")
        a.loglog(h, [r["monitor_s"] for r in rows], "^--", label="STL monitor alone")
        a.set_ylabel("seconds per evaluation")
        tr = ax_.get("horizon_train", [])
        if tr:
            b = a.twinx()
            b.semilogx([r["horizon_steps"] for r in tr], [r["env_steps_per_s"] for r in tr], "s:", color="C2",
                       label="training env steps/s")
            b.set_ylabel("training env steps/s", color="C2")
            lo = min(r["env_steps_per_s"] for r in tr)
            b.set_ylim(0, 1.3 * max(r["env_steps_per_s"] for r in tr) if lo > 0 else None)
            b.legend(fontsize=8, loc="lower right")
            h = h + [r["horizon_steps"] for r in tr]
        xticks(a, h)
        a.legend(fontsize=8, loc="upper left")
    a.set_xlabel("episode horizon (steps)")
    a.set_title("horizon")

    dev = res.get("device_kind")
    fig.suptitle(f"SAC cost model: {res['env']} on {dev} ({res['profile']} sizes)", fontsize=11)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --------------------------------------------------------------------------- main


def _machine() -> dict:
    try:
        from benchmarks.run_all import machine_info

        return machine_info()
    except Exception:  # pragma: no cover
        return {"platform": platform.platform(), "cpu_count": os.cpu_count()}


def _versions() -> dict:
    out = {}
    for mod in ("jax", "jaxlib", "flax", "optax", "numpy"):
        try:
            out[mod] = __import__(mod).__version__
        except Exception:
            out[mod] = None
    return out


def _ints(s):
    return [int(x) for x in s.split(",") if x.strip()]


class Sweep:
    """The trainer points of one cost-model run: each configuration timed once (``trainer_point``
    with collection), around the base point, and cached by its settings."""

    def __init__(self, env, sz: dict, base: dict):
        self.env, self.sz, self.base, self.cache = env, sz, base, {}

    def point(self, env_obj=None, key_extra=(), **kw) -> dict:
        """The row of the base point with the settings `kw` changed (on `env_obj`, default the
        base env; `key_extra` tells cached points on other envs apart)."""
        b = self.base
        kw = {**dict(num_envs=b["num_envs"], batch_size=b["batch_size"], updates_per_step=b["updates_per_step"],
                     width=b["width"], depth=b["depth"]), **kw}
        key = (tuple(sorted(kw.items())), key_extra)
        if key not in self.cache:
            t0 = time.time()
            self.cache[key] = r = trainer_point(env_obj if env_obj is not None else self.env, sz=self.sz,
                                                collect=True, **kw)
            print(f"  N={r['num_envs']:6d} G={r['updates_per_step']:3d} w={r['width']:5d}"
                  f" {' '.join(map(str, key_extra))}: "
                  f"{r['env_steps_per_s']:12,.0f} steps/s {r['updates_per_s']:10,.1f} updates/s "
                  f"(collection alone {r['collect_env_steps_per_s']:12,.0f} steps/s) "
                  f"{r['s_per_chunk']:.3f} s/chunk, first {r['first_chunk_s']:.1f} s ({time.time() - t0:.1f} s)",
                  flush=True)
        return dict(self.cache[key])


def axis_num_envs(sweep: Sweep) -> tuple[list, dict]:
    """The num_envs axis and its fits t_iter = c + d N, for training and for collection alone."""
    print("num_envs axis", flush=True)
    ns = sorted(set(sweep.sz["num_envs"]) | {sweep.base["num_envs"]})
    rows = [sweep.point(num_envs=n) for n in ns]
    c0, d0 = _fit(ns, [r["s_per_iteration"] for r in rows])
    cc, dc = _fit(ns, [r["collect_s_per_iteration"] for r in rows])
    return rows, {"model": "s_per_iteration = c + d * num_envs", "c_s": c0, "d_s_per_env": d0,
                  "collect_c_s": cc, "collect_d_s_per_env": dc}


def axis_updates(sweep: Sweep, base_row: dict) -> tuple[list, dict]:
    """The updates-per-step axis and its fit t_iter = a + b G (b: seconds per update)."""
    print("updates_per_step axis", flush=True)
    gs = sorted(set(sweep.sz["updates"]) | {sweep.base["updates_per_step"]})
    rows = [sweep.point(updates_per_step=g) for g in gs]
    a0, b0 = _fit(gs, [r["s_per_iteration"] for r in rows])
    return rows, {"model": "s_per_iteration = a + b * G", "a_s_per_iteration": a0, "b_s_per_update": b0,
                  "collect_s_per_iteration_measured": base_row["collect_s_per_iteration"]}


def crossover(fits: dict, G0: int) -> float | None:
    """num_envs at which collection (c + d N) costs as much as the G0 updates (G0 b) of a step."""
    b0 = fits["updates_per_step"]["b_s_per_update"]
    cc, dc = fits["num_envs"]["collect_c_s"], fits["num_envs"]["collect_d_s_per_env"]
    if b0 and dc and dc > 0 and G0 * b0 > cc:
        return (G0 * b0 - cc) / dc
    return None


def axis_width(sweep: Sweep) -> list:
    """The width axis: hidden sizes (w, w) at the base point."""
    print("width axis", flush=True)
    return [sweep.point(width=w) for w in sorted(set(sweep.sz["width"]) | {sweep.base["width"]})]


def axis_horizon(sweep: Sweep, env_name: str) -> tuple[list, list, dict]:
    """The horizon axis: training throughput at horizons of H steps, one evaluation (with the
    STL monitor) against H, and the fit eval_s = a + b H."""
    import envs

    print("horizon axis (training)", flush=True)
    sz, b = sweep.sz, sweep.base
    dt = float(envs.config(env_name).dt)
    default_steps = int(round(float(envs.config(env_name).horizon) / dt))
    train_rows = []
    for h in sorted(set(sz["horizon_train"])):
        e = sweep.env if h == default_steps else _make_env(env_name, horizon=h * dt)
        r = sweep.point(e, key_extra=() if h == default_steps else ("H", h))
        r["horizon_steps"] = h
        train_rows.append(r)
    print(f"horizon axis (evaluation, {sz['eval_episodes']} rollouts)", flush=True)
    eval_rows = []
    for h in sorted(set(sz["horizon_eval"])):
        r = eval_point(env_name, h, width=b["width"], depth=b["depth"], episodes=sz["eval_episodes"], sz=sz)
        eval_rows.append(r)
        print(f"  H={h:5d}: eval {r['eval_s']:.3f} s ({r['rollout_steps_per_s']:,.0f} rollout steps/s), "
              f"monitor {r['monitor_s'] * 1e3:.2f} ms, first {r['first_eval_s']:.1f} s", flush=True)
    a_h, b_h = _fit([r["horizon_steps"] for r in eval_rows], [r["eval_s"] for r in eval_rows])
    return train_rows, eval_rows, {"model": "eval_s = a + b * H", "a_s": a_h, "b_s_per_step": b_h}


def ceilings(sz: dict, base: dict, feat: int, m: int, widths) -> dict:
    """Bare critic- and SAC-shaped updates per second (``ceiling_point``) at the ceiling batch
    sizes, and the SAC one at every width of `widths` (the base batch)."""
    print("ceilings (bare updates, no env, no buffer)", flush=True)
    B0, W0, D = base["batch_size"], base["width"], base["depth"]
    out: dict = {"critic": [], "sac": [], "sac_by_width": []}
    for bsz in sorted(set(sz["ceiling_batches"]) | {B0}):
        for kind in ("critic", "sac"):
            r = ceiling_point(kind, feat_size=feat, action_size=m, width=W0, depth=D, batch=bsz, sz=sz)
            out[kind].append(r)
            print(f"  {kind:6s} batch {bsz:5d} width {W0}: {r['updates_per_s']:10,.1f} updates/s, "
                  f"XLA {r['flops_xla'] or float('nan'):.3g} FLOP vs analytic {r['flops_analytic']:.3g}", flush=True)
    for w in sorted(set(widths) - {W0}) + [W0]:
        if w == W0:
            r = dict(next(c for c in out["sac"] if c["batch_size"] == B0))
        else:
            r = ceiling_point("sac", feat_size=feat, action_size=m, width=w, depth=D, batch=B0, sz=sz)
            print(f"  sac    batch {B0:5d} width {w}: {r['updates_per_s']:10,.1f} updates/s", flush=True)
        out["sac_by_width"].append(r)
    out["sac_by_width"].sort(key=lambda r: r["width"])
    return out


def flops_by_width(ceiling: dict, base: dict, feat: int, m: int) -> dict:
    """FLOPs of one update per width at the base batch: analytic (with its parts) and XLA's."""
    out = {}
    for c in ceiling["sac_by_width"]:
        an = sac_update_flops(feat, m, (c["width"],) * base["depth"], base["batch_size"])
        out[str(c["width"])] = {"analytic": an["total"], "analytic_parts": an, "xla": c["flops_xla"],
                                "xla_bytes_accessed": c["bytes_accessed_xla"],
                                "policy_step_flops_per_env": mlp_flops([feat, *(c["width"],) * base["depth"], 2 * m])}
    return out


def add_achieved(res_axes: dict, ceiling: dict, by_width: dict, pk) -> None:
    """The achieved TFLOP/s and fraction of the peak `pk`, on the width rows and the ceilings."""
    for r in res_axes.get("width", []):
        f = by_width.get(str(r["width"]), {}).get("analytic")
        r["flops_per_update"] = f
        r["achieved_tflops"] = f * r["updates_per_s"] / 1e12 if f else None
        r["fraction_of_peak"] = _frac(f, r["updates_per_s"], pk)
    for r in ceiling["sac_by_width"] + ceiling["sac"] + ceiling["critic"]:
        r["achieved_tflops"] = r["flops_analytic"] * r["updates_per_s"] / 1e12
        r["fraction_of_peak"] = _frac(r["flops_analytic"], r["updates_per_s"], pk)


def summarize(base_row: dict, ceiling: dict, by_width: dict, fits: dict, base: dict, peak: dict) -> dict:
    """The headline numbers: the trainer against the ceilings and the device's peak."""
    B0, W0 = base["batch_size"], base["width"]
    fl0 = by_width[str(W0)]
    pk = peak["tflops"]
    sac0 = next(c for c in ceiling["sac"] if c["batch_size"] == B0)
    crit0 = next(c for c in ceiling["critic"] if c["batch_size"] == B0)
    ups = base_row["updates_per_s"]
    summary = {
        "trainer_updates_per_s": ups,
        "sac_ceiling_updates_per_s": sac0["updates_per_s"],
        "trainer_over_sac_ceiling": ups / sac0["updates_per_s"],
        "trainer_over_critic_ceiling": ups / crit0["updates_per_s"],
        "pct_of_peak": None if pk is None else 100 * _frac(fl0["analytic"], ups, pk),
        "achieved_gflops": fl0["analytic"] * ups / 1e9,
        "critic_ceiling_updates_per_s": crit0["updates_per_s"],
        "trainer_env_steps_per_s": base_row["env_steps_per_s"],
        "collect_share_at_base": base_row["collect_share"],
        "flops_per_update_analytic": fl0["analytic"],
        "flops_per_update_xla": fl0["xla"],
        # Per update the trainer also runs 1/G of a policy forward over num_envs (the env step's action).
        "policy_flops_per_update": fl0["policy_step_flops_per_env"] * base["num_envs"] / base["updates_per_step"],
        "sac_ceiling_pct_of_peak": None if pk is None else 100 * _frac(fl0["analytic"], sac0["updates_per_s"], pk),
        "peak_tflops": pk,
        "peak_is_estimate": peak["estimate"],
        "within_2x_of_sac_ceiling": bool(ups * 2 >= sac0["updates_per_s"]),
        "min_s_per_update_at_peak": None if pk is None else fl0["analytic"] / (pk * 1e12),
    }
    if "updates_per_step" in fits:
        summary["fit_s_per_update"] = fits["updates_per_step"]["b_s_per_update"]
        summary["fit_s_per_iteration_overhead"] = fits["updates_per_step"]["a_s_per_iteration"]
    if "crossover_num_envs_at_base_G" in fits.get("num_envs", {}):
        summary["crossover_num_envs"] = fits["num_envs"]["crossover_num_envs_at_base_G"]
    return summary


NOTES = [
    "every rate is from the fastest timed call (chunk, scan or evaluation; the machine may be "
    "shared: medians are kept as *_median, and each point's 1-min load average as loadavg_1min); "
    "updates/s are counted by the trainer's own update counter",
    "first_chunk_s includes compilation; compile_s_est = first_chunk_s - a collection chunk",
    "horizon_train uses the env without a tube; horizon_eval adds a random ball tube and "
    "phi1 scaled to the horizon",
    "fraction_of_peak counts matmul FLOPs only (analytic); XLA's count adds elementwise work",
]


def _write(res: dict, out: str, fig_path: str) -> None:
    from benchmarks.run_all import _jsonable

    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    with open(out, "w") as f:
        json.dump(_jsonable(res), f, indent=1)
    try:
        plot(res, fig_path)
        res["figure"] = fig_path
    except Exception as e:  # the numbers must never be lost to the figure
        print(f"figure failed: {type(e).__name__}: {e}", file=sys.stderr)
        res["figure"] = None
    with open(out, "w") as f:
        json.dump(_jsonable(res), f, indent=1)


def _print_summary(s: dict, peak: dict, out: str, fig_path: str, wall_s: float) -> None:
    print(f"trainer {s['trainer_updates_per_s']:,.1f} updates/s ({s['trainer_env_steps_per_s']:,.0f} env steps/s); "
          f"bare SAC update {s['sac_ceiling_updates_per_s']:,.1f}/s -> ratio {s['trainer_over_sac_ceiling']:.2f}; "
          f"bare critic {s['critic_ceiling_updates_per_s']:,.1f}/s -> ratio {s['trainer_over_critic_ceiling']:.3f}")
    xf = s["flops_per_update_xla"]
    print(f"FLOPs/update {s['flops_per_update_analytic']:.4g} analytic, {xf or float('nan'):.4g} XLA; "
          f"achieved {s['achieved_gflops']:.3g} GFLOP/s = "
          f"{(s['pct_of_peak'] if s['pct_of_peak'] is not None else float('nan')):.3g}% of "
          f"{peak['tflops']} TFLOP/s{' (estimate)' if peak['estimate'] else ''}")
    print(f"wrote {out} and {fig_path} in {wall_s:.1f} s")


def _args(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="tiny sizes, 2 points per axis (smoke test)")
    p.add_argument("--gpu-sizes", action="store_true", help="the large sweeps (default when jax's backend is gpu)")
    p.add_argument("--cpu-sizes", action="store_true", help="the CPU sweeps even on a GPU")
    p.add_argument("--env", default="turtlebot", help="envs.make name (analytic backend)")
    p.add_argument("--peak-tflops", type=float, default=None, help="device peak to compare with, TFLOP/s")
    p.add_argument("--axes", default=",".join(AXES), help=f"comma list of {AXES}")
    p.add_argument("--num-envs", default=None, help="override the num_envs points (comma list)")
    p.add_argument("--updates", default=None, help="override the updates_per_step points")
    p.add_argument("--widths", default=None, help="override the width points")
    p.add_argument("--horizons", default=None, help="override the evaluation horizons (steps)")
    p.add_argument("--eval-episodes", type=int, default=None, help="rollouts per evaluation")
    p.add_argument("--out", default=None, help="results JSON (default benchmarks/results/cost_model[_quick].json)")
    p.add_argument("--plot", default=None, help="figure (default: the JSON's path with .png)")
    a = p.parse_args(argv)
    bad = sorted(set(s for s in a.axes.split(",") if s) - set(AXES))
    if bad:
        p.error(f"unknown axes {bad}; choose from {AXES}")
    return a


def main(argv=None) -> dict:
    """Run the cost model (module doc) for the command line `argv`; writes the JSON and figure."""
    a = _args(argv)
    axes = [s for s in a.axes.split(",") if s]
    backend = jax.default_backend()
    profile = "quick" if a.quick else "gpu" if (a.gpu_sizes or (backend == "gpu" and not a.cpu_sizes)) else "cpu"
    sz = dict(SIZES[profile])
    for flag, key in ((a.num_envs, "num_envs"), (a.updates, "updates"), (a.widths, "width"),
                      (a.horizons, "horizon_eval")):
        if flag:
            sz[key] = _ints(flag)
    if a.eval_episodes:
        sz["eval_episodes"] = a.eval_episodes
    base = dict(QUICK_BASE if a.quick else BASE)
    out = a.out or os.path.join(HERE, "results", "cost_model_quick.json" if a.quick else "cost_model.json")
    fig_path = a.plot or os.path.splitext(out)[0] + ".png"

    t_start = time.time()
    env = _make_env(a.env)
    feat, m = int(env.observation_size), int(env.action_size)  # time-aware: the features are [x, t/t_f]
    peak = device_peak(a.peak_tflops)
    print(f"cost model: {a.env}, {backend} ({peak['kind']}), {profile} sizes; base {base}", flush=True)
    print(f"peak {peak['tflops']} TFLOP/s ({peak['source']})", flush=True)

    sweep = Sweep(env, sz, base)
    res_axes: dict = {}
    fits: dict = {}
    base_row = sweep.point()
    if "num_envs" in axes:
        res_axes["num_envs"], fits["num_envs"] = axis_num_envs(sweep)
    if "updates" in axes:
        res_axes["updates_per_step"], fits["updates_per_step"] = axis_updates(sweep, base_row)
    if "num_envs" in fits and "updates_per_step" in fits:
        n_cross = crossover(fits, base["updates_per_step"])
        if n_cross is not None:
            fits["num_envs"]["crossover_num_envs_at_base_G"] = n_cross
    if "width" in axes:
        res_axes["width"] = axis_width(sweep)
    if "horizon" in axes:
        res_axes["horizon_train"], res_axes["horizon_eval"], fits["horizon_eval"] = axis_horizon(sweep, a.env)

    ceiling = ceilings(sz, base, feat, m, [r["width"] for r in res_axes.get("width", [])])
    by_width = flops_by_width(ceiling, base, feat, m)
    add_achieved(res_axes, ceiling, by_width, peak["tflops"])
    summary = summarize(base_row, ceiling, by_width, fits, base, peak)
    res = {
        "benchmark": "cost_model", "quick": a.quick, "profile": profile, "env": f"{a.env} (analytic)",
        "backend": backend, "device_kind": peak["kind"], "devices": len(jax.devices()),
        "matmul_precision": str(getattr(jax.config, "jax_default_matmul_precision", None)),
        "versions": _versions(), "machine": _machine(), "base": base, "sizes": sz,
        "peak": peak, "summary": summary, "axes": res_axes, "fits": fits, "ceiling": ceiling,
        "flops": {"convention": sac_update_flops.__doc__.strip().split("\n\n")[1].strip(),
                  "feat_size": feat, "action_size": m, "batch_size": base["batch_size"], "by_width": by_width},
        "notes": NOTES,
    }
    res["wall_s"] = time.time() - t_start
    _write(res, out, fig_path)
    _print_summary(summary, peak, out, fig_path, res["wall_s"])
    return res

if __name__ == "__main__":
    main()
