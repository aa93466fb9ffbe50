"""sac.preset (``stt_rl.defaults.PRESETS``): "cpu" and "gpu" fill the SAC keys a config leaves
out, explicit values win, "auto" follows JAX's backend, an unknown name is a one-line config
error, and benchmarks/gpu/preset_compare.py. Nothing here trains or compiles a trainer: the
configs are resolved (``stt_rl.task.resolve``) on the quick start's planned tube, loaded from
tests/data."""
from __future__ import annotations

import dataclasses
import json
import os
import tomllib

import jax
import pytest

from stt_rl import config as C
from stt_rl import defaults as D
from stt_rl import task as task_mod
from stt_rl import tubes
from stt_rl.config import ConfigError, SACConfig
from stt_rl.train import main as train_main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
QUICKSTART = os.path.join(ROOT, "experiments", "quickstart.toml")  # a minimal config: no [sac]
FIXED = os.path.join(ROOT, "tests", "data", "quickstart_fixed.toml")  # every [sac] key pinned
TUBE = os.path.join(ROOT, "tests", "data", "planned_quickstart_tube.json")
TRACEBACK = "Traceback (most recent call last)"


@pytest.fixture(scope="module")
def built():
    """The quick start's spec, env config and planned tube (loaded, not planned)."""
    cfg = task_mod.load_config(QUICKSTART, [f"tube.path={TUBE}"])
    spec = task_mod.spec_of(cfg)
    env_cfg = task_mod.env_config(cfg, spec)
    return spec, env_cfg, tubes.load(TUBE)


def _resolve(built, path=QUICKSTART, overrides=(), **run):
    spec, env_cfg, tube = built
    cfg = task_mod.load_config(path, [f"tube.path={TUBE}", *overrides])
    if run:
        cfg = cfg.replace(run=dataclasses.replace(cfg.run, **run))
    return cfg, task_mod.resolve(cfg, spec, tube, env_cfg)


def test_the_table():
    assert set(D.PRESETS) == {"cpu", "gpu"} and D.PRESET_CHOICES == ("auto", "cpu", "gpu")
    for row in D.PRESETS.values():
        assert set(D.PRESET_KEYS) | {"eval_vector_steps", "budget_scale"} == set(row)
    # "cpu" is the defaults of the versions before the preset
    assert {k: D.PRESETS["cpu"][k] for k in D.PRESET_KEYS} == dict(
        num_envs=64, batch_size=256, updates_per_step=8, learning_rate=1e-3, buffer_size=500_000,
        learning_starts=3200)
    assert D.PRESETS["cpu"]["eval_vector_steps"] == 0 and D.PRESETS["cpu"]["budget_scale"] == 1
    g = D.PRESETS["gpu"]
    assert g["buffer_size"] >= 1000 * g["num_envs"]  # 1000 vector steps at least
    assert g["learning_starts"] >= max(g["batch_size"], 4 * g["num_envs"])
    # the keys a preset fills default to None, so that it can tell them from explicit ones
    assert all(getattr(SACConfig(), k) is None for k in D.PRESET_KEYS) and SACConfig().preset == "auto"


@pytest.mark.parametrize("name", ["cpu", "gpu"])
def test_a_preset_fills_the_keys_left_out(built, name):
    given, cfg = _resolve(built, overrides=[f"sac.preset={name}"], total_steps=None, eval_every=None)
    p = D.PRESETS[name]
    assert cfg.sac.preset == name
    assert {k: getattr(cfg.sac, k) for k in D.PRESET_KEYS} == {k: p[k] for k in D.PRESET_KEYS}
    # the budget and the cadence: the CPU rule (horizon 5 s at dt 0.1: 50 steps), then the preset's
    assert cfg.run.total_steps == 400_000 * p["budget_scale"]
    assert cfg.run.eval_every == max(6400, p["eval_vector_steps"] * p["num_envs"])
    assert cfg.sac.actor_starts == cfg.run.eval_every  # the tracker's burn-in ends at the first evaluation
    # the run directory's config.toml records the preset chosen and its values
    text = C.dumps(cfg)
    assert f'preset = "{name}"' in text and f"num_envs = {p['num_envs']}" in text
    assert C.from_dict(tomllib.loads(text)).sac == cfg.sac
    line = D.preset_line(given, cfg)
    assert line.startswith(f"sac.preset: {name}; from it: num_envs={p['num_envs']}, ") and "auto" not in line


def test_the_cpu_preset_keeps_the_earlier_defaults(built):
    """quickstart.toml as before the preset: 64 envs, evaluations every 6400 env steps, its budget."""
    _, cfg = _resolve(built, overrides=["sac.preset=cpu"])
    assert (cfg.sac.num_envs, cfg.sac.buffer_size, cfg.run.eval_every, cfg.run.total_steps) == (64, 500_000, 6400, 25_600)


def test_the_gpu_cadence_stays_within_a_pinned_budget(built):
    g = D.PRESETS["gpu"]
    _, cfg = _resolve(built, overrides=["sac.preset=gpu"])  # quickstart.toml pins 25.6k env steps
    assert cfg.run.total_steps == 25_600
    assert cfg.run.eval_every == min(25_600, max(6400, g["eval_vector_steps"] * g["num_envs"]))
    small = (6400 + g["eval_vector_steps"] * g["num_envs"]) // 2  # between the default and the preset's cadence
    assert 6400 < small < g["eval_vector_steps"] * g["num_envs"]
    _, cfg = _resolve(built, overrides=["sac.preset=gpu", f"run.total_steps={small}"])
    assert cfg.run.total_steps == small and cfg.run.eval_every == small


def test_explicit_values_beat_the_preset(built):
    _, cfg = _resolve(built, overrides=["sac.preset=gpu", "sac.num_envs=16", "sac.learning_rate=3e-4",
                                        "run.eval_every=3200", "run.total_steps=9600"])
    assert (cfg.sac.num_envs, cfg.sac.learning_rate) == (16, 3e-4)
    assert (cfg.run.eval_every, cfg.run.total_steps) == (3200, 9600)
    assert cfg.sac.batch_size == D.PRESETS["gpu"]["batch_size"]  # the rest from the preset


def test_a_config_that_pins_its_keys_is_the_same_under_any_preset(built):
    _, cpu = _resolve(built, FIXED, ["sac.preset=cpu"])
    _, gpu = _resolve(built, FIXED, ["sac.preset=gpu"])
    assert (cpu.sac.preset, gpu.sac.preset) == ("cpu", "gpu")
    assert dataclasses.replace(gpu.sac, preset="cpu") == cpu.sac and gpu.run == cpu.run
    assert (cpu.sac.num_envs, cpu.sac.buffer_size, cpu.run.eval_every) == (64, 200_000, 16_000)
    given = task_mod.load_config(FIXED, [f"tube.path={TUBE}", "sac.preset=gpu"])
    assert D.preset_line(given, gpu) == "sac.preset: gpu; the config gives every key it sets"


@pytest.mark.parametrize("backend, name", [("cpu", "cpu"), ("gpu", D.AUTO_ON_GPU), ("cuda", D.AUTO_ON_GPU),
                                           ("rocm", D.AUTO_ON_GPU), ("tpu", "cpu")])
def test_auto_follows_the_backend(built, monkeypatch, backend, name):
    monkeypatch.setattr(jax, "default_backend", lambda: backend)
    given, cfg = _resolve(built)  # sac.preset left out: "auto"
    assert given.sac.preset == "auto" and cfg.sac.preset == name
    assert cfg.sac.num_envs == D.PRESETS[name]["num_envs"]
    assert D.preset_line(given, cfg).startswith(f"sac.preset: {name} (auto: JAX's backend is {backend!r}); ")


def test_auto_on_this_machine_is_cpu(built):
    assert jax.default_backend() == "cpu"
    assert D.preset_name("auto") == "cpu" and _resolve(built)[1].sac.preset == "cpu"


def test_a_sac_config_handed_to_the_trainer_gets_the_preset():
    """make_train fills what a SACConfig built in code leaves out (benchmarks/cost_model.py does)."""
    sc = D.apply_preset(SACConfig(num_envs=16, hidden_sizes=(8,)))
    assert sc.preset == "cpu" and sc.num_envs == 16 and sc.learning_rate == 1e-3 and sc.batch_size == 256
    assert D.apply_preset(SACConfig(preset="gpu")).num_envs == D.PRESETS["gpu"]["num_envs"]
    with pytest.raises(ConfigError, match="sac.preset = 'big'; choose one of auto, cpu, gpu"):
        D.apply_preset(SACConfig(preset="big"))


def _run(argv, capsys):
    try:
        rc = train_main(argv)
    except SystemExit as e:
        rc = e.code
    return rc, capsys.readouterr().err


@pytest.fixture
def no_trainer(monkeypatch):
    def refuse(*a, **k):
        raise AssertionError("reached sac.make_train: the error should come first")
    monkeypatch.setattr(task_mod.sac, "make_train", refuse)


@pytest.mark.parametrize("how", ["override", "file"])
def test_an_unknown_preset_is_a_one_line_error(how, capsys, tmp_path, no_trainer):
    if how == "override":
        argv = [FIXED, "sac.preset=fast"]
    else:
        cfg = tmp_path / "c.toml"
        cfg.write_text(open(QUICKSTART).read() + '\n[sac]\npreset = "fast"\n')
        argv = [str(cfg)]
    rc, err = _run(argv + [f"run.out_dir={tmp_path / 'run'}"], capsys)
    assert rc == 2 and TRACEBACK not in err, err
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "config error:" in lines[0] and "sac.preset = 'fast'; choose one of auto, cpu, gpu" in lines[0]
    assert not (tmp_path / "run").exists()


def test_the_run_log_names_the_preset(capsys, tmp_path, monkeypatch):
    """stt_rl.train prints the preset's line once the run is built, before it writes config.toml
    (stopped there: nothing is compiled)."""
    def stop(*a, **k):
        raise ConfigError("stopped before the run's files")
    monkeypatch.setattr(C, "dumps", stop)
    rc, err = _run([QUICKSTART, f"tube.path={TUBE}", "sac.num_envs=32", "run.tensorboard=false",
                    f"run.out_dir={tmp_path / 'run'}"], capsys)
    assert rc == 2 and "config error: stopped before the run's files" in err, err
    lines = [ln for ln in err.splitlines() if ln.startswith("sac.preset:")]
    assert lines == ["sac.preset: cpu (auto: JAX's backend is 'cpu'); from it: batch_size=256, updates_per_step=8, "
                     "learning_rate=0.001, buffer_size=500000, learning_starts=3200"], err


# --------------------------------------------------------------------------- preset_compare.py


def _tts(times, phases, reached=3, runs=None) -> dict:
    return {"benchmark": "time_to_satisfaction", "configs": [
        {"name": name, "seeds": 3, "reached": reached, "median_s": t, "phases_median_s": phases, "runs": runs or []}
        for name, t in times.items()]}


def test_preset_compare_on_a_fabricated_pair(tmp_path, capsys):
    from benchmarks.gpu import preset_compare as pc

    ph = {"imports": 2.0, "build": 1.0, "tube": 0.5, "tracing": 4.0, "compilation": 10.0,
          "training": 20.0, "evaluation": 2.0, "total": 40.0}
    cpu = _tts({"spacecraft": 40.0, "turtlebot": 60.0, "cartpole": None}, ph, reached=2)
    # the gpu side with per-run timings: one seed never got there (infinite in the median)
    run = lambda t, comp: {"reached": t is not None, "time_to_satisfaction_s": t,  # noqa: E731
                           "timings": {"phases_s": {"imports": 2.0, "build": 1.0, "tube": 0.5,
                                                    "tracing": 4.5, "compilation": comp, "training": 5.0}}}
    gpu = _tts({"spacecraft": 22.0, "turtlebot": 30.0}, ph)
    gpu["configs"][0]["runs"] = [run(22.0, 12.0), run(24.0, 12.0), run(None, 12.0)]
    a, b = tmp_path / "time_to_satisfaction_preset_cpu_gpu.json", tmp_path / "time_to_satisfaction_preset_gpu_gpu.json"
    a.write_text(json.dumps(cpu))
    b.write_text(json.dumps(gpu))
    rows = pc.compare(cpu, gpu)
    assert [r["name"] for r in rows] == ["spacecraft", "turtlebot"]  # cartpole is not in both
    sc, tb = rows
    assert sc["a_median_s"] == 40.0 and sc["b_median_s"] == 22.0 and sc["ratio"] == pytest.approx(40 / 22)
    assert sc["a_after_compile_s"] == pytest.approx(40 - 17.5)          # from phases_median_s
    assert sc["b_after_compile_s"] == pytest.approx(24.0 - 20.0)        # per run: [2, 4, inf] -> 4
    assert sc["ratio_after_compile"] == pytest.approx(22.5 / 4.0)
    assert tb["b_after_compile_s"] == pytest.approx(30 - 17.5) and tb["a_reached"] == "2/3"
    out = tmp_path / "rows.json"
    assert pc.main(["--compare", str(a), str(b), "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "cpu s" in text and "gpu s" in text and "spacecraft" in text and "1.82" in text
    assert json.loads(out.read_text()) == json.loads(json.dumps(rows))
    assert pc.after_compilation({"median_s": None, "phases_median_s": ph}) is None


def test_preset_compare_overrides_are_the_table():
    from benchmarks.gpu import preset_compare as pc

    paper = [os.path.join(ROOT, "experiments", "paper", f"{c}.toml") for c in ("spacecraft", "turtlebot")]
    g = D.PRESETS["gpu"]
    ovs = pc.overrides("gpu", paper)
    pinned = max(C.load(p).run.eval_every for p in paper)  # the phase keeps a sparser cadence the configs pin
    assert ovs[0] == "sac.preset=gpu"
    assert ovs[-1] == f"run.eval_every={max(g['eval_vector_steps'] * g['num_envs'], pinned)}"
    cfg = C.load(paper[0], ovs)  # as the phase runs it: exactly the gpu row
    assert {k: getattr(cfg.sac, k) for k in D.PRESET_KEYS} == {k: g[k] for k in D.PRESET_KEYS}
    assert pc.overrides("cpu", paper) == ["sac.preset=cpu"] + [f"sac.{k}={D.PRESETS['cpu'][k]!r}" for k in D.PRESET_KEYS]
