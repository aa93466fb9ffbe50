"""The analytic approximation-free STT controller baseline (stt_rl.baselines.analytic_stt)."""
from __future__ import annotations

import json
import os

import jax.numpy as jnp
import numpy as np
import pytest

from stt_rl import stl, tubes
from stt_rl.baselines import analytic_stt as A

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SPEC3 = os.path.join(ROOT, "experiments", "specs", "phi3.toml")
TUBE3 = os.path.join(ROOT, "experiments", "tubes", "phi3.json")


@pytest.fixture(scope="module")
def phi3():
    spec = stl.load_spec(SPEC3)
    if os.path.exists(TUBE3):
        tube = tubes.load(TUBE3)
    else:
        tube = tubes.synthesize(spec, shape="rect", dt=0.1)
    return spec, tube


@pytest.fixture(scope="module")
def report(phi3):
    spec, tube = phi3
    return A.evaluate(spec, tube, "spacecraft", episodes=16, seed=1)


def test_spacecraft_satisfies_phi3_inside_tube(report):
    assert report["nonfinite_episodes"] == 0
    assert report["satisfaction"] == 1.0
    assert report["robustness_min"] > 0
    assert report["always_in_tube"] == 1.0             # at every sample the monitor sees
    assert report["always_in_tube_every_hold"] == 1.0  # and at every control step in between
    assert report["guard_hits_total"] == 0
    assert report["hold_cap_hits"] == 0


def test_spacecraft_peak_input_exceeds_limit(report):
    # The paper's point: the analytic law needs more torque than the 700 N m the spacecraft has.
    # Found here: ~1.2e3 N m after the first second (CASES.md: "about 1000" on the public tubes),
    # far more at t = 0 from initial states near the tube's boundary (the tube starts as S).
    assert report["u_limit"] == 700.0
    assert report["u_peak_late_max"] > 700.0
    assert report["u_peak_max"] >= report["u_peak_late_max"]
    assert report["input_ratio_max"] > 1.0
    assert not report["input_limit_kept"]


def test_saturated_keeps_limit_and_loses_spec(phi3):
    spec, tube = phi3
    rep = A.evaluate(spec, tube, "spacecraft", episodes=8, seed=2, saturate=True)
    assert rep["input_limit_kept"]
    assert rep["u_peak_max"] <= 700.0 * (1 + 1e-4)
    assert rep["nonfinite_episodes"] == 0
    assert rep["satisfaction"] < 1.0  # found: 0 % -- the tube's fast segments need > 700 N m


def test_guard_at_boundary_is_finite_and_counted(phi3):
    import envs

    _, tube = phi3
    law = A.controller(envs.dynamics("spacecraft"), tube)
    lo, hi = (np.asarray(a) for a in tube.at(0.0))
    x = jnp.asarray(np.stack([0.5 * (lo + hi), hi, lo - 0.1]), jnp.float32)  # centre, on, outside
    u, clipped = law(x, 0.0)
    u = np.asarray(u)
    assert np.all(np.isfinite(u))
    assert np.allclose(u[0], 0.0, atol=1e-3)
    assert list(np.asarray(clipped)) == [False, True, True]
    assert np.all(u[1] < 0) and np.all(u[2] > 0)  # back towards the centre


@pytest.mark.parametrize("name, why", [("turtlebot", "non-holonomic"), ("cartpole", "underactuated")])
def test_not_applicable(name, why):
    import envs

    spec = stl.load_spec(os.path.join(ROOT, "experiments", "specs",
                                      {"turtlebot": "phi1.toml", "cartpole": "phi2.toml"}[name]))
    path = os.path.join(ROOT, "experiments", "tubes", {"turtlebot": "phi1.json", "cartpole": "phi2.json"}[name])
    tube = tubes.load(path) if os.path.exists(path) else None
    if tube is None:
        pytest.skip(f"no committed tube {path}")
    with pytest.raises(A.NotApplicableError, match=why):
        A.controller(envs.dynamics(name), tube)
    del spec


def test_numerical_check_rejects_unactuated_dimension(phi3):
    """For an env without a known verdict, the step Jacobian decides: a tube over a dimension no
    input moves on its own is refused with the reason."""
    import envs

    _, tube = phi3
    env = envs.dynamics("spacecraft")
    env.name = "spacecraft-two-thrusters"  # a user env: only u1, u2 act
    flow = env._flow
    env._flow = lambda x, u: flow(x, u * jnp.asarray([1.0, 1.0, 0.0]))
    with pytest.raises(A.NotApplicableError, match="input"):
        A.check_applicable(env, tube)


def test_cli_writes_report(tmp_path, phi3):
    out = tmp_path / "analytic.json"
    rep = A.main([SPEC3, "--tube", TUBE3, "--episodes", "4", "--out", str(out)]) if os.path.exists(TUBE3) \
        else pytest.skip("no committed phi3 tube")
    data = json.loads(out.read_text())
    assert data["satisfaction"] == rep["satisfaction"] == 1.0
    assert data["env"] == "spacecraft" and data["u_limit"] == 700.0


def test_cli_reads_experiment_config(tmp_path):
    cfg = os.path.join(ROOT, "experiments", "baselines", "analytic_spacecraft.toml")
    if not (os.path.exists(cfg) and os.path.exists(TUBE3)):
        pytest.skip("no analytic baseline config or phi3 tube")
    rep = A.main([cfg, "--episodes", "4", "--out", str(tmp_path / "r.json")])
    assert rep["env"] == "spacecraft" and rep["satisfaction"] == 1.0
