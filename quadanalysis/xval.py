"""Independent cross-check of the 6-DOF model against RotorPy's ``Multirotor``.

RotorPy (Folk et al., University of Pennsylvania; PyPI ``rotorpy``, the optional extra ``xval``
of this package) is a multirotor simulator written independently of the paper. With its
aerodynamics off (``aero=False``) its rigid body is Newton-Euler with rotor thrusts k_η Ω² along
the body z axis and rotor reaction torques k_m Ω². This module maps the paper's model onto it
and measures what agrees and what genuinely differs; :func:`cross_check` returns every number as
a :class:`CrossCheck`.

Conventions (ours → RotorPy), see :func:`conventions`:

- World: ours is NED (z down, eq. (15)); RotorPy's is z up (gravity along −z). We take RotorPy's
  world axes as (north, west, up): v_rotorpy = F v_ned with F = diag(1, −1, −1), a rotation by
  π about x.
- Body: ours is FRD (x to rotor 1, z down: the paper's "z-axis pointing towards the ground");
  RotorPy's is FLU (thrust along +z). For the "+" layout v_rotorpy = F v_frd; for an "X" vehicle
  whose rotor 1 sits at the angle α from the RotorPy body x axis (α = 45° for the Crazyflie) the
  "+" frame is the X frame turned by α about z: v_rotorpy = Rz(α) F v_frd =: B v_frd. This is
  exact only if the inertia is the same in both frames (Ixx = Iyy for a turn by 45°).
- Attitude: R_rotorpy = F R_zyx(φ, θ, ψ) Bᵀ, stored by RotorPy as a scalar-last quaternion
  [x, y, z, w] (scipy's ``Rotation.as_quat`` order). For the "+" layout this is the ZYX rotation
  of (φ, −θ, −ψ), because F Rx(φ) F = Rx(φ), F Ry(θ) F = Ry(−θ), F Rz(ψ) F = Rz(−ψ).
- Body rates: ω_rotorpy = B (p, q, r); in the paper's model (p, q, r) are the rate slots 1, 3, 5
  of eq. (16) (Euler rates taken as body rates, or body rates with ``kinematics="exact"``).
- Rotors (FRD, from the signs of U2, U3 in DESIGN.md section 4): rotor 1 front (+x), 2 right
  (+y), 3 rear, 4 left, all at the arm length l. In RotorPy's FLU: r1 = (l, 0, 0),
  r2 = (0, −l, 0), r3 = (−l, 0, 0), r4 = (0, l, 0), then turned by α.
- Spin: U4 = d(−Ω1² + Ω2² − Ω3² + Ω4²) is the sum of rotor reaction torques about the FRD z axis,
  each opposite its rotor's spin, so rotors 1, 3 spin about +z_FRD (clockwise seen from above)
  and 2, 4 about −z_FRD. RotorPy's ``rotor_directions`` s_i put the reaction torque s_i k_m Ω²
  on +z_FLU, i.e. a spin about −z_FLU = +z_FRD for s_i = +1: s = (1, −1, 1, −1), and
  Mz_rotorpy = −U4 (z flips).
- Coefficients: k_eta = b (N·s²), k_m = d (N·m·s²), mass, inertias and g = 9.81 m/s² alike.

What genuinely differs, and is measured rather than hidden:

- RotorPy has no rotor gyroscopic term: the model is compared with Jr = 0, and the size of the
  term at the vehicle's own Jr is reported (:class:`AccelerationCheck`).
- Eq. (6) gives Ω_r = −(Ω1 − Ω2 + Ω3 − Ω4), but with the spin directions its own U4 implies the
  rotors' angular momentum along +z_FRD is Jr (Ω1 − Ω2 + Ω3 − Ω4), which is what the term
  ω × [0, 0, Jr Ω_r] of eq. (5) needs: the printed Ω_r has the opposite sign. Both signs are
  compared with an explicit body-plus-rotors Newton-Euler reference.
- The paper takes Euler-angle rates as body rates; RotorPy integrates the attitude exactly. The
  drift of φ, θ, ψ over an open-loop three-axis run is reported (:class:`TrajectoryCheck`).

RotorPy is imported lazily: the package works without it, and :func:`rotorpy_available` says
whether the cross-check can run.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from quadanalysis.attitude import PDAttitude
from quadanalysis.controllers.pid import PID
from quadanalysis.model import full_dynamics, rotor_inputs, rotor_speeds
from quadanalysis.params import QuadParams
from quadanalysis.simulate import FullPlant, simulate

if TYPE_CHECKING:
    from scipy.spatial.transform import Rotation

__all__ = [
    "INSTALL_HINT",
    "RotorPyUnavailable",
    "rotorpy_available",
    "rotorpy_version",
    "FLIP",
    "SPIN_DIRECTIONS",
    "Vehicle",
    "os4_vehicle",
    "crazyflie_vehicle",
    "rotorpy_quad_params",
    "params_from_quad_params",
    "to_rotorpy_state",
    "from_rotorpy_state",
    "conventions",
    "AccelerationCheck",
    "TrajectoryCheck",
    "PIDLoopCheck",
    "VehicleCheck",
    "CrossCheck",
    "acceleration_check",
    "trajectory_check",
    "pid_loop_check",
    "cross_check",
]

#: How to get the optional dependency.
INSTALL_HINT = 'pip install "quadanalysis[xval]"  (installs rotorpy)'

#: diag(1, −1, −1) = Rx(π): NED → RotorPy's z-up world, FRD → FLU body.
FLIP = np.diag([1.0, -1.0, -1.0])

#: RotorPy ``rotor_directions`` of the paper's rotors 1..4 (module docstring, "Spin").
SPIN_DIRECTIONS = np.array([1.0, -1.0, 1.0, -1.0])

#: Rotor positions in the paper's FRD body frame per unit arm length (rotor 1 front, 2 right).
_ROTORS_FRD = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])

#: Tolerances of the adaptive integrations on both sides: tight enough that the comparison
#: measures the models, not the integrators.
_INTEGRATOR = {"method": "DOP853", "rtol": 1e-11, "atol": 1e-12}

_OS4_MASS = QuadParams().m


class RotorPyUnavailable(ImportError):
    """RotorPy is not installed (or does not import); the message says how to get it."""


def _rotorpy() -> Any:
    try:
        return importlib.import_module("rotorpy")
    except Exception as error:  # a broken install counts as unavailable, with its reason
        raise RotorPyUnavailable(
            f"the cross-check needs RotorPy ({type(error).__name__}: {error}); {INSTALL_HINT}"
        ) from error


def rotorpy_available() -> bool:
    """True if RotorPy imports, so that :func:`cross_check` can run."""
    try:
        _rotorpy()
        importlib.import_module("rotorpy.vehicles.multirotor")
    except Exception:
        return False
    return True


def rotorpy_version() -> str | None:
    """The installed RotorPy version, or None."""
    from importlib import metadata

    try:
        return metadata.version("rotorpy")
    except metadata.PackageNotFoundError:
        return None


# ---------------------------------------------------------------- frames and vehicles


def _rz(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _body_map(frame_yaw: float) -> np.ndarray:
    """B with v_rotorpy_body = B v_frd (module docstring)."""
    return _rz(frame_yaw) @ FLIP


@dataclass(frozen=True)
class Vehicle:
    """A vehicle in both models.

    Attributes
    ----------
    name : str
    params : QuadParams
        The paper's model of it (Jr as the vehicle has it: RotorPy ignores it).
    frame_yaw : float
        α, rad: angle of rotor 1 from RotorPy's body x axis (0 for "+", π/4 for the Crazyflie).
    quad_params : dict
        RotorPy's parameter dict (aerodynamic coefficients zero).
    """

    name: str
    params: QuadParams
    frame_yaw: float
    quad_params: dict[str, Any]

    @property
    def layout(self) -> str:
        """Rotor layout: "+" when rotor 1 is on RotorPy's body x axis, else "X"."""
        return "+" if abs(self.frame_yaw) < 1e-12 else "X"

    @property
    def body_map(self) -> np.ndarray:
        """B: v_rotorpy_body = B v_frd."""
        return _body_map(self.frame_yaw)


def rotorpy_quad_params(
    params: QuadParams,
    frame_yaw: float = 0.0,
    *,
    rotor_speed_max: float | None = None,
    tau_m: float = 0.03,
) -> dict[str, Any]:
    """RotorPy ``quad_params`` for the paper's vehicle.

    Parameters
    ----------
    params : QuadParams
        Vehicle (Jr is not representable in RotorPy and is left out).
    frame_yaw : float
        α, rad: rotor 1's angle from RotorPy's body x axis (0: the paper's "+" layout).
    rotor_speed_max : float, optional
        RotorPy clips rotor speeds to this, rad/s; default 10 × hover speed (no clipping in the
        cross-check: the paper's runs have no limits).
    tau_m : float
        RotorPy's motor time constant, s. Irrelevant here: the cross-check sets the rotor-speed
        state equal to the command, which makes RotorPy's rotor-speed derivative exactly zero.

    Returns
    -------
    dict
        Keys as RotorPy's ``crazyflie_params.quad_params``.
    """
    body = _body_map(frame_yaw)
    inertia = body @ np.diag([params.Ixx, params.Iyy, params.Izz]) @ body.T
    positions = params.l * _ROTORS_FRD @ body.T
    if rotor_speed_max is None:
        rotor_speed_max = 10.0 * params.hover_rotor_speed
    return {
        "mass": params.m,
        "Ixx": float(inertia[0, 0]),
        "Iyy": float(inertia[1, 1]),
        "Izz": float(inertia[2, 2]),
        "Ixy": float(inertia[0, 1]),
        "Ixz": float(inertia[0, 2]),
        "Iyz": float(inertia[1, 2]),
        "num_rotors": 4,
        "rotor_pos": {f"r{i + 1}": positions[i] for i in range(4)},
        "rotor_directions": SPIN_DIRECTIONS.copy(),
        "rI": np.zeros(3),
        "c_Dx": 0.0,
        "c_Dy": 0.0,
        "c_Dz": 0.0,
        "k_eta": params.b,
        "k_m": params.d,
        "k_d": 0.0,
        "k_z": 0.0,
        "k_h": 0.0,
        "k_flap": 0.0,
        "tau_m": tau_m,
        "rotor_speed_min": 0.0,
        "rotor_speed_max": float(rotor_speed_max),
        "motor_noise_std": 0.0,
    }


def params_from_quad_params(
    quad_params: dict[str, Any], g: float = 9.81, rtol: float = 1e-9
) -> tuple[QuadParams, float]:
    """The paper's model of a RotorPy quadrotor, and its frame angle α.

    Parameters
    ----------
    quad_params : dict
        RotorPy parameters of a four-rotor vehicle.
    g : float
        Gravity, m/s² (RotorPy's is 9.81).
    rtol : float
        Relative tolerance of the geometry checks.

    Returns
    -------
    (QuadParams, float)
        Jr = 0 (RotorPy has no rotor inertia); α in rad.

    Raises
    ------
    ValueError
        If the vehicle is not the paper's layout in a frame turned about z: four rotors in the
        body plane at one radius, 90° apart in the paper's order, spins (1, −1, 1, −1), and an
        inertia that is diagonal in the turned frame.
    """
    if quad_params.get("num_rotors") != 4:
        raise ValueError(f"num_rotors={quad_params.get('num_rotors')!r}: the paper's model has 4")
    positions = np.array(
        [np.asarray(quad_params["rotor_pos"][k], float) for k in quad_params["rotor_pos"]]
    )
    arm = float(np.linalg.norm(positions[0]))
    frame_yaw = math.atan2(positions[0, 1], positions[0, 0])
    body = _body_map(frame_yaw)
    expected = arm * _ROTORS_FRD @ body.T
    if not np.allclose(positions, expected, rtol=0.0, atol=rtol * arm):
        raise ValueError(
            "rotor_pos is not the paper's layout (rotor 1 front, 2 right, 3 rear, 4 left at one "
            f"arm length) turned about z: got {positions.tolist()}"
        )
    spins = np.asarray(quad_params["rotor_directions"], float)
    if not np.array_equal(spins, SPIN_DIRECTIONS):
        raise ValueError(
            f"rotor_directions={spins.tolist()}: the paper's U4 needs {SPIN_DIRECTIONS.tolist()}"
        )
    inertia = np.array(
        [
            [quad_params["Ixx"], quad_params["Ixy"], quad_params["Ixz"]],
            [quad_params["Ixy"], quad_params["Iyy"], quad_params["Iyz"]],
            [quad_params["Ixz"], quad_params["Iyz"], quad_params["Izz"]],
        ],
        dtype=float,
    )
    inertia_frd = body.T @ inertia @ body
    off_diagonal = inertia_frd - np.diag(np.diag(inertia_frd))
    if np.abs(off_diagonal).max() > rtol * np.abs(inertia_frd).max():
        raise ValueError(
            "the inertia is not diagonal in the '+' frame (an X vehicle needs Ixx = Iyy)"
        )
    diagonal = np.diag(inertia_frd)
    params = QuadParams(
        m=float(quad_params["mass"]),
        g=g,
        l=arm,
        Ixx=float(diagonal[0]),
        Iyy=float(diagonal[1]),
        Izz=float(diagonal[2]),
        Jr=0.0,
        b=float(quad_params["k_eta"]),
        d=float(quad_params["k_m"]),
    )
    return params, frame_yaw


def os4_vehicle(params: QuadParams | None = None) -> Vehicle:
    """The paper's vehicle (default OS4, "+" layout) built into RotorPy."""
    params = QuadParams() if params is None else params
    return Vehicle("os4", params, 0.0, rotorpy_quad_params(params))


def crazyflie_vehicle() -> Vehicle:
    """RotorPy's own Crazyflie 2.0 ("X" layout), aerodynamics off, in the paper's model.

    Raises
    ------
    RotorPyUnavailable
        Without RotorPy.
    """
    _rotorpy()
    from rotorpy.vehicles.crazyflie_params import quad_params

    params, frame_yaw = params_from_quad_params(quad_params)
    rotorpy_params = dict(quad_params)
    for key in ("c_Dx", "c_Dy", "c_Dz", "k_d", "k_z", "k_h", "k_flap", "motor_noise_std"):
        rotorpy_params[key] = 0.0
    return Vehicle("crazyflie", params, frame_yaw, rotorpy_params)


def _rotation_class() -> type[Rotation]:
    # imported when used: the report's main process imports this module only to ask whether
    # RotorPy is there, and scipy.spatial with scipy.integrate is 0.4 s of its start-up
    from scipy.spatial.transform import Rotation

    return Rotation


def _rotation_ned(phi: Any, theta: Any, psi: Any) -> Rotation:
    return _rotation_class().from_euler("ZYX", np.stack([psi, theta, phi], axis=-1))


def to_rotorpy_state(x: np.ndarray, vehicle: Vehicle, omega: np.ndarray) -> dict[str, np.ndarray]:
    """RotorPy's state dict for a 12-state of the paper's model.

    Parameters
    ----------
    x : array, shape (12,)
        Eq. (16) order with *body* rates (p, q, r) in slots 1, 3, 5 (rad/s).
    vehicle : Vehicle
    omega : array, shape (4,)
        Rotor speeds of rotors 1..4, rad/s (RotorPy's rotor-speed state).

    Returns
    -------
    dict
        ``x``, ``v`` (m, m/s, z-up world), ``q`` ([x, y, z, w]), ``w`` (rad/s, RotorPy body),
        ``wind`` (zero), ``rotor_speeds`` (rad/s).
    """
    x = np.asarray(x, dtype=float)
    body = vehicle.body_map
    rotation = FLIP @ _rotation_ned(x[0], x[2], x[4]).as_matrix() @ body.T
    return {
        "x": FLIP @ x[[8, 10, 6]],
        "v": FLIP @ x[[9, 11, 7]],
        "q": _rotation_class().from_matrix(rotation).as_quat(),
        "w": body @ x[[1, 3, 5]],
        "wind": np.zeros(3),
        "rotor_speeds": np.array(omega, dtype=float),
    }


def from_rotorpy_state(state: dict[str, np.ndarray], vehicle: Vehicle) -> np.ndarray:
    """The paper's 12-state of a RotorPy state: Euler angles (ZYX, rad), *body* rates (FRD,
    rad/s) in slots 1, 3, 5, NED position (m) and velocity (m/s)."""
    body = vehicle.body_map
    rotation_class = _rotation_class()
    rotation = FLIP @ rotation_class.from_quat(state["q"]).as_matrix() @ body
    psi, theta, phi = rotation_class.from_matrix(rotation).as_euler("ZYX")
    rates = body.T @ np.asarray(state["w"], float)
    position = FLIP @ np.asarray(state["x"], float)
    velocity = FLIP @ np.asarray(state["v"], float)
    return np.array(
        [phi, rates[0], theta, rates[1], psi, rates[2], position[2], velocity[2],
         position[0], velocity[0], position[1], velocity[1]]
    )  # fmt: skip


def conventions() -> list[dict[str, str]]:
    """The conventions mapping as rows (quantity, ours, RotorPy), for reports."""
    return [
        {"quantity": "world frame", "ours": "NED, z down (eq. 15)",
         "rotorpy": "z up; taken as (north, west, up): v = diag(1, −1, −1) v_ned"},
        {"quantity": "body frame", "ours": "FRD, x to rotor 1, z down",
         "rotorpy": "FLU: v = Rz(α) diag(1, −1, −1) v_frd (α = 0 for '+', 45° for 'x')"},
        {"quantity": "attitude", "ours": "ZYX Euler angles (φ, θ, ψ), eq. (16)",
         "rotorpy": "scalar-last quaternion [x, y, z, w] of diag(1, −1, −1) R_zyx Bᵀ; "
                    "'+' layout: ZYX angles (φ, −θ, −ψ)"},
        {"quantity": "body rates", "ours": "slots 1, 3, 5 of eq. (16) (p, q, r)",
         "rotorpy": "ω = B (p, q, r)"},
        {"quantity": "rotor positions", "ours": "1 front, 2 right, 3 rear, 4 left at l",
         "rotorpy": "r1 (l, 0, 0), r2 (0, −l, 0), r3 (−l, 0, 0), r4 (0, l, 0), turned by α"},
        {"quantity": "spin directions", "ours": "from U4: 1, 3 about +z_FRD; 2, 4 about −z_FRD",
         "rotorpy": "rotor_directions (1, −1, 1, −1)"},
        {"quantity": "thrust factor", "ours": "b (N·s²)", "rotorpy": "k_eta = b"},
        {"quantity": "drag factor", "ours": "d (N·m·s²)", "rotorpy": "k_m = d"},
        {"quantity": "yaw input", "ours": "U4 about +z_FRD", "rotorpy": "Mz = −U4 (about +z up)"},
        {"quantity": "rotor inertia", "ours": "Jr, Ω_r of eq. (6)", "rotorpy": "none"},
        {"quantity": "Ω_r sign", "ours": "eq. (6): −(Ω1 − Ω2 + Ω3 − Ω4)",
         "rotorpy": "spins imply +(Ω1 − Ω2 + Ω3 − Ω4): opposite"},
        {"quantity": "kinematics", "ours": "paper: Euler rates = body rates; or exact",
         "rotorpy": "exact (quaternion)"},
    ]  # fmt: skip


# ---------------------------------------------------------------- results


@dataclass(frozen=True)
class AccelerationCheck:
    """Translational and angular accelerations, ours against RotorPy, at random states.

    Attributes
    ----------
    n_states : int
    translational_error : float
        max |a_ours − a_rotorpy| over states and axes, m/s² (model with Jr = 0).
    angular_error : float
        max |ω̇_ours − ω̇_rotorpy|, rad/s² (Jr = 0).
    translational_scale, angular_scale : float
        max |a| (m/s²) and max |ω̇| (rad/s²) among the states: what the errors compare with.
    gyroscopic_max : float
        max |gyroscopic term| at the vehicle's Jr (kg·m²), rad/s²: what RotorPy leaves out.
    gyroscopic_relative : float
        gyroscopic_max / angular_scale.
    omega_r_sign : int
        −1: eq. (6)'s Ω_r is the opposite of the rotors' spin-consistent relative speed.
    spin_consistent_error : float
        max |ω̇_ours(Ω_r = +(Ω1 − Ω2 + Ω3 − Ω4)) − ω̇ of an explicit body-plus-rotors
        Newton-Euler model|, rad/s².
    paper_sign_error : float
        The same with eq. (6)'s Ω_r: twice the gyroscopic term, rad/s².
    """

    n_states: int
    translational_error: float
    angular_error: float
    translational_scale: float
    angular_scale: float
    rotor_inertia: float
    gyroscopic_max: float
    gyroscopic_relative: float
    omega_r_sign: int
    spin_consistent_error: float
    paper_sign_error: float


@dataclass(frozen=True)
class TrajectoryCheck:
    """An open-loop run from level rest with constant rotor speeds.

    Attributes
    ----------
    name : str
        "roll", "pitch", "yaw" or "three-axis".
    duration : float
        s.
    inputs : tuple of float
        (U1 N, U2 N, U3 N, U4 N·m), held.
    attitude_error_exact, attitude_error_paper : float
        max over the samples of the rotation angle between our attitude (``"exact"`` /
        ``"paper"`` kinematics) and RotorPy's, rad.
    position_error_exact, position_error_paper : float
        max |position difference|, m.
    rate_error : float
        max |body-rate difference|, rad/s (the same in both kinematics: eqs (8)-(10)).
    final_euler : tuple of float
        RotorPy's (φ, θ, ψ) at the end, rad.
    drift : tuple of float
        (φ, θ, ψ) of the paper's kinematics minus the exact ones at the end, rad.
    gyroscopic_drift : float
        Rotation angle at the end between our exact-kinematics run with the vehicle's Jr (eq.
        (6) sign) and with Jr = 0, rad (0 when Jr = 0).
    """

    name: str
    duration: float
    inputs: tuple[float, ...]
    attitude_error_exact: float
    attitude_error_paper: float
    position_error_exact: float
    position_error_paper: float
    rate_error: float
    final_euler: tuple[float, ...]
    drift: tuple[float, ...]
    gyroscopic_drift: float


@dataclass(frozen=True)
class PIDLoopCheck:
    """The altitude PID of eq. (19) closing the loop on RotorPy's vehicle and on ours.

    Attributes
    ----------
    climb : float
        Altitude step, m (z_d = −climb from hover at z = 0).
    duration, sample_time : float
        s.
    gains : tuple of float
        (Kp N/m, Ki N/(m·s), Kd N·s/m): Table 1 scaled by m / 0.65 kg, which keeps the closed
        loop m s³ + Kd s² + Kp s + Ki of the paper's vehicle.
    initial_attitude : tuple of float
        (φ, θ, ψ) at t = 0, rad; when not level, a :class:`~quadanalysis.attitude.PDAttitude`
        stabilizer closes the attitude loops on both sides.
    altitude_error_exact, altitude_error_paper : float
        max |h_ours − h_rotorpy| over the samples, m (our 6-DOF plant, ``"exact"`` / ``"paper"``
        kinematics, engine RK4 at 1 ms).
    attitude_error_exact, attitude_error_paper : float
        max rotation angle between the attitudes, rad.
    final_altitude : float
        RotorPy's altitude at the end, m.
    peak_rotor_speed, rotor_speed_max : float
        rad/s; ``clipped`` says whether RotorPy's limit was reached (then the runs differ by
        design).
    """

    climb: float
    duration: float
    sample_time: float
    gains: tuple[float, ...]
    initial_attitude: tuple[float, ...]
    altitude_error_exact: float
    altitude_error_paper: float
    attitude_error_exact: float
    attitude_error_paper: float
    final_altitude: float
    peak_rotor_speed: float
    rotor_speed_max: float
    clipped: bool


@dataclass(frozen=True)
class VehicleCheck:
    """All checks on one vehicle."""

    name: str
    layout: str
    frame_yaw: float
    params: dict[str, float]
    acceleration: AccelerationCheck
    trajectories: tuple[TrajectoryCheck, ...]
    pid: tuple[PIDLoopCheck, ...]

    def trajectory(self, name: str) -> TrajectoryCheck:
        """The trajectory check called ``name``."""
        for item in self.trajectories:
            if item.name == name:
                return item
        raise KeyError(name)


@dataclass(frozen=True)
class CrossCheck:
    """The cross-check against RotorPy (:func:`cross_check`)."""

    rotorpy_version: str
    seed: int
    conventions: tuple[dict[str, str], ...]
    vehicles: tuple[VehicleCheck, ...]

    def vehicle(self, name: str) -> VehicleCheck:
        """The checks of the vehicle called ``name``."""
        for item in self.vehicles:
            if item.name == name:
                return item
        raise KeyError(name)

    def to_dict(self) -> dict[str, Any]:
        """Plain data (dicts, lists, floats) for JSON and templates."""
        return _plain(asdict(self))


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {key: _plain(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(item) for item in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


# ---------------------------------------------------------------- accelerations


def _multirotor(vehicle: Vehicle) -> Any:
    _rotorpy()
    from rotorpy.vehicles.multirotor import Multirotor

    return Multirotor(
        vehicle.quad_params,
        control_abstraction="cmd_motor_speeds",
        aero=False,
        integrator_kwargs=dict(_INTEGRATOR),
    )


def _rotor_momentum_reference(x: np.ndarray, omega: np.ndarray, params: QuadParams) -> np.ndarray:
    """Body angular acceleration of the body plus four spinning rotors, written out:
    J ω̇ = M − ω × (J ω + h), h = Jr Σ s_i Ω_i e_z (FRD), with s_i the spin directions that the
    signs of U4 imply (module docstring), rad/s²."""
    inertia = np.array([params.Ixx, params.Iyy, params.Izz])
    rates = x[:, [1, 3, 5]]
    thrust = params.b * omega**2
    torque_x = params.l * (thrust[:, 3] - thrust[:, 1])
    torque_y = params.l * (thrust[:, 0] - thrust[:, 2])
    # reaction torque of each rotor opposes its spin
    torque_z = -params.d * (SPIN_DIRECTIONS * omega**2).sum(axis=1)
    moment = np.stack([torque_x, torque_y, torque_z], axis=1)
    h_rotors = np.zeros_like(rates)
    h_rotors[:, 2] = params.Jr * (SPIN_DIRECTIONS * omega).sum(axis=1)
    return (moment - np.cross(rates, inertia * rates + h_rotors)) / inertia


def _random_states(
    params: QuadParams, n: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    x = np.empty((n, 12))
    x[:, [0, 2]] = rng.uniform(-1.2, 1.2, (n, 2))  # rad, up to about 69°
    x[:, 4] = rng.uniform(-math.pi, math.pi, n)
    x[:, [1, 3, 5]] = rng.uniform(-5.0, 5.0, (n, 3))  # rad/s
    x[:, [6, 8, 10]] = rng.uniform(-10.0, 10.0, (n, 3))  # m
    x[:, [7, 9, 11]] = rng.uniform(-3.0, 3.0, (n, 3))  # m/s
    omega = params.hover_rotor_speed * rng.uniform(0.5, 1.5, (n, 4))
    return x, omega


def acceleration_check(
    vehicle: Vehicle, n_states: int = 40, rng: np.random.Generator | None = None
) -> AccelerationCheck:
    """Accelerations of the 6-DOF model (eqs (8)-(10), (13)-(15)) against RotorPy's.

    Parameters
    ----------
    vehicle : Vehicle
    n_states : int
        Random states and rotor speeds: φ, θ uniform in ±1.2 rad, ψ in ±π, body rates in
        ±5 rad/s, positions ±10 m, velocities ±3 m/s, rotor speeds 0.5-1.5 × hover.
    rng : numpy.random.Generator, optional
        Default ``default_rng(0)``.

    Returns
    -------
    AccelerationCheck
    """
    rng = np.random.default_rng(0) if rng is None else rng
    params = vehicle.params
    rigid = params.with_changes(Jr=0.0)
    x, omega = _random_states(params, n_states, rng)
    inputs, omega_r = rotor_inputs(omega, params)
    ours = full_dynamics(x, inputs, rigid, omega_r, kinematics="exact")
    multirotor = _multirotor(vehicle)
    body = vehicle.body_map
    theirs_accel = np.empty((n_states, 3))
    theirs_angular = np.empty((n_states, 3))
    for i in range(n_states):
        state = to_rotorpy_state(x[i], vehicle, omega[i])
        derivative = multirotor.statedot(state, {"cmd_motor_speeds": omega[i]}, 0.0)
        theirs_accel[i] = FLIP @ derivative["vdot"]
        theirs_angular[i] = body.T @ derivative["wdot"]
    ours_accel = ours[:, [9, 11, 7]]
    ours_angular = ours[:, [1, 3, 5]]
    with_rotors = full_dynamics(x, inputs, params, omega_r, kinematics="exact")[:, [1, 3, 5]]
    spin_consistent = full_dynamics(x, inputs, params, -omega_r, kinematics="exact")
    reference = _rotor_momentum_reference(x, omega, params)
    angular_scale = float(np.abs(theirs_angular).max())
    gyroscopic = float(np.abs(with_rotors - ours_angular).max())
    return AccelerationCheck(
        n_states=n_states,
        translational_error=float(np.abs(ours_accel - theirs_accel).max()),
        angular_error=float(np.abs(ours_angular - theirs_angular).max()),
        translational_scale=float(np.abs(theirs_accel).max()),
        angular_scale=angular_scale,
        rotor_inertia=params.Jr,
        gyroscopic_max=gyroscopic,
        gyroscopic_relative=gyroscopic / angular_scale,
        omega_r_sign=_omega_r_sign(params),
        spin_consistent_error=float(np.abs(spin_consistent[:, [1, 3, 5]] - reference).max()),
        paper_sign_error=float(np.abs(with_rotors - reference).max()),
    )


def _omega_r_sign(params: QuadParams) -> int:
    """Sign of eq. (6)'s Ω_r relative to Σ s_i Ω_i, from one unbalanced rotor set."""
    omega = np.array([[2.0, 1.0, 1.0, 1.0]])
    _, omega_r = rotor_inputs(omega, params)
    return int(np.sign(omega_r[0] / (SPIN_DIRECTIONS @ omega[0])))


# ---------------------------------------------------------------- open-loop runs


#: Angular accelerations (φ̈, θ̈, ψ̈) of the open-loop runs, rad/s²: about 14° of roll and
#: pitch and 7° of yaw after 0.5 s, from rest.
_RUNS: dict[str, tuple[float, float, float]] = {
    "roll": (2.0, 0.0, 0.0),
    "pitch": (0.0, 2.0, 0.0),
    "yaw": (0.0, 0.0, 1.0),
    "three-axis": (2.0, 2.0, 1.0),
}


def _integrate(params: QuadParams, x0, u, omega_r, times, kinematics) -> np.ndarray:
    from scipy.integrate import solve_ivp

    sol = solve_ivp(
        lambda t, x: full_dynamics(x, u, params, omega_r, kinematics),
        (0.0, float(times[-1])),
        x0,
        t_eval=times,
        **_INTEGRATOR,
    )
    if not sol.success:
        raise RuntimeError(f"integration failed: {sol.message}")
    return sol.y.T


def _attitude_gap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angles between the attitudes of two state arrays (..., 12), rad."""
    ra = _rotation_ned(a[..., 0], a[..., 2], a[..., 4])
    rb = _rotation_ned(b[..., 0], b[..., 2], b[..., 4])
    return (ra.inv() * rb).magnitude()


def trajectory_check(
    vehicle: Vehicle, name: str, duration: float = 0.5, samples: int = 50
) -> TrajectoryCheck:
    """An open-loop run with constant rotor speeds, ours against RotorPy's.

    Parameters
    ----------
    vehicle : Vehicle
    name : {"roll", "pitch", "yaw", "three-axis"}
        Which angular accelerations (at rest) the rotor speeds produce on top of hover thrust:
        2 rad/s² of roll and/or pitch, 1 rad/s² of yaw.
    duration : float
        s.
    samples : int
        RotorPy ``step`` calls (each integrates duration / samples with DOP853 at rtol 1e-11).

    Returns
    -------
    TrajectoryCheck
    """
    params = vehicle.params
    rigid = params.with_changes(Jr=0.0)
    accel = np.array(_RUNS[name])
    inputs = np.array(
        [params.hover_thrust, accel[0] / params.b1, accel[1] / params.b2, accel[2] / params.b3]
    )
    omega = rotor_speeds(inputs, params)
    _, omega_r = rotor_inputs(omega, params)
    times = np.linspace(0.0, duration, samples + 1)
    x0 = np.zeros(12)
    exact = _integrate(rigid, x0, inputs, 0.0, times, "exact")
    paper = _integrate(rigid, x0, inputs, 0.0, times, "paper")
    gyro = _integrate(params, x0, inputs, float(omega_r), times, "exact")

    multirotor = _multirotor(vehicle)
    state = to_rotorpy_state(x0, vehicle, omega)
    theirs = [from_rotorpy_state(state, vehicle)]
    for _ in range(samples):
        state = multirotor.step(state, {"cmd_motor_speeds": omega.copy()}, duration / samples)
        theirs.append(from_rotorpy_state(state, vehicle))
    theirs = np.array(theirs)

    positions = [8, 10, 6]
    drift = paper[-1, [0, 2, 4]] - exact[-1, [0, 2, 4]]
    return TrajectoryCheck(
        name=name,
        duration=duration,
        inputs=tuple(float(v) for v in inputs),
        attitude_error_exact=float(_attitude_gap(exact, theirs).max()),
        attitude_error_paper=float(_attitude_gap(paper, theirs).max()),
        position_error_exact=float(np.abs(exact[:, positions] - theirs[:, positions]).max()),
        position_error_paper=float(np.abs(paper[:, positions] - theirs[:, positions]).max()),
        rate_error=float(np.abs(exact[:, [1, 3, 5]] - theirs[:, [1, 3, 5]]).max()),
        final_euler=tuple(float(v) for v in theirs[-1, [0, 2, 4]]),
        drift=tuple(float(v) for v in drift),
        gyroscopic_drift=float(_attitude_gap(gyro[-1], exact[-1])),
    )


# ---------------------------------------------------------------- the PID closed loop


def _scaled_pid(params: QuadParams, sample_time: float, attitude: bool) -> PID:
    base = PID(QuadParams())
    scale = params.m / _OS4_MASS
    return PID(
        params,
        Kp=base.Kp * scale,
        Ki=base.Ki * scale,
        Kd=base.Kd * scale,
        dt=sample_time,
        attitude=PDAttitude(params) if attitude else None,
    )


def pid_loop_check(
    vehicle: Vehicle,
    climb: float = 1.0,
    duration: float = 5.0,
    sample_time: float = 0.01,
    initial_attitude: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> PIDLoopCheck:
    """The altitude PID loop on RotorPy's vehicle against the same loop on our 6-DOF plant.

    Parameters
    ----------
    vehicle : Vehicle
    climb : float
        Step of altitude, m.
    duration : float
        s.
    sample_time : float
        Controller sample time, s; the command is held in between on both sides (our engine:
        RK4 at 1 ms; RotorPy: one ``step`` per sample).
    initial_attitude : (float, float, float)
        (φ, θ, ψ) at t = 0, rad; a PD attitude stabilizer acts when not all zero.

    Returns
    -------
    PIDLoopCheck
    """
    params = vehicle.params
    rigid = params.with_changes(Jr=0.0)
    tilted = any(angle != 0.0 for angle in initial_attitude)
    z_d = -float(climb)

    def reference(t: Any) -> tuple[Any, Any, Any]:
        return np.full_like(t, z_d), np.zeros_like(t), np.zeros_like(t)

    x0 = np.zeros(12)
    x0[[0, 2, 4]] = initial_attitude
    ours = {}
    for kinematics in ("exact", "paper"):
        run = simulate(
            _scaled_pid(rigid, sample_time, tilted),
            reference,
            duration,
            plant=FullPlant(rigid, kinematics=kinematics),
            x0=x0,
            record_step=sample_time,
        )
        if run.diverged:
            raise RuntimeError(f"our {kinematics} closed loop diverged at {run.divergence_time} s")
        ours[kinematics] = run.state

    controller = _scaled_pid(rigid, sample_time, tilted)
    controller.reset()
    multirotor = _multirotor(vehicle)
    steps = ours["exact"].shape[0]
    limit = float(vehicle.quad_params["rotor_speed_max"])
    state = to_rotorpy_state(x0, vehicle, np.full(4, params.hover_rotor_speed))
    theirs = []
    peak = 0.0
    for k in range(steps):
        x = from_rotorpy_state(state, vehicle)
        theirs.append(x)
        command = controller(k * sample_time, x, (z_d, 0.0, 0.0))
        omega = rotor_speeds(command, params)
        peak = max(peak, float(omega.max()))
        state["rotor_speeds"] = np.clip(omega, 0.0, limit)
        state = multirotor.step(state, {"cmd_motor_speeds": omega}, sample_time)
    theirs = np.array(theirs)
    return PIDLoopCheck(
        climb=float(climb),
        duration=float(duration),
        sample_time=float(sample_time),
        gains=(controller.Kp, controller.Ki, controller.Kd),
        initial_attitude=tuple(float(v) for v in initial_attitude),
        altitude_error_exact=float(np.abs(ours["exact"][:, 6] - theirs[:, 6]).max()),
        altitude_error_paper=float(np.abs(ours["paper"][:, 6] - theirs[:, 6]).max()),
        attitude_error_exact=float(_attitude_gap(ours["exact"], theirs).max()),
        attitude_error_paper=float(_attitude_gap(ours["paper"], theirs).max()),
        final_altitude=float(-theirs[-1, 6]),
        peak_rotor_speed=peak,
        rotor_speed_max=limit,
        clipped=peak > limit,
    )


# ---------------------------------------------------------------- everything


def cross_check(
    vehicles: tuple[str, ...] = ("os4", "crazyflie"),
    n_states: int = 40,
    seed: int = 0,
    duration: float = 0.5,
    pid_duration: float = 5.0,
    pid_sample_time: float = 0.01,
    tilt: float = 0.1,
    progress: Callable[[str], None] | None = None,
) -> CrossCheck:
    """Every cross-check against RotorPy, on each vehicle.

    Parameters
    ----------
    vehicles : tuple of {"os4", "crazyflie"}
        "os4": the paper's default vehicle, "+" layout; "crazyflie": RotorPy's own, "X" layout.
    n_states : int
        Random states of :func:`acceleration_check` (≥ 1).
    seed : int
        Seed of the random states.
    duration : float
        Open-loop runs (roll, pitch, yaw, three-axis), s.
    pid_duration, pid_sample_time : float
        PID closed loops, s: a 1 m climb level (OS4; 0.5 m for the Crazyflie, whose rotors
        would otherwise saturate) and the same from φ = tilt, θ = −tilt, ψ = 2 tilt with PD
        attitude stabilization.
    tilt : float
        rad.
    progress : callable, optional
        Called with a short text before each part.

    Returns
    -------
    CrossCheck

    Raises
    ------
    RotorPyUnavailable
        Without RotorPy (:data:`INSTALL_HINT`).
    """
    _rotorpy()
    if n_states < 1:
        raise ValueError(f"n_states={n_states!r} must be at least 1")
    builders = {"os4": os4_vehicle, "crazyflie": crazyflie_vehicle}
    unknown = [name for name in vehicles if name not in builders]
    if unknown:
        raise ValueError(f"vehicles {unknown} are unknown (allowed: os4, crazyflie)")
    rng = np.random.default_rng(seed)
    checks = []
    for name in vehicles:
        vehicle = builders[name]()
        if progress:
            progress(f"{name}: accelerations")
        acceleration = acceleration_check(vehicle, n_states, rng)
        if progress:
            progress(f"{name}: open-loop runs")
        trajectories = tuple(trajectory_check(vehicle, run, duration) for run in _RUNS)
        if progress:
            progress(f"{name}: PID loops")
        climb = 1.0 if name == "os4" else 0.5
        pid = (
            pid_loop_check(vehicle, climb, pid_duration, pid_sample_time),
            pid_loop_check(vehicle, climb, pid_duration, pid_sample_time,
                           (tilt, -tilt, 2.0 * tilt)),
        )  # fmt: skip
        checks.append(
            VehicleCheck(
                name=name,
                layout=vehicle.layout,
                frame_yaw=vehicle.frame_yaw,
                params=vehicle.params.to_dict(),
                acceleration=acceleration,
                trajectories=trajectories,
                pid=pid,
            )
        )
    return CrossCheck(
        rotorpy_version=rotorpy_version() or "unknown",
        seed=seed,
        conventions=tuple(conventions()),
        vehicles=tuple(checks),
    )
