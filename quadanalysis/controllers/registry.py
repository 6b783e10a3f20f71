"""The controller registry: every altitude controller declared once.

Everything that lists controllers — the CLI's choices, the config sections, the report's
sections and figures, figure colours, the robustness campaign, the claims — reads
:data:`REGISTRY`; nothing else spells the list out. A new controller needs its own module
and one :class:`ControllerSpec` entry here, nothing else.

Modules are named by import path and loaded on first use, so that importing the registry
(and the CLI, which only needs the names) does not import OSQP or python-control.
"""

from __future__ import annotations

import importlib
from dataclasses import asdict, dataclass, fields
from typing import Any

from quadanalysis.controllers.base import AltitudeController, ControllerConfigError
from quadanalysis.params import QuadParams

__all__ = [
    "ControllerSpec",
    "REGISTRY",
    "CONTROLLER_NAMES",
    "PAPER_CONTROLLERS",
    "controller_spec",
    "build_controller",
]


@dataclass(frozen=True)
class ControllerSpec:
    """One controller's entry.

    Attributes
    ----------
    name : str
        Short name: CLI choice, config section ``[name]``, JSON key, file-name part.
    label : str
        Name as printed ("PID", "MPC", ...).
    colour : str
        Its colour in every figure (hex).
    module : str
        Import path of the module holding the class and its settings dataclass.
    class_name, settings_name : str
        The controller class in ``module`` and its settings dataclass (in ``settings_module``
        if given, else in ``module``).
    description : str
        One line for ``--help`` and listings.
    table1_key : str or None
        Its section in the paper's Table 1 (``paper_results/table1.toml``), None if the paper
        has none.
    in_paper : bool
        One of the paper's three controllers (its Figures 4-9 and claims).
    sample_time_overridable : bool
        Whether ``[robustness] sample_time`` replaces its sample time (quasi-continuous laws;
        the MPC keeps its design Δt).
    analyser : str or None
        ``"module:function"`` of its stability analyser, called as
        ``function(runner, name)`` and returning evidence with ``to_dict(include_series)``.
    settings_module : str or None
        Where the settings dataclass lives when not in ``module``.
    """

    name: str
    label: str
    colour: str
    module: str
    class_name: str
    settings_name: str
    description: str
    table1_key: str | None
    in_paper: bool
    sample_time_overridable: bool
    analyser: str | None = None
    settings_module: str | None = None

    @property
    def cls(self) -> type[AltitudeController]:
        return getattr(importlib.import_module(self.module), self.class_name)

    @property
    def settings_class(self) -> type:
        module = self.settings_module or self.module
        return getattr(importlib.import_module(module), self.settings_name)

    @property
    def settings_keys(self) -> tuple[str, ...]:
        """The keys its config section accepts (the settings dataclass's fields)."""
        return tuple(f.name for f in fields(self.settings_class))

    def analyse(self, runner: Any) -> Any:
        """Run its stability analyser (None if it has none)."""
        if self.analyser is None:
            return None
        module, function = self.analyser.split(":")
        return getattr(importlib.import_module(module), function)(runner, self.name)


REGISTRY: dict[str, ControllerSpec] = {
    spec.name: spec
    for spec in (
        ControllerSpec(
            name="pid",
            label="PID",
            colour="#1f77b4",
            module="quadanalysis.controllers.pid",
            class_name="PID",
            settings_name="PIDSettings",
            settings_module="quadanalysis.controllers.paper_settings",
            description="PID altitude law of eq. (19) as a thrust deviation about hover",
            table1_key="pid",
            in_paper=True,
            sample_time_overridable=True,
            analyser="quadanalysis.stability.pid:pid_evidence",
        ),
        ControllerSpec(
            name="mpc",
            label="MPC",
            colour="#2ca02c",
            module="quadanalysis.controllers.mpc",
            class_name="MPC",
            settings_name="MPCSettings",
            settings_module="quadanalysis.controllers.paper_settings",
            description="Wang's discrete MPC of eq. (20), QP solved with OSQP",
            table1_key="mpc",
            in_paper=True,
            sample_time_overridable=False,
            analyser="quadanalysis.stability.mpc:mpc_evidence",
        ),
        ControllerSpec(
            name="smc",
            label="SMC",
            colour="#d62728",
            module="quadanalysis.controllers.smc",
            class_name="SMC",
            settings_name="SMCSettings",
            settings_module="quadanalysis.controllers.paper_settings",
            description="sliding-mode law of eq. (21) (sgn, sat or tanh switching)",
            table1_key="smc",
            in_paper=True,
            sample_time_overridable=True,
            analyser="quadanalysis.stability.smc:smc_evidence",
        ),
        ControllerSpec(
            name="lqr",
            label="LQR",
            colour="#9467bd",
            module="quadanalysis.controllers.lqr",
            class_name="LQR",
            settings_name="LQRSettings",
            description="discrete LQR with integral action (a baseline beyond the paper)",
            table1_key=None,
            in_paper=False,
            sample_time_overridable=True,
            analyser="quadanalysis.controllers.lqr:lqr_evidence",
        ),
    )
}

#: Every registered controller, in registry order.
CONTROLLER_NAMES: tuple[str, ...] = tuple(REGISTRY)

#: The paper's three controllers: its Figures 4-9 and the comparisons its claims make.
PAPER_CONTROLLERS: tuple[str, ...] = tuple(n for n, s in REGISTRY.items() if s.in_paper)


def controller_spec(name: str) -> ControllerSpec:
    """The registry entry of ``name``; ControllerConfigError naming the allowed ones."""
    try:
        return REGISTRY[name]
    except KeyError:
        raise ControllerConfigError(
            f"controller={name!r} is unknown (allowed: {', '.join(CONTROLLER_NAMES)})"
        ) from None


def build_controller(
    name: str, params: QuadParams, settings: Any = None, **extra: Any
) -> AltitudeController:
    """Controller ``name`` for vehicle ``params`` from its settings dataclass (default: its
    defaults, Table 1 where the paper gives them), with ``extra`` keyword overrides."""
    spec = controller_spec(name)
    # None in a settings field means "the constructor's own default" (Table 1 values, or a
    # choice the run path makes, such as the MPC's thrust constraints).
    options = {k: v for k, v in asdict(settings).items() if v is not None} if settings else {}
    options.update(extra)
    try:
        return spec.cls(params, **options)
    except TypeError as error:
        raise ControllerConfigError(f"controller {name}: {error}") from None
