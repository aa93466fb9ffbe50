"""The public spec suite (benchmarks/spec_suite): its configs are minimal training configs that
parse, cover the three systems, and the runner's smoke run (--quick) writes a well-formed report."""
from __future__ import annotations

import json
import math
import os
import re
import sys
import tomllib

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from benchmarks.spec_suite import runs, suite  # noqa: E402

NAMES = suite.list_specs()
# The minimal config: these tables and keys, nothing else (the defaults must do the rest).
MINIMAL = {"env": {"name"}, "spec": {"variables", "horizon", "formula", "regions", "initial"},
           "tube": {"shape"}, "run": {"total_steps", "eval_episodes", "out_dir", "stop_at_satisfaction"}}


def _doc(name):
    with open(suite.SPECS_DIR / f"{name}.toml", "rb") as f:
        return tomllib.load(f)


def test_suite_size_and_systems():
    envs_ = [_doc(n)["env"]["name"] for n in NAMES]
    assert len(NAMES) >= 16
    for system in ("turtlebot", "cartpole", "spacecraft"):
        assert envs_.count(system) >= 5, system
    assert all(n.startswith(e + "_") for n, e in zip(NAMES, envs_))


@pytest.mark.parametrize("name", NAMES)
def test_config_is_minimal_and_parses(name):
    from stt_rl import config as config_mod
    from stt_rl import stl

    doc = _doc(name)
    assert set(doc) == set(MINIMAL)
    for sec, keys in MINIMAL.items():
        assert set(doc[sec]) <= keys, (sec, set(doc[sec]) - keys)
    assert doc["tube"]["shape"] in ("rect", "ball")
    assert doc["run"]["out_dir"] == f"runs/spec_suite/{name}" and doc["run"]["stop_at_satisfaction"] is True
    cfg = config_mod.load(str(suite.SPECS_DIR / f"{name}.toml"))
    assert cfg.env.name == doc["env"]["name"]
    assert doc["spec"].get("until", "paper") in ("paper", "standard")
    spec = stl.spec_from_dict({k: v for k, v in doc["spec"].items() if k != "until"}, text=doc["spec"]["formula"])
    assert spec.formula.horizon <= spec.horizon <= 60.0
    assert set(spec.initial) == set(spec.variables)  # every start state is bounded
    with open(suite.SPECS_DIR / f"{name}.toml") as f:
        first = f.readline()
    assert first.startswith("# ") and len(first) > 40  # the comment: task, feasibility, difficulty


def test_coverage():
    """The suite covers until, release, either-or, G F and F G nesting, and horizons of 50-60 s."""
    text = {n: _doc(n)["spec"]["formula"] for n in NAMES}
    horizon = {n: float(_doc(n)["spec"]["horizon"]) for n in NAMES}
    for op in (" U[", " R[", ") | ", "G[", "F["):
        assert any(op in f for f in text.values()), op
    assert any(re.search(r"G\[[^]]*\] F\[", f) for f in text.values())  # G[a,b] F[c,d]: recurrence
    assert any(re.search(r"F\[[^]]*\] G\[", f) for f in text.values())  # F[a,b] G[c,d]: persistence
    for system in ("turtlebot", "spacecraft"):
        assert any(n.startswith(system) and horizon[n] >= 50 for n in NAMES), system
    hanging = [n for n in NAMES if _doc(n)["env"]["name"] == "cartpole"
               and abs(sum(_doc(n)["spec"]["initial"]["theta"]) / 2 - math.pi) < 0.2]
    assert len(hanging) >= 3


def test_readers(tmp_path):
    m = tmp_path / "metrics.csv"
    m.write_text("env_steps,wall_time_s,eval_satisfaction,eval_input_ratio_max\n"
                 "100,5.0,,\n200,9.5,0.5,0.8\n300,12.0,1.0,0.9\n400,14.0,0.9,0.7\n")
    r = runs.read_metrics(m)
    assert r["reached"] and r["time_to_100_s"] == 12.0 and r["env_steps_at_100"] == 300
    assert r["evaluations"] == 3 and r["last_eval_satisfaction"] == 0.9 and r["last_eval_input_ratio_max"] == 0.7
    assert runs.read_metrics(tmp_path / "none.csv")["reached"] is False
    s = tmp_path / "seeds.csv"
    s.write_text("env_steps,wall_time_s,seed,eval_satisfaction\n10,3.0,0,1.0\n10,3.0,1,0.5\n20,4.0,1,1.0\n")
    per = runs.read_seeds(s, [0, 1, 2])
    assert per[0]["time_to_100_s"] == 3.0 and per[1]["time_to_100_s"] == 4.0 and not per[2]["reached"]
    t = tmp_path / "tube.json"
    t.write_text(json.dumps({"margin": 0.2, "coefficients": {"lower": [[1.0]]},
                             "synthesis": {"time_solve_s": 0.5, "time_verify_s": 0.25, "time_total_s": 1.0},
                             "reference": {"time_plan_s": 2.0, "peak_input": 0.8}}))
    tube = runs.read_tube(t)
    assert tube["tube_time_s"] == 3.0 and tube["tube_time_keys"] == ["synthesis.time_total_s", "reference.time_plan_s"]
    assert tube["tube_margin"] == 0.2
    t.write_text(json.dumps({"synthesis": {"time_solve_s": 0.5, "time_verify_s": 0.25}}))
    assert runs.read_tube(t)["tube_time_s"] == 0.75
    # a planned tube (stt_rl.plan): its total covers the MILP warm start, so nothing is counted twice
    t.write_text(json.dumps({"synthesis": {"time_total_s": 19.0},
                             "plan": {"time_milp_s": 1.0, "time_plan_s": 15.0, "time_tube_s": 3.0, "time_total_s": 19.0}}))
    assert runs.read_tube(t)["tube_time_s"] == 19.0 and runs.read_tube(t)["tube_time_keys"] == ["plan.time_total_s"]
    assert runs.tube_time_from_log("x\ntube: synthesized Tube(rect ...) in 2.3 s\n") == 2.3
    recs = [{"reached": True, "time_to_100_s": 10.0, "tube_time_s": 1.0, "final_satisfaction": 1.0,
             "last_eval_satisfaction": 1.0, "input_ratio_max": 0.5, "status": "reached"},
            {"reached": False, "time_to_100_s": None, "tube_time_s": 2.0, "final_satisfaction": None,
             "last_eval_satisfaction": 0.4, "input_ratio_max": 0.9, "status": "not reached"}]
    u = suite.summarize(recs)
    assert u["seeds_at_100"] == 1 and u["time_to_100_median_s"] is None  # median of (10, inf)
    assert u["satisfaction_min"] == 0.4 and u["input_ratio_max"] == 0.9 and u["tube_time_median_s"] == 1.5
    assert suite.summarize(recs[:1] * 3)["time_to_100_median_s"] == 10.0


def test_feasibility_check_one_spec():
    """The hand-made controller satisfies the quick spec from every sampled start."""
    from benchmarks.spec_suite import check_feasible

    r = check_feasible.check(suite.QUICK_SPEC, samples=16)
    assert r["satisfied"] == 1.0 and r["robustness_min"] > 0.1 and 0 < r["input_ratio_max"] <= 1.0
    assert set(check_feasible.REFERENCES) == set(NAMES)


def test_budget_kills_the_run(tmp_path):
    res = suite.main(["--quick", "--budget-s", "2", "--final-eval-grace-s", "0", "--out", str(tmp_path / "k.json"),
                      "--runs-dir", str(tmp_path / "runs")])
    (run,) = res["specs"][0]["runs"]
    assert run["killed"] == "budget" and run["status"] == "not reached" and not run["reached"]
    assert run["process_wall_s"] < 60


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("spec_suite") / "quick.json"
    res = suite.main(["--quick", "--out", str(out)])
    return out, res


def test_quick_report(quick):
    out, res = quick
    data = json.loads(out.read_text())
    assert data == json.loads(json.dumps(res))
    assert data["benchmark"] == "spec_suite" and data["quick"] is True and data["seeds"] == [0]
    m = data["machine"]
    assert m["cpu_count"] >= 1 and m["jax"] and m["backend"] and m["platform"] and m["date"]
    assert data["counts"]["failed"] == 0, [r.get("log_tail") for s in data["specs"] for r in s["runs"]]
    (spec,) = data["specs"]
    assert spec["name"] == suite.QUICK_SPEC and spec["env"] == "spacecraft"
    (run,) = spec["runs"]
    assert run["status"] in suite.STATUSES and run["killed"] is None and run["returncode"] == 0
    assert run["evaluations"] >= 1 and 0.0 <= run["last_eval_satisfaction"] <= 1.0
    assert 0.0 <= run["final_satisfaction"] <= 1.0 and run["final_episodes"] == 16
    assert 0.0 < run["input_ratio_max"] <= 1.0 + 1e-6 and run["input_ratio_source"] == "eval.json"
    assert 0.0 < run["tube_time_s"] < 120 and run["tube_time_keys"] and run["tube_margin"] > 0
    assert run["tube_time_log_s"] is not None and run["tube_time_log_s"] >= 0
    assert run["reached"] == (run["time_to_100_s"] is not None)
    if run["reached"]:
        assert 0 < run["time_to_100_s"] <= run["process_wall_s"] + 1
    u = spec["summary"]
    assert u["seeds"] == 1 and u["seeds_at_100"] in (0, 1) and u["failed"] == 0
    assert data["summary"][suite.QUICK_SPEC].startswith(f"{u['seeds_at_100']}/1 at 100%")
    md = out.with_suffix(".md").read_text()
    assert f"| {suite.QUICK_SPEC} | spacecraft | 10 s |" in md and "jax " in md


def test_reread_joins_results_and_reads_the_tube_times_again(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "tube.json").write_text(json.dumps({"synthesis": {"time_total_s": 19.0}, "plan": {"time_total_s": 19.0}}))
    rec = {"seed": 0, "run_dir": str(run), "reached": True, "time_to_100_s": 50.0, "tube_time_s": 38.0,
           "final_satisfaction": 1.0, "last_eval_satisfaction": 1.0, "input_ratio_max": 0.5, "status": "reached"}
    name = suite.list_specs()[0]
    base = {"quick": False, "command": "c1", "wall_s": 10.0, "seeds": [0], "vmap_seeds": False, "budget_s": 300.0,
            "compile_cache": "cold", "overrides": [], "machine": {}}
    spec = {"name": name, "env": "x", "horizon_s": 1.0, "runs": [dict(rec)]}
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps({**base, "specs": [{**spec, "runs": [dict(rec, status="failed", reached=False)]}]}))
    b.write_text(json.dumps({**base, "command": "c2", "specs": [spec]}))
    out = suite.main(["--reread", str(a), str(b), "--out", str(tmp_path / "j.json")])
    (s,) = out["specs"]
    assert s["runs"][0]["status"] == "reached" and s["runs"][0]["tube_time_s"] == 19.0  # b replaced a; re-read
    assert s["summary"]["tube_time_median_s"] == 19.0 and out["wall_s"] == 20.0
    assert "--reread" in (tmp_path / "j.md").read_text()
    a.write_text(json.dumps({**base, "complete": False, "specs": [spec]}))  # a partial file, completed by b
    out = suite.main(["--reread", str(a), str(b), "--out", str(tmp_path / "k.json")])
    assert "complete" not in out and "partial" not in (tmp_path / "k.md").read_text()


def test_partial_results_survive_a_stopped_suite(tmp_path, monkeypatch):
    """The results so far are written after every spec, so a suite killed mid-way keeps them."""
    first, second = NAMES[:2]
    rec = {"seed": 0, "run_dir": str(tmp_path), "reached": True, "time_to_100_s": 5.0, "tube_time_s": 1.0,
           "final_satisfaction": 1.0, "last_eval_satisfaction": 1.0, "input_ratio_max": 0.5, "status": "reached"}

    def fake_run_spec(name, *args, **kwargs):
        if name == second:
            raise KeyboardInterrupt  # the budget's kill, as the outer timeout would
        return [dict(rec)]

    monkeypatch.setattr(suite, "run_spec", fake_run_spec)
    monkeypatch.setattr(suite, "machine_info", lambda: {})
    out = tmp_path / "s.json"
    with pytest.raises(KeyboardInterrupt):
        suite.main(["--only", f"{first},{second}", "--seeds", "0", "--runs-dir", str(tmp_path / "r"),
                    "--out", str(out)])
    data = json.loads(out.read_text())
    assert data["complete"] is False and [s["name"] for s in data["specs"]] == [first]
    assert data["specs"][0]["summary"]["seeds_at_100"] == 1
    assert "partial: 1 specs so far" in out.with_suffix(".md").read_text()


HELDOUT = suite.SPECS_DIR.parent / "heldout"


@pytest.mark.parametrize("path", sorted(HELDOUT.rglob("*.toml")), ids=lambda p: p.stem)
def test_heldout_configs_are_minimal_and_parse(path):
    """The held-out specs (benchmarks/spec_suite/heldout, and heldout/infeasible): a new user's
    minimal configs, with nothing but the env's name, the spec (its until semantics included),
    the tube's shape and out_dir (and, for the specs on a changed system, that system's own
    parameters: [env] overrides)."""
    from stt_rl import config as config_mod
    from stt_rl import stl

    with open(path, "rb") as f:
        doc = tomllib.load(f)
    assert set(doc) == {"env", "spec", "tube", "run"}
    assert set(doc["env"]) in ({"name"}, {"name", "overrides"})
    assert set(doc["tube"]) == {"shape"} and set(doc["run"]) == {"out_dir"}
    # overrides change the system's model parameters only, never the spec's horizon or initial set
    assert not set(doc["env"].get("overrides", {})) & {"horizon", "initial", "dt"}
    assert config_mod.load(str(path)).env.name == doc["env"]["name"]
    assert doc["spec"].get("until", "paper") in ("paper", "standard")
    spec = stl.spec_from_dict({k: v for k, v in doc["spec"].items() if k != "until"}, text=doc["spec"]["formula"])
    assert spec.formula.horizon <= spec.horizon
    # an initial set over every variable, or none (the env's own: tb_errands_default_start)
    assert set(spec.initial) in (set(spec.variables), set())
