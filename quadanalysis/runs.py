"""The one run path: (settings, controller, scenario) → a simulated run.

:class:`Runner` is the only place that turns settings into a run. It owns three choices that
used to be made (differently) in many places:

* **the plant step**: the configured ``[simulation] plant_step``, or — for a derived sample
  time that it does not divide (``[mpc] dt = "paper"``, Δt ≈ 0.04826 s) — the largest step not
  above it that divides the sample time (:func:`plant_step_for`);
* **the thrust constraints**: a run saturates 0 ≤ U1 ≤ U1_max when the settings (or the
  caller) say so, and the MPC's QP constraints follow that choice unless ``[mpc]
  constrain_thrust`` is set. The duration never changes them;
* **the plant**: the hover model of eq. (18) with the settings' vehicle, unless a plant is given.

It also builds each controller once per distinct setting and hands out the same object to
every run that asks for it (the engine resets a controller at the start of each run).
:func:`run_closed_loop` is the one-call form.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from quadanalysis.controllers.base import AltitudeController
from quadanalysis.controllers.registry import build_controller, controller_spec
from quadanalysis.scenarios import SCENARIOS, Scenario, get_scenario
from quadanalysis.settings import Settings
from quadanalysis.simulate import HoverPlant, OpenLoop, Plant, SimulationResult, simulate

__all__ = [
    "Runner",
    "as_runner",
    "run_closed_loop",
    "plant_step_for",
    "controller_key",
    "run_scenario",
    "run_open_loop",
    "open_loop_runs",
]


def plant_step_for(sample_time: float, requested: float) -> float:
    """The largest plant step not above ``requested`` that divides ``sample_time`` (s).

    The MPC's paper preset (Δt ≈ 0.04826 s) is not a multiple of 1 ms; its runs use
    Δt/49 ≈ 0.985 ms instead.
    """
    ratio = sample_time / requested
    if abs(ratio - round(ratio)) <= 1e-9 * max(ratio, 1.0) and round(ratio) >= 1:
        return requested
    return sample_time / math.ceil(ratio)


def _hashable(value: Any) -> Any:
    if isinstance(value, list | tuple):
        return tuple(_hashable(v) for v in value)
    if isinstance(value, dict):
        return tuple(sorted((k, _hashable(v)) for k, v in value.items()))
    return value


def controller_key(name: str, options: dict[str, Any]) -> tuple:
    """The identity of a controller setting: its name and resolved constructor options."""
    return (name, _hashable(options))


class Runner:
    """Builds controllers and runs for one :class:`~quadanalysis.settings.Settings`.

    Parameters
    ----------
    settings : Settings
        Validated settings (vehicle, controllers, simulation).

    Attributes
    ----------
    builds : dict
        :func:`controller_key` → number of constructions (one per distinct setting).
    """

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self._controllers: dict[tuple, AltitudeController] = {}
        self.builds: dict[tuple, int] = {}

    # ------------------------------------------------------------------ controllers
    def saturates(self, saturate: bool | None = None) -> bool:
        """Whether a run clamps the thrust: ``saturate`` if given, else the settings'."""
        return self.settings.simulation.saturate if saturate is None else bool(saturate)

    def controller_options(
        self, name: str, *, saturate: bool | None = None, **extra: Any
    ) -> dict[str, Any]:
        """The constructor options of controller ``name`` for a run (settings, then the run
        path's choices, then ``extra``)."""
        settings = self.settings.controllers[name]
        options = {k: v for k, v in vars(settings).items() if v is not None}
        if name == "mpc" and options.get("constrain_thrust") is None:
            # The MPC's QP constraints follow the run's thrust limits: none for the paper's
            # figures, 0 <= U1 <= U1_max when saturating.
            options["constrain_thrust"] = self.saturates(saturate)
        options.update(extra)
        return options

    def controller(
        self, name: str, *, saturate: bool | None = None, fresh: bool = False, **extra: Any
    ) -> AltitudeController:
        """Controller ``name`` (built on first request of this setting, then shared).

        ``fresh=True`` builds a private instance: for batches that stack several copies of
        one law side by side (each copy keeps its own internal state).
        """
        controller_spec(name)
        options = self.controller_options(name, saturate=saturate, **extra)
        attitude = options.pop("attitude", None)
        key = controller_key(name, {**options, "attitude": id(attitude) if attitude else None})
        law = None if fresh else self._controllers.get(key)
        if law is None:
            law = build_controller(name, self.settings.vehicle, None, attitude=attitude, **options)
            if not fresh:
                self._controllers[key] = law
            self.builds[key] = self.builds.get(key, 0) + 1
        return law

    # ------------------------------------------------------------------ runs
    def plant_step(self, controller: AltitudeController) -> float:
        """The plant step of a run of ``controller``, s."""
        return plant_step_for(controller.sample_time, self.settings.simulation.plant_step)

    def run(
        self,
        controller: str | AltitudeController,
        scenario: str | Scenario,
        *,
        duration: float | None = None,
        saturate: bool | None = None,
        plant: Plant | None = None,
        x0: Any = None,
        batch_size: int | None = None,
        record_step: float | None = None,
        thrust_limits: tuple[float, float] | None = None,
        divergence_bound: float | None = None,
        plant_step: float | None = None,
        progress: Callable[[float], None] | None = None,
        jit: bool | None = None,
        record_runs: Any = None,
        metrics: bool = False,
        settling_band: float = 0.02,
        **extra: Any,
    ) -> SimulationResult:
        """Simulate ``controller`` on ``scenario`` (the one run path).

        Parameters
        ----------
        controller : str or AltitudeController
            A registry name (built through :meth:`controller` with ``extra``) or a built
            controller (``extra`` must then be empty).
        scenario : str or Scenario
            A closed-loop scenario of :mod:`quadanalysis.scenarios`.
        duration : float, optional
            s (default the scenario's). Never changes the constraints or the plant step.
        saturate : bool, optional
            Clamp 0 ≤ U1 ≤ U1_max (default: ``[simulation] saturate``).
        plant : Plant, optional
            Default: the hover model with the settings' vehicle.
        x0, batch_size, record_step, thrust_limits, progress
            As :func:`quadanalysis.simulate.simulate`.
        divergence_bound : float, optional
            m (default ``[simulation] divergence_bound``).
        plant_step : float, optional
            An explicit plant step, s, for a study that chooses its own (the PID stability
            bounds integrate at the sampled loop's step); default :meth:`plant_step`.
        jit : bool, optional
            Compiled kernels on or off (default: ``QUADANALYSIS_JIT``, on when numba is
            installed); a one-off run is faster without (importing numba costs more).
        record_runs, metrics, settling_band
            As :func:`quadanalysis.simulate.simulate`: ``record_runs=()`` with ``metrics=True``
            keeps no trace, only the metrics folded in as the runs go (memory linear in the
            batch size, independent of the duration).

        Returns
        -------
        SimulationResult
        """
        spec = get_scenario(scenario) if isinstance(scenario, str) else scenario
        if spec.kind == "open-loop":
            raise ValueError("scenario='open-loop' runs with Runner.open_loop(), not a controller")
        if isinstance(controller, str):
            law = self.controller(controller, saturate=saturate, **extra)
        else:
            if extra:
                raise TypeError("controller options apply to a controller name only")
            law = controller
        simulation = self.settings.simulation
        return simulate(
            law,
            spec.reference,
            spec.duration if duration is None else duration,
            plant=plant if plant is not None else HoverPlant(self.settings.vehicle),
            x0=x0,
            batch_size=batch_size,
            plant_step=self.plant_step(law) if plant_step is None else plant_step,
            record_step=record_step,
            saturate=self.saturates(saturate),
            thrust_limits=thrust_limits,
            divergence_bound=(
                simulation.divergence_bound if divergence_bound is None else divergence_bound
            ),
            scenario=spec.name,
            progress=progress,
            jit=jit,
            record_runs=record_runs,
            metrics=metrics,
            settling_band=settling_band,
        )

    def open_loop(
        self,
        thrust: float,
        duration: float | None = None,
        *,
        saturate: bool | None = None,
        jit: bool | None = None,
    ) -> SimulationResult:
        """The hover model from rest under constant thrust ``thrust`` (N), through the same
        engine (Fig 3). Only a non-finite state counts as divergence: falling away from the
        reference is the point of these runs."""
        spec = SCENARIOS["open-loop"]
        step = self.settings.simulation.plant_step
        law = OpenLoop(self.settings.vehicle, thrust, sample_time=step)
        return simulate(
            law,
            spec.reference,
            spec.duration if duration is None else duration,
            plant=HoverPlant(self.settings.vehicle),
            plant_step=step,
            saturate=self.saturates(saturate),
            divergence_bound=math.inf,
            scenario="open-loop",
            jit=jit,
        )


def as_runner(source: Settings | Runner | None) -> Runner:
    """``source`` if it is a :class:`Runner`, else a new one for the settings (default: the
    defaults)."""
    if isinstance(source, Runner):
        return source
    if source is None:
        from quadanalysis.settings import load_settings

        source = load_settings(None)
    return Runner(source)


def run_closed_loop(
    settings: Settings, controller: str | AltitudeController, scenario: str | Scenario, **options
) -> SimulationResult:
    """One run through :class:`Runner` (see :meth:`Runner.run` for ``options``)."""
    return Runner(settings).run(controller, scenario, **options)


# --------------------------------------------------------------------------- older names
def run_scenario(
    scenario: str,
    controller: str,
    config: Settings | None = None,
    *,
    saturate: bool | None = None,
    batch_size: int | None = None,
    record_step: float | None = None,
    **controller_overrides: Any,
) -> SimulationResult:
    """Run ``controller`` on ``scenario`` with ``config``'s vehicle (through :class:`Runner`).

    ``saturate`` None takes the settings' choice (off by default, as in the paper).
    """
    from quadanalysis.settings import load_settings

    settings = config if config is not None else load_settings(None)
    return Runner(settings).run(
        controller,
        scenario,
        saturate=saturate,
        batch_size=batch_size,
        record_step=record_step,
        **controller_overrides,
    )


def run_open_loop(
    thrust: float,
    config: Settings | None = None,
    duration: float | None = None,
    *,
    saturate: bool | None = None,
) -> SimulationResult:
    """The hover model from rest under constant thrust ``thrust`` (N) (:meth:`Runner.open_loop`)."""
    from quadanalysis.settings import load_settings

    settings = config if config is not None else load_settings(None)
    return Runner(settings).open_loop(thrust, duration, saturate=saturate)


def open_loop_runs(config: Settings | None = None) -> dict[str, SimulationResult]:
    """The three Fig 3 runs, keyed by label (see ``OPEN_LOOP_THRUST_FRACTIONS``)."""
    from quadanalysis.scenarios import OPEN_LOOP_THRUST_FRACTIONS
    from quadanalysis.settings import load_settings

    runner = Runner(config if config is not None else load_settings(None))
    hover = runner.settings.vehicle.hover_thrust
    return {
        label: runner.open_loop(fraction * hover)
        for label, fraction in OPEN_LOOP_THRUST_FRACTIONS.items()
    }
