"""Text output of the command line: tables and numbers for a terminal."""

from __future__ import annotations

from typing import Any

from quadanalysis.stability.loops import reason_key

__all__ = ["format_stability_table"]


def _num(value: Any, fmt: str = ".4g") -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float | int):
        return format(value, fmt)
    return str(value)


def _pair_text(pairs: list[list[float]] | None) -> str:
    if not pairs:
        return "-"
    return ", ".join(f"{re:.4g}" if abs(im) < 1e-12 else f"{re:.4g}{im:+.4g}j" for re, im in pairs)


def _range_text(bounds: list | None) -> str:
    """(k_low, k_high) with None as the upper end printed "inf"; "-" when there is none."""
    if bounds is None:
        return "-"
    return f"({_num(bounds[0])}, {'inf' if bounds[1] is None else _num(bounds[1])})"


def _margin(section: dict, key: str) -> str:
    """A margin for the table: "inf" only when its reason says infinite, else "-"."""
    value = section.get(key)
    if value is not None:
        return _num(value)
    return "inf" if str(section.get(reason_key(key), "")).startswith("infinite") else "-"


def format_stability_table(summary: dict) -> str:
    """A readable plain-text table of :func:`stability_summary` (the same numbers, 4 digits).

    Parameters
    ----------
    summary : dict

    Returns
    -------
    str
    """
    ol, pid, mpc, smc = summary["open_loop"], summary["pid"], summary["mpc"], summary["smc"]
    rows: list[tuple[str, str, str]] = [
        ("open loop", "hover poles", _pair_text(ol["poles"])),
        ("open loop", "asymptotically stable", _num(ol["asymptotically_stable"])),
        ("PID", "closed-loop poles", _pair_text(pid["closed_loop_poles"])),
        ("PID", "closed-loop zeros", _pair_text(pid["closed_loop_zeros"])),
        ("PID", "stable", _num(pid["stable"])),
        (
            "PID",
            "stable gain range k",
            _range_text(pid["stable_gain_range"]),
        ),
        ("PID", "gain margin upper [dB]", _margin(pid, "gain_margin_upper_db")),
        ("PID", "gain margin lower [dB]", _margin(pid, "gain_margin_lower_db")),
        ("PID", "phase crossover [rad/s]", _margin(pid, "phase_crossover_rad_s")),
        ("PID", "phase margin [deg]", _margin(pid, "phase_margin_deg")),
        ("PID", "gain crossover [rad/s]", _margin(pid, "gain_crossover_rad_s")),
        ("PID", "disk margin alpha", _margin(pid, "disk_margin")),
        ("PID", "disk phase margin [deg]", _margin(pid, "disk_phase_margin_deg")),
        ("PID", "sensitivity peak Ms", _margin(pid, "sensitivity_peak")),
        ("PID", "Nyquist encirclements", _num(pid["nyquist_encirclements"])),
        ("MPC", "dt [s]", _num(mpc["dt"])),
        ("MPC", "closed-loop eigenvalues", _pair_text(mpc["closed_loop_eigenvalues"])),
        ("MPC", "spectral radius", _num(mpc["spectral_radius"])),
        ("MPC", "Lyapunov min eig(P)", _num(mpc["lyapunov_min_eigenvalue"])),
        ("MPC", "Hessian condition number", _num(mpc["hessian_condition_number"])),
        ("MPC", "paper condition number", _num(mpc["paper_condition_number"])),
        ("MPC", "dt giving the paper's number [s]", _num(mpc["paper_dt"])),
    ]
    if "lyapunov_trajectory_monotone" in mpc:
        rows.append(("MPC", "V(k) decreasing on step", _num(mpc["lyapunov_trajectory_monotone"])))
    for entry in mpc["conditioning"]["over_dt"]:
        rows.append(
            ("MPC", f"cond(H) at dt = {entry['dt']:.4g} s", _num(entry["condition_number"]))
        )
    for entry in mpc["conditioning"]["over_alpha"]:
        rows.append(
            (
                "MPC",
                f"cond(H) at alpha = {entry['alpha']:.4g}",
                f"{_num(entry['condition_number'])} (rho {_num(entry['spectral_radius'])})",
            )
        )
    rows += [
        ("SMC", "sliding pole [1/s]", _num(smc["sliding_pole"])),
        ("SMC", "exact nominal reaching time [s]", _num(smc["reaching_time_exact"])),
        ("SMC", "Lyapunov bound |s0|/Ka [s]", _num(smc["reaching_time_lyapunov_bound"])),
        ("SMC", "reaching time measured [s]", _num(smc["reaching_time_measured"])),
        ("SMC", "V' <= -Ka|s| until reaching", _num(smc["lyapunov_decrease_holds"])),
        ("SMC", "boundary-layer poles", _pair_text(smc["boundary_layer_poles"])),
        (
            "SMC",
            "boundary-layer phase margin [deg]",
            _margin(smc["boundary_layer_margins"], "phase_margin_deg"),
        ),
        (
            "SMC",
            "boundary-layer disk margin",
            _margin(smc["boundary_layer_margins"], "disk_margin"),
        ),
    ]
    width = [max(len(r[i]) for r in rows) for i in range(2)]
    lines = [f"{'part':<{width[0]}}  {'quantity':<{width[1]}}  value"]
    lines.append("-" * (width[0] + width[1] + 10))
    lines += [f"{a:<{width[0]}}  {b:<{width[1]}}  {c}" for a, b, c in rows]
    lines.append("")
    lines += [summary[part]["verdict"] for part in ("open_loop", "pid", "mpc", "smc")]
    return "\n".join(lines)
