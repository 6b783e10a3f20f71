"""PID altitude law, eq. (19), applied as a thrust deviation about hover.

With e = z − z_d (z down) the law of eq. (19) is stabilizing only as a deviation from the hover
thrust: U1 = m g + u_pid, u_pid = Kp e + Kd ė + Ki ∫e dt (DESIGN.md section 5). The derivative
acts on ė = ż − ż_d with ż_d taken from the reference generator (no derivative kick on a step).
The closed loop on the hover model is then m s³ + Kd s² + Kp s + Ki.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from quadanalysis.controllers.base import (
    AltitudeController,
    AttitudeStabilizer,
    Scalar,
    require,
    require_number,
)
from quadanalysis.params import QuadParams
from quadanalysis.table1 import table1_defaults

__all__ = ["PID", "ANTI_WINDUP_MODES"]

ANTI_WINDUP_MODES = (None, "clamping", "back-calculation")


class PID(AltitudeController):
    """Discrete PID of eq. (19) at sample time ``dt`` (defaults from Table 1).

    Parameters
    ----------
    params : QuadParams
        Nominal vehicle (m, g for the hover feed-forward m g).
    Kp, Ki, Kd : float, optional
        Gains in N/m, N/(m·s), N·s/m (≥ 0). Default: Table 1 (8.85, 1.65, 5.06).
    dt : float
        Sample time, s (default 1 ms: the paper's Simulink model is continuous).
    derivative_filter : float or None
        Time constant T_f (s) of a first-order low-pass on ė; None (paper) for none.
    anti_windup : {None, "clamping", "back-calculation"}
        Integrator protection under thrust saturation; None (paper) for none. Clamping stops
        integrating while the output is saturated and the error pushes further into the limit;
        back-calculation feeds (U1_sat − U1)/T_t back into the integral term.
    thrust_limits : (float, float) or None
        Limits (N) the anti-windup acts on; default (0, U1_max) of ``params``.
    tracking_time : float or None
        T_t of back-calculation, s; default sqrt(Kd/Ki) (= sqrt(T_i T_d)).
    attitude : AttitudeStabilizer or None
        Source of U2..U4.

    Notes
    -----
    The integral uses the backward-Euler sum I_k = I_{k−1} + Ki e_k dt, so u_k includes e_k.
    """

    name = "pid"

    def __init__(
        self,
        params: QuadParams,
        Kp: float | None = None,
        Ki: float | None = None,
        Kd: float | None = None,
        dt: float = 1e-3,
        derivative_filter: float | None = None,
        anti_windup: str | None = None,
        thrust_limits: tuple[float, float] | None = None,
        tracking_time: float | None = None,
        attitude: AttitudeStabilizer | None = None,
    ) -> None:
        table = table1_defaults("pid")
        self.Kp = require_number("Kp", table["Kp"] if Kp is None else Kp, minimum=0.0)
        self.Ki = require_number("Ki", table["Ki"] if Ki is None else Ki, minimum=0.0)
        self.Kd = require_number("Kd", table["Kd"] if Kd is None else Kd, minimum=0.0)
        if derivative_filter is not None:
            derivative_filter = require_number(
                "derivative_filter", derivative_filter, strictly_positive=True
            )
        self.derivative_filter = derivative_filter
        require(
            anti_windup in ANTI_WINDUP_MODES,
            "anti_windup",
            anti_windup,
            "allowed: none, clamping, back-calculation",
        )
        self.anti_windup = anti_windup
        if thrust_limits is None:
            thrust_limits = (0.0, params.U1_max)
        low, high = (float(v) for v in thrust_limits)
        require(
            math.isfinite(low) and math.isfinite(high) and low < high,
            "thrust_limits",
            thrust_limits,
            "must be finite with low < high",
        )
        self.thrust_limits = (low, high)
        if tracking_time is None:
            tracking_time = math.sqrt(self.Kd / self.Ki) if self.Ki > 0 and self.Kd > 0 else 1.0
        self.tracking_time = require_number("tracking_time", tracking_time, strictly_positive=True)
        super().__init__(params, dt, attitude)

    def reset(self, batch_size: int | None = None) -> None:
        self.batch_size = batch_size
        self._reset_measurements(batch_size)
        zero: Scalar = 0.0 if batch_size is None else np.zeros(batch_size)
        self._integral = zero  # the integral term Ki ∫e dt, N
        self._filtered_derivative: Scalar = None
        self._error: Scalar = zero
        self._hover = self.params.hover_thrust  # m g, N (cached: this is the hot path)

    def altitude_thrust(self, t, z, z_dot, phi, theta, z_d, z_d_dot, z_d_ddot):
        z, z_dot, phi, theta = self._measured(z, z_dot, phi, theta, z_d, z_d_dot)
        error = z - z_d
        error_rate = z_dot - z_d_dot
        if self.derivative_filter is not None:
            if self._filtered_derivative is None:
                self._filtered_derivative = error_rate
            weight = self.sample_time / (self.derivative_filter + self.sample_time)
            self._filtered_derivative = self._filtered_derivative + weight * (
                error_rate - self._filtered_derivative
            )
            error_rate = self._filtered_derivative
        step_integral = self.Ki * self.sample_time * error
        integral = self._integral + step_integral
        hover = self._hover
        thrust = hover + self.Kp * error + self.Kd * error_rate + integral
        if self.anti_windup is not None:
            low, high = self.thrust_limits
            saturated = _clip(thrust, low, high)
            if self.anti_windup == "clamping":
                pushing = ((thrust > high) & (error > 0)) | ((thrust < low) & (error < 0))
                integral = _where(pushing, self._integral, integral)
                thrust = hover + self.Kp * error + self.Kd * error_rate + integral
            else:
                integral = integral + self.sample_time * (saturated - thrust) / self.tracking_time
        self._integral = integral
        self._error = error
        return thrust

    def signals(self) -> dict[str, Scalar]:
        return {"integral": self._integral}

    def settings(self) -> dict[str, Any]:
        return {
            "Kp": self.Kp,
            "Ki": self.Ki,
            "Kd": self.Kd,
            "sample_time": self.sample_time,
            "derivative_filter": self.derivative_filter,
            "anti_windup": self.anti_windup,
            "thrust_limits": list(self.thrust_limits) if self.anti_windup else None,
        }


def _clip(value: Scalar, low: float, high: float) -> Scalar:
    if isinstance(value, float):
        return min(max(value, low), high)
    return np.clip(value, low, high)


def _where(condition: Any, when_true: Scalar, when_false: Scalar) -> Scalar:
    if isinstance(condition, bool | np.bool_) and np.ndim(when_true) == 0:
        return when_true if condition else when_false
    return np.where(condition, when_true, when_false)
