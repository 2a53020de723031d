"""`pursuit-eval`: run a policy on an evaluation suite (SPEC §9) and write its episode table and summaries.

    pursuit-eval checkpoint=outputs/train/.../checkpoints/last.pt suite=speed
    pursuit-eval baseline=apf_pn suite=main episodes=20 seeds=1

The episodes of one setting and seed run as parallel sub-environments (num_envs = episodes); each
sub-environment plays exactly one episode, its outcome taken on the step it first ends and ignored
afterwards. Outputs, in the run directory (docs/evaluation.md):

    eval_meta.json                       what was evaluated (checked on resume)
    settings/<setting>/seed_<s>.csv      episodes of one seed (resume unit)
    settings/<setting>/episodes.csv      all seeds of the setting
    settings/<setting>/summary.json      mean ± std over seeds and a bootstrap CI, per metric
    episodes.csv, summary.json           the whole suite
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.envs import EnvBase, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

from pursuit.env.keys import AGENT_INFO, REWARD
from pursuit.env.rng import env_generators, generator_owners
from pursuit.evaluation import metrics
from pursuit.evaluation.config import EvalConfigError, Setting, resolve_counts, suite_settings
from pursuit.evaluation.packing import apply_packing, can_pack, packed_setting, setting_values, split_outcome
from pursuit.evaluation.policies import PolicySource
from pursuit.evaluation.run_files import check_resume, read_json, write_json
from pursuit.training.builders import make_env
from pursuit.transforms import ActionDelay, ObservationNoise

EnvFactory = Callable[[DictConfig, Setting, int], EnvBase]


def setting_env_config(base: DictConfig, setting: Setting, overrides: dict | None = None) -> DictConfig:
    """The env of one setting: the policy's own env, the suite's protocol and sweep value on top, and the
    user's explicit `env.*` overrides last (they win, e.g. env.max_steps=300 for a quick run)."""
    cfg = OmegaConf.merge(base, setting.env_overrides)
    return OmegaConf.merge(cfg, {k: v for k, v in (overrides or {}).items() if v is not None})


def make_eval_env(
    config: DictConfig, env_cfg: DictConfig, setting: Setting, num_envs: int, device: str = "cpu"
) -> EnvBase:
    """The training env stack without the gate (`builders.make_env(training=False)`: observation mask,
    recurrent primer) plus the setting's perturbations."""
    cfg = config.copy()
    cfg.env = env_cfg
    return add_perturbations(make_env(cfg, num_envs, device, training=False), setting.noise_sigma,
                             setting.action_delay)


def add_perturbations(env: TransformedEnv, noise_sigma: float, action_delay: int) -> TransformedEnv:
    """``env`` with a setting's observation noise and action delay appended (none at 0)."""
    if noise_sigma > 0:
        env.append_transform(ObservationNoise(noise_sigma))
    if action_delay > 0:
        env.append_transform(ActionDelay(action_delay))
    return env


def reseed(env: EnvBase, seed: int) -> None:
    """Seed the env and restart every transform's own stream (the noise)."""
    env.set_seed(seed)
    if isinstance(env, TransformedEnv):
        for t in env.transform:
            if hasattr(t, "reseed"):
                t.reseed(seed)


def run_episodes(
    env: EnvBase, policy, max_steps: int, *, deterministic: bool = True, check_every: int = 16,
    rebuild: Callable[[int], EnvBase] | None = None, compact_at: float = 0.5, min_envs: int = 16,
    on_step: Callable[[int, EnvBase, torch.Tensor, torch.Tensor, torch.Tensor], None] | None = None,
) -> dict[str, torch.Tensor]:
    """One episode per sub-environment; per-env outcome tensors [E].

    ``on_step(t, env, rows, running, ended)``, when given, is called after every step, before the
    next observation becomes the current one: ``env`` is the env now playing (a compacted one
    holds fewer sub-envs), ``rows`` the outcome slot of each of its sub-envs, ``running`` which of
    them played this step and ``ended`` which ended on it. A measurement reads what an outcome
    leaves out there (benchmarks/episode_anatomy.py) without a copy of this loop.

    Every ``check_every`` steps, when at most ``compact_at`` of the sub-envs still play and more
    than ``min_envs`` do, and ``rebuild(n)`` is given (a fresh env of the same config with ``n``
    sub-envs), the running episodes move to a rebuilt env of just those (`compacted`), so a batch
    stops paying for the episodes that ended: a batch runs as long as its longest episode (up to
    the 3000-step limit) while most end near 1,000 steps. Each episode keeps its outcome slot; the
    caller's env is left as it is (not closed).
    """
    num_envs = env.batch_size[0]
    device = env.device
    zeros_b = torch.zeros(num_envs, dtype=torch.bool, device=device)
    finished = zeros_b.clone()
    flags = {k: zeros_b.clone() for k in metrics.RATE_METRICS}
    steps = torch.zeros(num_envs, dtype=torch.long, device=device)
    returns = torch.zeros(num_envs, dtype=torch.float64, device=device)
    kind = torch.zeros(num_envs, dtype=torch.long, device=device)  # index into COLLISION_KINDS
    rows = torch.arange(num_envs, device=device)  # the outcome slot of each sub-env of `env`
    has_team_reward = None
    exploration = ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM
    caller_env = env
    try:
        with torch.no_grad(), set_exploration_type(exploration):
            td = env.reset()
            for t in range(max_steps):
                td = env.step(policy(td))
                nxt = td["next"]
                n = len(rows)
                running = ~finished[rows]
                if has_team_reward is None:
                    has_team_reward = ("info", "team_reward") in nxt.keys(True)
                if has_team_reward:  # the env's mean over alive pursuers (SPEC §6)
                    team_reward = nxt["info", "team_reward"].reshape(n)
                else:
                    team_reward = nxt[REWARD].reshape(n, -1).mean(-1)
                returns[rows] += torch.where(running, team_reward.to(returns.dtype), 0.0)
                ended = nxt["done"].reshape(n) & running
                for k in flags:
                    flags[k][rows] = torch.where(ended, nxt["info", k].reshape(n).bool(), flags[k][rows])
                steps[rows] = torch.where(ended, t + 1, steps[rows])
                kind[rows] = torch.where(ended, _collision_kind(nxt, n), kind[rows])
                if on_step is not None:
                    on_step(t, env, rows, running, ended)
                finished[rows] |= ended
                td = env.step_mdp(td)
                if (t + 1) % check_every == 0:
                    live = ~finished[rows]
                    n_live = int(live.sum())
                    if n_live == 0:
                        break
                    if rebuild is not None and n_live <= compact_at * n and n_live > min_envs:
                        keep = live.nonzero().squeeze(-1)
                        smaller = compacted(env, keep, rebuild)
                        if env is not caller_env:
                            env.close()
                        env, td, rows = smaller, td[keep], rows[keep]
    finally:
        if env is not caller_env:
            env.close()
    if not bool(finished.all()):
        raise RuntimeError(f"{int((~finished).sum())} sub-environments did not end within {max_steps} steps")
    return {**flags, "steps": steps, "return": returns, "collision_kind": kind}


def compacted(env: TransformedEnv, keep: torch.Tensor, rebuild: Callable[[int], EnvBase]) -> TransformedEnv:
    """A rebuilt env holding the episodes of sub-envs ``keep`` of ``env``, continuing them: the base
    env's game state, each transform's per-env buffers (``per_env_buffers``) and every random
    generator's state. What a transform computes from its config (channel indices) comes with the
    rebuild. The random draws after this point differ from an uncompacted run's (they are drawn
    for fewer sub-envs), so a compacted evaluation is another sample of the same episodes'
    distribution, reproducible from its seed."""
    smaller = rebuild(len(keep))
    state = env.base_env.episode_state()
    smaller.base_env.load_episode_state({
        "game": {k: v[keep] for k, v in state["game"].items()},
        "last_obs": state["last_obs"][keep], "last_critic_state": state["last_critic_state"][keep],
    })
    params = env.base_env.sub_env_params  # a packed sweep's per-sub-env speed or yaw cap
    if params:
        smaller.base_env.set_sub_env_params(**{k: v[keep] for k, v in params.items()})
    for old, new in zip(env.transform, smaller.transform, strict=True):
        for name in getattr(old, "per_env_buffers", ()):
            value = getattr(old, name)
            setattr(new, name, None if value is None else value[keep])
    fresh = env_generators(smaller)
    owners = generator_owners(smaller)
    for path, generator in env_generators(env).items():
        owner_name, attr = path.split(".")  # "<owner>.<attribute>", as env_generators names them
        owner = owners[owner_name]
        if path not in fresh:  # created lazily on first use (ObservationNoise)
            vars(owner)[attr] = torch.Generator(device=generator.device)
        vars(owner)[attr].set_state(generator.get_state())
    return smaller


# What ended a collision episode; several on one step are labelled by the first in this order.
COLLISION_KINDS = ("", "obstacle", "team", "shield")


def _collision_kind(step_td, num_envs: int) -> torch.Tensor:
    """long [E]: 1 obstacle hit, 2 teammate hit, 3 shield trigger on this step (any pursuer), else 0
    (also for an env that reports no such flags)."""
    kind = torch.zeros(num_envs, dtype=torch.long, device=step_td.device)
    for code in (3, 2, 1):  # the first kind in COLLISION_KINDS wins: written last
        flag = step_td.get((*AGENT_INFO, ("obstacle_hit", "team_hit", "shield")[code - 1]), None)
        if flag is not None:
            kind = torch.where(flag.reshape(num_envs, -1).any(-1), code, kind)
    return kind


def episode_table(
    outcome: dict[str, torch.Tensor], *, method: str, suite: str, setting: Setting, seed: int, dt: float
) -> metrics.EpisodeTable:
    o = {k: v.cpu().numpy() for k, v in outcome.items()}
    n = len(o["steps"])
    label = np.where(o["success"], "success", np.where(o["collision"], "collision", "timeout"))
    return metrics.make_table({
        "method": [method] * n, "suite": [suite] * n, "setting": [setting.name] * n,
        "value": ["" if setting.value is None else str(setting.value)] * n,
        "seed": [seed] * n, "episode": np.arange(n), "outcome": label,
        **{k: o[k] for k in metrics.RATE_METRICS},
        "steps": o["steps"], "return": o["return"],
        "time_to_capture": np.where(o["success"], o["steps"] * dt, np.nan),
        # obstacle / team / shield for a collision, empty otherwise (an extra column of the table)
        "collision_kind": np.where(o["collision"], np.asarray(COLLISION_KINDS)[o["collision_kind"]], ""),
    })  # fmt: skip


def evaluate_suite(
    source: PolicySource,
    suite,
    out_dir: str | Path,
    *,
    episodes=None,
    seeds=None,
    env_overrides: dict | None = None,
    env_factory: EnvFactory | None = None,
    deterministic: bool = True,
    device: str = "cpu",
    seed_offset: int = 10_000,
    stats: dict | None = None,
    tracker=None,
    log: Callable[[str], None] = print,
    compact: bool = True,
    pack: bool | None = None,
) -> dict[str, dict]:
    """Evaluate `source` on every setting of `suite`; skip settings already written in `out_dir`.

    `pack`: play the settings of a sweep side by side in one batch (`pursuit.evaluation.packing`); None
    packs when this function builds the envs itself (no `env_factory`), whose envs take per-sub-env
    values. `tracker`, when given, has `log_setting(name, summary, table)` (see
    `pursuit.evaluation.tracker.Tracker`).
    """
    num_episodes, seed_list = resolve_counts(suite, episodes, seeds, seed_offset)
    if suite.profile is not None and suite.profile != source.profile:
        raise EvalConfigError(
            f"suite {suite.name!r} requires observation profile {suite.profile!r} but {source.method} reads "
            f"{source.profile!r}; evaluate a {suite.profile} checkpoint or drop suite.profile"
        )
    settings = suite_settings(suite)
    out_dir = Path(out_dir)
    stats = dict(stats or {})
    pack = (env_factory is None) if pack is None else bool(pack)
    pack = pack and can_pack(suite.parameter, settings, env_overrides)
    meta = {
        "method": source.method, "suite": suite.name, "parameter": suite.parameter,
        "stage": int(suite.stage), "map": str(suite.map),
        "settings": [s.name for s in settings], "episodes": num_episodes, "seeds": seed_list,
        "deterministic": deterministic, "seed_offset": seed_offset, "profile": source.profile,
        "env_overrides": {k: v for k, v in (env_overrides or {}).items() if v is not None},
        "source": source.meta, "packed": pack,
    }  # fmt: skip
    check_resume(out_dir, meta)
    if env_factory is None:

        def env_factory(env_cfg, setting, n):
            return make_eval_env(source.config, env_cfg, setting, n, device=device)

    run = SuiteRun(source, suite, out_dir, num_episodes, env_overrides, env_factory, deterministic,
                   seed_offset, compact, log)
    if pack:  # every seed's missing settings in one batch; the loop below then reads their files
        for seed in seed_list:
            run.packed_run([s for s in settings if run.missing(s, seed)], seed)
    summaries: dict[str, dict] = {}
    tables = []
    for setting in settings:
        table, summary = run.finished_setting(setting)
        if table is None:
            table = metrics.concat_tables(run.per_setting(setting, seed_list))
            summary = run.setting_done(setting, table, stats, tracker)
        tables.append(table)
        summaries[setting.name] = summary
    metrics.write_csv(metrics.concat_tables(tables), out_dir / "episodes.csv")
    write_json({"meta": meta, "settings": summaries}, out_dir / "summary.json")
    return summaries


@dataclass
class SuiteRun:
    """One `evaluate_suite` call's phases: a packed run of a seed's missing settings, a setting's
    seeds one batch each, and a setting done (its table, summary and tracker row). Every file a
    phase writes is one a later call of the same evaluation skips."""

    source: PolicySource
    suite: object
    out_dir: Path
    num_episodes: int
    env_overrides: dict | None
    env_factory: EnvFactory
    deterministic: bool
    seed_offset: int
    compact: bool
    log: Callable[[str], None]

    def setting_dir(self, setting) -> Path:
        return self.out_dir / "settings" / setting.name

    def play(self, env, policy, env_cfg, setting, seed):
        """One batch of episodes of `seed`: (outcome, seconds)."""
        reseed(env, self.seed_offset + seed)
        # Compaction rebuilds the env, so it needs one whose running episodes it can move.
        rebuild = None
        if self.compact and hasattr(getattr(env, "base_env", None), "episode_state"):
            def rebuild(n):
                return self.env_factory(env_cfg, setting, n)
        start = time.perf_counter()
        outcome = run_episodes(env, policy, int(env_cfg.max_steps), deterministic=self.deterministic,
                               rebuild=rebuild)
        return outcome, time.perf_counter() - start

    def write_seed(self, outcome, setting, seed, elapsed, dt, note=""):  # write_csv makes the folder
        table = episode_table(
            outcome, method=self.source.method, suite=self.suite.name, setting=setting, seed=seed, dt=dt
        )
        metrics.write_csv(table, self.setting_dir(setting) / f"seed_{seed}.csv")
        self.log(
            f"[{setting.name}] seed {seed}: success {table['success'].mean():.3f}, collision "
            f"{table['collision'].mean():.3f}, {len(table['seed']) / elapsed:.1f} episodes/s{note}"
        )
        return table

    def missing(self, setting, seed) -> bool:
        d = self.setting_dir(setting)
        done = (d / "episodes.csv").is_file() and (d / "summary.json").is_file()
        return not done and not (d / f"seed_{seed}.csv").is_file()

    def packed_run(self, todo: list, seed: int) -> None:
        """The settings ``todo`` of one seed side by side in one batch (two at least), each written
        as its own seed file (`pursuit.evaluation.packing`)."""
        if len(todo) < 2:
            return
        base, overrides, num_episodes = self.source.env_config, self.env_overrides, self.num_episodes
        packed = packed_setting(todo)
        cfgs = [setting_env_config(base, s, overrides) for s in todo]
        packed_cfg = setting_env_config(base, packed, overrides)
        env = self.env_factory(packed_cfg, packed, len(todo) * num_episodes)
        try:
            apply_packing(env, self.suite.parameter, setting_values(self.suite.parameter, todo, cfgs),
                          num_episodes)
            policy = self.source.make_policy(env, packed_cfg)
            outcome, elapsed = self.play(env, policy, packed_cfg, packed, seed)
        finally:
            env.close()
        parts = split_outcome(outcome, len(todo), num_episodes)
        for setting, cfg, part in zip(todo, cfgs, parts, strict=True):
            note = f" (packed with {len(todo) - 1} more)"
            self.write_seed(part, setting, seed, elapsed / len(todo), float(cfg.dt), note=note)

    def finished_setting(self, setting):
        """(table, summary) of a setting an earlier call finished, or (None, None)."""
        d = self.setting_dir(setting)
        if (d / "episodes.csv").is_file() and (d / "summary.json").is_file():
            self.log(f"[{setting.name}] already evaluated, skipped")
            summary = read_json(d / "summary.json", f"delete {d} to evaluate that setting again")
            return metrics.read_csv(d / "episodes.csv"), summary
        return None, None

    def per_setting(self, setting, seed_list) -> list:
        """Each seed's table of one setting: read when written, else played on one env per
        setting, reseeded for each seed."""
        env_cfg = setting_env_config(self.source.env_config, setting, self.env_overrides)
        env = None
        seed_tables = []
        for seed in seed_list:
            seed_file = self.setting_dir(setting) / f"seed_{seed}.csv"
            if seed_file.is_file():
                seed_tables.append(metrics.read_csv(seed_file))
                continue
            if env is None:
                env = self.env_factory(env_cfg, setting, self.num_episodes)
                policy = self.source.make_policy(env, env_cfg)
            outcome, elapsed = self.play(env, policy, env_cfg, setting, seed)
            seed_tables.append(self.write_seed(outcome, setting, seed, elapsed, float(env_cfg.dt)))
        if env is not None:
            env.close()
        return seed_tables

    def setting_done(self, setting, table, stats: dict, tracker) -> dict:
        """A setting's episode table and summary written, and logged to ``tracker``; its summary."""
        summary = metrics.summarise(table, **stats)
        summary.update(setting=setting.name, value=setting.value, method=self.source.method,
                       suite=self.suite.name)
        metrics.write_csv(table, self.setting_dir(setting) / "episodes.csv")
        write_json(summary, self.setting_dir(setting) / "summary.json")
        if tracker is not None:
            tracker.log_setting(setting.name, summary, table)
        return summary
