"""The report's pictures of behaviour: one rendered episode per method and the training curves.

Kept apart from `pursuit.reporting.report` (tables and sweep plots from episode tables) because these
run a policy (one episode, through `pursuit.reporting.plots`) or read training logs (through
`pursuit.reporting.curves`).
"""

from __future__ import annotations

from pathlib import Path

from pursuit.names import inside
from pursuit.reporting.curves import CurvesError, plot_training_curves
from pursuit.reporting.video import render_episode_artifacts
from pursuit.training.climb import read_climb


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


def method_of_run(name: str) -> str:
    """The method of a pursuit-train run name, ``<baseline>_s<seed>`` (conf/config.yaml's
    ``logger.name``, the folder names of models/)."""
    return name.rsplit("_s", 1)[0]


def logged_run_dirs(paths) -> dict[str, list[Path]]:
    """{method: training run dirs} under ``paths``: every folder holding a csv training log
    (`csv/<baseline>_s<seed>/scalars/`, pursuit-train's run name), its method read off that name.
    The report of record's curves come from the logs shipped beside the checkpoints (models/)."""
    found: dict[str, list[Path]] = {}
    for root in map(Path, paths):
        for scalars in sorted(root.rglob("csv/*/scalars")):
            run_dir, method = scalars.parent.parent.parent, method_of_run(scalars.parent.name)
            if run_dir not in found.setdefault(method, []):
                found[method].append(run_dir)
    return found


def curves_section(runs, out_dir: Path, display_name, logs=None) -> list[str]:
    """Plot success, collision and return against frames for the training runs behind the
    evaluated checkpoints, or for those logged under ``logs`` (``logged_run_dirs``), one figure
    per method with a line per run (curriculum stage changes marked); empty when there are none."""
    dirs = training_run_dirs(runs) if logs is None else logged_run_dirs(logs)
    dirs = {m: d for m, d in dirs.items() if d}
    if not dirs:
        return []
    md = ["## Training curves", ""]
    for method, run_dirs in dirs.items():
        png = inside(out_dir / f"training_curves_{method}.png", out_dir, f"method {method!r}")
        try:
            labels = [f"{display_name(method)} {d.name.removeprefix(method + '_')}" for d in run_dirs]
            plot_training_curves(run_dirs, png, labels=labels)
        except CurvesError as err:
            md += [f"{display_name(method)}: no training curves: {err}", ""]
            continue
        md += [f"### {display_name(method)}", "", f"![training curves]({png.name})", ""]
    return md


def climb_section(paths, display_name, method_order) -> list[str]:
    """The curriculum climb of every shipped run under ``paths`` (each folder's ``climb.txt``, as
    `pursuit-release` writes it): minutes and frames to each stage and what promoted it; empty
    when there is none."""
    climbs: dict[str, list[tuple[str, dict]]] = {}
    for root in map(Path, paths):
        for txt in sorted(root.rglob("climb.txt")):
            method = method_of_run(txt.parent.name)
            climbs.setdefault(method, []).append((txt.parent.name, read_climb(txt)))
    if not climbs:
        return []
    stages = sorted({p["stage"] for runs in climbs.values() for _, c in runs for p in c["promotions"]})
    md = ["## Curriculum climbs", "",
          "Wall minutes and frames at which each stage began, on one core; 'by the budget' where the "
          "stage's frame budget, not the recent training success, promoted it.", "",
          "| run | " + " | ".join(f"Stage {s}" for s in stages) + " | frames in |",
          "|---|" + "---|" * (len(stages) + 1)]
    for method in method_order(list(climbs)):
        for name, c in climbs[method]:
            at = {p["stage"]: p for p in c["promotions"]}
            cells = [f"{at[s]['minutes']:.1f} min ({at[s]['frames'] / 1e6:.2f} M)"
                     + (", by the budget" if at[s]["cause"] == "frame budget" else "") if s in at else "–"
                     for s in stages]
            md.append(f"| {name} | " + " | ".join(cells)
                      + f" | {c['frames'] / 1e6:.2f} M in {c['seconds'] / 60:.1f} min |")
    return md + [""]
