"""The room the spec leaves around a reference, time by time: where a tube may be wide.

    s = room_profile(spec, ref_states, state_names, variables, dt)     # [T+1, d]
    wide = widen(tube, spec, ref_states, state_names, dt=dt, target=0.3 * rho)

A tube of one width everywhere is as narrow as its tightest moment (a slot, a goal's edge). Here
the room at time t in tube variable i is the reference's clearance there: over the literals of the
spec (negation normal form) that hold at x*(t) and read variable i, the smallest

    rho_mu(x*(t)) / sum_j |d rho_mu / d x_j|,

the distance the state may move in every variable at once before the literal can turn false
(a literal a.x >= b loses at most ||a||_1 beta over a box of half-width beta; the
sensitivities are measured on the monitor's own literal robustness, so regions, abs and linear
terms are all covered). Literals false at t (a goal not yet reached, the branch of an `or` not
taken) do not bound it; a variable that no true literal reads has no room bound (inf), and the
caller keeps its uniform width there. Taking every true literal, whether or not its temporal
operator needs it at t, can only make the room smaller: the profile is a proposal, and the tube
built from it is certified by ``tubes.verify`` like any other.

``widen`` takes a certified tube of (nearly) uniform room around the reference and lets it out
to lambda times this room wherever that is wider (lambda = 1, then halved), keeping the first
tube that ``tubes.verify`` still certifies with the target margin; else the tube as it was.
"""
from __future__ import annotations

import numpy as np

from stt_rl.stl import robustness_trace
from stt_rl.stl.formula import Not, is_atom, nnf
from stt_rl.tubes.tube import Tube
from stt_rl.tubes.verify import verify

from .funnel import _Above  # the least-squares fit lifted locally above a target, shared with tube_around

__all__ = ["literals", "room_profile", "widen"]


def literals(formula) -> list:
    """The distinct literals (atoms and negated atoms) of ``formula`` in negation normal form."""
    out, seen = [], set()

    def walk(f):
        if is_atom(f) or isinstance(f, Not):  # in negation normal form, Not wraps only atoms
            if f not in seen and f.variables:
                seen.add(f)
                out.append(f)
            return
        for c in f.children:
            walk(c)

    walk(nnf(formula))
    return out


def _literal_signal(lit, x: np.ndarray, names: tuple, dt: float) -> np.ndarray:
    """rho_lit at every sample of x [T+1, n] (a literal reads only the present sample)."""
    return np.asarray(robustness_trace(lit, np.asarray(x, np.float32), dt, variables=names, backend="numpy"),
                      np.float64)


def room_profile(spec, states: np.ndarray, state_names, variables, dt: float, *,
                 smooth_s: float = 0.0, keep: float = 0.0) -> np.ndarray:
    """[T+1, d]: the room at each sample of the reference ``states`` [T+1, n] (components
    ``state_names``) in each tube variable of ``variables`` (module doc); inf where no literal
    that holds there reads the variable. ``smooth_s``: the room at t is the smallest over
    [t - smooth_s, t + smooth_s] (a tube should not widen just before it must be narrow).
    ``keep``: robustness each literal keeps, subtracted from rho_mu first."""
    names = tuple(state_names)
    x = np.asarray(states, np.float64)
    T1 = x.shape[0]
    tv = tuple(variables)
    room = np.full((T1, len(tv)), np.inf)
    svars = tuple(spec.variables)
    xs = x[:, [names.index(v) for v in svars]]
    # |d rho / d x_j| at every sample, the steeper side of each variable: one-sided differences
    # of the monitor's own literal robustness (piecewise linear, so exact away from its kinks; at
    # a kink, where a gradient would average the faces, the steeper one). The same moved
    # signals [2n, T+1, n] serve every literal.
    n = xs.shape[1]
    h = 1e-3 * np.maximum(1.0, np.abs(xs))
    moved = np.stack([xs + s_ * h * np.eye(n)[j] for s_ in (1.0, -1.0) for j in range(n)])
    steps = np.concatenate([h.T, h.T], 0)
    for lit in literals(spec.formula):
        r = _literal_signal(lit, xs, svars, dt)
        rs = _literal_signal(lit, moved, svars, dt)  # [2n, T+1]
        slope = np.abs(rs - r[None]) / steps
        sens = np.sum(np.maximum(slope[:n], slope[n:]), axis=0)
        holds, r = r > 0, r - keep
        ok = holds & np.isfinite(r) & (sens > 1e-9)
        clearance = np.where(ok, np.maximum(r, 0.0) / np.maximum(sens, 1e-9), np.inf)
        for i, v in enumerate(tv):
            if v in lit.variables:
                room[:, i] = np.minimum(room[:, i], clearance)
    if smooth_s > 0:
        k = int(round(smooth_s / dt))
        if k > 0:
            pad = np.pad(room, ((k, k), (0, 0)), mode="edge")
            room = np.min(np.stack([pad[j:j + T1] for j in range(2 * k + 1)]), axis=0)
    return room


def widen(tube: Tube, spec, states: np.ndarray, state_names, *, dt: float, target: float,
          until: str = "paper", smooth_s: float = 0.3, tries: int = 3, share: float = 0.9) -> Tube:
    """``tube`` let out to the spec's room around the reference ``states`` [T+1, n] (module
    doc): half-widths (rect) or radius (ball) w(t) = max(w0(t), lambda room(t)), the centre
    unchanged, for lambda = 1, 1/2, ... (``tries`` of them), the room leaving each literal
    keep = min(``target``, the tube's margin). The first that ``tubes.verify`` certifies with
    margin >= ``share`` x keep is returned (the width costs at most 10% of the margin by
    default), else ``tube`` itself."""
    t = np.arange(states.shape[0]) * float(dt)
    keep = min(float(target), float(tube.margin))
    room = room_profile(spec, states, state_names, tube.variables, dt, smooth_s=smooth_s, keep=keep)
    # On the samples and the midpoints (a knot span of one sample has more coefficients than
    # samples), with the tube's own widths there: lambda = 0 gives back the tube itself.
    tf = np.linspace(0.0, t[-1], 2 * len(t) - 1)
    a, b = tube.at_np(tf)
    lo_c, hi_c = tube.coefs_np()
    if tube.shape == "rect":
        centre_coef, w0 = 0.5 * (lo_c + hi_c), 0.5 * (b - a)
    else:
        centre_coef, w0, room = lo_c, b[:, None], np.min(room, axis=1, keepdims=True)
    room = np.where(np.isfinite(room), room, 0.0)
    room = np.stack([np.interp(tf, t, room[:, j]) for j in range(room.shape[1])], -1)
    if not np.any(room > w0 * 1.05):
        return tube
    above = _Above(tube.basis, tf)
    w0_coef = 0.5 * (hi_c - lo_c) if tube.shape == "rect" else hi_c[:, None]
    lam = 1.0
    for _ in range(tries):
        # w = w0 + delta, delta >= 0: the tube's own width coefficients plus a fit of the extra
        # room, lifted locally so that the spline is >= delta everywhere.
        delta = np.maximum(lam * room - w0, 0.0)
        d_coef = above(delta)
        w_coef = w0_coef + d_coef
        coefs = (centre_coef - w_coef, centre_coef + w_coef) if tube.shape == "rect" else (centre_coef, w_coef[:, 0])
        wide = Tube.from_numpy(tube.shape, tube.variables, tube.basis, coefs, float("nan"), tube.meta)
        m = float(verify(wide, spec, dt=dt, until=until))
        if m >= share * keep:
            meta = dict(tube.meta)
            meta["widened"] = {"lambda": lam, "smooth_s": smooth_s, "uniform_margin": tube.margin}
            return wide.with_margin(m, meta)
        lam *= 0.5
    return tube
