"""Per-map tables of the environment itself (the planner and sensing own theirs).

Built once per map and shared by every sub-environment: the flat occupancy grid for O(1) blocked
tests, the spawn candidates, and the coarse exploration cells (coverage bit masks, goal points for
frontier allocation, byte look-up weights for the explored-space ratio).

Exploration cells (project choice, see docs/environment.md): the grid is cut into cubes of
``cell_voxels``^3 voxels (3 -> 18 m cells, 18 x 18 x 6 = 1,944 cells on the Stage-5 map). A cell
counts as explored once its centre has been within the visibility range of the centre of a
pursuer's voxel; all of its free voxels then count as explored. The per-env explored mask is one
bit per cell (31 int64 words = 248 bytes on Stage 5), and a step ORs in one precomputed word row
per pursuer, so the update costs O(agents x words) whatever the range.

Frontier goal cells are coarser (``goal_cell_voxels``^3, 6 -> 36 m, 9 x 9 x 3 = 243 on Stage 5)
so that goal allocation scores a few hundred candidates, not thousands.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from pursuit.world import cache as table_cache
from pursuit.world.voxel_map import VoxelMap

WORD_BITS = 64


class MapTables:
    """Everything the game needs from one map, on one device."""

    def __init__(
        self,
        voxel_map: VoxelMap,
        visibility_range: float,
        cell_voxels: int = 3,
        goal_cell_voxels: int = 6,
        device="cpu",
        cache_dir=None,
        push_radius: float = 12.0,
    ):
        if cell_voxels < 1 or goal_cell_voxels < 1:
            raise ValueError(
                f"exploration and goal cells need >= 1 voxel, got {cell_voxels}, {goal_cell_voxels}"
            )
        self.device = torch.device(device)
        self.map_hash = voxel_map.content_hash()
        self.cache_override = cache_dir
        self.voxel_size = voxel_map.voxel_size
        self.shape = tuple(voxel_map.shape)
        occ = voxel_map.occupancy
        self.occupancy_flat = occ.reshape(-1).to(self.device)
        self.extent = torch.tensor(self.shape, dtype=torch.float32, device=self.device) * self.voxel_size
        self._shape_t = torch.tensor(self.shape, dtype=torch.long, device=self.device)
        self._strides = torch.tensor(
            [self.shape[1] * self.shape[2], self.shape[2], 1], dtype=torch.long, device=self.device
        )
        largest = voxel_map.largest_free_component()
        self.spawn_voxels, self.spawn_clear = _spawn_candidates(occ, largest)
        self.spawn_voxels = self.spawn_voxels.to(self.device)
        self._build_cells(occ, largest, visibility_range, cell_voxels, goal_cell_voxels)
        self.evader_push = _push_field(occ, self.voxel_size, push_radius).to(self.device)
        self.neighbour_bits = _neighbour_bits(occ).reshape(-1).to(self.device)
        self._box_select = _box_select().to(self.device)

    # ----- blocked tests --------------------------------------------------------------------
    def voxel_of(self, points: torch.Tensor) -> torch.Tensor:
        return torch.floor(points / self.voxel_size).long()

    def flat_voxel(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(flat voxel index clamped into the grid, inside-the-world flag) of world points."""
        idx = self.voxel_of(points)
        inside = ((idx >= 0) & (idx < self._shape_t)).all(-1)
        idx = torch.minimum(idx.clamp(min=0), self._shape_t - 1)
        return (idx * self._strides).sum(-1), inside

    def blocked(self, points: torch.Tensor) -> torch.Tensor:
        """True where a point is in an occupied voxel or outside the world."""
        flat, inside = self.flat_voxel(points)
        return ~inside | rows_at(self.occupancy_flat, flat)

    def voxel_centre(self, idx: torch.Tensor) -> torch.Tensor:
        return (idx.to(torch.float32) + 0.5) * self.voxel_size

    def clearance(self, points: torch.Tensor) -> torch.Tensor:
        """Exact clearance [...] of world points [..., 3], capped at one voxel edge: the distance to
        the nearest occupied voxel's box or to the world boundary, min(that, voxel_size).

        Any box beyond a point's 26 neighbour voxels is at least a voxel edge away, so the clearance
        under the cap is the distance to the nearest occupied box among those 27 (the point's own
        included: 0 inside one), and the table it needs is one 27-bit occupancy mask per voxel
        (`neighbour_bits`, outside the world counting as occupied). The per-axis distance to the
        box at offset -1 / 0 / +1 is the distance to the voxel's lower face / 0 / the upper face.
        Points outside the world have clearance 0.
        """
        s = self.voxel_size
        flat, inside = self.flat_voxel(points)
        local = points - torch.floor(points / s) * s  # [..., 3] in [0, s)
        per_axis = torch.stack((local, torch.zeros_like(local), s - local), -1).square()  # [..., 3, 3]
        # d2[..., k] for the 27 offsets (dx, dy, dz) in lexicographic order: sum of the axis terms.
        d2 = per_axis.flatten(-2) @ self._box_select  # [..., 27]
        bits = rows_at(self.neighbour_bits, flat)
        occupied = (bits.unsqueeze(-1) >> torch.arange(27, device=bits.device)) & 1
        d2 = torch.where(occupied.bool(), d2, torch.full_like(d2, s * s))
        return torch.where(inside, d2.amin(-1).sqrt(), torch.zeros_like(d2[..., 0]))

    # ----- exploration cells and frontier goal cells ------------------------------------------
    def _build_cells(self, occ, largest, visibility_range, cell_voxels, goal_cell_voxels):
        X, Y, Z = self.shape
        grid = torch.stack(
            torch.meshgrid(torch.arange(X), torch.arange(Y), torch.arange(Z), indexing="ij"), -1
        )
        voxels = grid.reshape(-1, 3)
        centres = (voxels.to(torch.float64) + 0.5) * self.voxel_size
        cell_of_voxel, cell_centre, self.num_cells = _cells(voxels, centres, self.shape, cell_voxels)
        self.num_words = -(-self.num_cells // WORD_BITS)
        free = ~occ.reshape(-1)
        free_count = torch.bincount(cell_of_voxel, weights=free.double(), minlength=self.num_cells)
        self.free_total = float(free_count.sum())
        self.cell_of_voxel = cell_of_voxel.to(self.device)

        # Frontier goal cells (coarser, so allocation scores few candidates): the goal point of a
        # goal cell is its largest-component voxel nearest to the cell centre; the goal cell is a
        # candidate while the exploration cell holding that point is unexplored.
        goal_of_voxel, goal_centre, num_goals = _cells(voxels, centres, self.shape, goal_cell_voxels)
        in_comp = largest.reshape(-1)
        d_centre = (centres - goal_centre[goal_of_voxel]).norm(dim=-1)
        d_centre = torch.where(in_comp, d_centre, torch.full_like(d_centre, float("inf")))
        best = torch.full((num_goals,), float("inf"), dtype=torch.float64).scatter_reduce(
            0, goal_of_voxel, d_centre, reduce="amin"
        )
        is_best = (d_centre == best[goal_of_voxel]) & in_comp
        # Among ties the highest flat voxel index wins (a deterministic scatter of indices).
        pick = torch.full((num_goals,), -1, dtype=torch.long).scatter_reduce(
            0, goal_of_voxel, torch.where(is_best, torch.arange(len(voxels)), -1), reduce="amax"
        )
        keep = pick >= 0
        if not keep.any():
            raise ValueError("the map has no free voxel for frontier goals; check the map")
        self.goal_points = centres[pick[keep]].to(torch.float32).to(self.device)  # [G, 3]
        self.goal_explore_cell = cell_of_voxel[pick[keep]].to(self.device)  # [G]
        self.num_goals = int(keep.sum())

        # Coverage words [V, W]: bit c of row v set iff cell c's centre is within range of voxel v.
        pad = self.num_words * WORD_BITS - self.num_cells
        key = f"env_coverage_{self.map_hash}_r{visibility_range:g}_c{cell_voxels}.pt"
        path = table_cache.cache_dir(self.cache_override) / key
        shape = (len(centres), self.num_words)
        coverage = table_cache.load_table(
            path, lambda t: table_cache.tensor_problem(t, torch.int64, shape), "coverage"
        )
        if coverage is None:
            coverage = _coverage_words(centres, cell_centre, visibility_range, self.num_words, pad)
            table_cache.save_table(coverage, path)
        self.coverage = coverage.to(self.device)

        # Byte look-up for the explored ratio: byte b of the packed mask (little-endian words) holds
        # cells 8b .. 8b+7; weight[b, v] = free voxels of the cells whose bits are set in v / total.
        n_bytes = self.num_words * 8
        fc = F.pad(free_count, (0, pad)).reshape(n_bytes, 8)
        bits = (torch.arange(256).unsqueeze(-1) >> torch.arange(8)) & 1  # [256, 8]
        weight = fc @ bits.double().T / max(self.free_total, 1.0)  # [n_bytes, 256]
        self.byte_weight = weight.to(torch.float32).reshape(-1).to(self.device)
        self._byte_offset = (torch.arange(n_bytes, dtype=torch.int32) * 256).to(self.device)

    def push_at(self, points: torch.Tensor) -> torch.Tensor:
        """Obstacle repulsion [..., 3] at world points (the field of the voxel holding each point)."""
        flat, _ = self.flat_voxel(points)
        return rows_at(self.evader_push, flat)

    def cover_words(self, points: torch.Tensor) -> torch.Tensor:
        """Coverage word rows [..., W] of world points [..., 3] (each point's voxel)."""
        flat, _ = self.flat_voxel(points)
        return rows_at(self.coverage, flat)

    def explored_ratio(self, words: torch.Tensor) -> torch.Tensor:
        """Explored-space ratio [...] of packed explored masks [..., W] (int64)."""
        lead = words.shape[:-1]
        # int32 indices and index_select: the same values as indexing with int64 indices, at a
        # third of the time on the CPU (half the index bytes, no advanced-indexing machinery).
        rows = words.contiguous().view(torch.uint8).reshape(*lead, words.shape[-1] * 8).to(torch.int32)
        rows.add_(self._byte_offset)
        return self.byte_weight.index_select(0, rows.view(-1)).view(rows.shape).sum(-1)

    def unpack(self, words: torch.Tensor) -> torch.Tensor:
        """Bool mask [..., C] of packed masks [..., W]."""
        shifts = torch.arange(WORD_BITS, device=words.device)
        bits = (words.unsqueeze(-1) >> shifts) & 1
        return bits.reshape(*words.shape[:-1], -1)[..., : self.num_cells].bool()

    def goal_unexplored(self, words: torch.Tensor) -> torch.Tensor:
        """bool [..., G]: goal cells whose goal point lies in a still unexplored cell."""
        cells = self.goal_explore_cell.expand(*words.shape[:-1], -1)
        return ~self.cell_bit(words, cells)

    def cell_bit(self, words: torch.Tensor, cell: torch.Tensor) -> torch.Tensor:
        """Whether cells [..., K] are set in packed masks [..., W]."""
        w = words.gather(-1, cell // WORD_BITS)
        return ((w >> (cell % WORD_BITS)) & 1).bool()

    def to(self, device) -> MapTables:
        device = torch.device(device)
        for name, value in list(vars(self).items()):
            if isinstance(value, torch.Tensor):
                setattr(self, name, value.to(device))
        self.device = device
        return self


def rows_at(table: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """``table[index]`` for a row table [V, ...] and any index shape, by ``index_select`` on the
    flat index: the same rows, faster on the CPU than advanced indexing."""
    return table.index_select(0, index.reshape(-1)).view(*index.shape, *table.shape[1:])


def _cells(voxels, centres, shape, edge):
    """(cell index of every voxel, cell centres [C, 3], C) for cubes of ``edge`` voxels; a cell's
    centre is the mean of its in-grid voxel centres (edge cells may be cut by the grid)."""
    cx, cy, cz = (-(-n // edge) for n in shape)
    c3 = voxels // edge
    cell = (c3[:, 0] * cy + c3[:, 1]) * cz + c3[:, 2]
    num = cx * cy * cz
    count = torch.bincount(cell, minlength=num).double().clamp(min=1.0)
    centre = torch.zeros(num, 3, dtype=torch.float64).index_add_(0, cell, centres) / count.unsqueeze(-1)
    return cell, centre, num


def _coverage_words(centres, cell_centre, visibility_range, num_words, pad) -> torch.Tensor:
    byte_bits = (2.0 ** torch.arange(8)).to(torch.float32)
    cell_sq = cell_centre.square().sum(-1)
    rows = []
    r2 = visibility_range**2 + 1e-6
    for chunk in torch.split(centres, 8192):  # chunked only to bound the [chunk, C] matrix
        d2 = chunk.square().sum(-1, keepdim=True) + cell_sq - 2.0 * chunk @ cell_centre.T
        near = F.pad(d2 <= r2, (0, pad)).reshape(len(chunk), num_words * 8, 8)
        packed = (near.to(torch.float32) @ byte_bits).to(torch.uint8)
        rows.append(packed.view(torch.int64))  # little-endian bytes -> words, as explored_ratio reads them
    return torch.cat(rows)


def _push_field(occ: torch.Tensor, voxel_size: float, radius: float) -> torch.Tensor:
    """Per-voxel obstacle repulsion [V, 3] for the repulsive evader: the sum over occupied voxels
    (and voxels outside the world) u whose centre lies within ``radius`` + half a voxel of voxel v's
    centre of unit(c_v - c_u) * (reach - |c_v - c_u|) / reach. One 3-D convolution per map replaces
    an evader LiDAR per step (project choice; voxel resolution is enough for a scripted evader)."""
    reach = radius + 0.5 * voxel_size
    k = int(math.ceil(reach / voxel_size))
    o = torch.arange(-k, k + 1, dtype=torch.float64)
    off = torch.stack(torch.meshgrid(o, o, o, indexing="ij"), 0)  # [3, K, K, K] offsets u - v, voxels
    d = off.norm(dim=0) * voxel_size
    weight = ((reach - d) / reach).clamp(min=0.0)
    weight[k, k, k] = 0.0
    kernel = -off / off.norm(dim=0).clamp(min=1e-9) * weight  # points from u back to v
    padded = F.pad(occ.double()[None, None], (k,) * 6, value=1.0)
    push = F.conv3d(padded, kernel.unsqueeze(1))[0]  # [3, X, Y, Z]
    return push.permute(1, 2, 3, 0).reshape(-1, 3).to(torch.float32)


def _neighbour_bits(occ: torch.Tensor) -> torch.Tensor:
    """int32 [X, Y, Z]: bit k set where the k-th of the 27 offsets (dx, dy, dz) in {-1, 0, 1}^3,
    lexicographic, from a voxel is occupied or outside the world (see `MapTables.clearance`)."""
    X, Y, Z = occ.shape
    padded = F.pad(occ.to(torch.int32)[None, None], (1, 1, 1, 1, 1, 1), value=1)[0, 0]
    bits = torch.zeros(X, Y, Z, dtype=torch.int32)
    k = 0
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dz in (-1, 0, 1):
                bits |= padded[1 + dx : 1 + dx + X, 1 + dy : 1 + dy + Y, 1 + dz : 1 + dz + Z] << k
                k += 1
    return bits


def _box_select() -> torch.Tensor:
    """[9, 27] 0/1 matrix: row 3a + j (axis a, offset j in -1, 0, 1) feeds the offsets whose a-th
    component is j, so per-axis squared distances [..., 3, 3] flattened times it give the 27 boxes'."""
    sel = torch.zeros(9, 27)
    k = 0
    for dx in range(3):
        for dy in range(3):
            for dz in range(3):
                for axis, j in enumerate((dx, dy, dz)):
                    sel[3 * axis + j, k] = 1.0
                k += 1
    return sel


def spawn_room_problem(voxel_map: VoxelMap) -> str | None:
    """Why a map cannot host the game, or None: the team starts around a clear voxel (free, its 26
    neighbours free and inside the world) of the largest free component, so a map without one (all
    occupied, or too small or cramped for the team's spawn square) is refused at load."""
    largest = voxel_map.largest_free_component()
    if not largest.any():
        return "has no free voxel"
    _, clear = _spawn_candidates(voxel_map.occupancy, largest)
    if not clear:
        return "has no free voxel whose 26 neighbours are free, which the team's spawn needs"
    return None


def _spawn_candidates(occ: torch.Tensor, largest: torch.Tensor) -> torch.Tensor:
    """(voxels [S, 3], clear) of the largest free component whose 26 neighbours are free and inside
    the world (clear = True); on maps too small for such clearance, the whole component (False)."""
    padded = F.pad(occ.float()[None, None], (1, 1, 1, 1, 1, 1), value=1.0)
    near_obstacle = F.max_pool3d(padded, kernel_size=3, stride=1)[0, 0] > 0
    clear = largest & ~near_obstacle
    chosen = clear if clear.any() else largest
    if not chosen.any():
        raise ValueError("the map has no free voxel to spawn in; check the map file or generator")
    return chosen.nonzero(), bool(clear.any())
