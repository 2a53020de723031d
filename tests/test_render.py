"""pursuit-render (3D plot, Z-slices, GIF/MP4, tracker) and training curves from csv / offline wandb logs."""

import itertools
import json
import time
from pathlib import Path

import imageio.v3 as iio
import matplotlib.image as mpimg
import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir

from pursuit.config import CONF_DIR as PURSUIT_CONF_DIR
from pursuit.reporting.curves import (
    CurvesError,
    moving_average,
    plot_training_curves,
    read_run,
    stage_changes,
)
from pursuit.reporting.plots import (
    EpisodeRecord,
    band_edges,
    obstacle_faces,
    plot_trajectory_3d,
    plot_z_slices,
)
from pursuit.reporting.render import main
from pursuit.reporting.video import episode_frames, frame_steps, mp4_available
from pursuit.world.voxel_map import VoxelMap

CONF_DIR = str(PURSUIT_CONF_DIR)


def synthetic_record(steps=30, crash_step=20, capture=True) -> EpisodeRecord:
    """Four pursuers flying straight lines at three altitudes; pursuer 3 crashes at `crash_step`."""
    t = np.arange(steps + 1, dtype=np.float32)[:, None]
    starts = np.array([[5, 5, 3], [5, 30, 15], [30, 5, 28], [20, 20, 15]], dtype=np.float32)
    pos = starts[None] + t[..., None] * np.array([0.4, 0.4, 0.0], dtype=np.float32)
    alive = np.ones((steps + 1, 4), bool)
    alive[crash_step:, 3] = False
    crash = np.zeros((steps + 1, 4), bool)
    crash[crash_step, 3] = True
    cap = np.zeros(steps + 1, bool)
    cap[-1] = capture
    return EpisodeRecord(pos, pos[:, 0] + np.float32(2.0), alive, np.ones_like(alive), crash, cap,
                         "success" if capture else "collision", 0.1, 8.0, "synthetic", "toy", 7)


def toy_map() -> VoxelMap:
    occ = torch.zeros(8, 8, 6, dtype=torch.bool)
    occ[2:4, 2:4, :4] = True  # a tower
    occ[6, 1, 5] = True  # a floating block
    return VoxelMap(occ, voxel_size=6.0, meta={"name": "toy"})


# ----- geometry and plots, on synthetic data -------------------------------------------------
def brute_force_faces(occ: np.ndarray) -> int:
    count = 0
    for idx in itertools.product(*map(range, occ.shape)):
        if not occ[idx]:
            continue
        for axis, sign in itertools.product(range(3), (-1, 1)):
            n = list(idx)
            n[axis] += sign
            if axis == 2 and sign == -1 and idx[2] == 0:
                continue  # undersides on the ground are skipped by design
            outside = not 0 <= n[axis] < occ.shape[axis]
            if outside or not occ[tuple(n)]:
                count += 1
    return count


def test_obstacle_faces_are_exactly_the_exposed_faces():
    rng = np.random.default_rng(0)
    occ = rng.random((5, 4, 3)) < 0.4
    quads, normals = obstacle_faces(occ, 6.0)
    assert len(quads) == brute_force_faces(occ) == len(normals)
    single = np.zeros((3, 3, 3), bool)
    single[1, 1, 1] = True
    quads, _ = obstacle_faces(single, 6.0)
    assert len(quads) == 6
    assert np.allclose(quads.reshape(-1, 3).min(0), 6.0) and np.allclose(quads.reshape(-1, 3).max(0), 12.0)


def test_band_edges_match_the_map_statistics():
    m = toy_map()
    occ = m.occupancy.numpy()
    e = band_edges(occ.shape[2])
    bands = [occ[:, :, e[b]:e[b + 1]].mean() for b in range(3)]
    assert np.allclose(bands, m.stats()["band_occupancy"])


def test_frame_steps_cover_the_episode():
    for steps, max_frames in ((5, 120), (3000, 120), (1, 2)):
        f = frame_steps(steps, max_frames)
        assert f[0] == 0 and f[-1] == steps and len(f) <= max_frames and (np.diff(f) > 0).all()


def test_z_slices_draw_each_band_only_its_own_track_parts():
    record, m = synthetic_record(), toy_map()
    fig = plot_z_slices(record, m)
    edges = np.array(band_edges(6)) * 6.0
    for b, ax in enumerate(fig.axes[:3]):
        bold = [line for line in ax.lines if line.get_linewidth() > 1.5 and line.get_marker() == "None"]
        assert len(bold) == 5  # 4 pursuers + evader
        drawn = {i for i, line in enumerate(bold) if np.isfinite(line.get_xdata()).any()}
        # pursuers 0 / 1, 3 / 2 fly at z = 3 / 15 / 28 m; the evader follows pursuer 0 (low band)
        assert drawn == [{0, 4}, {1, 3}, {2}][b], (b, drawn, edges)
    crash_marks = [line for ax in fig.axes[:3] for line in ax.lines if line.get_marker() == "X"]
    assert len(crash_marks) == 1 and crash_marks[0].get_xdata()[0] == pytest.approx(20 + 0.4 * 20)


def test_trajectory_3d_marks_crashes_and_the_capture():
    fig = plot_trajectory_3d(synthetic_record(), toy_map())
    labels = fig.axes[0].get_legend_handles_labels()[1]
    assert labels.count("crash") == 1 and "capture" in labels and "evader" in labels
    fig = plot_trajectory_3d(synthetic_record(capture=False), toy_map())
    assert "capture" not in fig.axes[0].get_legend_handles_labels()[1]


def test_video_frames_have_codec_friendly_size_and_move():
    record = synthetic_record()
    frames = episode_frames(record, toy_map(), max_frames=10, hold_last=3)
    assert len(frames) == len(frame_steps(record.steps, 10)) + 3
    h, w, c = frames[0].shape
    assert c == 3 and h % 16 == 0 and w % 16 == 0
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).sum() > 0


# ----- the app, on the tiny map -----------------------------------------------------------------
def check_png(path: Path):
    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 200
    assert img[..., :3].std() > 0.02  # not a blank canvas


def test_render_cli_writes_every_artefact_and_logs_them(tmp_path):
    out = tmp_path / "render"
    args = ["baseline=apf_pn", "map=tiny", "seed=3", "stage=1", "env.max_steps=80", "max_frames=16",
            f"out={out}", "tracker.backend=wandb"]
    assert main(args) == 0
    meta = json.loads((out / "render_meta.json").read_text())
    record = EpisodeRecord.load(out / "episode.npz")
    assert meta["steps"] == record.steps and 1 <= record.steps <= 80
    assert meta["outcome"] in ("success", "collision", "timeout") and meta["map_name"] == "tiny"
    assert record.pursuer_pos.shape == (record.steps + 1, 4, 3)
    if record.outcome == "success":  # independent of the env's flag: the positions themselves
        gap = np.linalg.norm(record.pursuer_pos[-1] - record.evader_pos[-1], axis=-1).min()
        assert gap <= record.capture_radius + 1e-4
    check_png(out / "trajectory_3d.png")
    check_png(out / "z_slices.png")
    gif = iio.imread(out / "episode.gif", index=None)
    assert gif.ndim == 4 and gif.shape[0] > 1
    if mp4_available():
        import imageio.v2 as imageio

        with imageio.get_reader(out / "episode.mp4", format="FFMPEG") as reader:
            assert sum(1 for _ in reader) > 1
    media = {p.parent.name + "/" + p.name.split("_")[0] for p in (out / "tracker").rglob("media/*/render/*")}
    assert {"render/trajectory", "render/z", "render/episode"} <= media, media


def test_render_from_a_checkpoint(tmp_path):
    from test_export import save_untrained_checkpoint  # tests/ is on sys.path (pytest's rootdir)

    from pursuit.reporting.video import render_episode_artifacts

    save_untrained_checkpoint(tmp_path / "run", "model.actor_cells=[16]")
    paths = render_episode_artifacts(str(tmp_path / "run"), tmp_path / "out", seed=1, stage=1,
                                     env_overrides={"max_steps": 30}, video=("gif",), max_frames=8)
    assert set(paths) == {"trajectory_3d", "z_slices", "gif", "record"}
    assert EpisodeRecord.load(paths["record"]).method == "ours_lite"
    assert iio.imread(paths["gif"], index=None).shape[0] > 1


@pytest.mark.parametrize("args, message", [
    (["baseline=apf_pn", "mapp=tiny"], "bad argument mapp"),
    (["map=tiny"], "give checkpoint=PATH or baseline=apf_pn"),
    (["checkpoint=/does/not/exist.pt"], "is not a checkpoint file"),
    (["baseline=ours_lite"], "is not a scripted policy"),
    (["baseline=apf_pn", "tiny"], "is not key=value"),
])  # fmt: skip
def test_bad_input_is_one_line_and_exit_2(capsys, args, message):
    assert main(args) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and message in err[0] and err[0].startswith("pursuit-render: ")


# ----- training curves --------------------------------------------------------------------------
FRAMES = np.arange(1, 41) * 100
STAGES = np.where(FRAMES < 1500, 1, np.where(FRAMES < 3200, 2, 3))


def log_fake_training(logger):
    for i, frames in enumerate(FRAMES):
        logger.log_metrics({"episode/success": i / 40, "episode/collision": float("nan") if i == 3 else 0.2,
                            "episode/return": float(i), "curriculum/stage": int(STAGES[i]),
                            "frames": int(frames)}, step=int(frames))


def test_curves_from_torchrl_csv_logs(tmp_path):
    from torchrl.record.loggers import CSVLogger

    log_fake_training(CSVLogger(exp_name="ours_lite_s0", log_dir=str(tmp_path / "run" / "csv")))
    (name, series), = read_run(tmp_path / "run").items()
    assert name == "ours_lite_s0"
    frames, success = series["episode/success"]
    assert np.array_equal(frames, FRAMES) and np.allclose(success, np.arange(40) / 40)
    assert np.isnan(series["episode/collision"][1][3])
    assert stage_changes(series) == [(1500.0, 2), (3200.0, 3)]
    out = plot_training_curves(tmp_path / "run", tmp_path / "curves.png")
    check_png(out)


def test_curves_from_an_offline_wandb_run(tmp_path):
    from torchrl.record.loggers import WandbLogger

    logger = WandbLogger(exp_name="w", save_dir=str(tmp_path / "run"), offline=True, project="pursuit",
                         log_env_packages=False)
    log_fake_training(logger)
    logger.experiment.finish()
    # wandb's service process may still be flushing the run file when finish() returns (seen on a
    # loaded machine), so give it a few seconds before concluding the history is missing.
    for _ in range(40):
        try:
            (_, series), = read_run(tmp_path / "run").items()
            break
        except CurvesError:
            time.sleep(0.5)
    else:
        (_, series), = read_run(tmp_path / "run").items()
    frames, ret = series["episode/return"]
    assert np.array_equal(frames, FRAMES) and np.allclose(ret, np.arange(40))
    assert stage_changes(series) == [(1500.0, 2), (3200.0, 3)]


def test_curves_of_a_real_training_iteration(tmp_path):
    """The metric names pursuit-train writes are the ones the curves read."""
    from pursuit.training.train import train

    with initialize_config_dir(config_dir=CONF_DIR, version_base=None):
        cfg = compose("config", overrides=[
            "env.map=tiny", "logger=csv", "train.num_envs=2", "train.rollout_steps=4", "train.total_frames=8",
            "train.minibatch_size=8", "train.num_epochs=1", "train.progress=false", "model.actor_cells=[8]",
            "model.critic_cells=[8]", "train.checkpoint_every=0",
        ])  # fmt: skip
    train(cfg, tmp_path / "train")
    (_, series), = read_run(tmp_path / "train").items()
    assert {"episode/success", "episode/collision", "episode/return", "curriculum/stage"} <= set(series)
    assert series["curriculum/stage"][0].tolist() == [8.0]  # one row at step = frames
    check_png(plot_training_curves(tmp_path / "train", tmp_path / "curves.png"))


def test_curves_refuse_a_folder_without_logs(tmp_path):
    with pytest.raises(ValueError, match="no training log"):
        read_run(tmp_path)


def test_moving_average_skips_nan():
    values = np.array([1.0, np.nan, 3.0, 5.0])
    assert np.allclose(moving_average(values, 2), [1.0, 1.0, 3.0, 4.0])


def test_an_mp4_asked_for_without_its_extra_is_said_not_skipped_silently(tmp_path, capsys, monkeypatch):
    import pursuit.reporting.video as rv

    monkeypatch.setattr(rv, "mp4_available", lambda: False)
    out = tmp_path / "render"
    args = ["baseline=apf_pn", "map=tiny", "seed=3", "stage=1", "env.max_steps=20", "max_frames=4",
            f"out={out}", "video=[mp4]", "tracker.backend=none"]
    assert main(args) == 0
    assert not (out / "episode.mp4").exists()
    assert "episode.mp4 skipped: imageio-ffmpeg is not installed" in capsys.readouterr().err
