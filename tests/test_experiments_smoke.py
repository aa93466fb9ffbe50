"""Smoke runs of the case-study configs (experiments/turtlebot*.toml, spacecraft*.toml): each
trains a few thousand steps with tiny networks in-process, evaluates, and writes its report
(metrics.csv, eval.json); experiments/report.py then turns the run dirs into the results table.
MJX configs are checked for loading only unless STT_RL_SMOKE_MJX=1 (MJX on CPU compiles slowly)."""
import glob
import importlib.util
import json
import os

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIGS = sorted(glob.glob(os.path.join(ROOT, "experiments", "turtlebot*.toml"))
                 + glob.glob(os.path.join(ROOT, "experiments", "spacecraft*.toml")))
TINY = [
    "sac.num_envs=8", "sac.batch_size=32", "sac.updates_per_step=1", "sac.hidden_sizes=[8]",
    "sac.learning_starts=400", "sac.buffer_size=4000", "run.eval_episodes=8",
    "run.final_eval_episodes=8", "run.stop_at_satisfaction=false", "run.keep_checkpoints=1",
    "run.tensorboard=false", "run.figures=false", "run.progress=false",
]


def _report():
    spec = importlib.util.spec_from_file_location("experiments_report", os.path.join(ROOT, "experiments", "report.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _steps(cfg_path):
    # a bit over one episode: 350 steps x 8 envs (turtlebot), 150 x 8 (spacecraft)
    return 3200 if "turtlebot" in os.path.basename(cfg_path) else 1600


@pytest.mark.parametrize("path", CONFIGS, ids=[os.path.basename(p) for p in CONFIGS])
def test_config_smoke(path, tmp_path):
    from stt_rl import config as config_mod
    from stt_rl.evaluate import evaluate_run
    from stt_rl.train import train

    n = _steps(path)
    cfg = config_mod.load(path, TINY + [f"run.total_steps={n}", f"run.eval_every={n}",
                                        f"run.out_dir={tmp_path}"])
    assert cfg.run.out_dir == str(tmp_path)
    if cfg.env.backend == "mjx" and os.environ.get("STT_RL_SMOKE_MJX") != "1":
        pytest.skip("MJX on CPU: config loads; set STT_RL_SMOKE_MJX=1 to train it")
    res = train(cfg, str(tmp_path))
    assert res["env_steps"] >= n
    assert res["session"] is not None  # eval_episodes == final_eval_episodes
    # The training process's own state and evaluator give the same evaluation as a fresh build.
    fresh = evaluate_run(str(tmp_path), figures=False)
    s = evaluate_run(str(tmp_path), figures=False, session=res["session"])
    same = {k: v for k, v in fresh.items() if isinstance(v, (int, float)) and "time" not in k}
    assert same and {k: s[k] for k in same} == same
    assert s["episodes"] == 8 and 0.0 <= s["satisfaction"] <= 1.0
    assert s["input_limit_kept"], s
    ev = json.load(open(tmp_path / "eval.json"))
    assert ev["reward"] == cfg.reward.kind and ev["time_aware"] == cfg.sac.time_aware
    rep = _report()
    row = rep.run_row(str(tmp_path))
    assert row["case"] == cfg.env.name and row["episodes"] == 8
    md = rep.markdown(rep.aggregate([row]))
    assert cfg.env.name in md


def test_minimal_quickstart_config_trains_to_satisfaction(tmp_path):
    """experiments/quickstart.toml is a minimal config ([env] name, an inline spec, [tube] shape,
    [run] out_dir and a step cap): the tube is planned for the turtlebot and every other setting
    comes from the defaults (stt_rl.task.resolve). It must reach 100% satisfaction, judged by the
    monitor on the evaluation rollouts (fewer than the config's 1000, to keep CI short)."""
    from stt_rl import train as train_mod

    out = tmp_path / "qs"
    assert train_mod.main(["experiments/quickstart.toml", f"run.out_dir={out}", "run.eval_episodes=200",
                           "run.final_eval_episodes=200", "run.tensorboard=false", "run.figures=false",
                           "run.progress=false"]) == 0
    ev = json.load(open(out / "eval.json"))
    tube = json.load(open(out / "tube.json"))
    assert tube["reference"]["peak_input_ratio"] <= 0.85 + 1e-6  # the planned reference's inputs
    assert ev["episodes"] == 200 and ev["satisfaction"] == 1.0, ev["satisfaction"]


@pytest.mark.parametrize("path", sorted(glob.glob(os.path.join(ROOT, "experiments", "minimal", "*.toml"))),
                         ids=lambda p: os.path.basename(p))
def test_the_minimal_case_configs_are_minimal(path):
    """experiments/minimal/*.toml: the case studies from the env's name, the spec, the tube's
    shape and out_dir alone (README, "Case studies"); each loads, its spec file resolves."""
    import tomllib

    from stt_rl import task as task_mod

    with open(path, "rb") as f:
        doc = tomllib.load(f)
    assert {k: sorted(v) for k, v in doc.items()} == {"env": ["name"], "spec": ["path"], "tube": ["shape"],
                                                      "run": ["out_dir"]}
    cfg = task_mod.load_config(path)
    spec = task_mod.spec_of(cfg)
    assert cfg.tube.plan is not False and spec.horizon > 0 and cfg.aids.reference_feedback is None
