"""Checkpoints of the whole TrainState (params, optimizer states, buffer, env states, rng keys,
counters) with orbax: every save is atomic (a temporary directory renamed into place), the last k
are kept plus the best by evaluation satisfaction, then robustness.

    mgr = Checkpointer(run_dir / "checkpoints", keep=3)
    mgr.save(step, state, meta={"eval_satisfaction": 1.0, ...})
    state, step = mgr.restore(trainer, which="last")   # or "best", or a step number

Saves are asynchronous: ``save`` copies the state on its devices (the training chunk donates
its buffers) and returns while orbax writes it in a thread (0.06 s instead of 0.5 s a save on
the 2-core CPU: orbax's own overhead, whatever the state's size); the next save, a read or
``close`` waits for it first. Orbax finalizes a save by renaming its temporary directory, so a
process killed mid-write leaves the previous checkpoints as they were.

Recovery: a checkpoint that cannot be read (a corrupt file, a missing part, an unreadable meta)
is skipped by "last" and "best" with a one-line warning, for the newest (or next best) intact
one; a step asked for by number is not replaced. ``discard_partial`` removes what a process killed
mid-save left (orbax's temporary directories), and the train CLI's resume calls it.
"""
from __future__ import annotations

import contextlib
import logging
import math
import os
import shutil
import sys
import time
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp

from stt_rl.config_io import ConfigError

__all__ = ["Checkpointer", "CheckpointError", "score", "TMP_MARK"]

MAX_SKIP_S = 10.0
"""A save not required is skipped only while the previous one, begun less than this long ago, is
still being written: a killed run loses at most about this much training past the write time."""

TMP_MARK = ".orbax-checkpoint-tmp"
"""In the name of orbax's temporary directory of a save in progress (renamed when complete)."""


class CheckpointError(ConfigError):
    """No usable checkpoint: none intact, or a meta that disagrees with its data; the message
    names the directory and what to do."""

    kind = "checkpoint"


def _why(e: BaseException) -> str:
    """The first line of an exception (tensorstore's messages run over many), with its type."""
    text = str(e).strip().splitlines()
    first = text[0] if text else ""
    return f"{type(e).__name__}: {first[:160] + '...' if len(first) > 160 else first}"


def _closed_loop(unraisable) -> bool:
    return isinstance(unraisable.exc_value, RuntimeError) and "Event loop is closed" in str(unraisable.exc_value)


def _quiet_failed_reads() -> None:
    """Drop the unraisable "Event loop is closed" errors that tensorstore's outstanding reads of a
    failed restore raise once orbax has closed their event loop, and asyncio's reports of its
    other failed reads (a dozen tracebacks or more, after the error itself was reported); every
    other error still reaches the hook and the log."""
    previous = sys.unraisablehook
    if getattr(previous, "_stt_rl_quiet", False):
        return

    def hook(unraisable):
        if not _closed_loop(unraisable):
            previous(unraisable)

    hook._stt_rl_quiet = True
    sys.unraisablehook = hook
    logging.getLogger("asyncio").addFilter(_orbax_task_errors)


@contextlib.contextmanager
def _orbax_warnings_off():
    """Orbax's warnings while it reads (absl's logger), such as a missing metadata file of a
    broken checkpoint: the failure itself is reported once, by us."""
    log = logging.getLogger("absl")
    level = log.level
    log.setLevel(max(level, logging.ERROR))
    try:
        yield
    finally:
        log.setLevel(level)


_READ_DIRS: set[str] = set()  # the checkpoint folders restored from (their reads' errors are ours)


def _orbax_task_errors(record: logging.LogRecord) -> bool:
    """A logging filter: False for asyncio's "Task/Future exception was never retrieved" of an
    orbax or tensorstore read of a checkpoint folder (the other reads of a failed restore)."""
    exc = record.exc_info[1] if record.exc_info else None
    if exc is None:
        return True
    if any(d in str(exc) for d in _READ_DIRS):
        return False
    tb = exc.__traceback__
    while tb is not None:
        if "orbax" in tb.tb_frame.f_code.co_filename:
            return False
        tb = tb.tb_next
    return True


def _leaves(tree) -> tuple[dict, list, Any]:
    """The TrainState as {leaf index: array} without zero-size leaves (orbax refuses those; MJX
    states carry some), plus all leaves and the treedef to rebuild it."""
    leaves, treedef = jax.tree.flatten(tree)
    stored = {str(i): x for i, x in enumerate(leaves) if math.prod(x.shape) > 0}
    return stored, leaves, treedef


def score(meta: dict) -> float:
    """Order of "best": satisfaction first, robustness (squashed below one rollout's worth) second."""
    sat = meta.get("eval_satisfaction")
    if sat is None or (isinstance(sat, float) and math.isnan(sat)):
        return -math.inf
    n = max(int(meta.get("eval_episodes", 1000)), 1)
    rob = float(meta.get("eval_robustness_mean", 0.0))
    rob = 0.0 if math.isnan(rob) else rob
    return float(sat) + (0.49 / n) * math.tanh(rob)


class Checkpointer:
    """The run's checkpoints: keeps the last ``keep`` and the best (by ``score``), also across
    resumes. The pruning is ours, from the scores stored in each checkpoint's meta: orbax's own
    BestN policy forgets the metrics of checkpoints written by an earlier process, and would then
    delete the best one at the first save after a resume."""

    def __init__(self, directory, keep: int = 3, create: bool = True):
        """The checkpoints in `directory` (made when `create`), keeping the last `keep` and the best."""
        self.directory = os.path.abspath(os.fspath(directory))
        self.keep = max(int(keep), 1)
        self._pending = False  # a save written in orbax's thread, not yet waited for
        self._best: float | None = None  # the best score on disk or being written (read at the first save)
        self._started = 0.0  # time.monotonic() at the start of the last save
        options = ocp.CheckpointManagerOptions(
            enable_async_checkpointing=True,  # written in a thread; see save()
            create=create,
            # A run killed mid-save leaves a tmp dir. Orbax's own cleanup runs in a thread (racing
            # anything else that reads the folder) and in every reader (which would delete the
            # save in progress of a training run); the train CLI's resume calls discard_partial.
            cleanup_tmp_directories=False,
        )
        with _orbax_warnings_off():  # it reads every step's metadata, a broken one's too
            self.manager = ocp.CheckpointManager(self.directory, options=options)

    def save(self, step: int, state, meta: dict | None = None, required: bool = True) -> bool:
        """Start writing checkpoint `step` of `state` (a TrainState) with `meta` (JSON; its score
        added), after the previous save has finished and been pruned. Returns once `state` is
        copied (the caller may donate or change its buffers): True. With ``required=False`` a save
        that would wait for the previous one's write (begun less than MAX_SKIP_S ago), and would not
        be the new best, is skipped (False): the last checkpoint on disk is then older, and training
        does not stall on the disk (a GPU run's replay buffer outruns it)."""
        meta = dict(meta or {})
        meta["score"] = score(meta)
        meta = {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in meta.items()}
        if self._best is None:
            best = self.best_step()
            self._best = -math.inf if best is None else float(self.meta(best).get("score") or -math.inf)
        if (not required and meta["score"] <= self._best and self._pending and self.manager.is_saving_in_progress()
                and time.monotonic() - self._started < MAX_SKIP_S):
            return False
        self._best = max(self._best, meta["score"])
        self.wait()
        self._started = time.monotonic()
        # Fresh buffers on the same devices: the next training chunk donates the state's own,
        # and orbax reads them after save() returns.
        snapshot = jax.device_put(_leaves(state)[0], may_alias=False)
        self.manager.save(
            int(step),
            args=ocp.args.Composite(state=ocp.args.StandardSave(snapshot),
                                    meta=ocp.args.JsonSave(meta)),
            force=True,
        )
        self._pending = True
        return True

    def wait(self) -> None:
        """Wait for the save in progress (if any) to be on disk, then prune (its errors raise here)."""
        if self._pending:
            self._pending = False
            self.manager.wait_until_finished()
            self._prune()

    def _prune(self) -> None:
        """Delete all but the last ``keep`` steps and the best step (after the new one is on disk)."""
        steps = sorted(self.steps())
        keep = set(steps[-self.keep:])
        best = self.best_step()
        if best is not None:
            keep.add(best)
        for s in steps:
            if s not in keep:
                self.manager.delete(s)

    def steps(self):
        """The steps of the checkpoints on disk (after the save in progress)."""
        self.wait()
        return list(self.manager.all_steps())

    def latest_step(self):
        """The newest step on disk, or None."""
        self.wait()
        return self.manager.latest_step()

    def partial(self) -> list[str]:
        """Names of the half-written checkpoints in the directory (a save killed midway)."""
        self.wait()
        if not os.path.isdir(self.directory):
            return []
        return sorted(n for n in os.listdir(self.directory) if TMP_MARK in n)

    def discard_partial(self) -> list[str]:
        """Remove the half-written checkpoints (``partial``), returning their names: only the
        process that owns the run may, since another may be writing one."""
        names = self.partial()
        for n in names:
            shutil.rmtree(os.path.join(self.directory, n), ignore_errors=True)
        if names:
            with _orbax_warnings_off():
                self.manager.reload()
        return names

    def best_step(self):
        """The step with the highest score (satisfaction, then robustness); ties: the latest. A
        step whose meta cannot be read scores lowest."""
        return next(iter(self._by_score()), None)

    def _by_score(self) -> list[int]:
        scored = []
        for s in sorted(self.steps()):
            try:
                sc = self.meta(s).get("score")
            except CheckpointError:
                sc = None
            scored.append((-math.inf if sc is None else float(sc), s))
        return [s for _, s in sorted(scored, reverse=True)]

    def meta(self, step: int) -> dict:
        """The meta dict saved with checkpoint `step` (a CheckpointError if it cannot be read)."""
        try:
            with _orbax_warnings_off():
                r = self.manager.restore(int(step), args=ocp.args.Composite(meta=ocp.args.JsonRestore()))
            meta = r["meta"]
        except Exception as e:  # any failure to read is a broken checkpoint, whatever raised it
            raise CheckpointError(f"checkpoint {step} in {self.directory}: unreadable meta ({_why(e)})") from None
        if not isinstance(meta, dict):
            raise CheckpointError(f"checkpoint {step} in {self.directory}: its meta is not a JSON object")
        return dict(meta)

    def restore(self, trainer, which: Any = "last", key=None):
        """(TrainState on the trainer's shardings, step) from "last", "best" or a step number.
        "last" and "best" skip a checkpoint that cannot be read, with a warning, for the next
        newest (or next best) one; a CheckpointError when none can be read."""
        if which in ("last", "latest"):
            order = sorted(self.steps(), reverse=True)
        elif which == "best":
            order = self._by_score()
        else:
            order = [int(which)]
            if order[0] not in self.steps():
                raise CheckpointError(f"no checkpoint {order[0]} in {self.directory}")
        if not order:
            raise CheckpointError(f"no checkpoint in {self.directory}")
        abstract = jax.eval_shape(trainer.init, jax.random.PRNGKey(0) if key is None else key)
        target = jax.tree.map(
            lambda x, s: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=s),
            abstract, trainer.state_shardings,
        )
        failed = []
        _READ_DIRS.add(self.directory)
        _quiet_failed_reads()  # before the read: some of those errors come while it fails
        for step in order:
            try:
                return self._restore(step, target), int(step)
            except Exception as e:  # a corrupt or partial checkpoint: tensorstore, orbax, json errors
                failed.append(f"{step} ({_why(e)})")
                if len(order) > 1 and step != order[-1]:
                    print(f"warning: checkpoint {step} in {self.directory} cannot be read ({_why(e)}); "
                          f"trying checkpoint {order[order.index(step) + 1]}", file=sys.stderr)
        raise CheckpointError(f"no intact checkpoint in {self.directory}: "
                              f"{'; '.join(failed)}")

    def _restore(self, step: int, target):
        stored, leaves, treedef = _leaves(target)
        with _orbax_warnings_off():
            r = self.manager.restore(
                int(step),
                args=ocp.args.Composite(state=ocp.args.StandardRestore(stored), meta=ocp.args.JsonRestore()),
            )
        restored = [
            r["state"][str(i)] if str(i) in stored
            else jax.device_put(np.zeros(x.shape, x.dtype), x.sharding)
            for i, x in enumerate(leaves)
        ]
        return jax.tree.unflatten(treedef, restored)

    def close(self):
        """Finish the save in progress, then release orbax's manager."""
        self.wait()
        self.manager.close()
