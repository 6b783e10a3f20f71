"""Metrics of a simulated run: the response metrics of :mod:`quadanalysis.metrics` on altitude
h, with the scenario's kind choosing step or tracking metrics, plus the engine's thrust
figures."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from quadanalysis.metrics import response_metrics, tracking_metrics
from quadanalysis.scenarios import get_scenario
from quadanalysis.simulate import SimulationResult

__all__ = [
    "result_metrics",
    "final_error",
    "rmse_after_lag",
    "is_chattering",
    "FINAL_WINDOW",
    "CHATTER_REVERSALS_PER_SECOND",
    "LAG_SEARCH_STEP",
    "MAX_LAG",
]

#: The final error is averaged over this last fraction of the run (the window of
#: :func:`quadanalysis.metrics.step_metrics`' steady-state error).
FINAL_WINDOW = 0.05

#: A thrust that reverses direction more often than this (1/s) chatters.
CHATTER_REVERSALS_PER_SECOND = 50.0


def result_metrics(result: SimulationResult, kind: str | None = None) -> dict[str, Any]:
    """Response metrics of a single run (see :mod:`quadanalysis.metrics`), on altitude h.

    Step metrics run from the altitude at t = 0 to the final reference. The lag (tracking only;
    NaN for steps, where a time shift has no meaning) is searched on the record decimated to
    10 ms and refined by a parabola, which keeps its cost small on 1 ms records. The thrust
    figures (peak, total variation, time at a limit) are the engine's, accumulated at every
    controller sample, not re-derived from the recorded samples.
    """
    kind = kind if kind is not None else get_scenario(result.scenario).kind
    altitude, altitude_ref = result.altitude, result.altitude_ref
    metrics = response_metrics(
        result.t,
        altitude,
        altitude_ref,
        result.u1,
        hover_thrust=result.params.hover_thrust,
        limits=result.thrust_limits,
        kind="step" if kind == "step" else "tracking",
        initial=altitude[0],
        final=altitude_ref[-1],
        max_lag=0.0,
    )
    metrics = {key: float(value) for key, value in metrics.items()}
    metrics.update(final_error(result.t, altitude, altitude_ref))
    if kind == "step":
        metrics["lag"] = math.nan
        metrics["rmse_after_lag"] = math.nan
    else:
        stride = max(1, round(LAG_SEARCH_STEP / result.record_step))
        lagged = tracking_metrics(
            result.t[::stride], altitude[::stride], altitude_ref[::stride], max_lag=MAX_LAG
        )
        metrics["lag"] = float(lagged["lag"])
        metrics["rmse_after_lag"] = rmse_after_lag(result.t, altitude, altitude_ref, metrics["lag"])
    metrics["peak_thrust"] = float(result.peak_thrust)
    metrics["control_total_variation"] = float(result.control_total_variation)
    metrics["time_at_limit"] = float(result.time_at_limit)
    return metrics


def final_error(t: Any, altitude: Any, altitude_ref: Any) -> dict[str, float]:
    """The tracking error at the end of a run, as the plots show it (h − h_d, m).

    Parameters
    ----------
    t : array_like, shape (K,)
        Record times, s.
    altitude, altitude_ref : array_like, shape (K,)
        h and h_d, m.

    Returns
    -------
    dict
        ``final_error`` (m): the mean of e = h − h_d over the window, positive above the
        reference; ``final_error_window_start`` and ``final_error_window_end`` (s): the last
        :data:`FINAL_WINDOW` of the run; ``final_error_drift`` (m): how much the least-squares
        line through e changes across the window. A response still converging (the PID's
        slow pole) has a drift comparable to its final error: it is a final error at t = T,
        not a steady state. NaN throughout when a sample in the window is not finite.
    """
    tt = np.asarray(t, dtype=float)
    e = np.asarray(altitude, dtype=float) - np.asarray(altitude_ref, dtype=float)
    start = tt[-1] - FINAL_WINDOW * (tt[-1] - tt[0])
    inside = tt >= start - 1e-12
    out = {
        "final_error": math.nan,
        "final_error_window_start": float(tt[inside][0]),
        "final_error_window_end": float(tt[-1]),
        "final_error_drift": math.nan,
    }
    window, values = tt[inside], e[inside]
    if window.size >= 2 and np.all(np.isfinite(values)):
        out["final_error"] = float(np.mean(values)) + 0.0  # + 0.0: no "-0.0" in results
        slope = np.polyfit(window - window[0], values, 1)[0]
        out["final_error_drift"] = float(slope * (window[-1] - window[0])) + 0.0
    return out


def rmse_after_lag(t: Any, altitude: Any, altitude_ref: Any, lag: float) -> float:
    """RMS of h(t) − h_d(t − lag) over the times the shifted reference covers, m: how well the
    response follows the *shape* of the reference once its time lag is taken out.

    Parameters
    ----------
    t : array_like, shape (K,)
        s.
    altitude, altitude_ref : array_like, shape (K,)
        m.
    lag : float
        s (:func:`quadanalysis.metrics.tracking_metrics`' lag); NaN gives NaN.
    """
    tt = np.asarray(t, dtype=float)
    h = np.asarray(altitude, dtype=float)
    ref = np.asarray(altitude_ref, dtype=float)
    if not math.isfinite(lag) or not (np.all(np.isfinite(h)) and np.all(np.isfinite(ref))):
        return math.nan
    keep = tt - lag >= tt[0]
    if np.count_nonzero(keep) < 2:
        return math.nan
    shifted = np.interp(tt[keep] - lag, tt, ref)
    d2 = (h[keep] - shifted) ** 2
    tk = tt[keep]
    return float(np.sqrt(np.sum(0.5 * (d2[1:] + d2[:-1]) * np.diff(tk)) / (tk[-1] - tk[0])))


#: Grid spacing of the lag search, s, and the largest lag searched, s.
LAG_SEARCH_STEP = 0.01
MAX_LAG = 2.0


def is_chattering(result: Any) -> bool:
    """Whether the applied thrust of ``result`` reverses direction more than 50 times a second.

    Parameters
    ----------
    result : SimulationResult
        A single run.

    Returns
    -------
    bool
    """
    u1 = np.asarray(result.u1, dtype=float)
    t = np.asarray(result.t, dtype=float)
    finite = np.isfinite(u1)
    u1, t = u1[finite], t[finite]
    if u1.size < 3 or t[-1] <= t[0]:
        return False
    steps = np.diff(u1)
    steps = steps[steps != 0.0]
    reversals = np.count_nonzero(np.signbit(steps[1:]) != np.signbit(steps[:-1]))
    return reversals / (t[-1] - t[0]) > CHATTER_REVERSALS_PER_SECOND
