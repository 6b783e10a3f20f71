"""quadanalysis.starting_pool: tasks submitted while the workers start are queued and handed to
them in order; without workers they run in the calling process; shutdown and the interrupt
clean-up wait for the start, so that no worker is left unknown."""

from __future__ import annotations

import concurrent.futures
import os
import signal
import threading
import time

import pytest

from quadanalysis.interrupts import (
    Interrupted,
    critical_section,
    handle_signals,
    start_process_pool,
    stop_workers,
)
from quadanalysis.starting_pool import StartingPool


def _where(tag: int) -> tuple[int, int, int]:
    """(tag, process id, a monotonic clock reading in ns) in the process that runs it."""
    return tag, os.getpid(), time.monotonic_ns()


def _fail() -> None:
    raise ValueError("failed on purpose")


class _Gate:
    """A start function that builds a one-worker spawn pool, its worker started (as the
    report's start does), once the test opens the gate."""

    def __init__(self) -> None:
        self.open = threading.Event()
        self.pools: list[concurrent.futures.ProcessPoolExecutor] = []
        self.workers: list[dict] = []

    def __call__(self) -> concurrent.futures.ProcessPoolExecutor:
        assert self.open.wait(60)
        pool = start_process_pool(1, "spawn")
        self.pools.append(pool)
        self.workers.append(pool._processes)  # filled as it starts them, kept after shutdown
        return pool


def test_tasks_queued_during_the_start_run_on_the_workers_in_order():
    gate = _Gate()
    pool = StartingPool(gate)
    try:
        futures = [pool.submit(_where, tag) for tag in range(5)]
        failing = pool.submit(_fail)
        time.sleep(0.2)
        assert not pool.started and not any(f.done() for f in futures)
        gate.open.set()
        assert pool.pool is gate.pools[0]  # the start has handed the queue over
        results = [f.result(timeout=120) for f in futures]
        later = pool.submit(_where, 5).result(timeout=120)
        with pytest.raises(ValueError, match="failed on purpose"):
            failing.result(timeout=120)
    finally:
        pool.shutdown(wait=True)
    assert [tag for tag, _, _ in results] == list(range(5))
    pids = {pid for _, pid, _ in [*results, later]}
    assert pids != {os.getpid()} and len(pids) == 1  # the one worker ran them all
    clocks = [clock for _, _, clock in [*results, later]]
    assert clocks == sorted(clocks)  # in the order they were submitted


@pytest.mark.parametrize("start", [lambda: None, _fail], ids=["none", "raises"])
def test_without_workers_the_tasks_run_in_the_asking_thread(start):
    release = threading.Event()

    def slow_start():
        release.wait(60)
        return start()

    pool = StartingPool(slow_start)
    queued = pool.submit(_where, 1)
    release.set()
    tag, pid, _ = queued.result(timeout=60)  # run now, here
    assert (tag, pid) == (1, os.getpid())
    assert pool.pool is None
    ran: list[int] = []
    later = pool.submit(lambda: ran.append(threading.get_ident()) or "done")
    assert later.done() and later.result() == "done"  # at once, in this thread
    assert ran == [threading.get_ident()]
    with pytest.raises(ValueError, match="failed on purpose"):
        pool.submit(_fail).result()
    pool.shutdown(wait=True)


def test_a_shutdown_asked_for_during_the_start_comes_after_the_queued_tasks():
    gate = _Gate()
    pool = StartingPool(gate)
    futures = [pool.submit(_where, tag) for tag in range(3)]
    pool.shutdown(wait=False)  # returns at once; the start is still waiting
    gate.open.set()
    assert [f.result(timeout=120)[0] for f in futures] == [0, 1, 2]
    pool.shutdown(wait=True)
    with pytest.raises(RuntimeError):  # the worker pool itself was shut down
        gate.pools[0].submit(_where, 9)


def test_cancelled_while_queued_is_never_run():
    gate = _Gate()
    pool = StartingPool(gate)
    kept, dropped = pool.submit(_where, 1), pool.submit(_where, 2)
    assert dropped.cancel()
    gate.open.set()
    assert kept.result(timeout=120)[0] == 1
    assert dropped.cancelled()
    pool.shutdown(wait=True)


def test_stop_workers_waits_for_a_start_it_cannot_abandon_then_ends_every_worker():
    gate = _Gate()
    pool = StartingPool(gate)
    pool.submit(time.sleep, 60)  # a task that would keep the worker busy
    threading.Timer(0.3, gate.open.set).start()
    begun = time.monotonic()
    stop_workers(pool)
    assert time.monotonic() - begun < 30  # not the task's 60 s
    processes = list(gate.workers[0].values())
    assert len(processes) == 1
    assert not processes[0].is_alive()


def test_a_section_in_another_thread_does_not_hold_the_main_thread_s_signals():
    """Only the main thread's critical sections defer its handler: a pool starting in the
    background must not swallow an interrupt (it is raised here, at once)."""
    entered, leave = threading.Event(), threading.Event()
    outcome: list[BaseException | None] = []

    def hold():
        try:
            with critical_section():
                entered.set()
                leave.wait(30)
        except BaseException as error:  # noqa: BLE001 - what the thread would raise
            outcome.append(error)
        else:
            outcome.append(None)

    thread = threading.Thread(target=hold)
    with handle_signals():
        thread.start()
        assert entered.wait(30)
        with pytest.raises(Interrupted) as raised:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)  # interrupted long before
        leave.set()
        thread.join(30)
    assert raised.value.signum == signal.SIGTERM
    assert outcome == [None]  # nothing raised in the thread


class _Stuck:
    """A start that waits until it is abandoned (a forkserver still importing), then returns
    what ``then`` gives; counts the calls of its ``abandon``."""

    def __init__(self, then=lambda: None, abandon_needed: int = 1) -> None:
        self.abandoned = threading.Event()
        self.then, self.abandon_needed, self.abandon_calls = then, abandon_needed, 0

    def __call__(self):
        assert self.abandoned.wait(60)
        return self.then()

    def abandon(self) -> None:
        self.abandon_calls += 1
        if self.abandon_calls >= self.abandon_needed:  # a start may miss the first call
            self.abandoned.set()


@pytest.mark.parametrize("needed", [1, 3])
def test_stop_workers_abandons_a_start_under_way_and_cancels_its_tasks(needed):
    start = _Stuck(abandon_needed=needed)
    pool = StartingPool(start, start.abandon)
    queued = [pool.submit(_where, tag) for tag in range(3)]
    begun = time.monotonic()
    stop_workers(pool)  # would wait the start's 60 s
    assert time.monotonic() - begun < 10
    assert start.abandon_calls == needed  # called again until the start returned
    assert pool.started and pool.pool is None
    assert all(future.cancelled() for future in queued)  # never run here
    with pytest.raises(concurrent.futures.CancelledError):
        queued[0].result(timeout=1)
    pool.shutdown(wait=True)


def test_a_pool_started_after_all_is_ended_at_once():
    gate = _Gate()
    gate.open.set()
    start = _Stuck(then=gate)
    pool = StartingPool(start, start.abandon)
    queued = pool.submit(_where, 1)
    pool.abandon_start()
    assert pool.pool is None and queued.cancelled()
    processes = list(gate.workers[0].values())
    assert processes and not any(process.is_alive() for process in processes)


def test_abandoning_a_finished_start_changes_nothing():
    gate = _Gate()
    gate.open.set()
    calls: list[int] = []
    pool = StartingPool(gate, lambda: calls.append(1))
    try:
        assert pool.pool is gate.pools[0]  # waits for the start
        assert pool.submit(_where, 1).result(timeout=120)[1] != os.getpid()
        pool.abandon_start()
        assert calls == [] and pool.pool is gate.pools[0]
        assert pool.submit(_where, 2).result(timeout=120)[0] == 2  # still working
    finally:
        pool.shutdown(wait=True)


def _logged(path: str, tag: int) -> tuple[int, int, int]:
    """:func:`_where`, and a line in the file at ``path`` for every run."""
    with open(path, "a", encoding="utf-8") as log:
        log.write(f"{tag} {os.getpid()}\n")
    return _where(tag)


def test_a_task_asked_for_while_the_workers_start_runs_here_and_the_rest_go_to_them(tmp_path):
    gate = _Gate()
    pool = StartingPool(gate)
    log = str(tmp_path / "runs.log")
    try:
        first, second, third = (pool.submit(_logged, log, tag) for tag in range(3))
        failing = pool.submit(_fail)
        tag, pid, _ = second.result(timeout=5)  # the start is still waiting at the gate
        assert (tag, pid) == (1, os.getpid()) and not pool.started
        with pytest.raises(ValueError, match="failed on purpose"):
            failing.result(timeout=5)  # its error, raised here as a worker's would be
        gate.open.set()
        assert pool.pool is gate.pools[0]
        results = [first.result(timeout=120), third.result(timeout=120)]
    finally:
        pool.shutdown(wait=True)
    assert [tag for tag, _, _ in results] == [0, 2]
    assert {pid for _, pid, _ in results} == set(gate.workers[0])
    runs = sorted(tuple(map(int, line.split())) for line in open(log, encoding="utf-8"))
    assert [tag for tag, _ in runs] == [0, 1, 2]  # each run once: the one run here was not
    assert dict(runs)[1] == os.getpid()  # handed to the worker as well
