"""A cart-pole tube for phi2 around a gentle energy-pumping swing-up (experiments/tubes/phi2_pump.json/.png).

    python experiments/tubes/phi2_pump.py             # rewrites phi2_pump.json and .png

Why: in phi2_reference.json the band leads a one-shot bang-bang swing-up, 18 steps of -20 N
inside the first 0.5 s, which SAC finds on one seed in three within 2.3M env steps
(experiments/results/cartpole.md). Here the swing-up is an energy-pumping law (Astrom and Furuta,
2000) with |F| <= 10 N: F = -k_E (E_top - E) sign(theta_dot cos theta) - k_x x - k_v x_dot, after
a -5 N kick of 0.1 s, with E the pole's energy about the pivot (0 upright at rest), and the same
LQR catch once |theta| < 0.4 rad. It comes up in about 1.5 swings by t = 2.9 s with |x| <= 1.6 m
and force changes of a few newtons per step, so the tube rewards partial progress on the way.
The cart moves start later (4 s instead of 3 s; the first still ends at 9.5 s), and the rest is
phi2_reference.py's build: the time-varying LQR check from the initial set's corners and random
starts, the strengthened spec with bands along the reference (0.25 s windows on the swing-up
[0, 4] s), the LP, and the certificate for phi2 itself.
"""
from __future__ import annotations

import math
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
if HERE not in sys.path:
    sys.path.insert(0, HERE)

import phi2_reference as ref  # noqa: E402
from phi2_swingup import G, L, MP, _lqr  # noqa: E402

F_PUMP = 10.0                       # the pumping law's force bound (N)
K_E, K_X, K_V = 10.0, 4.0, 1.0      # energy gain, cart centring (position, velocity)
KICK = (-5.0, 5)                    # (force N, steps) to leave the rest state
T_SWITCH = 4.0                      # catch LQR -> tracking LQR (and end of the swing-up windows)
MOVES = ((4.0, 9.5, 0.0, 4.5), (12.0, 18.0, 4.5, -3.5))
J_PIVOT = 4.0 / 3.0 * MP * L * L


def energy(s) -> float:
    """The pole's energy about the pivot: 0 upright at rest, -2 m_p g l hanging at rest."""
    return 0.5 * J_PIVOT * s[3] ** 2 + MP * G * L * (math.cos(s[2]) - 1.0)


def pump_swing():
    """(k, s) -> F: the kick, then energy pumping until |theta| < 0.4 rad, then the LQR catch."""
    K0 = _lqr()
    caught = [False]

    def law(k, s):
        if k < KICK[1]:
            return KICK[0]
        if caught[0] or abs(s[2]) < 0.4:
            caught[0] = True
            return float(-K0 @ s)
        f = -K_E * (0.0 - energy(s)) * np.sign(s[3] * math.cos(s[2])) - K_X * s[0] - K_V * s[1]
        return float(np.clip(f, -F_PUMP, F_PUMP))

    return law


def build(out_json=os.path.join(HERE, "phi2_pump.json"), out_png=os.path.join(HERE, "phi2_pump.png")):
    # the first swing goes over to theta = 5.6 rad before it comes back down to 0
    return ref.build(out_json, out_png, swing=pump_swing, moves=MOVES, t_switch=T_SWITCH, t_up=T_SWITCH,
                     theta_bounds=(-1.0, 6.5), script="experiments/tubes/phi2_pump.py")


if __name__ == "__main__":
    build()
