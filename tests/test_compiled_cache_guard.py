"""quadanalysis.compiled.cache_guard: a kernel cached by numba is compiled again when a module
it inlines from changes (numba sees only its own file), and loads from the cache otherwise."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from quadanalysis.compiled.cache_guard import SOURCES, digest_of, drop_stale

pytest.importorskip("numba")

HELPER = textwrap.dedent(
    """
    from numba import njit

    @njit(inline="always")
    def shift(x):
        return x + {shift}
    """
)

KERNEL = textwrap.dedent(
    """
    from pathlib import Path

    from numba import njit

    from kernels.helper import shift
    from quadanalysis.compiled.cache_guard import digest_of, drop_stale

    @njit(cache=True)
    def kernel(x):
        return 2.0 * shift(x)

    HERE = Path(__file__).parent
    if {guarded}:
        FLUSHED = drop_stale(__name__, globals(), digest_of(sorted(HERE.glob("*.py"))))
    """
)

RUN = (
    "import json\n"
    "from kernels.kernel import kernel\n"
    "import kernels.kernel as module\n"
    "value = kernel(1.0)\n"
    "print(json.dumps({'value': value, 'hits': sum(kernel.stats.cache_hits.values()),\n"
    "                  'flushed': getattr(module, 'FLUSHED', None)}))\n"
)


def _package(root: Path, shift: float, guarded: bool) -> None:
    package = root / "kernels"
    package.mkdir(exist_ok=True)
    (package / "__init__.py").write_text("")
    (package / "helper.py").write_text(HELPER.format(shift=shift))
    kernel = package / "kernel.py"
    if not kernel.exists():  # written once: numba's own stamp of it never changes
        kernel.write_text(KERNEL.format(guarded=guarded))


def _run(root: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(root), *sys.path]),
               NUMBA_CACHE_DIR=str(root / "numba-cache"))  # fmt: skip
    done = subprocess.run([sys.executable, "-c", RUN], capture_output=True, text=True, env=env,
                          cwd=root, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_a_change_in_an_inlined_module_compiles_the_kernel_again(tmp_path):
    _package(tmp_path, 1.0, guarded=True)
    first = _run(tmp_path)
    assert first == {"value": 4.0, "hits": 0, "flushed": 1}  # nothing recorded yet
    again = _run(tmp_path)
    assert again == {"value": 4.0, "hits": 1, "flushed": 0}  # current: loaded from the cache
    _package(tmp_path, 2.0, guarded=True)  # only the helper changes
    changed = _run(tmp_path)
    assert changed == {"value": 6.0, "hits": 0, "flushed": 1}
    assert _run(tmp_path) == {"value": 6.0, "hits": 1, "flushed": 0}


def test_without_the_guard_numba_keeps_the_old_machine_code(tmp_path):
    """Why the guard is there: numba's own check misses the helper's change (should numba
    learn to see it, this test says so, and the guard may go)."""
    _package(tmp_path, 1.0, guarded=False)
    assert _run(tmp_path)["value"] == 4.0
    _package(tmp_path, 2.0, guarded=False)
    assert _run(tmp_path)["value"] == 4.0  # stale: 2 * (1 + 1), not 2 * (1 + 2)


def test_the_digest_covers_every_kernel_source_and_the_metric_keys():
    package = Path(__file__).resolve().parent.parent / "quadanalysis"
    names = {path.relative_to(package).as_posix() for path in SOURCES}
    assert {"compiled/hover.py", "compiled/full.py", "compiled/uncertain.py",
            "compiled/online.py", "metrics.py"} <= names  # fmt: skip
    assert all(path.is_file() for path in SOURCES)


def test_the_digest_changes_with_any_file_and_its_name(tmp_path):
    a, b = tmp_path / "a.py", tmp_path / "b.py"
    a.write_text("x = 1\n")
    b.write_text("y = 2\n")
    base = digest_of([a, b])
    assert digest_of([a, b]) == base
    b.write_text("y = 3\n")
    assert digest_of([a, b]) != base
    b.write_text("y = 2\n")
    c = tmp_path / "c.py"
    c.write_text("y = 2\n")
    assert digest_of([a, c]) != base  # same contents under another name


def test_a_namespace_without_cached_functions_is_left_alone():
    assert drop_stale(__name__, {"x": 1, "f": len}) == 0
