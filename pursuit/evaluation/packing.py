"""Packing: the settings of a sweep played side by side in one batch (`pursuit-eval pack=true`).

A batch runs as long as its longest episode, and a few of every 200 episodes go to the 3,000-step
limit, so a setting evaluated alone costs about 3,000 batched steps whatever its episode count
(docs/evaluation.md). Packed, the K settings of a sweep share one env of K x n sub-envs, block k
playing setting k: the evader speed and the yaw-rate cap are per-sub-env game parameters
(`PursuitEnv.set_sub_env_params`), the noise sigma and the action delay per-sub-env transform
buffers (`ObservationNoise.set_sub_env_sigma`, `ActionDelay.set_sub_env_delay`), and the long tail
is paid once per sweep. Every block starts from the same n episodes (`PursuitEnv.repeat_spawns`),
as every setting run alone from one seed does; the random draws after the reset differ from a
setting run alone (they are drawn for K x n sub-envs), so a packed sweep is another sample of the
same episodes' distribution, reproducible from its seed. The map is not a per-sub-env parameter:
the zero-shot suite runs one map at a time.
"""

from __future__ import annotations

import torch
from torchrl.envs import EnvBase

from pursuit.evaluation.config import Setting
from pursuit.transforms import ActionDelay, ObservationNoise

PACKABLE = ("evader_speed", "yaw_rate_max", "noise_sigma", "action_delay")  # suite parameters
_GAME = ("evader_speed", "yaw_rate_max")  # per-sub-env game parameters; the rest are transforms


def can_pack(parameter: str, settings: list[Setting], env_overrides: dict | None) -> bool:
    """Several settings of a packable parameter that the user's `env.*` overrides leave swept."""
    overridden = (env_overrides or {}).get(parameter) is not None
    return parameter in PACKABLE and len(settings) > 1 and not overridden


def packed_setting(settings: list[Setting]) -> Setting:
    """The setting an env of the packed batch is built from: the first setting's game, the largest
    noise sigma and delay (so both transforms are in the stack; each sub-env gets its own below)."""
    first = settings[0]
    return Setting(
        "packed", None, dict(first.env_overrides),
        noise_sigma=max(s.noise_sigma for s in settings),
        action_delay=max(s.action_delay for s in settings),
    )  # fmt: skip


def setting_values(parameter: str, settings: list[Setting], env_configs) -> list[float]:
    """Each setting's value of the swept parameter, as the setting run alone would use it."""
    if parameter == "noise_sigma":
        return [s.noise_sigma for s in settings]
    if parameter == "action_delay":
        return [s.action_delay for s in settings]
    return [float(cfg[parameter]) for cfg in env_configs]


def _transform(env: EnvBase, kind: type):
    found = [t for t in getattr(env, "transform", ()) if isinstance(t, kind)]
    if len(found) != 1:
        raise RuntimeError(f"packing needs exactly one {kind.__name__} in the eval env, found {len(found)}")
    return found[0]


def apply_packing(env: EnvBase, parameter: str, values: list[float], block: int) -> None:
    """Give block k of ``env``'s sub-envs (``block`` each) the value ``values[k]``, and make every
    block start from the same episodes."""
    rows = torch.tensor(values, device=env.device).repeat_interleave(block)
    base = env.base_env
    if rows.shape[0] != base.num_envs:
        raise RuntimeError(f"{len(values)} settings x {block} episodes need {rows.shape[0]} sub-envs")
    base.repeat_spawns(block)
    if parameter in _GAME:
        base.set_sub_env_params(**{parameter: rows.float()})
    elif parameter == "noise_sigma":
        _transform(env, ObservationNoise).set_sub_env_sigma(rows.float())
    elif parameter == "action_delay":
        _transform(env, ActionDelay).set_sub_env_delay(rows.long())
    else:
        raise RuntimeError(f"{parameter!r} cannot be packed; packable: {PACKABLE}")


def split_outcome(outcome: dict[str, torch.Tensor], count: int, block: int) -> list[dict[str, torch.Tensor]]:
    """The per-setting outcomes of a packed batch: block k holds sub-envs k*block .. (k+1)*block-1."""
    return [{k: v[i * block : (i + 1) * block] for k, v in outcome.items()} for i in range(count)]
