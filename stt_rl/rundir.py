"""A run directory: its tube and what it was made for (``tube.json`` and ``run.json``: the sha256
of the spec and the tube's source, ``stt_rl.task.run_record``), whether it can be written, and
the state a resume continues from. A resume reuses the tube only if the record matches; a fresh
run refuses a directory that already holds a run."""
from __future__ import annotations

import hashlib
import json
import os
import sys
import tempfile

import jax
import numpy as np

from stt_rl.config import ConfigError

__all__ = ["TUBE_FILE", "RUN_FILE", "spec_digest", "save_run_tube", "fresh_run_dir", "check_out_dir",
           "resume_state"]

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


def check_out_dir(run_dir: str, key: str = "run.out_dir") -> None:
    """A ConfigError naming `key` unless the run directory `run_dir` exists as a writable
    directory or can be made: tried by writing a temporary file in it (or in its nearest existing
    parent), removed at once, so a failed check leaves nothing behind."""
    if not str(run_dir).strip():
        raise ConfigError(f"{key}: empty; expected the run directory's path")
    path = os.path.abspath(run_dir)
    if os.path.exists(path) and not os.path.isdir(path):
        raise ConfigError(f"{key}: {run_dir} is a file, not a directory")
    probe = path
    while not os.path.exists(probe):
        probe = os.path.dirname(probe)
    if not os.path.isdir(probe):
        raise ConfigError(f"{key}: cannot create {run_dir}: {probe} is a file, not a directory")
    try:
        fd, tmp = tempfile.mkstemp(prefix=".stt-rl-write-test-", dir=probe)
    except OSError as e:
        where = run_dir if probe == path else f"{run_dir} (in {probe})"
        raise ConfigError(f"{key}: cannot write to {where}: {e.strerror or e}") from None
    os.close(fd)
    os.remove(tmp)


def resume_state(mgr, trainer, run_dir: str, per_chunk: int):
    """(state, chunk, meta) of the run's newest intact checkpoint, or (None, 0, {}) when there is
    none (killed before its first: it starts over). What a killed save left half-written is
    removed; checkpoints newer than the one restored (unreadable ones) are deleted, since the run
    writes them again; a meta that disagrees with its checkpoint is refused."""
    from stt_rl import checkpoint as ckpt  # orbax's import only where a run resumes

    for name in mgr.discard_partial():
        print(f"warning: removed a half-written checkpoint of the stopped run ({name})", file=sys.stderr)
    if not mgr.steps():
        print(f"{run_dir}: no complete checkpoint (the run stopped before its first): starting it "
              "over", file=sys.stderr)
        return None, 0, {}
    state, step = mgr.restore(trainer, which="last")
    for s in sorted(mgr.steps()):
        if s > step:
            mgr.manager.delete(s)
            print(f"warning: deleted unreadable checkpoint {s}; the run writes it again",
                  file=sys.stderr)
    meta = mgr.meta(step)
    where = f"--resume {run_dir}: checkpoint {step}"
    try:
        chunk, env_steps = int(meta["chunk"]), int(meta["env_steps"])
    except (KeyError, TypeError, ValueError):
        raise ckpt.CheckpointError(f"{where}: its meta lacks an integer chunk and env_steps "
                                   f"({meta!r})") from None
    held = int(np.asarray(jax.device_get(state.step)).reshape(-1)[0]) * per_chunk // trainer.chunk_iterations
    if chunk != step or env_steps != chunk * per_chunk or held != env_steps:
        raise ckpt.CheckpointError(
            f"{where}: its meta (chunk {chunk}, env_steps {env_steps}) disagrees with the checkpoint "
            f"(chunk {step}, {held} env steps in its state): the meta was edited, or the config "
            f"changed; restore them, or start a new run.out_dir")
    return state, chunk, meta
