"""Tube synthesis: STL spec -> MILP on basis coefficients -> Tube, certified by verify().

Soundness argument (what makes every trajectory inside the tube satisfy the formula):

1. The formula is put in negation normal form; each literal becomes affine functionals of the
   tube's functions that bound its robustness over all of Gamma(t) from below (constraints.py).
2. A functional >= m on a time window is imposed on the Bernstein coefficients of its
   restriction to the window's cells: by the convex-hull property it holds in continuous time,
   not only at samples (milp.py, basis.py).
3. Temporal operators compile recursively on time intervals; eventually, until, release and or
   choose witnesses with binaries. An eventually witness is a window of length dt, so every
   sampling with period dt has a sample inside it (constraints.py).
4. The initial set lies in Gamma(0); widths (rect) / the radius (ball) are >= eta everywhere.

The solver maximises the margin m, then trades a little of it for smoothness and preferred
widths. The result is re-checked by ``verify`` (which does not reuse these constraints) and
refused if its margin <= 0.
"""
from __future__ import annotations

import time

from stt_rl.stl import formula as fm
from stt_rl.stl.spec import as_spec

from .basis import Basis
from .constraints import Compiler, Geom, groups, initial_conflict, prune_initial
from .errors import TubeInfeasibleError, TubeTimeoutError
from .milp import (TIME_LIMIT, Model, choice_error, false_error, infeasible_error, initial_error,
                   timeout_error, unsatisfiable_choices)
from .settings import SynthesisSettings, initial_box
from .tube import Tube
from .verify import verify as verify_tube

__all__ = ["synthesize", "SynthesisSettings", "TubeInfeasibleError", "TubeTimeoutError"]


def synthesize(spec, settings: SynthesisSettings | None = None, *, verify: bool = True,
               **overrides) -> Tube:
    """Synthesize a tube Gamma such that every trajectory inside it satisfies the spec.

    spec: a Spec, or a path to a spec TOML file. settings: a SynthesisSettings (default: all
    defaults); overrides: any of its fields by name (shape="ball", eta=0.3, dt=0.02, ...), applied
    on top. verify: re-check the tube with ``verify`` and refuse it unless its margin is > 0
    (False: return the MILP's tube with margin nan).

    Returns a Tube with ``tube.margin`` = verify(tube, spec) > 0: every trajectory x with
    x(t) in Gamma(t) has robustness >= margin under the monitor sampled at k*dt (and at k*dt/n).
    ``tube.meta["synthesis"]["settings"]`` records ``settings.resolved(spec)``.
    Raises TubeInfeasibleError (naming the conjuncts and windows in conflict), TubeTimeoutError,
    TubeSettingsError (a setting of the wrong type or range, naming it), TubeSizeError (over a
    resource bound, before anything large is built) or ValueError for a spec synthesis cannot use.
    """
    t_start = time.perf_counter()
    spec = as_spec(spec)
    st = (settings if settings is not None else SynthesisSettings()).replace(**overrides).resolved(spec)
    T = float(spec.horizon)
    f0 = spec.formula
    f = fm.nnf(f0)
    tvars = st.variables
    init = initial_box(spec, tvars)
    B = Basis(st.basis, st.degree, st.segments, T)
    geom = Geom(st.shape, tvars)
    comp = Compiler(geom, B, st.cell, st.dt, st.max_witnesses, st.until, st.or_cell, st.witness_room)
    gs = groups(f)
    for gi, g in enumerate(gs):
        comp.node(g, 0.0, 0.0, None, gi)
    if comp.false_groups:
        raise false_error(gs, comp.false_groups, T)
    if init:
        conflict = initial_conflict(comp, geom, init)
        if conflict is not None:
            raise initial_error(gs, *conflict, init, geom)
        prune_initial(comp, geom, init)
    unsat = unsatisfiable_choices(comp)
    if unsat:
        raise choice_error(gs, unsat, init)
    t_compiled = time.perf_counter()
    model = Model(comp, geom, B, st, init)
    t_built = time.perf_counter()
    res = model.solve(st.time_limit)
    t_solved = time.perf_counter()
    if res.x is None:
        if res.status == TIME_LIMIT:
            raise timeout_error(model, st.time_limit)
        raise infeasible_error(model, gs, st, init, st.time_limit)
    lower_or_c, upper_or_r = model.coefs(res.x)
    meta = {
        "spec": {"text": getattr(spec, "text", None) or str(f0), "formula": str(f0),
                 "source": None if getattr(spec, "source", None) is None else str(spec.source),
                 "variables": list(spec.variables), "horizon": T},
        "dt": st.dt,
        "until": st.until,
        "synthesis": {
            "settings": st.to_json(),
            "solver": "scipy.optimize.milp (HiGHS)",
            "status": int(res.status), "optimal": bool(res.status == 0),
            "objective": float(res.fun), "milp_margin": float(res.x[model.im]),
            "binaries": int(model.nb), "constraints": model.rows, "variables": int(model.nvar),
            "time_compile_s": t_compiled - t_start, "time_build_s": t_built - t_compiled,
            "time_solve_s": t_solved - t_built,
        },
    }
    tube = Tube.from_numpy(st.shape, tvars, B, (lower_or_c, upper_or_r), float("nan"), meta)
    if not verify:
        return tube
    margin = float(verify_tube(tube, spec, dt=st.dt, until=st.until))
    meta["synthesis"]["time_verify_s"] = time.perf_counter() - t_solved
    meta["synthesis"]["time_total_s"] = time.perf_counter() - t_start
    if not margin > 0:
        raise TubeInfeasibleError(
            f"the solver's tube (MILP margin {res.x[model.im]:.3g}) failed independent verification "
            f"with margin {margin:.3g}; this is a bug or a numerical problem: try a smaller cell", [])
    return tube.with_margin(margin, meta)
