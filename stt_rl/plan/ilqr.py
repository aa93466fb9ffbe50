"""Local refinement of a trajectory on an objective that is not a sum over time.

    X, Z = refine(objective, system, X, Z, taus=..., scales=...)

iLQR-style iterations (Li and Todorov 2004): around the current trajectory, a true rollout of
the system, linearize the dynamics (A_k, B_k by central differences, ``lqr.jacobians``) and the objective
(J(X + dX, Z + dZ) ~ J + g_x . dX + g_z . dZ, one ``jax.grad`` through the whole signal). The
linearized objective is a sum over time, so a Riccati recursion with proximal weights (a trust
region) gives the step as a feed-forward and a feedback; the step is rolled out in closed loop
for several lengths at once (vmap), the best is kept if it improves J, and the trust region
widens or narrows. Every iterate is a trajectory of the system, and the feedback keeps the
rollout of an unstable system well conditioned.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax

from .lqr import FD_STEP, jacobians, riccati_step

__all__ = ["refine"]

_ALPHAS = (1.0, 0.5, 0.25, 0.1, 0.03)
_TRUST = (0.5, 1.0, 2.0, 4.0, 8.0)  # trust-region factor after accepting each step length


def refine(objective, system, X, Z, gains, *, taus, scales, trust: float = 1.0, curvature=None,
           count=None):
    """Maximize ``objective(X [T+1, n], Z [T, m], tau)``, one iteration per temperature in
    ``taus`` (the first ``count`` of them when given: it may be traced, so one compiled program
    serves any number of iterations), from the trajectory (X, Z) (X[0] the start). The first rollout follows it in closed
    loop, u = sat(bounded(Z_k) - gains_k (x - X_k)) with ``gains`` [T, m, n] (a TVLQR along it),
    so an unstable system that drifts from a nominal by rounding does not fall. ``scales`` [n]
    normalizes the states in the trust region; ``curvature`` [n] (optional) is the objective's
    own curvature -d2J/dx2 per step (diagonal; a quadratic tracking term's), added to the trust
    region's, so that a tracking problem takes Gauss-Newton steps; [T+1, n] gives it per step
    (a tracking weight that varies in time). Returns (X, Z, J per iteration)."""
    s = jnp.asarray(scales, jnp.float32)
    W = jnp.diag(1.0 / s ** 2)
    V = jnp.eye(system.m, dtype=jnp.float32)
    alphas = jnp.asarray(_ALPHAS, jnp.float32)
    step_z = lambda x, z: system.step(x, system.bounded(z))  # noqa: E731
    x0 = jnp.asarray(X[0], jnp.float32)
    curv = None if curvature is None else jnp.asarray(curvature, jnp.float32)
    eye = jnp.eye(system.n, dtype=jnp.float32)

    def rollout(Zb, Xb, kff, K, alpha):
        def body(x, xs):
            zb, xb, kk, KK = xs
            z = zb + alpha * kk + KK @ (x - xb)
            return step_z(x, z), (x, z)

        xT, (Xn, Zn) = lax.scan(body, x0, (Zb, Xb[:-1], kff, K))
        return jnp.concatenate([Xn, xT[None]], 0), Zn

    def iterate(c, tau):
        X, Z, tr = c
        J0, (gx, gz) = jax.value_and_grad(objective, argnums=(0, 1))(X, Z, tau)
        A, B = jacobians(step_z, X, Z, FD_STEP * s, jnp.full((system.m,), FD_STEP, jnp.float32))
        Wk = tr * W if curvature is None else tr * W + curv[..., :, None] * eye
        kff, K = riccati_step(A, B, gx, gz, Wk, tr * V)
        Xs, Zs = jax.vmap(lambda a: rollout(Z, X, kff, K, a))(alphas)
        Js = jax.vmap(lambda x, z: objective(x, z, tau))(Xs, Zs)
        Js = jnp.where(jnp.isfinite(Js), Js, -jnp.inf)
        i = jnp.argmax(Js)
        ok = Js[i] > J0
        X, Z = jnp.where(ok, Xs[i], X), jnp.where(ok, Zs[i], Z)
        tr = jnp.clip(jnp.where(ok, tr * jnp.asarray(_TRUST)[i], tr * 16.0), 1e-5, 1e6)
        return (X, Z, tr), jnp.maximum(Js[i], J0)

    def follow(x, xs):
        xb, zb, KK = xs
        z = system.unbounded_jnp(system.saturate(system.bounded(zb) - KK @ (x - xb),
                                                 system.fraction))
        return step_z(x, z), (x, z)

    xT, (X, Z) = lax.scan(follow, x0, (X[:-1], Z, gains))
    X = jnp.concatenate([X, xT[None]], 0)
    taus = jnp.asarray(taus, jnp.float32)
    count = taus.shape[0] if count is None else count

    def body(i, c):
        X, Z, tr, J = c
        (X, Z, tr), j = iterate((X, Z, tr), taus[i])
        return X, Z, tr, J.at[i].set(j)

    J = jnp.full(taus.shape, -jnp.inf, jnp.float32)
    X, Z, _, J = lax.fori_loop(0, count, body, (X, Z, jnp.asarray(trust, jnp.float32), J))
    return X, Z, J
