"""Curriculum benchmark: how fast training runs climb the curriculum 1 -> 5, read off their logs.

    .venv/bin/python benchmarks/curriculum.py RUN_DIR [RUN_DIR ...]

A RUN_DIR is a `pursuit-train` output dir with the csv logger (``+experiment=paper_cpu`` selects
it), e.g. one made by

    OMP_NUM_THREADS=1 pursuit-train +experiment=paper_cpu baseline=ours_lite seed=0 hydra.run.dir=RUN_DIR

For each run it prints the frames and wall minutes at which each stage began and what promoted it
(recent training success, or the stage's frame budget, from the last checkpoint's curriculum
state), the frames trained in all and the frames per second. Targets (docs/spec.md §10): every
learned run reaches Stage 5 by promotion (success, not the fallback budget) within 60 minutes on
one core; moonshot 30 minutes. The Stage-5 success target is the evaluation's (docs/results.md).
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

from pursuit.training.checkpoint import CheckpointError, load_checkpoint

TARGET_MIN, MOONSHOT_MIN = 60.0, 30.0


def _column(path: Path) -> list[tuple[int, float]]:
    rows = list(csv.reader(path.read_text().splitlines()))
    return [(int(float(r[0])), float(r[1])) for r in rows[1:] if len(r) >= 2 and r[1] != ""]


def _stage_frames(run: Path) -> int:
    """The run's train.curriculum.stage_frames (0 when its config cannot be read)."""
    from omegaconf import OmegaConf

    try:
        return int(OmegaConf.load(run / ".hydra" / "config.yaml").train.curriculum.stage_frames)
    except Exception:  # a run dir without Hydra's record: no inference
        return 0


def climb(run: Path) -> dict:
    """Stages, frames, minutes and causes of one run's promotions."""
    scalars = next(run.glob("csv/*/scalars"), None)
    if scalars is None:
        raise SystemExit(f"curriculum.py: {run} holds no csv logs (csv/*/scalars); train with logger=csv")
    stage = _column(scalars / "curriculum" / "stage.csv")
    elapsed = dict(_column(scalars / "time" / "elapsed_s.csv"))
    try:
        state = load_checkpoint(run / "checkpoints" / "last.pt")["curriculum"]
        reasons = list(state.get("promotion_reasons", []))
    except (CheckpointError, KeyError):
        reasons = []  # no checkpoint yet: causes are inferred below
    budget = _stage_frames(run)
    rows, last = [], None
    for frames, value in stage:
        if last is not None and int(value) != last:
            minutes = elapsed.get(frames, float("nan")) / 60
            rows.append({"stage": int(value), "frames": frames, "minutes": minutes})
        last = int(value)
    start = 0
    for i, row in enumerate(rows):
        # A promotion after the last checkpoint is not in its state yet: a stage that used its whole
        # frame budget was left by the budget (the budget is checked after each batch).
        inferred = "frame budget" if budget and row["frames"] - start >= budget else "success"
        row["cause"] = reasons[i] if i < len(reasons) and reasons[i] != "unknown" else inferred
        start = row["frames"]
    frames = stage[-1][0] if stage else 0
    seconds = elapsed.get(frames, float("nan"))
    return {"run": run, "promotions": rows, "stage": last, "frames": frames, "seconds": seconds}


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("runs", nargs="+", type=Path)
    args = parser.parse_args()
    ok = True
    for run in args.runs:
        c = climb(run)
        print(f"{c['run']}: stage {c['stage']} after {c['frames'] / 1e6:.2f} M frames, "
              f"{c['seconds'] / 60:.1f} min ({c['frames'] / max(c['seconds'], 1e-9):.0f} frames/s)")
        for p in c["promotions"]:
            print(f"  stage {p['stage']}: {p['frames'] / 1e6:.2f} M frames, {p['minutes']:.1f} min, "
                  f"by {p.get('cause', 'unknown')}")
        at5 = next((p for p in c["promotions"] if p["stage"] == 5), None)
        by_success = at5 is not None and all(p.get("cause") == "success" for p in c["promotions"])
        met = by_success and at5["minutes"] <= TARGET_MIN
        ok &= met
        when = "never" if at5 is None else f"at {at5['minutes']:.1f} min"
        print(f"  Stage 5 {when}; by promotion on success at every stage: {by_success}; "
              f"target <= {TARGET_MIN:.0f} min: {'met' if met else 'NOT met'}"
              f"{'; moonshot <= 30 min: met' if met and at5['minutes'] <= MOONSHOT_MIN else ''}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
