"""Export and inference of a trained controller (stt_rl.export, stt_rl.load_policy).

Two tiny runs are trained once per test session (shared by the xdist workers through a lock):
the quick start (turtlebot, box inputs, a planned ball tube, tube features with the reference's
input) and the spacecraft (ball inputs, rect tube, tube features with a lookahead, layer norm,
action repeat 2). Each is exported through the CLI; then:
- the observation that stt_rl.export rebuilds from (x, t) is the env stack's own, on rollouts;
- load_policy(DIR) and the jax.export artifact agree with the in-trainer actor to 1e-6 (of the
  input range) on 1000 random (x, t) and on 1000 (x, t) of env rollouts, observation from the env;
- 1000 closed-loop rollouts of the exported pi from the evaluator's initial states reproduce
  eval.json's satisfaction exactly, and eval.npz's robustness and states;
- importing stt_rl.policy loads none of the training stack; with STT_RL_TEST_FRESH_VENV=1 (slow),
  load_policy runs in a fresh venv that has only jax and numpy.
"""
from __future__ import annotations

import dataclasses
import fcntl
import importlib.util
import json
import os
import pathlib
import subprocess
import sys
import textwrap
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import stt_rl
from envs import aids
from envs.wrappers import Wrapper
from stt_rl import checkpoint as ckpt
from stt_rl import cli, stl, tubes
from stt_rl import export as export_mod
from stt_rl import policy as policy_mod
from stt_rl import task as task_mod
from stt_rl.config import ConfigError

ROOT = pathlib.Path(__file__).resolve().parent.parent
EXP = ROOT / "experiments"
TINY = ["sac.num_envs=16", "sac.batch_size=32", "sac.updates_per_step=1", "sac.hidden_sizes=[32,32]",
        "sac.learning_starts=320", "sac.buffer_size=4000", "run.total_steps=1600", "run.eval_every=1600",
        "run.eval_episodes=16", "run.final_eval_episodes=1000", "run.keep_checkpoints=1",
        "run.tensorboard=false", "run.figures=false", "run.progress=false"]
# A tube planned by stt_rl.plan for the quick start's spec (tube.plan = true), with its reference:
# the tube features then carry the reference's input (planning it here would take ~40 s).
PLANNED_TUBE = ROOT / "tests" / "data" / "planned_quickstart_tube.json"
RUNS = {
    "quickstart": (EXP / "quickstart.toml", [f"tube.path={PLANNED_TUBE}", "aids.tube_features=true",
                                             "aids.reference_input=true", "aids.tube_lookahead=[0.3]"]),
    "spacecraft": (EXP / "paper" / "spacecraft.toml", ["aids.tube_lookahead=[0.5]", "sac.layer_norm=true",
                                             "aids.action_repeat=2"]),
}
TOL = 1e-6  # on the normalized action: u over the input set's half-range (box) or radius (ball)
# numpy and onnxruntime round apart from XLA (which divides by a constant as a multiply by its
# reciprocal, and sums a matmul in its own order): 1.2e-6 seen on states far outside the tube.
TOLS = {"numpy": 1e-5, "onnxruntime": 1e-5}


def _shared_dir(tmp_path_factory, worker_id) -> pathlib.Path:
    # One folder for all xdist workers of this session (xdist's documented pattern).
    base = tmp_path_factory.getbasetemp()
    return base if worker_id == "master" else base.parent


def _train_and_export(root: pathlib.Path, name: str) -> pathlib.Path:
    from stt_rl.evaluate import evaluate_run
    from stt_rl.train import train

    run, out = root / f"run_{name}", root / f"export_{name}"
    path, extra = RUNS[name]
    cfg = task_mod.load_config(str(path), TINY + extra + [f"run.out_dir={run}"])
    train(cfg, str(run))
    evaluate_run(str(run), figures=False)  # eval.json and eval.npz of the best checkpoint, 1000 rollouts
    assert export_mod.main([str(run), "-o", str(out)]) == 0
    return root


_LOADED: dict = {}


def _load(root: pathlib.Path, name: str):
    """(run dir, export dir, cfg, task, trainer, actor params) of the tiny run `name`, trained
    and exported into `root` by the first worker that asks."""
    if name not in _LOADED:
        with open(root / f"export_test_{name}.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            if not (root / f"export_{name}" / policy_mod.POLICY_FILE).is_file():
                _train_and_export(root, name)
        run_dir, out = root / f"run_{name}", root / f"export_{name}"
        task = task_mod.build_task(task_mod.load_config(str(run_dir / "config.toml")), run_dir=str(run_dir))
        cfg = task.config  # every default chosen, as the run trained with it
        trainer = task_mod.build_trainer(cfg, task.train_env)
        mgr = ckpt.Checkpointer(run_dir / "checkpoints")
        try:
            state, _ = mgr.restore(trainer, which="best")
        finally:
            mgr.close()
        _LOADED[name] = (run_dir, out, cfg, task, trainer, jax.device_get(trainer.seed_params(state, 0)))
    return _LOADED[name]


@pytest.fixture(scope="session")
def shared_dir(tmp_path_factory, worker_id):
    return _shared_dir(tmp_path_factory, worker_id)


@pytest.fixture(scope="session", params=sorted(RUNS))
def run(request, shared_dir):
    """(run dir, export dir, cfg, task, trainer, actor params) of a tiny trained run."""
    return _load(shared_dir, request.param)


@pytest.fixture(scope="session")
def quickstart(shared_dir):
    """`run` of the quick start alone, for what one run shows."""
    return _load(shared_dir, "quickstart")


def _half(input_set: dict):
    if input_set["kind"] == "box":
        return 0.5 * (np.asarray(input_set["high"]) - np.asarray(input_set["low"]))
    return float(input_set["radius"])


def _gap(u, v, input_set) -> float:
    return float(np.max(np.abs(np.asarray(u, np.float64) - np.asarray(v, np.float64)) / _half(input_set)))


def _random_rollouts(env, key, episodes: int):
    """(x [N*T, n], step [N*T], obs [N*T, obs_size]) along rollouts of uniform random actions."""
    n, T, m = len(env.state_names), int(env.num_steps), int(env.action_size)

    @jax.jit
    def go(key):
        k0, k1 = jax.random.split(key)
        s0 = jax.vmap(env.reset)(jax.random.split(k0, episodes))

        def body(s, k):
            a = jax.random.uniform(k, (episodes, m), jnp.float32, -1.0, 1.0)
            s = jax.vmap(env.step)(s, a)
            return s, (s.obs, s.info["step"])

        _, (obs, step) = jax.lax.scan(body, s0, jax.random.split(k1, T))
        obs = jnp.concatenate([s0.obs[None], obs]).reshape(-1, env.observation_size)
        step = jnp.concatenate([s0.info["step"][None], step]).reshape(-1)
        return obs[:, :n], step, obs

    return [np.asarray(v) for v in go(key)]


# --------------------------------------------------------------------------- the observation


def test_observation_is_the_env_stacks(run):
    _, _, cfg, task, _, _ = run
    env = task.env
    x, step, obs = _random_rollouts(env, jax.random.PRNGKey(1), 8)
    rebuilt = np.asarray(jax.jit(aids.observation(env))(x, step))
    assert rebuilt.shape == obs.shape and np.isfinite(obs).all()
    np.testing.assert_allclose(rebuilt, obs, rtol=0, atol=1e-6)
    names = [p[0] for p in aids.observation_parts(env)]
    assert names == ["state", "time"] + (["tube_features"] if cfg.aids.tube_features else [])


def test_an_unknown_observation_part_is_an_error(quickstart):
    class Extra(Wrapper):  # appends one entry that no export could rebuild
        @property
        def observation_size(self):
            return self.env.observation_size + 1

    with pytest.raises(ValueError, match="Extra appends 1 entries .*OBSERVATION_PARTS"):
        aids.observation_parts(Extra(quickstart[3].env))


# --------------------------------------------------------------------------- agreement with the actor


def test_exported_policy_agrees_with_the_actor(run):
    _, out, _, task, trainer, params = run
    env = task.env
    fb = export_mod.feedback_of(env)  # aids.reference_feedback: the actor corrects the reference's tracker

    @jax.jit
    def to_input(x, k, obs):
        a = trainer.policy(params, obs)
        return env.input_limit.to_physical(a) if fb is None else fb.input_of(x, k, a)

    observe = jax.jit(aids.observation(env))
    pi = stt_rl.load_policy(out)
    input_set = pi.input_set
    # 1000 random (x, t), t off the step grid and past both ends of the horizon
    x, t = export_mod.sample_points(task, jax.random.PRNGKey(7), 1000)
    k = np.clip(np.round(t / np.float32(env.dt)), 0, env.num_steps).astype(np.int32)
    want = np.asarray(to_input(x, k, observe(x, k)))
    # each backend, numpy in (numpy out) and jax in (jax out)
    variants = {b: stt_rl.load_policy(out, backend=b) for b in policy_mod.BACKENDS}
    variants["jax, jax arrays"] = lambda x, t: pi(jnp.asarray(x), jnp.asarray(t))
    for name, p in variants.items():
        u = p(x, t)
        assert isinstance(u, np.ndarray) == (name != "jax, jax arrays")
        assert u.shape == (1000, env.action_size) and _gap(u, want, input_set) <= TOLS.get(name, TOL), name
    # 1000 (x, t) of env rollouts, the actor on the env's own observation
    xs, steps, obs = _random_rollouts(env, jax.random.PRNGKey(3), -(-1000 // (env.num_steps + 1)))
    xs, steps, obs = xs[:1000], steps[:1000], obs[:1000]
    want = np.asarray(to_input(xs, steps, obs))
    for name, p in variants.items():
        assert _gap(p(xs, steps * np.float32(env.dt)), want, input_set) <= TOLS.get(name, TOL), name
    # inside the input set, for any state
    limit = env.input_limit
    assert bool(np.all(limit.contains(np.asarray(pi(x * 10.0, t)))))


def test_a_single_state_and_shape_errors(run):
    _, out, _, task, _, _ = run
    pi = stt_rl.load_policy(out)
    n, m = len(pi.state_names), pi.action_size
    x, t = export_mod.sample_points(task, jax.random.PRNGKey(0), 5)
    u = np.asarray(pi(x, t))
    assert _gap(pi(x[2], t[2]), u[2], pi.input_set) <= TOL  # another batch size: other roundings
    assert np.asarray(pi(x[2], float(t[2]))).shape == (m,)
    np.testing.assert_array_equal(np.asarray(pi(x, t[1])), np.asarray(pi(x, np.full(5, t[1]))))
    assert jax.jit(pi)(x, t).shape == (5, m) and jax.jit(pi)(x[0], t[0]).shape == (m,)  # traceable
    assert _gap(jax.vmap(pi)(jnp.asarray(x), jnp.asarray(t)), u, pi.input_set) <= TOL
    with pytest.raises(ValueError, match=f"x must be \\[n\\] or \\[B, n\\] with n = {n}"):
        pi(np.zeros((5, n + 1)), t)
    with pytest.raises(ValueError, match="t must be a scalar or \\[B\\] with B = 5"):
        pi(x, np.zeros(4))


# --------------------------------------------------------------------------- closed loop


class _PassThrough:
    """The env's input map replaced: the dynamics get pi's physical u as it is."""

    kind = "passthrough"

    def __init__(self, dim: int):
        self.dim = dim

    def to_physical(self, u):
        return jnp.asarray(u, jnp.float32)


def test_rollouts_of_the_exported_policy_reproduce_eval_json(run):
    run_dir, out, cfg, task, _, _ = run
    ev = json.loads((run_dir / "eval.json").read_text())
    npz = np.load(run_dir / "eval.npz")
    pi = stt_rl.load_policy(out)
    assert ev["episodes"] == 1000 and pi.meta["source"]["env_steps"] == ev["checkpoint_env_steps"]
    # pi's u already holds the reference's tracker (aids.reference_feedback): the env applies it as is
    plain = cfg.replace(aids=dataclasses.replace(cfg.aids, reference_feedback=False))
    env = task_mod.make_env(plain, task.spec, task.tube, training=False)
    bare = env
    while hasattr(bare, "env"):
        bare = bare.env
    bare.input_set = _PassThrough(bare.input_set.dim)
    T, k, dt = int(env.num_steps), pi.action_repeat, np.float32(env.dt)
    names = tuple(env.state_names)
    # the evaluator's initial states: stt_rl.evaluate's key, split over the episodes
    key = jax.random.fold_in(jax.random.PRNGKey(cfg.run.seed), 0x5EED)

    @jax.jit
    def rollouts(key):
        s0 = jax.vmap(env.reset)(jax.random.split(key, 1000))

        def body(carry, i):
            s, held = carry
            x = s.obs[:, :len(names)]
            u = jnp.where(i % k == 0, pi(x, s.info["step"].astype(jnp.float32) * dt), held)
            s = jax.vmap(env.step)(s, u)
            return (s, u), s.obs[:, :len(names)]

        held = jnp.zeros((1000, pi.action_size), jnp.float32)
        _, xs = jax.lax.scan(body, (s0, held), jnp.arange(T))
        return jnp.swapaxes(jnp.concatenate([s0.obs[None, :, :len(names)], xs]), 0, 1)

    states = np.asarray(rollouts(key))
    signal = states[..., [names.index(v) for v in task.spec.variables]]
    rob = np.asarray(stl.robustness(task.spec.formula, signal, float(env.dt), variables=tuple(task.spec.variables),
                                    until=cfg.spec.until))
    assert np.array_equal(rob > 0, npz["satisfied"])
    assert float(np.mean(rob > 0)) == ev["satisfaction"]
    # The same actor compiled into two programs rounds u apart by a few float32 ulps (5 ulps of
    # 700 N m for the spacecraft between its evaluator and its policy jitted alone), and a closed
    # loop can grow that: the spacecraft's Euler equations to 2e-4 rad/s in 2 s and ~0.1 rad/s in
    # 15 s, an untrained turtlebot to 1e-3 in one rollout of 1000. Most rollouts stay together.
    gap = np.abs(rob - npz["robustness"])
    assert np.median(gap) <= 1e-5 and np.max(gap) <= 1e-2, (np.median(gap), np.max(gap))
    np.testing.assert_allclose(states[:, :21], npz["states"][:, :21], rtol=0, atol=1e-3)


def test_the_reference_feedback_is_part_of_the_exported_controller(run):
    _, out, cfg, task, _, _ = run
    meta = json.loads((out / policy_mod.POLICY_FILE).read_text())
    # The quick start's minimal config on a planned tube with its gains: on by default; the
    # spacecraft config pins it off (and holds each action for 2 steps).
    assert bool(cfg.aids.reference_feedback) is (cfg.env.name == "turtlebot")
    assert bool(meta["feedback"]) is bool(cfg.aids.reference_feedback)
    assert (export_mod.feedback_of(task.env) is not None) is bool(cfg.aids.reference_feedback)
    with np.load(out / policy_mod.ARRAYS_FILE) as z:
        assert ("feedback/gains" in z.files) is bool(cfg.aids.reference_feedback)


# --------------------------------------------------------------------------- the files


def test_the_export_directory(run):
    run_dir, out, cfg, task, trainer, params = run
    meta = json.loads((out / policy_mod.POLICY_FILE).read_text())
    env = task.env
    assert meta["state_names"] == list(env.state_names) and meta["dt"] == env.dt
    assert meta["horizon"] == env.horizon and meta["input"] == env.input_limit.describe()
    assert meta["action_repeat"] == trainer.action_repeat
    assert meta["network"]["hidden_sizes"] == [32, 32] and meta["network"]["layer_norm"] == cfg.sac.layer_norm
    assert meta["observation"]["size"] == env.observation_size
    if cfg.aids.tube_features:
        part = meta["observation"]["parts"][-1]
        look = list(cfg.aids.tube_lookahead)
        assert part["name"] == "tube_features" and part["lookahead"] == look
        ref = bool(cfg.aids.reference_input)
        assert part["reference_input"] is ref and look == ([0.3] if ref else [0.5])
        assert part["size"] == (2 + len(look)) * len(task.tube.variables) + (env.action_size if ref else 0)
    src = meta["source"]
    ck_meta = ckpt.Checkpointer(run_dir / "checkpoints")
    try:
        best = ck_meta.meta(ck_meta.best_step())
    finally:
        ck_meta.close()
    assert src["env_steps"] == best["env_steps"] and src["eval_satisfaction"] == best["eval_satisfaction"]
    ev = json.loads((run_dir / "eval.json").read_text())
    assert src["final_eval"]["satisfaction"] == ev["satisfaction"]
    assert meta["versions"]["jax"] == jax.__version__ and meta["versions"]["stt_rl"] == stt_rl.__version__
    assert meta["check"]["passed"] and meta["check"]["samples"] == 1000
    assert set(meta["function"]["platforms"]) >= {"cpu"}
    # the spec reads back; the tube is the run's
    spec = stl.spec_from_dict({k: v for k, v in meta["spec"].items() if k != "until"})
    assert str(spec.formula) == str(task.spec.formula) and spec.initial == task.spec.initial
    t = jnp.linspace(0.0, env.horizon, 11)
    for a, b in zip(tubes.load(out / "tube.json").at(t), task.tube.at(t)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # the actor's parameters, by name, in orbax and in the npz, are the checkpoint's
    restored = export_mod.load_actor_params(str(out))
    with np.load(out / policy_mod.ARRAYS_FILE) as z:
        for path, v in jax.tree_util.tree_flatten_with_path(params)[0]:
            name = "/".join(str(p.key) for p in path)
            np.testing.assert_array_equal(z["actor/" + name], v)
            leaf = restored
            for p in path:
                leaf = leaf[p.key]
            np.testing.assert_array_equal(np.asarray(leaf), v)
    assert not [p for p in os.listdir(out) if "buffer" in p or "critic" in p]


def test_export_cli_errors_and_a_second_export(quickstart, tmp_path, capsys):
    run_dir, out, *_ = quickstart
    assert export_mod.main([str(tmp_path), "-o", str(tmp_path / "e")]) == 2
    assert "not a run directory" in capsys.readouterr().err
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("mine")
    assert export_mod.main([str(run_dir), "-o", str(tmp_path / "busy")]) == 2
    assert "holds files but no exported policy" in capsys.readouterr().err
    assert export_mod.main([str(run_dir), "-o", str(tmp_path / "e"), "--checkpoint", "7"]) == 2
    assert "no checkpoint at 7 env steps" in capsys.readouterr().err
    assert export_mod.main([str(run_dir), "-o", str(tmp_path / "e"), "--seed-index", "3"]) == 2
    assert "--seed-index 3" in capsys.readouterr().err
    # through the console script, into a fresh folder, then over that export again
    for _ in range(2):
        assert cli.main(["export", str(run_dir), "-o", str(tmp_path / "e"), "--checkpoint", "last",
                         "--check-samples", "64"]) == 0
    assert "agrees with the actor on 64 random (x, t)" in capsys.readouterr().out
    x, t = export_mod.sample_points(quickstart[3], jax.random.PRNGKey(5), 32)
    np.testing.assert_array_equal(np.asarray(stt_rl.load_policy(tmp_path / "e")(x, t)),
                                  np.asarray(stt_rl.load_policy(out)(x, t)))  # one checkpoint: best = last


_ONNX = importlib.util.find_spec("jax2onnx") is not None and importlib.util.find_spec("onnxruntime") is not None


@pytest.mark.skipif(not _ONNX, reason="the [onnx] extra (jax2onnx, onnxruntime) is not installed")
def test_onnx_export_agrees_with_the_actor(run, tmp_path):
    import onnxruntime

    run_dir, out, _, task, _, _ = run
    assert export_mod.main([str(run_dir), "-o", str(tmp_path / "o"), "--onnx"]) == 0
    meta = json.loads((tmp_path / "o" / policy_mod.POLICY_FILE).read_text())
    assert meta["files"]["onnx"] == export_mod.ONNX_FILE and meta["onnx"]["inputs"][1] == "t f32[B]"
    assert meta["check"]["max_normalized_gap"]["onnxruntime"] <= TOLS["onnxruntime"]
    session = onnxruntime.InferenceSession(str(tmp_path / "o" / export_mod.ONNX_FILE))
    x, t = export_mod.sample_points(task, jax.random.PRNGKey(2), 1000)
    pi = stt_rl.load_policy(out)
    for b in (1000, 1):  # the batch is symbolic
        (u,) = session.run(["u"], {"x": x[:b], "t": t[:b]})
        assert u.shape == (b, pi.action_size) and _gap(u, pi(x[:b], t[:b]), pi.input_set) <= TOLS["onnxruntime"]


@pytest.mark.skipif(_ONNX, reason="the [onnx] extra is installed")
def test_onnx_without_the_extra_is_a_clear_error(quickstart, tmp_path, capsys):
    assert export_mod.main([str(quickstart[0]), "-o", str(tmp_path / "o"), "--onnx"]) == 2
    assert "pip install 'stt-rl[onnx]'" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_load_policy_of_a_directory_that_is_no_export(tmp_path):
    with pytest.raises(policy_mod.PolicyError, match="no such directory"):
        stt_rl.load_policy(tmp_path / "none")
    with pytest.raises(policy_mod.PolicyError, match="not an exported policy .*stt_rl.export"):
        stt_rl.load_policy(tmp_path)
    (tmp_path / "policy.json").write_text('{"schema": "something else"}')
    with pytest.raises(policy_mod.PolicyError, match="not an stt-rl policy file"):
        stt_rl.load_policy(tmp_path)
    (tmp_path / "policy.json").write_text('{"schema": "stt-rl/policy", "schema_version": 99}')
    with pytest.raises(policy_mod.PolicyError, match="schema_version 99"):
        stt_rl.load_policy(tmp_path)
    with pytest.raises(ValueError, match="backend='torch'; choose one of jax, numpy, export"):
        stt_rl.load_policy(tmp_path, backend="torch")


# --------------------------------------------------------------------------- light to load


_PROBE = """
import sys, time
t0 = time.perf_counter()
import stt_rl
light = "jax" not in sys.modules
from stt_rl.policy import load_policy
heavy = [m for m in ("brax", "flax", "optax", "orbax", "orbax.checkpoint", "mujoco", "envs", "stt_rl.sac",
                     "stt_rl.sac.buffer", "stt_rl.task") if m in sys.modules]
print(light, heavy)
"""


def test_importing_the_policy_loads_no_training_stack():
    p = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split("\n")[0] == "True []", p.stdout


@pytest.mark.skipif(os.environ.get("STT_RL_TEST_FRESH_VENV") != "1",
                    reason="slow (a venv and a pip install): set STT_RL_TEST_FRESH_VENV=1")
def test_load_policy_in_a_fresh_venv_with_only_jax_and_numpy(shared_dir, tmp_path):
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    py = venv / "bin" / "python"
    pins = [f"jax=={jax.__version__}", f"jaxlib=={jax.__version__}", f"numpy=={np.__version__}"]
    subprocess.run([str(py), "-m", "pip", "install", "-q", *pins], check=True, timeout=900)
    cases = {}
    for name in sorted(RUNS):
        _, out, _, task, _, _ = _load(shared_dir, name)
        x, t = export_mod.sample_points(task, jax.random.PRNGKey(11), 100)
        np.savez(tmp_path / f"{name}.npz", x=x, t=t)
        cases[name] = str(out)
    script = textwrap.dedent(f"""
        import importlib.util, sys, time
        t0 = time.perf_counter()
        import jax, numpy as np
        t1 = time.perf_counter()
        import stt_rl
        from stt_rl.policy import PolicyError, load_policy
        out = {{"import_jax_s": t1 - t0, "import_stt_rl_policy_s": time.perf_counter() - t1}}
        for name, d in {cases!r}.items():
            t2 = time.perf_counter()
            pi = stt_rl.load_policy(d)
            t3 = time.perf_counter()
            z = np.load({str(tmp_path)!r} + f"/{{name}}.npz")
            np.save({str(tmp_path)!r} + f"/{{name}}_u.npy", np.asarray(pi(z["x"], z["t"])))
            out[name] = {{"load_policy_s": t3 - t2, "first_call_s": time.perf_counter() - t3}}
            t4 = time.perf_counter()
            pn = load_policy(d, backend="numpy")
            t5 = time.perf_counter()
            pn(z["x"], z["t"])
            out[name].update(numpy_load_s=t5 - t4, numpy_first_call_s=time.perf_counter() - t5)
            try:
                load_policy(d, backend="export")
                out[name]["exported"] = "loaded"
            except PolicyError as e:
                out[name]["exported"] = str(e)
        out["others"] = [m for m in ("brax", "flax", "optax", "orbax", "mujoco", "flatbuffers")
                         if importlib.util.find_spec(m)]
        print(out)
    """)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PYTHONPATH"] = str(ROOT)
    p = subprocess.run([str(py), "-c", script], capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)
    assert p.returncode == 0, p.stderr
    report = eval(p.stdout.strip().splitlines()[-1])
    print(report)
    assert report["others"] == [], report  # only jax (with its own dependencies) and numpy
    for name, d in cases.items():
        assert "needs the flatbuffers package" in report[name]["exported"]
        z = np.load(tmp_path / f"{name}.npz")
        pi = stt_rl.load_policy(d)
        assert _gap(np.load(tmp_path / f"{name}_u.npy"), pi(z["x"], z["t"]), pi.input_set) <= TOL
