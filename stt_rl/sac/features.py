"""The networks' input from an observation: the physical state normalized, then the rest.

An observation is ``[x (n entries), t / t_f, extra...]``, where the extras are what wrappers above
the time feature appended (the tube features of ``envs.aids.TubeFeatures``). The networks get
``[(x - obs_offset) / obs_scale, t / t_f, extra...]``; with ``time_aware = false`` (the ablation)
only the normalized state, so neither the time nor anything computed from it reaches them.
"""
from __future__ import annotations

from typing import Callable

import jax.numpy as jnp
import numpy as np

__all__ = ["make_features"]


def make_features(cfg, state_size: int) -> Callable:
    """obs [..., obs_size] -> network input, for `cfg` (a SACConfig: obs_offset, obs_scale,
    time_aware) and observations whose first `state_size` entries are the physical state."""
    n = int(state_size)
    off = np.zeros(n, np.float32) if not cfg.obs_offset else np.asarray(cfg.obs_offset, np.float32)
    scale = np.ones(n, np.float32) if not cfg.obs_scale else np.asarray(cfg.obs_scale, np.float32)
    if off.shape != (n,) or scale.shape != (n,):
        raise ValueError(f"sac.obs_offset/obs_scale must have {n} entries (the physical state)")
    identity = not cfg.obs_offset and not cfg.obs_scale

    def features(obs):
        x = obs[..., :n]
        if not identity:
            x = (x - off) / scale
        if not cfg.time_aware:
            return x
        return jnp.concatenate([x, obs[..., n:]], axis=-1)

    return features
