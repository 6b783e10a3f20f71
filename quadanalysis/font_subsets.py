"""The PDF's font subsets kept between builds, in a directory only their owner may enter.

weasyprint embeds each font face the PDF uses as a subset of the glyphs it shows, made by
fontTools where the HarfBuzz subsetting library is not installed (as here): the whole font
file is parsed (DejaVu Sans' character map alone is a third of it) to keep a few hundred
glyphs. That was 0.62-0.79 s of the 1.8-2.0 s the report's PDF took to write (3 builds), at
the very end of a build, with nothing left to run beside it. The subset is a function of the
font file, the glyphs kept, the options and the time stamped into its ``head`` table
(``SOURCE_DATE_EPOCH``) alone, so it is kept, keyed by a digest of all of them and of the
weasyprint and fontTools versions, and read back the next time the same glyphs of the same
font are embedded: the PDF's bytes are the same. Anything else (another subset, a changed
report) is subset as before and kept too; the oldest entries are dropped beyond
:data:`KEPT`. An entry that does not match its digest is passed over, and a directory that
cannot be made safe, read or written leaves weasyprint to subset as without this module.

:func:`kept_font_subsets` installs it around ``write_pdf`` (weasyprint's
``Font._fonttools_subset``, weasyprint 61-70, checked by :func:`available`).
"""

from __future__ import annotations

import contextlib
import hashlib
import inspect
import os
import stat
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from quadanalysis.atomic_files import write_bytes_atomically

__all__ = ["KEPT", "available", "cache_directory", "kept_font_subsets"]

#: At most this many subsets are kept (each some 30-90 kB); the oldest go first.
KEPT = 64
_SUFFIX = ".subset"
_DIGEST = hashlib.sha256().digest_size
_lock = threading.RLock()


def available() -> bool:
    """weasyprint's fontTools subsetting is there, with the signature this wraps."""
    try:
        from weasyprint.pdf.fonts import Font
    except ImportError:
        return False
    method = getattr(Font, "_fonttools_subset", None)
    try:
        parameters = list(inspect.signature(method).parameters)
    except (TypeError, ValueError):
        return False
    return parameters == ["self", "to_unicode", "hinting"]


def cache_directory() -> Path | None:
    """This user's directory of kept subsets, made if missing; None where it is not safe.

    In the temporary directory, as jinja2 keeps the report's compiled templates: a directory
    of the user's own (not a link), which no one else may enter or write in.
    """
    if not hasattr(os, "getuid"):
        return None
    path = Path(tempfile.gettempdir()) / f"quadanalysis-font-subsets-{os.getuid()}"
    try:
        path.mkdir(mode=0o700, exist_ok=True)
        status = path.lstat()
    except OSError:
        return None
    if (
        not stat.S_ISDIR(status.st_mode)
        or status.st_uid != os.getuid()
        or stat.S_IMODE(status.st_mode) & 0o077
    ):
        return None
    return path


def _key(font: Any, to_unicode: Any, hinting: Any) -> str:
    """Digest of everything the subset depends on."""
    import fontTools
    import weasyprint

    digest = hashlib.sha256()
    for part in (
        "quadanalysis font subset 1",
        weasyprint.__version__,
        fontTools.version,
        os.environ.get("SOURCE_DATE_EPOCH", ""),
        repr(font.index),
        repr(bool(hinting)),
        repr(bool(font.missing)),
        repr(sorted(to_unicode)),
    ):
        digest.update(part.encode() + b"\0")
    digest.update(hashlib.sha256(font.file_content).digest())
    return digest.hexdigest()


def _read(path: Path) -> bytes | None:
    """The kept subset at ``path`` (its digest checked), or None."""
    try:
        data = path.read_bytes()
    except OSError:
        return None
    content, check = data[:-_DIGEST], data[-_DIGEST:]
    if len(data) <= _DIGEST or hashlib.sha256(content).digest() != check:
        return None
    return content


def _keep(directory: Path, path: Path, content: bytes) -> None:
    """Write ``content`` (with its digest) at ``path``; drop the oldest beyond :data:`KEPT`."""
    try:
        write_bytes_atomically(path, content + hashlib.sha256(content).digest())
        entries = sorted(directory.glob("*" + _SUFFIX), key=lambda p: p.stat().st_mtime_ns)
        for old in entries[: max(0, len(entries) - KEPT)]:
            old.unlink(missing_ok=True)
    except OSError:  # full, read-only, raced with another build: the next build subsets again
        pass


@contextlib.contextmanager
def kept_font_subsets(directory: Path | None = None) -> Iterator[None]:
    """While the block runs, weasyprint's font subsets come from ``directory`` when kept.

    Parameters
    ----------
    directory : Path, optional
        Default :func:`cache_directory`. Nothing is changed if it is None or weasyprint's
        subsetting is not the one this wraps.
    """
    directory = cache_directory() if directory is None else directory
    if directory is None or not available():
        yield
        return
    from weasyprint.pdf.fonts import Font

    with _lock:
        original = Font.__dict__["_fonttools_subset"]

        def _fonttools_subset(self: Any, to_unicode: Any, hinting: Any) -> None:
            path = directory / (_key(self, to_unicode, hinting) + _SUFFIX)
            kept = _read(path)
            if kept is not None:
                self.file_content = kept
                return
            before = self.file_content
            original(self, to_unicode, hinting)
            if self.file_content is not before:  # subset (else fontTools failed: not kept)
                _keep(directory, path, self.file_content)

        Font._fonttools_subset = _fonttools_subset
        try:
            yield
        finally:
            Font._fonttools_subset = original
