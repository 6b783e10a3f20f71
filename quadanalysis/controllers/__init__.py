"""Altitude controllers: PID (eq. 19), MPC (eq. 20), SMC (eq. 21), LQR (beyond the paper),
one interface (:mod:`~quadanalysis.controllers.base`), one registry
(:mod:`~quadanalysis.controllers.registry`).

``make_controller(name, params, **overrides)`` builds one by name, with Table 1 defaults.
"""

from __future__ import annotations

from typing import Any

from quadanalysis.controllers.base import (
    AltitudeController,
    AttitudeStabilizer,
    ControllerConfigError,
)
from quadanalysis.controllers.registry import (
    CONTROLLER_NAMES,
    PAPER_CONTROLLERS,
    REGISTRY,
    controller_spec,
)
from quadanalysis.params import QuadParams

__all__ = [
    "AltitudeController",
    "AttitudeStabilizer",
    "ControllerConfigError",
    "CONTROLLER_NAMES",
    "PAPER_CONTROLLERS",
    "REGISTRY",
    "controller_class",
    "make_controller",
]


def controller_class(name: str) -> type[AltitudeController]:
    """The class implementing controller ``name`` (see :data:`CONTROLLER_NAMES`)."""
    return controller_spec(name).cls


def make_controller(name: str, params: QuadParams, **overrides: Any) -> AltitudeController:
    """Controller ``name`` for vehicle ``params``, Table 1 defaults overridden by ``overrides``.

    Examples
    --------
    >>> from quadanalysis import QuadParams
    >>> smc = make_controller("smc", QuadParams(), switching="tanh", boundary_layer=0.05)
    >>> smc.Ka, smc.switching, smc.sample_time  # Table 1's Ka, sample time 1 ms
    (18.0, 'tanh', 0.001)
    """
    cls = controller_class(name)
    try:
        return cls(params, **overrides)
    except TypeError as error:
        raise ControllerConfigError(f"controller {name}: {error}") from None
