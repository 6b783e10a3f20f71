"""What a run asks of the rotors, against what fixed-pitch rotors can give.

A fixed-pitch rotor only pushes: its thrust b Ω² is never negative, so the collective thrust
U1 = b ΣΩᵢ² is at least 0, and each rotor's Ω² (from the inverse of the mixing of eq. (6),
:func:`quadanalysis.model.mixing_matrix`) is at least 0; the motors also top out, which the
study models as U1 ≤ U1_max (``QuadParams.U1_max``, 2 m g by default, an assumption).

The paper's own runs have no thrust limits; :func:`physical_limits` says how far a run leaves
them, so that the report can flag every figure whose run asks for a thrust no rotor produces.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from quadanalysis.model import mixing_matrix

__all__ = ["PHYSICAL_LIMIT_KEYS", "physical_limits"]

#: The keys of :func:`physical_limits`, in report order.
PHYSICAL_LIMIT_KEYS: tuple[str, ...] = (
    "min_u1",
    "max_u1",
    "u1_max",
    "time_below_zero",
    "time_above_u1_max",
    "time_negative_rotor_speed_squared",
    "min_rotor_speed_squared",
    "duration",
    "within_limits",
)

#: Relative tolerance on Ω² < 0 and U1 < 0 (rounding of the inverse mixing at hover).
_TOLERANCE = 1e-12


def physical_limits(result: Any) -> dict[str, Any]:
    """How far the applied inputs of one run leave 0 ≤ U1 ≤ U1_max and Ω² ≥ 0.

    Parameters
    ----------
    result : SimulationResult
        A single run. Its applied input ``u`` is held over the interval from each record time
        to the next, so each interval counts for its length (the last record closes the run);
        samples after a divergence (NaN) are not counted.

    Returns
    -------
    dict
        ``min_u1``, ``max_u1`` (N, over the run; negative ``min_u1``: the run asks the rotors
        to pull), ``u1_max`` (N, the vehicle's bound), ``time_below_zero`` (s with U1 < 0),
        ``time_above_u1_max`` (s with U1 > U1_max), ``time_negative_rotor_speed_squared`` (s
        with any rotor's Ω² < 0), ``min_rotor_speed_squared`` (rad²/s², the smallest Ω² any
        rotor is asked for), ``duration`` (s counted) and ``within_limits`` (bool: none of the
        three times is positive).
    """
    t = np.asarray(result.t, dtype=float)
    u = np.asarray(result.u, dtype=float)
    params = result.params
    u1_max = float(params.U1_max)
    if u.ndim != 2 or t.size < 2:
        raise ValueError("physical_limits takes a single run with at least two records")
    widths = np.diff(t)
    held = u[:-1]
    finite = np.all(np.isfinite(held), axis=1)
    widths, held = widths[finite], held[finite]
    u1 = held[:, 0]
    squares = held @ np.linalg.inv(mixing_matrix(params)).T
    scale = _TOLERANCE * max(1.0, float(params.hover_thrust))
    below = u1 < -scale
    above = u1 > u1_max * (1.0 + _TOLERANCE)
    negative = np.any(squares < -scale / params.b, axis=1)
    out = {
        "min_u1": float(np.min(u1)) if u1.size else math.nan,
        "max_u1": float(np.max(u1)) if u1.size else math.nan,
        "u1_max": u1_max,
        "time_below_zero": float(np.sum(widths[below])),
        "time_above_u1_max": float(np.sum(widths[above])),
        "time_negative_rotor_speed_squared": float(np.sum(widths[negative])),
        "min_rotor_speed_squared": float(np.min(squares)) if squares.size else math.nan,
        "duration": float(np.sum(widths)),
    }
    out["within_limits"] = not (
        out["time_below_zero"] > 0.0
        or out["time_above_u1_max"] > 0.0
        or out["time_negative_rotor_speed_squared"] > 0.0
    )
    return out
