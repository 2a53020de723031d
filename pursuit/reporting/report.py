"""`pursuit-report RUNS...`: gather `pursuit-eval` outputs into the paper's tables and figures (SPEC §9).

    pursuit-report outputs/eval/main/2026-01-01_12-00-00 multirun/eval/2026-01-02_09-00-00 --out report

RUNS are evaluation run dirs or any dirs above them (a Hydra multirun dir): every folder holding an
`eval_meta.json` is a run. Writes, in --out:

    report.md          main table beside the paper's, every method minus GUIDANCE on the same spawns
                       (when GUIDANCE is among the runs), one table + plot per sweep, zero-shot by density
    <suite>.png        success and collision against the perturbation, a line per method, CI bands
    summary.json       the recomputed per-(suite, method, setting) summaries
    marl_eval.json     the raw per-episode data in InstaDeep marl-eval's format

`--archive DIR` also copies each run's episode tables and summaries to DIR (results/ holds the
project's results of record this way).

Seeds, project choice: when a (suite, method) has one run, its evaluation seeds are the units of
mean ± std; when it has several runs (training seeds of one baseline), each run is one unit.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pursuit.errors import PursuitError
from pursuit.evaluation import metrics
from pursuit.evaluation.config import MAX_N_BOOT, SUITES
from pursuit.front_door import print_error, run_command
from pursuit.names import inside, name_problem
from pursuit.reporting import media as report_media
from pursuit.reporting.paired import (
    ordering_rows,
    ordering_table,
    paired_rows,
    paired_table,
    paired_verdicts,
)
from pursuit.reporting.tables import (
    SWEEP_LABELS,
    display_name,
    failure_table,
    main_table,
    marl_eval_json,
    method_order,
    plot_sweep,
    sweep_series,
    sweep_table,
    zeroshot_table,
)


class ReportError(PursuitError):
    """Nothing usable to report on; the message names the path and the fix."""


@dataclass
class Run:
    path: Path
    meta: dict
    tables: dict[str, metrics.EpisodeTable] = field(default_factory=dict)  # complete settings only


def setting_tables(run_dir: Path, meta: dict | None = None) -> dict:
    """{setting: episode table} of one pursuit-eval folder (fresh or archived): the settings its
    ``eval_meta.json`` names, each read from ``settings/<name>/episodes.csv`` where it was written."""
    run_dir = Path(run_dir)
    if meta is None:
        meta = json.loads((run_dir / "eval_meta.json").read_text())
    tables = {}
    for name in meta["settings"]:
        table_file = run_dir / "settings" / name / "episodes.csv"
        if table_file.is_file():
            tables[name] = metrics.read_csv(table_file)
    return tables


def read_meta(meta_file: Path) -> tuple[dict | None, str | None]:
    """A run's ``eval_meta.json`` and None, or None and why it is not one pursuit-eval writes (not
    JSON, not an object, a suite, method or setting that is missing or not a plain name: each of
    these becomes a file name of the report)."""
    try:
        meta = json.loads(meta_file.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        return None, f"its eval_meta.json is not JSON ({type(err).__name__}); rerun pursuit-eval there"
    if not isinstance(meta, dict):
        kind = type(meta).__name__
        return None, f"its eval_meta.json holds a {kind}, not an object; rerun pursuit-eval there"
    settings = meta.get("settings")
    if not isinstance(settings, list) or not settings:
        return None, "its eval_meta.json lists no settings; rerun pursuit-eval there"
    for key, value in [("suite", meta.get("suite")), ("method", meta.get("method"))] + [
            ("setting", s) for s in settings]:
        if not isinstance(value, str) or name_problem(value) is not None:
            return None, f"its eval_meta.json names {key} {value!r}, not a plain name; rerun pursuit-eval"
    return meta, None


def find_runs(paths) -> list[Run]:
    runs = []
    for root in map(Path, paths):
        if not root.exists():
            raise ReportError(f"{root} does not exist; pass evaluation run dirs or a multirun dir")
        for meta_file in sorted(root.rglob("eval_meta.json")):
            meta, problem = read_meta(meta_file)
            if problem is not None:
                print(f"pursuit-report: skipped {meta_file.parent}: {problem}", file=sys.stderr)
                continue
            run = Run(meta_file.parent, meta)
            run.tables = setting_tables(run.path, run.meta)
            if run.tables:
                runs.append(run)
    if not runs:
        raise ReportError(
            f"no finished evaluation under {', '.join(map(str, paths))}; run pursuit-eval first"
        )
    return runs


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


def archive_runs(runs: list[Run], dest: str | Path) -> list[Path]:
    """Copy what a report reads of each run (eval_meta.json, the summaries, each finished setting's
    episodes.csv) to ``dest/<method>_<suite>[_s<train seed>]``: a few hundred KB per sweep, enough to
    rebuild the report anywhere (`pursuit-report DEST`). An existing folder of that name is replaced."""
    dest = Path(dest)
    written = []
    for run in runs:
        seed = run.meta.get("source", {}).get("train_seed")
        name = f"{run.meta['method']}_{run.meta['suite']}" + ("" if seed is None else f"_s{seed}")
        target = dest / name
        if target in written:
            raise ReportError(f"two runs would be archived as {target}; archive them in two calls")
        tmp = target.with_name(target.name + ".tmp")
        shutil.rmtree(tmp, ignore_errors=True)
        files = ["eval_meta.json", "summary.json"] + [
            f"settings/{s}/{f}" for s in run.tables for f in ("episodes.csv", "summary.json")
        ]
        for rel in files:
            if (run.path / rel).is_file():
                (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(run.path / rel, tmp / rel)
        shutil.rmtree(target, ignore_errors=True)
        tmp.replace(target)
        written.append(target)
    return written


@dataclass
class Report:
    markdown: Path
    plots: dict[str, Path]
    series: dict[str, dict]
    marl_eval: Path
    verdicts: list[str] = field(default_factory=list)  # main: each method against GUIDANCE, in words


def write_report(
    paths, out_dir, *, n_boot: int = 2000, ci: str = "stratified", tracker: str = "none",
    episodes: dict | None = None, curves=None,
) -> Report:
    """`episodes`: None renders no episode; else keyword arguments of
    `report_media.episodes_section` (e.g. {"map_name": "stage5"}) for one episode per method.
    `curves`: folders whose csv training logs are plotted (e.g. ["models"]), in place of the runs
    found from the evaluated checkpoints' paths (which exist only where they were trained)."""
    if isinstance(n_boot, bool) or not isinstance(n_boot, int) or not 1 <= n_boot <= MAX_N_BOOT:
        raise ReportError(f"--n-boot {n_boot} must be 1 to {MAX_N_BOOT} bootstrap resamples (with none "
                          f"there is no confidence interval); e.g. --n-boot 2000")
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
    failures = failure_table(results)
    if failures:
        md += ["### How the `main` episodes ended", "",
               "Fractions of each method's episodes; a collision by its kind (SPEC §2: an occupied voxel, "
               "a teammate, the shield's clearance).", "", *failures, ""]
    pairs = paired_rows(results, n_boot=n_boot, ci=ci)
    paired = paired_table(pairs)
    if paired:
        md += ["## Paired against GUIDANCE", "",
               "Each method's success and collision minus GUIDANCE's on the same spawns (the same "
               "setting, evaluation seed and episode index), the mean over its training runs with a "
               f"95 % bootstrap CI ({ci}); GUIDANCE is the prior every residual actor starts from.", "",
               *paired, ""]
    orderings = ordering_table(ordering_rows(results, n_boot=n_boot, ci=ci))
    if orderings:
        md += ["## The paper's orderings, on the same spawns", "",
               "Each ordering the paper's Stage-5 table shows between learned methods: the higher "
               "method's success minus the lower's on the same spawns (per spawn, the mean over each "
               f"method's training runs), with a 95 % bootstrap CI ({ci}); 'holds' when the CI is above "
               "zero, 'reversed' when below.", "", *orderings, ""]
    plots, all_series = {}, {}
    sweeps = SUITES[1:]  # the protocol's order after main
    for suite in [s for s in sweeps if s in results] + sorted(
        s for s in results if s not in SUITES
    ):
        by_method = results[suite]
        all_series[suite] = sweep_series(by_method)
        fig = plot_sweep(suite, all_series[suite], SWEEP_LABELS.get(suite, "setting"))
        plots[suite] = inside(out_dir / f"{suite}.png", out_dir, f"suite {suite!r}")
        fig.savefig(plots[suite], dpi=110)
        import matplotlib.pyplot as plt  # heavy to import; loaded only when used

        plt.close(fig)
        title = "Zero-shot transfer by map density" if suite == "zeroshot" else f"Sweep: {suite}"
        md += [f"## {title}", "", f"![{suite}]({plots[suite].name})", ""]
        md += zeroshot_table(by_method) if suite == "zeroshot" else sweep_table(by_method)
        md.append("")
    if curves is not None:
        md += report_media.climb_section(curves, display_name, method_order)
    md += report_media.curves_section(runs, out_dir, display_name, logs=curves)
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
    return Report(markdown, plots, all_series, marl, paired_verdicts(pairs))


def _log_to_wandb(out_dir: Path, markdown: Path, plots: dict[str, Path]) -> None:
    import wandb  # heavy to import; loaded only when used

    run = wandb.init(project="pursuit", job_type="report", mode="offline", dir=str(out_dir))
    run.log({f"report/{s}": wandb.Image(str(p)) for s, p in plots.items()})
    run.log({"report/markdown": wandb.Html(f"<pre>{markdown.read_text()}</pre>")})
    run.finish()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="pursuit-report", description=__doc__.splitlines()[0])
    # argparse's refusal is a usage block and a line; here it is the line alone, as every command's
    parser.error = lambda message: sys.exit(print_error("pursuit-report", ReportError(message)))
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
    parser.add_argument("--curves", nargs="+", default=None, metavar="DIR",
                        help="plot the csv training logs under DIR (e.g. models) instead of those of the "
                             "evaluated checkpoints' run dirs, and table the climb.txt files under DIR")
    parser.add_argument(
        "--archive", default=None, metavar="DIR", help="also copy each run's episode tables to DIR/<run>"
    )
    try:
        args = parser.parse_args(argv)
    except SystemExit as exit_:  # --help (0) or the one line above (2), as a return code
        return int(exit_.code or 0)
    episodes = None
    if not args.no_episodes:
        overrides = {} if args.episode_steps is None else {"max_steps": args.episode_steps}
        episodes = {"map_name": args.episode_map, "env_overrides": overrides}

    def body() -> str:
        report = write_report(
            args.runs, args.out, n_boot=args.n_boot, ci=args.ci, tracker=args.tracker, episodes=episodes,
            curves=args.curves,
        )
        archived = archive_runs(find_runs(args.runs), args.archive) if args.archive else []
        line = "\n".join([*report.verdicts,
                          f"wrote {report.markdown} ({len(report.plots)} plots) and {report.marl_eval}"])
        return line + (f"\narchived {len(archived)} runs in {args.archive}" if archived else "")

    return run_command("pursuit-report", body)


if __name__ == "__main__":
    sys.exit(main())
