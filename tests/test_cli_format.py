"""The command line's text output: every value with its unit, tables aligned at any width."""

from __future__ import annotations

import re

import pytest

from quadanalysis import cli_format
from quadanalysis.controllers.registry import REGISTRY


def _table(text: str, first_header: str) -> tuple[list[str], list[list[str]]]:
    """The header and the cells of the table whose header starts with ``first_header``,
    cut at the header's column positions (so a misaligned cell shows up as a wrong cut)."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.lstrip().startswith(first_header))
    header_line, underline = lines[start], lines[start + 1]
    assert set(underline.strip()) <= {"-", " "}, underline
    # columns begin where the dash runs of the underline begin
    starts = [m.start() for m in re.finditer(r"-+", underline)]
    ends = [m.end() for m in re.finditer(r"-+", underline)]
    body = []
    for line in lines[start + 2 :]:
        if not line.strip() or line.startswith("("):
            break
        cells = []
        for j, (begin, end) in enumerate(zip(starts, ends, strict=True)):
            assert begin == 0 or line[begin - 1 : begin] in ("", " "), (line, begin)
            stop = starts[j + 1] if j + 1 < len(starts) else len(line)
            # a cell never runs past its column's width into the gap before the next one
            assert line[end:stop].strip() == "", (line, j)
            cells.append(line[begin:end].strip())
        body.append(cells)
    header = [header_line[b:e].strip() for b, e in zip(starts, ends, strict=True)]
    return header, body


@pytest.fixture(scope="module")
def stability_summary():
    from quadanalysis.stability import stability_summary

    return stability_summary(None)


def test_stability_table_has_a_unit_on_every_value(stability_summary) -> None:
    text = cli_format.format_stability_table(stability_summary)
    header, rows = _table(text, "part")
    assert header == ["part", "quantity", "value", "unit"]
    by_quantity = {(part, quantity): (value, unit) for part, quantity, value, unit in rows}
    expected_units = {
        ("PID", "phase margin"): "deg",
        ("PID", "gain margin lower"): "dB",
        ("PID", "gain crossover"): "rad/s",
        ("PID", "closed-loop poles"): "1/s",
        ("MPC", "dt"): "s",
        ("MPC", "spectral radius"): "1",
        ("SMC", "reaching-time bound"): "s",
        ("LQR", "phase margin"): "deg",
    }
    for key, unit in expected_units.items():
        assert by_quantity[key][1] == unit, key
    for (part, quantity), (value, unit) in by_quantity.items():
        # only yes/no answers go without a unit
        assert unit or value in ("yes", "no"), (part, quantity, value)
    pid = stability_summary["pid"]
    assert by_quantity[("PID", "phase margin")][0] == cli_format._num(pid["phase_margin_deg"])
    assert by_quantity[("PID", "gain margin upper")][0] == "inf"  # infinite by its reason
    for name in REGISTRY:  # every controller's verdict, the LQR included
        assert stability_summary[name]["verdict"] in text


def test_stability_table_stays_aligned_with_very_long_cells(stability_summary) -> None:
    long = dict(stability_summary)
    long["open_loop"] = dict(long["open_loop"], poles=[[-1.23456789e-300, 9.87654321e300]] * 12)
    text = cli_format.format_stability_table(long)
    header, rows = _table(text, "part")
    assert rows[0][0] == "open loop" and rows[0][3] == "1/s"
    assert rows[0][2].count("j") == 12


def _campaign(criterion: str) -> dict:
    distribution = {"median": 1.5, "p5": 1.0, "p95": 123456.789, "unit": "s"}
    summary = {
        "success_rate": 0.975,
        "diverged_rate": 0.0,
        "within_overshoot_rate": 1.0,
        **{
            key: dict(distribution, unit=unit)
            for key, unit in (
                ("settling_time", "s"),
                ("overshoot_pct", "%"),
                ("rmse", "m"),
                ("peak_thrust", "N"),
                ("time_at_limit", "s"),
                ("control_total_variation", "N"),
            )
        },
    }
    failure = {"first_failure": {"value": -0.000123456, "criterion": criterion}}
    return {
        "samples": 7,
        "seed": 3,
        "summary": {"pid": summary, "smc": dict(summary, success_rate=0.5)},
        "sweeps": {
            "disturbance": {"unit": "N", "pid": failure, "smc": {"first_failure": None}},
            "mass": {
                "unit": "",
                "pid": {
                    "first_failure_below": None,
                    "first_failure_above": failure["first_failure"],
                },
                "smc": None,
                "stability": None,
            },
        },
        "coupled": {
            "cases": ["tilt 10 deg"],
            "pid": {"tilt 10 deg": {"altitude_loss": 0.00148, "tilt_induced_loss": 0.001}},
            "smc": {"tilt 10 deg": {"altitude_loss": 0.000973, "tilt_induced_loss": 0.0}},
        },
        "verdict": {
            "smc_most_robust": False,
            "smc_beaten_on": ["sweep motor_lag reach"],
            "cost": {
                n: {"control_total_variation_median": 6024.19, "time_at_limit_median": 0.076}
                for n in ("pid", "smc")
            },
        },
        "timings": {"coupled": 1.25},
    }


@pytest.mark.parametrize("criterion", ["diverged", " or ".join(["overshoot > 20 %"] * 6)])
def test_campaign_tables_are_aligned_with_units(criterion: str) -> None:
    text = cli_format.format_campaign_table(_campaign(criterion))
    header, rows = _table(text, "metric")
    assert header == ["metric", "unit", "pid", "smc"]
    units = {row[0]: row[1] for row in rows}
    assert units["success_rate"] == "1" and units["overshoot_pct"] == "%"
    assert units["rmse"] == "m" and units["control_total_variation"] == "N"
    cells = {row[0]: row[2:] for row in rows}
    assert cells["success_rate"] == ["0.975", "0.5"]
    # median [p5, p95]: brackets, not a hyphen that would read as a minus sign
    assert cells["settling_time"] == ["1.5 [1, 1.23e5]"] * 2
    header, rows = _table(text, "sweep")
    assert rows[0][:3] == ["disturbance", "N", f"-0.000123 ({criterion})"]
    assert rows[0][3] == "none"
    assert rows[1][0].startswith("mass") and rows[1][1] == "1" and rows[1][3] == "n/a"
    header, rows = _table(text, "case")
    assert rows == [["tilt 10 deg", "mm", "1.48 (1)", "0.973 (0)"]]
    assert "pid 6.02e3 N" in text and "pid 0.076 s" in text and "coupled 1.25 s" in text


def test_the_old_campaign_name_prints_the_same_table() -> None:
    from quadanalysis.robustness import format_campaign

    campaign = _campaign("diverged")
    assert format_campaign(campaign) == cli_format.format_campaign_table(campaign)


def test_every_run_metric_has_a_unit_and_a_meaning() -> None:
    from quadanalysis.run_metrics import result_metrics
    from quadanalysis.runs import Runner
    from quadanalysis.settings import load_settings

    result = Runner(load_settings(None)).run("pid", "trapezoid", duration=3.0)
    metrics = result_metrics(result, "tracking")
    assert set(metrics) == set(cli_format.METRIC_INFO)
    text = cli_format.format_simulation(
        {"controller": "pid", "scenario": "trapezoid", "diverged": False,
         "divergence_time": None, "metrics": metrics}
    )  # fmt: skip
    header, rows = _table(text, "metric")
    assert header == ["metric", "value", "unit", "meaning"]
    for key, value, unit, _ in rows:
        expected = "" if value == "n/a" else cli_format.METRIC_INFO[key][0]
        assert unit == expected, key
    assert {row[0] for row in rows} == set(metrics)


def test_simulation_output_of_a_diverged_run_says_when() -> None:
    text = cli_format.format_simulation(
        {"controller": "pid", "scenario": "step", "diverged": True, "divergence_time": 3.25,
         "metrics": {"rise_time": float("nan")}, "solver_failures": 0}
    )  # fmt: skip
    assert text.splitlines()[0] == "pid on step: DIVERGED at t = 3.25 s"
    assert "rise_time" in text and "n/a" in text


def test_listings_name_every_entry_once() -> None:
    from quadanalysis.params import PRESET_SOURCES, PRESETS
    from quadanalysis.scenarios import SCENARIOS

    _, rows = _table(cli_format.format_controllers(), "name")
    assert [row[0] for row in rows] == [*REGISTRY, "open-loop"]
    for row in rows[:-1]:
        assert row[4] == REGISTRY[row[0]].description and row[2] == f"[{row[0]}]"
    _, rows = _table(cli_format.format_presets(), "preset")
    assert [row[0].split()[0] for row in rows] == list(PRESETS)
    assert set(PRESET_SOURCES) == set(PRESETS)
    for row in rows:
        assert row[2] == PRESET_SOURCES[row[0].split()[0]]
    _, rows = _table(cli_format.format_scenarios(), "name")
    assert [(row[0], row[1]) for row in rows] == [
        (name, f"{spec.duration:g} s") for name, spec in SCENARIOS.items()
    ]
