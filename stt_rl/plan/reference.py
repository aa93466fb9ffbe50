"""A reference trajectory (x*(t), u*(t)) that satisfies the spec under the system's own dynamics.

    ref = plan_reference(spec, system, guess, PlanSettings())

1. **Global, in receding horizon** (``stt_rl.plan.mpc``): MPPI over windows of ``window``
   seconds scores the signal so far -- executed past, window, optimistic future -- by the
   spec's smooth robustness, plus a pull of the window's end towards the warm start ``guess``
   (the centre of the dynamics-agnostic MILP tube, which settles the spec's logic: which goal,
   which side of an obstacle, and when), and by the window's own robustness (the past taken
   as satisfied: the spec so far is a minimum over time, blind to a window that stays above
   the past's worst). Re-planning from the reached state makes it a closed loop, so a swing-up
   and the balance after it come out of sampling.
   **Joined**: each sampled plan is then tracked (Gauss-Newton iLQR) towards the smoothed warm
   start from the step where it has joined it -- the sampler finds the branch the MILP does not
   know (a swing-up), the MILP's path is calmer than the sampler's jitter after it.
2. **Local, over the whole horizon** (``stt_rl.plan.ilqr``): iLQR-style iterations on the
   smooth robustness of the whole signal, the temperature annealed towards the monitor's
   max/min, raise the margin.
3. **Only where nothing so far satisfies the spec**: MPPI again over a window that sees whole a
   nested operator reading further ahead than the sampler's, free of the warm start
   (``free_restarts``); the best plan polished again (``repolish``); sampling from other seeds (``retries``).
4. **Judged by the monitor** (hard robustness): the best of the restarts and of the stages is
   the reference. Every candidate is an exact rollout of the env's own step with every input
   inside ``input_fraction`` of the input set.

The reference carries TVLQR gains along it (``stt_rl.plan.lqr``), used to estimate how far the
system drifts from it when it starts elsewhere in the initial set (``stt_rl.plan.funnel``).
"""
from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from stt_rl.stl import robustness as monitor
from stt_rl.stl.formula import Always, Eventually, Release, Until, nnf

from .ilqr import refine
from .lqr import FD_STEP, tvlqr
from .mpc import mppi
from .smooth import soft_robustness
from .system import System, input_ratio
from stt_rl.xla import compile_options, host_map, on_host

__all__ = ["PlanSettings", "Reference", "Programs", "plan_reference", "state_scales", "nested_reach"]

_TEMPORAL = (Always, Eventually, Until, Release)

@dataclass(frozen=True)
class PlanSettings:
    """Settings of the reference planner (defaults chosen on the case studies and the suite)."""

    input_fraction: float = 0.85
    """Share of the input set the reference may use (headroom for feedback)."""
    restarts: int = 2
    """Independent MPPI runs (seeds), at once."""
    window: float = 1.5
    """MPPI window, seconds (at least 10 steps)."""
    stride: float = 0.2
    """Seconds executed between two re-plans (at least one step)."""
    samples: int = 128
    """MPPI samples per iteration."""
    mppi_iterations: int = 3
    """MPPI iterations per re-plan."""
    noise: float = 0.6
    """MPPI perturbation (standard deviation of the input parameter z)."""
    pull: float = 0.1
    """Weight of the pull of the window's end towards the warm start: the squared distance in
    the tube's variables, over the squared robustness scale."""
    track_iterations: int = 30
    """Gauss-Newton iLQR iterations that track the warm start first; when that already
    satisfies the spec, MPPI is skipped (0: always sample)."""
    replan: int = 2
    """Re-plans from the tracker's worst start where it misses the spec from some start of the
    initial set (``plan.replan_from_worst``; 0: none)."""
    blend: float = 0.5
    """Time constant (seconds) with which the warm start's path leaves the initial state for the
    MILP tube's centre, inside the tube (``plan.warm_start``; 0: the centre itself)."""
    join_smooth: float = 1.0
    """The joined plans track the warm start smoothed by two moving averages of this many
    seconds (the MILP's path turns at once; a pole tracking a turn that sharp tilts far)."""
    window_share: float = 1.0
    """MPPI: weight of the window's own robustness (its past optimistic) beside the spec's
    robustness so far (0: the latter alone)."""
    join: float = 0.25
    """After sampling, each sampled plan is tracked towards the warm start from the first step
    within this distance of it (in the state scales, every tracked variable) after it was last
    4 times as far (0: not)."""
    accept_share: float = 0.5
    """Tracking the warm start is enough when it keeps this share of the warm start's own
    robustness (the MILP centre's, dynamics ignored)."""
    running_pull: float = 0.1
    """Weight of the mean squared distance to the warm start along the window (MPPI) and the
    horizon (the polish), in the same units as ``pull``: among plans of equal robustness the one
    closest to the MILP's calm path."""
    free_restarts: int = 8
    """Where no plan satisfies the spec and a temporal operator nested in another reads further
    ahead than ``window`` (G[1,17] F[0,3]: a window shorter than 3 s never sees a whole one, so
    its own robustness is always optimistic there): MPPI once more with this many restarts, a
    window covering that nested horizon plus one ``stride`` (at most ``free_window_max``), and
    no pull towards the warm start, whose rhythm the dynamics may not follow (the MILP's centre
    visiting every 2.6 s at 1 m, a hanging pole 0.75 m every 3 s); each polished free of it. 0: off."""
    free_window_max: float = 6.0
    """Longest window of that second sampling, seconds (its cost grows with the window)."""
    repolish: int = 4
    """Where no plan of the first stages satisfies the spec: at most this many more polishes of
    the best plan (each restarts the temperature schedule), while each raises its robustness
    (0: none). A spec whose first plans satisfy it never runs them."""
    retries: int = 2
    """Where no plan of the stages above satisfies the spec: MPPI again from up to this many other
    seeds until one does, each joined and polished (0: none; a near-limit slew missed on one seed)."""
    refine_iterations: int = 60
    """iLQR iterations over the whole horizon after MPPI (0: none)."""
    tau: tuple = (0.1, 0.003)
    """Temperature of the smooth robustness in the iLQR, first and last iteration, as a share
    of the robustness scale (geometric); MPPI uses the last."""
    effort: float = 1e-2
    """Weight of mean ||u / u_lim||^2 (+ smoothness x mean ||du / u_lim||^2): among plans of
    equal robustness, the gentler one."""
    smoothness: float = 1.0
    """Weight of the input's step-to-step change relative to its size, in the effort term."""
    lqr_q: float = 1.0
    """TVLQR state weight (normalized states) of the gains the reference carries."""
    lqr_r: float = 0.1
    """TVLQR input weight (inputs normalized by their limit)."""
    plan_step: float = 0.04
    """Seconds of the planner's step, the input held over k env steps (module hold, ``hold_of``)."""
    seed: int = 0


class Reference(NamedTuple):
    """A planned trajectory: times [T+1], states [T+1, n], inputs [T, m] (physical), the
    monitor's robustness of the spec on it, its peak input over the limit, TVLQR gains
    [T, m, n] along it, and the robustness each restart reached."""

    t: np.ndarray
    states: np.ndarray
    inputs: np.ndarray
    robustness: float
    peak_input_ratio: float
    gains: np.ndarray
    state_names: tuple
    restart_robustness: np.ndarray


def state_scales(guess: np.ndarray, system: System) -> np.ndarray:
    """A length scale per state component (half the warm start's range, at least the initial
    set's width and 5% of the largest), for normalized steps and weights."""
    span = np.ptp(guess, axis=0) / 2
    init = system.init_hi - system.init_lo
    big = max(float(np.max(span)), 1e-3)
    return np.maximum.reduce([span, init, np.full_like(span, 0.05 * big)]).astype(np.float32)


def nested_reach(formula) -> float:
    """How far ahead of its own time a temporal operator nested in another reads (the longest
    such sub-formula's horizon, seconds): 3 for G[1,17] F[0,3] phi, 5 for G[0,9] F[0,4] G[0,1] phi,
    0 with no nesting."""
    best = 0.0
    stack = [(nnf(formula), False)]
    while stack:
        f, under = stack.pop()
        temporal = isinstance(f, _TEMPORAL)
        if temporal and under:
            best = max(best, float(f.horizon))
        stack.extend((c, under or temporal) for c in f.children)
    return best


def free_window(formula, settings: "PlanSettings") -> float | None:
    """The window of the free second sampling (``PlanSettings.free_restarts``): the nested reach
    plus one stride, where that is longer than ``window`` and at most ``free_window_max``; else
    None (no such sampling)."""
    if settings.free_restarts <= 0:
        return None
    w = nested_reach(formula) + settings.stride
    return w if settings.window < w <= settings.free_window_max else None


def _steps(seconds: float, dt: float, least: int) -> int:
    return max(least, int(round(seconds / dt)))


def _calm(g: np.ndarray, width: int) -> np.ndarray:
    """``g`` [T+1, n] through two centred moving averages of ``width`` samples (its ends
    held)."""
    out = np.asarray(g, np.float64)
    half = width // 2
    box = np.ones(2 * half + 1) / (2 * half + 1)
    for _ in range(2):
        p = np.concatenate([np.repeat(out[:1], half, 0), out, np.repeat(out[-1:], half, 0)], 0)
        out = np.stack([np.convolve(p[:, j], box, mode="valid") for j in range(out.shape[1])], -1)
    out[0] = g[0]
    return out.astype(np.float32)


class Programs:
    """The planner's two programs for one (spec, system, settings, horizon): the iLQR (every
    tracking, polish and gains stage) and the receding-horizon MPPI. What the warm start sets
    (its path g, the state scales s, the robustness scale rs, the pull's weights) are their
    arguments, so they can compile before it is known: ``start`` compiles the iLQR on a thread
    while the caller solves the warm start's MILP (which releases the GIL)."""

    def __init__(self, spec, system: System, settings: PlanSettings, T: int, until: str = "paper"):
        st = settings
        T = int(T)
        names = tuple(system.state_names)
        idx = np.asarray([names.index(v) for v in spec.variables])
        dt = system.dt
        n, m = system.n, system.m
        formula = nnf(spec.formula)
        svars = tuple(spec.variables)
        ul = system.input_scale()
        H = _steps(st.window, dt, 10)
        Rs = min(_steps(st.stride, dt, 1), H)
        self.its = its = max(st.refine_iterations, st.track_iterations, 1)

        def effort(Z):
            u = system.bounded(Z) / ul
            return (jnp.mean(jnp.sum(u ** 2, -1))
                    + st.smoothness * jnp.mean(jnp.sum(jnp.diff(u, axis=0) ** 2, -1)))

        def window_objective(X, Z, known, g, rs, pull_w, H):
            # Sampling needs no gradient: the monitor's own max/min (temperature 0), cheaper.
            rho = soft_robustness(formula, X[:T + 1, idx], dt, svars, 0.0, until,
                                  known=known, big=1e3 * rs)
            # The window's own robustness (the executed past optimistic too): the spec so far is a
            # minimum over time, flat in everything the past's worst violation already undercuts,
            # and the sampler would let the window drift as far as that.
            local = soft_robustness(formula, X[:T + 1, idx], dt, svars, 0.0, until,
                                    known=known, big=1e3 * rs, since=known - H + 1)
            k = jnp.minimum(known, T)
            pull = jnp.sum(pull_w * (X[k] - g[k]) ** 2) / rs ** 2  # in the spec's robustness units
            steps = jnp.arange(T + 1)
            inside = ((steps > known - H) & (steps <= known)).astype(jnp.float32)
            near = jnp.sum(inside[:, None] * pull_w * (X[:T + 1] - g) ** 2) / (H * rs ** 2)
            return (rho + st.window_share * local) / rs - st.pull * pull - st.running_pull * near - st.effort * effort(Z)

        def objective(X, Z, tau, w, g, wt, rs, pull_w):
            """w = (tracking, robustness weights): one compiled iLQR serves every stage; wt [T+1]: per step."""
            rho = soft_robustness(formula, X[:, idx], dt, svars, tau, until)
            d = pull_w * (X - g) / rs
            # Keep z off the squashing map's flat tails (B_k = 0: the linearization loses the input).
            sat = jnp.mean(jnp.sum(jax.nn.relu(jnp.abs(Z) - 2.5) ** 2, -1))
            # Polish: a small pull to the warm start over the whole horizon keeps the plan calm.
            near = jnp.mean(jnp.sum(d * d, -1))
            return (w[1] * rho / rs - w[0] * 0.5 * jnp.sum(wt[:, None] * d * d) - w[1] * st.running_pull * near
                    - st.effort * effort(Z) - w[1] * 0.1 * sat)

        Rm = st.lqr_r * np.diag(1.0 / ul ** 2)

        def ilqr(X, Z, taus, count, w, follow, g, wt, s, rs, pull_w):
            """``count`` iterations of ``refine`` on the objective with weights w (tracking: (1, 0)
            with the tracking term's curvature; polish: (0, 1)), from (X, Z) followed in closed loop
            by a TVLQR along it (``follow`` = 1) or from the rollout of Z (0). Also returns the
            inputs along (X, Z) and that TVLQR's gains: with ``count`` = 0, the reference's gains
            come from this same program."""
            obj = lambda X, Z, tau: objective(X, Z, tau, w, g, wt, rs, pull_w)  # noqa: E731
            U = system.bounded(Z)
            Q = st.lqr_q * jnp.diag(1.0 / s ** 2)
            K = tvlqr(system.step, X, U, Q, Rm, FD_STEP * s, FD_STEP * ul)
            Xn, Zn, _ = refine(obj, system, X, Z, follow * K, taus=taus, scales=s,
                               curvature=w[0] * wt[:, None] * pull_w / rs ** 2, count=count)
            return Xn, Zn, U, K

        def sampler(H, restarts):
            def sample(seed, g, rs, pull_w):
                """Stage 1: receding-horizon MPPI over windows of H steps, ``restarts`` runs at once,
                from g's first state (the reference's start, an argument)."""
                keys = jax.random.split(jax.random.PRNGKey(seed), restarts)
                return jax.vmap(lambda key: mppi(lambda X, Z, known: window_objective(X, Z, known, g, rs, pull_w, H),
                                                 system, g[0], T, window=H, stride=Rs, samples=st.samples,
                                                 iterations=st.mppi_iterations, noise=st.noise, key=key))(keys)
            return sample

        f32 = lambda *shape: jax.ShapeDtypeStruct(shape, jnp.float32)  # noqa: E731
        i32 = jax.ShapeDtypeStruct((), jnp.int32)
        # name -> (the jitted program, the shapes it compiles for)
        self._programs = {
            "ilqr": (jax.jit(ilqr, compiler_options=compile_options("plan", "cpu")),
                     (f32(T + 1, n), f32(T, m), f32(its), i32, f32(2), f32(), f32(T + 1, n), f32(T + 1), f32(n), f32(),
                      f32(n))),
            "sample": (jax.jit(sampler(H, st.restarts), compiler_options=compile_options("sample", "cpu")),
                       (i32, f32(T + 1, n), f32(), f32(n))),
        }
        fw = free_window(formula, st)
        self.free = fw is not None  # the free second sampling (PlanSettings.free_restarts)
        if self.free:
            Hf = _steps(fw, dt, 10)
            self._programs["free"] = (jax.jit(sampler(Hf, st.free_restarts),
                                              compiler_options=compile_options("sample", "cpu")),
                                      (i32, f32(T + 1, n), f32(), f32(n)))
        self._compiled: dict = {}  # name -> [done Event, the compiled program or None]
        self._lock = threading.Lock()

    def start(self, after=()):
        """Compile the iLQR on a thread, then call each of ``after`` there (other programs to
        compile ahead: the tracker's judge). The MPPI compiles when first needed: the sampler is
        not always needed, and compiled beside the MILP it slowed both. Returns the thread."""
        def work():
            for job in (lambda: self._compile("ilqr"), *after):
                try:
                    with on_host():
                        job()
                except Exception:  # noqa: BLE001 -- the caller's own call compiles it again and reports
                    pass

        t = threading.Thread(target=work, name="stt-rl-plan-compile", daemon=True)
        t.start()
        return t

    def _compile(self, name: str):
        """The program ``name``, compiled once (by whichever thread asks first; the other waits)."""
        with self._lock:
            entry = self._compiled.get(name)
            if entry is None:
                entry = self._compiled[name] = [threading.Event(), None]
                mine = True
            else:
                mine = False
        fn, args = self._programs[name]
        if mine:
            try:
                entry[1] = fn.lower(*args).compile()
            finally:
                entry[0].set()  # on a failure entry[1] stays None: the jitted program serves
        entry[0].wait()
        return entry[1] or fn

    def ilqr(self, X, Z, taus, count, w, follow, g, wt, s, rs, pull_w):
        f = lambda a: np.asarray(a, np.float32)  # noqa: E731
        return self._compile("ilqr")(f(X), f(Z), f(taus), np.int32(count), f(w), np.float32(follow), f(g), f(wt),
                                     f(s), np.float32(rs), f(pull_w))

    def sample(self, seed, g, rs, pull_w, program: str = "sample"):
        return self._compile(program)(np.int32(seed), np.asarray(g, np.float32), np.float32(rs),
                                      np.asarray(pull_w, np.float32))


def plan_reference(spec, system: System, guess, settings: PlanSettings = PlanSettings(), *,
                   tracked=(), until: str = "paper", programs: Programs | None = None) -> Reference:
    """Plan a reference for ``spec`` on ``system`` from the warm start ``guess`` [T+1, n]
    (T = horizon / dt; its components named in ``tracked`` are pulled towards). Returns the
    best candidate (``Reference``), judged by the monitor; its robustness may be <= 0 when
    nothing better was found: the caller decides what that means. ``programs``: the planner's
    programs for these (spec, system, settings, T, until), perhaps compiled already
    (``Programs.start``); made here otherwise."""
    st = settings
    names = tuple(system.state_names)
    idx = np.asarray([names.index(v) for v in spec.variables])
    guess = np.asarray(guess, np.float32).copy()
    T, n = guess.shape[0] - 1, system.n
    dt = system.dt
    x0 = system.x0.astype(np.float32)
    guess[0] = x0
    s = state_scales(guess, system)
    svars = tuple(spec.variables)
    r0 = float(monitor(spec.formula, guess[:, idx], dt, variables=svars, until=until, backend="numpy"))
    rs = max(abs(r0), 0.05) if math.isfinite(r0) else 1.0  # the spec's robustness units
    pull_w = np.zeros(n, np.float32)
    pull_w[[names.index(v) for v in tracked]] = 1.0
    g = guess  # an argument of the programs, not a constant baked into them
    progs = programs if programs is not None else Programs(spec, system, st, T, until)
    its = progs.its

    def ilqr(X, Z, taus, count, w, follow, g, wt):
        return progs.ilqr(X, Z, taus, count, w, follow, g, wt, s, rs, pull_w)

    rho_taus = np.asarray(rs * np.geomspace(st.tau[0], st.tau[1], its), np.float32)
    zero_taus = np.full((its,), rs * st.tau[1], np.float32)
    polish_w = np.asarray([0.0, 1.0], np.float32)
    track_w = np.asarray([1.0, 0.0], np.float32)
    ones = np.ones((T + 1,), np.float32)

    def polish(X, Z, pull=pull_w):
        """The iLQR on the spec's smooth robustness, from (X, Z) followed in closed loop; `pull`:
        the pull weights towards the warm start (zero: free of it)."""
        Xp, Zp, _, _ = progs.ilqr(X, np.clip(np.asarray(Z), -2.5, 2.5), rho_taus, st.refine_iterations, polish_w,
                                  1.0, g, ones, s, rs, pull)
        return np.asarray(Xp), np.asarray(Zp)

    def sample(seed, g):
        return progs.sample(seed, g, rs, pull_w)

    track_idx = np.asarray([names.index(v) for v in tracked], int)
    g_calm = _calm(g, _steps(st.join_smooth, dt, 1)) if st.join_smooth > 0 else g

    def join_step(X):
        """The first step within ``join`` of the warm start (in the state scales, every tracked
        variable) after the plan was last 4 times as far (on another branch: the swing-up the
        warm start does not know), or None."""
        if track_idx.size == 0:
            return None
        dist = np.max(np.abs(np.asarray(X)[:, track_idx] - g[:, track_idx]) / s[track_idx], -1)
        far = np.nonzero(dist > 4 * st.join)[0]
        k0 = 0 if far.size == 0 else int(far[-1]) + 1
        near = np.nonzero(dist[k0:] <= st.join)[0]
        return k0 + int(near[0]) if near.size and k0 + near[0] < T else None

    def judge(X):
        """The monitor's robustness of one candidate (NumPy on the host: nothing to compile)."""
        r = float(monitor(spec.formula, np.asarray(X, np.float32)[:, idx], dt, variables=svars, until=until,
                          backend="numpy"))
        return r if math.isfinite(r) else -math.inf

    cands = []  # (robustness, X, Z), numpy
    sampling = True
    if st.track_iterations > 0:
        # Stage 0: Gauss-Newton iLQR tracking of the warm start: enough where the warm start is
        # a path the system can follow.
        X = np.zeros((T + 1, n), np.float32)
        X[0] = x0
        Xt, Zt, _, _ = ilqr(X, np.zeros((T, system.m), np.float32), zero_taus, st.track_iterations, track_w, 0.0, g,
                            ones)
        Xt, Zt = np.asarray(Xt), np.asarray(Zt)
        rt = judge(Xt)
        cands.append((rt, Xt, Zt))
        # Sampling only where tracking the warm start did not keep ``accept_share`` of its
        # robustness (the dynamics-agnostic plan's): a system that can follow the MILP's centre
        # needs no search.
        sampling = not (rt > 0 and rt >= st.accept_share * max(r0, 0.0))

    def sampled_round(seed: int) -> list:
        """Stage 1, MPPI from ``seed``, and 1b: each sampled plan tracking the (smoothed) warm start
        from where it has joined it (a swing-up found by sampling, then the MILP's calm path, not
        the sampler's jitter: cartpole_swingup_tour_30s no plan at -0.052 without, 0.086 with)."""
        Xm, Zm = sample(seed, g)
        Xm, Zm = np.asarray(Xm), np.asarray(Zm)
        out = [(judge(Xm[i]), Xm[i], Zm[i]) for i in range(st.restarts)]
        if st.track_iterations > 0 and st.join > 0:
            def joined(ck):
                (_, Xc, Zc), k = ck
                wt = (np.arange(T + 1) >= k).astype(np.float32)
                Xj, Zj, _, _ = ilqr(Xc, np.clip(Zc, -2.5, 2.5), zero_taus, st.track_iterations, track_w, 1.0, g_calm,
                                    wt)
                return np.asarray(Xj), np.asarray(Zj)

            joins = [(c, join_step(c[1])) for c in out[:st.restarts]]  # (sampled plan, its join step or None)
            out += [(judge(Xj), Xj, Zj) for Xj, Zj in host_map(joined, [ck for ck in joins if ck[1] is not None])]
        return out

    def polished(starts, pull=pull_w) -> list:
        """Each of ``starts`` (robustness, X, Z) polished (``polish``), judged."""
        return [(judge(Xp), Xp, Zp) for Xp, Zp in host_map(lambda c: polish(c[1], c[2], pull), starts)] \
            if st.refine_iterations > 0 else []

    if sampling:
        found = sampled_round(st.seed)
        sampled = found[:st.restarts]
        cands += found
    # The polish starts from the tracked plan when it was enough, else from every plan found
    # (polishing only the best two cost the cart-pole's fast swing-up 0.168 -> 0.064 of margin)
    # but a tracked plan far below every sampled one (a swing-up the tracking did not find; one
    # a little below may still polish best: cartpole_upright_either_side's -0.26 -> 0.124).
    worst = min(c[0] for c in sampled) - rs if sampling else -math.inf
    cands += polished([c for i, c in enumerate(cands) if not (i == 0 and st.track_iterations > 0 and c[0] < worst)])
    failing = not max(c[0] for c in cands) > 0  # the stages below run only where nothing satisfies the spec
    if progs.free and failing:
        # Stage 3, where nothing satisfies the spec and a nested window outreaches the sampler's
        # (PlanSettings.free_restarts): sampling again over a window that sees it whole, free of
        # the warm start, and each plan polished free of it (pull weights zero).
        free = np.zeros_like(pull_w)
        Xf, Zf = progs.sample(st.seed + 1, g, rs, free, program="free")
        found = [(judge(Xc), Xc, Zc) for Xc, Zc in zip(np.asarray(Xf), np.asarray(Zf))]
        cands += found + polished(found, free)

    def repolish(found) -> list:
        """Stage 4 (PlanSettings.repolish): the best of ``found`` polished again while that raises it
        (the hanging shuttle's free plan 0.029 -> 0.049 -> 0.064 in two rounds)."""
        (r, Xc, Zc), out = max(found, key=lambda c: c[0]), []
        for _ in range(st.repolish if st.refine_iterations > 0 else 0):
            Xp, Zp = polish(Xc, Zc, np.zeros_like(pull_w) if progs.free else pull_w)
            out.append((judge(Xp), Xp, Zp))
            if not out[-1][0] > r + 1e-3 * rs:
                break
            r, Xc, Zc = out[-1]
        return out

    if failing:
        cands += repolish(cands)
    for k in range(st.retries):  # Stage 5 (PlanSettings.retries)
        if max(c[0] for c in cands) > 0:
            break
        found = sampled_round(st.seed + 2 + k)
        found += polished(found)
        cands += found + repolish(found)
    rho = np.asarray([c[0] for c in cands])
    best = int(np.argmax(rho))
    _, X, Z = cands[best]
    _, _, U, K = ilqr(X, Z, zero_taus, 0, polish_w, 1.0, g, ones)  # count 0: the gains along (X, Z)
    u = np.asarray(U, np.float64)
    return Reference(
        t=np.arange(T + 1) * dt, states=np.asarray(X, np.float64), inputs=u,
        robustness=float(rho[best]), peak_input_ratio=float(np.max(input_ratio(system.input_set, u))),
        gains=np.asarray(K), state_names=names, restart_robustness=rho)
