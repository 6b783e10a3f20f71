"""The one interface every altitude controller implements.

A controller runs at its own ``sample_time``; the simulation engine calls it at that rate and
holds its output in between (DESIGN.md section 6).

Two entry points:

* ``altitude_thrust(t, z, z_dot, phi, theta, z_d, z_d_dot, z_d_ddot)`` is the hot path the
  engine uses. Every argument after ``t`` is either a Python ``float`` (one run) or a numpy
  array of shape ``(N,)`` (a batch of N runs, one call); it returns U1 of the same kind.
  Controllers write it with plain arithmetic so that one implementation serves both: a float
  path is about 50 times cheaper per call than numpy on a 1-element array.
* ``__call__(t, state, reference)`` is the public, array-shaped form of the same law: state of
  shape (2,) or (12,) (or batches (N, 2) / (N, 12)), reference a tuple (z_d, z_d_dot, z_d_ddot);
  it returns the input vector (U1, U2, U3, U4) of shape (4,) or (N, 4).

A controller keeps internal state (integrator, previous input). ``reset(batch_size)`` clears it
and fixes whether the next calls are one run (``None``) or a batch of ``batch_size`` runs.

Sensor faults. A non-finite measurement (NaN or ±inf in z, ż, φ or θ) is a sensor fault, not
a state of the vehicle: the laws of this package (PID, MPC, SMC, LQR) replace each non-finite
component by its last finite value and go on, so one bad sample never poisons an integrator,
a previous-measurement difference or a QP. Before the first finite value the fallback is the
reference (z_d, ż_d: zero error, the law holds its hover-like output) and a level attitude
(φ = θ = 0). Each sample with at least one non-finite component counts once in
``measurement_faults`` (an int, or an (N,) int array for a batch; reset by ``reset``), which
the engine copies into the result; the law recovers by itself as soon as the measurements are
finite again. The engine does not count a non-finite *measurement* as divergence (only a
non-finite state or an error beyond the bound).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import Any

import numpy as np

from quadanalysis.params import QuadParams

__all__ = ["AltitudeController", "AttitudeStabilizer", "ControllerConfigError", "Scalar"]

#: One run's value (float) or a batch's values (ndarray of shape (N,)).
Scalar = Any


#: The types a real parameter may have (bool excluded separately); float subclasses such as
#: numpy.float64 included.
_REAL = (int, float)


class ControllerConfigError(ValueError):
    """A controller parameter is out of its allowed range; the message names it."""


def require(condition: bool, name: str, value: object, allowed: str) -> None:
    """Raise :class:`ControllerConfigError` naming ``name``, ``value`` and what is allowed."""
    if not condition:
        raise ControllerConfigError(f"controller parameter {name}={value!r} is invalid: {allowed}")


def require_number(
    name: str, value: object, *, minimum: float | None = None, strictly_positive: bool = False
) -> float:
    """Validate a finite real parameter; return it as float."""
    # math.isfinite, not numpy's: every controller built validates its parameters here, and
    # a numpy ufunc on a Python float costs, cold, several times the whole check
    ok = type(value) is float or (isinstance(value, _REAL) and not isinstance(value, bool))
    if ok:
        try:
            ok = math.isfinite(value)
        except OverflowError:  # an int beyond the float range
            ok = False
    require(ok, name, value, "must be a finite number")
    value = float(value)  # type: ignore[arg-type]
    if strictly_positive:
        require(value > 0.0, name, value, "must be > 0")
    if minimum is not None:
        require(value >= minimum, name, value, f"must be >= {minimum:g}")
    return value


class AttitudeStabilizer(ABC):
    """Produces U2..U4 (roll, pitch, yaw inputs) from the 12-state of eq. (16)."""

    @abstractmethod
    def attitude_inputs(self, state: np.ndarray) -> np.ndarray:
        """Inputs (U2, U3, U4), shape (..., 3), for states of shape (..., 12)."""


class AltitudeController(ABC):
    """Base class of the altitude laws (PID eq. (19), MPC eq. (20), SMC eq. (21)).

    Parameters
    ----------
    params : QuadParams
        The vehicle model the controller is designed for (its *nominal* model; the plant may
        differ in robustness studies).
    sample_time : float
        Controller sample time, s (> 0).
    attitude : AttitudeStabilizer or None
        Produces U2..U4 in ``__call__``; ``None`` means U2 = U3 = U4 = 0.
    """

    #: Short name used in CLI flags, file names and reports.
    name: str = "controller"

    def __init__(
        self,
        params: QuadParams,
        sample_time: float,
        attitude: AttitudeStabilizer | None = None,
    ) -> None:
        if not isinstance(params, QuadParams):
            raise TypeError("params must be a QuadParams")
        self.params = params
        self.sample_time = require_number("dt", sample_time, strictly_positive=True)
        self.attitude = attitude
        self.batch_size: int | None = None
        self.reset()

    @abstractmethod
    def reset(self, batch_size: int | None = None) -> None:
        """Clear the internal state; ``batch_size`` None for a single run, else N."""

    @abstractmethod
    def altitude_thrust(
        self,
        t: float,
        z: Scalar,
        z_dot: Scalar,
        phi: Scalar,
        theta: Scalar,
        z_d: Scalar,
        z_d_dot: Scalar,
        z_d_ddot: Scalar,
    ) -> Scalar:
        """Collective thrust U1, N, for the measured z (m, down), ż (m/s), φ, θ (rad) and the
        reference z_d (m), ż_d (m/s), z̈_d (m/s²). Floats or (N,) arrays; advances the
        controller's internal state by one sample."""

    # ------------------------------------------------------------------ sensor faults
    #: Samples with a non-finite measurement since the last reset (module docstring).
    measurement_faults: Scalar = 0

    def _reset_measurements(self, batch_size: int | None) -> None:
        """Forget the held measurement and zero the fault count (call from ``reset``)."""
        self.measurement_faults = 0 if batch_size is None else np.zeros(batch_size, dtype=int)
        self._held: tuple | None = None

    def _measured(
        self, z: Scalar, z_dot: Scalar, phi: Scalar, theta: Scalar, z_d: Scalar, z_d_dot: Scalar
    ) -> tuple[Scalar, Scalar, Scalar, Scalar]:
        """(z, ż, φ, θ) with every non-finite component replaced by its last finite value
        (module docstring); counts the faulty samples in ``measurement_faults``."""
        if self.batch_size is None:
            total = z + z_dot + phi + theta
            if type(total) is not float:  # numpy scalars warn on inf - inf; floats do not
                total = float(total)
            if total - total == 0.0:  # all finite: NaN and inf make it NaN (the hot path)
                self._held = (z, z_dot, phi, theta)
                return z, z_dot, phi, theta
        else:
            # One dot product sees a NaN or inf in either vector (0·inf is NaN too); as a
            # Python float, inf - inf below gives NaN without a numpy warning.
            if type(z) is np.ndarray and type(z_dot) is np.ndarray:
                check = float(z.dot(z_dot))
            else:
                check = float(np.dot(z, z_dot))
            if type(phi) is float and type(theta) is float:  # the hover plant: level
                check += phi + theta
            else:
                shape = np.shape(z)
                check += float(np.dot(np.broadcast_to(phi, shape), np.broadcast_to(theta, shape)))
            if check - check == 0.0:
                self._held = (z, z_dot, phi, theta)
                return z, z_dot, phi, theta
        return self._hold(z, z_dot, phi, theta, z_d, z_d_dot)

    def _hold(self, z, z_dot, phi, theta, z_d, z_d_dot):
        held = self._held
        if held is None:
            held = (z_d, z_d_dot, 0.0, 0.0)
        values = (z, z_dot, phi, theta)
        if self.batch_size is None:
            finite = [math.isfinite(v) for v in values]
            clean = tuple(v if ok else h for v, ok, h in zip(values, finite, held, strict=True))
            if not all(finite):  # else only the sum overflowed: large but finite values
                self.measurement_faults += 1
        else:
            shape = np.shape(z)
            bad = np.zeros(shape, dtype=bool)
            cleaned = []
            for value, previous in zip(values, held, strict=True):
                value = np.broadcast_to(np.asarray(value, dtype=float), shape)
                finite = np.isfinite(value)
                bad |= ~finite
                cleaned.append(np.where(finite, value, np.broadcast_to(previous, shape)))
            self.measurement_faults = self.measurement_faults + bad
            clean = tuple(cleaned)
        self._held = clean
        return clean

    def signals(self) -> dict[str, Scalar]:
        """Internal signals of the last call worth recording (for example ``s`` of the SMC,
        ``solver_status`` of the MPC). Keys are CSV column names."""
        return {}

    def settings(self) -> dict[str, Any]:
        """The controller's parameters as plain data (for reports and JSON)."""
        return {"sample_time": self.sample_time}

    def __call__(self, t: float, state: np.ndarray, reference: tuple) -> np.ndarray:
        """Input vector (U1, U2, U3, U4) for ``state`` of shape (2,), (12,), (N, 2) or (N, 12).

        ``reference`` is (z_d, ż_d, z̈_d), each a float or an array of shape (N,).
        """
        state = np.asarray(state, dtype=float)
        if state.shape[-1] not in (2, 12):
            raise ValueError(f"state has {state.shape[-1]} components; expected 2 or 12")
        batched = state.ndim == 2
        if state.shape[-1] == 2:
            z, z_dot = state[..., 0], state[..., 1]
            phi = theta = np.zeros_like(z)
        else:
            z, z_dot = state[..., 6], state[..., 7]
            phi, theta = state[..., 0], state[..., 2]
        z_d, z_d_dot, z_d_ddot = (np.broadcast_to(np.asarray(r, float), z.shape) for r in reference)
        if not batched:
            z, z_dot, phi, theta = float(z), float(z_dot), float(phi), float(theta)
            z_d, z_d_dot, z_d_ddot = float(z_d), float(z_d_dot), float(z_d_ddot)
        u1 = self.altitude_thrust(t, z, z_dot, phi, theta, z_d, z_d_dot, z_d_ddot)
        out = np.zeros(state.shape[:-1] + (4,))
        out[..., 0] = u1
        if self.attitude is not None and state.shape[-1] == 12:
            out[..., 1:] = self.attitude.attitude_inputs(state)
        return out
