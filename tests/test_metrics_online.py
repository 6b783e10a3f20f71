"""Metrics folded in as runs go (simulate(metrics=True)) against quadanalysis.metrics on traces.

The reference is :func:`quadanalysis.metrics.response_metrics` on the full trace of the same
run recorded on the same grid (every plant step, or every 10 ms); the online metrics must
agree with it on both engines, in batches that keep no trace at all.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadanalysis import compiled
from quadanalysis.compiled.online import ONLINE_METRIC_KEYS
from quadanalysis.controllers.pid import PID
from quadanalysis.controllers.smc import SMC
from quadanalysis.metrics import response_metrics
from quadanalysis.params import QuadParams
from quadanalysis.references import Sinusoid, Step, Trapezoid
from quadanalysis.simulate import HoverPlant, SimulationError, simulate

P = QuadParams.preset("os4")
NO_NUMBA = not compiled.available()
ENGINES = [False, pytest.param(True, marks=pytest.mark.skipif(NO_NUMBA, reason="no numba"))]


def trace_metrics(result, band=0.02):
    """response_metrics on a result recorded at every plant step, the step from the run's own
    z(0) to the final reference (as the robustness campaigns take it)."""
    limits = result.thrust_limits
    return response_metrics(
        result.t,
        result.z,
        result.z_ref,
        result.u1,
        hover_thrust=P.hover_thrust,
        limits=limits,
        band=band,
        initial=result.z[0],
        final=result.z_ref[-1],
        max_lag=0.0,  # lag is not an online metric; skip its search
    )


def assert_metrics_match(online, traced, index=None):
    for key in ONLINE_METRIC_KEYS:
        got = online[key] if index is None else online[key][index]
        want = traced[key]
        if math.isnan(want):
            assert math.isnan(got), key
        else:
            assert got == pytest.approx(want, rel=1e-9, abs=1e-10), key


CASES = {
    "pid-step": (lambda: PID(P), Step(final=-1.0), 8.0, False),
    "pid-step-10ms": (lambda: PID(P), Step(final=-1.0), 8.0, False),
    "smc-sgn-step-saturated": (lambda: SMC(P), Step(final=-1.0), 3.0, True),
    "smc-tanh-trapezoid": (
        lambda: SMC(P, switching="tanh"),
        Trapezoid(target=-5.0, rate=1.0, t_start=0.5, hold=1.0),
        10.0,
        True,
    ),
    "pid-sine": (
        lambda: PID(P, dt=5e-3),
        Sinusoid(amplitude=1.0, period=4.0, offset=-1.0, phase=0.3),
        6.0,
        False,
    ),
}


@pytest.mark.parametrize("jit", ENGINES)
@pytest.mark.parametrize("case", sorted(CASES))
def test_online_metrics_equal_the_trace_metrics(case, jit):
    make, reference, duration, saturate = CASES[case]
    rng = np.random.default_rng(3)
    mass = P.m * rng.uniform(0.8, 1.2, 5)
    plant = HoverPlant(P, mass=mass)
    options = {"plant": plant, "batch_size": mass.size, "saturate": saturate, "jit": jit}
    if case.endswith("10ms"):  # metrics on the record grid, as a campaign's traces
        options["record_step"] = 0.01
    lean = simulate(make(), reference, duration, record_runs=(), metrics=True, **options)
    full = simulate(make(), reference, duration, **options)  # the same grid, traces kept
    assert lean.state.shape[0] == 0 and lean.recorded_runs.size == 0
    assert set(lean.metrics) == set(ONLINE_METRIC_KEYS)
    for i in range(mass.size):
        assert_metrics_match(lean.metrics, trace_metrics(full.run(i)), index=i)
    if saturate:  # the time-at-limit sum is exercised, not only zero
        assert np.all(lean.metrics["time_at_limit"] > 0.0)
    # The settling time is a real crossing (not 0 or NaN) where the run settles.
    settled = np.isfinite(lean.metrics["settling_time"])
    assert settled.all() if case.startswith("smc-sgn") else True
    assert np.all(lean.metrics["settling_time"][settled] > 0.0)


@pytest.mark.parametrize("jit", ENGINES)
def test_single_run_metrics_and_a_diverged_run_is_nan(jit):
    result = simulate(PID(P), Step(final=-1.0), 6.0, metrics=True, jit=jit)
    assert_metrics_match(result.metrics, trace_metrics(result))
    assert isinstance(result.metrics["iae"], float)
    x0 = np.array([[0.0, 0.0], [0.0, 3000.0]])
    batch = simulate(PID(P), Step(final=-1.0), 2.0, x0=x0, metrics=True, jit=jit)
    assert batch.diverged.tolist() == [False, True]
    assert all(math.isnan(batch.metrics[k][1]) for k in ONLINE_METRIC_KEYS)
    assert_metrics_match(batch.metrics, trace_metrics(batch.run(0)), index=0)


@pytest.mark.parametrize("jit", ENGINES)
def test_settling_band_and_a_run_never_settled(jit):
    wide = simulate(PID(P), Step(final=-1.0), 8.0, metrics=True, settling_band=0.1, jit=jit)
    assert_metrics_match(wide.metrics, trace_metrics(wide, band=0.1))
    short = simulate(PID(P), Step(final=-1.0), 0.5, metrics=True, jit=jit)
    assert math.isnan(short.metrics["settling_time"])  # still outside the band at the end
    with pytest.raises(ValueError, match="settling_band"):
        simulate(PID(P), Step(final=-1.0), 0.5, metrics=True, settling_band=1.5, jit=jit)


@pytest.mark.parametrize("jit", ENGINES)
def test_recorded_runs_keep_exactly_their_traces(jit):
    mass = P.m * np.array([0.8, 0.9, 1.0, 1.1])
    options = {"plant": HoverPlant(P, mass=mass), "batch_size": 4, "record_step": 0.01}
    every = simulate(SMC(P, switching="sat"), Step(final=-1.0), 1.0, jit=jit, **options)
    some = simulate(SMC(P, switching="sat"), Step(final=-1.0), 1.0, jit=jit,
                    record_runs=[3, 1], **options)  # fmt: skip
    assert some.recorded_runs.tolist() == [1, 3] and some.batch_size == 4
    np.testing.assert_array_equal(some.state, every.state[[1, 3]])
    np.testing.assert_array_equal(some.u, every.u[[1, 3]])
    np.testing.assert_array_equal(some.signals["s"], every.signals["s"][[1, 3]])
    np.testing.assert_array_equal(some.run(3).z, every.run(3).z)
    np.testing.assert_array_equal(some.peak_thrust, every.peak_thrust)  # every run's figures
    with pytest.raises(ValueError, match="index=2"):
        some.run(2)


def test_memory_of_a_metrics_only_batch_does_not_grow_with_the_duration():
    sizes = []
    for duration in (1.0, 4.0):
        r = simulate(PID(P), Step(final=-1.0), duration, batch_size=3, record_runs=(),
                     metrics=True)  # fmt: skip
        arrays = [r.state, r.u, r.u1_commanded, *r.signals.values(), *r.metrics.values()]
        sizes.append(sum(np.asarray(a).nbytes for a in arrays))
    assert sizes[0] == sizes[1]


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"record_runs": [0]}, "applies to batches only"),
        ({"record_runs": [5], "batch_size": 2}, "record_runs"),
        ({"record_runs": [0, 0], "batch_size": 2}, "record_runs"),
        ({"record_runs": [0.5], "batch_size": 2}, "record_runs"),
        ({"metrics": "yes"}, "metrics='yes'"),
    ],
)
def test_bad_record_options_name_themselves(options, match):
    with pytest.raises(SimulationError, match=match):
        simulate(PID(P), Step(final=-1.0), 0.1, **options)
