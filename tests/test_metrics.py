"""Tests of quadanalysis.metrics: cross-checks with python-control, closed forms, symmetry,
batching, NaN runs and input validation."""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from quadanalysis.metrics import (
    RESPONSE_METRIC_KEYS,
    _shift_costs,
    _shift_mse,
    control_metrics,
    error_integrals,
    response_metrics,
    step_metrics,
    tracking_metrics,
)

SECOND_ORDER = [(0.1, 2.0), (0.3, 1.0), (0.5, 3.0), (0.7, 1.5), (0.9, 5.0)]
OVERDAMPED = [(1.0, 2.0), (1.5, 4.0)]


def second_order_step(zeta: float, w: float, samples: int = 4001) -> tuple[np.ndarray, np.ndarray]:
    """Step response of w^2 / (s^2 + 2 zeta w s + w^2) long enough to settle in 2 %."""
    sys = ct.tf([w**2], [1.0, 2.0 * zeta * w, w**2])
    t = np.linspace(0.0, 30.0 / (zeta * w), samples)
    resp = ct.step_response(sys, T=t)
    return np.asarray(resp.time), np.squeeze(resp.outputs)


def first_order_step(tau: float, t: np.ndarray) -> np.ndarray:
    return 1.0 - np.exp(-t / tau)


# --------------------------------------------------------------------------------------------
# step metrics
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("zeta", "w"), SECOND_ORDER + OVERDAMPED)
def test_step_metrics_match_control_step_info(zeta: float, w: float) -> None:
    t, y = second_order_step(zeta, w)
    dt = t[1] - t[0]
    info = ct.step_info(y, T=t, SettlingTimeThreshold=0.02, RiseTimeLimits=(0.1, 0.9), yfinal=1.0)
    m = step_metrics(t, y, initial=0.0, final=1.0, band=0.02)
    assert m["rise_time"] == pytest.approx(info["RiseTime"], abs=dt)
    assert m["settling_time"] == pytest.approx(info["SettlingTime"], abs=dt)
    # step_info reports the first sample after the last one outside; we interpolate before it
    assert info["SettlingTime"] - dt <= m["settling_time"] <= info["SettlingTime"] + 1e-12
    assert m["overshoot_pct"] == pytest.approx(info["Overshoot"], abs=1e-9)
    if zeta < 1.0:
        assert m["peak_time"] == pytest.approx(info["PeakTime"], abs=dt)
        assert m["peak"] == pytest.approx(info["Peak"], rel=1e-12)


@pytest.mark.parametrize("zeta", [0.1, 0.25, 0.5, 0.7, 0.9])
def test_overshoot_and_peak_time_closed_form(zeta: float) -> None:
    w = 2.0
    t, y = second_order_step(zeta, w, samples=40001)
    m = step_metrics(t, y, initial=0.0, final=1.0)
    wd = w * math.sqrt(1.0 - zeta**2)
    assert m["overshoot_pct"] == pytest.approx(
        100.0 * math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta**2)), rel=1e-5
    )
    assert m["peak_time"] == pytest.approx(math.pi / wd, abs=t[1] - t[0])


@pytest.mark.parametrize("tau", [0.1, 0.5, 2.0])
def test_first_order_rise_and_settling_closed_form(tau: float) -> None:
    t = np.linspace(0.0, 20.0 * tau, 20001)
    y = first_order_step(tau, t)
    m = step_metrics(t, y, initial=0.0, final=1.0, band=0.02)
    # y = 1 - exp(-t/tau): 10..90 % takes tau ln 9; |y - 1| = 0.02 at tau ln 50
    assert m["rise_time"] == pytest.approx(tau * math.log(9.0), rel=1e-5)
    assert m["settling_time"] == pytest.approx(tau * math.log(50.0), rel=1e-5)
    assert m["overshoot_pct"] == 0.0
    assert m["steady_state_error"] == pytest.approx(0.0, abs=1e-7)


def test_rise_time_interpolates_between_samples() -> None:
    # a ramp from 0 to 1 over t in [0, 1] sampled coarsely: 10 % at 0.1 s, 90 % at 0.9 s
    t = np.array([0.0, 0.3, 0.6, 0.95, 2.0])
    y = np.interp(t, [0.0, 1.0, 2.0], [0.0, 1.0, 1.0])
    m = step_metrics(t, y, initial=0.0, final=1.0)
    assert m["rise_time"] == pytest.approx(0.8, abs=1e-12)


def test_settling_time_interpolates_and_is_from_t0() -> None:
    # error 0.1, 0.1, 0.03, 0.0 with band 0.02 * 1: last outside at index 2, crosses at 1/3
    t = np.array([10.0, 11.0, 12.0, 13.0, 14.0])
    y = 1.0 - np.array([1.0, 0.1, 0.03, 0.0, 0.0])
    m = step_metrics(t, y, initial=0.0, final=1.0, band=0.02)
    assert m["settling_time"] == pytest.approx(2.0 + 1.0 / 3.0, abs=1e-12)
    assert m["peak_time"] == 3.0  # first of the samples at the maximum, measured from t[0]
    assert m["peak"] == 1.0


def test_settling_time_zero_when_always_inside_and_nan_when_never_settled() -> None:
    t = np.linspace(0.0, 1.0, 11)
    inside = step_metrics(t, np.full(11, 1.005), initial=0.0, final=1.0)
    assert inside["settling_time"] == 0.0
    ramp = step_metrics(t, t * 0.5, initial=0.0, final=1.0)
    assert math.isnan(ramp["settling_time"])
    assert math.isnan(ramp["rise_time"])  # 90 % never reached
    assert ramp["steady_state_error"] == pytest.approx(1.0 - 0.5, abs=1e-12)


def test_steady_state_error_uses_last_five_percent() -> None:
    t = np.linspace(0.0, 100.0, 101)  # last 5 %: t >= 95, six samples
    y = np.ones(101)
    y[-6:] = 0.9
    y[-7] = -50.0  # just outside the window
    m = step_metrics(t, y, initial=0.0, final=1.0)
    assert m["steady_state_error"] == pytest.approx(0.1, abs=1e-12)


@pytest.mark.parametrize(("zeta", "w"), SECOND_ORDER + OVERDAMPED)
@pytest.mark.parametrize(("initial", "size"), [(0.0, 1.0), (2.0, 5.0), (-1.0, 0.3)])
def test_step_down_mirrors_step_up(zeta: float, w: float, initial: float, size: float) -> None:
    t, x = second_order_step(zeta, w, samples=2001)
    up = step_metrics(t, initial + size * x, initial=initial, final=initial + size)
    down = step_metrics(t, -initial - size * x, initial=-initial, final=-initial - size)
    for key in ("rise_time", "settling_time", "overshoot_pct", "peak_time"):
        assert down[key] == pytest.approx(up[key], rel=1e-9, abs=1e-12), key
    assert down["peak"] == pytest.approx(-up["peak"], rel=1e-12)
    assert down["steady_state_error"] == pytest.approx(-up["steady_state_error"], abs=1e-12)


def test_climb_in_z_down_convention() -> None:
    # a 1 m climb: z goes from 0 to -1 with 16.3 % overshoot (zeta = 0.5)
    t, x = second_order_step(0.5, 3.0)
    m = step_metrics(t, -x, initial=0.0, final=-1.0)
    assert m["overshoot_pct"] == pytest.approx(16.3, abs=0.1)
    assert m["peak"] == pytest.approx(-1.163, abs=1e-3)
    assert m["rise_time"] > 0.0


def test_zero_step_gives_nan_shape_metrics() -> None:
    t = np.linspace(0.0, 1.0, 11)
    m = step_metrics(t, np.zeros(11), initial=1.0, final=1.0)
    for key in ("rise_time", "settling_time", "overshoot_pct", "peak_time", "peak"):
        assert math.isnan(m[key]), key
    assert m["steady_state_error"] == pytest.approx(1.0)


# --------------------------------------------------------------------------------------------
# error integrals
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("a", [0.5, 1.0, 3.0])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_error_integrals_of_exponential(a: float, sign: float) -> None:
    t = np.linspace(0.0, 40.0 / a, 40001)
    m = error_integrals(t, sign * np.exp(-a * t))
    assert m["iae"] == pytest.approx(1.0 / a, rel=1e-5)
    assert m["ise"] == pytest.approx(1.0 / (2.0 * a), rel=1e-5)
    assert m["itae"] == pytest.approx(1.0 / a**2, rel=1e-5)


def test_itae_measures_time_from_t0() -> None:
    t = np.linspace(5.0, 45.0, 40001)
    m = error_integrals(t, np.exp(-(t - 5.0)))
    assert m["itae"] == pytest.approx(1.0, rel=1e-5)


# --------------------------------------------------------------------------------------------
# tracking
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("shift", [0.0, 0.013, 0.25, 0.37, 1.234, 1.9])
@pytest.mark.parametrize("omega", [0.7, 1.3])
def test_lag_of_shifted_sine(shift: float, omega: float) -> None:
    t = np.linspace(0.0, 20.0, 2001)  # 10 ms: the parabola refines well below one sample
    ref = 1.5 + np.sin(omega * t)
    y = 1.5 + np.sin(omega * (t - shift))
    m = tracking_metrics(t, y, ref, max_lag=2.0)
    assert m["lag"] == pytest.approx(shift, abs=1e-4)


def test_lag_is_clipped_to_max_lag_and_zero_without_shift() -> None:
    t = np.linspace(0.0, 10.0, 1001)
    ref = np.tanh(t - 5.0)
    assert tracking_metrics(t, np.tanh(t - 6.5), ref, max_lag=1.0)["lag"] == pytest.approx(1.0)
    assert tracking_metrics(t, ref, ref)["lag"] == 0.0


def test_rmse_and_max_abs_error() -> None:
    t = np.linspace(0.0, 2.0 * np.pi, 20001)
    m = tracking_metrics(t, np.sin(t) + 0.5, np.full_like(t, 0.5))
    assert m["rmse"] == pytest.approx(1.0 / math.sqrt(2.0), rel=1e-6)
    assert m["max_abs_error"] == pytest.approx(1.0, abs=1e-6)


# --------------------------------------------------------------------------------------------
# control effort
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("periods", "amplitude"), [(1, 1.0), (5, 2.5), (12, 0.1)])
def test_total_variation_of_square_wave(periods: int, amplitude: float) -> None:
    t = np.linspace(0.0, 1.0, 24 * 10 + 1)
    # square wave between hover -+ amplitude with `periods` full periods: 2 * periods - 1 jumps
    phase = np.floor(2 * periods * t[:-1]).astype(int) % 2
    u = 6.0 + amplitude * np.where(phase == 0, 1.0, -1.0)
    u = np.append(u, u[-1])
    m = control_metrics(t, u, hover_thrust=6.0)
    assert m["control_total_variation"] == pytest.approx((2 * periods - 1) * 2 * amplitude)
    assert m["control_energy"] == pytest.approx(amplitude**2 * 1.0, rel=1e-12)
    assert m["peak_thrust"] == pytest.approx(6.0 + amplitude)
    assert m["time_at_limit"] == 0.0


@pytest.mark.parametrize("samples", [1001, 10001])
def test_time_at_limit_of_clamped_sine(samples: int) -> None:
    # 6 + 10 sin(t) clamped to [0, 12] over one period: at the top while sin > 0.6, at the
    # bottom while sin < -0.6; each lasts pi - 2 asin(0.6)
    t = np.linspace(0.0, 2.0 * np.pi, samples)
    u = np.clip(6.0 + 10.0 * np.sin(t), 0.0, 12.0)
    m = control_metrics(t, u, hover_thrust=6.0, limits=(0.0, 12.0))
    expected = 2.0 * (math.pi - 2.0 * math.asin(0.6))
    assert m["time_at_limit"] == pytest.approx(expected, abs=2.0 * (t[1] - t[0]))
    only_top = control_metrics(t, u, hover_thrust=6.0, limits=(-5.0, 12.0))
    assert only_top["time_at_limit"] == pytest.approx(expected / 2.0, abs=t[1] - t[0])
    assert m["peak_thrust"] == 12.0


def test_time_at_limit_respects_atol() -> None:
    t = np.linspace(0.0, 1.0, 101)
    u = np.full(101, 12.0 - 1e-6)
    near = control_metrics(t, u, hover_thrust=6.0, limits=(0.0, 12.0), atol=1e-5)
    far = control_metrics(t, u, hover_thrust=6.0, limits=(0.0, 12.0))
    assert near["time_at_limit"] == pytest.approx(1.0)
    assert far["time_at_limit"] == 0.0


# --------------------------------------------------------------------------------------------
# response_metrics
# --------------------------------------------------------------------------------------------


def test_response_metrics_combines_all() -> None:
    t, x = second_order_step(0.5, 3.0, samples=2001)
    y, ref = -x, -np.ones_like(x)  # a climb in z
    ref[0] = 0.0
    u = 6.3765 + 3.0 * np.exp(-t)
    out = response_metrics(t, y, ref, u, hover_thrust=6.3765, limits=(0.0, 12.753))
    assert set(RESPONSE_METRIC_KEYS) <= set(out)
    for key in (
        "rise_time settling_time overshoot_pct steady_state_error peak_time iae ise itae rmse "
        "max_abs_error lag peak_thrust control_energy control_total_variation time_at_limit"
    ).split():
        assert key in out
        assert isinstance(out[key], float)
    step = step_metrics(t, y, initial=0.0, final=-1.0)
    for key, value in step.items():
        assert out[key] == value
    assert out["iae"] == error_integrals(t, y - ref)["iae"]
    assert out["lag"] == tracking_metrics(t, y, ref)["lag"]
    assert out["control_total_variation"] == pytest.approx(3.0 * (1.0 - math.exp(-t[-1])))


def test_response_metrics_explicit_initial_final_and_tracking_kind() -> None:
    t = np.linspace(0.0, 5.0, 501)
    y = 1.0 - np.exp(-2.0 * t)
    ref = np.full_like(t, 2.0)
    u = np.full_like(t, 6.0)
    explicit = response_metrics(t, y, ref, u, hover_thrust=6.0, initial=0.0, final=1.0)
    assert explicit["overshoot_pct"] == 0.0
    assert explicit["rise_time"] == pytest.approx(math.log(9.0) / 2.0, abs=1e-3)
    default = response_metrics(t, y, ref, u, hover_thrust=6.0)  # initial = final = 2: no step
    assert math.isnan(default["rise_time"])
    tracking = response_metrics(t, y, ref, u, hover_thrust=6.0, kind="tracking")
    assert math.isnan(tracking["rise_time"]) and math.isnan(tracking["overshoot_pct"])
    assert tracking["rmse"] == explicit["rmse"] > 0.0


# --------------------------------------------------------------------------------------------
# batches
# --------------------------------------------------------------------------------------------


def _assert_batch_equals_singles(batch: dict, singles: list[dict]) -> None:
    for key, values in batch.items():
        assert isinstance(values, np.ndarray) and values.shape == (len(singles),), key
        expected = np.array([s[key] for s in singles])
        np.testing.assert_allclose(values, expected, rtol=1e-12, atol=1e-12, err_msg=key)


finite = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)


@st.composite
def batches(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    n = draw(st.integers(1, 5))
    k = draw(st.integers(3, 40))
    steps = draw(arrays(float, k - 1, elements=st.floats(0.01, 1.0)))
    t = np.concatenate([[draw(st.floats(-5.0, 5.0))], np.cumsum(steps)])
    t[1:] += t[0]
    y = draw(arrays(float, (n, k), elements=finite))
    ref = draw(arrays(float, (n, k), elements=finite))
    u = draw(arrays(float, (n, k), elements=st.sampled_from([0.0, 3.0, 12.0, 5.5, 7.25])))
    if draw(st.booleans()):
        row, col = draw(st.integers(0, n - 1)), draw(st.integers(0, k - 1))
        y[row, col] = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
    return t, y, ref, u


def _nan_equal(value):
    return "nan" if isinstance(value, float) and math.isnan(value) else value


def test_a_step_of_the_smallest_normal_size_is_a_zero_step_without_warnings() -> None:
    # found by hypothesis: a step of 2.2e-308 under a response of 1 left the normalised
    # response finite (4.5e307) and its overshoot in % overflowed
    t = np.array([0.0, 1.0, 2.0])
    with np.errstate(all="raise", under="ignore"):
        tiny = step_metrics(t, np.ones(3), initial=-2.2250738585072014e-308, final=0.0)
        none = step_metrics(t, np.ones(3), initial=0.0, final=0.0)
        big = step_metrics(t, np.array([0.0, 2.0, 1.0]), initial=0.0, final=1e-299)
    assert {k: _nan_equal(v) for k, v in tiny.items()} == {
        k: _nan_equal(v) for k, v in none.items()}  # fmt: skip
    # a step just above the limit is a step: 2e301 % overshoot, finite
    assert big["overshoot_pct"] == pytest.approx(100.0 * (2.0 / 1e-299 - 1.0))


def test_a_subnormal_step_is_a_zero_step_without_warnings() -> None:
    # found by hypothesis: a step of 5e-324 made the normalised response overflow
    t = np.array([0.0, 1.0, 2.0])
    with np.errstate(all="raise", under="ignore"):
        tiny = step_metrics(t, np.array([1.0, 1.0, 1.0]), initial=0.0, final=5e-324)
        none = step_metrics(t, np.array([1.0, 1.0, 1.0]), initial=0.0, final=0.0)
        batch = step_metrics(
            t, np.array([[1.0, 1.0, 1.0], [0.0, 0.5, 1.0]]), initial=0.0, final=[5e-324, 1.0]
        )
    for key in ("rise_time", "settling_time", "overshoot_pct", "peak_time", "peak"):
        assert math.isnan(tiny[key]) and math.isnan(none[key])
        assert math.isnan(batch[key][0]) and math.isfinite(batch[key][1])
    assert tiny["steady_state_error"] == pytest.approx(-1.0)


@settings(max_examples=60, deadline=None)
@given(batches())
@example(
    (
        np.array([0.0, 1.0, 2.0]),
        np.array([[1.0, 1.0, 1.0]]),
        np.array([[5e-324, 0.0, 0.0]]),
        np.array([[0.0, 0.0, 0.0]]),
    )
)
def test_batch_equals_single_calls(data: tuple) -> None:
    t, y, ref, u = data
    kw = {"hover_thrust": 6.0, "limits": (0.0, 12.0)}
    with np.errstate(all="raise", under="ignore"):  # no warnings, NaN runs included
        _check_batch(t, y, ref, u, kw)


def _check_batch(t: np.ndarray, y: np.ndarray, ref: np.ndarray, u: np.ndarray, kw: dict) -> None:
    n = y.shape[0]
    _assert_batch_equals_singles(
        response_metrics(t, y, ref, u, **kw),
        [response_metrics(t, y[i], ref[i], u[i], **kw) for i in range(n)],
    )
    initial, final = ref[:, 0], ref[:, -1] + 1.0
    _assert_batch_equals_singles(
        step_metrics(t, y, initial=initial, final=final, band=0.1),
        [step_metrics(t, y[i], initial=initial[i], final=final[i], band=0.1) for i in range(n)],
    )
    _assert_batch_equals_singles(
        tracking_metrics(t, y, ref, max_lag=3.0),
        [tracking_metrics(t, y[i], ref[i], max_lag=3.0) for i in range(n)],
    )
    _assert_batch_equals_singles(
        error_integrals(t, y), [error_integrals(t, y[i]) for i in range(n)]
    )
    _assert_batch_equals_singles(
        control_metrics(t, u, **kw), [control_metrics(t, u[i], **kw) for i in range(n)]
    )


def test_shared_reference_broadcasts_over_batch() -> None:
    t = np.linspace(0.0, 4.0, 401)
    ref = np.sin(t)
    y = np.stack([np.sin(t - 0.1), np.sin(t - 0.3)])
    m = tracking_metrics(t, y, ref)
    np.testing.assert_allclose(m["lag"], [0.1, 0.3], atol=1e-4)


# --------------------------------------------------------------------------------------------
# non-finite runs
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_diverged_run_gives_nan_without_raising(bad: float) -> None:
    t, x = second_order_step(0.5, 3.0, samples=501)
    y = np.stack([x, x.copy()])
    y[1, 300:] = bad  # diverged after sample 300
    ref = np.ones_like(x)
    ref[0] = 0.0
    u = np.full_like(x, 6.0)
    with np.errstate(all="raise", under="ignore"):
        out = response_metrics(t, y, ref, u, hover_thrust=6.0, limits=(0.0, 12.0))
        single = response_metrics(t, y[1], ref, u, hover_thrust=6.0, limits=(0.0, 12.0))
        parts = [
            step_metrics(t, y, initial=0.0, final=1.0),
            tracking_metrics(t, y, ref),
            error_integrals(t, y - ref),
            control_metrics(t, y, hover_thrust=6.0, limits=(0.0, 12.0)),
        ]
    for key in RESPONSE_METRIC_KEYS:
        assert np.isfinite(out[key][0]), key
        assert np.isnan(out[key][1]), key
        assert math.isnan(single[key]), key
    for part in parts:
        for key, value in part.items():
            assert np.isfinite(value[0]) and np.isnan(value[1]), key


def test_nan_in_reference_or_thrust_marks_run() -> None:
    t = np.linspace(0.0, 1.0, 11)
    y = np.ones(11)
    u = np.full(11, 6.0)
    u[5] = np.nan
    out = response_metrics(t, y, y, u, hover_thrust=6.0, initial=0.0, final=1.0)
    assert all(math.isnan(v) for v in out.values())


# --------------------------------------------------------------------------------------------
# validation
# --------------------------------------------------------------------------------------------

T = np.linspace(0.0, 1.0, 11)
Y = np.ones(11)


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: step_metrics(np.array([0.0, 1.0, 1.0]), Y[:3], initial=0, final=1), "t"),
        (lambda: step_metrics(T[::-1], Y, initial=0, final=1), "t"),
        (lambda: step_metrics(T.reshape(1, -1), Y, initial=0, final=1), "t"),
        (lambda: step_metrics(T[:1], Y[:1], initial=0, final=1), "t"),
        (lambda: step_metrics(np.append(T[:-1], np.nan), Y, initial=0, final=1), "t"),
        (lambda: step_metrics(T, Y[:-1], initial=0, final=1), "y"),
        (lambda: step_metrics(T, np.ones((2, 3, 11)), initial=0, final=1), "y"),
        (lambda: step_metrics(T, Y, initial=0, final=1, band=0.0), "band"),
        (lambda: step_metrics(T, Y, initial=0, final=1, band=1.0), "band"),
        (lambda: step_metrics(T, Y, initial=0, final=1, band=-0.1), "band"),
        (lambda: step_metrics(T, np.ones((2, 11)), initial=[0, 0, 0], final=1), "initial"),
        (lambda: tracking_metrics(T, Y, np.ones((2, 10))), "y_ref"),
        (lambda: tracking_metrics(T, np.ones((3, 11)), np.ones((2, 11))), "y_ref"),
        (lambda: tracking_metrics(T, Y, Y, max_lag=-1.0), "max_lag"),
        (lambda: tracking_metrics(T, Y, Y, max_lag=np.inf), "max_lag"),
        (lambda: error_integrals(T, Y[:5]), "e"),
        (lambda: control_metrics(T, Y, hover_thrust=np.nan), "hover_thrust"),
        (lambda: control_metrics(T, Y, hover_thrust=6.0, limits=(12.0, 0.0)), "limits"),
        (lambda: control_metrics(T, Y, hover_thrust=6.0, limits=(1.0,)), "limits"),
        (lambda: control_metrics(T, Y, hover_thrust=6.0, atol=0.0), "atol"),
        (lambda: response_metrics(T, Y, Y, Y, hover_thrust=6.0, kind="ramp"), "kind"),
        (lambda: response_metrics(T, Y, Y, Y[:4], hover_thrust=6.0), "u1"),
        (lambda: response_metrics(T, Y, Y, Y, hover_thrust=6.0, band=2.0), "band"),
        (
            lambda: response_metrics(T, Y, Y, Y, hover_thrust=6.0, kind="tracking", band=2.0),
            "band",
        ),
    ],
)
def test_bad_inputs_raise_value_error_naming_argument(call, name: str) -> None:
    with pytest.raises(ValueError, match=rf"^{name} ") as excinfo:
        call()
    assert "\n" not in str(excinfo.value)


# --------------------------------------------------------------------------------------------
# the lag search's costs: all shifts at once against one shift at a time
# --------------------------------------------------------------------------------------------


def _costs_one_by_one(t, y, ref, taus):
    return np.stack([_shift_mse(t, y, ref, float(tau)) for tau in taus], axis=-1)


@settings(max_examples=60, deadline=None)
@given(
    samples=st.integers(3, 400),
    step=st.floats(1e-3, 0.5),
    start=st.floats(-50.0, 50.0),
    offset=st.floats(-100.0, 100.0),
    seed=st.integers(0, 2**32 - 1),
    runs=st.integers(1, 3),
)
def test_costs_of_whole_step_shifts_equal_the_shifted_mean_squares(
    samples, step, start, offset, seed, runs
):
    """On a uniform grid the costs of every whole-step shift (running sums and an FFT
    correlation) are those of shifting the reference one shift at a time, to 1e-11 of the
    signals' squared spread, whatever their offset."""
    rng = np.random.default_rng(seed)
    t = start + step * np.arange(samples)
    ref = offset + np.cumsum(rng.standard_normal((runs, samples)), axis=-1) * 0.1
    y = ref + 0.2 * rng.standard_normal((runs, samples)) + np.sin(t)
    taus = step * np.arange(samples - 1)
    costs = _shift_costs(t, y, ref, taus)
    expected = _costs_one_by_one(t, y, ref, taus)
    spread = float(np.max((y - ref.mean(axis=-1, keepdims=True)) ** 2)) + 1.0
    np.testing.assert_allclose(costs, expected, rtol=1e-9, atol=1e-11 * spread)
    assert np.all(costs >= 0.0)


@settings(max_examples=40, deadline=None)
@given(samples=st.integers(3, 200), seed=st.integers(0, 2**32 - 1), fraction=st.booleans())
def test_costs_off_a_uniform_grid_equal_the_shifted_mean_squares(samples, seed, fraction):
    """Off a uniform grid, or for shifts between samples, each shift is interpolated as one at
    a time: the same costs to rounding."""
    rng = np.random.default_rng(seed)
    if fraction:  # uniform samples, shifts of a third of a step
        t = 0.01 * np.arange(samples)
        taus = 0.01 / 3.0 * np.arange(3 * (samples - 2))
    else:
        t = np.cumsum(rng.uniform(0.001, 0.02, samples))
        taus = np.linspace(0.0, t[-2] - t[0], 17)
    ref = np.sin(5.0 * t)[None, :] + 0.1 * rng.standard_normal((2, samples))
    y = np.cos(3.0 * t)[None, :] + 0.1 * rng.standard_normal((2, samples))
    np.testing.assert_allclose(_shift_costs(t, y, ref, taus), _costs_one_by_one(t, y, ref, taus),
                               rtol=1e-12, atol=1e-14)  # fmt: skip


def test_the_lag_search_is_the_same_with_the_costs_one_shift_at_a_time(monkeypatch):
    """The lags of shifted sines found with all shifts at once are those found shifting one at
    a time (the parabola through costs that agree to rounding)."""
    import quadanalysis.metrics as metrics

    t = np.linspace(0.0, 20.0, 2001)
    ref = 1.5 + np.sin(1.3 * t)
    y = np.stack([1.5 + np.sin(1.3 * (t - shift)) for shift in (0.0, 0.013, 0.37, 1.9)])
    fast = tracking_metrics(t, y, ref, max_lag=2.0)["lag"]
    monkeypatch.setattr(metrics, "_shift_costs", _costs_one_by_one)
    slow = tracking_metrics(t, y, ref, max_lag=2.0)["lag"]
    np.testing.assert_allclose(fast, slow, rtol=0.0, atol=1e-9)
