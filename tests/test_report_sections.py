"""The curated "Stability evidence" and "Robustness" sections of the report.

The light ``collect`` of the suite's shared report build (conftest.py); every test renders HTML
from a copy of its results.
"""

from __future__ import annotations

import copy
import html as html_module
import re

import pytest
from report_pages import LIGHT_CONFIG, ReportPage, parse_page

from quadanalysis import report
from quadanalysis.config import parse_config
from quadanalysis.report import format_number, prose_math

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
def collected(light_report):
    """``report.collect`` of the light config: the shared build's (conftest.py), copied."""
    results, figures = copy.deepcopy(light_report.collected)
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
        assert upper[1] == "∞" and prose_math(pid["gain_margin_upper_reason"]) in upper[3]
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
    assert _row(tables, "stability-smc", "exact nominal reaching time")[1] == format_number(
        smc["reaching_time_exact"]
    )
    assert _row(tables, "stability-smc", "Lyapunov bound")[1] == format_number(
        smc["reaching_time_lyapunov_bound"]
    )
    assert _row(tables, "stability-smc", "reaching time measured")[1] == format_number(
        smc["reaching_time_measured"]
    )
    # the margins shown are those of the law the figures simulate
    assert "stability-smc-law" in tables.tables
    assert f"Margins of the law the figures simulate ({smc['switching']})" in _text(
        _section(html, "stability"))  # fmt: skip
    mismatch = tables.tables["stability-smc-mismatch"][1:]
    assert len(mismatch) == len(smc["mismatch"]["cases"])
    assert [r[-1] for r in mismatch] == [
        "yes" if c["holds"] else "no" for c in smc["mismatch"]["cases"]]  # fmt: skip
    text = _text(_section(html, "stability"))
    assert "Eq. (22) is" in text and "Erratum:" in text and "Eq. (22): Eq. (22)" not in text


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
    assert [r[0] for r in comparisons] == [c["label"] for c in verdict["comparisons"].values()]
    # the SMC's outcome against each other controller, within the row's tolerance
    for row, item in zip(comparisons, verdict["comparisons"].values(), strict=True):
        for other, outcome in item["outcome"].items():
            assert f"{other.upper()}: {outcome}" in row[-1]
    summary = _text(_section(html, "scorecard"))
    assert "Robustness (section 11)" in summary
    for measure in verdict["smc_beaten_on"]:
        assert verdict["labels"][measure] in summary
    offsets = tables.tables["robustness-offsets"][1:]
    cases = list(rb["coupled"]["cases"])
    assert len(offsets) == len(cases)
    smc = rb["coupled"]["smc"][cases[-1]]
    assert offsets[-1][3].startswith(format_number(1000 * smc["offset_after_recovery"]))
    assert "offset after recovery" in _text(section)


def test_no_raw_dumps(html):
    stability, robustness = _section(html, "stability"), _section(html, "robustness")
    for raw in ("altitude_error", "roll_deg", "lyapunov_P", "lyapunov_Q", "values listed",
                "listed in results.json", "first_failure"):  # fmt: skip
        assert raw not in stability and raw not in robustness, raw
    assert _tables(stability).rows <= 80
    assert _tables(robustness).rows <= 80  # the verdict's rows: one per measure and case
    assert "results.json" in _text(stability) and "results.json" in _text(robustness)


def test_robustness_figures_placed(collected, html):
    section = _section(html, "robustness")
    keys = [k for k in collected[0]["figures"] if k.startswith("robustness-")]
    for key in keys:
        assert f'<figure id="figure-{key}">' in section, key
    stability = _section(html, "stability")
    for key in (k for k in collected[0]["figures"] if k.startswith("stability-")):
        assert stability.count(f'<figure id="figure-{key}">') == 1, key


def test_failed_robustness_shown(collected):
    def fail(results):
        results["robustness"] = None
        results["sections"]["robustness"] = {"status": "failed",
                                             "error": "RuntimeError: boom <b>"}  # fmt: skip

    html = _render(collected, fail)
    section = _section(html, "robustness")
    assert "FAILED: the robustness study" in section
    assert "boom &lt;b&gt;" in section and "<b>" not in section
    assert "no verdict" in _text(_section(html, "scorecard"))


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
    pid_row = _row(tables, "crosscheck-kinematics", "PID, tilt 10°")  # the key is "tilt 10 deg"
    assert pid_row[1] == format_number(entry["paper"]["altitude_loss"])
    assert pid_row[2] == format_number(entry["exact"]["altitude_loss"])


@pytest.fixture(scope="module")
def short_dt_claims():
    """The claims of a study with [mpc] dt = 0.02 (no robustness: the claims that read it
    are then not testable, the others all computed)."""
    from quadanalysis.study import run_study

    study = run_study(
        parse_config(LIGHT_CONFIG + "[mpc]\ndt = 0.02\n[report]\nrobustness = false\n")
    )
    return study.to_dict()["claims"]


def test_explanations_follow_the_config(collected, short_dt_claims):
    default = {c["id"]: c for c in collected[0]["claims"]}
    short = {c["id"]: c for c in short_dt_claims}
    assert collected[0]["stability"]["mpc"]["dt"] == 0.05
    for claim in short.values():
        assert not re.search(r"0\.05\s*s", claim["explanation"]), claim["id"]
        assert not claim["text_errors"], claim["id"]
    for key in ("mpc-condition-number", "mpc-step-small-overshoot", "table1-parameters"):
        assert "0.05 s" in default[key]["explanation"], key
        assert "0.02 s" in short[key]["explanation"], key
    # at Δt = 0.02 s the MPC overshoots: the verdict and its explanation follow the run
    overshoot = short["mpc-step-small-overshoot"]
    assert overshoot["verdict"] == "reproduced"
    assert default["mpc-step-small-overshoot"]["verdict"] == "contradicted"
    from quadanalysis.paper import prose_number

    (measured,) = overshoot["criteria"][0]["values"].values()
    assert measured > 0 and prose_number(measured) in overshoot["explanation"]
    # the rendered report says it too
    results = copy.deepcopy(collected[0])
    results["claims"] = short_dt_claims
    html = report.render_html(results, collected[1])
    claims_text = _text(_section(html, "claims"))
    assert not re.search(r"0\.05\s*s", claims_text.split("Criteria as evaluated")[0])
