"""Property test: for random specs (boxes, obstacles, always, eventually, until, or, nesting),
every tube that synthesize returns holds only trajectories that satisfy the spec. 10k
trajectories per tube, with corners, faces and bang-bang switching among them, judged by
stt_rl.stl.robustness at the dt the tube was synthesized for."""
import numpy as np
import pytest
from hypothesis import assume, given, settings, strategies as st

from stt_rl.stl import robustness, samples_needed, spec_from_dict
from stt_rl.tubes import TubeInfeasibleError, synthesize

N = 10_000


def _box(r, lo, hi, smin, smax):
    out = {}
    for v in ("x", "y"):
        w = r.uniform(smin, smax)
        a = r.uniform(lo, hi - w)
        out[v] = [round(a, 2), round(a + w, 2)]
    return out


def _interval(r, T, minlen=0.5):
    a = round(r.uniform(0, T - minlen - 1), 1)
    b = round(min(T - 1, a + r.uniform(minlen, 4)), 1)
    return a, b


def random_spec(seed):
    r = np.random.default_rng(seed)
    T = 10.0
    regions = {"W": {"x": [0, 10], "y": [0, 10]}}
    parts = []
    if r.random() < 0.6:
        parts.append("G[0,10] in(W)")
    kinds = r.choice(["G", "F", "avoid", "FG", "GF", "U", "or", "lin", "abs", "R"], size=r.integers(2, 4),
                     replace=False)
    for i, k in enumerate(kinds):
        A, B = f"A{i}", f"B{i}"
        regions[A] = _box(r, 0, 10, 2.5, 5)
        a, b = _interval(r, T)
        if k == "G":
            parts.append(f"G[{a},{b}] in({A})")
        elif k == "F":
            parts.append(f"F[{a},{b}] in({A})")
        elif k == "avoid":
            regions[A] = _box(r, 2, 8, 1, 2.5)
            parts.append(f"G[{a},{b}] !in({A})")
        elif k == "FG":
            parts.append(f"F[{a},{b}] G[0,{round(r.uniform(0.3, 1.5), 1)}] in({A})")
        elif k == "GF":
            parts.append(f"G[{a},{b}] F[0,{round(r.uniform(1, 3), 1)}] in({A})")
        elif k == "U":
            regions[B] = _box(r, 0, 10, 2.5, 5)
            parts.append(f"(in({A}) U[{a},{b}] in({B}))")
        elif k == "or":
            regions[B] = _box(r, 0, 10, 2.5, 5)
            a2, b2 = _interval(r, T)
            parts.append(f"(F[{a},{b}] in({A}) | G[{a2},{b2}] in({B}))")
        elif k == "lin":
            parts.append(f"G[{a},{b}] (x + 0.5*y >= {round(r.uniform(1, 6), 1)})")
        elif k == "abs":
            parts.append(f"F[{a},{b}] (abs(x - {round(r.uniform(3, 7), 1)}) <= 1.5)")
        elif k == "R":
            regions[B] = _box(r, 0, 10, 2.5, 5)
            parts.append(f"!(!in({A}) U[{a},{b}] !in({B}))")
    used = {n: v for n, v in regions.items() if f"({n})" in " ".join(parts)}
    x0, y0 = r.uniform(1, 8, 2)
    init = {"x": [round(x0, 2), round(x0 + 0.5, 2)], "y": [round(y0, 2), round(y0 + 0.5, 2)]}
    return spec_from_dict({"variables": ["x", "y"], "horizon": T + 3.0, "formula": " & ".join(parts),
                           "regions": used, "initial": init})


def sample_inside(tube, t, n, rng):
    """[n, len(t), d] states inside Gamma(t): interior, faces, corners, bang-bang switching."""
    d = tube.dim
    T = len(t)
    k = n // 6
    if tube.shape == "rect":
        L, U = tube.at_np(t)
        W = U - L
        uni = rng.random((n, T, d))
        # constant corners, per-step switching corners, one switch, faces (one coordinate at a bound)
        uni[:k] = rng.integers(0, 2, (k, 1, d)).astype(float)
        uni[k:2 * k] = rng.integers(0, 2, (k, T, d)).astype(float)
        sw = rng.integers(0, T, (k, 1, 1))
        c0, c1 = rng.integers(0, 2, (k, 1, d)), rng.integers(0, 2, (k, 1, d))
        uni[2 * k:3 * k] = np.where(np.arange(T)[None, :, None] < sw, c0, c1)
        face = rng.integers(0, d, (k, T))
        side = rng.integers(0, 2, (k, T)).astype(float)
        blk = uni[3 * k:4 * k]
        np.put_along_axis(blk, face[..., None], side[..., None], axis=2)
        uni[4 * k] = 0.5
        return L + W * uni
    C, R = tube.at_np(t)
    dirs = rng.normal(size=(n, T, d))
    dirs[:k] = rng.normal(size=(k, 1, d))                       # constant direction on the boundary
    axis = np.eye(d)[rng.integers(0, d, (k, T))] * rng.choice([-1.0, 1.0], (k, T, 1))
    dirs[k:2 * k] = axis                                       # switching between extreme points
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    rad = rng.random((n, T, 1)) ** (1.0 / d)
    rad[: 3 * k] = 1.0                                         # boundary
    rad[4 * k] = 0.0
    return C[None] + dirs * rad * R[None, :, None]


def _check(tube, spec, dt, seed, until="paper"):
    n = samples_needed(spec.formula, dt)
    t = np.arange(n) * dt
    X = sample_inside(tube, t, N, np.random.default_rng(seed))
    idx = [spec.variables.index(v) for v in tube.variables]
    sig = np.zeros((N, n, len(spec.variables)))
    sig[..., idx] = X
    rho = np.asarray(robustness(spec.formula, sig.astype(np.float32), dt, variables=spec.variables,
                                until=until))
    assert rho.min() > 0, f"{spec.formula}: a trajectory inside the tube has robustness {rho.min()}"
    assert rho.min() >= tube.margin - 1e-4 * (1 + abs(tube.margin))


CASES = [("rect", 0.1, 0, "paper"), ("rect", 0.1, 100, "paper"), ("rect", 0.2, 200, "paper"),
         ("rect", 0.1, 300, "paper"), ("rect", 0.05, 350, "paper"), ("rect", 0.1, 700, "standard"),
         ("rect", 0.1, 800, "paper"), ("rect", 0.1, 900, "paper"),
         ("ball", 0.1, 400, "paper"), ("ball", 0.1, 500, "paper"), ("ball", 0.25, 600, "paper"),
         ("ball", 0.1, 750, "standard"), ("ball", 0.1, 850, "paper")]


@pytest.mark.parametrize("shape,dt,start,until", CASES)
def test_random_specs_tubes_are_sound(shape, dt, start, until):
    tried = []
    for seed in range(start, start + 40):
        spec = random_spec(seed)
        try:
            tube = synthesize(spec, shape=shape, dt=dt, eta=0.3, time_limit=20, until=until)
        except TubeInfeasibleError as e:
            tried.append(str(e).splitlines()[0][:60])
            continue
        assert tube.margin > 0
        _check(tube, spec, dt, seed, until)
        return
    pytest.fail(f"no feasible random spec in 40 tries: {tried[:3]}")


@pytest.mark.parametrize("shape", ["rect", "ball"])
def test_case_study_like_nested_spec_is_sound(shape):
    spec = spec_from_dict({
        "variables": ["x", "y"], "horizon": 12.0,
        "formula": "G[0,12] in(W) & F[0,4] G[0,2] in(A) & G[6,10] F[0,2] in(B) & G[0,12] !in(O) "
                   "& (in(A) | in(B)) U[2,8] in(C)",
        "regions": {"W": {"x": [0, 10], "y": [0, 10]}, "A": {"x": [1, 4], "y": [5, 9]},
                    "B": {"x": [6, 9], "y": [6, 9]}, "C": {"x": [5, 9], "y": [5, 9.5]},
                    "O": {"x": [4.5, 5.5], "y": [0, 4]}},
        "initial": {"x": [1, 1.5], "y": [1, 1.5]}})
    tube = synthesize(spec, shape=shape, eta=0.3)
    _check(tube, spec, 0.1, 7)


def test_checks_have_teeth_widened_tube_fails():
    """Widen a valid tube by more than its margin: verify and the sampled check both reject it."""
    from stt_rl.tubes import Tube, verify
    spec = random_spec(1)
    tube = synthesize(spec, shape="rect", eta=0.3)
    L, U = tube.coefs_np()
    grow = tube.margin + 0.05
    bad = Tube.from_numpy("rect", tube.variables, tube.basis, (L - grow, U + grow), 0.0, tube.meta)
    assert verify(bad, spec) < 0
    with pytest.raises(AssertionError):
        _check(bad.with_margin(-1.0), spec, 0.1, 3)


@settings(max_examples=200, deadline=None)
@given(s=st.floats(0, 5), length=st.floats(0, 20), a=st.floats(0, 5), width=st.floats(0, 8),
       room=st.sampled_from([0.0, 0.1, 0.5, 0.9]), dt=st.sampled_from([0.05, 0.1, 0.25]))
def test_witness_chunks_cover_the_interval_and_keep_their_room(s, length, a, width, room, dt):
    """constraints.Compiler._witness_plan (tubes.SynthesisSettings.witness_room): the chunks tile
    [s, e]; every candidate witness window of a chunk [cs, ce] lies in [ce + a, cs + b], so one
    witness serves every t of the chunk (soundness); for a window longer than dt where [s, e]
    needs several chunks, each
    leaves its witnesses a range of at least dt and of min(room (b - a), b - a - dt)."""
    from stt_rl.tubes.basis import Basis
    from stt_rl.tubes.constraints import Compiler
    assume(width > dt + 1e-6)  # a shorter window has sample-time witnesses, no chunks
    e, b = s + length, a + width
    comp = Compiler(None, Basis("bspline", 3, 10, 40.0), 0.5, dt, 6, "paper", 1.0, room)
    plan = comp._witness_plan(s, e, a, b, "f", 0)
    assert abs(plan[0][0] - s) < 1e-9 and abs(plan[-1][1] - e) < 1e-9
    for (cs, ce, wins), nxt in zip(plan, plan[1:] + [None]):
        if nxt is not None:
            assert abs(ce - nxt[0]) < 1e-9
        for w0, w1 in wins:
            assert w0 >= ce + a - 1e-9 and w1 <= cs + b + 1e-9 and w1 >= w0
        if len(plan) > 1:
            assert (cs + b) - (ce + a) >= min(room * (b - a), b - a - dt) - 1e-9
            assert (cs + b) - (ce + a) >= dt - 1e-9
