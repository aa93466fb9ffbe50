"""The hand-made cart-pole tube experiments/tubes/phi2_reference.json, which the paper-style cart-pole
configs (experiments/paper/cartpole.toml and the ablations) were measured on. Its script,
experiments/tubes/phi2_reference.py, was retired once the library planned phi2 by itself (the case
config's experiments/tubes/planned/phi2.json, tests/test_case_tubes.py); the file stays as data.
Checked here: certified for phi2, holding the initial set, and its stored reference meets phi2
inside the tube with |F| <= 20 N."""
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from stt_rl import tubes
from stt_rl.stl import load_spec, robustness

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "experiments" / "specs" / "phi2.toml"
TUBE = ROOT / "experiments" / "tubes" / "phi2_reference.json"


@pytest.fixture(scope="module")
def tube():
    return tubes.load(TUBE)


def test_certified_for_phi2(tube):
    assert tube.shape == "rect" and tube.variables == ("x", "theta")
    assert tube.meta["dt"] == pytest.approx(0.02)
    margin = tubes.verify(tube, SPEC)
    assert margin > 0.03 and margin == pytest.approx(tube.margin, abs=1e-5)
    lo, hi = tube.at_np(np.array([0.0]))    # holds the initial set (x, theta)
    assert lo[0, 0] <= -0.1 and hi[0, 0] >= 0.1
    assert lo[0, 1] <= np.pi - 0.1 and hi[0, 1] >= np.pi + 0.1


def test_the_stored_reference_meets_phi2_inside_the_tube(tube):
    ref = tube.meta["reference"]
    x, theta, force = (np.asarray(ref[k]) for k in ("x", "theta", "force"))
    assert x.shape == theta.shape == (1001,) and force.shape == (1000,) and np.abs(force).max() <= 20.0
    assert np.abs(theta[250:]).max() < np.radians(9.0)          # |theta| after 5 s, with margin to 15 deg
    spec = load_spec(SPEC)
    sig = np.zeros((1001, len(spec.variables)), np.float32)
    for i, v in enumerate(spec.variables):
        sig[:, i] = {"x": x, "theta": theta}.get(v, 0.0)
    rho = float(robustness(spec.formula, jnp.asarray(sig), 0.02, variables=spec.variables))
    assert rho == pytest.approx(ref["phi2_robustness"], abs=1e-3) and rho > 0.12
    lo, hi = tube.at_np(np.arange(1001) * 0.02)
    d = np.minimum(np.stack([x, theta], 1) - lo, hi - np.stack([x, theta], 1))
    assert d.min() > 0.02
