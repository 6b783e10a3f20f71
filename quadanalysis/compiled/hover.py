"""numba kernels of the sample-and-hold engine on the hover plant, eq. (18).

This module imports numba at import time; :mod:`quadanalysis.compiled` imports it only when a
compiled run is asked for, so that ``import quadanalysis`` stays free of numba.

Every kernel repeats the floating-point operations of the pure-Python engine
(:mod:`quadanalysis.simulate`) and of the laws in :mod:`quadanalysis.controllers` in the same
order, with no fast-math and numpy's error model (a division by zero gives inf/NaN as numpy
does instead of raising), so that both paths give the same numbers. Runs are independent:
the loop is over runs outside and over plant steps inside, and a run stops at its divergence
(the pure-Python batch freezes it instead; what is recorded is the same).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from quadanalysis.compiled.cache_guard import drop_stale
from quadanalysis.compiled.online import (
    M_AT_LIMIT,
    M_BEST_X,
    M_E0,
    M_E1,
    M_E_PREV,
    M_ENERGY,
    M_IAE,
    M_ISE,
    M_ITAE,
    M_LAST_OUT,
    M_MAX_ABS,
    M_PEAK_TIME,
    M_PEAK_U,
    M_PEAK_Y,
    M_RISE_HIGH,
    M_RISE_LOW,
    M_SPAN,
    M_TAIL_COUNT,
    M_TAIL_SUM,
    M_TV,
    M_U_PREV,
    M_X_PREV,
    M_Y0,
    N_METRIC_SLOTS,
    N_PARAMETER_SLOTS,
    Q_ATOL,
    Q_BAND,
    Q_HIGH,
    Q_HOVER,
    Q_LIMITED,
    Q_LOW,
    Q_RISE_HIGH,
    Q_RISE_LOW,
    Q_TAIL_START,
    Q_YF,
)

# Law codes (see quadanalysis.compiled.law_spec).
LAW_CONSTANT, LAW_PID, LAW_SMC, LAW_HELD = 0, 1, 2, 3  # HELD: U1 given by Python in s0
# PID parameter slots.
P_KP, P_KI, P_KD, P_DT, P_HOVER, P_FILTER, P_TF, P_AW, P_AW_LOW, P_AW_HIGH, P_TT = range(11)
N_LAW_PARAMETERS = 11  # every law's parameter array is padded to this length
# SMC parameter slots.
S_KA, S_KB, S_C, S_SWITCH, S_PHI, S_M, S_G = range(7)
_LANES = 8  # runs advanced side by side
_VECTOR_LANES = 16  # the same for the branch-free laws (vector instructions)
_JIT = {"cache": True, "error_model": "numpy", "nogil": True}


#: Beyond this |x|, tanh(x) is ±1 to double precision (tanh(20) = 1 − 8.5e-18).
_TANH_SATURATES = 20.0


@njit(inline="always", **_JIT)
def _tanh(x):
    """tanh(x) as (e − 1)/(e + 1) with e = exp(2x), absolute error below 1e-15.

    libm's tanh sits on the SMC's critical path: ~40 ns a call where exp takes ~19, twice
    the rest of a 20 s run's step. The absolute error (what the law's Ka·tanh sees) is a
    few ulp of 1 for every x (tests compare with math.tanh); NaN stays NaN.
    """
    if x > _TANH_SATURATES:
        return 1.0
    if x < -_TANH_SATURATES:
        return -1.0
    e = math.exp(2.0 * x)
    return (e - 1.0) / (e + 1.0)


@njit(inline="always", **_JIT)
def _tanh_of_ratio(s, two_over_phi):
    """tanh(s/φ) as :func:`_tanh` with 2/φ given: a product where s/φ and 2·x were a
    division and a product on the SMC's critical path (error below 1e-15 as well)."""
    y = s * two_over_phi
    if y > 2.0 * _TANH_SATURATES:
        return 1.0
    if y < -2.0 * _TANH_SATURATES:
        return -1.0
    e = math.exp(y)
    return (e - 1.0) / (e + 1.0)


@njit(inline="always", **_JIT)
def _pid_law(par, s0, s1, s2, error, error_rate):
    """The PID's (U1 commanded, new integral s0, filtered ė s1, primed flag s2) of one sample,
    for the error e = z - z_d and its rate (both plants' kernels: one law code).

    s0: integral term (N); s1: filtered ė (m/s); s2: 1 once the filter is primed.
    """
    dt = par[P_DT]
    if par[P_FILTER] != 0.0:
        if s2 == 0.0:
            s1 = error_rate
            s2 = 1.0
        weight = dt / (par[P_TF] + dt)
        s1 = s1 + weight * (error_rate - s1)
        error_rate = s1
    integral = s0 + par[P_KI] * dt * error
    hover = par[P_HOVER]
    thrust = hover + par[P_KP] * error + par[P_KD] * error_rate + integral
    mode = par[P_AW]
    if mode != 0.0:
        low = par[P_AW_LOW]
        high = par[P_AW_HIGH]
        if mode == 1.0:
            if (thrust > high and error > 0) or (thrust < low and error < 0):
                integral = s0
            thrust = hover + par[P_KP] * error + par[P_KD] * error_rate + integral
        else:
            saturated = thrust
            if saturated < low:
                saturated = low
            if saturated > high:
                saturated = high
            integral = integral + dt * (saturated - thrust) / par[P_TT]
    return thrust, integral, s1, s2


@njit(inline="always", **_JIT)
def _law(code, par, s0, s1, s2, z, z_dot, z_d, z_d_dot, z_d_ddot):
    """(U1 commanded, recorded signal, new law state s0..s2) of one sample.

    The law state stays in scalars (registers) across the loop: kept in an array, its
    store and reload every step tripled the cost of a step.
    """
    if code == LAW_PID:
        thrust, integral, s1, s2 = _pid_law(par, s0, s1, s2, z - z_d, z_dot - z_d_dot)
        return thrust, integral, integral, s1, s2
    if code == LAW_SMC:
        error = z - z_d
        error_rate = z_dot - z_d_dot
        c = par[S_C]
        s = error_rate + c * error
        switch = par[S_SWITCH]
        if switch == 0.0:
            sw = (1.0 if s > 0.0 else 0.0) - (1.0 if s < 0.0 else 0.0)
        elif switch == 1.0:
            # min(max(s/φ, -1), 1) of the float path, NaN kept as NaN.
            sw = s / par[S_PHI]
            if -1.0 > sw:
                sw = -1.0
            if sw > 1.0:
                sw = 1.0
        else:
            sw = _tanh_of_ratio(s, 2.0 / par[S_PHI])
        # Level attitude on the hover plant: the divisor cos φ cos θ is exactly 1.
        thrust = (par[S_M] / 1.0) * (
            par[S_KB] * s + par[S_KA] * sw + c * error_rate + par[S_G] - z_d_ddot
        )
        return thrust, s, s, s1, s2
    if code == LAW_HELD:
        return s0, 0.0, s0, s1, s2
    return par[0], 0.0, s0, s1, s2


@njit(**_JIT)
def _crossing(met, i, slot, level, k, t, t_prev, x, x0):
    # First sample at or above ``level``, interpolated back to the crossing (metrics.py).
    if x >= level and math.isnan(met[i, slot]):
        if k == 0:
            met[i, slot] = t
        else:
            frac = (level - x0) / (x - x0)
            if math.isnan(frac):
                frac = 0.0
            frac = min(max(frac, 0.0), 1.0)
            met[i, slot] = t_prev + frac * (t - t_prev)


@njit(**_JIT)
def _metric_sample(met, i, qp, k, t, t_prev, y, y_ref, u1, in_tail):
    """Fold record k (time t, s) of run i into its online metrics (see metrics.py)."""
    # Parameters first, into locals: loads from qp after a store to met would have to be
    # repeated (the two arrays might alias), which made a sample cost ~4 plant steps.
    hover = qp[Q_HOVER]
    limited = qp[Q_LIMITED] != 0.0
    atol, low, high = qp[Q_ATOL], qp[Q_LOW], qp[Q_HIGH]
    band, rise_low, rise_high = qp[Q_BAND], qp[Q_RISE_LOW], qp[Q_RISE_HIGH]
    e = y - y_ref
    ae = abs(e)
    if k == 0:
        met[i, M_Y0] = y
        met[i, M_SPAN] = qp[Q_YF] - y
        met[i, M_E_PREV] = e
        met[i, M_U_PREV] = u1
        met[i, M_MAX_ABS] = ae
        met[i, M_PEAK_U] = u1
        met[i, M_LAST_OUT] = -1.0
        met[i, M_BEST_X] = -math.inf
        met[i, M_RISE_LOW] = math.nan
        met[i, M_RISE_HIGH] = math.nan
    else:
        dt_prev = t - t_prev
        e_prev = met[i, M_E_PREV]
        u_prev = met[i, M_U_PREV]
        ae_prev = abs(e_prev)
        iae = met[i, M_IAE] + 0.5 * (ae + ae_prev) * dt_prev
        ise = met[i, M_ISE] + 0.5 * (e * e + e_prev * e_prev) * dt_prev
        # (t - t0)|e| with t0 = 0
        itae = met[i, M_ITAE] + 0.5 * (t * ae + t_prev * ae_prev) * dt_prev
        energy = met[i, M_ENERGY] + (
            0.5 * ((u1 - hover) * (u1 - hover) + (u_prev - hover) * (u_prev - hover)) * dt_prev
        )
        tv = met[i, M_TV] + abs(u1 - u_prev)
        max_abs = met[i, M_MAX_ABS]
        peak_u = met[i, M_PEAK_U]
        at_limit = met[i, M_AT_LIMIT]
        if limited:
            now = 1.0 if (abs(u1 - low) <= atol or abs(u1 - high) <= atol) else 0.0
            before = 1.0 if (abs(u_prev - low) <= atol or abs(u_prev - high) <= atol) else 0.0
            at_limit = at_limit + 0.5 * (now + before) * dt_prev
        met[i, M_IAE] = iae
        met[i, M_ISE] = ise
        met[i, M_ITAE] = itae
        met[i, M_ENERGY] = energy
        met[i, M_TV] = tv
        met[i, M_AT_LIMIT] = at_limit
        if ae > max_abs:
            met[i, M_MAX_ABS] = ae
        if u1 > peak_u:
            met[i, M_PEAK_U] = u1
        met[i, M_E_PREV] = e
        met[i, M_U_PREV] = u1
    span = met[i, M_SPAN]
    if span != 0.0:
        x = (y - met[i, M_Y0]) / span
        x_prev = met[i, M_X_PREV]
        _crossing(met, i, M_RISE_LOW, rise_low, k, t, t_prev, x, x_prev)
        _crossing(met, i, M_RISE_HIGH, rise_high, k, t, t_prev, x, x_prev)
        if x > met[i, M_BEST_X]:
            met[i, M_BEST_X] = x
            met[i, M_PEAK_TIME] = t
            met[i, M_PEAK_Y] = y
        err = x - 1.0
        if k > 0 and met[i, M_LAST_OUT] == k - 1:
            met[i, M_E1] = err
        if abs(err) > band:
            met[i, M_LAST_OUT] = k
            met[i, M_E0] = err
            met[i, M_E1] = err
        met[i, M_X_PREV] = x
    if in_tail:
        met[i, M_TAIL_SUM] += y
        met[i, M_TAIL_COUNT] += 1.0


@njit(**_JIT)
def _hover_range(
    i_start,
    i_stop,
    k_start,
    k_stop,
    n_steps,
    h,
    ctrl_ratio,
    rec_ratio,
    rec_step,
    refs,
    mass,
    g,
    law,
    law_par,
    law_state,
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
    """Runs i_start <= i < i_stop of :func:`hover_runs`."""
    half_h2 = 0.5 * h * h
    ctrl_dt = h * ctrl_ratio
    tail_start = metric_par[Q_TAIL_START]
    has_signal = rec_sig.shape[0] > 0
    # The law's parameters as a tuple of scalars: loop-invariant registers, where loads from
    # an array would be repeated after every record store (possible aliasing).
    lp = (
        law_par[0],
        law_par[1],
        law_par[2],
        law_par[3],
        law_par[4],
        law_par[5],
        law_par[6],
        law_par[7],
        law_par[8],
        law_par[9],
        law_par[10],
    )
    for i in range(i_start, i_stop):
        if diverged[i]:
            continue
        z = x[i, 0]
        z_dot = x[i, 1]
        u1 = held[i, 0]
        u1_cmd = held[i, 1]
        peak = acc[i, 0]
        variation = acc[i, 1]
        at_limit = acc[i, 2]
        sig = signal[i]
        m = mass[i]
        row = rec_index[i]
        s0 = law_state[i, 0]
        s1 = law_state[i, 1]
        s2 = law_state[i, 2]
        # Position in the controller and record periods, kept as counters: an integer
        # division per plant step costs more than the plant step itself.
        phase_c = k_start % ctrl_ratio
        phase_r = k_start % rec_ratio
        j = k_start // ctrl_ratio
        r = k_start // rec_ratio
        for k in range(k_start, k_stop):
            t = k * h
            recorded = phase_r == 0
            if (phase_c == 0 and k < n_steps) or k == 0:
                if single:
                    finite = math.isfinite(z + z_dot)
                else:
                    finite = math.isfinite(z) and math.isfinite(z_dot)
                if not (abs(z - refs[j, 0]) <= bound and finite):
                    diverged[i] = True
                    divergence_time[i] = t
                    break
                previous = u1
                u1_cmd, sig, s0, s1, s2 = _law(
                    law, lp, s0, s1, s2, z, z_dot, refs[j, 0], refs[j, 1], refs[j, 2]
                )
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
            elif recorded or k == n_steps:
                if single:
                    finite = math.isfinite(z + z_dot)
                else:
                    finite = math.isfinite(z) and math.isfinite(z_dot)
                if not (abs(z - refs[j, 0]) <= bound and finite):
                    diverged[i] = True
                    divergence_time[i] = t
                    break
            if recorded:
                if row >= 0:
                    rec_x[row, r, 0] = z
                    rec_x[row, r, 1] = z_dot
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
            acceleration = g - u1 / m
            z, z_dot = z + h * z_dot + half_h2 * acceleration, z_dot + h * acceleration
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
        x[i, 0] = z
        x[i, 1] = z_dot
        held[i, 0] = u1
        held[i, 1] = u1_cmd
        acc[i, 0] = peak
        acc[i, 1] = variation
        acc[i, 2] = at_limit
        signal[i] = sig


@njit(**_JIT)
def _smc_tanh_range(
    k_start,
    k_stop,
    n_steps,
    h,
    rec_ratio,
    rec_step,
    refs,
    mass,
    g,
    law_par,
    law_state,
    x,
    held,
    acc,
    signal,
    diverged,
    divergence_time,
    bound,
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
    """The single run of :func:`hover_runs` for the SMC with tanh sampled every plant step
    without thrust limits (the paper's SMC runs), with a shorter chain of dependent operations
    from one step's state to the next than :func:`_hover_range`'s.

    There a step waits on s → tanh(s/φ) = (e − 1)/(e + 1), e = exp(2s/φ) (a division) → U1
    (four additions, a product) → U1/m (a second division) → the state. Here, with
    k1 = m̂/m and k2 = k1·Ka (m̂ the law's nominal mass), the same acceleration is taken as

        a = g − k1·R − k2·tanh = (g − k1·R − k2) + 2·k2/(e + 1),

    R the law's other terms (Kb·s + c·ė + g − z̈_d, computed while exp runs): one division
    and one addition after exp. U1 is written as the law writes it, for the records. Same
    law and plant, rounded otherwise: the runs stay within 1e-12 of the Python path (a
    boundary layer of 0.01 m/s, a gain 2/φ of 200, uses a third of that; tests). The next
    step's s stays that of the updated state: taken from the state before the update it
    would skip the rounding of z that the Python path has, which 2/φ amplifies beyond 1e-12.
    """
    i = 0
    if diverged[i]:
        return
    ka, kb, c = law_par[S_KA], law_par[S_KB], law_par[S_C]
    two_over_phi = 2.0 / law_par[S_PHI]
    scale = law_par[S_M] / 1.0  # the law's m̂ / (cos φ cos θ = 1 on the level hover plant)
    g_nominal = law_par[S_G]
    half_h2 = 0.5 * h * h
    tail_start = metric_par[Q_TAIL_START]
    has_signal = rec_sig.shape[0] > 0
    m = mass[i]
    k1 = scale / m
    k2 = k1 * ka
    saturation = 2.0 * _TANH_SATURATES
    z = x[i, 0]
    z_dot = x[i, 1]
    u1 = held[i, 0]
    u1_cmd = held[i, 1]
    peak = acc[i, 0]
    variation = acc[i, 1]
    sig = signal[i]
    s0 = law_state[i, 0]
    row = rec_index[i]
    phase_r = k_start % rec_ratio
    r = k_start // rec_ratio
    for k in range(k_start, k_stop):
        t = k * h
        recorded = phase_r == 0
        control = k < n_steps or k == 0
        if control or recorded or k == n_steps:
            if not (abs(z - refs[k, 0]) <= bound and math.isfinite(z + z_dot)):
                diverged[i] = True
                divergence_time[i] = t
                break
        acceleration = 0.0
        if control:
            previous = u1
            z_d_ddot = refs[k, 2]
            error = z - refs[k, 0]
            error_rate = z_dot - refs[k, 1]
            s = error_rate + c * error
            y = s * two_over_phi  # as _tanh_of_ratio
            rest = kb * s + c * error_rate + g_nominal - z_d_ddot
            if y > saturation:
                sw = 1.0
                acceleration = g - k1 * rest - k2
            elif y < -saturation:
                sw = -1.0
                acceleration = g - k1 * rest + k2
            else:
                e = math.exp(y)
                sw = (e - 1.0) / (e + 1.0)
                acceleration = (g - k1 * rest - k2) + (2.0 * k2) / (e + 1.0)
            # U1 as the law writes it (the record; the acceleration above is its effect)
            u1_cmd = scale * (kb * s + ka * sw + c * error_rate + g_nominal - z_d_ddot)
            u1 = u1_cmd
            if u1 > peak:
                peak = u1
            if k > 0:
                variation += abs(u1 - previous)
            sig = s
            s0 = s
        if recorded:
            # The record block is written out in each kernel, as in hover_runs: a shared
            # inline helper for it made this kernel twice as slow (0.72 -> 1.43 ms a run).
            if row >= 0:
                rec_x[row, r, 0] = z
                rec_x[row, r, 1] = z_dot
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
        z, z_dot = z + h * z_dot + half_h2 * acceleration, z_dot + h * acceleration
        phase_r += 1
        if phase_r == rec_ratio:
            phase_r = 0
    if diverged[i] and row >= 0:
        _nan_records(row, r, rec_x, rec_u, rec_cmd, rec_sig, has_signal)
    law_state[i, 0] = s0
    x[i, 0] = z
    x[i, 1] = z_dot
    held[i, 0] = u1
    held[i, 1] = u1_cmd
    acc[i, 0] = peak
    acc[i, 1] = variation
    signal[i] = sig


@njit(**_JIT)
def _nan_records(row, r, rec_x, rec_u, rec_cmd, rec_sig, has_signal):
    # Records from a divergence on are NaN (the arrays arrive uninitialised); every kernel's
    # state width (2 hover, 3 with a motor lag, 12 for the 6-DOF plant).
    for q in range(r, rec_x.shape[1]):
        for c in range(rec_x.shape[2]):
            rec_x[row, q, c] = math.nan
        for c in range(rec_u.shape[2]):
            rec_u[row, q, c] = math.nan
        rec_cmd[row, q] = math.nan
        if has_signal:
            rec_sig[row, q] = math.nan


@njit(**_JIT)
def _hover_lockstep(
    i_start,
    i_stop,
    k_start,
    k_stop,
    n_steps,
    h,
    ctrl_ratio,
    rec_ratio,
    rec_step,
    refs,
    mass,
    g,
    law,
    law_par,
    law_state,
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
    """Runs i_start <= i < i_stop of :func:`hover_runs`, advanced together step by step.

    One run's step is a chain of dependent operations (error, law, division by the mass,
    update), so a lone run waits on latency; a few runs side by side fill the pipeline, about
    twice the throughput. Each run still sees exactly the operations of :func:`_hover_range`.
    Batches only (``single`` is False).
    """
    half_h2 = 0.5 * h * h
    ctrl_dt = h * ctrl_ratio
    tail_start = metric_par[Q_TAIL_START]
    has_signal = rec_sig.shape[0] > 0
    lp = (
        law_par[0],
        law_par[1],
        law_par[2],
        law_par[3],
        law_par[4],
        law_par[5],
        law_par[6],
        law_par[7],
        law_par[8],
        law_par[9],
        law_par[10],
    )
    phase_c = k_start % ctrl_ratio
    phase_r = k_start % rec_ratio
    j = k_start // ctrl_ratio
    r = k_start // rec_ratio
    for k in range(k_start, k_stop):
        t = k * h
        recorded = phase_r == 0
        control = (phase_c == 0 and k < n_steps) or k == 0
        check = control or recorded or k == n_steps
        # Loop-invariant over the runs: loaded once (the compiler cannot prove that the
        # record stores below leave them alone).
        z_d = refs[j, 0]
        z_d_dot = refs[j, 1]
        z_d_ddot = refs[j, 2]
        for i in range(i_start, i_stop):
            if diverged[i]:
                continue
            z = x[i, 0]
            z_dot = x[i, 1]
            row = rec_index[i]
            if check and not (abs(z - z_d) <= bound and math.isfinite(z) and math.isfinite(z_dot)):
                diverged[i] = True
                divergence_time[i] = t
                if row >= 0:
                    _nan_records(row, r, rec_x, rec_u, rec_cmd, rec_sig, has_signal)
                continue
            if control:
                previous = held[i, 0]
                u1_cmd, sig, s0, s1, s2 = _law(
                    law,
                    lp,
                    law_state[i, 0],
                    law_state[i, 1],
                    law_state[i, 2],
                    z,
                    z_dot,
                    z_d,
                    z_d_dot,
                    z_d_ddot,
                )
                law_state[i, 0] = s0
                law_state[i, 1] = s1
                law_state[i, 2] = s2
                u1 = u1_cmd
                if u1_cmd < low:
                    u1 = low
                elif u1_cmd > high:
                    u1 = high
                peak = acc[i, 0]
                if math.isnan(u1) or math.isnan(peak):
                    acc[i, 0] = math.nan
                elif u1 > peak:
                    acc[i, 0] = u1
                if k > 0:
                    acc[i, 1] += abs(u1 - previous)
                if limited and (u1 - low <= limit_tolerance or high - u1 <= limit_tolerance):
                    acc[i, 2] += ctrl_dt
                held[i, 0] = u1
                held[i, 1] = u1_cmd
                signal[i] = sig
            else:
                u1 = held[i, 0]
            if recorded and row >= 0:
                rec_x[row, r, 0] = z
                rec_x[row, r, 1] = z_dot
                rec_u[row, r, 0] = u1
                rec_u[row, r, 1] = 0.0
                rec_u[row, r, 2] = 0.0
                rec_u[row, r, 3] = 0.0
                rec_cmd[row, r] = held[i, 1]
                if has_signal:
                    rec_sig[row, r] = signal[i]
            if recorded and metric_on:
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
            if k < n_steps:
                acceleration = g - u1 / mass[i]
                x[i, 0] = z + h * z_dot + half_h2 * acceleration
                x[i, 1] = z_dot + h * acceleration
        if recorded:
            r += 1
        if k == n_steps:
            break
        phase_c += 1
        if phase_c == ctrl_ratio:
            phase_c = 0
            j += 1
        phase_r += 1
        if phase_r == rec_ratio:
            phase_r = 0


@njit(**_JIT)
def _hover_vector(
    i_start,
    i_stop,
    k_start,
    k_stop,
    n_steps,
    h,
    ctrl_ratio,
    rec_ratio,
    rec_step,
    refs,
    mass,
    g,
    law,
    law_par,
    law_state,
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
    """:func:`_hover_lockstep` for the laws without branches per run (the paper's PID, the
    SMC, a held or constant U1): each run's state in small contiguous arrays and every step
    written without a branch on the run, so that the compiler can put several runs in one
    vector instruction. The same operations per run as :func:`_hover_range`; a run that
    diverges is handled apart and then carried along masked."""
    n = i_stop - i_start
    z = np.empty(n)
    z_dot = np.empty(n)
    s0 = np.empty(n)
    u1 = np.empty(n)
    u1_cmd = np.empty(n)
    sig = np.empty(n)
    peak = np.empty(n)
    variation = np.empty(n)
    at_limit = np.empty(n)
    m = np.empty(n)
    live = np.empty(n, dtype=np.bool_)
    for l in range(n):
        i = i_start + l
        z[l] = x[i, 0]
        z_dot[l] = x[i, 1]
        s0[l] = law_state[i, 0]
        u1[l] = held[i, 0]
        u1_cmd[l] = held[i, 1]
        sig[l] = signal[i]
        peak[l] = acc[i, 0]
        variation[l] = acc[i, 1]
        at_limit[l] = acc[i, 2]
        m[l] = mass[i]
        live[l] = not diverged[i]
    half_h2 = 0.5 * h * h
    ctrl_dt = h * ctrl_ratio
    tail_start = metric_par[Q_TAIL_START]
    has_signal = rec_sig.shape[0] > 0
    kp, ki, kd, dt, hover = law_par[P_KP], law_par[P_KI], law_par[P_KD], law_par[P_DT], law_par[4]
    ka, kb, c, switch, phi = law_par[S_KA], law_par[S_KB], law_par[S_C], law_par[3], law_par[4]
    two_over_phi = 2.0 / phi
    m_nominal, g_nominal, constant = law_par[S_M], law_par[S_G], law_par[0]
    phase_c = k_start % ctrl_ratio
    phase_r = k_start % rec_ratio
    j = k_start // ctrl_ratio
    r = k_start // rec_ratio
    for k in range(k_start, k_stop):
        t = k * h
        recorded = phase_r == 0
        control = (phase_c == 0 and k < n_steps) or k == 0
        z_d = refs[j, 0]
        z_d_dot = refs[j, 1]
        z_d_ddot = refs[j, 2]
        if control or recorded or k == n_steps:
            fail = False
            for l in range(n):
                ok = (abs(z[l] - z_d) <= bound) & (z[l] - z[l] == 0.0)
                fail |= live[l] & ~(ok & (z_dot[l] - z_dot[l] == 0.0))
            if fail:  # rare: mark the runs, NaN their records, carry them along masked
                for l in range(n):
                    zl, zdl = z[l], z_dot[l]
                    bad = not (abs(zl - z_d) <= bound and math.isfinite(zl) and math.isfinite(zdl))
                    if live[l] and bad:
                        live[l] = False
                        i = i_start + l
                        diverged[i] = True
                        divergence_time[i] = t
                        if rec_index[i] >= 0:
                            _nan_records(
                                rec_index[i], r, rec_x, rec_u, rec_cmd, rec_sig, has_signal
                            )
        if control:
            if law == LAW_PID:
                ki_dt = ki * dt
                for l in range(n):
                    error = z[l] - z_d
                    integral = s0[l] + ki_dt * error
                    s0[l] = integral
                    u1_cmd[l] = hover + kp * error + kd * (z_dot[l] - z_d_dot) + integral
                    sig[l] = integral
            elif law == LAW_SMC:
                for l in range(n):
                    error = z[l] - z_d
                    error_rate = z_dot[l] - z_d_dot
                    s = error_rate + c * error
                    if switch == 0.0:
                        sw = (1.0 if s > 0.0 else 0.0) - (1.0 if s < 0.0 else 0.0)
                    elif switch == 1.0:
                        sw = s / phi
                        sw = -1.0 if -1.0 > sw else sw
                        sw = 1.0 if sw > 1.0 else sw
                    else:
                        sw = _tanh_of_ratio(s, two_over_phi)
                    u1_cmd[l] = (m_nominal / 1.0) * (
                        kb * s + ka * sw + c * error_rate + g_nominal - z_d_ddot
                    )
                    s0[l] = s
                    sig[l] = s
            elif law == LAW_HELD:
                for l in range(n):
                    u1_cmd[l] = s0[l]
                    sig[l] = 0.0
            else:
                for l in range(n):
                    u1_cmd[l] = constant
                    sig[l] = 0.0
            first = k == 0
            for l in range(n):
                command = u1_cmd[l]
                applied = low if command < low else (high if command > high else command)
                alive = live[l]
                p = peak[l]
                new_peak = (
                    math.nan if (applied != applied) | (p != p) else (applied if applied > p else p)
                )
                peak[l] = new_peak if alive else p
                step_variation = 0.0 if first else abs(applied - u1[l])
                variation[l] = variation[l] + step_variation if alive else variation[l]
                hit = (applied - low <= limit_tolerance) | (high - applied <= limit_tolerance)
                at_limit[l] = at_limit[l] + ctrl_dt if (alive & limited & hit) else at_limit[l]
                u1[l] = applied
        if recorded:
            for l in range(n):
                if live[l]:
                    i = i_start + l
                    row = rec_index[i]
                    if row >= 0:
                        rec_x[row, r, 0] = z[l]
                        rec_x[row, r, 1] = z_dot[l]
                        rec_u[row, r, 0] = u1[l]
                        rec_u[row, r, 1] = 0.0
                        rec_u[row, r, 2] = 0.0
                        rec_u[row, r, 3] = 0.0
                        rec_cmd[row, r] = u1_cmd[l]
                        if has_signal:
                            rec_sig[row, r] = sig[l]
                    if metric_on:
                        _metric_sample(
                            met,
                            i,
                            metric_par,
                            r,
                            r * rec_step,
                            (r - 1) * rec_step,
                            z[l],
                            z_fine[r],
                            u1[l],
                            r >= tail_start,
                        )
            r += 1
        if k == n_steps:
            break
        for l in range(n):
            acceleration = g - u1[l] / m[l]
            z_new = z[l] + h * z_dot[l] + half_h2 * acceleration
            z_dot[l] = z_dot[l] + h * acceleration
            z[l] = z_new
        phase_c += 1
        if phase_c == ctrl_ratio:
            phase_c = 0
            j += 1
        phase_r += 1
        if phase_r == rec_ratio:
            phase_r = 0
    for l in range(n):
        i = i_start + l
        # A diverged run's figures were frozen at its divergence (masked above); its state
        # is never read again.
        acc[i, 0] = peak[l]
        acc[i, 1] = variation[l]
        acc[i, 2] = at_limit[l]
        if not diverged[i]:
            x[i, 0] = z[l]
            x[i, 1] = z_dot[l]
            law_state[i, 0] = s0[l]
            held[i, 0] = u1[l]
            held[i, 1] = u1_cmd[l]
            signal[i] = sig[l]


@njit(**_JIT)
def _vector_law(law, law_par):
    # The laws _hover_vector covers: all but the PID with a filter or an anti-windup.
    if law == LAW_PID:
        return law_par[P_FILTER] == 0.0 and law_par[P_AW] == 0.0
    return True


@njit(**_JIT)
def _single_run(
    k_start,
    k_stop,
    n_steps,
    h,
    ctrl_ratio,
    rec_ratio,
    rec_step,
    refs,
    mass,
    g,
    law,
    law_par,
    law_state,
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
    """The single run of :func:`hover_runs` (and :func:`hover_single`): the SMC-tanh kernel
    where it applies, else :func:`_hover_range`. Apart so that hover_single links the
    single-run kernels only, not the batch ones (whose code compiling hover_single would
    otherwise optimise again: +10 s on an empty cache)."""
    if law == LAW_SMC and law_par[S_SWITCH] == 2.0 and ctrl_ratio == 1 and not limited:
        _smc_tanh_range(
            k_start,
            k_stop,
            n_steps,
            h,
            rec_ratio,
            rec_step,
            refs,
            mass,
            g,
            law_par,
            law_state,
            x,
            held,
            acc,
            signal,
            diverged,
            divergence_time,
            bound,
            rec_index,
            rec_x,
            rec_u,
            rec_cmd,
            rec_sig,
            metric_on,
            z_fine,
            metric_par,
            met,
        )
        return
    _hover_range(
        0,
        x.shape[0],
        k_start,
        k_stop,
        n_steps,
        h,
        ctrl_ratio,
        rec_ratio,
        rec_step,
        refs,
        mass,
        g,
        law,
        law_par,
        law_state,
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
        True,
        rec_index,
        rec_x,
        rec_u,
        rec_cmd,
        rec_sig,
        metric_on,
        z_fine,
        metric_par,
        met,
    )


@njit(**_JIT)
def hover_runs(
    k_start,
    k_stop,
    n_steps,
    h,
    ctrl_ratio,
    rec_ratio,
    rec_step,
    refs,
    mass,
    g,
    law,
    law_par,
    law_state,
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

    Arrays are updated in place: ``x`` (N, 2) the state, ``held`` (N, 2) the held U1 and the
    commanded U1, ``acc`` (N, 3) peak thrust, total variation and time at a limit, ``signal``
    (N,) the law's recorded signal, ``law_state`` (N, 3), ``diverged``/``divergence_time``;
    records go to row ``rec_index[i]`` (-1: not kept) of ``rec_*``; online metrics to ``met``.
    """
    if single:
        _single_run(
            k_start,
            k_stop,
            n_steps,
            h,
            ctrl_ratio,
            rec_ratio,
            rec_step,
            refs,
            mass,
            g,
            law,
            law_par,
            law_state,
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
            rec_index,
            rec_x,
            rec_u,
            rec_cmd,
            rec_sig,
            metric_on,
            z_fine,
            metric_par,
            met,
        )
        return
    n_runs = x.shape[0]
    vector = _vector_law(law, law_par)
    lanes = _VECTOR_LANES if vector else _LANES
    for start in range(0, n_runs, lanes):
        if vector:
            _hover_vector(
                start,
                min(start + lanes, n_runs),
                k_start,
                k_stop,
                n_steps,
                h,
                ctrl_ratio,
                rec_ratio,
                rec_step,
                refs,
                mass,
                g,
                law,
                law_par,
                law_state,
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
            )
        else:
            _hover_lockstep(
                start,
                min(start + lanes, n_runs),
                k_start,
                k_stop,
                n_steps,
                h,
                ctrl_ratio,
                rec_ratio,
                rec_step,
                refs,
                mass,
                g,
                law,
                law_par,
                law_state,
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
            )


# Slots of the single-run setup array of :func:`hover_single`: what the run is (inputs), then
# what the kernel writes back (outputs). Integers (step counts, law code, flags) are stored as
# floats, exact below 2**53.
(
    H_N_STEPS,
    H_STEP,
    H_CTRL_RATIO,
    H_REC_RATIO,
    H_REC_STEP,
    H_MASS,
    H_G,
    H_LAW,
    H_LIMITED,
    H_LOW,
    H_HIGH,
    H_TOLERANCE,
    H_BOUND,
    H_SIGNAL,
    H_Z0,
    H_Z_DOT0,
) = range(16)
H_PAR = 16  # the law's N_LAW_PARAMETERS parameters
H_X = H_PAR + N_LAW_PARAMETERS  # out: final z (m), ż (m/s)
H_HELD = H_X + 2  # out: held U1 and commanded U1 (N)
H_ACC = H_HELD + 2  # out: peak thrust (N), total variation (N), time at a limit (s)
H_SIGNAL_OUT = H_ACC + 3  # out: the law's last recorded signal
H_LAW_STATE = H_SIGNAL_OUT + 1  # out: the law state s0..s2
H_DIVERGED = H_LAW_STATE + 3  # out: 1.0 if the run diverged
H_DIVERGENCE_TIME = H_DIVERGED + 1  # out: s, NaN if it did not
N_SINGLE_SLOTS = H_DIVERGENCE_TIME + 1


@njit(**_JIT)
def hover_single(setup, refs, block):
    """One run of :func:`hover_runs` from three arrays (no online metrics).

    A compiled call's cost grows with its arguments (numba types and unboxes each one):
    hover_runs' 34 took a twentieth of a 20 s run. Here ``setup`` (N_SINGLE_SLOTS floats,
    slots ``H_*``) holds the scalars and receives the final state, accumulators and law
    state; ``block`` holds the records as :func:`quadanalysis.compiled._record_arrays` lays
    them out (state (K, 2), inputs (K, 4), command (K), then the signal (K) when
    ``setup[H_SIGNAL]`` is 1); ``refs`` is (z_d, ż_d, z̈_d) at the controller samples. The
    run itself is :func:`hover_runs`' (:func:`_single_run`: the same ranges and operations).
    """
    n_steps = int(setup[H_N_STEPS])
    h = setup[H_STEP]
    ctrl_ratio = int(setup[H_CTRL_RATIO])
    rec_ratio = int(setup[H_REC_RATIO])
    rec_step = setup[H_REC_STEP]
    law = int(setup[H_LAW])
    limited = setup[H_LIMITED] != 0.0
    has_signal = setup[H_SIGNAL] != 0.0
    n_rec = n_steps // rec_ratio + 1
    rec_x = block[: 2 * n_rec].reshape((1, n_rec, 2))
    rec_u = block[2 * n_rec : 6 * n_rec].reshape((1, n_rec, 4))
    rec_cmd = block[6 * n_rec : 7 * n_rec].reshape((1, n_rec))
    rec_sig = block[7 * n_rec : (8 if has_signal else 7) * n_rec].reshape(
        (1 if has_signal else 0, n_rec)
    )
    law_par = setup[H_PAR : H_PAR + N_LAW_PARAMETERS]
    # the per-run arrays of hover_runs as views of setup (written back in place), but for
    # those of another type
    x = setup[H_X : H_X + 2].reshape((1, 2))
    x[0, 0] = setup[H_Z0]
    x[0, 1] = setup[H_Z_DOT0]
    held = setup[H_HELD : H_HELD + 2].reshape((1, 2))
    held[0, 0] = 0.0
    held[0, 1] = math.nan
    acc = setup[H_ACC : H_ACC + 3].reshape((1, 3))
    acc[0, 0] = -math.inf
    acc[0, 1] = 0.0
    acc[0, 2] = 0.0
    signal = setup[H_SIGNAL_OUT : H_SIGNAL_OUT + 1]
    signal[0] = 0.0
    law_state = setup[H_LAW_STATE : H_LAW_STATE + 3].reshape((1, 3))
    law_state[0, 0] = 0.0
    law_state[0, 1] = 0.0
    law_state[0, 2] = 0.0
    diverged = np.zeros(1, dtype=np.bool_)
    divergence_time = setup[H_DIVERGENCE_TIME : H_DIVERGENCE_TIME + 1]
    divergence_time[0] = math.nan
    rec_index = np.zeros(1, dtype=np.int64)
    z_fine = np.zeros(1)
    metric_par = np.zeros(N_PARAMETER_SLOTS)
    met = np.zeros((1, N_METRIC_SLOTS))
    _single_run(
        0,
        n_steps + 1,
        n_steps,
        h,
        ctrl_ratio,
        rec_ratio,
        rec_step,
        refs,
        setup[H_MASS : H_MASS + 1],
        setup[H_G],
        law,
        law_par,
        law_state,
        x,
        held,
        acc,
        signal,
        diverged,
        divergence_time,
        limited,
        setup[H_LOW],
        setup[H_HIGH],
        setup[H_TOLERANCE],
        setup[H_BOUND],
        rec_index,
        rec_x,
        rec_u,
        rec_cmd,
        rec_sig,
        False,
        z_fine,
        metric_par,
        met,
    )
    setup[H_DIVERGED] = 1.0 if diverged[0] else 0.0


@njit(parallel=True, **_JIT)
def hover_runs_parallel(
    k_start,
    k_stop,
    n_steps,
    h,
    ctrl_ratio,
    rec_ratio,
    rec_step,
    refs,
    mass,
    g,
    law,
    law_par,
    law_state,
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
    """:func:`hover_runs` with the runs shared among threads (runs are independent, so the
    result does not depend on the number of threads)."""
    n_runs = x.shape[0]
    vector = _vector_law(law, law_par)
    lanes = _VECTOR_LANES if vector else _LANES
    n_blocks = (n_runs + lanes - 1) // lanes
    for b in prange(n_blocks):
        start = b * lanes
        stop = min(start + lanes, n_runs)
        if vector:
            _hover_vector(
                start,
                stop,
                k_start,
                k_stop,
                n_steps,
                h,
                ctrl_ratio,
                rec_ratio,
                rec_step,
                refs,
                mass,
                g,
                law,
                law_par,
                law_state,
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
            )
            continue
        _hover_lockstep(
            start,
            stop,
            k_start,
            k_stop,
            n_steps,
            h,
            ctrl_ratio,
            rec_ratio,
            rec_step,
            refs,
            mass,
            g,
            law,
            law_par,
            law_state,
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
        )


def warm_up() -> None:
    """Compile (or load from the cache) every kernel with the argument types the engine uses.

    The threaded kernel too: compiling it (some 10 s) inside the first big batch of a
    process would land in that batch's time; loading it from the cache costs ~0.1 s.
    """
    empty3 = np.zeros((0, 1, 2))
    refs = np.zeros((2, 3))
    refs.setflags(write=False)  # the engine's reference tables are read-only
    for kernel in (hover_runs,):
        kernel(
            0,
            2,
            1,
            1e-3,
            1,
            1,
            1e-3,
            refs,
            np.ones(1),
            9.81,
            1,
            np.zeros(N_LAW_PARAMETERS),
            np.zeros((1, 3)),
            np.zeros((1, 2)),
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
            empty3,
            np.zeros((0, 1, 4)),
            np.zeros((0, 1)),
            np.zeros((0, 1)),
            False,
            np.zeros(2),
            np.zeros(N_PARAMETER_SLOTS),
            np.zeros((1, N_METRIC_SLOTS)),
        )
    setup = np.zeros(N_SINGLE_SLOTS)
    setup[[H_N_STEPS, H_STEP, H_CTRL_RATIO, H_REC_RATIO, H_REC_STEP]] = (1, 1e-3, 1, 1, 1e-3)
    setup[[H_MASS, H_G, H_LAW, H_HIGH, H_BOUND]] = (1.0, 9.81, LAW_CONSTANT, math.inf, 100.0)
    setup[H_LOW] = -math.inf
    hover_single(setup, refs, np.zeros(16))
    # Same argument types; compile() loads it without running it (numba starts its threads).
    hover_runs_parallel.compile(hover_runs.signatures[0])


# numba does not see a change in the other modules a kernel is compiled from (cache_guard)
drop_stale(__name__, globals())
