"""What every stability analysis returns, and the conversion of its data to strict JSON.

An analyser (the registry's ``analyser`` of a controller) returns an object with
``to_dict(include_series=False) -> dict`` whose values are plain JSON data and which has a
``verdict`` sentence; :class:`StabilityEvidence` collects them for one set of settings.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from quadanalysis.runs import Runner
from quadanalysis.settings import Settings, load_settings

__all__ = ["Evidence", "StabilityEvidence", "to_jsonable", "runner_for"]


class Evidence(Protocol):
    """One controller's stability evidence."""

    def to_dict(self, include_series: bool = False) -> dict[str, Any]: ...


@dataclass(frozen=True, eq=False)
class StabilityEvidence:
    """The stability evidence of one study.

    Attributes
    ----------
    settings : Settings
    open_loop : dict
        :func:`~quadanalysis.stability.open_loop.open_loop_stability`.
    controllers : dict
        Controller name → its evidence (registry order; controllers without an analyser are
        absent).
    """

    settings: Settings
    open_loop: dict[str, Any]
    controllers: dict[str, Any] = field(default_factory=dict)

    def __getattr__(self, name: str) -> Any:
        # evidence.pid, evidence.mpc, ... as the older StabilityAnalyses had them
        controllers = self.__dict__.get("controllers", {})
        if name in controllers:
            return controllers[name]
        raise AttributeError(name)

    @property
    def config(self) -> Settings:
        return self.settings

    def to_dict(self, include_series: bool = False) -> dict[str, Any]:
        """All of it as strict-JSON data: ``vehicle``, ``mass_kg``, ``open_loop`` and one
        section per controller, each with a ``verdict`` sentence."""
        out: dict[str, Any] = {
            "vehicle": self.settings.vehicle_preset,
            "mass_kg": self.settings.vehicle.m,
            "open_loop": self.open_loop,
        }
        for name, evidence in self.controllers.items():
            out[name] = evidence.to_dict(include_series)
        return to_jsonable(out)


def to_jsonable(value: Any) -> Any:
    """Recursively convert numpy scalars/arrays, tuples and complex numbers ([re, im]) to plain
    JSON data; a non-finite float becomes None."""
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, complex | np.complexfloating):
        return [to_jsonable(float(value.real)), to_jsonable(float(value.imag))]
    if isinstance(value, float | np.floating):
        value = float(value)
        return value if math.isfinite(value) else None
    return value


def runner_for(config: Settings | None, runner: Runner | None) -> Runner:
    """``runner`` if given, else a new :class:`Runner` for ``config`` (default settings)."""
    if runner is not None:
        return runner
    return Runner(config if config is not None else load_settings(None))
