"""The committed spacecraft tube experiments/tubes/phi3_reference.json (built by
experiments/tubes/phi3_reference.py): certified for phi3, and its centre is input-feasible, i.e.
the torque u = J c' - (J c) x c along the centre c(t) stays inside the 700 N m ball. Fast: no
synthesis, no optimization."""
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from stt_rl import tubes
from stt_rl.stl import load_spec, robustness

ROOT = Path(__file__).resolve().parents[1]
TUBE = ROOT / "experiments" / "tubes" / "phi3_reference.json"
SPEC = ROOT / "experiments" / "specs" / "phi3.toml"
J = np.array([200.0, 200.0, 100.0])
U_MAX = 700.0


@pytest.fixture(scope="module")
def tube():
    return tubes.load(TUBE)


def _centre(tube, t):
    lo, hi = tube.at_np(t)
    dlo, dhi = tube.derivative_np(t)
    return (lo + hi) / 2, (dlo + dhi) / 2


def test_certified_for_phi3(tube):
    assert tube.shape == "rect" and tube.variables == ("w1", "w2", "w3")
    margin = tubes.verify(tube, SPEC)
    assert margin > 0.1, margin
    lo, hi = tube.at_np(np.array([0.0]))
    S = np.array([[0.0, 0.6], [0.0, 0.6], [0.4, 1.0]])
    assert np.all(lo[0] <= S[:, 0]) and np.all(hi[0] >= S[:, 1])   # holds the initial set


def test_centre_needs_less_than_the_torque_limit(tube):
    from envs.spacecraft import derivative

    t = np.linspace(0.0, tube.horizon, 1501)
    c, cd = _centre(tube, t)
    u = J * cd - np.cross(J * c, c)
    # the sign convention is the env's: J w' = (J w) x w + u
    np.testing.assert_allclose(np.asarray(derivative(jnp.asarray(c), jnp.asarray(u), J=tuple(J))), cd,
                               rtol=1e-4, atol=1e-4)
    peak = np.linalg.norm(u, axis=-1).max()
    assert peak < U_MAX, peak


def test_stored_reference_is_a_feasible_trajectory(tube):
    from envs.base import rk4
    from envs.spacecraft import derivative

    ref = tube.meta["reference"]
    w, u = np.asarray(ref["w"]), np.asarray(ref["u"])
    assert np.linalg.norm(u, axis=-1).max() <= ref["u_ref_bound"] + 1e-3 < U_MAX
    x, xs = jnp.asarray(w[0], jnp.float32), [w[0]]
    for k in range(len(u)):
        x = rk4(lambda s, a: derivative(s, a, J=tuple(J)), x, jnp.asarray(u[k], jnp.float32), 0.1, 1)
        xs.append(np.asarray(x))
    np.testing.assert_allclose(np.array(xs), w, atol=2e-3)
    spec = load_spec(SPEC)
    assert float(robustness(spec.formula, jnp.asarray(w, jnp.float32), 0.1, variables=spec.variables)) > 0.15
