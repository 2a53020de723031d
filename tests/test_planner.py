"""Planner tests against an independent heapq Dijkstra over the 26-connected free-voxel graph
without corner cutting (a step is an edge when every voxel of the box it spans is free)."""

from __future__ import annotations

import functools
import heapq
import itertools
import math
import warnings

import numpy as np
import pytest
import torch
from scipy import ndimage

import pursuit.world.planner as planner_module
from pursuit.world.planner import Planner, PlannerInputError
from pursuit.world.voxel_map import VoxelMap

VOXEL = 6.0
SQRT3_EDGE = math.sqrt(3) * VOXEL
STEPS = [s for s in itertools.product((-1, 0, 1), repeat=3) if s != (0, 0, 0)]


def random_map(seed: int, shape: tuple[int, int, int], density: float) -> VoxelMap:
    generator = torch.Generator().manual_seed(seed)
    return VoxelMap(torch.rand(*shape, generator=generator) < density, voxel_size=VOXEL)


def is_edge(occupied: np.ndarray, cell, step) -> bool:
    """Whether cell -> cell + step is a graph edge: every voxel of the box it spans is in bounds and free."""
    for d in itertools.product(*[sorted({0, s}) for s in step]):
        n = tuple(c + o for c, o in zip(cell, d))
        if not all(0 <= n[i] < occupied.shape[i] for i in range(3)) or occupied[n]:
            return False
    return True


_EDGES: dict = {}


def edge_table(occupied: np.ndarray) -> dict:
    """{step: bool [X, Y, Z]} of `is_edge` for every cell, computed once per map."""
    key = (occupied.shape, occupied.tobytes())
    if key not in _EDGES:
        cells = list(itertools.product(*map(range, occupied.shape)))
        _EDGES[key] = {
            step: np.array([is_edge(occupied, c, step) for c in cells]).reshape(occupied.shape)
            for step in STEPS
        }
    return _EDGES[key]


def dijkstra(occupied: np.ndarray, source: tuple[int, int, int]) -> np.ndarray:
    """Metric shortest-path lengths [X, Y, Z] from `source` (inf where unreachable)."""
    edges = edge_table(occupied)
    dist = np.full(occupied.shape, np.inf)
    dist[source] = 0.0
    heap = [(0.0, source)]
    while heap:
        d, (x, y, z) = heapq.heappop(heap)
        if d > dist[x, y, z]:
            continue
        for dx, dy, dz in STEPS:
            if edges[(dx, dy, dz)][x, y, z]:
                n = (x + dx, y + dy, z + dz)
                nd = d + VOXEL * math.sqrt(dx * dx + dy * dy + dz * dz)
                if nd < dist[n]:
                    dist[n] = nd
                    heapq.heappush(heap, (nd, n))
    return dist


def largest_component(occupied: np.ndarray) -> np.ndarray:
    labels, count = ndimage.label(~occupied, structure=np.ones((3, 3, 3)))
    sizes = np.bincount(labels.ravel())[1:]
    return labels == 1 + int(np.argmax(sizes))


def centres(cells) -> torch.Tensor:
    return (torch.as_tensor(np.asarray(cells), dtype=torch.float32) + 0.5) * VOXEL


@functools.lru_cache(maxsize=4)
def _rep_edge_lengths(planner: Planner, occupied_bytes: bytes, shape) -> np.ndarray:
    occupied = np.frombuffer(occupied_bytes, dtype=bool).reshape(shape)
    return _rep_edges(planner, occupied)


def rep_edge_lengths(planner: Planner, occupied: np.ndarray) -> np.ndarray:
    return _rep_edge_lengths(planner, occupied.tobytes(), occupied.shape)


def _rep_edges(planner: Planner, occupied: np.ndarray) -> np.ndarray:
    """Graph distance from every voxel to its 2x2x2 block's representative (inf if the block has
    none): one edge when the two share one, longer where corner cutting is forbidden."""
    shape = occupied.shape
    reps = np.stack(np.unravel_index(planner.rep_flat.numpy(), shape), -1)
    field = {tuple(r // 2): dijkstra(occupied, tuple(r)) for r in reps}
    out = np.full(shape, np.inf)
    for cell in itertools.product(*map(range, shape)):
        rep_field = field.get(tuple(np.array(cell) // 2))
        if rep_field is not None and not occupied[cell]:
            out[cell] = rep_field[cell]
    return out


MAPS = {"10x10x5": (3, (10, 10, 5), 0.22), "12x12x6": (7, (12, 12, 6), 0.15)}


@pytest.fixture(scope="module", params=list(MAPS))
def case(request, tmp_path_factory):
    seed, shape, density = MAPS[request.param]
    voxel_map = random_map(seed, shape, density)
    planner = Planner(voxel_map, cache_dir=tmp_path_factory.mktemp("planner-cache"))
    occupied = voxel_map.occupancy.numpy()
    rng = np.random.default_rng(seed)
    free = np.argwhere(~occupied)
    sources = free[rng.choice(len(free), size=min(40, len(free)), replace=False)]
    reference = {tuple(s): dijkstra(occupied, tuple(s)) for s in sources}
    return planner, occupied, largest_component(occupied), reference


@pytest.mark.parametrize("symmetric", [False, True])
def test_distances_against_dijkstra_within_documented_bound(case, symmetric):
    planner, occupied, component, reference = case
    edge = rep_edge_lengths(planner, occupied)
    free = np.argwhere(~occupied)
    worst_exact_case = 0.0
    for source, ref_field in reference.items():
        est = planner.distance(centres([source] * len(free)), centres(free), symmetric=symmetric).numpy()
        ref = ref_field[tuple(free.T)]
        inside = component[source] & component[tuple(free.T)]
        assert np.isinf(est[~inside]).all(), "pairs outside the largest component must be unreachable"
        err = np.abs(est[inside] - ref[inside])
        # Documented bound: the graph distance from dst to its block's representative (symmetric:
        # the smaller of that and src's), plus the stored distance's quantum (twice: the bound is
        # itself read off the table) and the fixed-point weights' 2e-4 relative rounding.
        slack = 2 * planner.distance_step_m + 2e-4 * ref[inside] + 1e-3
        bound = edge[tuple(free[inside].T)]
        if symmetric:
            bound = np.minimum(bound, edge[source])
        assert (err <= bound + slack).all()
        exact = bound == 0  # dst (or, symmetric, either end) is a representative: within 1 %
        relative = err[exact] / np.maximum(ref[inside][exact], 1e-9)
        worst_exact_case = max(worst_exact_case, float(relative.max(initial=0)))
        assert (err[exact] <= 0.01 * ref[inside][exact] + planner.distance_step_m).all()
    assert worst_exact_case < 0.01


def test_adjacent_pairs_are_exact(case):
    planner, occupied, component, _ = case
    cells = np.argwhere(component)
    src, dst = [], []
    for cell in cells[:200]:
        for step in STEPS[::3]:
            n = cell + step
            if (n >= 0).all() and (n < occupied.shape).all() and component[tuple(n)] \
                    and is_edge(occupied, tuple(cell), step):
                src.append(cell)
                dst.append(n)
    est = planner.distance(centres(src), centres(dst))
    expected = (
        VOXEL * torch.as_tensor(np.abs(np.array(src) - np.array(dst)).sum(-1), dtype=torch.float32).sqrt()
    )
    torch.testing.assert_close(est, expected)
    assert planner.distance(centres(src[:5]), centres(src[:5])).eq(0).all()


def test_following_direction_reaches_goal_on_free_voxels(case):
    planner, occupied, component, reference = case
    starts, goals, geodesic = [], [], []
    for source, ref_field in reference.items():
        if component[source]:
            for goal in np.argwhere(component)[::5]:
                starts.append(source)
                goals.append(goal)
                geodesic.append(ref_field[tuple(goal)])
    position = torch.as_tensor(np.array(starts))
    goal = torch.as_tensor(np.array(goals))
    steps = torch.tensor(STEPS)
    units = steps.float() / steps.float().norm(dim=-1, keepdim=True)
    length = torch.zeros(len(position))
    for _ in range(4 * sum(occupied.shape)):
        active = (position != goal).any(-1)
        if not active.any():
            break
        direction = planner.direction(centres(position), centres(goal))
        assert (direction[active].norm(dim=-1) - 1).abs().max() < 1e-4
        move = steps[(direction @ units.T).argmax(-1)] * active[:, None]
        before = planner.distance(centres(position), centres(goal))
        position = position + move
        step_length = VOXEL * move.abs().sum(-1).float().sqrt()
        length += step_length
        assert not occupied[tuple(position.T.numpy())].any(), "a walker entered an occupied voxel"
        # The default distance is a distance field in src: each step off the goal's neighbourhood
        # lowers it by the step's length (up to the stored quantum).
        after = planner.distance(centres(position), centres(goal))
        far = active & ((position - goal).abs().amax(-1) > 1)
        drop = (before - after)[far] - step_length[far]
        assert (drop.abs() <= planner.distance_step_m + 2e-4 * VOXEL * 2 + 1e-3).all()
    assert (position == goal).all(), "some walkers never reached their goal"
    geodesic = torch.tensor(geodesic, dtype=torch.float32)
    # The walk reaches dst's representative on a shortest path, then at most that detour back.
    detour = rep_edge_lengths(planner, occupied)[tuple(np.array(goals).T)]
    detour = torch.as_tensor(detour, dtype=torch.float32)
    assert (length <= geodesic * (1 + 2e-4) + 2 * detour + 1e-3).all()
    # Shorter only by the last, straight step from the representative, which may cut a corner.
    assert (length >= geodesic - detour - 1e-3).all()


def test_direction_near_goal_aims_at_the_goal_point_and_is_zero_on_it(case):
    planner, occupied, component, _ = case
    cell = np.argwhere(component)[0]
    src = centres([cell])
    dst = src + torch.tensor([[1.0, -2.0, 0.5]])
    torch.testing.assert_close(planner.direction(src, dst), (dst - src) / (dst - src).norm())
    assert planner.direction(src, src).eq(0).all()


def test_unreachable_pairs_give_inf_and_zero_direction(tmp_path):
    occupancy = torch.zeros(8, 6, 4, dtype=torch.bool)
    occupancy[5] = True  # a wall: x < 5 is the large component, x = 6..7 a small one
    occupancy[1, 1, 1] = True
    planner = Planner(VoxelMap(occupancy), cache_dir=tmp_path)
    free = centres([[0, 0, 0]])
    for other in ([7, 2, 2], [1, 1, 1], [5, 0, 0], [-1, 0, 0], [0, 6, 0], [0, 0, 40]):
        dst = centres([other])
        for a, b in ((free, dst), (dst, free)):
            assert torch.isinf(planner.distance(a, b)).all()
            assert planner.direction(a, b).eq(0).all()
    assert torch.isinf(planner.distance(centres([[6, 0, 0]]), centres([[7, 0, 0]]))).all()  # documented
    assert planner.distance(free, centres([[4, 5, 3]])).isfinite().all()


def test_long_corridor_falls_back_to_int32(tmp_path):
    # 170 voxels in a row: 1014 m, beyond the int16 fixed-point range (~980 m at 6 m voxels).
    planner = Planner(VoxelMap(torch.zeros(170, 1, 1, dtype=torch.bool)), cache_dir=tmp_path)
    far = planner.distance(centres([[0, 0, 0]]), centres([[169, 0, 0]]))
    assert abs(float(far) - 169 * VOXEL) <= SQRT3_EDGE + planner.distance_step_m
    torch.testing.assert_close(
        planner.direction(centres([[0, 0, 0]]), centres([[169, 0, 0]])), torch.tensor([[1.0, 0, 0]])
    )


def test_cache_is_written_and_reused_without_recomputing(tmp_path, monkeypatch):
    voxel_map = random_map(11, (10, 8, 4), 0.15)
    first = Planner(voxel_map, cache_dir=tmp_path)
    assert not first.loaded_from_cache and first.cache_path.is_file()
    assert voxel_map.content_hash() in first.cache_path.name

    def no_recompute(*args, **kwargs):
        raise AssertionError("the second planner recomputed instead of loading the cache")

    monkeypatch.setattr(planner_module, "build_tables", no_recompute)
    second = Planner(voxel_map, cache_dir=tmp_path)
    assert second.loaded_from_cache
    points = torch.rand(500, 3) * voxel_map.extent
    torch.testing.assert_close(
        second.distance(points, points.flip(0)), first.distance(points, points.flip(0))
    )
    torch.testing.assert_close(
        second.direction(points, points.flip(0)), first.direction(points, points.flip(0))
    )


@pytest.mark.parametrize("damage", ["garbage", "truncated", "other-map"])
def test_damaged_cache_is_recomputed_with_a_warning(tmp_path, damage):
    voxel_map = random_map(12, (8, 8, 4), 0.15)
    good = Planner(voxel_map, cache_dir=tmp_path)
    points = torch.rand(300, 3) * voxel_map.extent
    expected = good.distance(points, points.flip(0))
    path = good.cache_path
    if damage == "garbage":
        path.write_bytes(b"not a torch file at all")
    elif damage == "truncated":
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    else:
        other = Planner(random_map(13, (8, 8, 4), 0.15), cache_dir=tmp_path / "other")
        path.write_bytes(other.cache_path.read_bytes())
    with pytest.warns(RuntimeWarning, match="rebuilding"):
        again = Planner(voxel_map, cache_dir=tmp_path)
    assert not again.loaded_from_cache
    torch.testing.assert_close(again.distance(points, points.flip(0)), expected)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert Planner(voxel_map, cache_dir=tmp_path).loaded_from_cache  # the rewritten file is good


def test_euclidean_direction_is_the_normalised_difference(case):
    planner = case[0]
    src = torch.rand(64, 3) * 50
    dst = torch.rand(64, 3) * 50
    torch.testing.assert_close(
        planner.euclidean_direction(src, dst), (dst - src) / (dst - src).norm(dim=-1, keepdim=True)
    )
    assert planner.euclidean_direction(src, src).eq(0).all()


def test_any_leading_shape_and_bad_input(case):
    planner = case[0]
    src = torch.rand(5, 4, 3) * 40
    dst = torch.rand(5, 4, 3) * 40
    assert planner.direction(src, dst).shape == (5, 4, 3)
    assert planner.distance(src, dst).shape == (5, 4)
    torch.testing.assert_close(
        planner.distance(src, dst).reshape(-1), planner.distance(src.reshape(-1, 3), dst.reshape(-1, 3))
    )
    assert planner.distance(src[0, 0], dst[0, 0]).shape == ()
    assert planner.direction(src, dst[0, 0]).shape == (5, 4, 3)  # broadcasting
    nan = torch.full((2, 3), math.nan)
    assert not planner.distance(nan, dst[0, :2]).isfinite().any()  # NaN in, no crash, nothing finite out
    with pytest.raises(PlannerInputError, match=r"\[\.\.\., 3\]"):
        planner.distance(torch.zeros(4, 2), torch.zeros(4, 2))


@pytest.mark.parametrize("offset", [0.3, 1.2, 2.9])
def test_the_saturating_pull_is_tanh_of_the_offset_and_the_linear_one_is_proportional(tmp_path, offset):
    """In a straight open corridor, past a voxel's centre and `offset` m off the centre line, the
    leg's lateral part is tanh(offset / L) of its length under the saturating pull (length L),
    tanh((offset / L) ** p) with env.centring_power p, and
    k offset / sqrt(1 + (k offset)^2) under the linear one (gain k), toward the line."""
    free = VoxelMap(torch.zeros(24, 1, 1, dtype=torch.bool), voxel_size=VOXEL)  # one hop: +x
    planner = Planner(free, cache_dir=tmp_path)
    src = centres([[2, 0, 0]]) + torch.tensor([[1.0, offset, 0.0]])  # 1 m past the centre along +x
    dst = centres([[22, 0, 0]])
    for length in (2.0, 3.5):
        leg = planner.direction(src, dst, length=length)[0]
        assert float(leg[0]) > 0 and float(leg[2]) == pytest.approx(0.0, abs=1e-6)
        assert float(-leg[1]) == pytest.approx(math.tanh(offset / length), abs=1e-5)
    for gain in (1.0, 0.4):
        leg = planner.direction(src, dst, gain=gain)[0]
        assert float(-leg[1]) == pytest.approx(gain * offset / math.hypot(1.0, gain * offset), abs=1e-5)
    leg = planner.direction(src, dst, length=2.0, power=2.0)[0]  # env.centring_power
    assert float(-leg[1]) == pytest.approx(math.tanh((offset / 2.0) ** 2), abs=1e-5)
