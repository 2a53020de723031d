"""The paper's perturbations and observation profiles as TorchRL transforms (docs/transforms.md).

All four act on a batched ``PursuitEnv`` inside a ``TransformedEnv``, in any order:
``ObservationMask`` (profile), ``ObservationNoise`` (sensor noise), ``ActionDelay`` (actuation
delay) and ``VisibilityGate`` (training-only withholding of the target channels).
"""

from pursuit.transforms._channels import (
    ACTION_KEY,
    EXPLORED_KEY,
    OBS_KEY,
    TransformConfigError,
)
from pursuit.transforms.delay import ActionDelay
from pursuit.transforms.gate import VisibilityGate
from pursuit.transforms.observation import ObservationMask, ObservationNoise, resolve_profile

__all__ = [
    "ACTION_KEY",
    "EXPLORED_KEY",
    "OBS_KEY",
    "ActionDelay",
    "ObservationMask",
    "ObservationNoise",
    "TransformConfigError",
    "VisibilityGate",
    "resolve_profile",
]
