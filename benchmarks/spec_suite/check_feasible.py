"""Numerical feasibility checks of the suite's specs: each spec here has a hand-written timed
reference and a controller of ``controllers.py`` that tracks it with the env's own dynamics and
inside its input limits; the STL monitor judges the rollouts from the corners of the initial set
and from random points of it.

    python -m benchmarks.spec_suite.check_feasible                  # every spec with a reference
    python -m benchmarks.spec_suite.check_feasible --only cartpole_fast_swingup_until --samples 1024
    python -m benchmarks.spec_suite.check_feasible --out /tmp/feasible.json --conjuncts
    python -m benchmarks.spec_suite.check_feasible --input-scale 0.7   # with 70% of each input limit

A spec passes when every rollout satisfies it with robustness >= --min-margin; the exit status is
1 if one does not. Peak input is reported as a fraction of the limit (the box's per-axis bound for
the turtlebot and the cart-pole, ||u|| / 700 N m for the spacecraft); for the spacecraft also the
torque that the reference itself needs, ||J w' - (J w) x w||, without feedback.
"""
from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

HERE = Path(__file__).resolve().parent
SPECS_DIR = HERE / "specs"


@dataclass(frozen=True)
class Reference:
    """Waypoints ``points`` reached at ``times`` (s), at rest at each (min-jerk in between); the
    first waypoint is replaced by the rollout's own start. Turtlebot: (x, y); spacecraft:
    (w1, w2, w3); cart-pole: the cart position x after the swing-up (options: swing-up gains,
    ``upright`` for specs that start balanced)."""

    times: tuple
    points: tuple
    options: dict = field(default_factory=dict)


def _loop(start, legs, repeat_until):
    """Waypoint lists for a repeated cycle: ``legs`` = [(duration, point), ...] appended after
    ``start`` = (t, point) again and again until ``repeat_until`` seconds."""
    times, points = [0.0, start[0]], [start[1], start[1]]
    t = start[0]
    for dur, p in itertools.cycle(legs):
        t += dur
        if t > repeat_until:
            break
        times.append(t)
        points.append(p)
    return tuple(times), tuple(points)


def _tb(*pairs):
    return tuple(t for t, _ in pairs), tuple(p for _, p in pairs)


_T1 = _loop((4.0, (20.0, 3.0)),
            [(1.0, (20.0, 3.0)), (2.5, (17.0, 13.5)), (3.0, (4.0, 13.0)), (1.0, (4.0, 13.0)),
             (3.0, (17.0, 13.5)), (2.5, (20.0, 3.0))], 60.0)
_T6 = _loop((2.5, (3.5, 3.5)),
            [(0.5, (3.5, 3.5)), (2.0, (8.5, 6.0)), (1.0, (11.5, 6.0)), (2.0, (16.5, 8.5)),
             (1.0, (16.5, 8.5)), (2.0, (11.5, 6.0)), (1.0, (8.5, 6.0)), (2.0, (3.5, 3.5))], 50.0)
_S5 = _loop((2.5, (0.0, 0.0, 1.5)),
            [(1.0, (0.0, 0.0, 1.5)), (2.0, (0.15, 0.0, 0.15)), (2.0, (1.5, 0.0, 0.0)),
             (1.0, (1.5, 0.0, 0.0)), (2.0, (0.15, 0.0, 0.15)), (2.0, (0.0, 0.0, 1.5))], 54.0)
_C5 = _loop((2.5, 1.3), [(0.5, 1.3), (3.5, -1.3), (0.5, -1.3), (3.5, 1.3)], 28.0)

REFERENCES: dict[str, Reference] = {
    # ------------------------------------------------------------------ turtlebot: (x, y)
    "turtlebot_patrol_two_stations_60s": Reference(*_T1),
    "turtlebot_chicane_two_slots": Reference(*_tb(
        (0.0, (2.0, 2.0)), (2.0, (5.0, 9.0)), (3.5, (8.0, 9.0)), (6.0, (12.0, 3.0)),
        (7.5, (15.0, 3.0)), (9.5, (17.75, 9.5)), (20.0, (17.75, 9.5)))),
    "turtlebot_either_dock": Reference(*_tb(
        (0.0, (8.0, 1.75)), (1.5, (11.5, 3.5)), (4.0, (13.5, 11.5)), (12.0, (13.5, 11.5)))),
    "turtlebot_lit_corridor_release": Reference(*_tb(
        (0.0, (2.0, 1.5)), (4.0, (15.5, 1.5)), (5.0, (15.5, 1.5)), (8.0, (14.0, 11.0)),
        (11.0, (3.5, 11.5)), (24.0, (3.5, 11.5)))),
    "turtlebot_relay_ordered_until": Reference(*_tb(
        (0.0, (2.0, 8.0)), (2.0, (6.0, 12.5)), (4.0, (13.0, 12.5)), (6.0, (16.75, 8.0)),
        (7.0, (16.75, 8.0)), (9.0, (11.25, 12.5)), (11.0, (6.25, 8.0)), (12.0, (6.25, 8.0)),
        (14.0, (11.25, 8.0)), (24.0, (11.25, 8.0)))),
    "turtlebot_door_shuttle_50s": Reference(*_T6),
    # ------------------------------------------------------------------ cart-pole: x after the swing-up
    "cartpole_swingup_and_persist": Reference((0.0, 12.0), (0.0, 0.0)),
    "cartpole_narrow_track_release": Reference((0.0, 5.0, 10.0, 16.0), (0.0, 0.0, 3.0, 3.0)),
    "cartpole_fast_swingup_until": Reference((0.0, 3.0, 6.5, 8.5, 12.5, 15.0),
                                             (0.0, 0.0, 2.5, 2.5, -2.5, -2.5)),
    "cartpole_upright_either_side": Reference((0.0, 0.5, 4.0, 7.5, 11.0, 14.0),
                                              (0.0, 0.0, 2.0, 2.0, 0.0, 0.0), {"upright": True}),
    "cartpole_upright_shuttle_recurrence": Reference(*_C5, {"upright": True}),
    "cartpole_swingup_tour_30s": Reference((0.0, 5.0, 9.0, 11.0, 16.0, 18.0, 23.0, 30.0),
                                           (0.0, 0.0, 2.5, 2.5, -2.5, -2.5, 0.0, 0.0)),
    # ------------------------------------------------------------------ spacecraft: (w1, w2, w3)
    "spacecraft_spinup_axis3": Reference(*_tb(
        (0.0, (0.0, 0.0, 0.0)), (3.0, (0.0, 0.0, 2.7)), (10.0, (0.0, 0.0, 2.7)))),
    "spacecraft_detumble_release": Reference(*_tb(
        (0.0, (0.9, -0.8, 1.5)), (3.5, (0.0, 0.0, 1.5)), (5.0, (0.0, 0.0, 1.5)), (9.0, (0.0, 0.0, 0.0)),
        (18.0, (0.0, 0.0, 0.0)))),
    "spacecraft_either_transverse_spin": Reference(*_tb(
        (0.0, (0.0, 0.0, 0.4)), (3.5, (2.0, 0.0, 0.0)), (9.0, (2.0, 0.0, 0.0)), (12.0, (0.0, 0.0, 0.0)),
        (16.0, (0.0, 0.0, 0.0)))),
    "spacecraft_coning_hold_near_limit": Reference(*_tb(
        (0.0, (0.0, 0.0, 0.0)), (3.0, (1.9, 0.0, 2.8)), (10.0, (1.9, 0.0, 2.8)))),
    "spacecraft_rate_patrol_54s": Reference(*_S5),
    "spacecraft_until_ordered_scan": Reference(*_tb(
        (0.0, (0.0, 0.0, 0.0)), (3.0, (0.0, 1.4, 1.4)), (4.0, (0.0, 1.4, 1.4)), (7.5, (1.4, 0.0, 0.0)),
        (8.5, (1.4, 0.0, 0.0)), (12.0, (0.0, 0.0, 2.2)), (20.0, (0.0, 0.0, 2.2)))),
}


def load_config_spec(path: Path):
    """(env name, Spec) of a suite config (its inline [spec] table)."""
    from stt_rl import stl

    doc = tomllib.loads(path.read_text())
    return doc["env"]["name"], stl.spec_from_dict(doc["spec"], text=doc["spec"]["formula"], source=str(path))


def initial_samples(spec, state_names: Sequence[str], n: int, seed: int = 0) -> np.ndarray:
    """The corners of the spec's initial box, then uniform points of it, [max(n, 2^d), d]."""
    lo = np.array([spec.initial[v][0] for v in state_names])
    hi = np.array([spec.initial[v][1] for v in state_names])
    corners = np.array(list(itertools.product(*zip(lo, hi))))
    rng = np.random.default_rng(seed)
    rest = lo + (hi - lo) * rng.random((max(0, n - len(corners)), len(lo)))
    return np.concatenate([corners, rest], 0)


def _policy(env_name: str, ref: Reference, env, scale: float = 1.0):
    from benchmarks.spec_suite import controllers as C

    if env_name == "turtlebot":
        cfg = env.input_set
        return C.unicycle_tracker(ref.times, np.array(ref.points), v_max=scale * cfg.high[0],
                                  omega_max=scale * cfg.high[1], dt=env.dt)
    if env_name == "spacecraft":
        import envs
        c = envs.config("spacecraft")
        return C.spacecraft_tracker(ref.times, np.array(ref.points), J=c.J, u_max=scale * c.u_max)
    if env_name == "cartpole":
        import envs
        c = envs.config("cartpole")
        K = C.cartpole_lqr_gain(env.flow, env.dt)
        opts = {"pump_gain": 5.0, "track_gain": (15.0, 6.0), **ref.options}
        return C.cartpole_controller(ref.times, np.array(ref.points), K, f_max=scale * c.f_max, g=c.g, m_c=c.m_c,
                                     m_p=c.m_p, l=c.l, **opts)
    raise ValueError(f"no controller for env {env_name!r}")


def input_ratio(env_name: str, inputs: np.ndarray, env) -> np.ndarray:
    """Peak input over its limit per rollout, [N]."""
    if env_name == "spacecraft":
        return np.linalg.norm(inputs, axis=-1).max(-1) / env.input_set.radius
    hi = np.asarray(env.input_set.high)
    return np.abs(inputs / hi).max(axis=(-1, -2))


def check(name: str, samples: int = 256, seed: int = 0, input_scale: float = 1.0) -> dict:
    """Roll the reference's controller from ``samples`` initial states of spec ``name``, its
    input limit scaled by ``input_scale`` (below 1: does the spec need most of the limit?)."""
    import envs
    from stt_rl import stl

    env_name, spec = load_config_spec(SPECS_DIR / f"{name}.toml")
    ref = REFERENCES[name]
    env = envs.dynamics(env_name)
    steps = int(round(spec.horizon / env.dt))
    x0 = initial_samples(spec, env.state_names, samples, seed)
    t0 = time.perf_counter()
    from benchmarks.spec_suite.controllers import simulate
    roll = simulate(env.flow, _policy(env_name, ref, env, input_scale), x0, steps, env.dt)
    states, inputs = np.asarray(roll.states), np.asarray(roll.inputs)
    rho = np.asarray(stl.robustness(spec, states, env.dt))
    ratio = input_ratio(env_name, inputs, env)
    out = {"spec": name, "env": env_name, "rollouts": int(len(x0)), "horizon_s": spec.horizon, "input_scale": input_scale,
           "satisfied": float(np.mean(rho > 0)), "robustness_min": float(rho.min()),
           "robustness_median": float(np.median(rho)), "input_ratio_max": float(ratio.max()),
           "input_ratio_median": float(np.median(ratio)), "worst_start": x0[int(np.argmin(rho))].tolist(),
           "seconds": time.perf_counter() - t0}
    f = spec.formula
    parts = f.args if isinstance(f, stl.And) else (f,)
    out["conjuncts"] = {str(g): float(np.min(np.asarray(stl.robustness(g, states, env.dt, variables=spec.variables))))
                        for g in parts}
    if env_name == "turtlebot":
        out["speed_max"] = float(np.abs(inputs[..., 0]).max())
    if env_name == "spacecraft":
        from benchmarks.spec_suite.controllers import spacecraft_reference_torque
        c = envs.config("spacecraft")
        ts = np.arange(steps + 1) * env.dt
        pts = np.array(ref.points, np.float32)
        pts[0] = np.mean([spec.initial[v] for v in env.state_names], axis=1)
        out["reference_torque_max"] = float(np.max(spacecraft_reference_torque(ref.times, pts, c.J, ts)))
    if env_name == "cartpole" and not ref.options.get("upright"):
        th = states[..., 2]
        up = np.abs(th) < math.radians(15)
        # the last sample at which the pole is not yet (for good) within 15 deg of upright
        last_down = np.array([np.max(np.nonzero(~u)[0]) if (~u).any() else -1 for u in up])
        out["swing_up_s_max"] = float((last_down.max() + 1) * env.dt)
        swing = np.arange(states.shape[1])[None, :] <= last_down[:, None]
        out["swing_up_abs_x_max"] = float(np.max(np.where(swing, np.abs(states[..., 0]), 0.0)))
    return out


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.spec_suite.check_feasible",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--only", default="", help="comma list of spec names (default: every spec with a reference)")
    p.add_argument("--samples", type=int, default=256, help="initial states per spec (the corners included)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--min-margin", type=float, default=0.01, help="robustness every rollout must reach")
    p.add_argument("--input-scale", type=float, default=1.0,
                   help="give the controllers this fraction of the input limit (e.g. 0.7: 14 N, 490 N m)")
    p.add_argument("--conjuncts", action="store_true", help="also print each top-level conjunct's lowest robustness")
    p.add_argument("--out", default=None, help="also write the results as JSON here")
    a = p.parse_args(argv)
    names = [s for s in a.only.split(",") if s] or sorted(REFERENCES)
    unknown = [n for n in names if n not in REFERENCES]
    if unknown:
        p.error(f"--only: no reference for {unknown}; known: {', '.join(sorted(REFERENCES))}")
    rows, ok = [], True
    print(f"{'spec':40s} {'rollouts':>8s} {'sat':>6s} {'rho min':>8s} {'rho med':>8s} {'peak u':>7s}  notes")
    for n in names:
        r = check(n, a.samples, a.seed, a.input_scale)
        passed = r["robustness_min"] >= a.min_margin
        ok &= passed
        r["passed"] = passed
        notes = []
        if "speed_max" in r:
            notes.append(f"peak speed {r['speed_max']:.1f} m/s")
        if "reference_torque_max" in r:
            notes.append(f"reference torque {r['reference_torque_max']:.0f} N m")
        if "swing_up_s_max" in r:
            notes.append(f"up (15 deg) by {r['swing_up_s_max']:.2f} s, |x| <= {r['swing_up_abs_x_max']:.2f} m till then")
        print(f"{n:40s} {r['rollouts']:8d} {100 * r['satisfied']:5.1f}% {r['robustness_min']:8.3f} "
              f"{r['robustness_median']:8.3f} {r['input_ratio_max']:7.3f}  {'; '.join(notes)}"
              + ("" if passed else "  FAILED"), flush=True)
        if a.conjuncts:
            for g, v in r["conjuncts"].items():
                print(f"    {v:8.3f}  {g}")
        rows.append(r)
    if a.out:
        Path(a.out).write_text(json.dumps({"min_margin": a.min_margin, "samples": a.samples, "specs": rows},
                                          indent=1) + "\n")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
