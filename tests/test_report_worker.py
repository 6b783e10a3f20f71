"""The report's worker server: modules imported, serial kernels loaded, no thread pool, heap
frozen; and the workers forked from it inherit all of that."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

from quadanalysis import compiled

needs_numba = pytest.mark.skipif(not compiled.available(), reason="numba is not installed")

_PROBE = textwrap.dedent(
    """
    import gc, json, sys
    import quadanalysis.report_worker
    from quadanalysis.collector import BUILD_THRESHOLDS
    state = {
        "report": "quadanalysis.report" in sys.modules,
        "thresholds": list(gc.get_threshold()) == list(BUILD_THRESHOLDS),
        "frozen": gc.get_freeze_count(),
    }
    if "numba" in sys.modules:
        from numba.np.ufunc import parallel
        from quadanalysis.compiled import full, hover, uncertain
        state.update(
            hover=len(hover.hover_runs.signatures),
            threaded=len(hover.hover_runs_parallel.signatures),
            uncertain=len(uncertain.uncertain_runs.signatures),
            full=len(full.full_runs.signatures),
            pool=bool(parallel._is_initialized),
        )
    print(json.dumps(state))
    """
)


def _probe(jit: str) -> dict:
    import json

    env = {**os.environ, "QUADANALYSIS_JIT": jit}
    done = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True, env=env)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


@needs_numba
def test_the_server_loads_the_serial_kernels_and_starts_no_thread_pool():
    state = _probe("1")
    assert state["report"] and state["thresholds"] and state["frozen"] > 10_000
    assert state["hover"] >= 1 and state["uncertain"] >= 1 and state["full"] >= 1
    # the threaded kernel would start numba's thread pool, which a forked worker cannot use
    assert state["threaded"] == 0
    assert state["pool"] is False


def test_with_the_kernels_off_nothing_is_compiled():
    state = _probe("0")
    assert state["report"] and state["thresholds"] and state["frozen"] > 10_000
    for kernel in ("hover", "threaded", "uncertain", "full"):
        assert state.get(kernel, 0) == 0


_FORKED = textwrap.dedent(
    """
    import json
    from quadanalysis.interrupts import REPORT_WORKER_MODULES, start_process_pool, stop_workers

    def state():
        import gc
        from quadanalysis.compiled import hover
        return [list(gc.get_threshold()), gc.get_freeze_count(), len(hover.hover_runs.signatures)]

    if __name__ == "__main__":
        pool = start_process_pool(2, "forkserver", REPORT_WORKER_MODULES)
        print(json.dumps(pool.submit(state).result(timeout=120)))
        pool.shutdown()
    """
)


@needs_numba
def test_a_forked_worker_starts_with_the_kernels_loaded_and_the_heap_frozen(tmp_path):
    from quadanalysis.collector import BUILD_THRESHOLDS

    script = tmp_path / "forked.py"
    script.write_text(_FORKED)
    env = {**os.environ, "QUADANALYSIS_JIT": "1"}
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, env=env)
    assert done.returncode == 0, done.stderr
    import json

    thresholds, frozen, kernels = json.loads(done.stdout.strip().splitlines()[-1])
    assert tuple(thresholds) == BUILD_THRESHOLDS
    assert frozen > 10_000
    assert kernels >= 1
