"""PID of eq. (19): the simulated loop against the linear closed loop, options, validation."""

from __future__ import annotations

import control
import numpy as np
import pytest

from quadanalysis.controllers.base import ControllerConfigError
from quadanalysis.controllers.pid import PID
from quadanalysis.params import PRESETS, QuadParams
from quadanalysis.references import Step
from quadanalysis.simulate import simulate
from quadanalysis.table1 import table1_defaults


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_step_matches_linear_closed_loop(preset: str) -> None:
    """z/z_d = (Kp s + Ki)/(m s³ + Kd s² + Kp s + Ki) on the hover model (e = z − z_d)."""
    params = QuadParams.preset(preset)
    pid = PID(params)
    result = simulate(pid, Step(final=-1.0), 10.0)
    closed_loop = control.tf([pid.Kp, pid.Ki], [params.m, pid.Kd, pid.Kp, pid.Ki])
    _, reference_z = control.step_response(-closed_loop, T=result.t)
    # Sample-and-hold at 1 ms and a backward-Euler integral: error of order dt.
    assert np.max(np.abs(result.z - reference_z)) < 2e-3
    # And the same tail: the slow closed-loop pole sets the approach to −1.
    assert abs(result.z[-1] - reference_z[-1]) < 1e-3


def test_defaults_come_from_table1() -> None:
    pid = PID(QuadParams())
    table = table1_defaults("pid")
    assert (pid.Kp, pid.Ki, pid.Kd) == (table["Kp"], table["Ki"], table["Kd"])


def test_law_is_a_thrust_deviation_about_hover() -> None:
    params = QuadParams()
    pid = PID(params, Kp=2.0, Ki=0.0, Kd=3.0)
    pid.reset()
    # e = z − z_d = 0.5 (below the target, z down), ė = 0.2 → U1 = m g + 2·0.5 + 3·0.2
    u1 = pid.altitude_thrust(0.0, 0.5, 0.3, 0.0, 0.0, 0.0, 0.1, 0.0)
    assert u1 == pytest.approx(params.m * params.g + 1.0 + 0.6)


def test_integral_accumulates_backward_euler() -> None:
    pid = PID(QuadParams(), Kp=0.0, Ki=2.0, Kd=0.0, dt=0.01)
    pid.reset()
    hover = pid.params.hover_thrust
    outputs = [
        pid.altitude_thrust(0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0) - hover for _ in range(3)
    ]
    np.testing.assert_allclose(outputs, [0.02, 0.04, 0.06])


def test_derivative_filter_smooths_a_rate_step() -> None:
    params = QuadParams()
    plain = PID(params, Kp=0.0, Ki=0.0, Kd=1.0, dt=0.01)
    filtered = PID(params, Kp=0.0, Ki=0.0, Kd=1.0, dt=0.01, derivative_filter=0.1)
    plain.reset()
    filtered.reset()
    # A constant rate error of 1 after a first sample of 0: the filtered output approaches 1
    # as 1 − (Tf/(Tf+dt))^k.
    plain.altitude_thrust(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    filtered.altitude_thrust(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    hover = params.hover_thrust
    values = [filtered.altitude_thrust(0, 0, 1.0, 0, 0, 0, 0, 0) - hover for _ in range(5)]
    ratio = 0.1 / 0.11
    np.testing.assert_allclose(values, [1 - ratio**k for k in range(1, 6)], rtol=1e-12)
    assert plain.altitude_thrust(0, 0, 1.0, 0, 0, 0, 0, 0) - hover == pytest.approx(1.0)


@pytest.mark.parametrize("mode", ["clamping", "back-calculation"])
def test_anti_windup_cuts_the_overshoot_under_saturation(mode: str) -> None:
    """A 30 m climb saturates the thrust; without protection the integral winds up to a large
    positive value and the altitude overshoots by tens of metres."""
    params = QuadParams()
    reference = Step(final=-30.0)
    plain = simulate(PID(params), reference, 40.0, saturate=True)
    protected = simulate(PID(params, anti_windup=mode), reference, 40.0, saturate=True)
    assert plain.time_at_limit > 1.0  # the limit is really active
    overshoot_plain = np.max(plain.altitude) - 30.0
    overshoot_protected = np.max(protected.altitude) - 30.0
    assert overshoot_plain > 10.0
    assert overshoot_protected < 0.5 * overshoot_plain
    # The wound-up integral term (positive: pushing thrust into the upper limit) is cut.
    assert np.max(protected.signals["integral"]) < 0.2 * np.max(plain.signals["integral"])
    for result in (plain, protected):
        assert np.all(result.u1 >= 0.0) and np.all(result.u1 <= params.U1_max + 1e-12)


def test_clamping_freezes_the_integral_while_pushing_into_the_limit() -> None:
    params = QuadParams()
    pid = PID(params, Kp=100.0, Ki=1.0, Kd=0.0, dt=0.01, anti_windup="clamping")
    pid.reset()
    for _ in range(5):  # e = 1 > 0 with thrust far above U1_max: no integration
        pid.altitude_thrust(0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert pid.signals()["integral"] == 0.0
    pid.altitude_thrust(0.0, 0.001, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # unsaturated: integrates
    assert pid.signals()["integral"] == pytest.approx(1e-5)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"Kp": -1.0}, "Kp"),
        ({"Ki": float("nan")}, "Ki"),
        ({"Kd": -0.1}, "Kd"),
        ({"dt": 0.0}, "dt"),
        ({"derivative_filter": -1.0}, "derivative_filter"),
        ({"anti_windup": "sometimes"}, "anti_windup"),
        ({"thrust_limits": (5.0, 1.0)}, "thrust_limits"),
    ],
)
def test_bad_parameters_name_the_field(kwargs: dict, name: str) -> None:
    with pytest.raises(ControllerConfigError, match=rf"\b{name}="):
        PID(QuadParams(), **kwargs)


@pytest.mark.parametrize("name", ["dmc", "stability", "paper_name", "", None, 3])
def test_table1_defaults_names_what_is_allowed(name):
    with pytest.raises(ValueError, match=r"has no Table 1 entry \(allowed: pid, .*smc"):
        table1_defaults(name)


def test_table1_defaults_are_a_fresh_copy():
    first = table1_defaults("pid")
    first["Kp"] = -1.0
    assert table1_defaults("pid")["Kp"] == PID(QuadParams()).Kp > 0


def test_table1_follows_quadanalysis_paper_results_as_it_changes(tmp_path, monkeypatch):
    # the lookup reads the environment's own mapping: set, emptied and removed through
    # os.environ (as monkeypatch does), each takes effect at the next controller built
    from quadanalysis import table1

    (tmp_path / "table1.toml").write_text("[pid]\nKp = 1.5\nKi = 0.5\nKd = 2.5\n")
    default = table1_defaults("pid")["Kp"]
    monkeypatch.setenv(table1.ENV, str(tmp_path))
    assert table1_defaults("pid")["Kp"] == PID(QuadParams()).Kp == 1.5
    monkeypatch.setenv(table1.ENV, "")  # empty: not set
    assert table1_defaults("pid")["Kp"] == default
    monkeypatch.setenv(table1.ENV, str(tmp_path))
    assert table1_defaults("pid")["Kd"] == 2.5
    monkeypatch.delenv(table1.ENV)
    assert table1_defaults("pid")["Kp"] == default
    assert table1.paper_results_dir() == table1._default_dir()
