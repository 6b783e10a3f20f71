"""The glyphs of a text written as paths (the SVG figures), kept from one figure to the next.

The SVG backend writes each text as references to glyph outlines (``svg.fonttype = "path"``),
and for each text asks matplotlib's text-to-path converter
(``TextToPath.get_glyphs_with_font``) to lay the string out again: HarfBuzz shaping through
libraqm, then every glyph loaded from FreeType, for the same tick labels, axis labels and
legend entries in figure after figure. That was about a fifth of the report's SVG time. What
the converter returns is a function of the font object, the string and the shaping options
alone (every caller in matplotlib takes the font from the converter's ``_get_font``, which
sets its size to the converter's ``FONT_SCALE`` at its ``DPI``, both in the key), so it is
kept here, keyed by those, and the glyphs a renderer has not yet defined are given out as
the converter would give them, in the same order.

:func:`shared_glyphs` wraps the converter's method; :mod:`quadanalysis.figures.style`
installs it while figures render (matplotlib 3.8-3.11, whose method has the signature
checked by :func:`available`).
"""

from __future__ import annotations

import inspect
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

__all__ = ["available", "clear", "shared_glyphs"]

#: (id(font), font scale, dpi, string, features, language) → (font, glyph reprs, x and y
#: positions, outline of each glyph by repr). The font object is kept in the entry, so that
#: its id, in the key, names no other font while the entry lives.
_results: dict[tuple, tuple[Any, tuple[str, ...], tuple, tuple, dict[str, Any]]] = {}
#: Beyond this many entries the kept glyphs are dropped (a long session of other figures).
_KEPT = 20_000

_SIGNATURE = ["self", "font", "s", "glyph_map", "return_new_glyphs_only", "features", "language"]


def available() -> bool:
    """``TextToPath.get_glyphs_with_font`` is there, with the signature this wraps."""
    try:
        from matplotlib.textpath import TextToPath

        parameters = list(inspect.signature(TextToPath.get_glyphs_with_font).parameters)
    except (ImportError, AttributeError, TypeError, ValueError):
        return False
    return parameters == _SIGNATURE


def clear() -> None:
    """Drop the kept glyphs (the text rcParams changed)."""
    _results.clear()


def _laid_out(original: Callable[..., Any], converter: Any, font: Any, s: str,
              features: Any, language: Any) -> tuple:  # fmt: skip
    """The kept layout of ``s`` in ``font``, made by ``original`` on first use."""
    key = (id(font), converter.FONT_SCALE, converter.DPI, s, features, language)
    found = _results.get(key)
    if found is None:
        glyph_info, outlines, _ = original(
            converter, font, s, glyph_map=None, return_new_glyphs_only=False,
            features=features, language=language,
        )  # fmt: skip
        reprs = tuple(info[0] for info in glyph_info)
        found = (
            font,
            reprs,
            tuple(info[1] for info in glyph_info),
            tuple(info[2] for info in glyph_info),
            dict(outlines),
        )
        if len(_results) >= _KEPT:
            _results.clear()
        _results[key] = found
    return found


def shared_glyphs(original: Callable[..., Any]) -> Callable[..., Any]:
    """``TextToPath.get_glyphs_with_font`` (``original``) with its layouts kept across calls.

    The result is the original's: ``(glyph_info, glyph_map_new, rects)``, ``glyph_info`` one
    ``(repr, x, y, 1.0)`` per glyph, ``glyph_map_new`` the outlines of the glyphs not in
    ``glyph_map`` (in the order they first occur; ``glyph_map`` itself, added to, unless
    ``return_new_glyphs_only``), ``rects`` empty. The outlines are the arrays made the first
    time; the SVG backend only reads them.
    """

    def get_glyphs_with_font(self, font, s, glyph_map=None, return_new_glyphs_only=False, *,
                             features=None, language=None):  # fmt: skip
        try:
            _, reprs, xs, ys, outlines = _laid_out(original, self, font, s, features, language)
        except TypeError:  # an unhashable shaping option: as matplotlib does it
            return original(self, font, s, glyph_map=glyph_map,
                            return_new_glyphs_only=return_new_glyphs_only,
                            features=features, language=language)  # fmt: skip
        if glyph_map is None:
            glyph_map = OrderedDict()
        glyph_map_new = OrderedDict() if return_new_glyphs_only else glyph_map
        for glyph_repr in reprs:
            if glyph_repr not in glyph_map and glyph_repr not in glyph_map_new:
                glyph_map_new[glyph_repr] = outlines[glyph_repr]
        return list(zip(reprs, xs, ys, [1.0] * len(reprs), strict=True)), glyph_map_new, []

    get_glyphs_with_font.remembers = original  # type: ignore[attr-defined]
    return get_glyphs_with_font
