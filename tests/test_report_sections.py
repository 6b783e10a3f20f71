"""The curated "Stability evidence" and "Robustness" sections of the report.

One light ``collect`` per module (no PDF); every test renders HTML from a copy of its results.
"""

from __future__ import annotations

import copy
import html as html_module
import re

import pytest
from report_pages import EPOCH, LIGHT_CONFIG, ReportPage, fake_git, parse_page

import quadanalysis.provenance as provenance_module
from quadanalysis import report
from quadanalysis.config import parse_config
from quadanalysis.report import format_number

CONTROLLERS = ("pid", "mpc", "smc")


def _section(html: str, name: str) -> str:
    match = re.search(rf'<section id="{name}">(.*?)</section>', html, re.S)
    assert match, name
    return match.group(1)


def _tables(fragment: str) -> ReportPage:
    return parse_page(fragment)


def _row(tables: ReportPage, table_id: str, prefix: str) -> list[str]:
    return next(r for r in tables.tables[table_id] if r and r[0].startswith(prefix))


def _text(fragment: str) -> str:
    return " ".join(re.sub(r"<[^>]+>", " ", fragment).split())


@pytest.fixture(scope="module")
def collected():
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SOURCE_DATE_EPOCH", EPOCH)
        mp.setattr(provenance_module, "_git", fake_git)
        results, figures = report.collect(parse_config(LIGHT_CONFIG))
    assert results["sections"]["stability"]["status"] == "ok", results["sections"]
    assert results["sections"]["robustness"]["status"] == "ok", results["sections"]
    return results, figures


@pytest.fixture(scope="module")
def html(collected):
    results, figures = collected
    return report.render_html(copy.deepcopy(results), figures)


def _render(collected, change) -> str:
    results, figures = copy.deepcopy(collected[0]), collected[1]
    change(results)
    return report.render_html(results, figures)


def test_stability_pid_margins(collected, html):
    pid = collected[0]["stability"]["pid"]
    tables = _tables(_section(html, "stability"))
    assert _row(tables, "stability-pid", "phase margin")[1] == format_number(
        pid["phase_margin_deg"]
    )
    assert format_number(pid["gain_crossover_rad_s"]) in _row(tables, "stability-pid",
                                                              "phase margin")[3]  # fmt: skip
    lower = _row(tables, "stability-pid", "lower gain margin")
    assert lower[1] == format_number(pid["gain_margin_lower_db"])
    assert format_number(pid["gain_margin_lower_crossover_rad_s"]) in lower[3]
    upper = _row(tables, "stability-pid", "upper gain margin")
    if pid["gain_margin_upper_db"] is None:
        assert upper[1] == "∞" and pid["gain_margin_upper_reason"] in upper[3]
    assert _row(tables, "stability-pid", "disk margin")[1] == format_number(pid["disk_margin"])
    assert (
        format_number(pid["stable_gain_range"][0])
        in _row(tables, "stability-pid", "stable gain range")[1]
    )


def test_stability_mpc_and_smc(collected, html):
    mpc = collected[0]["stability"]["mpc"]
    smc = collected[0]["stability"]["smc"]
    tables = _tables(_section(html, "stability"))
    assert _row(tables, "stability-mpc", "spectral radius")[1] == format_number(
        mpc["spectral_radius"]
    )
    hessian = _row(tables, "stability-mpc", "Hessian condition number")
    assert hessian[1] == format_number(mpc["hessian_condition_number"])
    assert format_number(mpc["paper_condition_number"]) in hessian[2]
    assert format_number(mpc["paper_dt"]) in hessian[2]
    over_dt = tables.tables["stability-mpc-over-dt"][1:]
    assert len(over_dt) == len(mpc["conditioning"]["over_dt"])
    for row, entry in zip(over_dt, mpc["conditioning"]["over_dt"], strict=True):
        assert row[0] == format_number(entry["dt"])
        assert row[3] == format_number(entry["condition_number"])
    assert len(tables.tables["stability-mpc-over-alpha"]) == 1 + len(
        mpc["conditioning"]["over_alpha"]
    )
    assert _row(tables, "stability-smc", "reaching-time bound")[1] == format_number(
        smc["reaching_time_bound"]
    )
    assert _row(tables, "stability-smc", "reaching time measured")[1] == format_number(
        smc["reaching_time_measured"]
    )
    assert "stability-smc-layer" in tables.tables
    text = _text(_section(html, "stability"))
    assert "Eq. (22)" in text and "Erratum, eq. (25)" in text


def test_robustness_rates_and_verdict(collected, html):
    rb = collected[0]["robustness"]
    section = _section(html, "robustness")
    tables = _tables(section)
    for controller in CONTROLLERS:
        row = _row(tables, "robustness-rates", controller.upper())
        assert row[2] == format_number(rb["summary"][controller]["success_rate"]), controller
        dist = _row(tables, "robustness-distributions", controller.upper())
        assert dist[1].startswith(format_number(rb["summary"][controller]["settling_time"]
                                                ["median"]))  # fmt: skip
    verdict = rb["verdict"]
    expected = f"SMC is the most robust: {format_number(verdict['smc_most_robust'])}."
    assert expected in _text(section)
    comparisons = tables.tables["robustness-comparisons"][1:]
    assert [r[0] for r in comparisons] == [k.replace("_", " ") for k in verdict["comparisons"]]
    summary = _text(_section(html, "summary"))
    assert f"SMC is the most robust: {format_number(verdict['smc_most_robust'])}" in summary
    for measure in verdict["smc_beaten_on"]:
        assert measure.replace("_", " ") in summary


def test_no_raw_dumps(html):
    stability, robustness = _section(html, "stability"), _section(html, "robustness")
    for raw in ("altitude_error", "roll_deg", "lyapunov_P", "lyapunov_Q", "values listed",
                "listed in results.json", "first_failure"):  # fmt: skip
        assert raw not in stability and raw not in robustness, raw
    assert _tables(stability).rows <= 80
    assert _tables(robustness).rows <= 70
    assert "results.json" in _text(stability) and "results.json" in _text(robustness)


def test_robustness_figures_placed(collected, html):
    section = _section(html, "robustness")
    keys = [k for k in collected[0]["figures"] if k.startswith("robustness-")]
    for key in keys:
        assert f'<figure id="{key}">' in section, key
    stability = _section(html, "stability")
    for key in (k for k in collected[0]["figures"] if k.startswith("stability-")):
        assert stability.count(f'<figure id="{key}">') == 1, key


def test_failed_robustness_shown(collected):
    def fail(results):
        results["robustness"] = None
        results["sections"]["robustness"] = {"status": "failed",
                                             "error": "RuntimeError: boom <b>"}  # fmt: skip

    html = _render(collected, fail)
    section = _section(html, "robustness")
    assert "FAILED: the robustness study" in section
    assert "boom &lt;b&gt;" in section and "<b>" not in section
    assert "no verdict" in _text(_section(html, "summary"))


def test_failed_stability_shown(collected):
    def fail(results):
        results["stability"] = None
        results["sections"]["stability"] = {
            "status": "failed",
            "error": "ZeroDivisionError: division by zero",
        }

    section = _section(_render(collected, fail), "stability")
    assert "FAILED: the stability evidence" in section and "ZeroDivisionError" in section


def test_missing_keys_render(collected):
    def strip(results):
        results["robustness"] = {"verdict": {"ok": True}}
        for key in ("pid", "mpc", "smc"):
            results["stability"][key] = {"verdict": "<i>partial</i>"}

    html = _render(collected, strip)
    assert "&lt;i&gt;partial&lt;/i&gt;" in _section(html, "stability")
    assert "FAILED" not in _section(html, "robustness")


def _fake_crosscheck() -> dict:
    acceleration = {"n_states": 40, "translational_error": 3.8e-15, "translational_scale": 11.8,
                    "angular_error": 2.1e-14, "angular_scale": 85.9, "rotor_inertia": 6e-5,
                    "gyroscopic_max": 10.4, "gyroscopic_relative": 0.12, "omega_r_sign": -1,
                    "spin_consistent_error": 2.8e-14, "paper_sign_error": 20.9}  # fmt: skip
    trajectory = {"name": "three-axis", "duration": 0.5, "attitude_error_exact": 3.4e-12,
                  "attitude_error_paper": 0.0396, "drift": [-0.0206, 0.0189, -0.0336]}  # fmt: skip
    pid = {"climb": 1.0, "duration": 5.0, "initial_attitude": [0.1, -0.1, 0.2],
           "altitude_error_exact": 8.9e-14, "altitude_error_paper": 3.7e-6,
           "final_altitude": 1.053, "peak_rotor_speed": 349.0,
           "rotor_speed_max": 2257.0}  # fmt: skip
    return {"rotorpy_version": "3.0.0", "seed": 0, "conventions": [],
            "vehicles": [{"name": "os4", "layout": "+", "frame_yaw": 0.0,
                          "acceleration": acceleration, "trajectories": [trajectory],
                          "pid": [pid]}]}  # fmt: skip


def test_crosscheck_appendix_shows_the_numbers(collected):
    def with_results(results):
        results["crosscheck"].update(available=True, results=_fake_crosscheck())

    section = _section(_render(collected, with_results), "crosscheck")
    tables = _tables(section)
    rows = tables.tables["crosscheck-os4"]
    assert _row(tables, "crosscheck-os4", "translational")[1] == f"{format_number(3.8e-15)} m/s²"
    assert any(format_number(0.0396) in " ".join(r) for r in rows)
    assert any(format_number(3.7e-6) in " ".join(r) for r in rows)
    assert "RotorPy 3.0.0" in _text(section)
    conventions = collected[0]["crosscheck"]["conventions"]
    assert len(tables.tables["crosscheck-conventions"]) == len(conventions) + 1


def test_crosscheck_appendix_says_how_to_get_it(collected):
    def missing(results):
        results["crosscheck"].update(available=False, results=None, enabled="auto")

    text = _text(_section(_render(collected, missing), "crosscheck"))
    assert "optional extra xval" in text
    assert 'pip install "quadanalysis[xval]"' in html_module.unescape(text)

    def off(results):
        results["crosscheck"].update(results=None, enabled=False)

    assert "switched off" in _text(_section(_render(collected, off), "crosscheck"))


def test_kinematics_comparison_table(collected):
    kinematics = collected[0]["robustness"]["coupled"]["kinematics"]
    tables = _tables(_section(report.render_html(copy.deepcopy(collected[0]), collected[1]),
                              "crosscheck"))  # fmt: skip
    rows = tables.tables["crosscheck-kinematics"][1:]
    controllers = [c for c in collected[0]["controllers"] if c in kinematics]
    assert len(rows) == len(controllers) * len(kinematics["tilts_deg"])
    entry = kinematics["pid"]["tilt 10 deg"]
    pid_row = _row(tables, "crosscheck-kinematics", "PID, tilt 10 deg")
    assert pid_row[1] == format_number(entry["paper"]["altitude_loss"])
    assert pid_row[2] == format_number(entry["exact"]["altitude_loss"])
