"""Stability evidence of the PID loop (eq. (19) on the hover model): poles, exact margins,
root locus, Bode and Nyquist data."""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from quadanalysis.formatting import format_complex_pairs
from quadanalysis.linear import altitude_plant
from quadanalysis.params import QuadParams
from quadanalysis.runs import Runner
from quadanalysis.stability.loops import (
    DEFAULT_OMEGA,
    LoopMargins,
    RootLocusData,
    _evaluate,
    _num_den,
    _pairs,
    loop_margins,
    root_locus_data,
)

if TYPE_CHECKING:
    import control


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
    import control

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

    def to_dict(self, include_series: bool = False) -> dict[str, Any]:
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
    # the package's one formatter, as the command line prints poles
    return format_complex_pairs(
        [[re, 0.0 if abs(im) < 1e-12 else im] for re, im in _pairs(poles)], 3, style="ascii"
    )


def _bode(num: np.ndarray, den: np.ndarray, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    import control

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
    import control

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


def pid_evidence(runner: Runner, name: str = "pid") -> PIDStability:
    """The registry's PID analyser: :func:`pid_stability` with the gains of ``runner``'s
    settings."""
    law = runner.controller(name)
    return pid_stability(runner.settings.vehicle, law.Kp, law.Ki, law.Kd)
