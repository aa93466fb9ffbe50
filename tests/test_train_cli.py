"""`python -m stt_rl.train` end to end on tiny settings: the run directory, `--resume` after a
SIGKILL giving the same metrics as an uninterrupted run, `python -m stt_rl.evaluate`, the compile
cache's folder, the run directory's tube (reused only by a resume that matches), and the errors."""
import csv
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

TINY = [
    "sac.num_envs=16", "sac.batch_size=32", "sac.updates_per_step=1", "sac.hidden_sizes=[16,16]",
    "sac.learning_starts=800", "sac.buffer_size=20000", "run.total_steps=9600",
    "run.eval_every=1600", "run.log_every=800", "run.eval_episodes=20", "run.final_eval_episodes=50",
    "run.stop_at_satisfaction=false", "run.keep_checkpoints=2",
]
WALL = {"wall_time_s", "steps_per_s", "updates_per_s"}


def _env():
    env = dict(os.environ)
    env.setdefault("JAX_PLATFORMS", "cpu")
    return env


def _train(args, **kw):
    return subprocess.Popen([sys.executable, "-m", "stt_rl.train", *args], env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("runs")
    out = d / "full"
    p = _train(["tests/data/quickstart_fixed.toml", *TINY, f"run.out_dir={out}"])
    so, se = p.communicate(timeout=900)
    assert p.returncode == 0, se[-4000:]
    return d, out, so, se


def test_compile_cache_holds_the_run(tmp_path):
    """--compile-cache DIR: the first run stores its compiled chunk, evaluator and init; a second
    run of the same shapes (another seed) loads them: nothing new is written."""
    cache = tmp_path / "xla"
    args = ["tests/data/quickstart_fixed.toml", *TINY, "run.total_steps=1600", "--compile-cache", str(cache),
            "run.tensorboard=false"]
    p = _train([*args, f"run.out_dir={tmp_path / 'a'}", "--no-eval"])
    _, se = p.communicate(timeout=900)
    assert p.returncode == 0, se[-4000:]
    big = ("jit_chunk_local", "jit_evaluate", "jit_init_global")
    first = {n for n in os.listdir(cache) if n.startswith(big)}
    assert {n.split("-")[0] for n in first} == set(big), first
    p = _train([*args, f"run.out_dir={tmp_path / 'b'}", "run.seed=1", "--no-eval"])
    _, se = p.communicate(timeout=900)
    assert p.returncode == 0, se[-4000:]
    # the trainer, the evaluator and the initializer were loaded, not compiled again (small jits
    # may cross the 0.2 s threshold on a loaded machine in one run and not the other)
    assert {n for n in os.listdir(cache) if n.startswith(big)} == first


def test_compile_cache_folder_comes_from_the_cli_or_the_environment(tmp_path, monkeypatch):
    import jax
    from stt_rl.task import use_compile_cache

    keys = ("jax_enable_compilation_cache", "jax_compilation_cache_dir",
            "jax_persistent_cache_min_compile_time_secs")
    saved = {k: getattr(jax.config, k) for k in keys}
    try:
        monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(tmp_path / "env"))
        assert use_compile_cache(True) == str(tmp_path / "env")
        assert jax.config.jax_compilation_cache_dir == str(tmp_path / "env")
        assert use_compile_cache(True, str(tmp_path / "cli")) == str(tmp_path / "cli")  # the CLI wins
        assert (tmp_path / "cli").is_dir()
        monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR")
        monkeypatch.setenv("HOME", str(tmp_path / "home"))
        assert use_compile_cache(True) == str(tmp_path / "home" / ".cache" / "stt-rl" / "xla")
        assert use_compile_cache(False, str(tmp_path / "cli")) is None
        assert not jax.config.jax_enable_compilation_cache
    finally:
        for k, v in saved.items():
            jax.config.update(k, v)
        from jax.experimental.compilation_cache import compilation_cache as cc
        cc.reset_cache()


def test_compile_cache_bad_dir_is_a_config_error(tmp_path):
    from stt_rl.task import use_compile_cache
    from stt_rl.config import ConfigError

    f = tmp_path / "file"
    f.write_text("")
    with pytest.raises(ConfigError, match="--compile-cache: cannot create"):
        use_compile_cache(True, str(f / "sub"))


def test_a_run_directory_never_picks_the_cache_folder(tmp_path, capsys):
    """A saved config.toml (what --resume and evaluate read) with a folder in run.compile_cache is
    refused, whatever the folder: only the CLI or the environment name it."""
    from stt_rl.evaluate import main as evaluate_main
    from stt_rl.train import main as train_main

    run = tmp_path / "run"
    run.mkdir()
    (run / "config.toml").write_text('[spec]\nformula = "G[0,1] x >= 0"\nvariables = ["x"]\nhorizon = 1.0\n'
                                     f'[run]\ncompile_cache = "{tmp_path / "evil"}"\n')
    assert train_main(["--resume", str(run)]) == 2
    assert "run.compile_cache: true or false" in capsys.readouterr().err
    assert evaluate_main([str(run)]) == 2
    assert "--compile-cache DIR" in capsys.readouterr().err
    assert not (tmp_path / "evil").exists()


def test_run_dir_holds_everything(full_run):
    _, out, so, se = full_run
    for f in ("config.toml", "tube.json", "metrics.csv", "eval.json", "eval.md", "eval.npz",
              "learning_curves.png", "trajectories.png", "inputs.png"):
        assert (out / f).is_file(), f
    assert any(n.startswith("events") for n in os.listdir(out / "tb"))
    steps = sorted(int(n) for n in os.listdir(out / "checkpoints") if n.isdigit())
    assert 2 <= len(steps) <= 3  # last 2 and the best
    rows = _rows(out / "metrics.csv")
    assert [int(r["env_steps"]) for r in rows] == list(range(800, 9601, 800))
    evals = [r for r in rows if r["eval_satisfaction"]]
    assert len(evals) == 6
    for r in evals:
        assert 0.0 <= float(r["eval_satisfaction"]) <= 1.0
        assert r["eval_robustness_mean"] and r["alpha"] and float(r["steps_per_s"]) > 0
    assert all(float(a["wall_time_s"]) < float(b["wall_time_s"]) for a, b in zip(rows, rows[1:]))
    ev = json.loads((out / "eval.json").read_text())
    assert ev["episodes"] == 50 and 0 <= ev["satisfaction"] <= 1 and ev["input_limit_kept"]
    npz = np.load(out / "eval.npz")
    assert npz["states"].shape == (50, 51, 3) and npz["actions"].shape == (50, 50, 2)
    assert npz["inputs"].shape == (50, 50, 2) and npz["times"].shape == (51,)
    assert npz["robustness"].shape == (50,)
    assert "steps/s" in se and "ETA" in se and "satisfaction" in so


def test_run_logs_its_phases(full_run):
    """timings.json and the log line: every phase, compilation split by program, summing to
    the run's wall time (the clock's zero is the train module's import, before jax)."""
    _, out, _, se = full_run
    t = json.loads((out / "timings.json").read_text())
    phases = t["phases_s"]
    for k in ("imports", "build", "tube", "tracing", "compilation", "training", "evaluation",
              "checkpoints", "final_evaluation"):
        assert k in phases and phases[k] >= 0.0, k
    for k in ("imports", "tracing", "compilation", "training", "evaluation", "final_evaluation"):
        assert phases[k] > 0.0, k
    assert {"init", "chunk", "evaluator"} <= set(t["compile_s"])
    assert abs(sum(phases.values()) - t["total_s"]) < 1e-2
    last_row = float(_rows(out / "metrics.csv")[-1]["wall_time_s"])
    assert last_row < t["total_s"]  # the final evaluation comes after the last row
    assert t["counts"]["compilations"] >= 3
    line = [ln for ln in se.splitlines() if ln.startswith("timings: ")]
    # (the programs compile in threads while the main one traces the next, so how long it waits
    # for each, and whether the line names it, depends on the machine; the JSON has them all)
    assert len(line) == 1 and "compilation" in line[0] and "tracing" in line[0]


def test_phase_clock_partitions_the_wall_time():
    import jax
    import jax.numpy as jnp
    from stt_rl import timings
    t0 = time.time()
    clock = timings.PhaseClock(t0)
    time.sleep(0.05)
    clock.mark("imports")
    f = jax.jit(lambda x: jnp.sin(x) * 3.0 + jnp.arange(7.0))
    with clock.phase("training", "chunk"):
        jax.block_until_ready(f(jnp.float32(0.25)))
    clock.mark("logging", now=time.time() + 0.01)
    clock.close()
    s = clock.summary()
    assert s["phases_s"]["imports"] >= 0.05
    assert s["phases_s"]["compilation"] > 0 and s["phases_s"]["tracing"] > 0
    assert set(s["compile_s"]) == {"chunk"}
    assert abs(s["total_s"] - (clock._last - t0)) < 1e-3
    # the log line drops phases under 0.05 s, so its content is checked on fixed figures
    fixed = {**s, "phases_s": {**s["phases_s"], "compilation": 1.25}, "compile_s": {"chunk": 1.25}}
    line = timings.format_summary(fixed)
    assert "compilation 1.2 s (chunk 1.2)" in line or "compilation 1.3 s (chunk 1.3)" in line
    assert "imports" in line and line.endswith(f"total {s['total_s']:.1f} s")


def test_resume_after_kill_matches(full_run):
    d, full, _, _ = full_run
    out = d / "killed"
    args = ["tests/data/quickstart_fixed.toml", *TINY, f"run.out_dir={out}", f"tube.path={full / 'tube.json'}"]
    p = _train([*args, "--no-eval"])
    ck = out / "checkpoints"
    t0 = time.time()
    # killed at its first checkpoint on disk, or after half its rows where the machine is loaded
    # and the first write lags (an evaluation's save is skipped while one is being written): the
    # resume then starts afresh, and must match all the same
    saved = False
    while time.time() - t0 < 600:
        saved = ck.is_dir() and any(n.isdigit() for n in os.listdir(ck))
        if saved or p.poll() is not None or ((out / "metrics.csv").is_file() and len(_rows(out / "metrics.csv")) >= 6):
            break
        time.sleep(0.02)
    assert p.poll() is None, "the run finished before it could be killed"
    os.kill(p.pid, signal.SIGKILL)
    p.communicate()
    killed_rows = _rows(out / "metrics.csv")
    assert len(killed_rows) < 12
    r = _train(["--resume", str(out), "--no-eval"])
    so, se = r.communicate(timeout=900)
    assert r.returncode == 0, se[-4000:]
    assert not saved or "resumed" in se
    a, b = _rows(full / "metrics.csv"), _rows(out / "metrics.csv")
    assert [x["env_steps"] for x in a] == [x["env_steps"] for x in b]
    for x, y in zip(a, b):
        for k in x:
            if k in WALL:
                continue
            assert x[k] == y[k], (x["env_steps"], k, x[k], y[k])


def test_evaluate_cli(full_run, tmp_path):
    _, out, _, _ = full_run
    npz = tmp_path / "e.npz"
    cache = tmp_path / "xla"
    # the oldest checkpoint kept (an evaluation's save may be skipped while the one before writes)
    from stt_rl.checkpoint import Checkpointer
    mgr = Checkpointer(out / "checkpoints", create=False)
    first = int(mgr.meta(min(mgr.steps()))["env_steps"])
    mgr.close()
    r = subprocess.run([sys.executable, "-m", "stt_rl.evaluate", str(out), "--episodes", "30",
                        "--out", str(npz), "--checkpoint", str(first), "--no-figures", "--compile-cache", str(cache)],
                       env=_env(), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-4000:]
    assert np.load(npz)["states"].shape[0] == 30
    ev = json.loads((out / "eval.json").read_text())
    assert ev["episodes"] == 30 and ev["checkpoint"] == str(first) and ev["checkpoint_env_steps"] == first
    assert any(n.startswith("jit_evaluate") for n in os.listdir(cache))  # the folder of --compile-cache
    r = subprocess.run([sys.executable, "-m", "stt_rl.evaluate", str(out), "--checkpoint", "123"],
                       env=_env(), capture_output=True, text=True, timeout=600)
    assert r.returncode == 2 and "no checkpoint at 123 env steps; there are" in r.stderr


def test_cli_errors(tmp_path):
    r = subprocess.run([sys.executable, "-m", "stt_rl.train", "tests/data/quickstart_fixed.toml", "sac.nope=1"],
                       env=_env(), capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "valid keys of [sac]" in r.stderr


@pytest.mark.parametrize("override, message", [
    ("tube.path=nope.json", "config error: tube.path: no such file: nope.json"),
    ("aids.tube_starts_rates=true", "config error: aids.tube_starts_rates needs aids.tube_starts > 0"),
    ("aids.tube_starts_window=[0.0,2.0]", "config error: aids.tube_starts_window needs aids.tube_starts > 0"),
    ("sac.tube_starts=0.5", "config error: sac.tube_starts has moved to aids.tube_starts"),
    ("sac.train_episode_length=1.0", "config error: sac.train_episode_length has moved to aids.episode_length"),
    ("sac.obs_scale=[1.0]", "config error: sac.obs_scale has 1 entries; the state ('x', 'y', 'theta') has 3"),
    ("env.overrides.auto_reset=true", "config error: env.overrides.auto_reset: not an override of a training run"),
])
def test_cli_errors_found_while_building_the_run(tmp_path, capsys, override, message):
    from stt_rl.train import main

    assert main(["tests/data/quickstart_fixed.toml", override, f"run.out_dir={tmp_path / 'run'}"]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "run").exists() or not os.listdir(tmp_path / "run")  # a failed start leaves nothing


def test_fresh_run_refuses_a_directory_that_holds_a_run(tmp_path, capsys):
    """Issue 19: a tube.json (here another spec's) in run.out_dir is never trained on by a fresh run."""
    from stt_rl.train import main

    for held in ("tube.json", "metrics.csv", "checkpoints/1"):
        run = tmp_path / held.replace("/", "_")
        (run / held).parent.mkdir(parents=True, exist_ok=True)
        (run / held).write_text("{}") if "." in held else (run / held).mkdir()
        assert main(["tests/data/quickstart_fixed.toml", *TINY, f"run.out_dir={run}"]) == 2
        err = capsys.readouterr().err
        assert f"config error: run.out_dir: {run} already holds a run ({held.split('/')[0]}" in err
        assert "--resume" in err and len(err.strip().splitlines()) == 1


def test_resume_and_evaluate_refuse_a_tube_made_for_another_spec(full_run, tmp_path, capsys):
    import shutil

    from stt_rl.evaluate import main as evaluate_main
    from stt_rl.train import main as train_main

    _, full, _, _ = full_run
    run = tmp_path / "moved"
    shutil.copytree(full, run)
    record = json.loads((run / "run.json").read_text())
    assert set(record) >= {"spec_sha256", "tube"} and record["tube"]["settings"]["shape"] == "ball"
    cfg = (run / "config.toml").read_text()
    (run / "config.toml").write_text(cfg.replace("F[4,5] in(G)", "F[3,5] in(G)"))  # another spec
    assert train_main(["--resume", str(run), "--no-eval"]) == 2
    assert "its tube.json was made for another spec than the config's" in capsys.readouterr().err
    assert evaluate_main([str(run), "--episodes", "4"]) == 2
    assert "made for another spec" in capsys.readouterr().err
    (run / "config.toml").write_text(cfg.replace("width_weight = 1.0", "width_weight = 0.5"))  # other settings
    assert evaluate_main([str(run), "--episodes", "4"]) == 2
    assert "made for another [tube] settings" in capsys.readouterr().err


def test_inline_spec_errors_name_the_config_file(tmp_path, capsys):
    from stt_rl.train import main

    text = open("experiments/quickstart.toml").read()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("F[4,5] in(G)", "F[4,5] in(Goal)"))
    assert main([str(bad), f"run.out_dir={tmp_path / 'run'}"]) == 2
    err = capsys.readouterr().err
    line = next(i for i, ln in enumerate(bad.read_text().splitlines(), 1) if ln.startswith("formula"))
    assert f"spec error: {bad}, line {line}, column" in err and "key 'spec.formula'" in err and "Goal" in err
    bad.write_text(text.replace("O = { x = [4, 5]", "O = { z = [4, 5]"))
    assert main([str(bad), f"run.out_dir={tmp_path / 'run'}"]) == 2
    err = capsys.readouterr().err
    assert f"spec error: {bad}, key 'spec.regions.O.z': unknown variable 'z'" in err
