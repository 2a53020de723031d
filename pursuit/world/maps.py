"""Map generators: the Stage-5 city, urban canyons, tiny test maps, and loading by name.

Both generators lay out a street grid: blocks separated by streets that stay free, each block split
into lots. Every generator is deterministic per seed (`numpy.random.default_rng(seed)`) and records
its generator, seed and parameters in the map's meta, so a saved file says how to remake it.
"""

from __future__ import annotations

import functools
import json
import os
from pathlib import Path

import numpy as np

from pursuit.errors import PursuitError
from pursuit.world.voxel_map import MapFormatError, VoxelMap

VOXEL_SIZE = 6.0
STAGE5_SHAPE = (52, 52, 18)
# SPEC §1 occupancy of the low / mid / high thirds of z; their mean is the 0.127 occupied fraction.
STAGE5_BAND_TARGETS = (0.159, 0.121, 0.102)
# Picked once by `pursuit-map seed-search --count 200`: the seed nearest the SPEC targets (ties to the
# smallest seed; nearly every seed lands within a few hundredths of a tolerance, see docs/world.md).
DEFAULT_STAGE5_SEED = 2

# Zero-shot evaluation maps: name -> (density, seed). Seeds are fixed so the five maps never change.
ZERO_SHOT_MAPS: dict[str, tuple[float, int]] = {
    f"canyon_{density:.2f}": (density, 1000 + i) for i, density in enumerate((0.08, 0.12, 0.16, 0.20, 0.24))
}


class UnknownMapError(PursuitError):
    """A map name that is neither a known generator name nor a path to a map file."""


# ----- layout ---------------------------------------------------------------------------------
def _spans(n: int, rng: np.random.Generator, block: tuple[int, int], street: tuple[int, int]) -> list:
    """Block intervals [start, stop) along one axis of length n, separated by free streets."""
    spans, pos = [], int(rng.integers(0, street[1] + 1))
    while pos < n:
        stop = min(pos + int(rng.integers(block[0], block[1] + 1)), n)
        if stop - pos >= 2:
            spans.append((pos, stop))
        pos = stop + int(rng.integers(street[0], street[1] + 1))
    return spans


def _split(start: int, stop: int, rng: np.random.Generator) -> list:
    """One or two lots along a block side (two only when each gets at least 2 voxels)."""
    if stop - start >= 4 and rng.random() < 0.6:
        cut = int(rng.integers(start + 2, stop - 1))
        return [(start, cut), (cut, stop)]
    return [(start, stop)]


def _lots(shape: tuple, rng: np.random.Generator, stretch: float = 1.0, street: tuple = (1, 2)) -> tuple:
    """Lots as int rows [x0, x1, y0, y1, block id] and the street mask [X, Y] (True = street).
    `stretch` > 1 lengthens the blocks along y: long blocks, anisotropic street corridors. Street
    widths are drawn from `street` (voxels); maps under 24 voxels across get 1-voxel streets."""
    nx, ny = shape[0], shape[1]
    block = (max(2, round(min(nx, ny) / 13)), max(3, round(min(nx, ny) / 6.5)))
    long_block = (round(block[0] * stretch), round(block[1] * stretch))
    street = street if min(nx, ny) >= 24 else (1, 1)
    rows, street_mask = [], np.ones((nx, ny), dtype=bool)
    xs, ys = _spans(nx, rng, block, street), _spans(ny, rng, long_block, street)
    for b, ((x0, x1), (y0, y1)) in enumerate((x, y) for x in xs for y in ys):
        street_mask[x0:x1, y0:y1] = False
        rows += [(a0, a1, b0, b1, b) for a0, a1 in _split(x0, x1, rng) for b0, b1 in _split(y0, y1, rng)]
    return np.array(rows, dtype=np.int64).reshape(-1, 5), street_mask


def _paint(lots: np.ndarray, values: np.ndarray, shape: tuple) -> np.ndarray:
    """Height map [X, Y]: each lot's footprint painted with its value, streets 0."""
    out = np.zeros(shape[:2], dtype=values.dtype)
    for (x0, x1, y0, y1, _), v in zip(lots, values):
        out[x0:x1, y0:y1] = v
    return out


def _columns(heights: np.ndarray, nz: int) -> np.ndarray:
    return np.arange(nz)[None, None, :] < heights[..., None]


def _check_shape(shape) -> tuple[int, int, int]:
    shape = tuple(int(s) for s in shape)
    if len(shape) != 3 or min(shape[:2]) < 6 or shape[2] < 3:
        raise ValueError(f"map shape must be (X, Y, Z) with X, Y >= 6 and Z >= 3, got {shape}")
    return shape


# ----- urban canyon ---------------------------------------------------------------------------
def urban_canyon(density: float, seed: int, shape=STAGE5_SHAPE) -> VoxelMap:
    """A 2.5-D street grid: columns from the ground, heights drawn per block, streets free.

    Heights are raw per-block draws times one scale, found by bisection so that the occupied
    fraction matches `density`. Columns stop one voxel below the ceiling, so the top layer is free
    and every free voxel reaches it straight up: the free space is one component.
    """
    shape = _check_shape(shape)
    nz = shape[2]
    rng = np.random.default_rng(seed)
    lots, _ = _lots(shape, rng, stretch=1.6, street=(2, 3))
    n_blocks = int(lots[:, 4].max()) + 1
    block_height = rng.lognormal(0.0, 0.55, n_blocks)
    raw = block_height[lots[:, 4]] * rng.uniform(0.75, 1.25, len(lots))
    raw[rng.random(len(lots)) < 0.2] = 0.0  # plazas and parks
    raw_map = _paint(lots, raw, shape)
    total = float(np.prod(shape))
    max_density = float((raw_map > 0).sum()) * (nz - 1) / total
    if not 0.0 < density <= max_density:
        raise ValueError(
            f"urban_canyon density {density} is not reachable on shape {shape} with seed {seed}; "
            f"use a density in (0, {max_density:.3f}] (the SPEC range is 0.08-0.24)"
        )

    def heights(scale: float) -> np.ndarray:
        return np.clip(np.rint(scale * raw_map), 0, nz - 1)

    lo, hi = 0.0, (nz - 1) / raw[raw > 0].min() + 1.0
    for _ in range(60):  # density(scale) is a non-decreasing step function
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if heights(mid).sum() / total < density else (lo, mid)
    scale = min((lo, hi), key=lambda s: abs(heights(s).sum() / total - density))
    occupancy = _columns(heights(scale).astype(np.int64), nz)
    params = {"shape": list(shape), "density": density, "height_scale": scale}
    return _finish(occupancy, f"canyon_{density:g}_seed{seed}", "urban_canyon", seed, params)


# ----- cluttered city (Stage 5, tiny) ---------------------------------------------------------
def _city(shape: tuple, seed: int, band_targets: tuple[float, float, float], clutter_share: float):
    """Buildings plus aerial clutter, built to hit the occupancy of each altitude third.

    Buildings (columns from the ground, taller downtown) are added lot by lot while no band passes
    its target and the upper bands stay under (1 - clutter_share) of theirs. Then aerial clutter --
    cantilevered upper floors, skybridges, crane jibs, floating blocks -- fills the upper bands.
    Nothing is added below the mid band, so the streets stay open at ground level.
    """
    shape = _check_shape(shape)
    nx, ny, nz = shape
    rng = np.random.default_rng(seed)
    edges = [0, round(nz / 3), round(2 * nz / 3), nz]  # the bands of VoxelMap.stats
    band_of_z = np.searchsorted(edges, np.arange(nz), side="right") - 1
    target = np.array([band_targets[b] * nx * ny * (edges[b + 1] - edges[b]) for b in range(3)])
    lots, _ = _lots(shape, rng)
    centre = rng.uniform(0.3, 0.7, 2) * (nx, ny)
    lot_centre = np.stack([(lots[:, 0] + lots[:, 1]) / 2, (lots[:, 2] + lots[:, 3]) / 2], 1)
    downtown = np.exp(-((np.linalg.norm(lot_centre - centre, axis=1) / (0.35 * max(nx, ny))) ** 2))
    tower = rng.random(len(lots)) < 0.15 + 0.55 * downtown
    n_lots = len(lots)
    height = np.where(tower, rng.uniform(0.7, 1.0, n_lots) * (nz - 1), rng.uniform(0.15, 0.6, n_lots) * nz)
    height = np.clip(np.rint(height), 1, nz - 1).astype(np.int64)

    occ = np.zeros(shape, dtype=bool)
    count = np.zeros(3)
    column_cap = target * np.array([1.0, 1.0 - clutter_share, 1.0 - clutter_share])
    # Tallest first, each cut down to what the caps still allow: towers take the upper bands' share,
    # mid-rise what is left of it, low-rise the rest of the low band; lots that fit nothing stay empty.
    for i in np.argsort(-height * rng.uniform(0.4, 1.6, n_lots), kind="stable"):
        x0, x1, y0, y1, _ = lots[i]
        for h in range(height[i], 0, -1):
            add = np.bincount(band_of_z[:h], minlength=3) * (x1 - x0) * (y1 - y0)
            if np.all((add == 0) | (count + add <= column_cap + 0.5 * add)):
                occ[x0:x1, y0:y1, :h] = True
                count += add
                break
    roofs = occ.sum(2)
    built = [i for i in range(len(lots)) if roofs[lots[i, 0], lots[i, 2]] > 0]

    def candidate() -> list:
        """Boxes (x0, x1, y0, y1, z0, z1) of one clutter item, added all or nothing."""
        kind = rng.choice(4, p=[0.35, 0.25, 0.15, 0.25])
        zlo = edges[1]
        if kind < 3 and built:
            x0, x1, y0, y1, _ = lots[built[rng.integers(len(built))]]
            h = int(roofs[x0, y0])
            axis, sign = int(rng.integers(2)), int(rng.choice((-1, 1)))
            rect = [[x0, x1], [y0, y1]]
            lo, hi = rect[axis]
            if kind == 0 and h > zlo + 1:  # cantilevered upper floors, one voxel out over the street
                rect[axis] = [hi, hi + 1] if sign > 0 else [lo - 1, lo]
                return [(*rect[0], *rect[1], int(rng.integers(max(zlo, h // 2), h)), h)]
            if kind == 1 and h > zlo:  # skybridge across the street to the facing building
                z, cell = int(rng.integers(zlo, h)), [(x0 + x1) // 2, (y0 + y1) // 2]
                start = hi if sign > 0 else lo - 1
                for k in range(5):
                    cell[axis] = start + sign * k
                    if not (0 <= cell[0] < nx and 0 <= cell[1] < ny):
                        break
                    if occ[cell[0], cell[1], z]:
                        if k == 0:
                            break
                        rect = [[cell[0], cell[0] + 1], [cell[1], cell[1] + 1]]
                        ends = sorted((start, start + sign * (k - 1)))
                        rect[axis] = [ends[0], ends[1] + 1]
                        return [(*rect[0], *rect[1], z, z + 1)]
            if kind == 2 and edges[2] - 1 <= h < nz - 1:  # crane: mast on a roof corner, long jib
                top = int(min(h + rng.integers(1, 3), nz - 1))
                length = int(rng.integers(4, 9))
                rect = [[x0, x0 + 1], [y0, y0 + 1]]
                c = rect[axis][0]
                rect_jib = [list(r) for r in rect]
                rect_jib[axis] = [c, c + length] if sign > 0 else [c - length + 1, c + 1]
                return [(*rect[0], *rect[1], h, top), (*rect_jib[0], *rect_jib[1], top - 1, top)]
        sx, sy, sz = (int(v) for v in rng.integers(1, 4, 3))  # a floating block (signage, gantry)
        sz = min(sz, 2)
        z0 = int(rng.integers(zlo, max(zlo + 1, nz - sz)))
        x0, y0 = int(rng.integers(0, nx)), int(rng.integers(0, ny))
        return [(x0, x0 + sx, y0, y0 + sy, z0, min(z0 + sz, nz - 1))]

    _fill_to_targets(occ, count, target, candidate, edges, band_of_z)
    return occ


def _fill_to_targets(occ, count, target, candidate, edges, band_of_z) -> None:
    """Add ``candidate()``'s clutter to ``occ`` (in place, ``count`` with it) while it fits every
    band's target, until the upper bands are within a voxel or two of theirs."""
    nx, ny, nz = occ.shape
    slack = 2.0  # voxels: stop as close to the targets as single-voxel items allow
    for _ in range(20000):
        if np.all(count[1:] >= target[1:] - slack):
            break
        lo_hi = np.array(candidate(), dtype=np.int64).reshape(-1, 3, 2)
        lo_hi[:, :, 0] = np.maximum(lo_hi[:, :, 0], (0, 0, edges[1]))
        lo_hi[:, :, 1] = np.minimum(lo_hi[:, :, 1], (nx, ny, nz - 1))  # the top layer stays free
        lo_hi = lo_hi[(lo_hi[:, :, 1] > lo_hi[:, :, 0]).all(1)]
        if not len(lo_hi):
            continue
        corner, far = lo_hi[:, :, 0].min(0), lo_hi[:, :, 1].max(0)
        trial = np.zeros(far - corner, dtype=bool)
        for (x0, x1), (y0, y1), (z0, z1) in lo_hi - corner[None, :, None]:
            trial[x0:x1, y0:y1, z0:z1] = True
        window = (slice(corner[0], far[0]), slice(corner[1], far[1]), slice(corner[2], far[2]))
        trial &= ~occ[window]
        add = np.bincount(band_of_z[corner[2] : far[2]], weights=trial.sum((0, 1)), minlength=3)
        if add.sum() and np.all((add == 0) | (count + add <= target)):
            occ[window] |= trial
            count += add


def stage5_map(seed: int = DEFAULT_STAGE5_SEED) -> VoxelMap:
    """The fixed Stage-5 city (52 x 52 x 18, 6 m voxels) of SPEC §1; a fresh copy per call."""
    return _stage5_cached(int(seed)).copy()


@functools.lru_cache(maxsize=4)
def _stage5_cached(seed: int) -> VoxelMap:
    params = {"shape": list(STAGE5_SHAPE), "band_targets": list(STAGE5_BAND_TARGETS), "clutter_share": 0.25}
    occ = _city(STAGE5_SHAPE, seed, STAGE5_BAND_TARGETS, params["clutter_share"])
    return _finish(occ, "stage5", "city", seed, params)


def tiny_map(seed: int = 0, shape=(16, 16, 6), density: float = 0.12) -> VoxelMap:
    """A small cluttered city for tests: the Stage-5 generator with its band profile scaled to
    `density` (the occupied fraction is the mean of the three band occupancies)."""
    profile = np.array(STAGE5_BAND_TARGETS) / np.mean(STAGE5_BAND_TARGETS)
    if not 0.0 < density * profile.max() < 0.6:
        raise ValueError(f"tiny_map density must be in (0, {0.6 / profile.max():.2f}), got {density}")
    targets = tuple(round(float(t), 6) for t in density * profile)
    params = {"shape": list(shape), "band_targets": targets, "clutter_share": 0.25}
    return _finish(_city(shape, seed, targets, 0.25), "tiny", "city", seed, params)


def _finish(occupancy: np.ndarray, name: str, generator: str, seed: int, params: dict) -> VoxelMap:
    # Through JSON, so the meta equals what a saved file gives back (lists, not tuples).
    meta = json.loads(json.dumps({"name": name, "generator": generator, "seed": int(seed), "params": params}))
    voxel_map = VoxelMap(occupancy, voxel_size=VOXEL_SIZE, meta=meta)
    voxel_map.meta["stats"] = voxel_map.stats()
    return voxel_map


# ----- by name --------------------------------------------------------------------------------
NAMED_MAPS = {
    "stage5": stage5_map,
    "tiny": tiny_map,
    "tiny_canyon": lambda: urban_canyon(0.12, 0, shape=(16, 16, 6)),
    **{name: functools.partial(urban_canyon, d, s) for name, (d, s) in ZERO_SHOT_MAPS.items()},
}


def load_map(name_or_path: str | os.PathLike) -> VoxelMap:
    """A map by name (`NAMED_MAPS`) or from a `.npz` file written by `VoxelMap.save`."""
    text = os.fspath(name_or_path)
    if text in NAMED_MAPS:
        voxel_map = NAMED_MAPS[text]()
        voxel_map.meta["name"] = text
        return voxel_map
    if text.endswith(".npz") or os.sep in text or Path(text).is_file():
        return VoxelMap.load(text)
    known = ", ".join(NAMED_MAPS)
    raise UnknownMapError(f"unknown map {text!r}; use one of {known} or a path to a .npz file")


__all__ = [
    "DEFAULT_STAGE5_SEED",
    "MapFormatError",
    "NAMED_MAPS",
    "UnknownMapError",
    "ZERO_SHOT_MAPS",
    "load_map",
    "stage5_map",
    "tiny_map",
    "urban_canyon",
]
