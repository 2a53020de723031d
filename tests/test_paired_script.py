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
