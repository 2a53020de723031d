"""Optional dependencies (pyproject's extras): a missing one is one line naming the extra to install."""

from __future__ import annotations

import importlib

from pursuit.errors import PursuitError


class MissingExtraError(PursuitError):
    """An optional dependency is not installed; the message names the pip extra that brings it."""


def require_extra(module: str, extra: str, what: str):
    """Import ``module`` or raise one `MissingExtraError` line: ``what`` needs ``pursuit[extra]``."""
    try:
        return importlib.import_module(module)
    except ImportError:
        raise MissingExtraError(
            f"{what} needs the optional '{extra}' extra ({module} is not installed); "
            f"install it with pip install 'pursuit[{extra}]' (or pip install -e '.[{extra}]' in a clone)"
        ) from None
