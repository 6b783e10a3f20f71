"""The 6-DOF model against RotorPy, an independently written simulator (optional extra xval).

Skipped without RotorPy. Tolerances: accelerations to a few dozen rounding errors of their
size; trajectories to the integrators' tolerance (DOP853 at rtol 1e-11 on both sides).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

pytest.importorskip("rotorpy")

from rotorpy.vehicles.crazyflie_params import quad_params as crazyflie_params  # noqa: E402

from quadanalysis import xval  # noqa: E402
from quadanalysis.params import QuadParams  # noqa: E402

EPS = np.finfo(float).eps


@pytest.fixture(scope="module")
def result() -> xval.CrossCheck:
    return xval.cross_check()


def test_rotorpy_is_reported_available(result):
    assert xval.rotorpy_available()
    assert result.rotorpy_version == xval.rotorpy_version()
    assert int(result.rotorpy_version.split(".")[0]) >= 3


def test_crazyflie_is_the_plus_model_turned_by_45_degrees():
    params, frame_yaw = xval.params_from_quad_params(crazyflie_params)
    assert frame_yaw == pytest.approx(math.pi / 4, abs=1e-12)
    assert (params.m, params.l, params.b, params.d) == (0.03, pytest.approx(0.043), 2.3e-8, 7.8e-10)
    assert (params.Ixx, params.Iyy, params.Izz) == (1.43e-5, 1.43e-5, 2.89e-5)
    rebuilt = xval.rotorpy_quad_params(params, frame_yaw)
    for key in ("r1", "r2", "r3", "r4"):
        np.testing.assert_allclose(
            rebuilt["rotor_pos"][key], crazyflie_params["rotor_pos"][key], atol=1e-12
        )
    np.testing.assert_array_equal(rebuilt["rotor_directions"], crazyflie_params["rotor_directions"])


@pytest.mark.parametrize("name", ["os4", "crazyflie"])
def test_accelerations_agree_to_rounding(result, name):
    check = result.vehicle(name).acceleration
    assert check.n_states >= 40
    assert check.translational_error <= 64 * EPS * check.translational_scale
    assert check.angular_error <= 64 * EPS * check.angular_scale
    # the random states are not trivial: tilted, spinning, unbalanced rotors
    assert check.translational_scale > 9.0 and check.angular_scale > 50.0


def test_gyroscopic_term_and_the_sign_of_eq_6(result):
    os4 = result.vehicle("os4").acceleration
    assert os4.rotor_inertia == QuadParams().Jr
    # what RotorPy leaves out is not negligible at these rates: about a tenth of ω̇
    assert 0.05 < os4.gyroscopic_relative < 0.3
    assert os4.omega_r_sign == -1
    # the spin-consistent Ω_r reproduces an explicit body-plus-rotors model; eq. (6)'s is off
    # by twice the gyroscopic term
    assert os4.spin_consistent_error <= 64 * EPS * os4.angular_scale
    assert os4.paper_sign_error == pytest.approx(2.0 * os4.gyroscopic_max, rel=1e-9)
    crazyflie = result.vehicle("crazyflie").acceleration
    assert crazyflie.rotor_inertia == crazyflie.gyroscopic_max == 0.0


@pytest.mark.parametrize("name", ["os4", "crazyflie"])
@pytest.mark.parametrize(("run", "axis", "angle"), [("roll", 0, 0.25), ("pitch", 1, 0.25),
                                                    ("yaw", 2, 0.125)])  # fmt: skip
def test_single_axis_runs_agree_and_follow_the_closed_form(result, name, run, axis, angle):
    check = result.vehicle(name).trajectory(run)
    assert check.attitude_error_exact < 1e-11
    assert check.attitude_error_paper < 1e-11  # one axis from rest: both kinematics are exact
    assert check.position_error_exact < 1e-9
    assert check.rate_error < 1e-11
    assert check.drift == (0.0, 0.0, 0.0)
    # constant angular acceleration α from rest: angle = α t² / 2 (2 or 1 rad/s², 0.5 s)
    expected = np.zeros(3)
    expected[axis] = angle
    np.testing.assert_allclose(check.final_euler, expected, atol=1e-11)


@pytest.mark.parametrize("name", ["os4", "crazyflie"])
def test_three_axis_run_measures_the_paper_kinematics(result, name):
    check = result.vehicle(name).trajectory("three-axis")
    assert check.duration == 0.5
    assert check.attitude_error_exact < 1e-10
    assert check.position_error_exact < 1e-9
    # the paper's Euler-rates-as-body-rates: degrees off in 0.5 s, ψ the most
    assert check.attitude_error_paper > math.radians(1.0)
    assert check.position_error_paper > 1e-4
    assert abs(check.drift[2]) > math.radians(1.0)
    assert abs(check.drift[2]) == max(abs(v) for v in check.drift)


def test_gyroscopic_drift_of_the_os4(result):
    three_axis = result.vehicle("os4").trajectory("three-axis")
    assert three_axis.gyroscopic_drift > math.radians(0.5)
    assert result.vehicle("os4").trajectory("yaw").gyroscopic_drift == 0.0  # no rate to couple
    assert result.vehicle("crazyflie").trajectory("three-axis").gyroscopic_drift == 0.0


def _discrete_pid_altitude(climb: float, mass: float, gains, dt: float, steps: int) -> float:
    """The level loop in closed form: exact ZOH of z̈ = −u/m (hover thrust cancels gravity)
    with the backward-Euler PID of eq. (19); altitude after ``steps`` samples, m."""
    kp, ki, kd = gains
    z, z_dot, integral = 0.0, 0.0, 0.0
    for _ in range(steps):
        error = z + climb
        integral += ki * dt * error
        accel = -(kp * error + kd * z_dot + integral) / mass
        z, z_dot = z + dt * z_dot + 0.5 * dt * dt * accel, z_dot + dt * accel
    return -z


@pytest.mark.parametrize("name", ["os4", "crazyflie"])
def test_pid_loop_on_rotorpy_matches_ours(result, name):
    level, tilted = result.vehicle(name).pid
    for check in (level, tilted):
        assert not check.clipped and check.peak_rotor_speed < check.rotor_speed_max
        assert check.altitude_error_exact < 1e-11
        assert check.attitude_error_exact < 1e-10
    assert level.altitude_error_paper < 1e-11  # level: the kinematics do not matter
    assert tilted.initial_attitude == (0.1, -0.1, 0.2)
    assert tilted.attitude_error_paper > 1e-3
    steps = round(level.duration / level.sample_time)
    mass = result.vehicle(name).params["m"]
    expected = _discrete_pid_altitude(level.climb, mass, level.gains, level.sample_time, steps)
    assert level.final_altitude == pytest.approx(expected, abs=1e-10)


def test_pid_gains_keep_the_paper_closed_loop(result):
    os4, crazyflie = (result.vehicle(name).pid[0] for name in ("os4", "crazyflie"))
    assert os4.gains == (8.85, 1.65, 5.06)  # Table 1
    ratio = result.vehicle("crazyflie").params["m"] / result.vehicle("os4").params["m"]
    np.testing.assert_allclose(crazyflie.gains, np.array(os4.gains) * ratio, rtol=1e-15)
    # same normalized response: final altitude / climb alike on both vehicles
    assert crazyflie.final_altitude / crazyflie.climb == pytest.approx(
        os4.final_altitude / os4.climb, rel=1e-9
    )


def test_to_dict_is_plain_json(result):
    data = result.to_dict()
    text = json.dumps(data)
    assert json.loads(text) == data
    assert [v["name"] for v in data["vehicles"]] == ["os4", "crazyflie"]
    assert data["vehicles"][1]["layout"] == "X"
    assert {"translational_error", "gyroscopic_max", "omega_r_sign"} <= set(
        data["vehicles"][0]["acceleration"]
    )
    assert data["conventions"] == xval.conventions()


def test_cross_check_refuses_bad_arguments():
    with pytest.raises(ValueError, match="unknown"):
        xval.cross_check(vehicles=("hummingbird",))
    with pytest.raises(ValueError, match="n_states"):
        xval.cross_check(n_states=0)
