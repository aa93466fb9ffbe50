"""Literals thinner than the tube: the sets a tube of the minimum width eta cannot fit inside.

    notes = thin_literals(conflicting_formulas, settings)

A tube has a width: every rect tube is at least eta_i wide in each variable and every ball tube
has a radius of at least eta (``SynthesisSettings.eta``). Where a literal that a conflict names
holds only on a set thinner than that -- a slab |c.x + d| <= b of thickness 2b / ||c|| under a
ball of radius eta > b / ||c||, a box narrower than eta_i, a ball of a smaller radius -- no tube
meets it however the rest of the spec is planned, and the MILP's infeasibility says which key to
change. Only the positive literals of the negation normal form over the tube's variables count
(a negated one holds outside a set, which has room).
"""
from __future__ import annotations

import math

from stt_rl.stl import formula as fm
from stt_rl.stl.regions import Ball, Box

__all__ = ["thin_literals", "fitted_eta", "ROOM_SHARE"]

ROOM_SHARE = 0.5
"""The automatic eta leaves a tube of the minimum width at most this share of each positive
literal's room (``fitted_eta``)."""


def _slab(lit, st) -> tuple[float, float] | None:
    """(the literal's room, what a tube of the minimum width needs of it) for a slab
    |c.x + d| <= b: its thickness 2b / ||c|| against a ball's diameter, or the spread 2b it allows
    c.x against the spread sum |c_i| eta_i of a rect tube's narrowest box; else None."""
    if not isinstance(lit, fm.Abs) or lit.op not in ("<=", "<"):
        return None
    c = dict(lit.terms)
    if st.shape == "ball":
        norm = math.sqrt(sum(v * v for v in c.values()))
        return 2.0 * float(lit.bound) / norm, 2.0 * float(st.eta)
    eta = dict(zip(st.variables, st.eta))
    # a box of widths w_i spans sum |c_i| w_i of c.x
    return 2.0 * float(lit.bound), sum(abs(v) * eta[n] for n, v in c.items())


def _region(lit, st) -> tuple[float, float] | None:
    """(the region's room, what a tube of the minimum width needs of it) for x in a box or ball
    over the tube's variables, else None."""
    r = lit.region
    if isinstance(r, Box):
        if st.shape == "ball":
            return min(hi - lo for _, lo, hi in r.bounds), 2.0 * float(st.eta)
        eta = dict(zip(st.variables, st.eta))
        _, room, need = min(((hi - lo) / eta[n], hi - lo, eta[n]) for n, lo, hi in r.bounds)  # its narrowest side
        return room, need
    if isinstance(r, Ball):
        if st.shape == "ball":
            return float(r.radius), float(st.eta)
        eta = dict(zip(st.variables, st.eta))
        return float(r.radius), 0.5 * math.sqrt(sum(eta[n] ** 2 for n, _ in r.center))
    return None


def thin_literals(formulas, st) -> list[str]:
    """Notes on the positive literals of the NNF ``formulas`` over the tube's variables
    (``st.variables``) that leave a tube of ``st``'s minimum width (``st.eta``) no room: each
    literal, its room against the tube's, and the key to change; each literal once."""
    tvars = set(st.variables)
    seen, notes = set(), []
    for lit in _positive_literals(formulas):
        if lit in seen or not lit.variables <= tvars:
            continue
        seen.add(lit)
        got = _slab(lit, st) if isinstance(lit, fm.Abs) else _region(lit, st)
        if got is None or not got[0] < got[1]:
            continue
        notes.append(f"  note: {lit} leaves a tube {got[0]:.3g} of room where one of the minimum width "
                     f"(eta = {_eta(st)}) needs {got[1]:.3g}: no tube fits inside it; lower tube.eta "
                     "(a number, or one per variable for a rect tube) or give the literal more room")
    return notes


def _positive_literals(formulas):
    """The slabs and regions of the NNF of ``formulas`` not under a negation, in order."""
    stack = [fm.nnf(f) for f in reversed(list(formulas))]
    while stack:
        f = stack.pop()
        if isinstance(f, (fm.Abs, fm.InRegion)):
            yield f
        elif not isinstance(f, fm.Not):  # NNF: a negation wraps an atom, which holds outside a set
            stack.extend(reversed(f.children))


def fitted_eta(formula, variables, shape: str, eta):
    """The automatic ``eta`` (a ball's radius, or a rect tube's widths per variable of ``variables``)
    lowered where a tube of that minimum width would take more than ``ROOM_SHARE`` of a positive
    literal's room over the tube's variables (a slab |2 w1 - w3| <= 0.05 is 0.045 thick, where a
    ball of the automatic radius 0.06 needs 0.12); unchanged elsewhere."""
    tvars, shape = tuple(variables), str(shape)
    out = float(eta) if shape == "ball" else dict(zip(tvars, (float(e) for e in eta)))
    for lit in _positive_literals([formula]):
        if not lit.variables <= set(tvars):
            continue
        room = _room(lit)
        if shape == "ball":
            out = min(out, 0.5 * ROOM_SHARE * room)
            continue
        names = sorted(lit.variables)
        if isinstance(lit, fm.InRegion) and isinstance(lit.region, Box):
            for n, lo, hi in lit.region.bounds:
                out[n] = min(out[n], ROOM_SHARE * (hi - lo))
            continue
        if isinstance(lit, fm.Abs):  # the spread sum |c_i| eta_i of c.x over the narrowest box
            c = dict(lit.terms)
            need = sum(abs(c[n]) * out[n] for n in names)
            have = ROOM_SHARE * 2.0 * float(lit.bound)
        else:  # a ball region: the narrowest box's diagonal
            need = math.sqrt(sum(out[n] ** 2 for n in names))
            have = ROOM_SHARE * 2.0 * float(lit.region.radius)
        if need > have > 0:
            for n in names:
                out[n] *= have / need
    return out if shape == "ball" else tuple(out[v] for v in tvars)


def _room(lit) -> float:
    """A literal's thickness: 2b / ||c|| for a slab, a box's narrowest side, a ball's diameter."""
    if isinstance(lit, fm.Abs):
        return 2.0 * float(lit.bound) / math.sqrt(sum(v * v for _, v in lit.terms))
    if isinstance(lit.region, Box):
        return min(hi - lo for _, lo, hi in lit.region.bounds)
    return 2.0 * float(lit.region.radius)


def _eta(st) -> str:
    if isinstance(st.eta, (tuple, list)):
        return "[" + ", ".join(f"{n} {v:.3g}" for n, v in zip(st.variables, st.eta)) + "]"
    return f"{float(st.eta):.3g}, a ball's radius"
