"""The line-of-sight table of `pursuit.world.sensing.Sensing`: voxel-centre to voxel-centre visibility
over every offset within the visibility range, bit-packed along z (docs/sensing.md).

Built once per map and cached by `Sensing`; kept apart from the LiDAR tables, which it shares
nothing with but the occupancy grid.
"""

from __future__ import annotations

import math

import numpy as np
import torch


def los_offsets(reach_voxels: float, shape: tuple[int, int, int]) -> torch.Tensor:
    """Integer offsets [K, 3] with |o| <= reach, in the half-space (x, y, z) >= (0, 0, 0)
    lexicographically: LOS is symmetric, so the other half is looked up from the far end."""
    r = int(math.floor(reach_voxels))
    axes = [torch.arange(-min(r, n - 1), min(r, n - 1) + 1) for n in shape]
    o = torch.stack(torch.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    ox, oy, oz = o.unbind(-1)
    half = (ox > 0) | ((ox == 0) & (oy > 0)) | ((ox == 0) & (oy == 0) & (oz >= 0))
    return o[half & ((o.double() ** 2).sum(-1) <= reach_voxels**2)]


def segment_cover(offset: np.ndarray) -> np.ndarray:
    """Voxels whose closed box meets the segment between the centres of voxel 0 and voxel `offset`
    (exact slab test in float64 with a 1e-9 tolerance, so a segment through an edge or corner
    counts every voxel that meets it there)."""
    lo = np.minimum(offset, 0) - 1
    hi = np.maximum(offset, 0) + 1
    axes = [np.arange(a, b + 1) for a, b in zip(lo, hi)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    start, d = np.full(3, 0.5), offset.astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (grid - 1e-9 - start) / d
        t2 = (grid + 1 + 1e-9 - start) / d
    inside = (start >= grid - 1e-9) & (start <= grid + 1 + 1e-9)
    t_in = np.where(d == 0, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2)).max(-1)
    t_out = np.where(d == 0, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2)).min(-1)
    return grid[(t_in <= t_out) & (t_out >= 0) & (t_in <= 1)]


def los_table(occ: torch.Tensor, offsets: torch.Tensor) -> torch.Tensor:
    """Words [X * Y, K]: bit z of word (x, y, k) is 1 iff every voxel met by the centre-to-centre
    segment from (x, y, z) to (x, y, z) + offsets[k] is free and inside the world."""
    nx, ny, nz = occ.shape
    covers = [segment_cover(o) for o in offsets.numpy()]
    lengths = torch.tensor([len(c) for c in covers])
    cover = torch.zeros(len(covers), int(lengths.max()), 3, dtype=torch.long)  # pad (0,0,0): the start
    for k, c in enumerate(covers):
        cover[k, : len(c)] = torch.from_numpy(c)
    reach_z, pad = int(cover[..., 2].abs().max()), int(cover[..., :2].abs().max())
    dtype = torch.int32 if nz + reach_z <= 31 else torch.int64
    bits = (2 ** torch.arange(nz, dtype=torch.int64)).to(dtype)
    columns = torch.zeros(nx + 2 * pad, ny + 2 * pad, dtype=dtype)  # zero outside: blocked
    columns[pad : pad + nx, pad : pad + ny] = ((~occ).to(dtype) * bits).sum(-1).to(dtype)
    # shifted[dz] holds, at bit z, the freedom of voxel z + dz of the column.
    shifted = [columns >> dz if dz >= 0 else columns << -dz for dz in range(-reach_z, reach_z + 1)]
    shifted = torch.stack(shifted).reshape(-1)
    py, plane = ny + 2 * pad, (nx + 2 * pad) * (ny + 2 * pad)
    base = ((torch.arange(nx)[:, None] + pad) * py + torch.arange(ny)[None, :] + pad).reshape(-1, 1)
    full = (1 << nz) - 1
    table = torch.empty(nx * ny, len(covers), dtype=dtype)
    order = torch.argsort(lengths)  # chunks of similar length waste little on padding
    for chunk in order.split(256):
        acc = torch.full((nx * ny, len(chunk)), full, dtype=dtype)
        for j in range(int(lengths[chunk].max())):
            cx, cy, cz = cover[chunk, j].unbind(-1)
            acc &= shifted[base + ((cz + reach_z) * plane + cx * py + cy)[None, :]]
        table[:, chunk] = acc & full
    return table
