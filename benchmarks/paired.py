"""A learned row against GUIDANCE (or any two evaluations) on the same spawns, paired (SPEC §9).

    python benchmarks/paired.py RUN_EVAL_DIR GUIDANCE_EVAL_DIR [--setting nominal]
    python benchmarks/paired.py RUN_S100,RUN_S101 GUIDANCE_S100,GUIDANCE_S101

Each argument is a `pursuit-eval` output folder (its `episodes.csv`, or, in a folder archived under
`results/eval/`, its `settings/*/episodes.csv`), an episode table, or several joined by commas
(e.g. one per evaluation seed: their tables are concatenated; episodes pair on setting, seed and
index). Prints, per setting, the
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


def report(args) -> str:
    tables = [metrics.concat_tables([t for p in side.split(",") for t in episode_tables(p)])
              for side in (args.table, args.reference)]
    settings = [s for s in dict.fromkeys(tables[0]["setting"].tolist()) if s in set(tables[1]["setting"])]
    if args.setting:
        if args.setting not in settings:
            raise PursuitError(f"--setting {args.setting} is not a setting of both sides; they share "
                               f"{', '.join(settings) or 'none'}")
        settings = [args.setting]
    header = f"{'setting':>18} {'metric':>10} {'table':>7} {'ref':>7} {'diff':>7} {'95% CI':>17} {'pairs':>6}"
    lines = [header]
    for setting in settings:
        a, b = (metrics.select(t, t["setting"] == setting) for t in tables)
        for metric in ("success", "collision"):
            d = metrics.paired_difference(a, b, metric)
            lines.append(f"{setting:>18} {metric:>10} {d['table_mean']:>7.3f} {d['reference_mean']:>7.3f} "
                         f"{d['mean']:>+7.3f} [{d['ci_low']:>+6.3f}, {d['ci_high']:>+6.3f}] {d['pairs']:>6}")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("table")
    parser.add_argument("reference")
    parser.add_argument("--setting", default=None, help="one setting only (default: every shared one)")
    args = parser.parse_args()
    sys.exit(run_command("paired.py", lambda: report(args)))


if __name__ == "__main__":
    main()
