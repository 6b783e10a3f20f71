"""The LQR altitude controller: design against independent references, runs, margins."""

from __future__ import annotations

import json
import math
import warnings

import control
import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from quadanalysis.controllers.base import ControllerConfigError
from quadanalysis.controllers.lqr import (
    LQR,
    augmented_hover_model,
    lqr_stability,
    riccati_doubling,
)
from quadanalysis.metrics import step_metrics
from quadanalysis.params import QuadParams
from quadanalysis.references import Sinusoid, Step
from quadanalysis.simulate import HoverPlant, simulate

PARAMS = QuadParams.preset("os4")
DEFAULT_WEIGHTS = {"q_z": 50.0, "q_z_dot": 10.0, "q_integral": 40.0, "r": 1.0}


def _reference_model(mass: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """ZOH of ë = −u/m by the matrix exponential of the block [[A_c, B_c], [0, 0]], then the
    error sum σ_{k+1} = σ_k + T e_k appended."""
    block = np.zeros((3, 3))
    block[0, 1] = 1.0
    block[1, 2] = -1.0 / mass
    phi = scipy.linalg.expm(block * dt)
    A = np.zeros((3, 3))
    A[:2, :2] = phi[:2, :2]
    A[2] = [dt, 0.0, 1.0]
    B = np.zeros((3, 1))
    B[:2, 0] = phi[:2, 2]
    return A, B


def _reference_gain(mass: float, dt: float, weights: dict) -> tuple[np.ndarray, np.ndarray]:
    A, B = _reference_model(mass, dt)
    Q = np.diag([weights["q_z"], weights["q_z_dot"], weights["q_integral"]])
    R = np.array([[weights["r"]]])
    P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    return K, P


def _direct_loop(A: np.ndarray, B: np.ndarray, K: np.ndarray, w: float, dt: float) -> complex:
    """K (zI − A)⁻¹ B at z = e^{jωT} by a linear solve (no polynomials)."""
    z = np.exp(1j * w * dt)
    return complex((K @ np.linalg.solve(z * np.eye(3) - A, B.astype(complex))).item())


# ------------------------------------------------------------------------------ design


@pytest.mark.parametrize("mass", [0.65, 0.468, 1.2])
@pytest.mark.parametrize("dt", [1e-3, 0.01, 0.05])
def test_model_is_the_zero_order_hold_of_the_hover_model(mass: float, dt: float) -> None:
    A, B = augmented_hover_model(mass, dt)
    A_ref, B_ref = _reference_model(mass, dt)
    np.testing.assert_allclose(A, A_ref, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(B, B_ref, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize(
    ("mass", "dt", "weights"),
    [
        (0.65, 0.01, DEFAULT_WEIGHTS),
        (0.65, 1e-3, DEFAULT_WEIGHTS),
        (0.468, 0.02, {"q_z": 3.0, "q_z_dot": 0.0, "q_integral": 0.5, "r": 0.2}),
        (1.5, 0.005, {"q_z": 400.0, "q_z_dot": 2.0, "q_integral": 90.0, "r": 4.0}),
    ],
)
def test_gain_equals_the_riccati_gain_computed_independently(
    mass: float, dt: float, weights: dict
) -> None:
    controller = LQR(PARAMS.with_changes(m=mass), dt=dt, **weights)
    K, P = _reference_gain(mass, dt, weights)
    assert controller.K.shape == (1, 3)
    np.testing.assert_allclose(controller.K, K, rtol=1e-8)
    np.testing.assert_allclose(controller.P, P, rtol=1e-8)
    assert np.all(controller.K < 0.0)  # more thrust lifts: z (down) decreases


@pytest.mark.parametrize(
    "weights",
    [DEFAULT_WEIGHTS, {"q_z": 400.0, "q_z_dot": 2.0, "q_integral": 90.0, "r": 4.0}],
)
def test_gain_equals_python_control_s_dlqr(weights: dict) -> None:
    import control

    controller = LQR(PARAMS, dt=0.01, **weights)
    A, B = _reference_model(PARAMS.m, 0.01)
    Q = np.diag([weights["q_z"], weights["q_z_dot"], weights["q_integral"]])
    K, P, _ = control.dlqr(A, B, Q, np.array([[weights["r"]]]))
    np.testing.assert_allclose(controller.K, K, rtol=1e-9)
    np.testing.assert_allclose(controller.P, P, rtol=1e-9)


@settings(max_examples=40, deadline=None)
@given(
    mass=st.floats(0.3, 3.0),
    dt=st.sampled_from([5e-4, 1e-3, 0.005, 0.01, 0.05, 0.1]),
    q_z=st.floats(1e-2, 1e3),
    q_z_dot=st.floats(0.0, 1e2),
    q_integral=st.floats(1e-3, 1e3),
    r=st.floats(1e-2, 1e2),
)
def test_riccati_doubling_is_scipys_stabilizing_solution(mass, dt, q_z, q_z_dot, q_integral, r):
    A, B = _reference_model(mass, dt)
    Q, R = np.diag([q_z, q_z_dot, q_integral]), np.array([[r]])
    P = riccati_doubling(A, B, Q, R)
    assert P is not None  # converges on the hover model over this whole range
    reference = scipy.linalg.solve_discrete_are(A, B, Q, R)

    def residual(X):
        g = A.T @ X @ B
        return np.max(np.abs(A.T @ X @ A - X - g @ np.linalg.solve(R + B.T @ X @ B, g.T) + Q))

    # the same solution to the equation's conditioning (at dt = 5e-4 and a small q_integral
    # scipy's is the less accurate one: its residual is up to 300x the doubling's)
    np.testing.assert_allclose(P, reference, rtol=1e-7)
    assert residual(P) <= max(10.0 * residual(reference), 1e-12 * np.max(np.abs(P)))
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    assert np.max(np.abs(np.linalg.eigvals(A - B @ K))) < 1.0


def test_riccati_doubling_gives_up_without_a_stabilizing_solution():
    # an unstable mode that the input cannot reach: no stabilizing solution exists
    A = np.diag([2.0, 0.5])
    B = np.array([[0.0], [1.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the overflow is the answer, not a warning
        assert riccati_doubling(A, B, np.eye(2), np.eye(1)) is None


def test_default_gain_and_poles_are_the_documented_ones() -> None:
    controller = LQR(PARAMS)
    assert controller.sample_time == 0.01
    np.testing.assert_allclose(controller.K, [[-10.238, -4.7443, -6.0919]], rtol=1e-3)
    poles = np.sort(np.log(controller.closed_loop_eigenvalues).real / controller.sample_time)
    np.testing.assert_allclose(poles, [-4.129, -2.372, -0.993], rtol=1e-3)
    assert np.all(np.abs(np.log(controller.closed_loop_eigenvalues).imag) < 1e-12)


@pytest.mark.parametrize("dt", [0.01, 0.05])
def test_closed_loop_eigenvalues_are_those_of_a_minus_bk_and_inside_the_unit_circle(
    dt: float,
) -> None:
    controller = LQR(PARAMS, dt=dt)
    K, _ = _reference_gain(PARAMS.m, dt, DEFAULT_WEIGHTS)
    A, B = _reference_model(PARAMS.m, dt)
    expected = np.linalg.eigvals(A - B @ K)
    got = controller.closed_loop_eigenvalues
    np.testing.assert_allclose(np.sort_complex(got), np.sort_complex(expected), atol=1e-10)
    assert np.max(np.abs(got)) < 1.0
    stability = lqr_stability(PARAMS, controller)
    np.testing.assert_allclose(
        np.sort_complex(stability.closed_loop_eigenvalues), np.sort_complex(expected), atol=1e-10
    )
    assert stability.stable and stability.spectral_radius == pytest.approx(
        np.max(np.abs(expected)), rel=1e-10
    )


def test_the_gain_tends_to_the_continuous_lqr_gain_as_the_sample_time_shrinks() -> None:
    """The discrete cost Σ(xᵀQx + r u²) is T times a Riemann sum of the continuous one, so the
    weights keep their continuous meaning."""
    m = PARAMS.m
    A_c = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    B_c = np.array([[0.0], [-1.0 / m], [0.0]])
    Q = np.diag([50.0, 10.0, 40.0])
    K_c, _, _ = control.lqr(A_c, B_c, Q, np.array([[1.0]]))
    np.testing.assert_allclose(LQR(PARAMS, dt=1e-4).K, K_c, rtol=1e-3)


# ------------------------------------------------------------------------------ runs


def _settled(result) -> dict:
    return step_metrics(result.t, result.z, initial=0.0, final=-1.0)


@pytest.mark.parametrize("mass", [None, 0.8, 0.5])
def test_step_settles_with_zero_steady_error_even_with_a_mass_error(mass: float | None) -> None:
    plant = None if mass is None else HoverPlant(PARAMS, mass=mass)
    controller = LQR(PARAMS)
    result = simulate(controller, Step(final=-1.0), 20.0, plant=plant)
    metrics = _settled(result)
    assert not result.diverged
    assert metrics["settling_time"] < 5.0
    assert abs(metrics["steady_state_error"]) < 1e-6
    assert abs(result.z[-1] + 1.0) < 1e-6 and abs(result.z_dot[-1]) < 1e-6
    # The integrator supplies exactly the hover thrust the nominal feed-forward lacks.
    true_mass = PARAMS.m if mass is None else mass
    k_sum = -controller.K[0, 2]
    missing = (true_mass - PARAMS.m) * PARAMS.g
    assert k_sum * controller.signals()["integral"] == pytest.approx(missing, abs=1e-6)
    assert result.u1[-1] == pytest.approx(true_mass * PARAMS.g, rel=1e-7)


def test_default_step_metrics() -> None:
    """The trade-off the module notes document: fast settling, about 20 % overshoot."""
    metrics = _settled(simulate(LQR(PARAMS), Step(final=-1.0), 20.0))
    assert 4.0 < metrics["settling_time"] < 4.7
    assert 18.0 < metrics["overshoot_pct"] < 22.0


def test_error_integral_of_a_nominal_step_is_zero() -> None:
    """σ_∞ = 0 on the nominal model, so the overshoot area equals the rise area."""
    controller = LQR(PARAMS)
    result = simulate(controller, Step(final=-1.0), 25.0, record_step=controller.sample_time)
    error = result.z[:-1] - result.z_ref[:-1]  # the samples the controller summed
    assert np.sum(error) * controller.sample_time == pytest.approx(0.0, abs=1e-7)
    assert np.sum(np.clip(error, 0.0, None)) * controller.sample_time > 0.2


@settings(max_examples=6, deadline=None)
@given(
    masses=st.lists(st.floats(0.45, 0.95), min_size=1, max_size=4),
    q_integral=st.floats(5.0, 80.0),
)
def test_batch_equals_single_runs(masses: list[float], q_integral: float) -> None:
    n = len(masses)
    controller = LQR(PARAMS, q_integral=q_integral)
    plant = HoverPlant(PARAMS, mass=np.array(masses))
    batch = simulate(controller, Step(final=-1.0), 3.0, plant=plant, batch_size=n)
    for i, mass in enumerate(masses):
        single = simulate(
            LQR(PARAMS, q_integral=q_integral),
            Step(final=-1.0),
            3.0,
            plant=HoverPlant(PARAMS, mass=mass),
        )
        np.testing.assert_allclose(batch.state[i], single.state, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(batch.u[i], single.u, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(
            batch.signals["integral"][i], single.signals["integral"], rtol=1e-12, atol=1e-12
        )


@pytest.mark.parametrize("mass", [0.65, 0.8])
def test_linear_closed_loop_matches_the_hover_simulation(mass: float) -> None:
    """The hover plant is linear in z, the engine integrates it exactly over a held input, so
    x_{k+1} = (A − B_p K) x_k + d (d: the hover thrust the nominal feed-forward lacks)."""
    controller = LQR(PARAMS)
    dt = controller.sample_time
    A, B = _reference_model(mass, dt)
    K, _ = _reference_gain(PARAMS.m, dt, DEFAULT_WEIGHTS)
    acceleration = PARAMS.g * (1.0 - PARAMS.m / mass)  # with U1 = m_nominal g + u
    d = np.array([0.5 * dt * dt * acceleration, dt * acceleration, 0.0])
    steps = 1000
    x = np.array([1.0, 0.0, 0.0])  # e = z − z_d = 0 − (−1)
    expected = np.empty(steps + 1)
    for k in range(steps + 1):
        expected[k] = x[0] - 1.0
        x = (A - B @ K) @ x + d
    result = simulate(
        controller,
        Step(final=-1.0),
        steps * dt,
        plant=HoverPlant(PARAMS, mass=mass),
        record_step=dt,
    )
    np.testing.assert_allclose(result.z, expected, rtol=0.0, atol=1e-10)
    stability = lqr_stability(PARAMS.with_changes(m=mass), controller)
    np.testing.assert_allclose(
        np.sort_complex(stability.closed_loop_eigenvalues),
        np.sort_complex(np.linalg.eigvals(A - B @ K)),
        atol=1e-10,
    )


@pytest.mark.parametrize("feedforward", [True, False])
def test_acceleration_feedforward_tracks_a_sinusoid_exactly(feedforward: bool) -> None:
    """Started on the reference, the error obeys ë = −u/m with u = −K x: it stays zero only
    when m z̈_d is fed forward with the right sign."""
    reference = Sinusoid(amplitude=-1.0, period=4.0)
    _, z_dot0, _ = reference(0.0)
    controller = LQR(PARAMS, feedforward=feedforward)
    result = simulate(controller, reference, 8.0, x0=[0.0, z_dot0], record_step=0.01)
    worst = float(np.max(np.abs(result.z - result.z_ref)))
    if feedforward:
        # the held z̈_d over a 10 ms sample leaves a small residual only
        assert worst < 2e-3
    else:
        assert worst > 0.05


def test_tilt_compensation_divides_by_the_tilt_cosine() -> None:
    args = (0.0, 0.2, 0.1)  # t, z, ż
    refs = (0.0, 0.0, 0.5)  # z_d, ż_d, z̈_d
    level = LQR(PARAMS)
    u_level = level.altitude_thrust(*args, 0.0, 0.0, *refs)
    expected_level = PARAMS.m * (PARAMS.g - 0.5) - (level.K[0, 0] * 0.2 + level.K[0, 1] * 0.1)
    assert u_level == pytest.approx(expected_level, rel=1e-12)
    for phi, theta, divisor in [(0.3, 0.2, math.cos(0.3) * math.cos(0.2)), (1.5, 0.0, 0.1)]:
        tilted = LQR(PARAMS)
        assert tilted.altitude_thrust(*args, phi, theta, *refs) == pytest.approx(
            u_level / divisor, rel=1e-12
        )
        plain = LQR(PARAMS, tilt_compensation=False)
        assert plain.altitude_thrust(*args, phi, theta, *refs) == pytest.approx(u_level)
        batch = LQR(PARAMS)
        batch.reset(2)
        values = batch.altitude_thrust(
            0.0, np.full(2, 0.2), np.full(2, 0.1), np.full(2, phi), np.full(2, theta), *refs
        )
        np.testing.assert_allclose(values, u_level / divisor, rtol=1e-12)


def test_reset_clears_the_integrator_and_the_interface_is_plain_data() -> None:
    controller = LQR(PARAMS)
    first = [controller.altitude_thrust(0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0) for _ in range(3)]
    assert controller.signals()["integral"] == pytest.approx(3 * 0.5 * controller.sample_time)
    controller.reset()
    assert controller.signals()["integral"] == 0.0
    again = [controller.altitude_thrust(0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0) for _ in range(3)]
    assert first == again and all(isinstance(v, float) for v in first)
    assert controller.name == "lqr"
    settings_ = controller.settings()
    assert settings_["sample_time"] == 0.01 and settings_["q_z"] == 50.0
    json.dumps(settings_, allow_nan=False)
    with pytest.raises(ValueError):
        controller.K[0, 0] = 0.0  # the design is read-only


# ------------------------------------------------------------------------------ validation


@pytest.mark.parametrize(
    ("name", "value", "allowed"),
    [
        ("q_z", 0.0, "must be > 0"),
        ("q_z", -1.0, "must be > 0"),
        ("q_z", math.nan, "finite number"),
        ("q_z", True, "finite number"),
        ("q_z_dot", -0.1, "must be >= 0"),
        ("q_z_dot", math.inf, "finite number"),
        ("q_integral", 0.0, "must be > 0"),
        ("q_integral", "1", "finite number"),
        ("r", 0.0, "must be > 0"),
        ("r", -2.0, "must be > 0"),
        ("dt", 0.0, "must be > 0"),
        ("dt", math.inf, "finite number"),
        ("feedforward", 1, "true or false"),
        ("tilt_compensation", "yes", "true or false"),
        ("min_tilt_cosine", 1.0, "must be < 1"),
        ("min_tilt_cosine", 0.0, "must be > 0"),
    ],
)
def test_bad_parameters_are_one_line_errors_naming_them(
    name: str, value: object, allowed: str
) -> None:
    with pytest.raises(ControllerConfigError) as info:
        LQR(PARAMS, **{name: value})
    message = str(info.value)
    assert message.startswith(f"controller parameter {name}={value!r} is invalid")
    assert allowed in message and "\n" not in message


@pytest.mark.parametrize("weights", [{"r": 1e300}, {"q_z": 1e300}, {"dt": 1e6}])
def test_numerically_degenerate_designs_are_config_errors(weights: dict) -> None:
    key = next(iter(weights))
    with pytest.raises(ControllerConfigError, match=f"{key}="):
        LQR(PARAMS, **weights)


def test_weights_are_keyword_only() -> None:
    with pytest.raises(TypeError):
        LQR(PARAMS, 50.0)  # type: ignore[misc]


# ------------------------------------------------------------------------------ margins


@pytest.fixture(scope="module")
def evidence():
    controller = LQR(PARAMS)
    return controller, lqr_stability(PARAMS, controller)


def test_riccati_solution_is_positive_definite_and_solves_the_dare(evidence) -> None:
    controller, s = evidence
    _, P = _reference_gain(PARAMS.m, controller.sample_time, DEFAULT_WEIGHTS)
    np.testing.assert_allclose(s.riccati_solution, P, rtol=1e-8)
    assert s.riccati_min_eigenvalue == pytest.approx(np.min(np.linalg.eigvalsh(P)), rel=1e-8)
    assert s.riccati_positive_definite and s.riccati_residual < 1e-12


def test_margins_agree_with_python_control_where_it_sees_them(evidence) -> None:
    controller, s = evidence
    loop = control.ss(controller.A_d, controller.B_d, controller.K, 0.0, controller.sample_time)
    gm, pm, sm, wpc, wgc, _ = control.stability_margins(loop)
    low, high = s.stable_gain_range
    # python-control's gm is ~2e-6 (relative) off its own crossover's loop value on some
    # machines (-1/L(e^{jω T}) at its wpc); ours is checked to 1e-9 against the loop below
    assert low == pytest.approx(gm, rel=1e-5)
    assert s.gain_margin_lower_crossover_rad_s == pytest.approx(wpc, rel=1e-6)
    assert s.gain_margin_lower_db == pytest.approx(20 * math.log10(gm), rel=1e-5)
    w = s.gain_margin_lower_crossover_rad_s
    at_crossover = _direct_loop(controller.A_d, controller.B_d.reshape(3, 1), controller.K, w,
                                controller.sample_time)  # fmt: skip
    assert abs(at_crossover.imag) <= 1e-9 * abs(at_crossover)
    assert low == pytest.approx(-1.0 / at_crossover.real, rel=1e-9)
    assert s.phase_margin_deg == pytest.approx(pm, rel=1e-6)
    assert s.gain_crossover_rad_s == pytest.approx(wgc, rel=1e-6)
    assert s.return_difference_min == pytest.approx(sm, rel=1e-5)
    assert s.return_difference_min <= sm + 1e-12  # python-control's search is not finer
    # the documented values of the default design
    assert s.gain_margin_lower_db == pytest.approx(-21.65, abs=0.01)
    assert s.gain_margin_upper_db == pytest.approx(28.76, abs=0.01)
    assert s.phase_margin_deg == pytest.approx(71.38, abs=0.01)


def test_gain_limits_are_where_the_eigenvalues_leave_the_unit_circle(evidence) -> None:
    controller, s = evidence
    A, B, K = controller.A_d, controller.B_d, controller.K

    def radius(k: float) -> float:
        return float(np.max(np.abs(np.linalg.eigvals(A - k * B @ K))))

    low, high = s.stable_gain_range
    for k in (low, high):
        assert radius(k * (1 - 1e-4)) < 1.0 < radius(k * (1 + 1e-4)) or (
            radius(k * (1 - 1e-4)) > 1.0 > radius(k * (1 + 1e-4))
        )
    assert radius(math.sqrt(low * high)) < 1.0
    # the upper limit sits at the Nyquist frequency, which python-control does not report
    assert s.gain_margin_upper_crossover_rad_s == pytest.approx(math.pi / controller.sample_time)
    at_nyquist = _direct_loop(A, B, K, math.pi / controller.sample_time, controller.sample_time)
    assert high == pytest.approx(-1.0 / at_nyquist.real, rel=1e-9)


@pytest.mark.parametrize(
    ("dt", "weights"),
    [
        (0.05, {"q_z": 400.0, "q_z_dot": 0.0, "q_integral": 900.0, "r": 0.01}),
        (0.02, {"q_z": 1.0, "q_z_dot": 0.1, "q_integral": 0.2, "r": 1.0}),
        (0.001, DEFAULT_WEIGHTS),
    ],
)
def test_stable_gain_range_matches_an_eigenvalue_sweep(dt: float, weights: dict) -> None:
    controller = LQR(PARAMS, dt=dt, **weights)
    low, high = lqr_stability(PARAMS, controller).stable_gain_range
    A, B, K = controller.A_d, controller.B_d, controller.K
    gains = np.geomspace(1e-3, 1e3, 1500)
    stable = np.array([np.max(np.abs(np.linalg.eigvals(A - k * B @ K))) < 1.0 for k in gains])
    inside = (gains > low * (1 + 1e-6)) & (gains < high * (1 - 1e-6))
    np.testing.assert_array_equal(stable, inside)


def test_return_difference_by_a_direct_evaluation_and_the_kalman_bound(evidence) -> None:
    controller, s = evidence
    dt = controller.sample_time
    A, B, K = controller.A_d, controller.B_d, controller.K
    omega = np.linspace(0.05, math.pi / dt, 3000)
    distance = np.array([abs(1.0 + _direct_loop(A, B, K, w, dt)) for w in omega])
    assert s.return_difference_min == pytest.approx(distance.min(), rel=1e-6)
    assert s.return_difference_min <= distance.min() + 1e-12
    _, P = _reference_gain(PARAMS.m, dt, DEFAULT_WEIGHTS)
    bound = math.sqrt(1.0 / (1.0 + (B.T @ P @ B).item()))
    assert s.return_difference_bound == pytest.approx(bound, rel=1e-10)
    assert distance.min() >= bound
    # the continuous guarantee |1 + L| >= 1 fails in discrete time, but only just
    assert not s.continuous_guarantee_holds and 0.95 < s.return_difference_min < 1.0
    assert s.kalman_equality_residual < 1e-9
    low, high = s.guaranteed_gain_range
    assert low == pytest.approx(1 / (1 + s.return_difference_min))
    assert s.stable_gain_range[0] <= low and high <= s.stable_gain_range[1] * (1 + 1e-9)
    # at the gain crossover |L| = 1 and ∠L = PM − 180°
    expected = np.exp(1j * math.radians(s.phase_margin_deg - 180.0))
    assert _direct_loop(A, B, K, s.gain_crossover_rad_s, dt) == pytest.approx(expected, rel=1e-8)


def test_stability_to_dict_is_strict_json(evidence) -> None:
    _, s = evidence
    data = s.to_dict(include_series=True)
    text = json.dumps(data, allow_nan=False)
    assert json.loads(text) == data
    assert data["closed_loop_eigenvalues"] == sorted(
        [[float(v.real), float(v.imag)] for v in s.closed_loop_eigenvalues]
    )
    assert data["stable_gain_range"] == list(s.stable_gain_range)
    assert data["python_control"]["gm"] == pytest.approx(
        s.stable_gain_range[0], rel=1e-5
    )  # python-control: ~2e-6 off (see above)
    assert len(data["series"]["omega_rad_s"]) == len(data["series"]["phase_deg"])
    assert data["series"]["phase_deg"][0] == pytest.approx(-270.0, abs=1.0)
    assert "stable" in data["verdict"] and "UNSTABLE" not in data["verdict"]


def test_an_unstable_off_nominal_loop_is_reported_unstable() -> None:
    controller = LQR(PARAMS)
    # the loop gain scales with m_design/m_plant: 40 is beyond k_high ≈ 27.4
    s = lqr_stability(PARAMS.with_changes(m=PARAMS.m / 40.0), controller)
    assert not s.stable and s.stable_gain_range is None
    assert "UNSTABLE" in s.verdict()
    json.dumps(s.to_dict(), allow_nan=False)
