"""Literals thinner than the tube: the sets a tube of the minimum width eta cannot fit inside.

    eta = fitted_eta(formula, variables, "ball", 0.06)    # the automatic eta, fitted
    notes = thin_literals(conflicting_formulas, settings)  # the MILP's error, an explicit eta

A tube has a width: every rect tube is at least eta_i wide in each variable and every ball tube
has a radius of at least eta (``SynthesisSettings.eta``). Where a literal holds only on a set
thinner than that -- a slab |c.x + d| <= b of thickness 2b / ||c|| under a ball of radius
eta > b / ||c||, a box narrower than eta_i, a ball of a smaller radius -- no tube meets it
however the rest of the spec is planned. So the automatic eta is fitted to the spec's literals,
and where an explicit one is too wide the MILP's infeasibility says which key to change. Only
the positive literals of the negation normal form over the tube's variables count (a negated one
holds outside a set, which has room).
"""
from __future__ import annotations

import math

from stt_rl.stl import formula as fm
from stt_rl.stl.regions import Box

__all__ = ["thin_literals", "fitted_eta", "ROOM_SHARE"]

ROOM_SHARE = 0.5
"""The automatic eta leaves a tube of the minimum width at most this share of each positive
literal's room (``fitted_eta``)."""


def fitted_eta(formula, variables, shape: str, eta, share: float = ROOM_SHARE):
    """``eta`` (a ball's radius, or a rect tube's widths per variable of ``variables``) lowered
    where a tube of that minimum width would take more than ``share`` of a positive literal's
    room over the tube's variables (a slab |2 w1 - w3| <= 0.05 is 0.045 thick, where a ball of the
    automatic radius 0.06 needs 0.12); unchanged elsewhere."""
    tvars = tuple(variables)
    out = float(eta) if shape == "ball" else dict(zip(tvars, (float(e) for e in eta)))
    for lit in _positive_literals([formula]):
        if lit.variables <= set(tvars):
            out = _fit(lit, shape, out, share)
    return out if shape == "ball" else tuple(out[v] for v in tvars)


def _fit(lit, shape: str, eta, share: float):
    """``eta`` (a radius, or {variable: width}) fitted to one literal (``fitted_eta``)."""
    if shape == "ball":  # its diameter at most ``share`` of the literal's thickness
        return min(eta, 0.5 * share * _thickness(lit))
    out = dict(eta)
    if isinstance(lit, fm.InRegion) and isinstance(lit.region, Box):
        for n, lo, hi in lit.region.bounds:
            out[n] = min(out[n], share * (hi - lo))
        return out
    names = sorted(lit.variables)
    if isinstance(lit, fm.Abs):  # the spread sum |c_i| eta_i of c.x over the narrowest box
        c = dict(lit.terms)
        need, have = sum(abs(c[n]) * out[n] for n in names), share * 2.0 * float(lit.bound)
    else:  # a ball region: the narrowest box's diagonal
        need, have = math.sqrt(sum(out[n] ** 2 for n in names)), share * 2.0 * float(lit.region.radius)
    if need > have > 0:
        for n in names:
            out[n] *= have / need
    return out


def _thickness(lit) -> float:
    """A literal's thickness: 2b / ||c|| for a slab, a box's narrowest side, a ball's diameter."""
    if isinstance(lit, fm.Abs):
        return 2.0 * float(lit.bound) / math.sqrt(sum(v * v for _, v in lit.terms))
    if isinstance(lit.region, Box):
        return min(hi - lo for _, lo, hi in lit.region.bounds)
    return 2.0 * float(lit.region.radius)


def thin_literals(formulas, st) -> list[str]:
    """Notes on the positive literals of the NNF ``formulas`` over the tube's variables
    (``st.variables``) that no tube of ``st``'s minimum width (``st.eta``) fits inside: each
    literal, the largest eta that fits it, and the key to change; each literal once."""
    tvars, seen, notes = tuple(st.variables), set(), []
    ball = st.shape == "ball"
    eta = float(st.eta) if ball else dict(zip(tvars, st.eta))
    for lit in _positive_literals(formulas):
        if lit in seen or not lit.variables <= set(tvars):
            continue
        seen.add(lit)
        fit = _fit(lit, st.shape, eta, 1.0)
        if ball and fit < eta:
            fits = f"a ball's radius eta = {eta:.3g}; at most {fit:.3g} fits"
        elif not ball and any(fit[n] < eta[n] for n in tvars):
            fits = ", ".join(f"{n} {eta[n]:.3g}, at most {fit[n]:.3g} fits" for n in tvars if fit[n] < eta[n])
            fits = f"the widths eta: {fits}"
        else:
            continue
        notes.append(f"  note: {lit} holds on a set thinner than the tube's minimum width ({fits}): lower "
                     "tube.eta (a number, or one per variable for a rect tube) or give the literal more room")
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
