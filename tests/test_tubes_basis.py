"""Tube type: evaluation under jit/vmap, derivatives, save/load, convex-hull bounds."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.interpolate import BSpline

from stt_rl.tubes import Basis, Tube, load
from stt_rl.tubes.basis import subdivision_matrix

BASES = [Basis("bernstein", 6, 1, 35.0), Basis("bspline", 3, 10, 20.0), Basis("bspline", 2, 7, 5.0)]


def _tube(b, shape, seed=0):
    r = np.random.default_rng(seed)
    if shape == "rect":
        lo = r.normal(size=(b.n_coef, 2))
        return Tube.from_numpy("rect", ("x", "y"), b, (lo, lo + 0.5 + r.random((b.n_coef, 2))), 0.1, {"dt": 0.1})
    return Tube.from_numpy("ball", ("x", "y"), b, (r.normal(size=(b.n_coef, 2)), 0.5 + r.random(b.n_coef)), 0.1)


@pytest.mark.parametrize("b", BASES, ids=lambda b: f"{b.kind}{b.degree}x{b.segments}")
def test_bspline_matches_scipy_and_partition_of_unity(b):
    c = np.random.default_rng(1).normal(size=b.n_coef)
    t = np.linspace(0, b.horizon, 777)
    W = b.design(t)
    np.testing.assert_allclose(W.sum(-1), 1.0, atol=1e-12)
    assert W.min() >= -1e-12
    if b.kind == "bspline":
        sp = BSpline(b.knots, c, b.degree)
        np.testing.assert_allclose(W @ c, sp(t), atol=1e-12)
        np.testing.assert_allclose(b.design_derivative(t) @ c, sp.derivative()(t), atol=1e-10)


@pytest.mark.parametrize("b", BASES, ids=lambda b: f"{b.kind}{b.degree}x{b.segments}")
def test_hull_rows_bound_the_function_in_continuous_time(b):
    r = np.random.default_rng(2)
    for _ in range(20):
        c = r.normal(size=b.n_coef)
        s, e = np.sort(r.uniform(0, b.horizon, 2))
        H = b.hull_rows(s, e, cell=b.horizon / 17)
        dense = b.design(np.linspace(s, e, 2001)) @ c
        assert (H @ c).min() <= dense.min() + 1e-12
        assert (H @ c).max() >= dense.max() - 1e-12
        np.testing.assert_allclose(H.sum(1), 1.0, atol=1e-12)   # convex combinations


def test_subdivision_is_exact():
    p, r = 5, np.random.default_rng(3)
    beta = r.normal(size=p + 1)
    u, v = 0.2, 0.7
    D = subdivision_matrix(p, u, v)
    from stt_rl.tubes.basis import bernstein_matrix
    s = np.linspace(0, 1, 50)
    np.testing.assert_allclose(bernstein_matrix(s, p) @ (D @ beta), bernstein_matrix(u + s * (v - u), p) @ beta,
                               atol=1e-12)


@pytest.mark.parametrize("shape", ["rect", "ball"])
@pytest.mark.parametrize("b", BASES[:2], ids=lambda b: b.kind)
def test_at_jit_vmap_batched_float32(b, shape):
    tube = _tube(b, shape)
    ts = jnp.linspace(-1.0, b.horizon + 1.0, 24).reshape(4, 6)
    out = tube.at(ts)
    assert all(o.dtype == jnp.float32 for o in out)
    assert out[0].shape == (4, 6, 2) and out[1].shape == ((4, 6, 2) if shape == "rect" else (4, 6))
    jitted = jax.jit(lambda tb, t: tb.at(t))(tube, ts)
    vm = jax.vmap(tube.at)(ts.ravel())
    ref = tube.at_np(np.clip(np.asarray(ts, np.float64), 0, b.horizon))
    for a, j, v, r_ in zip(out, jitted, vm, ref):
        np.testing.assert_allclose(a, r_, rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(j, a, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(v.reshape(a.shape), a, rtol=1e-6, atol=1e-6)
    s0 = tube.at(3.0)
    assert s0[0].shape == (2,)


@pytest.mark.parametrize("shape", ["rect", "ball"])
@pytest.mark.parametrize("b", BASES, ids=lambda b: f"{b.kind}{b.degree}")
def test_derivative_vs_finite_differences(b, shape):
    tube = _tube(b, shape, 4)
    t = np.linspace(0.37, b.horizon - 0.37, 31)
    h = 1e-5
    fd = [(p - m) / (2 * h) for p, m in zip(tube.at_np(t + h), tube.at_np(t - h))]
    for d_np, d_jx, f in zip(tube.derivative_np(t), tube.derivative(jnp.asarray(t)), fd):
        np.testing.assert_allclose(d_np, f, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(d_jx, f, rtol=2e-3, atol=2e-3)


def test_save_load_round_trip(tmp_path):
    for shape in ("rect", "ball"):
        tube = _tube(BASES[1], shape)
        p = tmp_path / f"{shape}.json"
        tube.save(p)
        back = load(p)
        assert back.shape == tube.shape and back.variables == tube.variables
        assert back.basis == tube.basis and back.margin == pytest.approx(tube.margin)
        assert back.meta == tube.meta
        for a, c in zip(back.coefs, tube.coefs):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(c))
        import json
        d = json.loads(p.read_text())
        assert d["schema_version"] == 1 and d["basis"]["kind"] == "bspline"


def test_load_rejects_other_schema(tmp_path):
    p = tmp_path / "x.json"
    p.write_text('{"schema": "other"}')
    with pytest.raises(ValueError, match="not a tube file"):
        load(p)


def test_tube_is_a_pytree():
    tube = _tube(BASES[1], "rect")
    leaves, tree = jax.tree_util.tree_flatten(tube)
    assert len(leaves) == 2
    t2 = jax.tree_util.tree_unflatten(tree, [x * 2 for x in leaves])
    np.testing.assert_allclose(t2.at(1.0)[0], 2 * np.asarray(tube.at(1.0)[0]), rtol=1e-6)
