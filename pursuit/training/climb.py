"""A training run's curriculum climb, read off its csv log and last checkpoint: the frames and wall
minutes at which each stage began, and what promoted it (recent training success, or the stage's
frame budget). `benchmarks/curriculum.py` prints it for runs; `pursuit-release` writes it beside a
shipped checkpoint (``climb.txt``).

Targets (docs/spec.md §10): every learned run reaches Stage 5 by promotion on success within 60
minutes on one core; moonshot 30 minutes.
"""

from __future__ import annotations

import csv
import re
from pathlib import Path

from omegaconf import OmegaConf

from pursuit.errors import PursuitError
from pursuit.training.checkpoint import CheckpointError, load_checkpoint

TARGET_MIN, MOONSHOT_MIN = 60.0, 30.0


class ClimbError(PursuitError):
    """A run dir whose climb cannot be read."""


def _column(path: Path) -> list[tuple[int, float]]:
    rows = list(csv.reader(path.read_text().splitlines()))
    return [(int(float(r[0])), float(r[1])) for r in rows if len(r) >= 2 and _is_number(r[1])]


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False  # a header line, or an empty value
    return True


def _stage_frames(run: Path) -> int:
    """The run's train.curriculum.stage_frames (0 when its config cannot be read)."""
    try:
        return int(OmegaConf.load(run / ".hydra" / "config.yaml").train.curriculum.stage_frames)
    except Exception:  # noqa: BLE001 - a run dir without Hydra's record: no inference
        return 0


def log_scalars(run: str | Path) -> Path:
    """The folder of a run's csv scalars (``csv/<name>/scalars``), or one line naming the fix."""
    scalars = next(Path(run).glob("csv/*/scalars"), None)
    if scalars is None:
        raise ClimbError(f"{run} holds no csv training log (csv/*/scalars); train it with logger=csv "
                         f"(+experiment=paper_cpu selects it)")
    return scalars


def climb(run: str | Path) -> dict:
    """Stages, frames, minutes and causes of one run's promotions."""
    run = Path(run)
    scalars = log_scalars(run)
    stage_csv = scalars / "curriculum" / "stage.csv"
    if not stage_csv.is_file():
        raise ClimbError(f"{run}'s log has no curriculum/stage series ({stage_csv}); "
                         f"is it a pursuit-train run dir?")
    stage = _column(stage_csv)
    elapsed_csv = scalars / "time" / "elapsed_s.csv"
    elapsed = dict(_column(elapsed_csv)) if elapsed_csv.is_file() else {}
    try:
        state = load_checkpoint(run / "checkpoints" / "last.pt")["curriculum"]
    except (CheckpointError, KeyError):
        state = {}  # no checkpoint yet: the log's stage changes, causes inferred below
    # The checkpoint's promotions are the record (a promotion on the first batch never shows as a
    # change in the logged stage); the log adds those after the last checkpoint of a running run.
    promoted = [(int(f), int(st)) for f, st in state.get("promotions", [])]
    reasons = list(state.get("promotion_reasons", []))
    last = promoted[-1][1] if promoted else (int(stage[0][1]) if stage else None)
    for frames, value in stage:
        if int(value) != last and (not promoted or frames > promoted[-1][0]):
            promoted.append((frames, int(value)))
            last = int(value)
    rows = [{"stage": st, "frames": f, "minutes": elapsed.get(f, float("nan")) / 60} for f, st in promoted]
    budget = _stage_frames(run)
    start = 0
    for i, row in enumerate(rows):
        # A promotion after the last checkpoint is not in its state yet: a stage that used its whole
        # frame budget was left by the budget (the budget is checked after each batch).
        inferred = "frame budget" if budget and row["frames"] - start >= budget else "success"
        row["cause"] = reasons[i] if i < len(reasons) and reasons[i] != "unknown" else inferred
        start = row["frames"]
    frames = stage[-1][0] if stage else 0
    return {"run": run, "promotions": rows, "stage": last, "frames": frames,
            "seconds": elapsed.get(frames, float("nan"))}


def climb_met(c: dict) -> bool:
    """Whether a climb meets the target: Stage 5 by promotion on success at every stage, within
    ``TARGET_MIN`` minutes."""
    at5 = next((p for p in c["promotions"] if p["stage"] == 5), None)
    by_success = at5 is not None and all(p.get("cause") == "success" for p in c["promotions"])
    return by_success and at5["minutes"] <= TARGET_MIN


def format_climb(c: dict, name: str | None = None) -> str:
    """The climb as the lines `benchmarks/curriculum.py` prints (``name`` replaces the run's path)."""
    lines = [f"{name or c['run']}: stage {c['stage']} after {c['frames'] / 1e6:.2f} M frames, "
             f"{c['seconds'] / 60:.1f} min ({c['frames'] / max(c['seconds'], 1e-9):.0f} frames/s)"]
    for p in c["promotions"]:
        lines.append(f"  stage {p['stage']}: {p['frames'] / 1e6:.2f} M frames, {p['minutes']:.1f} min, "
                     f"by {p.get('cause', 'unknown')}")
    at5 = next((p for p in c["promotions"] if p["stage"] == 5), None)
    by_success = at5 is not None and all(p.get("cause") == "success" for p in c["promotions"])
    met = climb_met(c)
    when = "never" if at5 is None else f"at {at5['minutes']:.1f} min"
    lines.append(f"  Stage 5 {when}; by promotion on success at every stage: {by_success}; "
                 f"target <= {TARGET_MIN:.0f} min: {'met' if met else 'NOT met'}"
                 f"{'; moonshot <= 30 min: met' if met and at5['minutes'] <= MOONSHOT_MIN else ''}")
    return "\n".join(lines) + "\n"


_HEAD = re.compile(r"^(?P<name>.+?): stage (?P<stage>\d) after (?P<frames>[\d.]+) M frames, "
                   r"(?P<minutes>[\d.]+|nan) min")
_STAGE = re.compile(r"^  stage (?P<stage>\d): (?P<frames>[\d.]+) M frames, (?P<minutes>[\d.]+|nan) min, "
                    r"by (?P<cause>.+)$")


def read_climb(path: str | Path) -> dict:
    """A ``climb.txt`` (`format_climb`'s lines, as shipped beside a checkpoint) back as `climb`'s
    dict, to the printed precision (frames to 10 k, minutes to 0.1): the shipped folders whose
    training log was not kept hold their climb only there."""
    lines = Path(path).read_text().splitlines()
    head = _HEAD.match(lines[0]) if lines else None
    if head is None:
        raise ClimbError(f"{path} is not a climb (its first line should read 'NAME: stage S after F M "
                         f"frames, M min ...'); write it with pursuit-release or benchmarks/curriculum.py")
    promotions = []
    for line in lines[1:]:
        m = _STAGE.match(line)
        if m:
            promotions.append({"stage": int(m["stage"]), "frames": round(float(m["frames"]) * 1e6),
                               "minutes": float(m["minutes"]), "cause": m["cause"]})
    return {"run": head["name"], "promotions": promotions, "stage": int(head["stage"]),
            "frames": round(float(head["frames"]) * 1e6), "seconds": float(head["minutes"]) * 60}
