"""Structured schemas of the Hydra config, registered with Hydra's ConfigStore.

The yaml files under ``conf/`` pick values; these dataclasses fix the keys and their types, so a
typo'd key or a wrongly typed value fails when Hydra composes the config. ``validate`` then checks
what types cannot (ranges and choices) and raises :class:`ConfigError`, a one-line message.

The ``env`` node is :class:`pursuit.env.config.EnvConfig`, imported rather than copied, so the env
and the trainer share one set of defaults.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

from pursuit import choices
from pursuit.baselines.registry import SCRIPTED
from pursuit.env.config import STAGES, EnvConfig
from pursuit.env.layout import BLOCKS, PROFILES
from pursuit.errors import PursuitError


def _conf_dir() -> Path:
    """The Hydra config folder: `conf/` beside the package in a clone or an editable install, and
    `pursuit/conf/` inside an installed wheel (pyproject maps the top-level conf/ there)."""
    here = Path(__file__).resolve().parent
    for candidate in (here / "conf", here.parent / "conf"):
        if (candidate / "config.yaml").is_file():
            return candidate
    return here.parent / "conf"


CONF_DIR = _conf_dir()  # the one definition; apps, launchers and tests import it


class ConfigError(PursuitError):
    """A config value that is well typed but not allowed; the message names the key and the fix."""


# Baselines whose conf/baseline file exists for pursuit-eval, with no learned part (SPEC §8).
SCRIPTED_BASELINES = tuple(SCRIPTED)  # pursuit.baselines.registry: nothing to train


@dataclass
class BaselineConfig:
    """What makes a baseline a baseline (SPEC §8). Guidance and credit live in ``env``; the learner
    is the ``algorithm`` group. A baseline yaml sets all of these together."""

    name: str = MISSING  # run group and run name prefix
    profile: str = "lite"  # actor observation profile, a key of pursuit.env.layout.PROFILES
    blocks: list[str] | None = None  # custom block list for the mask; overrides ``profile`` when given


@dataclass
class AlgorithmConfig:
    """PPO family settings. ``name`` picks the loss class, ``critic`` the critic builder."""

    name: str = "ippo"  # ippo | mappo
    critic: str = "decentralised"  # decentralised (per-agent obs, shared) | centralised (338-D state)
    gamma: float = 0.99
    lmbda: float = 0.95
    clip_epsilon: float = 0.2
    entropy_coeff: float = 0.01
    critic_coeff: float = 1.0
    loss_critic_type: str = "smooth_l1"  # l1 | l2 | smooth_l1
    normalize_advantage: bool = True
    clip_value: float | None = None  # PPO value clipping radius; None disables it
    value_norm: str = "none"  # none | popart | running (torchrl.modules value normalisers)
    # Stop a batch's epochs at the first minibatch whose approximate KL from the collecting
    # policy exceeds this (as Stable-Baselines3's target_kl); None: every epoch runs.
    target_kl: float | None = None


@dataclass
class ModelConfig:
    """Actor and critic networks. All agents share one set of actor parameters."""

    name: str = "mlp"  # mlp | gru
    # Project choice: 128x128, sized so the PPO update does not dominate collection on a small CPU
    # (docs/training.md, "Learning", gives the measurement).
    actor_cells: list[int] = field(default_factory=lambda: [128, 128])
    critic_cells: list[int] = field(default_factory=lambda: [128, 128])
    activation: str = "tanh"  # tanh | relu | elu
    init_std: float = 1.0  # actor's Normal std (before the tanh) at initialisation
    # Residual actor: add the guidance-following command (models.GuidancePrior) to the loc.
    guidance_prior: bool = False
    # Action units of yaw rate per radian between heading and guidance. 0 (since 2026-12-22): the
    # prior holds its heading, so its body-frame command means the same under any action delay
    # (docs/planner.md, "Delay"); checkpoints before then store 2.0.
    prior_yaw_gain: float = 0.0
    # The residual actor's form (models.make_actor; SPEC §10). "action": mean = command +
    # residual_scale * tanh(net), a Normal of std explore_std in action units, the env clipping
    # to [-1, 1]; "pre_tanh": the earlier form, the command's atanh added to a TanhNormal's loc
    # (checkpoints before 2026-12-21; init_std is its std).
    prior_form: str = "action"
    residual_scale: float = 1.0  # action units: the residual's bound on each axis
    explore_std: float = 0.2  # action units: the sampling std of the action form, constant
    # > 0: the action form's std is learned (one log-std per axis, from explore_std) and held at or
    # above this floor; 0: explore_std stays constant.
    min_std: float = 0.0
    # The action form's likelihood: "normal" (the sampled value, clipped by the env) or "clipped"
    # (models.ClippedNormal: the clipped value and its censored likelihood).
    action_likelihood: str = "normal"
    gru_hidden: int = 128  # gru only: recurrent state size per agent
    gru_layers: int = 1


@dataclass
class CurriculumConfig:
    """SPEC §7. Training runs stages ``start_stage``..``final_stage``; a stage is left when the
    success rate over the last ``window`` finished episodes reaches ``promote_success`` or when the
    stage has used ``stage_frames`` frames (0: no budget)."""

    start_stage: int = 1
    final_stage: int = 5
    promote_success: float = 0.8
    window: int = 200
    stage_frames: int = 20_000_000
    # SPEC §7's visibility gate in training (the paper's curriculum): while a sub-env has explored
    # no more than its stage's tau, the sighting channels read zero and the guidance ignores
    # sightings. Evaluation never gates. false trains without it (a measured option,
    # docs/training.md, "The visibility gate").
    visibility_gate: bool = True


@dataclass
class TrainConfig:
    # Project choice: 256 x 32 = 8,192 frames per batch: twice the episodes in flight of 128 x 64 at
    # the same frames (docs/training.md).
    num_envs: int = 256
    rollout_steps: int = 32  # env steps per sub-environment per iteration
    total_frames: int = 50_000_000  # env steps over all sub-environments (not agent steps)
    time_limit_min: float = 0.0  # stop (with a final checkpoint) after this many minutes; 0: no limit
    num_epochs: int = 4
    minibatch_size: int = 1024  # frames per minibatch (a GRU model samples whole rollout chunks)
    lr: float = 3e-4
    # constant | linear | cosine (over total_frames) | adaptive (follows the policy's KL per batch
    # toward desired_kl, rsl_rl's rule: lr_schedules.KLAdaptiveFactor)
    lr_schedule: str = "constant"
    desired_kl: float = 0.01  # lr_schedule=adaptive only
    lr_final_fraction: float = 0.1  # linear / cosine: final lr as a fraction of lr
    # Applied to the actor's and the critic's gradients apart; None disables clipping (the norms
    # are still logged).
    max_grad_norm: float | None = 1.0
    # Frames at the start of a run and after each promotion in which only the critic learns (the
    # actor's loss is left out of the step and the lr schedule waits): its values are fitted to
    # the policy as it is before advantages move it. Residual Policy Learning's burn-in (Silver et
    # al. 2018); 0: none (docs/training.md, "Critic burn-in").
    critic_burn_in_frames: int = 0
    # iterations; 0 writes only the final checkpoint. A periodic checkpoint restarts every episode
    # (exact resume, docs/training.md); 100 x 32 steps outlasts a 3000-step episode, so training
    # episodes can still time out and the logged success does not hide timeouts.
    checkpoint_every: int = 100
    keep_checkpoints: int = 3  # periodic iter_*.pt files kept besides last.pt
    resume: str | None = None  # a checkpoint file, a run dir, or "auto"
    progress: bool = True  # tqdm bar
    # torch intra-op threads; 0 leaves torch's default. Project choice: 1, because the networks and
    # the env's ops are small and extra threads mostly wait (docs/performance.md, "Threads").
    threads: int = 1
    # torch.compile the PPO update (loss, backward, clipping, Adam step) and the collector's policy.
    # Off by default: it costs a compile at start-up and the gain depends on the machine
    # (docs/performance.md, "torch.compile"); nothing else changes with it.
    compile: bool = False
    # The PPO update's loss forward under torch.autocast in bfloat16 (its matrix products in bf16,
    # the distributions' and losses' reductions in float32 as autocast keeps them), only where the
    # device has bf16 instructions (devices.native_bf16: AVX512-BF16 or AMX CPUs, CUDA GPUs that
    # support it); elsewhere the run says so in one line and stays in float32. Off by default: the
    # project's CPU has no bf16 instructions, so its effect on learning is not measured
    # (docs/performance.md, "bf16").
    update_dtype: str = "float32"
    # The metric of the last iteration that the app returns and writes to <run dir>/objective.json:
    # what a sweep maximises (docs/sweeps.md). Any key of the train log, e.g. episode/success (the
    # last batch's finished episodes) or curriculum/recent_success (the last `window` episodes).
    objective: str = "curriculum/recent_success"
    curriculum: CurriculumConfig = field(default_factory=CurriculumConfig)


@dataclass
class LoggerConfig:
    backend: str = "wandb"  # wandb | csv | tensorboard | none (torchrl.record.loggers)
    project: str = "pursuit"
    mode: str = "offline"  # wandb mode: offline | online | disabled
    group: str | None = None  # None: the baseline name
    name: str | None = None  # None: <baseline>_s<seed>
    job_type: str = "train"
    log_every: int = 1  # iterations between metric rows


@dataclass
class EvalConfig:
    """Settings of the evaluation app (SPEC §9); the trainer only records them with the run."""

    suite: str = "main"
    checkpoint: str | None = None
    episodes: int | None = None  # None: the suite's episode count
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    num_envs: int = 250
    deterministic: bool = True
    job_type: str = "eval"


@dataclass
class Config:
    seed: int = 0
    device: str = "cpu"
    env: EnvConfig = field(default_factory=EnvConfig)
    baseline: BaselineConfig = field(default_factory=BaselineConfig)
    algorithm: AlgorithmConfig = field(default_factory=AlgorithmConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)


SCHEMAS = {
    "env": EnvConfig,
    "baseline": BaselineConfig,
    "algorithm": AlgorithmConfig,
    "model": ModelConfig,
    "train": TrainConfig,
    "logger": LoggerConfig,
    "eval": EvalConfig,
}


def register_configs() -> None:
    """Store the root schema (``pursuit_schema``) and one schema per group (``<group>/schema``)."""
    cs = ConfigStore.instance()
    cs.store(name="pursuit_schema", node=Config)
    for group, node in SCHEMAS.items():
        cs.store(group=group, name="schema", node=node)


register_configs()


def _choice(cfg, key: str, allowed) -> None:
    value = _get(cfg, key)
    if value not in allowed:
        raise ConfigError(f"{key}={value!r} is not one of {sorted(allowed)}; set {key} to one of them")


def _positive(cfg, key: str, allow_zero: bool = False) -> None:
    value = _get(cfg, key)
    if value is None or value < 0 or (value == 0 and not allow_zero):
        need = ">= 0" if allow_zero else "> 0"
        raise ConfigError(f"{key}={value!r} must be {need}; pass a valid value, e.g. {key}=<number {need}>")


# Upper bounds beyond "positive", each with the reason that sets it (a value above runs, but not
# as a PPO run of this game, or not on this machine).
UPPER_BOUNDS: dict[str, tuple[float, str]] = {
    "train.num_envs": (65_536, "SPEC §10 sizes the state for 65,536 sub-environments in 1 GiB"),
    "train.lr": (0.1, "Adam moves each weight by about lr a step; at 0.1 the weights' own scale"),
    "train.desired_kl": (1.0, "a KL of 1 between successive policies is no longer a trust region"),
    "algorithm.clip_epsilon": (1.0, "a ratio clip of 1 lets the probability ratio reach 0 or 2"),
    "algorithm.target_kl": (1.0, "a KL of 1 between successive policies is no longer a trust region"),
    "model.explore_std": (2.0, "the action range is [-1, 1]: at a std of 2 the clipped noise is "
                          "mostly the range's ends"),
    "model.residual_scale": (2.0, "at 2 the residual reaches every action from any command"),
    "model.init_std": (10.0, "a pre-tanh std of 10 puts nearly every sample at the squash's ends"),
}


MAX_FRAMES_PER_BATCH = 2**20


def _at_most(cfg, key: str) -> None:
    high, reason = UPPER_BOUNDS[key]
    value = _get(cfg, key)
    if value is not None and value > high:
        raise ConfigError(f"{key}={value!r} is out of range: it must be <= {high:g} ({reason}); "
                          f"pass a smaller value")


def _get(cfg, key: str):
    node = cfg
    for part in key.split("."):
        node = node[part] if isinstance(node, dict) else getattr(node, part)
    return node


def observation_blocks(cfg) -> list[str]:
    """The actor's observation blocks: ``baseline.blocks`` if given, else the named profile."""
    if cfg.baseline.blocks is not None:
        return list(cfg.baseline.blocks)
    return list(PROFILES[cfg.baseline.profile])


def unknown_key(cfg, schema=Config, prefix: str = "") -> tuple[str, str | None] | None:
    """The first key of ``cfg`` that its schema does not define, with the nearest defined name
    (None when none is near), or None. Hydra's ``+key=value`` adds keys past the structured schema
    (``+train.lrr=1`` would be stored and ignored); this finds them."""
    import difflib
    import typing
    from dataclasses import is_dataclass

    hints = typing.get_type_hints(schema)
    for key in cfg.keys():
        name = f"{prefix}{key}"
        if key not in hints:
            near = difflib.get_close_matches(str(key), list(hints), n=1)
            return name, (f"{prefix}{near[0]}" if near else None)
        sub = hints[key]
        if is_dataclass(sub) and hasattr(cfg[key], "keys"):
            found = unknown_key(cfg[key], sub, f"{name}.")
            if found:
                return found
    return None


def validate(cfg) -> None:
    """Check ranges and choices of a composed config; raise :class:`ConfigError` on the first bad key."""
    from pursuit.env.config import first_non_finite

    unknown = unknown_key(cfg)
    if unknown is not None:
        hint = f"did you mean {unknown[1]}?" if unknown[1] else "see docs/training.md for the keys"
        raise ConfigError(f"{unknown[0]} is not a config key ({hint}); remove it")

    bad = first_non_finite(cfg)
    if bad is not None:  # NaN and inf pass every comparison below that they should fail
        raise ConfigError(f"{bad[0]}={bad[1]} is not a finite number; pass a real value")
    if cfg.baseline.name in SCRIPTED_BASELINES:
        raise ConfigError(f"baseline={cfg.baseline.name} is scripted and has nothing to train; "
                          f"evaluate it with pursuit-eval baseline={cfg.baseline.name}")
    _choice(cfg, "baseline.profile", PROFILES)
    if cfg.baseline.blocks is not None:
        unknown = [b for b in cfg.baseline.blocks if b not in BLOCKS]
        if unknown or not cfg.baseline.blocks:
            raise ConfigError(
                f"baseline.blocks has unknown or no blocks {unknown}; choose from {list(BLOCKS)}"
            )
    _choice(cfg, "algorithm.name", choices.LOSSES)
    _choice(cfg, "algorithm.critic", choices.CRITICS)
    _choice(cfg, "algorithm.loss_critic_type", choices.CRITIC_LOSS_TYPES)
    _choice(cfg, "algorithm.value_norm", choices.VALUE_NORMS)
    for key in ("algorithm.gamma", "algorithm.lmbda"):
        if not 0.0 < _get(cfg, key) <= 1.0:
            raise ConfigError(f"{key}={_get(cfg, key)} must be in (0, 1]")
    _positive(cfg, "algorithm.clip_epsilon")
    _positive(cfg, "algorithm.entropy_coeff", allow_zero=True)
    _positive(cfg, "algorithm.critic_coeff")
    if cfg.algorithm.target_kl is not None:
        _positive(cfg, "algorithm.target_kl")
    _choice(cfg, "model.name", choices.MODELS)
    _choice(cfg, "train.update_dtype", choices.UPDATE_DTYPES)
    _choice(cfg, "model.activation", choices.ACTIVATIONS)
    if not cfg.model.actor_cells or not cfg.model.critic_cells or min(
        [*cfg.model.actor_cells, *cfg.model.critic_cells]
    ) < 1:
        raise ConfigError("model.actor_cells / model.critic_cells must be non-empty lists of sizes >= 1")
    _positive(cfg, "model.init_std")
    _choice(cfg, "model.prior_form", choices.PRIOR_FORMS)
    _choice(cfg, "model.action_likelihood", choices.ACTION_LIKELIHOODS)
    _positive(cfg, "model.residual_scale")
    _positive(cfg, "model.explore_std")
    if not 0 <= cfg.model.min_std <= cfg.model.explore_std:
        raise ConfigError(f"model.min_std={cfg.model.min_std} must lie in [0, model.explore_std="
                          f"{cfg.model.explore_std}]: the learned std starts at explore_std and is held "
                          f"at or above min_std (0 keeps the std constant)")
    if cfg.model.guidance_prior and "guidance" not in observation_blocks(cfg):
        raise ConfigError("model.guidance_prior=true needs the guidance block in the actor's observation; "
                          "add it to baseline.blocks or set model.guidance_prior=false")
    _positive(cfg, "model.gru_hidden")
    _positive(cfg, "model.gru_layers")
    _positive(cfg, "train.critic_burn_in_frames", allow_zero=True)
    for key in ("train.num_envs", "train.rollout_steps", "train.total_frames", "train.num_epochs",
                "train.minibatch_size", "train.lr"):
        _positive(cfg, key)
    _positive(cfg, "train.checkpoint_every", allow_zero=True)
    _positive(cfg, "train.time_limit_min", allow_zero=True)
    _positive(cfg, "train.keep_checkpoints", allow_zero=True)
    _positive(cfg, "train.threads", allow_zero=True)
    if cfg.train.max_grad_norm is not None:
        _positive(cfg, "train.max_grad_norm")
    _choice(cfg, "train.lr_schedule", choices.LR_SCHEDULES)
    _positive(cfg, "train.desired_kl")
    if not 0.0 <= cfg.train.lr_final_fraction <= 1.0:
        raise ConfigError(f"train.lr_final_fraction={cfg.train.lr_final_fraction} must be in [0, 1]")
    for key in UPPER_BOUNDS:
        _at_most(cfg, key)
    frames_per_batch = cfg.train.num_envs * cfg.train.rollout_steps
    if frames_per_batch > MAX_FRAMES_PER_BATCH:
        raise ConfigError(
            f"train.num_envs x train.rollout_steps = {frames_per_batch} frames a batch is out of range: "
            f"it must be <= {MAX_FRAMES_PER_BATCH} (about 3 KB a frame: four agents' observations, next "
            f"observations and values; 2^20 frames hold ~3 GiB); lower either"
        )
    if cfg.train.minibatch_size > frames_per_batch:
        raise ConfigError(
            f"train.minibatch_size={cfg.train.minibatch_size} exceeds the frames per batch "
            f"(train.num_envs x train.rollout_steps = {frames_per_batch}); lower it"
        )
    if cfg.model.name == "gru" and cfg.train.minibatch_size < cfg.train.rollout_steps:
        raise ConfigError(
            f"model=gru samples whole rollout chunks: train.minibatch_size={cfg.train.minibatch_size} "
            f"must be >= train.rollout_steps={cfg.train.rollout_steps}"
        )
    cur = cfg.train.curriculum
    _choice(cfg, "train.curriculum.start_stage", STAGES)
    _choice(cfg, "train.curriculum.final_stage", STAGES)
    if cur.start_stage > cur.final_stage:
        raise ConfigError(
            f"train.curriculum.start_stage={cur.start_stage} is after final_stage={cur.final_stage}"
        )
    if not 0.0 < cur.promote_success <= 1.0:
        raise ConfigError(f"train.curriculum.promote_success={cur.promote_success} must be in (0, 1]")
    _positive(cfg, "train.curriculum.window")
    _positive(cfg, "train.curriculum.stage_frames", allow_zero=True)
    _choice(cfg, "logger.backend", choices.LOGGERS)
    _choice(cfg, "logger.mode", {"offline", "online", "disabled"})
    _positive(cfg, "logger.log_every")
