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

Workers started with the ``forkserver`` method (:func:`start_forkserver`) are forked from a
server process that imported the modules they need once, instead of each importing them
(about 2.5 s of CPU a worker). The server is started with the handled signals blocked and
ignores SIGINT, so its children start as spawned ones do; it exits when the main process does
(it waits on a pipe only the main process holds), and its children then die with it
(:func:`worker_initializer`'s parent-death signal). The workers take the main process's
environment as it is when they start, not as it was when the server started.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import os
import signal
import sys
import threading
import time
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

__all__ = [
    "HANDLED_SIGNALS",
    "Interrupted",
    "REPORT_WORKER_MODULES",
    "critical_section",
    "handle_signals",
    "raise_if_interrupted",
    "start_forkserver",
    "stop_forkserver",
    "start_process_pool",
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
        self.deferred: int | None = None
        #: The signal whose Interrupted Python dropped (:func:`_dropped`): raised again by
        #: the next call, which ``again`` (the watcher thread) brings about.
        self.lost: int | None = None
        self.again: Callable[[int], None] | None = None
        #: How many calls of the hook (:func:`_dropped`) the main thread is inside: the
        #: watcher holds a signal asked for again until it is 0 (:meth:`_Watcher.signal_again`).
        self.in_hook = 0

    def __call__(self, signum: int, frame: Any) -> None:
        lost, self.lost = self.lost, None
        if lost is not None:
            signum = lost  # dropped where it was raised: raised again, here
        else:
            # Whether this is the first is decided before noting it: Python runs a handler
            # again inside a running one when a signal arrives meanwhile (the watcher's
            # forwarded copy of this very signal, a moment later). Counting after the append
            # let both calls see two signals and return, and the interrupt was lost.
            first = not self.received
            self.received.append(signum)
            if not first:
                return  # the clean-up of the first one is running; let it finish
        if _critical_depth:
            self.deferred = signum  # raised when the critical section ends
            return
        if _inside_the_hook(frame):
            self.drop(signum)  # raised there, it would be dropped for good
            return
        raise Interrupted(signum)

    def drop(self, signum: int) -> None:
        """Have ``signum``'s Interrupted raised again, by the next call."""
        self.lost = signum
        if self.again is not None:
            self.again(signum)


#: The handler installed by handle_signals (None outside it), and how many critical sections
#: are open: a signal whose Python handler runs inside one is raised when the last one ends.
_active: _Handler | None = None
_critical_depth = 0


@contextmanager
def handle_signals() -> Iterator[None]:
    """Raise :class:`Interrupted` on the first handled signal while the block runs.

    Only in the main thread (elsewhere Python cannot install handlers; nothing changes).
    The previous handlers are restored on leaving.

    A signal sent to the process may be delivered to any of its threads that does not block
    it (numpy's BLAS threads, a queue's feeder thread); Python then runs the handler only when
    the main thread next runs Python code — never, while it waits on a lock (a
    ``future.result()``). A watcher thread, woken through ``signal.set_wakeup_fd``, sends the
    first such signal on to the main thread itself (``pthread_kill``), which interrupts the
    wait.

    The handler may run inside Python code that C calls back, and Python drops an exception
    raised there, printing "Exception ignored": numba's compiler hands every module LLVM has
    compiled to such a callback (llvmlite's object cache), so a signal while the kernels
    compile was lost about one time in eight. The same holds in a finalizer (``__del__``).
    Such a dropped :class:`Interrupted` reaches ``sys.unraisablehook``, replaced here: it
    asks the watcher to signal the main thread again, whose handler raises it again, until it
    is raised where it propagates. The watcher sends it once the main thread has left the
    hook (a handler run inside the hook would ask again, each call inside the last).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    global _active
    handler = _Handler()
    _active = handler
    previous = {}
    for signum in HANDLED_SIGNALS:
        try:
            previous[signum] = signal.signal(signum, handler)
        except (OSError, ValueError):  # pragma: no cover - not settable here
            pass
    watcher = _Watcher(lambda: handler.in_hook > 0)
    if watcher.thread is not None:
        handler.again = watcher.signal_again
    previous_hook = sys.unraisablehook
    sys.unraisablehook = functools.partial(_dropped, handler, previous_hook)
    try:
        yield
    finally:
        sys.unraisablehook = previous_hook
        watcher.close()
        for signum, old in previous.items():
            signal.signal(signum, old)
        _active = None


def _dropped(handler: _Handler, previous: Callable[[Any], None], unraisable: Any) -> None:
    """``sys.unraisablehook`` inside :func:`handle_signals`: an :class:`Interrupted` that
    Python dropped is raised again (the watcher signals the main thread, whose handler raises
    it; not from here, where it would be dropped for good: the handler, run inside this hook,
    asks for it again instead); anything else goes to the previous hook, unless an interrupt
    is under way: then it is a finalizer of the work the interrupt cut short (llvmlite's, of
    a module numba was compiling), and the command's one line says what happened."""
    handler.in_hook += 1
    try:
        error = unraisable.exc_value
        if isinstance(error, Interrupted) and handler.again is not None:
            handler.drop(error.signum)
            return
        if handler.received:
            return
        previous(unraisable)
    finally:
        handler.in_hook -= 1


def _inside_the_hook(frame: Any) -> bool:
    while frame is not None:
        if frame.f_code is _dropped.__code__:
            return True
        frame = frame.f_back
    return False


class _Watcher:
    """Forwards the first handled signal to the main thread (:func:`handle_signals`), and
    any signal again when asked to (:meth:`signal_again`)."""

    #: Added to a signal number in the pipe: "send this one again", never a signal itself.
    AGAIN = 128
    #: How long a signal asked for again waits for the main thread to leave the hook, s.
    HOOK_WAIT = 2.0

    def __init__(self, in_hook: Callable[[], bool] = lambda: False) -> None:
        #: Whether the main thread is inside the hook: a signal sent again then would run
        #: the handler there, which asks for it again, and so on, each call inside the last
        #: (under load the watcher answered before the hook returned: the recursion ended
        #: in a RecursionError inside the hook, and the interrupt was lost).
        self.in_hook = in_hook
        self.previous_fd: int | None = None
        self.thread: threading.Thread | None = None
        self.read_fd, self.write_fd = os.pipe()
        os.set_blocking(self.write_fd, False)
        try:
            self.previous_fd = signal.set_wakeup_fd(self.write_fd, warn_on_full_buffer=False)
        except (ValueError, OSError):  # pragma: no cover - not the main thread, or no pipes
            self._close_pipe()
            return
        main = threading.main_thread().ident
        with critical_section():  # the watcher itself must never be the one signalled
            self.thread = threading.Thread(
                target=self._run, args=(main,), name="quadanalysis-signals", daemon=True
            )
            self.thread.start()

    def _run(self, main: int) -> None:
        forwarded = False
        while True:
            try:
                data = os.read(self.read_fd, 64)
            except OSError:
                return
            if not data:
                return  # closed
            for byte in data:
                again = byte >= self.AGAIN
                signum = byte - self.AGAIN if again else byte
                # A delivered signal once: the main thread's own delivery writes here too,
                # and the handler ignores every signal after the first.
                if signum in HANDLED_SIGNALS and (again or not forwarded):
                    forwarded = True
                    if again:
                        self._wait_for_the_hook()
                    try:
                        signal.pthread_kill(main, signum)
                    except (OSError, ProcessLookupError):
                        pass

    def _wait_for_the_hook(self) -> None:
        deadline = time.monotonic() + self.HOOK_WAIT
        while self.in_hook() and time.monotonic() < deadline:
            time.sleep(0.001)

    def signal_again(self, signum: int) -> None:
        """Have the watcher send ``signum`` to the main thread (from any thread)."""
        try:
            os.write(self.write_fd, bytes([self.AGAIN + int(signum)]))
        except OSError:  # pragma: no cover - the pipe full of unread signals
            pass

    def close(self) -> None:
        if self.previous_fd is not None:
            try:
                signal.set_wakeup_fd(self.previous_fd)
            except (ValueError, OSError):  # pragma: no cover
                pass
            self.previous_fd = None
        # The writing end first: the watcher reads end-of-file and returns (or has already
        # forwarded a signal, which the handler, still installed, then ignores).
        for name in ("write_fd", "read_fd"):
            fd = getattr(self, name)
            if name == "read_fd" and self.thread is not None:
                self.thread.join(timeout=1.0)
            if fd >= 0:
                try:
                    os.close(fd)
                except OSError:
                    pass
            setattr(self, name, -1)

    def _close_pipe(self) -> None:
        for fd in (self.write_fd, self.read_fd):
            try:
                os.close(fd)
            except OSError:
                pass
        self.write_fd = self.read_fd = -1


@contextmanager
def critical_section() -> Iterator[None]:
    """Hold the handled signals while the block runs; an :class:`Interrupted` for one that
    arrived meanwhile is raised when the block ends.

    Both levels are held: the signal mask (so that processes started inside inherit the
    signals blocked, see :func:`start_process_pool`) and the Python handler, which may run
    inside the block for a signal that arrived just before it.
    """
    global _critical_depth
    masked = hasattr(signal, "pthread_sigmask")
    old = signal.pthread_sigmask(signal.SIG_BLOCK, HANDLED_SIGNALS) if masked else None
    # The Python handler runs in the main thread only: another thread's section (a pool
    # starting in the background, quadanalysis.starting_pool) holds the mask alone, and the
    # main thread's clean-up waits for it instead.
    in_main = threading.current_thread() is threading.main_thread()
    _critical_depth += int(in_main)
    try:
        yield
    finally:
        _critical_depth -= int(in_main)
        if masked:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
        handler = _active
        if in_main and not _critical_depth and handler is not None and handler.deferred is not None:
            signum, handler.deferred = handler.deferred, None
            raise Interrupted(signum)


def raise_if_interrupted() -> None:
    """Raise :class:`Interrupted` if a handled signal arrived and the work still goes on.

    The handler's exception is raised wherever the main thread is, and Python drops one
    raised inside a finalizer (``__del__``, a weakref callback; it prints "Exception ignored"
    and goes on), after which the handler ignores every later signal as the clean-up's. Called
    where the work reaches a point of no return (a report replacing the previous one,
    :mod:`quadanalysis.publish`; the command's end, :func:`quadanalysis.cli.main`), so that such
    a lost interrupt still ends the command there. Not inside a critical section of the main
    thread, whose end raises a deferred signal itself.
    """
    handler = _active
    if handler is None or not handler.received or _critical_depth:
        return
    if threading.current_thread() is threading.main_thread():
        raise Interrupted(handler.received[0])


_PR_SET_PDEATHSIG = 1


def worker_initializer(prepare: Callable[[], None] | None = None) -> None:
    """Run in each worker process when it starts (``ProcessPoolExecutor(initializer=...)``).

    Ignores SIGINT (the main process ends the workers), asks the kernel to kill the worker if
    the main process dies (Linux), and silences warnings, which the command line never shows
    from workers (they would interleave with its one-line messages). Then calls ``prepare``
    (a module-level function), if given.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):  # pragma: no cover - no prctl
            pass
    warnings.simplefilter("ignore")
    if hasattr(signal, "pthread_sigmask"):
        # started inside critical_section(): the mask was inherited; SIGINT is ignored now
        signal.pthread_sigmask(signal.SIG_UNBLOCK, HANDLED_SIGNALS)
    if prepare is not None:
        prepare()


#: The modules the report's workers run (:func:`quadanalysis.report.collect`): what the server
#: they are forked from imports. python-control is imported where it is used (the stability
#: evidence and its figures, on the workers), so that the main process never loads it; the
#: hover kernels are loaded there too (:mod:`quadanalysis.compiled.preload`).
REPORT_WORKER_MODULES: tuple[str, ...] = (
    "quadanalysis.report",
    "quadanalysis.sensitivity",
    "numba",
    "control",
    "quadanalysis.compiled.preload",
)


def _forked_worker_initializer(
    environment: dict[str, str], prepare: Callable[[], None] | None = None
) -> None:
    """:func:`worker_initializer` for a worker forked from the server: the main process's
    environment of now (the server has the one of its own start), and ``spawn`` as the
    default start method, as in a spawned worker. (With a method named "fork…", numba's
    parallel backend takes a multiprocessing lock, which the resource tracker reports as
    leaked, on the command's stderr, when stop_workers ends the worker.)"""
    import multiprocessing

    if dict(os.environ) != environment:
        os.environ.clear()
        os.environ.update(environment)
    multiprocessing.set_start_method("spawn", force=True)
    worker_initializer(prepare)


def start_forkserver(preload: tuple[str, ...] = ()) -> bool:
    """Start the ``forkserver`` server now (if it is not running), importing ``preload``.

    It returns at once; the server imports the modules meanwhile, and a worker started later
    (:func:`start_process_pool` with ``method="forkserver"``) is forked from it as soon as it
    is ready. Started with the handled signals blocked (:func:`critical_section`), which the
    server and so its children inherit. False if the method is not available here.
    """
    import multiprocessing

    try:
        with critical_section():
            context = multiprocessing.get_context("forkserver")
            context.set_forkserver_preload(list(preload))
            from multiprocessing import forkserver

            forkserver.ensure_running()
    except (OSError, RuntimeError, ValueError, ImportError):
        return False
    return True


def stop_forkserver() -> None:
    """Stop the ``forkserver`` server if this process started one, and reap it: when the
    workers forked from it have exited, their CPU time is then counted with this process's
    children (``RUSAGE_CHILDREN``). Otherwise it would exit only after this process, unseen.
    """
    try:
        from multiprocessing import forkserver

        server = forkserver._forkserver
        pid = getattr(server, "_forkserver_pid", None)
        if pid is not None:
            # Ended, not asked to exit: its exit would finalise everything it imported for
            # the workers (about 0.4 s after a report) for nothing. Its workers are gone by
            # now, and reaped by it (a worker's join returns once the server has sent on the
            # status it reaped), so their CPU time still reaches this process's children.
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass
            server._stop()
    except (ImportError, AttributeError, OSError, ChildProcessError):
        pass


def start_process_pool(
    max_workers: int,
    method: str = "spawn",
    preload: tuple[str, ...] = (),
    prepare: Callable[[], None] | None = None,
) -> Any:
    """A ``ProcessPoolExecutor`` of ``max_workers`` workers (start ``method``), all started now.

    The workers are started with the handled signals blocked (:func:`critical_section`):
    an interrupt can then not fall between starting a worker and registering it (which
    would leave a worker the clean-up does not know, printing a traceback as it dies), and
    a Ctrl-C cannot reach a worker before :func:`worker_initializer` has made it ignore
    SIGINT. With ``method="forkserver"``, ``preload`` are the modules the server imports
    (:func:`start_forkserver`; unused if it is already running). ``prepare`` (a module-level
    function) runs in each worker as it starts, after :func:`worker_initializer`'s settings:
    in the worker, beside the main process, not in the server, whose preloading the first
    worker (and so the main process's first wait for one) waits for.
    """
    import concurrent.futures
    import multiprocessing

    pool = None
    try:
        with critical_section():
            context = multiprocessing.get_context(method)
            initializer: Any = worker_initializer
            initargs: tuple[Any, ...] = (prepare,)
            if method == "forkserver":
                start_forkserver(preload)
                initializer = _forked_worker_initializer
                initargs = (dict(os.environ), prepare)
            pool = concurrent.futures.ProcessPoolExecutor(
                max_workers=max_workers,
                mp_context=context,
                initializer=initializer,
                initargs=initargs,
            )
            launch = getattr(pool, "_launch_processes", None)
            manage = getattr(pool, "_start_executor_manager_thread", None)
            if launch is not None and manage is not None:
                launch()
                # the thread that also tells the workers to exit on shutdown(), even if no
                # task is ever submitted (they would otherwise wait for one at exit)
                manage()
    except BaseException:  # a signal held during the start is delivered on unblocking
        if pool is not None:
            stop_workers(pool)
        raise
    return pool


def _end_the_results_pipe(pool: Any) -> None:
    """Close this process's copy of the writing end of ``pool``'s results pipe, its workers
    ended.

    A worker ended while it wrote a result leaves the pool's manager thread reading the rest
    of that message for ever: the workers' ends are closed, but this process keeps a writing
    end of its own (it never writes there), so the read sees no end of file. The thread is
    not a daemon, and the interpreter's exit joins it: the command printed its line and then
    hung (the report's SIGTERM test, about one fresh-clone suite in four). With this end
    closed, the read ends, the thread finds the pool broken and returns.
    """
    writer = getattr(getattr(pool, "_result_queue", None), "_writer", None)
    if writer is None:
        return
    try:
        writer.close()
    except OSError:  # pragma: no cover - already closed
        pass


def stop_workers(pool: Any, timeout: float = 2.0) -> None:
    """End the worker processes of a ``ProcessPoolExecutor`` now (SIGTERM, then SIGKILL).

    ``shutdown(cancel_futures=True)`` alone waits for the running tasks (a robustness
    campaign takes seconds); on an interrupt the workers are ended instead. A pool whose
    workers are still starting (:class:`~quadanalysis.starting_pool.StartingPool`) has its start
    abandoned first (``abandon_start``), not waited for.
    """
    abandon = getattr(pool, "abandon_start", None)
    if abandon is not None:
        abandon()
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
    if processes:
        _end_the_results_pipe(pool)
    try:
        pool.shutdown(wait=False, cancel_futures=True)
    except Exception:  # pragma: no cover - a broken pool is being discarded anyway
        pass
