"""On-device ring buffer: preallocated arrays, one row of transitions per vectorised env step.

Layout ``data[rows, num_envs, features]``: inserting the ``num_envs`` transitions of one env step
writes one row with ``lax.dynamic_update_slice``. Inside a jitted, donated training chunk XLA does
that in place (no O(capacity) copy: the buffer is donated). Keeping the env axis as its own
axis is what lets the buffer be sharded with the environments along a "data" mesh axis.

Sampling is stratified over environments: sample ``j`` of a batch of ``B`` draws its env column
uniformly from the ``j``-th of ``B`` equal slices of the env axis (several samples share a column
when ``B > num_envs``) and its row uniformly from the filled rows. Every stored transition is equally
likely, and the draw does not depend on how many devices hold the env axis, so a sharded run
samples exactly what a single-device run does.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax


class Layout(NamedTuple):
    """Where each field of a transition sits in the packed feature axis."""

    obs_size: int
    action_size: int

    @property
    def features(self) -> int:
        """Floats per packed transition: obs, action, reward, discount, next obs."""
        return 2 * self.obs_size + self.action_size + 2

    def pack(self, obs, action, reward, discount, next_obs):
        """One packed row [..., features] of obs, action, reward, discount and next_obs."""
        return jnp.concatenate(
            [obs, action, reward[..., None], discount[..., None], next_obs], axis=-1
        ).astype(jnp.float32)

    def unpack(self, x):
        """(obs, action, reward, discount, next_obs) of packed rows x."""
        o, a = self.obs_size, self.action_size
        return (
            x[..., :o],
            x[..., o : o + a],
            x[..., o + a],
            x[..., o + a + 1],
            x[..., o + a + 2 :],
        )


class Buffer(NamedTuple):
    """The ring buffer's arrays (a pytree): the packed rows, the next row, the rows filled."""

    data: jax.Array  # [rows, envs, features]
    position: jax.Array  # int32: the next row to write
    filled: jax.Array  # int32: rows holding data (<= rows)


def init(rows: int, num_envs: int, features: int) -> Buffer:
    """An empty buffer of `rows` x `num_envs` transitions of `features` floats."""
    return Buffer(
        jnp.zeros((rows, num_envs, features), jnp.float32),
        jnp.zeros((), jnp.int32),
        jnp.zeros((), jnp.int32),
    )


def insert(buf: Buffer, row: jax.Array) -> Buffer:
    """Write one row ``[envs, features]`` at the insert position (in place under donation)."""
    rows = buf.data.shape[0]
    data = lax.dynamic_update_slice(buf.data, row[None].astype(buf.data.dtype), (buf.position, 0, 0))
    return Buffer(data, (buf.position + 1) % rows, jnp.minimum(buf.filled + 1, rows))


def sample_coords(key, filled, batch_size: int, num_envs: int, shape=()):
    """Global (row, env) coordinates of ``shape + (batch_size,)`` stratified uniform samples."""
    kr, kc = jax.random.split(key)
    row = jax.random.randint(kr, shape + (batch_size,), 0, jnp.maximum(filled, 1))
    u = jax.random.uniform(kc, shape + (batch_size,))
    j = jnp.arange(batch_size, dtype=jnp.float32)
    col = jnp.floor((j + u) * (num_envs / batch_size)).astype(jnp.int32)
    return row, jnp.clip(col, 0, num_envs - 1)


def gather(data, row, col):
    """Transitions at (row, col): ``[..., features]``; ``col`` is local to ``data``'s env axis."""
    return data[row, col]
