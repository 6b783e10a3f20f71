"""Optional compiled kernels for the simulation engine (numba, the ``fast`` extra).

:func:`quadanalysis.simulate.simulate` runs a closed loop through a compiled kernel when

* numba is installed (``pip install quadanalysis[fast]``),
* the environment variable ``QUADANALYSIS_JIT`` is unset, empty or ``1`` (``0`` forces the
  pure-Python engine), and ``simulate(jit=...)`` does not say otherwise,
* the kernel covers the run: the hover plant :class:`~quadanalysis.simulate.HoverPlant`
  (mass a float or one per run) with :class:`~quadanalysis.controllers.pid.PID` (every
  option), :class:`~quadanalysis.controllers.smc.SMC` (sgn, sat, tanh) or
  :class:`~quadanalysis.simulate.OpenLoop` — exactly these classes, not subclasses, which may
  change the law — compiled whole; any other law on the hover plant (the MPC's) sampled at
  least every :data:`HELD_MIN_RATIO` plant steps runs in Python at its samples while the
  kernel steps the plant in between (:func:`run_hover_held`);
* or the robustness campaigns' run (:func:`run_uncertain`, :mod:`quadanalysis.compiled.
  uncertain`): :class:`~quadanalysis.robustness.plants.UncertainHoverPlant` (every parameter
  per run, with or without the motor lag) with those laws or the LQR under measurement noise
  (drawn by numpy, block by block, from the wrapper's streams) and output delay, several
  stacked in one batch; any other law there (the MPC's, wrapped or not, or a stack holding
  one) sampled at least every :data:`HELD_MIN_RATIO` plant steps runs in Python at its
  samples, the plant stepped by the kernel in between (:func:`run_held`, as on the hover
  plant).

The 6-DOF plants (:class:`~quadanalysis.simulate.FullPlant`,
:class:`~quadanalysis.robustness.plants.DisturbedFullPlant`) with the PD attitude stabilizer
run on the kernels of :mod:`quadanalysis.compiled.full` (:func:`full_spec` says which,
:mod:`quadanalysis.compiled.sixdof` drives them).

Anything else runs on the pure-Python engine, with the same results (tests hold the two
paths equal to 1e-12). numba is imported only when a compiled run is first asked for, so
``import quadanalysis`` does not pay for it; the kernels are cached on disk after the first
compilation (``cache=True``).
"""

from __future__ import annotations

import importlib.util
import math
import os
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from quadanalysis.compiled import online

__all__ = [
    "available",
    "enabled",
    "law_spec",
    "run_hover",
    "run_hover_single",
    "run_hover_held",
    "run_uncertain",
    "warm_up",
    "compile_seconds",
]

ENV = "QUADANALYSIS_JIT"
_ON, _OFF = ("", "1", "true", "yes", "on"), ("0", "false", "no", "off")
# Threads for batches big enough to pay for them: at least this many runs and this many
# run-steps (about 10 ms of one thread's work; compiling the threaded kernel takes some 10 s
# the first time, cached after). By work rather than by runs alone, so that batch time
# stays linear in N instead of halving where the threads start.
_PARALLEL_RUNS = 64
_PARALLEL_WORK = 2_000_000
_module: Any = None
_uncertain_module: Any = None
_compile_seconds: float | None = None


def available() -> bool:
    """Whether numba can be imported (without importing it)."""
    if _module is not None:
        # the kernels are loaded, so numba is imported: the module finder's walk over
        # sys.path (a fifth of the Python around a compiled run) would say the same
        return True
    try:
        return importlib.util.find_spec("numba") is not None
    except (ImportError, ValueError):  # a module blocked in sys.modules has no spec
        return False


def enabled(jit: bool | None = None) -> bool:
    """Whether compiled kernels are to be used.

    Parameters
    ----------
    jit : bool or None
        ``True``/``False`` decide; ``None`` reads ``QUADANALYSIS_JIT`` (default on).
        Either way nothing is compiled when numba is missing.

    Raises
    ------
    ValueError
        If ``QUADANALYSIS_JIT`` holds something other than 0/1 (or false/true, no/yes,
        off/on).
    """
    if jit is None:
        value = os.environ.get(ENV, "").strip().lower()
        if value in _OFF:
            return False
        if value not in _ON:
            raise ValueError(f"{ENV}={value!r} is invalid: allowed 0 or 1 (or unset)")
    elif not jit:
        return False
    return available()


def _kernels() -> Any:
    global _module, _compile_seconds
    if _module is None:
        start = time.perf_counter()
        from quadanalysis.compiled import hover

        hover.warm_up()
        _compile_seconds = time.perf_counter() - start
        _module = hover
    return _module


def warm_up() -> float:
    """Import numba and compile (or load from the disk cache) every kernel; return seconds."""
    _kernels()
    assert _compile_seconds is not None
    return _compile_seconds


def compile_seconds() -> float | None:
    """Seconds the first compiled run of this process spent importing and compiling."""
    return _compile_seconds


def law_spec(controller: Any, plant: Any) -> tuple[int, np.ndarray, int, str | None] | None:
    """(law code, parameters (11, zero-padded), state width, signal name) when a kernel
    covers the pair.

    None when it does not (then the pure-Python engine runs).
    """
    classes = _CLASSES or _classes()
    if type(plant) is not classes[0]:
        return None
    return _law_spec(controller, plant, classes)


#: (HoverPlant, PID, SMC, OpenLoop) once first needed: imported here they would be a cycle,
#: and imported on every call they cost, cold, a twentieth of a compiled 20 s run.
_CLASSES: tuple = ()


def _classes() -> tuple:
    global _CLASSES
    from quadanalysis.controllers.pid import PID
    from quadanalysis.controllers.smc import SMC
    from quadanalysis.simulate import HoverPlant, OpenLoop

    _CLASSES = (HoverPlant, PID, SMC, OpenLoop)
    return _CLASSES


def _law_spec(
    controller: Any, plant: Any, classes: tuple = ()
) -> tuple[int, np.ndarray, int, str | None] | None:
    """:func:`law_spec` without the plant check (the parameters padded to 11 as well)."""
    values = _law_values(controller, classes)
    if values is None:
        return None
    code, par, width, signal = values
    return code, np.array(par), width, signal


def pid_parameters(pid: Any) -> list[float]:
    """The 11 law parameters of a :class:`~quadanalysis.controllers.pid.PID` in the order the
    kernels read them (law code 1): Kp, Ki, Kd, sample time (s), hover thrust (N), derivative
    filter on (0/1), its time constant (s), anti-windup mode (0 none, 1 clamping,
    2 back-calculation), thrust limits low and high (N), tracking time (s)."""
    low, high = pid.thrust_limits
    return [
        pid.Kp,
        pid.Ki,
        pid.Kd,
        pid.sample_time,
        pid.params.hover_thrust,
        0.0 if pid.derivative_filter is None else 1.0,
        0.0 if pid.derivative_filter is None else pid.derivative_filter,
        {None: 0.0, "clamping": 1.0, "back-calculation": 2.0}[pid.anti_windup],
        low,
        high,
        pid.tracking_time,
    ]


def _law_values(controller: Any, classes: tuple = ()) -> tuple[int, list, int, str | None] | None:
    """:func:`_law_spec` with the parameters as a list of 11 floats (no array built: a
    single run copies them into its setup array, and an array from a list costs, cold, a
    thirtieth of a compiled 20 s run)."""
    _, PID, SMC, OpenLoop = classes or _CLASSES or _classes()  # noqa: N806 - the classes
    kind = type(controller)
    if kind is PID:
        return 1, pid_parameters(controller), 3, "integral"
    if kind is SMC:
        c = controller
        switch = {"sgn": 0.0, "sat": 1.0, "tanh": 2.0}[c.switching]
        par = [c.Ka, c.Kb, c.c, switch, c.boundary_layer, c.params.m, c.params.g, *_PAD[:4]]
        return 2, par, 3, "s"
    if kind is OpenLoop:
        return 0, [controller.thrust, *_PAD], 3, None
    return None


#: Zeros that pad a law's parameters to the kernels' N_LAW_PARAMETERS (11).
_PAD = (0.0,) * 10


def _threaded(n_runs: int, n_steps: int) -> bool:
    return n_runs >= _PARALLEL_RUNS and n_runs * (n_steps + 1) >= _PARALLEL_WORK


def _mass(plant: Any, n_runs: int) -> np.ndarray | None:
    mass = np.asarray(plant.mass, dtype=float)
    if mass.ndim == 0:
        out = np.empty(n_runs)
        out[:] = float(mass)
        return out
    if mass.shape == (n_runs,):
        return np.ascontiguousarray(mass)
    return None


class _RecordPool:
    """Record blocks kept for the next run of the same size once nothing views them.

    A fresh block's pages are faulted in as the kernel first writes them: for a 20 s run
    recorded every 1 ms (1.3 MB) that cost as much as the kernel itself whenever the
    allocator had handed the freed block back to the system (which other work between two
    runs makes it do). A kept block is reused only when no array refers to it any more
    (its reference count is the pool's alone), so a result the caller still holds is never
    written over; the kernel writes every record, so what the block held does not matter.
    Blocks above ``largest`` floats are not kept; at most ``entries`` are.
    """

    def __init__(self, entries: int = 4, largest: int = 1 << 20) -> None:
        self.entries = entries
        self.largest = largest
        self._blocks: list[np.ndarray] = []
        self._lock = threading.Lock()

    def take(self, floats: int) -> np.ndarray:
        if floats > self.largest:
            return np.empty(floats)
        blocks = self._blocks
        with self._lock:
            # blocks[i] straight into getrefcount: a loop variable would hold one more
            for i in range(len(blocks)):
                if blocks[i].size == floats and sys.getrefcount(blocks[i]) <= _UNUSED:
                    blocks.append(blocks.pop(i))  # most recently used last
                    return blocks[-1]
            if len(blocks) >= self.entries:
                for i in range(len(blocks)):
                    if sys.getrefcount(blocks[i]) <= _UNUSED:  # drop an unused one, oldest first
                        del blocks[i]
                        break
            block = np.empty(floats)
            if len(blocks) < self.entries:
                blocks.append(block)
            return block


#: References to a pooled block that nobody else holds: the pool's list and getrefcount's
#: own argument.
_UNUSED = 2
_RECORD_POOL = _RecordPool()


def _record_arrays(rows: int, n_rec: int, signal: bool) -> tuple[np.ndarray, ...]:
    """State (R, K, 2), inputs (R, K, 4), command (R, K) and signal (R or 0, K) records, as
    views of one uninitialised block.

    One block rather than four: glibc's allocator then keeps the freed block of the previous
    run at the top of its heap for the next one (its trim threshold follows the largest block
    freed), where four smaller ones are handed back and their pages faulted in again; on a
    20 s run recorded every 1 ms those page faults cost about as much as the run itself.
    """
    size = rows * n_rec
    widths = (2, 4, 1, 1 if signal else 0)
    block = _RECORD_POOL.take(size * sum(widths))
    out = []
    start = 0
    for width, shape in zip(
        widths,
        ((rows, n_rec, 2), (rows, n_rec, 4), (rows, n_rec), (rows if signal else 0, n_rec)),
        strict=True,
    ):
        out.append(block[start : start + size * width].reshape(shape))
        start += size * width
    return tuple(out)


def run_hover(
    *,
    spec: tuple[int, np.ndarray, int, str | None],
    controller: Any,
    plant: Any,
    x0: np.ndarray,
    batch_size: int | None,
    n_steps: int,
    plant_step: float,
    ctrl_ratio: int,
    rec_ratio: int,
    record_step: float,
    references: np.ndarray,
    limits: tuple[float, float] | None,
    bound: float,
    progress: Callable[[float], None] | None,
    record_rows: np.ndarray | None,
    metric_setup: tuple[np.ndarray, np.ndarray] | None,
) -> dict[str, Any] | None:
    """The engine's result dict from the compiled kernel (None if the mass does not fit).

    ``references`` is (z_d, ż_d, z̈_d) at the controller samples, shape (n_ctrl, 3);
    ``record_rows`` lists the runs whose traces are kept (None: all); ``metric_setup`` is
    (z_d at the record times, parameters of :func:`online.parameters`) or None.
    """
    single = batch_size is None
    n = 1 if single else batch_size
    mass = _mass(plant, n)
    if mass is None or (single and np.ndim(plant.mass) != 0):
        return None
    kernels = _kernels()
    code, par, width, signal_name = spec
    # plain allocations and fills: np.broadcast_to and np.full are Python-level layers that
    # cost, cold, a tenth of a compiled 20 s run between them
    x = np.empty((n, 2))
    x[:] = x0
    held = np.zeros((n, 2))
    held[:, 1] = math.nan
    acc = np.zeros((n, 3))
    acc[:, 0] = -math.inf
    signal = np.zeros(n)
    law_state = np.zeros((n, width))
    diverged = np.zeros(n, dtype=np.bool_)
    divergence_time = np.empty(n)
    divergence_time[:] = math.nan
    n_rec = n_steps // rec_ratio + 1
    if record_rows is None:
        rows = index = np.arange(n, dtype=np.int64)
    else:
        rows = record_rows
        index = np.empty(n, dtype=np.int64)
        index[:] = -1
        index[rows] = np.arange(rows.size)
    # The kernel writes every record of a kept run (NaN from a divergence on).
    rec_x, rec_u, rec_cmd, rec_sig = _record_arrays(rows.size, n_rec, signal_name is not None)
    if metric_setup is None:
        metric_on = False
        z_fine = np.zeros(1)
        q = np.zeros(online.N_PARAMETER_SLOTS)
        met = np.zeros((1, online.N_METRIC_SLOTS))
    else:
        metric_on = True
        z_fine, q = metric_setup
        met = np.zeros((n, online.N_METRIC_SLOTS))
    low, high = limits if limits is not None else (-math.inf, math.inf)
    limit_tolerance = 1e-9 * max(1.0, abs(high) if math.isfinite(high) else 1.0)
    refs = np.ascontiguousarray(references, dtype=float)
    g = float(plant.g)

    kernel = kernels.hover_runs_parallel if _threaded(n, n_steps) else kernels.hover_runs

    def advance(k_start: int, k_stop: int) -> None:
        kernel(
            k_start,
            k_stop,
            n_steps,
            plant_step,
            ctrl_ratio,
            rec_ratio,
            record_step,
            refs,
            mass,
            g,
            code,
            par,
            law_state,
            x,
            held,
            acc,
            signal,
            diverged,
            divergence_time,
            limits is not None,
            low,
            high,
            limit_tolerance,
            bound,
            single,
            index,
            rec_x,
            rec_u,
            rec_cmd,
            rec_sig,
            metric_on,
            z_fine,
            q,
            met,
        )

    if progress is None or single:
        advance(0, n_steps + 1)
    else:
        # Same fractions as the pure-Python batch: before every stride of plant steps.
        stride = max(1, n_steps // 20)
        for k in range(0, n_steps, stride):
            progress(k / n_steps)
            advance(k, k + stride if k + stride < n_steps else n_steps + 1)
        progress(1.0)
    _write_back(controller, code, law_state, signal, single)
    if single:
        signals = {}
        if signal_name and not divergence_time[0] == 0.0:
            signals = {signal_name: rec_sig[0]}
    else:
        signals = {signal_name: rec_sig} if signal_name else {}
    return _engine_result(
        single, rec_x, rec_u, rec_cmd, diverged, divergence_time, acc, signals,
        met if metric_on else None,
    )  # fmt: skip


#: Placeholders of hover_single's output slots (z, ż, held U1, commanded U1, peak, variation,
#: time at limit, signal, law state s0..s2, diverged, divergence time).
_OUTPUT_SLOTS = (0.0,) * 13


def run_hover_single(
    controller: Any,
    plant: Any,
    x0: np.ndarray,
    n_steps: int,
    plant_step: float,
    ctrl_ratio: int,
    rec_ratio: int,
    record_step: float,
    references: np.ndarray,
    limits: tuple[float, float] | None,
    bound: float,
) -> dict[str, Any] | None:
    """:func:`run_hover` for one run without online metrics, on the three-array kernel.

    The same run as :func:`run_hover` (the same kernel ranges), with what a single run's
    call costs around the kernel cut: the scalars go in one float array
    (:func:`quadanalysis.compiled.hover.hover_single`, 3 arguments where ``hover_runs``
    takes 34) and the per-run state comes back in it, so no per-run arrays are built.

    Parameters
    ----------
    controller, plant
        A law :func:`law_spec` covers (its state is left as the Python engine leaves it) and
        a :class:`~quadanalysis.simulate.HoverPlant` with a scalar mass; for anything else
        None is returned.
    x0 : ndarray (2,)
        Initial (z, ż), m and m/s.
    n_steps, ctrl_ratio, rec_ratio : int
        Plant steps; plant steps per controller sample and per record.
    plant_step, record_step : float
        s.
    references : ndarray (n_ctrl, 3)
        (z_d, ż_d, z̈_d) at the controller samples, m, m/s, m/s² (C-contiguous float64).
    limits : (float, float) or None
        Thrust limits, N.
    bound : float
        Divergence bound on |z − z_d|, m.

    Returns
    -------
    dict or None
        The engine's result dict (as :func:`run_hover`'s for one run).
    """
    classes = _CLASSES or _classes()
    if type(plant) is not classes[0]:
        return None
    mass = plant.mass
    if type(mass) is not float and np.ndim(mass) != 0:
        return None
    law = _law_values(controller, classes)
    if law is None:
        return None
    kernels = _kernels()
    code, par, _, signal_name = law
    if limits is None:
        limited, low, high, limit_tolerance = 0.0, -math.inf, math.inf, 1e-9
    else:
        low, high = limits
        limited = 1.0
        limit_tolerance = 1e-9 * max(1.0, abs(high) if math.isfinite(high) else 1.0)
    n_rec = n_steps // rec_ratio + 1
    has_signal = signal_name is not None
    block = _RECORD_POOL.take(n_rec * (8 if has_signal else 7))
    z0, z_dot0 = x0.tolist()
    # one list of Python floats into one array (numpy scalars in it, or several slice
    # assignments, cost more); the output slots after H_X are written by the kernel
    setup = np.array(
        [
            n_steps, plant_step, ctrl_ratio, rec_ratio, record_step, mass, plant.g, code,
            limited, low, high, limit_tolerance, bound, has_signal, z0, z_dot0,
            *par, *_OUTPUT_SLOTS,
        ],
        dtype=np.float64,
    )  # fmt: skip
    kernels.hover_single(setup, references, block)
    # z, ż, U1, U1 commanded, peak, variation, time at limit, signal, s0..s2, diverged, t
    out = setup[kernels.H_X :].tolist()
    if code == 1:
        controller._integral = out[8]
        if controller.derivative_filter is not None:
            controller._filtered_derivative = out[9]
    elif code == 2:
        controller._s = out[8]
    divergence_time = out[12]
    signals = {}
    if has_signal and not divergence_time == 0.0:
        signals = {signal_name: block[7 * n_rec : 8 * n_rec]}
    return {
        "state": block[: 2 * n_rec].reshape(n_rec, 2),
        "u": block[2 * n_rec : 6 * n_rec].reshape(n_rec, 4),
        "u1_commanded": block[6 * n_rec : 7 * n_rec],
        "diverged": out[11] != 0.0,
        "divergence_time": divergence_time,
        "signals": signals,
        "peak_thrust": out[4],
        "control_total_variation": out[5],
        "time_at_limit": out[6],
    }


def _engine_result(
    single: bool,
    rec_x: np.ndarray,
    rec_u: np.ndarray,
    rec_cmd: np.ndarray,
    diverged: np.ndarray,
    divergence_time: np.ndarray,
    acc: np.ndarray,
    signals: dict[str, np.ndarray],
    metric_rows: np.ndarray | None,
) -> dict[str, Any]:
    """The pure-Python engine's result dict from a kernel's arrays (every compiled driver).

    ``rec_x``, ``rec_u``, ``rec_cmd`` are the records (kept runs first), ``acc`` the per-run
    peak thrust (N), total variation (N) and time at the limits (s), ``signals`` already in
    the result's shape; a single run gives row 0 as plain floats.
    """
    if single:
        out = {
            "state": rec_x[0],
            "u": rec_u[0],
            "u1_commanded": rec_cmd[0],
            "diverged": bool(diverged[0]),
            "divergence_time": float(divergence_time[0]),
            "signals": signals,
            "peak_thrust": float(acc[0, 0]),
            "control_total_variation": float(acc[0, 1]),
            "time_at_limit": float(acc[0, 2]),
        }
    else:
        out = {
            "state": rec_x,
            "u": rec_u,
            "u1_commanded": rec_cmd,
            "diverged": diverged,
            "divergence_time": divergence_time,
            "signals": signals,
            "peak_thrust": acc[:, 0].copy(),
            "control_total_variation": acc[:, 1].copy(),
            "time_at_limit": acc[:, 2].copy(),
        }
    if metric_rows is not None:
        out["metric_rows"] = metric_rows
    return out


def _write_back(controller: Any, code: int, state: np.ndarray, signal: np.ndarray, single: bool):
    # Leave the law as the pure-Python engine would (its state after the last sample).
    def value(column: np.ndarray) -> Any:
        return float(column[0]) if single else column.copy()

    if code == 1:
        controller._integral = value(state[:, 0])
        if controller.derivative_filter is not None:
            controller._filtered_derivative = value(state[:, 1])
    elif code == 2:
        controller._s = value(state[:, 0])


#: Below this many plant steps per controller sample, a kernel call per sample costs more
#: than the pure-Python engine's steps.
HELD_MIN_RATIO = 10


def run_hover_held(
    *,
    controller: Any,
    plant: Any,
    x0: np.ndarray,
    batch_size: int | None,
    n_steps: int,
    plant_step: float,
    ctrl_ratio: int,
    rec_ratio: int,
    record_step: float,
    references: np.ndarray,
    limits: tuple[float, float] | None,
    bound: float,
    progress: Callable[[float], None] | None,
    record_rows: np.ndarray | None,
    metric_setup: tuple[np.ndarray, np.ndarray] | None,
) -> dict[str, Any] | None:
    """A Python law (the MPC's, any controller) on the hover plant, the plant compiled.

    The law runs in Python at its samples exactly as in the pure-Python engine (same
    divergence check first, diverged runs of a batch frozen at 0); between samples the kernel
    holds its output, steps the plant, records and checks (:func:`run_held`). None if the
    plant does not fit.
    """
    single = batch_size is None
    n = 1 if single else batch_size
    mass = _mass(plant, n)
    if mass is None or (single and np.ndim(plant.mass) != 0) or x0.shape[-1] != 2:
        return None
    kernels = _kernels()
    x = np.array(np.broadcast_to(x0, (n, 2)), dtype=float)
    run = KernelRun(n, single, n_steps, rec_ratio, record_rows, metric_setup, limits, 2)
    rec_x, rec_u, rec_cmd, no_signal = _record_arrays(run.rows.size, run.n_rec, False)
    run.records = (rec_x, rec_u, rec_cmd)
    refs = np.ascontiguousarray(references, dtype=float)
    g = float(plant.g)
    kernel = kernels.hover_runs_parallel if _threaded(n, n_steps) else kernels.hover_runs

    def advance(k: int, k_next: int) -> None:
        kernel(
            k, k_next, n_steps, plant_step, ctrl_ratio, rec_ratio, record_step, refs, mass, g,
            3, np.zeros(11), run.law_state, x, run.held, run.acc, run.signal, run.diverged,
            run.divergence_time, limits is not None, run.low, run.high, run.limit_tolerance,
            bound, single, run.index, rec_x, rec_u, rec_cmd, no_signal, run.metric_on,
            run.z_fine, run.q, run.met,
        )  # fmt: skip

    return run_held(
        run, controller, x, n_steps, plant_step, ctrl_ratio, record_step, refs, bound,
        progress, advance,
    )  # fmt: skip


class KernelRun:
    """The arrays a kernel driver shares with its kernel: the law's held output and state,
    the per-run accumulators, divergence, the records' rows and the online metrics (the
    robustness kernel's driver, :func:`quadanalysis.compiled.uncertain.run_uncertain`, and
    the drivers of a Python law, :func:`run_held`).

    Parameters
    ----------
    n : int
        Runs (1 for a single run).
    single : bool
    n_steps, rec_ratio : int
    record_rows : ndarray or None
        The runs whose traces are kept (None: all).
    metric_setup : (ndarray, ndarray) or None
        The online metrics' reference grid and parameters.
    limits : (float, float) or None
        Thrust limits, N.
    finite_columns : int
        State columns that must stay finite (2: z, ż; 3 with a motor lag's thrust).
    """

    def __init__(
        self,
        n: int,
        single: bool,
        n_steps: int,
        rec_ratio: int,
        record_rows: np.ndarray | None,
        metric_setup: tuple[np.ndarray, np.ndarray] | None,
        limits: tuple[float, float] | None,
        finite_columns: int,
    ) -> None:
        self.n, self.single, self.finite_columns = n, single, finite_columns
        self.held = np.zeros((n, 2))
        self.held[:, 1] = math.nan
        self.acc = np.zeros((n, 3))
        self.acc[:, 0] = -math.inf
        self.signal = np.zeros(n)
        self.law_state = np.zeros((n, 3))
        self.diverged = np.zeros(n, dtype=np.bool_)
        self.divergence_time = np.full(n, math.nan)
        self.n_rec = n_steps // rec_ratio + 1
        self.rec_ratio = rec_ratio
        self.index = np.full(n, -1, dtype=np.int64)
        self.rows = np.arange(n) if record_rows is None else record_rows
        self.index[self.rows] = np.arange(self.rows.size)
        #: State (R, K, width), inputs (R, K, 4) and command (R, K) records: set by the driver
        #: (:meth:`empty_records`, or views of the record pool).
        self.records: tuple[np.ndarray, ...] = ()
        if metric_setup is None:
            self.metric_on, self.z_fine = False, np.zeros(1)
            self.q = np.zeros(online.N_PARAMETER_SLOTS)
            self.met = np.zeros((1, online.N_METRIC_SLOTS))
        else:
            self.metric_on = True
            self.z_fine, self.q = metric_setup
            self.met = np.zeros((n, online.N_METRIC_SLOTS))
        self.low, self.high = limits if limits is not None else (-math.inf, math.inf)
        self.limit_tolerance = 1e-9 * max(1.0, abs(self.high) if math.isfinite(self.high) else 1.0)

    def empty_records(self, width: int) -> tuple[np.ndarray, ...]:
        """Fresh (uninitialised) records of the kept runs, a state of ``width`` columns: the
        kernel writes every record of a kept run (NaN from a divergence on)."""
        rows, n_rec = self.rows.size, self.n_rec
        self.records = (np.empty((rows, n_rec, width)), np.empty((rows, n_rec, 4)),
                        np.empty((rows, n_rec)))  # fmt: skip
        return self.records

    def result(self, signals: dict[str, np.ndarray]) -> dict[str, Any]:
        """The engine's result dict (:func:`_engine_result`)."""
        rec_x, rec_u, rec_cmd = self.records
        return _engine_result(
            self.single, rec_x, rec_u, rec_cmd, self.diverged, self.divergence_time, self.acc,
            signals, self.met if self.metric_on else None,
        )  # fmt: skip


def run_held(
    run: KernelRun,
    controller: Any,
    x: np.ndarray,
    n_steps: int,
    plant_step: float,
    ctrl_ratio: int,
    record_step: float,
    refs: np.ndarray,
    bound: float,
    progress: Callable[[float], None] | None,
    advance: Callable[[int, int], None],
) -> dict[str, Any]:
    """Run ``controller`` (any law, in Python) at its samples while ``advance(k, k_next)``, a
    kernel, holds its output (``run.law_state[:, 0]``, the held-law code) and steps the plant
    over plant steps k <= step < k_next, recording and checking.

    At each sample the law sees what the pure-Python engine gives it: the divergence check on
    the true state ``x`` (N, ≥ 2) first, diverged runs of a batch frozen at 0, level attitude;
    its :meth:`signals` are recorded over the sample's records. Returns the engine's result.
    """
    single, n, rows, index = run.single, run.n, run.rows, run.index
    rec_x, rec_u, rec_cmd = run.records
    diverged, divergence_time = run.diverged, run.divergence_time
    rec_ratio, n_rec = run.rec_ratio, run.n_rec
    width = run.finite_columns
    stores: dict[str, np.ndarray] = {}
    law = controller.altitude_thrust
    stride = max(1, n_steps // 20)
    n_ctrl = (n_steps - 1) // ctrl_ratio + 1  # samples at k = j·ctrl_ratio < n_steps
    for j in range(n_ctrl):
        k = j * ctrl_ratio
        k_next = k + ctrl_ratio if j < n_ctrl - 1 else n_steps + 1
        t = k * plant_step
        r_lo = -(-k // rec_ratio)  # the records of this segment: r_lo <= r < r_hi
        r_hi = (min(k_next, n_steps + 1) - 1) // rec_ratio + 1
        if single:
            # Python floats: numpy on one-element arrays would cost more than the segment.
            z, z_dot = float(x[0, 0]), float(x[0, 1])
            total = z + z_dot if width == 2 else z + z_dot + float(x[0, 2])
            if not (abs(z - refs[j, 0]) <= bound and math.isfinite(total)):
                diverged[0] = True
                divergence_time[0] = t
                if index[0] >= 0:
                    rec_x[0, r_lo:] = rec_u[0, r_lo:] = rec_cmd[0, r_lo:] = math.nan
                break
            run.law_state[0, 0] = float(law(t, z, z_dot, 0.0, 0.0, *refs[j].tolist()))
            if r_hi > r_lo:
                for key, value in controller.signals().items():
                    store = stores.get(key)
                    if store is None:
                        store = stores[key] = np.full((rows.size, n_rec), math.nan)
                    store[0, r_lo:r_hi] = value
        else:
            z, z_dot = x[:, 0], x[:, 1]
            with np.errstate(invalid="ignore"):
                finite = np.isfinite(x[:, :width]).all(axis=1)
                bad = ~((np.abs(z - refs[j, 0]) <= bound) & finite) & ~diverged
            if bad.any():
                diverged |= bad
                divergence_time[bad] = t
                for i in np.flatnonzero(bad & (index >= 0)).tolist():
                    row = index[i]
                    rec_x[row, r_lo:] = rec_u[row, r_lo:] = rec_cmd[row, r_lo:] = math.nan
            # Diverged runs frozen at 0, as the pure-Python batch gives its laws.
            live = ~diverged
            zs = np.where(live, z, 0.0)
            zds = np.where(live, z_dot, 0.0)
            u1 = law(t, zs, zds, 0.0, 0.0, *refs[j].tolist())
            run.law_state[:, 0] = np.broadcast_to(np.asarray(u1, dtype=float), (n,))
            if r_hi > r_lo:
                live_rows = live[rows]
                for key, value in controller.signals().items():
                    store = stores.get(key)
                    if store is None:
                        store = stores[key] = np.full((rows.size, n_rec), math.nan)
                    value = np.broadcast_to(np.asarray(value, dtype=float), (n,))[rows]
                    store[live_rows, r_lo:r_hi] = value[live_rows, None]
        if progress is not None and not single:
            for m in range(-(-k // stride) * stride, min(k_next, n_steps), stride):
                progress(m / n_steps)
        advance(k, k_next)
    if progress is not None and not single:
        progress(1.0)
    # A run that diverged inside a segment had its signals written past its divergence.
    t_rec = np.arange(n_rec) * record_step
    for i in np.flatnonzero(diverged & (index >= 0)).tolist():
        after = t_rec >= divergence_time[i] - 1e-12 * max(1.0, divergence_time[i])
        for store in stores.values():
            store[index[i], after] = math.nan
    if single:
        signals = {} if divergence_time[0] == 0.0 else {k: v[0] for k, v in stores.items()}
    else:
        signals = stores
    return run.result(signals)


# ---------------------------------------------------------------- the 6-DOF plants (issue 13)
# FullPlant and DisturbedFullPlant runs: quadanalysis.compiled.sixdof (the driver, numba-free
# at import) and quadanalysis.compiled.full (the kernels). Kept apart from the hover code above.


def full_spec(controller: Any, plant: Any) -> dict[str, Any] | None:
    """What a compiled 6-DOF run of the pair needs, or None when the kernels do not cover it
    (:func:`quadanalysis.compiled.sixdof.full_spec`)."""
    from quadanalysis.compiled import sixdof

    return sixdof.full_spec(controller, plant)


def run_full(**options: Any) -> dict[str, Any] | None:
    """The engine's result dict of a 6-DOF run from the compiled kernel, or None
    (:func:`quadanalysis.compiled.sixdof.run_full`)."""
    from quadanalysis.compiled import sixdof

    return sixdof.run_full(**options)


# ---------------------------------------------------------------- robustness plants
# The campaigns' runs (quadanalysis.compiled.uncertain): kept apart from the hover kernels
# above so that the two evolve (and merge) independently.


def _uncertain_kernels() -> Any:
    global _uncertain_module, _compile_seconds
    if _uncertain_module is None:
        start = time.perf_counter()
        from quadanalysis.compiled import uncertain

        uncertain.warm_up()
        _compile_seconds = (_compile_seconds or 0.0) + time.perf_counter() - start
        _uncertain_module = uncertain
    return _uncertain_module


def run_uncertain(**options: Any) -> dict[str, Any] | None:
    """The engine's result dict for a run on the robustness campaigns' uncertain hover plant.

    Takes :func:`run_hover`'s keyword arguments (but ``spec``). Covers
    :class:`~quadanalysis.robustness.plants.UncertainHoverPlant` (exactly that class) with the
    laws of :func:`law_spec` or the LQR, wrapped in measurement noise and/or an output delay,
    or several of those stacked in one batch (:mod:`quadanalysis.compiled.uncertain`); None for
    anything else (then the pure-Python engine runs).
    """
    from quadanalysis.robustness.plants import UncertainHoverPlant

    if type(options["plant"]) is not UncertainHoverPlant:
        return None
    return _uncertain_kernels().run_uncertain(**options)
