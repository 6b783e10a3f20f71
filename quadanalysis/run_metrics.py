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

__all__ = ["result_metrics", "is_chattering", "LAG_SEARCH_STEP", "MAX_LAG"]

#: A thrust that reverses direction more often than this (1/s) chatters.
_CHATTER_REVERSALS_PER_SECOND = 50.0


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
    if kind == "step":
        metrics["lag"] = math.nan
    else:
        stride = max(1, round(LAG_SEARCH_STEP / result.record_step))
        lagged = tracking_metrics(
            result.t[::stride], altitude[::stride], altitude_ref[::stride], max_lag=MAX_LAG
        )
        metrics["lag"] = float(lagged["lag"])
    metrics["peak_thrust"] = float(result.peak_thrust)
    metrics["control_total_variation"] = float(result.control_total_variation)
    metrics["time_at_limit"] = float(result.time_at_limit)
    return metrics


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
    return reversals / (t[-1] - t[0]) > _CHATTER_REVERSALS_PER_SECOND
