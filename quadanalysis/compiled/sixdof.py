"""Compiled runs of the 6-DOF plants: which runs the kernels of :mod:`.full` cover, and the
driver that runs them (numba imported only when a run is asked for).

Covered (:func:`full_spec`): :class:`~quadanalysis.simulate.FullPlant` and
:class:`~quadanalysis.robustness.plants.DisturbedFullPlant` (exactly these classes; "paper" and
"exact" kinematics; a scalar Ω_r; a torque pulse per run or one for all) with a controller
whose U2..U4 come from :class:`~quadanalysis.attitude.PDAttitude` (every option: ω_n and ζ
per axis) or from nothing (U2 = U3 = U4 = 0), and whose law is

* :class:`~quadanalysis.controllers.pid.PID` (every option), :class:`~quadanalysis.controllers.
  smc.SMC` (sgn, sat, tanh; ``tilt_guard="clamp"``, the default) or
  :class:`~quadanalysis.simulate.OpenLoop`: compiled whole;
* any other law whose Python calls are at least :data:`HELD_MIN_RATIO` plant steps apart
  (a :class:`~quadanalysis.robustness.wrappers.MultiRate` around the MPC sampled at the plant
  step, or a slow law sampled slowly): the law runs in Python at its own samples exactly as
  on the pure-Python engine, the kernel holds its output and steps the plant in between;
* a :class:`~quadanalysis.robustness.wrappers.StackedControllers` of any of these (the
  report's coupled batch: PID, MultiRate(MPC), SMC on one stabilizer): one law per run.

Anything else (``tilt_guard="error"``, other attitude stabilizers, Ω_r per run, subclasses,
fast Python laws) returns None and runs on the pure-Python engine.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from quadanalysis.compiled import online

__all__ = ["full_spec", "run_full", "warm_up", "HELD_MIN_RATIO"]

#: Below this many plant steps between two Python calls of a held law, a kernel call per
#: call costs more than it saves.
HELD_MIN_RATIO = 10
# Threads for batches with at least this many runs and run-steps (a 6-DOF step costs some
# 20 hover steps).
_PARALLEL_RUNS = 16
_PARALLEL_WORK = 400_000
_module: Any = None
_lock = threading.Lock()
_compile_seconds: float | None = None


def _kernels() -> Any:
    global _module, _compile_seconds
    with _lock:
        if _module is None:
            start = time.perf_counter()
            from quadanalysis.compiled import full

            full.warm_up()
            _compile_seconds = time.perf_counter() - start
            _module = full
    return _module


def warm_up() -> float:
    """Import numba and compile (or load from the disk cache) the serial 6-DOF kernel."""
    _kernels()
    assert _compile_seconds is not None
    return _compile_seconds


class _Part:
    """One law of the run: compiled (code, parameters, signal name) or held in Python."""

    def __init__(self, law: Any, rows: slice | None) -> None:
        self.law = law
        self.rows = rows
        self.compiled = _compiled_law(law)
        self.every = 1
        self.call = None
        if self.compiled is None:
            from quadanalysis.robustness.wrappers import MultiRate

            if type(law) is MultiRate:
                self.every = law.ratio
                self.call = law.inner.altitude_thrust
            else:
                self.call = law.altitude_thrust


def _compiled_law(law: Any) -> tuple[int, np.ndarray, str | None] | None:
    from quadanalysis.controllers.pid import PID
    from quadanalysis.controllers.smc import SMC
    from quadanalysis.simulate import OpenLoop

    kind = type(law)
    par = np.zeros(11)
    if kind is PID:
        from quadanalysis.compiled import pid_parameters

        par[:] = pid_parameters(law)
        return 1, par, "integral"
    if kind is SMC:
        if law.tilt_guard != "clamp":  # raising from the kernel: left to Python
            return None
        switch = {"sgn": 0.0, "sat": 1.0, "tanh": 2.0}[law.switching]
        par[:8] = (
            law.Ka,
            law.Kb,
            law.c,
            switch,
            law.boundary_layer,
            law.params.m,
            law.params.g,
            law.min_tilt_cosine,
        )
        return 2, par, "s"
    if kind is OpenLoop:
        par[0] = law.thrust
        return 0, par, None
    return None


def full_spec(controller: Any, plant: Any) -> dict[str, Any] | None:
    """What a compiled 6-DOF run needs of the pair, or None when the kernels do not cover it
    (module docstring)."""
    from quadanalysis.simulate import FullPlant

    kind = type(plant)
    if kind is not FullPlant:
        from quadanalysis.robustness.plants import DisturbedFullPlant

        if kind is not DisturbedFullPlant:
            return None
    omega_r = plant.omega_r
    if isinstance(omega_r, bool) or not isinstance(omega_r, int | float):
        return None
    from quadanalysis.attitude import PDAttitude
    from quadanalysis.robustness.wrappers import StackedControllers

    attitude = controller.attitude
    if attitude is not None and type(attitude) is not PDAttitude:
        return None
    if type(controller) is StackedControllers:
        parts = [
            _Part(law, rows) for law, rows in zip(controller.parts, controller.slices, strict=True)
        ]
    else:
        parts = [_Part(controller, None)]
    return {"parts": parts, "attitude": attitude}


def _plant_arrays(plant: Any, n: int, single: bool) -> tuple[np.ndarray, np.ndarray] | None:
    from quadanalysis.model import MIN_COS_THETA

    p = plant.params
    pp = np.array(
        [
            p.m,
            p.g,
            p.a1,
            p.a2,
            p.a3,
            p.a4,
            p.a5,
            p.b1,
            p.b2,
            p.b3,
            float(plant.omega_r),
            1.0 if plant.kinematics == "exact" else 0.0,
            MIN_COS_THETA,
        ]
    )
    pulse = np.zeros((n, 4))
    if hasattr(plant, "torque"):
        torque = plant.torque
        if plant._per_run:
            start, end = plant.start, plant._end
        else:
            start, end = plant.start, plant.start + plant.duration
        values = [np.asarray(v, dtype=float) for v in (start, end, torque / p.Ixx)]
        if any(v.ndim not in (0, 1) or (v.ndim == 1 and (single or v.size != n)) for v in values):
            return None
        for column, value in enumerate(values):
            pulse[:, column] = value
        pulse[:, 3] = 1.0
    return pp, pulse


def _record_arrays(rows: int, n_rec: int, signal: bool) -> tuple[np.ndarray, ...]:
    """State (R, K, 12), inputs (R, K, 4), command (R, K), signal (R or 0, K): views of one
    block of the hover kernels' pool (see :func:`quadanalysis.compiled._record_arrays`)."""
    from quadanalysis.compiled import _RECORD_POOL

    size = rows * n_rec
    widths = (12, 4, 1, 1 if signal else 0)
    block = _RECORD_POOL.take(size * sum(widths))
    shapes = ((rows, n_rec, 12), (rows, n_rec, 4), (rows, n_rec), (rows if signal else 0, n_rec))
    out, start = [], 0
    for width, shape in zip(widths, shapes, strict=True):
        out.append(block[start : start + size * width].reshape(shape))
        start += size * width
    return tuple(out)


def run_full(
    *,
    spec: dict[str, Any],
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
    """The engine's result dict of a 6-DOF run from the compiled kernel, or None (then the
    pure-Python engine runs) when the run does not fit (module docstring)."""
    single = batch_size is None
    n = 1 if single else batch_size
    parts: list[_Part] = spec["parts"]
    held_parts = [part for part in parts if part.compiled is None]
    every = 0
    for part in held_parts:
        every = math.gcd(every, part.every)
    if held_parts and every * ctrl_ratio < HELD_MIN_RATIO:
        return None
    arrays = _plant_arrays(plant, n, single)
    if arrays is None or x0.shape[-1] != 12:
        return None
    pp, pulse = arrays
    kernels = _kernels()
    laws = np.full(n, 3, dtype=np.int64)
    law_par = np.zeros((n, 11))
    for part in parts:
        if part.compiled is not None:
            rows = slice(None) if part.rows is None else part.rows
            laws[rows] = part.compiled[0]
            law_par[rows] = part.compiled[1]
    attitude = spec["attitude"]
    gains = np.zeros(7)
    if attitude is not None:
        gains[:6] = attitude._gains
        gains[6] = 1.0
    x = np.array(np.broadcast_to(x0, (n, 12)), dtype=float)
    held = np.zeros((n, 5))
    acc = np.zeros((n, 3))
    acc[:, 0] = -math.inf
    signal = np.zeros(n)
    law_state = np.zeros((n, 3))
    diverged = np.zeros(n, dtype=np.bool_)
    divergence_time = np.full(n, math.nan)
    n_rec = n_steps // rec_ratio + 1
    index = np.full(n, -1, dtype=np.int64)
    rows_kept = np.arange(n) if record_rows is None else record_rows
    index[rows_kept] = np.arange(rows_kept.size)
    compiled_signal = any(part.compiled is not None and part.compiled[2] for part in parts)
    rec_x, rec_u, rec_cmd, rec_sig = _record_arrays(rows_kept.size, n_rec, compiled_signal)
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
    threaded = n >= _PARALLEL_RUNS and n * (n_steps + 1) >= _PARALLEL_WORK
    kernel = kernels.full_runs_parallel if threaded else kernels.full_runs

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
            pp,
            pulse,
            laws,
            law_par,
            law_state,
            gains,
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

    stores: dict[str, np.ndarray] = {}
    stride = max(1, n_steps // 20)
    report = progress is not None and not single
    if not held_parts:
        if not report:
            advance(0, n_steps + 1)
        else:
            for k in range(0, n_steps, stride):
                progress(k / n_steps)
                advance(k, k + stride if k + stride < n_steps else n_steps + 1)
    else:
        _run_held(
            held_parts, every, advance, x, law_state, diverged, divergence_time, index,
            rows_kept, rec_x, rec_u, rec_cmd, rec_sig, stores, refs, n_steps, n_rec,
            plant_step, ctrl_ratio, rec_ratio, bound, single, progress if report else None,
            stride,
        )  # fmt: skip
        t_rec = np.arange(n_rec) * record_step
        # A run that diverged inside a segment had its held signals written past it.
        for i in np.flatnonzero(diverged & (index >= 0)).tolist():
            after = t_rec >= divergence_time[i] - 1e-12 * max(1.0, divergence_time[i])
            for store in stores.values():
                store[index[i], after] = math.nan
    if report:
        progress(1.0)
    _write_back(parts, law_state, single)
    signals = _signals(parts, stores, rec_sig, index, rows_kept, n, n_rec, single)
    if single:
        signals = {} if divergence_time[0] == 0.0 else {k: v[0] for k, v in signals.items()}
    from quadanalysis.compiled import _engine_result

    return _engine_result(
        single, rec_x, rec_u, rec_cmd, diverged, divergence_time, acc, signals,
        met if metric_on else None,
    )  # fmt: skip


def _run_held(
    held_parts, every, advance, x, law_state, diverged, divergence_time, index, rows_kept,
    rec_x, rec_u, rec_cmd, rec_sig, stores, refs, n_steps, n_rec, h, ctrl_ratio, rec_ratio,
    bound, single, progress, stride,
) -> None:  # fmt: skip
    """Segments between the Python calls of the held laws: the divergence check and the
    calls as the pure-Python engine makes them at those samples, then the kernel."""
    n_samples = (n_steps - 1) // ctrl_ratio + 1  # samples at k = m·ctrl_ratio < n_steps
    latest: list[dict[str, Any]] = [{} for _ in held_parts]
    outputs: list[Any] = [None] * len(held_parts)
    calls = [0] * len(held_parts)
    for m in range(0, n_samples, every):
        k = m * ctrl_ratio
        k_next = (m + every) * ctrl_ratio if m + every < n_samples else n_steps + 1
        t = k * h
        r_lo = -(-k // rec_ratio)  # the records of this segment: r_lo <= r < r_hi
        r_hi = (min(k_next, n_steps + 1) - 1) // rec_ratio + 1
        z_d, z_d_dot, z_d_ddot = (float(v) for v in refs[m])
        with np.errstate(invalid="ignore", over="ignore"):
            if single:
                finite = np.asarray([math.isfinite(sum(x[0].tolist()))])
            else:
                finite = np.isfinite(x).all(axis=1)
            bad = ~((np.abs(x[:, 6] - z_d) <= bound) & finite) & ~diverged
        if bad.any():
            diverged |= bad
            divergence_time[bad] = t
            for i in np.flatnonzero(bad & (index >= 0)).tolist():
                row = index[i]
                rec_x[row, r_lo:] = rec_u[row, r_lo:] = rec_cmd[row, r_lo:] = math.nan
                if rec_sig.shape[0]:
                    rec_sig[row, r_lo:] = math.nan
        if single and diverged[0]:
            break
        live = ~diverged
        for p, part in enumerate(held_parts):
            if m % part.every:
                continue
            rows = slice(None) if part.rows is None else part.rows
            if single:
                z, z_dot, phi, theta = (float(v) for v in x[0, (6, 7, 0, 2)])
                u1 = float(part.call(t, z, z_dot, phi, theta, z_d, z_d_dot, z_d_ddot))
            else:
                # diverged runs frozen at 0, as the pure-Python batch gives its laws
                frozen = np.where(diverged[rows, None], 0.0, x[rows])
                u1 = part.call(
                    t, frozen[:, 6], frozen[:, 7], frozen[:, 0], frozen[:, 2], z_d, z_d_dot,
                    z_d_ddot,
                )  # fmt: skip
                size = frozen.shape[0]
                u1 = np.broadcast_to(np.asarray(u1, dtype=float), (size,))
            law_state[rows, 0] = u1
            outputs[p] = u1
            calls[p] = m // part.every + 1
            latest[p] = part.law.signals()
        if r_hi > r_lo:
            for p, part in enumerate(held_parts):
                rows = np.arange(x.shape[0])[slice(None) if part.rows is None else part.rows]
                kept = index[rows] >= 0
                rows = rows[kept & live[rows]]
                for key, value in latest[p].items():
                    store = stores.get(key)
                    if store is None:
                        store = stores[key] = np.full((rows_kept.size, n_rec), math.nan)
                    if single:
                        if rows.size:
                            store[0, r_lo:r_hi] = float(value)
                        continue
                    size = (slice(None) if part.rows is None else part.rows).indices(x.shape[0])
                    count = len(range(*size))
                    value = np.broadcast_to(np.asarray(value, dtype=float), (count,))
                    start = size[0]
                    store[index[rows], r_lo:r_hi] = value[rows - start, None]
        if progress is not None:
            for s in range(-(-k // stride) * stride, min(k_next, n_steps), stride):
                progress(s / n_steps)
        advance(k, k_next)
    from quadanalysis.robustness.wrappers import MultiRate

    samples = n_samples
    if single and diverged[0]:  # the single run's calls stopped at its divergence
        samples = min(n_samples, -(-round(divergence_time[0] / h) // ctrl_ratio))
    for p, part in enumerate(held_parts):
        if type(part.law) is MultiRate and calls[p]:
            # as after the engine's calls (one per sample), the last inner output held
            part.law._count = samples
            part.law._held = outputs[p]


def _write_back(parts: list[_Part], state: np.ndarray, single: bool) -> None:
    # Leave each compiled law as the pure-Python engine would (its state after the last sample).
    for part in parts:
        if part.compiled is None:
            continue
        rows = slice(None) if part.rows is None else part.rows

        def value(column: int, rows: slice = rows) -> Any:
            return float(state[0, column]) if single else state[rows, column].copy()

        code, law = part.compiled[0], part.law
        if code == 1:
            law._integral = value(0)
            if law.derivative_filter is not None:
                law._filtered_derivative = value(1)
        elif code == 2:
            law._s = value(0)


def _signals(parts, stores, rec_sig, index, rows_kept, n, n_rec, single) -> dict[str, np.ndarray]:
    """Every key any law records over the kept runs, NaN on the runs of laws without it (as
    :meth:`StackedControllers.signals` gives them to the engine)."""
    names = {part.compiled[2] for part in parts if part.compiled is not None and part.compiled[2]}
    if len(parts) == 1 and not stores:
        name = parts[0].compiled[2] if parts[0].compiled is not None else None
        return {name: rec_sig} if name else {}
    out = dict(stores)
    owner = np.full(n, -1, dtype=np.int64)
    for p, part in enumerate(parts):
        owner[slice(None) if part.rows is None else part.rows] = p
    kept_owner = owner[rows_kept]
    for name in sorted(names):
        store = out.get(name)
        if store is None:
            store = out[name] = np.full((rows_kept.size, n_rec), math.nan)
        for p, part in enumerate(parts):
            if part.compiled is not None and part.compiled[2] == name:
                mine = kept_owner == p
                store[mine] = rec_sig[mine]
    return out
