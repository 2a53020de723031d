"""How far a trained residual actor departs from its prior: greedy actions against GUIDANCE's.

    .venv/bin/python benchmarks/residual_size.py models/ours_lite_s0 [models/... ...] [--envs 64 --steps 400]

The learned baselines of ``+experiment=paper_cpu`` are residual actors: their mean is the guidance
prior's command plus the network's residual (docs/training.md, "Residual actor"). On the Stage-5 `main`
game, with the trained policy's greedy actions driving, this records at every live step the
policy's action and the one GUIDANCE (``pursuit.baselines.guidance``) takes on the same observation,
and prints, per action component (v_x, v_y, v_z, yaw rate, in the [-1, 1] action scale), the mean
absolute difference and the share of steps where it exceeds 0.25 (an eighth of the range). A
policy that is its prior prints zeros. A measurement, not a target.
"""

from __future__ import annotations

import argparse

import torch
from hydra import compose, initialize_config_dir
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from pursuit.baselines.guidance import make_guidance_policy
from pursuit.config import CONF_DIR, observation_blocks
from pursuit.env.keys import ACTION, AGENT_INFO, OBS
from pursuit.evaluation.config import register_configs, suite_settings
from pursuit.evaluation.evaluate import make_eval_env, setting_env_config
from pursuit.evaluation.policies import checkpoint_source

COMPONENTS = ("v_x", "v_y", "v_z", "yaw")


def residual_size(path: str, setting, envs: int, steps: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    source = checkpoint_source(path)
    env_cfg = setting_env_config(source.config.env, setting)
    env = make_eval_env(source.config, env_cfg, setting, envs)
    env.set_seed(seed)
    policy = source.make_policy(env, env_cfg)
    prior = make_guidance_policy(env_cfg, observation_blocks(source.config), source.config.model)
    # A pre_tanh actor's prior flew 0.95 of the command (models.GuidancePrior.saturation).
    scale = 0.95 if source.config.model.prior_form == "pre_tanh" else 1.0
    diffs = []
    td = env.reset()
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(steps):
            td = policy(td)
            guided = prior(TensorDict({OBS: td[OBS]}, batch_size=td.batch_size))[ACTION] * scale
            alive = td[AGENT_INFO + ("alive",)].squeeze(-1)  # the env writes it every step
            # The action form's greedy action is an unclipped mean; the env flies its clip.
            diffs.append((td[ACTION].clamp(-1.0, 1.0) - guided).abs()[alive])
            td = env.step_and_maybe_reset(td)[1]
    d = torch.cat(diffs)
    return d.mean(0), (d > 0.25).float().mean(0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoints", nargs="+")
    parser.add_argument("--envs", type=int, default=64)
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--seed", type=int, default=10000)
    args = parser.parse_args()
    torch.set_num_threads(1)
    register_configs()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        setting = suite_settings(compose("eval", overrides=["suite=main"]).suite)[0]
    print(f"{'checkpoint':<28}" + "".join(f"  |d {c}| (>0.25)" for c in COMPONENTS))
    for path in args.checkpoints:
        mean, share = residual_size(path, setting, args.envs, args.steps, args.seed)
        cells = (f"  {m:.3f} ({s:.2f})    " for m, s in zip(mean.tolist(), share.tolist()))
        print(f"{path:<28}" + "".join(cells))


if __name__ == "__main__":
    main()
