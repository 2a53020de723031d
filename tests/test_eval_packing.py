"""Packing the settings of a sweep into one batch (pursuit.evaluation.packing): each setting's episodes must
be the ones it plays alone, and the per-sub-env parameters must act as the config's would."""

from __future__ import annotations

import pytest
import torch
from omegaconf import OmegaConf
from test_evaluate import compose_eval  # tests/ is on sys.path (pytest's rootdir)

from pursuit.env.config import EnvConfigError
from pursuit.evaluation import metrics
from pursuit.evaluation.evaluate import evaluate_suite
from pursuit.evaluation.policies import scripted_source
from pursuit.transforms import ActionDelay, ObservationNoise
from pursuit.transforms._channels import TransformConfigError

# Nothing random after the reset (the geodesic evader, greedy APF+PN), so a setting's episodes are a
# function of its spawns and its value: packed and alone must agree episode for episode.
TINY = {"map": "tiny", "stage": 1, "max_steps": 160, "evader_policy": "geodesic"}


# A game parameter and a transform buffer; the yaw cap takes the speed's path (and is checked against
# the config's below), the noise sigma the delay's (and is checked against a lone transform below).
@pytest.mark.parametrize("suite, sweep", [("speed", "[2.0,4.0,6.0]"), ("delay", "[0,1,3]")])
def test_a_packed_sweep_plays_each_setting_as_it_plays_alone(tmp_path, monkeypatch, suite, sweep):
    import pursuit.evaluation.evaluate as evaluate

    moves = []  # the packed batch is compacted (> 16 sub-envs live at half), each one alone is not

    def counted(env, keep, rebuild):
        moves.append(len(keep))
        return compacted(env, keep, rebuild)

    compacted = evaluate.compacted
    monkeypatch.setattr(evaluate, "compacted", counted)
    cfg = compose_eval(f"suite={suite}", f"suite.sweep={sweep}")
    tables, logs = {}, []
    for pack in (False, True):
        out = tmp_path / f"pack_{pack}"
        evaluate_suite(
            scripted_source("apf_pn"), cfg.suite, out, episodes=24, seeds=[1], env_overrides=TINY,
            pack=pack, stats={"n_boot": 20}, log=logs.append,
        )  # fmt: skip
        tables[pack] = metrics.read_csv(out / "episodes.csv")
    alone, packed = tables[False], tables[True]
    for column in ("setting", "outcome", "steps", "return"):
        assert (alone[column] == packed[column]).all(), column
    assert sum("packed with" in line for line in logs) == len(cfg.suite.sweep)
    assert moves, "the packed batch was never compacted: the per-sub-env values' move is untested"
    # The sweep must matter, or the comparison above proves nothing.
    by_setting = {s: alone["steps"][alone["setting"] == s].tolist() for s in set(alone["setting"].tolist())}
    assert len({tuple(v) for v in by_setting.values()}) > 1, by_setting


def test_packed_noise_rows_at_zero_are_untouched_and_others_match_a_lone_transform():
    obs = torch.randn(6, 4, 83)
    alone = ObservationNoise(0.2, seed=5)
    packed = ObservationNoise(0.2, seed=5)
    packed.set_sub_env_sigma(torch.tensor([0.0, 0.2, 0.0, 0.2, 0.0, 0.2]))
    a, b = alone._apply_transform(obs.clone()), packed._apply_transform(obs.clone())
    assert torch.equal(b[0::2], obs[0::2])
    assert torch.equal(b[1::2], a[1::2]) and not torch.equal(a[1::2], obs[1::2])
    with pytest.raises(TransformConfigError, match=r"in \[0, 0.2\]"):
        packed.set_sub_env_sigma(torch.tensor([0.3]))
    with pytest.raises(TransformConfigError, match="set_sub_env_sigma again"):
        packed._apply_transform(torch.randn(2, 4, 83))


def test_packed_delays_apply_what_each_row_chose_d_steps_earlier():
    from tensordict import TensorDict

    delays = torch.tensor([0, 1, 2, 3])
    t = ActionDelay(3)
    t.set_sub_env_delay(delays)
    chosen = [torch.full((4, 2, 4), float(i + 1)) for i in range(7)]
    for i, action in enumerate(chosen):
        td = t._inv_call(TensorDict({("agents", "action"): action.clone()}, batch_size=[4]))
        applied = td["agents", "action"][:, 0, 0]
        expected = [float(i + 1 - d) if i >= d else 0.0 for d in delays.tolist()]
        assert applied.tolist() == expected, (i, applied.tolist())
    with pytest.raises(TransformConfigError, match=r"in 0..3"):
        t.set_sub_env_delay(torch.tensor([4]))


def test_per_sub_env_game_parameters_act_as_the_config_does():
    from pursuit.env import PursuitEnv

    def rollout(env):
        env.set_seed(0)
        actions = torch.rand(20, 3, 4, 4, generator=torch.Generator().manual_seed(1)) * 2 - 1
        td = env.reset()
        positions = []
        for a in actions:
            td["agents", "action"] = a
            td = env.step_mdp(env.step(td))
            state = env.render_state()
            positions.append(torch.cat([state["evader_pos"], state["pursuer_yaw"]], -1))
        return torch.stack(positions), td["agents", "observation"]

    base = OmegaConf.create({**TINY, "evader_policy": "random"})
    slow = OmegaConf.merge(base, {"evader_speed": 3.0, "yaw_rate_max": 0.4})
    want_pos, want_obs = rollout(PursuitEnv(slow, 3))
    env = PursuitEnv(OmegaConf.merge(base, {"evader_speed": 6.0}), 3)
    env.set_sub_env_params(evader_speed=torch.full((3,), 3.0), yaw_rate_max=torch.full((3,), 0.4))
    got_pos, got_obs = rollout(env)
    assert torch.equal(got_pos, want_pos) and torch.equal(got_obs, want_obs)
    with pytest.raises(EnvConfigError, match=r"needs shape \(3,\)"):
        env.set_sub_env_params(evader_speed=torch.ones(2))
    with pytest.raises(EnvConfigError, match="no per-sub-env game parameter"):
        env.set_sub_env_params(capture_radius=torch.ones(3))
