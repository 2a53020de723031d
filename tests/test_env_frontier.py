"""Exploration cells, explored-space ratio and frontier goals, against brute-force references."""

import functools
import itertools
import math

import pytest
import torch

from pursuit.env import frontier
from pursuit.env.tables import MapTables
from pursuit.world.maps import load_map


@functools.cache
def _tables():
    m = load_map("tiny")
    return m, MapTables(m, visibility_range=60.0, cell_voxels=3, goal_cell_voxels=6)


def _free_points(m, n, seed):
    free = (~m.occupancy).nonzero()
    pick = free[torch.randint(len(free), (n,), generator=torch.Generator().manual_seed(seed))]
    return (pick.float() + 0.5) * m.voxel_size


def test_explored_ratio_matches_brute_force():
    m, t = _tables()
    pos = _free_points(m, 12, seed=1).reshape(3, 4, 3)
    alive = torch.tensor([[1, 1, 1, 1], [1, 0, 0, 0], [0, 1, 0, 1]], dtype=torch.bool)
    words = frontier.mark_explored(t, torch.zeros(3, t.num_words, dtype=torch.long), pos, alive)
    # Reference: a free voxel counts when its 3x3x3-voxel cell's centre (mean of the cell's voxel
    # centres) lies within 60 m of the centre of an alive pursuer's voxel.
    voxels = torch.stack(torch.meshgrid(*[torch.arange(s) for s in m.shape], indexing="ij"), -1).reshape(
        -1, 3
    )
    cell_key = [tuple(c) for c in (voxels // 3).tolist()]
    centres = (voxels.double() + 0.5) * m.voxel_size
    sums, counts = {}, {}
    for key, c in zip(cell_key, centres):
        sums[key] = sums.get(key, 0) + c
        counts[key] = counts.get(key, 0) + 1
    cell_centre = torch.stack([sums[k] / counts[k] for k in cell_key])  # per voxel
    free = ~m.occupancy.reshape(-1)
    pursuer_centres = (torch.floor(pos / m.voxel_size).double() + 0.5) * m.voxel_size
    for e in range(3):
        p = pursuer_centres[e][alive[e]]
        near = (
            (torch.cdist(cell_centre, p) <= 60.0).any(-1)
            if len(p)
            else torch.zeros(len(free), dtype=torch.bool)
        )
        expected = float((near & free).sum()) / float(free.sum())
        assert math.isclose(float(t.explored_ratio(words[e])), expected, abs_tol=1e-5)
    assert float(t.explored_ratio(torch.zeros(t.num_words, dtype=torch.long))) == 0.0
    assert math.isclose(
        float(t.explored_ratio(torch.full((t.num_words,), -1, dtype=torch.long))), 1.0, abs_tol=1e-5
    )


def test_or_reduce_is_bitwise_or():
    x = torch.randint(-(2**62), 2**62, (5, 3, 7), generator=torch.Generator().manual_seed(0))
    for dim in range(3):
        expected = functools.reduce(torch.bitwise_or, x.unbind(dim))
        assert torch.equal(frontier.or_reduce(x, dim), expected)


def test_goals_are_unexplored_and_spread_by_angle():
    m, t = _tables()
    start = _free_points(m, 5, seed=3)
    offsets = torch.tensor([[1.0, 1.0, 0.0], [1.0, -1.0, 0.0], [-1.0, 1.0, 0.0], [-1.0, -1.0, 0.0]])
    pos = start.unsqueeze(1) + offsets  # 5 sub-envs, the team together at each start
    alive = torch.ones(5, 4, dtype=torch.bool)
    explored = torch.zeros(5, t.num_words, dtype=torch.long)
    min_angle = math.radians(45.0)
    goals = frontier.pick_goals(t, pos, alive, explored, min_angle=min_angle)
    assert goals.shape == (5, 4) and ((goals >= 0) & (goals < t.num_goals)).all()
    # Nothing explored: pursuer 0 takes its nearest goal point (no teammate picked before it).
    d0 = (t.goal_points - pos[:, :1]).norm(dim=-1)
    assert torch.allclose(d0.gather(1, goals[:, :1]).squeeze(1), d0.min(-1).values)
    # Goal bearings of the team differ pairwise by at least min_angle whenever some candidate
    # satisfied it (checked here: the tiny map has goal points in every direction from the centre).
    rel = t.goal_points[goals] - pos
    bearing = torch.atan2(rel[..., 1], rel[..., 0])
    for e in range(5):
        for i in range(4):
            other = (bearing[e, :i] - bearing[e, i]).abs()
            other = torch.minimum(other, 2 * math.pi - other)
            rel_all = t.goal_points - pos[e, i]
            b_all = torch.atan2(rel_all[:, 1], rel_all[:, 0])
            gaps = (b_all.unsqueeze(-1) - bearing[e, :i]).abs()
            feasible = (torch.minimum(gaps, 2 * math.pi - gaps) >= min_angle).all(-1).any() if i else True
            if feasible:
                assert (other >= min_angle - 1e-5).all(), (e, i, other)


def test_goals_skip_explored_cells_until_all_are_explored():
    m, t = _tables()
    pos = _free_points(m, 4, seed=5).reshape(1, 4, 3)
    alive = torch.ones(1, 4, dtype=torch.bool)
    explored = frontier.mark_explored(t, torch.zeros(1, t.num_words, dtype=torch.long), pos, alive)
    unexplored = t.goal_unexplored(explored)[0]
    goals = frontier.assign_goals(t, pos, alive, explored, min_angle=0.5)
    if unexplored.any():
        assert unexplored[goals[0]].all()
    everything = torch.full_like(explored, -1)
    goals = frontier.assign_goals(t, pos, alive, everything, min_angle=0.5)
    assert ((goals >= 0) & (goals < t.num_goals)).all()


def test_goals_due_on_period_or_reach():
    m, t = _tables()
    goal_cell = torch.zeros(3, 4, dtype=torch.long)
    goal = t.goal_points[0]
    far = goal + torch.tensor([40.0, 0.0, 0.0])
    pos = far.expand(3, 4, 3).clone()
    pos[1, 2] = goal + 1.0  # pursuer 2 of env 1 has reached its goal
    alive = torch.ones(3, 4, dtype=torch.bool)
    step = torch.tensor([7, 7, 50])
    due = frontier.goals_due(t, pos, alive, goal_cell, step, period=50, reach=12.0)
    assert due.tolist() == [False, True, True]
    alive[1, 2] = False  # a wreck reaching its goal does not count
    assert frontier.goals_due(t, pos, alive, goal_cell, step, period=50, reach=12.0).tolist() == [
        False,
        False,
        True,
    ]


def test_assign_goals_hands_the_picked_goals_out_by_least_total_distance():
    """assign_goals keeps pick_goals' set of goals and matches them to the pursuers with the least
    total distance, checked against all 24 assignments enumerated in Python."""
    m, t = _tables()
    start = _free_points(m, 6, seed=11)
    offsets = torch.tensor([[4.0, 4.0, 0.0], [4.0, -4.0, 0.0], [-4.0, 4.0, 0.0], [-4.0, -4.0, 0.0]])
    pos = start.unsqueeze(1) + offsets
    alive = torch.ones(6, 4, dtype=torch.bool)
    alive[5, 2] = False
    explored = torch.zeros(6, t.num_words, dtype=torch.long)
    picked = frontier.pick_goals(t, pos, alive, explored, min_angle=math.radians(45.0))
    goals = frontier.assign_goals(t, pos, alive, explored, min_angle=math.radians(45.0))
    for e in range(6):
        assert sorted(goals[e].tolist()) == sorted(picked[e].tolist())

        def cost(order, e=e):
            legs = [(t.goal_points[g] - pos[e, i]).norm() for i, g in enumerate(order) if alive[e, i]]
            return float(sum(legs))

        best = min(cost(p) for p in itertools.permutations(picked[e].tolist()))
        assert cost(goals[e].tolist()) == pytest.approx(best, rel=1e-5)


def test_matched_goals_do_not_cross_the_formation():
    """Two pursuers side by side and two goals on their sides: whichever order they were picked
    in, each pursuer is sent to the goal on its own side (their straight legs do not cross)."""
    where = {7: 100.0, 3: -100.0}  # goal cell -> x of its goal point: 7 in the east, 3 in the west
    pursuers = [-1.0, 1.0]  # pursuer 0 west, pursuer 1 east
    alive = torch.ones(1, 2, dtype=torch.bool)
    for order in ([7, 3], [3, 7]):
        d = torch.tensor([[[abs(p - where[g]) for g in order] for p in pursuers]])
        assert frontier.match_goals(d, torch.tensor([order]), alive).tolist() == [[3, 7]]
