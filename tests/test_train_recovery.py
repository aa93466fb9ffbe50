"""Recovery of a training run (issue 19), on tiny settings: a kill -9 during the first checkpoint
write, a corrupt latest checkpoint, a hand-edited meta; and non-finite states, counted by the
NaN guard, the trainer, the evaluator and the train CLI."""
from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs import wrappers as W
from stt_rl import stl
from stt_rl.evaluator import make_evaluator, summarize

Q = "tests/data/quickstart_fixed.toml"
TUBE = os.path.abspath("tests/data/planned_quickstart_tube.json")
TINY = [
    f"tube.path={TUBE}", "sac.num_envs=16", "sac.batch_size=32", "sac.updates_per_step=1",
    "sac.hidden_sizes=[16,16]", "sac.learning_starts=320", "sac.buffer_size=20000",
    "run.total_steps=3200", "run.eval_every=1600", "run.log_every=800", "run.eval_episodes=20",
    "run.stop_at_satisfaction=false", "run.keep_checkpoints=3", "run.tensorboard=false",
    "run.figures=false",
]
WALL = {"wall_time_s", "steps_per_s", "updates_per_s"}
# Runs the train CLI with orbax's last step of a save (the rename or commit of its temporary
# directory) replaced by a SIGKILL: the process dies in the middle of its first checkpoint write.
KILLED_IN_SAVE = """
import os, runpy, signal, sys
from orbax.checkpoint._src.path import atomicity
async def die(self, *a, **k):
    os.kill(os.getpid(), signal.SIGKILL)
atomicity.AtomicRenameTemporaryPath.finalize = die
atomicity.CommitFileTemporaryPath.finalize = die
sys.argv = ["stt_rl.train", *sys.argv[1:]]
runpy.run_module("stt_rl.train", run_name="__main__")
"""


def _env():
    env = dict(os.environ)
    env.setdefault("JAX_PLATFORMS", "cpu")
    return env


def _train(args, *, code=None):
    cmd = [sys.executable, "-c", code] if code else [sys.executable, "-m", "stt_rl.train"]
    return subprocess.run([*cmd, *args], env=_env(), capture_output=True, text=True, timeout=900)


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _same_metrics(a, b):
    ra, rb = _rows(a / "metrics.csv"), _rows(b / "metrics.csv")
    assert [x["env_steps"] for x in ra] == [x["env_steps"] for x in rb]
    for x, y in zip(ra, rb):
        for k in x:
            if k not in WALL:
                assert x[k] == y[k], (x["env_steps"], k, x[k], y[k])


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    """An uninterrupted run: 4 chunks, checkpoints at chunks 2 and 4."""
    out = tmp_path_factory.mktemp("recovery") / "full"
    r = _train([Q, *TINY, f"run.out_dir={out}", "--no-eval"])
    assert r.returncode == 0, r.stderr[-4000:]
    assert sorted(int(n) for n in os.listdir(out / "checkpoints") if n.isdigit()) == [2, 4]
    return out


def test_kill_during_the_first_checkpoint_write(full, tmp_path, capsys):
    from stt_rl.train import main

    out = tmp_path / "killed"
    r = _train([Q, *TINY, f"run.out_dir={out}", "--no-eval"], code=KILLED_IN_SAVE)
    assert r.returncode == -9, r.stderr[-4000:]
    left = os.listdir(out / "checkpoints")
    assert left and not any(n.isdigit() for n in left)  # only the half-written one
    # a fresh start refuses the directory and says how to go on
    assert main([Q, *TINY, f"run.out_dir={out}"]) == 2
    err = capsys.readouterr().err
    assert f"--resume {out}" in err and len(err.strip().splitlines()) == 1
    # the resume clears the half-written checkpoint and runs the run again from its start
    r = _train(["--resume", str(out), "--no-eval"])
    assert r.returncode == 0, r.stderr[-4000:]
    assert "removed a half-written checkpoint" in r.stderr and "starting it over" in r.stderr
    assert "Traceback" not in r.stderr
    assert sorted(os.listdir(out / "checkpoints")) == ["2", "4"]
    _same_metrics(full, out)


def test_a_corrupt_latest_checkpoint_falls_back_to_the_intact_one(full, tmp_path):
    """A subprocess: tensorstore's failed reads also raise errors that only reach the
    interpreter's unraisable hook (tracebacks on stderr), which pytest would intercept."""
    run = tmp_path / "corrupt"
    shutil.copytree(full, run)
    (run / "checkpoints" / "4" / "state" / "manifest.ocdbt").write_bytes(b"broken")
    r = _train(["--resume", str(run), "--no-eval"])
    assert r.returncode == 0, r.stderr[-4000:]
    err = r.stderr
    warnings = [ln for ln in err.splitlines() if ln.startswith("warning: checkpoint 4")]
    assert len(warnings) == 1 and "cannot be read" in warnings[0] and "trying checkpoint 2" in warnings[0]
    assert "deleted unreadable checkpoint 4" in err and "resumed" in err and "1,600 env steps" in err
    assert "Traceback" not in err and "never retrieved" not in err and "Event loop is closed" not in err
    _same_metrics(full, run)  # chunks 3 and 4 trained again, to the same numbers


@pytest.mark.parametrize("edit", ["chunk", "env_steps", "not_json", "no_chunk"])
def test_a_meta_that_disagrees_with_its_checkpoint(edit, full, tmp_path, capsys):
    from stt_rl.train import main

    run = tmp_path / "edited"
    shutil.copytree(full, run)
    path = run / "checkpoints" / "4" / "meta" / "metadata"
    meta = json.loads(path.read_text())
    if edit == "chunk":
        meta["chunk"] = 3
    elif edit == "env_steps":
        meta["env_steps"] = 999
    elif edit == "no_chunk":
        del meta["chunk"]
    path.write_text("{broken" if edit == "not_json" else json.dumps(meta))
    rc = main(["--resume", str(run), "--no-eval"])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    if edit == "not_json":  # unreadable: treated as a corrupt checkpoint, the older one is used
        assert rc == 0 and "warning: checkpoint 4" in err
        _same_metrics(full, run)
        return
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and f"--resume {run}: checkpoint 4" in lines[0]
    assert ("disagrees with the checkpoint" if edit != "no_chunk" else "lacks an integer chunk") in lines[0]


def test_no_intact_checkpoint_at_all(full, tmp_path, capsys):
    from stt_rl.train import main

    run = tmp_path / "all_broken"
    shutil.copytree(full, run)
    for s in ("2", "4"):
        (run / "checkpoints" / s / "state" / "manifest.ocdbt").write_bytes(b"broken")
    assert main(["--resume", str(run), "--no-eval"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("checkpoint error: no intact checkpoint in") and "2 (" in err[-1] and "4 (" in err[-1]
    assert len([ln for ln in err if ln.startswith("warning:")]) == 1
    assert all("Traceback" not in ln for ln in err)


# --------------------------------------------------------------------------- non-finite states


class _Poison(W.Wrapper):
    """NaN states at step 3 where the cart's x was > 0 (about half the episodes); reward -1 a step."""

    def step(self, state, action):
        new = self.env.step(state, action)
        bad = (new.info["step"] == 3) & (state.obs[..., 0] > 0)
        return new.replace(obs=jnp.where(bad, jnp.nan, new.obs), reward=new.reward - 1.0)


def _poisoned(**kw):
    cfg = envs.config("cartpole", horizon=0.2, auto_reset=False, **kw)
    return envs.wrap(_Poison(envs.dynamics("cartpole")), cfg)


def test_the_guard_makes_a_blow_up_cost_the_rest_of_the_episode():
    env = _poisoned()
    keys = jax.random.split(jax.random.PRNGKey(0), 64)
    s = jax.vmap(env.reset)(keys)
    step = jax.jit(jax.vmap(env.step))
    a = jnp.zeros((64, 1))
    for _ in range(3):
        prev, s = s, step(s, a)
    blown = np.asarray(prev.obs[:, 0]) > 0
    assert blown.any() and not blown.all()
    n = env.num_steps  # 10 steps; the guard undid step 3, taken from step 2
    r = np.asarray(s.reward)
    np.testing.assert_allclose(r[blown], -1.0 * (n - 2))  # |last reward| x steps left
    np.testing.assert_allclose(r[~blown], -1.0)
    assert np.all(np.asarray(s.done)[blown] == 1) and np.all(np.isfinite(np.asarray(s.obs)))
    assert list(np.asarray(s.metrics["nonfinite"])) == list(blown.astype(np.float32))


def test_the_evaluator_counts_the_episodes_the_guard_repaired():
    env = _poisoned()
    spec = stl.spec_from_dict({"variables": ["x", "x_dot", "theta", "theta_dot"], "horizon": 0.2,
                               "formula": "G[0,0.2] in(A)", "regions": {"A": {"x": [-5, 5]}}})
    evaluate, _ = make_evaluator(env, lambda p, o: jnp.zeros(o.shape[:-1] + (1,)), spec, episodes=100)
    res = jax.device_get(evaluate(None, jax.random.PRNGKey(3)))
    s = summarize(res)
    assert 20 < s["nonfinite_episodes"] < 80  # about half: those with x > 0 at step 2
    assert np.all(np.asarray(res["robustness"]) > 0)  # the repaired states stay in A...
    assert s["satisfaction"] == 1.0 - s["nonfinite_episodes"] / 100  # ...but never count as satisfied


def test_a_run_whose_dynamics_blow_up_stops_with_a_clear_error(tmp_path, capsys):
    """The cart-pole with a massless pole length (l = 0) gives NaN states at every step."""
    from stt_rl.train import main

    out = tmp_path / "blown"
    argv = ["experiments/paper/cartpole.toml", *TINY[1:], "env.overrides.l=0.0", f"run.out_dir={out}"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    last = err.strip().splitlines()[-1]
    assert last.startswith("run error: the dynamics blew up: non-finite states ended")
    assert "check env.dt and the model parameters (env.overrides)" in last and "Traceback" not in err
    rows = _rows(out / "metrics.csv")
    assert rows and float(rows[0]["nonfinite"]) == float(rows[0]["episodes"]) > 0
