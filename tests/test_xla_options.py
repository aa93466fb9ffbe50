"""stt_rl.xla: per-program XLA compile options, and those this jaxlib does not know left out."""
import jax
import numpy as np
import pytest

from stt_rl import xla


def test_options_per_program_and_platform():
    plan = xla.compile_options("plan", "cpu")
    assert plan["xla_backend_optimization_level"] == 0
    assert xla.compile_options("chunk", "cpu") == {"xla_backend_optimization_level": 1}
    assert xla.compile_options("plan", "gpu") is None
    with pytest.raises(ValueError, match="unknown program 'nope'"):
        xla.compile_options("nope", "cpu")
    # whatever it returns, this jaxlib compiles with it
    f = jax.jit(lambda x: x * 2, compiler_options=xla.compile_options("sample", "cpu"))
    assert float(f(np.float32(2))) == 4.0


def test_an_option_xla_lacks_is_left_out(monkeypatch):
    monkeypatch.setitem(xla.CPU_OPTIONS, "plan", {"xla_backend_optimization_level": 0,
                                                   "xla_no_such_option_anywhere": True})
    assert xla.compile_options("plan", "cpu") == {"xla_backend_optimization_level": 0}
    assert xla._known("xla_no_such_option_anywhere", True) is False


def test_host_map_keeps_order_and_values():
    f = jax.jit(lambda x: (x * 3.0).sum())
    xs = [np.full((8,), float(i), np.float32) for i in range(5)]
    assert [float(v) for v in xla.host_map(f, xs)] == [24.0 * i for i in range(5)]
    assert xla.host_map(f, []) == []
