"""numba kernel of the robustness campaigns' runs: the uncertain hover plant under wrappers.

The plant is :class:`~quadanalysis.robustness.plants.UncertainHoverPlant` (per-run mass, thrust
factor, constant force, (1 − cos) gust, optional first-order motor lag state with its closed-form
step); the laws are those of :func:`quadanalysis.compiled.hover._law` (PID with every option, SMC
with every switching function, open loop) and the LQR (:func:`_campaign_law`), one law code and
parameter row per run, so that a
:class:`~quadanalysis.robustness.wrappers.StackedControllers` batch runs as one kernel call;
the wrappers are :class:`~quadanalysis.robustness.wrappers.NoisyMeasurement` (per-run noise on
the measured z and ż) and :class:`~quadanalysis.robustness.wrappers.DelayedOutput` (a FIFO of
the law's outputs, per run).

The measurement noise is not drawn here: the Python side (:func:`quadanalysis.compiled.
run_uncertain`) draws each block of every run's stream with numpy, exactly as the wrapper does,
scales it by σ as the wrapper does, and advances the kernel over the controller samples of that
block only. Every floating-point operation repeats the pure-Python engine's, in the same order
(see :mod:`quadanalysis.compiled.hover`), so both paths give the same numbers.

This module imports numba at import time; :mod:`quadanalysis.compiled` imports it only when a
compiled run is asked for.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from quadanalysis.compiled.cache_guard import drop_stale
from quadanalysis.compiled.hover import (
    _JIT,
    N_LAW_PARAMETERS,
    _law,
    _metric_sample,
    _nan_records,
)
from quadanalysis.compiled.online import N_METRIC_SLOTS, N_PARAMETER_SLOTS, Q_TAIL_START

# The LQR (quadanalysis.controllers.lqr.LQR), a law code beyond those of hover._law; its
# parameter slots.
LAW_LQR = 4
L_K_ERROR, L_K_RATE, L_K_SUM, L_DT, L_MASS, L_G, L_FEEDFORWARD = range(7)
# Plant flag bits (the branches of UncertainHoverPlant.step, decided per batch there too).
F_NOMINAL_FACTOR, F_FORCE, F_GUST, F_LAG = 1, 2, 4, 8
# Per-run plant parameter columns.
C_MASS, C_K_OVER_M, C_FORCE_ACCEL, C_GUST, C_DECAY, C_C1, C_C2, C_H_FREE, C_HH_FREE = range(9)
N_PLANT_COLUMNS = 9


@njit(inline="always", **_JIT)
def _gust_force(t, amplitude, start, period):
    # quadanalysis.robustness.plants.gust_force for one run (0.0·A keeps the sign of zero).
    if t <= start or t >= start + period:
        return 0.0 * amplitude
    return amplitude * (0.5 * (1.0 - math.cos(2.0 * math.pi * (t - start) / period)))


@njit(inline="always", **_JIT)
def _campaign_law(code, par, s0, s1, s2, z, z_dot, z_d, z_d_dot, z_d_ddot):
    """:func:`quadanalysis.compiled.hover._law`, and the LQR (code :data:`LAW_LQR`)."""
    if code == LAW_LQR:
        # LQR.altitude_thrust on the level hover plant (no tilt division); s0: the error sum
        # σ (m·s) that this sample uses, the signal the sum for the next one.
        error = z - z_d
        u = par[L_K_ERROR] * error + par[L_K_RATE] * (z_dot - z_d_dot) + par[L_K_SUM] * s0
        s0 = s0 + par[L_DT] * error
        if par[L_FEEDFORWARD] != 0.0:
            thrust = par[L_MASS] * (par[L_G] - z_d_ddot) + u
        else:
            thrust = par[L_MASS] * par[L_G] + u
        return thrust, s0, s0, s1, s2
    return _law(code, par, s0, s1, s2, z, z_dot, z_d, z_d_dot, z_d_ddot)


@njit(**_JIT)
def uncertain_runs(
    k_start,
    k_stop,
    n_steps,
    h,
    ctrl_ratio,
    rec_ratio,
    rec_step,
    refs,
    g,
    flags,
    gust_start,
    gust_period,
    plant_par,
    codes,
    law_par,
    law_state,
    j_base,
    noisy,
    noise_z,
    noise_z_dot,
    delays,
    fifo,
    fifo_pos,
    x,
    held,
    acc,
    signal,
    diverged,
    divergence_time,
    limited,
    low,
    high,
    limit_tolerance,
    bound,
    single,
    rec_index,
    rec_x,
    rec_u,
    rec_cmd,
    rec_sig,
    metric_on,
    z_fine,
    metric_par,
    met,
):
    """Advance every live run over plant steps k_start <= k < k_stop (k_stop <= n_steps + 1).

    Parameters (in place unless said): ``plant_par`` (N, :data:`N_PLANT_COLUMNS`) per-run plant
    constants as the plant computes them (read only); ``codes`` (N,) and ``law_par`` (N, 11)
    each run's law; ``law_state`` (N, 3); ``noisy`` (N,) whether run i's measurement gets
    ``noise_z[i, j - j_base]`` (m) and ``noise_z_dot[i, j - j_base]`` (m/s) at controller sample
    j (the caller keeps j within the block; one run's block contiguous, read in order);
    ``delays`` (N,) samples of output delay with the FIFO ``fifo`` (N, max delay) and its read
    position ``fifo_pos`` (N,); ``x`` (N, 3) the state (z m, ż m/s, lagged thrust N); the rest
    as :func:`quadanalysis.compiled.hover.hover_runs`.
    """
    half_h2 = 0.5 * h * h
    ctrl_dt = h * ctrl_ratio
    tail_start = metric_par[Q_TAIL_START]
    has_signal = rec_sig.shape[0] > 0
    nominal_factor = (flags & F_NOMINAL_FACTOR) != 0
    has_force = (flags & F_FORCE) != 0
    has_gust = (flags & F_GUST) != 0
    lag = (flags & F_LAG) != 0
    n_states = rec_x.shape[2]
    gust_end = gust_start + gust_period
    for i in range(x.shape[0]):
        if diverged[i]:
            continue
        law = codes[i]
        lp = (
            law_par[i, 0],
            law_par[i, 1],
            law_par[i, 2],
            law_par[i, 3],
            law_par[i, 4],
            law_par[i, 5],
            law_par[i, 6],
            law_par[i, 7],
            law_par[i, 8],
            law_par[i, 9],
            law_par[i, 10],
        )
        m = plant_par[i, C_MASS]
        k_m = plant_par[i, C_K_OVER_M]
        force_accel = plant_par[i, C_FORCE_ACCEL]
        amplitude = plant_par[i, C_GUST]
        decay = plant_par[i, C_DECAY]
        c1 = plant_par[i, C_C1]
        c2 = plant_par[i, C_C2]
        h_free = plant_par[i, C_H_FREE]
        hh_free = plant_par[i, C_HH_FREE]
        is_noisy = noisy[i]
        delay = delays[i]
        position = fifo_pos[i]
        z = x[i, 0]
        z_dot = x[i, 1]
        thrust = x[i, 2]
        u1 = held[i, 0]
        u1_cmd = held[i, 1]
        peak = acc[i, 0]
        variation = acc[i, 1]
        at_limit = acc[i, 2]
        sig = signal[i]
        row = rec_index[i]
        s0 = law_state[i, 0]
        s1 = law_state[i, 1]
        s2 = law_state[i, 2]
        phase_c = k_start % ctrl_ratio
        phase_r = k_start % rec_ratio
        j = k_start // ctrl_ratio
        # The next record's index: a segment may start between two records.
        r = -(-k_start // rec_ratio)
        for k in range(k_start, k_stop):
            t = k * h
            recorded = phase_r == 0
            control = (phase_c == 0 and k < n_steps) or k == 0
            if control or recorded or k == n_steps:
                # The true state decides divergence, as in the engine: the single run on
                # sum(x) (non-finite as soon as a component is), the batch component-wise.
                if single:
                    total = z + z_dot
                    if lag:
                        total = total + thrust
                    finite = math.isfinite(total)
                else:
                    finite = math.isfinite(z) and math.isfinite(z_dot)
                    if lag:
                        finite = finite and math.isfinite(thrust)
                if not (abs(z - refs[j, 0]) <= bound and finite):
                    diverged[i] = True
                    divergence_time[i] = t
                    break
            if control:
                z_measured = z
                z_dot_measured = z_dot
                if is_noisy:
                    z_measured = z + noise_z[i, j - j_base]
                    z_dot_measured = z_dot + noise_z_dot[i, j - j_base]
                previous = u1
                out, sig, s0, s1, s2 = _campaign_law(
                    law,
                    lp,
                    s0,
                    s1,
                    s2,
                    z_measured,
                    z_dot_measured,
                    refs[j, 0],
                    refs[j, 1],
                    refs[j, 2],
                )
                if delay > 0:
                    u1_cmd = fifo[i, position]
                    fifo[i, position] = out
                    position += 1
                    if position == delay:
                        position = 0
                else:
                    u1_cmd = out
                u1 = u1_cmd
                if u1_cmd < low:
                    u1 = low
                elif u1_cmd > high:
                    u1 = high
                if single:
                    if u1 > peak:
                        peak = u1
                elif math.isnan(u1) or math.isnan(peak):
                    peak = math.nan
                elif u1 > peak:
                    peak = u1
                if k > 0:
                    variation += abs(u1 - previous)
                if limited and (u1 - low <= limit_tolerance or high - u1 <= limit_tolerance):
                    at_limit += ctrl_dt
            if recorded:
                if row >= 0:
                    rec_x[row, r, 0] = z
                    rec_x[row, r, 1] = z_dot
                    if n_states == 3:
                        rec_x[row, r, 2] = thrust
                    rec_u[row, r, 0] = u1
                    rec_u[row, r, 1] = 0.0
                    rec_u[row, r, 2] = 0.0
                    rec_u[row, r, 3] = 0.0
                    rec_cmd[row, r] = u1_cmd
                    if has_signal:
                        rec_sig[row, r] = sig
                if metric_on:
                    _metric_sample(
                        met,
                        i,
                        metric_par,
                        r,
                        r * rec_step,
                        (r - 1) * rec_step,
                        z,
                        z_fine[r],
                        u1,
                        r >= tail_start,
                    )
                r += 1
            if k == n_steps:
                break
            # UncertainHoverPlant.step, the same operations in the same order.
            if lag:
                excess = thrust - u1
                z_dot_new = z_dot + h_free - k_m * (u1 * h + excess * c1)
                z_new = z + h * z_dot + hh_free - k_m * (u1 * half_h2 + excess * c2)
                thrust = u1 + excess * decay
            else:
                if nominal_factor:
                    acceleration = g - u1 / m
                else:
                    acceleration = g - k_m * u1
                if has_force:
                    acceleration = acceleration + force_accel
                z_new = z + h * z_dot + half_h2 * acceleration
                z_dot_new = z_dot + h * acceleration
            if has_gust and not (t + h <= gust_start or t >= gust_end):
                f0 = _gust_force(t, amplitude, gust_start, gust_period) / m
                fm = _gust_force(t + 0.5 * h, amplitude, gust_start, gust_period) / m
                f1 = _gust_force(t + h, amplitude, gust_start, gust_period) / m
                z_new = z_new + (h * h / 6.0) * (f0 + 2.0 * fm)
                z_dot_new = z_dot_new + (h / 6.0) * (f0 + 4.0 * fm + f1)
            z = z_new
            z_dot = z_dot_new
            phase_c += 1
            if phase_c == ctrl_ratio:
                phase_c = 0
                j += 1
            phase_r += 1
            if phase_r == rec_ratio:
                phase_r = 0
        if diverged[i] and row >= 0:
            _nan_records(row, r, rec_x, rec_u, rec_cmd, rec_sig, has_signal)
        law_state[i, 0] = s0
        law_state[i, 1] = s1
        law_state[i, 2] = s2
        fifo_pos[i] = position
        x[i, 0] = z
        x[i, 1] = z_dot
        x[i, 2] = thrust
        held[i, 0] = u1
        held[i, 1] = u1_cmd
        acc[i, 0] = peak
        acc[i, 1] = variation
        acc[i, 2] = at_limit
        signal[i] = sig


def warm_up() -> None:
    """Compile (or load from the disk cache) the kernel with the engine's argument types."""
    refs = np.zeros((2, 3))
    refs.setflags(write=False)  # the engine's reference tables are read-only
    uncertain_runs(
        0,
        2,
        1,
        1e-3,
        1,
        1,
        1e-3,
        refs,
        9.81,
        0,
        0.0,
        1.0,
        np.ones((1, N_PLANT_COLUMNS)),
        np.ones(1, dtype=np.int64),
        np.zeros((1, N_LAW_PARAMETERS)),
        np.zeros((1, 3)),
        0,
        np.zeros(1, dtype=np.bool_),
        np.zeros((1, 1)),
        np.zeros((1, 1)),
        np.zeros(1, dtype=np.int64),
        np.zeros((1, 1)),
        np.zeros(1, dtype=np.int64),
        np.zeros((1, 3)),
        np.zeros((1, 2)),
        np.zeros((1, 3)),
        np.zeros(1),
        np.zeros(1, dtype=np.bool_),
        np.zeros(1),
        False,
        -math.inf,
        math.inf,
        1e-9,
        100.0,
        True,
        np.full(1, -1, dtype=np.int64),
        np.zeros((0, 1, 2)),
        np.zeros((0, 1, 4)),
        np.zeros((0, 1)),
        np.zeros((0, 1)),
        False,
        np.zeros(2),
        np.zeros(N_PARAMETER_SLOTS),
        np.zeros((1, N_METRIC_SLOTS)),
    )


class _Part:
    """One law of the batch: its runs, kernel code and parameters, and its wrappers."""

    def __init__(self, law, rows, code, par, signal, noise, delay):
        self.law = law  # the innermost law (PID, SMC, open loop)
        self.rows = rows  # slice of the batch's runs
        self.code = code
        self.par = par
        self.signal = signal  # name of its recorded signal, or None
        self.noise = noise  # its NoisyMeasurement, or None
        self.delay = delay  # its DelayedOutput, or None


def _unwrap(controller, plant, rows):
    """The :class:`_Part` of ``controller`` on runs ``rows``, or None if not covered."""
    from quadanalysis.compiled import _law_spec
    from quadanalysis.controllers.lqr import LQR
    from quadanalysis.robustness.wrappers import DelayedOutput, NoisyMeasurement

    noise = delay = None
    law = controller
    while True:
        # Exactly these classes (a subclass may change the law), each at most once.
        if type(law) is NoisyMeasurement and noise is None:
            noise, law = law, law.inner
        elif type(law) is DelayedOutput and delay is None:
            delay, law = law, law.inner
        else:
            break
    spec = _law_spec(law, plant) if type(law) is not LQR else _lqr_spec(law)
    if spec is None:
        return None
    code, values, _width, signal = spec
    par = np.zeros(N_LAW_PARAMETERS)
    par[: values.size] = values
    return _Part(law, rows, code, par, signal, noise, delay)


def _lqr_spec(law):
    """(code, parameters, state width, signal) of an LQR.

    Level attitude only: on the hover plants φ = θ = 0.0 exactly, where the law skips its tilt
    division whether or not ``tilt_compensation`` is on.
    """
    values = np.array([law._k_error, law._k_rate, law._k_sum, law.sample_time, law._mass,
                       law._g, 1.0 if law.feedforward else 0.0])  # fmt: skip
    return LAW_LQR, values, 3, "integral"


def _parts(controller, plant, n, single):
    from quadanalysis.robustness.wrappers import StackedControllers

    if type(controller) is StackedControllers:
        if single:
            return None
        parts = [_unwrap(law, plant, rows) for law, rows in zip(
            controller.parts, controller.slices, strict=True)]  # fmt: skip
    else:
        parts = [_unwrap(controller, plant, slice(0, n))]
    if any(part is None for part in parts):
        return None
    blocks = {part.noise.block for part in parts if part.noise is not None}
    if len(blocks) > 1:  # the kernel advances one noise block at a time for every run
        return None
    return parts


def _per_run(value, n, single):
    """``value`` as a float array (N,), or None if its shape does not fit the batch."""
    array = np.asarray(value, dtype=float)
    if array.ndim == 0:
        return np.full(n, float(array))
    if single or array.shape != (n,):
        return None
    return array


def _plant_table(plant, n, single, h):
    """(per-run plant constants (N, N_PLANT_COLUMNS), flags), or None if the plant does not fit.

    The constants are the plant's own (the same numpy expressions), so the kernel's step
    repeats its arithmetic exactly.
    """
    lag = plant.motor_lag is not None
    if lag:
        decay, c1, c2 = plant._lag_coefficients(h)
        h_free, hh_free = plant._free_terms(h)
    else:
        decay = c1 = c2 = h_free = hh_free = 0.0
    values = (plant.mass, plant._k_over_m, plant._force_accel, plant.gust_amplitude, decay, c1,
              c2, h_free, hh_free)  # fmt: skip
    table = np.empty((n, N_PLANT_COLUMNS))
    for column, value in enumerate(values):
        array = _per_run(value, n, single)
        if array is None:
            return None
        table[:, column] = array
    flags = (
        (F_NOMINAL_FACTOR if plant._nominal_factor else 0)
        | (F_FORCE if plant.has_force else 0)
        | (F_GUST if plant.has_gust else 0)
        | (F_LAG if lag else 0)
    )
    return table, flags


def _noise_block(parts, index, n, width, single):
    """Block ``index`` of every noisy run's scaled noise: (σ_z n_z, σ_ż n_ż), each (N, width).

    Drawn from each wrapper's own streams and scaled as :class:`NoisyMeasurement` does (the
    same generators in the same order, the same products), so the kernel sees its numbers.
    Transposed from the wrapper's (width, N): the kernel runs one run after the other, and a
    run's samples in a row cost less to read than the copy (measured, ~5 % of a draw).
    """
    noise_z = np.zeros((n, width))
    noise_z_dot = np.zeros((n, width))
    noisy = [part for part in parts if part.noise is not None]
    for part in noisy:
        wrapper = part.noise
        block = wrapper._streams.draw(index)
        columns = wrapper._columns
        if wrapper._own_columns:
            pass
        elif columns.size and np.array_equal(
            columns, np.arange(columns[0], columns[0] + columns.size)
        ):
            block = block[..., columns[0] : columns[0] + columns.size]  # a view, not a copy
        else:
            block = block[..., columns]
        sigma_z, sigma_z_dot = wrapper._sigma
        if single:
            scaled = (sigma_z * block[0, :, :1], sigma_z_dot * block[1, :, :1])
        else:
            scaled = (sigma_z * block[0], sigma_z_dot * block[1])
        noise_z[part.rows] = scaled[0].T
        noise_z_dot[part.rows] = scaled[1].T
        # Leave the wrapper where the pure-Python engine would be after this block.
        wrapper._block_index = index
    return noise_z, noise_z_dot


def run_uncertain(
    *,
    controller,
    plant,
    x0,
    batch_size,
    n_steps,
    plant_step,
    ctrl_ratio,
    rec_ratio,
    record_step,
    references,
    limits,
    bound,
    progress,
    record_rows,
    metric_setup,
):
    """The engine's result dict for an uncertain-hover run (None if the kernel does not cover it).

    Arguments as :func:`quadanalysis.compiled.run_hover`; ``plant`` is an
    :class:`~quadanalysis.robustness.plants.UncertainHoverPlant` and ``controller`` a law of
    :func:`quadanalysis.compiled.law_spec`, possibly wrapped in
    :class:`~quadanalysis.robustness.wrappers.NoisyMeasurement` and/or
    :class:`~quadanalysis.robustness.wrappers.DelayedOutput`, or a
    :class:`~quadanalysis.robustness.wrappers.StackedControllers` of those (batches only).
    """
    from quadanalysis.compiled import _write_back

    single = batch_size is None
    n = 1 if single else batch_size
    n_states = plant.n_states
    if x0.shape[-1] != n_states:
        return None
    table = _plant_table(plant, n, single, plant_step)
    if table is None:
        return None
    plant_par, flags = table
    parts = _parts(controller, plant, n, single)
    if parts is None:
        from quadanalysis.compiled import HELD_MIN_RATIO

        if ctrl_ratio < HELD_MIN_RATIO:
            return None
        return _run_held(
            controller, plant, x0, n, single, n_steps, plant_step, ctrl_ratio, rec_ratio,
            record_step, references, limits, bound, progress, record_rows, metric_setup,
            plant_par, flags,
        )  # fmt: skip
    codes = np.empty(n, dtype=np.int64)
    law_par = np.empty((n, N_LAW_PARAMETERS))
    noisy = np.zeros(n, dtype=np.bool_)
    delays = np.zeros(n, dtype=np.int64)
    for part in parts:
        codes[part.rows] = part.code
        law_par[part.rows] = part.par
        noisy[part.rows] = part.noise is not None
        delays[part.rows] = 0 if part.delay is None else part.delay.delay
    fifo = np.zeros((n, max(1, int(delays.max()))))
    for part in parts:
        if part.delay is not None:
            fifo[part.rows] = part.delay.params.hover_thrust  # the FIFO's initial fill
    fifo_pos = np.zeros(n, dtype=np.int64)

    x = np.zeros((n, 3))
    x[:, :n_states] = np.broadcast_to(x0, (n, n_states))
    from quadanalysis.compiled import KernelRun

    run = KernelRun(n, single, n_steps, rec_ratio, record_rows, metric_setup, limits, n_states)
    held, acc, signal, law_state = run.held, run.acc, run.signal, run.law_state
    diverged, divergence_time, index, rows = run.diverged, run.divergence_time, run.index, run.rows
    n_rec, metric_on, z_fine, q, met = run.n_rec, run.metric_on, run.z_fine, run.q, run.met
    low, high, limit_tolerance = run.low, run.high, run.limit_tolerance
    names = sorted({part.signal for part in parts if part.signal is not None})
    rec_x, rec_u, rec_cmd = run.empty_records(n_states)
    rec_sig = np.empty((rows.size if names else 0, n_rec))
    refs = np.ascontiguousarray(references, dtype=float)

    # Segments of plant steps: one noise block of controller samples each (the noise of a
    # block is drawn just before it, as the wrapper draws it at the block's first sample).
    n_samples = (n_steps - 1) // ctrl_ratio + 1  # samples at k = j·ctrl_ratio < n_steps
    noise_on = bool(noisy.any())
    if noise_on:
        width = next(part.noise.block for part in parts if part.noise is not None)
    elif progress is not None and not single:
        width = max(1, -(-n_samples // 20))
    else:
        width = n_samples
    noise_z = noise_z_dot = np.zeros((n, 1))
    for b in range(-(-n_samples // width)):
        j_base = b * width
        k_start = j_base * ctrl_ratio
        k_stop = (j_base + width) * ctrl_ratio
        if k_stop >= n_steps:
            k_stop = n_steps + 1
        if noise_on:
            noise_z, noise_z_dot = _noise_block(parts, b, n, width, single)
        if progress is not None and not single:
            progress(k_start / n_steps)
        uncertain_runs(
            k_start,
            k_stop,
            n_steps,
            plant_step,
            ctrl_ratio,
            rec_ratio,
            record_step,
            refs,
            float(plant.g),
            flags,
            plant.gust_start,
            plant.gust_period,
            plant_par,
            codes,
            law_par,
            law_state,
            j_base,
            noisy,
            noise_z,
            noise_z_dot,
            delays,
            fifo,
            fifo_pos,
            x,
            held,
            acc,
            signal,
            diverged,
            divergence_time,
            limits is not None,
            low,
            high,
            limit_tolerance,
            bound,
            single,
            index,
            rec_x,
            rec_u,
            rec_cmd,
            rec_sig,
            metric_on,
            z_fine,
            q,
            met,
        )
        if k_stop > n_steps:
            break
    if progress is not None and not single:
        progress(1.0)
    for part in parts:
        if part.code == LAW_LQR:
            state = law_state[part.rows, 0]
            part.law._sum = float(state[0]) if single else state.copy()
        else:
            _write_back(part.law, part.code, law_state[part.rows], signal[part.rows], single)
    signals: dict = {}
    if single:
        if names and not divergence_time[0] == 0.0:
            signals = {names[0]: rec_sig[0]}
    elif len(parts) == 1:
        signals = {names[0]: rec_sig} if names else {}
    else:
        # StackedControllers: each key over the whole batch, NaN on the runs of parts without.
        owner = np.empty(n, dtype=object)
        for part in parts:
            owner[part.rows] = part.signal
        kept_owner = owner[rows]
        for name in names:
            store = np.full((rows.size, n_rec), math.nan)
            mine = kept_owner == name
            store[mine] = rec_sig[mine]
            signals[name] = store
    return run.result(signals)


def _run_held(
    controller, plant, x0, n, single, n_steps, plant_step, ctrl_ratio, rec_ratio, record_step,
    references, limits, bound, progress, record_rows, metric_setup, plant_par, flags,
):  # fmt: skip
    """A law the kernel does not know (the MPC's, wrapped or not) in Python at its samples,
    the plant stepped, recorded and checked by :func:`uncertain_runs` in between (the
    held-law code: the law's output in ``law_state[:, 0]``), as
    :func:`quadanalysis.compiled.run_hover_held` does on the nominal hover plant. The
    wrappers run in Python inside the law, as in the pure-Python engine."""
    from quadanalysis.compiled import KernelRun, run_held
    from quadanalysis.compiled.hover import LAW_HELD

    n_states = plant.n_states
    run = KernelRun(n, single, n_steps, rec_ratio, record_rows, metric_setup, limits, n_states)
    rec_x, rec_u, rec_cmd = run.empty_records(n_states)
    x = np.zeros((n, 3))
    x[:, :n_states] = np.broadcast_to(x0, (n, n_states))
    refs = np.ascontiguousarray(references, dtype=float)
    codes = np.full(n, LAW_HELD, dtype=np.int64)
    law_par = np.zeros((n, N_LAW_PARAMETERS))
    quiet = np.zeros(n, dtype=np.bool_)
    no_noise = np.zeros((n, 1))
    delays = np.zeros(n, dtype=np.int64)
    fifo = np.zeros((n, 1))
    fifo_pos = np.zeros(n, dtype=np.int64)
    no_signal = np.empty((0, run.n_rec))
    g = float(plant.g)

    def advance(k: int, k_next: int) -> None:
        uncertain_runs(
            k, k_next, n_steps, plant_step, ctrl_ratio, rec_ratio, record_step, refs, g, flags,
            plant.gust_start, plant.gust_period, plant_par, codes, law_par, run.law_state,
            k // ctrl_ratio, quiet, no_noise, no_noise, delays, fifo, fifo_pos, x, run.held,
            run.acc, run.signal, run.diverged, run.divergence_time, limits is not None,
            run.low, run.high, run.limit_tolerance, bound, single, run.index, rec_x, rec_u,
            rec_cmd, no_signal, run.metric_on, run.z_fine, run.q, run.met,
        )  # fmt: skip

    return run_held(
        run, controller, x, n_steps, plant_step, ctrl_ratio, record_step, refs, bound,
        progress, advance,
    )  # fmt: skip


# numba does not see a change in the other modules a kernel is compiled from (cache_guard)
drop_stale(__name__, globals())
