"""The kernels' disk cache dropped when any source they are compiled from has changed.

numba keys a cached function on the timestamp and size of its own file alone; a change in
another module the function uses is not seen (numba/numba#8396 and #9563, not merged). Our
kernels are built from several: ``full.py`` and ``uncertain.py`` inline ``hover.py``'s metric
and law code, and the slot numbers they index with come from ``online.py`` and
:mod:`quadanalysis.metrics` (numba freezes a module's globals into the machine code). A change
to ``hover.py`` alone (a ``git pull``, an edit) left the other kernels' cached machine code in
use: the old code, silently, until their own file changed.

Each kernel module calls :func:`drop_stale` once it has defined its functions, before any is
called: where the digest of every source the kernels are built from (:data:`SOURCES`) differs
from the one recorded beside that module's cache, its functions' cache indexes are emptied
(numba's own ``flush``), so they compile again and are cached anew, and the new digest is
recorded. Nothing changes while the sources stay the same: the cache loads as before.
"""

from __future__ import annotations

import functools
import hashlib
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from quadanalysis.atomic_files import write_bytes_atomically

__all__ = ["SOURCES", "digest_of", "drop_stale", "sources_digest"]

_PACKAGE = Path(__file__).resolve().parent

#: The files the kernels are compiled from: every module of this package, and the metric keys
#: the slot numbers of :mod:`quadanalysis.compiled.online` are derived from.
SOURCES: tuple[Path, ...] = (
    *sorted(_PACKAGE.glob("*.py")),
    _PACKAGE.parent / "metrics.py",
)


def digest_of(paths: Iterable[os.PathLike | str]) -> str:
    """SHA-256 of the files' names and contents, in the order given (a missing file counts
    as empty)."""
    digest = hashlib.sha256()
    for path in paths:
        path = Path(path)
        try:
            content = path.read_bytes()
        except OSError:
            content = b""
        digest.update(path.name.encode() + b"\0" + len(content).to_bytes(8, "little"))
        digest.update(content)
    return digest.hexdigest()


@functools.cache
def sources_digest() -> str:
    """:func:`digest_of` :data:`SOURCES`, once per process."""
    return digest_of(SOURCES)


def _cached_functions(module_name: str, namespace: Mapping[str, Any]) -> list[Any]:
    """The functions of ``namespace`` defined in ``module_name`` that numba caches on disk."""
    found = []
    for value in namespace.values():
        cache = getattr(value, "_cache", None)
        py_func = getattr(value, "py_func", None)
        if (
            py_func is not None
            and getattr(py_func, "__module__", None) == module_name
            and callable(getattr(cache, "flush", None))
            and isinstance(getattr(cache, "_cache_path", None), str)
        ):
            found.append(value)
    return found


def drop_stale(module_name: str, namespace: Mapping[str, Any], digest: str | None = None) -> int:
    """Empty the disk cache of ``module_name``'s numba functions if it was compiled from other
    sources than today's.

    Parameters
    ----------
    module_name : str
        The calling kernel module's ``__name__``.
    namespace : mapping
        Its ``globals()``, once its functions are defined and before any is called.
    digest : str, optional
        The sources' digest; default :func:`sources_digest`.

    Returns
    -------
    int
        How many functions' caches were emptied (0: the cache is current, or numba's cache
        is not as expected here, which leaves numba's own behaviour).
    """
    functions = _cached_functions(module_name, namespace)
    if not functions:
        return 0
    digest = sources_digest() if digest is None else digest
    record = Path(functions[0]._cache._cache_path) / (
        module_name.rsplit(".", 1)[-1] + ".kernel-sources"
    )
    try:
        if record.read_text(encoding="ascii") == digest:
            return 0
    except (OSError, ValueError):
        pass
    flushed = 0
    for function in functions:
        try:
            function._cache.flush()
            flushed += 1
        except OSError:  # a cache directory numba cannot write either: nothing to keep
            pass
    try:
        write_bytes_atomically(record, digest.encode("ascii"), make_parent=True)
    except OSError:
        pass
    return flushed
