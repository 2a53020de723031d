"""Shared machinery of the pursuit transforms: keys, errors, channel discovery, per-env masks.

Channel discovery is what lets the transforms compose in any order. Every transform that touches
observation channels asks "which channels of the 83-D layout does the observation I receive hold,
in which order?" and answers it by walking the transforms that run before it in its
``TransformedEnv`` (nested ``Compose`` and nested ``TransformedEnv`` included): it starts from the
full layout and lets each preceding transform that defines ``output_channels(channels)`` (the
``ObservationMask``) narrow it. No index is copied; everything is derived from
``pursuit.env.layout``.
"""

from __future__ import annotations

from collections.abc import Iterator

import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, TensorSpec, Unbounded
from torchrl.envs.transforms import Compose, Transform, TransformedEnv

from pursuit.env.keys import ACTION as ACTION_KEY  # noqa: F401
from pursuit.env.keys import CHASE_START as CHASE_KEY  # noqa: F401
from pursuit.env.keys import EXPLORED as EXPLORED_KEY  # noqa: F401
from pursuit.env.keys import OBS as OBS_KEY
from pursuit.env.layout import OBS_DIM

# The transforms name the env keys by these aliases (re-exported by pursuit.transforms).
from pursuit.errors import PursuitError

RESET_KEY = "_reset"
PARTIAL_STEP_KEY = "_step"
FULL_CHANNELS: tuple[int, ...] = tuple(range(OBS_DIM))


class TransformConfigError(PursuitError):
    """A pursuit transform was given a bad setting or placed where it cannot work."""


def _flatten(transform: Transform) -> Iterator[Transform]:
    if isinstance(transform, Compose):
        for inner in transform.transforms:
            yield from _flatten(inner)
    else:
        yield transform


def preceding_transforms(transform: Transform) -> list[Transform] | None:
    """The transforms that run before ``transform`` on the way out of the env, first to last.

    ``None`` when the transform sits in no environment (e.g. it is called as a module).
    """
    env = transform.container
    if not isinstance(env, TransformedEnv):
        return None
    chain = list(_flatten(env.transform))
    position = next((i for i, t in enumerate(chain) if t is transform), None)
    if position is None:
        return None
    before = chain[:position]
    base = env.base_env
    while isinstance(base, TransformedEnv):
        before = list(_flatten(base.transform)) + before
        base = base.base_env
    return before


class ChannelTransform(Transform):
    """A transform on channels of the actor observation that locates them whatever ran before it."""

    def __init__(self, observation_key=OBS_KEY):
        super().__init__(in_keys=[observation_key], out_keys=[observation_key])
        self._clear_channel_cache()

    @property
    def observation_key(self):
        return self.in_keys[0]

    def _preceding(self) -> tuple[Transform, ...]:
        """Transforms of the same observation key that run before this one (cached until re-parented)."""
        cached = self.__dict__.get("_preceding_cache")
        if cached is None:
            cached = tuple(
                t
                for t in preceding_transforms(self) or ()
                if t.in_keys and t.in_keys[0] == self.observation_key
            )
            self.__dict__["_preceding_cache"] = cached
        return cached

    def input_channels(self, width: int | None = None) -> tuple[int, ...]:
        """Layout index (0..82) of each channel of the observation this transform receives.

        ``width``, the received observation's last dimension, is checked against the discovered
        layout so that a misplaced transform fails with one line instead of gathering wrong data.
        """
        channels = self.__dict__.get("_channels_cache")
        if channels is None:
            channels = FULL_CHANNELS
            for earlier in self._preceding():
                narrow = getattr(earlier, "output_channels", None)
                if narrow is not None:
                    channels = narrow(channels)
            self.__dict__["_channels_cache"] = channels
        if width is not None and width != len(channels):
            raise TransformConfigError(
                f"{type(self).__name__} received a {width}-D observation but the transforms before it "
                f"leave {len(channels)} of the {OBS_DIM} layout channels; put the pursuit transforms "
                "on a PursuitEnv (83-D observation) without other transforms that resize it"
            )
        return channels

    def preceding_withheld(self, observation: torch.Tensor) -> torch.Tensor | None:
        """Bool mask broadcastable to ``observation``: entries an earlier transform withheld (zeroed)."""
        withheld = None
        channels = self.input_channels(observation.shape[-1])
        for earlier in self._preceding():
            mask_fn = getattr(earlier, "withheld", None)
            if mask_fn is not None:
                mask = mask_fn(channels, observation)
                if mask is not None:
                    withheld = mask if withheld is None else withheld | mask
        return withheld

    def _clear_channel_cache(self) -> None:
        self.__dict__["_channels_cache"] = None
        self.__dict__["_preceding_cache"] = None

    def empty_cache(self) -> None:
        self._clear_channel_cache()
        super().empty_cache()

    def reset_parent(self) -> None:
        self._clear_channel_cache()
        super().reset_parent()

    def set_container(self, container) -> None:
        super().set_container(container)
        self._clear_channel_cache()

    def clone(self):
        copy = super().clone()
        copy._clear_channel_cache()
        return copy

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        # torchrl's default _reset leaves the reset observation untouched; ours must transform it too.
        return self._call(tensordict_reset)


def select_channels_spec(spec: TensorSpec, positions: torch.Tensor, name: str) -> TensorSpec:
    """The spec of ``observation[..., positions]``: same class, dtype and device, last dim shrunk."""
    shape = (*spec.shape[:-1], len(positions))
    if isinstance(spec, Bounded):
        index = positions.to(spec.device)
        return Bounded(
            low=spec.space.low.index_select(-1, index),
            high=spec.space.high.index_select(-1, index),
            shape=shape,
            dtype=spec.dtype,
            device=spec.device,
        )
    if isinstance(spec, Unbounded):
        return Unbounded(shape=shape, dtype=spec.dtype, device=spec.device)
    raise TransformConfigError(
        f"{name} expects a Bounded or Unbounded observation spec, got {type(spec).__name__}"
    )


def rows_mask(flags: torch.Tensor | None, batch_shape: torch.Size, device) -> torch.Tensor:
    """Bool mask of shape ``batch_shape``: the sub-envs a ``_reset``/``_step`` flag selects (all if None)."""
    if flags is None:
        return torch.ones(batch_shape, dtype=torch.bool, device=device)
    flags = flags.to(device)
    if flags.shape == batch_shape:
        return flags.bool()
    return flags.reshape(*batch_shape, -1).any(-1)


# Up to this many ranges, a transform copies channels as slices (``runs``); beyond, by index.
MAX_SLICE_RUNS = 4


def runs(positions) -> tuple[tuple[int, int], ...]:
    """The sorted positions as maximal ``(start, stop)`` ranges: ``[0, 1, 2, 7, 8]`` gives
    ``((0, 3), (7, 9))``. A few slices copy channels much faster on the CPU than an index along
    the last dim (a strided gather per element)."""
    out: list[list[int]] = []
    for p in sorted(int(p) for p in positions):
        if out and p == out[-1][1]:
            out[-1][1] = p + 1
        else:
            out.append([p, p + 1])
    return tuple((a, b) for a, b in out)


def per_env(values: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """View a per-env tensor [*B] so that it broadcasts against ``like`` [*B, ...]."""
    return values.reshape(*values.shape, *([1] * (like.ndim - values.ndim)))
