"""Wall time per phase of a game step, for the env benchmark's time split (off by default)."""

from __future__ import annotations

import contextlib
import time

import torch

PHASES = ("dynamics", "sensing", "guidance", "reward", "observation")


class PhaseTimer:
    """Accumulates wall time per step phase; set as ``Game.timer`` to turn it on."""

    def __init__(self, device):
        self.sync = torch.device(device).type == "cuda"
        self.totals = dict.fromkeys(PHASES, 0.0)

    @contextlib.contextmanager
    def phase(self, name):
        if self.sync:
            torch.cuda.synchronize()
        start = time.perf_counter()
        yield
        if self.sync:
            torch.cuda.synchronize()
        self.totals[name] += time.perf_counter() - start
