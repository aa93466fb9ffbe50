"""stt_rl.plan._culprits: the sub-formulas a plan misses, on hand-made references (no planner)."""
from __future__ import annotations

import numpy as np
import pytest

from stt_rl.plan import Reference, _culprits, _robustness
from stt_rl.plan.dwell import robustness_on
from stt_rl.stl import robustness, spec_from_toml

DT = 0.1
REGIONS = ("S = { x = [-0.5, 0.5], y = [-0.5, 0.5] }, A = { x = [2, 3], y = [-1, 1] }, "
           "O = { x = [0.8, 1.2], y = [-1, 1] }")


def _spec(formula: str):
    return spec_from_toml(f'[spec]\nvariables = ["x", "y"]\nhorizon = 2.0\nformula = "{formula}"\n'
                          'initial = { x = [-0.1, 0.1], y = [-0.1, 0.1] }\n'
                          f'regions = {{ {REGIONS} }}\n')


def _ref(speed: float, x0: float = 0.0) -> Reference:
    """A straight path x = x0 + speed t, y = 0 over [0, 2] s, its states named (vx, y, x)."""
    t = np.arange(21) * DT
    states = np.stack([np.full_like(t, speed), np.zeros_like(t), x0 + speed * t], axis=1)
    return Reference(t=t, states=states, inputs=np.zeros((20, 1)), robustness=float("nan"),
                     peak_input_ratio=0.0, gains=np.zeros((20, 1, 3)), state_names=("vx", "y", "x"),
                     restart_robustness=np.zeros(1))


def _rho(text: str, ref: Reference) -> float:
    """The monitor's robustness of ``text`` (a formula of its own) on the reference's (x, y)."""
    x = np.asarray(ref.states[:, [2, 1]], np.float32)
    return float(robustness(_spec(text).formula, x, DT, variables=("x", "y")))


# speed 1.25: at 2 s in A by 0.5; at 0.8 s through O's middle (0.2 deep).
def test_implication_names_the_missed_consequent_only():
    ref = _ref(1.25)
    spec = _spec("in(S) -> (F[1,2] in(A) & G[0,2] !in(O))")
    got = _culprits(spec, ref, "paper")
    assert [(c, w) for c, w, _ in got] == [("G[0,2] !in(O)", (0.0, 2.0))]
    assert got[0][2] == pytest.approx(_rho("G[0,2] !in(O)", ref), abs=1e-6)
    assert got[0][2] == pytest.approx(-0.2, abs=1e-5)
    assert _rho("F[1,2] in(A)", ref) > 0


def test_conjunction_lists_every_missed_conjunct_in_order():
    ref = _ref(0.5)  # never reaches A (x <= 1), ends in O
    got = _culprits(_spec("F[1,2] in(A) & G[0,2] !in(O) & G[0,2] (y <= 1)"), ref, "paper")
    assert [(c, w) for c, w, _ in got] == [("F[1,2] in(A)", (1.0, 2.0)), ("G[0,2] !in(O)", (0.0, 2.0))]
    assert got[0][2] == pytest.approx(_rho("F[1,2] in(A)", ref), abs=1e-6)
    assert got[1][2] == pytest.approx(_rho("G[0,2] !in(O)", ref), abs=1e-6)


def test_nested_temporal_operator_keeps_the_outer_window():
    ref = _ref(0.5)
    got = _culprits(_spec("in(S) -> (F[1,1.8] G[0,0.2] in(A) & G[0,2] (y <= 1))"), ref, "paper")
    assert [(c, w) for c, w, _ in got] == [("F[1,1.8] G[0,0.2] in(A)", (1.0, 1.8))]
    assert got[0][2] == pytest.approx(_rho("F[1,1.8] G[0,0.2] in(A)", ref), abs=1e-6)


def test_several_temporal_disjuncts_are_one_culprit():
    ref = _ref(0.5)  # misses both: the implication fails only through their disjunction
    spec = _spec("in(S) -> (F[1,2] in(A) | G[0,2] !in(O))")
    got = _culprits(spec, ref, "paper")
    assert [(c, w) for c, w, _ in got] == [("F[1,2] in(A) | G[0,2] !in(O)", (0.0, 0.0))]
    assert got[0][2] == pytest.approx(_rho("F[1,2] in(A) | G[0,2] !in(O)", ref), abs=1e-6)


@pytest.mark.parametrize("text", ["F[1,2] in(A) | G[0,2] !in(O)", "in(A) | x >= 5"])
def test_nothing_more_specific_reports_the_formula(text):
    ref = _ref(0.5)
    spec = _spec(text)
    got = _culprits(spec, ref, "paper")
    assert got == [(str(spec.formula), (0.0, 0.0), pytest.approx(_robustness(spec, ref, "paper"), abs=1e-6))]
    assert got[0][2] < 0


def test_satisfied_spec_has_no_culprits():
    assert _culprits(_spec("in(S) -> G[0,2] !in(O)"), _ref(1.25, x0=3.0), "paper") == []  # starts outside S
    assert _culprits(_spec("F[1,2] in(A)"), _ref(1.25), "paper") == []


def test_robustness_on_reads_the_spec_variables_by_name():
    ref = _ref(1.25)
    spec = _spec("in(S) -> (F[1,2] in(A) & G[0,2] !in(O))")
    want = _rho("in(S) -> (F[1,2] in(A) & G[0,2] !in(O))", ref)
    assert _robustness(spec, ref, "paper") == pytest.approx(want, abs=1e-6)
    nested = [list(map(float, s)) for s in ref.states]  # a tube meta's reference: lists
    assert robustness_on(spec, list(ref.state_names), nested, DT, "paper") == pytest.approx(want, abs=1e-6)
