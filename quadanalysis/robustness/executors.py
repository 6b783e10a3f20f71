"""Where a campaign's tasks run: this process, local worker processes, or Dask distributed.

Every executor runs the same pure, picklable task functions (a chunk of draws, a fixed part)
and yields each task's outcome as it finishes, in any order; the campaign puts the outcomes
back in draw order, so the result is the same on every executor. A task that raises is yielded
as a :class:`TaskFailure` (its error in one line) and the other tasks go on.

=======================  ======================================================================
executor                 cost
=======================  ======================================================================
:class:`InProcess`       none beyond the work; one core
:class:`LocalProcesses`  ``workers`` processes (spawned: 1-2 s each to start and import the
                         package); the settings (a few KB) pickled per task, the reduced
                         columns (about 100 bytes a draw and controller) sent back
:class:`Dask`            a Dask distributed scheduler, an existing one (``tcp://host:8786``, every
                         worker with this package installed) or a ``LocalCluster`` bound to
                         127.0.0.1; a few ms of scheduling per task on top of the process costs
=======================  ======================================================================

Dask is the optional extra ``distributed`` (``pip install "quadanalysis[distributed]"``);
without it, asking for a scheduler raises :class:`ExecutorError` naming the extra.
"""

from __future__ import annotations

import logging
import os
import traceback
import warnings
from collections.abc import Callable, Hashable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

__all__ = [
    "DASK_EXTRA",
    "Dask",
    "ExecutorError",
    "InProcess",
    "LocalProcesses",
    "Task",
    "TaskFailure",
    "available_cores",
    "dask_available",
    "make_executor",
]

#: How to install Dask for ``--scheduler`` / ``[robustness] scheduler``.
DASK_EXTRA = 'the optional extra "distributed": pip install "quadanalysis[distributed]"'


class ExecutorError(ValueError):
    """An executor that cannot be had (bad choice, Dask missing, scheduler unreachable)."""


@dataclass(frozen=True)
class Task:
    """``function(*args)`` under ``key`` (what :meth:`run` yields the outcome with)."""

    key: Hashable
    function: Callable[..., Any]
    args: tuple[Any, ...]


@dataclass(frozen=True)
class TaskFailure:
    """A task that raised: its error as one line (type, message, where)."""

    error: str


def _error_line(error: BaseException) -> str:
    frames = traceback.extract_tb(error.__traceback__)
    where = f" (at {Path(frames[-1].filename).name}:{frames[-1].lineno})" if frames else ""
    message = " ".join(str(error).split())
    return f"{type(error).__name__}: {message}{where}"


def available_cores() -> int:
    """Cores this process may run on (the affinity mask where the system has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - platforms without affinity masks
        return max(1, os.cpu_count() or 1)


class _Executor:
    """Shared interface: a context manager with :meth:`run` and :meth:`describe`."""

    kind = ""
    workers = 1

    def __enter__(self) -> _Executor:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        """Release processes or connections."""

    def describe(self) -> dict[str, Any]:
        """``kind``, ``workers`` and ``scheduler`` (for the campaign's timings)."""
        return {"kind": self.kind, "workers": self.workers, "scheduler": None}

    def run(self, tasks: Sequence[Task]) -> Iterator[tuple[Hashable, Any]]:
        """Each task's key and its result (or :class:`TaskFailure`), as tasks finish."""
        raise NotImplementedError


class InProcess(_Executor):
    """Runs the tasks one after another in this process."""

    kind = "in-process"

    def run(self, tasks: Sequence[Task]) -> Iterator[tuple[Hashable, Any]]:
        for task in tasks:
            try:
                outcome = task.function(*task.args)
            except Exception as error:  # reported with its draws; the other tasks go on
                outcome = TaskFailure(_error_line(error))
            yield task.key, outcome


def _window(workers: int) -> int:
    """Tasks in flight at once: enough to keep every worker busy, few enough that the queue
    holds no more than a few tasks' arguments."""
    return max(2, 3 * workers)


class LocalProcesses(_Executor):
    """``workers`` local processes (``spawn`` start method: a clean interpreter each, the same
    on every platform, safe with threads in the parent).

    Parameters
    ----------
    workers : int
        ≥ 1.
    """

    kind = "processes"

    def __init__(self, workers: int) -> None:
        if not (isinstance(workers, int) and workers >= 1):
            raise ExecutorError(f"workers={workers!r} is invalid: must be an integer >= 1")
        self.workers = workers
        self._pool = ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"))

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)

    def run(self, tasks: Sequence[Task]) -> Iterator[tuple[Hashable, Any]]:
        pending = list(tasks)[::-1]
        running: dict[Future, Hashable] = {}
        while pending or running:
            while pending and len(running) < _window(self.workers):
                task = pending.pop()
                try:
                    running[self._pool.submit(task.function, *task.args)] = task.key
                except BrokenProcessPool as error:
                    yield task.key, TaskFailure(f"worker processes died: {_error_line(error)}")
            if not running:
                continue
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in done:
                key = running.pop(future)
                error = future.exception()
                yield key, (future.result() if error is None else TaskFailure(_error_line(error)))


def dask_available() -> bool:
    """Whether Dask distributed can be imported."""
    try:
        import distributed  # noqa: F401
    except ImportError:
        return False
    return True


class Dask(_Executor):
    """A Dask distributed scheduler: an existing one at ``address``, or ``"local"`` for a
    ``LocalCluster`` of ``workers`` single-threaded worker processes bound to 127.0.0.1
    (no dashboard).

    Parameters
    ----------
    address : str
        ``"local"`` or ``tcp://host[:port]``.
    workers : int, optional
        Worker processes of the local cluster (default: the cores); ignored for an existing
        scheduler, whose workers are what they are.
    flag : str
        How the scheduler was asked for, for messages.

    Raises
    ------
    ExecutorError
        Dask is not installed, or the scheduler cannot be reached.
    """

    kind = "dask"

    def __init__(self, address: str, workers: int | None = None, flag: str = "--scheduler"):
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise ExecutorError(f"{flag}={address} needs Dask: install {DASK_EXTRA}") from None
        self.address = address
        self._cluster = None
        try:
            if address == "local":
                n = workers if workers is not None else available_cores()
                with warnings.catch_warnings():
                    # the scheduler's HTTP endpoint (on the loopback host too) takes another
                    # port when 8787 is taken, and says so
                    warnings.filterwarnings("ignore", message="Port .* is already in use")
                    self._cluster = LocalCluster(
                        n_workers=n,
                        threads_per_worker=1,
                        processes=True,
                        host="127.0.0.1",
                        dashboard_address=None,
                        silence_logs=logging.ERROR,
                    )
                self._client = Client(self._cluster)
            else:
                self._client = Client(address, timeout="20s")
        except OSError as error:
            self.close()
            raise ExecutorError(
                f"{flag}={address} cannot be reached: {' '.join(str(error).split())}"
            ) from None
        info = self._client.scheduler_info()
        self.workers = max(1, len(info.get("workers", {})))
        self.scheduler = info.get("address", address)

    def describe(self) -> dict[str, Any]:
        return {"kind": self.kind, "workers": self.workers, "scheduler": self.address}

    def close(self) -> None:
        client = getattr(self, "_client", None)
        if client is not None:
            client.close()
        if self._cluster is not None:
            self._cluster.close()

    def run(self, tasks: Sequence[Task]) -> Iterator[tuple[Hashable, Any]]:
        from distributed import as_completed

        pending = list(tasks)[::-1]
        keys: dict[str, Hashable] = {}
        flow = as_completed()
        in_flight = 0

        def submit() -> None:
            nonlocal in_flight
            task = pending.pop()
            future = self._client.submit(task.function, *task.args, pure=False)
            keys[future.key] = task.key
            flow.add(future)
            in_flight += 1

        while pending and in_flight < _window(self.workers):
            submit()
        for future in flow:
            in_flight -= 1
            key = keys.pop(future.key)
            if future.status == "error":
                outcome: Any = TaskFailure(_error_line(future.exception()))
            else:
                outcome = future.result()
            future.release()
            if pending:
                submit()
            yield key, outcome


def make_executor(
    samples: int,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    workers_flag: str = "--workers",
    scheduler_flag: str = "--scheduler",
) -> _Executor:
    """The executor for a campaign of ``samples`` draws.

    ``scheduler`` given: :class:`Dask` (``workers`` sizes a local cluster). Else ``workers``:
    1 runs in this process, more in as many local processes; None ("auto") runs campaigns of
    up to :data:`~quadanalysis.settings.robustness.AUTO_IN_PROCESS_SAMPLES` draws in this
    process and larger ones on one process per core.
    """
    from quadanalysis.settings.robustness import AUTO_IN_PROCESS_SAMPLES, check_scheduler

    if workers is not None and not (
        isinstance(workers, int) and not isinstance(workers, bool) and workers >= 1
    ):
        raise ExecutorError(f"{workers_flag}={workers!r} is invalid: must be an integer >= 1")
    if scheduler is not None:
        reason = check_scheduler(scheduler)
        if reason is not None:
            raise ExecutorError(f"{scheduler_flag}={scheduler!r} is invalid: {reason}")
        if scheduler != "local" and workers is not None and workers_flag.startswith("--"):
            raise ExecutorError(
                f"{workers_flag}={workers} does not apply to {scheduler_flag}={scheduler}: an "
                "existing scheduler has the workers it has (give --workers with --scheduler "
                "local, or neither)"
            )
        return Dask(scheduler, None if scheduler != "local" else workers, flag=scheduler_flag)
    if workers is None:
        cores = available_cores()
        workers = 1 if samples <= AUTO_IN_PROCESS_SAMPLES or cores == 1 else cores
    return InProcess() if workers == 1 else LocalProcesses(workers)
