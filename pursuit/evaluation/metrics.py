"""Per-episode evaluation tables and their per-setting statistics (SPEC §9).

An episode table is a dict of equal-length numpy columns (`EPISODE_COLUMNS`), one row per episode.
`summarise` turns the rows of one setting into the paper's form: a rate (or mean) per seed, then the
mean and the standard deviation of those per-seed values across seeds, plus a 95 % percentile
bootstrap confidence interval of the same mean-over-seeds statistic.

Project choices (documented in docs/evaluation.md):
- the std over seeds is the population std (`ddof=0`, numpy's default, what `np.std(per_seed)` in a
  paper's script gives); `ddof=1` is one argument away;
- the bootstrap is stratified by seed (rliable's scheme: episodes are resampled within each seed, so
  each replicate keeps every seed's episode count); `ci="hierarchical"` also resamples the seeds,
  which is the honest choice when the seeds are training runs rather than evaluation seeds;
- time to capture is averaged over successful episodes only (NaN for a seed with none).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np

from pursuit.errors import PursuitError

RATE_METRICS = ("success", "clean_success", "collision", "timeout")
MEAN_METRICS = ("steps", "return")
CONDITIONAL_METRICS = ("time_to_capture",)  # averaged over successful episodes only
METRICS = RATE_METRICS + MEAN_METRICS + CONDITIONAL_METRICS

_STR_COLUMNS = ("method", "suite", "setting", "value", "outcome")
_INT_COLUMNS = ("seed", "episode", "steps")
_BOOL_COLUMNS = RATE_METRICS
_FLOAT_COLUMNS = ("return", "time_to_capture")
EPISODE_COLUMNS = (
    "method", "suite", "setting", "value", "seed", "episode", "outcome",
    "success", "clean_success", "collision", "timeout", "steps", "return", "time_to_capture",
)  # fmt: skip

EpisodeTable = dict[str, np.ndarray]


class EpisodeTableError(PursuitError):
    """An episode table is malformed (missing column, ragged lengths, unreadable file)."""


def make_table(columns: Mapping[str, Iterable]) -> EpisodeTable:
    """Validate and type the columns of an episode table; extra columns are kept as given."""
    missing = [c for c in EPISODE_COLUMNS if c not in columns]
    if missing:
        raise EpisodeTableError(f"episode table lacks column(s) {missing}; expected {list(EPISODE_COLUMNS)}")
    table: EpisodeTable = {}
    for name, values in columns.items():
        arr = np.asarray(values)
        if name in _STR_COLUMNS:
            arr = arr.astype(str)
        elif name in _INT_COLUMNS:
            arr = arr.astype(np.int64)
        elif name in _BOOL_COLUMNS:
            arr = arr.astype(bool)
        elif name in _FLOAT_COLUMNS:
            arr = arr.astype(np.float64)
        table[name] = arr.reshape(-1)
    lengths = {len(v) for v in table.values()}
    if len(lengths) > 1:
        raise EpisodeTableError(f"episode table columns have different lengths {sorted(lengths)}")
    return table


def num_rows(table: EpisodeTable) -> int:
    return len(table["seed"])


def concat_tables(tables: Iterable[EpisodeTable]) -> EpisodeTable:
    tables = list(tables)
    if not tables:
        raise EpisodeTableError("no episode tables to concatenate")
    keys = [k for k in tables[0] if all(k in t for t in tables)]
    return make_table({k: np.concatenate([t[k] for t in tables]) for k in keys})


def select(table: EpisodeTable, mask: np.ndarray) -> EpisodeTable:
    return {k: v[mask] for k, v in table.items()}


def write_csv(table: EpisodeTable, path: str | Path) -> None:
    """Write atomically (temp file + rename), so an interrupted run never leaves half a table."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    columns = list(EPISODE_COLUMNS) + [k for k in table if k not in EPISODE_COLUMNS]
    tmp = path.with_suffix(path.suffix + ".tmp")
    with open(tmp, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(columns)
        cells = []
        for c in columns:
            col = table[c]
            if col.dtype == bool:
                cells.append(col.astype(np.int64).tolist())
            elif col.dtype.kind == "f":
                cells.append(["" if math.isnan(x) else repr(float(x)) for x in col.tolist()])
            else:
                cells.append(col.tolist())
        writer.writerows(zip(*cells))
    tmp.replace(path)


def read_csv(path: str | Path) -> EpisodeTable:
    path = Path(path)
    try:
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
    except OSError as err:
        raise EpisodeTableError(f"cannot read episode table {path}: {err.strerror}") from None
    if not rows:
        raise EpisodeTableError(f"episode table {path} is empty (no header)")
    header, body = rows[0], rows[1:]
    columns: dict[str, list] = {h: [r[i] for r in body] for i, h in enumerate(header)}
    for name in _FLOAT_COLUMNS:
        if name in columns:
            columns[name] = [float(x) if x != "" else math.nan for x in columns[name]]
    for name in _INT_COLUMNS + _BOOL_COLUMNS:
        if name in columns:
            columns[name] = [int(x) for x in columns[name]]
    try:
        return make_table(columns)
    except EpisodeTableError as err:
        raise EpisodeTableError(f"{path}: {err}") from None


def _ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / np.maximum(den, 1), np.nan)


def _nanmean(a: np.ndarray, axis: int) -> np.ndarray:
    valid = ~np.isnan(a)
    return _ratio(np.where(valid, a, 0.0).sum(axis=axis), valid.sum(axis=axis))


def _per_unit_stat(metric: str, values: np.ndarray, success: np.ndarray) -> np.ndarray:
    """The metric of one unit over the last axis (episodes); works on [..., n] resamples."""
    if metric in CONDITIONAL_METRICS:
        hit = success & ~np.isnan(values)
        return _ratio(np.where(hit, values, 0.0).sum(axis=-1), hit.sum(axis=-1))
    return values.astype(np.float64).mean(axis=-1)


def _finite_or_none(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def _check_ci(ci: str) -> None:
    if ci not in ("stratified", "hierarchical"):
        raise ValueError(f"ci must be 'stratified' or 'hierarchical', got {ci!r}")


def summarise(
    table: EpisodeTable,
    *,
    unit: str = "seed",
    n_boot: int = 2000,
    confidence: float = 0.95,
    rng_seed: int = 0,
    ddof: int = 0,
    ci: str = "stratified",
) -> dict:
    """Statistics of one setting: per metric, per-unit values, their mean and std, and a bootstrap CI.

    `unit` names the column whose values are the "seeds" of the paper's mean ± std.
    """
    _check_ci(ci)
    if num_rows(table) == 0:
        raise EpisodeTableError("cannot summarise an empty episode table")
    units = np.unique(table[unit])
    rng = np.random.default_rng(rng_seed)
    # One set of episode resamples per unit, shared by all metrics so that the CIs are coherent.
    groups = [np.flatnonzero(table[unit] == u) for u in units]
    resamples = [g[rng.integers(0, len(g), size=(n_boot, len(g)))] for g in groups]
    unit_draws = rng.integers(0, len(units), size=(n_boot, len(units)))
    alpha = (1.0 - confidence) / 2.0
    success = table["success"]
    metrics = {}
    for metric in METRICS:
        values = table[metric]
        per_unit = np.array([_per_unit_stat(metric, values[g], success[g]) for g in groups])
        boot = np.stack([_per_unit_stat(metric, values[r], success[r]) for r in resamples], axis=1)  # [B, U]
        if ci == "hierarchical":
            boot = np.take_along_axis(boot, unit_draws, axis=1)
        replicates = _nanmean(boot, axis=1)
        replicates = replicates[~np.isnan(replicates)]
        finite = per_unit[~np.isnan(per_unit)]
        mean = float(finite.mean()) if finite.size else math.nan
        std = float(finite.std(ddof=ddof)) if finite.size > ddof else math.nan
        low, high = np.quantile(replicates, [alpha, 1.0 - alpha]) if replicates.size else (math.nan,) * 2
        metrics[metric] = {
            "mean": _finite_or_none(mean),
            "std": _finite_or_none(std),
            "ci_low": _finite_or_none(float(low)),
            "ci_high": _finite_or_none(float(high)),
            "per_unit": [_finite_or_none(float(x)) for x in per_unit],
        }
    return {
        "episodes": int(num_rows(table)),
        "unit": unit,
        "units": [u.item() if hasattr(u, "item") else u for u in units],
        "confidence": confidence,
        "ci_method": ci,
        "n_boot": n_boot,
        "std_ddof": ddof,
        "metrics": metrics,
    }


def summarise_by(table: EpisodeTable, key: str = "setting", **kwargs) -> dict[str, dict]:
    """`summarise` for each distinct value of `key`, in first-appearance order."""
    order = list(dict.fromkeys(table[key].tolist()))
    return {k: summarise(select(table, table[key] == k), **kwargs) for k in order}


def _keyed(table: EpisodeTable, metric: str) -> dict:
    """{(setting, seed, episode): metric}: an episode's spawn is named by these three (SPEC §9)."""
    if metric not in RATE_METRICS + MEAN_METRICS:
        raise ValueError(f"metric must be one of {RATE_METRICS + MEAN_METRICS}, got {metric!r}")
    return {(str(s), int(seed), int(ep)): float(v)
            for s, seed, ep, v in zip(table["setting"], table["seed"], table["episode"], table[metric])}


def _matched(table: EpisodeTable, reference: EpisodeTable, metric: str):
    """(keys, a, b): the (setting, seed, episode) both tables hold, and each side's metric by key."""
    a, b = _keyed(table, metric), _keyed(reference, metric)
    keys = sorted(set(a) & set(b))
    if not keys:
        raise EpisodeTableError(
            "the two tables share no (setting, seed, episode); evaluate both on the same seeds"
        )
    return keys, a, b


def _boot_means(diff: np.ndarray, seeds: np.ndarray, rng: np.random.Generator, n_boot: int) -> np.ndarray:
    """[n_boot] bootstrap means of ``diff``, resampling pairs within each evaluation seed. ``diff`` is
    one value per pair, or [n_boot, pairs], one row per replicate (when the replicates also resample
    something else, e.g. the training runs behind each pair's value)."""
    rows = np.broadcast_to(diff, (n_boot, diff.shape[-1]))
    boot = np.zeros(n_boot)
    for s in np.unique(seeds):
        g = np.flatnonzero(seeds == s)
        picks = g[rng.integers(0, len(g), size=(n_boot, len(g)))]
        boot += np.take_along_axis(rows, picks, axis=1).sum(axis=1)
    return boot / diff.shape[-1]


def paired_difference(
    table: EpisodeTable,
    reference: EpisodeTable,
    metric: str = "success",
    *,
    n_boot: int = 2000,
    confidence: float = 0.95,
    rng_seed: int = 0,
) -> dict:
    """``metric`` of ``table`` minus that of ``reference`` on the same spawns (SPEC §9, paired).

    Rows are matched on (setting, seed, episode): the same evaluation seed and episode index start
    from the same spawn whatever the policy. The difference is the mean over the matched episodes of
    the per-episode difference; the CI is a percentile bootstrap over matched pairs, stratified by
    evaluation seed, so both sides of a pair are always drawn together (a paired CI is narrower
    than the difference of two independent CIs whenever the two policies agree on hard spawns).
    Unmatched rows are ignored and counted."""
    keys, a, b = _matched(table, reference, metric)
    diff = np.array([a[k] - b[k] for k in keys])
    seeds = np.array([k[1] for k in keys])
    boot = _boot_means(diff, seeds, np.random.default_rng(rng_seed), n_boot)
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(boot, [alpha, 1.0 - alpha])
    return {
        "metric": metric,
        "mean": float(diff.mean()),
        "ci_low": float(low),
        "ci_high": float(high),
        "pairs": len(keys),
        "unmatched": len(a) + len(b) - 2 * len(keys),
        "table_mean": float(np.mean([a[k] for k in keys])),
        "reference_mean": float(np.mean([b[k] for k in keys])),
    }


def paired_over_runs(
    tables: list[EpisodeTable],
    reference: EpisodeTable,
    metric: str = "success",
    *,
    n_boot: int = 2000,
    confidence: float = 0.95,
    rng_seed: int = 0,
    ci: str = "stratified",
) -> dict:
    """A method's paired difference against ``reference`` (GUIDANCE) over its training runs (SPEC
    §9: the mean over training runs, with its CI): each run in ``tables`` is paired with the
    reference on the spawns both hold (as ``paired_difference``), and the method's difference is the
    mean of the runs' differences. The CI resamples pairs within each run and evaluation seed;
    ``ci="hierarchical"`` also resamples the runs, which carries the spread between training runs
    into the interval (the honest choice once there are several)."""
    _check_ci(ci)
    if not tables:
        raise EpisodeTableError("paired_over_runs needs at least one run's table")
    rng = np.random.default_rng(rng_seed)
    per_run, boots, pairs = [], [], 0
    for table in tables:
        keys, a, b = _matched(table, reference, metric)
        diff = np.array([a[k] - b[k] for k in keys])
        per_run.append(float(diff.mean()))
        boots.append(_boot_means(diff, np.array([k[1] for k in keys]), rng, n_boot))
        pairs += len(keys)
    boot = np.stack(boots, axis=1)  # [n_boot, runs]
    if ci == "hierarchical":
        boot = np.take_along_axis(boot, rng.integers(0, len(tables), size=boot.shape), axis=1)
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(boot.mean(axis=1), [alpha, 1.0 - alpha])
    return {"metric": metric, "mean": float(np.mean(per_run)), "ci_low": float(low),
            "ci_high": float(high), "per_run": per_run, "pairs": pairs, "ci_method": ci}


def paired_between_methods(
    tables_a: list[EpisodeTable],
    tables_b: list[EpisodeTable],
    metric: str = "success",
    *,
    n_boot: int = 2000,
    confidence: float = 0.95,
    rng_seed: int = 0,
    ci: str = "stratified",
) -> dict:
    """Method A minus method B on the spawns every run of both holds (the paper's orderings, read
    on the same spawns): per spawn, the mean over A's training runs minus the mean over B's; the
    difference is the mean over spawns. The CI resamples spawns within each evaluation seed, one draw
    for both methods and all their runs (so the pairing holds across them); ``ci="hierarchical"``
    also resamples each method's runs. ``paired_over_runs`` is the case of B = one reference
    (except that it resamples each run's pairs apart)."""
    _check_ci(ci)
    if not tables_a or not tables_b:
        raise EpisodeTableError("paired_between_methods needs at least one run's table on each side")
    keyed = [_keyed(t, metric) for t in [*tables_a, *tables_b]]
    keys = sorted(set.intersection(*(set(k) for k in keyed)))
    if not keys:
        raise EpisodeTableError(
            "the two methods' runs share no (setting, seed, episode); evaluate them on the same seeds"
        )
    values = np.array([[k[key] for key in keys] for k in keyed])  # [runs_a + runs_b, spawns]
    a, b = values[: len(tables_a)], values[len(tables_a):]
    rng = np.random.default_rng(rng_seed)

    def run_weights(n_runs: int) -> np.ndarray:  # [n_boot, n_runs], each row sums to 1
        if ci == "stratified":
            return np.full((n_boot, n_runs), 1.0 / n_runs)
        picks = rng.integers(0, n_runs, size=(n_boot, n_runs))
        return np.stack([np.bincount(p, minlength=n_runs) for p in picks]) / n_runs

    diff = run_weights(len(a)) @ a - run_weights(len(b)) @ b  # [n_boot, spawns], runs resampled
    boot = _boot_means(diff, np.array([k[1] for k in keys]), rng, n_boot)
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(boot, [alpha, 1.0 - alpha])
    return {"metric": metric, "mean": float(a.mean() - b.mean()), "ci_low": float(low),
            "ci_high": float(high), "a_mean": float(a.mean()), "b_mean": float(b.mean()),
            "pairs": len(keys), "runs": (len(a), len(b)), "ci_method": ci}
