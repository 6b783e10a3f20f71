"""Response metrics folded in sample by sample, so that a batch need not keep its traces.

The metrics are those of :func:`quadanalysis.metrics.response_metrics` (``kind="step"``, the
step from each run's own z at t = 0 to the final reference, as the robustness campaigns take
it) on z, z_d and U1 at the record times (every ``record_step``, whether or not the trace is
kept), with the same definitions, except ``lag`` (a search
over shifted copies of the whole trace, which no running sum gives). Each run keeps one row
of :data:`N_METRIC_SLOTS` floats, whatever the duration: memory is linear in the number of
runs and independent of the length of the run.

Two implementations write the same rows: :class:`OnlineMetrics` (numpy, vectorized over the
runs, for the pure-Python engine) and the compiled kernel in :mod:`quadanalysis.compiled.hover`;
:func:`finish` turns the rows into metrics for both.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from quadanalysis.metrics import RESPONSE_METRIC_KEYS

__all__ = ["ONLINE_METRIC_KEYS", "N_METRIC_SLOTS", "OnlineMetrics", "finish", "parameters"]

#: Keys of the online metrics: :data:`~quadanalysis.metrics.RESPONSE_METRIC_KEYS` but ``lag``.
ONLINE_METRIC_KEYS: tuple[str, ...] = tuple(k for k in RESPONSE_METRIC_KEYS if k != "lag")

# Per-run slots.
(
    M_E_PREV,
    M_U_PREV,
    M_IAE,
    M_ISE,
    M_ITAE,
    M_MAX_ABS,
    M_PEAK_U,
    M_ENERGY,
    M_TV,
    M_AT_LIMIT,
    M_X_PREV,
    M_RISE_LOW,
    M_RISE_HIGH,
    M_BEST_X,
    M_PEAK_TIME,
    M_PEAK_Y,
    M_LAST_OUT,
    M_E0,
    M_E1,
    M_TAIL_SUM,
    M_TAIL_COUNT,
    M_Y0,
    M_SPAN,
) = range(23)
N_METRIC_SLOTS = 23
# Parameter slots (shared by every run).
(
    Q_BAND,
    Q_TAIL_START,
    Q_HOVER,
    Q_LIMITED,
    Q_LOW,
    Q_HIGH,
    Q_ATOL,
    Q_RISE_LOW,
    Q_RISE_HIGH,
    Q_YF,
) = range(10)
N_PARAMETER_SLOTS = 10

_RISE_LOW, _RISE_HIGH = 0.1, 0.9  # as in quadanalysis.metrics
_STEADY_FRACTION = 0.05
_LIMIT_ATOL = 1e-9  # control_metrics' default


def parameters(
    z_rec: np.ndarray,
    record_step: float,
    hover_thrust: float,
    limits: tuple[float, float] | None,
    band: float,
) -> np.ndarray:
    """The shared parameter row: the final reference ``z_rec[-1]`` (m), the band, etc.

    Parameters
    ----------
    z_rec : ndarray (K,)
        The true reference z_d at the record times k·record_step, m (the metrics' grid).
    record_step : float
        s.
    hover_thrust : float
        m g for the control energy, N.
    limits : (low, high) or None
        Thrust limits for the time at a limit, N.
    band : float
        Settling band, fraction of the step, in (0, 1).
    """
    if not (isinstance(band, int | float) and 0.0 < band < 1.0):
        raise ValueError(f"settling_band={band!r} is invalid: must be a number in (0, 1)")
    t = np.arange(z_rec.size) * record_step
    tail = t >= t[-1] - _STEADY_FRACTION * (t[-1] - t[0])
    z_fine = z_rec
    q = np.zeros(N_PARAMETER_SLOTS)
    q[Q_YF] = z_fine[-1]
    q[Q_BAND] = band
    q[Q_TAIL_START] = float(np.argmax(tail))
    q[Q_HOVER] = hover_thrust
    if limits is not None:
        q[Q_LIMITED] = 1.0
        q[Q_LOW], q[Q_HIGH] = limits
    q[Q_ATOL] = _LIMIT_ATOL
    q[Q_RISE_LOW], q[Q_RISE_HIGH] = _RISE_LOW, _RISE_HIGH
    return q


class OnlineMetrics:
    """numpy accumulator of the metric rows of N runs (the pure-Python engine's side).

    Parameters
    ----------
    n_runs : int
    q : ndarray
        From :func:`parameters`.
    """

    def __init__(self, n_runs: int, q: np.ndarray) -> None:
        self.q = q
        self.rows = np.zeros((n_runs, N_METRIC_SLOTS))

    def sample(self, k: int, t: float, t_prev: float, y: Any, y_ref: float, u1: Any) -> None:
        """Fold in record k at time t (s): z (m) and the applied U1 (N) per run."""
        m, q = self.rows, self.q
        y = np.atleast_1d(np.asarray(y, dtype=float))
        u1 = np.atleast_1d(np.asarray(u1, dtype=float))
        e = y - y_ref
        ae = np.abs(e)
        if k == 0:
            m[:, M_Y0] = y
            m[:, M_SPAN] = q[Q_YF] - y
            m[:, M_E_PREV] = e
            m[:, M_U_PREV] = u1
            m[:, M_MAX_ABS] = ae
            m[:, M_PEAK_U] = u1
            m[:, M_LAST_OUT] = -1.0
            m[:, M_BEST_X] = -math.inf
            m[:, M_RISE_LOW] = math.nan
            m[:, M_RISE_HIGH] = math.nan
        else:
            dt = t - t_prev
            e_prev = m[:, M_E_PREV]
            ae_prev = np.abs(e_prev)
            m[:, M_IAE] += 0.5 * (ae + ae_prev) * dt
            m[:, M_ISE] += 0.5 * (e**2 + e_prev**2) * dt
            m[:, M_ITAE] += 0.5 * (t * ae + t_prev * ae_prev) * dt
            np.copyto(m[:, M_MAX_ABS], ae, where=ae > m[:, M_MAX_ABS])
            u_prev = m[:, M_U_PREV]
            hover = q[Q_HOVER]
            m[:, M_ENERGY] += 0.5 * ((u1 - hover) ** 2 + (u_prev - hover) ** 2) * dt
            m[:, M_TV] += np.abs(u1 - u_prev)
            np.copyto(m[:, M_PEAK_U], u1, where=u1 > m[:, M_PEAK_U])
            if q[Q_LIMITED] != 0.0:
                atol, low, high = q[Q_ATOL], q[Q_LOW], q[Q_HIGH]
                now = (np.abs(u1 - low) <= atol) | (np.abs(u1 - high) <= atol)
                before = (np.abs(u_prev - low) <= atol) | (np.abs(u_prev - high) <= atol)
                m[:, M_AT_LIMIT] += 0.5 * (now * 1.0 + before * 1.0) * dt
            m[:, M_E_PREV] = e
            m[:, M_U_PREV] = u1
        span = m[:, M_SPAN]
        step = span != 0.0  # a zero step has no step metrics (NaN at the end)
        with np.errstate(divide="ignore", invalid="ignore"):
            x = (y - m[:, M_Y0]) / np.where(step, span, 1.0)
        for slot, level in ((M_RISE_LOW, q[Q_RISE_LOW]), (M_RISE_HIGH, q[Q_RISE_HIGH])):
            first = step & np.isnan(m[:, slot]) & (x >= level)
            if first.any():
                if k == 0:
                    m[first, slot] = t
                else:
                    x0 = m[first, M_X_PREV]
                    with np.errstate(divide="ignore", invalid="ignore"):
                        frac = (level - x0) / (x[first] - x0)
                    frac = np.clip(np.nan_to_num(frac), 0.0, 1.0)
                    m[first, slot] = t_prev + frac * (t - t_prev)
        better = step & (x > m[:, M_BEST_X])
        m[better, M_BEST_X] = x[better]
        m[better, M_PEAK_TIME] = t
        m[better, M_PEAK_Y] = y[better]
        err = x - 1.0
        if k > 0:
            follows = step & (m[:, M_LAST_OUT] == k - 1)
            m[follows, M_E1] = err[follows]
        out = step & (np.abs(err) > q[Q_BAND])
        m[out, M_LAST_OUT] = k
        m[out, M_E0] = err[out]
        m[out, M_E1] = err[out]
        m[:, M_X_PREV] = x
        if k >= q[Q_TAIL_START]:
            m[:, M_TAIL_SUM] += y
            m[:, M_TAIL_COUNT] += 1.0


def finish(
    rows: np.ndarray,
    q: np.ndarray,
    diverged: Any,
    n_samples: int,
    record_step: float,
    single: bool,
) -> dict[str, Any]:
    """The metrics of :data:`ONLINE_METRIC_KEYS` from the rows (units as in metrics.py).

    A diverged run, or one with a non-finite error or thrust sample, gets NaN for every key
    (as :func:`~quadanalysis.metrics.response_metrics` gives for a trace holding NaN).
    Floats for a single run, arrays of shape (N,) for a batch.
    """
    m = rows
    last_index = n_samples - 1
    duration = last_index * record_step
    with np.errstate(invalid="ignore", divide="ignore"):
        out: dict[str, np.ndarray] = {
            "iae": m[:, M_IAE].copy(),
            "ise": m[:, M_ISE].copy(),
            "itae": m[:, M_ITAE].copy(),
            "rmse": np.sqrt(m[:, M_ISE] / duration),
            "max_abs_error": m[:, M_MAX_ABS].copy(),
            "peak_thrust": m[:, M_PEAK_U].copy(),
            "control_energy": m[:, M_ENERGY].copy(),
            "control_total_variation": m[:, M_TV].copy(),
            "time_at_limit": m[:, M_AT_LIMIT].copy(),
        }
        out["steady_state_error"] = q[Q_YF] - m[:, M_TAIL_SUM] / m[:, M_TAIL_COUNT]
        out["rise_time"] = m[:, M_RISE_HIGH] - m[:, M_RISE_LOW]
        last = m[:, M_LAST_OUT]
        e0, e1 = m[:, M_E0], m[:, M_E1]
        target = np.sign(e0) * q[Q_BAND]
        frac = np.clip(np.nan_to_num((e0 - target) / (e0 - e1)), 0.0, 1.0)
        t_last = last * record_step
        t_next = (last + 1.0) * record_step
        settle = t_last + frac * (t_next - t_last)
        settle = np.where(last == last_index, np.nan, settle)
        out["settling_time"] = np.where(last < 0.0, 0.0, settle)
        out["overshoot_pct"] = 100.0 * np.maximum(0.0, m[:, M_BEST_X] - 1.0)
        out["peak_time"] = m[:, M_PEAK_TIME].copy()
        out["peak"] = m[:, M_PEAK_Y].copy()
        zero = m[:, M_SPAN] == 0.0
        for key in ("rise_time", "settling_time", "overshoot_pct", "peak_time", "peak"):
            out[key] = np.where(zero, np.nan, out[key])
    bad = (
        np.asarray(diverged, dtype=bool).reshape(-1)
        | ~np.isfinite(m[:, M_ISE])
        | ~np.isfinite(m[:, M_ENERGY])
        | ~np.isfinite(m[:, M_TV])
    )
    result: dict[str, Any] = {}
    for key in ONLINE_METRIC_KEYS:
        value = np.array(out[key], dtype=float)
        value[bad] = np.nan
        result[key] = float(value[0]) if single else value
    return result
