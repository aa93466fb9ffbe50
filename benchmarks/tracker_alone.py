"""The planned reference's own tracker, without a policy: how often does it satisfy the spec?

    python benchmarks/tracker_alone.py --configs benchmarks/spec_suite/specs/cartpole_upright_either_side.toml
    python benchmarks/tracker_alone.py --suite --out benchmarks/results/tracker_alone_cpu.json
    python benchmarks/tracker_alone.py --suite --heldout --minimal --plan blend=0 --jobs 8 --out OUT.json

For each config (a minimal training config: the tube is planned as a training run plans it), the
evaluation env with ``aids.reference_feedback`` on is rolled out with a zero action (u = the TVLQR
u*(t) - K(t)(x - x*(t)) along the reference, saturated onto the input set) from ``--episodes``
initial states of the spec's initial set, and the STL monitor judges each rollout. Also the share
of rollouts that stay in the tube throughout. This is where a policy trained with
``aids.reference_feedback`` starts from (README, "Dynamics-aware tubes").

``--plan KEY=VALUE`` overrides a field of the planner's ``PlanSettings`` (``blend=0``: the warm
start before the blend; ``replan=0``: no re-plan from the worst start), to compare the planner
with and without a stage on many specs. ``--jobs N`` runs N configs at a time, each in its own
process (a GPU host's many cores; the planner runs on the CPU). ``--override section.key=value``
passes a config override to every config (``tube.widen=true``).
"""
from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import sys
import tempfile
import time

import jax
import jax.numpy as jnp
import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from stt_rl import plan as plan_mod  # noqa: E402
from stt_rl import stl  # noqa: E402
from stt_rl import task as task_mod  # noqa: E402
from stt_rl.evaluator import rollout, tube_inside  # noqa: E402


def _plan_overrides(items) -> dict:
    """{field: value} of the ``--plan KEY=VALUE`` options, typed as the PlanSettings field."""
    fields = {f.name: f for f in dataclasses.fields(plan_mod.PlanSettings)}
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or key not in fields:
            raise SystemExit(f"--plan {item!r}: expected KEY=VALUE with KEY one of {sorted(fields)}")
        default = getattr(plan_mod.PlanSettings(), key)
        out[key] = type(default)(float(value)) if isinstance(default, (int, float)) else value
    return out


@contextlib.contextmanager
def planner_overrides(plan: dict):
    """Inside: every tube planned with the PlanSettings fields `plan` overridden (``plan.PlanSettings``
    replaced, what task._planned_tube constructs; restored after)."""
    made = plan_mod.PlanSettings
    if plan:
        plan_mod.PlanSettings = lambda **kw: made(**{**kw, **plan})
    try:
        yield
    finally:
        plan_mod.PlanSettings = made


def tracker_alone(config: str, episodes: int = 1000, seed: int = 0, plan: dict | None = None,
                  overrides: tuple = ()) -> dict:
    """Satisfaction and tube-keeping of the zero action under the reference's tracker for `config`;
    ``plan``: PlanSettings fields to override for its tube; ``overrides``: the config's
    ``section.key=value`` overrides (``tube.widen=true``)."""
    if plan:
        with planner_overrides(plan):
            return tracker_alone(config, episodes, seed, None, overrides)
    try:
        return _tracker_alone(config, episodes, seed, overrides)
    except (plan_mod.PlanInfeasibleError, task_mod.TubeInfeasibleError, task_mod.TubeTimeoutError) as e:
        # the planner's or the MILP's verdict on the spec: a row, not the batch's end (a bad config
        # or override still stops it)
        lines = str(e).splitlines()
        return {"config": config, "tracker": None, "why": f"{type(e).__name__}: {lines[0] if lines else e}",
                "error": str(e)}


def _tracker_alone(config: str, episodes: int, seed: int, overrides: tuple) -> dict:
    with tempfile.TemporaryDirectory() as d:
        cfg = task_mod.load_config(config, [f"run.out_dir={d}/run", *overrides])
        t0 = time.perf_counter()
        spec = task_mod.spec_of(cfg)
        env_cfg = task_mod.env_config(cfg, spec)
        tube = task_mod._run_tube(cfg, spec, env_cfg, None)
        t_tube = time.perf_counter() - t0
        cfg = task_mod.resolve(cfg, spec, tube, env_cfg)
        if not cfg.aids.reference_feedback:
            return {"config": config, "tube_time_s": t_tube, "tracker": None,
                    "why": "the tube carries no planned reference with its gains"}
        plain = cfg.replace(aids=dataclasses.replace(cfg.aids, tube_features=False, reference_input=False,
                                                     tube_lookahead=()))
        env = task_mod.make_env(plain, spec, tube, training=False, env_cfg=env_cfg)
    T, m = int(env.num_steps), int(env.action_size)
    zero = lambda params, obs: jnp.zeros(obs.shape[:-1] + (m,), jnp.float32)  # noqa: E731
    out = jax.jit(lambda keys: rollout(env, zero, None, keys, T))(jax.random.split(jax.random.PRNGKey(seed), episodes))
    xs = np.asarray(out["states"])
    names = tuple(env.state_names)
    signal = xs[..., [names.index(v) for v in spec.variables]]
    rho = np.asarray(stl.robustness(spec.formula, signal, float(env.dt), variables=tuple(spec.variables),
                                    until=cfg.spec.until))
    inside = np.asarray(tube_inside(tube, jnp.asarray(xs), jnp.arange(T + 1) * np.float32(env.dt), names))
    tracking = tube.meta["reference"].get("tracker") or {}
    return {"config": config, "tube_time_s": t_tube, "episodes": episodes, "seed": seed,
            "judged_worst": tracking.get("chosen_worst"),
            "replanned_from": (tube.meta.get("plan") or {}).get("replanned_from", []),
            "certified_margin": float(tube.margin),
            "satisfaction": float(np.mean(rho > 0)), "robustness_min": float(rho.min()),
            "robustness_median": float(np.median(rho)), "in_tube_throughout": float(np.mean(inside.all(1))),
            "in_tube_share_of_time": float(inside.mean()),
            "reference_robustness": float(tube.meta["reference"]["robustness"])}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--configs", default="", help="comma-separated training configs")
    p.add_argument("--suite", action="store_true", help="every spec of benchmarks/spec_suite/specs")
    p.add_argument("--heldout", action="store_true", help="every feasible held-out spec (benchmarks/spec_suite/heldout)")
    p.add_argument("--minimal", action="store_true", help="experiments/minimal/*.toml and experiments/quickstart.toml")
    p.add_argument("--plan", action="append", default=[], metavar="KEY=VALUE",
                   help="a PlanSettings field for every tube (repeatable)")
    p.add_argument("--override", action="append", default=[], metavar="KEY=VALUE",
                   help="a config override section.key=value for every config (repeatable)")
    p.add_argument("--jobs", type=int, default=1, help="configs at a time, each in its own process")
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="results JSON")
    p.add_argument("--work", default=None, help="with --jobs: keep each config's own results JSON "
                   "(and its stderr) in this folder, as it finishes (default: a temporary one)")
    a = p.parse_args(argv)
    configs = [c for c in a.configs.split(",") if c]
    for flag, where in ((a.suite, ("benchmarks", "spec_suite", "specs")),
                        (a.heldout, ("benchmarks", "spec_suite", "heldout")), (a.minimal, ("experiments", "minimal"))):
        if flag:
            d = os.path.join(ROOT, *where)
            configs += sorted(os.path.join(d, f) for f in os.listdir(d) if f.endswith(".toml"))
    if a.minimal:
        configs.append(os.path.join(ROOT, "experiments", "quickstart.toml"))
    if not configs:
        p.error("give --configs, --suite, --heldout or --minimal")
    plan = _plan_overrides(a.plan)
    if a.jobs > 1 and len(configs) > 1:
        rows = _in_processes(configs, a)
    else:
        rows = [tracker_alone(c, a.episodes, a.seed, plan, tuple(a.override)) for c in configs]
    for c, r in zip(configs, rows):
        name = os.path.splitext(os.path.basename(c))[0]
        if r.get("tracker", 1) is None:
            print(f"{name}: {r['why']}", flush=True)
        else:
            print(f"{name}: tracker alone {100 * r['satisfaction']:.1f}% of {r['episodes']} "
                  f"(robustness min {r['robustness_min']:.3g}), in the tube throughout "
                  f"{100 * r['in_tube_throughout']:.1f}%; tube {r['tube_time_s']:.1f} s", flush=True)
    if a.out:
        doc = {"command": " ".join(["python", "benchmarks/tracker_alone.py", *(argv if argv is not None else sys.argv[1:])]),
               "plan": plan, "machine": {"devices": [str(d) for d in jax.devices()], "cpus": os.cpu_count()},
               "jax": jax.__version__, "rows": rows}
        with open(a.out, "w") as f:
            json.dump(doc, f, indent=1)
        print(f"wrote {a.out}")
    return 0


def _in_processes(configs, a) -> list:
    """The rows of ``configs``, ``a.jobs`` at a time, each config in a process of its own (this
    script with ``--configs`` that one and ``--out`` a file in ``a.work``, else a temporary
    folder), in the order given."""
    import subprocess
    with (contextlib.nullcontext(a.work) if a.work else tempfile.TemporaryDirectory()) as d:
        os.makedirs(d, exist_ok=True)
        outs = [os.path.join(d, f"{i:03d}_{os.path.splitext(os.path.basename(c))[0]}.json")
                for i, c in enumerate(configs)]
        pending = list(zip(configs, outs))
        running: list = []
        while pending or running:
            while pending and len(running) < a.jobs:
                c, o = pending.pop(0)
                cmd = [sys.executable, os.path.abspath(__file__), "--configs", c, "--out", o,
                       "--episodes", str(a.episodes), "--seed", str(a.seed), *(f"--plan={x}" for x in a.plan),
                       *(f"--override={x}" for x in a.override)]
                err = open(o + ".err", "w")
                running.append(subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err))
                err.close()
            time.sleep(0.2)
            running = [r for r in running if r.poll() is None]
        rows = []
        for c, o in zip(configs, outs):
            try:
                with open(o) as f:
                    rows.append(json.load(f)["rows"][0])
            except (OSError, ValueError, KeyError, IndexError):
                with open(o + ".err") as f:
                    tail = [line for line in f.read().splitlines() if line.strip()][-1:]
                rows.append({"config": c, "tracker": None, "why": f"its process failed: {tail[0] if tail else 'no output'}"})
        return rows


if __name__ == "__main__":
    sys.exit(main())
