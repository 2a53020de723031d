"""`pursuit-sweep SWEEP_DIR`: a hyper-parameter search's trials as a table and a plot.

    pursuit-sweep sweeps/ppo_stages1_3                 # writes sweeps/ppo_stages1_3/sweep_report/
    pursuit-sweep sweeps/ppo_stages1_3 --out report/sweep

Reads the Optuna study that `hydra/sweeper=pursuit_optuna` keeps in `<sweep dir>/study.db` (the
`sweep` extra) and writes `sweep.md` (every trial: number, state, objective, searched values, best
first) and `sweep.png` (the objective against each searched key, one panel per key). docs/sweeps.md.
"""

from __future__ import annotations

import argparse
import math
import sqlite3
import sys
from contextlib import closing
from pathlib import Path

from omegaconf import OmegaConf

from pursuit.errors import PursuitError
from pursuit.extras import require_extra
from pursuit.front_door import run_command
from pursuit.study_storage import open_storage


class SweepReportError(PursuitError):
    """A folder that holds no readable study; the message names it and the fix."""


def load_trials(sweep_dir: str | Path) -> tuple[str, list[dict]]:
    """(study name, trials as dicts: number, state, value, params) of the study in ``sweep_dir``."""
    optuna = require_extra("optuna", "sweep", "pursuit-sweep")
    db = Path(sweep_dir) / "study.db"
    if not db.is_file():
        raise SweepReportError(f"{sweep_dir} holds no study.db; pass the hydra.sweep.dir of a "
                               f"pursuit_optuna sweep")
    with db.open("rb") as f:  # opening it would write Optuna's tables into any file SQLite can open
        header = f.read(16)
    if header != b"SQLite format 3\x00":
        what = "empty (0 bytes)" if not header else "not an SQLite database"
        raise SweepReportError(f"{db} is {what}, not an Optuna study; pass the hydra.sweep.dir of a "
                               f"pursuit_optuna sweep (the file was left as it is)")
    tables = _tables(db)
    # No tables yet: a sweep starting now is creating them, left to Optuna's retries below.
    if tables and not {"studies", "trials"} <= tables:
        shown = ", ".join(sorted(tables)[:5]) or "none"
        raise SweepReportError(f"{db} is an SQLite database without Optuna's tables (its tables: {shown}), "
                               f"not an Optuna study; pass the hydra.sweep.dir of a pursuit_optuna sweep "
                               f"(the file was left as it is)")
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:  # opened once, with the sweeper's retries: a sweep may be creating the file right now
        storage = open_storage(f"sqlite:///{db.resolve()}")
        names = [s.study_name for s in optuna.study.get_all_study_summaries(storage)]
    except Exception as err:  # noqa: BLE001 - a damaged or foreign database: one line
        raise SweepReportError(f"{db} is not a readable Optuna study ({type(err).__name__})") from None
    if len(names) != 1:
        raise SweepReportError(f"{db} holds {len(names)} studies ({names}); expected one")
    study = optuna.load_study(study_name=names[0], storage=storage)
    trials = [{"number": t.number, "state": t.state.name, "value": t.value, "params": dict(t.params)}
              for t in study.get_trials(deepcopy=False)]
    return names[0], trials


def _tables(db: Path) -> set[str]:
    """The table names of an SQLite file, read-only: Optuna's storage creates its tables in any
    database it opens, so a foreign one is recognised before Optuna sees it."""
    try:
        with closing(sqlite3.connect(f"{db.resolve().as_uri()}?mode=ro", uri=True)) as con:
            return {row[0] for row in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    except sqlite3.Error as err:
        raise SweepReportError(f"{db} is not a readable SQLite database ({err})") from None


def markdown(name: str, trials: list[dict], failed_value: float = -1.0) -> str:
    keys = sorted({k for t in trials for k in t["params"]})
    done = [t for t in trials if t["state"] == "COMPLETE"]
    ranked = sorted(done, key=lambda t: -t["value"]) + [t for t in trials if t["state"] != "COMPLETE"]
    lines = [f"# Sweep `{name}`", "",
             f"{len(done)} completed trials of {len(trials)}; a failed or diverged trial is recorded "
             f"with the sweeper's failed_value ({failed_value:g}). Best first.", "",
             "| trial | state | objective | " + " | ".join(f"`{k}`" for k in keys) + " |",
             "|---" * (3 + len(keys)) + "|"]
    for t in ranked:
        value = "" if t["value"] is None else f"{t['value']:.4f}"
        cells = [_fmt(t["params"].get(k)) for k in keys]
        lines.append(f"| {t['number']} | {t['state'].lower()} | {value} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _fmt(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.3g}"
    return str(value)


def plot(trials: list[dict], path: Path, failed_value: float = -1.0) -> Path:
    import matplotlib  # heavy to import; loaded only when used

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # heavy to import; loaded only when used

    done = [t for t in trials if t["state"] == "COMPLETE" and t["value"] is not None]
    keys = sorted({k for t in done for k in t["params"]}) or ["(none)"]
    fig, axes = plt.subplots(1, len(keys), figsize=(3.2 * len(keys), 3.0), squeeze=False, sharey=True)
    for ax, key in zip(axes[0], keys):
        ok = [t for t in done if key in t["params"] and t["value"] != failed_value]
        bad = [t for t in done if key in t["params"] and t["value"] == failed_value]
        ax.scatter([t["params"][key] for t in ok], [t["value"] for t in ok], s=18, color="tab:blue")
        if bad:
            ax.scatter([t["params"][key] for t in bad], [t["value"] for t in bad], s=18, marker="x",
                       color="tab:red", label="failed")
            ax.legend(fontsize=7)
        values = [t["params"][key] for t in ok + bad]
        if values and all(isinstance(v, float) and v > 0 for v in values) and max(values) / min(values) > 20:
            ax.set_xscale("log")
        ax.set_xlabel(key, fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0][0].set_ylabel("objective")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_sweep_report(sweep_dir: str | Path, out_dir: str | Path | None = None) -> tuple[Path, Path]:
    name, trials = load_trials(sweep_dir)
    out = Path(out_dir) if out_dir else Path(sweep_dir) / "sweep_report"
    out.mkdir(parents=True, exist_ok=True)
    failed = _failed_value(sweep_dir)
    (out / "sweep.md").write_text(markdown(name, trials, failed))
    return out / "sweep.md", plot(trials, out / "sweep.png", failed)


def _failed_value(sweep_dir) -> float:
    """The sweeper's failed_value, from the sweep's own multirun.yaml (default -1)."""
    saved = Path(sweep_dir) / "multirun.yaml"
    if saved.is_file():
        value = OmegaConf.select(OmegaConf.load(saved), "hydra.sweeper.failed_value", default=None)
        if value is not None and math.isfinite(float(value)):
            return float(value)
    return -1.0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="pursuit-sweep", description=__doc__.splitlines()[0])
    parser.add_argument("sweep_dir", help="the hydra.sweep.dir of a hydra/sweeper=pursuit_optuna sweep")
    parser.add_argument("--out", default=None, help="output folder (default: SWEEP_DIR/sweep_report)")
    args = parser.parse_args(argv)

    def body() -> str:
        md, png = write_sweep_report(args.sweep_dir, args.out)
        return f"pursuit-sweep: wrote {md} and {png}"

    return run_command("pursuit-sweep", body)


if __name__ == "__main__":
    sys.exit(main())
