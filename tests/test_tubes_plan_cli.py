"""python -m stt_rl.tubes plan CONFIG: the tube a training run of CONFIG would plan, written to a
file (with its reference and peak input, and the figure), whatever the config's tube.path says;
the clear errors; and the committed case-study tube made this way (experiments/tubes/
phi3_planned.json), checked without planning: certified for phi3, holding the initial set, its
stored reference a trajectory of the spacecraft within the torque limit."""
import json
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from stt_rl import tubes
from stt_rl.stl import load_spec, robustness
from stt_rl.tubes.__main__ import main

ROOT = Path(__file__).resolve().parents[1]

# w3 from ~0.5 to >= 2 rad/s in 2 s needs ~75-100 N m on J3 = 100 kg m^2: well inside the ball.
CONFIG = """
[env]
name = "spacecraft"

[spec]
variables = ["w1", "w2", "w3"]
horizon = 2.0
formula = "{formula}"
initial = {{ w1 = [0, 0.1], w2 = [0, 0.1], w3 = [0.4, 0.6] }}

[tube]
shape = "rect"
path = "never_made.json"

[run]
out_dir = "runs/x"
"""


def _config(tmp_path, formula="F[1.5,2] (w3 >= 2.0) & G[0,2] (abs(w1) <= 0.5)"):
    p = tmp_path / "c.toml"
    p.write_text(CONFIG.format(formula=formula))
    return p


def test_plan_writes_the_planned_tube_with_its_reference_and_figure(tmp_path, capsys):
    # Planned, by default (tube.dwell: one env step of 0.1 s, dwell_slack 0.5), for the dwell
    # version (w3 >= 2 on two samples within [1.5, 1.65] s), certified for the spec itself.
    cfg = _config(tmp_path)
    out, fig = tmp_path / "t.json", tmp_path / "t.png"
    # widen=false: the tube keeps the whole share (widened, verify certifies >= 0.9 of it)
    assert main(["plan", str(cfg), "-o", str(out), "--plot", str(fig), "--set", "margin_share=0.4",
                 "--set", "widen=false"]) == 0
    text = capsys.readouterr().out
    assert "reference: robustness" in text and "peak input" in text and "certified margin" in text
    tube = tubes.load(out)
    spec = load_spec(cfg)
    assert tube.shape == "rect" and tube.margin > 0
    assert float(tubes.verify(tube, spec)) == pytest.approx(tube.margin, abs=1e-6)
    ref = tube.meta["reference"]
    assert 0 < ref["peak_input_ratio"] <= ref["input_fraction"] + 1e-6
    d = tube.meta["plan"]["dwell"]
    assert d["planned_for"].startswith("F[1.5,1.65] G[0,0.1] (w3 >= 2)") and d["slack"] == 0.5
    assert tube.meta["spec"]["formula"] == str(spec.formula)
    # the --set took: the tube keeps 40% of the dwell version's robustness, which is at most the spec's
    assert ref["robustness"] >= d["reference_robustness_planned_for"] > 0
    assert tube.margin >= d["margin_planned_for"] >= 0.4 * d["reference_robustness_planned_for"] - 1e-6
    assert json.loads(out.read_text())["plan"]["margin_share"] == 0.4
    X = np.asarray(ref["states"])[:, [ref["state_names"].index(v) for v in spec.variables]]
    rho = float(robustness(spec.formula, jnp.asarray(X, jnp.float32), 0.1, variables=spec.variables))
    assert rho == pytest.approx(ref["robustness"], abs=1e-5)  # recorded for the spec itself
    assert fig.stat().st_size > 10_000


def test_plan_names_what_the_system_cannot_meet(tmp_path, capsys):
    # w3 from 0.5 to 16 rad/s in 2 s needs 775 N m on J3 = 100 kg m^2 alone: beyond 85% of 700.
    # With --dwell the stronger version fails first (a note), then the spec itself, named.
    cfg = _config(tmp_path, "F[1.9,2] (w3 >= 16.0)")
    out = tmp_path / "t.json"
    assert main(["plan", str(cfg), "-o", str(out), "--dwell", "0.05"]) == 2
    note, err = capsys.readouterr().err.split("\n", 1)
    assert note.startswith("note: no plan meets the spec with each eventuality held 0.05 s")
    assert err.startswith("error: ") and str(cfg) in err
    assert "window [1.9, 2] s" in err and "best robustness" in err
    assert not out.exists()


def test_the_dwell_attempts_best_plan_serves_the_spec_itself(tmp_path, capsys):
    # w3 >= 11.3 by 1.75 s (the dwell version) is beyond 85% of 700 N m on J3 = 100 kg m^2 (at
    # most ~10.9), by 2 s it is not: the stronger spec's best plan meets the spec itself, and its
    # tube is used with no second plan; the tube time covers the failed attempt too.
    cfg = _config(tmp_path, "F[1.5,2] (w3 >= 11.3) & G[0,2] (abs(w1) <= 0.5)")
    out = tmp_path / "t.json"
    assert main(["plan", str(cfg), "-o", str(out)]) == 0
    assert "its best plan meets the spec itself" in capsys.readouterr().err
    tube = tubes.load(out)
    spec = load_spec(cfg)
    d, plan = tube.meta["plan"]["dwell"], tube.meta["plan"]
    assert d["met"] is False and d["reference_robustness_planned_for"] < 0 < tube.meta["reference"]["robustness"]
    assert float(tubes.verify(tube, spec)) == pytest.approx(tube.margin, abs=1e-6) and tube.margin > 0
    assert plan["time_total_s"] > plan["time_last_attempt_s"] > 0


def test_plan_without_dwell_plans_for_the_spec_alone(tmp_path):
    # --dwell 0 turns the dwell off: the reference is planned for the spec itself.
    cfg = _config(tmp_path)
    out = tmp_path / "t.json"
    assert main(["plan", str(cfg), "-o", str(out), "--dwell", "0"]) == 0
    tube = tubes.load(out)
    assert "dwell" not in tube.meta["plan"] and tube.margin > 0


@pytest.mark.parametrize("args, words", [
    (["--set", "margin_sharee=0.2"], ["margin_sharee"]),
    (["--set", "margin_share"], ["--set margin_share", "KEY=VALUE"]),
    (["--set", "run.seed=x"], ["run.seed"]),
    (["--dwell", "0.1", "--slack", "1"], ["--slack 1", "[0, 1)"]),
    (["--dwell", "-1"], ["--dwell", ">= 0"]),
    (["--set", "dwell_slack=1.5"], ["tube.dwell_slack", "[0, 1)"]),
])
def test_plan_bad_settings_are_one_line_errors(tmp_path, capsys, args, words):
    cfg = _config(tmp_path)
    assert main(["plan", str(cfg), "-o", str(tmp_path / "t.json"), *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and all(w in err for w in words), err


def test_plan_needs_a_training_config(tmp_path, capsys):
    # A bare spec file names no system to plan for.
    assert main(["plan", str(ROOT / "experiments" / "specs" / "phi3.toml"), "-o", str(tmp_path / "t.json")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "phi3.toml" in err


def test_plan_refuses_an_unwritable_output_before_planning(tmp_path, capsys):
    cfg = _config(tmp_path)
    assert main(["plan", str(cfg), "-o", str(tmp_path)]) == 2
    assert "-o" in capsys.readouterr().err
    assert main(["plan", str(cfg), "-o", str(tmp_path / "t.json"), "--plot", str(tmp_path / "t.txt")]) == 2
    assert "unknown figure type" in capsys.readouterr().err


# ----------------------------------------------------------------- the committed spacecraft tube

PHI3_TUBE = ROOT / "experiments" / "tubes" / "phi3_planned.json"
PHI3 = ROOT / "experiments" / "specs" / "phi3.toml"
J = (200.0, 200.0, 100.0)
U_MAX = 700.0


@pytest.fixture(scope="module")
def phi3_tube():
    return tubes.load(PHI3_TUBE)


def test_phi3_tube_is_certified_and_holds_the_initial_set(phi3_tube):
    assert phi3_tube.shape == "rect" and phi3_tube.variables == ("w1", "w2", "w3")
    margin = float(tubes.verify(phi3_tube, PHI3))
    assert margin > 0.03 and margin == pytest.approx(phi3_tube.margin, abs=1e-6)
    lo, hi = phi3_tube.at_np(np.array([0.0]))
    S = np.array([[0.0, 0.6], [0.0, 0.6], [0.4, 1.0]])
    assert np.all(lo[0] <= S[:, 0]) and np.all(hi[0] >= S[:, 1])


def test_phi3_reference_is_a_spacecraft_trajectory_within_the_limit(phi3_tube):
    from envs.base import rk4
    from envs.spacecraft import derivative

    ref = phi3_tube.meta["reference"]
    w, u = np.asarray(ref["states"]), np.asarray(ref["inputs"])
    assert np.linalg.norm(u, axis=-1).max() <= ref["input_fraction"] * U_MAX * (1 + 1e-4)
    x, xs = jnp.asarray(w[0], jnp.float32), [w[0]]
    for k in range(len(u)):
        x = rk4(lambda s, a: derivative(s, a, J=J), x, jnp.asarray(u[k], jnp.float32), 0.1, 1)
        xs.append(np.asarray(x))
    np.testing.assert_allclose(np.array(xs), w, atol=2e-3)
    spec = load_spec(PHI3)
    rho = float(robustness(spec.formula, jnp.asarray(w, jnp.float32), 0.1, variables=spec.variables))
    assert rho == pytest.approx(ref["robustness"], abs=1e-4) and rho > 0.1
    lo, hi = phi3_tube.at_np(np.asarray(ref["t"]))
    assert np.all(w >= lo - 1e-4) and np.all(w <= hi + 1e-4)  # the tube holds its reference


# ----------------------------------------------------------------- the dwell version of a spec

DWELL_FORMULAS = [
    "F[0.5,2] (x >= 0.2)",
    "G[0,1] F[0,1] (y <= 0.5) & F[1,3] in(A)",
    "(x >= 0.1) U[0,2] F[0,0.5] (y >= 0.6)",
    "!(G[0.5,2] (x <= 0.3)) | F[0,0.05] (y >= 0)",
    "F[0,1] G[0,0.5] (x - y >= 0) | G[0,2] F[1,2] (abs(y) <= 0.9)",
]


@settings(max_examples=30, deadline=None)
@given(st.sampled_from(DWELL_FORMULAS), st.sampled_from([0.1, 0.2, 0.5]), st.sampled_from([0.0, 0.5, 0.9]),
       st.sampled_from(["paper", "standard"]), st.integers(0, 2 ** 31 - 1))
def test_the_dwell_version_implies_the_spec(text, delta, slack, until, seed):
    # Robustness of the dwell version is at most the spec's, on every signal (so a tube certified
    # for it is certified for the spec).
    from stt_rl import stl
    from stt_rl.plan.dwell import dwell

    regions = {"A": stl.box(x=(0.0, 0.5), y=(0.0, 0.5))}
    f = stl.parse(text, variables=("x", "y"), regions=regions)
    g = dwell(f, delta, slack)
    x = np.random.default_rng(seed).uniform(-1, 1, (8, 50, 2)).astype(np.float32)
    rf = np.asarray(stl.robustness(f, x, 0.1, variables=("x", "y"), until=until))
    rg = np.asarray(stl.robustness(g, x, 0.1, variables=("x", "y"), until=until))
    assert np.all(rg <= rf + 1e-6)


def test_dwell_holds_each_eventuality_on_consecutive_samples():
    from stt_rl import stl
    from stt_rl.plan.dwell import dwell, dwell_spec

    f = stl.parse("F[1,2] (x >= 0.5) & F[0,0.05] (x >= 0)", variables=("x",))
    g = dwell(f, 0.1)
    assert str(g) == "F[1,1.9] G[0,0.1] (x >= 0.5) & F[0,0.05] (x >= 0)"  # a window under 0.1 s stays
    assert str(dwell(f, 0.1, 0.5)) == "F[1,1.4] G[0,0.1] (x >= 0.5) & F[0,0.05] (x >= 0)"
    assert str(dwell(f, 0.1, 0.95)) == "F[1,1] G[0,0.1] (x >= 0.5) & F[0,0.05] (x >= 0)"
    one = np.full((21, 1), 0.1, np.float32)
    one[15] = 1.0   # x >= 0.5 at t = 1.5 s only: the spec holds, its dwell version does not
    two = one.copy()
    two[16] = 1.0   # and at 1.6 s: both hold
    r = lambda h, s: float(stl.robustness(h, s, 0.1, variables=("x",)))  # noqa: E731
    assert r(f, one) > 0 and r(g, one) < 0 and r(g, two) > 0
    spec = load_spec(PHI3)
    strong = dwell_spec(spec, 0.1)
    assert strong.variables == spec.variables and strong.regions == spec.regions
    assert "F[14,14.9] G[0,0.1] in(G)" in str(strong.formula) and "dwell 0.1 s" in strong.text
    with pytest.raises(ValueError, match="delta"):
        dwell(f, 0.0)
    with pytest.raises(ValueError, match="slack"):
        dwell(f, 0.1, 1.0)


def test_dwell_rewrites_top_level_eventualities_only():
    from stt_rl import stl
    from stt_rl.plan.dwell import dwell
    f = stl.parse("G[0,10] F[0,4] (x >= 1) & F[2,6] (x <= 0)", variables=("x",))
    g = str(dwell(f, 0.5, 0.5))
    assert "G[0,10] F[0,4] (x >= 1)" in g        # the recurrence is kept
    assert "F[2,3.5] G[0,0.5] (x <= 0)" in g     # the top-level one: the first half, held
