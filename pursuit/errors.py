"""The one base class of this project's errors."""

from __future__ import annotations


class PursuitError(ValueError):
    """Bad input: a setting, file or request this project cannot use. Its message is one line that
    names the problem and the fix, and every command prints it as that line (exit code 2) rather
    than a traceback. A ValueError, so code that catches ValueError keeps working."""
