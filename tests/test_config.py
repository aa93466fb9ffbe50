"""Config: TOML loading, CLI overrides, and the errors a user sees."""
import tomllib

import pytest

from stt_rl import config as C


def test_defaults_and_overrides():
    cfg = C.load(None, ["sac.num_envs=4096", "run.seed=3", "sac.hidden_sizes=[64,32]",
                        "sac.learning_rate=1e-3", "sac.layer_norm=true", "env.backend=mjx",
                        'run.out_dir="runs/x y"', "env.overrides.disturbance=0.01",
                        "sac.target_entropy=-0.5", "reward.gains=[1,2]"])
    assert cfg.sac.num_envs == 4096 and cfg.run.seed == 3
    assert cfg.sac.hidden_sizes == (64, 32)
    assert cfg.sac.learning_rate == 1e-3 and cfg.sac.layer_norm is True
    assert cfg.env.backend == "mjx" and cfg.run.out_dir == "runs/x y"
    assert cfg.env.overrides == {"disturbance": 0.01}
    assert cfg.reward.gains == (1.0, 2.0) and isinstance(cfg.reward.gains[0], float)
    with pytest.raises(Exception):
        cfg.sac.num_envs = 3  # frozen


def test_round_trip_through_toml(tmp_path):
    cfg = C.load(None, ["sac.hidden_sizes=[8]", "spec.formula='G[0,1] x >= 0'", "spec.variables=['x']",
                        "spec.horizon=1.0", "tube.degree=4", "tube.eta.x=0.2", "tube.target_width=1.5",
                        "aids.tube_lookahead=[0.1]", "aids.episode_length=1.0", "run.compile_cache=false"])
    assert cfg.tube.degree == 4 and cfg.tube.eta == {"x": 0.2} and cfg.tube.target_width == 1.5
    text = C.dumps(cfg)
    p = tmp_path / "c.toml"
    p.write_text(text)
    assert C.load(p) == cfg and C.load(p).source == str(p)


def test_paths_relative_to_config_file(tmp_path):
    d = tmp_path / "exp"
    d.mkdir()
    (d / "c.toml").write_text('[spec]\npath = "specs/a.toml"\n[tube]\npath = "/abs/t.json"\n')
    cfg = C.load(d / "c.toml")
    assert cfg.spec.path == str(d / "specs" / "a.toml")
    assert cfg.tube.path == "/abs/t.json"


def test_unknown_key_lists_valid_ones(tmp_path):
    with pytest.raises(C.ConfigError) as e:
        C.load(None, ["sac.num_env=4"])
    msg = str(e.value)
    assert "sac.num_env" in msg and "num_envs" in msg and "batch_size" in msg
    p = tmp_path / "c.toml"
    p.write_text("[sac]\nbogus = 1\n")
    with pytest.raises(C.ConfigError, match="valid keys of \\[sac\\].*updates_per_step"):
        C.load(p)


def test_unknown_section_lists_valid_ones(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("[trainer]\nx = 1\n")
    with pytest.raises(C.ConfigError, match="unknown section \\[trainer\\].*env, spec, tube, reward, sac, aids, run"):
        C.load(p)
    with pytest.raises(C.ConfigError, match="valid sections"):
        C.load(None, ["trainer.x=1"])


@pytest.mark.parametrize("override, key", [
    ("sac.num_envs=1.5", "sac.num_envs"),
    ("sac.num_envs=true", "sac.num_envs"),
    ("sac.layer_norm=1", "sac.layer_norm"),
    ("sac.hidden_sizes=256", "sac.hidden_sizes"),
    ("sac.hidden_sizes=[256,'a']", "sac.hidden_sizes[1]"),
    ("sac.gamma=fast", "sac.gamma"),
    ("run.out_dir=3", "run.out_dir"),
])
def test_type_error_names_the_key(override, key):
    with pytest.raises(C.ConfigError) as e:
        C.load(None, [override])
    assert str(e.value).startswith(key + ":")


def test_type_error_in_file_names_the_key(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("[run]\ntotal_steps = \"many\"\n")
    with pytest.raises(C.ConfigError, match="run.total_steps: expected int"):
        C.load(p)


@pytest.mark.parametrize("bad", ["sac", "num_envs=3", "sac.num_envs", "sac.num_envs=", ".x=1",
                                 "sac.hidden_sizes=[1,", "sac.num_envs==3"])
def test_bad_override_syntax(bad):
    with pytest.raises(C.ConfigError, match="bad override|not a TOML value|expected"):
        C.load(None, [bad])


def test_subkey_of_non_table_is_an_error():
    with pytest.raises(C.ConfigError, match="not a table"):
        C.load(None, ["sac.num_envs.x=3"])


def test_quickstart_config_loads():
    cfg = C.load("experiments/quickstart.toml")  # minimal: the rest is chosen by the run
    assert cfg.spec.formula and cfg.tube.shape == "ball" and cfg.tube.plan
    assert cfg.run.total_steps > 0 and cfg.tube.width_weight is None and cfg.sac.gamma is None
    fixed = C.load("tests/data/quickstart_fixed.toml")  # every setting explicit
    assert fixed.run.total_steps > 0 and fixed.tube.width_weight == 1.0 and fixed.tube.target_width == 1.5


@pytest.mark.parametrize("old, new", sorted(C.MOVED.items()))
def test_moved_keys_name_their_new_place(old, new, tmp_path):
    key = f"{old[0]}.{old[1]}"
    with pytest.raises(C.ConfigError, match=f"{key} has moved to {new}"):
        C.load(None, [f"{key}=1"])
    p = tmp_path / "old.toml"
    p.write_text(f"[{old[0]}]\n{old[1]} = 1\n")
    with pytest.raises(C.ConfigError, match=f"{p}: {key} has moved to {new}"):
        C.load(p)


def test_tube_options_is_an_error_naming_the_flat_form(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("[tube]\nshape = 'ball'\noptions = { width_weight = 1.0 }\n")
    for args in ((p,), (None, ["tube.options.width_weight=1.0"]), (None, ["tube.options={}"])):
        with pytest.raises(C.ConfigError, match="tube.options is gone: give the synthesis settings as keys of \\[tube\\]"):
            C.load(*args)


def test_tube_keys_are_the_synthesis_settings():
    """[tube] takes exactly the spec file's [tube] keys (SynthesisSettings' fields), path and
    the planner's keys."""
    import dataclasses

    from stt_rl.task import PLAN_KEYS
    from stt_rl.tubes import SynthesisSettings

    assert {f.name for f in dataclasses.fields(C.TubeConfig)} - {"path"} - set(PLAN_KEYS) == \
        {f.name for f in dataclasses.fields(SynthesisSettings)}


@pytest.mark.parametrize("value", ['"/tmp/cache"', '"auto"', '""', "1"])
def test_compile_cache_is_only_on_or_off(value, tmp_path):
    with pytest.raises(C.ConfigError, match="run.compile_cache: true or false.*--compile-cache DIR"):
        C.load(None, [f"run.compile_cache={value}"])
    p = tmp_path / "c.toml"
    p.write_text(f"[run]\ncompile_cache = {value}\n")
    with pytest.raises(C.ConfigError, match="only switches the cache on or off"):
        C.load(p)


@pytest.mark.parametrize("content, message", [
    (b"\xff\xfe[sac]\n", "not a UTF-8 text file"),
    (b"[sac\n", "Expected ']'"),
])
def test_unreadable_config_is_a_one_line_error(tmp_path, content, message):
    p = tmp_path / "c.toml"
    p.write_bytes(content)
    with pytest.raises(C.ConfigError, match=message):
        C.load(p)
    with pytest.raises(C.ConfigError, match="cannot read the config"):
        C.load(tmp_path / "missing.toml")
    with pytest.raises(C.ConfigError, match="cannot read the config"):
        C.load(tmp_path)


def test_every_committed_config_loads():
    import glob

    paths = glob.glob("experiments/*.toml") + glob.glob("experiments/baselines/*.toml") + \
        glob.glob("experiments/results/*/config.toml")
    assert len(paths) >= 17
    for p in paths:
        C.load(p)


@pytest.mark.parametrize("override, key", [
    ("sac.learning_rate=-1e-3", "sac.learning_rate"), ("sac.gamma=1.5", "sac.gamma"),
    ("sac.num_envs=0", "sac.num_envs"), ("sac.hidden_sizes=[]", "sac.hidden_sizes"),
    ("sac.hidden_sizes=[64, 0]", r"sac.hidden_sizes\[1\]"), ("aids.tube_starts=1.5", "aids.tube_starts"),
    ("reward.gains=[1.0, -2.0]", r"reward.gains\[1\]"), ("run.seed=-1", "run.seed"),
    ("tube.input_fraction=0", "tube.input_fraction"), ("sac.tau=nan", "sac.tau"),
    ("env.dt=0", "env.dt"), ("run.total_steps=0", "run.total_steps"),
])
def test_out_of_range_values_name_their_key(override, key):
    with pytest.raises(C.ConfigError, match=f"^{key}: expected"):
        C.load(None, [override])


def test_bounds_of_a_config_hold_for_its_defaults():
    C.check(C.load(None))  # the defaults are within every bound
    with pytest.raises(ValueError, match="not a bound"):
        C.bound("between 0 and 1")


def test_a_spec_initial_set_over_some_state_variables_keeps_the_envs_default_for_the_rest(tmp_path, capsys):
    # A spec's unlisted variables are free; the system still starts somewhere: the env's default
    # interval for each, and a note that names them.
    from stt_rl import task
    cfg_path = tmp_path / "c.toml"
    cfg_path.write_text('[env]\nname = "cartpole"\n[spec]\nvariables = ["x", "theta"]\nhorizon = 4.0\n'
                        'formula = "G[0,4] abs(theta) <= 0.3"\ninitial = { x = [-0.2, 0.2], theta = [-0.05, 0.05] }\n'
                        '[tube]\nshape = "rect"\n')
    cfg = task.load_config(str(cfg_path))
    env_cfg = task.env_config(cfg, task.spec_of(cfg))
    init = {k: tuple(v) for k, v in env_cfg.initial.items()}
    assert list(init) == ["x", "x_dot", "theta", "theta_dot"]
    assert init["x"] == (-0.2, 0.2) and init["theta"] == (-0.05, 0.05)
    assert init["x_dot"] == (-0.05, 0.05) and init["theta_dot"] == (-0.05, 0.05)  # the cart-pole's defaults
    err = capsys.readouterr().err
    assert "leaves x_dot, theta_dot free" in err and "x_dot in [-0.05, 0.05]" in err
    # A spec over every state variable: its own box, and no note.
    cfg_path.write_text('[env]\nname = "cartpole"\n[spec]\nvariables = ["x", "x_dot", "theta", "theta_dot"]\n'
                        'horizon = 4.0\nformula = "G[0,4] abs(theta) <= 0.3"\ninitial = { x = [-0.2, 0.2], '
                        'x_dot = [0, 0], theta = [-0.05, 0.05], theta_dot = [0, 0] }\n[tube]\nshape = "rect"\n')
    cfg = task.load_config(str(cfg_path))
    env_cfg = task.env_config(cfg, task.spec_of(cfg))
    assert tuple(env_cfg.initial["x_dot"]) == (0.0, 0.0)
    assert "free" not in capsys.readouterr().err


def test_a_formula_that_holds_on_every_signal_gets_a_note(capsys):
    from stt_rl import stl
    from stt_rl.stl.constant import check_constant
    spec = stl.spec_from_dict({"variables": ["x"], "horizon": 2.0, "formula": "G[0,1] (x >= 1) & F[0,1] (x <= 0) -> true"})
    check_constant(spec)
    err = capsys.readouterr().err
    assert "holds on every signal" in err and "precedence" in err
    check_constant(stl.spec_from_dict({"variables": ["x"], "horizon": 2.0, "formula": "F[0,1] (x <= 0)"}))
    assert capsys.readouterr().err == ""
