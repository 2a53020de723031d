"""A learned row against GUIDANCE (or any two evaluations) on the same spawns, paired (SPEC §9).

    python benchmarks/paired.py RUN_EVAL_DIR GUIDANCE_EVAL_DIR [--setting nominal]
    python benchmarks/paired.py RUN_S100,RUN_S101 GUIDANCE_S100,GUIDANCE_S101

Each argument is a `pursuit-eval` output folder (its `episodes.csv`), or several joined by commas
(e.g. one per evaluation seed: their tables are concatenated; episodes pair on setting, seed and
index). Prints, per setting, the
success and collision of each side on the matched episodes and their paired difference with a 95 %
bootstrap CI (`pursuit.evaluation.metrics.paired_difference`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pursuit.evaluation import metrics


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("table")
    parser.add_argument("reference")
    parser.add_argument("--setting", default=None, help="one setting only (default: every shared one)")
    args = parser.parse_args()
    tables = [metrics.concat_tables([metrics.read_csv(Path(p) / "episodes.csv" if Path(p).is_dir() else p)
                                     for p in side.split(",")])
              for side in (args.table, args.reference)]
    settings = [s for s in dict.fromkeys(tables[0]["setting"].tolist()) if s in set(tables[1]["setting"])]
    if args.setting:
        settings = [args.setting]
    print(f"{'setting':>18} {'metric':>10} {'table':>7} {'ref':>7} {'diff':>7} {'95% CI':>17} {'pairs':>6}")
    for setting in settings:
        a, b = (metrics.select(t, t["setting"] == setting) for t in tables)
        for metric in ("success", "collision"):
            d = metrics.paired_difference(a, b, metric)
            print(f"{setting:>18} {metric:>10} {d['table_mean']:>7.3f} {d['reference_mean']:>7.3f} "
                  f"{d['mean']:>+7.3f} [{d['ci_low']:>+6.3f}, {d['ci_high']:>+6.3f}] {d['pairs']:>6}")


if __name__ == "__main__":
    main()
