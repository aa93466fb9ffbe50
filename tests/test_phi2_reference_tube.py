"""The committed cart-pole tubes experiments/tubes/phi2_reference.json and phi2_pump.json (built by
experiments/tubes/phi2_reference.py and phi2_pump.py): certified for phi2, and each script's
full-horizon reference (swing-up: bang-bang or energy pumping, catch, LQR tracking of two quintic
cart moves; recomputed here, no synthesis) is a trajectory of the cart-pole under |F| <= 20 N that
satisfies phi2 and lies inside the tube at every sample of dt = 0.02 s."""
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from stt_rl import tubes

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "experiments" / "specs" / "phi2.toml"
CASES = ["phi2_reference", "phi2_pump"]


def _script(name):
    spec = importlib.util.spec_from_file_location(name, ROOT / "experiments" / "tubes" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _reference(name):
    if name == "phi2_reference":
        return _script(name).reference()
    pump = _script(name)
    return pump.ref.reference(pump.MOVES, pump.T_SWITCH, swing=pump.pump_swing)


@pytest.fixture(scope="module", params=CASES)
def case(request):
    name = request.param
    return name, tubes.load(ROOT / "experiments" / "tubes" / f"{name}.json"), _reference(name)


def test_certified_for_phi2(case):
    _, tube, _ = case
    assert tube.shape == "rect" and tube.variables == ("x", "theta")
    assert tube.meta["dt"] == pytest.approx(0.02)
    margin = tubes.verify(tube, SPEC)
    assert margin > 0.03, margin
    lo, hi = tube.at_np(np.array([0.0]))    # holds the initial set (x, theta)
    assert lo[0, 0] <= -0.1 and hi[0, 0] >= 0.1
    assert lo[0, 1] <= np.pi - 0.1 and hi[0, 1] >= np.pi + 0.1


def test_reference_is_feasible_and_satisfies_phi2(case):
    name, tube, (t, S, F) = case
    mod = _script("phi2_reference")
    assert S.shape == (1001, 4) and np.abs(F).max() <= mod.F_MAX
    assert np.abs(S[250:, 2]).max() < np.radians(9.0)          # |theta| after 5 s, with margin to 15 deg
    assert float(mod.phi2_robustness(S)) > 0.12
    stored = tube.meta["reference"]                              # the tube was built around this reference
    assert stored["script"] == f"experiments/tubes/{name}.py"
    np.testing.assert_allclose(stored["x"], S[:, 0], atol=1e-4)
    np.testing.assert_allclose(stored["theta"], S[:, 2], atol=1e-4)


def test_reference_inside_tube_at_every_sample(case):
    _, tube, (t, S, _) = case
    lo, hi = tube.at_np(t)
    z = S[:, [0, 2]]
    d = np.minimum(z - lo, hi - z)
    assert (d > 0).all(), (t[np.argmin(d.min(1))], d.min())
    assert d.min() > 0.02


def test_pump_swing_up_is_gentle():
    pump = _script("phi2_pump")
    t, S, F = _reference("phi2_pump")
    k = int(round(pump.T_SWITCH / 0.02))
    swing = F[:k][np.abs(S[1:k + 1, 2]) > 0.4]                  # before the catch
    assert np.abs(swing).max() <= pump.F_PUMP + 1e-9
    assert np.abs(S[:, 0]).max() < 6.0
