"""Where per-map precomputed tables live on disk.

Tables (geodesic, ray, line-of-sight) depend only on a map's content, so they are keyed by the
map's content hash and shared by every process that uses the same map.
"""

from __future__ import annotations

import os
import tempfile
import warnings
import zlib
from collections.abc import Callable
from pathlib import Path

import torch

from pursuit.errors import PursuitError


class CacheDirError(PursuitError):
    """The table cache folder cannot be used; the message names it and the variable that sets it."""


def cache_dir(override: str | os.PathLike | None = None) -> Path:
    """The cache folder: ``override``, else ``$PURSUIT_CACHE_DIR``, else ``~/.cache/pursuit``;
    one `CacheDirError` line when it cannot be made or written."""
    env = os.environ.get("PURSUIT_CACHE_DIR")
    path = Path(override or env or Path.home() / ".cache" / "pursuit")
    source = "cache_dir=" if override else ("PURSUIT_CACHE_DIR" if env else "the default")
    try:
        path.mkdir(parents=True, exist_ok=True)
        writable = os.access(path, os.W_OK | os.X_OK)
    except OSError as err:
        writable = False
        why = (err.strerror or type(err).__name__).lower()
    else:
        why = "permission denied"
    if not writable:
        raise CacheDirError(f"the table cache folder {path} ({source}) cannot be written ({why}); "
                            f"set PURSUIT_CACHE_DIR to a writable folder")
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
    except OSError as err:
        if err.filename is None:  # a write to an open file names none: say which file (a full disk)
            raise OSError(err.errno, err.strerror, str(path)) from err
        raise
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def remove_orphan_temp_files(folder: str | os.PathLike) -> list[Path]:
    """Remove the temp files (``.<name>.<pid>.*.tmp``) that writers killed mid-write left in
    ``folder``, whatever file they were writing; a live writer's are kept. Returns those removed."""
    removed = []
    folder = Path(folder)
    if not folder.is_dir():
        return removed
    for tmp in folder.glob(".*.tmp"):
        parts = tmp.name[1:].split(".")
        # <name with dots>.<pid>.<random>.tmp: the pid is the third part from the end
        if len(parts) >= 4 and parts[-3].isdigit() and not _writer_alive(parts[-3]):
            tmp.unlink(missing_ok=True)
            removed.append(tmp)
    return removed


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


# A table file is {"format": TABLE_FORMAT, "crc32": checksum, "content": the table}. The checksum
# guards against damage (a truncated copy, flipped bits, a scrambled array: the tables are read
# by index, so a wrong value changes episodes without an error), not against forgery: whoever can
# write the cache can write a matching checksum, and loading never runs code (weights_only=True).
# So a fast checksum, CRC-32 (0.18 s over the Stage-5 planner's 483 MB on this project's CPU,
# where SHA-256 takes 0.58 s; docs/performance.md, "Cache"), checked once per file per process.
TABLE_FORMAT = "pursuit-table-1"
_VERIFIED: set[tuple[str, int, int]] = set()  # (path, size, mtime_ns) checked in this process


def feed_content(obj, update, skip_root: tuple = ()) -> None:
    """Feed ``obj``'s structure and content to ``update(bytes)``: every key path, tensor (dtype,
    shape, bytes) and plain value, dict keys in sorted order; top-level keys in ``skip_root`` are
    left out. The one walk behind the tables' checksum and the checkpoints' digest."""

    def feed(path: str, value) -> None:
        if isinstance(value, torch.Tensor):
            t = value.detach().cpu().contiguous()
            update(f"{path}:{t.dtype}:{tuple(t.shape)}:".encode())
            if t.numel():
                update(memoryview(t.reshape(-1).view(torch.uint8).numpy()))
        elif isinstance(value, dict):
            for key in sorted(value, key=repr):
                if not (path == "" and key in skip_root):
                    feed(f"{path}/{key!r}", value[key])
        elif isinstance(value, list | tuple):
            update(f"{path}:{type(value).__name__}{len(value)}:".encode())
            for i, item in enumerate(value):
                feed(f"{path}[{i}]", item)
        else:
            update(f"{path}={value!r};".encode())

    feed("", obj)


def content_checksum(obj) -> int:
    """CRC-32 over ``obj``'s structure and content (:func:`feed_content`)."""
    crc = 0

    def update(data) -> None:
        nonlocal crc
        crc = zlib.crc32(data, crc)

    feed_content(obj, update)
    return crc


def save_table(obj, path: str | os.PathLike) -> None:
    """Write a per-map table atomically, with its checksum (:func:`load_table` checks it)."""
    atomic_torch_save({"format": TABLE_FORMAT, "crc32": content_checksum(obj), "content": obj}, path)
    _VERIFIED.add(_file_key(Path(path)))


def _file_key(path: Path) -> tuple[str, int, int]:
    st = path.stat()
    return str(path.resolve()), st.st_size, st.st_mtime_ns


def torch_load_problem(exc: BaseException) -> str:
    """Why ``torch.load(weights_only=True)`` refused a file, in this project's words: torch's own
    text carries terminal colour codes and advice to load with ``weights_only=False``, which
    would run the file's code."""
    text = str(exc)
    if "Weights only load failed" in text or "weights_only" in text:
        return "it holds Python objects other than tensors, which are never unpickled"
    if "PytorchStreamReader" in text or "zip archive" in text or "central directory" in text:
        return "not a complete torch file (truncated, or another format)"
    if isinstance(exc, EOFError):
        return "it ends early (truncated)"
    return type(exc).__name__


def load_table(path: str | os.PathLike, problem: Callable[[object], str | None], what: str,
               mmap: bool = False):
    """A cached per-map table, or None when it must be rebuilt: missing, unreadable (truncated,
    not a torch file, a pickle that is not plain tensors: ``weights_only=True`` refuses code),
    damaged (its checksum does not match; checked on the first load of the file in a process),
    written before checksums, or not what it claims (``problem(content)`` returns why). All but
    the first warn once, naming the file. ``mmap`` maps the file instead of reading it."""
    path = Path(path)
    if not path.is_file():
        return None
    try:
        obj = torch.load(path, weights_only=True, mmap=mmap)
        if not isinstance(obj, dict) or obj.get("format") != TABLE_FORMAT or "content" not in obj:
            why = "written without a checksum (before 2026-12-21) or not a table"
        else:
            key = _file_key(path)
            why = None
            if key not in _VERIFIED:
                if content_checksum(obj["content"]) != obj.get("crc32"):
                    why = "damaged (its checksum does not match)"
                else:
                    _VERIFIED.add(key)
            if why is None:
                why = problem(obj["content"])
    except Exception as err:  # noqa: BLE001 - any unreadable cache file is rebuilt, never trusted
        why = f"unreadable ({torch_load_problem(err)})"
    if why is None:
        return obj["content"]
    warnings.warn(f"{what} cache {path} is {why}; rebuilding it", RuntimeWarning, stacklevel=3)
    return None


def tensor_problem(obj, dtype: torch.dtype, shape: tuple) -> str | None:
    """Why ``obj`` is not a tensor of ``dtype`` and ``shape``, or None."""
    if not isinstance(obj, torch.Tensor):
        return f"not a tensor ({type(obj).__name__})"
    if obj.dtype != dtype or tuple(obj.shape) != tuple(shape):
        return f"a {obj.dtype} tensor of shape {tuple(obj.shape)}, not {dtype} {tuple(shape)}"
    return None
