"""One episode, seen: record it, then draw a 3D trajectory plot, a Z-slice tactical view and a video.

    record = record_episode(env, policy, max_steps)          # the one single-episode loop of pursuit
    paths = pursuit.reporting.video.render_record(record, env.base_env.voxel_map, out_dir)
    paths = pursuit.reporting.video.render_episode_artifacts("apf_pn" | "path/to/last.pt", out_dir, seed=0)

This module draws; it runs no policy and writes no video. Figures are `matplotlib.figure.Figure`s drawn
by the Agg canvas, never through pyplot: no display and no global backend switch. The video frames and
the files are `pursuit.reporting.video`'s. Files written by `render_record` (docs/visualization.md):

    trajectory_3d.png   tracks of the pursuers and the evader among translucent obstacle voxels
    z_slices.png        one panel per altitude third (low / mid / high), tracks inside that band
    episode.gif         top view + two side views per frame; episode.mp4 too when imageio-ffmpeg is there
    episode.npz         the recorded positions and events (EpisodeRecord.load reads it back)
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import torch
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d.art3d import Poly3DCollection
from torchrl.envs.utils import ExplorationType, set_exploration_type

from pursuit.errors import PursuitError

PURSUER_COLOURS = ("tab:blue", "tab:green", "tab:purple", "tab:orange")
EVADER_COLOUR = "tab:red"
BAND_NAMES = ("low", "mid", "high")


class RenderError(PursuitError):
    """A render request that cannot be served; the message names the input and the fix."""


@dataclass
class EpisodeRecord:
    """Per-step positions and events of one episode; row 0 is the state right after reset."""

    pursuer_pos: np.ndarray  # [T+1, N, 3] metres
    evader_pos: np.ndarray  # [T+1, 3]
    alive: np.ndarray  # [T+1, N] bool
    visible: np.ndarray  # [T+1, N] bool: the pursuer sees the evader
    crash: np.ndarray  # [T+1, N] bool: the pursuer crashed on this step
    capture: np.ndarray  # [T+1] bool: the evader was captured on this step
    outcome: str  # success | collision | timeout
    dt: float
    capture_radius: float
    method: str = ""
    map_name: str = ""
    seed: int = 0

    @property
    def steps(self) -> int:
        return len(self.evader_pos) - 1

    def title(self) -> str:
        return (f"{self.method or 'policy'} on {self.map_name or 'map'}, seed {self.seed}: {self.outcome} "
                f"after {self.steps} steps ({self.steps * self.dt:.1f} s)")

    def save(self, path: str | Path) -> None:
        np.savez_compressed(path, **{f.name: np.asarray(getattr(self, f.name)) for f in fields(self)})

    @classmethod
    def load(cls, path: str | Path) -> EpisodeRecord:
        with np.load(path, allow_pickle=False) as data:
            values = {f.name: data[f.name] for f in fields(cls)}
        for key in ("outcome", "method", "map_name"):
            values[key] = str(values[key])
        for key in ("dt", "capture_radius"):
            values[key] = float(values[key])
        values["seed"] = int(values["seed"])
        return cls(**values)


# ----- recording ------------------------------------------------------------------------------
def record_episode(env, policy, max_steps: int, *, deterministic: bool = True, method: str = "",
                   seed: int = 0) -> EpisodeRecord:
    """Play one episode in a 1-sub-environment env and keep `render_state()` of every step."""
    if tuple(env.batch_size) != (1,):
        raise RenderError(f"record_episode needs an env with batch_size [1], got {list(env.batch_size)}")
    base = getattr(env, "base_env", env)
    states, outcome = [], "timeout"
    exploration = ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM
    with torch.no_grad(), set_exploration_type(exploration):
        td = env.reset()
        states.append(base.render_state())
        for _ in range(max_steps):
            td = env.step(policy(td))
            states.append(base.render_state())
            nxt = td["next"]
            if bool(nxt["done"].any()):
                info = nxt["info"]
                outcome = ("success" if bool(info["success"].any())
                           else "collision" if bool(info["collision"].any()) else "timeout")
                break
            td = env.step_mdp(td)
    n = states[0]["pursuer_pos"].shape[1]

    def stack(key, default_shape, dtype=torch.bool):
        rows = [s[key][0] if key in s else torch.zeros(default_shape, dtype=dtype) for s in states]
        return torch.stack(rows).numpy()

    return EpisodeRecord(
        pursuer_pos=stack("pursuer_pos", (n, 3), torch.float32),
        evader_pos=stack("evader_pos", (3,), torch.float32),
        alive=stack("alive", (n,)),
        visible=stack("visible", (n,)),
        crash=stack("crash", (n,)),
        capture=stack("capture", ()),
        outcome=outcome,
        dt=float(base.config.dt),
        capture_radius=float(base.game.capture_radius),
        method=method,
        map_name=str(base.voxel_map.meta.get("name", base.config.map)),
        seed=int(seed),
    )


# ----- geometry helpers -----------------------------------------------------------------------
def band_edges(nz: int) -> list[int]:
    """Voxel z edges of the low / mid / high thirds, as in `VoxelMap.stats`."""
    return [0, round(nz / 3), round(2 * nz / 3), nz]


def obstacle_faces(occupancy: np.ndarray, voxel_size: float) -> tuple[np.ndarray, np.ndarray]:
    """Quads [F, 4, 3] (metres) of the occupied voxels' faces that touch free space, and each face's
    axis (0, 1, 2) with sign (+1 / -1) as [F, 2]: only visible faces, so big maps stay drawable."""
    padded = np.pad(occupancy.astype(bool), 1, constant_values=False)
    quads, normals = [], []
    unit = np.eye(3, dtype=np.int64)
    for axis in range(3):
        a, b = [d for d in range(3) if d != axis]
        for sign in (-1, 1):
            neighbour = np.roll(padded, -sign, axis=axis)
            exposed = (padded & ~neighbour)[1:-1, 1:-1, 1:-1]
            idx = np.argwhere(exposed)
            if axis == 2 and sign == -1:
                idx = idx[idx[:, 2] > 0]  # the undersides on the ground are never seen
            if len(idx) == 0:
                continue
            base = idx + (unit[axis] if sign > 0 else 0)
            corners = np.stack([base, base + unit[a], base + unit[a] + unit[b], base + unit[b]], axis=1)
            quads.append(corners * voxel_size)
            normals.append(np.tile([axis, sign], (len(idx), 1)))
    if not quads:
        return np.zeros((0, 4, 3)), np.zeros((0, 2), dtype=np.int64)
    return np.concatenate(quads).astype(np.float32), np.concatenate(normals)


def _outcome_marks(record: EpisodeRecord):
    """(step, pursuer, position) of every crash and the capture point (or None)."""
    steps, agents = np.nonzero(record.crash)
    crashes = [(int(t), int(i), record.pursuer_pos[t, i]) for t, i in zip(steps, agents)]
    captured = np.nonzero(record.capture)[0]
    capture = record.evader_pos[int(captured[0])] if len(captured) else None
    return crashes, capture


def _agent_tracks(record: EpisodeRecord):
    """[(label, colour, [T+1, 3] track)] of the pursuers (until they die) and the evader."""
    tracks = []
    for i in range(record.pursuer_pos.shape[1]):
        track = record.pursuer_pos[:, i].astype(float).copy()
        dead = ~record.alive[:, i] & ~record.crash[:, i]  # keep the crash step itself on the track
        track[dead] = np.nan
        tracks.append((f"pursuer {i}", PURSUER_COLOURS[i % len(PURSUER_COLOURS)], track))
    tracks.append(("evader", EVADER_COLOUR, record.evader_pos.astype(float)))
    return tracks


# ----- 3D trajectory --------------------------------------------------------------------------
def plot_trajectory_3d(record: EpisodeRecord, voxel_map, *, elev: float = 32.0, azim: float = -58.0):
    """Tracks of the pursuers and the evader in 3D, obstacles as translucent voxel faces."""
    occ = voxel_map.occupancy.numpy() if hasattr(voxel_map.occupancy, "numpy") else voxel_map.occupancy
    extent = np.array(occ.shape) * voxel_map.voxel_size
    fig = Figure(figsize=(7.5, 6.2))
    ax = fig.add_subplot(projection="3d", computed_zorder=False)
    quads, normals = obstacle_faces(occ, voxel_map.voxel_size)
    if len(quads):
        alpha = 0.16 if len(quads) < 3000 else 0.07
        shade = np.where(normals[:, 0] == 2, 0.72, np.where(normals[:, 0] == 0, 0.5, 0.6))
        colours = np.column_stack([shade, shade, shade + 0.05, np.full(len(shade), alpha)])
        ax.add_collection3d(Poly3DCollection(quads, facecolors=colours, edgecolors="none", zorder=0))
    for label, colour, track in _agent_tracks(record):
        style = "--" if label == "evader" else "-"
        ax.plot(*track.T, style, color=colour, lw=1.6, label=label, zorder=3)
        ax.scatter(*track[0], color=colour, s=30, marker="o", edgecolors="k", linewidths=0.5, zorder=4)
    ax.scatter([], [], [], color="w", s=30, marker="o", edgecolors="k", linewidths=0.5, label="start")
    crashes, capture = _outcome_marks(record)
    for k, (_, _, p) in enumerate(crashes):
        ax.scatter(*p, color="k", marker="X", s=110, zorder=5, label="crash" if k == 0 else None)
    if capture is not None:
        ax.scatter(*capture, color="gold", marker="*", s=320, edgecolors="k", linewidths=0.8, zorder=5,
                   label="capture")
    ax.set_xlim(0, extent[0])
    ax.set_ylim(0, extent[1])
    ax.set_zlim(0, extent[2])
    ax.set_box_aspect(tuple(extent / extent.max()) if extent[2] / extent.max() > 0.25
                      else (extent[0], extent[1], 0.25 * extent.max()))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.view_init(elev=elev, azim=azim)
    ax.set_title(record.title(), fontsize=10)
    ax.legend(loc="upper left", fontsize=8, ncol=2, framealpha=0.8)
    fig.tight_layout()
    return fig


# ----- Z-slice tactical view ------------------------------------------------------------------
def plot_z_slices(record: EpisodeRecord, voxel_map):
    """One top-view panel per altitude third: the band's obstacles (share of occupied voxels in each
    column) and the parts of the tracks that lie inside the band."""
    occ = voxel_map.occupancy.numpy() if hasattr(voxel_map.occupancy, "numpy") else voxel_map.occupancy
    vs = voxel_map.voxel_size
    nx, ny, nz = occ.shape
    edges = band_edges(nz)
    tracks = _agent_tracks(record)
    crashes, capture = _outcome_marks(record)
    alive_steps = max(int(record.alive.sum()), 1)
    fig = Figure(figsize=(13.5, 5.0))
    axes = fig.subplots(1, 3, sharey=True)
    for b, ax in enumerate(axes):
        z0, z1 = edges[b] * vs, edges[b + 1] * vs
        band = occ[:, :, edges[b]:edges[b + 1]]
        share = band.mean(axis=2) if band.shape[2] else np.zeros((nx, ny))
        ax.imshow(share.T, origin="lower", extent=(0, nx * vs, 0, ny * vs), cmap="Greys", vmin=0.0,
                  vmax=1.35, interpolation="nearest")
        in_band_time = 0
        for label, colour, track in tracks:
            z = track[:, 2]
            inside = (z >= z0) & ((z < z1) | ((b == 2) & (z <= z1)))
            ax.plot(track[:, 0], track[:, 1], color=colour, lw=0.6, alpha=0.18)  # out-of-band context
            clipped = np.where(inside[:, None], track, np.nan)
            ax.plot(clipped[:, 0], clipped[:, 1], color=colour, lw=1.8, label=label)
            if label != "evader":
                in_band_time += int((inside & record.alive[:, int(label.split()[-1])]).sum())
        for _step, _agent, p in crashes:
            if z0 <= p[2] <= z1:
                ax.plot(p[0], p[1], "X", color="k", ms=11, label="crash")
        if capture is not None and z0 <= capture[2] <= z1:
            ax.plot(capture[0], capture[1], "*", color="gold", mec="k", ms=17, label="capture")
        ax.set_title(f"{BAND_NAMES[b]} band, z {z0:.0f}-{z1:.0f} m: {band.mean():.1%} occupied,\n"
                     f"{in_band_time / alive_steps:.0%} of pursuer time", fontsize=10)
        ax.set_xlim(0, nx * vs)
        ax.set_ylim(0, ny * vs)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
    axes[0].set_ylabel("y (m)")
    handles, labels = [], []
    for ax in axes:  # one legend entry per label over all panels
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=9, frameon=False,
               bbox_to_anchor=(0.5, 0.0))
    fig.suptitle(f"Z-slice tactical view: {record.title()}", fontsize=11, y=0.985)
    fig.subplots_adjust(left=0.05, right=0.99, top=0.83, bottom=0.17, wspace=0.08)
    return fig
