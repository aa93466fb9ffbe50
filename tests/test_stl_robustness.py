"""Robustness against a brute-force reference that follows the recursive definitions literally;
printer/parser round trip and negation normal form on random formulas."""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, strategies as st

from stt_rl.stl import (
    Abs, Always, And, Ball, Box, Eventually, FALSE, Implies, InRegion, Linear, Not, Or, Release,
    TRUE, Until, nnf, parse, robustness, robustness_trace, samples_needed, satisfied, var, G, F,
    U, R, inside, box, ball, is_atom, subformulas,
)

NAMES = ("x", "y", "z")
REGIONS = {
    "B1": Box((("x", -0.5, 0.5), ("y", -1.0, 0.25))),
    "B2": Box((("z", 0.0, 2.0),)),
    "C1": Ball((("x", 0.2), ("z", -0.3)), 0.8),
}


# ----------------------------------------------------------------------------- reference

def _covered(k, j, a, b, dt):
    """Sample j lies in [t_k + a, t_k + b], with the documented tolerance 1e-9*dt."""
    d = (j - k) * dt
    return a - 1e-9 * dt <= d <= b + 1e-9 * dt


def ref_trace(f, X, dt, until):
    """Plain-loop robustness at every sample of a single signal X [T, n] (float64)."""
    T = X.shape[0]
    idx = {n: i for i, n in enumerate(NAMES)}
    memo = {}

    def rho(g, k):
        key = (g, k)
        if key in memo:
            return memo[key]
        v = _rho(g, k)
        memo[key] = v
        return v

    def lin(terms, k):
        return sum(c * X[k, idx[n]] for n, c in terms)

    def _rho(g, k):
        if g == TRUE:
            return math.inf
        if g == FALSE:
            return -math.inf
        if isinstance(g, Linear):
            v = lin(g.terms, k)
            return v - g.bound if g.op in (">=", ">") else g.bound - v
        if isinstance(g, Abs):
            v = abs(lin(g.terms, k) + g.offset)
            return v - g.bound if g.op in (">=", ">") else g.bound - v
        if isinstance(g, InRegion):
            r = g.region
            if isinstance(r, Box):
                return min(min(X[k, idx[n]] - lo, hi - X[k, idx[n]]) for n, lo, hi in r.bounds)
            return r.radius - math.sqrt(sum((X[k, idx[n]] - c) ** 2 for n, c in r.center))
        if isinstance(g, Not):
            return -rho(g.arg, k)
        if isinstance(g, And):
            return min(rho(a, k) for a in g.args)
        if isinstance(g, Or):
            return max(rho(a, k) for a in g.args)
        if isinstance(g, Implies):
            return max(-rho(g.lhs, k), rho(g.rhs, k))
        if isinstance(g, Eventually):
            return max([rho(g.arg, j) for j in range(T) if _covered(k, j, g.a, g.b, dt)],
                       default=-math.inf)
        if isinstance(g, Always):
            return min([rho(g.arg, j) for j in range(T) if _covered(k, j, g.a, g.b, dt)],
                       default=math.inf)
        if isinstance(g, (Until, Release)):
            s = -1.0 if isinstance(g, Release) else 1.0  # R = !(!l U !r)
            best = -math.inf
            for j in range(T):
                if not _covered(k, j, g.a, g.b, dt):
                    continue
                v = s * rho(g.rhs, j)
                for i in range(T):
                    if until == "paper":
                        # phi1 on [t+a, t1]
                        inside_ = (i - k) * dt >= g.a - 1e-9 * dt and i <= j
                    else:
                        # phi1 on [t, t1)
                        inside_ = k <= i < j
                    if inside_:
                        v = min(v, s * rho(g.lhs, i))
                best = max(best, v)
            return s * best
        raise TypeError(g)

    return np.array([rho(f, k) for k in range(T)])


# ----------------------------------------------------------------------------- strategies

ST_A = st.sampled_from([0.0, 0.0, 0.1, 0.2, 0.3, 0.5, 1.0])
ST_W = st.sampled_from([0.0, 0.1, 0.2, 0.3, 0.4, 0.7, 1.0])
ST_DT = st.sampled_from([0.1, 0.2, 0.25, 0.3, 0.5])
coef = st.sampled_from([-2.0, -1.0, -0.5, 0.5, 1.0, 1.5, 3.0])
bound = st.sampled_from([-1.0, -0.25, 0.0, 0.3, 1.0])
ops = st.sampled_from([">=", ">", "<=", "<"])
terms = st.lists(st.tuples(st.sampled_from(NAMES), coef), min_size=1, max_size=3)

atoms = st.one_of(
    st.builds(Linear, terms, ops, bound),
    st.builds(Abs, terms, bound, ops, bound),
    st.sampled_from([InRegion(n, r) for n, r in REGIONS.items()]),
    st.sampled_from([TRUE, FALSE]),
)


def _interval(draw_a, draw_w):
    return st.tuples(draw_a, draw_w).map(lambda t: (t[0], round(t[0] + t[1], 10)))


def _extend(children):
    iv = _interval(ST_A, ST_W)
    return st.one_of(
        st.builds(Not, children),
        st.builds(lambda xs: And(tuple(xs)), st.lists(children, min_size=2, max_size=3)),
        st.builds(lambda xs: Or(tuple(xs)), st.lists(children, min_size=2, max_size=3)),
        st.builds(Implies, children, children),
        st.builds(lambda i, c: Always(i[0], i[1], c), iv, children),
        st.builds(lambda i, c: Eventually(i[0], i[1], c), iv, children),
        st.builds(lambda i, l, r: Until(i[0], i[1], l, r), iv, children, children),
        st.builds(lambda i, l, r: Release(i[0], i[1], l, r), iv, children, children),
    )


def _depth(f):
    return 1 + max((_depth(c) for c in f.children), default=0)


formulas = st.recursive(atoms, _extend, max_leaves=8).filter(lambda f: _depth(f) <= 5)


def _signal(seed, T, batch=()):
    rng = np.random.default_rng(seed)
    return rng.normal(0.0, 1.0, size=batch + (T, len(NAMES)))


# ----------------------------------------------------------------------------- properties

@given(f=formulas, dt=ST_DT, extra=st.integers(0, 3), seed=st.integers(0, 2**31 - 1),
       until=st.sampled_from(["paper", "standard"]))
def test_matches_reference(f, dt, extra, seed, until):
    T = samples_needed(f, dt) + extra
    X = _signal(seed, T)
    ref = ref_trace(f, X, dt, until)
    got = np.asarray(robustness_trace(f, X.astype(np.float32), dt, variables=NAMES, until=until,
                                      jit=False))
    np.testing.assert_allclose(got, ref, rtol=1e-5, atol=1e-5)
    r0 = float(robustness(f, X.astype(np.float32), dt, variables=NAMES, until=until, jit=False))
    np.testing.assert_allclose(r0, ref[0], rtol=1e-5, atol=1e-5)


@given(f=formulas)
def test_print_parse_round_trip(f):
    text = str(f)
    assert parse(text, variables=NAMES, regions=REGIONS) == f
    # and the word forms are the same operators
    words = (text.replace("!", " not ").replace("&", " and ").replace("|", " or ")
             .replace("->", " implies ").replace("G[", "always[").replace("F[", "eventually[")
             .replace("U[", "until[").replace("R[", "release["))
    assert parse(words, variables=NAMES, regions=REGIONS) == f


@given(f=formulas, dt=ST_DT, seed=st.integers(0, 2**31 - 1),
       until=st.sampled_from(["paper", "standard"]))
def test_nnf_keeps_robustness(f, dt, seed, until):
    g = nnf(f)
    for node in subformulas(g):
        assert not isinstance(node, Implies)
        if isinstance(node, Not):
            assert is_atom(node.arg)
    X = _signal(seed, samples_needed(f, dt) + 2).astype(np.float32)
    a = robustness_trace(f, X, dt, variables=NAMES, until=until, jit=False)
    b = robustness_trace(g, X, dt, variables=NAMES, until=until, jit=False)
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-6, atol=1e-6)
    assert nnf(~f) == nnf(Not(g))
    assert g.horizon == f.horizon


# ----------------------------------------------------------------------------- hand-checked cases

def test_until_conventions_differ_on_the_boundary():
    """phi1 at t+a..t1 (paper) vs t..t1-1 (standard)."""
    x, y = var("x"), var("y")
    f = U(2, 3, x >= 0, y >= 0)
    X = np.zeros((5, 3), np.float32)
    X[:, 0] = [-1, -1, 5, 5, 5]   # phi1 fails before t = 2, holds after
    X[:, 1] = [-9, -9, 2, -9, -9]  # phi2 only at t1 = 2
    kw = dict(variables=NAMES, jit=False)
    assert float(robustness(f, X, 1.0, until="paper", **kw)) == 2.0  # min(rho2(2), rho1(2))
    assert float(robustness(f, X, 1.0, until="standard", **kw)) == -1.0  # phi1 must hold at 0, 1
    # paper needs phi1 at t1 itself: with rho1(2) = 0.5 the value drops to 0.5
    X[2, 0] = 0.5
    assert float(robustness(f, X, 1.0, until="paper", **kw)) == 0.5
    assert float(robustness(f, X, 1.0, until="standard", **kw)) == -1.0


def test_release_is_dual_of_until():
    x, y = var("x"), var("y")
    X = _signal(3, 12).astype(np.float32)
    for until in ("paper", "standard"):
        a = robustness(R(0.1, 0.4, x >= 0, y <= 0.2), X, 0.1, variables=NAMES, until=until)
        b = -robustness(U(0.1, 0.4, ~(x >= 0), ~(y <= 0.2)), X, 0.1, variables=NAMES, until=until)
        assert float(a) == pytest.approx(float(b))


def test_sampling_tolerance_and_empty_windows():
    x = var("x")
    X = np.arange(10, dtype=np.float32)[:, None] * np.array([[1.0, 0.0, 0.0]], np.float32)
    kw = dict(variables=NAMES, jit=False)
    # [0.3, 0.7] at dt = 0.1 covers samples 3..7 even though 0.3/0.1 is not exactly 3
    assert float(robustness(F(0.3, 0.7, x >= 0), X, 0.1, **kw)) == 7.0
    assert float(robustness(G(0.3, 0.7, x >= 0), X, 0.1, **kw)) == 3.0
    # an interval with no sample in it: F is -inf, G is +inf
    assert float(robustness(F(0.31, 0.39, x >= 0), X, 0.1, **kw)) == -np.inf
    assert float(robustness(G(0.31, 0.39, x >= 0), X, 0.1, **kw)) == np.inf
    assert samples_needed(G(0, 0.7, x >= 0), 0.1) == 8


def test_short_signal_error_says_how_many():
    f = G(0, 35, var("x") >= 0)
    X = np.zeros((300, 3), np.float32)
    with pytest.raises(ValueError, match=r"needs 351: 51 sample\(s\) missing"):
        robustness(f, X, 0.1, variables=NAMES)


@given(f=formulas, dt=ST_DT, extra=st.integers(0, 3), seed=st.integers(0, 2**31 - 1),
       until=st.sampled_from(["paper", "standard"]))
def test_numpy_backend_is_the_jax_monitor(f, dt, extra, seed, until):
    """backend="numpy" (the planner's and tubes.verify's host-side judgements, nothing compiled):
    the reference semantics, and bit for bit the JAX monitor's values (min, max, negation and the
    same float32 arithmetic)."""
    T = samples_needed(f, dt) + extra
    X = _signal(seed, T, batch=(2,)).astype(np.float32)
    got = robustness_trace(f, X, dt, variables=NAMES, until=until, backend="numpy")
    assert isinstance(got, np.ndarray) and got.dtype == np.float32 and got.shape == (2, T)
    np.testing.assert_allclose(got[0], ref_trace(f, X[0], dt, until), rtol=1e-5, atol=1e-5)
    jx = np.asarray(robustness_trace(f, X, dt, variables=NAMES, until=until, jit=False))
    np.testing.assert_array_equal(got, jx)
    r0 = robustness(f, X.astype(np.float64), dt, variables=NAMES, until=until, backend="numpy")
    assert r0.dtype == np.float32 and r0.shape == (2,)
    np.testing.assert_array_equal(r0, got[:, 0])


def test_missing_variable_and_bad_args():
    f = var("w") >= 0
    with pytest.raises(ValueError, match="variable\\(s\\) w"):
        robustness(f, np.zeros((3, 3)), 0.1, variables=NAMES)
    with pytest.raises(ValueError, match="3 components"):
        robustness(var("x") >= 0, np.zeros((3, 3)), 0.1, variables=("x", "y"))
    with pytest.raises(ValueError, match="until must be one of"):
        robustness(var("x") >= 0, np.zeros((3, 3)), 0.1, variables=NAMES, until="strict")
    with pytest.raises(TypeError, match="variables="):
        robustness(var("x") >= 0, np.zeros((3, 3)), 0.1)
    with pytest.raises(ValueError, match="backend must be one of"):
        robustness(var("x") >= 0, np.zeros((3, 3)), 0.1, variables=NAMES, backend="torch")
    with pytest.raises(ValueError, match="variable\\(s\\) w"):
        robustness(f, np.zeros((3, 3)), 0.1, variables=NAMES, backend="numpy")


def test_batch_jit_vmap_grad():
    x, y = var("x"), var("y")
    f = F(0, 0.5, G(0, 0.3, x >= 0) & U(0, 0.4, y >= -1, inside("C1", REGIONS["C1"])))
    X = jnp.asarray(_signal(7, 20, batch=(2, 3)), jnp.float32)
    r = robustness(f, X, 0.1, variables=NAMES)
    assert r.shape == (2, 3) and r.dtype == jnp.float32
    assert robustness_trace(f, X, 0.1, variables=NAMES).shape == (2, 3, 20)
    v = jax.vmap(lambda s: robustness(f, s, 0.1, variables=NAMES))(X.reshape(6, 20, 3))
    np.testing.assert_allclose(np.asarray(v), np.asarray(r).reshape(6), rtol=1e-6)
    j = jax.jit(lambda s: robustness(f, s, 0.1, variables=NAMES))(X)
    np.testing.assert_allclose(np.asarray(j), np.asarray(r), rtol=1e-6)
    g = jax.grad(lambda s: robustness(f, s, 0.1, variables=NAMES).sum())(X)
    assert np.all(np.isfinite(np.asarray(g))) and np.any(np.asarray(g) != 0)
    assert satisfied(f, X, 0.1, variables=NAMES).dtype == jnp.bool_
    # the ball's gradient stays finite at its centre
    c = jnp.asarray([[0.2, 0.0, -0.3]], jnp.float32)
    gc = jax.grad(lambda s: robustness(inside("C1", REGIONS["C1"]), s, 0.1, variables=NAMES))(c)
    assert np.all(np.isfinite(np.asarray(gc)))


def test_float64_when_enabled_locally():
    ctx = jax.enable_x64 if hasattr(jax, "enable_x64") else jax.experimental.enable_x64
    with ctx(True):
        X = np.random.default_rng(0).normal(size=(12, 3))
        f = G(0, 1, var("x") <= 10)
        r = robustness(f, jnp.asarray(X, jnp.float64), 0.1, variables=NAMES, jit=False)
        assert r.dtype == jnp.float64
        assert float(r) == pytest.approx(10 - X[:11, 0].max(), abs=1e-12)


@given(f=formulas, dt=ST_DT, extra=st.integers(0, 3), seed=st.integers(0, 2**31 - 1),
       until=st.sampled_from(["paper", "standard"]))
def test_planner_evaluator_at_temperature_zero_is_the_monitor(f, dt, extra, seed, until):
    """The planner's evaluator (``plan.smooth``) shares the monitor's operand windows (each operand
    read only from its operator's a on): at temperature 0 it is the monitor, and with a small one
    it is within the soft reductions' bound."""
    from stt_rl.plan.smooth import soft_robustness

    T = samples_needed(f, dt) + extra
    X = _signal(seed, T).astype(np.float32)
    ref = ref_trace(f, X, dt, until)[0]
    hard = float(soft_robustness(f, X, dt, NAMES, 0.0, until))
    np.testing.assert_allclose(hard, ref, rtol=1e-5, atol=1e-5)
    if np.isfinite(ref):
        # each soft min/max is within tau log(terms) of the hard one (an until nests two), and the
        # operators are 1-Lipschitz, so the errors add up over the tree's nodes
        soft = float(soft_robustness(f, X, dt, NAMES, 1e-3, until))
        assert abs(soft - ref) <= 1e-3 * 2 * _nodes(f) * np.log(T + 3) + 1e-4


def _nodes(f):
    return 1 + sum(_nodes(c) for c in f.children)


@given(f=formulas, dt=ST_DT, seed=st.integers(0, 2**31 - 1), until=st.sampled_from(["paper", "standard"]))
def test_a_constant_formula_has_infinite_robustness_on_every_signal(f, dt, seed, until):
    # constant_value folds true/false: where it says True (False) the reference semantics must give
    # +inf (-inf) at t = 0 on any signal; where it says None nothing is claimed.
    from stt_rl.stl.constant import constant_value
    v = constant_value(f)
    if v is None:
        return
    T = samples_needed(f, dt)
    for s in range(3):
        ref = ref_trace(f, _signal(seed + s, T), dt, until)
        assert ref[0] == (np.inf if v else -np.inf), (str(f), v, ref[0])
