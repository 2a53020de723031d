"""Observation profiles and sensor noise: ``ObservationMask`` and ``ObservationNoise``."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torchrl.data import Bounded, Unbounded

from pursuit.env.layout import BLOCKS, OBS_DIM, OBS_LAYOUT, PROFILES, indices
from pursuit.transforms._channels import (
    MAX_SLICE_RUNS,
    OBS_KEY,
    ChannelTransform,
    TransformConfigError,
    runs,
    select_channels_spec,
)


def resolve_profile(profile: str | Sequence[str]) -> tuple[int, ...]:
    """Layout channels kept by a profile name (``PROFILES``) or by a list of block names (``BLOCKS``)."""
    if isinstance(profile, str):
        if profile not in PROFILES:
            raise TransformConfigError(
                f"unknown observation profile {profile!r}; use one of {list(PROFILES)} "
                f"or a list of block names from {list(BLOCKS)}"
            )
        names = list(PROFILES[profile])
    else:
        names = [str(n) for n in profile]
        unknown = [n for n in names if n not in BLOCKS]
        if unknown:
            raise TransformConfigError(
                f"unknown observation block(s) {unknown} in the profile; known blocks: {list(BLOCKS)}"
            )
        if not names:
            raise TransformConfigError("an observation profile needs at least one block")
    return tuple(indices(names))


class ObservationMask(ChannelTransform):
    """Keep the channels of an observation profile; the actor observation shrinks, ``"state"`` does not.

    Args:
        profile: a name from ``pursuit.env.layout.PROFILES`` (``"full"`` 83-D, ``"lite"`` 50-D =
            SPEC §4's [0:41] + [65:74]) or a list of block names from ``layout.BLOCKS`` (a
            config-only ablation). Channels keep layout order whatever order the list gives.
        observation_key: the key of the actor observation.

    The mask may sit anywhere in the chain: it keeps the profile's channels among those it receives,
    so two masks keep the intersection of their profiles, and transforms after it find their
    channels through ``output_channels``.
    """

    def __init__(self, profile: str | Sequence[str] = "lite", observation_key=OBS_KEY):
        super().__init__(observation_key)
        kept = resolve_profile(profile)
        self.profile = profile if isinstance(profile, str) else tuple(str(n) for n in profile)
        self.__dict__["_kept"] = frozenset(kept)
        self.register_buffer("kept_channels", torch.tensor(kept, dtype=torch.long), persistent=False)
        # Positions, in the received observation, of the kept channels; rebuilt when the chain changes.
        self.register_buffer("positions", torch.empty(0, dtype=torch.long), persistent=False)
        self.__dict__["_positions_for"] = None

    def output_channels(self, channels: tuple[int, ...]) -> tuple[int, ...]:
        return tuple(c for c in channels if c in self._kept)

    def _index(self, width: int, device) -> torch.Tensor:
        channels = self.input_channels(width)
        if self._positions_for != channels:
            kept = [j for j, c in enumerate(channels) if c in self._kept]
            self.positions = torch.tensor(kept, dtype=torch.long, device=device)
            self.__dict__["_positions_for"] = channels
            self.__dict__["_runs"] = runs(kept)
        if self.positions.device != torch.device(device):
            self.positions = self.positions.to(device)
        return self.positions

    def _clear_channel_cache(self) -> None:
        super()._clear_channel_cache()
        self.__dict__["_positions_for"] = None

    def _apply_transform(self, observation: torch.Tensor) -> torch.Tensor:
        index = self._index(observation.shape[-1], observation.device)
        if 0 < len(self._runs) <= MAX_SLICE_RUNS:  # the layout's blocks keep them in a few ranges
            # The same values as index_select(-1, ...), 9x faster at 4,096 sub-envs (2026-12-24).
            return torch.cat([observation[..., a:b] for a, b in self._runs], -1)
        return observation.index_select(-1, index)

    def transform_observation_spec(self, observation_spec):
        key = self.observation_key
        if key not in observation_spec.keys(True, True):
            raise TransformConfigError(f"ObservationMask: the env has no observation {key}")
        spec = observation_spec[key]
        index = self._index(spec.shape[-1], spec.device if spec.device is not None else "cpu")
        observation_spec[key] = select_channels_spec(spec, index, "ObservationMask")
        return observation_spec

    def __repr__(self) -> str:
        return f"ObservationMask(profile={self.profile!r}, dims={len(self._kept)})"


def _noise_channels(blocks: Sequence[str] | None) -> tuple[int, ...]:
    if blocks is None:
        return tuple(indices(b.name for b in OBS_LAYOUT if b.continuous))
    names = [str(n) for n in blocks]
    unknown = [n for n in names if n not in BLOCKS]
    if unknown:
        raise TransformConfigError(f"unknown observation block(s) {unknown} for noise; known: {list(BLOCKS)}")
    discrete = [n for n in names if not BLOCKS[n].continuous]
    if discrete:
        raise TransformConfigError(
            f"noise applies to continuous channels only; remove {discrete} from the noise blocks"
        )
    return tuple(indices(names))


class ObservationNoise(ChannelTransform):
    """Add N(0, sigma^2) to the normalised continuous channels of the actor observation.

    Args:
        sigma: standard deviation, in normalised units (SPEC §9 sweeps 0..0.20). 0 is the identity.
        blocks: names of the blocks to noise; default all continuous blocks (never ``agent_id`` or
            ``mode``, which are one-hot/binary and are rejected if named).
        seed: seed of the transform's own ``torch.Generator``; the same seed and the same env
            seed give the same noisy rollout. ``reseed(seed)`` restarts the stream.

    Placement: noise is drawn for all 83 layout channels on every call and each received channel
    takes the draw of its layout channel, so the values do not depend on whether an
    ``ObservationMask`` runs before or after. Entries an earlier ``VisibilityGate`` withheld stay
    exactly zero (a withheld channel carries no signal, not even noise), so gate and noise commute
    too. The generator lives on the observation's device and is re-created from ``seed`` when that
    device changes, when the transform is cloned, and when it is pickled.
    """

    def __init__(
        self, sigma: float, blocks: Sequence[str] | None = None, seed: int = 0, observation_key=OBS_KEY
    ):
        super().__init__(observation_key)
        sigma = float(sigma)
        if not math.isfinite(sigma) or sigma < 0:
            raise TransformConfigError(f"noise sigma must be a finite number >= 0, got {sigma}")
        self.sigma = sigma
        self.blocks = None if blocks is None else tuple(str(n) for n in blocks)
        noised = _noise_channels(blocks)
        self.__dict__["_noised"] = frozenset(noised)
        self.register_buffer("noised_channels", torch.tensor(noised, dtype=torch.long), persistent=False)
        self.register_buffer("source_channels", torch.empty(0, dtype=torch.long), persistent=False)
        self.register_buffer("noised_positions", torch.empty(0, dtype=torch.bool), persistent=False)
        # float [sub-env]: each sub-env's own sigma (set_sub_env_sigma), None: `sigma` for all.
        self.register_buffer("sigma_rows", None, persistent=False)
        self.__dict__["_index_for"] = None
        self.reseed(seed)

    # Buffers with one row per sub-env (dim 0): what evaluation's compaction slices.
    per_env_buffers = ("sigma_rows",)

    def set_sub_env_sigma(self, sigma_rows: torch.Tensor | None) -> None:
        """Give each sub-env its own sigma (float [E], each in [0, `sigma`]; None: `sigma` for all), so the
        settings of a noise sweep share one batch (`pursuit.evaluation.evaluate`, packing). A row at 0 is
        left exactly as it came."""
        if sigma_rows is not None:
            sigma_rows = torch.as_tensor(sigma_rows, dtype=torch.float32)
            if sigma_rows.ndim != 1 or not bool(((sigma_rows >= 0) & (sigma_rows <= self.sigma)).all()):
                raise TransformConfigError(
                    f"per-sub-env noise sigmas must be a 1-D tensor in [0, {self.sigma}] (the transform's "
                    f"sigma), got {sigma_rows.tolist()[:8]}"
                )
        self.sigma_rows = sigma_rows

    def reseed(self, seed: int | None = None) -> None:
        """Restart the noise stream from ``seed`` (default: the current seed)."""
        if seed is not None:
            self.seed = int(seed)
        self.__dict__["_generator"] = None

    def _generator_on(self, device: torch.device) -> torch.Generator:
        generator = self.__dict__.get("_generator")
        if generator is None or generator.device != device:
            generator = torch.Generator(device=device)
            generator.manual_seed(self.seed)
            self.__dict__["_generator"] = generator
        return generator

    def _index(self, width: int, device) -> tuple[torch.Tensor, torch.Tensor]:
        channels = self.input_channels(width)
        if self._index_for != channels:
            self.source_channels = torch.tensor(channels, dtype=torch.long, device=device)
            self.noised_positions = torch.tensor([c in self._noised for c in channels], device=device)
            self.__dict__["_index_for"] = channels
        if self.source_channels.device != torch.device(device):
            self.source_channels = self.source_channels.to(device)
            self.noised_positions = self.noised_positions.to(device)
        return self.source_channels, self.noised_positions

    def _clear_channel_cache(self) -> None:
        super()._clear_channel_cache()
        self.__dict__["_index_for"] = None

    def _apply_transform(self, observation: torch.Tensor) -> torch.Tensor:
        if self.sigma == 0.0:
            return observation
        source, noised = self._index(observation.shape[-1], observation.device)
        draws = torch.randn(
            (*observation.shape[:-1], OBS_DIM),
            generator=self._generator_on(observation.device),
            device=observation.device,
            dtype=observation.dtype,
        )
        apply = noised
        withheld = self.preceding_withheld(observation)
        if withheld is not None:
            apply = apply & ~withheld
        sigma = self.sigma
        if self.sigma_rows is not None:
            rows = self.sigma_rows.to(device=observation.device, dtype=observation.dtype)
            if observation.shape[0] != rows.shape[0]:
                raise TransformConfigError(
                    f"ObservationNoise holds {rows.shape[0]} per-sub-env sigmas for a batch of "
                    f"{observation.shape[0]}; set_sub_env_sigma again after resizing the env"
                )
            sigma = rows.view(-1, *([1] * (observation.ndim - 1)))
        return torch.where(apply, observation + sigma * draws.index_select(-1, source), observation)

    def transform_observation_spec(self, observation_spec):
        key = self.observation_key
        if key not in observation_spec.keys(True, True):
            raise TransformConfigError(f"ObservationNoise: the env has no observation {key}")
        spec = observation_spec[key]
        self.input_channels(spec.shape[-1])
        if self.sigma > 0 and isinstance(spec, Bounded):
            # Gaussian noise is unbounded; a Bounded spec would promise what the data breaks.
            observation_spec[key] = Unbounded(shape=spec.shape, dtype=spec.dtype, device=spec.device)
        return observation_spec

    def clone(self):
        copy = super().clone()
        copy.__dict__["_generator"] = None
        return copy

    def __getstate__(self):
        state = super().__getstate__()
        state["_generator"] = None
        return state

    def __repr__(self) -> str:
        return f"ObservationNoise(sigma={self.sigma}, blocks={self.blocks}, seed={self.seed})"
