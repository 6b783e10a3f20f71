"""A process pool that starts behind its caller: tasks submitted while its workers start are
queued and handed to them, in order, once they are up.

Starting the report's workers waits for the ``forkserver`` server to import what they run
(:func:`quadanalysis.interrupts.start_forkserver`), a second or two after the command starts.
The main process has work of its own meanwhile (the provenance, the open-loop runs, the
scenario runs), so it starts the pool here, in a thread, and goes on.

Should no worker process start (the start function returns None or raises), the pool runs
its tasks in the calling process instead, as a report without workers does: one queued
meanwhile when its result is asked for, one submitted later at once. A task whose result is
asked for while the workers are still starting runs in the calling process too, at once: the
caller would otherwise wait for the start and then for a worker (the report asks for its
stability evidence about a second before its workers are up). The results are the same
either way; only where they are computed differs.

A start still under way when the caller gives up (an interrupt: :meth:`StartingPool.abandon_start`,
which :func:`~quadanalysis.interrupts.stop_workers` calls) is cut short by the pool's
``abandon`` function: the report's ends the forkserver server, which on a first run with an
empty kernel cache compiles for some 25 s before its first worker could be forked. The tasks
queued then are cancelled, never run here.
"""

from __future__ import annotations

import concurrent.futures
import threading
from collections.abc import Callable
from typing import Any

from quadanalysis.interrupts import critical_section, stop_workers

__all__ = ["StartingPool"]

_Task = tuple["_QueuedFuture", Callable[..., Any], tuple, dict]


class _QueuedFuture(concurrent.futures.Future):
    """The future of a task submitted before the pool was up: settled from the worker's, or
    computed in the asking thread if no worker started."""

    def __init__(self, owner: StartingPool) -> None:
        super().__init__()
        self._owner = owner

    def result(self, timeout: float | None = None) -> Any:
        self._owner._run_here_if_no_workers(self)
        return super().result(timeout)

    def exception(self, timeout: float | None = None) -> BaseException | None:
        self._owner._run_here_if_no_workers(self)
        return super().exception(timeout)


def _settle(target: concurrent.futures.Future, source: concurrent.futures.Future) -> None:
    """Give ``target`` the outcome of ``source`` (a worker's future)."""
    if source.cancelled():
        target.cancel()
        return
    if not target.set_running_or_notify_cancel():
        return
    error = source.exception()
    if error is not None:
        target.set_exception(error)
    else:
        target.set_result(source.result())


def _run(target: concurrent.futures.Future, fn: Callable[..., Any], args: tuple, kwargs: dict):
    if not target.set_running_or_notify_cancel():
        return
    try:
        result = fn(*args, **kwargs)
    except BaseException as error:  # the caller sees it from result(), as from a worker
        target.set_exception(error)
    else:
        target.set_result(result)


class StartingPool(concurrent.futures.Executor):
    """An executor whose pool ``start()`` builds in a background thread.

    Parameters
    ----------
    start : callable
        Returns the executor to hand the tasks to (a ``ProcessPoolExecutor`` with its workers
        started), or None if none can be started.
    abandon : callable, optional
        Called (from the thread that gives up, possibly more than once) to make a ``start``
        still running return soon, with or without a pool: :meth:`abandon_start`.

    Notes
    -----
    The thread starts with the handled signals blocked (:func:`critical_section`): a signal
    goes to the main thread, whose clean-up (:func:`quadanalysis.interrupts.stop_workers`)
    waits for the start to finish and then ends the workers, so none is left unknown.
    """

    def __init__(
        self,
        start: Callable[[], concurrent.futures.Executor | None],
        abandon: Callable[[], None] | None = None,
    ) -> None:
        self._lock = threading.Lock()
        self._abandon = abandon
        self._abandoned = False
        self._started = threading.Event()
        self._queued: list[_Task] = []
        self._pool: concurrent.futures.Executor | None = None
        #: Tasks queued before it was known that no worker started, run when asked for.
        self._here: dict[int, _Task] = {}
        self._shutdown: tuple[bool, bool] | None = None
        with critical_section():  # the thread inherits the signals blocked
            self._thread = threading.Thread(
                target=self._start, args=(start,), name="quadanalysis-pool-start", daemon=True
            )
            self._thread.start()

    def _start(self, start: Callable[[], concurrent.futures.Executor | None]) -> None:
        try:
            pool = start()
        except BaseException:  # no workers: the tasks run in the calling process
            pool = None
        with self._lock:
            abandoned = self._abandoned
        if abandoned and pool is not None:
            stop_workers(pool)  # started after all: nobody wants them any more
            pool = None
        with self._lock:
            self._pool = pool
            queued, self._queued = self._queued, []
            for task in queued:
                if abandoned:
                    task[0].cancel()
                elif pool is not None:
                    self._hand_over(pool, *task)
                else:
                    self._here[id(task[0])] = task
            self._started.set()
            requested, self._shutdown = self._shutdown, None
        if requested is not None and pool is not None:
            pool.shutdown(wait=False, cancel_futures=requested[1])

    @staticmethod
    def _hand_over(
        pool: concurrent.futures.Executor,
        target: concurrent.futures.Future,
        fn: Callable[..., Any],
        args: tuple,
        kwargs: dict,
    ) -> None:
        if target.cancelled():
            return
        try:
            source = pool.submit(fn, *args, **kwargs)
        except Exception as error:  # a pool that takes no more (shut down, broken)
            if target.set_running_or_notify_cancel():
                target.set_exception(error)
            return
        source.add_done_callback(lambda done: _settle(target, done))

    def _run_here_if_no_workers(self, target: concurrent.futures.Future) -> None:
        """Before ``target``'s result is waited for: run its task here if no worker will, or
        if none has it yet (the start still under way): the caller would only wait, for the
        start and then for a worker to compute what it can compute itself meanwhile."""
        with self._lock:
            task = None
            if not self._started.is_set():
                for index, queued in enumerate(self._queued):
                    if queued[0] is target:
                        task = self._queued.pop(index)
                        break
        if task is None:
            self._started.wait()
            with self._lock:
                task = self._here.pop(id(target), None)
        if task is not None:
            _run(*task)

    def abandon_start(self, poll: float = 0.1) -> None:
        """Give up a start still under way and wait for its thread to end.

        Calls ``abandon`` until the start has returned (a start may pass the point where
        ``abandon`` acts just after it acted, e.g. start the server it has just ended; so it is
        called again every ``poll`` seconds). A pool it still returns is ended at once; the
        tasks queued meanwhile are cancelled. Nothing happens once the start has finished.
        """
        with self._lock:
            if self._started.is_set():
                return
            self._abandoned = True
        while not self._started.is_set():
            if self._abandon is not None:
                self._abandon()
            self._started.wait(poll)
        self._thread.join()

    @property
    def started(self) -> bool:
        """The start has finished (with workers or without)."""
        return self._started.is_set()

    @property
    def pool(self) -> concurrent.futures.Executor | None:
        """The executor the tasks go to, once started (None: they run in this process)."""
        self._started.wait()
        return self._pool

    @property
    def _processes(self) -> dict:
        # what quadanalysis.interrupts.stop_workers ends: every worker, once they all started
        pool = self.pool
        return dict(getattr(pool, "_processes", None) or {})

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Any:
        with self._lock:
            if not self._started.is_set():
                target = _QueuedFuture(self)
                self._queued.append((target, fn, args, kwargs))
                return target
            pool = self._pool
        if pool is not None:
            return pool.submit(fn, *args, **kwargs)
        target = concurrent.futures.Future()
        _run(target, fn, args, kwargs)
        return target

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        with self._lock:
            if not self._started.is_set() and not wait:
                # applied by the starting thread once the queued tasks are handed over
                self._shutdown = (wait, cancel_futures)
                if cancel_futures:
                    for target, *_ in self._queued:
                        target.cancel()
                return
        self._thread.join()
        with self._lock:
            pool = self._pool
            if cancel_futures:
                for target, *_ in self._here.values():
                    target.cancel()
                self._here.clear()
        if pool is not None:
            pool.shutdown(wait=wait, cancel_futures=cancel_futures)
