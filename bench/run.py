"""Run the benchmarks, print one table and write bench/results.json (``make bench``).

Usage: ``python bench/run.py [--quick] [--only mpc,simulation,...] [--profile] [--json PATH]``

Sections: ``speed`` (6, the fast path), ``mpc`` (1 MPC step), ``simulation`` (2 single run,
3 batch), ``growth`` (4), ``end_to_end`` (5), ``report`` (the report's time against its 10 s
target, and whether two builds are byte-identical), and ``robustness`` when
bench/bench_robustness.py is present (it is
written separately; its ``run(quick=...)`` result is included as it comes: a Section, a list of
rows, or a dict with ``rows``). Every figure is a median, min and max over repeated runs after a
warm-up; comparisons are measured interleaved in the same run.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import json
import sys
import time
import traceback
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench.common import (  # noqa: E402
    Row,
    Section,
    as_jsonable,
    format_table,
    machine_info,
    row_from_any,
)

SECTIONS = {
    "mpc": "bench.bench_mpc",
    "simulation": "bench.bench_simulation",
    "growth": "bench.bench_growth",
    "end_to_end": "bench.bench_end_to_end",
    "robustness": "bench.bench_robustness",
    "speed": "bench.bench_speed",
    "reliability": "bench.bench_reliability",
    "report": "bench.bench_report",
}
#: Run order: the MPC parts last (the MPC module was written alongside these benchmarks).
ORDER = (
    "speed", "simulation", "end_to_end", "report", "robustness", "growth", "mpc", "reliability",
)  # fmt: skip
DEFAULT_JSON = ROOT / "bench" / "results.json"


def _call_run(module: Any, quick: bool) -> Any:
    run = getattr(module, "run", None) or getattr(module, "main", None)
    if run is None:
        raise AttributeError(f"{module.__name__} has no run() or main()")
    try:
        accepts_quick = "quick" in inspect.signature(run).parameters
    except (TypeError, ValueError):
        accepts_quick = False
    return run(quick=quick) if accepts_quick else run()


def _as_section(name: str, result: Any) -> Section:
    if isinstance(result, Section):
        return result
    if hasattr(result, "rows") and hasattr(result, "details"):  # a Section of another import
        rows = [row_from_any(name, r) for r in result.rows]
        return Section(str(getattr(result, "title", name)), rows, dict(result.details))
    if isinstance(result, dict):
        rows = [row_from_any(name, r) for r in result.get("rows", [])]
        details = result.get("details", {k: v for k, v in result.items() if k != "rows"})
        return Section(str(result.get("title", name)), rows, details)
    if isinstance(result, list | tuple):
        return Section(name, [row_from_any(name, r) for r in result], {})
    if result is None or isinstance(result, int):  # a main() that printed its own output
        return Section(name, [], {"returned": result})
    raise TypeError(f"{name}: unsupported bench result {type(result).__name__}")


def run_section(name: str, quick: bool) -> tuple[Section | None, dict[str, Any]]:
    """Import and run one section; never raise (a failure becomes an "ERROR" row)."""
    module_name = SECTIONS[name]
    start = time.perf_counter()
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as error:
        if error.name == module_name:
            return None, {"skipped": f"{module_name} not present"}
        raise
    try:
        section = _as_section(name, _call_run(module, quick))
    except Exception as error:  # noqa: BLE001 - reported in the table, the run goes on
        trace = traceback.format_exc()
        print(trace, file=sys.stderr)
        row = Row(
            name,
            f"{name} benchmarks",
            None,
            status="ERROR",
            note=f"{type(error).__name__}: {error}"[:200],
        )
        return Section(name, [row], {"error": trace}), {"seconds": time.perf_counter() - start}
    return section, {"seconds": time.perf_counter() - start}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats (a smoke run)")
    parser.add_argument(
        "--only", default="", help="comma-separated sections: " + ", ".join(SECTIONS)
    )
    parser.add_argument(
        "--profile",
        action="store_true",
        help="also print cProfile hot spots (single runs, MPC step)",
    )
    parser.add_argument("--json", default=str(DEFAULT_JSON), help="results file")
    parser.add_argument("--markdown", action="store_true", help="print the table as Markdown")
    args = parser.parse_args(argv)
    chosen = [s.strip() for s in args.only.split(",") if s.strip()] or list(ORDER)
    unknown = [s for s in chosen if s not in SECTIONS]
    if unknown:
        parser.error(f"unknown section(s) {', '.join(unknown)} (allowed: {', '.join(SECTIONS)})")
    started = time.perf_counter()
    machine = machine_info()
    print(
        f"quadanalysis benchmarks{' (quick)' if args.quick else ''} on {machine['cpu_model']}, "
        f"{machine['cores']} cores, {machine['memory_gib']} GiB, Python {machine['python']}",
        flush=True,
    )
    sections: dict[str, Any] = {}
    rows: list[Row] = []
    for name in sorted(chosen, key=ORDER.index):
        print(f"... {name}", flush=True)
        section, info = run_section(name, args.quick)
        if section is None:
            print(f"    skipped: {info['skipped']}", flush=True)
            sections[name] = info
            continue
        print(f"    {info['seconds']:.1f} s", flush=True)
        rows.extend(section.rows)
        sections[name] = {
            "title": section.title,
            "seconds": info["seconds"],
            "rows": section.rows,
            "details": section.details,
        }
    rows.sort(key=lambda r: r.section)  # sections are numbered "1 ..." to "5 ..."
    profile = None
    if args.profile:
        from bench.profile_hotspots import format_profiles, profiles

        profile = profiles()
    total = time.perf_counter() - started
    table = format_table(rows, markdown=args.markdown)
    print()
    print(table)
    if profile is not None:
        print(format_profiles(profile))
    misses = [r for r in rows if r.status in ("MISS", "ERROR", "FAILED")]
    print(
        f"\n{sum(r.status == 'PASS' for r in rows)} PASS, "
        f"{sum(r.status == 'MISS' for r in rows)} MISS, "
        f"{sum(r.status in ('ERROR', 'FAILED') for r in rows)} ERROR/FAILED; "
        f"total {total:.0f} s"
    )
    results = {
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "quick": args.quick,
        "machine": machine,
        "total_seconds": total,
        "rows": rows,
        "sections": sections,
        "profile": profile,
        "misses": [f"{r.section}: {r.name}" for r in misses],
        "note": "every figure: median, min, max over repeats after a warm-up; targets checked "
        "on the median",
    }
    path = Path(args.json)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(
        json.dumps(as_jsonable(results), indent=2, allow_nan=False) + "\n", encoding="utf-8"
    )
    tmp.replace(path)
    print(f"results written to {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
