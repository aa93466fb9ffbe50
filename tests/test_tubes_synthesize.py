"""Synthesis of the case-study tubes, error messages, CLI."""
from pathlib import Path

import numpy as np
import pytest

try:
    import tomllib
except ModuleNotFoundError:
    import tomli as tomllib

from stt_rl.stl import spec_from_dict
from stt_rl.tubes import TubeInfeasibleError, TubeTimeoutError, load, synthesize, verify

ROOT = Path(__file__).resolve().parents[1]
SPECS = ROOT / "experiments" / "specs"


def _spec(formula, regions=None, initial=None, horizon=10.0, variables=("x", "y")):
    d = {"variables": list(variables), "horizon": horizon, "formula": formula}
    if regions:
        d["regions"] = regions
    if initial:
        d["initial"] = initial
    return spec_from_dict(d)


W = {"x": [0, 10], "y": [0, 10]}
INIT = {"x": [1, 2], "y": [1, 2]}


@pytest.mark.parametrize("name", ["phi1", "phi2", "phi3"])
def test_case_study_tubes_synthesize_and_verify(name):
    path = SPECS / f"{name}.toml"
    kw = tomllib.loads(path.read_text())["tube"]
    tube = synthesize(path, **kw)
    assert tube.margin > 0
    assert tube.variables == tuple(kw["variables"]) and tube.shape == kw["shape"]
    assert verify(tube, path) == pytest.approx(tube.margin)
    committed = load(ROOT / "experiments" / "tubes" / f"{name}.json")
    assert verify(committed, path) > 0
    # the initial set is inside Gamma(0)
    from stt_rl.stl import load_spec
    spec = load_spec(path)
    lo = np.array([spec.initial[v][0] for v in tube.variables])
    hi = np.array([spec.initial[v][1] for v in tube.variables])
    a, b = tube.at_np(np.array([0.0]))
    if tube.shape == "rect":
        assert np.all(a[0] <= lo + 1e-6) and np.all(b[0] >= hi - 1e-6)
    else:
        assert np.linalg.norm(np.maximum(np.abs(lo - a[0]), np.abs(hi - a[0]))) <= b[0] + 1e-5


def test_widths_at_least_eta_in_continuous_time():
    path = SPECS / "phi2.toml"
    kw = tomllib.loads(path.read_text())["tube"]
    tube = synthesize(path, **kw)
    t = np.linspace(0, tube.horizon, 20001)
    lo, hi = tube.at_np(t)
    assert np.all(hi[:, 0] - lo[:, 0] >= 0.4 - 1e-6) and np.all(hi[:, 1] - lo[:, 1] >= 0.2 - 1e-6)
    # dense continuous-time check of the G constraints: |theta| <= pi/12 on [5, 20]
    m = t >= 5
    assert np.all(hi[m, 1] <= np.pi / 12) and np.all(lo[m, 1] >= -np.pi / 12)


def test_bernstein_basis_paper_form():
    spec = _spec("G[0,10] in(W) & F[6,8] in(A) & G[0,10] !in(O)",
                 {"W": W, "A": {"x": [7, 9], "y": [7, 9]}, "O": {"x": [4, 6], "y": [0, 6]}}, INIT)
    tube = synthesize(spec, basis="bernstein", degree=6, eta=0.3)
    assert tube.basis.kind == "bernstein" and tube.basis.n_coef == 7 and tube.margin > 0


def test_infeasible_names_the_conflicting_subformulas():
    spec = _spec("G[0,10] in(W) & G[4,5] in(A) & G[4,5] in(B)",
                 {"W": W, "A": {"x": [1, 3], "y": [1, 3]}, "B": {"x": [7, 9], "y": [7, 9]}}, INIT)
    with pytest.raises(TubeInfeasibleError) as e:
        synthesize(spec, eta=0.2)
    msg = str(e.value)
    assert "in(A)" in msg or "in(B)" in msg
    assert "[4, 5]" in msg
    assert e.value.culprits


def test_infeasible_reach_too_far():
    spec = _spec("G[0,10] in(W) & F[0,1] in(A)", {"W": W, "A": {"x": [8, 9], "y": [8, 9]}}, INIT)
    # F[0,1] far away is feasible for a tube (no dynamics), but not with a max jump bounded by
    # the variable ranges? It is: the tube can move fast. Make it contradict G instead.
    spec = _spec("G[0,10] in(A) & F[2,3] in(B)",
                 {"A": {"x": [0, 5], "y": [0, 5]}, "B": {"x": [6, 9], "y": [6, 9]}}, INIT)
    with pytest.raises(TubeInfeasibleError, match=r"in\(B\)|in\(A\)"):
        synthesize(spec, eta=0.2)


@pytest.mark.parametrize("formula,regions,initial,kw,match", [
    ("G[0,20] in(A)", {"A": W}, INIT, {}, "horizon"),
    ("G[0,5] in(A)", {"A": {"x": [0, 10], "y": [3, 3]}}, INIT, {}, "empty"),
    ("G[0,5] (x >= 0)", {}, INIT, {"variables": ["y"]}, "does not constrain"),
    ("G[0,5] (x >= 0)", {}, INIT, {"shape": "cube"}, "shape"),
    ("G[0,5] (x >= 0)", {}, INIT, {"variables": ["q"]}, "not spec variables"),
])
def test_bad_input_is_a_clear_value_error(formula, regions, initial, kw, match):
    with pytest.raises(ValueError, match=match):
        synthesize(_spec(formula, regions, initial), **kw)


def test_initial_set_outside_a_region_required_at_0_is_infeasible():
    spec = _spec("G[0,5] in(A)", {"A": W}, {"x": [0, 12], "y": [1, 2]})
    with pytest.raises(TubeInfeasibleError, match=r"initial set.*G\[0,5\] in\(A\)") as e:
        synthesize(spec)
    assert e.value.culprits == [("G[0,5] in(A)", (0.0, 0.0))]


def test_a_ball_wider_than_the_spec_allows_at_0_names_the_ball_and_the_rect_tube():
    """A ball tube's Gamma(0) is the smallest ball around the initial box, wider than the box in
    every variable: where only the ball breaks a literal at t = 0, the error says so (its radius,
    its variables) and points at a rect tube."""
    spec = _spec("G[0,5] (x <= 1)", {}, {"x": [-0.2, 0.2], "y": [-1.0, 1.0]})
    with pytest.raises(TubeInfeasibleError, match=r"smallest ball.*radius 1\.02 over \(x, y\).*"
                                                  r"tube\.shape = \"rect\"") as e:
        synthesize(spec, shape="ball", variables=("x", "y"))
    assert e.value.culprits == [("G[0,5] (x <= 1)", (0.0, 0.0))]
    assert synthesize(spec, shape="rect").margin > 0  # the box itself fits


@pytest.mark.parametrize("until", ["paper", "standard"])
def test_an_until_of_a_region_and_its_negation_gets_a_note(until):
    """in(Yard) U[5,9] !in(Yard) (held-out tb_leave_yard_window): no tube of nonzero width passes
    from a region to its complement in no time; the error names the until and says why; an
    until whose sides do not complement each other gets no such note."""
    spec = spec_from_dict({"variables": ["x", "y"], "horizon": 10.0,
                           "formula": "in(Yard) U[5,9] !in(Yard) & G[0,10] in(W)",
                           "regions": {"Yard": {"x": [0, 6], "y": [0, 6]}, "W": {"x": [0, 20], "y": [0, 12]}},
                           "initial": {"x": [2, 3], "y": [2, 3]}})
    with pytest.raises(TubeInfeasibleError) as e:
        synthesize(spec, shape="rect", dt=0.1, until=until, verify=False)
    assert "in(Yard) U[5,9] !in(Yard) asks its left side until its negation" in str(e.value)
    from stt_rl.stl import formula as fm
    from stt_rl.tubes.milp import _complementary_untils
    other = fm.nnf(spec_from_dict({"variables": ["x"], "horizon": 2.0, "formula": "(x <= 1) U[0,1] (x >= 2)",
                                   "initial": {"x": [0, 0]}}).formula)
    assert _complementary_untils([other]) == []


def test_horizon_shorter_than_formula_checked_by_synthesize_too():
    from stt_rl.stl import G, InRegion, Spec, box
    spec = Spec(("x", "y"), 5.0, G(0, 8, InRegion("A", box(x=(0, 1)))))
    with pytest.raises(ValueError, match="horizon"):
        synthesize(spec)


def test_region_over_unknown_variable():
    from stt_rl.stl import Box, G, InRegion, Spec
    reg = Box((("x", 0.0, 1.0), ("z", 0.0, 1.0)))
    spec = Spec(("x", "y"), 5.0, G(0, 5, InRegion("A", reg)), {"A": reg})
    with pytest.raises(ValueError, match="unknown variables"):
        synthesize(spec)


def test_timeout_error(monkeypatch):
    from scipy.optimize import OptimizeResult

    def fake(*a, **k):
        return OptimizeResult(x=None, status=1, success=False, fun=None, message="time limit")
    monkeypatch.setattr("scipy.optimize.milp", fake)  # the solve imports it when it starts
    spec = _spec("G[0,10] in(W)", {"W": W}, INIT)
    with pytest.raises(TubeTimeoutError, match="time_limit=0.5"):
        synthesize(spec, time_limit=0.5)


def test_cli_synth_verify_plot(tmp_path, capsys):
    from stt_rl.tubes.__main__ import main
    out, fig = tmp_path / "t.json", tmp_path / "t.png"
    assert main(["synth", str(SPECS / "phi2.toml"), "-o", str(out), "--plot", str(fig)]) == 0
    text = capsys.readouterr().out
    assert "certified margin" in text and "solve" in text
    assert out.exists() and fig.stat().st_size > 1000
    assert main(["verify", str(out), str(SPECS / "phi2.toml")]) == 0
    assert main(["plot", str(out), str(SPECS / "phi2.toml"), "-o", str(tmp_path / "p.png")]) == 0
