"""The three altitude laws on the coupled 6-DOF model with the PD attitude stabilizer.

Cases (hover hold at z_d = 0, nominal vehicle, saturation as configured):

* ``tilt <φ0> deg``: the vehicle starts at rest, level in pitch and yaw, rolled by φ0; the PD
  stabilizer of :mod:`quadanalysis.attitude` brings φ back to zero within about 0.5 s.
* ``level``: no tilt, no torque: the baseline each controller's losses are compared with.
* ``roll torque``: level start, a rectangular roll-torque pulse (``torque_disturbance`` N·m for
  ``torque_duration`` s from ``torque_start`` s) tilts the vehicle and the stabilizer recovers.

While tilted only cosφ cosθ of the thrust acts vertically (eq. (15)). The SMC of eq. (21)
divides by cosφ cosθ and so keeps the vertical thrust; the PID of eq. (19) and the MPC (designed
on the hover model) do not, and lose altitude until their integral action catches up. The
altitude loss is max(z − z_d) over the run, m (z down: positive means below the set-point).

The attitude loop must run fast: the MPC (Δt = 0.05 s) is wrapped in
:class:`~quadanalysis.robustness.wrappers.MultiRate` so that the engine samples the stabilizer at
the plant step while the MPC keeps its own sample time.

:func:`coupled_study` runs every case of every controller in one batch (the controllers side
by side, :class:`~quadanalysis.robustness.wrappers.StackedControllers`; one roll-torque pulse per
run): the same numbers as one :func:`coupled_run` per case, which a test checks bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from quadanalysis.attitude import PDAttitude
from quadanalysis.controllers.base import AltitudeController
from quadanalysis.controllers.registry import CONTROLLER_NAMES
from quadanalysis.references import Step
from quadanalysis.robustness.plants import DisturbedFullPlant
from quadanalysis.robustness.settings import RobustnessSettings
from quadanalysis.robustness.wrappers import MultiRate, StackedControllers
from quadanalysis.runs import Runner, as_runner
from quadanalysis.scenarios import Scenario
from quadanalysis.simulate import SimulationResult

__all__ = [
    "KINEMATICS_TILTS_DEG",
    "kinematics_comparison",
    "coupled_controller",
    "coupled_run",
    "coupled_batch",
    "coupled_cases",
    "coupled_study",
]


def coupled_controller(
    config: Runner | Any, name: str, attitude: PDAttitude, **overrides: Any
) -> AltitudeController:
    """Controller ``name`` with ``attitude`` for U2..U4, sampled at the plant step."""
    runner = as_runner(config)
    saturate = overrides.pop("saturate", None)
    law = runner.controller(name, attitude=attitude, saturate=saturate, fresh=True, **overrides)
    plant_step = runner.settings.simulation.plant_step
    if abs(law.sample_time - plant_step) > 1e-12:
        law = MultiRate(law, plant_step)
    return law


def coupled_scenario(duration: float, reference: Any = None) -> Scenario:
    """Hold the initial altitude (or follow ``reference``) for ``duration`` s on the 6-DOF
    model."""
    return Scenario(
        name="robustness-coupled",
        duration=duration,
        reference=Step(final=0.0) if reference is None else reference,
        kind="step",
        figures={},
        description=f"6-DOF recovery from a tilt or torque pulse, {duration:g} s",
    )


def coupled_cases(settings: RobustnessSettings) -> dict[str, dict[str, float]]:
    """Case name → initial roll (rad) and roll-torque pulse (N·m, start s, duration s)."""
    cases: dict[str, dict[str, float]] = {
        "level": {"phi0": 0.0, "torque": 0.0, "start": 0.0, "duration": 0.0}
    }
    for tilt in settings.coupled_tilts_deg:
        cases[f"tilt {tilt:g} deg"] = {
            "phi0": math.radians(tilt),
            "torque": 0.0,
            "start": 0.0,
            "duration": 0.0,
        }
    if settings.torque_disturbance != 0.0:
        cases["roll torque"] = {
            "phi0": 0.0,
            "torque": settings.torque_disturbance,
            "start": settings.torque_start,
            "duration": settings.torque_duration,
        }
    return cases


def coupled_run(
    config: Runner | Any,
    name: str,
    settings: RobustnessSettings,
    *,
    phi0: float = 0.0,
    torque: float = 0.0,
    start: float = 0.0,
    duration: float = 0.0,
    reference: Any = None,
    run_duration: float | None = None,
    kinematics: str | None = None,
) -> SimulationResult:
    """One 6-DOF run of controller ``name`` from roll ``phi0`` (rad) with a torque pulse
    (``kinematics`` default: ``[simulation] kinematics``; the initial rates are zero, which
    means the same in both readings)."""
    runner = as_runner(config)
    vehicle = runner.settings.vehicle
    attitude = PDAttitude(vehicle, settings.attitude_natural_frequency, settings.attitude_damping)
    saturate = settings.saturate and settings.enabled("saturation")
    law = coupled_controller(runner, name, attitude, saturate=saturate)
    plant = DisturbedFullPlant(
        vehicle,
        torque=torque,
        start=start,
        duration=duration,
        kinematics=runner.settings.simulation.kinematics if kinematics is None else kinematics,
    )
    x0 = np.zeros(12)
    x0[0] = phi0
    scenario = coupled_scenario(
        settings.coupled_duration if run_duration is None else run_duration, reference
    )
    return runner.run(
        law, scenario, plant=plant, x0=x0, record_step=settings.record_step, saturate=saturate
    )


def coupled_batch(
    config: Runner | Any,
    settings: RobustnessSettings,
    names: tuple[str, ...],
    cases: dict[str, dict[str, float]],
    kinematics: str | None = None,
) -> dict[tuple[str, str], SimulationResult]:
    """Every case of every controller in one batch: (controller, case) → its single-run result.

    Each run is the :func:`coupled_run` of its case (``cases`` as :func:`coupled_cases`
    gives them), with the controllers stacked side by side on one shared stabilizer.
    """
    runner = as_runner(config)
    vehicle = runner.settings.vehicle
    attitude = PDAttitude(vehicle, settings.attitude_natural_frequency, settings.attitude_damping)
    saturate = settings.saturate and settings.enabled("saturation")
    specs = list(cases.values())
    parts = [
        (coupled_controller(runner, name, attitude, saturate=saturate), len(specs))
        for name in names
    ]
    law = parts[0][0] if len(parts) == 1 else StackedControllers(parts)
    runs = [spec for _ in names for spec in specs]
    plant = DisturbedFullPlant(
        vehicle,
        torque=np.array([spec["torque"] for spec in runs], dtype=float),
        start=np.array([spec["start"] for spec in runs], dtype=float),
        duration=np.array([spec["duration"] for spec in runs], dtype=float),
        kinematics=runner.settings.simulation.kinematics if kinematics is None else kinematics,
    )
    x0 = np.zeros((len(runs), 12))
    x0[:, 0] = [spec["phi0"] for spec in runs]
    x0[:, 2] = [spec.get("theta0", 0.0) for spec in runs]
    result = runner.run(
        law,
        coupled_scenario(settings.coupled_duration),
        plant=plant,
        x0=x0,
        batch_size=len(runs),
        record_step=settings.record_step,
        saturate=saturate,
    )
    keys = [(name, case) for name in names for case in cases]
    return {key: result.run(i) for i, key in enumerate(keys)}


def _case_metrics(result: SimulationResult, band: float) -> dict[str, Any]:
    error = result.z - result.z_ref
    phi = result.state[:, 0]
    worst = int(np.nanargmax(error))
    outside = np.flatnonzero(np.abs(error) > band)
    return {
        "altitude_loss": float(np.nanmax(error)),
        "altitude_loss_time": float(result.t[worst]),
        "final_error": float(error[-1]),
        "recovery_time": _recovery_time(result.t, outside),
        "peak_roll_deg": float(np.degrees(np.nanmax(np.abs(phi)))),
        "diverged": bool(result.diverged),
        "peak_thrust": float(result.peak_thrust),
        "control_total_variation": float(result.control_total_variation),
    }


def _recovery_time(t: np.ndarray, outside: np.ndarray) -> float:
    """When the error last entered the band, s; NaN if the run ends outside it (no recovery)."""
    if not outside.size:
        return 0.0
    if outside[-1] + 1 >= t.size:
        return math.nan
    return float(t[outside[-1] + 1])


def coupled_study(
    config: Runner | Any,
    settings: RobustnessSettings,
    *,
    controllers: tuple[str, ...] = CONTROLLER_NAMES,
    progress: Callable[[str], None] | None = None,
    keep_series: bool = True,
) -> dict[str, Any]:
    """Every case for every controller.

    Returns
    -------
    dict
        ``cases`` (the case definitions), ``attitude`` (the stabilizer's gains),
        ``recovery_band`` (m), and per controller per case: ``altitude_loss`` (m, max of
        z − z_d), ``altitude_loss_time`` (s), ``final_error`` (m), ``recovery_time`` (s, last
        exit from ±recovery_band), ``peak_roll_deg``, ``diverged``, ``peak_thrust`` (N),
        ``control_total_variation`` (N), ``tilt_induced_loss`` (m: altitude loss minus that
        of the same controller's ``level`` run, which removes the SMC's chattering floor), and
        with ``keep_series`` the decimated series
        ``t`` (s), ``altitude_error`` (m, h − h_d) and ``roll_deg`` for the figures.
    """
    config = as_runner(config)
    cases = coupled_cases(settings)
    band = 0.01
    attitude = PDAttitude(
        config.settings.vehicle, settings.attitude_natural_frequency, settings.attitude_damping
    )
    out: dict[str, Any] = {
        "cases": {k: dict(v) for k, v in cases.items()},
        "attitude": attitude.settings(),
        "recovery_band": band,
        "duration": settings.coupled_duration,
    }
    stride = max(1, round(0.02 / settings.record_step))
    if progress is not None:
        for name in controllers:
            progress(f"campaign {name}: coupled 6-DOF ({len(cases)} cases, one batch)")
    results = coupled_batch(config, settings, controllers, cases)
    for name in controllers:
        per_case: dict[str, Any] = {}
        for case in cases:
            result = results[name, case]
            entry = _case_metrics(result, band)
            if keep_series:
                entry["t"] = result.t[::stride].tolist()
                entry["altitude_error"] = (-(result.z - result.z_ref))[::stride].tolist()
                entry["roll_deg"] = np.degrees(result.state[::stride, 0]).tolist()
            per_case[case] = entry
        level = per_case["level"]["altitude_loss"]
        for entry in per_case.values():
            entry["tilt_induced_loss"] = entry["altitude_loss"] - level
        out[name] = per_case
    out["kinematics"] = kinematics_comparison(config, settings, controllers=controllers)
    return out


#: Initial tilts at which the kinematics comparison runs, deg.
KINEMATICS_TILTS_DEG: tuple[float, ...] = (10.0, 30.0)


def kinematics_comparison(
    config: Runner | Any,
    settings: RobustnessSettings,
    *,
    controllers: tuple[str, ...] = CONTROLLER_NAMES,
    tilts_deg: tuple[float, ...] = KINEMATICS_TILTS_DEG,
) -> dict[str, Any]:
    """What the attitude kinematics change in the coupled study: every controller from each
    initial roll and pitch (φ0 = θ0) in ``tilts_deg`` under the paper's small-angle kinematics
    and the exact ZYX map, side by side.

    Returns
    -------
    dict
        ``tilts_deg``, ``band`` (m) and per controller, per tilt ("tilt 10 deg"), per mode
        ("paper", "exact"): ``altitude_loss`` (m), ``final_error`` (m), ``recovery_time`` (s),
        ``peak_roll_deg``; and ``difference`` (exact − paper) of each.
    """
    runner = as_runner(config)
    band = 0.01
    # A pure roll keeps θ = 0, where the exact map reduces to the paper's (φ̇ = p): the
    # readings differ only with roll and pitch together, so both are tilted.
    cases = {
        f"tilt {tilt:g} deg": {
            "phi0": math.radians(tilt), "theta0": math.radians(tilt), "torque": 0.0,
            "start": 0.0, "duration": 0.0,
        }
        for tilt in tilts_deg
    }  # fmt: skip
    keys = ("altitude_loss", "final_error", "recovery_time", "peak_roll_deg")
    modes = {
        mode: coupled_batch(runner, settings, controllers, cases, kinematics=mode)
        for mode in ("paper", "exact")
    }
    out: dict[str, Any] = {"tilts_deg": list(tilts_deg), "band": band}
    for name in controllers:
        per_tilt: dict[str, Any] = {}
        for case in cases:
            entry = {
                mode: {k: _case_metrics(results[name, case], band)[k] for k in keys}
                for mode, results in modes.items()
            }
            entry["difference"] = {k: entry["exact"][k] - entry["paper"][k] for k in keys}
            per_tilt[case] = entry
        out[name] = per_tilt
    return out
