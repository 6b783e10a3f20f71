"""Tests of quadanalysis.simulate: RK4, the plants, the sample-and-hold engine, its results.

Every test runs twice: on the pure-Python engine (``QUADANALYSIS_JIT=0``) and on the compiled
kernels (skipped without numba), so that each behaviour is checked on both paths.
"""

from __future__ import annotations

import csv
import json
import math

import control
import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from quadanalysis.controllers.pid import PID
from quadanalysis.controllers.smc import SMC
from quadanalysis.model import full_nlsys, hover_nlsys
from quadanalysis.params import QuadParams
from quadanalysis.references import Step, Trapezoid
from quadanalysis.simulate import (
    FullPlant,
    HoverPlant,
    OpenLoop,
    SimulationError,
    SimulationResult,
    rk4_step,
    simulate,
)

P = QuadParams()
G = P.g


@pytest.fixture(autouse=True, params=["python", "compiled"])
def engine(request, monkeypatch):
    """Select the engine through the environment, as a user would."""
    if request.param == "compiled":
        pytest.importorskip("numba")
    monkeypatch.setenv("QUADANALYSIS_JIT", "1" if request.param == "compiled" else "0")
    return request.param


HOLD = Step(final=0.0)
relaxed = settings(deadline=None, max_examples=8)


def integrate(derivative, x0, h, n, t0=0.0):
    x = tuple(x0)
    for k in range(n):
        x = rk4_step(derivative, t0 + k * h, x, h)
    return x


# ---------------------------------------------------------------------------------------------
# RK4


def test_rk4_one_step_is_the_fourth_order_taylor_polynomial():
    # ẋ = −x: one RK4 step multiplies by 1 − h + h²/2 − h³/6 + h⁴/24 exactly.
    for h in (0.5, 0.1, 0.01):
        (x1,) = rk4_step(lambda t, x: (-x[0],), 0.0, (1.0,), h)
        assert x1 == pytest.approx(1 - h + h**2 / 2 - h**3 / 6 + h**4 / 24, rel=1e-15)


def test_rk4_is_fourth_order_on_the_harmonic_oscillator():
    def oscillator(t, x):
        return x[1], -x[0]

    errors = []
    for n in (20, 40, 80, 160):
        x = integrate(oscillator, (1.0, 0.0), 2.0 / n, n)
        errors.append(math.hypot(x[0] - math.cos(2.0), x[1] + math.sin(2.0)))
    ratios = [errors[i] / errors[i + 1] for i in range(3)]
    assert all(15.0 < r < 17.0 for r in ratios), ratios


def test_rk4_uses_the_time_argument():
    # ẋ = t²: RK4 is exact for polynomials of degree ≤ 3 in t (Simpson's rule).
    (x,) = integrate(lambda t, x: (t**2,), (0.0,), 0.25, 8)
    assert x == pytest.approx(8.0 / 3.0, rel=1e-14)


def test_rk4_steps_arrays_componentwise():
    x0 = (np.array([1.0, 2.0]), np.array([0.0, -1.0]))
    batch = rk4_step(lambda t, x: (x[1], -x[0]), 0.0, x0, 0.1)
    for i in range(2):
        single = rk4_step(lambda t, x: (x[1], -x[0]), 0.0, (x0[0][i], x0[1][i]), 0.1)
        assert (batch[0][i], batch[1][i]) == pytest.approx(single, rel=1e-15)


# ---------------------------------------------------------------------------------------------
# Plants


@settings(deadline=None, max_examples=50)
@given(
    st.floats(-100.0, 100.0),
    st.floats(-30.0, 30.0),
    st.floats(0.0, 30.0),
    st.floats(1e-4, 0.1),
    st.floats(0.2, 3.0),
)
def test_hover_plant_step_equals_generic_rk4(z, z_dot, u1, h, mass):
    plant = HoverPlant(P, mass=mass)
    u = (u1, 0.0, 0.0, 0.0)
    fast = plant.step(0.0, (z, z_dot), u, h)
    generic = rk4_step(lambda t, x: plant.derivative(t, x, u), 0.0, (z, z_dot), h)
    scale = 1.0 + abs(z) + abs(z_dot) + abs(G - u1 / mass)
    assert fast == pytest.approx(generic, rel=1e-13, abs=1e-13 * scale)


def test_hover_plant_step_batch():
    plant = HoverPlant(P, mass=np.array([0.5, 0.65, 0.8]))
    x = (np.array([0.0, 1.0, -2.0]), np.array([0.5, 0.0, -1.0]))
    u1 = np.array([5.0, 6.0, 7.0])
    fast = plant.step(0.0, x, (u1, 0, 0, 0), 0.01)
    generic = rk4_step(lambda t, xi: plant.derivative(t, xi, (u1, 0, 0, 0)), 0.0, x, 0.01)
    np.testing.assert_allclose(fast, generic, rtol=1e-14, atol=1e-15)


def test_free_fall_through_full_plant_and_rk4():
    plant = FullPlant(P)
    u = (0.0, 0.0, 0.0, 0.0)
    h, n = 0.01, 150
    x = integrate(lambda t, xi: plant.derivative(t, xi, u), (0.0,) * 12, h, n)
    t = h * n
    assert x[6] == pytest.approx(G * t**2 / 2, rel=1e-13)
    assert x[7] == pytest.approx(G * t, rel=1e-13)
    assert all(v == 0.0 for i, v in enumerate(x) if i not in (6, 7))
    # plant.step is rk4_step on plant.derivative
    x_step = (0.0,) * 12
    for k in range(n):
        x_step = plant.step(k * h, x_step, u, h)
    assert x_step == x


def test_constant_yaw_torque_is_integrated_exactly():
    # ψ̈ = b3 U4 with level attitude and no roll/pitch rates: ψ = b3 U4 t²/2 (RK4 is exact).
    plant = FullPlant(P, omega_r=0.0)
    u4 = 0.002
    u = (P.hover_thrust, 0.0, 0.0, u4)
    h, n = 0.02, 100
    x = (0.0,) * 12
    for k in range(n):
        x = plant.step(k * h, x, u, h)
    t = h * n
    assert x[4] == pytest.approx(P.b3 * u4 * t**2 / 2, rel=1e-12)
    assert x[5] == pytest.approx(P.b3 * u4 * t, rel=1e-12)
    assert x[6] == pytest.approx(0.0, abs=1e-12)  # yaw does not disturb the hover


def test_six_dof_gyroscopic_precession_converges_at_fourth_order():
    # Ixx = Iyy, U = (0, 0, 0, 0), ψ̇ = 0: φ̈ = −a2 Ω_r θ̇, θ̈ = a4 Ω_r φ̇ with a2 = a4 = w/Ω_r;
    # the body rates rotate: φ̇ = p0 cos wt, θ̇ = p0 sin wt, φ = p0 sin(wt)/w,
    # θ = p0 (1 − cos wt)/w. RK4 is not exact here, so the order shows.
    omega_r = 1000.0
    plant = FullPlant(P, omega_r=omega_r)
    w = P.a2 * omega_r
    assert P.a2 == P.a4 and P.a5 == 0.0
    p0, duration = 0.5, 1.0
    x0 = (0.0, p0) + (0.0,) * 10
    u = (0.0, 0.0, 0.0, 0.0)
    exact = np.array(
        [
            p0 * math.sin(w * duration) / w,
            p0 * math.cos(w * duration),
            p0 * (1 - math.cos(w * duration)) / w,
            p0 * math.sin(w * duration),
        ]
    )
    errors = []
    for n in (25, 50, 100):
        x = integrate(lambda t, xi: plant.derivative(t, xi, u), x0, duration / n, n)
        errors.append(np.abs(np.array(x[:4]) - exact).max())
        assert x[5] == 0.0 and x[6] == pytest.approx(G * duration**2 / 2, rel=1e-12)
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    assert all(14.0 < r < 18.0 for r in ratios), ratios


# ---------------------------------------------------------------------------------------------
# Open loop through simulate()


def test_free_fall_through_simulate():
    result = simulate(OpenLoop(P, thrust=0.0), HOLD, 2.0, divergence_bound=1e3)
    assert not result.diverged
    np.testing.assert_allclose(result.z, G * result.t**2 / 2, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(result.z_dot, G * result.t, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(result.altitude, -G * result.t**2 / 2, rtol=1e-12, atol=1e-14)
    assert np.all(result.u1 == 0.0)
    full = simulate(OpenLoop(P, thrust=0.0), HOLD, 2.0, plant=FullPlant(P), record_step=0.01)
    np.testing.assert_allclose(full.z, G * full.t**2 / 2, rtol=1e-12, atol=1e-14)
    assert full.state.shape == (201, 12)


@pytest.mark.parametrize("plant", [None, FullPlant(P), FullPlant(P, omega_r=300.0)])
def test_simulated_hover_stays_put(plant):
    x0 = None if plant is None else np.zeros(12)
    result = simulate(OpenLoop(P, thrust=P.hover_thrust), HOLD, 3.0, plant=plant, x0=x0)
    np.testing.assert_allclose(result.state, 0.0, atol=1e-12)
    assert not result.diverged and math.isnan(result.divergence_time)


def test_open_loop_off_hover_matches_closed_form():
    thrust = 1.1 * P.hover_thrust
    result = simulate(OpenLoop(P, thrust=thrust), HOLD, 2.0, record_step=0.1)
    accel = G - thrust / P.m
    np.testing.assert_allclose(result.z, accel * result.t**2 / 2, rtol=1e-12, atol=1e-14)
    assert result.t[-1] == pytest.approx(2.0) and result.t.size == 21


def test_open_loop_rejects_bad_thrust():
    with pytest.raises(SimulationError, match="thrust=nan"):
        OpenLoop(P, thrust=math.nan)


def _io_response(sys, x0, u, duration):
    t = np.linspace(0.0, duration, 101)
    return control.input_output_response(
        sys,
        t,
        np.tile(np.reshape(u, (-1, 1)), (1, t.size)),
        x0,
        solve_ivp_kwargs={"rtol": 1e-10, "atol": 1e-12},
    )


def test_hover_nlsys_agrees_with_simulate():
    thrust = 0.9 * P.hover_thrust
    response = _io_response(hover_nlsys(P), [0.0, 0.5], [thrust], 1.0)
    result = simulate(OpenLoop(P, thrust=thrust), HOLD, 1.0, x0=[0.0, 0.5], record_step=0.01)
    np.testing.assert_allclose(result.t, response.time, atol=1e-12)
    np.testing.assert_allclose(result.z, response.outputs[0], atol=1e-8)
    np.testing.assert_allclose(result.altitude, response.outputs[1], atol=1e-8)
    np.testing.assert_allclose(result.z_dot, response.states[1], atol=1e-8)


def test_full_nlsys_agrees_with_simulate():
    # Tilted by 0.1 rad in roll, spinning rotors: constant thrust drives y, and the roll rate
    # given initially couples into pitch through the gyroscopic term.
    x0 = np.zeros(12)
    x0[0], x0[1] = 0.1, 0.05
    omega_r = 200.0
    u = [P.hover_thrust, 0.0, 0.0, 0.0]
    response = _io_response(full_nlsys(P, omega_r=omega_r), x0, u, 1.0)
    result = simulate(
        OpenLoop(P, thrust=P.hover_thrust),
        HOLD,
        1.0,
        plant=FullPlant(P, omega_r=omega_r),
        x0=x0,
        record_step=0.01,
    )
    np.testing.assert_allclose(result.state, response.states.T, rtol=1e-7, atol=1e-8)
    assert abs(result.state[-1, 10]) > 0.1  # y moved: the check is not vacuous
    assert abs(result.state[-1, 3]) > 1e-3  # pitch rate from the gyroscopic coupling


# ---------------------------------------------------------------------------------------------
# Batches


def _controller(kind, dt):
    return PID(P, dt=dt) if kind == "pid" else SMC(P, dt=dt, switching="tanh")


REFERENCES = {
    "step": Step(final=-1.0),
    "trapezoid": Trapezoid(target=-5.0, rate=1.0, t_start=2.0, hold=10.0),
}


def assert_same_run(batch_run: SimulationResult, single: SimulationResult, rtol=1e-10):
    np.testing.assert_array_equal(batch_run.t, single.t)
    np.testing.assert_allclose(batch_run.state, single.state, rtol=rtol, atol=1e-10)
    np.testing.assert_allclose(batch_run.u, single.u, rtol=rtol, atol=1e-10)
    np.testing.assert_allclose(batch_run.u1_commanded, single.u1_commanded, rtol=rtol, atol=1e-10)
    np.testing.assert_array_equal(batch_run.reference, single.reference)
    assert batch_run.diverged == single.diverged
    np.testing.assert_array_equal(batch_run.divergence_time, single.divergence_time)
    assert batch_run.peak_thrust == pytest.approx(single.peak_thrust, rel=rtol)
    assert batch_run.control_total_variation == pytest.approx(
        single.control_total_variation, rel=1e-8
    )
    assert batch_run.time_at_limit == pytest.approx(single.time_at_limit, abs=1e-12)
    assert set(batch_run.signals) == set(single.signals)
    for key, value in single.signals.items():
        np.testing.assert_allclose(batch_run.signals[key], value, rtol=rtol, atol=1e-10)


@relaxed
@given(
    kind=st.sampled_from(["pid", "smc"]),
    ref_name=st.sampled_from(sorted(REFERENCES)),
    x0=st.lists(st.tuples(st.floats(-3.0, 3.0), st.floats(-2.0, 2.0)), min_size=1, max_size=4),
    dt=st.sampled_from([1e-3, 5e-3]),
    saturate=st.booleans(),
)
def test_batch_with_x0_rows_equals_single_runs(kind, ref_name, x0, dt, saturate):
    reference = REFERENCES[ref_name]
    duration = 3.0 if ref_name == "trapezoid" else 1.5
    options = {"record_step": 0.01, "saturate": saturate}
    x0 = np.array(x0)
    batch = simulate(_controller(kind, dt), reference, duration, x0=x0, **options)
    assert batch.batch_size == x0.shape[0]
    assert batch.state.shape == (x0.shape[0], batch.t.size, 2)
    for i, row in enumerate(x0):
        single = simulate(_controller(kind, dt), reference, duration, x0=row, **options)
        assert single.batch_size is None
        assert_same_run(batch.run(i), single)


@pytest.mark.parametrize("kind", ["pid", "smc"])
def test_batch_size_broadcasts_x0(kind):
    reference = REFERENCES["step"]
    batch = simulate(_controller(kind, 1e-3), reference, 1.0, batch_size=3, x0=[0.2, 0.0])
    single = simulate(_controller(kind, 1e-3), reference, 1.0, x0=[0.2, 0.0])
    for i in range(3):
        assert_same_run(batch.run(i), single)
    assert batch.to_dict(series=False)["diverged"] == [False] * 3


def test_batch_on_full_plant_equals_single_runs():
    x0 = np.zeros((2, 12))
    x0[0, 0] = 0.1
    x0[1, 2] = -0.2
    plant = FullPlant(P, omega_r=100.0)
    batch = simulate(SMC(P, switching="tanh"), Step(final=-1.0), 1.0, plant=plant, x0=x0,
                     record_step=0.01)  # fmt: skip
    for i in range(2):
        single = simulate(SMC(P, switching="tanh"), Step(final=-1.0), 1.0, plant=plant,
                          x0=x0[i], record_step=0.01)  # fmt: skip
        assert_same_run(batch.run(i), single, rtol=1e-9)


def test_run_applies_to_batches_only():
    single = simulate(OpenLoop(P, thrust=P.hover_thrust), HOLD, 0.1)
    with pytest.raises(ValueError, match="batch"):
        single.run(0)
    batch = simulate(OpenLoop(P, thrust=P.hover_thrust), HOLD, 0.1, batch_size=2)
    with pytest.raises(ValueError, match="single"):
        batch.columns()


# ---------------------------------------------------------------------------------------------
# Divergence


class NegativeKpPID(PID):
    """PID with a destabilizing proportional gain (PID itself refuses Kp < 0)."""

    def __init__(self, params, **options):
        super().__init__(params, **options)
        self.Kp = -20.0


def _check_diverged(result: SimulationResult):
    assert result.diverged is True
    t_div = result.divergence_time
    assert 0.0 < t_div < result.t[-1]
    after = result.t >= t_div - 1e-12
    assert np.isnan(result.state[after]).all()
    assert np.isnan(result.u[after]).all()
    assert np.isfinite(result.state[~after]).all()
    json.dumps(result.to_dict(), allow_nan=False)


def test_huge_thrust_diverges_single():
    result = simulate(OpenLoop(P, thrust=1e6), HOLD, 1.0)
    _check_diverged(result)
    # |z| passes the 100 m bound between 0.011 s and 0.012 s (z = −(1e6/m − g) t²/2).
    assert result.divergence_time == pytest.approx(0.012)
    assert np.abs(result.z[np.isfinite(result.z)]).max() <= 100.0


def test_negative_kp_pid_diverges_single_and_batch():
    single = simulate(NegativeKpPID(P), Step(final=-1.0), 10.0, record_step=0.01)
    _check_diverged(single)
    batch = simulate(NegativeKpPID(P), Step(final=-1.0), 10.0, batch_size=2, record_step=0.01)
    assert batch.diverged.tolist() == [True, True]
    for i in range(2):
        run = batch.run(i)
        _check_diverged(run)
        assert run.divergence_time == single.divergence_time
        np.testing.assert_allclose(run.state, single.state, rtol=1e-10, equal_nan=True)
    json.dumps(batch.to_dict(), allow_nan=False)


def test_batch_with_one_diverging_run_keeps_the_others():
    x0 = np.array([[0.0, 0.0], [0.0, 2000.0], [0.5, -0.3]])  # run 1 falls through 100 m
    batch = simulate(PID(P), Step(final=-1.0), 2.0, x0=x0, record_step=0.01)
    assert batch.diverged.tolist() == [False, True, False]
    assert np.isnan(batch.divergence_time[[0, 2]]).all()
    assert 0.0 < batch.divergence_time[1] < 0.1
    for i in (0, 2):
        assert_same_run(batch.run(i), simulate(PID(P), Step(final=-1.0), 2.0, x0=x0[i],
                                               record_step=0.01))  # fmt: skip
    lone = simulate(PID(P), Step(final=-1.0), 2.0, x0=x0[1], record_step=0.01)
    _check_diverged(lone)
    _check_diverged(batch.run(1))
    assert batch.run(1).divergence_time == lone.divergence_time
    np.testing.assert_allclose(batch.run(1).state, lone.state, rtol=1e-10, equal_nan=True)


@pytest.mark.parametrize("batch_size", [None, 2])
def test_divergence_between_controller_samples_and_at_the_end_is_caught(batch_size):
    # The controller runs every 0.1 s, but no record beyond the bound may be kept as if fine.
    slow = OpenLoop(P, thrust=1e6, sample_time=0.1)
    result = simulate(slow, HOLD, 1.0, batch_size=batch_size)
    assert np.all(result.diverged)
    assert np.all(np.asarray(result.divergence_time) == pytest.approx(0.012))
    assert np.nanmax(np.abs(result.z)) <= 100.0
    # One controller sample only (t = 0): the final state is checked too.
    once = OpenLoop(P, thrust=1e6, sample_time=1.0)
    result = simulate(once, HOLD, 1.0, batch_size=batch_size, record_step=0.5)
    assert np.all(result.diverged)
    assert np.all(np.asarray(result.divergence_time) == pytest.approx(0.5))
    # Free fall crossing the bound during the very last plant step.
    bound = G * 2.0**2 / 2 - 1e-3
    result = simulate(OpenLoop(P, 0.0), HOLD, 2.0, divergence_bound=bound, batch_size=batch_size)
    assert np.all(result.diverged)
    assert np.all(np.asarray(result.divergence_time) == 2.0)
    assert np.isfinite(result.z[..., -2]).all() and np.isnan(result.z[..., -1]).all()


def test_divergence_bound_is_a_setting():
    free = simulate(OpenLoop(P, thrust=0.0), HOLD, 2.0, divergence_bound=10.0)
    # z = g t²/2 reaches 10 m at t = sqrt(20/g) ≈ 1.428 s (checked every controller sample).
    assert free.diverged
    assert free.divergence_time == pytest.approx(math.sqrt(20.0 / G), abs=2e-3)


# ---------------------------------------------------------------------------------------------
# Saturation


@pytest.mark.parametrize("batch_size", [None, 2])
def test_thrust_saturation_keeps_u1_within_limits(batch_size):
    # The SMC with sgn commands more than U1_max and less than 0 (DESIGN.md section 5).
    controller = SMC(P, switching="sgn", dt=1e-3)
    result = simulate(controller, Step(final=-1.0), 1.0, saturate=True, batch_size=batch_size)
    assert result.thrust_limits == (0.0, P.U1_max)
    u1 = result.u1[..., :-1] if batch_size is None else result.u1[:, :-1]
    assert np.all(u1 >= 0.0) and np.all(u1 <= P.U1_max)
    commanded = result.u1_commanded
    assert commanded.max() > P.U1_max and commanded.min() < 0.0  # saturation was active
    np.testing.assert_array_equal(np.clip(commanded, 0.0, P.U1_max), result.u1)
    # time_at_limit counts every controller sample (here = every record) at a limit.
    at_limit = (u1 <= 1e-9) | (u1 >= P.U1_max - 1e-9)
    expected = at_limit.sum(axis=-1) * controller.sample_time
    np.testing.assert_allclose(result.time_at_limit, expected, atol=1e-12)
    assert np.all(np.asarray(result.time_at_limit) > 0.0)
    assert np.all(np.asarray(result.peak_thrust) == P.U1_max)


def test_explicit_thrust_limits_and_no_saturation_by_default():
    free = simulate(PID(P), Step(final=-5.0), 1.0)
    assert free.thrust_limits is None and free.time_at_limit == 0.0
    assert free.u1.max() > 8.0  # unclamped
    limited = simulate(PID(P), Step(final=-5.0), 1.0, thrust_limits=(2.0, 8.0))
    assert limited.thrust_limits == (2.0, 8.0)
    assert limited.u1.max() == 8.0 and limited.u1.min() >= 2.0
    assert limited.time_at_limit > 0.0
    with pytest.raises(SimulationError, match="thrust_limits"):
        simulate(PID(P), Step(final=-5.0), 1.0, thrust_limits=(8.0, 2.0))


# ---------------------------------------------------------------------------------------------
# Settings


def test_controller_sample_time_must_be_a_multiple_of_the_plant_step():
    with pytest.raises(SimulationError) as info:
        simulate(PID(P, dt=0.0015), HOLD, 1.0)
    message = str(info.value)
    assert "controller sample time=0.0015" in message and "plant_step=0.001" in message
    with pytest.raises(SimulationError, match="controller sample time"):
        simulate(PID(P, dt=5e-4), HOLD, 1.0)
    assert issubclass(SimulationError, ValueError)
    # A multiple works and holds the output between samples.
    result = simulate(PID(P, dt=0.01), Step(final=-1.0), 0.1)
    assert np.all(result.u1[:10] == result.u1[0]) and result.u1[10] != result.u1[0]


@pytest.mark.parametrize(
    ("options", "name"),
    [
        ({"duration": 0.0}, "duration"),
        ({"plant_step": -1e-3}, "plant_step"),
        ({"record_step": 0.0015}, "record_step"),
        ({"x0": np.zeros(3)}, "x0"),
        ({"batch_size": 0}, "batch_size"),
        ({"batch_size": 3, "x0": np.zeros((2, 2))}, "batch_size"),
    ],
)
def test_bad_settings_name_themselves(options, name):
    options = {"duration": 1.0, **options}
    with pytest.raises(SimulationError, match=name):
        simulate(PID(P), HOLD, **options)


# ---------------------------------------------------------------------------------------------
# Output


def test_to_csv_round_trips(tmp_path):
    result = simulate(PID(P), Step(final=-1.0), 1.0, record_step=0.01)
    path = result.to_csv(tmp_path / "sub" / "run.csv")
    assert path.exists() and [p.name for p in path.parent.iterdir()] == ["run.csv"]
    with path.open(newline="") as stream:
        rows = list(csv.reader(stream))
    header = rows[0]
    assert header[:5] == ["t", "z", "z_dot", "altitude", "z_ref"]
    assert len(rows) == result.t.size + 1
    for column in ("t", "z", "z_dot", "altitude", "z_ref", "U1"):
        assert column in header
    data = np.genfromtxt(path, delimiter=",", names=True)
    assert data.shape == result.t.shape
    np.testing.assert_array_equal(data["t"], result.t)
    np.testing.assert_array_equal(data["z"], result.z)
    np.testing.assert_array_equal(data["z_dot"], result.z_dot)
    np.testing.assert_array_equal(data["altitude"], result.altitude)
    np.testing.assert_array_equal(data["altitude"], -result.z)
    np.testing.assert_array_equal(data["z_ref"], result.z_ref)
    np.testing.assert_array_equal(data["U1"], result.u1)
    assert all(field != "-0.0" for row in rows for field in row)  # altitude = 0 − z


def test_to_csv_of_a_diverged_run_writes_nan(tmp_path):
    result = simulate(OpenLoop(P, thrust=1e6), HOLD, 0.05)
    data = np.genfromtxt(result.to_csv(tmp_path / "d.csv"), delimiter=",", names=True)
    np.testing.assert_array_equal(np.isnan(data["z"]), np.isnan(result.z))
    assert np.isnan(data["z"][-1])


def test_to_dict_is_strict_json_even_with_nan():
    result = simulate(OpenLoop(P, thrust=1e6), HOLD, 0.05)
    assert np.isnan(result.z).any()
    data = result.to_dict()
    text = json.dumps(data, allow_nan=False)
    back = json.loads(text)
    assert back["diverged"] is True
    assert back["divergence_time"] == pytest.approx(result.divergence_time)
    z = back["series"]["z"]
    assert len(z) == result.t.size
    assert z[-1] is None and z[0] == 0.0
    assert back["vehicle"]["m"] == P.m
    ok = simulate(PID(P), Step(final=-1.0), 0.5)
    back = json.loads(json.dumps(ok.to_dict(), allow_nan=False))
    assert back["divergence_time"] is None and back["diverged"] is False
    np.testing.assert_array_equal(back["series"]["altitude"], ok.altitude)


def test_recorded_reference_is_the_true_reference_not_the_held_one():
    """A 50 ms controller sees a held reference; the record keeps the reference itself, so
    tracking errors are measured against it."""
    from quadanalysis.controllers.pid import PID
    from quadanalysis.references import Trapezoid

    reference = Trapezoid(target=-5.0, rate=1.0, t_start=0.5, hold=1.0)
    result = simulate(PID(QuadParams(), dt=0.05), reference, 3.0)
    z_d, z_d_dot, z_d_ddot = reference(result.t)
    np.testing.assert_array_equal(result.reference[:, 0], z_d)
    np.testing.assert_array_equal(result.reference[:, 1], z_d_dot)
    # Between controller samples the held value would differ on the ramp.
    assert np.any(np.diff(result.reference[520:560, 0]) != 0.0)


def test_batch_progress_reports_monotone_fractions_to_one():
    from quadanalysis.controllers.pid import PID
    from quadanalysis.references import Step

    seen = []
    plain = simulate(PID(QuadParams()), Step(final=-1.0), 2.0, batch_size=3)
    tracked = simulate(PID(QuadParams()), Step(final=-1.0), 2.0, batch_size=3, progress=seen.append)
    assert seen[0] == 0.0 and seen[-1] == 1.0
    assert all(b > a for a, b in zip(seen, seen[1:], strict=False))
    assert 15 <= len(seen) <= 25
    np.testing.assert_array_equal(plain.state, tracked.state)  # reporting changes nothing


# ---------------------------------------------------------------------------------------------
# The specialised float loop (single runs of the laws the kernels cover, without numba)


@pytest.mark.parametrize(
    "make",
    [
        lambda: PID(P),
        lambda: PID(P, derivative_filter=0.01, anti_windup="clamping"),
        lambda: PID(P, anti_windup="back-calculation", dt=5e-3),
        lambda: SMC(P),
        lambda: SMC(P, switching="sat"),
        lambda: SMC(P, switching="tanh"),
        lambda: OpenLoop(P, thrust=7.0),
    ],
)
@pytest.mark.parametrize("saturate", [False, True])
@pytest.mark.parametrize("record_step", [None, 0.002])
def test_float_loop_is_the_generic_loop_exactly(make, saturate, record_step, monkeypatch):
    import quadanalysis.simulate as engine

    reference = Trapezoid(target=-5.0, rate=1.0, t_start=0.5, hold=1.0)
    options = {"saturate": saturate, "jit": False, "record_step": record_step}
    fast = simulate(make(), reference, 6.0, **options)
    monkeypatch.setattr(engine, "_FLOAT_LOOP", False)
    slow = simulate(make(), reference, 6.0, **options)
    for name in ("state", "u", "u1_commanded"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name))
    assert fast.signals.keys() == slow.signals.keys()
    for key in fast.signals:
        np.testing.assert_array_equal(fast.signals[key], slow.signals[key])
    for name in ("peak_thrust", "control_total_variation", "time_at_limit", "divergence_time"):
        np.testing.assert_equal(getattr(fast, name), getattr(slow, name))
    # A diverging run, caught between controller samples as well.
    diverging = [simulate(OpenLoop(P, 1e6, sample_time=0.1), HOLD, 1.0, jit=False)]
    monkeypatch.setattr(engine, "_FLOAT_LOOP", True)
    diverging.append(simulate(OpenLoop(P, 1e6, sample_time=0.1), HOLD, 1.0, jit=False))
    np.testing.assert_array_equal(diverging[0].state, diverging[1].state)
    assert diverging[0].divergence_time == diverging[1].divergence_time == pytest.approx(0.012)


def test_reference_grid_is_shared_read_only_and_any_callable_still_works():
    first = simulate(PID(P), Step(final=-1.0), 0.5)
    second = simulate(PID(P), Step(final=-1.0), 0.5)  # an equal reference: the same grid
    assert not first.reference.flags.writeable and not first.t.flags.writeable
    np.testing.assert_array_equal(first.reference, second.reference)
    np.testing.assert_array_equal(first.z, second.z)

    def ramp(t):  # a plain callable, evaluated every time
        t = np.asarray(t, dtype=float)
        return -0.5 * t, np.full_like(t, -0.5), np.zeros_like(t)

    by_callable = simulate(PID(P), ramp, 0.5, record_step=0.01)
    np.testing.assert_array_equal(by_callable.z_ref, -0.5 * by_callable.t)
    assert by_callable.z[-1] < 0.0


def _bits(values):
    # the float64 bit patterns: equal arrays with a -0.0 where the other has 0.0 differ here
    return np.ascontiguousarray(values, dtype=float).view(np.uint64)


def _assert_identical(fast, slow):
    for name in ("state", "u", "u1_commanded"):
        np.testing.assert_array_equal(_bits(getattr(fast, name)), _bits(getattr(slow, name)))
    assert fast.signals.keys() == slow.signals.keys()
    for key in fast.signals:
        np.testing.assert_array_equal(_bits(fast.signals[key]), _bits(slow.signals[key]))
    for name in ("peak_thrust", "control_total_variation", "time_at_limit", "divergence_time"):
        np.testing.assert_equal(getattr(fast, name), getattr(slow, name))
    assert fast.diverged == slow.diverged


@pytest.mark.parametrize(
    "make",
    [
        lambda: PID(P),
        lambda: PID(P, Kp=2.0, Ki=0.5, Kd=1.0),
        lambda: SMC(P),
        lambda: SMC(P, switching="sat"),
        lambda: SMC(P, switching="tanh"),
    ],
)
@pytest.mark.parametrize(
    "case",
    [
        "step",
        "trapezoid",
        "falls mid-run",
        "falls at the end",
        "falls after a look",
        "leaves the band and comes back",
        "overflows",
    ],
)
def test_lean_loop_is_the_float_loop_exactly(make, case, monkeypatch):
    import quadanalysis.simulate as engine

    reference, duration = Step(final=-1.0), 3.0
    options: dict = {"jit": False}
    if case == "trapezoid":
        reference, duration = Trapezoid(target=-5.0, rate=1.0, t_start=0.5, hold=1.0), 6.0
    elif case.startswith("falls"):
        # twenty times the nominal mass: the vehicle drops out of a 1.5 m band
        options.update(plant=HoverPlant(P, mass=20.0 * P.m), divergence_bound=1.5)
        if case == "falls at the end":  # the run ends at the step that leaves the band
            duration = simulate(make(), reference, 3.0, **options).divergence_time
        elif case == "falls after a look":
            # a band the fall leaves only after 1.5 s: past the loop's first look at the state
            free = simulate(make(), reference, 3.0, **{**options, "divergence_bound": math.inf})
            options["divergence_bound"] = np.abs(free.z - free.z_ref)[:1501].max()
    elif case == "leaves the band and comes back":
        # a kick: |z| grows, then the law brings it back; the band is half the excursion
        reference, options["x0"] = HOLD, (0.0, 3.0)
        options["divergence_bound"] = 0.5 * np.abs(simulate(make(), HOLD, 3.0, **options).z).max()
    elif case == "overflows":
        # a vehicle 1e5 times too light: the loop gain is unstable, the state overflows to inf
        # and NaN, and only non-finiteness stops the run (no band)
        options.update(plant=HoverPlant(P, mass=1e-5 * P.m), divergence_bound=math.inf)
    lean = simulate(make(), reference, duration, **options)
    monkeypatch.setattr(engine, "_LEAN_LOOP", False)
    float_loop = simulate(make(), reference, duration, **options)
    monkeypatch.setattr(engine, "_FLOAT_LOOP", False)
    generic = simulate(make(), reference, duration, **options)
    _assert_identical(lean, float_loop)
    _assert_identical(lean, generic)
    if case in ("step", "trapezoid"):
        assert not lean.diverged
    else:
        assert lean.diverged and 0.0 < lean.divergence_time <= duration
        assert np.isfinite(lean.z).sum() == round(lean.divergence_time / 1e-3)
    if case == "falls at the end":
        assert lean.divergence_time == pytest.approx(duration)
        assert np.isfinite(lean.z[:-1]).all() and math.isnan(lean.z[-1])
    elif case == "falls after a look":
        assert lean.divergence_time > engine._LEAN_CHUNK * 1e-3
    elif case == "leaves the band and comes back":
        # out at the divergence, back in the band later (the run was not ended by a look)
        z = simulate(make(), HOLD, 3.0, x0=(0.0, 3.0), jit=False).z
        step = round(lean.divergence_time / 1e-3)
        assert abs(z[step]) > options["divergence_bound"] >= abs(z[-1])
    elif case == "overflows":
        assert np.nanmax(np.abs(lean.z)) > 1e250  # the last finite states before the overflow


@settings(deadline=None, max_examples=40)
@given(
    law=st.sampled_from(["pid", "sgn", "sat", "tanh"]),
    gains=st.tuples(*[st.floats(0.1, 20.0)] * 3),
    x0=st.tuples(st.sampled_from([0.0, -0.0, -1.0, 0.3]), st.sampled_from([0.0, -0.0, 2.0])),
    final=st.sampled_from([0.0, -1.0, -3.0]),
    mass=st.sampled_from([1.0, 0.5, 3.0, 20.0]),
    bound=st.sampled_from([math.inf, 100.0, 2.0]),
)
# z = −0.0 on z_d = 0: the first error is −0.0, and the integral 0.0 + (−0.0) = 0.0
@example(law="pid", gains=(1.0, 1.0, 1.0), x0=(-0.0, 0.0), final=0.0, mass=1.0, bound=100.0)
def test_lean_loop_is_the_float_loop_exactly_for_any_law_vehicle_and_start(
    law, gains, x0, final, mass, bound
):
    import quadanalysis.simulate as engine

    def make():
        if law == "pid":
            return PID(P, Kp=gains[0], Ki=gains[1], Kd=gains[2])
        return SMC(P, Ka=gains[0], Kb=gains[1], c=gains[2], switching=law)

    options = {"jit": False, "x0": x0, "plant": HoverPlant(P, mass=mass * P.m),
               "divergence_bound": bound}  # fmt: skip
    lean = simulate(make(), Step(final=final), 2.0, **options)
    engine._LEAN_LOOP = False  # not monkeypatch: a function-scoped fixture under hypothesis
    try:
        float_loop = simulate(make(), Step(final=final), 2.0, **options)
    finally:
        engine._LEAN_LOOP = True
    _assert_identical(lean, float_loop)


def test_only_a_reference_at_rest_to_the_bit_takes_the_still_lean_loop(monkeypatch):
    import quadanalysis.simulate as engine

    assert engine._all_positive_zero(np.zeros(5))
    for values in ([0.0, -0.0], [0.0, math.nan], [0.0, 1e-300], [0.0, math.inf]):
        assert not engine._all_positive_zero(np.array(values))
    assert engine._all_positive_zero(np.zeros((4, 3))[:, 1])  # a column of the table

    def at_rest(sign):
        def reference(t):
            t = np.asarray(t, dtype=float)
            return np.full_like(t, -1.0), np.full_like(t, sign * 0.0), np.zeros_like(t)

        return reference

    for make, law in ((lambda: PID(P), "pid-plain"), (lambda: SMC(P, switching="tanh"), "smc")):
        switch = 2.0 if law == "smc" else -1.0
        runs = {}
        for sign in (1.0, -1.0):
            monkeypatch.setattr(engine, "_LEAN_LOOPS", {})
            runs[sign] = simulate(make(), at_rest(sign), 2.0, jit=False, x0=(-1.0, -0.0))
            # +0.0 takes the still loop; -0.0 does not (x - (-0.0) is +0.0 for x = -0.0)
            assert list(engine._LEAN_LOOPS) == [(law, switch, sign > 0)]
        monkeypatch.setattr(engine, "_LEAN_LOOP", False)
        for sign, lean in runs.items():
            slow = simulate(make(), at_rest(sign), 2.0, jit=False, x0=(-1.0, -0.0))
            _assert_identical(lean, slow)
        monkeypatch.setattr(engine, "_LEAN_LOOP", True)
    monkeypatch.setattr(engine, "_LEAN_LOOPS", {})
    assert simulate(SMC(P, switching="tanh"), Step(final=-1.0), 0.5, jit=False).engine == "python"
    assert ("smc", 2.0, True) in engine._LEAN_LOOPS  # a step is at rest: the still loop


@pytest.mark.parametrize("law", ["pid-plain", "smc"])
def test_lean_loop_stops_a_run_out_of_the_band_at_its_next_look(law):
    import quadanalysis.simulate as engine
    from quadanalysis import compiled

    controller = PID(P) if law == "pid-plain" else SMC(P, switching="tanh")
    spec = compiled.law_spec(controller, HoverPlant(P))
    n_steps = 20_000
    references = [[-1.0] * (n_steps + 1), [0.0] * (n_steps + 1), [0.0] * (n_steps + 1)]
    loop = engine._lean_loop(law, spec[1][3] if law == "smc" else -1.0)
    arguments = (spec[1].tolist(), 1.5, 20.0 * P.m, P.g, 1e-3, math.tanh)
    falling = loop(0.0, 0.0, n_steps, *references, *arguments)
    fallen = simulate(controller, Step(final=-1.0), 20.0, jit=False,
                      plant=HoverPlant(P, mass=20.0 * P.m), divergence_bound=1.5)  # fmt: skip
    step = round(fallen.divergence_time / 1e-3)
    # the loop ran on to its first look after the divergence, and stopped there
    assert step < len(falling) <= step + engine._LEAN_CHUNK
    assert len(falling) % engine._LEAN_CHUNK == 0
    # in the band, the run goes to its end
    arguments = (spec[1].tolist(), 1.5, P.m, P.g, 1e-3, math.tanh)
    assert len(loop(0.0, 0.0, n_steps, *references, *arguments)) == n_steps


@pytest.mark.parametrize("make", [lambda: PID(P), lambda: SMC(P, switching="tanh")])
def test_a_held_lean_result_is_never_written_over_and_a_dropped_one_is_reused(make, monkeypatch):
    # The lean path computes in pooled blocks (compiled._RECORD_POOL): a block whose arrays
    # someone still holds is never handed out again; a dropped one is, for the next run.
    from quadanalysis import compiled

    monkeypatch.setattr(compiled, "_RECORD_POOL", compiled._RecordPool())
    first = simulate(make(), Step(final=-1.0), 2.0, jit=False)
    kept, z_view = first.state.copy(), first.z
    del first
    second = simulate(make(), Step(final=-3.0), 2.0, jit=False)
    assert not np.shares_memory(second.state, z_view)
    np.testing.assert_array_equal(z_view, kept[:, 0])
    address = second.state.ctypes.data
    del second
    third = simulate(make(), Step(final=-2.0), 2.0, jit=False)
    assert third.state.ctypes.data == address
    import quadanalysis.simulate as engine

    monkeypatch.setattr(engine, "_LEAN_LOOP", False)
    _assert_identical(third, simulate(make(), Step(final=-2.0), 2.0, jit=False))


@pytest.mark.parametrize("make", [lambda: PID(P), lambda: SMC(P, switching="tanh")])
def test_a_run_shorter_than_half_a_plant_step_is_one_sample_on_every_path(make, monkeypatch):
    import quadanalysis.simulate as engine

    runs = [simulate(make(), Step(final=-1.0), 1e-13, jit=False)]
    monkeypatch.setattr(engine, "_FLOAT_LOOP", False)
    runs.append(simulate(make(), Step(final=-1.0), 1e-13, jit=False))
    for run in runs:
        assert run.state.shape == (1, 2) and run.u1_commanded[0] > 0.0  # the first sample's
    _assert_identical(runs[0], runs[1])
