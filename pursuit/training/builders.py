"""From a composed config to torchrl objects: the env with its transforms, policy, critic, loss.

These are the only functions that place things on a device. The evaluation and rendering apps
build their policy through :func:`policy_from_checkpoint`.
"""

from __future__ import annotations

from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.collectors import Collector
from torchrl.data import ReplayBuffer, SamplerWithoutReplacement
from torchrl.envs import Compose, InitTracker, TransformedEnv
from torchrl.objectives import ValueEstimators

from pursuit.baselines.priors import make_prior
from pursuit.config import Config, choices, observation_blocks
from pursuit.devices import resolve_device
from pursuit.env import PursuitEnv
from pursuit.env.keys import ACTION, LOG_PROB, OBS, REWARD, STATE, VALUE
from pursuit.training import checkpoint as ckpt
from pursuit.training import models
from pursuit.training.checkpoint import (
    CheckpointError,
    check_compatible,
    compatibility_signature,
    load_checkpoint,
)
from pursuit.training.curriculum import Curriculum
from pursuit.training.lr_schedules import lr_factor
from pursuit.training.row_storage import RowGatherStorage
from pursuit.training.run import Run
from pursuit.transforms import ObservationMask, VisibilityGate

LOSSES = choices.LOSSES
SHIFTED_BUDGET = 2  # extra critic slots per rollout for the shifted GAE (see make_loss)


def make_env(cfg, num_envs: int, device="cpu", training: bool = True) -> TransformedEnv:
    """``PursuitEnv`` wrapped in the transforms the config asks for.

    The gate and the mask read the 83-D layout, so they come before anything that reshapes the
    observation: training adds ``VisibilityGate`` (tau of the env's stage; the curriculum moves
    it), then ``ObservationMask`` keeps the baseline's blocks, and a GRU policy gets ``InitTracker``
    and its recurrent-state primer. In training the env also withholds sightings from the guidance
    while the gate is closed (`PursuitEnv(training_gate=True)`). No ``RewardSum``: the env reports
    the team's episode return
    (SPEC §6) in ``("info", "episode_return")``, and a transform per step costs ~0.5 ms at 128 envs.
    """
    gated = training and bool(cfg.train.curriculum.visibility_gate)
    # The env computes what the actor's blocks and the critic read, nothing more (PursuitEnv).
    base = PursuitEnv(cfg.env, num_envs=num_envs, device=device, training_gate=gated,
                      observed_blocks=observation_blocks(cfg),
                      critic_state=cfg.algorithm.critic == "centralised")
    if training:
        base.set_evader_mix(cfg.train.get("evader_geodesic_fraction"))
        base.game.shaping_gamma = float(cfg.algorithm.gamma)  # env.reward.lambda_shape's F
    transforms = []
    if gated:
        transforms.append(VisibilityGate(base.gate_tau))
    transforms.append(ObservationMask(observation_blocks(cfg)))
    primer = models.make_recurrent_primer(cfg.model, base.full_observation_spec[OBS].shape[-2])
    if primer is not None:
        transforms += [InitTracker(), primer]
    return TransformedEnv(base, Compose(*transforms))


def set_stage(env: TransformedEnv, stage: int) -> None:
    """Move a training env to a curriculum stage: evader speed, capture radius and gate tau."""
    env.base_env.set_stage(stage)
    for transform in env.transform:
        if isinstance(transform, VisibilityGate):
            transform.tau = env.base_env.gate_tau


def env_dims(env) -> dict:
    obs_spec = env.full_observation_spec
    return {
        "obs_dim": obs_spec[OBS].shape[-1],
        "n_agents": obs_spec[OBS].shape[-2],
        "state_dim": obs_spec[STATE].shape[-1],
        "action_dim": env.full_action_spec[ACTION].shape[-1],
    }


def make_policy(cfg, env):
    dims = env_dims(env)
    prior = None
    if cfg.model.guidance_prior:
        # The guidance block is present: config_checks.validate checks it.
        prior = make_prior(cfg.env, cfg.model, observation_blocks(cfg))
    return models.make_actor(cfg.model, dims["obs_dim"], dims["n_agents"], env.full_action_spec_unbatched,
                             env.device, prior=prior)


def make_critic(cfg, env):
    dims = env_dims(env)
    return models.make_critic(cfg.model, cfg.algorithm.critic, dims["obs_dim"], dims["state_dim"],
                              dims["n_agents"], env.device)


def make_loss(cfg, actor, critic, functional: bool = True):
    """torchrl's ``IPPOLoss`` or ``MAPPOLoss`` with its multi-agent GAE on per-agent rewards.
    ``functional`` is torchrl's (its default: the loss holds the parameters and swaps them into
    the modules on every call); ``benchmarks/update_profile.py`` times the other mode."""
    alg = cfg.algorithm
    value_norm = choices.VALUE_NORMS[alg.value_norm]
    loss = LOSSES[alg.name](
        actor,
        critic,
        clip_epsilon=alg.clip_epsilon,
        entropy_coeff=alg.entropy_coeff,
        critic_coeff=alg.critic_coeff,
        loss_critic_type=alg.loss_critic_type,
        normalize_advantage=alg.normalize_advantage,
        clip_value=alg.clip_value,
        value_norm=value_norm(shape=1) if value_norm is not None else None,
        functional=functional,
    )
    # The reward is per agent; done/terminated stay at the root, and MultiAgentGAE broadcasts
    # them over the agent dim.
    loss.set_keys(reward=REWARD, action=ACTION, sample_log_prob=LOG_PROB, value=VALUE)
    # shifted: the critic runs once over a rollout's T observations plus its last "next" one, not
    # twice over T (root and "next"); it saves ~0.05 s of each default batch. A timeout needs one
    # more slot for its true next observation (terminations need none); 3000-step episodes put at
    # most one in a rollout, hence the budget of 2. Samples beyond the budget are marked False in
    # "shifted_valid", and torchrl's losses mask them.
    loss.make_value_estimator(ValueEstimators.MAGAE, gamma=alg.gamma, lmbda=alg.lmbda, shifted=True,
                              shifted_budget=SHIFTED_BUDGET)
    return loss


def one_collected_batch(cfg, functional: bool = True, seed: int = 0, advantages: bool = True):
    """The env, policy and loss as ``pursuit-train`` builds them, and one batch of
    ``train.num_envs x train.rollout_steps`` frames from torchrl's ``Collector``, with the loss's
    GAE written in unless ``advantages`` is False: what the update benchmarks and the update tests
    start from. Returns ``(env, policy, loss, data)``; ``data`` keeps the [envs, steps] layout."""
    torch.manual_seed(seed)
    env = make_env(cfg, cfg.train.num_envs)
    env.set_seed(seed)
    policy, critic = make_policy(cfg, env), make_critic(cfg, env)
    loss = make_loss(cfg, policy, critic, functional=functional)
    frames = cfg.train.num_envs * cfg.train.rollout_steps
    collector = Collector(env, policy, frames_per_batch=frames, total_frames=frames,
                          auto_register_policy_transforms=False)
    data = next(iter(collector))
    collector.shutdown()
    if advantages:
        with torch.no_grad():
            loss.value_estimator(data)
    return env, policy, loss, data


def config_from_yaml(text: str) -> DictConfig:
    """A checkpoint's stored config, typed by the schema (unknown keys fail). A key added after
    the checkpoint was written takes the value that reproduces the run, not today's default
    (``LEGACY_DEFAULTS``), so a shipped checkpoint acts and is evaluated as it was trained."""
    stored = OmegaConf.create(text)
    for key, value in LEGACY_DEFAULTS.items():
        if OmegaConf.select(stored, key, default=MISSING_KEY) is MISSING_KEY:
            OmegaConf.update(stored, key, value, force_add=True)
    return OmegaConf.merge(OmegaConf.structured(Config), stored)


MISSING_KEY = object()
# Keys whose default changed meaning on 2026-12-21 (SPEC §3, §10): what a run before it used.
# Keys added since (the prior's braking, 2026-12-22; the fast tanh, 2026-12-24; the update's dtype,
# whose auto resume reads the checkpoint's): their value before they existed.
LEGACY_DEFAULTS = {"model.prior_form": "pre_tanh", "env.lidar_sees_pursuers": False, "env.centring_gain": 1.0,
                   "env.centring_length": 0.0, "model.prior_brake": False,
                   "model.fast_tanh": False, "train.update_dtype": "float32"}


def policy_from_checkpoint(path: str | Path, env=None, device="cpu"):
    """The trained policy of a checkpoint and its config, for evaluation and rendering.

    ``env`` (optional) is the env the policy will act in; it is checked against the weights (a
    50-D checkpoint in an 83-D env fails with one line). Without it a 1-env copy of the training
    env (no gate) gives the specs. Returns ``(policy, cfg)``.
    """
    payload = load_checkpoint(path)
    cfg = config_from_yaml(payload["config"])
    if env is None:
        env = make_env(cfg, num_envs=1, device=device, training=False)
    dims = env_dims(env)
    current = {k: dims[k] for k in ("obs_dim", "n_agents", "action_dim")}
    check_compatible(payload, current, path)
    policy = make_policy(cfg, env)
    try:
        policy.load_state_dict(payload["policy"])
    except RuntimeError as exc:
        raise CheckpointError(f"checkpoint {path}: policy weights do not fit ({str(exc).splitlines()[0]})") \
            from exc
    return policy, cfg


def signature(cfg, env) -> dict:
    d = env_dims(env)
    return compatibility_signature(cfg, d["obs_dim"], d["state_dim"], d["n_agents"], d["action_dim"])



def build_run(cfg, output_dir: Path) -> Run:
    """A training run from its config, in one call: threads and device, the checkpoint
    ``train.resume`` names (loaded, not yet restored: ``checkpoint.resume``), the curriculum (burn-in:
    one episode's time limit before a success promotion), the seeded env, policy, critic, loss,
    Adam and the lr schedule."""
    if cfg.train.threads:
        torch.set_num_threads(cfg.train.threads)
    device = resolve_device(cfg.device)
    n_iterations = max(1, cfg.train.total_frames // (cfg.train.num_envs * cfg.train.rollout_steps))
    resume_path = ckpt.resolve_resume(cfg.train.resume, output_dir, cfg.baseline.name, cfg.seed)
    payload = ckpt.load_checkpoint(resume_path) if resume_path is not None else None
    curriculum = Curriculum.from_config(cfg.train.curriculum, burn_in=cfg.env.max_steps)
    env = make_env(cfg, cfg.train.num_envs, device)
    env.set_seed(cfg.seed)
    policy, critic = make_policy(cfg, env), make_critic(cfg, env)
    loss_module = make_loss(cfg, policy, critic)
    optim = torch.optim.Adam(loss_module.parameters(), cfg.train.lr)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optim, lr_factor(cfg.train, n_iterations))
    stored = config_from_yaml(payload["config"]) if payload is not None else None
    return Run(cfg, Path(output_dir), device, env, policy, critic, loss_module, optim, scheduler, curriculum,
               signature(cfg, env), n_iterations, resume_path, payload, stored)


def make_collector(run: Run) -> Collector:
    """torchrl's collector over the run's env and policy, for the iterations left."""
    return Collector(
        run.env, run.policy, device=run.device, storing_device=run.device,
        frames_per_batch=run.frames_per_batch,
        total_frames=(run.n_iterations - run.iteration) * run.frames_per_batch,
        auto_register_policy_transforms=False,  # make_env adds the GRU's InitTracker and primer
        compile_policy=True if run.cfg.train.compile else None,
    )  # fmt: skip


def make_replay_buffer(run: Run) -> ReplayBuffer:
    """The batch's minibatches without replacement; recurrent ones are whole [rollout_steps]
    chunks, so the storage holds one per sub-env."""
    chunk = run.cfg.train.rollout_steps if run.recurrent else 1
    return ReplayBuffer(storage=RowGatherStorage(run.frames_per_batch // chunk, device=run.device),
                        sampler=SamplerWithoutReplacement(), batch_size=run.cfg.train.minibatch_size // chunk)
