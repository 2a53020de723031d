"""Shared test settings: a repo-local table cache and a hypothesis profile sized for 2 cores."""

import os
from pathlib import Path

import torch
from hypothesis import HealthCheck, settings

# Per-map tables (planner, rays) are cached by content hash; a repo-local folder keeps repeated
# runs fast and never touches the user's cache. A fresh clone recomputes them once per run.
os.environ.setdefault("PURSUIT_CACHE_DIR", str(Path(__file__).resolve().parent.parent / ".cache" / "pursuit"))
os.environ.setdefault("WANDB_MODE", "offline")
# One intra-op thread per process: the tests' tensors are small, and subprocess CLIs run beside the
# test process on a 2-core machine, where two threads each would oversubscribe it.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("WANDB_SILENT", "true")

torch.set_num_threads(int(os.environ["OMP_NUM_THREADS"]))

settings.register_profile(
    "ci", max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
