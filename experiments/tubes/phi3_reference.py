"""An input-feasible tube for phi3 (experiments/tubes/phi3_reference.json/.png), built around a reference.

    python experiments/tubes/phi3_reference.py        # rewrites phi3_reference.json and .png (~1 min on 2 cores)

Why: phi3_input_feasible.json (the MILP on phi3 & G[0,13.9](w3 <= 1.6)) is certified for phi3 but
its centre is no trajectory of the spacecraft under ||u|| <= 700 N m. With J = diag(200, 200, 100)
the body obeys J1 w1' = 100 w2 w3 + u1, J2 w2' = -100 w3 w1 + u2, J3 w3' = u3; near G
(w ~ 2.9 rad/s) the gyroscopic term alone is 100 * 2.9^2 * sqrt(2) = 1189 N m, and that tube's
centre needs up to 1326 N m (> 700 from 13.7 s on), so policies leave it there. G cannot be held,
only *crossed*: even under the full opposing torque w1 rises and w2 falls at ~2 rad/s^2 there, so
a 0.6-wide box is crossed in ~0.3 s, and in G on a 0.1 s window the best margin is ~0.2. Here the
tube follows a trajectory the spacecraft can fly:

1. A reference: open-loop torques u_0..u_149, ||u_k|| < U_REF = 600 N m (headroom for feedback),
   from the centre of S, (0.3, 0.3, 0.7), by trajectory optimization: single shooting through the
   env's RK4 step (envs.spacecraft.derivative, dt 0.1), optax Adam on a soft-min/max surrogate of
   a spec *stronger* than phi3 -- in T1 or T2 on every sample of [7, 8] (phi3: one sample), in G
   on two consecutive samples (0.1 s) within [14, 15] (phi3: one), outside O always -- minus
   small penalties on ||u||^2 and its rate. u = U_REF z / sqrt(1 + ||z||^2) keeps the bound.
   10 restarts from waypoint routes (S -> T1 or T2 -> G, each initialised by a saturated tracking
   controller), two stages (one sample in G, then two) with the temperature annealed; the best
   restart by the surrogate's hard value, checked by the monitor (stt_rl.stl.robustness).
   Result: phi3 robustness 0.196 (G on [14.0, 14.1] s at 0.196; T1 on all of [7, 8]), peak
   ||u|| 587 N m. (U_REF = 650 gives 0.208 but a centre that needs 645 N m instead of 596.)
2. Trackability: from the 8 corners of S and 24 random points of S, u = u_ref - 2 J (w - w_ref)
   clipped to the 700 N m ball: every run satisfies phi3 with robustness 0.196 (errors 0.13,
   0.05, 0.02 rad/s at 0.5, 1, 1.5 s). The report gives the consequent's robustness too: at a
   corner in(S) has robustness 0, so phi3 itself is max(0, consequent) there.
3. A strengthened spec: phi3 plus, on each window of the reference (0.5 s, halved down to 0.1 s
   while the reference moves more than MAX_RANGE = 0.1 in it), G[a,b](w_i in the reference's
   range there +- w(a)), w = 0.5 at t = 0 (the band holds S), 0.4, 0.3, then 0.2 from 1.5 s. It
   implies phi3.
4. The MILP synthesizer (stt_rl.tubes.synthesize, rect over (w1, w2, w3), B-spline degree 3 x 75)
   on that spec (settings: SYNTH), then a funnel about the reference on the first ~2 s
   (widen_start: the MILP narrows the tube faster than states from S converge), then
   stt_rl.tubes.verify against phi3 itself: certified margin 0.131 for phi3 (the file's margin,
   0.111, is the one for the strengthened spec, a lower bound for phi3 as well). The tube holds
   the reference and all 32 closed-loop runs at every sample (the reference touches it, 5e-5
   outside, at t = 15 s); width 0.14..0.24 after 1 s.
5. The torque the tube's centre c(t) needs, u = J c' - (J c) x c (envs.spacecraft: J w' = (J w) x w
   + u), max over a 0.01 s grid: 596 N m for this tube, 1326 N m for phi3_input_feasible.json;
   and the discrete-time version (the u_k whose RK4 step takes c(k dt) to c((k+1) dt)): 588 vs
   1279 N m.
"""
from __future__ import annotations

import itertools
import os
import re
import sys
import tempfile
import time
from functools import partial

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)
SPEC = os.path.join(ROOT, "experiments", "specs", "phi3.toml")
OLD_TUBE = os.path.join(HERE, "phi3_input_feasible.json")

J = (200.0, 200.0, 100.0)
DT, N = 0.1, 150                   # 15 s horizon
U_MAX, U_REF = 700.0, 600.0        # the limit; the reference's bound (headroom for feedback)
W0 = (0.3, 0.3, 0.7)               # centre of S
S = ((0.0, 0.6), (0.0, 0.6), (0.4, 1.0))
T1 = ((0.8, 1.4), (1.4, 2.0), (1.4, 2.0))
T2 = ((2.0, 2.6), (1.4, 2.0), (1.4, 2.0))
G = ((2.6, 3.2),) * 3
O = ((1.4, 2.0), (1.4, 2.4), (0.0, 3.0))


# --------------------------------------------------------------------------- dynamics

def gyro(w):
    """(J w) x w: the gyroscopic torque term, numpy [..., 3]."""
    w = np.asarray(w, np.float64)
    return np.cross(np.asarray(J) * w, w)


def _step_fn():
    from envs.base import rk4
    from envs.spacecraft import derivative

    return lambda w, u: rk4(lambda s, a: derivative(s, a, J=J), w, u, DT, 1)


def rollout(u, w0=W0):
    """States [N+1, 3] under torques u [N, 3] (the env's RK4 step), float32 jax."""
    import jax
    import jax.numpy as jnp

    step = _step_fn()

    def f(w, uk):
        w = step(w, uk)
        return w, w

    w0 = jnp.asarray(w0, jnp.float32)
    _, ws = jax.lax.scan(f, w0, jnp.asarray(u, jnp.float32))
    return jnp.concatenate([w0[None], ws])


# --------------------------------------------------------------------------- reference

def _torque(z):
    import jax.numpy as jnp

    return U_REF * z / jnp.sqrt(1.0 + jnp.sum(z * z, -1, keepdims=True))


def _untorque(u):
    v = np.asarray(u, np.float64) / U_REF
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    v = v * np.minimum(1.0, 0.97 / np.maximum(n, 1e-9))
    return v / np.sqrt(1.0 - np.sum(v * v, -1, keepdims=True))


def _surrogate(z, tau, n_g):
    """Soft (temperature tau) robustness of the three parts, each of a spec stronger than phi3:
    (in T1 | in T2) on every sample of [7, 8]; in G on n_g + 1 consecutive samples within
    [14, 15]; outside O on every sample. Returns ([3], u)."""
    import jax
    import jax.numpy as jnp

    smin = lambda v: -tau * jax.nn.logsumexp(-v / tau, axis=-1)  # noqa: E731
    smax = lambda v: tau * jax.nn.logsumexp(v / tau, axis=-1)  # noqa: E731

    def inside(x, box):
        b = jnp.asarray(box)
        return jnp.concatenate([x - b[:, 0], b[:, 1] - x], -1)

    u = _torque(z)
    x = rollout(u)
    in_t = smax(jnp.stack([smin(inside(x, T1)), smin(inside(x, T2))], -1))
    a = smin(in_t[70:81])
    d_g = smin(inside(x, G))[140:151]
    if n_g:
        d_g = smin(jnp.stack([d_g[i:i + n_g + 1] for i in range(11 - n_g)]))
    b = smax(d_g)
    c = smin(smax(-inside(x, O)))
    return jnp.stack([a, b, c]), u


def _loss(z, tau, n_g, lam):
    import jax
    import jax.numpy as jnp

    p, u = _surrogate(z, tau, n_g)
    soft = -tau * jax.nn.logsumexp(-p / tau)
    reg = 0.1 * jnp.mean(jnp.sum(jnp.diff(u, axis=0) ** 2, -1)) + lam * jnp.mean(jnp.sum(u * u, -1))
    return -soft + reg / U_REF**2


def _path(waypoints, t):
    """Smoothstep interpolation through (time, state) waypoints."""
    ts = np.array([a for a, _ in waypoints])
    P = np.array([b for _, b in waypoints], np.float64)
    k = np.clip(np.searchsorted(ts, t) - 1, 0, len(ts) - 2)
    s = np.clip((t - ts[k]) / (ts[k + 1] - ts[k]), 0.0, 1.0)
    s = s * s * (3 - 2 * s)
    return P[k] + (P[k + 1] - P[k]) * s[:, None]


def _initial_guess(waypoints, k=2.0):
    """z for the torques of a saturated tracking controller that follows the waypoint path."""
    import jax.numpy as jnp

    step = _step_fn()
    t = np.arange(N + 1) * DT
    p = _path(waypoints, t)
    pd = np.gradient(p, DT, axis=0)
    w, us = np.array(W0), []
    for i in range(N):
        u = np.asarray(J) * (pd[i] + k * (p[i] - w)) - gyro(w)
        u *= min(1.0, 0.97 * U_REF / np.linalg.norm(u))
        us.append(u)
        w = np.asarray(step(jnp.asarray(w, jnp.float32), jnp.asarray(u, jnp.float32)), np.float64)
    return _untorque(np.array(us))


def routes():
    """Waypoint routes for the restarts: S -> T1 (8 variants) or T2 (2) -> G."""
    out = {}
    for t2, w3m, tg in itertools.product((10.5, 11.5), (2.0, 2.4), (14.4, 14.7)):
        out[f"T1 ({t2:g}, {w3m:g}, {tg:g})"] = [
            (0, W0), (6.5, (1.1, 1.7, 1.7)), (8.5, (1.1, 1.7, 1.7)), (t2, (1.1, 2.8, w3m)),
            (tg, (2.9, 2.9, 2.9)), (15, (3.2, 2.6, 3.0))]
    out["T1 direct"] = [(0, W0), (6.5, (1.1, 1.7, 1.7)), (8.5, (1.1, 1.7, 1.7)), (11, (1.1, 2.9, 2.2)),
                        (14.5, (2.9, 2.9, 2.9)), (15, (3.1, 2.7, 3.0))]
    out["T2"] = [(0, W0), (3, (2.3, 0.8, 1.2)), (6.5, (2.3, 1.7, 1.7)), (8.5, (2.3, 1.7, 1.7)),
                 (12, (2.3, 2.3, 2.2)), (14.5, (2.9, 2.9, 2.9)), (15, (3.1, 2.7, 3.0))]
    return out


STAGES = ((0, 3000, 0.02, 0.03), (1, 1500, 0.01, 0.01))   # (extra samples in G, Adam steps, lr, tau0)
LAMBDA = 0.02                                            # weight of mean ||u||^2 / U_REF^2


def reference(verbose=True):
    """Optimize the open-loop torques. Returns dict(t, w [N+1, 3], u [N, 3], parts, route)."""
    import jax
    import jax.numpy as jnp
    import optax

    @partial(jax.jit, static_argnums=(1, 2))
    def stage(z, n_g, steps, lr, tau0):
        opt = optax.adam(optax.exponential_decay(lr, steps, 0.1))

        def body(c, i):
            z, s = c
            tau = tau0 * 0.1 ** (i / steps)
            g = jax.grad(_loss)(z, tau, n_g, LAMBDA)
            up, s = opt.update(g, s, z)
            return (optax.apply_updates(z, up), s), None

        (z, _), _ = jax.lax.scan(body, (z, opt.init(z)), jnp.arange(steps))
        return z

    def run(z):
        for n_g, steps, lr, tau0 in STAGES:
            z = stage(z, n_g, steps, lr, tau0)
        return z

    rs = routes()
    z0 = jnp.asarray(np.stack([_initial_guess(w) for w in rs.values()]), jnp.float32)
    t0 = time.perf_counter()
    zs = jax.vmap(run)(z0)
    hard = jax.vmap(lambda z: _surrogate(z, 1e-6, STAGES[-1][0])[0])(zs)
    hard = np.asarray(hard)
    if verbose:
        print(f"reference: {len(rs)} restarts x {sum(s[1] for s in STAGES)} Adam steps in "
              f"{time.perf_counter() - t0:.1f} s; surrogate parts (T on [7,8], G on 2 samples, !O):")
        for name, h in zip(rs, hard):
            print(f"  {name:22s} {np.array2string(h, precision=3)}  min {h.min():+.3f}")
    best = int(np.argmax(hard.min(1)))
    u = np.asarray(_torque(zs[best]), np.float64)
    w = np.asarray(rollout(u), np.float64)
    return {"t": np.arange(N + 1) * DT, "w": w, "u": u, "parts": hard[best], "route": list(rs)[best]}


# --------------------------------------------------------------------------- monitor, feedback

def phi3_robustness(w, part="all"):
    """The monitor on phi3 (part="all") or on its consequent (part="rhs"), w [..., N+1, 3]."""
    from stt_rl.stl import load_spec, robustness

    spec = load_spec(SPEC)
    f = spec.formula if part == "all" else spec.formula.rhs
    return np.asarray(robustness(f, np.asarray(w, np.float32), DT, variables=spec.variables))


def feedback_starts(n_random=24, seed=0):
    corners = np.array(list(itertools.product(*S)))
    rnd = np.random.default_rng(seed).uniform([b[0] for b in S], [b[1] for b in S], (n_random, 3))
    return np.concatenate([corners, rnd])


def track(ref, w0, k=2.0):
    """Closed loop u = u_ref - k J (w - w_ref), clipped to the U_MAX ball, from each w0 [M, 3].
    Returns (states [M, N+1, 3], peak ||u||)."""
    import jax
    import jax.numpy as jnp

    step = _step_fn()
    Jv = jnp.asarray(J, jnp.float32)

    def f(w, xs):
        u_r, w_r = xs
        u = u_r - k * Jv * (w - w_r)
        n = jnp.linalg.norm(u, axis=-1, keepdims=True)
        u = u * jnp.minimum(1.0, U_MAX / n)
        w = step(w, u)
        return w, (w, n[..., 0])

    w0 = jnp.asarray(w0, jnp.float32)
    xs = (jnp.asarray(ref["u"], jnp.float32)[:, None], jnp.asarray(ref["w"][:-1], jnp.float32)[:, None])
    _, (ws, un) = jax.lax.scan(f, w0, xs)
    ws = jnp.concatenate([w0[None], ws]).transpose(1, 0, 2)
    return np.asarray(ws, np.float64), float(un.max())


# --------------------------------------------------------------------------- strengthened spec

W_EARLY, W_LATE, T_SHRINK = 0.5, 0.2, 1.5   # band half-width: at t = 0, after T_SHRINK
SPAN, MAX_RANGE = 0.5, 0.1                    # window length; split windows where the ref moves more


def band_width(a):
    return W_LATE + (W_EARLY - W_LATE) * max(0.0, 1.0 - a / T_SHRINK)


def windows(ref, span=SPAN, max_range=MAX_RANGE):
    """[(a, b)] covering [0, 15]: SPAN-long, halved (down to DT) while the reference's range in
    one variable exceeds max_range on it."""
    t, w = ref["t"], ref["w"]
    out = []

    def split(a, b):
        m = (t >= a - 1e-9) & (t <= b + 1e-9)
        if b - a > DT + 1e-9 and np.ptp(w[m], axis=0).max() > max_range:
            mid = round(round((a + b) / 2 / DT) * DT, 10)
            if a < mid < b:
                split(a, mid), split(mid, b)
                return
        out.append((a, b))

    for k in range(int(round(t[-1] / span))):
        split(round(k * span, 10), round((k + 1) * span, 10))
    return out


def strengthened_formula(ref, spec_formula):
    t, w = ref["t"], ref["w"]
    parts = [spec_formula]
    for a, b in windows(ref):
        m = (t >= a - 1e-9) & (t <= b + 1e-9)
        h = band_width(a)
        for i, v in enumerate(("w1", "w2", "w3")):
            parts.append(f"G[{a:g},{b:g}]({w[m, i].min() - h:.3f} <= {v} <= {w[m, i].max() + h:.3f})")
    return " & ".join(parts)


# --------------------------------------------------------------------------- required torque

def centre_torque(tube, n=1501):
    """(t, ||u(t)||) with u = J c' - (J c) x c for the centre c of a rect tube over (w1, w2, w3)."""
    assert tuple(tube.variables) == ("w1", "w2", "w3"), tube.variables
    t = np.linspace(0.0, tube.horizon, n)
    lo, hi = tube.at_np(t)
    dlo, dhi = tube.derivative_np(t)
    c, cd = (lo + hi) / 2, (dlo + dhi) / 2
    return t, np.linalg.norm(np.asarray(J) * cd - gyro(c), axis=-1)


def centre_torque_discrete(tube):
    """||u_k||, k = 0..N-1: the constant torque whose RK4 step takes c(k dt) to c((k+1) dt)."""
    import jax
    import jax.numpy as jnp

    step = _step_fn()
    t = np.arange(N + 1) * DT
    lo, hi = tube.at_np(t)
    c = jnp.asarray((lo + hi) / 2, jnp.float32)
    u = jnp.asarray(np.asarray(J) * np.diff((lo + hi) / 2, axis=0) / DT - gyro(((lo + hi) / 2)[:-1]),
                    jnp.float32)
    res = jax.vmap(lambda uk, c0, c1: step(c0, uk) - c1)
    jac = jax.vmap(jax.jacfwd(step, argnums=1))
    for _ in range(4):   # Newton (the step is nearly affine in u)
        u = u - jnp.linalg.solve(jac(c[:-1], u), res(u, c[:-1], c[1:])[..., None])[..., 0]
    return np.linalg.norm(np.asarray(u, np.float64), axis=-1), float(jnp.abs(res(u, c[:-1], c[1:])).max())


# --------------------------------------------------------------------------- build

SYNTH = dict(shape="rect", variables=("w1", "w2", "w3"), dt=DT, segments=75, eta=0.1, max_witnesses=10,
             smoothness=0.05, width_weight=0.5, target_width=0.2, keep_margin=0.8, time_limit=120.0)
# max_witnesses=10: F[14,15]'s candidate witness windows are then [14, 14.1], [14.1, 14.2], ...,
# aligned with the samples, so one of them is where the reference crosses G (with the default 6,
# at 14.18, 14.36, ..., none is, and the tube's centre has to leave the reference to get into G).
# width_weight 0.5 (against the margin's weight 1) with target 0.2 and bands of +- 0.2 leaves the
# tube ~0.2 wide and centred on the reference; a wider target squeezes the tube against G's faces
# where it crosses G and pushes the centre off the reference (+70 N m at 14.1 s for 0.3).
FUNNEL_H0, FUNNEL_RATE = 0.34, 1.5   # half-width h(t) = H0 exp(-RATE t) around the centre on [0, ~2] s


def widen_start(tube, ref, h0=FUNNEL_H0, rate=FUNNEL_RATE):
    """The tube widened to contain ref(t) +- h(t), h(t) = h0 exp(-rate t) (a funnel about the reference).

    The MILP's width pull narrows the tube to ~0.2 within 0.2 s of t = 0 (nothing in a formula can
    ask for a wide tube, and eta is one number for all t), faster than states from the corners of
    S converge; the closed loop u_ref - 2 J (w - w_ref) has error ~0.3 exp(-2 t). So the control
    points become min(lower, r - h) and max(upper, r + h), with r a least-squares spline fit of the
    reference and h a spline fit of h(t) from above: a B-spline with non-negative basis functions
    summing to 1 is then below (above) both, the centre is the reference's fit wherever the funnel
    is wider than the MILP tube, and the result is re-certified by verify (on [0, 2] s only
    G[0,15] !in(O) is active, and O is far from S)."""
    from stt_rl.tubes import Tube

    lo, up = tube.coefs_np()
    b = tube.basis
    rc = np.linalg.lstsq(b.design(ref["t"]), ref["w"], rcond=None)[0]
    t = np.linspace(0.0, tube.horizon, 3001)
    W = b.design(t)
    h = h0 * np.exp(-rate * t)
    hc = np.linalg.lstsq(W, h, rcond=None)[0]
    hc = hc + max(0.0, float((h - W @ hc).max())) + 1e-6
    return Tube.from_numpy("rect", tube.variables, b, (np.minimum(lo, rc - hc[:, None]),
                                                       np.maximum(up, rc + hc[:, None])), tube.margin, tube.meta)


def build(out_json=os.path.join(HERE, "phi3_reference.json"), out_png=os.path.join(HERE, "phi3_reference.png"),
          ref=None, synth=None):
    """Reference (or the given one), feedback check, synthesis, certification, report."""
    from stt_rl import tubes
    from stt_rl.stl import load_spec
    from stt_rl.tubes.plot import plot_tube

    t_start = time.perf_counter()
    ref = reference() if ref is None else ref
    w, u = ref["w"], ref["u"]
    un_ref = np.linalg.norm(u, axis=-1)
    rho, rho_rhs = float(phi3_robustness(w)), float(phi3_robustness(w, "rhs"))
    print(f"reference ({ref['route']}): phi3 robustness {rho:.4f} (consequent {rho_rhs:.4f}); peak ||u|| "
          f"{un_ref.max():.1f} N m, mean {un_ref.mean():.1f}")

    starts = feedback_starts()
    ws, peak = track(ref, starts)
    r_rhs = phi3_robustness(ws, "rhs")
    err = np.abs(ws - w[None]).max(-1)
    print(f"feedback u_ref - 2 J (w - w_ref), clipped to {U_MAX:g}: consequent robustness worst over the 8 corners "
          f"{r_rhs[:8].min():.4f}, over all {len(starts)} starts {r_rhs.min():.4f} (phi3 itself "
          f"{phi3_robustness(ws).min():.4f}); peak ||u|| {peak:.1f}; max |w - w_ref| at 0.5, 1, 1.5 s: "
          f"{err[:, 5].max():.3f}, {err[:, 10].max():.3f}, {err[:, 15:].max():.3f} (and after)")

    spec = load_spec(SPEC)
    src = open(SPEC).read()
    f = strengthened_formula(ref, re.search(r'formula = "(.*)"', src).group(1))
    src = re.sub(r'formula = ".*"', lambda _: 'formula = "%s"' % f, src)
    lo = np.minimum(w.min(0), [b[0] for b in S]) - 0.5
    hi = np.maximum(w.max(0), [b[1] for b in G]) + 0.5
    bounds = {v: (float(lo[i]), float(hi[i])) for i, v in enumerate(spec.variables)}
    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as fh:
        fh.write(src)
    try:
        # verify=False: the widened tube is certified below, for this spec and for phi3
        milp_tube = tubes.synthesize(fh.name, bounds=bounds, verify=False, **{**SYNTH, **(synth or {})})
        tube = widen_start(milp_tube, ref)
        m_strong = tubes.verify(tube, fh.name)
    finally:
        os.unlink(fh.name)
    margin = tubes.verify(tube, SPEC)
    assert m_strong > 0 and margin > 0, (m_strong, margin)
    syn = milp_tube.meta["synthesis"]
    print(f"MILP: {len(windows(ref))} windows, {syn['binaries']} binaries, solved in {syn['time_solve_s']:.1f} s; "
          f"certified margin for the strengthened spec {m_strong:.4f}, "
          f"certified margin for phi3 {tubes.verify(milp_tube, SPEC):.4f} (MILP tube), {margin:.4f} (widened start)")
    tube = tube.with_margin(m_strong, {**tube.meta, "reference": {
        "description": "experiments/tubes/phi3_reference.py: open-loop torques from (0.3, 0.3, 0.7) and their RK4 states",
        "phi3_robustness": rho, "peak_torque": float(un_ref.max()), "u_ref_bound": U_REF,
        "t": ref["t"].tolist(), "w": np.round(w, 5).tolist(), "u": np.round(u, 3).tolist()},
        "funnel": {"h0": FUNNEL_H0, "rate": FUNNEL_RATE}, "certified_margin_phi3": float(margin)})
    tube.save(out_json)
    if out_png:
        plot_tube(tube, SPEC, out_png)
    print(f"{out_json}: {tube!r}")
    lo_t, hi_t = tube.at_np(ref["t"])
    out_ref = np.maximum(lo_t - w, w - hi_t).max(-1)           # > 0: outside, by that much
    out_fb = np.maximum(lo_t - ws, ws - hi_t).max(-1)
    tol = 1e-3
    print(f"reference inside the tube at every sample up to {tol:g}: {bool((out_ref <= tol).all())} (worst "
          f"{out_ref.max():+.1e} at t = {ref['t'][out_ref.argmax()]:g}); closed-loop runs: "
          f"{int((out_fb <= tol).all(-1).sum())}/{len(ws)} (worst {out_fb.max():+.1e} at t = "
          f"{ref['t'][out_fb.max(0).argmax()]:g}); tube width min {(hi_t - lo_t).min():.3f}, mean {(hi_t - lo_t).mean():.3f}")

    for name, tb in (("phi3_reference", tube), ("phi3_input_feasible", tubes.load(OLD_TUBE))):
        t, un = centre_torque(tb)
        ud, res = centre_torque_discrete(tb)
        over = t[un > U_MAX]
        print(f"{name}: centre needs max ||u|| {un.max():.1f} N m at t = {t[un.argmax()]:.2f} s (continuous), "
              f"{ud.max():.1f} N m (one RK4 step per dt, residual {res:.1e}); > {U_MAX:g} on "
              + (f"[{over[0]:.2f}, {over[-1]:.2f}] s" if len(over) else "no t"))
    print(f"total {time.perf_counter() - t_start:.1f} s")
    return tube


if __name__ == "__main__":
    build()
