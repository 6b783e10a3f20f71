"""Tests of quadanalysis.paper: the shipped claims file, the criterion language, verdicts,
the extra metrics and an integration on real runs."""

from __future__ import annotations

import math
import os
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from quadanalysis.config import load_config
from quadanalysis.controllers import CONTROLLER_NAMES
from quadanalysis.metrics import RESPONSE_METRIC_KEYS, step_metrics
from quadanalysis.paper import (
    CLAIM_FIELDS,
    PART_FIELDS,
    VERDICTS,
    corner_error_ratio,
    evaluate_claims,
    evaluate_criterion,
    extra_metrics,
    load_claims,
    oscillation_count,
    parse_criterion,
    prose_number,
    render_text,
    template_context,
    verdict_counts,
)
from quadanalysis.scenarios import SCENARIO_NAMES, get_scenario, result_metrics, run_scenario
from quadanalysis.table1 import load_table1, paper_results_dir

PAPER = Path(os.environ.get("QUADANALYSIS_PAPER", "/work/shared/paper/paper.md"))
EXTRA_KEYS = set(extra_metrics(np.arange(3.0), np.zeros(3), np.ones(3), "step"))


def ev(expression: str, results: dict[str, Any]) -> dict[str, Any]:
    return evaluate_criterion(parse_criterion(expression), results)


def write_claims(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "claims.toml"
    path.write_text(body, encoding="utf-8")
    return path


def claim_toml(
    claim_id: str = "a-claim",
    criteria: str = '["x.y > 1"]',
    *,
    parts: list[dict[str, str]] | None = None,
    **extra: str,
) -> str:
    """One claim in the file's format: ``criteria`` make a single part unless ``parts`` (each
    a dict of TOML values by field) are given."""
    fields = {
        "id": f'"{claim_id}"',
        "quote": '"q"',
        "section": '"5"',
        "figures": "[4]",
        "explanation": '"e"',
    }
    fields.update(extra)
    if parts is None:
        parts = [{"says": '"s"', "criteria": criteria, "how": '"t"', "threshold": '"why"'}]
    text = "[[claim]]\n" + "".join(f"{k} = {v}\n" for k, v in fields.items() if v is not None)
    for part in parts:
        text += "[[claim.part]]\n" + "".join(f"{k} = {v}\n" for k, v in part.items())
    return text


# --------------------------------------------------------------------------------------------
# the shipped claims file
# --------------------------------------------------------------------------------------------

REQUIRED_IDS = {
    "smc-step-no-oscillation",
    "mpc-step-initial-oscillation-then-faster-than-pid",
    "pid-slowest-to-steady-state",
    "mpc-step-small-overshoot",
    "pid-oscillatory-at-direction-changes",
    "mpc-tracking-better-than-pid",
    "mpc-tracking-delay",
    "smc-tracking-minimum-delay",
    "smc-most-robust-step",
    "mpc-condition-number",
    "mpc-well-conditioned",
    "mpc-exponential-weighting-improves-conditioning",
    "closed-loop-stability-mpc-smc",
    "controllers-stabilize-altitude",
    "stability-from-simulation-no-oscillation",
}


def test_a_claims_file_is_read_anew_each_time_and_parsed_once_per_content(tmp_path) -> None:
    path = write_claims(tmp_path, claim_toml("c-1"))
    first = load_claims(path)
    again = load_claims(path)
    assert again == first and again is not first  # a list of its own each time
    again.clear()
    assert [c.id for c in load_claims(path)] == ["c-1"]  # the caller's list, not the cache
    path.write_text(claim_toml("c-2"), encoding="utf-8")  # same path, new content
    assert [c.id for c in load_claims(path)] == ["c-2"]
    path.write_text(claim_toml("c-1", criteria='["x.y >"]'), encoding="utf-8")
    with pytest.raises(ValueError, match="c-1"):  # an invalid file is refused every time
        load_claims(path)
    with pytest.raises(ValueError, match="c-1"):
        load_claims(path)


def test_shipped_claims_load_and_parse() -> None:
    claims = load_claims()
    assert claims == load_claims(paper_results_dir() / "claims.toml")
    ids = [c.id for c in claims]
    assert len(ids) == len(set(ids))
    assert REQUIRED_IDS <= set(ids)
    assert {c.section for c in claims} == {"4", "5"}
    for claim in claims:
        assert claim.parts, claim.id
        assert claim.criteria == tuple(c for p in claim.parts for c in p.criteria)
        assert any(p.testable for p in claim.parts), claim.id
        for criterion in claim.criteria:
            assert parse_criterion(criterion.text).paths == criterion.paths
        for part in claim.parts:
            # every threshold written into a criterion comes with its reason
            if any(c.numbers for c in part.criteria):
                assert part.threshold.strip(), (claim.id, part.says)
        assert all(3 <= f <= 9 for f in claim.figures), claim.id


# Numbers that are references, not values: equation, figure, section and table numbers.
_REFERENCE = re.compile(
    r"(eqs?\. \(\d+\)(?:[–-]\(\d+\))?|\(\d+\)|Figs?\.? \d+(?:[–-]\d+)?|[Ff]igure \d+|1/s"
    r"|section \d+(?:\.\d+)?|sections? \d+(?: and \d+)?|Table \d|6-DOF|12-state|x̃ᵀ|10⁶|"
    r"ΦᵀΦ|0 ≤ U1|U1|s0|Ω²|s²|m²)"
)


def _typed_numbers(template: str) -> list[str]:
    """Digits in a template outside its {{ }} / {% %} placeholders and references."""
    text = re.sub(r"\{\{.*?\}\}|\{%.*?%\}", " ", template, flags=re.S)
    text = _REFERENCE.sub(" ", text)
    return re.findall(r"\d+(?:\.\d+)?", text)


def test_explanations_type_no_numbers() -> None:
    """Every number in an explanation comes from the run (a placeholder), none is typed."""
    for claim in load_claims():
        assert _typed_numbers(claim.explanation) == [], claim.id


@pytest.mark.skipif(not PAPER.exists(), reason="paper text not available")
def test_shipped_quotes_are_verbatim() -> None:
    paper = " ".join(PAPER.read_text(encoding="utf-8").split())
    for claim in load_claims():
        for piece in " ".join(claim.quote.split()).split("..."):
            assert piece.strip() in paper, claim.id


def test_shipped_criteria_read_known_keys() -> None:
    """Every scenario/table1/settings path names something that exists."""
    table1 = load_table1()
    config = load_config(None)
    settings = {name: config.make_controller(name).settings() for name in CONTROLLER_NAMES}
    metric_keys = set(RESPONSE_METRIC_KEYS) | EXTRA_KEYS | {"final_error", "rmse_after_lag"}
    for claim in load_claims():
        for path in (p for c in claim.criteria for p in c.paths):
            parts = path.split(".")
            if parts[0] == "scenarios":
                assert parts[1] in SCENARIO_NAMES and parts[2] in CONTROLLER_NAMES, path
                assert parts[3] in ("metrics", "settings", "diverged", "controller_step"), path
                if parts[3] == "metrics":
                    assert parts[4] in metric_keys, path
                if parts[3] == "settings":
                    assert parts[4] in settings[parts[2]], path
            elif parts[0] == "table1":
                assert parts[2] in table1[parts[1]], path
            elif parts[0] == "scenario_definitions":
                assert parts[1] in SCENARIO_NAMES, path
                spec = get_scenario(parts[1]).to_dict()
                assert parts[2] in spec, path
            else:
                assert parts[0] in ("stability", "robustness", "open_loop"), path


def test_condition_number_claim_reads_the_paper_value() -> None:
    (claim,) = [c for c in load_claims() if c.id == "mpc-condition-number"]
    # DESIGN.md section 5: the paper's 2.04e4 is reached at dt = 0.0483 s for m = 0.65
    out = evaluate_claims({"stability": {"mpc": {"paper_dt": 0.04826}}}, [claim])[0]
    assert [p["result"] for p in out["parts"]] == ["holds", "not testable"]
    assert out["verdict"] == "partly"
    out = evaluate_claims({"stability": {"mpc": {"paper_dt": 0.5}}}, [claim])[0]
    assert out["verdict"] == "contradicted"
    out = evaluate_claims({}, [claim])[0]
    assert out["verdict"] == "not testable"


# --------------------------------------------------------------------------------------------
# the language
# --------------------------------------------------------------------------------------------

R = {
    "a": {"x": 2.0, "y": 3.0, "z": 2.0, "n": -1.5, "flag": True, "off": False, "nan": math.nan},
    "lst": [10.0, 20.0, 30.0],
    "mixed": [1.0, True],
    "empty": [],
    "rows": [{"c": 5.0}, {"c": 1.0}, {"c": 7.0}],
    "designs": [{"c": 5.0, "stable": True}, {"c": 1.0, "stable": False}, {"c": 9.0}],
    "open-loop": {"v": 4},
    "s": "text",
}


@pytest.mark.parametrize(
    ("expression", "status"),
    [
        ("a.x < a.y", "pass"),
        ("a.y < a.x", "fail"),
        ("a.x <= a.z", "pass"),
        ("a.x < a.z", "fail"),
        ("a.y > a.x", "pass"),
        ("a.x > a.y", "fail"),
        ("a.x >= a.z", "pass"),
        ("a.x >= a.y", "fail"),
        ("a.x == 2", "pass"),
        ("a.x == 2.5", "fail"),
        ("a.x != 2.5", "pass"),
        ("a.x != 2", "fail"),
        ("a.n < -1", "pass"),
        ("a.n > -1", "fail"),
        ("1e0 < a.x", "pass"),
        ("0 < a.x < 3", "pass"),
        ("0 < a.y < 3", "fail"),
        ("3 < a.x < 5", "fail"),
        ("abs(a.n) == 1.5", "pass"),
        ("min(a.x, a.y) == 2", "pass"),
        ("max(a.x, a.y, 1) == 3", "pass"),
        ("max(lst.*) == 30", "pass"),
        ("max(lst) == 30", "pass"),
        ("min(lst, a.x) == 2", "pass"),
        ("min(rows.*.c) == 1", "pass"),
        ("max(rows.*.c, a.y) == 7", "pass"),
        ("lst.0 == 10", "pass"),
        ("lst.-1 == 30", "pass"),
        ("rows.1.c == 1", "pass"),
        ("open-loop.v == 4", "pass"),
        ("a.flag == true", "pass"),
        ("a.flag == false", "fail"),
        ("a.off == false", "pass"),
        ("a.flag != a.off", "pass"),
        # relative tolerance: |a - b| <= 5 % of |b|
        ("a.x ~= 2.1 within 5%", "pass"),
        ("a.x ~= 2.2 within 5%", "fail"),
        ("a.x ~= 1.95 within 5%", "pass"),
        ("a.x ~= 1.9 within 5%", "fail"),  # 0.1 > 5 % of 1.9
        ("a.x ~= 2.5 within 20%", "pass"),  # 0.5 <= 0.2 * 2.5 (relative to the right side)
        ("a.x ~= 2.5 within 19%", "fail"),
        # absolute tolerance
        ("a.x ~= 2.5 within 0.5", "pass"),
        ("a.x ~= 2.5 within 0.4", "fail"),
        ("a.x ~= a.z within 0", "pass"),
        # arithmetic, with precedence and parentheses
        ("a.x + 1 > 2.5", "pass"),
        ("a.x + 1 > 3.5", "fail"),
        ("a.x * a.y == 6", "pass"),
        ("a.y - a.x * 2 == -1", "pass"),
        ("(a.y - a.x) * 2 == 2", "pass"),
        ("a.y / a.x == 1.5", "pass"),
        ("abs(a.n - a.x) == 3.5", "pass"),
        ("max(rows.*.c) - min(rows.*.c) == 6", "pass"),
        ("0.5 * a.x <= a.x", "pass"),
        # filtered wildcard: only the elements whose key is true
        ("min(designs.*[stable].c) == 5", "pass"),
        ("max(designs.*[stable].c) == 5", "pass"),
        ("min(designs.*.c) == 1", "pass"),
    ],
)
def test_operators(expression: str, status: str) -> None:
    out = ev(expression, R)
    assert out["status"] == status, out
    assert out["reason"] is None


def test_values_are_reported() -> None:
    out = ev("a.x ~= 2.2 within 5%", R)
    assert out["left"] == 2.0 and out["right"] == 2.2
    assert out["values"] == {"a.x": 2.0}
    assert out["difference"] == pytest.approx(0.2)
    assert out["allowed"] == pytest.approx(0.11)
    assert "(2)" in out["summary"] and "fail" in out["summary"]
    chain = ev("0 < a.x < 3", R)
    assert chain["operands"] == [0.0, 2.0, 3.0]
    star = ev("min(rows.*.c) < a.y", R)
    assert star["values"]["rows.*.c"] == [5.0, 1.0, 7.0]
    assert star["left"] == 1.0


@pytest.mark.parametrize(
    ("expression", "reason_part"),
    [
        ("a.missing > 1", "'a.missing'"),
        ("q.r.s > 1", "'q'"),
        ("lst.3 > 1", "'lst.3'"),
        ("rows.0.d > 1", "'rows.0.d'"),
        ("a.x.deeper > 1", "'a.x.deeper'"),
        ("a.nan > 1", "NaN"),
        ("s > 1", "not a number"),
        ("lst > 1", "not a number"),
        ("abs(lst) > 1", "not a number"),
        ("max(empty) > 1", "no value"),
        ("a > 1", "not a number"),
        ("a.flag > 0", "boolean"),
        ("a.flag == 1", "boolean"),
        ("a.flag > a.off", "boolean"),
        ("max(a.flag, a.x) > 0", "boolean"),
        ("max(mixed.*) > 0", "boolean"),
        ("max(a.*) > 0", "NaN"),
        ("min(s.*) > 0", "not a list"),
        ("a.x / 0 > 1", "division by zero"),
        ("a.x + a.flag > 1", "boolean"),
        ("min(designs.*[none].c) > 0", "no value"),
        ("a.z > null.x", "'null'"),
    ],
)
def test_not_evaluated_never_raises(expression: str, reason_part: str) -> None:
    out = ev(expression, R)
    assert out["status"] == "not evaluated"
    assert reason_part in out["reason"]
    assert "not evaluated" in out["summary"]


@pytest.mark.parametrize(
    "expression",
    [
        "__import__('os')",
        "__import__('os').system('true') == 0",
        "a.__class__ == 1",
        "a.x.__dict__ > 0",
        "_private > 1",
        "os.system('ls') == 0",
        "eval(a) > 1",
        "lambda: 1",
        "a.x == 1; import os",
        "a.x == 'text'",
        "a.x +1 > 2",
        "a.x ** 2 > 2",
        "a.x > 1 and a.y > 1",
        "a.x",
        "1 < 2",
        "true == true",
        "a.x ~= 2",
        "a.x < 2 within 5%",
        "a.x ~= 2 ~= 3 within 1%",
        "a.x ~= 2 within -1%",
        "lst.* > 1",
        "abs(a.x, a.y) > 1",
        "abs(lst.*) > 1",
        "min() > 1",
        "a.x > ",
        "(a.x > 1",
        "a.x * lst.* > 1",
        "a.x > 1 extra",
        "",
    ],
)
def test_unsafe_or_invalid_expressions_are_rejected(expression: str) -> None:
    with pytest.raises(ValueError, match="cannot parse"):
        parse_criterion(expression)


def test_unsafe_expression_is_rejected_at_load(tmp_path: Path) -> None:
    path = write_claims(
        tmp_path, claim_toml("bad-one", criteria="""["x.y > 1", "__import__('os')"]""")
    )
    with pytest.raises(ValueError) as err:
        load_claims(path)
    message = str(err.value)
    assert "'bad-one'" in message and "part[0].criteria[1]" in message and "\n" not in message


# --------------------------------------------------------------------------------------------
# loading and validation
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("body", "claim_id", "field"),
    [
        (claim_toml("c-1", colour='"red"'), "c-1", "colour"),
        (claim_toml("c-1") + claim_toml("c-1"), "c-1", "id"),
        (claim_toml("c-1", criteria='["x.y >"]'), "c-1", "part[0].criteria[0]"),
        (claim_toml("c-1", criteria="[]"), "c-1", "part[0].criteria"),
        (claim_toml("c-1", criteria='"x.y > 1"'), "c-1", "part[0].criteria"),
        (claim_toml("c-1", section='"6"'), "c-1", "section"),
        (claim_toml("c-1", section="5"), "c-1", "section"),
        (claim_toml("c-1", figures="[12]"), "c-1", "figures"),
        (claim_toml("c-1", figures='["4"]'), "c-1", "figures"),
        (claim_toml("c-1", quote='""'), "c-1", "quote"),
        (claim_toml("Not_Kebab"), "Not_Kebab", "id"),
        (claim_toml("c-1", explanation=None), "c-1", "explanation"),
        (claim_toml("c-1", parts=[]), "c-1", "part"),
        # a number in a criterion needs its reason
        (claim_toml("c-1", parts=[{"says": '"s"', "criteria": '["x.y > 1"]', "how": '"t"'}]),
         "c-1", "part[0].threshold"),
        (claim_toml("c-1", parts=[{"says": '"s"', "criteria": '["x.y ~= x.z within 5%"]',
                                   "how": '"t"'}]), "c-1", "part[0].threshold"),
        # a part without criteria must say why it cannot be tested, and nothing else
        (claim_toml("c-1", parts=[{"says": '"s"'}]), "c-1", "part[0].criteria"),
        (claim_toml("c-1", parts=[{"says": '"s"', "untestable": '"u"', "how": '"t"'}]),
         "c-1", "part[0].how"),
        (claim_toml("c-1", parts=[{"says": '"s"', "criteria": '["x.y > x.z"]', "how": '"t"',
                                   "untestable": '"u"'}]), "c-1", "part[0].untestable"),
        (claim_toml("c-1", parts=[{"says": '"s"', "criteria": '["x.y > x.z"]'}]), "c-1",
         "part[0].how"),
        (claim_toml("c-1", parts=[{"says": '""', "criteria": '["x.y > x.z"]', "how": '"t"'}]),
         "c-1", "part[0].says"),
        (claim_toml("c-1", parts=[{"says": '"s"', "criteria": '["x.y > x.z"]', "how": '"t"',
                                   "colour": '"red"'}]), "c-1", "part[0].colour"),
    ],
)  # fmt: skip
def test_invalid_claims_name_id_and_field(
    tmp_path: Path, body: str, claim_id: str, field: str
) -> None:
    with pytest.raises(ValueError) as err:
        load_claims(write_claims(tmp_path, body))
    message = str(err.value)
    assert f"claim {claim_id!r}" in message
    assert f"field {field!r}" in message
    assert "\n" not in message


@pytest.mark.parametrize(
    "body",
    ["", "title = 'x'\n" + claim_toml(), "[[claim]\n"],
)
def test_invalid_files(tmp_path: Path, body: str) -> None:
    with pytest.raises(ValueError):
        load_claims(write_claims(tmp_path, body))


def test_claim_fields_roundtrip(tmp_path: Path) -> None:
    (claim,) = load_claims(write_claims(tmp_path, claim_toml("c-1", figures="[7, 8]")))
    assert claim.id == "c-1" and claim.section == "5" and claim.figures == (7, 8)
    assert [c.text for c in claim.criteria] == ["x.y > 1"]
    assert [p.says for p in claim.parts] == ["s"] and claim.parts[0].threshold == "why"
    assert set(CLAIM_FIELDS) == {"id", "quote", "section", "figures", "explanation", "part"}
    assert set(PART_FIELDS) == {"says", "criteria", "how", "threshold", "untestable", "measured"}


# --------------------------------------------------------------------------------------------
# verdicts
# --------------------------------------------------------------------------------------------

TWO_PARTS = [
    {"says": '"a small"', "criteria": '["m.a < 1"]', "how": '"t"', "threshold": '"w"'},
    {"says": '"b small"', "criteria": '["m.b < 1"]', "how": '"t"', "threshold": '"w"'},
]
UNTESTABLE = {"says": '"vague"', "untestable": '"no scale"'}


@pytest.mark.parametrize(
    ("parts", "results", "verdict", "complete"),
    [
        (TWO_PARTS, {"m": {"a": 0.5, "b": 0.5}}, "reproduced", True),
        (TWO_PARTS, {"m": {"a": 2.0, "b": 2.0}}, "contradicted", True),
        # half true and half refuted is a contradiction, not "partly"
        (TWO_PARTS, {"m": {"a": 0.5, "b": 2.0}}, "contradicted", True),
        (TWO_PARTS, {"m": {"a": 0.5}}, "partly", False),
        (TWO_PARTS, {"m": {"a": 2.0}}, "contradicted", False),
        (TWO_PARTS, {"m": {"a": 0.5, "b": math.nan}}, "partly", False),
        (TWO_PARTS, {"m": {}}, "not testable", False),
        (TWO_PARTS, {}, "not testable", False),
        (TWO_PARTS[:1] + [UNTESTABLE], {"m": {"a": 0.5}}, "partly", True),
        (TWO_PARTS[:1] + [UNTESTABLE], {"m": {"a": 2.0}}, "contradicted", True),
        ([UNTESTABLE], {}, "not testable", True),
    ],
)
def test_verdict_logic(
    tmp_path: Path, parts: list, results: dict[str, Any], verdict: str, complete: bool
) -> None:
    claims = load_claims(write_claims(tmp_path, claim_toml("c-1", parts=parts)))
    (out,) = evaluate_claims(results, claims)
    assert out["verdict"] == verdict
    assert out["complete"] is complete
    assert out["show_explanation"] is (verdict != "reproduced")
    assert out["explanation"] == "e"
    expressions = [c["expression"] for p in out["parts"] for c in p["criteria"]]
    assert [c["expression"] for c in out["criteria"]] == expressions
    if "b" not in results.get("m", {}) and len(out["criteria"]) == 2:
        assert "missing key" in out["criteria"][1]["reason"]
        assert "m" in out["criteria"][1]["reason"]


def test_evidence_quotes_numbers_in_prose(tmp_path: Path) -> None:
    claims = load_claims(write_claims(tmp_path, claim_toml("c-1", parts=TWO_PARTS)))
    (out,) = evaluate_claims({"m": {"a": 0.123456, "b": 23508.69}}, claims)
    assert out["verdict"] == "contradicted"
    assert "0.123" in out["evidence"] and "2.35 × 10⁴" in out["evidence"]
    assert "0.1234" not in out["evidence"]
    assert [p["result"] for p in out["parts"]] == ["holds", "fails"]


def test_evaluate_claims_output_fields(tmp_path: Path) -> None:
    claims = load_claims(write_claims(tmp_path, claim_toml("c-1", figures="[7, 8]")))
    (out,) = evaluate_claims({"x": {"y": 3}}, claims)
    assert out["id"] == "c-1" and out["quote"] == "q" and out["section"] == "5"
    assert out["figures"] == [7, 8] and out["criterion_text"] == "t"
    assert out["verdict"] == "reproduced"
    assert out["criteria"][0]["left"] == 3.0 and out["criteria"][0]["right"] == 1.0
    assert out["parts"][0]["threshold"] == "why" and out["text_errors"] == []


@pytest.mark.parametrize("results", [{}, {"scenarios": 5}, {"scenarios": {"step": []}}])
def test_shipped_claims_on_empty_results(results: dict[str, Any]) -> None:
    out = evaluate_claims(results)
    assert all(entry["verdict"] == "not testable" for entry in out)
    assert verdict_counts(out)["not testable"] == len(out)


def test_verdict_counts() -> None:
    entries = [{"id": "a", "verdict": "reproduced"}, {"id": "b", "verdict": "partly"}] * 2
    counts = verdict_counts(entries)
    assert list(counts) == list(VERDICTS)
    assert counts == {"reproduced": 2, "partly": 2, "contradicted": 0, "not testable": 0}
    with pytest.raises(ValueError, match="'c'"):
        verdict_counts([{"id": "c", "verdict": "maybe"}])


# --------------------------------------------------------------------------------------------
# text templates and prose numbers
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("value", "text"),
    [
        (0.00249, "0.00249"),
        (9.63, "9.63"),
        (23508.69, "2.35 × 10⁴"),
        (-0.2113, "−0.211"),
        (1.0, "1"),
        (9.996, "10"),
        (1.2e-14, "1.2 × 10⁻¹⁴"),
        (5, "5"),
        (True, "yes"),
        (None, "—"),
        (math.nan, "—"),
        (math.inf, "∞"),
    ],
)
def test_prose_number(value, text):
    assert prose_number(value) == text


def test_templates_fill_from_the_results() -> None:
    results = {
        "stability": {"mpc": {"dt": 0.02, "closed_loop_eigenvalues": [[0.5, 0.2], [0.9, 0.0]]}},
        "scenarios": {"step": {"mpc": {"metrics": {"overshoot_pct": 4.7}}}},
        "robustness": None,
    }
    context = template_context(results)
    text, error = render_text("Δt = {{ st.mpc.dt|num }} s, {{ m.step.mpc.overshoot_pct }}", context)
    assert error is None and text == "Δt = 0.02 s, 4.7"
    text, _ = render_text("{{ (st.mpc.closed_loop_eigenvalues|dominant)[0] }}", context)
    assert text == "0.9"
    text, _ = render_text("{% if rb %}ran{% else %}not run{% endif %}", context)
    assert text == "not run"
    text, error = render_text("{{ st.pid.Kp }}", context)
    assert error is not None and "not available" in text


def test_templates_are_sandboxed() -> None:
    text, error = render_text("{{ ''.__class__.__mro__ }}", template_context({}))
    assert error is not None and "__mro__" not in text.replace("not available", "")


# --------------------------------------------------------------------------------------------
# extra metrics
# --------------------------------------------------------------------------------------------

T_STEP = np.linspace(0.0, 20.0, 20001)


def test_oscillation_count_damped_step() -> None:
    # e = -exp(-t/2) cos(pi t): extrema at integer t with |e| = exp(-t/2), above the 1 mm
    # deadband for t <= 13; the error first enters the 2 % band just before t = 0.5
    e = -np.exp(-T_STEP / 2.0) * np.cos(np.pi * T_STEP)
    ref = np.ones_like(T_STEP)
    out = extra_metrics(T_STEP, ref + e, ref, "step")
    assert out["oscillation_count"] == 13
    assert out["error_sign_changes"] == 20  # every zero crossing 0.5, 1.5, ..., 19.5
    assert math.isnan(out["corner_error_ratio"])


def test_oscillation_count_monotone_and_single_overshoot() -> None:
    ref = np.ones_like(T_STEP)
    assert oscillation_count(T_STEP, ref - np.exp(-T_STEP), ref, "step") == 0
    one = -np.exp(-2.0 * T_STEP) * (1.0 - 3.0 * T_STEP)  # crosses zero once at t = 1/3
    assert oscillation_count(T_STEP, ref + one, ref, "step") == 1
    # a 0.5 mm ripple stays inside the 1 mm deadband but is seen with no deadband
    ripple = 1.0 + 5e-4 * np.sign(np.sin(2 * np.pi * T_STEP))
    ripple[:100] = np.linspace(0.0, ripple[100], 100)
    assert oscillation_count(T_STEP, ripple, ref, "step") == 0
    assert oscillation_count(T_STEP, ripple, ref, "step", deadband=0.0) > 30


def test_oscillation_count_edge_cases() -> None:
    ref = np.ones_like(T_STEP)
    y = ref - np.exp(-T_STEP)
    y[5] = np.nan
    assert math.isnan(oscillation_count(T_STEP, y, ref, "step"))
    assert math.isnan(oscillation_count(T_STEP, ref, ref, "step"))  # zero span
    assert math.isnan(oscillation_count(T_STEP, 0.5 * ref, ref, "step"))  # never in band
    with pytest.raises(ValueError, match="kind"):
        oscillation_count(T_STEP, ref, ref, "ramp")
    with pytest.raises(ValueError, match="shapes"):
        oscillation_count(T_STEP, ref[:-1], ref, "step")


def trapezoid_ref(t: np.ndarray) -> np.ndarray:
    return np.interp(t, [0.0, 2.0, 7.0, 17.0, 22.0, 30.0], [0.0, 0.0, 5.0, 5.0, 0.0, 0.0])


def test_trapezoid_corners_are_the_scenarios() -> None:
    assert get_scenario("trapezoid").reference.corner_times == pytest.approx((2, 7, 17, 22))


def test_corner_error_ratio_known_spikes() -> None:
    t = np.linspace(0.0, 30.0, 30001)
    ref = trapezoid_ref(t)
    bumps = sum(0.1 * np.exp(-(((t - tc) / 0.1) ** 2)) for tc in (2.0, 7.0, 17.0, 22.0))
    out = extra_metrics(t, ref + 0.01 + bumps, ref, "trapezoid")
    assert out["corner_max_abs_error"] == pytest.approx(0.11)
    assert out["off_corner_max_abs_error"] == pytest.approx(0.01)
    assert out["corner_error_ratio"] == pytest.approx(11.0)
    assert out["oscillation_count"] == 0  # the error never changes sign
    # spikes moved 3 s away from the corners: now the error elsewhere is the larger one
    moved = sum(0.1 * np.exp(-(((t - tc) / 0.1) ** 2)) for tc in (4.5, 12.0, 19.5, 26.0))
    assert extra_metrics(t, ref + 0.01 + moved, ref, "trapezoid")["corner_error_ratio"] < 0.2


def test_tracking_oscillation_count_alternating_spikes() -> None:
    t = np.linspace(0.0, 30.0, 30001)
    ref = trapezoid_ref(t)
    signs = (1.0, -1.0, 1.0, -1.0)
    spikes = sum(
        s * 0.1 * np.exp(-(((t - tc) / 0.2) ** 2))
        for s, tc in zip(signs, (2.0, 7.0, 17.0, 22.0), strict=True)
    )
    assert extra_metrics(t, ref + spikes, ref, "trapezoid")["oscillation_count"] == 3
    # a 4 mm wiggle is below the 5 mm deadband (0.1 % of the 5 m manoeuvre)
    wiggle = 0.004 * np.sin(2 * np.pi * t)
    out = extra_metrics(t, ref + wiggle, ref, "trapezoid")
    assert out["oscillation_count"] == 0
    assert out["error_sign_changes"] >= 55


def test_corner_window_is_plus_minus_one_second() -> None:
    t = np.linspace(0.0, 30.0, 30001)
    ref = trapezoid_ref(t)
    for offset, near in ((0.8, True), (-0.8, True), (1.2, False), (-1.2, False)):
        spike = 0.1 * np.exp(-(((t - 7.0 - offset) / 0.05) ** 2))
        out = extra_metrics(t, ref + spike, ref, "trapezoid")
        at_corner = out["corner_max_abs_error"] == pytest.approx(0.1, rel=1e-3)
        assert at_corner is near, offset
        assert (out["corner_error_ratio"] > 1.0) is near, offset


def test_corner_error_ratio_edge_cases() -> None:
    t = np.linspace(0.0, 10.0, 1001)
    ref = np.zeros_like(t)
    spike = np.where(np.abs(t - 5.0) < 0.1, 1.0, 0.0)
    assert corner_error_ratio(t, spike, ref, [5.0])["corner_error_ratio"] == math.inf
    assert math.isnan(corner_error_ratio(t, ref, ref, [5.0])["corner_error_ratio"])
    assert math.isnan(corner_error_ratio(t, spike, ref, [])["corner_error_ratio"])
    wide = corner_error_ratio(t, spike, ref, [5.0], window=20.0)
    assert math.isnan(wide["corner_error_ratio"])  # no sample outside the window
    with pytest.raises(ValueError, match="window"):
        corner_error_ratio(t, spike, ref, [5.0], window=0.0)


# --------------------------------------------------------------------------------------------
# integration on real runs
# --------------------------------------------------------------------------------------------


def run_entry(scenario: str, controller: str) -> dict[str, Any]:
    result = run_scenario(scenario, controller)
    metrics = result_metrics(result)
    if get_scenario(scenario).kind == "step":
        # the step is measured from the initial altitude to the final reference
        metrics.update(
            step_metrics(
                result.t,
                result.altitude,
                initial=float(result.altitude[0]),
                final=float(result.altitude_ref[-1]),
            )
        )
    metrics.update(extra_metrics(result.t, result.altitude, result.altitude_ref, scenario))
    return {
        "diverged": bool(result.diverged),
        "metrics": metrics,
        "settings": result.controller_settings,
    }


@pytest.fixture(scope="module")
def step_runs() -> dict[str, Any]:
    return {name: run_entry("step", name) for name in ("pid", "smc")}


def by_id(evaluated: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    return {entry["id"]: entry for entry in evaluated}


DEFINITIONS = {name: get_scenario(name).to_dict() for name in SCENARIO_NAMES}


def test_claims_on_real_pid_and_smc_step(step_runs: dict[str, Any]) -> None:
    results = {
        "scenarios": {"step": step_runs},
        "table1": load_table1(),
        "scenario_definitions": DEFINITIONS,
    }
    out = by_id(evaluate_claims(results))

    smc = step_runs["smc"]["metrics"]
    claim = out["smc-step-no-oscillation"]
    assert [c["left"] for c in claim["criteria"]] == [
        False,
        smc["overshoot_pct"],
        smc["oscillation_count"],
        smc["settling_time"],
    ]
    statuses = [c["status"] for c in claim["criteria"]]
    expected = [
        not step_runs["smc"]["diverged"],
        smc["overshoot_pct"] <= 1.0,
        smc["oscillation_count"] == 0,
        smc["settling_time"] < 20,
    ]
    assert statuses == ["pass" if ok else "fail" for ok in expected]
    # DESIGN.md section 5: on the surface the error decays as exp(-c t), no overshoot
    assert claim["verdict"] == "reproduced"

    # DESIGN.md section 5: the PID's slow pole (-0.211) makes it settle much later than the
    # SMC (exp(-4 t) after a 0.1 s reaching phase); the MPC half is not evaluated here, so
    # the one part of the claim cannot be tested in these results
    slow = out["pid-slowest-to-steady-state"]
    assert [c["status"] for c in slow["criteria"]] == ["not evaluated", "pass"]
    assert "scenarios.step.mpc" in slow["criteria"][0]["reason"]
    assert slow["verdict"] == "not testable" and slow["complete"] is False
    assert prose_number(step_runs["pid"]["metrics"]["settling_time"]) in slow["evidence"]

    table = out["table1-parameters"]
    statuses = {c["expression"].split(".")[2]: c["status"] for c in table["criteria"]}
    assert statuses["pid"] == "pass" and statuses["smc"] == "pass"
    assert statuses["mpc"] == "not evaluated"


def test_claims_on_real_mpc_step(step_runs: dict[str, Any]) -> None:
    pytest.importorskip("quadanalysis.controllers.mpc")
    runs = dict(step_runs, mpc=run_entry("step", "mpc"))
    out = by_id(evaluate_claims({"scenarios": {"step": runs}}))
    # DESIGN.md section 5: this MPC formulation gives no overshoot, about 75 samples
    # (3.75 s at dt = 0.05) to settle against the PID's long tail
    assert runs["mpc"]["metrics"]["overshoot_pct"] == pytest.approx(0.0, abs=1e-6)
    assert out["mpc-step-small-overshoot"]["verdict"] == "contradicted"
    # one part fails (no oscillation), the other holds (settles before the PID): contradicted
    mixed = out["mpc-step-initial-oscillation-then-faster-than-pid"]
    assert [p["result"] for p in mixed["parts"]] == ["fails", "holds"]
    assert mixed["verdict"] == "contradicted"
    assert out["mpc-step-small-overshoot"]["show_explanation"] is True
    assert out["pid-slowest-to-steady-state"]["verdict"] == "reproduced"
    assert out["pid-slowest-to-steady-state"]["complete"] is True


def test_display_quote_turns_the_papers_latex_into_text() -> None:
    from quadanalysis.paper import display_quote

    source = r"The condition number for the designed algorithm is $2.04 \times 10^4$ indicating"
    assert display_quote(source) == (
        "The condition number for the designed algorithm is 2.04 × 10⁴ indicating"
    )
    assert display_quote("plain   text") == "plain text"
