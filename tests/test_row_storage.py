"""RowGatherStorage: the PPO epochs' minibatches are torchrl's LazyTensorStorage's, bit for bit,
for the flat layout (frames) and the recurrent one (whole [rollout_steps] chunks)."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer, SamplerWithoutReplacement

from pursuit.training.row_storage import RowGatherStorage


def batch(n: int, steps: tuple = ()) -> TensorDict:
    """A batch shaped as the trainer's: nested agents with their own dim, a root state, a mask."""
    g = torch.Generator().manual_seed(0)
    agents = TensorDict({"observation": torch.randn(n, *steps, 4, 50, generator=g),
                         "action_log_prob": torch.randn(n, *steps, 4, generator=g),
                         "step": torch.randint(0, 100, (n, *steps, 4, 1), generator=g)},
                        batch_size=[n, *steps, 4])
    return TensorDict({"agents": agents, "state": torch.randn(n, *steps, 338, generator=g),
                       "shifted_valid": torch.rand(n, *steps, generator=g) > 0.1}, batch_size=[n, *steps])


@pytest.mark.parametrize("steps", [(), (16,)])
def test_minibatches_are_lazy_tensor_storages_bit_for_bit(steps):
    data = batch(256, steps)
    buffers = []
    for storage in (LazyTensorStorage(256), RowGatherStorage(256)):
        buffer = ReplayBuffer(storage=storage, sampler=SamplerWithoutReplacement(), batch_size=64)
        buffer.extend(data)
        buffers.append(buffer)
    for _ in range(6):  # past one pass of the sampler: its reshuffle
        torch.manual_seed(_)
        ref = buffers[0].sample()
        torch.manual_seed(_)
        rows = buffers[1].sample()
        assert rows.batch_size == ref.batch_size and rows["agents"].batch_size == ref["agents"].batch_size
        assert set(rows.keys(True, True)) == set(ref.keys(True, True))
        for key in ref.keys(True, True):
            assert rows[key].dtype == ref[key].dtype and torch.equal(rows[key], ref[key]), key


def test_other_indices_take_torchrls_path():
    storage = RowGatherStorage(32)
    storage.set(torch.arange(32), batch(32))
    ref = LazyTensorStorage(32)
    ref.set(torch.arange(32), batch(32))
    for index in (slice(3, 9), 5, torch.tensor([[1, 2], [3, 4]]), torch.arange(32) % 3 == 0):
        assert torch.equal(storage.get(index)["state"], ref.get(index)["state"])
