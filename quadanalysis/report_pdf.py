"""The report's PDF: weasyprint, fed from memory, with the figures' pixel data passed through.

Two ways to the same bytes:

* :func:`render_pdf` takes the finished report HTML (figures as data-URI PNGs) and lays it out
  and writes it in one go.
* :func:`lay_out_pdf` lays the HTML out while the figures are still rendering (on the report's
  worker processes): the layout needs only each image's size, which a figure's PNG size gives
  before it is drawn (:func:`quadanalysis.figures.style.png_size`). Placeholders of that size
  stand in for the figures; :meth:`PDFLayout.write` embeds the real PNGs' pixel data when they
  are done. weasyprint's layout of the report's ~50 pages is most of the PDF's time, so this
  takes it off the path that waits for the figures. The images are named as
  :func:`render_pdf` names them, so both ways give byte-identical PDFs (tested).
"""

from __future__ import annotations

import base64
import functools
import io
import os
import re
import sys
import zlib
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from typing import Any

from quadanalysis.font_subsets import kept_font_subsets
from quadanalysis.library_lookup import libraries_from_the_loader_cache
from quadanalysis.provenance import source_date_epoch

__all__ = [
    "ReportError",
    "PDFBackendError",
    "PDF_INSTALL_ADVICE",
    "PDFLayout",
    "StaleLayout",
    "figure_token",
    "lay_out_pdf",
    "png_pixel_data",
    "png_size_of",
    "render_pdf",
]

#: What to install when weasyprint or its system libraries cannot be loaded.
PDF_INSTALL_ADVICE = (
    "install the PDF backend: on Debian/Ubuntu `apt-get install libpango-1.0-0 "
    "libpangoft2-1.0-0` (the Pango libraries weasyprint loads), and `pip install weasyprint` "
    "in this environment"
)


class ReportError(RuntimeError):
    """The report could not be built (the message says why)."""


class PDFBackendError(ReportError):
    """weasyprint (or the Pango libraries it loads) is missing.

    Raised by :func:`quadanalysis.report.build_report` *after* ``report.html``,
    ``results.json`` and the figures have been written; the message says exactly what to
    install.
    """


class StaleLayout(Exception):
    """A figure's PNG is not the size its placeholder had in a :class:`PDFLayout`, or did not
    render: the layout does not fit it, and the PDF must be laid out again."""


def _import_weasyprint() -> Any:
    if "weasyprint" not in sys.modules:
        # its libraries looked up in the loader's cache alone: 0.6 s less than the standard
        # lookup's compiler and linker probes; the standard lookup where that fails
        try:
            with libraries_from_the_loader_cache():
                import weasyprint  # noqa: F401
        except (ImportError, OSError):
            for name in [
                m for m in sys.modules if m == "weasyprint" or m.startswith("weasyprint.")
            ]:
                del sys.modules[name]
    try:
        import weasyprint
    except (ImportError, OSError) as error:
        raise PDFBackendError(
            f"the PDF backend cannot be loaded ({type(error).__name__}: {error}); "
            f"{PDF_INSTALL_ADVICE}"
        ) from error
    return weasyprint


#: The PNG colour type of 8-bit RGB (IHDR), and the chunk layout: length, type, data, CRC.
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_RGB = 2


def png_pixel_data(data: bytes) -> bytes | None:
    """The zlib stream of an 8-bit RGB, non-interlaced PNG (its IDAT chunks joined): what a
    PDF image with ``/FlateDecode`` and the PNG predictors (``/Predictor 15``, ``/Colors 3``)
    stores. None for any other PNG (or anything else).

    Parameters
    ----------
    data : bytes
        A PNG file.

    Returns
    -------
    bytes or None
    """
    if not data.startswith(_PNG_SIGNATURE):
        return None
    position, idat = len(_PNG_SIGNATURE), []
    while position + 8 <= len(data):
        length = int.from_bytes(data[position : position + 4], "big")
        kind = data[position + 4 : position + 8]
        body = data[position + 8 : position + 8 + length]
        if len(body) != length:
            return None
        if kind == b"IHDR":
            # width, height (4 bytes each), bit depth, colour type, compression, filter,
            # interlace
            if length != 13 or tuple(body[8:13]) != (8, _PNG_RGB, 0, 0, 0):
                return None
        elif kind == b"IDAT":
            idat.append(body)
        elif kind in (b"PLTE", b"tRNS"):
            return None
        elif kind == b"IEND":
            break
        position += 12 + length
    return b"".join(idat) if idat else None


#: The tEXt keyword that marks a placeholder PNG (:func:`_placeholder_png`) and names the
#: figure it stands in for.
_PLACEHOLDER_KEY = "quadanalysis-placeholder"


def png_size_of(data: bytes) -> tuple[int, int] | None:
    """Width and height (pixels) from a PNG's IHDR; None if ``data`` is not a PNG."""
    if not data.startswith(_PNG_SIGNATURE) or data[12:16] != b"IHDR":
        return None
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


@contextmanager
def _png_passthrough(resolve: Callable[[str], bytes] | None = None) -> Iterator[None]:
    """While the block runs, weasyprint embeds an 8-bit RGB PNG's pixel data as it is.

    weasyprint (``RasterImage._get_png_data``) decodes every PNG and compresses it again at
    zlib's default level to take its IDAT chunks, about 1.5 s for the report's 29 figures;
    for the RGB PNGs the figures are (:func:`quadanalysis.figures.style.figure_png`) those
    chunks are already what the PDF stores, so they are taken from the file. Any other image,
    or a weasyprint without that method, goes the usual way.

    Parameters
    ----------
    resolve : callable(str) -> bytes, optional
        For a :class:`PDFLayout`: the real PNG of the figure a placeholder names (waiting for
        it if need be). A placeholder met without it, or a PNG of another size than its
        placeholder, raises :class:`StaleLayout`.
    """
    try:
        from weasyprint.images import RasterImage

        original = RasterImage.__dict__["_get_png_data"]
        encode = original.__func__
    except (ImportError, KeyError, AttributeError):
        if resolve is not None:
            raise StaleLayout("this weasyprint cannot take placeholders") from None
        yield
        return

    def pixel_data(pillow_image: Any) -> bytes:
        token = getattr(pillow_image, "info", {}).get(_PLACEHOLDER_KEY)
        if token is not None:
            if resolve is None:
                raise StaleLayout(f"placeholder {token} met without its figure")
            data = resolve(token)
            if png_size_of(data) != tuple(pillow_image.size):
                raise StaleLayout(f"{token}: {png_size_of(data)} pixels, laid out as "
                                  f"{tuple(pillow_image.size)}")  # fmt: skip
            from PIL import Image

            pillow_image = Image.open(io.BytesIO(data))
        source = getattr(pillow_image, "fp", None)
        if (getattr(pillow_image, "format", None) == "PNG" and pillow_image.mode == "RGB"
                and hasattr(source, "getvalue")):  # fmt: skip
            data = png_pixel_data(source.getvalue())
            if data is not None:
                return data
        if token is not None and pillow_image.mode != "RGB":
            # the layout wrote this image as RGB (its placeholder's mode)
            raise StaleLayout(f"{token}: a {pillow_image.mode} PNG, laid out as RGB")
        return encode(pillow_image)

    RasterImage._get_png_data = staticmethod(pixel_data)
    try:
        yield
    finally:
        RasterImage._get_png_data = original


#: A figure's PNG as a data URI in the report HTML (render_html).
_DATA_PNG = re.compile(r"data:image/png;base64,([A-Za-z0-9+/=]+)")
#: What weasyprint is given in place of each figure's data URI: a short name, numbered in
#: order of first appearance.
_NAME = "data:quadanalysis-figure-{}"


def _figures_by_name(html: str) -> tuple[str, dict[str, bytes]]:
    """``html`` with each data-URI PNG replaced by a short name, and name → PNG bytes.

    The images are 95 % of the report HTML (4 MB): weasyprint's HTML parser reads them
    character class by character class, about 0.5 s; by name it reads 180 kB, and the
    fetcher hands it the bytes. The PDF is the same.
    """
    figures: dict[str, bytes] = {}
    names: dict[str, str] = {}

    def name(match: re.Match) -> str:
        data = match.group(1)
        if data not in names:
            names[data] = _NAME.format(len(names))
            figures[names[data]] = base64.b64decode(data)
        return names[data]

    return _DATA_PNG.sub(name, html), figures


def figure_token(key: str) -> str:
    """What :func:`lay_out_pdf`'s HTML carries in place of figure ``key``'s data URI (and
    :func:`fill_figures` replaces): a name that no text of the report can contain."""
    return f"data:quadanalysis-pending-{key}"


_TOKEN = re.compile(r"data:quadanalysis-pending-([A-Za-z0-9_.-]+)")


def fill_figures(html: str, pngs: Mapping[str, bytes]) -> str:
    """``html`` with each :func:`figure_token` replaced by its figure's data URI: the HTML
    :func:`quadanalysis.report.render_html` gives for the same results and figures."""
    uris: dict[str, str] = {}

    def uri(match: re.Match) -> str:
        key = match.group(1)
        if key not in uris:
            uris[key] = "data:image/png;base64," + base64.b64encode(pngs[key]).decode("ascii")
        return uris[key]

    return _TOKEN.sub(uri, html)


def _fetcher(figures: Mapping[str, bytes]) -> Any:
    """A weasyprint URL fetcher for data: URIs only and the named figures; None for a
    weasyprint without fetcher classes (the images are data URIs anyway)."""
    try:
        from weasyprint.urls import URLFetcher, URLFetcherResponse
    except ImportError:
        return None

    class _Fetcher(URLFetcher):
        """data: URIs only, and the figures taken out of the HTML."""

        def __init__(self) -> None:
            super().__init__(allowed_protocols=("data",))

        def fetch(self, url: str, headers: Any = None) -> Any:
            if url in figures:
                return URLFetcherResponse(
                    url, body=figures[url], headers={"Content-Type": "image/png"}
                )
            return super().fetch(url, headers)

    try:
        return _Fetcher()
    except TypeError:  # an older URLFetcher
        return None


@contextmanager
def _pinned_source_date() -> Iterator[None]:
    # fontTools, which subsets the embedded fonts, stamps each subset's `head` table with the
    # current time unless SOURCE_DATE_EPOCH is set: pin it so two builds are byte-identical.
    previous = os.environ.get("SOURCE_DATE_EPOCH")
    os.environ["SOURCE_DATE_EPOCH"] = str(source_date_epoch())
    try:
        yield
    finally:
        if previous is None:
            del os.environ["SOURCE_DATE_EPOCH"]
        else:
            os.environ["SOURCE_DATE_EPOCH"] = previous


def render_pdf(html: str) -> bytes:
    """Render the report HTML to PDF bytes with weasyprint (no network access).

    Parameters
    ----------
    html : str
        From :func:`quadanalysis.report.render_html`.

    Returns
    -------
    bytes

    Raises
    ------
    PDFBackendError
        If weasyprint or the Pango libraries it loads cannot be imported.
    """
    weasyprint = _import_weasyprint()
    named, figures = _figures_by_name(html)
    fetcher = _fetcher(figures)
    if fetcher is not None:
        document = weasyprint.HTML(string=named, base_url=None, url_fetcher=fetcher)
    else:
        document = weasyprint.HTML(string=html, base_url=None)
    with _pinned_source_date(), _png_passthrough(), kept_font_subsets():
        return document.write_pdf()


def _png_chunk(kind: bytes, body: bytes) -> bytes:
    return (len(body).to_bytes(4, "big") + kind + body
            + zlib.crc32(kind + body).to_bytes(4, "big"))  # fmt: skip


@functools.lru_cache(maxsize=16)
def _white_pixel_data(width: int, height: int) -> bytes:
    """The IDAT body of a white 8-bit RGB image: each row filter 0 then white pixels. The
    report's figures come in a few sizes; compressing a full-page figure's 2 MB of pixels
    took about 20 ms, once per figure before this was kept per size."""
    row = b"\x00" + b"\xff" * (3 * width)
    return zlib.compress(row * height, 1)


def _placeholder_png(size: tuple[int, int], token: str) -> bytes:
    """A white 8-bit RGB PNG of ``size`` pixels whose tEXt chunk names ``token``."""
    width, height = (int(v) for v in size)
    header = width.to_bytes(4, "big") + height.to_bytes(4, "big") + bytes((8, _PNG_RGB, 0, 0, 0))
    text = _PLACEHOLDER_KEY.encode("latin-1") + b"\x00" + token.encode("latin-1")
    return b"".join((
        _PNG_SIGNATURE,
        _png_chunk(b"IHDR", header),
        _png_chunk(b"tEXt", text),
        _png_chunk(b"IDAT", _white_pixel_data(width, height)),
        _png_chunk(b"IEND", b""),
    ))  # fmt: skip


class PDFLayout:
    """The report laid out by weasyprint with placeholders for its figures (:func:`lay_out_pdf`).

    Attributes
    ----------
    sizes : dict
        Figure key → (width, height) in pixels the layout was made for.
    """

    def __init__(self, document: Any, names: dict[str, str], sizes: dict[str, tuple[int, int]]):
        self._document = document
        self._names = names  # placeholder token → figure key
        self.sizes = sizes

    def write(self, pngs: Mapping[str, bytes] | Callable[[str], bytes]) -> bytes:
        """The PDF with the figures' real PNGs.

        Parameters
        ----------
        pngs : mapping or callable
            Figure key → PNG bytes (a callable may wait for a figure still rendering).

        Returns
        -------
        bytes
            What :func:`render_pdf` gives for the HTML with these PNGs in place.

        Raises
        ------
        StaleLayout
            A PNG is not the size its placeholder had, is not 8-bit RGB, or is missing (the
            PDF must then be rendered from the finished HTML).
        """
        get = pngs if callable(pngs) else pngs.__getitem__

        def resolve(token: str) -> bytes:
            try:
                return get(self._names[token])
            except KeyError as missing:
                raise StaleLayout(f"no PNG for {token}") from missing

        with _pinned_source_date(), _png_passthrough(resolve), kept_font_subsets():
            return self._document.write_pdf()


def lay_out_pdf(html: str, sizes: Mapping[str, tuple[int, int]]) -> PDFLayout:
    """Lay out the report HTML before its figures are rendered.

    Parameters
    ----------
    html : str
        The report HTML with :func:`figure_token` in place of each figure's data URI.
    sizes : mapping
        Figure key → (width, height) in pixels of its PNG to come.

    Returns
    -------
    PDFLayout

    Raises
    ------
    PDFBackendError
        If weasyprint or the Pango libraries it loads cannot be imported.
    StaleLayout
        A figure in the HTML has no size, or this weasyprint cannot take placeholders.
    """
    weasyprint = _import_weasyprint()
    names: dict[str, str] = {}  # token → figure key
    placeholders: dict[str, bytes] = {}

    def name(match: re.Match) -> str:
        key = match.group(1)
        if key not in sizes:
            raise StaleLayout(f"figure {key} has no size")
        if key not in names.values():
            token = _NAME.format(len(names))
            names[token] = key
            placeholders[token] = _placeholder_png(tuple(sizes[key]), token)
        return next(t for t, k in names.items() if k == key)

    named = _TOKEN.sub(name, html)
    fetcher = _fetcher(placeholders)
    if fetcher is None:
        raise StaleLayout("this weasyprint has no URL fetcher classes")
    document = weasyprint.HTML(string=named, base_url=None, url_fetcher=fetcher).render()
    return PDFLayout(document, names, dict(sizes))
