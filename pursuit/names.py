"""Names that become file or folder names, and paths composed from them.

A baseline, logger, method, suite or setting name ends up in a path (``outputs/train/<baseline>_s0``,
``<run>/csv/<logger.name>``, ``<eval>/settings/<setting>``). A name holding a separator or ``..``
would write outside the folder it was meant for (``logger.name=../../../escaped`` wrote its csv log
outside the run folder). So a name is a plain name (`plain_name`), and a path composed from data
read back (a summary's suite name, a checkpoint's baseline) is checked to stay inside its folder
(`inside`).
"""

from __future__ import annotations

import re
from pathlib import Path

from pursuit.errors import PursuitError

# Letters, digits and the punctuation the project's names use: ``canyon_0.08``, ``evader_speed=7.5``,
# ``noise_sigma=1e-05``, ``ours-lite+g``. No separator, no space, no shell or glob character.
SAFE_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.+=-]*")
MAX_NAME = 120  # well inside a file system's 255-byte name, with room for the suffixes added to it


class UnsafeNameError(PursuitError):
    """A name that would become a path outside its folder, or not a portable file name."""


def name_problem(text: str) -> str | None:
    """Why ``text`` is not a plain name (None when it is)."""
    if not text:
        return "it is empty"
    if "/" in text or "\\" in text:
        return "it holds a path separator"
    if ".." in text:
        return "it holds '..'"
    if len(text) > MAX_NAME:
        return f"it is longer than {MAX_NAME} characters"
    if not SAFE_NAME.fullmatch(text):
        return "it holds a character outside letters, digits and . _ - + ="
    return None


def plain_name(value, key: str) -> str:
    """``value`` as a string if it is a plain name, else one `UnsafeNameError` line naming ``key``."""
    text = str(value)
    problem = name_problem(text)
    if problem is not None:
        raise UnsafeNameError(f"{key}={text!r} is not a plain name ({problem}): it becomes a file or folder "
                              f"name, so it may hold only letters, digits and . _ - + =; e.g. {key}=my_run")
    return text


def inside(path: str | Path, folder: str | Path, what: str) -> Path:
    """``path`` if it lies inside ``folder`` once both are resolved, else one `UnsafeNameError` line
    naming ``what`` (the name it was composed from)."""
    path, folder = Path(path), Path(folder)
    if not path.resolve().is_relative_to(folder.resolve()):
        raise UnsafeNameError(f"{what} would write {path}, outside {folder}; use a plain name "
                              f"(letters, digits and . _ - + =)")
    return path


def check_override_names(argv: list[str], keys: tuple[str, ...]) -> None:
    """Before Hydra makes the run folder from them: each ``key=value`` override of ``argv`` whose key
    (without Hydra's ``+``/``++``/``~`` prefix) is in ``keys`` has values (a sweep's comma-separated
    ones each) free of separators and ``..``. Config group options (``baseline=``, ``+experiment=``)
    are file names Hydra joins to conf/; names (``baseline.name=``) become the run folder's name.
    The full safe-set check of a composed name is `plain_name`'s, after composition."""
    for arg in argv:
        key, sep, value = arg.lstrip("+~").partition("=")
        if not sep or key not in keys:
            continue
        for part in value.split(","):
            if "/" in part or "\\" in part or ".." in part:
                plain_name(part, key)  # raises, naming the key
