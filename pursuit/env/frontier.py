"""Exploration bookkeeping and frontier goals (SPEC §5).

The explored mask is the bit-packed cell mask of `tables.py`. Frontier goals are the goal points
of unexplored goal cells, spread over the team by farthest-point sampling with angular suppression.
"""

from __future__ import annotations

import itertools
import math

import torch

from pursuit.env.tables import MapTables, rows_at


def or_reduce(x: torch.Tensor, dim: int) -> torch.Tensor:
    """Bitwise OR over one dimension by halving (log2 of its size in tensor ops)."""
    x = x.movedim(dim, 0)
    while x.shape[0] > 1:
        half = x.shape[0] // 2
        head = x[:half] | x[half : 2 * half]
        x = torch.cat((head, x[2 * half :])) if x.shape[0] % 2 else head
    return x[0]


def cover_rows(tables: MapTables, pos: torch.Tensor, alive: torch.Tensor) -> torch.Tensor:
    """Coverage words [E, N, W] of each pursuer's voxel (zero for pursuers not alive)."""
    rows = tables.cover_words(pos)
    return torch.where(alive.unsqueeze(-1), rows, torch.zeros_like(rows))


def add_coverage(explored: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
    """Explored words [E, W] with the pursuers' coverage ``rows`` [E, N, W] (``cover_rows``) added."""
    return explored | or_reduce(rows, -2)


def mark_explored(tables: MapTables, explored: torch.Tensor, pos: torch.Tensor, alive: torch.Tensor):
    """Explored words [E, W] with every cell within range of an alive pursuer's voxel added."""
    return add_coverage(explored, cover_rows(tables, pos, alive))


def own_coverage_gain(tables: MapTables, explored: torch.Tensor, ratio: torch.Tensor,
                      rows: torch.Tensor) -> torch.Tensor:
    """Explored ratio [E, N] that each pursuer's coverage ``rows`` [E, N, W] alone adds to the masks
    ``explored`` [E, W] of ratio ``ratio`` [E] (overlaps count for each pursuer that adds them)."""
    return tables.explored_ratio(explored.unsqueeze(-2) | rows) - ratio.unsqueeze(-1)


def goals_due(tables: MapTables, pos, alive, goal_cell, step, *, period: int, reach: float) -> torch.Tensor:
    """Sub-envs [E] whose frontier goals are reassigned now: every ``period`` steps, or when an
    alive pursuer has come within ``reach`` metres of its goal."""
    goal = rows_at(tables.goal_points, goal_cell)
    reached = (((pos - goal).norm(dim=-1) < reach) & alive).any(-1)
    return reached | (step % period == 0)


def assign_goals(
    tables: MapTables,
    pos: torch.Tensor,
    alive: torch.Tensor,
    explored: torch.Tensor,
    *,
    min_angle: float,
    spread_cap: float = 120.0,
) -> torch.Tensor:
    """Frontier goal cells [n, N] (indices into ``tables.goal_points``) for the given sub-envs:
    the goals of :func:`pick_goals`, handed out by :func:`match_goals`."""
    goals = pick_goals(tables, pos, alive, explored, min_angle=min_angle, spread_cap=spread_cap)
    # [n, pursuer, slot]
    dist = (rows_at(tables.goal_points, goals).unsqueeze(-3) - pos.unsqueeze(-2)).norm(dim=-1)
    return match_goals(dist, goals, alive)


def pick_goals(
    tables: MapTables,
    pos: torch.Tensor,
    alive: torch.Tensor,
    explored: torch.Tensor,
    *,
    min_angle: float,
    spread_cap: float = 120.0,
) -> torch.Tensor:
    """N spread frontier goal cells [n, N], in the order the pursuers picked them.

    Candidates are the goal cells whose goal point is still unexplored (all goal cells once
    everything is explored). Pursuers pick in index order; pursuer i scores candidate c
    as min(distance from c to the goals already picked, ``spread_cap``) - distance(p_i, c), i.e.
    farthest-point sampling pulled toward the picker (project choice), and drops candidates whose
    bearing from p_i is within ``min_angle`` of an alive teammate's goal bearing, unless that
    leaves none.
    """
    n, num_agents = pos.shape[0], pos.shape[1]
    cand = tables.goal_unexplored(explored)
    cand = cand | ~cand.any(-1, keepdim=True)
    pts = tables.goal_points  # [G, 3]
    rel = pts - pos.unsqueeze(-2)  # [n, N, G, 3]
    dist = rel.norm(dim=-1)
    flat = rel[..., :2]
    heading = flat / flat.norm(dim=-1, keepdim=True).clamp(min=1e-6)  # horizontal goal bearings
    cos_min = math.cos(min_angle)
    neg_inf = float("-inf")
    spread = torch.full((n, pts.shape[0]), spread_cap, device=pos.device)
    picked_heading = torch.zeros(n, num_agents, 2, device=pos.device)
    picked = torch.zeros(n, 1, num_agents, dtype=torch.bool, device=pos.device)
    goals = torch.zeros(n, num_agents, dtype=torch.long, device=pos.device)
    # A loop over the N = 4 agents is inherent to sequential farthest-point sampling: each pick
    # depends on the previous ones. Every iteration is batched over all sub-envs and candidates.
    for i in range(num_agents):
        score = torch.where(cand, spread - dist[:, i], neg_inf)
        # Bearings closer than min_angle to a teammate's goal bearing: cos of the angle > cos_min.
        h = heading[:, i].unsqueeze(-2)  # [n, G, 1, 2]; a tiny bmm is slower than this on a CPU
        cos = h[..., 0] * picked_heading[:, None, :, 0] + h[..., 1] * picked_heading[:, None, :, 1]
        kept = torch.where(((cos > cos_min) & picked).any(-1), neg_inf, score)
        use_kept = torch.isfinite(kept.amax(-1))
        choice = torch.where(use_kept, kept.argmax(-1), score.argmax(-1))
        goals[:, i] = choice
        picked_heading[:, i] = heading[:, i].gather(1, choice.view(n, 1, 1).expand(n, 1, 2)).squeeze(1)
        picked[:, 0, i] = alive[:, i]
        to_pick = (pts - pts[choice].unsqueeze(-2)).norm(dim=-1)
        spread = torch.where(alive[:, i : i + 1], torch.minimum(spread, to_pick), spread)
    return goals


def match_goals(dist: torch.Tensor, goals: torch.Tensor, alive: torch.Tensor) -> torch.Tensor:
    """The goals [n, N] handed out again by the assignment of least total distance, where
    ``dist[e, i, j]`` is pursuer i's distance to goal j of sub-env e.

    Pursuers start in a tight formation and pick in index order, so pursuer 0's goal may lie
    behind pursuer 3: their legs cross within a few metres of the start, and a team that cannot
    see itself (the 50-D profile) collides there. A least-total-distance assignment has no two
    straight legs crossing (project choice; measured in docs/environment.md). N! = 24
    permutations for 4 pursuers, all scored at once.
    """
    num_agents = goals.shape[1]
    perms = torch.tensor(list(itertools.permutations(range(num_agents))), device=goals.device)  # [P, N]
    to_goal = dist * alive.unsqueeze(-1).to(dist.dtype)  # a wreck's leg costs nothing
    agent = torch.arange(num_agents, device=goals.device)
    cost = to_goal[:, agent, perms].sum(-1)  # [n, P]
    best = perms[cost.argmin(-1)]  # [n, N]: pursuer i takes slot best[i]
    return goals.gather(-1, best)
