"""MPC step: one controller call of the Table 1 MPC, beside the closed form and cvxpy.

What is timed is ``MPC.altitude_thrust`` on the measurements of a recorded closed-loop run: the
update of q and the bounds, the warm-started OSQP solve, the status check and the move
extraction, exactly as the engine calls it. The run is replayed from ``reset()`` so every call
sees the data (and the warm start) it saw in the run.

"Constraints active" is decided, sample by sample, from the unconstrained optimum
ΔU* = H⁻¹Φᵀ(R̄_s r − F x): if a predicted U1 = U1_prev + ΣΔU* leaves [0, U1_max], the
strictly convex QP's optimum differs from ΔU*, so a constraint is active at it. The measured
"active" window is consecutive samples of a 20 m climb where that holds for every sample; the
"inactive" window is samples of the paper's 1 m step where it holds for none.

cvxpy solves the *same* condensed QP (½ΔUᵀ(2H)ΔU + qᵀΔU, l ≤ AΔU ≤ u, q, l, u Parameters, so
the problem is canonicalised once and re-solved), warm-started, with OSQP at the same
tolerances and with Clarabel at its defaults; its first move is checked against ours.

How a call is timed (:func:`measure_replays`, the same procedure for every row). A simulation
calls the controller once per sample, sample after sample, with the law's code and data
still in cache from the previous sample. Until this measurement the bench timed one 20-call
window right after a ``gc.collect()`` (``bench.common.measure_group``): the collection walks
every object of the process and evicts the caches, so the window's first calls ran cold and
their ~50 µs of misses were spread over only 20 calls. That measured the harness, not the
step. On the 2-core AMD host (load average ~3.8, interleaved, 30 repeats; the MPC before its
generated screen) the inactive step was 5.46 µs that way, 2.92 µs with the same window timed
without the ``gc.collect()``, and 1.87 µs as consecutive calls, warm; the closed form 3.22,
1.10 and 0.68 µs. The timer was not the issue: ``perf_counter`` costs 80 ns per read here,
4 ns per call of a 20-call window. Inside a real 20 s simulation of the 1 m step, each call
wrapped in a timer (wrapper and timer add ~0.14 µs), the median call took 2.3-2.6 µs and the
closed form 1.1-1.2 µs (with the screen: 1.43 µs): consecutive warm calls are what a user
gets, not a window after a collection.

So each measurement is now ``passes`` passes over the window: before each pass ``setup()``
(untimed) puts the controller back in the state the recorded run had at the window's start
(reset and replay of the samples before it), then the window's calls are timed back to back,
as the engine makes them. The measurement is the summed time of the passes divided by the
calls made (per-call mean of 1000 calls for ours); rows report the median over repeats and
its min–max. ``gc.collect()`` runs once per measurement, before its first pass, so a
collection does not fall in one measurement and not in another; the garbage collector stays
enabled as in a run. The functions are interleaved (repeat i measures each in turn), so
the per-repeat ratios stay paired. cvxpy and do-mpc take 0.1-10 ms per call, where the caches
are irrelevant, so they make fewer passes (the same procedure, fewer repetitions of it).
"""

from __future__ import annotations

import gc
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from bench.common import Row, Section, Stats, ratio_stats
from quadanalysis.controllers.mpc import MPC, OSQP_DEFAULT_SETTINGS
from quadanalysis.params import QuadParams
from quadanalysis.references import Step
from quadanalysis.simulate import HoverPlant, simulate

SECTION = "1 MPC step"

#: The climb whose first samples drive U1 into its upper bound, m (z_d, down).
ACTIVE_STEP = -20.0
#: The paper's step (Figs 4-6), m.
INACTIVE_STEP = -1.0
#: Samples per measured window.
WINDOW = 20
#: Passes over the window per measurement of our controller: 50 x 20 = 1000 consecutive calls,
#: more than the 400 samples of a 20 s run.
PASSES = 50
#: Passes for the cvxpy rows (0.1-1 ms per call: a few passes already take tens of ms).
SLOW_PASSES = 2


@dataclass
class Trace:
    """A replayed MPC run: per sample the measurement, the augmented state and the move."""

    t: np.ndarray  # (K,) s
    z: np.ndarray  # (K,) m
    z_dot: np.ndarray  # (K,) m/s
    z_d: np.ndarray  # (K,) m
    x: np.ndarray  # (K, 3) augmented state [Δz, Δż, z]
    u_prev: np.ndarray  # (K,) N, U1 before the sample
    u1: np.ndarray  # (K,) N, U1 the controller returned
    active: np.ndarray  # (K,) bool, a constraint active at the QP optimum


def record_run(mpc: MPC, final: float, duration: float = 20.0):
    """Closed-loop run of ``mpc`` on a step to ``final`` (m), recorded at the MPC sample time."""
    return simulate(
        mpc, Step(final=final), duration, plant=HoverPlant(mpc.params), record_step=mpc.sample_time
    )


def unconstrained_moves(mpc: MPC, x: np.ndarray, r: float) -> np.ndarray:
    """ΔU* = H⁻¹Φᵀ(R̄_s r − F x), the Nc unconstrained moves (the closed form's full vector)."""
    d = mpc.design
    return np.linalg.solve(d.hessian, d.Phi.T @ (d.Rs_bar * r - d.F @ x))


def constraints_active(mpc: MPC, x: np.ndarray, r: float, u_prev: float, tol: float = 1e-6):
    """Whether the unconstrained optimum violates a thrust bound (so the QP's has one active)."""
    d = mpc.design
    predicted = u_prev + np.cumsum(unconstrained_moves(mpc, x, r) * d.move_scale)
    return bool(np.any(predicted < -tol) or np.any(predicted > mpc.params.U1_max + tol))


def replay(mpc: MPC, z: np.ndarray, z_dot: np.ndarray, z_d: np.ndarray, t: np.ndarray) -> Trace:
    """Call ``mpc`` from ``reset()`` on the measurement sequence; return what it saw and did."""
    mpc.reset()
    n = len(z)
    x = np.zeros((n, 3))
    u_prev = np.empty(n)
    u1 = np.empty(n)
    active = np.zeros(n, dtype=bool)
    previous = mpc.params.hover_thrust  # MPC.reset starts from U1_prev = m g
    for k in range(n):
        if k > 0:
            x[k] = (z[k] - z[k - 1], z_dot[k] - z_dot[k - 1], z[k])
        else:
            x[k] = (0.0, 0.0, z[k])
        u_prev[k] = previous
        active[k] = constraints_active(mpc, x[k], float(z_d[k]), previous)
        u1[k] = mpc.altitude_thrust(
            float(t[k]), float(z[k]), float(z_dot[k]), 0.0, 0.0, float(z_d[k]), 0.0, 0.0
        )
        previous = u1[k]
    return Trace(t, z, z_dot, z_d, x, u_prev, u1, active)


def trace_of(mpc: MPC, final: float, duration: float = 20.0) -> Trace:
    """Record a closed-loop run and replay its measurements through ``mpc``."""
    result = record_run(mpc, final, duration)
    n = len(result.t) - 1  # the last record is the end state, not a controller sample
    return replay(mpc, result.z[:n], result.z_dot[:n], result.reference[:n, 0], result.t[:n])


def window(mask: np.ndarray, length: int = WINDOW, start: int = 1) -> slice:
    """The first ``length`` consecutive samples from ``start`` on where ``mask`` holds."""
    k = start
    n = len(mask)
    while k < n:
        if mask[k]:
            end = k
            while end < n and mask[end] and end - k < length:
                end += 1
            if end - k == length:
                return slice(k, end)
            k = end
        k += 1
    raise ValueError(f"no {length} consecutive samples with the condition")


def measure_replays(
    fns: Mapping[str, Any],
    *,
    repeats: int,
    warmup: int = 1,
    passes: Mapping[str, int] | int = PASSES,
    clock: Callable[[], float] = time.perf_counter,
) -> dict[str, Stats]:
    """Per-call time of each replay, µs: consecutive calls with warm caches, interleaved.

    Parameters
    ----------
    fns : mapping of str to replay
        Each replay is called as ``fn()`` (one pass over its window, ``len(fn)`` controller
        calls) and may have ``setup()``, which brings the controller to the window's start.
    repeats : int
        Measurements per replay (>= 1); repeat i measures every replay once, in turn.
    warmup : int, optional
        Untimed repeats before the measured ones (>= 0).
    passes : int or mapping of str to int, optional
        Passes over the window per measurement (>= 1), for all replays or per name.
    clock : callable, optional
        Time source in seconds (a fake one in the tests).

    Returns
    -------
    dict of str to Stats
        Per name, the measurements in µs per call: the summed time of the passes (each
        pass timed alone, its ``setup()`` outside the timing) over passes x ``len(fn)``.
    """
    if repeats < 1 or warmup < 0:
        raise ValueError(f"repeats={repeats!r} must be >= 1 and warmup={warmup!r} >= 0")
    counts = {name: passes if isinstance(passes, int) else passes.get(name, PASSES) for name in fns}
    if min(counts.values(), default=1) < 1:
        raise ValueError(f"passes={passes!r} must be >= 1")

    def one(name: str) -> float:
        fn = fns[name]
        setup = getattr(fn, "setup", None)
        gc.collect()  # once per measurement, not before each pass (module docstring)
        total = 0.0
        for _ in range(counts[name]):
            if setup is not None:
                setup()
            start = clock()
            fn()
            total += clock() - start
        return total / (counts[name] * len(fn)) * 1e6

    for _ in range(warmup):
        for name in fns:
            one(name)
    values: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name in fns:
            values[name].append(one(name))
    return {name: Stats.of(v, "µs") for name, v in values.items()}


class MPCReplay:
    """A timed window of calls to ``mpc.altitude_thrust`` (setup brings the run to its start)."""

    def __init__(self, mpc: MPC, trace: Trace, span: slice) -> None:
        self.mpc = mpc
        self.trace = trace
        self.span = span
        self.calls = [
            (float(trace.t[k]), float(trace.z[k]), float(trace.z_dot[k]), float(trace.z_d[k]))
            for k in range(span.start, span.stop)
        ]
        self.prefix = [
            (float(trace.t[k]), float(trace.z[k]), float(trace.z_dot[k]), float(trace.z_d[k]))
            for k in range(span.start)
        ]
        self.out: list[float] = []

    def setup(self) -> None:
        law = self.mpc.altitude_thrust
        self.mpc.reset()
        for t, z, z_dot, z_d in self.prefix:
            law(t, z, z_dot, 0.0, 0.0, z_d, 0.0, 0.0)

    def __call__(self) -> list[float]:
        law = self.mpc.altitude_thrust
        out = [law(t, z, z_dot, 0.0, 0.0, z_d, 0.0, 0.0) for t, z, z_dot, z_d in self.calls]
        self.out = out
        return out

    def __len__(self) -> int:
        return len(self.calls)


class CvxpyMPC:
    """The MPC's condensed QP as a Parameter-based cvxpy problem, solved repeatedly.

    Variables ΔU (Nc); Parameters q (Nc), l and u of the thrust bounds; P = 2H. The parameters
    are computed from the public design matrices exactly as the QP is defined (MPC docstring).
    """

    def __init__(self, mpc: MPC, solver: str) -> None:
        import cvxpy as cp

        d = mpc.design
        self.mpc = mpc
        self.solver = solver
        self.dU = cp.Variable(d.Nc)
        self.q = cp.Parameter(d.Nc)
        self.lo = cp.Parameter(d.Nc)
        self.hi = cp.Parameter(d.Nc)
        self._qr = -2.0 * d.Phi.T @ d.Rs_bar  # q = qr r + Gx x
        self._gx = 2.0 * d.Phi.T @ d.F
        self._lower = np.tril(np.ones((d.Nc, d.Nc))) * d.move_scale[None, :]
        P = cp.psd_wrap(2.0 * np.asarray(d.hessian))
        objective = cp.Minimize(0.5 * cp.quad_form(self.dU, P) + self.q @ self.dU)
        constraints = [self._lower @ self.dU >= self.lo, self._lower @ self.dU <= self.hi]
        self.problem = cp.Problem(objective, constraints)
        if not self.problem.is_dpp():  # pragma: no cover - the formulation is DPP
            raise RuntimeError("cvxpy MPC problem is not DPP: it would be re-canonicalised")
        if solver == "OSQP":
            eps = OSQP_DEFAULT_SETTINGS
            self.options: dict[str, Any] = {
                "solver": cp.OSQP,
                "warm_start": True,
                "eps_abs": eps["eps_abs"],
                "eps_rel": eps["eps_rel"],
                "polishing": False,
                "verbose": False,
            }
        elif solver == "CLARABEL":
            self.options = {"solver": cp.CLARABEL, "warm_start": True, "verbose": False}
        else:
            raise ValueError(f"solver={solver!r} is not 'OSQP' or 'CLARABEL'")
        self._ok = {cp.OPTIMAL, cp.OPTIMAL_INACCURATE}
        self.failures = 0

    def move(self, x: np.ndarray, r: float, u_prev: float) -> float:
        """First move ΔU[0] (N) for augmented state ``x``, set-point ``r`` and U1_prev."""
        self.q.value = self._qr * r + self._gx @ x
        self.lo.value = np.full(self.dU.shape[0], -u_prev)
        self.hi.value = np.full(self.dU.shape[0], self.mpc.params.U1_max - u_prev)
        self.problem.solve(**self.options)
        if self.problem.status not in self._ok:
            self.failures += 1
            return math.nan
        return float(self.dU.value[0])


class CvxpyReplay:
    """The same window as :class:`MPCReplay`, through :class:`CvxpyMPC` (same data per call)."""

    def __init__(self, qp: CvxpyMPC, trace: Trace, span: slice) -> None:
        self.qp = qp
        self.calls = [
            (trace.x[k].copy(), float(trace.z_d[k]), float(trace.u_prev[k]))
            for k in range(span.start, span.stop)
        ]
        self.out: list[float] = []

    def __call__(self) -> list[float]:
        move = self.qp.move
        out = [u_prev + move(x, r, u_prev) for x, r, u_prev in self.calls]
        self.out = out
        return out

    def __len__(self) -> int:
        return len(self.calls)


class DoMPCReplay:
    """The active window through a do-mpc MPC of the same plant, horizon, weights and thrust
    bounds, solved by IPOPT (do-mpc's default): states (z, ż, U1_prev), input ΔU1, stage cost
    (z − z_d)² + r_w ΔU1², 0 ≤ U1 ≤ U1_max, Np = 80 steps of Δt. do-mpc has no control
    horizon: every one of its Np moves is free (ours: Nc = 3), so its moves differ from ours
    and only the time per call is compared. None when do-mpc is not installed."""

    def __init__(self, mpc: MPC, trace: Trace, span: slice, calls: int = 5) -> None:
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # do-mpc warns about its optional features
            import do_mpc
        p = mpc.params
        dt, m, g = mpc.sample_time, p.m, p.g
        model = do_mpc.model.Model("discrete")
        z = model.set_variable("_x", "z")
        z_dot = model.set_variable("_x", "z_dot")
        u_prev = model.set_variable("_x", "u_prev")
        du = model.set_variable("_u", "du")
        reference = model.set_variable("_tvp", "z_d")
        acceleration = g - (u_prev + du) / m
        model.set_rhs("z", z + dt * z_dot + 0.5 * dt * dt * acceleration)
        model.set_rhs("z_dot", z_dot + dt * acceleration)
        model.set_rhs("u_prev", u_prev + du)
        model.setup()
        controller = do_mpc.controller.MPC(model)
        controller.set_param(
            n_horizon=mpc.Np, t_step=dt, store_full_solution=False,
            nlpsol_opts={"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": 0},
        )  # fmt: skip
        controller.set_objective(lterm=(z - reference) ** 2, mterm=(z - reference) ** 2)
        controller.set_rterm(du=mpc.r_w)
        controller.bounds["lower", "_x", "u_prev"] = 0.0
        controller.bounds["upper", "_x", "u_prev"] = p.U1_max
        template = controller.get_tvp_template()
        self._z_d = float(trace.z_d[span.start])

        def tvp(_t: float) -> Any:
            template["_tvp", :, "z_d"] = self._z_d
            return template

        controller.set_tvp_fun(tvp)
        controller.setup()
        self.controller = controller
        stop = min(span.stop, span.start + calls)
        self.calls = [
            (np.array([trace.z[k], trace.z_dot[k], trace.u_prev[k]]), float(trace.z_d[k]))
            for k in range(span.start, stop)
        ]
        controller.x0 = self.calls[0][0]
        controller.set_initial_guess()
        self.out: list[float] = []

    def __call__(self) -> list[float]:
        out = []
        for x, z_d in self.calls:
            self._z_d = z_d
            out.append(float(x[2] + self.controller.make_step(x)[0, 0]))
        self.out = out
        return out

    def __len__(self) -> int:
        return len(self.calls)


def do_mpc_available() -> bool:
    import importlib.util

    return importlib.util.find_spec("do_mpc") is not None


def cvxpy_solvers() -> list[str]:
    """cvxpy solvers available for the comparison ([] when cvxpy is not installed)."""
    try:
        import cvxpy as cp
    except ImportError:
        return []
    installed = set(cp.installed_solvers())
    return [name for name in ("OSQP", "CLARABEL") if name in installed]


def table1_mpc(params: QuadParams | None = None, **kwargs: Any) -> MPC:
    """The Table 1 MPC (Np = 80, Nc = 3, r_w = 0.3, Δt = 0.05 s), thrust-constrained."""
    return MPC(QuadParams() if params is None else params, constrain_thrust=True, **kwargs)


def run(quick: bool = False) -> Section:
    repeats = 15 if quick else 60
    params = QuadParams()
    mpc = table1_mpc(params)
    active_trace = trace_of(mpc, ACTIVE_STEP)
    inactive_trace = trace_of(mpc, INACTIVE_STEP)
    active_span = window(active_trace.active)
    inactive_span = window(~inactive_trace.active)
    fns: dict[str, Any] = {
        "osqp_active": MPCReplay(mpc, active_trace, active_span),
        "osqp_inactive": MPCReplay(table1_mpc(params), inactive_trace, inactive_span),
        "closed_form": MPCReplay(
            MPC(params, solver="closed-form", constrain_thrust=False), inactive_trace, inactive_span
        ),
    }
    solvers = cvxpy_solvers()
    for name in solvers:
        fns[f"cvxpy_{name.lower()}"] = CvxpyReplay(CvxpyMPC(mpc, name), active_trace, active_span)
    passes = {k: SLOW_PASSES if k.startswith("cvxpy_") else PASSES for k in fns}
    stats = measure_replays(fns, repeats=repeats, warmup=2, passes=passes)
    # the measured calls did what they should: same moves as the recorded run
    ours = np.array(fns["osqp_active"].out)
    agreement = {
        "osqp_active_vs_recorded_N": float(np.max(np.abs(ours - active_trace.u1[active_span]))),
        "closed_form_vs_osqp_inactive_N": float(
            np.max(np.abs(np.array(fns["closed_form"].out) - inactive_trace.u1[inactive_span]))
        ),
    }
    for name in solvers:
        key = f"cvxpy_{name.lower()}"
        agreement[f"{key}_vs_osqp_active_N"] = float(np.max(np.abs(np.array(fns[key].out) - ours)))
    rows = [
        Row(
            SECTION,
            "MPC step, OSQP, constraints active (Table 1, warm)",
            stats["osqp_active"],
            ("<=", 10.0),
            note=f"20 m climb, samples {active_span.start}-{active_span.stop - 1}, "
            "U1 bound active in every QP",
        ),
        Row(
            SECTION,
            "MPC step, OSQP, constraints inactive",
            stats["osqp_inactive"],
            ("<=", 3.0),
            note=f"1 m step, samples {inactive_span.start}-{inactive_span.stop - 1}",
        ),
        Row(SECTION, "MPC step, closed form (unconstrained K_y, K_mpc)", stats["closed_form"]),
        Row(
            SECTION,
            "ratio OSQP active / closed form",
            ratio_stats(stats["osqp_active"], stats["closed_form"]),
        ),
        Row(
            SECTION,
            "ratio OSQP active / inactive",
            ratio_stats(stats["osqp_active"], stats["osqp_inactive"]),
        ),
    ]
    labels = {
        "OSQP": "cvxpy + OSQP (same QP, Parameters, warm)",
        "CLARABEL": "cvxpy + Clarabel (same QP, Parameters)",
    }
    short = {"OSQP": "OSQP", "CLARABEL": "Clarabel"}
    for name in ("OSQP", "CLARABEL"):
        key = f"cvxpy_{name.lower()}"
        if name in solvers:
            diff = agreement[f"{key}_vs_osqp_active_N"]
            rows.append(
                Row(
                    SECTION,
                    labels[name] + ", active",
                    stats[key],
                    note=f"max |U1 - ours| = {diff:.1e} N",
                )
            )
            rows.append(
                Row(
                    SECTION,
                    f"speed-up vs cvxpy + {short[name]}",
                    ratio_stats(stats[key], stats["osqp_active"]),
                    (">=", 100.0),
                )
            )
        else:
            rows.append(
                Row(
                    SECTION,
                    labels[name],
                    None,
                    status="n/a",
                    note="cvxpy/solver not installed (optional bench extra)",
                )
            )
    if do_mpc_available():
        # a few calls each (IPOPT takes milliseconds), interleaved with ours
        pair = {
            "osqp_active": MPCReplay(mpc, active_trace, active_span),
            "do_mpc": DoMPCReplay(mpc, active_trace, active_span),
        }
        paired = measure_replays(
            pair, repeats=5 if quick else 10, warmup=1, passes={"osqp_active": PASSES, "do_mpc": 1}
        )
        rows.append(
            Row(
                SECTION,
                "do-mpc + IPOPT (same plant, Np, weights, bounds; every move free)",
                paired["do_mpc"],
                note="its own formulation: moves differ from ours",
            )  # fmt: skip
        )
        rows.append(
            Row(
                SECTION,
                "speed-up vs do-mpc + IPOPT",
                ratio_stats(paired["do_mpc"], paired["osqp_active"]),
                (">=", 1000.0),
            )
        )
    else:
        rows.append(
            Row(
                SECTION,
                "do-mpc + IPOPT",
                None,
                status="n/a",
                note="do-mpc not installed (optional bench extra)",
            )  # fmt: skip
        )
    details = {
        "design": {
            "Np": mpc.Np,
            "Nc": mpc.Nc,
            "r_w": mpc.r_w,
            "dt": mpc.sample_time,
            "condition_number": mpc.condition_number,
        },
        "osqp_settings": mpc.osqp_settings,
        "timing": {
            "method": "per-call mean of consecutive calls, passes x window, warm; "
            "gc.collect() once per measurement",
            "window": WINDOW,
            "passes": passes,
        },
        "active_window": [active_span.start, active_span.stop],
        "active_fraction_in_window": float(active_trace.active[active_span].mean()),
        "inactive_window": [inactive_span.start, inactive_span.stop],
        "active_samples_in_inactive_window": int(inactive_trace.active[inactive_span].sum()),
        "agreement": agreement,
        "cvxpy_solvers": solvers,
        "stats": stats,
    }
    return Section("MPC step", rows, details)
