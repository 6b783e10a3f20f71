"""Reference trajectories for the altitude loop: z_d, ż_d and z̈_d at any time.

Every reference is expressed in the **z coordinate of the paper's NED frame: positive
DOWN** (DESIGN.md section 3). Altitude is h = −z, so a 1 m climb is ``Step(final=-1.0)`` and
the up–hold–down manoeuvre of Figs 7-9 (0 → 5 m of altitude) is ``Trapezoid(target=-5.0,
rate=1.0)``.

Each reference is a small frozen, validated dataclass deriving from :class:`Reference`. It is
callable: ``ref(t)`` returns ``(z_d, z_d_dot, z_d_ddot)`` in m, m/s and m/s², with analytic
derivatives. ``t`` (s) may be a Python or numpy scalar, for which three Python ``float`` are
returned through a pure-Python path (cheap enough for the per-sample hot loop of the
simulation engine), or an array of any shape, for which three arrays of that shape are returned.

Piecewise references are right-continuous: at a corner time every output takes the value of the
segment that starts there. Dirac impulses in the derivatives at jumps and corners are not
represented; the derivative there is the one-sided (right) value, which is what a sampled
controller sees.

:func:`reference_from_dict` rebuilds a reference from :meth:`Reference.to_dict` output.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, fields
from functools import cached_property
from typing import Any, ClassVar, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from quadanalysis.formatting import format_number

__all__ = [
    "REFERENCE_TYPES",
    "Constant",
    "Ramp",
    "Reference",
    "ReferenceConfigError",
    "Sinusoid",
    "SquareWave",
    "Step",
    "Trapezoid",
    "reference_from_dict",
]

FloatArray = NDArray[np.float64]
Triple = tuple[float, float, float]
ArrayTriple = tuple[FloatArray, FloatArray, FloatArray]


class ReferenceConfigError(ValueError):
    """A reference field or a dict given to :func:`reference_from_dict` is invalid."""


def _invalid(name: str, value: object, allowed: str) -> ReferenceConfigError:
    return ReferenceConfigError(f"reference field {name}={value!r} is invalid: {allowed}")


def _fmt(x: float) -> str:
    # a description is one line of plain text: the package's formatter, ascii, 6 digits
    return format_number(x, 6, style="ascii")


class Reference(ABC):
    """Base class of the altitude references (z coordinate, NED, positive down).

    Subclasses are frozen dataclasses whose fields are all finite floats (``None`` allowed
    where a subclass says so). Validation happens on construction; a bad field raises
    :class:`ReferenceConfigError` (a ``ValueError``) naming the field, its value and what is
    allowed.
    """

    #: Fields that may be ``None`` (subclasses override).
    _optional: ClassVar[frozenset[str]] = frozenset()

    def __post_init__(self) -> None:
        for f in fields(self):  # type: ignore[arg-type]
            value = getattr(self, f.name)
            if value is None and f.name in self._optional:
                continue
            number = isinstance(value, int | float | np.integer | np.floating) and not isinstance(
                value, bool | np.bool_
            )
            if not number or not math.isfinite(value):
                allowed = "must be a finite number"
                if f.name in self._optional:
                    allowed += " or None"
                raise _invalid(f.name, value, allowed)
            object.__setattr__(self, f.name, float(value))
        self._validate()

    def _validate(self) -> None:  # noqa: B027 - optional hook, empty by default
        """Field checks beyond finiteness (subclasses override)."""

    @overload
    def __call__(self, t: float) -> Triple: ...

    @overload
    def __call__(self, t: ArrayLike) -> ArrayTriple: ...

    def __call__(self, t: ArrayLike) -> Triple | ArrayTriple:
        """Reference at time(s) ``t``.

        Parameters
        ----------
        t : float or array_like
            Time, s; a scalar or an array of any shape. Must be finite.

        Returns
        -------
        z_d, z_d_dot, z_d_ddot : float or ndarray
            Desired z (m, positive down), its first (m/s) and second (m/s²) time derivatives.
            Python floats for a scalar ``t`` (Python or numpy scalar); arrays of the shape of
            ``t`` otherwise (a 0-d array gives 0-d arrays).

        Raises
        ------
        ValueError
            If ``t`` holds a non-finite value.
        """
        if not isinstance(t, np.ndarray) and np.ndim(t) == 0:
            ts = float(t)  # type: ignore[arg-type]
            if not math.isfinite(ts):
                raise ValueError(f"reference time t={ts!r} is invalid: must be finite")
            return self._scalar(ts)
        ta = np.asarray(t, dtype=float)
        if not np.all(np.isfinite(ta)):
            raise ValueError("reference time t is invalid: all values must be finite")
        # asarray: arithmetic on 0-d arrays yields numpy scalars; return 0-d arrays instead.
        z, z_dot, z_ddot = (np.asarray(x, dtype=np.float64) for x in self._array(ta))
        return z, z_dot, z_ddot

    @abstractmethod
    def _scalar(self, t: float) -> Triple:
        """Pure-Python evaluation at one time."""

    @abstractmethod
    def _array(self, t: FloatArray) -> ArrayTriple:
        """Vectorized evaluation; must agree with :meth:`_scalar` element by element."""

    @abstractmethod
    def describe(self) -> str:
        """One-line human-readable description (z values, m; times, s)."""

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able data: ``{"type": class name, field: value, ...}``.

        :func:`reference_from_dict` turns it back into an equal reference.
        """
        out: dict[str, Any] = {"type": type(self).__name__}
        for f in fields(self):  # type: ignore[arg-type]
            out[f.name] = getattr(self, f.name)
        return out


@dataclass(frozen=True)
class Constant(Reference):
    """Constant set-point: z_d(t) = value, ż_d = z̈_d = 0.

    Parameters
    ----------
    value : float
        Desired z, m (positive down; altitude h = −value).
    """

    value: float

    def _scalar(self, t: float) -> Triple:
        return self.value, 0.0, 0.0

    def _array(self, t: FloatArray) -> ArrayTriple:
        return np.full_like(t, self.value), np.zeros_like(t), np.zeros_like(t)

    def describe(self) -> str:
        return f"constant z_d = {_fmt(self.value)} m"


@dataclass(frozen=True)
class Step(Reference):
    """Step set-point: ``initial`` for t < t_step, ``final`` for t ≥ t_step (right-continuous).

    The derivatives are zero everywhere, including at the corner t = t_step: the Dirac
    impulse of ż_d at the jump is not represented.

    Parameters
    ----------
    final : float
        z after the step, m (positive down; a 1 m climb from 0 is ``final=-1.0``).
    initial : float
        z before the step, m.
    t_step : float
        Time of the step, s.
    """

    final: float
    initial: float = 0.0
    t_step: float = 0.0

    def _scalar(self, t: float) -> Triple:
        return (self.final if t >= self.t_step else self.initial), 0.0, 0.0

    def _array(self, t: FloatArray) -> ArrayTriple:
        z = np.where(t >= self.t_step, self.final, self.initial)
        return z, np.zeros_like(t), np.zeros_like(t)

    def describe(self) -> str:
        return (
            f"step of z_d from {_fmt(self.initial)} m to {_fmt(self.final)} m "
            f"at t = {_fmt(self.t_step)} s"
        )


@dataclass(frozen=True)
class Ramp(Reference):
    """Ramp: ``initial`` before t_start, then initial + rate·(t − t_start), held after t_end.

    Right-continuous: ż_d = rate on [t_start, t_end) and 0 elsewhere, so at t_start it is
    ``rate`` and at t_end it is 0. z̈_d = 0 everywhere (the impulses at the corners are not
    represented).

    Parameters
    ----------
    rate : float
        Slope of z, m/s (any sign; negative climbs).
    initial : float
        z before t_start, m.
    t_start : float
        Start of the ramp, s.
    t_end : float or None
        End of the ramp, s (≥ t_start); z is held at its value there afterwards. ``None``: the
        ramp never ends.
    """

    rate: float
    initial: float = 0.0
    t_start: float = 0.0
    t_end: float | None = None

    _optional: ClassVar[frozenset[str]] = frozenset({"t_end"})

    def _validate(self) -> None:
        if self.t_end is not None and self.t_end < self.t_start:
            raise _invalid("t_end", self.t_end, f"must be >= t_start={self.t_start!r} or None")

    def _scalar(self, t: float) -> Triple:
        if t < self.t_start:
            return self.initial, 0.0, 0.0
        if self.t_end is not None and t >= self.t_end:
            return self.initial + self.rate * (self.t_end - self.t_start), 0.0, 0.0
        return self.initial + self.rate * (t - self.t_start), self.rate, 0.0

    def _array(self, t: FloatArray) -> ArrayTriple:
        t_end = math.inf if self.t_end is None else self.t_end
        active = (t >= self.t_start) & (t < t_end)
        tc = np.clip(t, self.t_start, t_end)
        z = self.initial + self.rate * (tc - self.t_start)
        z_dot = np.where(active, self.rate, 0.0)
        return z, z_dot, np.zeros_like(t)

    def describe(self) -> str:
        end = "" if self.t_end is None else f" until t = {_fmt(self.t_end)} s"
        return (
            f"ramp of z_d from {_fmt(self.initial)} m at {_fmt(self.rate)} m/s "
            f"from t = {_fmt(self.t_start)} s{end}"
        )


@dataclass(frozen=True)
class Trapezoid(Reference):
    """Up–hold–down manoeuvre: initial → target at speed ``rate``, hold, back, then stay.

    With T = |target − initial| / rate the four corner times are
    t0 = t_start, t1 = t0 + T, t2 = t1 + hold, t3 = t2 + T (:attr:`corner_times`); z_d is
    ``initial`` before t0, moves linearly to ``target`` on [t0, t1), equals ``target`` on
    [t1, t2), moves linearly back on [t2, t3) and is ``initial`` from t3 on.

    At a corner the first derivative is the value of the segment that STARTS at the corner
    (right-continuous); with ``hold = 0`` the segment starting at t1 = t2 is the return leg.
    The second derivative is 0 everywhere: the impulses of z̈_d at the corners are not
    represented.

    Parameters
    ----------
    target : float
        z at the top of the manoeuvre, m (positive down; 5 m of altitude is ``-5.0``).
    rate : float
        Speed of both legs, m/s (> 0; the sign of the motion follows target − initial).
    initial : float
        z before and after the manoeuvre, m.
    t_start : float
        Start of the first leg, s.
    hold : float
        Time spent at ``target``, s (≥ 0). Default 10 s: our choice, giving a 0 → 5 m → 0
        manoeuvre at 1 m/s a total duration of 20 s inside the ~30 s run of DESIGN.md §6.

    Examples
    --------
    >>> ref = Trapezoid(target=-5.0, rate=1.0, t_start=2.0, hold=10.0)
    >>> ref(4.0)  # (z_d, z_d_dot, z_d_ddot) two seconds into the climb
    (-2.0, -1.0, 0.0)
    >>> ref.corner_times, ref.duration
    ((2.0, 7.0, 17.0, 22.0), 20.0)
    >>> ref.describe()
    'trapezoid of z_d 0 m -> -5 m -> 0 m at 1 m/s, hold 10 s, from t = 2 s'
    """

    target: float
    rate: float
    initial: float = 0.0
    t_start: float = 0.0
    hold: float = 10.0

    def _validate(self) -> None:
        if not self.rate > 0.0:
            raise _invalid("rate", self.rate, "must be > 0")
        if not self.hold >= 0.0:
            raise _invalid("hold", self.hold, "must be >= 0")

    @cached_property
    def corner_times(self) -> tuple[float, float, float, float]:
        """(t0, t1, t2, t3): start of the first leg, start of hold, start of return, end; s."""
        leg = abs(self.target - self.initial) / self.rate
        t1 = self.t_start + leg
        t2 = t1 + self.hold
        return self.t_start, t1, t2, t2 + leg

    @property
    def duration(self) -> float:
        """t3 − t0 = 2·|target − initial|/rate + hold, s."""
        t0, _, _, t3 = self.corner_times
        return t3 - t0

    @cached_property
    def _velocity(self) -> float:
        return self.rate if self.target >= self.initial else -self.rate

    def _scalar(self, t: float) -> Triple:
        t0, t1, t2, t3 = self.corner_times
        v = self._velocity
        if t < t0:
            return self.initial, 0.0, 0.0
        if t < t1:
            return self.initial + v * (t - t0), v, 0.0
        if t < t2:
            return self.target, 0.0, 0.0
        if t < t3:
            return self.target - v * (t - t2), -v, 0.0
        return self.initial, 0.0, 0.0

    def _array(self, t: FloatArray) -> ArrayTriple:
        t0, t1, t2, t3 = self.corner_times
        v = self._velocity
        conds = [t < t0, t < t1, t < t2, t < t3]
        z = np.select(
            conds,
            [self.initial, self.initial + v * (t - t0), self.target, self.target - v * (t - t2)],
            default=self.initial,
        )
        z_dot = np.select(conds, [0.0, v, 0.0, -v], default=0.0)
        return z, z_dot, np.zeros_like(t)

    def describe(self) -> str:
        return (
            f"trapezoid of z_d {_fmt(self.initial)} m -> {_fmt(self.target)} m -> "
            f"{_fmt(self.initial)} m at {_fmt(self.rate)} m/s, hold {_fmt(self.hold)} s, "
            f"from t = {_fmt(self.t_start)} s"
        )


@dataclass(frozen=True)
class Sinusoid(Reference):
    """Sinusoid: z_d = offset + amplitude·sin(2π t / period + phase), exact derivatives.

    ż_d = amplitude·ω·cos(ω t + phase), z̈_d = −amplitude·ω²·sin(ω t + phase), ω = 2π/period.

    Parameters
    ----------
    amplitude : float
        Amplitude, m (any sign).
    period : float
        Period, s (> 0).
    offset : float
        Mean z, m (positive down).
    phase : float
        Phase at t = 0, rad.
    """

    amplitude: float
    period: float
    offset: float = 0.0
    phase: float = 0.0

    def _validate(self) -> None:
        if not self.period > 0.0:
            raise _invalid("period", self.period, "must be > 0")

    @property
    def omega(self) -> float:
        """Angular frequency 2π/period, rad/s."""
        return 2.0 * math.pi / self.period

    def _scalar(self, t: float) -> Triple:
        w = self.omega
        arg = w * t + self.phase
        s, c = math.sin(arg), math.cos(arg)
        return self.offset + self.amplitude * s, self.amplitude * w * c, -self.amplitude * w * w * s

    def _array(self, t: FloatArray) -> ArrayTriple:
        w = self.omega
        arg = w * t + self.phase
        s, c = np.sin(arg), np.cos(arg)
        return self.offset + self.amplitude * s, self.amplitude * w * c, -self.amplitude * w * w * s

    def describe(self) -> str:
        return (
            f"sinusoid of z_d about {_fmt(self.offset)} m, amplitude {_fmt(self.amplitude)} m, "
            f"period {_fmt(self.period)} s, phase {_fmt(self.phase)} rad"
        )


@dataclass(frozen=True)
class SquareWave(Reference):
    """Square wave: offset ± amplitude, high for the first ``duty`` fraction of each period.

    For t ≥ t_start, with k the index of the period containing t, z_d = offset + amplitude on
    [t_start + k·period, t_start + (k + duty)·period) and offset − amplitude on the rest of
    that period. Before t_start (the wave has not started) z_d = offset. Right-continuous: at
    every edge z_d takes the value of the level that starts there. The derivatives are zero
    everywhere, including at the edges (the impulses are not represented).

    Parameters
    ----------
    amplitude : float
        Half the peak-to-peak swing, m (any sign).
    period : float
        Period, s (> 0).
    offset : float
        Mean level of the two values, m (positive down); also the value before t_start.
    duty : float
        Fraction of each period spent at offset + amplitude (0 < duty < 1).
    t_start : float
        Start of the first period, s.
    """

    amplitude: float
    period: float
    offset: float = 0.0
    duty: float = 0.5
    t_start: float = 0.0

    def _validate(self) -> None:
        if not self.period > 0.0:
            raise _invalid("period", self.period, "must be > 0")
        if not 0.0 < self.duty < 1.0:
            raise _invalid("duty", self.duty, "must satisfy 0 < duty < 1")

    def _scalar(self, t: float) -> Triple:
        if t < self.t_start:
            return self.offset, 0.0, 0.0
        k = math.floor((t - self.t_start) / self.period)
        # Correct floor's rounding so that the edges are exactly t_start + k*period.
        if self.t_start + (k + 1) * self.period <= t:
            k += 1
        elif self.t_start + k * self.period > t:
            k -= 1
        high = t < self.t_start + (k + self.duty) * self.period
        return self.offset + (self.amplitude if high else -self.amplitude), 0.0, 0.0

    def _array(self, t: FloatArray) -> ArrayTriple:
        k = np.floor((t - self.t_start) / self.period)
        k = np.where(self.t_start + (k + 1) * self.period <= t, k + 1, k)
        k = np.where(self.t_start + k * self.period > t, k - 1, k)
        high = t < self.t_start + (k + self.duty) * self.period
        z = np.where(high, self.offset + self.amplitude, self.offset - self.amplitude)
        z = np.where(t < self.t_start, self.offset, z)
        return z, np.zeros_like(t), np.zeros_like(t)

    def describe(self) -> str:
        return (
            f"square wave of z_d {_fmt(self.offset)} ± {_fmt(self.amplitude)} m, period "
            f"{_fmt(self.period)} s, duty {_fmt(self.duty)}, from t = {_fmt(self.t_start)} s"
        )


#: Reference classes by the ``type`` name used in :meth:`Reference.to_dict`.
REFERENCE_TYPES: dict[str, type[Reference]] = {
    cls.__name__: cls for cls in (Constant, Step, Ramp, Trapezoid, Sinusoid, SquareWave)
}


def reference_from_dict(d: dict[str, Any]) -> Reference:
    """Build a reference from :meth:`Reference.to_dict` output.

    Parameters
    ----------
    d : dict
        ``{"type": name, field: value, ...}``; fields with defaults may be omitted.

    Returns
    -------
    Reference
        A reference equal to the one ``d`` was made from (same outputs at every time).

    Raises
    ------
    ReferenceConfigError
        (a ``ValueError``) for a missing or unknown type, an unknown or missing field, or a
        field value that fails validation; the message names it.
    """
    if not isinstance(d, dict):
        raise ReferenceConfigError(f"reference dict={d!r} is invalid: must be a dict")
    allowed_types = ", ".join(REFERENCE_TYPES)
    if "type" not in d:
        raise ReferenceConfigError(f"reference dict has no 'type' key (allowed: {allowed_types})")
    name = d["type"]
    cls = REFERENCE_TYPES.get(name) if isinstance(name, str) else None
    if cls is None:
        raise ReferenceConfigError(f"reference type={name!r} is unknown (allowed: {allowed_types})")
    names = [f.name for f in fields(cls)]  # type: ignore[arg-type]
    kwargs = {k: v for k, v in d.items() if k != "type"}
    for key in kwargs:
        if key not in names:
            raise ReferenceConfigError(
                f"reference field {key!r} is unknown for {name} (allowed: {', '.join(names)})"
            )
    try:
        return cls(**kwargs)
    except TypeError as exc:  # a required field is missing
        raise ReferenceConfigError(f"reference {name} cannot be built: {exc}") from None
