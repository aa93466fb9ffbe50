"""The case configs' committed tubes (experiments/tubes/planned/, made by ``python -m stt_rl.tubes
plan experiments/<case>.toml``), checked without planning: each config reads its tube, the tube is
certified for the case's spec and holds the spec's initial set, and its stored reference is a
trajectory of the system's own step inside ``input_fraction`` of the input set, meeting the spec
with the recorded robustness and carrying the TVLQR tracker the run corrects."""
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from stt_rl import tubes
from stt_rl.config import load as load_config
from stt_rl.plan import input_ratio, system_of
from stt_rl.stl import load_spec, robustness

ROOT = Path(__file__).resolve().parents[1]
EXP = ROOT / "experiments"
CASES = [("turtlebot", "phi1", "ball"), ("cartpole", "phi2", "rect"), ("spacecraft", "phi3", "rect")]


@pytest.fixture(scope="module", params=CASES, ids=[c[0] for c in CASES])
def case(request):
    name, phi, shape = request.param
    cfg = load_config(str(EXP / f"{name}.toml"))
    tube = tubes.load(EXP / "tubes" / "planned" / f"{phi}.json")
    return name, cfg, load_spec(EXP / "specs" / f"{phi}.toml"), tube, shape


def test_the_case_config_reads_its_planned_tube(case):
    name, cfg, spec, tube, shape = case
    phi = dict((c[0], c[1]) for c in CASES)[name]
    assert Path(cfg.tube.path).resolve() == EXP / "tubes" / "planned" / f"{phi}.json"
    assert cfg.env.name == name and tube.shape == shape == cfg.tube.shape
    assert "stt_rl.plan" in tube.meta["synthesis"]["method"]   # planned by the library, not by hand


def test_certified_for_the_spec_and_holding_the_initial_set(case):
    _, _, spec, tube, _ = case
    margin = float(tubes.verify(tube, spec))
    assert margin > 0.03 and margin == pytest.approx(tube.margin, abs=1e-5)
    lo, hi = tube.at_np(np.array([0.0]))
    for i, v in enumerate(tube.variables):
        a, b = spec.initial[v]
        if tube.shape == "rect":
            assert lo[0, i] <= a + 1e-6 and hi[0, i] >= b - 1e-6, v
    if tube.shape == "ball":  # every corner of the initial box inside the ball at t = 0
        c, r = lo[0], float(np.asarray(hi).reshape(-1)[0])
        box = np.array([spec.initial[v] for v in tube.variables])
        corners = np.array(np.meshgrid(*box)).reshape(len(box), -1).T
        assert np.all(np.linalg.norm(corners - c, axis=-1) <= r + 1e-6)


def test_the_reference_is_a_trajectory_within_the_input_fraction(case):
    name, _, spec, tube, _ = case
    ref = tube.meta["reference"]
    x, u = np.asarray(ref["states"], np.float32), np.asarray(ref["inputs"], np.float32)
    system = system_of(envs.dynamics(name, "analytic"), spec, input_fraction=ref["input_fraction"])
    assert tuple(ref["state_names"]) == tuple(system.state_names)
    ratio = float(np.max(np.asarray(input_ratio(system.input_set, jnp.asarray(u)))))
    assert ratio <= ref["input_fraction"] * (1 + 1e-4) and ratio == pytest.approx(ref["peak_input_ratio"], abs=1e-4)
    nxt = np.asarray(jax.vmap(system.step)(jnp.asarray(x[:-1]), jnp.asarray(u)))
    scale = np.maximum(np.abs(x).max(0), 1.0)
    assert np.max(np.abs(nxt - x[1:]) / scale) < 2e-3   # each sample is one step of the system's own flow
    idx = [list(system.state_names).index(v) for v in spec.variables]
    rho = float(robustness(spec.formula, jnp.asarray(x[:, idx]), system.dt, variables=spec.variables))
    assert rho == pytest.approx(ref["robustness"], abs=1e-4) and rho > 0.1
    gains = np.asarray(ref["gains"])
    assert gains.shape == (len(u), system.m, system.n) and np.all(np.isfinite(gains))
