"""Stability evidence of the SMC (eqs (21), (23)-(25)): reaching time, V = s²/2 along a
simulated step, the boundary-layer loop."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import control
import numpy as np

from quadanalysis.controllers.smc import reaching_time_bound
from quadanalysis.linear import altitude_plant
from quadanalysis.params import QuadParams
from quadanalysis.runs import Runner
from quadanalysis.settings import Settings
from quadanalysis.stability.evidence import runner_for as _runner
from quadanalysis.stability.loops import (
    LoopMargins,
    loop_margins,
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


def smc_stability(
    config: Settings | None = None, duration: float = 2.0, *, runner: Runner | None = None
) -> SMCStability:
    """Reaching-time bound against a simulated step, V = s²/2 along it, and the boundary-layer
    loop (eqs (21), (23)-(25)).

    Parameters
    ----------
    config : Settings, optional
        Vehicle and SMC settings (default: Table 1, the paper's sgn law).
    duration : float
        Length of the simulated 1 m climb, s (2 s covers the reaching phase).
    runner : Runner, optional
        Builds the controller and runs the step (default: a new one for ``config``).

    Returns
    -------
    SMCStability
    """
    runner = _runner(config, runner)
    config = runner.settings
    law = runner.controller("smc")
    result = runner.run(law, "step", duration=duration)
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


def smc_evidence(runner: Runner, name: str = "smc") -> SMCStability:
    """The registry's SMC analyser: :func:`smc_stability` on ``runner``'s settings."""
    return smc_stability(runner=runner)
