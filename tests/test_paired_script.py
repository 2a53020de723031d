"""benchmarks/paired.py on the archived evaluations of record: the figures it prints against the
archive's own summaries, and one line for a folder without episodes."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "paired.py"
ARCHIVE = ROOT / "results" / "eval"


def run(*args):
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, args)], capture_output=True,
                          text=True, cwd=ROOT)


def summary_mean(folder, metric):
    return json.loads((folder / "summary.json").read_text())["settings"]["nominal"]["metrics"][metric]["mean"]


def test_an_archived_pair_reads_as_its_summaries_say():
    table, reference = ARCHIVE / "apf_pn_main", ARCHIVE / "guidance_main"
    out = run(table, reference)
    assert out.returncode == 0, out.stderr
    rows = {line.split()[1]: line.split() for line in out.stdout.splitlines()[1:]}
    for metric in ("success", "collision"):
        _, _, mine, ref, diff, *_, pairs = rows[metric]
        a, b = summary_mean(table, metric), summary_mean(reference, metric)
        assert abs(float(mine) - a) < 1e-3 and abs(float(ref) - b) < 1e-3
        assert abs(float(diff) - (a - b)) < 1e-3  # every episode pairs: the difference of the means
        assert int(pairs) == 500


def test_a_folder_without_episodes_is_one_line(tmp_path):
    out = run(tmp_path, ARCHIVE / "guidance_main")
    assert out.returncode == 2
    assert out.stderr.strip().count("\n") == 0 and "settings/*/episodes.csv" in out.stderr


def test_a_setting_neither_side_has_is_one_line():
    out = run(ARCHIVE / "apf_pn_main", ARCHIVE / "guidance_main", "--setting", "speed=7")
    assert out.returncode == 2 and "nominal" in out.stderr and out.stderr.strip().count("\n") == 0


def test_training_runs_joined_by_plus_are_their_mean_each_paired():
    """A+B+C: the mean over the three runs of each run's paired difference (what the learning
    targets read), the table column the runs' mean; checked against the runs one by one."""
    runs = [ARCHIVE / f"ours_lite_main_s{s}" for s in range(3)]
    reference = ARCHIVE / "guidance_main"
    rows = [{line.split()[1]: line.split() for line in run(r, reference).stdout.splitlines()[1:]}
            for r in runs]
    out = run("+".join(map(str, runs)), reference)
    assert out.returncode == 0, out.stderr
    joined = {line.split()[1]: line.split() for line in out.stdout.splitlines()[1:]}
    for metric in ("success", "collision"):
        _, _, mine, ref, diff, low, high, pairs = joined[metric]
        assert abs(float(mine) - sum(float(r[metric][2]) for r in rows) / 3) < 1e-3
        assert abs(float(diff) - sum(float(r[metric][4]) for r in rows) / 3) < 1e-3
        assert float(ref) == float(rows[0][metric][3]) and int(pairs) == 1500
        assert float(low.strip("[,")) <= float(diff) <= float(high.strip("]"))
