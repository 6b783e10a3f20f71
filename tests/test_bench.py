"""The benchmark helpers compute the right things (no timed assertions: targets live in bench/).

* the timing helper's statistics, paired ratios and line fits;
* the python-control closed loops the engine is benchmarked against give the engine's
  trajectory to tolerance (so the comparison is like with like);
* the MPC replay reproduces the recorded run, its "constraints active" window really has an
  active thrust bound in the QP and its "inactive" window none, the closed form equals OSQP there,
  and cvxpy solves the same QP (when the optional bench extra is installed);
* the speed section's solve_ivp loops and bare compiled loop are the engine's closed loop.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench import bench_mpc, bench_simulation, bench_speed  # noqa: E402
from bench.common import (  # noqa: E402
    Row,
    Stats,
    as_jsonable,
    check_target,
    format_table,
    line_fit,
    machine_info,
    measure,
    measure_group,
    ratio_stats,
    row_from_any,
)
from quadanalysis.config import load_config  # noqa: E402
from quadanalysis.controllers.mpc import MPC  # noqa: E402
from quadanalysis.params import QuadParams  # noqa: E402
from quadanalysis.references import Step  # noqa: E402
from quadanalysis.simulate import HoverPlant, simulate  # noqa: E402

control = pytest.importorskip("control")


# ---------------------------------------------------------------- timing helper, fits, rows
def test_stats_median_min_max():
    s = Stats.of([3.0, 1.0, 2.0, 10.0], "ms")
    assert (s.median, s.min, s.max, s.n) == (2.5, 1.0, 10.0, 4)
    assert s.scaled(1e-3, "s").median == pytest.approx(2.5e-3)
    rate = s.inverted(20.0, "x/s")
    assert (rate.min, rate.max) == (2.0, 20.0)


def test_measure_counts_calls_and_normalises():
    calls = {"fn": 0, "setup": 0}

    def fn():
        calls["fn"] += 1

    def setup():
        calls["setup"] += 1

    stats = measure(fn, repeats=5, warmup=2, setup=setup, per=10.0, scale=1e6, unit="µs")
    assert calls == {"fn": 7, "setup": 7}
    assert stats.n == 5 and stats.unit == "µs"
    assert 0.0 <= stats.min <= stats.median <= stats.max


def test_measure_group_interleaves_and_pairs_ratios():
    order = []
    fns = {"a": lambda: order.append("a"), "b": lambda: order.append("b")}
    stats = measure_group(fns, repeats=3, warmup=1)
    assert order == ["a", "b"] * 4
    ratio = ratio_stats(Stats.of([2.0, 4.0, 9.0], "s"), Stats.of([1.0, 2.0, 3.0], "s"))
    assert ratio.values == (2.0, 2.0, 3.0) and ratio.median == 2.0
    with pytest.raises(ValueError):
        ratio_stats(stats["a"], Stats.of([1.0], "s"))


def test_line_fit_exact_and_noisy():
    fit = line_fit([10.0, 20.0, 40.0], [1.0 + 2.0 * x for x in (10.0, 20.0, 40.0)])
    assert fit["slope"] == pytest.approx(2.0) and fit["intercept"] == pytest.approx(1.0)
    assert fit["r2"] == pytest.approx(1.0)
    assert line_fit([0.0, 1.0, 2.0, 3.0], [0.0, 1.0, 0.0, 1.0])["r2"] < 0.5


def test_targets_rows_and_table():
    s = Stats.of([20.0, 24.0, 30.0], "µs")
    assert check_target(s, ("<=", 25.0)) == "PASS"
    assert check_target(s, ("<=", 23.0)) == "MISS"
    assert check_target(s, (">=", 20.0)) == "PASS"
    assert check_target(None, ("<=", 1.0)) == "n/a"
    assert check_target(s, None) == "—"
    row = Row("1 x", "thing", s, ("<=", 25.0))
    assert row.status == "PASS" and row.target_text == "≤ 25.0 µs"
    loose = row_from_any("robustness", {"name": "r", "median": 2.0, "unit": "s",
                                        "target": ["<=", 1.0]})  # fmt: skip
    assert loose.status == "MISS" and loose.section == "robustness"
    table = format_table([row, loose])
    assert "PASS" in table and "MISS" in table
    assert as_jsonable({"r": row, "x": math.nan})["x"] is None


def test_machine_info_has_the_description():
    info = machine_info()
    for key in ("cpu_model", "cores", "memory_bytes", "python", "packages"):
        assert key in info
    assert info["packages"]["numpy"] == np.__version__


# ---------------------------------------------------------------- python-control reference
DURATION = 5.0  # shorter than the benchmark's 20 s: the test only checks agreement


def _engine_run(name: str, duration: float = DURATION):
    config = load_config(None)
    law = config.make_controller(name, **bench_simulation.CONTROLLERS[name])
    result = simulate(law, Step(final=-1.0), duration, plant=HoverPlant(config.vehicle))
    return law, result


@pytest.mark.parametrize("name", ["pid", "smc"])
def test_python_control_loop_matches_engine(name):
    law, ours = _engine_run(name)
    t = bench_simulation.time_grid(DURATION)
    np.testing.assert_allclose(t, ours.t, atol=1e-12)
    loop = bench_simulation.closed_loop(law)
    # the benchmark's settings (RK45 defaults)
    ref = bench_simulation.pc_response(loop, t, Step(final=-1.0))
    z, z_dot, u1 = ref.outputs
    # sample-and-hold at 1 ms and backward-Euler integral vs the continuous loop: O(1 ms)
    assert np.max(np.abs(z - ours.z)) < 3e-3
    assert np.max(np.abs(z_dot - ours.z_dot)) < 3e-2
    assert abs(z[-1] - ours.z[-1]) < 2e-3
    # tight tolerances: the remaining difference is the engine's sample-and-hold, not RK45
    tight = bench_simulation.pc_response(loop, t, Step(final=-1.0), rtol=1e-9, atol=1e-11)
    assert np.max(np.abs(tight.outputs[0] - ours.z)) < 2e-3
    # the one-nlsys variant is the same system
    fused = bench_simulation.fused_closed_loop(law)
    fused_ref = bench_simulation.pc_response(fused, t, Step(final=-1.0), rtol=1e-9, atol=1e-11)
    assert np.max(np.abs(fused_ref.outputs[0] - tight.outputs[0])) < 1e-6
    assert np.max(np.abs(fused_ref.outputs[2] - tight.outputs[2])) < 1e-4


def test_pid_closed_loop_settles_like_the_engine():
    law, ours = _engine_run("pid", 20.0)
    t = bench_simulation.time_grid(20.0, 1e-2)
    ref = bench_simulation.pc_response(bench_simulation.closed_loop(law), t, Step(final=-1.0))
    assert ref.outputs[0][-1] == pytest.approx(ours.z[-1], abs=2e-3)
    # same law at t = 0, except that the engine's backward-Euler integral already holds
    # Ki·dt·e(0) at the first sample (the continuous integrator starts at 0)
    first_error = 0.0 - (-1.0)
    assert ref.outputs[2][0] + law.Ki * law.sample_time * first_error == pytest.approx(
        ours.u1[0], rel=1e-12
    )


# ---------------------------------------------------------------- MPC step
@pytest.fixture(scope="module")
def mpc_traces():
    mpc = bench_mpc.table1_mpc()
    active = bench_mpc.trace_of(mpc, bench_mpc.ACTIVE_STEP)
    inactive = bench_mpc.trace_of(bench_mpc.table1_mpc(), bench_mpc.INACTIVE_STEP)
    return mpc, active, inactive


def test_mpc_replay_reproduces_the_run(mpc_traces):
    mpc, active, _ = mpc_traces
    result = bench_mpc.record_run(mpc, bench_mpc.ACTIVE_STEP)
    n = len(active.u1)
    np.testing.assert_array_equal(active.u1, result.u1[:n])
    span = bench_mpc.window(active.active)
    replay = bench_mpc.MPCReplay(mpc, active, span)
    replay.setup()
    np.testing.assert_array_equal(replay(), active.u1[span])
    assert len(replay) == bench_mpc.WINDOW


def test_mpc_windows_are_active_and_inactive(mpc_traces):
    mpc, active, inactive = mpc_traces
    span = bench_mpc.window(active.active)
    assert active.active[span].all()
    # active means the QP answer differs from the unconstrained closed form
    design = mpc.design
    for k in range(span.start, span.stop):
        free = active.u_prev[k] + design.K_y * active.z_d[k] - design.K_mpc @ active.x[k]
        assert abs(free - active.u1[k]) > 1e-3
    # the thrust bound binds in the first samples of the big climb
    assert np.isclose(active.u1[span], mpc.params.U1_max, atol=1e-6).any()
    quiet = bench_mpc.window(~inactive.active)
    assert not inactive.active[quiet].any()
    closed = MPC(QuadParams(), solver="closed-form", constrain_thrust=False)
    replay = bench_mpc.MPCReplay(closed, inactive, quiet)
    replay.setup()
    np.testing.assert_allclose(replay(), inactive.u1[quiet], atol=1e-6)


def test_window_finds_consecutive_runs():
    mask = np.array([0, 1, 1, 0, 1, 1, 1, 1, 0], dtype=bool)
    assert bench_mpc.window(mask, 3) == slice(4, 7)
    with pytest.raises(ValueError):
        bench_mpc.window(mask, 5)


class _FakeClock:
    """A time source that only moves when a fake replay says so, s."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


class _FakeReplay:
    """A window of ``calls`` calls taking ``per_call`` s each; ``setup`` takes 1 s."""

    def __init__(self, name, clock, log, per_call, calls=4, with_setup=True):
        self.name, self.clock, self.log = name, clock, log
        self.per_call, self.calls = per_call, calls
        self.ready = not with_setup
        self.setups = 0
        if with_setup:
            self.setup = self._setup

    def _setup(self):
        self.setups += 1
        self.ready = True
        self.clock.now += 1.0  # far slower than the calls: it must not be timed

    def __call__(self):
        assert self.ready, "a pass ran without its setup()"
        self.ready = not hasattr(self, "setup")
        self.log.append(self.name)
        self.clock.now += self.per_call * self.calls

    def __len__(self):
        return self.calls


def test_measure_replays_times_consecutive_passes_per_call_without_setup():
    clock, log = _FakeClock(), []
    fast = _FakeReplay("fast", clock, log, 2e-6)
    slow = _FakeReplay("slow", clock, log, 5e-4, calls=3, with_setup=False)
    stats = bench_mpc.measure_replays(
        {"fast": fast, "slow": slow},
        repeats=3,
        warmup=1,
        passes={"fast": 5, "slow": 2},
        clock=clock,
    )
    # interleaved: every repeat (the warm-up one too) runs all passes of each, in turn
    assert log == (["fast"] * 5 + ["slow"] * 2) * 4
    assert fast.setups == 20  # one before every pass
    assert stats["fast"].unit == "µs" and stats["fast"].n == 3
    assert stats["fast"].values == pytest.approx((2.0, 2.0, 2.0))
    assert stats["slow"].values == pytest.approx((500.0, 500.0, 500.0))


def test_measure_replays_rejects_bad_counts():
    replay = _FakeReplay("a", _FakeClock(), [], 1e-6)
    with pytest.raises(ValueError):
        bench_mpc.measure_replays({"a": replay}, repeats=1, passes=0)
    with pytest.raises(ValueError):
        bench_mpc.measure_replays({"a": replay}, repeats=0)


@pytest.mark.parametrize("solver", ["OSQP", "CLARABEL"])
def test_cvxpy_solves_the_same_qp(mpc_traces, solver):
    pytest.importorskip("cvxpy")
    if solver not in bench_mpc.cvxpy_solvers():
        pytest.skip(f"cvxpy solver {solver} not installed")
    mpc, active, _ = mpc_traces
    span = bench_mpc.window(active.active)
    replay = bench_mpc.CvxpyReplay(bench_mpc.CvxpyMPC(mpc, solver), active, span)
    out = np.array(replay())
    assert replay.qp.failures == 0
    np.testing.assert_allclose(out, active.u1[span], atol=1e-4)


def test_do_mpc_solves_the_climb_at_the_thrust_bound(mpc_traces):
    pytest.importorskip("do_mpc")
    mpc, active, _ = mpc_traces
    span = bench_mpc.window(active.active)
    replay = bench_mpc.DoMPCReplay(mpc, active, span, calls=3)
    out = np.array(replay())
    # the 20 m climb's first samples: full thrust, as ours (the upper bound binds)
    assert len(replay) == 3
    np.testing.assert_allclose(out, mpc.params.U1_max, rtol=1e-6)
    np.testing.assert_allclose(out, active.u1[span][:3], rtol=1e-6)


def test_driver_accepts_other_result_shapes():
    from bench import run as driver

    row = {"name": "robust thing", "median": 1.0, "min": 0.5, "max": 2.0, "unit": "s"}
    from_dict = driver._as_section("robustness", {"rows": [row], "details": {"k": 1}})
    from_list = driver._as_section("robustness", [row, Row("6 robustness", "x", None)])
    assert [r.name for r in from_dict.rows] == ["robust thing"]
    assert from_dict.details == {"k": 1} and len(from_list.rows) == 2
    assert from_list.rows[0].stats.median == 1.0 and from_list.rows[0].status == "—"


# ---------------------------------------------------------------- speed section (issue 13)
@pytest.mark.parametrize("name", sorted(bench_speed.LAWS))
def test_speed_solve_ivp_loop_is_the_engine_loop(name):
    from scipy.integrate import solve_ivp

    p = QuadParams()
    t = bench_simulation.time_grid(5.0)
    rhs, x0 = bench_speed._continuous_rhs(name, p)
    ivp = solve_ivp(rhs, (0.0, 5.0), x0, t_eval=t, rtol=1e-9, atol=1e-11).y[0]
    ours = simulate(bench_speed.LAWS[name](p), Step(final=-1.0), 5.0).z
    # Continuous loop against 1 ms sample-and-hold: a few mm at most, 1 m away from the start.
    assert np.max(np.abs(ivp - ours)) < 5e-3
    assert ours[-1] < -0.5


def test_speed_bare_loop_is_the_engine_pid_run():
    pytest.importorskip("numba")
    p = QuadParams()
    loop = bench_speed._bare_njit()
    out = np.empty((5001, 4))
    pid = bench_speed.LAWS["PID"](p)
    loop(5000, 1e-3, p.m, p.g, pid.Kp, pid.Ki * 1e-3, pid.Kd, p.hover_thrust, -1.0, out)
    ours = simulate(bench_speed.LAWS["PID"](p), Step(final=-1.0), 5.0)
    np.testing.assert_allclose(out[:, 0], ours.z, rtol=0, atol=1e-12)
    # The engine holds the last sample's U1 over the final record; the bare loop computes one.
    np.testing.assert_allclose(out[:-1, 2], ours.u1[:-1], rtol=0, atol=1e-9)


def test_the_report_floor_adds_the_serial_stages_and_spreads_the_cpu_over_the_cores(
    monkeypatch,
):
    from bench import bench_report

    monkeypatch.setattr(bench_report.os, "cpu_count", lambda: 2)
    times = {"import_report": [2.0, 2.4, 2.2], "import_pdf": [0.9, 1.1, 1.0],
             "pdf": [7.0, 6.0, 8.0]}  # fmt: skip
    cpu = Stats.of([30.0, 34.0, 36.0], "s")
    rows = {row.name.split(":")[1].split("(")[0].strip(): row
            for row in bench_report.floor_rows(times, cpu)}  # fmt: skip
    start_up = rows["importing the report's modules and weasyprint"].stats
    assert start_up.values == pytest.approx([2.9, 3.5, 3.2]) and start_up.median == 3.2
    assert rows["the PDF alone"].stats.median == 7.0
    serial = rows["start-up + the PDF"]
    assert serial.stats.median == pytest.approx(10.2)
    assert check_target(serial.stats, serial.target) == "MISS"
    packing = rows["CPU of a build / 2 cores"]
    assert packing.stats.median == pytest.approx(17.0)


def test_the_report_side_by_side_pairs_each_round_and_scales_the_target(monkeypatch, tmp_path):
    from bench import bench_report

    base = tmp_path / "base"
    monkeypatch.setattr(bench_report, "base_tree", lambda revision: base)
    # the uncounted first build of each, then rounds in alternating order: base 20, 18, 16
    # and this tree 10, 12, 8 in the rounds' own order
    walls = iter([99.0, 99.0, 20.0, 10.0, 12.0, 18.0, 16.0, 8.0])
    order = []

    def build(tree):
        order.append("base" if tree == base else "here")
        return next(walls)

    monkeypatch.setattr(bench_report, "_build", build)
    rows = {row.name: row for row in bench_report.side_by_side(3)}
    assert order == ["base", "here", "base", "here", "here", "base", "base", "here"]
    ratio = rows["report / the issue's base build (side by side)"]
    assert ratio.stats.values == pytest.approx([0.5, 12 / 18, 0.5])
    assert ratio.target == ("<=", pytest.approx(10.0 / 17.5))
    assert ratio.status == "PASS"
    assert f"{0.5 * 17.5:.1f} s" in ratio.note
    assert rows["side by side: this tree, wall"].stats.values == (10.0, 12.0, 8.0)


def test_the_report_side_by_side_says_why_when_the_base_is_missing(monkeypatch):
    from bench import bench_report

    def missing(revision):
        raise OSError(f"revision {revision} is not in this clone")

    monkeypatch.setattr(bench_report, "base_tree", missing)
    (row,) = bench_report.side_by_side(2)
    assert row.status == "n/a" and bench_report.ISSUE_BASE_REVISION in row.note


def test_the_report_side_by_side_reports_a_failed_build_with_its_stderr(monkeypatch, tmp_path):
    import subprocess

    from bench import bench_report

    monkeypatch.setattr(bench_report, "base_tree", lambda revision: tmp_path)

    def failing(tree):
        raise subprocess.CalledProcessError(2, ["python"], stderr=b"config: bad value\n")

    monkeypatch.setattr(bench_report, "_build", failing)
    (row,) = bench_report.side_by_side(2)
    assert row.status == "n/a" and row.note == "config: bad value"
