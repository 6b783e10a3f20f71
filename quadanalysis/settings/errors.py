"""The error every settings check raises."""

from __future__ import annotations

__all__ = ["ConfigError"]


class ConfigError(ValueError):
    """A configuration key or value is invalid; the message is one line naming
    ``[section] key``, the value and what is allowed."""
