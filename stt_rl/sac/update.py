"""One SAC gradient update (Haarnoja et al. 2018, with automatic temperature) as a pure function.

On a batch (s, a, r, d, s') of network inputs, with alpha = exp(log_alpha):

    y        = r + gamma d (min_i Q'_i(s', a') - alpha log pi(a'|s')),   a' ~ pi(.|s')
    critics  <- Adam step on  1/2 sum_i E[(Q_i(s, a) - y)^2]
    actor    <- Adam step on  E[alpha log pi(a~|s) - min_i Q_i(s, a~)],  a~ ~ pi(.|s), new critics
    log_alpha <- Adam step on -log_alpha E[log pi(a~|s) + H_target]
    Q'       <- Q' + tau (Q - Q')                                        (Polyak)

d is 1 - terminal (a truncated step bootstraps). The losses are ``stt_rl.sac.losses``; the
reparameterisation noise is passed in, so the caller owns the randomness (a sharded trainer slices
the global draw), and so is ``mean_over_devices``, applied to every gradient and to the metrics
(``lax.pmean`` over the data axis in the trainer, the identity for one device). The trainer and
``benchmarks/cost_model.py`` (its bare-update ceiling) both call ``sac_update``.
"""
from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import optax

from . import losses
from .networks import Actor, TwinCritic

__all__ = ["Learner", "SACParams", "Batch", "sac_update", "METRICS"]

METRICS = ("critic_loss", "actor_loss", "alpha_loss", "alpha", "q_mean", "entropy")


class Learner(NamedTuple):
    """The static parts of an update: the networks, their optimizers and the loss constants."""

    actor: Actor
    critic: TwinCritic
    actor_tx: optax.GradientTransformation
    critic_tx: optax.GradientTransformation
    alpha_tx: optax.GradientTransformation
    gamma: float
    tau: float
    target_entropy: float
    actor_reg: float = 0.0


class SACParams(NamedTuple):
    """What an update changes: parameters, target critics, temperature and optimizer states."""

    actor: Any
    critic: Any
    target_critic: Any
    log_alpha: jax.Array
    actor_opt: Any
    critic_opt: Any
    alpha_opt: Any


class Batch(NamedTuple):
    """One batch of transitions as network inputs: s [B, F], a [B, m], r [B], d [B], s' [B, F]."""

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    discount: jax.Array
    next_obs: jax.Array


def _identity(x):
    return x


def sac_update(learner: Learner, p: SACParams, batch: Batch, eps_pi, eps_next,
               mean_over_devices: Callable = _identity, train_actor=True) -> tuple[SACParams, dict]:
    """One update of `p` on `batch` (module doc). `learner`: networks, optimizers, gamma, tau,
    target entropy; `eps_pi`, `eps_next` [B, m]: standard-normal draws for the actor's sample at s
    and the target's at s'; `mean_over_devices`: reduces gradients and metrics over devices;
    `train_actor` (a bool, or a traced one): False keeps the actor and the temperature as they
    are, the critic alone learns (a critic burn-in). Returns the new SACParams and the metrics
    (``METRICS``, scalars)."""
    actor, critic = learner.actor, learner.critic
    alpha = jnp.exp(p.log_alpha)

    y = losses.soft_target(actor, critic, p.actor, p.target_critic, batch.next_obs, batch.reward,
                           batch.discount, eps_next, alpha, learner.gamma)

    (c_loss, q_mean), c_grad = jax.value_and_grad(
        lambda cp: losses.critic_loss(critic, cp, batch.obs, batch.action, y), has_aux=True)(p.critic)
    c_grad = mean_over_devices(c_grad)
    c_upd, c_opt = learner.critic_tx.update(c_grad, p.critic_opt, p.critic)
    cp = optax.apply_updates(p.critic, c_upd)

    (a_loss, logp), a_grad = jax.value_and_grad(
        lambda ap: losses.actor_loss(actor, critic, ap, cp, batch.obs, eps_pi, alpha, learner.actor_reg), has_aux=True)(p.actor)
    a_grad = mean_over_devices(a_grad)
    a_upd, a_opt = learner.actor_tx.update(a_grad, p.actor_opt, p.actor)
    ap = optax.apply_updates(p.actor, a_upd)

    al_loss, al_grad = jax.value_and_grad(losses.alpha_loss)(p.log_alpha, logp, learner.target_entropy)
    al_grad = mean_over_devices(al_grad)
    al_upd, al_opt = learner.alpha_tx.update(al_grad, p.alpha_opt, p.log_alpha)
    log_alpha = optax.apply_updates(p.log_alpha, al_upd)

    if train_actor is not True:
        keep = lambda new, old: jax.tree.map(lambda a, b: jnp.where(train_actor, a, b), new, old)  # noqa: E731
        ap, a_opt = keep(ap, p.actor), keep(a_opt, p.actor_opt)
        log_alpha, al_opt = keep(log_alpha, p.log_alpha), keep(al_opt, p.alpha_opt)

    tp = jax.tree.map(lambda t, c: t + learner.tau * (c - t), p.target_critic, cp)
    metrics = dict(critic_loss=c_loss, actor_loss=a_loss, alpha_loss=al_loss, alpha=alpha,
                   q_mean=q_mean, entropy=-jnp.mean(logp))
    return SACParams(ap, cp, tp, log_alpha, a_opt, c_opt, al_opt), mean_over_devices(metrics)
