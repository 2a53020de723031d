"""Precomputation of the planner's tables: exact geodesic distance fields from every goal block's
representative voxel, batched over goals, and their packing into one 16-bit table.

See `docs/planner.md` for the design and its error bound. Summary:

* Goals are coarsened to 2x2x2 blocks. Each block that holds voxels of the largest free component
  gets a representative voxel; any two voxels of a block are 26-adjacent, so every free voxel of
  the block is one graph edge from it.
* For a chunk of representatives at once (goal index innermost, so that every tensor op runs over
  contiguous goal vectors), the exact single-source distance fields over the 26-connected free graph
  are computed by Gauss-Seidel sweeps: slabs are relaxed in order along +x, -x, +y, -y, +z, -z, each
  sweep using the offsets that point backwards along its axis, so information crosses the whole map
  in one sweep instead of one voxel per Bellman-Ford iteration. Rounds of six sweeps repeat until one
  changes nothing (5-6 rounds on the Stage-5 map, the last one confirming).
* Distances are int16 fixed point, 198 units per voxel edge: the step weights 198, 280 and 343 are
  within 1.6e-4 of 198 * (1, sqrt 2, sqrt 3), and int16 halves the memory traffic and doubles the SIMD
  width of float32 (measured 1.5-2x faster). If a field would overflow int16 (paths longer than 163
  voxel edges, 980 m at 6 m), every field is recomputed in int32.
* Next hops are read off the converged fields (a neighbour n with D[n] + w == D[v]) and packed with
  the quantised distance into one int16 per (component voxel, goal).
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor

import torch

from pursuit.world.voxel_map import NEIGHBOUR_OFFSETS

UNITS_PER_VOXEL = 198  # fixed-point units per voxel edge (see the module docstring)
STEP_WEIGHTS = (UNITS_PER_VOXEL, round(UNITS_PER_VOXEL * math.sqrt(2)), round(UNITS_PER_VOXEL * math.sqrt(3)))
CODE_ARRIVED = 26  # next-hop code of a goal's own representative
CODE_UNREACHABLE = 27  # code of the sentinel entry used for every unreachable query
DIST_BITS = 11  # packed entry: code << DIST_BITS | quantised distance
DIST_MAX_Q = (1 << DIST_BITS) - 1
GOAL_CHUNK = 256  # goals per sweep chunk: a slab of 52 x 18 x 256 int16 (0.5 MB) stays in L2
MAX_WORKERS = 8  # chunk threads; each holds about 130 MB of working tensors on the Stage-5 map
BOUND_CHUNK = 8  # goals of the first chunk, whose eccentricity bounds every distance (sets the quantum)


def block_representatives(component: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Representative voxel of every 2x2x2 block holding component voxels.

    Returns (rep_flat [G] long, goal_of_block [BX, BY, BZ] long, -1 where the block has none). The
    representative minimises the summed edge length to the block's other component voxels, so that
    the distance error (at most that one edge) is small on average; ties go to the lowest index.
    """
    X, Y, Z = component.shape
    bx, by, bz = (X + 1) // 2, (Y + 1) // 2, (Z + 1) // 2
    padded = torch.zeros(2 * bx, 2 * by, 2 * bz, dtype=torch.bool)
    padded[:X, :Y, :Z] = component
    # [bx, by, bz, 8] with the 8 members in (dx, dy, dz) lexicographic order.
    members = padded.reshape(bx, 2, by, 2, bz, 2).permute(0, 2, 4, 1, 3, 5).reshape(bx, by, bz, 8)
    corner = torch.tensor([(a, b, c) for a in (0, 1) for b in (0, 1) for c in (0, 1)])
    pair_len = (corner[:, None] - corner[None]).abs().sum(-1).float().sqrt()
    cost = members.float() @ pair_len
    cost = torch.where(members, cost, math.inf)
    best = cost.argmin(-1)
    has = members.any(-1)
    local = corner[best]  # [bx, by, bz, 3]
    base = torch.stack(
        torch.meshgrid(torch.arange(bx), torch.arange(by), torch.arange(bz), indexing="ij"), -1
    )
    rep = base * 2 + local
    rep_flat = ((rep[..., 0] * Y + rep[..., 1]) * Z + rep[..., 2])[has]
    goal_of_block = torch.full((bx, by, bz), -1, dtype=torch.long)
    goal_of_block[has] = torch.arange(int(has.sum()))
    return rep_flat, goal_of_block


def edge_allowed(free: torch.Tensor) -> dict[tuple[int, int, int], torch.Tensor]:
    """For every diagonal offset o that some edge of the map may not take: bool [X, Y, Z], True
    where the edge (v, v + o) is a graph edge (project choice, no corner cutting): every voxel of
    the box spanned by v and v + o is free. From a voxel centre the segment to a neighbour's centre
    then stays inside that box and at least half a voxel from every voxel outside it, so a pursuer
    flying it keeps the shield distance (below half a voxel). Face steps are always edges."""
    X, Y, Z = free.shape
    padded = torch.nn.functional.pad(free[None, None].float(), (1, 1, 1, 1, 1, 1))[0, 0] > 0
    out = {}
    for o in NEIGHBOUR_OFFSETS.tolist():
        if sum(abs(c) for c in o) < 2:
            continue
        ok = torch.ones(X, Y, Z, dtype=torch.bool)
        corners = [(a, b, c) for a in {0, o[0]} for b in {0, o[1]} for c in {0, o[2]}]
        for d in corners:
            if d == (0, 0, 0) or list(d) == o:
                continue  # the ends: free by the wall of the sweep
            ok &= padded[1 + d[0] : 1 + d[0] + X, 1 + d[1] : 1 + d[1] + Y, 1 + d[2] : 1 + d[2] + Z]
        out[tuple(o)] = ok
    return out


class _SweepChunk:
    """Distance fields of a chunk of sources on the padded grid [X+2, Y+2, Z+2, goals]."""

    def __init__(self, free: torch.Tensor, dtype: torch.dtype):
        self.free = free
        self.dtype = dtype
        self.inf = (32767 - STEP_WEIGHTS[2] - 1) if dtype == torch.int16 else (1 << 30)
        X, Y, Z = free.shape
        wall = torch.full((X + 2, Y + 2, Z + 2), self.inf, dtype=dtype)
        wall[1:-1, 1:-1, 1:-1] = torch.where(free, 0, self.inf).to(dtype)
        self.wall = wall[..., None]  # raised to inf by maximum(): occupied voxels never relax
        # Per diagonal offset o, a penalty grid [X+2, Y+2, Z+2, 1] indexed by the edge's target v:
        # inf where (v, v + o) is no edge, raised onto D[v + o] by maximum() before relaxing.
        self.penalty = {}
        for o, ok in edge_allowed(free).items():
            if bool(ok[free].all()):
                continue
            pen = torch.zeros((X + 2, Y + 2, Z + 2), dtype=dtype)
            pen[1:-1, 1:-1, 1:-1] = torch.where(ok, 0, self.inf).to(dtype)
            self.penalty[o] = pen[..., None]

    def solve(self, sources: torch.Tensor) -> torch.Tensor:
        X, Y, Z = self.free.shape
        n = sources.shape[0]
        dist = torch.full((X + 2, Y + 2, Z + 2, n), self.inf, dtype=self.dtype)
        sx, sy, sz = sources.unbind(-1)
        dist[sx + 1, sy + 1, sz + 1, torch.arange(n)] = 0
        before = torch.empty_like(dist)
        # A round relaxes every edge at least once, so it does at least a Bellman-Ford iteration: the
        # cap (a path's edge count) is never reached; convergence comes after a handful of rounds.
        for _ in range(X * Y * Z + 1):
            before.copy_(dist)
            for axis in (0, 1, 2):
                self._sweep(dist, axis, forward=True)
                self._sweep(dist, axis, forward=False)
            if torch.equal(before, dist):
                break
        return dist

    def _sweep(self, dist: torch.Tensor, axis: int, forward: bool) -> None:
        w1, w2, w3 = STEP_WEIGHTS
        mn = torch.minimum
        view = dist.movedim(axis, 0)
        wall = self.wall.movedim(axis, 0)
        length = view.shape[0] - 2
        slab_shape = (view.shape[1] - 2, view.shape[2] - 2, view.shape[3])
        cand = torch.empty(slab_shape, dtype=self.dtype)
        tmp = torch.empty(slab_shape, dtype=self.dtype)
        one = torch.empty(slab_shape, dtype=self.dtype)
        order = range(2, length + 1) if forward else range(length - 1, 0, -1)
        back = -1 if forward else 1
        part = {-1: slice(None, -2), 0: slice(1, -1), 1: slice(2, None)}
        # The offsets this sweep relaxes, in the moved frame (sweep axis first): their step along the
        # sweep axis is `back`. Axis 0: 1 face, 4 edge, 4 corner steps; axis 1: (0, back, +-1) edges
        # besides its face step; axis 2: its face step alone.
        if axis == 0:
            groups = ((w2, ((-1, 0), (1, 0), (0, -1), (0, 1))), (w3, ((-1, -1), (1, 1), (-1, 1), (1, -1))))
        elif axis == 1:
            groups = ((w2, ((0, -1), (0, 1))),)
        else:
            groups = ()
        penalties = []
        for w, members in groups:
            pens = []
            for d1, d2 in members:
                o = [d1, d2]
                o.insert(axis, back)  # the offset v -> u in the world frame
                pen = self.penalty.get(tuple(o))
                pens.append(None if pen is None else pen.movedim(axis, 0))
            penalties.append((w, members, pens))
        for i in order:
            prev = view[i + back]  # the slab already relaxed in this sweep
            torch.add(prev[1:-1, 1:-1], w1, out=cand)
            for w, members, pens in penalties:
                for j, ((d1, d2), pen) in enumerate(zip(members, pens)):
                    src = prev[part[d1], part[d2]]
                    if pen is not None:
                        torch.maximum(src, pen[i, 1:-1, 1:-1], out=one)
                        src = one
                    if j == 0:
                        tmp.copy_(src)
                    else:
                        mn(tmp, src, out=tmp)
                tmp.add_(w)
                mn(cand, tmp, out=cand)
            torch.maximum(cand, wall[i, 1:-1, 1:-1], out=cand)
            target = view[i, 1:-1, 1:-1]
            mn(target, cand, out=target)


def _next_hop_codes(
    dist: torch.Tensor, rows: torch.Tensor, cells: torch.Tensor, penalty: dict | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Next-hop codes and distances [len(rows), goals] of the component voxels, whose flat indices are
    `rows` in the padded grid of `dist` and `cells` in the unpadded grid.

    The code k (into NEIGHBOUR_OFFSETS) names a neighbour n on a shortest path: slack
    D[n] + w_k - D[v] == 0, exact in integers. The minimum over k of the key slack * 32 + k (slack
    clamped to 1023, so the key fits int16) is the lowest such k; a source has no zero slack and
    gets CODE_ARRIVED. ``penalty`` (`_SweepChunk.penalty`) keeps the codes off offsets that are no
    edge at a voxel (no corner cutting). One x-slab at a time keeps the operands in L2 cache, and these four
    vectorised int16 ops per offset ran 4x faster than an eq/masked_fill argmin.
    """
    X, Y, Z = (s - 2 for s in dist.shape[:3])
    goals = dist.shape[-1]
    keys = torch.empty((X, Y, Z, goals), dtype=dist.dtype)
    slack = torch.empty((Y, Z, goals), dtype=dist.dtype)
    less = [torch.empty((Y, Z, goals), dtype=dist.dtype) for _ in STEP_WEIGHTS]
    codes = [torch.tensor(k, dtype=dist.dtype) for k in range(len(NEIGHBOUR_OFFSETS))]
    steps = [(dx, dy, dz, abs(dx) + abs(dy) + abs(dz) - 1) for dx, dy, dz in NEIGHBOUR_OFFSETS.tolist()]
    penalty = penalty or {}
    pens = [penalty.get((dx, dy, dz)) for dx, dy, dz, _ in steps]
    held = torch.empty((Y, Z, goals), dtype=dist.dtype)
    for i in range(1, X + 1):
        for length, w in enumerate(STEP_WEIGHTS):
            torch.sub(dist[i, 1:-1, 1:-1], w, out=less[length])
        best = keys[i - 1]
        best.fill_(32767)
        for k, (dx, dy, dz, length) in enumerate(steps):
            there = dist[i + dx, 1 + dy : Y + 1 + dy, 1 + dz : Z + 1 + dz]
            if pens[k] is not None:
                there = torch.maximum(there, pens[k][i, 1:-1, 1:-1], out=held)
            torch.sub(there, less[length], out=slack)
            slack.clamp_(0, 1023)
            torch.add(codes[k], slack, alpha=32, out=slack)
            torch.minimum(best, slack, out=best)
    keys.clamp_(max=CODE_ARRIVED)  # keys >= 32 (no zero slack) are sources
    codes = keys.reshape(-1, goals).index_select(0, cells).to(torch.int16)
    return codes, dist.reshape(-1, goals).index_select(0, rows)


def build_tables(component: torch.Tensor, voxel_size: float) -> dict:
    """All planner tables for the largest free component `component` (bool [X, Y, Z]), distances in metres."""
    X, Y, Z = component.shape
    rep_flat, goal_of_block = block_representatives(component)
    num_goals = rep_flat.numel()
    comp_flat = component.reshape(-1).nonzero().squeeze(1)
    num_slots = comp_flat.numel()
    reps = torch.stack([rep_flat // (Y * Z), rep_flat // Z % Y, rep_flat % Z], -1)

    # Padded-grid row of every component voxel.
    cx, cy, cz = comp_flat // (Y * Z), comp_flat // Z % Y, comp_flat % Z
    rows = ((cx + 1) * (Y + 2) + cy + 1) * (Z + 2) + cz + 1

    # int16 sentinel row at the end: every unreachable query is pointed at it.
    table = torch.empty(num_slots * num_goals + 1, dtype=torch.int16)
    table_2d = table[:-1].view(num_slots, num_goals)
    unit_m = voxel_size / UNITS_PER_VOXEL

    def run(dtype):
        solver = _SweepChunk(component, dtype)
        first = solver.solve(reps[: min(BOUND_CHUNK, num_goals)])
        first_codes, first_units = _next_hop_codes(first, rows, comp_flat, solver.penalty)
        if (first_units >= solver.inf).any():
            return None
        # Every distance is at most the graph diameter <= 2 x the eccentricity of any source. The
        # quantum is a whole number of units, so that packing stays in int16 arithmetic.
        step_units = max(1, math.ceil(2 * int(first_units.max()) / DIST_MAX_Q))

        def pack(lo: int, codes: torch.Tensor, units: torch.Tensor) -> bool:
            if (units >= solver.inf).any():
                return False
            q = units.add_(step_units // 2).div_(step_units, rounding_mode="floor").clamp_(max=DIST_MAX_Q)
            # entry = code << 11 | q over all 16 bits: codes >= 16 go negative, the sign holding the top bit.
            codes.sub_((codes >= 16).to(codes.dtype) * 32).mul_(1 << DIST_BITS)
            table_2d[:, lo : lo + units.shape[1]] = codes.to(units.dtype).add_(q)
            return True

        pack(0, first_codes, first_units)

        def chunk(lo: int) -> bool:
            hi = min(lo + GOAL_CHUNK, num_goals)
            # The distance field is dropped once its codes and component rows are taken.
            codes, units = _next_hop_codes(solver.solve(reps[lo:hi]), rows, comp_flat, solver.penalty)
            return pack(lo, codes, units)

        starts = list(range(min(BOUND_CHUNK, num_goals), num_goals, GOAL_CHUNK))
        return step_units if all(_map_over_threads(chunk, starts)) else None

    step_units = run(torch.int16)
    if step_units is None:  # a distance beyond int16's range: redo every field in int32
        step_units = run(torch.int32)
    table[-1] = ((CODE_UNREACHABLE << DIST_BITS) | DIST_MAX_Q) - (1 << 16)  # as the int16 cast wraps it

    grid = torch.stack(torch.meshgrid(torch.arange(X), torch.arange(Y), torch.arange(Z), indexing="ij"), -1)
    goal_of_voxel = torch.where(
        component, goal_of_block[grid[..., 0] // 2, grid[..., 1] // 2, grid[..., 2] // 2], -1
    )
    slot_of_voxel = torch.full((X * Y * Z,), -1, dtype=torch.long)
    slot_of_voxel[comp_flat] = torch.arange(num_slots)
    # e(v): the graph distance from v to its block's representative, read off the table. Without
    # corner cutting two voxels of a block need not share an edge, so it can exceed one edge.
    own_goal = goal_of_voxel.reshape(-1)[comp_flat]
    own_entry = table_2d[torch.arange(num_slots), own_goal].to(torch.int32) & DIST_MAX_Q
    rep_edge_m = torch.full((X * Y * Z,), math.inf)
    rep_edge_m[comp_flat] = own_entry.float() * (step_units * unit_m)
    rep_edge_m = rep_edge_m.reshape(X, Y, Z)
    return {
        "table": table,
        "step_m": step_units * unit_m,
        "num_goals": num_goals,
        "num_slots": num_slots,
        "rep_flat": rep_flat,
        "slot_of_voxel": slot_of_voxel.reshape(X, Y, Z),
        "goal_of_voxel": goal_of_voxel,
        "rep_edge_m": torch.where(component, rep_edge_m, math.inf),
    }


def _map_over_threads(fn, items: list) -> list:
    """Run `fn` over `items` on as many Python threads as torch has intra-op threads, each op single
    threaded. Chunks are independent and torch releases the GIL in kernels; one chunk per core
    stays fast when other processes load the machine, where intra-op threads of small slab ops
    spend their time waiting at barriers (measured: 2 intra-op threads ran 5-10x slower than 1)."""
    threads = torch.get_num_threads()
    workers = max(1, min(threads, MAX_WORKERS))
    if workers == 1 or len(items) <= 1:
        return [fn(item) for item in items]

    def single_threaded(item):
        torch.set_num_threads(1)
        return fn(item)

    torch.set_num_threads(1)
    try:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            return list(pool.map(single_threaded, items))
    finally:
        torch.set_num_threads(threads)
