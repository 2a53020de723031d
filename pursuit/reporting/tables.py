"""The report's content from gathered results: the paper's reference numbers, the Markdown tables
(main, sweeps, zero-shot, failure kinds), the sweep plots and the marl-eval export.

Kept apart from `pursuit.reporting.report`, which finds evaluation runs, gathers their episode tables and
writes the report; everything here is a pure function of the gathered ``results``.
"""

from __future__ import annotations

import re

import numpy as np

from pursuit.baselines import registry
from pursuit.evaluation import metrics

# SPEC §9, the paper's Stage-5 table: (mean, std) over 3 seeds x 500 episodes.
PAPER_MAIN = {
    "OURS-LITE": {
        "success": (0.753, 0.091),
        "clean_success": (0.752, 0.091),
        "collision": (0.223, 0.066),
        "steps": (683.6, 269.4),
    },
    "FULL OBS": {
        "success": (0.721, 0.071),
        "clean_success": (0.721, 0.072),
        "collision": (0.253, 0.089),
        "steps": (655.4, 106.7),
    },
    "EUCLIDEAN": {
        "success": (0.586, 0.120),
        "clean_success": (0.583, 0.121),
        "collision": (0.353, 0.092),
        "steps": (887.9, 237.7),
    },
    "LOCAL-NO-GATE": {
        "success": (0.569, 0.090),
        "clean_success": (0.568, 0.089),
        "collision": (0.389, 0.106),
        "steps": (669.1, 223.2),
    },
    "CTDE MAPPO": {
        "success": (0.006, 0.004),
        "clean_success": (0.006, 0.004),
        "collision": (0.159, 0.111),
        "steps": (2806.8, 139.1),
    },
    "APF+PN": {
        "success": (0.125, 0.007),
        "clean_success": (0.125, 0.007),
        "collision": (0.875, 0.007),
        "steps": (124.9, 2.0),
    },
}
PAPER_SPEED_OURS_LITE = {7.0: 0.907, 10.0: 0.790}  # success at the sweep's ends
PAPER_ZEROSHOT_NOTE = (
    "paper, density 0.24, OURS-LITE: about 0.61 success, collision < 0.40, 350-450 avg steps"
)
# Method names of the report that are no baseline of pursuit.baselines.registry (which names those).
EXTRA_METHOD_NAMES = {
    # EUCLIDEAN's prior: GUIDANCE on straight-line guidance, the row EUCLIDEAN is read against
    # (`pursuit-eval baseline=guidance env.guidance=euclidean method=guidance_euclidean`)
    "guidance_euclidean": "GUIDANCE (Euclidean)",
}
MAIN_COLUMNS = (
    ("success", "success"),
    ("clean_success", "clean"),
    ("collision", "collision"),
    ("steps", "avg steps"),
)
SWEEP_LABELS = {
    "speed": "evader speed (m/s)",
    "yaw": "yaw-rate cap (rad/s)",
    "noise": "observation noise sigma",
    "delay": "action delay (steps)",
    "zeroshot": "urban-canyon density",
    "evader": "evader behaviour",
}


def display_name(method: str) -> str:
    return EXTRA_METHOD_NAMES.get(method) or registry.display_name(method)


def method_order(methods) -> list[str]:
    """The paper's rows in its order (pursuit.baselines.registry.paper_rows), then the rest by name."""
    paper = registry.paper_rows()
    return sorted(methods, key=lambda m: (paper.index(m) if m in paper else 99, m))


def sweep_x(value: str) -> float:
    """The plotted abscissa of a setting: its numeric value, or the number in a map name (density)."""
    try:
        return float(value)
    except ValueError:
        found = re.findall(r"[-+]?\d*\.?\d+", value)
        return float(found[-1]) if found else float("nan")


def _fmt(stat: dict | None, digits: int) -> str:
    if stat is None or stat["mean"] is None:
        return "n/a"
    if len(stat.get("per_unit") or ()) == 1 and stat.get("ci_low") is not None:
        # One unit (one run, one evaluation seed) has no spread to show: its bootstrap CI instead.
        return f"{stat['mean']:.{digits}f} {_ci(stat, digits)}"
    std = 0.0 if stat["std"] is None else stat["std"]
    return f"{stat['mean']:.{digits}f} ± {std:.{digits}f}"


def _ci(stat: dict, digits: int) -> str:
    if stat["ci_low"] is None:
        return "n/a"
    return f"[{stat['ci_low']:.{digits}f}, {stat['ci_high']:.{digits}f}]"


def _digits(metric: str) -> int:
    return 1 if metric in ("steps", "return", "time_to_capture") else 3


def main_table(results: dict) -> list[str]:
    by_method = results.get("main", {})
    lines = [
        "| method | source | " + " | ".join(h for _, h in MAIN_COLUMNS) + " | episodes × units |",
        "|---|---|" + "---|" * len(MAIN_COLUMNS) + "---|",
    ]
    # The paper's six rows always appear, in its order, so a method not yet evaluated says so.
    evaluated = {display_name(m): m for m in method_order(by_method)}
    for name in [*PAPER_MAIN, *(n for n in evaluated if n not in PAPER_MAIN)]:
        method = evaluated.get(name)
        if method is None:
            lines.append(f"| {name} | ours | " + " | ".join("not evaluated" for _ in MAIN_COLUMNS) + " | — |")
        else:
            entry = by_method[method]
            s = entry["summaries"][entry["settings"][0]]
            cells = [_fmt(s["metrics"][k], _digits(k)) for k, _ in MAIN_COLUMNS]
            n = f"{s['episodes'] // len(s['units'])} × {len(s['units'])} {entry['unit']}s"
            lines.append(f"| {name} | ours | " + " | ".join(cells) + f" | {n} |")
        paper = PAPER_MAIN.get(name)
        if paper:
            cells = [f"{paper[k][0]:.{_digits(k)}f} ± {paper[k][1]:.{_digits(k)}f}" for k, _ in MAIN_COLUMNS]
            lines.append(f"| {name} | paper | " + " | ".join(cells) + " | 500 × 3 seeds |")
    ci_lines = [
        "",
        "95 % bootstrap confidence intervals of our mean over units:",
        "",
        "| method | " + " | ".join(h for _, h in MAIN_COLUMNS) + " |",
        "|---|" + "---|" * len(MAIN_COLUMNS),
    ]
    for method in method_order(by_method):
        entry = by_method[method]
        s = entry["summaries"][entry["settings"][0]]
        ci_lines.append(
            f"| {display_name(method)} | "
            + " | ".join(_ci(s["metrics"][k], _digits(k)) for k, _ in MAIN_COLUMNS)
            + " |"
        )
    return lines + ci_lines


def sweep_series(by_method: dict) -> dict[str, dict[str, dict[str, list]]]:
    """metric -> method -> {"x", "label", "mean", "ci_low", "ci_high"} in sweep order (the plotted
    data); "label" is the setting's value as written, the abscissa of a sweep by name (no number)."""
    series: dict[str, dict[str, dict[str, list]]] = {"success": {}, "collision": {}}
    for method in method_order(by_method):
        entry = by_method[method]
        for metric in series:
            stats = [entry["summaries"][s]["metrics"][metric] for s in entry["settings"]]
            series[metric][display_name(method)] = {
                "x": [sweep_x(entry["values"][s]) for s in entry["settings"]],
                "label": [str(entry["values"][s]) for s in entry["settings"]],
                "mean": [st["mean"] for st in stats],
                "ci_low": [st["ci_low"] for st in stats],
                "ci_high": [st["ci_high"] for st in stats],
            }
    return series


def plot_sweep(suite: str, series: dict, label: str):
    """Success and collision against the perturbation; a line per method with its CI band."""
    import matplotlib  # heavy to import; loaded only when used

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # heavy to import; loaded only when used

    # A sweep by name (the evader's behaviour) has no number to plot against: its settings sit at
    # evenly spaced ticks named by their values, in sweep order, each method a point with its CI
    # as an error bar, side by side (no line: nothing lies between two behaviours).
    by_name = any(np.isnan(x) for s in series["success"].values() for x in s["x"])
    names = list(dict.fromkeys(n for s in series["success"].values() for n in s.get("label", [])))
    fig, axes = plt.subplots(1, 2, figsize=(11.5, 3.8), sharex=True)
    nan = lambda v: np.array([np.nan if x is None else x for x in v], float)  # noqa: E731
    for ax, metric in zip(axes, ("success", "collision")):
        n_methods = len(series[metric])
        for k, (method, s) in enumerate(series[metric].items()):
            mean, low, high = nan(s["mean"]), nan(s["ci_low"]), nan(s["ci_high"])
            if by_name:
                x = np.array([names.index(n) for n in s["label"]]) + 0.6 * ((k + 0.5) / n_methods - 0.5)
                ax.errorbar(x, mean, yerr=[mean - low, high - mean], fmt="o", capsize=3, label=method)
                continue
            (line,) = ax.plot(s["x"], mean, marker="o", label=method)
            ax.fill_between(s["x"], low, high, color=line.get_color(), alpha=0.2)
        if suite == "speed" and metric == "success" and "OURS-LITE" in series[metric]:
            ax.plot(
                list(PAPER_SPEED_OURS_LITE),
                list(PAPER_SPEED_OURS_LITE.values()),
                "kx",
                markersize=9,
                label="OURS-LITE (paper)",
            )
        if by_name:
            ax.set_xticks(range(len(names)), names)
            ax.set_xlim(-0.5, len(names) - 0.5)
        ax.set_xlabel(label)
        ax.set_ylabel(f"{metric} rate")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.set_title(f"{suite}: {metric}")
    # One legend beside both panels: inside a panel, eight methods' legend hides their lines.
    fig.legend(*axes[0].get_legend_handles_labels(), loc="center right", fontsize=8)
    fig.tight_layout(rect=(0, 0, 0.86, 1))
    return fig


def sweep_table(by_method: dict) -> list[str]:
    methods = method_order(by_method)
    settings = list(dict.fromkeys(s for m in methods for s in by_method[m]["settings"]))
    head = "| setting | " + " | ".join(
        f"{display_name(m)} success | {display_name(m)} collision" for m in methods
    )
    lines = [head + " |", "|---|" + "---|---|" * len(methods)]
    for s in settings:
        cells = []
        for m in methods:
            summ = by_method[m]["summaries"].get(s)
            cells += (
                [_fmt(summ["metrics"]["success"], 3), _fmt(summ["metrics"]["collision"], 3)]
                if summ
                else ["n/a", "n/a"]
            )
        lines.append(f"| {s} | " + " | ".join(cells) + " |")
    return lines


def zeroshot_table(by_method: dict) -> list[str]:
    lines = ["| density | method | success | collision | avg steps | return |", "|---|---|---|---|---|---|"]
    rows = []
    for m in method_order(by_method):
        entry = by_method[m]
        for s in entry["settings"]:
            rows.append((sweep_x(entry["values"][s]), display_name(m), entry["summaries"][s]["metrics"]))
    for density, name, mt in sorted(rows, key=lambda r: r[0]):
        lines.append(
            f"| {density:.2f} | {name} | {_fmt(mt['success'], 3)} | {_fmt(mt['collision'], 3)} | "
            f"{_fmt(mt['steps'], 1)} | {_fmt(mt['return'], 2)} |"
        )
    return lines + ["", f"For comparison, {PAPER_ZEROSHOT_NOTE}."]


FAILURE_KINDS = ("obstacle", "team", "shield")  # the episode table's collision_kind values


def failure_table(results: dict, suite: str = "main") -> list[str]:
    """How each method's episodes of ``suite`` ended, as fractions of all its episodes (pooled over
    runs and evaluation seeds): success, a collision by kind (an occupied voxel, a teammate, the
    shield's clearance: SPEC §2), and timeout. Empty where the tables carry no collision kind."""
    by_method = results.get(suite, {})
    lines = [f"| method | episodes | success | {' | '.join(FAILURE_KINDS)} | timeout |",
             "|---|---|---|" + "---|" * (len(FAILURE_KINDS) + 1)]
    for method in method_order(by_method):
        table = by_method[method]["table"]
        if "collision_kind" not in table:
            continue
        n = metrics.num_rows(table)
        kinds = table["collision_kind"][table["collision"]]
        cells = [f"{table['success'].mean():.3f}",
                 *(f"{(kinds == k).sum() / n:.3f}" for k in FAILURE_KINDS), f"{table['timeout'].mean():.3f}"]
        lines.append(f"| {display_name(method)} | {n} | " + " | ".join(cells) + " |")
    return lines if len(lines) > 2 else []


def marl_eval_json(results: dict) -> dict:
    """{"pursuit": {task: {algorithm: {run: {"step_0": {...}, "absolute_metrics": {...}}}}}}, one task per
    (suite, setting), one run per unit; metric lists hold one value per episode."""
    names = ("success", "clean_success", "collision", "steps", "return")
    out: dict = {"pursuit": {}}
    for suite, by_method in results.items():
        for method, entry in by_method.items():
            table = entry["table"]
            frames = next((f for f in entry["frames"] if f is not None), 0)
            for setting in entry["settings"]:
                task = out["pursuit"].setdefault(f"{suite}-{setting}", {})
                algo = task.setdefault(display_name(method), {})
                rows = table["setting"] == setting
                for unit in dict.fromkeys(table["unit"][rows].tolist()):
                    sel = rows & (table["unit"] == unit)
                    episode_metrics = {k: table[k][sel].astype(float).tolist() for k in names}
                    algo[f"seed_{unit}"] = {
                        "step_0": {"step_count": int(frames), **episode_metrics},
                        "absolute_metrics": episode_metrics,
                    }
    return out
