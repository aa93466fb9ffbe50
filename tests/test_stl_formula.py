"""Formula nodes: immutability, hashing, horizon, variables, builder checks; the benchmark smoke."""
import dataclasses
import importlib.util
import json
from pathlib import Path

import pytest

from stt_rl.stl import (
    Always, And, Box, Ball, Eventually, Implies, InRegion, Linear, Not, Or, Release, Until,
    TRUE, FALSE, G, F, U, R, var, inside, box, ball, between, nnf, parse,
)


def test_nodes_are_frozen_and_hashable():
    x, y = var("x"), var("y")
    f = G(0, 35, inside("S", box(x=(0, 30), y=(0, 20)))) & F(33, 35, x >= 25)
    g = G(0, 35, inside("S", box(x=(0, 30), y=(0, 20)))) & F(33, 35, x >= 25)
    assert f == g and hash(f) == hash(g) and len({f, g}) == 1
    with pytest.raises(dataclasses.FrozenInstanceError):
        f.args = ()
    assert f.horizon == 35.0 and f.variables == frozenset({"x", "y"})
    assert U(1, 2, x >= 0, G(0, 3, y >= 0)).horizon == 5.0
    assert (x - x >= 1).variables == frozenset()
    assert (x + 2 * y - x >= 1) == Linear((("y", 2.0),), ">=", 1.0)


def test_builder_makes_parser_trees():
    x, y, th = var("x"), var("y"), var("th")
    assert (2 * x - y < 1) == parse("2*x - y < 1")
    assert (abs(th) <= 0.2) == parse("abs(th) <= 0.2")
    assert between(x, -6, 6) == parse("-6 <= x <= 6")
    assert ((x >= 3) >> ~(y >= 1)) == parse("x >= 3 -> !(y >= 1)")
    assert ((x >= 3) & (y >= 1) & (x <= 9)) == parse("x >= 3 & y >= 1 & x <= 9")
    assert ((x >= 3) | (y >= 1) | TRUE) == parse("x >= 3 | y >= 1 | true")
    assert R(0, 1, x >= 0, y >= 0) == parse("x >= 0 R[0,1] y >= 0")
    with pytest.raises(TypeError, match="chained comparison"):
        -6 <= x <= 6
    with pytest.raises(TypeError, match="not linear"):
        x * y


@pytest.mark.parametrize("make,match", [
    (lambda: G(2, 1, TRUE), "must not exceed"),
    (lambda: F(-1, 1, TRUE), "must be >= 0"),
    (lambda: U(0, float("inf"), TRUE, TRUE), "finite"),
    (lambda: box(x=(3, 1)), "empty"),
    (lambda: ball({"x": 0}, -1), "radius"),
    (lambda: Linear((("x", 1.0),), "==", 0), "comparison"),
    (lambda: And((TRUE,)), "at least two"),
])
def test_invalid_nodes(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_nnf_shapes():
    x, y = var("x"), var("y")
    f = ~(G(0, 1, x >= 0) >> U(0, 2, y >= 0, ~(x <= 1)))
    assert nnf(f) == And((G(0, 1, x >= 0), Release(0, 2, Not(y >= 0), x <= 1)))
    assert nnf(~TRUE) == FALSE and nnf(~~(x >= 0)) == (x >= 0)


@pytest.mark.skipif(importlib.util.find_spec("stljax") is None, reason="stljax not installed")
def test_benchmark_quick(tmp_path):
    spec = importlib.util.spec_from_file_location(
        "stl_bench", Path(__file__).parent.parent / "benchmarks" / "stl_robustness.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "r.json"
    res = mod.main(["--quick", "--out", str(out)])
    assert json.loads(out.read_text())["cases"][0]["case"] == "phi1"
    for row in res["cases"]:
        assert row["max_abs_diff_vs_ours_paper"] < 1e-4  # same values as stljax
