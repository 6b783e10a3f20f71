"""The paper's nonlinear quadrotor models: the 6-DOF model, the decoupled hover model, rotor mixing.

State order is eq. (16): (φ, φ̇, θ, θ̇, ψ, ψ̇, z, ż, x, ẋ, y, ẏ); input order is eq. (12):
(U1, U2, U3, U4). The z axis points to the ground (NED), so a climb makes z negative.

The paper's equations carry typos (DESIGN.md section 4); the corrected forms are implemented:
eq. (11)'s y component ends in sφ as in eq. (14), and eq. (17)'s ż row is g − (U1/m) cφ cθ as in
eq. (15), not cφ cψ.

Attitude kinematics (``kinematics=``):

``"paper"`` (default, the reproduction)
    The paper's eqs (8)-(10) integrate the Euler-angle rates directly: slots 1, 3, 5 of the state
    hold φ̇, θ̇, ψ̇, and the body rates (p, q, r) of eq. (2) are taken equal to them. This is the
    small-angle reading of eq. (2), exact only while φ = θ = 0.
``"exact"``
    Slots 1, 3, 5 hold the body rates p, q, r (rad/s, FRD body axes: what a rate gyro measures).
    Eqs (8)-(10), read with (p, q, r) in place of (φ̇, θ̇, ψ̇), are then Euler's rigid-body
    equations (4)-(5) for a diagonal inertia, and the angles follow from the exact inverse of
    eq. (2)-(3) for ZYX Euler angles::

        φ̇ = p + (q sφ + r cφ) tθ,    θ̇ = q cφ − r sφ,    ψ̇ = (q sφ + r cφ) / cθ.

    The map is singular at θ = ±90° (gimbal lock). Within |cos θ| < :data:`MIN_COS_THETA`
    :func:`full_dynamics` raises :class:`GimbalLockError`; :func:`full_rhs` (the engine's path)
    returns NaN for φ̇ and ψ̇ instead, so the engine marks that run diverged rather than crashing
    a batch. Use :func:`to_body_rates` / :func:`to_euler_rates` to convert a 12-state between the
    two readings of slots 1, 3, 5.

The translational rows (13)-(15) are the same in both modes.

The right-hand sides are written once, on *components* (each a float for one run or an array of
shape (N,) for a batch), with plain arithmetic: the simulation engine calls them with floats on
its single-run fast path and with arrays for batches. The public functions take the usual
array shapes (..., 12) / (..., 4).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from quadanalysis.params import QuadParams

__all__ = [
    "STATE_NAMES",
    "EXACT_STATE_NAMES",
    "INPUT_NAMES",
    "HOVER_STATE_NAMES",
    "full_dynamics",
    "full_rhs",
    "hover_dynamics",
    "hover_rhs",
    "mixing_matrix",
    "rotor_inputs",
    "rotor_speeds",
    "hover_state",
    "full_nlsys",
    "hover_nlsys",
    "KINEMATICS",
    "MIN_COS_THETA",
    "GimbalLockError",
    "check_kinematics",
    "body_rates_from_euler_rates",
    "euler_rates_from_body_rates",
    "to_body_rates",
    "to_euler_rates",
]

STATE_NAMES: tuple[str, ...] = (
    "phi", "phi_dot", "theta", "theta_dot", "psi", "psi_dot",
    "z", "z_dot", "x", "x_dot", "y", "y_dot",
)  # fmt: skip
#: State names in ``kinematics="exact"`` mode: body rates p, q, r in slots 1, 3, 5.
EXACT_STATE_NAMES: tuple[str, ...] = (
    "phi", "p", "theta", "q", "psi", "r", "z", "z_dot", "x", "x_dot", "y", "y_dot",
)  # fmt: skip
INPUT_NAMES: tuple[str, ...] = ("U1", "U2", "U3", "U4")
HOVER_STATE_NAMES: tuple[str, ...] = ("z", "z_dot")

#: Index of z and ż in the 12-state of eq. (16).
Z_INDEX, Z_DOT_INDEX = 6, 7

#: Attitude kinematics the 6-DOF right-hand side offers (module docstring).
KINEMATICS: tuple[str, ...] = ("paper", "exact")

#: Below this |cos θ| the exact Euler-rate map is refused: its gain 1/cos θ exceeds 1000, so a
#: 1 rad/s yaw rate would turn ψ by more than 1 rad in a 1 ms step (|θ| above about 89.94°).
MIN_COS_THETA = 1e-3


class GimbalLockError(ValueError):
    """The exact ZYX Euler-rate map was asked for at θ within the singular band around ±90°."""


def check_kinematics(kinematics: Any) -> str:
    """Validate a ``kinematics`` choice; returns it.

    Raises
    ------
    ValueError
        Unless ``kinematics`` is one of :data:`KINEMATICS`.
    """
    if not isinstance(kinematics, str) or kinematics not in KINEMATICS:
        allowed = ", ".join(repr(k) for k in KINEMATICS)
        raise ValueError(f"kinematics={kinematics!r} is unknown (allowed: {allowed})")
    return kinematics


def _trig(value: Any) -> tuple[Any, Any]:
    """(sin, cos) of a float (math, fast) or an array (numpy)."""
    if isinstance(value, float):
        return math.sin(value), math.cos(value)
    return np.sin(value), np.cos(value)


def full_rhs(
    x: tuple,
    u1: Any,
    u2: Any,
    u3: Any,
    u4: Any,
    params: QuadParams,
    omega_r: Any = 0.0,
    kinematics: str = "paper",
) -> tuple:
    """Time derivative of the 12-state on components; eqs (8)-(10), (13)-(15).

    Parameters
    ----------
    x : tuple of 12 floats or 12 arrays of shape (N,)
        State components in eq. (16) order (rad, rad/s, m, m/s).
    u1, u2, u3, u4 : float or array
        Collective thrust U1 (N), roll and pitch thrust differences U2, U3 (N), yaw torque U4
        (N·m).
    params : QuadParams
        Vehicle.
    omega_r : float or array
        Relative rotor speed Ω_r of eq. (6), rad/s (gyroscopic terms).
    kinematics : {"paper", "exact"}
        Meaning of slots 1, 3, 5 (Euler rates or body rates) and the angle kinematics (module
        docstring). Not validated here (hot path): anything but ``"exact"`` is the paper's.

    Returns
    -------
    tuple of 12 components
        ẋ in eq. (16) order. In ``"exact"`` mode φ̇ and ψ̇ are NaN where |cos θ| <
        :data:`MIN_COS_THETA`.
    """
    if kinematics == "exact":
        return _full_rhs_exact(x, u1, u2, u3, u4, params, omega_r)
    phi, phi_dot, theta, theta_dot, psi, psi_dot, _z, z_dot, _x, x_dot, _y, y_dot = x
    s_phi, c_phi = _trig(phi)
    s_theta, c_theta = _trig(theta)
    s_psi, c_psi = _trig(psi)
    p = params
    thrust_per_mass = u1 / p.m
    # eq. (8), (9), (10)
    phi_ddot = p.b1 * u2 - p.a2 * theta_dot * omega_r + p.a1 * theta_dot * psi_dot
    theta_ddot = p.b2 * u3 + p.a4 * phi_dot * omega_r + p.a3 * phi_dot * psi_dot
    psi_ddot = p.b3 * u4 + p.a5 * phi_dot * theta_dot
    # eq. (13), (14) (y with sφ, the erratum of eq. (11)), (15)
    x_ddot = -thrust_per_mass * (s_phi * s_psi + c_phi * c_psi * s_theta)
    y_ddot = -thrust_per_mass * (c_phi * s_psi * s_theta - c_psi * s_phi)
    z_ddot = p.g - thrust_per_mass * (c_phi * c_theta)
    return (
        phi_dot, phi_ddot, theta_dot, theta_ddot, psi_dot, psi_ddot,
        z_dot, z_ddot, x_dot, x_ddot, y_dot, y_ddot,
    )  # fmt: skip


def _full_rhs_exact(
    x: tuple, u1: Any, u2: Any, u3: Any, u4: Any, params: QuadParams, omega_r: Any
) -> tuple:
    """:func:`full_rhs` with slots 1, 3, 5 read as body rates and the exact ZYX kinematics."""
    derivative = list(full_rhs(x, u1, u2, u3, u4, params, omega_r))
    phi, p_rate, theta, q_rate, _psi, r_rate = x[:6]
    s_phi, c_phi = _trig(phi)
    s_theta, c_theta = _trig(theta)
    # Eqs (8)-(10) on body rates are Euler's equations (4)-(5): the rate rows stay as they are.
    yaw_part = q_rate * s_phi + r_rate * c_phi
    if isinstance(c_theta, float):
        if abs(c_theta) < MIN_COS_THETA:
            phi_dot = psi_dot = math.nan
        else:
            psi_dot = yaw_part / c_theta
            phi_dot = p_rate + psi_dot * s_theta
    else:
        singular = np.abs(c_theta) < MIN_COS_THETA
        with np.errstate(divide="ignore", invalid="ignore"):
            psi_dot = np.where(singular, np.nan, yaw_part / np.where(singular, 1.0, c_theta))
        phi_dot = p_rate + psi_dot * s_theta
    derivative[0] = phi_dot
    derivative[2] = q_rate * c_phi - r_rate * s_phi
    derivative[4] = psi_dot
    return tuple(derivative)


def hover_rhs(z: Any, z_dot: Any, u1: Any, params: QuadParams) -> tuple[Any, Any]:
    """Eq. (18) on components: (ż, g − U1/m), with cφ = cθ = 1."""
    return z_dot, params.g - u1 / params.m


def _as_batch(array: Any, width: int, name: str) -> np.ndarray:
    array = np.asarray(array, dtype=float)
    if array.ndim == 0 or array.shape[-1] != width:
        raise ValueError(f"{name} must have shape (..., {width}); got {array.shape}")
    return array


def full_dynamics(
    x: np.ndarray,
    u: np.ndarray,
    params: QuadParams,
    omega_r: float | np.ndarray = 0.0,
    kinematics: str = "paper",
) -> np.ndarray:
    """ẋ of the 6-DOF model, eqs (8)-(10) and (13)-(15) (errata corrected).

    Parameters
    ----------
    x : array, shape (12,) or (N, 12)
        State in eq. (16) order: rad, rad/s, m, m/s.
    u : array, shape (4,) or (N, 4)
        Inputs (U1 N, U2 N, U3 N, U4 N·m).
    params : QuadParams
        Vehicle.
    omega_r : float or array of shape (N,)
        Relative rotor speed Ω_r (eq. (6)), rad/s.
    kinematics : {"paper", "exact"}
        ``"paper"``: slots 1, 3, 5 are Euler rates (φ̇, θ̇, ψ̇) taken as body rates, as the
        paper does. ``"exact"``: they are body rates (p, q, r), rad/s, and the angles follow the
        exact ZYX map (module docstring).

    Returns
    -------
    ndarray, same shape as ``x``
        State derivative.

    Raises
    ------
    GimbalLockError
        In ``"exact"`` mode, if some |cos θ| < :data:`MIN_COS_THETA` (θ near ±90°).
    ValueError
        For an unknown ``kinematics`` or wrong shapes.
    """
    check_kinematics(kinematics)
    x = _as_batch(x, 12, "x")
    u = _as_batch(u, 4, "u")
    if kinematics == "exact":
        _refuse_gimbal_lock(x[..., 2])
    shape = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
    x = np.broadcast_to(x, shape + (12,))
    u = np.broadcast_to(u, shape + (4,))
    components = tuple(x[..., i] for i in range(12))
    derivative = full_rhs(
        components,
        u[..., 0],
        u[..., 1],
        u[..., 2],
        u[..., 3],
        params,
        np.asarray(omega_r),
        kinematics,
    )
    return np.stack(np.broadcast_arrays(*derivative), axis=-1)


def _refuse_gimbal_lock(theta: np.ndarray) -> None:
    cos_theta = np.abs(np.cos(theta))
    if np.any(cos_theta < MIN_COS_THETA):
        worst = float(np.asarray(theta).flat[int(np.argmin(cos_theta))])
        raise GimbalLockError(
            f"theta={worst!r} rad ({math.degrees(worst):.4f} deg) is within the gimbal-lock band "
            f"|cos theta| < {MIN_COS_THETA:g} of the exact ZYX Euler-rate map"
        )


def euler_rates_from_body_rates(
    phi: Any, theta: Any, p: Any, q: Any, r: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ZYX Euler-angle rates from body rates: the inverse of eqs (2)-(3).

    Parameters
    ----------
    phi, theta : float or array
        Roll and pitch, rad.
    p, q, r : float or array
        Body rates about the FRD body axes, rad/s.

    Returns
    -------
    (φ̇, θ̇, ψ̇) : tuple of ndarray
        rad/s.

    Raises
    ------
    GimbalLockError
        If some |cos θ| < :data:`MIN_COS_THETA`.
    """
    theta = np.asarray(theta, dtype=float)
    _refuse_gimbal_lock(theta)
    s_phi, c_phi = np.sin(phi), np.cos(phi)
    yaw_part = q * s_phi + r * c_phi
    psi_dot = yaw_part / np.cos(theta)
    return np.asarray(p + psi_dot * np.sin(theta)), np.asarray(q * c_phi - r * s_phi), psi_dot


def body_rates_from_euler_rates(
    phi: Any, theta: Any, phi_dot: Any, theta_dot: Any, psi_dot: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Body rates from ZYX Euler-angle rates, ω = R η̇ of eqs (2)-(3).

    Parameters
    ----------
    phi, theta : float or array
        Roll and pitch, rad.
    phi_dot, theta_dot, psi_dot : float or array
        Euler-angle rates, rad/s.

    Returns
    -------
    (p, q, r) : tuple of ndarray
        Body rates about the FRD body axes, rad/s (defined at every attitude).
    """
    s_phi, c_phi = np.sin(phi), np.cos(phi)
    s_theta, c_theta = np.sin(theta), np.cos(theta)
    p = phi_dot - s_theta * psi_dot
    q = c_phi * theta_dot + s_phi * c_theta * psi_dot
    r = -s_phi * theta_dot + c_phi * c_theta * psi_dot
    return np.asarray(p), np.asarray(q), np.asarray(r)


def to_body_rates(x: np.ndarray) -> np.ndarray:
    """A 12-state with Euler rates in slots 1, 3, 5 ("paper") turned into body rates ("exact").

    Parameters
    ----------
    x : array, shape (..., 12)
        Eq. (16) order with (φ̇, θ̇, ψ̇) in slots 1, 3, 5, rad/s.

    Returns
    -------
    ndarray, shape (..., 12)
        The same state with (p, q, r) in slots 1, 3, 5: the initial state of an ``"exact"`` run
        that starts with the given Euler-angle rates.
    """
    x = _as_batch(x, 12, "x").copy()
    rates = body_rates_from_euler_rates(x[..., 0], x[..., 2], x[..., 1], x[..., 3], x[..., 5])
    x[..., 1], x[..., 3], x[..., 5] = rates
    return x


def to_euler_rates(x: np.ndarray) -> np.ndarray:
    """Inverse of :func:`to_body_rates`: body rates in slots 1, 3, 5 turned into Euler rates.

    Raises
    ------
    GimbalLockError
        If some |cos θ| < :data:`MIN_COS_THETA`.
    """
    x = _as_batch(x, 12, "x").copy()
    rates = euler_rates_from_body_rates(x[..., 0], x[..., 2], x[..., 1], x[..., 3], x[..., 5])
    x[..., 1], x[..., 3], x[..., 5] = rates
    return x


def hover_dynamics(x: np.ndarray, u1: float | np.ndarray, params: QuadParams) -> np.ndarray:
    """ẋ of the decoupled hover model, eq. (18): d/dt (z, ż) = (ż, g − U1/m).

    Parameters
    ----------
    x : array, shape (2,) or (N, 2)
        (z m, ż m/s), z positive down.
    u1 : float or array of shape () or (N,)
        Collective thrust, N.
    params : QuadParams
        Vehicle.

    Returns
    -------
    ndarray, same shape as ``x``
    """
    x = _as_batch(x, 2, "x")
    z_dot, z_ddot = hover_rhs(x[..., 0], x[..., 1], np.asarray(u1, dtype=float), params)
    return np.stack(np.broadcast_arrays(z_dot, z_ddot), axis=-1)


def hover_state(params: QuadParams) -> tuple[np.ndarray, np.ndarray]:
    """The hover equilibrium: 12-state of zeros and inputs (m g, 0, 0, 0)."""
    return np.zeros(12), np.array([params.hover_thrust, 0.0, 0.0, 0.0])


def mixing_matrix(params: QuadParams) -> np.ndarray:
    """M with (U1, U2, U3, U4) = M · (Ω1², Ω2², Ω3², Ω4²) (DESIGN.md section 4)."""
    b, d = params.b, params.d
    return np.array(
        [
            [b, b, b, b],
            [0.0, -b, 0.0, b],
            [b, 0.0, -b, 0.0],
            [-d, d, -d, d],
        ]
    )


def rotor_inputs(omega: np.ndarray, params: QuadParams) -> tuple[np.ndarray, np.ndarray]:
    """Inputs and relative rotor speed from rotor speeds.

    Parameters
    ----------
    omega : array, shape (..., 4)
        Rotor speeds Ω1..Ω4, rad/s (non-negative).
    params : QuadParams

    Returns
    -------
    U : ndarray, shape (..., 4)
        (U1, U2, U3, U4) in N, N, N, N·m.
    omega_r : ndarray, shape (...)
        Ω_r = −(Ω1 − Ω2 + Ω3 − Ω4), eq. (6) as printed, rad/s. The spin directions that the
        signs of U4 imply (rotors 1, 3 about +z, 2, 4 about −z, body axes) give the rotors a net
        angular momentum Jr (Ω1 − Ω2 + Ω3 − Ω4) along +z, the opposite sign; pass ``-omega_r``
        for the spin-consistent gyroscopic term (``quadanalysis.xval`` quantifies both).
    """
    omega = _as_batch(omega, 4, "omega")
    if np.any(omega < 0.0):
        raise ValueError("rotor speeds omega must be non-negative")
    squares = omega**2
    inputs = squares @ mixing_matrix(params).T
    omega_r = -(omega[..., 0] - omega[..., 1] + omega[..., 2] - omega[..., 3])
    return inputs, omega_r


def rotor_speeds(inputs: np.ndarray, params: QuadParams) -> np.ndarray:
    """Rotor speeds that produce the inputs (inverse of :func:`rotor_inputs`).

    Raises
    ------
    ValueError
        If the inputs need a negative Ω² for some rotor (no non-negative rotor speeds make them).
    """
    inputs = _as_batch(inputs, 4, "inputs")
    squares = inputs @ np.linalg.inv(mixing_matrix(params)).T
    tolerance = 1e-12 * np.maximum(1.0, np.abs(squares).max(axis=-1, keepdims=True))
    if np.any(squares < -tolerance):
        worst = float(squares.min())
        raise ValueError(
            f"inputs need a negative squared rotor speed ({worst:.4g} rad^2/s^2): "
            "no non-negative rotor speeds produce them"
        )
    return np.sqrt(np.clip(squares, 0.0, None))


def full_nlsys(
    params: QuadParams, omega_r: float = 0.0, name: str = "quadrotor", kinematics: str = "paper"
) -> Any:
    """The 6-DOF model as a python-control ``NonlinearIOSystem`` (outputs: the full state).

    python-control's ``linearize``, ``find_eqpt`` and ``input_output_response`` then apply.
    ``kinematics`` is as in :func:`full_dynamics`; in ``"exact"`` mode the state names of slots
    1, 3, 5 are ``p``, ``q``, ``r`` and an update at θ near ±90° raises :class:`GimbalLockError`.
    """
    import control

    check_kinematics(kinematics)

    def update(t: float, x: np.ndarray, u: np.ndarray, _params: dict) -> np.ndarray:
        return full_dynamics(x, u, params, omega_r, kinematics)

    states = list(STATE_NAMES if kinematics == "paper" else EXACT_STATE_NAMES)

    return control.nlsys(
        update,
        None,
        inputs=list(INPUT_NAMES),
        states=states,
        outputs=states,
        name=name,
    )


def hover_nlsys(params: QuadParams, name: str = "hover") -> Any:
    """The hover model eq. (18) as a python-control ``NonlinearIOSystem``: input U1 (N),
    states (z, ż), outputs z (m, down) and altitude h = −z (m)."""
    import control

    def update(t: float, x: np.ndarray, u: np.ndarray, _params: dict) -> np.ndarray:
        return np.array([x[1], params.g - u[0] / params.m])

    def output(t: float, x: np.ndarray, u: np.ndarray, _params: dict) -> np.ndarray:
        return np.array([x[0], -x[0]])

    return control.nlsys(
        update, output, inputs=["U1"], states=list(HOVER_STATE_NAMES), outputs=["z", "h"],
        name=name,
    )  # fmt: skip
