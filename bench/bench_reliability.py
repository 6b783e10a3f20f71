"""Cost of the reliability machinery: ``quadanalysis report`` and a single run, side by side
with a base revision without it.

The base revision (``--base``, default ``main``; :data:`BASE_VARIABLE` in ``make bench``) is
exported with ``git archive`` into a temporary directory and run with the same interpreter and
packages (``PYTHONPATH`` puts its ``quadanalysis`` first). Runs alternate base / this tree (and
swap the order every round) so that a machine whose load drifts affects both alike. Target:
this tree's ``report`` median at most 2 % above the base's.

Usage: ``python bench/bench_reliability.py [--base REV] [--repeats N]`` (or through
``bench/run.py --only reliability``).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench.common import Row, Section, Stats  # noqa: E402

SECTION = "6 reliability"
BASE_VARIABLE = "QUADANALYSIS_BENCH_BASE"
#: At most this much slower than the base, relative.
REPORT_TARGET = 0.02

SINGLE_RUN = (
    "import time; from quadanalysis.settings import load_settings; "
    "from quadanalysis.runs import Runner; r = Runner(load_settings(None)); "
    "r.run('pid', 'step'); t = time.perf_counter(); "
    "[r.run('pid', 'step') for _ in range(20)]; print((time.perf_counter() - t) / 20)"
)


def _export(revision: str, into: Path) -> Path:
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", revision], capture_output=True, check=True
    )
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive.stdout, check=True)
    return into


def _env(tree: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(tree)
    env.setdefault("MPLBACKEND", "Agg")
    env.pop("QUADANALYSIS_TEST_PAUSE", None)
    return env


def _report(tree: Path, out: Path) -> float:
    start = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-m", "quadanalysis", "report", "--out", str(out), "--quiet"],
        capture_output=True, text=True, env=_env(tree), cwd=tree, check=False,
    )  # fmt: skip
    elapsed = time.perf_counter() - start
    if done.returncode not in (0, 1):  # 1: a FAILED part is still a full build
        raise RuntimeError(done.stderr.strip().splitlines()[-1:] or ["report failed"])
    return elapsed


def _single_run(tree: Path) -> float:
    done = subprocess.run(
        [sys.executable, "-c", SINGLE_RUN], capture_output=True, text=True, env=_env(tree),
        cwd=tree, check=True,
    )  # fmt: skip
    return float(done.stdout.strip().splitlines()[-1])


def compare(base: str, repeats: int) -> dict[str, Any]:
    """Interleaved wall times, s: ``{"base": [...], "this": [...]}`` per measurement."""
    times: dict[str, dict[str, list[float]]] = {
        "report": {"base": [], "this": []},
        "single": {"base": [], "this": []},
    }
    with tempfile.TemporaryDirectory(prefix="bench-reliability-") as scratch:
        scratch_path = Path(scratch)
        (scratch_path / "base").mkdir()
        trees = {"base": _export(base, scratch_path / "base"), "this": ROOT}
        for round_ in range(repeats):
            order = ("base", "this") if round_ % 2 == 0 else ("this", "base")
            for which in order:
                out = scratch_path / f"out-{which}-{round_}"
                times["report"][which].append(_report(trees[which], out))
                times["single"][which].append(_single_run(trees[which]))
    return times


def run(quick: bool = False, base: str | None = None, repeats: int | None = None) -> Section:
    base = base or os.environ.get(BASE_VARIABLE, "main")
    repeats = repeats or (2 if quick else 5)
    rows: list[Row] = []
    try:
        times = compare(base, repeats)
    except (subprocess.CalledProcessError, RuntimeError, OSError) as error:
        rows.append(Row(SECTION, "report vs base", None, status="n/a", note=str(error)))
        return Section(SECTION, rows, {})
    report_base = Stats.of(times["report"]["base"], "s")
    report_this = Stats.of(times["report"]["this"], "s")
    report = times["report"]
    pairs = [100.0 * (t / b - 1.0) for t, b in zip(report["this"], report["base"], strict=True)]
    rows.append(Row(SECTION, f"quadanalysis report, base {base}", report_base))
    rows.append(Row(SECTION, "quadanalysis report, this tree", report_this))
    rows.append(
        Row(
            SECTION,
            "report slow-down against the base",
            Stats.of(pairs, "%"),
            ("<=", 100.0 * REPORT_TARGET),
            note=f"median of {repeats} interleaved pairs (this / base - 1)",
        )  # fmt: skip
    )
    single_base = Stats.of(times["single"]["base"], "s").scaled(1e3, "ms")
    single_this = Stats.of(times["single"]["this"], "s").scaled(1e3, "ms")
    rows.append(Row(SECTION, f"PID 20 s step, base {base}", single_base))
    rows.append(Row(SECTION, "PID 20 s step, this tree", single_this,
                    note="the sensor-fault check on every sample"))  # fmt: skip
    return Section(SECTION, rows, {"times": times, "base": base})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", default=None)
    parser.add_argument("--repeats", type=int, default=None)
    args = parser.parse_args()
    section = run(base=args.base, repeats=args.repeats)
    for row in section.rows:
        stats = row.stats
        text = (
            ""
            if stats is None
            else f"{stats.median:.4g} {stats.unit} ({stats.min:.4g}–{stats.max:.4g})"
        )
        print(f"{row.name:45s} {text:32s} {row.target_text:10s} {row.status} {row.note}")


if __name__ == "__main__":
    main()
