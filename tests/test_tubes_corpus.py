"""Malformed-input corpus for ``python -m stt_rl.tubes synth|verify|plot``, in process: every case
ends with exit 2 and one line on stderr naming the culprit (file and key, or option), or with
the correct result. Most cases fail before any MILP solve; the specs are tiny."""
import json
import math
from pathlib import Path

import numpy as np
import pytest

from stt_rl.tubes import Basis, Tube, load
from stt_rl.tubes.__main__ import main

SPEC = """[spec]
variables = ["x", "y"]
horizon = 2.0
formula = "G[0,2] in(W) & F[1,2] in(A)"
[spec.regions]
W = { x = [0, 10], y = [0, 10] }
A = { x = [3, 5], y = [3, 5] }
[spec.initial]
x = [1, 2]
y = [1, 2]
"""
INLINE = """[spec]
variables = ["x", "y", "theta"]
horizon = 2.0
formula = "G[0,2] in(W) & F[1,2] in(A)"
regions = { W = { x = [0, 10], y = [0, 10] }, A = { x = [3, 5], y = [3, 5] } }
initial = { x = [1, 2], y = [1, 2], theta = [0, 0.1] }
"""


def _spec(formula, horizon=2.0, regions='W = { x = [0, 10], y = [0, 10] }\nA = { x = [3, 5], y = [3, 5] }',
          initial="x = [1, 2]\ny = [1, 2]"):
    return (f'[spec]\nvariables = ["x", "y"]\nhorizon = {horizon}\nformula = "{formula}"\n'
            f"[spec.regions]\n{regions}\n[spec.initial]\n{initial}\n")


FILES = {
    "spec.toml": SPEC + '[tube]\nshape = "rect"\neta = 0.3\n',
    "plain.toml": SPEC,
    "notutf8.toml": SPEC.encode() + b'# caf\xe9\n',
    "badtoml.toml": "[spec\nvariables = [",
    "empty.toml": "",
    "nospec.toml": "[other]\nx = 1\n",
    "badformula.toml": _spec("G[0,2] in(W) &"),
    "unknownregion.toml": _spec("G[0,2] in(Q)"),
    "options.toml": SPEC + "[tube]\noptions = { eta = 0.3 }\n",
    "unknownkey.toml": SPEC + "[tube]\nfrobnicate = 1\n",
    "t_eta.toml": SPEC + "[tube]\neta = -1\n",
    "t_degree.toml": SPEC + '[tube]\ndegree = "3"\n',
    "t_seg0.toml": SPEC + "[tube]\nsegments = 0\n",
    "t_segneg.toml": SPEC + "[tube]\nsegments = -2\n",
    "t_shape.toml": SPEC + '[tube]\nshape = "hex"\n',
    "t_notable.toml": "tube = 3\n" + SPEC,
    "t_bounds.toml": SPEC + "[tube]\nbounds = { x = [1] }\n",
    "t_path.toml": SPEC + "[tube]\npath = 5\n",
    "t_vars.toml": SPEC + '[tube]\nvariables = "x"\n',
    "t_until.toml": SPEC + '[tube]\nuntil = "weak"\n',
    "t_ball_eta.toml": SPEC + '[tube]\nshape = "ball"\neta = { x = 0.2 }\n',
    "t_bern.toml": SPEC + '[tube]\nbasis = "bernstein"\nsegments = 4\n',
    "t_narrow.toml": SPEC + "[tube]\nbounds = { x = [1.5, 9], y = [0, 9] }\n",
    "t_wide_eta.toml": SPEC + "[tube]\neta = 50\n",
    "t_unknown_bounds.toml": SPEC + "[tube]\nbounds = { q = [0, 1] }\n",
    "cfg_inline.toml": '[env]\nname = "turtlebot"\ndt = 0.2\n' + INLINE + '[tube]\nshape = "ball"\n[run]\ntotal_steps = 10\n',
    "cfg_path.toml": '[env]\ndt = 0.25\n[spec]\npath = "spec.toml"\n[tube]\nwidth_weight = 0.5\n[run]\ntotal_steps = 10\n',
    "cfg_missing.toml": '[env]\ndt = 0.1\n[spec]\npath = "nope.toml"\n',
    "cfg_both.toml": '[env]\ndt = 0.1\n[spec]\npath = "spec.toml"\nformula = "G[0,1] in(W)"\n',
    "cfg_badformula.toml": '[env]\ndt = 0.1\n' + INLINE.replace("F[1,2] in(A)", "F[1,2 in(A)"),
    "cfg_dt0.toml": "[env]\ndt = 0\n" + INLINE,
    "cfg_dtstr.toml": '[env]\ndt = "fast"\n' + INLINE,
    "cfg_env.toml": '[env]\nname = "hovercraft"\n' + INLINE,
    "cfg_until.toml": '[env]\ndt = 0.1\n' + INLINE + 'until = "weak"\n',
    "cfg_nospec.toml": '[env]\ndt = 0.1\n[run]\ntotal_steps = 10\n',
    "cfg_options.toml": '[env]\ndt = 0.1\n' + INLINE + "[tube]\noptions = { width_weight = 1.0 }\n",
    "cfg_specpath.toml": '[env]\ndt = 0.1\n[spec]\npath = 3\n',
    "cfg_spec_tube_bad.toml": '[env]\ndt = 0.1\n[spec]\npath = "t_eta.toml"\n',
    "huge.toml": _spec("G[0,1000000] in(W)", horizon=1e6),
    "manyspans.toml": _spec("F[4,5] in(A)", horizon=1e5),
    "emptyregion.toml": _spec("G[0,2] in(E)", regions="E = { x = [3, 3], y = [0, 1] }"),
    "initmissing.toml": _spec("G[0,2] in(W)", initial="x = [1, 2]"),
    "init_in_obstacle.toml": _spec("G[0,2] in(W) & G[0,2] !in(O)", regions='W = { x = [0, 10], y = [0, 10] }\nO = { x = [0, 3], y = [0, 3] }'),
    "false.toml": _spec("G[0,2] in(W) & false"),
    "falseU.toml": _spec("G[0,2] in(W) & (false U[0,1] in(A))"),
    "untilinit.toml": _spec("!in(O) U[0,1] in(O)", regions="O = { x = [0, 3], y = [0, 3] }"),
    "init_outside.toml": _spec("G[0,2] in(A)"),
    "tinywindow.toml": _spec("F[1.01,1.02] in(A)"),
}


def _rect(lo, hi, horizon=2.0, variables=("x", "y"), meta=None):
    b = Basis("bspline", 3, 4, horizon)
    n = b.n_coef
    return Tube.from_numpy("rect", variables, b, (np.tile(lo, (n, 1)), np.tile(hi, (n, 1))), float("nan"),
                           meta or {"dt": 0.1})


def _tube_dict(**edit):
    d = _rect([3.5, 3.5], [4.5, 4.5]).to_dict()
    for k, v in edit.items():
        d[k] = v
    return d


TUBES = {
    "good.json": _tube_dict(),
    "invalid.json": _rect([0.5, 0.5], [1.5, 1.5]).to_dict(),
    "other_spec.json": _rect([0, 0], [1, 1], variables=("q", "z")).to_dict(),
    "short.json": _rect([3.5, 3.5], [4.5, 4.5], horizon=1.0).to_dict(),
    "emptytube.json": _rect([4.5, 4.5], [3.5, 3.5]).to_dict(),
    "schema.json": _tube_dict(schema="someone/else"),
    "version2.json": _tube_dict(schema_version=2),
    "versionstr.json": _tube_dict(schema_version="1"),
    "nocoef.json": {k: v for k, v in _tube_dict().items() if k != "coefficients"},
    "coefshape.json": _tube_dict(coefficients={"lower": [[0, 0]] * 3, "upper": [[1, 1]] * 3}),
    "coefstr.json": _tube_dict(coefficients={"lower": "zeros", "upper": [[1, 1]] * 7}),
    "degree.json": _tube_dict(basis={"kind": "bspline", "degree": "3", "segments": 4, "horizon": 2.0}),
    "kind.json": _tube_dict(basis={"kind": "fourier", "degree": 3, "segments": 4, "horizon": 2.0}),
    "horizon.json": _tube_dict(basis={"kind": "bspline", "degree": 3, "segments": 4, "horizon": -2.0}),
    "shape.json": _tube_dict(shape="hex"),
    "variables.json": _tube_dict(variables="x"),
    "dupvars.json": _tube_dict(variables=["x", "x"]),
    "dt.json": _tube_dict(dt=-1),
    "until.json": _tube_dict(until="weak"),
    "margin.json": _tube_dict(margin="big"),
    "reference.json": _tube_dict(reference={"t": [0, 1], "state_names": ["x"], "states": [[0]], "inputs": [[0]],
                                            "input_set": {"kind": "box", "low": [-1], "high": [1]}}),
}


@pytest.fixture(scope="module")
def d(tmp_path_factory):
    root = tmp_path_factory.mktemp("corpus")
    for name, text in FILES.items():
        (root / name).write_bytes(text if isinstance(text, bytes) else text.encode())
    for name, obj in TUBES.items():
        (root / name).write_text(json.dumps(obj))
    good = json.dumps(TUBES["good.json"])
    (root / "truncated.json").write_text(good[: len(good) // 2])
    (root / "garbage.json").write_bytes(bytes(range(256)) * 4)
    (root / "text.json").write_text("this is not a tube\n")
    (root / "empty.json").write_text("")
    (root / "array.json").write_text("[1, 2, 3]")
    (root / "nan.json").write_text(good.replace('"upper": [[4.5', '"upper": [[NaN', 1))
    (root / "deep.json").write_text("[" * 100000 + "]" * 100000)
    (root / "adir").mkdir()
    (root / "afile").write_text("x")
    return root


# (argv, exit status, substrings that stderr must contain); {d} is the corpus folder
ERRORS = [
    # --- the command line itself
    ([], 2, ["required: cmd"]),
    (["frobnicate"], 2, ["invalid choice: 'frobnicate'"]),
    (["synth", "{d}/spec.toml"], 2, ["-o/--out"]),
    (["synth", "-o", "{d}/o.json"], 2, ["FILE"]),
    (["synth", "{d}/spec.toml", "-o", "{d}/o.json", "--frobnicate"], 2, ["unrecognized arguments: --frobnicate"]),
    (["synth", "{d}/spec.toml", "-o", "{d}/o.json", "--dt", "0"], 2, ["--dt", "positive", "'0'"]),
    (["synth", "{d}/spec.toml", "-o", "{d}/o.json", "--dt", "-1"], 2, ["--dt", "positive"]),
    (["synth", "{d}/spec.toml", "-o", "{d}/o.json", "--dt", "abc"], 2, ["--dt", "'abc'"]),
    (["synth", "{d}/spec.toml", "-o", "{d}/o.json", "--dt", "nan"], 2, ["--dt"]),
    (["synth", "{d}/spec.toml", "-o", "{d}/o.json", "--dt", "inf"], 2, ["--dt"]),
    (["synth", "{d}/spec.toml", "-o", "{d}/o.json", "--time-limit", "0"], 2, ["--time-limit"]),
    (["synth", "{d}/spec.toml", "-o", "{d}/o.json", "--degree", "3.5"], 2, ["--degree", "integer"]),
    (["synth", "{d}/spec.toml", "-o", "{d}/o.json", "--segments", "many"], 2, ["--segments", "integer"]),
    (["synth", "{d}/spec.toml", "-o", "{d}/o.json", "--shape", "hex"], 2, ["--shape", "'hex'"]),
    (["synth", "{d}/spec.toml", "-o", "{d}/o.json", "--basis", "fourier"], 2, ["--basis"]),
    (["synth", "{d}/spec.toml", "-o", "{d}/o.json", "--set", "foo=1"], 2, ["--set foo=1", "unknown setting 'foo'"]),
    (["synth", "{d}/spec.toml", "-o", "{d}/o.json", "--set", "eta"], 2, ["--set eta", "KEY=VALUE"]),
    (["synth", "{d}/spec.toml", "-o", "{d}/o.json", "--set", "=1"], 2, ["--set =1", "KEY=VALUE"]),
    (["synth", "{d}/spec.toml", "-o", "{d}/o.json", "--variables", " , "], 2, ["--variables"]),
    (["verify", "{d}/good.json"], 2, ["FILE"]),
    (["verify", "{d}/good.json", "{d}/plain.toml", "--dt", "0"], 2, ["--dt"]),
    (["plot", "{d}/good.json"], 2, ["-o/--out"]),
    # --- setting values, from the command line
    (["synth", "{d}/plain.toml", "-o", "{d}/o.json", "--eta", "-1"], 2, ["--eta", "> 0", "-1"]),
    (["synth", "{d}/plain.toml", "-o", "{d}/o.json", "--eta", "0"], 2, ["--eta", "> 0"]),
    (["synth", "{d}/plain.toml", "-o", "{d}/o.json", "--eta", "abc"], 2, ["--eta", "'abc'"]),
    (["synth", "{d}/plain.toml", "-o", "{d}/o.json", "--eta", '{"q": 1}'], 2, ["--eta", "['q']"]),
    (["synth", "{d}/plain.toml", "-o", "{d}/o.json", "--eta", "[1, 2, 3]"], 2, ["--eta", "expected 2 values"]),
    (["synth", "{d}/plain.toml", "-o", "{d}/o.json", "--eta", "50"], 2, ["--eta", "wider than its range"]),
    (["synth", "{d}/plain.toml", "-o", "{d}/o.json", "--set", "eta=abc"], 2, ["--set eta=abc", "'abc'"]),
    (["synth", "{d}/plain.toml", "-o", "{d}/o.json", "--segments", "0"], 2, ["--segments", ">= 1"]),
    (["synth", "{d}/plain.toml", "-o", "{d}/o.json", "--segments", "-3"], 2, ["--segments", ">= 1"]),
    (["synth", "{d}/plain.toml", "-o", "{d}/o.json", "--segments", "100000"], 2, ["--segments", "limit of 5000"]),
    (["synth", "{d}/plain.toml", "-o", "{d}/o.json", "--degree", "0"], 2, ["--degree", "[1, 20]"]),
    (["synth", "{d}/plain.toml", "-o", "{d}/o.json", "--degree", "50"], 2, ["--degree", "[1, 20]"]),
    (["synth", "{d}/plain.toml", "-o", "{d}/o.json", "--set", 'degree="3"'], 2, ["--set degree=", "integer", "str '3'"]),
    (["synth", "{d}/plain.toml", "-o", "{d}/o.json", "--set", "smoothness=-1"], 2, ["smoothness", ">= 0"]),
    (["synth", "{d}/plain.toml", "-o", "{d}/o.json", "--set", "mip_gap=1.5"], 2, ["mip_gap", "< 1"]),
    (["synth", "{d}/plain.toml", "-o", "{d}/o.json", "--set", "keep_margin=0"], 2, ["keep_margin", "> 0"]),
    (["synth", "{d}/plain.toml", "-o", "{d}/o.json", "--set", "until=weak"], 2, ["--set until=weak", "'paper'"]),
    (["synth", "{d}/plain.toml", "-o", "{d}/o.json", "--set", "max_witnesses=0"], 2, ["max_witnesses"]),
    (["synth", "{d}/plain.toml", "-o", "{d}/o.json", "--set", "bounds=[1,2]"], 2, ["--set bounds=[1,2]", "[lo, hi]"]),
    (["synth", "{d}/plain.toml", "-o", "{d}/o.json", "--set", 'bounds={"x": [2, 1]}'], 2, ["--set bounds=", "lo < hi"]),
    (["synth", "{d}/plain.toml", "-o", "{d}/o.json", "--set", "cell=0"], 2, ["--set cell=0", "> 0"]),
    (["synth", "{d}/plain.toml", "-o", "{d}/o.json", "--set", "or_cell=-1"], 2, ["or_cell", "> 0"]),
    (["synth", "{d}/plain.toml", "-o", "{d}/o.json", "--set", "variables=x"], 2, ["--set variables=x", "list"]),
    (["synth", "{d}/plain.toml", "-o", "{d}/o.json", "--variables", "q"], 2, ["--variables", "['q']", "not spec variables"]),
    (["synth", "{d}/plain.toml", "-o", "{d}/o.json", "--set", "time_limit=nan"], 2, ["time_limit", "finite"]),
    (["synth", "{d}/plain.toml", "-o", "{d}/o.json", "--basis", "bernstein", "--segments", "5"], 2, ["--segments", "Bernstein"]),
    (["synth", "{d}/plain.toml", "-o", "{d}/o.json", "--shape", "ball", "--eta", '{"x": 1}'], 2, ["--eta", "one radius"]),
    (["synth", "{d}/plain.toml", "-o", "{d}/o.json", "--set", "target_width=-1"], 2, ["target_width", ">= 0"]),
    (["synth", "{d}/plain.toml", "-o", "{d}/o.json", "--set", "width_weight=true"], 2, ["width_weight", "bool"]),
    (["synth", "{d}/plain.toml", "-o", "{d}/o.json", "--set", 'bounds={"q": [0, 1]}'], 2, ["bounds", "['q']"]),
    # --- spec files
    (["synth", "{d}/missing.toml", "-o", "{d}/o.json"], 2, ["missing.toml", "cannot read"]),
    (["synth", "{d}/adir", "-o", "{d}/o.json"], 2, ["adir", "directory"]),
    (["synth", "{d}/notutf8.toml", "-o", "{d}/o.json"], 2, ["notutf8.toml", "not UTF-8", "0xe9"]),
    (["synth", "{d}/badtoml.toml", "-o", "{d}/o.json"], 2, ["badtoml.toml", "line 1", "invalid TOML"]),
    (["synth", "{d}/empty.toml", "-o", "{d}/o.json"], 2, ["empty.toml", "[spec]"]),
    (["synth", "{d}/nospec.toml", "-o", "{d}/o.json"], 2, ["nospec.toml", "[spec]", "other"]),
    (["synth", "{d}/badformula.toml", "-o", "{d}/o.json"], 2, ["badformula.toml", "line 4", "spec.formula"]),
    (["synth", "{d}/unknownregion.toml", "-o", "{d}/o.json"], 2, ["unknownregion.toml", "Q"]),
    (["synth", "{d}/options.toml", "-o", "{d}/o.json"], 2, ["options.toml", "tube.options", "flat", "width_weight = 1.0"]),
    (["synth", "{d}/unknownkey.toml", "-o", "{d}/o.json"], 2, ["unknownkey.toml", "tube.frobnicate", "valid keys"]),
    (["synth", "{d}/t_eta.toml", "-o", "{d}/o.json"], 2, ["t_eta.toml", "tube.eta", "> 0"]),
    (["synth", "{d}/t_degree.toml", "-o", "{d}/o.json"], 2, ["t_degree.toml", "tube.degree", "integer", "'3'"]),
    (["synth", "{d}/t_seg0.toml", "-o", "{d}/o.json"], 2, ["t_seg0.toml", "tube.segments", ">= 1"]),
    (["synth", "{d}/t_segneg.toml", "-o", "{d}/o.json"], 2, ["tube.segments", "-2"]),
    (["synth", "{d}/t_shape.toml", "-o", "{d}/o.json"], 2, ["tube.shape", "'hex'"]),
    (["synth", "{d}/t_notable.toml", "-o", "{d}/o.json"], 2, ["t_notable.toml", "'tube'", "table"]),
    (["synth", "{d}/t_bounds.toml", "-o", "{d}/o.json"], 2, ["tube.bounds.x", "[lo, hi]"]),
    (["synth", "{d}/t_path.toml", "-o", "{d}/o.json"], 2, ["tube.path", "string"]),
    (["synth", "{d}/t_vars.toml", "-o", "{d}/o.json"], 2, ["tube.variables", "list"]),
    (["synth", "{d}/t_until.toml", "-o", "{d}/o.json"], 2, ["tube.until", "'weak'"]),
    (["synth", "{d}/t_ball_eta.toml", "-o", "{d}/o.json"], 2, ["tube.eta", "one radius"]),
    (["synth", "{d}/t_bern.toml", "-o", "{d}/o.json"], 2, ["tube.segments", "Bernstein"]),
    (["synth", "{d}/t_narrow.toml", "-o", "{d}/o.json"], 2, ["t_narrow.toml", "tube.bounds", "initial set"]),
    (["synth", "{d}/t_wide_eta.toml", "-o", "{d}/o.json"], 2, ["tube.eta", "wider than its range"]),
    (["synth", "{d}/t_unknown_bounds.toml", "-o", "{d}/o.json"], 2, ["tube.bounds", "['q']"]),
    (["synth", "{d}/huge.toml", "-o", "{d}/o.json"], 2, ["huge.toml", "dt", "samples", "limit"]),
    (["synth", "{d}/manyspans.toml", "-o", "{d}/o.json"], 2, ["manyspans.toml", "segments", "100000 spans"]),
    (["synth", "{d}/emptyregion.toml", "-o", "{d}/o.json"], 2, ["emptyregion.toml", "region E is empty"]),
    (["synth", "{d}/initmissing.toml", "-o", "{d}/o.json"], 2, ["initmissing.toml", "initial set", "['y']"]),
    (["synth", "{d}/plain.toml", "-o", "{d}/o.json", "--variables", "y"], 2, ["in(W)", "does not constrain", "'x'"]),
    (["synth", "{d}/tinywindow.toml", "-o", "{d}/o.json", "--dt", "0.5"], 2, ["tinywindow.toml", "no sample time", "dt"]),
    # --- training configs
    (["synth", "{d}/cfg_missing.toml", "-o", "{d}/o.json"], 2, ["cfg_missing.toml", "spec.path", "nope.toml"]),
    (["synth", "{d}/cfg_both.toml", "-o", "{d}/o.json"], 2, ["cfg_both.toml", "spec.path", "not both"]),
    (["synth", "{d}/cfg_badformula.toml", "-o", "{d}/o.json"], 2, ["cfg_badformula.toml", "spec.formula"]),
    (["synth", "{d}/cfg_dt0.toml", "-o", "{d}/o.json"], 2, ["cfg_dt0.toml", "env.dt", "positive"]),
    (["synth", "{d}/cfg_dtstr.toml", "-o", "{d}/o.json"], 2, ["cfg_dtstr.toml", "env.dt", "'fast'"]),
    (["synth", "{d}/cfg_env.toml", "-o", "{d}/o.json"], 2, ["cfg_env.toml", "env.name", "hovercraft"]),
    (["synth", "{d}/cfg_until.toml", "-o", "{d}/o.json"], 2, ["cfg_until.toml", "spec.until", "'weak'"]),
    (["synth", "{d}/cfg_nospec.toml", "-o", "{d}/o.json"], 2, ["cfg_nospec.toml", "[spec]"]),
    (["synth", "{d}/cfg_options.toml", "-o", "{d}/o.json"], 2, ["cfg_options.toml", "tube.options", "flat"]),
    (["synth", "{d}/cfg_specpath.toml", "-o", "{d}/o.json"], 2, ["cfg_specpath.toml", "spec.path", "string"]),
    (["synth", "{d}/cfg_spec_tube_bad.toml", "-o", "{d}/o.json"], 2, ["t_eta.toml", "tube.eta"]),
    # --- outputs
    (["synth", "{d}/spec.toml", "-o", "{d}/adir"], 2, ["-o", "adir", "directory"]),
    (["synth", "{d}/spec.toml", "-o", "{d}/newdir/"], 2, ["-o", "directory"]),
    (["synth", "{d}/spec.toml", "-o", "{d}/afile/t.json"], 2, ["-o", "afile", "not a directory"]),
    (["synth", "{d}/spec.toml", "-o", "/proc/stt_rl_test/t.json"], 2, ["-o", "/proc"]),
    (["synth", "{d}/spec.toml", "-o", "{d}/o.json", "--plot", "{d}/fig.xyz"], 2, ["--plot", "'.xyz'"]),
    (["synth", "{d}/spec.toml", "-o", "{d}/o.json", "--plot", "{d}/adir"], 2, ["--plot", "directory"]),
    (["plot", "{d}/good.json", "-o", "{d}/adir"], 2, ["-o", "directory"]),
    (["plot", "{d}/good.json", "-o", "{d}/fig"], 2, ["-o", "figure type"]),
    # --- tube files
    (["verify", "{d}/missing.json", "{d}/plain.toml"], 2, ["missing.json", "cannot read"]),
    (["verify", "{d}/adir", "{d}/plain.toml"], 2, ["adir", "directory"]),
    (["verify", "{d}/garbage.json", "{d}/plain.toml"], 2, ["garbage.json", "not UTF-8"]),
    (["verify", "{d}/text.json", "{d}/plain.toml"], 2, ["text.json", "not JSON", "line 1"]),
    (["verify", "{d}/truncated.json", "{d}/plain.toml"], 2, ["truncated.json", "not JSON"]),
    (["verify", "{d}/empty.json", "{d}/plain.toml"], 2, ["empty.json", "empty"]),
    (["verify", "{d}/array.json", "{d}/plain.toml"], 2, ["array.json", "JSON object"]),
    (["verify", "{d}/deep.json", "{d}/plain.toml"], 2, ["deep.json"]),
    (["verify", "{d}/schema.json", "{d}/plain.toml"], 2, ["schema.json", "not a tube file", "someone/else"]),
    (["verify", "{d}/version2.json", "{d}/plain.toml"], 2, ["version2.json", "schema_version 2", "reads 1"]),
    (["verify", "{d}/versionstr.json", "{d}/plain.toml"], 2, ["versionstr.json", "schema_version '1'"]),
    (["verify", "{d}/nocoef.json", "{d}/plain.toml"], 2, ["nocoef.json", "coefficients", "missing"]),
    (["verify", "{d}/coefshape.json", "{d}/plain.toml"], 2, ["coefshape.json", "coefficients.lower", "[7, 2]"]),
    (["verify", "{d}/coefstr.json", "{d}/plain.toml"], 2, ["coefstr.json", "coefficients.lower"]),
    (["verify", "{d}/nan.json", "{d}/plain.toml"], 2, ["nan.json", "coefficients.upper", "non-finite"]),
    (["verify", "{d}/degree.json", "{d}/plain.toml"], 2, ["degree.json", "basis.degree", "'3'"]),
    (["verify", "{d}/kind.json", "{d}/plain.toml"], 2, ["kind.json", "basis.kind", "'fourier'"]),
    (["verify", "{d}/horizon.json", "{d}/plain.toml"], 2, ["horizon.json", "basis.horizon"]),
    (["verify", "{d}/shape.json", "{d}/plain.toml"], 2, ["shape.json", "'shape'", "'hex'"]),
    (["verify", "{d}/variables.json", "{d}/plain.toml"], 2, ["variables.json", "'variables'", "list"]),
    (["verify", "{d}/dupvars.json", "{d}/plain.toml"], 2, ["dupvars.json", "twice"]),
    (["verify", "{d}/dt.json", "{d}/plain.toml"], 2, ["dt.json", "'dt'", "positive"]),
    (["verify", "{d}/until.json", "{d}/plain.toml"], 2, ["until.json", "'until'", "'weak'"]),
    (["verify", "{d}/margin.json", "{d}/plain.toml"], 2, ["margin.json", "'margin'"]),
    (["verify", "{d}/reference.json", "{d}/plain.toml"], 2, ["reference.json", "reference.states", "[2, 1]"]),
    (["verify", "{d}/other_spec.json", "{d}/plain.toml"], 2, ["other_spec.json", "['q', 'z']", "another spec"]),
    (["verify", "{d}/short.json", "{d}/plain.toml"], 2, ["short.json", "[0, 1] s", "2 s"]),
    (["verify", "{d}/emptytube.json", "{d}/plain.toml"], 2, ["emptytube.json", "empty", "lower > upper"]),
    (["verify", "{d}/good.json", "{d}/missing.toml"], 2, ["missing.toml", "cannot read"]),
    (["verify", "{d}/good.json", "{d}/badtoml.toml"], 2, ["badtoml.toml", "invalid TOML"]),
    (["plot", "{d}/garbage.json", "-o", "{d}/f.png"], 2, ["garbage.json", "not UTF-8"]),
    (["plot", "{d}/other_spec.json", "{d}/plain.toml", "-o", "{d}/f.png"], 2, ["other_spec.json", "another spec"]),
    (["plot", "{d}/good.json", "{d}/notutf8.toml", "-o", "{d}/f.png"], 2, ["notutf8.toml", "not UTF-8"]),
]

# infeasible specs: exit 2 naming the sub-formulas (the diagnosis may list several lines)
INFEASIBLE = [
    ("false.toml", ["false.toml", "conjuncts are false", "false"]),
    ("falseU.toml", ["falseU.toml", "false U[0,1] in(A)", "`false`"]),
    ("init_in_obstacle.toml", ["G[0,2] !in(O)", "!in(O) at t = 0", "initial set"]),
    ("untilinit.toml", ["!in(O) U[0,1] in(O)", "initial set"]),
    ("init_outside.toml", ["G[0,2] in(A)", "at t = 0", "initial set"]),
]


def _argv(argv, d):
    return [a.replace("{d}", str(d)) for a in argv]


def _run(argv, capsys):
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.mark.parametrize("argv,rc,needles", ERRORS, ids=[f"{i:03d}-" + " ".join(c[0])[:60] for i, c in enumerate(ERRORS)])
def test_error_is_one_line_naming_the_culprit(d, capsys, argv, rc, needles):
    got, out, err = _run(_argv(argv, d), capsys)
    assert got == rc, (got, err)
    line = err.strip()
    assert "\n" not in line, f"not one line:\n{err}"
    assert line.startswith("error: ") and "Traceback" not in err
    for n in needles:
        assert n.replace("{d}", str(d)) in line, f"{n!r} not in {line!r}"
    assert not Path(str(d) + "/o.json").exists()


@pytest.mark.parametrize("name,needles", INFEASIBLE, ids=[c[0] for c in INFEASIBLE])
def test_infeasible_spec_names_the_subformula(d, capsys, name, needles):
    got, out, err = _run(["synth", f"{d}/{name}", "-o", f"{d}/o.json"], capsys)
    assert got == 2 and "Traceback" not in err and "timed out" not in err
    first = err.splitlines()[0]
    assert first.startswith(f"error: {d}/{name}: no tube")
    for n in needles:
        assert n in err, f"{n!r} not in {err!r}"


# --- correct results ---------------------------------------------------------------------------

def test_synth_spec_file_then_verify_and_plot(d, capsys, tmp_path):
    out, fig = tmp_path / "t.json", tmp_path / "t.png"
    rc, text, err = _run(["synth", f"{d}/spec.toml", "-o", str(out), "--plot", str(fig)], capsys)
    assert rc == 0, err
    assert "certified margin" in text and fig.stat().st_size > 1000
    tube = load(out)
    assert tube.shape == "rect" and tube.margin > 0
    assert tube.meta["synthesis"]["settings"]["eta"] == [0.3, 0.3]
    assert _run(["verify", str(out), f"{d}/spec.toml"], capsys)[0] == 0
    assert _run(["plot", str(out), f"{d}/spec.toml", "-o", str(tmp_path / "p.pdf")], capsys)[0] == 0


def test_synth_options_override_the_file(d, capsys, tmp_path):
    out = tmp_path / "t.json"
    rc, _, err = _run(["synth", f"{d}/spec.toml", "-o", str(out), "--shape", "ball", "--eta", "0.25",
                       "--set", "smoothness=0.1", "--segments", "6", "--dt", "0.2"], capsys)
    assert rc == 0, err
    s = load(out).meta["synthesis"]["settings"]
    assert (s["shape"], s["eta"], s["smoothness"], s["segments"], s["dt"]) == ("ball", 0.25, 0.1, 6, 0.2)


def test_synth_training_config_with_inline_spec(d, capsys, tmp_path):
    out = tmp_path / "t.json"
    rc, _, err = _run(["synth", f"{d}/cfg_inline.toml", "-o", str(out)], capsys)
    assert rc == 0, err
    tube = load(out)
    s = tube.meta["synthesis"]["settings"]
    assert tube.shape == "ball" and s["dt"] == 0.2 and tube.variables == ("x", "y")
    assert tube.meta["spec"]["variables"] == ["x", "y", "theta"]


def test_synth_training_config_layers_spec_file_then_config(d, capsys, tmp_path):
    out = tmp_path / "t.json"
    rc, _, err = _run(["synth", f"{d}/cfg_path.toml", "-o", str(out)], capsys)
    assert rc == 0, err
    s = load(out).meta["synthesis"]["settings"]
    # eta from the spec file's [tube], width_weight from the config's, dt the env's
    assert s["eta"] == [0.3, 0.3] and s["width_weight"] == 0.5 and s["dt"] == 0.25


def test_verify_valid_and_not_valid_tubes(d, capsys):
    rc, out, _ = _run(["verify", f"{d}/good.json", f"{d}/plain.toml"], capsys)
    assert rc == 0 and "(valid)" in out
    m = float(out.split()[2])
    assert math.isclose(m, 0.5, abs_tol=1e-4)
    rc, out, _ = _run(["verify", f"{d}/invalid.json", f"{d}/plain.toml"], capsys)
    assert rc == 1 and "NOT valid" in out
    rc, out, _ = _run(["verify", f"{d}/good.json", f"{d}/cfg_inline.toml", "--dt", "0.05"], capsys)
    assert rc == 0


def test_plot_without_spec_and_help(d, capsys, tmp_path):
    assert _run(["plot", f"{d}/good.json", "-o", str(tmp_path / "f.svg")], capsys)[0] == 0
    rc, out, _ = _run(["--help"], capsys)
    assert rc == 0 and "synth" in out
    rc, out, _ = _run(["synth", "--help"], capsys)
    assert rc == 0 and "--set KEY=VALUE" in out


def test_corpus_is_large_enough():
    assert len(ERRORS) + len(INFEASIBLE) >= 80
