"""The paper's Figures 3-9 (and per-scenario overlays) drawn from simulation results.

Plotting only: every function takes :class:`~quadanalysis.simulate.SimulationResult` objects
and returns a :class:`matplotlib.figure.Figure` (no ``pyplot``). Conventions (DESIGN.md
section 3): the model's z axis points down; every plot shows the altitude h = −z upward and
the climb rate −ż, and says so on the axis.

A diverged run is drawn up to its divergence time (the engine records NaN afterwards), with a
red dashed line and a red "DIVERGED at t = … s" note on every panel, never as if it were fine.
An MPC run with solver failures carries a red note with their count. A thrust signal that
chatters (the SMC with ``sgn`` switches at the 1 kHz sample rate) is drawn as its 50 ms
moving average with the min-max envelope over the same windows shaded, and
:func:`chatter_note` returns the sentence that says so for the caption.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from quadanalysis.controllers.registry import REGISTRY
from quadanalysis.figures.style import new_figure, style_context
from quadanalysis.run_metrics import is_chattering

__all__ = [
    "CONTROLLER_COLORS",
    "CONTROLLER_LABELS",
    "ALTITUDE_LABEL",
    "CLIMB_RATE_LABEL",
    "ERROR_LABEL",
    "THRUST_LABEL",
    "TIME_LABEL",
    "CHATTER_WINDOW",
    "is_chattering",
    "chatter_note",
    "figure3",
    "step_figure",
    "tracking_figure",
    "overlay_figure",
]

#: One colour per controller in every figure, from the registry.
CONTROLLER_COLORS = {name: spec.colour for name, spec in REGISTRY.items()}
CONTROLLER_LABELS = {name: spec.label for name, spec in REGISTRY.items()}
ALTITUDE_LABEL = "altitude h = −z (m, up)"
CLIMB_RATE_LABEL = "climb rate −ż (m/s, up)"
ERROR_LABEL = "tracking error h − h_d (m)"
THRUST_LABEL = "thrust U1 (N)"
TIME_LABEL = "time t (s)"
REFERENCE_STYLE = {"color": "black", "linestyle": "--", "linewidth": 1.0}
DIVERGED_COLOR = "#c00000"

#: Window of the moving average / envelope used for chattering thrust, s.
CHATTER_WINDOW = 0.05
#: Direction reversals of U1 per second above which the thrust counts as chattering.
#: Points per curve kept for plotting (smooth signals are decimated to about this many).
_MAX_POINTS = 2500


def _stride(n: int) -> int:
    return max(1, math.ceil(n / _MAX_POINTS))


def _decimated(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    step = _stride(t.size)
    return t[::step], y[::step]


def chatter_note(result: Any) -> str | None:
    """Caption sentence describing how a chattering thrust is drawn, or None if it is not.

    Parameters
    ----------
    result : SimulationResult

    Returns
    -------
    str or None
    """
    if not is_chattering(result):
        return None
    rate = 1.0 / float(result.controller_step)
    name = CONTROLLER_LABELS.get(result.controller, result.controller)
    return (
        f"The {name} thrust switches at the controller rate ({rate:.0f} Hz); it is drawn as its "
        f"{CHATTER_WINDOW * 1000:.0f} ms moving average (line) with the min–max envelope over "
        f"the same windows (shaded)."
    )


def _envelope(t: np.ndarray, u: np.ndarray, record_step: float):
    window = max(1, round(CHATTER_WINDOW / record_step))
    n_blocks = u.size // window
    if n_blocks < 2:
        return t, u, u, u
    blocks = u[: n_blocks * window].reshape(n_blocks, window)
    times = t[: n_blocks * window].reshape(n_blocks, window).mean(axis=1)
    with np.errstate(all="ignore"):
        valid = np.isfinite(blocks).all(axis=1)
        low = np.where(valid, blocks.min(axis=1), np.nan)
        high = np.where(valid, blocks.max(axis=1), np.nan)
        mean = np.where(valid, blocks.mean(axis=1), np.nan)
    return times, low, high, mean


def _plot_thrust(ax: Axes, result: Any, color: str, label: str) -> None:
    t = np.asarray(result.t, dtype=float)
    u1 = np.asarray(result.u1, dtype=float)
    if is_chattering(result):
        times, low, high, mean = _envelope(t, u1, float(result.record_step))
        ax.fill_between(times, low, high, color=color, alpha=0.22, linewidth=0.0,
                        label=f"{label} min–max per {CHATTER_WINDOW * 1000:.0f} ms")  # fmt: skip
        ax.plot(times, mean, color=color, linewidth=1.2,
                label=f"{label} {CHATTER_WINDOW * 1000:.0f} ms mean")  # fmt: skip
    else:
        tt, uu = _decimated(t, u1)
        ax.plot(tt, uu, color=color, linewidth=1.1, drawstyle="steps-post", label=label)


def _hover_line(ax: Axes, result: Any) -> None:
    ax.axhline(result.params.hover_thrust, color="0.35", linestyle=":", linewidth=1.0,
               label=f"hover m g = {result.params.hover_thrust:.3g} N")  # fmt: skip


def _mark_divergence(axes: list[Axes], result: Any, label: str = "", slot: int = 0) -> bool:
    if not bool(np.any(result.diverged)):
        return False
    t_div = float(np.nanmin(np.atleast_1d(result.divergence_time)))
    prefix = f"{label} " if label else ""
    for ax in axes:
        ax.axvline(t_div, color=DIVERGED_COLOR, linestyle="--", linewidth=1.2)
    axes[0].text(
        0.98, 0.06 + 0.14 * slot, f"{prefix}DIVERGED at t = {t_div:.3g} s",
        transform=axes[0].transAxes, ha="right", va="bottom", color=DIVERGED_COLOR,
        fontweight="bold", fontsize=9,
        bbox={"facecolor": "white", "edgecolor": DIVERGED_COLOR, "boxstyle": "round,pad=0.3"},
    )  # fmt: skip
    return True


def _mark_solver_failures(ax: Axes, result: Any, label: str = "") -> None:
    failures = int(np.sum(np.asarray(getattr(result, "solver_failures", 0) or 0)))
    if failures:
        prefix = f"{label} " if label else ""
        ax.text(0.02, 0.06, f"{prefix}MPC solver failures: {failures}", transform=ax.transAxes,
                ha="left", va="bottom", color=DIVERGED_COLOR, fontweight="bold", fontsize=8.5,
                bbox={"facecolor": "white", "edgecolor": DIVERGED_COLOR})  # fmt: skip


def _title(number: int | None, text: str) -> str:
    return f"Fig. {number} (reproduction): {text}" if number is not None else text


def _controller_label(result: Any) -> str:
    return CONTROLLER_LABELS.get(result.controller, str(result.controller))


def figure3(open_loop_runs: Mapping[str, Any]) -> Figure:
    """Fig. 3: the open-loop hover model (eq. 18) from rest under constant thrust.

    Parameters
    ----------
    open_loop_runs : mapping of str to SimulationResult
        Label → run, as returned by :func:`quadanalysis.scenarios.open_loop_runs`.

    Returns
    -------
    matplotlib.figure.Figure
        Two axes: (a) displacement as altitude h = −z, (b) velocity as climb rate −ż; one line
        per run.
    """
    with style_context():
        fig = new_figure(7.0, 3.4)
        ax_h, ax_v = fig.subplots(1, 2)
        for index, (label, result) in enumerate(open_loop_runs.items()):
            color = f"C{index}"
            t = np.asarray(result.t, dtype=float)
            ax_h.plot(*_decimated(t, np.asarray(result.altitude)), color=color, label=label)
            ax_v.plot(*_decimated(t, -np.asarray(result.z_dot)), color=color, label=label)
            if bool(np.any(result.diverged)):
                t_div = float(np.nanmin(np.atleast_1d(result.divergence_time)))
                for ax in (ax_h, ax_v):
                    ax.axvline(t_div, color=DIVERGED_COLOR, linestyle="--", linewidth=1.0)
                ax_h.text(
                    0.03, 0.05 + 0.09 * index, f"{label}: DIVERGED at t = {t_div:.3g} s",
                    transform=ax_h.transAxes, color=DIVERGED_COLOR, fontsize=7.5,
                    fontweight="bold", ha="left", va="bottom",
                )  # fmt: skip
        ax_h.set_title("(a) Displacement")
        ax_v.set_title("(b) Velocity")
        ax_h.set_ylabel(ALTITUDE_LABEL)
        ax_v.set_ylabel(CLIMB_RATE_LABEL)
        for ax in (ax_h, ax_v):
            ax.set_xlabel(TIME_LABEL)
        ax_v.legend(loc="upper left")
        fig.suptitle(_title(3, "open loop, constant thrust U1"), fontsize=10)
    return fig


def _altitude_panel(ax: Axes, result: Any, color: str, label: str, reference: bool) -> None:
    t = np.asarray(result.t, dtype=float)
    if reference:
        ax.plot(*_decimated(t, np.asarray(result.altitude_ref)), label="reference h_d",
                **REFERENCE_STYLE)  # fmt: skip
    ax.plot(*_decimated(t, np.asarray(result.altitude)), color=color, label=label)
    ax.set_ylabel(ALTITUDE_LABEL)


def _error_panel(ax: Axes, result: Any, color: str, label: str) -> None:
    t = np.asarray(result.t, dtype=float)
    error = np.asarray(result.altitude) - np.asarray(result.altitude_ref)
    ax.plot(*_decimated(t, error), color=color, label=label, linewidth=1.1)
    ax.axhline(0.0, color="0.3", linewidth=0.7)
    ax.set_ylabel(ERROR_LABEL)


def _response_figure(result: Any, number: int | None, with_error: bool, what: str) -> Figure:
    name = _controller_label(result)
    color = CONTROLLER_COLORS.get(result.controller, "C0")
    with style_context():
        fig = new_figure(7.0, 6.2 if with_error else 4.8)
        axes = list(fig.subplots(3 if with_error else 2, 1, sharex=True))
        _altitude_panel(axes[0], result, color, f"{name} altitude h", reference=True)
        axes[0].set_title("(a) Altitude")
        if with_error:
            _error_panel(axes[1], result, color, name)
            axes[1].set_title("(b) Tracking error")
        thrust_ax = axes[-1]
        _plot_thrust(thrust_ax, result, color, f"{name} U1")
        _hover_line(thrust_ax, result)
        thrust_ax.set_ylabel(THRUST_LABEL)
        thrust_ax.set_title(f"({'c' if with_error else 'b'}) Collective thrust")
        thrust_ax.set_xlabel(TIME_LABEL)
        _mark_divergence(axes, result)
        _mark_solver_failures(axes[0], result)
        for ax in axes:
            ax.legend(loc="best")
        fig.suptitle(_title(number, f"{what} with {name}"), fontsize=10)
    return fig


def step_figure(result: Any, number: int | None = None) -> Figure:
    """Figs 4-6: the step response of one controller.

    Parameters
    ----------
    result : SimulationResult
        A single run of the ``step`` scenario.
    number : int, optional
        The paper's figure number (4, 5 or 6), shown in the title.

    Returns
    -------
    matplotlib.figure.Figure
        Two axes: (a) altitude h with the reference, (b) thrust U1 with the hover thrust line.
    """
    return _response_figure(result, number, with_error=False, what="system response")


def tracking_figure(result: Any, number: int | None = None) -> Figure:
    """Figs 7-9: tracking of a reference trajectory by one controller.

    Parameters
    ----------
    result : SimulationResult
        A single run of a tracking scenario (``trapezoid`` or ``sine``).
    number : int, optional
        The paper's figure number (7, 8 or 9), shown in the title.

    Returns
    -------
    matplotlib.figure.Figure
        Three axes: (a) altitude h with the reference, (b) tracking error h − h_d, (c) thrust
        U1 with the hover thrust line.
    """
    return _response_figure(result, number, with_error=True, what="reference trajectory")


def overlay_figure(results_by_controller: Mapping[str, Any], scenario: str) -> Figure:
    """All controllers on one scenario, on shared axes.

    Parameters
    ----------
    results_by_controller : mapping of str to SimulationResult
        Controller name ("pid", "mpc", "smc") → single run; entries that are not results
        (for example ``None`` for a failed run) are skipped and listed in the title.
    scenario : str
        Scenario name, for the title.

    Returns
    -------
    matplotlib.figure.Figure
        Three axes: (a) altitude with the reference, (b) tracking error, (c) thrust.
    """
    with style_context():
        fig = new_figure(7.0, 6.4)
        axes = list(fig.subplots(3, 1, sharex=True))
        reference_drawn = False
        missing = []
        hover_drawn = False
        for slot, (name, result) in enumerate(results_by_controller.items()):
            if result is None or not hasattr(result, "altitude"):
                missing.append(CONTROLLER_LABELS.get(name, name))
                continue
            color = CONTROLLER_COLORS.get(name, "C4")
            label = CONTROLLER_LABELS.get(name, name)
            _altitude_panel(axes[0], result, color, label, reference=not reference_drawn)
            reference_drawn = True
            _error_panel(axes[1], result, color, label)
            _plot_thrust(axes[2], result, color, label)
            if not hover_drawn:
                _hover_line(axes[2], result)
                hover_drawn = True
            _mark_divergence(axes, result, label, slot)
            _mark_solver_failures(axes[0], result, label)
        axes[0].set_title("(a) Altitude")
        axes[1].set_title("(b) Tracking error")
        axes[2].set_title("(c) Collective thrust")
        axes[2].set_ylabel(THRUST_LABEL)
        axes[2].set_xlabel(TIME_LABEL)
        for ax in axes:
            if ax.get_legend_handles_labels()[0]:
                ax.legend(loc="best", ncols=2)
        title = f"All controllers, scenario '{scenario}'"
        if missing:
            title += f" (missing: {', '.join(missing)})"
        fig.suptitle(title, fontsize=10)
    return fig
