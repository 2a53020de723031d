"""Planner benchmark on the Stage-5 map: precompute, cache load, table memory, queries/s.

Run as `python benchmarks/planner.py` (not a package: see the team notes). Prints each figure next
to its budget from SPEC section 10. `--map random` uses a seeded random 52x52x18 map at 12.7 %
occupancy (the stand-in used before `stage5_map()` existed).
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time

import torch

from pursuit.world import cache as table_cache
from pursuit.world.maps import stage5_map
from pursuit.world.planner import Planner
from pursuit.world.voxel_map import VoxelMap


def random_map(seed: int = 0) -> VoxelMap:
    generator = torch.Generator().manual_seed(seed)
    occupancy = torch.rand(52, 52, 18, generator=generator) < 0.127
    return VoxelMap(occupancy, meta={"name": f"random-0.127-seed{seed}"})


def free_points(planner: Planner, count: int, generator: torch.Generator) -> torch.Tensor:
    """Uniform world points inside voxels of the largest free component."""
    cells = planner.voxel_map.largest_free_component().nonzero()
    pick = cells[torch.randint(len(cells), (count,), generator=generator)]
    jitter = torch.rand(count, 3, generator=generator)
    return (pick.float() + jitter) * planner.voxel_size


def queries_per_second(
    fn, src: torch.Tensor, dst: torch.Tensor, min_seconds: float = 1.0
) -> tuple[float, float]:
    """(mean, best) queries/s over calls for at least `min_seconds`. On a shared machine the best
    call is the better estimate of what the code does on idle cores; the mean is what it got."""
    fn(src, dst)  # warm-up (pages of a memory-mapped table, allocator)
    calls, best, start = 0, math.inf, time.perf_counter()
    while True:
        call = time.perf_counter()
        fn(src, dst)
        now = time.perf_counter()
        calls, best = calls + 1, min(best, now - call)
        if now - start >= min_seconds and calls >= 5:
            return calls * src.shape[0] / (now - start), src.shape[0] / best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--map", choices=("stage5", "random"), default="stage5")
    parser.add_argument("--cache-dir", default=None, help="default: a fresh temporary folder (cold start)")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's own)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    try:
        voxel_map = stage5_map() if args.map == "stage5" else random_map()
    except NotImplementedError:
        print("stage5_map() is not implemented yet; falling back to --map random")
        voxel_map = random_map()
    scratch = None if args.cache_dir else tempfile.TemporaryDirectory(prefix="pursuit-planner-bench-")
    cache_dir = args.cache_dir or scratch.name  # a fresh folder, removed at exit (the file is ~0.5 GB)
    print(
        f"map {voxel_map!r}, occupied {voxel_map.occupancy.float().mean():.3f}, torch threads "
        f"{torch.get_num_threads()}, cache {cache_dir}"
    )

    start = time.perf_counter()
    planner = Planner(voxel_map, cache_dir=cache_dir)
    build = time.perf_counter() - start
    if planner.loaded_from_cache:
        print(f"tables were cached already (loaded in {build:.2f} s); pass a fresh --cache-dir to time it")
    else:
        print(f"precompute            {build:8.2f} s      target <= 60 s")

    table_cache._VERIFIED.clear()  # load as a new process would: its first load checks the checksum
    start = time.perf_counter()
    planner = Planner(voxel_map, cache_dir=cache_dir)
    load = time.perf_counter() - start
    table = planner._table
    start = time.perf_counter()
    table[:: 4096 // table.element_size()].sum()  # touch every page of the memory map once
    page_in = time.perf_counter() - start
    assert planner.loaded_from_cache
    print(
        f"cache load (mmap)     {load:8.3f} s      target <= 2 s   (with its CRC-32 check, which pages the "
        f"table in; touching it again: {page_in:.2f} s)"
    )
    print(
        f"table memory          {planner.table_bytes / 2**20:8.1f} MiB    target <= ~700 MB "
        f"({planner.num_goals} goals x {planner.num_slots} voxels x int16)"
    )

    generator = torch.Generator().manual_seed(1)
    for batch in (1024, 65536):
        src = free_points(planner, batch, generator)
        dst = free_points(planner, batch, generator)
        for name, target in (("direction", 10e6), ("distance", None)):
            mean, best = queries_per_second(getattr(planner, name), src, dst)
            goal = f"target >= {target / 1e6:.0f} M/s" if target and batch == 65536 else "no target"
            line = f"{name:9s} B={batch:<6d}    {mean / 1e6:8.2f} M/s    {goal}"
            print(f"{line:<58s} (best call {best / 1e6:.2f} M/s)")


if __name__ == "__main__":
    main()
