"""Benchmark of `pursuit.world.sensing` on the Stage-5 map: table precompute, cache load, memory, and
LiDAR / line-of-sight queries per second.

    .venv/bin/python benchmarks/sensing.py [--map stage5] [--device cpu] [--threads N] [--sizes 16384 262144]

A query is one point (LiDAR: 26 rays) or one pair (line of sight). The sizes default to 4 pursuers
x 4,096 and x 65,536 sub-environments.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time

import torch

from pursuit.world import cache as table_cache
from pursuit.world.maps import load_map
from pursuit.world.sensing import Sensing

TARGETS = {"precompute_s": 20.0, "cache_load_s": 2.0, "table_mb": 250.0}


def time_call(fn, device: torch.device, min_seconds: float = 1.0) -> float:
    """Seconds per call, median of repeated timings after one warm-up call."""
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    fn()
    sync()
    times = []
    start = time.perf_counter()
    while time.perf_counter() - start < min_seconds or len(times) < 3:
        t0 = time.perf_counter()
        fn()
        sync()
        times.append(time.perf_counter() - t0)
    return sorted(times)[len(times) // 2]


def sample_free_points(sensing: Sensing, n: int, generator: torch.Generator) -> torch.Tensor:
    free = (~sensing.map.occupancy).nonzero()
    pick = free[torch.randint(len(free), (n,), generator=generator)]
    return (pick + torch.rand(n, 3, generator=generator)) * sensing.voxel_size


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--map", default="stage5")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--sizes", type=int, nargs="+", default=[4 * 4096, 4 * 65536])
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    voxel_map = load_map(args.map)
    print(f"map {voxel_map!r}, device {device}, torch threads {torch.get_num_threads()}")
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        sensing = Sensing(voxel_map, device=device, cache_dir=tmp)
        precompute = time.perf_counter() - t0
        table_cache._VERIFIED.clear()  # load as a new process would: the first load checks the checksum
        t0 = time.perf_counter()
        sensing = Sensing(voxel_map, device=device, cache_dir=tmp)
        load = time.perf_counter() - t0
        assert sensing.loaded_from_cache
    mb = sensing.table_bytes / 1e6
    for name, value in (("precompute_s", precompute), ("cache_load_s", load), ("table_mb", mb)):
        status = "ok" if value <= TARGETS[name] else "OVER"
        print(f"{name:14s} {value:10.2f}   target <= {TARGETS[name]:g}   {status}")
    gen = torch.Generator().manual_seed(0)
    for size in args.sizes:
        pos = sample_free_points(sensing, size, gen).to(device)
        yaw = (torch.rand(size, generator=gen) * 2 * math.pi).to(device)
        other = (pos + torch.randn(size, 3, generator=gen).to(device) * 30.0).clamp(min=0.0)
        lidar_s = time_call(lambda pos=pos, yaw=yaw: sensing.lidar(pos, yaw), device)
        los_s = time_call(lambda pos=pos, other=other: sensing.line_of_sight(pos, other), device)
        print(
            f"B={size:7d}  lidar {size / lidar_s / 1e6:7.3f} M points/s ({lidar_s * 1e3:8.2f} ms/call)   "
            f"line_of_sight {size / los_s / 1e6:7.3f} M pairs/s ({los_s * 1e3:8.2f} ms/call)"
        )


if __name__ == "__main__":
    main()
