"""Each named choice of the training config, defined once: the config validates a name against
these tables and the builders read the class from them (a new choice is one entry here)."""

from __future__ import annotations

from torch import nn
from torchrl.modules import PopArtValueNorm, RunningValueNorm
from torchrl.objectives import IPPOLoss, MAPPOLoss

LOSSES = {"ippo": IPPOLoss, "mappo": MAPPOLoss}  # algorithm.name
CRITICS = ("decentralised", "centralised")  # algorithm.critic: the value sees one observation, or the state
CRITIC_LOSS_TYPES = ("l1", "l2", "smooth_l1")  # algorithm.loss_critic_type (torchrl's names)
VALUE_NORMS = {"none": None, "popart": PopArtValueNorm, "running": RunningValueNorm}  # algorithm.value_norm
ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU}  # model.activation
MODELS = ("mlp", "gru")  # model.name
PRIOR_FORMS = ("action", "pre_tanh")  # model.prior_form
PRIORS = ("guidance", "intercept", "apf_pn_g")  # model.prior (pursuit.baselines.priors.PRIORS)
ACTION_LIKELIHOODS = ("normal", "clipped")  # model.action_likelihood
LR_SCHEDULES = ("constant", "linear", "cosine", "adaptive")  # train.lr_schedule
UPDATE_DTYPES = ("float32", "bfloat16", "auto")  # train.update_dtype: the PPO update's matrix products
LOGGERS = ("wandb", "csv", "tensorboard", "none")  # logger.backend (torchrl's loggers)
