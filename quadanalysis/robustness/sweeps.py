"""One-parameter worst-case sweeps and the PID's analytic stability bounds.

Each sweep varies one parameter (every other effect nominal, saturation as configured) and runs
all its values as one batch per controller. A value *fails* when the run diverges, does not
settle within ``settle_band`` by the end, or overshoots more than ``overshoot_limit_pct``; the
first failure is the failing value nearest to nominal (on each side for the two-sided mass
sweep), and the tolerated range the values from nominal up to it.

PID stability bounds (hover model, no saturation). With actual mass m' and the nominal
feed-forward m g the PID loop is m' s³ + Kd s² + Kp s + Ki (the feed-forward error is a constant
disturbance), Hurwitz iff Kd·Kp > m'·Ki: m' < Kd Kp/Ki. A first-order motor lag τ adds a pole:
τ m s⁴ + m s³ + Kd s² + Kp s + Ki; Routh-Hurwitz gives Kp (Kd m − Kp τ m) > Ki m², i.e.
τ < (Kp Kd − Ki m)/Kp², checked with numpy roots. The simulated sweeps classify a run as
unstable when its error envelope grows (max |e| over the last quarter of a long run above the
max over the quarter before); the sample-and-hold loop's exact bound (eigenvalues of the
discretized closed loop) is reported beside the continuous one.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import scipy.linalg

from quadanalysis.controllers.registry import CONTROLLER_NAMES
from quadanalysis.references import Step
from quadanalysis.robustness.campaign import (
    STACK_LIMIT,
    BatchJob,
    Draws,
    nominal_draws,
    run_metrics,
    settings_with,
    simulate_jobs,
)
from quadanalysis.robustness.settings import RobustnessSettings
from quadanalysis.runs import Runner, as_runner
from quadanalysis.scenarios import Scenario
from quadanalysis.simulate import HoverPlant, SimulationResult

__all__ = [
    "SWEEPS",
    "sweep_values",
    "run_sweeps",
    "sweep_jobs",
    "sweep_tables",
    "pid_mass_bound",
    "pid_lag_bound",
    "pid_lag_bound_roots",
    "pid_discrete_spectral_radius",
    "pid_stability_sweeps",
]

#: Sweep name → (Draws field, label, unit, settings key of the range).
SWEEPS: dict[str, tuple[str, str, str, str]] = {
    "mass": ("mass_factor", "mass deviation m′/m − 1", "", "mass_sweep"),
    "disturbance": ("force", "constant vertical force (down)", "N", "disturbance_sweep"),
    "motor_lag": ("motor_lag", "motor time constant", "s", "motor_lag_sweep"),
    "noise": ("noise_scale", "noise scale (x noise_z, noise_z_dot)", "", "noise_sweep"),
}


def sweep_values(settings: RobustnessSettings, name: str) -> np.ndarray:
    """The swept values of sweep ``name`` (for ``mass`` the relative deviation m'/m − 1)."""
    low, high = getattr(settings, SWEEPS[name][3])
    values = np.linspace(low, high, settings.sweep_points)
    return np.round(values, 12)


def _sweep_draws(settings: RobustnessSettings, name: str) -> Draws:
    values = sweep_values(settings, name)
    field = SWEEPS[name][0]
    column = 1.0 + values if name == "mass" else values
    draws = nominal_draws(values.size, **{field: column})
    # one noise stream for every noise level (common random numbers)
    return Draws(**{**draws.__dict__, "run_ids": np.zeros(values.size, dtype=int)})


def _criterion(diverged: bool, settled: bool, overshoot: float, limit: float) -> str | None:
    if diverged:
        return "diverged"
    if not settled:
        return "not settled"
    if not overshoot <= limit:
        return f"overshoot > {limit:g} %"
    return None


def _first_failure(values: np.ndarray, criteria: list[str | None], side: int) -> dict | None:
    """Nearest failing value to 0 on ``side`` (+1 above, −1 below, 0 both)."""
    order = np.argsort(np.abs(values), kind="stable")
    for i in order:
        v = values[i]
        if side > 0 and v < 0 or side < 0 and v > 0:
            continue
        if criteria[i] is not None:
            return {"value": float(v), "criterion": criteria[i]}
    return None


def _tolerated(values: np.ndarray, criteria: list[str | None]) -> list[float | None]:
    """[low, high]: the passing values reached from 0 without a failure (None if none pass)."""
    out: list[float | None] = []
    for side in (-1, 1):
        best = None
        candidates = [i for i in np.argsort(np.abs(values), kind="stable") if side * values[i] >= 0]
        for i in candidates:
            if criteria[i] is not None:
                break
            best = float(values[i])
        out.append(best)
    return out


def sweep_jobs(
    settings: RobustnessSettings,
    *,
    controllers: tuple[str, ...] = CONTROLLER_NAMES,
    names: tuple[str, ...] = tuple(SWEEPS),
) -> list[BatchJob]:
    """One :class:`BatchJob` per controller: every value of every sweep in ``names``."""
    plain = settings_with(settings, effects=("saturation",) if settings.saturate else ())
    noise_on = settings_with(plain, effects=(*plain.effects, "noise"))
    batch = Draws.concatenate([_sweep_draws(settings, name) for name in names])
    label = f"sweeps ({', '.join(names)})"
    return [BatchJob(controller, batch, noise_on, label=label) for controller in controllers]


def sweep_tables(
    settings: RobustnessSettings,
    jobs: list[BatchJob],
    results: list[SimulationResult],
    *,
    names: tuple[str, ...] = tuple(SWEEPS),
) -> dict[str, Any]:
    """:func:`run_sweeps`' output from the results of :func:`sweep_jobs`' jobs."""
    plain = settings_with(settings, effects=("saturation",) if settings.saturate else ())
    sizes = [len(sweep_values(settings, name)) for name in names]
    out: dict[str, Any] = {}
    for name in names:
        field, label, unit, _ = SWEEPS[name]
        out[name] = {"label": label, "unit": unit, "values": sweep_values(settings, name).tolist()}
    for job, result in zip(jobs, results, strict=True):
        controller = job.name
        metrics = run_metrics(result, plain)
        start = 0
        for name, size in zip(names, sizes, strict=True):
            index = slice(start, start + size)
            start += size
            values = np.asarray(out[name]["values"])
            criteria = [
                _criterion(d, s, o, settings.overshoot_limit_pct)
                for d, s, o in zip(
                    metrics["diverged"][index],
                    metrics["settled"][index],
                    metrics["overshoot_pct"][index],
                    strict=True,
                )
            ]
            entry: dict[str, Any] = {
                "settling_time": metrics["settling_time"][index].tolist(),
                "overshoot_pct": metrics["overshoot_pct"][index].tolist(),
                "rmse": metrics["rmse"][index].tolist(),
                "control_total_variation": metrics["control_total_variation"][index].tolist(),
                "criterion": criteria,
                "first_failure": _first_failure(values, criteria, 0),
                "tolerated": _tolerated(values, criteria),
            }
            if name == "mass":
                entry["first_failure_below"] = _first_failure(values, criteria, -1)
                entry["first_failure_above"] = _first_failure(values, criteria, +1)
            out[name][controller] = entry
    return out


def run_sweeps(
    config: Runner | Any,
    settings: RobustnessSettings,
    *,
    controllers: tuple[str, ...] = CONTROLLER_NAMES,
    names: tuple[str, ...] = tuple(SWEEPS),
    progress: Callable[[str], None] | None = None,
    stack_limit: int = STACK_LIMIT,
) -> dict[str, Any]:
    """All sweeps, every sweep's values in one batch per controller (controllers with the same
    sample time stacked in one batch, see :func:`~quadanalysis.robustness.campaign.
    simulate_jobs`).

    Returns
    -------
    dict
        ``sweeps.<name>``: ``label``, ``unit``, ``values`` and per controller
        ``settling_time`` (s), ``overshoot_pct`` (%), ``criterion`` (None where the value
        passes), ``first_failure`` ({value, criterion} or None), for ``mass`` also
        ``first_failure_below`` / ``first_failure_above``, and ``tolerated`` [low, high].
    """
    jobs = sweep_jobs(settings, controllers=controllers, names=names)
    results = simulate_jobs(config, jobs, stack_limit=stack_limit, progress=progress)
    return sweep_tables(settings, jobs, results, names=names)


# ------------------------------------------------------------------------ PID stability bounds


def pid_mass_bound(Kp: float, Ki: float, Kd: float) -> float:
    """Largest actual mass m' (kg) for which m' s³ + Kd s² + Kp s + Ki is Hurwitz: Kd Kp/Ki."""
    return Kd * Kp / Ki if Ki > 0 else float("inf")


def pid_lag_bound(mass: float, Kp: float, Ki: float, Kd: float) -> float:
    """Largest motor lag τ (s) keeping τ m s⁴ + m s³ + Kd s² + Kp s + Ki Hurwitz (Routh).

    τ* = (Kp Kd − Ki m)/Kp²; requires Kp Kd > Ki m (the lag-free loop stable).
    """
    return (Kp * Kd - Ki * mass) / (Kp * Kp)


def pid_lag_bound_roots(
    mass: float, Kp: float, Ki: float, Kd: float, tau_max: float = 10.0, tol: float = 1e-10
) -> float:
    """The same bound found with numpy roots: bisection on the largest real part, s."""

    def unstable(tau: float) -> bool:
        roots = np.roots([tau * mass, mass, Kd, Kp, Ki])
        return bool(np.max(roots.real) > 0.0)

    low, high = 1e-9, tau_max
    if not unstable(high):
        return float("inf")
    while high - low > tol * max(1.0, high):
        mid = 0.5 * (low + high)
        if unstable(mid):
            high = mid
        else:
            low = mid
    return 0.5 * (low + high)


def pid_discrete_spectral_radius(
    mass: float, Kp: float, Ki: float, Kd: float, dt: float, tau: float = 0.0
) -> float:
    """Spectral radius of the sample-and-hold PID loop on the hover model (with motor lag τ).

    Plant (z, ż[, T]) discretized exactly for an input held over ``dt``; the PID of
    :class:`~quadanalysis.controllers.pid.PID`: u_k = Kp e_k + Kd ė_k + I_k,
    I_k = I_{k−1} + Ki dt e_k. Below 1: stable.
    """
    if tau > 0:
        a = np.array([[0, 1, 0], [0, 0, -1 / mass], [0, 0, -1 / tau]], dtype=float)
        b = np.array([0, 0, 1 / tau], dtype=float)
    else:
        a = np.array([[0, 1], [0, 0]], dtype=float)
        b = np.array([0, -1 / mass], dtype=float)
    n = a.shape[0]
    big = np.zeros((n + 1, n + 1))
    big[:n, :n] = a * dt
    big[:n, n] = b * dt
    phi = scipy.linalg.expm(big)
    ad, bd = phi[:n, :n], phi[:n, n]
    # state (x, I_{k-1}); u_k = (Kp + Ki dt) z + Kd ż + I_{k-1}
    gain = np.zeros(n + 1)
    gain[0], gain[1], gain[n] = Kp + Ki * dt, Kd, 1.0
    m = np.zeros((n + 1, n + 1))
    m[:n, :n] = ad
    m[n, 0], m[n, n] = Ki * dt, 1.0
    m[:n, :] += np.outer(bd, gain)
    return float(np.max(np.abs(np.linalg.eigvals(m))))


def _discrete_bound(fn: Callable[[float], float], low: float, high: float) -> float:
    """Bisection for the parameter where the spectral radius crosses 1."""
    if fn(high) <= 1.0 or fn(low) > 1.0:
        return float("nan")
    for _ in range(80):
        mid = 0.5 * (low + high)
        if fn(mid) > 1.0:
            high = mid
        else:
            low = mid
    return 0.5 * (low + high)


def _growing(t: np.ndarray, error: np.ndarray, diverged: np.ndarray) -> np.ndarray:
    """Per run: the error envelope grows (last quarter vs the quarter before) or diverged."""
    k = t.size
    late = np.nanmax(np.abs(error[:, 3 * k // 4 :]), axis=1)
    before = np.nanmax(np.abs(error[:, k // 2 : 3 * k // 4]), axis=1)
    return diverged | ~np.isfinite(late) | (late > before)


def pid_stability_sweeps(
    config: Runner | Any,
    *,
    span: float = 0.1,
    points: int = 21,
    mass_dt: float = 0.02,
    mass_duration: float = 300.0,
    lag_dt: float = 0.005,
    lag_duration: float = 60.0,
) -> dict[str, Any]:
    """Simulated PID instability onset vs the analytic bounds (no saturation, hover model).

    Mass: m' on bound·(1 + linspace(−span, span, points)), PID and plant step ``mass_dt``,
    ``mass_duration`` s. Motor lag: τ on τ*·(1 + linspace(−span, span, points)) at the nominal
    mass, step ``lag_dt``, ``lag_duration`` s. Each run starts 1 m from the set-point.

    Returns
    -------
    dict
        ``mass`` and ``motor_lag``: ``analytic`` (continuous bound: kg / s), ``discrete``
        (the sampled loop's exact bound), ``grid``, ``unstable`` (bool per grid value),
        ``first_unstable`` (smallest unstable grid value), ``relative_error`` of that against
        ``analytic``; for the lag also ``numpy_roots``.
    """
    runner = as_runner(config)
    vehicle = runner.settings.vehicle
    pid = runner.controller("pid")
    kp, ki, kd = pid.Kp, pid.Ki, pid.Kd
    out: dict[str, Any] = {"gains": {"Kp": kp, "Ki": ki, "Kd": kd}}
    relative = np.linspace(-span, span, points)

    # mass
    bound = pid_mass_bound(kp, ki, kd)
    masses = bound * (1.0 + relative)
    law = runner.controller("pid", dt=mass_dt)
    result = runner.run(
        law,
        _bound_scenario(mass_duration),
        plant=HoverPlant(vehicle, mass=masses),
        batch_size=masses.size,
        plant_step=mass_dt,
        record_step=max(mass_dt, 0.1),
        saturate=False,
        divergence_bound=1e9,
    )
    unstable = _growing(result.t, result.z - result.z_ref, np.asarray(result.diverged))
    discrete = _discrete_bound(
        lambda m: pid_discrete_spectral_radius(m, kp, ki, kd, mass_dt), 0.5 * bound, 2.0 * bound
    )
    out["mass"] = _bound_entry(bound, discrete, masses, unstable, "kg", vehicle.m, mass_dt)

    # motor lag at the nominal mass
    tau_bound = pid_lag_bound(vehicle.m, kp, ki, kd)
    taus = tau_bound * (1.0 + relative)
    law = runner.controller("pid", dt=lag_dt)
    from quadanalysis.robustness.plants import UncertainHoverPlant

    plant = UncertainHoverPlant(vehicle, motor_lag=taus)
    result = runner.run(
        law,
        _bound_scenario(lag_duration),
        plant=plant,
        x0=plant.initial_state(),
        batch_size=taus.size,
        plant_step=lag_dt,
        record_step=max(lag_dt, 0.01),
        saturate=False,
        divergence_bound=1e9,
    )
    unstable = _growing(result.t, result.z - result.z_ref, np.asarray(result.diverged))
    discrete = _discrete_bound(
        lambda tau: pid_discrete_spectral_radius(vehicle.m, kp, ki, kd, lag_dt, tau),
        0.2 * tau_bound,
        2.0 * tau_bound,
    )
    entry = _bound_entry(tau_bound, discrete, taus, unstable, "s", None, lag_dt)
    entry["numpy_roots"] = pid_lag_bound_roots(vehicle.m, kp, ki, kd)
    out["motor_lag"] = entry
    return out


def _bound_scenario(duration: float) -> Scenario:
    """A 1 m climb held for ``duration`` s, unsaturated (the stability-bound sweeps)."""
    return Scenario(
        name="",
        duration=duration,
        reference=Step(final=-1.0),
        kind="step",
        figures={},
        description=f"1 m climb, {duration:g} s, no thrust limits (stability bounds)",
    )


def _bound_entry(
    analytic: float,
    discrete: float,
    grid: np.ndarray,
    unstable: np.ndarray,
    unit: str,
    nominal_mass: float | None,
    dt: float,
) -> dict[str, Any]:
    first = grid[unstable][0] if np.any(unstable) else float("nan")
    spacing = float(grid[1] - grid[0]) if grid.size > 1 else float("nan")
    entry: dict[str, Any] = {
        "analytic": float(analytic),
        "discrete": float(discrete),
        "dt": dt,
        "unit": unit,
        "grid": grid.tolist(),
        "grid_spacing": spacing,
        "unstable": [bool(v) for v in unstable],
        "first_unstable": float(first),
        "relative_error": float((first - analytic) / analytic),
        "monotone": bool(np.all(np.diff(unstable.astype(int)) >= 0)),
    }
    if nominal_mass is not None:
        entry["analytic_ratio"] = float(analytic / nominal_mass)
    return entry
