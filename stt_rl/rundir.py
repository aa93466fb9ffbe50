"""A run directory's tube and what it was made for: ``tube.json`` and ``run.json`` (the sha256 of
the spec and the tube's source, ``stt_rl.task.run_record``). A resume reuses the tube only if
the record matches; a fresh run refuses a directory that already holds a run."""
from __future__ import annotations

import hashlib
import json
import os

from stt_rl.config import ConfigError

__all__ = ["TUBE_FILE", "RUN_FILE", "spec_digest", "save_run_tube", "fresh_run_dir"]

TUBE_FILE = "tube.json"
RUN_FILE = "run.json"


def spec_digest(spec) -> str:
    """The sha256 of the spec: formula, variables, horizon, regions and initial set."""
    doc = {"formula": str(spec.formula), "variables": list(spec.variables),
           "horizon": repr(float(spec.horizon)),
           "regions": {k: repr(v) for k, v in sorted(dict(spec.regions or {}).items())},
           "initial": {k: [repr(float(a)), repr(float(b))] for k, (a, b) in sorted(dict(spec.initial or {}).items())}}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def save_run_tube(run_dir: str, tube, record: dict) -> None:
    """Write `tube` to RUN_DIR/tube.json and `record` (``run_record``) to RUN_DIR/run.json."""
    tube.save(os.path.join(run_dir, TUBE_FILE))
    with open(os.path.join(run_dir, RUN_FILE), "w") as f:
        json.dump(record, f, indent=1)


def fresh_run_dir(run_dir: str) -> None:
    """A ConfigError if `run_dir` already holds a run (a tube, checkpoints or metrics): a fresh
    run never trains on, or writes over, what another left there."""
    held = [n for n in (TUBE_FILE, "metrics.csv") if os.path.exists(os.path.join(run_dir, n))]
    ck = os.path.join(run_dir, "checkpoints")
    if os.path.isdir(ck) and os.listdir(ck):
        held.append("checkpoints/")
    if held:
        raise ConfigError(f"run.out_dir: {run_dir} already holds a run ({', '.join(held)}): resume it with "
                          f"--resume {run_dir}, or set another run.out_dir")
