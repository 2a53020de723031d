"""Map generators: the Stage-5 map, urban canyons, tiny test maps, and loading by name.

(Stub written by the lead; the world helper replaces it with the real generators.)
"""

from __future__ import annotations

import os

from pursuit.world import VoxelMap

DEFAULT_STAGE5_SEED = 0
ZERO_SHOT_MAPS: dict[str, tuple[float, int]] = {}


def stage5_map(seed: int = DEFAULT_STAGE5_SEED) -> VoxelMap:
    raise NotImplementedError


def urban_canyon(density: float, seed: int, shape=(52, 52, 18)) -> VoxelMap:
    raise NotImplementedError


def tiny_map(seed: int = 0, shape=(16, 16, 6), density: float = 0.12) -> VoxelMap:
    raise NotImplementedError


def load_map(name_or_path: str | os.PathLike) -> VoxelMap:
    raise NotImplementedError
