"""The one controller interface, checked against every controller class."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadanalysis.controllers import (
    CONTROLLER_NAMES,
    AltitudeController,
    ControllerConfigError,
    controller_class,
    make_controller,
)
from quadanalysis.params import QuadParams
from quadanalysis.simulate import OpenLoop

PARAMS = QuadParams()


def _build(name: str) -> AltitudeController:
    if name == "open-loop":
        return OpenLoop(PARAMS, thrust=5.0)
    return make_controller(name, PARAMS)


ALL = (*CONTROLLER_NAMES, "open-loop")


@pytest.mark.parametrize("name", ALL)
def test_interface(name: str) -> None:
    controller = _build(name)
    assert isinstance(controller, AltitudeController)
    assert controller.sample_time > 0
    assert isinstance(controller.name, str) and controller.name == name
    json.dumps(controller.settings(), allow_nan=False)
    controller.reset()
    u1 = controller.altitude_thrust(0.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert isinstance(u1, float)
    for key, value in controller.signals().items():
        assert isinstance(key, str)
        assert np.ndim(value) == 0


@pytest.mark.parametrize("name", ALL)
@pytest.mark.parametrize("width", [2, 12])
def test_call_returns_the_input_vector(name: str, width: int) -> None:
    controller = _build(name)
    controller.reset()
    state = np.zeros(width)
    state[0 if width == 2 else 6] = 0.2
    u = controller(0.0, state, (0.0, 0.0, 0.0))
    assert u.shape == (4,)
    np.testing.assert_array_equal(u[1:], 0.0)  # no attitude stabilizer given
    controller.reset(3)
    batch = controller(0.0, np.tile(state, (3, 1)), (0.0, 0.0, 0.0))
    assert batch.shape == (3, 4)
    np.testing.assert_allclose(batch, np.tile(u, (3, 1)), rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("name", ALL)
@settings(max_examples=10, deadline=None)
@given(data=st.lists(st.tuples(*(st.floats(-2.0, 2.0) for _ in range(4))), min_size=1, max_size=4))
def test_batch_equals_single_runs(name: str, data: list) -> None:
    """N runs in one call (several samples in a row) give the answers of N single runs."""
    rows = np.array(data)
    n = len(rows)
    steps = 5
    batch = _build(name)
    batch.reset(n)
    batch_out = []
    for k in range(steps):
        z = rows[:, 0] * (1 + 0.1 * k)
        batch_out.append(
            np.asarray(
                batch.altitude_thrust(
                    k * batch.sample_time,
                    z,
                    rows[:, 1],
                    0.0 * z,
                    0.0 * z,
                    rows[:, 2],
                    rows[:, 3],
                    0.0 * z,
                )
            )
        )
    for i in range(n):
        single = _build(name)
        single.reset()
        for k in range(steps):
            z = float(rows[i, 0] * (1 + 0.1 * k))
            value = single.altitude_thrust(
                k * single.sample_time,
                z,
                float(rows[i, 1]),
                0.0,
                0.0,
                float(rows[i, 2]),
                float(rows[i, 3]),
                0.0,
            )
            assert value == pytest.approx(
                float(np.broadcast_to(batch_out[k], (n,))[i]), rel=1e-7, abs=1e-7
            )


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_reset_restores_the_initial_state(name: str) -> None:
    controller = _build(name)
    outputs = []
    for _ in range(2):
        controller.reset()
        outputs.append(
            [
                controller.altitude_thrust(k * 0.05, 0.5, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0)
                for k in range(4)
            ]
        )
    assert outputs[0] == outputs[1]


def test_unknown_controller_is_a_clear_error() -> None:
    with pytest.raises(ControllerConfigError, match="controller='dmc' is unknown"):
        controller_class("dmc")
    with pytest.raises(ControllerConfigError, match="pid"):
        make_controller("pid", PARAMS, gain=3)


@pytest.mark.parametrize(
    "value, expected",
    [(2, 2.0), (2.5, 2.5), (np.float64(0.25), 0.25), (-0.0, -0.0)],
)
def test_require_number_accepts_finite_reals(value, expected) -> None:
    from quadanalysis.controllers.base import require_number

    out = require_number("Kp", value)
    assert type(out) is float and out == expected


@pytest.mark.parametrize(
    "value",
    [float("nan"), float("inf"), -float("inf"), 10**400, True, "1.0", None, np.int64(3),
     np.array(1.0), [1.0]],
)  # fmt: skip
def test_require_number_rejects_what_is_not_a_finite_real(value) -> None:
    from quadanalysis.controllers.base import require_number

    with pytest.raises(ControllerConfigError, match="Kp=.* must be a finite number"):
        require_number("Kp", value)


def test_require_number_bounds() -> None:
    from quadanalysis.controllers.base import require_number

    with pytest.raises(ControllerConfigError, match="must be > 0"):
        require_number("dt", 0.0, strictly_positive=True)
    with pytest.raises(ControllerConfigError, match="must be >= 0"):
        require_number("Kp", -1e-300, minimum=0.0)
    assert require_number("Kp", 0.0, minimum=0.0) == 0.0
