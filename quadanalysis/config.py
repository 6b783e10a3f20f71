"""Older names of the settings layer, kept working: ``Config`` is
:class:`quadanalysis.settings.Settings`, ``load_config`` / ``parse_config`` are
:func:`~quadanalysis.settings.load_settings` / :func:`~quadanalysis.settings.parse_settings`.
"""

from __future__ import annotations

from quadanalysis.settings import (
    SIMULATION_KEYS,
    ConfigError,
    Settings,
    load_settings,
    parse_settings,
)

__all__ = ["Config", "ConfigError", "load_config", "parse_config", "SIMULATION_KEYS"]

Config = Settings
load_config = load_settings
parse_config = parse_settings
