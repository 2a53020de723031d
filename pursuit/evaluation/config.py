"""Structured schema of the `pursuit-eval` Hydra app and of its `suite` group (SPEC §9).

A suite is data: a base environment (map, stage), one swept parameter with its values, an episode
count per setting per seed, and the seeds. `suite_settings` expands it into `Setting`s, each the
environment overrides and the perturbation transforms of one point of the sweep.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

from pursuit.env.config import EnvConfig
from pursuit.errors import PursuitError
from pursuit.names import plain_name


class EvalConfigError(PursuitError):
    """The evaluation was asked for something it cannot do (bad suite, counts, profile, checkpoint)."""


# Swept parameter -> where it acts. Env fields change the game; the rest are transforms on top.
SWEEP_PARAMETERS: dict[str, str] = {
    "none": "nothing (nominal)",
    "evader_speed": "env.evader_speed (m/s)",
    "yaw_rate_max": "env.yaw_rate_max, the yaw-rate cap (rad/s)",
    "map": "env.map (a zero-shot map name)",
    "noise_sigma": "ObservationNoise sigma on the normalised continuous channels",
    "action_delay": "ActionDelay steps",
    "evader_policy": "env.evader_policy, the evader's behaviour (repulsive | geodesic | random)",
}
_ENV_PARAMETERS = ("evader_speed", "yaw_rate_max", "map", "evader_policy")
_NAMED_PARAMETERS = ("map", "evader_policy")  # swept by name; the others are numbers
SUITES = ("main", "speed", "yaw", "noise", "delay", "zeroshot", "evader")


@dataclass
class SuiteConfig:
    name: str = MISSING
    description: str = ""
    parameter: str = "none"  # a key of SWEEP_PARAMETERS
    label: str = ""  # axis label of the sweep plot
    sweep: list[Any] = field(default_factory=lambda: [None])
    episodes: int = 200  # per setting per seed
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    stage: int = 5
    map: str = "stage5"
    # The protocol's game, over the policy's own env config: a checkpoint trained with a shorter
    # episode or a fixed evader speed is still evaluated on SPEC's game.
    env: dict[str, Any] = field(default_factory=dict)
    profile: str | None = None  # observation profile the suite requires; None accepts the policy's own


@dataclass
class TrackerConfig:
    backend: str = "wandb"  # wandb | csv | tensorboard | none
    project: str = "pursuit"
    offline: bool = True
    job_type: str = "eval"


@dataclass
class StatsConfig:
    n_boot: int = 2000
    confidence: float = 0.95
    ci: str = "stratified"  # stratified | hierarchical (see pursuit.evaluation.metrics)
    std_ddof: int = 0
    rng_seed: int = 0


# Every EnvConfig field, all optional: only the ones a user sets override the checkpoint's env.
EnvOverrides = dataclasses.make_dataclass(
    "EnvOverrides", [(f.name, Any, None) for f in dataclasses.fields(EnvConfig)]
)


@dataclass
class EvalBaselineConfig:
    """Filled by `baseline=NAME` (conf/baseline/NAME.yaml); only scripted ones run without a checkpoint."""

    name: str | None = None
    profile: str | None = None
    blocks: list[str] | None = None
    # guidance only: the prior's yaw gain (model.prior_yaw_gain); None keeps the config's, 0 (the
    # held heading); 2, with prior_brake false, is GUIDANCE as it was until 2026-12-21 (docs/evaluation.md).
    prior_yaw_gain: float | None = None
    # guidance only: the prior's braking (model.prior_brake); None keeps the config's (on), false is
    # GUIDANCE as it was until 2026-12-22 (docs/planner.md, "Braking").
    prior_brake: bool | None = None


@dataclass
class EvalAppConfig:
    suite: SuiteConfig = MISSING
    checkpoint: str | None = None  # a training checkpoint; or give `baseline`
    baseline: EvalBaselineConfig = field(default_factory=EvalBaselineConfig)  # baseline=apf_pn
    method: str | None = None  # the name in tables and plots; default from the checkpoint or baseline
    episodes: int | None = None  # overrides suite.episodes
    seeds: Any = None  # overrides suite.seeds: a count n (seeds 0..n-1) or a list
    deterministic: bool = True  # the policy's distribution mode; false samples actions
    device: str = "cpu"
    threads: int = 1  # torch intra-op threads; 0 keeps torch's default (PursuitEnv warns above 1 on CPU)
    seed_offset: int = 10_000  # env seed = seed_offset + seed, away from the training seeds
    # Move the running episodes to a smaller env once half the batch has ended (evaluate.compacted):
    # the same episodes' distribution at a fraction of the steps; false steps the whole batch
    # until its longest episode ends.
    compact: bool = True
    # Play the settings of a speed, yaw, noise or delay sweep side by side in one batch
    # (pursuit.evaluation.packing): the 3,000-step tail paid once per sweep, not once per setting; every
    # setting starts from the same episodes. false runs one setting at a time.
    pack: bool = True
    env: Any = field(default_factory=EnvOverrides)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    stats: StatsConfig = field(default_factory=StatsConfig)


def register_configs() -> None:
    ConfigStore.instance().store(name="pursuit_eval_schema", node=EvalAppConfig)


@dataclass(frozen=True)
class Setting:
    name: str  # unique in the suite, e.g. "evader_speed=7.5"
    value: Any  # the swept value (None for the nominal setting)
    env_overrides: dict
    noise_sigma: float = 0.0
    action_delay: int = 0


def check_suite(suite) -> None:
    if suite.parameter not in SWEEP_PARAMETERS:
        raise EvalConfigError(
            f"suite {suite.name!r}: unknown parameter {suite.parameter!r}; "
            f"use one of {list(SWEEP_PARAMETERS)}"
        )
    if len(suite.sweep) == 0:
        raise EvalConfigError(f"suite {suite.name!r} has an empty sweep; give at least one value")
    if len(set(map(str, suite.sweep))) != len(suite.sweep):
        raise EvalConfigError(f"suite {suite.name!r} repeats a value in {list(suite.sweep)}")


def suite_settings(suite) -> list[Setting]:
    """The settings of a suite, in sweep order."""
    check_suite(suite)
    base = {**suite.env, "map": suite.map, "stage": int(suite.stage)}
    settings = []
    for value in suite.sweep:
        env = dict(base)
        noise, delay = 0.0, 0
        if suite.parameter == "none":
            name = "nominal"
        else:
            name = f"{suite.parameter}={value}"
            if suite.parameter in _ENV_PARAMETERS:
                env[suite.parameter] = (
                    str(value) if suite.parameter in _NAMED_PARAMETERS else float(value)
                )
            elif suite.parameter == "noise_sigma":
                noise = float(value)
            else:
                delay = int(value)
                if delay != value or delay < 0:
                    raise EvalConfigError(
                        f"suite {suite.name!r}: action delays must be integers >= 0, got {value}"
                    )
        plain_name(name, "setting")  # its results go to <run>/settings/<name>
        settings.append(Setting(name, value, env, noise, delay))
    return settings


MAX_EPISODES = 65_536


MAX_SEED = 2**32 - 1  # numpy's seeds are 32-bit; an env seed is seed_offset + seed
MAX_SEEDS = 10_000  # evaluation seeds of one run
MAX_N_BOOT = 100_000  # the bootstrap draws [n_boot, episodes] indices: 100,000 x 600 episodes is 0.5 GB


def check_seed(value, key: str) -> int:
    """``value`` as an int in [0, MAX_SEED], else one `EvalConfigError` line naming ``key``."""
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= MAX_SEED:
        raise EvalConfigError(f"{key}={value!r} is out of range: a seed is an integer from 0 to {MAX_SEED} "
                              f"(numpy's seeds are 32-bit); e.g. {key}=0")
    return value


def check_stats(n_boot, confidence, ci="stratified", ddof=0, rng_seed=0, prefix="stats.") -> None:
    """The bootstrap's settings, each refused in one line outside its range: with no resample
    (``n_boot`` <= 0) every CI was null without a word, and a confidence outside (0, 1) has no
    quantile."""
    if isinstance(n_boot, bool) or not isinstance(n_boot, int) or not 1 <= n_boot <= MAX_N_BOOT:
        raise EvalConfigError(f"{prefix}n_boot={n_boot!r} must be 1 to {MAX_N_BOOT} bootstrap resamples "
                              f"(with none there is no confidence interval); e.g. {prefix}n_boot=2000")
    if not isinstance(confidence, int | float) or not 0.0 < confidence < 1.0:
        raise EvalConfigError(f"{prefix}confidence={confidence!r} must lie in (0, 1), the interval's "
                              f"coverage; e.g. {prefix}confidence=0.95")
    if ci not in ("stratified", "hierarchical"):
        raise EvalConfigError(f"{prefix}ci={ci!r} is not one of stratified, hierarchical")
    if not isinstance(ddof, int) or ddof < 0:
        raise EvalConfigError(f"{prefix}std_ddof={ddof!r} must be an integer >= 0 (0: the population std)")
    check_seed(rng_seed, f"{prefix}rng_seed")


def _seed_list(values, key: str) -> list[int]:
    """A list of seeds as ints; a value that is not an integer is one line (``seeds=[a]``)."""
    out = []
    for value in values:
        if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
            raise EvalConfigError(f"{key} holds {value!r}, not an integer seed; e.g. {key}=[0,1,2]")
        try:
            out.append(int(value))
        except (TypeError, ValueError):
            raise EvalConfigError(f"{key} holds {value!r}, not an integer seed; e.g. {key}=[0,1,2]") from None
    return out


def resolve_counts(suite, episodes=None, seeds=None, seed_offset: int = 0) -> tuple[int, list[int]]:
    """Episodes per setting per seed and the seed list, after the command-line overrides; every env
    seed (``seed_offset`` + seed) is one numpy accepts."""
    try:
        n = int(suite.episodes if episodes is None else episodes)
    except (TypeError, ValueError):
        raise EvalConfigError(f"episodes={episodes!r} is not a count; e.g. episodes=20") from None
    if n <= 0:
        raise EvalConfigError(f"episodes must be a positive count, got {n}; e.g. episodes=20")
    if n > MAX_EPISODES:
        # The episodes of a setting and seed run as parallel sub-environments (num_envs = episodes).
        raise EvalConfigError(
            f"episodes={n} is out of range: it must be <= {MAX_EPISODES} (they run as parallel "
            f"sub-environments, and SPEC §10 sizes the state for {MAX_EPISODES} in 1 GiB); give more "
            f"seeds instead, e.g. episodes=500 seeds=10"
        )
    if seeds is None:
        seed_list = _seed_list(suite.seeds, "suite.seeds")
    elif isinstance(seeds, int) and not isinstance(seeds, bool):
        if seeds <= 0:
            raise EvalConfigError(
                f"seeds={seeds} must be a positive count (seeds 0..n-1) or a list (seeds=[0,1,2])"
            )
        if seeds > MAX_SEEDS:  # each seed is a batch of its own: more are hours, not a larger batch
            raise EvalConfigError(f"seeds={seeds} is out of range: at most {MAX_SEEDS} seeds; give more "
                                  f"episodes a seed instead, e.g. episodes=500 seeds=10")
        seed_list = list(range(seeds))
    elif isinstance(seeds, str | float) or not hasattr(seeds, "__iter__"):
        raise EvalConfigError(f"seeds={seeds!r} is not a count or a list; e.g. seeds=3 or seeds=[0,1,2]")
    else:
        seed_list = _seed_list(seeds, "seeds")
    if any(s < 0 for s in seed_list):
        raise EvalConfigError(f"seeds {seed_list} must be >= 0 (evaluation seeds count from 0)")
    if not seed_list:
        raise EvalConfigError("seeds is empty; give a count (seeds=3) or a list (seeds=[0,1,2])")
    if len(set(seed_list)) != len(seed_list):
        raise EvalConfigError(f"seeds repeat in {seed_list}; each seed must be distinct")
    check_seed(seed_offset, "seed_offset")
    if seed_offset + max(seed_list) > MAX_SEED:
        raise EvalConfigError(f"seed_offset={seed_offset} + seed {max(seed_list)} is out of range: an env "
                              f"seed must be <= {MAX_SEED} (numpy's seeds are 32-bit); lower either")
    return n, seed_list
