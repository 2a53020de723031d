"""The PPO epochs' replay storage: torchrl's ``LazyTensorStorage``, its minibatch read by ``index_select``.

Why: ``LazyTensorStorage.get`` indexes the stored tensordict with the sampler's index tensor, and
each leaf's ``x[index]`` is torch's advanced-indexing kernel (``aten::index``), which on a CPU
computes an offset per element; ``index_select`` along dim 0 copies whole rows. The same rows, bit
for bit (tests/test_row_storage.py), 2.4-13x faster per leaf at the update's shapes on the
project's CPU (1,024 of 8,192 rows: the 338-D state 0.57 against 0.23 ms, the [4, 50]
observations 0.76 against 0.06 ms); a minibatch of either pair 0.9-1.3 ms against 0.2-0.35 ms.
What it gives the update step: docs/notes/2026-12-24-bf16.md. Everything else (writes, length,
checkpointing, other index kinds) is torchrl's.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import LazyTensorStorage


class RowGatherStorage(LazyTensorStorage):
    """``LazyTensorStorage`` whose ``get`` of a 1-D integer index tensor (what the samplers draw:
    non-negative positions along the storage's first dim) gathers rows with ``index_select``."""

    def get(self, index):
        storage = self._storage if self.initialized else None
        if (isinstance(index, torch.Tensor) and index.ndim == 1 and not index.is_floating_point()
                and index.dtype != torch.bool and type(storage) is TensorDict):
            return _rows(storage, index.to(storage.device) if storage.device is not None else index)
        return super().get(index)


def _rows(td: TensorDictBase, index: torch.Tensor) -> TensorDictBase:
    """``td[index]`` for a 1-D index into its first batch dim, each leaf by ``index_select``; a
    nested tensordict keeps its own trailing batch dims (the agents')."""
    out = TensorDict({}, batch_size=[index.numel(), *td.batch_size[1:]], device=td.device)
    for key, value in td.items():
        if type(value) is TensorDict:
            out.set(key, _rows(value, index))
        elif isinstance(value, torch.Tensor):
            out.set(key, value.index_select(0, index.to(value.device)))
        else:  # a non-tensor leaf: torchrl's own indexing
            out.set(key, value[index])
    return out
