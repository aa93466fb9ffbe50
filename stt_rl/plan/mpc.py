"""Receding-horizon sampling (MPPI; Williams et al. 2017) on the spec's smooth robustness.

    X, U = mppi(objective, system, x0, T, settings)

At every replanning time t_k the planner samples ``samples`` input sequences over the window
[t_k, t_k + H] around its current plan (smooth Gaussian perturbations of the input parameters
z, u = bounded(z)), rolls each out with the env's own step from the state it has reached,
scores the whole signal so far -- the executed past, the window, and an optimistic future --
with ``objective``, and moves its plan to the exponentially weighted mean of the samples
(a few iterations). It then executes the first ``stride`` steps and shifts the plan.

Because the plan is re-made from the reached state, the trajectory is a closed loop: an
unstable system (a balancing pole) stays where the window's objective wants it, and the
result is an exact rollout of the system with every input inside the planner's share of the
input set. Sampling, not gradients, finds the window's plan, so a swing-up whose first pumps do
not improve the objective is still found once the window reaches the time it is needed.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax

__all__ = ["mppi"]


def _smooth_noise(key, shape, corr: float):
    """Gaussian noise [..., H, m] correlated along H (AR(1) with coefficient ``corr``), unit
    marginal variance."""
    e = jax.random.normal(key, shape)
    c = jnp.sqrt(1.0 - corr * corr)

    def body(prev, x):
        y = corr * prev + c * x
        return y, y

    _, y = lax.scan(body, e[..., 0, :], jnp.moveaxis(e, -2, 0)[1:])
    return jnp.concatenate([e[..., :1, :], jnp.moveaxis(y, 0, -2)], -2)


def mppi(objective, system, x0, T: int, *, window: int, stride: int, samples: int = 256,
         iterations: int = 3, noise: float = 0.6, corr: float = 0.9, temperature: float = 0.05,
         Z0=None, key=None):
    """Plan T steps from x0 [n] by receding-horizon MPPI.

    ``objective(X [T+1+window, n], Z [T+window, m], known) -> J`` scores a whole signal of
    which the samples 0..known are planned (the rest is padding the objective must treat as an
    optimistic future). ``window`` and ``stride`` are in steps; ``noise`` is the perturbation's
    standard deviation in z at the first iteration of a re-plan (it halves at each next one),
    ``corr`` its correlation from one step to the next,
    ``temperature`` the MPPI weight's temperature as a share of the samples' objective spread.
    ``Z0`` [T + window, m] warm starts the plan. Returns (X [T+1, n], Z [T, m])."""
    H, R = int(window), int(stride)
    m, n = system.m, system.n
    key = jax.random.PRNGKey(0) if key is None else key
    x0 = jnp.asarray(x0, jnp.float32)
    Zall = jnp.zeros((T + H, m), jnp.float32) if Z0 is None else jnp.asarray(Z0, jnp.float32)
    X = jnp.zeros((T + 1 + H, n), jnp.float32).at[0].set(x0)
    step_z = lambda x, z: system.step(x, system.bounded(z))  # noqa: E731

    def roll(x, Zw):
        def body(x, z):
            nx = step_z(x, z)
            return nx, nx

        _, xs = lax.scan(body, x, Zw)
        return xs  # [H, n]: states after each window step

    def replan(c, r):
        X, Zall, x, key = c
        k = r * R
        Zw = lax.dynamic_slice_in_dim(Zall, k, H)

        def improve(c, sigma):
            Zw, key = c
            key, sub = jax.random.split(key)
            eps = sigma * _smooth_noise(sub, (samples, H, m), corr)
            eps = eps.at[0].set(0.0)  # the current plan competes too
            Zs = Zw + eps
            xs = jax.vmap(lambda z: roll(x, z))(Zs)
            Xs = jax.vmap(lambda w: lax.dynamic_update_slice_in_dim(X, w, k + 1, 0))(xs)
            Zf = jax.vmap(lambda z: lax.dynamic_update_slice_in_dim(Zall, z, k, 0))(Zs)
            J = jax.vmap(lambda a, b: objective(a, b, k + H))(Xs, Zf)
            J = jnp.where(jnp.isfinite(J), J, -jnp.inf)
            spread = jnp.maximum(jnp.max(J) - jnp.median(J), 1e-6)
            w = jax.nn.softmax((J - jnp.max(J)) / (temperature * spread))
            return (jnp.einsum("s,shm->hm", w, Zs), key), jnp.max(J)

        # Each iteration samples closer to the plan (the noise halves): coarse, then precise.
        sigmas = noise * 0.5 ** jnp.arange(iterations, dtype=jnp.float32)
        (Zw, key), best = lax.scan(improve, (Zw, key), sigmas)
        xs = roll(x, Zw)
        X = lax.dynamic_update_slice_in_dim(X, xs[:R], k + 1, 0)
        Zall = lax.dynamic_update_slice_in_dim(Zall, Zw, k, 0)
        return (X, Zall, xs[R - 1], key), best[-1]

    n_plans = -(-T // R)
    (X, Zall, _, _), _ = lax.scan(replan, (X, Zall, x0, key), jnp.arange(n_plans))
    return X[:T + 1], Zall[:T]
