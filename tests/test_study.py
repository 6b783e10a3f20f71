"""The study pipeline: one validation, one run path, each controller built once per distinct
setting, each analysis run once, results.json against its schema."""

from __future__ import annotations

import concurrent.futures
import copy
import json
from pathlib import Path

import jsonschema
import pytest
from report_pages import LIGHT_CONFIG

import quadanalysis.controllers.registry as registry
import quadanalysis.stability.summary as stability_summary_module
from quadanalysis.controllers.registry import CONTROLLER_NAMES, PAPER_CONTROLLERS, REGISTRY
from quadanalysis.report import draw_figures, results_data
from quadanalysis.runs import Runner
from quadanalysis.settings import parse_settings
from quadanalysis.simulate import dumps_strict
from quadanalysis.study import RUN_SCENARIOS, run_study

SCHEMA_PATH = Path(__file__).resolve().parent.parent / "quadanalysis/schema/results.schema.json"
NO_ROBUSTNESS = LIGHT_CONFIG + "[report]\nrobustness = false\n"


@pytest.fixture(scope="module")
def counted_study():
    """A light study with every controller construction and every analyser call counted."""
    built: list[tuple[str, tuple]] = []
    analysed: list[str] = []
    real_build = registry.build_controller
    real_analyse = registry.ControllerSpec.analyse

    def counting_build(name, params, settings=None, **extra):
        options = tuple(sorted((k, repr(v)) for k, v in extra.items()))
        built.append((name, repr(params), repr(settings), options))
        return real_build(name, params, settings, **extra)

    def counting_analyse(self, runner):
        analysed.append((self.name, runner))
        return real_analyse(self, runner)

    settings = parse_settings(NO_ROBUSTNESS)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("quadanalysis.runs.build_controller", counting_build)
        mp.setattr(registry.ControllerSpec, "analyse", counting_analyse)
        opened = []
        real_open_loop = stability_summary_module.open_loop_stability
        mp.setattr(
            stability_summary_module,
            "open_loop_stability",
            lambda params: opened.append(1) or real_open_loop(params),
        )
        runner = Runner(settings)
        study = run_study(settings, runner=runner)
    return {"study": study, "built": built, "analysed": analysed, "opened": opened,
            "runner": runner}  # fmt: skip


def test_each_controller_is_built_once_per_distinct_setting(counted_study):
    built = counted_study["built"]
    # the sensitivity variants run on runners of their own (on the workers in a report): the
    # SMC's tanh variant is the practical SMC of the limited runs too, and is built by both
    duplicates = {entry for entry in built if built.count(entry) > 1}
    assert all(entry[0] == "smc" and "'tanh'" in repr(entry[3]) for entry in duplicates), duplicates
    assert all(built.count(entry) == 2 for entry in duplicates)
    names = [entry[0] for entry in built]
    # every controller ran 3 scenarios and its stability analysis, yet was built once; the
    # thrust-limited runs build the MPC with QP bounds and the practical SMC, once each, and the
    # sensitivity variants their own
    assert set(names) == set(CONTROLLER_NAMES)
    runner = counted_study["runner"]
    assert all(count == 1 for count in runner.builds.values())
    assert sum(1 for key in runner.builds if key[0] == "pid") == 1
    assert sum(1 for key in runner.builds if key[0] == "smc") == 2  # sgn and its tanh form
    assert sum(1 for key in runner.builds if key[0] == "mpc") == 2  # with and without bounds


def test_each_analysis_runs_once(counted_study):
    runner = counted_study["runner"]
    analysed = [name for name, used in counted_study["analysed"] if used is runner]
    assert sorted(analysed) == sorted(n for n, s in REGISTRY.items() if s.analyser)
    assert counted_study["opened"] == [1]
    # a sensitivity variant analyses only the controller it changes (the MPC for a sample
    # time, the SMC for a switching function), on its own runner
    variants = [name for name, used in counted_study["analysed"] if used is not runner]
    assert set(variants) <= {"mpc", "smc"}


def test_every_registered_controller_runs_every_scenario(counted_study):
    study = counted_study["study"]
    for scenario in RUN_SCENARIOS:
        assert list(study.runs[scenario]) == list(CONTROLLER_NAMES)
        for name, run in study.runs[scenario].items():
            assert run.record.status == "ok", (scenario, name, run.record.error)
            assert run.result.controller == name and run.result.scenario == scenario


def test_study_shares_the_runner_controllers(counted_study):
    """The stability evidence analyses the very controller the scenario runs used."""
    study, runner = counted_study["study"], counted_study["runner"]
    assert study.stability.controllers["pid"].Kp == runner.controller("pid").Kp
    mpc_step = study.runs["step"]["mpc"].result
    assert mpc_step.controller_settings["constraints"]["thrust"] is None  # no --saturate


@pytest.fixture(scope="module")
def results(counted_study):
    entries, _images = draw_figures(counted_study["study"])
    return json.loads(dumps_strict(results_data(counted_study["study"], entries)))


@pytest.fixture(scope="module")
def schema():
    data = json.loads(SCHEMA_PATH.read_text(encoding="utf-8"))
    jsonschema.Draft202012Validator.check_schema(data)
    return data


def test_results_validate_against_the_schema(results, schema):
    jsonschema.validate(results, schema)
    assert set(results["scenarios"]["step"]) == set(CONTROLLER_NAMES)
    # every key results.json has is described by the schema (no undocumented additions)
    assert set(results) <= set(schema["properties"])
    assert results["summary"]["paper_controllers"] == list(PAPER_CONTROLLERS)


@pytest.mark.parametrize(
    "damage",
    [
        lambda r: r.pop("scenarios"),
        lambda r: r["scenarios"]["step"].pop("pid"),
        lambda r: r["scenarios"]["step"]["pid"]["metrics"].update(rmse="small"),
        lambda r: r["claims"][0].update(verdict="mostly"),
        lambda r: r["claims"][0].update(verdict="not reproduced"),
        lambda r: r["scenarios"]["step"]["smc"].pop("physical_limits"),
        lambda r: r["scenarios"]["step"]["smc"]["physical_limits"].update(time_below_zero=-1),
        lambda r: r["limited"]["scenarios"]["step"].pop("mpc"),
        lambda r: r["sensitivity"]["rows"][0]["cells"].update(x="maybe"),
        lambda r: r["figures"]["fig4"].update(status="drawn"),
        lambda r: r["provenance"].update(config_hash="xyz"),
        lambda r: r["sections"]["runs"].update(extra=1),
        lambda r: r.update(unexpected=True),
    ],
)
def test_schema_rejects_damaged_results(results, schema, damage):
    broken = copy.deepcopy(results)
    damage(broken)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(broken, schema)


def test_paper_figures_stay_the_papers_three(results):
    controllers = {"fig4": "pid", "fig5": "mpc", "fig6": "smc", "fig7": "pid", "fig8": "mpc",
                   "fig9": "smc"}  # fmt: skip
    for key in controllers:
        assert results["figures"][key]["status"] == "ok"
    extra = [n for n, s in REGISTRY.items() if not s.in_paper]
    for name in extra:
        assert results["figures"][f"{name}-step"]["status"] == "ok"
        assert results["figures"][f"{name}-trapezoid"]["status"] == "ok"
    labels = [f["label"] for f in results["figures"].values()]
    assert len(labels) == len(set(labels))


class _Recording(concurrent.futures.Executor):
    """Runs what is submitted at once, here (no threads: the warnings filters the analyses
    set are process-wide), and records it, in order."""

    def __init__(self) -> None:
        self.submitted: list[str] = []

    def submit(self, fn, /, *args, **kwargs):
        self.submitted.append(fn.__name__)
        future = concurrent.futures.Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except Exception as error:  # noqa: BLE001 - handed over as a worker's would be
            future.set_exception(error)
        return future


def test_with_workers_the_stability_evidence_is_computed_there_first_and_is_the_same(
    counted_study,
):
    settings = parse_settings(NO_ROBUSTNESS)
    with _Recording() as pool:
        study = run_study(settings, executor=pool)
    # first in the queue, so that a worker has it before the scenarios here are done
    assert pool.submitted[0] == "stability_job"
    assert pool.submitted.count("stability_job") == 1
    assert study.sections["stability"]["status"] == "ok"
    here = counted_study["study"]
    assert dumps_strict(study.stability_data) == dumps_strict(here.stability_data)


def test_a_callers_runner_is_the_one_the_stability_evidence_analyses(monkeypatch):
    settings = parse_settings(NO_ROBUSTNESS)
    runner = Runner(settings)
    used = []
    real_analyse = registry.ControllerSpec.analyse

    def recording(self, on):
        used.append(on)
        return real_analyse(self, on)

    monkeypatch.setattr(registry.ControllerSpec, "analyse", recording)
    with _Recording() as pool:
        study = run_study(settings, executor=pool, runner=runner)
    assert "stability_job" not in pool.submitted
    assert study.sections["stability"]["status"] == "ok"
    # the study's analyses ran on the caller's runner (the sensitivity variants on their own)
    assert sum(1 for on in used if on is runner) == sum(1 for s in REGISTRY.values() if s.analyser)


def test_a_stability_evidence_failing_on_a_worker_is_a_failed_section(monkeypatch):
    import quadanalysis.study as study_module

    def broken(settings):
        raise ZeroDivisionError("division by zero")

    monkeypatch.setattr(study_module, "stability_job", broken)
    settings = parse_settings(NO_ROBUSTNESS)
    with _Recording() as pool:
        study = run_study(settings, executor=pool)
    assert pool.submitted[0] == "broken"
    assert study.sections["stability"]["status"] == "failed"
    assert "ZeroDivisionError" in study.sections["stability"]["error"]
    assert study.stability is None


class _Later(concurrent.futures.Future):
    """A worker's future not done until its result is asked for (computed then, here)."""

    def __init__(self, call) -> None:
        super().__init__()
        self._call = call

    def result(self, timeout=None):
        if not self.done():
            self.set_result(self._call())
        return super().result(timeout)


class _LateStability(_Recording):
    """:class:`_Recording`, its stability evidence still being computed when asked about."""

    def submit(self, fn, /, *args, **kwargs):
        if fn.__name__ != "stability_job":
            return super().submit(fn, *args, **kwargs)
        self.submitted.append(fn.__name__)
        return _Later(lambda: fn(*args, **kwargs))


def test_before_stability_gets_the_runs_while_the_evidence_is_computed_elsewhere(counted_study):
    settings = parse_settings(NO_ROBUSTNESS)
    seen = []

    def hook(partial, ready):
        seen.append((partial.stability, sorted(partial.runs), partial.open_loop is not None,
                     ready()))  # fmt: skip

    with _LateStability() as pool:
        study = run_study(settings, executor=pool, before_stability=hook)
    assert seen == [(None, sorted(RUN_SCENARIOS), True, False)]
    assert dumps_strict(study.stability_data) == dumps_strict(counted_study["study"].stability_data)
    # evidence already done (or computed here): nothing to fill the wait with
    with _Recording() as pool:
        run_study(settings, executor=pool, before_stability=hook)
    run_study(settings, before_stability=hook)
    assert len(seen) == 1
