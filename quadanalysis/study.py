"""The study: everything the report shows, computed once into typed results.

:func:`run_study` takes validated :class:`~quadanalysis.settings.Settings` and returns a
:class:`Study`: the Fig 3 open-loop runs, every registered controller on the step, trapezoid
and sine scenarios (the paper's settings, no thrust limits), their metrics, Table 1 as
published next to the values the controllers use, the parameter table, the stability
evidence, the robustness campaign, the claim verdicts and provenance. Each controller is built
once per distinct setting (one :class:`~quadanalysis.runs.Runner` serves the whole study) and
each analysis runs once.

A part whose computation raises is recorded as failed, with the error, and the rest is still
computed; the report shows it as FAILED. ``Study.to_dict()`` is ``results.json`` (less the
figure entries the report adds), described by ``quadanalysis/schema/results.schema.json``.
"""

from __future__ import annotations

import inspect
import math
import traceback
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from quadanalysis.controllers.registry import CONTROLLER_NAMES, PAPER_CONTROLLERS, REGISTRY
from quadanalysis.metrics import response_metrics
from quadanalysis.paper import (
    CORNER_WINDOW,
    OSCILLATION_BAND,
    OSCILLATION_DEADBAND,
    evaluate_claims,
    extra_metrics,
    verdict_counts,
)
from quadanalysis.params import PARAMETER_SOURCES, PARAMETER_UNITS, QuadParams
from quadanalysis.physical_limits import physical_limits
from quadanalysis.provenance import provenance
from quadanalysis.robustness.checkpoint import report_campaign
from quadanalysis.robustness.summary import (
    CAMPAIGN_PARTS,
    campaign_part,
    merge_campaign_parts,
    robustness_summary,
)
from quadanalysis.run_metrics import (
    CHATTER_REVERSALS_PER_SECOND,
    FINAL_WINDOW,
    LAG_SEARCH_STEP,
    MAX_LAG,
    is_chattering,
    result_metrics,
)
from quadanalysis.runs import Runner
from quadanalysis.scenarios import OPEN_LOOP_THRUST_FRACTIONS, SCENARIOS
from quadanalysis.settings import Settings
from quadanalysis.simulate import SimulationResult
from quadanalysis.stability import StabilityEvidence, stability_evidence
from quadanalysis.table1 import load_table1

__all__ = [
    "RUN_SCENARIOS",
    "LIMITED_SCENARIOS",
    "METRIC_DEFINITIONS",
    "practical_smc",
    "ROBUSTNESS_HIDDEN_KEYS",
    "RunRecord",
    "ScenarioRun",
    "Study",
    "error_text",
    "run_study",
    "robustness_job",
    "robustness_part_job",
    "crosscheck_job",
]

Progress = Callable[[str], None] | None

#: The closed-loop scenarios every controller runs in a study.
RUN_SCENARIOS: tuple[str, ...] = ("step", "trapezoid", "sine")

#: The scenarios of the paper's figures that are also run with 0 <= U1 <= U1_max (Figs 4-9).
LIMITED_SCENARIOS: tuple[str, ...] = ("step", "trapezoid")

#: How the metrics are defined (windows, deadbands, search ranges): the claims' texts and the
#: report quote these instead of typing them.
METRIC_DEFINITIONS: dict[str, float] = {
    # the settling band response_metrics uses by default (fraction of the step)
    "settling_band": float(inspect.signature(response_metrics).parameters["band"].default),
    "final_window": FINAL_WINDOW,
    "oscillation_deadband": OSCILLATION_DEADBAND,
    "oscillation_band": OSCILLATION_BAND,
    "corner_window": CORNER_WINDOW,
    "lag_search_step": LAG_SEARCH_STEP,
    "max_lag": MAX_LAG,
    "chatter_reversals_per_second": CHATTER_REVERSALS_PER_SECOND,
    # digits a double carries: −log10 of its machine epsilon
    "double_precision_digits": float(-np.log10(np.finfo(float).eps)),
}

#: Keys of the robustness campaign left out of a study: wall-clock timings (they would make two
#: builds differ) and the raw Monte-Carlo draws (too long to show).
ROBUSTNESS_HIDDEN_KEYS: tuple[str, ...] = ("timings", "draws")


def error_text(error: BaseException) -> str:
    """One line: the exception's type, first message line and where it was raised."""
    frames = traceback.extract_tb(error.__traceback__)
    where = ""
    if frames:
        last = frames[-1]
        where = f" (at {Path(last.filename).name}:{last.lineno} in {last.name})"
    message = str(error).strip().splitlines()[0] if str(error).strip() else ""
    return f"{type(error).__name__}: {message}{where}"


@dataclass(frozen=True)
class RunRecord:
    """What a study keeps of one scenario run (``results.json`` ``scenarios.<s>.<c>``).

    Attributes
    ----------
    status : {"ok", "failed"}
    error : str or None
    diverged : bool
    divergence_time : float or None
        s.
    solver_failures : int
    measurement_faults : int
        Controller samples with a non-finite measurement (sensor faults, held over).
    chattering : bool
        The thrust reverses more than 50 times a second.
    thrust_limits : list or None
        [low, high], N.
    controller_step, plant_step : float
        s.
    settings : dict
        The controller's own report of its settings.
    metrics : dict
        :func:`~quadanalysis.run_metrics.result_metrics` plus the claim metrics.
    physical_limits : dict
        :func:`~quadanalysis.physical_limits.physical_limits` of the applied thrust.
    """

    status: str
    error: str | None = None
    diverged: bool = False
    divergence_time: float | None = None
    solver_failures: int = 0
    measurement_faults: int = 0
    chattering: bool = False
    thrust_limits: Any = None
    controller_step: float | None = None
    plant_step: float | None = None
    settings: dict[str, Any] = field(default_factory=dict)
    metrics: dict[str, float] = field(default_factory=dict)
    physical_limits: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        if self.status != "ok":
            return {"status": self.status, "error": self.error}
        return {
            "status": self.status,
            "error": self.error,
            "diverged": self.diverged,
            "divergence_time": self.divergence_time,
            "solver_failures": self.solver_failures,
            "measurement_faults": self.measurement_faults,
            "chattering": self.chattering,
            "thrust_limits": self.thrust_limits,
            "controller_step": self.controller_step,
            "plant_step": self.plant_step,
            "settings": self.settings,
            "metrics": self.metrics,
            "physical_limits": self.physical_limits,
        }


@dataclass(frozen=True, eq=False)
class ScenarioRun:
    """One controller on one scenario: the simulated run (None if it failed) and its record."""

    scenario: str
    controller: str
    result: SimulationResult | None
    record: RunRecord


@dataclass(frozen=True, eq=False)
class Study:
    """Everything a report shows, computed once.

    Attributes
    ----------
    settings : Settings
    provenance : dict
    parameters : dict
        Rows (name, value, unit, origin, source) and derived quantities.
    table1 : dict
        Table 1 as published.
    table1_comparison : dict
        Published against used values.
    open_loop : dict
        Fig 3 label → run.
    runs : dict
        Scenario → controller → :class:`ScenarioRun` (registry order).
    stability : StabilityEvidence or None
    robustness : dict or None
        The campaign's data (None when left out or failed).
    claims : list of dict or None
        Verdicts of :func:`quadanalysis.paper.evaluate_claims`.
    sections : dict
        Part → ``{"status": "ok" | "failed", "error": str | None}``.
    limited : dict or None
        Scenario → name → :class:`ScenarioRun` of the Fig 4-9 runs with 0 ≤ U1 ≤ U1_max: the
        paper's three laws, and the practical SMC variant (:func:`practical_smc`).
    sensitivity : dict or None
        The verdicts over the sensitivity variants
        (:func:`quadanalysis.sensitivity.sensitivity_table`).
    """

    settings: Settings
    provenance: dict[str, Any]
    parameters: dict[str, Any]
    table1: dict[str, Any]
    table1_comparison: dict[str, Any]
    open_loop: dict[str, SimulationResult] | None
    runs: dict[str, dict[str, ScenarioRun]]
    stability: StabilityEvidence | None
    stability_data: dict[str, Any] | None
    robustness: dict[str, Any] | None
    claims: list[dict[str, Any]] | None
    sections: dict[str, dict[str, Any]]
    include_robustness: bool = True
    crosscheck: dict[str, Any] | None = None
    limited: dict[str, dict[str, ScenarioRun]] | None = None
    sensitivity: dict[str, Any] | None = None

    def result(self, scenario: str, controller: str) -> SimulationResult | None:
        """The run of ``controller`` on ``scenario`` (None if it failed)."""
        return self.runs[scenario][controller].result

    @property
    def limited_practical(self) -> dict[str, Any] | None:
        """The practical SMC variant among the limited runs (:func:`practical_smc`)."""
        return practical_smc(self.settings) if self.limited else None

    def limited_result(self, scenario: str, name: str) -> SimulationResult | None:
        """The run of ``name`` on ``scenario`` with thrust limits (None if absent or failed)."""
        run = (self.limited or {}).get(scenario, {}).get(name)
        return None if run is None else run.result

    def to_dict(self) -> dict[str, Any]:
        """The study as JSON-ready data (``results.json`` less ``figures``)."""
        out = self._data()
        out["claims"] = self.claims
        if self.sensitivity is not None:
            out["sensitivity"] = self.sensitivity
        out["summary"] = _summary(out, self.sections)
        return out

    def _data(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "provenance": self.provenance,
            "controllers": {
                name: {
                    "label": spec.label,
                    "colour": spec.colour,
                    "in_paper": spec.in_paper,
                    "table1_key": spec.table1_key,
                    "description": spec.description,
                }
                for name, spec in REGISTRY.items()
            },
            "scenario_definitions": {name: spec.to_dict() for name, spec in SCENARIOS.items()},
            "simulation": dict(self.settings.simulation),
            "parameters": self.parameters,
            "table1": self.table1,
            "table1_comparison": self.table1_comparison,
            "open_loop": (
                {
                    _open_loop_key(label): _open_loop_entry(label, run)
                    for label, run in self.open_loop.items()
                }
                if self.open_loop is not None
                else {}
            ),  # fmt: skip
            "scenarios": {
                scenario: {name: run.record.to_dict() for name, run in group.items()}
                for scenario, group in self.runs.items()
            },
            "stability": self.stability_data,
            "sections": {name: dict(state) for name, state in self.sections.items()},
            "metric_definitions": dict(METRIC_DEFINITIONS),
            "limited": _limited_data(self.settings, self.limited),
        }
        if self.include_robustness:
            out["robustness"] = self.robustness
        out["crosscheck"] = self.crosscheck
        return out


# --------------------------------------------------------------------------- parts
def practical_smc(settings: Settings) -> dict[str, Any] | None:
    """The practical variant of the SMC run beside the paper's law under thrust limits.

    The paper's sgn law chatters at the sample rate; its practical form replaces sgn(s) by
    tanh(s/φ), a boundary layer of the configured width φ. None when the configured law
    already has a boundary layer (it is then the practical one).

    Returns
    -------
    dict or None
        ``name`` (its key in the limited runs), ``switching``, ``boundary_layer`` (m/s).
    """
    smc = settings.controllers["smc"]
    if smc.switching != "sgn":
        return None
    return {"name": "smc-tanh", "switching": "tanh", "boundary_layer": smc.boundary_layer}


def _limited_runs(runner: Runner, say: Callable[[str], None]) -> dict[str, dict[str, ScenarioRun]]:
    variant = practical_smc(runner.settings)
    out: dict[str, dict[str, ScenarioRun]] = {}
    for scenario in LIMITED_SCENARIOS:
        out[scenario] = {}
        names: list[tuple[str, str, dict[str, Any]]] = [(n, n, {}) for n in PAPER_CONTROLLERS]
        if variant is not None:
            names.append((variant["name"], "smc", {"switching": variant["switching"],
                          "boundary_layer": variant["boundary_layer"]}))  # fmt: skip
        for key, controller, options in names:
            say(f"simulate {key} on {scenario} with thrust limits")
            try:
                result = runner.run(controller, scenario, saturate=True, **options)
                record = _record(result)
            except Exception as error:
                result, record = None, RunRecord(status="failed", error=error_text(error))
            out[scenario][key] = ScenarioRun(scenario, key, result, record)
    return out


def _limited_data(
    settings: Settings, limited: dict[str, dict[str, ScenarioRun]] | None
) -> dict[str, Any] | None:
    if limited is None:
        return None
    return {
        "thrust_limits": [0.0, settings.vehicle.U1_max],
        "practical_smc": practical_smc(settings),
        "scenarios": {
            scenario: {name: run.record.to_dict() for name, run in group.items()}
            for scenario, group in limited.items()
        },
    }


def with_limited_runs(data: dict[str, Any], practical: bool = False) -> dict[str, Any] | None:
    """``data`` (results) with the Fig 4-9 runs replaced by their thrust-limited runs: the
    paper's laws, or with ``practical`` the SMC replaced by its practical variant. None when
    the study has no limited runs."""
    limited = data.get("limited")
    if not limited:
        return None
    scenarios = {s: dict(group) for s, group in data["scenarios"].items()}
    variant = limited.get("practical_smc")
    for scenario, group in limited["scenarios"].items():
        for name in PAPER_CONTROLLERS:
            if name in group:
                scenarios[scenario][name] = group[name]
        if practical and variant is not None and variant["name"] in group:
            scenarios[scenario]["smc"] = group[variant["name"]]
    return {**data, "scenarios": scenarios}


def _parameters(settings: Settings) -> dict[str, Any]:
    vehicle = settings.vehicle
    default = QuadParams()
    preset = QuadParams.preset(settings.vehicle_preset)
    rows = []
    for name, (long_name, unit) in PARAMETER_UNITS.items():
        value = getattr(vehicle, name)
        base_source = PARAMETER_SOURCES.get(name, "")
        if math.isclose(value, getattr(default, name), rel_tol=1e-12):
            source = base_source
        elif math.isclose(value, getattr(preset, name), rel_tol=1e-12):
            source = f"our assumption: vehicle preset {settings.vehicle_preset!r}"
        else:
            source = "this run's configuration file"
        from_paper = source.lower().startswith("paper")
        rows.append(
            {
                "name": name,
                "long_name": long_name,
                "unit": unit,
                "value": value,
                "origin": "from the paper" if from_paper else "our assumption",
                "source": source,
            }
        )
    derived = {
        "hover_thrust": vehicle.hover_thrust,
        "hover_rotor_speed": vehicle.hover_rotor_speed,
        **{
            name: getattr(vehicle, name)
            for name in ("a1", "a2", "a3", "a4", "a5", "b1", "b2", "b3")
        },  # fmt: skip
    }
    return {"rows": rows, "derived": derived}


def _table1_comparison(runner: Runner) -> dict[str, Any]:
    table = load_table1()
    names = table.get("paper_name", {})
    rows = []
    errors = {}
    for controller in CONTROLLER_NAMES:
        key = REGISTRY[controller].table1_key
        if key is None:
            continue
        try:
            settings = runner.controller(controller).settings()
        except Exception as error:  # a controller that cannot be built is shown as failed
            settings = {}
            errors[controller] = error_text(error)
        for name, paper_value in table[key].items():
            used = settings.get(name)
            used = float(used) if isinstance(used, int | float) and not isinstance(
                used, bool) else used  # fmt: skip
            rows.append(
                {
                    "controller": controller,
                    "key": name,
                    "paper_name": names.get(name, name),
                    "paper_value": paper_value,
                    "used_value": used,
                    "same": used is not None and math.isclose(float(paper_value), float(used)),
                }
            )
    return {"rows": rows, "errors": errors}


def _metrics(result: SimulationResult) -> dict[str, float]:
    metrics = result_metrics(result)
    extra = extra_metrics(result.t, result.altitude, result.altitude_ref, result.scenario)
    metrics.update({key: float(value) for key, value in extra.items()})
    return metrics


def _record(result: SimulationResult) -> RunRecord:
    summary = result.summary()
    return RunRecord(
        status="ok",
        diverged=bool(result.diverged),
        divergence_time=summary["divergence_time"],
        solver_failures=summary["solver_failures"],
        measurement_faults=summary["measurement_faults"],
        chattering=is_chattering(result),
        thrust_limits=summary["thrust_limits"],
        controller_step=summary["controller_step"],
        plant_step=summary["plant_step"],
        settings=summary["controller_settings"],
        metrics=_metrics(result),
        physical_limits=physical_limits(result),
    )


def _open_loop_key(label: str) -> str:
    """Path-safe key of a Fig 3 run: ``free_fall``, ``thrust_90pct``, ``thrust_110pct``."""
    fraction = OPEN_LOOP_THRUST_FRACTIONS.get(label)
    if fraction is None:
        return "".join(ch if ch.isalnum() else "_" for ch in label).strip("_")
    return "free_fall" if fraction == 0.0 else f"thrust_{round(fraction * 100)}pct"


def _open_loop_entry(label: str, result: SimulationResult) -> dict[str, Any]:
    altitude = np.asarray(result.altitude, dtype=float)
    climb = -np.asarray(result.z_dot, dtype=float)
    finite = np.isfinite(altitude)
    last = int(np.flatnonzero(finite)[-1]) if finite.any() else 0
    thrust = float(np.asarray(result.u1)[0])
    t = float(result.t[last])
    return {
        "label": label,
        "thrust": thrust,
        "thrust_fraction_of_hover": thrust / result.params.hover_thrust,
        "diverged": bool(result.diverged),
        "divergence_time": result.summary()["divergence_time"],
        "final_time": t,
        "final_altitude": float(altitude[last]),
        "final_climb_rate": float(climb[last]),
        # h(t) = (U1/m − g) t²/2 of the hover model from rest under constant thrust, m
        "expected_final_altitude": 0.5 * (thrust / result.params.m - result.params.g) * t * t,
    }


def _shown(data: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in dict(data).items() if k not in ROBUSTNESS_HIDDEN_KEYS}


def robustness_job(settings: Settings) -> dict[str, Any]:
    """The report's robustness campaign, in this process."""
    return _shown(robustness_summary(settings))


def robustness_part_job(settings: Settings, part: str) -> dict[str, Any]:
    """One part of the report's robustness campaign (picklable: runs in a worker process)."""
    return campaign_part(settings, part)


def stability_job(settings: Settings) -> StabilityEvidence:
    """The stability evidence of the study's controllers (picklable: runs in a worker process,
    with controllers built from ``settings`` as the study's own runner builds them)."""
    return stability_evidence(runner=Runner(settings))


def crosscheck_job(settings: Settings) -> dict[str, Any]:
    """The independent cross-check against RotorPy (picklable: runs in a worker process)."""
    from quadanalysis.xval import cross_check

    return cross_check().to_dict()


def _wants_crosscheck(settings: Settings) -> bool:
    from quadanalysis.xval import rotorpy_available

    choice = settings.report.crosscheck
    return choice is True or (choice == "auto" and rotorpy_available())


def _crosscheck_entry(settings: Settings, data: dict[str, Any] | None) -> dict[str, Any]:
    from quadanalysis.xval import INSTALL_HINT, conventions, rotorpy_available

    return {
        "enabled": settings.report.crosscheck,
        "available": rotorpy_available(),
        "install": INSTALL_HINT,
        "conventions": conventions(),
        "results": data,
    }


def _summary(data: dict[str, Any], sections: dict[str, dict[str, Any]]) -> dict[str, Any]:
    claims = data.get("claims") or []
    counts = verdict_counts(claims)
    headline: dict[str, Any] = {}
    for scenario, keys in (
        ("step", ("rise_time", "settling_time", "overshoot_pct", "steady_state_error",
                  "peak_thrust")),
        ("trapezoid", ("rmse", "max_abs_error", "lag", "peak_thrust")),
    ):  # fmt: skip
        headline[scenario] = {}
        for controller, entry in data.get("scenarios", {}).get(scenario, {}).items():
            metrics = entry.get("metrics") or {}
            headline[scenario][controller] = {key: metrics.get(key) for key in keys}
    failed = sorted(name for name, s in sections.items() if s["status"] != "ok")
    diverged = sorted(
        f"{controller} on {scenario}"
        for scenario, group in data.get("scenarios", {}).items()
        for controller, entry in group.items()
        if entry.get("diverged")
    )
    return {
        "verdict_counts": counts,
        "claims_total": len(claims),
        "headline": headline,
        "failed_sections": failed,
        "diverged_runs": diverged,
        "paper_controllers": list(PAPER_CONTROLLERS),
    }


# --------------------------------------------------------------------------- the study
def run_study(
    settings: Settings,
    progress: Progress = None,
    *,
    executor: Executor | None = None,
    runner: Runner | None = None,
    before_robustness: Callable[[Study], Any] | None = None,
    before_stability: Callable[[Study, Callable[[], bool]], Any] | None = None,
) -> Study:
    """Compute everything the report shows, once.

    Parameters
    ----------
    settings : Settings
        From :func:`quadanalysis.settings.load_settings`.
    progress : callable(str), optional
        Called with a step name before each step that takes more than a moment.
    executor : concurrent.futures.Executor, optional
        Runs the stability evidence (unless ``runner`` is given), the robustness campaign and
        the sensitivity variants beside the rest (a process pool); default: in this process.
    runner : Runner, optional
        Builds the controllers and runs (default: a new one; pass one to share or inspect it).
    before_robustness : callable(Study), optional
        Called with the study so far (no robustness, no claims) before waiting for the
        robustness campaign, so that a caller can render what is ready meanwhile.
    before_stability : callable(Study, callable() -> bool), optional
        Called with the study so far (the runs, no stability evidence) while the stability
        evidence is still being computed on ``executor``, and a function that tells whether
        it is done: a caller renders what is ready meanwhile, until it is (the report's
        workers start about a second after its main process needs the evidence).

    Returns
    -------
    Study
    """
    # a runner of the caller's own may build other controllers than the settings say: its
    # stability evidence is then computed here, with it
    stability_elsewhere = executor is not None and runner is None
    runner = runner if runner is not None else Runner(settings)
    sections: dict[str, dict[str, Any]] = {}

    def part(name: str, compute: Callable[[], Any], default: Any = None) -> Any:
        try:
            value = compute()
        except Exception as error:  # shown as FAILED in the report, never a crash
            sections[name] = {"status": "failed", "error": error_text(error)}
            return default
        sections[name] = {"status": "ok", "error": None}
        return value

    def say(step: str) -> None:
        if progress is not None:
            progress(step)

    include_robustness = settings.report.robustness
    # [report] campaign: a finished campaign read from its checkpoint, not computed here
    stored_campaign = include_robustness and settings.report.campaign is not None
    # first in the workers' queue: a worker is done with it (about 1 s) before this process,
    # which runs the scenarios meanwhile, needs it; the campaign then starts a little later
    stability_pending = executor.submit(stability_job, settings) if stability_elsewhere else None
    pending = None
    if include_robustness and executor is not None and not stored_campaign:
        # the campaign's two independent parts run side by side on the workers
        pending = {
            part: executor.submit(robustness_part_job, settings, part) for part in CAMPAIGN_PARTS
        }

    crosscheck_pending = None
    wants_crosscheck = _wants_crosscheck(settings)
    if wants_crosscheck and executor is not None:
        crosscheck_pending = executor.submit(crosscheck_job, settings)
    # the sensitivity variants queue on the workers behind the campaign (or run here, last)
    from quadanalysis.sensitivity import run_variants, sensitivity_table

    variant_parts = run_variants(settings, executor.submit if executor is not None else None)

    say("provenance")
    origin = provenance(settings)
    parameters = part("parameters", lambda: _parameters(settings), {})
    table1 = part("table1", load_table1, {})
    comparison = part(
        "table1_comparison", lambda: _table1_comparison(runner), {"rows": [], "errors": {}}
    )

    say("open-loop runs (Fig. 3)")
    hover = settings.vehicle.hover_thrust
    open_loop = part(
        "open_loop",
        lambda: {
            label: runner.open_loop(fraction * hover)
            for label, fraction in OPEN_LOOP_THRUST_FRACTIONS.items()
        },
    )

    runs: dict[str, dict[str, ScenarioRun]] = {}
    for scenario in RUN_SCENARIOS:
        runs[scenario] = {}
        for controller in CONTROLLER_NAMES:
            say(f"simulate {controller} on {scenario}")
            try:
                result = runner.run(controller, scenario)
                record = _record(result)
            except Exception as error:
                result, record = None, RunRecord(status="failed", error=error_text(error))
            runs[scenario][controller] = ScenarioRun(scenario, controller, result, record)
    failed_runs = [
        f"{c} on {s}" for s in runs for c, run in runs[s].items() if run.record.status != "ok"
    ]
    sections["runs"] = {
        "status": "failed" if failed_runs else "ok",
        "error": ("failed: " + ", ".join(failed_runs)) if failed_runs else None,
    }
    limited = _limited_runs(runner, say)
    failed_limited = [
        f"{c} on {s}" for s in limited for c, run in limited[s].items() if run.record.status != "ok"
    ]
    sections["limited_runs"] = {
        "status": "failed" if failed_limited else "ok",
        "error": ("failed: " + ", ".join(failed_limited)) if failed_limited else None,
    }

    say("stability evidence")
    # the study as far as the runs: no stability evidence, robustness or claims yet
    study = Study(
        settings=settings,
        provenance=origin,
        parameters=parameters,
        table1=table1,
        table1_comparison=comparison,
        open_loop=open_loop,
        runs=runs,
        stability=None,
        stability_data=None,
        robustness=None,
        claims=None,
        sections=sections,
        include_robustness=include_robustness,
        limited=limited,
    )
    if before_stability is not None and stability_pending is not None:
        if not stability_pending.done():
            before_stability(study, stability_pending.done)

    def analyse() -> tuple[StabilityEvidence, dict[str, Any]]:
        evidence = (
            stability_pending.result()
            if stability_pending is not None
            else stability_evidence(runner=runner)
        )
        return evidence, evidence.to_dict()

    evidence, stability_data = part("stability", analyse, (None, None))

    study = replace(study, stability=evidence, stability_data=stability_data)
    if before_robustness is not None:
        before_robustness(study)

    robustness = None
    if include_robustness:
        say("robustness campaign" + (" (in a second process)" if pending else ""))
        robustness = part(
            "robustness",
            lambda: (
                _shown(report_campaign(settings))
                if stored_campaign
                else _shown(merge_campaign_parts({p: f.result() for p, f in pending.items()}))
                if pending is not None
                else robustness_job(settings)
            ),
        )

    crosscheck = None
    if wants_crosscheck:
        say("independent cross-check (RotorPy)")
        crosscheck = part(
            "crosscheck",
            lambda: (
                crosscheck_pending.result()
                if crosscheck_pending is not None
                else crosscheck_job(settings)
            ),
        )
    study = Study(
        **{
            **study.__dict__,
            "robustness": robustness,
            "crosscheck": _crosscheck_entry(settings, crosscheck),
        }
    )
    say("claims")
    data = study._data()
    claims = part("claims", lambda: _claims(data))
    say("sensitivity of the verdicts")
    sensitivity = part(
        "sensitivity",
        lambda: sensitivity_table(
            settings, data, claims or [], {label: get() for label, get in variant_parts.items()}
        ),
    )
    return Study(**{**study.__dict__, "claims": claims, "sensitivity": sensitivity})


def _claims(data: dict[str, Any]) -> list[dict[str, Any]]:
    """The claims judged on the study, with their verdicts under thrust limits beside."""
    under: dict[str, dict[str, str]] = {}
    for setting, practical in (("paper_laws", False), ("practical_smc", True)):
        variant = with_limited_runs(data, practical)
        if variant is None or (practical and not (data["limited"] or {}).get("practical_smc")):
            continue
        for claim in evaluate_claims(variant):
            under.setdefault(claim["id"], {})[setting] = claim["verdict"]
    rows = []
    for claim in evaluate_claims(data):
        row = dict(claim)
        for key in ("id", "quote", "section", "figure", "verdict", "evidence", "explanation"):
            row.setdefault(key, None)
        row["under_limits"] = under.get(claim["id"], {})
        rows.append(row)
    return rows
