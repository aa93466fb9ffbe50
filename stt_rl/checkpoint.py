"""Checkpoints of the whole TrainState (params, optimizer states, buffer, env states, rng keys,
counters) with orbax: every save is atomic (a temporary directory renamed into place), the last k
are kept plus the best by evaluation satisfaction, then robustness.

    mgr = Checkpointer(run_dir / "checkpoints", keep=3)
    mgr.save(step, state, meta={"eval_satisfaction": 1.0, ...})
    state, step = mgr.restore(trainer, which="last")   # or "best", or a step number
"""
from __future__ import annotations

import math
import os
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp

__all__ = ["Checkpointer", "score"]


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

    def __init__(self, directory, keep: int = 3):
        self.directory = os.path.abspath(os.fspath(directory))
        self.keep = max(int(keep), 1)
        options = ocp.CheckpointManagerOptions(
            enable_async_checkpointing=False,  # a save is on disk when save() returns
            create=True,
            cleanup_tmp_directories=True,  # a run killed mid-save leaves a tmp dir: drop it
        )
        self.manager = ocp.CheckpointManager(self.directory, options=options)

    def save(self, step: int, state, meta: dict | None = None) -> None:
        """Write checkpoint `step` of `state` (a TrainState) with `meta` (JSON; its score added), then prune."""
        meta = dict(meta or {})
        meta["score"] = score(meta)
        meta = {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in meta.items()}
        self.manager.save(
            int(step),
            args=ocp.args.Composite(state=ocp.args.StandardSave(_leaves(state)[0]),
                                    meta=ocp.args.JsonSave(meta)),
            force=True,
        )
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
        """The steps of the checkpoints on disk."""
        return list(self.manager.all_steps())

    def latest_step(self):
        """The newest step on disk, or None."""
        return self.manager.latest_step()

    def best_step(self):
        """The step with the highest score (satisfaction, then robustness); ties: the latest."""
        best, best_score = None, -math.inf
        for s in sorted(self.steps()):
            sc = self.meta(s).get("score")
            sc = -math.inf if sc is None else float(sc)
            if best is None or sc >= best_score:
                best, best_score = s, sc
        return best

    def meta(self, step: int) -> dict:
        """The meta dict saved with checkpoint `step`."""
        r = self.manager.restore(int(step), args=ocp.args.Composite(meta=ocp.args.JsonRestore()))
        return dict(r["meta"])

    def restore(self, trainer, which: Any = "last", key=None):
        """(TrainState on the trainer's shardings, step) from "last", "best" or a step number."""
        if which in ("last", "latest"):
            step = self.latest_step()
        elif which == "best":
            step = self.best_step()
        else:
            step = int(which)
        if step is None:
            raise FileNotFoundError(f"no checkpoint in {self.directory}")
        abstract = jax.eval_shape(trainer.init, jax.random.PRNGKey(0) if key is None else key)
        target = jax.tree.map(
            lambda x, s: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=s),
            abstract, trainer.state_shardings,
        )
        stored, leaves, treedef = _leaves(target)
        r = self.manager.restore(
            int(step),
            args=ocp.args.Composite(state=ocp.args.StandardRestore(stored), meta=ocp.args.JsonRestore()),
        )
        restored = [
            r["state"][str(i)] if str(i) in stored
            else jax.device_put(np.zeros(x.shape, x.dtype), x.sharding)
            for i, x in enumerate(leaves)
        ]
        return jax.tree.unflatten(treedef, restored), int(step)

    def close(self):
        """Release orbax's manager."""
        self.manager.close()
