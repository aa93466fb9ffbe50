"""plan.tracker.tune_gains: the reference's TVLQR gains scaled by the factor whose closed loops
from the initial set keep the largest worst-case robustness, checked against a plain loop over
the scales and the starts (the closed loop one start at a time, the monitor on each run), on the
quick start's planned tube (no planning here)."""
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

import envs
from stt_rl import tubes
from stt_rl.plan import system_of
from stt_rl.plan.funnel import _initial_states
from stt_rl.plan.lqr import closed_loop
from stt_rl.plan.reference import Reference
from stt_rl.plan.tracker import SCALES, tune_gains
from stt_rl.stl import robustness, spec_from_toml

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


def _worst(spec, ref, system, c, x0s):
    out = []
    for x0 in x0s:
        xs, _ = closed_loop(system, jnp.asarray(ref.states), jnp.asarray(ref.inputs), c * jnp.asarray(ref.gains),
                            jnp.asarray(x0), 1.0)
        out.append(float(robustness(spec.formula, np.asarray(xs)[:, :2], system.dt, variables=spec.variables[:2])))
    return np.array(out)


def test_the_chosen_scale_has_the_largest_worst_case(setup):
    spec, ref, system = setup
    tuned, report = tune_gains(ref, spec, system, starts=8, seed=3)
    x0s = _initial_states(system, 8, 3)
    assert report["starts"] == len(x0s)
    worst = {c: _worst(spec, ref, system, c, x0s) for c in SCALES}
    for c in SCALES:
        assert report["worst"][f"{c:g}"] == pytest.approx(worst[c].min(), abs=2e-4)
        assert report["satisfied"][f"{c:g}"] == pytest.approx(np.mean(worst[c] > 0))
    best = max(w.min() for w in worst.values())
    assert worst[report["scale"]].min() >= best - 1e-3
    np.testing.assert_allclose(tuned.gains, report["scale"] * ref.gains, rtol=1e-6)
    # Everything but the gains is the reference's own.
    assert tuned.robustness == ref.robustness and np.array_equal(tuned.states, ref.states)


def test_one_scale_keeps_the_gains(setup):
    spec, ref, system = setup
    tuned, report = tune_gains(ref, spec, system, starts=4, scales=(1.0,))
    assert report["scale"] == 1.0 and tuned.gains is ref.gains
