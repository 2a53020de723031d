"""The team's starts, fixed per map and settings: the formation's anchors and what an episode
starting at each one has explored and aims at, computed once and cached on disk.

`Game.spawn` draws an anchor per sub-env and looks its row up, so a reset costs no sensing.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from pursuit.env import frontier
from pursuit.env.config import EnvConfig
from pursuit.env.tables import MapTables
from pursuit.world import cache as table_cache


def team_formation(tables: MapTables, spacing: float, n: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(anchor voxels [A, 3], pursuer offsets [n, 3] in metres) of the team's start (project choice).

    The pursuers start at the centres of four clear voxels (free, with 26 free neighbours) on the
    corners of a square ``spacing`` metres wide, level, around an anchor voxel; every anchor whose
    four corners are clear is a start. Starting apart matters because the 50-D profile cannot see
    teammates, and exploration noise alone brings blind pursuers 2 m apart. Maps with no such
    square (tiny ones) fall back to an 8 m square around one clear voxel's centre, reaching into
    its free neighbours (3.6 m inside the voxel when the map has no clear voxel at all).
    """
    k = int(round(spacing / (2.0 * tables.voxel_size)))
    corners = torch.tensor([[1, 1, 0], [1, -1, 0], [-1, 1, 0], [-1, -1, 0]], device=tables.device)[:n]
    if tables.spawn_clear and k >= 1:
        clear = torch.zeros(tables.shape, dtype=torch.bool, device=tables.device)
        clear[tuple(tables.spawn_voxels.T)] = True
        padded = F.pad(clear[None, None].float(), (k, k, k, k, k, k))[0, 0] > 0
        X, Y, Z = tables.shape
        ok = torch.ones_like(clear)
        for dx, dy, dz in (corners * k).tolist():
            ok &= padded[k + dx : k + dx + X, k + dy : k + dy + Y, k + dz : k + dz + Z]
        if ok.any():
            return ok.nonzero(), (corners * k).to(torch.float32) * tables.voxel_size
    a = (2.0 / 3.0 if tables.spawn_clear else 0.3) * tables.voxel_size
    return tables.spawn_voxels, corners.to(torch.float32) * a


def start_tables(tables: MapTables, cfg: EnvConfig, anchors: torch.Tensor, offsets: torch.Tensor,
                 min_angle: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(explored words [S, W], ratios [S], frontier goals [S, N]) of an episode starting at each
    anchor of :func:`team_formation`. They depend only on the anchor (the formation is fixed), so
    they are computed once per map and settings, cached on disk like the other per-map tables,
    and a reset just looks them up. ``min_angle``: the goals' angular suppression, radians."""
    t, n, device = tables, offsets.shape[0], tables.device
    key = (
        f"v3_a{float(offsets.abs().max()):g}_ang{cfg.frontier_min_angle_deg:g}"
        f"_r{cfg.visibility_range:g}_c{cfg.explore_cell_voxels}_g{cfg.frontier_cell_voxels}"
    )
    path = table_cache.cache_dir(t.cache_override) / f"env_starts_{t.map_hash}_{key}.pt"
    num = len(anchors)

    def problem(obj) -> str | None:
        if not isinstance(obj, tuple | list) or len(obj) != 3:
            return "not a (words, ratios, goals) triple"
        expected = ((torch.int64, (num, t.num_words)), (torch.float32, (num,)), (torch.int64, (num, n)))
        for part, (dtype, shape) in zip(obj, expected):
            why = table_cache.tensor_problem(part, dtype, shape)
            if why is not None:
                return why
        return None

    cached = table_cache.load_table(path, problem, "spawn-table")  # corrupt or stale: rebuilt
    if cached is not None:
        return tuple(x.to(device) for x in cached)
    words, ratios, goals = [], [], []
    for chunk in torch.split(anchors, 2048):  # chunked only to bound memory
        pos = t.voxel_centre(chunk).unsqueeze(-2) + offsets
        alive = torch.ones(len(chunk), n, dtype=torch.bool, device=device)
        zero = torch.zeros(len(chunk), t.num_words, dtype=torch.long, device=device)
        explored = frontier.mark_explored(t, zero, pos, alive)
        words.append(explored)
        ratios.append(t.explored_ratio(explored))
        goals.append(frontier.assign_goals(t, pos, alive, explored, min_angle=min_angle))
    out = torch.cat(words), torch.cat(ratios), torch.cat(goals)
    table_cache.save_table(tuple(x.cpu() for x in out), path)
    return out
