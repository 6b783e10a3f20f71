"""Generic loop mathematics: exact margins of rational SISO loops, stabilizing gain ranges,
root-locus data (no controller knowledge here).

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
from typing import TYPE_CHECKING, Any

import numpy as np

from quadanalysis.formatting import reason_key

if TYPE_CHECKING:
    import control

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
    import control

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

    # The loop crosses processes as its coefficients and is built again where it is first
    # read: the report's main process, which reads only the margins, then never imports
    # python-control (about 1 s of its start). control.tf(num, den) gives the same loop.
    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        loop = state.pop("loop", None)
        if loop is not None:
            state["_loop_coefficients"] = (
                np.array(loop.num[0][0], dtype=float),
                np.array(loop.den[0][0], dtype=float),
            )
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)

    def __getattr__(self, name: str) -> Any:
        coefficients = self.__dict__.get("_loop_coefficients") if name == "loop" else None
        if coefficients is None:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        import control

        loop = control.tf(*coefficients)
        object.__setattr__(self, "loop", loop)
        return loop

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
        # imported here: the report's main process imports this module for its types and
        # never refines a margin, and scipy.optimize is 0.4 s of its start-up
        import scipy.optimize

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
    import control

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


def _turning_gains(loop: control.LTI) -> list[np.ndarray]:
    """Gains clustered around each breakaway or break-in point of the root locus of k·L:
    the positive real k_b = −D(s_b)/N(s_b) at the roots s_b of N D′ − N′ D."""
    num, den = _num_den(loop)
    condition = np.polysub(np.polymul(num, np.polyder(den)), np.polymul(np.polyder(num), den))
    if condition.size < 2:
        return []
    offsets = np.logspace(-7.0, -0.5, 120)
    out = []
    for s_b in np.roots(condition):
        value = np.polyval(num, s_b)
        if value == 0.0:
            continue
        k_b = -np.polyval(den, s_b) / value
        if abs(k_b.imag) > 1e-9 * max(1.0, abs(k_b.real)) or not k_b.real > 0.0:
            continue
        k_b = float(k_b.real)
        out.append(k_b * np.concatenate([1.0 - offsets, [1.0], 1.0 + offsets]))
    return out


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
    if gains is None:
        gains = np.logspace(-4.0, 3.0, 1401)
        # where branches meet and turn (breakaway and break-in points) the poles move like
        # √(k − k_b): a log grid steps over the turn, so sample densely around each k_b
        gains = np.concatenate([gains, *(_turning_gains(margins.loop))])
    gains = np.asarray(gains, dtype=float)
    extra = [1.0]
    if margins.stable_gain_range is not None:
        extra += [k for k in margins.stable_gain_range if 0.0 < k < math.inf]
    gains = np.unique(np.concatenate([gains, extra]))
    import control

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
