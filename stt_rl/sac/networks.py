"""Actor and twin critics: small flax MLPs over the (time-augmented) observation.

The actor is a tanh-squashed Gaussian, so its actions live in [-1, 1]^m by construction: the
environment maps them onto the physical input set, which is how the input limits hold at every
step. The twin critics are two independent MLPs.
"""
from __future__ import annotations

import math
from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


class MLP(nn.Module):
    """Dense -> [LayerNorm] -> ReLU, repeated, then a linear head."""

    hidden_sizes: Sequence[int]
    out_size: int
    layer_norm: bool = False

    @nn.compact
    def __call__(self, x):
        for h in self.hidden_sizes:
            x = nn.Dense(h, kernel_init=nn.initializers.lecun_uniform())(x)
            if self.layer_norm:
                x = nn.LayerNorm()(x)
            x = nn.relu(x)
        return nn.Dense(self.out_size, kernel_init=nn.initializers.lecun_uniform())(x)


class Actor(nn.Module):
    """Gaussian policy head: returns (mean, log_std) before the tanh squash."""

    action_size: int
    hidden_sizes: Sequence[int] = (256, 256)
    layer_norm: bool = False

    @nn.compact
    def __call__(self, obs):
        out = MLP(self.hidden_sizes, 2 * self.action_size, self.layer_norm)(obs)
        mean, log_std = jnp.split(out, 2, axis=-1)
        # A smooth squash keeps log_std in range without the zero gradients of a clip.
        log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (jnp.tanh(log_std) + 1.0)
        return mean, log_std


class TwinCritic(nn.Module):
    """Independent Q-networks evaluated together: returns Q with shape [num_critics, ...].

    Separate modules rather than ``nn.vmap``: on the CPU, XLA runs two plain matmuls about 25%
    faster than one batched matmul of the same size (measured at batch 256, width 256).
    """

    hidden_sizes: Sequence[int] = (256, 256)
    layer_norm: bool = False
    num_critics: int = 2

    @nn.compact
    def __call__(self, obs, action):
        x = jnp.concatenate([obs, action], axis=-1)
        qs = [MLP(self.hidden_sizes, 1, self.layer_norm)(x)[..., 0] for _ in range(self.num_critics)]
        return jnp.stack(qs, axis=0)


_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


def squashed_sample(mean, log_std, eps):
    """Reparameterised tanh-Gaussian sample and its log-density, from standard normal ``eps``."""
    pre = mean + jnp.exp(log_std) * eps
    action = jnp.tanh(pre)
    logp = -0.5 * eps**2 - log_std - _HALF_LOG_2PI
    # log(1 - tanh(x)^2) written stably: 2 (log 2 - x - softplus(-2x)).
    logp = logp - 2.0 * (math.log(2.0) - pre - jax.nn.softplus(-2.0 * pre))
    return action, jnp.sum(logp, axis=-1)
