"""Smoke runs of the cart-pole configs (experiments/cartpole*.toml, experiments/paper/cartpole.toml): each trains a couple of
thousand steps with tiny networks in-process, evaluates, and writes its report (metrics.csv,
eval.json, eval.npz); the paper-like figure script draws from the eval.npz. MJX configs are checked
for loading only unless STT_RL_SMOKE_MJX=1 (MJX on CPU compiles slowly)."""
import glob
import importlib.util
import json
import os

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIGS = sorted(glob.glob(os.path.join(ROOT, "experiments", "cartpole*.toml"))) + [
    os.path.join(ROOT, "experiments", "paper", "cartpole.toml")]
# A cart-pole episode is 1000 steps: 2 episodes of 2 envs, one evaluation of 4 rollouts.
STEPS = 2000
TINY = [
    "sac.num_envs=2", "sac.batch_size=32", "sac.updates_per_step=1", "sac.hidden_sizes=[8]",
    "sac.learning_starts=200", "sac.buffer_size=4000", "run.eval_episodes=4",
    "run.final_eval_episodes=4", "run.stop_at_satisfaction=false", "run.keep_checkpoints=1",
    "run.tensorboard=false", "run.figures=false", "run.progress=false",
    f"run.total_steps={STEPS}", f"run.eval_every={STEPS}",
]


def _figure_module():
    path = os.path.join(ROOT, "experiments", "figures", "cartpole_figure.py")
    spec = importlib.util.spec_from_file_location("cartpole_figure", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _report_module():
    spec = importlib.util.spec_from_file_location("experiments_report", os.path.join(ROOT, "experiments", "report.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_configs_exist():
    names = {os.path.basename(p) for p in CONFIGS}
    assert {"cartpole.toml", "cartpole_time_unaware.toml", "cartpole_funnel.toml",
            "cartpole_sparse.toml", "cartpole_mjx.toml"} <= names, names


@pytest.mark.parametrize("path", CONFIGS, ids=[os.path.relpath(p, os.path.join(ROOT, "experiments")) for p in CONFIGS])
def test_config_smoke(path, tmp_path):
    from stt_rl import config as config_mod
    from stt_rl.evaluate import evaluate_run
    from stt_rl.train import train

    cfg = config_mod.load(path, TINY + [f"run.out_dir={tmp_path}"])
    assert cfg.env.name == "cartpole" and cfg.run.out_dir == str(tmp_path)
    if cfg.env.backend == "mjx" and os.environ.get("STT_RL_SMOKE_MJX") != "1":
        pytest.skip("MJX on CPU: config loads; set STT_RL_SMOKE_MJX=1 to train it")
    res = train(cfg, str(tmp_path))
    assert res["env_steps"] >= STEPS
    assert (tmp_path / "metrics.csv").is_file()
    s = evaluate_run(str(tmp_path), figures=False)
    assert s["episodes"] == 4 and 0.0 <= s["satisfaction"] <= 1.0
    assert s["input_limit_kept"], s
    ev = json.load(open(tmp_path / "eval.json"))
    assert ev["reward"] == cfg.reward.kind and ev["time_aware"] == cfg.sac.time_aware
    if path == os.path.join(ROOT, "experiments", "cartpole.toml"):
        out = _figure_module().draw(str(tmp_path), str(tmp_path / "fig.png"))
        assert os.path.getsize(out) > 0
        # the disturbance curve, merged into a JSON that already holds another case's curve
        kept = {"case": "turtlebot", "episodes": 4, "margin": 0.5, "points": [{"bound": 0.0, "satisfaction": 1.0}]}
        curves = tmp_path / "disturbance.json"
        curves.write_text(json.dumps([kept]))
        _report_module().main(["robustness", str(tmp_path), "--bounds", "0,0.01", "--episodes", "4", "--merge",
                               "--json", str(curves), "--out", str(tmp_path / "disturbance.png")])
        got = json.loads(curves.read_text())
        assert [c["case"] for c in got] == ["turtlebot", "cartpole"] and got[0] == kept
        assert [p["bound"] for p in got[1]["points"]] == [0.0, 0.01]
