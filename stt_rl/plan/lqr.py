"""Linear-quadratic pieces of the planner: time-varying LQR along a trajectory, its closed loop,
and the Riccati step of an iLQR iteration on an objective linearized along a trajectory."""
from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax

__all__ = ["tvlqr", "closed_loop", "riccati_step", "jacobians", "spd_solve"]


FD_STEP = 1e-2
"""Central-difference step, as a share of each component's scale."""


def spd_solve(Q, R):
    """Q^-1 R for a small symmetric positive definite Q [m, m] (R [m] or [m, k]): a Cholesky
    unrolled over the static m in plain arithmetic. Inside the Riccati recursions' scans, a
    LAPACK call a step (``jnp.linalg.solve``, ``cholesky``) cost more than the step's algebra
    (the cart-pole's 1500-step backward pass: 5.7 -> 4.0 ms on the CPU)."""
    m = Q.shape[-1]
    if m == 1:
        return R / Q[0, 0]
    L = [[None] * m for _ in range(m)]
    for i in range(m):
        for j in range(i + 1):
            acc = Q[i, j] - sum(L[i][k] * L[j][k] for k in range(j))
            L[i][j] = jnp.sqrt(acc) if i == j else acc / L[j][j]
    y = []  # L y = R
    for i in range(m):
        y.append((R[i] - sum(L[i][k] * y[k] for k in range(i))) / L[i][i])
    x = [None] * m  # L' x = y
    for i in reversed(range(m)):
        x[i] = (y[i] - sum(L[k][i] * x[k] for k in range(i + 1, m))) / L[i][i]
    return jnp.stack(x)


def jacobians(step, X, U, hx, hu):
    """A_k = d step / dx [T, n, n] and B_k = d step / du [T, n, m] at (X[k], U[k]) (X [T(+1), n],
    U [T, m]) by central differences with steps hx [n], hu [m]: one batched call of ``step`` on
    2 (n + m) points a sample. Forward-mode AD through the step (an RK4 of sines and cosines)
    compiles in twice the time (the cart-pole's: 1.5 against 0.7 s CPU); the two agree to ~2e-5
    of the Jacobian in float32 with steps of 1% of the scale."""
    n, m = X.shape[-1], U.shape[-1]
    h = jnp.concatenate([jnp.asarray(hx, jnp.float32), jnp.asarray(hu, jnp.float32)])
    E = jnp.diag(h)

    def one(x, u):
        xu = jnp.concatenate([x, u])
        P = jnp.concatenate([xu + E, xu - E], 0)
        Y = jax.vmap(lambda p: step(p[:n], p[n:]))(P)
        J = (Y[:n + m] - Y[n + m:]).T / (2.0 * h)
        return J[:, :n], J[:, n:]

    return jax.vmap(one)(X[:U.shape[0]], U)


def tvlqr(step, X, U, Q, R, hx=None, hu=None):
    """Gains K_k [T, m, n] of the time-varying LQR along (X [T+1, n], U [T, m]) for
    x' = step(x, u): A_k, B_k the Jacobians at (x_k, u_k) (forward-mode AD, or central
    differences with steps ``hx`` [n], ``hu`` [m] when given: ``jacobians``); P_T = Q;
    K = (R + B'PB)^-1 B'PA; P = Q + A'P(A - BK)."""
    if hx is None:
        A, B = jax.vmap(jax.jacfwd(step, (0, 1)))(X[:-1], U)  # one forward pass for both
    else:
        A, B = jacobians(step, X, U, hx, hu)

    def back(P, ab):
        a, b = ab
        H = R + b.T @ P @ b
        K = spd_solve(0.5 * (H + H.T), b.T @ P @ a)
        P = Q + a.T @ P @ (a - b @ K)
        return 0.5 * (P + P.T), K

    _, K = lax.scan(back, Q, (A, B), reverse=True)
    return K


def closed_loop(system, X, U, K, x0, fraction: float = 1.0):
    """Rollout of u_k = sat(U_k - K_k (x_k - X_k)) from x0 [n] with ``system.step``: (states
    [T+1, n], inputs [T, m]), saturated at ``fraction`` of the input set."""

    def body(x, xs):
        xr, ur, k = xs
        u = system.saturate(ur - k @ (x - xr), fraction)
        nx = system.step(x, u)
        return nx, (nx, u)

    x0 = jnp.asarray(x0, jnp.float32)
    _, (xs, us) = lax.scan(body, x0, (X[:-1], U, K))
    return jnp.concatenate([x0[None], xs], 0), us


def riccati_step(A, B, gx, gz, W, V):
    """The best step of max sum_k g_x.dx_k + g_z.dz_k - 1/2 dx_k'W dx_k - 1/2 dz_k'V dz_k subject
    to dx_{k+1} = A_k dx_k + B_k dz_k, dx_0 = 0 (A [T, n, n], B [T, n, m], gx [T+1, n],
    gz [T, m]; W [n, n] or per step [T+1, n, n] and V [m, m] the curvature: proximal weights,
    plus the objective's own where it has one): feed-forward k [T, m] and feedback K [T, m, n],
    the step being dz_k = k_k + K_k dx_k."""
    W = jnp.broadcast_to(W, (gx.shape[0],) + W.shape[-2:])

    def back(c, xs):
        P, p = c
        a, b, qx, qz, W = xs
        Qx, Qu = -qx + a.T @ p, -qz + b.T @ p
        Quu = V + b.T @ P @ b
        Qux = b.T @ P @ a
        Quu = 0.5 * (Quu + Quu.T)
        k, K = -spd_solve(Quu, Qu), -spd_solve(Quu, Qux)
        P = W + a.T @ P @ a + K.T @ Quu @ K + K.T @ Qux + Qux.T @ K
        p = Qx + K.T @ Quu @ k + K.T @ Qu + Qux.T @ k
        return (0.5 * (P + P.T), p), (k, K)

    _, (k, K) = lax.scan(back, (W[-1], -gx[-1]), (A, B, gx[:-1], gz, W[:-1]), reverse=True)
    return k, K
