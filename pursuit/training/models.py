"""Actor and critic builders: torchrl modules only, nothing about the game.

- Actor: ``MultiAgentMLP`` (one set of parameters for all agents, each agent reading its own
  observation) → ``NormalParamExtractor`` → ``ProbabilisticActor`` with a ``TanhNormal`` over the
  4-D action in [-1, 1]. The recurrent variant puts a torchrl ``GRUModule`` in front of the MLP head.
- Critic: decentralised (IPPO): ``MultiAgentMLP(centralised=False, share_params=True)`` on each
  agent's observation. Centralised (MAPPO): the same network on the global ``"state"`` with the
  agent's one-hot index appended, so the shared network can still give each agent its own value
  (the rewards are per agent). Project choice: the MAPPO paper's "state + agent id" input.
"""

from __future__ import annotations

import math

import torch
import torch.distributions as D
from tensordict import TensorDict
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictModuleBase, TensorDictSequential
from torch import nn
from torchrl.data import Composite, Unbounded
from torchrl.envs import TensorDictPrimer
from torchrl.modules import MLP, GRUModule, IndependentNormal, MultiAgentMLP, ProbabilisticActor, TanhNormal

from pursuit.baselines.guidance import GuidancePrior  # noqa: F401  (the residual actor's prior)
from pursuit.config import choices
from pursuit.env.keys import ACTION, FEATURES, HIDDEN, LOC, OBS, RESIDUAL, SCALE, STATE, VALUE  # noqa: F401 (re-exported)
from pursuit.training.activations import FastTanh

ACTIVATIONS = choices.ACTIVATIONS


def activation_class(model_cfg) -> type[nn.Module]:
    """``model.activation``'s module; tanh is ``FastTanh`` under ``model.fast_tanh`` (the same
    function, cheaper on a CPU: pursuit.training.activations)."""
    if model_cfg.activation == "tanh" and model_cfg.get("fast_tanh", False):
        return FastTanh
    return ACTIVATIONS[model_cfg.activation]


class AgentsGRU(TensorDictModuleBase):
    """A torchrl ``GRUModule`` run over every agent of the ``agents`` group.

    ``GRUModule`` treats the last batch dim as time in recurrent mode, while a collected batch is
    laid out ``[..., time, agent]``. This wrapper only moves the agent dim in front of time and
    back, and expands the root ``is_init`` flag to every agent; the recurrence is torchrl's.
    The hidden state is read from ``("agents", "rnn_hidden")`` and written to
    ``("next", "agents", "rnn_hidden")``, where the env's primer and ``step_mdp`` expect it.
    """

    def __init__(self, input_size: int, hidden_size: int, num_layers: int, device=None):
        super().__init__()
        self.gru = GRUModule(input_size=input_size, hidden_size=hidden_size, num_layers=num_layers,
                             in_keys=["x", "h", "is_init"], out_keys=["y", ("next", "h")], device=device)
        self.in_keys = [OBS, HIDDEN, "is_init"]
        self.out_keys = [FEATURES, ("next", *HIDDEN)]

    def forward(self, tensordict):
        obs = tensordict.get(OBS)
        hidden = tensordict.get(HIDDEN, None)
        is_init = tensordict.get("is_init")
        n_agents = obs.shape[-2]
        recurrent = self.gru.recurrent_mode
        if recurrent:  # [..., T, n, F] -> [..., n, T, F]
            obs = obs.movedim(-2, -3)
            hidden = hidden.movedim(-3, -4) if hidden is not None else None
            is_init = is_init.unsqueeze(-3).expand(*obs.shape[:-1], 1)
        else:
            is_init = is_init.unsqueeze(-2).expand(*obs.shape[:-1], 1)
        sub = TensorDict({"x": obs, "is_init": is_init}, batch_size=obs.shape[:-1])
        if hidden is not None:
            sub.set("h", hidden)
        sub = self.gru(sub)
        features, next_hidden = sub.get("y"), sub.get(("next", "h"))
        if recurrent:
            features, next_hidden = features.movedim(-3, -2), next_hidden.movedim(-4, -3)
        assert features.shape[-2] == n_agents
        tensordict.set(FEATURES, features)
        tensordict.set(("next", *HIDDEN), next_hidden)
        return tensordict


class ResidualCommand(nn.Module):
    """The ``action`` form of the residual actor (``model.prior_form=action``, SPEC §10):

        mean = command(o) + residual_scale * tanh(net(o)),   action ~ Normal(mean, explore_std)

    The residual is added after the squash, so the exploration is ``explore_std`` in action units
    on every axis, a saturated one included (the env clips the action to [-1, 1], as CleanRL's PPO
    does, so the stored action and its log-probability are the sampled ones). The std is a constant
    of the config, state-independent, so it cannot collapse. With the head's last layer at zero an
    untrained actor's greedy action is the command exactly, i.e. GUIDANCE.

    ``min_std`` > 0 (``model.min_std``) makes the std learned instead: one state-independent
    log-std per action axis, starting at ``explore_std`` and held at or above ``min_std`` (the
    gradient stops at the floor), as PPO's usual Gaussian head does without the floor."""

    def __init__(self, prior: GuidancePrior, residual_scale: float, explore_std: float,
                 min_std: float = 0.0, action_dim: int = 4, brake_residual: bool = False):
        super().__init__()
        self.prior = prior
        self.brake_residual = bool(brake_residual)
        self.residual_scale = float(residual_scale)
        self.min_std = float(min_std)
        if self.min_std > 0:
            self.log_std = nn.Parameter(torch.full((action_dim,), math.log(float(explore_std))))
        else:
            self.register_buffer("std", torch.tensor(float(explore_std)))

    def set_std(self, std: float) -> None:
        """The constant std, in place (``model.explore_std_final`` anneals it between batches)."""
        if self.min_std > 0:
            raise ValueError("a learned std (model.min_std > 0) is not set from outside")
        self.std.fill_(float(std))

    def forward(self, observation: torch.Tensor, net: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        residual = self.residual_scale * torch.tanh(net)
        if self.brake_residual:
            # model.brake_residual: the prior's braking acts on command + residual, so the residual
            # cannot fly into what the braking keeps the prior out of; at a zero residual it is
            # the braked command, GUIDANCE, as before.
            loc = self.prior.brake(observation, self.prior.bare_command(observation) + residual)
        else:
            loc = self.prior.command(observation) + residual
        if self.min_std > 0:
            return loc, self.log_std.exp().clamp_min(self.min_std).expand_as(loc)
        return loc, self.std.expand_as(loc)


class ClippedNormal(D.Distribution):
    """A Normal whose samples are clipped to [low, high], with the likelihood of the clipped value
    (a censored Normal), independent over the last dim: the action the env executes, with its
    probability. A sample at a bound carries the Normal's mass beyond it, P(x >= high) =
    Phi((loc - high) / scale), so every sample the clip maps to the same action has the same
    log-probability and moves the mean the same way; with a plain Normal and the env clipping, those
    samples differ in log-probability but not in outcome, and their gradient on a saturated axis is
    pure noise (Fujita and Maeda, "Clipped Action Policy Gradient", 2018). torchrl's TruncatedNormal
    renormalises inside the box instead (it is not the env's clip) and its deterministic_sample
    leaves the box for a loc beyond it, so it is not used. ``model.action_likelihood=clipped``."""

    arg_constraints: dict = {}
    has_rsample = True

    def __init__(self, loc: torch.Tensor, scale: torch.Tensor, low: float = -1.0, high: float = 1.0):
        self.loc, self.scale = torch.broadcast_tensors(loc, scale)
        self.low, self.high = float(low), float(high)
        super().__init__(batch_shape=self.loc.shape[:-1], event_shape=self.loc.shape[-1:],
                         validate_args=False)

    def rsample(self, sample_shape=()) -> torch.Tensor:
        shape = self._extended_shape(torch.Size(sample_shape))
        noise = torch.randn(shape, dtype=self.loc.dtype, device=self.loc.device)
        return (self.loc + self.scale * noise).clamp(self.low, self.high)

    def log_prob(self, value: torch.Tensor) -> torch.Tensor:
        z = (value - self.loc) / self.scale
        inside = -0.5 * z * z - self.scale.log() - 0.5 * math.log(2 * math.pi)
        above = torch.special.log_ndtr((self.loc - self.high) / self.scale)
        below = torch.special.log_ndtr((self.low - self.loc) / self.scale)
        lp = torch.where(value >= self.high, above, torch.where(value <= self.low, below, inside))
        return lp.sum(-1)

    # No entropy(): a censored Normal mixes a density and point masses, so it has no closed form;
    # torchrl's PPO losses then estimate it from a sample (it is logged; the preset's coefficient
    # is 0).

    @property
    def deterministic_sample(self) -> torch.Tensor:
        return self.loc.clamp(self.low, self.high)

    @property
    def mode(self) -> torch.Tensor:
        return self.deterministic_sample

    @property
    def mean(self) -> torch.Tensor:
        return self.deterministic_sample


def make_actor(model_cfg, obs_dim: int, n_agents: int, action_spec, device="cpu",
               prior: GuidancePrior | None = None) -> ProbabilisticActor:
    """The stochastic policy; ``action_spec`` is the env's (full) action spec. With ``prior`` the
    actor is residual, in the form ``model_cfg.prior_form`` names: ``action`` (``ResidualCommand``,
    a Normal around the command plus a bounded residual) or ``pre_tanh`` (the prior's offset added
    to a TanhNormal's loc)."""
    action_dim = action_spec[ACTION].shape[-1]
    activation = activation_class(model_cfg)
    residual = prior is not None and model_cfg.prior_form == "action"
    if model_cfg.name == "gru":
        head_inputs, head_key = model_cfg.gru_hidden, FEATURES
    else:
        head_inputs, head_key = obs_dim, OBS
    mlp = MultiAgentMLP(n_agent_inputs=head_inputs, n_agent_outputs=(1 if residual else 2) * action_dim,
                        n_agents=n_agents, centralized=False, share_params=True,
                        num_cells=list(model_cfg.actor_cells), activation_class=activation, device=device)
    if residual:
        # The last layer starts at zero, so the untrained residual is zero and the actor is GUIDANCE.
        # (MultiAgentMLP keeps its weights in ``params``, keyed by the Sequential's layer index.)
        last = max(mlp.params.keys(), key=int)
        with torch.no_grad():
            mlp.params[last].zero_()
        head = TensorDictModule(mlp, in_keys=[head_key], out_keys=[RESIDUAL])
        tail = TensorDictModule(
            ResidualCommand(prior, model_cfg.residual_scale, model_cfg.explore_std, model_cfg.min_std,
                            action_dim, brake_residual=model_cfg.get("brake_residual", False)).to(device),
            in_keys=[OBS, RESIDUAL], out_keys=[LOC, SCALE],
        )
    else:
        head = TensorDictModule(
            # model.init_std: the std (before the tanh) where the network outputs zero, i.e. at
            # initialisation. Default 1.0, torchrl's; lower values trained into hovering
            # (docs/training.md).
            nn.Sequential(mlp, NormalParamExtractor(scale_mapping=f"biased_softplus_{model_cfg.init_std}")),
            in_keys=[head_key],
            out_keys=[LOC, SCALE],
        )
        tail = None if prior is None else TensorDictModule(prior.to(device), in_keys=[OBS, LOC],
                                                           out_keys=[LOC])
    modules = [head] + ([tail] if tail is not None else [])
    if model_cfg.name == "gru":
        modules.insert(0, AgentsGRU(obs_dim, model_cfg.gru_hidden, model_cfg.gru_layers, device))
    module = TensorDictSequential(*modules) if len(modules) > 1 else head
    if residual:
        dist = {"normal": IndependentNormal, "clipped": ClippedNormal}[model_cfg.action_likelihood]
        return ProbabilisticActor(module=module, spec=action_spec, in_keys=[LOC, SCALE], out_keys=[ACTION],
                                  distribution_class=dist, return_log_prob=True)
    bounds = action_spec[ACTION].space
    return ProbabilisticActor(
        module=module,
        spec=action_spec,
        in_keys=[LOC, SCALE],
        out_keys=[ACTION],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": bounds.low[(0,) * (bounds.low.ndim - 1)].to(device),
                             "high": bounds.high[(0,) * (bounds.high.ndim - 1)].to(device)},
        return_log_prob=True,
    )


def make_critic(model_cfg, critic: str, obs_dim: int, state_dim: int, n_agents: int,
                device="cpu") -> TensorDictModule:
    """Per-agent values at ``("agents", "state_value")`` [..., n_agents, 1].

    ``decentralised`` (IPPO): one shared network on each agent's own observation. ``centralised``
    (MAPPO): one network reads the global state once per frame and outputs one value per agent
    (the per-agent CGCA rewards need per-agent values). The earlier form, the state plus each
    agent's one-hot index run once per agent, put four rows per frame through the critic for the
    same values; it is gone (issue 16)."""
    activation = activation_class(model_cfg)
    if critic == "centralised":
        mlp = MLP(in_features=state_dim, out_features=n_agents, num_cells=list(model_cfg.critic_cells),
                  activation_class=activation, device=device)
        return TensorDictModule(nn.Sequential(mlp, nn.Unflatten(-1, (n_agents, 1))), in_keys=[STATE],
                                out_keys=[VALUE])
    mlp = MultiAgentMLP(n_agent_inputs=obs_dim, n_agent_outputs=1, n_agents=n_agents, centralized=False,
                        share_params=True, num_cells=list(model_cfg.critic_cells),
                        activation_class=activation, device=device)
    return TensorDictModule(mlp, in_keys=[OBS], out_keys=[VALUE])


def make_recurrent_primer(model_cfg, n_agents: int) -> TensorDictPrimer | None:
    """The env transform that zero-initialises the GRU state at reset (None for feed-forward)."""
    if model_cfg.name != "gru":
        return None
    # Nested in an ``agents`` Composite of shape [n_agents], so the primed ``agents`` entry carries
    # the agent dim the collector's stacked buffer expects even before the env writes into it.
    hidden = Unbounded(shape=(n_agents, model_cfg.gru_layers, model_cfg.gru_hidden))
    return TensorDictPrimer(
        Composite({HIDDEN[0]: Composite({HIDDEN[1]: hidden}, shape=(n_agents,))}), expand_specs=True
    )
