"""Sensing: the 26-ray LiDAR and line of sight, as per-map table look-ups (see docs/sensing.md).

LiDAR = an exact test of the 3x3x3 voxel block around the sensor (one 27-bit word per voxel, a few
closed-form crossings per ray) plus, beyond that block, a per-map table of the face plane first hit
by the ray from the sensor's sub-cell centre at its yaw bin, re-intersected with the true ray. Line
of sight = a per-map table of voxel-centre to voxel-centre visibility over all offsets in range,
bit-packed along z.
Both tables are built once per map in batched torch and cached on disk by the map's content hash.
"""

from __future__ import annotations

import math
import time

import torch

from pursuit.errors import PursuitError
from pursuit.world.cache import cache_dir as resolve_cache_dir
from pursuit.world.cache import load_table, save_table
from pursuit.world.sensing_lidar import (
    CENTRE_BIT,
    NEIGHBOUR_WEIGHTS,
    NUM_RAYS,
    UNIT_RAYS,
    far_lidar_table,
    nearest_ray,
    neighbour_words,
    ray_of_offset,
    team_pairs,
)
from pursuit.world.sensing_los import los_offsets, los_table
from pursuit.world.voxel_map import NEIGHBOUR_OFFSETS, VoxelMap

TABLE_VERSION = 2
# The fields of a cached sensing table (`Sensing._cache_problem` checks a loaded file against them).
SENSING_FIELDS = frozenset({"far_code", "far_axis", "far_plane", "near_word", "los", "los_lut"})
LIDAR_BLOCK = 4096  # sensors per block of the LiDAR computation (see Sensing.lidar)


class SensingError(PursuitError):
    """Sensing parameters or inputs that cannot be used; the message names the fix."""


def _quarter_turn_permutations() -> torch.Tensor:
    """perm[q, r]: the ray whose offset is offset r turned by q quarter turns about +z. The ray set is
    closed under quarter turns, so the table needs yaw bins over one quarter turn only."""
    offsets = NEIGHBOUR_OFFSETS.tolist()
    perms = []
    for q in range(4):
        row = []
        for x, y, z in offsets:
            for _ in range(q):
                x, y = -y, x
            row.append(offsets.index([x, y, z]))
        perms.append(row)
    return torch.tensor(perms, dtype=torch.long)


class Sensing:
    """LiDAR and line of sight for one map, from tables built once and cached (docs/sensing.md).

    Inputs are world points in metres with any leading shape; outputs have that leading shape and
    live on the sensing's device. `yaw_bins` (per quarter turn) and `subcells` (per voxel edge) set
    the far-field LiDAR table's resolution; both are part of the cache key.
    """

    def __init__(
        self,
        voxel_map: VoxelMap,
        device: str | torch.device = "cpu",
        lidar_range: float = 30.0,
        visibility_range: float = 60.0,
        cache_dir=None,
        yaw_bins: int = 8,
        subcells: int = 2,
    ):
        if not (lidar_range > 0 and visibility_range > 0):
            raise SensingError(
                "lidar_range and visibility_range must be positive metres, "
                f"got {lidar_range} and {visibility_range}"
            )
        for name, value in (("yaw_bins", yaw_bins), ("subcells", subcells)):
            if int(value) != value or value < 1:
                raise SensingError(f"{name} must be a positive integer, got {value}")
        self.map = voxel_map
        self.voxel_size = voxel_map.voxel_size
        self.lidar_range = float(lidar_range)
        self.visibility_range = float(visibility_range)
        self.yaw_bins = int(yaw_bins)
        self.subcells = int(subcells)
        # Two points at most visibility_range apart have voxel centres at most this far apart.
        self.los_reach = self.visibility_range / self.voxel_size + math.sqrt(3)
        nz = voxel_map.shape[2]
        if nz + min(math.floor(self.los_reach), nz - 1) > 63:
            raise SensingError(
                f"map height {nz} voxels is too tall for the bit-packed line-of-sight table at visibility "
                f"{visibility_range} m; use fewer, larger voxels or a shorter visibility_range"
            )
        # The far table marches from a sub-cell centre, which is within this of any point of the voxel.
        self.far_length = self.lidar_range + math.sqrt(3) * self.voxel_size
        params = f"l{self.lidar_range:g}_v{self.visibility_range:g}_y{self.yaw_bins}_s{self.subcells}"
        name = f"sensing_{voxel_map.content_hash()}_{params}_t{TABLE_VERSION}.pt"
        self.cache_path = resolve_cache_dir(cache_dir) / name
        start = time.perf_counter()
        tables = load_table(self.cache_path, self._cache_problem, "sensing")
        self.loaded_from_cache = tables is not None
        if tables is None:
            tables = self._build()
            save_table(tables, self.cache_path)
        self.build_seconds = time.perf_counter() - start
        # Code 0 (no face within range) reads a plane at +inf, so that it needs no test at query time.
        far_plane = tables["far_plane"].clone()
        far_plane[0] = math.inf
        self._tables = {**tables, "far_plane": far_plane, **self._constants()}
        self._pairs: dict[int, tuple[torch.Tensor, ...]] = {}
        self.to(device)

    def _cache_problem(self, tables) -> str | None:
        """Why a loaded sensing table is not this map's, or None (the file name holds the map's hash
        and parameters; this checks that the content is the table's fields, typed and sized)."""
        voxels = self.map.num_voxels
        if not isinstance(tables, dict) or set(tables) != SENSING_FIELDS:
            return "not a sensing table of this version"
        if any(not isinstance(v, torch.Tensor) for v in tables.values()):
            return "damaged (a field is not a tensor)"
        if tables["far_code"].shape != (voxels * self.subcells**3 * self.yaw_bins, NUM_RAYS):
            return "damaged (field 'far_code')"
        if tables["near_word"].numel() != voxels:
            return "damaged (field 'near_word')"
        return None

    def _build(self) -> dict[str, torch.Tensor]:
        # The build is thousands of small tensor ops; intra-op threads cost them more than they give
        # (4.8 s on one thread against 38 s on two on this shared 2-core machine), so use one.
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            return self._build_tables()
        finally:
            torch.set_num_threads(threads)

    def _build_tables(self) -> dict[str, torch.Tensor]:
        occ = self.map.occupancy
        offsets = los_offsets(self.los_reach, self.map.shape)
        r = int(offsets.abs().max())
        side = 2 * r + 1
        lut = torch.full((side**3,), -1, dtype=torch.long)
        lut[((offsets[:, 0] + r) * side + offsets[:, 1] + r) * side + offsets[:, 2] + r] = torch.arange(
            len(offsets)
        )
        tables = far_lidar_table(occ, self.voxel_size, self.far_length, self.yaw_bins, self.subcells)
        tables.update(near_word=neighbour_words(occ), los=los_table(occ, offsets), los_lut=lut)
        return tables

    def _constants(self) -> dict[str, torch.Tensor]:
        shape = torch.tensor(self.map.shape)
        ux, uy, uz = UNIT_RAYS.float().unbind(-1)
        zero = torch.zeros_like(ux)
        # d[axis] = [cos, sin, 1] @ ray_basis[axis]: all rays rotated by yaw in one matmul.
        ray_basis = torch.stack(
            [torch.stack(rows) for rows in ([ux, -uy, zero], [uy, ux, zero], [zero, zero, uz])]
        )
        return {
            "shape": shape,
            "extent": shape.float() * self.voxel_size,
            "perm": _quarter_turn_permutations(),
            "ray_basis_t": ray_basis.transpose(1, 2).contiguous(),
            "int_weights": torch.tensor(NEIGHBOUR_WEIGHTS, dtype=torch.int32)[:, None, None],
            "inv_sqrt_k": torch.tensor([1.0, 2.0, 3.0]).rsqrt(),
            "ray_of_offset": ray_of_offset(),
        }

    def to(self, device: str | torch.device) -> Sensing:
        """Move the tables to `device` (in place) and return self."""
        self.device = torch.device(device)
        self._tables = {name: t.to(self.device) for name, t in self._tables.items()}
        for name, t in self._tables.items():
            setattr(self, f"_{name}", t)
        self._los_radius = round((self._los_lut.numel() ** (1 / 3) - 1) / 2)
        self._pairs = {}
        return self

    @property
    def table_bytes(self) -> int:
        """Bytes held by the tables (on the sensing's device)."""
        return sum(t.numel() * t.element_size() for t in self._tables.values())

    def _points(self, points: torch.Tensor, what: str) -> torch.Tensor:
        if points.shape[-1:] != (3,):
            raise SensingError(f"{what} must have shape [..., 3] (x, y, z metres), got {tuple(points.shape)}")
        dtype = points.dtype if points.is_floating_point() else torch.float32
        return points.to(self.device, dtype)

    def _voxel(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Voxel indices [B, 3] (clamped into the grid), in-world mask [B], row-major flat index [B]."""
        idx = torch.floor(points / self.voxel_size).long()
        inside = ((idx >= 0) & (idx < self._shape)).all(-1)
        idx = torch.minimum(idx.clamp(min=0), self._shape - 1)
        ny, nz = self.map.shape[1], self.map.shape[2]
        return idx, inside, (idx[:, 0] * ny + idx[:, 1]) * nz + idx[:, 2]

    def lidar(self, pos: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
        """Normalised ranges [..., 26] in [0, 1] for positions [..., 3] and yaw [...]: distance to the
        first occupied voxel or the world's border / lidar_range, capped at 1. A sensor inside an
        occupied voxel or outside the world reads 0 on every ray."""
        pos = self._points(pos, "pos")
        lead, dtype = pos.shape[:-1], pos.dtype
        p = pos.reshape(-1, 3)
        try:
            psi = torch.as_tensor(yaw, device=self.device, dtype=dtype).expand(lead).reshape(-1)
        except RuntimeError:
            raise SensingError(
                f"yaw must have shape {tuple(lead)} to match pos, got {tuple(yaw.shape)}"
            ) from None
        psi = torch.remainder(psi, 2 * math.pi)
        # On the CPU, blocks of sensors keep the [3, 26, block] intermediates in cache (the call is
        # memory-bound; 4,096-sensor blocks measured 15-20 % faster than one 16,384 batch and 5x
        # faster at 262,144). A GPU takes the whole batch: there each block would cost kernel launches.
        if len(p) <= LIDAR_BLOCK or self.device.type != "cpu":
            return self._lidar_block(p, psi).reshape(*lead, NUM_RAYS)
        out = torch.empty(len(p), NUM_RAYS, dtype=dtype, device=self.device)
        for start in range(0, len(p), LIDAR_BLOCK):
            stop = start + LIDAR_BLOCK
            out[start:stop] = self._lidar_block(p[start:stop], psi[start:stop])
        return out.reshape(*lead, NUM_RAYS)

    def _lidar_block(self, p: torch.Tensor, psi: torch.Tensor) -> torch.Tensor:
        """Ranges [B, 26] for positions [B, 3] and yaw [B] in [0, 2 pi)."""
        dtype, vs = p.dtype, self.voxel_size
        idx, inside, flat = self._voxel(p)
        # Position inside the voxel, moved 0.1 mm off the faces so that every distance is positive.
        q = (p - idx.to(dtype) * vs).clamp(1e-4, vs - 1e-4)
        word = self._near_word.index_select(0, flat)
        # Work in [axis, ray, sensor] layout: the per-sensor values then broadcast along the middle
        # dimension and every elementwise loop runs over the long, contiguous sensor dimension.
        basis = torch.stack([torch.cos(psi), torch.sin(psi), torch.ones_like(psi)])
        ray_basis = self._ray_basis_t if dtype == torch.float32 else self._ray_basis_t.to(dtype)
        # The z component of every ray is a per-ray constant (yaw turns about z), so only x and y
        # are computed per sensor; z is broadcast from [ray, 1].
        n = len(p)
        d = torch.empty(3, NUM_RAYS, n, dtype=dtype, device=self.device)
        torch.matmul(ray_basis[:2], basis, out=d[:2])
        uz = ray_basis[2, :, 2:]  # [ray, 1]
        d[2] = uz
        # 1 / d is +-inf on an axis the ray runs parallel to, with the sign of that zero.
        sinv_xy, sinv_z = d[:2].reciprocal(), uz.reciprocal()
        # torch.where is slow on the CPU, so the selections below are exact arithmetic: x * 1 + y * 0,
        # a maximum of a positive and a negative value, or a division by a 0/1 mask where the
        # unselected value is inf.
        sign_xy, sign_z = sinv_xy.sign(), sinv_z.sign()  # +-1, also on a parallel axis
        ahead_xy, ahead_z = sign_xy.clamp(min=0), sign_z.clamp(min=0)
        qa = q.T[:, None, :]
        # Near field, exact: inside the 3x3x3 block a ray crosses one face per axis, at t[axis], and
        # then occupies the neighbour offset along every axis b crossed by then (t[b] <= t[axis]; at
        # an exact tie, the voxel the ray is in just after the crossing). t = (vs - q) / |d| ahead,
        # q / |d| behind, both written as (vs * ahead - q) / d; a parallel axis gives +inf.
        t = torch.empty_like(d)
        torch.add(-qa[:2], ahead_xy, alpha=vs, out=t[:2]).mul_(sinv_xy)
        torch.add(-qa[2], ahead_z, alpha=vs, out=t[2]).mul_(sinv_z)
        t_exit = torch.minimum(
            torch.add(t[:2], sinv_xy.abs(), alpha=vs).amin(0), torch.add(t[2], sinv_z.abs(), alpha=vs)
        )
        tx, ty, tz = t
        # The neighbour entered at crossing a has bit 13 + sum_b sign_b * weight_b * [t_b <= t_a]
        # (weights 9, 3, 1); on a parallel axis either sign keeps the bit in range and changes
        # nothing, as that axis is never crossed before another.
        swx, swy = sign_xy.to(torch.int32).mul_(self._int_weights[:2])
        swz = sign_z.to(torch.int32).mul_(self._int_weights[2])
        bits = torch.empty(t.shape, dtype=torch.int32, device=self.device)
        bx, by, bz = bits
        torch.add(swx, swy * (ty <= tx), out=bx).add_(swz * (tz <= tx))
        torch.add(swy, swx * (tx <= ty), out=by).add_(swz * (tz <= ty))
        torch.add(swz, swx * (tx <= tz), out=bz).add_(swy * (ty <= tz))
        bits.add_(CENTRE_BIT)
        occupied = torch.bitwise_right_shift(word, bits).bitwise_and_(1)
        # t / 0 = inf for a free neighbour (t > 0). A hit at or past t_exit is no hit.
        t_near = t.div_(occupied).amin(0)
        t_near /= t_near < t_exit
        # Far field: the face plane first hit from the sub-cell centre at the nearest yaw bin,
        # intersected with the true ray; never nearer than the block exit, never past the border.
        turns = torch.floor(psi * (2 * self.yaw_bins / math.pi)).long() % (4 * self.yaw_bins)
        cell = (q * (self.subcells / vs)).long().clamp(max=self.subcells - 1)
        cell = (cell[:, 0] * self.subcells + cell[:, 1]) * self.subcells + cell[:, 2]
        row = (flat * self.subcells**3 + cell) * self.yaw_bins + turns % self.yaw_bins
        perm = self._perm.index_select(0, turns // self.yaw_bins)
        code = self._far_code.index_select(0, row).gather(1, perm).T.contiguous().long()  # [ray, B]
        axis = self._far_axis.index_select(0, code.view(-1)).view_as(code)
        far_plane = self._far_plane if dtype == torch.float32 else self._far_plane.to(dtype)
        to_plane = far_plane.index_select(0, code.view(-1)).view_as(code) - q.T.gather(0, axis)
        t_far = to_plane.div_(d.gather(0, axis[None])[0])
        # No code (a plane at +inf: t = +-inf) or a plane behind the true ray (its yaw bin tilts the
        # other way) gives no hit: |t| / 0 is inf.
        ahead_of_sensor = t_far >= 0
        t_far = t_far.abs_().div_(ahead_of_sensor).nan_to_num_(nan=math.inf)
        extent = self._extent if dtype == torch.float32 else self._extent.to(dtype)
        pa = p.T[:, None, :]
        # Time to the border along each axis: the positive one of (upper - p) / d and -(p - lower) / d
        # (as q, a sensor on the border is 0.1 mm inside).
        hi, lo = (extent[:, None, None] - pa).clamp_(min=1e-4), pa.clamp(min=1e-4).neg_()
        border = torch.minimum(
            torch.maximum(hi[:2] * sinv_xy, lo[:2] * sinv_xy).amin(0),
            torch.maximum(hi[2] * sinv_z, lo[2] * sinv_z),
        )
        t_far = torch.minimum(torch.maximum(t_far, t_exit), border)
        ranges = torch.minimum(t_near, t_far).clamp_(max=self.lidar_range)
        free = inside & ((word >> CENTRE_BIT) & 1 == 0)
        return ranges.mul_(free).div_(self.lidar_range).T

    def body_ranges(self, pos: torch.Tensor, yaw: torch.Tensor, alive: torch.Tensor) -> torch.Tensor:
        """Normalised ranges [..., N, 26] to the other bodies of a team, 1 where none (SPEC §3).

        ``pos`` [..., N, 3], ``yaw`` [..., N], ``alive`` [..., N]: sensor i reads teammate j in the
        sector of the ray nearest in angle to the direction of j in i's yaw frame (the 26 sectors
        tile the sphere, so a drone between two rays is still seen), at the centre distance, when j
        is alive, within ``lidar_range`` and in line of sight of i. A ray of zero width would miss
        a drone between rays; a sector reading is what a range sensor with a spread beam returns.
        The caller takes the minimum with :meth:`lidar`, so the nearer body wins in each sector.
        A dead sensor reads 1 on every ray (its LiDAR reading is what the env keeps for it)."""
        pos = self._points(pos, "pos")
        lead, n = pos.shape[:-2], pos.shape[-2]
        others, pair_of, first, second = self._team_pairs(n)
        # index_select on flattened indices throughout: on the CPU advanced indexing (aten::index)
        # cost 3-4x as much for the same gathers (4,096 sub-envs, one thread).
        team = pos.reshape(-1, n, 3)
        # Line of sight once per unordered pair (it is symmetric), and only for the pairs within
        # range (a fraction of them in a spread-out team): [B, P] -> [B, i, others].
        a, b = team.index_select(1, first), team.index_select(1, second)
        sq = ((a - b) ** 2).sum(-1)  # [B, P]
        near = sq < self.lidar_range**2
        sight = torch.zeros_like(near)
        which = near.view(-1).nonzero().squeeze(-1)
        if which.numel():
            sight.view(-1).index_copy_(0, which, self.line_of_sight(
                a.reshape(-1, 3).index_select(0, which), b.reshape(-1, 3).index_select(0, which)))
        flat_pairs = pair_of.view(-1)
        sight = sight.index_select(1, flat_pairs).view(-1, n, n - 1)
        rel = team.index_select(1, others.view(-1)).view(-1, n, n - 1, 3) - team.unsqueeze(-2)
        dist = rel.norm(dim=-1)
        psi = torch.as_tensor(yaw, device=self.device, dtype=pos.dtype).expand(*lead, n).reshape(-1, n, 1)
        c, s = torch.cos(psi), torch.sin(psi)
        # Into i's yaw frame (the rays are yaw-rotated only, as in lidar()).
        x, y, z = rel.unbind(-1)
        body = torch.stack([c * x + s * y, c * y - s * x, z], -1)
        sector = nearest_ray(body, self._inv_sqrt_k, self._ray_of_offset)  # [B, i, n - 1]
        alive = torch.as_tensor(alive, device=self.device, dtype=torch.bool).expand(*lead, n).reshape(-1, n)
        seen = (alive.index_select(1, others.view(-1)).view(-1, n, n - 1) & alive.unsqueeze(-1)
                & (dist < self.lidar_range) & sight)
        reading = dist.div_(self.lidar_range).masked_fill_(~seen, 1.0)
        out = torch.ones(*reading.shape[:-1], NUM_RAYS, dtype=pos.dtype, device=self.device)
        return out.scatter_reduce_(-1, sector, reading, reduce="amin").reshape(*lead, n, NUM_RAYS)

    def _team_pairs(self, n: int) -> tuple[torch.Tensor, ...]:
        """(others, pair_of, first, second) of a team of n (``team_pairs``, ``torch.triu_indices``)."""
        if n not in self._pairs:
            first, second = torch.triu_indices(n, n, 1)
            self._pairs[n] = tuple(t.to(self.device) for t in (*team_pairs(n), first, second))
        return self._pairs[n]

    def line_of_sight(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        """bool [...]: |a - b| <= visibility_range and the segment between the centres of the voxels
        of a and b meets no occupied voxel (closed boxes). False when either end is outside the world
        or in an occupied voxel. Symmetric in a and b."""
        a, b = torch.broadcast_tensors(self._points(a, "a"), self._points(b, "b"))
        lead = a.shape[:-1]
        a, b = a.reshape(-1, 3), b.reshape(-1, 3)
        va, in_a, _ = self._voxel(a)
        vb, in_b, _ = self._voxel(b)
        o = vb - va
        ox, oy, oz = o.unbind(-1)
        flip = (ox < 0) | ((ox == 0) & (oy < 0)) | ((ox == 0) & (oy == 0) & (oz < 0))
        start = torch.where(flip[:, None], vb, va)  # the table holds one half-space of offsets
        o = torch.where(flip[:, None], -o, o)
        r = self._los_radius
        listed = (o.abs() <= r).all(-1)
        oc = o.clamp(-r, r) + r
        # index_select, not advanced indexing: 3-4x cheaper on the CPU for the same gather.
        k = self._los_lut.index_select(0, (oc[:, 0] * (2 * r + 1) + oc[:, 1]) * (2 * r + 1) + oc[:, 2])
        column = start[:, 0] * self.map.shape[1] + start[:, 1]
        word = self._los.view(-1).index_select(0, column * self._los.shape[1] + k.clamp(min=0))
        seen = ((word >> start[:, 2].to(word.dtype)) & 1).bool()
        close = ((a - b) ** 2).sum(-1) <= self.visibility_range**2
        return (seen & listed & (k >= 0) & in_a & in_b & close).reshape(lead)

    def __repr__(self) -> str:
        return (
            f"Sensing({self.map!r}, lidar_range={self.lidar_range}, "
            f"visibility_range={self.visibility_range}, "
            f"yaw_bins={self.yaw_bins}, subcells={self.subcells}, device={self.device}, "
            f"tables={self.table_bytes / 1e6:.1f} MB)"
        )
