"""Campaigns at scale (issue 14): one Monte-Carlo campaign on every executor, side by side.

Usage: ``python bench/bench_campaigns.py [--draws N] [--chunk-size K] [--json PATH]``
(default 1e5 draws; ``--quick`` 2000). It runs the same PID + SMC campaign (metrics only: the
chunks return per-draw metrics, never traces; no sweeps, no coupled study) in this process, on
2 local worker processes and on a 2-worker Dask ``LocalCluster`` (when the extra
``distributed`` is installed), checks that the three give the identical result, and reports:

* wall time and draws per second of each;
* parallel efficiency of the local workers, T(1 process) / (2 T(2 workers)), target ≥ 80 %;
* the overhead per chunk of each parallel executor: (wall × workers − Σ chunk compute) /
  chunks, so Dask's is beside the process pool's;
* the peak resident memory of a worker (``ru_maxrss`` of the processes that ran chunks);
* the aggregation's own peak memory (tracemalloc) on synthetic columns of 1e6 draws and its
  extrapolation to 1e7 (it reads one column at a time, so it is linear), target ≤ 1 GB;
* the extrapolated time of 1e7 draws on 1, 8 and 64 cores: the measured CPU time per draw,
  divided among the cores at the measured 2-worker efficiency, plus Dask's per-chunk overhead
  for 64 cores (a cluster of machines) at the chunk size 1e7 draws get (2000).

The machine is shared: the figures are one run each (a campaign of 1e5 draws is minutes), the
ratios are what to read.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import tracemalloc
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench.common import Row, Section, Stats, format_table, machine_info  # noqa: E402

CONTROLLERS = ("pid", "smc")
TARGET_EFFICIENCY = 0.80
TARGET_AGGREGATION_GB = 1.0


def _one(value: float, unit: str) -> Stats:
    return Stats.of([value], unit)


def _campaign(draws: int, chunk_size: int | None, **execution: Any) -> tuple[dict, float]:
    from quadanalysis.robustness import run_campaign
    from quadanalysis.settings import load_settings

    started = time.perf_counter()
    result = run_campaign(
        load_settings(None),
        draws,
        sweeps=False,
        coupled=False,
        controllers=CONTROLLERS,
        chunk_size=chunk_size,
        **execution,
    )
    return result, time.perf_counter() - started


def _numbers(campaign: dict) -> str:
    from quadanalysis.simulate import dumps_strict

    return dumps_strict({k: v for k, v in campaign.items() if k != "timings"})


def aggregation_memory(draws: int = 1_000_000) -> dict[str, float]:
    """Peak memory of :func:`aggregate` over ``draws`` synthetic draws (columns in a store)."""
    from quadanalysis.robustness.checkpoint import MemoryStore
    from quadanalysis.robustness.chunks import (
        CONTROLLER_COLUMNS,
        DRAW_COLUMNS,
        CampaignPlan,
        ChunkResult,
        aggregate,
    )
    from quadanalysis.settings import load_settings

    size = 2000
    plan = CampaignPlan(load_settings(None), draws, CONTROLLERS, size)
    store = MemoryStore(plan)
    rng = np.random.default_rng(0)
    for chunk in plan.chunks():
        n = chunk.draws
        columns = {f"draws.{k}": rng.uniform(size=n) for k in DRAW_COLUMNS}
        for name in CONTROLLERS:
            for key, dtype in CONTROLLER_COLUMNS.items():
                values = rng.uniform(size=n) if dtype is np.float64 else rng.uniform(size=n) > 0.1
                columns[f"{name}.{key}"] = np.asarray(values, dtype=dtype)
        store.put_chunk(ChunkResult(chunk.index, chunk.start, chunk.stop, columns))
    held = sum(a.nbytes for c in store._chunks.values() for a in c.columns.values())
    tracemalloc.start()
    started = time.perf_counter()
    aggregate(plan, store.column)
    seconds = time.perf_counter() - started
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return {"draws": draws, "peak_bytes": peak, "store_bytes": held, "seconds": seconds}


def run(quick: bool = False, draws: int | None = None, chunk_size: int | None = None) -> Section:
    """The section's rows (see the module docstring)."""
    from quadanalysis.robustness.executors import dask_available

    draws = draws or (2000 if quick else 100_000)
    rows: list[Row] = []
    details: dict[str, Any] = {"draws": draws, "controllers": list(CONTROLLERS)}
    section = "7 campaigns"

    serial, t1 = _campaign(draws, chunk_size, workers=1)
    runs = {"1 process": (serial, t1)}
    runs["2 local workers"] = _campaign(draws, chunk_size, workers=2)
    if dask_available():
        runs["Dask LocalCluster, 2 workers"] = _campaign(
            draws, chunk_size, scheduler="local", workers=2
        )
    reference = _numbers(serial)
    compute = serial["timings"]["monte_carlo"]
    per_draw = compute / draws
    for label, (campaign, wall) in runs.items():
        executor = campaign["timings"]["executor"]
        same = _numbers(campaign) == reference
        rows.append(
            Row(
                section,
                f"{draws:g} draws PID + SMC, {label}",
                _one(wall, "s"),
                note=f"{draws / wall:,.0f} draws/s; {executor['chunks']} chunks of "
                f"{executor['chunk_size']}; result identical to 1 process: {same}",
            )
        )
        details[label] = {
            "wall_s": wall,
            "executor": executor,
            "identical": same,
            "chunk_compute_s": campaign["timings"]["monte_carlo"],
            "chunk_cpu_s": campaign["timings"]["monte_carlo_cpu"],
            "load_average_after": os.getloadavg(),
        }
        if label != "1 process":
            workers = executor["workers"]
            overhead = (wall * workers - campaign["timings"]["monte_carlo"]) / executor["chunks"]
            details[label]["overhead_per_chunk_s"] = overhead
            busy = campaign["timings"]["monte_carlo"] / (wall * workers)
            slower = campaign["timings"]["monte_carlo"] / compute
            cpu = campaign["timings"]["monte_carlo_cpu"] / serial["timings"]["monte_carlo_cpu"]
            rows.append(
                Row(
                    section,
                    f"worker time in chunks, {label}",
                    _one(100 * busy, "%"),
                    note=f"chunks took {slower:.2f}x their 1-process wall time and {cpu:.2f}x "
                    "its CPU time (above 1: a busy machine)",
                )
            )
            rows.append(
                Row(
                    section,
                    f"overhead per chunk, {label}",
                    _one(overhead * 1e3, "ms"),
                    note="(wall x workers - sum of chunk compute) / chunks",
                )
            )
        peak = executor["peak_rss_mb"]
        rows.append(Row(section, f"peak memory per worker, {label}", _one(peak, "MB")))
    t2 = runs["2 local workers"][1]
    efficiency = t1 / (2 * t2)
    rows.append(
        Row(
            section,
            "parallel efficiency, 2 local workers",
            _one(100 * efficiency, "%"),
            target=(">=", 100 * TARGET_EFFICIENCY),
            note="T(1 process) / (2 T(2 workers))",
        )
    )
    if "Dask LocalCluster, 2 workers" in runs:
        td = runs["Dask LocalCluster, 2 workers"][1]
        rows.append(
            Row(
                section,
                "parallel efficiency, Dask LocalCluster 2 workers",
                _one(100 * t1 / (2 * td), "%"),
            )
        )

    memory = aggregation_memory(10_000 if quick else 1_000_000)
    scale = 10_000_000 / memory["draws"]
    at_1e7 = memory["peak_bytes"] * scale / 1e9
    rows.append(
        Row(
            section,
            "aggregation peak memory, 1e7 draws (extrapolated)",
            _one(at_1e7, "GB"),
            target=("<=", TARGET_AGGREGATION_GB),
            note=f"measured {memory['peak_bytes'] / 1e6:.0f} MB at {memory['draws']:g} draws; "
            f"columns held {memory['store_bytes'] * scale / 1e9:.2f} GB at 1e7 (kept on disk "
            "above 1e6 draws)",
        )
    )
    details["aggregation"] = memory

    dask_overhead = details.get("Dask LocalCluster, 2 workers", {}).get("overhead_per_chunk_s")
    big = 10_000_000
    extrapolated = {}
    for cores in (1, 8, 64):
        seconds = big * per_draw / (cores * (1.0 if cores == 1 else efficiency))
        if cores == 64 and dask_overhead is not None:
            seconds += (big / 2000) * max(dask_overhead, 0.0) / cores
        extrapolated[cores] = seconds
        rows.append(
            Row(
                section,
                f"1e7 draws PID + SMC on {cores} core(s) (extrapolated)",
                _one(seconds / 3600, "h"),
                note=f"{per_draw * 1e3:.2f} ms CPU a draw"
                + ("" if cores == 1 else f", efficiency {100 * efficiency:.0f} %")
                + (", Dask overhead per chunk added" if cores == 64 else ""),
            )
        )
    details["extrapolated_1e7_s"] = extrapolated
    details["cpu_per_draw_s"] = per_draw
    return Section("7 campaigns", rows, details)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--draws", type=int, default=None, help="default 1e5 (--quick 2000)")
    parser.add_argument("--chunk-size", type=int, default=None, help="default: auto")
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--json", default=None, help="write rows and details here")
    parser.add_argument("--markdown", action="store_true")
    args = parser.parse_args(argv)
    machine = machine_info()
    print(f"campaign benchmark on {machine['cpu_model']}, {machine['cores']} cores", flush=True)
    section = run(args.quick, args.draws, args.chunk_size)
    print(format_table(section.rows, markdown=args.markdown))
    if args.json:
        from bench.common import as_jsonable

        data = {"machine": machine, "rows": section.rows, "details": section.details}
        Path(args.json).write_text(json.dumps(as_jsonable(data), indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
