"""The glyph layouts kept across SVG figures (quadanalysis.figures.glyph_memo), held to
matplotlib's text-to-path converter and to the SVG bytes of matplotlib's own path."""

from __future__ import annotations

from collections import OrderedDict

import numpy as np
import pytest
from matplotlib.font_manager import FontProperties
from matplotlib.textpath import TextToPath

from quadanalysis.figures import glyph_memo, style
from quadanalysis.figures.style import figure_bytes, new_figure, style_context

_ORIGINAL = TextToPath.get_glyphs_with_font

# repeated glyphs, kerning pairs, a minus sign and Greek letters, a glyph DejaVu Sans lacks
_STRINGS = ["0", "0.25", "t (s)", "AVAVA", "h − h_d (m)", "Δt ≤ 0.05 s", "ρ(A − BK)", "x 漢 y", ""]


def _converter_and_font(size: float = 9.0):
    converter = TextToPath()
    return converter, converter._get_font(FontProperties(family="DejaVu Sans", size=size))


def _same(ours, theirs) -> None:
    info, new, rects = ours
    info_m, new_m, rects_m = theirs
    assert info == info_m
    assert list(new) == list(new_m)
    for key in new_m:
        for array, array_m in zip(new[key], new_m[key], strict=True):
            np.testing.assert_array_equal(array, array_m)
    assert rects == rects_m


@pytest.fixture(autouse=True)
def _empty_memo():
    glyph_memo.clear()
    yield
    glyph_memo.clear()


def test_the_converter_has_the_signature_wrapped():
    assert glyph_memo.available()


@pytest.mark.parametrize("new_only", [True, False], ids=["new-only", "into-the-map"])
@pytest.mark.parametrize("known", [(), ("0", "A")], ids=["empty-map", "map-with-glyphs"])
def test_the_wrapper_gives_what_the_converter_gives(new_only, known):
    wrapped = glyph_memo.shared_glyphs(_ORIGINAL)
    converter, font = _converter_and_font()
    ours_map, their_map = OrderedDict(), OrderedDict()
    for text in known:  # glyphs the renderer has defined already
        _ORIGINAL(converter, font, text, glyph_map=ours_map)
        _ORIGINAL(converter, font, text, glyph_map=their_map)
    for _ in range(2):  # the second time from what was kept
        for text in _STRINGS:
            theirs = _ORIGINAL(converter, font, text, glyph_map=their_map,
                               return_new_glyphs_only=new_only)  # fmt: skip
            ours = wrapped(converter, font, text, glyph_map=ours_map,
                           return_new_glyphs_only=new_only)  # fmt: skip
            _same(ours, theirs)
            assert list(ours_map) == list(their_map)
            if new_only:  # the renderer adds what it was given, as the SVG backend does
                ours_map.update(ours[1])
                their_map.update(theirs[1])


def test_a_layout_is_made_once_per_font_and_string_and_then_kept():
    calls = []

    def counted(self, font, s, *args, **kwargs):
        calls.append(s)
        return _ORIGINAL(self, font, s, *args, **kwargs)

    wrapped = glyph_memo.shared_glyphs(counted)
    first, font = _converter_and_font(9.0)
    second, same_font = _converter_and_font(8.0)  # another converter, another figure
    assert same_font is font  # matplotlib's font cache: one object, its size set each time
    for converter in (first, second, first):
        for text in ("0.5", "t (s)", "0.5"):
            wrapped(converter, font, text, return_new_glyphs_only=True)
    assert calls == ["0.5", "t (s)"]
    wrapped(first, font, "0.5", features=("-kern",))  # other shaping options: laid out again
    assert calls == ["0.5", "t (s)", "0.5"]


def _figure_with_shared_text():
    with style_context():
        fig = new_figure(7.0, 3.0)
        left, right = fig.subplots(1, 2)
        t = np.linspace(0.0, 20.0, 200)
        left.plot(t, np.sin(t), label="PID")
        right.plot(t, np.cos(t), label="MPC")
        for ax in (left, right):
            ax.set_xlabel("t (s)")
            ax.set_ylabel("h − h_d (m)")
            ax.legend()
        left.set_title("Δt = 0.05 s, ρ ≤ 1")
    return fig


def test_svgs_rendered_one_after_another_are_those_of_matplotlibs_path(monkeypatch):
    from matplotlib import _text_helpers

    with monkeypatch.context() as patch:
        patch.setattr(style, "RENDER_MEMO", False)
        plain = figure_bytes(_figure_with_shared_text())["svg"]
    calls = []
    layout = _text_helpers.layout

    def counted(s, font, **kwargs):  # the converter's shaping of one string
        calls.append(s)
        return layout(s, font, **kwargs)

    monkeypatch.setattr(_text_helpers, "layout", counted)
    first = figure_bytes(_figure_with_shared_text())["svg"]
    laid_out = len(calls)
    second = figure_bytes(_figure_with_shared_text())["svg"]
    assert first == plain
    assert second == plain
    assert laid_out > 10
    assert len(calls) == laid_out  # the second figure's texts all came from the first's
    assert TextToPath.get_glyphs_with_font is _ORIGINAL  # put back after each render


def test_changed_text_settings_drop_the_kept_glyphs():
    figure_bytes(_figure_with_shared_text())
    assert glyph_memo._results
    with style_context(), __import__("matplotlib").rc_context({"font.size": 11.0}):
        with style._text_layout_memo():
            assert not glyph_memo._results
