"""Margins of the three loops against closed forms and second methods, for every vehicle.

PID loop L(s) = (Kd s² + Kp s + Ki)/(m s³) (eq. (19) on the hover model):
* phase crossover: L(jω) = (−Kp ω + j(Ki − Kd ω²))/(m ω³) is real where ω = √(Ki/Kd);
* Routh on m s³ + k Kd s² + k Kp s + k Ki: stable iff k > m Ki/(Kd Kp), no upper limit;
* gain crossover: |L| = 1 ⟺ m² x³ − Kd² x² + (2 Kd Ki − Kp²) x − Ki² = 0, x = ω².
"""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
import scipy.linalg
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from quadanalysis.config import parse_config
from quadanalysis.params import PRESETS, QuadParams
from quadanalysis.stability import (
    DEFAULT_OMEGA,
    discrete_closed_loop_stability,
    loop_margins,
    mpc_stability,
    pid_loop,
    smc_stability,
)
from quadanalysis.table1 import table1_defaults

VEHICLES = {"default": QuadParams(), **{name: QuadParams.preset(name) for name in PRESETS}}
GAINS = table1_defaults("pid")


def _config(name: str):
    if name == "default":
        return parse_config("")
    return parse_config(f'[vehicle]\npreset = "{name}"\n')


def _closed_form(m: float, Kp: float, Ki: float, Kd: float) -> dict[str, float]:
    w_pc = math.sqrt(Ki / Kd)
    x = np.roots([m * m, -Kd * Kd, 2.0 * Kd * Ki - Kp * Kp, -Ki * Ki])
    x = x.real[(abs(x.imag) < 1e-9) & (x.real > 0)]
    assert x.size == 1
    w_gc = math.sqrt(x[0])
    phase = math.degrees(math.atan2(Ki - Kd * w_gc**2, -Kp * w_gc))  # angle of L(jω_gc)
    return {
        "phase_crossover": w_pc,
        "k_low": m * Ki / (Kd * Kp),
        "gain_crossover": w_gc,
        "phase_margin": 180.0 + phase,
    }


@pytest.fixture(scope="module", params=sorted(VEHICLES))
def vehicle(request):
    return request.param, VEHICLES[request.param]


def test_pid_margins_match_closed_forms(vehicle):
    _, params = vehicle
    Kp, Ki, Kd = GAINS["Kp"], GAINS["Ki"], GAINS["Kd"]
    margins = loop_margins(pid_loop(params, Kp, Ki, Kd))
    exact = _closed_form(params.m, Kp, Ki, Kd)
    assert margins.stable
    assert margins.phase_crossover_rad_s == pytest.approx(exact["phase_crossover"], rel=1e-9)
    assert margins.gain_margin_lower_crossover_rad_s == pytest.approx(
        exact["phase_crossover"], rel=1e-9
    )
    assert margins.stable_gain_range[0] == pytest.approx(exact["k_low"], rel=1e-9)
    assert margins.stable_gain_range[1] == math.inf
    assert margins.gain_margin_lower_db == pytest.approx(20 * math.log10(exact["k_low"]), abs=1e-8)
    assert margins.gain_margin_upper_db is None
    assert margins.reasons["gain_margin_upper_db"].startswith("infinite")
    assert margins.gain_crossover_rad_s == pytest.approx(exact["gain_crossover"], rel=1e-9)
    assert margins.phase_margin_deg == pytest.approx(exact["phase_margin"], abs=1e-8)


def test_pid_requirements(vehicle):
    """PM ≥ 45°, k = 1 inside the stable range with ≥ 6 dB on the binding side, LHP poles."""
    _, params = vehicle
    Kp, Ki, Kd = GAINS["Kp"], GAINS["Ki"], GAINS["Kd"]
    margins = loop_margins(pid_loop(params, Kp, Ki, Kd))
    assert margins.phase_margin_deg >= 45.0
    k_low, k_high = margins.stable_gain_range
    assert k_low < 1.0 < k_high
    binding = min(
        abs(v)
        for v in (margins.gain_margin_lower_db, margins.gain_margin_upper_db)
        if v is not None
    )
    assert binding >= 6.0
    expected = np.sort_complex(np.roots([params.m, Kd, Kp, Ki]))
    assert np.allclose(np.sort_complex(margins.closed_loop_poles), expected, atol=1e-9)
    assert np.all(margins.closed_loop_poles.real < 0.0)
    assert margins.nyquist_closed_loop_rhp_poles == 0


def test_stability_margins_gm_is_our_lower_margin(vehicle):
    """control.stability_margins gives gm ≈ 0.024 for OS4: the lower margin as a factor."""
    _, params = vehicle
    loop = pid_loop(params, GAINS["Kp"], GAINS["Ki"], GAINS["Kd"])
    gm, pm, _, wpc, wgc, _ = control.stability_margins(loop)
    margins = loop_margins(loop)
    assert gm < 1.0  # reads as "unstable" to anyone who tests gm > 1
    assert margins.gain_margin_lower_db == pytest.approx(20 * math.log10(gm), abs=1e-6)
    assert margins.phase_crossover_rad_s == pytest.approx(wpc, rel=1e-6)
    assert margins.phase_margin_deg == pytest.approx(pm, abs=1e-6)
    assert margins.gain_crossover_rad_s == pytest.approx(wgc, rel=1e-6)


def test_os4_numbers_of_design_notes():
    margins = loop_margins(pid_loop(QuadParams(), GAINS["Kp"], GAINS["Ki"], GAINS["Kd"]))
    poles = np.sort(margins.closed_loop_poles.real)
    assert poles == pytest.approx([-5.31, -2.26, -0.211], abs=6e-3)
    assert margins.gain_margin_lower_db == pytest.approx(-32.4, abs=0.05)
    assert margins.phase_crossover_rad_s == pytest.approx(0.571, abs=5e-4)
    assert margins.phase_margin_deg == pytest.approx(77.5, abs=0.05)
    assert margins.gain_crossover_rad_s == pytest.approx(7.93, abs=5e-3)


def _sensitivity_sup(m: float, Kp: float, Ki: float, Kd: float) -> float:
    """sup_ω |S(jω)| in closed form: |S|² = N(x)/D(x), x = ω², N = m² x³,
    D = (Ki − Kd x)² + x (Kp − m x)²; stationary points are roots of N'D − ND', plus the
    limits x → 0 (S → 0) and x → ∞ (S → 1)."""
    N = np.array([m * m, 0.0, 0.0, 0.0])
    D = np.polyadd(
        np.polymul([-Kd, Ki], [-Kd, Ki]), np.polymul([1.0, 0.0], np.polymul([-m, Kp], [-m, Kp]))
    )
    stationary = np.polysub(np.polymul(np.polyder(N), D), np.polymul(N, np.polyder(D)))
    roots = np.roots(np.trim_zeros(stationary, "f"))
    xs = roots.real[(abs(roots.imag) < 1e-9) & (roots.real > 0)]
    values = [1.0] + [math.sqrt(np.polyval(N, x) / np.polyval(D, x)) for x in xs]
    return max(values)


@pytest.mark.parametrize(
    "gains",
    [(GAINS["Kp"], GAINS["Ki"], GAINS["Kd"]), (8.85, 1.65, 1.0), (4.0, 3.0, 0.8)],
    ids=["table1", "low-Kd", "aggressive"],
)
def test_sensitivity_peak_closed_form(gains):
    Kp, Ki, Kd = gains
    params = QuadParams()
    margins = loop_margins(pid_loop(params, Kp, Ki, Kd))
    assert margins.stable
    exact = _sensitivity_sup(params.m, Kp, Ki, Kd)
    assert margins.sensitivity_peak == pytest.approx(exact, rel=1e-7)
    if exact > 1.0 + 1e-6:  # attained at a finite frequency (the low-Kd designs)
        assert math.isfinite(margins.sensitivity_peak_frequency_rad_s)
    # a second bound: the distance from −1 to L is at least 1/Ms, and so the phase margin
    assert margins.phase_margin_deg >= math.degrees(2 * math.asin(1 / (2 * exact))) - 1e-6


@pytest.mark.parametrize(
    "gains",
    [(GAINS["Kp"], GAINS["Ki"], GAINS["Kd"]), (8.85, 1.65, 1.0), (4.0, 3.0, 0.8)],
    ids=["table1", "low-Kd", "aggressive"],
)
def test_disk_margin_second_methods(gains):
    """α = 1/max|S − ½| = 2/max|S − T|; equal to python-control's disk_margins on the grid and
    its guaranteed gain/phase variations lie inside the exact margins."""
    Kp, Ki, Kd = gains
    loop = pid_loop(QuadParams(), Kp, Ki, Kd)
    margins = loop_margins(loop)
    alpha = margins.disk_margin
    dm, _, dpm = control.disk_margins(loop, DEFAULT_OMEGA, skew=0.0)
    assert alpha <= dm + 1e-12  # refined below the grid minimum, never above
    assert alpha == pytest.approx(dm, rel=1e-4)
    w0 = margins.disk_margin_frequency_rad_s
    local, _, _ = control.disk_margins(loop, np.linspace(0.999 * w0, 1.001 * w0, 2001))
    assert alpha == pytest.approx(local, rel=1e-8)
    S = control.feedback(1, loop)
    T = control.feedback(loop, 1)
    w = DEFAULT_OMEGA
    s_jw = S(1j * w)
    t_jw = T(1j * w)
    assert alpha == pytest.approx(2.0 / np.max(np.abs(s_jw - t_jw)), rel=1e-4)
    low, high = margins.disk_gain_range
    assert low == pytest.approx((2 - alpha) / (2 + alpha))
    assert high == pytest.approx((2 + alpha) / (2 - alpha))
    k_low, k_high = margins.stable_gain_range
    assert k_low <= low and high <= k_high
    assert margins.disk_phase_margin_deg == pytest.approx(math.degrees(2 * math.atan(alpha / 2)))
    assert margins.disk_phase_margin_deg == pytest.approx(dpm, rel=1e-4)
    assert margins.disk_phase_margin_deg <= margins.phase_margin_deg + 1e-9


def test_destabilized_pid_is_reported_unstable():
    params = QuadParams()
    Kp, Ki, Kd = 1.0, 2.0, 0.5  # Kd Kp = 0.5 < m Ki = 1.3
    margins = loop_margins(pid_loop(params, Kp, Ki, Kd))
    assert not margins.stable
    assert margins.stable_gain_range is None
    assert margins.gain_margin_lower_db is None and margins.gain_margin_upper_db is None
    assert "unstable" in margins.reasons["gain_margin_lower_db"]
    assert margins.disk_margin is None and margins.sensitivity_peak is None
    rhp = int(np.sum(np.roots([params.m, Kd, Kp, Ki]).real > 0))
    assert rhp == 2
    assert margins.nyquist_closed_loop_rhp_poles == rhp
    # the stabilizing gains start exactly at the Routh bound, above k = 1
    (interval,) = margins.stable_gain_intervals
    assert interval["k_low"] == pytest.approx(params.m * Ki / (Kd * Kp), rel=1e-9)
    assert interval["k_low"] > 1.0


@pytest.mark.parametrize("name", sorted(VEHICLES))
def test_mpc_closed_loop_and_lyapunov(name):
    result = mpc_stability(_config(name), simulate_step=False)
    design, loop = result.design, result.loop
    assert loop.spectral_radius < 1.0 and loop.stable
    acl = design.A - design.B @ design.K_mpc[None, :]
    assert np.allclose(np.sort_complex(loop.eigenvalues), np.sort_complex(np.linalg.eigvals(acl)))
    assert loop.spectral_radius == pytest.approx(np.max(np.abs(np.linalg.eigvals(acl))))
    reference = scipy.linalg.solve_discrete_lyapunov(acl.T, np.eye(3))
    assert np.allclose(loop.P, reference, rtol=1e-9, atol=1e-9)
    assert np.linalg.norm(acl.T @ loop.P @ acl - loop.P + np.eye(3)) < 1e-9
    assert loop.lyapunov_residual < 1e-12
    assert loop.positive_definite
    assert loop.lyapunov_min_eigenvalue == pytest.approx(np.linalg.eigvalsh(reference)[0])
    np.linalg.cholesky(loop.P)  # raises unless P > 0


def test_destabilized_mpc_gain_is_reported_unstable():
    config = _config("default")
    design = mpc_stability(config, simulate_step=False).design

    def radius(scale: float) -> float:
        return float(
            np.max(np.abs(np.linalg.eigvals(design.A - scale * design.B @ design.K_mpc[None, :])))
        )

    # the scale at which an eigenvalue leaves the unit circle (bisection on the raw matrices)
    low, high = 1.0, 10.0
    assert radius(low) < 1.0 < radius(high)
    for _ in range(60):
        mid = 0.5 * (low + high)
        low, high = (mid, high) if radius(mid) < 1.0 else (low, mid)
    inside = mpc_stability(config, gain_scale=0.999 * low, simulate_step=False).loop
    outside = mpc_stability(config, gain_scale=1.001 * high, simulate_step=False).loop
    assert inside.stable and inside.positive_definite
    assert not outside.stable and outside.spectral_radius > 1.0
    assert not outside.positive_definite  # Lyapunov: P > 0 with Q > 0 only for a stable loop
    # an arbitrary gain: K = 0 leaves the open-loop (integrating) eigenvalues at 1
    open_loop = discrete_closed_loop_stability(design.A, design.B, np.zeros(3))
    assert open_loop.spectral_radius == pytest.approx(1.0) and not open_loop.stable


@pytest.mark.parametrize("name", sorted(VEHICLES))
def test_smc_reaching_time_bound(name):
    config = _config(name)
    smc = smc_stability(config, duration=2.0)
    # the 1 m climb starts at rest: e0 = 1 m, ė0 = 0, so s0 = c
    assert smc.s0 == pytest.approx(smc.c)
    bound = math.log(1.0 + smc.Kb * smc.s0 / smc.Ka) / smc.Kb
    assert smc.reaching_time_exact == pytest.approx(bound, rel=1e-12)
    # the Lyapunov bound is what V̇ ≤ −Ka|s| alone guarantees: never shorter than the exact time
    assert smc.reaching_time_lyapunov_bound == pytest.approx(smc.s0 / smc.Ka, rel=1e-12)
    assert smc.reaching_time_lyapunov_bound >= smc.reaching_time_exact
    assert smc.reaching_time_measured is not None
    assert abs(smc.reaching_time_measured - bound) <= 2.0 * smc.controller_step
    assert smc.lyapunov_decrease_holds
    assert smc.lyapunov_decrease_min_ratio >= 0.99


@settings(max_examples=25, deadline=None)
@given(
    Kp=st.floats(0.5, 30.0),
    Ki=st.floats(0.05, 10.0),
    Kd=st.floats(0.2, 15.0),
    m=st.floats(0.3, 2.0),
)
def test_pid_stability_is_the_routh_condition(Kp, Ki, Kd, m):
    """For any positive gains: stable iff Kd Kp > m Ki, and then k_low is the Routh bound."""
    routh = m * Ki / (Kd * Kp)
    assume(abs(routh - 1.0) > 1e-3)
    margins = loop_margins(pid_loop(QuadParams(m=m), Kp, Ki, Kd))
    assert margins.stable == (routh < 1.0)
    (interval,) = margins.stable_gain_intervals
    assert interval["k_low"] == pytest.approx(routh, rel=1e-8)
    assert interval["omega_low"] == pytest.approx(math.sqrt(Ki / Kd), rel=1e-8)
    if margins.stable:
        assert margins.gain_margin_lower_db == pytest.approx(20 * math.log10(routh), abs=1e-7)


def test_pid_without_integral_cancels_the_common_factor():
    """Ki = 0: L = (Kd s + Kp)/(m s²), stable for every k > 0 (both margins infinite)."""
    margins = loop_margins(pid_loop(QuadParams(), 8.85, 0.0, 5.06))
    assert margins.stable and margins.stable_gain_range == (0.0, math.inf)
    assert len(margins.closed_loop_poles) == 2
    assert margins.gain_margin_lower_db is None and margins.gain_margin_upper_db is None
