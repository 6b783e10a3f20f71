"""A Monte-Carlo campaign as chunks: pure functions of (settings, draw indices).

A campaign of N draws splits into chunks of consecutive draws (:meth:`CampaignPlan.chunks`).
:func:`run_chunk` computes one chunk: it draws its parameters and noise from the draws' own
streams (:func:`~quadanalysis.robustness.campaign.draw_uncertainties`), runs every controller on
them and keeps, per draw, only the reduced metrics (:data:`CONTROLLER_COLUMNS`; no traces). A
draw's numbers depend on its index alone, so any chunk size, any number of workers and any
scheduler give bit-identical columns, and :func:`aggregate` computes the same statistics from
them: exact percentiles over every draw, rates from exact counts. A chunk's batches keep no
traces (``simulate_jobs(metrics_only=True)``: the step metrics are folded in as the runs go),
so its memory is linear in its draws and independent of the duration.

Columns are named ``"<controller>.<metric>"`` and ``"draws.<parameter>"``. Per draw and
controller a chunk keeps six float64 metrics, three flags and a solver-failure count (55 bytes),
plus 40 bytes of drawn parameters; :func:`aggregate` reads one column at a time (80 MB at 1e7
draws), so its memory stays bounded when the columns live on disk
(:class:`~quadanalysis.robustness.checkpoint.CheckpointStore`).
"""

from __future__ import annotations

import hashlib
import json
import math
import resource
import sys
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from quadanalysis.robustness.campaign import (
    STAT_METRICS,
    BatchJob,
    controller_statistics,
    distribution,
    draw_uncertainties,
    run_metrics,
    simulate_jobs,
)
from quadanalysis.runs import Runner
from quadanalysis.settings import Settings
from quadanalysis.settings.robustness import RobustnessSettings

__all__ = [
    "CONTROLLER_COLUMNS",
    "DRAW_COLUMNS",
    "EFFECT_BINS",
    "EFFECT_PARAMETERS",
    "CampaignPlan",
    "ChunkResult",
    "ChunkSpec",
    "aggregate",
    "auto_chunk_size",
    "campaign_hash",
    "effect_breakdown",
    "run_chunk",
]

#: Per-draw parameter columns (``"draws.<name>"``), as :class:`~quadanalysis.robustness.
#: campaign.Draws` fields: m'/m, b_true/b, force N, gust N, motor lag s.
DRAW_COLUMNS: tuple[str, ...] = ("mass_factor", "thrust_factor", "force", "gust", "motor_lag")

#: Per-draw columns of each controller (``"<controller>.<name>"``) and their dtypes.
CONTROLLER_COLUMNS: dict[str, type] = {
    **{key: np.float64 for key in STAT_METRICS},
    "success": np.bool_,
    "diverged": np.bool_,
    "within_overshoot": np.bool_,
    "solver_failures": np.int32,
}

#: Effects a Monte-Carlo draw varies → (draw column, ``[robustness]`` range key, offset of the
#: drawn value, unit). Effects not listed (noise, delay, saturation) are the same in every
#: draw, so the draws cannot tell how much they contribute: the sweeps do.
EFFECT_PARAMETERS: dict[str, tuple[str, str, float, str]] = {
    "mass": ("mass_factor", "mass_range", 1.0, ""),
    "thrust_factor": ("thrust_factor", "thrust_factor_range", 1.0, ""),
    "disturbance": ("force", "disturbance_force", 0.0, "N"),
    "gust": ("gust", "gust_amplitude", 0.0, "N"),
    "motor_lag": ("motor_lag", "motor_lag", 0.0, "s"),
}

#: Equal-width bins of each drawn parameter's range in the per-effect breakdown.
EFFECT_BINS = 5


@dataclass(frozen=True)
class ChunkSpec:
    """Chunk ``index``: draws ``start`` … ``stop − 1``."""

    index: int
    start: int
    stop: int

    @property
    def draws(self) -> int:
        return self.stop - self.start

    def label(self) -> str:
        return f"chunk {self.index} (draws {self.start}-{self.stop - 1})"


@dataclass
class ChunkResult:
    """The reduced per-draw results of one chunk.

    Attributes
    ----------
    index, start, stop : int
        The chunk (draws ``start`` … ``stop − 1``).
    columns : dict of str to ndarray
        Per-draw columns, each of shape (stop − start,).
    elapsed_s : float
        Wall time of the chunk, s (timing only: not part of any result).
    peak_rss_mb : float
        Peak resident memory of the process that ran it, MB (timing only).
    cpu_s : float
        CPU time of the chunk, s (timing only: beside ``elapsed_s`` it tells waiting for a
        core on a busy machine from work).
    """

    index: int
    start: int
    stop: int
    columns: dict[str, np.ndarray]
    elapsed_s: float = 0.0
    peak_rss_mb: float = 0.0
    cpu_s: float = 0.0


def _peak_rss_mb() -> float:
    """Peak resident memory of this process, MB.

    Linux's ``VmHWM`` where it exists: ``ru_maxrss`` carries the parent's peak over the fork
    and exec that start a worker process, so it would report the parent's memory.
    """
    try:
        with open("/proc/self/status", encoding="ascii") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024  # kB
    except OSError:
        pass
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 2**20 if sys.platform == "darwin" else peak / 1024  # bytes there, kB here


def auto_chunk_size(samples: int, workers: int) -> int:
    """Draws per chunk when ``chunk_size`` is "auto".

    Large enough that a batch amortises the engine's per-step cost (250 draws run about 2.5
    times cheaper per draw than 50 on the numpy engine) and that a chunk's overhead (a task, a
    checkpoint file) stays small: 250 draws. With several workers, fewer (never under 100) when
    each worker would otherwise get under two chunks (load balance). Campaigns of millions of
    draws take up to 2000 draws a chunk, so that they have no more than about 64 chunks per
    worker.
    """
    workers = max(1, workers)
    size = 250 if workers == 1 else min(250, max(100, math.ceil(samples / (2 * workers))))
    if samples >= 2_000_000:
        size = min(2000, max(size, samples // (64 * workers)))
    return max(1, min(size, samples))


def campaign_hash(settings: Settings, controllers: tuple[str, ...]) -> str:
    """What a campaign's numbers depend on, hashed (SHA-256, 16 hex digits).

    The vehicle, the simulation settings, every controller's settings, the ``[robustness]``
    section less its execution keys (and less ``samples``/``report_samples``: a checkpoint
    records the number of draws beside the hash), the controllers and the package version.
    """
    from quadanalysis import __version__

    robustness = settings.robustness.to_dict()
    robustness.pop("samples")
    robustness.pop("report_samples")
    data = {
        "vehicle": settings.vehicle.to_dict(),
        "simulation": dict(settings.simulation),
        "controllers": {name: _plain(value) for name, value in settings.controllers.items()},
        "robustness": robustness,
        "campaign_controllers": list(controllers),
        "version": __version__,
    }
    text = json.dumps(data, sort_keys=True, default=repr)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def _plain(value: Any) -> Any:
    try:
        return asdict(value)
    except TypeError:
        return repr(value)


@dataclass(frozen=True)
class CampaignPlan:
    """A Monte-Carlo campaign: its settings, its draws and how they split into chunks.

    Attributes
    ----------
    settings : Settings
        The whole validated settings; ``settings.robustness`` is the campaign's section.
    samples : int
        Draws per controller.
    controllers : tuple of str
    chunk_size : int
        Draws per chunk (the last chunk may be shorter).
    """

    settings: Settings
    samples: int
    controllers: tuple[str, ...]
    chunk_size: int
    hash: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        for name, value, low in (("samples", self.samples, 1), ("chunk_size", self.chunk_size, 1)):
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= low):
                raise ValueError(f"{name}={value!r} is invalid: must be an integer >= {low}")
        if not self.hash:
            object.__setattr__(self, "hash", campaign_hash(self.settings, self.controllers))

    @property
    def robustness(self) -> RobustnessSettings:
        return self.settings.robustness

    def chunks(self) -> list[ChunkSpec]:
        """Every chunk, in draw order."""
        starts = range(0, self.samples, self.chunk_size)
        return [
            ChunkSpec(i, start, min(start + self.chunk_size, self.samples))
            for i, start in enumerate(starts)
        ]


def run_chunk(
    settings: Settings, controllers: tuple[str, ...], start: int, stop: int, index: int = 0
) -> ChunkResult:
    """Draws ``start`` … ``stop − 1`` of a campaign, every controller, reduced per draw.

    A pure function of its arguments (only ``elapsed_s`` and ``peak_rss_mb`` vary): draw i's
    parameters and noise come from its own streams, and every operation of the batch engine is
    elementwise across runs, so a draw's columns are the same in any chunk.

    Parameters
    ----------
    settings : Settings
        Validated settings; ``settings.robustness`` is the campaign's section.
    controllers : tuple of str
    start, stop : int
        First and one-past-last draw index.
    index : int
        The chunk's index (carried into the result).

    Returns
    -------
    ChunkResult
        Columns :data:`DRAW_COLUMNS` and, per controller, :data:`CONTROLLER_COLUMNS`.
    """
    began, cpu = time.perf_counter(), time.process_time()
    if not (0 <= start < stop):
        raise ValueError(f"draws {start}..{stop} are invalid: need 0 <= start < stop")
    robustness = settings.robustness
    draws = draw_uncertainties(robustness, stop - start, start=start)
    label = f"draws {start}-{stop - 1}"
    jobs = [BatchJob(name, draws, robustness, label=label) for name in controllers]
    # No traces: only the metrics leave a chunk, so its memory need not grow with the duration.
    results = simulate_jobs(Runner(settings), jobs, metrics_only=True)
    columns: dict[str, np.ndarray] = {
        f"draws.{key}": np.asarray(getattr(draws, key), dtype=np.float64) for key in DRAW_COLUMNS
    }
    n = stop - start
    for job, result in zip(jobs, results, strict=True):
        metrics = run_metrics(result, robustness)
        failures = np.broadcast_to(np.asarray(result.solver_failures), (n,))
        metrics["solver_failures"] = failures
        for key, dtype in CONTROLLER_COLUMNS.items():
            columns[f"{job.name}.{key}"] = np.ascontiguousarray(metrics[key], dtype=dtype)
    peak = _peak_rss_mb()  # with the traces still held: the chunk's own peak
    del results  # the traces: only the reduced columns leave a chunk
    return ChunkResult(
        index, start, stop, columns, time.perf_counter() - began, peak, time.process_time() - cpu
    )


class _Columns(Mapping):
    """One controller's columns, read on access (one column in memory at a time)."""

    def __init__(self, column: Callable[[str], np.ndarray], name: str) -> None:
        self._column = column
        self._name = name

    def __getitem__(self, key: str) -> np.ndarray:
        if key == "settled":  # success is "settled in the band by the end"
            key = "success"
        if key not in CONTROLLER_COLUMNS:
            raise KeyError(key)
        return self._column(f"{self._name}.{key}")

    def __iter__(self) -> Iterator[str]:
        return iter((*CONTROLLER_COLUMNS, "settled"))

    def __len__(self) -> int:
        return len(CONTROLLER_COLUMNS) + 1


def aggregate(
    plan: CampaignPlan, column: Callable[[str], np.ndarray], samples: int | None = None
) -> dict[str, Any]:
    """The campaign's statistics from its per-draw columns.

    Parameters
    ----------
    plan : CampaignPlan
    column : callable(str) -> ndarray
        Column ``key`` over every completed draw, in draw order.
    samples : int, optional
        Completed draws (default ``plan.samples``).

    Returns
    -------
    dict
        ``summary.<controller>`` (:func:`~quadanalysis.robustness.campaign.
        controller_statistics` and ``solver_failures``), ``draws`` (distributions of the drawn
        parameters) and ``effects`` (:func:`effect_breakdown`).
    """
    summary: dict[str, Any] = {}
    for name in plan.controllers:
        stats = controller_statistics(_Columns(column, name))
        stats["solver_failures"] = int(np.sum(column(f"{name}.solver_failures"), dtype=np.int64))
        summary[name] = stats
    draws = {key: distribution(column(f"draws.{key}")) for key in DRAW_COLUMNS}
    return {
        "summary": summary,
        "draws": draws,
        "effects": effect_breakdown(plan.robustness, plan.controllers, column),
    }


def effect_breakdown(
    settings: RobustnessSettings,
    controllers: tuple[str, ...],
    column: Callable[[str], np.ndarray],
    bins: int = EFFECT_BINS,
) -> dict[str, Any]:
    """Which effect drives the failures: each controller's failure rate across the range of
    every drawn parameter.

    Each parameter's configured range is cut into ``bins`` equal-width bins; per controller
    and bin the draws and failures (not ``success``) are counted exactly. An effect's
    ``spread`` is the largest minus the smallest failure rate over its bins (with draws): 0 when
    failures do not depend on it, up to 1. The ``driver`` of a controller's failures is the
    effect of largest spread (None without failures); ``ranking`` lists them all, largest
    first.

    Returns
    -------
    dict
        ``bins``; ``parameters.<effect>`` ({draw, unit, edges}); ``not_attributed`` (effects in
        force in every draw alike); ``controllers.<name>`` ({failures, failure_rate, driver,
        ranking, by_effect.<effect>: {draws, failures, failure_rate, spread, worst_bin}}).
    """
    parameters: dict[str, Any] = {}
    indices: dict[str, np.ndarray] = {}
    for effect, (draw, key, offset, unit) in EFFECT_PARAMETERS.items():
        low, high = getattr(settings, key)
        if not settings.enabled(effect) or not high > low:
            continue
        low, high = low + offset, high + offset
        edges = np.linspace(low, high, bins + 1)
        values = column(f"draws.{draw}")
        scaled = np.floor((values - low) / (high - low) * bins)
        indices[effect] = np.clip(scaled, 0, bins - 1).astype(np.intp)
        parameters[effect] = {"draw": draw, "unit": unit, "edges": edges.tolist()}
    active = {
        "noise": settings.noise_z > 0.0 or settings.noise_z_dot > 0.0,
        "delay": settings.delay_samples > 0,
        "saturation": settings.saturate,
    }
    constant = [e for e in settings.effects if active.get(e, False)]
    per_controller: dict[str, Any] = {}
    for name in controllers:
        failed = ~column(f"{name}.success")
        n = int(failed.size)
        failures = int(np.count_nonzero(failed))
        by_effect: dict[str, Any] = {}
        for effect, index in indices.items():
            draws = np.bincount(index, minlength=bins)
            fails = np.bincount(index[failed], minlength=bins)
            rates = [f / d if d else None for f, d in zip(fails.tolist(), draws.tolist(),
                                                           strict=True)]  # fmt: skip
            seen = [r for r in rates if r is not None]
            spread = max(seen) - min(seen) if seen else 0.0
            worst = None
            if failures:
                k = max(range(bins), key=lambda i: -1.0 if rates[i] is None else rates[i])
                edges = parameters[effect]["edges"]
                worst = [edges[k], edges[k + 1]]
            by_effect[effect] = {
                "draws": draws.tolist(),
                "failures": fails.tolist(),
                "failure_rate": rates,
                "spread": spread,
                "worst_bin": worst,
            }
        order = sorted(by_effect, key=lambda e: -by_effect[e]["spread"])  # stable: EFFECTS order
        driver = order[0] if failures and order and by_effect[order[0]]["spread"] > 0 else None
        per_controller[name] = {
            "failures": failures,
            "failure_rate": failures / n if n else None,
            "driver": driver,
            "ranking": order,
            "by_effect": by_effect,
        }
    return {
        "bins": bins,
        "parameters": parameters,
        "not_attributed": constant,
        "controllers": per_controller,
        "rule": "per drawn parameter, the failure rate in equal-width bins of its range; an "
        "effect's spread is the highest minus the lowest bin rate, the driver the effect of "
        "largest spread",
    }


def with_robustness(settings: Settings, robustness: RobustnessSettings) -> Settings:
    """``settings`` with its ``[robustness]`` section replaced."""
    return (
        settings if settings.robustness == robustness else replace(settings, robustness=robustness)
    )
