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
