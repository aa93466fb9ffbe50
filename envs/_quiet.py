"""Imports MuJoCo's MJX without the two lines its optional-warp probe prints.

`mujoco.mjx.warp` tries `import warp` at import time and, where warp is absent (everywhere but an
NVIDIA-warp install), *prints* "Failed to import warp: ..." and "Failed to import mujoco_warp: ..."
to stdout: the probe's expected outcome, not an error. brax imports it too.
Imported first by `envs.mjx` (before MJX): only lines starting with those two prefixes are dropped, only
while that import runs; anything else it writes passes through, and an import error still raises.
"""
from __future__ import annotations

import contextlib
import importlib
import sys

PROBE_MODULE = "mujoco.mjx.warp"
DROPPED = ("Failed to import warp:", "Failed to import mujoco_warp:")


class _DropLines:
    """A write-through stream that swallows whole lines starting with one of `prefixes`."""

    def __init__(self, stream, prefixes: tuple[str, ...]):
        self._stream, self._prefixes, self._buf = stream, prefixes, ""

    def write(self, text: str) -> int:
        self._buf += text
        *lines, self._buf = self._buf.split("\n")
        for line in lines:
            if not line.startswith(self._prefixes):
                self._stream.write(line + "\n")
        return len(text)

    def flush(self) -> None:
        if self._buf and not self._buf.startswith(self._prefixes):
            self._stream.write(self._buf)
        self._buf = ""
        self._stream.flush()

    def __getattr__(self, name):
        return getattr(self._stream, name)


def import_quietly(module: str = PROBE_MODULE, prefixes: tuple[str, ...] = DROPPED):
    """`importlib.import_module(module)` with the lines starting with `prefixes` dropped from stdout."""
    if module in sys.modules:
        return sys.modules[module]
    out = _DropLines(sys.stdout, prefixes)
    try:
        with contextlib.redirect_stdout(out):
            return importlib.import_module(module)
    finally:
        out.flush()


try:
    import_quietly()
except ImportError:  # no MuJoCo MJX at all: the mjx backend says so when it is used
    pass
