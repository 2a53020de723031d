"""The one front door of every ``pursuit-*`` command: its ``main`` runs through ``run_command`` (the
argparse and ``key=value`` commands) or ``run_hydra`` (the Hydra apps), and both keep one rule.

Bad input (a :class:`PursuitError`, a Hydra or omegaconf composition error) and an ``OSError`` of a
file the command must write are printed as one line after ``<prog>: `` on stderr with exit code 2;
any other exception is a bug and propagates with its traceback. ``run_hydra`` also composes the
config (Hydra's multi-line errors become the one line), hands the task its output folder and
keeps a failing job of a search to its launcher.
"""

from __future__ import annotations

import errno
import functools
import os
import re
import sys
from collections.abc import Callable
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.errors import HydraException
from hydra.types import RunMode
from omegaconf.errors import OmegaConfBaseException

from pursuit.errors import PursuitError

BAD_INPUT_CODE = 2  # every refusal's exit code

# What an OSError of writing a file or folder means, in the words of this project (the system's
# text for mkdir on an existing file, "File exists", reads as if the file were the problem).
_OS_REASONS = {
    errno.EACCES: "permission denied",
    errno.EPERM: "permission denied",
    errno.EROFS: "the file system is read-only",
    errno.ENOTDIR: "a part of the path is a file, not a folder",
    errno.EEXIST: "a file stands where a folder is needed",
    errno.EISDIR: "it is a folder, not a file",
    errno.ENOSPC: "no space is left on the device",
    errno.EDQUOT: "the disk quota is used up",
    errno.ENAMETOOLONG: "the name is too long",
}


class OutputError(PursuitError):
    """A file or folder a command must write cannot be written; the message names it."""


def os_error_line(err: OSError) -> str:
    """An OSError (an unwritable folder, a file where a folder should be) as one line that names
    the path and the fix."""
    reason = _OS_REASONS.get(err.errno, (err.strerror or type(err).__name__).lower())
    where = err.filename if err.filename is not None else "a file"
    if err.errno in (errno.ENOSPC, errno.EDQUOT):  # permissions are not the problem: space is
        return (f"cannot write {where}: the disk is full ({reason}); free some space or choose another "
                f"location")
    return f"cannot write {where}: {reason}; choose a writable location (or fix its permissions)"


def is_pursuit_error(exc: BaseException) -> bool:
    """A `PursuitError` is bad input, reported on one line; any other exception (a library's own
    ValueError included) is a bug to see in full."""
    return isinstance(exc, PursuitError)


def is_bad_input(exc: BaseException) -> bool:
    """Config and checkpoint problems: Hydra, omegaconf, or a `PursuitError`."""
    return isinstance(exc, HydraException | OmegaConfBaseException) or is_pursuit_error(exc)


def one_line(err: BaseException) -> str:
    """The message of `err` on one line, with the omegaconf cause Hydra wraps (it names the key)."""
    text = str(err)
    if err.__cause__ is not None and str(err.__cause__) not in text:
        text = f"{text}: {err.__cause__}"
    return re.sub(r"\s+", " ", text).strip()


def print_error(prog: str, err: BaseException) -> int:
    """`err` on one line after `prog: ` on stderr; returns the exit code 2."""
    print(f"{prog}: {one_line(err)}", file=sys.stderr)
    return BAD_INPUT_CODE


def refuse(prog: str, exc: BaseException) -> int:
    """The one rule: bad input or an unwritable output as one line (exit code 2); a bug re-raised."""
    if is_bad_input(exc):  # first: Hydra's MissingConfigException is an OSError too
        return print_error(prog, exc)
    if isinstance(exc, OSError):
        return print_error(prog, OutputError(os_error_line(exc)))
    raise exc


def run_command(prog: str, body: Callable[[], str | None], *, doc: str | None = None,
                argv: list[str] | None = None, missing_extra: str | None = None) -> int:
    """A non-Hydra command: ``--help`` in ``argv`` prints ``doc``; ``body()`` does the work and
    returns the line to print on stdout (None: nothing); a refusal is one line (``refuse``). With
    ``missing_extra``, an ``ImportError`` names that pip extra instead of a traceback."""
    if doc is not None and any(a in ("-h", "--help") for a in argv or ()):
        print(doc)
        return 0
    try:
        message = body()
    except ImportError as err:
        if missing_extra is None:
            raise
        print(f"{prog}: {err.name or err} is missing; install the extra: pip install -e '.[{missing_extra}]'",
              file=sys.stderr)
        return BAD_INPUT_CODE
    except Exception as exc:  # noqa: BLE001 - refuse re-raises what is not bad input
        return refuse(prog, exc)
    if message is not None:
        print(message)
    return 0


def run_hydra(prog: str, config_dir: str | Path, config_name: str, task: Callable, argv: list[str] | None,
              *, precheck: Callable[[list[str]], None] | None = None,
              explain: Callable[[BaseException], BaseException] = lambda exc: exc,
              search_jobs_raise: bool = False) -> int:
    """A Hydra app: ``precheck(argv)`` first (names Hydra would build the run folder from), then
    ``task(cfg, output_dir)`` for each composed config; its value is what a sweeper reads.

    A refusal inside a job exits there (else Hydra adds its own "Error executing job" line), but a
    job of a multirun re-raises when ``search_jobs_raise`` (its launcher records the failed trial)
    and the one line is printed here. ``explain`` may turn an error into a clearer one first."""
    argv = sys.argv[1:] if argv is None else list(argv)

    def job(cfg):
        hydra_cfg = HydraConfig.get()
        try:
            return task(cfg, Path(hydra_cfg.runtime.output_dir))
        except Exception as exc:
            if search_jobs_raise and hydra_cfg.mode == RunMode.MULTIRUN:
                raise
            sys.exit(refuse(prog, explain(exc)))

    # Hydra names the job (and its log file) after the module of the function it wraps: the task's.
    app = hydra.main(version_base=None, config_path=str(config_dir), config_name=config_name)(
        functools.wraps(task)(job))
    # With full errors on, Hydra re-raises composition errors (a typo'd key, an unknown group
    # choice) instead of printing several lines and exiting 1; they become one line here.
    old_argv, old_full = sys.argv, os.environ.get("HYDRA_FULL_ERROR")
    sys.argv = [old_argv[0] if old_argv else prog, *argv]
    os.environ["HYDRA_FULL_ERROR"] = "1"
    try:
        if precheck is not None:
            precheck(argv)
        app()
    except SystemExit as exit_:
        return int(exit_.code or 0)
    except Exception as exc:  # noqa: BLE001 - refuse re-raises what is not bad input
        return refuse(prog, explain(exc))
    finally:
        sys.argv = old_argv
        if old_full is None:
            os.environ.pop("HYDRA_FULL_ERROR", None)
        else:
            os.environ["HYDRA_FULL_ERROR"] = old_full
    return 0
