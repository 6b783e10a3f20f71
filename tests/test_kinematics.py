"""Tests of the attitude kinematics option of the 6-DOF model (``kinematics="paper" | "exact"``).

The references are independent of the model's code: scipy's ``Rotation`` for the ZYX Euler
angles, and a rotation-matrix formulation of the rigid body (Ṙ = R [ω]×, Euler's equations)
integrated with ``solve_ivp``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from quadanalysis.model import (
    EXACT_STATE_NAMES,
    MIN_COS_THETA,
    GimbalLockError,
    body_rates_from_euler_rates,
    euler_rates_from_body_rates,
    full_dynamics,
    full_nlsys,
    full_rhs,
    to_body_rates,
    to_euler_rates,
)
from quadanalysis.params import QuadParams
from quadanalysis.simulate import FullPlant, OpenLoop, simulate

P = QuadParams()
#: Three distinct moments of inertia, so that torque-free motion is a genuine tumble.
ASYMMETRIC = QuadParams(Ixx=5.0e-3, Iyy=7.5e-3, Izz=1.3e-2, Jr=0.0)
TIGHT = {"method": "DOP853", "rtol": 1e-12, "atol": 1e-12}


def rotation_ned(phi: float, theta: float, psi: float) -> np.ndarray:
    """Body-to-world rotation of ZYX Euler angles, from scipy (not from the model)."""
    return Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix()


def paper_rhs_as_before(x: np.ndarray, u: np.ndarray, p: QuadParams, omega_r) -> np.ndarray:
    """The right-hand side as it was before the kinematics option, operation for operation, so
    that the default can be compared bit for bit."""
    phi, phi_dot, theta, theta_dot, psi, psi_dot, _z, z_dot, _x, x_dot, _y, y_dot = x.T
    s_phi, c_phi = np.sin(phi), np.cos(phi)
    s_theta, c_theta = np.sin(theta), np.cos(theta)
    s_psi, c_psi = np.sin(psi), np.cos(psi)
    thrust_per_mass = u[:, 0] / p.m
    return np.stack(
        [
            phi_dot,
            p.b1 * u[:, 1] - p.a2 * theta_dot * omega_r + p.a1 * theta_dot * psi_dot,
            theta_dot,
            p.b2 * u[:, 2] + p.a4 * phi_dot * omega_r + p.a3 * phi_dot * psi_dot,
            psi_dot,
            p.b3 * u[:, 3] + p.a5 * phi_dot * theta_dot,
            z_dot,
            p.g - thrust_per_mass * (c_phi * c_theta),
            x_dot,
            -thrust_per_mass * (s_phi * s_psi + c_phi * c_psi * s_theta),
            y_dot,
            -thrust_per_mass * (c_phi * s_psi * s_theta - c_psi * s_phi),
        ],
        axis=-1,
    )


def random_states(n: int, seed: int, max_angle: float = 1.2) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = rng.uniform(-3.0, 3.0, (n, 12))
    x[:, [0, 2, 4]] = rng.uniform(-max_angle, max_angle, (n, 3))
    u = rng.uniform(-5.0, 15.0, (n, 4))
    return x, u


# ---------------------------------------------------------------- the default is unchanged


def test_paper_mode_is_the_default_bit_for_bit():
    x, u = random_states(200, seed=1)
    omega_r = np.random.default_rng(2).uniform(-400.0, 400.0, 200)
    before = paper_rhs_as_before(x, u, P, omega_r)
    np.testing.assert_array_equal(full_dynamics(x, u, P, omega_r), before)
    np.testing.assert_array_equal(full_dynamics(x, u, P, omega_r, kinematics="paper"), before)
    # the engine's scalar path
    for i in range(5):
        scalar = full_rhs(tuple(float(v) for v in x[i]), *map(float, u[i]), P, float(omega_r[i]))
        np.testing.assert_array_equal(np.array(scalar), before[i])


def test_engine_default_plant_is_the_paper_plant_bit_for_bit():
    x0 = np.zeros(12)
    x0[[0, 1, 2, 3, 5]] = [0.2, 1.0, -0.3, 0.5, 2.0]
    runs = [
        simulate(
            OpenLoop(P, thrust=1.05 * P.hover_thrust),
            lambda t: (0.0, 0.0, 0.0),
            0.3,
            plant=plant,
            x0=x0,
        )
        for plant in (FullPlant(P, omega_r=50.0), FullPlant(P, 50.0, kinematics="paper"))
    ]
    np.testing.assert_array_equal(runs[0].state, runs[1].state)
    assert "kinematics" not in FullPlant(P).describe()
    assert FullPlant(P, kinematics="exact").describe()["kinematics"] == "exact"


def test_unknown_kinematics_are_refused():
    x, u = random_states(1, seed=3)
    with pytest.raises(ValueError, match="kinematics='small'"):
        full_dynamics(x, u, P, kinematics="small")
    with pytest.raises(ValueError, match="allowed: 'paper', 'exact'"):
        FullPlant(P, kinematics="Exact")
    with pytest.raises(ValueError, match="kinematics"):
        full_nlsys(P, kinematics=None)


# ---------------------------------------------------------------- the rate maps


def test_body_rates_match_the_rotation_matrix_derivative():
    # ω× = Rᵀ Ṙ with Ṙ by central differences of scipy's ZYX rotation along a smooth path
    rng = np.random.default_rng(4)
    for _ in range(20):
        eta = rng.uniform([-1.2, -1.2, -3.0], [1.2, 1.2, 3.0])
        eta_dot = rng.uniform(-2.0, 2.0, 3)
        h = 1e-6
        r_plus = rotation_ned(*(eta + h * eta_dot))
        r_minus = rotation_ned(*(eta - h * eta_dot))
        omega_hat = rotation_ned(*eta).T @ (r_plus - r_minus) / (2 * h)
        expected = np.array([omega_hat[2, 1], omega_hat[0, 2], omega_hat[1, 0]])
        got = body_rates_from_euler_rates(eta[0], eta[1], *eta_dot)
        np.testing.assert_allclose(np.array(got), expected, atol=1e-8)
        back = euler_rates_from_body_rates(eta[0], eta[1], *got)
        np.testing.assert_allclose(np.array(back), eta_dot, rtol=1e-12, atol=1e-12)


def test_state_conversions_round_trip_and_touch_only_the_rate_slots():
    x, _ = random_states(50, seed=5)
    body = to_body_rates(x)
    np.testing.assert_array_equal(np.delete(body, [1, 3, 5], axis=1), np.delete(x, [1, 3, 5], 1))
    np.testing.assert_allclose(to_euler_rates(body), x, rtol=1e-12, atol=1e-12)
    level = x.copy()
    level[:, [0, 2]] = 0.0
    np.testing.assert_allclose(to_body_rates(level)[:, [1, 3, 5]], level[:, [1, 3, 5]], atol=0)


def test_exact_mode_off_level_follows_the_closed_form():
    # θ = 60°, φ = 0, a pure body yaw rate r: ψ̇ = r / cos θ = 2 r and φ̇ = r tan θ = √3 r
    x = np.zeros(12)
    x[2], x[5] = math.pi / 3, 0.7
    exact = full_dynamics(x, np.zeros(4), P, kinematics="exact")
    np.testing.assert_allclose(exact[[0, 2, 4]], [0.7 * math.sqrt(3), 0.0, 1.4], rtol=1e-14)
    paper = full_dynamics(x, np.zeros(4), P)
    np.testing.assert_allclose(paper[[0, 2, 4]], [0.0, 0.0, 0.7], atol=0)
    # φ = 90°, a body pitch rate q turns into yaw: θ̇ = q cos φ = 0, ψ̇ = q sin φ / cos θ = q
    x = np.zeros(12)
    x[0], x[3] = math.pi / 2, 0.4
    exact = full_dynamics(x, np.zeros(4), P, kinematics="exact")
    np.testing.assert_allclose(exact[[0, 2, 4]], [0.0, 0.0, 0.4], atol=1e-15)


def test_exact_and_paper_agree_at_level_and_to_first_order_near_it():
    x, u = random_states(100, seed=6)
    omega_r = 123.0
    level = x.copy()
    level[:, [0, 2]] = 0.0
    np.testing.assert_array_equal(
        full_dynamics(level, u, P, omega_r, "exact"), full_dynamics(level, u, P, omega_r)
    )
    # the rate rows and the translational rows never depend on the choice
    for eps in (1e-2, 1e-3):
        tilted = level.copy()
        tilted[:, [0, 2]] = eps * x[:, [0, 2]]
        exact = full_dynamics(tilted, u, P, omega_r, "exact")
        paper = full_dynamics(tilted, u, P, omega_r)
        np.testing.assert_array_equal(
            np.delete(exact, [0, 2, 4], 1), np.delete(paper, [0, 2, 4], 1)
        )
    # the angle rows differ by O(ε): dividing ε by 10 divides the gap by 10
    gaps = []
    for eps in (1e-2, 1e-3, 1e-4):
        tilted = level.copy()
        tilted[:, [0, 2]] = eps * x[:, [0, 2]]
        diff = full_dynamics(tilted, u, P, omega_r, "exact") - full_dynamics(tilted, u, P, omega_r)
        gaps.append(np.abs(diff[:, [0, 2, 4]]).max())
    assert gaps[0] > 1e-3
    np.testing.assert_allclose(gaps[0] / gaps[1], 10.0, rtol=0.02)
    np.testing.assert_allclose(gaps[1] / gaps[2], 10.0, rtol=0.002)


# ---------------------------------------------------------------- gimbal lock


def test_gimbal_lock_is_refused_by_the_public_functions():
    x = np.zeros(12)
    x[2] = math.pi / 2
    with pytest.raises(GimbalLockError, match="gimbal-lock"):
        full_dynamics(x, np.zeros(4), P, kinematics="exact")
    with pytest.raises(GimbalLockError):
        to_euler_rates(x)
    # the paper's kinematics have no singularity, and the band is narrow
    assert np.all(np.isfinite(full_dynamics(x, np.zeros(4), P)))
    x[2] = math.acos(2 * MIN_COS_THETA)
    assert np.all(np.isfinite(full_dynamics(x, np.zeros(4), P, kinematics="exact")))
    assert math.degrees(math.acos(MIN_COS_THETA)) > 89.9


def test_gimbal_lock_marks_an_engine_run_diverged():
    components = (0.1, 0.0, -math.pi / 2, 0.0, 0.0, 1.0) + (0.0,) * 6
    scalar = full_rhs(components, P.hover_thrust, 0.0, 0.0, 0.0, P, 0.0, "exact")
    assert math.isnan(scalar[0]) and math.isnan(scalar[4]) and math.isfinite(scalar[2])
    batch = full_rhs(
        tuple(np.array([c, 0.0]) for c in components), 6.0, 0.0, 0.0, 0.0, P, 0.0, "exact"
    )
    assert np.isnan(batch[4][0]) and np.isfinite(batch[4][1])
    # a pitch rate that carries θ through 90°
    x0 = np.zeros(12)
    x0[3] = 4.0
    run = simulate(
        OpenLoop(P, thrust=P.hover_thrust),
        lambda t: (0.0, 0.0, 0.0),
        1.0,
        plant=FullPlant(P, kinematics="exact"),
        x0=x0,
    )
    assert run.diverged
    assert 0.38 < run.divergence_time < 0.40  # θ = 4 t reaches π/2 at 0.3927 s


# ---------------------------------------------------------------- rigid-body invariants


def _integrate_model(params, x0, u, duration, kinematics):
    sol = solve_ivp(
        lambda t, x: full_dynamics(x, u, params, 0.0, kinematics), (0.0, duration), x0, **TIGHT
    )
    assert sol.success
    return sol


def _reference_rigid_body(params, x0_body, u1, duration):
    """Independent model: rotation matrix R (body FRD to world NED), body rates, position and
    velocity; Ṙ = R [ω]×, J ω̇ = −ω × J ω, p̈ = g e3 − (U1/m) R e3."""
    inertia = np.diag([params.Ixx, params.Iyy, params.Izz])
    e3 = np.array([0.0, 0.0, 1.0])

    def rhs(t, s):
        rot, omega = s[:9].reshape(3, 3), s[9:12]
        hat = np.array(
            [[0, -omega[2], omega[1]], [omega[2], 0, -omega[0]], [-omega[1], omega[0], 0]]
        )
        omega_dot = np.linalg.solve(inertia, -np.cross(omega, inertia @ omega))
        accel = params.g * e3 - u1 / params.m * rot @ e3
        return np.concatenate([(rot @ hat).ravel(), omega_dot, s[15:18], accel])

    phi, p, theta, q, psi, r, z, zd, x, xd, y, yd = x0_body
    s0 = np.concatenate([rotation_ned(phi, theta, psi).ravel(), [p, q, r], [x, y, z], [xd, yd, zd]])
    sol = solve_ivp(rhs, (0.0, duration), s0, **TIGHT)
    assert sol.success
    return sol


@pytest.fixture(scope="module")
def tumble():
    x0 = np.zeros(12)
    x0[[0, 1, 2, 3, 4, 5]] = [0.3, 1.0, -0.2, 4.0, 0.5, 2.0]  # angles rad, body rates rad/s
    x0[[7, 9, 11]] = [-0.5, 1.0, 0.3]
    u = np.array([0.9 * ASYMMETRIC.hover_thrust, 0.0, 0.0, 0.0])
    exact = _integrate_model(ASYMMETRIC, x0, u, 1.0, "exact")
    paper = _integrate_model(ASYMMETRIC, x0, u, 1.0, "paper")
    reference = _reference_rigid_body(ASYMMETRIC, x0, u[0], 1.0)
    return exact, paper, reference


def _world_momentum(params, states):
    inertia = np.array([params.Ixx, params.Iyy, params.Izz])
    out = []
    for s in states.T:
        out.append(rotation_ned(s[0], s[2], s[4]) @ (inertia * s[[1, 3, 5]]))
    return np.array(out)


def test_torque_free_exact_mode_conserves_energy_momentum_and_world_momentum(tumble):
    exact, paper, _ = tumble
    inertia = np.array([ASYMMETRIC.Ixx, ASYMMETRIC.Iyy, ASYMMETRIC.Izz])
    omega = exact.y[[1, 3, 5]].T
    energy = 0.5 * np.sum(inertia * omega**2, axis=1)
    momentum = np.linalg.norm(inertia * omega, axis=1)
    assert np.ptp(omega, axis=0).min() > 0.3  # a genuine tumble, not a steady spin
    np.testing.assert_allclose(energy, energy[0], rtol=1e-10)
    np.testing.assert_allclose(momentum, momentum[0], rtol=1e-10)
    # the angular momentum vector is fixed in the world only with the exact kinematics
    world = _world_momentum(ASYMMETRIC, exact.y)
    np.testing.assert_allclose(world, world[0] + 0 * world, atol=1e-10 * momentum[0])
    drift = np.abs(_world_momentum(ASYMMETRIC, paper.y) - world[0]).max()
    assert drift > 0.1 * momentum[0]
    assert np.abs(np.degrees(exact.y[2])).max() < 60.0  # far from gimbal lock


def test_exact_mode_matches_an_independent_rotation_matrix_integration(tumble):
    exact, paper, reference = tumble
    end = exact.y[:, -1]
    r_model = rotation_ned(end[0], end[2], end[4])
    r_reference = reference.y[:9, -1].reshape(3, 3)
    np.testing.assert_allclose(r_model, r_reference, atol=1e-9)
    np.testing.assert_allclose(end[[1, 3, 5]], reference.y[9:12, -1], atol=1e-9)
    np.testing.assert_allclose(end[[8, 10, 6]], reference.y[12:15, -1], atol=1e-9)
    np.testing.assert_allclose(end[[9, 11, 7]], reference.y[15:18, -1], atol=1e-9)
    # the paper's kinematics end up tens of degrees off
    r_paper = rotation_ned(paper.y[0, -1], paper.y[2, -1], paper.y[4, -1])
    angle = Rotation.from_matrix(r_paper.T @ r_reference).magnitude()
    assert angle > math.radians(10.0)


def test_engine_runs_the_exact_plant_like_the_adaptive_integration(tumble):
    exact, _, _ = tumble
    x0 = exact.y[:, 0]
    run = simulate(
        OpenLoop(ASYMMETRIC, thrust=0.9 * ASYMMETRIC.hover_thrust),
        lambda t: (0.0, 0.0, 0.0),
        1.0,
        plant=FullPlant(ASYMMETRIC, kinematics="exact"),
        x0=x0,
    )
    assert not run.diverged
    np.testing.assert_allclose(run.state[-1], exact.y[:, -1], atol=1e-9)  # RK4 at 1 ms


def test_nlsys_exact_names_the_body_rates():
    system = full_nlsys(P, kinematics="exact")
    assert tuple(system.state_labels) == EXACT_STATE_NAMES
    x, u = random_states(1, seed=7)
    np.testing.assert_array_equal(
        system._rhs(0.0, x[0], u[0]), full_dynamics(x[0], u[0], P, kinematics="exact")
    )
