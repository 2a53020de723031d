"""The PettingZoo env (pursuit.integrations): PettingZoo's own API and seed tests, TorchRL's
PettingZooWrapper round trip, the vectorised form against the TorchRL env, and the scripted
baselines scoring through it as through pursuit-eval, episode by episode."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

pytest.importorskip("pettingzoo")

from pursuit.env.keys import ACTION, OBS  # noqa: E402
from pursuit.evaluation.config import SuiteConfig  # noqa: E402
from pursuit.evaluation.evaluate import evaluate_suite, setting_env_config  # noqa: E402
from pursuit.evaluation.policies import scripted_source  # noqa: E402
from pursuit.integrations.pettingzoo import PursuitParallelEnv, scripted_policy  # noqa: E402
from pursuit.integrations.vector import IntegrationError, PursuitVecEnv, make_torchrl_env  # noqa: E402

TINY = {"map": "tiny", "stage": 1, "env": {"max_steps": 40}}


def test_pettingzoo_parallel_api_test():
    from pettingzoo.test import parallel_api_test

    env = PursuitParallelEnv(**TINY)
    parallel_api_test(env, num_cycles=60)
    assert env.observation_space("pursuer_0").shape == (50,)  # lite profile
    assert env.action_space("pursuer_0").low.tolist() == [-1.0] * 4
    assert env.state().shape == env.state_space.shape == (338,)
    assert np.abs(env.state()).sum() > 0  # computed, not left at zero


def test_pettingzoo_parallel_seed_test():
    from pettingzoo.test import parallel_seed_test

    parallel_seed_test(lambda: PursuitParallelEnv(**TINY, noise_sigma=0.05), num_cycles=40)


def test_seeds_give_the_same_episode_and_other_seeds_another():
    def first_steps(seed):
        env = PursuitParallelEnv(**TINY)
        obs, _ = env.reset(seed=seed)
        out = [obs["pursuer_0"]]
        for _ in range(3):
            out.append(env.step({a: np.full(4, 0.5, np.float32) for a in env.agents})[0]["pursuer_0"])
        return np.stack(out)

    np.testing.assert_array_equal(first_steps(3), first_steps(3))
    assert not np.array_equal(first_steps(3), first_steps(4))


def test_torchrl_pettingzoo_wrapper_round_trip_passes_check_env_specs():
    from torchrl.envs import PettingZooWrapper
    from torchrl.envs.utils import check_env_specs

    with warnings.catch_warnings():  # torchrl warns on any PettingZoo but the 1.24.3 it tests with
        warnings.simplefilter("ignore", UserWarning)
        wrapped = PettingZooWrapper(PursuitParallelEnv(**TINY), return_state=True, seed=0)
    check_env_specs(wrapped, seed=0)
    rollout = wrapped.rollout(5)
    assert rollout["pursuer", "observation"].shape == (5, 4, 50)
    assert rollout["next", "state"].shape == (5, 338)


def test_termination_and_truncation_kept_apart():
    env = PursuitParallelEnv(map="tiny", stage=1, env={"max_steps": 5})
    env.reset(seed=0)
    while env.agents:
        _, _, term, trunc, infos = env.step({a: np.zeros(4, np.float32) for a in env.agents})
    # Hovering in place for 5 steps is no capture and no crash: a time limit, truncated only.
    assert all(trunc.values()) and not any(term.values())
    assert infos["pursuer_0"]["timeout"] and infos["pursuer_0"]["episode_steps"] == 5
    with pytest.raises(IntegrationError, match="call reset"):
        env.step({a: np.zeros(4, np.float32) for a in env.possible_agents})


def test_reset_options_and_bad_input_are_one_line():
    env = PursuitParallelEnv(**TINY)
    env.reset(seed=0, options={"stage": 2})
    assert env.torchrl_env.base_env.gate_tau is None  # stage 2 has no gate; stage 3 would
    env.reset(options={"stage": 3})
    assert env.torchrl_env.base_env.gate_tau == pytest.approx(0.45)
    with pytest.raises(IntegrationError, match="only 'stage'"):
        env.reset(options={"map": "stage5"})
    with pytest.raises(IntegrationError, match="missing"):
        env.step({"pursuer_0": np.zeros(4, np.float32)})
    with pytest.raises(IntegrationError, match=r"unknown argument\(s\) \['maps'\]"):
        PursuitParallelEnv(maps="tiny")
    vec = PursuitVecEnv(2, **TINY)
    vec.reset(seed=0)
    with pytest.raises(IntegrationError, match=r"shape \(2, 4, 4\)"):
        vec.step(np.zeros((2, 4)))


def test_render_rgb_array_draws_the_agents():
    env = PursuitParallelEnv(**TINY, render_mode="rgb_array")
    env.reset(seed=0)
    image = env.render()
    assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[-1] == 3
    blue = (image == np.array([40, 90, 220], np.uint8)).all(-1)
    red = (image == np.array([220, 40, 40], np.uint8)).all(-1)
    assert blue.any() and red.any()
    assert PursuitParallelEnv(**TINY).render() is None


def test_vector_env_matches_the_torchrl_env_with_autoreset():
    """The numpy form steps the same TorchRL stack: same seed, same actions, the same arrays, and
    an ended sub-env restarts in the same call (its last observation in final_observation)."""
    options = {"map": "tiny", "stage": 1, "env": {"max_steps": 6}, "action_delay": 1}
    vec = PursuitVecEnv(3, **options)
    ref = make_torchrl_env(vec.options, 3)
    ref.set_seed(7)
    obs, _ = vec.reset(seed=7)
    td = ref.reset()
    np.testing.assert_array_equal(obs, td[OBS].numpy())
    generator = torch.Generator().manual_seed(0)
    ended = 0
    for _ in range(8):
        action = torch.rand(3, 4, 4, generator=generator) * 2 - 1
        obs, rewards, term, trunc, infos = vec.step(action.numpy())
        td, root = ref.step_and_maybe_reset(td.set(ACTION, action))
        np.testing.assert_array_equal(rewards, td["next", "agents", "reward"].squeeze(-1).numpy())
        np.testing.assert_array_equal(infos["final_observation"], td[("next", *OBS)].numpy())
        np.testing.assert_array_equal(obs, root[OBS].numpy())
        np.testing.assert_array_equal(trunc, td["next", "truncated"].squeeze(-1).numpy())
        ended += int((term | trunc).sum())
        td = root
    assert ended >= 3  # every sub-env passed its 6-step limit once: the autoreset ran


SCRIPTED = {"guidance": {"profile": "lite"}, "apf_pn": {"profile": "full", "env": {"guidance": "euclidean"}}}


@pytest.mark.parametrize(("name", "parameter", "value"), [
    ("guidance", "none", None), ("apf_pn", "none", None),
    ("apf_pn", "noise_sigma", 0.1),  # the delay is checked against the TorchRL env above
])
def test_scripted_baselines_score_through_the_wrapper_as_through_pursuit_eval(tmp_path, name, parameter,
                                                                              value):
    """One episode per pursuit-eval seed s plays on env seed 10_000 + s (seed_offset): the wrapper
    reset with that seed plays the same spawn, so the outcome, length and team return match
    episode by episode (at 100 steps on the tiny map, captures and time-outs)."""
    suite = OmegaConf.structured(SuiteConfig(
        name="paired", parameter=parameter, sweep=[value], episodes=1, seeds=[0, 1], stage=1, map="tiny",
        env={"max_steps": 100, "crash_terminates": True, "collision": "shield"}))
    source = scripted_source(name)
    summaries = evaluate_suite(source, suite, tmp_path, log=lambda _: None, compact=False)
    from pursuit.evaluation import metrics

    table = metrics.read_csv(tmp_path / "episodes.csv")
    setting_name = next(iter(summaries))
    from pursuit.evaluation.config import suite_settings

    setting = suite_settings(suite)[0]
    env_cfg = OmegaConf.to_container(setting_env_config(source.env_config, setting))
    env = PursuitParallelEnv(map=env_cfg.pop("map"), stage=env_cfg.pop("stage"), env=env_cfg,
                             profile=SCRIPTED[name]["profile"], noise_sigma=setting.noise_sigma,
                             action_delay=setting.action_delay)
    act = scripted_policy(name, env)
    for row, seed in enumerate(table["seed"]):
        obs, _ = env.reset(seed=10_000 + int(seed))
        steps, team_return = 0, 0.0
        while env.agents:
            obs, _, _, _, infos = env.step(act(obs))
            steps += 1
            team_return += infos["pursuer_0"]["team_reward"]
        outcome = infos["pursuer_0"]
        label = "success" if outcome["success"] else "collision" if outcome["collision"] else "timeout"
        assert (label, steps) == (table["outcome"][row], int(table["steps"][row])), (setting_name, seed)
        assert team_return == pytest.approx(float(table["return"][row]), rel=1e-9, abs=1e-9)
    assert len(set(table["return"].tolist())) == len(table["return"])  # distinct episodes, not one twice


def test_scripted_policy_refuses_the_wrong_profile():
    with pytest.raises(IntegrationError, match="profile='full'"):
        scripted_policy("apf_pn", PursuitParallelEnv(**TINY))
