"""The compiled 6-DOF kernels (quadanalysis.compiled.full, .sixdof) against the pure-Python
engine.

The pure-Python engine is the reference: FullPlant and DisturbedFullPlant runs with the PD
attitude stabilizer and the PID, SMC and open-loop laws (and slow Python laws held between
their samples, and stacks of laws) must equal it to 1e-12 on every record, input, signal and
summary figure, singly and in batches, and fall back to it for what the kernels do not cover.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from quadanalysis.attitude import PDAttitude
from quadanalysis.controllers.pid import PID
from quadanalysis.controllers.smc import SMC
from quadanalysis.params import QuadParams
from quadanalysis.references import Sinusoid, Step
from quadanalysis.robustness.plants import DisturbedFullPlant
from quadanalysis.robustness.wrappers import MultiRate, StackedControllers
from quadanalysis.simulate import FullPlant, OpenLoop, simulate

numba = pytest.importorskip("numba")

PRESETS = ("os4", "os4-ii", "luukkonen-2011")
LAWS = {
    "pid": lambda p, a: PID(p, attitude=a),
    "pid-filter-clamping": lambda p, a: PID(
        p, derivative_filter=0.02, anti_windup="clamping", attitude=a
    ),
    "pid-back-calculation": lambda p, a: PID(
        p, anti_windup="back-calculation", dt=5e-3, attitude=a
    ),
    "smc-sgn": lambda p, a: SMC(p, attitude=a),
    "smc-sat": lambda p, a: SMC(p, switching="sat", attitude=a),
    "smc-tanh": lambda p, a: SMC(p, switching="tanh", boundary_layer=0.05, attitude=a),
    "smc-tilt-clamp": lambda p, a: SMC(p, min_tilt_cosine=0.9, attitude=a),
    "open-loop": lambda p, a: OpenLoop(p, thrust=1.02 * p.hover_thrust),
}
REFERENCE = Step(final=-1.0)


def tilted(phi=0.3, theta=-0.2, psi=0.1):
    x0 = np.zeros(12)
    x0[0], x0[1], x0[2], x0[3], x0[4], x0[5] = phi, 0.5, theta, -0.4, psi, 0.2
    return x0


def assert_equal_runs(a, b, tol=1e-12, summary=True):
    """Two results equal to ``tol`` (absolute and relative) everywhere, NaN for NaN."""
    assert a.t.shape == b.t.shape and np.array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.reference, b.reference)
    for name in ("state", "u", "u1_commanded"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=tol, atol=tol)
    assert set(a.signals) == set(b.signals)
    for key in a.signals:
        np.testing.assert_allclose(a.signals[key], b.signals[key], rtol=tol, atol=tol)
    np.testing.assert_array_equal(a.diverged, b.diverged)
    np.testing.assert_array_equal(a.divergence_time, b.divergence_time)
    for name in ("peak_thrust", "control_total_variation", "time_at_limit"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=tol, atol=tol)
    np.testing.assert_array_equal(a.measurement_faults, b.measurement_faults)
    fields = ("peak_thrust", "control_total_variation", "time_at_limit")
    if summary:  # the rest of the summary (settings, plant, counts) exactly
        assert {k: v for k, v in a.summary().items() if k not in fields} == {
            k: v for k, v in b.summary().items() if k not in fields
        }


def both(make, duration, reference=REFERENCE, **options):
    fast = simulate(make(), reference, duration, jit=True, **options)
    slow = simulate(make(), reference, duration, jit=False, **options)
    assert fast.engine == "compiled" and slow.engine == "python"
    return fast, slow


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("kinematics", ("paper", "exact"))
@pytest.mark.parametrize("law", sorted(LAWS))
def test_single_runs_equal_the_python_engine(law, kinematics, preset):
    p = QuadParams.preset(preset)
    attitude = PDAttitude(p)
    saturate = law.startswith("smc") or "back" in law  # limits active in some of the runs
    fast, slow = both(
        lambda: LAWS[law](p, attitude),
        1.5,
        plant=FullPlant(p, kinematics=kinematics),
        x0=tilted(),
        saturate=saturate,
    )
    assert_equal_runs(fast, slow)
    assert np.isfinite(fast.state).all()  # a meaningful comparison, not NaN against NaN
    if law != "open-loop":
        assert np.ptp(fast.u[:, 1]) > 0.0  # the stabilizer acted
    if saturate and law.startswith("smc"):
        assert fast.time_at_limit > 0.0  # the limits were hit


def test_attitude_options_gyroscopic_terms_and_record_steps():
    p = QuadParams.preset("os4-ii")
    attitude = PDAttitude(p, natural_frequency=(12.0, 7.0, 4.0), damping=(0.9, 0.4, 1.2))
    for law in ("pid-filter-clamping", "smc-tanh"):
        fast, slow = both(
            lambda law=law: LAWS[law](p, attitude),
            2.0,
            reference=Sinusoid(amplitude=0.5, period=2.0, offset=-1.0),
            plant=FullPlant(p, omega_r=40.0, kinematics="exact"),
            x0=tilted(0.5, 0.4, -0.3),
            record_step=0.005,
            thrust_limits=(1.0, 1.6 * p.hover_thrust),
        )
        assert_equal_runs(fast, slow)
    # no stabilizer at all: U2..U4 = 0
    fast, slow = both(lambda: PID(p), 1.0, plant=FullPlant(p), x0=tilted())
    assert_equal_runs(fast, slow)
    assert np.all(fast.u[:, 1:] == 0.0)


def test_a_torque_pulse_equals_the_python_engine():
    p = QuadParams.preset("os4")
    attitude = PDAttitude(p)
    for kinematics in ("paper", "exact"):
        plant = DisturbedFullPlant(p, torque=0.5, start=0.3, duration=0.1, kinematics=kinematics)
        for law in ("pid", "smc-sat"):
            fast, slow = both(lambda law=law: LAWS[law](p, attitude), 1.5, plant=plant)
            assert_equal_runs(fast, slow)
            assert np.abs(fast.state[:, 0]).max() > 1e-3  # the pulse rolled the vehicle
    # the same run without the pulse differs: the kernel applies it
    level = simulate(LAWS["pid"](p, attitude), REFERENCE, 1.5, plant=FullPlant(p), jit=True)
    assert np.abs(level.state[:, 0]).max() == 0.0


def test_diverging_runs_equal_the_python_engine():
    p = QuadParams.preset("os4")
    attitude = PDAttitude(p)
    x0 = tilted()
    x0[7] = 5000.0  # leaves the 100 m bound within the first samples
    for law in ("pid", "smc-sgn", "pid-back-calculation"):
        fast, slow = both(lambda law=law: LAWS[law](p, attitude), 1.0, plant=FullPlant(p), x0=x0)
        assert_equal_runs(fast, slow)
        assert fast.diverged and 0.0 < fast.divergence_time < 0.1
        assert np.isnan(fast.state[-1]).all() and np.isfinite(fast.state[0]).all()
    # diverged at the first sample: no signals, as on the Python engine
    x0[6] = 1000.0
    fast, slow = both(lambda: LAWS["pid"](p, attitude), 0.5, plant=FullPlant(p), x0=x0)
    assert_equal_runs(fast, slow)
    assert fast.divergence_time == 0.0 and fast.signals == {}
    # gimbal lock of the exact map: NaN rates, a divergence (between controller samples)
    x0 = tilted(0.2, math.pi / 2 - 1e-4, 0.0)
    fast, slow = both(
        lambda: LAWS["pid-back-calculation"](p, attitude),
        0.5,
        plant=FullPlant(p, kinematics="exact"),
        x0=x0,
    )
    assert_equal_runs(fast, slow)
    assert fast.diverged


def _batch_setup(p, n, seed=7):
    rng = np.random.default_rng(seed)
    x0 = np.zeros((n, 12))
    x0[:, 0] = rng.uniform(-0.6, 0.6, n)
    x0[:, 2] = rng.uniform(-0.6, 0.6, n)
    x0[:, 5] = rng.uniform(-1.0, 1.0, n)
    x0[:, 6] = rng.uniform(-0.5, 0.5, n)
    x0[4, 7] = 5000.0  # this run diverges
    plant = DisturbedFullPlant(
        p,
        torque=rng.uniform(-1.0, 1.0, n),
        start=rng.uniform(0.0, 1.0, n),
        duration=rng.uniform(0.05, 0.3, n),
        kinematics="exact",
    )
    return x0, plant


@pytest.mark.parametrize("law", sorted(LAWS))
def test_batches_equal_the_python_engine(law):
    p = QuadParams.preset("luukkonen-2011")
    attitude = PDAttitude(p)
    n = 11
    x0, plant = _batch_setup(p, n)
    fast, slow = both(
        lambda: LAWS[law](p, attitude), 1.5, plant=plant, x0=x0, record_step=0.01, saturate=True
    )
    assert_equal_runs(fast, slow)
    assert fast.diverged[4] and fast.diverged.sum() == 1
    assert np.isnan(fast.state[4, -1]).all() and np.isfinite(fast.state[5]).all()


@pytest.mark.parametrize("jit", (True, False))
def test_a_batch_equals_its_single_runs(jit):
    p = QuadParams.preset("os4")
    attitude = PDAttitude(p)
    n = 5
    x0, plant = _batch_setup(p, n, seed=3)
    for law in ("pid-filter-clamping", "smc-tanh"):
        batch = simulate(LAWS[law](p, attitude), REFERENCE, 1.0, plant=plant, x0=x0,
                         saturate=True, jit=jit)  # fmt: skip
        for i in range(n):
            single_plant = DisturbedFullPlant(
                p,
                torque=float(plant.torque[i]),
                start=float(plant.start[i]),
                duration=float(plant.duration[i]),
                kinematics="exact",
            )
            single = simulate(LAWS[law](p, attitude), REFERENCE, 1.0, plant=single_plant,
                              x0=x0[i], saturate=True, jit=jit)  # fmt: skip
            assert single.engine == batch.engine == ("compiled" if jit else "python")
            assert_equal_runs(batch.run(i), single, summary=False)


def test_a_stack_of_laws_with_chosen_records_and_metrics_equals_the_python_engine():
    p = QuadParams.preset("os4")
    attitude = PDAttitude(p)
    x0, plant = _batch_setup(p, 12, seed=11)

    def make():
        constant = OpenLoop(p, thrust=p.hover_thrust)
        constant.attitude = attitude  # a stack shares one stabilizer
        return StackedControllers(
            [
                (PID(p, attitude=attitude, derivative_filter=0.01), 4),
                (constant, 2),
                (SMC(p, switching="sat", attitude=attitude), 6),
            ]
        )

    fast, slow = both(make, 1.0, plant=plant, x0=x0, saturate=True)
    assert_equal_runs(fast, slow)
    assert set(fast.signals) == {"integral", "s"}
    assert np.isnan(fast.signals["s"][:6]).all() and np.isfinite(fast.signals["s"][6:]).all()
    fast, slow = both(make, 1.0, plant=plant, x0=x0, record_runs=[1, 4, 9], metrics=True)
    assert_equal_runs(fast, slow)
    for key in fast.metrics:
        np.testing.assert_allclose(fast.metrics[key], slow.metrics[key], rtol=1e-12, atol=1e-12)


def test_the_law_state_after_a_run_is_the_python_engine_s():
    p = QuadParams.preset("os4")
    attitude = PDAttitude(p)
    for jit in (True, False):
        pid = PID(p, derivative_filter=0.02, attitude=attitude)
        smc = SMC(p, attitude=attitude)
        simulate(pid, REFERENCE, 0.5, plant=FullPlant(p), x0=tilted(), jit=jit)
        simulate(smc, REFERENCE, 0.5, plant=FullPlant(p), x0=tilted(), jit=jit)
        if jit:
            compiled_state = (pid._integral, pid._filtered_derivative, smc._s)
        else:
            assert (pid._integral, pid._filtered_derivative, smc._s) == pytest.approx(
                compiled_state, rel=1e-12, abs=1e-12
            )


def _runner():
    from quadanalysis.runs import Runner
    from quadanalysis.settings import load_settings

    return Runner(load_settings(None))


def test_the_mpc_held_between_its_samples_equals_the_python_engine():
    from quadanalysis.robustness.coupled import coupled_controller

    runner = _runner()
    p = runner.settings.vehicle
    attitude = PDAttitude(p)

    def make():
        law = coupled_controller(runner, "mpc", attitude)
        assert type(law) is MultiRate
        return law

    fast, slow = both(make, 1.0, plant=FullPlant(p), x0=tilted(), saturate=True)
    assert_equal_runs(fast, slow)
    assert "delta_U1" in fast.signals
    x0, plant = _batch_setup(p, 6, seed=5)
    progress = {True: [], False: []}
    for jit in (True, False):
        result = simulate(make(), REFERENCE, 1.0, plant=plant, x0=x0, saturate=True, jit=jit,
                          progress=progress[jit].append)  # fmt: skip
        progress[jit] = (progress[jit], result)
    assert progress[True][0] == progress[False][0]
    assert progress[True][1].engine == "compiled"
    assert_equal_runs(progress[True][1], progress[False][1])


def test_the_coupled_batch_runs_compiled_and_equals_the_python_engine(monkeypatch):
    from quadanalysis.robustness import coupled

    runner = _runner()
    settings = dataclasses.replace(runner.settings.robustness, coupled_duration=1.5)
    cases = coupled.coupled_cases(settings)
    names = ("pid", "mpc", "smc")
    results = {}
    for flag in ("1", "0"):
        monkeypatch.setenv("QUADANALYSIS_JIT", flag)
        results[flag] = coupled.coupled_batch(runner, settings, names, cases, kinematics="exact")
    for key, fast in results["1"].items():
        assert fast.engine == "compiled" and results["0"][key].engine == "python"
        assert_equal_runs(fast, results["0"][key])
    studies = {}
    for flag in ("1", "0"):
        monkeypatch.setenv("QUADANALYSIS_JIT", flag)
        studies[flag] = coupled.coupled_study(runner, settings, keep_series=True)
    _assert_close_tree(studies["1"], studies["0"])


def _assert_close_tree(a, b, path="study"):
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for key in a:
            _assert_close_tree(a[key], b[key], f"{path}/{key}")
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_close_tree(x, y, f"{path}[{i}]")
    elif isinstance(a, float) and not isinstance(a, bool):
        assert (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, rel=1e-12, abs=1e-12), (
            path
        )
    else:
        assert a == b, path


def test_what_the_kernels_do_not_cover_runs_on_the_python_engine(monkeypatch):
    p = QuadParams.preset("os4")
    attitude = PDAttitude(p)
    guarded = simulate(SMC(p, tilt_guard="error", attitude=attitude), REFERENCE, 0.2,
                       plant=FullPlant(p), x0=tilted(), jit=True)  # fmt: skip
    assert guarded.engine == "python"

    class MyPlant(FullPlant):
        pass

    assert simulate(PID(p), REFERENCE, 0.2, plant=MyPlant(p), jit=True).engine == "python"
    # a Python law sampled at every plant step: not worth holding
    from quadanalysis.robustness.wrappers import DelayedOutput

    delayed = DelayedOutput(PID(p, attitude=attitude), 2)
    assert simulate(delayed, REFERENCE, 0.2, plant=FullPlant(p), jit=True).engine == "python"
    monkeypatch.setenv("QUADANALYSIS_JIT", "0")
    assert simulate(PID(p), REFERENCE, 0.2, plant=FullPlant(p)).engine == "python"
    monkeypatch.setenv("QUADANALYSIS_JIT", "1")
    assert simulate(PID(p), REFERENCE, 0.2, plant=FullPlant(p)).engine == "compiled"


def test_the_kernel_is_checked_for_real():
    # The comparison is sensitive: a vehicle 1e-9 heavier already differs beyond 1e-12.
    p = QuadParams.preset("os4")
    attitude = PDAttitude(p)
    a = simulate(PID(p, attitude=attitude), REFERENCE, 1.0, plant=FullPlant(p), x0=tilted(),
                 jit=True)  # fmt: skip
    heavier = p.with_changes(m=p.m * (1 + 1e-9))
    b = simulate(PID(p, attitude=attitude), REFERENCE, 1.0, plant=FullPlant(heavier),
                 x0=tilted(), jit=False)  # fmt: skip
    with pytest.raises(AssertionError):
        np.testing.assert_allclose(a.state, b.state, rtol=1e-12, atol=1e-12)


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    phi=st.floats(-1.2, 1.2),
    theta=st.floats(-1.2, 1.2),
    psi=st.floats(-3.0, 3.0),
    rates=st.tuples(*[st.floats(-3.0, 3.0)] * 3),
    mass_scale=st.floats(0.5, 2.0),
    inertia_scale=st.floats(0.5, 2.0),
    law=st.sampled_from(["pid", "pid-filter-clamping", "smc-sgn", "smc-tanh", "smc-tilt-clamp"]),
    kinematics=st.sampled_from(["paper", "exact"]),
    saturate=st.booleans(),
)
def test_random_attitudes_and_vehicles_equal_the_python_engine(
    phi, theta, psi, rates, mass_scale, inertia_scale, law, kinematics, saturate
):
    base = QuadParams.preset("os4")
    p = base.with_changes(
        m=base.m * mass_scale, Ixx=base.Ixx * inertia_scale, Iyy=base.Iyy / inertia_scale
    )
    x0 = np.zeros(12)
    x0[0], x0[2], x0[4] = phi, theta, psi
    x0[1], x0[3], x0[5] = rates
    attitude = PDAttitude(p)
    plant = FullPlant(p, kinematics=kinematics)
    fast, slow = both(lambda: LAWS[law](p, attitude), 0.6, plant=plant, x0=x0,
                      saturate=saturate, record_step=0.002)  # fmt: skip
    assert_equal_runs(fast, slow)


def test_without_numba_the_python_engine_runs(monkeypatch):
    from quadanalysis import compiled

    monkeypatch.setattr(compiled, "available", lambda: False)
    p = QuadParams.preset("os4")
    result = simulate(PID(p, attitude=PDAttitude(p)), REFERENCE, 0.2, plant=FullPlant(p), jit=True)
    assert result.engine == "python"


def test_a_slow_python_law_alone_is_held_and_batch_progress_is_the_same():
    from quadanalysis.controllers.mpc import MPC

    p = QuadParams.preset("os4")
    attitude = PDAttitude(p, natural_frequency=2.0)  # slow enough for a 50 ms sample
    fast, slow = both(lambda: MPC(p, attitude=attitude), 1.0, plant=FullPlant(p), x0=tilted(0.05))
    assert_equal_runs(fast, slow)
    x0, plant = _batch_setup(p, 6, seed=2)
    seen = {True: [], False: []}
    results = {
        jit: simulate(
            PID(p, attitude=attitude),
            REFERENCE,
            1.0,
            plant=plant,
            x0=x0,
            jit=jit,
            progress=seen[jit].append,
        )  # fmt: skip
        for jit in (True, False)
    }
    assert results[True].engine == "compiled"
    assert seen[True] == seen[False] and len(seen[True]) == 21
    assert_equal_runs(results[True], results[False])
