"""The sensitivity of the verdicts (quadanalysis.sensitivity): which variants exist, what a
variant recomputes, and how flips are found."""

from __future__ import annotations

import pytest

from quadanalysis.paper import evaluate_claims
from quadanalysis.sensitivity import (
    DIMENSIONS,
    merge_variant,
    sensitivity_table,
    variant_job,
    variants,
)
from quadanalysis.settings import parse_settings


def test_the_variants_are_the_assumptions_not_this_runs_settings():
    default = variants(parse_settings(""))
    labels = [v["label"] for v in default]
    assert labels == ["Δt = 0.02 s", "Δt = “paper”", "os4-ii", "luukkonen-2011", "sat", "tanh"]
    assert {v["dimension"] for v in default} == set(DIMENSIONS)
    by_label = {v["label"]: v for v in default}
    # a variant recomputes only the controllers it changes (all of them for a new vehicle)
    assert by_label["Δt = 0.02 s"]["controllers"] == ("mpc",)
    assert by_label["tanh"]["controllers"] == ("smc",)
    assert by_label["os4-ii"]["controllers"] == ("pid", "mpc", "smc")
    # a run configured at Δt = 0.02 s has 0.05 s among its variants instead
    other = variants(parse_settings('[mpc]\ndt = 0.02\n[smc]\nswitching = "tanh"\n'))
    labels = [v["label"] for v in other]
    assert "Δt = 0.05 s" in labels and "Δt = 0.02 s" not in labels
    assert "sgn" in labels and "tanh" not in labels


def test_merge_replaces_what_the_variant_changed():
    data = {
        "scenarios": {"step": {"pid": {"a": 1}, "mpc": {"a": 2}}},
        "stability": {"mpc": {"dt": 0.05}, "pid": {"stable": True}},
        "robustness": {"verdict": {}},
        "claims": [],
    }
    part = {"scenarios": {"step": {"mpc": {"a": 3}}}, "stability": {"mpc": {"dt": 0.02}}}
    merged = merge_variant(data, part)
    assert merged["scenarios"]["step"] == {"pid": {"a": 1}, "mpc": {"a": 3}}
    assert merged["stability"] == {"mpc": {"dt": 0.02}, "pid": {"stable": True}}
    assert merged["robustness"] is None and "claims" not in merged
    assert data["scenarios"]["step"]["mpc"] == {"a": 2}  # the study's own data is untouched


def test_flips_and_robustness_claims_not_rerun(tmp_path):
    from quadanalysis.paper import load_claims

    path = tmp_path / "claims.toml"
    path.write_text(
        """[[claim]]
id = "overshoot"
quote = "q"
section = "5"
figures = [5]
explanation = "e"
[[claim.part]]
says = "overshoots"
criteria = ["scenarios.step.mpc.metrics.overshoot_pct > 0"]
how = "h"
threshold = "0: some overshoot"
[[claim]]
id = "robust"
quote = "r"
section = "5"
figures = []
explanation = "e"
[[claim.part]]
says = "most robust"
criteria = ["robustness.verdict.smc_most_robust == true"]
how = "h"
""",
        encoding="utf-8",
    )
    claims = load_claims(path)
    data = {"scenarios": {"step": {"mpc": {"metrics": {"overshoot_pct": 0.0}}}},
            "robustness": {"verdict": {"smc_most_robust": False}}}  # fmt: skip
    evaluated = evaluate_claims(data, claims)
    parts = {"Δt = 0.02 s": {"scenarios": {"step": {"mpc": {"metrics": {"overshoot_pct": 4.7}}}}}}
    import quadanalysis.sensitivity as sensitivity

    real = sensitivity.evaluate_claims
    try:
        sensitivity.evaluate_claims = lambda results: real(results, claims)
        table = sensitivity_table(parse_settings(""), data, evaluated, parts)
    finally:
        sensitivity.evaluate_claims = real
    rows = {row["id"]: row for row in table["rows"]}
    assert rows["overshoot"]["default"] == "contradicted"
    assert rows["overshoot"]["cells"]["Δt = 0.02 s"] == "reproduced"
    assert rows["overshoot"]["flips"] == ["Δt = 0.02 s"]
    assert "4.7" in rows["overshoot"]["evidence"]["Δt = 0.02 s"]
    # the default column is the study's own verdict; a variant not computed is not a flip
    assert rows["overshoot"]["cells"]["Δt = 0.05 s"] == "contradicted"
    assert rows["overshoot"]["cells"]["os4-ii"] is None
    assert rows["robust"]["cells"]["Δt = 0.02 s"] is None and rows["robust"]["flips"] == []
    assert table["not_rerun"] == ["robust"] and table["flips"] == 1


@pytest.mark.parametrize("dimension", ["mpc_dt"])
def test_a_variant_recomputes_the_mpc_at_a_shorter_sample_time(dimension):
    """At Δt = 0.02 s the MPC overshoots (about 4.7 %), where at 0.05 s it does not."""
    settings = parse_settings("")
    (variant,) = [v for v in variants(settings) if v["label"] == "Δt = 0.02 s"]
    part = variant_job(settings, variant)
    step = part["scenarios"]["step"]["mpc"]
    assert step["controller_step"] == pytest.approx(0.02)
    assert step["metrics"]["overshoot_pct"] == pytest.approx(4.7, abs=0.2)
    assert part["stability"]["mpc"]["dt"] == pytest.approx(0.02)
    assert set(part["scenarios"]["step"]) == {"mpc"}
