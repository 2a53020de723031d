"""Kept for imports written before the checks moved to `pursuit.config.checks`."""

from pursuit.config.checks import MAX_SEED, UPPER_BOUNDS, ConfigError, unknown_key, validate  # noqa: F401
