"""The dynamics-aware planner (stt_rl.plan): smooth robustness against the monitor, references
that the system can fly within its input fraction, certified tubes around them, and the clear
error for a spec that the system cannot meet within its limits."""
import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import envs
from stt_rl import stl, tubes
from stt_rl.plan import PlanInfeasibleError, PlanSettings, plan_tube, system_of
from stt_rl.plan.smooth import soft_robustness
from stt_rl.stl.formula import nnf

# Small planner settings: the tests check behaviour, not margins.
FAST = PlanSettings(restarts=1, samples=64, mppi_iterations=2, refine_iterations=15, stride=0.3)

FORMULAS = [
    "G[0,1] (x >= 0.2) & F[0.5,2] (y <= 0.5)",
    "(x >= 0.1) U[0,2] (y >= 0.6)",
    "(x >= 0.1) R[0.3,1.5] (y <= 0.8)",
    "F[0,1] G[0,0.5] (x - y >= 0) | G[0,2] (abs(y) <= 0.9)",
]


@settings(max_examples=25, deadline=None)
@given(st.sampled_from(FORMULAS), st.sampled_from(["paper", "standard"]),
       st.integers(0, 2 ** 31 - 1))
def test_soft_robustness_tends_to_the_monitor(text, until, seed):
    f = stl.parse(text, variables=("x", "y"))
    x = np.random.default_rng(seed).uniform(-1, 1, (4, 40, 2)).astype(np.float32)
    hard = np.asarray(stl.robustness(f, x, 0.1, variables=("x", "y"), until=until))
    soft = np.asarray(soft_robustness(nnf(f), x, 0.1, ("x", "y"), 1e-4, until))
    assert np.allclose(soft, hard, atol=2e-3)


def test_soft_robustness_known_prefix_is_the_spec_so_far():
    f = nnf(stl.parse("G[0,2] (x >= 0) & F[3,4] (x >= 5)", variables=("x",)))
    x = np.zeros((41, 1), np.float32) + 1.0
    # Up to 2 s only the G part is decided (the F part is optimistic): robustness 1.
    so_far = float(soft_robustness(f, x, 0.1, ("x",), 1e-4, known=20, big=100.0))
    assert so_far == pytest.approx(1.0, abs=1e-3)
    whole = float(soft_robustness(f, x, 0.1, ("x",), 1e-4))
    assert whole == pytest.approx(-4.0, abs=1e-3)
    g = jax.grad(lambda z: soft_robustness(f, z, 0.1, ("x",), 0.1, known=20, big=100.0))(jnp.asarray(x))
    assert np.all(np.isfinite(np.asarray(g)))


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 40), st.integers(0, 40), st.integers(0, 2 ** 31 - 1))
def test_soft_robustness_window_alone_is_the_spec_on_that_window(since, length, seed):
    # since..known: the literals outside score `big` (past and future optimistic); against a
    # direct evaluation of G[0,1](x >= 0) & F[0.5,2](y <= 0.5) on the masked literal values.
    known = min(since + length, 40)
    f = nnf(stl.parse("G[0,1] (x >= 0) & F[0.5,2] (y <= 0.5)", variables=("x", "y")))
    x = np.random.default_rng(seed).uniform(-1, 1, (41, 2)).astype(np.float32)
    big = 100.0
    k = np.arange(41)
    inside = (k >= since) & (k <= known)
    a = np.where(inside, x[:, 0], big)
    b = np.where(inside, 0.5 - x[:, 1], big)
    want = min(a[:11].min(), b[5:21].max())
    got = float(soft_robustness(f, x, 0.1, ("x", "y"), 0.0, known=known, big=big, since=since))
    assert got == pytest.approx(want, abs=1e-6)


def _spec(text, variables, horizon, initial, regions=None):
    return stl.spec_from_dict({"variables": list(variables), "horizon": horizon, "formula": text,
                               "regions": regions or {}, "initial": initial})


def _check(tube, spec, env, fraction):
    ref = tube.meta["reference"]
    assert tube.margin > 0
    # planned on the host's CPU (stt_rl.xla.on_host), handed back on the default device
    assert all(c.devices() == {jax.devices()[0]} for c in tube.coefs)
    assert tubes.verify(tube, spec) == pytest.approx(tube.margin, abs=1e-6)
    X = np.asarray(ref["states"], np.float32)
    U = np.asarray(ref["inputs"], np.float32)
    assert ref["robustness"] > 0 and ref["peak_input_ratio"] <= fraction + 1e-4
    # The reference is a true trajectory of the env's own step from the initial set's centre.
    sysm = system_of(env, spec)
    assert np.allclose(X[0], sysm.x0, atol=1e-6)
    nxt = np.asarray(jax.vmap(env.flow)(jnp.asarray(X[:-1]), jnp.asarray(U)))
    assert np.abs(nxt - X[1:]).max() < 1e-3 * max(1.0, float(np.abs(X).max()))
    names = env.state_names
    idx = [names.index(v) for v in spec.variables]
    assert float(stl.robustness(spec, X[:, idx], env.dt)) == pytest.approx(ref["robustness"], abs=1e-4)
    # The tube holds the reference and the whole initial set at t = 0.
    lo, hi = tube.at_np(np.asarray(ref["t"]))
    tv = [names.index(v) for v in tube.variables]
    if tube.shape == "rect":
        assert np.all(X[:, tv] >= lo - 1e-4) and np.all(X[:, tv] <= hi + 1e-4)
        ilo = np.asarray([spec.initial[v][0] for v in tube.variables])
        ihi = np.asarray([spec.initial[v][1] for v in tube.variables])
        assert np.all(lo[0] <= ilo + 1e-5) and np.all(hi[0] >= ihi - 1e-5)
    else:
        assert np.all(np.linalg.norm(X[:, tv] - lo, axis=-1) <= hi + 1e-4)


def test_turtlebot_reach_avoid_within_limits():
    spec = _spec("G[0,3] !in(O) & F[2,3] in(G)", ("x", "y", "theta"), 3.0,
                 {"x": [0, 0.4], "y": [0, 0.4], "theta": [-0.2, 0.2]},
                 {"O": {"x": [1.5, 2.5], "y": [-1, 1.2]}, "G": {"x": [4, 5], "y": [-0.5, 0.5]}})
    env = envs.dynamics("turtlebot", horizon=3.0)
    tube = plan_tube(spec, env, shape="ball", settings=FAST)
    _check(tube, spec, env, FAST.input_fraction)


def test_spacecraft_spin_up_within_the_torque_ball():
    # w3 from ~0.5 to >= 2 rad/s in 2 s needs ~75-100 N m on J3 = 100 kg m^2: inside the ball.
    spec = _spec("F[1.5,2] (w3 >= 2.0) & G[0,2] (abs(w1) <= 0.5)", ("w1", "w2", "w3"), 2.0,
                 {"w1": [0, 0.1], "w2": [0, 0.1], "w3": [0.4, 0.6]})
    env = envs.dynamics("spacecraft", horizon=2.0)
    tube = plan_tube(spec, env, shape="rect", settings=FAST)
    _check(tube, spec, env, FAST.input_fraction)


def test_cartpole_upright_move_within_the_force_limit():
    spec = _spec("G[0,2] (abs(theta) <= 0.3) & F[1.5,2] (x >= 0.5)", ("x", "x_dot", "theta", "theta_dot"),
                 2.0, {"x": [-0.05, 0.05], "x_dot": [0, 0], "theta": [-0.02, 0.02], "theta_dot": [0, 0]})
    env = envs.dynamics("cartpole", horizon=2.0)
    tube = plan_tube(spec, env, shape="rect", settings=FAST)
    _check(tube, spec, env, FAST.input_fraction)


def test_a_spec_beyond_the_input_limits_names_what_was_not_met():
    # w3 from 0.5 to 8 rad/s in 1 s needs 750 N m on J3 = 100 kg m^2 alone: beyond 85% of 700.
    spec = _spec("F[0.9,1] (w3 >= 8.0)", ("w1", "w2", "w3"), 1.0,
                 {"w1": [0, 0.1], "w2": [0, 0.1], "w3": [0.4, 0.6]})
    env = envs.dynamics("spacecraft", horizon=1.0)
    with pytest.raises(PlanInfeasibleError) as e:
        plan_tube(spec, env, shape="rect", settings=FAST)
    msg = str(e.value)
    assert "F[0.9,1]" in msg and "window [0.9, 1] s" in msg and "best robustness" in msg
    assert e.value.best < 0 and e.value.culprits
    assert math.isfinite(e.value.best)


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 2 ** 31 - 1))
def test_central_difference_jacobians_match_autodiff(seed):
    from stt_rl.plan.lqr import FD_STEP, jacobians
    env = envs.dynamics("cartpole", horizon=1.0)
    rng = np.random.default_rng(seed)
    X = jnp.asarray(rng.uniform(-2, 2, (6, 4)), jnp.float32)
    U = jnp.asarray(rng.uniform(-15, 15, (5, 1)), jnp.float32)
    A, B = jacobians(env.flow, X, U, np.full(4, FD_STEP), np.full(1, FD_STEP * 20))
    Ar, Br = jax.vmap(jax.jacfwd(env.flow, (0, 1)))(X[:-1], U)
    assert np.allclose(A, Ar, atol=2e-4) and np.allclose(B, Br, atol=2e-5)


@settings(max_examples=10, deadline=None)
@given(st.integers(2, 40), st.sampled_from([1, 2]), st.integers(0, 2 ** 31 - 1))
def test_banded_least_squares_is_lstsq(segments, per_span, seed):
    from stt_rl.plan.funnel import _LeastSquares
    from stt_rl.tubes.basis import Basis
    basis = Basis("bspline", 3, segments, 2.0)
    t = np.linspace(0.0, 2.0, per_span * segments + 1)  # fewer samples than coefficients for 1
    y = np.random.default_rng(seed).normal(size=(len(t), 2))
    want = np.linalg.lstsq(basis.design(t), y, rcond=None)[0]
    assert np.allclose(_LeastSquares(basis, t).fit(y), want, atol=1e-9)


@settings(max_examples=10, deadline=None)
@given(st.integers(2, 40), st.integers(0, 2 ** 31 - 1))
def test_weighted_least_squares_is_lstsq_of_the_weighted_rows(segments, seed):
    from stt_rl.plan.funnel import _LeastSquares
    from stt_rl.tubes.basis import Basis
    basis = Basis("bspline", 3, segments, 2.0)
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 2.0, 2 * segments + 1)
    y, w = rng.normal(size=(len(t), 2)), rng.uniform(1e-3, 1.0, len(t))
    want = np.linalg.lstsq(basis.design(t) * np.sqrt(w)[:, None], y * np.sqrt(w)[:, None], rcond=None)[0]
    assert np.allclose(_LeastSquares(basis, t, w).fit(y), want, atol=1e-7)


def test_a_sharp_reversal_at_its_threshold_gets_a_centre_through_the_samples():
    """tube_around on a spacecraft reference that meets F[0,0.7] (w3 >= peak - 0.012) only at
    its bang-bang reversal (held-out sc_yaw_reversal_near_limit, a single initial state): the
    least-squares centre, fitted to the samples and their midpoints, undershoots the corner and
    its box misses the threshold (the envelope alone left -0.056 there); the centre through the
    samples (funnel.SHARP_MIDPOINTS) certifies, and verify agrees."""
    from stt_rl.plan import funnel
    from stt_rl.plan.reference import Reference
    from stt_rl.plan.system import system_of
    from stt_rl.tubes import verify
    env = envs.dynamics("spacecraft", horizon=1.5)
    zero = {"w1": [0, 0], "w2": [0, 0], "w3": [0, 0]}
    sys_ = system_of(env, _spec("G[0,1.5] (abs(w1) <= 0.1)", ("w1", "w2", "w3"), 1.5, zero))
    T = int(round(1.5 / sys_.dt))
    u = np.zeros((T, 3), np.float32)
    u[:6, 2], u[6:, 2] = 595.0, -595.0  # 85% of 700 N m about the 100 kg m^2 axis, reversed at 0.6 s
    x = [np.zeros(3, np.float32)]
    for k in range(T):
        x.append(np.asarray(sys_.step(jnp.asarray(x[-1]), jnp.asarray(u[k])), np.float32))
    x = np.stack(x)
    peak = float(x[:, 2].max())
    spec = _spec(f"F[0,0.7] (w3 >= {peak - 0.012:.6f}) & G[0,1.5] (abs(w1) <= 0.1)", ("w1", "w2", "w3"), 1.5, zero)
    t = np.arange(T + 1) * sys_.dt
    rho = float(np.asarray(stl.robustness(spec.formula, x[None], sys_.dt, variables=spec.variables))[0])
    ref = Reference(t, x, u, rho, 0.85, np.zeros((T, 3, 3), np.float32), sys_.state_names, np.asarray([rho]))
    basis = funnel.Basis("bspline", 3, T, 1.5)
    tf = np.sort(np.concatenate([t, 0.5 * (t[1:] + t[:-1])]))
    xf = np.stack([np.interp(tf, t, x[:, j]) for j in range(3)], -1)
    fitted = basis.design(t) @ funnel._LeastSquares(basis, tf).fit(xf)
    assert abs(fitted[6, 2] - x[6, 2]) > 0.006  # the plain fit misses the corner by half the margin
    tube = funnel.tube_around(ref, spec, sys_, shape="rect", variables=("w1", "w2", "w3"))
    assert tube.margin > 0 and float(verify(tube, spec, dt=sys_.dt)) >= tube.margin - 1e-6


@settings(max_examples=15, deadline=None)
@given(st.integers(4, 60), st.integers(0, 2 ** 31 - 1), st.floats(0.1, 5.0))
def test_spline_above_a_target_stays_under_its_local_maximum(segments, seed, jump):
    """funnel._Above: on the fine grid the curve is on or above the (interpolated) target; no
    coefficient exceeds the target's maximum over its basis function's support, so a jump at
    t = 0 (the funnel of a wide initial set) is not overshot: the curve starts at the target's
    value; and past the start's LP, where the lifted least-squares fit stays under that cap, the
    coefficients are that fit lifted locally (checked against the fit itself, point by point)."""
    from stt_rl.plan.funnel import START_COEFS, _Above, _LeastSquares
    from stt_rl.tubes.basis import Basis
    basis = Basis("bspline", 3, segments, 2.0)
    t = np.linspace(0.0, 2.0, segments + 1)
    rng = np.random.default_rng(seed)
    target = np.abs(rng.normal(size=(len(t), 2))) * 0.1
    target[0] += jump
    above = _Above(basis, t)
    c = above(target)
    tf = np.linspace(0.0, 2.0, 10 * segments + 1)
    B = basis.design(tf)
    want = np.stack([np.interp(tf, t, target[:, j]) for j in range(2)], -1)
    assert np.all(B @ c >= want - 1e-9)
    cap = np.stack([want[B[:, j] > 0].max(0) for j in range(c.shape[0])])
    assert np.all(c <= cap + 2e-6)
    assert np.allclose(B[0] @ c, target[0], atol=1e-5)  # the jump's value, not above it
    base = _LeastSquares(basis, t).fit(target)
    short = np.maximum(want - B @ base, 0.0)
    lifted = base + np.stack([short[B[:, j] > 0].max(0) for j in range(c.shape[0])])
    for j in range(START_COEFS, c.shape[0]):
        near = slice(max(0, j - 3), j + 4)  # every coefficient that shares a point with j's
        if np.all(lifted[near] <= cap[near]):
            assert np.allclose(c[j], lifted[j] + 1e-6, atol=1e-9)


def test_tube_ranges_reach_the_thresholds_of_atoms_of_several_variables():
    """tubes.settings.variable_ranges: w1 + w2 >= 1 from an initial set near 0 must let each of
    w1, w2 reach 1 (with the other at 0); unranged, the MILP held both at the initial set and
    called the spec infeasible."""
    from stt_rl.tubes.settings import variable_ranges
    f = stl.parse("F[2,8] (w1 + w2 >= 1) & G[0,8] abs(w1 - 2 * w3 + 0.5) <= 3")
    init = {"w1": (-0.1, 0.1), "w2": (-0.1, 0.1), "w3": (-0.1, 0.1)}
    r = variable_ranges(f, ("w1", "w2", "w3"), init, None)
    for v in ("w1", "w2"):
        assert r[v][0] <= -0.1 and r[v][1] >= 1.0
    # |w1 - 2 w3 + 0.5| <= 3: w1 reaches 2.5 and -3.5 with w3 = 0, w3 reaches 1.75 and -1.25 with w1 = 0
    assert r["w1"][0] <= -3.5 and r["w1"][1] >= 2.5
    assert r["w3"][0] <= -1.25 and r["w3"][1] >= 1.75
    tube = tubes.synthesize(stl.Spec(("w1", "w2", "w3"), 10.0, stl.parse("F[2,8] (w1 + w2 >= 1)"), initial=init),
                            dt=0.1)
    assert tube.margin > 0


@settings(max_examples=40, deadline=None)
@given(m=st.integers(1, 4), k=st.integers(1, 5), seed=st.integers(0, 2**31 - 1))
def test_spd_solve_is_numpys_solve(m, k, seed):
    """lqr.spd_solve (the Riccati steps' unrolled Cholesky) against numpy's solve, on random
    well-conditioned SPD matrices, for a vector and a matrix right-hand side."""
    from stt_rl.plan.lqr import spd_solve

    rng = np.random.default_rng(seed)
    A = rng.normal(size=(m, m))
    Q = A @ A.T + m * np.eye(m)
    R = rng.normal(size=(m, k))
    got = np.asarray(spd_solve(jnp.asarray(Q, jnp.float32), jnp.asarray(R, jnp.float32)))
    np.testing.assert_allclose(got, np.linalg.solve(Q, R), rtol=1e-4, atol=1e-5)
    v = np.asarray(spd_solve(jnp.asarray(Q, jnp.float32), jnp.asarray(R[:, 0], jnp.float32)))
    np.testing.assert_allclose(v, np.linalg.solve(Q, R[:, 0]), rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("text, reach", [
    ("G[1,17] F[0,3] (x >= 0.5)", 3.0),
    ("G[0,9] F[0,4] G[0,1] (x >= 1)", 5.0),
    ("F[3,6] G[0,2] (x >= 1) & F[0,3] (y <= 0)", 2.0),
    ("(x >= 1) U[0,5] (F[1,2] (y <= 0))", 2.0),
    ("!(F[0,6] (x >= 1)) | G[2,4] (y >= 0)", 0.0),
    ("F[0,3] (x >= 1) & (x <= 2)", 0.0),
])
def test_nested_reach_is_the_longest_nested_horizon(text, reach):
    from stt_rl.plan.reference import free_window, nested_reach
    f = stl.parse(text)
    assert nested_reach(f) == pytest.approx(reach)
    assert nested_reach(f) <= f.horizon
    w = free_window(f, PlanSettings())
    if reach + PlanSettings().stride > PlanSettings().window:
        assert w == pytest.approx(reach + PlanSettings().stride)
    else:
        assert w is None
    assert free_window(f, PlanSettings(free_restarts=0)) is None


def test_the_free_sampling_runs_only_where_a_nested_window_outreaches_the_sampler(monkeypatch):
    # Infeasible (8 rad/s within 1 s, as above) and nested: G[0,0.4] F[0,0.6]. With a 0.5 s window
    # the sampler never sees a whole 0.6 s window, so the planner samples again, free of the warm
    # start, before it reports the error.
    from stt_rl.plan import reference as R
    calls = []
    orig = R.Programs.sample

    def spy(self, seed, g, rs, pull_w, program="sample"):
        calls.append((program, float(np.sum(pull_w)), int(seed)))
        return orig(self, seed, g, rs, pull_w, program)

    monkeypatch.setattr(R.Programs, "sample", spy)
    spec = _spec("G[0,0.4] F[0,0.6] (w3 >= 8.0)", ("w1", "w2", "w3"), 1.0,
                 {"w1": [0, 0.1], "w2": [0, 0.1], "w3": [0.4, 0.6]})
    env = envs.dynamics("spacecraft", horizon=1.0)
    st_ = PlanSettings(restarts=1, samples=32, mppi_iterations=1, refine_iterations=2, track_iterations=2,
                       window=0.5, stride=0.2, free_restarts=2, retries=0)
    with pytest.raises(PlanInfeasibleError) as e:
        plan_tube(spec, env, shape="rect", settings=st_)
    assert [c[0] for c in calls] == ["sample", "free"]
    assert calls[1][1] == 0.0  # no pull towards the warm start
    # tracked, sampled, joined or not, their polishes, then 2 free plans and their 2 polishes
    assert len(e.value.reference.restart_robustness) >= 4 + 2
    calls.clear()
    with pytest.raises(PlanInfeasibleError):
        plan_tube(spec, env, shape="rect", settings=dataclasses.replace(st_, free_restarts=0))
    assert [c[0] for c in calls] == ["sample"]
    # PlanSettings.retries: where still nothing satisfies it, the sampling again from other seeds
    calls.clear()
    with pytest.raises(PlanInfeasibleError):
        plan_tube(spec, env, shape="rect", settings=dataclasses.replace(st_, free_restarts=0, retries=2))
    assert [c[0] for c in calls] == ["sample"] * 3 and len({c[2] for c in calls}) == 3
