"""Vmapped seeds (sac.num_seeds): the run logs each seed's evaluations in seeds.csv, and the
time-to-satisfaction benchmark reads each seed's first 100% from it."""
import csv
import subprocess
import sys

import numpy as np
import pytest

from benchmarks.time_to_satisfaction import first_satisfaction_per_seed, run_vmapped

TINY = [
    "sac.num_envs=16", "sac.batch_size=32", "sac.updates_per_step=1", "sac.hidden_sizes=[16,16]",
    "sac.learning_starts=800", "sac.buffer_size=20000", "run.total_steps=3200",
    "run.eval_every=1600", "run.eval_episodes=20", "run.stop_at_satisfaction=false",
    "run.tensorboard=false", "run.figures=false", "sac.num_seeds=2", "run.seed=5",
]


def test_first_satisfaction_per_seed(tmp_path):
    p = tmp_path / "seeds.csv"
    rows = [(100, 1.5, 3, 0.5), (100, 1.5, 4, 1.0), (200, 2.5, 3, 1.0), (200, 2.5, 4, 0.9),
            (300, 3.5, 3, 1.0), (300, 3.5, 4, 1.0)]
    with open(p, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["env_steps", "wall_time_s", "seed", "eval_satisfaction", "eval_robustness_mean",
                    "eval_robustness_min"])
        for r in rows:
            w.writerow([*r, 0.1, 0.0])
    got = first_satisfaction_per_seed(p, [3, 4, 5])
    assert [g["seed"] for g in got] == [3, 4, 5]
    assert got[0]["time_to_satisfaction_s"] == 2.5 and got[0]["env_steps_at_satisfaction"] == 200
    assert got[1]["time_to_satisfaction_s"] == 1.5 and got[1]["evaluations"] == 3  # first, not last
    assert not got[2]["reached"] and got[2]["evaluations"] == 0
    with pytest.raises(ValueError, match="consecutive"):
        run_vmapped("x.toml", [0, 2], tmp_path, [], timeout=1, final_eval=False)


def test_vmapped_run_writes_seeds_csv(tmp_path):
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "stt_rl.train", "tests/data/quickstart_fixed.toml", *TINY,
                        f"run.out_dir={out}", "--no-eval"], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-4000:]
    seeds = list(csv.DictReader(open(out / "seeds.csv")))
    evals = [m for m in csv.DictReader(open(out / "metrics.csv")) if m["eval_satisfaction"]]
    assert [int(s["seed"]) for s in seeds] == [5, 6] * len(evals)
    for i, m in enumerate(evals):
        pair = seeds[2 * i: 2 * i + 2]
        assert {s["env_steps"] for s in pair} == {m["env_steps"]}
        np.testing.assert_allclose(np.mean([float(s["eval_satisfaction"]) for s in pair]),
                                   float(m["eval_satisfaction"]), atol=1e-9)
        np.testing.assert_allclose(np.mean([float(s["eval_robustness_mean"]) for s in pair]),
                                   float(m["eval_robustness_mean"]), rtol=1e-6)


def test_residual_summary_reads_the_same_scan(tmp_path):
    """benchmarks/residual.py's summary: each seed's first 100% and best, the tracker's 0-step
    judgement, from time_to_satisfaction's one scan of the CSV."""
    from benchmarks.residual import summarize

    (tmp_path / "seeds.csv").write_text(
        "env_steps,wall_time_s,seed,eval_satisfaction\n0,10,0,0.5\n0,10,1,0.4\n6400,20,0,1.0\n"
        "6400,20,1,0.9\n12800,30,0,0.95\n12800,30,1,0.97\n")
    s = summarize(str(tmp_path), 2)
    assert s["tracker_satisfaction"] == 0.5 and s["seeds_at_100"] == 1 and s["last_env_steps"] == 12800
    assert s["seeds"]["0"] == {"best": 1.0, "first_100_env_steps": 6400, "first_100_s": 20.0}
    assert s["seeds"]["1"] == {"best": 0.97, "first_100_env_steps": None, "first_100_s": None}
