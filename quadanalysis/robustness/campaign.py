"""Monte-Carlo campaigns: seeded draws, vectorized batch runs, per-run metrics, statistics.

A campaign draws N off-nominal vehicles, runs each controller on them in vectorized batches of
the simulation engine (recorded every ``record_step``), and reduces each run to the step metrics
of :func:`quadanalysis.metrics.response_metrics` (the thrust figures are the engine's,
accumulated at every controller sample). :func:`monte_carlo` and the chunks keep no traces: the
metrics are folded in as the runs go (``simulate_jobs(metrics_only=True)``, the same definitions
on the same record grid; only ``rmse`` can differ from the traced value, by rounding). Every
controller sees the same draws and the same noise sequences (common random numbers).

Draw i has its own random streams, spawned from the one seed: its parameters come from
``default_rng(SeedSequence(seed, spawn_key=(i, 0)))`` (:func:`draw_seed`) and its measurement
noise from ``SeedSequence(seed, spawn_key=(i, 1))``
(:func:`~quadanalysis.robustness.wrappers.noise_seed`). A draw is therefore the same whatever
chunk, process or machine computes it, which is what lets a campaign be split into chunks
(:mod:`~quadanalysis.robustness.chunks`) with bit-identical results. (Until this definition the
N draws came from one ``default_rng(seed)`` in sequence and the noise from
``default_rng([seed, 1, i])``: the same seed now gives other, equally distributed, draws.) Every
uncertain parameter is drawn, in a fixed order, whether or not its effect is switched on, so
switching one effect off does not change the others' draws.

Batches are merged to save engine loops (the per-step cost is numpy call overhead, nearly
independent of the batch size up to a few hundred runs): :func:`simulate_jobs` runs several
jobs (a controller on a set of draws under some settings, for example a controller's
Monte-Carlo draws and its sweep values) in one batch when they agree on everything that is not
per run (plant branch, wrappers, sample time, duration, ...), and stacks different controllers
with the same sample time side by side (:class:`~quadanalysis.robustness.wrappers.
StackedControllers`). Every operation of the engine, plants and laws is elementwise across runs
and each run keeps its own noise generator, so a run's numbers do not depend on the batch it is
in; tests check the merged results against separate batches bit for bit.

Success of a run: it did not diverge AND it settled within ``settle_band`` of the final
reference by the end of the run (a finite settling time). The overshoot criterion
(``overshoot_limit_pct``) is reported beside it (``within_overshoot_rate``) and used by the
sweeps.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from quadanalysis.controllers.base import AltitudeController
from quadanalysis.controllers.registry import CONTROLLER_NAMES, REGISTRY
from quadanalysis.metrics import response_metrics
from quadanalysis.references import Step
from quadanalysis.robustness.plants import UncertainHoverPlant
from quadanalysis.robustness.settings import RobustnessSettings
from quadanalysis.robustness.wrappers import (
    DelayedOutput,
    NoiseStreams,
    NoisyMeasurement,
    StackedControllers,
)
from quadanalysis.runs import Runner, as_runner
from quadanalysis.scenarios import Scenario
from quadanalysis.simulate import SimulationResult

__all__ = [
    "Draws",
    "STAT_METRICS",
    "draw_seed",
    "draw_uncertainties",
    "nominal_draws",
    "build_plant",
    "build_controller",
    "simulate_draws",
    "BatchJob",
    "simulate_jobs",
    "split_result",
    "run_metrics",
    "distribution",
    "monte_carlo",
    "monte_carlo_jobs",
    "monte_carlo_summary",
]

#: Metrics whose distribution a campaign reports (units: s, %, m, N, s, N).
STAT_METRICS: tuple[str, ...] = (
    "settling_time",
    "overshoot_pct",
    "rmse",
    "peak_thrust",
    "time_at_limit",
    "control_total_variation",
)
METRIC_UNITS: dict[str, str] = {
    "settling_time": "s",
    "overshoot_pct": "%",
    "rmse": "m",
    "peak_thrust": "N",
    "time_at_limit": "s",
    "control_total_variation": "N",
}


@dataclass(frozen=True)
class Draws:
    """Per-run plant and measurement parameters, each an array of shape (N,).

    Attributes
    ----------
    mass_factor : ndarray
        m'/m (dimensionless).
    thrust_factor : ndarray
        b_true/b_nominal (dimensionless).
    force : ndarray
        Constant vertical force, N (positive down).
    gust : ndarray
        Gust peak force, N.
    motor_lag : ndarray
        Motor time constant, s.
    noise_scale : ndarray
        Factor on (noise_z, noise_z_dot) (dimensionless).
    run_ids : ndarray of int
        Identity of each run (selects its noise stream).
    """

    mass_factor: np.ndarray
    thrust_factor: np.ndarray
    force: np.ndarray
    gust: np.ndarray
    motor_lag: np.ndarray
    noise_scale: np.ndarray
    run_ids: np.ndarray

    def __len__(self) -> int:
        return int(self.mass_factor.shape[0])

    def subset(self, index: Any) -> Draws:
        """The draws of the runs selected by ``index`` (an index array or a slice)."""
        return Draws(**{f.name: np.atleast_1d(getattr(self, f.name)[index]) for f in fields(self)})

    @staticmethod
    def concatenate(parts: list[Draws]) -> Draws:
        """All runs of ``parts`` in order (run ids kept)."""
        return Draws(
            **{f.name: np.concatenate([getattr(p, f.name) for p in parts]) for f in fields(Draws)}
        )

    def to_dict(self) -> dict[str, list[float]]:
        return {f.name: getattr(self, f.name).tolist() for f in fields(self)}


def nominal_draws(n: int, **changes: np.ndarray) -> Draws:
    """``n`` nominal runs (m'/m = 1, k = 1, no force, gust, lag or noise), with ``changes``."""
    values = {
        "mass_factor": np.ones(n),
        "thrust_factor": np.ones(n),
        "force": np.zeros(n),
        "gust": np.zeros(n),
        "motor_lag": np.zeros(n),
        "noise_scale": np.zeros(n),
        "run_ids": np.arange(n),
    }
    for key, value in changes.items():
        values[key] = np.broadcast_to(np.asarray(value, dtype=values[key].dtype), (n,)).copy()
    return Draws(**values)


def draw_seed(seed: int, index: int) -> np.random.SeedSequence:
    """Seed of draw ``index``'s parameters: ``SeedSequence(seed, spawn_key=(index, 0))``."""
    return np.random.SeedSequence(int(seed), spawn_key=(int(index), 0))


def draw_uncertainties(
    settings: RobustnessSettings, samples: int, seed: int | None = None, *, start: int = 0
) -> Draws:
    """Draws ``start`` … ``start + samples − 1`` of the uncertain parameters (switched-off
    effects nominal).

    Parameters
    ----------
    settings : RobustnessSettings
        Ranges and the effects switched on.
    samples : int
        Number of draws, ≥ 1.
    seed : int, optional
        Default ``settings.seed``.
    start : int
        Index of the first draw (≥ 0): draw i is the same for any ``start`` and ``samples``
        that include it.

    Returns
    -------
    Draws
        Uniform draws in the configured ranges; draw i takes, from its own generator
        ``default_rng(draw_seed(seed, i))``, one uniform for each of mass, thrust factor,
        force (N), gust (N) and motor lag (s), in that order (each drawn even when its effect
        is off, then replaced by the nominal value). ``run_ids`` are the draw indices (they
        select each run's noise stream).
    """
    if not (isinstance(samples, int) and samples >= 1):
        raise ValueError(f"samples={samples!r} must be an integer >= 1")
    if not (isinstance(start, int) and start >= 0):
        raise ValueError(f"start={start!r} must be an integer >= 0")
    s = settings
    seed = s.seed if seed is None else seed
    ranges = (s.mass_range, s.thrust_factor_range, s.disturbance_force, s.gust_amplitude,
              s.motor_lag)  # fmt: skip
    low = np.array([r[0] for r in ranges])
    high = np.array([r[1] for r in ranges])
    values = np.empty((samples, len(ranges)))
    for row, index in enumerate(range(start, start + samples)):
        values[row] = np.random.default_rng(draw_seed(seed, index)).uniform(low, high)
    on = s.enabled
    return Draws(
        mass_factor=1.0 + values[:, 0] if on("mass") else np.ones(samples),
        thrust_factor=1.0 + values[:, 1] if on("thrust_factor") else np.ones(samples),
        force=values[:, 2].copy() if on("disturbance") else np.zeros(samples),
        gust=values[:, 3].copy() if on("gust") else np.zeros(samples),
        motor_lag=values[:, 4].copy() if on("motor_lag") else np.zeros(samples),
        noise_scale=np.full(samples, 1.0 if on("noise") else 0.0),
        run_ids=np.arange(start, start + samples),
    )


def build_plant(
    config: Runner | Any, draws: Draws, settings: RobustnessSettings
) -> UncertainHoverPlant:
    """The batch plant for ``draws`` (the lag state only if some run has τ > 0)."""
    vehicle = as_runner(config).settings.vehicle
    lag = draws.motor_lag if np.any(draws.motor_lag > 0.0) else None
    return UncertainHoverPlant(
        vehicle,
        mass=vehicle.m * draws.mass_factor,
        thrust_factor=draws.thrust_factor,
        force=draws.force,
        gust_amplitude=draws.gust,
        gust_start=settings.gust_start,
        gust_period=settings.gust_period,
        motor_lag=lag,
    )


def build_controller(
    config: Runner | Any,
    name: str,
    draws: Draws,
    settings: RobustnessSettings,
    *,
    seed: int | None = None,
    streams: NoiseStreams | None = None,
    **overrides: Any,
) -> AltitudeController:
    """Controller ``name`` on its nominal model, wrapped for delay and measurement noise.

    ``settings.sample_time`` (if set) replaces the PID and SMC sample time; the MPC keeps its
    design Δt. The noise wrapper is added only if some run has a noise scale > 0; ``streams``
    (same seed) shares its generators with other wrappers of a stacked batch.
    """
    if settings.sample_time is not None and REGISTRY[name].sample_time_overridable:
        overrides.setdefault("dt", settings.sample_time)
    law = as_runner(config).controller(name, saturate=_saturates(settings), fresh=True, **overrides)
    if settings.enabled("delay") and settings.delay_samples > 0:
        law = DelayedOutput(law, settings.delay_samples)
    scale = draws.noise_scale
    if np.any(scale > 0.0) and (settings.noise_z > 0.0 or settings.noise_z_dot > 0.0):
        law = NoisyMeasurement(
            law,
            settings.noise_z * scale,
            settings.noise_z_dot * scale,
            seed=settings.seed if seed is None else seed,
            run_ids=draws.run_ids.tolist(),
            streams=streams,
        )
    return law


def _reference(settings: RobustnessSettings) -> Step:
    return Step(final=-settings.step_height)


def _saturates(settings: RobustnessSettings) -> bool:
    return settings.saturate and settings.enabled("saturation")


def progress_bar(fraction: float, width: int = 24) -> str:
    """A text progress bar, e.g. ``[#########---------------]  38 %``."""
    fraction = min(max(fraction, 0.0), 1.0)
    filled = round(fraction * width)
    return f"[{'#' * filled}{'-' * (width - filled)}] {round(100 * fraction):3d} %"


def robustness_scenario(settings: RobustnessSettings) -> Scenario:
    """The campaign's step: a climb of ``step_height`` over ``duration``."""
    return Scenario(
        name="robustness-step",
        duration=settings.duration,
        reference=_reference(settings),
        kind="step",
        figures={},
        description=f"{settings.step_height:g} m climb, {settings.duration:g} s (robustness)",
    )


def _simulate(
    config: Runner | Any,
    law: AltitudeController,
    plant: UncertainHoverPlant,
    settings: RobustnessSettings,
    batch_size: int | None,
    progress: Callable[[float], None] | None = None,
    metrics_only: bool = False,
) -> SimulationResult:
    # metrics_only: no trace kept, the step metrics folded in as the runs go (on the same
    # record grid and with the campaign's band), so memory does not grow with the duration.
    return as_runner(config).run(
        law,
        robustness_scenario(settings),
        plant=plant,
        x0=plant.initial_state(),
        batch_size=batch_size,
        record_step=settings.record_step,
        saturate=_saturates(settings),
        progress=progress,
        record_runs=() if metrics_only else None,
        metrics=metrics_only,
        settling_band=settings.settle_band,
    )


def simulate_draws(
    config: Runner | Any,
    name: str,
    draws: Draws,
    settings: RobustnessSettings,
    *,
    single: bool = False,
    **overrides: Any,
) -> SimulationResult:
    """Run controller ``name`` on every run of ``draws`` in one vectorized batch.

    ``single=True`` (one draw only) uses the engine's single-run path instead: the same run,
    for checking that batches and single runs agree.
    """
    config = as_runner(config)
    plant = build_plant(config, draws, settings)
    if single:
        if len(draws) != 1:
            raise ValueError("single=True needs exactly one draw")
        plant = _scalar_plant(plant)
    law = build_controller(config, name, draws, settings, **overrides)
    return _simulate(config, law, plant, settings, None if single else len(draws))


@dataclass(frozen=True)
class BatchJob:
    """Controller ``name`` on ``draws`` under ``settings``: what :func:`simulate_draws` runs.

    ``label`` names the job in progress messages (for example "200 Monte-Carlo runs").
    """

    name: str
    draws: Draws
    settings: RobustnessSettings
    overrides: dict[str, Any] = field(default_factory=dict)
    label: str = ""


#: Largest batch :func:`simulate_jobs` builds by stacking different controllers (beyond a few
#: hundred runs the per-step cost grows with N and merging stops paying; memory grows too).
STACK_LIMIT = 600


def _plant_key(plant: UncertainHoverPlant) -> tuple:
    """What runs sharing one plant must agree on: the branch (expression) of its step.

    Not in the key: a gust or force switched on for some runs only, which adds exact zeros
    (x + 0.0 == x) to the others.
    """
    if plant.motor_lag is not None:
        return ("lag", plant.gust_start, plant.gust_period)
    return ("no lag", plant._nominal_factor, plant.gust_start, plant.gust_period)


def _noise_on(draws: Draws, settings: RobustnessSettings) -> bool:
    scale = draws.noise_scale
    return bool(np.any(scale > 0.0) and (settings.noise_z > 0.0 or settings.noise_z_dot > 0.0))


def _controller_key(job: BatchJob) -> tuple:
    """Jobs with equal keys can share one controller built on their concatenated draws."""
    s = job.settings
    noise = _noise_on(job.draws, s)
    return (
        job.name,
        repr(sorted(job.overrides.items())),
        s.sample_time if REGISTRY[job.name].sample_time_overridable else None,
        s.delay_samples if s.enabled("delay") else 0,
        (s.noise_z, s.noise_z_dot, s.seed) if noise else None,
    )


def _run_key(settings: RobustnessSettings) -> tuple:
    return (settings.duration, settings.record_step, _saturates(settings), settings.step_height)


def split_result(
    result: SimulationResult,
    index: slice,
    controller: AltitudeController | None = None,
) -> SimulationResult:
    """Runs ``index`` of a batch result as a batch result of their own.

    ``controller`` (the part's controller in a stacked batch) replaces the controller name and
    settings.
    """

    def rows(value: Any) -> Any:
        array = np.asarray(value)
        return array[index] if array.ndim else value

    changes: dict[str, Any] = {
        "state": result.state[index],
        "u": result.u[index],
        "u1_commanded": result.u1_commanded[index],
        "diverged": rows(result.diverged),
        "divergence_time": rows(result.divergence_time),
        "signals": {k: v[index] for k, v in result.signals.items()},
        "peak_thrust": rows(result.peak_thrust),
        "control_total_variation": rows(result.control_total_variation),
        "time_at_limit": rows(result.time_at_limit),
        "solver_failures": rows(result.solver_failures),
        "measurement_faults": rows(result.measurement_faults),
        "extra": dict(result.extra),
    }
    if result.metrics is not None:
        changes["metrics"] = {k: rows(v) for k, v in result.metrics.items()}
    if result.recorded_runs is not None:
        # The recorded runs that fall in ``index``, renumbered from the part's first run.
        runs = np.arange(np.asarray(result.diverged).size)[index]
        kept = np.isin(result.recorded_runs, runs)
        changes["recorded_runs"] = np.searchsorted(runs, result.recorded_runs[kept])
        for key in ("state", "u", "u1_commanded"):
            changes[key] = getattr(result, key)[kept]
        changes["signals"] = {k: v[kept] for k, v in result.signals.items()}
    if controller is not None:
        changes["controller"] = controller.name
        changes["controller_settings"] = controller.settings()
    return replace(result, **changes)


def simulate_jobs(
    config: Runner | Any,
    jobs: Sequence[BatchJob],
    *,
    stack_limit: int = STACK_LIMIT,
    progress: Callable[[str], None] | None = None,
    timings: dict[str, float] | None = None,
    metrics_only: bool = False,
) -> list[SimulationResult]:
    """Every job's result, as :func:`simulate_draws` would give it, from as few batches as can be.

    Jobs that agree on the plant's branch, the run settings and the controller's sample time
    share a batch; within it, jobs of the same controller (same wrappers and overrides) share
    one controller built on their concatenated draws, and different controllers are stacked
    side by side while the batch stays within ``stack_limit`` runs.

    Parameters
    ----------
    config : Config
    jobs : sequence of BatchJob
    stack_limit : int
        Largest batch made by stacking different controllers (1 for no stacking).
    progress : callable(str), optional
        Called with "campaign <controller>: <labels>" before each batch.
    timings : dict, optional
        Filled with the wall time of each batch, s, keyed by its controllers.
    metrics_only : bool
        Keep no traces: each result carries the step metrics folded in as the runs went
        (``result.metrics``, read by :func:`run_metrics`) and the engine's thrust figures, so
        a batch's memory is linear in its runs and independent of the duration.

    Returns
    -------
    list of SimulationResult
        One per job, in order: batch results of ``len(job.draws)`` runs.
    """
    import time

    config = as_runner(config)

    groups: dict[tuple, dict[tuple, list[int]]] = {}
    for i, job in enumerate(jobs):
        plant = build_plant(config, job.draws, job.settings)
        law = build_controller(config, job.name, job.draws, job.settings, **job.overrides)
        key = (_plant_key(plant), _run_key(job.settings), law.sample_time)
        groups.setdefault(key, {}).setdefault(_controller_key(job), []).append(i)
    results: list[SimulationResult | None] = [None] * len(jobs)
    for key, members in groups.items():
        batches: list[list[list[int]]] = []
        size = 0
        for indices in members.values():
            n = sum(len(jobs[i].draws) for i in indices)
            if batches and size + n <= stack_limit:
                batches[-1].append(indices)
                size += n
            else:
                batches.append([indices])
                size = n
        for batch in batches:
            start = time.perf_counter()
            parts: list[tuple[AltitudeController, int]] = []
            streams: dict[int, NoiseStreams] = {}  # common random numbers: one per seed
            for indices in batch:
                first = jobs[indices[0]]
                draws = Draws.concatenate([jobs[i].draws for i in indices])
                seed = first.settings.seed
                shared = streams.setdefault(seed, NoiseStreams(seed))
                law = build_controller(config, first.name, draws, first.settings,
                                       streams=shared, **first.overrides)  # fmt: skip
                parts.append((law, len(draws)))
            if progress is not None:
                names = [jobs[indices[0]].name for indices in batch]
                total = sum(n for _, n in parts)
                for name, indices in zip(names, batch, strict=True):
                    labels = " + ".join(jobs[i].label or f"{len(jobs[i].draws)} runs"
                                        for i in indices)  # fmt: skip
                    shared = (
                        f" (one batch of {total} runs: {', '.join(names)})"
                        if len(names) > 1
                        else ""
                    )
                    progress(f"campaign {name}: {labels}{shared}")
            first = jobs[batch[0][0]]
            draws = Draws.concatenate([jobs[i].draws for indices in batch for i in indices])
            plant = build_plant(config, draws, first.settings)
            if _plant_key(plant) != key[0]:  # pragma: no cover - guaranteed by the grouping
                raise AssertionError("merged plant differs from its parts")
            law = parts[0][0] if len(parts) == 1 else StackedControllers(parts)
            bar = None
            if progress is not None:
                label = "+".join(jobs[indices[0]].name for indices in batch)

                def bar(fraction: float, label: str = label) -> None:
                    progress(f"campaign {label}: {progress_bar(fraction)}")

            result = _simulate(config, law, plant, first.settings, len(draws), bar, metrics_only)
            offset = 0
            for (part_law, _), indices in zip(parts, batch, strict=True):
                for i in indices:
                    n = len(jobs[i].draws)
                    own = part_law if len(parts) > 1 else None
                    results[i] = split_result(result, slice(offset, offset + n), own)
                    offset += n
            if timings is not None:
                label = "+".join(jobs[indices[0]].name for indices in batch)
                timings[label] = timings.get(label, 0.0) + time.perf_counter() - start
    return results  # type: ignore[return-value]


def _scalar_plant(plant: UncertainHoverPlant) -> UncertainHoverPlant:
    """The same plant with its (1,)-arrays turned into floats (the engine's float path)."""

    def scalar(value: Any) -> Any:
        return float(np.asarray(value).reshape(-1)[0]) if value is not None else None

    return UncertainHoverPlant(
        plant.params,
        mass=scalar(plant.mass),
        thrust_factor=scalar(plant.thrust_factor),
        force=scalar(plant.force),
        gust_amplitude=scalar(plant.gust_amplitude),
        gust_start=plant.gust_start,
        gust_period=plant.gust_period,
        motor_lag=scalar(plant.motor_lag),
    )


def run_metrics(result: SimulationResult, settings: RobustnessSettings) -> dict[str, np.ndarray]:
    """Per-run metrics of a batch (or single) result, as (N,) arrays.

    Keys: the :data:`STAT_METRICS`, ``steady_state_error`` (m), ``max_abs_error`` (m),
    ``diverged``, ``settled``, ``within_overshoot`` and ``success`` (bool). Step metrics are on
    the altitude h = −z from h(0) to the final reference, with the band ``settle_band``; the
    thrust figures are the engine's accumulations.

    A result that carries online metrics (``simulate(metrics=True)``, for example from
    ``simulate_jobs(metrics_only=True)``) is read from those: the same definitions on the same
    record grid (on z rather than h, which changes nothing but the sign of the steady-state
    error), equal to the traced ones to rounding (~1e-15 relative).
    """
    if result.metrics is not None:
        metrics = {key: np.atleast_1d(value) for key, value in result.metrics.items()}
        # online metrics are on z = −h: only the steady-state error changes sign
        metrics["steady_state_error"] = -metrics["steady_state_error"]
    else:
        altitude = np.atleast_2d(result.altitude)
        altitude_ref = result.altitude_ref
        metrics = response_metrics(
            result.t,
            altitude,
            altitude_ref,
            np.atleast_2d(result.u1),
            hover_thrust=result.params.hover_thrust,
            limits=result.thrust_limits,
            kind="step",
            initial=altitude[:, 0],
            final=np.full(altitude.shape[0], altitude_ref[-1]),
            band=settings.settle_band,
            max_lag=0.0,
        )
    diverged = np.atleast_1d(np.asarray(result.diverged, dtype=bool))
    out: dict[str, np.ndarray] = {}
    for key in ("settling_time", "overshoot_pct", "rmse", "steady_state_error", "max_abs_error"):
        out[key] = np.asarray(metrics[key], dtype=float)
    for key in ("peak_thrust", "control_total_variation", "time_at_limit"):
        value = np.atleast_1d(np.asarray(getattr(result, key), dtype=float)).copy()
        value[diverged] = np.nan
        out[key] = value
    settled = ~diverged & np.isfinite(out["settling_time"])
    within = ~diverged & (out["overshoot_pct"] <= settings.overshoot_limit_pct)
    out["diverged"] = diverged
    out["settled"] = settled
    out["within_overshoot"] = within
    out["success"] = settled
    return out


def distribution(values: np.ndarray) -> dict[str, Any]:
    """Median, 5th and 95th percentile, min and max over the finite values, and their count."""
    values = np.asarray(values, dtype=float)
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return {"median": None, "p5": None, "p95": None, "min": None, "max": None, "n": 0}
    p5, median, p95 = np.percentile(finite, [5.0, 50.0, 95.0])
    return {
        "median": float(median),
        "p5": float(p5),
        "p95": float(p95),
        "min": float(finite.min()),
        "max": float(finite.max()),
        "n": int(finite.size),
    }


def controller_statistics(metrics: dict[str, np.ndarray]) -> dict[str, Any]:
    """Rates and distributions of one controller's campaign (JSON-ready)."""
    n = int(metrics["success"].shape[0])
    out: dict[str, Any] = {
        "samples": n,
        "success_rate": float(np.mean(metrics["success"])),
        "diverged_rate": float(np.mean(metrics["diverged"])),
        "settled_rate": float(np.mean(metrics["settled"])),
        "within_overshoot_rate": float(np.mean(metrics["within_overshoot"])),
        "pass_rate": float(np.mean(metrics["settled"] & metrics["within_overshoot"])),
    }
    for key in STAT_METRICS:
        out[key] = distribution(metrics[key])
        out[key]["unit"] = METRIC_UNITS[key]
    return out


def monte_carlo_jobs(
    settings: RobustnessSettings, samples: int, controllers: tuple[str, ...] = CONTROLLER_NAMES
) -> tuple[Draws, list[BatchJob]]:
    """The campaign's draws and one :class:`BatchJob` per controller on them."""
    draws = draw_uncertainties(settings, samples)
    label = f"{samples} Monte-Carlo runs"
    return draws, [BatchJob(name, draws, settings, label=label) for name in controllers]


def monte_carlo_summary(
    draws: Draws,
    jobs: Sequence[BatchJob],
    results: Sequence[SimulationResult],
    settings: RobustnessSettings,
) -> dict[str, Any]:
    """:func:`monte_carlo`'s output from the results of :func:`monte_carlo_jobs`' jobs."""
    out: dict[str, Any] = {}
    for job, result in zip(jobs, results, strict=True):
        stats = controller_statistics(run_metrics(result, settings))
        stats["solver_failures"] = int(np.sum(np.asarray(result.solver_failures)))
        out[job.name] = stats
    return {
        "summary": out,
        "draws": {
            "mass_factor": distribution(draws.mass_factor),
            "thrust_factor": distribution(draws.thrust_factor),
            "force": distribution(draws.force),
            "gust": distribution(draws.gust),
            "motor_lag": distribution(draws.motor_lag),
        },
    }


def monte_carlo(
    config: Runner | Any,
    settings: RobustnessSettings,
    samples: int,
    *,
    controllers: tuple[str, ...] = CONTROLLER_NAMES,
    progress: Callable[[str], None] | None = None,
    timings: dict[str, float] | None = None,
    stack_limit: int = STACK_LIMIT,
) -> dict[str, Any]:
    """The Monte-Carlo campaign of every controller on the same ``samples`` draws.

    The controllers run through :func:`simulate_jobs` (PID and SMC, same sample time, share
    one batch while it stays within ``stack_limit`` runs); ``timings`` gets each batch's wall
    time, s.

    Returns
    -------
    dict
        ``draws`` (summary of the drawn parameters) and, per controller, the output of
        :func:`controller_statistics` (success rates, distributions of :data:`STAT_METRICS`).
    """
    draws, jobs = monte_carlo_jobs(settings, samples, controllers)
    results = simulate_jobs(
        config, jobs, stack_limit=stack_limit, progress=progress, timings=timings,
        metrics_only=True,
    )  # fmt: skip
    return monte_carlo_summary(draws, jobs, results, settings)


def settings_with(settings: RobustnessSettings, **changes: Any) -> RobustnessSettings:
    """A copy of ``settings`` with fields replaced (no validation beyond the dataclass)."""
    return replace(settings, **changes)
