"""Golden tests of :func:`quadanalysis.stability.loop_margins`: every :class:`LoopMargins` field
on each loop.

References, independent of the code under test:

- python-control's ``control/tests/margin_test.py`` values, which come from MATLAB (4
  decimals; the file itself compares at atol 1.5e-2);
- closed forms on loops built for them: three gain crossovers at exactly 1, 2 and 3 rad/s;
  a conditionally stable, open-loop unstable loop with finite gain margins on both sides; the
  paper's PID loop (three integrators); an unstable closed loop;
- ``np.roots`` for poles and zeros, the argument principle (N = Z − P) for the Nyquist count,
  ``brentq`` for gain crossovers, and a dense frequency grid for the disk margin and Ms.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import control
import numpy as np
import pytest
from scipy.optimize import brentq

from quadanalysis.stability import LoopMargins, loop_margins

SQ2, SQ3 = math.sqrt(2.0), math.sqrt(3.0)
GRID = np.logspace(-5.0, 5.0, 200_001)


def db(factor: float) -> float:
    return 20.0 * math.log10(factor)


def wrap(angle: float) -> float:
    return (angle + 180.0) % 360.0 - 180.0


def response(num, den, w):
    s = 1j * np.asarray(w, dtype=float)
    return np.polyval(num, s) / np.polyval(den, s)


def closed_form_pm(num, den, w: float) -> float:
    """180° + ∠N(jω) − ∠D(jω), wrapped."""
    return wrap(180.0 + math.degrees(np.angle(response(num, den, w))))


def interval(k_low, k_high, w_low, w_high) -> dict[str, Any]:
    return {"k_low": k_low, "k_high": k_high, "omega_low": w_low, "omega_high": w_high}


# ---------------------------------------------------------------- the loops
s = control.tf("s")
KP, KI, KD, MASS = 8.85, 1.65, 5.06, 0.65  # Table 1, OS4 mass


def _pid_crossover() -> float:
    # |Kd (jω)² + Kp jω + Ki|² = m² ω⁶ with x = ω²: m² x³ − Kd² x² − (Kp² − 2 Kd Ki) x − Ki²
    roots = np.roots([MASS**2, -(KD**2), -(KP**2 - 2 * KD * KI), -(KI**2)])
    return math.sqrt(max(r.real for r in roots if abs(r.imag) < 1e-12))


def _both_sides_crossover() -> float:
    # |N|² = |D|² for N = −s² + 4s + 2, D = s³ + 3s² − 2s: x³ + 12x² − 16x − 4 = 0, x = ω²
    roots = np.roots([1.0, 12.0, -16.0, -4.0])
    return math.sqrt(max(r.real for r in roots if abs(r.imag) < 1e-12))


NMP_K = 9.0 / (3.0 + 4.0 * SQ2)  # Routh: 2(9 − 4√2 k) = 6k
NMP_W = math.sqrt(3.0 * NMP_K)  # the jω roots at that gain: ω² = a0/a2 = 6k/2
BOTH_LOW, BOTH_HIGH = (3.0 - SQ3) / 2.0, (3.0 + SQ3) / 2.0
PID_K = MASS * KI / (KD * KP)  # Routh of m s³ + k(Kd s² + Kp s + Ki)
SS_W = math.sqrt(math.sqrt(420.0) - 14.0)  # ω⁴ + 28 ω² − 224 = 0

CASES: dict[str, dict[str, Any]] = {
    # MATLAB values via python-control's margin_test.py
    "matlab-sys4": {
        "system": (8.75 * (4 * s**2 + 0.4 * s + 1))
        / ((100 * s + 1) * (s**2 + 0.22 * s + 1))
        / (s**2 / 10.0**2 + 2 * 0.04 * s / 10.0 + 1),
        "num": 8.75 * np.array([4.0, 0.4, 1.0]),
        "den": np.polymul(np.polymul([100.0, 1.0], [1.0, 0.22, 1.0]), [0.01, 0.008, 1.0]),
        "golden": True,
        "stable": True,
        "stable_gain_intervals": [interval(0.0, 2.2716, None, 10.0053)],
        "stable_gain_range": (0.0, 2.2716),
        "gain_margin_upper_db": db(2.2716),
        "gain_margin_lower_db": None,
        "gain_margin_upper_crossover_rad_s": 10.0053,
        "gain_margin_lower_crossover_rad_s": None,
        "phase_crossover_rad_s": 10.0053,
        "phase_crossovers_rad_s": [10.0053],
        "gain_margins_db": [db(2.2716)],
        "phase_margin_deg": 97.5941,
        "gain_crossover_rad_s": 0.0850,
        "gain_crossovers_rad_s": [0.0850, 0.9373, 1.0919],
        # the file's 134.7359 is 3.3e-3 from the crossover's exact value (see the brentq test)
        "phase_margins_deg": [97.5941, -157.7844, 134.7326],
        "phase_margin_index": 0,
        "sensitivity_peak": 1.0 / 0.5591,
        "sensitivity_peak_frequency_rad_s": 9.9918,
        "nyquist_encirclements": 0,
        "open_loop_rhp_poles": 0,
        "reasons": {"gain_margin_lower_db"},
    },
    "matlab-third-order": {
        "system": control.tf([1.0], [1.0, 2.0, 3.0, 4.0]),
        "num": np.array([1.0]),
        "den": np.array([1.0, 2.0, 3.0, 4.0]),
        "golden": True,
        "stable": True,
        "stable_gain_intervals": [interval(0.0, 2.0, None, SQ3)],  # Routh: 2·3 = 4 + k
        "stable_gain_range": (0.0, 2.0),
        "gain_margin_upper_db": db(2.0),
        "gain_margin_lower_db": None,
        "gain_margin_upper_crossover_rad_s": SQ3,
        "gain_margin_lower_crossover_rad_s": None,
        "phase_crossover_rad_s": SQ3,
        "phase_crossovers_rad_s": [SQ3],
        "gain_margins_db": [db(2.0)],
        "phase_margin_deg": None,
        "gain_crossover_rad_s": None,
        "gain_crossovers_rad_s": [],
        "phase_margins_deg": [],
        "phase_margin_index": None,
        "sensitivity_peak": 1.0 / 0.4170,
        "sensitivity_peak_frequency_rad_s": 1.6620,
        "nyquist_encirclements": 0,
        "open_loop_rhp_poles": 0,
        "reasons": {"gain_margin_lower_db", "phase_margin_deg"},
    },
    "matlab-state-space-unstable": {
        # C (sI − A)⁻¹ B = (s − 18) / ((s − 5)(s + 2)); closed loop s² − 2s − 28: unstable
        "system": control.ss([[1.0, 4.0], [3.0, 2.0]], [[1.0], [-4.0]], [[1.0, 0.0]], [[0.0]]),
        "num": np.array([1.0, -18.0]),
        "den": np.array([1.0, -3.0, -10.0]),
        "golden": True,
        "stable": False,
        "stable_gain_intervals": [],  # constant term −(10 + 18k) < 0 for every k > 0
        "stable_gain_range": None,
        "gain_margin_upper_db": None,
        "gain_margin_lower_db": None,
        "gain_margin_upper_crossover_rad_s": None,
        "gain_margin_lower_crossover_rad_s": None,
        "phase_crossover_rad_s": None,
        "phase_crossovers_rad_s": [],
        "gain_margins_db": [],
        "phase_margin_deg": 147.0743,
        "gain_crossover_rad_s": 2.5483,
        "gain_crossovers_rad_s": [SS_W],
        "phase_margins_deg": [147.0743],
        "phase_margin_index": 0,
        "nyquist_encirclements": 0,  # Z = 1, P = 1
        "open_loop_rhp_poles": 1,
        "reasons": {
            "gain_margin_upper_db",
            "gain_margin_lower_db",
            "stable_gain_range",
            "disk_margin",
            "sensitivity_peak",
        },
    },  # fmt: skip
    "matlab-nonminimum-phase": {
        "system": 0.01 * (10 - s) / (2 + s) / (1 + s),
        "num": 0.01 * np.array([-1.0, 10.0]),
        "den": np.array([1.0, 3.0, 2.0]),
        "golden": True,
        "stable": True,
        # at ω = 4√2: (10 − jω)/(−30 + 3jω) = −1/3, so L = −1/300
        "stable_gain_intervals": [interval(0.0, 300.0, None, 4.0 * SQ2)],
        "stable_gain_range": (0.0, 300.0),
        "gain_margin_upper_db": db(300.0),
        "gain_margin_lower_db": None,
        "gain_margin_upper_crossover_rad_s": 4.0 * SQ2,
        "gain_margin_lower_crossover_rad_s": None,
        "phase_crossover_rad_s": 4.0 * SQ2,
        "phase_crossovers_rad_s": [4.0 * SQ2],
        "gain_margins_db": [db(300.0)],
        "phase_margin_deg": None,
        "gain_crossover_rad_s": None,
        "gain_crossovers_rad_s": [],
        "phase_margins_deg": [],
        "phase_margin_index": None,
        "sensitivity_peak": 1.0 / 0.9917,
        "sensitivity_peak_frequency_rad_s": 2.3171,
        "nyquist_encirclements": 0,
        "open_loop_rhp_poles": 0,
        "reasons": {"gain_margin_lower_db", "phase_margin_deg"},
    },
    "no-crossover-high-gain": {
        "system": 3 * (10 + s) / (2 + s),
        "num": np.array([3.0, 30.0]),
        "den": np.array([1.0, 2.0]),
        "stable": True,
        "stable_gain_intervals": [interval(0.0, math.inf, None, None)],
        "stable_gain_range": (0.0, math.inf),
        "gain_margin_upper_db": None,
        "gain_margin_lower_db": None,
        "gain_margin_upper_crossover_rad_s": None,
        "gain_margin_lower_crossover_rad_s": None,
        "phase_crossover_rad_s": None,
        "phase_crossovers_rad_s": [],
        "gain_margins_db": [],
        "phase_margin_deg": None,
        "gain_crossover_rad_s": None,
        "gain_crossovers_rad_s": [],
        "phase_margins_deg": [],
        "phase_margin_index": None,
        # |S|² = (ω² + 4) / (16 (ω² + 64)) rises to 1/16 as ω → ∞: Ms = 1/4, not attained
        "sensitivity_peak": 0.25,
        "sensitivity_peak_frequency_rad_s": math.inf,
        "nyquist_encirclements": 0,
        "open_loop_rhp_poles": 0,
        "reasons": {
            "gain_margin_upper_db",
            "gain_margin_lower_db",
            "phase_crossover_rad_s",
            "phase_margin_deg",
        },
    },  # fmt: skip
    # three gain crossovers at exactly 1, 2, 3 rad/s: |D|² − |N|² = (ω² − 1)(ω² − 4)(ω² − 9)
    "three-crossovers": {
        "system": control.tf([-4.0 * SQ2, 6.0], [1.0, 2.0, 9.0, 0.0]),
        "num": np.array([-4.0 * SQ2, 6.0]),
        "den": np.array([1.0, 2.0, 9.0, 0.0]),
        "stable": True,
        "stable_gain_intervals": [interval(0.0, NMP_K, None, NMP_W)],
        "stable_gain_range": (0.0, NMP_K),
        "gain_margin_upper_db": db(NMP_K),
        "gain_margin_lower_db": None,
        "gain_margin_upper_crossover_rad_s": NMP_W,
        "gain_margin_lower_crossover_rad_s": None,
        "phase_crossover_rad_s": NMP_W,
        "phase_crossovers_rad_s": [NMP_W],
        "gain_margins_db": [db(NMP_K)],
        # +32.6° at 1, −10.7° at 2, −70.5° at 3 rad/s: the headline is −10.7°, not −70.5°
        "phase_margin_deg": closed_form_pm([-4.0 * SQ2, 6.0], [1.0, 2.0, 9.0, 0.0], 2.0),
        "gain_crossover_rad_s": 2.0,
        "gain_crossovers_rad_s": [1.0, 2.0, 3.0],
        "phase_margins_deg": [
            closed_form_pm([-4.0 * SQ2, 6.0], [1.0, 2.0, 9.0, 0.0], w) for w in (1.0, 2.0, 3.0)
        ],
        "phase_margin_index": 1,
        "nyquist_encirclements": 0,
        "open_loop_rhp_poles": 0,
        "reasons": {"gain_margin_lower_db"},
    },
    # conditionally stable, open-loop unstable: P = s³ + (3 − k)s² + (4k − 2)s + 2k is stable
    # for (3 − √3)/2 < k < (3 + √3)/2, with jω roots at ω² = 4k − 2 = (√3 ∓ 1)²
    "finite-both-sides": {
        "system": control.tf([-1.0, 4.0, 2.0], [1.0, 3.0, -2.0, 0.0]),
        "num": np.array([-1.0, 4.0, 2.0]),
        "den": np.array([1.0, 3.0, -2.0, 0.0]),
        "stable": True,
        "stable_gain_intervals": [interval(BOTH_LOW, BOTH_HIGH, SQ3 - 1.0, SQ3 + 1.0)],
        "stable_gain_range": (BOTH_LOW, BOTH_HIGH),
        "gain_margin_upper_db": db(BOTH_HIGH),
        "gain_margin_lower_db": db(BOTH_LOW),
        "gain_margin_upper_crossover_rad_s": SQ3 + 1.0,
        "gain_margin_lower_crossover_rad_s": SQ3 - 1.0,
        "phase_crossover_rad_s": SQ3 - 1.0,  # |−3.96 dB| binds before +7.48 dB
        "phase_crossovers_rad_s": [SQ3 - 1.0, SQ3 + 1.0],
        "gain_margins_db": [db(BOTH_LOW), db(BOTH_HIGH)],
        "phase_margin_deg": closed_form_pm(
            [-1.0, 4.0, 2.0], [1.0, 3.0, -2.0, 0.0], _both_sides_crossover()
        ),
        "gain_crossover_rad_s": _both_sides_crossover(),
        "gain_crossovers_rad_s": [_both_sides_crossover()],
        "phase_margins_deg": [
            closed_form_pm([-1.0, 4.0, 2.0], [1.0, 3.0, -2.0, 0.0], _both_sides_crossover())
        ],
        "phase_margin_index": 0,
        "nyquist_encirclements": -1,  # one counter-clockwise encirclement for P = 1
        "open_loop_rhp_poles": 1,
        "reasons": set(),
    },
    # the paper's PID loop: three integrators, conditionally stable, upper margin infinite
    "paper-pid": {
        "system": control.tf([KD, KP, KI], [MASS, 0.0, 0.0, 0.0]),
        "num": np.array([KD, KP, KI]),
        "den": np.array([MASS, 0.0, 0.0, 0.0]),
        "stable": True,
        "stable_gain_intervals": [interval(PID_K, math.inf, math.sqrt(KI / KD), None)],
        "stable_gain_range": (PID_K, math.inf),
        "gain_margin_upper_db": None,
        "gain_margin_lower_db": db(PID_K),
        "gain_margin_upper_crossover_rad_s": None,
        "gain_margin_lower_crossover_rad_s": math.sqrt(KI / KD),
        "phase_crossover_rad_s": math.sqrt(KI / KD),
        "phase_crossovers_rad_s": [math.sqrt(KI / KD)],
        "gain_margins_db": [db(PID_K)],
        "phase_margin_deg": closed_form_pm([KD, KP, KI], [MASS, 0, 0, 0], _pid_crossover()),
        "gain_crossover_rad_s": _pid_crossover(),
        "gain_crossovers_rad_s": [_pid_crossover()],
        "phase_margins_deg": [closed_form_pm([KD, KP, KI], [MASS, 0, 0, 0], _pid_crossover())],
        "phase_margin_index": 0,
        "nyquist_encirclements": None,  # poles on the axis: only Z = N + P is checked
        "open_loop_rhp_poles": 0,
        "reasons": {"gain_margin_upper_db"},
    },
}

#: Fields every case checks through the generic references below.
REFERENCE_FIELDS = {
    "loop", "closed_loop_poles", "closed_loop_zeros", "open_loop_poles", "open_loop_zeros",
    "disk_margin", "disk_margin_frequency_rad_s", "disk_gain_range", "disk_phase_margin_deg",
    "nyquist_closed_loop_rhp_poles",
}  # fmt: skip


@pytest.fixture(scope="module", params=sorted(CASES))
def case(request) -> tuple[dict[str, Any], LoopMargins]:
    spec = CASES[request.param]
    return spec, loop_margins(spec["system"])


def _close(actual, expected, golden: bool, name: str) -> None:
    if expected is None or actual is None:
        assert actual is expected, name
        return
    if isinstance(expected, float) and math.isinf(expected):
        assert actual == expected, name
        return
    if golden and name.endswith("_deg"):
        assert actual == pytest.approx(expected, abs=2e-4), name  # MATLAB, 4 decimals
    elif golden:  # 4 decimals, and MATLAB's own error of about 1e-4
        assert actual == pytest.approx(expected, rel=1.2e-4, abs=1e-4), name
    else:
        assert actual == pytest.approx(expected, rel=1e-9, abs=1e-12), name


def test_every_field_is_covered():
    names = {f.name for f in dataclasses.fields(LoopMargins)}
    for spec in CASES.values():
        covered = set(spec) - {"system", "num", "den", "golden"} | REFERENCE_FIELDS
        covered |= {"sensitivity_peak", "sensitivity_peak_frequency_rad_s"}  # reference too
        assert covered == names


def test_headline_and_listed_margins(case):
    spec, margins = case
    golden = spec.get("golden", False)
    for name in ("stable", "open_loop_rhp_poles", "phase_margin_index"):
        assert getattr(margins, name) == spec[name], name
    for name in (
        "gain_margin_upper_db", "gain_margin_lower_db", "gain_margin_upper_crossover_rad_s",
        "gain_margin_lower_crossover_rad_s", "phase_crossover_rad_s", "phase_margin_deg",
        "gain_crossover_rad_s",
    ):  # fmt: skip
        _close(getattr(margins, name), spec[name], golden, name)
    for name in ("phase_crossovers_rad_s", "gain_margins_db", "gain_crossovers_rad_s",
                 "phase_margins_deg"):  # fmt: skip
        actual, expected = getattr(margins, name), spec[name]
        assert len(actual) == len(expected), name
        for a, e in zip(actual, expected, strict=True):
            _close(a, e, golden, name)
    if spec["phase_margin_index"] is not None:
        assert margins.phase_margins_deg[margins.phase_margin_index] == margins.phase_margin_deg
        least = min(abs(v) for v in margins.phase_margins_deg)
        assert abs(margins.phase_margin_deg) == least
    assert set(margins.reasons) == spec["reasons"]


def test_gain_intervals(case):
    spec, margins = case
    golden = spec.get("golden", False)
    expected = spec["stable_gain_intervals"]
    assert len(margins.stable_gain_intervals) == len(expected)
    for got, want in zip(margins.stable_gain_intervals, expected, strict=True):
        for key in want:
            _close(got[key], want[key], golden, key)
    if spec["stable_gain_range"] is None:
        assert margins.stable_gain_range is None
    else:
        for got, want in zip(margins.stable_gain_range, spec["stable_gain_range"], strict=True):
            _close(got, want, golden, "stable_gain_range")


def test_poles_zeros_and_nyquist_count(case):
    spec, margins = case
    num, den = spec["num"], spec["den"]
    w = np.array([0.1, 1.0, 7.0])
    np.testing.assert_allclose(
        response(margins.loop.num[0][0], margins.loop.den[0][0], w), response(num, den, w),
        rtol=1e-12,
    )  # fmt: skip
    characteristic = np.polyadd(den, num)
    for got, want in (
        (margins.closed_loop_poles, np.roots(characteristic)),
        (margins.closed_loop_zeros, np.roots(num)),
        (margins.open_loop_poles, np.roots(den)),
        (margins.open_loop_zeros, np.roots(num)),
    ):
        np.testing.assert_allclose(np.sort_complex(got), np.sort_complex(want), atol=1e-9)
    unstable = int(np.sum(np.roots(characteristic).real > 0.0))
    rhp = int(np.sum(np.roots(den).real > 1e-12))
    assert margins.nyquist_closed_loop_rhp_poles == unstable
    assert margins.nyquist_encirclements == margins.nyquist_closed_loop_rhp_poles - rhp
    if spec["nyquist_encirclements"] is not None:
        assert margins.nyquist_encirclements == spec["nyquist_encirclements"]


def _grid_with_limits(num, den) -> tuple[np.ndarray, np.ndarray]:
    values = response(num, den, GRID)
    limits = [complex(num[0] / den[0]) if len(num) == len(den) else 0j]
    if np.polyval(den, 0.0) != 0.0:
        limits.append(complex(np.polyval(num, 0.0) / np.polyval(den, 0.0)))
    return np.concatenate([values, limits]), np.concatenate([GRID, [math.inf, 0.0][: len(limits)]])


def test_disk_margin_and_sensitivity_peak(case):
    spec, margins = case
    if not spec["stable"]:
        for name in ("disk_margin", "disk_margin_frequency_rad_s", "disk_gain_range",
                     "disk_phase_margin_deg", "sensitivity_peak",
                     "sensitivity_peak_frequency_rad_s"):  # fmt: skip
            assert getattr(margins, name) is None, name
        return
    values, omega = _grid_with_limits(spec["num"], spec["den"])
    with np.errstate(divide="ignore"):
        alpha = 2.0 * np.abs(1.0 + values) / np.abs(1.0 - values)
    sensitivity = 1.0 / np.abs(1.0 + values)
    # a supremum is at least every sample and, for a smooth peak, barely above the best one
    assert margins.sensitivity_peak >= sensitivity.max() * (1 - 1e-12)
    assert margins.sensitivity_peak == pytest.approx(sensitivity.max(), rel=1e-5)
    assert margins.disk_margin <= alpha.min() * (1 + 1e-12)
    assert margins.disk_margin == pytest.approx(alpha.min(), rel=1e-5)
    w_ms, w_disk = omega[np.argmax(sensitivity)], omega[np.argmin(alpha)]
    for got, want in ((margins.sensitivity_peak_frequency_rad_s, w_ms),
                      (margins.disk_margin_frequency_rad_s, w_disk)):  # fmt: skip
        assert got == want if math.isinf(want) else got == pytest.approx(want, rel=1e-3)
    if "sensitivity_peak" in spec:
        _close(margins.sensitivity_peak, spec["sensitivity_peak"], spec.get("golden", False),
               "sensitivity_peak")  # fmt: skip
        want = spec["sensitivity_peak_frequency_rad_s"]
        got = margins.sensitivity_peak_frequency_rad_s
        assert got == want if math.isinf(want) else got == pytest.approx(want, rel=1.2e-4)
    a = margins.disk_margin
    low, high = margins.disk_gain_range
    assert low == pytest.approx((2 - a) / (2 + a), rel=1e-12)
    assert high == (math.inf if a >= 2 else pytest.approx((2 + a) / (2 - a), rel=1e-12))
    phase = 90.0 if a >= 2 else math.degrees(2 * math.atan(a / 2))
    assert margins.disk_phase_margin_deg == pytest.approx(phase, rel=1e-12)


def test_sys4_crossovers_to_full_precision():
    # brentq on |L(jω)| = 1 in brackets around the three crossovers, phases by direct evaluation
    spec = CASES["matlab-sys4"]
    margins = loop_margins(spec["system"])
    num, den = spec["num"], spec["den"]
    for w_got, pm_got, (a, b) in zip(
        margins.gain_crossovers_rad_s, margins.phase_margins_deg,
        [(0.05, 0.2), (0.9, 1.0), (1.05, 1.2)], strict=True,
    ):  # fmt: skip
        w = brentq(lambda x: abs(response(num, den, x)) - 1.0, a, b, xtol=1e-14)
        assert w_got == pytest.approx(w, rel=1e-10)
        assert pm_got == pytest.approx(closed_form_pm(num, den, w), abs=1e-8)
    # the bug this replaces: the most negative margin as the headline
    assert margins.phase_margin_deg != min(margins.phase_margins_deg)
    assert margins.phase_margin_deg == pytest.approx(97.5941, abs=2e-4)


def test_ties_take_the_negative_margin():
    # L = k (s² + 4)/(s (s² + 1)) is imaginary on the axis: −90° of phase below ω = 1 and above
    # ω = 2, +90° in between, so every phase margin is ±90°
    margins = loop_margins(control.tf([0.1, 0.0, 0.4], [1.0, 0.0, 1.0, 0.0]))
    np.testing.assert_allclose(margins.phase_margins_deg, [90.0, 90.0, -90.0], atol=1e-9)
    assert margins.phase_margin_index == 2
    assert margins.phase_margin_deg == pytest.approx(-90.0, abs=1e-9)


def test_to_dict_lists_every_crossover():
    data = loop_margins(CASES["finite-both-sides"]["system"]).to_dict()
    assert data["gain_margins_db"] == pytest.approx([db(BOTH_LOW), db(BOTH_HIGH)], rel=1e-9)
    assert len(data["phase_margins_deg"]) == len(data["gain_crossovers_rad_s"]) == 1
    assert data["gain_margin_lower_db"] == pytest.approx(db(BOTH_LOW), rel=1e-9)


def test_a_pickled_copy_rebuilds_the_same_loop_when_first_read(case):
    """The loop crosses processes as its coefficients (no python-control class in the bytes)
    and is the same transfer function when read again; every other field is unchanged."""
    import pickle

    _spec, margins = case
    data = pickle.dumps(margins)
    assert b"control.xferfcn" not in data and b"control.statesp" not in data
    copy = pickle.loads(data)
    assert "loop" not in copy.__dict__  # not built until read
    for f in dataclasses.fields(LoopMargins):
        if f.name != "loop":
            assert repr(getattr(copy, f.name)) == repr(getattr(margins, f.name)), f.name
    loop = copy.loop
    assert isinstance(loop, control.TransferFunction) and copy.loop is loop
    np.testing.assert_array_equal(loop.num[0][0], margins.loop.num[0][0])
    np.testing.assert_array_equal(loop.den[0][0], margins.loop.den[0][0])
    points = np.array([0.3j, 1.0 + 2.0j, -0.5 + 7.0j])
    np.testing.assert_array_equal(loop(points), margins.loop(points))
    again = pickle.loads(pickle.dumps(copy))  # built again from the rebuilt loop: the same
    np.testing.assert_array_equal(again.loop.den[0][0], margins.loop.den[0][0])
    with pytest.raises(AttributeError, match="no_such_field"):
        _ = copy.no_such_field
