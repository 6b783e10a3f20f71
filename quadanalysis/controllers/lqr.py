"""Discrete LQR altitude control with integral action: a baseline beyond the paper.

Design model: the hover model of eq. (18), z̈ = g − U1/m (z down, NED, level attitude). As for
the PID, the law is a thrust deviation u about a feed-forward, U1 = m (g − z̈_d) + u, so that the
tracking error e = z − z_d obeys ë = −u/m exactly on the nominal model whatever the (smooth)
reference. The error pair (e, ė) is discretized by zero-order hold at the sample time T, where
the double integrator has the exact closed form, and augmented with the running sum of the
error σ (m·s):

    x_k = [e_k, ė_k, σ_k],   σ_{k+1} = σ_k + T e_k,
    A_d = [[1, T, 0], [0, 1, 0], [T, 0, 1]],   B_d = [−T²/(2m), −T/m, 0]ᵀ.

The gain minimizes Σ_k (x_kᵀ Q x_k + r u_k²) with Q = diag(q_z, q_z_dot, q_integral), through
``control.dlqr``; the law is u_k = −K x_k. Because σ_k holds the errors before sample k, the
augmented state is a true state of the sampled loop and the closed loop is exactly
x_{k+1} = (A_d − B_d K) x_k on the hover plant. (The exact ZOH integral of e over a sample also
contains a T³/(6m)·u term; integrating that would leave a steady error whenever u ≠ 0, i.e.
under any mass error, so the plain sum of the sampled error is used.)

Why a step overshoots: with the feed-forward, the nominal steady state has u = 0 and therefore
σ_∞ = 0, so Σ_k e_k T = 0 over a step response. Whatever the weights, the area of the overshoot
equals the area of the rise; a small overshoot is only bought with a slow integrator (slow
rejection of a mass or thrust error). The defaults take the integrator fast enough to remove
a 23 % mass error within about 4 s, at the price of about 20 % overshoot on a bare 1 m step;
smooth references (ramps, trapezoids) are tracked with zero steady error thanks to the
feed-forward of ż_d and z̈_d.

Weights (defaults, with r = 1 N⁻² as the reference scale):

* ``q_z = 50`` 1/m², ``q_z_dot = 10`` s²/m², ``q_integral = 40`` 1/(m²·s²), ``r = 1`` 1/N².
  In Bryson's terms, 1 N of thrust deviation is traded against 0.14 m of altitude error,
  0.32 m/s of rate error and 0.16 m·s of integrated error. On the OS4 vehicle (m = 0.65 kg,
  T = 10 ms) this gives K ≈ [−10.24 N/m, −4.74 N·s/m, −6.09 N/(m·s)], real closed-loop poles at
  about −4.13, −2.37 and −0.99 rad/s, a 1 m step settling (2 %) in about 4.3 s with 20 %
  overshoot and a peak deviation of about 10 N (the Table 1 PID starts at 8.85 N), a lower gain
  margin of about −21.7 dB, an upper one of about +28.8 dB and a phase margin of about 71°.
  They were chosen on a logarithmic grid of weights for settling below 5 s, all poles real
  and a step still settling with ±25 % mass error.
* ``dt = 0.01`` s: the discrete design accounts for the zero-order hold exactly, so there is
  no need to run at the 1 ms that the PID and SMC use to mimic the paper's continuous model;
  100 Hz is a typical altitude-loop rate and the loop bandwidth (gain crossover about
  7.4 rad/s) is far below the Nyquist frequency (314 rad/s). The gain changes by under 4 %
  between 1 ms and 10 ms.

Tilt: on the 6-DOF model z̈ = g − (U1/m) cos φ cos θ (eq. (15)); dividing U1 by cos φ cos θ, as
the SMC does, makes the altitude loop the design model again (guarded by ``min_tilt_cosine``).
On the hover plant φ = θ = 0 and the division is skipped.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from quadanalysis.controllers.base import (
    AltitudeController,
    AttitudeStabilizer,
    ControllerConfigError,
    Scalar,
    require,
    require_number,
)
from quadanalysis.params import QuadParams

__all__ = [
    "LQR",
    "LQRSettings",
    "LQRStability",
    "augmented_hover_model",
    "lqr_evidence",
    "lqr_stability",
]


def augmented_hover_model(mass: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """ZOH model of the hover error dynamics (eq. (18)) augmented with the error sum.

    Parameters
    ----------
    mass : float
        Vehicle mass m, kg (> 0).
    dt : float
        Sample time T, s (> 0).

    Returns
    -------
    A_d : ndarray (3, 3)
        State matrix for x = [e (m), ė (m/s), σ (m·s)].
    B_d : ndarray (3, 1)
        Input matrix for the thrust deviation u, N.
    """
    A_d = np.array([[1.0, dt, 0.0], [0.0, 1.0, 0.0], [dt, 0.0, 1.0]])
    B_d = np.array([[-dt * dt / (2.0 * mass)], [-dt / mass], [0.0]])
    return A_d, B_d


def _readonly(array: Any, dtype: type = float) -> np.ndarray:
    array = np.array(array, dtype=dtype)
    array.setflags(write=False)
    return array


class LQR(AltitudeController):
    """Discrete LQR with integral action on the hover model (eq. (18)); see the module notes.

    Parameters
    ----------
    params : QuadParams
        Nominal vehicle (m and g enter the model and the feed-forward).
    q_z : float
        Weight on the altitude error e, 1/m² (> 0: the cost must see the error).
    q_z_dot : float
        Weight on the rate error ė, s²/m² (≥ 0).
    q_integral : float
        Weight on the error sum σ, 1/(m²·s²) (> 0: otherwise the integrator mode is not seen
        by the cost and the Riccati equation has no stabilizing solution).
    r : float
        Weight on the thrust deviation u, 1/N² (> 0).
    dt : float
        Sample time, s (> 0; default 10 ms).
    feedforward : bool
        Add −m z̈_d to the hover thrust (default True); without it a reference acceleration
        acts on the loop as a disturbance.
    tilt_compensation : bool
        Divide U1 by cos φ cos θ (default True).
    min_tilt_cosine : float
        The divisor is clamped to at least this value, in (0, 1) (default 0.1, about 84°).
    attitude : AttitudeStabilizer or None
        Source of U2..U4.

    Attributes
    ----------
    K : ndarray (1, 3)
        Gain row, units N/m, N·s/m, N/(m·s); u = −K x. Its entries are negative: more thrust
        lifts the vehicle, which makes z (down) decrease.
    A_d, B_d : ndarray (3, 3), (3, 1)
        Augmented discrete design model (:func:`augmented_hover_model`).
    Q : ndarray (3, 3)
        diag(q_z, q_z_dot, q_integral).
    P : ndarray (3, 3)
        Solution of the discrete algebraic Riccati equation.
    """

    name = "lqr"

    def __init__(
        self,
        params: QuadParams,
        *,
        q_z: float = 50.0,
        q_z_dot: float = 10.0,
        q_integral: float = 40.0,
        r: float = 1.0,
        dt: float = 0.01,
        feedforward: bool = True,
        tilt_compensation: bool = True,
        min_tilt_cosine: float = 0.1,
        attitude: AttitudeStabilizer | None = None,
    ) -> None:
        if not isinstance(params, QuadParams):
            raise TypeError("params must be a QuadParams")
        positive = "must be > 0 (the cost must weigh the altitude error and its integral)"
        self.q_z = require_number("q_z", q_z)
        require(self.q_z > 0.0, "q_z", q_z, positive)
        self.q_z_dot = require_number("q_z_dot", q_z_dot, minimum=0.0)
        self.q_integral = require_number("q_integral", q_integral)
        require(self.q_integral > 0.0, "q_integral", q_integral, positive)
        self.r = require_number("r", r, strictly_positive=True)
        dt = require_number("dt", dt, strictly_positive=True)
        for key, flag in (("feedforward", feedforward), ("tilt_compensation", tilt_compensation)):
            require(isinstance(flag, bool), key, flag, "must be true or false")
        self.feedforward = feedforward
        self.tilt_compensation = tilt_compensation
        self.min_tilt_cosine = require_number(
            "min_tilt_cosine", min_tilt_cosine, strictly_positive=True
        )
        require(self.min_tilt_cosine < 1.0, "min_tilt_cosine", min_tilt_cosine, "must be < 1")

        A_d, B_d = augmented_hover_model(params.m, dt)
        Q = np.diag([self.q_z, self.q_z_dot, self.q_integral])
        K, P = _dlqr(A_d, B_d, Q, self.r, dt)
        self.A_d, self.B_d, self.Q = _readonly(A_d), _readonly(B_d), _readonly(Q)
        self.K, self.P = _readonly(K), _readonly(P)
        # the hot path multiplies plain floats: u = k_e e + k_rate ė + k_sum σ with k = −K
        self._k_error, self._k_rate, self._k_sum = (-float(v) for v in K.ravel())
        self._mass, self._g = float(params.m), float(params.g)
        super().__init__(params, dt, attitude)

    @property
    def closed_loop_matrix(self) -> np.ndarray:
        """A_d − B_d K on the design model."""
        return self.A_d - self.B_d @ self.K

    @property
    def closed_loop_eigenvalues(self) -> np.ndarray:
        """Eigenvalues of A_d − B_d K (complex, inside the unit circle)."""
        return np.linalg.eigvals(self.closed_loop_matrix).astype(complex)

    def reset(self, batch_size: int | None = None) -> None:
        self.batch_size = batch_size
        self._reset_measurements(batch_size)
        self._sum: Scalar = 0.0 if batch_size is None else np.zeros(batch_size)

    def altitude_thrust(self, t, z, z_dot, phi, theta, z_d, z_d_dot, z_d_ddot):
        z, z_dot, phi, theta = self._measured(z, z_dot, phi, theta, z_d, z_d_dot)
        error = z - z_d
        error_sum = self._sum
        u = self._k_error * error + self._k_rate * (z_dot - z_d_dot) + self._k_sum * error_sum
        self._sum = error_sum + self.sample_time * error
        if self.feedforward:
            thrust = self._mass * (self._g - z_d_ddot) + u
        else:
            thrust = self._mass * self._g + u
        if not self.tilt_compensation or (isinstance(phi, float) and phi == 0.0 and theta == 0.0):
            return thrust  # level (always so on the hover plant): skip the trigonometry
        if isinstance(phi, float) and isinstance(theta, float):
            return thrust / max(math.cos(phi) * math.cos(theta), self.min_tilt_cosine)
        return thrust / np.maximum(np.cos(phi) * np.cos(theta), self.min_tilt_cosine)

    def signals(self) -> dict[str, Scalar]:
        """``integral``: the error sum σ (m·s) that the next sample will use."""
        return {"integral": self._sum}

    def settings(self) -> dict[str, Any]:
        return {
            "q_z": self.q_z,
            "q_z_dot": self.q_z_dot,
            "q_integral": self.q_integral,
            "r": self.r,
            "sample_time": self.sample_time,
            "feedforward": self.feedforward,
            "tilt_compensation": self.tilt_compensation,
            "min_tilt_cosine": self.min_tilt_cosine if self.tilt_compensation else None,
        }


def riccati_doubling(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, max_iterations: int = 64
) -> np.ndarray | None:
    """The stabilizing solution P of the discrete algebraic Riccati equation
    AᵀPA − P − AᵀPB (R + BᵀPB)⁻¹ BᵀPA + Q = 0, by the structure-preserving doubling algorithm.

    With A₀ = A, G₀ = B R⁻¹ Bᵀ, H₀ = Q and W = I + Gₖ Hₖ::

        Aₖ₊₁ = Aₖ W⁻¹ Aₖ,   Gₖ₊₁ = Gₖ + Aₖ W⁻¹ Gₖ Aₖᵀ,   Hₖ₊₁ = Hₖ + Aₖᵀ Hₖ W⁻¹ Aₖ

    Hₖ converges to P quadratically, the error shrinking as ρ^(2^k) with ρ the closed loop's
    spectral radius (Chu, Fan, Lin and Wang 2004, "Structure-preserving algorithms for
    periodic discrete-time algebraic Riccati equations"; Lin and Xu 2006). numpy only.

    Parameters
    ----------
    A : ndarray (n, n)
    B : ndarray (n, m)
    Q : ndarray (n, n), symmetric positive semi-definite
    R : ndarray (m, m), symmetric positive definite

    Returns
    -------
    ndarray (n, n) or None
        P, symmetric; None if the iteration does not converge within ``max_iterations`` or
        the result does not solve the equation to a relative residual of 1e-10 (the caller
        then uses another solver).
    """
    n = A.shape[0]
    identity = np.eye(n)
    a = np.array(A, dtype=float)
    g = B @ np.linalg.solve(R, B.T)
    h = np.array(Q, dtype=float)
    g, h = 0.5 * (g + g.T), 0.5 * (h + h.T)
    # without a stabilizing solution the iterates overflow: that is checked (None, and the
    # caller's other solver), not a warning for whoever designs the controller
    with np.errstate(over="ignore", invalid="ignore"):
        for _ in range(max_iterations):
            w = identity + g @ h
            w_a = np.linalg.solve(w, a)
            w_g = np.linalg.solve(w, g)
            h_next = h + a.T @ h @ w_a
            g = g + a @ w_g @ a.T
            a = a @ w_a
            g, h_next = 0.5 * (g + g.T), 0.5 * (h_next + h_next.T)
            done = np.max(np.abs(h_next - h)) <= 1e-15 * np.max(np.abs(h_next))
            h = h_next
            if not np.all(np.isfinite(h)):
                return None
            if done:
                break
        else:
            return None
    gain_part = A.T @ h @ B
    residual = A.T @ h @ A - h - gain_part @ np.linalg.solve(R + B.T @ h @ B, gain_part.T) + Q
    scale = max(np.max(np.abs(h)), np.max(np.abs(Q)), 1e-300)
    return h if np.max(np.abs(residual)) <= 1e-10 * scale else None


def _dlqr(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, r: float, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """Gain and Riccati solution, or a ControllerConfigError naming the parameters."""
    names = f"q_z={Q[0, 0]:g}, q_z_dot={Q[1, 1]:g}, q_integral={Q[2, 2]:g}, r={r:g}, dt={dt:g}"
    try:
        # extreme weights make the solver warn before it fails; the failure is reported below
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore", RuntimeWarning)
            # the stabilizing Riccati solution and control.dlqr's gain formula (tests hold
            # both equal to control.dlqr and scipy): validating the [lqr] settings, which
            # every command does, imports neither python-control (~1.5 s) nor scipy.linalg
            # (~0.2 s); scipy's solver only where the doubling below does not converge
            R = np.array([[r]])
            P = riccati_doubling(A, B, Q, R)
            if P is None:
                import scipy.linalg

                P = scipy.linalg.solve_discrete_are(A, B, Q, R)
            K = np.linalg.solve(B.T @ P @ B + R, B.T @ P @ A)
    except (ValueError, ArithmeticError, np.linalg.LinAlgError) as error:
        raise ControllerConfigError(
            f"controller parameters {names} are invalid: the Riccati equation has no "
            f"stabilizing solution in floating point ({error}); use weights of moderate ratio"
        ) from None
    K, P = np.asarray(K, dtype=float), np.asarray(P, dtype=float)
    finite = bool(np.all(np.isfinite(K)) and np.all(np.isfinite(P)))
    radius = float(np.max(np.abs(np.linalg.eigvals(A - B @ K)))) if finite else math.inf
    if not radius < 1.0:
        raise ControllerConfigError(
            f"controller parameters {names} are invalid: the design is numerically degenerate "
            f"(closed-loop spectral radius {radius:.6g}); use weights of moderate ratio"
        )
    return K, P


# --------------------------------------------------------------------------- stability


@dataclass(frozen=True, eq=False)
class LQRStability:
    """Stability evidence of the LQR loop broken at the plant input u.

    L(z) = K (zI − A_d)⁻¹ B_d with A_d, B_d of the *plant's* mass (the vehicle passed to
    :func:`lqr_stability`), K of the controller; frequencies ω in rad/s with z = e^{jωT}.

    Attributes
    ----------
    dt : float
        Sample time T, s.
    design_mass, plant_mass : float
        Mass of the controller's model and of the loop analysed, kg.
    weights : dict
        q_z, q_z_dot, q_integral, r.
    gain : ndarray (3,)
        K, units N/m, N·s/m, N/(m·s).
    A, B : ndarray (3, 3), (3,)
        Augmented discrete plant model of the analysed loop.
    closed_loop_eigenvalues : ndarray complex (3,)
        Eigenvalues of A − B K.
    closed_loop_poles_rad_s : ndarray complex (3,)
        Their s-plane equivalents ln(λ)/T, rad/s.
    spectral_radius : float
    stable : bool
        Spectral radius < 1.
    riccati_solution : ndarray (3, 3)
        P of the discrete algebraic Riccati equation of the design.
    riccati_min_eigenvalue : float
        Smallest eigenvalue of P (> 0: V = xᵀPx is a Lyapunov function of the design loop).
    riccati_residual : float
        ‖AᵀPA − P − AᵀPB (r + BᵀPB)⁻¹ BᵀPA + Q‖_F / ‖P‖_F on the design model.
    stable_gain_range : (float, float) or None
        Gain factors (k_low, k_high) on L between which the loop stays stable (k_high may be
        ``math.inf``); None if the loop is unstable at k = 1.
    gain_margin_lower_db, gain_margin_upper_db : float or None
        20·log10 of k_low (≤ 0 dB) and k_high (≥ 0 dB); None when unbounded (k_low = 0,
        k_high = ∞) or when the loop is unstable.
    gain_margin_lower_crossover_rad_s, gain_margin_upper_crossover_rad_s : float or None
        Phase crossovers of those limits, rad/s.
    phase_crossovers_rad_s : list of float
        Every ω in (0, π/T] with L(e^{jωT}) real and negative (π/T included when L(−1) < 0).
    phase_margin_deg : float or None
        Smallest phase margin over the gain crossovers, deg.
    gain_crossover_rad_s : float or None
    gain_crossovers_rad_s, phase_margins_deg : list of float
    return_difference_min : float
        min over ω in (0, π/T] of |1 + L(e^{jωT})| (the distance of the Nyquist curve to −1).
    return_difference_min_frequency_rad_s : float
    sensitivity_peak : float
        1 / return_difference_min.
    return_difference_bound : float
        sqrt(r / (r + BᵀPB)) of the design: the discrete Kalman equality
        (r + BᵀPB) |1 + L|² = r + ‖Q^½ (zI − A)⁻¹ B‖² makes this a lower bound of |1 + L| on
        the design model. It is below 1: the continuous LQR guarantee (|1 + L| ≥ 1, hence gain
        margins [1/2, ∞) and 60° phase margin) does not hold in discrete time.
    kalman_equality_residual : float
        Largest relative error of that equality over the frequency grid (design model).
    guaranteed_gain_range : (float, float)
        (1/(1 + α), 1/(1 − α)) with α = return_difference_min (k_high ∞ for α ≥ 1): gains that
        cannot destabilize because −1/k stays in the disc of radius α around −1.
    guaranteed_phase_margin_deg : float
        2·arcsin(α/2), deg.
    disk_margin : float
        Balanced disk margin, min over ω of 2|1 + L|/|1 − L|.
    disk_margin_frequency_rad_s : float
    python_control : dict
        ``control.stability_margins`` on the same discrete loop: gm, pm, sm, wpc, wgc, wms,
        and ``method`` ("poly", or "frd" where python-control falls back to frequency data
        because it expects its polynomial method to be inaccurate, as at T = 1 ms; there its
        sm is not the distance to −1: 5.8e5 at 0.004 rad/s for the default weights).
        python-control 0.10 keeps only phase crossovers with 0 ≤ ωT < π, so a crossover at the
        Nyquist frequency (where the upper gain margin of this loop sits) is not in its
        answer; its gm is then the lower margin. Its sm search runs over 0 < ωT < 2π, so wms
        may be reported above π/T (the mirror image of the same point).
    nyquist_frequency_rad_s : float
        π/T.
    omega_rad_s : ndarray
        Frequency grid of the evaluation, rad/s.
    loop_response : ndarray complex
        L(e^{jωT}) on that grid.
    """

    dt: float
    design_mass: float
    plant_mass: float
    weights: dict[str, float]
    gain: np.ndarray
    A: np.ndarray
    B: np.ndarray
    closed_loop_eigenvalues: np.ndarray
    closed_loop_poles_rad_s: np.ndarray
    spectral_radius: float
    stable: bool
    riccati_solution: np.ndarray
    riccati_min_eigenvalue: float
    riccati_residual: float
    stable_gain_range: tuple[float, float] | None
    gain_margin_lower_db: float | None
    gain_margin_upper_db: float | None
    gain_margin_lower_crossover_rad_s: float | None
    gain_margin_upper_crossover_rad_s: float | None
    phase_crossovers_rad_s: list[float]
    phase_margin_deg: float | None
    gain_crossover_rad_s: float | None
    gain_crossovers_rad_s: list[float]
    phase_margins_deg: list[float]
    return_difference_min: float
    return_difference_min_frequency_rad_s: float
    sensitivity_peak: float
    return_difference_bound: float
    kalman_equality_residual: float
    guaranteed_gain_range: tuple[float, float]
    guaranteed_phase_margin_deg: float
    disk_margin: float
    disk_margin_frequency_rad_s: float
    python_control: dict[str, Any]
    nyquist_frequency_rad_s: float
    omega_rad_s: np.ndarray
    loop_response: np.ndarray

    @property
    def riccati_positive_definite(self) -> bool:
        return bool(self.riccati_min_eigenvalue > 0.0)

    @property
    def continuous_guarantee_holds(self) -> bool:
        """Whether |1 + L| ≥ 1 at every frequency (always so for a continuous LQR loop)."""
        return bool(self.return_difference_min >= 1.0)

    def bode(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ω rad/s, |L| dB, ∠L deg unwrapped from −270° at low frequency: three integrators)."""
        phase = np.degrees(np.unwrap(np.angle(self.loop_response)))
        phase = phase + 360.0 * round((-270.0 - phase[0]) / 360.0)
        return self.omega_rad_s, 20.0 * np.log10(np.abs(self.loop_response)), phase

    def to_dict(self, include_series: bool = False) -> dict[str, Any]:
        """Plain JSON-ready data: floats, lists, complex as [re, im], infinities as None (with
        a ``*_reason`` sibling); ``include_series`` adds the Bode data under ``series``."""
        low, high = self.stable_gain_range if self.stable_gain_range else (None, None)
        g_low, g_high = self.guaranteed_gain_range
        out: dict[str, Any] = {
            "dt": self.dt,
            "design_mass": self.design_mass,
            "plant_mass": self.plant_mass,
            "weights": dict(self.weights),
            "gain": [float(v) for v in self.gain],
            "A": self.A.tolist(),
            "B": [float(v) for v in self.B],
            "closed_loop_eigenvalues": _pairs(self.closed_loop_eigenvalues),
            "closed_loop_poles_rad_s": _pairs(self.closed_loop_poles_rad_s),
            "spectral_radius": self.spectral_radius,
            "stable": self.stable,
            "riccati_solution": self.riccati_solution.tolist(),
            "riccati_min_eigenvalue": self.riccati_min_eigenvalue,
            "riccati_positive_definite": self.riccati_positive_definite,
            "riccati_residual": self.riccati_residual,
            "stable_gain_range": None if low is None else [low, _finite(high)],
            "gain_margin_lower_db": self.gain_margin_lower_db,
            "gain_margin_upper_db": self.gain_margin_upper_db,
            "gain_margin_lower_crossover_rad_s": self.gain_margin_lower_crossover_rad_s,
            "gain_margin_upper_crossover_rad_s": self.gain_margin_upper_crossover_rad_s,
            "phase_crossovers_rad_s": list(self.phase_crossovers_rad_s),
            "phase_margin_deg": self.phase_margin_deg,
            "gain_crossover_rad_s": self.gain_crossover_rad_s,
            "gain_crossovers_rad_s": list(self.gain_crossovers_rad_s),
            "phase_margins_deg": list(self.phase_margins_deg),
            "return_difference_min": self.return_difference_min,
            "return_difference_min_frequency_rad_s": self.return_difference_min_frequency_rad_s,
            "sensitivity_peak": self.sensitivity_peak,
            "return_difference_bound": self.return_difference_bound,
            "kalman_equality_residual": self.kalman_equality_residual,
            "continuous_guarantee_holds": self.continuous_guarantee_holds,
            "guaranteed_gain_range": [g_low, _finite(g_high)],
            "guaranteed_phase_margin_deg": self.guaranteed_phase_margin_deg,
            "disk_margin": self.disk_margin,
            "disk_margin_frequency_rad_s": self.disk_margin_frequency_rad_s,
            "python_control": dict(self.python_control),
            "nyquist_frequency_rad_s": self.nyquist_frequency_rad_s,
        }
        if self.stable_gain_range is not None:
            if self.gain_margin_lower_db is None:
                out["gain_margin_lower_reason"] = "no destabilizing gain reduction (k_low = 0)"
            if self.gain_margin_upper_db is None:
                out["gain_margin_upper_reason"] = "no destabilizing gain increase (k_high = inf)"
        else:
            out["stable_gain_range_reason"] = "closed loop unstable at k = 1"
        if self.phase_margin_deg is None:
            out["phase_margin_reason"] = "|L| never crosses 1 below the Nyquist frequency"
        if include_series:
            omega, magnitude_db, phase_deg = self.bode()
            out["series"] = {
                "omega_rad_s": omega.tolist(),
                "magnitude_db": magnitude_db.tolist(),
                "phase_deg": phase_deg.tolist(),
            }
        out["verdict"] = self.verdict()
        return out

    def verdict(self) -> str:
        """One sentence for reports."""
        if not self.stable:
            return (
                f"LQR closed loop UNSTABLE: spectral radius {self.spectral_radius:.4f} "
                f"(plant mass {self.plant_mass:g} kg)."
            )
        low, high = self.stable_gain_range or (math.nan, math.nan)
        margins = []
        if self.gain_margin_lower_db is not None:
            margins.append(f"{self.gain_margin_lower_db:.1f} dB")
        if self.gain_margin_upper_db is not None:
            margins.append(f"+{self.gain_margin_upper_db:.1f} dB")
        pm = "none" if self.phase_margin_deg is None else f"{self.phase_margin_deg:.1f} deg"
        return (
            f"LQR closed loop stable: spectral radius {self.spectral_radius:.4f}, Riccati P "
            f"{'> 0' if self.riccati_positive_definite else 'NOT positive definite'}; "
            f"stable for {low:.4g} < k < {high:.4g} (gain margins {', '.join(margins)}), "
            f"phase margin {pm}; min |1 + L| = {self.return_difference_min:.4f} "
            f"(discrete Kalman bound {self.return_difference_bound:.4f}; the continuous "
            f"guarantee |1 + L| >= 1 {'holds' if self.continuous_guarantee_holds else 'fails'})."
        )


def _finite(value: float | None) -> float | None:
    return None if value is None or not math.isfinite(value) else float(value)


def _pairs(values: Any) -> list[list[float]]:
    """Complex values as [re, im], sorted by real then imaginary part."""
    values = np.asarray(values, dtype=complex).ravel()
    order = np.lexsort((values.imag, values.real))
    return [[float(v.real), float(v.imag)] for v in values[order]]


def _characteristic_polynomial(matrix: np.ndarray) -> np.ndarray:
    """det(zI − M) by Faddeev-LeVerrier (traces and products only).

    ``np.poly`` goes through eigenvalues, which for the triple eigenvalue 1 of A_d carry errors
    of order ε^(1/3) ≈ 6e-6; this recursion is exact up to rounding.
    """
    n = matrix.shape[0]
    coefficients = [1.0]
    m_k = np.zeros_like(matrix)
    identity = np.eye(n)
    for k in range(1, n + 1):
        m_k = matrix @ m_k + coefficients[-1] * identity
        coefficients.append(-float(np.trace(matrix @ m_k)) / k)
    return np.array(coefficients)


def lqr_stability(
    params: QuadParams,
    controller: LQR | None = None,
    *,
    n_frequencies: int = 4000,
) -> LQRStability:
    """Eigenvalues, Riccati check, loop margins and return difference of the LQR loop.

    Parameters
    ----------
    params : QuadParams
        The vehicle the loop is closed on (normally the controller's own; another mass gives
        the margins of an off-nominal plant).
    controller : LQR, optional
        Default ``LQR(params)``.
    n_frequencies : int
        Points of the logarithmic grid over (10⁻⁶ π/T, π/T] on which crossovers and minima
        are bracketed before refinement.

    Returns
    -------
    LQRStability
    """
    if not isinstance(params, QuadParams):
        raise TypeError("params must be a QuadParams")
    controller = LQR(params) if controller is None else controller
    if not isinstance(controller, LQR):
        raise TypeError("controller must be an LQR")
    dt = controller.sample_time
    K = np.asarray(controller.K, dtype=float)
    A, B = augmented_hover_model(params.m, dt)
    closed = A - B @ K
    eigenvalues = np.linalg.eigvals(closed).astype(complex)
    radius = float(np.max(np.abs(eigenvalues)))

    # L(z) = N(z)/D(z) with D = det(zI − A) and D + N = det(zI − A + BK).
    den = _characteristic_polynomial(A)
    num = _characteristic_polynomial(closed) - den

    def loop(w: Any) -> Any:
        z = np.exp(1j * np.asarray(w) * dt)
        return np.polyval(num, z) / np.polyval(den, z)

    nyquist = math.pi / dt
    omega = np.geomspace(1e-6 * nyquist, nyquist, int(n_frequencies))
    response = loop(omega)

    phase_crossovers = [
        w for w in _roots(lambda w: float(np.imag(loop(w))), omega[:-1]) if loop(w).real < 0
    ]
    if response[-1].real < 0.0:  # L(−1) is real: a phase crossover at the Nyquist frequency
        phase_crossovers.append(nyquist)
    gain_crossovers = _roots(lambda w: float(abs(loop(w))) - 1.0, omega)
    phase_margins = [
        float(np.remainder(np.degrees(np.angle(loop(w))), 360.0) - 180.0) for w in gain_crossovers
    ]

    stable = radius < 1.0
    critical = [(-1.0 / float(loop(w).real), w) for w in phase_crossovers]
    below = [c for c in critical if c[0] < 1.0]
    above = [c for c in critical if c[0] > 1.0]
    lower = max(below) if below else (0.0, None)
    upper = min(above) if above else (math.inf, None)
    gain_range = (float(lower[0]), float(upper[0])) if stable else None

    def distance(w: float) -> float:
        return float(abs(1.0 + loop(w)))

    def disk(w: float) -> float:
        value = loop(w)
        return float(2.0 * abs(1.0 + value) / abs(1.0 - value))

    w_rd, alpha = _minimum(distance, omega, np.abs(1.0 + response))
    w_disk, disk_margin = _minimum(
        disk, omega, 2.0 * np.abs(1.0 + response) / np.abs(1.0 - response)
    )

    # design quantities: the Riccati equation and the Kalman equality of the controller's model
    A_design, B_design = np.asarray(controller.A_d), np.asarray(controller.B_d)
    Q, P, r = np.asarray(controller.Q), np.asarray(controller.P), controller.r
    BtPB = float((B_design.T @ P @ B_design).item())
    residual = A_design.T @ P @ A_design - P + Q
    residual -= A_design.T @ P @ B_design @ (B_design.T @ P @ A_design) / (r + BtPB)
    riccati_residual = float(np.linalg.norm(residual) / np.linalg.norm(P))
    kalman = _kalman_equality_residual(
        A_design, B_design, K, Q, P, r, omega[:: max(1, omega.size // 200)], dt
    )

    with np.errstate(divide="ignore"):
        guaranteed = (1.0 / (1.0 + alpha), math.inf if alpha >= 1.0 else 1.0 / (1.0 - alpha))
    return LQRStability(
        dt=dt,
        design_mass=float(controller.params.m),
        plant_mass=float(params.m),
        weights={
            "q_z": controller.q_z,
            "q_z_dot": controller.q_z_dot,
            "q_integral": controller.q_integral,
            "r": controller.r,
        },
        gain=_readonly(K.ravel()),
        A=_readonly(A),
        B=_readonly(B.ravel()),
        closed_loop_eigenvalues=_readonly(eigenvalues, complex),
        closed_loop_poles_rad_s=_readonly(np.log(eigenvalues) / dt, complex),
        spectral_radius=radius,
        stable=stable,
        riccati_solution=_readonly(P),
        riccati_min_eigenvalue=float(np.min(np.linalg.eigvalsh(0.5 * (P + P.T)))),
        riccati_residual=riccati_residual,
        stable_gain_range=gain_range,
        gain_margin_lower_db=_db(lower[0]) if stable else None,
        gain_margin_upper_db=_db(upper[0]) if stable else None,
        gain_margin_lower_crossover_rad_s=lower[1] if stable else None,
        gain_margin_upper_crossover_rad_s=upper[1] if stable else None,
        phase_crossovers_rad_s=[float(w) for w in phase_crossovers],
        phase_margin_deg=min(phase_margins, key=abs) if phase_margins else None,
        gain_crossover_rad_s=(
            gain_crossovers[int(np.argmin(np.abs(phase_margins)))] if phase_margins else None
        ),
        gain_crossovers_rad_s=[float(w) for w in gain_crossovers],
        phase_margins_deg=phase_margins,
        return_difference_min=alpha,
        return_difference_min_frequency_rad_s=w_rd,
        sensitivity_peak=1.0 / alpha,
        return_difference_bound=math.sqrt(r / (r + BtPB)),
        kalman_equality_residual=kalman,
        guaranteed_gain_range=guaranteed,
        guaranteed_phase_margin_deg=math.degrees(2.0 * math.asin(min(alpha, 2.0) / 2.0)),
        disk_margin=disk_margin,
        disk_margin_frequency_rad_s=w_disk,
        python_control=_python_control_margins(A, B, K, dt),
        nyquist_frequency_rad_s=nyquist,
        omega_rad_s=_readonly(omega),
        loop_response=_readonly(response, complex),
    )


def _db(factor: float) -> float | None:
    if factor <= 0.0 or not math.isfinite(factor):
        return None
    return 20.0 * math.log10(factor)


def _roots(function: Any, grid: np.ndarray) -> list[float]:
    """Sign changes of ``function`` between grid points, refined by Brent's method."""
    import scipy.optimize

    values = np.array([function(w) for w in grid])
    roots = []
    for i in np.nonzero(np.sign(values[:-1]) * np.sign(values[1:]) < 0)[0]:
        roots.append(float(scipy.optimize.brentq(function, grid[i], grid[i + 1], xtol=1e-13)))
    return roots


def _minimum(function: Any, grid: np.ndarray, values: np.ndarray) -> tuple[float, float]:
    """Grid minimum refined between its neighbours; (argument, value)."""
    import scipy.optimize

    index = int(np.argmin(values))
    best = (float(grid[index]), float(values[index]))
    low, high = grid[max(index - 1, 0)], grid[min(index + 1, grid.size - 1)]
    if high > low:
        result = scipy.optimize.minimize_scalar(
            function, bounds=(low, high), method="bounded", options={"xatol": 1e-12}
        )
        if float(result.fun) < best[1]:
            best = (float(result.x), float(result.fun))
    return best


def _kalman_equality_residual(
    A: np.ndarray,
    B: np.ndarray,
    K: np.ndarray,
    Q: np.ndarray,
    P: np.ndarray,
    r: float,
    omega: np.ndarray,
    dt: float,
) -> float:
    """max over ω of |(r + BᵀPB)|1 + L|² − (r + G*QG)| / (r + G*QG), G = (zI − A)⁻¹B."""
    scale = r + float((B.T @ P @ B).item())
    worst = 0.0
    identity = np.eye(A.shape[0])
    for w in omega:
        G = np.linalg.solve(np.exp(1j * w * dt) * identity - A, B.astype(complex))
        loop = complex((K @ G).item())
        rhs = r + float(np.real((G.conj().T @ Q @ G).item()))
        worst = max(worst, abs(scale * abs(1.0 + loop) ** 2 - rhs) / rhs)
    return worst


def _python_control_margins(
    A: np.ndarray, B: np.ndarray, K: np.ndarray, dt: float
) -> dict[str, Any]:
    import control

    loop = control.ss(A, B, K, np.zeros((1, 1)), dt)
    with warnings.catch_warnings(record=True) as caught:
        # at small T python-control warns and falls back to its frequency-data method; the
        # fallback is recorded as "method" instead of leaking a warning to every caller
        warnings.simplefilter("always", UserWarning)
        gm, pm, sm, wpc, wgc, wms = control.stability_margins(loop)
    fallback = any("Falling back to 'frd'" in str(w.message) for w in caught)
    out: dict[str, Any] = {
        key: _finite(float(value))
        for key, value in zip(
            ("gm", "pm", "sm", "wpc", "wgc", "wms"), (gm, pm, sm, wpc, wgc, wms), strict=True
        )
    }
    out["method"] = "frd" if fallback else "poly"
    return out


def _setting(unit: str, help: str, allowed: str) -> dict[str, str]:
    return {"unit": unit, "help": help, "allowed": allowed}


@dataclass(frozen=True)
class LQRSettings:
    """``[lqr]``: weights and sample time of the LQR baseline (see :class:`LQR`).

    Attributes
    ----------
    q_z : float
        Weight on the altitude error, 1/m² (> 0).
    q_z_dot : float
        Weight on its rate, s²/m² (≥ 0).
    q_integral : float
        Weight on the error sum, 1/(m²·s²) (> 0).
    r : float
        Weight on the thrust deviation, 1/N² (> 0).
    dt : float
        Sample time, s.
    feedforward : bool
        Add m·z̈_d.
    tilt_compensation : bool
        Divide U1 by cos φ cos θ.
    min_tilt_cosine : float
    """

    # The metadata (unit, one-line help, allowed values) feeds the config reference; the
    # constructor holds the rules, and a test probes them at the edges of ``allowed``.
    q_z: float = field(
        default=50.0, metadata=_setting("1/m^2", "weight on the altitude error", "> 0")
    )
    q_z_dot: float = field(
        default=10.0, metadata=_setting("s^2/m^2", "weight on the error rate", ">= 0")
    )
    q_integral: float = field(
        default=40.0, metadata=_setting("1/(m^2 s^2)", "weight on the error sum", "> 0")
    )
    r: float = field(
        default=1.0, metadata=_setting("1/N^2", "weight on the thrust deviation", "> 0")
    )
    dt: float = field(
        default=0.01,
        metadata=_setting("s", "sample time", "> 0, a whole multiple of [simulation] plant_step"),
    )
    feedforward: bool = field(
        default=True,
        metadata=_setting("", "add the reference feed-forward m z_d''", "true or false"),
    )
    tilt_compensation: bool = field(
        default=True,
        metadata=_setting("", "divide U1 by cos(phi) cos(theta)", "true or false"),
    )
    min_tilt_cosine: float = field(
        default=0.1,
        metadata=_setting("1", "smallest cos(phi) cos(theta) divided by", "in (0, 1)"),
    )


def lqr_evidence(runner: Any, name: str = "lqr") -> LQRStability:
    """The registry's LQR analyser: :func:`lqr_stability` of the study's LQR on its vehicle.

    ``runner`` is the study's :class:`quadanalysis.runs.Runner` (it builds the controller).
    """
    return lqr_stability(runner.settings.vehicle, runner.controller(name))
