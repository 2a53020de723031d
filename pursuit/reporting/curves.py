"""Training curves from `pursuit-train` run logs: success, collision and return against frames.

    plot_training_curves("outputs/train/ours_lite_s0/2026-01-01_12-00-00", "curves.png")
    plot_training_curves([run_a, run_b], "curves.png", labels=["OURS-LITE s0", "FULL OBS s0"])

`pursuit-train` logs one row per iteration at step = frames (pursuit/training/train.py), through a torchrl
logger chosen by `logger=`:

- `logger=csv`: `<run dir>/csv/<run name>/scalars/<metric>.csv`, rows `frames,value`;
- `logger=wandb` (the default, offline): `<run dir>/wandb/offline-run-*/run-*.wandb`, a W&B
  transaction log; its history records are read here with wandb's own protobuf schema.

TensorBoard event files are not read. Curriculum stage changes (`curriculum/stage`) are drawn as
vertical lines. Raw per-iteration values are drawn thin, a moving average over them thick.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.figure import Figure

from pursuit.errors import PursuitError

PANELS = (("episode/success", "success rate"), ("episode/collision", "collision rate"),
          ("episode/return", "team episode return"))
STAGE = "curriculum/stage"
_WANDB_BLOCK = 32768  # the transaction log is LevelDB's log format: 32 KiB blocks, 7-byte record headers
_WANDB_HEADER = 7  # b":W&B" + magic (2 bytes) + version (1 byte)

Series = dict[str, tuple[np.ndarray, np.ndarray]]  # metric -> (frames, values)


class CurvesError(PursuitError):
    """No training log to plot; the message names the folder and how to get logs."""


def read_csv_scalars(scalars_dir: Path) -> Series:
    series = {}
    for file in sorted(scalars_dir.rglob("*.csv")):
        metric = file.relative_to(scalars_dir).with_suffix("").as_posix()
        rows = [line.split(",") for line in file.read_text().splitlines() if line.strip()]
        if rows:
            steps, values = zip(*((float(r[0]), float(r[1])) for r in rows))
            series[metric] = (np.asarray(steps), np.asarray(values))
    return series


def _wandb_payloads(data: bytes):
    """The records of a W&B transaction log (a LevelDB-format log after a 7-byte file header)."""
    pos, pending = _WANDB_HEADER, b""
    while pos + 7 <= len(data):
        if _WANDB_BLOCK - pos % _WANDB_BLOCK < 7:  # a block's tail too short for a header is padding
            pos += _WANDB_BLOCK - pos % _WANDB_BLOCK
            continue
        length = int.from_bytes(data[pos + 4:pos + 6], "little")
        kind = data[pos + 6]
        chunk = data[pos + 7:pos + 7 + length]
        pos += 7 + length
        if kind == 1:  # full
            yield chunk
        elif kind == 2:  # first
            pending = chunk
        elif kind == 3:  # middle
            pending += chunk
        elif kind == 4:  # last
            yield pending + chunk


def read_wandb_scalars(run_file: Path) -> Series:
    """History rows of an offline W&B run file, indexed by their `frames` value (else wandb's step)."""
    from wandb.proto import wandb_internal_pb2  # heavy to import; loaded only when used

    data = run_file.read_bytes()
    if not data.startswith(b":W&B"):
        raise CurvesError(f"{run_file} is not a W&B run file")
    rows: dict[str, list[tuple[float, float]]] = {}
    for payload in _wandb_payloads(data):
        record = wandb_internal_pb2.Record()
        try:
            record.ParseFromString(payload)
        except Exception:  # noqa: BLE001 - a torn last record of a crashed run is skipped
            continue
        if record.WhichOneof("record_type") != "history":
            continue
        values = {}
        for item in record.history.item:
            key = item.key or "/".join(item.nested_key)
            try:
                values[key] = json.loads(item.value_json)
            except ValueError:
                continue
        step = values.get("frames", record.history.step.num)
        for key, value in values.items():
            if isinstance(value, int | float) and not isinstance(value, bool) and not key.startswith("_"):
                rows.setdefault(key, []).append((float(step), float(value)))
    return {k: (np.asarray([s for s, _ in v]), np.asarray([x for _, x in v])) for k, v in rows.items()}


def read_run(run_dir: str | Path) -> dict[str, Series]:
    """{run name: series} of every csv or offline-wandb training log under `run_dir`."""
    root = Path(run_dir)
    if not root.exists():
        raise CurvesError(f"{root} does not exist; pass a pursuit-train run dir (outputs/train/...)")
    runs = {}
    for scalars in sorted(root.rglob("scalars")):
        if scalars.is_dir() and scalars.parent.parent.name == "csv":
            runs[scalars.parent.name] = read_csv_scalars(scalars)
    if not runs:
        for file in sorted(root.rglob("run-*.wandb")):
            runs[file.parent.name] = read_wandb_scalars(file)
    runs = {name: s for name, s in runs.items() if any(m in s for m, _ in PANELS)}
    if not runs:
        raise CurvesError(
            f"no training log with episode metrics under {root}; train with logger=csv or logger=wandb "
            "(offline, the default) and let at least one iteration finish"
        )
    return runs


def moving_average(values: np.ndarray, window: int) -> np.ndarray:
    """Mean of the last `window` finite values at each point (NaN where none is finite yet)."""
    finite = np.isfinite(values)
    csum = np.concatenate([[0.0], np.cumsum(np.where(finite, values, 0.0))])
    count = np.concatenate([[0], np.cumsum(finite)])
    lo = np.maximum(np.arange(len(values)) + 1 - window, 0)
    n = count[1:] - count[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, (csum[1:] - csum[lo]) / n, np.nan)


def stage_changes(series: Series) -> list[tuple[float, int]]:
    """(frames, new stage) wherever `curriculum/stage` changes between logged rows."""
    if STAGE not in series:
        return []
    frames, stage = series[STAGE]
    return [(float(frames[i]), int(stage[i])) for i in range(1, len(stage)) if stage[i] != stage[i - 1]]


def plot_training_curves(run_dirs, out_png: str | Path, *, labels=None, window: int | None = None) -> Path:
    """Success, collision and return against frames for one or several training runs; stage
    changes marked. `window` (rows) of the moving average defaults to ~5 % of the longest run."""
    dirs = [run_dirs] if isinstance(run_dirs, str | Path) else list(run_dirs)
    runs = []
    if labels is not None and len(labels) != len(dirs):
        raise CurvesError(f"{len(labels)} labels for {len(dirs)} run dirs; give one label per run dir")
    for k, d in enumerate(dirs):
        found = read_run(d)
        for name, series in found.items():
            label = name if labels is None else labels[k] if len(found) == 1 else f"{labels[k]} {name}"
            runs.append((label, series))
    longest = max(len(s[m][0]) for _, s in runs for m, _ in PANELS if m in s)
    window = window or max(1, math.ceil(0.05 * longest))
    fig = Figure(figsize=(8.0, 7.5))
    axes = fig.subplots(len(PANELS), 1, sharex=True)
    colours = matplotlib.rcParams["axes.prop_cycle"].by_key()["color"]
    for r, (label, series) in enumerate(runs):
        colour = colours[r % len(colours)]
        for ax, (metric, _) in zip(axes, PANELS):
            if metric not in series:
                continue
            frames, values = series[metric]
            ax.plot(frames, values, color=colour, lw=0.6, alpha=0.35)
            ax.plot(frames, moving_average(values, window), color=colour, lw=1.8,
                    label=label if metric == PANELS[0][0] else None)
        for frames, stage in stage_changes(series):
            for ax in axes:
                ax.axvline(frames, color=colour, ls="--", lw=0.9, alpha=0.7)
            axes[0].annotate(f"stage {stage}", (frames, 1.0), xycoords=("data", "axes fraction"),
                             xytext=(2, -2), textcoords="offset points", fontsize=8, color=colour,
                             va="top", rotation=90)
    for ax, (_, ylabel) in zip(axes, PANELS):
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    for ax in axes[:2]:
        ax.set_ylim(-0.03, 1.03)
    axes[-1].set_xlabel("environment frames")
    axes[0].legend(loc="upper left", fontsize=8)
    axes[0].set_title(f"Training curves (thin: per iteration; thick: moving average of {window} iterations;"
                      " dashed: curriculum stage change)", fontsize=9)
    fig.tight_layout()
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    return out


def main(argv: list[str] | None = None) -> int:
    """`python -m pursuit.reporting.curves RUN_DIR... OUT.png`."""
    args = sys.argv[1:] if argv is None else list(argv)
    if len(args) < 2:
        print("usage: python -m pursuit.reporting.curves RUN_DIR [RUN_DIR...] OUT.png", file=sys.stderr)
        return 2
    try:
        print(plot_training_curves(args[:-1], args[-1]))
    except CurvesError as err:
        print(f"pursuit-curves: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
