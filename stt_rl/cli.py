"""The `stt-rl` console script: one command, a subcommand per tool.

    stt-rl train CONFIG [key=value ...]       python -m stt_rl.train
    stt-rl evaluate RUN_DIR [--episodes N]    python -m stt_rl.evaluate
    stt-rl export RUN_DIR -o DIR              python -m stt_rl.export
    stt-rl render RUN_DIR -o out.gif          python -m stt_rl.render
    stt-rl tubes synth|verify|plot ...        python -m stt_rl.tubes
    stt-rl stl check|... ...                  python -m stt_rl.stl

Each subcommand hands the rest of the command line to that module's `main(argv)`, imported only
when it runs (so `stt-rl --help` and `stt-rl stl` start without JAX's trainer stack), and exits
with its status. `stt-rl SUBCOMMAND --help` shows the subcommand's own options.
"""
from __future__ import annotations

import importlib
import sys
from typing import Sequence

# subcommand -> (module holding main(argv), one line for --help)
COMMANDS = {
    "train": ("stt_rl.train", "train a policy from a config TOML; writes a run directory"),
    "evaluate": ("stt_rl.evaluate", "judge a run's policy on N rollouts with the STL monitor"),
    "export": ("stt_rl.export", "write a run's policy for inference (stt_rl.load_policy)"),
    "render": ("stt_rl.render", "render rollouts of a run's policy to a GIF or MP4"),
    "tubes": ("stt_rl.tubes.__main__", "synthesize, verify or plot a spatiotemporal tube"),
    "stl": ("stt_rl.stl.cli", "check STL specs and monitor trajectories"),
}


def usage() -> str:
    width = max(len(c) for c in COMMANDS)
    lines = ["usage: stt-rl {" + ",".join(COMMANDS) + "} ...", "",
             "Train controllers that satisfy Signal Temporal Logic specs (STL -> tube -> SAC).", "",
             "subcommands:"]
    lines += [f"  {c:<{width}}  {text}" for c, (_, text) in COMMANDS.items()]
    lines += ["", "stt-rl SUBCOMMAND --help shows the options of each. stt-rl --version prints the version."]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Dispatch `argv` (default sys.argv[1:]) to the subcommand's module; returns its exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(usage())
        return 0 if argv else 2
    if argv[0] == "--version":
        from stt_rl import __version__
        print(f"stt-rl {__version__}")
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"stt-rl: unknown subcommand {name!r}; choose one of {', '.join(COMMANDS)}", file=sys.stderr)
        return 2
    module_name = COMMANDS[name][0]
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as e:
        if e.name != module_name:
            raise
        print(f"stt-rl {name}: not available in this version of stt-rl (no module {module_name})", file=sys.stderr)
        return 2
    sys.argv[0] = f"stt-rl {name}"
    status = module.main(rest)
    return int(status or 0)


if __name__ == "__main__":
    sys.exit(main())
