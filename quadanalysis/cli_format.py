"""Text output of the command line: tables for a terminal, every value with its unit.

Numbers go through the package's one formatter (:mod:`quadanalysis.formatting`, ascii
style) and tables through :func:`quadanalysis.formatting.format_table`, whose columns line up
whatever the width of their cells. A dimensionless value carries the unit ``1``; a yes/no
answer carries none.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from quadanalysis.formatting import (
    format_complex_pairs,
    format_number,
    format_range,
    format_table,
    reason_key,
)

__all__ = [
    "METRIC_INFO",
    "OPEN_LOOP_METRIC_INFO",
    "format_campaign_table",
    "format_simulation",
    "format_stability_table",
    "format_controllers",
    "format_presets",
    "format_scenarios",
    "format_config_keys",
]

#: Metrics of a closed-loop run (:func:`quadanalysis.run_metrics.result_metrics`, on the
#: altitude h): key → (unit, meaning).
METRIC_INFO: dict[str, tuple[str, str]] = {
    "rise_time": ("s", "rise time, 10 % to 90 % of the step"),
    "settling_time": ("s", "settling time into the 2 % band (n/a: not settled)"),
    "overshoot_pct": ("%", "overshoot beyond the step's final value"),
    "steady_state_error": ("m", "altitude error at the end of the run"),
    "peak_time": ("s", "time of the peak"),
    "peak": ("m", "peak altitude"),
    "iae": ("m s", "integral of |error|"),
    "ise": ("m^2 s", "integral of error^2"),
    "itae": ("m s^2", "integral of t |error|"),
    "rmse": ("m", "root-mean-square tracking error"),
    "max_abs_error": ("m", "largest |error|"),
    "lag": ("s", "time shift that best aligns h with h_d (n/a for a step)"),
    "peak_thrust": ("N", "largest thrust U1"),
    "control_energy": ("N^2 s", "integral of (U1 - m g)^2"),
    "control_total_variation": ("N", "sum of |dU1| over the samples (chattering)"),
    "time_at_limit": ("s", "time spent at a thrust limit"),
    "final_error": ("m", "mean of h - h_d over the last 5 % of the run"),
    "final_error_window_start": ("s", "start of the final-error window"),
    "final_error_window_end": ("s", "end of the final-error window"),
    "final_error_drift": ("m", "change of h - h_d over the final-error window"),
    "rmse_after_lag": ("m", "RMS error once the reference is shifted by the lag"),
}

#: Metrics of an open-loop run (``simulate --controller open-loop``): key → (unit, meaning).
OPEN_LOOP_METRIC_INFO: dict[str, tuple[str, str]] = {
    "final_z": ("m", "final z (positive down)"),
    "final_z_dot": ("m/s", "final vertical speed (positive down)"),
    "peak_thrust": ("N", "largest thrust U1"),
}


def _num(value: Any, digits: int = 4) -> str:
    """A value for a terminal (the package's formatter, ascii style)."""
    return format_number(value, digits, style="ascii")


def _pair_text(pairs: list[list[float]] | None) -> str:
    """Poles, zeros or eigenvalues as ``[re, im]`` pairs (the package's formatter)."""
    return format_complex_pairs(pairs, style="ascii")


def _range_text(bounds: list | None) -> str:
    """(k_low, k_high) with None as an unbounded end; n/a when there is none."""
    if bounds is None:
        return _num(None)
    return format_range(bounds[0], bounds[1], style="ascii")


def _margin(section: Mapping[str, Any], key: str) -> str:
    """A margin for the table: "inf" only when its reason says infinite, else n/a."""
    value = section.get(key)
    if value is not None:
        return _num(value)
    infinite = str(section.get(reason_key(key), "")).startswith("infinite")
    return _num(math.inf if infinite else None)


def _missing(value: Any) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value))


# --------------------------------------------------------------------------------- simulate
def format_simulation(payload: Mapping[str, Any]) -> str:
    """The human output of ``quadanalysis simulate``: its state, then each metric with its
    value, unit and meaning.

    Parameters
    ----------
    payload : mapping
        What ``simulate --json`` prints: ``controller``, ``scenario``, ``diverged``,
        ``divergence_time`` (s), ``metrics``.

    Returns
    -------
    str

    Examples
    --------
    >>> print(format_simulation({"controller": "open-loop", "scenario": "open-loop",
    ...     "diverged": False, "divergence_time": None,
    ...     "metrics": {"final_z": 19.62, "final_z_dot": 19.62, "peak_thrust": 0.0}}))
    open-loop on open-loop: ok
    <BLANKLINE>
    metric       value  unit  meaning
    -----------  -----  ----  ------------------------------------
    final_z      19.62  m     final z (positive down)
    final_z_dot  19.62  m/s   final vertical speed (positive down)
    peak_thrust  0      N     largest thrust U1
    """
    if payload["diverged"]:
        state = f"DIVERGED at t = {_num(payload['divergence_time'])} s"
    else:
        state = "ok"
    info = OPEN_LOOP_METRIC_INFO if payload["controller"] == "open-loop" else METRIC_INFO
    rows = []
    for key, value in payload["metrics"].items():
        unit, meaning = info.get(key, ("", ""))
        rows.append((key, _num(value), "" if _missing(value) else unit, meaning))
    table = format_table(rows, header=("metric", "value", "unit", "meaning"))
    lines = [f"{payload['controller']} on {payload['scenario']}: {state}", "", table]
    failures = payload.get("solver_failures")
    if failures:
        lines.append(f"solver fallbacks: {_num(failures)} samples (closed-form move)")
    return "\n".join(lines)


# -------------------------------------------------------------------------------- stability
def _stability_rows(summary: Mapping[str, Any]) -> list[tuple[str, str, str, str]]:
    ol = summary["open_loop"]
    rows: list[tuple[str, str, str, str]] = [
        ("open loop", "hover poles", _pair_text(ol["poles"]), "1/s"),
        ("open loop", "asymptotically stable", _num(ol["asymptotically_stable"]), ""),
    ]
    pid = summary.get("pid")
    if pid is not None:
        rows += [
            ("PID", "closed-loop poles", _pair_text(pid["closed_loop_poles"]), "1/s"),
            ("PID", "closed-loop zeros", _pair_text(pid["closed_loop_zeros"]), "1/s"),
            ("PID", "stable", _num(pid["stable"]), ""),
            ("PID", "stable gain range k", _range_text(pid["stable_gain_range"]), "1"),
            ("PID", "gain margin upper", _margin(pid, "gain_margin_upper_db"), "dB"),
            ("PID", "gain margin lower", _margin(pid, "gain_margin_lower_db"), "dB"),
            ("PID", "phase crossover", _margin(pid, "phase_crossover_rad_s"), "rad/s"),
            ("PID", "phase margin", _margin(pid, "phase_margin_deg"), "deg"),
            ("PID", "gain crossover", _margin(pid, "gain_crossover_rad_s"), "rad/s"),
            ("PID", "disk margin alpha", _margin(pid, "disk_margin"), "1"),
            ("PID", "disk phase margin", _margin(pid, "disk_phase_margin_deg"), "deg"),
            ("PID", "sensitivity peak Ms", _margin(pid, "sensitivity_peak"), "1"),
            ("PID", "Nyquist encirclements", _num(pid["nyquist_encirclements"]), "1"),
        ]
    mpc = summary.get("mpc")
    if mpc is not None:
        rows += [
            ("MPC", "dt", _num(mpc["dt"]), "s"),
            ("MPC", "closed-loop eigenvalues (z)", _pair_text(mpc["closed_loop_eigenvalues"]), "1"),
            ("MPC", "spectral radius", _num(mpc["spectral_radius"]), "1"),
            ("MPC", "Lyapunov min eig(P)", _num(mpc["lyapunov_min_eigenvalue"]), "1"),
            ("MPC", "Hessian condition number", _num(mpc["hessian_condition_number"]), "1"),
            ("MPC", "paper condition number", _num(mpc["paper_condition_number"]), "1"),
            ("MPC", "dt giving the paper's number", _num(mpc["paper_dt"]), "s"),
        ]
        if "lyapunov_trajectory_monotone" in mpc:
            monotone = _num(mpc["lyapunov_trajectory_monotone"])
            rows.append(("MPC", "V(k) decreasing on step", monotone, ""))
        for entry in mpc["conditioning"]["over_dt"]:
            label = f"cond(H) at dt = {_num(entry['dt'])} s"
            rows.append(("MPC", label, _num(entry["condition_number"]), "1"))
        for entry in mpc["conditioning"]["over_alpha"]:
            label = f"cond(H) at alpha = {_num(entry['alpha'])}"
            value = f"{_num(entry['condition_number'])} (rho {_num(entry['spectral_radius'])})"
            rows.append(("MPC", label, value, "1"))
    smc = summary.get("smc")
    if smc is not None:
        margins = smc["boundary_layer_margins"]
        rows += [
            ("SMC", "sliding pole", _num(smc["sliding_pole"]), "1/s"),
            ("SMC", "exact nominal reaching time", _num(smc.get("reaching_time_exact")), "s"),
            (
                "SMC",
                "Lyapunov bound |s0|/Ka",
                _num(smc.get("reaching_time_lyapunov_bound")),
                "s",
            ),
            ("SMC", "reaching time measured", _num(smc["reaching_time_measured"]), "s"),
            ("SMC", "V' <= -Ka|s| until reaching", _num(smc["lyapunov_decrease_holds"]), ""),
            ("SMC", "boundary-layer poles", _pair_text(smc["boundary_layer_poles"]), "1/s"),
            ("SMC", "boundary-layer phase margin", _margin(margins, "phase_margin_deg"), "deg"),
            ("SMC", "boundary-layer disk margin", _margin(margins, "disk_margin"), "1"),
        ]
    lqr = summary.get("lqr")
    if lqr is not None:
        rows += [
            ("LQR", "dt", _num(lqr["dt"]), "s"),
            ("LQR", "closed-loop eigenvalues (z)", _pair_text(lqr["closed_loop_eigenvalues"]), "1"),
            ("LQR", "as continuous poles", _pair_text(lqr["closed_loop_poles_rad_s"]), "1/s"),
            ("LQR", "spectral radius", _num(lqr["spectral_radius"]), "1"),
            ("LQR", "stable gain range k", _range_text(lqr["stable_gain_range"]), "1"),
            ("LQR", "gain margin upper", _margin(lqr, "gain_margin_upper_db"), "dB"),
            ("LQR", "gain margin lower", _margin(lqr, "gain_margin_lower_db"), "dB"),
            ("LQR", "phase margin", _margin(lqr, "phase_margin_deg"), "deg"),
            ("LQR", "disk margin alpha", _margin(lqr, "disk_margin"), "1"),
        ]
    return rows


def format_stability_table(summary: Mapping[str, Any]) -> str:
    """A readable plain-text table of :func:`~quadanalysis.stability.stability_summary` (the
    same numbers, 4 significant digits, each with its unit), then each part's verdict.

    Parameters
    ----------
    summary : mapping
        :func:`~quadanalysis.stability.stability_summary` output.

    Returns
    -------
    str
    """
    from quadanalysis.controllers.registry import CONTROLLER_NAMES

    table = format_table(_stability_rows(summary), header=("part", "quantity", "value", "unit"))
    lines = [table, "(unit 1: dimensionless; (z): eigenvalues of the sampled loop)", ""]
    for part in ("open_loop", *CONTROLLER_NAMES):
        section = summary.get(part)
        if isinstance(section, Mapping) and section.get("verdict"):
            lines.append(section["verdict"])
    return "\n".join(lines)


# ------------------------------------------------------------------------------- robustness
_RATE_KEYS = ("success_rate", "diverged_rate", "within_overshoot_rate")
_DISTRIBUTION_KEYS = (
    "settling_time",
    "overshoot_pct",
    "rmse",
    "peak_thrust",
    "time_at_limit",
    "control_total_variation",
)


def _distribution(entry: Mapping[str, Any]) -> str:
    """``median [p5, p95]`` of one metric's distribution."""
    return f"{_num(entry['median'], 3)} [{_num(entry['p5'], 3)}, {_num(entry['p95'], 3)}]"


def _first_failure(entry: Mapping[str, Any] | None, sweep: str) -> str:
    if entry is None:
        return _num(None)
    keys = ("first_failure_below", "first_failure_above") if sweep == "mass" else ("first_failure",)
    parts = []
    for key in keys:
        failure = entry.get(key)
        parts.append(
            "none" if failure is None else f"{_num(failure['value'], 3)} ({failure['criterion']})"
        )
    return " / ".join(parts)


def format_campaign_table(campaign: Mapping[str, Any]) -> str:
    """The human output of ``quadanalysis robustness``: a robustness campaign as aligned text
    tables, every value with its unit.

    Parameters
    ----------
    campaign : mapping
        :func:`quadanalysis.robustness.run_campaign` output.

    Returns
    -------
    str
    """
    summary = campaign["summary"]
    from quadanalysis.controllers.registry import CONTROLLER_NAMES

    names = [n for n in CONTROLLER_NAMES if n in summary]
    lines = [
        f"Monte-Carlo robustness campaign: {campaign['samples']} draws per controller, "
        f"seed {campaign['seed']}",
        "",
    ]
    rows = []
    for key in _RATE_KEYS:
        rows.append([key, "1", *(_num(summary[n][key], 3) for n in names)])
    for key in _DISTRIBUTION_KEYS:
        unit = summary[names[0]][key]["unit"] or "1"
        rows.append([key, unit, *(_distribution(summary[n][key]) for n in names)])
    lines.append(format_table(rows, header=("metric", "unit", *names)))
    lines.append("(rates: fraction of the draws; distributions: median [p5, p95])")
    if "sweeps" in campaign:
        lines += ["", "Sweeps: first failure nearest to nominal, value (criterion)"]
        rows = []
        for sweep, table in campaign["sweeps"].items():
            unit = table.get("unit") or "1"
            label = sweep + (" (below / above)" if sweep == "mass" else "")
            rows.append([label, unit, *(_first_failure(table.get(n), sweep) for n in names)])
        lines.append(format_table(rows, header=("sweep", "unit", *names)))
        for sweep in ("mass", "motor_lag"):
            stab = campaign["sweeps"].get(sweep, {}).get("pid", {}).get("stability")
            if stab:
                unit = stab["unit"]
                first = stab["first_unstable"]
                first_text = "none in the sweep" if _missing(first) else f"{_num(first)} {unit}"
                lines.append(
                    f"PID {sweep} stability bound: analytic {_num(stab['analytic'])} {unit}, "
                    f"sampled loop {_num(stab['discrete'])} {unit}, first unstable simulated "
                    f"{first_text} (grid step {_num(stab['grid_spacing'], 3)} {unit})"
                )
    if "coupled" in campaign:
        coupled = campaign["coupled"]
        lines += ["", "Coupled 6-DOF: altitude loss max(z - z_d), and minus the level run's"]
        rows = []
        for case in coupled["cases"]:
            cells = [
                f"{_num(1e3 * coupled[n][case]['altitude_loss'], 3)} "
                f"({_num(1e3 * coupled[n][case]['tilt_induced_loss'], 3)})"
                for n in names
            ]
            rows.append([case, "mm", *cells])
        lines.append(format_table(rows, header=("case", "unit", *names)))
    verdict = campaign["verdict"]
    lines += ["", f"Verdict: SMC is the most robust: {_num(verdict['smc_most_robust'])}"]
    if verdict["smc_beaten_on"]:
        lines.append("  SMC beaten on: " + "; ".join(verdict["smc_beaten_on"]))
    cost = verdict["cost"]
    cost_names = [n for n in names if n in cost]
    lines.append(
        "  cost (median): chattering sum|dU1| "
        + ", ".join(
            f"{n} {_num(cost[n]['control_total_variation_median'], 3)} N" for n in cost_names
        )
    )
    lines.append(
        "  time at a thrust limit "
        + ", ".join(f"{n} {_num(cost[n]['time_at_limit_median'], 3)} s" for n in cost_names)
    )
    timings = campaign.get("timings", {})
    parts = [f"{k} {_num(v, 3)} s" for k, v in timings.items() if isinstance(v, float)]
    if parts:
        lines += ["", "Timings: " + ", ".join(parts)]
    return "\n".join(lines)


# ---------------------------------------------------------------------------------- listings
def format_controllers() -> str:
    """``quadanalysis list controllers``: every registered controller, one line each.

    Examples
    --------
    >>> print(format_controllers().splitlines()[0])
    name       label  config section  source           description
    """
    from quadanalysis.controllers.registry import REGISTRY

    rows = [
        (
            name,
            spec.label,
            f"[{name}]",
            "the paper" if spec.in_paper else "beyond the paper",
            spec.description,
        )
        for name, spec in REGISTRY.items()
    ]
    rows.append(
        ("open-loop", "-", "-", "the paper (Fig 3)", "no controller: constant thrust --thrust")
    )
    return format_table(rows, header=("name", "label", "config section", "source", "description"))


def format_presets() -> str:
    """``quadanalysis list presets``: every vehicle preset with what it changes and the source
    of its values."""
    from quadanalysis.params import PRESET_SOURCES, PRESETS, QuadParams

    rows = []
    for name in PRESETS:
        params = QuadParams.preset(name)
        summary = f"m {_num(params.m)} kg, l {_num(params.l)} m, Ixx {_num(params.Ixx)} kg m^2"
        rows.append((name + (" (default)" if name == "os4" else ""), summary, PRESET_SOURCES[name]))
    return format_table(rows, header=("preset", "values", "source"))


def format_scenarios() -> str:
    """``quadanalysis list scenarios``: every scenario with its duration and description."""
    from quadanalysis.scenarios import SCENARIOS

    rows = [
        (name, f"{_num(spec.duration)} s", spec.kind, spec.description)
        for name, spec in SCENARIOS.items()
    ]
    return format_table(rows, header=("name", "duration", "kind", "description"))


def format_config_keys() -> str:
    """``quadanalysis list config``: every config key the loader accepts, with its default,
    unit and allowed values (the config reference as text)."""
    from quadanalysis.settings.reference import config_keys

    rows = [
        (f"[{k.section}] {k.key}", k.default_text, k.unit or "", k.allowed, k.help)
        for k in config_keys()
    ]
    return format_table(rows, header=("key", "default", "unit", "allowed", "meaning"))
