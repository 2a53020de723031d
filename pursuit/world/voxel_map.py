"""The voxel world: `VoxelMap`, its coordinates, statistics and file format.

World coordinates are metres with the origin at the grid's corner: voxel (i, j, k) spans
[i, i+1) x [j, j+1) x [k, k+1) voxel edges and has its centre at ((i, j, k) + 0.5) * voxel_size.
Occupancy is a bool tensor indexed [x, y, z]. The map generators live in `pursuit.world.maps`.
"""

from __future__ import annotations

import errno
import hashlib
import json
import math
import os
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pursuit.errors import PursuitError

# The 26 neighbour offsets of a voxel, in a fixed order shared by the planner (next-hop codes) and
# sensing (LiDAR ray directions): lexicographic over (dx, dy, dz) in {-1, 0, 1}^3 without (0, 0, 0).
NEIGHBOUR_OFFSETS = torch.tensor(
    [(dx, dy, dz) for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1) if (dx, dy, dz) != (0,) * 3],
    dtype=torch.long,
)

FORMAT_VERSION = 1


class MapFormatError(PursuitError):
    """A map file that cannot be read: corrupt, truncated, or of the wrong shape or type."""


class VoxelMap:
    """An occupancy grid with its voxel size and metadata (generator, seed, parameters)."""

    def __init__(
        self, occupancy: torch.Tensor | np.ndarray, voxel_size: float = 6.0, meta: dict | None = None
    ):
        occ = torch.as_tensor(occupancy)
        if occ.ndim != 3:
            raise MapFormatError(f"occupancy must be 3-D [x, y, z], got shape {tuple(occ.shape)}")
        if min(occ.shape) < 1:
            raise MapFormatError(f"occupancy has an empty axis: shape {tuple(occ.shape)}")
        if not (voxel_size > 0 and math.isfinite(voxel_size)):
            raise MapFormatError(f"voxel_size must be positive and finite, got {voxel_size}")
        self.occupancy = occ.to(torch.bool).cpu().contiguous()
        self.voxel_size = float(voxel_size)
        self.meta: dict[str, Any] = dict(meta or {})
        self._largest = None

    # ----- geometry -------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.occupancy.shape)  # type: ignore[return-value]

    @property
    def num_voxels(self) -> int:
        return self.occupancy.numel()

    @property
    def extent(self) -> torch.Tensor:
        """World size in metres, [3]."""
        return torch.tensor(self.shape, dtype=torch.float32) * self.voxel_size

    def world_to_voxel(self, points: torch.Tensor) -> torch.Tensor:
        """Integer voxel indices [..., 3] of world points [..., 3] (not clamped to the grid)."""
        return torch.floor(points / self.voxel_size).long()

    def voxel_to_world(self, index: torch.Tensor) -> torch.Tensor:
        """World coordinates [..., 3] of the centres of voxels [..., 3]."""
        return (index.to(torch.float32) + 0.5) * self.voxel_size

    def in_bounds_voxel(self, index: torch.Tensor) -> torch.Tensor:
        shape = torch.tensor(self.shape, device=index.device)
        return ((index >= 0) & (index < shape)).all(-1)

    def flat_index(self, index: torch.Tensor) -> torch.Tensor:
        """Row-major flat index of voxel indices [..., 3] (callers ensure they are in bounds)."""
        _, ny, nz = self.shape
        return (index[..., 0] * ny + index[..., 1]) * nz + index[..., 2]

    def is_occupied(self, points: torch.Tensor) -> torch.Tensor:
        """True where a world point lies in an occupied voxel or outside the world."""
        idx = self.world_to_voxel(points)
        inside = self.in_bounds_voxel(idx)
        occ = self.occupancy.to(points.device).reshape(-1)
        flat = self.flat_index(idx.clamp(min=0)).clamp(max=occ.numel() - 1)
        return ~inside | occ[flat]

    # ----- topology -------------------------------------------------------------------------
    def largest_free_component(self) -> torch.Tensor:
        """Bool mask [x, y, z] of the largest 26-connected component of free voxels."""
        if self._largest is None:
            self._largest = _largest_component(~self.occupancy)
        return self._largest

    def copy(self) -> VoxelMap:
        """An independent copy (occupancy and meta), keeping the computed component mask."""
        meta = json.loads(json.dumps(self.meta))
        out = VoxelMap(self.occupancy.clone(), voxel_size=self.voxel_size, meta=meta)
        out._largest = None if self._largest is None else self._largest.clone()
        return out

    # ----- identity and files ---------------------------------------------------------------
    def content_hash(self) -> str:
        """SHA-256 over shape, voxel size and occupancy bits: the key of every per-map cache."""
        h = hashlib.sha256()
        h.update(json.dumps([list(self.shape), self.voxel_size]).encode())
        h.update(np.packbits(self.occupancy.numpy().reshape(-1)).tobytes())
        return h.hexdigest()[:16]

    def stats(self) -> dict[str, Any]:
        """Occupied fraction, largest free component share, and occupancy by altitude third."""
        occ = self.occupancy
        free = ~occ
        nz = self.shape[2]
        edges = [0, round(nz / 3), round(2 * nz / 3), nz]
        bands = [occ[:, :, edges[b] : edges[b + 1]].float().mean().item() for b in range(3)]
        n_free = int(free.sum())
        largest = int(self.largest_free_component().sum())
        return {
            "shape": list(self.shape),
            "voxel_size": self.voxel_size,
            "occupied_fraction": occ.float().mean().item(),
            "free_voxels": n_free,
            "largest_component_fraction": largest / n_free if n_free else 0.0,
            "band_occupancy": bands,
        }

    def save(self, path: str | os.PathLike) -> None:
        """Write a plain ``.npz``: occupancy (uint8), voxel size, and metadata as JSON text."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.is_dir():  # before the temp file, which the failed rename would leave behind
            raise IsADirectoryError(errno.EISDIR, os.strerror(errno.EISDIR), str(path))
        tmp = path.with_name(path.name + ".tmp.npz")
        try:
            np.savez_compressed(
                tmp,
                format_version=np.array(FORMAT_VERSION),
                occupancy=self.occupancy.numpy().astype(np.uint8),
                voxel_size=np.array(self.voxel_size),
                meta=np.array(json.dumps(self.meta)),
            )
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)

    @classmethod
    def load(cls, path: str | os.PathLike) -> VoxelMap:
        """Read a file written by `save`; anything else raises one `MapFormatError` line."""
        path = Path(path)
        fix = "regenerate it with `pursuit-map save NAME --out FILE`"
        if path.is_dir():
            raise MapFormatError(f"map {path} is a folder, not a map file; pass a .npz written by "
                                 f"pursuit-map, or {fix}")
        if not path.is_file():
            raise MapFormatError(f"map file {path} does not exist; check the path or {fix}")
        try:
            with np.load(path, allow_pickle=False) as data:
                missing = {"occupancy", "voxel_size", "meta"} - set(data.files)
                if missing:
                    raise MapFormatError(f"map file {path} lacks {sorted(missing)}; {fix}")
                # A file without the entry predates it and is read as version 1.
                has = "format_version" in data.files
                version = np.asarray(data["format_version"] if has else FORMAT_VERSION)
                if version.ndim or version.dtype.kind not in "iu" or int(version) != FORMAT_VERSION:
                    raise MapFormatError(f"map file {path} is format_version {version}, but this version "
                                         f"reads {FORMAT_VERSION}; {fix}")
                occ = data["occupancy"]
                voxel_size = float(data["voxel_size"])
                meta = json.loads(str(data["meta"]))
        except MapFormatError:
            raise
        except (OSError, ValueError, TypeError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as err:
            why = "bad compressed data" if isinstance(err, zlib.error) else type(err).__name__
            raise MapFormatError(f"map file {path} is corrupt or truncated ({why}); {fix}") from None
        if not isinstance(meta, dict):
            kind = type(meta).__name__
            raise MapFormatError(f"map file {path} holds meta of type {kind}, expected a dict; {fix}")
        if occ.ndim != 3 or occ.dtype not in (np.uint8, np.bool_) or (occ.size and occ.max() > 1):
            raise MapFormatError(
                f"map file {path} holds occupancy of shape {occ.shape} and dtype {occ.dtype}; "
                f"expected a 3-D 0/1 grid; {fix}"
            )
        try:
            return cls(torch.from_numpy(occ.astype(bool)), voxel_size=voxel_size, meta=meta)
        except MapFormatError as err:  # say which file
            raise MapFormatError(f"map file {path}: {err}; {fix}") from None

    def __repr__(self) -> str:
        name = self.meta.get("name", "unnamed")
        return f"VoxelMap({name!r}, shape={self.shape}, voxel_size={self.voxel_size})"


def _box_max(labels: torch.Tensor) -> torch.Tensor:
    """Maximum over each voxel's 3x3x3 neighbourhood (zero outside the grid), one axis at a time:
    a box maximum is separable, and three shifted maxima are much cheaper than a 3-D max-pool."""
    out = labels
    for axis in range(3):
        n = out.shape[axis]
        pad = torch.nn.functional.pad(out, [0, 0] * (2 - axis) + [1, 1])  # pad's list starts at the last axis
        side = torch.maximum(pad.narrow(axis, 0, n), pad.narrow(axis, 2, n))
        out = torch.maximum(side, out)
    return out


def _largest_component(free: torch.Tensor) -> torch.Tensor:
    """Largest 26-connected component by label propagation: each free voxel repeatedly takes the
    maximum label in its 3x3x3 neighbourhood, which converges to one label per component. Written
    in torch so that the tests can check it against scipy independently."""
    if not free.any():
        return torch.zeros_like(free)
    n = free.numel()
    ids = torch.arange(1, n + 1, dtype=torch.int64).reshape(free.shape)
    labels = torch.where(free, ids, 0)
    while True:
        # Several rounds between convergence checks keep the Python overhead low.
        new = labels
        for _ in range(8):
            new = torch.where(free, _box_max(new), 0)
        if torch.equal(new, labels):
            break
        labels = new
    values, counts = torch.unique(labels[free], return_counts=True)
    return labels == values[counts.argmax()]


__all__ = ["NEIGHBOUR_OFFSETS", "MapFormatError", "VoxelMap"]
