"""The reproduction report: render a :class:`~quadanalysis.study.Study` through ``templates/``
to HTML and PDF, and publish it.

The study (:func:`quadanalysis.study.run_study`) computes everything; this module only draws
its figures (:mod:`quadanalysis.figures.study_figures`), renders the templates and writes the
files. :func:`build_report` renders one self-contained HTML file (inline CSS, figures as
data-URI PNGs, no script, no external URL), a PDF with weasyprint (A4, page numbers),
``results.json`` (the study serialised, strict JSON, sorted keys; schema in
``quadanalysis/schema/results.schema.json``) and the figures as SVG and PNG. Output is
deterministic and written atomically.
"""

from __future__ import annotations

import base64
import concurrent.futures
import copy
import functools
import math
import multiprocessing
import os
import pickle
import re
import threading
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from quadanalysis import formatting
from quadanalysis.collector import tune_for_build, tuned_for_build
from quadanalysis.controllers.registry import CONTROLLER_NAMES, PAPER_CONTROLLERS
from quadanalysis.figures.study_figures import (
    FIGURE_MANIFEST,
    LIMITED_MANIFEST,
    ROBUSTNESS_FIGURE_TITLES,
    SCORECARD_FIGURE,
    SUPPLEMENTARY_FIGURES,
    FigureSpec,
    controller_figures,
    plan_figures,
)
from quadanalysis.figures.style import figure_bytes, figure_png, figure_svg, png_size
from quadanalysis.interrupts import (
    REPORT_WORKER_MODULES,
    start_process_pool,
    stop_forkserver,
    stop_workers,
)
from quadanalysis.paper import prose_number
from quadanalysis.provenance import PACKAGES, ProvenanceError
from quadanalysis.publish import OutputDirectory
from quadanalysis.report_pdf import (
    PDF_INSTALL_ADVICE,
    PDFBackendError,
    ReportError,
    StaleLayout,
    figure_token,
    fill_figures,
    lay_out_pdf,
    png_pixel_data,
    render_pdf,
)
from quadanalysis.settings import Settings
from quadanalysis.simulate import dumps_strict
from quadanalysis.starting_pool import StartingPool
from quadanalysis.study import ROBUSTNESS_HIDDEN_KEYS, RUN_SCENARIOS, Study, error_text, run_study
from quadanalysis.verdicts import PART_RULES, VERDICT_RULES, VERDICTS

__all__ = [
    "ReportError",
    "PDFBackendError",
    "FigureSpec",
    "FIGURE_MANIFEST",
    "LIMITED_MANIFEST",
    "SUPPLEMENTARY_FIGURES",
    "TABLE_MANIFEST",
    "PDF_INSTALL_ADVICE",
    "ROBUSTNESS_FIGURE_TITLES",
    "ROBUSTNESS_HIDDEN_KEYS",
    "RUN_SCENARIOS",
    "CONTROLLERS",
    "PACKAGES",
    "ProvenanceError",
    "collect",
    "draw_figures",
    "results_data",
    "metrics_csv",
    "render_html",
    "render_pdf",
    "png_pixel_data",
    "collect_pending",
    "Collected",
    "build_report",
    "report_files",
    "format_number",
    "templates_dir",
]

Progress = Callable[[str], None] | None

#: The paper's tables, numbered as in the paper.
TABLE_MANIFEST: dict[str, dict[str, str]] = {
    "table1": {"label": "Table 1", "caption": "Controller parameters"},
}

#: The paper's three controllers (its Figures 4-9), an older name of ``PAPER_CONTROLLERS``.
CONTROLLERS: tuple[str, ...] = PAPER_CONTROLLERS

#: Metrics shown per scenario kind, in column order: key → (label, unit).
METRIC_COLUMNS: dict[str, dict[str, tuple[str, str]]] = {
    "step": {
        "rise_time": ("rise time 10–90 %", "s"),
        "settling_time": ("settling time (2 %)", "s"),
        "overshoot_pct": ("overshoot", "%"),
        "final_error": ("final error h − h_d", "m"),
        "iae": ("IAE", "m·s"),
        "ise": ("ISE", "m²·s"),
        "peak_thrust": ("peak U1", "N"),
        "control_total_variation": ("Σ|ΔU1|", "N"),
    },
    "tracking": {
        "rmse": ("RMS error", "m"),
        "max_abs_error": ("max |h − h_d|", "m"),
        "lag": ("lag", "s"),
        "final_error": ("final error h − h_d", "m"),
        "iae": ("IAE", "m·s"),
        "ise": ("ISE", "m²·s"),
        "peak_thrust": ("peak U1", "N"),
        "control_total_variation": ("Σ|ΔU1|", "N"),
    },
}

#: The figures of merit quoted under each paper figure ("what we measured").
MEASURED_KEYS: dict[str, tuple[str, ...]] = {
    "step": ("rise_time", "settling_time", "overshoot_pct", "final_error", "peak_thrust"),
    "tracking": ("rmse", "max_abs_error", "lag", "final_error", "peak_thrust"),
}

FIGURE_FILE_KINDS: tuple[str, ...] = ("svg", "png")


# --------------------------------------------------------------------------------------------
# formatting
# --------------------------------------------------------------------------------------------


def format_number(value: Any, digits: int = 4) -> str:
    """Stable text for a number: ``digits`` significant digits; None, NaN → "—".

    The package's one formatter, :func:`quadanalysis.formatting.format_number`, in its
    unicode style.

    Parameters
    ----------
    value : float, int, bool, None or str
    digits : int
        Significant digits for floats.

    Returns
    -------
    str
        ``True``/``False`` → "yes"/"no", integers exactly, ±inf → "∞"/"−∞", strings unchanged.
    """
    return formatting.format_number(value, digits)


_COMPLEX_HINTS = ("pole", "zero", "eigenvalue", "root")


def value_text(value: Any, key: str = "") -> str:
    """Text of a JSON value for the generic tables: numbers through :func:`format_number`,
    lists comma-separated; under a key naming poles, zeros or eigenvalues a list of
    ``[re, im]`` pairs is shown as complex numbers (``a ± bj``).

    Parameters
    ----------
    value : JSON-like
    key : str
        The key the value sits under (a hint for complex pairs).

    Returns
    -------
    str
    """
    if isinstance(value, list | tuple):
        complex_hint = any(h in str(key).lower() for h in _COMPLEX_HINTS)
        if complex_hint and value and all(_is_pair(x) for x in value):
            return formatting.format_complex_pairs(value)
        if len(value) > _LONG_LIST and all(_is_number(x) or x is None for x in value):
            finite = [float(x) for x in value if _is_number(x) and math.isfinite(float(x))]
            span = (f" from {format_number(min(finite))} to {format_number(max(finite))}"
                    if finite else "")  # fmt: skip
            return f"{len(value)} values{span} (listed in results.json)"
        return ", ".join(value_text(x, key) for x in value) if value else "—"
    if isinstance(value, dict):
        return ", ".join(f"{k}: {value_text(v, k)}" for k, v in sorted(value.items()))
    return format_number(value)


#: Longer lists of numbers are summarised in the generic tables (the values are in the JSON).
_LONG_LIST = 24


def _is_number(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def _is_pair(x: Any) -> bool:
    return (
        isinstance(x, list | tuple)
        and len(x) == 2
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in x)
    )


def _call(progress: Progress, step: str) -> None:
    if progress is not None:
        progress(step)


# --------------------------------------------------------------------------------------------
# figures
# --------------------------------------------------------------------------------------------


#: How much a report worker lowers its own priority when it renders its first figure.
#: By then it has taken every task of the study (they are queued first), and what is left on
#: the critical path is the main process's layout of the PDF and, on the other worker, the
#: robustness campaign the HTML waits for: both go first, the figures take what CPU is left.
#: Measured side by side (bench/README.md): 13.5 → 12.4 s, the median of 6 interleaved rounds
#: (every round faster), the CPU and the files unchanged; 4, 8 and 19 alike.
FIGURE_WORKER_NICENESS = 8

_yielded = False


def _yield_to_the_main_process() -> None:
    """Lower this worker's priority once (:data:`FIGURE_WORKER_NICENESS`); nothing in the
    main process, where a pool without workers runs its tasks."""
    global _yielded
    if _yielded or multiprocessing.parent_process() is None or not hasattr(os, "nice"):
        return
    _yielded = True
    try:
        os.nice(FIGURE_WORKER_NICENESS)
    except OSError:  # not allowed here: the figures render at the same priority
        pass


def _render_figure_worker(fig: Any) -> dict[str, bytes]:
    """SVG and PNG bytes of a (pickled) figure, in a worker process."""
    _yield_to_the_main_process()
    return figure_bytes(fig)


class _FigureFailed(Exception):
    """A figure that could not be built or rendered on a worker; its one argument is the
    failure's :func:`~quadanalysis.study.error_text`, made where it happened."""


def _draw_figure_worker(recipe: Callable[[], Any]) -> dict[str, bytes]:
    """Build a figure from its (pickled) recipe and render it to SVG and PNG bytes, in a
    worker process: the main process neither builds nor pickles the figure."""
    _yield_to_the_main_process()
    try:
        return figure_bytes(recipe())
    except Exception as error:
        # the line names where it failed here, as for a figure built in the main process;
        # the exception itself, re-raised there, would name concurrent.futures
        raise _FigureFailed(error_text(error)) from None


def _render_svg_worker(fig: Any) -> bytes:
    """SVG bytes of a (pickled) figure whose PNG has been rendered, in a worker process."""
    _yield_to_the_main_process()
    return figure_svg(fig)


class _FigureFiles(dict):
    """The files of one figure; an SVG still rendering on a worker is waited for when read.

    The PNG (all the HTML and the PDF need) comes first; the SVG, needed only when the files
    are written, renders on the workers meanwhile.
    """

    def __getitem__(self, kind: str) -> bytes:
        value = super().__getitem__(kind)
        if isinstance(value, concurrent.futures.Future):
            value = value.result()
            self[kind] = value
        return value

    def resolved(self) -> dict[str, bytes]:
        """Every file, the SVG waited for."""
        return {kind: self[kind] for kind in list(self.keys())}

    def __reduce__(self) -> tuple:
        return (dict, (self.resolved(),))

    def __deepcopy__(self, memo: dict) -> dict[str, bytes]:
        return dict(self.resolved())


class _FigureRendering:
    """Figures rendered (the costly part) on worker processes as they are planned; the bytes
    do not depend on where they are made (fixed rendering).

    A figure going to a worker whose plan declares its size (a
    :class:`~quadanalysis.figures.style.FigureRecipe`) is sent as its recipe and built
    there, its PNG size taken from the declaration; one rendered here, or one whose size is
    not declared, is built here (its size then read from the figure).
    """

    def __init__(
        self,
        executor: concurrent.futures.Executor | None,
        workers: int = 0,
        others_running: Callable[[], int] | None = None,
    ) -> None:
        self.executor = executor
        #: How many workers the executor has, and how many of its tasks that are not
        #: figures (the robustness campaign) are not done: a figure to render "here" goes
        #: to a worker that has nothing else to do.
        self.workers = workers
        self.others_running = others_running
        self.entries: dict[str, Any] = {}
        self.images: dict[str, dict[str, Any]] = {}
        self.tables: dict[str, bytes] = {}
        self.pending: dict[str, Any] = {}
        #: Figure key → the pixel size of its PNG: declared by its plan, or read from the
        #: figure built here (:func:`png_size`).
        self.sizes: dict[str, tuple[int, int]] = {}
        #: Figures whose PNG was rendered here, their SVG not yet sent to the workers.
        self.svg_later: list[tuple[str, Any]] = []

    def draw(
        self,
        planned_figures: Iterable[Any],
        *,
        here: bool = False,
        until: Callable[[], bool] | None = None,
    ) -> None:
        """Draw ``planned_figures`` (skipping those already drawn) and render them: on the
        workers (built there from their recipe where the plan declares the figure's size), or
        if ``here`` their PNG in this process (while the workers are busy elsewhere) and their
        SVG on the workers later (:meth:`send_svgs`). With ``until``, stop before the next
        figure once it returns True (the rest are drawn by a later call)."""
        for planned in planned_figures:
            if planned.key in self.entries:
                continue
            if until is not None and until():
                return
            entry = {"label": planned.label, "caption": planned.caption, "status": "ok",
                     "error": None, "notes": list(planned.notes), "files": {}}  # fmt: skip
            self.entries[planned.key] = entry
            if planned.draw is None:
                entry.update(status="failed", error=planned.error)
                continue
            try:
                to_worker = self.executor is not None and not (here and not self._worker_free())
                declared = getattr(planned, "png_size", None)
                if to_worker and declared is not None:
                    # building and pickling the figure here was the main process's largest
                    # cost of a figure: the worker builds it from the recipe, and the PDF's
                    # layout takes the declared size (a PNG of another size: StaleLayout,
                    # then the plain path)
                    self.sizes[planned.key] = declared
                    self.pending[planned.key] = self.executor.submit(
                        _draw_figure_worker, planned.draw
                    )
                else:
                    figure = planned.draw()
                    self.sizes[planned.key] = png_size(figure)
                    if to_worker:
                        self.pending[planned.key] = self.executor.submit(
                            _render_figure_worker, figure
                        )
                    elif self.executor is not None:
                        self.images[planned.key] = _FigureFiles(png=figure_png(figure))
                        self.svg_later.append((planned.key, figure))
                    else:
                        self.images[planned.key] = figure_bytes(figure)
            except Exception as error:  # shown as FAILED in the report, never a crash
                entry.update(status="failed", error=error_text(error))
                continue
            entry["files"] = {kind: f"figures/{planned.key}.{kind}" for kind in FIGURE_FILE_KINDS}
            if planned.table is not None:
                try:
                    self.tables[planned.key] = planned.table()
                    entry["files"]["csv"] = f"figures/{planned.key}.csv"
                except Exception as error:  # the figure stands without its data file
                    entry["notes"].append(f"Its data file could not be written: {error}")

    def _worker_free(self) -> bool:
        """A figure should go to the workers: one would start it at once (the other tasks
        and the figures on the workers fewer than the workers), or the other tasks (the
        robustness campaign, which this process waits for) are done, so that this process
        goes on to what only it can do (the claims, the HTML, the PDF's layout)."""
        if self.others_running is None or self.workers <= 0:
            return False
        others = self.others_running()
        if others == 0:
            return True
        rendering = sum(not future.done() for future in self.pending.values())
        return others + rendering < self.workers

    def draw_shared(self, planned_figures: Iterable[Any]) -> None:
        """Draw the figures not drawn yet and render them on the workers and here at once:
        the first here (PNG), the others whole on the workers, whose queue they join ahead of
        the SVGs still to send (:meth:`send_svgs`, called next): the HTML waits for these
        PNGs, only the files written last for the SVGs."""
        remaining = [p for p in planned_figures if p.key not in self.entries]
        self.draw(remaining[1:])
        self.send_svgs()
        others, self.others_running = self.others_running, None  # the first one here, then
        try:
            self.draw(remaining[:1], here=True)
        finally:
            self.others_running = others
        self.send_svgs()

    def send_svgs(self) -> None:
        """Render the SVGs of the figures whose PNG was rendered here, on the workers."""
        for key, figure in self.svg_later:
            try:
                self.images[key]["svg"] = self.executor.submit(_render_svg_worker, figure)
            except Exception as error:  # a pool that can take no more: here, then
                try:
                    self.images[key]["svg"] = figure_svg(figure)
                except Exception:
                    self.entries[key].update(status="failed", error=error_text(error), files={})
                    del self.images[key]
        self.svg_later.clear()

    def _wait(self, key: str) -> None:
        """Take figure ``key``'s files from its worker (marking it failed if it failed)."""
        try:
            self.images[key] = self.pending.pop(key).result()
        except _FigureFailed as error:  # its line made on the worker
            self.entries[key].update(status="failed", error=str(error), files={})
        except Exception as error:
            self.entries[key].update(status="failed", error=error_text(error), files={})

    def png(self, key: str) -> bytes:
        """Figure ``key``'s PNG, waiting for its worker if need be (KeyError if it failed)."""
        if key in self.pending:
            self._wait(key)
        return self.images[key]["png"]

    def finish(self, order: list[str]) -> tuple[dict[str, Any], dict[str, dict[str, bytes]]]:
        self.send_svgs()
        for key in list(self.pending):
            self._wait(key)
        for key, table in self.tables.items():
            if key in self.images:
                self.images[key]["csv"] = table
        entries = {key: self.entries[key] for key in order}
        return entries, {key: self.images[key] for key in sorted(self.images)}


def draw_figures(
    study: Study, executor: concurrent.futures.Executor | None = None
) -> tuple[dict[str, Any], dict[str, dict[str, bytes]]]:
    """Draw every figure of ``study`` and render it to SVG and PNG bytes.

    Parameters
    ----------
    study : Study
    executor : Executor, optional
        Renders the figures on worker processes; default in this process.

    Returns
    -------
    entries : dict
        Figure key → label, caption, status, error, notes, files (``results.json``
        ``figures``), in order of appearance.
    images : dict
        Figure key → ``{"svg": bytes, "png": bytes}`` for every figure drawn, with
        ``"csv"`` (the plotted series) for the figures of runs.
    """
    rendering = _FigureRendering(executor)
    planned = plan_figures(study)
    rendering.draw(planned)
    return rendering.finish([p.key for p in planned])


def results_data(study: Study, figure_entries: dict[str, Any]) -> dict[str, Any]:
    """``results.json``: the study serialised, with the figure entries."""
    data = study.to_dict()
    data["figures"] = figure_entries
    groups = [("stability", "stability")] + (
        [("robustness", "robustness")] if study.robustness is not None else []
    )
    for part, prefix in groups:
        failed = figure_entries.get(f"{prefix}-figures")
        data["sections"][f"{part}_figures"] = (
            {"status": "failed", "error": failed["error"]}
            if failed is not None
            else {"status": "ok", "error": None}
        )
    data["summary"]["failed_figures"] = sorted(
        key for key, entry in figure_entries.items() if entry["status"] != "ok"
    )
    return data


def metrics_csv(results: dict[str, Any]) -> bytes:
    """``metrics.csv``: one row per run of the scenarios (paper settings, then with thrust
    limits), the metrics and the physical limits as columns, units in the headers.

    Parameters
    ----------
    results : dict
        ``results.json`` (:func:`results_data`).

    Returns
    -------
    bytes
        UTF-8 CSV; empty cells where a value is undefined (NaN, null) or a run failed.
    """
    rows: list[tuple[str, str, str, dict[str, Any]]] = []
    for setting, scenarios in (
        ("paper (no thrust limits)", results.get("scenarios") or {}),
        ("0 <= U1 <= U1_max", ((results.get("limited") or {}).get("scenarios") or {})),
    ):
        for scenario, group in scenarios.items():
            for name, entry in group.items():
                rows.append((setting, scenario, name, entry))
    metric_keys = sorted({k for *_, e in rows for k in (e.get("metrics") or {})})
    limit_keys = sorted({k for *_, e in rows for k in (e.get("physical_limits") or {})})
    units = {**{k: v[1] for kind in METRIC_COLUMNS.values() for k, v in kind.items()},
             **_LIMIT_UNITS}  # fmt: skip
    header = ["setting", "scenario", "controller", "status", "diverged"]
    header += [f"{k} ({units[k]})" if units.get(k) else k for k in metric_keys]
    header += [f"{k} ({units[k]})" if units.get(k) else k for k in limit_keys]
    lines = [",".join(header)]
    for setting, scenario, name, entry in rows:
        metrics = entry.get("metrics") or {}
        limits = entry.get("physical_limits") or {}
        cells = [setting, scenario, name, str(entry.get("status")), _cell(entry.get("diverged"))]
        cells += [_cell(metrics.get(k)) for k in metric_keys]
        cells += [_cell(limits.get(k)) for k in limit_keys]
        lines.append(",".join(cells))
    return ("\n".join(lines) + "\n").encode("utf-8")


_LIMIT_UNITS = {
    "min_u1": "N", "max_u1": "N", "u1_max": "N", "time_below_zero": "s",
    "time_above_u1_max": "s", "time_negative_rotor_speed_squared": "s",
    "min_rotor_speed_squared": "rad^2/s^2", "duration": "s", "settling_time": "s",
    "rise_time": "s", "final_error_window_start": "s", "final_error_window_end": "s",
    "final_error_drift": "m", "rmse_after_lag": "m", "peak": "m", "peak_time": "s",
}  # fmt: skip


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return format(value, ".10g") if math.isfinite(value) else ""
    return str(value)


#: What the report's workers run, imported once by the server they are forked from.
WORKER_MODULES: tuple[str, ...] = REPORT_WORKER_MODULES


def _start_pool() -> concurrent.futures.Executor | None:
    """Two worker processes, started behind this process (:class:`StartingPool`): the
    robustness campaign runs on one while this process simulates, and the figures are
    rendered on both. Its tasks run in this process if no worker can be started.

    The workers' start waits for the forkserver's imports (below); the tasks submitted
    meanwhile are queued, and this process runs the scenarios instead of waiting. An
    interrupt meanwhile does not wait for those imports (some 25 s on a first run, which
    compiles the kernels): the server is ended, the start then fails at once, and no other
    start method is tried.
    """
    abandoned = threading.Event()

    def abandon() -> None:
        abandoned.set()
        stop_forkserver()

    return StartingPool(functools.partial(_start_workers, abandoned), abandon)


def _start_workers(abandoned: threading.Event | None = None) -> concurrent.futures.Executor | None:
    """The report's two worker processes, started now; None if none can be started.

    Forked from the ``forkserver`` server (:mod:`quadanalysis.interrupts`; ``quadanalysis
    report`` starts it before importing this module, so that it imports
    :data:`WORKER_MODULES` while this process does): each spawned worker imported them itself,
    about 2.5 s of CPU each. Spawned where the method is not available. Each worker freezes
    its heap and raises the collector's thresholds as it starts
    (:func:`~quadanalysis.collector.tune_for_build`).
    """
    for method in ("forkserver", "spawn"):
        if abandoned is not None and abandoned.is_set():
            return None
        try:
            return start_process_pool(_WORKERS, method, WORKER_MODULES, tune_for_build)
        except (OSError, RuntimeError, ValueError, ImportError):
            continue
    return None


def collect(
    config: Settings, progress: Progress = None
) -> tuple[dict[str, Any], dict[str, dict[str, bytes]]]:
    """Compute the study and draw its figures: ``(results, images)`` as the report uses them.

    Parameters
    ----------
    config : Settings
    progress : callable(str) or None

    Returns
    -------
    results : dict
        ``results.json`` (JSON-ready through :func:`~quadanalysis.simulate.dumps_strict`).
    images : dict
        Figure key → ``{"svg": bytes, "png": bytes}``.
    """
    return collect_pending(config, progress).finish()


class Collected:
    """A study computed and its figures drawn, their rendering perhaps still running on the
    report's worker processes (:func:`collect_pending`).

    Meanwhile :meth:`draft` gives ``results.json`` as it will be if every figure renders, and
    each figure's PNG size, which is all the PDF's layout needs; :meth:`finish` waits for the
    figures.
    """

    def __init__(
        self,
        study: Study | None = None,
        rendering: _FigureRendering | None = None,
        order: list[str] | None = None,
        *,
        results: dict[str, Any] | None = None,
        images: dict[str, dict[str, bytes]] | None = None,
    ) -> None:
        self._study, self._rendering, self._order = study, rendering, order or []
        self._finished = (results, images) if results is not None else None

    @classmethod
    def done(cls, results: dict[str, Any], images: dict[str, dict[str, bytes]]) -> Collected:
        """A collection already finished (``results`` and ``images`` as :func:`collect`'s)."""
        return cls(results=results, images=images)

    def draft(self) -> tuple[dict[str, Any], dict[str, tuple[int, int]]] | None:
        """``results.json`` if every figure still rendering renders, and figure key → PNG
        size; None if nothing is still rendering (then :meth:`finish` has it all)."""
        rendering = self._rendering
        if self._finished is not None or rendering is None or not rendering.pending:
            return None
        entries = {key: copy.deepcopy(rendering.entries[key]) for key in self._order}
        return results_data(self._study, entries), dict(rendering.sizes)

    def png(self, key: str) -> bytes:
        """Figure ``key``'s PNG, waited for if it is still rendering (KeyError if it failed)."""
        if self._finished is not None:
            return self._finished[1][key]["png"]
        return self._rendering.png(key)

    def finish(self) -> tuple[dict[str, Any], dict[str, dict[str, bytes]]]:
        """``(results, images)`` as :func:`collect` returns them, once every figure is done."""
        if self._finished is None:
            entries, images = self._rendering.finish(self._order)
            self._finished = (results_data(self._study, entries), images)
        return self._finished


def collect_pending(
    config: Settings, progress: Progress = None, *, lay_out: bool = False
) -> Collected:
    """Compute the study and draw its figures, leaving the last ones rendering on the workers.

    Parameters
    ----------
    config : Settings
    progress : callable(str) or None
    lay_out : bool
        This process lays the PDF out next (:func:`~quadanalysis.report_pdf.lay_out_pdf`):
        the figures drawn last all go to the workers instead of one being rendered here.

    Returns
    -------
    Collected
    """
    pool = None
    try:
        pool = _start_pool()
        tracked = _Tracked(pool) if pool is not None else None
        rendering = _FigureRendering(pool, _WORKERS, tracked.running if tracked else None)
        # The figures of the simulations and the stability evidence are drawn and rendered
        # here while the robustness campaign keeps both workers busy (on a worker that has
        # finished its part of it, if one has).
        study = run_study(
            config,
            progress,
            executor=tracked,
            before_robustness=lambda partial: rendering.draw(plan_figures(partial), here=True),
            before_stability=lambda partial, ready: rendering.draw(
                plan_figures(partial), here=True, until=ready
            ),
        )
        _call(progress, "figures")
        planned = plan_figures(study)
        if lay_out and pool is not None:
            # the rest (the robustness figures) on the workers, the SVGs of the figures
            # rendered here after them: this process lays out the PDF meanwhile
            rendering.draw(planned)
            rendering.send_svgs()
        else:
            # the rest on the workers and here; the SVGs of the figures rendered here so far
            # are sent to the workers after them, and are made while this process renders
            # the HTML and the PDF
            rendering.draw_shared(planned)
    except BaseException:
        if pool is not None:
            stop_workers(pool)  # an interrupt must not wait for the running tasks
        raise
    if pool is not None:
        # the figures still on the workers finish while the HTML and the PDF are made, and
        # are waited for when they are needed (the PNGs) or the files are written (the SVGs)
        pool.shutdown(wait=False)
        _FINISHING.append(pool)
    return Collected(study, rendering, [p.key for p in planned])


#: Worker processes of the report (:func:`_start_pool`).
_WORKERS = 2


class _Tracked(concurrent.futures.Executor):
    """``pool`` as :func:`~quadanalysis.study.run_study` uses it, knowing how many of the
    tasks submitted through it are not done."""

    def __init__(self, pool: concurrent.futures.Executor) -> None:
        self.pool = pool
        self._lock = threading.Lock()
        self._running = 0

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Any:
        future = self.pool.submit(fn, *args, **kwargs)
        with self._lock:
            self._running += 1
        future.add_done_callback(self._done)
        return future

    def _done(self, future: concurrent.futures.Future) -> None:
        with self._lock:
            self._running -= 1

    def running(self) -> int:
        """Tasks submitted and not done."""
        with self._lock:
            return self._running

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        self.pool.shutdown(wait=wait, cancel_futures=cancel_futures)


#: Pools of :func:`collect` whose workers are finishing the SVGs (joined by build_report).
_FINISHING: list[concurrent.futures.Executor] = []


def _stop_finishing() -> None:
    """Stop the workers of :func:`collect_pending`'s pools now (an error or an interrupt)."""
    while _FINISHING:
        stop_workers(_FINISHING.pop())


def _join_workers() -> None:
    """Wait for the workers of :func:`collect`'s pools to exit (their work is done once the
    files are written), so that none is left when the command ends and their parent has
    reaped them (their CPU time is then counted with the command's)."""
    while _FINISHING:
        _FINISHING.pop().shutdown(wait=True)


# --------------------------------------------------------------------------------------------
# rendering
# --------------------------------------------------------------------------------------------


def templates_dir() -> Path:
    """Directory of the jinja2 templates (``templates/``; ``QUADANALYSIS_TEMPLATES`` overrides)."""
    override = os.environ.get("QUADANALYSIS_TEMPLATES")
    if override:
        return Path(override)
    return Path(__file__).resolve().parent.parent / "templates"


@functools.lru_cache(maxsize=4)
def _template_cache(directory: str | None = None) -> Any:
    """jinja2's compiled templates kept between processes, or None where that cannot be.

    Compiling the report's 19 templates was about 0.4 s of every build's main process; jinja2
    keys each compiled template by the checksum of its source (and its own and Python's
    versions), so an edited template is compiled again, never taken stale. The directory is
    jinja2's default, one per user in the temporary directory with only its owner allowed
    in. A cache that cannot be read or written is passed over: the template is compiled, as
    without one.
    """
    import jinja2

    class TemplateCache(jinja2.FileSystemBytecodeCache):
        def load_bytecode(self, bucket: Any) -> None:
            try:
                super().load_bytecode(bucket)
            except (OSError, EOFError, ValueError, TypeError, pickle.UnpicklingError):  # corrupt
                bucket.reset()

        def dump_bytecode(self, bucket: Any) -> None:
            try:
                super().dump_bytecode(bucket)
            except OSError:
                pass

    try:
        return TemplateCache(directory)
    except (OSError, RuntimeError):  # no safe temporary directory
        return None


def _environment(template_cache: Any = None):
    import jinja2

    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(templates_dir())),
        bytecode_cache=template_cache if template_cache is not None else _template_cache(),
        autoescape=jinja2.select_autoescape(
            enabled_extensions=("html", "j2", "htm"), default_for_string=True, default=True
        ),
        undefined=jinja2.StrictUndefined,
        extensions=["jinja2.ext.do"],
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
    )
    env.filters["num"] = format_number
    env.filters["pct"] = lambda v, d=3: format_number(v, d) + (" %" if _finite(v) else "")
    env.filters["finite"] = _finite
    env.tests["finite"] = _finite
    env.filters["plain"] = _plain_name
    env.filters["value_text"] = value_text
    env.filters["prose_math"] = prose_math
    env.filters["percent"] = lambda v: (
        prose_number(100.0 * v) + " %" if _finite(v) else format_number(v)
    )
    env.filters["prose"] = prose_number
    env.filters["sentence"] = lambda v: str(v)[:1].upper() + str(v)[1:]
    env.filters["strip_prefix"] = _strip_prefix
    env.filters["lookup"] = lambda keys, mapping: [mapping.get(k, k) for k in keys or []]
    return env


_SUPERSCRIPT = str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻")


def _power_of_ten(match: re.Match) -> str:
    """ "2.35e+04" → "2.35 × 10⁴" (Python's float text in an analysis' sentence)."""
    exponent = (match.group(2) + match.group(3)).translate(_SUPERSCRIPT)
    return f"{match.group(1)} × 10{exponent}"


_ASCII_MATH = (
    (re.compile(r"\bw -> inf\b"), "ω → ∞"),
    (re.compile(r"-> ?inf\b"), "→ ∞"),
    (re.compile(r"->"), "→"),
    (re.compile(r"<="), "≤"),
    (re.compile(r">="), "≥"),
    (re.compile(r"!="), "≠"),
    (re.compile(r"(?<![\w.])-(?=\d)"), "−"),
    (re.compile(r"(?<=[\s=(])-(?=[A-Za-zη(])"), "−"),
    (re.compile(r"(?<=\d) deg\b"), "°"),
    (re.compile(r"\bdt = "), "Δt = "),
    (re.compile(r"\bx'Px\b"), "xᵀPx"),
    (re.compile(r" - "), " − "),
    (re.compile(r"V' "), "V̇ "),
    (re.compile(r"\beta\b"), "η"),
    (re.compile(r"\b(\d(?:\.\d+)?)e\+?(-?)0*(\d+)\b"), _power_of_ten),
    (re.compile(r"\^2\b"), "²"),
    (re.compile(r"\^3\b"), "³"),
    (re.compile(r"(?<=\w) (?=m²|s²|m\b/)"), "·"),
    (re.compile(r"(?<=\bN) (?=m\b)"), "·"),
    (re.compile(r"\bdU1\b"), "δU1"),
)


def prose_math(text: Any) -> str:
    """Text from the analyses as a reader should see it: ASCII mathematics (``w -> inf``,
    ``<=``, ``-180 deg``, ``dt``) in the report's Unicode (``ω → ∞``, ``≤``, ``−180°``, ``Δt``).

    Parameters
    ----------
    text : str or any
        Non-strings pass through :func:`format_number`.

    Returns
    -------
    str
    """
    if not isinstance(text, str):
        return format_number(text)
    for pattern, replacement in _ASCII_MATH:
        text = pattern.sub(replacement, text)
    return text


def _strip_prefix(text: Any, prefix: Any) -> str:
    """``text`` without a leading ``prefix`` (and the ": " after it)."""
    text, prefix = str(text), str(prefix)
    if prefix and text.lower().startswith(prefix.lower()):
        text = text[len(prefix) :].lstrip(" :,")
    return text


def _finite(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(
        value)  # fmt: skip


def _plain_name(key: Any) -> str:
    return str(key).replace("_", " ")


def render_html(results: dict[str, Any], figures: dict[str, dict[str, bytes]]) -> str:
    """Render the report HTML from :func:`collect`'s output.

    Parameters
    ----------
    results, figures
        As returned by :func:`collect`.

    Returns
    -------
    str
        One self-contained HTML document (inline CSS, data-URI PNG images, no script).
    """
    images = {
        key: "data:image/png;base64," + base64.b64encode(data["png"]).decode("ascii")
        for key, data in figures.items()
    }
    return _render_html(results, images)


def _render_html(results: dict[str, Any], images: dict[str, str]) -> str:
    """The report HTML with ``images`` (figure key → the ``src`` of its image)."""
    env = _environment()
    figures = images
    manifest = [
        {"key": s.key, "label": s.label, "caption": s.caption, "scenario": s.scenario,
         "controller": s.controller, "paper_says": s.paper_says}
        for s in FIGURE_MANIFEST
    ]  # fmt: skip
    supplementary = [
        {"key": s.key, "label": s.label, "caption": s.caption, "scenario": s.scenario}
        for s in (*SUPPLEMENTARY_FIGURES, *controller_figures())
    ]
    limited = [
        {"key": s.key, "label": s.label, "caption": s.caption, "scenario": s.scenario,
         "controller": s.controller}
        for s in LIMITED_MANIFEST
    ]  # fmt: skip
    figure_files = [
        (key, entry["label"], entry["files"]["csv"])
        for key, entry in results["figures"].items()
        if entry.get("status") == "ok" and "csv" in entry.get("files", {}) and key in figures
    ]
    stability_keys = [k for k in results["figures"] if k.startswith("stability-")]
    robustness_keys = [k for k in results["figures"] if k.startswith("robustness-")]
    template = env.get_template("report.html.j2")
    return template.render(
        r=results,
        images=images,
        manifest=manifest,
        supplementary=supplementary,
        limited_manifest=limited,
        scorecard_figure={
            "key": SCORECARD_FIGURE.key,
            "label": SCORECARD_FIGURE.label,
            "caption": SCORECARD_FIGURE.caption,
        },
        verdicts=VERDICTS,
        verdict_rules=VERDICT_RULES,
        part_rules=PART_RULES,
        figure_files=figure_files,
        stability_keys=stability_keys,
        robustness_keys=robustness_keys,
        tables=TABLE_MANIFEST,
        metric_columns=METRIC_COLUMNS,
        measured_keys=MEASURED_KEYS,
        controllers=CONTROLLER_NAMES,
        paper_controllers=PAPER_CONTROLLERS,
        run_scenarios=RUN_SCENARIOS,
        scenario_kinds={name: s["kind"] for name, s in results["scenario_definitions"].items()},
    )


# --------------------------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------------------------


def _validate_formats(formats: Iterable[str]) -> tuple[str, ...]:
    if isinstance(formats, str):
        formats = (formats,)
    formats = tuple(formats)
    bad = [f for f in formats if f not in ("html", "pdf")]
    if bad or not formats:
        raise ValueError(f"formats={formats!r} is invalid: choose one or both of 'html', 'pdf'")
    return formats


def _render(
    collected: Collected, formats: tuple[str, ...], progress: Progress
) -> tuple[dict[str, Any], dict[str, dict[str, bytes]], str, bytes | None, Exception | None]:
    """``(results, figures, html, pdf, pdf_error)`` of a build.

    With figures still rendering on the workers and a PDF asked for, the PDF is laid out
    meanwhile from the HTML as it will be (:meth:`Collected.draft`), then written with the
    figures once they are done. Should a figure fail to render, or a PNG not have the size
    it was laid out for, the HTML and the PDF are rendered again from what was finished:
    the files are those the plain path (:func:`render_html`, :func:`render_pdf`) gives.
    """
    draft = collected.draft() if "pdf" in formats else None
    if draft is not None:
        draft_results, sizes = draft
        _call(progress, "render HTML")
        keys = [k for k, e in draft_results["figures"].items() if e["status"] == "ok"]
        named = _render_html(draft_results, {key: figure_token(key) for key in keys})
        _call(progress, "lay out PDF")
        try:
            layout = lay_out_pdf(named, sizes)
        except PDFBackendError as error:
            results, figures = collected.finish()
            return results, figures, render_html(results, figures), None, error
        except StaleLayout:
            layout = None
        if layout is not None:
            _call(progress, "write PDF")
            try:
                pdf_bytes = layout.write(collected.png)
            except (StaleLayout, KeyError):
                pdf_bytes = None
            results, figures = collected.finish()
            if pdf_bytes is not None and results["figures"] == draft_results["figures"]:
                return (
                    results,
                    figures,
                    fill_figures(named, {k: figures[k]["png"] for k in keys}),
                    pdf_bytes,
                    None,
                )
    results, figures = collected.finish()
    _call(progress, "render HTML")
    html = render_html(results, figures)
    pdf_bytes, pdf_error = None, None
    if "pdf" in formats:
        _call(progress, "render PDF")
        try:
            pdf_bytes = render_pdf(html)
        except PDFBackendError as error:
            pdf_error = error
    return results, figures, html, pdf_bytes, pdf_error


def build_report(
    config: Settings,
    out_dir: str | os.PathLike,
    formats: Iterable[str] = ("html", "pdf"),
    progress: Progress = None,
) -> dict[str, Any]:
    """Compute, render and write the report.

    Parameters
    ----------
    config : Settings
        From :func:`quadanalysis.settings.load_settings`.
    out_dir : path-like
        Output directory (created). Written there: ``report.html`` (if "html" in
        ``formats``), ``report.pdf`` (if "pdf"), ``results.json``, ``metrics.csv``,
        ``figures/*.svg|png`` and the plotted series ``figures/*.csv`` always.
    formats : iterable of {"html", "pdf"}
    progress : callable(str) or None
        Called with a step name before each step that takes more than a moment.

    Returns
    -------
    dict
        ``{"out_dir": Path, "files": [Path, ...], "failed_sections": [...],
        "failed_figures": [...]}``. A failed section is shown as FAILED in the report; it
        does not raise.

    Raises
    ------
    ValueError
        ``formats`` is not a subset of {"html", "pdf"}, or ``out_dir`` is refused by
        :class:`~quadanalysis.publish.OutputDirectory` (a file, not writable, its parent
        cannot be created, ...). Nothing is written.
    PDFBackendError
        "pdf" was asked for but weasyprint/Pango cannot be loaded. ``report.html`` (written
        even if only "pdf" was asked for), ``results.json`` and the figures are written first;
        a previous ``report.pdf`` is gone, since it would no longer match.
    ReportError
        ``SOURCE_DATE_EPOCH`` is set but not an integer.

    Notes
    -----
    Written and published by :mod:`quadanalysis.publish`: ``out_dir`` is checked and a
    staging directory beside it created before any work; the files are written there and the
    two directories swapped as a whole, so an exception or a signal at any moment leaves
    ``out_dir`` the complete previous report or the complete new one. The directory then
    holds this build's files only, plus the files no build of ours wrote (kept).
    """
    formats = _validate_formats(formats)
    target = OutputDirectory(out_dir)  # checked before any work
    try:
        # the staging directory is created now: the probe that the parent is writable
        with tuned_for_build(), target.staging() as stage:
            collected = collect_pending(config, progress, lay_out="pdf" in formats)
            results, figures, html, pdf_bytes, pdf_error = _render(collected, formats, progress)
            _call(progress, "write files")
            files = report_files(results, figures, html, pdf_bytes, "html" in formats)
            published = stage.publish(files)
    except BaseException:
        _stop_finishing()  # the figures still rendering are not wanted any more
        raise
    _join_workers()
    if pdf_error is not None:
        raise pdf_error
    summary = results["summary"]
    return {
        "out_dir": target.path,
        "files": published,
        "failed_sections": summary["failed_sections"],
        "failed_figures": summary["failed_figures"],
    }


def report_files(
    results: dict[str, Any],
    figures: dict[str, dict[str, bytes]],
    html: str,
    pdf: bytes | None,
    with_html: bool,
) -> dict[str, bytes]:
    """The files of one build, relative path → bytes, in publishing order.

    ``report.html`` is written when asked for, and also when the PDF was asked for but could
    not be rendered (so that the build still leaves a readable report).
    """
    files: dict[str, bytes] = {}
    for key in sorted(figures):
        for kind in (*FIGURE_FILE_KINDS, "csv"):  # the plotted series too, where a figure has
            if kind in figures[key]:
                files[f"figures/{key}.{kind}"] = figures[key][kind]
    files["results.json"] = (dumps_strict(results) + "\n").encode("utf-8")
    files["metrics.csv"] = metrics_csv(results)
    if pdf is not None:
        files["report.pdf"] = pdf
    if with_html or pdf is None:
        files["report.html"] = html.encode("utf-8")
    return files
