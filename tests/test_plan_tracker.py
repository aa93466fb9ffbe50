"""plan.tracker.tune_gains: of the reference's TVLQR gains and the spec's tolerances' TVLQR (Bryson's
rule), each scaled, the one whose closed loops from the initial set keep the largest worst-case
robustness, checked against plain loops (a float64 Riccati recursion on central-difference
Jacobians; the closed loop one start at a time, the monitor on each run), on the quick start's
planned tube (no planning here); and plan.tracker.tolerance_scales on atoms with coefficients."""
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from stt_rl import tubes
from stt_rl.plan import system_of
from stt_rl.plan.funnel import _initial_states
from stt_rl.plan.lqr import closed_loop
from stt_rl.plan.reference import Reference
from stt_rl.plan.lqr import FD_STEP
from stt_rl.plan.tracker import SCALES, TIE, TIE_SHARE, WEIGHINGS, Judge, tolerance_scales, tune_gains, weight_scales
from stt_rl.stl import robustness, spec_from_dict, spec_from_toml

ROOT = Path(__file__).resolve().parents[1]
TUBE = ROOT / "tests" / "data" / "planned_quickstart_tube.json"


@pytest.fixture(scope="module")
def setup():
    spec = spec_from_toml((ROOT / "experiments" / "quickstart.toml").read_text())
    r = tubes.load(TUBE).meta["reference"]
    ref = Reference(np.asarray(r["t"]), np.asarray(r["states"], np.float32), np.asarray(r["inputs"], np.float32),
                    float(r["robustness"]), float(r["peak_input_ratio"]), np.asarray(r["gains"], np.float32),
                    tuple(r["state_names"]), np.zeros(1))
    system = system_of(envs.dynamics("turtlebot", "analytic"), spec, input_fraction=0.85)
    return spec, ref, system


def _worst(spec, ref, system, c, x0s, gains=None):
    gains = ref.gains if gains is None else gains
    out = []
    for x0 in x0s:
        xs, _ = closed_loop(system, jnp.asarray(ref.states), jnp.asarray(ref.inputs), c * jnp.asarray(gains),
                            jnp.asarray(x0), 1.0)
        out.append(float(robustness(spec.formula, np.asarray(xs)[:, :2], system.dt, variables=spec.variables[:2])))
    return np.array(out)


def _family_gains(spec, ref, system, a, q=1.0, r=0.1):
    """Reference: TVLQR with Q = q diag(1 / s^2), s = e^a r^(1-a) (e the tolerances, r the range),
    R = r diag(1 / u_lim^2), by a float64 Riccati recursion on central differences of the step
    (steps 1% of half the range)."""
    X, U = np.asarray(ref.states, np.float32), np.asarray(ref.inputs, np.float32)
    n, m = X.shape[1], U.shape[1]
    ul = system.input_scale()
    h = FD_STEP * np.concatenate([np.maximum(np.ptp(X, 0) / 2, 1e-3), ul]).astype(np.float32)
    step = jax.jit(jax.vmap(system.step))
    A, B = [], []
    for k in range(U.shape[0]):
        xu = np.concatenate([X[k], U[k]])
        P = np.concatenate([xu + np.diag(h), xu - np.diag(h)]).astype(np.float32)
        Y = np.asarray(step(P[:, :n], P[:, n:]), np.float64)
        J = (Y[:n + m] - Y[n + m:]).T / (2 * h)
        A.append(J[:, :n]), B.append(J[:, n:])
    rng = np.maximum(np.maximum(np.ptp(X.astype(np.float64), 0) / 2, system.init_hi - system.init_lo), 1e-3)
    e = np.asarray(tolerance_scales(spec, ref, system), np.float64) ** a * rng ** (1 - a)
    Q, R = q * np.diag(1 / e ** 2), r * np.diag(1 / ul.astype(np.float64) ** 2)
    P, K = Q, []
    for a, b in zip(reversed(A), reversed(B)):
        k = np.linalg.solve(R + b.T @ P @ b, b.T @ P @ a)
        P = Q + a.T @ P @ (a - b @ k)
        P, _ = 0.5 * (P + P.T), K.append(k)
    return np.stack(K[::-1]).astype(np.float32)


def test_the_chosen_gains_have_the_largest_worst_case(setup):
    spec, ref, system = setup
    tuned, report = tune_gains(ref, spec, system, starts=8, seed=3)
    x0s = _initial_states(system, 8, 3)
    assert report["starts"] == len(x0s)
    families = {"planner": ref.gains, **{w: _family_gains(spec, ref, system, a) for w, a in WEIGHINGS}}
    worst = {}
    for name, gains in families.items():
        label = "{:g}" if name == "planner" else name + " {:g}"
        for c in SCALES:
            runs = _worst(spec, ref, system, c, x0s, gains)
            worst[label.format(c)] = runs.min()
            assert report["worst"][label.format(c)] == pytest.approx(runs.min(), abs=2e-3)
            assert report["satisfied"][label.format(c)] == pytest.approx(np.mean(runs > 0))
    assert set(report["worst"]) == set(worst)
    chosen = f"{report['scale']:g}" if report["gains"] == "planner" else f"{report['gains']} {report['scale']:g}"
    assert worst[chosen] >= max(worst.values()) - max(TIE, TIE_SHARE * ref.robustness) - 2e-3
    base = families[report["gains"]]
    np.testing.assert_allclose(tuned.gains, report["scale"] * base, rtol=2e-2, atol=2e-2 * np.abs(base).max())
    # Everything but the gains is the reference's own.
    assert tuned.robustness == ref.robustness and np.array_equal(tuned.states, ref.states)


def test_tolerance_scales_read_the_atoms(setup):
    _, ref, system = setup  # the turtlebot: states (x, y, theta)
    spec = spec_from_dict({"variables": ["x", "y", "theta"], "horizon": 5.0,
                           "formula": "G[0,5] (2 * x - y >= 1) & F[0,5] abs(0.5 * x) <= 3"})
    e = tolerance_scales(spec, ref, system)
    span = np.maximum(np.ptp(np.asarray(ref.states, np.float64), 0) / 2, system.init_hi - system.init_lo)
    rho = ref.robustness
    np.testing.assert_allclose(e, [rho / 2, rho / 1, span[2]], rtol=1e-6)  # theta: read by no atom
    region = spec_from_dict({"variables": ["x", "y"], "horizon": 5.0, "formula": "F[0,5] in(G) & G[0,5] 3 * y <= 9",
                             "regions": {"G": {"x": [7, 9], "y": [1, 3]}}})
    np.testing.assert_allclose(tolerance_scales(region, ref, system), [rho, rho / 3, span[2]], rtol=1e-6)
    # The mixed weighing: the geometric mean of the tolerances and the range.
    np.testing.assert_allclose(weight_scales(region, ref, system, 0.5) ** 2,
                               tolerance_scales(region, ref, system) * np.maximum(span, 1e-3), rtol=1e-5)


def test_a_judge_compiled_ahead_gives_the_same_choice(setup):
    spec, ref, system = setup
    judge = Judge(spec, system, ref.inputs.shape[0], starts=8, seed=3)
    judge.compile()  # as on the planner's compile thread, before the reference exists
    tuned, report = tune_gains(ref, spec, system, starts=8, seed=3, judge=judge)
    again, report2 = tune_gains(ref, spec, system, starts=8, seed=3)
    assert report == report2
    np.testing.assert_array_equal(tuned.gains, again.gains)


def test_one_scale_keeps_the_gains(setup):
    spec, ref, system = setup
    tuned, report = tune_gains(ref, spec, system, starts=4, scales=(1.0,), weighings=())
    assert report["scale"] == 1.0 and report["gains"] == "planner" and tuned.gains is ref.gains
