"""Structured schemas of the Hydra config, registered with Hydra's ConfigStore.

The yaml files under ``conf/`` pick values; these dataclasses fix the keys and their types, so a
typo'd key or a wrongly typed value fails when Hydra composes the config.
``pursuit.config.checks.validate`` then checks what types cannot (ranges and choices) and raises
:class:`ConfigError`, a one-line message.

The ``env`` node is :class:`pursuit.env.config.EnvConfig`, imported rather than copied, so the env
and the trainer share one set of defaults.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

from pursuit.env.config import EnvConfig
from pursuit.env.layout import PROFILES
from pursuit.errors import PursuitError


def _conf_dir() -> Path:
    """The Hydra config folder: `conf/` beside the package in a clone or an editable install, and
    `pursuit/conf/` inside an installed wheel (pyproject maps the top-level conf/ there)."""
    package = Path(__file__).resolve().parent.parent  # pursuit/
    for candidate in (package / "conf", package.parent / "conf"):
        if (candidate / "config.yaml").is_file():
            return candidate
    return package.parent / "conf"


CONF_DIR = _conf_dir()  # the one definition; apps, launchers and tests import it


class ConfigError(PursuitError):
    """A config value that is well typed but not allowed; the message names the key and the fix."""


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
    # tanh as 2*sigmoid(2x) - 1 (pursuit.training.activations): the same function within 2.4e-7,
    # ~2x faster on a CPU. false: torch.tanh, what checkpoints before 2026-12-24 ran.
    fast_tanh: bool = True
    init_std: float = 1.0  # actor's Normal std (before the tanh) at initialisation
    # Residual actor: add the guidance-following command (models.GuidancePrior) to the loc.
    guidance_prior: bool = False
    # Which prior (baselines/priors.py): "guidance" (GUIDANCE's command) or "intercept" (the same
    # with proportional-navigation lead on a tracked target, baselines/intercept.py) or "apf_pn_g"
    # (APF+PN+G's potential-field controller on the actor's observation, baselines/apf_pn_prior.py);
    # project choices since 2026-12-24. prior_pn_gain: their N, APF+PN's rule (0 < N < 2; 1).
    prior: str = "guidance"
    prior_pn_gain: float = 1.0
    # Action units of yaw rate per radian between heading and guidance. 0 (since 2026-12-22): the
    # prior holds its heading, so its body-frame command means the same under any action delay
    # (docs/planner.md, "Delay"); checkpoints before then store 2.0.
    prior_yaw_gain: float = 0.0
    # Brake on the pursuer's own LiDAR (baselines.guidance.braked): it closes on no return faster
    # than a command late by prior_brake_delay steps can stop, so the approach to the shield
    # distance is monotone under that delay (docs/planner.md, "Braking"). Since 2026-12-22; the
    # checkpoints before it store false. prior_brake_delay: the delay suite's largest, 3 steps.
    prior_brake: bool = True
    prior_brake_delay: int = 3
    # The action form with a braking prior: brake command + residual (true) instead of adding the
    # residual to the braked command (false), so the residual cannot undo the braking.
    brake_residual: bool = False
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
    # Set: the action form's constant std is annealed linearly in frames, from explore_std at the
    # run's first frame to this at train.total_frames, so the last batches' sampled policy is near
    # the greedy one an evaluation reads (train.set_exploration_std). None: constant.
    explore_std_final: float | None = None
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
class ChaseStartConfig:
    """Training episodes that begin mid-chase (pursuit.training.chase_starts; a project choice,
    docs/spec.md): ``fraction`` of the episodes a reset begins start from one of ``pool_size``
    snapshots of the actor's prior, flown greedily on an ungated copy of the env, taken on the
    step its team first saw the evader. 0: every episode is a spawn (the paper's)."""

    fraction: float = 0.0
    # a 256-sub-env rollout of the prior: ~1,000 steps at Stage 5 (benchmarks/chase_starts.py)
    pool_size: int = 256
    # Steps a chase-start episode may run from its snapshot before it is cut (a truncation, its
    # return bootstrapped); null: to env.max_steps from the original spawn, as any episode.
    max_steps: int | None = None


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
    # With progress=false (a batch job), a status line on stdout and in train.log every this many
    # iterations (0: by time alone) or seconds (0: by iterations alone), besides the first
    # iteration's, the promotions and the end summary (pursuit.training.run_log, docs/training.md).
    status_every: int = 0
    status_seconds: float = 60.0
    # torch intra-op threads; 0 leaves torch's default. Project choice: 1, because the networks and
    # the env's ops are small and extra threads mostly wait (docs/performance.md, "Threads").
    threads: int = 1
    # torch.compile the PPO update (loss, backward, clipping, Adam step) and the collector's policy.
    # Off by default: it costs a compile at start-up and the gain depends on the machine
    # (docs/performance.md, "torch.compile"); nothing else changes with it.
    compile: bool = False
    # The PPO update's loss forward under torch.autocast in bfloat16 (its matrix products in bf16,
    # the distributions' and losses' reductions in float32 as autocast keeps them), only where the
    # device has bf16 instructions (devices.native_bf16: AVX512-BF16 or AMX-BF16 CPUs, CUDA GPUs of
    # compute capability 8.0 on); elsewhere the run says so in one line and stays in float32.
    # auto: bfloat16 where the device has them, float32 elsewhere; a resume keeps the checkpoint's
    # dtype (devices.resolve_update_dtype). The run's config and checkpoints record the dtype used.
    # float32 by default, not auto: bf16's effect on learning is not yet measured on a core that
    # has the instructions (docs/performance.md, "bf16").
    update_dtype: str = "float32"
    # The metric of the last iteration that the app returns and writes to <run dir>/objective.json:
    # what a sweep maximises (docs/sweeps.md). Any key of the train log, e.g. episode/success (the
    # last batch's finished episodes) or curriculum/recent_success (the last `window` episodes).
    objective: str = "curriculum/recent_success"
    curriculum: CurriculumConfig = field(default_factory=CurriculumConfig)
    chase_starts: ChaseStartConfig = field(default_factory=ChaseStartConfig)
    # The evader a run trains against, beside env.evader_policy: the share of training sub-envs
    # whose evader is the geodesic one (the rest keep env.evader_policy); null: all keep it.
    # Training only: every evaluation suite names its evader (the evader suite reports both).
    evader_geodesic_fraction: float | None = None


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


def observation_blocks(cfg) -> list[str]:
    """The actor's observation blocks: ``baseline.blocks`` if given, else the named profile."""
    if cfg.baseline.blocks is not None:
        return list(cfg.baseline.blocks)
    return list(PROFILES[cfg.baseline.profile])
