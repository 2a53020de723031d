"""Nothing wrong runs silently: settings outside their physical or computational range, folders that
cannot be written, devices this machine lacks, misleading lines. Each is one line, never a
traceback, and a fuzz test draws settings at random."""

from __future__ import annotations

import copy
import functools
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import pursuit.config as pc
import pursuit.config.checks as checks
from pursuit.env import PursuitEnv
from pursuit.env.config import BOUNDS, EnvConfigError, resolve_env_config
from pursuit.evaluation.config import EvalConfigError, resolve_counts
from pursuit.world import cache

CONF = str(pc.CONF_DIR)


def make(*overrides):
    with initialize_config_dir(config_dir=CONF, version_base=None):
        return compose("config", overrides=list(overrides))


def one_line(text: str) -> str:
    lines = [line for line in text.strip().splitlines() if line.strip()]
    assert len(lines) == 1, text[-2000:]
    assert "Traceback" not in lines[0]
    return lines[0]


# ----- physical bounds ---------------------------------------------------------------------
@pytest.mark.parametrize(("setting", "fragment"), [
    ({"dt": 1000.0}, "env.dt=1000 is out of range: it must be >= 0.01 and <= 0.5 s"),
    ({"dt": 1e-9}, "env.dt=1e-09 is out of range"),
    ({"capture_radius": 1e9}, "env.capture_radius=1e+09 is out of range: it must be <= 60 m"),
    ({"yaw_rate_max": 100.0}, "env.yaw_rate_max=100 is out of range"),
    ({"lidar_range": 500.0}, "env.lidar_range=500 is out of range"),
    ({"max_steps": 10**8}, "env.max_steps=1e+08 is out of range"),
    ({"team_crash_distance": 10.0}, "env.team_crash_distance=10 is out of range"),
    ({"evader_speed": -1.0}, "env.evader_speed=-1 is out of range: it must be >= 0"),
    ({"reward": {"lambda_col": -1.0}}, "env.reward.lambda_col=-1 must be >= 0"),
])  # fmt: skip
def test_env_settings_outside_their_range_are_refused(setting, fragment):
    with pytest.raises(EnvConfigError) as info:
        resolve_env_config(setting)
    assert fragment in one_line(str(info.value))


def test_every_bound_holds_the_default_and_names_its_reason():
    from pursuit.env.config import EnvConfig

    cfg = EnvConfig()
    for key, (low, high, unit, reason) in BOUNDS.items():
        value = getattr(cfg, key)
        if value is not None:
            assert (low is None or value >= low) and (high is None or value <= high), key
        assert unit and len(reason) > 20, key


def test_a_step_longer_than_half_a_voxel_is_refused_with_the_map():
    """evader_speed=1e9 used to freeze the evader (every move rejected) and APF+PN 'captured' 1.000."""
    with pytest.raises(EnvConfigError) as info:
        PursuitEnv({"map": "tiny", "evader_speed": 1e9}, num_envs=1)
    line = one_line(str(info.value))
    assert "env.evader_speed=1e+09" in line and "half the map's 6 m voxel edge" in line
    with pytest.raises(EnvConfigError, match=r"env\.max_speed=40"):
        PursuitEnv({"map": "tiny", "max_speed": [40.0, 4.0, 3.0]}, num_envs=1)
    PursuitEnv({"map": "tiny", "evader_speed": 30.0}, num_envs=1)  # 3 m a step: the bound itself


@pytest.mark.parametrize(("override", "fragment"), [
    ("train.num_envs=100000", "train.num_envs=100000 is out of range: it must be <= 65536"),
    ("train.lr=5", "train.lr=5.0 is out of range"),
    ("model.explore_std=3", "model.explore_std=3.0 is out of range"),
    ("algorithm.clip_epsilon=2", "algorithm.clip_epsilon=2.0 is out of range"),
    ("train.rollout_steps=100000", "frames a batch is out of range"),
])  # fmt: skip
def test_train_settings_outside_their_range_are_refused(override, fragment):
    with pytest.raises(pc.ConfigError) as info:
        checks.validate(make(override))
    assert fragment in one_line(str(info.value))


def test_eval_counts_outside_their_range_are_refused_in_words_that_fit():
    suite = type("S", (), {"episodes": 10, "seeds": [0]})
    with pytest.raises(EvalConfigError, match="episodes=100000000 is out of range"):
        resolve_counts(suite, episodes=10**8)
    with pytest.raises(EvalConfigError, match="seeds=-1 must be a positive count"):
        resolve_counts(suite, seeds=-1)  # it said "seeds is empty"
    with pytest.raises(EvalConfigError, match="must be >= 0"):
        resolve_counts(suite, seeds=[0, -3])


# ----- misleading lines --------------------------------------------------------------------
def test_a_folder_given_as_a_map_is_called_a_folder(tmp_path):
    from pursuit.world.maps import load_map
    from pursuit.world.voxel_map import MapFormatError

    with pytest.raises(MapFormatError, match="is a folder, not a map file"):
        load_map(str(tmp_path))  # it said "does not exist"


def test_map_out_under_a_file_says_so(capsys):
    from pursuit.world.map import main

    code = main(["save", "tiny", "--out", "/dev/null/x.npz"])
    line = one_line(capsys.readouterr().err)
    assert code == 2 and "/dev/null" in line and "File exists" not in line
    assert "a file stands where a folder is needed" in line


# ----- folders that cannot be written, devices that are not there ---------------------------
@pytest.fixture
def blocked(tmp_path) -> Path:
    """A path whose parent is a file: no user, root included, can make a folder there."""
    wall = tmp_path / "a_file"
    wall.write_text("x")
    return wall / "out"


def _in_process(main, argv, monkeypatch, prog) -> int:
    monkeypatch.setattr(sys, "argv", [prog, *argv])
    try:
        return main(argv) if prog != "pursuit-train" else main()
    except SystemExit as exit_:
        return int(exit_.code or 0)


def test_unwritable_output_folders_are_one_line_in_every_command(blocked, tmp_path, monkeypatch, capsys):
    from pursuit.evaluation.eval import main as eval_main
    from pursuit.reporting.render import main as render_main
    from pursuit.reporting.report import main as report_main
    from pursuit.training.export import main as export_main
    from pursuit.training.train import main as train_main
    from tests.test_export import save_untrained_checkpoint

    run = tmp_path / "run"
    save_untrained_checkpoint(run, "model.actor_cells=[16]")
    monkeypatch.setenv("HYDRA_FULL_ERROR", "1")
    commands = {
        "pursuit-train": (train_main, ["+experiment=tiny", f"hydra.run.dir={blocked}"]),
        "pursuit-eval": (eval_main, ["baseline=apf_pn", "episodes=1", "seeds=1", "env.map=tiny",
                                     f"hydra.run.dir={blocked}"]),
        "pursuit-render": (render_main, ["baseline=apf_pn", "map=tiny", "env.max_steps=5", f"out={blocked}"]),
        "pursuit-export": (export_main, [f"checkpoint={run}", f"out={blocked}"]),
        "pursuit-report": (report_main, [str(tmp_path), "--out", str(blocked)]),
    }
    for prog, (main, argv) in commands.items():
        capsys.readouterr()
        code = _in_process(main, argv, monkeypatch, prog)
        line = one_line(capsys.readouterr().err)
        assert code == 2 and "cannot write" in line and str(blocked.parent) in line, (prog, line)


def test_an_unwritable_cache_folder_names_its_variable(blocked, monkeypatch, capsys):
    monkeypatch.setenv("PURSUIT_CACHE_DIR", str(blocked))
    with pytest.raises(cache.CacheDirError) as info:
        cache.cache_dir()
    assert "PURSUIT_CACHE_DIR" in one_line(str(info.value))
    from pursuit.evaluation.eval import run_app

    capsys.readouterr()
    rc = run_app(["baseline=apf_pn", "episodes=1", "seeds=1", "env.map=tiny", "tracker.backend=none",
                  f"hydra.run.dir={blocked.parent.parent / 'ev'}"])
    assert rc == 2 and "set PURSUIT_CACHE_DIR to a writable folder" in one_line(capsys.readouterr().err)


@pytest.mark.parametrize("device", ["tpu9", "cuda", "cuda:7"])
def test_a_device_this_machine_lacks_is_one_line(device, tmp_path, capsys):
    from pursuit.devices import DeviceError, resolve_device
    from pursuit.evaluation.eval import run_app

    if device.startswith("cuda") and torch.cuda.is_available() and torch.cuda.device_count() > 7:
        pytest.skip("this machine has that device")
    with pytest.raises(DeviceError) as info:
        resolve_device(device)
    assert f"device={device}" in one_line(str(info.value))
    rc = run_app(["baseline=apf_pn", "episodes=1", "seeds=1", "env.map=tiny", f"device={device}",
                  "tracker.backend=none", f"hydra.run.dir={tmp_path}"])
    assert rc == 2 and f"device={device}" in one_line(capsys.readouterr().err)


def test_a_run_that_starts_in_a_killed_runs_folder_removes_its_orphan_temp_files(tmp_path):
    from pursuit.training.train import train

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    folder = tmp_path / "checkpoints"
    folder.mkdir()
    orphans = [folder / f".iter_000100.pt.{dead.pid}.k2j_x.tmp", folder / f".last.pt.{dead.pid}.abc.tmp"]
    live = folder / f".last.pt.{os.getpid()}.xyz.tmp"
    for path in [*orphans, live]:
        path.write_bytes(b"half")
    with initialize_config_dir(config_dir=CONF, version_base=None):
        cfg = compose("config", overrides=["+experiment=tiny", "train.total_frames=64", "train.num_envs=2",
                                           "train.rollout_steps=32", "train.minibatch_size=64",
                                           "logger=none", "train.progress=false"])
    train(cfg, tmp_path)
    assert not any(p.exists() for p in orphans) and live.exists()


# ----- fuzz --------------------------------------------------------------------------------
NUMERIC_ENV_KEYS = ["dt", "evader_speed", "capture_radius", "yaw_rate_max", "visibility_range",
                    "lidar_range", "max_steps", "team_crash_distance", "shield_distance",
                    "centring_gain", "centring_length", "evader_spawn_min_distance",
                    "evader_obstacle_distance", "frontier_reach_distance", "team_spawn_spacing"]
INT_KEYS = {"max_steps"}
VALUES = st.one_of(
    st.sampled_from([0.0, -0.0, -1.0, 1e-9, 1e9, -1e9, float("nan"), float("inf"), float("-inf")]),
    st.floats(min_value=-100.0, max_value=100.0, allow_nan=False),
)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(key=st.sampled_from(NUMERIC_ENV_KEYS), value=VALUES)
def test_fuzz_every_env_setting_runs_to_a_finite_result_or_is_refused_in_one_line(key, value):
    """Every drawn value either runs a tiny episode stretch to finite observations and rewards, or
    is refused with one EnvConfigError line; never a traceback, never silence outside the range."""
    if key in INT_KEYS:
        if not math.isfinite(value):
            return
        value = int(value)
    try:
        env = PursuitEnv({"map": "tiny", key: value}, num_envs=2)
    except EnvConfigError as err:
        one_line(str(err))
        return
    if key in BOUNDS:  # accepted: then inside the documented range
        low, high, _, _ = BOUNDS[key]
        assert (low is None or value >= low) and (high is None or value <= high), (key, value)
    env.set_seed(0)
    td = env.reset()
    for _ in range(5):
        td["agents", "action"] = torch.rand(2, 4, 4) * 2 - 1
        td = env.step(td)["next"]
        assert torch.isfinite(td["agents", "observation"]).all(), (key, value)
        assert torch.isfinite(td["agents", "reward"]).all(), (key, value)
        if td["done"].any():
            td = env.reset()


TRAIN_KEYS = ["train.num_envs", "train.rollout_steps", "train.total_frames", "train.num_epochs",
              "train.minibatch_size", "train.lr", "train.desired_kl", "train.max_grad_norm",
              "train.time_limit_min", "algorithm.gamma", "algorithm.lmbda", "algorithm.clip_epsilon",
              "algorithm.entropy_coeff", "algorithm.target_kl", "model.explore_std", "model.residual_scale",
              "model.init_std", "train.curriculum.promote_success", "train.curriculum.window"]
INT_TRAIN_KEYS = {"train.num_envs", "train.rollout_steps", "train.total_frames", "train.num_epochs",
                  "train.minibatch_size", "train.curriculum.window"}


@functools.cache
def _tiny_cfg():
    return make("+experiment=tiny")


@settings(max_examples=60, deadline=None)
@given(key=st.sampled_from(TRAIN_KEYS), value=VALUES)
def test_fuzz_train_settings_are_accepted_inside_their_range_or_refused_in_one_line(key, value):
    if key in INT_TRAIN_KEYS:
        if not math.isfinite(value) or abs(value) > 1e12:
            return
        value = int(value)
    cfg = copy.deepcopy(_tiny_cfg())
    node = cfg
    *parents, leaf = key.split(".")
    for part in parents:
        node = node[part]
    node[leaf] = value
    try:
        checks.validate(cfg)
    except pc.ConfigError as err:
        one_line(str(err))
        return
    assert math.isfinite(value)
    if key in checks.UPPER_BOUNDS:
        assert value <= checks.UPPER_BOUNDS[key][0]
    assert value >= 0, (key, value)
