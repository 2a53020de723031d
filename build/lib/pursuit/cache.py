"""Where per-map precomputed tables live on disk.

Tables (geodesic, ray, line-of-sight) depend only on a map's content, so they are keyed by the
map's content hash and shared by every process that uses the same map.
"""

from __future__ import annotations

import os
import tempfile
import warnings
from collections.abc import Callable
from pathlib import Path

import torch


def cache_dir(override: str | os.PathLike | None = None) -> Path:
    """The cache folder: ``override``, else ``$PURSUIT_CACHE_DIR``, else ``~/.cache/pursuit``."""
    path = Path(override or os.environ.get("PURSUIT_CACHE_DIR") or Path.home() / ".cache" / "pursuit")
    path.mkdir(parents=True, exist_ok=True)
    return path


def atomic_torch_save(obj, path: str | os.PathLike) -> None:
    """Write ``obj`` with ``torch.save`` to a temporary file, then rename it into place.

    A crash mid-write leaves the previous file (or none) rather than a truncated one: the data is
    fsynced before the rename and the folder after it, so the rename never lands before the
    bytes. Temp files are named ``.<name>.<pid>.*.tmp``; those of a writer that no longer runs
    (killed mid-write) are removed on the next write of the same file, while another live
    process's write in progress is left alone.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    for orphan in path.parent.glob(f".{path.name}.*.tmp"):
        if not _writer_alive(orphan.name[len(path.name) + 2 :].split(".", 1)[0]):
            orphan.unlink(missing_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(obj, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        _fsync_dir(path.parent)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _writer_alive(pid_text: str) -> bool:
    """Whether the process that named a temp file still runs (True when the name holds no pid)."""
    if not pid_text.isdigit():
        return True  # not one of ours, or an older naming: leave it
    try:
        os.kill(int(pid_text), 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True  # exists, owned by someone else
    return True


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # a platform without directory handles: the rename is still atomic
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def load_table(path: str | os.PathLike, problem: Callable[[object], str | None], what: str):
    """A cached per-map table, or None when it must be rebuilt: missing, unreadable (truncated,
    not a torch file, a pickle that is not plain tensors: ``weights_only=True`` refuses code), or
    not what it claims (``problem(obj)`` returns why). The last two warn, naming the file."""
    path = Path(path)
    if not path.is_file():
        return None
    try:
        obj = torch.load(path, weights_only=True)
        why = problem(obj)
    except Exception as err:  # noqa: BLE001 - any unreadable cache file is rebuilt, never trusted
        why = f"unreadable ({type(err).__name__})"
    if why is None:
        return obj
    warnings.warn(f"{what} cache {path} is {why}; rebuilding it", RuntimeWarning, stacklevel=3)
    return None


def tensor_problem(obj, dtype: torch.dtype, shape: tuple) -> str | None:
    """Why ``obj`` is not a tensor of ``dtype`` and ``shape``, or None."""
    if not isinstance(obj, torch.Tensor):
        return f"not a tensor ({type(obj).__name__})"
    if obj.dtype != dtype or tuple(obj.shape) != tuple(shape):
        return f"a {obj.dtype} tensor of shape {tuple(obj.shape)}, not {dtype} {tuple(shape)}"
    return None
