"""The verdict scale (quadanalysis.verdicts): part results and claim verdicts, every case."""

from __future__ import annotations

import itertools

import pytest

from quadanalysis.verdicts import (
    PART_RESULTS,
    VERDICT_RULES,
    VERDICTS,
    claim_verdict,
    part_result,
    verdict_counts,
    verdicts_differ,
)


def test_the_scale_is_four_levels():
    assert VERDICTS == ("reproduced", "partly", "contradicted", "not testable")
    assert set(VERDICT_RULES) == set(VERDICTS)


@pytest.mark.parametrize(
    ("statuses", "testable", "expected"),
    [
        (["pass"], True, "holds"),
        (["pass", "pass"], True, "holds"),
        (["pass", "fail"], True, "fails"),
        (["fail", "not evaluated"], True, "fails"),  # a failure is evidence, whatever else
        (["pass", "not evaluated"], True, "not testable"),
        (["not evaluated"], True, "not testable"),
        ([], True, "not testable"),
        ([], False, "not testable"),
    ],
)
def test_part_result(statuses, testable, expected):
    assert part_result(statuses, testable) == expected


def test_part_result_rejects_unknown_status():
    with pytest.raises(ValueError, match="'maybe'"):
        part_result(["maybe"])


def _reference_verdict(parts: tuple[str, ...]) -> str:
    """The rule restated independently: contradicted on any failure; reproduced when all
    hold; partly when some hold and the rest are untestable; else not testable."""
    holds = parts.count("holds")
    fails = parts.count("fails")
    if fails:
        return "contradicted"
    if holds == len(parts):
        return "reproduced"
    return "partly" if holds else "not testable"


@pytest.mark.parametrize("size", [1, 2, 3])
def test_claim_verdict_on_every_combination(size):
    for parts in itertools.product(PART_RESULTS, repeat=size):
        assert claim_verdict(parts) == _reference_verdict(parts), parts


def test_partly_never_hides_a_contradiction():
    # half true, half refuted: the old scale said "partly"; now it is a contradiction
    assert claim_verdict(["holds", "fails"]) == "contradicted"
    assert claim_verdict(["holds", "not testable"]) == "partly"


def test_verdict_counts():
    entries = [{"id": "a", "verdict": "reproduced"}, {"id": "b", "verdict": "contradicted"}] * 2
    counts = verdict_counts(entries)
    assert list(counts) == list(VERDICTS)
    assert counts == {"reproduced": 2, "partly": 0, "contradicted": 2, "not testable": 0}
    with pytest.raises(ValueError, match="'c'"):
        verdict_counts([{"id": "c", "verdict": "not reproduced"}])


def test_flips():
    assert verdicts_differ("reproduced", "contradicted")
    assert not verdicts_differ("partly", "partly")
    assert not verdicts_differ(None, "reproduced")
