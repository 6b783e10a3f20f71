"""quadanalysis.interrupts: the signal handler raises exactly once, also when Python runs it
again inside itself (a second signal, or the watcher's forwarded copy of the first, arriving
while the first handler runs); later signals are noted and do not interrupt the clean-up.
(The commands' behaviour on real signals is in test_faults.py.)"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys
import time

import pytest

from quadanalysis.interrupts import (
    Interrupted,
    _Handler,
    critical_section,
    handle_signals,
    raise_if_interrupted,
)


class _NestedOnAppend(list):
    """``received`` of a handler that a second signal enters right after its note: Python
    runs pending handlers after a call returns, the append included."""

    def __init__(self, handler: _Handler, signum: int) -> None:
        super().__init__()
        self.handler, self.signum, self.calls = handler, signum, []

    def append(self, value: int) -> None:
        super().append(value)
        if len(self) == 1:
            try:
                self.handler(self.signum, None)
            except Interrupted as error:
                self.calls.append(error)
                raise
            self.calls.append(None)


class _NestedOnCheck(list):
    """``received`` of a handler that a second signal enters while it looks whether it is
    the first (before its own note)."""

    def __init__(self, handler: _Handler, signum: int) -> None:
        super().__init__()
        self.handler, self.signum, self.entered = handler, signum, False

    def __len__(self) -> int:
        if not self.entered:
            self.entered = True
            self.handler(self.signum, None)
        return super().__len__()


@pytest.mark.parametrize("second", [signal.SIGTERM, signal.SIGINT])
def test_a_second_signal_right_after_the_first_is_noted_the_first_still_raises(second):
    handler = _Handler()
    handler.received = _NestedOnAppend(handler, second)
    with pytest.raises(Interrupted) as raised:
        handler(signal.SIGTERM, None)
    assert raised.value.signum == signal.SIGTERM  # the first one's, raised once
    assert handler.received.calls == [None]  # the nested call returned quietly
    assert list(handler.received) == [signal.SIGTERM, second]


def test_a_second_signal_before_the_first_is_noted_raises_once():
    handler = _Handler()
    handler.received = _NestedOnCheck(handler, signal.SIGINT)
    with pytest.raises(Interrupted) as raised:
        handler(signal.SIGTERM, None)
    # the nested call came first in the list and raised; the exception leaves the outer call
    assert raised.value.signum == signal.SIGINT
    assert list(handler.received) == [signal.SIGINT]


def test_signals_after_the_first_never_raise():
    handler = _Handler()
    with pytest.raises(Interrupted):
        handler(signal.SIGINT, None)
    for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        handler(signum, None)  # the clean-up of the first is running
    assert handler.received == [signal.SIGINT, signal.SIGINT, signal.SIGTERM, signal.SIGHUP]


def test_in_a_critical_section_the_first_signal_is_deferred_then_raised(monkeypatch):
    import quadanalysis.interrupts as interrupts

    handler = _Handler()
    monkeypatch.setattr(interrupts, "_active", handler)
    with pytest.raises(Interrupted) as raised:
        with critical_section():
            handler(signal.SIGHUP, None)  # noted, not raised inside the section
            handler(signal.SIGTERM, None)
            assert handler.deferred == signal.SIGHUP
    assert raised.value.signum == signal.SIGHUP and raised.value.exit_status == 129
    assert handler.deferred is None


class _SignalledInFinalizer:
    """Collected while a signal arrives: Python drops the handler's exception raised inside
    ``__del__`` (printing "Exception ignored") and goes on."""

    def __init__(self, signum: int) -> None:
        self.signum = signum

    def __del__(self) -> None:
        os.kill(os.getpid(), self.signum)
        _spin(0.05)  # the handler runs here, between two instructions


def _spin(seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        pass


def _signal_in_a_finalizer(signum: int) -> None:
    _SignalledInFinalizer(signum)  # collected at once


def _signal_in_a_ctypes_callback(signum: int) -> None:
    """Sort with libc's qsort and a Python comparison, as numba's compiler hands LLVM's
    objects to Python through a ctypes callback: the signal arrives in the first call."""
    libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    compare_type = ctypes.CFUNCTYPE(
        ctypes.c_int, ctypes.POINTER(ctypes.c_int), ctypes.POINTER(ctypes.c_int)
    )
    calls = []

    def compare(a, b):
        if not calls:
            os.kill(os.getpid(), signum)
        calls.append(1)
        _spin(0.002)
        return a[0] - b[0]

    values = (ctypes.c_int * 64)(*range(64, 0, -1))
    libc.qsort(values, len(values), ctypes.sizeof(ctypes.c_int), compare_type(compare))


@pytest.fixture
def dropped(monkeypatch) -> list[type]:
    """The exceptions Python drops and leaves to the hook of before (sys.unraisablehook),
    collected instead of printed."""
    kinds: list[type] = []
    monkeypatch.setattr(sys, "unraisablehook", lambda info: kinds.append(info.exc_type))
    return kinds


@pytest.mark.parametrize("where", [_signal_in_a_finalizer, _signal_in_a_ctypes_callback])
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_an_interrupt_python_drops_is_raised_again_at_once(dropped, where, signum):
    with handle_signals():
        with pytest.raises(Interrupted) as raised:
            where(signum)
            _spin(5.0)  # interrupted long before
        left = time.monotonic()
    assert raised.value.signum == signum
    assert dropped == []  # not printed either
    assert time.monotonic() - left < 1.0


@pytest.mark.parametrize("where", [_signal_in_a_finalizer, _signal_in_a_ctypes_callback])
def test_a_signal_asked_for_again_waits_until_the_hook_has_returned(dropped, where, monkeypatch):
    """Under load the watcher sent the signal again while the main thread was still inside
    the hook: the handler ran there, asked for it again, and so on, each call inside the last,
    until a RecursionError inside the hook lost the interrupt (seen once in make test). Here
    the main thread is slow to leave the hook after each request, as under load."""
    from quadanalysis import interrupts

    ask = interrupts._Watcher.signal_again
    handler_code = interrupts._Handler.__call__.__code__
    nesting = []  # handler calls on the stack at each request

    def slow_to_return(self, signum):
        frame, depth = sys._getframe(), 0
        while frame is not None:
            depth += frame.f_code is handler_code
            frame = frame.f_back
        nesting.append(depth)
        ask(self, signum)
        _spin(0.01)  # long enough for the watcher to answer before the hook returns

    monkeypatch.setattr(interrupts._Watcher, "signal_again", slow_to_return)
    with handle_signals():
        with pytest.raises(Interrupted) as raised:
            where(signal.SIGTERM)
            _spin(5.0)
    assert raised.value.signum == signal.SIGTERM
    assert dropped == []
    # asked again from the hook, or from a handler run inside it: never one inside another
    assert nesting and max(nesting) <= 1


def test_other_dropped_exceptions_go_to_the_hook_of_before(dropped):
    class Failing:
        def __del__(self):
            raise ValueError("in a finalizer")

    with handle_signals():
        Failing()
    assert dropped == [ValueError]
    assert sys.unraisablehook is not None and dropped is not None


def test_once_interrupted_the_finalizers_of_the_work_cut_short_stay_quiet(dropped):
    class Failing:
        def __del__(self):
            raise ValueError("left half-built by the interrupt")

    with handle_signals():
        with pytest.raises(Interrupted):
            os.kill(os.getpid(), signal.SIGTERM)
            _spin(5.0)
        Failing()  # collected during the clean-up
    assert dropped == []


def test_the_check_raises_for_a_signal_whose_exception_was_lost(monkeypatch):
    import quadanalysis.interrupts as interrupts

    raise_if_interrupted()  # outside handle_signals: nothing installed
    handler = _Handler()
    monkeypatch.setattr(interrupts, "_active", handler)
    raise_if_interrupted()  # nothing arrived
    handler.received.append(signal.SIGTERM)  # noted, its exception lost on the way
    with critical_section():
        raise_if_interrupted()  # inside a section: the section's end raises a deferred one
    with pytest.raises(Interrupted) as raised:
        raise_if_interrupted()
    assert raised.value.signum == signal.SIGTERM


def test_the_command_ends_interrupted_after_a_signal_lost_on_the_way(capfd, monkeypatch):
    import quadanalysis.interrupts as interrupts
    from quadanalysis import cli

    def run_losing_a_signal(argv):
        interrupts._active.received.append(signal.SIGHUP)  # noted, its exception lost
        return 0, True

    monkeypatch.setattr(cli, "_run", run_losing_a_signal)
    assert cli.main(["robustness"]) == 129
    assert capfd.readouterr().err == "quadanalysis: interrupted by SIGHUP\n"


def test_the_work_an_interrupt_cut_short_is_not_finalized_after_the_command_s_line(
    capfd, monkeypatch
):
    """Its objects are finalized at the exit (where llvmlite's do nothing), not after the
    command's one line (where a half-built one printed a traceback)."""
    import gc

    from quadanalysis import cli

    class HalfBuilt:
        def __del__(self):
            print("finalized", file=sys.stderr)

    def interrupted_run(argv):
        work = HalfBuilt()  # noqa: F841 - alive in this frame when the interrupt comes
        raise Interrupted(signal.SIGTERM)

    monkeypatch.setattr(cli, "_run", interrupted_run)
    monkeypatch.setattr(cli, "_leave_to_the_system", lambda: None)  # the heap stays collectable
    assert cli.main(["robustness"]) == 143
    gc.collect()
    assert capfd.readouterr().err == "quadanalysis: interrupted by SIGTERM\n"
    cli._INTERRUPTED_WORK.clear()  # what the exit does
    gc.collect()
    assert capfd.readouterr().err == "finalized\n"


_HALF_WRITTEN_RESULT = r"""
import concurrent.futures, gc, multiprocessing, struct, time
from quadanalysis.interrupts import stop_workers

def half_written():
    from multiprocessing.queues import SimpleQueue
    (queue,) = [o for o in gc.get_objects() if type(o) is SimpleQueue and o._writer.writable]
    # the length of a 1 MB result, then only the start of it: a worker ended mid-write
    queue._writer._send(struct.pack("!i", 1_000_000) + b"x" * 1000)
    time.sleep(60)

if __name__ == "__main__":
    pool = concurrent.futures.ProcessPoolExecutor(
        1, mp_context=multiprocessing.get_context("forkserver"))
    pool.submit(half_written)
    time.sleep(2)  # the manager thread is reading the rest of the message by now
    stop_workers(pool)
    print("stopped", flush=True)
"""


def test_a_worker_stopped_while_it_wrote_a_result_does_not_hold_up_the_exit(tmp_path):
    # The pool's manager thread, left reading the rest of a half-written result, is joined
    # as the interpreter exits: the process hung there for ever after its work was done.
    from script_runs import run_script

    done = run_script(tmp_path, _HALF_WRITTEN_RESULT, timeout=30)
    assert done.returncode == 0 and done.stdout == "stopped\n"
    assert done.stderr == ""
