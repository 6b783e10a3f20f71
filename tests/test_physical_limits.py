"""Physical limits of a run (quadanalysis.physical_limits): what it asks of fixed-pitch rotors,
checked against hand-built inputs and against the paper-faithful SMC run."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from quadanalysis.model import mixing_matrix
from quadanalysis.params import QuadParams
from quadanalysis.physical_limits import PHYSICAL_LIMIT_KEYS, physical_limits
from quadanalysis.runs import Runner
from quadanalysis.settings import parse_settings


def _run(u: np.ndarray, step: float = 0.01) -> SimpleNamespace:
    t = step * np.arange(len(u))
    return SimpleNamespace(t=t, u=np.asarray(u, dtype=float), params=QuadParams())


def test_times_count_each_held_interval():
    p = QuadParams()
    hover = p.hover_thrust
    # records every 10 ms; the input of record k is held until record k + 1, the last closes
    u1 = [hover, -1.0, -2.0, hover, p.U1_max + 1.0, hover, 30.0]
    u = np.zeros((len(u1), 4))
    u[:, 0] = u1
    limits = physical_limits(_run(u))
    assert set(limits) == set(PHYSICAL_LIMIT_KEYS)
    assert limits["min_u1"] == -2.0 and limits["max_u1"] == p.U1_max + 1.0
    assert limits["time_below_zero"] == pytest.approx(0.02)
    assert limits["time_above_u1_max"] == pytest.approx(0.01)  # 30 N is the closing record
    # level flight (U2 = U3 = U4 = 0): every Ω² is U1/(4b), negative exactly when U1 is
    assert limits["time_negative_rotor_speed_squared"] == pytest.approx(0.02)
    assert limits["min_rotor_speed_squared"] == pytest.approx(-2.0 / (4 * p.b))
    assert limits["duration"] == pytest.approx(0.06)
    assert limits["within_limits"] is False


def test_rotor_speeds_can_go_negative_with_positive_thrust():
    p = QuadParams()
    # a roll command larger than the collective thrust allows: U2 = b(Ω4² − Ω2²)
    squares = np.array([[1.0, -0.5, 1.0, 2.5], [1.0, 1.0, 1.0, 1.0]]) * 1e4
    u = squares @ mixing_matrix(p).T
    u = np.vstack([u, u[-1]])
    limits = physical_limits(_run(u))
    assert limits["time_below_zero"] == 0.0 and limits["time_above_u1_max"] == 0.0
    assert limits["time_negative_rotor_speed_squared"] == pytest.approx(0.01)
    assert limits["min_rotor_speed_squared"] == pytest.approx(-0.5e4)
    assert limits["within_limits"] is False


def test_hover_is_within_limits_and_nan_is_not_counted():
    p = QuadParams()
    u = np.zeros((5, 4))
    u[:, 0] = p.hover_thrust
    u[2] = np.nan  # after a divergence the engine records NaN
    limits = physical_limits(_run(u))
    assert limits["within_limits"] is True
    assert limits["duration"] == pytest.approx(0.03)


def test_paper_faithful_smc_asks_for_negative_thrust():
    """DESIGN.md section 7: the sgn law commands down to about −13.7 N and 8.5 × hover."""
    runner = Runner(parse_settings(""))
    result = runner.run("smc", "step")
    limits = physical_limits(result)
    hover = result.params.hover_thrust
    assert limits["min_u1"] == pytest.approx(-13.7, abs=0.1)
    assert limits["max_u1"] / hover == pytest.approx(8.5, abs=0.1)
    assert limits["time_below_zero"] > 1.0 and not limits["within_limits"]
    # the same law with 0 ≤ U1 ≤ U1_max stays inside by construction
    limited = physical_limits(runner.run("smc", "step", saturate=True))
    assert limited["within_limits"] and limited["min_u1"] >= 0.0
    assert limited["max_u1"] <= result.params.U1_max


def test_u1_max_is_the_vehicles():
    p = replace(QuadParams(), U1_max=8.0) if "U1_max" in QuadParams.__dataclass_fields__ else None
    if p is None:
        pytest.skip("U1_max is derived, not a field")
    u = np.zeros((3, 4))
    u[:, 0] = 9.0
    run = SimpleNamespace(t=np.array([0.0, 0.1, 0.2]), u=u, params=p)
    assert physical_limits(run)["time_above_u1_max"] == pytest.approx(0.2)
