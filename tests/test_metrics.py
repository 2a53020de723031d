"""Episode tables -> per-setting summaries, checked against hand-computed values and scipy."""

import json
import math

import numpy as np
import pytest
from scipy import stats

from pursuit.evaluation.metrics import (
    EPISODE_COLUMNS,
    EpisodeTableError,
    concat_tables,
    make_table,
    paired_between_methods,
    paired_difference,
    paired_over_runs,
    read_csv,
    select,
    summarise,
    summarise_by,
    write_csv,
)


def table_from(seeds, success, collision=None, steps=None, ret=None, ttc=None, setting="nominal"):
    n = len(seeds)
    success = np.asarray(success, bool)
    collision = np.zeros(n, bool) if collision is None else np.asarray(collision, bool)
    timeout = ~success & ~collision
    return make_table(
        {
            "method": ["m"] * n,
            "suite": ["main"] * n,
            "setting": [setting] * n,
            "value": [""] * n,
            "seed": seeds,
            "episode": list(range(n)),
            "outcome": np.where(success, "success", np.where(collision, "collision", "timeout")),
            "success": success,
            "clean_success": success,
            "collision": collision,
            "timeout": timeout,
            "steps": np.full(n, 10) if steps is None else steps,
            "return": np.zeros(n) if ret is None else ret,
            "time_to_capture": np.where(success, 1.0, np.nan) if ttc is None else ttc,
        }
    )


def test_mean_and_std_are_over_per_seed_rates():
    # seed 0: 2/4 successes, seed 1: 3/4 -> per-seed 0.5, 0.75; mean 0.625; population std 0.125.
    t = table_from([0] * 4 + [1] * 4, [1, 1, 0, 0, 1, 1, 1, 0], collision=[0, 0, 1, 1, 0, 0, 0, 1])
    s = summarise(t, n_boot=200)
    m = s["metrics"]
    assert m["success"]["per_unit"] == [0.5, 0.75]
    assert m["success"]["mean"] == pytest.approx(0.625)
    assert m["success"]["std"] == pytest.approx(0.125)
    assert summarise(t, n_boot=50, ddof=1)["metrics"]["success"]["std"] == pytest.approx(0.125 * math.sqrt(2))
    assert m["collision"]["mean"] == pytest.approx(0.375)
    assert m["timeout"]["mean"] == 0.0
    assert s["episodes"] == 8 and s["units"] == [0, 1]


def test_pooled_mean_differs_from_mean_over_seeds_when_seed_sizes_differ():
    # 1/1 and 0/3: mean over seeds is 0.5, the pooled rate would be 0.25.
    t = table_from([0, 1, 1, 1], [1, 0, 0, 0])
    assert summarise(t, n_boot=50)["metrics"]["success"]["mean"] == pytest.approx(0.5)


def test_stratified_ci_is_degenerate_when_each_seed_is_constant_and_hierarchical_is_not():
    t = table_from([0] * 5 + [1] * 5, [1] * 5 + [0] * 5)
    strat = summarise(t, n_boot=500)["metrics"]["success"]
    assert (strat["ci_low"], strat["ci_high"]) == (0.5, 0.5)
    hier = summarise(t, n_boot=500, ci="hierarchical")["metrics"]["success"]
    assert hier["ci_low"] == 0.0 and hier["ci_high"] == 1.0


def test_single_seed_ci_matches_scipy_percentile_bootstrap():
    rng = np.random.default_rng(3)
    steps = rng.integers(50, 3000, size=300)
    t = table_from([0] * 300, np.ones(300), steps=steps)
    ours = summarise(t, n_boot=4000)["metrics"]["steps"]
    ref = stats.bootstrap((steps.astype(float),), np.mean, n_resamples=4000, method="percentile", rng=1)
    width = ref.confidence_interval.high - ref.confidence_interval.low
    assert ours["ci_low"] == pytest.approx(ref.confidence_interval.low, abs=0.1 * width)
    assert ours["ci_high"] == pytest.approx(ref.confidence_interval.high, abs=0.1 * width)
    assert ours["ci_low"] < ours["mean"] < ours["ci_high"]


def test_time_to_capture_averages_successes_only_and_skips_seeds_without_any():
    t = table_from([0, 0, 0, 1, 1], [1, 1, 0, 0, 0], ttc=[10.0, 20.0, np.nan, np.nan, np.nan])
    m = summarise(t, n_boot=100)["metrics"]["time_to_capture"]
    assert m["per_unit"] == [15.0, None]
    assert m["mean"] == 15.0 and m["std"] == 0.0


def test_bootstrap_is_seeded():
    t = table_from([0] * 20 + [1] * 20, np.arange(40) % 3 == 0)
    assert summarise(t, rng_seed=7) == summarise(t, rng_seed=7)


def test_summarise_by_setting_keeps_order_and_separates_rows():
    a = table_from([0, 0], [1, 1], setting="speed=7.0")
    b = table_from([0, 0], [0, 0], setting="speed=7.5")
    out = summarise_by(concat_tables([a, b]), n_boot=20)
    assert list(out) == ["speed=7.0", "speed=7.5"]
    assert out["speed=7.0"]["metrics"]["success"]["mean"] == 1.0
    assert out["speed=7.5"]["metrics"]["success"]["mean"] == 0.0


def test_summary_is_strict_json(tmp_path):
    t = table_from([0, 1], [0, 0], ttc=[np.nan, np.nan])
    text = json.dumps(summarise(t, n_boot=10), allow_nan=False)
    assert json.loads(text)["metrics"]["time_to_capture"]["mean"] is None


def test_csv_round_trip_keeps_types_and_nan(tmp_path):
    t = table_from([0, 0, 2], [1, 0, 1], ret=[1.5, -2.25, 0.0], ttc=[3.0, np.nan, 7.5])
    write_csv(t, tmp_path / "episodes.csv")
    back = read_csv(tmp_path / "episodes.csv")
    for c in EPISODE_COLUMNS:
        if back[c].dtype.kind == "f":
            np.testing.assert_array_equal(np.isnan(back[c]), np.isnan(t[c]))
            np.testing.assert_allclose(np.nan_to_num(back[c]), np.nan_to_num(t[c]))
        else:
            assert back[c].tolist() == t[c].tolist(), c
    assert back["success"].dtype == bool and back["seed"].dtype == np.int64


def test_bad_tables_fail_with_one_clear_error(tmp_path):
    with pytest.raises(EpisodeTableError, match="lacks column"):
        make_table({"seed": [0]})
    with pytest.raises(EpisodeTableError, match="cannot read"):
        read_csv(tmp_path / "missing.csv")


def test_paired_difference_matches_spawns_and_its_ci_is_the_paired_bootstrap():
    """Two policies on 400 spawns that fail on the same hard spawns: the paired difference is the
    mean of per-spawn differences, its CI matches scipy's percentile bootstrap of those differences
    (one seed), and it is much narrower than the two independent CIs' span."""
    rng = np.random.default_rng(0)
    hard = rng.random(400) < 0.4
    ref = ~hard
    better = ref.copy()
    better[np.flatnonzero(hard)[:24]] = True  # wins 24 of the hard spawns, loses none
    a, b = table_from([7] * 400, better), table_from([7] * 400, ref)
    # Shuffle the reference's rows: matching is by (setting, seed, episode), not by row order.
    order = rng.permutation(400)
    b = {k: v[order] for k, v in b.items()}
    d = paired_difference(a, b, "success", n_boot=4000)
    assert d["mean"] == pytest.approx(24 / 400) and d["pairs"] == 400 and d["unmatched"] == 0
    want = stats.bootstrap((better.astype(float) - ref.astype(float),), np.mean, n_resamples=4000,
                           method="percentile", random_state=0).confidence_interval
    assert d["ci_low"] == pytest.approx(want.low, abs=0.006)
    assert d["ci_high"] == pytest.approx(want.high, abs=0.006)
    assert d["ci_low"] > 0  # a paired test sees the 6-point gain; independent CIs overlap
    lone = summarise(a, n_boot=4000)["metrics"]["success"]
    assert lone["ci_high"] - lone["ci_low"] > 1.5 * (d["ci_high"] - d["ci_low"])


def test_paired_over_runs_averages_the_runs_and_the_hierarchical_ci_carries_their_spread():
    """Two training runs against one reference on the same 200 spawns, where the reference always
    fails: one run always captures (+1), the other always fails as well (0). The method's difference
    is the mean of the runs' (+0.5). Within a run every pair is the same, so the stratified CI
    (runs fixed) is the point itself; resampling the runs (hierarchical) draws each run alone in a
    quarter of the replicates, so its 95 % CI spans the two runs, [0, 1]."""
    seeds = [0] * 100 + [1] * 100
    ref = table_from(seeds, np.zeros(200, bool))
    runs = [table_from(seeds, np.ones(200, bool)), table_from(seeds, np.zeros(200, bool))]
    one = paired_over_runs(runs[:1], ref, "success", n_boot=500)
    assert one["mean"] == pytest.approx(paired_difference(runs[0], ref)["mean"]) == pytest.approx(1.0)
    d = paired_over_runs(runs, ref, "success", n_boot=2000)
    assert d["per_run"] == [pytest.approx(1.0), pytest.approx(0.0)] and d["pairs"] == 400
    assert d["mean"] == pytest.approx(0.5) == d["ci_low"] == d["ci_high"]
    h = paired_over_runs(runs, ref, "success", n_boot=2000, ci="hierarchical")
    assert h["mean"] == pytest.approx(0.5)
    assert h["ci_low"] == pytest.approx(0.0) and h["ci_high"] == pytest.approx(1.0)
    # A noisy run: the stratified CI is the paired bootstrap of that run (paired_difference's).
    rng = np.random.default_rng(1)
    noisy = table_from(seeds, rng.random(200) < 0.3)
    lone, pooled = paired_difference(noisy, ref, n_boot=1000), paired_over_runs([noisy], ref, n_boot=1000)
    assert (pooled["ci_low"], pooled["ci_high"]) == pytest.approx((lone["ci_low"], lone["ci_high"]))
    with pytest.raises(ValueError, match="ci must be"):
        paired_over_runs(runs, ref, ci="bogus")


def test_between_two_single_runs_is_the_paired_difference_and_between_methods_averages_their_runs():
    """One run against one run: the same pairs, the same seeded bootstrap, so the same point and CI
    as ``paired_difference`` (computed apart). Two runs (always 1, always 0) against a run that
    always fails: per spawn 0.5; the stratified CI is the point, the hierarchical one spans the runs."""
    rng = np.random.default_rng(3)
    seeds = [0] * 80 + [1] * 120
    a, b = table_from(seeds, rng.random(200) < 0.6), table_from(seeds, rng.random(200) < 0.4)
    one, ref = paired_between_methods([a], [b], n_boot=1000), paired_difference(a, b, n_boot=1000)
    assert one["mean"] == pytest.approx(ref["mean"]) and one["pairs"] == 200
    assert (one["ci_low"], one["ci_high"]) == pytest.approx((ref["ci_low"], ref["ci_high"]))
    assert one["a_mean"] == pytest.approx(ref["table_mean"]) and one["runs"] == (1, 1)
    never = table_from(seeds, np.zeros(200, bool))
    runs = [table_from(seeds, np.ones(200, bool)), never]
    d = paired_between_methods(runs, [never], n_boot=2000)
    assert d["mean"] == pytest.approx(0.5) == d["ci_low"] == d["ci_high"]
    h = paired_between_methods(runs, [never], n_boot=2000, ci="hierarchical")
    assert h["ci_low"] == pytest.approx(0.0) and h["ci_high"] == pytest.approx(1.0)
    # Swapping the sides negates the difference; collision is read the same way.
    assert paired_between_methods([never], runs)["mean"] == pytest.approx(-0.5)
    # Only the spawns every run holds are pairs: a run of half the episodes halves them.
    half = select(a, np.arange(200) < 100)
    assert paired_between_methods([a, half], [b])["pairs"] == 100
    with pytest.raises(EpisodeTableError, match="share no"):
        paired_between_methods([table_from([0, 0], [1, 0])], [table_from([1, 1], [1, 0])])
    with pytest.raises(ValueError, match="ci must be"):
        paired_between_methods([a], [b], ci="bogus")


def test_paired_difference_refuses_tables_without_shared_spawns():
    with pytest.raises(EpisodeTableError, match="share no"):
        paired_difference(table_from([0, 0], [1, 0]), table_from([1, 1], [1, 0]))
