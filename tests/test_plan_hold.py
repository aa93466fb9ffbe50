"""The planner's step (stt_rl.plan.hold): inputs held over several env steps, the coarse plan
flown at the env's dt exactly, and the plan at the env's own dt where the coarse one misses."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import envs
from stt_rl import stl
from stt_rl.plan import PlanSettings, plan_tube, system_of
from stt_rl.plan import hold as hold_mod
from stt_rl.plan.hold import Expander, expand, held, hold_of
from stt_rl.plan.lqr import FD_STEP, tvlqr
from stt_rl.plan.reference import Reference


@settings(max_examples=200, deadline=None)
@given(st.sampled_from([0.005, 0.01, 0.02, 0.025, 0.05, 0.1]), st.integers(1, 3000),
       st.sampled_from([0.0, 0.02, 0.04, 0.06, 0.1, 0.3]))
def test_the_hold_is_the_longest_dividing_the_horizon_within_the_plan_step(dt, steps, plan_step):
    k = hold_of(dt, steps, plan_step)
    assert k >= 1 and steps % k == 0
    assert k == 1 or k * dt <= plan_step + 1e-9
    # no longer hold within the plan step divides the horizon
    longer = [j for j in range(k + 1, 400) if j * dt <= plan_step + 1e-9 and steps % j == 0]
    assert not longer


def _cartpole():
    env = envs.dynamics("cartpole", horizon=1.0)
    spec = stl.spec_from_dict({"variables": ["x", "x_dot", "theta", "theta_dot"], "horizon": 1.0,
                               "formula": "G[0,1] (abs(theta) <= 0.5)",
                               "initial": {"x": [-0.1, 0.1], "x_dot": [0, 0], "theta": [-0.05, 0.05],
                                           "theta_dot": [0, 0]}})
    return env, spec, system_of(env, spec)


@pytest.mark.parametrize("k", [2, 3, 5])  # unrolled, then a loop (hold.UNROLL)
def test_a_held_step_is_k_env_steps_with_the_input_held(k):
    env, _, system = _cartpole()
    coarse = held(system, k)
    assert coarse.dt == pytest.approx(k * system.dt) and coarse.track_step is None
    assert held(system, 1) is system
    x, u = jnp.asarray([0.1, -0.2, 0.3, 0.5]), jnp.asarray([4.0])
    want = x
    for _ in range(k):
        want = env.flow(want, u)
    assert np.allclose(np.asarray(jax.jit(coarse.step)(x, u)), np.asarray(want), atol=1e-5)


@pytest.mark.parametrize("k", [2, 3])  # unrolled, then a scan (hold.UNROLL)
def test_the_expansion_flies_the_coarse_plan_at_the_env_dt(k):
    env, spec, system = _cartpole()
    T = 48  # fine steps
    coarse = held(system, k)
    rng = np.random.default_rng(k)
    Uc = rng.uniform(-8, 8, (T // k, 1)).astype(np.float32)
    xs = [system.x0]
    for u in Uc:
        xs.append(np.asarray(coarse.step(jnp.asarray(xs[-1]), jnp.asarray(u))))
    Xc = np.stack(xs)
    ref = Reference(t=np.arange(T // k + 1) * coarse.dt, states=Xc.astype(np.float64), inputs=Uc.astype(np.float64),
                    robustness=1.0, peak_input_ratio=0.5, gains=np.zeros((T // k, 1, 4), np.float32),
                    state_names=tuple(system.state_names), restart_robustness=np.ones(1))
    s = np.asarray([0.5, 1.0, 0.3, 2.0], np.float32)
    ex = Expander(system, k, T, lqr_q=1.0, lqr_r=0.1)
    fine = expand(ref, ex, s, lambda X: float(np.min(X[:, 2])))
    X, U = np.asarray(fine.states, np.float32), np.asarray(fine.inputs, np.float32)
    assert X.shape == (T + 1, 4) and U.shape == (T, 1) and np.asarray(fine.gains).shape == (T, 1, 4)
    assert np.allclose(fine.t, np.arange(T + 1) * system.dt)
    assert np.allclose(X[::k], Xc, atol=1e-5)                       # on the plan at its own times
    assert np.array_equal(U, np.repeat(Uc, k, 0))                   # each input held k steps
    nxt = np.asarray(jax.vmap(env.flow)(jnp.asarray(X[:-1]), jnp.asarray(U)))
    assert np.abs(nxt - X[1:]).max() < 1e-4                         # a trajectory of the env's own step
    ul = system.input_scale()
    K = tvlqr(system.step, jnp.asarray(X), jnp.asarray(U), jnp.diag(1.0 / jnp.asarray(s) ** 2),
              jnp.asarray(0.1 * np.diag(1.0 / ul ** 2), jnp.float32), FD_STEP * s, FD_STEP * ul)
    K = np.asarray(K)  # the planner's TVLQR at dt (float32 differences and Riccati steps: to 1e-3 of the largest gain)
    assert np.abs(np.asarray(fine.gains) - K).max() <= 1e-3 * np.abs(K).max()
    assert fine.robustness == pytest.approx(float(np.min(X[:, 2])))  # judged on the fine states
    assert expand(ref, None, s, None) is ref


def test_a_coarse_plan_that_misses_is_planned_again_at_the_env_dt(monkeypatch, capsys):
    env, spec, _ = _cartpole()
    real = hold_mod.expand

    def missing(ref, expander, scales, robustness):  # every coarse plan misses at the env's dt
        out = real(ref, expander, scales, robustness)
        return out if expander is None else out._replace(robustness=-1.0)

    monkeypatch.setattr("stt_rl.plan.expand", missing)
    fast = PlanSettings(restarts=1, samples=32, mppi_iterations=1, refine_iterations=5, stride=0.3, retries=0,
                        replan=0, free_restarts=0, repolish=0)
    tube = plan_tube(spec, env, shape="rect", settings=fast)
    assert tube.margin > 0 and tube.meta["plan"]["step_s"] == pytest.approx(env.dt)
    assert ("note: planned with a 0.04 s step, no plan met the spec (best robustness -1); planning again at the "
            "env's dt") in capsys.readouterr().err
    monkeypatch.setattr("stt_rl.plan.expand", real)
    tube = plan_tube(spec, env, shape="rect", settings=fast)
    assert tube.meta["plan"]["step_s"] == pytest.approx(0.04)
    assert tube.meta["plan"]["settings"]["plan_step"] == pytest.approx(0.04)


def test_a_retry_after_an_uncertified_tube_keeps_the_plan_step(monkeypatch, capsys):
    import stt_rl.plan as plan_pkg

    env, spec, _ = _cartpole()
    real, calls = plan_pkg.tube_around, []

    def first_fails(*a, **k):  # no tube certifies around the first plan: the retry from another seed
        calls.append(1)
        if len(calls) == 1:
            raise ValueError("no certified tube (a test)")
        return real(*a, **k)

    monkeypatch.setattr("stt_rl.plan.tube_around", first_fails)
    fast = PlanSettings(restarts=1, samples=32, mppi_iterations=1, refine_iterations=5, stride=0.3, retries=1,
                        replan=0, free_restarts=0, repolish=0)
    tube = plan_tube(spec, env, shape="rect", settings=fast)
    assert len(calls) == 2 and "planning again from seed 100" in capsys.readouterr().err
    assert tube.meta["plan"]["step_s"] == pytest.approx(0.04)
