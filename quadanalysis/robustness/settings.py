"""The ``[robustness]`` settings; they live in :mod:`quadanalysis.settings.robustness` (all
settings are validated in one place) and are re-exported here under their old names."""

from quadanalysis.settings.robustness import EFFECTS, RobustnessSettings, robustness_settings

__all__ = ["EFFECTS", "RobustnessSettings", "robustness_settings"]
