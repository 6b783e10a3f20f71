"""The campaigns' compiled kernel (quadanalysis.compiled.uncertain) against the pure-Python engine.

The pure-Python engine is the reference: on the uncertain hover plant (every parameter per run,
with and without the motor-lag state, force, gust), under measurement noise, output delay,
thrust saturation and stacked controllers, the kernel must give the same runs (every state
record, input, signal, flag and online metric) to 1e-12, singly and in batches, and a campaign
chunk must give the same columns bit for bit with the kernel on and off. Without numba the
compiled comparisons are skipped; the metrics-only campaign checks still run.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadanalysis import compiled
from quadanalysis.controllers.lqr import LQR
from quadanalysis.controllers.pid import PID
from quadanalysis.controllers.smc import SMC
from quadanalysis.params import QuadParams
from quadanalysis.references import Step
from quadanalysis.robustness.campaign import (
    BatchJob,
    draw_uncertainties,
    run_metrics,
    simulate_jobs,
)
from quadanalysis.robustness.chunks import run_chunk, with_robustness
from quadanalysis.robustness.plants import UncertainHoverPlant
from quadanalysis.robustness.wrappers import (
    DelayedOutput,
    MultiRate,
    NoiseStreams,
    NoisyMeasurement,
    StackedControllers,
)
from quadanalysis.runs import Runner
from quadanalysis.settings import load_settings
from quadanalysis.simulate import simulate

needs_numba = pytest.mark.skipif(not compiled.available(), reason="numba is not installed")

P = QuadParams.preset("os4")
STEP = Step(final=-1.0)
LAWS = {
    "pid": lambda: PID(P),
    "pid-filter-clamping": lambda: PID(P, derivative_filter=0.02, anti_windup="clamping"),
    "pid-back-calculation": lambda: PID(P, anti_windup="back-calculation", dt=5e-3),
    "smc-sgn": lambda: SMC(P),
    "smc-sat": lambda: SMC(P, switching="sat"),
    "smc-tanh": lambda: SMC(P, switching="tanh", boundary_layer=0.05),
    "lqr": lambda: LQR(P),
    "lqr-no-feedforward": lambda: LQR(P, feedforward=False, tilt_compensation=False, dt=2e-3),
}
N = 6
RNG = np.random.default_rng(11)
MASS = P.m * RNG.uniform(0.7, 1.3, N)
FACTOR = RNG.uniform(0.9, 1.1, N)
FORCE = RNG.uniform(-1.0, 1.0, N)
GUST = RNG.uniform(-2.0, 2.0, N)
LAG = RNG.uniform(0.0, 0.05, N)
LAG[0] = 0.0  # an instantaneous motor inside a lagged batch


def plant(lag: bool, single: bool = False, run: int = 0, **changes) -> UncertainHoverPlant:
    """The test batch's plant (run ``run`` alone as floats if ``single``)."""
    values = {"mass": MASS, "thrust_factor": FACTOR, "force": FORCE, "gust_amplitude": GUST,
              "motor_lag": LAG if lag else None, **changes}  # fmt: skip
    if single:
        values = {k: (None if v is None else float(np.asarray(v)[run]) if np.ndim(v) else v)
                  for k, v in values.items()}  # fmt: skip
    return UncertainHoverPlant(P, gust_start=1.0, gust_period=0.7, **values)


def wrapped(make, *, noise: bool, delay: int, runs: list[int], block: int = 64, streams=None):
    """``make()`` with an output delay and measurement noise (small blocks: several per run)."""
    law = make()
    if delay:
        law = DelayedOutput(law, delay)
    if noise:
        scale = np.linspace(0.5, 1.5, len(runs))
        law = NoisyMeasurement(law, 0.01 * scale, 0.05 * scale, seed=5, run_ids=runs,
                               block=block, streams=streams)  # fmt: skip
    return law


def run_both(make_law, make_plant, duration=3.0, batch_size=None, **options):
    """(compiled, pure-Python) results of the same run, each on fresh objects."""
    out = []
    for jit in (True, False):
        p = make_plant()
        result = simulate(make_law(), STEP, duration, plant=p, x0=p.initial_state(),
                          batch_size=batch_size, jit=jit, **options)  # fmt: skip
        out.append(result)
    fast, slow = out
    assert (fast.engine, slow.engine) == ("compiled", "python")
    return fast, slow


def assert_equal_runs(a, b, tol=1e-12):
    """Two results equal to ``tol`` (absolute and relative) on every record, NaN for NaN."""
    assert a.state.shape == b.state.shape
    for name in ("state", "u", "u1_commanded"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=tol, atol=tol)
    assert set(a.signals) == set(b.signals)
    for key in a.signals:
        np.testing.assert_allclose(a.signals[key], b.signals[key], rtol=tol, atol=tol)
    np.testing.assert_array_equal(a.diverged, b.diverged)
    np.testing.assert_array_equal(a.divergence_time, b.divergence_time)
    for name in ("peak_thrust", "control_total_variation", "time_at_limit"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=tol, atol=tol)
    assert (a.metrics is None) == (b.metrics is None)
    if a.metrics is not None:
        for key in a.metrics:
            np.testing.assert_allclose(a.metrics[key], b.metrics[key], rtol=tol, atol=tol)


@needs_numba
@pytest.mark.parametrize("law", sorted(LAWS))
@pytest.mark.parametrize("lag", [False, True], ids=["no-lag", "lag"])
@pytest.mark.parametrize("noise", [False, True], ids=["clean", "noise"])
def test_batches_equal_the_python_engine(law, lag, noise):
    runs = list(range(N))
    fast, slow = run_both(
        lambda: wrapped(LAWS[law], noise=noise, delay=2 if noise else 0, runs=runs),
        lambda: plant(lag),
        batch_size=N,
        saturate=True,
        record_step=0.01,
        metrics=True,
    )
    assert_equal_runs(fast, slow)
    assert fast.state.shape[-1] == (3 if lag else 2)
    assert np.isfinite(fast.state).all()  # a meaningful comparison, not NaN against NaN
    # the gust and the draws act: no two runs alike
    assert len({round(float(v), 9) for v in fast.state[:, -1, 0]}) == N


@needs_numba
@pytest.mark.parametrize("law", sorted(LAWS))
@pytest.mark.parametrize("lag", [False, True], ids=["no-lag", "lag"])
def test_single_runs_equal_the_python_engine(law, lag):
    run = 3
    fast, slow = run_both(
        lambda: wrapped(LAWS[law], noise=True, delay=1, runs=[run]),
        lambda: plant(lag, single=True, run=run),
        saturate=True,
        metrics=True,
    )
    assert_equal_runs(fast, slow)
    assert np.isfinite(fast.state).all()
    assert isinstance(fast.peak_thrust, float)


@needs_numba
def test_the_noise_and_the_gust_are_seen_by_the_kernel():
    """The kernel's noise and gust change the run: a kernel that dropped them would differ."""
    make = LAWS["pid"]
    noisy, _ = run_both(lambda: wrapped(make, noise=True, delay=0, runs=list(range(N))),
                        lambda: plant(True), batch_size=N)  # fmt: skip
    clean, _ = run_both(make, lambda: plant(True), batch_size=N)
    calm, _ = run_both(make, lambda: plant(True, gust_amplitude=0.0), batch_size=N)
    assert np.abs(noisy.u1 - clean.u1).max() > 1e-3
    assert np.abs(clean.z - calm.z).max() > 1e-4


@needs_numba
@pytest.mark.parametrize("law", ["pid", "smc-sat", "mpc"])
def test_a_diverging_draw_equals_the_python_engine(law):
    """A run pushed away by a large force diverges at the same step, its records NaN after;
    the MPC (its law in Python at its samples, the plant compiled) between two samples, bit
    for bit, its signals NaN from there on too."""
    force = FORCE.copy()
    force[2] = 60.0  # far beyond what the saturated thrust can hold
    make = _mpc if law == "mpc" else LAWS[law]
    fast, slow = run_both(
        lambda: wrapped(make, noise=True, delay=0, runs=list(range(N))),
        lambda: plant(True, force=force),
        duration=6.0,
        batch_size=N,
        saturate=True,
        divergence_bound=5.0,
        metrics=True,
    )
    assert_equal_runs(fast, slow, tol=0.0 if law == "mpc" else 1e-12)
    assert fast.diverged.tolist() == [i == 2 for i in range(N)]
    assert np.isnan(fast.state[2, -1]).all() and np.isnan(fast.metrics["rmse"][2])
    assert np.isfinite(np.delete(fast.state, 2, axis=0)).all()
    if law == "mpc":
        step = fast.divergence_time[2] / 1e-3
        assert abs(step - round(step)) < 1e-6 and round(step) % 50 != 0  # not at a sample
        assert all(np.isnan(v[2, -1]) for v in fast.signals.values())


@needs_numba
@pytest.mark.parametrize("lag", [False, True], ids=["no-lag", "lag"])
def test_stacked_controllers_equal_the_python_engine(lag):
    """PID and SMC side by side, each with its own wrappers, sharing the noise streams."""
    sizes = (4, N - 4)

    def make():
        streams = NoiseStreams(5, 64)
        parts = [
            (wrapped(LAWS["pid-filter-clamping"], noise=True, delay=3, runs=list(range(4)),
                     streams=streams), sizes[0]),
            (wrapped(LAWS["smc-tanh"], noise=True, delay=0, runs=list(range(4, N)),
                     streams=streams), sizes[1]),
        ]  # fmt: skip
        return StackedControllers(parts)

    fast, slow = run_both(make, lambda: plant(lag), batch_size=N, saturate=True, metrics=True)
    assert_equal_runs(fast, slow)
    assert set(fast.signals) == {"integral", "s"}
    assert np.isnan(fast.signals["s"][:4]).all() and np.isfinite(fast.signals["s"][4:]).all()


@needs_numba
def test_metrics_only_batches_keep_no_trace_and_the_same_metrics():
    make = lambda: wrapped(LAWS["smc-sgn"], noise=True, delay=0, runs=list(range(N)))  # noqa: E731
    full, _ = run_both(make, lambda: plant(True), batch_size=N, saturate=True, metrics=True)
    bare, slow = run_both(make, lambda: plant(True), batch_size=N, saturate=True, metrics=True,
                          record_runs=())  # fmt: skip
    assert bare.state.shape[0] == 0 and bare.recorded_runs.size == 0
    assert_equal_runs(bare, slow)
    for key in full.metrics:
        np.testing.assert_array_equal(bare.metrics[key], full.metrics[key])
    some, slow = run_both(make, lambda: plant(True), batch_size=N, saturate=True,
                          record_runs=[1, 4])  # fmt: skip
    assert_equal_runs(some, slow)
    np.testing.assert_array_equal(some.state, full.state[[1, 4]])


@needs_numba
@settings(max_examples=12, deadline=None)
@given(
    mass=st.floats(0.6, 1.5),
    factor=st.floats(0.8, 1.2),
    force=st.floats(-2.0, 2.0),
    gust=st.floats(-3.0, 3.0),
    lag=st.one_of(st.none(), st.floats(0.0, 0.1)),
    law=st.sampled_from(sorted(LAWS)),
)
def test_any_plant_parameters_equal_the_python_engine(mass, factor, force, gust, lag, law):
    def make_plant():
        return UncertainHoverPlant(P, mass=P.m * mass, thrust_factor=factor, force=force,
                                   gust_amplitude=gust, gust_start=0.5, gust_period=0.5,
                                   motor_lag=lag)  # fmt: skip

    fast, slow = run_both(lambda: wrapped(LAWS[law], noise=True, delay=1, runs=[7]),
                          make_plant, duration=1.5, saturate=True, metrics=True)  # fmt: skip
    assert_equal_runs(fast, slow)


# ------------------------------------------------------------------ laws in Python (the MPC)
# A law the kernel does not know runs in Python at its samples, the uncertain plant stepped,
# recorded and checked by the kernel in between: bit for bit the pure-Python engine.


def _mpc():
    from quadanalysis.controllers.mpc import MPC

    return MPC(P)


def _held_engine_calls(monkeypatch):
    """Count the compiled held driver's runs (it must be what ran, not the whole-law kernel)."""
    from quadanalysis.compiled import uncertain

    calls = []
    held = uncertain._run_held

    def counted(*args, **kwargs):
        calls.append(1)
        return held(*args, **kwargs)

    monkeypatch.setattr(uncertain, "_run_held", counted)
    return calls


@needs_numba
@pytest.mark.parametrize("lag", [False, True], ids=["no-lag", "lag"])
@pytest.mark.parametrize("wrappers", [False, True], ids=["bare", "noise-delay"])
def test_python_law_batches_with_a_compiled_plant_equal_the_python_engine(
    lag, wrappers, monkeypatch
):
    calls = _held_engine_calls(monkeypatch)
    runs = list(range(N))
    fast, slow = run_both(
        lambda: wrapped(_mpc, noise=wrappers, delay=2 if wrappers else 0, runs=runs),
        lambda: plant(lag),
        batch_size=N,
        saturate=True,
        record_step=0.01,
        record_runs=[1, 4],
        metrics=True,
    )
    assert calls == [1]
    assert_equal_runs(fast, slow, tol=0.0)
    np.testing.assert_array_equal(fast.solver_failures, slow.solver_failures)
    assert fast.state.shape == (2, 301, 3 if lag else 2)
    assert np.isfinite(fast.state).all() and set(fast.signals)
    # the draws act: no two runs alike
    assert len({round(float(v), 9) for v in fast.metrics["iae"]}) == N


@needs_numba
@pytest.mark.parametrize("lag", [False, True], ids=["no-lag", "lag"])
def test_a_python_law_s_single_run_with_a_compiled_plant_equals_the_python_engine(lag, monkeypatch):
    calls = _held_engine_calls(monkeypatch)
    run = 3
    fast, slow = run_both(
        lambda: wrapped(_mpc, noise=True, delay=1, runs=[run]),
        lambda: plant(lag, single=True, run=run),
        saturate=True,
        metrics=True,
    )
    assert calls == [1]
    assert_equal_runs(fast, slow, tol=0.0)
    assert isinstance(fast.peak_thrust, float) and np.isfinite(fast.state).all()


@needs_numba
def test_a_stack_with_a_python_law_runs_whole_with_a_compiled_plant(monkeypatch):
    """A stack the whole-law kernel cannot take (an MPC beside a PID) runs as one Python law."""
    calls = _held_engine_calls(monkeypatch)

    def make():
        from quadanalysis.controllers.mpc import MPC

        return StackedControllers([(PID(P, dt=0.05), 2), (MPC(P), N - 2)])

    fast, slow = run_both(make, lambda: plant(False), batch_size=N, saturate=True)
    assert calls == [1]
    assert_equal_runs(fast, slow, tol=0.0)


@needs_numba
def test_uncovered_controllers_keep_the_python_engine():
    p = plant(True)
    law = MultiRate(PID(P, dt=1e-2), 1e-3)
    result = simulate(law, STEP, 0.5, plant=p, x0=p.initial_state(), batch_size=N, jit=True)
    assert result.engine == "python"


# ------------------------------------------------------------------ campaign chunks

SMALL = load_settings(None)
SMALL = with_robustness(
    SMALL,
    replace(SMALL.robustness, duration=4.0, gust_start=1.0, record_step=0.01, delay_samples=1),
)


CHUNK_LAWS = ("pid", "smc", "lqr")


def test_metrics_only_campaign_metrics_equal_the_traced_ones():
    """The online metrics a chunk now reads equal the post-hoc metrics on the traces (rmse to
    rounding: a sum in another order; every other column and flag bit for bit)."""
    rs = SMALL.robustness
    draws = draw_uncertainties(rs, 5, start=10)
    jobs = [BatchJob(name, draws, rs) for name in CHUNK_LAWS]
    traced = simulate_jobs(Runner(SMALL), jobs)
    bare = simulate_jobs(Runner(SMALL), jobs, metrics_only=True)
    for a, b in zip(traced, bare, strict=True):
        assert b.state.shape[0] == 0
        ma, mb = run_metrics(a, rs), run_metrics(b, rs)
        assert set(ma) == set(mb)
        for key in ma:
            if key == "rmse":
                np.testing.assert_allclose(mb[key], ma[key], rtol=1e-13, atol=0.0)
            else:
                np.testing.assert_array_equal(mb[key], ma[key], err_msg=key)
        assert np.isfinite(ma["rmse"]).all()


@needs_numba
def test_a_chunk_is_identical_with_the_kernel_on_and_off(monkeypatch):
    calls = []
    kernel = compiled.run_uncertain

    def counted(**options):
        out = kernel(**options)
        calls.append(out is not None)
        return out

    monkeypatch.setattr(compiled, "run_uncertain", counted)
    monkeypatch.setenv(compiled.ENV, "1")
    on = run_chunk(SMALL, CHUNK_LAWS, 3, 9)
    # PID and SMC stacked in one batch, the LQR (another sample time) in its own: all compiled
    assert calls == [True, True]
    monkeypatch.setenv(compiled.ENV, "0")
    off = run_chunk(SMALL, CHUNK_LAWS, 3, 9)
    assert set(on.columns) == set(off.columns)
    for key, column in off.columns.items():
        assert on.columns[key].dtype == column.dtype, key
        np.testing.assert_array_equal(on.columns[key], column, err_msg=key)
    for name in CHUNK_LAWS:
        assert np.isfinite(on.columns[f"{name}.rmse"]).all(), name
    assert math.isfinite(float(np.sum(on.columns["smc.control_total_variation"])))
