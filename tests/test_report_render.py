"""The fast paths of the report's rendering: RGB figure PNGs, and their pixel data embedded
in the PDF as it is."""

from __future__ import annotations

import concurrent.futures
import io
import multiprocessing
import os
import re
import zlib
from typing import Any

import numpy as np
import pytest
from PIL import Image

from quadanalysis.figures.style import (
    PNG_DPI,
    FigureRecipe,
    figure_bytes,
    figure_png,
    figure_svg,
    new_figure,
    png_size,
    sized,
    style_context,
)
from quadanalysis.report_pdf import _png_passthrough, png_pixel_data


def _figure(face: str = "white"):
    with style_context():
        fig = new_figure(4.0, 2.5)
        fig.set_facecolor(face)
        ax = fig.add_subplot()
        t = np.linspace(0.0, 2.0, 400)
        ax.plot(t, np.sin(8 * t), label="sin")
        ax.fill_between(t, -0.5, 0.5, alpha=0.3)
        ax.set_xlabel("time t (s)")
        ax.set_title("a title")
    return fig


def _matplotlib_png(fig) -> bytes:
    """The PNG matplotlib itself writes (RGBA)."""
    with style_context():
        out = io.BytesIO()
        fig.savefig(out, format="png", dpi=PNG_DPI)
    return out.getvalue()


def _interlaced(data: bytes) -> bytes:
    """``data`` marked Adam7-interlaced (Pillow never writes one): the IHDR's last byte."""
    at = 8 + 8 + 12  # signature, IHDR length and type, width height depth type compr. filter
    return data[:at] + b"\x01" + data[at + 1 :]


def _png(array: np.ndarray, mode: str, **options) -> bytes:
    out = io.BytesIO()
    Image.fromarray(array, mode).save(out, format="png", **options)
    return out.getvalue()


def test_figure_png_is_rgb_with_matplotlibs_pixels():
    png = figure_png(_figure())
    image = Image.open(io.BytesIO(png))
    assert image.mode == "RGB" and image.format == "PNG"
    assert round(image.info["dpi"][0]) == PNG_DPI
    assert b"tEXt" not in png and b"iTXt" not in png  # no Software entry, no date
    reference = Image.open(io.BytesIO(_matplotlib_png(_figure()))).convert("RGBA")
    assert np.asarray(reference)[..., 3].min() == 255  # an opaque figure
    assert np.array_equal(np.asarray(image), np.asarray(reference)[..., :3])


def test_figure_png_composites_a_transparent_face_on_white(monkeypatch):
    from quadanalysis.figures import style

    monkeypatch.setitem(style.RC_PARAMS, "savefig.facecolor", "none")  # a see-through face
    png = figure_png(_figure(face="none"))
    image = np.asarray(Image.open(io.BytesIO(png)))
    assert image.shape[2] == 3
    # the corner (no axes there) is the white a viewer shows under a transparent face
    assert (image[0, 0] == 255).all()
    reference = np.asarray(Image.open(io.BytesIO(_matplotlib_png(_figure(face="none")))))
    assert reference[0, 0, 3] == 0


def test_figure_bytes_deterministic_and_same_as_png_then_svg():
    first, second = figure_bytes(_figure()), figure_bytes(_figure())
    assert first == second
    fig = _figure()
    assert figure_png(fig) == first["png"]
    assert figure_svg(fig) == first["svg"]


def test_png_pixel_data_is_the_idat_stream_of_an_rgb_png():
    rng = np.random.default_rng(3)
    pixels = rng.integers(0, 256, size=(37, 53, 3), dtype=np.uint8)
    data = png_pixel_data(_png(pixels, "RGB", compress_level=1))
    assert data is not None
    raw = zlib.decompress(data)
    # one filter byte and 3 bytes a pixel per row: what /Predictor 15 /Colors 3 reads
    assert len(raw) == 37 * (1 + 53 * 3)
    # a large image is written in several IDAT chunks: all of them, in order
    big = rng.integers(0, 256, size=(400, 500, 3), dtype=np.uint8)
    big_png = _png(big, "RGB", compress_level=0)
    assert big_png.count(b"IDAT") > 1
    assert len(zlib.decompress(png_pixel_data(big_png))) == 400 * (1 + 500 * 3)


@pytest.mark.parametrize(
    "data",
    [
        _png(np.zeros((4, 5, 4), dtype=np.uint8), "RGBA"),
        _png(np.zeros((4, 5), dtype=np.uint8), "L"),
        _interlaced(_png(np.zeros((40, 50, 3), dtype=np.uint8), "RGB")),
        _png(np.zeros((4, 5, 3), dtype=np.uint8), "RGB", transparency=(0, 0, 0)),
        b"GIF89a not a png",
        b"",
    ],
    ids=["rgba", "grey", "interlaced", "transparency", "not-png", "empty"],
)
def test_png_pixel_data_refuses_what_the_pdf_cannot_take_as_it_is(data):
    assert png_pixel_data(data) is None


def test_truncated_png_is_refused():
    data = _png(np.zeros((4, 5, 3), dtype=np.uint8), "RGB")
    assert png_pixel_data(data[:-20]) is None


def test_passthrough_embeds_the_figure_pixels_and_is_restored():
    weasyprint = pytest.importorskip("weasyprint")
    from weasyprint.images import RasterImage

    original = RasterImage.__dict__["_get_png_data"]
    png = figure_png(_figure())
    idat = png_pixel_data(png)
    with _png_passthrough():
        assert RasterImage._get_png_data(Image.open(io.BytesIO(png))) == idat
        # an RGBA image goes weasyprint's own way
        rgba = Image.open(io.BytesIO(_matplotlib_png(_figure())))
        assert RasterImage._get_png_data(rgba) == original.__func__(rgba)
        import base64

        html = (
            "<html><body><img style='width:10cm' src='data:image/png;base64,"
            + base64.b64encode(png).decode("ascii")
            + "'></body></html>"
        )
        pdf = weasyprint.HTML(string=html).write_pdf()
    assert idat in pdf  # stored as it is, not compressed again
    assert RasterImage.__dict__["_get_png_data"] is original


def test_each_image_is_one_draw_and_the_layout_one_run(monkeypatch):
    """savefig with a layout engine draws a figure twice (once only to lay it out); the
    layout runs once before the PNG, and the PNG and the SVG are one draw each."""
    from matplotlib.figure import Figure
    from matplotlib.layout_engine import ConstrainedLayoutEngine

    draws, layouts = [], []
    draw, execute = Figure.draw, ConstrainedLayoutEngine.execute
    monkeypatch.setattr(Figure, "draw", lambda self, r: draws.append(1) or draw(self, r))
    monkeypatch.setattr(
        ConstrainedLayoutEngine, "execute", lambda self, f: layouts.append(1) or execute(self, f)
    )
    fig = _figure()
    figure_png(fig)
    assert (len(draws), len(layouts)) == (1, 1)
    figure_svg(fig)
    assert (len(draws), len(layouts)) == (2, 1)
    fig = _figure()
    figure_bytes(fig)
    assert (len(draws), len(layouts)) == (4, 2)
    assert isinstance(fig.get_layout_engine(), ConstrainedLayoutEngine)  # restored


def _worker_state() -> tuple[int, str | None, Any, bool, str]:
    import multiprocessing
    import signal

    from quadanalysis.interrupts import HANDLED_SIGNALS

    blocked = signal.pthread_sigmask(signal.SIG_BLOCK, [])
    return (
        os.getppid(),
        os.environ.get("QUADANALYSIS_TEST_NOW"),
        signal.getsignal(signal.SIGINT),
        any(s in blocked for s in HANDLED_SIGNALS),
        multiprocessing.get_start_method(),
    )


def test_forkserver_workers_start_as_spawned_ones_do(monkeypatch):
    """Forked from the server, not from this process: SIGINT ignored, the handled signals
    unblocked, this process's environment of when they start, spawn as the start method."""
    import signal

    from quadanalysis.interrupts import start_forkserver, start_process_pool, stop_forkserver

    monkeypatch.delenv("QUADANALYSIS_TEST_NOW", raising=False)
    assert start_forkserver(("quadanalysis.interrupts",))
    monkeypatch.setenv("QUADANALYSIS_TEST_NOW", "yes")  # after the server started
    pool = start_process_pool(2, "forkserver")
    try:
        states = [pool.submit(_worker_state).result(timeout=120) for _ in range(2)]
    finally:
        pool.shutdown(wait=True)
        stop_forkserver()
    for parent, value, sigint, blocked, method in states:
        assert parent != os.getpid()  # the server's child
        assert method == "spawn"  # as a spawned worker's (numba then takes no fork lock)
        assert value == "yes"
        assert sigint == signal.SIG_IGN
        assert not blocked
    from multiprocessing import forkserver

    assert forkserver._forkserver._forkserver_pid is None  # stopped and reaped
    stop_forkserver()  # nothing to stop: no error


def test_report_starts_its_workers_from_the_forkserver(monkeypatch):
    from quadanalysis import report
    from quadanalysis.collector import tune_for_build
    from quadanalysis.interrupts import REPORT_WORKER_MODULES

    seen = []
    monkeypatch.setattr(
        report,
        "start_process_pool",
        lambda n, method, preload, prepare: seen.append((n, method, preload, prepare)),
    )
    pool = report._start_pool()  # started behind this process
    pool.shutdown(wait=True)
    assert seen == [(2, "forkserver", REPORT_WORKER_MODULES, tune_for_build)]
    assert "quadanalysis.report" in REPORT_WORKER_MODULES
    assert "control" in REPORT_WORKER_MODULES  # the main process does not import it


def _collector_state() -> tuple[tuple[int, int, int], int]:
    import gc

    return gc.get_threshold(), gc.get_freeze_count()


@pytest.mark.parametrize("method", ["forkserver", "spawn"])
def test_each_worker_runs_its_preparation_as_it_starts(method):
    """The report's workers tune their collector in the worker (forked or spawned), not in
    the server, which would make the first worker wait for it."""
    from quadanalysis.collector import BUILD_THRESHOLDS, tune_for_build
    from quadanalysis.interrupts import start_process_pool, stop_forkserver

    pool = start_process_pool(2, method, ("quadanalysis.collector",), tune_for_build)
    try:
        states = [pool.submit(_collector_state).result(timeout=120) for _ in range(4)]
        plain = start_process_pool(1, method, ("quadanalysis.collector",))
        try:
            untouched = plain.submit(_collector_state).result(timeout=120)
        finally:
            plain.shutdown(wait=True)
    finally:
        pool.shutdown(wait=True)
        stop_forkserver()
    for thresholds, frozen in states:
        assert tuple(thresholds) == BUILD_THRESHOLDS
        assert frozen > 1000
    # without a preparation a worker keeps Python's defaults: the server was not changed
    assert tuple(untouched[0]) != BUILD_THRESHOLDS and untouched[1] == 0


def test_a_pickled_figure_renders_as_the_original():
    """The report's workers render figures sent to them pickled (their canvas comes back as
    the base canvas, not Agg's): the same bytes as here."""
    import pickle

    here = figure_bytes(_figure())
    there = pickle.loads(pickle.dumps(_figure()))
    assert figure_bytes(there) == here
    fig = _figure()
    png = figure_png(fig)
    assert figure_svg(pickle.loads(pickle.dumps(fig))) == here["svg"]
    assert png == here["png"]


class _RecordingExecutor(concurrent.futures.Executor):
    """Runs what is submitted at once, on a pickled copy of its arguments as a worker
    process would, and notes it in order (function name, figure title). (Not threads:
    matplotlib's rcParams are global.)"""

    def __init__(self) -> None:
        self.log: list[tuple[str, str]] = []

    def submit(self, fn, *args, **kwargs):
        import pickle

        title = args[0]._suptitle.get_text() if args and hasattr(args[0], "_suptitle") else ""
        if args and isinstance(args[0], FigureRecipe):  # a figure still to build: its title
            title = f"recipe {args[0].args[0]}"
        self.log.append((fn.__name__, title))
        future: concurrent.futures.Future = concurrent.futures.Future()
        future.set_result(fn(*pickle.loads(pickle.dumps(args)), **kwargs))
        return future


def _planned(key: str):
    from types import SimpleNamespace

    def draw():
        fig = _figure()
        fig.suptitle(key)
        return fig

    return SimpleNamespace(key=key, label=key, caption="", notes=(), draw=draw, table=None,
                           error=None)  # fmt: skip


def test_shared_rendering_gives_the_bytes_of_one_process_and_svgs_last():
    from quadanalysis.report import _FigureRendering

    alone = _FigureRendering(None)
    alone.draw([_planned(k) for k in ("a", "b", "c", "d", "e")])
    expected = alone.finish(["a", "b", "c", "d", "e"])

    executor = _RecordingExecutor()
    rendering = _FigureRendering(executor)
    rendering.draw([_planned("a"), _planned("b")], here=True)  # the workers busy elsewhere
    assert executor.log == []  # their SVGs wait
    rendering.draw_shared([_planned(k) for k in ("a", "b", "c", "d", "e")])
    entries, images = rendering.finish(["a", "b", "c", "d", "e"])
    # c here (PNG), d and e whole on the workers, queued before every SVG of a figure
    # rendered here
    assert executor.log == [
        ("_render_figure_worker", "d"),
        ("_render_figure_worker", "e"),
        ("_render_svg_worker", "a"),
        ("_render_svg_worker", "b"),
        ("_render_svg_worker", "c"),
    ]
    assert entries == expected[0]
    assert {k: dict(v.resolved() if hasattr(v, "resolved") else v) for k, v in images.items()} == (
        expected[1]
    )


@sized(4.0, 2.5)
def _titled_figure(title: str):
    """:func:`_figure` (4 in by 2.5 in) titled, as a recipe's drawing function."""
    fig = _figure()
    fig.suptitle(title)
    return fig


def _recipe_planned(key: str, recipe=None):
    from quadanalysis.figures.study_figures import PlannedFigure

    return PlannedFigure(key, key, key, recipe or FigureRecipe(_titled_figure, (key,)))


def test_a_recipe_goes_to_a_worker_whole_its_size_from_its_declaration():
    from quadanalysis.report import _FigureRendering

    keys = ["a", "b", "c"]
    alone = _FigureRendering(None)
    alone.draw([_recipe_planned(k) for k in keys])
    expected = alone.finish(keys)

    busy = [2]
    executor = _RecordingExecutor()
    rendering = _FigureRendering(executor, 2, lambda: busy[0])
    rendering.draw([_recipe_planned("a")], here=True)  # both workers busy: built here
    busy[0] = 0
    rendering.draw([_recipe_planned(k) for k in keys])
    # b and c sent as recipes (built on the worker), a's SVG from the figure built here
    assert executor.log == [("_draw_figure_worker", "recipe b"),
                            ("_draw_figure_worker", "recipe c")]  # fmt: skip
    assert [key for key, _ in rendering.svg_later] == ["a"]
    sizes = {k: png_size(_titled_figure(k)) for k in keys}
    assert rendering.sizes == sizes == {k: (600, 375) for k in keys}
    entries, images = rendering.finish(keys)
    assert entries == expected[0]
    assert {k: dict(v.resolved() if hasattr(v, "resolved") else v) for k, v in images.items()} == (
        expected[1]
    )


def test_drawing_until_a_condition_stops_before_the_next_figure_and_a_later_call_goes_on():
    from quadanalysis.report import _FigureRendering

    keys = ["a", "b", "c", "d"]
    alone = _FigureRendering(None)
    alone.draw([_recipe_planned(k) for k in keys])
    expected = alone.finish(keys)

    rendering = _FigureRendering(None)
    asked = []

    def done() -> bool:
        asked.append(len(rendering.entries))
        return len(asked) > 2

    rendering.draw([_recipe_planned(k) for k in keys], until=done)
    assert list(rendering.entries) == ["a", "b"]  # asked before each: a, b drawn, then done
    rendering.draw([_recipe_planned(k) for k in keys], until=lambda: False)
    assert list(rendering.entries) == keys
    entries, images = rendering.finish(keys)
    assert entries == expected[0] and images == expected[1]


def test_a_recipe_failing_on_a_worker_fails_its_figure_alone():
    """A recipe that raises where it is built, on a worker process: that figure is FAILED with
    the error and where it was raised there, no file; the others render as here."""
    import multiprocessing
    from types import SimpleNamespace

    from quadanalysis.figures.stability_figures import mpc_lyapunov_figure
    from quadanalysis.report import _FigureRendering

    no_trajectory = FigureRecipe(mpc_lyapunov_figure, (SimpleNamespace(trajectory=None),))
    planned = [_recipe_planned("a"), _recipe_planned("b", no_trajectory), _recipe_planned("c")]
    spawn = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(1, mp_context=spawn) as pool:
        rendering = _FigureRendering(pool)
        rendering.draw(planned)
        assert set(rendering.pending) == {"a", "b", "c"}  # none built here
        entries, images = rendering.finish(["a", "b", "c"])
    failed = entries["b"]
    assert failed["status"] == "failed" and failed["files"] == {} and "b" not in images
    assert failed["error"].startswith("ValueError: mpc has no simulated trajectory")
    assert "stability_figures.py" in failed["error"] and "in mpc_lyapunov_figure" in failed["error"]
    for key in ("a", "c"):
        assert entries[key]["status"] == "ok" and entries[key]["error"] is None
        assert images[key] == figure_bytes(_titled_figure(key))


def test_figures_by_name_takes_the_images_out_of_the_html():
    import base64

    from quadanalysis.report_pdf import _figures_by_name

    one, two = figure_png(_figure()), b"\x89PNG other"

    def uri(data: bytes) -> str:
        return "data:image/png;base64," + base64.b64encode(data).decode("ascii")

    html = f"<p>x</p><img src='{uri(one)}'><img src='{uri(two)}'><img src='{uri(one)}'>"
    short, figures = _figures_by_name(html)
    assert "base64" not in short and len(short) < 200
    names = re.findall(r"src='([^']+)'", short)
    assert names[0] == names[2] != names[1]  # one name an image
    assert [figures[n] for n in names] == [one, two, one]
    assert _figures_by_name("<p>no image</p>") == ("<p>no image</p>", {})


def test_pdf_of_a_figure_by_name_shows_the_figure():
    pytest.importorskip("weasyprint")
    pdfium = pytest.importorskip("pypdfium2")
    import base64

    from quadanalysis.report import render_pdf

    png = figure_png(_figure())
    html = (
        "<html><body><img style='width:10cm' src='data:image/png;base64,"
        + base64.b64encode(png).decode("ascii")
        + "'></body></html>"
    )
    pdf = render_pdf(html)
    assert png_pixel_data(png) in pdf
    page = pdfium.PdfDocument(pdf)[0].render(scale=1).to_pil().convert("L")
    assert (np.asarray(page) < 128).mean() > 0.002  # the figure's lines and text are there


def test_a_figure_to_render_here_goes_to_a_free_worker():
    from quadanalysis.report import _FigureRendering, _Tracked

    busy = [2]
    executor = _RecordingExecutor()
    rendering = _FigureRendering(executor, 2, lambda: busy[0])
    rendering.draw([_planned("a")], here=True)  # both workers on the campaign: here
    busy[0] = 1
    rendering.draw([_planned("b")], here=True)  # one free: there, whole
    rendering.draw([_planned("c")], here=True)  # (b is done at once here, so c too)
    assert executor.log == [("_render_figure_worker", "b"), ("_render_figure_worker", "c")]
    assert [key for key, _ in rendering.svg_later] == ["a"]
    pending: concurrent.futures.Future = concurrent.futures.Future()
    rendering.pending["x"] = pending  # a figure still rendering on the free worker
    assert not rendering._worker_free()
    pending.set_result({})
    assert rendering._worker_free()

    tracked = _Tracked(concurrent.futures.ThreadPoolExecutor(max_workers=1))
    gate = __import__("threading").Event()
    futures = [tracked.submit(gate.wait, 30) for _ in range(3)]
    assert tracked.running() == 3
    gate.set()
    for future in futures:
        future.result(timeout=30)
    tracked.shutdown()
    assert tracked.running() == 0


# ---------------------------------------------------------------- compiled templates kept


def test_a_template_edited_after_it_was_cached_renders_as_edited(tmp_path, monkeypatch):
    import quadanalysis.report as report

    templates = tmp_path / "templates"
    templates.mkdir()
    (templates / "t.html.j2").write_text("first {{ x }}")
    monkeypatch.setattr(report, "templates_dir", lambda: templates)
    (tmp_path / "cache").mkdir()
    cache = report._template_cache.__wrapped__(str(tmp_path / "cache"))
    assert report._environment(cache).get_template("t.html.j2").render(x=1) == "first 1"
    assert len(list((tmp_path / "cache").iterdir())) == 1  # compiled and kept
    (templates / "t.html.j2").write_text("second {{ x }}")
    # a new process's environment (a new one here): the kept code of the old source unused
    assert report._environment(cache).get_template("t.html.j2").render(x=2) == "second 2"


def test_a_corrupt_or_unwritable_cache_is_passed_over(tmp_path, monkeypatch):
    import quadanalysis.report as report

    templates = tmp_path / "templates"
    templates.mkdir()
    (templates / "t.html.j2").write_text("value {{ x }}")
    monkeypatch.setattr(report, "templates_dir", lambda: templates)
    directory = tmp_path / "cache"
    directory.mkdir()
    cache = report._template_cache.__wrapped__(str(directory))
    report._environment(cache).get_template("t.html.j2")
    (kept,) = directory.iterdir()
    kept.write_bytes(kept.read_bytes()[:40])  # cut short: marshal cannot read it
    assert report._environment(cache).get_template("t.html.j2").render(x=3) == "value 3"
    # a cache where nothing can be read or written (its directory is a file)
    blocked = tmp_path / "not-a-directory"
    blocked.write_text("")
    cache = report._template_cache.__wrapped__(str(blocked))
    assert report._environment(cache).get_template("t.html.j2").render(x=4) == "value 4"


# ------------------------------------------------ work remembered between a figure's passes
#
# style._render_memo remembers, while one figure renders, the ticks and text layouts its
# layout and drawings would compute again. Each figure below is rendered with it and on
# matplotlib's own path (style.RENDER_MEMO off: the code as it was), built afresh for each, and
# the bytes compared; the mutation tests show that a memo keyed on too little (ticks kept
# across a resize, an Agg text layout reused by the SVG, ...) would fail that comparison.


def _lines_offset_log():
    """Offset text, a log axis, a twin axis, a legend below the panels."""
    from quadanalysis.figures.style import figure_legend

    with style_context():
        fig = new_figure(7.0, 4.0)
        top, bottom = fig.subplots(2, 1, sharex=True)
        t = np.linspace(0.0, 20.0, 500)
        top.plot(t, 1.0e5 + 3e-3 * np.sin(t), label="offset")
        top.set_ylabel("a long label h (m)")
        top.set_title("offset text on y")
        twin = top.twinx()
        twin.plot(t, np.cos(t), color="C1", label="twin")
        bottom.semilogy(t, 1e-3 + np.exp(-t / 3), label="log")
        bottom.set_xlabel("time t (s)")
        figure_legend(fig, ncols=3)
    return fig


def _shared_unequal():
    """One ticker shared by panels of different widths; log-log axes beside them."""
    with style_context():
        fig = new_figure(7.0, 4.0)
        grid = fig.add_gridspec(2, 3)
        wide = fig.add_subplot(grid[0, :])
        narrow = fig.add_subplot(grid[1, 0], sharex=wide)
        other = fig.add_subplot(grid[1, 1:])
        x = np.linspace(2.0e6, 2.0e6 + 7.0, 100)
        wide.plot(x, np.sin(x))
        narrow.plot(x, np.cos(x))
        other.loglog(np.logspace(-2, 3, 50), np.logspace(1, -4, 50))
        wide.set_title("shared x, offset")
    return fig


def _categorical_bars():
    """Categories, rotated labels, error bars on a log axis, a colorbar, mathtext."""
    with style_context():
        fig = new_figure(7.0, 4.5)
        bars, errors, image_ax = fig.subplots(1, 3)
        bars.bar(["PID", "MPC", "SMC", "LQR"], [1.0, 0.975, 1.0, 1.0])
        bars.tick_params(axis="x", labelrotation=90)
        bars.set_title("success rate")
        for i in range(4):
            errors.errorbar([i], [10.0**i], yerr=[[0.5 * 10.0**i], [2.0 * 10.0**i]], fmt="o",
                            capsize=4)  # fmt: skip
        errors.set_xticks(range(4), ["PID", "MPC", "SMC", "LQR"])
        errors.set_yscale("log")
        image = image_ax.imshow(np.arange(30.0).reshape(5, 6), aspect="auto")
        fig.colorbar(image, ax=image_ax, label="value")
        image_ax.set_title(r"$\dot{V} \leq -\eta |s|$")
        fig.suptitle("a suptitle", fontsize=10)
    return fig


def _ticks_change():
    """Panels whose tick count changes while the constrained layout resizes them."""
    with style_context():
        fig = new_figure(7.0, 2.5)
        for ax in fig.subplots(1, 3):
            ax.plot([0, 11], [100000, 100011])
            ax.set_ylabel("label (units)")
    return fig


def _one_formatter_two_axes():
    """One formatter on two unshared axes with different offsets (its state alternates)."""
    with style_context():
        fig = new_figure(7.0, 3.0)
        first, second = fig.subplots(1, 2)
        first.plot([2000000.2, 2000000.8], [0, 1])
        second.plot([3000000.2, 3000000.8], [0, 1])
        second.xaxis.set_major_formatter(first.xaxis.get_major_formatter())
    return fig


_MEMO_FIGURES = {
    "plain": _figure,
    "lines_offset_log": _lines_offset_log,
    "shared_unequal": _shared_unequal,
    "categorical_bars": _categorical_bars,
    "ticks_change": _ticks_change,
    "one_formatter_two_axes": _one_formatter_two_axes,
}


def _plain_bytes(build, monkeypatch) -> dict[str, bytes]:
    """``figure_bytes`` on matplotlib's own path (no memo), of a figure built afresh."""
    from quadanalysis.figures import style

    with monkeypatch.context() as patch:
        patch.setattr(style, "RENDER_MEMO", False)
        return figure_bytes(build())


@pytest.mark.parametrize("name", list(_MEMO_FIGURES))
def test_remembered_render_gives_the_bytes_of_matplotlibs_path(name, monkeypatch):
    from matplotlib.axis import Axis
    from matplotlib.text import Text

    build = _MEMO_FIGURES[name]
    plain = _plain_bytes(build, monkeypatch)
    # count the real tick updates and text layouts (the memo calls these on a miss)
    calls = {"ticks": 0, "layout": 0}
    update, layout = Axis._update_ticks, Text._get_layout

    def counted_update(self):
        calls["ticks"] += 1
        return update(self)

    def counted_layout(self, renderer):
        calls["layout"] += 1
        return layout(self, renderer)

    monkeypatch.setattr(Axis, "_update_ticks", counted_update)
    monkeypatch.setattr(Text, "_get_layout", counted_layout)
    with monkeypatch.context() as patch:
        from quadanalysis.figures import style

        patch.setattr(style, "RENDER_MEMO", False)
        figure_bytes(build())
    unremembered = dict(calls)
    calls.update(ticks=0, layout=0)
    remembered = figure_bytes(build())
    assert remembered == plain
    # the memo did its work: fewer of both (else the comparison above proves nothing)
    assert calls["ticks"] < unremembered["ticks"] / 2
    assert calls["layout"] < unremembered["layout"] / 2


def test_figure_png_then_svg_with_a_pickle_between_gives_matplotlibs_bytes(monkeypatch):
    """The report's other path: PNG here, the SVG of the pickled figure on a worker."""
    import pickle

    plain = _plain_bytes(_lines_offset_log, monkeypatch)
    fig = _lines_offset_log()
    png = figure_png(fig)
    assert png == plain["png"]
    assert figure_svg(pickle.loads(pickle.dumps(fig))) == plain["svg"]
    assert figure_svg(fig) == plain["svg"]


def _wrong_tick_key(patch):
    from quadanalysis.figures import style

    inputs = style._FigureTicks.inputs
    # without the tick space: ticks kept when the layout resizes the axes
    patch.setattr(style._FigureTicks, "inputs", lambda self, axis: inputs(self, axis)[:3])


def _wrong_layout_key(patch):
    from quadanalysis.figures import style

    # without the renderer and dpi: the SVG takes the Agg layouts of the PNG
    patch.setattr(style, "_layout_key", lambda text, renderer: (text, text.get_text()))


def _wrong_label_box_key(patch):
    from quadanalysis.figures import style

    original = style._AxisMemo.get_ticklabel_bboxes

    def boxes(self, ticks, renderer):
        record = self.record
        if record is not None and list(ticks) == record.ticks:
            # keyed on the renderer alone: the boxes kept when the layout moves the axes
            if renderer not in record.bboxes:
                record.bboxes[renderer] = original(self, ticks, renderer)
            return record.bboxes[renderer]
        return original(self, ticks, renderer)

    patch.setattr(style._AxisMemo, "get_ticklabel_bboxes", boxes)


def _no_formatter_owner(patch):
    from quadanalysis.figures import style

    update = style._AxisMemo.update_ticks

    def update_ticks(self):
        # as if the formatter's state were always this axis's
        if self.record is not None:
            self.owners[id(self.axis.major.formatter)] = self.record
        return update(self)

    patch.setattr(style._AxisMemo, "update_ticks", update_ticks)


@pytest.mark.parametrize(
    ("mutation", "name"),
    [
        (_wrong_tick_key, "ticks_change"),
        (_wrong_layout_key, "plain"),
        (_wrong_label_box_key, "lines_offset_log"),
        (_no_formatter_owner, "one_formatter_two_axes"),
    ],
    ids=["tick-key", "layout-key", "label-box-key", "formatter-owner"],
)
def test_a_memo_keyed_on_too_little_would_change_the_bytes(mutation, name, monkeypatch):
    build = _MEMO_FIGURES[name]
    plain = _plain_bytes(build, monkeypatch)
    assert figure_bytes(build()) == plain
    with monkeypatch.context() as patch:
        mutation(patch)
        assert figure_bytes(build()) != plain


def _patched_axes(fig) -> list[str]:
    """The memo's methods set on ``fig``'s axes."""
    names = ("_update_ticks", "_get_ticklabel_bboxes")
    axes = [axis for ax in fig.axes for axis in (ax.xaxis, ax.yaxis)]
    return [name for axis in axes for name in names if name in vars(axis)]


def test_the_memo_leaves_matplotlib_as_it_was_even_after_an_error(monkeypatch):
    from matplotlib.figure import Figure
    from matplotlib.text import Text

    from quadanalysis.figures import style

    layout = Text.__dict__["_get_layout"]
    fig = _categorical_bars()
    seen = []
    draw = Figure.draw

    def failing_draw(self, renderer):
        seen.append((_patched_axes(self), Text.__dict__["_get_layout"] is not layout))
        draw(self, renderer)
        raise RuntimeError("a draw that fails")

    figure_bytes(fig)
    assert _patched_axes(fig) == [] and Text.__dict__["_get_layout"] is layout
    assert style._layout_results == {} and style._layout_users == 0
    monkeypatch.setattr(Figure, "draw", failing_draw)
    with pytest.raises(RuntimeError, match="a draw that fails"):
        figure_bytes(_categorical_bars())
    assert seen and seen[0][0] and seen[0][1]  # the memo was there during the draw
    assert Text.__dict__["_get_layout"] is layout and style._layout_users == 0
    assert style._layout_results == {}


def test_the_render_falls_back_to_matplotlibs_path_when_its_private_api_differs(monkeypatch):
    """Another signature of Axis._update_ticks / Text._get_layout (a future matplotlib): the
    memo stays out of the way, and the bytes are those of matplotlib's path."""
    from matplotlib.axis import Axis
    from matplotlib.figure import Figure
    from matplotlib.text import Text

    from quadanalysis.figures import style

    plain = _plain_bytes(_lines_offset_log, monkeypatch)
    update, layout = Axis._update_ticks, Text._get_layout

    def changed_update(self, extra=None):
        return update(self)

    def changed_layout(self, renderer, dpi=None):
        return layout(self, renderer)

    monkeypatch.setattr(Axis, "_update_ticks", changed_update)
    monkeypatch.setattr(Text, "_get_layout", changed_layout)
    assert not style._tick_memo_available() and not style._text_layout_available()
    during = []
    draw = Figure.draw

    def recording_draw(self, renderer):
        during.append((_patched_axes(self), Text.__dict__["_get_layout"] is changed_layout))
        return draw(self, renderer)

    monkeypatch.setattr(Figure, "draw", recording_draw)
    assert figure_bytes(_lines_offset_log()) == plain
    assert during == [([], True), ([], True)]  # PNG and SVG, both on matplotlib's path


def test_the_memo_stays_out_when_the_private_api_is_missing(monkeypatch):
    from matplotlib.axis import Axis
    from matplotlib.text import Text

    from quadanalysis.figures import style

    fig = _figure()
    monkeypatch.delattr(Axis, "_get_ticklabel_bboxes")
    monkeypatch.delattr(Text, "_get_layout")
    assert not style._tick_memo_available() and not style._text_layout_available()
    with style._render_memo(fig):
        assert _patched_axes(fig) == []
        assert "_get_layout" not in Text.__dict__ and style._layout_users == 0


def test_the_memo_stays_out_of_a_figure_with_draw_callbacks(monkeypatch):
    """Code run by a draw event could change the figure between its passes."""
    from quadanalysis.figures import style

    fig = _figure()
    fig.canvas.mpl_connect("draw_event", lambda event: None)
    with style._render_memo(fig):
        assert _patched_axes(fig) == []
    plain = _plain_bytes(_figure, monkeypatch)
    assert figure_bytes(fig) == plain


def test_unpickled_transforms_know_their_parents_by_their_ids():
    """Unpickling keeps the pickling process's ids as the keys of a transform's parents; a
    transform made later with such an id would replace the parent under it, which would then
    miss every change (a stale clip box: seen, rarely, in SVGs of unpickled report figures).
    style re-keys them."""
    import gc
    import pickle

    from matplotlib.transforms import TransformNode

    from quadanalysis.figures import style

    assert not style._parents_keep_stale_ids()
    fig = _lines_offset_log()
    figure_png(fig)
    copy = pickle.loads(pickle.dumps(fig))
    seen, stack, nodes = set(), [copy], []
    while stack:  # every transform reachable from the copy
        item = stack.pop()
        if id(item) in seen:
            continue
        try:
            if isinstance(item, type | np.ndarray | str | bytes):
                continue
        except ReferenceError:  # a weak proxy whose object is gone: nothing behind it
            continue
        seen.add(id(item))
        if isinstance(item, TransformNode):
            nodes.append(item)
        stack.extend(gc.get_referents(item))
    links = [(key, ref()) for node in nodes for key, ref in node._parents.items()]
    assert len(links) > 100
    assert all(key == id(parent) for key, parent in links if parent is not None)
    assert figure_svg(copy) == figure_svg(fig)


def _niceness_after_a_figure() -> tuple[int, int]:
    """(niceness before, after) rendering one figure's SVG as the report's workers do."""
    from matplotlib.figure import Figure

    from quadanalysis import report

    before = os.nice(0)
    fig = Figure(figsize=(2, 1))
    fig.add_subplot().plot([0, 1], [1, 0])
    report._render_svg_worker(fig)
    report._render_svg_worker(fig)  # once per process, not per figure
    return before, os.nice(0)


def test_a_worker_yields_to_the_main_process_once_it_renders_figures():
    """A report worker lowers its priority by FIGURE_WORKER_NICENESS when its first figure
    comes (the study's tasks, queued before, ran at full priority); the main process, which
    runs the tasks itself when no worker starts, never does."""
    from quadanalysis.report import FIGURE_WORKER_NICENESS

    spawn = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(1, mp_context=spawn) as pool:
        before, after = pool.submit(_niceness_after_a_figure).result(timeout=120)
    assert after == min(before + FIGURE_WORKER_NICENESS, 19)
    here_before, here_after = _niceness_after_a_figure()
    assert here_after == here_before


# ------------------------------------------------ text metrics shared across figures
#
# matplotlib caches text metrics per renderer, and each figure has its own: style's memo keeps
# them from one figure to the next (style._shared_metrics), keyed by the renderer's class and
# dpi, while the text rcParams stay as they were.


def test_metrics_kept_across_figures_give_the_bytes_of_matplotlibs_path(monkeypatch):
    from matplotlib.backends.backend_agg import RendererAgg
    from matplotlib.backends.backend_svg import RendererSVG

    from quadanalysis.figures import style

    plain = {name: _plain_bytes(build, monkeypatch) for name, build in _MEMO_FIGURES.items()}
    measured = []
    for renderer in (RendererAgg, RendererSVG):
        original = renderer.get_text_width_height_descent

        def counted(self, *args, _original=original, **kwargs):
            measured.append(type(self).__name__)
            return _original(self, *args, **kwargs)

        monkeypatch.setattr(renderer, "get_text_width_height_descent", counted)
    style._metrics_results.clear()
    first = {name: figure_bytes(build()) for name, build in _MEMO_FIGURES.items()}
    assert first == plain
    assert style._metrics_results  # kept after the last figure
    fresh = len(measured)
    measured.clear()
    again = {name: figure_bytes(build()) for name, build in _MEMO_FIGURES.items()}
    assert again == plain
    # the second round measured (almost) nothing again: every string was kept, Agg and SVG
    assert len(measured) < fresh / 10
    assert {"RendererAgg", "RendererSVG"} <= {key[0].__name__ for key in style._metrics_results}


def test_metrics_kept_for_one_renderer_are_not_another_s(monkeypatch):
    """A key without the renderer's class and dpi: the SVG would take the PNG's (Agg) metrics."""
    from quadanalysis.figures import style

    build = _MEMO_FIGURES["categorical_bars"]
    plain = _plain_bytes(build, monkeypatch)
    shared = style._shared_metrics

    def keyed_on_too_little(original):
        kept = {}

        def metrics(renderer, text, fontprop, ismath, dpi):
            key = (text, fontprop.copy(), ismath)
            if key not in kept:
                kept[key] = original(renderer, text, fontprop, ismath, dpi)
            return kept[key]

        return metrics

    style._metrics_results.clear()
    assert figure_bytes(build()) == plain
    monkeypatch.setattr(style, "_shared_metrics", keyed_on_too_little)
    assert figure_bytes(build()) != plain
    monkeypatch.setattr(style, "_shared_metrics", shared)
    assert figure_bytes(build()) == plain


def test_kept_metrics_are_measured_again_under_other_text_settings(monkeypatch):
    import matplotlib

    from quadanalysis.figures import style

    build = _MEMO_FIGURES["lines_offset_log"]
    default = figure_bytes(build())  # metrics kept under the report's text settings
    assert style._metrics_results
    other = {"text.hinting": "no_hinting"}
    assert all(key not in style.RC_PARAMS for key in other)
    with matplotlib.rc_context(other):
        plain = _plain_bytes(build, monkeypatch)
        remembered = figure_bytes(build())
    assert plain != default  # the setting changes the text's metrics
    assert remembered == plain
    assert figure_bytes(build()) == default
    # and that is the settings' check: without it the kept metrics would be taken
    monkeypatch.setattr(style, "_text_rc", lambda: ())
    figure_bytes(build())
    with matplotlib.rc_context(other):
        assert figure_bytes(build()) != plain


def test_the_text_settings_are_read_without_a_warning():
    import warnings

    from quadanalysis.figures import style

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        settings = dict(style._text_rc())
    assert "text.hinting" in settings and "mathtext.fontset" in settings
