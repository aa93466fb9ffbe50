"""Checkpoints keep every leaf of a state, zero-size ones included (MJX states carry such leaves,
which orbax refuses to write)."""
import types

import jax
import jax.numpy as jnp
import numpy as np

from stt_rl.checkpoint import Checkpointer


def test_round_trip_with_zero_size_leaves(tmp_path):
    def init(key):
        return {"a": jax.random.normal(key, (3,)), "empty": jnp.zeros((0, 2), jnp.float32),
                "n": {"k": jnp.arange(4, dtype=jnp.int32)}}

    state = init(jax.random.PRNGKey(1))
    sharding = jax.sharding.SingleDeviceSharding(jax.devices()[0])
    trainer = types.SimpleNamespace(init=init, state_shardings=jax.tree.map(lambda _: sharding, state))
    mgr = Checkpointer(tmp_path / "ck", keep=2)
    mgr.save(7, state, meta={"eval_satisfaction": 0.5, "eval_robustness_mean": 0.1})
    restored, step = mgr.restore(trainer, which="last")
    assert step == 7
    assert jax.tree.structure(restored) == jax.tree.structure(state)
    for x, y in zip(jax.tree.leaves(state), jax.tree.leaves(restored)):
        assert x.shape == y.shape and x.dtype == y.dtype
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    mgr.close()


def test_best_checkpoint_survives_a_resume(tmp_path):
    """The last k and the best are kept, also by a new Checkpointer on the same folder (a resumed
    run): the best's score is read from its stored meta, not from the process that wrote it."""
    state = {"a": jnp.ones(3)}
    meta = lambda sat, rob: {"eval_satisfaction": sat, "eval_robustness_mean": rob, "eval_episodes": 10}
    mgr = Checkpointer(tmp_path / "ck", keep=2)
    mgr.save(1, state, meta(0.0, -0.9))  # the best: robustness breaks the tie at 0% satisfaction
    for s in (2, 3, 4):
        mgr.save(s, state, meta(0.0, -2.0))
    assert sorted(mgr.steps()) == [1, 3, 4] and mgr.best_step() == 1
    mgr.close()
    mgr = Checkpointer(tmp_path / "ck", keep=2)
    for s in (5, 6, 7):
        mgr.save(s, state, meta(0.0, -3.0))
    assert sorted(mgr.steps()) == [1, 6, 7] and mgr.best_step() == 1
    mgr.save(8, state, meta(0.5, -5.0))  # higher satisfaction wins over robustness
    assert sorted(mgr.steps()) == [7, 8] and mgr.best_step() == 8
    mgr.close()


def test_a_save_not_required_is_skipped_only_while_one_is_written(tmp_path):
    """save(required=False) returns False, writing nothing, while the previous save is still in
    orbax's thread and the new one would not be the best; a new best or a required save waits
    and is written."""
    state = {"a": jnp.arange(3, dtype=jnp.float32)}
    mgr = Checkpointer(tmp_path / "ck", keep=5)
    assert mgr.save(1, state, meta={"eval_satisfaction": 0.5})
    busy = mgr.manager.is_saving_in_progress
    mgr.manager.is_saving_in_progress = lambda: True  # the write of step 1 still going on
    try:
        assert not mgr.save(2, state, meta={"eval_satisfaction": 0.4}, required=False)
        assert mgr.save(3, state, meta={"eval_satisfaction": 0.6}, required=False)  # a new best
        assert mgr.save(4, state, meta={"eval_satisfaction": 0.1})  # required (the run's last)
    finally:
        mgr.manager.is_saving_in_progress = busy
    assert sorted(mgr.steps()) == [1, 3, 4]  # steps() waits for the write of 4
    assert mgr.save(5, state, meta={"eval_satisfaction": 0.2}, required=False)  # nothing in flight
    assert sorted(mgr.steps()) == [1, 3, 4, 5] and mgr.best_step() == 3
    mgr.close()
