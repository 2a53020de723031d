"""A fuzz test over the `pursuit-eval` and `pursuit-report` command lines: every drawn argument runs
to a result or is refused in one line, never a traceback. In-process calls, a tiny map, few draws."""

from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

# Values a new user types: out of range, of the wrong type, huge, a path, empty.
VALUES = ["-1", "0", "1", "2", "1.5", "nan", "inf", "a", "[a]", "[]", "[0,0]", "[1,2]", "null", "true",
          "99999999999999999999", "[99999999999999999999]", "-100000", "../x", "a/b", "''", "1e9"]
EVAL_KEYS = ["seeds", "episodes", "seed_offset", "threads", "stats.n_boot", "stats.confidence",
             "stats.std_ddof", "stats.rng_seed", "stats.ci", "method", "suite.name", "deterministic",
             "compact", "+foo.bar", "env.max_steps", "env.evader_speed", "suite", "checkpoint"]
BASE = ["baseline=apf_pn", "episodes=1", "seeds=1", "env.map=tiny", "env.max_steps=8", "tracker.backend=none"]


def one_line_or_result(rc: int, err: str) -> None:
    lines = [line for line in err.splitlines()
             if line.strip() and not line.startswith("pursuit-report: skipped")]
    assert not any("Traceback" in line for line in lines), err[-2000:]
    assert rc in (0, 2), (rc, err[-2000:])
    if rc == 2:
        assert len(lines) == 1, err[-2000:]


@settings(max_examples=14, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(args=st.lists(st.tuples(st.sampled_from(EVAL_KEYS), st.sampled_from(VALUES)), min_size=1, max_size=2))
def test_fuzz_eval_command_lines_run_to_a_result_or_one_line(args, capsys):
    from pursuit.evaluation.eval import run_app

    with tempfile.TemporaryDirectory() as tmp:
        capsys.readouterr()
        rc = run_app([*BASE, *(f"{k}={v}" for k, v in args), f"hydra.run.dir={tmp}"])
        one_line_or_result(rc, capsys.readouterr().err)
        if rc == 0:  # a result: the suite's summary, every number in it finite or null
            summary = json.loads((Path(tmp) / "summary.json").read_text())
            for setting in summary["settings"].values():
                for stats in setting["metrics"].values():
                    assert all(v is None or math.isfinite(v) for v in stats.values()
                               if isinstance(v, float)), summary


@pytest.fixture(scope="module")
def eval_runs(tmp_path_factory) -> Path:
    from tests.test_report import write_run

    root = tmp_path_factory.mktemp("fuzz_runs")
    write_run(root / "a", "apf_pn", 0, "main")
    write_run(root / "b", "ours_lite", 0, "speed")
    return root


REPORT_FLAGS = ["--n-boot", "--ci", "--episode-steps", "--tracker", "--out", "--curves", "--bogus"]


@settings(max_examples=16, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(args=st.lists(st.tuples(st.sampled_from(REPORT_FLAGS), st.sampled_from(VALUES)), max_size=3))
def test_fuzz_report_command_lines_run_to_a_result_or_one_line(args, eval_runs, capsys):
    from pursuit.reporting.report import main

    with tempfile.TemporaryDirectory() as tmp:
        argv = [str(eval_runs), "--no-episodes"]
        for flag, value in args:
            # --out of a drawn path is the user's own choice of folder: keep it under the temp folder
            argv += [flag, str(Path(tmp) / "out" / value) if flag in ("--out", "--curves") else value]
        if "--out" not in argv:
            argv += ["--out", str(Path(tmp) / "report")]
        capsys.readouterr()
        rc = main(argv)
        one_line_or_result(rc, capsys.readouterr().err)
