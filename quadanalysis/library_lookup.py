"""Shared libraries found by name from the dynamic loader's cache, read once.

weasyprint loads Pango, HarfBuzz, fontconfig and GObject through cffi, trying several names
for each (``libpango-1.0-0``, ``pango-1.0``, ...). cffi resolves every name without a path
through :func:`ctypes.util.find_library`, which on Linux runs ``ldconfig -p`` and, for a name
the cache does not know, ``gcc`` and ``ld`` as well: 68 processes and about 0.6 s of the
report's serial path for one ``import weasyprint`` (two of its libraries are optional, and
every name of a missing one goes through all three).

:func:`libraries_from_the_loader_cache` answers those lookups from one reading of the
loader's cache with the same match CPython's own ldconfig step makes
(``ctypes.util._findSoname_ldconfig``), and skips the compiler and linker probes. A library
the cache does not list is then not found, where the compiler's search path might have found
it: :mod:`quadanalysis.report_pdf` imports weasyprint again with the standard lookup if the
fast one leaves it unable to load, so a library installed outside the cache still works.
"""

from __future__ import annotations

import ctypes.util
import functools
import os
import re
import struct
import subprocess
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["find_in_loader_cache", "libraries_from_the_loader_cache", "loader_cache"]

#: The ABI tag ``ldconfig -p`` prints for this interpreter's libraries (CPython's table).
_ABI_TYPES = {
    "x86_64-64": "libc6,x86-64",
    "ppc64-64": "libc6,64bit",
    "sparc64-64": "libc6,64bit",
    "s390x-64": "libc6,64bit",
    "ia64-64": "libc6,IA-64",
}

_LDCONFIG = "/sbin/ldconfig"

_patch_lock = threading.Lock()


def _abi_type() -> str:
    bits = "-32" if struct.calcsize("l") == 4 else "-64"
    return _ABI_TYPES.get(os.uname().machine + bits, "libc6")


@functools.cache
def loader_cache() -> bytes | None:
    """The output of ``ldconfig -p`` (the loader's cache), read once per process; None where
    there is no GNU ldconfig to ask (not Linux, or it failed)."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        done = subprocess.run(
            [_LDCONFIG, "-p"],
            stdin=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            env={"LC_ALL": "C", "LANG": "C"},
            check=False,
        )
    except OSError:
        return None
    return done.stdout if done.returncode == 0 and done.stdout else None


def find_in_loader_cache(name: str, cache: bytes | None = None) -> str | None:
    """The soname ``ctypes.util.find_library(name)`` finds in the loader's cache, or None.

    Parameters
    ----------
    name : str
        A library name as ``find_library`` takes it: ``"pango-1.0"`` for
        ``libpango-1.0.so.0``.
    cache : bytes, optional
        ``ldconfig -p`` output; default :func:`loader_cache`.

    Returns
    -------
    str or None
        The first matching soname of this interpreter's ABI, as CPython's ldconfig step
        returns it.
    """
    cache = loader_cache() if cache is None else cache
    if cache is None:
        return None
    pattern = os.fsencode(rf"\s+(lib{re.escape(name)}\.[^\s]+)\s+\({_abi_type()}")
    match = re.search(pattern, cache)
    return os.fsdecode(match.group(1)) if match else None


@contextmanager
def libraries_from_the_loader_cache() -> Iterator[bool]:
    """While the block runs, ``ctypes.util.find_library`` answers from the loader's cache
    alone (:func:`find_in_loader_cache`). Yields whether it does: False (and the standard
    lookup stays) where the cache cannot be read."""
    if loader_cache() is None:
        yield False
        return
    with _patch_lock:
        original = ctypes.util.find_library
        ctypes.util.find_library = find_in_loader_cache
        try:
            yield True
        finally:
            ctypes.util.find_library = original
