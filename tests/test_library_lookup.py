"""quadanalysis.library_lookup: the loader cache answers find_library as CPython's own ldconfig
step does, read once, with no compiler or linker probe; the standard lookup is back after."""

from __future__ import annotations

import ctypes.util
import subprocess
import sys

import pytest

from quadanalysis import library_lookup
from quadanalysis.library_lookup import (
    _abi_type,
    find_in_loader_cache,
    libraries_from_the_loader_cache,
    loader_cache,
)

linux_only = pytest.mark.skipif(
    loader_cache() is None or not hasattr(ctypes.util, "_findSoname_ldconfig"),
    reason="no GNU ldconfig cache to read here",
)

#: Names weasyprint and the standard library ask for, found or not: the tricky pairs are a
#: name that is the start of another (harfbuzz, harfbuzz-subset) and a name the cache has
#: under no form (libgobject-2.0-0).
NAMES = ["c", "m", "pango-1.0", "pangoft2-1.0", "gobject-2.0", "gobject-2.0-0",
         "libgobject-2.0-0", "harfbuzz", "harfbuzz-subset", "harfbuzz-0.0", "fontconfig",
         "fontconfig-1", "no-such-library-here"]  # fmt: skip


@linux_only
@pytest.mark.parametrize("name", NAMES)
def test_the_cache_finds_what_cpython_s_ldconfig_step_finds(name):
    assert find_in_loader_cache(name) == ctypes.util._findSoname_ldconfig(name)


def test_a_library_of_another_abi_listed_first_is_passed_over():
    abi = _abi_type()
    cache = (
        b"3 libs found in cache `/etc/ld.so.cache'\n"
        b"\tlibfoo.so.1 (libc6-other-abi) => /other/libfoo.so.1\n"
        b"\tlibfoobar.so.7 (" + abi.encode() + b") => /lib/libfoobar.so.7\n"
        b"\tlibfoo.so.2 (" + abi.encode() + b") => /lib/libfoo.so.2\n"
    )
    assert find_in_loader_cache("foo", cache) == "libfoo.so.2"
    assert find_in_loader_cache("foobar", cache) == "libfoobar.so.7"
    assert find_in_loader_cache("fo", cache) is None


@linux_only
def test_inside_the_block_no_process_is_started_and_the_standard_lookup_is_back_after(
    monkeypatch,
):
    started: list[object] = []
    original_popen = subprocess.Popen.__init__

    def counting(self, *args, **kwargs):
        started.append(args[0] if args else kwargs.get("args"))
        original_popen(self, *args, **kwargs)

    standard = ctypes.util.find_library
    monkeypatch.setattr(subprocess.Popen, "__init__", counting)
    with libraries_from_the_loader_cache() as active:
        assert active
        assert ctypes.util.find_library("no-such-library-here") is None
        assert ctypes.util.find_library("c") == find_in_loader_cache("c")
    assert started == []  # the cache was read before (cached); no gcc, no ld
    assert ctypes.util.find_library is standard
    with pytest.raises(RuntimeError), libraries_from_the_loader_cache():
        raise RuntimeError("inside")
    assert ctypes.util.find_library is standard


def test_without_a_cache_the_standard_lookup_stays(monkeypatch):
    monkeypatch.setattr(library_lookup, "loader_cache", lambda: None)
    standard = ctypes.util.find_library
    with libraries_from_the_loader_cache() as active:
        assert not active
        assert ctypes.util.find_library is standard
    assert find_in_loader_cache("c") is None


@linux_only
def test_the_cache_is_read_once_per_process():
    script = (
        "import subprocess\n"
        "n = []\n"
        "orig = subprocess.Popen.__init__\n"
        "def init(self, *a, **k):\n"
        "    n.append(a[0] if a else k.get('args'))\n"
        "    orig(self, *a, **k)\n"
        "subprocess.Popen.__init__ = init\n"
        "from quadanalysis.library_lookup import find_in_loader_cache\n"
        "for name in ['c', 'm', 'pango-1.0', 'nothing-like-it']:\n"
        "    find_in_loader_cache(name)\n"
        "print(len(n))\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "1"
