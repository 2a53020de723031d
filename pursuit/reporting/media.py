"""The report's pictures of behaviour: one rendered episode per method and the training curves.

Kept apart from `pursuit.reporting.report` (tables and sweep plots from episode tables) because these
run a policy (one episode, through `pursuit.reporting.plots`) or read training logs (through
`pursuit.reporting.curves`).
"""

from __future__ import annotations

from pathlib import Path


def method_sources(runs) -> dict[str, object]:
    """{method: what `render_episode_artifacts` accepts}: the checkpoint behind a method's
    evaluation, or the scripted baseline's name. The `main` suite's run is preferred."""
    sources: dict[str, object] = {}
    for run in sorted(runs, key=lambda r: r.meta.get("suite") != "main"):
        method, source = run.meta.get("method"), run.meta.get("source", {})
        if method in sources:
            continue
        if source.get("checkpoint"):
            sources[method] = source["checkpoint"]
        elif source.get("baseline") or source.get("scripted"):
            sources[method] = source.get("baseline") or source.get("scripted")
    return sources


def training_run_dirs(runs) -> dict[str, list[Path]]:
    """{method: training run dirs} found from the checkpoints the evaluations used
    (a checkpoint lives in `<run dir>/checkpoints/`)."""
    found: dict[str, list[Path]] = {}
    for run in runs:
        ckpt = run.meta.get("source", {}).get("checkpoint")
        if not ckpt:
            continue
        path = Path(ckpt)
        run_dir = path.parent.parent if path.parent.name == "checkpoints" else path.parent
        dirs = found.setdefault(run.meta["method"], [])
        if run_dir.is_dir() and run_dir not in dirs:
            dirs.append(run_dir)
    return found


def episodes_section(
    runs, out_dir: Path, display_name, *, map_name: str = "stage5", seed: int = 0, max_frames: int = 80,
    env_overrides: dict | None = None,
) -> list[str]:
    """Render one Stage-5 episode per method into `out_dir/episodes/<method>/` and return the
    Markdown that embeds its Z-slice view, 3D trajectory and GIF."""
    from pursuit.reporting.video import render_episode_artifacts

    md = ["## One episode per method", "", f"Stage 5 on `{map_name}`, seed {seed}, deterministic policy.", ""]
    for method, source in method_sources(runs).items():
        folder = out_dir / "episodes" / method
        paths = render_episode_artifacts(
            source, folder, map_name=map_name, seed=seed, stage=5, env_overrides=env_overrides,
            video=("gif",), max_frames=max_frames,
        )
        rel = {k: Path(p).relative_to(out_dir).as_posix() for k, p in paths.items() if k != "record"}
        md += [f"### {display_name(method)}", ""]
        kinds = [k for k in ("z_slices", "trajectory_3d", "gif") if k in rel]
        md += [f"![{method} {kind}]({rel[kind]})" for kind in kinds]
        md.append("")
    return md


def curves_section(runs, out_dir: Path, display_name) -> list[str]:
    """Plot success, collision and return against frames for the training runs behind the
    evaluated checkpoints (curriculum stage changes marked); empty when there are none."""
    from pursuit.reporting.curves import CurvesError, plot_training_curves

    dirs = training_run_dirs(runs)
    if not dirs:
        return []
    flat = [d for method in dirs for d in dirs[method]]
    labels = [f"{display_name(method)} {d.name}" for method in dirs for d in dirs[method]]
    try:
        png = plot_training_curves(flat, out_dir / "training_curves.png", labels=labels)
    except CurvesError as err:
        return ["## Training curves", "", f"No training curves: {err}", ""]
    return ["## Training curves", "", f"![training curves]({Path(png).relative_to(out_dir).as_posix()})", ""]
