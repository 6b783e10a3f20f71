"""Robustness campaigns (issue 7): plants, wrappers, campaigns, sweeps, coupled runs."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from quadanalysis.config import ConfigError, load_config, parse_config
from quadanalysis.references import Step
from quadanalysis.robustness import format_campaign, robustness_settings, run_campaign
from quadanalysis.robustness.campaign import (
    BatchJob,
    draw_uncertainties,
    monte_carlo,
    nominal_draws,
    run_metrics,
    settings_with,
    simulate_draws,
    simulate_jobs,
)
from quadanalysis.robustness.coupled import coupled_batch, coupled_cases, coupled_run
from quadanalysis.robustness.plants import UncertainHoverPlant, gust_force
from quadanalysis.robustness.sweeps import (
    _first_failure,
    pid_discrete_spectral_radius,
    pid_lag_bound,
    pid_lag_bound_roots,
    pid_mass_bound,
    pid_stability_sweeps,
    sweep_jobs,
)
from quadanalysis.robustness.wrappers import DelayedOutput, NoisyMeasurement
from quadanalysis.scenarios import result_metrics, run_scenario
from quadanalysis.simulate import HoverPlant, dumps_strict, rk4_step, simulate

CONFIG = load_config(None)
SETTINGS = robustness_settings(CONFIG)
KEYS = ("settling_time", "overshoot_pct", "rmse", "peak_thrust", "time_at_limit",
        "control_total_variation")  # fmt: skip


# ----------------------------------------------------------------------------- settings


def test_unknown_key_is_named_with_the_allowed_ones() -> None:
    with pytest.raises(ValueError, match=r"config key \[robustness\] foo is unknown \(allowed: "):
        load_config_text("[robustness]\nfoo = 1\n")


@pytest.mark.parametrize(
    "line, key",
    [
        ("mass_range = [0.3, -0.3]", "mass_range"),
        ("mass_range = [-1.5, 0.3]", "mass_range"),
        ("samples = 0", "samples"),
        ("samples = 2.5", "samples"),
        ("saturate = 1", "saturate"),
        ("settle_band = 1.5", "settle_band"),
        ("motor_lag = [-0.1, 0.1]", "motor_lag"),
        ("effects = ['mass', 'wind']", "effects"),
        ("noise_z = -1.0", "noise_z"),
    ],
)
def test_bad_values_name_the_key(line: str, key: str) -> None:
    with pytest.raises(ConfigError, match=rf"\[robustness\] {key}="):
        load_config_text(f"[robustness]\n{line}\n")


def load_config_text(text: str):
    return robustness_settings(parse_config(text))


def test_switching_an_effect_off_keeps_the_other_draws() -> None:
    everything = draw_uncertainties(SETTINGS, 50)
    mass_only = draw_uncertainties(settings_with(SETTINGS, effects=("mass",)), 50)
    np.testing.assert_array_equal(everything.mass_factor, mass_only.mass_factor)
    assert np.all(mass_only.thrust_factor == 1.0) and np.all(mass_only.force == 0.0)
    assert np.all(mass_only.motor_lag == 0.0) and np.all(mass_only.noise_scale == 0.0)
    low, high = SETTINGS.mass_range
    assert np.all((everything.mass_factor >= 1 + low) & (everything.mass_factor <= 1 + high))


# ----------------------------------------------------------------------------- plants


def test_lag_step_is_the_exact_solution() -> None:
    """One closed-form step equals a fine RK4 integration of Ṫ = (U − T)/τ, z̈ = g − kT/m' + F/m'."""
    params = CONFIG.vehicle
    plant = UncertainHoverPlant(params, mass=0.8, thrust_factor=1.1, force=0.3,
                                gust_amplitude=1.5, gust_start=0.0, gust_period=0.5,
                                motor_lag=0.03)  # fmt: skip
    x0 = (0.1, -0.2, 5.0)
    u = (9.0, 0.0, 0.0, 0.0)
    h = 0.004
    exact = plant.step(0.1, x0, u, h)
    fine = x0
    n = 400
    for i in range(n):
        fine = rk4_step(lambda t, x: plant.derivative(t, x, u), 0.1 + i * h / n, fine, h / n)
    np.testing.assert_allclose(exact, fine, rtol=0, atol=1e-11)


def test_a_lag_far_below_the_step_is_the_unlagged_limit_without_warnings() -> None:
    """τ so small that h/τ overflows: the motor follows its command at once (e = 0, the lag
    integrals 0), quietly, as for τ = 0."""
    import warnings

    params = CONFIG.vehicle
    x0, u, h = (0.1, -0.2, 5.0), (9.0, 0.0, 0.0, 0.0), 0.004
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        tiny = UncertainHoverPlant(params, mass=0.8, motor_lag=5e-324).step(0.1, x0, u, h)
        small = UncertainHoverPlant(params, mass=0.8, motor_lag=1e-300).step(0.1, x0, u, h)
    np.testing.assert_array_equal(tiny, small)
    assert tiny[2] == u[0]  # the thrust state is the command


def test_gust_shape() -> None:
    assert gust_force(5.5, 2.0, 5.0, 1.0) == pytest.approx(2.0)
    assert gust_force(4.9, 2.0, 5.0, 1.0) == 0.0 and gust_force(6.1, 2.0, 5.0, 1.0) == 0.0
    assert gust_force(5.25, 2.0, 5.0, 1.0) == pytest.approx(1.0)


def test_nominal_uncertain_plant_is_the_hover_plant_bit_for_bit() -> None:
    params = CONFIG.vehicle
    a = UncertainHoverPlant(params, mass=np.full(3, params.m))
    b = HoverPlant(params, mass=np.full(3, params.m))
    x = (np.array([0.1, 0.2, 0.3]), np.array([0.0, -1.0, 2.0]))
    u = (np.array([1.0, 6.0, 12.0]), 0.0, 0.0, 0.0)
    for left, right in zip(a.step(0.0, x, u, 1e-3), b.step(0.0, x, u, 1e-3), strict=True):
        np.testing.assert_array_equal(left, right)


# ----------------------------------------------------------------------------- campaigns


@pytest.mark.parametrize("controller", ["pid", "mpc", "smc"])
def test_zero_uncertainty_campaign_reproduces_the_nominal_run(controller: str) -> None:
    settings = settings_with(SETTINGS, effects=("saturation",))
    metrics = run_metrics(simulate_draws(CONFIG, controller, nominal_draws(2), settings), settings)
    nominal = result_metrics(
        run_scenario("step", controller, CONFIG, saturate=True, record_step=0.01)
    )
    for key in KEYS:
        assert metrics[key] == pytest.approx([nominal[key]] * 2, rel=1e-12, abs=1e-12), key
    assert metrics["success"].all()


def test_zero_uncertainty_monte_carlo_statistics_are_the_nominal_metrics() -> None:
    settings = settings_with(SETTINGS, effects=())
    stats = monte_carlo(CONFIG, settings, 3, controllers=("pid",))["summary"]["pid"]
    nominal = result_metrics(run_scenario("step", "pid", CONFIG, record_step=0.01))
    for key in KEYS:
        assert stats[key]["p5"] == pytest.approx(nominal[key], rel=1e-12, abs=1e-12)
        assert stats[key]["p95"] == pytest.approx(nominal[key], rel=1e-12, abs=1e-12)
    assert stats["success_rate"] == 1.0


@pytest.mark.parametrize("controller", ["pid", "mpc"])
def test_batch_and_single_runs_agree(controller: str) -> None:
    settings = settings_with(SETTINGS, duration=3.0, gust_start=0.5)
    draws = draw_uncertainties(settings, 3, seed=11)
    batch = simulate_draws(CONFIG, controller, draws, settings)
    for i in range(3):
        single = simulate_draws(CONFIG, controller, draws.subset([i]), settings, single=True)
        np.testing.assert_allclose(single.z, batch.z[i], rtol=0, atol=1e-12)
        np.testing.assert_allclose(single.u1, batch.u1[i], rtol=0, atol=1e-9)


def test_same_seed_same_statistics_other_seed_other_draws() -> None:
    settings = settings_with(SETTINGS, duration=2.0)
    first = monte_carlo(CONFIG, settings, 4, controllers=("smc",))
    again = monte_carlo(CONFIG, settings, 4, controllers=("smc",))
    assert json.dumps(first, sort_keys=True) == json.dumps(again, sort_keys=True)
    other = draw_uncertainties(settings_with(settings, seed=settings.seed + 1), 4)
    assert not np.allclose(other.mass_factor, draw_uncertainties(settings, 4).mass_factor)


def test_thrust_stays_within_limits_when_saturating() -> None:
    settings = settings_with(SETTINGS, duration=3.0)
    draws = draw_uncertainties(settings, 5)
    high = CONFIG.vehicle.U1_max
    for controller in ("pid", "smc"):
        result = simulate_draws(CONFIG, controller, draws, settings)
        assert result.thrust_limits == (0.0, high)
        assert np.all((result.u1 >= 0.0) & (result.u1 <= high))
        thrust = result.state[..., 2]  # the lagged motor thrust stays inside too
        assert np.all((thrust >= -1e-9) & (thrust <= high + 1e-9))
        assert np.nanmax(result.u1_commanded) > high or controller == "pid"
    assert np.all(result.time_at_limit > 0)  # the SMC's sgn law rides the limits


def assert_same_runs(merged, alone) -> None:
    """Bit for bit: states, inputs and the engine's accumulations of every run."""
    for key in ("state", "u", "u1_commanded", "peak_thrust", "control_total_variation",
                "time_at_limit", "diverged"):  # fmt: skip
        np.testing.assert_array_equal(getattr(merged, key), getattr(alone, key), err_msg=key)
    np.testing.assert_array_equal(
        np.broadcast_to(merged.solver_failures, merged.diverged.shape),
        np.broadcast_to(alone.solver_failures, alone.diverged.shape),
    )


def test_merged_batches_give_the_numbers_of_separate_batches() -> None:
    """Monte-Carlo and sweep jobs of all controllers through simulate_jobs (PID and SMC stacked
    in one batch sharing noise streams, each controller's Monte-Carlo and sweep runs merged)
    equal one simulate_draws batch per job, bit for bit."""
    settings = settings_with(SETTINGS, duration=2.0, gust_start=0.5, gust_period=0.5,
                             sweep_points=3)  # fmt: skip
    draws = draw_uncertainties(settings, 4)
    jobs = [BatchJob(name, draws, settings) for name in ("pid", "mpc", "smc")]
    jobs += sweep_jobs(settings, controllers=("pid", "mpc", "smc"))
    timings: dict[str, float] = {}
    merged = simulate_jobs(CONFIG, jobs, timings=timings)
    assert set(timings) == {"pid+smc", "mpc"}  # 2 batches for 6 jobs
    for job, result in zip(jobs, merged, strict=True):
        alone = simulate_draws(CONFIG, job.name, job.draws, job.settings)
        assert result.controller == job.name and result.batch_size == len(job.draws)
        assert_same_runs(result, alone)
    # without stacking: one batch per controller, the same numbers again
    unstacked = simulate_jobs(CONFIG, jobs, stack_limit=1)
    for left, right in zip(merged, unstacked, strict=True):
        assert_same_runs(left, right)


def test_coupled_batch_is_the_single_runs() -> None:
    settings = settings_with(SETTINGS, coupled_duration=0.4, coupled_tilts_deg=(25.0,),
                             torque_start=0.1, torque_duration=0.05)  # fmt: skip
    cases = coupled_cases(settings)
    batch = coupled_batch(CONFIG, settings, ("pid", "mpc", "smc"), cases)
    for (name, case), result in batch.items():
        single = coupled_run(CONFIG, name, settings, **cases[case])
        for key in ("state", "u", "u1_commanded"):
            np.testing.assert_array_equal(getattr(result, key), getattr(single, key))
        assert result.peak_thrust == single.peak_thrust
        assert result.control_total_variation == single.control_total_variation
    assert np.max(np.abs(batch["pid", "roll torque"].state[:, 0])) > 0.0


# ----------------------------------------------------------------------------- SMC theory


def test_smc_rejects_a_disturbance_below_ka_and_not_above() -> None:
    """ṡ = −Kb s − Ka sgn(s) + δ: s → 0 for |δ| < Ka; else e → (δ ∓ Ka)/(Kb c)."""
    settings = settings_with(SETTINGS, effects=("disturbance",), duration=5.0)
    smc = CONFIG.make_controller("smc")
    m = CONFIG.vehicle.m
    deltas = np.array([0.5 * smc.Ka, -0.8 * smc.Ka, 1.5 * smc.Ka, -1.4 * smc.Ka])
    result = simulate_draws(CONFIG, "smc", nominal_draws(4, force=deltas * m), settings)
    error = result.z[:, -1] - result.z_ref[-1]
    tail = result.t >= 4.0
    mean_error = np.mean(result.z[:, tail] - result.z_ref[tail], axis=1)
    # rejected: what remains is the sampled relay's chatter, whose mean s is below one sample
    # of the switching ramp, (Ka + |δ|) dt, so |mean e| < (Ka + |δ|) dt / c
    chatter = (smc.Ka + np.abs(deltas[:2])) * smc.sample_time / smc.c
    assert np.all(np.abs(mean_error[:2]) < chatter)
    assert np.all(np.abs(mean_error[:2]) < 0.05 * np.abs(expected_offset(deltas[2:], smc)).min())
    expected = expected_offset(deltas[2:], smc)
    np.testing.assert_allclose(error[2:], expected, rtol=1e-6)
    assert np.all(np.abs(expected) > 0.1)


def expected_offset(deltas: np.ndarray, smc) -> np.ndarray:
    """Steady e for |δ| > Ka: s* = (δ − Ka sgn δ)/Kb and e = s*/c."""
    return (deltas - np.sign(deltas) * smc.Ka) / (smc.Kb * smc.c)


# ----------------------------------------------------------------------------- wrappers


def test_delay_wrapper_applies_the_output_k_samples_late() -> None:
    law = CONFIG.make_controller("pid")
    delayed = DelayedOutput(CONFIG.make_controller("pid"), 3)
    law.reset()
    delayed.reset()
    hover = CONFIG.vehicle.hover_thrust
    outputs, late = [], []
    for k in range(10):
        z = 0.1 * k
        outputs.append(law.altitude_thrust(0.0, z, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0))
        late.append(delayed.altitude_thrust(0.0, z, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0))
    assert late[:3] == [hover] * 3
    assert late[3:] == outputs[:7]


def test_noise_wrapper_is_seeded_per_run() -> None:
    class Echo(type(CONFIG.make_controller("pid"))):
        def altitude_thrust(self, t, z, z_dot, phi, theta, z_d, z_d_dot, z_d_ddot):
            return z

    noisy = NoisyMeasurement(Echo(CONFIG.vehicle), 0.5, 0.0, seed=3, run_ids=[7, 8])
    noisy.reset(2)
    batch = np.array([noisy.altitude_thrust(0.0, np.zeros(2), np.zeros(2), 0, 0, 0, 0, 0)
                      for _ in range(3000)])  # fmt: skip
    single = NoisyMeasurement(Echo(CONFIG.vehicle), 0.5, 0.0, seed=3, run_ids=[8])
    single.reset(None)
    alone = np.array([single.altitude_thrust(0.0, 0.0, 0.0, 0, 0, 0, 0, 0) for _ in range(3000)])
    np.testing.assert_array_equal(batch[:, 1], alone)
    assert np.std(batch[:, 0]) == pytest.approx(0.5, rel=0.05)
    assert not np.allclose(batch[:, 0], batch[:, 1])


# ----------------------------------------------------------------------------- sweeps


def test_first_failure_is_nearest_to_nominal_on_each_side() -> None:
    values = np.array([-0.5, -0.25, 0.0, 0.25, 0.5, 0.75])
    criteria = ["a", None, None, None, "b", "c"]
    assert _first_failure(values, criteria, -1) == {"value": -0.5, "criterion": "a"}
    assert _first_failure(values, criteria, +1) == {"value": 0.5, "criterion": "b"}
    assert _first_failure(values, [None] * 6, 0) is None


def test_pid_bounds_closed_forms() -> None:
    pid = CONFIG.make_controller("pid")
    kp, ki, kd, m = pid.Kp, pid.Ki, pid.Kd, CONFIG.vehicle.m
    bound = pid_mass_bound(kp, ki, kd)
    for mass, stable in ((0.99 * bound, True), (1.01 * bound, False)):
        roots = np.roots([mass, kd, kp, ki])
        assert (np.max(roots.real) < 0) == stable
    assert pid_lag_bound_roots(m, kp, ki, kd) == pytest.approx(pid_lag_bound(m, kp, ki, kd),
                                                               rel=1e-8)  # fmt: skip
    # the sampled loop tends to the continuous one as dt → 0
    assert pid_discrete_spectral_radius(0.99 * bound, kp, ki, kd, 1e-4) < 1.0
    assert pid_discrete_spectral_radius(1.01 * bound, kp, ki, kd, 1e-4) > 1.0


def test_pid_sweeps_first_instability_matches_the_analytic_bounds() -> None:
    bounds = pid_stability_sweeps(CONFIG)
    for key in ("mass", "motor_lag"):
        entry = bounds[key]
        assert entry["monotone"]
        assert not entry["unstable"][0] and entry["unstable"][-1]
        # the simulated onset is the first grid value past the sampled loop's exact bound ...
        assert (
            entry["discrete"] <= entry["first_unstable"] < entry["discrete"] + entry["grid_spacing"]
        )
        # ... which is within 2.5 % of the continuous bound (Kd Kp/Ki; the Routh lag bound)
        assert abs(entry["relative_error"]) <= 0.025
    pid = CONFIG.make_controller("pid")
    assert bounds["mass"]["analytic"] == pytest.approx(pid.Kd * pid.Kp / pid.Ki)


# ----------------------------------------------------------------------------- coupled


@pytest.mark.parametrize("controller, overrides", [("pid", {}), ("mpc", {})])
def test_level_6dof_run_is_the_hover_run(controller: str, overrides: dict) -> None:
    settings = settings_with(SETTINGS, saturate=True)
    full = coupled_run(CONFIG, controller, settings, reference=Step(final=-1.0),
                       run_duration=5.0)  # fmt: skip
    law = CONFIG.make_controller(controller, **overrides)
    hover = simulate(law, Step(final=-1.0), 5.0, plant=HoverPlant(CONFIG.vehicle),
                     record_step=settings.record_step, saturate=True)  # fmt: skip
    np.testing.assert_allclose(full.z, hover.z, rtol=0, atol=1e-12)
    assert np.all(full.state[:, [0, 2, 4]] == 0.0)


def test_smc_compensates_the_tilt_pid_does_not() -> None:
    settings = settings_with(SETTINGS, coupled_duration=2.0)
    loss = {}
    for name in ("pid", "smc"):
        level = coupled_run(CONFIG, name, settings)
        tilted = coupled_run(CONFIG, name, settings, phi0=math.radians(30.0))
        loss[name] = np.max(tilted.z - tilted.z_ref) - np.max(level.z - level.z_ref)
    assert loss["pid"] > 5e-3
    assert abs(loss["smc"]) < 0.1 * loss["pid"]


# ----------------------------------------------------------------------------- campaign output


def test_run_campaign_output_is_strict_json_with_the_documented_keys() -> None:
    config = parse_config(
        "[robustness]\nsamples = 3\nduration = 2.0\nsweep_points = 2\nstability_check = false\n"
        "coupled_duration = 0.2\ncoupled_tilts_deg = [20]\ntorque_disturbance = 0.0\n"
        "gust_start = 0.5\n"
    )
    messages: list[str] = []
    campaign = run_campaign(config, progress=messages.append)
    text = dumps_strict(campaign)
    data = json.loads(text)
    assert data["samples"] == 3
    for name in ("pid", "mpc", "smc"):
        assert 0.0 <= data["summary"][name]["success_rate"] <= 1.0
        assert set(data["summary"][name]["settling_time"]) >= {"median", "p5", "p95"}
        assert "first_failure" in data["sweeps"]["disturbance"][name]
        assert "altitude_loss" in data["coupled"][name]["tilt 20 deg"]
    assert isinstance(data["verdict"]["smc_most_robust"], bool)
    # the chunks announce every controller they run, then a bar over the chunks to 100 %
    assert any(m.startswith("campaign ") and "smc" in m.split(":")[0] for m in messages)
    assert [m for m in messages if m.endswith("%")][-1].endswith("100 %")
    assert data["failures"] == [] and data["completed_samples"] == 3
    table = format_campaign(campaign)
    assert "Verdict: SMC is the most robust" in table and "success_rate" in table


def test_campaign_progress_shows_bars():
    from quadanalysis.robustness.campaign import progress_bar

    assert progress_bar(0.0) == "[" + "-" * 24 + "]   0 %"
    assert progress_bar(0.5) == "[" + "#" * 12 + "-" * 12 + "]  50 %"
    assert progress_bar(1.0).endswith("] 100 %")
    messages = []
    run_campaign(
        parse_config("[robustness]\nsweep_points = 2\ncoupled_tilts_deg = [10.0]\n"),
        samples=3,
        progress=messages.append,
        sweeps=False,
        coupled=False,
    )
    bars = [m for m in messages if m.endswith("%")]
    assert bars and bars[-1].endswith("100 %")


def test_campaign_parts_merge_into_the_whole_campaign() -> None:
    """The report runs the campaign's two parts side by side; merged they are the campaign."""
    from quadanalysis.config import parse_config
    from quadanalysis.robustness.summary import (
        CAMPAIGN_PARTS,
        campaign_part,
        merge_campaign_parts,
        robustness_summary,
    )
    from quadanalysis.simulate import dumps_strict

    config = parse_config(
        "[robustness]\nreport_samples = 6\nsweep_points = 3\ncoupled_tilts_deg = [10.0]\n"
        "coupled_duration = 1.0\n"
    )
    whole = robustness_summary(config)
    merged = merge_campaign_parts({part: campaign_part(config, part) for part in CAMPAIGN_PARTS})
    whole.pop("timings"), merged.pop("timings")
    assert dumps_strict(whole) == dumps_strict(merged)
    assert "stability" in merged["sweeps"]["mass"]["pid"]
    with pytest.raises(ValueError, match="part='everything' is unknown"):
        campaign_part(config, "everything")


def test_kinematics_setting_reaches_the_coupled_runs() -> None:
    """[simulation] kinematics picks the 6-DOF kinematics; a pure roll (θ = 0) is the same in
    both readings (φ̇ = p there), a roll with pitch is not."""
    from quadanalysis.config import parse_config
    from quadanalysis.robustness.coupled import kinematics_comparison

    settings = settings_with(SETTINGS, coupled_duration=1.0)
    paper = parse_config("")
    exact = parse_config('[simulation]\nkinematics = "exact"\n')
    roll = {"phi0": math.radians(30.0)}
    a = coupled_run(paper, "pid", settings, **roll)
    b = coupled_run(exact, "pid", settings, **roll)
    np.testing.assert_allclose(b.z, a.z, rtol=0, atol=1e-12)
    assert b.plant["kinematics"] == "exact" and "kinematics" not in a.plant
    both = kinematics_comparison(paper, settings, controllers=("pid",), tilts_deg=(30.0,))
    entry = both["pid"]["tilt 30 deg"]
    assert abs(entry["difference"]["altitude_loss"]) > 1e-5  # roll and pitch together differ
    assert entry["difference"]["altitude_loss"] == pytest.approx(
        entry["exact"]["altitude_loss"] - entry["paper"]["altitude_loss"]
    )


def test_a_run_that_ends_outside_the_band_has_not_recovered() -> None:
    """Recovery time is the last exit from the band; a run still outside it at its end has none
    (NaN, null in the JSON), rather than an index past the record."""
    from quadanalysis.robustness.coupled import _case_metrics

    settings = settings_with(SETTINGS, coupled_duration=0.2)
    short = coupled_run(CONFIG, "pid", settings, phi0=math.radians(30.0))
    assert abs(short.z[-1] - short.z_ref[-1]) > 0.01  # the 30 deg loss is not undone in 0.2 s
    assert math.isnan(_case_metrics(short, 0.01)["recovery_time"])
    longer = coupled_run(CONFIG, "pid", settings_with(SETTINGS, coupled_duration=3.0),
                         phi0=math.radians(30.0))  # fmt: skip
    recovered = _case_metrics(longer, 0.01)["recovery_time"]
    error = np.abs(longer.z - longer.z_ref)
    k = int(np.searchsorted(longer.t, recovered))
    assert 0.0 < recovered < 3.0 and np.all(error[k:] <= 0.01) and error[k - 1] > 0.01
