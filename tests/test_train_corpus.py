"""A malformed-input corpus for `python -m stt_rl.train` and `python -m stt_rl.evaluate` (issue 19):
each case runs the CLI's `main(argv)` in-process and asserts exit 2 with one line on stderr that
names the culprit (the file, key or option), or a correct result. Nearly all fail while the config
is loaded, before anything is built or compiled; the rest fail while the run is assembled (spec,
env, tube), still before any compilation."""
from __future__ import annotations

import dataclasses
import math
import os
import typing

import pytest

from stt_rl import checkpoint as ckpt
from stt_rl import config as C
from stt_rl import task as task_mod
from stt_rl.evaluate import main as evaluate_main
from stt_rl.train import main as train_main

Q = "tests/data/quickstart_fixed.toml"
TUBE = os.path.abspath("tests/data/planned_quickstart_tube.json")
TRACEBACK = "Traceback (most recent call last)"


def _run(main, argv, capsys) -> tuple[int, str]:
    """(exit code, stderr) of a CLI's main(argv); argparse's exit comes as SystemExit."""
    try:
        rc = main(argv)
    except SystemExit as e:
        rc = e.code
    return rc, capsys.readouterr().err


def _one_line_error(rc, err, *needles, excerpt: bool = False):
    """Exit 2 and one line naming `needles`; with `excerpt`, a spec error's quoted source line
    and caret may follow it."""
    assert rc == 2, err
    assert TRACEBACK not in err
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == (3 if excerpt else 1), err
    for n in needles:
        assert n in lines[0], (n, lines[0])


@pytest.fixture(autouse=True)
def _nothing_compiles(monkeypatch):
    """No case gets as far as making the SAC trainer (whose functions compile)."""
    def refuse(*a, **k):
        raise AssertionError("the corpus case reached sac.make_train: it should fail earlier")
    monkeypatch.setattr(task_mod.sac, "make_train", refuse)


# --------------------------------------------------------------------------- ranges of every key


def _outside(sec: str, key: str):
    """Values outside the BOUNDS of sec.key (and non-finite ones for a float key)."""
    b = C.BOUNDS[sec][key]
    tp = typing.get_type_hints(C.SECTIONS[sec])[key]
    args = typing.get_args(tp) or (tp,)
    is_tuple = any(typing.get_origin(a) is tuple for a in args)
    elem = next((typing.get_args(a)[0] for a in args if typing.get_origin(a) is tuple), None)
    is_int = (elem or next(a for a in args if a is not type(None))) is int
    out = []
    if b.lo is not None:
        out.append(b.lo if b.lo_open else (b.lo - 1 if is_int else b.lo - 0.5))
    if b.hi is not None:
        out.append(b.hi if b.hi_open else (b.hi + 1 if is_int else b.hi + 0.5))
    if not is_int:
        out += [math.nan, math.inf]
    lit = lambda v: "nan" if isinstance(v, float) and math.isnan(v) else (  # noqa: E731
        "inf" if v == math.inf else repr(int(v) if is_int else float(v)))
    return [f"[{lit(v)}]" if is_tuple else lit(v) for v in out]


RANGE_CASES = [(f"{sec}.{key}={v}", f"{sec}.{key}")
               for sec, keys in C.BOUNDS.items() for key in keys for v in _outside(sec, key)]


@pytest.mark.parametrize("override, key", RANGE_CASES)
def test_every_out_of_range_value_is_refused_at_load(override, key, capsys, tmp_path):
    rc, err = _run(train_main, [Q, override, f"run.out_dir={tmp_path / 'run'}"], capsys)
    _one_line_error(rc, err, f"config error: {key}", "expected")
    assert not (tmp_path / "run").exists()


# --------------------------------------------------------------------------- the config file

BAD_FILES = [
    ("missing", None, "cannot read the config"),
    ("binary", b"\xff\xfe\x00\x01garbage", "not a UTF-8 text file"),
    ("latin1", "[run]\nout_dir = 'caf\xe9'\n".encode("latin-1"), "not a UTF-8 text file"),
    ("bad_toml", b"[sac\nnum_envs = 3\n", "Expected ']'"),
    ("dup_key", b"[sac]\nnum_envs = 3\nnum_envs = 4\n", "Cannot overwrite a value"),
    ("bare_value", b"[sac]\nnum_envs\n", "Expected '='"),
    ("empty", b"", "the config needs a spec"),
    ("comment_only", b"# nothing\n", "the config needs a spec"),
    ("unknown_section", b"[model]\nsize = 3\n", "unknown section [model]"),
    ("section_not_table", b"sac = 3\n", "[sac] must be a table"),
    ("unknown_key", b"[sac]\nnum_env = 3\n", "unknown key sac.num_env"),
    ("wrong_type", b"[sac]\nnum_envs = \"many\"\n", "sac.num_envs: expected int"),
    ("float_for_int", b"[sac]\nnum_envs = 2.5\n", "sac.num_envs: expected int"),
    ("bool_for_int", b"[sac]\nnum_envs = true\n", "sac.num_envs: expected int"),
    ("str_for_bool", b"[run]\nprogress = \"yes\"\n", "run.progress: expected bool"),
    ("list_for_str", b"[env]\nname = [\"a\"]\n", "env.name: expected str"),
    ("table_for_list", b"[sac]\nhidden_sizes = {a = 1}\n", "sac.hidden_sizes: expected list"),
    ("moved_key", b"[sac]\ntube_starts = 0.5\n", "sac.tube_starts has moved to aids.tube_starts"),
    ("tube_options", b"[tube]\noptions = {}\n", "tube.options is gone"),
    ("cache_path", b"[run]\ncompile_cache = \"/tmp/x\"\n", "run.compile_cache: true or false"),
    ("nan_in_file", b"[sac]\nlearning_rate = nan\n", "sac.learning_rate: expected a finite number"),
    ("neg_in_file", b"[run]\ntotal_steps = -1\n", "run.total_steps: expected an integer >= 1"),
]


@pytest.mark.parametrize("name, content, message", BAD_FILES, ids=[c[0] for c in BAD_FILES])
def test_a_bad_config_file_names_the_file(name, content, message, capsys, tmp_path):
    path = tmp_path / f"{name}.toml"
    if content is not None:
        path.write_bytes(content)
    rc, err = _run(train_main, [str(path), f"run.out_dir={tmp_path / 'run'}"], capsys)
    _one_line_error(rc, err, message)
    if name not in ("empty", "comment_only"):  # those name the missing key, not the file
        assert str(path) in err
    assert not (tmp_path / "run").exists()


def test_a_directory_as_config(capsys, tmp_path):
    rc, err = _run(train_main, [str(tmp_path)], capsys)
    _one_line_error(rc, err, str(tmp_path), "cannot read the config", "directory")


# --------------------------------------------------------------------------- overrides

OVERRIDES = [
    ("sac", "bad override 'sac'"),
    ("sac.num_envs", "bad override 'sac.num_envs'"),
    ("sac.num_envs=", "no value after '='"),
    ("=3", "bad override '=3'"),
    ("sac.hidden_sizes=[1,", "is not a TOML value"),
    ("nosuch.key=1", "unknown section 'nosuch'"),
    ("sac.nope=1", "unknown key sac.nope"),
    ("sac.hidden_sizes.a=1", "sac.hidden_sizes is not a table"),
    ("sac.num_envs=four", "sac.num_envs: expected int"),
    ("sac.num_envs=1e400", "sac.num_envs"),
    ("sac.hidden_sizes=64", "sac.hidden_sizes: expected list"),
    ("sac.hidden_sizes=[64,\"a\"]", "sac.hidden_sizes[1]: expected int"),
    ("sac.hidden_sizes=[]", "sac.hidden_sizes: expected at least one entry"),
    ("sac.obs_scale=[0,0,0]", "sac.obs_scale[0]: expected a finite number > 0"),
    ("sac.obs_scale=[1,-1,1]", "sac.obs_scale[1]"),
    ("reward.gains=[nan]", "reward.gains[0]"),
    ("run.seed=4294967296", "run.seed"),
    ("run.stop_at_satisfaction=1", "run.stop_at_satisfaction: expected bool"),
    ("run.compile_cache=/tmp/elsewhere", "run.compile_cache: true or false"),
    ("aids.action_repeat=0", "aids.action_repeat"),
    ("aids.tube_lookahead=[0.0]", "aids.tube_lookahead[0]"),
    ("env.overrides=3", "env.overrides: expected a table"),
    ("sac.action_repeat=2", "sac.action_repeat has moved to aids.action_repeat"),
    ("sac.tube_features=true", "sac.tube_features has moved to aids.tube_features"),
]


@pytest.mark.parametrize("override, message", OVERRIDES)
def test_a_bad_override_names_it(override, message, capsys, tmp_path):
    rc, err = _run(train_main, [Q, override, f"run.out_dir={tmp_path / 'run'}"], capsys)
    _one_line_error(rc, err, "config error:", message)
    assert not (tmp_path / "run").exists()


# --------------------------------------------------------------------------- rules between keys

RULES = [
    ("tube.shape=hex", "tube.shape = 'hex'; choose 'rect' or 'ball'"),
    ("env.backend=gpu", "env.backend = 'gpu'; choose one of"),
    ("reward.kind=dense", "reward.kind = 'dense'; choose one of"),
    ("spec.until=weak", "spec.until = 'weak'; choose one of"),
    ("tube.until=weak", "tube.until: expected one of 'paper', 'standard'"),
    ("spec.path=x.toml", "give either spec.path or an inline spec.formula, not both"),
    ("spec.formula=\"\"", "the config needs a spec"),
    ("aids.tube_starts_rates=true", "aids.tube_starts_rates needs aids.tube_starts > 0"),
    ("aids.tube_starts_window=[2.0,1.0]", "aids.tube_starts_window"),
    ("aids.tube_starts_window=[1.0]", "aids.tube_starts_window"),
    ("aids.tube_lookahead=[0.1]", "aids.tube_lookahead needs aids.tube_features = true"),
    ("aids.reference_input=true", "aids.reference_input needs aids.tube_features = true"),
    ("env.overrides.v_max=\"fast\"", "env.overrides.v_max: expected a number, got str 'fast'"),
    ("env.overrides.v_max=nan", "env.overrides.v_max: expected a finite number"),
    ("env.overrides.omega_max=-inf", "env.overrides.omega_max: expected a finite number"),
    ("env.overrides.v_max=true", "env.overrides.v_max: expected a number"),
    ("env.overrides.dt=0", "env.overrides.dt: expected a finite number > 0, got 0.0"),
    ("env.overrides.horizon=-5", "env.overrides.horizon: expected a finite number > 0"),
    ("env.overrides.substeps=0", "env.overrides.substeps: expected an integer >= 1, got 0"),
    ("env.overrides.substeps=2.5", "env.overrides.substeps: expected an integer, got 2.5"),
    ("env.overrides.reward_at=3", "env.overrides.reward_at: expected a string"),
    ("sac.num_devices=3", "sac.num_devices=3 must divide sac.num_envs=64"),
    ("sac.buffer_size=64", "sac.buffer_size=64 holds fewer than 2 steps"),
    ("tube.basis=fourier", "tube.basis"),
    ("tube.degree=\"3\"", "tube.degree"),
    ("env.overrides.auto_reset=true", "env.overrides.auto_reset: not an override of a training run"),
    ("env.overrides.tube=1", "env.overrides.tube: not an override of a training run"),
    ("env.overrides.reward_gains=[1]", "env.overrides.reward_gains"),
    ("env.overrides.time_feature=false", "env.overrides.time_feature"),
]


@pytest.mark.parametrize("override, message", RULES)
def test_rules_between_keys_are_checked_at_load(override, message, capsys, tmp_path):
    rc, err = _run(train_main, [Q, override, f"run.out_dir={tmp_path / 'run'}"], capsys)
    _one_line_error(rc, err, "config error:", message)
    assert not (tmp_path / "run").exists()


def test_tube_features_without_time(capsys):
    rc, err = _run(train_main, [Q, "sac.time_aware=false", "aids.tube_features=true"], capsys)
    _one_line_error(rc, err, "aids.tube_features needs sac.time_aware = true")


def test_seed_range_spans_the_seeds(capsys, tmp_path):
    rc, err = _run(train_main, [Q, "run.seed=4294967295", "sac.num_seeds=2"], capsys)
    _one_line_error(rc, err, "run.seed + sac.num_seeds - 1 must be < 2**32")


# --------------------------------------------------------------------------- found while assembling the run

BUILD = [
    ("env.name=x", "env.name: unknown environment 'x'"),
    ("env.overrides.bogus=1", "env.overrides: unknown TurtlebotConfig keys ['bogus']"),
    ("env.factory=nowhere.py:make", "env.factory"),
    ("env.factory=no_such_module_xyz:make", "env.factory"),
    ("tube.path=nope.json", "tube.path: no such file: nope.json"),
    (f"tube.path={os.path.abspath(Q)}", "is not a tube file"),
    ("sac.obs_scale=[1.0]", "sac.obs_scale has 1 entries; the state ('x', 'y', 'theta') has 3"),
    ("sac.obs_offset=[1.0,2.0]", "sac.obs_offset has 2 entries"),
    ("tube.shape=rect", "tube.shape = 'rect', but tube.path holds a ball tube"),
]


@pytest.mark.parametrize("override, message", BUILD)
def test_errors_while_the_run_is_assembled(override, message, capsys, tmp_path):
    argv = [Q, f"tube.path={TUBE}", override, f"run.out_dir={tmp_path / 'run'}"]
    rc, err = _run(train_main, argv, capsys)
    _one_line_error(rc, err, "error:", message)
    assert not (tmp_path / "run").exists()  # a failed start leaves nothing


def test_a_missing_spec_file(capsys, tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text('[spec]\npath = "nowhere.toml"\n')
    rc, err = _run(train_main, [str(cfg), f"run.out_dir={tmp_path / 'run'}"], capsys)
    _one_line_error(rc, err, "spec.path: no such file", "nowhere.toml")


def test_a_bad_spec_file_names_its_line(capsys, tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text('[spec]\nvariables = ["x"]\nhorizon = 1.0\nformula = "F[0,1] in(Nowhere)"\n'
                    '[spec.initial]\nx = [0, 1]\n')
    cfg = tmp_path / "c.toml"
    cfg.write_text(f'[spec]\npath = "{spec}"\n')
    rc, err = _run(train_main, [str(cfg), f"run.out_dir={tmp_path / 'run'}"], capsys)
    _one_line_error(rc, err, "spec error:", str(spec), "line 4", "Nowhere", excerpt=True)


def test_a_formula_that_holds_on_no_signal_is_refused(capsys, tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text('[env]\nname = "spacecraft"\n[spec]\nvariables = ["w1", "w2", "w3"]\nhorizon = 2.0\n'
                   'formula = "F[0,1] false & G[0,2] (w1 <= 1)"\n[tube]\nshape = "rect"\n')
    rc, err = _run(train_main, [str(cfg), f"run.out_dir={tmp_path / 'run'}"], capsys)
    _one_line_error(rc, err, "spec error:", str(cfg), "spec.formula", "holds on no signal")
    assert not (tmp_path / "run").exists()


# --------------------------------------------------------------------------- run.out_dir


def _out_dir_cases(tmp_path):
    f = tmp_path / "a_file"
    f.write_text("x")
    return {
        "a file": (str(f), "is a file, not a directory"),
        "under a file": (str(f / "run"), "is a file, not a directory"),
        "proc": ("/proc/stt-rl-run", "cannot write to"),  # root may write anywhere else
        "sys": ("/sys/stt-rl/run", "cannot write to"),
    }


def test_an_empty_out_dir(capsys):
    rc, err = _run(train_main, [Q, "run.out_dir="], capsys)
    _one_line_error(rc, err, "no value after '='")
    rc, err = _run(train_main, [Q, 'run.out_dir=""'], capsys)
    _one_line_error(rc, err, "config error: run.out_dir: empty")


@pytest.mark.parametrize("case", ["a file", "under a file", "proc", "sys"])
def test_an_unwritable_out_dir_is_refused_before_the_run_is_built(case, capsys, tmp_path, monkeypatch):
    out, message = _out_dir_cases(tmp_path)[case]
    built = []
    monkeypatch.setattr(task_mod, "build_task", lambda *a, **k: built.append(1))
    rc, err = _run(train_main, [Q, f"run.out_dir={out}"], capsys)
    _one_line_error(rc, err, "config error: run.out_dir", message)
    assert not built
    assert sorted(os.listdir(tmp_path)) == ["a_file"]  # the write test left nothing


def test_a_writable_out_dir_passes_and_leaves_nothing(tmp_path):
    from stt_rl.train import check_out_dir

    check_out_dir(str(tmp_path / "new" / "run"))
    check_out_dir(str(tmp_path))
    assert os.listdir(tmp_path) == []


# --------------------------------------------------------------------------- the train CLI's options

TRAIN_ARGS = [
    ([], "a CONFIG file (or --resume RUN_DIR) is required"),
    (["--resume"], "--resume: expected one argument"),
    (["--resume", "x", Q], "--resume takes no config or overrides"),
    (["--bogus", Q], "unrecognized arguments: --bogus"),
    (["--num-processes", "two", Q], "--num-processes: invalid int value"),
    (["--process-id", "1.5", Q], "--process-id: invalid int value"),
]


@pytest.mark.parametrize("argv, message", TRAIN_ARGS)
def test_train_options(argv, message, capsys):
    rc, err = _run(train_main, argv, capsys)
    _one_line_error(rc, err, "python -m stt_rl.train: error:", message)


def test_resume_of_what_is_not_a_run(capsys, tmp_path):
    for d, why in ((tmp_path / "none", "no config.toml"), (tmp_path, "no config.toml")):
        rc, err = _run(train_main, ["--resume", str(d)], capsys)
        _one_line_error(rc, err, f"--resume {d}", why)
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "config.toml").write_bytes(b"\xff\xfe")
    rc, err = _run(train_main, ["--resume", str(bad)], capsys)
    _one_line_error(rc, err, str(bad / "config.toml"), "not a UTF-8 text file")


# --------------------------------------------------------------------------- evaluate


@pytest.fixture
def run_dir(tmp_path):
    """A run directory with a config (the quick start on the committed tube) and, with
    `checkpoints`, one checkpoint (a stand-in state: every case fails before it is read)."""
    cfg = task_mod.load_config(Q, [f"tube.path={TUBE}", f"run.out_dir={tmp_path / 'run'}"])
    d = tmp_path / "run"
    d.mkdir()
    (d / "config.toml").write_text(C.dumps(cfg))
    return d


def _with_checkpoint(d):
    import jax.numpy as jnp

    mgr = ckpt.Checkpointer(d / "checkpoints", 3)
    mgr.save(2, {"a": jnp.ones(2)}, {"chunk": 2, "env_steps": 1600, "eval_satisfaction": 0.5})
    mgr.close()
    return d


EVAL_ARGS = [
    (["--episodes", "0"], "--episodes must be >= 1, got 0"),
    (["--episodes", "-3"], "--episodes must be >= 1"),
    (["--episodes", "many"], "--episodes: invalid int value"),
    (["--episodes", "1.5"], "--episodes: invalid int value"),
    (["--seed", "-1"], "--seed must be in [0, 2**32)"),
    (["--seed", "4294967296"], "--seed must be in [0, 2**32)"),
    (["--seed", "x"], "--seed: invalid int value"),
    (["--checkpoint", "newest"], "--checkpoint newest: expected best, last or the env-step count"),
    (["--checkpoint", "-800"], "--checkpoint -800: an env-step count is >= 0"),
    (["--checkpoint", "1.5"], "--checkpoint 1.5: expected best, last or the env-step count"),
    (["--checkpoint", ""], "--checkpoint : expected best, last"),
    (["--bogus"], "unrecognized arguments: --bogus"),
    (["--episodes"], "--episodes: expected one argument"),
]


@pytest.mark.parametrize("extra, message", EVAL_ARGS)
def test_evaluate_options(extra, message, run_dir, capsys):
    rc, err = _run(evaluate_main, [str(run_dir), *extra], capsys)
    _one_line_error(rc, err, "python -m stt_rl.evaluate: error:", message)


def test_evaluate_needs_a_run_dir(capsys):
    rc, err = _run(evaluate_main, [], capsys)
    _one_line_error(rc, err, "the following arguments are required: run_dir")


def test_evaluate_what_is_not_a_run(capsys, tmp_path):
    f = tmp_path / "f.txt"
    f.write_text("x")
    for d, why in ((tmp_path / "none", "no such directory"), (f, "not a directory"),
                   (tmp_path, "no config.toml")):
        rc, err = _run(evaluate_main, [str(d)], capsys)
        _one_line_error(rc, err, f"RUN_DIR {d}: not a run directory ({why})")


def test_evaluate_a_run_without_checkpoints(run_dir, capsys, monkeypatch):
    built = []
    monkeypatch.setattr(task_mod, "build_task", lambda *a, **k: built.append(1))
    rc, err = _run(evaluate_main, [str(run_dir)], capsys)
    _one_line_error(rc, err, f"{run_dir}: no checkpoint to evaluate", f"--resume {run_dir}")
    assert not built and not (run_dir / "checkpoints").exists()  # found before the run is rebuilt


def test_evaluate_a_checkpoint_that_is_not_there(run_dir, capsys, monkeypatch):
    _with_checkpoint(run_dir)
    monkeypatch.setattr(task_mod, "build_task", lambda *a, **k: pytest.fail("rebuilt the run"))
    rc, err = _run(evaluate_main, [str(run_dir), "--checkpoint", "800"], capsys)
    _one_line_error(rc, err, "--checkpoint 800: no checkpoint at 800 env steps; there are 1600")
    rc, err = _run(evaluate_main, [str(run_dir), "--checkpoint", "2"], capsys)  # a chunk, not steps
    _one_line_error(rc, err, "--checkpoint 2: no checkpoint at 2 env steps; there are 1600")


@pytest.mark.parametrize("where", ["a directory", "a missing directory", "proc"])
def test_evaluate_out_that_cannot_be_written(where, run_dir, capsys, monkeypatch, tmp_path):
    _with_checkpoint(run_dir)
    monkeypatch.setattr(task_mod, "build_task", lambda *a, **k: pytest.fail("rebuilt the run"))
    out = {"a directory": str(tmp_path), "a missing directory": str(tmp_path / "no" / "e.npz"),
           "proc": "/proc/e.npz"}[where]
    rc, err = _run(evaluate_main, [str(run_dir), "--out", out], capsys)
    _one_line_error(rc, err, f"--out {out}")
    assert not os.path.exists(tmp_path / "no")


@pytest.mark.parametrize("content, message", [
    (b"\xff\xfe", "not a UTF-8 text file"),
    (b"[sac\n", "Expected ']'"),
    (b"[sac]\nnum_envs = 0\n", "sac.num_envs: expected an integer >= 1"),
    (b"[run]\ncompile_cache = \"/tmp/x\"\n", "run.compile_cache: true or false"),
])
def test_evaluate_a_run_whose_config_is_broken(content, message, run_dir, capsys):
    (run_dir / "config.toml").write_bytes(content)
    rc, err = _run(evaluate_main, [str(run_dir)], capsys)
    _one_line_error(rc, err, str(run_dir / "config.toml"), message)


# --------------------------------------------------------------------------- accepted edge values


@pytest.mark.parametrize("override, key, value", [
    ("sac.gamma=1.0", "sac.gamma", 1.0), ("sac.tau=1.0", "sac.tau", 1.0),
    ("aids.tube_starts=0.0", "aids.tube_starts", 0.0), ("aids.tube_starts=1.0", "aids.tube_starts", 1.0),
    ("run.log_every=0", "run.log_every", 0), ("sac.max_grad_norm=0", "sac.max_grad_norm", 0.0),
    ("sac.learning_starts=0", "sac.learning_starts", 0), ("run.seed=4294967295", "run.seed", 4294967295),
    ("sac.obs_scale=[]", "sac.obs_scale", ()), ("env.dt=0.05", "env.dt", 0.05),
    ("sac.num_envs=1", "sac.num_envs", 1), ("sac.hidden_sizes=[1]", "sac.hidden_sizes", (1,)),
])
def test_edge_values_inside_the_bounds_are_accepted(override, key, value):
    cfg = task_mod.load_config(Q, [override])
    sec, k = key.split(".")
    assert getattr(getattr(cfg, sec), k) == value


def test_the_corpus_covers_every_bounded_key():
    n = len(RANGE_CASES) + len(BAD_FILES) + len(OVERRIDES) + len(RULES) + len(BUILD) + \
        len(TRAIN_ARGS) + len(EVAL_ARGS)
    assert n >= 120, n  # the parametrized tables alone; the single cases come on top
    assert len(RANGE_CASES) >= 2 * sum(len(k) for k in C.BOUNDS.values())
    assert {k for _, k in RANGE_CASES} == {f"{s}.{k}" for s, ks in C.BOUNDS.items() for k in ks}
    assert all(dataclasses.is_dataclass(v) for v in C.SECTIONS.values())


@pytest.mark.parametrize("error", ["plan", "tube", "timeout"])
def test_infeasible_plans_and_tubes_are_user_errors(error, capsys, tmp_path, monkeypatch):
    from stt_rl import plan, tubes

    exc = {"plan": plan.PlanInfeasibleError("no plan within 85% of the input set satisfies the spec"),
           "tube": tubes.TubeInfeasibleError("no tube satisfies the spec"),
           "timeout": tubes.TubeTimeoutError("the MILP solver hit its time limit")}[error]

    def infeasible(*a, **k):
        raise exc
    monkeypatch.setattr(task_mod, "tube_of", infeasible)
    rc, err = _run(train_main, [Q, f"run.out_dir={tmp_path / 'run'}"], capsys)
    _one_line_error(rc, err, f"tube error: {exc}")
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("damage", ["checkpoints is a file", "an empty step", "a foreign folder"])
def test_a_damaged_checkpoint_folder(damage, run_dir, capsys):
    ck = run_dir / "checkpoints"
    if damage == "checkpoints is a file":
        ck.write_text("x")
        rc, err = _run(train_main, ["--resume", str(run_dir), "--no-eval"], capsys)
        _one_line_error(rc, err, f"{ck} is a file, not the run's checkpoint directory")
    else:
        (ck / ("5" if damage == "an empty step" else "notes")).mkdir(parents=True)
    if damage == "an empty step":  # no env-step count to match
        rc, err = _run(evaluate_main, [str(run_dir), "--checkpoint", "800"], capsys)
        _one_line_error(rc, err, "--checkpoint 800: no checkpoint at 800 env steps; there are none")
    else:
        rc, err = _run(evaluate_main, [str(run_dir)], capsys)
        _one_line_error(rc, err, f"{run_dir}: no checkpoint to evaluate")


def test_config_toml_that_is_a_directory(run_dir, capsys):
    (run_dir / "config.toml").unlink()
    (run_dir / "config.toml").mkdir()
    rc, err = _run(evaluate_main, [str(run_dir)], capsys)
    _one_line_error(rc, err, f"RUN_DIR {run_dir}: not a run directory (no config.toml)")
    rc, err = _run(train_main, ["--resume", str(run_dir)], capsys)
    _one_line_error(rc, err, f"--resume {run_dir}: not a run directory (no config.toml)")
