"""Paper-like cart-pole figure: x(t) and theta(t) of evaluation rollouts inside the tube, with the
spec's regions (the x windows [4, 5] on [10, 12] s and [-4, -3] on [18, 20] s, |x| <= 6, and
|theta| <= 15 deg after 5 s), and the force |F(t)| / 20 N.

    python experiments/figures/cartpole_figure.py RUN_DIR [--out experiments/figures/cartpole.png] [--rollouts 30]

RUN_DIR is a ``python -m stt_rl.train`` run directory (its tube.json and the eval.npz of its final
evaluation, or of ``python -m stt_rl.evaluate RUN_DIR``).
"""
from __future__ import annotations

import argparse
import math
import os

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
TH15 = math.radians(15.0)


def draw(run_dir: str, out: str, rollouts: int = 30, f_max: float = 20.0) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    from envs.base import state_indices
    from stt_rl import tubes

    d = np.load(os.path.join(run_dir, "eval.npz"))
    tube = tubes.load(os.path.join(run_dir, "tube.json"))
    t = np.asarray(d["times"], np.float64)
    states = np.asarray(d["states"])[:rollouts]
    inputs = np.asarray(d["inputs"])[:rollouts]
    rob = np.asarray(d["robustness"])[:rollouts] if "robustness" in d else np.ones(len(states))
    lo, hi = tube.at_np(t)
    ix, ith = 0, 2  # state (x, x_dot, theta, theta_dot)
    fig, ax = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True, gridspec_kw={"height_ratios": [3, 3, 1.4]})
    kx, kth = state_indices(("x", "theta"), tube.variables)  # their columns in the tube
    for a, j, k, name in ((ax[0], ix, kx, "x (m)"), (ax[1], ith, kth, "theta (rad)")):
        a.fill_between(t, lo[:, k], hi[:, k], color="tab:orange", alpha=0.3, lw=0, label="tube")
        for s, r in zip(states, rob):
            a.plot(t, s[:, j], color="tab:green" if r > 0 else "tab:red", lw=0.7, alpha=0.8)
        a.set_ylabel(name)
        a.grid(alpha=0.3)
    ax[0].add_patch(Rectangle((10, 4), 2, 1, fill=False, ec="tab:blue", lw=1.5, label="G[10,12] 4<=x<=5"))
    ax[0].add_patch(Rectangle((18, -4), 2, 1, fill=False, ec="tab:purple", lw=1.5, label="G[18,20] -4<=x<=-3"))
    ax[0].axhline(6, color="k", ls=":", lw=0.8)
    ax[0].axhline(-6, color="k", ls=":", lw=0.8, label="|x| <= 6")
    ax[0].legend(loc="lower left", fontsize=7)
    ax[1].add_patch(Rectangle((5, -TH15), 15, 2 * TH15, fill=False, ec="tab:blue", lw=1.2, label="G[5,20] |theta|<=15 deg"))
    ax[1].legend(loc="upper right", fontsize=7)
    for u in inputs:
        ax[2].plot(t[1:], np.abs(u[:, 0]) / f_max, color="tab:purple", lw=0.5, alpha=0.6)
    ax[2].axhline(1.0, color="k", ls="--", lw=0.8)
    ax[2].set(ylabel="|F| / 20 N", xlabel="t (s)", ylim=(0, 1.1))
    n_sat = int(np.sum(rob > 0))
    fig.suptitle(f"cart-pole phi2: {len(states)} evaluation rollouts ({n_sat} satisfy; green = satisfied)")
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run_dir")
    p.add_argument("--out", default=os.path.join(HERE, "cartpole.png"))
    p.add_argument("--rollouts", type=int, default=30)
    a = p.parse_args(argv)
    print(draw(a.run_dir, a.out, a.rollouts))


if __name__ == "__main__":
    main()
