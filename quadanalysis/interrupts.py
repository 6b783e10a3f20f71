"""Signals and worker processes: what the command line does on SIGINT, SIGTERM and SIGHUP.

:func:`handle_signals` (used by :func:`quadanalysis.cli.main`) turns the first SIGINT, SIGTERM
or SIGHUP into an :class:`Interrupted` exception raised wherever the main thread is, so that
every ``finally`` block runs: worker processes are ended (:func:`stop_workers`), the staging
directory of a report is removed, and the output directory stays the complete old or the
complete new report (:mod:`quadanalysis.publish`). Signals that arrive while that clean-up
runs are noted and do not interrupt it. The command then exits with status 128 + the signal
number (130 for SIGINT, 143 for SIGTERM, 129 for SIGHUP) after one line on stderr.

Worker processes (:func:`worker_initializer`) ignore SIGINT — a Ctrl-C reaches the whole
process group, and the main process ends them itself — and, on Linux, are killed by the kernel
if the main process dies without a chance to clean up (SIGKILL), so none outlives it.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import signal
import sys
import threading
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

__all__ = [
    "HANDLED_SIGNALS",
    "Interrupted",
    "critical_section",
    "handle_signals",
    "stop_workers",
    "worker_initializer",
]

#: The signals turned into :class:`Interrupted`.
HANDLED_SIGNALS: tuple[signal.Signals, ...] = tuple(
    getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name)
)


class Interrupted(KeyboardInterrupt):
    """A handled signal arrived (a KeyboardInterrupt, so ``except Exception`` lets it pass).

    Attributes
    ----------
    signum : int
    exit_status : int
        128 + ``signum``.
    """

    def __init__(self, signum: int) -> None:
        self.signum = int(signum)
        self.exit_status = 128 + self.signum
        super().__init__(signal.Signals(signum).name)

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name


class _Handler:
    def __init__(self) -> None:
        self.received: list[int] = []

    def __call__(self, signum: int, frame: Any) -> None:
        self.received.append(signum)
        if len(self.received) == 1:
            raise Interrupted(signum)
        # later signals: the clean-up of the first one is running; let it finish


@contextmanager
def handle_signals() -> Iterator[None]:
    """Raise :class:`Interrupted` on the first handled signal while the block runs.

    Only in the main thread (elsewhere Python cannot install handlers; nothing changes).
    The previous handlers are restored on leaving.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    handler = _Handler()
    previous = {}
    for signum in HANDLED_SIGNALS:
        try:
            previous[signum] = signal.signal(signum, handler)
        except (OSError, ValueError):  # pragma: no cover - not settable here
            pass
    try:
        yield
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old)


@contextmanager
def critical_section() -> Iterator[None]:
    """Block the handled signals while the block runs (they are delivered after it)."""
    if not hasattr(signal, "pthread_sigmask"):  # pragma: no cover - not POSIX
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, HANDLED_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


_PR_SET_PDEATHSIG = 1


def worker_initializer() -> None:
    """Run in each worker process when it starts (``ProcessPoolExecutor(initializer=...)``).

    Ignores SIGINT (the main process ends the workers), asks the kernel to kill the worker if
    the main process dies (Linux), and silences warnings, which the command line never shows
    from workers (they would interleave with its one-line messages).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):  # pragma: no cover - no prctl
            pass
    warnings.simplefilter("ignore")


def stop_workers(pool: Any, timeout: float = 2.0) -> None:
    """End the worker processes of a ``ProcessPoolExecutor`` now (SIGTERM, then SIGKILL).

    ``shutdown(cancel_futures=True)`` alone waits for the running tasks (a robustness
    campaign takes seconds); on an interrupt the workers are ended instead.
    """
    processes = list(getattr(pool, "_processes", {}).values())
    for process in processes:
        try:
            process.terminate()
        except (OSError, ValueError, AttributeError):
            pass
    for process in processes:
        try:
            process.join(timeout)
            if process.is_alive():
                process.kill()
                process.join(timeout)
        except (OSError, ValueError, AttributeError, AssertionError):
            pass
    try:
        pool.shutdown(wait=False, cancel_futures=True)
    except Exception:  # pragma: no cover - a broken pool is being discarded anyway
        pass
