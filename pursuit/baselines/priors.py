"""The residual actor's priors by name (``model.prior``): the command an untrained actor flies.

``guidance`` (GUIDANCE, baselines/guidance.py) follows the geodesic guidance; ``intercept``
(INTERCEPT, baselines/intercept.py) adds proportional-navigation lead on the target while it is
tracked; ``apf_pn_g`` (baselines/apf_pn_prior.py) is APF+PN+G's potential-field controller on
the actor's observation. Each is also a scripted baseline of the same name (baselines/registry.py)."""

from __future__ import annotations

from pursuit.baselines.apf_pn_prior import make_apf_pn_prior
from pursuit.baselines.guidance import GuidancePrior
from pursuit.baselines.guidance import make_prior as make_guidance_prior
from pursuit.baselines.intercept import make_intercept_prior

PRIORS = {"guidance": make_guidance_prior, "intercept": make_intercept_prior, "apf_pn_g": make_apf_pn_prior}


def make_prior(env_config, model_config, blocks) -> GuidancePrior:
    """The prior ``model_config.prior`` names (default ``guidance``) over the observation of ``blocks``."""
    name = model_config.get("prior", "guidance")
    if name not in PRIORS:
        raise ValueError(f"model.prior={name!r} is not a prior; use one of {sorted(PRIORS)}")
    return PRIORS[name](env_config, model_config, blocks)
