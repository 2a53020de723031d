"""A non-editable install ships the configs: the wheel holds conf/ as pursuit/conf, and the apps
find it from an unrelated directory."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
import tomllib

REPO = Path(__file__).resolve().parent.parent


def test_every_subpackage_is_listed_in_pyproject():
    listed = set(tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(REPO).parts) for p in (REPO / "pursuit").rglob("__init__.py")}
    assert found <= listed and "pursuit.conf" in listed, sorted(found - listed)


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """The wheel, built without dependencies and unpacked as site-packages would hold it."""
    import shutil

    # Built from a copy of what a clone holds, so no build/ folder lands in the repository and no
    # stale file of an earlier build can reach the wheel.
    src = tmp_path_factory.mktemp("src")
    for name in ("pursuit", "conf", "hydra_plugins"):
        shutil.copytree(REPO / name, src / name, ignore=shutil.ignore_patterns("__pycache__"))
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / name, src / name)
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
                    "-w", str(out), str(src)], check=True, capture_output=True, timeout=300)
    wheel = next(out.glob("pursuit-*.whl"))
    site = tmp_path_factory.mktemp("site")
    with zipfile.ZipFile(wheel) as z:
        z.extractall(site)
    return wheel, site


def test_the_wheel_holds_every_config_and_the_sweeper(installed):
    wheel, _ = installed
    names = set(zipfile.ZipFile(wheel).namelist())
    assert "hydra_plugins/pursuit_sweeper/resumable_optuna.py" in names
    assert "hydra_plugins/__init__.py" not in names  # a namespace package, shared with other plugins
    conf = REPO / "conf"
    expected = {f"pursuit/conf/{p.relative_to(conf).as_posix()}" for p in conf.rglob("*.yaml")}
    assert expected and expected <= names, sorted(expected - names)


@pytest.mark.parametrize("app", ["train", "eval"])
def test_the_installed_apps_run_from_an_unrelated_directory(installed, tmp_path, app):
    _, site = installed
    if app == "train":
        code = "from pursuit.training.train import main; main()"
        args = ["+experiment=tiny", "train.total_frames=128", f"hydra.run.dir={tmp_path / 'run'}"]
    else:
        code = "import sys; from pursuit.evaluation.eval import main; sys.exit(main())"
        args = ["baseline=apf_pn", "suite=main", "episodes=2", "seeds=1", "env.max_steps=50",
                "env.map=tiny", "tracker.backend=none", f"hydra.run.dir={tmp_path / 'run'}"]
    env = {**os.environ, "PYTHONPATH": str(site), "WANDB_MODE": "offline", "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, "-c", code, *args], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    probe = subprocess.run([sys.executable, "-c", "import pursuit.config as c; print(c.CONF_DIR)"],
                           cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)
    assert Path(probe.stdout.strip()) == site / "pursuit" / "conf"
