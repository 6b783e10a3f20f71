"""Tests of the altitude MPC (eq. (20), section 3.2; DESIGN.md section 5).

References are built independently of ``quadanalysis.controllers.mpc``: the plant is
discretised with ``scipy.signal.cont2discrete``, Φ and F come from simulating unit moves and
unit initial states of the augmented model, gains from a stacked least-squares problem
(no Hessian inverse), constrained moves from ``scipy.optimize.lsq_linear``.
"""

from __future__ import annotations

import functools
import json
import math
import time

import numpy as np
import pytest
from scipy.optimize import lsq_linear
from scipy.signal import cont2discrete

from quadanalysis import QuadParams
from quadanalysis.controllers.base import ControllerConfigError
from quadanalysis.controllers.mpc import (
    MPC,
    STATUS_SOLVED,
    STATUS_SOLVED_INACCURATE,
    _ExactQP,
    _SolverHandle,
    dt_for_condition_number,
    mpc_matrices,
    paper_condition_number,
)
from quadanalysis.references import Step
from quadanalysis.simulate import simulate
from quadanalysis.table1 import load_table1

P = QuadParams()
M, G = P.m, P.g
HOVER = M * G


# ----------------------------------------------------------------------------- references
def plant(dt: float, m: float = M):
    """ZOH hover plant (z, ż), input U1 - m g, by scipy (not the closed form of the module)."""
    a = np.array([[0.0, 1.0], [0.0, 0.0]])
    b = np.array([[0.0], [-1.0 / m]])
    c = np.array([[1.0, 0.0]])
    ad, bd, cd, _, _ = cont2discrete((a, b, c, np.zeros((1, 1))), dt, method="zoh")
    return ad, bd[:, 0], cd[0]


def augmented(dt: float, m: float = M):
    ad, bd, cd = plant(dt, m)
    a = np.eye(3)
    a[:2, :2] = ad
    a[2, :2] = cd @ ad
    b = np.concatenate([bd, [cd @ bd]])
    return a, b


@functools.cache
def prediction_by_simulation(dt: float, Np: int, Nc: int, alpha: float = 1.0, m: float = M):
    """F and Φ by simulating the augmented model (A/α, B/α): free responses of unit initial
    states give the columns of F, responses to one unit move at sample j the columns of Φ."""
    a, b = augmented(dt, m)
    a, b = a / alpha, b / alpha
    F = np.zeros((Np, 3))
    for col in range(3):
        x = np.eye(3)[col]
        for i in range(Np):
            x = a @ x
            F[i, col] = x[2]
    Phi = np.zeros((Np, Nc))
    for j in range(Nc):
        x = np.zeros(3)
        for i in range(Np):
            x = a @ x + b * (1.0 if i == j else 0.0)
            Phi[i, j] = x[2]
    F.setflags(write=False)
    Phi.setflags(write=False)
    return F, Phi


def first_move_lstsq(F, Phi, r_w, rs, x, w_y=None, w_u=None):
    """First move of min ||W_y(R_s - F x - Φ ΔU)||² + r_w ||W_u ΔU||² by lstsq."""
    Np, Nc = Phi.shape
    w_y = np.ones(Np) if w_y is None else w_y
    w_u = np.ones(Nc) if w_u is None else w_u
    lhs = np.vstack([w_y[:, None] * Phi, math.sqrt(r_w) * np.diag(w_u)])
    rhs = np.concatenate([w_y * (rs - F @ x), np.zeros(Nc)])
    return np.linalg.lstsq(lhs, rhs, rcond=None)[0]


def closed_loop(ctrl: MPC, z_d: float, steps: int, z0: float = 0.0):
    """Tiny discrete loop: exact ZOH plant, controller called once per sample.

    Returns the augmented states x(k) = [Δz, Δż, z] seen by the controller (x(0) has Δ = 0,
    the plant being at rest at hover before the run), the inputs and the statuses.
    """
    ad, bd, _ = plant(ctrl.sample_time)
    ctrl.reset()
    xm = np.array([z0, 0.0])
    prev = xm.copy()
    xs, us, status = [], [], []
    for k in range(steps):
        xs.append(np.concatenate([xm - prev, [xm[0]]]))
        u = ctrl.altitude_thrust(
            k * ctrl.sample_time, float(xm[0]), float(xm[1]), 0.0, 0.0, z_d, 0.0, 0.0
        )
        us.append(u)
        status.append(ctrl.signals().get("solver_status"))
        prev = xm
        xm = ad @ xm + bd * (u - HOVER)
    return np.array(xs), np.array(us), status


# ----------------------------------------------------------------------------- design
def test_prediction_matrices_match_simulated_unit_responses():
    d = mpc_matrices(P, 0.05, 80, 3, 0.3)
    F, Phi = prediction_by_simulation(0.05, 80, 3)
    np.testing.assert_allclose(d.Phi, Phi, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(d.F, F, rtol=1e-12, atol=1e-12)
    a, b = augmented(0.05)
    np.testing.assert_allclose(d.A, a, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(d.B[:, 0], b, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(d.hessian, Phi.T @ Phi + 0.3 * np.eye(3), rtol=1e-12)


def test_condition_numbers_default_and_paper_preset():
    ctrl = MPC(P)
    assert (ctrl.Np, ctrl.Nc, ctrl.r_w, ctrl.sample_time) == (80, 3, 0.3, 0.05)
    _, Phi = prediction_by_simulation(0.05, 80, 3)
    cond_ref = np.linalg.cond(Phi.T @ Phi + 0.3 * np.eye(3))
    assert ctrl.condition_number == pytest.approx(cond_ref, rel=1e-9)
    assert float(f"{ctrl.condition_number:.3g}") == 2.35e4

    preset = MPC.paper_preset(P)
    paper = load_table1()["stability"]["condition_number"]
    assert paper_condition_number() == paper == 2.04e4
    _, Phi_p = prediction_by_simulation(preset.sample_time, 80, 3)
    cond_p = np.linalg.cond(Phi_p.T @ Phi_p + 0.3 * np.eye(3))
    assert cond_p == pytest.approx(paper, rel=1e-6)
    assert preset.condition_number == pytest.approx(paper, rel=1e-6)
    assert preset.sample_time**2 / M == pytest.approx(3.58e-3, rel=2e-3)
    assert preset.sample_time == pytest.approx(0.0483, abs=1e-4)
    assert MPC(P, dt="paper").sample_time == preset.sample_time
    assert preset.settings()["dt_mode"] == "paper"
    print(
        f"condition number at dt=0.05: {ctrl.condition_number:.6g}; "
        f"paper preset dt={preset.sample_time:.6g} s: {cond_p:.6g}"
    )


def test_condition_number_depends_on_dt2_over_m_only():
    heavy = QuadParams(m=2.0 * M)
    dt = 0.05 * math.sqrt(2.0)  # same dt²/m
    assert mpc_matrices(heavy, dt, 80, 3, 0.3).condition_number == pytest.approx(
        mpc_matrices(P, 0.05, 80, 3, 0.3).condition_number, rel=1e-9
    )
    dt_h = dt_for_condition_number(heavy, 2.04e4, 80, 3, 0.3)
    assert dt_h == pytest.approx(MPC.paper_preset(P).sample_time * math.sqrt(2.0), rel=1e-9)


def test_gains_match_stacked_least_squares():
    ctrl = MPC(P)
    F, Phi = prediction_by_simulation(0.05, 80, 3)
    rng = np.random.default_rng(7)
    for _ in range(5):
        x = rng.normal(size=3)
        r = rng.normal()
        du = first_move_lstsq(F, Phi, 0.3, np.full(80, r), x)[0]
        assert ctrl.K_y * r - ctrl.K_mpc @ x == pytest.approx(du, rel=1e-8, abs=1e-10)
    assert ctrl.K_y == pytest.approx(ctrl.K_mpc[-1], rel=1e-12)
    assert ctrl.K_mpc.shape == (3,)
    assert isinstance(ctrl.K_y, float)


# ----------------------------------------------------------------------------- closed loop
@pytest.mark.parametrize("solver", ["closed-form", "osqp"])
def test_closed_loop_is_powers_of_a_minus_bk(solver):
    ctrl = MPC(P, solver=solver, constrain_thrust=False)
    r = -1.0  # 1 m climb (z down)
    xs, _, _ = closed_loop(ctrl, r, 200)
    acl = ctrl.closed_loop_matrix
    target = np.array([0.0, 0.0, r])
    e = xs[0] - target
    tol = 1e-12 if solver == "closed-form" else 1e-7
    for k in range(len(xs)):
        np.testing.assert_allclose(xs[k] - target, e, atol=tol)
        e = acl @ e
    a, b = augmented(0.05)
    np.testing.assert_allclose(acl, a - np.outer(b, ctrl.K_mpc), atol=1e-12)
    mags = np.sort(np.abs(np.linalg.eigvals(acl)))
    assert mags[-1] < 1.0
    assert mags[-1] == pytest.approx(0.9486, abs=5e-4)
    print(f"closed-loop eigenvalue magnitudes: {mags}")


def test_osqp_equals_closed_form_when_no_constraint_is_active():
    cf = MPC(P, solver="closed-form")
    qp = MPC(P)
    ad, bd, _ = plant(0.05)
    xm = np.zeros(2)
    worst = 0.0
    for k in range(300):
        args = (k * 0.05, float(xm[0]), float(xm[1]), 0.0, 0.0, -1.0, 0.0, 0.0)
        u_prev = qp._u_prev
        u_cf, u_qp = cf.altitude_thrust(*args), qp.altitude_thrust(*args)
        assert qp.signals()["solver_status"] == STATUS_SOLVED
        assert 0.5 < u_qp < P.U1_max - 0.5  # no thrust bound is near: the QP is unconstrained
        du_cf, du_qp = u_cf - u_prev, u_qp - u_prev
        worst = max(worst, abs(du_qp - du_cf) / max(abs(du_cf), 1e-3))
        assert du_qp == pytest.approx(du_cf, rel=1e-5, abs=1e-8)
        xm = ad @ xm + bd * (u_qp - HOVER)
    assert qp.solver_failures == 0
    print(f"largest relative difference OSQP vs closed form: {worst:.3g}")


def test_public_osqp_api_path_gives_the_same_moves():
    fast, slow = MPC(P), MPC(P)
    slow._solver(0)._fast = False  # the documented public update()/solve() path
    assert fast._solver(0)._fast
    _, u_fast, st_fast = closed_loop_no_reset(fast, -20.0, 120)
    _, u_slow, st_slow = closed_loop_no_reset(slow, -20.0, 120)
    assert st_fast == st_slow == [STATUS_SOLVED] * 120
    np.testing.assert_allclose(u_fast, u_slow, rtol=1e-10)


def closed_loop_no_reset(ctrl, z_d, steps):
    reset, ctrl.reset = ctrl.reset, lambda batch_size=None: None
    try:
        return closed_loop(ctrl, z_d, steps)
    finally:
        ctrl.reset = reset


# ----------------------------------------------------------------------------- constraints
def constrained_reference_move(d, x, u_prev, r, *, du_max=None):
    """Constrained optimum by bounded least squares (BVLS), independent of OSQP.

    The cost is Wang's exponentially weighted one on the real model (weights α^-i on the
    outputs i = 1..Np, α^-j on the moves j = 0..Nc-1). Thrust bounds are a box in the
    cumulative inputs v = L ΔU; move bounds (``du_max``) a box in ΔU itself.
    """
    F, Phi = prediction_by_simulation(d.dt, d.Np, d.Nc)
    w_y = d.alpha ** -np.arange(1, d.Np + 1)
    w_u = d.alpha ** -np.arange(d.Nc)
    if du_max is None:
        T = np.linalg.inv(np.tril(np.ones((d.Nc, d.Nc))))  # ΔU = T v
        bounds = (-u_prev, P.U1_max - u_prev)
    else:
        T = np.eye(d.Nc)
        bounds = (-du_max, du_max)
    lhs = np.vstack([w_y[:, None] * (Phi @ T), math.sqrt(d.r_w) * (w_u[:, None] * T)])
    rhs = np.concatenate([w_y * (np.full(d.Np, r) - F @ x), np.zeros(d.Nc)])
    res = lsq_linear(lhs, rhs, bounds=bounds, tol=1e-13, method="bvls")
    return (T @ res.x)[0]


@pytest.mark.parametrize("alpha", [1.0, 1.05])
def test_big_climb_respects_thrust_bounds_and_matches_constrained_optimum(alpha):
    ctrl = MPC(P, alpha=alpha)
    xs, us, status = closed_loop(ctrl, -20.0, 600)
    assert all(s == STATUS_SOLVED for s in status)
    assert ctrl.solver_failures == 0
    assert us.min() >= -1e-6 and us.max() <= P.U1_max + 1e-6
    assert us.max() == pytest.approx(P.U1_max, abs=1e-6)  # the upper bound is active
    assert us.min() < 0.05 * HOVER  # and the lower one nearly (braking)
    assert xs[-1, 2] == pytest.approx(-20.0, abs=1e-3)
    # unconstrained, the same climb asks for far more than U1_max
    _, us_free, _ = closed_loop(MPC(P, alpha=alpha, constrain_thrust=False), -20.0, 600)
    assert us_free.max() > 2.0 * P.U1_max
    # every move of the climb is the constrained optimum
    u_prev = np.concatenate([[HOVER], us[:-1]])
    active = 0
    for k in range(250):
        ref = constrained_reference_move(ctrl.design, xs[k], u_prev[k], -20.0)
        assert us[k] - u_prev[k] == pytest.approx(ref, abs=1e-5)
        active += abs(us[k] - P.U1_max) < 1e-6 or us[k] < 1e-6
    assert active >= 10


@pytest.mark.parametrize("alpha", [1.0, 1.05])
def test_move_bound_is_respected_active_and_optimal(alpha):
    du_max = 0.4
    ctrl = MPC(P, du_max=du_max, constrain_thrust=False, alpha=alpha)
    xs, us, status = closed_loop(ctrl, -20.0, 800)
    assert all(s == STATUS_SOLVED for s in status)
    u_prev = np.concatenate([[HOVER], us[:-1]])
    moves = us - u_prev
    assert np.abs(moves).max() <= du_max + 1e-9
    assert np.abs(moves).max() == pytest.approx(du_max, abs=1e-6)
    for k in range(0, 400, 3):
        ref = constrained_reference_move(ctrl.design, xs[k], u_prev[k], -20.0, du_max=du_max)
        assert moves[k] == pytest.approx(ref, abs=1e-5)
    both = MPC(P, du_max=du_max, alpha=alpha)
    _, us_both, status = closed_loop(both, -20.0, 800)
    assert all(s == STATUS_SOLVED for s in status)
    assert np.abs(np.diff(np.concatenate([[HOVER], us_both]))).max() <= du_max + 1e-9
    assert us_both.min() >= 0.0 and us_both.max() <= P.U1_max


def test_fallback_is_the_clipped_closed_form_and_is_counted(monkeypatch):
    # no guessed active sets, so that the bound-active samples reach the failing solver
    monkeypatch.setattr(_ExactQP, "candidates", lambda self, previous, q, u_prev: [])
    ctrl = MPC(P, osqp_settings={"max_iter": 1, "check_termination": 1})
    free = MPC(P, solver="closed-form")  # same clipping to [0, U1_max]
    ad, bd, _ = plant(0.05)
    xm = np.zeros(2)
    failures = 0
    for k in range(100):
        args = (k * 0.05, float(xm[0]), float(xm[1]), 0.0, 0.0, -20.0, 0.0, 0.0)
        free._u_prev = ctrl._u_prev  # evaluate the clipped closed form from the same input
        u_ref = free.altitude_thrust(*args)
        u = ctrl.altitude_thrust(*args)
        status = ctrl.signals()["solver_status"]
        if status not in (1, 2):
            failures += 1
            assert u == pytest.approx(u_ref, abs=1e-12)
        assert 0.0 <= u <= P.U1_max
        xm = ad @ xm + bd * (u - HOVER)
    # OSQP runs (and fails, after one iteration) only on the samples where a thrust bound
    # binds: the first part of the 20 m climb; the others are the exact unconstrained optimum.
    assert failures > 20
    assert ctrl.solver_failures == failures


def test_non_finite_measurement_is_held_not_a_solver_failure():
    # A NaN measurement is a sensor fault (controllers.base): the last finite one is held.
    ctrl = MPC(P)
    ctrl.altitude_thrust(0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0)
    u = ctrl.altitude_thrust(0.05, math.nan, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0)
    assert math.isfinite(u)
    assert ctrl.solver_failures == 0 and ctrl.measurement_faults == 1
    assert ctrl.signals()["solver_status"] == STATUS_SOLVED


# ----------------------------------------------------------------------------- parameters
@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"Nc": 0}, "Nc"),
        ({"Nc": 2.5}, "Nc"),
        ({"Nc": True}, "Nc"),
        ({"Np": 2}, "Np"),
        ({"Np": 80.0}, "Np"),
        ({"dt": 0.0}, "dt"),
        ({"dt": -0.01}, "dt"),
        ({"dt": "fast"}, "dt"),
        ({"dt": math.nan}, "dt"),
        ({"r_w": -0.1}, "r_w"),
        ({"r_w": 0.0, "Nc": 20}, "r_w"),  # singular Hessian
        ({"alpha": 0.99}, "alpha"),
        ({"du_max": 0.0}, "du_max"),
        ({"du_max": -1.0}, "du_max"),
        ({"solver": "cvxpy"}, "solver"),
        ({"preview": "yes"}, "preview"),
        ({"constrain_thrust": 1}, "constrain_thrust"),
    ],
)
def test_bad_parameters_raise_naming_the_parameter(kwargs, name):
    with pytest.raises(ControllerConfigError, match=rf"^controller parameter {name}=") as err:
        MPC(P, **kwargs)
    assert isinstance(err.value, ValueError)
    assert "\n" not in str(err.value)


def test_nc_zero_message_is_exact():
    with pytest.raises(ControllerConfigError) as err:
        MPC(P, Nc=0)
    assert str(err.value) == "controller parameter Nc=0 is invalid: must be an integer >= 1"


def test_regular_r_w_zero_is_accepted_and_unreachable_targets_rejected():
    assert MPC(P, r_w=0.0).condition_number > 1e8
    with pytest.raises(ControllerConfigError, match="target"):
        dt_for_condition_number(P, 1e30, 80, 3, 0.3)
    with pytest.raises(ControllerConfigError, match="target"):
        dt_for_condition_number(P, 0.5, 80, 3, 0.3)
    with pytest.raises(ControllerConfigError, match="r_w"):
        dt_for_condition_number(P, 2.04e4, 80, 3, 0.0)


# ----------------------------------------------------------------------------- batch
def plant_step(ad, bd, z, v, u):
    """Elementwise ZOH step (same floating-point operations for floats and arrays)."""
    w = u - HOVER
    return ad[0, 0] * z + ad[0, 1] * v + bd[0] * w, ad[1, 0] * z + ad[1, 1] * v + bd[1] * w


@pytest.mark.parametrize(
    "kwargs",
    [{}, {"solver": "closed-form"}, {"du_max": 0.5}, {"alpha": 1.05}, {"constrain_thrust": False}],
)
def test_batch_equals_single_runs(kwargs):
    refs = np.array([-1.0, -20.0, 5.0, -0.3])
    z0 = np.array([0.0, 0.5, -1.0, 0.2])
    n, steps = len(refs), 250
    ad, bd, _ = plant(0.05)
    singles = []
    for i in range(n):
        ctrl = MPC(P, **kwargs)
        z, v, us, st = float(z0[i]), 0.0, [], []
        for k in range(steps):
            us.append(ctrl.altitude_thrust(k * 0.05, z, v, 0.0, 0.0, float(refs[i]), 0.0, 0.0))
            st.append(ctrl.signals().get("solver_status"))
            z, v = plant_step(ad, bd, z, v, us[-1])
        singles.append((np.array(us), st, ctrl.solver_failures))
    batch = MPC(P, **kwargs)
    batch.reset(n)
    z, v = z0.copy(), np.zeros(n)
    ub = []
    for k in range(steps):
        u = batch.altitude_thrust(
            k * 0.05, z, v, np.zeros(n), np.zeros(n), refs, np.zeros(n), np.zeros(n)
        )
        assert u.shape == (n,)
        if "solver" not in kwargs:
            np.testing.assert_array_equal(
                batch.signals()["solver_status"], [singles[i][1][k] for i in range(n)]
            )
        ub.append(u)
        z, v = plant_step(ad, bd, z, v, u)
    ub = np.array(ub)
    for i in range(n):
        np.testing.assert_array_equal(ub[:, i], singles[i][0])  # bit for bit
        assert batch.solver_failures[i] == singles[i][2]
    if "solver" not in kwargs and "constrain_thrust" not in kwargs:
        assert ub.max() == pytest.approx(P.U1_max) or "du_max" in kwargs  # bounds were active


def test_call_interface_shapes():
    ctrl = MPC(P)
    out = ctrl(0.0, np.zeros(2), (-1.0, 0.0, 0.0))
    assert out.shape == (4,) and out[0] == pytest.approx(HOVER - ctrl.K_y * 1.0, rel=1e-6)
    ctrl.reset(3)
    out = ctrl(0.0, np.zeros((3, 12)), (np.array([-1.0, 0.0, 1.0]), 0.0, 0.0))
    assert out.shape == (3, 4)
    assert out[1, 0] == pytest.approx(HOVER)


# ----------------------------------------------------------------------------- alpha
def test_exponential_weighting_conditioning_and_stability():
    base = MPC(P)
    ctrl = MPC(P, alpha=1.05)
    print(
        f"condition number alpha=1: {base.condition_number:.4g}, "
        f"alpha=1.05: {ctrl.condition_number:.4g}"
    )
    assert 50.0 < ctrl.condition_number < 200.0  # DESIGN.md: about 90
    assert ctrl.condition_number < base.condition_number / 100.0
    assert ctrl.K_y == pytest.approx(ctrl.K_mpc[-1], rel=1e-12)
    # first move equals the exponentially weighted least-squares problem on the real model
    F, Phi = prediction_by_simulation(0.05, 80, 3)
    w_y = 1.05 ** -np.arange(1, 81)
    w_u = 1.05 ** -np.arange(3)
    x, r = np.array([0.01, -0.02, 0.3]), -1.0
    du = first_move_lstsq(F, Phi, 0.3, np.full(80, r), x, w_y, w_u)[0]
    assert ctrl.K_y * r - ctrl.K_mpc @ x == pytest.approx(du, rel=1e-8)
    mags = np.abs(np.linalg.eigvals(ctrl.closed_loop_matrix))
    assert mags.max() < 1.0
    xs, us, status = closed_loop(ctrl, -20.0, 800)
    assert all(s == STATUS_SOLVED for s in status)
    assert us.min() >= -1e-6 and us.max() <= P.U1_max + 1e-6
    assert xs[-1, 2] == pytest.approx(-20.0, abs=1e-3)
    print(f"alpha=1.05 closed-loop eigenvalue magnitudes: {np.sort(mags)}")


# ----------------------------------------------------------------------------- preview
def test_preview_with_constant_reference_equals_held_set_point():
    held = MPC(P)
    prev = MPC(P, preview=True)
    prev.set_preview(lambda times: (np.full_like(times, -1.0), 0 * times, 0 * times))
    _, u_h, _ = closed_loop(held, -1.0, 100)
    _, u_p, _ = closed_loop(prev, -1.0, 100)
    np.testing.assert_allclose(u_p, u_h, rtol=1e-9)


def test_preview_reduces_ramp_lag():
    def ramp(t):
        return -np.minimum(np.asarray(t, dtype=float), 5.0)  # 1 m/s climb to 5 m

    def run(ctrl):
        ad, bd, _ = plant(0.05)
        ctrl.reset()
        xm, err = np.zeros(2), []
        for k in range(200):
            t = k * 0.05
            u = ctrl.altitude_thrust(
                t, float(xm[0]), float(xm[1]), 0.0, 0.0, float(ramp(t)), 0.0, 0.0
            )
            err.append(xm[0] - ramp(t))
            xm = ad @ xm + bd * (u - HOVER)
        return np.abs(err).max()

    preview = MPC(P, preview=True)
    preview.set_preview(ramp)
    e_prev, e_held = run(preview), run(MPC(P))
    assert e_prev < 0.5 * e_held
    cf = MPC(P, preview=True, solver="closed-form")
    cf.set_preview(ramp)
    assert run(cf) == pytest.approx(e_prev, rel=1e-5)


@pytest.mark.parametrize("solver", ["osqp", "closed-form"])
def test_preview_batch_equals_single_runs(solver):
    slopes = np.array([-1.0, -2.0, 0.5])
    n, steps = len(slopes), 150

    def reference(times):  # (Np, N): one ramp per run
        return (np.asarray(times)[:, None] * slopes[None, :],)

    ad, bd, _ = plant(0.05)
    singles = []
    for i in range(n):
        ctrl = MPC(P, preview=True, solver=solver)
        ctrl.set_preview(lambda times, i=i: np.asarray(times) * slopes[i])
        z, v, us = 0.0, 0.0, []
        for k in range(steps):
            t = k * 0.05
            us.append(ctrl.altitude_thrust(t, z, v, 0.0, 0.0, t * slopes[i], 0.0, 0.0))
            z, v = plant_step(ad, bd, z, v, us[-1])
        singles.append(us)
    batch = MPC(P, preview=True, solver=solver)
    batch.set_preview(reference)
    batch.reset(n)
    z, v, ub = np.zeros(n), np.zeros(n), []
    for k in range(steps):
        t = k * 0.05
        zero = np.zeros(n)
        ub.append(batch.altitude_thrust(t, z, v, zero, zero, t * slopes, zero, zero))
        z, v = plant_step(ad, bd, z, v, ub[-1])
    np.testing.assert_allclose(np.array(ub).T, np.array(singles), rtol=1e-9, atol=1e-9)
    assert np.array(ub).max() == pytest.approx(P.U1_max)  # the fast ramp saturates


def test_preview_without_reference_raises():
    ctrl = MPC(P, preview=True)
    with pytest.raises(RuntimeError, match="set_preview"):
        ctrl.altitude_thrust(0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0)


# ----------------------------------------------------------------------------- misc
def test_settings_are_plain_data():
    s = MPC(P, du_max=1.0).settings()
    assert json.loads(json.dumps(s)) == s
    assert s["Np"] == 80 and s["Nc"] == 3 and s["r_w"] == 0.3 and s["dt"] == 0.05
    assert s["constraints"] == {"thrust": [0.0, P.U1_max], "du_max": 1.0}
    assert s["preview"] is False and s["alpha"] == 1.0
    assert s["condition_number"] == pytest.approx(2.35e4, rel=1e-3)


def test_design_arrays_are_read_only():
    d = MPC(P).design
    with pytest.raises(ValueError):
        d.K_mpc[0] = 0.0


def test_reset_restarts_a_run_identically():
    ctrl = MPC(P)
    _, u1, _ = closed_loop(ctrl, -20.0, 80)
    _, u2, _ = closed_loop(ctrl, -20.0, 80)  # closed_loop calls reset()
    np.testing.assert_array_equal(u1, u2)


def test_step_time_single_run():
    ctrl = MPC(P)
    ad, bd, _ = plant(0.05)
    xm = np.zeros(2)
    n = 2000
    start = time.perf_counter()
    for k in range(n):
        u = ctrl.altitude_thrust(k * 0.05, float(xm[0]), float(xm[1]), 0.0, 0.0, -20.0, 0.0, 0.0)
        xm = ad @ xm + bd * (u - HOVER)
    per_step = (time.perf_counter() - start) / n * 1e6
    print(f"constrained OSQP step incl. a numpy plant update: {per_step:.1f} us")
    assert per_step < 500.0  # generous: CI machines vary; the target is <= 25 us


def test_preview_time_base_tracks_a_ramp_without_steady_error():
    """With the future reference z_d(t + iΔt), i = 1..Np, the integrator-augmented MPC follows
    a ramp with zero steady-state error; a preview one sample early or late leaves exactly
    rate·Δt. This pins the preview's time base."""
    from quadanalysis.references import Ramp
    from quadanalysis.simulate import simulate

    ramp = Ramp(rate=-1.0)

    def steady_error(shift: float) -> float:
        controller = MPC(P, preview=True, constrain_thrust=False)
        original = controller.set_preview
        controller.set_preview = lambda ref: original(lambda t: ramp(np.asarray(t) + shift))
        result = simulate(controller, ramp, 30.0, record_step=0.05)
        return float(np.mean(result.z[-20:] - result.reference[-20:, 0]))

    assert abs(steady_error(0.0)) < 1e-9
    dt = MPC(P).sample_time
    assert steady_error(dt) == pytest.approx(-dt, abs=1e-9)
    assert steady_error(-dt) == pytest.approx(dt, abs=1e-9)


# ----------------------------------------------------------------------------- exact QP
def enumerated_qp_move(F, Phi, r_w, x, u_prev, r, *, thrust=True, du_max=None):
    """First move of the constrained QP by enumerating active sets (Nc small).

    Cost ||R_s - F x - Φ ΔU||² + r_w ||ΔU||² with R_s = r; constraints 0 <= U1_prev +
    cumsum(ΔU) <= U1_max and/or |ΔU| <= du_max. Every choice of at most Nc active rows (each
    at its lower or upper bound) is solved as an equality-constrained least-squares problem
    with scipy's lstsq on the KKT system; the feasible candidate of lowest cost is the
    optimum (the problem is strictly convex). Independent of OSQP and of the module's solver.
    """
    import itertools

    Np, Nc = Phi.shape
    H = Phi.T @ Phi + r_w * np.eye(Nc)
    g = Phi.T @ (np.full(Np, r) - F @ x)
    rows, lo, hi = [], [], []
    if thrust:
        rows.append(np.tril(np.ones((Nc, Nc))))
        lo.append(np.full(Nc, -u_prev))
        hi.append(np.full(Nc, P.U1_max - u_prev))
    if du_max is not None:
        rows.append(np.eye(Nc))
        lo.append(np.full(Nc, -du_max))
        hi.append(np.full(Nc, du_max))
    A, lo, hi = np.vstack(rows), np.concatenate(lo), np.concatenate(hi)

    def cost(du):
        return du @ H @ du - 2.0 * g @ du

    best, best_cost = None, math.inf
    for k in range(Nc + 1):
        for subset in itertools.combinations(range(A.shape[0]), k):
            for sides in itertools.product((0, 1), repeat=k):
                a = A[list(subset)]
                b = np.array([(hi if s else lo)[i] for i, s in zip(subset, sides, strict=True)])
                kkt = np.block([[H, a.T], [a, np.zeros((k, k))]])
                sol = np.linalg.lstsq(kkt, np.concatenate([g, b]), rcond=None)[0]
                du = sol[:Nc]
                if np.all(A @ du >= lo - 1e-9) and np.all(A @ du <= hi + 1e-9):
                    c = cost(du)
                    if c < best_cost:
                        best, best_cost = du, c
    return best[0]


@pytest.mark.parametrize("r_w", [0.3, 1e-4])
@pytest.mark.parametrize(("z_d", "active"), [(-20.0, True), (-0.02, False)])
def test_moves_equal_an_exact_solve_of_the_qp(r_w, z_d, active):
    # At r_w = 1e-4 (κ(H) ≈ 6e7) OSQP alone stops about 0.03 N from the optimum; the moves
    # must be the optimum to 1e-6 N whether a constraint binds or not.
    ctrl = MPC(P, r_w=r_w)
    xs, us, status = closed_loop(ctrl, z_d, 40)
    assert all(s == STATUS_SOLVED for s in status)
    assert ctrl.solver_failures == 0 and ctrl.solver_inaccurate == 0
    F, Phi = prediction_by_simulation(0.05, ctrl.Np, ctrl.Nc)
    u_prev = np.concatenate([[HOVER], us[:-1]])
    binding = 0
    for k in range(0, 40, 2 if active else 8):
        ref = enumerated_qp_move(F, Phi, r_w, xs[k], u_prev[k], z_d)
        assert us[k] - u_prev[k] == pytest.approx(ref, abs=1e-6)
        binding += abs(us[k] - P.U1_max) < 1e-9 or us[k] < 1e-9
    assert (binding >= 5) if active else (binding == 0)


def test_move_bounds_and_thrust_bounds_together_are_exact():
    ctrl = MPC(P, du_max=0.5)
    xs, us, _ = closed_loop(ctrl, -20.0, 30)
    F, Phi = prediction_by_simulation(0.05, ctrl.Np, ctrl.Nc)
    u_prev = np.concatenate([[HOVER], us[:-1]])
    for k in range(0, 30, 3):
        ref = enumerated_qp_move(F, Phi, ctrl.r_w, xs[k], u_prev[k], -20.0, du_max=0.5)
        assert us[k] - u_prev[k] == pytest.approx(ref, abs=1e-6)
    assert np.abs(np.diff(np.concatenate([[HOVER], us]))).max() == pytest.approx(0.5)


@pytest.mark.parametrize("Nc", [1, 2, 5])
def test_moves_equal_an_exact_solve_for_every_control_horizon(Nc):
    # Nc = 1 once crashed in the generated KKT check (max() of a single argument).
    z_d = -60.0
    ctrl = MPC(P, Nc=Nc)
    xs, us, status = closed_loop(ctrl, z_d, 40)
    assert ctrl.solver_failures == 0 and ctrl.solver_inaccurate == 0
    F, Phi = prediction_by_simulation(0.05, ctrl.Np, Nc)
    u_prev = np.concatenate([[HOVER], us[:-1]])
    binding = 0
    for k in range(0, 40, 2):
        ref = enumerated_qp_move(F, Phi, ctrl.r_w, xs[k], u_prev[k], z_d)
        assert us[k] - u_prev[k] == pytest.approx(ref, abs=1e-6)
        binding += abs(us[k] - P.U1_max) < 1e-9 or us[k] < 1e-9
    assert binding >= 1


def _count_osqp(monkeypatch) -> list[int]:
    calls: list[int] = []
    original = _SolverHandle.solve

    def counting(self, *args):
        calls.append(1)
        return original(self, *args)

    monkeypatch.setattr(_SolverHandle, "solve", counting)
    return calls


def test_osqp_is_called_only_when_a_constraint_would_bind(monkeypatch):
    calls = _count_osqp(monkeypatch)
    closed_loop(MPC(P), -1.0, 100)  # the paper's step: no bound is ever near
    assert calls == []
    # The bound binds for the first samples of a 20 m climb; the previous sample's active
    # set or the rows the unconstrained optimum violates pass the KKT check every time.
    closed_loop(MPC(P), -20.0, 100)
    assert calls == []


def test_guessed_active_sets_change_the_speed_not_the_move(monkeypatch):
    guessed = closed_loop(MPC(P, Nc=5), -60.0, 60)[1]
    calls = _count_osqp(monkeypatch)
    monkeypatch.setattr(_ExactQP, "candidates", lambda self, previous, q, u_prev: [])
    solved = closed_loop(MPC(P, Nc=5), -60.0, 60)[1]
    assert len(calls) > 5  # without the guesses OSQP finds the new active sets
    np.testing.assert_allclose(guessed, solved, rtol=0, atol=1e-9)


def test_an_inaccurate_osqp_answer_is_counted_not_hidden(monkeypatch):
    # A solver that returns a move off the optimum with "solved" must be caught by the KKT
    # check: counted in solver_inaccurate and reported as "solved inaccurate".
    def sloppy(self, q, lo, hi):
        return STATUS_SOLVED, np.full(q.size, 0.1), np.zeros(lo.size)

    monkeypatch.setattr(_SolverHandle, "solve", sloppy)
    # no guessed active sets: every constrained sample goes to the (sloppy) solver
    monkeypatch.setattr(_ExactQP, "candidates", lambda self, previous, q, u_prev: [])
    ctrl = MPC(P)
    _, _, status = closed_loop(ctrl, -20.0, 5)
    assert ctrl.solver_inaccurate == 5 and ctrl.solver_failures == 0
    assert status == [STATUS_SOLVED_INACCURATE] * 5
    summary = simulate(MPC(P), Step(final=-20.0), 0.2).summary()
    # 0.2 s at 50 ms: the samples at 0, 50, 100 and 150 ms, all with the bound active.
    assert summary["solver_inaccurate"] == 4 and summary["solver_failures"] == 0


def test_status_codes_are_osqps():
    # written out in mpc.py so that building an MPC does not import osqp
    from osqp import SolverStatus

    from quadanalysis.controllers.mpc import STATUS_UNSOLVED

    assert STATUS_SOLVED == int(SolverStatus.OSQP_SOLVED)
    assert STATUS_SOLVED_INACCURATE == int(SolverStatus.OSQP_SOLVED_INACCURATE)
    assert STATUS_UNSOLVED == int(SolverStatus.OSQP_UNSOLVED)


def test_building_an_mpc_does_not_import_osqp():
    import subprocess
    import sys

    code = ("import sys; from quadanalysis.controllers.mpc import MPC; "
            "from quadanalysis.params import QuadParams; MPC(QuadParams()); "
            "print('osqp' in sys.modules)")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


# ----------------------------------------------------------------------------- the screen
def _unconstrained_feasibility(ctrl: MPC, draw, thrust: bool, du_max):
    """(feasible, distance to the nearest bound in N) of the unconstrained optimum, from the
    lstsq reference (simulated F, Φ), not from the module's gains."""
    z_d, dz, dzd, z, up = draw
    a = ctrl.alpha
    F, Phi = prediction_by_simulation(0.05, ctrl.Np, ctrl.Nc, a)
    rs = z_d * a ** -np.arange(1.0, ctrl.Np + 1)
    moves = first_move_lstsq(F, Phi, ctrl.r_w, rs, np.array([dz, dzd, z]))
    moves = moves * a ** np.arange(ctrl.Nc)  # real moves Δu(k+j) = α^j Δû(k+j)
    slack = []
    if thrust:
        u = up + np.cumsum(moves)
        slack += [*u, *(P.U1_max - u)]
    if du_max is not None:
        slack += [*(du_max - moves), *(du_max + moves)]
    margin = min(slack)
    return margin >= 0.0, abs(margin)


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"alpha": 1.05},
        {"du_max": 0.4},
        {"Nc": 1},
        {"Nc": 5, "du_max": 1.0},
        {"constrain_thrust": False, "du_max": 0.3},
    ],
)
def test_screen_accepts_exactly_the_feasible_unconstrained_optima(kwargs):
    # The screen is the hot path: it must return the closed form's move exactly when the
    # unconstrained optimum satisfies every constraint (then it is the QP's optimum), and
    # hand every other sample to the QP; the batch's mask must decide as it does.
    ctrl = MPC(P, **kwargs)
    thrust, du_max = kwargs.get("constrain_thrust", True), kwargs.get("du_max")
    rng, n = np.random.default_rng(13), 1000
    z_d = rng.uniform(-3.0, 1.0, n)  # m
    size = 10.0 ** rng.uniform(-2.0, 1.0, n)  # small and large errors, both bound kinds
    draws = np.column_stack(
        [
            z_d,
            size * rng.normal(0.0, 0.002, n),  # Δz, m
            size * rng.normal(0.0, 0.02, n),  # Δż, m/s
            z_d + size * rng.normal(0.0, 0.2, n),  # z, m
            P.U1_max * rng.beta(0.5, 0.5, n),  # U1_prev, N, often near a bound
        ]
    )
    k0, k1, k2 = (float(v) for v in ctrl.K_mpc)
    decided = []
    counts = {True: 0, False: 0}
    for draw in draws.tolist():
        z_d, dz, dzd, z, up = draw
        got = ctrl._qp.screen(*draw)
        decided.append(got is not None)
        feasible, distance = _unconstrained_feasibility(ctrl, draw, thrust, du_max)
        if distance < 1e-6:  # on a bound within the references' rounding: either is exact
            continue
        counts[feasible] += 1
        assert (got is not None) == feasible, draw
        if feasible:  # bit for bit the law's move, K_y z_d - K_mpc x
            assert got == ctrl.K_y * z_d - (k0 * dz + k1 * dzd + k2 * z)
    assert counts[True] > 30 and counts[False] > 30  # both kinds were drawn
    z_d, dz, dzd, z, up = draws.T
    du0 = ctrl.K_y * z_d - (k0 * dz + k1 * dzd + k2 * z)
    mask = ctrl._qp.screen_mask(z_d, dz, dzd, z, du0, up)
    np.testing.assert_array_equal(mask, decided)


def test_screen_leaves_a_previous_input_the_solver_cannot_take():
    # U1_prev outside [0, U1_max] would give OSQP l > u: such a sample goes to the solver
    # path (counted there as a failure), even when every predicted U1 is inside the bounds.
    ctrl = MPC(P)
    rising = (-1.0, 0.0, 0.05, -0.95)  # predicted U1 - U1_prev ≈ 0.65, 0.86, 0.66 N
    falling = (-1.0, 0.0, -0.05, -1.05)  # the mirror image, ≈ -0.65, -0.86, -0.66 N
    assert ctrl._qp.screen(*rising, 0.02) is not None
    assert ctrl._qp.screen(*rising, -0.02) is None
    assert ctrl._qp.screen(*falling, P.U1_max - 0.02) is not None
    assert ctrl._qp.screen(*falling, P.U1_max + 0.02) is None
    for up in (math.nan, math.inf):
        assert ctrl._qp.screen(*rising, up) is None
    ctrl.reset()
    ctrl._u_prev = -0.02
    ctrl.altitude_thrust(0.0, -0.95, 0.05, 0.0, 0.0, -1.0, 0.0, 0.0)
    assert ctrl.solver_failures == 1
    free = MPC(P, constrain_thrust=False)
    for up in (math.nan, math.inf, -math.inf):
        assert free._qp.screen(*rising, up) is None


@pytest.mark.parametrize("kwargs", [{}, {"constrain_thrust": False}])
def test_a_non_finite_move_is_a_solver_failure_not_screened(kwargs):
    # Without any constraint row nothing bounds the move: the screen must still reject a
    # non-finite one, which the solver path counts as a failure (status unsolved).
    ctrl = MPC(P, **kwargs)
    u1 = ctrl.altitude_thrust(0.0, 0.0, 0.0, 0.0, 0.0, math.inf, 0.0, 0.0)
    assert ctrl.solver_failures == 1
    assert ctrl.signals()["solver_status"] not in (STATUS_SOLVED, STATUS_SOLVED_INACCURATE)
    assert not (math.isfinite(u1) and 0.0 < u1 < P.U1_max)


def test_unconstrained_samples_take_the_screen_alone(monkeypatch):
    # The paper's step never nears a bound: every sample must be settled by the screen
    # (no general step, no q, no solver) with exactly the closed form's move.
    def general(self, *args):
        raise AssertionError("sample left the fast path")

    monkeypatch.setattr(MPC, "_general_move", general)
    _, us_qp, status = closed_loop(MPC(P), -1.0, 200)
    _, us_cf, _ = closed_loop(MPC(P, solver="closed-form"), -1.0, 200)
    assert status == [STATUS_SOLVED] * 200
    np.testing.assert_array_equal(us_qp, us_cf)
