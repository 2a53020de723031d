"""`pursuit-report RUNS...`: gather `pursuit-eval` outputs into the paper's tables and figures (SPEC §9).

    pursuit-report outputs/eval/main/2026-01-01_12-00-00 multirun/eval/2026-01-02_09-00-00 --out report

RUNS are evaluation run dirs or any dirs above them (a Hydra multirun dir): every folder holding an
`eval_meta.json` is a run. Writes, in --out:

    report.md          main table beside the paper's, one table + plot per sweep, zero-shot by density
    <suite>.png        success and collision against the perturbation, a line per method, CI bands
    summary.json       the recomputed per-(suite, method, setting) summaries
    marl_eval.json     the raw per-episode data in InstaDeep marl-eval's format

Seeds, project choice: when a (suite, method) has one run, its evaluation seeds are the units of
mean ± std; when it has several runs (training seeds of one baseline), each run is one unit.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pursuit import metrics

# SPEC §9, the paper's Stage-5 table: (mean, std) over 3 seeds x 500 episodes.
PAPER_MAIN = {
    "OURS-LITE": {
        "success": (0.753, 0.091),
        "clean_success": (0.752, 0.091),
        "collision": (0.223, 0.066),
        "steps": (683.6, 269.4),
    },
    "FULL OBS": {
        "success": (0.721, 0.071),
        "clean_success": (0.721, 0.072),
        "collision": (0.253, 0.089),
        "steps": (655.4, 106.7),
    },
    "EUCLIDEAN": {
        "success": (0.586, 0.120),
        "clean_success": (0.583, 0.121),
        "collision": (0.353, 0.092),
        "steps": (887.9, 237.7),
    },
    "LOCAL-NO-GATE": {
        "success": (0.569, 0.090),
        "clean_success": (0.568, 0.089),
        "collision": (0.389, 0.106),
        "steps": (669.1, 223.2),
    },
    "CTDE MAPPO": {
        "success": (0.006, 0.004),
        "clean_success": (0.006, 0.004),
        "collision": (0.159, 0.111),
        "steps": (2806.8, 139.1),
    },
    "APF+PN": {
        "success": (0.125, 0.007),
        "clean_success": (0.125, 0.007),
        "collision": (0.875, 0.007),
        "steps": (124.9, 2.0),
    },
}
PAPER_SPEED_OURS_LITE = {7.0: 0.907, 10.0: 0.790}  # success at the sweep's ends
PAPER_ZEROSHOT_NOTE = (
    "paper, density 0.24, OURS-LITE: about 0.61 success, collision < 0.40, 350-450 avg steps"
)
METHOD_NAMES = {
    "ours_lite": "OURS-LITE",
    "full_obs": "FULL OBS",
    "euclidean": "EUCLIDEAN",
    "local_no_gate": "LOCAL-NO-GATE",
    "ctde_mappo": "CTDE MAPPO",
    "apf_pn": "APF+PN",
}
MAIN_COLUMNS = (
    ("success", "success"),
    ("clean_success", "clean"),
    ("collision", "collision"),
    ("steps", "avg steps"),
)
SWEEP_LABELS = {
    "speed": "evader speed (m/s)",
    "yaw": "yaw-rate cap (rad/s)",
    "noise": "observation noise sigma",
    "delay": "action delay (steps)",
    "zeroshot": "urban-canyon density",
}


class ReportError(ValueError):
    """Nothing usable to report on; the message names the path and the fix."""


def display_name(method: str) -> str:
    return METHOD_NAMES.get(method, method)


def method_order(methods) -> list[str]:
    paper = list(PAPER_MAIN)
    return sorted(
        methods, key=lambda m: (paper.index(display_name(m)) if display_name(m) in paper else 99, m)
    )


@dataclass
class Run:
    path: Path
    meta: dict
    tables: dict[str, metrics.EpisodeTable] = field(default_factory=dict)  # complete settings only


def find_runs(paths) -> list[Run]:
    runs = []
    for root in map(Path, paths):
        if not root.exists():
            raise ReportError(f"{root} does not exist; pass evaluation run dirs or a multirun dir")
        for meta_file in sorted(root.rglob("eval_meta.json")):
            run = Run(meta_file.parent, json.loads(meta_file.read_text()))
            for name in run.meta["settings"]:
                table_file = run.path / "settings" / name / "episodes.csv"
                if table_file.is_file():
                    run.tables[name] = metrics.read_csv(table_file)
            if run.tables:
                runs.append(run)
    if not runs:
        raise ReportError(
            f"no finished evaluation under {', '.join(map(str, paths))}; run pursuit-eval first"
        )
    return runs


def sweep_x(value: str) -> float:
    """The plotted abscissa of a setting: its numeric value, or the number in a map name (density)."""
    try:
        return float(value)
    except ValueError:
        found = re.findall(r"[-+]?\d*\.?\d+", value)
        return float(found[-1]) if found else float("nan")


def gather(runs: list[Run], **stats) -> dict[str, dict[str, dict]]:
    """suite -> method -> {"settings", "values", "table", "summaries", "unit", "runs"}."""
    grouped: dict[tuple[str, str], list[Run]] = {}
    for run in runs:
        grouped.setdefault((run.meta["suite"], run.meta["method"]), []).append(run)
    out: dict[str, dict[str, dict]] = {}
    for (suite, method), group in grouped.items():
        settings = list(dict.fromkeys(s for r in group for s in r.meta["settings"]))
        tables = []
        for i, run in enumerate(group):
            for table in run.tables.values():
                t = dict(table)
                t["unit"] = (
                    np.array([f"run{i}"] * len(t["seed"])) if len(group) > 1 else t["seed"].astype(str)
                )
                tables.append(metrics.make_table(t))
        table = metrics.concat_tables(tables)
        present = [s for s in settings if s in set(table["setting"].tolist())]
        summaries = metrics.summarise_by(table, "setting", unit="unit", **stats)
        values = {s: table["value"][table["setting"] == s][0] for s in present}
        out.setdefault(suite, {})[method] = {
            "settings": present, "values": values, "table": table, "runs": [str(r.path) for r in group],
            "summaries": {s: summaries[s] for s in present}, "unit": "run" if len(group) > 1 else "seed",
            "frames": [r.meta.get("source", {}).get("frames") for r in group],
        }  # fmt: skip
    return out


def _fmt(stat: dict | None, digits: int) -> str:
    if stat is None or stat["mean"] is None:
        return "n/a"
    std = 0.0 if stat["std"] is None else stat["std"]
    return f"{stat['mean']:.{digits}f} ± {std:.{digits}f}"


def _ci(stat: dict, digits: int) -> str:
    if stat["ci_low"] is None:
        return "n/a"
    return f"[{stat['ci_low']:.{digits}f}, {stat['ci_high']:.{digits}f}]"


def _digits(metric: str) -> int:
    return 1 if metric in ("steps", "return", "time_to_capture") else 3


def main_table(results: dict) -> list[str]:
    by_method = results.get("main", {})
    lines = [
        "| method | source | " + " | ".join(h for _, h in MAIN_COLUMNS) + " | episodes × units |",
        "|---|---|" + "---|" * len(MAIN_COLUMNS) + "---|",
    ]
    for method in method_order(by_method):
        entry = by_method[method]
        s = entry["summaries"][entry["settings"][0]]
        cells = [_fmt(s["metrics"][k], _digits(k)) for k, _ in MAIN_COLUMNS]
        n = f"{s['episodes'] // len(s['units'])} × {len(s['units'])} {entry['unit']}s"
        lines.append(f"| {display_name(method)} | ours | " + " | ".join(cells) + f" | {n} |")
        paper = PAPER_MAIN.get(display_name(method))
        if paper:
            cells = [f"{paper[k][0]:.{_digits(k)}f} ± {paper[k][1]:.{_digits(k)}f}" for k, _ in MAIN_COLUMNS]
            lines.append(f"| {display_name(method)} | paper | " + " | ".join(cells) + " | 500 × 3 seeds |")
    ci_lines = [
        "",
        "95 % bootstrap confidence intervals of our mean over units:",
        "",
        "| method | " + " | ".join(h for _, h in MAIN_COLUMNS) + " |",
        "|---|" + "---|" * len(MAIN_COLUMNS),
    ]
    for method in method_order(by_method):
        entry = by_method[method]
        s = entry["summaries"][entry["settings"][0]]
        ci_lines.append(
            f"| {display_name(method)} | "
            + " | ".join(_ci(s["metrics"][k], _digits(k)) for k, _ in MAIN_COLUMNS)
            + " |"
        )
    return lines + ci_lines


def sweep_series(by_method: dict) -> dict[str, dict[str, dict[str, list]]]:
    """metric -> method -> {"x", "mean", "ci_low", "ci_high"} in sweep order (the plotted data)."""
    series: dict[str, dict[str, dict[str, list]]] = {"success": {}, "collision": {}}
    for method in method_order(by_method):
        entry = by_method[method]
        for metric in series:
            stats = [entry["summaries"][s]["metrics"][metric] for s in entry["settings"]]
            series[metric][display_name(method)] = {
                "x": [sweep_x(entry["values"][s]) for s in entry["settings"]],
                "mean": [st["mean"] for st in stats],
                "ci_low": [st["ci_low"] for st in stats],
                "ci_high": [st["ci_high"] for st in stats],
            }
    return series


def plot_sweep(suite: str, series: dict, label: str):
    """Success and collision against the perturbation; a line per method with its CI band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharex=True)
    for ax, metric in zip(axes, ("success", "collision")):
        for method, s in series[metric].items():
            nan = lambda v: [np.nan if x is None else x for x in v]  # noqa: E731
            (line,) = ax.plot(s["x"], nan(s["mean"]), marker="o", label=method)
            ax.fill_between(s["x"], nan(s["ci_low"]), nan(s["ci_high"]), color=line.get_color(), alpha=0.2)
        if suite == "speed" and metric == "success" and "OURS-LITE" in series[metric]:
            ax.plot(
                list(PAPER_SPEED_OURS_LITE),
                list(PAPER_SPEED_OURS_LITE.values()),
                "kx",
                markersize=9,
                label="OURS-LITE (paper)",
            )
        ax.set_xlabel(label)
        ax.set_ylabel(f"{metric} rate")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.set_title(f"{suite}: {metric}")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    return fig


def sweep_table(by_method: dict) -> list[str]:
    methods = method_order(by_method)
    settings = list(dict.fromkeys(s for m in methods for s in by_method[m]["settings"]))
    head = "| setting | " + " | ".join(
        f"{display_name(m)} success | {display_name(m)} collision" for m in methods
    )
    lines = [head + " |", "|---|" + "---|---|" * len(methods)]
    for s in settings:
        cells = []
        for m in methods:
            summ = by_method[m]["summaries"].get(s)
            cells += (
                [_fmt(summ["metrics"]["success"], 3), _fmt(summ["metrics"]["collision"], 3)]
                if summ
                else ["n/a", "n/a"]
            )
        lines.append(f"| {s} | " + " | ".join(cells) + " |")
    return lines


def zeroshot_table(by_method: dict) -> list[str]:
    lines = ["| density | method | success | collision | avg steps | return |", "|---|---|---|---|---|---|"]
    rows = []
    for m in method_order(by_method):
        entry = by_method[m]
        for s in entry["settings"]:
            rows.append((sweep_x(entry["values"][s]), display_name(m), entry["summaries"][s]["metrics"]))
    for density, name, mt in sorted(rows, key=lambda r: r[0]):
        lines.append(
            f"| {density:.2f} | {name} | {_fmt(mt['success'], 3)} | {_fmt(mt['collision'], 3)} | "
            f"{_fmt(mt['steps'], 1)} | {_fmt(mt['return'], 2)} |"
        )
    return lines + ["", f"For comparison, {PAPER_ZEROSHOT_NOTE}."]


def marl_eval_json(results: dict) -> dict:
    """{"pursuit": {task: {algorithm: {run: {"step_0": {...}, "absolute_metrics": {...}}}}}}, one task per
    (suite, setting), one run per unit; metric lists hold one value per episode."""
    names = ("success", "clean_success", "collision", "steps", "return")
    out: dict = {"pursuit": {}}
    for suite, by_method in results.items():
        for method, entry in by_method.items():
            table = entry["table"]
            frames = next((f for f in entry["frames"] if f is not None), 0)
            for setting in entry["settings"]:
                task = out["pursuit"].setdefault(f"{suite}-{setting}", {})
                algo = task.setdefault(display_name(method), {})
                rows = table["setting"] == setting
                for unit in dict.fromkeys(table["unit"][rows].tolist()):
                    sel = rows & (table["unit"] == unit)
                    episode_metrics = {k: table[k][sel].astype(float).tolist() for k in names}
                    algo[f"seed_{unit}"] = {
                        "step_0": {"step_count": int(frames), **episode_metrics},
                        "absolute_metrics": episode_metrics,
                    }
    return out


@dataclass
class Report:
    markdown: Path
    plots: dict[str, Path]
    series: dict[str, dict]
    marl_eval: Path


def write_report(
    paths, out_dir, *, n_boot: int = 2000, ci: str = "stratified", tracker: str = "none",
    episodes: dict | None = None,
) -> Report:
    """`episodes`: None renders no episode; else keyword arguments of
    `report_media.episodes_section` (e.g. {"map_name": "stage5"}) for one episode per method."""
    from pursuit import report_media

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    runs = find_runs(paths)
    results = gather(runs, n_boot=n_boot, ci=ci)
    md = [
        "# pursuit evaluation report",
        "",
        "Mean ± std over units (evaluation seeds, or training runs when a method has several); "
        "95 % bootstrap CIs below each table. Generated by `pursuit-report`.",
        "",
    ]
    if "main" in results:
        stages = sorted({r.meta.get("stage", 5) for r in runs if r.meta.get("suite") == "main"})
        if stages == [5]:
            md += ["## Main benchmark (Stage 5)", ""]
        else:
            md += [f"## Main benchmark (stage {', '.join(map(str, stages))})", "",
                   "Not the paper's Stage-5 game: the paper's rows are for reference only.", ""]
        md += [*main_table(results), ""]
    plots, all_series = {}, {}
    for suite in [s for s in ("speed", "yaw", "noise", "delay", "zeroshot") if s in results] + sorted(
        s for s in results if s not in ("main", "speed", "yaw", "noise", "delay", "zeroshot")
    ):
        by_method = results[suite]
        all_series[suite] = sweep_series(by_method)
        fig = plot_sweep(suite, all_series[suite], SWEEP_LABELS.get(suite, "setting"))
        plots[suite] = out_dir / f"{suite}.png"
        fig.savefig(plots[suite], dpi=110)
        import matplotlib.pyplot as plt

        plt.close(fig)
        title = "Zero-shot transfer by map density" if suite == "zeroshot" else f"Sweep: {suite}"
        md += [f"## {title}", "", f"![{suite}]({plots[suite].name})", ""]
        md += zeroshot_table(by_method) if suite == "zeroshot" else sweep_table(by_method)
        md.append("")
    md += report_media.curves_section(runs, out_dir, display_name)
    if episodes is not None:
        md += report_media.episodes_section(runs, out_dir, display_name, **episodes)
    md += ["## Runs", ""] + [
        f"- {suite} / {display_name(m)}: {', '.join(e['runs'])}"
        for suite, bm in results.items()
        for m, e in bm.items()
    ]
    markdown = out_dir / "report.md"
    markdown.write_text("\n".join(md) + "\n")
    summaries = {s: {m: e["summaries"] for m, e in bm.items()} for s, bm in results.items()}
    (out_dir / "summary.json").write_text(json.dumps(summaries, indent=2, allow_nan=False) + "\n")
    marl = out_dir / "marl_eval.json"
    marl.write_text(json.dumps(marl_eval_json(results), allow_nan=False) + "\n")
    if tracker == "wandb":
        _log_to_wandb(out_dir, markdown, plots)
    return Report(markdown, plots, all_series, marl)


def _log_to_wandb(out_dir: Path, markdown: Path, plots: dict[str, Path]) -> None:
    import wandb

    run = wandb.init(project="pursuit", job_type="report", mode="offline", dir=str(out_dir))
    run.log({f"report/{s}": wandb.Image(str(p)) for s, p in plots.items()})
    run.log({"report/markdown": wandb.Html(f"<pre>{markdown.read_text()}</pre>")})
    run.finish()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="pursuit-report", description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="evaluation run dirs or dirs above them (multirun)")
    parser.add_argument("--out", default="report", help="output folder (default: ./report)")
    parser.add_argument("--n-boot", type=int, default=2000, help="bootstrap resamples")
    parser.add_argument("--ci", choices=("stratified", "hierarchical"), default="stratified")
    parser.add_argument(
        "--tracker", choices=("none", "wandb"), default="none", help="also log to wandb (offline)"
    )
    parser.add_argument("--no-episodes", action="store_true", help="skip the rendered episode per method")
    parser.add_argument("--episode-map", default="stage5", help="map of the rendered episodes")
    parser.add_argument("--episode-steps", type=int, default=None, help="cap on a rendered episode's steps")
    args = parser.parse_args(argv)
    episodes = None
    if not args.no_episodes:
        overrides = {} if args.episode_steps is None else {"max_steps": args.episode_steps}
        episodes = {"map_name": args.episode_map, "env_overrides": overrides}
    try:
        report = write_report(
            args.runs, args.out, n_boot=args.n_boot, ci=args.ci, tracker=args.tracker, episodes=episodes
        )
    except (ReportError, metrics.EpisodeTableError) as err:
        print(f"pursuit-report: {err}", file=sys.stderr)
        return 2
    print(f"wrote {report.markdown} ({len(report.plots)} plots) and {report.marl_eval}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
