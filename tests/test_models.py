"""The shipped checkpoints (models/): each loads with its digest checked, matches its baseline's
observation profile, and evaluates a few episodes."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from pursuit.config import CONF_DIR, observation_blocks
from pursuit.env.layout import BLOCKS
from pursuit.evaluation.config import Setting
from pursuit.evaluation.evaluate import make_eval_env, run_episodes, setting_env_config
from pursuit.evaluation.policies import checkpoint_source
from pursuit.training.checkpoint import READABLE_FORMATS, load_checkpoint

MODELS_DIR = Path(__file__).resolve().parent.parent / "models"
MODELS = sorted(MODELS_DIR.rglob("last.pt"))  # the record, and dated sets in subfolders


def test_the_repository_ships_an_ours_lite_checkpoint():
    assert any(p.parent.name.startswith("ours_lite") for p in MODELS), "models/ours_lite_s*/last.pt"


@pytest.mark.parametrize("path", MODELS, ids=[p.parent.relative_to(MODELS_DIR).as_posix() for p in MODELS])
def test_a_shipped_checkpoint_loads_and_evaluates(path):
    payload = load_checkpoint(path)  # verifies the digest
    baseline = path.parent.name.rsplit("_s", 1)[0]
    assert payload["format"] in READABLE_FORMATS and payload["format"] >= 2  # 1 has no digest
    assert payload["baseline"] == baseline
    # the observation width of the baseline as conf/baseline/ defines it today, not as the
    # checkpoint's own stored config says
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        today = compose("config", overrides=[f"baseline={baseline}"])
    assert payload["compat"]["obs_dim"] == sum(BLOCKS[b].size for b in observation_blocks(today))
    source = checkpoint_source(str(path.parent))
    setting = Setting("smoke", None, {"stage": 5, "map": "tiny", "max_steps": 40})
    env_cfg = setting_env_config(source.env_config, setting)
    env = make_eval_env(source.config, env_cfg, setting, 3)
    try:
        policy = source.make_policy(env, env_cfg)
        env.set_seed(0)
        torch.manual_seed(0)
        out = run_episodes(env, policy, 40)
    finally:
        env.close()
    assert out["steps"].shape == (3,) and (out["steps"] >= 1).all()


@pytest.mark.parametrize("path", MODELS, ids=[p.parent.relative_to(MODELS_DIR).as_posix() for p in MODELS])
def test_a_shipped_folder_agrees_with_its_checkpoint(path):
    """config.yaml, climb.txt and eval_main_summary.json are those of this very checkpoint
    (`pursuit-release` writes them; `check_release` is tested in tests/test_release.py)."""
    from pursuit.training.release import check_release

    assert (path.parent / "climb.txt").is_file() and (path.parent / "eval_main_summary.json").is_file()
    assert check_release(path.parent) == []
    from pursuit.training.climb import read_climb

    climbed = read_climb(path.parent / "climb.txt")  # the report's climb table reads it
    payload = torch.load(path, map_location="cpu", weights_only=True)
    assert [p["stage"] for p in climbed["promotions"]] == [s for _, s in payload["curriculum"]["promotions"]]
