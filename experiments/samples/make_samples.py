"""Hand-made trajectories for the three case-study specs (CASES.md), piecewise linear through
waypoints. `python experiments/samples/make_samples.py` rewrites the .npz files next to it.

Each file holds `states [N, T, n]` (one satisfying and one violating trajectory), `times [T]`,
`dt`, `names` and `labels`.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def piecewise(waypoints, dt: float, horizon: float) -> np.ndarray:
    """Linear interpolation through (t, v1, v2, ...) waypoints, sampled at k*dt, k = 0..horizon/dt."""
    w = np.asarray(waypoints, dtype=np.float64)
    t = np.arange(int(round(horizon / dt)) + 1) * dt
    return np.stack([np.interp(t, w[:, 0], w[:, i]) for i in range(1, w.shape[1])], axis=-1)


def _heading(xy: np.ndarray) -> np.ndarray:
    d = np.diff(xy, axis=0, append=xy[-1:])
    th = np.arctan2(d[:, 1], d[:, 0])
    still = np.hypot(d[:, 0], d[:, 1]) < 1e-12
    th[still] = 0.0
    return th


def turtlebot() -> tuple[np.ndarray, list[str]]:
    """phi1: over O1 (y = 17 > 15), wait in G1 during [12, 21], around O2, into G2 by t = 31."""
    dt, tf = 0.1, 35.0
    good = piecewise([(0, 2, 2), (4, 2, 17), (8, 14, 17), (12, 17.5, 11.5), (21, 17.5, 11.5),
                      (26, 27.5, 11.5), (31, 27.5, 2.5), (35, 27.5, 2.5)], dt, tf)
    # Straight through the obstacle O1 at y = 5.
    bad = piecewise([(0, 2, 2), (8, 14, 5), (12, 17.5, 11.5), (21, 17.5, 11.5),
                     (26, 27.5, 11.5), (31, 27.5, 2.5), (35, 27.5, 2.5)], dt, tf)
    out = [np.concatenate([p, _heading(p)[:, None]], axis=-1) for p in (good, bad)]
    return np.stack(out), ["x", "y", "theta"]


def cartpole() -> tuple[np.ndarray, list[str]]:
    """phi2: swing up by t = 4, visit [4, 5] during [10, 12] and [-4, -3] during [18, 20]."""
    dt, tf = 0.02, 20.0
    x = piecewise([(0, 0), (8, 0), (9.5, 4.5), (12.5, 4.5), (17.5, -3.5), (20, -3.5)], dt, tf)
    th = piecewise([(0, math.pi), (4, 0), (20, 0)], dt, tf)
    good = np.concatenate([x, np.gradient(x[:, 0], dt)[:, None], th,
                           np.gradient(th[:, 0], dt)[:, None]], axis=-1)
    bad = good.copy()
    bad[:, 2] = piecewise([(0, math.pi), (6, 0), (20, 0)], dt, tf)[:, 0]  # upright too late
    return np.stack([good, bad]), ["x", "x_dot", "theta", "theta_dot"]


def spacecraft() -> tuple[np.ndarray, list[str]]:
    """phi3: S -> T1 during [7, 8], around O (w2 above 2.4), into G during [14, 15]."""
    dt, tf = 0.1, 15.0
    good = piecewise([(0, 0.3, 0.3, 0.7), (6.5, 1.1, 1.7, 1.7), (8.5, 1.1, 1.7, 1.7),
                      (10, 1.1, 2.7, 2.0), (12, 2.9, 2.7, 2.9), (13.5, 2.9, 2.9, 2.9),
                      (15, 2.9, 2.9, 2.9)], dt, tf)
    # Straight from T1 to G, through O.
    bad = piecewise([(0, 0.3, 0.3, 0.7), (6.5, 1.1, 1.7, 1.7), (8.5, 1.1, 1.7, 1.7),
                     (13.5, 2.9, 2.9, 2.9), (15, 2.9, 2.9, 2.9)], dt, tf)
    return np.stack([good, bad]), ["w1", "w2", "w3"]


CASES = {"turtlebot": (turtlebot, 0.1), "cartpole": (cartpole, 0.02), "spacecraft": (spacecraft, 0.1)}


def main() -> None:
    for name, (make, dt) in CASES.items():
        states, names = make()
        np.savez(HERE / f"{name}.npz", states=states.astype(np.float32),
                 times=np.arange(states.shape[1]) * dt, dt=dt, names=np.array(names),
                 labels=np.array(["satisfies", "violates"]))
        print(f"wrote {HERE / (name + '.npz')}: states {states.shape}")
        if name == "turtlebot":  # the same satisfying path as CSV, one row a sample
            t = np.arange(states.shape[1]) * dt
            np.savetxt(HERE / "turtlebot_sat.csv", np.column_stack([t, states[0]]),
                       delimiter=",", header=",".join(["t"] + names), comments="", fmt="%.6g")


if __name__ == "__main__":
    main()
