"""SPEC §6 reward against hand-computed values (defaults of RewardConfig, dt = 0.1 s, R_c = 8 m).

The expected numbers were worked out by hand from the formulas in SPEC §6 (the arithmetic is in
the comments) and are written as literals, so the test does not share code with the implementation.
"""

import math

import pytest
import torch

from pursuit.env.config import RewardConfig
from pursuit.env.reward import capture_quality, direction_gate, largest_angular_gap, pursuit_reward

W = RewardConfig()
DT = 0.1
RC = 8.0


def _reward(
    d_prev,
    d,
    alive=(1, 1, 1, 1),
    capture=False,
    quality=0.0,
    obs=(0,) * 4,
    team=(0,) * 4,
    shield=(0,) * 4,
    impact=(0.0,) * 4,
    credit="cgca",
):
    t = lambda x, dt=torch.float64: torch.tensor([x], dtype=dt)  # noqa: E731
    return pursuit_reward(
        t(d_prev),
        t(d),
        t(alive, torch.bool),
        torch.tensor([capture]),
        torch.tensor([quality], dtype=torch.float64),
        t(obs, torch.bool),
        t(team, torch.bool),
        t(shield, torch.bool),
        t(impact),
        dt=DT,
        capture_radius=RC,
        weights=W,
        credit=credit,
    )


def _close(x, expected, tol=1e-6):
    assert torch.allclose(x[0], torch.tensor(expected, dtype=torch.float64), atol=tol), (x, expected)


def test_direction_gate_regimes():
    d = torch.tensor([0.0, 40.0, 50.0, 60.0, 79.0, 80.0, 80.1, 200.0])
    assert torch.allclose(direction_gate(d), torch.tensor([1, 1, 0.75, 0.5, 0.025, 0, 0, 0]))


def test_direction_term_each_gate_regime():
    # One metre closer each: d <= 40 -> 0.1*1; d = 50 -> 0.1*0.75; d = 70 -> 0.1*0.25; d = 90 -> 0.
    out = _reward([31, 51, 71, 91], [30, 50, 70, 90])
    _close(out["r_dir"], [0.1, 0.075, 0.025, 0.0])
    _close(out["r_lazy"], [0, 0, 0, 0])
    # Moving away one metre: the direction term is negative in the same proportions; only the two
    # pursuers within 60 m are lazy (-0.005 each).
    out = _reward([29, 49, 69, 89], [30, 50, 70, 90])
    _close(out["r_dir"], [-0.1, -0.075, -0.025, 0.0])
    _close(out["r_lazy"], [-0.005, -0.005, 0, 0])
    _close(out["r_cap"], [0, 0, 0, 0])


def test_capture_share_hard_gate_and_full_participation():
    # d = [7, 20, 59, 61], closing speeds [5, 8, 0.6, 10] m/s.
    # c~ = [e^-0.35 + 0.5 + 1, e^-1 + 0.8, e^-2.95 + 0.06, 0 (61 m > 60 m, hard gate)]
    #    = [2.2046881, 1.1678794, 0.1123397, 0], sum 3.4849072
    # eta = [1, 1, 1, 0] -> rho = min(1, 3 / 2) = 1; r_cap = 10 * c~ / (sum + 1e-6)
    out = _reward([7.5, 20.8, 59.06, 62.0], [7, 20, 59, 61], capture=True, quality=0.5)
    _close(out["r_cap"], [6.3263878, 3.3512488, 0.3223606, 0.0])
    _close(out["rho"], 1.0)
    _close(out["r_qual"], [1.0, 1.0, 1.0, 1.0])  # 2 * q
    _close(out["r_dir"], [0.05, 0.08, 0.1 * 0.525 * 0.06, 0.1 * (80 - 61) / 40 * 1.0])
    terms = ("dir", "cap", "qual", "col", "imp", "lazy")
    assert torch.allclose(out["reward"], sum(out[f"r_{k}"] for k in terms))


def test_hard_gate_boundary_at_60m():
    # Only the 60.0 m pursuer enters the share (closing 1 m/s): c~ = e^-3 + 0.1 = 0.1497871;
    # the 60.01 m pursuer gets nothing although it closes at 10 m/s.
    out = _reward([60.1, 61.01, 200, 200], [60.0, 60.01, 200, 200], capture=True)
    _close(out["share"], [0.1497871 / (0.1497871 + 1e-6), 0, 0, 0])
    # eta = 1 of 4 -> rho = 1 / 2.
    _close(out["rho"], 0.5)


def test_participation_below_half():
    # closing speeds [5, 0.3, -1, 10]: eta = [1, 0 (0.3 <= 0.5), 0, 0 (beyond 60 m)] -> rho = 1/2
    # c~ = [2.2046881, e^-1 + 0.03 = 0.3978794, e^-2.95 = 0.0523397, 0], sum 2.6549072
    out = _reward([7.5, 20.03, 58.9, 62.0], [7, 20, 59, 61], capture=True)
    _close(out["rho"], 0.5)
    _close(out["r_cap"], [4.1520985, 0.7493280, 0.0985716, 0.0])
    _close(out["r_lazy"], [0, 0, -0.005, 0])


def test_dead_pursuer_excluded_from_team_counts():
    # N_t = 3; eta = [1, 0, 0] -> rho = 1 / 1.5; c~ = [2.2046881, e^-1 + 0.02, e^-2.95], sum 2.6449072
    out = _reward([7.5, 20.02, 58.9, 5.0], [7, 20, 59, 1.0], alive=(1, 1, 1, 0), capture=True, quality=1.0)
    _close(out["rho"], 2.0 / 3.0)
    _close(out["r_cap"], [5.5570626, 0.9776759, 0.1319257, 0.0])
    _close(out["reward"][..., 3:], [0.0])
    _close(out["r_qual"], [2.0, 2.0, 2.0, 0.0])


def test_no_gate_variant():
    # LOCAL-NO-GATE: g_dir = 1, c_hat = 1/N_t, rho = 1 (same inputs as the participation test).
    out = _reward([7.5, 20.03, 58.9, 62.0], [7, 20, 59, 61], capture=True, credit="no_gate")
    _close(out["r_dir"], [0.05, 0.003, -0.01, 0.1])
    _close(out["r_cap"], [2.5, 2.5, 2.5, 2.5])
    _close(out["rho"], 1.0)
    out = _reward(
        [7.5, 20.03, 58.9, 62.0], [7, 20, 59, 61], alive=(1, 0, 1, 1), capture=True, credit="no_gate"
    )
    _close(out["r_cap"], [10 / 3, 0.0, 10 / 3, 10 / 3])
    # Far pursuers keep the direction reward without the gate: 1 m closer at 200 m pays 0.1.
    out = _reward([201.0] * 4, [200.0] * 4, credit="no_gate")
    _close(out["r_dir"], [0.1] * 4)


def test_collision_and_impact_terms():
    out = _reward(
        [100] * 4,
        [100] * 4,
        obs=(1, 0, 0, 1),
        team=(0, 1, 0, 0),
        shield=(1, 0, 1, 0),
        impact=(0.5, 0.25, 0.0, 1.0),
    )
    _close(out["r_col"], [-2.0, -1.0, -1.0, -1.0])
    _close(out["r_imp"], [-0.5, -0.25, 0.0, -1.0])
    _close(out["reward"], [-2.5, -1.25, -1.0, -2.0])


def test_no_capture_means_no_capture_terms():
    out = _reward([7.5, 20.8, 59.06, 62.0], [7, 20, 59, 61], capture=False, quality=1.0)
    _close(out["r_cap"], [0, 0, 0, 0])
    _close(out["r_qual"], [0, 0, 0, 0])


def test_unknown_credit_mode_is_one_clear_error():
    with pytest.raises(ValueError, match="credit must be"):
        _reward([1] * 4, [1] * 4, credit="cgcaa")


def test_angular_gap_and_quality():
    pi = math.pi
    angles = torch.tensor(
        [[0, pi / 2, pi, 3 * pi / 2], [0.0, 0.1, 5.0, 5.0], [1.0, 2.0, 3.0, 4.0], [-0.1, 0.1, 0, 0]]
    )
    valid = torch.tensor([[1, 1, 1, 1], [1, 1, 0, 0], [0, 0, 1, 0], [1, 1, 0, 0]], dtype=torch.bool)
    gap = largest_angular_gap(angles, valid)
    assert torch.allclose(gap, torch.tensor([pi / 2, 2 * pi - 0.1, 2 * pi, 2 * pi - 0.2]), atol=1e-5)
    q = capture_quality(gap, torch.tensor([4, 4, 4, 1]))
    # Even spread -> 1; two close pursuers: 1 - (2pi - 0.1 - pi/2) / (2pi - pi/2) = 0.1 / (1.5 pi)
    assert torch.allclose(q, torch.tensor([1.0, 0.0212207, 0.0, 0.0]), atol=1e-5)
