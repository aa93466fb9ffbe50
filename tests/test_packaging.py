"""Packaging: the `stt-rl` console script, the package list and data, the LICENSE, the silenced
warp probe, the gymnasium wrapper, and (with STT_RL_TEST_WHEEL=1, slow) a wheel installed in a
fresh venv that runs `stt-rl --help` and the MJX cart-pole smoke run."""
from __future__ import annotations

import importlib.util
import os
import pathlib
import shutil
import subprocess
import sys
import tomllib

import numpy as np
import pytest

import envs
from stt_rl import cli

ROOT = pathlib.Path(__file__).resolve().parent.parent
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_cli_help_lists_the_subcommands(capsys):
    assert cli.main(["--help"]) == 0
    out = capsys.readouterr().out
    for name in ("train", "evaluate", "export", "render", "tubes", "stl"):
        assert f"\n  {name} " in out
    assert cli.main([]) == 2  # no subcommand: the usage, and a usage error
    assert cli.main(["fly"]) == 2
    assert "unknown subcommand 'fly'" in capsys.readouterr().err
    assert cli.main(["--version"]) == 0 and "stt-rl 0." in capsys.readouterr().out


def test_cli_dispatches_to_each_module(capsys, tmp_path):
    for name in ("train", "evaluate", "render", "tubes", "stl"):
        try:
            status = cli.main([name, "--help"])
        except SystemExit as e:  # argparse's --help exits, unless the module's main catches it
            status = e.code
        assert status == 0, name
        assert "usage:" in capsys.readouterr().out
    exp = ROOT / "experiments"  # a real subcommand, through to its exit status
    assert cli.main(["tubes", "verify", str(exp / "tubes" / "phi1.json"), str(exp / "specs" / "phi1.toml")]) == 0
    assert cli.main(["tubes", "verify", str(tmp_path / "none.json"), str(exp / "specs" / "phi1.toml")]) == 2
    if importlib.util.find_spec("stt_rl.export") is None:
        assert cli.main(["export", str(tmp_path)]) == 2
        assert "not available" in capsys.readouterr().err


def test_entry_point_extras_and_license():
    assert PYPROJECT["project"]["scripts"] == {"stt-rl": "stt_rl.cli:main"}
    extras = PYPROJECT["project"]["optional-dependencies"]
    assert {"test", "bench", "render", "gym"} <= set(extras)
    assert all("==" in req for req in extras["render"] + extras["gym"])  # pinned to verified versions
    assert PYPROJECT["project"]["license"] == {"text": "MIT"}
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("MIT License") and "the stt-rl authors" in text
    assert "## [Unreleased]" in (ROOT / "CHANGELOG.md").read_text()


def test_every_package_in_the_tree_is_listed():
    listed = set(PYPROJECT["tool"]["setuptools"]["packages"])
    # what a wheel is built from: the committed files (git), else every .py in the tree
    p = subprocess.run(["git", "ls-files", "stt_rl", "envs"], cwd=ROOT, capture_output=True, text=True)
    files = ([pathlib.Path(f) for f in p.stdout.split()] if p.returncode == 0 and p.stdout else
             [f.relative_to(ROOT) for top in ("stt_rl", "envs") for f in (ROOT / top).rglob("*.py")])
    found = {".".join(f.parent.parts) for f in files if f.suffix == ".py"}
    assert found - listed == set(), f"add these packages to pyproject's [tool.setuptools] packages: {sorted(found - listed)}"
    assert PYPROJECT["tool"]["setuptools"]["package-dir"] == {"envs.assets": "assets"}


def test_assets_are_package_data_with_an_override(tmp_path, monkeypatch):
    monkeypatch.delenv("STT_RL_ASSETS", raising=False)
    path = envs.assets_dir()
    for name in ("turtlebot", "cartpole", "spacecraft"):
        assert (path / f"{name}.xml").is_file()
    patterns = PYPROJECT["tool"]["setuptools"]["package-data"]["envs.assets"]
    for f in (ROOT / "assets").iterdir():  # every model file (and what it references) ships
        if f.suffix != ".py":
            assert any(f.match(p) for p in patterns), f"{f.name} is not in envs.assets' package-data"
    copy = tmp_path / "models"
    shutil.copytree(ROOT / "assets", copy)
    monkeypatch.setenv("STT_RL_ASSETS", str(copy))
    assert envs.assets_dir() == copy
    monkeypatch.setenv("STT_RL_ASSETS", str(tmp_path / "nowhere"))
    with pytest.raises(FileNotFoundError, match="from \\$STT_RL_ASSETS"):
        envs.assets_dir()


def test_warp_probe_lines_are_dropped_and_nothing_else():
    p = subprocess.run([sys.executable, "-c", "import envs, stt_rl.train; print('ready')"], cwd=ROOT,
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "Failed to import" not in p.stdout + p.stderr and p.stdout.strip().endswith("ready")

    import io

    from envs._quiet import _DropLines

    sink = io.StringIO()
    out = _DropLines(sink, ("Failed to import warp:",))
    print("Failed to import warp: No module named 'warp'", file=out)
    print("a real message", file=out)
    out.write("partial ")
    out.write("line\nFailed to import warp: again\n")
    out.flush()
    assert sink.getvalue() == "a real message\npartial line\n"


def test_gym_wrapper_is_a_gymnasium_env():
    pytest.importorskip("gymnasium")
    from gymnasium.utils.env_checker import check_env

    from stt_rl.gym import GymEnv, make_gym_env

    env = envs.make("spacecraft", horizon=0.5, auto_reset=False)
    g = GymEnv(env, seed=0)
    check_env(g, skip_render_check=True)
    obs, _ = g.reset(seed=3)
    assert obs.shape == (4,) and obs[-1] == 0.0  # [w, t / t_f]
    steps, done = 0, False
    while not done:
        obs, r, term, trunc, _ = g.step(g.action_space.sample())
        steps += 1
        done = term or trunc
    assert trunc and not term and steps == 5
    make = make_gym_env(env, features=lambda o: o[..., :3] * 2.0)
    a, b = make(), make()
    assert a._c is b._c and a.observation_space.shape == (3,)  # one compiled reset and step
    np.testing.assert_allclose(a.reset(seed=1)[0], 2.0 * g.reset(seed=1)[0][:3], rtol=1e-6)


# ------------------------------------------------------------------ a wheel in a fresh venv (slow)

@pytest.mark.slow
@pytest.mark.skipif(not os.environ.get("STT_RL_TEST_WHEEL"), reason="slow (a fresh venv pulls the "
                    "pinned dependencies): set STT_RL_TEST_WHEEL=1")
def test_wheel_installs_and_runs_the_mjx_smoke_run(tmp_path):
    wheels, venv = tmp_path / "wheel", tmp_path / "venv"
    run = lambda *cmd, **kw: subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kw)
    p = run(sys.executable, "-m", "pip", "wheel", ROOT, "-w", wheels, "--no-deps", "-q", timeout=900)
    assert p.returncode == 0, p.stderr[-3000:]
    shutil.rmtree(ROOT / "build", ignore_errors=True)
    (whl,) = wheels.glob("stt_rl-*.whl")
    p = run("python3", "-m", "venv", venv, timeout=300)
    assert p.returncode == 0, p.stderr
    p = run(venv / "bin" / "pip", "install", "-q", whl, timeout=1800)
    assert p.returncode == 0, p.stderr[-3000:]
    exe = venv / "bin" / "stt-rl"
    p = run(exe, "--help", timeout=300)
    assert p.returncode == 0 and "render" in p.stdout, p.stderr[-3000:]
    # The MJX cart-pole config with its spec and tube, outside the repository.
    exp = tmp_path / "exp"
    (exp / "specs").mkdir(parents=True)
    (exp / "tubes").mkdir()
    shutil.copy(ROOT / "experiments" / "cartpole_mjx.toml", exp)
    shutil.copy(ROOT / "experiments" / "specs" / "phi2.toml", exp / "specs")
    shutil.copy(ROOT / "experiments" / "tubes" / "phi2_reference.json", exp / "tubes")
    out = tmp_path / "run"
    p = run(exe, "train", exp / "cartpole_mjx.toml", "sac.num_envs=8", "sac.batch_size=32",
            "sac.hidden_sizes=[16,16]", "sac.updates_per_step=1", "sac.learning_starts=80",
            "run.total_steps=160", "run.eval_every=160", "run.eval_episodes=2", "run.final_eval_episodes=2",
            "run.tensorboard=false", "run.figures=false", f"run.out_dir={out}",
            cwd=tmp_path, timeout=3000, env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"})
    assert p.returncode == 0, p.stderr[-3000:]
    assert (out / "metrics.csv").is_file() and (out / "eval.json").is_file()
    assert "Failed to import" not in p.stdout + p.stderr
    p = run(venv / "bin" / "python", "-c", "import envs; print(envs.assets_dir())", cwd=tmp_path, timeout=600)
    assert str(venv) in p.stdout, p.stdout + p.stderr  # the installed package data, not the repo's
