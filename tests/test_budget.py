"""Resource estimates (quadanalysis.budget): defaults fit, sizes scale, limits are read,
the estimate is near what a run really holds."""

from __future__ import annotations

import math
import tracemalloc

import pytest

from quadanalysis import budget
from quadanalysis.budget import (
    BudgetError,
    Estimate,
    Limits,
    Part,
    check,
    estimate_command,
    format_bytes,
    guard_simulation,
    limits_from,
    parse_size,
)
from quadanalysis.settings import ConfigError, load_settings, parse_settings
from quadanalysis.study import RUN_SCENARIOS

DEFAULTS = load_settings(None)


@pytest.mark.parametrize(
    ("command", "options"),
    [
        ("simulate", {"controller": "pid"}),
        ("simulate", {"controller": "mpc", "scenario": "trapezoid", "csv": True}),
        ("simulate", {"controller": "open-loop"}),
        ("report", {}),
        ("stability", {}),
        ("robustness", {}),
    ],
)
def test_every_default_command_is_far_below_the_default_budget(command, options):
    estimate = estimate_command(command, DEFAULTS, **options)
    assert estimate.memory < budget.DEFAULT_MEMORY_BUDGET / 4
    assert estimate.work < budget.DEFAULT_WORK_BUDGET / 50
    check(estimate, Limits())


def test_the_report_estimate_is_of_the_order_measured():
    # measured: about 260 MB peak and about 5e7 plant steps of work (README)
    estimate = estimate_command("report", DEFAULTS)
    assert 150e6 < estimate.memory < 2e9
    assert 5e6 < estimate.work < 5e8


def test_the_report_estimate_covers_the_study_scenarios():
    # budget must not import the study (python-control); it spells RUN_SCENARIOS itself
    labels = {p.label for p in estimate_command("report", DEFAULTS).parts}
    for name in RUN_SCENARIOS:
        assert any(name in label for label in labels), name


def test_estimates_scale_with_duration_plant_step_and_samples():
    base = estimate_command("simulate", DEFAULTS, controller="pid", duration=10.0)
    longer = estimate_command("simulate", DEFAULTS, controller="pid", duration=100.0)
    assert longer.memory == pytest.approx(10 * base.memory, rel=1e-3)
    finer = estimate_command(
        "simulate", parse_settings("[simulation]\nplant_step = 1e-4\n[pid]\ndt = 1e-4\n"),
        controller="pid", duration=10.0,
    )  # fmt: skip
    assert finer.memory == pytest.approx(10 * base.memory, rel=1e-3)
    few = estimate_command("robustness", DEFAULTS, samples=100)
    many = estimate_command("robustness", DEFAULTS, samples=10_000)
    assert many.work > 20 * few.work
    # the draws run in chunks of at most 2000: one chunk's traces, then per-draw metrics only
    runs = {p.label: p for p in many.parts}["the Monte-Carlo runs"]
    assert runs.memory == pytest.approx(
        20 * {p.label: p for p in few.parts}["the Monte-Carlo runs"].memory, rel=1e-9
    )
    huge = estimate_command("robustness", DEFAULTS, samples=10_000_000)
    assert {p.label: p for p in huge.parts}["the Monte-Carlo runs"].memory == runs.memory
    assert {p.label: p for p in huge.parts}["the per-draw metrics"].memory < 3e9


def test_a_single_run_estimate_is_near_its_real_peak(monkeypatch):
    import quadanalysis.simulate as engine
    from quadanalysis.runs import Runner

    # the Python engine's records are the larger (and tracemalloc sees them; the compiled
    # kernels allocate outside its view): the estimate is made for them, on its generic loop
    # (the laws the kernels cover take leaner float loops, a quarter of this at most)
    monkeypatch.setenv("QUADANALYSIS_JIT", "0")
    monkeypatch.setattr(engine, "_FLOAT_LOOP", False)
    runner = Runner(DEFAULTS)
    estimate = estimate_command("simulate", DEFAULTS, controller="pid", duration=10.0)
    tracemalloc.start()
    try:
        runner.run("pid", "step", duration=10.0)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    # an over-estimate, but not by more than a small factor
    assert peak < estimate.memory < 4 * peak


def test_a_batch_estimate_is_near_its_real_size(monkeypatch):
    from quadanalysis.runs import Runner

    monkeypatch.setenv("QUADANALYSIS_JIT", "0")
    runner = Runner(DEFAULTS)
    part = budget.batch_part("batch", 200, 2.0, 1e-3, 0.01, 1.0, [])
    tracemalloc.start()
    try:
        runner.run("pid", "step", duration=2.0, batch_size=200, record_step=0.01)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert 0.5 * peak < part.memory < 5 * peak


def test_the_message_names_the_driving_field_value_and_bound():
    settings = parse_settings("[robustness]\nsweep_points = 100000000\n")
    with pytest.raises(BudgetError) as caught:
        check(estimate_command("robustness", settings), Limits())
    message = str(caught.value)
    assert "[robustness] sweep_points=100000000" in message
    assert "over the memory budget of 8 GiB (the default)" in message
    assert "QUADANALYSIS_MEMORY_BUDGET" in message and "[limits] memory" in message


def test_work_over_the_budget_is_refused_with_its_own_line():
    estimate = Estimate("robustness", [Part("the Monte-Carlo runs", 1.0, 1e12,
                                            [("--samples", 10, "")])])  # fmt: skip
    with pytest.raises(BudgetError, match=r"--samples=10: the Monte-Carlo runs .* plant steps "
                       r"of work .* work budget of 1e\+10"):  # fmt: skip
        check(estimate, Limits())
    check(estimate, Limits(work=1e13))


def test_an_address_space_limit_lowers_the_memory_bound(monkeypatch):
    monkeypatch.setattr(budget, "available_memory", lambda: (5e8, "what the test leaves"))
    estimate = Estimate("x", [Part("it", 1e9, 1.0)])
    with pytest.raises(BudgetError, match="500 MB .what the test leaves.; lower the sizes, "
                       "or give the process more memory"):  # fmt: skip
        check(estimate, Limits(memory=10**12))


def test_available_memory_reads_the_address_space_limit():
    import resource

    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    room, why = budget.available_memory()
    if soft == resource.RLIM_INFINITY:
        assert room == math.inf or "cgroup" in why
    else:
        assert room < soft


@pytest.mark.parametrize(
    ("text", "expected"),
    [("8 GiB", 8 * 1024**3), ("16GB", 16e9), ("512 MiB", 512 * 1024**2), (2e9, 2e9),
     ("1e9", 1e9), ("3 tb", 3e12)],
)  # fmt: skip
def test_sizes_are_parsed(text, expected):
    assert parse_size(text, "x") == int(expected)


@pytest.mark.parametrize("text", ["lots", "8 GiBs", -1, True, "0", "1 kB", [], "nan GB"])
def test_bad_sizes_are_refused_naming_where(text):
    with pytest.raises(ConfigError, match=r"^here=.* is invalid: must be a size"):
        parse_size(text, "here")


def test_environment_overrides_the_config():
    limits = limits_from({"memory": "2 GiB", "work": 1e9},
                         {"QUADANALYSIS_MEMORY_BUDGET": "4 GiB"})  # fmt: skip
    assert limits.memory == 4 * 1024**3 and limits.memory_source == "QUADANALYSIS_MEMORY_BUDGET"
    assert limits.work == 1e9 and limits.work_source == "[limits] work"
    assert limits_from(None, {}) == Limits()
    settings = parse_settings('[limits]\nmemory = "32 GiB"\nwork = 1e11\n')
    assert (
        settings.limits.memory == 32 * 1024**3
        or "QUADANALYSIS_MEMORY_BUDGET" in __import__("os").environ
    )


def test_mpc_horizons_are_refused_before_they_are_allocated(monkeypatch):
    import quadanalysis.controllers.mpc as mpc_module

    def never(*args, **kwargs):  # pragma: no cover - must not be reached
        raise AssertionError("the MPC was built")

    monkeypatch.setattr(mpc_module, "mpc_matrices", never)
    with pytest.raises(ConfigError, match=r"\[mpc\] Np=10000000, Nc=10000 is invalid: the MPC's"):
        parse_settings("[mpc]\nNp = 10000000\nNc = 10000\n")


def test_the_engine_guard_refuses_what_cannot_fit_anywhere():
    with pytest.raises(BudgetError, match="duration=1e12, plant_step=0.001 and record_step"):
        guard_simulation(10**15, 1, None, 2, ("duration=1e12", "plant_step=0.001",
                                              "record_step=0.001"))  # fmt: skip
    guard_simulation(20_000, 1, None, 2, ("a", "b", "c"))  # a default run passes


def test_the_engine_refuses_through_the_library_too():
    from quadanalysis.controllers.pid import PID
    from quadanalysis.references import Step
    from quadanalysis.simulate import simulate

    with pytest.raises(ValueError, match=r"duration=1000000000000.0, plant_step=0.001"):
        simulate(PID(DEFAULTS.vehicle), Step(final=-1.0), 1e12)


@pytest.mark.parametrize(
    ("value", "text"),
    [(8 * 1024**3, "8 GiB"), (2.5e9, "2.5 GB"), (999, "999 B"), (1.2e15, "1.2 PB"),
     (2048 * 1024**3, "2.2 TB")],
)  # fmt: skip
def test_bytes_are_formatted(value, text):
    assert format_bytes(value) == text
