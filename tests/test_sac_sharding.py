"""The sharded training chunk on 2 and 4 (forced host) devices equals the 1-device chunk, to tolerance.

Runs in a subprocess: --xla_force_host_platform_device_count must be set before jax starts and
must not leak into the other tests.
"""
import os
import subprocess
import sys
import textwrap

import pytest

SCRIPT = textwrap.dedent("""
    import os
    import jax, numpy as np
    from stt_rl.config import SACConfig
    from stt_rl.sac import make_train
    from stt_rl.sac.toy import BandTracking
    n = int(os.environ["STT_RL_TEST_DEVICES"])
    assert len(jax.devices()) == n, jax.devices()
    env = BandTracking()
    cfg = SACConfig(num_envs=8, batch_size=32, updates_per_step=2, hidden_sizes=(16, 16),
                    buffer_size=4000, learning_starts=80, learning_rate=1e-3)
    out = {}
    for d in (1, n):
        tr = make_train(cfg, env, chunk_iterations=30, devices=jax.devices()[:d])
        st = tr.init(jax.random.PRNGKey(0))
        if d == n:
            assert len(st.buffer.data.sharding.device_set) == n
            assert st.buffer.data.addressable_shards[0].data.shape[2] == 8 // n
            assert len(st.actor_params["params"]["MLP_0"]["Dense_0"]["kernel"].sharding.device_set) == n
        for _ in range(2):
            st, m = tr.train_chunk(st)
        out[d] = jax.device_get((st, m))
    (s1, m1), (s2, m2) = out[1], out[n]
    leaves1, leaves2 = jax.tree.leaves(s1), jax.tree.leaves(s2)
    assert len(leaves1) == len(leaves2)
    for a, b in zip(leaves1, leaves2):
        np.testing.assert_allclose(np.asarray(a, np.float64), np.asarray(b, np.float64), rtol=2e-3, atol=2e-4)
    for k in m1:
        np.testing.assert_allclose(m1[k], m2[k], rtol=2e-3, atol=2e-4, err_msg=k)
    assert int(s1.updates[0]) > 0
    print("SHARDED_OK", float(m1["critic_loss"][0]), float(m2["critic_loss"][0]))
""")


@pytest.mark.parametrize("n", [2, 4])
def test_sharded_devices_match_one(n):
    env = dict(os.environ)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={n}").strip()
    env["STT_RL_TEST_DEVICES"] = str(n)
    env["JAX_PLATFORMS"] = "cpu"
    r = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0 and "SHARDED_OK" in r.stdout, r.stdout[-3000:] + r.stderr[-5000:]
