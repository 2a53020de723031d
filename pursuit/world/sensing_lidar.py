"""The LiDAR's per-map table and its ray geometry (the table-building half of `pursuit.world.sensing`).

`far_lidar_table` is built once per map: for every sub-cell of every voxel and every yaw bin over
a quarter turn, the face plane each of the 26 rays first enters beyond the 3x3x3 block; the query
in `Sensing.lidar` re-intersects that plane with the true ray. `neighbour_words` is the 27-bit
occupancy of each voxel's block, which the query tests exactly.
"""

from __future__ import annotations

import math

import torch

from pursuit.world.voxel_map import NEIGHBOUR_OFFSETS

NUM_RAYS = 26
UNIT_RAYS = NEIGHBOUR_OFFSETS.double() / NEIGHBOUR_OFFSETS.double().norm(dim=-1, keepdim=True)
# Bit b of a voxel's neighbourhood word is the occupancy of neighbour (b//9-1, b//3%3-1, b%3-1).
CENTRE_BIT = 13
NEIGHBOUR_WEIGHTS = (9, 3, 1)


def ray_directions(yaw: torch.Tensor) -> torch.Tensor:
    """World-frame unit directions [..., 26, 3] of the LiDAR rays at yaw [...]: ray r is
    NEIGHBOUR_OFFSETS[r] / |NEIGHBOUR_OFFSETS[r]| rotated by yaw about +z."""
    unit = UNIT_RAYS.to(device=yaw.device, dtype=yaw.dtype if yaw.is_floating_point() else torch.float32)
    c, s = torch.cos(yaw)[..., None], torch.sin(yaw)[..., None]
    ux, uy, uz = unit.unbind(-1)
    return torch.stack([c * ux - s * uy, s * ux + c * uy, uz.expand_as(c * ux)], -1)


def traverse(start: torch.Tensor, direction: torch.Tensor, length: float, voxel: float) -> tuple:
    """Voxels entered by rays from `start` [N, 3] (fractions of voxel 0) along `direction` [N, 3]
    (3-D DDA in float64; a tie steps every tied axis at once, i.e. the ray is in the voxel it
    occupies just after a crossing). Returns offsets [N, S, 3], entry distances and axes [N, S]."""
    steps = math.ceil(length * math.sqrt(3) / voxel) + 3
    d = direction.double()
    sign = torch.sign(d).long()
    ad = d.abs().clamp(min=1e-300)
    t_next = torch.where(d != 0, torch.where(d > 0, 1 - start, start) * voxel / ad, math.inf)
    t_step = torch.where(d != 0, voxel / ad, math.inf)
    cell = torch.zeros_like(sign)
    cells, times, axes = [], [], []
    for _ in range(steps):
        t, axis = t_next.min(-1)
        crossing = t_next <= t[:, None]
        cell = cell + sign * crossing.long()
        t_next = torch.where(crossing, t_next + t_step, t_next)
        cells.append(cell)
        times.append(t)
        axes.append(axis)
    return torch.stack(cells, 1), torch.stack(times, 1), torch.stack(axes, 1)


def neighbour_words(occ: torch.Tensor) -> torch.Tensor:
    """int32 [V]: the 27-bit occupancy of each voxel's 3x3x3 block; outside the world is occupied."""
    nx, ny, nz = occ.shape
    pad = torch.ones(nx + 2, ny + 2, nz + 2, dtype=torch.int32)
    pad[1:-1, 1:-1, 1:-1] = occ.to(torch.int32)
    words = torch.zeros(occ.shape, dtype=torch.int32)
    for bit in range(27):
        i, j, k = bit // 9, bit // 3 % 3, bit % 3
        words |= pad[i : i + nx, j : j + ny, k : k + nz] << bit
    return words.reshape(-1)


def far_lidar_table(occ: torch.Tensor, voxel: float, length: float, yaw_bins: int, subcells: int) -> dict:
    """Code [V * subcells**3 * yaw_bins, 26] of the face plane first hit beyond the 3x3x3 block by
    the ray from the centre of each sub-cell of each voxel at yaw bin k: 0 = no hit
    within `length`, else 1 + axis * span + (plane - voxel corner) / voxel + reach. The world is
    extended by replicating its border layer, so a wall or column that meets the border keeps its
    face plane beyond it (the real border is intersected exactly at query time)."""
    nx, ny, nz = occ.shape
    frac = (torch.arange(subcells, dtype=torch.float64) + 0.5) / subcells
    starts = torch.stack(torch.meshgrid(frac, frac, frac, indexing="ij"), -1).reshape(-1, 1, 3)
    # Bin k covers yaw [k, k + 1) * (pi/2) / yaw_bins and is built at its middle, never on a lattice
    # diagonal, where the centre ray would meet voxel edges exactly and the entry face be a tie.
    yaw = (torch.arange(yaw_bins, dtype=torch.float64) + 0.5) * (0.5 * math.pi / yaw_bins)
    dirs = ray_directions(yaw).reshape(1, -1, 3).expand(len(starts), -1, -1).reshape(-1, 3)
    starts = starts.expand(-1, yaw_bins * NUM_RAYS, -1).reshape(-1, 3)
    cells, times, axes = traverse(starts, dirs, length, voxel)
    reach = int(cells.abs().max()) + 1
    span = 2 * reach + 1
    sign_neg = (dirs < 0).long()[:, None, :].expand_as(cells)
    plane = (cells + sign_neg).gather(-1, axes[..., None])[..., 0]  # entered face, relative to corner
    codes = (1 + axes * span + plane + reach).tolist()
    keep = (times <= length) & (cells.abs().amax(-1) > 1)
    dtype = torch.uint8 if 3 * span + 1 <= 255 else torch.int16
    m = reach
    grid = torch.nn.functional.pad(occ.float()[None, None], (m,) * 6, mode="replicate")[0, 0] > 0.5
    table = torch.zeros(nx, ny, nz, dirs.shape[0], dtype=dtype)
    for ray in range(dirs.shape[0]):
        code = torch.zeros(nx, ny, nz, dtype=dtype)
        for j in reversed(keep[ray].nonzero()[:, 0].tolist()):  # nearest entry written last
            ox, oy, oz = (cells[ray, j] + m).tolist()
            code = torch.where(grid[ox : ox + nx, oy : oy + ny, oz : oz + nz], codes[ray][j], code)
        table[..., ray] = code
    lut_axis = torch.zeros(3 * span + 1, dtype=torch.long)
    lut_plane = torch.zeros(3 * span + 1, dtype=torch.float32)
    lut_axis[1:] = torch.arange(3).repeat_interleave(span)
    lut_plane[1:] = (torch.arange(span).repeat(3) - reach).float() * voxel
    return {
        "far_code": table.reshape(-1, NUM_RAYS).contiguous(),
        "far_axis": lut_axis,
        "far_plane": lut_plane,
    }


def ray_of_offset() -> torch.Tensor:
    """[27]: the ray index of the neighbour offset (a, b, c) at (a + 1) * 9 + (b + 1) * 3 + c + 1
    (the centre, never asked for, maps to ray 0)."""
    table = torch.zeros(27, dtype=torch.long)
    for ray, (a, b, c) in enumerate(NEIGHBOUR_OFFSETS.tolist()):
        table[(a + 1) * 9 + (b + 1) * 3 + c + 1] = ray
    return table


def nearest_ray(v: torch.Tensor, inv_sqrt_k: torch.Tensor, ray_index: torch.Tensor) -> torch.Tensor:
    """The ray [...] nearest in angle to each direction v [..., 3] (in the rays' frame), in closed
    form instead of 26 dot products: a ray is sign(v) on a set of k axes, and its cosine with v is
    (sum of |v| over the set) / sqrt(k), so the best set of each size is the k largest |v_i|; the
    best of the three sizes wins (the smaller set at a tie). ``inv_sqrt_k`` is 1 / sqrt([1, 2, 3])
    and ``ray_index`` is ``ray_of_offset()``, both on v's device."""
    a = v.abs()
    a0, a1, a2 = a.unbind(-1)
    # The three |v_i| in descending order by min / max (exact; a sort of 3 cost 4x as much).
    hi, lo = torch.maximum(a0, a1), torch.minimum(a0, a1)
    top1, low3 = torch.maximum(hi, a2), torch.minimum(lo, a2)
    mid = torch.maximum(lo, torch.minimum(hi, a2))
    two = top1 + mid
    s1, s2, s3 = top1 * inv_sqrt_k[0], two * inv_sqrt_k[1], (two + low3) * inv_sqrt_k[2]
    threshold = torch.where((s1 >= s2) & (s1 >= s3), top1, torch.where(s2 >= s3, mid, low3))
    axis = (a >= threshold.unsqueeze(-1)).to(torch.long) * torch.sign(v).to(torch.long)
    code = (axis[..., 0] + 1) * 9 + (axis[..., 1] + 1) * 3 + (axis[..., 2] + 1)
    return ray_index.index_select(0, code.view(-1)).view_as(code)


def team_pairs(n: int) -> tuple[torch.Tensor, torch.Tensor]:
    """others[i] = the n - 1 indices other than i; pair_of[i, k] = the index, among the unordered
    pairs of ``torch.triu_indices(n, n, 1)``, of the pair {i, others[i, k]}."""
    others = torch.tensor([[j for j in range(n) if j != i] for i in range(n)], dtype=torch.long)
    first, second = torch.triu_indices(n, n, 1)
    index = {(int(a), int(b)): k for k, (a, b) in enumerate(zip(first, second))}
    rows = others.tolist()
    pair_of = torch.tensor([[index[(min(i, j), max(i, j))] for j in row] for i, row in enumerate(rows)])
    return others, pair_of
