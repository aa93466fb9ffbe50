"""Results table, paper-like figures and the disturbance-robustness curve from run directories.

    # the results table (markdown + JSON): one row per run variant, seeds aggregated
    python experiments/report.py table runs/turtlebot_s* runs/spacecraft_s* \
        --analytic experiments/results/spacecraft_analytic.json --out experiments/results/results

    # the case-study figures (turtlebot x-y + x-y-t; spacecraft omega(t) and ||u(t)|| vs analytic)
    python experiments/report.py figures --turtlebot runs/turtlebot_s0 --spacecraft runs/spacecraft_s0

    # satisfaction rate against the disturbance bound, one curve per run (case study)
    python experiments/report.py robustness runs/turtlebot_s0 runs/spacecraft_s0

A run directory is what ``python -m stt_rl.train`` writes: config.toml, metrics.csv, eval.json,
eval.npz, tube.json, checkpoints/. The time to satisfaction of a run is the wall_time_s of the
first metrics.csv row whose eval_satisfaction is 1 (the train CLI's clock: from the command's
start, JIT and tube loading included), meaningful for runs with run.stop_at_satisfaction=true.
The figures reuse stt_rl.tubes.plot.plot_tube (regions, tube, 3-D view) and draw the evaluation
rollouts of eval.npz over it; the disturbance curve rebuilds the run's environment with
env.overrides.disturbance = b (stt_rl.task.build_task, on the run's own tube) and evaluates the
best checkpoint with stt_rl.task.build_evaluator, so the STL monitor judges every rollout.
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:  # python experiments/report.py
    sys.path.insert(0, ROOT)

from envs.base import state_indices  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
FIG_DIR = os.path.join(HERE, "figures")
RES_DIR = os.path.join(HERE, "results")

# Default disturbance bounds (per step, added to the post-step state; units of the state).
DEFAULT_BOUNDS = {
    "turtlebot": [0.0, 0.02, 0.05, 0.1, 0.2, 0.4],                # m (and rad for theta) per step
    "spacecraft": [0.0, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05],    # rad/s per step
    "cartpole": [0.0, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05],
}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# --------------------------------------------------------------------------- run directories


def _read_metrics(run_dir):
    path = os.path.join(run_dir, "metrics.csv")
    if not os.path.exists(path):
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _f(v):
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def time_to_satisfaction(run_dir):
    """(wall_time_s, env_steps) of the first evaluation at 100% satisfaction, or (None, None)."""
    for r in _read_metrics(run_dir):
        if _f(r.get("eval_satisfaction")) >= 1.0:
            return _f(r["wall_time_s"]), int(_f(r["env_steps"]))
    return None, None


def variant_of(cfg) -> str:
    """A short label of what sets a run apart from the main config of its case."""
    parts = []
    if cfg.reward.kind != "tube":
        parts.append(f"{cfg.reward.kind} reward")
    if not cfg.sac.time_aware:
        parts.append("time-unaware SAC")
    if cfg.env.backend != "analytic":
        parts.append(f"{cfg.env.backend} backend")
    if cfg.env.overrides.get("disturbance") is not None:
        parts.append(f"disturbance {cfg.env.overrides['disturbance']}")
    return ", ".join(parts) or "time-aware SAC, tube reward"


def run_row(run_dir) -> dict:
    from stt_rl import config as config_mod

    cfg = config_mod.load(os.path.join(run_dir, "config.toml"))
    ev_path = os.path.join(run_dir, "eval.json")
    ev = json.load(open(ev_path)) if os.path.exists(ev_path) else {}
    rows = _read_metrics(run_dir)
    t_sat, steps_sat = time_to_satisfaction(run_dir)
    last = rows[-1] if rows else {}
    evals = [r for r in rows if not math.isnan(_f(r.get("eval_satisfaction")))]
    if not ev and evals:  # a run cut before its final evaluation: its last in-training evaluation
        e = evals[-1]
        ev = dict(satisfaction=_f(e["eval_satisfaction"]), robustness_mean=_f(e["eval_robustness_mean"]),
                  robustness_min=_f(e["eval_robustness_min"]), input_ratio_max=_f(e["eval_input_ratio_max"]),
                  tube_fraction_mean=_f(e["eval_tube_fraction"]), checkpoint_env_steps=int(_f(e["env_steps"])),
                  source="last in-training evaluation (no eval.json: the run was cut)")
    return dict(
        run_dir=os.path.relpath(run_dir), case=cfg.env.name, variant=variant_of(cfg), seed=cfg.run.seed,
        backend=cfg.env.backend, reward=cfg.reward.kind, time_aware=cfg.sac.time_aware,
        stop_at_satisfaction=cfg.run.stop_at_satisfaction,
        time_to_satisfaction_s=t_sat, env_steps_to_satisfaction=steps_sat,
        env_steps=int(_f(last.get("env_steps"))) if last else None,
        wall_time_s=_f(last.get("wall_time_s")) if last else None,
        best_eval_satisfaction=max([_f(r.get("eval_satisfaction")) for r in rows
                                    if not math.isnan(_f(r.get("eval_satisfaction")))] or [math.nan]),
        satisfaction=ev.get("satisfaction"), robustness_mean=ev.get("robustness_mean"),
        robustness_min=ev.get("robustness_min"), input_ratio_max=ev.get("input_ratio_max"),
        input_limit_kept=ev.get("input_limit_kept"), tube_fraction_mean=ev.get("tube_fraction_mean"),
        episodes=ev.get("episodes"), checkpoint_env_steps=ev.get("checkpoint_env_steps"),
        budget_env_steps=cfg.run.total_steps, eval_source=ev.get("source", "eval.json (best checkpoint)"),
    )


def _analytic_tube_name(a: dict) -> str:
    if a.get("tube"):
        return os.path.basename(a["tube"])
    problem = a.get("problem", "?")
    try:  # an experiment config: its tube.path
        from stt_rl import config as config_mod

        return os.path.basename(config_mod.load(problem).tube.path) or "synthesized from the spec"
    except Exception:
        return "of " + os.path.basename(problem)


def analytic_row(path) -> dict:
    """A row from a ``python -m stt_rl.baselines.analytic_stt ... --out JSON`` report."""
    a = json.load(open(path))
    return dict(
        run_dir=os.path.relpath(path), case=a["env"],
        variant=f"analytic STT controller (k={a['k']:g}, {'saturated' if a.get('saturate') else 'unsaturated'}, "
        f"hold {a.get('control_dt', math.nan):g} s), tube {_analytic_tube_name(a)}",
        seed=a.get("seed"), time_to_satisfaction_s=None, env_steps_to_satisfaction=None,
        wall_time_s=a.get("rollout_wall_s"), satisfaction=a["satisfaction"],
        robustness_mean=a["robustness_mean"], robustness_min=a["robustness_min"],
        input_ratio_max=a["input_ratio_max"], input_limit_kept=a["input_limit_kept"],
        tube_fraction_mean=a.get("tube_fraction_mean"), episodes=a["episodes"], u_peak_max=a["u_peak_max"],
        u_peak_late_max=a.get("u_peak_late_max"), input_ratio_late_max=a.get("u_peak_late_max", math.nan) / a["u_limit"],
        u_limit=a["u_limit"], no_training=True,
    )


def _stat(vals):
    vals = [v for v in vals if v is not None and not (isinstance(v, float) and math.isnan(v))]
    if not vals:
        return None
    return dict(median=float(np.median(vals)), min=float(np.min(vals)), max=float(np.max(vals)), n=len(vals))


def aggregate(rows):
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["case"], r["variant"]), []).append(r)
    out = []
    for (case, variant), rs in groups.items():
        sats = [r["satisfaction"] for r in rs if r.get("satisfaction") is not None]
        out.append(dict(
            case=case, variant=variant, seeds=[r.get("seed") for r in rs], runs=[r["run_dir"] for r in rs],
            n=len(rs), reached=sum(r.get("time_to_satisfaction_s") is not None for r in rs),
            time_to_satisfaction_s=_stat([r.get("time_to_satisfaction_s") for r in rs]),
            satisfaction=_stat(sats), robustness_mean=_stat([r.get("robustness_mean") for r in rs]),
            input_ratio_max=_stat([r.get("input_ratio_max") for r in rs]),
            input_ratio_late_max=_stat([r.get("input_ratio_late_max") for r in rs]),
            wall_time_s=_stat([r.get("wall_time_s") for r in rs]),
            no_training=any(r.get("no_training") for r in rs),
            env_steps=min([r["env_steps"] for r in rs if r.get("env_steps")] or [0]),
            budget_env_steps=max([r["budget_env_steps"] for r in rs if r.get("budget_env_steps")] or [0]),
        ))
    return out


def _fmt_stat(s, fmt="{:.0f}", scale=1.0, spread=True):
    if s is None:
        return "-"
    med = fmt.format(s["median"] * scale)
    if spread and s["n"] > 1:
        return f"{med} ({fmt.format(s['min'] * scale)}-{fmt.format(s['max'] * scale)})"
    return med


def markdown(groups, machine: str = "") -> str:
    lines = []
    if machine:
        lines += [machine, ""]
    lines += ["| case | method | seeds | time to 100% (s), median (min-max) | final satisfaction % | "
              "mean robustness | peak input / limit |", "|---|---|---|---|---|---|---|"]
    for g in groups:
        if g["no_training"]:
            t = "no training"
        elif g["reached"] == 0:
            t = f"not reached in {_fmt_stat(g['wall_time_s'], spread=False)} s"
            if g.get("env_steps") and g.get("budget_env_steps") and g["env_steps"] < g["budget_env_steps"]:
                t += f" (cut at {g['env_steps']:,} of {g['budget_env_steps']:,} steps)"
        else:
            t = _fmt_stat(g["time_to_satisfaction_s"])
            if g["reached"] < g["n"]:
                t += f" ({g['reached']}/{g['n']} seeds reached)"
        lines.append(f"| {g['case']} | {g['variant']} | {g['n']} | {t} | "
                     f"{_fmt_stat(g['satisfaction'], '{:.1f}', 100)} | "
                     f"{_fmt_stat(g['robustness_mean'], '{:.3g}')} | {_fmt_stat(g['input_ratio_max'], '{:.3g}')}"
                     + (f" ({_fmt_stat(g['input_ratio_late_max'], '{:.3g}')} after t = 1 s)"
                        if g.get("input_ratio_late_max") else "") + " |")
    return "\n".join(lines) + "\n"


def cmd_table(a):
    rows = [run_row(d) for d in a.runs if os.path.exists(os.path.join(d, "config.toml"))]
    rows += [analytic_row(p) for p in (a.analytic or [])]
    groups = aggregate(rows)
    md = markdown(groups, a.machine or "")
    out = a.out
    os.makedirs(os.path.dirname(os.path.abspath(out)) or ".", exist_ok=True)
    with open(out + ".json", "w") as f:
        json.dump(dict(machine=a.machine, groups=groups, runs=rows), f, indent=1)
    with open(out + ".md", "w") as f:
        f.write(md)
    print(md)
    print(f"wrote {out}.md, {out}.json", file=sys.stderr)


# --------------------------------------------------------------------------- figures


def _load_npz(run_dir):
    return dict(np.load(os.path.join(run_dir, "eval.npz")))


def _task(run_dir, overrides=()):
    """(config, Task) of a run directory, rebuilt on its own tube."""
    from stt_rl import task as task_mod

    cfg = task_mod.load_config(os.path.join(run_dir, "config.toml"), list(overrides))
    task = task_mod.build_task(cfg, run_dir=run_dir)
    return task.config, task


def turtlebot_figure(run_dir, out_dir=FIG_DIR, max_rollouts=40):
    """x-y trajectories with the circular tube and the regions, x(t), y(t) and the x-y-t 3-D view."""
    from stt_rl.tubes.plot import plot_tube

    plt = _plt()
    cfg, task = _task(run_dir)
    d = _load_npz(run_dir)
    X, t, sat = d["states"][:max_rollouts], d["times"], d["satisfied"][:max_rollouts]
    names = tuple(task.env.state_names)
    ix, iy = state_indices(("x", "y"), names)
    fig = plot_tube(task.tube, task.spec, title=f"turtlebot, phi1: {len(X)} of {len(d['states'])} evaluation "
                    f"rollouts ({100 * d['satisfied'].mean():.1f}% satisfy phi1), RL policy in the tube")
    ax_x, ax_y, ax2, ax3 = fig.axes[:4]
    for k in range(len(X)):
        col = "k" if sat[k] else "tab:red"
        ax_x.plot(t, X[k, :, ix], color=col, lw=0.5, alpha=0.6)
        ax_y.plot(t, X[k, :, iy], color=col, lw=0.5, alpha=0.6)
        ax2.plot(X[k, :, ix], X[k, :, iy], color=col, lw=0.5, alpha=0.6)
        ax3.plot(X[k, :, ix], X[k, :, iy], t, color=col, lw=0.5, alpha=0.7)
    os.makedirs(out_dir, exist_ok=True)
    p = os.path.join(out_dir, "turtlebot_trajectories.png")
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return [p]


def analytic_rollouts(run_dir, episodes=30, seed=0):
    """The analytic STT controller on the run's tube and env (unsaturated), with trajectories."""
    from stt_rl.baselines import analytic_stt

    cfg, task = _task(run_dir)
    rep = analytic_stt.evaluate(task.spec, task.tube, cfg.env.name, episodes=episodes, seed=seed,
                                dt=cfg.env.dt, until=cfg.spec.until, keep_trajectories=True)
    return rep


def spacecraft_figure(run_dir, out_dir=FIG_DIR, max_rollouts=40, analytic=True):
    """omega(t) inside the tube (RL rollouts) and ||u(t)|| for RL vs the analytic STT controller."""
    from stt_rl.tubes.plot import plot_tube

    plt = _plt()
    cfg, task = _task(run_dir)
    d = _load_npz(run_dir)
    X, t, sat, U = d["states"][:max_rollouts], d["times"], d["satisfied"][:max_rollouts], d["inputs"][:max_rollouts]
    names = tuple(task.env.state_names)
    fig = plot_tube(task.tube, task.spec, title=f"spacecraft, phi3: {len(X)} of {len(d['states'])} evaluation "
                    f"rollouts ({100 * d['satisfied'].mean():.1f}% satisfy phi3), RL policy in the tube")
    axes = fig.axes
    cols = state_indices(task.tube.variables, names)
    for i, j in enumerate(cols):
        for k in range(len(X)):
            axes[i].plot(t, X[k, :, j], color="k" if sat[k] else "tab:red", lw=0.5, alpha=0.6)
    i0, i1, i2 = cols[:3]
    for k in range(len(X)):
        axes[3].plot(X[k, :, i0], X[k, :, i1], color="k", lw=0.5, alpha=0.6)
        axes[4].plot(X[k, :, i0], X[k, :, i1], X[k, :, i2], color="k", lw=0.5, alpha=0.7)
    os.makedirs(out_dir, exist_ok=True)
    p1 = os.path.join(out_dir, "spacecraft_omega.png")
    fig.savefig(p1, dpi=110)
    plt.close(fig)

    limit = float(task.env.input_limit.radius)
    fig, ax = plt.subplots(figsize=(9, 3.8))
    un = np.linalg.norm(U, axis=-1)
    for k in range(len(un)):
        ax.plot(t[1:], un[k], color="tab:blue", lw=0.6, alpha=0.5, label="RL (time-aware SAC)" if k == 0 else None)
    title = f"RL peak {np.linalg.norm(d['inputs'], axis=-1).max():.0f} N m over {len(d['inputs'])} rollouts"
    if analytic:
        rep = analytic_rollouts(run_dir, episodes=max_rollouts)
        arr = rep["_arrays"]
        ua = np.linalg.norm(arr["inputs"], axis=-1)
        ta = arr["times"][:-1]
        for k in range(len(ua)):
            ax.plot(ta, ua[k], color="tab:orange", lw=0.6, alpha=0.5,
                    label="analytic STT controller (k=100)" if k == 0 else None)
        title += (f"\nanalytic STT: peak {rep['u_peak_max']:.4g} N m ({rep['u_peak_late_max']:.4g} after t = 1 s), "
                  f"max over its {rep['control_dt']:g} s holds (curves: the input at the 0.1 s samples); "
                  f"satisfaction {100 * rep['satisfaction']:.0f}%")
        ax.set_yscale("log")
    ax.axhline(limit, color="k", ls="--", lw=1.2, label=f"limit {limit:g} N m")
    ax.set(xlabel="t (s)", ylabel="||u(t)||_2 (N m)", title=title)
    ax.title.set_fontsize(8)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    p2 = os.path.join(out_dir, "spacecraft_input_norm.png")
    fig.savefig(p2, dpi=110)
    plt.close(fig)
    return [p1, p2]


def cmd_figures(a):
    paths = []
    if a.turtlebot:
        paths += turtlebot_figure(a.turtlebot, a.out)
    if a.spacecraft:
        paths += spacecraft_figure(a.spacecraft, a.out, analytic=not a.no_analytic)
    for p in paths:
        print(p)


# --------------------------------------------------------------------------- disturbance robustness


def disturbance_curve(run_dir, bounds=None, episodes=1000, seed=0, checkpoint="best"):
    """Satisfaction (STL monitor) of the run's best policy under w ~ U[-b, b] for each bound b."""
    import jax

    from stt_rl import checkpoint as ckpt
    from stt_rl import task as task_mod
    from stt_rl.evaluator import summarize

    cfg = task_mod.load_config(os.path.join(run_dir, "config.toml"))
    bounds = list(bounds if bounds is not None else DEFAULT_BOUNDS.get(cfg.env.name, [0.0, 0.01, 0.1]))
    task = task_mod.build_task(cfg, run_dir=run_dir)
    cfg = task.config  # every default chosen (task.resolve)
    trainer = task_mod.build_trainer(cfg, task.train_env)
    mgr = ckpt.Checkpointer(os.path.join(run_dir, "checkpoints"), cfg.run.keep_checkpoints)
    state, step = mgr.restore(trainer, which=checkpoint)
    mgr.close()
    params = trainer.seed_params(state, 0)
    out = []
    for b in bounds:
        env_cfg = dataclasses.replace(cfg.env, overrides={**cfg.env.overrides,
                                                          "disturbance": None if b == 0 else float(b)})
        cfg_b = cfg.replace(env=env_cfg)
        evaluate, _ = task_mod.build_evaluator(cfg_b, task_mod.build_task(cfg_b, run_dir=run_dir), trainer,
                                               episodes=episodes)
        key = jax.random.fold_in(jax.random.PRNGKey(seed), 0xD157)
        s = summarize(jax.device_get(evaluate(params, key)))
        out.append(dict(bound=float(b), satisfaction=s["satisfaction"], robustness_mean=s["robustness_mean"],
                        robustness_min=s["robustness_min"], tube_fraction_mean=s.get("tube_fraction_mean"),
                        input_ratio_max=s["input_ratio_max"]))
        print(f"{cfg.env.name} b={b:g}: satisfaction {100 * s['satisfaction']:.1f}%, "
              f"robustness mean {s['robustness_mean']:.3g}", file=sys.stderr)
    return dict(run_dir=os.path.relpath(run_dir), case=cfg.env.name, checkpoint_env_steps=int(step),
                episodes=episodes, margin=float(task.tube.margin), points=out)


def cmd_robustness(a):
    plt = _plt()
    bounds = [float(b) for b in a.bounds.split(",")] if a.bounds else None
    curves = [disturbance_curve(d, bounds, a.episodes) for d in a.runs]
    if a.merge and a.json and os.path.exists(a.json):  # keep the other cases' committed curves
        with open(a.json) as f:
            kept = [c for c in json.load(f) if c["case"] not in {n["case"] for n in curves}]
        order = {c: i for i, c in enumerate(DEFAULT_BOUNDS)}
        curves = sorted(kept + curves, key=lambda c: order.get(c["case"], len(order)))
    fig, axes = plt.subplots(1, len(curves), figsize=(4.2 * len(curves), 3.4), squeeze=False)
    for ax, c in zip(axes[0], curves):
        b = [p["bound"] for p in c["points"]]
        ax.plot(b, [100 * p["satisfaction"] for p in c["points"]], "o-")
        ax.axvline(c["margin"], color="k", ls=":", lw=0.8)
        ax.set(xlabel="disturbance bound b (state units per step)", ylabel="satisfaction (%)",
               ylim=(-3, 103), title=f"{c['case']} ({c['episodes']} rollouts)")
        ax.grid(alpha=0.3)
    fig.suptitle("satisfaction under an additive disturbance w ~ U[-b, b] on the post-step state "
                 "(dotted: the tube's certified margin)", fontsize=9)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    fig.savefig(a.out, dpi=110)
    plt.close(fig)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(curves, f, indent=1)
    print(a.out)


def main(argv=None):
    p = argparse.ArgumentParser(prog="python experiments/report.py", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("table", help="results table (markdown + JSON) from run dirs")
    t.add_argument("runs", nargs="*")
    t.add_argument("--analytic", action="append", help="analytic_stt report JSON (a baseline row)")
    t.add_argument("--machine", default="", help="a line on the machine and its load, put above the table")
    t.add_argument("--out", default=os.path.join(RES_DIR, "results"), help="path without extension")
    t.set_defaults(fn=cmd_table)
    f = sub.add_parser("figures", help="case-study figures")
    f.add_argument("--turtlebot")
    f.add_argument("--spacecraft")
    f.add_argument("--no-analytic", action="store_true", help="leave the analytic controller out")
    f.add_argument("--out", default=FIG_DIR)
    f.set_defaults(fn=cmd_figures)
    r = sub.add_parser("robustness", help="satisfaction against the disturbance bound")
    r.add_argument("runs", nargs="+")
    r.add_argument("--bounds", help="comma-separated bounds (default: per case, see DEFAULT_BOUNDS)")
    r.add_argument("--episodes", type=int, default=1000)
    r.add_argument("--out", default=os.path.join(FIG_DIR, "disturbance.png"))
    r.add_argument("--json", default=os.path.join(RES_DIR, "disturbance.json"))
    r.add_argument("--merge", action="store_true",
                   help="keep the curves of the other cases already in --json (and plot them too)")
    r.set_defaults(fn=cmd_robustness)
    a = p.parse_args(argv)
    a.fn(a)


if __name__ == "__main__":
    main()
