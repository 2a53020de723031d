"""Geodesic guidance: shortest paths on the 26-connected free-voxel graph, answered by table look-ups.

Edges join 26-adjacent free voxels and are as long as the step between their centres (1, sqrt 2 or
sqrt 3 voxel edges: 6, 8.49, 10.39 m), so path lengths are what A* on that graph returns. Queries
take world points, use the voxels that contain them, and cost a few gathers per point: no search.

Goals are coarsened to 2x2x2 blocks (`pursuit.world.planner_tables`): the first leg leads along a shortest
path to the goal block's representative voxel, one edge from the goal, and the distance errs by at
most that edge, sqrt 3 voxel edges (10.4 m). Voxels outside the largest free component count as
unreachable. See `docs/planner.md`.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import torch

from pursuit.errors import PursuitError
from pursuit.world import cache
from pursuit.world.planner_tables import (
    CODE_ARRIVED,
    CODE_UNREACHABLE,
    DIST_BITS,
    DIST_MAX_Q,
    build_tables,
    edge_allowed,
)
from pursuit.world.voxel_map import NEIGHBOUR_OFFSETS, VoxelMap

# Per metre: how hard `direction` pulls a point back onto its hop's centre line. An offset decays as
# exp(-gain x distance flown), so 1/m leaves 5 % of it after 3 m (half a voxel); a step of 0.8 m at
# full speed times the gain stays under 1, so the pull never overshoots the line.
CENTRING_GAIN = 1.0
CACHE_FORMAT = 2  # bump when the file layout changes: old files are then ignored, not misread


class PlannerInputError(PursuitError):
    """Query points that are not world points of shape [..., 3]."""


class Planner:
    """Distance and first-leg direction between world points on one map's free-voxel graph.

    Attributes worth knowing: `loaded_from_cache` (False when this instance precomputed),
    `precompute_seconds`, `cache_path`, `num_goals`, `num_slots`, `distance_step_m`, `table_bytes`.
    """

    # Query-time tensors that move with `to()`: the cached table and the look-ups derived from it.
    _TENSORS = (
        "table",
        "slot_row",
        "goal_col",
        "rep_edge",
        "hop_lut",
        "arrived_lut",
        "valid_lut",
        "dist_lut",
        "inf_lut",
        "step_bit_lut",
        "step_bits",
        "ones3",
        "flat_strides",
    )

    def __init__(self, voxel_map: VoxelMap, device: str | torch.device = "cpu", cache_dir=None):
        self.voxel_map = voxel_map
        self.shape = voxel_map.shape
        self.voxel_size = voxel_map.voxel_size
        name = f"planner-v{CACHE_FORMAT}-{voxel_map.content_hash()}.pt"
        self.cache_path = cache.cache_dir(cache_dir) / name
        self.precompute_seconds = 0.0
        tables = self._load_cache(self.cache_path)
        self.loaded_from_cache = tables is not None
        if tables is None:
            start = time.perf_counter()
            tables = self._compute()
            self.precompute_seconds = time.perf_counter() - start
            cache.save_table(tables, self.cache_path)
        self.num_goals = int(tables["num_goals"])
        self.num_slots = int(tables["num_slots"])
        self.distance_step_m = float(tables["step_m"])
        self.rep_flat = tables["rep_flat"]  # flat voxel index of each goal block's representative
        self._install(tables)
        self.to(device)

    # ----- tables ---------------------------------------------------------------------------
    def _compute(self) -> dict:
        raw = build_tables(self.voxel_map.largest_free_component(), self.voxel_size)
        return {
            "format": CACHE_FORMAT,
            "content_hash": self.voxel_map.content_hash(),
            "shape": list(self.shape),
            "voxel_size": self.voxel_size,
            "num_goals": raw["num_goals"],
            "num_slots": raw["num_slots"],
            "step_m": raw["step_m"],
            "table": raw["table"],
            "rep_flat": raw["rep_flat"],
            "slot_of_voxel": raw["slot_of_voxel"].reshape(-1).to(torch.int32),
            "goal_of_voxel": raw["goal_of_voxel"].reshape(-1).to(torch.int32),
            "rep_edge_m": raw["rep_edge_m"].reshape(-1),
        }

    def _load_cache(self, path: Path) -> dict | None:
        """The cached tables, or None (with a warning) when the file is missing, corrupt or stale."""
        # mmap: the table is paged in on first use (and shared by processes on the same map).
        return cache.load_table(path, self._cache_problem, "planner", mmap=True)

    def _cache_problem(self, data) -> str | None:
        if not isinstance(data, dict) or data.get("format") != CACHE_FORMAT:
            return "not a planner table of this format"
        if data.get("content_hash") != self.voxel_map.content_hash() or data.get("shape") != list(self.shape):
            return "for another map"
        voxels = self.voxel_map.num_voxels
        goals, slots = int(data.get("num_goals", -1)), int(data.get("num_slots", -1))
        expect = {
            "table": (torch.int16, goals * slots + 1),
            "slot_of_voxel": (torch.int32, voxels),
            "goal_of_voxel": (torch.int32, voxels),
            "rep_edge_m": (torch.float32, voxels),
            "rep_flat": (torch.long, goals),
        }
        for name, (dtype, numel) in expect.items():
            t = data.get(name)
            if not isinstance(t, torch.Tensor) or t.dtype != dtype or t.numel() != numel:
                return f"damaged (field {name!r})"
        return None

    def _install(self, tables: dict) -> None:
        """Build the query look-ups. Voxel look-ups live on a cube of side max(X, Y, Z) + 2 with a
        border of "unreachable", so a query clamps its voxel index into it with scalar bounds and
        needs no in-bounds test. Look-ups by next-hop code have 32 rows; look-ups of distance by
        a raw entry's 16 bits (0..65535) have 65536."""
        X, Y, Z = self.shape
        side = max(self.shape) + 2
        self._side = side
        self._origin = side * side + side + 1  # padded flat index of voxel (0, 0, 0)
        table = tables["table"]
        sentinel = table.numel() - 1
        index_dtype = torch.int32 if sentinel + self.num_goals < 2**31 else torch.long

        def cube(values: torch.Tensor, fill) -> torch.Tensor:
            out = torch.full((side, side, side), fill, dtype=values.dtype)
            out[1 : X + 1, 1 : Y + 1, 1 : Z + 1] = values.reshape(X, Y, Z)
            return out.reshape(-1)

        # slot_row + goal_col indexes the table; both are `sentinel` off the component, so their sum
        # clamps onto the sentinel entry (code "unreachable").
        slot = tables["slot_of_voxel"].long()
        goal = tables["goal_of_voxel"].long()
        self._slot_row = cube(torch.where(slot >= 0, slot * self.num_goals, sentinel), sentinel).to(
            index_dtype
        )
        self._goal_col = cube(torch.where(goal >= 0, goal, sentinel), sentinel).to(index_dtype)
        self._rep_edge = cube(torch.where(slot >= 0, tables["rep_edge_m"], 0.0), 0.0)
        self._table = table

        entry = torch.arange(1 << 16, dtype=torch.int32)
        entry = torch.where(entry >= 1 << 15, entry - (1 << 16), entry)  # the int16 with these 16 bits
        code = (entry >> DIST_BITS) & 31
        offsets = torch.zeros(32, 3)
        offsets[: len(NEIGHBOUR_OFFSETS)] = NEIGHBOUR_OFFSETS.float()
        # Indexed by code: the unit vector of the hop (zero for "arrived" and "unreachable"), and
        # whether the code is "arrived" or reachable at all.
        self._hop_lut = offsets / offsets.norm(dim=-1, keepdim=True).clamp_min(1e-9)
        self._arrived_lut = (torch.arange(32) == CODE_ARRIVED).float()
        self._valid_lut = (torch.arange(32) <= CODE_ARRIVED).float()
        reachable = code <= CODE_ARRIVED
        self._dist_lut = torch.where(reachable, (entry & DIST_MAX_Q).float() * self.distance_step_m, 0.0)
        self._inf_lut = torch.where(reachable, 0.0, math.inf)
        # One step: step_bit[clamp(flat(b) - flat(a)) + reach + 1] is the bit k (0..26, lexicographic
        # offsets, 13 = no move) of b's offset from a, or 31 when b is not a or a neighbour. Inside the
        # padded cube a flat difference names the offset uniquely. step_bits[flat(a)] has bit k set
        # where offset k from a is a graph edge (no corner cutting; `edge_allowed`), so
        # (step_bits[a] >> step_bit[b - a]) & 1 says "b is a or one edge from a" in two gathers.
        self._near_reach = side * side + side + 1
        step_bit = torch.full((2 * self._near_reach + 3,), 31, dtype=torch.int32)
        steps = torch.tensor([(a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1)])
        at = (steps[:, 0] * side + steps[:, 1]) * side + steps[:, 2] + self._near_reach + 1
        step_bit[at] = torch.arange(27, dtype=torch.int32)
        self._step_bit_lut = step_bit
        component = self.voxel_map.largest_free_component()
        allowed = edge_allowed(component)
        bits = torch.zeros(self.shape, dtype=torch.int32)
        for k, o in enumerate(steps.tolist()):
            ok = allowed.get(tuple(o), torch.ones(self.shape, dtype=torch.bool))
            bits |= ok.to(torch.int32) << k
        self._step_bits = cube(torch.where(component, bits, 1 << 13), 1 << 13)
        self._ones3 = torch.ones(3)
        self._flat_strides = torch.tensor([side * side, side, 1.0])
        assert code[CODE_UNREACHABLE << DIST_BITS] == CODE_UNREACHABLE

    def to(self, device: str | torch.device) -> Planner:
        """Move every table to `device` (in place) and return the planner."""
        self.device = torch.device(device)
        for name in self._TENSORS:
            setattr(self, f"_{name}", getattr(self, f"_{name}").to(self.device))
        return self

    @property
    def table_bytes(self) -> int:
        """Bytes of every tensor the queries read."""
        return sum(
            getattr(self, f"_{n}").numel() * getattr(self, f"_{n}").element_size() for n in self._TENSORS
        )

    # ----- queries --------------------------------------------------------------------------
    def _points(self, src, dst) -> tuple[torch.Tensor, torch.Tensor, torch.Size]:
        """src and dst as contiguous float [B, 3] on the planner's device, and their leading shape."""
        src = torch.as_tensor(src, device=self.device, dtype=torch.float32)
        dst = torch.as_tensor(dst, device=self.device, dtype=torch.float32)
        if src.shape[-1:] != (3,) or dst.shape[-1:] != (3,):
            raise PlannerInputError(
                f"planner queries take world points of shape [..., 3], got src {tuple(src.shape)} and "
                f"dst {tuple(dst.shape)}; pass x, y, z in metres in the last dimension"
            )
        src, dst = torch.broadcast_tensors(src, dst)
        return src.reshape(-1, 3), dst.reshape(-1, 3), src.shape[:-1]

    def _cells(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Voxel index (float [B, 3], clamped to [-1, side - 2]) and padded flat index (int [B])."""
        index = (points * (1.0 / self.voxel_size)).floor_().clamp_(-1.0, self._side - 2.0)
        # A NaN point maps to the padding corner (unreachable) instead of an out-of-range gather.
        flat = (index @ self._flat_strides).add_(self._origin).nan_to_num_(0.0)
        return index, flat.to(self._slot_row.dtype)

    def _entry(self, src_flat: torch.Tensor, dst_flat: torch.Tensor) -> torch.Tensor:
        """The table entry (int32, sign-extended int16) for src's voxel and dst's goal block."""
        index = self._slot_row.index_select(0, src_flat) + self._goal_col.index_select(0, dst_flat)
        return self._table.index_select(0, index.clamp_(max=self._table.numel() - 1)).to(torch.int32)

    def _near(self, src_flat: torch.Tensor, dst_flat: torch.Tensor) -> torch.Tensor:
        """float [B]: 1 where dst's voxel is src's or one graph edge from it, else 0."""
        reach = self._near_reach
        diff = (dst_flat - src_flat).clamp_(-reach - 1, reach + 1).add_(reach + 1)
        bit = self._step_bit_lut.index_select(0, diff)
        return self._step_bits.index_select(0, src_flat).bitwise_right_shift_(bit).bitwise_and_(1).float()

    def direction(self, src: torch.Tensor, dst: torch.Tensor, gain: float = CENTRING_GAIN,
                  length: float = 0.0, power: float = 1.0) -> torch.Tensor:
        """Unit world-frame vector [..., 3] of the first leg of a shortest path from src to dst.

        The leg follows the hop from src's voxel v to the next voxel n on the path, pulled back onto
        the path's centre line (project choice): unit(h + gain * e), with h the hop's unit
        vector and e = centre of v - src, less its part along h once src is past the centre. A
        point off the centre line returns to it within a few metres instead of cutting the next
        turn, so a walk along `direction` keeps about half a voxel from obstacles (tested).
        When dst's voxel is v or one graph edge from it (or v is the representative of dst's
        block) it aims straight at dst. Zeros where unreachable or src == dst. ``gain`` (per metre,
        default ``CENTRING_GAIN``) is the env's ``centring_gain``; ``length`` > 0 the saturating
        pull's length, whose lateral fraction is tanh((|e| / length) ** power) (``centring_power``).
        """
        src, dst, shape = self._points(src, dst)
        src_voxel, src_flat = self._cells(src)
        _, dst_flat = self._cells(dst)
        code = self._entry(src_flat, dst_flat).bitwise_right_shift_(DIST_BITS).bitwise_and_(31)
        # Arithmetic blends, not torch.where: where and [B, 1] broadcasts cost 5-10x more on CPU.
        hop = self._hop_lut.index_select(0, code)
        off = src_voxel.add_(0.5).mul_(self.voxel_size).sub_(src)  # centre of v - src
        # Past v's centre only the part across the hop pulls; before it the whole offset does, so a
        # point entering v heads for the centre first instead of for the hop line's backward
        # extension, which leaves the box of the hop.
        along = ((off * hop) @ self._ones3).clamp_(max=0.0)
        off = off.sub_(hop * along.unsqueeze(-1))
        if length:
            # The saturating pull: lateral fraction tanh(|e| / length) of the speed, i.e. the mix
            # h + sinh(|e| / length) e / |e| (docs/planner.md, "Delay"), divided by cosh(|e| / length)
            # so that no term overflows (sinh is inf past 89 in float32; 1 / cosh is then 0).
            norm = (off * off) @ self._ones3
            norm = norm.sqrt_().clamp_min_(1e-9).unsqueeze(-1)
            u = norm / length if power == 1 else (norm / length).pow_(power)
            follow = off.mul_(torch.tanh(u) / norm).add_(hop / torch.cosh(u))
        else:
            follow = off.mul_(gain).add_(hop)
        near = self._near(src_flat, dst_flat).add_(self._arrived_lut.index_select(0, code)).clamp_(max=1.0)
        leg = torch.lerp(follow, dst - src, near.unsqueeze(-1))
        length_sq = (leg * leg) @ self._ones3
        scale = self._valid_lut.index_select(0, code).mul_(length_sq.clamp_min_(1e-18).rsqrt_())
        return (leg * scale.unsqueeze(-1)).reshape(*shape, 3)

    def distance(self, src: torch.Tensor, dst: torch.Tensor, symmetric: bool = False) -> torch.Tensor:
        """Geodesic metres [...] between the centres of the voxels holding src and dst; inf if unreachable.

        Default: the exact length d1 = d(src, rep(dst)) to the representative of dst's block, which
        errs by at most e(dst), the edge from dst to that representative (<= sqrt 3 voxel edges,
        0 when dst is one). For a fixed dst it is a true distance field over src: each step along
        `direction` lowers it by that step's length, and neighbouring sources rank consistently.

        symmetric=True also looks up d2 = d(rep(src), dst). By the triangle inequality d lies in
        [d1 - e(dst), d1 + e(dst)] and in [d2 - e(src), d2 + e(src)], and d >= the straight line; the
        midpoint of that interval errs by at most min(e(src), e(dst)) and is exact when either end
        is a representative (Stage-5 mean error 1.4 m against 3.7 m), but it jumps between sources in
        neighbouring blocks. Within one step of dst both return the exact direct edge.
        """
        src, dst, shape = self._points(src, dst)
        src_voxel, src_flat = self._cells(src)
        dst_voxel, dst_flat = self._cells(dst)
        entry = self._entry(src_flat, dst_flat).bitwise_and_(0xFFFF)
        estimate = self._dist_lut.index_select(0, entry)
        delta = dst_voxel - src_voxel
        straight = ((delta * delta) @ self._ones3).sqrt_().mul_(self.voxel_size)
        if symmetric:
            d1 = estimate
            d2 = self._dist_lut.index_select(0, self._entry(dst_flat, src_flat).bitwise_and_(0xFFFF))
            e1 = self._rep_edge.index_select(0, dst_flat)
            e2 = self._rep_edge.index_select(0, src_flat)
            low = torch.maximum(torch.maximum(d1 - e1, d2 - e2), straight)
            estimate = torch.minimum(d1 + e1, d2 + e2).add_(low).mul_(0.5)
        # Within one step the direct edge is the shortest path (edges are straight segments).
        estimate = torch.lerp(estimate, straight, self._near(src_flat, dst_flat))
        return estimate.add_(self._inf_lut.index_select(0, entry)).reshape(shape)

    def euclidean_direction(self, src: torch.Tensor, dst: torch.Tensor) -> torch.Tensor:
        """Straight-line unit vector [..., 3] from src to dst (the EUCLIDEAN baseline); zeros if equal."""
        src, dst, shape = self._points(src, dst)
        delta = dst - src
        scale = ((delta * delta) @ self._ones3).clamp_min_(1e-18).rsqrt_()
        return (delta * scale.unsqueeze(-1)).reshape(*shape, 3)

    def __repr__(self) -> str:
        return (
            f"Planner({self.voxel_map!r}, goals={self.num_goals}, voxels={self.num_slots}, "
            f"table={self.table_bytes / 2**20:.0f} MB, device={self.device})"
        )
