"""pursuit-report on a synthetic Hydra multirun: 2 baselines x 2 training seeds, three suites."""

import json

import numpy as np
import pytest
from matplotlib.image import imread

from pursuit.evaluation import metrics
from pursuit.reporting.paired import ordering_verdict, paired_verdicts
from pursuit.reporting.report import main, write_report
from pursuit.reporting.tables import PAPER_MAIN, marl_eval_json, plot_sweep

SUITES = {
    "main": ("none", [None]),
    "speed": ("evader_speed", [7.0, 10.0]),
    "zeroshot": ("map", ["canyon_0.08", "canyon_0.24"]),
    "evader": ("evader_policy", ["repulsive", "geodesic"]),
}
EPISODES, EVAL_SEEDS = 4, [0, 1]


def success_count(method, train_seed, k):
    """Successes out of EPISODES in setting k of a run: apf_pn always 1, ours_lite 4 - k - train_seed."""
    return 1 if method == "apf_pn" else 4 - k - train_seed


def write_run(job_dir, method, train_seed, suite, stage=None, failure_kind=None):
    parameter, values = SUITES[suite]
    names = ["nominal" if v is None else f"{parameter}={v}" for v in values]
    meta = {
        "method": method,
        "suite": suite,
        "parameter": parameter,
        "settings": names,
        "episodes": EPISODES,
        "seeds": EVAL_SEEDS,
        "source": {"frames": 1000 * (train_seed + 1)},
    }
    if stage is not None:
        meta["stage"] = stage
    job_dir.mkdir(parents=True)
    (job_dir / "eval_meta.json").write_text(json.dumps(meta))
    for k, (name, value) in enumerate(zip(names, values)):
        rows = []
        for seed in EVAL_SEEDS:
            success = np.arange(EPISODES) < success_count(method, train_seed, k)
            rows.append(metrics.make_table({
                "method": [method] * EPISODES, "suite": [suite] * EPISODES, "setting": [name] * EPISODES,
                "value": ["" if value is None else str(value)] * EPISODES, "seed": [seed] * EPISODES,
                "episode": np.arange(EPISODES), "outcome": np.where(success, "success", "collision"),
                "success": success, "clean_success": success, "collision": ~success,
                "timeout": np.zeros(EPISODES, bool), "steps": np.full(EPISODES, 100 + 10 * k),
                "return": np.ones(EPISODES), "time_to_capture": np.where(success, 10.0, np.nan),
            }))  # fmt: skip
            if failure_kind is not None:
                rows[-1]["collision_kind"] = np.where(success, "", failure_kind)
        metrics.write_csv(metrics.concat_tables(rows), job_dir / "settings" / name / "episodes.csv")


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    root = tmp_path_factory.mktemp("multirun")
    job = 0
    for suite in SUITES:
        for method in ("apf_pn", "ours_lite"):
            for train_seed in (0, 1):
                write_run(root / "2026-01-01_00-00-00" / str(job), method, train_seed, suite)
                job += 1
    # An unfinished run (no settings written) is ignored, not an error.
    (root / "2026-01-01_00-00-00" / "99").mkdir()
    (root / "2026-01-01_00-00-00" / "99" / "eval_meta.json").write_text(
        json.dumps({"method": "x", "suite": "main", "settings": ["nominal"]})
    )
    out = root / "report"
    return write_report([root], out, n_boot=200), out


def test_each_sweep_plot_exists_with_one_series_per_method(report):
    rep, out = report
    assert set(rep.plots) == {"speed", "zeroshot", "evader"}
    for suite, path in rep.plots.items():
        image = imread(path)
        assert image.ndim == 3 and image.shape[0] > 100
        for metric in ("success", "collision"):
            assert set(rep.series[suite][metric]) == {"APF+PN", "OURS-LITE"}
    speed = rep.series["speed"]["success"]
    assert speed["APF+PN"]["x"] == [7.0, 10.0] and speed["APF+PN"]["mean"] == [0.25, 0.25]
    # ours_lite: runs of train seed 0 and 1 give 4/4 and 3/4 at k=0, then 3/4 and 2/4: mean over runs.
    assert speed["OURS-LITE"]["mean"] == [pytest.approx(0.875), pytest.approx(0.625)]
    assert rep.series["speed"]["collision"]["OURS-LITE"]["mean"] == [
        pytest.approx(0.125),
        pytest.approx(0.375),
    ]
    assert rep.series["zeroshot"]["success"]["OURS-LITE"]["x"] == [0.08, 0.24]


def test_plot_lines_carry_the_method_labels_and_data(report):
    rep, _ = report
    fig = plot_sweep("speed", rep.series["speed"], "evader speed (m/s)")
    labels = [line.get_label() for line in fig.axes[0].lines]
    assert labels == ["OURS-LITE", "APF+PN", "OURS-LITE (paper)"]  # the paper's method order
    np.testing.assert_allclose(fig.axes[0].lines[0].get_ydata(), [0.875, 0.625])
    np.testing.assert_allclose(fig.axes[0].lines[2].get_xdata(), [7.0, 10.0])
    assert [line.get_label() for line in fig.axes[1].lines] == ["OURS-LITE", "APF+PN"]


def test_a_sweep_by_name_plots_each_method_at_the_named_settings(report):
    rep, _ = report
    series = rep.series["evader"]["success"]
    assert series["OURS-LITE"]["label"] == ["repulsive", "geodesic"]
    assert series["OURS-LITE"]["mean"] == [pytest.approx(0.875), pytest.approx(0.625)]
    fig = plot_sweep("evader", rep.series["evader"], "evader behaviour")
    ax = fig.axes[0]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["repulsive", "geodesic"]
    # One error-bar point per method and setting, at the setting's tick, methods side by side.
    points = {c.get_label(): c.lines[0] for c in ax.containers}
    assert set(points) == {"OURS-LITE", "APF+PN"}
    ours, apf = points["OURS-LITE"], points["APF+PN"]
    np.testing.assert_allclose(ours.get_ydata(), [0.875, 0.625])
    np.testing.assert_allclose(np.round(ours.get_xdata()), [0, 1])
    assert (ours.get_xdata() != apf.get_xdata()).all()


def test_markdown_has_main_table_with_paper_numbers_and_zeroshot_by_density(report):
    rep, out = report
    text = rep.markdown.read_text()
    assert "| OURS-LITE | ours | 0.875 ± 0.125 |" in text  # runs at 4/4 and 3/4: std over 2 runs 0.125
    paper = PAPER_MAIN["APF+PN"]["success"]
    assert f"| APF+PN | paper | {paper[0]:.3f} ± {paper[1]:.3f} |" in text
    # The paper's six rows, in its order, the ones not evaluated marked so.
    rows = [line.split(" | ")[0].lstrip("| ") for line in text.splitlines() if " | paper | " in line]
    assert rows == list(PAPER_MAIN)
    assert "| CTDE MAPPO | ours | not evaluated |" in text
    assert "| OURS-LITE | ours | not evaluated" not in text
    assert "![speed](speed.png)" in text and "![zeroshot](zeroshot.png)" in text
    assert "| 0.08 | OURS-LITE |" in text and "| 0.24 | APF+PN |" in text
    assert text.index("| 0.08 |") < text.index("| 0.24 |")
    assert json.loads((out / "summary.json").read_text())["main"]["apf_pn"]["nominal"]["unit"] == "unit"


def test_marl_eval_json_follows_the_format(report):
    rep, _ = report
    data = json.loads(rep.marl_eval.read_text())
    assert list(data) == ["pursuit"]
    tasks = data["pursuit"]
    assert set(tasks) == {
        "main-nominal",
        "speed-evader_speed=7.0",
        "speed-evader_speed=10.0",
        "zeroshot-map=canyon_0.08",
        "zeroshot-map=canyon_0.24",
        "evader-evader_policy=repulsive",
        "evader-evader_policy=geodesic",
    }
    for task in tasks.values():
        assert set(task) == {"APF+PN", "OURS-LITE"}
        for algo in task.values():
            assert len(algo) == 2  # one entry per run, equal for every algorithm (marl-eval requires it)
            for run in algo.values():
                assert isinstance(run["step_0"]["step_count"], int)
                assert len(run["step_0"]["success"]) == EPISODES * len(EVAL_SEEDS)
                assert run["absolute_metrics"]["collision"] == run["step_0"]["collision"]
    assert marl_eval_json({}) == {"pursuit": {}}


def test_cli_writes_report_and_refuses_empty_dirs(report, tmp_path, capsys):
    _, out = report
    assert main([str(out.parent), "--out", str(tmp_path / "r"), "--n-boot", "50"]) == 0
    assert (tmp_path / "r" / "report.md").is_file()
    (tmp_path / "empty").mkdir()
    assert main([str(tmp_path / "empty")]) == 2
    assert "no finished evaluation" in capsys.readouterr().err


def test_every_method_is_read_against_guidance_on_the_same_spawns(tmp_path):
    """GUIDANCE captures on all 4 x 2 spawns of `main`; OURS-LITE's two runs on 4/4 and 3/4 of
    them: paired differences 0 and -0.25 per run, -0.125 for the method; collision the mirror."""
    write_run(tmp_path / "g", "guidance", 0, "main", failure_kind="shield")
    for seed in (0, 1):
        write_run(tmp_path / f"o{seed}", "ours_lite", seed, "main", failure_kind="team")
    text = write_report([tmp_path], tmp_path / "report", n_boot=200, episodes=None).markdown.read_text()
    # How the episodes ended: OURS-LITE's 2 of 16 failures were teammate crashes; GUIDANCE had none.
    assert "| OURS-LITE | 16 | 0.875 | 0.000 | 0.125 | 0.000 | 0.000 |" in text
    assert "| GUIDANCE | 8 | 1.000 | 0.000 | 0.000 | 0.000 | 0.000 |" in text
    assert "## Paired against GUIDANCE" in text
    row = next(line for line in text.splitlines() if line.startswith("| main | nominal | OURS-LITE |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[3].startswith("-0.125 [") and cells[4].startswith("+0.125 [")
    assert cells[5:] == ["+0.000 / -0.250", "2", "16"]
    assert "| main | nominal | GUIDANCE |" not in text
    rep = write_report([tmp_path / "g", tmp_path / "o0", tmp_path / "o1"], tmp_path / "r1", n_boot=200)
    assert len(rep.verdicts) == 1 and rep.verdicts[0].startswith("main/nominal: ")
    assert "on the same 16 spawns (success -0.125 [" in rep.verdicts[0]
    # Without GUIDANCE among the runs there is nothing to pair: no section.
    write_run(tmp_path / "alone" / "o", "ours_lite", 0, "main")
    alone = write_report([tmp_path / "alone"], tmp_path / "r2", n_boot=50).markdown.read_text()
    assert "Paired against GUIDANCE" not in alone


def test_the_papers_orderings_are_read_on_the_same_spawns(tmp_path):
    """OURS-LITE's two runs capture on 4/4 and 3/4 of each evaluation seed's spawns, FULL OBS's one
    run on 3/4: per spawn 0 on three and +0.5 on the fourth, +0.125 in all, collision the mirror;
    the paper's difference 0.753 - 0.721. Eight spawns cannot tell it apart from zero."""
    for seed in (0, 1):
        write_run(tmp_path / f"o{seed}", "ours_lite", seed, "main")
    write_run(tmp_path / "f1", "full_obs", 1, "main")
    text = write_report([tmp_path], tmp_path / "report", n_boot=400, episodes=None).markdown.read_text()
    assert "## The paper's orderings, on the same spawns" in text
    row = next(line for line in text.splitlines() if line.startswith("| OURS-LITE > FULL OBS |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == "nominal" and cells[2].startswith("+0.125 [") and cells[3] == "+0.032"
    assert cells[4] == "not told apart" and cells[5].startswith("-0.125 [")
    assert cells[6:] == ["2 vs 1", "8"]
    # Only orderings whose two methods are both present: one row here.
    assert sum(line.startswith("| OURS-LITE > ") for line in text.splitlines()) == 1
    alone = write_report([tmp_path / "o0"], tmp_path / "r2", n_boot=50, episodes=None).markdown.read_text()
    assert "The paper's orderings" not in alone


def write_log(run_dir, name, stages):
    """A csv training log as pursuit-train writes it: one row per iteration at step = frames."""
    scalars = run_dir / "csv" / name / "scalars"
    for metric, values in (("episode/success", np.linspace(0, 1, len(stages))),
                           ("episode/collision", np.linspace(1, 0, len(stages))),
                           ("episode/return", np.ones(len(stages))), ("curriculum/stage", stages)):
        (scalars / metric).parent.mkdir(parents=True, exist_ok=True)
        rows = "".join(f"{1000 * (i + 1)},{v}\n" for i, v in enumerate(values))
        (scalars / f"{metric}.csv").write_text(rows)


def test_curves_come_from_the_logs_shipped_beside_the_checkpoints(tmp_path):
    """`--curves models`: one figure per method, a line per logged run, named off the log's run
    name; the evaluated checkpoints' own paths (long gone on another clone) are not needed."""
    write_run(tmp_path / "eval" / "o", "ours_lite", 0, "main")
    for name in ("ours_lite_s0", "ours_lite_s1", "ctde_mappo_s0"):
        write_log(tmp_path / "models" / name, name, [1, 1, 2, 2, 3])
    (tmp_path / "models" / "full_obs_s0").mkdir()  # shipped without a log: no figure
    out = tmp_path / "report"
    assert main([str(tmp_path / "eval"), "--out", str(out), "--n-boot", "50", "--no-episodes",
                 "--curves", str(tmp_path / "models")]) == 0
    text = (out / "report.md").read_text()
    curves = text.split("## Training curves")[1]
    assert "### OURS-LITE" in curves and "### CTDE MAPPO" in curves and "FULL OBS" not in curves
    for method in ("ours_lite", "ctde_mappo"):
        assert f"![training curves](training_curves_{method}.png)" in text
        assert imread(out / f"training_curves_{method}.png").shape[0] > 100
    from pursuit.reporting.media import logged_run_dirs

    found = logged_run_dirs([tmp_path / "models"])
    assert [d.name for d in found["ours_lite"]] == ["ours_lite_s0", "ours_lite_s1"]
    # Without --curves the checkpoints' run dirs are looked for, and a synthetic eval has none.
    write_report([tmp_path / "eval"], tmp_path / "r2", n_boot=50)
    assert "## Training curves" not in (tmp_path / "r2" / "report.md").read_text()


def test_the_verdict_says_who_won_from_the_paired_ci():
    def row(low, high):
        d = {"mean": (low + high) / 2, "ci_low": low, "ci_high": high, "pairs": 500, "per_run": []}
        return {"suite": "main", "setting": "nominal", "method": "OURS-LITE", "runs": 3,
                "success": d, "collision": d}

    said = paired_verdicts([row(0.01, 0.1), row(-0.1, -0.01), row(-0.05, 0.05),
                            {**row(0.01, 0.1), "suite": "delay"}])
    assert [s.split(": ")[1].split(" on ")[0] for s in said] == [
        "OURS-LITE beat GUIDANCE", "GUIDANCE beat OURS-LITE",
        "OURS-LITE and GUIDANCE could not be told apart"]
    assert [ordering_verdict({"ci_low": lo, "ci_high": hi}) for lo, hi in ((0.01, 0.1), (-0.1, -0.01),
            (-0.05, 0.05))] == ["holds", "reversed", "not told apart"]


def test_main_heading_names_a_stage_other_than_five(tmp_path):
    write_run(tmp_path / "runs" / "0", "ours_lite", 0, "main", stage=1)
    text = write_report([tmp_path / "runs"], tmp_path / "report", n_boot=50).markdown.read_text()
    assert "## Main benchmark (stage 1)" in text and "reference only" in text
    assert "## Main benchmark (Stage 5)" not in text


def test_an_archive_rebuilds_the_same_report_and_refuses_a_name_clash(tmp_path, capsys):
    for train_seed in (0, 1):
        job = tmp_path / "runs" / str(train_seed)
        write_run(job, "ours_lite", train_seed, "speed")
        meta = json.loads((job / "eval_meta.json").read_text())
        meta["source"]["train_seed"] = train_seed
        (job / "eval_meta.json").write_text(json.dumps(meta))
    args = ["--n-boot", "50", "--no-episodes"]
    assert (
        main([str(tmp_path / "runs"), "--out", str(tmp_path / "r1"), "--archive", str(tmp_path / "a"), *args])
        == 0
    )
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == ["ours_lite_speed_s0", "ours_lite_speed_s1"]
    assert main([str(tmp_path / "a"), "--out", str(tmp_path / "r2"), *args]) == 0
    first, second = ((tmp_path / r / "summary.json").read_text() for r in ("r1", "r2"))
    assert first == second and "evader_speed=7.0" in first
    write_run(tmp_path / "more" / "0", "ours_lite", 0, "speed")
    write_run(tmp_path / "more" / "1", "ours_lite", 1, "speed")  # no train seed: both ours_lite_speed
    assert (
        main([str(tmp_path / "more"), "--out", str(tmp_path / "r3"), "--archive", str(tmp_path / "b"), *args])
        == 2
    )
    assert "two runs would be archived as" in capsys.readouterr().err


def test_a_single_unit_shows_its_interval_not_a_zero_spread():
    from pursuit.reporting.tables import _fmt

    one = {"mean": 0.83, "std": 0.0, "ci_low": 0.78, "ci_high": 0.875, "per_unit": [0.83]}
    assert _fmt(one, 3) == "0.830 [0.780, 0.875]"
    two = {"mean": 0.8, "std": 0.05, "ci_low": 0.7, "ci_high": 0.9, "per_unit": [0.75, 0.85]}
    assert _fmt(two, 3) == "0.800 ± 0.050"
