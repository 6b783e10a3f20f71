"""The robustness verdict (quadanalysis.robustness.summary): differences within a stated
tolerance are ties, not wins; the coupled study reports the offset left after recovery."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadanalysis.robustness.summary import (
    ALTITUDE_TOLERANCE,
    OFFSET_WINDOW,
    TOLERANCE_RULES,
    coupled_offsets,
    robustness_verdict,
)


def _summary(rates: dict[str, float]) -> dict:
    stats = {"median": 1.0, "p5": 1.0, "p95": 1.0}
    return {
        name: {"success_rate": rate, "control_total_variation": stats, "peak_thrust": stats,
               "time_at_limit": stats}
        for name, rate in rates.items()
    }  # fmt: skip


def _sweep(values, first: dict[str, float | None]) -> dict:
    table = {"values": values, "unit": "s", "label": "motor lag"}
    for name, value in first.items():
        table[name] = {"first_failure": None if value is None else {"value": value}}
    return table


def _coupled(losses: dict[str, float], offsets: dict[str, float]) -> dict:
    t = np.linspace(0.0, 5.0, 251).tolist()
    out = {"cases": {"level": {}, "tilt 10 deg": {}}}
    for name in losses:
        out[name] = {
            "level": {"tilt_induced_loss": 0.0, "altitude_loss": 0.0, "t": t,
                      "altitude_error": [0.0] * len(t)},
            "tilt 10 deg": {"tilt_induced_loss": losses[name], "altitude_loss": losses[name],
                            "t": t, "altitude_error": [offsets[name]] * len(t)},
        }  # fmt: skip
    return out


def test_rules_are_stated():
    assert set(TOLERANCE_RULES) == {"success_rate", "sweep", "altitude"}
    assert "1 mm" in TOLERANCE_RULES["altitude"] and ALTITUDE_TOLERANCE == 1e-3


def test_differences_within_tolerance_are_ties():
    data = {
        "samples": 200,
        "summary": _summary({"pid": 1.0, "mpc": 0.97, "smc": 1.0}),
        "sweeps": {
            "motor_lag": _sweep([0.0, 0.04, 0.08, 0.12], {"pid": None, "mpc": 0.04, "smc": 0.12})
        },  # fmt: skip
        # the SMC's 0.97 mm against the MPC's 0.69 mm is within 1 mm: a tie, not a defeat
        "coupled": _coupled(
            {"pid": 1.48e-3, "mpc": 0.69e-3, "smc": 0.97e-3},
            {"pid": 0.0, "mpc": 0.0, "smc": -0.9e-3},
        ),  # fmt: skip
    }
    verdict = robustness_verdict(data)
    comps = verdict["comparisons"]
    # 1.96·√(2·0.985·0.015/200) ≈ 0.024 < 0.03: the MPC's rate is lower beyond the tolerance
    rate = comps["success_rate"]
    assert rate["outcome"] == {"pid": "tie", "mpc": "better"}
    assert rate["tolerances"]["mpc"] == pytest.approx(1.96 * math.sqrt(2 * 0.985 * 0.015 / 200))
    loss = comps["coupled tilt 10 deg tilt-induced altitude loss"]
    assert loss["outcome"] == {"pid": "tie", "mpc": "tie"}
    offset = comps["coupled tilt 10 deg offset after recovery"]
    assert offset["values"]["smc"] == pytest.approx(0.9e-3)
    assert offset["outcome"] == {"pid": "tie", "mpc": "tie"}
    # never failing (inf) beats failing at 0.12 s, whatever the grid step; 0.12 against 0.04
    # is two grid steps (0.04 s) apart: a win
    lag = comps["sweep motor_lag reach"]
    assert lag["outcome"] == {"pid": "worse", "mpc": "better"}
    assert lag["tolerance"] == pytest.approx(0.04)
    assert verdict["smc_beaten_on"] == ["sweep motor_lag reach"]
    assert "coupled tilt 10 deg tilt-induced altitude loss" in verdict["smc_ties_on"]
    assert verdict["smc_most_robust"] is False
    assert (
        verdict["labels"]["sweep motor_lag reach"] == "the first failure along the motor-lag sweep"
    )


def test_beyond_tolerance_is_a_win_and_the_verdict_can_hold():
    data = {
        "samples": 200,
        "summary": _summary({"pid": 0.9, "mpc": 0.9, "smc": 1.0}),
        "coupled": _coupled(
            {"pid": 6e-3, "mpc": 3e-3, "smc": 0.5e-3}, {"pid": 0.0, "mpc": 0.0, "smc": 0.0}
        ),  # fmt: skip
    }
    verdict = robustness_verdict(data)
    assert verdict["smc_strictly_best_on"] == [
        "success_rate", "coupled tilt 10 deg tilt-induced altitude loss"]  # fmt: skip
    assert verdict["smc_most_robust"] is True
    # a 1.5 mm offset the others do not keep is beyond the tolerance: now it is beaten
    data["coupled"] = _coupled({"pid": 6e-3, "mpc": 3e-3, "smc": 0.5e-3},
                               {"pid": 0.0, "mpc": 0.0, "smc": -1.5e-3})  # fmt: skip
    verdict = robustness_verdict(data)
    assert verdict["smc_beaten_on"] == ["coupled tilt 10 deg offset after recovery"]
    assert verdict["smc_most_robust"] is False


def test_offset_after_recovery_and_its_drift():
    t = np.linspace(0.0, 20.0, 1001)
    # an offset growing linearly from 0.88 mm to 1.17 mm below the set-point
    error = -(0.88e-3 + (1.17e-3 - 0.88e-3) * t / 20.0)
    coupled = {"cases": {"tilt 30 deg": {}},
               "smc": {"tilt 30 deg": {"t": t.tolist(), "altitude_error": error.tolist()}},
               "pid": {"tilt 30 deg": {"final_error": 2e-4}}}  # fmt: skip
    coupled_offsets(coupled)
    entry = coupled["smc"]["tilt 30 deg"]
    window = t >= 20.0 * (1.0 - OFFSET_WINDOW)
    assert entry["offset_after_recovery"] == pytest.approx(float(np.mean(error[window])))
    # the line through the last 20 % changes by its slope times 4 s
    assert entry["offset_drift"] == pytest.approx(-(0.29e-3) * OFFSET_WINDOW, rel=1e-9)
    # without a series: the final error (z − z_d, down) turned into h − h_d, no drift
    assert coupled["pid"]["tilt 30 deg"]["offset_after_recovery"] == pytest.approx(-2e-4)
    assert coupled["pid"]["tilt 30 deg"]["offset_drift"] is None
