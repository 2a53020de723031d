"""Video frames of a recorded episode (`pursuit.reporting.plots.EpisodeRecord`) and their GIF / MP4 files.

A frame shows the top view (x-y; obstacle columns shaded by height, capture radius around the
evader, sight lines of the pursuers that see it) beside two side views (x-z and y-z; obstacles
shaded by how many voxels of the row are occupied), with short tails behind every agent. One
figure is drawn once and its artists are moved frame by frame, so a frame costs one canvas draw.
"""

from __future__ import annotations

import json
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from pursuit.evaluation.config import Setting
from pursuit.evaluation.evaluate import make_eval_env, setting_env_config
from pursuit.evaluation.policies import policy_source
from pursuit.reporting.plots import (
    EVADER_COLOUR,
    PURSUER_COLOURS,
    EpisodeRecord,
    RenderError,
    plot_trajectory_3d,
    plot_z_slices,
    record_episode,
)

TAIL_SECONDS = 4.0  # how much of each track trails behind an agent


def frame_steps(steps: int, max_frames: int) -> np.ndarray:
    """The recorded steps shown as frames: evenly spaced, always the first and the last."""
    if max_frames < 2:
        raise ValueError(f"max_frames must be >= 2, got {max_frames}")
    return np.unique(np.linspace(0, steps, min(steps + 1, max_frames)).round().astype(int))


def episode_frames(record: EpisodeRecord, voxel_map, *, max_frames: int = 120, dpi: int = 80,
                   hold_last: int = 8) -> list[np.ndarray]:
    """RGB frames uint8 [H, W, 3] (H, W multiples of 16, as video codecs want); the last frame is
    repeated `hold_last` times so the outcome stays on screen."""
    occ = np.asarray(voxel_map.occupancy)
    vs = voxel_map.voxel_size
    nx, ny, nz = occ.shape
    ex, ey, ez = nx * vs, ny * vs, nz * vs
    fig = Figure(figsize=(8.0, 4.0), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    top = fig.add_axes((0.06, 0.09, 0.42, 0.78))
    side_x = fig.add_axes((0.56, 0.53, 0.42, 0.3))
    side_y = fig.add_axes((0.56, 0.1, 0.42, 0.3))
    height = (occ * (np.arange(nz) + 1)).max(axis=2) * vs
    top.imshow(height.T, origin="lower", extent=(0, ex, 0, ey), cmap="Greys", vmin=0, vmax=1.3 * ez,
               interpolation="nearest")
    side_x.imshow(occ.mean(axis=1).T, origin="lower", extent=(0, ex, 0, ez), cmap="Greys", vmin=0,
                  vmax=1.3, interpolation="nearest", aspect="auto")
    side_y.imshow(occ.mean(axis=0).T, origin="lower", extent=(0, ey, 0, ez), cmap="Greys", vmin=0,
                  vmax=1.3, interpolation="nearest", aspect="auto")
    for ax, (xl, yl), (w, h) in ((top, ("x (m)", "y (m)"), (ex, ey)), (side_x, ("x (m)", "z (m)"), (ex, ez)),
                                 (side_y, ("y (m)", "z (m)"), (ey, ez))):
        ax.set_xlim(0, w)
        ax.set_ylim(0, h)
        ax.set_xlabel(xl, fontsize=7, labelpad=1)
        ax.set_ylabel(yl, fontsize=7, labelpad=1)
        ax.tick_params(labelsize=6, pad=1)
    top.set_aspect("equal")
    title = fig.text(0.5, 0.95, "", ha="center", va="center", fontsize=9)
    n = record.pursuer_pos.shape[1]
    colours = [PURSUER_COLOURS[i % len(PURSUER_COLOURS)] for i in range(n)] + [EVADER_COLOUR]
    # views: (axes, coordinate pair) -> per agent a tail line and a head marker
    views = ((top, (0, 1)), (side_x, (0, 2)), (side_y, (1, 2)))
    tails = {v: [ax.plot([], [], color=c, lw=1.2)[0] for c in colours] for v, (ax, _) in enumerate(views)}
    heads = {v: [ax.plot([], [], "o", color=c, mec="k", mew=0.5, ms=5 if i < n else 6)[0]
                 for i, c in enumerate(colours)] for v, (ax, _) in enumerate(views)}
    sight = [top.plot([], [], ":", color=colours[i], lw=0.8)[0] for i in range(n)]
    crash_marks = [top.plot([], [], "X", color="k", ms=9)[0] for _ in range(n)]
    ring = Circle((0, 0), record.capture_radius, fill=False, ec=EVADER_COLOUR, lw=0.8, ls="--")
    top.add_patch(ring)
    star = top.plot([], [], "*", color="gold", mec="k", ms=14)[0]
    for i, c in enumerate(colours):
        fig.text(0.56 + 0.06 * i, 0.9, "evader" if i == n else f"P{i}", color=c, fontsize=8, weight="bold")

    positions = np.concatenate([record.pursuer_pos, record.evader_pos[:, None]], axis=1).astype(float)
    crashed_at = np.where(record.crash.any(0), record.crash.argmax(0), -1)
    captured = np.nonzero(record.capture)[0]
    capture_step = int(captured[0]) if len(captured) else -1
    tail = max(1, int(round(TAIL_SECONDS / record.dt)))
    frames = []
    for t in frame_steps(record.steps, max_frames):
        lo = max(0, t - tail)
        for v, (_, (a, b)) in enumerate(views):
            for i in range(n + 1):
                alive_upto = t if i == n or crashed_at[i] < 0 else min(t, crashed_at[i])
                dead = i < n and not record.alive[t, i] and not (0 <= crashed_at[i] <= t)
                seg = positions[lo:alive_upto + 1, i] if not dead else positions[:0, i]
                tails[v][i].set_data(seg[:, a], seg[:, b])
                head = positions[alive_upto, i]
                heads[v][i].set_data([head[a]], [head[b]])
        evader = positions[t, n]
        ring.center = (evader[0], evader[1])
        for i in range(n):
            p = positions[t, i]
            if record.visible[t, i] and record.alive[t, i]:
                sight[i].set_data([p[0], evader[0]], [p[1], evader[1]])
            else:
                sight[i].set_data([], [])
            if 0 <= crashed_at[i] <= t:
                c = positions[crashed_at[i], i]
                crash_marks[i].set_data([c[0]], [c[1]])
            else:
                crash_marks[i].set_data([], [])
        if 0 <= capture_step <= t:
            star.set_data([evader[0]], [evader[1]])
        else:
            star.set_data([], [])
        gap = np.linalg.norm(positions[t, :n] - evader, axis=-1)[record.alive[t]]
        if t == record.steps:
            status = record.outcome
        else:
            status = f"nearest pursuer {gap.min():.0f} m" if len(gap) else ""
        title.set_text(f"{record.method or 'policy'} on {record.map_name}, seed {record.seed}   "
                       f"t = {t * record.dt:5.1f} s (step {t})   {status}")
        canvas.draw()
        frames.append(np.asarray(canvas.buffer_rgba())[..., :3].copy())
    frames += [frames[-1]] * hold_last
    return frames


def write_gif(frames: list[np.ndarray], path: str | Path, *, fps: int = 10) -> Path:
    import imageio.v3 as iio  # heavy to import; loaded only when used

    path = Path(path)
    iio.imwrite(path, np.stack(frames), extension=".gif", duration=1000.0 / fps, loop=0)
    return path


def mp4_available() -> bool:
    try:
        import imageio_ffmpeg  # noqa: F401  (ships its own ffmpeg binary in the wheel)
    except ImportError:
        return False
    return True


def write_mp4(frames: list[np.ndarray], path: str | Path, *, fps: int = 10) -> Path | None:
    """H.264 MP4 through imageio's ffmpeg plugin; None when imageio-ffmpeg is not installed."""
    if not mp4_available():
        return None
    import imageio.v2 as imageio  # heavy to import; loaded only when used

    path = Path(path)
    with imageio.get_writer(path, format="FFMPEG", fps=fps, codec="libx264", quality=7,
                            macro_block_size=16, ffmpeg_log_level="error") as writer:
        for frame in frames:
            writer.append_data(frame)
    return path


# ----- files ----------------------------------------------------------------------------------
def render_record(record: EpisodeRecord, voxel_map, out_dir: str | Path, *, video=("gif", "mp4"),
                  fps: int = 10, max_frames: int = 120, dpi: int = 110, frame_dpi: int = 80) -> dict:
    """Write the plots, the video(s) and the record to `out_dir`; returns {artefact: Path}.

    The MP4 is skipped (and absent from the result) when imageio-ffmpeg is not installed."""
    unknown = set(video) - {"gif", "mp4"}
    if unknown:
        raise RenderError(f"unknown video format(s) {sorted(unknown)}; use gif and/or mp4")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {}
    for name, draw in (("trajectory_3d", plot_trajectory_3d), ("z_slices", plot_z_slices)):
        fig = draw(record, voxel_map)
        paths[name] = out / f"{name}.png"
        fig.savefig(paths[name], dpi=dpi)
    if video:
        frames = episode_frames(record, voxel_map, max_frames=max_frames, dpi=frame_dpi)
        if "gif" in video:
            paths["gif"] = write_gif(frames, out / "episode.gif", fps=fps)
        if "mp4" in video:
            mp4 = write_mp4(frames, out / "episode.mp4", fps=fps)
            if mp4 is not None:
                paths["mp4"] = mp4
            else:  # said, not silent: the default asks for mp4 too, so it is not an error
                print("pursuit-render: episode.mp4 skipped: imageio-ffmpeg is not installed; "
                      "pip install 'pursuit[export]' brings it (or pass video=[gif])", file=sys.stderr)
    paths["record"] = out / "episode.npz"
    record.save(paths["record"])
    meta = {k: v for k, v in asdict(record).items() if not isinstance(v, np.ndarray)}
    meta.update(steps=record.steps, files={k: p.name for k, p in paths.items()})
    (out / "render_meta.json").write_text(json.dumps(meta, indent=2) + "\n")
    return paths


def render_episode_artifacts(source, out_dir: str | Path, *, map_name: str | None = None, seed: int = 0,
                             stage: int = 5, env_overrides: dict | None = None, deterministic: bool = True,
                             device="cpu", **render_kwargs) -> dict:
    """Run one episode of `source` (a PolicySource, "apf_pn", or a checkpoint file / run dir) and write
    its artefacts to `out_dir` (see `render_record`). The env is the policy's own evaluation env (no
    gate), on `map_name` (default: the policy's map) at curriculum `stage`, seeded with `seed`."""
    source = policy_source(source)
    env_setting = {"stage": int(stage)}
    if map_name is not None:
        env_setting["map"] = str(map_name)
    setting = Setting("render", None, env_setting)
    env_cfg = setting_env_config(source.env_config, setting, env_overrides)
    env = make_eval_env(source.config, env_cfg, setting, 1, device=device)
    try:
        policy = source.make_policy(env, env_cfg)
        env.set_seed(int(seed))
        record = record_episode(env, policy, int(env_cfg.max_steps), deterministic=deterministic,
                                method=source.method, seed=int(seed))
        return render_record(record, env.base_env.voxel_map, out_dir, **render_kwargs)
    finally:
        env.close()
