"""Environment throughput: env steps/s for each env and backend, full stack vs the bare kernel.

Full stack = what training runs: `envs.make(name, num_envs=B, tube=...)` (tube reward from a real
`stt_rl.tubes.Tube` with random Bernstein coefficients: degree 6 for turtlebot (ball over x, y) and
cart-pole (rect over x, theta), degree 5 for spacecraft (rect over w); tabulated tube evaluation,
the default), time feature, episode length, NaN guard, auto-reset. Bare = the DynamicsEnv alone,
vmapped. Both run as one jitted `lax.scan` of T steps; actions come from a pre-generated bank of
8 random [B, m] batches cycled by step index (same for both, so neither pays for an rng).
The MJX rows use smaller sizes and fewer steps (MJX on CPU is slow); beside the MJX cart-pole,
MuJoCo's C `mujoco.rollout` steps the same model (same dt / substeps) for the same B and T.

    python benchmarks/env_throughput.py [--quick] [--sizes 1024,16384,65536] [--backends analytic,mjx]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

import envs

HERE = os.path.dirname(os.path.abspath(__file__))


def real_tube(name: str, horizon: float):
    from stt_rl.tubes.basis import Basis
    from stt_rl.tubes.tube import Tube
    rng = np.random.default_rng(0)
    if name == "turtlebot":
        c = rng.normal(size=(7, 2)).astype(np.float32)
        return Tube.from_numpy("ball", ("x", "y"), Basis("bernstein", 6, 1, horizon),
                               (c + 5.0, np.abs(rng.normal(size=7)).astype(np.float32) + 1.0))
    deg, var = (6, ("x", "theta")) if name == "cartpole" else (5, ("w1", "w2", "w3"))
    c = rng.normal(size=(deg + 1, len(var))).astype(np.float32)
    return Tube.from_numpy("rect", var, Basis("bernstein", deg, 1, horizon), (c - 1.0, c + 1.0))


def _timeit(fn, arg, reps):
    jax.block_until_ready(fn(arg))  # compile + warm
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(arg))
        best = min(best, time.perf_counter() - t0)
    return best


def rate(env, B, T, batched, reps=3):
    m = env.action_size
    acts = jax.random.uniform(jax.random.PRNGKey(3), (8, B, m), jnp.float32, -1.0, 1.0)
    if batched:
        s0 = jax.jit(env.reset)(jax.random.PRNGKey(0))
        step = env.step
    else:
        s0 = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), B))
        step = jax.vmap(env.step)

    @jax.jit
    def run(s):
        def body(s, i):
            s = step(s, acts[i % 8])
            return s, None
        s, _ = jax.lax.scan(body, s, jnp.arange(T))
        return s.obs, s.reward

    return B * T / _timeit(run, s0, reps)


def rollout_rate(env, B, T, reps=2):
    import mujoco
    from mujoco import rollout
    m = env.mj_model
    datas = [mujoco.MjData(m) for _ in range(os.cpu_count() or 1)]
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    s0 = np.zeros(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, s0, spec)
    init = np.tile(s0, (B, 1))
    init[:, 1 + 1] = np.pi  # qpos[1] = theta: hanging
    n = T * env.substeps  # physics steps
    ctrl = np.random.default_rng(0).uniform(-20, 20, (B, T, 1)).repeat(env.substeps, axis=1)
    rollout.rollout(m, datas, init, ctrl, nstep=n)
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        rollout.rollout(m, datas, init, ctrl, nstep=n)
        best = min(best, time.perf_counter() - t0)
    return B * T / best


def machine():
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        load = os.getloadavg()
    except OSError:
        load = None
    return {"cpu": cpu, "cores": os.cpu_count(), "jax": jax.__version__, "device": str(jax.devices()[0]), "device_kind": jax.devices()[0].device_kind,
            "platform": platform.platform(), "loadavg_at_start": load}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="smoke run: tiny sizes and steps")
    p.add_argument("--sizes", default="1024,16384,65536")
    p.add_argument("--mjx-sizes", default="64,256")
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--mjx-steps", type=int, default=20)
    p.add_argument("--backends", default="analytic,mjx")
    p.add_argument("--envs", default=",".join(envs.NAMES))
    p.add_argument("--out", default=os.path.join(HERE, "results", "env_throughput.json"))
    a = p.parse_args(argv)
    sizes = [int(s) for s in a.sizes.split(",")]
    mjx_sizes = [int(s) for s in a.mjx_sizes.split(",")]
    T, Tm = a.steps, a.mjx_steps
    if a.quick:
        sizes, mjx_sizes, T, Tm = [256], [4], 20, 2
    rows = []
    out = a.out if not a.quick else a.out.replace(".json", "_quick.json")
    os.makedirs(os.path.dirname(out) or ".", exist_ok=True)
    result = {"machine": machine(), "quick": a.quick,
              "actions": "pre-generated bank of 8 random [B, m] batches, cycled by step index",
              "tube": "stt_rl.tubes.Tube, Bernstein (turtlebot ball deg 6, cartpole rect deg 6, "
                      "spacecraft rect deg 5), tube_evaluate='table'",
              "full_stack": "envs.make(name, backend, num_envs=B, tube=tube): tube reward, time "
                            "feature, episode length, NaN guard, auto-reset",
              "rows": rows}

    def write():  # after every row: a run stopped by a time limit keeps what it measured
        with open(out, "w") as f:
            json.dump(result, f, indent=2)

    print(f"{'env':11s} {'backend':8s} {'B':>6s} {'T':>5s} {'full Msteps/s':>14s} {'bare Msteps/s':>14s} "
          f"{'overhead':>8s}  {'C rollout Msteps/s':>18s}")
    for backend in a.backends.split(","):
        for name in a.envs.split(","):
            if backend == "mjx" and a.quick and name != "cartpole":
                continue
            cfg = envs.config(name)
            tube = real_tube(name, cfg.horizon)
            for B in (sizes if backend == "analytic" else mjx_sizes):
                steps = T if backend == "analytic" else Tm
                full = envs.make(name, backend, num_envs=B, tube=tube)
                bare = envs.dynamics(name, backend)
                r_full = rate(full, B, steps, True)
                r_bare = rate(bare, B, steps, False)
                row = {"env": name, "backend": backend, "num_envs": B, "steps": steps,
                       "full_steps_per_s": r_full, "bare_steps_per_s": r_bare,
                       "overhead": r_bare / r_full}
                if backend == "mjx" and name == "cartpole":
                    row["c_rollout_steps_per_s"] = rollout_rate(bare, B, steps)
                rows.append(row)
                write()
                c = row.get("c_rollout_steps_per_s")
                print(f"{name:11s} {backend:8s} {B:6d} {steps:5d} {r_full / 1e6:14.3f} {r_bare / 1e6:14.3f} "
                      f"{row['overhead']:8.2f}  {'' if c is None else f'{c / 1e6:18.3f}'}", flush=True)
    write()
    print("wrote", out)
    return result


if __name__ == "__main__":
    main()
