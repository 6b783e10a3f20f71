"""Response metrics computed from sampled time histories (pure numpy).

Every function takes a strictly increasing 1-D time array ``t`` of shape ``(K,)`` (s) and
signals of shape ``(K,)`` (one run) or ``(N, K)`` (a batch of N runs, time on the last axis).
Signals given as ``(K,)`` next to ``(N, K)`` ones are shared by all runs. A metric is returned
as a Python ``float`` when every signal is 1-D and as an ``(N,)`` array otherwise.

A run containing a non-finite sample (the simulation records a diverged run as NaN from the
divergence on) gets NaN for every metric of that run; no exception and no warning is raised.
Times reported as instants (settling time, peak time) are measured from ``t[0]``, the moment
the step or the reference starts.

Integrals use the trapezoid rule on the samples given. Conventions follow DESIGN.md section 3:
the z axis points down, so a 1 m climb is a step of z from 0 to -1; every metric here is
sign-agnostic and works on z or on altitude h = -z alike.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "RESPONSE_METRIC_KEYS",
    "control_metrics",
    "error_integrals",
    "response_metrics",
    "step_metrics",
    "tracking_metrics",
]

#: Keys of :func:`response_metrics`, in table order.
RESPONSE_METRIC_KEYS: tuple[str, ...] = (
    "rise_time",
    "settling_time",
    "overshoot_pct",
    "steady_state_error",
    "peak_time",
    "peak",
    "iae",
    "ise",
    "itae",
    "rmse",
    "max_abs_error",
    "lag",
    "peak_thrust",
    "control_energy",
    "control_total_variation",
    "time_at_limit",
)

Metric = Any  # float for one run, ndarray of shape (N,) for a batch
FArray = NDArray[np.float64]

_RISE_LOW, _RISE_HIGH = 0.1, 0.9
_STEADY_FRACTION = 0.05


# --------------------------------------------------------------------------------------------
# input handling
# --------------------------------------------------------------------------------------------


def _check_time(t: ArrayLike) -> FArray:
    """Return ``t`` as a float array after checking it is 1-D, finite and strictly increasing."""
    arr = np.asarray(t, dtype=float)
    if arr.ndim != 1:
        raise ValueError(f"t must be 1-D, got shape {arr.shape}")
    if arr.size < 2:
        raise ValueError(f"t must have at least 2 samples, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise ValueError(f"t must be finite, got t[{bad}]={arr[bad]!r}")
    steps = np.diff(arr)
    if np.any(steps <= 0.0):
        k = int(np.flatnonzero(steps <= 0.0)[0])
        raise ValueError(
            f"t must be strictly increasing, got t[{k + 1}]={arr[k + 1]!r} <= t[{k}]={arr[k]!r}"
        )
    return arr


def _check_signals(t: FArray, **signals: ArrayLike) -> tuple[dict[str, FArray], bool]:
    """Check signal shapes against ``t``; return them broadcast to ``(N, K)`` and a batch flag."""
    k = t.size
    arrays: dict[str, FArray] = {}
    n_runs: int | None = None
    for name, value in signals.items():
        arr = np.asarray(value, dtype=float)
        if arr.ndim not in (1, 2) or arr.shape[-1] != k:
            raise ValueError(
                f"{name} must have shape ({k},) or (N, {k}) to match t, got shape {arr.shape}"
            )
        if arr.ndim == 2:
            if n_runs is not None and arr.shape[0] != n_runs:
                raise ValueError(
                    f"{name} has {arr.shape[0]} runs (shape {arr.shape}) but other signals "
                    f"have {n_runs}"
                )
            n_runs = arr.shape[0]
        arrays[name] = arr
    batched = n_runs is not None
    n = n_runs if n_runs is not None else 1
    out = {name: np.broadcast_to(np.atleast_2d(a), (n, k)) for name, a in arrays.items()}
    return out, batched


def _check_per_run(name: str, value: ArrayLike, n: int) -> FArray:
    """Return a scalar or ``(N,)`` per-run parameter as an ``(N,)`` float array."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return np.full(n, float(arr))
    if arr.ndim == 1 and arr.size == n:
        return arr
    raise ValueError(f"{name} must be a scalar or have shape ({n},), got shape {arr.shape}")


def _check_number(name: str, value: object, *, positive: bool = False) -> float:
    """Return a finite real number as float, raising a ValueError that names it otherwise."""
    ok = isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool)
    if not ok or not np.isfinite(float(value)):  # type: ignore[arg-type]
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    value = float(value)  # type: ignore[arg-type]
    if positive and value <= 0.0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    return value


def _bad_rows(*arrays: FArray) -> NDArray[np.bool_]:
    """Rows (runs) that contain at least one non-finite sample in any of ``arrays``."""
    bad = np.zeros(arrays[0].shape[0], dtype=bool)
    for a in arrays:
        bad |= ~np.all(np.isfinite(a), axis=-1)
    return bad


def _clean(a: FArray, bad: NDArray[np.bool_]) -> FArray:
    """Copy of ``a`` with the bad rows zeroed, so that arithmetic on them raises no warnings."""
    out = np.array(a, dtype=float)
    out[bad] = 0.0
    return out


def _finish(values: FArray, bad: NDArray[np.bool_], batched: bool) -> Metric:
    """Set bad runs to NaN; return a float for a single run and the ``(N,)`` array otherwise."""
    values = np.array(values, dtype=float)
    values[bad] = np.nan
    return values if batched else float(values[0])


def _trapezoid(f: FArray, t: FArray) -> FArray:
    """Trapezoid-rule integral of ``f`` (N, K) over ``t`` (K,) along the last axis."""
    return np.sum(0.5 * (f[:, 1:] + f[:, :-1]) * np.diff(t), axis=-1)


# --------------------------------------------------------------------------------------------
# step response
# --------------------------------------------------------------------------------------------


#: The largest normalised response (response over step) the step metrics take as a step's;
#: beyond it the step vanishes against the response (room for the overshoot's ×100).
_NORMALISED_LIMIT = 1e300


def _first_crossing(t: FArray, x: FArray, level: float) -> FArray:
    """Time of the first sample with ``x >= level``, interpolated back to the crossing.

    ``x`` is (N, K); returns (N,) with NaN for runs that never reach ``level`` and ``t[0]`` for
    runs that start at or above it.
    """
    above = x >= level
    reached = np.any(above, axis=-1)
    k = np.argmax(above, axis=-1)
    rows = np.arange(x.shape[0])
    km1 = np.maximum(k - 1, 0)
    x0, x1 = x[rows, km1], x[rows, k]
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(k > 0, (level - x0) / (x1 - x0), 0.0)
    frac = np.clip(np.nan_to_num(frac), 0.0, 1.0)
    crossing = t[km1] + frac * (t[k] - t[km1])
    return np.where(reached, crossing, np.nan)


def step_metrics(
    t: ArrayLike,
    y: ArrayLike,
    *,
    initial: ArrayLike,
    final: ArrayLike,
    band: float = 0.02,
) -> dict[str, Metric]:
    """Step-response characteristics of a sampled response, for a step up or down.

    The response is normalized as ``x = (y - initial) / (final - initial)``, so that the step
    goes from 0 to 1 whatever its sign; every definition below is written on ``x``.

    Parameters
    ----------
    t : array_like, shape (K,)
        Sample times, s, strictly increasing. The step is taken to start at ``t[0]``.
    y : array_like, shape (K,) or (N, K)
        Response, any unit (below written [y]).
    initial, final : float or array_like of shape (N,)
        Value before the step and commanded final value, [y]. Per run for a batch.
    band : float, optional
        Settling band as a fraction of the step size ``|final - initial|``, in (0, 1).

    Returns
    -------
    dict
        ``rise_time`` : s
            Time from the first crossing of 10 % of the step to the first crossing of 90 %,
            each located by linear interpolation between the two samples around it. NaN if
            90 % is never reached.
        ``settling_time`` : s
            Time, from ``t[0]``, at which ``|y - final|`` last leaves the band
            ``band * |final - initial|`` (strictly greater than it), interpolated linearly
            between the last sample outside the band and the next one. 0 if every sample is
            inside the band; NaN if the last sample is outside (not settled in the record).
        ``overshoot_pct`` : %
            ``100 * max(0, max(x) - 1)``: the largest excursion beyond ``final`` in the
            direction of the step, as a percentage of ``|final - initial|``; >= 0.
        ``peak_time`` : s
            Time, from ``t[0]``, of the sample where ``x`` is largest (the first one on ties).
        ``peak`` : [y]
            Value of ``y`` at that sample.
        ``steady_state_error`` : [y]
            ``final`` minus the mean of the samples of ``y`` in the last 5 % of the record
            (``t >= t[-1] - 0.05 (t[-1] - t[0])``; at least the last sample).

        Each value is a float for 1-D ``y`` and an ``(N,)`` array for a batch. A zero step
        (``final == initial``, or a step so small that ``(y - initial) / (final - initial)``
        overflows) gives NaN for everything but ``steady_state_error``; a run
        with a non-finite sample, ``initial`` or ``final`` gives NaN for everything.

    Raises
    ------
    ValueError
        If ``t`` is not 1-D and strictly increasing, ``y`` does not match it, ``initial`` or
        ``final`` has the wrong shape, or ``band`` is not in (0, 1).

    Notes
    -----
    ``control.step_info`` reports sample times (no interpolation): its rise and settling
    times agree with these to within one sample interval, its overshoot and peak time exactly
    (for ``initial = 0``).
    """
    tt = _check_time(t)
    sig, batched = _check_signals(tt, y=y)
    yy = sig["y"]
    n = yy.shape[0]
    y0 = _check_per_run("initial", initial, n)
    yf = _check_per_run("final", final, n)
    if isinstance(band, bool) or not isinstance(band, int | float | np.integer | np.floating):
        raise ValueError(f"band must be a number in (0, 1), got {band!r}")
    if not 0.0 < float(band) < 1.0:
        raise ValueError(f"band must be in (0, 1), got {band!r}")
    band = float(band)

    bad = _bad_rows(yy) | ~np.isfinite(y0) | ~np.isfinite(yf)
    yy = _clean(yy, bad)
    y0 = np.where(bad, 0.0, y0)
    yf = np.where(bad, 1.0, yf)

    # steady-state error is defined even for a zero step
    tail = tt >= tt[-1] - _STEADY_FRACTION * (tt[-1] - tt[0])
    sse = yf - np.mean(yy[:, tail], axis=-1)

    span = yf - y0
    zero = span == 0.0
    safe_span = np.where(zero, 1.0, span)
    with np.errstate(over="ignore"):
        x = (yy - y0[:, None]) / safe_span[:, None]
    # A step so small against the response that the normalised response overflows, or would
    # in the metrics' own arithmetic (the overshoot in %: a step of 2.2e-308 under a response
    # of 1 gives 4.5e307, finite, and 100× that is not), is no step to double precision: its
    # metrics are a zero step's.
    with np.errstate(invalid="ignore"):
        vanishing = ~zero & ~np.all(np.abs(x) <= _NORMALISED_LIMIT, axis=-1)
    if np.any(vanishing):
        zero = zero | vanishing
        x = np.where(vanishing[:, None], 0.0, x)
    rows = np.arange(n)

    rise = _first_crossing(tt, x, _RISE_HIGH) - _first_crossing(tt, x, _RISE_LOW)

    err = x - 1.0
    outside = np.abs(err) > band
    any_out = np.any(outside, axis=-1)
    last = x.shape[1] - 1 - np.argmax(outside[:, ::-1], axis=-1)
    nxt = np.minimum(last + 1, x.shape[1] - 1)
    e0, e1 = err[rows, last], err[rows, nxt]
    target = np.sign(e0) * band
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = (e0 - target) / (e0 - e1)
    frac = np.clip(np.nan_to_num(frac), 0.0, 1.0)
    settle = tt[last] + frac * (tt[nxt] - tt[last]) - tt[0]
    settle = np.where(last == x.shape[1] - 1, np.nan, settle)
    settle = np.where(any_out, settle, 0.0)

    ipk = np.argmax(x, axis=-1)
    overshoot = 100.0 * np.maximum(0.0, x[rows, ipk] - 1.0)
    peak_time = tt[ipk] - tt[0]
    peak = yy[rows, ipk]

    nan_zero = np.where(zero, np.nan, 0.0)
    return {
        "rise_time": _finish(rise + nan_zero, bad, batched),
        "settling_time": _finish(settle + nan_zero, bad, batched),
        "overshoot_pct": _finish(overshoot + nan_zero, bad, batched),
        "peak_time": _finish(peak_time + nan_zero, bad, batched),
        "peak": _finish(peak + nan_zero, bad, batched),
        "steady_state_error": _finish(sse, bad, batched),
    }


# --------------------------------------------------------------------------------------------
# tracking
# --------------------------------------------------------------------------------------------


def _shift_mse(tt: FArray, y: FArray, y_ref: FArray, tau: float) -> FArray:
    """Time-averaged squared difference of ``y(t)`` and ``y_ref(t - tau)`` on the overlap.

    The overlap is the suffix of samples with ``t - tau >= t[0]``; ``y_ref`` is evaluated at
    ``t - tau`` by linear interpolation.
    """
    k = tt.size
    h = (tt[-1] - tt[0]) / (k - 1)
    start = int(np.searchsorted(tt, tt[0] + tau - 1e-9 * h, side="left"))
    ts = tt[start:] - tau
    idx = np.clip(np.searchsorted(tt, ts, side="right") - 1, 0, k - 2)
    w = np.clip((ts - tt[idx]) / (tt[idx + 1] - tt[idx]), 0.0, 1.0)
    shifted = y_ref[:, idx] * (1.0 - w) + y_ref[:, idx + 1] * w
    d2 = (y[:, start:] - shifted) ** 2
    ts_abs = tt[start:]
    return _trapezoid(d2, ts_abs) / (ts_abs[-1] - ts_abs[0])


#: Elements of one block of the lag search's (runs × shifts × samples) arrays off a uniform
#: grid: a few tens of MB of temporaries whatever the batch (:func:`_shift_costs`).
_LAG_BLOCK_ELEMENTS = 1 << 20


def _shift_costs(tt: FArray, y: FArray, y_ref: FArray, taus: FArray) -> FArray:
    """:func:`_shift_mse` at every shift of ``taus``, ``(N, J)``.

    On a uniform grid (``tt`` equally spaced to 1e-9 of a step, as the recorded runs are)
    with shifts of whole steps (the lag search's grid), the overlap's sum of squares is
    ``Σ y_i² + Σ r_{i-j}² - 2 Σ y_i r_{i-j}``: running sums and one FFT cross-correlation for
    all shifts at once (0.4 ms for 201 shifts of a 3000-sample run, where shifting one at a
    time took 50 ms), less half the end samples (trapezoid rule). Both signals are taken
    relative to the reference's mean first, which leaves each difference as it is and keeps
    the cancellation small: the costs agree with :func:`_shift_mse`'s to about 1e-13 of the
    signals' squared spread. Elsewhere the shifts are taken a block at a time, each as
    :func:`_shift_mse` takes it.
    """
    n, k = y.shape
    h = (tt[-1] - tt[0]) / (k - 1)
    steps = np.diff(tt)
    shift_steps = np.rint(taus / h)
    if np.all(np.abs(steps - h) <= 1e-9 * h) and np.all(np.abs(taus - shift_steps * h) <= 1e-9 * h):
        return _whole_step_costs(tt, y, y_ref, shift_steps.astype(np.intp))
    samples = np.arange(k)
    costs = np.empty((n, taus.size))
    block = max(1, _LAG_BLOCK_ELEMENTS // (n * k))
    for lo in range(0, taus.size, block):
        tau = taus[lo : lo + block]  # (J,)
        start = np.searchsorted(tt, tt[0] + tau - 1e-9 * h, side="left")  # (J,)
        ts = tt[None, :] - tau[:, None]  # (J, K): t - tau at every sample
        idx = np.clip(np.searchsorted(tt, ts, side="right") - 1, 0, k - 2)
        w = np.clip((ts - tt[idx]) / (tt[idx + 1] - tt[idx]), 0.0, 1.0)
        shifted = y_ref[:, idx] * (1.0 - w) + y_ref[:, idx + 1] * w  # (N, J, K)
        d2 = (y[:, None, :] - shifted) ** 2
        # the overlap: the segments from sample `start` on (earlier ones count zero)
        inside = samples[None, :-1] >= start[:, None]  # (J, K - 1)
        segments = np.where(inside, 0.5 * (d2[..., 1:] + d2[..., :-1]) * steps, 0.0)
        costs[:, lo : lo + block] = segments.sum(axis=-1) / (tt[-1] - tt[start])
    return costs


def _whole_step_costs(tt: FArray, y: FArray, y_ref: FArray, shifts: np.ndarray) -> FArray:
    """:func:`_shift_costs` on a uniform grid, for shifts of ``shifts`` whole steps (< K - 1)."""
    n, k = y.shape
    offset = np.mean(y_ref, axis=-1, keepdims=True)
    yc, rc = y - offset, y_ref - offset
    size = 1 << int(np.ceil(np.log2(2 * k)))  # no wrap-around in the circular correlation
    cross = np.fft.irfft(np.fft.rfft(yc, size) * np.conj(np.fft.rfft(rc, size)), size)
    cross = cross[:, shifts]  # Σ_{i ≥ j} y_i r_{i-j}
    y_tail = np.cumsum((yc * yc)[:, ::-1], axis=-1)[:, ::-1]  # Σ_{i ≥ j} y_i²
    r_head = np.cumsum(rc * rc, axis=-1)  # Σ_{m ≤ M} r_m²
    squares = y_tail[:, shifts] + r_head[:, k - 1 - shifts] - 2.0 * cross
    first = yc[:, shifts] - rc[:, :1]  # the overlap's first and last differences
    last = yc[:, -1:] - rc[:, k - 1 - shifts]
    h = (tt[-1] - tt[0]) / (k - 1)
    integral = h * (squares - 0.5 * first**2 - 0.5 * last**2)
    return np.maximum(integral, 0.0) / (tt[-1] - tt[shifts])


def tracking_metrics(
    t: ArrayLike, y: ArrayLike, y_ref: ArrayLike, *, max_lag: float = 2.0
) -> dict[str, Metric]:
    """Tracking error and time lag of a response against its reference.

    Parameters
    ----------
    t : array_like, shape (K,)
        Sample times, s, strictly increasing.
    y, y_ref : array_like, shape (K,) or (N, K)
        Response and reference, same unit [y]. A 1-D reference is shared by a batch.
    max_lag : float, optional
        Largest lag searched, s, >= 0.

    Returns
    -------
    dict
        ``rmse`` : [y]
            Time-weighted root-mean-square of ``e = y - y_ref``:
            ``sqrt(integral(e**2 dt) / (t[-1] - t[0]))`` (trapezoid rule).
        ``max_abs_error`` : [y]
            ``max |e|`` over the samples.
        ``lag`` : s
            The shift ``tau`` in ``[0, max_lag]`` minimizing the RMS of
            ``y(t) - y_ref(t - tau)`` over the overlap ``t - tau >= t[0]`` (``y_ref`` shifted
            by linear interpolation, the RMS time-weighted as for ``rmse``). Found by a grid
            search on ``tau = j h``, ``h = (t[-1] - t[0]) / (K - 1)`` the mean sample spacing,
            ``j = 0 .. floor(max_lag / h)`` (shifts leaving fewer than 2 overlapping samples
            are skipped), refined by the vertex of the parabola through the mean square at
            the best grid point and its two neighbours (no refinement at either end of the
            grid). Positive when ``y`` lags behind ``y_ref``.

        Floats for one run, ``(N,)`` arrays for a batch; NaN for a run with a non-finite
        sample in ``y`` or ``y_ref``.

    Raises
    ------
    ValueError
        If ``t`` is not 1-D and strictly increasing, a signal does not match it, or
        ``max_lag`` is negative or not finite.
    """
    tt = _check_time(t)
    sig, batched = _check_signals(tt, y=y, y_ref=y_ref)
    max_lag = _check_number("max_lag", max_lag)
    if max_lag < 0.0:
        raise ValueError(f"max_lag must be >= 0, got {max_lag!r}")
    bad = _bad_rows(sig["y"], sig["y_ref"])
    yy, rr = _clean(sig["y"], bad), _clean(sig["y_ref"], bad)
    n, k = yy.shape

    e = yy - rr
    rmse = np.sqrt(_trapezoid(e**2, tt) / (tt[-1] - tt[0]))
    max_abs = np.max(np.abs(e), axis=-1)

    h = (tt[-1] - tt[0]) / (k - 1)
    j_max = int(np.floor(max_lag / h + 1e-9))
    # keep at least two overlapping samples
    j_max = min(j_max, int(np.floor((tt[-2] - tt[0]) / h + 1e-9)))
    j_max = max(j_max, 0)
    taus = h * np.arange(j_max + 1)
    cost = _shift_costs(tt, yy, rr, taus)  # (N, J)

    jb = np.argmin(cost, axis=-1)
    rows = np.arange(n)
    interior = (jb > 0) & (jb < j_max)
    jl, jr = np.clip(jb - 1, 0, j_max), np.clip(jb + 1, 0, j_max)
    cl, cm, cr = cost[rows, jl], cost[rows, jb], cost[rows, jr]
    denom = cl - 2.0 * cm + cr
    with np.errstate(divide="ignore", invalid="ignore"):
        delta = np.where(interior & (denom > 0.0), 0.5 * (cl - cr) / denom, 0.0)
    delta = np.clip(np.nan_to_num(delta), -0.5, 0.5)
    lag = np.clip((jb + delta) * h, 0.0, max_lag)

    return {
        "rmse": _finish(rmse, bad, batched),
        "max_abs_error": _finish(max_abs, bad, batched),
        "lag": _finish(lag, bad, batched),
    }


# --------------------------------------------------------------------------------------------
# error integrals and control effort
# --------------------------------------------------------------------------------------------


def error_integrals(t: ArrayLike, e: ArrayLike) -> dict[str, Metric]:
    """Integral error criteria of a sampled error signal (trapezoid rule).

    Parameters
    ----------
    t : array_like, shape (K,)
        Sample times, s, strictly increasing.
    e : array_like, shape (K,) or (N, K)
        Error, any unit [e] (for the altitude loop, ``y - y_ref`` in m).

    Returns
    -------
    dict
        ``iae`` : [e] s
            Integral of absolute error, ``integral |e| dt``.
        ``ise`` : [e]^2 s
            Integral of squared error, ``integral e**2 dt``.
        ``itae`` : [e] s^2
            Integral of time-weighted absolute error, ``integral (t - t[0]) |e| dt``.

        Floats for one run, ``(N,)`` arrays for a batch; NaN for a run with a non-finite
        sample.

    Raises
    ------
    ValueError
        If ``t`` is not 1-D and strictly increasing or ``e`` does not match it.
    """
    tt = _check_time(t)
    sig, batched = _check_signals(tt, e=e)
    bad = _bad_rows(sig["e"])
    ee = _clean(sig["e"], bad)
    ae = np.abs(ee)
    return {
        "iae": _finish(_trapezoid(ae, tt), bad, batched),
        "ise": _finish(_trapezoid(ee**2, tt), bad, batched),
        "itae": _finish(_trapezoid((tt - tt[0]) * ae, tt), bad, batched),
    }


def _check_limits(limits: Sequence[float] | None) -> tuple[float, float] | None:
    """Validate a ``(lower, upper)`` thrust-limit pair."""
    if limits is None:
        return None
    try:
        lo, hi = (float(v) for v in limits)
    except (TypeError, ValueError):
        raise ValueError(f"limits must be None or a pair (lower, upper), got {limits!r}") from None
    if np.isnan(lo) or np.isnan(hi) or lo > hi:
        raise ValueError(
            f"limits must be a pair (lower, upper) with lower <= upper, got {limits!r}"
        )
    return lo, hi


def control_metrics(
    t: ArrayLike,
    u1: ArrayLike,
    *,
    hover_thrust: float,
    limits: Sequence[float] | None = None,
    atol: float = 1e-9,
) -> dict[str, Metric]:
    """Control-effort measures of a sampled total-thrust history U1.

    Parameters
    ----------
    t : array_like, shape (K,)
        Sample times, s, strictly increasing.
    u1 : array_like, shape (K,) or (N, K)
        Total thrust U1, N.
    hover_thrust : float
        Thrust that holds hover, ``m g``, N.
    limits : (float, float) or None, optional
        Lower and upper thrust limits, N (either may be infinite). None: no limits.
    atol : float, optional
        Absolute tolerance, N, within which U1 counts as being at a limit; > 0.

    Returns
    -------
    dict
        ``peak_thrust`` : N
            ``max U1`` over the samples.
        ``control_energy`` : N^2 s
            ``integral (U1 - hover_thrust)**2 dt`` (trapezoid rule).
        ``control_total_variation`` : N
            ``sum |U1[k+1] - U1[k]|``, the chattering measure.
        ``time_at_limit`` : s
            Time during which ``|U1 - lower| <= atol`` or ``|U1 - upper| <= atol``: the
            trapezoid-rule integral of that indicator over the samples (an interval with
            one end at a limit counts half). 0 if ``limits`` is None.

        Floats for one run, ``(N,)`` arrays for a batch; NaN for a run with a non-finite
        sample.

    Raises
    ------
    ValueError
        If ``t`` is not 1-D and strictly increasing, ``u1`` does not match it,
        ``hover_thrust`` is not finite, ``atol`` is not > 0 or ``limits`` is not an ordered
        pair.
    """
    tt = _check_time(t)
    sig, batched = _check_signals(tt, u1=u1)
    hover = _check_number("hover_thrust", hover_thrust)
    atol = _check_number("atol", atol, positive=True)
    lims = _check_limits(limits)
    bad = _bad_rows(sig["u1"])
    uu = _clean(sig["u1"], bad)

    if lims is None:
        at_limit = np.zeros(uu.shape[0])
    else:
        lo, hi = lims
        ind = (np.abs(uu - lo) <= atol) | (np.abs(uu - hi) <= atol)
        at_limit = _trapezoid(ind.astype(float), tt)
    return {
        "peak_thrust": _finish(np.max(uu, axis=-1), bad, batched),
        "control_energy": _finish(_trapezoid((uu - hover) ** 2, tt), bad, batched),
        "control_total_variation": _finish(
            np.sum(np.abs(np.diff(uu, axis=-1)), axis=-1), bad, batched
        ),
        "time_at_limit": _finish(at_limit, bad, batched),
    }


# --------------------------------------------------------------------------------------------
# everything at once
# --------------------------------------------------------------------------------------------


def response_metrics(
    t: ArrayLike,
    y: ArrayLike,
    y_ref: ArrayLike,
    u1: ArrayLike,
    *,
    hover_thrust: float,
    limits: Sequence[float] | None = None,
    kind: str = "step",
    initial: ArrayLike | None = None,
    final: ArrayLike | None = None,
    band: float = 0.02,
    max_lag: float = 2.0,
) -> dict[str, Metric]:
    """All metrics of one run or a batch of runs, as one flat dict.

    Parameters
    ----------
    t : array_like, shape (K,)
        Sample times, s, strictly increasing.
    y, y_ref : array_like, shape (K,) or (N, K)
        Response and reference (for the altitude loop z and z_d, m). The error is
        ``e = y - y_ref``.
    u1 : array_like, shape (K,) or (N, K)
        Total thrust U1, N.
    hover_thrust : float
        Hover thrust ``m g``, N.
    limits : (float, float) or None, optional
        Thrust limits for ``time_at_limit``, N.
    kind : {"step", "tracking"}, optional
        ``"step"`` computes the step metrics with ``initial = y_ref[..., 0]`` and
        ``final = y_ref[..., -1]`` unless given; ``"tracking"`` sets them to NaN.
    initial, final : float or array_like of shape (N,), optional
        Override the step's initial and final values, [y].
    band : float, optional
        Settling band of :func:`step_metrics`.
    max_lag : float, optional
        Largest lag searched by :func:`tracking_metrics`, s.

    Returns
    -------
    dict
        The keys of :data:`RESPONSE_METRIC_KEYS`, with the definitions and units of
        :func:`step_metrics` (rise_time, settling_time, overshoot_pct, steady_state_error,
        peak_time, peak), :func:`error_integrals` of ``e`` (iae, ise, itae),
        :func:`tracking_metrics` (rmse, max_abs_error, lag) and :func:`control_metrics` of
        ``u1`` (peak_thrust, control_energy, control_total_variation, time_at_limit).
        Floats for one run, ``(N,)`` arrays for a batch. A run with any non-finite sample in
        ``y``, ``y_ref`` or ``u1`` gets NaN for every key.

    Raises
    ------
    ValueError
        On any invalid input, including an unknown ``kind``.
    """
    if kind not in ("step", "tracking"):
        raise ValueError(f"kind must be 'step' or 'tracking', got {kind!r}")
    tt = _check_time(t)
    sig, batched = _check_signals(tt, y=y, y_ref=y_ref, u1=u1)
    bad = _bad_rows(sig["y"], sig["y_ref"], sig["u1"])
    # zero the bad runs so that nothing below warns; they are set to NaN at the end
    yy, rr, uu = (_clean(sig[name], bad) for name in ("y", "y_ref", "u1"))
    n = yy.shape[0]

    def one(v: FArray) -> FArray:
        return v if batched else v[0]

    yb, rb, ub = one(yy), one(rr), one(uu)
    out: dict[str, Metric] = {}
    if kind == "step":
        y0 = rr[:, 0] if initial is None else _check_per_run("initial", initial, n)
        yf = rr[:, -1] if final is None else _check_per_run("final", final, n)
        bad = bad | ~np.isfinite(y0) | ~np.isfinite(yf)
        y0, yf = np.where(bad, 0.0, y0), np.where(bad, 1.0, yf)
        out.update(step_metrics(tt, yb, initial=one(y0), final=one(yf), band=band))
    else:
        step_metrics(tt, yb, initial=0.0, final=1.0, band=band)  # validates band only
        nan = np.full(n, np.nan) if batched else float("nan")
        for key in RESPONSE_METRIC_KEYS[:6]:
            out[key] = nan
    out.update(error_integrals(tt, yb - rb))
    out.update(tracking_metrics(tt, yb, rb, max_lag=max_lag))
    out.update(control_metrics(tt, ub, hover_thrust=hover_thrust, limits=limits))
    result = {key: out[key] for key in RESPONSE_METRIC_KEYS}
    for key, value in result.items():
        if batched:
            value = np.array(value, dtype=float)
            value[bad] = np.nan
            result[key] = value
        elif bad[0]:
            result[key] = float("nan")
    return result
