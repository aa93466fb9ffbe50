"""A planner's program compiled ahead: jitted for the argument shapes it will be called with, so
that the planner's compile thread can compile it while the warm start's MILP solves
(``reference.Programs.start``), or compiled when first called.

    prog = Ahead(fn, (jax.ShapeDtypeStruct((T + 1, n), jnp.float32), ...))
    thread_job = prog.compile
    out = prog(X, ...)      # float32 arguments
"""
from __future__ import annotations

import threading

import jax
import numpy as np

from stt_rl.xla import compile_options

__all__ = ["Ahead"]


class Ahead:
    """``fn`` jitted with the planner's compile options (``program``), for ``shapes``: compiled
    once (``compile``; a second caller waits for the first), called with its arguments as float32."""

    def __init__(self, fn, shapes, program: str = "plan"):
        self._fn = jax.jit(fn, compiler_options=compile_options(program, "cpu"))
        self._shapes = tuple(shapes)
        self._compiled = None
        self._lock = threading.Lock()

    def compile(self):
        """Compile the program now (once; another caller waits for it)."""
        with self._lock:
            if self._compiled is None:
                self._compiled = self._fn.lower(*self._shapes).compile()
        return self._compiled

    def __call__(self, *args):
        return self.compile()(*(np.asarray(a, np.float32) for a in args))
