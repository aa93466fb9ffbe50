"""The swing-up tube for phi2 (experiments/tubes/phi2_swingup.json/.png), used by experiments/cartpole*.toml.

    python experiments/tubes/phi2_swingup.py          # rewrites phi2_swingup.json and .png (~5 s)

Why: the tube reward k * min(x - lo, hi - x) is concave in the state at every t, so it never pays
for energy pumping (a swing around theta = pi averages to the same reward or less). The committed
phi2.json (wide theta band on [0, 5] s, centred near 1.7 rad) leaves SAC hanging at theta = pi.
Here the band follows a feasible one-shot swing-up instead, so that tracking the tube *is* the
swing-up and every step of it is locally rewarded:

1. A reference: Florian dynamics (envs.cartpole.derivative, RK4, dt 0.02), F = +20 N for 4 steps (0.08 s),
   -20 N for 18 steps (0.36 s), +20 N for 15 steps (0.30 s), coast, and an LQR catch once |theta| < 0.6 rad. theta goes
   pi -> 0 in ~1.3 s (max 3.32 rad), the cart to x = -1.35 m and back.
2. A strengthened spec: phi2 with G[5,20] |theta| <= 15 deg tightened to G[2.5,20], plus, on each
   0.25 s window of [0, 2.5] s, G[a,b](theta in the reference's range +- 0.35 rad) and
   G[a,b](x in its range +- 0.5 m). It implies phi2.
3. The MILP synthesizer (stt_rl.tubes.synthesize, B-spline degree 3 x 80 segments) on that spec,
   then stt_rl.tubes.verify against phi2 itself: the certified margin (0.112) is for phi2.
"""
from __future__ import annotations

import math
import os
import re
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
SPEC = os.path.join(ROOT, "experiments", "specs", "phi2.toml")
G, MC, MP, L, DT = 9.8, 1.0, 0.1, 0.5, 0.02


def _der(s, f):
    _, xd, th, thd = s
    m = MC + MP
    sn, cs = math.sin(th), math.cos(th)
    thdd = (G * sn - cs * (f + MP * L * thd * thd * sn) / m) / (L * (4 / 3 - MP * cs * cs / m))
    xdd = (f + MP * L * (thd * thd * sn - thdd * cs)) / m
    return np.array([xd, xdd, thd, thdd])


def _step(s, f):
    k1 = _der(s, f); k2 = _der(s + DT / 2 * k1, f); k3 = _der(s + DT / 2 * k2, f); k4 = _der(s + DT * k3, f)
    return s + DT / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def _lqr():
    import scipy.linalg as sl

    e, s0 = 1e-5, np.zeros(4)
    A = np.stack([(_der(s0 + e * np.eye(4)[i], 0) - _der(s0 - e * np.eye(4)[i], 0)) / (2 * e) for i in range(4)], 1)
    B = ((_der(s0, e) - _der(s0, -e)) / (2 * e))[:, None]
    Q, R = np.diag([1.0, 1.0, 10.0, 1.0]), np.array([[0.1]])
    P = sl.solve_continuous_are(A, B, Q, R)
    return np.linalg.solve(R, B.T @ P)[0]


def reference(horizon=3.0, phases=((4, 20.0), (18, -20.0), (15, 20.0))):
    """(t, x, theta) of the bang-bang swing-up + LQR catch from the hanging rest state.

    phases: (steps of DT, force); the swing is sensitive to one step more or less."""
    K = _lqr()
    s, out = np.array([0.0, 0.0, math.pi, 0.0]), [(0.0, 0.0, math.pi)]
    for k in range(int(round(horizon / DT))):
        acc, f = 0, None
        for n, force in phases:
            if k < acc + n:
                f = force
                break
            acc += n
        if f is None:
            f = float(np.clip(-K @ s, -20, 20)) if abs(s[2]) < 0.6 else 0.0
        s = _step(s, f)
        out.append(((k + 1) * DT, s[0], s[2]))
    return np.array(out)


def strengthened_formula(ref, w_theta=0.35, w_x=0.5, span=0.25, t_up=2.5):
    t, x, th = ref.T
    parts = [f"G[0,20](-6 <= x <= 6) & G[{t_up:g},20](abs(theta) <= 15 deg) & G[10,12](4 <= x <= 5) "
             f"& G[18,20](-4 <= x <= -3)"]
    for k in range(int(round(t_up / span))):
        a, b = k * span, (k + 1) * span
        m = (t >= a - 1e-9) & (t <= b + 1e-9)
        parts.append(f"G[{a:g},{b:g}]({th[m].min() - w_theta:.3f} <= theta <= {th[m].max() + w_theta:.3f})")
        parts.append(f"G[{a:g},{b:g}]({x[m].min() - w_x:.3f} <= x <= {x[m].max() + w_x:.3f})")
    return " & ".join(parts)


def build(out_json=os.path.join(HERE, "phi2_swingup.json"), out_png=os.path.join(HERE, "phi2_swingup.png")):
    from stt_rl import tubes
    from stt_rl.tubes.plot import plot_tube

    src = open(SPEC).read()
    src = re.sub(r'formula = ".*"', 'formula = "%s"' % strengthened_formula(reference()), src)
    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as f:
        f.write(src)
    try:
        tube = tubes.synthesize(f.name, shape="rect", variables=("x", "theta"), dt=DT, segments=80,
                                eta={"x": 0.4, "theta": 0.3}, smoothness=0.05, width_weight=0.2,
                                target_width={"x": 2.0, "theta": 1.0}, keep_margin=0.5,
                                bounds={"x": (-6.0, 6.0), "theta": (-1.0, 4.0)})
    finally:
        os.unlink(f.name)
    margin = tubes.verify(tube, SPEC)
    assert margin > 0, margin
    tube.save(out_json)
    if out_png:
        plot_tube(tube, SPEC, out_png)
    print(f"{out_json}: {tube!r}, certified margin for phi2 {margin:.4f}")
    return tube


if __name__ == "__main__":
    build()
