"""Synthesis settings: everything that determines the tube MILP, the automatic choices made from
the spec (``SynthesisSettings.resolved``), and the resource bounds checked before anything big
is built.

Automatic choices, each from what the formula reads (never from regions it does not name):

- variables: the spec variables the formula reads, in the spec's order;
- ranges (``bounds``): the box of the formula's regions, its atoms' thresholds (each variable of
  an atom of several: the value that meets it with the others at 0 or at their ends) and
  the initial set, padded by 10% of its width on each side;
- eta (minimum width per variable, or radius): 0.02 / 1.5 of each range (rect) or of the
  smallest (ball), lowered where a tube that wide would take more than half of a positive
  literal's room (``thin.fitted_eta``);
- degree: 3 for a B-spline, 6 for the global Bernstein polynomial;
- segments (knot spans): about one per second, at least 8, and at most 40 for a long horizon,
  unless the formula has a window shorter than that span: then spans as short as its shortest
  window, but no shorter than ten sampling periods (the span a tube needs to change course
  between nearby windows, and at least a few samples of the monitor), up to ``MAX_SEGMENTS``;
- cell (hull cells): half a span; or_cell (pieces on which a disjunction picks one disjunct): a span.
"""
from __future__ import annotations

import dataclasses
import itertools
import math
import numbers
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from stt_rl.stl import formula as fm
from stt_rl.stl.spec import as_spec

from .basis import KINDS
from .errors import TubeSettingsError, TubeSizeError
from .thin import fitted_eta

__all__ = ["SynthesisSettings", "SETTING_KEYS", "MAX_SEGMENTS", "MAX_SAMPLES", "MAX_DEGREE",
           "MAX_WITNESSES", "MAX_BINARIES", "MAX_ROWS", "verification_grid", "grid_samples", "check_samples", "variable_ranges", "auto_segments",
           "shortest_window"]

MAX_SEGMENTS = 5000        # knot spans: the MILP has (segments + degree) coefficients per function
MAX_SAMPLES = 2_000_000    # samples of the finer verification grid (float64 worst cases per literal)
MAX_DEGREE = 20
MAX_WITNESSES = 100
MAX_BINARIES = 100_000     # the formula's choices (witnesses, disjuncts per cell)
MAX_ROWS = 3_000_000       # MILP rows (hull rows of every literal window, smoothness, widths)


@dataclass(frozen=True)
class SynthesisSettings:
    """Everything that determines the MILP; ``resolved(spec)`` fills in the automatic ones (None)
    and is what the tube file records."""

    shape: str = "rect"
    """"rect" (a box [lower(t), upper(t)]) or "ball" (B(center(t), radius(t)))."""
    variables: Any = None
    """The state variables the tube constrains (None: those the formula reads, in spec order)."""
    basis: str = "bspline"
    """"bspline" (clamped, uniform knots, C^(degree-1)) or "bernstein" (one global polynomial)."""
    degree: Any = None
    """Polynomial degree (None: 3 for a B-spline, 6 for Bernstein)."""
    segments: Any = None
    """Knot spans of the B-spline (None: automatic, see the module doc; Bernstein: 1)."""
    cell: Any = None
    """Length (s) of the cells the convex-hull bounds are taken on (None: half a span)."""
    or_cell: Any = None
    """Length (s) of the pieces on which a disjunction over an interval picks one disjunct (None: a span)."""
    eta: Any = None
    """Minimum width (rect: a number or {var: width}) or minimum radius (ball: a number)."""
    dt: float = 0.1
    """The sampling period (s) the guarantee is for: the environment's step."""
    max_witnesses: int = 6
    """Candidate witness windows per eventually/until chunk."""
    witness_room: float = 0.0
    """Share of an eventually/until window [a, b] left to its witness: the times t that share one
    witness are chunks of length (b - a)(1 - witness_room), at most b - a - dt (0: that longest
    chunk, one witness slot of dt; two recurrences with the same window then share their slots)."""
    smoothness: float = 0.05
    """Weight of the L1 second-difference regulariser."""
    width_weight: float = 0.0
    """Weight of the L1 pull of the widths (rect) or the radius (ball) towards target_width."""
    target_width: Any = 0.0
    """Preferred width (rect: a number or {var: width}) or radius (ball); 0: none."""
    time_limit: float = 30.0
    """MILP wall-clock limit (s)."""
    node_limit: int = 0
    """Branch-and-bound nodes after which the solver stops with its best solution so far (0:
    no limit). Unlike time_limit it is deterministic: the same nodes on any machine."""
    mip_gap: float = 0.02
    """Relative MILP gap at which the solver stops."""
    keep_margin: float = 0.9
    """Phase 2 (smoothness, width) keeps at least this fraction of the best margin."""
    until: str = "paper"
    """Until semantics the guarantee is for: "paper" or "standard"."""
    bounds: Any = None
    """{var: (lo, hi)} ranges of the tube's functions (None: from the formula, see the module doc)."""

    def __post_init__(self):
        for f in dataclasses.fields(self):
            _CHECKS[f.name](f.name, getattr(self, f.name), self)

    @classmethod
    def from_mapping(cls, d: Mapping[str, Any]) -> "SynthesisSettings":
        """Settings from a table ({setting: value}, e.g. a [tube] table). Unknown keys are errors."""
        return cls().replace(**dict(d))

    def replace(self, **overrides) -> "SynthesisSettings":
        """A copy with some settings changed; an unknown name is a TubeSettingsError."""
        for k in overrides:
            if k not in SETTING_KEYS:
                raise TubeSettingsError(k, f"unknown setting; valid settings: {', '.join(SETTING_KEYS)}")
        return dataclasses.replace(self, **overrides)

    def resolved(self, spec) -> "SynthesisSettings":
        """The same settings with every automatic choice made for ``spec`` (a Spec or a spec
        file): variables, degree, segments, cell, or_cell, eta, target_width and bounds."""
        spec = as_spec(spec)
        check_spec(spec)
        f = fm.nnf(spec.formula)
        T = float(spec.horizon)
        tvars = tube_variables(spec, f, self.variables)
        init = initial_box(spec, tvars)
        bern = self.basis == "bernstein"
        degree = self.degree if self.degree is not None else (6 if bern else 3)
        segments = 1 if bern else (self.segments or auto_segments(f, T, self.dt))
        span = T / segments
        cell = self.cell if self.cell is not None else (T / max(8, 4 * degree) if bern else span / 2)
        or_cell = self.or_cell if self.or_cell is not None else (2 * cell if bern else span)
        check_samples(f.horizon, self.dt, verification_grid(f.horizon, self.dt, cell)[0])
        ranges = variable_ranges(f, tvars, init, self.bounds)
        ext = [ranges[v][1] - ranges[v][0] for v in tvars]
        auto = [0.02 * (e / 1.5) for e in ext]
        if self.eta is None:  # the automatic width, fitted to the spec's thinnest literals (module thin)
            auto = fitted_eta(f, tvars, self.shape, 0.02 * min(ext) / 1.5 if self.shape == "ball" else auto)
        if self.shape == "ball":
            eta = float(self.eta) if self.eta is not None else float(auto)
            tw = self.target_width
            tw = float(tw.get("radius", 0.0) if isinstance(tw, Mapping) else tw)
        else:
            eta = tuple(_per_var(self.eta, tvars, "eta", auto))
            tw = tuple(_per_var(self.target_width, tvars, "target_width", [0.0] * len(tvars)))
        return dataclasses.replace(
            self, variables=tvars, degree=int(degree), segments=int(segments), cell=float(cell),
            or_cell=float(or_cell), eta=eta, target_width=tw, max_witnesses=int(self.max_witnesses),
            **{k: float(getattr(self, k)) for k in _FLOATS},
            bounds={v: (float(lo), float(hi)) for v, (lo, hi) in ranges.items()})

    def to_json(self) -> dict:
        """The settings as JSON values (tuples become lists)."""
        return {k: _jsonable(getattr(self, k)) for k in SETTING_KEYS}


SETTING_KEYS = tuple(f.name for f in dataclasses.fields(SynthesisSettings))
_FLOATS = ("dt", "witness_room", "smoothness", "width_weight", "time_limit", "mip_gap", "keep_margin")


def _jsonable(v):
    if isinstance(v, Mapping):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, (tuple, list)):
        return [_jsonable(x) for x in v]
    return v


# --------------------------------------------------------------------------- value checks

def _kind(v) -> str:
    return f"{type(v).__name__} {v!r}"


def _is_bool(v) -> bool:
    return isinstance(v, (bool, np.bool_))


def _number(key, v, *, lo=None, lo_open=False, hi=None, hi_open=False, what="a number") -> float:
    # numbers.Real: also numpy scalars, which callers computing bounds or widths pass
    if _is_bool(v) or not isinstance(v, numbers.Real):
        raise TubeSettingsError(key, f"expected {what}, got {_kind(v)}")
    if not math.isfinite(v):
        raise TubeSettingsError(key, f"expected a finite number, got {v!r}")
    if abs(v) > fm.FLOAT32_MAX:  # tubes are float32: a larger number would become inf
        raise TubeSettingsError(key, f"{v!r} is out of range: |v| <= {fm.FLOAT32_MAX:.3g} (the float32 range)")
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise TubeSettingsError(key, f"must be {'>' if lo_open else '>='} {lo:g}, got {v!r}")
    if hi is not None and (v >= hi if hi_open else v > hi):
        raise TubeSettingsError(key, f"must be {'<' if hi_open else '<='} {hi:g}, got {v!r}")
    return float(v)


def _integer(key, v, lo, hi):
    if _is_bool(v) or not isinstance(v, numbers.Integral):
        raise TubeSettingsError(key, f"expected an integer, got {_kind(v)}")
    if not lo <= v <= hi:
        raise TubeSettingsError(key, f"must be an integer in [{lo}, {hi}], got {v}")


def _choice(options):
    def check(key, v, st):
        if v not in options:
            raise TubeSettingsError(key, f"expected one of {', '.join(repr(o) for o in options)}, got {_kind(v)}")
    return check


def _check_variables(key, v, st):
    if v is None:
        return
    if isinstance(v, str) or not isinstance(v, (list, tuple)) or not v:
        raise TubeSettingsError(key, f"expected a non-empty list of variable names, got {_kind(v)}")
    bad = [x for x in v if not isinstance(x, str)]
    if bad:
        raise TubeSettingsError(key, f"expected variable names (strings), got {bad[0]!r}")
    if len(set(v)) != len(v):
        raise TubeSettingsError(key, f"a name is listed twice: {list(v)}")


def _check_degree(key, v, st):
    if v is not None:
        _integer(key, v, 1, MAX_DEGREE)


def _check_segments(key, v, st):
    if v is None:
        return
    if _is_bool(v) or not isinstance(v, numbers.Integral):
        raise TubeSettingsError(key, f"expected an integer, got {_kind(v)}")
    if v < 1:
        raise TubeSettingsError(key, f"must be >= 1 (leave it out for the automatic choice), got {v}")
    if v > MAX_SEGMENTS:
        raise TubeSettingsError(key, f"{v} knot spans is over the limit of {MAX_SEGMENTS} (the MILP "
                                     f"grows with them); use fewer")
    if st.basis == "bernstein" and v != 1:
        raise TubeSettingsError(key, f"a global Bernstein basis has one segment, got {v} "
                                     "(use basis = \"bspline\" for knot spans)")


def _optional_positive(key, v, st):
    if v is not None:
        _number(key, v, lo=0.0, lo_open=True, what="a positive number of seconds")


def _per_var_value(key, v, st, *, positive: bool, allow_none: bool):
    what = "a positive number" if positive else "a number >= 0"
    if v is None and allow_none:
        return
    if isinstance(v, Mapping):
        if st.shape == "ball" and not (key == "target_width" and set(v) <= {"radius"}):
            raise TubeSettingsError(key, "a ball tube has one radius: expected a number")
        for name, x in v.items():
            if not isinstance(name, str):
                raise TubeSettingsError(key, f"expected variable names as keys, got {name!r}")
            _number(f"{key}.{name}", x, lo=0.0, lo_open=positive, what=what)
        return
    if isinstance(v, (list, tuple)) and st.shape == "rect":
        for i, x in enumerate(v):
            _number(f"{key}[{i}]", x, lo=0.0, lo_open=positive, what=what)
        return
    _number(key, v, lo=0.0, lo_open=positive,
            what=what + (" or {var: value}" if st.shape == "rect" else ""))


def _check_bounds(key, v, st):
    if v is None:
        return
    if not isinstance(v, Mapping):
        raise TubeSettingsError(key, f"expected {{var: [lo, hi]}}, got {_kind(v)}")
    for name, iv in v.items():
        k = f"{key}.{name}"
        if not isinstance(iv, (list, tuple)) or len(iv) != 2:
            raise TubeSettingsError(k, f"expected [lo, hi], got {_kind(iv)}")
        lo, hi = (_number(k, x) for x in iv)
        if not hi > lo:
            raise TubeSettingsError(k, f"expected lo < hi, got [{lo:g}, {hi:g}]")


_CHECKS = {
    "shape": lambda k, v, st: _choice(("rect", "ball"))(k, v, st),
    "variables": _check_variables,
    "basis": lambda k, v, st: _choice(KINDS[::-1])(k, v, st),
    "degree": _check_degree,
    "segments": _check_segments,
    "cell": _optional_positive,
    "or_cell": _optional_positive,
    "eta": lambda k, v, st: _per_var_value(k, v, st, positive=True, allow_none=True),
    "dt": lambda k, v, st: _number(k, v, lo=0.0, lo_open=True, what="a positive number of seconds"),
    "max_witnesses": lambda k, v, st: _integer(k, v, 1, MAX_WITNESSES),
    "witness_room": lambda k, v, st: _number(k, v, lo=0.0, hi=1.0, hi_open=True),
    "smoothness": lambda k, v, st: _number(k, v, lo=0.0),
    "width_weight": lambda k, v, st: _number(k, v, lo=0.0),
    "target_width": lambda k, v, st: _per_var_value(k, v, st, positive=False, allow_none=False),
    "time_limit": lambda k, v, st: _number(k, v, lo=0.0, lo_open=True, what="a positive number of seconds"),
    "node_limit": lambda k, v, st: _integer(k, v, 0, 10 ** 9),
    "mip_gap": lambda k, v, st: _number(k, v, lo=0.0, hi=1.0, hi_open=True),
    "keep_margin": lambda k, v, st: _number(k, v, lo=0.0, lo_open=True, hi=1.0),
    "until": lambda k, v, st: _choice(("paper", "standard"))(k, v, st),
    "bounds": _check_bounds,
}


# --------------------------------------------------------------------------- the spec's part

def check_spec(spec) -> None:
    """What synthesis needs of a spec beyond what the spec loader checks (a Spec may also be
    built in code): a horizon that covers the formula, regions over known variables, non-empty."""
    svars = tuple(spec.variables)
    T = float(spec.horizon)
    f = spec.formula
    if not (math.isfinite(T) and T > 0):
        raise ValueError(f"the spec's horizon must be positive and finite, got {T:g}")
    if f.horizon > T + 1e-9 * max(1.0, T):
        raise ValueError(f"the spec's horizon {T:g} s is shorter than the formula's horizon "
                         f"{f.horizon:g} s")
    regions = dict(getattr(spec, "regions", None) or {})
    regions.update(f.regions)
    for name, r in regions.items():
        unknown = sorted(r.variables - set(svars))
        if unknown:
            raise ValueError(f"region {name} is over unknown variables {unknown} (spec variables: {list(svars)})")
        if isinstance(r, fm.Box):
            for v, lo, hi in r.bounds:
                if not hi > lo:
                    raise ValueError(f"region {name} is empty: {v} in [{lo:g}, {hi:g}] has no interior")
        elif not r.radius > 0:
            raise ValueError(f"region {name} is empty: radius {r.radius:g}")
    unknown = sorted(f.variables - set(svars))
    if unknown:
        raise ValueError(f"the formula reads unknown variables {unknown} (spec variables: {list(svars)})")


def tube_variables(spec, f, variables) -> tuple[str, ...]:
    """The tube's variables: the given ones (checked against the spec) or the formula's."""
    svars = tuple(spec.variables)
    if variables is None:
        tvars = tuple(v for v in svars if v in f.variables)
    else:
        tvars = tuple(variables)
        bad = [v for v in tvars if v not in svars]
        if bad:
            raise TubeSettingsError("variables", f"{bad} are not spec variables {list(svars)}")
    if not tvars:
        raise TubeSettingsError("variables", "the tube has no variables (the formula reads none); "
                                             "give variables = [...]")
    return tvars


def initial_box(spec, tvars) -> dict[str, tuple[float, float]]:
    """The initial set on the tube's variables ({} when the spec has none)."""
    init_all = dict(getattr(spec, "initial", None) or {})
    if not init_all:
        return {}
    missing = [v for v in tvars if v not in init_all]
    if missing:
        raise ValueError(f"the initial set does not bound tube variables {missing}")
    out = {}
    for v in tvars:
        lo, hi = init_all[v]
        if not lo <= hi:
            raise ValueError(f"the initial set is empty: {v} in [{lo:g}, {hi:g}]")
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise ValueError(f"the initial set must be bounded on tube variable {v}: [{lo:g}, {hi:g}]")
        out[v] = (float(lo), float(hi))
    return out


def variable_ranges(f, tvars, init, bounds) -> dict[str, tuple[float, float]]:
    """Ranges of the tube's functions: ``bounds`` where given, else the box of the regions the
    formula names, its atoms' thresholds (an atom of several variables: each variable's value
    that meets it with the others at 0 or at the ends of their ranges from the rest) and the
    initial set, padded by 10%."""
    if bounds:
        extra = sorted(set(bounds) - set(tvars))
        if extra:
            raise TubeSettingsError("bounds", f"names variables the tube does not have: {extra} "
                                              f"(tube variables: {list(tvars)})")
    lo = {v: math.inf for v in tvars}
    hi = {v: -math.inf for v in tvars}

    def put(v, x):
        if v in lo and math.isfinite(x):
            lo[v], hi[v] = min(lo[v], x), max(hi[v], x)

    for r in f.regions.values():
        if isinstance(r, fm.Box):
            for v, a, b in r.bounds:
                put(v, a), put(v, b)
        else:
            for v, c in r.center:
                put(v, c - r.radius), put(v, c + r.radius)
    for v, (a, b) in init.items():
        put(v, a), put(v, b)
    # An atom's thresholds for the expression sum_i c_i v_i: bound for a Linear one, -bound -
    # offset and bound - offset for an Abs one.
    atoms = []
    for node in fm.subformulas(f):
        if isinstance(node, fm.Linear):
            atoms.append((node.terms, (node.bound,)))
        elif isinstance(node, fm.Abs):
            atoms.append((node.terms, (node.bound - node.offset, -node.bound - node.offset)))
    for terms, levels in atoms:
        if len(terms) == 1:
            (v, c), = terms
            for b in levels:
                put(v, b / c)
    # Several variables (w1 + w2 >= 1): each must reach the threshold with the others at 0 or
    # at either end of their ranges so far; unranged, the first variable's range held the MILP
    # at the initial set and the atom infeasible.
    first = {v: (lo[v], hi[v]) for v in tvars}
    for terms, levels in atoms:
        if len(terms) < 2:
            continue
        for v, c in terms:
            others = [(u, a) for u, a in terms if u != v]
            for b in levels:
                put(v, b / c)
                for ends in itertools.product(*[[x for x in first.get(u, (0.0, 0.0)) if math.isfinite(x)] or [0.0]
                                                 for u, _ in others]):
                    put(v, (b - sum(a * x for (_, a), x in zip(others, ends))) / c)
    out = {}
    for v in tvars:
        if bounds and v in bounds:
            out[v] = (float(bounds[v][0]), float(bounds[v][1]))
            continue
        if not math.isfinite(lo[v]):
            raise TubeSettingsError("bounds", f"cannot bound tube variable {v!r}: no region the formula "
                                              f"names, initial set or atom mentions it; give "
                                              f"bounds = {{{v} = [lo, hi]}}")
        ext = max(hi[v] - lo[v], 1e-3 * max(1.0, abs(lo[v])))
        out[v] = (lo[v] - 0.1 * ext, hi[v] + 0.1 * ext)
    return out


def _per_var(x, tvars, name, default) -> list[float]:
    if x is None:
        return list(default)
    if isinstance(x, Mapping):
        unknown = sorted(set(x) - set(tvars))
        if unknown:
            raise TubeSettingsError(name, f"names variables the tube does not have: {unknown} "
                                          f"(tube variables: {list(tvars)})")
        return [float(x[v]) if v in x else d for v, d in zip(tvars, default)]
    if isinstance(x, (list, tuple)):
        if len(x) != len(tvars):
            raise TubeSettingsError(name, f"expected {len(tvars)} values (one per tube variable "
                                          f"{list(tvars)}), got {len(x)}")
        return [float(v) for v in x]
    return [float(x)] * len(tvars)


# --------------------------------------------------------------------------- knots and samples

def shortest_window(f) -> float:
    """The shortest interval b - a > 0 of the formula's temporal operators (inf if none)."""
    out = math.inf
    for node in fm.subformulas(f):
        if isinstance(node, (fm.Always, fm.Eventually, fm.Until, fm.Release)) and node.b > node.a:
            out = min(out, node.b - node.a)
    return out


def auto_segments(f, horizon: float, dt: float) -> int:
    """Knot spans for a B-spline on [0, horizon] (see the module doc)."""
    K = int(min(40, max(8, round(horizon))))
    h = max(shortest_window(f), 10.0 * dt)
    if h < horizon / K:
        K = int(math.ceil(horizon / h - 1e-9))
    if K > MAX_SEGMENTS:
        raise TubeSizeError(
            f"segments: the horizon {horizon:g} s in knot spans of {h:g} s (the formula's shortest "
            f"window, or 10 dt) needs {K} spans, over the limit of {MAX_SEGMENTS}; give segments = "
            f"N <= {MAX_SEGMENTS} (longer spans), a larger dt, or a shorter horizon")
    return K


def verification_grid(horizon: float, dt: float, cell: float) -> tuple[int, int]:
    """(oversample n, samples of the finer grid): verify runs the monitor at dt and at dt/n,
    n >= 10 and at least 10 samples per hull cell."""
    n = max(10, int(math.ceil(10 * dt / cell - 1e-9)))
    return n, grid_samples(horizon, dt / n)


def grid_samples(horizon: float, h: float) -> int:
    """Samples k*h in [0, horizon]."""
    return int(math.floor(horizon / h + 1e-9)) + 1


def check_samples(horizon: float, dt: float, oversample: int) -> None:
    """Refuse, before any array is built, a verification grid over ``MAX_SAMPLES`` samples."""
    samples = grid_samples(horizon, dt / oversample)
    if samples > MAX_SAMPLES:
        raise TubeSizeError(
            f"dt: verification samples the tube at dt = {dt:g} s and {oversample}x finer over the "
            f"formula's {horizon:g} s: {samples:.3g} samples, over the limit of {MAX_SAMPLES:.3g}; "
            f"use a larger dt or a shorter horizon")
