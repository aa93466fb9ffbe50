"""A full-horizon cart-pole tube for phi2 (experiments/tubes/phi2_reference.json/.png), built around a reference.

    python experiments/tubes/phi2_reference.py        # rewrites phi2_reference.json and .png (~20 s)

Why: phi2_swingup.json follows a feasible trajectory only on [0, 2.5] s. After that the MILP is free,
and it draws x bands that are linear ramps with sharp corners (0 -> 4.5 m over [2.5, 10] s, then
4.5 -> -3.5 m over [12, 17.5] s) inside a theta band of about +-0.13 rad. Reversing the cart at
t = 12 inside that x band needs ~3 m/s^2, i.e. a pole tilt of ~0.3 rad (x'' ~ g theta when
balancing), which the theta band forbids: no trajectory of the cart-pole stays in that tube, and
RL policies swing up and balance but do not follow the x moves. Here the whole tube follows a
trajectory that the cart-pole can fly:

1. A reference from the hanging rest state (phi2_swingup's Florian dynamics and RK4 step, dt 0.02;
   F clipped to +-20 N): phi2_swingup's bang-bang swing-up and LQR catch until T_SWITCH = 2.5 s
   (the same trajectory as phi2_swingup.reference(), checked), then an LQR (Q = diag(10, 5, 10, 1),
   R = 0.1) with feedforward tracking two moves of the flat output y = x + (4/3) l theta.
   Linearized at the top, y'' = g theta, so a smooth y(t) gives the whole state and the force:
   theta = y''/g, x = y - (4 l / 3 g) y'', F = (m_c + m_p) x'' + m_p l theta''. y is minimum-jerk
   (quintic): 0 -> 4.5 m over [3, 9.5] s, hold (phi2 wants [4, 5] on [10, 12]), 4.5 -> -3.5 m over
   [12, 18] s, hold (phi2 wants [-4, -3] on [18, 20]). A quintic's peak acceleration is 5.77 D / T^2,
   so the 8 m move in 6 s tilts the pole by at most 1.28 / 9.8 = 0.131 rad (7.5 deg). phi2's theta
   atom, 15 deg - |theta|, caps any trajectory's robustness at pi/12 = 0.262, so this tilt, not x,
   sets the reference's robustness: 0.131 (x stays within 0.01 m of 4.5 on [10, 12] and of -3.5 on
   [18, 20]). Ending the second move at 17.5 s instead gives 8.9 deg and 0.106. Peak |F|: 20 N in
   the bang-bang (and 2 steps of the catch), 2.6 N after 2.5 s.
2. Trackability: a time-varying LQR along the reference (discrete Riccati recursion on the
   linearized RK4 step, Q = diag(10, 5, 10, 1), R = 0.1, terminal cost the top's DARE),
   F = clip(F_ref - K_k (s - s_ref_k), -20, 20), from the 16 corners of the initial set and
   N_RANDOM random starts in it: every one satisfies phi2 with the reference's robustness (0.131),
   deviates from it by <= 0.33 m in x and <= 0.10 rad in theta, and stays inside the tube. (The
   open-loop swing-up alone does not do it: from theta_0 < pi the bang-bang pumps in the wrong
   phase and the pole never comes up.)
3. A strengthened spec: phi2 plus, on each window of the reference, G[a,b](theta in the reference's
   range +- w_theta) and G[a,b](x in its range +- w_x): 0.25 s windows with w_theta = 0.3 rad,
   w_x = 0.5 m in the swing-up [0, 2.5] s (as phi2_swingup.py), then windows of at most 0.5 s, cut
   shorter where the reference moves more than MAX_X_RANGE in x or MAX_TH_RANGE in theta within one
   (82 windows in all), with w_theta = 0.2 rad and w_x = 0.45 m. It implies phi2.
4. The MILP synthesizer (stt_rl.tubes.synthesize, rect over (x, theta), B-spline degree 3 x 100
   segments, dt 0.02; no binaries, so an LP) on that spec, then stt_rl.tubes.verify against phi2
   itself: the certified margin (0.064) is for phi2. The best margin is set by the pole's tilt in the
   second move (the theta band must fit in 15 deg - margin there); the second phase keeps
   KEEP_MARGIN of it and, with a strong width pull, widens the bands: theta half-width 0.10..0.16 rad
   after 2.5 s (0.10 at the tilt peaks), x half-width 0.37..0.43 m. A strong smoothness weight (5)
   keeps the centre's x'' under ~2.2 m/s^2 after 3 s (13.7 in phi2_swingup.json; the reference's
   own peak is 1.9) at no cost in margin or width. The script checks that the
   reference (>= 0.067 from every face) and the closed-loop runs of step 2 lie inside the tube at
   every sample, and stores the reference (x, theta, F per step) in the tube's meta.
"""
from __future__ import annotations

import inspect
import itertools
import math
import os
import re
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
for _p in (HERE, ROOT):
    if _p not in sys.path:
        sys.path.insert(0, _p)

import phi2_swingup as swingup  # noqa: E402
from phi2_swingup import DT, G, L, MC, MP, SPEC, _der, _lqr, _step  # noqa: E402

F_MAX = 20.0
N_STEPS = 1000                                    # 20 s at DT
SWING = inspect.signature(swingup.reference).parameters["phases"].default   # bang-bang phases
T_SWITCH = 2.5                                    # catch LQR -> tracking LQR
MOVES = ((3.0, 9.5, 0.0, 4.5), (12.0, 18.0, 4.5, -3.5))   # (t0, t1, y0, y1) quintics of the flat output
Q_TRACK, R_TRACK = (10.0, 5.0, 10.0, 1.0), 0.1
INITIAL = ((-0.1, 0.1), (-0.05, 0.05), (math.pi - 0.1, math.pi + 0.1), (-0.05, 0.05))  # phi2.toml
N_RANDOM = 16
T_UP, SPAN_UP, W_TH_UP, W_X_UP = 2.5, 0.25, 0.3, 0.5      # swing-up windows
SPAN, W_TH, W_X = 0.5, 0.2, 0.45                          # windows after T_UP
MAX_X_RANGE, MAX_TH_RANGE = 0.25, 0.05
KEEP_MARGIN = 0.6                                 # the LP keeps this share of the best margin, widening the tube
C_FLAT = 4 * L / (3 * G)                          # x = y - C_FLAT y''


# --------------------------------------------------------------------------- reference

def _quintic(tau):
    """Minimum-jerk s(tau) on [0, 1] and its first four derivatives (w.r.t. tau)."""
    tau = min(max(tau, 0.0), 1.0)
    return np.array([10 * tau**3 - 15 * tau**4 + 6 * tau**5, 30 * tau**2 - 60 * tau**3 + 30 * tau**4,
                     60 * tau - 180 * tau**2 + 120 * tau**3, 60 - 360 * tau + 360 * tau**2, -360 + 720 * tau])


def flat_output(t, moves=MOVES):
    """y and its first four time derivatives at t: the sum of the quintic moves (held after each)."""
    y = np.zeros(5)
    for t0, t1, a, b in moves:
        if t < t0:
            continue
        T = t1 - t0
        s = _quintic((t - t0) / T) * T ** -np.arange(5.0)
        if t >= t1:
            s[1:] = 0.0
        y += (b - a) * s
    return y


def target(t, moves=MOVES):
    """(state (x, x_dot, theta, theta_dot), feedforward force) the tracking LQR aims for at t:
    the linearized cart-pole's trajectory with flat output y(t)."""
    y = flat_output(t, moves)
    th, thd, thdd = y[2] / G, y[3] / G, y[4] / G
    x, xd, xdd = y[0] - C_FLAT * y[2], y[1] - C_FLAT * y[3], y[2] - C_FLAT * y[4]
    return np.array([x, xd, th, thd]), (MC + MP) * xdd + MP * L * thdd


def _linearization_at_top():
    e, s0 = 1e-5, np.zeros(4)
    A = np.stack([(_der(s0 + e * np.eye(4)[i], 0) - _der(s0 - e * np.eye(4)[i], 0)) / (2 * e) for i in range(4)], 1)
    B = ((_der(s0, e) - _der(s0, -e)) / (2 * e))[:, None]
    return A, B


def tracking_gain(Q=Q_TRACK, R=R_TRACK):
    """Continuous-time LQR gain at the top for the tracking phase."""
    import scipy.linalg as sl

    A, B = _linearization_at_top()
    P = sl.solve_continuous_are(A, B, np.diag(Q), np.array([[R]]))
    return (B.T @ P)[0] / R


def bang_bang_swing():
    """phi2_swingup's swing-up law, (k, s) -> F: its bang-bang forces for sum(SWING) steps, then its
    LQR catch (regulating to 0 once |theta| < 0.6 rad, coasting before)."""
    K0 = _lqr()
    bounds = np.cumsum([n_ for n_, _ in SWING])

    def law(k, s):
        i = int(np.searchsorted(bounds, k, side="right"))
        if i < len(SWING):
            return SWING[i][1]
        return float(np.clip(-K0 @ s, -F_MAX, F_MAX)) if abs(s[2]) < 0.6 else 0.0

    return law


def reference(moves=MOVES, t_switch=T_SWITCH, n=N_STEPS, swing=None):
    """The full-horizon reference from the hanging rest state: (t [n+1], states [n+1, 4], forces [n]).

    Until t_switch the swing-up law `swing()` (default `bang_bang_swing`: identical to
    phi2_swingup.reference() up to t_switch); then F = F_ff - K (s - s_target(t)) with the tracking
    gain (no move starts before t_switch). F is clipped to +-F_MAX throughout."""
    Kt = tracking_gain()
    law = (swing or bang_bang_swing)()
    s = np.array([0.0, 0.0, math.pi, 0.0])
    S, F = [s], []
    for k in range(n):
        t = k * DT
        if t < t_switch - 1e-9:
            f = float(np.clip(law(k, s), -F_MAX, F_MAX))
        else:
            r, ff = target(t, moves)
            f = float(np.clip(ff - Kt @ (s - r), -F_MAX, F_MAX))
        s = _step(s, f)
        S.append(s)
        F.append(f)
    return np.arange(n + 1) * DT, np.array(S), np.array(F)


# --------------------------------------------------------------------------- trackability

def _step_jacobians(s, f, e=1e-6):
    A = np.stack([(_step(s + e * np.eye(4)[i], f) - _step(s - e * np.eye(4)[i], f)) / (2 * e) for i in range(4)], 1)
    B = (_step(s, f + e) - _step(s, f - e)) / (2 * e)
    return A, B[:, None]


def tvlqr_gains(S, F, Q=Q_TRACK, R=R_TRACK):
    """Discrete time-varying LQR gains K_k [n, 4] along (S, F), terminal cost: the DARE at the top."""
    import scipy.linalg as sl

    Q, R = np.diag(Q), np.array([[R]])
    A, B = _step_jacobians(np.zeros(4), 0.0)
    P = sl.solve_discrete_are(A, B, Q, R)
    K = np.zeros((len(F), 4))
    for k in range(len(F) - 1, -1, -1):
        A, B = _step_jacobians(S[k], F[k])
        Kk = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P = Q + A.T @ P @ (A - B @ Kk)
        P = (P + P.T) / 2
        K[k] = Kk[0]
    return K


def closed_loop(s0, S, F, K):
    """States [n+1, 4] and forces [n] of F = clip(F_ref - K_k (s - s_ref_k)) from s0."""
    s, xs, fs = np.asarray(s0, np.float64), [np.asarray(s0, np.float64)], []
    for k in range(len(F)):
        f = float(np.clip(F[k] - K[k] @ (s - S[k]), -F_MAX, F_MAX))
        s = _step(s, f)
        xs.append(s)
        fs.append(f)
    return np.array(xs), np.array(fs)


def starts(n_random=N_RANDOM, seed=0):
    """The 16 corners of the initial set, then n_random uniform points in it."""
    out = [np.array(c) for c in itertools.product(*INITIAL)]
    rng = np.random.default_rng(seed)
    lo, hi = np.array(INITIAL).T
    return np.array(out + list(rng.uniform(lo, hi, size=(n_random, 4))))


def phi2_robustness(states):
    """phi2's robustness (the monitor, stt_rl.stl.robustness) of states [..., n+1, 4]."""
    from stt_rl.stl import load_spec, robustness

    spec = load_spec(SPEC)
    return np.asarray(robustness(spec, np.asarray(states, np.float32), DT))


# --------------------------------------------------------------------------- strengthened spec

def _windows(t, x, th, t_up=T_UP):
    """(a, b) windows in seconds: [k SPAN_UP, (k+1) SPAN_UP] on [0, t_up] (as phi2_swingup.py); after,
    runs of samples of at most SPAN s within which the reference moves <= MAX_X_RANGE in x and
    <= MAX_TH_RANGE in theta."""
    out = [(k * SPAN_UP, (k + 1) * SPAN_UP) for k in range(int(round(t_up / SPAN_UP)))]
    a, n, step = int(round(t_up / DT)), len(t) - 1, int(round(SPAN / DT))
    while a < n:
        b = a + 1
        while (b < min(a + step, n) and np.ptp(x[a:b + 2]) <= MAX_X_RANGE
               and np.ptp(th[a:b + 2]) <= MAX_TH_RANGE):
            b += 1
        out.append((round(a * DT, 6), round(b * DT, 6)))
        a = b
    return out


def strengthened_formula(t, x, th, t_up=T_UP):
    """phi2 & the band windows (theta and x in the reference's range over [a, b] +- the widths)."""
    parts = ["G[0,20](-6 <= x <= 6) & G[5,20](abs(theta) <= 15 deg) & G[10,12](4 <= x <= 5) "
             "& G[18,20](-4 <= x <= -3)"]
    for a, b in _windows(t, x, th, t_up):
        w_th, w_x = (W_TH_UP, W_X_UP) if a < t_up - 1e-9 else (W_TH, W_X)
        m = (t >= a - 1e-9) & (t <= b + 1e-9)
        parts.append(f"G[{a:g},{b:g}]({th[m].min() - w_th:.3f} <= theta <= {th[m].max() + w_th:.3f})")
        parts.append(f"G[{a:g},{b:g}]({x[m].min() - w_x:.3f} <= x <= {x[m].max() + w_x:.3f})")
    return " & ".join(parts)


def inside(tube, t, x, th):
    """Per-sample distance to the tube's nearest face (x and theta in their own units; > 0: inside)."""
    lo, hi = tube.at_np(t)
    z = np.stack([x, th], -1)
    return np.minimum(z - lo, hi - z).min(-1)


# --------------------------------------------------------------------------- build

def build(out_json=os.path.join(HERE, "phi2_reference.json"), out_png=os.path.join(HERE, "phi2_reference.png"),
          *, swing=None, moves=MOVES, t_switch=T_SWITCH, t_up=T_UP, theta_bounds=(-1.0, 4.0),
          script="experiments/tubes/phi2_reference.py"):
    """Reference, trackability check, strengthened spec, LP, certificate; `swing`, `moves`,
    `t_switch` and `t_up` as in reference() and _windows(), `theta_bounds` the LP's box for theta
    (the defaults: this script's tube)."""
    from stt_rl import tubes
    from stt_rl.tubes.plot import plot_tube

    t0 = time.perf_counter()
    t, S, F = reference(moves, t_switch, swing=swing)
    if swing is None:
        sw = swingup.reference(horizon=t_switch)
        assert np.allclose(S[:len(sw), [0, 2]], sw[:, 1:]), "the swing-up differs from phi2_swingup.reference()"
    k5 = int(round(5.0 / DT))
    rho_ref = float(phi2_robustness(S))
    bang = f", {int(round(sum(n for n, _ in SWING)))} of them the bang-bang" if swing is None else ""
    print(f"reference: phi2 robustness {rho_ref:.4f}; peak |F| {np.abs(F).max():.2f} N (clipped on "
          f"{int((np.abs(F) >= F_MAX).sum())} steps{bang}), after {t_switch:g} s {np.abs(F[int(round(t_switch / DT)):]).max():.2f} N; "
          f"max |theta| after 5 s {np.abs(S[k5:, 2]).max():.4f} rad "
          f"({math.degrees(np.abs(S[k5:, 2]).max()):.2f} deg); x on [10,12] in "
          f"[{S[500:601, 0].min():.3f}, {S[500:601, 0].max():.3f}], on [18,20] in "
          f"[{S[900:, 0].min():.3f}, {S[900:, 0].max():.3f}]")

    K = tvlqr_gains(S, F)
    X0 = starts()
    runs = [closed_loop(s0, S, F, K) for s0 in X0]
    CL = np.stack([r[0] for r in runs])
    rho_cl = phi2_robustness(CL)
    i = int(np.argmin(rho_cl))
    print(f"time-varying LQR from {len(X0)} starts (16 corners + {N_RANDOM} random): worst phi2 robustness "
          f"{rho_cl.min():.4f} (start {np.round(X0[i], 3).tolist()}), corners {rho_cl[:16].min():.4f}; "
          f"max |x - x_ref| {np.abs(CL[..., 0] - S[:, 0]).max():.3f} m, max |theta - theta_ref| "
          f"{np.abs(CL[..., 2] - S[:, 2]).max():.3f} rad; peak |F| {max(np.abs(r[1]).max() for r in runs):.2f} N")
    t_ref = time.perf_counter() - t0

    src = open(SPEC).read()
    formula = strengthened_formula(t, S[:, 0], S[:, 2], t_up)
    src = re.sub(r'formula = ".*"', 'formula = "%s"' % formula, src)
    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as f:
        f.write(src)
    try:
        tube = tubes.synthesize(f.name, shape="rect", variables=("x", "theta"), dt=DT, segments=100,
                                eta={"x": 0.4, "theta": 0.12}, smoothness=5.0, width_weight=1.0,
                                target_width={"x": 1.2, "theta": 0.5}, keep_margin=KEEP_MARGIN,
                                bounds={"x": (-6.0, 6.0), "theta": tuple(theta_bounds)})
    finally:
        os.unlink(f.name)
    margin = tubes.verify(tube, SPEC)
    assert margin > 0, margin
    d_ref = inside(tube, t, S[:, 0], S[:, 2])
    d_cl = np.array([inside(tube, t, c[:, 0], c[:, 2]) for c in CL])
    lo, hi = tube.at_np(t)
    k_up = int(round(t_up / DT))
    half = (hi[k_up:, 1] - lo[k_up:, 1]) / 2
    print(f"tube: {(formula.count('G[') - 4) // 2} band windows; certified margin for phi2 {margin:.4f}; theta half-width "
          f"after {t_up:g} s {half.min():.3f}..{half.max():.3f} rad (mean {half.mean():.3f}), x half-width "
          f"{((hi[k_up:, 0] - lo[k_up:, 0]) / 2).min():.3f}..{((hi[k_up:, 0] - lo[k_up:, 0]) / 2).max():.3f} m; "
          f"reference inside at every sample: {bool((d_ref > 0).all())} (min distance to a face {d_ref.min():.4f}); "
          f"closed-loop runs inside: {int((d_cl > 0).all(1).sum())}/{len(CL)}, samples outside "
          f"{int((d_cl <= 0).sum())}/{d_cl.size}")
    assert (d_ref > 0).all(), d_ref.min()
    meta = dict(tube.meta)
    meta["reference"] = {
        "script": script, "moves": [list(m) for m in moves],
        "t_switch": t_switch, "q_track": list(Q_TRACK), "r_track": R_TRACK,
        "phi2_robustness": rho_ref, "peak_force": float(np.abs(F).max()),
        "max_abs_theta_after_5s": float(np.abs(S[k5:, 2]).max()),
        "closed_loop_worst_robustness": float(rho_cl.min()),
        "x": S[:, 0].round(5).tolist(), "theta": S[:, 2].round(5).tolist(), "force": F.round(4).tolist(),
    }
    tube = tube.with_margin(margin, meta)
    tube.save(out_json)
    if out_png:
        plot_tube(tube, SPEC, out_png)
    print(f"{out_json}: {tube!r}; reference + trackability {t_ref:.1f} s, total {time.perf_counter() - t0:.1f} s")
    return tube


if __name__ == "__main__":
    build()
