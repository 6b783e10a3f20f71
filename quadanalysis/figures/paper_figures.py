"""The paper's Figures 3-9, their thrust-limited companions, the per-scenario overlays and the
scorecard overlay, drawn from simulation results.

Plotting only: every function takes :class:`~quadanalysis.simulate.SimulationResult` objects
and returns a :class:`matplotlib.figure.Figure` (no ``pyplot``). Conventions (DESIGN.md
section 3): the model's z axis points down; every plot shows the altitude h = −z upward, the
climb rate −ż and the tracking error h − h_d, and says so on the axis.

Each controller keeps its registry colour in every figure; nothing else uses those colours.
Legends sit above the panels, never on the data. A diverged run is drawn up to its divergence
time (the engine records NaN afterwards), with a dashed line and a "DIVERGED at t = … s" note,
never as if it were fine. A run that asks the rotors for a thrust outside 0 ≤ U1 ≤ U1_max
(:mod:`quadanalysis.physical_limits`) has the limits drawn in its thrust panel and the
excursion named in the panel's title. A thrust that chatters (the SMC with ``sgn`` switches at
the 1 kHz sample rate) is drawn as its 50 ms moving average with the min-max envelope over the
same windows shaded beneath the other traces, and :func:`chatter_note` returns the sentence
that says so for the caption. The series drawn are those of
:mod:`quadanalysis.figures.figure_data` (also written as CSV).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from quadanalysis.controllers.registry import REGISTRY
from quadanalysis.figures.figure_data import (
    CHATTER_WINDOW,
    open_loop_series,
    run_series,
)
from quadanalysis.figures.style import (
    FIGURE_WIDTH,
    NEUTRAL_COLOURS,
    STATUS_COLOUR,
    figure_legend,
    new_figure,
    sized,
    style_context,
)
from quadanalysis.paper import prose_number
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
    "limits_note",
    "transient_view",
    "figure3",
    "step_figure",
    "tracking_figure",
    "overlay_figure",
    "scorecard_figure",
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
DIVERGED_COLOR = STATUS_COLOUR
#: Line style of a second run of the same controller (the practical SMC variant).
VARIANT_STYLE = {"linestyle": (0, (5, 2))}
_LIMIT_STYLE = {"color": "0.25", "linestyle": "-.", "linewidth": 0.9}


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


def limits_note(limits: Mapping[str, Any] | None, label: str) -> str | None:
    """The caption sentence of a run that leaves 0 ≤ U1 ≤ U1_max (None when it does not).

    Parameters
    ----------
    limits : mapping or None
        :func:`quadanalysis.physical_limits.physical_limits` of the run.
    label : str
        The run as printed ("SMC").
    """
    return limits_notes([(limits, label)])


def limits_notes(runs: Iterable[tuple[Mapping[str, Any] | None, str]]) -> str | None:
    """One caption sentence for the runs of a figure that leave 0 ≤ U1 ≤ U1_max.

    Parameters
    ----------
    runs : iterable of (limits, label)
        Each run's :func:`quadanalysis.physical_limits.physical_limits` and its name as
        printed, in the figure's order.

    Returns
    -------
    str or None
        "Beyond physical limits: the PID run asks …; the SMC run asks …; fixed-pitch rotors
        give 0 ≤ U1 ≤ U1_max.", or None when every run stays within the limits.
    """
    clauses = [_asks(limits, label) for limits, label in runs]
    clauses = [clause for clause in clauses if clause]
    if not clauses:
        return None
    return (
        "Beyond physical limits: "
        + "; ".join(clauses)
        + "; fixed-pitch rotors give 0 ≤ U1 ≤ U1_max."
    )


def _asks(limits: Mapping[str, Any] | None, label: str) -> str | None:
    """ "the SMC run asks the rotors for … of its 20 s", or None within the limits."""
    if not limits or limits.get("within_limits", True):
        return None
    pieces = []
    if limits["time_below_zero"] > 0.0:
        pieces.append(
            f"negative thrust (down to {prose_number(limits['min_u1'])} N) for "
            f"{prose_number(limits['time_below_zero'])} s"
        )
    if limits["time_above_u1_max"] > 0.0:
        pieces.append(
            f"more than U1_max = {prose_number(limits['u1_max'])} N (up to "
            f"{prose_number(limits['max_u1'])} N) for {prose_number(limits['time_above_u1_max'])}"
            " s"
        )
    negative = limits["time_negative_rotor_speed_squared"]
    if negative > 0.0 and not limits["time_below_zero"] > 0.0:
        pieces.append(f"a negative squared rotor speed for {prose_number(negative)} s")
    return (
        f"the {label} run asks the rotors for "
        + " and ".join(pieces)
        + f" of its {prose_number(limits['duration'])} s"
    )


def _limits_flag(limits: Mapping[str, Any] | None) -> str | None:
    """The short flag in a thrust panel's title."""
    if not limits or limits.get("within_limits", True):
        return None
    parts = []
    if limits["time_below_zero"] > 0.0:
        parts.append(f"U1 < 0 for {prose_number(limits['time_below_zero'])} s")
    if limits["time_above_u1_max"] > 0.0:
        parts.append(f"U1 > U1_max for {prose_number(limits['time_above_u1_max'])} s")
    if not parts:
        parts.append("Ω² < 0")
    return "beyond the rotors' limits: " + ", ".join(parts)


def transient_view(settling_times: Sequence[float | None], duration: float) -> tuple[float, float]:
    """The time window of a step plot fitted to its transient: from 0 to 1.5 times the longest
    settling time (at least 2 s, at most the run), rounded up to a whole second.

    Parameters
    ----------
    settling_times : sequence of float or None
        s; None or NaN (a run that never settles) gives the whole run.
    duration : float
        s.
    """
    values = [float(t) for t in settling_times if t is not None]
    if not values or not all(np.isfinite(values)):
        return (0.0, float(duration))
    end = float(np.ceil(max(2.0, 1.5 * max(values))))
    return (0.0, min(float(duration), end))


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


def _title(number: int | str | None, text: str) -> str:
    if number is None:
        return text
    # the paper's own figures are reproductions; ours (S, L, ...) are not
    return f"Fig. {number} (reproduction): {text}" if str(number).isdigit() else (
        f"Fig. {number}: {text}")  # fmt: skip


def _controller_label(result: Any) -> str:
    return CONTROLLER_LABELS.get(result.controller, str(result.controller))


def _colour(name: str) -> str:
    return CONTROLLER_COLORS.get(name, NEUTRAL_COLOURS[-1])


@sized(FIGURE_WIDTH, 3.5)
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
        per run, in colours no controller uses.
    """
    with style_context():
        fig = new_figure(*figure3.figure_size)
        ax_h, ax_v = fig.subplots(1, 2)
        for index, (label, result) in enumerate(open_loop_runs.items()):
            color = NEUTRAL_COLOURS[index % len(NEUTRAL_COLOURS)]
            series = open_loop_series(result)
            ax_h.plot(series["t"], series["h"], color=color, label=label)
            ax_v.plot(series["t"], series["climb"], color=color, label=label)
            if bool(np.any(result.diverged)):
                t_div = float(np.nanmin(np.atleast_1d(result.divergence_time)))
                for ax in (ax_h, ax_v):
                    ax.axvline(t_div, color=DIVERGED_COLOR, linestyle="--", linewidth=1.0)
                ax_h.text(
                    0.03, 0.05 + 0.09 * index, f"{label}: DIVERGED at t = {t_div:.3g} s",
                    transform=ax_h.transAxes, color=DIVERGED_COLOR, fontsize=8,
                    fontweight="bold", ha="left", va="bottom",
                )  # fmt: skip
        ax_h.set_title("(a) Displacement")
        ax_v.set_title("(b) Velocity")
        ax_h.set_ylabel(ALTITUDE_LABEL)
        ax_v.set_ylabel(CLIMB_RATE_LABEL)
        for ax in (ax_h, ax_v):
            ax.set_xlabel(TIME_LABEL)
        figure_legend(fig, ncols=3)
        fig.suptitle(_title(3, "open loop, constant thrust U1"), fontsize=10)
    return fig


def _plot_thrust(ax: Axes, series: Mapping[str, Any], color: str, label: str,
                 style: Mapping[str, Any] | None = None) -> None:  # fmt: skip
    style = dict(style or {})
    if series["chattering"]:
        # the envelope goes beneath every line so that it hides none of them
        ax.fill_between(series["u1_times"], series["u1_min"], series["u1_max"], color=color,
                        alpha=0.18, linewidth=0.0, zorder=1,
                        label=f"{label} min–max per {CHATTER_WINDOW * 1000:.0f} ms")  # fmt: skip
        ax.plot(series["u1_times"], series["u1_mean"], color=color, linewidth=1.2, zorder=3,
                label=f"{label} {CHATTER_WINDOW * 1000:.0f} ms mean", **style)  # fmt: skip
    else:
        ax.plot(series["t"], series["u1"], color=color, linewidth=1.1, drawstyle="steps-post",
                zorder=3, label=label, **style)  # fmt: skip


def _hover_line(ax: Axes, result: Any) -> None:
    ax.axhline(result.params.hover_thrust, color="0.35", linestyle=":", linewidth=1.0,
               zorder=2, label=f"hover m g = {result.params.hover_thrust:.3g} N")  # fmt: skip


def _limit_lines(ax: Axes, u1_max: float) -> None:
    ax.axhline(0.0, zorder=2, **_LIMIT_STYLE)
    ax.axhline(u1_max, zorder=2, label=f"rotor limits 0 and U1_max = {u1_max:.3g} N",
               **_LIMIT_STYLE)  # fmt: skip


def _response_figure(
    result: Any,
    number: int | str | None,
    with_error: bool,
    what: str,
    *,
    view: tuple[float, float] | None,
    limits: Mapping[str, Any] | None,
    extra: Sequence[tuple[Any, str]],
    title: str | None,
    show_limits: bool,
    size: tuple[float, float],
    name: str | None = None,
) -> Figure:
    name = name or _controller_label(result)
    color = _colour(result.controller)
    runs = [(result, name, None)] + [(r, label, VARIANT_STYLE) for r, label in extra]
    with style_context():
        fig = new_figure(*size)
        axes = list(fig.subplots(3 if with_error else 2, 1, sharex=True))
        axes[0].plot(*_pair(run_series(result, with_error), "h_d"), label="reference h_d",
                     zorder=4, **REFERENCE_STYLE)  # fmt: skip
        for run, label, style in runs:
            series = run_series(run, with_error)
            axes[0].plot(series["t"], series["h"], color=color, zorder=3,
                         label=f"{label} altitude h", **(style or {}))  # fmt: skip
            if with_error:
                axes[1].plot(series["t"], series["error"], color=color, linewidth=1.1, zorder=3,
                             label=f"{label} h − h_d", **(style or {}))  # fmt: skip
            _plot_thrust(axes[-1], series, color, f"{label} U1", style)
        axes[0].set_ylabel(ALTITUDE_LABEL)
        axes[0].set_title("(a) Altitude")
        if with_error:
            axes[1].axhline(0.0, color="0.3", linewidth=0.7, zorder=2)
            axes[1].set_ylabel(ERROR_LABEL)
            axes[1].set_title("(b) Tracking error")
        thrust_ax = axes[-1]
        _hover_line(thrust_ax, result)
        if show_limits:
            _limit_lines(thrust_ax, float(result.params.U1_max))
        thrust_ax.set_ylabel(THRUST_LABEL)
        panel = f"({'c' if with_error else 'b'}) Collective thrust"
        flag = _limits_flag(limits)
        if flag:
            thrust_ax.set_title(f"{panel}: {flag}", color=DIVERGED_COLOR)
        else:
            thrust_ax.set_title(panel)
        thrust_ax.set_xlabel(TIME_LABEL)
        if view is not None:
            thrust_ax.set_xlim(*view)
            for ax in axes:
                _fit_y(ax, view)
        _mark_divergence(axes, result)
        _mark_solver_failures(axes[0], result)
        figure_legend(fig, ncols=3)
        fig.suptitle(title or _title(number, f"{what} with {name}"), fontsize=10)
    return fig


def _pair(series: Mapping[str, Any], key: str) -> tuple[np.ndarray, np.ndarray]:
    return series["t"], series[key]


def _fit_y(ax: Axes, view: tuple[float, float]) -> None:
    """Fit the y range to the data inside the time window (lines and envelopes)."""
    low, high = np.inf, -np.inf
    for line in ax.get_lines():
        x = np.asarray(line.get_xdata(), dtype=float)
        y = np.asarray(line.get_ydata(), dtype=float)
        if x.size < 2:  # axhline
            continue
        inside = (x >= view[0]) & (x <= view[1]) & np.isfinite(y)
        if inside.any():
            low, high = min(low, float(np.min(y[inside]))), max(high, float(np.max(y[inside])))
    for collection in ax.collections:
        for path in collection.get_paths():
            vertices = path.vertices
            inside = (vertices[:, 0] >= view[0]) & (vertices[:, 0] <= view[1])
            if inside.any():
                ys = vertices[inside, 1]
                ys = ys[np.isfinite(ys)]
                if ys.size:
                    low, high = min(low, float(ys.min())), max(high, float(ys.max()))
    for line in ax.get_lines():  # keep the horizontal reference lines in sight
        y = np.asarray(line.get_ydata(), dtype=float)
        if np.asarray(line.get_xdata()).size < 2 or np.ptp(y) == 0.0:
            if np.isfinite(y[0]) and low <= high:
                low, high = min(low, float(y[0])), max(high, float(y[0]))
    if low < high:
        pad = 0.06 * (high - low)
        ax.set_ylim(low - pad, high + pad)


@sized(FIGURE_WIDTH, 5.2)
def step_figure(
    result: Any,
    number: int | str | None = None,
    *,
    view: tuple[float, float] | None = None,
    limits: Mapping[str, Any] | None = None,
    extra: Sequence[tuple[Any, str]] = (),
    title: str | None = None,
    show_limits: bool | None = None,
    name: str | None = None,
) -> Figure:
    """Figs 4-6: the step response of one controller.

    Parameters
    ----------
    result : SimulationResult
        A single run of the ``step`` scenario.
    number : int or str, optional
        The paper's figure number (4, 5 or 6), shown in the title.
    view : (float, float), optional
        Time window shown, s (:func:`transient_view`); default the whole run.
    limits : mapping, optional
        The run's :func:`~quadanalysis.physical_limits.physical_limits`: a run outside them is
        flagged in the thrust panel, whose limits are then drawn.
    extra : sequence of (SimulationResult, str)
        Further runs of the same controller, drawn dashed in its colour (the practical SMC).
    title : str, optional
        Replaces the figure title.
    show_limits : bool, optional
        Draw the thrust limits 0 and U1_max (default: when ``limits`` flags the run).
    name : str, optional
        The run's name in the legend (default the controller's label).

    Returns
    -------
    matplotlib.figure.Figure
        Two axes: (a) altitude h with the reference, (b) thrust U1 with the hover thrust line.
    """
    flagged = bool(limits) and not limits.get("within_limits", True)
    return _response_figure(
        result,
        number,
        False,
        "system response",
        view=view,
        limits=limits,
        extra=extra,
        title=title,
        size=step_figure.figure_size,
        name=name,
        show_limits=flagged if show_limits is None else show_limits,
    )


@sized(FIGURE_WIDTH, 6.6)
def tracking_figure(
    result: Any,
    number: int | str | None = None,
    *,
    view: tuple[float, float] | None = None,
    limits: Mapping[str, Any] | None = None,
    extra: Sequence[tuple[Any, str]] = (),
    title: str | None = None,
    show_limits: bool | None = None,
    name: str | None = None,
) -> Figure:
    """Figs 7-9: tracking of a reference trajectory by one controller.

    Parameters
    ----------
    result : SimulationResult
        A single run of a tracking scenario (``trapezoid`` or ``sine``).
    number, view, limits, extra, title, show_limits, name
        As :func:`step_figure`.

    Returns
    -------
    matplotlib.figure.Figure
        Three axes: (a) altitude h with the reference, (b) tracking error h − h_d, (c) thrust
        U1 with the hover thrust line.
    """
    flagged = bool(limits) and not limits.get("within_limits", True)
    return _response_figure(
        result,
        number,
        True,
        "reference trajectory",
        view=view,
        limits=limits,
        extra=extra,
        title=title,
        size=tracking_figure.figure_size,
        name=name,
        show_limits=flagged if show_limits is None else show_limits,
    )


@sized(FIGURE_WIDTH, 6.8)
def overlay_figure(
    results_by_controller: Mapping[str, Any],
    scenario: str,
    *,
    view: tuple[float, float] | None = None,
    title: str | None = None,
) -> Figure:
    """All controllers on one scenario, on shared axes.

    Parameters
    ----------
    results_by_controller : mapping of str to SimulationResult
        Controller name ("pid", "mpc", "smc") → single run; entries that are not results
        (for example ``None`` for a failed run) are skipped and listed in the title.
    scenario : str
        Scenario name, for the title.
    view : (float, float), optional
        Time window shown, s.
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
        Three axes: (a) altitude with the reference, (b) tracking error, (c) thrust.
    """
    with style_context():
        fig = new_figure(*overlay_figure.figure_size)
        axes = list(fig.subplots(3, 1, sharex=True))
        reference_drawn = False
        missing = []
        hover_drawn = False
        for slot, (name, result) in enumerate(results_by_controller.items()):
            if result is None or not hasattr(result, "altitude"):
                missing.append(CONTROLLER_LABELS.get(name, name))
                continue
            color = _colour(name)
            label = CONTROLLER_LABELS.get(name, name)
            series = run_series(result, True)
            if not reference_drawn:
                axes[0].plot(series["t"], series["h_d"], label="reference h_d", zorder=4,
                             **REFERENCE_STYLE)  # fmt: skip
                reference_drawn = True
            axes[0].plot(series["t"], series["h"], color=color, label=label, zorder=3)
            axes[1].plot(series["t"], series["error"], color=color, linewidth=1.1, zorder=3,
                         label=label)  # fmt: skip
            _plot_thrust(axes[2], series, color, label)
            if not hover_drawn:
                _hover_line(axes[2], result)
                hover_drawn = True
            _mark_divergence(axes, result, label, slot)
            _mark_solver_failures(axes[0], result, label)
        axes[1].axhline(0.0, color="0.3", linewidth=0.7, zorder=2)
        axes[0].set_title("(a) Altitude")
        axes[0].set_ylabel(ALTITUDE_LABEL)
        axes[1].set_title("(b) Tracking error")
        axes[1].set_ylabel(ERROR_LABEL)
        axes[2].set_title("(c) Collective thrust")
        axes[2].set_ylabel(THRUST_LABEL)
        axes[2].set_xlabel(TIME_LABEL)
        if view is not None:
            axes[2].set_xlim(*view)
            for ax in axes:
                _fit_y(ax, view)
        figure_legend(fig, ncols=4)
        text = title or f"All controllers, scenario '{scenario}'"
        if missing:
            text += f" (missing: {', '.join(missing)})"
        fig.suptitle(text, fontsize=10)
    return fig


# short enough that the scorecard (claims, this figure, the key numbers and the robustness and
# sensitivity lines) fits its one page of the PDF
@sized(FIGURE_WIDTH, 2.0)
def scorecard_figure(
    step_runs: Mapping[str, Any],
    trapezoid_runs: Mapping[str, Any],
    step_view: tuple[float, float],
    trapezoid_view: tuple[float, float],
) -> Figure:
    """The scorecard's overlay: the altitude of the paper's three controllers on the step and
    on the trapezoid, each panel zoomed to its transient.

    Parameters
    ----------
    step_runs, trapezoid_runs : mapping of str to SimulationResult or None
        Controller → run (failed runs are skipped).
    step_view, trapezoid_view : (float, float)
        Time windows shown, s.

    Returns
    -------
    matplotlib.figure.Figure
        Two axes side by side, altitude h against time with the reference.
    """
    with style_context():
        fig = new_figure(*scorecard_figure.figure_size)
        axes = fig.subplots(1, 2)
        for ax, runs, view, what in (
            (axes[0], step_runs, step_view, "(a) 1 m step"),
            (axes[1], trapezoid_runs, trapezoid_view, "(b) trapezoid"),
        ):
            reference = False
            for name, result in runs.items():
                if result is None:
                    continue
                series = run_series(result, False)
                if not reference:
                    ax.plot(series["t"], series["h_d"], label="reference h_d", zorder=4,
                            **REFERENCE_STYLE)  # fmt: skip
                    reference = True
                ax.plot(series["t"], series["h"], color=_colour(name), zorder=3,
                        label=CONTROLLER_LABELS.get(name, name))  # fmt: skip
            ax.set_xlim(*view)
            _fit_y(ax, view)
            ax.set_title(f"{what}, t = {view[0]:g}–{view[1]:g} s")
            ax.set_xlabel(TIME_LABEL)
        # the full label (h = −z, up) is longer than these short axes; Fig. 3 defines h
        axes[0].set_ylabel("altitude h (m)")
        figure_legend(fig, ncols=4)
    return fig
