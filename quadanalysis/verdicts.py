"""The verdict scale of the paper's claims, written once and applied to every claim.

A claim of the paper (``paper_results/claims.toml``) is split into *parts*: the separate
statements a compound sentence makes ("MPC tracks better than PID *and* oscillates less").
Each part is judged by one or more criteria; each criterion passes, fails or cannot be
evaluated (a missing or non-finite number). Then, here and nowhere else:

* a part **holds** when every criterion of it passes;
* a part **fails** when any criterion of it fails: the measured evidence runs against it;
* a part is **not testable** when the paper gives nothing to measure it by (the part says why)
  or when a criterion could not be evaluated in this run, and none failed.

and the claim is

* **reproduced** when every part holds;
* **contradicted** when any part fails, whatever the others do;
* **partly** when at least one part holds, none fails, and the rest are not testable;
* **not testable** when no part can be tested in this run.

So *partly* never hides a contradiction: a claim half of which the evidence refutes is
contradicted, and the parts that held are listed beside it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

__all__ = [
    "VERDICTS",
    "PART_RESULTS",
    "CRITERION_STATUSES",
    "VERDICT_RULES",
    "PART_RULES",
    "part_result",
    "claim_verdict",
    "verdict_counts",
    "verdicts_differ",
]

#: The claim verdicts, in report order.
VERDICTS: tuple[str, ...] = ("reproduced", "partly", "contradicted", "not testable")
#: What a part of a claim can come to.
PART_RESULTS: tuple[str, ...] = ("holds", "fails", "not testable")
#: What one criterion can come to.
CRITERION_STATUSES: tuple[str, ...] = ("pass", "fail", "not evaluated")

#: The rule behind each verdict, as the report prints it.
VERDICT_RULES: dict[str, str] = {
    "reproduced": "every part of the claim holds in this run",
    "partly": (
        "at least one part holds, none is contradicted, and the rest cannot be tested "
        "(the paper gives nothing to measure them by)"
    ),
    "contradicted": "the measured evidence runs against at least one part of the claim",
    "not testable": "no part of the claim can be tested in this run",
}

#: The rule behind each part result, as the report prints it.
PART_RULES: dict[str, str] = {
    "holds": "every criterion of the part passes",
    "fails": "a criterion of the part fails",
    "not testable": "the part has no measurable criterion, or one could not be evaluated",
}


def part_result(statuses: Sequence[str], testable: bool = True) -> str:
    """What one part of a claim comes to.

    Parameters
    ----------
    statuses : sequence of {"pass", "fail", "not evaluated"}
        Its criteria's statuses.
    testable : bool
        False for a part the paper gives nothing to measure by (it has no criteria).

    Returns
    -------
    {"holds", "fails", "not testable"}
    """
    for status in statuses:
        if status not in CRITERION_STATUSES:
            raise ValueError(f"criterion status {status!r} is unknown")
    if not testable or not statuses:
        return "not testable"
    if "fail" in statuses:
        return "fails"
    if "not evaluated" in statuses:
        return "not testable"
    return "holds"


def claim_verdict(parts: Sequence[str]) -> str:
    """The verdict of a claim from its parts' results (the rules of :data:`VERDICT_RULES`).

    Parameters
    ----------
    parts : sequence of {"holds", "fails", "not testable"}

    Returns
    -------
    {"reproduced", "partly", "contradicted", "not testable"}
    """
    for result in parts:
        if result not in PART_RESULTS:
            raise ValueError(f"part result {result!r} is unknown")
    if "fails" in parts:
        return "contradicted"
    if "holds" not in parts:
        return "not testable"
    if all(result == "holds" for result in parts):
        return "reproduced"
    return "partly"


def verdict_counts(entries: Sequence[Mapping[str, Any]]) -> dict[str, int]:
    """Number of claims per verdict, every verdict of :data:`VERDICTS` present (maybe 0).

    Raises
    ------
    ValueError
        If an entry has a verdict outside :data:`VERDICTS`.
    """
    counts = dict.fromkeys(VERDICTS, 0)
    for entry in entries:
        verdict = entry.get("verdict")
        if verdict not in counts:
            raise ValueError(f"claim {entry.get('id')!r} has an unknown verdict {verdict!r}")
        counts[verdict] += 1
    return counts


def verdicts_differ(first: str | None, second: str | None) -> bool:
    """Whether two verdicts of one claim under two settings differ (a *flip*); None (the
    claim was not judged under one of them) is never a flip."""
    if first is None or second is None:
        return False
    return first != second
