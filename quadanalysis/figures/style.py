"""Deterministic matplotlib output: fixed style, Agg only, metadata stripped.

Figures are built as :class:`matplotlib.figure.Figure` objects (never through ``pyplot`` and
its global state) and rendered by the Agg canvas (PNG) and the SVG backend directly, so no GUI
backend is ever selected and two runs give byte-identical files.

A figure can also be handled before it exists: each drawing function declares its size
(:func:`sized`), a :class:`FigureRecipe` (the function and its arguments) builds it when
called, in whichever process renders it, and :func:`png_pixels` gives its PNG's pixel size
from the declared size alone.

Choices
-------
* ``svg.fonttype = "path"``: every glyph is written as a path. The SVG then looks the same in
  every viewer whether or not DejaVu Sans is installed there, which matters for a file meant
  to be opened on other machines; ``"none"`` would keep the text selectable but hand the
  rendering to whatever font the viewer substitutes. The report embeds PNGs anyway, so the
  SVGs are the vector copies for reuse, and exact appearance wins over selectable text.
* ``svg.hashsalt`` fixed: the SVG backend derives element ids from it (otherwise from a random
  UUID), so ids are the same on every run.
* Metadata: SVG and PDF get ``Date``/``Creator`` removed; PNG gets ``Software`` removed (the
  only entry Agg writes by default). No timestamp therefore reaches any image.
"""

from __future__ import annotations

import io
import os
import tempfile
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

__all__ = [
    "FIGURE_WIDTH",
    "MIN_FONT_SIZE",
    "NEUTRAL_COLOURS",
    "STATUS_COLOUR",
    "figure_legend",
    "RC_PARAMS",
    "PNG_DPI",
    "SVG_METADATA",
    "PNG_METADATA",
    "style_context",
    "new_figure",
    "figure_bytes",
    "figure_png",
    "figure_svg",
    "png_size",
    "png_pixels",
    "sized",
    "declared_size",
    "FigureRecipe",
    "save_figure",
]

#: Resolution of the PNG copies (dots per inch).
PNG_DPI = 150
#: zlib level of the PNG copies (1: fast).
PNG_COMPRESSION = 1

#: Width of every figure, in: the report prints each at the full width of the page's text
#: (A4 less 15 mm margins: 180 mm, 7.09 in), so text keeps its size in print.
FIGURE_WIDTH = 7.0
#: The smallest font size used in a figure, pt (at FIGURE_WIDTH: 8.1 pt in print).
MIN_FONT_SIZE = 8.0

#: Colours for lines that are not a controller (Fig. 3's runs, markers): none of them is a
#: controller's registry colour, so a colour always means the same controller.
NEUTRAL_COLOURS: tuple[str, ...] = ("#000000", "#8c564b", "#ff7f0e", "#17becf", "#7f7f7f")
#: Divergence, failures and physical-limit flags.
STATUS_COLOUR = "#a00000"

#: Fixed style; applied while a figure is built and while it is rendered.
RC_PARAMS: dict[str, Any] = {
    "font.family": "sans-serif",
    "font.sans-serif": ["DejaVu Sans"],
    "font.size": 9.0,
    "axes.titlesize": 9.0,
    "axes.labelsize": 9.0,
    "legend.fontsize": MIN_FONT_SIZE,
    "xtick.labelsize": MIN_FONT_SIZE,
    "ytick.labelsize": MIN_FONT_SIZE,
    "axes.grid": True,
    "grid.alpha": 0.35,
    "grid.linewidth": 0.6,
    "lines.linewidth": 1.4,
    # a default colour never looks like a controller's
    "axes.prop_cycle": matplotlib.cycler(color=list(NEUTRAL_COLOURS)),
    "figure.dpi": 100.0,
    "savefig.dpi": PNG_DPI,
    "savefig.facecolor": "white",
    "figure.facecolor": "white",
    "svg.fonttype": "path",
    "svg.hashsalt": "quadanalysis",
    "svg.image_inline": True,
    "path.simplify": True,
    "agg.path.chunksize": 0,
    "text.usetex": False,
    # a figure's layout is run once, before its drawings (figure_png), then no engine is set
    "figure.autolayout": False,
    "figure.constrained_layout.use": False,
    "mathtext.fontset": "dejavusans",
}

#: Metadata passed to the SVG (and PDF) writers: no date, no creator string.
SVG_METADATA: dict[str, Any] = {"Date": None, "Creator": None}
#: Metadata passed to the PNG writer: no "Software" entry.
PNG_METADATA: dict[str, Any] = {"Software": None}


@contextmanager
def style_context() -> Iterator[None]:
    """Apply :data:`RC_PARAMS` (and ``svg.id`` unset) for the duration of the block."""
    with matplotlib.rc_context(RC_PARAMS):
        yield


def figure_legend(fig: Figure, ncols: int = 3) -> Any:
    """One legend for the whole figure, below its panels (never on the data): every labelled
    artist of every axes, each label once, in drawing order.

    Parameters
    ----------
    fig : Figure
    ncols : int

    Returns
    -------
    matplotlib.legend.Legend or None
        None when nothing is labelled.
    """
    handles, labels = [], []
    for ax in fig.axes:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            if label not in labels:
                handles.append(handle)
                labels.append(label)
    if not handles:
        return None
    # as many columns as fit the figure's width: a legend wider than the figure is cut off
    # (an entry is about 3.5 em of handle and padding plus 0.6 em a character)
    size = matplotlib.rcParams["legend.fontsize"]
    size = size if isinstance(size, int | float) else MIN_FONT_SIZE
    entry = (3.5 + 0.6 * max(len(label) for label in labels)) * size / 72.0
    fits = max(1, int(fig.get_size_inches()[0] * 0.96 // entry))
    return fig.legend(handles, labels, loc="outside lower center", ncols=min(ncols, fits),
                      frameon=False)  # fmt: skip


def new_figure(width: float = FIGURE_WIDTH, height: float = 4.6) -> Figure:
    """A white :class:`~matplotlib.figure.Figure` with an Agg canvas, constrained layout.

    Parameters
    ----------
    width, height : float
        Size in inches.

    Returns
    -------
    matplotlib.figure.Figure
        Call inside :func:`style_context` so that the fixed style applies to what is added.
    """
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _lay_out(fig: Figure) -> None:
    """Run ``fig``'s layout engine once, as ``savefig`` at :data:`PNG_DPI` would, and switch
    the engine off so that the drawings that follow keep that layout.

    ``savefig`` with a layout engine draws the whole figure twice: once with drawing disabled,
    only to run the layout (the artists' Python side runs all the same: ticks, text
    extents), then for real; running the layout here leaves one draw, the pixels unchanged.
    """
    engine = fig.get_layout_engine()
    if engine is None:
        return
    dpi = fig.dpi
    try:
        fig.dpi = PNG_DPI  # the text extents the layout measures are those of the PNG
        engine.execute(fig)
    finally:
        fig.dpi = dpi
    # no engine at all (RC_PARAMS: no automatic layout): "none" would leave a placeholder
    # engine, for which savefig still makes its disabled draw
    fig.set_layout_engine(None)


def _png(fig: Figure) -> bytes:
    """PNG bytes of ``fig`` at :data:`PNG_DPI` (running its layout): 8-bit RGB, no alpha.

    The figure is drawn on an opaque white face, so an alpha channel would only say 255
    everywhere; without it the file is smaller and weasyprint can embed its pixel data in the
    PDF as it is (:func:`quadanalysis.report.render_pdf`) instead of decoding it, splitting
    off the alpha and compressing both again. A pixel that is not opaque (a transparent face)
    is composited on white, as a viewer would show it. zlib level 1: encoding at the default
    level was 40 % of a figure's PNG time, for files about 10 % smaller.
    """
    from PIL import Image

    if not isinstance(fig.canvas, FigureCanvasAgg):  # a figure unpickled in a worker
        FigureCanvasAgg(fig)
    _lay_out(fig)
    fig.savefig(io.BytesIO(), format="rgba", dpi=PNG_DPI)
    rgba = np.asarray(fig.canvas.buffer_rgba())
    image = Image.fromarray(np.ascontiguousarray(rgba[..., :3]), "RGB")
    if rgba[..., 3].min() < 255:
        face = Image.new("RGBA", image.size, "white")
        image = Image.alpha_composite(face, Image.fromarray(np.ascontiguousarray(rgba), "RGBA"))
        image = image.convert("RGB")
    png = io.BytesIO()
    # no text chunk (PNG_METADATA: no "Software"), the resolution as matplotlib writes it
    image.save(png, format="png", dpi=(PNG_DPI, PNG_DPI), compress_level=PNG_COMPRESSION)
    return png.getvalue()


#: matplotlib's allowance for floating-point error when its canvas truncates a figure's size to
#: whole pixels (``FigureCanvasBase.get_width_height``: since 3.10 a size within 1e-8 of a pixel
#: is rounded up, before it is truncated).
_PIXEL_TOLERANCE = 1e-8 if matplotlib.__version_info__[:2] >= (3, 10) else 0.0


def png_pixels(size: tuple[float, float]) -> tuple[int, int]:
    """Width and height in pixels of :func:`figure_png`'s PNG of a figure of ``size``, without
    the figure: the size at :data:`PNG_DPI`, truncated as the Agg canvas truncates it.

    Parameters
    ----------
    size : (float, float)
        The figure's width and height, in (its ``figsize``, ``get_size_inches()``).

    Returns
    -------
    (int, int)
        Pixels: 4.52 in at 150 dpi is 678 pixels (the canvas's rounding), not
        ``int(677.999…)``.
    """
    # the product as the figure's bounding box makes it (an affine scale by the dpi), then the
    # canvas's own truncation; a test holds the two equal over figure sizes
    return tuple(int(float(inches) * PNG_DPI + _PIXEL_TOLERANCE) for inches in size)


def png_size(fig: Figure) -> tuple[int, int]:
    """Width and height in pixels of :func:`figure_png`'s PNG of ``fig``, known before it is
    rendered: :func:`png_pixels` of its size.

    Parameters
    ----------
    fig : Figure

    Returns
    -------
    (int, int)
    """
    width, height = fig.get_size_inches()
    return png_pixels((width, height))


_Draw = TypeVar("_Draw", bound=Callable[..., Figure])


def sized(width: float, height: float) -> Callable[[_Draw], _Draw]:
    """Declare the size of every figure a drawing function returns.

    The function builds its figure at ``draw.figure_size`` and the report reads the same
    attribute (:func:`declared_size`) to lay its PDF out before the figure exists: one place
    for the numbers.

    Parameters
    ----------
    width, height : float
        in.

    Returns
    -------
    callable
        A decorator that sets ``figure_size`` on the function and returns it unchanged.
    """
    size = (float(width), float(height))

    def declare(draw: _Draw) -> _Draw:
        draw.figure_size = size  # type: ignore[attr-defined]
        return draw

    return declare


def declared_size(draw: Callable[..., Figure]) -> tuple[float, float] | None:
    """The figure size ``draw`` declares with :func:`sized`, in (None if it declares none)."""
    return getattr(draw, "figure_size", None)


@dataclass(frozen=True)
class FigureRecipe:
    """A figure as data: a module-level drawing function and its arguments, built only when
    called.

    Unlike the figure it makes, a recipe is small to pickle (its arguments are results and
    evidence, arrays mostly), so a worker process can build and render the figure itself;
    its size (:attr:`size`) is known without building it.

    Attributes
    ----------
    draw : callable
        A module-level function (pickled by name) returning a
        :class:`~matplotlib.figure.Figure`, declaring its size with :func:`sized`.
    args : tuple
    kwargs : mapping
        Its arguments (picklable).
    """

    draw: Callable[..., Figure]
    args: tuple[Any, ...] = ()
    kwargs: Mapping[str, Any] = field(default_factory=dict)

    @property
    def size(self) -> tuple[float, float] | None:
        """The figure's width and height, in, as ``draw`` declares it (None: undeclared)."""
        return declared_size(self.draw)

    def __call__(self) -> Figure:
        """Build the figure."""
        return self.draw(*self.args, **self.kwargs)


def figure_png(fig: Figure) -> bytes:
    """Render ``fig`` to PNG (running its layout), and leave it ready for :func:`figure_svg`
    with that layout kept: the SVG of a figure rendered this way, in this process or after
    pickling in another, is the one :func:`figure_bytes` gives."""
    with style_context():
        png = _png(fig)
    return png


def figure_svg(fig: Figure) -> bytes:
    """Render a figure :func:`figure_png` has rendered to SVG."""
    with style_context():
        svg = io.BytesIO()
        fig.savefig(svg, format="svg", metadata=dict(SVG_METADATA))
    return svg.getvalue()


def figure_bytes(fig: Figure) -> dict[str, bytes]:
    """Render ``fig`` to SVG and PNG in memory, deterministically.

    Parameters
    ----------
    fig : matplotlib.figure.Figure

    Returns
    -------
    dict
        ``{"svg": bytes, "png": bytes}``.
    """
    with style_context():
        # The PNG ran the layout engine and switched it off; the SVG keeps that layout instead
        # of running the (costly) constrained layout a second time, then the engine is back.
        engine = fig.get_layout_engine()
        try:
            png = _png(fig)
            svg = io.BytesIO()
            fig.savefig(svg, format="svg", metadata=dict(SVG_METADATA))
        finally:
            if engine is not None:
                fig.set_layout_engine(engine)
    return {"svg": svg.getvalue(), "png": png}


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(handle, "wb") as stream:
            stream.write(data)
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def save_figure(fig: Figure, directory: str | os.PathLike, stem: str) -> dict[str, Any]:
    """Write ``fig`` as ``directory/stem.svg`` and ``directory/stem.png``.

    Each file is written to a temporary name and moved into place, so a reader never sees a
    half-written image. Two calls on equal figures give byte-identical files.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    directory : path-like
        Created if missing.
    stem : str
        File name without extension (no path separators).

    Returns
    -------
    dict
        ``{"svg": Path, "png": Path, "svg_bytes": bytes, "png_bytes": bytes}``; the bytes are
        what was written, for embedding (for example as a data URI) without reading back.

    Raises
    ------
    ValueError
        If ``stem`` is empty or contains a path separator.
    """
    if not stem or "/" in stem or "\\" in stem or stem in (".", ".."):
        raise ValueError(f"figure stem={stem!r} is invalid: must be a plain file name")
    directory = Path(directory)
    data = figure_bytes(fig)
    paths = {}
    for kind in ("svg", "png"):
        path = directory / f"{stem}.{kind}"
        _atomic_write_bytes(path, data[kind])
        paths[kind] = path
    return {
        "svg": paths["svg"],
        "png": paths["png"],
        "svg_bytes": data["svg"],
        "png_bytes": data["png"],
    }
