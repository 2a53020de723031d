"""A learned row against GUIDANCE (or any two evaluations) on the same spawns, paired (SPEC §9).

    python benchmarks/paired.py RUN_EVAL_DIR GUIDANCE_EVAL_DIR [--setting nominal]
    python benchmarks/paired.py RUN_S100,RUN_S101 GUIDANCE_S100,GUIDANCE_S101
    python benchmarks/paired.py SEED0_EVAL+SEED1_EVAL+SEED2_EVAL GUIDANCE_EVAL [--ci hierarchical]

Each argument is a `pursuit-eval` output folder (its `episodes.csv`, or, in a folder archived under
`results/eval/`, its `settings/*/episodes.csv`), an episode table, or several joined by commas
(e.g. one per evaluation seed: their tables are concatenated; episodes pair on setting, seed and
index); a table side of several training runs joined by ``+`` is the mean over those runs, each
paired with the reference (`pursuit.evaluation.metrics.paired_over_runs`; ``--ci hierarchical``
also resamples the runs). Prints, per setting, the
success and collision of each side on the matched episodes and their paired difference with a 95 %
bootstrap CI (`pursuit.evaluation.metrics.paired_difference`).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pursuit.errors import PursuitError
from pursuit.evaluation import metrics
from pursuit.front_door import run_command
from pursuit.reporting.report import setting_tables


def episode_tables(path: str) -> list:
    """The episode tables of one argument: a table, or a pursuit-eval folder's per-setting tables
    as the report reads them (`setting_tables`, fresh or archived), or its `episodes.csv`."""
    p = Path(path)
    if not p.is_dir():
        return [metrics.read_csv(p)]
    per_setting = list(setting_tables(p).values()) if (p / "eval_meta.json").is_file() else []
    if per_setting:
        return per_setting
    if (p / "episodes.csv").is_file():
        return [metrics.read_csv(p / "episodes.csv")]
    raise PursuitError(f"{p} holds no episodes.csv nor settings/*/episodes.csv; pass a "
                       f"pursuit-eval output folder or an episode table")


def side_table(side: str):
    """One side's episode table: its comma-joined parts concatenated."""
    return metrics.concat_tables([t for p in side.split(",") for t in episode_tables(p)])


def report(args) -> str:
    runs = [side_table(run) for run in args.table.split("+")]
    tables = [runs[0], side_table(args.reference)]
    settings = [s for s in dict.fromkeys(tables[0]["setting"].tolist()) if s in set(tables[1]["setting"])]
    if args.setting:
        if args.setting not in settings:
            raise PursuitError(f"--setting {args.setting} is not a setting of both sides; they share "
                               f"{', '.join(settings) or 'none'}")
        settings = [args.setting]
    header = f"{'setting':>18} {'metric':>10} {'table':>7} {'ref':>7} {'diff':>7} {'95% CI':>17} {'pairs':>6}"
    lines = [header]
    for setting in settings:
        b = metrics.select(tables[1], tables[1]["setting"] == setting)
        per_run = [metrics.select(t, t["setting"] == setting) for t in runs]
        for metric in ("success", "collision"):
            each = [metrics.paired_difference(a, b, metric) for a in per_run]
            d, mine, ref = each[0], sum(e["table_mean"] for e in each) / len(each), each[0]["reference_mean"]
            if len(runs) > 1:  # the mean over training runs, each paired with the reference on its spawns
                d = metrics.paired_over_runs(per_run, b, metric, ci=args.ci)
            lines.append(f"{setting:>18} {metric:>10} {mine:>7.3f} {ref:>7.3f} "
                         f"{d['mean']:>+7.3f} [{d['ci_low']:>+6.3f}, {d['ci_high']:>+6.3f}] {d['pairs']:>6}")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("table")
    parser.add_argument("reference")
    parser.add_argument("--setting", default=None, help="one setting only (default: every shared one)")
    parser.add_argument("--ci", default="stratified", choices=("stratified", "hierarchical"),
                        help="over several runs (A+B+C): resample pairs only, or the runs too")
    args = parser.parse_args()
    sys.exit(run_command("paired.py", lambda: report(args)))


if __name__ == "__main__":
    main()
