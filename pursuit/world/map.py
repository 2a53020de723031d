"""`pursuit-map`: preview, describe and save voxel maps.

    pursuit-map list
    pursuit-map table                 # Markdown statistics of every named map (docs/world.md)
    pursuit-map seed-search           # rank Stage-5 seeds against the SPEC targets
    pursuit-map preview stage5 --out stage5.png
    pursuit-map stats canyon_0.16
    pursuit-map save stage5 --out maps/stage5.npz

NAME is a generator name (see `list`) or a path to a `.npz` map file. Bad input (an unknown name,
a corrupt file) prints one line to stderr and exits with status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from pursuit.front_door import run_command
from pursuit.world.maps import NAMED_MAPS, STAGE5_BAND_TARGETS, load_map, stage5_map
from pursuit.world.voxel_map import VoxelMap


def preview_figure(voxel_map: VoxelMap, slices: int = 6):
    """A matplotlib figure: a 3D view of the occupied voxels coloured by height, beside `slices`
    horizontal cuts spread over the altitude range (two per altitude third for the default 6)."""
    import matplotlib  # heavy to import; loaded only when used

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # heavy to import; loaded only when used
    from matplotlib import cm, colors  # heavy to import; loaded only when used

    occ = voxel_map.occupancy.numpy()
    nx, ny, nz = occ.shape
    size = voxel_map.voxel_size
    stats = voxel_map.stats()
    norm = colors.Normalize(vmin=0, vmax=nz * size)
    cmap = matplotlib.colormaps["viridis"]

    if nz <= slices:
        levels = np.arange(nz)
    else:  # evenly spread, away from the floor and the (always free) ceiling
        levels = np.unique(np.linspace(0, nz - 1, slices + 2)[1:-1].round().astype(int))
    columns = (len(levels) + 1) // 2
    fig = plt.figure(figsize=(8.5 + 2.8 * columns, 8.2), layout="constrained")
    grid = fig.add_gridspec(2, 2 + columns, width_ratios=[1.25, 1.25] + [1] * columns)
    ax3d = fig.add_subplot(grid[:, :2], projection="3d")
    heights = (np.arange(nz)[None, None, :] + 0.5) * size * np.ones(occ.shape)
    face = cmap(norm(heights))
    # Voxel edges in metres, so the axes read as world coordinates.
    ex, ey, ez = np.meshgrid(*(np.arange(n + 1) * size for n in occ.shape), indexing="ij")
    ax3d.voxels(ex, ey, ez, occ, facecolors=face, edgecolor=(0, 0, 0, 0.15), linewidth=0.2)
    ax3d.set_box_aspect((nx, ny, nz), zoom=1.2)
    ax3d.view_init(elev=32, azim=-58)
    ax3d.set_xlabel("x east [m]")
    ax3d.set_ylabel("y north [m]")
    ax3d.set_zticks(np.arange(0, nz * size + 1, 3 * size if nz > 6 else size))
    mappable = cm.ScalarMappable(norm=norm, cmap=cmap)
    fig.colorbar(mappable, ax=ax3d, shrink=0.5, pad=0.08, location="left", label="height z [m]")

    for panel, z in enumerate(levels):
        ax = fig.add_subplot(grid[panel % 2, 2 + panel // 2])
        # Occupied voxels in the colour of their height, free space white: streets read as white lines.
        rgba = np.where(occ[:, :, z, None], cmap(norm((z + 0.5) * size)), 1.0).transpose(1, 0, 2)
        ax.imshow(rgba, origin="lower", extent=(0, nx * size, 0, ny * size), interpolation="nearest")
        share = occ[:, :, z].mean()
        ax.set_title(f"z = {z} ({z * size:.0f}-{(z + 1) * size:.0f} m): {share:.0%} occupied", fontsize=10)
        ax.tick_params(labelsize=7)
    bands = " / ".join(f"{b:.1%}" for b in stats["band_occupancy"])
    name = voxel_map.meta.get("name", "map")
    fig.suptitle(
        f"{name}: {nx}x{ny}x{nz} voxels of {size:g} m ({nx * size:g} x {ny * size:g} x {nz * size:g} m), "
        f"occupied {stats['occupied_fraction']:.3f}, largest free component "
        f"{stats['largest_component_fraction']:.3f}, low/mid/high thirds {bands}",
        fontsize=12,
    )
    return fig


def _preview(args) -> None:
    fig = preview_figure(load_map(args.name), slices=args.slices)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=args.dpi)
    print(out)


def _stats(args) -> None:
    voxel_map = load_map(args.name)
    report = {"name": voxel_map.meta.get("name"), "generator": voxel_map.meta.get("generator")}
    report |= {"seed": voxel_map.meta.get("seed"), "content_hash": voxel_map.content_hash()}
    print(json.dumps(report | voxel_map.stats(), indent=2))


def _save(args) -> None:
    load_map(args.name).save(args.out)
    print(args.out)


def _list(args) -> None:
    print("\n".join(NAMED_MAPS))


def stats_table(names) -> str:
    """A Markdown table of the statistics of the named maps, as docs/world.md shows it."""
    rows = [
        "| map | generator | seed | shape | occupied | largest free component | low / mid / high third "
        "| ground footprint | highest occupied [m] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name in names:
        m = load_map(name)
        s = m.stats()
        bands = " / ".join(f"{100 * b:.1f} %" for b in s["band_occupancy"])
        occ = m.occupancy
        top = (int(occ.any(0).any(0).nonzero().max()) + 1) * m.voxel_size if occ.any() else 0.0
        rows.append(
            f"| `{name}` | {m.meta.get('generator')} | {m.meta.get('seed')} | {'x'.join(map(str, m.shape))} "
            f"| {s['occupied_fraction']:.4f} | {s['largest_component_fraction']:.4f} | {bands} "
            f"| {occ[:, :, 0].float().mean():.3f} | {top:g} |"
        )
    return "\n".join(rows)


def _table(args) -> None:
    print(stats_table(args.names or list(NAMED_MAPS)))


def stage5_seed_score(stats: dict) -> tuple[float, float]:
    """(worst, total) deviation from the SPEC §1 targets, each in units of its tolerance (worst <= 1
    passes); inf when the largest free component is under 0.95."""
    if stats["largest_component_fraction"] < 0.95:
        return float("inf"), float("inf")
    deviations = [abs(stats["occupied_fraction"] - 0.127) / 0.01]
    deviations += [abs(b - t) / 0.015 for b, t in zip(stats["band_occupancy"], STAGE5_BAND_TARGETS)]
    return max(deviations), sum(deviations)


def _seed_search(args) -> None:
    scored = sorted((stage5_seed_score(stage5_map(seed).meta["stats"]), seed) for seed in range(args.count))
    for (worst, total), seed in scored[: args.top]:
        print(f"seed {seed}: deviation from the targets, in tolerances: worst {worst:.3f}, total {total:.3f}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pursuit-map", description="Preview, describe and save voxel maps.")
    sub = parser.add_subparsers(dest="command", required=True)
    name_help = "a map name (see `pursuit-map list`) or a path to a .npz map file"
    preview = sub.add_parser("preview", help="write a PNG: a 3D view and altitude slices")
    preview.add_argument("name", help=name_help)
    preview.add_argument("--out", required=True, help="PNG file to write")
    preview.add_argument("--slices", type=int, default=6, help="number of altitude slices (default 6)")
    preview.add_argument("--dpi", type=int, default=90)
    preview.set_defaults(func=_preview)
    stats = sub.add_parser("stats", help="print the map's statistics as JSON")
    stats.add_argument("name", help=name_help)
    stats.set_defaults(func=_stats)
    save = sub.add_parser("save", help="write the map to a .npz file")
    save.add_argument("name", help=name_help)
    save.add_argument("--out", required=True, help=".npz file to write")
    save.set_defaults(func=_save)
    sub.add_parser("list", help="print the known map names").set_defaults(func=_list)
    table = sub.add_parser("table", help="print a Markdown table of statistics (default: all named maps)")
    table.add_argument("names", nargs="*", help=name_help)
    table.set_defaults(func=_table)
    search = sub.add_parser("seed-search", help="rank Stage-5 seeds by their distance to the SPEC targets")
    search.add_argument("--count", type=int, default=200, help="seeds 0..COUNT-1 (default 200)")
    search.add_argument("--top", type=int, default=5)
    search.set_defaults(func=_seed_search)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    # MapFormatError, UnknownMapError, an unwritable file, ...: one line
    return run_command("pursuit-map: error", lambda: args.func(args) and None)


if __name__ == "__main__":
    sys.exit(main())
