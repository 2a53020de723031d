"""The game as a PettingZoo ``ParallelEnv`` (the ``pettingzoo`` extra): the way in for RLlib,
SuperSuit / Stable-Baselines3, CleanRL-style scripts and most published MARL code.

    from pursuit.integrations.pettingzoo import PursuitParallelEnv

    env = PursuitParallelEnv(map="tiny", stage=1, profile="lite")
    obs, infos = env.reset(seed=0)
    while env.agents:
        actions = {agent: env.action_space(agent).sample() for agent in env.agents}
        obs, rewards, terminations, truncations, infos = env.step(actions)

One sub-env of `pursuit.integrations.vector.PursuitVecEnv` (the same TorchRL env stack as
``pursuit-eval``), so the same seed gives the same episode as there. The four pursuers act
together and their episode ends together: a capture or a crash terminates every agent, the time
limit truncates every agent, and ``agents`` is then empty until ``reset``. Spaces are Gymnasium
``Box``es from the TorchRL specs: the observation the profile's (unbounded float32), the action
``[-1, 1]^4`` (body-frame velocity command and yaw rate, SPEC §5), and ``state_space`` the 338-D
centralised critic state that ``state()`` returns.

Each agent's info holds the step's outcome (``ENV_INFO``: success, collision, timeout, the team's
return...) and its own flags (capture, crash, alive, distance, reward terms), as numbers.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict

from pursuit.baselines.registry import SCRIPTED
from pursuit.env.keys import ACTION, OBS
from pursuit.extras import require_extra
from pursuit.integrations.vector import ENV_INFO, IntegrationError, PursuitVecEnv, game_options

# The optional extra, after its check, so a missing one is one line naming it.
require_extra("pettingzoo", "pettingzoo", "pursuit.integrations.pettingzoo")
from gymnasium.spaces import Box  # noqa: E402  (pettingzoo brings gymnasium)
from pettingzoo import ParallelEnv  # noqa: E402

AGENT_PREFIX = "pursuer"


class PursuitParallelEnv(ParallelEnv):
    """4 pursuers chase one evader in a voxel city, as a PettingZoo ``ParallelEnv``.

    Args:
        map, stage, profile, env, noise_sigma, action_delay, visibility_gate, state, device: the
            game (`pursuit.integrations.vector.GameOptions`): the map name (``"stage5"``,
            ``"tiny"``, a zero-shot ``"canyon_0.16"`` or a ``.npz`` path), the curriculum stage
            1-5, the observation profile, ``env`` config overrides, and the evaluation suites'
            sensor noise and action delay.
        render_mode: None or ``"rgb_array"`` (a top-down image: buildings grey, pursuers blue,
            the evader red).
    """

    metadata = {"name": "pursuit_v0", "render_modes": ["rgb_array"], "is_parallelizable": True}

    def __init__(self, *, render_mode: str | None = None, **options):
        if render_mode not in (None, "rgb_array"):
            raise IntegrationError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self._vec = PursuitVecEnv(1, game_options(options), autoreset=False, agent_info=True)
        n = self._vec.n_agents
        self.possible_agents = [f"{AGENT_PREFIX}_{i}" for i in range(n)]
        self.agents: list[str] = []
        self._index = {agent: i for i, agent in enumerate(self.possible_agents)}
        self.observation_spaces = {a: _box(self._vec.obs_dim) for a in self.possible_agents}
        self.action_spaces = {a: _box(self._vec.action_dim, -1.0, 1.0) for a in self.possible_agents}
        self.state_space = _box(self._vec.state_dim)

    # The same space object on every call (PettingZoo's API test checks it; seeding a space needs it).
    def observation_space(self, agent):
        return self.observation_spaces[agent]

    def action_space(self, agent):
        return self.action_spaces[agent]

    @property
    def torchrl_env(self):
        """The TorchRL env underneath (one sub-env)."""
        return self._vec.env

    def reset(self, seed: int | None = None, options: dict | None = None):
        """A new episode; ``options`` may hold ``"stage"`` (1-5). Other keys are an error, except
        PettingZoo's API test's placeholder ``{"options": ...}``, which is ignored."""
        options = {k: v for k, v in (options or {}).items() if k != "options"}
        obs, infos = self._vec.reset(seed=seed, options=options)
        self.agents = list(self.possible_agents)
        return self._per_agent(obs[0]), self._agent_infos(infos)

    def step(self, actions: dict):
        if not self.agents:
            raise IntegrationError("the episode has ended (no agents left); call reset() before step()")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise IntegrationError(f"step needs an action for every agent; missing {missing}")
        batch = np.stack([np.asarray(actions[a], dtype=np.float32) for a in self.possible_agents])[None]
        obs, rewards, terminated, truncated, infos = self._vec.step(batch)
        term, trunc = bool(terminated[0]), bool(truncated[0])
        out = (self._per_agent(obs[0]), {a: float(rewards[0, i]) for a, i in self._index.items()},
               dict.fromkeys(self.possible_agents, term), dict.fromkeys(self.possible_agents, trunc),
               self._agent_infos(infos))
        if term or trunc:
            self.agents = []
        return out

    def state(self) -> np.ndarray:
        return self._vec.state()[0]

    def render(self):
        if self.render_mode is None:
            return None
        return top_down(self._vec.base_env)

    def close(self):
        self._vec.close()

    def _agent_infos(self, infos: dict) -> dict:
        """Per agent: the step's outcome (shared) and its own entries, as Python numbers (the same
        keys after a reset as after a step, which TorchRL's ``PettingZooWrapper`` reads its specs from)."""
        infos = {k: v[0] for k, v in infos.items() if k != "final_observation"}
        outcome = {k: infos[k].item() for k in ENV_INFO}
        own = [k for k in infos if k not in ENV_INFO]
        return {a: {**outcome, **{k: infos[k][i].item() for k in own}} for a, i in self._index.items()}

    def _per_agent(self, rows: np.ndarray) -> dict:
        return {a: rows[i] for a, i in self._index.items()}


def scripted_policy(name: str, env: PursuitParallelEnv):
    """A scripted baseline of `pursuit.baselines.registry` (``"guidance"``, ``"apf_pn"``...) acting
    through the wrapper: a function from the observations dict to the actions dict. The env must
    read the baseline's profile and fly its guidance (``guidance``: ``profile="lite"``; ``apf_pn``:
    ``profile="full", env={"guidance": "euclidean"}``), as ``pursuit-eval`` builds them."""

    if name not in SCRIPTED:
        raise IntegrationError(f"unknown scripted baseline {name!r}; use one of {sorted(SCRIPTED)}")
    entry, cfg = SCRIPTED[name], env._vec.config
    if cfg.baseline.blocks is not None or cfg.baseline.profile != entry.profile \
            or cfg.env.guidance != entry.guidance:
        raise IntegrationError(f"{name} reads profile {entry.profile!r} with guidance {entry.guidance!r}; "
                               f"build the env with profile={entry.profile!r}, env={{'guidance': "
                               f"{entry.guidance!r}}}")
    module = entry.make(env.torchrl_env, cfg.env, cfg)
    agents = env.possible_agents

    def act(observations: dict) -> dict:
        obs = torch.as_tensor(np.stack([observations[a] for a in agents]))[None]
        with torch.no_grad():
            action = module(TensorDict({OBS: obs}, batch_size=[1])).get(ACTION)[0].numpy()
        return {a: action[i] for i, a in enumerate(agents)}

    return act


def _box(dim: int, low: float = -np.inf, high: float = np.inf) -> Box:
    return Box(low=low, high=high, shape=(int(dim),), dtype=np.float32)


def top_down(base_env, pixels_per_voxel: int = 4) -> np.ndarray:
    """An RGB image [H, W, 3] uint8 of the first sub-env seen from above: a numpy raster, no plot
    (``pursuit-render`` draws the 3D episode)."""
    voxel_map = base_env.voxel_map
    occupied = voxel_map.occupancy.any(-1).numpy()  # [X, Y]
    image = np.where(occupied[..., None], 110, 245).astype(np.uint8).repeat(3, -1)
    state = base_env.render_state()

    def dot(pos, colour):
        x, y = (np.floor(pos[:2].numpy() / voxel_map.voxel_size)).astype(int)
        image[max(x - 1, 0):x + 2, max(y - 1, 0):y + 2] = colour

    for pos, alive in zip(state["pursuer_pos"][0], state["alive"][0]):
        dot(pos, (40, 90, 220) if bool(alive) else (120, 120, 160))
    dot(state["evader_pos"][0], (220, 40, 40))
    # Rows as y from the top, so the image reads as a map (x to the right, y up).
    return np.ascontiguousarray(np.flipud(image.transpose(1, 0, 2)).repeat(pixels_per_voxel, 0)
                                .repeat(pixels_per_voxel, 1))
