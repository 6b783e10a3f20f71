"""python-control systems of the models linearized at hover.

The hover model eq. (18) linearized at U1 = m g is a double integrator: with the thrust deviation
δU1 = U1 − m g as input, z̈ = −δU1/m. The 12-state linearization of eqs (8)-(10), (13)-(15) at
hover is computed analytically here; the tests compare it with ``control.linearize`` of the
``nlsys`` and with a finite-difference Jacobian of :func:`quadanalysis.model.full_dynamics`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from quadanalysis.model import HOVER_STATE_NAMES, INPUT_NAMES, STATE_NAMES
from quadanalysis.params import QuadParams

if TYPE_CHECKING:
    import control

__all__ = [
    "hover_system",
    "full_system",
    "hover_transfer_function",
    "altitude_plant",
]

_OUTPUTS = ("z", "altitude")


def hover_system(params: QuadParams, output: str = "both") -> control.StateSpace:
    """Hover model eq. (18) linearized at U1 = m g.

    Parameters
    ----------
    params : QuadParams
    output : {"z", "altitude", "both"}
        ``"z"``: y = z (m, down); ``"altitude"``: y = h = −z (m, up); ``"both"``: (z, h).

    Returns
    -------
    control.StateSpace
        States (z, ż); input δU1 = U1 − m g (N); A = [[0, 1], [0, 0]], B = [0, −1/m]ᵀ.

    Examples
    --------
    >>> sys = hover_system(QuadParams(), output="altitude")
    >>> sys.B.ravel().round(4).tolist()  # dz_dot/dt = -dU1/m: more thrust climbs
    [0.0, -1.5385]
    >>> sys.poles().tolist()  # a double integrator: not asymptotically stable
    [0j, 0j]
    """
    rows = {"z": [1.0, 0.0], "altitude": [-1.0, 0.0]}
    if output == "both":
        names = list(_OUTPUTS)
    elif output in rows:
        names = [output]
    else:
        raise ValueError(f"output={output!r} is invalid (allowed: z, altitude, both)")
    a = np.array([[0.0, 1.0], [0.0, 0.0]])
    b = np.array([[0.0], [-1.0 / params.m]])
    c = np.array([rows[name] for name in names])
    d = np.zeros((len(names), 1))
    import control

    return control.ss(
        a, b, c, d, states=list(HOVER_STATE_NAMES), inputs=["dU1"], outputs=names, name="hover"
    )


def full_system(params: QuadParams, omega_r: float = 0.0) -> control.StateSpace:
    """12-state model linearized at hover (all angles, rates and velocities zero, U1 = m g).

    Derived by hand from eqs (8)-(10), (13)-(15): the only couplings at hover are gravity
    tilting the thrust (ẍ = −g θ, ÿ = g φ) and, for Ω_r ≠ 0, the gyroscopic terms
    (φ̈ ∋ −a2 Ω_r θ̇, θ̈ ∋ a4 Ω_r φ̇). Inputs are deviations from (m g, 0, 0, 0).

    Parameters
    ----------
    params : QuadParams
    omega_r : float
        Relative rotor speed Ω_r at the operating point, rad/s (0 for equal rotor speeds).

    Returns
    -------
    control.StateSpace
        12 states (eq. (16) order), 4 inputs, outputs = states.
    """
    p = params
    a = np.zeros((12, 12))
    for position in (0, 2, 4, 6, 8, 10):
        a[position, position + 1] = 1.0
    a[1, 3] = -p.a2 * omega_r
    a[3, 1] = p.a4 * omega_r
    a[9, 2] = -p.g  # ẍ = −(U1/m) cφ cψ sθ → −g θ
    a[11, 0] = p.g  # ÿ = (U1/m) cψ sφ → g φ
    b = np.zeros((12, 4))
    b[1, 1] = p.b1
    b[3, 2] = p.b2
    b[5, 3] = p.b3
    b[7, 0] = -1.0 / p.m
    import control

    return control.ss(
        a,
        b,
        np.eye(12),
        np.zeros((12, 4)),
        states=list(STATE_NAMES),
        inputs=[f"d{name}" for name in INPUT_NAMES],
        outputs=list(STATE_NAMES),
        name="quadrotor_hover",
    )


def hover_transfer_function(params: QuadParams, output: str = "z") -> control.TransferFunction:
    """Transfer function δU1 → output of the hover linearization: −1/(m s²) for z,
    +1/(m s²) for altitude."""
    if output not in _OUTPUTS:
        raise ValueError(f"output={output!r} is invalid (allowed: z, altitude)")
    # Built from the closed form, not ss2tf: ss2tf leaves a round-off s-term in the numerator
    # (a spurious zero near 7e15 rad/s).
    sign = -1.0 if output == "z" else 1.0
    import control

    return control.tf(
        [sign / params.m], [1.0, 0.0, 0.0], inputs=["dU1"], outputs=[output], name="hover"
    )


def altitude_plant(params: QuadParams) -> control.TransferFunction:
    """The plant as the PID loop of eq. (19) sees it, G(s) = 1/(m s²).

    With e = z − z_d and U1 = m g + u_pid, the loop u_pid → z is −1/(m s²) and the controller
    acts on +e, so the negative-feedback loop transfer is L(s) = C(s)·1/(m s²) with
    C(s) = Kd s + Kp + Ki/s; its characteristic polynomial is m s³ + Kd s² + Kp s + Ki.
    This is −G_z(s), i.e. the altitude output of :func:`hover_system`.
    """
    return hover_transfer_function(params, "altitude")
