"""Every random state a run draws from, saved and restored: the global torch, numpy and Python
states and each ``torch.Generator`` an env stack holds (the base env's, a transform's). Beside the
env, so the training checkpoints and the evaluation's compaction read the same helpers."""

from __future__ import annotations

import random

import numpy as np
import torch


def rng_state(generators: dict[str, torch.Generator] | None = None) -> dict:
    """Every random state the trainer draws from, as tensors and Python values: the global torch,
    numpy and Python states and each named generator (the env's own, say)."""
    np_state = np.random.get_state()
    state = {
        "torch": torch.get_rng_state(),
        "numpy": {"keys": torch.from_numpy(np_state[1].astype(np.int64)), "pos": int(np_state[2]),
                  "has_gauss": int(np_state[3]), "cached_gaussian": float(np_state[4])},
        "python": random.getstate(),
    }
    state["generators"] = {name: g.get_state() for name, g in (generators or {}).items()}
    return state


def restore_rng_state(state: dict, generators: dict[str, torch.Generator] | None = None) -> None:
    torch.set_rng_state(state["torch"])
    np_state = state["numpy"]
    np.random.set_state(("MT19937", np_state["keys"].numpy().astype(np.uint32), np_state["pos"],
                         np_state["has_gauss"], np_state["cached_gaussian"]))
    version, internal, gauss = state["python"]
    random.setstate((version, tuple(internal), gauss))
    for name, generator in (generators or {}).items():
        if name in state["generators"]:
            generator.set_state(state["generators"][name])


def generator_owners(env) -> dict:
    """What may hold a ``torch.Generator`` in a transformed env, by the name that starts its path
    in :func:`env_generators`: ``env`` (the base env) and ``transform<i>``."""
    return {"env": env.base_env, **{f"transform{i}": t for i, t in enumerate(env.transform)}}


def env_generators(env) -> dict[str, torch.Generator]:
    """Every ``torch.Generator`` held by the base env or a transform, by attribute path
    ``<owner>.<attribute>`` (owners from :func:`generator_owners`)."""
    return {f"{name}.{attr}": value for name, owner in generator_owners(env).items()
            for attr, value in vars(owner).items() if isinstance(value, torch.Generator)}
