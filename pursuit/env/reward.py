"""The reward of SPEC §6 (CGCA, and LOCAL-NO-GATE) as pure functions of tensors.

Nothing here reads the environment: the caller passes distances, event flags and the alive mask,
and gets back every term separately plus their sum, so tests can check each term by hand and the
environment can log which term drives learning. All per-agent tensors are [..., N] (any leading
batch shape); team-level tensors (capture flag, capture quality) are [...].
"""

from __future__ import annotations

import math
from dataclasses import fields

import torch

from pursuit.env.config import RewardConfig

# SPEC §6 thresholds (the paper's, tied to the 60 m sensing range; not tunable weights).
DIR_FULL = 40.0  # g_dir = 1 up to here
DIR_ZERO = 80.0  # g_dir falls linearly to 0 here
CONTRIB_RANGE = 60.0  # hard gate of the capture share and of participation / laziness
CLOSING_THRESHOLD = 0.5  # m/s of closing speed that counts as participating

TERMS = ("dir", "cap", "qual", "col", "imp", "lazy", "explore", "shape")


def direction_gate(distance: torch.Tensor) -> torch.Tensor:
    """g_dir(d): 1 for d <= 40, (80 - d) / 40 on (40, 80], 0 beyond 80."""
    return ((DIR_ZERO - distance) / (DIR_ZERO - DIR_FULL)).clamp(0.0, 1.0)


def largest_angular_gap(angles: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Largest gap [...] between consecutive valid bearings [..., K] on the circle (radians).

    With fewer than two valid bearings the gap is the whole circle, 2*pi."""
    two_pi = 2.0 * math.pi
    a = torch.remainder(angles, two_pi)
    # Invalid bearings sort to the end (value 2*pi + 1) and are ignored in the gaps.
    a = torch.where(valid, a, torch.full_like(a, two_pi + 1.0))
    s, _ = torch.sort(a, dim=-1)
    count = valid.sum(-1)
    k = angles.shape[-1]
    pos = torch.arange(k, device=angles.device)
    inner = s[..., 1:] - s[..., :-1]
    inner = torch.where(pos[1:] < count.unsqueeze(-1), inner, torch.zeros_like(inner))
    last = s.gather(-1, (count - 1).clamp(min=0).unsqueeze(-1)).squeeze(-1)
    wrap = s[..., 0] + two_pi - last
    gap = torch.maximum(inner.max(-1).values, wrap)
    return torch.where(count >= 2, gap, torch.full_like(gap, two_pi))


def capture_quality(gap: torch.Tensor, num_alive: torch.Tensor) -> torch.Tensor:
    """q = 1 - (gap - 2pi/N) / (2pi - 2pi/N), clipped to [0, 1] (SPEC §6 project choice).

    N is the number of alive pursuers; with N <= 1 no encirclement is possible and q = 0."""
    two_pi = 2.0 * math.pi
    n = num_alive.to(gap.dtype)
    even = two_pi / n.clamp(min=1.0)
    q = 1.0 - (gap - even) / (two_pi - even).clamp(min=1e-6)
    return torch.where(n >= 2, q.clamp(0.0, 1.0), torch.zeros_like(q))


def pursuit_reward(
    dist_prev: torch.Tensor,
    dist: torch.Tensor,
    alive: torch.Tensor,
    capture: torch.Tensor,
    quality: torch.Tensor,
    obstacle_hit: torch.Tensor,
    team_hit: torch.Tensor,
    shield: torch.Tensor,
    impact: torch.Tensor,
    explore_gain: torch.Tensor | None = None,
    *,
    dt: float,
    capture_radius: float,
    weights: RewardConfig,
    credit: str = "cgca",
) -> dict[str, torch.Tensor]:
    """Per-agent rewards of SPEC §6 and each signed term.

    Args:
        dist_prev, dist: d_i at t-1 and t (true state), [..., N].
        alive: pursuers alive at the start of the step (they make up N_t), bool [..., N].
        capture: team capture event this step, bool [...].
        quality: capture quality q in [0, 1], [...] (used only where ``capture``).
        obstacle_hit, team_hit, shield: event flags, bool [..., N].
        impact: kappa_i = impact speed / 8 m/s on a crash, else 0, [..., N].
        explore_gain: explored-space ratio pursuer i's own coverage added this step, [..., N]
            (the ``lambda_explore`` coverage term; None: zero).
        credit: "cgca" or "no_gate" (LOCAL-NO-GATE: g_dir = 1, c_hat = 1/N_t, rho = 1).

    Returns:
        dict with "reward" (sum of the terms, zero for pursuers not alive) and "r_<term>" for
        each term in ``TERMS``, all [..., N]; plus "rho" [...] and "share" (c_hat) [..., N]
        for diagnostics.
    """
    if credit not in ("cgca", "no_gate"):
        raise ValueError(f"credit must be 'cgca' or 'no_gate', got {credit!r}")
    w = weights
    alive_f = alive.to(dist.dtype)
    n_alive = alive_f.sum(-1)
    delta = dist_prev - dist
    closing = delta / dt
    near = (dist <= CONTRIB_RANGE) & alive
    cap_f = capture.to(dist.dtype).unsqueeze(-1)

    if credit == "cgca":
        gate = direction_gate(dist)
        raw = near.to(dist.dtype) * (
            w.alpha_p * torch.exp(-dist / w.d0)
            + w.alpha_v * closing.clamp(min=0.0)
            + w.alpha_r * (dist <= capture_radius).to(dist.dtype)
        )
        share = raw / (raw.sum(-1, keepdim=True) + w.eps)
        participating = (near & (closing > CLOSING_THRESHOLD)).to(dist.dtype).sum(-1)
        rho = (participating / (0.5 * n_alive).clamp(min=1e-6)).clamp(max=1.0)
    else:
        gate = torch.ones_like(dist)
        share = alive_f / n_alive.clamp(min=1.0).unsqueeze(-1)
        rho = torch.ones_like(n_alive)

    lazy = near & (closing <= 0.0)
    terms = {
        "r_dir": w.lambda_dir * gate * delta,
        "r_cap": w.lambda_cap * rho.unsqueeze(-1) * share * cap_f,
        "r_qual": w.lambda_qual * quality.unsqueeze(-1) * cap_f * torch.ones_like(dist),
        "r_col": -w.lambda_col
        * (obstacle_hit.to(dist.dtype) + team_hit.to(dist.dtype) + shield.to(dist.dtype)),
        "r_imp": -w.lambda_imp * impact,
        "r_lazy": -w.lambda_lazy * lazy.to(dist.dtype),
        "r_explore": w.lambda_explore * explore_gain if explore_gain is not None else torch.zeros_like(dist),
    }
    terms["r_shape"] = torch.zeros_like(dist)  # the env adds `potential_shaping` (not SPEC §6)
    # Pursuers not alive at the start of the step earn nothing (they are frozen wrecks).
    terms = {k: v * alive_f for k, v in terms.items()}
    total = sum(terms.values())
    return {"reward": total, **terms, "rho": rho, "share": share * alive_f}


def geodesic_potential(geodesic: torch.Tensor, alive: torch.Tensor, weight: float, per: str,
                       cap: float) -> torch.Tensor:
    """Phi [..., N] = -weight x the geodesic metres to the evader, ``per`` "own" (each pursuer's
    own distance) or "nearest" (the team's nearest alive pursuer's, the same for all). Distances
    are capped at ``cap`` (an unreachable evader reads it), so Phi is bounded."""
    d = geodesic.nan_to_num(nan=cap, posinf=cap).clamp(max=cap)
    if per == "nearest":
        nearest = torch.where(alive, d, torch.full_like(d, cap)).amin(-1, keepdim=True)
        d = nearest.expand_as(d)
    return -weight * d


def potential_shaping(phi_prev: torch.Tensor, phi: torch.Tensor, terminated: torch.Tensor,
                      alive: torch.Tensor, gamma: float) -> torch.Tensor:
    """F = gamma Phi(s') - Phi(s) per pursuer [..., N] (Ng, Harada and Russell 1999): a reward of
    this form leaves the optimal policy unchanged. Phi(s') is 0 where the episode terminated
    (capture or crash; a truncation keeps it, since the return is bootstrapped there), so an
    episode's discounted sum of F is gamma^T Phi(s_T) - Phi(s_0) with Phi(s_T) = 0 at a terminal
    state. Pursuers not alive at the start of the step get 0, as for every other term."""
    end = terminated.unsqueeze(-1)
    shaped = gamma * torch.where(end, torch.zeros_like(phi), phi) - phi_prev
    return shaped * alive.to(phi.dtype)


_WEIGHT_ROLES = {
    "lambda_dir": "direction term, per metre of closing (x g_dir under CGCA)",
    "lambda_cap": "team capture bonus, split by rho x c_hat",
    "lambda_qual": "capture quality q, paid at capture",
    "lambda_col": "per obstacle hit, teammate hit or shield event",
    "lambda_imp": "per unit of impact speed / 8 m/s at a crash",
    "lambda_lazy": "within 60 m and not closing",
    "lambda_explore": "coverage term, per unit of explored ratio a pursuer's coverage adds (0 in the env; "
    "pursuit-train sets 10)",
    "lambda_shape": "potential-based shaping, per geodesic metre to the evader (0: none; not SPEC §6)",
    "alpha_p": "contribution: proximity exp(-d / d0)",
    "alpha_v": "contribution: closing speed (m/s, positive part)",
    "alpha_r": "contribution: inside the capture radius",
    "d0": "proximity scale, m",
    "eps": "share denominator guard",
}


def weights_table(weights: RewardConfig | None = None) -> str:
    """The reward weights and their defaults as a Markdown table (docs/environment.md embeds it)."""
    weights = weights or RewardConfig()
    rows = ["| weight | default | role |", "|---|---|---|"]
    for f in fields(weights):
        rows.append(f"| `{f.name}` | {getattr(weights, f.name):g} | {_WEIGHT_ROLES[f.name]} |")
    return "\n".join(rows)
