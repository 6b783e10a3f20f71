"""Stability evidence the paper's section 4 asserts: open-loop poles, PID loop margins and root
locus, MPC closed-loop eigenvalues, Lyapunov matrix and Hessian conditioning, SMC reaching and
boundary-layer dynamics (DESIGN.md section 7).

Everything here computes; :mod:`quadanalysis.figures.stability_figures` only plots the objects
returned (compute separate from plotting, as python-control's ``root_locus_map`` /
``root_locus_plot``). :func:`stability_summary` gathers all of it as plain, strict-JSON data.

Loop margins (:func:`loop_margins`) are computed exactly for a rational SISO loop L = N/D:

* The closed loop of k·L has the characteristic polynomial D + k N. A pole crosses the
  imaginary axis either at s = 0 (k = −D(0)/N(0)) or at s = jω, ω > 0, where L(jω) is real
  and negative (k = −1/L(jω)); the ω of the latter are the real roots of the polynomial
  Im(D(jω)·conj N(jω)) = 0 (the *phase crossovers*). Testing D + k N between consecutive
  critical gains gives every interval of stabilizing gains; the one containing k = 1 gives the
  upper and the lower gain margin (a loop with three integrators, such as the PID loop
  (Kd s² + Kp s + Ki)/(m s³), is *conditionally stable*: the lower margin binds and the
  upper one is infinite). ``control.stability_margins`` returns only one number, gm ≈ 0.024
  for that loop: it is the lower margin as a factor, 20 log10(0.024) ≈ −32.4 dB.
* Gain crossovers are the positive real roots of |N(jω)|² − |D(jω)|² = 0, and the phase
  margin at each is 180° + ∠L(jω_gc) wrapped to [−180°, 180°). With several crossovers the
  headline phase margin is the one of least magnitude (MATLAB's ``margin`` and
  ``control.stability_margins`` agree), not the most negative one: a stable loop can have a
  crossover with a large negative margin (python-control's sys4 test loop: +97.6° at
  0.085 rad/s, −157.8° at 0.937 rad/s), which says nothing about how much phase lag the loop
  tolerates. Every crossover's margin is returned as well.
* The disk margin (balanced, skew σ = 0; Seiler, Packard and Gahinet, "An introduction to disk
  margins", IEEE Control Systems Magazine 2020) is α = 1/‖S − ½‖∞ = 1/‖(S − T)/2‖∞, i.e.
  α = min_ω 2|1 + L(jω)|/|1 − L(jω)|. The loop tolerates every simultaneous gain and phase
  variation in the disk it defines, hence gain factors in [(2 − α)/(2 + α), (2 + α)/(2 − α)]
  and phase variations of ±2·arctan(α/2). It and the sensitivity peak Ms = ‖S‖∞ are computed
  on a dense logarithmic grid refined with a bounded scalar optimizer.

Infinite margins are ``None`` in the JSON data with the reason in a sibling field named by
:func:`reason_key` (``gain_margin_upper_db`` → ``gain_margin_upper_reason``).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import Any

import control
import numpy as np
import scipy.optimize

from quadanalysis.config import Config, load_config
from quadanalysis.controllers.mpc import (
    MPCDesign,
    dt_for_condition_number,
    mpc_matrices,
    paper_condition_number,
)
from quadanalysis.controllers.smc import reaching_time_bound
from quadanalysis.linear import altitude_plant, full_system, hover_system
from quadanalysis.params import QuadParams
from quadanalysis.scenarios import get_scenario
from quadanalysis.simulate import HoverPlant, SimulationResult, simulate

__all__ = [
    "DEFAULT_OMEGA",
    "DiscreteLoopStability",
    "LoopMargins",
    "MPCStability",
    "PIDStability",
    "RootLocusData",
    "SMCStability",
    "StabilityAnalyses",
    "boundary_layer_loop",
    "discrete_closed_loop_stability",
    "discrete_lyapunov",
    "format_stability_table",
    "loop_margins",
    "mpc_conditioning_table",
    "mpc_lyapunov_trajectory",
    "mpc_stability",
    "open_loop_stability",
    "pid_loop",
    "pid_stability",
    "reason_key",
    "root_locus_data",
    "smc_stability",
    "stability_analyses",
    "stable_gain_intervals",
    "stability_summary",
    "to_jsonable",
]

#: Frequency grid of the disk-margin and sensitivity searches, rad/s: 1e-3 to 1e3, 1000 points
#: per decade (6001 points), refined locally by a bounded scalar optimizer. (The crossovers and
#: gain limits need no grid: they are polynomial roots.)
DEFAULT_OMEGA: np.ndarray = np.logspace(-3.0, 3.0, 6001)

_INF_UPPER = "infinite: no gain k > 1 moves a closed-loop pole onto the imaginary axis"
_INF_UPPER_PHASE = (
    "infinite: phase never crosses -180 deg above the gain crossover (no phase crossover "
    "with |L| < 1)"
)
_INF_LOWER = "infinite: the closed loop stays stable for every gain 0 < k < 1"
_UNSTABLE = "closed loop unstable at k = 1: no margin"


# --------------------------------------------------------------------------- polynomials
def _trim(poly: np.ndarray) -> np.ndarray:
    poly = np.atleast_1d(np.asarray(poly, dtype=float))
    nonzero = np.flatnonzero(poly != 0.0)
    return poly[nonzero[0] :] if nonzero.size else np.zeros(1)


def _num_den(loop: control.LTI) -> tuple[np.ndarray, np.ndarray]:
    """Numerator and denominator coefficients (highest power first) of a SISO loop, with
    common factors s cancelled."""
    if not loop.issiso():
        raise ValueError("loop must be SISO")
    if not loop.isctime():
        raise ValueError("loop must be continuous-time")
    tf = control.tf(loop)
    num, den = _trim(tf.num[0][0]), _trim(tf.den[0][0])
    # cancel common factors s exactly (e.g. a PID with Ki = 0 gives s/s³)
    while num.size > 1 and den.size > 1 and num[-1] == 0.0 and den[-1] == 0.0:
        num, den = num[:-1], den[:-1]
    return num, den


def _padd(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    n = max(a.size, b.size)
    return np.pad(a, (n - a.size, 0)) + np.pad(b, (n - b.size, 0))


def _on_imaginary_axis(poly: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Real and imaginary parts of p(jω) as polynomials in ω (highest power first)."""
    n = poly.size - 1
    re = np.zeros(n + 1)
    im = np.zeros(n + 1)
    for index, coefficient in enumerate(poly):
        power = n - index
        unit = 1j**power  # j^power ∈ {1, j, −1, −j}
        re[index] = coefficient * unit.real
        im[index] = coefficient * unit.imag
    return _trim(re), _trim(im)


def _positive_real_roots(poly: np.ndarray) -> np.ndarray:
    """Positive real roots of a real polynomial (relative tolerance 1e-7 on the imaginary
    part), sorted, duplicates merged."""
    poly = _trim(poly)
    if poly.size < 2 or not np.any(poly):
        return np.zeros(0)
    roots = np.roots(poly)
    scale = np.maximum(np.abs(roots), 1e-12)
    real = np.sort(roots.real[(np.abs(roots.imag) <= 1e-7 * scale) & (roots.real > 1e-12)])
    if real.size > 1:
        keep = np.concatenate([[True], np.diff(real) > 1e-9 * real[1:]])
        real = real[keep]
    return real


def _evaluate(poly: np.ndarray, s: Any) -> Any:
    return np.polyval(poly, s)


def _loop_response(num: np.ndarray, den: np.ndarray, omega: Any) -> Any:
    s = 1j * np.asarray(omega, dtype=float)
    return _evaluate(num, s) / _evaluate(den, s)


def _is_hurwitz(poly: np.ndarray) -> bool:
    poly = _trim(poly)
    if poly.size < 2:
        return True
    return bool(np.all(np.roots(poly).real < 0.0))


# --------------------------------------------------------------------------- gain ranges
def stable_gain_intervals(loop: control.LTI) -> list[dict[str, float | None]]:
    """Every interval of loop gains k > 0 for which the unity feedback of k·L is stable.

    Parameters
    ----------
    loop : control.LTI
        Continuous-time SISO loop transfer function L(s) (rational, proper).

    Returns
    -------
    list of dict
        Keys ``k_low``, ``k_high`` (``math.inf`` when unbounded), ``omega_low``,
        ``omega_high`` (rad/s: the frequency at which a closed-loop pole crosses the imaginary
        axis at that end, 0 for a crossing at s = 0, None at k = 0 or ∞), sorted by k.

    Notes
    -----
    Exact for rational L = N/D: the critical gains are k = −D(0)/N(0) and k = −1/L(jω) at the
    positive real roots ω of Im(D(jω)·conj N(jω)); between two of them the number of unstable
    roots of D + k N is constant, so one test per interval decides it.
    """
    num, den = _num_den(loop)
    critical: dict[float, float] = {}
    n0, d0 = _evaluate(num, 0.0), _evaluate(den, 0.0)
    if n0 != 0.0 and -d0 / n0 > 0.0:
        critical[float(-d0 / n0)] = 0.0
    for omega in _phase_crossovers(num, den):
        value = _loop_response(num, den, omega)
        if value.real < 0.0:
            k = float(-1.0 / value.real)
            critical.setdefault(k, float(omega))
    ks = sorted(critical)
    edges = [0.0, *ks, math.inf]
    intervals: list[dict[str, float | None]] = []
    for low, high in zip(edges[:-1], edges[1:], strict=True):
        if high == math.inf:
            probe = 2.0 * low if low > 0.0 else 1.0
        elif low == 0.0:
            probe = 0.5 * high
        else:
            probe = math.sqrt(low * high)
        if _is_hurwitz(_padd(den, probe * num)):
            intervals.append(
                {
                    "k_low": low,
                    "k_high": high,
                    "omega_low": critical.get(low) if low > 0.0 else None,
                    "omega_high": critical.get(high) if high < math.inf else None,
                }
            )
    return intervals


def _phase_crossovers(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    """Positive ω where L(jω) is real (either sign), rad/s."""
    nr, ni = _on_imaginary_axis(num)
    dr, di = _on_imaginary_axis(den)
    # Im(D conj N) = Di·Nr − Dr·Ni; L = N/D is real where it vanishes (and N ≠ 0).
    poly = _padd(np.polymul(di, nr), -np.polymul(dr, ni))
    omegas = _positive_real_roots(poly)
    return np.array([w for w in omegas if abs(_evaluate(num, 1j * w)) > 0.0])


def _gain_crossovers(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    """Positive ω where |L(jω)| = 1: roots of |N(jω)|² − |D(jω)|², rad/s."""
    nr, ni = _on_imaginary_axis(num)
    dr, di = _on_imaginary_axis(den)
    n2 = _padd(np.polymul(nr, nr), np.polymul(ni, ni))
    d2 = _padd(np.polymul(dr, dr), np.polymul(di, di))
    return _positive_real_roots(_padd(n2, -d2))


# --------------------------------------------------------------------------- margins
@dataclass(frozen=True, eq=False)
class LoopMargins:
    """Margins and closed-loop data of a continuous SISO unity-feedback loop L(s).

    Attributes
    ----------
    loop : control.TransferFunction
        L(s).
    stable : bool
        Closed loop L/(1 + L) asymptotically stable.
    stable_gain_intervals : list of dict
        See :func:`stable_gain_intervals`.
    stable_gain_range : tuple of float or None
        (k_low, k_high) of the interval containing k = 1 (k_high may be ``math.inf``); None if
        k = 1 is unstable.
    gain_margin_upper_db, gain_margin_lower_db : float or None
        20·log10(k_high) ≥ 0 and 20·log10(k_low) ≤ 0, dB; None when infinite or unstable
        (reason in ``reasons``).
    gain_margin_upper_crossover_rad_s, gain_margin_lower_crossover_rad_s : float or None
        Frequency of the imaginary-axis crossing at k_high, k_low, rad/s.
    phase_crossover_rad_s : float or None
        The crossover of the binding (smaller in |dB|) gain margin, rad/s.
    phase_crossovers_rad_s : list of float
        Every ω > 0 with L(jω) real and negative, rad/s.
    phase_margin_deg : float or None
        The phase margin of least magnitude over the gain crossovers (the negative one on a tie
        to 1e-9°), deg; None when |L| never crosses 1.
    gain_crossover_rad_s : float or None
        Gain crossover of that phase margin, rad/s.
    gain_crossovers_rad_s, phase_margins_deg : list of float
        Every gain crossover (rad/s, ascending) and its phase margin (deg).
    disk_margin : float or None
        Balanced disk margin α (skew 0), dimensionless.
    disk_margin_frequency_rad_s : float or None
    disk_gain_range : tuple of float or None
        ((2 − α)/(2 + α), (2 + α)/(2 − α)) gain factors (upper ``math.inf`` for α ≥ 2).
    disk_phase_margin_deg : float or None
        2·arctan(α/2) in deg (90 for α ≥ 2, as python-control).
    sensitivity_peak : float or None
        Ms = max_ω |1/(1 + L(jω))|.
    sensitivity_peak_frequency_rad_s : float or None
    closed_loop_poles, closed_loop_zeros, open_loop_poles, open_loop_zeros : ndarray complex
        Of T = L/(1 + L) and of L, rad/s.
    nyquist_encirclements : int
        Net clockwise encirclements of −1 by the Nyquist curve (python-control's count).
    open_loop_rhp_poles : int
        Poles of L with Re > 0 (poles on the axis are indented around, counted as stable).
    nyquist_closed_loop_rhp_poles : int
        Z = N + P: unstable closed-loop poles by the Nyquist criterion (a second method).
    reasons : dict of str
        Why a margin is None, keyed by the margin's name.
    gain_margins_db : list of float
        At each of ``phase_crossovers_rad_s``, −20·log10|L(jω)|: the gain change (dB) that
        puts a closed-loop pole on the imaginary axis there (MATLAB ``allmargin``'s
        GainMargin). Every crossing of the negative real axis, whichever one binds.
    phase_margin_index : int or None
        Position of the headline phase margin in ``phase_margins_deg``.
    """

    loop: control.TransferFunction
    stable: bool
    stable_gain_intervals: list[dict[str, float | None]]
    stable_gain_range: tuple[float, float] | None
    gain_margin_upper_db: float | None
    gain_margin_lower_db: float | None
    gain_margin_upper_crossover_rad_s: float | None
    gain_margin_lower_crossover_rad_s: float | None
    phase_crossover_rad_s: float | None
    phase_crossovers_rad_s: list[float]
    phase_margin_deg: float | None
    gain_crossover_rad_s: float | None
    gain_crossovers_rad_s: list[float]
    phase_margins_deg: list[float]
    disk_margin: float | None
    disk_margin_frequency_rad_s: float | None
    disk_gain_range: tuple[float, float] | None
    disk_phase_margin_deg: float | None
    sensitivity_peak: float | None
    sensitivity_peak_frequency_rad_s: float | None
    closed_loop_poles: np.ndarray
    closed_loop_zeros: np.ndarray
    open_loop_poles: np.ndarray
    open_loop_zeros: np.ndarray
    nyquist_encirclements: int
    open_loop_rhp_poles: int
    nyquist_closed_loop_rhp_poles: int
    reasons: dict[str, str] = field(default_factory=dict)
    gain_margins_db: list[float] = field(default_factory=list)
    phase_margin_index: int | None = None

    def to_dict(self) -> dict[str, Any]:
        """Plain, strict-JSON data (infinite values None with a :func:`reason_key` sibling)."""
        low, high = self.stable_gain_range if self.stable_gain_range else (None, None)
        out: dict[str, Any] = {
            "stable": self.stable,
            "stable_gain_range": None
            if self.stable_gain_range is None
            else [low, None if high == math.inf else high],
            "stable_gain_intervals": [
                [i["k_low"], None if i["k_high"] == math.inf else i["k_high"]]
                for i in self.stable_gain_intervals
            ],
            "gain_margin_upper_db": self.gain_margin_upper_db,
            "gain_margin_lower_db": self.gain_margin_lower_db,
            "gain_margin_upper_crossover_rad_s": self.gain_margin_upper_crossover_rad_s,
            "gain_margin_lower_crossover_rad_s": self.gain_margin_lower_crossover_rad_s,
            "phase_crossover_rad_s": self.phase_crossover_rad_s,
            "phase_crossovers_rad_s": list(self.phase_crossovers_rad_s),
            "phase_margin_deg": self.phase_margin_deg,
            "gain_crossover_rad_s": self.gain_crossover_rad_s,
            "gain_crossovers_rad_s": list(self.gain_crossovers_rad_s),
            "phase_margins_deg": list(self.phase_margins_deg),
            "gain_margins_db": list(self.gain_margins_db),
            "disk_margin": self.disk_margin,
            "disk_margin_frequency_rad_s": _finite_or_none(self.disk_margin_frequency_rad_s),
            "disk_gain_margin_lower_db": None
            if self.disk_gain_range is None
            else _db(self.disk_gain_range[0]),
            "disk_gain_margin_upper_db": None
            if self.disk_gain_range is None
            else _db(self.disk_gain_range[1]),
            "disk_phase_margin_deg": self.disk_phase_margin_deg,
            "sensitivity_peak": self.sensitivity_peak,
            "sensitivity_peak_frequency_rad_s": _finite_or_none(
                self.sensitivity_peak_frequency_rad_s
            ),
            "closed_loop_poles": _pairs(self.closed_loop_poles),
            "closed_loop_zeros": _pairs(self.closed_loop_zeros),
            "open_loop_poles": _pairs(self.open_loop_poles),
            "open_loop_zeros": _pairs(self.open_loop_zeros),
            "nyquist_encirclements": self.nyquist_encirclements,
            "open_loop_rhp_poles": self.open_loop_rhp_poles,
            "nyquist_closed_loop_rhp_poles": self.nyquist_closed_loop_rhp_poles,
        }
        for key, reason in self.reasons.items():
            out[reason_key(key)] = reason
        for key in ("disk_margin_frequency_rad_s", "sensitivity_peak_frequency_rad_s"):
            if getattr(self, key) == math.inf:
                out[reason_key(key)] = (
                    "extremum approached as w -> inf (not attained at any finite frequency)"
                )
        return out


def reason_key(key: str) -> str:
    """JSON key of the reason why ``key`` is None: the key without its unit suffix plus
    ``_reason`` (``gain_margin_upper_db`` → ``gain_margin_upper_reason``)."""
    for suffix in ("_db", "_deg", "_rad_s"):
        if key.endswith(suffix):
            key = key.removesuffix(suffix)
            break
    return f"{key}_reason"


def _finite_or_none(value: float | None) -> float | None:
    return None if value is None or not math.isfinite(value) else value


def _db(factor: float) -> float | None:
    if factor == math.inf or factor <= 0.0:
        return None
    return 20.0 * math.log10(factor)


def _pairs(values: Any) -> list[list[float]]:
    """Complex values as [re, im] pairs (sorted by real part, then imaginary part)."""
    values = np.asarray(values, dtype=complex).ravel()
    order = np.lexsort((values.imag, values.real))
    return [[float(v.real), float(v.imag)] for v in values[order]]


def _refine_extremum(
    function: Any, omega: np.ndarray, values: np.ndarray, maximize: bool
) -> tuple[float, float]:
    """Refine the grid extremum of ``function(ω)`` by a bounded search in log10 ω between
    the grid neighbours; return (ω, value)."""
    index = int(np.argmax(values) if maximize else np.argmin(values))
    best_w, best_v = float(omega[index]), float(values[index])
    low = math.log10(omega[max(index - 1, 0)])
    high = math.log10(omega[min(index + 1, omega.size - 1)])
    if high > low:
        sign = -1.0 if maximize else 1.0
        result = scipy.optimize.minimize_scalar(
            lambda x: sign * function(10.0**x),
            bounds=(low, high),
            method="bounded",
            options={"xatol": 1e-10},
        )
        value = sign * float(result.fun)
        if (value > best_v) if maximize else (value < best_v):
            best_w, best_v = float(10.0**result.x), value
    return best_w, best_v


def _loop_limits(num: np.ndarray, den: np.ndarray) -> list[tuple[float, complex | None]]:
    """L at ω → 0 and ω → ∞ (None where |L| → ∞), as (ω, value) with ω = 0 or ``math.inf``."""
    d0 = _evaluate(den, 0.0)
    at_zero = None if d0 == 0.0 else complex(_evaluate(num, 0.0) / d0)
    if num.size > den.size:
        raise ValueError("loop must be proper")
    at_inf = complex(num[0] / den[0]) if num.size == den.size else 0j
    return [(0.0, at_zero), (math.inf, at_inf)]


def _balanced_value(value: complex) -> float:
    """2|1 + L|/|1 − L| (∞ where L = 1)."""
    return math.inf if value == 1.0 else 2.0 * abs(1.0 + value) / abs(1.0 - value)


def loop_margins(loop: control.LTI, omega: np.ndarray | None = None) -> LoopMargins:
    """Gain margins in both directions, phase margin, disk margin, sensitivity peak, closed-loop
    poles and zeros and the Nyquist count of a continuous SISO loop (module notes).

    Parameters
    ----------
    loop : control.LTI
        Loop transfer function L(s) (negative unity feedback).
    omega : ndarray, optional
        Frequency grid for the disk margin and Ms, rad/s (default :data:`DEFAULT_OMEGA`).

    Returns
    -------
    LoopMargins
    """
    omega = DEFAULT_OMEGA if omega is None else np.asarray(omega, dtype=float)
    num, den = _num_den(loop)
    tf = control.tf(num, den)
    closed = control.feedback(tf, 1)
    poles_cl = np.asarray(closed.poles(), dtype=complex)
    zeros_cl = np.asarray(closed.zeros(), dtype=complex)
    stable = bool(np.all(poles_cl.real < 0.0))
    reasons: dict[str, str] = {}

    intervals = stable_gain_intervals(tf)
    current = next((i for i in intervals if i["k_low"] < 1.0 < i["k_high"]), None)
    phase_crossovers = [
        float(w) for w in _phase_crossovers(num, den) if _loop_response(num, den, w).real < 0.0
    ]
    upper_db = lower_db = upper_w = lower_w = binding_w = None
    gain_range: tuple[float, float] | None = None
    if current is None or not stable:
        reasons["gain_margin_upper_db"] = _UNSTABLE
        reasons["gain_margin_lower_db"] = _UNSTABLE
        reasons["stable_gain_range"] = _UNSTABLE
    else:
        k_low, k_high = float(current["k_low"]), float(current["k_high"])  # type: ignore[arg-type]
        gain_range = (k_low, k_high)
        if k_high == math.inf:
            has_phase_crossing = any(
                abs(_loop_response(num, den, w)) < 1.0 for w in phase_crossovers
            )
            reasons["gain_margin_upper_db"] = _INF_UPPER if has_phase_crossing else _INF_UPPER_PHASE
        else:
            upper_db = 20.0 * math.log10(k_high)
            upper_w = current["omega_high"]
        if k_low == 0.0:
            reasons["gain_margin_lower_db"] = _INF_LOWER
        else:
            lower_db = 20.0 * math.log10(k_low)
            lower_w = current["omega_low"]
        candidates = [
            (abs(v), w) for v, w in ((upper_db, upper_w), (lower_db, lower_w)) if v is not None
        ]
        if candidates:
            binding_w = min(candidates)[1]
        else:
            reasons["phase_crossover_rad_s"] = "no finite gain margin"

    crossovers = [float(w) for w in _gain_crossovers(num, den)]
    margins = []
    for w in crossovers:
        phase = math.degrees(np.angle(_loop_response(num, den, w)))
        margins.append(float((180.0 + phase + 180.0) % 360.0 - 180.0))
    index: int | None = None
    if margins:
        # least magnitude, not least signed value (module notes); a tie (to 1e-9°, beyond
        # rounding) takes the negative one, the conservative reading
        index = min(range(len(margins)), key=lambda i: (round(abs(margins[i]), 9), margins[i]))
        phase_margin, gain_crossover = margins[index], crossovers[index]
    else:
        phase_margin = gain_crossover = None
        reasons["phase_margin_deg"] = "infinite: |L(jw)| never crosses 1"
    gain_margins = [-20.0 * math.log10(abs(_loop_response(num, den, w))) for w in phase_crossovers]

    disk = disk_w = disk_phase = ms = ms_w = None
    disk_range = None
    if stable:
        response = _loop_response(num, den, omega)

        def balanced(w: float) -> float:
            value = _loop_response(num, den, w)
            return float(2.0 * abs(1.0 + value) / abs(1.0 - value))

        def sensitivity(w: float) -> float:
            return float(1.0 / abs(1.0 + _loop_response(num, den, w)))

        with np.errstate(divide="ignore"):
            alpha_grid = 2.0 * np.abs(1.0 + response) / np.abs(1.0 - response)
        disk_w, disk = _refine_extremum(balanced, omega, alpha_grid, maximize=False)
        ms_w, ms = _refine_extremum(sensitivity, omega, 1.0 / np.abs(1.0 + response), True)
        # the extremum may be a limit at w -> 0 or w -> inf, outside any finite grid
        for w_limit, value in _loop_limits(num, den):
            s_limit = 0.0 if value is None else 1.0 / abs(1.0 + value)
            a_limit = 2.0 if value is None else _balanced_value(value)
            if s_limit >= ms * (1.0 - 1e-9):
                ms, ms_w = s_limit, w_limit
            if a_limit <= disk:
                disk, disk_w = a_limit, w_limit
        low_factor = (2.0 - disk) / (2.0 + disk)
        high_factor = (2.0 + disk) / (2.0 - disk) if disk < 2.0 else math.inf
        disk_range = (low_factor, high_factor)
        disk_phase = 90.0 if disk >= 2.0 else math.degrees(2.0 * math.atan(disk / 2.0))
    else:
        for key in ("disk_margin", "sensitivity_peak"):
            reasons[key] = "closed loop unstable: S is not a stable system, its peak is no norm"

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        count = int(control.nyquist_response(tf).count)
    poles_ol = np.asarray(tf.poles(), dtype=complex)
    rhp = int(np.sum(poles_ol.real > 1e-12))
    return LoopMargins(
        loop=tf,
        stable=stable,
        stable_gain_intervals=intervals,
        stable_gain_range=gain_range,
        gain_margin_upper_db=upper_db,
        gain_margin_lower_db=lower_db,
        gain_margin_upper_crossover_rad_s=upper_w,
        gain_margin_lower_crossover_rad_s=lower_w,
        phase_crossover_rad_s=binding_w,
        phase_crossovers_rad_s=phase_crossovers,
        phase_margin_deg=phase_margin,
        gain_crossover_rad_s=gain_crossover,
        gain_crossovers_rad_s=crossovers,
        phase_margins_deg=margins,
        disk_margin=disk,
        disk_margin_frequency_rad_s=disk_w,
        disk_gain_range=disk_range,
        disk_phase_margin_deg=disk_phase,
        sensitivity_peak=ms,
        sensitivity_peak_frequency_rad_s=ms_w,
        closed_loop_poles=poles_cl,
        closed_loop_zeros=zeros_cl,
        open_loop_poles=poles_ol,
        open_loop_zeros=np.asarray(tf.zeros(), dtype=complex),
        nyquist_encirclements=count,
        open_loop_rhp_poles=rhp,
        nyquist_closed_loop_rhp_poles=count + rhp,
        reasons=reasons,
        gain_margins_db=gain_margins,
        phase_margin_index=index,
    )


# --------------------------------------------------------------------------- root locus
@dataclass(frozen=True, eq=False)
class RootLocusData:
    """Root locus of k·L over the loop gain k (from ``control.root_locus_map``).

    Attributes
    ----------
    gains : ndarray (K,)
        Loop gains k (dimensionless), increasing; include 1 and the finite stability limits.
    loci : ndarray complex (K, n)
        Closed-loop poles at each gain, rad/s.
    open_loop_poles, open_loop_zeros : ndarray complex
    operating_poles : ndarray complex
        Closed-loop poles at k = 1 (the Table 1 design).
    stable_gain_range : tuple or None
        (k_low, k_high) around k = 1 (k_high may be ``math.inf``).
    boundary_poles : dict
        {"low": poles at k_low, "high": poles at k_high} where finite (on the imaginary axis).
    """

    gains: np.ndarray
    loci: np.ndarray
    open_loop_poles: np.ndarray
    open_loop_zeros: np.ndarray
    operating_poles: np.ndarray
    stable_gain_range: tuple[float, float] | None
    boundary_poles: dict[str, np.ndarray]


def root_locus_data(
    loop: control.LTI,
    gains: np.ndarray | None = None,
    margins: LoopMargins | None = None,
) -> RootLocusData:
    """Root locus of ``loop`` over k (L → k·L), with k = 1 and the stability limits included.

    Parameters
    ----------
    loop : control.LTI
        L(s).
    gains : ndarray, optional
        Gains to evaluate (default 1e-4 to 1e3, logarithmic, 1401 points).
    margins : LoopMargins, optional
        Reused if given (else computed) for the stable gain range.

    Returns
    -------
    RootLocusData
    """
    margins = loop_margins(loop) if margins is None else margins
    gains = np.logspace(-4.0, 3.0, 1401) if gains is None else np.asarray(gains, dtype=float)
    extra = [1.0]
    if margins.stable_gain_range is not None:
        extra += [k for k in margins.stable_gain_range if 0.0 < k < math.inf]
    gains = np.unique(np.concatenate([gains, extra]))
    data = control.root_locus_map(margins.loop, gains=gains)
    loci = np.asarray(data.loci, dtype=complex)
    gains_out = np.asarray(data.gains, dtype=float)
    num, den = _num_den(margins.loop)

    def poles_at(k: float) -> np.ndarray:
        return np.roots(_padd(den, k * num)).astype(complex)

    boundary: dict[str, np.ndarray] = {}
    if margins.stable_gain_range is not None:
        k_low, k_high = margins.stable_gain_range
        if k_low > 0.0:
            boundary["low"] = poles_at(k_low)
        if k_high < math.inf:
            boundary["high"] = poles_at(k_high)
    return RootLocusData(
        gains=gains_out,
        loci=loci,
        open_loop_poles=np.asarray(margins.open_loop_poles),
        open_loop_zeros=np.asarray(margins.open_loop_zeros),
        operating_poles=poles_at(1.0),
        stable_gain_range=margins.stable_gain_range,
        boundary_poles=boundary,
    )


# --------------------------------------------------------------------------- open loop
def open_loop_stability(params: QuadParams) -> dict[str, Any]:
    """Poles of the hover linearization (eq. (18)) and of the 12-state linearization at hover.

    Parameters
    ----------
    params : QuadParams

    Returns
    -------
    dict
        ``poles`` (hover model, [re, im] pairs, rad/s), ``full_poles`` (12-state),
        ``geometric_multiplicity`` of the eigenvalue 0 for each, ``asymptotically_stable``,
        ``marginally_stable`` (False: Jordan blocks, polynomial growth), the free drift
        ``drift_per_newton_m_s2`` = 1/(2 m) (z − z0 = −δU1·t²/(2 m) under a thrust imbalance
        δU1, N) and a ``verdict`` sentence.
    """
    hover = hover_system(params, "z")
    full = full_system(params)
    result: dict[str, Any] = {}
    for key, system in (("poles", hover), ("full_poles", full)):
        a = np.asarray(system.A, dtype=float)
        eig = np.linalg.eigvals(a)
        result[key] = _pairs(eig)
        zero = np.abs(eig) < 1e-9
        geometric = int(a.shape[0] - np.linalg.matrix_rank(a)) if zero.any() else 0
        result[f"{'hover' if key == 'poles' else 'full'}_zero_pole_count"] = int(zero.sum())
        result[f"{'hover' if key == 'poles' else 'full'}_geometric_multiplicity"] = geometric
    eig_all = np.concatenate([np.linalg.eigvals(hover.A), np.linalg.eigvals(full.A)])
    result["asymptotically_stable"] = bool(np.all(eig_all.real < 0.0))
    result["marginally_stable"] = bool(
        np.all(eig_all.real <= 0.0)
        and result["hover_geometric_multiplicity"] == result["hover_zero_pole_count"]
        and result["full_geometric_multiplicity"] == result["full_zero_pole_count"]
    )
    result["drift_per_newton_m_s2"] = 1.0 / (2.0 * params.m)
    result["verdict"] = (
        "Open loop is a double integrator: both hover poles (and all 12 poles of the full "
        "linearization) are at s = 0 with Jordan blocks, so it is not asymptotically (nor "
        "marginally) stable; any thrust imbalance dU1 gives z - z0 = -dU1 t^2/(2 m), "
        f"{result['drift_per_newton_m_s2']:.4g} m/s^2 per newton, unbounded."
    )
    return result


# --------------------------------------------------------------------------- PID
def pid_loop(params: QuadParams, Kp: float, Ki: float, Kd: float) -> control.TransferFunction:
    """L(s) = C(s)·G(s) of the PID altitude loop, eq. (19) on the hover model.

    Parameters
    ----------
    params : QuadParams
    Kp, Ki, Kd : float
        Gains, N/m, N/(m·s), N·s/m.

    Returns
    -------
    control.TransferFunction
        C(s) = (Kd s² + Kp s + Ki)/s times G(s) = 1/(m s²) (:func:`altitude_plant`), so
        L(s) = (Kd s² + Kp s + Ki)/(m s³).
    """
    controller = control.tf([Kd, Kp, Ki], [1.0, 0.0])
    return control.tf(controller * altitude_plant(params))


@dataclass(frozen=True, eq=False)
class PIDStability:
    """The PID loop: gains, margins, root locus and frequency data (for the figures).

    Attributes
    ----------
    Kp, Ki, Kd : float
    margins : LoopMargins
    root_locus : RootLocusData
    omega : ndarray
        Bode grid, rad/s.
    magnitude_db, phase_deg : ndarray
        |L(jω)| in dB and ∠L(jω) in deg (unwrapped, starting near −90° × number of integrators).
    nyquist_contour, nyquist_curve : ndarray complex
        Nyquist contour (s values) and L on it, from ``control.nyquist_response``.
    closed_loop_zeros_step : ndarray complex
        Zeros of the reference-to-output transfer for a step with ż_d = 0 (derivative on ż
        alone, no kick): the root of Kp s + Ki.
    """

    Kp: float
    Ki: float
    Kd: float
    margins: LoopMargins
    root_locus: RootLocusData
    omega: np.ndarray
    magnitude_db: np.ndarray
    phase_deg: np.ndarray
    nyquist_contour: np.ndarray
    nyquist_curve: np.ndarray
    closed_loop_zeros_step: np.ndarray

    def to_dict(self) -> dict[str, Any]:
        out = {"Kp": self.Kp, "Ki": self.Ki, "Kd": self.Kd, **self.margins.to_dict()}
        out["closed_loop_zeros_step"] = _pairs(self.closed_loop_zeros_step)
        m = self.margins
        if m.stable and m.stable_gain_range is not None:
            low = m.gain_margin_lower_db
            verdict = (
                f"PID closed loop stable (poles {_fmt_poles(m.closed_loop_poles)}); "
                f"conditionally stable: stable for {m.stable_gain_range[0]:.4g} < k"
                + (
                    " (no upper limit)"
                    if m.stable_gain_range[1] == math.inf
                    else f" < {m.stable_gain_range[1]:.4g}"
                )
                + (f", lower gain margin {low:.1f} dB" if low is not None else "")
                + f", phase margin {m.phase_margin_deg:.1f} deg."
            )
        else:
            verdict = f"PID closed loop UNSTABLE (poles {_fmt_poles(m.closed_loop_poles)})."
        out["verdict"] = verdict
        return out


def _fmt_poles(poles: np.ndarray) -> str:
    parts = []
    for re, im in _pairs(poles):
        parts.append(f"{re:.3g}" if abs(im) < 1e-12 else f"{re:.3g}{im:+.3g}j")
    return ", ".join(parts)


def _bode(num: np.ndarray, den: np.ndarray, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    response = control.frequency_response(control.tf(num, den), omega)
    values = np.asarray(response.complex, dtype=complex).ravel()
    phase = np.degrees(np.unwrap(np.angle(values)))
    # integrators (poles at 0 minus zeros at 0) fix the low-frequency phase: −90° each
    poles_at_zero = int(np.sum(np.abs(np.roots(den)) < 1e-12)) if den.size > 1 else 0
    zeros_at_zero = int(np.sum(np.abs(np.roots(num)) < 1e-12)) if num.size > 1 else 0
    target = -90.0 * (poles_at_zero - zeros_at_zero)
    phase = phase + 360.0 * round((target - phase[0]) / 360.0)
    return 20.0 * np.log10(np.abs(values)), phase


def pid_stability(
    params: QuadParams,
    Kp: float,
    Ki: float,
    Kd: float,
    omega: np.ndarray | None = None,
) -> PIDStability:
    """Margins, root locus, Bode and Nyquist data of the PID loop (eq. (19)).

    Parameters
    ----------
    params : QuadParams
    Kp, Ki, Kd : float
        Gains, N/m, N/(m·s), N·s/m (Table 1: 8.85, 1.65, 5.06).
    omega : ndarray, optional
        Frequency grid, rad/s (default :data:`DEFAULT_OMEGA`).

    Returns
    -------
    PIDStability
    """
    omega = DEFAULT_OMEGA if omega is None else np.asarray(omega, dtype=float)
    loop = pid_loop(params, Kp, Ki, Kd)
    margins = loop_margins(loop, omega)
    num, den = _num_den(loop)
    bode_omega = np.logspace(-3.0, 3.0, 1201)
    magnitude_db, phase_deg = _bode(num, den, bode_omega)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        nyquist = control.nyquist_response(margins.loop)
    contour = np.asarray(nyquist.contour, dtype=complex)
    curve = _evaluate(num, contour) / _evaluate(den, contour)
    zeros_step = np.roots([Kp, Ki]).astype(complex) if Kp != 0.0 else np.zeros(0, complex)
    return PIDStability(
        Kp=float(Kp),
        Ki=float(Ki),
        Kd=float(Kd),
        margins=margins,
        root_locus=root_locus_data(loop, margins=margins),
        omega=bode_omega,
        magnitude_db=magnitude_db,
        phase_deg=phase_deg,
        nyquist_contour=contour,
        nyquist_curve=curve,
        closed_loop_zeros_step=zeros_step,
    )


# --------------------------------------------------------------------------- MPC
def discrete_lyapunov(a: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Solution P of aᵀ P a − P = −q by the Kronecker form (I − aᵀ⊗aᵀ) vec P = vec q.

    Parameters
    ----------
    a : ndarray (n, n)
        Closed-loop matrix.
    q : ndarray (n, n)
        Symmetric weight.

    Returns
    -------
    ndarray (n, n)
        Symmetric P, unique when no two eigenvalues of ``a`` satisfy λi λj = 1; otherwise
        (for example an eigenvalue at 1) the equation has no unique solution and P is all NaN.
    """
    a = np.asarray(a, dtype=float)
    q = np.asarray(q, dtype=float)
    n = a.shape[0]
    lhs = np.eye(n * n) - np.kron(a.T, a.T)
    if np.linalg.cond(lhs) > 1e12:
        return np.full((n, n), np.nan)
    p = np.linalg.solve(lhs, q.reshape(-1)).reshape(n, n)
    return 0.5 * (p + p.T)


@dataclass(frozen=True, eq=False)
class DiscreteLoopStability:
    """Stability of x(k+1) = (A − B K) x(k).

    Attributes
    ----------
    closed_loop_matrix : ndarray (n, n)
    eigenvalues : ndarray complex (n,)
    spectral_radius : float
    stable : bool
        spectral radius < 1.
    Q, P : ndarray (n, n)
        Lyapunov weight and the solution of (A − BK)ᵀ P (A − BK) − P = −Q.
    lyapunov_eigenvalues : ndarray (n,)
        Eigenvalues of P (all > 0 ⟺ P > 0, which for Q > 0 is equivalent to stability).
    lyapunov_residual : float
        ‖Aclᵀ P Acl − P + Q‖_F / ‖Q‖_F (NaN when there is no unique P).
    """

    closed_loop_matrix: np.ndarray
    eigenvalues: np.ndarray
    spectral_radius: float
    stable: bool
    Q: np.ndarray
    P: np.ndarray
    lyapunov_eigenvalues: np.ndarray
    lyapunov_residual: float

    @property
    def lyapunov_min_eigenvalue(self) -> float:
        """Smallest eigenvalue of P (NaN when the Lyapunov equation has no unique solution)."""
        return float(np.min(self.lyapunov_eigenvalues))

    @property
    def positive_definite(self) -> bool:
        return bool(self.lyapunov_min_eigenvalue > 0.0)


def discrete_closed_loop_stability(
    A: np.ndarray, B: np.ndarray, K: np.ndarray, Q: np.ndarray | None = None
) -> DiscreteLoopStability:
    """Eigenvalues, spectral radius and Lyapunov matrix of A − B K for any gain K.

    Parameters
    ----------
    A : ndarray (n, n)
    B : ndarray (n, m)
    K : ndarray (m, n) or (n,)
    Q : ndarray (n, n), optional
        Lyapunov weight (default identity).

    Returns
    -------
    DiscreteLoopStability
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    K = np.asarray(K, dtype=float).reshape(B.shape[1], A.shape[0])
    Q = np.eye(A.shape[0]) if Q is None else np.asarray(Q, dtype=float)
    acl = A - B @ K
    eig = np.linalg.eigvals(acl)
    radius = float(np.max(np.abs(eig)))
    p = discrete_lyapunov(acl, Q)
    residual = float(np.linalg.norm(acl.T @ p @ acl - p + Q) / np.linalg.norm(Q))
    solvable = bool(np.all(np.isfinite(p)))
    return DiscreteLoopStability(
        closed_loop_matrix=acl,
        eigenvalues=eig,
        spectral_radius=radius,
        stable=radius < 1.0,
        Q=Q,
        P=p,
        lyapunov_eigenvalues=np.linalg.eigvalsh(p) if solvable else np.full(A.shape[0], np.nan),
        lyapunov_residual=residual,
    )


def mpc_conditioning_table(
    params: QuadParams,
    Np: int,
    Nc: int,
    r_w: float,
    dt: float,
    dts: list[float] | None = None,
    alphas: list[float] | None = None,
) -> dict[str, list[dict[str, Any]]]:
    """Hessian condition number (section 4) over the sample time Δt and over the exponential
    weight α.

    Parameters
    ----------
    params : QuadParams
    Np, Nc, r_w : int, int, float
        Horizons (samples) and move weight (m²/N²).
    dt : float
        Sample time of the α table, s.
    dts : list of float, optional
        Δt values, s (default 0.01, 0.02, the paper's Δt, 0.05, 0.1 and ``dt``).
    alphas : list of float, optional
        α values (default 1, 1.01, 1.02, 1.05, 1.1, 1.2).

    Returns
    -------
    dict
        ``over_dt`` and ``over_alpha``: rows with ``dt`` (s), ``dt2_over_m`` (s²/kg),
        ``alpha``, ``condition_number``, ``spectral_radius`` of that design's closed loop and
        ``stable``.
    """
    if dts is None:
        paper_dt = dt_for_condition_number(params, paper_condition_number(), Np, Nc, r_w)
        dts = sorted({0.01, 0.02, paper_dt, 0.05, 0.1, float(dt)})
    if alphas is None:
        alphas = [1.0, 1.01, 1.02, 1.05, 1.1, 1.2]

    def row(step: float, alpha: float) -> dict[str, Any]:
        design = mpc_matrices(params, step, Np, Nc, r_w, alpha)
        radius = float(np.max(np.abs(design.closed_loop_eigenvalues)))
        return {
            "dt": float(step),
            "dt2_over_m": float(step * step / params.m),
            "alpha": float(alpha),
            "condition_number": float(design.condition_number),
            "spectral_radius": radius,
            "stable": radius < 1.0,
        }

    return {
        "over_dt": [row(step, 1.0) for step in dts],
        "over_alpha": [row(dt, alpha) for alpha in alphas],
    }


def mpc_lyapunov_trajectory(
    result: SimulationResult, design: MPCDesign, P: np.ndarray, Q: np.ndarray
) -> dict[str, np.ndarray]:
    """V(k) = x̃ᵀ P x̃ of the augmented state along a simulated MPC run with a constant set-point.

    x̃(k) = [Δz(k), Δż(k), z(k) − r] is the augmented state of section 3.2 shifted to the
    equilibrium [0, 0, r] (K_y equals the last entry of K_mpc, so that point is an
    equilibrium of x(k+1) = (A − B K_mpc) x(k) + B K_y r).

    Parameters
    ----------
    result : SimulationResult
        Single run, recorded at a step that divides the MPC sample time.
    design : MPCDesign
    P, Q : ndarray (3, 3)
        Lyapunov solution and weight of the closed loop.

    Returns
    -------
    dict of ndarray
        ``k`` (samples), ``t`` (s), ``x`` (K, 3), ``V``, ``dV`` = V(k+1) − V(k) and
        ``dV_expected`` = −x̃(k)ᵀ Q x̃(k) (equal while no constraint is active), and
        ``value_function`` J*(k), the optimal cost of eq. (20) at each sample.
    """
    stride = int(round(design.dt / result.record_step))
    index = np.arange(0, result.t.size, stride)
    z = np.asarray(result.z)[index]
    zd = np.asarray(result.z_dot)[index]
    r = float(result.z_ref[-1])
    dz = np.concatenate([[0.0], np.diff(z)])
    dzd = np.concatenate([[0.0], np.diff(zd)])
    x_real = np.column_stack([dz, dzd, z])
    x = np.column_stack([dz, dzd, z - r])
    v = np.einsum("ki,ij,kj->k", x, P, x)
    expected = -np.einsum("ki,ij,kj->k", x, Q, x)[:-1]
    h = design.hessian
    free = design.Rs_bar[None, :] * r - x_real @ design.F.T  # (K, Np)
    du = np.linalg.solve(h, design.Phi.T @ free.T).T
    err = free - du @ design.Phi.T
    value = np.sum(err * err, axis=1) + design.r_w * np.sum(du * du, axis=1)
    return {
        "k": np.arange(index.size),
        "t": result.t[index],
        "x": x,
        "V": v,
        "dV": np.diff(v),
        "dV_expected": expected,
        "value_function": value,
    }


@dataclass(frozen=True, eq=False)
class MPCStability:
    """Stability evidence of the MPC design (section 3.2, eq. (22)).

    Attributes
    ----------
    design : MPCDesign
    loop : DiscreteLoopStability
        Of A − B·(gain_scale·K_mpc).
    gain_scale : float
    paper_condition_number : float
        Read from ``paper_results/table1.toml``.
    paper_dt : float
        Δt whose Hessian has the paper's condition number with α = 1 (the paper's cost), s.
    conditioning : dict
        :func:`mpc_conditioning_table`.
    closed_loop_zeros : ndarray complex
        Zeros of the reference → z closed loop (A − BK, B K_y, C).
    trajectory : dict or None
        :func:`mpc_lyapunov_trajectory` of the step run (None when not simulated).
    """

    design: MPCDesign
    loop: DiscreteLoopStability
    gain_scale: float
    paper_condition_number: float
    paper_dt: float
    conditioning: dict[str, list[dict[str, Any]]]
    closed_loop_zeros: np.ndarray
    trajectory: dict[str, np.ndarray] | None

    def to_dict(self, include_series: bool = False) -> dict[str, Any]:
        d, loop = self.design, self.loop
        out: dict[str, Any] = {
            "dt": d.dt,
            "Np": d.Np,
            "Nc": d.Nc,
            "r_w": d.r_w,
            "alpha": d.alpha,
            "gain_scale": self.gain_scale,
            "K_mpc": [float(v) for v in d.K_mpc],
            "K_y": float(d.K_y),
            "hessian_condition_number": float(d.condition_number),
            "paper_condition_number": self.paper_condition_number,
            "paper_dt": self.paper_dt,
            "condition_number_ratio_to_paper": float(
                d.condition_number / self.paper_condition_number
            ),
            "closed_loop_eigenvalues": _pairs(loop.eigenvalues),
            "closed_loop_zeros": _pairs(self.closed_loop_zeros),
            "spectral_radius": loop.spectral_radius,
            "stable": loop.stable,
            "lyapunov_Q": loop.Q.tolist(),
            "lyapunov_P": loop.P.tolist(),
            "lyapunov_min_eigenvalue": loop.lyapunov_min_eigenvalue,
            "lyapunov_positive_definite": loop.positive_definite,
            "lyapunov_residual": loop.lyapunov_residual,
            "conditioning": self.conditioning,
            "eq22_note": (
                "Eq. (22) is the receding-horizon argument of the paper's refs [16, 17]: the "
                "optimal cost is a Lyapunov function only with a terminal constraint (x(k+Np) "
                "= 0 or a terminal set and cost), which the paper does not state. Stability is "
                "shown here instead by the eigenvalues of A - B K_mpc and by V = x'Px with P "
                "from the discrete Lyapunov equation."
            ),
        }
        traj = self.trajectory
        if traj is not None:
            scale = max(1.0, float(np.max(np.abs(traj["V"]))))
            out["lyapunov_trajectory_monotone"] = bool(np.all(traj["dV"] <= 1e-12 * scale))
            out["lyapunov_trajectory_max_error"] = float(
                np.max(np.abs(traj["dV"] - traj["dV_expected"])) if traj["dV"].size else 0.0
            )
            jv = traj["value_function"]
            out["value_function_monotone"] = bool(
                np.all(np.diff(jv) <= 1e-12 * max(1.0, float(np.max(jv))))
            )
            if include_series:
                out["series"] = {
                    "k": traj["k"].tolist(),
                    "V": traj["V"].tolist(),
                    "value_function": jv.tolist(),
                }
        radius = loop.spectral_radius
        out["verdict"] = (
            f"MPC unconstrained closed loop {'stable' if loop.stable else 'UNSTABLE'}: "
            f"spectral radius {radius:.4f}; P "
            f"{'> 0' if loop.positive_definite else 'not positive definite'} "
            f"(min eigenvalue {loop.lyapunov_min_eigenvalue:.4g}); Hessian condition number "
            f"{d.condition_number:.3g} at dt = {d.dt:g} s against the paper's "
            f"{self.paper_condition_number:.3g} (reached at dt = {self.paper_dt:.4g} s)."
        )
        return out


def _mpc_step_run(config: Config, controller: Any) -> SimulationResult:
    """The 1 m climb of the step scenario under the MPC, recorded at its sample times.

    The plant step is the configured one shrunk, if needed, to divide the MPC sample time
    (``dt = "paper"`` gives Δt ≈ 0.0483 s, no multiple of 1 ms); the duration is the scenario's
    rounded up to whole samples.
    """
    spec = get_scenario("step")
    dt = controller.sample_time
    per_sample = max(1, round(dt / config.simulation["plant_step"]))
    samples = math.ceil(spec.duration / dt - 1e-9)
    return simulate(
        controller,
        spec.reference,
        samples * dt,
        plant=HoverPlant(config.vehicle),
        plant_step=dt / per_sample,
        record_step=dt,
        saturate=config.simulation["saturate"],
        divergence_bound=config.simulation["divergence_bound"],
        scenario="step",
    )


def mpc_stability(
    config: Config | None = None,
    *,
    gain_scale: float = 1.0,
    K: np.ndarray | None = None,
    Q: np.ndarray | None = None,
    simulate_step: bool = True,
) -> MPCStability:
    """Eigenvalues, spectral radius, Lyapunov matrix, conditioning and V(k) of the MPC.

    Parameters
    ----------
    config : Config, optional
        Vehicle and MPC settings (defaults: the paper's Table 1, Δt = 0.05 s).
    gain_scale : float
        Multiplies K_mpc in the closed loop A − B·(gain_scale·K_mpc) (1 = the design); a
        destabilization test uses it.
    K : ndarray (3,), optional
        An arbitrary state gain replacing K_mpc.
    Q : ndarray (3, 3), optional
        Lyapunov weight (default identity).
    simulate_step : bool
        Run the step scenario and evaluate V(k) along it (only at gain_scale 1, K None and a
        stable closed loop).

    Returns
    -------
    MPCStability
    """
    config = config if config is not None else load_config(None)
    controller = config.make_controller("mpc")
    design = controller.design
    gain = np.asarray(design.K_mpc if K is None else K, dtype=float) * gain_scale
    loop = discrete_closed_loop_stability(design.A, design.B, gain, Q)
    system = control.ss(loop.closed_loop_matrix, design.B * design.K_y, design.C, 0.0, design.dt)
    zeros = np.asarray(system.zeros(), dtype=complex)
    paper = paper_condition_number()
    # the paper's number is for its unweighted cost (alpha = 1, section 4)
    paper_dt = dt_for_condition_number(config.vehicle, paper, design.Np, design.Nc, design.r_w)
    conditioning = mpc_conditioning_table(
        config.vehicle, design.Np, design.Nc, design.r_w, design.dt
    )
    trajectory = None
    if simulate_step and K is None and gain_scale == 1.0 and loop.stable:
        result = _mpc_step_run(config, controller)
        trajectory = mpc_lyapunov_trajectory(result, design, loop.P, loop.Q)
    return MPCStability(
        design=design,
        loop=loop,
        gain_scale=float(gain_scale),
        paper_condition_number=paper,
        paper_dt=paper_dt,
        conditioning=conditioning,
        closed_loop_zeros=zeros,
        trajectory=trajectory,
    )


# --------------------------------------------------------------------------- SMC
def boundary_layer_loop(
    params: QuadParams, Ka: float, Kb: float, c: float, boundary_layer: float
) -> control.TransferFunction:
    """Loop transfer of the sat law of eq. (21) inside its boundary layer |s| < φ.

    There sat(s/φ) = s/φ, so ṡ = −λ s with λ = Kb + Ka/φ, and at hover the law is the PD
    δU1 = m((λ + c) ė + λ c e); with G = 1/(m s²) the loop is
    L(s) = ((λ + c) s + λ c)/s² and the closed loop (s + c)(s + λ): poles −c and −λ.

    Parameters
    ----------
    params : QuadParams
    Ka : float
        Switching gain, m/s².
    Kb, c : float
        1/s.
    boundary_layer : float
        φ, m/s.

    Returns
    -------
    control.TransferFunction
    """
    lam = Kb + Ka / boundary_layer
    controller = control.tf([params.m * (lam + c), params.m * lam * c], [1.0])
    return control.tf(controller * altitude_plant(params))


@dataclass(frozen=True, eq=False)
class SMCStability:
    """Stability evidence of the SMC (eqs (21), (23)-(25)).

    Attributes
    ----------
    Ka, Kb, c, boundary_layer : float
        m/s², 1/s, 1/s, m/s.
    switching : str
    sliding_pole : float
        −c, 1/s.
    s0 : float
        Initial value of the surface in the step run, m/s.
    reaching_time_bound : float
        ln(1 + Kb|s0|/Ka)/Kb, s.
    reaching_time_measured : float or None
        First time s crosses 0 in the simulated step run, s (None if it never does).
    controller_step : float
        s.
    t, s, V : ndarray
        Time (s), surface (m/s) and V = s²/2 (m²/s²) of the run.
    decrease_ratio : ndarray
        −(d|s|/dt)/Ka over each record step before reaching; V̇ ≤ −Ka|s| ⟺ ratio ≥ 1.
    V_comparison : ndarray
        ½ σ(t)² of the continuous comparison solution σ̇ = −Kb σ − Ka, σ(0) = |s0|
        (σ = (|s0| + Ka/Kb) e^(−Kb t) − Ka/Kb, zero after the bound), m²/s².
    layer_lambda : float
        Kb + Ka/φ, 1/s.
    layer_margins : LoopMargins
        Of :func:`boundary_layer_loop`.
    """

    Ka: float
    Kb: float
    c: float
    boundary_layer: float
    switching: str
    sliding_pole: float
    s0: float
    reaching_time_bound: float
    reaching_time_measured: float | None
    controller_step: float
    t: np.ndarray
    s: np.ndarray
    V: np.ndarray
    decrease_ratio: np.ndarray
    V_comparison: np.ndarray
    layer_lambda: float
    layer_margins: LoopMargins

    @property
    def lyapunov_decrease_min_ratio(self) -> float | None:
        return float(np.min(self.decrease_ratio)) if self.decrease_ratio.size else None

    @property
    def lyapunov_decrease_holds(self) -> bool:
        """V̇ ≤ −Ka|s| until reaching, within 1 % (the sample-and-hold integration)."""
        ratio = self.lyapunov_decrease_min_ratio
        return ratio is not None and ratio >= 0.99

    def to_dict(self, include_series: bool = False) -> dict[str, Any]:
        layer = self.layer_margins.to_dict()
        out: dict[str, Any] = {
            "Ka": self.Ka,
            "Kb": self.Kb,
            "c": self.c,
            "switching": self.switching,
            "boundary_layer": self.boundary_layer,
            "sliding_pole": self.sliding_pole,
            "s0": self.s0,
            "reaching_time_bound": self.reaching_time_bound,
            "reaching_time_measured": self.reaching_time_measured,
            "reaching_time_difference": None
            if self.reaching_time_measured is None
            else self.reaching_time_measured - self.reaching_time_bound,
            "controller_step": self.controller_step,
            "lyapunov_decrease_holds": self.lyapunov_decrease_holds,
            "lyapunov_decrease_min_ratio": self.lyapunov_decrease_min_ratio,
            "eq25_erratum": (
                "Eq. (25) writes V' <= -eta^2 |s|^2; the usual reaching condition (and what "
                "the law of eq. (21) gives, with eta = Ka) is V' <= -eta |s|, which is what "
                "yields finite-time reaching."
            ),
            "boundary_layer_lambda": self.layer_lambda,
            "boundary_layer_poles": layer["closed_loop_poles"],
            "boundary_layer_margins": layer,
        }
        if include_series:
            out["series"] = {"t": self.t.tolist(), "V": self.V.tolist()}
        measured = self.reaching_time_measured
        out["verdict"] = (
            f"SMC: sliding pole {self.sliding_pole:g} 1/s; reaching-time bound "
            f"{self.reaching_time_bound:.4f} s, measured "
            + ("never" if measured is None else f"{measured:.4f} s")
            + "; V' <= -Ka|s| until reaching "
            + ("holds" if self.lyapunov_decrease_holds else "FAILS")
            + f"; boundary-layer loop poles -c = {-self.c:g} and -(Kb + Ka/phi) = "
            f"{-self.layer_lambda:g}."
        )
        return out


def _comparison(t: np.ndarray, s0: float, Ka: float, Kb: float) -> np.ndarray:
    """|s(t)| of ṡ = −Kb s − Ka sgn(s) from |s0| (zero after reaching), m/s."""
    if Kb == 0.0:
        sigma = abs(s0) - Ka * t
    else:
        sigma = (abs(s0) + Ka / Kb) * np.exp(-Kb * t) - Ka / Kb
    return np.maximum(sigma, 0.0)


def _first_zero_crossing(s: np.ndarray) -> int | None:
    """Index k of the first sample with s(k) = 0 or a sign change between k−1 and k."""
    sign0 = np.sign(s[0])
    if sign0 == 0.0:
        return 0
    hits = np.flatnonzero(np.sign(s) != sign0)
    return int(hits[0]) if hits.size else None


def smc_stability(config: Config | None = None, duration: float = 2.0) -> SMCStability:
    """Reaching-time bound against a simulated step, V = s²/2 along it, and the boundary-layer
    loop (eqs (21), (23)-(25)).

    Parameters
    ----------
    config : Config, optional
        Vehicle and SMC settings (default: Table 1, the paper's sgn law).
    duration : float
        Length of the simulated 1 m climb, s (2 s covers the reaching phase).

    Returns
    -------
    SMCStability
    """
    config = config if config is not None else load_config(None)
    law = config.make_controller("smc")
    spec = get_scenario("step")
    result = simulate(
        law,
        spec.reference,
        duration,
        plant=HoverPlant(config.vehicle),
        plant_step=config.simulation["plant_step"],
        saturate=config.simulation["saturate"],
        divergence_bound=config.simulation["divergence_bound"],
        scenario="step",
    )
    t = np.asarray(result.t)
    e = np.asarray(result.z) - result.reference[:, 0]
    e_dot = np.asarray(result.z_dot) - result.reference[:, 1]
    s = e_dot + law.c * e
    s0 = float(s[0])
    bound = reaching_time_bound(s0, law.Ka, law.Kb)
    hit = _first_zero_crossing(s)
    measured: float | None
    if hit is None:
        measured = None
        before = s.size - 1
    elif hit == 0:
        measured = 0.0
        before = 0
    else:
        # linear interpolation between the last sample before and the first after the crossing
        t0, t1, s_0, s_1 = t[hit - 1], t[hit], s[hit - 1], s[hit]
        measured = float(t0 + (t1 - t0) * s_0 / (s_0 - s_1)) if s_1 != s_0 else float(t1)
        before = hit - 1
    magnitude = np.abs(s[: before + 1])
    rate = np.diff(magnitude) / np.diff(t[: before + 1])
    ratio = -rate / law.Ka if law.Ka > 0.0 else np.zeros(0)
    lam = law.Kb + law.Ka / law.boundary_layer
    layer = loop_margins(
        boundary_layer_loop(config.vehicle, law.Ka, law.Kb, law.c, law.boundary_layer)
    )
    return SMCStability(
        Ka=law.Ka,
        Kb=law.Kb,
        c=law.c,
        boundary_layer=law.boundary_layer,
        switching=law.switching,
        sliding_pole=-law.c,
        s0=s0,
        reaching_time_bound=bound,
        reaching_time_measured=measured,
        controller_step=law.sample_time,
        t=t,
        s=s,
        V=0.5 * s * s,
        decrease_ratio=ratio,
        V_comparison=0.5 * _comparison(t, s0, law.Ka, law.Kb) ** 2,
        layer_lambda=lam,
        layer_margins=layer,
    )


# --------------------------------------------------------------------------- summary
def to_jsonable(value: Any) -> Any:
    """Recursively convert numpy scalars/arrays, tuples and complex numbers ([re, im]) to plain
    JSON data; a non-finite float becomes None."""
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, complex | np.complexfloating):
        return [to_jsonable(float(value.real)), to_jsonable(float(value.imag))]
    if isinstance(value, float | np.floating):
        value = float(value)
        return value if math.isfinite(value) else None
    return value


@dataclass(frozen=True, eq=False)
class StabilityAnalyses:
    """The computed objects behind :func:`stability_summary` (for the figures).

    Attributes
    ----------
    config : Config
    open_loop : dict
    pid : PIDStability
    mpc : MPCStability
    smc : SMCStability
    """

    config: Config
    open_loop: dict[str, Any]
    pid: PIDStability
    mpc: MPCStability
    smc: SMCStability


def stability_analyses(config: Config | None = None) -> StabilityAnalyses:
    """Run every stability computation for ``config`` (default: the paper's set-up).

    Parameters
    ----------
    config : Config, optional

    Returns
    -------
    StabilityAnalyses
    """
    config = config if config is not None else load_config(None)
    pid = config.make_controller("pid")
    return StabilityAnalyses(
        config=config,
        open_loop=open_loop_stability(config.vehicle),
        pid=pid_stability(config.vehicle, pid.Kp, pid.Ki, pid.Kd),
        mpc=mpc_stability(config),
        smc=smc_stability(config),
    )


def stability_summary(
    config: Config | None = None,
    include_series: bool = False,
    analyses: StabilityAnalyses | None = None,
) -> dict:
    """All the stability evidence as plain, strict-JSON data.

    Parameters
    ----------
    config : Config, optional
        Default :func:`quadanalysis.config.load_config` (None): the paper's set-up.
    include_series : bool
        Add the V(k) (MPC) and V(t) (SMC) series for plotting.
    analyses : StabilityAnalyses, optional
        Reuse computed analyses (then ``config`` is ignored).

    Returns
    -------
    dict
        Sections ``open_loop``, ``pid``, ``mpc``, ``smc`` (keys documented in the issue and
        by the ``to_dict`` methods), each with a ``verdict`` sentence.
    """
    analyses = stability_analyses(config) if analyses is None else analyses
    summary = {
        "vehicle": analyses.config.vehicle_preset,
        "mass_kg": analyses.config.vehicle.m,
        "open_loop": analyses.open_loop,
        "pid": analyses.pid.to_dict(),
        "mpc": analyses.mpc.to_dict(include_series),
        "smc": analyses.smc.to_dict(include_series),
    }
    return to_jsonable(summary)


def _num(value: Any, fmt: str = ".4g") -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float | int):
        return format(value, fmt)
    return str(value)


def _pair_text(pairs: list[list[float]] | None) -> str:
    if not pairs:
        return "-"
    return ", ".join(f"{re:.4g}" if abs(im) < 1e-12 else f"{re:.4g}{im:+.4g}j" for re, im in pairs)


def _range_text(bounds: list | None) -> str:
    """(k_low, k_high) with None as the upper end printed "inf"; "-" when there is none."""
    if bounds is None:
        return "-"
    return f"({_num(bounds[0])}, {'inf' if bounds[1] is None else _num(bounds[1])})"


def _margin(section: dict, key: str) -> str:
    """A margin for the table: "inf" only when its reason says infinite, else "-"."""
    value = section.get(key)
    if value is not None:
        return _num(value)
    return "inf" if str(section.get(reason_key(key), "")).startswith("infinite") else "-"


def format_stability_table(summary: dict) -> str:
    """A readable plain-text table of :func:`stability_summary` (the same numbers, 4 digits).

    Parameters
    ----------
    summary : dict

    Returns
    -------
    str
    """
    ol, pid, mpc, smc = summary["open_loop"], summary["pid"], summary["mpc"], summary["smc"]
    rows: list[tuple[str, str, str]] = [
        ("open loop", "hover poles", _pair_text(ol["poles"])),
        ("open loop", "asymptotically stable", _num(ol["asymptotically_stable"])),
        ("PID", "closed-loop poles", _pair_text(pid["closed_loop_poles"])),
        ("PID", "closed-loop zeros", _pair_text(pid["closed_loop_zeros"])),
        ("PID", "stable", _num(pid["stable"])),
        (
            "PID",
            "stable gain range k",
            _range_text(pid["stable_gain_range"]),
        ),
        ("PID", "gain margin upper [dB]", _margin(pid, "gain_margin_upper_db")),
        ("PID", "gain margin lower [dB]", _margin(pid, "gain_margin_lower_db")),
        ("PID", "phase crossover [rad/s]", _margin(pid, "phase_crossover_rad_s")),
        ("PID", "phase margin [deg]", _margin(pid, "phase_margin_deg")),
        ("PID", "gain crossover [rad/s]", _margin(pid, "gain_crossover_rad_s")),
        ("PID", "disk margin alpha", _margin(pid, "disk_margin")),
        ("PID", "disk phase margin [deg]", _margin(pid, "disk_phase_margin_deg")),
        ("PID", "sensitivity peak Ms", _margin(pid, "sensitivity_peak")),
        ("PID", "Nyquist encirclements", _num(pid["nyquist_encirclements"])),
        ("MPC", "dt [s]", _num(mpc["dt"])),
        ("MPC", "closed-loop eigenvalues", _pair_text(mpc["closed_loop_eigenvalues"])),
        ("MPC", "spectral radius", _num(mpc["spectral_radius"])),
        ("MPC", "Lyapunov min eig(P)", _num(mpc["lyapunov_min_eigenvalue"])),
        ("MPC", "Hessian condition number", _num(mpc["hessian_condition_number"])),
        ("MPC", "paper condition number", _num(mpc["paper_condition_number"])),
        ("MPC", "dt giving the paper's number [s]", _num(mpc["paper_dt"])),
    ]
    if "lyapunov_trajectory_monotone" in mpc:
        rows.append(("MPC", "V(k) decreasing on step", _num(mpc["lyapunov_trajectory_monotone"])))
    for entry in mpc["conditioning"]["over_dt"]:
        rows.append(
            ("MPC", f"cond(H) at dt = {entry['dt']:.4g} s", _num(entry["condition_number"]))
        )
    for entry in mpc["conditioning"]["over_alpha"]:
        rows.append(
            (
                "MPC",
                f"cond(H) at alpha = {entry['alpha']:.4g}",
                f"{_num(entry['condition_number'])} (rho {_num(entry['spectral_radius'])})",
            )
        )
    rows += [
        ("SMC", "sliding pole [1/s]", _num(smc["sliding_pole"])),
        ("SMC", "reaching-time bound [s]", _num(smc["reaching_time_bound"])),
        ("SMC", "reaching time measured [s]", _num(smc["reaching_time_measured"])),
        ("SMC", "V' <= -Ka|s| until reaching", _num(smc["lyapunov_decrease_holds"])),
        ("SMC", "boundary-layer poles", _pair_text(smc["boundary_layer_poles"])),
        (
            "SMC",
            "boundary-layer phase margin [deg]",
            _margin(smc["boundary_layer_margins"], "phase_margin_deg"),
        ),
        (
            "SMC",
            "boundary-layer disk margin",
            _margin(smc["boundary_layer_margins"], "disk_margin"),
        ),
    ]
    width = [max(len(r[i]) for r in rows) for i in range(2)]
    lines = [f"{'part':<{width[0]}}  {'quantity':<{width[1]}}  value"]
    lines.append("-" * (width[0] + width[1] + 10))
    lines += [f"{a:<{width[0]}}  {b:<{width[1]}}  {c}" for a, b, c in rows]
    lines.append("")
    lines += [summary[part]["verdict"] for part in ("open_loop", "pid", "mpc", "smc")]
    return "\n".join(lines)
