"""Tests of `pursuit.world.sensing` against independent references written here: analytic plane
distances, a fine ray march, and brute-force segment-box tests."""

import math

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from pursuit.world.sensing import Sensing, SensingError
from pursuit.world.sensing_lidar import ray_directions
from pursuit.world.voxel_map import NEIGHBOUR_OFFSETS, VoxelMap

VS = 6.0
RANGE = 30.0
MARCH_STEP = 0.01  # metres between the reference ray-march samples


def body_rays(yaw: torch.Tensor) -> torch.Tensor:
    """[N, 26, 3] world directions, written independently of the module."""
    unit = NEIGHBOUR_OFFSETS.double() / NEIGHBOUR_OFFSETS.double().norm(dim=-1, keepdim=True)
    rot = torch.zeros(len(yaw), 3, 3, dtype=torch.float64)
    rot[:, 0, 0], rot[:, 0, 1] = torch.cos(yaw), -torch.sin(yaw)
    rot[:, 1, 0], rot[:, 1, 1] = torch.sin(yaw), torch.cos(yaw)
    rot[:, 2, 2] = 1.0
    return torch.einsum("nij,rj->nri", rot, unit)


def march(occ: torch.Tensor, pos: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """Reference ranges [N, 26] in metres: the first sample, every MARCH_STEP, in an occupied voxel
    or outside the world (exact to within one step)."""
    shape = torch.tensor(occ.shape)
    t = torch.arange(0.0, RANGE + MARCH_STEP, MARCH_STEP, dtype=torch.float64)
    out = []
    for p, d in zip(pos.double().split(8), body_rays(yaw.double()).split(8)):
        pts = p[:, None, None, :] + t[None, None, :, None] * d[:, :, None, :]
        idx = torch.floor(pts / VS).long()
        outside = ((idx < 0) | (idx >= shape)).any(-1)
        idx = torch.minimum(idx.clamp(min=0), shape - 1)
        blocked = outside | occ[idx[..., 0], idx[..., 1], idx[..., 2]]
        first = torch.where(blocked.any(-1), blocked.double().argmax(-1), len(t) - 1)
        out.append(t[first].clamp(max=RANGE))
    return torch.cat(out)


def free_points(occ: torch.Tensor, n: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    free = (~occ).nonzero()
    return (free[torch.randint(len(free), (n,), generator=g)] + torch.rand(n, 3, generator=g)) * VS


def segment_hits_box(a, b, lo, hi):
    """bool [N]: does segment a-b [N, 3] meet any closed box [M, 3] (slab test, float64)?"""
    d = (b - a)[:, None]
    with torch.no_grad():
        t1 = (lo[None] - a[:, None]) / d
        t2 = (hi[None] - a[:, None]) / d
    inside = (a[:, None] >= lo[None]) & (a[:, None] <= hi[None])
    t_in = torch.where(d == 0, torch.where(inside, -math.inf, math.inf), torch.minimum(t1, t2)).amax(-1)
    t_out = torch.where(d == 0, torch.where(inside, math.inf, -math.inf), torch.maximum(t1, t2)).amin(-1)
    return ((t_in <= t_out) & (t_out >= 0) & (t_in <= 1)).any(-1)


def boxes(occ: torch.Tensor, grow: float = 0.0):
    idx = occ.nonzero().double()
    return idx * VS - grow, (idx + 1) * VS + grow


@pytest.fixture(scope="module")
def random_map():
    g = torch.Generator().manual_seed(3)
    return VoxelMap(torch.rand(14, 13, 6, generator=g) < 0.15)


@pytest.fixture(scope="module")
def random_sensing(random_map):
    return Sensing(random_map, visibility_range=40.0)


@pytest.fixture(scope="module")
def column_map():
    g = torch.Generator().manual_seed(4)
    heights = (torch.rand(14, 14, generator=g) ** 2 * 6).long() * (torch.rand(14, 14, generator=g) < 0.4)
    return VoxelMap(torch.arange(6)[None, None, :] < heights[..., None])


def test_ray_directions_follow_neighbour_offsets():
    unit = NEIGHBOUR_OFFSETS.double() / NEIGHBOUR_OFFSETS.double().norm(dim=-1, keepdim=True)
    assert torch.allclose(ray_directions(torch.tensor(0.0, dtype=torch.float64)), unit)
    turned = ray_directions(torch.tensor(math.pi / 2, dtype=torch.float64))
    assert torch.allclose(turned, torch.stack([-unit[:, 1], unit[:, 0], unit[:, 2]], -1), atol=1e-12)
    assert torch.allclose(
        ray_directions(torch.tensor([0.3, -2.0])), body_rays(torch.tensor([0.3, -2.0])).float()
    )


def plane_ranges(pos, yaw, planes):
    """Analytic ranges [N, 26] to the nearest of axis-aligned planes [(axis, coordinate)]."""
    d = body_rays(yaw)
    best = torch.full(d.shape[:2], RANGE, dtype=torch.float64)
    for axis, coord in planes:
        t = (coord - pos[:, None, axis]) / d[..., axis]
        best = torch.where((t > 0) & torch.isfinite(t), torch.minimum(best, t), best)
    return best


def test_wall_reads_exact_distance_on_every_ray():
    occ = torch.zeros(16, 8, 6, dtype=torch.bool)
    occ[10] = True  # a wall filling the plane x in [60, 66)
    sensing = Sensing(VoxelMap(occ))
    gaps = torch.tensor([0.5, 1.0, 2.9, 3.1, 5.5, 8.0, 13.0, 20.0, 29.0], dtype=torch.float64)
    yaws = torch.tensor([0.0, 0.3, -0.5, math.pi / 8, 2.9, -3.0], dtype=torch.float64)
    g = torch.Generator().manual_seed(0)
    gap, yaw = (x.reshape(-1) for x in torch.meshgrid(gaps, yaws, indexing="ij"))
    pos = torch.stack(
        [60.0 - gap, 18 + 12 * torch.rand(len(gap), generator=g), 3 + 30 * torch.rand(len(gap), generator=g)],
        -1,
    )
    pos, yaw = pos.float().double(), yaw.float().double()  # the reference sees the float32 inputs
    planes = [(0, 0.0), (0, 60.0), (1, 0.0), (1, 48.0), (2, 0.0), (2, 36.0)]
    expected = plane_ranges(pos, yaw, planes) / RANGE
    got = sensing.lidar(pos.float(), yaw.float()).double()
    # The body ray +x (or -x when the sensor looks away) faces the wall.
    ahead, behind = NEIGHBOUR_OFFSETS.tolist().index([1, 0, 0]), NEIGHBOUR_OFFSETS.tolist().index([-1, 0, 0])
    facing = torch.where(torch.cos(yaw) > 0, ahead, behind)
    slant = (gap / torch.cos(yaw).abs()).clamp(max=RANGE) / RANGE
    assert torch.allclose(got.gather(1, facing[:, None])[:, 0], slant, atol=1e-5)
    # Every other ray too, except rays glancing off the wall (|d_x| < 0.6) beyond the sensor's 3x3x3
    # block from a voxel next to the wall: there the sub-cell centre's ray meets the wall inside the
    # block, so the far table holds another plane (the documented approximation).
    glancing = (body_rays(yaw)[..., 0].abs() < 0.6) & (gap > 2)[:, None] & (gap < 6)[:, None]
    assert torch.allclose(got[~glancing], expected[~glancing], atol=1e-5)
    assert torch.isclose(got[glancing], expected[glancing], atol=1e-5).double().mean() > 0.8


def test_open_box_reads_border_or_cap():
    occ = torch.zeros(10, 9, 5, dtype=torch.bool)
    sensing = Sensing(VoxelMap(occ))
    g = torch.Generator().manual_seed(1)
    pos = torch.rand(200, 3, generator=g, dtype=torch.float64) * torch.tensor([60.0, 54.0, 30.0])
    yaw = (torch.rand(200, generator=g, dtype=torch.float64) - 0.5) * 20
    pos, yaw = pos.float().double(), yaw.float().double()  # the reference sees the float32 inputs
    planes = [(0, 0.0), (0, 60.0), (1, 0.0), (1, 54.0), (2, 0.0), (2, 30.0)]
    expected = plane_ranges(pos, yaw, planes) / RANGE
    assert torch.allclose(sensing.lidar(pos.float(), yaw.float()).double(), expected, atol=1e-5)


@pytest.mark.parametrize("which", ["random_map", "column_map"])
def test_lidar_against_fine_ray_march(which, request):
    voxel_map = request.getfixturevalue(which)
    sensing = Sensing(voxel_map, visibility_range=40.0)
    pos = free_points(voxel_map.occupancy, 160, seed=5)
    yaw = (torch.rand(160, generator=torch.Generator().manual_seed(6)) - 0.5) * 14
    ref = march(voxel_map.occupancy, pos, yaw)
    got = sensing.lidar(pos, yaw).double() * RANGE
    tol = MARCH_STEP + 1e-3
    err = (got - ref).abs()
    # Exact below one voxel (the 3x3x3 block around the sensor is tested exactly) ...
    near = ref < VS - tol
    assert near.sum() > 300
    assert err[near].max() <= tol
    # ... so no far ray reads a near obstacle, and the shield decision (< 3 m) never differs.
    assert (got[~near] >= VS - 2 * tol).all()
    decided = (ref.amin(-1) - 3.0).abs() > tol
    assert torch.equal((got.amin(-1) < 3.0)[decided], (ref.amin(-1) < 3.0)[decided])
    # Beyond the block the documented approximation: most rays exact, a bounded mean error.
    assert (err < 0.05).double().mean() >= 0.85
    assert err.mean() <= 1.0


def test_inside_obstacle_or_outside_world_reads_zero(random_map, random_sensing):
    occupied = random_map.occupancy.nonzero()[:5].double() * VS + 2.0
    outside = torch.tensor([[-1.0, 5.0, 5.0], [5.0, 5.0, 200.0], [1e4, 0.0, 0.0]], dtype=torch.float64)
    out = random_sensing.lidar(torch.cat([occupied, outside]).float(), torch.zeros(8))
    assert torch.equal(out, torch.zeros(8, 26))


def test_batching_keeps_leading_shape(random_map, random_sensing):
    pos = free_points(random_map.occupancy, 24, seed=7).reshape(2, 3, 4, 3)
    yaw = torch.linspace(-4, 4, 24).reshape(2, 3, 4)
    out = random_sensing.lidar(pos, yaw)
    assert out.shape == (2, 3, 4, 26) and out.dtype == torch.float32
    flat = random_sensing.lidar(pos.reshape(-1, 3), yaw.reshape(-1))
    assert torch.equal(out.reshape(-1, 26), flat)
    assert torch.allclose(random_sensing.lidar(pos[0, 0, 0], yaw[0, 0, 0]), flat[0], atol=1e-6)
    seen = random_sensing.line_of_sight(pos, pos.flip(0))
    assert seen.shape == (2, 3, 4) and seen.dtype == torch.bool
    assert torch.equal(
        seen.reshape(-1), random_sensing.line_of_sight(pos.reshape(-1, 3), pos.flip(0).reshape(-1, 3))
    )


def test_bad_input_gives_one_clear_error(random_map, random_sensing):
    with pytest.raises(SensingError, match=r"\[\.\.\., 3\]"):
        random_sensing.lidar(torch.zeros(4, 2), torch.zeros(4))
    with pytest.raises(SensingError, match="yaw must have shape"):
        random_sensing.lidar(torch.zeros(4, 3), torch.zeros(5))
    with pytest.raises(SensingError, match="positive"):
        Sensing(random_map, lidar_range=0.0)
    assert issubclass(SensingError, ValueError)


@given(
    x=st.floats(0.0, 83.9),
    y=st.floats(0.0, 77.9),
    z=st.floats(0.0, 35.9),
    yaw=st.floats(-20.0, 20.0),
)
def test_lidar_properties(random_sensing, x, y, z, yaw):
    pos = torch.tensor([x, y, z], dtype=torch.float64)
    out = random_sensing.lidar(pos, torch.tensor(yaw, dtype=torch.float64))
    assert ((out >= 0) & (out <= 1)).all()
    turned = random_sensing.lidar(pos, torch.tensor(yaw + 2 * math.pi, dtype=torch.float64))
    assert torch.allclose(out, turned, atol=1e-6)


def test_quarter_turn_of_world_and_sensor_keeps_readings(column_map):
    occ = column_map.occupancy
    nx, ny, _ = occ.shape
    # Turn the world by +90 degrees about z: (x, y) -> (ny * VS - y, x).
    turned_occ = torch.zeros(ny, nx, occ.shape[2], dtype=torch.bool)
    i, j = torch.meshgrid(torch.arange(nx), torch.arange(ny), indexing="ij")
    turned_occ[ny - 1 - j, i] = occ[i, j]
    turned = Sensing(VoxelMap(turned_occ), visibility_range=40.0)
    base = Sensing(column_map, visibility_range=40.0)
    pos = free_points(occ, 100, seed=8).double()
    yaw = torch.rand(100, generator=torch.Generator().manual_seed(9), dtype=torch.float64) * 6
    turned_pos = torch.stack([ny * VS - pos[:, 1], pos[:, 0], pos[:, 2]], -1)
    a, b = base.lidar(pos, yaw), turned.lidar(turned_pos, yaw + math.pi / 2)
    assert (a - b).abs().max() < 1e-6
    other = free_points(occ, 100, seed=10).double()
    turned_other = torch.stack([ny * VS - other[:, 1], other[:, 0], other[:, 2]], -1)
    assert torch.equal(base.line_of_sight(pos, other), turned.line_of_sight(turned_pos, turned_other))


def test_line_of_sight_hand_cases():
    occ = torch.zeros(20, 6, 4, dtype=torch.bool)
    occ[10, :, :] = True  # a wall across x in [60, 66)
    occ[3, 3, 1] = True
    sensing = Sensing(VoxelMap(occ))
    cases = [
        ([9.0, 9.0, 9.0], [39.0, 9.0, 9.0], True),  # open space, 30 m
        ([9.0, 9.0, 9.0], [9.0, 9.0, 9.0], True),  # the same point
        ([51.0, 9.0, 9.0], [75.0, 9.0, 9.0], False),  # the wall between
        ([9.0, 33.0, 9.0], [33.0, 33.0, 15.0], True),  # beside the single block
        ([9.0, 21.0, 9.0], [33.0, 21.0, 9.0], False),  # through the single block at (3, 3, 1)
        ([3.0, 3.0, 3.0], [59.0, 3.0, 3.0], True),  # 56 m in open space: in range
        ([3.0, 3.0, 3.0], [57.0, 30.0, 3.0], False),  # 60.4 m: beyond visibility_range
        ([3.0, 3.0, 3.0], [58.0, 30.0, 20.0], False),  # 63.6 m
        ([15.0, 21.0, 9.0], [21.0, 27.0, 9.0], False),  # touching the block's edge counts (closed boxes)
        ([21.0, 21.0, 9.0], [30.0, 9.0, 9.0], False),  # one end inside an occupied voxel
        ([-1.0, 9.0, 9.0], [9.0, 9.0, 9.0], False),  # one end outside the world
    ]
    a = torch.tensor([c[0] for c in cases])
    b = torch.tensor([c[1] for c in cases])
    expected = torch.tensor([c[2] for c in cases])
    assert torch.equal(sensing.line_of_sight(a, b), expected)
    assert torch.equal(sensing.line_of_sight(b, a), expected)


def random_pairs(occ, n, seed, max_dist):
    a = free_points(occ, 8 * n, seed).double()
    b = free_points(occ, 8 * n, seed + 1).double()
    keep = (a - b).norm(dim=-1) <= max_dist
    return a[keep][:n], b[keep][:n]


def test_line_of_sight_equals_centre_segment_test(random_map, random_sensing):
    occ = random_map.occupancy
    a, b = random_pairs(occ, 400, seed=11, max_dist=44.0)
    centre_a, centre_b = (torch.floor(a / VS) + 0.5) * VS, (torch.floor(b / VS) + 0.5) * VS
    lo, hi = boxes(occ, grow=1e-9)
    expected = ~segment_hits_box(centre_a, centre_b, lo, hi) & ((a - b).norm(dim=-1) <= 40.0)
    assert 0.1 < expected.double().mean() < 0.9
    assert torch.equal(random_sensing.line_of_sight(a, b), expected)


@pytest.mark.parametrize("which, bound", [("random_map", 0.25), ("column_map", 0.12)])
def test_line_of_sight_against_exact_segments(which, bound, request):
    occ = request.getfixturevalue(which).occupancy
    a, b = random_pairs(occ, 400, seed=13, max_dist=40.0)
    got = Sensing(VoxelMap(occ), visibility_range=40.0).line_of_sight(a, b)
    exact = ~segment_hits_box(a, b, *boxes(occ))
    # Voxel-centre visibility is right whenever the true segment clears every obstacle by more than
    # half a voxel along some axis: each point of the centre segment is within VS / 2 per axis of the
    # matching point of the true one ...
    clear = ~segment_hits_box(a, b, *boxes(occ, grow=VS / 2 + 1e-6))
    assert clear.sum() > 5 and got[clear].all()
    # ... and wrong on a bounded share of pairs (isolated voxels, as in the random map, are worst).
    assert (got != exact).double().mean() < bound
    # A wall two voxels thick blocks every pair across it.
    thick = torch.zeros(12, 6, 4, dtype=torch.bool)
    thick[5:7] = True
    g = torch.Generator().manual_seed(14)
    left = torch.rand(200, 3, generator=g, dtype=torch.float64) * torch.tensor([30.0, 36.0, 24.0])
    right = left + torch.tensor([42.0, 0.0, 0.0])
    assert not Sensing(VoxelMap(thick)).line_of_sight(left, right).any()


@given(
    a=st.tuples(st.floats(0.0, 83.9), st.floats(0.0, 77.9), st.floats(0.0, 35.9)),
    b=st.tuples(st.floats(0.0, 83.9), st.floats(0.0, 77.9), st.floats(0.0, 35.9)),
)
def test_line_of_sight_properties(random_sensing, random_map, a, b):
    a, b = torch.tensor(a, dtype=torch.float64), torch.tensor(b, dtype=torch.float64)
    seen = random_sensing.line_of_sight(a, b)
    assert seen == random_sensing.line_of_sight(b, a)
    if (a - b).norm() > 40.0:
        assert not seen
    assert random_sensing.line_of_sight(a, a) == (not random_map.is_occupied(a[None])[0])


def test_cache_is_written_and_reloaded(tmp_path, random_map):
    first = Sensing(random_map, cache_dir=tmp_path, visibility_range=25.0)
    assert not first.loaded_from_cache and first.cache_path.is_file()
    assert first.cache_path.parent == tmp_path and random_map.content_hash() in first.cache_path.name
    second = Sensing(random_map, cache_dir=tmp_path, visibility_range=25.0)
    assert second.loaded_from_cache
    for name, table in first._tables.items():
        assert torch.equal(table, second._tables[name]), name
    pos = free_points(random_map.occupancy, 50, seed=15)
    yaw = torch.linspace(0, 6, 50)
    assert torch.equal(first.lidar(pos, yaw), second.lidar(pos, yaw))
    assert torch.equal(first.line_of_sight(pos, pos.flip(0)), second.line_of_sight(pos, pos.flip(0)))
    other = Sensing(random_map, cache_dir=tmp_path, visibility_range=25.0, yaw_bins=4)
    assert not other.loaded_from_cache and other.cache_path != first.cache_path


def test_device_argument_is_honoured(random_map):
    sensing = Sensing(random_map, device="cpu", visibility_range=40.0)
    assert sensing.device == torch.device("cpu")
    assert sensing.to("cpu") is sensing
    pos = free_points(random_map.occupancy, 4, seed=16)
    assert sensing.lidar(pos, torch.zeros(4)).device.type == "cpu"
    assert sensing.line_of_sight(pos, pos).device.type == "cpu"
    assert all(t.device.type == "cpu" for t in sensing._tables.values())


# ----- other pursuers in the range sensor (SPEC §3) ---------------------------------------------
def sector_reference(rel_body: torch.Tensor) -> torch.Tensor:
    """The ray nearest in angle to each body-frame direction [M, 3], by brute force over angles."""
    unit = NEIGHBOUR_OFFSETS.double() / NEIGHBOUR_OFFSETS.double().norm(dim=-1, keepdim=True)
    d = rel_body.double() / rel_body.double().norm(dim=-1, keepdim=True)
    angles = torch.arccos((d[:, None, :] * unit[None]).sum(-1).clamp(-1, 1))
    return angles.argmin(-1)


@given(
    st.floats(-math.pi, math.pi), st.floats(-math.pi / 2 + 0.05, math.pi / 2 - 0.05), st.floats(2.0, 25.0),
    st.floats(-4.0, 4.0),
)
def test_a_teammate_is_read_in_its_directions_sector(azimuth, elevation, distance, yaw):
    """In open space, a teammate at any direction (on a ray or between rays) and distance under the
    range is read on the one ray nearest in angle to it, at its centre distance, and every other
    ray keeps the obstacle reading."""
    occ = torch.zeros(14, 14, 10, dtype=torch.bool)
    sensing = Sensing(VoxelMap(occ))
    me = torch.tensor([42.0, 42.0, 30.0])
    rel_body = torch.tensor([math.cos(elevation) * math.cos(azimuth), math.cos(elevation) * math.sin(azimuth),
                             math.sin(elevation)]) * distance
    c, s = math.cos(yaw), math.sin(yaw)
    rel_world = torch.tensor([c * rel_body[0] - s * rel_body[1], s * rel_body[0] + c * rel_body[1],
                              rel_body[2]])
    pos = torch.stack([me, me + rel_world])[None]  # [1 env, 2 pursuers, 3]
    yaws = torch.tensor([[yaw, 0.0]])
    reading = sensing.body_ranges(pos, yaws, torch.ones(1, 2, dtype=torch.bool))[0, 0]
    ray = int(sector_reference(rel_body[None])[0])
    assert reading[ray] == pytest.approx(distance / RANGE, abs=1e-5)
    assert (torch.cat([reading[:ray], reading[ray + 1:]]) == 1.0).all()


def test_a_teammate_behind_a_wall_dead_or_out_of_range_is_not_read():
    occ = torch.zeros(16, 8, 6, dtype=torch.bool)
    occ[10] = True  # a wall filling x in [60, 66)
    sensing = Sensing(VoxelMap(occ))
    me = torch.tensor([57.0, 21.0, 15.0])
    cases = {
        "in view": (me + torch.tensor([-10.0, 0.0, 0.0]), True, 10.0 / RANGE),
        "behind the wall": (me + torch.tensor([12.0, 0.0, 0.0]), True, 1.0),
        "dead": (me + torch.tensor([-10.0, 0.0, 0.0]), False, 1.0),
        "out of range": (torch.tensor([3.0, 21.0, 15.0]), True, 1.0),  # 54 m away
    }
    behind = NEIGHBOUR_OFFSETS.tolist().index([-1, 0, 0])
    ahead = NEIGHBOUR_OFFSETS.tolist().index([1, 0, 0])
    for name, (other, alive, expected) in cases.items():
        pos = torch.stack([me, other])[None]
        reading = sensing.body_ranges(pos, torch.zeros(1, 2), torch.tensor([[True, alive]]))[0, 0]
        ray = ahead if other[0] > me[0] else behind
        assert reading[ray] == pytest.approx(expected, abs=1e-6), name
    # ... and the observed LiDAR (the minimum with the obstacles) reads the wall, not the teammate.
    pos = torch.stack([me, cases["behind the wall"][0]])[None]
    observed = torch.minimum(sensing.lidar(pos, torch.zeros(1, 2)),
                             sensing.body_ranges(pos, torch.zeros(1, 2), torch.ones(1, 2, dtype=torch.bool)))
    assert observed[0, 0, ahead] == pytest.approx(3.0 / RANGE, abs=1e-5)


def test_a_batch_of_teams_reads_each_teammate_as_the_brute_force_reference():
    """64 sub-envs of 4 pursuers in open space, some dead: each live sensor's reading on every ray
    is the nearest live teammate within range whose direction's nearest ray (by angle, brute
    force) is that ray, else 1; a dead sensor reads 1 everywhere."""
    occ = torch.zeros(14, 14, 10, dtype=torch.bool)
    sensing = Sensing(VoxelMap(occ))
    gen = torch.Generator().manual_seed(3)
    centre = torch.tensor([42.0, 42.0, 30.0])
    pos = centre + (torch.rand(64, 4, 3, generator=gen) - 0.5) * torch.tensor([70.0, 70.0, 50.0])
    yaw = (torch.rand(64, 4, generator=gen) - 0.5) * 8
    alive = torch.rand(64, 4, generator=gen) > 0.2
    got = sensing.body_ranges(pos, yaw, alive)
    want = torch.ones(64, 4, 26)
    for e in range(64):
        for i in range(4):
            for j in range(4):
                rel = pos[e, j] - pos[e, i]
                dist = float(rel.norm())
                if i == j or not (alive[e, i] and alive[e, j]) or dist >= RANGE:
                    continue
                c, s = math.cos(yaw[e, i]), math.sin(yaw[e, i])
                body = torch.tensor([c * rel[0] + s * rel[1], c * rel[1] - s * rel[0], rel[2]])
                ray = int(sector_reference(body[None])[0])
                want[e, i, ray] = min(float(want[e, i, ray]), dist / RANGE)
    torch.testing.assert_close(got, want, atol=1e-5, rtol=0)
    assert (got[~alive] == 1).all()
