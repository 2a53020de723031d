"""The shipped checkpoints (models/): each loads with its digest checked, matches its baseline's
observation profile, and evaluates a few episodes."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from pursuit.checkpoint import load_checkpoint
from pursuit.env.layout import PROFILES
from pursuit.eval_config import Setting
from pursuit.evaluate import make_eval_env, run_episodes, setting_env_config
from pursuit.policies import checkpoint_source

MODELS = sorted((Path(__file__).resolve().parent.parent / "models").glob("*/last.pt"))


def test_the_repository_ships_an_ours_lite_checkpoint():
    assert any(p.parent.name.startswith("ours_lite") for p in MODELS), "models/ours_lite_s*/last.pt"


@pytest.mark.parametrize("path", MODELS, ids=[p.parent.name for p in MODELS])
def test_a_shipped_checkpoint_loads_and_evaluates(path):
    payload = load_checkpoint(path)  # verifies the digest (format 2)
    assert payload["format"] == 2 and payload["baseline"] == path.parent.name.rsplit("_s", 1)[0]
    source = checkpoint_source(str(path.parent))
    expected_dim = sum(b.stop - b.start for b in PROFILES_BLOCKS(source.profile))
    assert payload["compat"]["obs_dim"] == expected_dim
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


def PROFILES_BLOCKS(profile):  # noqa: N802 - the blocks of a profile name or an explicit list
    from pursuit.env.layout import BLOCKS

    names = PROFILES[profile] if isinstance(profile, str) else profile
    return [BLOCKS[n] for n in names]
