"""Checks of a composed training config: ranges, choices, unknown keys. ``validate`` raises one
:class:`pursuit.config.schema.ConfigError` line naming the first bad key and its fix."""

from __future__ import annotations

import difflib
import typing
from dataclasses import is_dataclass

from pursuit.baselines.registry import SCRIPTED
from pursuit.config import choices
from pursuit.config.schema import Config, ConfigError, observation_blocks
from pursuit.env.config import STAGES, first_non_finite
from pursuit.env.layout import BLOCKS, PROFILES
from pursuit.names import plain_name

MAX_SEED = 2**32 - 1  # numpy.random.seed's largest; torch's and Python's take it too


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


def unknown_key(cfg, schema=Config, prefix: str = "") -> tuple[str, str | None] | None:
    """The first key of ``cfg`` that its schema does not define, with the nearest defined name
    (None when none is near), or None. Hydra's ``+key=value`` adds keys past the structured schema
    (``+train.lrr=1`` would be stored and ignored); this finds them."""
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
    unknown = unknown_key(cfg)
    if unknown is not None:
        hint = f"did you mean {unknown[1]}?" if unknown[1] else "see docs/training.md for the keys"
        raise ConfigError(f"{unknown[0]} is not a config key ({hint}); remove it")

    bad = first_non_finite(cfg)
    if bad is not None:  # NaN and inf pass every comparison below that they should fail
        raise ConfigError(f"{bad[0]}={bad[1]} is not a finite number; pass a real value")
    plain_name(cfg.baseline.name, "baseline.name")  # the run folder's and the logs' name
    if cfg.logger.name is not None:
        plain_name(cfg.logger.name, "logger.name")
    if not 0 <= cfg.seed <= MAX_SEED:
        raise ConfigError(f"seed={cfg.seed} is out of range: it must be 0 to {MAX_SEED} (numpy's seeds are "
                          f"32-bit); e.g. seed=0")
    if cfg.baseline.name in SCRIPTED:  # pursuit.baselines.registry: nothing to train
        raise ConfigError(f"baseline={cfg.baseline.name} is scripted and has nothing to train; "
                          f"evaluate it with pursuit-eval baseline={cfg.baseline.name}")
    _choice(cfg, "baseline.profile", PROFILES)
    if cfg.baseline.blocks is not None:
        unknown = [b for b in cfg.baseline.blocks if b not in BLOCKS]
        if unknown or not cfg.baseline.blocks:
            raise ConfigError(
                f"baseline.blocks has unknown or no blocks {unknown}; choose from {list(BLOCKS)}"
            )
    for check in (_check_algorithm, _check_model, _check_train, _check_curriculum):
        check(cfg)


def _check_algorithm(cfg) -> None:
    """The loss, the critic and PPO's coefficients."""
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


def _check_model(cfg) -> None:
    """The networks, the residual actor's prior and its exploration."""
    _choice(cfg, "model.name", choices.MODELS)
    _choice(cfg, "train.update_dtype", choices.UPDATE_DTYPES)
    _choice(cfg, "model.activation", choices.ACTIVATIONS)
    if not cfg.model.actor_cells or not cfg.model.critic_cells or min(
        [*cfg.model.actor_cells, *cfg.model.critic_cells]
    ) < 1:
        raise ConfigError("model.actor_cells / model.critic_cells must be non-empty lists of sizes >= 1")
    _positive(cfg, "model.init_std")
    _choice(cfg, "model.prior_form", choices.PRIOR_FORMS)
    _choice(cfg, "model.prior", choices.PRIORS)
    if not 0.0 <= cfg.model.prior_pn_gain < 2.0:
        raise ConfigError(f"model.prior_pn_gain={cfg.model.prior_pn_gain}: proportional navigation's N "
                          "must be "
                          "in [0, 2) (a velocity command is stable for 0 < N < 2; 1 is APF+PN's)")
    _choice(cfg, "model.action_likelihood", choices.ACTION_LIKELIHOODS)
    _positive(cfg, "model.residual_scale")
    _positive(cfg, "model.explore_std")
    if not 0 <= cfg.model.min_std <= cfg.model.explore_std:
        raise ConfigError(f"model.min_std={cfg.model.min_std} must lie in [0, model.explore_std="
                          f"{cfg.model.explore_std}]: the learned std starts at explore_std and is held "
                          f"at or above min_std (0 keeps the std constant)")
    final = cfg.model.get("explore_std_final")
    if final is not None:
        if not 0 < final <= UPPER_BOUNDS["model.explore_std"][0]:
            raise ConfigError(f"model.explore_std_final={final} must be a positive std in action units "
                              f"(<= {UPPER_BOUNDS['model.explore_std'][0]}); null keeps explore_std constant")
        if not (cfg.model.guidance_prior and cfg.model.prior_form == "action" and cfg.model.min_std == 0):
            raise ConfigError("model.explore_std_final anneals the constant std of the action-form residual "
                              "actor: it needs model.guidance_prior=true, model.prior_form=action and "
                              "model.min_std=0 (a learned std is not annealed)")
    if not 0 <= cfg.model.prior_brake_delay <= 20:
        raise ConfigError(f"model.prior_brake_delay={cfg.model.prior_brake_delay} must be 0-20 steps: "
                          f"the action delay the prior's braking stays monotone under (3, the delay "
                          f"suite's largest)")
    if cfg.model.brake_residual and not (cfg.model.guidance_prior and cfg.model.prior_form == "action"
                                         and cfg.model.prior_brake):
        raise ConfigError("model.brake_residual=true brakes the action-form residual actor's command + "
                          "residual: it needs model.guidance_prior=true, model.prior_form=action and "
                          "model.prior_brake=true")
    if cfg.model.guidance_prior and cfg.model.prior_brake and "lidar" not in observation_blocks(cfg):
        raise ConfigError("model.prior_brake=true brakes on the actor's LiDAR block; add lidar to "
                          "baseline.blocks or set model.prior_brake=false")
    if cfg.model.guidance_prior and "guidance" not in observation_blocks(cfg):
        raise ConfigError("model.guidance_prior=true needs the guidance block in the actor's observation; "
                          "add it to baseline.blocks or set model.guidance_prior=false")
    _positive(cfg, "model.gru_hidden")
    _positive(cfg, "model.gru_layers")


def _check_train(cfg) -> None:
    """The batch, the update and the lr schedule."""
    _positive(cfg, "train.critic_burn_in_frames", allow_zero=True)
    for key in ("train.num_envs", "train.rollout_steps", "train.total_frames", "train.num_epochs",
                "train.minibatch_size", "train.lr"):
        _positive(cfg, key)
    _positive(cfg, "train.checkpoint_every", allow_zero=True)
    _positive(cfg, "train.time_limit_min", allow_zero=True)
    _positive(cfg, "train.keep_checkpoints", allow_zero=True)
    _positive(cfg, "train.threads", allow_zero=True)
    _positive(cfg, "train.status_every", allow_zero=True)
    _positive(cfg, "train.status_seconds", allow_zero=True)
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


def _check_curriculum(cfg) -> None:
    """The curriculum's stages and promotion, the chase starts, the evader mix and the logger."""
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
    chase = cfg.train.chase_starts
    if not 0.0 <= chase.fraction <= 1.0:
        raise ConfigError(f"train.chase_starts.fraction={chase.fraction} must be a share in [0, 1] "
                          "(0: no chase starts)")
    _positive(cfg, "train.chase_starts.pool_size")
    if chase.max_steps is not None:
        _positive(cfg, "train.chase_starts.max_steps")
    mix = cfg.train.evader_geodesic_fraction
    if mix is not None and not 0.0 <= mix <= 1.0:
        raise ConfigError(f"train.evader_geodesic_fraction={mix} must be a share in [0, 1] or null "
                          "(null: every training evader is env.evader_policy)")
    if mix is not None and cfg.env.evader_policy == "geodesic":
        # The mix puts the geodesic evader into a share of the sub-envs and keeps env.evader_policy's
        # in the rest: with the geodesic one there, every evader would be geodesic, silently.
        raise ConfigError(f"train.evader_geodesic_fraction={mix} mixes the geodesic evader into "
                          "env.evader_policy's, which is geodesic already; set env.evader_policy=repulsive "
                          "for a mix, or drop the fraction")
    _choice(cfg, "logger.backend", choices.LOGGERS)
    _choice(cfg, "logger.mode", {"offline", "online", "disabled"})
    _positive(cfg, "logger.log_every")
