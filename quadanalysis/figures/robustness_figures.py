"""Robustness figures, drawn from the data of :func:`quadanalysis.robustness.run_campaign`.

Every function takes that JSON-ready dict (or the part named) and returns a
:class:`matplotlib.figure.Figure`; nothing is computed here beyond what is plotted.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from quadanalysis.controllers.registry import CONTROLLER_NAMES, REGISTRY
from quadanalysis.figures.style import (
    FIGURE_WIDTH,
    FigureRecipe,
    figure_legend,
    new_figure,
    sized,
    style_context,
)

__all__ = [
    "monte_carlo_figure",
    "sweep_figure",
    "stability_bound_figure",
    "coupled_figure",
    "robustness_figure_recipes",
    "robustness_figures",
]

_ORDER = CONTROLLER_NAMES
#: One colour per controller in every figure, from the registry.
_COLORS = {name: spec.colour for name, spec in REGISTRY.items()}
_NAMES = {name: spec.label for name, spec in REGISTRY.items()}
_LABELS = {
    "settling_time": "settling time (s)",
    "overshoot_pct": "overshoot (%)",
    "rmse": "RMS error (m)",
    "peak_thrust": "peak thrust (N)",
    "time_at_limit": "time at a limit (s)",
    "control_total_variation": "Σ|ΔU1| (N)",
}


def _names(data: dict[str, Any]) -> list[str]:
    return [n for n in _ORDER if n in data]


def _num(value: Any) -> float:
    return math.nan if value is None else float(value)


@sized(FIGURE_WIDTH, 6.0)
def monte_carlo_figure(campaign: dict[str, Any]) -> Figure:
    """Success rates and the 5-50-95 % distribution of each metric, per controller.

    Parameters
    ----------
    campaign : dict
        Output of ``run_campaign`` (uses ``summary`` and ``samples``).
    """
    summary = campaign["summary"]
    names = _names(summary)
    with style_context():
        fig = new_figure(*monte_carlo_figure.figure_size)
        axes = fig.subplots(2, 4).ravel()
        labels = [_NAMES[n] for n in names]
        ax = axes[0]
        rates = [summary[n]["success_rate"] for n in names]
        ax.bar(labels, rates, color=[_COLORS[n] for n in names])
        ax.set_ylim(0, 1.15)
        ax.set_title("success rate")
        for i, rate in enumerate(rates):
            ax.text(i, rate + 0.01, f"{rate:.2f}", ha="center", va="bottom", fontsize=8,
                    rotation=90)  # fmt: skip
        ax = axes[1]
        rates = [summary[n]["within_overshoot_rate"] for n in names]
        ax.bar(labels, rates, color=[_COLORS[n] for n in names])
        ax.set_ylim(0, 1.15)
        ax.set_title("within overshoot limit")
        for ax, key in zip(axes[2:], _LABELS, strict=True):
            for i, n in enumerate(names):
                d = summary[n][key]
                median, low, high = _num(d["median"]), _num(d["p5"]), _num(d["p95"])
                ax.errorbar(
                    [i], [median], yerr=[[median - low], [high - median]], fmt="o",
                    color=_COLORS[n], capsize=4,
                )  # fmt: skip
            ax.set_xticks(range(len(names)), labels)
            ax.set_xlim(-0.6, len(names) - 0.4)
            ax.set_title(_LABELS[key])
            if key == "control_total_variation":
                ax.set_yscale("log")
        for ax in axes:
            ax.tick_params(axis="x", labelrotation=90)
        fig.suptitle(
            f"Monte-Carlo campaign: {campaign['samples']} draws per controller "
            "(median, 5th–95th percentile)",
            fontsize=10,
        )
    return fig


@sized(FIGURE_WIDTH, 6.2)
def sweep_figure(sweeps: dict[str, Any]) -> Figure:
    """Settling time along each one-parameter sweep; failures marked, first failure dashed.

    Parameters
    ----------
    sweeps : dict
        ``campaign["sweeps"]``.
    """
    names_sweeps = list(sweeps)
    with style_context():
        fig = new_figure(*sweep_figure.figure_size)
        axes = np.atleast_1d(fig.subplots(2, 2)).ravel()
        for ax, sweep in zip(axes, names_sweeps, strict=False):
            table = sweeps[sweep]
            values = np.asarray(table["values"], dtype=float)
            for n in _names(table):
                entry = table[n]
                settle = np.array([_num(v) for v in entry["settling_time"]])
                failed = np.array([c is not None for c in entry["criterion"]])
                ax.plot(values, settle, "-o", ms=3, color=_COLORS[n], label=_NAMES[n])
                if failed.any():
                    y = np.where(np.isfinite(settle), settle, np.nanmax(settle[np.isfinite(settle)],
                                                                        initial=1.0))  # fmt: skip
                    ax.plot(values[failed], y[failed], "x", ms=7, color=_COLORS[n])
                for key in ("first_failure", "first_failure_below", "first_failure_above"):
                    ff = entry.get(key)
                    if (
                        ff is not None
                        and key != "first_failure"
                        or (key == "first_failure" and sweep != "mass" and ff is not None)
                    ):
                        ax.axvline(ff["value"], color=_COLORS[n], ls="--", lw=0.9)
            unit = f" ({table['unit']})" if table["unit"] else ""
            ax.set_xlabel(table["label"] + unit)
            ax.set_ylabel("settling time (s)")
            ax.set_title(f"sweep: {sweep.replace('_', ' ')}")
        figure_legend(fig, ncols=4)
        fig.suptitle("One-parameter sweeps (×: the run fails, dashed: first failure)",
                     fontsize=10)  # fmt: skip
    return fig


@sized(FIGURE_WIDTH, 3.6)
def stability_bound_figure(sweeps: dict[str, Any]) -> Figure:
    """PID: simulated instability onset against the analytic and sampled-loop bounds.

    Parameters
    ----------
    sweeps : dict
        ``campaign["sweeps"]`` with ``mass.pid.stability`` and ``motor_lag.pid.stability``.
    """
    with style_context():
        fig = new_figure(*stability_bound_figure.figure_size)
        axes = fig.subplots(1, 2)
        for ax, sweep, label in zip(
            axes, ("mass", "motor_lag"), ("actual mass m' (kg)", "motor time constant τ (s)"),
            strict=True,
        ):  # fmt: skip
            stab = sweeps.get(sweep, {}).get("pid", {}).get("stability")
            if not stab:
                ax.set_visible(False)
                continue
            grid = np.asarray(stab["grid"])
            unstable = np.asarray(stab["unstable"], dtype=float)
            ax.step(grid, unstable, where="mid", color=_COLORS["pid"],
                    label="PID simulated: unstable")  # fmt: skip
            ax.axvline(stab["analytic"], color="k", ls="--", label="analytic bound")
            ax.axvline(stab["discrete"], color="0.5", ls=":", label="sampled-loop bound")
            ax.set_yticks([0, 1], ["stable", "unstable"])
            ax.set_xlabel(label)
            ax.set_title(f"PID stability vs {sweep.replace('_', ' ')} (Δt {stab['dt']:g} s)")
        figure_legend(fig, ncols=3)
    return fig


@sized(FIGURE_WIDTH, 3.8)
def coupled_figure(coupled: dict[str, Any], case: str | None = None) -> Figure:
    """6-DOF: altitude error during a tilt transient, and the tilt-induced loss per case.

    Parameters
    ----------
    coupled : dict
        ``campaign["coupled"]`` (with the series kept).
    case : str, optional
        The case plotted over time (default the largest initial tilt).
    """
    cases = [c for c in coupled["cases"] if c != "level"]
    if case is None:
        tilts = [c for c in cases if c.startswith("tilt")]
        case = tilts[-1] if tilts else cases[0]
    names = _names(coupled)
    with style_context():
        fig = new_figure(*coupled_figure.figure_size)
        left, right = fig.subplots(1, 2)
        for n in names:
            entry = coupled[n][case]
            if "t" in entry:
                left.plot(entry["t"], 1e3 * np.asarray(entry["altitude_error"]), color=_COLORS[n],
                          label=_NAMES[n])  # fmt: skip
        left.set_xlabel("time t (s)")
        left.set_ylabel("tracking error h − h_d (mm)")
        left.set_title(f"6-DOF, {case.replace(' deg', '°')}")
        width = 0.8 / max(1, len(names))
        x = np.arange(len(cases))
        for i, n in enumerate(names):
            losses = [1e3 * coupled[n][c]["tilt_induced_loss"] for c in cases]
            right.bar(x + (i - (len(names) - 1) / 2) * width, losses, width, color=_COLORS[n])
        right.set_xticks(x, [c.replace(" deg", "°") for c in cases], rotation=15)
        right.set_ylabel("tilt-induced altitude loss (mm)")
        right.set_title("loss minus the level-hover run's")
        figure_legend(fig, ncols=4)
    return fig


def robustness_figure_recipes(campaign: dict[str, Any]) -> dict[str, FigureRecipe]:
    """How to draw every robustness figure available from ``campaign``, keyed by a short
    name; nothing is drawn (each recipe builds its figure when called).

    Parameters
    ----------
    campaign : dict
        Output of ``run_campaign``.

    Returns
    -------
    dict of str to FigureRecipe
        ``monte_carlo``, then ``sweeps`` and ``stability_bounds`` (with sweeps, the latter
        with the PID's stability bounds), ``coupled`` (with the 6-DOF study).
    """
    recipes = {"monte_carlo": FigureRecipe(monte_carlo_figure, (campaign,))}
    if "sweeps" in campaign:
        recipes["sweeps"] = FigureRecipe(sweep_figure, (campaign["sweeps"],))
        if any("stability" in campaign["sweeps"].get(s, {}).get("pid", {}) for s in
               ("mass", "motor_lag")):  # fmt: skip
            recipes["stability_bounds"] = FigureRecipe(stability_bound_figure,
                                                       (campaign["sweeps"],))  # fmt: skip
    if "coupled" in campaign:
        recipes["coupled"] = FigureRecipe(coupled_figure, (campaign["coupled"],))
    return recipes


def robustness_figures(campaign: dict[str, Any]) -> dict[str, Figure]:
    """Every robustness figure available from ``campaign``, keyed by a short name, built now
    (the figures of :func:`robustness_figure_recipes`, in its order)."""
    return {name: recipe() for name, recipe in robustness_figure_recipes(campaign).items()}
