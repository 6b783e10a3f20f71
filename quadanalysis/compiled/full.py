"""numba kernels of the sample-and-hold engine on the 6-DOF plant, eqs (8)-(10), (13)-(15).

The counterpart of :mod:`quadanalysis.compiled.hover` for
:class:`~quadanalysis.simulate.FullPlant` and
:class:`~quadanalysis.robustness.plants.DisturbedFullPlant` (a roll-torque pulse per run): RK4
on :func:`quadanalysis.model.full_rhs` ("paper" and "exact" kinematics), the
:class:`~quadanalysis.attitude.PDAttitude` stabilizer for U2..U4, the PID and SMC laws (the SMC
dividing by cos φ cos θ with its clamp), thrust saturation, the divergence check, the records
and the accumulated figures. Every run may have its own law (a stack of controllers): law
code and parameters come per run.

This module imports numba at import time; :mod:`quadanalysis.compiled.sixdof` imports it only
when a compiled 6-DOF run is asked for. The floating-point operations are the pure-Python
engine's (:mod:`quadanalysis.simulate`, :mod:`quadanalysis.model`, the laws), in the same
order, without fast-math and with numpy's error model, so that both paths agree to rounding
(the trigonometric functions are libm's in both; a batch on the Python engine uses numpy's,
which may differ from libm's in the last bit).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from quadanalysis.compiled.cache_guard import drop_stale
from quadanalysis.compiled.hover import _metric_sample, _nan_records, _pid_law
from quadanalysis.compiled.online import N_METRIC_SLOTS, N_PARAMETER_SLOTS, Q_TAIL_START

# Law codes, as in quadanalysis.compiled.hover (HELD: U1 given by Python in law_state[i, 0]).
LAW_CONSTANT, LAW_PID, LAW_SMC, LAW_HELD = 0, 1, 2, 3
# The PID's parameter slots are hover.py's (compiled.law_spec's): its law is hover._pid_law.
# SMC parameter slots (compiled.law_spec's, then the tilt guard's lower bound on cos φ cos θ).
S_KA, S_KB, S_C, S_SWITCH, S_PHI, S_M, S_G, S_MIN_TILT = range(8)
N_LAW_PARAMETERS = 11
# Plant parameter slots.
(
    F_M,
    F_G,
    F_A1,
    F_A2,
    F_A3,
    F_A4,
    F_A5,
    F_B1,
    F_B2,
    F_B3,
    F_OMEGA_R,
    F_EXACT,
    F_MIN_COS,
) = range(13)
N_PLANT_PARAMETERS = 13
N_STATES = 12
_JIT = {"cache": True, "error_model": "numpy", "nogil": True}


@njit(inline="always", **_JIT)
def _rhs(x, u1, u2, u3, u4, pp, exact, torque_push, out):
    """:func:`quadanalysis.model.full_rhs` into ``out`` (plus τ_d/Ixx on φ̈ when pushed)."""
    phi = x[0]
    phi_dot = x[1]
    theta = x[2]
    theta_dot = x[3]
    psi = x[4]
    psi_dot = x[5]
    s_phi = math.sin(phi)
    c_phi = math.cos(phi)
    s_theta = math.sin(theta)
    c_theta = math.cos(theta)
    s_psi = math.sin(psi)
    c_psi = math.cos(psi)
    omega_r = pp[F_OMEGA_R]
    thrust_per_mass = u1 / pp[F_M]
    phi_ddot = pp[F_B1] * u2 - pp[F_A2] * theta_dot * omega_r + pp[F_A1] * theta_dot * psi_dot
    theta_ddot = pp[F_B2] * u3 + pp[F_A4] * phi_dot * omega_r + pp[F_A3] * phi_dot * psi_dot
    psi_ddot = pp[F_B3] * u4 + pp[F_A5] * phi_dot * theta_dot
    x_ddot = -thrust_per_mass * (s_phi * s_psi + c_phi * c_psi * s_theta)
    y_ddot = -thrust_per_mass * (c_phi * s_psi * s_theta - c_psi * s_phi)
    z_ddot = pp[F_G] - thrust_per_mass * (c_phi * c_theta)
    if exact:
        # _full_rhs_exact: slots 1, 3, 5 are body rates p, q, r
        p_rate = phi_dot
        q_rate = theta_dot
        r_rate = psi_dot
        yaw_part = q_rate * s_phi + r_rate * c_phi
        if abs(c_theta) < pp[F_MIN_COS]:
            euler_phi = math.nan
            euler_psi = math.nan
        else:
            euler_psi = yaw_part / c_theta
            euler_phi = p_rate + euler_psi * s_theta
        out[0] = euler_phi
        out[2] = q_rate * c_phi - r_rate * s_phi
        out[4] = euler_psi
    else:
        out[0] = phi_dot
        out[2] = theta_dot
        out[4] = psi_dot
    out[1] = phi_ddot + torque_push if torque_push != 0.0 else phi_ddot
    out[3] = theta_ddot
    out[5] = psi_ddot
    out[6] = x[7]
    out[7] = z_ddot
    out[8] = x[9]
    out[9] = x_ddot
    out[10] = x[11]
    out[11] = y_ddot


@njit(inline="always", **_JIT)
def _push(t, start, end, push):
    # DisturbedFullPlant.derivative: τ_d/Ixx added on start <= t < start + duration
    if start <= t and t < end:
        return push
    return 0.0


@njit(inline="always", **_JIT)
def _law(code, lp, s0, s1, s2, z, z_dot, phi, theta, z_d, z_d_dot, z_d_ddot):
    """(U1 commanded, recorded signal, new law state s0..s2) of one sample (hover._law, with
    the SMC's division by cos φ cos θ)."""
    if code == LAW_PID:
        thrust, integral, s1, s2 = _pid_law(lp, s0, s1, s2, z - z_d, z_dot - z_d_dot)
        return thrust, integral, integral, s1, s2
    if code == LAW_SMC:
        error = z - z_d
        error_rate = z_dot - z_d_dot
        c = lp[S_C]
        s = error_rate + c * error
        if phi == 0.0 and theta == 0.0:
            tilt = 1.0
        else:
            tilt = math.cos(phi) * math.cos(theta)
        if tilt < lp[S_MIN_TILT]:
            tilt = lp[S_MIN_TILT]
        switch = lp[S_SWITCH]
        if switch == 0.0:
            sw = (1.0 if s > 0.0 else 0.0) - (1.0 if s < 0.0 else 0.0)
        elif switch == 1.0:
            sw = s / lp[S_PHI]
            if -1.0 > sw:
                sw = -1.0
            if sw > 1.0:
                sw = 1.0
        else:
            sw = math.tanh(s / lp[S_PHI])
        thrust = (lp[S_M] / tilt) * (
            lp[S_KB] * s + lp[S_KA] * sw + c * error_rate + lp[S_G] - z_d_ddot
        )
        return thrust, s, s, s1, s2
    if code == LAW_HELD:
        return s0, 0.0, s0, s1, s2
    return lp[0], 0.0, s0, s1, s2


@njit(**_JIT)
def _full_run(
    i,
    k_start,
    k_stop,
    n_steps,
    h,
    ctrl_ratio,
    rec_ratio,
    rec_step,
    refs,
    pp,
    pulse,
    laws,
    law_par,
    law_state,
    gains,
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
    """Run i over plant steps k_start <= k < k_stop (see :func:`full_runs`)."""
    half = 0.5 * h
    sixth = h / 6.0
    ctrl_dt = h * ctrl_ratio
    tail_start = metric_par[Q_TAIL_START]
    has_signal = rec_sig.shape[0] > 0
    exact = pp[F_EXACT] != 0.0
    attitude = gains[6] != 0.0
    kp_phi, kp_theta, kp_psi = gains[0], gains[1], gains[2]
    kd_phi, kd_theta, kd_psi = gains[3], gains[4], gains[5]
    start = pulse[i, 0]
    end = pulse[i, 1]
    push = pulse[i, 2]
    pulsed = push != 0.0 or pulse[i, 3] != 0.0
    code = laws[i]
    lp = law_par[i]
    xv = np.empty(N_STATES)
    xs = np.empty(N_STATES)
    k1 = np.empty(N_STATES)
    k2 = np.empty(N_STATES)
    k3 = np.empty(N_STATES)
    k4 = np.empty(N_STATES)
    for c in range(N_STATES):
        xv[c] = x[i, c]
    u1 = held[i, 0]
    u2 = held[i, 1]
    u3 = held[i, 2]
    u4 = held[i, 3]
    u1_cmd = held[i, 4]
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
    r = k_start // rec_ratio
    for k in range(k_start, k_stop):
        t = k * h
        recorded = phase_r == 0
        control = (phase_c == 0 and k < n_steps) or k == 0
        if control or recorded or k == n_steps:
            # _run_single: isfinite(sum(x)); _run_batch: every component finite
            if single:
                total = 0.0
                for c in range(N_STATES):
                    total += xv[c]
                finite = math.isfinite(total)
            else:
                finite = True
                for c in range(N_STATES):
                    if not math.isfinite(xv[c]):
                        finite = False
            if not (abs(xv[6] - refs[j, 0]) <= bound and finite):
                diverged[i] = True
                divergence_time[i] = t
                break
        if control:
            previous = u1
            u1_cmd, sig, s0, s1, s2 = _law(
                code,
                lp,
                s0,
                s1,
                s2,
                xv[6],
                xv[7],
                xv[0],
                xv[2],
                refs[j, 0],
                refs[j, 1],
                refs[j, 2],
            )
            u1 = u1_cmd
            if u1_cmd < low:
                u1 = low
            elif u1_cmd > high:
                u1 = high
            if attitude:
                u2 = -(kp_phi * xv[0] + kd_phi * xv[1])
                u3 = -(kp_theta * xv[2] + kd_theta * xv[3])
                u4 = -(kp_psi * xv[4] + kd_psi * xv[5])
            else:
                u2 = 0.0
                u3 = 0.0
                u4 = 0.0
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
                for c in range(N_STATES):
                    rec_x[row, r, c] = xv[c]
                rec_u[row, r, 0] = u1
                rec_u[row, r, 1] = u2
                rec_u[row, r, 2] = u3
                rec_u[row, r, 3] = u4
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
                    xv[6],
                    z_fine[r],
                    u1,
                    r >= tail_start,
                )
            r += 1
        if k == n_steps:
            break
        # rk4_step (DisturbedFullPlant.step: the same arithmetic on the stacked state)
        t_half = t + half
        t_full = t + h
        _rhs(xv, u1, u2, u3, u4, pp, exact, _push(t, start, end, push) if pulsed else 0.0, k1)
        for c in range(N_STATES):
            xs[c] = xv[c] + half * k1[c]
        _rhs(xs, u1, u2, u3, u4, pp, exact, _push(t_half, start, end, push) if pulsed else 0.0, k2)
        for c in range(N_STATES):
            xs[c] = xv[c] + half * k2[c]
        _rhs(xs, u1, u2, u3, u4, pp, exact, _push(t_half, start, end, push) if pulsed else 0.0, k3)
        for c in range(N_STATES):
            xs[c] = xv[c] + h * k3[c]
        _rhs(xs, u1, u2, u3, u4, pp, exact, _push(t_full, start, end, push) if pulsed else 0.0, k4)
        for c in range(N_STATES):
            xv[c] = xv[c] + sixth * (k1[c] + 2.0 * k2[c] + 2.0 * k3[c] + k4[c])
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
    for c in range(N_STATES):
        x[i, c] = xv[c]
    held[i, 0] = u1
    held[i, 1] = u2
    held[i, 2] = u3
    held[i, 3] = u4
    held[i, 4] = u1_cmd
    acc[i, 0] = peak
    acc[i, 1] = variation
    acc[i, 2] = at_limit
    signal[i] = sig


@njit(**_JIT)
def full_runs(
    k_start,
    k_stop,
    n_steps,
    h,
    ctrl_ratio,
    rec_ratio,
    rec_step,
    refs,
    pp,
    pulse,
    laws,
    law_par,
    law_state,
    gains,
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

    Arrays are updated in place: ``x`` (N, 12) the state, ``held`` (N, 5) the held U1..U4 and
    the commanded U1, ``acc`` (N, 3) peak thrust, total variation and time at a limit,
    ``signal`` (N,) the law's recorded signal, ``law_state`` (N, 3),
    ``diverged``/``divergence_time``. ``pp`` holds the plant's parameters (``F_*`` slots),
    ``pulse`` (N, 4) each run's torque pulse (start, end, τ_d/Ixx, flag), ``laws`` (N,) and
    ``law_par`` (N, 11) each run's law, ``gains`` the PD stabilizer's (kp φθψ, kd φθψ, on).
    Records go to row ``rec_index[i]`` (-1: not kept) of ``rec_*``; online metrics to ``met``.
    """
    for i in range(x.shape[0]):
        if diverged[i]:
            continue
        _full_run(
            i,
            k_start,
            k_stop,
            n_steps,
            h,
            ctrl_ratio,
            rec_ratio,
            rec_step,
            refs,
            pp,
            pulse,
            laws,
            law_par,
            law_state,
            gains,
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


@njit(parallel=True, **_JIT)
def full_runs_parallel(
    k_start,
    k_stop,
    n_steps,
    h,
    ctrl_ratio,
    rec_ratio,
    rec_step,
    refs,
    pp,
    pulse,
    laws,
    law_par,
    law_state,
    gains,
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
    """:func:`full_runs` with the runs shared among threads (runs are independent, so the
    result does not depend on the number of threads)."""
    for i in prange(x.shape[0]):
        if diverged[i]:
            continue
        _full_run(
            i,
            k_start,
            k_stop,
            n_steps,
            h,
            ctrl_ratio,
            rec_ratio,
            rec_step,
            refs,
            pp,
            pulse,
            laws,
            law_par,
            law_state,
            gains,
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


def _warm_arguments() -> tuple:
    refs = np.zeros((2, 3))
    refs.setflags(write=False)  # the engine's reference tables are read-only
    return (
        0,
        2,
        1,
        1e-3,
        1,
        1,
        1e-3,
        refs,
        np.zeros(N_PLANT_PARAMETERS),
        np.zeros((1, 4)),
        np.zeros(1, dtype=np.int64),
        np.zeros((1, N_LAW_PARAMETERS)),
        np.zeros((1, 3)),
        np.zeros(7),
        np.zeros((1, N_STATES)),
        np.zeros((1, 5)),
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
        np.zeros((0, 1, N_STATES)),
        np.zeros((0, 1, 4)),
        np.zeros((0, 1)),
        np.zeros((0, 1)),
        False,
        np.zeros(2),
        np.zeros(N_PARAMETER_SLOTS),
        np.zeros((1, N_METRIC_SLOTS)),
    )


def warm_up() -> None:
    """Compile (or load from the cache) the serial kernel; the threaded one on first use."""
    full_runs(*_warm_arguments())


# numba does not see a change in the other modules a kernel is compiled from (cache_guard)
drop_stale(__name__, globals())
