"""Chunked campaigns (issue 14): per-draw seeding, pure chunk functions, exact aggregation."""

from __future__ import annotations

import json

import numpy as np
import pytest

from quadanalysis.config import parse_config
from quadanalysis.robustness import run_campaign
from quadanalysis.robustness.campaign import draw_uncertainties, monte_carlo, settings_with
from quadanalysis.robustness.chunks import (
    CONTROLLER_COLUMNS,
    DRAW_COLUMNS,
    CampaignPlan,
    aggregate,
    auto_chunk_size,
    campaign_hash,
    effect_breakdown,
    run_chunk,
    with_robustness,
)
from quadanalysis.robustness.wrappers import NoiseStreams, noise_seed
from quadanalysis.simulate import dumps_strict

SMALL = parse_config(
    "[robustness]\nduration = 1.5\ngust_start = 0.5\ngust_period = 0.5\nsweep_points = 2\n"
    "stability_check = false\ncoupled_duration = 1.0\ncoupled_tilts_deg = [20.0]\n"
)
ALL = ("pid", "mpc", "smc", "lqr")


def without_timings(campaign: dict) -> str:
    return dumps_strict({k: v for k, v in campaign.items() if k != "timings"})


# ----------------------------------------------------------------------------- seeding


def test_draw_i_comes_from_its_own_spawned_stream() -> None:
    settings = SMALL.robustness
    draws = draw_uncertainties(settings, 6, start=10)
    for row, index in enumerate(range(10, 16)):
        rng = np.random.default_rng(np.random.SeedSequence(settings.seed, spawn_key=(index, 0)))
        mass, thrust, force, gust, lag = rng.uniform(
            [r[0] for r in (settings.mass_range, settings.thrust_factor_range,
                            settings.disturbance_force, settings.gust_amplitude,
                            settings.motor_lag)],
            [r[1] for r in (settings.mass_range, settings.thrust_factor_range,
                            settings.disturbance_force, settings.gust_amplitude,
                            settings.motor_lag)],
        )  # fmt: skip
        assert draws.mass_factor[row] == 1.0 + mass
        assert draws.thrust_factor[row] == 1.0 + thrust
        assert (draws.force[row], draws.gust[row], draws.motor_lag[row]) == (force, gust, lag)
    np.testing.assert_array_equal(draws.run_ids, np.arange(10, 16))


def test_a_draw_is_the_same_in_any_range_that_contains_it() -> None:
    settings = SMALL.robustness
    whole = draw_uncertainties(settings, 40)
    pieces = [draw_uncertainties(settings, 13, start=0), draw_uncertainties(settings, 27, start=13)]
    for field in DRAW_COLUMNS:
        joined = np.concatenate([getattr(p, field) for p in pieces])
        np.testing.assert_array_equal(joined, getattr(whole, field), err_msg=field)
    other_seed = draw_uncertainties(settings_with(settings, seed=settings.seed + 1), 40)
    assert not np.any(other_seed.mass_factor == whole.mass_factor)


def test_noise_stream_of_a_run_is_spawned_from_its_draw_index() -> None:
    streams = NoiseStreams(7, block=16)
    columns = streams.register([5, 2])
    block = streams.draw(0)
    for column, run in zip(columns, (5, 2), strict=True):
        expected = np.random.default_rng(np.random.SeedSequence(7, spawn_key=(run, 1)))
        np.testing.assert_array_equal(block[..., column], expected.standard_normal((2, 16)))
    assert noise_seed(7, 5).spawn_key == (5, 1)


# ----------------------------------------------------------------------------- chunks


def test_chunk_columns_do_not_depend_on_the_chunking() -> None:
    """Every controller (PID and SMC stacked, MPC, LQR), noise and lag on: the columns of
    draws 0-5 in one chunk are those of chunks 0-1 and 2-5, bit for bit."""
    one = run_chunk(SMALL, ALL, 0, 6)
    left, right = run_chunk(SMALL, ALL, 0, 2, 0), run_chunk(SMALL, ALL, 2, 6, 1)
    assert (right.index, right.start, right.stop) == (1, 2, 6)
    expected = {f"draws.{k}" for k in DRAW_COLUMNS}
    expected |= {f"{name}.{key}" for name in ALL for key in CONTROLLER_COLUMNS}
    assert set(one.columns) == expected
    for key, column in one.columns.items():
        assert column.shape == (6,) and column.dtype == CONTROLLER_COLUMNS.get(
            key.split(".")[1], np.float64
        ), key
        joined = np.concatenate([left.columns[key], right.columns[key]])
        np.testing.assert_array_equal(joined, column, err_msg=key)
    assert np.all(np.isfinite(one.columns["pid.rmse"]))


def test_chunked_statistics_are_the_one_batch_statistics() -> None:
    """The chunked campaign's summary equals the statistics of one batch of the same draws
    (monte_carlo, the old single-call path), which has no chunks at all."""
    settings = SMALL.robustness
    batch = monte_carlo(SMALL, settings, 9, controllers=("pid", "smc"))
    chunked = run_campaign(SMALL, 9, sweeps=False, coupled=False, controllers=("pid", "smc"),
                           chunk_size=4)  # fmt: skip
    assert chunked["timings"]["executor"]["chunks"] == 3
    assert dumps_strict(chunked["summary"]) == dumps_strict(batch["summary"])
    assert dumps_strict(chunked["draws"]) == dumps_strict(batch["draws"])


def test_two_chunk_sizes_give_the_identical_campaign() -> None:
    a = run_campaign(SMALL, 8, chunk_size=3)
    b = run_campaign(SMALL, 8, chunk_size=8)
    assert (a["timings"]["executor"]["chunks"], b["timings"]["executor"]["chunks"]) == (3, 1)
    assert without_timings(a) == without_timings(b)
    assert set(a) >= {"samples", "seed", "settings", "summary", "draws", "effects", "sweeps",
                      "theory", "coupled", "verdict", "failures", "completed_samples"}  # fmt: skip
    for key in ("workers", "scheduler", "chunk_size", "checkpoint"):
        assert key not in a["settings"]


def test_aggregate_percentiles_are_exact_over_every_draw() -> None:
    plan = CampaignPlan(SMALL, 7, ("pid",), 3)
    rng = np.random.default_rng(0)
    values = rng.normal(size=7)
    values[2] = np.nan  # a diverged run has no metric
    columns = {f"draws.{k}": rng.uniform(size=7) for k in DRAW_COLUMNS}
    for key, dtype in CONTROLLER_COLUMNS.items():
        columns[f"pid.{key}"] = np.zeros(7, dtype=dtype)
    columns["pid.settling_time"] = values
    columns["pid.success"] = np.array([1, 1, 0, 1, 1, 1, 0], dtype=bool)
    columns["pid.solver_failures"] = np.array([0, 3, 0, 0, 1, 0, 0], dtype=np.int32)
    out = aggregate(plan, columns.__getitem__)
    stats = out["summary"]["pid"]
    finite = values[np.isfinite(values)]
    assert stats["settling_time"]["median"] == np.median(finite)
    assert stats["settling_time"]["p95"] == np.percentile(finite, 95.0)
    assert stats["settling_time"]["n"] == 6
    assert stats["success_rate"] == 5 / 7 and stats["solver_failures"] == 4


# ----------------------------------------------------------------------------- effects


def test_effect_breakdown_names_the_effect_the_failures_follow() -> None:
    """Failures exactly where the motor lag is in the top fifth of its range: the lag has a
    spread of 1 and drives them; the mass, independent of them, much less."""
    settings = SMALL.robustness
    n = 1000
    rng = np.random.default_rng(1)
    low, high = settings.motor_lag
    lag = rng.uniform(low, high, n)
    columns = {
        "draws.mass_factor": 1.0 + rng.uniform(*settings.mass_range, n),
        "draws.thrust_factor": 1.0 + rng.uniform(*settings.thrust_factor_range, n),
        "draws.force": rng.uniform(*settings.disturbance_force, n),
        "draws.gust": rng.uniform(*settings.gust_amplitude, n),
        "draws.motor_lag": lag,
        "pid.success": lag < low + 0.8 * (high - low),
        "smc.success": np.ones(n, dtype=bool),
    }
    out = effect_breakdown(settings, ("pid", "smc"), columns.__getitem__)
    pid = out["controllers"]["pid"]
    assert pid["driver"] == "motor_lag" and pid["ranking"][0] == "motor_lag"
    lag_bins = pid["by_effect"]["motor_lag"]
    assert lag_bins["failure_rate"][:4] == [0.0] * 4 and lag_bins["failure_rate"][4] == 1.0
    assert lag_bins["spread"] == 1.0 and sum(lag_bins["draws"]) == n
    assert sum(lag_bins["failures"]) == pid["failures"] == int(np.sum(~columns["pid.success"]))
    assert lag_bins["worst_bin"] == pytest.approx([low + 0.8 * (high - low), high])
    assert pid["by_effect"]["mass"]["spread"] < 0.2
    assert out["controllers"]["smc"]["driver"] is None
    assert out["controllers"]["smc"]["failures"] == 0
    assert out["not_attributed"] == ["noise", "saturation"]
    assert out["parameters"]["motor_lag"]["edges"] == pytest.approx(np.linspace(low, high, 6))


def test_effect_breakdown_leaves_out_effects_switched_off() -> None:
    settings = settings_with(SMALL.robustness, effects=("mass", "saturation"))
    columns = {f"draws.{k}": np.ones(4) for k in DRAW_COLUMNS}
    columns["pid.success"] = np.ones(4, dtype=bool)
    out = effect_breakdown(settings, ("pid",), columns.__getitem__)
    assert list(out["parameters"]) == ["mass"]
    assert list(out["controllers"]["pid"]["by_effect"]) == ["mass"]


# ----------------------------------------------------------------------------- plan


def test_campaign_hash_follows_the_numbers_not_the_execution() -> None:
    base = campaign_hash(SMALL, ALL)
    text = SMALL.source
    same = parse_config(
        text + 'workers = 2\nchunk_size = 10\ncheckpoint = "x"\nscheduler = "local"\n'
        "samples = 5\nreport_samples = 7\n"
    )
    assert campaign_hash(same, ALL) == base
    assert campaign_hash(parse_config(text + "seed = 1\n"), ALL) != base
    assert campaign_hash(parse_config("[vehicle]\nm = 1.0\n" + text), ALL) != base
    assert campaign_hash(SMALL, ("pid",)) != base
    changed = with_robustness(SMALL, settings_with(SMALL.robustness, duration=2.0))
    assert campaign_hash(changed, ALL) != base


def test_plan_chunks_cover_every_draw_once() -> None:
    plan = CampaignPlan(SMALL, 10, ("pid",), 4)
    assert [(c.index, c.start, c.stop) for c in plan.chunks()] == [
        (0, 0, 4),
        (1, 4, 8),
        (2, 8, 10),
    ]
    with pytest.raises(ValueError, match="chunk_size=0 is invalid"):
        CampaignPlan(SMALL, 10, ("pid",), 0)


@pytest.mark.parametrize(
    "samples, workers, expected",
    [(200, 1, 200), (3000, 1, 250), (400, 2, 100), (3000, 2, 250), (40, 8, 40), (10, 4, 10),
     (1000, 8, 100),
     (10_000_000, 2, 2000), (10_000_000, 64, 2000), (4_000_000, 64, 976)],
)  # fmt: skip
def test_auto_chunk_size(samples: int, workers: int, expected: int) -> None:
    assert auto_chunk_size(samples, workers) == expected


def test_execution_keys_are_validated_like_the_rest() -> None:
    from quadanalysis.config import ConfigError

    for line, key in (
        ("workers = 0", "workers"),
        ('workers = "many"', "workers"),
        ("chunk_size = -1", "chunk_size"),
        ('scheduler = "http://x"', "scheduler"),
        ('scheduler = "tcp://h:99999"', "scheduler"),
        ('checkpoint = ""', "checkpoint"),
    ):
        with pytest.raises(ConfigError, match=rf"config key \[robustness\] {key}="):
            parse_config(f"[robustness]\n{line}\n")
    ok = parse_config(
        '[robustness]\nworkers = "auto"\nchunk_size = 100\nscheduler = "tcp://127.0.0.1:8786"\n'
    ).robustness
    assert (ok.workers, ok.chunk_size, ok.scheduler) == (None, 100, "tcp://127.0.0.1:8786")
    assert json.loads(json.dumps(ok.to_dict(execution=True)))["chunk_size"] == 100
