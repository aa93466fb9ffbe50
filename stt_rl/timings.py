"""Where a run's wall time goes: consecutive phases of the train CLI, with JAX's tracing and XLA
compilation taken out of the phase they happened in.

    clock = PhaseClock(t_start)          # t_start: the clock's zero (the train module's import)
    clock.mark("imports")                # the time since the last mark is the imports'
    with clock.phase("training"):        # the same, as a block
        state, m = trainer.train_chunk(state)
    clock.summary()                      # {"phases_s": {...}, "compile_s": {...}, ...}

Each mark closes the interval since the previous one under its phase. JAX reports every trace
(``jaxpr_trace_duration``: Python to jaxpr), lowering (``jaxpr_to_mlir_module_duration``) and
XLA compilation (``backend_compile_duration``) through ``jax.monitoring``; the clock listens, and
what happened inside an interval is moved out of it: traces and lowerings into "tracing", XLA
compilations into "compilation" under the program named by the interval's phase (the program that
phase runs: "init", "chunk", "evaluator", "final_evaluation"; "build" for the shape checks and
the small eager ops of the set-up). So the phases partition the wall time from `t_start` to the
last mark, and ``total_s`` is their sum. Only events of the thread that made the clock count: a
program compiled in another thread overlaps the phases (its XLA seconds are in
``background_compile_s``), and the time spent waiting for it is marked "compilation" under its
program.
"""
from __future__ import annotations

import collections
import contextlib
import sys
import threading
import time

import jax

__all__ = ["PhaseClock", "TRACE_EVENTS", "COMPILE_EVENT", "PHASES", "format_summary"]

TRACE_EVENTS = ("/jax/core/compile/jaxpr_trace_duration",
                "/jax/core/compile/jaxpr_to_mlir_module_duration")
COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"
CACHE_EVENT = "/jax/compilation_cache/cache_retrieval_time_sec"
# The order of the report; a phase not marked is 0.
PHASES = ("imports", "build", "tube", "tracing", "compilation", "training", "evaluation",
          "checkpoints", "logging", "final_evaluation")

_LISTENING: list["PhaseClock"] = []
_LOCK = threading.Lock()


def _listener(event: str, duration: float, **kw) -> None:
    for clock in tuple(_LISTENING):
        clock._event(event, float(duration), kw.get("fun_name"))


_REGISTERED = False


def _register() -> None:
    global _REGISTERED
    with _LOCK:
        if not _REGISTERED:  # jax.monitoring has no unregister: one listener for every clock
            jax.monitoring.register_event_duration_secs_listener(_listener)
            _REGISTERED = True


class PhaseClock:
    """Wall seconds per phase of a run since `t_start` (a ``time.time()`` value); module doc."""

    def __init__(self, t_start: float):
        self.t_start = float(t_start)
        self._last = self.t_start
        self._thread = threading.get_ident()
        self.phases: dict[str, float] = collections.defaultdict(float)
        self.compile_s: dict[str, float] = collections.defaultdict(float)
        self.programs: dict[str, float] = collections.defaultdict(float)  # fun_name -> XLA s
        self.counts = collections.Counter()
        self._trace = self._compile = 0.0  # since the last mark
        self._by_fun: dict[str, float] = collections.defaultdict(float)
        self.background: dict[str, float] = collections.defaultdict(float)
        _register()
        _LISTENING.append(self)

    def _event(self, event: str, duration: float, fun_name) -> None:
        if threading.get_ident() != self._thread:
            if event == COMPILE_EVENT:
                self.background[str(fun_name)] += duration
            return
        if event in TRACE_EVENTS:
            self._trace += duration
            self.counts["traces" if event == TRACE_EVENTS[0] else "lowerings"] += 1
        elif event == COMPILE_EVENT:
            self._compile += duration
            self._by_fun[str(fun_name)] += duration
            self.counts["compilations"] += 1
        elif event == CACHE_EVENT:
            self.counts["cache_hits"] += 1

    def mark(self, phase: str, program: str | None = None, now: float | None = None) -> float:
        """Close the interval since the last mark as `phase`, its tracing and compilation moved
        out (the compilation under `program`, default `phase`); returns the interval's seconds."""
        now = time.time() if now is None else float(now)
        spent = max(now - self._last, 0.0)
        trace, comp = min(self._trace, spent), min(self._compile, max(spent - self._trace, 0.0))
        self.phases[phase] += spent - trace - comp
        if phase == "compilation":  # waiting for a program compiled in another thread
            self.compile_s[program or phase] += spent - trace - comp
        self.phases["tracing"] += trace
        self.phases["compilation"] += comp
        if comp > 0:
            self.compile_s[program or phase] += comp
        for f, s in self._by_fun.items():
            self.programs[f] += s
        self._trace = self._compile = 0.0
        self._by_fun.clear()
        self._last = now
        return spent

    @contextlib.contextmanager
    def phase(self, name: str, program: str | None = None):
        """Mark what came before as "logging" (the loop's bookkeeping), the block as `name`
        (its compilation under `program`)."""
        self.mark("logging")
        try:
            yield
        finally:
            self.mark(name, program)

    def close(self) -> None:
        """Stop listening to JAX's events (the numbers stay)."""
        if self in _LISTENING:
            _LISTENING.remove(self)

    def summary(self) -> dict:
        """phases_s (PHASES order, every phase present), compile_s by program, the XLA seconds
        of the slowest programs by JAX's function name, event counts and total_s (the sum)."""
        phases = {p: round(self.phases.get(p, 0.0), 4) for p in PHASES}
        phases.update({p: round(v, 4) for p, v in self.phases.items() if p not in phases})
        top = sorted(self.programs.items(), key=lambda kv: -kv[1])[:8]
        return {"phases_s": phases, "total_s": round(sum(self.phases.values()), 4),
                "compile_s": {k: round(v, 4) for k, v in sorted(self.compile_s.items(), key=lambda kv: -kv[1])},
                "programs_s": {k: round(v, 4) for k, v in top}, "counts": dict(self.counts),
                "background_compile_s": {k: round(v, 4) for k, v in self.background.items()}}


def format_summary(s: dict) -> str:
    """One log line of a ``PhaseClock.summary`` `s`: the phases over 0.05 s, compilation split by
    program, and the total."""
    comp = ", ".join(f"{k} {v:.1f}" for k, v in s["compile_s"].items() if v >= 0.05)
    parts = []
    for k, v in s["phases_s"].items():
        if v < 0.05:
            continue
        parts.append(f"{k.replace('_', ' ')} {v:.1f} s" + (f" ({comp})" if k == "compilation" and comp else ""))
    return f"timings: {', '.join(parts)}; total {s['total_s']:.1f} s"


def log(s: dict, stream=None) -> None:
    """Print ``format_summary(s)`` to `stream` (default stderr)."""
    print(format_summary(s), file=stream or sys.stderr, flush=True)
