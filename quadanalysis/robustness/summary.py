"""Everything the report needs about robustness, as plain JSON-ready data, and its verdict.

:func:`run_campaign` (the CLI's ``quadanalysis robustness``) and :func:`robustness_summary` (the
report, fewer samples by default) return the same structure:

``settings``
    The validated ``[robustness]`` section.
``summary.<controller>``
    Monte-Carlo ``success_rate`` (no divergence AND settled in the band by the end),
    ``diverged_rate``, ``settled_rate``, ``within_overshoot_rate``, ``pass_rate`` (settled and
    within the overshoot limit), and ``{median, p5, p95, min, max, n, unit}`` of
    ``settling_time``, ``overshoot_pct``, ``rmse``, ``peak_thrust``, ``time_at_limit``,
    ``control_total_variation``.
``draws``
    Distribution of the drawn parameters.
``sweeps.<parameter>``
    ``values``, and per controller ``first_failure`` ({value, criterion} or None), tolerated
    range, per-value metrics; ``sweeps.mass.pid.stability`` and ``sweeps.motor_lag.pid.stability``
    the simulated instability onset against the analytic bounds.
``coupled``
    6-DOF altitude losses per controller and case.
``effects``
    Which effect drives the failures: per controller, the failure rate across the range of every
    drawn parameter (:func:`~quadanalysis.robustness.chunks.effect_breakdown`).
``completed_samples``, ``failures``
    Draws whose results the statistics use, and the chunks that failed (``draws`` [first,
    last], ``error``); ``failures`` is empty and ``completed_samples == samples`` unless a chunk
    raised.
``verdict``
    ``smc_most_robust`` and the comparisons it rests on, with the cost beside it.
``timings``
    What depends on the machine and the executor, never on the numbers: wall time of each
    part, s (``monte_carlo`` over its chunks and ``monte_carlo_cpu`` their CPU time,
    ``sweeps``, ``stability_bounds``, ``coupled``, ``elapsed_s`` for the whole campaign), and
    ``executor`` (``kind``, ``workers``, ``scheduler``, ``chunk_size``, ``chunks``,
    ``checkpoint``, ``resumed_draws``, ``peak_rss_mb`` of the busiest worker).

The Monte-Carlo draws run in chunks (:mod:`~quadanalysis.robustness.chunks`) on an executor
(:mod:`~quadanalysis.robustness.executors`: this process, local processes or Dask), beside the
fixed parts (sweeps, PID stability bounds, coupled study) as tasks of their own, and can be kept
in a checkpoint directory (:mod:`~quadanalysis.robustness.checkpoint`). Everything but
``timings`` is identical for any executor, number of workers and chunk size.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from quadanalysis.controllers.registry import CONTROLLER_NAMES, PAPER_CONTROLLERS
from quadanalysis.robustness.campaign import progress_bar, simulate_jobs
from quadanalysis.robustness.checkpoint import open_store
from quadanalysis.robustness.chunks import (
    CampaignPlan,
    ChunkResult,
    aggregate,
    auto_chunk_size,
    run_chunk,
    with_robustness,
)
from quadanalysis.robustness.coupled import coupled_study
from quadanalysis.robustness.executors import Task, TaskFailure, make_executor
from quadanalysis.robustness.settings import RobustnessSettings, robustness_settings
from quadanalysis.robustness.sweeps import pid_stability_sweeps, sweep_jobs, sweep_tables
from quadanalysis.runs import Runner, as_runner
from quadanalysis.settings import Settings
from quadanalysis.simulate import _jsonable

__all__ = [
    "ALTITUDE_TOLERANCE",
    "CAMPAIGN_PARTS",
    "CAMPAIGN_TASKS",
    "TOLERANCE_RULES",
    "coupled_offsets",
    "campaign_part",
    "campaign_task",
    "format_campaign_notes",
    "format_campaign",
    "merge_campaign_parts",
    "robustness_summary",
    "robustness_verdict",
    "run_campaign",
]

#: The independent parts of :func:`robustness_summary`, for running them side by side.
CAMPAIGN_PARTS: tuple[str, ...] = ("monte_carlo", "coupled")

Progress = Callable[[str], None] | None


def run_campaign(
    config: Settings | Runner | None = None,
    samples: int | None = None,
    progress: Progress = None,
    *,
    sweeps: bool = True,
    coupled: bool = True,
    controllers: tuple[str, ...] = CONTROLLER_NAMES,
    workers: int | None = None,
    scheduler: str | None = None,
    checkpoint: str | None = None,
    chunk_size: int | None = None,
) -> dict[str, Any]:
    """The robustness campaign: Monte-Carlo, sweeps, coupled 6-DOF runs and the verdict.

    Parameters
    ----------
    config : Config, optional
        Vehicle, controllers and the ``[robustness]`` section (default: the defaults).
    samples : int, optional
        Monte-Carlo draws per controller; default ``[robustness] samples`` (1000).
    progress : callable(str), optional
        Called with "campaign ..." lines: the fixed parts as they finish and a bar over the
        chunks with draws per second and the time left (a line ending in "%").
    sweeps, coupled : bool
        Include the sweeps (and PID stability bounds) and the 6-DOF study.
    controllers : tuple of str
    workers, scheduler, checkpoint, chunk_size : optional
        How to run it (default: the ``[robustness]`` keys of the same names): local worker
        processes (1: this process), a Dask scheduler address or "local", a checkpoint
        directory (resumed if it holds this campaign), draws per chunk. None of them changes
        a number outside ``timings``.

    Returns
    -------
    dict
        JSON-ready (module docstring for the keys).

    Raises
    ------
    ValueError
        For an invalid ``[robustness]`` key or value, an executor that cannot be had or a
        checkpoint of another campaign (the message names it).
    """
    runner = as_runner(config)
    settings = robustness_settings(runner.settings)
    samples = settings.samples if samples is None else samples
    execution = _Execution.of(settings, workers, scheduler, checkpoint, chunk_size)
    return _campaign(runner, settings, samples, progress, sweeps, coupled, controllers, execution)


def robustness_summary(
    config: Settings | Runner | None = None,
    samples: int | None = None,
    progress: Progress = None,
    **options: Any,
) -> dict[str, Any]:
    """:func:`run_campaign` for the report: ``samples`` defaults to ``report_samples`` (200).

    It runs in this process and in memory whatever ``[robustness] workers``, ``scheduler`` and
    ``checkpoint`` say (those are for the command's large campaigns; the report reads one of
    those with ``[report] campaign``). ``options``: ``sweeps``, ``coupled``, ``controllers``.
    """
    runner = as_runner(config)
    settings = robustness_settings(runner.settings)
    samples = settings.report_samples if samples is None else samples
    options.setdefault("sweeps", True)
    options.setdefault("coupled", True)
    options.setdefault("controllers", CONTROLLER_NAMES)
    parts = (options.pop("sweeps"), options.pop("coupled"), options.pop("controllers"))
    if options:
        raise TypeError(f"robustness_summary() got unexpected options {sorted(options)}")
    return _campaign(runner, settings, samples, progress, *parts, _Execution.in_process())


def campaign_part(
    config: Settings | Runner | None, part: str, samples: int | None = None
) -> dict[str, Any]:
    """One independent part of :func:`robustness_summary` (for the report's worker processes).

    ``"monte_carlo"``: the Monte-Carlo draws; ``"coupled"``: the sweeps and the theory lines,
    the PID stability-bound sweeps and the 6-DOF study. The two take about the same time
    (1.2 s and 1.6 s with the defaults; with the sweeps beside the draws the first took 2.5 s
    and held back the report's HTML). :func:`merge_campaign_parts` joins them into exactly
    what :func:`robustness_summary` returns (a test checks it, byte for byte).
    """
    runner = as_runner(config)
    settings = robustness_settings(runner.settings)
    samples = settings.report_samples if samples is None else samples
    if part == "monte_carlo":
        alone = replace(settings, stability_check=False)
        execution = _Execution.in_process()
        data = _campaign(runner, alone, samples, None, False, False, CONTROLLER_NAMES, execution)
        data["settings"] = settings.to_dict()
        return data
    if part == "coupled":
        out: dict[str, Any] = {"timings": {}}
        whole = with_robustness(runner.settings, settings)
        if settings.stability_check:
            _require_pid_bounds(runner)  # before the work, not after it
        tasks = [t for t in CAMPAIGN_TASKS if t != "stability_bounds" or settings.stability_check]
        for task in tasks:  # "sweeps" gives sweeps and theory, the others a key of their name
            data = campaign_task(whole, task, CONTROLLER_NAMES)
            out["timings"].update(data.pop("timings"))
            out.update(data)
        return _jsonable(out)
    raise ValueError(f"part={part!r} is unknown (allowed: {', '.join(CAMPAIGN_PARTS)})")


def _with_pid_bounds(table: dict[str, Any], bounds: dict[str, Any]) -> None:
    """Put the PID stability-bound sweeps into the sweep table, beside the mass and motor-lag
    sweeps they bound."""
    table["mass"]["pid"]["stability"] = bounds["mass"]
    table["motor_lag"]["pid"]["stability"] = bounds["motor_lag"]


def merge_campaign_parts(parts: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The campaign of :func:`robustness_summary` from its :func:`campaign_part` results."""
    draws, extra = parts["monte_carlo"], parts["coupled"]
    timings = {**draws.get("timings", {}), **extra.get("timings", {})}
    # the keys in the order robustness_summary gives them: results.json's bytes
    out = {key: value for key, value in draws.items() if key not in ("verdict", "timings")}
    table = extra["sweeps"]
    if "bounds" in extra:
        _with_pid_bounds(table, extra["bounds"])
    out["sweeps"], out["theory"] = table, extra["theory"]
    out["coupled"] = extra["coupled"]
    out["verdict"] = robustness_verdict(out)
    out["timings"] = timings
    return _jsonable(out)


#: The fixed parts of a campaign that run as tasks beside its chunks (:func:`campaign_task`).
CAMPAIGN_TASKS: tuple[str, ...] = ("sweeps", "stability_bounds", "coupled")


def campaign_task(settings: Settings, part: str, controllers: tuple[str, ...]) -> dict[str, Any]:
    """One fixed part of a campaign, JSON-ready, with its wall time under ``timings`` (s).

    A pure function of its arguments (picklable, for any executor): ``"sweeps"`` gives
    ``sweeps`` (every sweep, the controllers' values batched together) and ``theory``;
    ``"stability_bounds"`` the PID stability-bound sweeps (``bounds``); ``"coupled"`` the 6-DOF
    study. ``settings.robustness`` is the campaign's section.
    """
    runner = Runner(settings)
    robustness = settings.robustness
    start = time.perf_counter()
    out: dict[str, Any]
    if part == "sweeps":
        jobs = sweep_jobs(robustness, controllers=controllers)
        table = sweep_tables(robustness, jobs, simulate_jobs(runner, jobs))
        out = {"sweeps": table, "theory": _theory(runner)}
    elif part == "stability_bounds":
        out = {"bounds": pid_stability_sweeps(runner)}
    elif part == "coupled":
        out = {"coupled": coupled_study(runner, robustness, controllers=controllers)}
    else:
        raise ValueError(f"part={part!r} is unknown (allowed: {', '.join(CAMPAIGN_TASKS)})")
    out["timings"] = {part: time.perf_counter() - start}
    return _jsonable(out)


class _Execution:
    """How a campaign runs (workers, scheduler, checkpoint, chunk size) and where each came
    from, for messages: the flag if the caller gave it, else the ``[robustness]`` key."""

    def __init__(self, **values: tuple[Any, str]) -> None:
        self.values = values

    @classmethod
    def of(
        cls,
        settings: RobustnessSettings,
        workers: int | None,
        scheduler: str | None,
        checkpoint: str | None,
        chunk_size: int | None,
    ) -> _Execution:
        given = {"workers": workers, "scheduler": scheduler, "checkpoint": checkpoint,
                 "chunk_size": chunk_size}  # fmt: skip
        values = {}
        for key, value in given.items():
            flag = "--" + key.replace("_", "-")
            if value is None:
                value, flag = getattr(settings, key), f"config key [robustness] {key}"
            values[key] = (value, flag)
        return cls(**values)

    @classmethod
    def in_process(cls) -> _Execution:
        """This process, in memory (the report's campaigns: small, and run in a report
        worker already)."""
        where = "the report's campaign"
        return cls(workers=(1, where), scheduler=(None, where), checkpoint=(None, where),
                   chunk_size=(None, where))  # fmt: skip

    def value(self, key: str) -> Any:
        return self.values[key][0]

    def flag(self, key: str) -> str:
        return self.values[key][1]


def _campaign(
    config: Runner,
    settings: RobustnessSettings,
    samples: int,
    progress: Progress,
    sweeps: bool,
    coupled: bool,
    controllers: tuple[str, ...],
    execution: _Execution | None = None,
) -> dict[str, Any]:
    """The campaign on ``execution``'s executor and store (see :func:`run_campaign`)."""
    if not (isinstance(samples, int) and not isinstance(samples, bool) and samples >= 1):
        raise ValueError(f"samples={samples!r} is invalid: must be an integer >= 1")
    if sweeps and settings.stability_check and "pid" in controllers:
        _require_pid_bounds(config)  # before the work, not after it
    began = time.perf_counter()
    execution = execution or _Execution.in_process()
    whole = with_robustness(config.settings, settings)
    executor = make_executor(
        samples,
        workers=execution.value("workers"),
        scheduler=execution.value("scheduler"),
        workers_flag=execution.flag("workers"),
        scheduler_flag=execution.flag("scheduler"),
    )
    with executor:
        size = execution.value("chunk_size") or auto_chunk_size(samples, executor.workers)
        plan = CampaignPlan(whole, samples, tuple(controllers), size)
        store = open_store(plan, execution.value("checkpoint"), execution.flag("checkpoint"))
        try:
            if store.chunk_size != plan.chunk_size:  # a resumed checkpoint keeps its chunks
                plan = CampaignPlan(whole, samples, plan.controllers, store.chunk_size, plan.hash)
            wanted = []
            if sweeps:
                wanted.append("sweeps")
                if settings.stability_check and "pid" in controllers:
                    wanted.append("stability_bounds")
            if coupled:
                wanted.append("coupled")
            out, failures, timings = _execute(plan, store, executor, wanted, progress)
        finally:
            store.close()
    parts = out.pop("parts")
    result: dict[str, Any] = {
        "samples": samples,
        "seed": settings.seed,
        "settings": settings.to_dict(),
        "summary": out["summary"],
        "draws": out["draws"],
        "effects": out["effects"],
        "completed_samples": out["completed_samples"],
        "failures": failures,
    }
    if sweeps and "sweeps" in parts:
        table = parts["sweeps"]["sweeps"]
        if "stability_bounds" in parts:
            _with_pid_bounds(table, parts["stability_bounds"]["bounds"])
        result["sweeps"] = table
        result["theory"] = parts["sweeps"]["theory"]
    if coupled and "coupled" in parts:
        result["coupled"] = parts["coupled"]["coupled"]
    result["verdict"] = robustness_verdict(result)
    result = _jsonable(result)
    if not failures:
        store.finish(result)
    timings["elapsed_s"] = time.perf_counter() - began
    timings["executor"] = {
        **executor.describe(),
        "chunk_size": plan.chunk_size,
        "chunks": len(plan.chunks()),
        "checkpoint": None if store.directory is None else str(store.directory),
        "resumed_draws": store.resumed_draws,
        "peak_rss_mb": timings.pop("peak_rss_mb", None),
    }
    result["timings"] = _jsonable(timings)
    return result


def _execute(
    plan: CampaignPlan,
    store: Any,
    executor: Any,
    wanted: list[str],
    progress: Progress,
) -> tuple[dict[str, Any], list[dict[str, Any]], dict[str, Any]]:
    """Run the missing chunks and parts of ``plan`` on ``executor``, keep them in ``store``;
    the aggregate, the failed chunks and the timings."""
    settings, controllers = plan.settings, plan.controllers
    parts = store.parts()
    tasks = [
        Task(("part", name), campaign_task, (settings, name, controllers))
        for name in wanted
        if name not in parts
    ]
    chunks = plan.chunks()
    done = store.done_chunks()
    todo = [c for c in chunks if c.index not in done]
    tasks += [
        Task(("chunk", c.index), run_chunk, (settings, controllers, c.start, c.stop, c.index))
        for c in todo
    ]
    timings: dict[str, Any] = {}
    failures: dict[int, dict[str, Any]] = {}
    part_failures: dict[str, str] = {}
    total_draws = plan.samples
    finished_draws = store.completed_draws()
    new_draws = 0
    chunk_seconds = chunk_cpu = 0.0
    peak = 0.0
    started = time.perf_counter()
    say = progress or (lambda _line: None)
    if todo and progress is not None:
        resumed = f", {finished_draws} resumed" if finished_draws else ""
        say(f"campaign {'+'.join(controllers)}: {plan.samples} draws in {len(chunks)} chunks of "
            f"{plan.chunk_size}{resumed} on {_describe(executor)}")  # fmt: skip
    for key, outcome in executor.run(tasks):
        kind, name = key
        if kind == "part":
            if isinstance(outcome, TaskFailure):
                part_failures[name] = outcome.error
                say(f"campaign: {name.replace('_', ' ')} FAILED: {outcome.error}")
                continue
            timings.update(outcome.pop("timings", {}))
            # the same JSON round trip as a resumed part, so both give the same numbers
            outcome = json.loads(json.dumps(outcome, allow_nan=False))
            store.put_part(name, outcome)
            parts[name] = outcome
            say(f"campaign: {name.replace('_', ' ')} done")
            continue
        chunk = chunks[name]
        if isinstance(outcome, TaskFailure):
            failures[name] = {"draws": [chunk.start, chunk.stop - 1], "error": outcome.error}
            say(f"campaign: {chunk.label()} FAILED: {outcome.error}")
            continue
        if not isinstance(outcome, ChunkResult) or (outcome.start, outcome.stop) != (
            chunk.start,
            chunk.stop,
        ):  # pragma: no cover - the chunk function returns its own draws
            raise RuntimeError(f"{chunk.label()} returned another chunk's results")
        store.put_chunk(outcome)
        chunk_seconds += outcome.elapsed_s
        chunk_cpu += outcome.cpu_s
        peak = max(peak, outcome.peak_rss_mb)
        new_draws += chunk.draws
        finished_draws += chunk.draws
        if progress is not None:
            say(_progress_line(finished_draws, total_draws, new_draws, started, len(chunks),
                               len(store.done_chunks())))  # fmt: skip
    if todo:
        timings["monte_carlo"] = chunk_seconds
        timings["monte_carlo_cpu"] = chunk_cpu
    timings["peak_rss_mb"] = peak or None
    completed = store.completed_draws()
    if completed:
        out = aggregate(plan, store.column, completed)
    else:  # every chunk failed: nothing to summarise, the failures say why
        out = {"summary": {}, "draws": {}, "effects": {}}
    out["completed_samples"] = completed
    out["parts"] = parts
    listed = [failures[i] for i in sorted(failures)]
    listed += [{"part": name, "error": error} for name, error in sorted(part_failures.items())]
    return out, listed, timings


def _describe(executor: Any) -> str:
    info = executor.describe()
    if info["kind"] == "in-process":
        return "this process"
    if info["kind"] == "processes":
        return f"{info['workers']} local processes"
    return f"Dask ({info['scheduler']}, {info['workers']} workers)"


def _progress_line(
    finished: int, total: int, new: int, started: float, chunks: int, chunks_done: int
) -> str:
    """ "campaign: 12/40 chunks, 310 draws/s, 0:00:42 left [#####---] 30 %"."""
    elapsed = max(time.perf_counter() - started, 1e-9)
    rate = new / elapsed
    left = (total - finished) / rate if rate > 0 else math.inf
    clock = "?" if not math.isfinite(left) else _clock(left)
    return (
        f"campaign: {chunks_done}/{chunks} chunks, {rate:,.0f} draws/s, {clock} left "
        f"{progress_bar(finished / total)}"
    )


def _clock(seconds: float) -> str:
    seconds = int(round(seconds))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


def format_campaign_notes(campaign: dict[str, Any]) -> str:
    """The lines :func:`format_campaign` leaves out: what drives each controller's failures,
    the chunks that failed and how the campaign ran."""
    lines: list[str] = []
    effects = campaign.get("effects", {}).get("controllers", {})
    if effects:
        lines.append("Failures by effect (failure rate across each drawn range, driver first):")
        for name, entry in effects.items():
            if not entry["failures"]:
                lines.append(f"  {name:<5} no failures")
                continue
            spreads = ", ".join(
                f"{e} {entry['by_effect'][e]['spread']:.2f}" for e in entry["ranking"]
            )
            lines.append(
                f"  {name:<5} {entry['failures']} failures, driver {entry['driver'] or '-'} "
                f"(spread {spreads})"
            )
    for failure in campaign.get("failures", []):
        what = (
            f"part {failure['part']}"
            if "part" in failure
            else f"chunk: draws {failure['draws'][0]}-{failure['draws'][1]}"
        )
        lines.append(f"FAILED {what}: {failure['error']}")
    if campaign.get("failures"):
        lines.append(
            f"Statistics over {campaign['completed_samples']} of {campaign['samples']} draws"
        )
    executor = campaign.get("timings", {}).get("executor")
    if executor:
        where = executor["kind"] + (f" {executor['scheduler']}" if executor["scheduler"] else "")
        lines.append(
            f"Ran on {where}, {executor['workers']} worker(s), {executor['chunks']} chunks of "
            f"{executor['chunk_size']} draws"
            + (f", checkpoint {executor['checkpoint']}" if executor["checkpoint"] else "")
        )
    return "\n".join(lines)


def _require_pid_bounds(runner: Runner) -> None:
    """The sweeps need a stable PID loop (the same line as the command line's check)."""
    from quadanalysis.settings import pid_bounds_problem

    problem = pid_bounds_problem(runner.settings)
    if problem is not None:
        raise ValueError(problem)


def _theory(runner: Runner) -> dict[str, Any]:
    """Closed-form limits to read the sweeps against (no saturation unless stated)."""
    vehicle = runner.settings.vehicle
    m, g = vehicle.m, vehicle.g
    smc = runner.controller("smc")
    pid = runner.controller("pid")
    return {
        "thrust_capacity_force": vehicle.U1_max - m * g,
        "thrust_capacity_mass_ratio": vehicle.U1_max / (m * g),
        "smc_disturbance_force": smc.Ka * m,
        "smc_mass_ratio": (smc.Ka + g) / g,
        # Ki = 0 (a PD law) has no mass bound; Kp = 0 no lag bound of this form
        "pid_mass_bound": pid.Kd * pid.Kp / pid.Ki if pid.Ki > 0 else math.inf,
        "pid_motor_lag_bound": (
            (pid.Kp * pid.Kd - pid.Ki * m) / pid.Kp**2 if pid.Kp > 0 else math.nan
        ),
        "notes": {
            "thrust_capacity_force": "N: the largest constant force any controller can hold "
            "against with 0 ≤ U1 ≤ U1_max (U1_max − m g)",
            "thrust_capacity_mass_ratio": "m′/m above which hover needs more than U1_max",
            "smc_disturbance_force": "N: |F| < Ka m keeps the sliding mode (unsaturated)",
            "smc_mass_ratio": "m′/m < (Ka + g)/g keeps the sliding mode at rest (unsaturated)",
            "pid_mass_bound": "kg: m′ < Kd Kp/Ki (Hurwitz)",
            "pid_motor_lag_bound": "s: τ < (Kp Kd − Ki m)/Kp² (Routh)",
        },
    }


#: Differences of altitude (tilt-induced loss, offset after recovery) up to this are ties, m.
ALTITUDE_TOLERANCE = 1e-3
#: Why: the rule as the report prints it, per kind of measure.
TOLERANCE_RULES: dict[str, str] = {
    "success_rate": (
        "rates differing by less than the 95 % sampling uncertainty of a difference of two "
        "proportions, 1.96·√(2 p̄(1 − p̄)/n) over the n draws, are ties: the draws cannot tell "
        "them apart"
    ),
    "sweep": (
        "first failures less than one grid step of the sweep apart are ties: the sweep cannot "
        "resolve a smaller difference"
    ),
    "altitude": (
        "altitude differences up to 1 mm are ties: 0.1 % of the 1 m step, the deadband of the "
        "oscillation counts, and the size of the SMC's own chattering floor"
    ),
}
#: The last fraction of a coupled run over which the offset after recovery is averaged.
OFFSET_WINDOW = 0.2


def _reach(entry: dict[str, Any] | None) -> float:
    """Distance from nominal of a first failure (inf when none within the sweep)."""
    return math.inf if entry is None else abs(entry["value"])


def coupled_offsets(coupled: dict[str, Any]) -> dict[str, Any]:
    """Add the offset left after recovery to every case of a coupled study (in place).

    The peak loss says how far the vehicle sinks; the offset says where it ends up. Each case
    entry gains ``offset_after_recovery`` (m, the mean of h − h_d over the last
    :data:`OFFSET_WINDOW` of the run: negative below the set-point) and ``offset_drift`` (m,
    how much the least-squares line through h − h_d changes over that window: a growing
    offset is not a recovery). From the decimated series when kept, else from the final
    error alone (drift then None).
    """
    for name, cases in coupled.items():
        skipped = ("cases", "attitude", "recovery_band", "duration", "kinematics")
        if name in skipped or not isinstance(
                cases, dict):  # fmt: skip
            continue
        for entry in cases.values():
            if not isinstance(entry, dict):
                continue
            t = entry.get("t")
            error = entry.get("altitude_error")
            if t and error and len(t) >= 3:
                tt = np.asarray(t, dtype=float)
                ee = np.asarray(error, dtype=float)
                keep = tt >= tt[-1] - OFFSET_WINDOW * (tt[-1] - tt[0])
                if np.count_nonzero(keep) >= 2 and np.all(np.isfinite(ee[keep])):
                    slope = np.polyfit(tt[keep] - tt[keep][0], ee[keep], 1)[0]
                    entry["offset_after_recovery"] = float(np.mean(ee[keep])) + 0.0
                    entry["offset_drift"] = float(slope * (tt[keep][-1] - tt[keep][0])) + 0.0
                    continue
            final = entry.get("final_error")
            entry["offset_after_recovery"] = None if final is None else -float(final) + 0.0
            entry["offset_drift"] = None
    return coupled


def _grid_step(values: Any) -> float:
    grid = np.unique(np.abs(np.asarray(values or [], dtype=float)))
    steps = np.diff(grid)
    steps = steps[steps > 0.0]
    return float(np.min(steps)) if steps.size else 0.0


def _outcome(mine: float, other: float, tolerance: float, higher_is_better: bool) -> str:
    """SMC against one other controller on one measure: "better", "tie" or "worse". A
    measure that could not be computed (NaN) loses to one that could."""
    if math.isnan(mine) or math.isnan(other):
        return "tie" if math.isnan(mine) and math.isnan(other) else (
            "worse" if math.isnan(mine) else "better")  # fmt: skip
    if mine == other or (math.isfinite(mine - other) and abs(mine - other) <= tolerance):
        return "tie"
    better = mine > other if higher_is_better else mine < other
    return "better" if better else "worse"


def _comparison_label(key: str) -> str:
    """A measure of the verdict as the report names it ("sweep motor_lag reach" → "the first
    failure along the motor-lag sweep")."""
    if key == "success_rate":
        return "the Monte-Carlo success rate"
    words = key.split(" ")
    if words[0] == "sweep":
        side = {"below": " (below nominal)", "above": " (above nominal)"}.get(words[-1], "")
        return f"the first failure along the {words[1].replace('_', '-')} sweep{side}"
    if words[0] == "coupled":
        rest = " ".join(words[1:]).replace(" deg", "°")
        for measure in ("tilt-induced altitude loss", "offset after recovery"):
            if rest.endswith(measure):
                case = rest[: -len(measure)].strip()
                return f"the {measure} in the 6-DOF case {case}"
    return key.replace("_", " ")


def robustness_verdict(data: dict[str, Any]) -> dict[str, Any]:
    """The computed verdict on "SMC is the most robust" from a campaign's data.

    SMC counts as the most robust when no other of the paper's three controllers beats it on
    any measure by more than that measure's tolerance (:data:`TOLERANCE_RULES`: differences
    within it are ties, not wins) and it is strictly better than both on at least one: the
    claim compares the paper's controllers, so baselines beyond the paper (the LQR) are not in
    it. Measures: the Monte-Carlo success rate; each sweep's first-failure distance from
    nominal (both sides for the mass); for each 6-DOF case the tilt-induced altitude loss
    (loss minus the controller's level-hover loss) and the size of the offset left after
    recovery (:func:`coupled_offsets`).
    """
    summary = data["summary"]
    names = [n for n in PAPER_CONTROLLERS if n in summary]
    comparisons: dict[str, Any] = {}
    rates = {n: summary[n]["success_rate"] for n in names}
    samples = int(data.get("samples") or 0)
    comparisons["success_rate"] = {"values": rates, "higher_is_better": True,
                                   "unit": "fraction of draws", "kind": "success_rate",
                                   "samples": samples}  # fmt: skip
    for sweep in data.get("sweeps", {}):
        table = data["sweeps"][sweep]
        keys = (
            ("first_failure_below", "first_failure_above")
            if sweep == "mass"
            else ("first_failure",)
        )
        for key in keys:
            label = f"sweep {sweep} {key.replace('first_failure', '').strip('_') or 'reach'}"
            values = {n: _reach(table[n][key]) for n in names if n in table}
            comparisons[label.strip()] = {
                "values": values, "higher_is_better": True, "kind": "sweep",
                "unit": table.get("unit") or "relative", "tolerance": _grid_step(
                    table.get("values")),
            }  # fmt: skip
    coupled = data.get("coupled", {})
    if coupled:
        coupled_offsets(coupled)
    for case in coupled.get("cases", {}):
        if case == "level":
            continue
        values = {n: coupled[n][case]["tilt_induced_loss"] for n in names if n in coupled}
        comparisons[f"coupled {case} tilt-induced altitude loss"] = {
            "values": values, "higher_is_better": False, "kind": "altitude", "unit": "m",
            "tolerance": ALTITUDE_TOLERANCE,
        }  # fmt: skip
        offsets = {n: coupled[n][case].get("offset_after_recovery") for n in names
                   if n in coupled}  # fmt: skip
        if all(v is not None for v in offsets.values()):
            comparisons[f"coupled {case} offset after recovery"] = {
                "values": {n: abs(v) for n, v in offsets.items()}, "higher_is_better": False,
                "kind": "altitude", "unit": "m", "tolerance": ALTITUDE_TOLERANCE,
            }  # fmt: skip

    smc_not_worse, smc_better, smc_ties = {}, {}, {}
    for label, item in comparisons.items():
        values = item["values"]
        if "smc" not in values or len(values) < 2:
            continue
        sign = 1.0 if item["higher_is_better"] else -1.0
        outcomes = {}
        for other, value in values.items():
            if other == "smc":
                continue
            tolerance = item.get("tolerance", 0.0)
            if item["kind"] == "success_rate":
                mean = 0.5 * (values["smc"] + value)
                tolerance = (1.96 * math.sqrt(2.0 * mean * (1.0 - mean) / samples)
                             if samples else 0.0)  # fmt: skip
            outcomes[other] = _outcome(values["smc"], value, tolerance, item["higher_is_better"])
            item.setdefault("tolerances", {})[other] = tolerance
        item["outcome"] = outcomes
        item["smc_not_worse"] = all(o != "worse" for o in outcomes.values())
        item["smc_strictly_best"] = all(o == "better" for o in outcomes.values())
        item["best"] = max(values, key=lambda n: sign * values[n])
        smc_not_worse[label] = item["smc_not_worse"]
        smc_better[label] = item["smc_strictly_best"]
        smc_ties[label] = item["smc_not_worse"] and not item["smc_strictly_best"]
    for label, item in comparisons.items():
        item["label"] = _comparison_label(label)
    verdict = bool(smc_not_worse) and all(smc_not_worse.values()) and any(smc_better.values())
    cost = {
        n: {
            "control_total_variation_median": summary[n]["control_total_variation"]["median"],
            "peak_thrust_median": summary[n]["peak_thrust"]["median"],
            "time_at_limit_median": summary[n]["time_at_limit"]["median"],
        }
        for n in CONTROLLER_NAMES
        if n in summary
    }
    return {
        "smc_most_robust": verdict,
        "smc_beaten_on": [label for label, ok in smc_not_worse.items() if not ok],
        "smc_ties_on": [label for label, tie in smc_ties.items() if tie],
        "smc_strictly_best_on": [label for label, best in smc_better.items() if best],
        "comparisons": _jsonable(comparisons),
        "cost": cost,
        "tolerance_rules": dict(TOLERANCE_RULES),
        "offset_window": OFFSET_WINDOW,
        "labels": {key: item["label"] for key, item in comparisons.items()},
        "rule": "SMC is the most robust when neither other controller of the paper beats it on "
        "any measure by more than the measure's tolerance (differences within it are ties) "
        "and it is better than both on at least one; measures: Monte-Carlo success rate, "
        "every sweep's first-failure distance from nominal, and for each 6-DOF case the "
        "tilt-induced altitude loss and the offset left after recovery",
    }


def format_campaign(campaign: dict[str, Any]) -> str:
    """A readable text table of a campaign (the CLI's default output).

    The table is written by the command line's formatting
    (:func:`quadanalysis.cli_format.format_campaign_table`); this name still works.
    """
    from quadanalysis.cli_format import format_campaign_table

    return format_campaign_table(campaign)
