"""quadanalysis.compiled.preload: a worker forked from a server that imported it starts with
the hover kernels loaded (none when the compiled path is off), and runs them as one that
loaded them itself."""

from __future__ import annotations

import pytest

from quadanalysis import compiled
from quadanalysis.interrupts import start_forkserver, start_process_pool, stop_forkserver


def _worker_kernels() -> tuple[bool, float | None]:
    from quadanalysis import compiled

    return compiled._module is not None, compiled.compile_seconds()


def _worker_run() -> list[float]:
    from quadanalysis.runs import Runner
    from quadanalysis.settings import load_settings

    result = Runner(load_settings(None)).run("pid", "step")
    return [float(result.altitude[-1]), float(result.u1.max())]


def _in_a_forked_worker(monkeypatch, jit: str | None, task):
    stop_forkserver()  # a server of an earlier test would keep its own preload
    if jit is None:
        monkeypatch.delenv(compiled.ENV, raising=False)
    else:
        monkeypatch.setenv(compiled.ENV, jit)
    assert start_forkserver(("quadanalysis.compiled.preload",))
    pool = start_process_pool(1, "forkserver")
    try:
        return pool.submit(task).result(timeout=300)
    finally:
        pool.shutdown(wait=True)
        stop_forkserver()


@pytest.mark.skipif(not compiled.available(), reason="needs numba (the extra fast)")
def test_a_forked_worker_starts_with_the_kernels_and_runs_them_as_this_process(monkeypatch):
    loaded, seconds = _in_a_forked_worker(monkeypatch, None, _worker_kernels)
    assert loaded and seconds is not None and seconds > 0.0  # loaded by the server
    there = _in_a_forked_worker(monkeypatch, None, _worker_run)
    assert there == _worker_run()  # this process loads its own


def test_nothing_is_loaded_where_the_compiled_path_is_off(monkeypatch):
    assert _in_a_forked_worker(monkeypatch, "0", _worker_kernels) == (False, None)
    # an invalid setting is the command's to report: the server starts all the same
    assert _in_a_forked_worker(monkeypatch, "maybe", _worker_kernels) == (False, None)
