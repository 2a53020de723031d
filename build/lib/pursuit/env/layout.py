"""The observation layout of SPEC §4 as data: block name -> slice of the 83-D actor observation.

The observation builder, the mask, noise and gate transforms, and the docs all read this table, so
no module copies indices.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Block:
    name: str
    start: int
    stop: int
    description: str
    continuous: bool = True  # False for one-hot / binary channels, which noise never touches

    @property
    def size(self) -> int:
        return self.stop - self.start

    @property
    def slice(self) -> slice:
        return slice(self.start, self.stop)


OBS_LAYOUT: tuple[Block, ...] = (
    Block("lidar", 0, 26, "26 LiDAR ranges along the yaw-rotated neighbour directions / range"),
    Block("target_dp", 26, 29, "last-known evader position minus own, body frame, / 60 m"),
    Block("target_dv", 29, 32, "last-known evader velocity minus own, body frame, / 10 m/s"),
    Block("self_v", 32, 35, "own body-frame velocity / bounds"),
    Block("self_a", 35, 38, "own body-frame acceleration (finite difference), normalised"),
    Block("imu", 38, 41, "sin(yaw), cos(yaw), yaw rate / yaw-rate cap"),
    Block("teammates", 41, 65, "3 nearest teammates x [dp(3), dv(3), distance(1), alive(1)], body frame"),
    Block("guidance", 65, 68, "unit first-leg direction of the planned path to the goal, body frame"),
    Block("agent_id", 68, 72, "one-hot agent index", continuous=False),
    Block("mode", 72, 73, "1 while tracking, 0 while searching", continuous=False),
    Block("delay", 73, 74, "steps since last sighting / memory horizon, clipped to 1"),
    Block("slot", 74, 81, "one-hot encirclement slot (4) + vector to the slot point (3)"),
    Block("encirclement", 81, 83, "largest team angular gap / 2pi; own bearing gap / 2pi"),
)

OBS_DIM = 83
STATE_DIM = 338  # 4 x 83 actor observations + evader true position (3) and velocity (3)
BLOCKS: dict[str, Block] = {b.name: b for b in OBS_LAYOUT}

# Named actor-observation profiles (SPEC §4): lists of block names, in layout order.
PROFILES: dict[str, tuple[str, ...]] = {
    "full": tuple(b.name for b in OBS_LAYOUT),
    "lite": (
        "lidar",
        "target_dp",
        "target_dv",
        "self_v",
        "self_a",
        "imu",
        "guidance",
        "agent_id",
        "mode",
        "delay",
    ),
}

# The target channels of SPEC §7 (Δp, Δv, mode, δ).
TARGET_BLOCKS: tuple[str, ...] = ("target_dp", "target_dv", "mode", "delay")
# What the visibility gate withholds: everything of the actor observation that derives from a
# sighting (docs/spec.md §7). The target channels, and the 83-D profile's slot and encirclement
# blocks, which place the team around the pursuer's own last sighting. The guidance is the
# other one; the env withholds it (PursuitEnv(training_gate=True)).
GATED_BLOCKS: tuple[str, ...] = TARGET_BLOCKS + ("slot", "encirclement")


def indices(block_names) -> list[int]:
    """Observation indices of the named blocks, in layout order; unknown names raise one line."""
    names = list(block_names)
    unknown = [n for n in names if n not in BLOCKS]
    if unknown:
        raise ValueError(f"unknown observation block(s) {unknown}; known blocks: {list(BLOCKS)}")
    wanted = set(names)
    return [i for b in OBS_LAYOUT if b.name in wanted for i in range(b.start, b.stop)]


def masked_slice(block_names, name: str) -> slice | None:
    """Where block ``name`` sits in the observation the named blocks make (None if absent)."""
    wanted, pos = set(block_names), 0
    for b in OBS_LAYOUT:
        if b.name in wanted:
            if b.name == name:
                return slice(pos, pos + b.size)
            pos += b.size
    return None


def _check() -> None:
    pos = 0
    for b in OBS_LAYOUT:
        assert b.start == pos, b
        pos = b.stop
    assert pos == OBS_DIM


_check()


def markdown_table() -> str:
    """The layout as a Markdown table (docs/environment.md embeds exactly this; a test checks it)."""
    lite = set(PROFILES["lite"])
    rows = [
        "| slice | dims | block | content | in lite (50-D) | noise |",
        "|---|---|---|---|---|---|",
    ]
    for b in OBS_LAYOUT:
        rows.append(
            f"| {b.start}:{b.stop} | {b.size} | `{b.name}` | {b.description} | "
            f"{'yes' if b.name in lite else 'no'} | {'yes' if b.continuous else 'no'} |"
        )
    return "\n".join(rows)
