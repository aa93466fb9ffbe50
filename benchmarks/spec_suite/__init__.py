"""The public spec suite: new STL specs for the three systems, each a minimal training config
(``[env]`` name, an inline ``[spec]``, ``[tube]`` with only its shape, ``[run]``) that the
defaults must train to 100% satisfaction; one command trains them all and reports.

    python -m benchmarks.spec_suite                                  # every spec, seeds 0,1,2, 300 s a run
    python -m benchmarks.spec_suite --only turtlebot_either_dock --seeds 0
    python -m benchmarks.spec_suite --vmap-seeds --budget-s 60       # a GPU: the 3 seeds in one process
    python -m benchmarks.spec_suite --quick --out /tmp/q.json        # smoke run (the test suite's)
    python -m benchmarks.spec_suite --list
    python -m benchmarks.spec_suite.check_feasible                   # hand-made controllers show feasibility

Each run is ``python -m stt_rl.train --compile-cache DIR benchmarks/spec_suite/specs/NAME.toml
run.seed=S run.out_dir=RUNS/NAME_seedS run.stop_at_satisfaction=true`` (cold: a fresh cache
folder per run). Writes ``--out`` (default benchmarks/results/spec_suite.json) and the markdown
table next to it (spec_suite.md). Also a phase of ``python -m benchmarks``. The specs, what each
covers and why each is feasible: benchmarks/spec_suite/README.md.
"""
from benchmarks.spec_suite.suite import QUICK_SPEC, SPECS_DIR, list_specs, main, summarize

__all__ = ["main", "list_specs", "summarize", "SPECS_DIR", "QUICK_SPEC"]
