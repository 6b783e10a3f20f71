"""The report build: wall and CPU time of ``quadanalysis report``, against the ≤ 10 s target,
with the two builds compared byte for byte, and the time of each stage.

``quadanalysis report --out <tmpdir> --quiet`` runs as a subprocess, as a user runs it, from a
fresh output directory each time; its CPU time is that of the process and the worker
processes it waits for (``RUSAGE_CHILDREN``). Every file of the builds must be byte-identical
(PASS/MISS). One more build in this process records when each stage starts (the progress
lines the command prints on a terminal), to show where the time goes. And the floor: what
the serial path of any build (start-up, then the PDF of the study's HTML) and the CPU spread
over the cores leave as the least wall possible. Last, builds of the revision issue 12
reviewed, side by side with this tree's: their ratio carries the target over to the host's
speed of the moment (:data:`ISSUE_BASE_REVISION`).
"""

from __future__ import annotations

import io
import json
import os
import resource
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:  # run as a script: bench/ is a package of the repository
    sys.path.insert(0, str(ROOT))

from bench.common import Row, Section, Stats, ratio_stats  # noqa: E402

SECTION = "6 report"
REPORT_TARGET_S = 10.0
#: The revision whose report issue 12 reviewed (the 31-page PDF) and the time it measured for
#: it that day ("today 17.5 s"). This machine's speed varies by half from one minute to the
#: next (the same build's CPU 14.5-23.7 s in ten builds on 2026-12-25): a build of that
#: revision side by side with this tree carries the 10 s target over to the host of the
#: moment, as a ratio of the two.
ISSUE_BASE_REVISION = "0d4aa4e"
ISSUE_BASE_S = 17.5
#: Interleaved rounds of the side-by-side builds (each round one build of either).
SIDE_BY_SIDE_ROUNDS = 4


def _build_environment() -> dict[str, str]:
    """This process's environment without ``SOURCE_DATE_EPOCH``: each build stamps its own
    commit time, as a user's does."""
    return {k: v for k, v in os.environ.items() if k != "SOURCE_DATE_EPOCH"}


def _script() -> str:
    return str(Path(sys.executable).parent / "quadanalysis")


def _files(directory: Path) -> dict[str, bytes]:
    return {
        p.relative_to(directory).as_posix(): p.read_bytes()
        for p in sorted(directory.rglob("*"))
        if p.is_file()
    }


def timed_builds(repeats: int) -> tuple[list[float], list[float], list[dict[str, bytes]], str]:
    """Wall (s), CPU (s) and the files of ``repeats`` builds; an error text if one failed."""
    walls, cpus, outputs = [], [], []
    env = _build_environment()
    for _ in range(repeats):
        with tempfile.TemporaryDirectory(prefix="qa-bench-report-") as tmp:
            out = Path(tmp) / "report"
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            start = time.perf_counter()
            done = subprocess.run([_script(), "report", "--out", str(out), "--quiet"],
                                  capture_output=True, text=True, env=env)  # fmt: skip
            walls.append(time.perf_counter() - start)
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpus.append((after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime))
            if done.returncode != 0:
                return walls, cpus, outputs, (done.stderr or done.stdout).strip()[-300:]
            outputs.append(_files(out))
    return walls, cpus, outputs, ""


def base_tree(revision: str) -> Path:
    """The package of ``revision``, extracted (``git archive``) once into the temporary
    directory and kept there for later runs, its bytecode written; OSError if git cannot."""
    full = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--verify",
                           f"{revision}^{{commit}}"], capture_output=True, text=True)  # fmt: skip
    if full.returncode != 0:
        raise OSError(f"revision {revision} is not in this clone")
    sha = full.stdout.strip()
    tree = Path(tempfile.gettempdir()) / f"quadanalysis-bench-base-{sha[:12]}"
    marker = tree / ".revision"
    if marker.is_file() and marker.read_text(encoding="utf-8") == sha:
        return tree
    staging = Path(tempfile.mkdtemp(prefix="quadanalysis-bench-base-"))
    try:
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", sha],
                                 capture_output=True)  # fmt: skip
        if archive.returncode != 0:
            raise OSError(f"git archive {revision} failed")
        with tarfile.open(fileobj=io.BytesIO(archive.stdout)) as members:
            members.extractall(staging, filter="data")
        compile_package = [sys.executable, "-m", "compileall", "-q", str(staging / "quadanalysis")]
        subprocess.run(compile_package, check=True, capture_output=True)
        (staging / ".revision").write_text(sha, encoding="utf-8")
    except BaseException:  # no half-extracted tree left in the temporary directory
        shutil.rmtree(staging, ignore_errors=True)
        raise
    if tree.exists():
        shutil.rmtree(tree)
    staging.rename(tree)
    return tree


def _build(tree: Path) -> float:
    """Wall time (s) of one ``python -m quadanalysis report`` of the package in ``tree``,
    started from an empty directory, so that no other tree on the path is imported."""
    env = _build_environment()
    env["PYTHONPATH"] = str(tree)
    with tempfile.TemporaryDirectory(prefix="qa-bench-side-") as tmp:
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "quadanalysis", "report", "--out", "report",
                        "--quiet"], cwd=tmp, env=env, check=True, capture_output=True)  # fmt: skip
        return time.perf_counter() - start


def side_by_side(rounds: int) -> list[Row]:
    """This tree's build against :data:`ISSUE_BASE_REVISION`'s, in alternating order, after
    one build of each that is not counted (the base compiles its kernels on its first)."""
    walls: dict[str, list[float]] = {"base": [], "here": []}
    try:
        trees = {"base": base_tree(ISSUE_BASE_REVISION), "here": ROOT}
        for name in trees:
            _build(trees[name])
        for i in range(rounds):
            for name in ("base", "here") if i % 2 == 0 else ("here", "base"):
                walls[name].append(_build(trees[name]))
    except (OSError, tarfile.TarError, subprocess.CalledProcessError) as error:
        # a build that failed says how it ended (the tail of its stderr)
        stderr = getattr(error, "stderr", None)
        said = stderr.decode(errors="replace").strip() if isinstance(stderr, bytes) else ""
        return [Row(SECTION, "report / the issue's base build (side by side)", None,
                    status="n/a", note=said[-200:] if said else str(error)[:200])]  # fmt: skip
    base_s, here_s = Stats.of(walls["base"], "s"), Stats.of(walls["here"], "s")
    ratio = ratio_stats(here_s, base_s, "×")
    limit = REPORT_TARGET_S / ISSUE_BASE_S
    return [
        Row(SECTION, f"side by side: the issue's base ({ISSUE_BASE_REVISION}), wall", base_s,
            note=f"the issue measured it at {ISSUE_BASE_S:g} s"),
        Row(SECTION, "side by side: this tree, wall", here_s),
        Row(SECTION, "report / the issue's base build (side by side)", ratio, ("<=", limit),
            note=f"{REPORT_TARGET_S:g} s of {ISSUE_BASE_S:g} s; on the host the issue "
            f"measured, this tree's build would take {ratio.median * ISSUE_BASE_S:.1f} s "
            f"(median of {rounds} interleaved rounds)"),
    ]  # fmt: skip


def stage_times() -> dict[str, float]:
    """Seconds from the start of an in-process build to each stage (the progress lines)."""
    from quadanalysis.report import build_report
    from quadanalysis.settings import load_settings

    marks: dict[str, float] = {}
    start = time.perf_counter()

    def progress(step: str) -> None:
        marks.setdefault(step, time.perf_counter() - start)

    with tempfile.TemporaryDirectory(prefix="qa-bench-stages-") as tmp:
        build_report(load_settings(None), Path(tmp) / "report", progress=progress)
    marks["done"] = time.perf_counter() - start
    return marks


#: Timed in a fresh interpreter: importing what the report's main process imports, and the
#: PDF of a finished report (weasyprint's layout and writing, the figures' PNGs as they are).
_FLOOR_SCRIPT = r"""
import json, sys, time
start = time.perf_counter()
import quadanalysis.report
imported = time.perf_counter()
from quadanalysis.report_pdf import _import_weasyprint, render_pdf
_import_weasyprint()
pdf_imported = time.perf_counter()
html = open(sys.argv[1], encoding="utf-8").read()
began = time.perf_counter()
render_pdf(html)
print(json.dumps({"import_report": imported - start, "import_pdf": pdf_imported - imported,
                  "pdf": time.perf_counter() - began}))
"""


def floor_times(html: bytes, repeats: int) -> dict[str, list[float]]:
    """What no build can go below, each in a fresh process alone on the machine: importing
    the report's modules, importing weasyprint, and the PDF of ``html`` (a finished
    ``report.html``): weasyprint's layout and writing. The PDF needs the study's numbers in
    its HTML, so these two stages follow each other in any build."""
    times: dict[str, list[float]] = {"import_report": [], "import_pdf": [], "pdf": []}
    env = _build_environment()
    env.setdefault("OPENBLAS_NUM_THREADS", "1")  # as the command runs
    with tempfile.TemporaryDirectory(prefix="qa-bench-floor-") as tmp:
        path = Path(tmp) / "report.html"
        path.write_bytes(html)
        for _ in range(repeats):
            done = subprocess.run([sys.executable, "-c", _FLOOR_SCRIPT, str(path)],
                                  capture_output=True, text=True, env=env, check=True)  # fmt: skip
            for key, value in json.loads(done.stdout.strip().splitlines()[-1]).items():
                times[key].append(float(value))
    return times


def floor_rows(times: dict[str, list[float]], cpu: Stats) -> list[Row]:
    """The rows of :func:`floor_times`, and the two lower bounds of the wall they give."""
    start_up = Stats.of([a + b for a, b in zip(times["import_report"], times["import_pdf"],
                                                strict=True)], "s")  # fmt: skip
    pdf = Stats.of(times["pdf"], "s")
    cores = os.cpu_count() or 1
    serial = start_up.median + pdf.median
    return [
        Row(SECTION, "floor: importing the report's modules and weasyprint (fresh process)",
            start_up),
        Row(SECTION, "floor: the PDF alone (weasyprint layout + write of the finished HTML)",
            pdf, note="after the study, in every build: its HTML holds the study's numbers"),
        Row(SECTION, "floor: start-up + the PDF (the serial path, with no study at all)",
            Stats.of([serial], "s"), ("<=", REPORT_TARGET_S),
            note="a wall below this needs a smaller PDF or a faster renderer"),
        Row(SECTION, f"floor: CPU of a build / {cores} cores (perfect packing)",
            Stats.of([cpu.median / cores], "s"), ("<=", REPORT_TARGET_S)),
    ]  # fmt: skip


def run(quick: bool = False) -> Section:
    repeats = 2 if quick else 3
    walls, cpus, outputs, error = timed_builds(repeats)
    rows: list[Row] = []
    if error:
        rows.append(Row(SECTION, "quadanalysis report (subprocess, wall)", None,
                        status="FAILED", note=error[:200]))  # fmt: skip
        return Section("Report", rows, {"error": error})
    wall, cpu = Stats.of(walls, "s"), Stats.of(cpus, "s")
    rows.append(Row(SECTION, "quadanalysis report (subprocess, wall)", wall,
                    ("<=", REPORT_TARGET_S),
                    note=f"{os.cpu_count()} cores; CPU of the process and its workers "
                    f"{cpu.median:.1f} s (median)"))  # fmt: skip
    rows.append(Row(SECTION, "quadanalysis report, CPU time (process and workers)", cpu))
    identical = all(o == outputs[0] for o in outputs[1:]) and len(outputs) > 1
    differing = sorted({name for o in outputs[1:] for name in set(o) | set(outputs[0])
                        if o.get(name) != outputs[0].get(name)})  # fmt: skip
    rows.append(Row(SECTION, f"{len(outputs)} builds byte-identical ({len(outputs[0])} files)",
                    None, status="PASS" if identical else "MISS",
                    note="" if identical else "differ: " + ", ".join(differing[:5])))  # fmt: skip
    details: dict[str, Any] = {"wall": wall, "cpu": cpu, "files": sorted(outputs[0])}
    floor = floor_times(outputs[0]["report.html"], 2 if quick else 3)
    details["floor_s"] = floor
    rows.extend(floor_rows(floor, cpu))
    if not quick:
        marks = stage_times()
        details["stages_s"] = marks
        previous = 0.0
        slowest = []
        for step, at in marks.items():
            slowest.append((at - previous, step))
            previous = at
        slowest.sort(reverse=True)
        note = "; ".join(f"before '{step}' {gap:.1f} s" for gap, step in slowest[:4])
        rows.append(Row(SECTION, "stages (in-process build): slowest", None, note=note))
        rows.extend(side_by_side(SIDE_BY_SIDE_ROUNDS))
    return Section("Report", rows, details)


if __name__ == "__main__":
    section = run(quick="--quick" in sys.argv)
    for row in section.rows:
        print(row.to_dict())
