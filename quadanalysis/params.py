"""Vehicle parameters: a frozen, validated dataclass with named presets.

The paper publishes no vehicle parameters. The default set is the OS4 quadrotor of Bouabdallah
and Siegwart, whose notation (a1..a5, b1..b3) the paper's eqs (8)-(10) use; see DESIGN.md
section 4 for the sources and for what is our assumption.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

import numpy as np

__all__ = [
    "QuadParams",
    "PRESETS",
    "PRESET_SOURCES",
    "PARAMETER_RANGES",
    "PARAMETER_SOURCES",
    "U1_MAX_HOVER_RATIO",
]

#: Where each parameter value of the default (OS4) set comes from. "paper" means the paper itself.
PARAMETER_SOURCES: dict[str, str] = {
    "m": "our assumption: OS4 (Bouabdallah & Siegwart 2007), the paper gives no value",
    "g": "standard gravity (the paper uses g without a value)",
    "l": "our assumption: OS4 arm length (Bouabdallah 2007)",
    "Ixx": "our assumption: OS4 (Bouabdallah 2007)",
    "Iyy": "our assumption: OS4 (Bouabdallah 2007)",
    "Izz": "our assumption: OS4 (Bouabdallah 2007)",
    "Jr": "our assumption: OS4 rotor inertia (Bouabdallah 2007)",
    "b": "our assumption: OS4 thrust factor (Bouabdallah 2007)",
    "d": "our assumption: OS4 drag factor (Bouabdallah 2007)",
    "U1_max": "our assumption: 2 m g (no maximum rotor speed is published for OS4)",
}

#: Long names and units of the fields, for tables and error messages.
PARAMETER_UNITS: dict[str, tuple[str, str]] = {
    "m": ("mass", "kg"),
    "g": ("gravitational acceleration", "m/s^2"),
    "l": ("arm length (centre to rotor axis)", "m"),
    "Ixx": ("roll moment of inertia", "kg m^2"),
    "Iyy": ("pitch moment of inertia", "kg m^2"),
    "Izz": ("yaw moment of inertia", "kg m^2"),
    "Jr": ("rotor moment of inertia", "kg m^2"),
    "b": ("thrust factor", "N s^2"),
    "d": ("drag factor", "N m s^2"),
    "U1_max": ("maximum collective thrust", "N"),
}


#: Allowed range of each field (SI units, bounds included). Far wider than any multirotor
#: (a 1 g micro-drone to a 10 t cargo vehicle), and narrow enough that every derived quantity
#: (m g, 2 m g, 1/m, the MPC's Δt²/m, the LQR's Riccati equation, a1..b3) stays finite and
#: well scaled in double precision: at m = 1e308 the thrust limit 2 m g overflows, at
#: m = 1e-300 the MPC's prediction matrices do.
PARAMETER_RANGES: dict[str, tuple[float, float]] = {
    "m": (1e-3, 1e4),
    "g": (0.1, 100.0),
    "l": (1e-3, 100.0),
    "Ixx": (1e-9, 1e6),
    "Iyy": (1e-9, 1e6),
    "Izz": (1e-9, 1e6),
    "Jr": (0.0, 1e3),
    "b": (1e-12, 1e2),
    "d": (1e-14, 1e2),
}

#: U1_max may be at most this many times the hover thrust m g.
U1_MAX_HOVER_RATIO = 1000.0

_RANGE_REASON = "the range in which the model stays finite and well scaled"


@dataclass(frozen=True)
class QuadParams:
    """Physical parameters of the quadrotor (SI units).

    The defaults are the OS4 set (S. Bouabdallah, R. Siegwart, "Full control of a quadrotor",
    IROS 2007; S. Bouabdallah, PhD thesis, EPFL 2007), used by public implementations of
    exactly the paper's eqs (8)-(17).

    Parameters
    ----------
    m : float
        Mass, kg.
    g : float
        Gravitational acceleration, m/s².
    l : float
        Arm length, m.
    Ixx, Iyy, Izz : float
        Principal moments of inertia of the body, kg·m².
    Jr : float
        Rotor moment of inertia, kg·m² (zero allowed: no gyroscopic effect).
    b : float
        Thrust factor, N·s² (thrust of one rotor is b·Ω²).
    d : float
        Drag factor, N·m·s² (reaction torque of one rotor is d·Ω²).
    U1_max : float or None
        Maximum collective thrust, N; must exceed the hover thrust m·g. ``None`` means 2·m·g
        (our assumption, DESIGN.md section 4).

    Raises
    ------
    ValueError
        If any value is not a number, not finite, not positive (``Jr``: negative), outside
        :data:`PARAMETER_RANGES`, or ``U1_max`` not in (m g, 1000 m g]; the message names the
        field, the value and the allowed range.
    """

    m: float = 0.65
    g: float = 9.81
    l: float = 0.23
    Ixx: float = 7.5e-3
    Iyy: float = 7.5e-3
    Izz: float = 1.3e-2
    Jr: float = 6e-5
    b: float = 3.13e-5
    d: float = 7.5e-7
    U1_max: float | None = field(default=None)

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "U1_max" and value is None:
                continue
            # numbers.Real, not int | float: numpy scalars (np.float32, np.int64) are numbers too
            if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
                raise ValueError(
                    f"vehicle parameter {f.name}={value!r} is not a number "
                    f"({PARAMETER_UNITS[f.name][0]}, {PARAMETER_UNITS[f.name][1]})"
                )
            try:
                number = float(value)
            except OverflowError:  # an integer beyond any float
                number = math.inf
            if not math.isfinite(number):
                raise ValueError(f"vehicle parameter {f.name}={value!r} must be finite")
            object.__setattr__(self, f.name, number)
        for name in ("m", "g", "l", "Ixx", "Iyy", "Izz", "b", "d"):
            value = getattr(self, name)
            if value <= 0.0:
                raise ValueError(
                    f"vehicle parameter {name}={value!r} must be positive "
                    f"({PARAMETER_UNITS[name][0]}, {PARAMETER_UNITS[name][1]})"
                )
        if self.Jr < 0.0:
            raise ValueError(f"vehicle parameter Jr={self.Jr!r} must be non-negative (kg m^2)")
        for name, (low, high) in PARAMETER_RANGES.items():
            value = getattr(self, name)
            if value is not None and not (low <= value <= high):
                raise ValueError(
                    f"vehicle parameter {name}={value!r} is out of range: must be in "
                    f"[{low:g}, {high:g}] {PARAMETER_UNITS[name][1]} "
                    f"({PARAMETER_UNITS[name][0]}; {_RANGE_REASON})"
                )
        if self.U1_max is None:
            object.__setattr__(self, "U1_max", 2.0 * self.m * self.g)
        elif self.U1_max <= self.m * self.g:
            raise ValueError(
                f"vehicle parameter U1_max={self.U1_max!r} must exceed the hover thrust "
                f"m*g={self.m * self.g:.6g} N"
            )
        elif self.U1_max > U1_MAX_HOVER_RATIO * self.m * self.g:
            raise ValueError(
                f"vehicle parameter U1_max={self.U1_max!r} is out of range: must be at most "
                f"{U1_MAX_HOVER_RATIO:g} times the hover thrust m*g={self.m * self.g:.6g} N "
                f"({_RANGE_REASON})"
            )

    # Derived coefficients, Bouabdallah's notation used in the paper's eqs (8)-(10).
    @property
    def a1(self) -> float:
        """(Iyy − Izz)/Ixx, dimensionless (eq. (8))."""
        return (self.Iyy - self.Izz) / self.Ixx

    @property
    def a2(self) -> float:
        """Jr/Ixx, dimensionless (eq. (8), gyroscopic term)."""
        return self.Jr / self.Ixx

    @property
    def a3(self) -> float:
        """(Izz − Ixx)/Iyy, dimensionless (eq. (9))."""
        return (self.Izz - self.Ixx) / self.Iyy

    @property
    def a4(self) -> float:
        """Jr/Iyy, dimensionless (eq. (9), gyroscopic term)."""
        return self.Jr / self.Iyy

    @property
    def a5(self) -> float:
        """(Ixx − Iyy)/Izz, dimensionless (eq. (10))."""
        return (self.Ixx - self.Iyy) / self.Izz

    @property
    def b1(self) -> float:
        """l/Ixx, 1/(kg·m) (eq. (8): U2 is a thrust difference in N)."""
        return self.l / self.Ixx

    @property
    def b2(self) -> float:
        """l/Iyy, 1/(kg·m) (eq. (9))."""
        return self.l / self.Iyy

    @property
    def b3(self) -> float:
        """1/Izz, 1/(kg·m²) (eq. (10): U4 is a torque in N·m)."""
        return 1.0 / self.Izz

    @property
    def hover_thrust(self) -> float:
        """Collective thrust that holds a level hover, m·g in N."""
        return self.m * self.g

    @property
    def hover_rotor_speed(self) -> float:
        """Speed of each rotor at hover, rad/s: sqrt(m g / (4 b))."""
        return math.sqrt(self.m * self.g / (4.0 * self.b))

    def to_dict(self) -> dict[str, float]:
        """Field values as a plain dict (U1_max resolved)."""
        return asdict(self)

    def with_changes(self, **changes: Any) -> QuadParams:
        """A copy with some fields replaced (validated again).

        When ``m`` or ``g`` change and ``U1_max`` is not given, the thrust limit is recomputed
        as 2·m·g only if it was at that default before.
        """
        if "U1_max" not in changes and ("m" in changes or "g" in changes):
            if math.isclose(self.U1_max, 2.0 * self.m * self.g):
                changes["U1_max"] = None
        return replace(self, **changes)

    @classmethod
    def preset(cls, name: str) -> QuadParams:
        """A named parameter set.

        Parameters
        ----------
        name : {"os4", "os4-ii", "luukkonen-2011"}
            ``"os4"``: Bouabdallah & Siegwart, OS4 (IROS 2007), the default.
            ``"os4-ii"``: Bouabdallah, PhD thesis EPFL 2007, OS4 II (m 0.53 kg, l 0.232 m,
            Ixx = Iyy 6.228e-3, Izz 1.121e-2 kg·m²; rotor constants kept from OS4).
            ``"luukkonen-2011"``: T. Luukkonen, "Modelling and control of quadcopter",
            Aalto University 2011 (m 0.468 kg, l 0.225 m, Ixx = Iyy 4.856e-3,
            Izz 8.801e-3 kg·m², Jr 3.357e-5 kg·m², k 2.98e-6, b 1.14e-7).

        Raises
        ------
        ValueError
            For an unknown name; the message lists the allowed ones.

        Examples
        --------
        >>> QuadParams.preset("os4-ii").m
        0.53
        >>> heavy = QuadParams.preset("os4").with_changes(m=1.0)
        >>> round(heavy.hover_thrust, 3), round(heavy.U1_max, 3)  # U1_max follows 2 m g
        (9.81, 19.62)
        >>> QuadParams.preset("os5")
        Traceback (most recent call last):
        ...
        ValueError: vehicle preset='os5' is unknown (allowed: luukkonen-2011, os4, os4-ii)
        """
        try:
            values = PRESETS[name]
        except (KeyError, TypeError):
            allowed = ", ".join(sorted(PRESETS))
            raise ValueError(f"vehicle preset={name!r} is unknown (allowed: {allowed})") from None
        return cls(**values)


PRESETS: dict[str, dict[str, float]] = {
    "os4": {},
    "os4-ii": {"m": 0.53, "l": 0.232, "Ixx": 6.228e-3, "Iyy": 6.228e-3, "Izz": 1.121e-2},
    "luukkonen-2011": {
        "m": 0.468,
        "l": 0.225,
        "Ixx": 4.856e-3,
        "Iyy": 4.856e-3,
        "Izz": 8.801e-3,
        "Jr": 3.357e-5,
        "b": 2.98e-6,
        "d": 1.14e-7,
    },
}

#: Where each preset's values come from (``quadanalysis list presets``).
PRESET_SOURCES: dict[str, str] = {
    "os4": "Bouabdallah & Siegwart, Full control of a quadrotor, IROS 2007 (OS4)",
    "os4-ii": "Bouabdallah, PhD thesis, EPFL 2007 (OS4 II; rotor constants kept from OS4)",
    "luukkonen-2011": "Luukkonen, Modelling and control of quadcopter, Aalto University 2011",
}
