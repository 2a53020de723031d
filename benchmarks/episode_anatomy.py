"""What the episodes of each outcome looked like: sightings, distance, coverage, per outcome.

    .venv/bin/python benchmarks/episode_anatomy.py guidance models/ours_lite_s0 [--episodes 200 --seed 100]

Plays the Stage-5 `main` game (greedy, lockstep: every sub-env one episode, spawns of evaluation seed
``--seed`` as `pursuit-eval seeds=[S]` draws them) and records, per episode, what an outcome rate
leaves out: whether any pursuer ever saw the evader and when first, the share of the episode in
which some pursuer saw it, the share spent lost (after a first sighting, no one seeing it), the
share with the nearest pursuer within 20 m, the nearest the team came, and the explored share of
the map at the end. Prints one row per outcome and method. A measurement, not a target: it says
which failure remains (e.g. a timeout with the evader seen and the map explored is a chase the
faster evader won, not a search that failed).
"""

from __future__ import annotations

import argparse

import torch
from hydra import compose, initialize_config_dir

from pursuit.config import CONF_DIR
from pursuit.evaluation.config import register_configs, suite_settings
from pursuit.evaluation.evaluate import make_eval_env, run_episodes, setting_env_config
from pursuit.evaluation.policies import policy_source

NEAR = 20.0  # m: "close" for the share column, 2.5 capture radii of Stage 5


def anatomy(spec: str, setting, episodes: int, seed: int, seed_offset: int = 10_000) -> dict:
    source = policy_source(spec)
    env_cfg = setting_env_config(source.env_config, setting)
    env = make_eval_env(source.config, env_cfg, setting, episodes)
    env.set_seed(seed_offset + seed)  # pursuit-eval's reseed of the env (no transform draws here)
    policy = source.make_policy(env, env_cfg)
    n = episodes
    first = torch.full((n,), -1)
    count = {k: torch.zeros(n) for k in ("seen", "lost", "near")}
    nearest = torch.full((n,), float("inf"))
    explored = torch.zeros(n)

    def record(t, env, rows, running, ended):  # run_episodes' per-step hook; lockstep, so rows = all
        s = env.base_env.state
        seen = s.visible.any(-1)
        first[rows] = torch.where(running & seen & (first[rows] < 0), t, first[rows])
        count["seen"][rows] += (running & seen).float()
        count["lost"][rows] += (running & ~seen & (first[rows] >= 0)).float()
        d = s.dist.masked_fill(~s.alive, float("inf")).amin(-1)
        nearest[rows] = torch.where(running, torch.minimum(nearest[rows], d), nearest[rows])
        count["near"][rows] += (running & (d < NEAR)).float()
        explored[rows] = torch.where(running, s.explored_ratio, explored[rows])

    out = run_episodes(env, policy, int(env_cfg.max_steps), on_step=record)
    env.close()
    steps = out["steps"]
    return {**{k: out[k] for k in ("success", "collision", "timeout")}, "first": first, "steps": steps,
            "nearest": nearest, "explored": explored, **{k: v / steps.clamp(min=1) for k, v in count.items()}}


def rows(method: str, a: dict[str, torch.Tensor]) -> list[str]:
    out = []
    for kind in ("success", "collision", "timeout"):
        m = a[kind]
        if not bool(m.any()):
            continue
        first = a["first"][m]
        ever = first >= 0
        first_median = f"{first[ever].float().median():.0f}" if bool(ever.any()) else "-"
        out.append(
            f"| {method} | {kind} | {int(m.sum())} ({m.float().mean():.3f}) | {ever.float().mean():.2f} | "
            f"{first_median} | {a['seen'][m].mean():.2f} | {a['lost'][m].mean():.2f} | "
            f"{a['near'][m].mean():.2f} | {a['nearest'][m].median():.1f} | {a['explored'][m].mean():.2f} | "
            f"{a['steps'][m].float().median():.0f} |"
        )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policies", nargs="+", help="a scripted baseline's name or a checkpoint path")
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--seed", type=int, default=100, help="evaluation seed (100 and up: development)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    register_configs()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        setting = suite_settings(compose("eval", overrides=["suite=main"]).suite)[0]
    print(f"Stage-5 main, {args.episodes} episodes, evaluation seed {args.seed}, greedy, lockstep")
    print("| method | outcome | episodes | ever seen | first sighting (median step) | seen share | "
          f"lost share | within {NEAR:.0f} m share | nearest (median, m) | explored | steps (median) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for spec in args.policies:
        for line in rows(spec, anatomy(spec, setting, args.episodes, args.seed)):
            print(line, flush=True)


if __name__ == "__main__":
    main()
