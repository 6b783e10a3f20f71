"""The compiled kernels (quadanalysis.compiled) against the pure-Python engine.

The pure-Python engine is the reference: the kernels must give the same runs to 1e-12 on
every controller option they cover, on every vehicle preset and scenario, singly and in
batches, and fall back to it for whatever they do not cover.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadanalysis import compiled
from quadanalysis.controllers.pid import PID
from quadanalysis.controllers.smc import SMC
from quadanalysis.params import QuadParams
from quadanalysis.references import Sinusoid, Step, Trapezoid
from quadanalysis.simulate import FullPlant, HoverPlant, OpenLoop, SimulationError, simulate

numba = pytest.importorskip("numba")

SCENARIOS = {
    "step": (Step(final=-1.0), 3.0),
    "trapezoid": (Trapezoid(target=-5.0, rate=1.0, t_start=0.5, hold=1.0), 12.0),
    "sine": (Sinusoid(amplitude=1.0, period=10.0, offset=-1.0, phase=math.pi / 2), 4.0),
}
LAWS = {
    "pid": lambda p: PID(p),
    "pid-filter-clamping": lambda p: PID(p, derivative_filter=0.02, anti_windup="clamping"),
    "pid-back-calculation": lambda p: PID(p, anti_windup="back-calculation", dt=5e-3),
    "smc-sgn": lambda p: SMC(p),
    "smc-sat": lambda p: SMC(p, switching="sat"),
    "smc-tanh": lambda p: SMC(p, switching="tanh", boundary_layer=0.05),
    "open-loop": lambda p: OpenLoop(p, thrust=1.05 * p.hover_thrust),
}
PRESETS = ("os4", "os4-ii", "luukkonen-2011")
P0 = QuadParams()


def assert_equal_runs(a, b, tol=1e-12):
    """Two results (single or batch) equal to ``tol`` (absolute and relative), NaN for NaN."""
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


def both(make, reference, duration, **options):
    fast = simulate(make(), reference, duration, jit=True, **options)
    slow = simulate(make(), reference, duration, jit=False, **options)
    assert fast.engine == "compiled" and slow.engine == "python"
    return fast, slow


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("scenario", sorted(SCENARIOS))
@pytest.mark.parametrize("law", sorted(LAWS))
def test_single_runs_equal_the_python_engine(law, scenario, preset):
    p = QuadParams.preset(preset)
    reference, duration = SCENARIOS[scenario]
    saturate = law.startswith("smc") or "back" in law  # limits active in some of the runs
    fast, slow = both(lambda: LAWS[law](p), reference, duration, saturate=saturate)
    assert_equal_runs(fast, slow)
    assert np.isfinite(fast.z).all()  # a meaningful comparison, not NaN against NaN


TANH_OPTIONS = {
    "every step": {},
    "kicked down, recorded every 10 ms": {"x0": (-3.0, 4.0), "record_step": 0.01},
    "kicked up": {"x0": (2.0, -6.0)},
    "online metrics": {"metrics": True},
    "falls out of the band": {"plant_mass": 20.0, "divergence_bound": 1.5},
    "overflows": {"plant_mass": 1e-5, "divergence_bound": math.inf},
}


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("scenario", sorted(SCENARIOS))
@pytest.mark.parametrize("boundary_layer", [0.01, 0.05, 1.0])
@pytest.mark.parametrize("case", sorted(TANH_OPTIONS))
def test_unsaturated_tanh_smc_runs_equal_the_python_engine(preset, scenario, boundary_layer, case):
    # The SMC with tanh sampled every plant step without thrust limits (the paper's runs) has
    # a kernel of its own (hover._smc_tanh_range): the acceleration from the law's terms
    # with one division, rounded otherwise than U1/m. 2/φ = 200 amplifies that the most.
    p = QuadParams.preset(preset)
    reference, duration = SCENARIOS[scenario]
    options = dict(TANH_OPTIONS[case])
    if "plant_mass" in options:
        options["plant"] = HoverPlant(p, mass=options.pop("plant_mass") * p.m)
    laws = [SMC(p, switching="tanh", boundary_layer=boundary_layer) for _ in range(2)]
    fast = simulate(laws[0], reference, duration, jit=True, **options)
    slow = simulate(laws[1], reference, duration, jit=False, **options)
    assert fast.engine == "compiled" and slow.engine == "python"
    assert_equal_runs(fast, slow)
    assert laws[0].signals()["s"] == pytest.approx(laws[1].signals()["s"], rel=1e-12, abs=1e-12)
    if case == "online metrics":
        # to 1e-12 absolute as well, as the states: the SMC tracks the sine to ~1e-8 m, and
        # an IAE of 2e-7 m·s is then only good to the states' last bits relatively
        for key in fast.metrics:
            np.testing.assert_allclose(fast.metrics[key], slow.metrics[key], rtol=1e-12, atol=1e-12)
    if case in ("falls out of the band", "overflows"):
        assert fast.diverged and 0.0 < fast.divergence_time < duration
    else:
        assert not fast.diverged and np.isfinite(fast.z).all()
    if case.startswith("kicked") and boundary_layer < 1.0:
        # the law's branches: saturated (|2s/φ| > 40; below for a kick down, above for a kick
        # up) and the layer
        ratio = 2.0 * slow.signals["s"] / boundary_layer
        assert (ratio.min() < -40.0) if "down" in case else (ratio.max() > 40.0)
        assert np.any(np.abs(ratio) < 40.0)


@pytest.mark.parametrize("law", sorted(LAWS))
def test_batches_of_off_nominal_vehicles_equal_the_python_engine(law):
    p = QuadParams.preset("os4")
    rng = np.random.default_rng(7)
    n = 21  # more than one block of runs advanced side by side, and a partial block
    mass = p.m * rng.uniform(0.7, 1.3, n)
    x0 = np.column_stack([rng.uniform(-1.0, 1.0, n), rng.uniform(-1.0, 1.0, n)])
    x0[4, 1] = 5000.0  # this run leaves the 100 m bound within the first samples
    reference, duration = SCENARIOS["trapezoid"]
    fast, slow = both(
        lambda: LAWS[law](p),
        reference,
        4.0,
        plant=HoverPlant(p, mass=mass),
        x0=x0,
        record_step=0.01,
        saturate=True,
    )
    assert_equal_runs(fast, slow)
    assert fast.diverged[4] and fast.diverged.sum() == 1
    assert np.isnan(fast.state[4, -1]).all() and np.isfinite(fast.state[5]).all()


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("scenario", sorted(SCENARIOS))
def test_batches_on_every_preset_and_scenario_equal_the_python_engine(preset, scenario):
    p = QuadParams.preset(preset)
    reference, _ = SCENARIOS[scenario]
    mass = p.m * np.array([0.8, 1.0, 1.2])
    for law in ("pid", "smc-sgn", "smc-tanh"):
        fast, slow = both(lambda law=law: LAWS[law](p), reference, 2.0,
                          plant=HoverPlant(p, mass=mass), batch_size=3, record_step=0.005,
                          saturate=law != "pid")  # fmt: skip
        assert_equal_runs(fast, slow)


def test_many_runs_use_threads_and_give_the_same_numbers(monkeypatch):
    # Past the threading threshold the runs are shared among threads: same numbers.
    monkeypatch.setattr(compiled, "_PARALLEL_RUNS", 512)
    monkeypatch.setattr(compiled, "_PARALLEL_WORK", 500_000)
    p = QuadParams.preset("os4")
    n = 600
    mass = p.m * np.linspace(0.7, 1.3, n)
    plant = HoverPlant(p, mass=mass)
    batch = simulate(PID(p), Step(final=-1.0), 1.0, plant=plant, batch_size=n, record_step=0.1)
    for i in (0, 299, 599):
        one = simulate(PID(p), Step(final=-1.0), 1.0, plant=HoverPlant(p, mass=mass[i]),
                       record_step=0.1, jit=False)  # fmt: skip
        assert_equal_runs(batch.run(i), one)


@settings(deadline=None, max_examples=10)
@given(
    law=st.sampled_from(sorted(LAWS)),
    scenario=st.sampled_from(sorted(SCENARIOS)),
    masses=st.lists(st.floats(0.4, 1.0), min_size=1, max_size=5),
    z0=st.floats(-2.0, 2.0),
    jit=st.booleans(),
    saturate=st.booleans(),
)
def test_batch_equals_single_runs_on_both_paths(law, scenario, masses, z0, jit, saturate):
    p = QuadParams.preset("os4")
    reference, _ = SCENARIOS[scenario]
    options = {"record_step": 0.05, "saturate": saturate, "jit": jit, "x0": [z0, 0.0]}
    mass = np.array(masses)
    batch = simulate(LAWS[law](p), reference, 1.5, plant=HoverPlant(p, mass=mass),
                     batch_size=mass.size, **options)  # fmt: skip
    for i, m in enumerate(masses):
        single = simulate(LAWS[law](p), reference, 1.5, plant=HoverPlant(p, mass=m), **options)
        assert single.engine == batch.engine == ("compiled" if jit else "python")
        # sgn switching is discontinuous, yet the operations are the same: exact equality.
        assert_equal_runs(batch.run(i), single, tol=1e-12)


def test_the_law_state_after_a_run_is_the_python_engine_s():
    p = QuadParams.preset("os4")
    fast, slow = PID(p, derivative_filter=0.01), PID(p, derivative_filter=0.01)
    simulate(fast, Step(final=-1.0), 1.0, jit=True)
    simulate(slow, Step(final=-1.0), 1.0, jit=False)
    assert fast.signals() == pytest.approx(slow.signals(), rel=1e-12)
    assert fast._filtered_derivative == pytest.approx(slow._filtered_derivative, rel=1e-12)
    smc_fast, smc_slow = SMC(p), SMC(p)
    simulate(smc_fast, Step(final=-1.0), 1.0, jit=True)
    simulate(smc_slow, Step(final=-1.0), 1.0, jit=False)
    assert smc_fast.signals()["s"] == smc_slow.signals()["s"]


class ShiftedPID(PID):
    """A subclass may change the law: the kernels must not assume they know it."""

    def altitude_thrust(self, t, z, z_dot, phi, theta, z_d, z_d_dot, z_d_ddot):
        return super().altitude_thrust(t, z, z_dot, phi, theta, z_d, z_d_dot, z_d_ddot) + 0.1


def test_what_the_kernels_do_not_cover_runs_on_the_python_engine():
    p = QuadParams.preset("os4")
    assert simulate(ShiftedPID(p), Step(final=-1.0), 0.5).engine == "python"
    # the 6-DOF plant has its own kernels (tests/test_compiled_full.py); a subclassed law not
    full = simulate(ShiftedPID(p), Step(final=-1.0), 0.5, plant=FullPlant(p), x0=np.zeros(12))
    assert full.engine == "python"
    assert simulate(PID(p), Step(final=-1.0), 0.5).engine == "compiled"


def test_environment_switch(monkeypatch):
    p = QuadParams.preset("os4")
    monkeypatch.setenv("QUADANALYSIS_JIT", "0")
    assert simulate(PID(p), Step(final=-1.0), 0.1).engine == "python"
    assert simulate(PID(p), Step(final=-1.0), 0.1, jit=True).engine == "compiled"
    monkeypatch.setenv("QUADANALYSIS_JIT", "1")
    assert simulate(PID(p), Step(final=-1.0), 0.1).engine == "compiled"
    assert simulate(PID(p), Step(final=-1.0), 0.1, jit=False).engine == "python"
    monkeypatch.setenv("QUADANALYSIS_JIT", "maybe")
    with pytest.raises(ValueError, match="QUADANALYSIS_JIT='maybe'"):
        simulate(PID(p), Step(final=-1.0), 0.1)
    with pytest.raises(SimulationError, match="jit='yes'"):
        simulate(PID(p), Step(final=-1.0), 0.1, jit="yes")


def test_batch_progress_is_reported_the_same_on_both_paths():
    p = QuadParams.preset("os4")
    seen = {True: [], False: []}
    for jit in (True, False):
        simulate(PID(p), Step(final=-1.0), 1.0, batch_size=2, jit=jit, progress=seen[jit].append)
    assert seen[True] == seen[False] and seen[True][-1] == 1.0


def test_compile_time_is_reported():
    compiled.warm_up()
    assert compiled.compile_seconds() is not None and compiled.compile_seconds() >= 0.0


# The MPC's law (and any law the kernels do not know) on the hover plant: the law in Python at
# its samples, the plant stepped by the kernel in between.


@pytest.mark.parametrize(
    "options",
    [
        {},
        {"saturate": True, "record_step": 0.01},
        {"x0": np.array([[0.0, 0.0], [0.0, 0.5], [0.0, 3000.0]]), "record_step": 0.002},
        {"batch_size": 4, "record_runs": [1, 2], "metrics": True, "saturate": True},
    ],
)
def test_mpc_runs_with_a_compiled_plant_equal_the_python_engine(options):
    from quadanalysis.controllers.mpc import MPC

    p = QuadParams.preset("os4")
    reference = Trapezoid(target=-5.0, rate=1.0, t_start=0.5, hold=1.0)
    fast, slow = both(lambda: MPC(p), reference, 6.0, **options)
    assert_equal_runs(fast, slow, tol=0.0)
    np.testing.assert_array_equal(fast.solver_failures, slow.solver_failures)
    if "x0" in options:  # a run diverging between two controller samples
        assert fast.diverged.tolist() == [False, False, True]
        assert 0.0 < fast.divergence_time[2] < 0.05
    if options.get("metrics"):
        for key in fast.metrics:
            np.testing.assert_allclose(fast.metrics[key], slow.metrics[key], rtol=1e-12)


def test_a_slow_python_law_runs_with_a_compiled_plant():
    p = QuadParams.preset("os4")
    make = lambda: ShiftedPID(p, dt=0.02)  # noqa: E731 - a subclass: the law stays in Python
    fast, slow = both(make, SCENARIOS["sine"][0], 3.0, saturate=True)
    assert_equal_runs(fast, slow, tol=0.0)
    progress = {True: [], False: []}
    for jit in (True, False):
        simulate(make(), Step(final=-1.0), 1.0, batch_size=2, jit=jit,
                 progress=progress[jit].append)  # fmt: skip
    assert progress[True] == progress[False]


def test_the_kernels_tanh_is_libm_s_to_1e_15():
    # The SMC's boundary layer uses the kernels' own tanh (exp-based, half libm's latency);
    # what the law sees is Ka·tanh, so the absolute error is what counts.
    from quadanalysis.compiled.hover import _tanh

    grid = np.concatenate(
        [
            np.linspace(-30.0, 30.0, 120_001),
            np.geomspace(1e-300, 1e-3, 2_000),
            -np.geomspace(1e-300, 1e-3, 2_000),
            [0.0, -0.0, 19.999999, 20.0, 20.000001, -20.0, 700.0, -800.0],
        ]
    )
    ours = np.array([_tanh(float(x)) for x in grid])
    assert np.max(np.abs(ours - np.tanh(grid))) <= 1e-15
    assert np.all(np.abs(ours) <= 1.0)
    assert math.isnan(_tanh(math.nan))
    assert _tanh(math.inf) == 1.0 and _tanh(-math.inf) == -1.0


def test_a_held_result_is_never_written_over_by_the_next_run():
    first = simulate(PID(P0), Step(final=-1.0), 2.0, jit=True)
    kept = first.state.copy(), first.u.copy(), first.u1_commanded.copy()
    z_view = first.z  # a view alone must keep the block from being reused
    del first
    second = simulate(PID(P0, Kp=2.0), Step(final=-3.0), 2.0, jit=True)
    assert not np.shares_memory(second.state, z_view)
    np.testing.assert_array_equal(z_view, kept[0][:, 0])
    assert not np.array_equal(second.z, z_view)


def test_a_dropped_result_s_records_are_reused_for_the_next_run(monkeypatch):
    # a fresh block's pages are faulted in as the kernel writes them (as slow as the run)
    monkeypatch.setattr(compiled, "_RECORD_POOL", compiled._RecordPool())
    address = simulate(PID(P0), Step(final=-1.0), 2.0, jit=True).state.ctypes.data
    again = simulate(SMC(P0), Step(final=-2.0), 2.0, jit=True)
    assert again.state.ctypes.data == address
    reference = simulate(SMC(P0), Step(final=-2.0), 2.0, jit=False)
    assert_equal_runs(again, reference)


def test_runs_in_threads_get_their_own_records():
    from concurrent.futures import ThreadPoolExecutor

    gains = [1.0 + 0.5 * i for i in range(8)]

    def run(kp):
        return simulate(PID(P0, Kp=kp), Step(final=-1.0), 2.0, jit=True)

    with ThreadPoolExecutor(4) as pool:
        results = list(pool.map(run, gains))
    for kp, result in zip(gains, results, strict=True):
        assert_equal_runs(result, simulate(PID(P0, Kp=kp), Step(final=-1.0), 2.0, jit=False))


def test_the_kernels_tanh_of_a_ratio_is_libm_s_to_1e_15():
    from quadanalysis.compiled.hover import _tanh_of_ratio

    rng = np.random.default_rng(7)
    for phi in (1e-3, 0.05, 0.1, 1.0, 7.0):
        s = np.concatenate([rng.normal(0.0, 3.0 * phi, 20_000), [0.0, 40.0 * phi, -45.0 * phi]])
        ours = np.array([_tanh_of_ratio(float(v), 2.0 / phi) for v in s])
        assert np.max(np.abs(ours - np.tanh(s / phi))) <= 1e-15
    assert math.isnan(_tanh_of_ratio(math.nan, 20.0))


SINGLE_CASES = {
    "every step": {},
    "limits, recorded every 5 ms, from a kick": {
        "saturate": True,
        "record_step": 0.005,
        "x0": (0.5, -2.0),
    },
    "diverges": {"x0": (0.0, 5000.0)},
    "diverges at the start": {"x0": (150.0, 0.0)},
    "overflows": {"plant_mass": 1e-5, "divergence_bound": math.inf},
}


def _bits(value):
    return np.asarray(value, dtype=float).view(np.int64)


@pytest.mark.parametrize("case", sorted(SINGLE_CASES))
@pytest.mark.parametrize("law", sorted(LAWS))
def test_the_single_run_entry_equals_the_general_kernel_bit_for_bit(law, case, monkeypatch):
    # simulate() runs one run through compiled.run_hover_single (hover.hover_single: three
    # array arguments); routed instead through run_hover (hover_runs, 34 arguments), every
    # number of the result and the law state left behind must be the same bits.
    p = QuadParams.preset("os4")
    options = dict(SINGLE_CASES[case])
    if "plant_mass" in options:
        options["plant"] = HoverPlant(p, mass=options.pop("plant_mass") * p.m)
    reference, duration = SCENARIOS["trapezoid"]
    calls = []
    entry = compiled.run_hover_single

    def counted(*args):
        calls.append(args)
        return entry(*args)

    monkeypatch.setattr(compiled, "run_hover_single", counted)
    fast = simulate(LAWS[law](p), reference, 2.0, jit=True, **options)
    assert fast.engine == "compiled" and len(calls) == 1
    (controller, plant, x0, n_steps, plant_step, ctrl_ratio, rec_ratio, record_step,
     references, limits, bound) = calls[0]  # fmt: skip
    general_law = LAWS[law](p)
    general_law.reset()
    general = compiled.run_hover(
        spec=compiled.law_spec(general_law, plant), controller=general_law, plant=plant,
        x0=x0, batch_size=None, n_steps=n_steps, plant_step=plant_step, ctrl_ratio=ctrl_ratio,
        rec_ratio=rec_ratio, record_step=record_step, references=references, limits=limits,
        bound=bound, progress=None, record_rows=None, metric_setup=None,
    )  # fmt: skip
    for name in ("state", "u", "u1_commanded"):
        np.testing.assert_array_equal(_bits(getattr(fast, name)), _bits(general[name]))
    assert set(fast.signals) == set(general["signals"])
    for key, values in general["signals"].items():
        np.testing.assert_array_equal(_bits(fast.signals[key]), _bits(values))
    for name in ("diverged", "divergence_time", "peak_thrust", "control_total_variation",
                 "time_at_limit"):  # fmt: skip
        assert type(getattr(fast, name)) is type(general[name])
        assert _bits(getattr(fast, name)) == _bits(general[name])
    for attribute in ("_integral", "_filtered_derivative", "_s"):
        mine, theirs = getattr(controller, attribute, None), getattr(general_law, attribute, None)
        assert type(mine) is type(theirs)
        if mine is not None:
            assert _bits(mine) == _bits(theirs)
    if case.startswith("diverges"):
        assert fast.diverged


def test_the_single_run_setup_fills_every_slot_the_kernel_reads():
    # hover_single reads its scalars by slot index, unchecked (numba does not bound-check):
    # the array run_hover_single builds must be exactly N_SINGLE_SLOTS long, every law's
    # parameters padded to N_LAW_PARAMETERS.
    from quadanalysis.compiled import hover

    assert hover.H_X == hover.H_PAR + hover.N_LAW_PARAMETERS
    assert hover.H_X + len(compiled._OUTPUT_SLOTS) == hover.N_SINGLE_SLOTS
    p = QuadParams()
    for make in LAWS.values():
        assert compiled.law_spec(make(p), HoverPlant(p))[1].shape == (hover.N_LAW_PARAMETERS,)
    seen = []
    kernel = hover.hover_single
    try:
        hover.hover_single = lambda setup, refs, block: seen.append(setup.size)
        compiled.run_hover_single(PID(p), HoverPlant(p), np.zeros(2), 4, 1e-3, 1, 1, 1e-3,
                                  np.zeros((5, 3)), None, 100.0)  # fmt: skip
    finally:
        hover.hover_single = kernel
    assert seen == [hover.N_SINGLE_SLOTS]


def test_available_needs_no_module_search_once_the_kernels_are_loaded(monkeypatch):
    import importlib.util

    compiled.warm_up()

    def no_search(name, *args):
        raise AssertionError(f"find_spec({name!r}) called")

    monkeypatch.setattr(importlib.util, "find_spec", no_search)
    assert compiled.available() and compiled.enabled(True)
    monkeypatch.setattr(compiled, "_module", None)  # before the kernels load: it searches
    with pytest.raises(AssertionError, match="find_spec"):
        compiled.available()
