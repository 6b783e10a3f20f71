"""The frame and rotor conventions of the RotorPy cross-check that need no RotorPy.

References: scipy's ``Rotation`` for the frames, and the paper's own mixing (DESIGN.md section 4)
for the rotor positions and spin directions.
"""

from __future__ import annotations

import json
import math
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from quadanalysis import xval
from quadanalysis.model import mixing_matrix, rotor_inputs
from quadanalysis.params import QuadParams

P = QuadParams()
SYMMETRIC = P  # OS4 has Ixx = Iyy
ASYMMETRIC = QuadParams(Ixx=5.0e-3, Iyy=7.5e-3, Izz=1.3e-2)


def vehicle(params: QuadParams, frame_yaw: float) -> xval.Vehicle:
    return xval.Vehicle("test", params, frame_yaw, xval.rotorpy_quad_params(params, frame_yaw))


def random_state(rng: np.random.Generator) -> np.ndarray:
    x = rng.uniform(-3.0, 3.0, 12)
    x[[0, 2, 4]] = rng.uniform([-3.0, -1.4, -3.0], [3.0, 1.4, 3.0])
    return x


def test_flip_is_a_half_turn_about_x_and_maps_zyx_angles():
    np.testing.assert_allclose(xval.FLIP, Rotation.from_euler("x", math.pi).as_matrix(), atol=1e-15)
    rng = np.random.default_rng(0)
    for _ in range(20):
        phi, theta, psi = rng.uniform(-1.5, 1.5, 3)
        ours = Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix()
        flipped = Rotation.from_euler("ZYX", [-psi, -theta, phi]).as_matrix()
        np.testing.assert_allclose(xval.FLIP @ ours @ xval.FLIP, flipped, atol=1e-15)


def test_plus_layout_state_maps_to_the_documented_quaternion_and_back():
    rng = np.random.default_rng(1)
    plus = vehicle(P, 0.0)
    for _ in range(20):
        x = random_state(rng)
        state = xval.to_rotorpy_state(x, plus, np.arange(4.0))
        expected = Rotation.from_euler("ZYX", [-x[4], -x[2], x[0]]).as_quat()
        assert abs(abs(float(np.dot(state["q"], expected))) - 1.0) < 1e-14  # q and −q alike
        np.testing.assert_allclose(state["x"], [x[8], -x[10], -x[6]], atol=0)
        np.testing.assert_allclose(state["v"], [x[9], -x[11], -x[7]], atol=0)
        np.testing.assert_allclose(state["w"], [x[1], -x[3], -x[5]], atol=0)
        back = xval.from_rotorpy_state(state, plus)
        np.testing.assert_allclose(back, x, atol=1e-12)


@pytest.mark.parametrize("frame_yaw", [math.pi / 4, 0.3, -2.0])
def test_turned_frame_state_round_trips(frame_yaw):
    rng = np.random.default_rng(2)
    turned = vehicle(SYMMETRIC, frame_yaw)
    for _ in range(10):
        x = random_state(rng)
        state = xval.to_rotorpy_state(x, turned, np.ones(4))
        np.testing.assert_allclose(np.linalg.norm(state["q"]), 1.0, rtol=1e-15)
        np.testing.assert_allclose(xval.from_rotorpy_state(state, turned), x, atol=1e-12)
        # the body turn changes the body rates but not the world-frame quantities
        plus = xval.to_rotorpy_state(x, vehicle(SYMMETRIC, 0.0), np.ones(4))
        np.testing.assert_array_equal(state["x"], plus["x"])
        np.testing.assert_allclose(
            Rotation.from_quat(state["q"]).apply([0.0, 0.0, 1.0]),
            Rotation.from_quat(plus["q"]).apply([0.0, 0.0, 1.0]),
            atol=1e-14,
        )  # the thrust axis is shared by both body frames


def test_rotor_positions_follow_the_signs_of_u2_and_u3():
    # Thrust b Ω² along −z_FRD at r gives the moment r × F = (−r_y T, r_x T, 0): U2 = b(Ω4² − Ω2²)
    # puts rotor 4 at y = −l (left), U3 = b(Ω1² − Ω3²) puts rotor 1 at x = +l (front).
    quad = xval.rotorpy_quad_params(P)
    positions = np.array([quad["rotor_pos"][f"r{i}"] for i in (1, 2, 3, 4)])
    frd = positions @ xval.FLIP  # back to FRD
    mixing = mixing_matrix(P)
    for i in range(4):
        force = np.array([0.0, 0.0, -P.b])  # thrust per unit Ω², FRD
        moment = np.cross(frd[i], force)
        np.testing.assert_allclose(moment[:2], P.l * mixing[1:3, i], atol=1e-18)
    np.testing.assert_allclose(
        positions, P.l * np.array([[1, 0, 0], [0, -1, 0], [-1, 0, 0], [0, 1, 0]]), atol=0
    )


def test_spin_directions_come_from_u4_and_oppose_eq_6():
    # Each rotor's reaction torque on the body opposes its spin: the sign of rotor i in U4's
    # row is minus its spin about +z_FRD.
    spins = -np.sign(mixing_matrix(P)[3])
    np.testing.assert_array_equal(spins, xval.SPIN_DIRECTIONS)
    rng = np.random.default_rng(3)
    omega = rng.uniform(100.0, 300.0, (10, 4))
    _, omega_r = rotor_inputs(omega, P)
    np.testing.assert_allclose(omega_r, -(omega @ spins), rtol=0, atol=1e-12)
    assert xval._omega_r_sign(P) == -1


def test_quad_params_carry_the_vehicle_and_turn_the_inertia():
    quad = xval.rotorpy_quad_params(ASYMMETRIC, 0.0)
    assert (quad["mass"], quad["k_eta"], quad["k_m"]) == (ASYMMETRIC.m, ASYMMETRIC.b, ASYMMETRIC.d)
    assert (quad["Ixx"], quad["Iyy"], quad["Izz"]) == (5.0e-3, 7.5e-3, 1.3e-2)
    assert quad["Ixy"] == quad["Ixz"] == quad["Iyz"] == 0.0
    assert quad["rotor_speed_max"] == pytest.approx(10.0 * ASYMMETRIC.hover_rotor_speed)
    turned = xval.rotorpy_quad_params(ASYMMETRIC, math.pi / 4)
    # a turn by 45° mixes Ixx and Iyy: Ixy = ±(Iyy − Ixx)/2 about the turned axes
    assert turned["Ixx"] == pytest.approx(6.25e-3, rel=1e-12)
    assert abs(turned["Ixy"]) == pytest.approx(1.25e-3, rel=1e-12)


@pytest.mark.parametrize(
    ("params", "frame_yaw"),
    [(ASYMMETRIC, 0.0), (SYMMETRIC, math.pi / 4), (SYMMETRIC, 0.3), (ASYMMETRIC, math.pi / 4)],
)
def test_params_from_quad_params_inverts_the_construction(params, frame_yaw):
    back, angle = xval.params_from_quad_params(xval.rotorpy_quad_params(params, frame_yaw))
    assert angle == pytest.approx(frame_yaw, abs=1e-15)
    for name in ("m", "l", "Ixx", "Iyy", "Izz", "b", "d", "g"):
        assert getattr(back, name) == pytest.approx(getattr(params, name), rel=1e-12)
    assert back.Jr == 0.0


def test_params_from_quad_params_refuses_other_layouts():
    good = xval.rotorpy_quad_params(P)
    mirrored = dict(good, rotor_pos={**good["rotor_pos"], "r2": good["rotor_pos"]["r4"],
                                     "r4": good["rotor_pos"]["r2"]})  # fmt: skip
    with pytest.raises(ValueError, match="rotor_pos"):
        xval.params_from_quad_params(mirrored)
    with pytest.raises(ValueError, match="rotor_directions"):
        xval.params_from_quad_params(dict(good, rotor_directions=-xval.SPIN_DIRECTIONS))
    with pytest.raises(ValueError, match="diagonal"):
        xval.params_from_quad_params(dict(good, Ixy=1e-3))
    with pytest.raises(ValueError, match="num_rotors"):
        xval.params_from_quad_params(dict(good, num_rotors=6))


def test_conventions_are_plain_rows():
    rows = xval.conventions()
    assert {"world frame", "body frame", "attitude", "spin directions", "Ω_r sign"} <= {
        row["quantity"] for row in rows
    }
    assert all(set(row) == {"quantity", "ours", "rotorpy"} for row in rows)
    json.dumps(rows)


def test_without_rotorpy_the_cross_check_says_how_to_get_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "rotorpy", None)  # makes its import fail
    assert xval.rotorpy_available() is False
    with pytest.raises(xval.RotorPyUnavailable, match=r"quadanalysis\[xval\]"):
        xval.cross_check()
    with pytest.raises(ImportError):
        xval.crazyflie_vehicle()
