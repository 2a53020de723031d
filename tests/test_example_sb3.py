"""examples/pettingzoo_sb3.py, the copyable third-party training example, runs a few hundred steps."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

pytest.importorskip("pettingzoo")
pytest.importorskip("supersuit")
pytest.importorskip("stable_baselines3")

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "pettingzoo_sb3.py"


def test_the_sb3_example_trains_saves_and_evaluates(tmp_path, capsys):
    spec = importlib.util.spec_from_file_location("pettingzoo_sb3", EXAMPLE)
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    saved = tmp_path / "ppo.zip"
    # 512 SB3 timesteps = 128 game steps of 4 pursuers: two PPO updates of 64-step rollouts.
    assert example.main(["--timesteps", "512", "--n-steps", "64", "--batch-size", "64", "--max-steps", "30",
                         "--episodes", "2", "--save", str(saved)]) == 0
    assert saved.is_file()
    from stable_baselines3 import PPO

    model = PPO.load(saved, device="cpu")
    assert model.num_timesteps >= 512 and model.observation_space.shape == (50,)
    lines = capsys.readouterr().out.splitlines()
    assert [line.split(":")[0] for line in lines[-2:]] == ["episode 0", "episode 1"]
    assert all(any(word in line for word in ("timeout after 30 steps", "success", "collision"))
               for line in lines[-2:])
