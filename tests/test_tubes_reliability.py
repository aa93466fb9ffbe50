"""Issue 19's tube defects, one test each (each failed before its fix): widths from the regions
the formula uses, segments that fit long horizons, resource bounds before any allocation, typed
settings, the harder infeasibility diagnoses, honest timeouts; and issue 16's frozen settings,
the banded bases behind long horizons and the import graph."""
import dataclasses
import time
import tracemalloc

import numpy as np
import pytest
import scipy.optimize
from scipy.optimize import OptimizeResult

from stt_rl.stl import SpecError, spec_from_dict
from stt_rl.stl.spec import as_spec
from stt_rl.tubes import (Basis, SynthesisSettings, Tube, TubeInfeasibleError, TubeSettingsError,
                          TubeSizeError, synthesize)
from stt_rl.tubes import basis as basis_mod
from stt_rl.tubes import milp as milp_mod

W = {"x": [0, 10], "y": [0, 10]}
A = {"x": [7, 9], "y": [7, 9]}
INIT = {"x": [1, 2], "y": [1, 2]}


def _spec(formula, regions, initial=INIT, horizon=10.0):
    d = {"variables": ["x", "y"], "horizon": horizon, "formula": formula, "regions": regions}
    if initial:
        d["initial"] = initial
    return spec_from_dict(d)


# --------------------------------------------------------------------------- widths and ranges

def test_an_unused_region_changes_neither_eta_nor_feasibility():
    f = "G[0,10] in(W) & F[4,5] in(A)"
    plain = SynthesisSettings().resolved(_spec(f, {"W": W, "A": A}))
    far = _spec(f, {"W": W, "A": A, "Far": {"x": [900, 910]}})
    st = SynthesisSettings().resolved(far)
    assert st.eta == plain.eta == pytest.approx((0.16, 0.16))
    assert st.bounds == plain.bounds
    tube = synthesize(far)
    assert tube.margin > 0


def test_ranges_come_from_atoms_initial_set_and_named_regions():
    st = SynthesisSettings().resolved(_spec("G[0,5] (x <= 4) & F[1,2] in(A)", {"A": A, "B": {"x": [-50, -40]}}))
    # x: initial 1..2, atom 4, A 7..9 -> [1, 9] padded by 10%; B is never named
    assert st.bounds["x"] == pytest.approx((0.2, 9.8))
    assert st.bounds["y"] == pytest.approx((0.2, 9.8))


# --------------------------------------------------------------------------- segments

def test_long_horizon_gets_short_spans_and_is_feasible():
    spec = _spec("F[4,5] in(A)", {"A": A}, horizon=1000.0)
    st = SynthesisSettings().resolved(spec)
    assert st.segments == 1000 and st.cell == pytest.approx(0.5)
    tube = synthesize(spec)
    assert tube.margin > 0 and tube.basis.segments == 1000
    lo, hi = tube.at_np(np.array([0.0, 4.5]))
    assert np.all(lo[0] <= [1, 1]) and np.all(hi[0] >= [2, 2])


@pytest.mark.parametrize("horizon,formula,segments", [
    (10.0, "G[0,10] in(W)", 10),          # about one span per second
    (5.0, "F[4,5] in(W)", 8),             # at least 8
    (100.0, "G[0,100] in(W)", 40),        # at most 40 when the windows are long
    (100.0, "G[0,100] in(W) & F[50,51] in(W)", 100),   # a 1 s window: 1 s spans
    (10.0, "F[2,2.05] in(W)", 10),        # no shorter than 10 dt = 1 s
])
def test_automatic_segments(horizon, formula, segments):
    assert SynthesisSettings().resolved(_spec(formula, {"W": W}, horizon=horizon)).segments == segments


# --------------------------------------------------------------------------- resource bounds

def _peak_mib(fn):
    tracemalloc.start()
    try:
        fn()
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    return peak / 2**20


def test_huge_horizon_is_refused_before_allocating():
    spec = _spec("G[0,1000000] in(W)", {"W": W}, horizon=1e6)
    t0 = time.perf_counter()

    def go():
        with pytest.raises(TubeSizeError, match=r"dt: .*1e\+08 samples, over the limit"):
            synthesize(spec)

    assert _peak_mib(go) < 20 and time.perf_counter() - t0 < 5


def test_too_many_segments_are_refused_before_allocating():
    spec = _spec("G[0,10] in(W)", {"W": W})

    def go():
        with pytest.raises(TubeSettingsError, match="segments: 100000 knot spans is over the limit") as e:
            synthesize(spec, segments=100000)
        assert e.value.key == "segments"

    assert _peak_mib(go) < 5


def test_automatic_segments_over_the_bound_are_an_error():
    with pytest.raises(TubeSizeError, match="segments: .* needs 100000 spans"):
        synthesize(_spec("F[4,5] in(A)", {"A": A}, horizon=1e5))


def test_too_many_binaries_are_refused():
    with pytest.raises(TubeSizeError, match="binaries"):
        synthesize(_spec("G[0,10] (in(W) | in(A))", {"W": W, "A": A}), or_cell=1e-4)


def test_verify_refuses_a_huge_grid():
    from stt_rl.tubes import verify
    b = Basis("bspline", 3, 8, 1e6)
    c = np.zeros((b.n_coef, 2))
    tube = Tube.from_numpy("rect", ("x", "y"), b, (c, c + 1), 0.1, {"dt": 0.1})
    with pytest.raises(TubeSizeError, match="samples"):
        verify(tube, _spec("G[0,1000000] in(W)", {"W": W}, horizon=1e6))


# --------------------------------------------------------------------------- typed settings

@pytest.mark.parametrize("kw,key", [
    ({"segments": 0}, "segments"), ({"segments": -4}, "segments"), ({"segments": 2.5}, "segments"),
    ({"degree": "3"}, "degree"), ({"degree": 0}, "degree"), ({"degree": True}, "degree"),
    ({"eta": -1}, "eta"), ({"eta": "abc"}, "eta"), ({"eta": {"x": 0}}, "eta.x"),
    ({"dt": 0}, "dt"), ({"dt": float("nan")}, "dt"), ({"dt": "0.1"}, "dt"),
    ({"shape": "hex"}, "shape"), ({"basis": "fourier"}, "basis"), ({"until": "weak"}, "until"),
    ({"max_witnesses": 0}, "max_witnesses"), ({"mip_gap": 1.0}, "mip_gap"),
    ({"keep_margin": 0.0}, "keep_margin"), ({"time_limit": float("inf")}, "time_limit"),
    ({"smoothness": -0.1}, "smoothness"), ({"variables": "x"}, "variables"),
    ({"variables": ["x", "x"]}, "variables"), ({"bounds": {"x": [2, 1]}}, "bounds.x"),
    ({"cell": 0}, "cell"), ({"basis": "bernstein", "segments": 4}, "segments"),
    ({"shape": "ball", "eta": {"x": 1.0}}, "eta"), ({"bogus": 1}, "bogus"),
])
def test_bad_settings_are_refused_with_their_key(kw, key):
    with pytest.raises(TubeSettingsError) as e:
        SynthesisSettings().replace(**kw)
    assert e.value.key == key and str(e.value).startswith(f"{key}: ")


def test_settings_are_frozen_and_resolved_is_a_new_value():
    st = SynthesisSettings(shape="ball", eta=0.3)
    with pytest.raises(dataclasses.FrozenInstanceError):
        st.eta = 1.0
    r = st.resolved(_spec("G[0,10] in(W) & F[4,5] in(A)", {"W": W, "A": A}))
    assert r is not st and st.segments is None and st.degree is None
    assert (r.variables, r.degree, r.segments, r.cell, r.or_cell, r.eta) == (("x", "y"), 3, 10, 0.5, 1.0, 0.3)
    assert set(r.bounds) == {"x", "y"} and r.target_width == 0.0
    assert r.resolved(_spec("G[0,10] in(W) & F[4,5] in(A)", {"W": W, "A": A})) == r   # idempotent
    assert not [k for k in vars(r) if k.startswith("_")]


def test_synthesize_takes_settings_and_overrides():
    spec = _spec("G[0,10] in(W) & F[4,5] in(A)", {"W": W, "A": A})
    tube = synthesize(spec, SynthesisSettings(shape="ball", eta=0.3), dt=0.2, verify=False)
    s = tube.meta["synthesis"]["settings"]
    assert tube.shape == "ball" and s["dt"] == 0.2 and s["eta"] == 0.3 and s["segments"] == 10


# --------------------------------------------------------------------------- diagnosis

@pytest.mark.parametrize("formula,regions,initial,names", [
    ("G[0,10] in(W) & G[0,10] !in(B)", {"W": W, "B": {"x": [0, 3], "y": [0, 3]}}, INIT,
     ["G[0,10] !in(B)", "!in(B) at t = 0", "initial set"]),
    ("G[0,10] in(W) & (!in(B) U[0,5] in(B))", {"W": W, "B": {"x": [0, 3], "y": [0, 3]}}, INIT,
     ["!in(B) U[0,5] in(B)", "initial set"]),
    ("G[0,10] in(W) & (false U[0,5] in(A))", {"W": W, "A": A}, INIT, ["false U[0,5] in(A)", "`false`"]),
    ("G[0,10] in(W) & F[2,3] (in(A) & false)", {"W": W, "A": A}, INIT, ["F[2,3] (in(A) & false)", "`false`"]),
])
def test_harder_contradictions_name_the_subformula(formula, regions, initial, names):
    with pytest.raises(TubeInfeasibleError) as e:
        synthesize(_spec(formula, regions, initial))
    msg = str(e.value)
    for n in names:
        assert n in msg, msg
    assert "timed out" not in msg and e.value.culprits


def test_until_contradiction_without_initial_set_is_named_by_the_elastic_solve():
    spec = _spec("!in(B) U[0,2] in(B)", {"B": {"x": [0, 3], "y": [0, 3]}}, initial=None, horizon=3.0)
    with pytest.raises(TubeInfeasibleError, match=r"!in\(B\) U\[0,2\] in\(B\): violated on") as e:
        synthesize(spec, bounds={"x": [-5, 10], "y": [-5, 10]})
    assert "timed out" not in str(e.value)


def _elastic_status(monkeypatch, status, real=scipy.optimize.milp):
    # `real`: bound when the module loads, before any test patches scipy.optimize.milp
    calls = []

    def fake(c, **kw):
        calls.append(1)
        if len(calls) == 1:
            return real(c, **kw)
        return OptimizeResult(x=None, status=status, success=False, fun=None, message="")
    monkeypatch.setattr("scipy.optimize.milp", fake)  # the solve imports it when it starts


def test_diagnosis_says_timed_out_only_when_it_did(monkeypatch):
    spec = _spec("G[0,10] in(W) & G[4,5] in(A) & G[4,5] in(B)",
                 {"W": W, "A": {"x": [1, 3], "y": [1, 3]}, "B": A})
    _elastic_status(monkeypatch, milp_mod.TIME_LIMIT)
    with pytest.raises(TubeInfeasibleError, match="reached the time limit"):
        synthesize(spec, eta=0.2)
    _elastic_status(monkeypatch, milp_mod.INFEASIBLE)
    with pytest.raises(TubeInfeasibleError) as e:
        synthesize(spec, eta=0.2)
    assert "time" not in str(e.value) and "could not be narrowed to sub-formulas" in str(e.value)


def test_eta_wider_than_the_range_is_a_settings_error():
    with pytest.raises(TubeSettingsError, match="eta: the minimum width 50 of x is wider than its range"):
        synthesize(_spec("G[0,10] in(W)", {"W": W}), eta=50)


# --------------------------------------------------------------------------- bands and imports

@pytest.fixture
def banded(monkeypatch):
    monkeypatch.setattr(basis_mod, "DENSE_MAX_COEF", 0)
    _clear_caches()
    yield
    _clear_caches()


def _clear_caches():
    for f in (basis_mod._span_bands, basis_mod._span_matrices, basis_mod._hull_band, basis_mod._hull_rows):
        f.cache_clear()


@pytest.mark.parametrize("kind,deg,seg", [("bspline", 3, 13), ("bspline", 2, 7), ("bernstein", 5, 1)])
def test_banded_basis_matches_the_dense_one(kind, deg, seg, monkeypatch):
    b = Basis(kind, deg, seg, 6.5)
    t = np.linspace(0, 6.5, 301)
    c = np.random.default_rng(0).normal(size=(b.n_coef, 2))
    dense = (b.design(t), b.design_derivative(t), b.hull_rows(1.3, 4.1, 0.4), b.hull_rows(2.0, 2.0))
    band = b.hull_band(1.3, 4.1, 0.4)
    monkeypatch.setattr(basis_mod, "DENSE_MAX_COEF", 0)
    _clear_caches()
    try:
        assert not b.dense
        np.testing.assert_allclose(b.design(t), dense[0], atol=1e-12)
        np.testing.assert_allclose(b.design_derivative(t), dense[1], atol=1e-10)
        np.testing.assert_allclose(b.values(t, c), dense[0] @ c, atol=1e-12)
        np.testing.assert_allclose(b.values(t, c[:, 0], derivative=True), dense[1] @ c[:, 0], atol=1e-10)
        np.testing.assert_allclose(b.hull_rows(1.3, 4.1, 0.4), dense[2], atol=1e-12)
        np.testing.assert_allclose(b.hull_rows(2.0, 2.0), dense[3], atol=1e-12)
        rows, first = b.hull_band(1.3, 4.1, 0.4)
        np.testing.assert_allclose(rows, band[0], atol=1e-12)
        np.testing.assert_array_equal(first, band[1])
        assert b.hull_row_count(1.3, 4.1, 0.4) == len(rows)
    finally:
        _clear_caches()


def test_banded_tube_evaluates_like_the_dense_one(banded):
    import jax.numpy as jnp
    from stt_rl.tubes import tube as tube_mod
    b = Basis("bspline", 3, 9, 4.0)
    r = np.random.default_rng(1)
    lo = r.normal(size=(b.n_coef, 2))
    tube = Tube.from_numpy("rect", ("x", "y"), b, (lo, lo + 1), 0.1)
    t = np.linspace(0, 4, 97)
    got = [np.asarray(x) for x in tube.at(jnp.asarray(t))] + [np.asarray(x) for x in tube.derivative(jnp.asarray(t))]
    want = list(tube.at_np(t)) + list(tube.derivative_np(t))
    for g, w in zip(got, want):
        np.testing.assert_allclose(g, w, atol=1e-4)
    ball = Tube.from_numpy("ball", ("x", "y"), b, (lo, np.abs(lo[:, 0]) + 0.5), 0.1)
    c, rad = ball.at(jnp.asarray(t))
    np.testing.assert_allclose(np.asarray(rad), ball.at_np(t)[1], atol=1e-4)
    assert tube_mod._eval_jit is not None


def test_banded_synthesis_gives_a_valid_tube(banded):
    spec = _spec("G[0,10] in(W) & F[4,5] in(A) & G[0,10] !in(O)",
                 {"W": W, "A": A, "O": {"x": [4, 5], "y": [0, 6]}})
    tube = synthesize(spec, eta=0.3)
    assert not tube.basis.dense and tube.margin > 0


def test_as_spec_reads_files_with_clear_errors(tmp_path):
    p = tmp_path / "s.toml"
    p.write_bytes(b'[spec]\nvariables = ["x"]\nhorizon = 1.0\nformula = "x >= 0 \xff"\n')
    with pytest.raises(SpecError, match="not UTF-8"):
        as_spec(p)
    with pytest.raises(SpecError, match="cannot read"):
        as_spec(tmp_path / "missing.toml")


def test_tubes_import_graph_has_no_cycle_and_small_modules():
    import ast
    from pathlib import Path
    pkg = Path(__file__).resolve().parents[1] / "stt_rl" / "tubes"
    graph = {}
    for path in pkg.glob("*.py"):
        text = path.read_text()
        assert len(text.splitlines()) <= 500, path
        tree = ast.parse(text)
        graph[path.stem] = {n.module for n in ast.walk(tree)
                            if isinstance(n, ast.ImportFrom) and n.level == 1 and n.module}
    assert "synthesize" not in graph["verify"] and "verify" in graph["synthesize"]
    state = {}

    def visit(m, trail):
        if state.get(m) == "done":
            return
        assert state.get(m) != "open", f"import cycle: {' -> '.join(trail + [m])}"
        state[m] = "open"
        for n in graph.get(m, ()):
            if n in graph:
                visit(n, trail + [m])
        state[m] = "done"

    for m in graph:
        if m != "__init__":
            visit(m, [])
