"""`pursuit-render`: play one episode of a policy and write its 3D plot, Z-slice view and video.

    pursuit-render baseline=apf_pn map=tiny seed=3 stage=1
    pursuit-render checkpoint=outputs/train/ours_lite_s0/<time>/checkpoints/last.pt map=stage5 seed=0
    pursuit-render checkpoint=RUN_DIR out=figures/episode video=[gif] env.max_steps=600

Arguments are `key=value` pairs over `RenderAppConfig` (the same spelling as `pursuit-eval`:
`checkpoint=`, `baseline=`, `env.<key>=`, `tracker.backend=`). The policy is built the way
`pursuit-eval` builds it (`pursuit.evaluation.policies.checkpoint_source` / `scripted_source`), in its own
evaluation env (no gate). Outputs go to `out` (default `outputs/render/<method>_<map>_s<seed>/<time>`)
and, unless `tracker.backend=none`, to the tracker (wandb offline by default).
"""

from __future__ import annotations

import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch
from omegaconf import OmegaConf

from pursuit.cli_args import parse_key_values
from pursuit.devices import resolve_device
from pursuit.errors import PursuitError
from pursuit.evaluation.config import MAX_SEED, EnvOverrides, TrackerConfig
from pursuit.evaluation.policies import checkpoint_source, scripted_source
from pursuit.evaluation.tracker import Tracker
from pursuit.front_door import run_command
from pursuit.reporting.video import render_episode_artifacts

PROG = "pursuit-render"


@dataclass
class RenderAppConfig:
    checkpoint: str | None = None  # a training checkpoint file or run dir; or give `baseline`
    baseline: str | None = None  # a scripted policy: apf_pn | apf_pn_g | guidance | random
    map: str | None = None  # None: the policy's own env map (stage5 for a scripted baseline)
    seed: int = 0  # the env seed of the episode
    stage: int = 5  # curriculum stage: evader speed and capture radius (SPEC §7)
    deterministic: bool = True  # the policy's distribution mode; false samples actions
    device: str = "cpu"
    out: str | None = None  # output dir
    video: list[str] = field(default_factory=lambda: ["gif", "mp4"])  # mp4 needs imageio-ffmpeg
    fps: int = 10
    max_frames: int = 120  # frames of the video, spread evenly over the episode
    env: EnvOverrides = field(default_factory=EnvOverrides)  # env.max_steps=600 etc. win last
    tracker: TrackerConfig = field(default_factory=lambda: TrackerConfig(job_type="render"))


class RenderAppError(PursuitError):
    """Bad `pursuit-render` input; the message names the key and the fix."""


def parse_args(argv: list[str]):
    cfg = parse_key_values(RenderAppConfig, argv, RenderAppError, "baseline=apf_pn map=tiny seed=0")
    if bool(cfg.checkpoint) == bool(cfg.baseline):
        raise RenderAppError("give checkpoint=PATH or baseline=apf_pn (exactly one)")
    if not 0 <= cfg.seed <= MAX_SEED:
        raise RenderAppError(f"seed={cfg.seed} is out of range: a seed is an integer from 0 to {MAX_SEED} "
                             f"(numpy's seeds are 32-bit); e.g. seed=0")
    if cfg.max_frames < 2 or cfg.fps < 1:
        raise RenderAppError(f"max_frames must be >= 2 and fps >= 1, got {cfg.max_frames} and {cfg.fps}")

    resolve_device(cfg.device)
    return cfg


def _source(cfg):
    if cfg.checkpoint:
        return checkpoint_source(cfg.checkpoint, cfg.device)
    return scripted_source(str(cfg.baseline))


def map_label(map_name: str) -> str:
    """A map's name as a file name: a map file's stem, other characters than letters, digits, '.',
    '_' and '-' replaced (a map given as a path names no folder)."""
    return re.sub(r"[^\w.-]", "_", Path(map_name).stem if map_name.endswith(".npz") else map_name).strip(".")


def default_out_dir(method: str, map_name: str, seed: int) -> Path:
    stamp = time.strftime("%Y-%m-%d_%H-%M-%S")
    return Path("outputs") / "render" / f"{method}_{map_label(map_name)}_s{seed}" / stamp


def log_to_tracker(tracker, paths: dict) -> None:
    """Images and the video into the run's tracker (csv keeps only the files themselves)."""
    if tracker.logger is None:
        return
    images = {k: p for k, p in paths.items() if k in ("trajectory_3d", "z_slices")}
    if tracker.backend == "wandb":
        import wandb  # heavy to import; loaded only when used

        payload = {f"render/{k}": wandb.Image(str(p)) for k, p in images.items()}
        if "gif" in paths:
            payload["render/episode"] = wandb.Video(str(paths["gif"]), format="gif")
        tracker.logger.experiment.log(payload)
    elif tracker.backend == "tensorboard":
        import imageio.v3 as iio  # heavy to import; loaded only when used

        for k, p in images.items():
            tracker.logger.experiment.add_image(f"render/{k}", iio.imread(p)[..., :3], dataformats="HWC")


def run(cfg) -> dict:

    # One intra-op thread, as the other apps: one episode is many small ops (PursuitEnv's warning).
    torch.set_num_threads(1)
    source = _source(cfg)
    map_name = cfg.map or str(source.env_config.map)
    out = Path(cfg.out) if cfg.out else default_out_dir(source.method, map_name, int(cfg.seed))
    out.mkdir(parents=True, exist_ok=True)
    OmegaConf.save(cfg, out / "render_config.yaml", resolve=True)
    paths = render_episode_artifacts(
        source, out, map_name=cfg.map, seed=int(cfg.seed), stage=int(cfg.stage),
        env_overrides=OmegaConf.to_container(cfg.env), deterministic=bool(cfg.deterministic),
        device=cfg.device, video=tuple(cfg.video), fps=int(cfg.fps), max_frames=int(cfg.max_frames),
    )  # fmt: skip
    tracker = Tracker(cfg.tracker, out, f"render-{source.method}-{map_label(map_name)}-s{cfg.seed}",
                      OmegaConf.to_container(cfg, resolve=True), group=source.method)
    try:
        log_to_tracker(tracker, paths)
    finally:
        tracker.close()
    return paths


def main(argv: list[str] | None = None) -> int:
    # Bad input here: RenderAppError, EvalConfigError, CheckpointError, EnvConfigError, ...
    def body(args: list[str]) -> str:
        paths = run(parse_args(args))
        return "wrote " + ", ".join(str(p) for p in paths.values())

    argv = sys.argv[1:] if argv is None else list(argv)
    return run_command(PROG, lambda: f"{PROG}: {body(argv)}", doc=__doc__, argv=argv)


if __name__ == "__main__":
    sys.exit(main())
