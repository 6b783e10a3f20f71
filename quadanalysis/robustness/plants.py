"""Off-nominal plants for robustness studies (the controller keeps its nominal model).

:class:`UncertainHoverPlant` is the hover model eq. (18) with

* an actual mass m' (kg) and a thrust-factor ratio k = b_true/b_nominal (the applied thrust is
  k·T),
* a constant vertical force F (N, positive down, added to m' z̈),
* a (1 − cos) gust force F_g(t) = A/2 (1 − cos(2π (t − t0)/T_g)) for t0 ≤ t ≤ t0 + T_g (N),
* optionally a first-order motor lag: an extra state T (N) with Ṫ = (U1 − T)/τ,

so that m' z̈ = m' g − k T + F + F_g(t) (with T = U1 when there is no lag). Every parameter is a
float or an array of shape (N,) (one value per run of a batch); the step is plain arithmetic on
component tuples, so one implementation serves single runs and vectorized batches.

The step is exact for the held input: the lag state has the closed form
T(s) = U1 + (T0 − U1) e^(−s/τ), whose first and second integrals over the step are used for ż and
z; the gust term (the only time-varying one) is integrated by Simpson's rule, which is what RK4
reduces to for z̈ = a(t). With no lag, no force and k = 1 the step is the same floating-point
expression as :class:`~quadanalysis.simulate.HoverPlant`, so a nominal run is reproduced bit for
bit.

:class:`DisturbedFullPlant` is the 6-DOF model with a roll-torque pulse (N·m) added to eq. (8).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from quadanalysis.model import HOVER_STATE_NAMES, full_rhs
from quadanalysis.params import QuadParams
from quadanalysis.simulate import FullPlant, Plant

__all__ = ["UncertainHoverPlant", "DisturbedFullPlant", "gust_force"]


def gust_force(t: Any, amplitude: Any, start: float, period: float) -> Any:
    """The (1 − cos) gust, N: A/2 (1 − cos(2π (t − t0)/T)) on [t0, t0 + T], 0 elsewhere.

    Parameters
    ----------
    t : float
        Time, s.
    amplitude : float or ndarray (N,)
        Peak force A, N (positive down).
    start, period : float
        Onset t0 and duration T, s.
    """
    if t <= start or t >= start + period:
        return 0.0 * amplitude
    return amplitude * (0.5 * (1.0 - math.cos(2.0 * math.pi * (t - start) / period)))


class UncertainHoverPlant(Plant):
    """Hover model with off-nominal mass, thrust factor, forces and motor lag (module doc).

    Parameters
    ----------
    params : QuadParams
        Nominal vehicle: g, and U1_max for the engine's saturation (the actuator limit does not
        change with the payload).
    mass : float or ndarray (N,), optional
        Actual mass m', kg (default the nominal m).
    thrust_factor : float or ndarray (N,)
        k = b_true/b_nominal (dimensionless); the applied thrust is k·T.
    force : float or ndarray (N,)
        Constant vertical force, N (positive down).
    gust_amplitude : float or ndarray (N,)
        Peak gust force A, N (0 for none).
    gust_start, gust_period : float
        Gust onset and duration, s.
    motor_lag : float, ndarray (N,) or None
        Motor time constant τ, s (≥ 0; 0 is an instantaneous motor); None for no lag state.
        With a lag the state is (z, ż, T) and the initial T is usually the hover thrust.
    """

    z_index, z_dot_index = 0, 1

    def __init__(
        self,
        params: QuadParams,
        mass: Any = None,
        thrust_factor: Any = 1.0,
        force: Any = 0.0,
        gust_amplitude: Any = 0.0,
        gust_start: float = 0.0,
        gust_period: float = 1.0,
        motor_lag: Any = None,
    ) -> None:
        self.params = params
        self.g = params.g
        self.mass = params.m if mass is None else _value(mass, "mass", positive=True)
        self.thrust_factor = _value(thrust_factor, "thrust_factor", positive=True)
        self.force = _value(force, "force")
        self.gust_amplitude = _value(gust_amplitude, "gust_amplitude")
        if not (gust_period > 0 and math.isfinite(gust_period) and math.isfinite(gust_start)):
            raise ValueError(f"gust_start={gust_start!r}, gust_period={gust_period!r}: invalid")
        self.gust_start = float(gust_start)
        self.gust_period = float(gust_period)
        self.has_gust = bool(np.any(np.asarray(self.gust_amplitude) != 0.0))
        self.has_force = bool(np.any(np.asarray(self.force) != 0.0))
        self.motor_lag = None if motor_lag is None else _value(motor_lag, "motor_lag", minimum=0)
        self.state_names = (
            HOVER_STATE_NAMES if self.motor_lag is None else (*HOVER_STATE_NAMES, "thrust")
        )
        # k/m' and F/m' once; the nominal case keeps HoverPlant's exact expression.
        self._nominal_factor = bool(np.all(np.asarray(self.thrust_factor) == 1.0))
        self._k_over_m = self.thrust_factor / self.mass
        self._force_accel = self.force / self.mass
        self._lag_cache: tuple[float, Any, Any, Any] | None = None
        self._free_cache: tuple[float, Any, Any] | None = None

    def initial_state(self, batch_size: int | None = None) -> np.ndarray:
        """Rest at z = 0; with a lag, the motor at the nominal hover thrust m g (N)."""
        x0 = np.zeros(self.n_states)
        if self.motor_lag is not None:
            x0[2] = self.params.hover_thrust
        return x0 if batch_size is None else np.tile(x0, (batch_size, 1))

    def _gust_terms(self, t: float, h: float) -> tuple[Any, Any]:
        """Simpson integrals of F_g/m' over the step: (Δż, Δz) contributions."""
        start, period = self.gust_start, self.gust_period
        if t + h <= start or t >= start + period:
            return 0.0, 0.0
        amp = self.gust_amplitude
        f0 = gust_force(t, amp, start, period) / self.mass
        fm = gust_force(t + 0.5 * h, amp, start, period) / self.mass
        f1 = gust_force(t + h, amp, start, period) / self.mass
        return (h / 6.0) * (f0 + 4.0 * fm + f1), (h * h / 6.0) * (f0 + 2.0 * fm)

    def _lag_coefficients(self, h: float) -> tuple[Any, Any, Any]:
        """e = exp(−h/τ), c1 = ∫0^h e^(−s/τ) ds, c2 = ∫0^h ∫0^s e^(−r/τ) dr ds (τ = 0 safe)."""
        if self._lag_cache is not None and self._lag_cache[0] == h:
            return self._lag_cache[1:]
        tau = np.asarray(self.motor_lag, dtype=float)
        positive = tau > 0.0
        safe = np.where(positive, tau, 1.0)
        # a lag so far below the step that h/τ overflows gives e = 0, 1 − e = 1: the limit
        with np.errstate(over="ignore"):
            decay = np.where(positive, np.exp(-h / safe), 0.0)
            one_minus = np.where(positive, -np.expm1(-h / safe), 1.0)
        c1 = np.where(positive, safe * one_minus, 0.0)
        c2 = np.where(positive, safe * (h - safe * one_minus), 0.0)
        if tau.ndim == 0:
            decay, c1, c2 = float(decay), float(c1), float(c2)
        self._lag_cache = (h, decay, c1, c2)
        return decay, c1, c2

    def _free_terms(self, h: float) -> tuple[Any, Any]:
        """h·a_free and (h²/2)·a_free, a_free = g + F/m' (constant per run), once per h."""
        if self._free_cache is not None and self._free_cache[0] == h:
            return self._free_cache[1:]
        free = self.g + self._force_accel
        self._free_cache = (h, h * free, (0.5 * h * h) * free)
        return self._free_cache[1:]

    def derivative(self, t: float, x: tuple, u: tuple) -> tuple:
        thrust = u[0] if self.motor_lag is None else x[2]
        gust = gust_force(t, self.gust_amplitude, self.gust_start, self.gust_period) / self.mass
        z_ddot = self.g - self._k_over_m * thrust + self._force_accel + gust
        if self.motor_lag is None:
            return x[1], z_ddot
        tau = np.asarray(self.motor_lag)
        safe = np.where(tau > 0, tau, np.inf)
        return x[1], z_ddot, (u[0] - x[2]) / safe

    def step(self, t: float, x: tuple, u: tuple, h: float) -> tuple:
        u1 = u[0]
        if self.motor_lag is None:
            if self._nominal_factor:
                acceleration = self.g - u1 / self.mass
            else:
                acceleration = self.g - self._k_over_m * u1
            if self.has_force:
                acceleration = acceleration + self._force_accel
            z, z_dot = x
            z_new = z + h * z_dot + (0.5 * h * h) * acceleration
            z_dot_new = z_dot + h * acceleration
            if self.has_gust:
                dv, dz = self._gust_terms(t, h)
                z_new, z_dot_new = z_new + dz, z_dot_new + dv
            return z_new, z_dot_new
        decay, c1, c2 = self._lag_coefficients(h)
        h_free, hh_free = self._free_terms(h)
        z, z_dot, thrust = x
        excess = thrust - u1
        k_m = self._k_over_m
        hh = 0.5 * h * h
        z_dot_new = z_dot + h_free - k_m * (u1 * h + excess * c1)
        z_new = z + h * z_dot + hh_free - k_m * (u1 * hh + excess * c2)
        if self.has_gust:
            dv, dz = self._gust_terms(t, h)
            z_new, z_dot_new = z_new + dz, z_dot_new + dv
        return z_new, z_dot_new, u1 + excess * decay

    def describe(self) -> dict[str, Any]:
        return {
            "plant": "uncertain hover (eq. 18 + mass, thrust factor, forces, motor lag)",
            "motor_lag": self.motor_lag is not None,
            "gust": self.has_gust,
            "force": self.has_force,
        }


class DisturbedFullPlant(FullPlant):
    """6-DOF model with a rectangular roll-torque pulse added to eq. (8).

    φ̈ gains τ_d(t)/Ixx, with τ_d = ``torque`` (N·m) on [start, start + duration) and 0
    elsewhere. ``torque`` may be an array (N,) for a batch, and so may ``start`` and
    ``duration`` (one pulse per run; a run outside its pulse gets φ̈ unchanged, bit for bit).

    Parameters
    ----------
    params : QuadParams
    torque : float or ndarray (N,)
        Roll disturbance torque, N·m.
    start, duration : float or ndarray (N,)
        Pulse onset and length, s.
    omega_r : float
        Relative rotor speed Ω_r, rad/s (gyroscopic terms).
    kinematics : {"paper", "exact"}
        Attitude kinematics (:func:`quadanalysis.model.full_rhs`); in "exact" mode slot 1 is
        the body roll rate p, so the pulse adds τ_d/Ixx to ṗ (Euler's equation).
    """

    def __init__(
        self,
        params: QuadParams,
        torque: Any = 0.0,
        start: float = 0.0,
        duration: float = 0.0,
        omega_r: float = 0.0,
        kinematics: str = "paper",
    ) -> None:
        super().__init__(params, omega_r, kinematics)
        self.torque = _value(torque, "torque")
        self.start = _value(start, "start")
        self.duration = _value(duration, "duration")
        self._per_run = isinstance(self.start, np.ndarray) or isinstance(self.duration, np.ndarray)
        if self._per_run:
            self.start, self.duration = (
                np.array(v, dtype=float) for v in np.broadcast_arrays(self.start, self.duration)
            )
            self._end = self.start + self.duration
            self._first, self._last = float(np.min(self.start)), float(np.max(self._end))

    def derivative(self, t: float, x: tuple, u: tuple) -> tuple:
        out = full_rhs(x, u[0], u[1], u[2], u[3], self.params, self.omega_r, self.kinematics)
        if not self._per_run:
            if self.start <= t < self.start + self.duration:
                out = (out[0], out[1] + self.torque / self.params.Ixx, *out[2:])
        elif self._first <= t < self._last:
            active = (self.start <= t) & (t < self._end)
            if active.any():
                pushed = np.where(active, out[1] + self.torque / self.params.Ixx, out[1])
                out = (out[0], pushed, *out[2:])
        return out

    def step(self, t: float, x: tuple, u: tuple, h: float) -> tuple:
        """One RK4 step; for a batch on the stacked (12, N) state, the same arithmetic as
        :func:`~quadanalysis.simulate.rk4_step` component by component in 4 array operations
        per stage instead of 12."""
        if not isinstance(x[0], np.ndarray):
            return super().step(t, x, u, h)
        half = 0.5 * h

        def rate(tau: float, state: np.ndarray) -> np.ndarray:
            parts = self.derivative(tau, tuple(state), u)
            try:
                out = np.array(parts, dtype=float)  # 12 arrays (N,): faster than np.stack
            except ValueError:  # a float component (for example a constant input)
                out = None
            if out is None or out.shape != state.shape:
                out = np.stack(np.broadcast_arrays(*parts))
            return out

        x0 = np.array(x, dtype=float)
        k1 = rate(t, x0)
        k2 = rate(t + half, x0 + half * k1)
        k3 = rate(t + half, x0 + half * k2)
        k4 = rate(t + h, x0 + h * k3)
        return tuple(x0 + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4))

    def describe(self) -> dict[str, Any]:
        out = super().describe()
        pulse = [self.start, self.duration]
        if self._per_run:
            pulse = [self.start.tolist(), self.duration.tolist()]
        out.update({"roll_torque_pulse": pulse})
        return out


def _value(value: Any, name: str, *, positive: bool = False, minimum: float | None = None) -> Any:
    """A float, or a float array of shape (N,), checked finite (and > 0 / >= minimum)."""
    if isinstance(value, np.ndarray):
        array = np.asarray(value, dtype=float)
        if array.ndim != 1:
            raise ValueError(f"plant parameter {name} must be a float or shape (N,)")
        checked = array
    else:
        if isinstance(value, bool) or not isinstance(value, int | float | np.floating):
            raise ValueError(f"plant parameter {name}={value!r} must be a number")
        checked = np.asarray(float(value))
        array = float(value)
    if not np.all(np.isfinite(checked)):
        raise ValueError(f"plant parameter {name} must be finite")
    if positive and np.any(checked <= 0):
        raise ValueError(f"plant parameter {name} must be > 0")
    if minimum is not None and np.any(checked < minimum):
        raise ValueError(f"plant parameter {name} must be >= {minimum:g}")
    return array
