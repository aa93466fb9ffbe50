"""SAC training throughput: stt-rl's trainer against brax's SAC trainer, at identical settings.

    python benchmarks/sac_throughput.py [--quick] [--skip-brax] [--brax-venv PATH] [--out FILE]

Settings (the issue's): 128 parallel envs, batch 256, 16 gradient updates per vectorised env step,
(256, 256) MLPs for actor and critics, float32. stt-rl runs on the turtlebot env
(``envs.make("turtlebot")``, analytic) and on the same analytic unicycle that brax gets
(``stt_rl.sac.toy.Unicycle``); brax runs ``brax.training.agents.sac.train`` on that unicycle.
brax's SAC trainer needs jax <= 0.9 (it calls ``jax.device_put_replicated``), so it runs in its own
virtual environment, created on first use (``pip install 'jax==0.9.2' 'jaxlib==0.9.2'
'brax==0.14.2'``) under ~/.cache/stt_rl/venv-brax unless --brax-venv says otherwise.

Reported: env steps/s (transitions per second) and gradient updates/s, compile time excluded
(stt-rl: timed over whole jitted chunks after a warm-up chunk; brax: its own ``training/sps``,
which excludes its evaluation). Writes benchmarks/results/sac_throughput[_quick].json.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import textwrap
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
SETTINGS = dict(num_envs=128, batch_size=256, updates_per_step=16, hidden_sizes=(256, 256))
DEFAULT_VENV = os.path.join(os.path.expanduser("~"), ".cache", "stt_rl", "venv-brax")

BRAX_SCRIPT = textwrap.dedent('''
    import functools, json, sys, time
    import jax, jax.numpy as jnp
    from brax.envs.base import Env, State
    from brax.training.agents.sac import networks as sac_networks
    from brax.training.agents.sac import train as sac

    class Unicycle(Env):
        """The analytic unicycle of stt_rl.sac.toy.Unicycle: exact flow, inputs in [-15, 15]^2."""
        dt, u_max = 0.1, 15.0
        def reset(self, rng):
            lo = jnp.array([1.0, 1.0, -0.785]); hi = jnp.array([3.0, 3.0, 0.785])
            s = jax.random.uniform(rng, (3,), minval=lo, maxval=hi)
            obs = jnp.concatenate([s, jnp.zeros((1,))])
            return State(None, obs, jnp.zeros(()), jnp.zeros(()), {}, {"k": jnp.zeros(())})
        def step(self, state, action):
            u = self.u_max * jnp.clip(action, -1.0, 1.0)
            v, w = u[0], u[1]
            x, y, th = state.obs[0], state.obs[1], state.obs[2]
            th1 = th + w * self.dt
            small = jnp.abs(w) < 1e-6
            ws = jnp.where(small, 1.0, w)
            dx = jnp.where(small, v * jnp.cos(th) * self.dt, v / ws * (jnp.sin(th1) - jnp.sin(th)))
            dy = jnp.where(small, v * jnp.sin(th) * self.dt, -v / ws * (jnp.cos(th1) - jnp.cos(th)))
            k = state.info["k"] + 1
            t = k * self.dt
            goal = jnp.stack([15.0 + 10.0 * jnp.cos(0.2 * t), 10.0 + 8.0 * jnp.sin(0.2 * t)])
            s = jnp.stack([x + dx, y + dy, th1])
            reward = -jnp.linalg.norm(s[:2] - goal) / 10.0
            obs = jnp.concatenate([s, (k / 350.0)[None]])
            return state.replace(obs=obs, reward=reward, info={**state.info, "k": k})
        @property
        def observation_size(self): return 4
        @property
        def action_size(self): return 2
        @property
        def backend(self): return "analytic"

    cfg = json.loads(sys.argv[1])
    sps = []
    def progress(step, metrics):
        if "training/sps" in metrics:
            sps.append(float(metrics["training/sps"]))
    t0 = time.time()
    sac.train(
        environment=Unicycle(), num_timesteps=cfg["num_timesteps"], episode_length=350,
        num_envs=cfg["num_envs"], batch_size=cfg["batch_size"],
        grad_updates_per_step=cfg["updates_per_step"], min_replay_size=cfg["min_replay_size"],
        max_replay_size=cfg["max_replay_size"], num_evals=cfg["num_evals"], num_eval_envs=16,
        learning_rate=3e-4, discounting=0.99, seed=0, normalize_observations=False,
        network_factory=functools.partial(sac_networks.make_sac_networks,
                                          hidden_layer_sizes=tuple(cfg["hidden_sizes"])),
        progress_fn=progress)
    print("BRAX_RESULT " + json.dumps({"sps": sps, "wall_s": time.time() - t0, "jax": jax.__version__}))
''')


def ensure_brax_venv(path: str) -> str:
    py = os.path.join(path, "bin", "python")
    if os.path.exists(py) and subprocess.run([py, "-c", "import brax.training.agents.sac"],
                                             capture_output=True).returncode == 0:
        return py
    print(f"creating {path} with jax 0.9.2 + brax 0.14.2 (once)...", file=sys.stderr)
    subprocess.run([sys.executable, "-m", "venv", path], check=True)
    subprocess.run([py, "-m", "pip", "install", "-q", "jax==0.9.2", "jaxlib==0.9.2", "brax==0.14.2"], check=True)
    return py


def run_brax(venv: str, quick: bool) -> dict:
    py = ensure_brax_venv(venv)
    per_step = SETTINGS["num_envs"]
    chunks = 4 if quick else 9
    steps_per_eval = per_step * (20 if quick else 100)
    cfg = dict(SETTINGS, num_timesteps=steps_per_eval * chunks, min_replay_size=1024,
               max_replay_size=1_000_000, num_evals=chunks + 1)
    with tempfile.NamedTemporaryFile("w", suffix=".py", delete=False) as f:
        f.write(BRAX_SCRIPT)
        script = f.name
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    r = subprocess.run([py, script, json.dumps(cfg)], capture_output=True, text=True, env=env)
    os.unlink(script)
    line = [l for l in r.stdout.splitlines() if l.startswith("BRAX_RESULT ")]
    if r.returncode != 0 or not line:
        raise RuntimeError("brax SAC failed:\n" + r.stderr[-4000:])
    res = json.loads(line[-1][len("BRAX_RESULT "):])
    sps = res["sps"][1:] or res["sps"]  # the first report includes compilation
    med, best = float(np.median(sps)), float(np.max(sps))
    per = SETTINGS["updates_per_step"] / SETTINGS["num_envs"]
    return {
        "trainer": "brax.training.agents.sac", "env": "analytic unicycle (script)", "jax": res["jax"],
        "env_steps_per_s": med, "env_steps_per_s_best": best,
        "updates_per_s": med * per, "updates_per_s_best": best * per,
        "sps_reports": res["sps"], "wall_s": res["wall_s"],
    }


def run_ours(env_name: str, quick: bool) -> dict:
    import jax

    from stt_rl.config import SACConfig
    from stt_rl.sac import make_train

    if env_name == "turtlebot":
        import envs

        env = envs.make("turtlebot", auto_reset=False)
    else:
        from stt_rl.sac.toy import Unicycle

        env = Unicycle()
    cfg = SACConfig(**SETTINGS, learning_starts=SETTINGS["batch_size"], buffer_size=1_000_000)
    K = 20 if quick else 50
    reps = 3 if quick else 8
    tr = make_train(cfg, env, chunk_iterations=K)
    state = tr.init(jax.random.PRNGKey(0))
    t0 = time.perf_counter()
    state, m = tr.train_chunk(state)
    jax.block_until_ready(m)
    first = time.perf_counter() - t0
    rates = []
    for _ in range(reps):
        t0 = time.perf_counter()
        state, m = tr.train_chunk(state)
        jax.block_until_ready(m)
        rates.append(K * cfg.num_envs / (time.perf_counter() - t0))
    med, best = float(np.median(rates)), float(np.max(rates))
    return {
        "trainer": "stt_rl.sac", "env": f"{env_name} (analytic)", "jax": jax.__version__,
        "env_steps_per_s": med, "env_steps_per_s_best": best,
        "updates_per_s": med / cfg.num_envs * cfg.updates_per_step,
        "updates_per_s_best": best / cfg.num_envs * cfg.updates_per_step,
        "chunk_rates": rates, "first_chunk_s_incl_compile": first, "chunk_iterations": K,
        "devices": len(tr.mesh.devices.ravel()), "device_kind": jax.devices()[0].device_kind,
    }


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="short runs (smoke test)")
    p.add_argument("--skip-brax", action="store_true", help="do not run brax's SAC trainer")
    p.add_argument("--brax-venv", default=DEFAULT_VENV, help="virtual environment for brax + jax<=0.9")
    p.add_argument("--out", default=None, help="results JSON")
    p.add_argument("--envs", default="turtlebot,unicycle", help="stt-rl envs to time (comma list)")
    a = p.parse_args(argv)
    results = {"settings": {**SETTINGS, "hidden_sizes": list(SETTINGS["hidden_sizes"])},
               "machine": {"platform": platform.platform(), "cpus": os.cpu_count()},
               "quick": a.quick, "runs": []}
    for name in [e for e in a.envs.split(",") if e]:
        try:
            results["runs"].append(run_ours(name, a.quick))
        except Exception as e:  # e.g. envs not installed
            print(f"stt-rl on {name} failed: {type(e).__name__}: {e}", file=sys.stderr)
    if not a.skip_brax:
        try:
            results["runs"].append(run_brax(a.brax_venv, a.quick))
        except Exception as e:
            print(f"brax run failed: {e}", file=sys.stderr)
    brax = [r for r in results["runs"] if r["trainer"].startswith("brax")]
    print("median (best) over timed chunks / brax's eval periods; compile excluded")
    print(f"{'trainer':<28}{'env':<30}{'env steps/s':>20}{'updates/s':>16}")
    for r in results["runs"]:
        print(f"{r['trainer']:<28}{r['env']:<30}{r['env_steps_per_s']:>11,.0f} ({r['env_steps_per_s_best']:>6,.0f})"
              f"{r['updates_per_s']:>8,.0f} ({r['updates_per_s_best']:>5,.0f})")
    if brax:
        for r in results["runs"]:
            if r is not brax[0]:
                r["speedup_vs_brax"] = r["env_steps_per_s"] / brax[0]["env_steps_per_s"]
                r["speedup_vs_brax_best"] = r["env_steps_per_s_best"] / brax[0]["env_steps_per_s_best"]
                print(f"  {r['env']}: {r['speedup_vs_brax']:.2f}x brax's env steps/s (best: "
                      f"{r['speedup_vs_brax_best']:.2f}x)")
    out = a.out or os.path.join(HERE, "results", "sac_throughput_quick.json" if a.quick else "sac_throughput.json")
    os.makedirs(os.path.dirname(out), exist_ok=True)
    with open(out, "w") as f:
        json.dump(results, f, indent=1)
    return results


if __name__ == "__main__":
    main()
