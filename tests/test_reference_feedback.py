"""aids.reference_feedback: the policy's action corrects the planned reference's TVLQR tracker.

- the input sets' inverse maps (``to_action``) against ``to_physical`` (hypothesis);
- ``tracked_input`` against a plain numpy implementation of u = sat(sat(u* - K e) + u_pi);
- the wrapper in the quick start's env stack: a zero action flies the tracker (the closed loop
  ``stt_rl.plan.lqr.closed_loop`` of the planner), the default, and the config errors.
"""
import dataclasses
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from envs.aids import ReferenceFeedback, Tracker, reference_tracker, tracked_input
from envs.inputs import BallInput, BoxInput
from stt_rl import task as task_mod
from stt_rl import tubes
from stt_rl.config import ConfigError

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TUBE = os.path.join(ROOT, "tests", "data", "planned_quickstart_tube.json")  # planned, with its gains
QUICKSTART = os.path.join(ROOT, "experiments", "quickstart.toml")

floats = st.floats(-3.0, 3.0, allow_nan=False, width=32)
BOX = BoxInput((-2.0, -0.5, 1.0), (1.0, 0.5, 4.0))
BALL = BallInput(2.5, 3)


@settings(max_examples=60, deadline=None)
@given(st.lists(floats, min_size=3, max_size=3), st.sampled_from(["box", "ball"]))
def test_to_action_inverts_to_physical(u, kind):
    s = BOX if kind == "box" else BALL
    u = jnp.asarray(u, jnp.float32) * (3.0 if kind == "ball" else 1.0)
    a = np.asarray(s.to_action(u))
    assert np.all(np.abs(a) <= 1.0 + 1e-6)
    np.testing.assert_allclose(np.asarray(s.to_physical(a)), np.asarray(s.saturate(u)), rtol=0, atol=2e-5)
    assert bool(s.contains(s.saturate(u)))


def _sat(kind, u):
    if kind == "box":
        return np.clip(u, np.asarray(BOX.low), np.asarray(BOX.high))
    n = np.linalg.norm(u)
    return u if n <= BALL.radius else u * BALL.radius / n


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from(["box", "ball"]), st.integers(-2, 6))
def test_tracked_input_against_numpy(seed, kind, step):
    rng = np.random.default_rng(seed)
    K, n, m = 4, 2, 3
    tr = Tracker(rng.normal(size=(K + 1, n)).astype(np.float32), rng.normal(size=(K + 1, m)).astype(np.float32),
                 rng.normal(size=(K + 1, m, n)).astype(np.float32))
    x = rng.normal(size=n).astype(np.float32)
    a = rng.uniform(-1, 1, m).astype(np.float32)
    s = BOX if kind == "box" else BALL
    got = np.asarray(tracked_input(tr, s, jnp.asarray(x), jnp.asarray(step), jnp.asarray(a)))
    k = min(max(step, 0), K)
    u_fb = _sat(kind, tr.inputs[k] - tr.gains[k] @ (x - tr.states[k]))
    centre = 0.5 * (np.asarray(BOX.low) + np.asarray(BOX.high)) if kind == "box" else np.zeros(m)
    want = _sat(kind, u_fb + np.asarray(s.to_physical(a)) - centre)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-5)


@pytest.fixture(scope="module")
def quickstart_task():
    cfg = task_mod.load_config(QUICKSTART, [f"tube.path={TUBE}", "run.out_dir=/tmp/unused"])
    return task_mod.build_task(cfg)


def test_the_default_and_a_zero_action_is_the_planners_closed_loop(quickstart_task):
    from stt_rl.plan.lqr import closed_loop
    from stt_rl.plan.system import system_of
    import envs

    task = quickstart_task
    assert task.config.aids.reference_feedback is True  # a planned tube with its gains
    env = task.env
    fb = env
    while not isinstance(fb, ReferenceFeedback):
        fb = fb.env
    n, T = len(env.state_names), int(env.num_steps)
    bare = envs.dynamics(task.config.env.name)
    system = system_of(bare, task.spec)
    ref = task.tube.meta["reference"]
    assert np.asarray(ref["gains"]).shape == (len(ref["inputs"]), env.action_size, n)
    keys = jax.random.split(jax.random.PRNGKey(3), 16)

    @jax.jit
    def both(key):
        s0 = env.reset(key)

        def body(s, _):
            s = env.step(s, jnp.zeros(env.action_size))
            return s, s.obs[:n]

        _, xs = jax.lax.scan(body, s0, None, length=T)
        tr = fb.tracker
        mine, _ = closed_loop(system, jnp.asarray(tr.states), jnp.asarray(tr.inputs[:T]),
                              jnp.asarray(tr.gains[:T]), s0.obs[:n], 1.0)
        return jnp.concatenate([s0.obs[None, :n], xs]), mine

    for key in keys:
        xs, mine = (np.asarray(v) for v in both(key))
        np.testing.assert_allclose(xs, mine, rtol=0, atol=1e-3)


def test_reference_tracker_needs_the_gains():
    tube = tubes.load(TUBE)
    names = ("x", "y", "theta")
    tr = reference_tracker(tube, names, 0.1, 50)
    assert tr is not None and tr.gains.shape == (51, 2, 3) and tr.states.shape == (51, 3)
    meta = dict(tube.meta)
    meta["reference"] = {k: v for k, v in meta["reference"].items() if k != "gains"}
    assert reference_tracker(tube.with_margin(tube.margin, meta), names, 0.1, 50) is None


@pytest.mark.parametrize("overrides, message", [
    (["aids.reference_feedback=true", "aids.action_repeat=2"], "aids.reference_feedback needs aids.action_repeat = 1"),
    (["aids.reference_feedback=true", "tube.plan=false"], "aids.reference_feedback: the tube carries no planned reference"),
])
def test_config_errors(overrides, message, tmp_path):
    with pytest.raises(ConfigError, match=message):
        task_mod.build_task(task_mod.load_config(QUICKSTART, overrides + [f"run.out_dir={tmp_path}"]))


def test_off_where_the_tube_has_no_gains(quickstart_task):
    cfg = quickstart_task.config
    meta = dict(quickstart_task.tube.meta)
    meta["reference"] = {k: v for k, v in meta["reference"].items() if k != "gains"}
    tube = quickstart_task.tube.with_margin(quickstart_task.tube.margin, meta)
    left = cfg.replace(aids=dataclasses.replace(cfg.aids, reference_feedback=None))
    spec = quickstart_task.spec
    chosen = task_mod.resolve(left, spec, tube, task_mod.env_config(left, spec))
    assert chosen.aids.reference_feedback is False


def test_the_tracker_alone_benchmark():
    """benchmarks/tracker_alone.py on the quick start: the zero action under the tracker, judged."""
    from benchmarks.tracker_alone import main, tracker_alone

    r = tracker_alone(QUICKSTART, episodes=64)
    assert r["episodes"] == 64 and 0.0 <= r["satisfaction"] <= 1.0 and 0.0 <= r["in_tube_throughout"] <= 1.0
    assert r["reference_robustness"] > 0 and np.isfinite(r["robustness_min"])
    with pytest.raises(SystemExit) as e:
        main([])  # neither --configs nor --suite
    assert e.value.code == 2


def test_the_tracker_alone_benchmarks_planner_overrides():
    """--plan KEY=VALUE: typed as the PlanSettings field, an unknown key names the valid ones, and
    the override holds for that tube only (PlanSettings is restored after it)."""
    from benchmarks.tracker_alone import _plan_overrides, tracker_alone
    from stt_rl import plan as plan_mod

    assert _plan_overrides(["blend=0", "replan=1"]) == {"blend": 0.0, "replan": 1}
    assert isinstance(_plan_overrides(["replan=1"])["replan"], int)
    with pytest.raises(SystemExit, match="blend"):
        _plan_overrides(["blnd=0"])
    made = plan_mod.PlanSettings
    r = tracker_alone(QUICKSTART, episodes=16, plan={"blend": 0.0})
    assert plan_mod.PlanSettings is made and r["episodes"] == 16 and r["reference_robustness"] > 0
    assert r["replanned_from"] == [] and r["judged_worst"] > 0
    from stt_rl.config_io import ConfigError
    with pytest.raises(ConfigError, match="nope"):  # --override reaches the config's loader
        tracker_alone(QUICKSTART, episodes=4, overrides=("tube.nope=1",))
    # the planner's verdict on a spec is that config's row, not the batch's end
    bad = os.path.join(ROOT, "benchmarks", "spec_suite", "heldout", "infeasible", "sc_too_fast.toml")
    r = tracker_alone(bad, episodes=4, plan={"retries": 0})
    assert r["tracker"] is None and r["why"].startswith("PlanInfeasibleError: no plan within") and "w1" in r["error"]


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from(["box", "ball"]), st.integers(-2, 6))
def test_the_exported_policys_feedback_is_the_envs(seed, kind, step):
    """stt_rl.policy rebuilds tracked_input from policy.json's input set and policy.npz's tracker
    arrays, in numpy and in jax (a box and a ball input set)."""
    from stt_rl import policy as policy_mod

    rng = np.random.default_rng(seed)
    K, n, m = 4, 2, 3
    tr = Tracker(rng.normal(size=(K + 1, n)).astype(np.float32), 2 * rng.normal(size=(K + 1, m)).astype(np.float32),
                 rng.normal(size=(K + 1, m, n)).astype(np.float32))
    s = BOX if kind == "box" else BALL
    meta = {"input": s.describe(), "feedback": {"kind": "tvlqr"}}
    arrays = {"feedback/states": tr.states, "feedback/inputs": tr.inputs, "feedback/gains": tr.gains}
    u_of = policy_mod._feedback(meta, arrays, policy_mod._input_map(meta["input"]))
    x = rng.normal(size=(5, n)).astype(np.float32)
    a = rng.uniform(-1, 1, (5, m)).astype(np.float32)
    k = np.full(5, step, np.int32)
    want = np.asarray(tracked_input(tr, s, jnp.asarray(x), jnp.asarray(k), jnp.asarray(a)))
    np.testing.assert_allclose(u_of(np, x, k, a), want, rtol=0, atol=2e-5)
    np.testing.assert_allclose(np.asarray(u_of(jnp, jnp.asarray(x), jnp.asarray(k), jnp.asarray(a))), want,
                               rtol=0, atol=2e-5)


def test_the_tracker_is_judged_before_training(tmp_path):
    """With the feedback and a zero correction the run evaluates its controller at 0 env steps
    (a row and a checkpoint): a run that stops at satisfaction and finds the tracker enough
    never compiles the training chunk; otherwise training goes on from there."""
    import csv
    import json

    from stt_rl.train import main

    tiny = [f"tube.path={TUBE}", "sac.num_envs=16", "sac.batch_size=32", "sac.hidden_sizes=[16,16]",
            "sac.learning_starts=800", "sac.buffer_size=20000", "run.eval_every=1600", "run.log_every=800",
            "run.eval_episodes=50", "run.final_eval_episodes=50", "--no-eval"]

    def rows(out):
        with open(out / "metrics.csv", newline="") as f:
            return list(csv.DictReader(f))

    out = tmp_path / "stop"
    assert main([QUICKSTART, *tiny, "run.stop_at_satisfaction=true", f"run.out_dir={out}"]) == 0
    (r0,) = rows(out)  # the tracker satisfies the quick start: nothing else
    assert r0["env_steps"] == "0" and float(r0["eval_satisfaction"]) == 1.0 and r0["critic_loss"] == ""
    assert "chunk" not in json.loads((out / "timings.json").read_text())["compile_s"]
    assert sorted(os.listdir(out / "checkpoints")) == ["0"]

    out = tmp_path / "on"
    assert main([QUICKSTART, *tiny, "run.stop_at_satisfaction=false", "run.total_steps=1600",
                 f"run.out_dir={out}"]) == 0
    r = rows(out)
    assert [x["env_steps"] for x in r] == ["0", "800", "1600"] and r[0]["eval_satisfaction"] == "1.0"
    assert sorted(os.listdir(out / "checkpoints")) == ["0", "2"]


def test_a_stop_at_satisfaction_is_confirmed_from_other_starts(monkeypatch):
    """An evaluation at 100% stops the run only if a second one, from other initial states (its
    own key), agrees; without run.stop_at_satisfaction no second evaluation is made."""
    import types

    from stt_rl import train as train_mod

    def run(sats, stop):
        keys = []

        def fake(evaluate, trainer, state, key, clock):
            keys.append(np.asarray(key))
            s = sats[len(keys) - 1]
            return [{"satisfaction": s, "robustness_mean": 0.1, "robustness_min": 0.0,
                     "input_ratio_max": 0.5, "nonfinite_episodes": 0.0}]

        monkeypatch.setattr(train_mod, "_summaries", fake)
        cfg = types.SimpleNamespace(run=types.SimpleNamespace(seed=0, stop_at_satisfaction=stop))
        row = {}
        _, reached = train_mod._evaluation(row, None, None, None, cfg, 800, None)
        return reached, keys, row

    reached, keys, row = run([1.0, 0.999], True)
    assert not reached and len(keys) == 2 and not np.array_equal(keys[0], keys[1])
    assert row["eval_satisfaction"] == 1.0 and row["env_steps"] == 800  # the row: the first evaluation
    assert run([1.0, 1.0], True)[0] is True
    reached, keys, _ = run([1.0], False)
    assert reached and len(keys) == 1
    reached, keys, _ = run([0.99], True)
    assert not reached and len(keys) == 1
