"""SAC losses as small pure functions (Haarnoja et al. 2018, with automatic temperature).

``actor`` and ``critic`` are the flax modules (``Actor``, ``TwinCritic``); ``eps`` are the
standard-normal draws of the reparameterised policy samples, passed in so that the caller owns
the randomness (and a sharded run can slice the global draw).
"""
from __future__ import annotations

import jax.numpy as jnp
from jax import lax

from .networks import squashed_sample


def soft_target(actor, critic, actor_params, target_params, next_obs, reward, discount, eps,
                alpha, gamma: float):
    """y = r + gamma * discount * (min_i Q'_i(s', a') - alpha log pi(a'|s')), a' ~ pi(.|s').

    ``discount`` is 1 - terminal: a truncated transition (the horizon) still bootstraps.
    """
    mean, log_std = actor.apply(actor_params, next_obs)
    a_next, logp_next = squashed_sample(mean, log_std, eps)
    q_next = jnp.min(critic.apply(target_params, next_obs, a_next), axis=0) - alpha * logp_next
    return lax.stop_gradient(reward + gamma * discount * q_next)


def critic_loss(critic, critic_params, obs, action, target):
    """Soft Bellman error, summed over the twin critics: (loss, mean Q)."""
    q = critic.apply(critic_params, obs, action)
    return 0.5 * jnp.sum(jnp.mean((q - target) ** 2, axis=-1)), jnp.mean(q)


def actor_loss(actor, critic, actor_params, critic_params, obs, eps, alpha, reg: float = 0.0):
    """E[alpha log pi(a|s) - min_i Q_i(s, a)] + reg |Q| E[|tanh(mu(s))|^2], a ~ pi(.|s)
    reparameterised (|Q|: the batch's mean, held fixed; reg = 0 drops the pull): (loss, log pi)."""
    mean, log_std = actor.apply(actor_params, obs)
    action, logp = squashed_sample(mean, log_std, eps)
    q = jnp.min(critic.apply(critic_params, obs, action), axis=0)
    loss = jnp.mean(alpha * logp - q)
    if reg:
        pull = jnp.mean(jnp.sum(jnp.tanh(mean) ** 2, axis=-1))
        loss = loss + reg * lax.stop_gradient(jnp.mean(jnp.abs(q))) * pull
    return loss, logp


def alpha_loss(log_alpha, logp, target_entropy: float):
    """-log_alpha * E[log pi + H_target]: raises alpha while the entropy is below its target."""
    return -log_alpha * (jnp.mean(lax.stop_gradient(logp)) + target_entropy)
