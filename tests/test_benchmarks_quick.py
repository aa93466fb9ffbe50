"""The benchmark suite in smoke mode: `python -m benchmarks --quick` runs every benchmark that
exists and writes their JSONs, suite_quick.json and suite_quick.md."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from benchmarks import run_all  # noqa: E402

# Phases with a smoke test of their own that runs their --quick form (tests/test_spec_suite_quick.py,
# tests/test_cost_model.py): not run twice.
OWN_TEST = ("spec_suite", "cost_model")


@pytest.fixture(scope="module")
def suite(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    # A subprocess: the benchmarks may set jax options that must not leak into other tests.
    r = subprocess.run([sys.executable, "-m", "benchmarks", "--quick", "--results-dir", str(out),
                        "--skip", ",".join(OWN_TEST)],
                       cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, (r.stdout + r.stderr)[-4000:]
    return out, json.loads((out / "suite_quick.json").read_text()), (out / "suite_quick.md").read_text()


def test_suite_writes_outputs(suite):
    out, data, md = suite
    assert data["quick"] is True
    assert [b["name"] for b in data["benchmarks"]] == [n for n in run_all.BENCHMARKS if n not in OWN_TEST]
    assert data["machine"]["versions"]["jax"]
    assert data["machine"]["device"]
    assert "| benchmark | status |" in md and "jax " in md and "device:" in md
    assert data["counts"]["failed"] == 0, [b for b in data["benchmarks"] if b["status"] == "failed"]


@pytest.mark.parametrize("name", run_all.BENCHMARKS)
def test_each_benchmark(suite, name):
    if name in OWN_TEST:
        pytest.skip(f"{name} has a smoke test of its own")
    out, data, md = suite
    rec = next(b for b in data["benchmarks"] if b["name"] == name)
    if rec["status"] == "missing":
        pytest.skip(f"benchmarks/{name}.py does not exist yet")
    assert rec["status"] == "ok", rec.get("error")
    assert isinstance(rec["result"], dict) and rec["result"]
    if rec.get("out"):
        assert os.path.isfile(rec["out"]) and rec["out"].startswith(str(out))  # nothing committed is touched
    assert f"| {name} | ok |" in md


def test_missing_and_selection(tmp_path):
    rec = run_all.run_one("no_such_benchmark", quick=True, results_dir=tmp_path)
    assert rec["status"] == "missing"
    s = run_all.main(["--quick", "--only", "stl_robustness", "--skip", "stl_robustness",
                      "--results-dir", str(tmp_path)])
    assert s["benchmarks"] == [] and (tmp_path / "suite_quick.md").is_file()
    with pytest.raises(SystemExit):
        run_all.main(["--only", "nope", "--results-dir", str(tmp_path)])
