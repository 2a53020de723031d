"""Curriculum benchmark: how fast training runs climb the curriculum 1 -> 5, read off their logs.

    .venv/bin/python benchmarks/curriculum.py RUN_DIR [RUN_DIR ...]

A RUN_DIR is a `pursuit-train` output dir with the csv logger (``+experiment=paper_cpu`` selects
it), e.g. one made by

    OMP_NUM_THREADS=1 pursuit-train +experiment=paper_cpu baseline=ours_lite seed=0 hydra.run.dir=RUN_DIR

For each run it prints the frames and wall minutes at which each stage began and what promoted it
(recent training success, or the stage's frame budget, from the last checkpoint's curriculum
state), the frames trained in all and the frames per second (`pursuit.training.climb`, which
`pursuit-release` also writes beside a shipped checkpoint as climb.txt). Targets (docs/spec.md §10): every
learned run reaches Stage 5 by promotion (success, not the fallback budget) within 60 minutes on
one core; moonshot 30 minutes. The Stage-5 success target is the evaluation's (docs/results.md).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pursuit.errors import PursuitError
from pursuit.training.climb import climb, climb_met, format_climb


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("runs", nargs="+", type=Path)
    args = parser.parse_args()
    ok = True
    for run in args.runs:
        try:
            c = climb(run)
        except PursuitError as err:
            print(f"curriculum.py: {err}", file=sys.stderr)
            return 2
        print(format_climb(c), end="")
        ok &= climb_met(c)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
