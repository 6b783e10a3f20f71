"""Everything the report needs about robustness, as plain JSON-ready data, and its verdict.

:func:`run_campaign` (the CLI's ``quadanalysis robustness``) and :func:`robustness_summary` (the
report, fewer samples by default) return the same structure:

``settings``
    The validated ``[robustness]`` section.
``summary.<controller>``
    Monte-Carlo ``success_rate`` (no divergence AND settled in the band by the end),
    ``diverged_rate``, ``settled_rate``, ``within_overshoot_rate``, ``pass_rate`` (settled and
    within the overshoot limit), and ``{median, p5, p95, min, max, n, unit}`` of
    ``settling_time``, ``overshoot_pct``, ``rmse``, ``peak_thrust``, ``time_at_limit``,
    ``control_total_variation``.
``draws``
    Distribution of the drawn parameters.
``sweeps.<parameter>``
    ``values``, and per controller ``first_failure`` ({value, criterion} or None), tolerated
    range, per-value metrics; ``sweeps.mass.pid.stability`` and ``sweeps.motor_lag.pid.stability``
    the simulated instability onset against the analytic bounds.
``coupled``
    6-DOF altitude losses per controller and case.
``verdict``
    ``smc_most_robust`` and the comparisons it rests on, with the cost beside it.
``timings``
    Wall time of each part, s: ``monte_carlo_and_sweeps`` (their batches, run together),
    ``batches`` (per batch, keyed by its controllers), ``stability_bounds``, ``coupled``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from quadanalysis.controllers.registry import CONTROLLER_NAMES, PAPER_CONTROLLERS
from quadanalysis.robustness.campaign import monte_carlo_jobs, monte_carlo_summary, simulate_jobs
from quadanalysis.robustness.coupled import coupled_study
from quadanalysis.robustness.settings import RobustnessSettings, robustness_settings
from quadanalysis.robustness.sweeps import pid_stability_sweeps, sweep_jobs, sweep_tables
from quadanalysis.runs import Runner, as_runner
from quadanalysis.settings import Settings
from quadanalysis.simulate import _jsonable

__all__ = [
    "CAMPAIGN_PARTS",
    "campaign_part",
    "format_campaign",
    "merge_campaign_parts",
    "robustness_summary",
    "robustness_verdict",
    "run_campaign",
]

#: The independent parts of :func:`robustness_summary`, for running them side by side.
CAMPAIGN_PARTS: tuple[str, ...] = ("monte_carlo", "coupled")

Progress = Callable[[str], None] | None


def run_campaign(
    config: Settings | Runner | None = None,
    samples: int | None = None,
    progress: Progress = None,
    *,
    sweeps: bool = True,
    coupled: bool = True,
    controllers: tuple[str, ...] = CONTROLLER_NAMES,
) -> dict[str, Any]:
    """The robustness campaign: Monte-Carlo, sweeps, coupled 6-DOF runs and the verdict.

    Parameters
    ----------
    config : Config, optional
        Vehicle, controllers and the ``[robustness]`` section (default: the defaults).
    samples : int, optional
        Monte-Carlo draws per controller; default ``[robustness] samples`` (1000).
    progress : callable(str), optional
        Called with "campaign <controller> ..." before each part.
    sweeps, coupled : bool
        Include the sweeps (and PID stability bounds) and the 6-DOF study.
    controllers : tuple of str

    Returns
    -------
    dict
        JSON-ready (module docstring for the keys).

    Raises
    ------
    ValueError
        For an invalid ``[robustness]`` key or value (the message names it).
    """
    runner = as_runner(config)
    settings = robustness_settings(runner.settings)
    samples = settings.samples if samples is None else samples
    return _campaign(runner, settings, samples, progress, sweeps, coupled, controllers)


def robustness_summary(
    config: Settings | Runner | None = None,
    samples: int | None = None,
    progress: Progress = None,
    **options: Any,
) -> dict[str, Any]:
    """:func:`run_campaign` for the report: ``samples`` defaults to ``report_samples`` (200)."""
    runner = as_runner(config)
    settings = robustness_settings(runner.settings)
    samples = settings.report_samples if samples is None else samples
    return run_campaign(runner, samples, progress, **options)


def campaign_part(
    config: Settings | Runner | None, part: str, samples: int | None = None
) -> dict[str, Any]:
    """One independent part of :func:`robustness_summary` (for the report's worker processes).

    ``"monte_carlo"``: the Monte-Carlo draws, the sweeps and the theory lines;
    ``"coupled"``: the PID stability-bound sweeps and the 6-DOF study.
    :func:`merge_campaign_parts` joins the two into exactly what :func:`robustness_summary`
    returns (a test checks it).
    """
    runner = as_runner(config)
    settings = robustness_settings(runner.settings)
    samples = settings.report_samples if samples is None else samples
    if part == "monte_carlo":
        alone = replace(settings, stability_check=False)
        data = _campaign(runner, alone, samples, None, True, False, CONTROLLER_NAMES)
        data["settings"] = settings.to_dict()
        return data
    if part == "coupled":
        out: dict[str, Any] = {"timings": {}}
        if settings.stability_check:
            _require_pid_bounds(runner)
            start = time.perf_counter()
            out["bounds"] = pid_stability_sweeps(runner)
            out["timings"]["stability_bounds"] = time.perf_counter() - start
        start = time.perf_counter()
        out["coupled"] = coupled_study(runner, settings, controllers=CONTROLLER_NAMES)
        out["timings"]["coupled"] = time.perf_counter() - start
        return _jsonable(out)
    raise ValueError(f"part={part!r} is unknown (allowed: {', '.join(CAMPAIGN_PARTS)})")


def merge_campaign_parts(parts: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The campaign of :func:`robustness_summary` from its :func:`campaign_part` results."""
    out = dict(parts["monte_carlo"])
    extra = parts["coupled"]
    timings = {**out.get("timings", {}), **extra.get("timings", {})}
    if "bounds" in extra:
        table = out["sweeps"]
        table["mass"]["pid"]["stability"] = extra["bounds"]["mass"]
        table["motor_lag"]["pid"]["stability"] = extra["bounds"]["motor_lag"]
    out["coupled"] = extra["coupled"]
    out.pop("verdict", None)
    out.pop("timings", None)
    out["verdict"] = robustness_verdict(out)
    out["timings"] = timings
    return _jsonable(out)


def _campaign(
    config: Runner,
    settings: RobustnessSettings,
    samples: int,
    progress: Progress,
    sweeps: bool,
    coupled: bool,
    controllers: tuple[str, ...],
) -> dict[str, Any]:
    if not (isinstance(samples, int) and not isinstance(samples, bool) and samples >= 1):
        raise ValueError(f"samples={samples!r} is invalid: must be an integer >= 1")
    if sweeps and settings.stability_check and "pid" in controllers:
        _require_pid_bounds(config)  # before the work, not after it
    timings: dict[str, Any] = {}
    per_batch: dict[str, float] = {}
    start = time.perf_counter()
    # The Monte-Carlo draws and the sweep values of every controller go through one call, so
    # that each controller's runs share batches (PID and SMC side by side); the numbers are
    # those of separate batches (see simulate_jobs).
    draws, mc_jobs = monte_carlo_jobs(settings, samples, controllers)
    jobs = list(mc_jobs)
    if sweeps:
        jobs += sweep_jobs(settings, controllers=controllers)
    results = simulate_jobs(config, jobs, progress=progress, timings=per_batch)
    mc = monte_carlo_summary(draws, mc_jobs, results[: len(mc_jobs)], settings)
    if sweeps:
        table = sweep_tables(settings, jobs[len(mc_jobs) :], results[len(mc_jobs) :])
    timings["monte_carlo_and_sweeps"] = time.perf_counter() - start
    timings["batches"] = per_batch
    out: dict[str, Any] = {
        "samples": samples,
        "seed": settings.seed,
        "settings": settings.to_dict(),
        "summary": mc["summary"],
        "draws": mc["draws"],
    }
    if sweeps:
        if settings.stability_check and "pid" in controllers:
            start = time.perf_counter()
            if progress is not None:
                progress("campaign pid: stability-bound sweeps (mass, motor lag)")
            bounds = pid_stability_sweeps(config)
            table["mass"]["pid"]["stability"] = bounds["mass"]
            table["motor_lag"]["pid"]["stability"] = bounds["motor_lag"]
            timings["stability_bounds"] = time.perf_counter() - start
        out["sweeps"] = table
        out["theory"] = _theory(config)
    if coupled:
        start = time.perf_counter()
        out["coupled"] = coupled_study(config, settings, controllers=controllers,
                                       progress=progress)  # fmt: skip
        timings["coupled"] = time.perf_counter() - start
    out["verdict"] = robustness_verdict(out)
    out["timings"] = timings
    return _jsonable(out)


def _require_pid_bounds(runner: Runner) -> None:
    """The sweeps need a stable PID loop (the same line as the command line's check)."""
    from quadanalysis.settings import pid_bounds_problem

    problem = pid_bounds_problem(runner.settings)
    if problem is not None:
        raise ValueError(problem)


def _theory(runner: Runner) -> dict[str, Any]:
    """Closed-form limits to read the sweeps against (no saturation unless stated)."""
    vehicle = runner.settings.vehicle
    m, g = vehicle.m, vehicle.g
    smc = runner.controller("smc")
    pid = runner.controller("pid")
    return {
        "thrust_capacity_force": vehicle.U1_max - m * g,
        "thrust_capacity_mass_ratio": vehicle.U1_max / (m * g),
        "smc_disturbance_force": smc.Ka * m,
        "smc_mass_ratio": (smc.Ka + g) / g,
        # Ki = 0 (a PD law) has no mass bound; Kp = 0 no lag bound of this form
        "pid_mass_bound": pid.Kd * pid.Kp / pid.Ki if pid.Ki > 0 else math.inf,
        "pid_motor_lag_bound": (
            (pid.Kp * pid.Kd - pid.Ki * m) / pid.Kp**2 if pid.Kp > 0 else math.nan
        ),
        "notes": {
            "thrust_capacity_force": "N: largest constant force any controller can hold "
            "against with 0 <= U1 <= U1_max (U1_max - m g)",
            "thrust_capacity_mass_ratio": "m'/m above which hover needs more than U1_max",
            "smc_disturbance_force": "N: |F| < Ka m keeps the sliding mode (unsaturated)",
            "smc_mass_ratio": "m'/m < (Ka + g)/g keeps the sliding mode at rest (unsaturated)",
            "pid_mass_bound": "kg: m' < Kd Kp / Ki (Hurwitz)",
            "pid_motor_lag_bound": "s: tau < (Kp Kd - Ki m)/Kp^2 (Routh)",
        },
    }


def _reach(entry: dict[str, Any] | None) -> float:
    """Distance from nominal of a first failure (inf when none within the sweep)."""
    return math.inf if entry is None else abs(entry["value"])


def robustness_verdict(data: dict[str, Any]) -> dict[str, Any]:
    """The computed verdict on "SMC is the most robust" from a campaign's data.

    SMC counts as the most robust when no other of the paper's three controllers beats it on
    any measure (ties allowed) and it is strictly better on at least one: the claim compares the
    paper's controllers, so baselines beyond the paper (the LQR) are not in it. Measures: the
    Monte-Carlo success rate; each sweep's first-failure distance from nominal (both sides for
    the mass); the 6-DOF tilt-induced altitude loss of each case (loss minus the controller's
    level-hover loss).
    """
    summary = data["summary"]
    names = [n for n in PAPER_CONTROLLERS if n in summary]
    comparisons: dict[str, Any] = {}
    rates = {n: summary[n]["success_rate"] for n in names}
    comparisons["success_rate"] = {"values": rates, "higher_is_better": True}
    for sweep in data.get("sweeps", {}):
        table = data["sweeps"][sweep]
        keys = (
            ("first_failure_below", "first_failure_above")
            if sweep == "mass"
            else ("first_failure",)
        )
        for key in keys:
            label = f"sweep {sweep} {key.replace('first_failure', '').strip('_') or 'reach'}"
            values = {n: _reach(table[n][key]) for n in names if n in table}
            comparisons[label.strip()] = {"values": values, "higher_is_better": True}
    coupled = data.get("coupled", {})
    for case in coupled.get("cases", {}):
        if case == "level":
            continue
        values = {n: coupled[n][case]["tilt_induced_loss"] for n in names if n in coupled}
        comparisons[f"coupled {case} tilt-induced altitude loss"] = {
            "values": values,
            "higher_is_better": False,
        }

    smc_not_worse, smc_better = {}, {}
    for label, item in comparisons.items():
        values = item["values"]
        if "smc" not in values or len(values) < 2:
            continue
        sign = 1.0 if item["higher_is_better"] else -1.0
        others = [sign * v for n, v in values.items() if n != "smc"]
        mine = sign * values["smc"]
        item["smc_not_worse"] = bool(mine >= max(others))
        item["smc_strictly_best"] = bool(mine > max(others))
        best = max(values, key=lambda n: sign * values[n])
        item["best"] = best
        smc_not_worse[label] = item["smc_not_worse"]
        smc_better[label] = item["smc_strictly_best"]
    verdict = bool(smc_not_worse) and all(smc_not_worse.values()) and any(smc_better.values())
    beaten_on = [label for label, ok in smc_not_worse.items() if not ok]
    cost = {
        n: {
            "control_total_variation_median": summary[n]["control_total_variation"]["median"],
            "peak_thrust_median": summary[n]["peak_thrust"]["median"],
            "time_at_limit_median": summary[n]["time_at_limit"]["median"],
        }
        for n in CONTROLLER_NAMES
        if n in summary
    }
    return {
        "smc_most_robust": verdict,
        "smc_beaten_on": beaten_on,
        "comparisons": _jsonable(comparisons),
        "cost": cost,
        "rule": "SMC is the most robust when no controller beats it on any measure (ties "
        "allowed) and it is strictly best on at least one; measures: Monte-Carlo success "
        "rate, every sweep's first-failure distance from nominal, 6-DOF altitude loss",
    }


def format_campaign(campaign: dict[str, Any]) -> str:
    """A readable text table of a campaign (the CLI's default output).

    The table is written by the command line's formatting
    (:func:`quadanalysis.cli_format.format_campaign_table`); this name still works.
    """
    from quadanalysis.cli_format import format_campaign_table

    return format_campaign_table(campaign)
