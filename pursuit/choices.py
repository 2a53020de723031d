"""Kept for imports written before the named choices moved to `pursuit.config.choices`."""

from pursuit.config.choices import *  # noqa: F403
