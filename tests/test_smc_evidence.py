"""The SMC's stability evidence (quadanalysis.stability.smc): the exact reaching time and the
Lyapunov bound named as what they are, the reaching check on mismatched plants that holds
inside its bound and fails beyond it, and the margins of the law the figures simulate."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from quadanalysis.params import QuadParams
from quadanalysis.runs import Runner
from quadanalysis.settings import parse_settings
from quadanalysis.simulate import HoverPlant
from quadanalysis.stability.smc import (
    MismatchedHoverPlant,
    exact_reaching_time,
    law_loop,
    lyapunov_reaching_bound,
    smc_stability,
)


@pytest.fixture(scope="module", params=["sgn", "sat"])
def evidence(request):
    return smc_stability(parse_settings(f'[smc]\nswitching = "{request.param}"\n'))


def test_reaching_times_are_what_they_say():
    # ṡ = −Kb s − Ka with s(0) = 4: s(t) = (4 + Ka/Kb) e^(−Kb t) − Ka/Kb, zero at the exact time
    Ka, Kb, s0 = 18.0, 14.0, 4.0
    t = exact_reaching_time(s0, Ka, Kb)
    assert (s0 + Ka / Kb) * math.exp(-Kb * t) - Ka / Kb == pytest.approx(0.0, abs=1e-12)
    # V̇ ≤ −Ka|s| alone means d|s|/dt ≤ −Ka: reached by |s0|/Ka, later than the exact time
    assert lyapunov_reaching_bound(s0, Ka) == pytest.approx(s0 / Ka)
    assert lyapunov_reaching_bound(s0, Ka) > t
    # without the linear term the two coincide
    assert exact_reaching_time(s0, Ka, 0.0) == pytest.approx(lyapunov_reaching_bound(s0, Ka))
    # to a boundary layer φ: the same equation, stopped at |s| = φ
    phi = 0.5
    t_layer = exact_reaching_time(s0, Ka, Kb, phi)
    assert (s0 + Ka / Kb) * math.exp(-Kb * t_layer) - Ka / Kb == pytest.approx(phi, rel=1e-12)


def test_measured_reaching_time_against_exact_and_bound(evidence):
    assert evidence.reaching_time_measured is not None
    # a few 1 ms samples from the exact nominal time, and well inside the Lyapunov bound
    assert abs(evidence.reaching_time_measured - evidence.reaching_time_exact) <= 8e-3
    assert evidence.reaching_time_measured < evidence.reaching_time_lyapunov_bound
    data = evidence.to_dict()
    assert "reaching_time_bound" not in data  # the old name called the exact time a bound
    assert "V'" not in data["eq25_erratum"] and "<=" not in data["eq25_erratum"]


def test_mismatched_plant_is_the_model_it_claims():
    params = QuadParams()
    plant = MismatchedHoverPlant(params, mass_factor=1.3, thrust_factor=0.9, force=2.0)
    u1 = 7.0
    # z̈ = g − β U1/m′ + F/m′ with m′ = 1.3 m
    expected = params.g - 0.9 * u1 / (1.3 * params.m) + 2.0 / (1.3 * params.m)
    assert plant.derivative(0.0, (0.0, 0.0), (u1,))[1] == pytest.approx(expected)
    z, z_dot = plant.step(0.0, (0.1, 0.2), (u1,), 0.01)
    assert z_dot == pytest.approx(0.2 + 0.01 * expected)
    assert z == pytest.approx(0.1 + 0.01 * 0.2 + 0.5 * 0.01**2 * expected)
    # with no mismatch it is the nominal hover plant
    nominal = MismatchedHoverPlant(params, 1.0, 1.0, 0.0)
    assert nominal.derivative(0.0, (0.0, 0.0), (u1,)) == HoverPlant(params).derivative(
        0.0, (0.0, 0.0), (u1,)
    )


def test_mismatch_check_holds_inside_and_fails_beyond(evidence):
    inside = [c for c in evidence.mismatch if c.inside_bound]
    beyond = [c for c in evidence.mismatch if not c.inside_bound]
    assert inside and beyond
    for case in inside:
        # η = k·Ka·w − max|Δ| > 0 and d|s|/dt ≤ −η along the run, as the bound says
        assert case.eta > 0 and case.holds and case.min_ratio >= 0.99
        assert case.reaching_time is not None
        assert case.k == pytest.approx(case.thrust_factor / case.mass_factor)
    for case in beyond:
        # a push larger than Ka can overcome: s settles where −Kb s − Ka + Δ = 0, never at 0
        assert case.eta <= 0 and not case.holds and case.reaching_time is None
    assert evidence.mismatch_check_holds and evidence.mismatch_check_fails_beyond


def test_the_check_fails_for_a_law_weaker_than_it_claims():
    """The check is not true by construction: a law whose switching term delivers a tenth of
    the Ka the bound is computed with violates V̇ ≤ −η|s| on the same plants inside the bound."""
    from quadanalysis.controllers.smc import SMC
    from quadanalysis.stability.smc import MISMATCH_CASES, _mismatch_case

    class WeakSwitching(SMC):
        def switch(self, s):
            return 0.1 * super().switch(s)

    settings = parse_settings("")
    runner = Runner(settings)
    honest = SMC(settings.vehicle)
    weak = WeakSwitching(settings.vehicle)
    for case in MISMATCH_CASES:
        right = _mismatch_case(runner, honest, case, 2.0)
        if not right.inside_bound:
            continue
        wrong = _mismatch_case(runner, weak, case, 2.0)
        assert right.holds
        assert wrong.inside_bound and not wrong.holds


def test_margins_are_those_of_the_simulated_law(evidence):
    params = QuadParams()
    lam = evidence.Kb + (evidence.Ka / evidence.boundary_layer if evidence.switching != "sgn"
                         else 0.0)  # fmt: skip
    assert evidence.law_lambda == pytest.approx(lam)
    # closed loop (s + c)(s + λ): poles −c and −λ of the law actually simulated
    poles = np.sort(np.real(evidence.law_margins.closed_loop_poles))
    assert poles == pytest.approx(np.sort([-evidence.c, -lam]), rel=1e-9)
    loop = law_loop(params, evidence.Ka, evidence.Kb, evidence.c, evidence.switching,
                    evidence.boundary_layer)  # fmt: skip
    closed = control.feedback(loop, 1)
    assert np.sort(np.real(control.poles(closed))) == pytest.approx(np.sort([-evidence.c, -lam]))
    note = evidence.to_dict()["law_margins_note"]
    assert ("relay" in note) is (evidence.switching == "sgn")
