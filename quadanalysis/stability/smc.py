"""Stability evidence of the SMC (eqs (21), (23)-(25)): reaching time, V = s²/2 along a
simulated step on the nominal plant and on mismatched plants, and the loop margins of the law
the figures simulate.

Reaching. With s = ė + c e the law of eq. (21) gives ṡ = −Kb s − Ka sw(s) on the plant it
was designed for. Two times follow, and they are different things:

* the **exact nominal reaching time** ln(1 + Kb|s0|/Ka)/Kb (the solution of that equation
  with sw = sgn from s0 to 0), and
* the **Lyapunov bound** |s0|/Ka, all that V̇ ≤ −Ka|s| alone guarantees (it ignores the
  −Kb s term).

Mismatch. On a plant with mass m′ = μ m, thrust factor β (U1 acts as β U1) and a vertical
force F (N, down), the same law gives, level and with k = β/μ,

    ṡ = −k Kb s − k Ka sw(s) + Δ(t),   Δ = (1 − k)(g + c ė − z̈_d) + F/m′,

so V = s²/2 has V̇ ≤ −η|s| with η = k·Ka·w − max|Δ| (w = min |sw(s)| outside the boundary
layer: 1 for sgn and sat, tanh(1) for tanh) until reaching. Inside the bound (η > 0) the check
holds; beyond it (η ≤ 0) it must fail, and s does not reach the surface. With exact
cancellation (the nominal plant) the check could not fail; these plants are where it can.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from quadanalysis.linear import altitude_plant
from quadanalysis.params import QuadParams
from quadanalysis.runs import Runner
from quadanalysis.settings import Settings
from quadanalysis.simulate import HoverPlant
from quadanalysis.stability.evidence import runner_for as _runner
from quadanalysis.stability.loops import (
    LoopMargins,
    loop_margins,
)

if TYPE_CHECKING:
    import control

__all__ = [
    "MISMATCH_CASES",
    "MismatchedHoverPlant",
    "SMCStability",
    "boundary_layer_loop",
    "law_loop",
    "lyapunov_reaching_bound",
    "exact_reaching_time",
    "smc_evidence",
    "smc_stability",
]

#: Relative tolerance on the rate checks along a run (the sample-and-hold at 1 ms).
RATE_TOLERANCE = 0.01

#: The mismatched plants of the reaching check: (name, mass factor μ, thrust factor β, force F
#: as a multiple of m·Ka, N, down). The last is beyond the bound by construction (F/m > Ka).
MISMATCH_CASES: tuple[tuple[str, float, float, float], ...] = (
    ("mass +30 %, thrust −10 %, push down 0.25 m·Ka", 1.3, 0.9, 0.25),
    ("mass −30 %, thrust +10 %, push up 0.25 m·Ka", 0.7, 1.1, -0.25),
    ("nominal mass and thrust, push down 1.5 m·Ka", 1.0, 1.0, 1.5),
)


def exact_reaching_time(s0: float, Ka: float, Kb: float, layer: float = 0.0) -> float:
    """Time for ṡ = −Kb s − Ka sgn(s) to bring |s| from |s0| down to ``layer`` (m/s; 0: the
    surface itself), s: ln((|s0| + Ka/Kb)/(layer + Ka/Kb))/Kb, which is ln(1 + Kb|s0|/Ka)/Kb
    for the surface ((|s0| − layer)/Ka for Kb = 0). The exact nominal time of the sgn and sat
    laws (sat is sgn outside its layer), not a bound."""
    distance = max(abs(s0) - layer, 0.0)
    if Kb == 0.0:
        return distance / Ka
    return math.log1p(Kb * distance / (Ka + Kb * layer)) / Kb


def lyapunov_reaching_bound(s0: float, Ka: float, layer: float = 0.0) -> float:
    """(|s0| − layer)/Ka, s: the reaching time V̇ ≤ −Ka|s| guarantees (d|s|/dt ≤ −Ka)."""
    return max(abs(s0) - layer, 0.0) / Ka


class MismatchedHoverPlant(HoverPlant):
    """Eq. (18) for a vehicle the law was not designed for: mass ``mass_factor`` · m, thrust
    ``thrust_factor`` · U1 and a constant vertical force ``force`` (N, positive down)."""

    def __init__(
        self, params: QuadParams, mass_factor: float, thrust_factor: float, force: float
    ) -> None:
        super().__init__(params, mass=mass_factor * params.m)
        self.thrust_factor = thrust_factor
        self.force = force

    def _acceleration(self, u1: float) -> float:
        return self.g + (self.force - self.thrust_factor * u1) / self.mass

    def derivative(self, t: float, x: tuple, u: tuple) -> tuple:
        return x[1], self._acceleration(u[0])

    def step(self, t: float, x: tuple, u: tuple, h: float) -> tuple:
        # the acceleration is constant over a step (input held, force constant): RK4 collapses
        acceleration = self._acceleration(u[0])
        z, z_dot = x
        return z + h * z_dot + (0.5 * h * h) * acceleration, z_dot + h * acceleration

    def describe(self) -> dict[str, Any]:
        return {"plant": "hover (eq. 18), mismatched", "mass": self.mass,
                "thrust_factor": self.thrust_factor, "force": self.force}  # fmt: skip


# --------------------------------------------------------------------------- loops
def law_loop(
    params: QuadParams, Ka: float, Kb: float, c: float, switching: str, boundary_layer: float
) -> control.TransferFunction:
    """The loop transfer of the law of eq. (21) as it is simulated, broken at U1.

    Near s = 0 the law is the PD δU1 = m((λ + c) ė + λ c e) with λ = Kb + Ka/φ for sat and
    tanh (their slope at 0 is 1/φ) and λ = Kb for sgn, whose switching term is a relay with no
    finite gain and is left out (its evidence is the reaching analysis). With G = 1/(m s²):
    L(s) = ((λ + c) s + λ c)/s², closed loop (s + c)(s + λ).
    """
    lam = Kb + (Ka / boundary_layer if switching != "sgn" else 0.0)
    import control

    controller = control.tf([params.m * (lam + c), params.m * lam * c], [1.0])
    return control.tf(controller * altitude_plant(params))


def boundary_layer_loop(
    params: QuadParams, Ka: float, Kb: float, c: float, boundary_layer: float
) -> control.TransferFunction:
    """Loop transfer of the sat law of eq. (21) inside its boundary layer |s| < φ
    (:func:`law_loop` with sat switching): poles −c and −(Kb + Ka/φ)."""
    return law_loop(params, Ka, Kb, c, "sat", boundary_layer)


# --------------------------------------------------------------------------- runs
def _first_reach(s: np.ndarray, layer: float) -> int | None:
    """Index of the first sample at which s has reached the surface: a sign change from s(0)
    (or s = 0) for sgn, |s| ≤ φ for a boundary layer."""
    sign0 = np.sign(s[0])
    if sign0 == 0.0 or abs(s[0]) <= layer:
        return 0
    if layer > 0.0:
        hits = np.flatnonzero(np.abs(s) <= layer)
    else:
        hits = np.flatnonzero(np.sign(s) != sign0)
    return int(hits[0]) if hits.size else None


def _reaching(t: np.ndarray, s: np.ndarray, layer: float) -> tuple[float | None, int]:
    """(reaching time, s; None if never) and the last index before it."""
    hit = _first_reach(s, layer)
    if hit is None:
        return None, s.size - 1
    if hit == 0:
        return 0.0, 0
    t0, t1 = t[hit - 1], t[hit]
    s_0, s_1 = abs(s[hit - 1]) - layer, abs(s[hit]) - layer
    if layer == 0.0:
        s_0, s_1 = s[hit - 1], s[hit]
    measured = float(t0 + (t1 - t0) * s_0 / (s_0 - s_1)) if s_1 != s_0 else float(t1)
    return measured, hit - 1


def _switch_floor(switching: str) -> float:
    """min |sw(s)| outside the boundary layer (|s| ≥ φ): 1 for sgn and sat, tanh(1) for tanh."""
    return math.tanh(1.0) if switching == "tanh" else 1.0


@dataclass(frozen=True)
class MismatchCase:
    """The reaching check on one mismatched plant.

    Attributes
    ----------
    name : str
    mass_factor, thrust_factor : float
        μ and β.
    force : float
        N, positive down.
    k : float
        β/μ.
    delta_max : float
        Largest |Δ(t)| before reaching, m/s².
    eta : float
        k·Ka·w − delta_max, m/s².
    inside_bound : bool
        η > 0.
    reaching_time : float or None
        s.
    min_ratio : float or None
        Smallest −(d|s|/dt)/η before reaching (None when η ≤ 0).
    holds : bool
        s reaches the surface in the run, and (when η > 0) d|s|/dt ≤ −η (within 1 %) until
        then.
    """

    name: str
    mass_factor: float
    thrust_factor: float
    force: float
    k: float
    delta_max: float
    eta: float
    inside_bound: bool
    reaching_time: float | None
    min_ratio: float | None
    holds: bool

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def _surface(result: Any, c: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.asarray(result.t)
    e = np.asarray(result.z) - result.reference[:, 0]
    e_dot = np.asarray(result.z_dot) - result.reference[:, 1]
    return t, e_dot + c * e, e_dot


def _mismatch_case(
    runner: Runner, law: Any, case: tuple[str, float, float, float], duration: float
) -> MismatchCase:
    name, mu, beta, force_factor = case
    vehicle = runner.settings.vehicle
    force = force_factor * vehicle.m * law.Ka
    plant = MismatchedHoverPlant(vehicle, mu, beta, force)
    result = runner.run(law, "step", duration=duration, plant=plant)
    layer = law.boundary_layer if law.switching != "sgn" else 0.0
    t, s, e_dot = _surface(result, law.c)
    reached, before = _reaching(t, s, layer)
    k = beta / mu
    delta = (1.0 - k) * (vehicle.g + law.c * e_dot - result.reference[:, 2]) + force / plant.mass
    delta_max = float(np.max(np.abs(delta[: before + 1])))
    eta = k * law.Ka * _switch_floor(law.switching) - delta_max
    rate = np.diff(np.abs(s[: before + 1])) / np.diff(t[: before + 1])
    min_ratio = float(np.min(-rate / eta)) if eta > 0.0 and rate.size else None
    # beyond the bound (η ≤ 0) nothing is guaranteed: the simulation decides whether s still
    # reaches the surface, so a bound that were merely conservative would show here
    holds = reached is not None and (min_ratio is None or min_ratio >= 1.0 - RATE_TOLERANCE)
    return MismatchCase(name=name, mass_factor=mu, thrust_factor=beta, force=force, k=k,
                        delta_max=delta_max, eta=eta, inside_bound=eta > 0.0,
                        reaching_time=reached, min_ratio=min_ratio, holds=holds)  # fmt: skip


@dataclass(frozen=True, eq=False)
class SMCStability:
    """Stability evidence of the SMC (eqs (21), (23)-(25)).

    Attributes
    ----------
    Ka, Kb, c, boundary_layer : float
        m/s², 1/s, 1/s, m/s.
    switching : str
        The law the figures simulate.
    sliding_pole : float
        −c, 1/s.
    s0 : float
        Initial value of the surface in the step run, m/s.
    reaching_time_exact : float
        ln(1 + Kb|s0|/Ka)/Kb, s: the exact nominal time (to the boundary layer |s| = φ for
        sat and tanh, :func:`exact_reaching_time`).
    reaching_time_lyapunov_bound : float
        |s0|/Ka, s: what V̇ ≤ −Ka|s| guarantees (less φ for a boundary layer).
    reaching_time_measured : float or None
        First time s reaches the surface (its boundary layer) in the simulated step, s.
    controller_step : float
        s.
    t, s, V : ndarray
        Time (s), surface (m/s) and V = s²/2 (m²/s²) of the nominal run.
    decrease_ratio : ndarray
        −(d|s|/dt)/(Ka·w) over each record step before reaching; V̇ ≤ −Ka|s| ⟺ ratio ≥ 1.
    V_comparison : ndarray
        ½ σ(t)² of σ̇ = −Kb σ − Ka, σ(0) = |s0| (zero after the exact time), m²/s².
    mismatch : tuple of MismatchCase
    law_lambda : float
        λ of :func:`law_loop` for the simulated law, 1/s.
    law_margins : LoopMargins
        Margins of :func:`law_loop` for the simulated law.
    layer_lambda : float
        Kb + Ka/φ, 1/s (the boundary-layer law, for comparison).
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
    reaching_time_exact: float
    reaching_time_lyapunov_bound: float
    reaching_time_measured: float | None
    controller_step: float
    t: np.ndarray
    s: np.ndarray
    V: np.ndarray
    decrease_ratio: np.ndarray
    V_comparison: np.ndarray
    law_lambda: float
    law_margins: LoopMargins
    layer_lambda: float
    layer_margins: LoopMargins
    mismatch: tuple[MismatchCase, ...] = field(default=())

    @property
    def lyapunov_decrease_min_ratio(self) -> float | None:
        return float(np.min(self.decrease_ratio)) if self.decrease_ratio.size else None

    @property
    def lyapunov_decrease_holds(self) -> bool:
        """V̇ ≤ −Ka|s| until reaching, within 1 % (the sample-and-hold integration)."""
        ratio = self.lyapunov_decrease_min_ratio
        return ratio is not None and ratio >= 1.0 - RATE_TOLERANCE

    @property
    def mismatch_check_holds(self) -> bool:
        """The check holds on every mismatched plant inside the bound (there is one)."""
        inside = [case for case in self.mismatch if case.inside_bound]
        return bool(inside) and all(case.holds for case in inside)

    @property
    def mismatch_check_fails_beyond(self) -> bool:
        """The check fails on every mismatched plant beyond the bound (there is one)."""
        beyond = [case for case in self.mismatch if not case.inside_bound]
        return bool(beyond) and not any(case.holds for case in beyond)

    def to_dict(self, include_series: bool = False) -> dict[str, Any]:
        layer = self.layer_margins.to_dict()
        law = self.law_margins.to_dict()
        inside = [case.eta for case in self.mismatch if case.inside_bound]
        measured = self.reaching_time_measured
        out: dict[str, Any] = {
            "Ka": self.Ka,
            "Kb": self.Kb,
            "c": self.c,
            "switching": self.switching,
            "boundary_layer": self.boundary_layer,
            "sliding_pole": self.sliding_pole,
            "s0": self.s0,
            "reaching_time_exact": self.reaching_time_exact,
            "reaching_time_lyapunov_bound": self.reaching_time_lyapunov_bound,
            "reaching_time_measured": measured,
            "reaching_time_difference": None
            if measured is None
            else measured - self.reaching_time_exact,
            "controller_step": self.controller_step,
            "lyapunov_decrease_holds": self.lyapunov_decrease_holds,
            "lyapunov_decrease_min_ratio": self.lyapunov_decrease_min_ratio,
            "mismatch": {
                "cases": [case.to_dict() for case in self.mismatch],
                "eta_inside_min": min(inside) if inside else None,
                "rate_tolerance": RATE_TOLERANCE,
            },
            "mismatch_check_holds": self.mismatch_check_holds,
            "mismatch_check_fails_beyond": self.mismatch_check_fails_beyond,
            "eq25_erratum": (
                "Eq. (25) writes V̇ ≤ −η²|s|²; the usual reaching condition (and what the law of "
                "eq. (21) gives, with η = Ka) is V̇ ≤ −η|s|, which is what yields finite-time "
                "reaching."
            ),
            "law_lambda": self.law_lambda,
            "law_poles": law["closed_loop_poles"],
            "law_margins": law,
            "law_margins_note": (
                "margins of the linear part Kb s + c ė of the sgn law; its switching term is a "
                "relay of ±m·Ka with no finite gain, whose evidence is the reaching analysis"
                if self.switching == "sgn"
                else f"margins of the {self.switching} law linearised inside its boundary "
                "layer (slope 1/φ at s = 0)"
            ),
            "boundary_layer_lambda": self.layer_lambda,
            "boundary_layer_poles": layer["closed_loop_poles"],
            "boundary_layer_margins": layer,
        }
        if include_series:
            out["series"] = {"t": self.t.tolist(), "V": self.V.tolist()}
        out["verdict"] = (
            f"SMC ({self.switching}): sliding pole {self.sliding_pole:g} 1/s; reaching time "
            + ("never" if measured is None else f"{measured:.4f} s")
            + f" measured against {self.reaching_time_exact:.4f} s exact (nominal) and the "
            f"Lyapunov bound {self.reaching_time_lyapunov_bound:.4f} s; V̇ ≤ −Ka|s| until "
            "reaching "
            + ("holds" if self.lyapunov_decrease_holds else "FAILS")
            + "; under mismatch V̇ ≤ −η|s| "
            + ("holds inside the bound" if self.mismatch_check_holds else "FAILS inside the bound")
            + (
                " and fails beyond it, as it must."
                if self.mismatch_check_fails_beyond
                else " but does not fail beyond it."
            )  # fmt: skip
        )
        return out


def _comparison(t: np.ndarray, s0: float, Ka: float, Kb: float) -> np.ndarray:
    """|s(t)| of ṡ = −Kb s − Ka sgn(s) from |s0| (zero after reaching), m/s."""
    if Kb == 0.0:
        sigma = abs(s0) - Ka * t
    else:
        sigma = (abs(s0) + Ka / Kb) * np.exp(-Kb * t) - Ka / Kb
    return np.maximum(sigma, 0.0)


def smc_stability(
    config: Settings | None = None, duration: float = 2.0, *, runner: Runner | None = None
) -> SMCStability:
    """Reaching time against its exact value and its Lyapunov bound, V = s²/2 along a
    simulated step on the nominal and on mismatched plants, and the loop margins of the law
    the figures simulate (eqs (21), (23)-(25)).

    Parameters
    ----------
    config : Settings, optional
        Vehicle and SMC settings (default: Table 1, the paper's sgn law).
    duration : float
        Length of the simulated 1 m climbs, s (2 s covers the reaching phase).
    runner : Runner, optional
        Builds the controller and runs the steps (default: a new one for ``config``).

    Returns
    -------
    SMCStability
    """
    runner = _runner(config, runner)
    config = runner.settings
    law = runner.controller("smc")
    result = runner.run(law, "step", duration=duration)
    layer = law.boundary_layer if law.switching != "sgn" else 0.0
    t, s, _e_dot = _surface(result, law.c)
    s0 = float(s[0])
    measured, before = _reaching(t, s, layer)
    magnitude = np.abs(s[: before + 1])
    rate = np.diff(magnitude) / np.diff(t[: before + 1])
    floor = law.Ka * _switch_floor(law.switching)
    ratio = -rate / floor if floor > 0.0 else np.zeros(0)
    vehicle = config.vehicle
    law_tf = law_loop(vehicle, law.Ka, law.Kb, law.c, law.switching, law.boundary_layer)
    law_lambda = law.Kb + (law.Ka / law.boundary_layer if law.switching != "sgn" else 0.0)
    layer_margins = loop_margins(
        boundary_layer_loop(vehicle, law.Ka, law.Kb, law.c, law.boundary_layer)
    )
    law_margins = layer_margins if law.switching != "sgn" else loop_margins(law_tf)
    mismatch = tuple(_mismatch_case(runner, law, case, duration) for case in MISMATCH_CASES)
    return SMCStability(
        Ka=law.Ka,
        Kb=law.Kb,
        c=law.c,
        boundary_layer=law.boundary_layer,
        switching=law.switching,
        sliding_pole=-law.c,
        s0=s0,
        reaching_time_exact=exact_reaching_time(s0, law.Ka, law.Kb, layer),
        reaching_time_lyapunov_bound=lyapunov_reaching_bound(s0, law.Ka, layer),
        reaching_time_measured=measured,
        controller_step=law.sample_time,
        t=t,
        s=s,
        V=0.5 * s * s,
        decrease_ratio=ratio,
        V_comparison=0.5 * _comparison(t, s0, law.Ka, law.Kb) ** 2,
        law_lambda=law_lambda,
        law_margins=law_margins,
        layer_lambda=law.Kb + law.Ka / law.boundary_layer,
        layer_margins=layer_margins,
        mismatch=mismatch,
    )


def smc_evidence(runner: Runner, name: str = "smc") -> SMCStability:
    """The registry's SMC analyser: :func:`smc_stability` on ``runner``'s settings."""
    return smc_stability(runner=runner)
