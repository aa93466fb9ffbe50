"""XLA compile options per program of a run, by platform.

On the CPU, XLA's backend optimization level trades compile time for run time, and the run's
three programs sit at different points of that trade (measured on the idle 2-core CPU, the
spacecraft and turtlebot case configs):

- init runs once: level 0 compiles it ~3x faster (8 -> 3 CPU s), the same network parameters;
- the training chunk: level 1 compiles it in 15% less CPU time (17.0 -> 14.4 s, 13.9 -> 12.0 s)
  and runs as fast, with bit-identical training states after two chunks;
- the evaluator: level 1, 1-1.6 CPU s less, the same run time and the same results (level 0
  runs it 3-5x slower).

Other platforms keep XLA's defaults (nothing measured there).

``on_host()`` runs the enclosed programs on the host's CPU where the default backend is an
accelerator: the tube planner's programs are sequential loops of tiny operations (an iLQR
iteration is a few milliseconds of small matrix work), which a GPU runs one kernel launch at a
time and compiles slower.
"""
from __future__ import annotations

import contextlib
import os
from concurrent.futures import ThreadPoolExecutor

__all__ = ["CPU_OPTIONS", "NO_FUSION_EMITTERS", "compile_options", "on_host", "host_map"]

NO_FUSION_EMITTERS = {"xla_cpu_use_fusion_emitters": False}
"""XLA's CPU backend without its fusion emitters: the planner's iLQR of a turtlebot spec compiled
in 1.2 s instead of 2.7-4.4 s (level 0, the idle 2-core CPU, jax 0.10.2) and ran no slower, its
MPPI in 1.2 s instead of 1.8 s and ran 17% faster. The training chunk runs 30% slower so (6.9k ->
4.9k env steps/s, the quick start) and keeps them. An XLA without the option (jax 0.11's) leaves
it out (``compile_options``)."""

CPU_OPTIONS = {
    "init": {"xla_backend_optimization_level": 0, **NO_FUSION_EMITTERS},
    "chunk": {"xla_backend_optimization_level": 1},
    # The evaluator without them compiled 0.3-0.9 s faster and ran 1000 cart-pole rollouts in
    # 0.29-0.46 s against 0.24-0.31 s: a run stopping at its first evaluations gains, one that
    # trains for 60 evaluations pays a few seconds.
    "evaluator": {"xla_backend_optimization_level": 1, **NO_FUSION_EMITTERS},
    # The tube planner's programs (module doc, ``on_host``): the iLQR, the tracker's judge and
    # the funnel's closed loops run for milliseconds and compile for seconds, at XLA's cheapest
    # optimization (the turtlebot's iLQR: 6.2 -> 4.4 s to compile, 4.5 -> 5.9 ms an iteration).
    "plan": {"xla_backend_optimization_level": 0, **NO_FUSION_EMITTERS},
    # MPPI at level 1: at level 0 its monitor objective runs 7-18x slower (the cart-pole's fast
    # swing-up: 5.2 s against 0.7 s a sampling); level 1 compiles it in 1.4-1.5 s against
    # 2.0-2.4 s at the default and runs as fast (the spacecraft and that cart-pole, 2-core CPU).
    "sample": {"xla_backend_optimization_level": 1, **NO_FUSION_EMITTERS},
}


def compile_options(program: str, platform: str) -> dict | None:
    """The ``jax.jit(compiler_options=...)`` of `program` (a key of ``CPU_OPTIONS``) on
    `platform` ("cpu", "gpu", ...): None where XLA's defaults stand. An option this XLA does not
    know is left out (probed once per option)."""
    if program not in CPU_OPTIONS:
        raise ValueError(f"compile_options: unknown program {program!r}; one of {sorted(CPU_OPTIONS)}")
    if platform != "cpu":
        return None
    return {k: v for k, v in CPU_OPTIONS[program].items() if _known(k, v)}


_KNOWN: dict = {}


def _known(option: str, value) -> bool:
    """Whether this jaxlib's XLA takes the compile option (a tiny program compiled with it, on the
    host's CPU where there is one, once per option)."""
    key = (option, value)
    if key not in _KNOWN:
        import jax
        import numpy as np

        try:
            with on_host():
                jax.jit(lambda x: x + 1, compiler_options={option: value}).lower(np.float32(0)).compile()
            _KNOWN[key] = True
        except Exception as e:  # noqa: BLE001 -- jaxlib raises its runtime error for an unknown option
            if "compile option" not in str(e):
                raise
            _KNOWN[key] = False
    return _KNOWN[key]


@contextlib.contextmanager
def on_host():
    """Within it, jax places computations on the host's CPU where the default backend is an
    accelerator (a GPU); a no-op on the CPU, or where jax was started without its CPU platform
    (``JAX_PLATFORMS=cuda``). Arrays made within stay on the CPU: hand them on as numpy."""
    import jax

    if jax.default_backend() == "cpu":
        yield
        return
    try:
        cpu = jax.devices("cpu")[0]
    except RuntimeError:
        yield
        return
    with jax.default_device(cpu):
        yield


def host_map(fn, items) -> list:
    """``[fn(x) for x in items]`` in order, as many at once as the host has cores, each under
    ``on_host``: the planner's programs are sequential loops of small operations, one core each,
    and XLA lets go of the GIL while they run (the cart-pole's four polishes in 1.0-1.2 s instead
    of 1.6 s on 2 cores)."""
    items = list(items)
    workers = min(len(items), os.cpu_count() or 1)
    if workers <= 1:
        return [fn(x) for x in items]

    def run(x):
        with on_host():  # a default device is the thread's own
            return fn(x)

    with ThreadPoolExecutor(workers, thread_name_prefix="stt-rl-host") as pool:
        return list(pool.map(run, items))
