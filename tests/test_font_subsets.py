"""The PDF's font subsets kept between builds (quadanalysis.font_subsets): the PDF's bytes are
those weasyprint makes without them, and anything that would make a kept subset wrong (other
glyphs, another time stamp, a damaged file, an unsafe directory) is not taken."""

from __future__ import annotations

import os
import warnings

import pytest

from quadanalysis import font_subsets
from quadanalysis.report_pdf import PDFBackendError, _import_weasyprint

try:
    with warnings.catch_warnings():  # its note that HarfBuzz-Subset is not installed (known)
        warnings.simplefilter("ignore", DeprecationWarning)
        _import_weasyprint()
except PDFBackendError:  # pragma: no cover - the PDF's backend is part of the install
    pytest.skip("weasyprint cannot be loaded here", allow_module_level=True)

from fontTools import subset as fonttools_subset  # noqa: E402

_HTML = (
    "<html><body style='font-family: DejaVu Sans'><p>Settling time 1.23 s, "
    "overshoot 4.7 %</p><p><strong>Contradicted</strong>: Δt ≤ 0.05 s</p></body></html>"
)


def _pdf(html: str, directory=None, epoch: str = "1700000000") -> bytes:
    import weasyprint

    previous = os.environ.get("SOURCE_DATE_EPOCH")
    os.environ["SOURCE_DATE_EPOCH"] = epoch
    try:
        document = weasyprint.HTML(string=html)
        if directory is None:
            return document.write_pdf()
        with font_subsets.kept_font_subsets(directory):
            return document.write_pdf()
    finally:
        if previous is None:
            del os.environ["SOURCE_DATE_EPOCH"]
        else:
            os.environ["SOURCE_DATE_EPOCH"] = previous


@pytest.fixture
def subsets_made(monkeypatch):
    """Counts fontTools' subsetting runs."""
    calls = []
    original = fonttools_subset.Subsetter.subset

    def counted(self, font):
        calls.append(font)
        return original(self, font)

    monkeypatch.setattr(fonttools_subset.Subsetter, "subset", counted)
    return calls


def _entries(directory):
    return sorted(directory.glob("*.subset"))


def test_this_weasyprint_subsets_with_fonttools_as_wrapped():
    assert font_subsets.available()


def test_a_kept_subset_gives_the_pdf_weasyprint_makes_and_skips_the_subsetting(
    tmp_path, subsets_made
):
    plain = _pdf(_HTML)
    made = len(subsets_made)
    assert made == 2  # regular and bold
    first = _pdf(_HTML, tmp_path)
    assert len(subsets_made) == 2 * made
    assert len(_entries(tmp_path)) == made
    second = _pdf(_HTML, tmp_path)
    assert len(subsets_made) == 2 * made  # both read back
    assert first == plain
    assert second == plain


def test_other_glyphs_or_another_time_stamp_are_subset_again(tmp_path, subsets_made):
    _pdf(_HTML, tmp_path)
    other_text = _HTML.replace("overshoot", "undershoot ρ")  # new glyphs in the regular face
    assert _pdf(other_text, tmp_path) == _pdf(other_text)
    later = _pdf(_HTML, tmp_path, epoch="1800000000")
    assert later == _pdf(_HTML, epoch="1800000000")
    assert later != _pdf(_HTML, tmp_path)  # the subsets' head tables carry the time
    # regular and bold at first; a new regular; both again at the other time
    assert len(_entries(tmp_path)) == 5


def test_a_damaged_entry_is_passed_over_and_written_again(tmp_path, subsets_made):
    plain = _pdf(_HTML)
    _pdf(_HTML, tmp_path)
    entries = _entries(tmp_path)
    damaged = bytearray(entries[0].read_bytes())
    damaged[len(damaged) // 2] ^= 0xFF
    entries[0].write_bytes(bytes(damaged))
    entries[1].write_bytes(b"")
    made = len(subsets_made)
    assert _pdf(_HTML, tmp_path) == plain
    assert len(subsets_made) == made + 2
    assert _pdf(_HTML, tmp_path) == plain
    assert len(subsets_made) == made + 2  # rewritten whole, then read back


def test_the_oldest_entries_go_beyond_the_number_kept(tmp_path, monkeypatch):
    monkeypatch.setattr(font_subsets, "KEPT", 2)
    _pdf(_HTML, tmp_path)
    first = set(_entries(tmp_path))
    _pdf(_HTML.replace("Settling", "Rising ψ"), tmp_path)
    left = set(_entries(tmp_path))
    assert len(left) == 2
    assert left != first


def test_the_cache_directory_is_private_to_its_owner(tmp_path, monkeypatch):
    monkeypatch.setattr(font_subsets.tempfile, "gettempdir", lambda: str(tmp_path))
    made = font_subsets.cache_directory()
    assert made is not None and made.parent == tmp_path
    assert made.stat().st_mode & 0o777 == 0o700
    made.chmod(0o755)  # others may enter: not used
    assert font_subsets.cache_directory() is None
    made.rmdir()
    target = tmp_path / "elsewhere"
    target.mkdir(mode=0o700)
    made.symlink_to(target)  # a link another user could have planted: not used
    assert font_subsets.cache_directory() is None


def test_no_directory_leaves_weasyprint_as_it_is(subsets_made, monkeypatch):
    from weasyprint.pdf.fonts import Font

    original = Font.__dict__["_fonttools_subset"]
    monkeypatch.setattr(font_subsets, "cache_directory", lambda: None)
    with font_subsets.kept_font_subsets():
        assert Font.__dict__["_fonttools_subset"] is original
    assert _pdf(_HTML) == _pdf(_HTML)
    with font_subsets.kept_font_subsets(font_subsets.Path(os.devnull).parent):
        assert Font.__dict__["_fonttools_subset"] is not original
    assert Font.__dict__["_fonttools_subset"] is original
