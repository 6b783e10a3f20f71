"""Robustness campaign timing: a 1000-sample Monte-Carlo campaign per controller.

``run()`` times, for each controller, one vectorized batch of ``SAMPLES`` seeded draws (the
default ``[robustness]`` effects, 20 s step, record step 10 ms) through the engine plus the
metric reduction, after one untimed warm-up; median, min and max over ``REPEATS`` repeats (time
with ``time.perf_counter``). It also times the report's default (``report_samples`` = 200) for
the three controllers together, and the MPC's campaign with its plant stepped by the compiled
kernel between its samples against the pure-Python engine (interleaved, the metrics compared
bit for bit). Returns a plain dict (``rows`` and ``details``) that ``bench/run.py`` integrates.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from quadanalysis.config import load_config  # noqa: E402
from quadanalysis.robustness import robustness_settings  # noqa: E402
from quadanalysis.robustness.campaign import (  # noqa: E402
    controller_statistics,
    draw_uncertainties,
    run_metrics,
    simulate_draws,
)

SECTION = "robustness campaign"
SAMPLES = 1000
REPEATS = 3
CONTROLLERS = ("pid", "mpc", "smc")


def _stats(values: list[float]) -> dict[str, Any]:
    return {
        "median": statistics.median(values),
        "min": min(values),
        "max": max(values),
        "n": len(values),
        "unit": "s",
        "values": values,
    }


def _campaign(config, settings, draws, name: str) -> dict[str, Any]:
    return controller_statistics(run_metrics(simulate_draws(config, name, draws, settings),
                                             settings))  # fmt: skip


def _held_plant_rows(config, settings, draws, repeats) -> tuple[dict, dict] | None:
    """The MPC's campaign, its plant compiled (the law in Python at its samples) and on the
    pure-Python engine, interleaved; None without numba."""
    from quadanalysis import compiled

    if not compiled.available():
        return None
    from quadanalysis.compiled import uncertain

    held = uncertain._run_held
    times: dict[str, list[float]] = {"compiled plant": [], "python engine": []}
    results: dict[str, Any] = {}
    try:
        for _ in range(repeats):
            for label, driver in (("compiled plant", held),
                                  ("python engine", lambda *args, **kwargs: None)):  # fmt: skip
                uncertain._run_held = driver
                start = time.perf_counter()
                results[label] = run_metrics(simulate_draws(config, "mpc", draws, settings),
                                             settings)  # fmt: skip
                times[label].append(time.perf_counter() - start)
    finally:
        uncertain._run_held = held
    same = all(
        np.array_equal(np.asarray(results["compiled plant"][key]),
                       np.asarray(results["python engine"][key]), equal_nan=True)
        for key in results["python engine"]
    )  # fmt: skip
    fast = statistics.median(times["compiled plant"])
    slow = statistics.median(times["python engine"])
    row = {"section": SECTION,
           "name": f"mpc: {len(draws)}-sample campaign, compiled plant vs pure-Python engine",
           "stats": _stats(times["compiled plant"]), "target": None,
           "note": f"{slow / fast:.2f}x faster ({slow:.2f} s on the pure-Python engine); "
           f"metrics bit for bit: {same}"}  # fmt: skip
    return row, {key: _stats(value) for key, value in times.items()} | {"identical": same}


def run(quick: bool = False) -> dict[str, Any]:
    """Time the campaigns; ``quick`` uses 100 samples and one repeat."""
    config = load_config(None)
    settings = robustness_settings(config)
    samples = 100 if quick else SAMPLES
    repeats = 1 if quick else REPEATS
    draws = draw_uncertainties(settings, samples)
    report_draws = draw_uncertainties(settings, settings.report_samples)
    rows: list[dict[str, Any]] = []
    details: dict[str, Any] = {"samples": samples, "repeats": repeats, "per_controller": {}}
    for name in CONTROLLERS:
        _campaign(config, settings, draws.subset(slice(0, 10)), name)  # warm-up
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            stats = _campaign(config, settings, draws, name)
            times.append(time.perf_counter() - start)
        details["per_controller"][name] = {"time": _stats(times),
                                           "success_rate": stats["success_rate"]}  # fmt: skip
        rows.append({"section": SECTION, "name": f"{name}: {samples}-sample campaign",
                     "stats": _stats(times), "target": None, "note": ""})  # fmt: skip
    held = _held_plant_rows(config, settings, draws, repeats)
    if held is not None:
        rows.append(held[0])
        details["mpc_compiled_plant"] = held[1]
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        for name in CONTROLLERS:
            _campaign(config, settings, report_draws, name)
        times.append(time.perf_counter() - start)
    rows.append({"section": SECTION,
                 "name": f"report default: {settings.report_samples} samples x 3 controllers",
                 "stats": _stats(times), "target": ("<=", 5.0), "note": ""})  # fmt: skip
    details["report_default"] = _stats(times)
    return {"rows": rows, "details": details}


if __name__ == "__main__":
    import json

    quick = "--quick" in sys.argv
    result = run(quick=quick)
    for row in result["rows"]:
        s = row["stats"]
        print(
            f"{row['name']:<48} median {s['median']:.3f} s (min {s['min']:.3f}, max {s['max']:.3f})"
        )
    if "--json" in sys.argv:
        print(json.dumps(result, indent=2))
