"""How cost grows: the MPC step against Np and Nc, the simulation against its duration.

Expectations, checked here:

* MPC step against Np (Nc = 3): the QP has Nc variables and Nc thrust constraints whatever Np
  is (Np only enters the constant matrices F, Φ, folded into q = G·(r, x) with G of size
  Nc × 4), so the step time should stay flat. OSQP's iteration count may still move with the
  Hessian's conditioning, which Np changes; it is reported beside the time.
* MPC step against Nc (Np = 80): per OSQP iteration the work is a solve with the factored KKT
  matrix, O(nnz) with nnz(P) + nnz(A) = Nc(Nc + 1) here (P dense upper triangle, A lower
  triangular), so the time should be affine in Nc(Nc + 1) at a fixed iteration count; for
  these tiny problems the fixed per-call overhead dominates.
* Simulation time against duration: the engine does the same work per plant step, so wall
  time is linear in the duration (slope = ms per simulated second, R² close to 1).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from bench.bench_mpc import WINDOW, MPCReplay, trace_of, window
from bench.bench_simulation import CONTROLLERS
from bench.common import Row, Section, Stats, line_fit, measure_group
from quadanalysis.config import load_config
from quadanalysis.controllers.mpc import MPC
from quadanalysis.params import QuadParams
from quadanalysis.references import Step
from quadanalysis.simulate import HoverPlant, simulate

SECTION = "4 growth"

NP_VALUES = (20, 40, 80, 120, 160, 200)
NC_VALUES = (1, 2, 3, 4, 6, 8, 10)
DURATIONS = (10.0, 20.0, 40.0, 60.0, 80.0, 100.0)
QUICK_DURATIONS = (10.0, 40.0, 100.0)
#: Step time is "flat" against Np when max/min of the medians stays below this.
FLAT_RATIO = 1.5
#: A fit is "linear" at R² of at least this.
LINEAR_R2 = 0.99
#: The least length of one timed sample of the duration sweep (s).
SAMPLE_S = 0.05


def osqp_iterations(mpc: MPC, replay: MPCReplay) -> float:
    """Mean OSQP iterations per call over the replay window (NaN if not readable).

    Reads the solver's info through the MPC's solver handle (a diagnostic, not an API).
    """
    replay.setup()  # reset() builds a fresh OSQP instance: read that one
    try:
        handle = mpc._solver(0)  # noqa: SLF001 - diagnostic only
    except (AttributeError, IndexError):
        return float("nan")
    solver = getattr(handle, "_raw", None) or getattr(handle.osqp, "_solver", handle.osqp)
    law = mpc.altitude_thrust
    counts = []
    for t, z, z_dot, z_d in replay.calls:
        law(t, z, z_dot, 0.0, 0.0, z_d, 0.0, 0.0)
        info = getattr(solver, "info", None)
        if info is None or not hasattr(info, "iter"):
            return float("nan")
        counts.append(int(info.iter))
    return float(np.mean(counts))


#: Climbs tried, in order, until the QP has a constraint active over a whole window: 60 m keeps
#: the thrust bound active over samples 1-20 for every Np and Nc here but Nc = 1 (a slow law
#: that needs 95 m); all within the divergence bound of 100 m.
ACTIVE_STEPS = (-60.0, -95.0)


def mpc_case(params: QuadParams, Np: int, Nc: int) -> dict[str, Any]:
    """A replay window with the thrust bound active for the MPC with Np, Nc (or None)."""
    mpc = MPC(params, Np=Np, Nc=Nc, constrain_thrust=True)
    for final in ACTIVE_STEPS:
        trace = trace_of(mpc, final)
        try:
            span = window(trace.active, WINDOW)
        except ValueError:
            continue
        replay = MPCReplay(mpc, trace, span)
        return {
            "Np": Np,
            "Nc": Nc,
            "mpc": mpc,
            "replay": replay,
            "step_m": final,
            "window": [span.start, span.stop],
            "iterations": osqp_iterations(mpc, replay),
        }
    return {"Np": Np, "Nc": Nc, "mpc": mpc, "replay": None, "iterations": float("nan")}


def _measure_cases(cases: list[dict[str, Any]], repeats: int) -> None:
    """Time every case's window, interleaved (so machine noise hits all alike)."""
    ready = {str(i): c["replay"] for i, c in enumerate(cases) if c["replay"] is not None}
    stats = measure_group(
        ready,
        repeats=repeats,
        warmup=2,
        setups={k: r.setup for k, r in ready.items()},
        per={k: float(len(r)) for k, r in ready.items()},
        scale=1e6,
        unit="µs",
    )
    for i, case in enumerate(cases):
        case["stats"] = stats.get(str(i))


def _public(case: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in case.items() if k not in ("mpc", "replay")}


def mpc_growth(quick: bool) -> tuple[list[Row], dict[str, Any]]:
    params = QuadParams()
    repeats = 7 if quick else 25
    rows: list[Row] = []
    np_cases = [mpc_case(params, Np, 3) for Np in NP_VALUES]
    nc_cases = [mpc_case(params, 80, Nc) for Nc in NC_VALUES]
    _measure_cases(np_cases, repeats)
    _measure_cases(nc_cases, repeats)
    for case in np_cases:
        rows.append(
            Row(
                SECTION,
                f"MPC step vs Np: Np={case['Np']}, Nc=3",
                case["stats"],
                note=f"{case['iterations']:.0f} OSQP iterations/step",
            )
        )
    valid_np = [c for c in np_cases if c["stats"] is not None]
    medians = [c["stats"].median for c in valid_np]
    np_fit = line_fit([c["Np"] for c in valid_np], medians)
    spread = max(medians) / min(medians)
    flat = spread <= FLAT_RATIO
    rows.append(
        Row(
            SECTION,
            "MPC step vs Np: max/min of medians",
            Stats.of([spread], "×"),
            ("<=", FLAT_RATIO),
            note=(
                "flat, as expected (QP size independent of Np)"
                if flat
                else "NOT flat although the QP size does not depend on Np"
            )
            + f"; slope {np_fit['slope'] * 1e3:.3g} ns per unit of Np",
        )
    )
    for case in nc_cases:
        nnz = case["Nc"] * (case["Nc"] + 1)
        extra = f", {case['step_m']:g} m climb" if "step_m" in case else ""
        rows.append(
            Row(
                SECTION,
                f"MPC step vs Nc: Np=80, Nc={case['Nc']}",
                case["stats"],
                note=f"{case['iterations']:.0f} OSQP iterations/step, nnz(P)+nnz(A)={nnz}{extra}",
            )
        )
    valid = [c for c in nc_cases if c["stats"] is not None and np.isfinite(c["iterations"])]
    model = cost_model(
        [c["Nc"] * (c["Nc"] + 1) for c in valid],
        [c["iterations"] for c in valid],
        [c["stats"].median for c in valid],
    )
    rows.append(
        Row(
            SECTION,
            "MPC step vs Nc: fit t = a + c iters nnz, R²",
            Stats.of([model["r2"]], "R²"),
            (">=", 0.9),
            note=f"a = {model['a']:.3g} µs per call (overhead), c = "
            f"{model['c'] * 1e3:.3g} ns per iteration per nonzero",
        )
    )
    details = {
        "np_cases": [_public(c) for c in np_cases],
        "nc_cases": [_public(c) for c in nc_cases],
        "np_fit_us_per_np": np_fit,
        "np_spread": spread,
        "nc_cost_model_us": model,
    }
    return rows, details


def cost_model(nnz: list[float], iterations: list[float], times: list[float]) -> dict[str, float]:
    """Least squares t = a + c·iters·nnz: per-call overhead a (µs), work c per iteration and
    nonzero of P and A (µs)."""
    nnz_a, it_a, t_a = (np.asarray(v, dtype=float) for v in (nnz, iterations, times))
    design = np.column_stack([np.ones_like(t_a), it_a * nnz_a])
    coef, *_ = np.linalg.lstsq(design, t_a, rcond=None)
    fitted = design @ coef
    ss_tot = float(np.sum((t_a - t_a.mean()) ** 2))
    r2 = 1.0 - float(np.sum((t_a - fitted) ** 2)) / ss_tot if ss_tot > 0 else 1.0
    return {"a": float(coef[0]), "c": float(coef[1]), "r2": r2}


def _sim(name: str, duration: float):
    config = load_config(None)
    reference = Step(final=-1.0)

    def go():
        law = config.make_controller(name, **CONTROLLERS[name])
        return simulate(law, reference, duration, plant=HoverPlant(config.vehicle))

    return go


def _runs_per_sample(run: Callable[[], Any]) -> int:
    """How many runs one timed sample makes so that it lasts at least :data:`SAMPLE_S`.

    A compiled 10 s PID run takes about a millisecond, where one scheduler tick of a shared
    machine is a tenth of the sample: timed alone, the line's R² measured the machine, not
    the engine.
    """
    run()
    start = time.perf_counter()
    run()
    return max(1, math.ceil(SAMPLE_S / max(time.perf_counter() - start, 1e-6)))


def _repeated(run: Callable[[], Any], count: int) -> Callable[[], Any]:
    def go() -> Any:
        for _ in range(count):
            out = run()
        return out

    return go


def duration_growth(quick: bool) -> tuple[list[Row], dict[str, Any]]:
    durations = QUICK_DURATIONS if quick else DURATIONS
    repeats = 2 if quick else 5
    rows: list[Row] = []
    details: dict[str, Any] = {"durations_s": list(durations)}
    for name in ("pid", "smc", "mpc"):
        label = {"pid": "PID", "smc": "SMC tanh", "mpc": "MPC"}[name]
        # the same number of runs in every sample of a controller, set by its shortest run
        count = _runs_per_sample(_sim(name, min(durations)))
        fns = {str(d): _repeated(_sim(name, d), count) for d in durations}
        per = dict.fromkeys(fns, float(count))
        stats = measure_group(fns, repeats=repeats, warmup=1, per=per, scale=1e3, unit="ms")
        # one slope per repeat (the durations of a repeat were measured side by side)
        slopes = [
            line_fit(list(durations), [stats[str(d)].values[i] for d in durations])["slope"]
            for i in range(repeats)
        ]
        fit = line_fit(list(durations), [stats[str(d)].median for d in durations])
        times = ", ".join(f"{d:g} s: {stats[str(d)].median:.2g} ms" for d in durations)
        rows.append(
            Row(
                SECTION,
                f"{label} sim time vs duration: slope",
                Stats.of(slopes, "ms/sim s"),
                note=f"intercept {fit['intercept']:.2g} ms; {times} (a sample: {count} runs)",
            )
        )
        rows.append(
            Row(
                SECTION,
                f"{label} sim time vs duration: R² of line",
                Stats.of([fit["r2"]], "R²"),
                (">=", LINEAR_R2),
                note="linear, as expected"
                if fit["r2"] >= LINEAR_R2
                else "NOT linear in the duration",
            )
        )
        details[name] = {"stats": stats, "fit_ms_per_s": fit, "slopes": slopes}
    return rows, details


def run(quick: bool = False) -> Section:
    mpc_rows, mpc_details = mpc_growth(quick)
    sim_rows, sim_details = duration_growth(quick)
    return Section("Growth", mpc_rows + sim_rows, {"mpc": mpc_details, "duration": sim_details})
