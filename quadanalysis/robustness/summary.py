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

import numpy as np

from quadanalysis.controllers.registry import CONTROLLER_NAMES, PAPER_CONTROLLERS
from quadanalysis.robustness.campaign import monte_carlo_jobs, monte_carlo_summary, simulate_jobs
from quadanalysis.robustness.coupled import coupled_study
from quadanalysis.robustness.settings import RobustnessSettings, robustness_settings
from quadanalysis.robustness.sweeps import pid_stability_sweeps, sweep_jobs, sweep_tables
from quadanalysis.runs import Runner, as_runner
from quadanalysis.settings import Settings
from quadanalysis.simulate import _jsonable

__all__ = [
    "ALTITUDE_TOLERANCE",
    "CAMPAIGN_PARTS",
    "TOLERANCE_RULES",
    "coupled_offsets",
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
        "pid_mass_bound": pid.Kd * pid.Kp / pid.Ki,
        "pid_motor_lag_bound": (pid.Kp * pid.Kd - pid.Ki * m) / pid.Kp**2,
        "notes": {
            "thrust_capacity_force": "N: the largest constant force any controller can hold "
            "against with 0 ≤ U1 ≤ U1_max (U1_max − m g)",
            "thrust_capacity_mass_ratio": "m′/m above which hover needs more than U1_max",
            "smc_disturbance_force": "N: |F| < Ka m keeps the sliding mode (unsaturated)",
            "smc_mass_ratio": "m′/m < (Ka + g)/g keeps the sliding mode at rest (unsaturated)",
            "pid_mass_bound": "kg: m′ < Kd Kp/Ki (Hurwitz)",
            "pid_motor_lag_bound": "s: τ < (Kp Kd − Ki m)/Kp² (Routh)",
        },
    }


#: Differences of altitude (tilt-induced loss, offset after recovery) up to this are ties, m.
ALTITUDE_TOLERANCE = 1e-3
#: Why: the rule as the report prints it, per kind of measure.
TOLERANCE_RULES: dict[str, str] = {
    "success_rate": (
        "rates differing by less than the 95 % sampling uncertainty of a difference of two "
        "proportions, 1.96·√(2 p̄(1 − p̄)/n) over the n draws, are ties: the draws cannot tell "
        "them apart"
    ),
    "sweep": (
        "first failures less than one grid step of the sweep apart are ties: the sweep cannot "
        "resolve a smaller difference"
    ),
    "altitude": (
        "altitude differences up to 1 mm are ties: 0.1 % of the 1 m step, the deadband of the "
        "oscillation counts, and the size of the SMC's own chattering floor"
    ),
}
#: The last fraction of a coupled run over which the offset after recovery is averaged.
OFFSET_WINDOW = 0.2


def _reach(entry: dict[str, Any] | None) -> float:
    """Distance from nominal of a first failure (inf when none within the sweep)."""
    return math.inf if entry is None else abs(entry["value"])


def coupled_offsets(coupled: dict[str, Any]) -> dict[str, Any]:
    """Add the offset left after recovery to every case of a coupled study (in place).

    The peak loss says how far the vehicle sinks; the offset says where it ends up. Each case
    entry gains ``offset_after_recovery`` (m, the mean of h − h_d over the last
    :data:`OFFSET_WINDOW` of the run: negative below the set-point) and ``offset_drift`` (m,
    how much the least-squares line through h − h_d changes over that window: a growing
    offset is not a recovery). From the decimated series when kept, else from the final
    error alone (drift then None).
    """
    for name, cases in coupled.items():
        if name in ("cases", "attitude", "recovery_band", "duration") or not isinstance(
                cases, dict):  # fmt: skip
            continue
        for entry in cases.values():
            if not isinstance(entry, dict):
                continue
            t = entry.get("t")
            error = entry.get("altitude_error")
            if t and error and len(t) >= 3:
                tt = np.asarray(t, dtype=float)
                ee = np.asarray(error, dtype=float)
                keep = tt >= tt[-1] - OFFSET_WINDOW * (tt[-1] - tt[0])
                if np.count_nonzero(keep) >= 2 and np.all(np.isfinite(ee[keep])):
                    slope = np.polyfit(tt[keep] - tt[keep][0], ee[keep], 1)[0]
                    entry["offset_after_recovery"] = float(np.mean(ee[keep])) + 0.0
                    entry["offset_drift"] = float(slope * (tt[keep][-1] - tt[keep][0])) + 0.0
                    continue
            final = entry.get("final_error")
            entry["offset_after_recovery"] = None if final is None else -float(final) + 0.0
            entry["offset_drift"] = None
    return coupled


def _grid_step(values: Any) -> float:
    grid = np.unique(np.abs(np.asarray(values or [], dtype=float)))
    steps = np.diff(grid)
    steps = steps[steps > 0.0]
    return float(np.min(steps)) if steps.size else 0.0


def _outcome(mine: float, other: float, tolerance: float, higher_is_better: bool) -> str:
    """SMC against one other controller on one measure: "better", "tie" or "worse". A
    measure that could not be computed (NaN) loses to one that could."""
    if math.isnan(mine) or math.isnan(other):
        return "tie" if math.isnan(mine) and math.isnan(other) else (
            "worse" if math.isnan(mine) else "better")  # fmt: skip
    if mine == other or (math.isfinite(mine - other) and abs(mine - other) <= tolerance):
        return "tie"
    better = mine > other if higher_is_better else mine < other
    return "better" if better else "worse"


def _comparison_label(key: str) -> str:
    """A measure of the verdict as the report names it ("sweep motor_lag reach" → "the first
    failure along the motor-lag sweep")."""
    if key == "success_rate":
        return "the Monte-Carlo success rate"
    words = key.split(" ")
    if words[0] == "sweep":
        side = {"below": " (below nominal)", "above": " (above nominal)"}.get(words[-1], "")
        return f"the first failure along the {words[1].replace('_', '-')} sweep{side}"
    if words[0] == "coupled":
        rest = " ".join(words[1:]).replace(" deg", "°")
        for measure in ("tilt-induced altitude loss", "offset after recovery"):
            if rest.endswith(measure):
                case = rest[: -len(measure)].strip()
                return f"the {measure} in the 6-DOF case {case}"
    return key.replace("_", " ")


def robustness_verdict(data: dict[str, Any]) -> dict[str, Any]:
    """The computed verdict on "SMC is the most robust" from a campaign's data.

    SMC counts as the most robust when no other of the paper's three controllers beats it on
    any measure by more than that measure's tolerance (:data:`TOLERANCE_RULES`: differences
    within it are ties, not wins) and it is strictly better than both on at least one: the
    claim compares the paper's controllers, so baselines beyond the paper (the LQR) are not in
    it. Measures: the Monte-Carlo success rate; each sweep's first-failure distance from
    nominal (both sides for the mass); for each 6-DOF case the tilt-induced altitude loss
    (loss minus the controller's level-hover loss) and the size of the offset left after
    recovery (:func:`coupled_offsets`).
    """
    summary = data["summary"]
    names = [n for n in PAPER_CONTROLLERS if n in summary]
    comparisons: dict[str, Any] = {}
    rates = {n: summary[n]["success_rate"] for n in names}
    samples = int(data.get("samples") or 0)
    comparisons["success_rate"] = {"values": rates, "higher_is_better": True,
                                   "unit": "fraction of draws", "kind": "success_rate",
                                   "samples": samples}  # fmt: skip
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
            comparisons[label.strip()] = {
                "values": values, "higher_is_better": True, "kind": "sweep",
                "unit": table.get("unit") or "relative", "tolerance": _grid_step(
                    table.get("values")),
            }  # fmt: skip
    coupled = data.get("coupled", {})
    if coupled:
        coupled_offsets(coupled)
    for case in coupled.get("cases", {}):
        if case == "level":
            continue
        values = {n: coupled[n][case]["tilt_induced_loss"] for n in names if n in coupled}
        comparisons[f"coupled {case} tilt-induced altitude loss"] = {
            "values": values, "higher_is_better": False, "kind": "altitude", "unit": "m",
            "tolerance": ALTITUDE_TOLERANCE,
        }  # fmt: skip
        offsets = {n: coupled[n][case].get("offset_after_recovery") for n in names
                   if n in coupled}  # fmt: skip
        if all(v is not None for v in offsets.values()):
            comparisons[f"coupled {case} offset after recovery"] = {
                "values": {n: abs(v) for n, v in offsets.items()}, "higher_is_better": False,
                "kind": "altitude", "unit": "m", "tolerance": ALTITUDE_TOLERANCE,
            }  # fmt: skip

    smc_not_worse, smc_better, smc_ties = {}, {}, {}
    for label, item in comparisons.items():
        values = item["values"]
        if "smc" not in values or len(values) < 2:
            continue
        sign = 1.0 if item["higher_is_better"] else -1.0
        outcomes = {}
        for other, value in values.items():
            if other == "smc":
                continue
            tolerance = item.get("tolerance", 0.0)
            if item["kind"] == "success_rate":
                mean = 0.5 * (values["smc"] + value)
                tolerance = (1.96 * math.sqrt(2.0 * mean * (1.0 - mean) / samples)
                             if samples else 0.0)  # fmt: skip
            outcomes[other] = _outcome(values["smc"], value, tolerance, item["higher_is_better"])
            item.setdefault("tolerances", {})[other] = tolerance
        item["outcome"] = outcomes
        item["smc_not_worse"] = all(o != "worse" for o in outcomes.values())
        item["smc_strictly_best"] = all(o == "better" for o in outcomes.values())
        item["best"] = max(values, key=lambda n: sign * values[n])
        smc_not_worse[label] = item["smc_not_worse"]
        smc_better[label] = item["smc_strictly_best"]
        smc_ties[label] = item["smc_not_worse"] and not item["smc_strictly_best"]
    for label, item in comparisons.items():
        item["label"] = _comparison_label(label)
    verdict = bool(smc_not_worse) and all(smc_not_worse.values()) and any(smc_better.values())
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
        "smc_beaten_on": [label for label, ok in smc_not_worse.items() if not ok],
        "smc_ties_on": [label for label, tie in smc_ties.items() if tie],
        "smc_strictly_best_on": [label for label, best in smc_better.items() if best],
        "comparisons": _jsonable(comparisons),
        "cost": cost,
        "tolerance_rules": dict(TOLERANCE_RULES),
        "offset_window": OFFSET_WINDOW,
        "labels": {key: item["label"] for key, item in comparisons.items()},
        "rule": "SMC is the most robust when neither other controller of the paper beats it on "
        "any measure by more than the measure's tolerance (differences within it are ties) "
        "and it is better than both on at least one; measures: Monte-Carlo success rate, "
        "every sweep's first-failure distance from nominal, and for each 6-DOF case the "
        "tilt-induced altitude loss and the offset left after recovery",
    }


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            return "beyond"
        return f"{value:.{digits}g}"
    return str(value)


def format_campaign(campaign: dict[str, Any]) -> str:
    """A readable text table of a campaign (the CLI's default output)."""
    lines: list[str] = []
    summary = campaign["summary"]
    names = [n for n in CONTROLLER_NAMES if n in summary]
    lines.append(
        f"Monte-Carlo robustness campaign: {campaign['samples']} draws per controller, "
        f"seed {campaign['seed']}"
    )
    lines.append("")
    header = f"{'metric':<32}" + "".join(f"{n:>24}" for n in names)
    lines.append(header)
    lines.append("-" * len(header))
    for key in ("success_rate", "diverged_rate", "within_overshoot_rate"):
        lines.append(f"{key:<32}" + "".join(f"{_fmt(summary[n][key]):>24}" for n in names))
    for key in (
        "settling_time",
        "overshoot_pct",
        "rmse",
        "peak_thrust",
        "time_at_limit",
        "control_total_variation",
    ):
        unit = summary[names[0]][key]["unit"]
        label = f"{key} [{unit}] p50 (p5-p95)"
        cells = []
        for n in names:
            d = summary[n][key]
            cells.append(f"{_fmt(d['median'])} ({_fmt(d['p5'])}-{_fmt(d['p95'])})")
        lines.append(f"{label:<32}" + "".join(f"{c:>24}" for c in cells))
    if "sweeps" in campaign:
        lines.append("")
        lines.append("Sweeps: first failure (value: criterion), nearest to nominal")
        for sweep, table in campaign["sweeps"].items():
            unit = f" [{table['unit']}]" if table["unit"] else ""
            cells = []
            for n in names:
                entry = table.get(n)
                if entry is None:
                    cells.append("-")
                    continue
                keys = (
                    ("first_failure_below", "first_failure_above")
                    if sweep == "mass"
                    else ("first_failure",)
                )
                parts = []
                for key in keys:
                    ff = entry[key]
                    parts.append("none" if ff is None else f"{ff['value']:.3g}: {ff['criterion']}")
                cells.append(" / ".join(parts))
            lines.append(f"  {sweep + unit}")
            for n, cell in zip(names, cells, strict=True):
                lines.append(f"    {n:<5} {cell}")
        for sweep in ("mass", "motor_lag"):
            stab = campaign["sweeps"].get(sweep, {}).get("pid", {}).get("stability")
            if stab:
                lines.append(
                    f"  PID {sweep} stability: analytic {_fmt(stab['analytic'], 4)} "
                    f"{stab['unit']}, sampled-loop {_fmt(stab['discrete'], 4)}, simulated first "
                    f"unstable {_fmt(stab['first_unstable'], 4)} "
                    f"(grid step {_fmt(stab['grid_spacing'], 3)})"
                )
    if "coupled" in campaign:
        coupled = campaign["coupled"]
        lines.append("")
        lines.append("Coupled 6-DOF: altitude loss max(z - z_d) [mm] (minus the level run's)")
        lines.append(f"{'case':<32}" + "".join(f"{n:>24}" for n in names))
        for case in coupled["cases"]:
            cells = [
                f"{_fmt(1e3 * coupled[n][case]['altitude_loss'])} "
                f"({_fmt(1e3 * coupled[n][case]['tilt_induced_loss'])})"
                for n in names
            ]
            lines.append(f"{case:<32}" + "".join(f"{c:>24}" for c in cells))
    verdict = campaign["verdict"]
    lines.append("")
    lines.append(f"Verdict: SMC is the most robust: {_fmt(verdict['smc_most_robust'])}")
    if verdict["smc_beaten_on"]:
        lines.append("  SMC beaten on: " + "; ".join(verdict["smc_beaten_on"]))
    cost = verdict["cost"]
    lines.append(
        "  cost (median): chattering Sum|dU1| "
        + ", ".join(f"{n} {_fmt(cost[n]['control_total_variation_median'])} N" for n in names)
    )
    lines.append(
        "  time at a thrust limit "
        + ", ".join(f"{n} {_fmt(cost[n]['time_at_limit_median'])} s" for n in names)
    )
    timings = campaign.get("timings", {})
    if timings:
        lines.append("")
        lines.append(
            "Timings [s]: "
            + ", ".join(f"{k} {_fmt(v)}" for k, v in timings.items() if isinstance(v, float))
        )
    return "\n".join(lines)
