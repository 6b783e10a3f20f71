"""The report's PDF laid out before its figures are rendered (quadanalysis.report_pdf): the
same bytes as the PDF of the finished HTML, and a layout that does not fit refused."""

from __future__ import annotations

import base64
import concurrent.futures
import subprocess
import sys
import threading

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from quadanalysis.figures.style import figure_png, new_figure, png_size, style_context
from quadanalysis.report_pdf import (
    StaleLayout,
    figure_token,
    fill_figures,
    lay_out_pdf,
    png_size_of,
    render_pdf,
)

pytest.importorskip("weasyprint")


def _figure(width: float, height: float, frequency: float = 8.0):
    with style_context():
        fig = new_figure(width, height)
        ax = fig.add_subplot()
        t = np.linspace(0.0, 2.0, 300)
        ax.plot(t, np.sin(frequency * t), label="sin")
        ax.set_xlabel("time t (s)")
    return fig


def _html(keys: list[str], src) -> str:
    images = "".join(
        f"<h2>Figure {key}</h2><p>Text about {key}.</p><img style='width:16cm' src='{src(key)}'>"
        for key in keys
    )
    return f"<html><body><h1>A report</h1>{images}<p>The end.</p></body></html>"


def _uri(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


@pytest.fixture(scope="module")
def figures():
    """Three figures of different sizes, one shown twice, and their PNGs."""
    drawn = {"a": _figure(4.0, 2.5), "b": _figure(5.0, 4.0, 3.0), "c": _figure(3.3, 1.7, 1.0)}
    return {key: (png_size(fig), figure_png(fig)) for key, fig in drawn.items()}


def test_a_pdf_laid_out_before_its_figures_is_the_pdf_of_the_finished_html(figures):
    keys = ["a", "b", "a", "c"]
    named = _html(keys, figure_token)
    pngs = {key: png for key, (_, png) in figures.items()}
    finished = fill_figures(named, pngs)
    assert finished == _html(keys, lambda key: _uri(pngs[key]))
    layout = lay_out_pdf(named, {key: size for key, (size, _) in figures.items()})
    assert layout.write(pngs) == render_pdf(finished)


def test_the_figures_can_arrive_while_the_pdf_is_written(figures):
    # the PNGs come from futures, finished by another thread after the layout
    named = _html(["b", "c"], figure_token)
    layout = lay_out_pdf(named, {key: size for key, (size, _) in figures.items()})
    futures = {key: concurrent.futures.Future() for key in ("b", "c")}
    threading.Timer(0.05, lambda: [futures[k].set_result(figures[k][1]) for k in futures]).start()
    pdf = layout.write(lambda key: futures[key].result(timeout=10))
    finished = fill_figures(named, {key: figures[key][1] for key in ("b", "c")})
    assert pdf == render_pdf(finished)


def test_a_png_of_another_size_than_laid_out_is_refused(figures):
    named = _html(["a"], figure_token)
    (width, height), png = figures["a"]
    layout = lay_out_pdf(named, {"a": (width, height + 1)})
    with pytest.raises(StaleLayout, match="laid out as"):
        layout.write({"a": png})


def test_a_figure_missing_from_the_layout_or_the_write_is_refused(figures):
    named = _html(["a", "b"], figure_token)
    with pytest.raises(StaleLayout, match="figure b has no size"):
        lay_out_pdf(named, {"a": figures["a"][0]})
    layout = lay_out_pdf(named, {key: figures[key][0] for key in ("a", "b")})
    with pytest.raises(StaleLayout, match="no PNG"):
        layout.write({"a": figures["a"][1]})


def test_a_placeholder_never_reaches_a_pdf_rendered_the_plain_way(figures):
    # render_pdf on an HTML still carrying tokens: weasyprint cannot fetch them (no image),
    # and no placeholder's white page stands in for a figure
    named = _html(["a"], figure_token)
    pdf = render_pdf(named)
    assert b"quadanalysis-placeholder" not in pdf


@settings(max_examples=25, deadline=None)
@given(
    width=st.floats(1.0, 8.0).map(lambda x: round(x, 3)),
    height=st.floats(0.8, 9.0).map(lambda x: round(x, 3)),
)
@example(width=1.0, height=4.52)  # 677.99999999999994 pixels: the canvas makes it 678
def test_png_size_is_known_before_the_figure_is_rendered(width, height):
    with style_context():
        fig = new_figure(width, height)
        fig.add_subplot().plot([0, 1], [0, 1])
    expected = png_size(fig)
    assert png_size_of(figure_png(fig)) == expected


def test_png_size_of_reads_the_header_only():
    assert png_size_of(b"not a png") is None
    png = figure_png(_figure(2.0, 1.0))
    assert png_size_of(png[:24]) == (300, 150)


@settings(max_examples=25, deadline=None)
@given(
    width=st.integers(1, 1400),
    height=st.integers(1, 1000),
    token=st.text("abc-0123", min_size=1, max_size=12),
)
def test_a_placeholder_is_a_white_rgb_png_of_its_size_naming_its_figure(width, height, token):
    import io

    from PIL import Image

    from quadanalysis.report_pdf import _PLACEHOLDER_KEY, _placeholder_png, png_pixel_data

    data = _placeholder_png((width, height), token)
    assert png_size_of(data) == (width, height)
    image = Image.open(io.BytesIO(data))
    assert image.info[_PLACEHOLDER_KEY] == token
    image.load()  # the CRCs and the pixel data are valid
    assert image.mode == "RGB" and image.size == (width, height)
    assert np.asarray(image).min() == 255
    # what the PDF would embed of it as it is (the pixel data of an 8-bit RGB PNG)
    assert png_pixel_data(data) is not None


_IMPORT_SCRIPT = """
import contextlib, ctypes.util, subprocess, sys
started = []
original = subprocess.Popen.__init__
def counting(self, *args, **kwargs):
    started.append(args[0] if args else kwargs.get("args"))
    original(self, *args, **kwargs)
subprocess.Popen.__init__ = counting
import quadanalysis.report_pdf as report_pdf
if sys.argv[1] == "fast-path-fails":
    @contextlib.contextmanager
    def failing():
        sys.modules["weasyprint"] = None  # its import fails, as a library not found would
        yield True
    report_pdf.libraries_from_the_loader_cache = failing
standard = ctypes.util.find_library
weasyprint = report_pdf._import_weasyprint()
assert weasyprint.HTML(string="<p>x</p>").render().pages
assert ctypes.util.find_library is standard
print(len(started))
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the loader cache is Linux's")
@pytest.mark.parametrize("case", ["cache", "fast-path-fails"])
def test_weasyprint_loads_its_libraries_from_the_loader_cache_or_else_the_standard_way(case):
    done = subprocess.run(
        [sys.executable, "-c", _IMPORT_SCRIPT, case], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    started = int(done.stdout.split()[-1])
    if case == "cache":
        # one reading of the cache; the standard lookup runs gcc and ld for every name the
        # cache lacks (68 processes here)
        assert started <= 1
    else:
        # imported again the standard way (with its probes) after the fast way failed
        assert started > 1
