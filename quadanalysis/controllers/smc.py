"""Sliding-mode altitude law, eq. (21).

With e = z − z_d, ė = ż − ż_d and the surface s = ė + c e (eq. (23) with s1 = c, s2 = 1),
U1 = m/(cφ cθ) · (Kb s + Ka sw(s) + c ė + g − z̈_d) gives exactly ṡ = −Kb s − Ka sw(s) on the
model of eq. (15), so V = s²/2 has V̇ ≤ −Ka |s| (finite-time reaching) and then e decays as
e^(−c t). Because Ka = 18 m/s² > g, the switching term alone exceeds the hover thrust: with
sw = sgn the law commands negative thrust and chatters; sat and tanh boundary layers are
offered (DESIGN.md section 5).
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

__all__ = ["SMC", "SWITCHING_FUNCTIONS", "TiltLimitError", "reaching_time_bound"]

SWITCHING_FUNCTIONS = ("sgn", "sat", "tanh")


class TiltLimitError(RuntimeError):
    """cos φ cos θ fell below the guard with ``tilt_guard="error"``."""


def reaching_time_bound(s0: float, Ka: float, Kb: float) -> float:
    """Time for ṡ = −Kb s − Ka sgn(s) to bring s from s0 to 0: ln(1 + Kb|s0|/Ka)/Kb, s.

    (For Kb = 0 the limit |s0|/Ka.)
    """
    if Kb == 0.0:
        return abs(s0) / Ka
    return math.log1p(Kb * abs(s0) / Ka) / Kb


class SMC(AltitudeController):
    """Sliding-mode controller of eq. (21) (defaults from Table 1).

    Parameters
    ----------
    params : QuadParams
        Nominal vehicle (m, g).
    Ka : float, optional
        Switching gain, m/s² (≥ 0). Default Table 1: 18.
    Kb : float, optional
        Proportional reaching gain, 1/s (≥ 0). Default 14.
    c : float, optional
        Sliding-surface slope, 1/s (> 0); the surface pole is −c. Default 4.
    switching : {"sgn", "sat", "tanh"}
        sw(s): sgn (the paper's), sat(s/φ) or tanh(s/φ).
    boundary_layer : float
        φ, m/s (> 0), for sat and tanh.
    dt : float
        Sample time, s (default 1 ms).
    min_tilt_cosine : float
        Guard on the division by cosφ cosθ: below this value (default 0.1, a tilt of about
        84°) the divisor is clamped to it (``tilt_guard="clamp"``) or :class:`TiltLimitError`
        is raised (``tilt_guard="error"``).
    tilt_guard : {"clamp", "error"}
    attitude : AttitudeStabilizer or None
    """

    name = "smc"

    def __init__(
        self,
        params: QuadParams,
        Ka: float | None = None,
        Kb: float | None = None,
        c: float | None = None,
        switching: str = "sgn",
        boundary_layer: float = 0.1,
        dt: float = 1e-3,
        min_tilt_cosine: float = 0.1,
        tilt_guard: str = "clamp",
        attitude: AttitudeStabilizer | None = None,
    ) -> None:
        table = table1_defaults("smc")
        self.Ka = require_number("Ka", table["Ka"] if Ka is None else Ka, minimum=0.0)
        self.Kb = require_number("Kb", table["Kb"] if Kb is None else Kb, minimum=0.0)
        self.c = require_number("c", table["c"] if c is None else c, strictly_positive=True)
        require(switching in SWITCHING_FUNCTIONS, "switching", switching, "allowed: sgn, sat, tanh")
        self.switching = switching
        self.boundary_layer = require_number(
            "boundary_layer", boundary_layer, strictly_positive=True
        )  # the width φ of the boundary layer, m/s
        self.min_tilt_cosine = require_number(
            "min_tilt_cosine", min_tilt_cosine, strictly_positive=True
        )
        require(self.min_tilt_cosine < 1.0, "min_tilt_cosine", min_tilt_cosine, "must be < 1")
        require(tilt_guard in ("clamp", "error"), "tilt_guard", tilt_guard, "allowed: clamp, error")
        self.tilt_guard = tilt_guard
        super().__init__(params, dt, attitude)

    def reset(self, batch_size: int | None = None) -> None:
        self.batch_size = batch_size
        self._reset_measurements(batch_size)
        self._s: Scalar = 0.0 if batch_size is None else np.zeros(batch_size)

    def switch(self, s: Scalar) -> Scalar:
        """sw(s) of eq. (21) for the configured switching function (dimensionless)."""
        if self.switching == "sgn":
            return (s > 0.0) * 1.0 - (s < 0.0) * 1.0
        ratio = s / self.boundary_layer
        if self.switching == "sat":
            if isinstance(ratio, float):
                return min(max(ratio, -1.0), 1.0)
            return np.clip(ratio, -1.0, 1.0)
        return math.tanh(ratio) if isinstance(ratio, float) else np.tanh(ratio)

    def altitude_thrust(self, t, z, z_dot, phi, theta, z_d, z_d_dot, z_d_ddot):
        z, z_dot, phi, theta = self._measured(z, z_dot, phi, theta, z_d, z_d_dot)
        error = z - z_d
        error_rate = z_dot - z_d_dot
        s = error_rate + self.c * error
        self._s = s
        if isinstance(phi, float) and phi == 0.0 and theta == 0.0:
            tilt = 1.0  # level (always so on the hover plant): skip the trigonometry
        else:
            tilt = _cos(phi) * _cos(theta)
        if isinstance(tilt, float):
            if tilt < self.min_tilt_cosine:
                if self.tilt_guard == "error":
                    raise TiltLimitError(
                        f"cos(phi)cos(theta)={tilt:.3g} below min_tilt_cosine="
                        f"{self.min_tilt_cosine:g}"
                    )
                tilt = self.min_tilt_cosine
        else:
            low = tilt < self.min_tilt_cosine
            if low.any():
                if self.tilt_guard == "error":
                    raise TiltLimitError(
                        f"cos(phi)cos(theta) below min_tilt_cosine={self.min_tilt_cosine:g}"
                    )
                tilt = np.maximum(tilt, self.min_tilt_cosine)
        p = self.params
        return (p.m / tilt) * (
            self.Kb * s + self.Ka * self.switch(s) + self.c * error_rate + p.g - z_d_ddot
        )

    def signals(self) -> dict[str, Scalar]:
        return {"s": self._s}

    def settings(self) -> dict[str, Any]:
        return {
            "Ka": self.Ka,
            "Kb": self.Kb,
            "c": self.c,
            "switching": self.switching,
            "boundary_layer": self.boundary_layer if self.switching != "sgn" else None,
            "sample_time": self.sample_time,
            "min_tilt_cosine": self.min_tilt_cosine,
            "tilt_guard": self.tilt_guard,
        }


def _cos(angle: Scalar) -> Scalar:
    return math.cos(angle) if isinstance(angle, float | int) else np.cos(angle)
