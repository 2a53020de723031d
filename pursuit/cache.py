"""Where per-map precomputed tables live on disk.

Tables (geodesic, ray, line-of-sight) depend only on a map's content, so they are keyed by the
map's content hash and shared by every process that uses the same map.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import torch


def cache_dir(override: str | os.PathLike | None = None) -> Path:
    """The cache folder: ``override``, else ``$PURSUIT_CACHE_DIR``, else ``~/.cache/pursuit``."""
    path = Path(override or os.environ.get("PURSUIT_CACHE_DIR") or Path.home() / ".cache" / "pursuit")
    path.mkdir(parents=True, exist_ok=True)
    return path


def atomic_torch_save(obj, path: str | os.PathLike) -> None:
    """Write ``obj`` with ``torch.save`` to a temporary file, then rename it into place.

    A crash mid-write leaves the previous file (or none) rather than a truncated one.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        torch.save(obj, tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
