"""The committed cart-pole tube experiments/tubes/phi2_reference.json (built by
experiments/tubes/phi2_reference.py): certified for phi2, and the script's full-horizon reference
(swing-up, catch, LQR tracking of two quintic cart moves; recomputed here, no synthesis) is a
trajectory of the cart-pole under |F| <= 20 N that satisfies phi2 and lies inside the tube at every
sample of dt = 0.02 s."""
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from stt_rl import tubes

ROOT = Path(__file__).resolve().parents[1]
TUBE = ROOT / "experiments" / "tubes" / "phi2_reference.json"
SPEC = ROOT / "experiments" / "specs" / "phi2.toml"


def _script():
    spec = importlib.util.spec_from_file_location("phi2_reference", ROOT / "experiments" / "tubes" / "phi2_reference.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def tube():
    return tubes.load(TUBE)


@pytest.fixture(scope="module")
def ref():
    return _script().reference()


def test_certified_for_phi2(tube):
    assert tube.shape == "rect" and tube.variables == ("x", "theta")
    assert tube.meta["dt"] == pytest.approx(0.02)
    margin = tubes.verify(tube, SPEC)
    assert margin > 0.03, margin
    lo, hi = tube.at_np(np.array([0.0]))    # holds the initial set (x, theta)
    assert lo[0, 0] <= -0.1 and hi[0, 0] >= 0.1
    assert lo[0, 1] <= np.pi - 0.1 and hi[0, 1] >= np.pi + 0.1


def test_reference_is_feasible_and_satisfies_phi2(tube, ref):
    mod = _script()
    t, S, F = ref
    assert S.shape == (1001, 4) and np.abs(F).max() <= mod.F_MAX
    assert np.abs(S[250:, 2]).max() < np.radians(9.0)          # |theta| after 5 s, with margin to 15 deg
    assert float(mod.phi2_robustness(S)) > 0.12
    stored = tube.meta["reference"]                              # the tube was built around this reference
    np.testing.assert_allclose(stored["x"], S[:, 0], atol=1e-4)
    np.testing.assert_allclose(stored["theta"], S[:, 2], atol=1e-4)


def test_reference_inside_tube_at_every_sample(tube, ref):
    t, S, _ = ref
    lo, hi = tube.at_np(t)
    z = S[:, [0, 2]]
    d = np.minimum(z - lo, hi - z)
    assert (d > 0).all(), (t[np.argmin(d.min(1))], d.min())
    assert d.min() > 0.02
