"""The game as plain numpy arrays: many sub-envs in one object, for code outside TorchRL.

`PursuitVecEnv` holds one batched TorchRL env, built by the project's own builders (the
``pursuit-eval`` stack: `builders.make_env` with the profile's ``ObservationMask``, then
``ObservationNoise`` and ``ActionDelay`` as `evaluate.make_eval_env` appends them, or the
training stack with its ``VisibilityGate``), and translates arrays in and out. Nothing of the game
is copied here: the same seed gives the same episodes as the TorchRL env, bit for bit.

`pursuit.integrations.pettingzoo` wraps one sub-env of it as a PettingZoo ``ParallelEnv``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import torch
from omegaconf import OmegaConf
from torchrl.envs import TransformedEnv

from pursuit.env.keys import ACTION, AGENT_INFO, INFO, OBS, REWARD, STATE
from pursuit.errors import PursuitError
from pursuit.evaluation.evaluate import add_perturbations, reseed
from pursuit.evaluation.policies import scripted_config
from pursuit.training.builders import make_env, set_stage

# The root info of a step that a caller reads as the episode's outcome (`PursuitEnv`'s ENV_FLAGS
# and ENV_FLOATS); per-agent flags come with ``agent_info=True``.
ENV_INFO = ("success", "clean_success", "collision", "timeout", "explored_ratio", "team_reward",
            "episode_return", "episode_steps")


class IntegrationError(PursuitError):
    """A bad argument to the numpy or PettingZoo env (an action of the wrong shape, an unknown
    reset option); one line naming the fix."""


@dataclass(frozen=True)
class GameOptions:
    """What the env is built from (the constructor arguments of both wrappers).

    ``env``: overrides of the ``env`` config node (`pursuit.env.config.EnvConfig`, e.g.
    ``{"max_steps": 600}``); ``map`` and ``stage`` are its two most used keys, given apart.
    ``profile``: the observation profile the agents read (``"lite"`` 50-D, ``"full"`` 83-D, or a
    list of block names). ``noise_sigma`` / ``action_delay``: the ``ObservationNoise`` and
    ``ActionDelay`` transforms of the evaluation suites (0: none). ``visibility_gate``: the
    training-only ``VisibilityGate`` (tau of the stage). ``state``: compute the 338-D centralised
    state (``state()``); False leaves it zero and skips its cost."""

    map: str = "stage5"
    stage: int = 5
    profile: str | tuple = "lite"
    env: dict | None = None
    noise_sigma: float = 0.0
    action_delay: int = 0
    visibility_gate: bool = False
    state: bool = True
    device: str = "cpu"


def game_options(values: dict) -> GameOptions:
    """`GameOptions` from keyword arguments; an unknown one is one line naming the known ones."""
    known = [f.name for f in dataclasses.fields(GameOptions)]
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise IntegrationError(f"unknown argument(s) {unknown}; the game takes {known}")
    return GameOptions(**values)


def run_config(options: GameOptions):
    """The run config (`pursuit.config.Config` defaults) the env is built from."""
    profile = options.profile if isinstance(options.profile, str) else "full"
    cfg = scripted_config("pettingzoo", profile)
    if not isinstance(options.profile, str):
        cfg.baseline.blocks = [str(b) for b in options.profile]
    cfg.env = OmegaConf.merge(cfg.env, {"map": options.map, "stage": int(options.stage)}, options.env or {})
    # make_env computes the critic's state only for a centralised critic (PursuitEnv(critic_state=)).
    cfg.algorithm.critic = "centralised" if options.state else "decentralised"
    cfg.train.curriculum.visibility_gate = bool(options.visibility_gate)
    return cfg


def make_torchrl_env(options: GameOptions, num_envs: int) -> TransformedEnv:
    """The batched TorchRL env of ``options``: `builders.make_env` (the gate only with
    ``visibility_gate``), then noise and delay as `evaluate.make_eval_env` adds them."""
    env = make_env(run_config(options), num_envs, options.device, training=bool(options.visibility_gate))
    return add_perturbations(env, options.noise_sigma, options.action_delay)


class PursuitVecEnv:
    """``num_envs`` games stepped as one batch; numpy arrays in and out.

    Arrays: observations float32 ``[E, n_agents, obs_dim]``, actions float32 ``[E, n_agents, 4]``
    in [-1, 1], rewards float32 ``[E, n_agents]``, terminated / truncated bool ``[E]`` (kept
    apart: a capture or a crash terminates, the time limit truncates), ``state()`` float32
    ``[E, 338]``.

    ``autoreset`` (default): a sub-env whose episode ended is reset within the same ``step``
    (TorchRL's ``step_and_maybe_reset``); the returned observation is its new episode's first, and
    ``infos["final_observation"]`` holds the last one of the ended episodes (all rows; read those
    where terminated | truncated). With ``autoreset=False`` an ended sub-env must be reset by
    ``reset()`` before the next step.

    ``infos`` holds the root info (``ENV_INFO``, arrays ``[E]``) of the step; ``agent_info=True``
    adds the per-agent flags and reward terms (arrays ``[E, n_agents]``) at some cost per step.
    """

    def __init__(self, num_envs: int, options: GameOptions | None = None, *, autoreset: bool = True,
                 agent_info: bool = False, **kwargs):
        if options is None:
            options = game_options(kwargs)
        elif kwargs:
            raise IntegrationError(f"give GameOptions or keyword arguments, not both ({sorted(kwargs)})")
        self.options = options
        self.num_envs = int(num_envs)
        self.autoreset = bool(autoreset)
        self.agent_info = bool(agent_info)
        self.config = run_config(options)  # the run config (env, profile) it was built from
        self.env = make_torchrl_env(options, self.num_envs)
        spec = self.env.full_observation_spec
        self.n_agents, self.obs_dim = spec[OBS].shape[-2:]
        self.state_dim = spec[STATE].shape[-1]
        self.action_dim = self.env.full_action_spec[ACTION].shape[-1]
        self._td = None

    @property
    def base_env(self):
        """The `PursuitEnv` under the transforms (its game state, renderer hooks)."""
        return self.env.base_env

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start every sub-env afresh; ``(observations, infos)``. ``seed`` seeds the game and the
        transforms' streams (the same seed, the same episodes); ``options`` may hold ``"stage"``
        (1-5, the curriculum stage from this episode on)."""
        unknown = sorted(set(options or {}) - {"stage"})
        if unknown:
            raise IntegrationError(f"unknown reset option(s) {unknown}; only 'stage' is one (the map and "
                                   f"the observation profile are constructor arguments)")
        if options and "stage" in options:
            set_stage(self.env, int(options["stage"]))
        if seed is not None:
            reseed(self.env, int(seed))
        with torch.no_grad():
            self._td = self.env.reset()
        return self._array(self._td.get(OBS)), self._infos(self._td)

    def step(self, actions):
        """Apply ``actions`` [E, n_agents, 4]; ``(obs, rewards, terminated, truncated, infos)``."""
        if self._td is None:
            raise IntegrationError("call reset() before step()")
        shape = (self.num_envs, self.n_agents, self.action_dim)
        action = torch.as_tensor(np.asarray(actions, dtype=np.float32), device=self.env.device)
        if tuple(action.shape) != shape:
            raise IntegrationError(f"actions must have shape {shape} (sub-envs, agents, action dims), "
                                   f"got {tuple(action.shape)}")
        td = self._td.set(ACTION, action)
        with torch.no_grad():
            if self.autoreset:
                td, self._td = self.env.step_and_maybe_reset(td)
            else:
                td = self.env.step(td)
                self._td = td["next"].exclude(REWARD, INFO, AGENT_INFO, "done", "terminated", "truncated")
        nxt = td["next"]
        infos = self._infos(nxt)
        obs = self._array(self._td.get(OBS))
        if self.autoreset:
            infos["final_observation"] = self._array(nxt.get(OBS))
        return (obs, self._array(nxt.get(REWARD)).reshape(self.num_envs, self.n_agents),
                self._array(nxt.get("terminated")).reshape(self.num_envs),
                self._array(nxt.get("truncated")).reshape(self.num_envs), infos)

    def state(self) -> np.ndarray:
        """The centralised state [E, 338] of the current observations (zero with ``state=False``)."""
        if self._td is None:
            raise IntegrationError("call reset() before state()")
        return self._array(self._td.get(STATE))

    def set_stage(self, stage: int) -> None:
        """The curriculum stage from now on (evader speed, capture radius, gate tau)."""
        set_stage(self.env, int(stage))

    def close(self) -> None:
        self.env.close()

    def _infos(self, td) -> dict:
        """The root info [E] and, with ``agent_info``, the per-agent info [E, n_agents] of ``td``
        (a reset's reads as no events: zero flags and rewards)."""
        infos = {k: self._array(td.get((INFO, k))).reshape(self.num_envs) for k in ENV_INFO}
        if self.agent_info:
            agent = td.get(AGENT_INFO)
            shape = (self.num_envs, self.n_agents)
            infos |= {k: self._array(agent.get(k)).reshape(shape) for k in agent.keys()}
        return infos

    @staticmethod
    def _array(tensor: torch.Tensor) -> np.ndarray:
        # A copy: torchrl writes into a step's outputs in place on the next (partial) reset.
        return tensor.detach().cpu().numpy().copy()
