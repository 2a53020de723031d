"""The report's paired readings (SPEC §9): every method against GUIDANCE on the same spawns, and the
paper's orderings of the learned methods, each a difference on the same spawns with its CI.

A pure function of the gathered ``results``, like `pursuit.reporting.tables`.
"""

from __future__ import annotations

from pursuit.baselines.registry import PAPER_ORDERINGS  # the paper's (higher, lower) pairs
from pursuit.evaluation import metrics
from pursuit.reporting.tables import PAPER_MAIN, display_name, method_order

PAIRED_REFERENCE = "guidance"  # SPEC §9: every row is read against GUIDANCE on the same spawns


def _runs_of(entry: dict) -> list:
    """A gathered method's episode table, one table per training run (a single run: one table)."""
    table = entry["table"]
    if entry["unit"] != "run":
        return [table]
    return [metrics.select(table, table["unit"] == u) for u in dict.fromkeys(table["unit"].tolist())]


def _signed(d: dict) -> str:
    return f"{d['mean']:+.3f} [{d['ci_low']:+.3f}, {d['ci_high']:+.3f}]"


def _per_setting(settings, groups, compare):
    """(setting, {"success": ..., "collision": ...}) for each of ``settings`` that every table of
    ``groups`` (lists of episode tables) holds, each metric as ``compare(*groups_at_setting, metric)``
    gives it; a setting the tables cannot be paired on (other evaluation seeds) is left out."""
    for setting in settings:
        picked = [[metrics.select(t, t["setting"] == setting) for t in group] for group in groups]
        if not all(metrics.num_rows(t) for group in picked for t in group):
            continue
        try:
            yield setting, {m: compare(*picked, m) for m in ("success", "collision")}
        except metrics.EpisodeTableError:  # evaluated on other seeds: nothing to pair
            continue


def paired_rows(results: dict, *, n_boot: int = 2000, ci: str = "stratified") -> list[dict]:
    """Each method minus GUIDANCE on the same spawns, per suite and setting (SPEC §9): success and
    collision as ``metrics.paired_over_runs`` gives them (the mean over the method's training runs,
    its CI, each run's own). Empty without GUIDANCE; a setting GUIDANCE lacks is left out."""

    def against_reference(tables, reference, metric):
        return metrics.paired_over_runs(tables, reference[0], metric, n_boot=n_boot, ci=ci)

    rows = []
    for suite, by_method in results.items():
        if PAIRED_REFERENCE not in by_method:
            continue
        reference = by_method[PAIRED_REFERENCE]["table"]
        for method in method_order(m for m in by_method if m != PAIRED_REFERENCE):
            entry = by_method[method]
            runs = _runs_of(entry)
            for setting, d in _per_setting(entry["settings"], (runs, [reference]), against_reference):
                rows.append({"suite": suite, "setting": setting, "method": display_name(method),
                             "runs": len(runs), **d})
    return rows


def _markdown(header: list[str], rows: list[list[str]]) -> list[str]:
    """A Markdown table (empty when there are no rows)."""
    if not rows:
        return []
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header),
            *("| " + " | ".join(cells) + " |" for cells in rows)]


def paired_table(rows: list[dict]) -> list[str]:
    """``paired_rows`` as a Markdown table (empty when there is nothing to pair)."""
    header = ["suite", "setting", "method", "success − GUIDANCE", "collision − GUIDANCE",
              "per run (success)", "runs", "pairs"]
    cells = [[r["suite"], r["setting"], r["method"], _signed(r["success"]), _signed(r["collision"]),
              " / ".join(f"{x:+.3f}" for x in r["success"]["per_run"]), str(r["runs"]),
              str(r["success"]["pairs"])] for r in rows]
    return _markdown(header, cells)


def paired_verdicts(rows: list[dict], suite: str = "main") -> list[str]:
    """One sentence per method of ``suite``: whether it beat GUIDANCE on the same spawns (the
    success CI above zero), lost to it (below), or could not be told apart."""
    out = []
    for r in (r for r in rows if r["suite"] == suite):
        d = r["success"]
        word = {"holds": f"{r['method']} beat GUIDANCE", "reversed": f"GUIDANCE beat {r['method']}",
                "not told apart": f"{r['method']} and GUIDANCE could not be told apart"}[ordering_verdict(d)]
        out.append(f"{suite}/{r['setting']}: {word} on the same {d['pairs']} spawns (success "
                   f"{_signed(d)}, collision {_signed(r['collision'])}; {r['runs']} run(s))")
    return out


def ordering_rows(results: dict, suite: str = "main", *, n_boot: int = 2000,
                  ci: str = "stratified") -> list[dict]:
    """Each of the paper's orderings present in ``suite``: the higher method's success (and collision)
    minus the lower's on the same spawns, over both methods' training runs
    (``metrics.paired_between_methods``); the paper's own difference beside it."""

    def between(tables_high, tables_low, metric):
        return metrics.paired_between_methods(tables_high, tables_low, metric, n_boot=n_boot, ci=ci)

    by_method = results.get(suite, {})
    rows = []
    for high, low in PAPER_ORDERINGS:
        if high not in by_method or low not in by_method:
            continue
        groups = (_runs_of(by_method[high]), _runs_of(by_method[low]))
        for setting, d in _per_setting(by_method[high]["settings"], groups, between):
            paper = PAPER_MAIN[display_name(high)]["success"][0] - PAPER_MAIN[display_name(low)]["success"][0]
            rows.append({"suite": suite, "setting": setting, "high": display_name(high),
                         "low": display_name(low), "paper": paper, **d})
    return rows


def ordering_verdict(d: dict) -> str:
    """'holds' (the CI above zero), 'reversed' (below) or 'not told apart' (it spans zero)."""
    return "holds" if d["ci_low"] > 0 else "reversed" if d["ci_high"] < 0 else "not told apart"


def ordering_table(rows: list[dict]) -> list[str]:
    """``ordering_rows`` as a Markdown table (empty when no ordering has both methods)."""
    header = ["the paper's ordering", "setting", "success difference, ours", "the paper's", "verdict",
              "collision difference, ours", "runs", "spawns"]
    cells = [[f"{r['high']} > {r['low']}", r["setting"], _signed(r["success"]), f"{r['paper']:+.3f}",
              ordering_verdict(r["success"]), _signed(r["collision"]),
              "{} vs {}".format(*r["success"]["runs"]), str(r["success"]["pairs"])] for r in rows]
    return _markdown(header, cells)
