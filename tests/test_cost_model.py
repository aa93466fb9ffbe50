"""benchmarks/cost_model.py: the quick run's JSON and figure, and the analytic FLOP count."""
from __future__ import annotations

import json
import math
import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from benchmarks import cost_model  # noqa: E402


def test_mlp_flops_by_hand():
    # 3 -> 2 -> 1 over 5 samples: 2 * (3*2 + 2*1) = 16 per sample.
    assert cost_model.mlp_flops([3, 2, 1], batch=5) == 80
    assert cost_model.mlp_flops([4, 4]) == 32


def test_sac_update_flops_by_hand():
    # feat 3, one action, one hidden layer of 2, batch 1:
    # actor 3 -> 2 -> 2 (mean, log_std): 2 * (3*2 + 2*2) = 20; critic 4 -> 2 -> 1: 2 * (4*2 + 2*1) = 20.
    f = cost_model.sac_update_flops(3, 1, (2,), batch=1)
    assert f["actor_forward"] == 20 and f["critic_forward"] == 20
    assert f["target"] == 20 + 2 * 20  # actor fwd on s' + two target critics fwd
    assert f["critic_step"] == 2 * 3 * 20  # twin critics fwd + full bwd
    assert f["actor_step"] == 3 * 20 + 2 * 2 * 20  # actor fwd + bwd, critics fwd + input-only bwd
    assert f["total"] == 4 * 20 + 12 * 20 == 320
    # Linear in the batch; the base point (turtlebot: feat 4, m 2, (256, 256), batch 256).
    assert cost_model.sac_update_flops(3, 1, (2,), batch=7)["total"] == 7 * 320
    fa = 256 * 2 * (4 * 256 + 256 * 256 + 256 * 4)
    fc = 256 * 2 * (6 * 256 + 256 * 256 + 256 * 1)
    assert cost_model.sac_update_flops(4, 2, (256, 256), 256)["total"] == 4 * fa + 12 * fc
    assert cost_model.critic_update_flops(6, (256, 256), 256) == 3 * fc


def test_device_peak_override():
    p = cost_model.device_peak(12.5)
    assert p["tflops"] == 12.5 and p["source"] == "--peak-tflops"
    auto = cost_model.device_peak()
    assert auto["tflops"] is None or auto["tflops"] > 0


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    d = tmp_path_factory.mktemp("cost_model")
    out, png = d / "cm.json", d / "cm.png"
    res = cost_model.main(["--quick", "--out", str(out), "--plot", str(png)])
    return res, json.loads(out.read_text()), png


def _pos(x):
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x > 0


def test_json_structure(quick):
    res, data, _ = quick
    assert data["benchmark"] == "cost_model" and data["quick"] is True and data["profile"] == "quick"
    assert data["versions"]["jax"] and data["device_kind"] and data["machine"]
    for axis in ("num_envs", "updates_per_step", "width", "horizon_train", "horizon_eval"):
        assert len(data["axes"][axis]) == 2, axis
    assert [r["num_envs"] for r in data["axes"]["num_envs"]] == [16, 32]
    assert [r["width"] for r in data["axes"]["width"]] == [16, 32]
    assert set(data["summary"]) == set(res["summary"])
    assert data["ceiling"]["critic"] and data["ceiling"]["sac"] and len(data["ceiling"]["sac_by_width"]) == 2


def test_numbers_finite_and_positive(quick):
    _, data, _ = quick
    trainer_rows = [r for k in ("num_envs", "updates_per_step", "width", "horizon_train") for r in data["axes"][k]]
    for r in trainer_rows:
        for k in ("env_steps_per_s", "updates_per_s", "s_per_chunk", "s_per_update", "first_chunk_s",
                  "collect_env_steps_per_s", "collect_s_per_chunk"):
            assert _pos(r[k]), (k, r)
        assert r["updates_per_chunk"] == r["chunk_iterations"] * r["updates_per_step"]
    for r in data["axes"]["horizon_eval"]:
        for k in ("eval_s", "first_eval_s", "monitor_s", "rollout_steps_per_s"):
            assert _pos(r[k]), (k, r)
    for r in data["ceiling"]["critic"] + data["ceiling"]["sac"] + data["ceiling"]["sac_by_width"]:
        assert _pos(r["updates_per_s"]) and _pos(r["flops_analytic"])
    s = data["summary"]
    for k in ("trainer_updates_per_s", "sac_ceiling_updates_per_s", "trainer_over_sac_ceiling",
              "critic_ceiling_updates_per_s", "achieved_gflops", "flops_per_update_analytic"):
        assert _pos(s[k]), k
    assert s["pct_of_peak"] is None or _pos(s["pct_of_peak"])
    # The base point's analytic count is the hand formula's; XLA's (when given) adds elementwise work.
    fl = data["flops"]["by_width"]["32"]
    assert fl["analytic"] == cost_model.sac_update_flops(4, 2, (32, 32), 32)["total"]
    if fl["xla"] is not None:
        assert 0.8 < fl["xla"] / fl["analytic"] < 2.0


def test_figure_written(quick):
    _, data, png = quick
    assert png.is_file() and png.stat().st_size > 10_000
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert data["figure"] == str(png)
