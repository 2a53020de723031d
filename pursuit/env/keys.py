"""The tensordict keys of the env, its transforms, the models and the losses: one vocabulary.

The env writes the ``agents`` group (observation, reward, per-agent info) and the root ``state``
(the centralised critic's input) and ``info``; the policy writes the action and its log-prob; the
critic writes the per-agent value. Every module names these through this file.
"""

from __future__ import annotations

GROUP = "agents"
OBS = (GROUP, "observation")
ACTION = (GROUP, "action")
REWARD = (GROUP, "reward")
LOG_PROB = (GROUP, "action_log_prob")
AGENT_INFO = (GROUP, "info")
STATE = "state"
INFO = "info"
EXPLORED = (INFO, "explored_ratio")
CHASE_START = (INFO, "chase_start")  # the episode began mid-chase (training's chase starts)
# Model internals
LOC, SCALE = (GROUP, "loc"), (GROUP, "scale")
RESIDUAL = (GROUP, "residual")  # the residual actor's network output, before its tanh
FEATURES = (GROUP, "features")
HIDDEN = (GROUP, "rnn_hidden")
VALUE = (GROUP, "state_value")
