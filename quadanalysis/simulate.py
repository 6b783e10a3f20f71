"""The sample-and-hold simulation engine and its result type (DESIGN.md section 6).

Each controller runs at its own sample time and its output is held while a fixed-step RK4
integrates the plant (default step 1 ms). Three paths give the same runs:

* compiled kernels (:mod:`quadanalysis.compiled`, numba, optional) for the hover plant with
  the PID, SMC and open-loop laws, and for the hover plant under any other law sampled slowly
  (the MPC: its law in Python at its samples, the plant compiled in between);
* without them, a float loop generated for the same laws (:func:`_run_hover_floats`);
* and for everything else the generic engine: one run on Python floats (numpy's per-call
  overhead dominates 2-element arrays), a batch of N runs the same code on arrays of shape
  (N,), one vectorized call.

Batches can reduce to metrics as they go and keep the traces of chosen runs only
(``record_runs``, ``metrics``).

A run diverges when the state stops being finite or the altitude error exceeds a bound; it is
then marked diverged (with the time), frozen, and recorded as NaN from that time on — never
raised as a crash and never plotted as if fine.
"""

from __future__ import annotations

import itertools
import json
import math
import os
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from quadanalysis import compiled
from quadanalysis import model as _model
from quadanalysis.atomic_files import write_bytes_atomically
from quadanalysis.budget import guard_simulation
from quadanalysis.compiled import online
from quadanalysis.controllers.base import AltitudeController
from quadanalysis.model import HOVER_STATE_NAMES, STATE_NAMES, Z_DOT_INDEX, Z_INDEX, full_rhs
from quadanalysis.params import QuadParams
from quadanalysis.references import Reference

__all__ = [
    "Plant",
    "HoverPlant",
    "FullPlant",
    "OpenLoop",
    "SimulationResult",
    "SimulationError",
    "simulate",
    "rk4_step",
]


#: What a real setting may be (``int | float`` would build a union at every check).
_REAL = (int, float)


class SimulationError(ValueError):
    """A simulation setting is invalid; the message names it, its value and what is allowed."""


def rk4_step(derivative: Any, t: float, x: tuple, h: float) -> tuple:
    """One classical Runge-Kutta step on a tuple of components.

    Parameters
    ----------
    derivative : callable (t, x) -> tuple
        Right-hand side on components (floats or arrays).
    t : float
        Time at the start of the step, s.
    x : tuple
        State components.
    h : float
        Step, s.
    """
    half = 0.5 * h
    k1 = derivative(t, x)
    k2 = derivative(t + half, tuple(xi + half * ki for xi, ki in zip(x, k1, strict=True)))
    k3 = derivative(t + half, tuple(xi + half * ki for xi, ki in zip(x, k2, strict=True)))
    k4 = derivative(t + h, tuple(xi + h * ki for xi, ki in zip(x, k3, strict=True)))
    sixth = h / 6.0
    return tuple(
        xi + sixth * (a + 2.0 * b + 2.0 * c + d)
        for xi, a, b, c, d in zip(x, k1, k2, k3, k4, strict=True)
    )


class Plant(ABC):
    """A plant the engine integrates: components in, components out.

    Subclasses hold their own (possibly off-nominal) parameters; the controller keeps its
    nominal model. Inputs arrive as the tuple (U1, U2, U3, U4) held over a plant step.
    """

    state_names: tuple[str, ...]
    z_index: int
    z_dot_index: int

    @property
    def n_states(self) -> int:
        return len(self.state_names)

    @abstractmethod
    def derivative(self, t: float, x: tuple, u: tuple) -> tuple:
        """ẋ on components for the held input u = (U1, U2, U3, U4)."""

    def step(self, t: float, x: tuple, u: tuple, h: float) -> tuple:
        """Advance by one RK4 step with u held."""
        return rk4_step(lambda tau, xi: self.derivative(tau, xi, u), t, x, h)

    def measure(self, x: tuple) -> tuple:
        """(z, ż, φ, θ) as the controller sees them."""
        return x[self.z_index], x[self.z_dot_index], 0.0, 0.0

    def uses_attitude_inputs(self) -> bool:
        """Whether U2..U4 act on this plant."""
        return False

    def describe(self) -> dict[str, Any]:
        return {"plant": type(self).__name__}


class HoverPlant(Plant):
    """Eq. (18): d/dt (z, ż) = (ż, g − U1/m), level attitude.

    ``mass`` may be an array of shape (N,) for a batch of off-nominal vehicles.
    """

    state_names = HOVER_STATE_NAMES
    z_index, z_dot_index = 0, 1

    def __init__(self, params: QuadParams, mass: Any = None) -> None:
        self.params = params
        self.mass = params.m if mass is None else mass
        self.g = params.g

    def derivative(self, t: float, x: tuple, u: tuple) -> tuple:
        return x[1], self.g - u[0] / self.mass

    def step(self, t: float, x: tuple, u: tuple, h: float) -> tuple:
        # RK4 on ż = a with a constant over the step reduces algebraically to this form
        # (the four stages collapse); a test checks it against the generic rk4_step.
        acceleration = self.g - u[0] / self.mass
        z, z_dot = x
        return z + h * z_dot + (0.5 * h * h) * acceleration, z_dot + h * acceleration

    def describe(self) -> dict[str, Any]:
        return {"plant": "hover (eq. 18)"}


class FullPlant(Plant):
    """The 6-DOF model, eqs (8)-(10), (13)-(15), with a constant relative rotor speed Ω_r."""

    state_names = STATE_NAMES
    z_index, z_dot_index = Z_INDEX, Z_DOT_INDEX

    def __init__(self, params: QuadParams, omega_r: float = 0.0, kinematics: str = "paper") -> None:
        self.params = params
        self.omega_r = omega_r
        # "exact": slots 1, 3, 5 are body rates (quadanalysis.model docstring)
        self.kinematics = _model.check_kinematics(kinematics)

    def derivative(self, t: float, x: tuple, u: tuple) -> tuple:
        return full_rhs(x, u[0], u[1], u[2], u[3], self.params, self.omega_r, self.kinematics)

    def measure(self, x: tuple) -> tuple:
        return x[Z_INDEX], x[Z_DOT_INDEX], x[0], x[2]

    def uses_attitude_inputs(self) -> bool:
        return True

    def describe(self) -> dict[str, Any]:
        out = {"plant": "6-DOF (eqs 8-10, 13-15)", "omega_r": self.omega_r}
        if self.kinematics != "paper":  # paper runs keep their settings record unchanged
            out["kinematics"] = self.kinematics
        return out


class OpenLoop(AltitudeController):
    """A constant collective thrust U1 (N): the open-loop runs of Figure 3."""

    name = "open-loop"

    def __init__(self, params: QuadParams, thrust: float, sample_time: float = 1e-3) -> None:
        if not (isinstance(thrust, int | float) and math.isfinite(thrust)):
            raise SimulationError(f"thrust={thrust!r} is invalid: must be a finite number (N)")
        self.thrust = float(thrust)
        super().__init__(params, sample_time)

    def reset(self, batch_size: int | None = None) -> None:
        self.batch_size = batch_size

    def altitude_thrust(self, t, z, z_dot, phi, theta, z_d, z_d_dot, z_d_ddot):
        if self.batch_size is None:
            return self.thrust
        return np.full(self.batch_size, self.thrust)

    def settings(self) -> dict[str, Any]:
        return {"thrust": self.thrust, "sample_time": self.sample_time}


def _integer_ratio(long: float, short: float, long_name: str, short_name: str) -> int:
    ratio = round(long / short)
    if ratio < 1 or abs(ratio * short - long) > 1e-9 * max(long, 1.0):
        raise SimulationError(
            f"{long_name}={long!r} is invalid: must be a whole multiple of {short_name}={short!r}"
        )
    return ratio


@dataclass
class SimulationResult:
    """Recorded time series of one run or a batch of runs.

    Attributes
    ----------
    t : ndarray (K,)
        Record times, s.
    state : ndarray (K, n) or (N, K, n)
        Plant state at the record times (NaN after divergence).
    u : ndarray (K, 4) or (N, K, 4)
        Input applied over the interval starting at each record time (after saturation), N.
    u1_commanded : ndarray (K,) or (N, K)
        U1 the controller asked for, before saturation, N.
    reference : ndarray (K, 3)
        (z_d, ż_d, z̈_d) evaluated at the record times: the true reference, so that tracking
        errors of a slowly sampled controller (the MPC at 50 ms) are measured against the
        reference itself, not against its sampled-and-held copy.
    diverged : bool or ndarray (N,)
    divergence_time : float or ndarray (N,)
        s; NaN where the run did not diverge.
    signals : dict of ndarray (K,) or (N, K)
        Controller-internal signals (``s`` for the SMC, ``solver_status`` for the MPC).
    peak_thrust, control_total_variation, time_at_limit : float or ndarray (N,)
        Accumulated at every controller sample (exact, whatever the record step): max U1 (N),
        Σ|ΔU1| (N), time with U1 at a thrust limit (s).
    solver_failures, solver_inaccurate : int or ndarray (N,)
        The MPC's rejected solves and its solves accepted but counted as inaccurate (0 for
        the other laws).
    measurement_faults : int or ndarray (N,)
        Controller samples whose measurement was not finite (a sensor fault: the controller
        held its last finite measurement; :mod:`quadanalysis.controllers.base`).
    metrics : dict or None
        With ``simulate(metrics=True)``: the response metrics folded in at every plant step
        as the run went (:data:`quadanalysis.compiled.online.ONLINE_METRIC_KEYS`, the
        definitions and units of :func:`quadanalysis.metrics.response_metrics`), a float or
        an (N,) array each.
    recorded_runs : ndarray of int or None
        The batch runs whose traces are in ``state``, ``u``, ``u1_commanded`` and
        ``signals`` (row i holds run ``recorded_runs[i]``); None: every run.
    engine : str
        ``"compiled"`` or ``"python"``: the path that ran (both give the same numbers).
    """

    t: np.ndarray
    state: np.ndarray
    u: np.ndarray
    u1_commanded: np.ndarray
    reference: np.ndarray
    state_names: tuple[str, ...]
    z_index: int
    diverged: Any
    divergence_time: Any
    signals: dict[str, np.ndarray]
    peak_thrust: Any
    control_total_variation: Any
    time_at_limit: Any
    controller: str
    controller_settings: dict[str, Any]
    params: QuadParams
    plant: dict[str, Any]
    plant_step: float
    controller_step: float
    record_step: float
    thrust_limits: tuple[float, float] | None
    scenario: str = ""
    solver_failures: Any = 0
    measurement_faults: Any = 0
    extra: dict[str, Any] = field(default_factory=dict)
    solver_inaccurate: Any = 0
    metrics: dict[str, Any] | None = None
    recorded_runs: np.ndarray | None = None
    engine: str = "python"

    @property
    def batch_size(self) -> int | None:
        if self.recorded_runs is not None:
            return int(np.size(self.diverged))
        return None if self.state.ndim == 2 else self.state.shape[0]

    @property
    def z(self) -> np.ndarray:
        """z, m (down)."""
        return self.state[..., self.z_index]

    @property
    def z_dot(self) -> np.ndarray:
        """ż, m/s (down)."""
        return self.state[..., self.z_index + 1]

    @property
    def altitude(self) -> np.ndarray:
        """Altitude h = −z, m (up)."""
        return 0.0 - self.z  # 0 − z, not −z: no "-0.0" in files

    @property
    def z_ref(self) -> np.ndarray:
        return self.reference[:, 0]

    @property
    def altitude_ref(self) -> np.ndarray:
        return 0.0 - self.reference[:, 0]

    @property
    def u1(self) -> np.ndarray:
        """Applied collective thrust, N."""
        return self.u[..., 0]

    def run(self, index: int) -> SimulationResult:
        """Run ``index`` of a batch as a single-run result."""
        if self.batch_size is None:
            raise ValueError("run() applies to batch results only")
        row = index
        if self.recorded_runs is not None:
            found = np.flatnonzero(self.recorded_runs == index)
            if found.size == 0:
                raise ValueError(
                    f"run index={index!r} has no recorded trace: recorded_runs holds "
                    f"{self.recorded_runs.tolist()[:10]}"
                )
            row = int(found[0])

        def pick(value: Any) -> Any:
            return value[index] if isinstance(value, np.ndarray) and value.ndim >= 1 else value

        return SimulationResult(
            t=self.t,
            state=self.state[row],
            u=self.u[row],
            u1_commanded=self.u1_commanded[row],
            reference=self.reference,
            state_names=self.state_names,
            z_index=self.z_index,
            diverged=bool(self.diverged[index]),
            divergence_time=float(self.divergence_time[index]),
            signals={k: v[row] for k, v in self.signals.items()},
            peak_thrust=float(self.peak_thrust[index]),
            control_total_variation=float(self.control_total_variation[index]),
            time_at_limit=float(self.time_at_limit[index]),
            controller=self.controller,
            controller_settings=self.controller_settings,
            params=self.params,
            plant=self.plant,
            plant_step=self.plant_step,
            controller_step=self.controller_step,
            record_step=self.record_step,
            thrust_limits=self.thrust_limits,
            scenario=self.scenario,
            solver_failures=int(pick(np.asarray(self.solver_failures))),
            measurement_faults=int(pick(np.asarray(self.measurement_faults))),
            extra=dict(self.extra),
            solver_inaccurate=int(pick(np.asarray(self.solver_inaccurate))),
            metrics=None
            if self.metrics is None
            else {k: float(np.asarray(v)[index]) for k, v in self.metrics.items()},
            engine=self.engine,
        )

    def columns(self) -> dict[str, np.ndarray]:
        """The time series of a single run as named columns (the CSV layout)."""
        if self.batch_size is not None:
            raise ValueError("columns() applies to single runs; use run(i) on a batch")
        columns: dict[str, np.ndarray] = {
            "t": self.t,
            "z": self.z,
            "z_dot": self.z_dot,
            "altitude": self.altitude,
            "z_ref": self.z_ref,
            "z_ref_dot": self.reference[:, 1],
            "z_ref_ddot": self.reference[:, 2],
            "U1": self.u1,
            "U1_commanded": self.u1_commanded,
        }
        if self.state.shape[-1] > 2:
            for i, name in enumerate(self.state_names):
                if name not in columns:
                    columns[name] = self.state[:, i]
            for i, name in enumerate(("U2", "U3", "U4"), start=1):
                columns[name] = self.u[:, i]
        columns.update(self.signals)
        return columns

    def to_csv(self, path: str | os.PathLike) -> Path:
        """Write the single run's time series as CSV (written to a temporary file, then moved
        into place). Columns: t, z, z_dot, altitude, z_ref, z_ref_dot, z_ref_ddot, U1,
        U1_commanded, then the other states and controller signals."""
        path = Path(path)
        write_bytes_atomically(path, self.csv_text().encode("utf-8"), make_parent=True)
        return path

    def csv_text(self) -> str:
        """The CSV that :meth:`to_csv` writes, as text (header line, one line per record)."""
        columns = self.columns()
        names = list(columns)
        data = np.column_stack([np.asarray(columns[n], dtype=float) for n in names])
        lines = [",".join(names)]
        lines.extend(",".join(_format_float(v) for v in row) for row in data)
        return "\n".join(lines) + "\n"

    def summary(self) -> dict[str, Any]:
        """Flags and accumulated figures (no time series), JSON-ready; with ``metrics``
        when the run computed them online."""
        extra = {} if self.metrics is None else {"metrics": self.metrics}
        return _jsonable(
            {
                **extra,
                "controller": self.controller,
                "scenario": self.scenario,
                "diverged": self.diverged,
                "divergence_time": self.divergence_time,
                "peak_thrust": self.peak_thrust,
                "control_total_variation": self.control_total_variation,
                "time_at_limit": self.time_at_limit,
                "solver_failures": self.solver_failures,
                "solver_inaccurate": self.solver_inaccurate,
                "measurement_faults": self.measurement_faults,
                "plant": self.plant,
                "plant_step": self.plant_step,
                "controller_step": self.controller_step,
                "record_step": self.record_step,
                "thrust_limits": self.thrust_limits,
                "controller_settings": self.controller_settings,
                "vehicle": self.params.to_dict(),
            }
        )

    def to_dict(self, series: bool = True) -> dict[str, Any]:
        """JSON-ready dict: :meth:`summary` plus (for single runs) the time series; NaN → null."""
        out = self.summary()
        if series and self.batch_size is None:
            out["series"] = {k: _jsonable(np.asarray(v)) for k, v in self.columns().items()}
        return out


def _format_float(value: float) -> str:
    if not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    return repr(float(value))


def _jsonable(value: Any) -> Any:
    """Plain JSON types; non-finite floats become None (strict JSON has no NaN)."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return [_jsonable(v) for v in value.tolist()]
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        value = float(value)
        return value if math.isfinite(value) else None
    return value


def dumps_strict(data: Any) -> str:
    """Strict JSON text (no NaN/Infinity tokens), sorted keys, stable formatting."""
    return json.dumps(_jsonable(data), indent=2, sort_keys=True, allow_nan=False)


def _resolve_limits(
    saturate: bool, thrust_limits: tuple[float, float] | None, params: QuadParams
) -> tuple[float, float] | None:
    if thrust_limits is not None:
        low, high = (float(v) for v in thrust_limits)
        if not (math.isfinite(low) and math.isfinite(high) and low < high):
            raise SimulationError(
                f"thrust_limits={thrust_limits!r} is invalid: must be finite with low < high (N)"
            )
        return low, high
    if saturate:
        return 0.0, float(params.U1_max)
    return None


def simulate(
    controller: AltitudeController,
    reference: Any,
    duration: float,
    *,
    plant: Plant | None = None,
    x0: Any = None,
    batch_size: int | None = None,
    plant_step: float = 1e-3,
    record_step: float | None = None,
    saturate: bool = False,
    thrust_limits: tuple[float, float] | None = None,
    divergence_bound: float = 100.0,
    scenario: str = "",
    progress: Callable[[float], None] | None = None,
    jit: bool | None = None,
    record_runs: Any = None,
    metrics: bool = False,
    settling_band: float = 0.02,
) -> SimulationResult:
    """Simulate a closed loop with sample-and-hold control and RK4 on the plant.

    Parameters
    ----------
    controller : AltitudeController
        Called every ``controller.sample_time`` s; its output is held in between.
    reference : callable t -> (z_d, ż_d, z̈_d)
        Evaluated once, vectorized, at the controller sample times (and held).
    duration : float
        Simulated time, s; rounded up to a whole number of plant steps.
    plant : Plant, optional
        Default: the hover model eq. (18) with the controller's vehicle.
    x0 : array (n,) or (N, n), optional
        Initial state; default rest at z = 0.
    batch_size : int, optional
        Run N copies in one vectorized call (with ``x0`` of shape (n,) broadcast to all).
    plant_step : float
        RK4 step, s (default 1 ms); the controller sample time must be a whole multiple of it.
    record_step : float, optional
        Record interval, s (default: the plant step); a whole multiple of the plant step.
    saturate : bool
        Clamp U1 to 0 ≤ U1 ≤ U1_max of the plant's vehicle (the paper's figures run without).
    thrust_limits : (low, high), optional
        Explicit limits, N (implies saturation).
    divergence_bound : float
        A run whose |z − z_d| exceeds this (m), or whose state is non-finite, is diverged.
    scenario : str
        Name recorded in the result.
    progress : callable(float), optional
        Batch runs only: called with the fraction of the run done (0 to 1) about every 5 % of
        the simulated time, for progress bars on long campaigns. Single runs are too short.
    jit : bool, optional
        Use the compiled kernels (:mod:`quadanalysis.compiled`) where they cover the run:
        None (default) reads the environment variable ``QUADANALYSIS_JIT`` (on unless 0),
        False forces the pure-Python engine. Without numba the pure-Python engine runs.
    record_runs : sequence of int, optional
        Batch runs only: the runs whose traces are kept (default all); ``()`` keeps none, for
        a batch that reduces to ``metrics`` (memory then linear in N and independent of the
        duration). The result's ``recorded_runs`` says which.
    metrics : bool
        Fold the response metrics in at every plant step as the run goes (result field
        ``metrics``; see :mod:`quadanalysis.compiled.online`).
    settling_band : float
        Settling band of the online metrics, fraction of the step in (0, 1).

    Returns
    -------
    SimulationResult
    """
    plant = plant if plant is not None else HoverPlant(controller.params)
    plant_params = getattr(plant, "params", controller.params)
    limits = _resolve_limits(saturate, thrust_limits, plant_params)
    _check_positive("duration", duration)
    _check_positive("plant_step", plant_step)
    if not (isinstance(divergence_bound, _REAL) and divergence_bound > 0):
        raise SimulationError(
            f"divergence_bound={divergence_bound!r} is invalid: must be > 0 (m; inf allowed)"
        )
    ctrl_ratio = _integer_ratio(
        controller.sample_time, plant_step, "controller sample time", "plant_step"
    )
    record_step = plant_step if record_step is None else record_step
    _check_positive("record_step", record_step)
    rec_ratio = _integer_ratio(record_step, plant_step, "record_step", "plant_step")
    # A duration that is not a whole number of plant steps is rounded up (the run ends less
    # than one plant step late) so that any controller sample time can be used.
    n_steps = math.ceil(duration / plant_step - 1e-9)
    n_states = plant.n_states
    x0 = np.zeros(n_states) if x0 is None else np.asarray(x0, dtype=float)
    if x0.shape[-1] != n_states or x0.ndim > 2:
        raise SimulationError(f"x0 has shape {x0.shape}; the plant has {n_states} states")
    if x0.ndim == 2:
        if batch_size is not None and batch_size != x0.shape[0]:
            raise SimulationError(f"batch_size={batch_size!r} disagrees with x0 rows {x0.shape[0]}")
        batch_size = x0.shape[0]
    if batch_size is not None and (not isinstance(batch_size, int) or batch_size < 1):
        raise SimulationError(f"batch_size={batch_size!r} is invalid: must be an integer >= 1")
    record_rows = _record_rows(record_runs, batch_size)
    if not isinstance(metrics, bool):
        raise SimulationError(f"metrics={metrics!r} is invalid: must be True or False")
    if jit is not None and not isinstance(jit, bool):
        raise SimulationError(f"jit={jit!r} is invalid: must be None, True or False")
    # before anything is allocated
    # only the recorded runs keep traces (a metrics-only batch keeps none)
    kept = batch_size if record_rows is None else max(1, len(record_rows))
    guard_simulation(n_steps, rec_ratio, kept, n_states,
                     (f"duration={duration!r}", f"plant_step={plant_step!r}",
                      f"record_step={record_step!r}"))  # fmt: skip

    n_ctrl = n_steps // ctrl_ratio + 1
    t_ctrl, ref_ctrl = _reference_grid(reference, n_ctrl, controller.sample_time)
    if hasattr(controller, "set_preview"):
        controller.set_preview(reference)
    controller.reset(batch_size)

    n_rec = n_steps // rec_ratio + 1
    if n_rec == n_ctrl and record_step == controller.sample_time:
        # Same grid: one evaluation serves the held reference and the record (and the
        # memory a long run touches, which costs as much as the run itself, is halved).
        t_rec, ref_rec = t_ctrl, ref_ctrl
    else:
        t_rec, ref_rec = _reference_grid(reference, n_rec, record_step)
    z_ref, z_ref_dot = ref_ctrl[:, 0], ref_ctrl[:, 1]
    metric_setup = None
    if metrics:
        z_rec = np.ascontiguousarray(ref_rec[:, 0])
        q = online.parameters(z_rec, record_step, plant_params.hover_thrust, limits, settling_band)
        metric_setup = (z_rec, q)
    options = dict(
        controller=controller,
        plant=plant,
        x0=x0,
        batch_size=batch_size,
        n_steps=n_steps,
        plant_step=plant_step,
        ctrl_ratio=ctrl_ratio,
        rec_ratio=rec_ratio,
        record_step=record_step,
        limits=limits,
        bound=float(divergence_bound),
        progress=progress,
        record_rows=record_rows,
        metric_setup=metric_setup,
    )
    recorded = None
    use_kernels = compiled.enabled(jit)
    if use_kernels and batch_size is None and metric_setup is None:
        # one run of a law and plant the hover kernels cover, else None
        recorded = compiled.run_hover_single(
            controller, plant, x0, n_steps, plant_step, ctrl_ratio, rec_ratio, record_step,
            ref_ctrl, limits, float(divergence_bound),
        )  # fmt: skip
    spec = compiled.law_spec(controller, plant) if recorded is None else None
    if use_kernels and recorded is None:
        if spec is not None:
            recorded = compiled.run_hover(spec=spec, references=ref_ctrl, **options)
        elif type(plant) is HoverPlant:
            if ctrl_ratio >= compiled.HELD_MIN_RATIO:
                recorded = compiled.run_hover_held(references=ref_ctrl, **options)
        else:
            # the 6-DOF plants (compiled.sixdof), else the robustness plant and wrappers
            # (compiled.uncertain); each None for what it does not cover
            full_spec = compiled.full_spec(controller, plant)
            if full_spec is not None:
                recorded = compiled.run_full(spec=full_spec, references=ref_ctrl, **options)
            else:
                recorded = compiled.run_uncertain(references=ref_ctrl, **options)
    engine_name = "compiled" if recorded is not None else "python"
    if (
        recorded is None
        and spec is not None
        and _FLOAT_LOOP
        and batch_size is None
        and metric_setup is None
        and np.ndim(plant.mass) == 0
        and n_steps >= 1  # a run shorter than half a plant step: the generic engine's sample
    ):
        lean = (
            _LEAN_LOOP
            and ctrl_ratio == 1
            and rec_ratio == 1
            and limits is None
            and (spec[0] == 2 or (spec[0] == 1 and not spec[1][5] and spec[1][7] == 0.0))
        )
        run_floats = _run_hover_lean if lean else _run_hover_floats
        extra = (
            {"reference_arrays": (z_ref, z_ref_dot, ref_ctrl[:, 2])}
            if lean
            else {"ctrl_ratio": ctrl_ratio, "rec_ratio": rec_ratio, "limits": limits}
        )
        recorded = run_floats(
            **extra,
            spec=spec,
            controller=controller,
            plant=plant,
            x0=x0,
            n_steps=n_steps,
            plant_step=plant_step,
            references=_reference_lists(reference, n_ctrl, controller.sample_time, ref_ctrl),
            bound=float(divergence_bound),
        )
    if recorded is None:
        engine = _run_single if batch_size is None else _run_batch
        recorded = engine(
            references=_reference_lists(reference, n_ctrl, controller.sample_time, ref_ctrl),
            **options,
        )
    metric_rows = recorded.pop("metric_rows", None)
    online_metrics = None
    if metric_setup is not None:
        online_metrics = online.finish(
            metric_rows,
            metric_setup[1],
            recorded["diverged"],
            n_rec,
            record_step,
            batch_size is None,
        )
    return SimulationResult(
        t=t_rec,
        reference=ref_rec,
        state_names=plant.state_names,
        z_index=plant.z_index,
        controller=controller.name,
        controller_settings=controller.settings(),
        params=plant_params,
        plant=plant.describe(),
        plant_step=plant_step,
        controller_step=controller.sample_time,
        record_step=record_step,
        thrust_limits=limits,
        scenario=scenario,
        solver_failures=getattr(controller, "solver_failures", 0),
        solver_inaccurate=getattr(controller, "solver_inaccurate", 0),
        measurement_faults=_copy_count(getattr(controller, "measurement_faults", 0)),
        metrics=online_metrics,
        recorded_runs=record_rows,
        engine=engine_name,
        **recorded,
    )


_REFERENCE_CHUNK = 4096
#: Single runs the kernels cover take the specialised float loop when nothing is compiled
#: (tests switch it off to compare it with the generic loop).
_FLOAT_LOOP = True
#: Of those, the ones sampled and recorded every plant step without thrust limits take the
#: leaner loop (tests switch it off to compare it with the float loop).
_LEAN_LOOP = True


def _times(n: int, step: float) -> np.ndarray:
    """k·step for k = 0..n-1, s (the values of ``np.arange(n) * step``, one array)."""
    t = np.arange(n, dtype=float)
    t *= step
    return t


_GRID_CACHE: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
_GRID_CACHE_ENTRIES = 8
_GRID_CACHE_MAX_SAMPLES = 200_001  # 200 s at 1 ms: at most ~50 MB kept


def _reference_grid(reference: Any, n: int, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Times k·step (k < n, s) and the reference table there, both read-only.

    A :class:`~quadanalysis.references.Reference` is a frozen value, so the pair is kept for
    the next run on the same grid (repeated runs of a scenario, campaigns): evaluating the
    reference and touching fresh memory for it cost as much as a compiled 20 s run. Other
    callables are evaluated every time.
    """
    key = (reference, n, float(step)) if _is_reference(reference) else None
    cached = _GRID_CACHE.get(key) if key is not None else None
    if cached is not None:
        return cached
    t = _times(n, step)
    table = _reference_table(reference, t)
    t.setflags(write=False)
    table.setflags(write=False)
    if key is not None and n <= _GRID_CACHE_MAX_SAMPLES:
        if len(_GRID_CACHE) >= _GRID_CACHE_ENTRIES:
            _GRID_CACHE.pop(next(iter(_GRID_CACHE)))
        _GRID_CACHE[key] = (t, table)
    return t, table


_LIST_CACHE: dict[tuple, tuple[list, list, list]] = {}
#: Classes found to be References: isinstance against the abstract class runs
#: ABCMeta.__instancecheck__, a Python frame, on every run.
_REFERENCE_CLASSES: set[type] = set()


def _is_reference(reference: Any) -> bool:
    """``isinstance(reference, Reference)``, remembered per class."""
    kind = type(reference)
    if kind in _REFERENCE_CLASSES:
        return True
    if isinstance(reference, Reference):
        _REFERENCE_CLASSES.add(kind)
        return True
    return False


def _reference_lists(
    reference: Any, n: int, step: float, table: np.ndarray
) -> tuple[list, list, list]:
    """(z_d, ż_d, z̈_d) of ``table`` as lists of floats, for the Python loops; kept beside
    :func:`_reference_grid`'s table for a frozen reference (three ``tolist`` of a 20 s run at
    1 ms cost a tenth of the run). The loops only read them."""
    key = (reference, n, float(step)) if _is_reference(reference) else None
    cached = _LIST_CACHE.get(key) if key is not None else None
    if cached is not None:
        return cached
    lists = (table[:, 0].tolist(), table[:, 1].tolist(), table[:, 2].tolist())
    if key is not None and n <= _GRID_CACHE_MAX_SAMPLES:
        if len(_LIST_CACHE) >= _GRID_CACHE_ENTRIES:
            _LIST_CACHE.pop(next(iter(_LIST_CACHE)))
        _LIST_CACHE[key] = lists
    return lists


def _reference_table(reference: Any, t: np.ndarray) -> np.ndarray:
    """(z_d, ż_d, z̈_d) at the times ``t`` as the columns of a (K, 3) array.

    Evaluated in chunks: the reference's temporaries then stay small enough to be reused
    from the allocator's free lists, where whole-length ones would be fresh pages each run
    (on a 20 s run at 1 ms their page faults cost as much as the compiled run itself).
    """
    table = np.empty((t.size, 3))
    for start in range(0, t.size, _REFERENCE_CHUNK):
        rows = table[start : start + _REFERENCE_CHUNK]
        for column, values in enumerate(reference(t[start : start + _REFERENCE_CHUNK])):
            rows[:, column] = values
    return table


def _record_rows(record_runs: Any, batch_size: int | None) -> np.ndarray | None:
    if record_runs is None:
        return None
    if batch_size is None:
        raise SimulationError(
            f"record_runs={record_runs!r} is invalid: applies to batches only (give batch_size)"
        )
    try:
        rows = np.asarray(record_runs, dtype=np.int64).reshape(-1)
    except (TypeError, ValueError):
        rows = None
    if (
        rows is None
        or np.any(rows < 0)
        or np.any(rows >= batch_size)
        or np.unique(rows).size != rows.size
        or not np.all(np.asarray(record_runs, dtype=float).reshape(-1) == rows)
    ):
        raise SimulationError(
            f"record_runs={record_runs!r} is invalid: must be distinct run indices in "
            f"0..{batch_size - 1}"
        )
    return np.sort(rows)


def _copy_count(value: Any) -> Any:
    """A controller's count as the result keeps it (the controller's is reset next run)."""
    return value.copy() if isinstance(value, np.ndarray) else int(value)


def _check_positive(name: str, value: Any) -> None:
    if not (isinstance(value, _REAL) and math.isfinite(value) and value > 0):
        raise SimulationError(f"{name}={value!r} is invalid: must be a finite number > 0")


_LAWS_FLOAT = {
    # The law of one sample in plain floats, each as its class computes it (same order of
    # operations, so the same numbers): PID.altitude_thrust, SMC.altitude_thrust on the level
    # hover plant (cos φ cos θ = 1), OpenLoop.
    "pid-plain": """
error = z - z_d
integral = integral + ki_dt * error
u1_cmd = hover + kp * error + kd * (z_dot - z_ref_dots[J]) + integral
signal = integral
""",
    "pid": """
error = z - z_d
error_rate = z_dot - z_ref_dots[J]
if filtered:
    if filtered_rate is None:
        filtered_rate = error_rate
    filtered_rate = filtered_rate + dt / (tf + dt) * (error_rate - filtered_rate)
    error_rate = filtered_rate
new_integral = integral + ki * dt * error
u1_cmd = hover + kp * error + kd * error_rate + new_integral
if aw == 1.0:
    if (u1_cmd > aw_high and error > 0) or (u1_cmd < aw_low and error < 0):
        new_integral = integral
    u1_cmd = hover + kp * error + kd * error_rate + new_integral
elif aw == 2.0:
    saturated = min(max(u1_cmd, aw_low), aw_high)
    new_integral = new_integral + dt * (saturated - u1_cmd) / tt
integral = signal = new_integral
""",
    "smc": """
error = z - z_d
error_rate = z_dot - z_ref_dots[J]
s = error_rate + c * error
SWITCH
u1_cmd = (mass_nominal / 1.0) * (kb * s + ka * sw + c * error_rate + g_nominal - z_ref_ddots[J])
signal = s
""",
    "constant": """
u1_cmd = kp
""",
}
_SWITCH_FLOAT = {
    0.0: "sw = (s > 0.0) * 1.0 - (s < 0.0) * 1.0",
    1.0: "sw = min(max(s / phi, -1.0), 1.0)",
    2.0: "sw = tanh(s / phi)",
}
_FLOAT_LOOPS: dict[tuple, Any] = {}


def _indent(text: str, spaces: int) -> str:
    return "".join(" " * spaces + line + "\n" for line in text.strip("\n").splitlines())


def _float_loop(law: str, switch: float, limited: bool, every_ctrl: bool, every_rec: bool):
    """The run loop specialised (as source, compiled once) for a law and the run's layout:
    branches that are decided before the run are left out of the per-step code."""
    key = (law, switch, limited, every_ctrl, every_rec)
    loop = _FLOAT_LOOPS.get(key)
    if loop is not None:
        return loop
    index = "k" if every_ctrl else "j"
    law_code = (
        _LAWS_FLOAT[law]
        .replace("SWITCH", _SWITCH_FLOAT.get(switch, ""))
        .replace("[J]", f"[{index}]")
    )
    diverge = "diverged, divergence_time = True, k * h\nbreak"
    control = (
        f"z_d = z_refs[{index}]\n"
        "if not (abs(z - z_d) <= bound and isfinite(z + z_dot)):\n"
        + _indent(diverge, 4)
        + law_code.strip("\n")
        + "\n"
    )
    if limited:
        control += (
            "previous = u1\n"
            "u1 = low if u1_cmd < low else (high if u1_cmd > high else u1_cmd)\n"
            "if k:\n    variation += abs(u1 - previous)\n"
            "if u1 - low <= limit_tolerance or high - u1 <= limit_tolerance:\n"
            "    at_limit += ctrl_dt\n"
        )
    else:
        control += "if k:\n    variation += abs(u1_cmd - u1)\nu1 = u1_cmd\n"
    control += "if u1 > peak:\n    peak = u1\n"
    check = f"if not (abs(z - z_refs[{index}]) <= bound and isfinite(z + z_dot)):\n" + _indent(
        diverge, 4
    )
    record = "record_z(z)\nrecord_z_dot(z_dot)\nrecord_cmd(u1_cmd)\nrecord_signal(signal)\n"
    if limited:  # else the applied U1 is the commanded one
        record += "record_u1(u1)\n"
    body = ""
    if every_ctrl:
        body += control
    else:
        body += "if phase_c == 0:\n" + _indent(control, 4)
        body += ("else:\n" if every_rec else "elif phase_r == 0:\n") + _indent(check, 4)
    body += record if every_rec else "if phase_r == 0:\n" + _indent(record, 4)
    body += (
        "acceleration = g - u1 / m\n"
        "z, z_dot = z + h * z_dot + half_h2 * acceleration, z_dot + h * acceleration\n"
    )
    if not every_ctrl:
        body += "phase_c += 1\nif phase_c == ctrl_ratio:\n    phase_c = 0\n    j += 1\n"
    if not every_rec:
        body += "phase_r += 1\nif phase_r == rec_ratio:\n    phase_r = 0\n"
    final_index = "n_steps" if every_ctrl else "j"
    final = (
        f"if not (abs(z - z_refs[{final_index}]) <= bound and isfinite(z + z_dot)):\n"
        "    diverged, divergence_time = True, n_steps * h\n"
        + ("else:\n" if every_rec else "elif phase_r == 0:\n")
        + _indent(record, 4)
    )
    source = (
        "def run(z, z_dot, n_steps, ctrl_ratio, rec_ratio, z_refs, z_ref_dots, z_ref_ddots,\n"
        "        parameters, bound, low, high, limit_tolerance, ctrl_dt, m, g, h, isfinite,\n"
        "        tanh):\n"
        + _indent(
            "kp, ki, kd, dt, hover, filtered, tf, aw, aw_low, aw_high, tt = parameters\n"
            "ka, kb, c, phi, mass_nominal, g_nominal = kp, ki, kd, hover, filtered, tf\n"
            "ki_dt = ki * dt\n"
            "half_h2 = 0.5 * h * h\n"
            "integral = 0.0\nfiltered_rate = None\nsignal = 0.0\n"
            "zs, z_dots, u1s, commanded, signals = [], [], [], [], []\n"
            "record_z, record_z_dot = zs.append, z_dots.append\n"
            "record_u1, record_cmd, record_signal = u1s.append, commanded.append, "
            "signals.append\n"
            "u1 = u1_cmd = 0.0\npeak = -math.inf\nvariation = 0.0\nat_limit = 0.0\n"
            "diverged = False\ndivergence_time = math.nan\n"
            "phase_c = phase_r = j = 0\n"
            "for k in range(n_steps):\n"
            + _indent(body, 4)
            + "else:\n"
            + _indent(final, 4)
            + "return (zs, z_dots, u1s, commanded, signals, peak, variation, at_limit,\n"
            "        diverged, divergence_time, integral, filtered_rate, signal)\n",
            4,
        )
    )
    namespace: dict[str, Any] = {"math": math}
    exec(compile(source, f"<float loop {key}>", "exec"), namespace)  # noqa: S102
    loop = _FLOAT_LOOPS[key] = namespace["run"]
    return loop


_LEAN_LAWS = {
    # The law as in _LAWS_FLOAT, ending with the commanded U1 in ``u1``: the one number per
    # step the loop records (the state and the law's signals follow from it afterwards).
    "pid-plain": """
error = z - z_d
integral = integral + ki_dt * error
u1 = hover + kp * error + kd * (z_dot - z_d_dot) + integral
""",
    "smc": """
error = z - z_d
error_rate = z_dot - z_d_dot
s = error_rate + c * error
SWITCH
u1 = mass_over_one * (kb * s + ka * sw + c * error_rate + g_nominal - z_d_ddot)
""",
}
_LEAN_SWITCH = {
    # _SWITCH_FLOAT's functions without a call: the same value for every s, NaN included
    # (sgn: 0 for NaN as (s > 0) − (s < 0); sat: min(max(x, −1), 1) keeps x unless a bound
    # compares beyond it, NaN kept). tanh stays math.tanh, whose value numpy may not repeat.
    0.0: "sw = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)",
    1.0: "sw = s / phi\nsw = -1.0 if sw < -1.0 else (1.0 if sw > 1.0 else sw)",
    2.0: "sw = tanh(s / phi)",
}
#: Plant steps between the lean loop's looks at the state (a run that has left the band stops
#: within this many steps; the exact step is found afterwards).
_LEAN_CHUNK = 1024
_LEAN_LOOPS: dict[tuple, Any] = {}


def _lean_loop(law: str, switch: float, still: bool = False):
    """The float loop of a run sampled and recorded every plant step without thrust limits
    (the paper's runs), leaner than :func:`_float_loop`'s: the references by iteration, the
    switching function inline, one record a step (the commanded U1, appended) and no
    divergence test per step.

    The state, the law's signal and the step at which the run diverged follow from the
    recorded U1 afterwards (:func:`_run_hover_lean`). Past a divergence the loop goes on with
    whatever the floats become (overflow gives ±inf, then NaN, and never raises in these
    operations), so it only looks at the state once every :data:`_LEAN_CHUNK` steps, to stop
    a run that has gone out of the band instead of finishing it for nothing.

    ``still``: the reference's ż_d (and for the SMC z̈_d) are +0.0 at every step (a set
    point: the steps and holds of the paper's runs). x − (+0.0) is x for every float (−0.0
    and NaN included), so the loop leaves those subtractions out and walks z_d alone; the
    same numbers to the bit.
    """
    key = (law, switch, still)
    loop = _LEAN_LOOPS.get(key)
    if loop is not None:
        return loop
    law_code = _LEAN_LAWS[law].replace("SWITCH", _LEAN_SWITCH.get(switch, ""))
    if still:
        law_code = law_code.replace("(z_dot - z_d_dot)", "z_dot")
        law_code = law_code.replace("z_dot - z_d_dot", "z_dot").replace(" - z_d_ddot", "")
        assert "z_d_dot" not in law_code and "z_d_ddot" not in law_code
    body = (
        law_code.strip("\n")
        + "\nu1s.append(u1)\n"  # the method call: 3.11 specialises list.append called so
        "acceleration = g - u1 / m\n"
        "z, z_dot = z + h * z_dot + half_h2 * acceleration, z_dot + h * acceleration\n"
    )
    # the PID reads no z̈_d: one list fewer to walk
    if still:
        references, lists = "z_d", "z_refs"
    elif law == "pid-plain":
        references, lists = "z_d, z_d_dot", "zip(z_refs, z_ref_dots)"
    else:
        references, lists = "z_d, z_d_dot, z_d_ddot", "zip(z_refs, z_ref_dots, z_ref_ddots)"
    # −b ≤ e ≤ b and (z + ż)·0 = 0 are abs(e) ≤ b and isfinite(z + ż), NaN included
    look = (
        "error = z - z_refs[len(u1s)]\n"
        "if not (-bound <= error <= bound and (z + z_dot) * 0.0 == 0.0):\n"
        "    break\n"
    )
    source = (
        "def run(z, z_dot, n_steps, z_refs, z_ref_dots, z_ref_ddots, parameters, bound, m, g,\n"
        "        h, tanh):\n"
        + _indent(
            "kp, ki, kd, dt, hover, filtered, tf, aw, aw_low, aw_high, tt = parameters\n"
            "ka, kb, c, phi, mass_nominal, g_nominal = kp, ki, kd, hover, filtered, tf\n"
            "ki_dt = ki * dt\n"
            "mass_over_one = mass_nominal / 1.0\n"
            "half_h2 = 0.5 * h * h\n"
            "integral = 0.0\n"
            "u1s = []\n"
            f"steps = iter({lists})\n"
            # one islice a chunk, of what is left of the run (no islice of the whole run
            # around it: each layer costs a call a step)
            f"for start in range(0, n_steps, {_LEAN_CHUNK}):\n"
            + _indent(
                f"for {references} in islice(steps, min({_LEAN_CHUNK}, n_steps - start)):\n",
                4,
            )
            + _indent(body, 8)
            + _indent(look, 4)
            + "return u1s\n",
            4,
        )
    )
    namespace: dict[str, Any] = {"islice": itertools.islice}
    exec(compile(source, f"<lean loop {key}>", "exec"), namespace)  # noqa: S102
    loop = _LEAN_LOOPS[key] = namespace["run"]
    return loop


def _all_positive_zero(values: np.ndarray) -> bool:
    """Whether every entry is +0.0 (bit pattern 0: not −0.0, not NaN)."""
    return not np.ascontiguousarray(values).view(np.uint64).any()


def _run_hover_lean(
    *, spec, controller, plant, x0, n_steps, plant_step, references, reference_arrays, bound
) -> dict[str, Any]:
    """:func:`_run_hover_floats` for the runs :func:`_lean_loop` covers.

    The loop records the commanded U1 of every step; with the input known, the plant is a
    chain of additions, so the state is rebuilt from it as running sums (``cumsum`` adds in
    order, as the loop did) of the loop's own terms:
    ż_{k+1} = ż_k + h·a_k and z_{k+1} = (z_k + h·ż_k) + (h²/2)·a_k, a_k = g − U1_k/m.
    The law's signal and the divergence test then follow elementwise with the loop's
    operations in the loop's order, so every number is the same to the last bit.

    Everything is computed in place, in the records (one block, as the compiled runs', from
    :data:`quadanalysis.compiled._RECORD_POOL`) and in one scratch block from the same pool:
    a dozen fresh arrays of a 20 s run each had their pages faulted in whenever the
    allocator had handed them back to the system (each run's, in some processes), which
    cost more than all the arithmetic.
    """
    code, par, _, signal_name = spec
    values = par.tolist()
    still = _all_positive_zero(reference_arrays[1]) and (
        code == 1 or _all_positive_zero(reference_arrays[2])
    )
    law = "pid-plain" if code == 1 else "smc"
    loop = _lean_loop(law, values[3] if code == 2 else -1.0, still)
    z_refs, z_ref_dots, z_ref_ddots = references
    z0, z_dot0 = (float(v) for v in x0)
    m, g, h = float(plant.mass), float(plant.g), plant_step
    u1s = loop(z0, z_dot0, n_steps, z_refs, z_ref_dots, z_ref_ddots, values, bound, m, g, h,
               math.tanh)  # fmt: skip
    # fewer than n_steps only when the loop stopped a run found out of the band
    steps = len(u1s)
    # fromiter: half np.array's time on a list of floats
    command = np.fromiter(u1s, float, steps)
    del u1s
    n_rec = n_steps + 1
    rec_x, rec_u, rec_cmd, rec_sig = compiled._record_arrays(1, n_rec, True)
    state, inputs, u1_commanded, recorded = rec_x[0], rec_u[0], rec_cmd[0], rec_sig[0]
    scratch = compiled._RECORD_POOL.take(5 * steps + 3)
    acceleration = scratch[:steps]
    sums = scratch[steps : 3 * steps + 1]
    error = scratch[3 * steps + 1 : 4 * steps + 2]
    spare = scratch[4 * steps + 2 :]
    z, z_dot = state[: steps + 1, 0], state[: steps + 1, 1]
    half_h2 = 0.5 * h * h
    with np.errstate(all="ignore"):  # past a divergence the floats overflow, as the loop's
        np.divide(command, m, out=acceleration)
        np.subtract(g, acceleration, out=acceleration)
        z_dot[0] = z_dot0
        np.multiply(h, acceleration, out=z_dot[1:])
        np.cumsum(z_dot, out=z_dot)
        # z's two additions a step, interleaved: z_0, h·ż_0, (h²/2)·a_0, h·ż_1, ...
        sums[0] = z0
        np.multiply(h, z_dot[:-1], out=sums[1::2])
        np.multiply(half_h2, acceleration, out=sums[2::2])
        np.cumsum(sums, out=sums)
        z[:] = sums[::2]
        np.subtract(z, reference_arrays[0][: steps + 1], out=error)
        # the loops' test at every step and at the final state (abs(e) ≤ b, z + ż finite)
        fine = np.isfinite(np.add(z, z_dot, out=spare))
        fine &= np.abs(error, out=spare) <= bound
    rows = int(fine.argmin()) if not fine.all() else steps + 1  # records before a divergence
    diverged = rows <= n_steps
    divergence_time = rows * plant_step if diverged else math.nan
    kept = min(rows, n_steps)  # loop steps recorded: the last record is the final state
    final = not diverged
    signal = recorded[:kept]
    if code == 1:
        # the integral's running sum from 0.0, as the loop's (0.0 + x, not x, first)
        ki, dt = values[1], values[3]
        spare[0] = 0.0
        np.multiply(ki * dt, error[:kept], out=spare[1 : kept + 1])
        np.cumsum(spare[: kept + 1], out=spare[: kept + 1])
        signal[:] = spare[1 : kept + 1]
        controller._integral = float(signal[-1]) if kept else 0.0
    else:
        # s = (ż − ż_d) + c·e
        np.subtract(z_dot[:kept], reference_arrays[1][:kept], out=signal)
        np.add(signal, np.multiply(values[2], error[:kept], out=spare[:kept]), out=signal)
        controller._s = float(signal[-1]) if kept else 0.0
    command = command[:kept]
    # the loop's running sum (sequential, as cumsum) and maximum over the control steps
    variation = 0.0
    if kept > 1:
        steps_u1 = np.subtract(command[1:], command[:-1], out=spare[: kept - 1])
        variation = float(np.cumsum(np.abs(steps_u1, out=steps_u1), out=steps_u1)[-1])
    peak = float(command.max()) if kept else -math.inf
    u1_commanded[:kept] = command
    if final:
        # the last record holds the final state with the last sample's command and signal
        u1_commanded[kept] = command[-1]
        recorded[kept] = signal[-1]
    del scratch, acceleration, sums, error, spare  # the scratch block back to the pool
    state[rows:] = math.nan
    u1_commanded[rows:] = math.nan
    recorded[rows:] = math.nan
    inputs[:rows] = 0.0  # whole rows, then U1: a contiguous fill is cheaper than three columns
    inputs[:rows, 0] = u1_commanded[:rows]
    inputs[rows:] = math.nan
    signals = {signal_name: recorded} if signal_name is not None and kept else {}
    return {
        "state": state,
        "u": inputs,
        "u1_commanded": u1_commanded,
        "diverged": diverged,
        "divergence_time": divergence_time,
        "signals": signals,
        "peak_thrust": peak,
        "control_total_variation": variation,
        "time_at_limit": 0.0,
    }


def _run_hover_floats(
    *,
    spec: tuple[int, np.ndarray, int, str | None],
    controller,
    plant,
    x0,
    n_steps,
    plant_step,
    ctrl_ratio,
    rec_ratio,
    references,
    limits,
    bound,
) -> dict[str, Any]:
    """One run of a law the kernels cover (:func:`quadanalysis.compiled.law_spec`) on the
    hover plant, in plain Python floats with the law and the plant step written out.

    The pure-Python counterpart of the compiled kernel, used without numba: the same
    operations as :func:`_run_single` (so the same numbers) at a fraction of its cost, since
    no method is called, no tuple or dict is built per step, and the loop is specialised
    (:func:`_float_loop`) to the law and to what is recorded and sampled when.
    """
    code, par, _, signal_name = spec
    values = par.tolist()
    filtered, aw, switch = values[5], values[7], values[3]
    if code == 1:
        law = "pid-plain" if not filtered and aw == 0.0 else "pid"
    else:
        law = "smc" if code == 2 else "constant"
    limited = limits is not None
    low, high = limits if limited else (-math.inf, math.inf)
    loop = _float_loop(law, switch if code == 2 else -1.0, limited, ctrl_ratio == 1, rec_ratio == 1)
    z_refs, z_ref_dots, z_ref_ddots = references
    (
        zs,
        z_dots,
        u1s,
        commanded,
        signals,
        peak,
        variation,
        at_limit,
        diverged,
        divergence_time,
        integral,
        filtered_rate,
        signal,
    ) = loop(
        *(float(v) for v in x0),
        n_steps,
        ctrl_ratio,
        rec_ratio,
        z_refs,
        z_ref_dots,
        z_ref_ddots,
        values,
        bound,
        low,
        high,
        1e-9 * max(1.0, abs(high) if math.isfinite(high) else 1.0),
        plant_step * ctrl_ratio,
        float(plant.mass),
        float(plant.g),
        plant_step,
        math.isfinite,
        math.tanh,
    )
    n_rec = n_steps // rec_ratio + 1
    kept = len(zs)
    state = np.full((n_rec, 2), math.nan)
    state[:kept, 0] = zs
    state[:kept, 1] = z_dots
    inputs = np.full((n_rec, 4), math.nan)
    u1_commanded = np.full(n_rec, math.nan)
    u1_commanded[:kept] = commanded
    inputs[:kept, 0] = u1s if limited else u1_commanded[:kept]
    inputs[:kept, 1:] = 0.0
    recorded_signals: dict[str, np.ndarray] = {}
    if signal_name is not None and kept:
        values = np.full(n_rec, math.nan)
        values[:kept] = signals
        recorded_signals[signal_name] = values
    if code == 1:
        controller._integral = integral
        if filtered:
            controller._filtered_derivative = filtered_rate
    elif code == 2:
        controller._s = signal
    return {
        "state": state,
        "u": inputs,
        "u1_commanded": u1_commanded,
        "diverged": diverged,
        "divergence_time": divergence_time,
        "signals": recorded_signals,
        "peak_thrust": peak,
        "control_total_variation": variation,
        "time_at_limit": at_limit,
    }


def _run_single(
    *,
    controller,
    plant,
    x0,
    batch_size,
    n_steps,
    plant_step,
    ctrl_ratio,
    rec_ratio,
    references,
    limits,
    bound,
    progress=None,
    record_rows=None,
    metric_setup=None,
    record_step=None,
) -> dict[str, Any]:
    """Float fast path for one run (``progress`` is not reported: a single run is short)."""
    if metric_setup is not None:
        z_fine = metric_setup[0].tolist()
        tracker = online.OnlineMetrics(1, metric_setup[1])
    z_refs, z_ref_dots, z_ref_ddots = references
    isfinite = math.isfinite
    read_signals = controller.signals
    x = tuple(float(v) for v in x0)
    n_states = len(x)
    low, high = limits if limits is not None else (-math.inf, math.inf)
    limit_tolerance = 1e-9 * max(1.0, abs(high) if math.isfinite(high) else 1.0)
    ctrl_dt = plant_step * ctrl_ratio
    attitude = controller.attitude if plant.uses_attitude_inputs() else None
    step, measure, law = plant.step, plant.measure, controller.altitude_thrust
    z_index = plant.z_index
    states: list[tuple] = []
    inputs: list[tuple] = []
    commanded: list[float] = []
    signal_rows: list[dict] = []
    u = (0.0, 0.0, 0.0, 0.0)
    u1_cmd = 0.0
    u1_previous = None
    peak = -math.inf
    variation = 0.0
    at_limit = 0.0
    diverged = False
    divergence_time = math.nan
    nan_state = (math.nan,) * n_states
    latest_signals: dict = {}
    last_record = n_steps // rec_ratio
    for k in range(n_steps + 1):
        t = k * plant_step
        if k % ctrl_ratio == 0 and k < n_steps or k == 0:
            j = k // ctrl_ratio
            z, z_dot, phi, theta = measure(x)
            # The true state decides divergence; a non-finite measurement is a sensor fault
            # that the controller handles. sum(x) is non-finite as soon as one component is.
            error = x[z_index] - z_refs[j]
            if not (abs(error) <= bound and isfinite(sum(x))):
                diverged, divergence_time = True, t
                break
            u1_cmd = float(law(t, z, z_dot, phi, theta, z_refs[j], z_ref_dots[j], z_ref_ddots[j]))
            u1 = low if u1_cmd < low else (high if u1_cmd > high else u1_cmd)
            if attitude is not None:
                rest = attitude.attitude_inputs(np.asarray(x))
                u = (u1, float(rest[0]), float(rest[1]), float(rest[2]))
            else:
                u = (u1, 0.0, 0.0, 0.0)
            if u1 > peak:
                peak = u1
            if u1_previous is not None:
                variation += abs(u1 - u1_previous)
            u1_previous = u1
            if limits is not None and (u1 - low <= limit_tolerance or high - u1 <= limit_tolerance):
                at_limit += ctrl_dt
            # Controller signals change only at its samples: read them once per sample.
            latest_signals = read_signals()
        elif k % rec_ratio == 0 or k == n_steps:
            # Between controller samples, check what gets recorded and the final state as well:
            # no record beyond the bound (or non-finite) is kept as if fine.
            if not (abs(x[z_index] - z_refs[k // ctrl_ratio]) <= bound and isfinite(sum(x))):
                diverged, divergence_time = True, t
                break
        if k % rec_ratio == 0:
            states.append(x)
            inputs.append(u)
            commanded.append(u1_cmd)
            signal_rows.append(latest_signals)
            if metric_setup is not None:
                r = k // rec_ratio
                tracker.sample(
                    r, r * record_step, (r - 1) * record_step, measure(x)[0], z_fine[r], u[0]
                )
        if k == n_steps:
            break
        try:
            x = step(t, x, u, plant_step)
        except (OverflowError, ValueError, ZeroDivisionError):
            x = nan_state
    n_rec = last_record + 1
    while len(states) < n_rec:
        states.append(nan_state)
        inputs.append((math.nan,) * 4)
        commanded.append(math.nan)
        signal_rows.append({})
    keys = sorted({key for row in signal_rows for key in row})
    signals = {
        key: np.array([float(row.get(key, math.nan)) for row in signal_rows]) for key in keys
    }
    out = {
        "state": np.array(states, dtype=float),
        "u": np.array(inputs, dtype=float),
        "u1_commanded": np.array(commanded, dtype=float),
        "diverged": diverged,
        "divergence_time": divergence_time,
        "signals": signals,
        "peak_thrust": peak,
        "control_total_variation": variation,
        "time_at_limit": at_limit,
    }
    if metric_setup is not None:
        out["metric_rows"] = tracker.rows
    return out


def _run_batch(
    *,
    controller,
    plant,
    x0,
    batch_size,
    n_steps,
    plant_step,
    ctrl_ratio,
    rec_ratio,
    references,
    limits,
    bound,
    progress=None,
    record_rows=None,
    metric_setup=None,
    record_step=None,
) -> dict[str, Any]:
    """Vectorized path: every component is an array of shape (N,)."""
    z_refs, z_ref_dots, z_ref_ddots = references
    n = batch_size
    x0 = np.broadcast_to(x0, (n, x0.shape[-1]))
    x = tuple(x0[:, i].copy() for i in range(x0.shape[-1]))
    n_states = len(x)
    n_rec = n_steps // rec_ratio + 1
    keep = np.arange(n) if record_rows is None else record_rows
    n_keep = keep.size
    states = np.full((n_keep, n_rec, n_states), np.nan)
    inputs = np.full((n_keep, n_rec, 4), np.nan)
    commanded = np.full((n_keep, n_rec), np.nan)
    tracker = None
    if metric_setup is not None:
        z_fine = metric_setup[0].tolist()
        tracker = online.OnlineMetrics(n, metric_setup[1])
    signal_store: dict[str, np.ndarray] = {}
    low, high = limits if limits is not None else (-np.inf, np.inf)
    limit_tolerance = 1e-9 * max(1.0, abs(high) if np.isfinite(high) else 1.0)
    ctrl_dt = plant_step * ctrl_ratio
    attitude = controller.attitude if plant.uses_attitude_inputs() else None
    zeros = np.zeros(n)
    u = (zeros, zeros, zeros, zeros)
    u1_cmd = np.full(n, np.nan)
    u1_previous = None
    peak = np.full(n, -np.inf)
    variation = np.zeros(n)
    at_limit = np.zeros(n)
    diverged = np.zeros(n, dtype=bool)
    divergence_time = np.full(n, np.nan)
    progress_stride = max(1, n_steps // 20)
    with np.errstate(all="ignore"):
        for k in range(n_steps + 1):
            t = k * plant_step
            if k % ctrl_ratio == 0 and k < n_steps or k == 0:
                j = k // ctrl_ratio
                z, z_dot, phi, theta = plant.measure(x)
                finite = np.logical_and.reduce([np.isfinite(v) for v in x])
                # the true state decides, as in _run_single
                bad = ~((np.abs(x[plant.z_index] - z_refs[j]) <= bound) & finite) & ~diverged
                if bad.any():
                    diverged |= bad
                    divergence_time[bad] = t
                if diverged.any():
                    # Freeze diverged runs at a finite point so the controllers keep getting
                    # finite inputs; their records are NaN from the divergence on.
                    x = tuple(np.where(diverged, 0.0, v) for v in x)
                    z, z_dot, phi, theta = plant.measure(x)
                u1_cmd = np.asarray(
                    controller.altitude_thrust(
                        t, z, z_dot, phi, theta, z_refs[j], z_ref_dots[j], z_ref_ddots[j]
                    ),
                    dtype=float,
                )
                u1_cmd = np.broadcast_to(u1_cmd, (n,))
                u1 = np.clip(u1_cmd, low, high) if limits is not None else u1_cmd
                if attitude is not None:
                    rest = attitude.attitude_inputs(np.stack(x, axis=-1))
                    u = (u1, rest[:, 0], rest[:, 1], rest[:, 2])
                else:
                    u = (u1, zeros, zeros, zeros)
                live = ~diverged
                peak = np.where(live, np.maximum(peak, u1), peak)
                if u1_previous is not None:
                    variation = np.where(live, variation + np.abs(u1 - u1_previous), variation)
                u1_previous = u1
                if limits is not None:
                    hit = ((u1 - low) <= limit_tolerance) | ((high - u1) <= limit_tolerance)
                    at_limit = at_limit + np.where(hit & live, ctrl_dt, 0.0)
            elif k % rec_ratio == 0 or k == n_steps:
                # As in _run_single: check recorded and final states between controller samples.
                z = x[plant.z_index]
                finite = np.logical_and.reduce([np.isfinite(v) for v in x])
                bad = ~((np.abs(z - z_refs[k // ctrl_ratio]) <= bound) & finite) & ~diverged
                if bad.any():
                    diverged |= bad
                    divergence_time[bad] = t
            if k % rec_ratio == 0:
                r = k // rec_ratio
                if record_rows is None:
                    live = ~diverged
                    states[live, r, :] = np.stack(x, axis=-1)[live]
                    inputs[live, r, :] = np.stack(u, axis=-1)[live]
                    commanded[live, r] = u1_cmd[live]
                else:
                    live = ~diverged[keep]
                    states[live, r, :] = np.stack([v[keep] for v in x], axis=-1)[live]
                    inputs[live, r, :] = np.stack(
                        [np.broadcast_to(v, (n,))[keep] for v in u], axis=-1
                    )[live]
                    commanded[live, r] = u1_cmd[keep][live]
                for key, value in controller.signals().items():
                    store = signal_store.get(key)
                    if store is None:  # not setdefault: that would allocate (N, K) every step
                        store = signal_store[key] = np.full((n_keep, n_rec), np.nan)
                    value = np.broadcast_to(np.asarray(value, dtype=float), (n,))
                    store[live, r] = (value if record_rows is None else value[keep])[live]
                if tracker is not None:
                    tracker.sample(
                        r,
                        r * record_step,
                        (r - 1) * record_step,
                        plant.measure(x)[0],
                        z_fine[r],
                        u[0],
                    )
            if k == n_steps:
                break
            if progress is not None and k % progress_stride == 0:
                progress(k / n_steps)
            x = plant.step(t, x, u, plant_step)
    if progress is not None:
        progress(1.0)
    out = {
        "state": states,
        "u": inputs,
        "u1_commanded": commanded,
        "diverged": diverged,
        "divergence_time": divergence_time,
        "signals": signal_store,
        "peak_thrust": peak,
        "control_total_variation": variation,
        "time_at_limit": at_limit,
    }
    if tracker is not None:
        out["metric_rows"] = tracker.rows
    return out
