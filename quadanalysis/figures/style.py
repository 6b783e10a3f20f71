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
import pickle
import threading
import weakref
from collections.abc import Callable, Iterator, Mapping
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import matplotlib
import numpy as np
from matplotlib import category, ticker
from matplotlib.axis import XAxis, YAxis
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.text import Text
from matplotlib.transforms import Affine2D, TransformNode

from quadanalysis.atomic_files import write_bytes_atomically
from quadanalysis.figures import glyph_memo
from quadanalysis.figures.png_file import rgb_png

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
#: zlib level of the PNG copies: 3 on unfiltered rows (quadanalysis.figures.png_file) took as
#: long as 1 and 2 on the report's figures (0.16-0.18 s for the 29) and made them 7 % smaller;
#: 4 took 2.4 times as long for 8 % less.
PNG_COMPRESSION = 3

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


# --------------------------------------------------------------------------------------------
# Work repeated between the layout, the PNG draw and the SVG draw of one figure
# --------------------------------------------------------------------------------------------
#
# The constrained layout measures the figure twice, then the PNG and the SVG draw it; inside
# each of these four passes matplotlib recomputes the same things several times: an axis's
# ticks (locator, formatter, tick positions and label strings) each time a bounding box, a
# title, a label or a spine asks for them (about six times an axis a pass), and a text's
# layout (font lookups, font metrics tables, alignment) each time its extent is measured or it
# is drawn. While a figure renders, nothing changes those results except what they are
# computed from (view limits, axes sizes, dpi, the renderer, the tick label strings), so
# :func:`_render_memo` remembers them, keyed on exactly those inputs: what a pass computes
# again is what matplotlib would have computed, and every byte stays the same.
#
# All of this goes through private matplotlib API (``Axis._update_ticks``,
# ``Axis._get_ticklabel_bboxes``, ``Text._get_layout``), present from 3.8 to 3.11. Each piece
# checks that what it replaces is there, with the signature it expects, and otherwise leaves
# matplotlib alone: the figure then renders on matplotlib's own path, as before.

#: Locators whose ticks depend only on their axis's view and data intervals, smallest positive
#: datum, tick space and scale, and on their own parameters (all fixed while a figure renders).
#: Exact types: a subclass may compute anything.
_PURE_LOCATORS: frozenset[type] = frozenset(
    {ticker.NullLocator, ticker.FixedLocator, ticker.IndexLocator, ticker.LinearLocator,
     ticker.MultipleLocator, ticker.MaxNLocator, ticker.AutoLocator, ticker.AutoMinorLocator,
     ticker.LogLocator, ticker.SymmetricalLogLocator, category.StrCategoryLocator}
)  # fmt: skip
#: Formatters whose labels depend only on the tick locations they are given and the same
#: inputs as :data:`_PURE_LOCATORS` (a ``FuncFormatter``'s function is taken to be pure).
_PURE_FORMATTERS: frozenset[type] = frozenset(
    {ticker.NullFormatter, ticker.FixedFormatter, ticker.FuncFormatter,
     ticker.FormatStrFormatter, ticker.StrMethodFormatter, ticker.ScalarFormatter,
     ticker.EngFormatter, ticker.PercentFormatter, ticker.LogFormatter,
     ticker.LogFormatterExponent, ticker.LogFormatterMathtext, ticker.LogFormatterSciNotation,
     category.StrCategoryFormatter}
)  # fmt: skip


class _FigureTicks:
    """What the tick memos of one figure's axes share: who last ran each formatter, and the
    tick space of each axis at each geometry."""

    def __init__(self) -> None:
        #: id(formatter) → the record of the last real update that ran it (a ticker may be
        #: shared between axes)
        self.owners: dict[int, _TickRecord] = {}
        self._spaces: dict[tuple, int] = {}

    def inputs(self, axis: Any) -> tuple:
        """What a locator or formatter of :data:`_PURE_LOCATORS` / :data:`_PURE_FORMATTERS`
        set on ``axis`` reads from it: its view and data intervals, smallest positive datum and
        tick space.

        ``get_tick_space`` (a font lookup and a transform, most of the cost of this key) is a
        function of the axes' box in pixels and the dpi (its tick label size and the rcParams
        are fixed while a figure renders), remembered for each.
        """
        axes = axis.axes
        geometry = (axis, tuple(axes.bbox.bounds), axes.figure.dpi)
        space = self._spaces.get(geometry)
        if space is None:
            space = self._spaces[geometry] = axis.get_tick_space()
        return (
            tuple(axis.get_view_interval()),
            tuple(axis.get_data_interval()),
            axis.get_minpos(),
            space,
        )


class _TickRecord:
    """The ticks one real ``_update_ticks`` call of an axis left, and what they came from."""

    __slots__ = ("key", "major_list", "minor_list", "sizes", "ticks", "bboxes")

    def __init__(self, key: tuple, major_list: Any, minor_list: Any, ticks: list) -> None:
        self.key = key
        self.major_list, self.minor_list = major_list, minor_list
        self.sizes = (len(major_list or ()), len(minor_list or ()))
        self.ticks = ticks
        #: ``_get_ticklabel_bboxes`` results for these ticks: (renderer, dpi, geometry) → lists
        self.bboxes: dict[tuple, tuple[list, list]] = {}


class _AxisMemo:
    """Remembers an axis's last tick update while one figure renders, and the tick labels'
    extents measured for it.

    ``Axis._update_ticks`` runs the locator and the formatter and writes every tick's position
    and label: its result is a function of the axis inputs of its tickers
    (:meth:`_FigureTicks.inputs`; tickers shared between axes read the axis they were set
    on). A call with the inputs of the previous one returns its ticks again, if those ticks
    still hold its positions and labels (the axis's tick lists are the same objects, of the
    same lengths) and the formatter still holds its state (its ``get_offset()`` is read after
    the update: the last real update of a formatter shared with another axis must have been
    this one's).

    ``Axis._get_ticklabel_bboxes`` measures the tick labels: a function of those ticks, the
    renderer, the dpi and the axes' pixel box and view limits (the labels' transform).
    """

    def __init__(self, axis: Any, shared: _FigureTicks) -> None:
        self.axis = axis
        self.shared = shared
        self.owners = shared.owners
        self.record: _TickRecord | None = None
        cls = type(axis)
        self._update_ticks = cls._update_ticks
        self._get_ticklabel_bboxes = cls._get_ticklabel_bboxes

    def _key(self) -> tuple | None:
        axis = self.axis
        major, minor = axis.major, axis.minor
        tickers = (major.locator, major.formatter, minor.locator, minor.formatter)
        if (type(tickers[0]) not in _PURE_LOCATORS or type(tickers[2]) not in _PURE_LOCATORS
                or type(tickers[1]) not in _PURE_FORMATTERS
                or type(tickers[3]) not in _PURE_FORMATTERS):  # fmt: skip
            return None
        axes = [axis]
        for item in tickers:
            other = getattr(item, "axis", None)
            if other is not None and all(other is not seen for seen in axes):
                axes.append(other)
        return (*tickers, *(self.shared.inputs(a) for a in axes))

    def update_ticks(self, *args: Any, **kwargs: Any) -> list:
        """``Axis._update_ticks``, remembered."""
        axis = self.axis
        key = None if args or kwargs else self._key()
        if key is None:  # an unknown ticker, or a call this memo does not know
            self.record = None
            self.owners.pop(id(axis.major.formatter), None)
            self.owners.pop(id(axis.minor.formatter), None)
            return self._update_ticks(axis, *args, **kwargs)
        record = self.record
        state = vars(axis)
        if (
            record is not None
            and record.key == key
            and state.get("majorTicks") is record.major_list
            and state.get("minorTicks") is record.minor_list
            and (len(record.major_list or ()), len(record.minor_list or ())) == record.sizes
            and self.owners.get(id(axis.major.formatter)) is record
            and self.owners.get(id(axis.minor.formatter)) is record
        ):
            return list(record.ticks)
        ticks = self._update_ticks(axis)
        record = _TickRecord(key, state.get("majorTicks"), state.get("minorTicks"), list(ticks))
        self.record = record
        self.owners[id(axis.major.formatter)] = record
        self.owners[id(axis.minor.formatter)] = record
        return ticks

    def get_ticklabel_bboxes(self, ticks: Any, renderer: Any, *args: Any, **kwargs: Any) -> Any:
        """``Axis._get_ticklabel_bboxes``, remembered for the ticks of the current record."""
        axis = self.axis
        record = self.record
        if args or kwargs or record is None or list(ticks) != record.ticks:
            return self._get_ticklabel_bboxes(axis, ticks, renderer, *args, **kwargs)
        axes = axis.axes
        key = (renderer, getattr(renderer, "dpi", None), axes.figure.dpi,
               tuple(axes.bbox.bounds), tuple(axes.viewLim.bounds))  # fmt: skip
        found = record.bboxes.get(key)
        if found is None:
            found = self._get_ticklabel_bboxes(axis, ticks, renderer)
            record.bboxes[key] = found
        # copies: a caller may change a box it is given
        return tuple([box.frozen() for box in boxes] for boxes in found)


def _axis_memos(fig: Figure) -> list[Any]:
    """The axes of ``fig`` whose ticks :class:`_AxisMemo` can remember: x and y axes of
    rectilinear axes, with matplotlib's methods (not replaced on the instance)."""
    axes = list(fig.axes)
    for sub in getattr(fig, "subfigs", ()):
        axes.extend(sub.axes)  # nested subfigures are left to matplotlib
    found = []
    for ax in axes:
        if getattr(ax, "name", None) != "rectilinear":
            continue
        for axis in (ax.xaxis, ax.yaxis):
            if type(axis) in (XAxis, YAxis) and not (
                {"_update_ticks", "_get_ticklabel_bboxes"} & vars(axis).keys()
            ):
                found.append(axis)
    return found


def _tick_memo_available() -> bool:
    """The private API :class:`_AxisMemo` replaces is there, as it expects it."""
    import inspect

    try:
        update = inspect.signature(XAxis._update_ticks)
        bboxes = inspect.signature(XAxis._get_ticklabel_bboxes)
    except (AttributeError, TypeError, ValueError):
        return False
    return list(update.parameters) == ["self"] and list(bboxes.parameters) == [
        "self",
        "ticks",
        "renderer",
    ]


@contextmanager
def _tick_memo(fig: Figure) -> Iterator[None]:
    """Remember the ticks and tick label extents of ``fig``'s axes while the block runs
    (:class:`_AxisMemo`); nothing if matplotlib's private API is not as expected."""
    if not _tick_memo_available():
        yield
        return
    shared = _FigureTicks()
    patched = []
    try:
        for axis in _axis_memos(fig):
            memo = _AxisMemo(axis, shared)
            # instance attributes, found before the class's methods; removed afterwards
            axis._update_ticks = memo.update_ticks
            axis._get_ticklabel_bboxes = memo.get_ticklabel_bboxes
            patched.append(axis)
        yield
    finally:
        for axis in patched:
            vars(axis).pop("_update_ticks", None)
            vars(axis).pop("_get_ticklabel_bboxes", None)


#: Open :func:`_text_layout_memo` blocks (in any thread), ``Text._get_layout`` as it was
#: before the first, and the layouts remembered meanwhile.
_layout_lock = threading.Lock()
_layout_users = 0
_layout_original: Callable[..., Any] | None = None
_layout_results: dict[tuple, Any] = {}


def _layout_key(text: Text, renderer: Any) -> tuple:
    """Everything ``Text._get_layout`` reads (matplotlib 3.8-3.11) besides the rcParams: the
    text, its font, rotation, alignments, line spacing and math parsing, the renderer and the
    dpi. (The font enters by its hash, as in matplotlib's own text metrics cache, whose
    ``FontProperties`` keys compare by hash.)"""
    return (
        text,
        renderer,
        getattr(renderer, "dpi", None),
        getattr(text.figure, "dpi", None),
        text.get_text(),
        text.get_rotation(),
        text.get_rotation_mode(),
        text.get_horizontalalignment(),
        text.get_verticalalignment(),
        getattr(text, "_multialignment", None),
        getattr(text, "_linespacing", None),
        getattr(text, "_parse_math", None),
        text.get_usetex(),
        hash(text.get_fontproperties()),
    )


def _remembering_layout(original: Callable[..., Any]) -> Callable[..., Any]:
    """``Text._get_layout`` (``original``), remembered in :data:`_layout_results`.

    A wrapped text (its lines depend on where it is) and a call of another signature go to
    ``original`` every time.
    """

    def _get_layout(text: Text, renderer: Any, *args: Any, **kwargs: Any) -> Any:
        if args or kwargs or text.get_wrap():
            return original(text, renderer, *args, **kwargs)
        key = _layout_key(text, renderer)
        found = _layout_results.get(key)
        if found is None:
            found = original(text, renderer)
            _layout_results[key] = found
        bbox, lines, corner = found
        return bbox.frozen(), list(lines), corner  # copies of what a caller could change

    _get_layout.remembers = original  # type: ignore[attr-defined]
    return _get_layout


#: Text metrics (width, height, descent in pixels) kept from one figure to the next in this
#: process, and the text rcParams they were measured under (:func:`_text_rc`).
_metrics_results: dict[tuple, tuple[float, float, float]] = {}
_metrics_rc: tuple = ()
_metrics_original: Callable[..., Any] | None = None
#: ``TextToPath.get_glyphs_with_font`` as it was before the first :func:`_text_layout_memo`
#: block (its layouts kept by :mod:`quadanalysis.figures.glyph_memo` meanwhile).
_glyphs_original: Callable[..., Any] | None = None
#: Beyond this many entries the kept metrics are dropped (a long session of other figures).
_METRICS_KEPT = 50_000


def _text_rc() -> tuple:
    """The rcParams that text metrics depend on (fonts, hinting, kerning, mathtext, TeX)."""
    rc = matplotlib.rcParams
    # read as stored: reading a deprecated key the usual way would print a warning
    read = getattr(rc, "_get", rc.__getitem__)
    return tuple(
        (key, repr(read(key)))
        for key in sorted(rc)
        if key.startswith(("font.", "text.", "mathtext."))
    )


def _metric_renderers() -> tuple[type, ...]:
    """Renderers whose text metrics depend on the text, font, math flag and dpi alone, not
    on the instance: Agg (FreeType at the renderer's dpi) and SVG (the shared text-to-path
    converter, at 72 dpi)."""
    from matplotlib.backends.backend_agg import RendererAgg
    from matplotlib.backends.backend_svg import RendererSVG

    return (RendererAgg, RendererSVG)


def _shared_metrics(original: Callable[..., Any]) -> Callable[..., Any]:
    """``matplotlib.text._get_text_metrics_with_cache`` (``original``), its results kept in
    :data:`_metrics_results` across figures.

    matplotlib's own cache is per renderer instance, and every figure has its own: the tick
    labels, axis labels and legends that figures share ("0", "t (s)") were measured again
    for each (FreeType's layout of the string, mathtext parsed again), about 85 % of the
    measurements of the report's figures. The key is the renderer's class and dpi, the
    text, a copy of the font properties (compared by their hash, as matplotlib's cache
    compares them), the math flag and the figure's dpi; another renderer class measures on
    matplotlib's path.
    """
    from matplotlib.backends.backend_mixed import MixedModeRenderer

    classes = _metric_renderers()

    def _get_text_metrics_with_cache(renderer, text, fontprop, ismath, dpi):
        # the SVG's renderer is a mixed-mode one, which measures with the renderer it wraps
        # (the vector one, or the raster one while an artist is rasterized)
        measuring = renderer._renderer if type(renderer) is MixedModeRenderer else renderer
        if type(measuring) not in classes:
            return original(renderer, text, fontprop, ismath, dpi)
        key = (type(measuring), getattr(measuring, "dpi", None), text, fontprop.copy(), ismath,
               dpi)  # fmt: skip
        found = _metrics_results.get(key)
        if found is None:
            found = original(renderer, text, fontprop, ismath, dpi)
            if len(_metrics_results) >= _METRICS_KEPT:
                _metrics_results.clear()
            _metrics_results[key] = found
        return found

    _get_text_metrics_with_cache.remembers = original  # type: ignore[attr-defined]
    return _get_text_metrics_with_cache


def _text_layout_available() -> bool:
    """``Text._get_layout`` is there, with the signature :func:`_remembering_layout` expects."""
    import inspect

    try:
        parameters = list(inspect.signature(Text._get_layout).parameters)
    except (AttributeError, TypeError, ValueError):
        return False
    return parameters == ["self", "renderer"]


@contextmanager
def _text_layout_memo() -> Iterator[None]:
    """Remember ``Text._get_layout`` results while the block runs (:func:`_layout_key`; the
    rcParams are those of :func:`style_context` throughout); nothing if matplotlib's private
    API is not as expected.

    The class's method is replaced (texts are created during a draw: new tick labels), by the
    first of blocks that nest or overlap across threads, and restored, the results dropped, by
    the last. Text metrics are shared across figures meanwhile (:func:`_shared_metrics`) and
    kept for the next block, unless the text rcParams have changed since; so are the glyph
    layouts of the texts the SVGs write as paths (:mod:`quadanalysis.figures.glyph_memo`).
    """
    global _layout_users, _layout_original, _metrics_original, _metrics_rc, _glyphs_original
    import matplotlib.text as text_module
    from matplotlib.textpath import TextToPath

    with _layout_lock:
        active = _layout_users > 0 or _text_layout_available()
        if active:
            if _layout_users == 0:
                _layout_original = Text._get_layout
                Text._get_layout = _remembering_layout(_layout_original)
                rc = _text_rc()
                if rc != _metrics_rc:  # measured under other text settings: measure again
                    _metrics_results.clear()
                    glyph_memo.clear()
                    _metrics_rc = rc
                if glyph_memo.available():
                    _glyphs_original = TextToPath.get_glyphs_with_font
                    TextToPath.get_glyphs_with_font = glyph_memo.shared_glyphs(_glyphs_original)
                metrics = getattr(text_module, "_get_text_metrics_with_cache", None)
                if callable(metrics):
                    _metrics_original = metrics
                    text_module._get_text_metrics_with_cache = _shared_metrics(metrics)
            _layout_users += 1
    try:
        yield
    finally:
        if active:
            with _layout_lock:
                _layout_users -= 1
                if _layout_users == 0:
                    Text._get_layout = _layout_original
                    _layout_original = None
                    _layout_results.clear()
                    if _metrics_original is not None:
                        text_module._get_text_metrics_with_cache = _metrics_original
                        _metrics_original = None
                    if _glyphs_original is not None:
                        TextToPath.get_glyphs_with_font = _glyphs_original
                        _glyphs_original = None


#: Set False to render every figure on matplotlib's own path (tests compare the two).
RENDER_MEMO = True


@contextmanager
def _render_memo(fig: Figure) -> Iterator[None]:
    """Remember, while ``fig`` renders, what its layout and drawings would compute again
    (:func:`_tick_memo`, :func:`_text_layout_memo`); the bytes are those of matplotlib's path.
    A figure with ``draw_event`` callbacks (code that could change it between the passes)
    renders on matplotlib's path."""
    callbacks = getattr(getattr(fig.canvas, "callbacks", None), "callbacks", {})
    if not RENDER_MEMO or callbacks.get("draw_event"):
        yield
        return
    with ExitStack() as stack:
        stack.enter_context(_tick_memo(fig))
        stack.enter_context(_text_layout_memo())
        yield


# --------------------------------------------------------------------------------------------
# Unpickled figures: transforms keyed by the ids of this process
# --------------------------------------------------------------------------------------------
#
# A transform tells its parents (the transforms and boxes computed from it) that it changed
# through ``_parents``, a dict keyed by each parent's id(). Unpickling (matplotlib 3.8-3.11,
# ``TransformNode.__setstate__``) keeps the keys of the pickling process: after it, no key is
# its parent's id. A transform made later (a draw makes many) whose id happens to equal such a
# key replaces, when it registers with that child, the parent stored there, which is then never
# told of a change and keeps a stale value. That is the likely cause of what
# bench/bench_render.py saw once on main's code, in about 2900 renders of the report's figures
# unpickled in the process that pickled them: one line of robustness-monte-carlo.svg clipped
# to another box, the other files as always. (The report's workers unpickle figures another
# process pickled: exposed as well, not measured there.) Keying the
# parents by their ids when a transform is unpickled, as ``set_children`` keys them, makes an
# unpickled figure behave as the original; nothing changes for a figure that was not pickled.


def _unpickled_parents_rekeyed(node: TransformNode) -> None:
    """Key ``node``'s parents by their ids (dead ones dropped), as ``set_children`` does."""
    parents: dict[int, Any] = {}
    for ref in list(node._parents.values()):
        parent = ref()
        if parent is not None:
            key = id(parent)
            # the callback drops the entry when the parent dies (if it is still there)
            parents[key] = weakref.ref(parent, lambda _, pop=parents.pop, k=key: pop(k, None))
    node._parents = parents


def _parents_keep_stale_ids() -> bool:
    """Whether this matplotlib's unpickled transforms keep the pickling process's ids."""
    try:
        child = Affine2D()
        parent = child + Affine2D()
        copy_parent, copy_child = pickle.loads(pickle.dumps((parent, child)))
        keys = list(copy_child._parents)
    except Exception:  # not the structure this fix knows: leave matplotlib as it is
        return False
    return keys != [id(copy_parent)]


def _fix_unpickled_transform_parents() -> bool:
    """Make ``TransformNode.__setstate__`` key the parents by their ids, if it does not."""
    setstate = TransformNode.__dict__.get("__setstate__")
    if setstate is None or getattr(setstate, "rekeys_parents", False):
        return False
    if not _parents_keep_stale_ids():
        return False

    def __setstate__(self: TransformNode, data_dict: dict) -> None:
        setstate(self, data_dict)
        _unpickled_parents_rekeyed(self)

    __setstate__.rekeys_parents = True  # type: ignore[attr-defined]
    TransformNode.__setstate__ = __setstate__
    return True


#: Whether this module fixed the unpickling of transforms in this process (on import: the
#: report's workers import it before they unpickle the figures they render).
UNPICKLED_TRANSFORMS_FIXED = _fix_unpickled_transform_parents()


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
    is composited on white, as a viewer would show it. The file is written by
    :func:`~quadanalysis.figures.png_file.rgb_png` (no row filter, zlib level
    :data:`PNG_COMPRESSION`), three times as fast as Pillow's encoder at level 1 on these
    figures, the files 2 % larger.
    """
    from PIL import Image

    if not isinstance(fig.canvas, FigureCanvasAgg):  # a figure unpickled in a worker
        FigureCanvasAgg(fig)
    _lay_out(fig)
    fig.savefig(io.BytesIO(), format="rgba", dpi=PNG_DPI)
    rgba = np.asarray(fig.canvas.buffer_rgba())
    if rgba[..., 3].min() < 255:
        size = (rgba.shape[1], rgba.shape[0])
        face = Image.new("RGBA", size, "white")
        image = Image.alpha_composite(face, Image.fromarray(np.ascontiguousarray(rgba), "RGBA"))
        rgba = np.asarray(image.convert("RGB"))
    # no text chunk (PNG_METADATA: no "Software"), the resolution as matplotlib writes it
    return rgb_png(rgba, PNG_DPI, PNG_COMPRESSION)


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
    with style_context(), _render_memo(fig):
        png = _png(fig)
    return png


def _svg(fig: Figure) -> bytes:
    svg = io.BytesIO()
    fig.savefig(svg, format="svg", metadata=dict(SVG_METADATA))
    return svg.getvalue()


def figure_svg(fig: Figure) -> bytes:
    """Render a figure :func:`figure_png` has rendered to SVG."""
    with style_context(), _render_memo(fig):
        return _svg(fig)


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
        # One memo for the three: the SVG reuses the ticks the PNG computed.
        engine = fig.get_layout_engine()
        try:
            with _render_memo(fig):
                png = _png(fig)
                svg = _svg(fig)
        finally:
            if engine is not None:
                fig.set_layout_engine(engine)
    return {"svg": svg, "png": png}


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
        write_bytes_atomically(path, data[kind], make_parent=True)
        paths[kind] = path
    return {
        "svg": paths["svg"],
        "png": paths["png"],
        "svg_bytes": data["svg"],
        "png_bytes": data["png"],
    }
