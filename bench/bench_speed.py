"""The fast path: compiled kernels, metrics-only batches, the exact MPC step (issue 13).

Every comparison is measured side by side in one run (``measure_group``, interleaved repeats,
per-repeat ratios):

* **One 20 s run** at 1 kHz, 1 m step, PID (Table 1) and SMC (tanh, boundary layer 0.1 m/s):
  ``simulate`` on the compiled kernels beside ``control.input_output_response`` on the same
  closed loop joined by ``interconnect`` (bench_simulation's loop), ``scipy.integrate.solve_ivp``
  RK45 (default tolerances) on the continuous closed loop, a bare ``@njit`` loop doing only the
  law, the plant step and four records, and the pure-Python fallback (``jit=False``).
* **First call**: a fresh interpreter with an empty numba cache (compilation) and one with the
  cache filled (loading), each timing its first ``simulate``; and the whole-process
  ``quadanalysis simulate --controller pid --json`` with ``QUADANALYSIS_JIT`` on and off.
* **Batch of 1e5 PID runs, metrics only** (mass ±30 %, ``record_runs=()``, ``metrics=True``
  on a 10 ms grid, as the robustness campaigns record) in a child process that reports its
  wall time and peak RSS; wall time over N = 1e3..1e5 in another child, a line fitted (R²).
* **MPC 20 s run**: the law in Python, the plant compiled between its samples, beside the
  pure-Python engine.
* **MPC step**: see bench_mpc (targets ≤ 10 µs active, ≤ 3 µs inactive); here the exactness
  at r_w = 1e-4 (κ(H) ≈ 6e7) against the closed form (no constraint active); with active
  constraints the tests check the moves against an enumerated QP.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import time
from typing import Any

import numpy as np

from bench.common import Row, Section, Stats, line_fit, measure_group, ratio_stats
from quadanalysis import compiled
from quadanalysis.controllers.pid import PID
from quadanalysis.controllers.smc import SMC
from quadanalysis.params import QuadParams
from quadanalysis.references import Step
from quadanalysis.simulate import simulate

SECTION = "6 speed"
DURATION = 20.0
STEP = Step(final=-1.0)
LAWS = {"PID": lambda p: PID(p), "SMC tanh": lambda p: SMC(p, switching="tanh")}
BATCH_N = 100_000
GROWTH_N = (1_000, 3_000, 10_000, 30_000, 100_000)


def _continuous_rhs(name: str, p: QuadParams):
    """The closed loop as one right-hand side for solve_ivp (the PID's integral a state)."""
    m, g, hover = p.m, p.g, p.hover_thrust
    if name == "PID":
        law = PID(p)
        kp, ki, kd = law.Kp, law.Ki, law.Kd

        def rhs(t, x):
            u1 = hover + kp * (x[0] + 1.0) + kd * x[1] + x[2]
            return [x[1], g - u1 / m, ki * (x[0] + 1.0)]

        return rhs, [0.0, 0.0, 0.0]
    smc = SMC(p, switching="tanh")
    ka, kb, c, phi = smc.Ka, smc.Kb, smc.c, smc.boundary_layer

    def rhs(t, x):
        s = x[1] + c * (x[0] + 1.0)
        u1 = m * (kb * s + ka * math.tanh(s / phi) + c * x[1] + g)
        return [x[1], g - u1 / m]

    return rhs, [0.0, 0.0]


def _bare_njit():
    """A bare @njit loop: the PID law, the hover step and four records, nothing else."""
    from numba import njit  # only called when numba is installed

    @njit(cache=False)
    def loop(n, h, m, g, kp, ki_dt, kd, hover, z_d, out):
        z = z_dot = integral = 0.0
        half_h2 = 0.5 * h * h
        for k in range(n + 1):
            e = z - z_d
            integral = integral + ki_dt * e
            u1 = hover + kp * e + kd * z_dot + integral
            out[k, 0] = z
            out[k, 1] = z_dot
            out[k, 2] = u1
            out[k, 3] = integral
            a = g - u1 / m
            z, z_dot = z + h * z_dot + half_h2 * a, z_dot + h * a
        return z

    return loop


def single_runs(quick: bool) -> list[Row]:
    from scipy.integrate import solve_ivp

    from bench import bench_simulation as bs

    p = QuadParams()
    t_grid = bs.time_grid(DURATION)
    rows: list[Row] = []
    repeats = 3 if quick else 5
    loop = _bare_njit() if compiled.available() else None
    for name, make in LAWS.items():
        iosys = bs.closed_loop(make(p))
        rhs, x0 = _continuous_rhs(name, p)
        fns: dict[str, Any] = {
            "compiled": lambda make=make: simulate(make(p), STEP, DURATION, jit=True).z,
            "python": lambda make=make: simulate(make(p), STEP, DURATION, jit=False).z,
            "iosys": lambda iosys=iosys: bs.pc_response(iosys, t_grid, STEP).outputs,
            "ivp": lambda rhs=rhs, x0=x0: solve_ivp(rhs, (0.0, DURATION), x0, t_eval=t_grid).y,
        }
        if loop is not None and name == "PID":
            law = PID(p)
            out = np.empty((t_grid.size, 4))
            args = (t_grid.size - 1, 1e-3, p.m, p.g, law.Kp, law.Ki * 1e-3, law.Kd)
            fns["bare"] = lambda args=args, out=out: loop(*args, p.hover_thrust, -1.0, out)
        stats = measure_group(fns, repeats=repeats, warmup=1, scale=1e3, unit="ms")
        ours = stats["compiled"]
        rows += [
            Row(SECTION, f"{name} 20 s run, compiled", ours, ("<=", 1.0)),
            Row(SECTION, f"{name} 20 s run, pure-Python fallback", stats["python"], ("<=", 10.0)),
            Row(
                SECTION,
                f"{name} speed-up vs input_output_response (interconnect)",
                ratio_stats(stats["iosys"], ours),
                (">=", 500.0),
                note=f"iosys median {stats['iosys'].median:.0f} ms",
            ),
            Row(
                SECTION,
                f"{name} speed-up vs solve_ivp RK45",
                ratio_stats(stats["ivp"], ours),
                (">=", 3.0),
                note=f"solve_ivp median {stats['ivp'].median:.2f} ms",
            ),
        ]
        if "bare" in stats:
            rows.append(
                Row(
                    SECTION,
                    f"{name} compiled run / bare @njit loop",
                    ratio_stats(ours, stats["bare"]),
                    ("<=", 3.0),
                    note=f"bare loop median {stats['bare'].median:.3f} ms",
                )
            )
    return rows


_FIRST_CALL = r"""
import time
t0 = time.perf_counter()
from quadanalysis.controllers.pid import PID
from quadanalysis.params import QuadParams
from quadanalysis.references import Step
from quadanalysis.simulate import simulate
t1 = time.perf_counter()
r = simulate(PID(QuadParams()), Step(final=-1.0), 20.0)
t2 = time.perf_counter()
print(t1 - t0, t2 - t1, r.engine)
"""


def _python(code: str, env: dict[str, str]) -> list[str]:
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env
    )
    return out.stdout.split()


def first_calls() -> list[Row]:
    rows: list[Row] = []
    if not compiled.available():
        return [Row(SECTION, "first compiled call", None, status="n/a", note="numba missing")]
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache, "QUADANALYSIS_JIT": "1"}
        cold = _python(_FIRST_CALL, env)
        warm = [_python(_FIRST_CALL, env) for _ in range(3)]
    rows.append(
        Row(
            SECTION,
            "first simulate(), empty numba cache (compilation)",
            Stats.of([float(cold[1])], "s"),
            note=f"engine {cold[2]}; import quadanalysis parts {float(cold[0]):.2f} s",
        )
    )
    rows.append(
        Row(
            SECTION,
            "first simulate(), warm numba cache (import numba + load)",
            Stats.of([float(w[1]) for w in warm], "s"),
        )
    )
    exe = os.path.join(os.path.dirname(sys.executable), "quadanalysis")
    times: dict[str, list[float]] = {"1": [], "0": []}
    for _ in range(3):
        for flag in ("1", "0"):
            env = {**os.environ, "QUADANALYSIS_JIT": flag}
            start = time.perf_counter()
            subprocess.run(
                [exe, "simulate", "--controller", "pid", "--json"],
                capture_output=True,
                check=True,
                env=env,
            )
            times[flag].append(time.perf_counter() - start)
    on, off = Stats.of(times["1"], "s"), Stats.of(times["0"], "s")
    rows.append(
        Row(
            SECTION,
            "quadanalysis simulate --controller pid --json, JIT on / off",
            ratio_stats(on, off),
            note=f"on {on.median:.2f} s, off {off.median:.2f} s (warm cache): the same engine "
            "both ways, since the command's one run takes the Python engine (importing numba "
            "would cost more than the run)",
        )
    )
    rows.append(cli_against_baseline())
    return rows


#: The last commit before the speed issue's work began: "no slower than today" is measured
#: against the command as it was then, side by side.
BASELINE_COMMIT = "642b64b"

_CLI = ["simulate", "--controller", "pid", "--json"]


def cli_against_baseline(repeats: int = 7) -> Row:
    """``quadanalysis simulate --controller pid --json``, whole process, this tree against
    :data:`BASELINE_COMMIT` (extracted with ``git archive``, run by the same interpreter
    through ``PYTHONPATH``), interleaved; the ratio of the medians (≤ 1: no slower)."""
    name = (
        f"quadanalysis simulate --controller pid --json, now / before the issue ({BASELINE_COMMIT})"
    )
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    with tempfile.TemporaryDirectory(prefix="qa-baseline-") as tmp:
        archive = subprocess.run(["git", "-C", root, "archive", BASELINE_COMMIT],
                                 capture_output=True, check=False)  # fmt: skip
        if archive.returncode != 0:
            return Row(SECTION, name, None, status="n/a", note="git or the commit is missing")
        import io
        import tarfile

        with tarfile.open(fileobj=io.BytesIO(archive.stdout)) as tar:
            tar.extractall(tmp, filter="data")
        env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
        baseline_env = {**env, "PYTHONPATH": tmp}
        times: dict[str, list[float]] = {"now": [], "before": []}
        with tempfile.TemporaryDirectory(prefix="qa-cwd-") as cwd:  # no tree on the path
            for _ in range(repeats):
                for which, environment in (("now", env), ("before", baseline_env)):
                    start = time.perf_counter()
                    subprocess.run([sys.executable, "-m", "quadanalysis", *_CLI], cwd=cwd,
                                   env=environment, capture_output=True, check=True)  # fmt: skip
                    times[which].append(time.perf_counter() - start)
    now, before = Stats.of(times["now"], "s"), Stats.of(times["before"], "s")
    return Row(SECTION, name, ratio_stats(now, before), ("<=", 1.0),
               note=f"now {now.median:.3f} s, before {before.median:.3f} s")  # fmt: skip


_BATCH = r"""
import json, resource, sys, time
import numpy as np
from quadanalysis.controllers.pid import PID
from quadanalysis.params import QuadParams
from quadanalysis.references import Step
from quadanalysis.simulate import HoverPlant, simulate
p = QuadParams()
sizes = [int(v) for v in sys.argv[1:]]
out = {}
# warm-up of both kernels (loading the threaded one from numba's cache takes ~0.3 s, which
# would otherwise land in the first size's time): 600 runs of 0.1 s and of 4 s
for warm in (0.1, 4.0):
    simulate(PID(p), Step(final=-1.0), warm, batch_size=600, record_runs=(), metrics=True)
for n in sizes:
    mass = p.m * np.random.default_rng(0).uniform(0.7, 1.3, n)
    best = float("inf")
    for _ in range(2 if n <= 30_000 else 1):  # the best of two where it is cheap
        t0 = time.perf_counter()
        r = simulate(PID(p), Step(final=-1.0), 20.0, plant=HoverPlant(p, mass=mass),
                     batch_size=n, record_step=0.01, record_runs=(), metrics=True)
        best = min(best, time.perf_counter() - t0)
    out[n] = best
    assert np.isfinite(r.metrics["iae"]).all()
out["rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps(out))
"""


def batches(quick: bool) -> list[Row]:
    rows: list[Row] = []
    engine = "compiled" if compiled.enabled() else "python (numba missing or JIT off)"
    big = json.loads(
        subprocess.run(
            [sys.executable, "-c", _BATCH, str(BATCH_N)],
            capture_output=True,
            text=True,
            check=True,
        ).stdout
    )
    rows.append(
        Row(
            SECTION,
            "1e5 PID runs, 20 s, metrics only: wall time",
            Stats.of([big[str(BATCH_N)]], "s"),
            ("<=", 20.0),
            note=f"engine {engine}",
        )
    )
    rows.append(
        Row(
            SECTION,
            "1e5 PID runs, metrics only: peak RSS of the process",
            Stats.of([big["rss_mb"]], "MB"),
            ("<=", 2048.0),
        )
    )
    sizes = GROWTH_N[:3] if quick else GROWTH_N
    growth = json.loads(
        subprocess.run(
            [sys.executable, "-c", _BATCH, *map(str, sizes)],
            capture_output=True,
            text=True,
            check=True,
        ).stdout
    )
    times = [growth[str(n)] for n in sizes]
    fit = line_fit([float(n) for n in sizes], times)
    per_run = ", ".join(
        f"{n:g}: {t / n * 1e3:.3f} ms/run" for n, t in zip(sizes, times, strict=True)
    )
    rows.append(
        Row(
            SECTION,
            "metrics-only batch time vs N, R² of a line",
            Stats.of([fit["r2"]], "R²"),
            (">=", 0.99),
            note=f"slope {fit['slope'] * 1e3:.3f} ms/run; {per_run}",
        )
    )
    return rows


def mpc_exactness() -> list[Row]:
    from quadanalysis.controllers.mpc import MPC

    p = QuadParams()
    exact = MPC(p, r_w=1e-4, solver="closed-form", constrain_thrust=False)
    lean = MPC(p, r_w=1e-4)
    r = simulate(exact, Step(final=-0.02), 80 * 0.05, record_step=0.05)
    calls = [
        (float(r.t[i]), float(r.z[i]), float(r.z_dot[i]), float(r.reference[i, 0]))
        for i in range(len(r.t) - 1)
    ]
    exact.reset()
    lean.reset()
    a = np.array(
        [exact.altitude_thrust(t, z, zd, 0.0, 0.0, zr, 0.0, 0.0) for t, z, zd, zr in calls]
    )
    b = np.array([lean.altitude_thrust(t, z, zd, 0.0, 0.0, zr, 0.0, 0.0) for t, z, zd, zr in calls])
    return [
        Row(
            SECTION,
            "MPC move at r_w = 1e-4 vs exact optimum (no constraint active)",
            Stats.of([float(np.max(np.abs(a - b)))], "N"),
            ("<=", 1e-6),
            note="80 samples of a 2 cm climb; moves checked against an enumerated QP in tests",
        )
    ]


def mpc_run(quick: bool) -> list[Row]:
    from quadanalysis.controllers.mpc import MPC

    p = QuadParams()
    fns = {
        "compiled": lambda: simulate(MPC(p), STEP, DURATION, jit=True).z,
        "python": lambda: simulate(MPC(p), STEP, DURATION, jit=False).z,
    }
    stats = measure_group(fns, repeats=3 if quick else 7, warmup=1, scale=1e3, unit="ms")
    return [
        Row(SECTION, "MPC 20 s run, plant compiled between samples", stats["compiled"]),
        Row(SECTION, "MPC 20 s run, pure-Python engine", stats["python"]),
        Row(
            SECTION,
            "MPC 20 s run speed-up from the compiled plant",
            ratio_stats(stats["python"], stats["compiled"]),
        ),
    ]


def run(quick: bool = False) -> Section:
    rows = single_runs(quick) + mpc_run(quick) + first_calls() + batches(quick) + mpc_exactness()
    details = {
        "jit_available": compiled.available(),
        "compile_seconds_this_process": compiled.compile_seconds(),
    }
    return Section("Speed (compiled kernels, metrics-only batches, exact MPC step)", rows, details)
