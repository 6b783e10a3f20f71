"""Shared by the whole suite: one full build of the light report (``light_report``), and the
grouping that keeps the tests of one expensive fixture on one xdist worker.

``make test`` runs the suite on every core (pytest-xdist, ``--dist loadgroup
--no-loadscope-reorder``): a test is sent to whichever worker is free, except that the tests of
a module with an expensive module-scoped fixture stay together (one ``xdist_group`` per module),
and the modules that read the shared report build form one group, so that the build is made
once per run. The longest work is collected first (:data:`FIRST_MODULES`). Serially (plain
``pytest``) the same order applies and the groups do nothing.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from report_pages import EPOCH, LIGHT_CONFIG, fake_git

#: Modules that read the shared report build: one worker runs them all, so one build serves.
LIGHT_REPORT_MODULES = {"test_report.py", "test_report_sections.py", "test_report_figures.py"}

#: Modules whose tests are independent of each other's fixtures (no expensive module- or
#: session-scoped fixture): each test goes to whichever worker is free. Every other module is
#: kept on one worker (its module-scoped fixtures are computed once).
SPREAD_MODULES = {
    "test_faults.py",
    "test_cli.py",
    "test_checkpoint.py",
    "test_metrics_online.py",
    "test_kernels.py",
    "test_compiled_full.py",
    "test_compiled_uncertain.py",
    "test_attitude.py",
    "test_robustness.py",
    "test_report_render.py",
    "test_report_pdf.py",
    "test_metrics.py",
    "test_simulate.py",
    "test_references.py",
}


#: Run first (in this order, then every other module in its own order), so that the longest
#: work starts at once and the last tests to run are short ones: the shared build's group, then
#: the modules of long subprocess and rendering tests. Within a module the order is kept.
FIRST_MODULES = (
    "test_report.py",
    "test_report_sections.py",
    "test_report_figures.py",
    "test_faults.py",
    "test_study.py",
    "test_checkpoint.py",
    "test_bench.py",
    "test_cli.py",
    "test_executors.py",
    "test_attitude.py",
    "test_kernels.py",
)


def _module(item) -> str:
    return Path(str(item.fspath)).name


def pytest_collection_modifyitems(config, items):
    rank = {name: index for index, name in enumerate(FIRST_MODULES)}
    items.sort(key=lambda item: rank.get(_module(item), len(rank)))  # stable
    for item in items:
        name = _module(item)
        if name in LIGHT_REPORT_MODULES:
            item.add_marker(pytest.mark.xdist_group("light-report"))
        elif name not in SPREAD_MODULES:
            item.add_marker(pytest.mark.xdist_group(name))


@dataclass
class LightReport:
    """A complete build (HTML and PDF) of the light config, as ``quadanalysis report`` makes
    it, with ``SOURCE_DATE_EPOCH`` = :data:`report_pages.EPOCH` and the pinned git revision."""

    #: the config file (:data:`report_pages.LIGHT_CONFIG`; its path is in the report)
    config: Path
    out: Path
    summary: dict[str, Any]
    steps: list[str]
    #: ``(results, images)`` as :func:`quadanalysis.report.collect` gives them (a copy taken
    #: when the build had them; hand out copies of it, never the object itself)
    collected: tuple[dict[str, Any], dict[str, dict[str, bytes]]]
    #: the :class:`~quadanalysis.study.Study` the build computed
    study: Any


@pytest.fixture(scope="session")
def light_report(tmp_path_factory) -> LightReport:
    """One full report build of the light config for the whole run (each test that only reads
    a built report uses it instead of building its own)."""
    import quadanalysis.provenance as provenance_module
    from quadanalysis import report
    from quadanalysis.config import load_config

    base = tmp_path_factory.mktemp("light-report")
    config = base / "light.toml"
    config.write_text(LIGHT_CONFIG)
    captured: dict[str, Any] = {}
    original_finish = report.Collected.finish
    original_run_study = report.run_study

    def recording_finish(self):
        out = original_finish(self)
        captured.setdefault("collected", copy.deepcopy(out))
        return out

    def recording_run_study(*args, **kwargs):
        study = original_run_study(*args, **kwargs)
        captured.setdefault("study", study)
        return study

    steps: list[str] = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SOURCE_DATE_EPOCH", EPOCH)
        mp.setattr(report.Collected, "finish", recording_finish)
        mp.setattr(report, "run_study", recording_run_study)
        mp.setattr(provenance_module, "_git", fake_git)
        summary = report.build_report(load_config(config), base / "a", progress=steps.append)
    return LightReport(
        config=config,
        out=base / "a",
        summary=summary,
        steps=steps,
        collected=captured["collected"],
        study=captured["study"],
    )
