"""`key=value` command-line arguments checked against a structured (dataclass) schema.

For the small non-Hydra apps (`pursuit-render`, `pursuit-export`): a typo'd key, a wrong type or an
argument that is not `key=value` becomes one `error_cls` line that names it and lists the keys.
"""

from __future__ import annotations

import errno
import re
import sys
from collections.abc import Callable

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from pursuit.errors import PursuitError


def parse_key_values(schema_cls, argv: list[str], error_cls: type[Exception], example: str) -> DictConfig:
    schema = OmegaConf.structured(schema_cls)
    for arg in argv:
        if "=" not in arg or arg.startswith("="):
            raise error_cls(f"argument {arg!r} is not key=value; e.g. {example}")
    try:
        return OmegaConf.merge(schema, OmegaConf.from_dotlist(list(argv)))
    except OmegaConfBaseException as err:
        key = getattr(err, "full_key", None) or "?"
        first = str(err).splitlines()[0]
        raise error_cls(f"bad argument {key}: {first}; keys: {', '.join(schema.keys())}") from None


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


def one_line(err: BaseException) -> str:
    """The message of `err` on one line, with the omegaconf cause Hydra wraps (it names the key)."""
    text = str(err)
    if err.__cause__ is not None and str(err.__cause__) not in text:
        text = f"{text}: {err.__cause__}"
    return re.sub(r"\s+", " ", text).strip()


def print_error(prog: str, err: BaseException) -> int:
    """The one error path of every pursuit CLI: `err` on one line after `prog: ` on stderr; returns
    the exit code 2."""
    print(f"{prog}: {one_line(err)}", file=sys.stderr)
    return 2


def one_line_errors(prog: str, body: Callable[[], str]) -> int:
    """Run ``body`` (returns the line to print); a `PursuitError` or an `OSError` becomes one line
    after ``prog: `` on stderr and exit code 2. For the argparse commands."""
    try:
        message = body()
    except PursuitError as err:
        return print_error(prog, err)
    except OSError as err:
        print(f"{prog}: {os_error_line(err)}", file=sys.stderr)
        return 2
    print(message)
    return 0


def run_cli(prog: str, doc: str, argv: list[str] | None, body: Callable[[list[str]], str],
            missing_extra: str | None = None) -> int:
    """The shared ``main`` of the small apps: ``--help`` prints ``doc``; ``body(argv)`` does the work
    and returns the line to print; bad input (a pursuit ``ValueError``) becomes one line and exit
    code 2. With ``missing_extra``, an ``ImportError`` names that pip extra instead of a traceback."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if any(a in ("-h", "--help") for a in argv):
        print(doc)
        return 0
    try:
        message = body(argv)
    except ImportError as err:
        if missing_extra is None:
            raise
        print(f"{prog}: {err.name or err} is missing; install the extra: pip install -e '.[{missing_extra}]'",
              file=sys.stderr)
        return 2
    except ValueError as err:
        if not is_pursuit_error(err):
            raise  # a library's own ValueError is a bug to see in full
        return print_error(prog, err)
    except OSError as err:
        print(f"{prog}: {os_error_line(err)}", file=sys.stderr)
        return 2
    print(f"{prog}: {message}")
    return 0
