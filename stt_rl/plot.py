"""Figures of a run: learning curves from metrics.csv, trajectories inside the tube, inputs.

All functions write PNGs into the run directory and return their paths; matplotlib's Agg backend
is used, so they work without a display.
"""
from __future__ import annotations

import csv
import os

import numpy as np

from envs.base import state_indices

__all__ = ["learning_curves", "evaluation_figures"]


def _plt():
    """matplotlib.pyplot on the Agg backend (imported here: only runs that draw pay for it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def import_pyplot() -> None:
    """Import matplotlib.pyplot (Agg) ahead of the figures, e.g. in a thread during training."""
    _plt()


def _col(rows, k):
    return np.asarray([float(r[k]) if r.get(k) not in (None, "") else np.nan for r in rows])


def learning_curves(run_dir: str) -> str:
    """learning_curves.png in `run_dir`: evaluation satisfaction and robustness, episode return and
    losses against env steps, from its metrics.csv; returns the path."""
    plt = _plt()
    with open(os.path.join(run_dir, "metrics.csv"), newline="") as f:
        rows = list(csv.DictReader(f))
    steps = _col(rows, "env_steps")
    fig, ax = plt.subplots(2, 2, figsize=(10, 6.5))
    ev = ~np.isnan(_col(rows, "eval_satisfaction"))
    ax[0, 0].plot(steps[ev], 100 * _col(rows, "eval_satisfaction")[ev], "o-")
    ax[0, 0].set(ylabel="satisfaction (%)", ylim=(-3, 103), title="evaluation (STL monitor)")
    ax[0, 1].plot(steps[ev], _col(rows, "eval_robustness_mean")[ev], "o-", label="mean")
    ax[0, 1].plot(steps[ev], _col(rows, "eval_robustness_min")[ev], "s--", label="min")
    ax[0, 1].axhline(0, color="k", lw=0.8)
    ax[0, 1].set(ylabel="spec robustness", title="evaluation robustness")
    ax[0, 1].legend()
    ax[1, 0].plot(steps, _col(rows, "episode_return"))
    ax[1, 0].set(xlabel="env steps", ylabel="training episode return")
    ax[1, 1].plot(steps, _col(rows, "critic_loss"), label="critic loss")
    ax[1, 1].plot(steps, _col(rows, "alpha"), label="alpha")
    ax[1, 1].set(xlabel="env steps", yscale="log")
    ax[1, 1].legend()
    fig.tight_layout()
    path = os.path.join(run_dir, "learning_curves.png")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def evaluation_figures(run_dir, res, times, task, trainer, max_rollouts: int = 30):
    """trajectories.png (the tube variables against time, in the tube band), trajectories_xy.png
    (a 2-D ball tube) and inputs.png (the input against its limit) in `run_dir`, from the first
    `max_rollouts` rollouts of the evaluation `res` at `times` of `task` (`trainer`: unused,
    kept for callers); returns the paths."""
    plt = _plt()
    paths = []
    states = np.asarray(res["states"])[:max_rollouts]
    sat = np.asarray(res["satisfied"])[:max_rollouts]
    names = tuple(task.env.state_names)
    tube = task.tube
    t = np.asarray(times)
    if tube is not None:
        lo_hi = tube.at_np(t)
        d = len(tube.variables)
        cols = state_indices(tube.variables, names)
        fig, ax = plt.subplots(d, 1, figsize=(8, 2.4 * d), sharex=True, squeeze=False)
        for i, v in enumerate(tube.variables):
            a = ax[i, 0]
            j = cols[i]
            if tube.shape == "rect":
                lo, hi = lo_hi[0][:, i], lo_hi[1][:, i]
            else:
                lo, hi = lo_hi[0][:, i] - lo_hi[1], lo_hi[0][:, i] + lo_hi[1]
            a.fill_between(t, lo, hi, color="tab:blue", alpha=0.2, label="tube" if tube.shape == "rect" else "tube (projection)")
            for k in range(states.shape[0]):
                a.plot(t, states[k, :, j], color="tab:green" if sat[k] else "tab:red", lw=0.8)
            a.set_ylabel(v)
        ax[0, 0].legend(loc="upper right")
        ax[-1, 0].set_xlabel("t (s)")
        fig.suptitle("evaluation rollouts (green: spec satisfied, red: violated)")
        fig.tight_layout()
        p = os.path.join(run_dir, "trajectories.png")
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
        if tube.shape == "ball" and len(tube.variables) == 2:
            fig, a = plt.subplots(figsize=(7, 5))
            c, r = lo_hi
            th = np.linspace(0, 2 * np.pi, 60)
            for k in range(0, len(t), max(1, len(t) // 40)):
                a.plot(c[k, 0] + r[k] * np.cos(th), c[k, 1] + r[k] * np.sin(th), color="tab:blue", alpha=0.25, lw=0.7)
            i0, i1 = cols
            for k in range(states.shape[0]):
                a.plot(states[k, :, i0], states[k, :, i1], color="tab:green" if sat[k] else "tab:red", lw=0.8)
            a.set(xlabel=tube.variables[0], ylabel=tube.variables[1], aspect="equal")
            fig.tight_layout()
            p = os.path.join(run_dir, "trajectories_xy.png")
            fig.savefig(p, dpi=110)
            plt.close(fig)
            paths.append(p)
    u = np.asarray(res["inputs"])[:max_rollouts]
    lim = getattr(task.env, "input_limit", None)
    fig, a = plt.subplots(figsize=(8, 3))
    if lim is not None and getattr(lim, "kind", "box") == "ball":
        val, label, bound = np.linalg.norm(u, axis=-1), "||u||_2", float(lim.radius)
    elif lim is not None:
        half = 0.5 * (np.asarray(lim.high) - np.asarray(lim.low))
        mid = 0.5 * (np.asarray(lim.high) + np.asarray(lim.low))
        val, label, bound = np.max(np.abs(u - mid) / half, axis=-1), "max_i |u_i| / bound_i", 1.0
    else:
        val, label, bound = np.max(np.abs(u), axis=-1), "max |u_i|", None
    for k in range(val.shape[0]):
        a.plot(t[1:], val[k], lw=0.7, color="tab:purple")
    if bound is not None:
        a.axhline(bound, color="k", ls="--", label="limit")
        a.legend()
    a.set(xlabel="t (s)", ylabel=label)
    fig.tight_layout()
    p = os.path.join(run_dir, "inputs.png")
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    return paths
