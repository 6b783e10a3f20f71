"""Model predictive altitude control: eq. (20) and section 3.2 of the paper.

The formulation is Liuping Wang's discrete MPC (*Model Predictive Control System Design and
Implementation Using MATLAB*, Springer 2009, ch. 1-3), the book the paper cites for its
condition-number remark (section 4). DESIGN.md section 5 fixes what the paper leaves open:

* Plant: the decoupled hover model (eq. (18)) ``x_m = (z, ż)``,
  ``ẋ_m = [[0, 1], [0, 0]] x_m + [0, -1/m]ᵀ (U1 - m g)``, ``y = z`` (z down, NED),
  discretised by zero-order hold at the sample time Δt. For the double integrator the ZOH
  is exact in closed form: ``A_m = [[1, Δt], [0, 1]]``, ``B_m = [-Δt²/(2m), -Δt/m]ᵀ``.
* Augmented (velocity-form) model, state ``x = [Δx_m; y]``:
  ``A = [[A_m, 0], [C_m A_m, 1]]``, ``B = [B_m; C_m B_m]``, ``C = [0, 0, 1]``.
* Prediction over ``Np`` samples with ``Nc`` moves: ``Y = F x + Φ ΔU``, rows of F are
  ``C A^i`` (i = 1..Np), Φ is the lower-triangular Toeplitz matrix of ``C A^(i-j) B``.
* Cost (eq. (20), with the erratum ``ηᵀ A1 η``): ``J = (R_s - Y)ᵀ(R_s - Y) + ΔUᵀ (r_w I) ΔU``
  with the set-point held over the horizon, ``R_s = R̄_s r`` (the paper's behaviour; it is
  what makes the MPC lag on ramps). Minimiser ``ΔU = (ΦᵀΦ + r_w I)⁻¹ Φᵀ (R_s - F x)``.
* Receding horizon: only the first move is applied, ``Δu = K_y r - K_mpc x`` with
  ``K_y`` = first row of ``H⁻¹ Φᵀ R̄_s`` and ``K_mpc`` = first row of ``H⁻¹ Φᵀ F``;
  ``K_y`` equals the last entry of ``K_mpc`` (integral action).
* Constraints (thrust bounds ``0 <= U1 <= U1_max`` on the Nc moves, optional move bounds
  ``|ΔU1| <= du_max``) turn it into a QP solved by OSQP; with no active constraint the QP
  answer is the closed form.

Exponential data weighting (Wang 2009, the chapter on MPC with a prescribed degree of
stability, ch. 4 in our reading of the book; the paper's reference [17]) is available as
``alpha >= 1`` (``alpha = 1`` is the paper). The cost is weighted by ``α^(-2j)``; in the
transformed variables ``x̂(k+j) = α^-j x(k+j)``, ``Δû(k+j) = α^-j Δu(k+j)`` the prediction model is
``(A/α, B/α)`` and the reference becomes ``α^-j r``. At ``j = 0`` the transformed and real
variables coincide, so the first move computed on ``(A/α, B/α)`` is applied unchanged:
``Δu(k) = Δû(k)``. Later moves map back as ``Δu(k+j) = α^j Δû(k+j)``, which is how the
constraints are written. The Hessian becomes far better conditioned (α = 1.05 gives about 90
at the default design instead of 2.35e4); the closed loop is different from α = 1, and its
stability is checked, not assumed (:attr:`MPCDesign.closed_loop_matrix`).

The Hessian depends on m and Δt only through Δt²/m (Φ scales with it). At m = 0.65 kg,
Δt = 0.05 s its condition number is about 2.35e4; the paper's 2.04e4 (section 4) is reached
at Δt²/m ≈ 3.58e-3 s²/kg, see :func:`dt_for_condition_number` and :meth:`MPC.paper_preset`.

OSQP notes (osqp 1.1.3, DESIGN.md section 9), which decide the default solver settings:

* ``polishing`` is skipped by OSQP exactly when no constraint is active, so it cannot make the
  inactive answer equal the closed form; and in that case OSQP 1.x prints "Polishing not
  needed - no active set detected at optimal point" to stdout on every solve even with
  ``verbose=False`` (osqp/osqp issue #785). So polishing is off by default and the
  tolerances are tightened instead: ``eps_abs = eps_rel = 1e-8`` (with 1e-6 the first move
  differed from the closed form by up to 4e-5 relative; with 1e-8 by about 2e-11 N).
* A warm-started solve still runs at least ``check_termination`` iterations (default 25).
  Measured here: interval 25 gives about 11 µs per step with the first move within 2e-11 N of
  the closed form; interval 10 saves about 1 µs but the difference grows to 7e-9 N. The
  default 25 is kept; pass ``osqp_settings={"check_termination": 10}`` to trade.
* ``update()`` with ``l > u`` keeps the old bounds and still reports solved. Here the bounds
  are ``l0 - U1_prev·shift`` and ``u0 - U1_prev·shift`` with ``u0 - l0 >= 0`` (checked once),
  so each step checks that U1_prev is finite and inside [0, U1_max] before the update; every
  step's status is checked.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from quadanalysis.controllers.base import (
    AltitudeController,
    AttitudeStabilizer,
    Scalar,
    require,
    require_number,
)
from quadanalysis.params import QuadParams
from quadanalysis.table1 import load_table1, table1_defaults

__all__ = [
    "MPC",
    "MPCDesign",
    "OSQP_DEFAULT_SETTINGS",
    "STATUS_SOLVED",
    "STATUS_SOLVED_INACCURATE",
    "STATUS_UNSOLVED",
    "dt_for_condition_number",
    "mpc_matrices",
    "paper_condition_number",
]

#: Status codes of OSQP 1.x (``osqp.SolverStatus``: OSQP_SOLVED, OSQP_SOLVED_INACCURATE,
#: OSQP_UNSOLVED), written out rather than imported: importing osqp (and the scipy.sparse
#: and jinja2 it imports) took ~0.15 s of every command that validates the settings, which
#: build this module's MPC whether or not it runs. A test holds them equal to osqp's.
STATUS_SOLVED, STATUS_SOLVED_INACCURATE, STATUS_UNSOLVED = 1, 2, 11

#: OSQP settings used unless overridden by ``MPC(osqp_settings=...)``; see the module notes for
#: why polishing is off and the tolerances are 1e-8.
OSQP_DEFAULT_SETTINGS: dict[str, Any] = {
    "eps_abs": 1e-8,
    "eps_rel": 1e-8,
    "polishing": False,
    "verbose": False,
    "warm_starting": True,
}

#: Above this condition number the Hessian is treated as singular (r_w = 0 designs).
_SINGULAR_CONDITION = 1e12


def _require_int(name: str, value: object, minimum: int, allowed: str) -> int:
    ok = isinstance(value, numbers.Integral) and not isinstance(value, bool)
    require(ok and int(value) >= minimum, name, value, allowed)  # type: ignore[call-overload]
    return int(value)  # type: ignore[call-overload]


def _validate(Np: object, Nc: object, r_w: object, dt: object, alpha: object):
    Nc = _require_int("Nc", Nc, 1, "must be an integer >= 1")
    Np = _require_int("Np", Np, Nc, f"must be an integer >= Nc={Nc}")
    r_w = require_number("r_w", r_w, minimum=0.0)
    dt = require_number("dt", dt, strictly_positive=True)
    alpha = require_number("alpha", alpha, minimum=1.0)
    return Np, Nc, r_w, dt, alpha


def _readonly(array: np.ndarray) -> np.ndarray:
    array = np.array(array, dtype=float)
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class MPCDesign:
    """Matrices and gains of Wang's discrete MPC for the hover altitude model (section 3.2).

    All arrays are read-only. Units: z in m (down), ż in m/s, U1 in N, Δt in s.

    Attributes
    ----------
    m, dt, Np, Nc, r_w, alpha : float, float, int, int, float, float
        Mass (kg), sample time (s), prediction and control horizons (samples), move weight
        (m²/N²) and exponential weighting factor (1 = the paper's unweighted cost).
    Am, Bm, Cm : ndarray, shapes (2, 2), (2, 1), (1, 2)
        ZOH-discretised hover plant, x_m = (z, ż), input U1 - m g.
    A, B, C : ndarray, shapes (3, 3), (3, 1), (1, 3)
        Augmented model, state x = [Δz, Δż, z] (the real plant, not divided by α).
    F, Phi : ndarray, shapes (Np, 3), (Np, Nc)
        Prediction matrices, Y = F x + Φ ΔU (built on A/α, B/α when α > 1).
    Rs_bar : ndarray, shape (Np,)
        Reference pattern of the held set-point, R_s = R̄_s r (α^-i for i = 1..Np).
    hessian : ndarray, shape (Nc, Nc)
        H = ΦᵀΦ + r_w I (the QP's Hessian is 2H).
    condition_number : float
        2-norm condition number of H (section 4: the paper reports 2.04e4).
    preview_gain : ndarray, shape (Np,)
        First row of H⁻¹Φᵀ: Δu = preview_gain · R_s - K_mpc x for any reference vector R_s.
    K_y : float
        Reference gain, N/m: first entry of H⁻¹ΦᵀR̄_s.
    K_mpc : ndarray, shape (3,)
        State gain (first row of H⁻¹ΦᵀF), units N/m, N·s/m, N/m; Δu = K_y r - K_mpc x.
    closed_loop_matrix : ndarray, shape (3, 3)
        A - B K_mpc, the unconstrained closed loop in the augmented state (real A, B).
    """

    m: float
    dt: float
    Np: int
    Nc: int
    r_w: float
    alpha: float
    Am: np.ndarray
    Bm: np.ndarray
    Cm: np.ndarray
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    F: np.ndarray
    Phi: np.ndarray
    Rs_bar: np.ndarray
    hessian: np.ndarray
    condition_number: float
    preview_gain: np.ndarray
    K_y: float
    K_mpc: np.ndarray
    closed_loop_matrix: np.ndarray

    @property
    def closed_loop_eigenvalues(self) -> np.ndarray:
        """Eigenvalues of A - B K_mpc (inside the unit circle for a stable design)."""
        return np.linalg.eigvals(self.closed_loop_matrix)

    @property
    def move_scale(self) -> np.ndarray:
        """α^j, j = 0..Nc-1: real move Δu(k+j) = α^j Δû(k+j) (ones for α = 1)."""
        return self.alpha ** np.arange(self.Nc, dtype=float)


def _prediction(Ad: np.ndarray, Bd: np.ndarray, Cd: np.ndarray, Np: int, Nc: int):
    """F (rows C A^i, i = 1..Np) and Φ (Toeplitz of C A^(i-j) B) for one model."""
    F = np.empty((Np, Ad.shape[0]))
    markov = np.empty(Np)  # C A^k B, k = 0..Np-1
    row = Cd.copy()  # C A^0
    for i in range(Np):
        markov[i] = (row @ Bd).item()
        row = row @ Ad
        F[i] = row
    Phi = np.zeros((Np, Nc))
    for j in range(Nc):
        Phi[j:, j] = markov[: Np - j]
    return F, Phi


def mpc_matrices(
    params: QuadParams,
    dt: float,
    Np: int,
    Nc: int,
    r_w: float,
    alpha: float = 1.0,
) -> MPCDesign:
    """Matrices and receding-horizon gains of the altitude MPC (eq. (20), section 3.2).

    Parameters
    ----------
    params : QuadParams
        Vehicle; only the mass m (kg) enters.
    dt : float
        Sample time Δt, s (> 0).
    Np, Nc : int
        Prediction horizon and control horizon, samples (Np >= Nc >= 1).
    r_w : float
        Weight on the input moves, m²/N² (>= 0; 0 only if the Hessian stays regular).
    alpha : float, optional
        Exponential data weighting factor (>= 1); 1 is the paper's cost. The design is made on
        (A/α, B/α) and the first move is applied unchanged (module docstring).

    Returns
    -------
    MPCDesign

    Raises
    ------
    ControllerConfigError
        If a parameter is out of range or the Hessian is singular; the message names it.
    """
    if not isinstance(params, QuadParams):
        raise TypeError("params must be a QuadParams")
    Np, Nc, r_w, dt, alpha = _validate(Np, Nc, r_w, dt, alpha)
    m = params.m
    Am = np.array([[1.0, dt], [0.0, 1.0]])
    Bm = np.array([[-dt * dt / (2.0 * m)], [-dt / m]])
    Cm = np.array([[1.0, 0.0]])
    A = np.zeros((3, 3))
    A[:2, :2] = Am
    A[2:, :2] = Cm @ Am
    A[2, 2] = 1.0
    B = np.vstack([Bm, Cm @ Bm])
    C = np.array([[0.0, 0.0, 1.0]])
    F, Phi = _prediction(A / alpha, B / alpha, C, Np, Nc)
    Rs_bar = alpha ** -np.arange(1, Np + 1, dtype=float)
    H = Phi.T @ Phi + r_w * np.eye(Nc)
    cond = float(np.linalg.cond(H))
    require(
        math.isfinite(cond) and cond < _SINGULAR_CONDITION,
        "r_w",
        r_w,
        f"the Hessian Phi^T Phi + r_w I is singular (condition number {cond:.3g})",
    )
    gain = np.linalg.solve(H, Phi.T)  # H⁻¹Φᵀ, Nc x Np
    K_mpc = gain[0] @ F
    K_y = float(gain[0] @ Rs_bar)
    # The last column of F is R̄_s (C A^i ends in 1, times α^-i), so K_y = K_mpc[-1]: the law
    # is Δu = K_y (r - y) - K_mpc[:2] Δx_m, integral action on the tracking error.
    if not math.isclose(K_y, float(K_mpc[-1]), rel_tol=1e-9):  # pragma: no cover - identity
        raise ArithmeticError(f"K_y={K_y!r} differs from K_mpc[-1]={K_mpc[-1]!r}")
    Acl = A - B @ K_mpc[None, :]
    return MPCDesign(
        m=m,
        dt=dt,
        Np=Np,
        Nc=Nc,
        r_w=r_w,
        alpha=alpha,
        Am=_readonly(Am),
        Bm=_readonly(Bm),
        Cm=_readonly(Cm),
        A=_readonly(A),
        B=_readonly(B),
        C=_readonly(C),
        F=_readonly(F),
        Phi=_readonly(Phi),
        Rs_bar=_readonly(Rs_bar),
        hessian=_readonly(H),
        condition_number=cond,
        preview_gain=_readonly(gain[0]),
        K_y=K_y,
        K_mpc=_readonly(K_mpc),
        closed_loop_matrix=_readonly(Acl),
    )


def paper_condition_number() -> float:
    """The condition number the paper reports in section 4 (read from ``table1.toml``)."""
    return float(load_table1()["stability"]["condition_number"])


def dt_for_condition_number(
    params: QuadParams,
    target: float,
    Np: int,
    Nc: int,
    r_w: float,
    alpha: float = 1.0,
) -> float:
    """Sample time Δt (s) at which the Hessian ΦᵀΦ + r_w I has condition number ``target``.

    Φ is proportional to s = Δt²/m (every Markov parameter C A^k B of the double integrator is
    Δt²/m times a number independent of Δt, also after the division by α), so
    H = s² H̃ + r_w I with H̃ fixed and its condition number
    κ(s) = (s² μ_max + r_w)/(s² μ_min + r_w) increases strictly from 1 to μ_max/μ_min. The
    root of κ(s) = target is therefore unique and in closed form,
    s² = r_w (target - 1)/(μ_max - target μ_min), Δt = sqrt(s m); no iterative search is
    needed (the result is checked against :func:`mpc_matrices`).

    Parameters
    ----------
    params : QuadParams
        Vehicle (mass m, kg).
    target : float
        Wanted condition number (> 1). The paper's is :func:`paper_condition_number`.
    Np, Nc, r_w, alpha
        As in :func:`mpc_matrices`.

    Returns
    -------
    float
        Δt in s.

    Raises
    ------
    ControllerConfigError
        If no Δt gives ``target`` (target <= 1, r_w = 0, Nc = 1, or target beyond the limit
        μ_max/μ_min reached as Δt → ∞).
    """
    if not isinstance(params, QuadParams):
        raise TypeError("params must be a QuadParams")
    target = require_number("target", target)
    scale_dt = math.sqrt(params.m)  # Δt at which s = Δt²/m = 1
    unit = mpc_matrices(params, scale_dt, Np, Nc, 1.0, alpha)
    mu = np.linalg.eigvalsh(unit.Phi.T @ unit.Phi)
    mu_min, mu_max = float(mu[0]), float(mu[-1])
    r_w = require_number("r_w", r_w, minimum=0.0)
    require(r_w > 0.0, "r_w", r_w, "must be > 0 to place the condition number by the sample time")
    limit = mu_max / mu_min if mu_min > 0.0 else math.inf
    require(
        1.0 < target < limit,
        "target",
        target,
        f"condition number must lie in (1, {limit:.6g}) for Np={Np}, Nc={Nc}, alpha={alpha:g}",
    )
    s = math.sqrt(r_w * (target - 1.0) / (mu_max - target * mu_min))
    dt = math.sqrt(s * params.m)
    achieved = mpc_matrices(params, dt, Np, Nc, r_w, alpha).condition_number
    if not math.isclose(achieved, target, rel_tol=1e-8):  # pragma: no cover - numerical guard
        raise ArithmeticError(f"condition number {achieved!r} at dt={dt!r} misses {target!r}")
    return dt


class MPC(AltitudeController):
    """Altitude MPC, eq. (20) and section 3.2 (Wang's discrete MPC, DESIGN.md section 5).

    Each sample the controller builds the augmented state x = [Δz, Δż, z] from the measured
    z (m) and ż (m/s) and the previous sample's measurement, solves for the Nc moves ΔU and
    applies U1 = U1_prev + ΔU[0]. Runs start at hover with the previous input equal to m g and
    Δx_m = 0 on the first call. Roll and pitch are ignored: the law is designed on the hover
    model eq. (18).

    Parameters
    ----------
    params : QuadParams
        Nominal vehicle (m, kg; U1_max, N).
    Np, Nc, r_w : int, int, float, optional
        Prediction horizon, control horizon (samples) and move weight (m²/N²); defaults from
        Table 1 (Np = 80, Nc = 3, r_w = 0.3).
    dt : float or "paper", optional
        Sample time, s (default 0.05). ``"paper"`` picks the Δt at which the Hessian's
        condition number equals the paper's 2.04e4 (section 4), Δt ≈ 0.0483 s at m = 0.65 kg.
    alpha : float, optional
        Exponential data weighting (>= 1, default 1 = the paper).
    constrain_thrust : bool, optional
        Impose 0 <= U1 <= params.U1_max on the Nc predicted inputs (default True). The paper's
        own scenarios ran without limits: pass False to reproduce them.
    du_max : float or None, optional
        Bound on every move, |ΔU1| <= du_max, N per sample (> 0), or None for no bound.
    preview : bool, optional
        Extension beyond the paper: use the future reference over the horizon,
        R_s = (z_d(t+Δt), ..., z_d(t+Np Δt)), from the callable given to :meth:`set_preview`.
        False (default) holds the current set-point over the horizon, as the paper does.
    solver : {"osqp", "closed-form"}, optional
        ``"osqp"`` solves the constrained QP every sample (one OSQP instance per run, set up
        in :meth:`reset`, warm-started). ``"closed-form"`` applies the unconstrained law
        Δu = K_y r - K_mpc x; if ``constrain_thrust`` / ``du_max`` are set its output is then
        clipped to them (a saturated law, not the constrained optimum).
    osqp_settings : mapping or None, optional
        Overrides of :data:`OSQP_DEFAULT_SETTINGS`.
    attitude : AttitudeStabilizer or None, optional
        Produces U2..U4 in ``__call__``.
    sample_time : float or None, optional
        Alias of ``dt`` (the base-class name); give one of the two.

    Attributes
    ----------
    design : MPCDesign
        All matrices; ``K_y``, ``K_mpc``, ``hessian``, ``condition_number`` and
        ``closed_loop_matrix`` are shortcuts to its fields.
    solver_failures : int or ndarray of int
        Samples (per run, shape (N,) for a batch) whose OSQP status was not accepted; the
        fallback move was applied instead.
    solver_inaccurate : int or ndarray of int
        Samples whose status was "solved inaccurate" (accepted, move clipped to the bounds).

    Notes
    -----
    Solver status policy: ``OSQP_SOLVED`` and ``OSQP_SOLVED_INACCURATE`` are accepted (the
    latter satisfies OSQP's relaxed tolerances, far below what matters for a thrust in N,
    and is counted in ``solver_inaccurate``). Any other status, a non-finite move or
    an input outside the bounds (which would make l > u) is a failure: it is counted in
    ``solver_failures``, its code is reported by :meth:`signals`, and the fallback is the
    closed-form move clipped to ±du_max and then U1 clipped to [0, U1_max]. A non-finite
    measurement is a sensor fault, not a solver failure: the last finite measurement is held
    (Δx_m = 0 for that sample), the sample is counted in ``measurement_faults`` and the QP is
    solved as usual (:mod:`quadanalysis.controllers.base`).
    With ``constrain_thrust`` the applied U1 is always clipped to [0, U1_max] (this removes
    OSQP's tolerance-level violations, about 1e-8 N), and with ``du_max`` the move to
    ±du_max.
    """

    name = "mpc"

    def __init__(
        self,
        params: QuadParams,
        *,
        Np: int | None = None,
        Nc: int | None = None,
        r_w: float | None = None,
        dt: float | str | None = None,
        alpha: float = 1.0,
        constrain_thrust: bool = True,
        du_max: float | None = None,
        preview: bool = False,
        solver: str = "osqp",
        osqp_settings: Mapping[str, Any] | None = None,
        attitude: AttitudeStabilizer | None = None,
        sample_time: float | None = None,
    ) -> None:
        if not isinstance(params, QuadParams):
            raise TypeError("params must be a QuadParams")
        table = table1_defaults("mpc")
        Np = table["Np"] if Np is None else Np
        Nc = table["Nc"] if Nc is None else Nc
        r_w = table["r_w"] if r_w is None else r_w
        if sample_time is not None:
            require(dt is None, "sample_time", sample_time, "give dt or sample_time, not both")
            dt = sample_time
        if dt is None:
            dt = 0.05
        require(
            isinstance(constrain_thrust, bool),
            "constrain_thrust",
            constrain_thrust,
            "must be True or False",
        )
        require(isinstance(preview, bool), "preview", preview, "must be True or False")
        require(
            solver in ("osqp", "closed-form"), "solver", solver, "must be 'osqp' or 'closed-form'"
        )
        if du_max is not None:
            du_max = require_number("du_max", du_max, strictly_positive=True)
        settings = dict(OSQP_DEFAULT_SETTINGS)
        if osqp_settings is not None:
            require(
                isinstance(osqp_settings, Mapping),
                "osqp_settings",
                osqp_settings,
                "must be a mapping of OSQP setting names to values",
            )
            settings.update(osqp_settings)
        self.dt_mode = "paper" if isinstance(dt, str) else "given"
        if isinstance(dt, str):
            require(dt == "paper", "dt", dt, "must be a number of seconds > 0 or 'paper'")
            dt = dt_for_condition_number(params, paper_condition_number(), Np, Nc, r_w, alpha)
        self.design = mpc_matrices(params, dt, Np, Nc, r_w, alpha)
        self.Np, self.Nc, self.r_w, self.alpha = (
            self.design.Np,
            self.design.Nc,
            self.design.r_w,
            self.design.alpha,
        )
        self.constrain_thrust = constrain_thrust
        self.du_max = du_max
        self.preview = preview
        self.solver = solver
        self.osqp_settings = settings
        self._reference_preview: Callable[[np.ndarray], Any] | None = None
        self._precompute(params)
        super().__init__(params, self.design.dt, attitude)

    # ------------------------------------------------------------------ design shortcuts
    @property
    def K_y(self) -> float:
        """Reference gain K_y, N/m (equals ``K_mpc[-1]``)."""
        return self.design.K_y

    @property
    def K_mpc(self) -> np.ndarray:
        """State gain K_mpc, shape (3,), on x = [Δz, Δż, z]."""
        return self.design.K_mpc

    @property
    def hessian(self) -> np.ndarray:
        """H = ΦᵀΦ + r_w I, shape (Nc, Nc)."""
        return self.design.hessian

    @property
    def condition_number(self) -> float:
        """Condition number of the Hessian (section 4)."""
        return self.design.condition_number

    @property
    def closed_loop_matrix(self) -> np.ndarray:
        """A - B K_mpc, shape (3, 3): the unconstrained closed loop."""
        return self.design.closed_loop_matrix

    @classmethod
    def paper_preset(cls, params: QuadParams | None = None, **kwargs: Any) -> MPC:
        """The MPC of Table 1 at the sample time that reproduces the paper's condition number.

        The condition number 2.04e4 is read from ``paper_results/table1.toml`` (section 4);
        the sample time follows from :func:`dt_for_condition_number` (≈ 0.0483 s at
        m = 0.65 kg). Other keyword arguments are passed to :class:`MPC`.
        """
        return cls(QuadParams() if params is None else params, dt="paper", **kwargs)

    # ------------------------------------------------------------------ constant data
    def _precompute(self, params: QuadParams) -> None:
        d = self.design
        self._hover = params.m * params.g
        self._u1_max = float(params.U1_max)
        kx = d.K_mpc
        self._k0, self._k1, self._k2 = float(kx[0]), float(kx[1]), float(kx[2])
        self._ky = d.K_y
        # QP in ΔÛ (transformed moves when α > 1): min ½ΔÛᵀ(2H)ΔÛ + qᵀΔÛ,
        # q = -2Φᵀ(R_s - F x) = Gq @ (r, Δz, Δż, z) for the held set-point.
        phi_t = d.Phi.T
        self._Gq = np.ascontiguousarray(
            np.column_stack([-2.0 * phi_t @ d.Rs_bar, 2.0 * phi_t @ d.F])
        )
        self._Gx = np.ascontiguousarray(2.0 * phi_t @ d.F)
        self._phi_t2 = np.ascontiguousarray(-2.0 * phi_t)
        self._preview_gain = np.ascontiguousarray(d.preview_gain)
        scale = d.move_scale
        rows: list[np.ndarray] = []
        lo: list[np.ndarray] = []
        hi: list[np.ndarray] = []
        shift: list[np.ndarray] = []  # coefficient of U1_prev in the bounds
        if self.constrain_thrust:
            # U1(k+j) = U1_prev + Σ_{i<=j} α^i ΔÛ_i ∈ [0, U1_max]
            rows.append(np.tril(np.ones((d.Nc, d.Nc))) * scale[None, :])
            lo.append(np.zeros(d.Nc))
            hi.append(np.full(d.Nc, self._u1_max))
            shift.append(np.ones(d.Nc))
        if self.du_max is not None:
            # |ΔU1(k+j)| = α^j |ΔÛ_j| <= du_max
            rows.append(np.diag(scale))
            lo.append(np.full(d.Nc, -self.du_max))
            hi.append(np.full(d.Nc, self.du_max))
            shift.append(np.zeros(d.Nc))
        if rows:
            self._A_con = np.vstack(rows)
            self._l0, self._u0 = np.concatenate(lo), np.concatenate(hi)
            self._shift = np.concatenate(shift)
        else:
            self._A_con = np.zeros((0, d.Nc))
            self._l0 = self._u0 = self._shift = np.zeros(0)
        if not np.all(self._l0 <= self._u0):  # pragma: no cover - guaranteed by construction
            raise ArithmeticError("MPC constraint bounds have l > u")
        self._P = 2.0 * d.hessian
        names = ["z_d", "dz", "dzd", "z"]
        self._q_of = _compile(
            "def q_of(z_d, dz, dzd, z):\n    return ("
            + "".join(f"{_dot(row, names)}, " for row in self._Gq.tolist())
            + ")",
            "q_of",
        )
        # ΔÛ* = H⁻¹Φᵀ(R̄_s z_d - F x) row by row, as (z_d, Δz, Δż, z) coefficients; row 0 is the
        # law's own (K_y, -K_mpc), the floats du_free is computed with.
        gain = np.linalg.solve(d.hessian, d.Phi.T)
        gains = np.column_stack([gain @ d.Rs_bar, -(gain @ d.F)])
        gains[0] = (self._ky, -self._k0, -self._k1, -self._k2)
        # U1_prev must allow l <= u (the check of altitude_thrust before a solve)
        up_check = f"0.0 <= up <= {self._u1_max!r}" if self.constrain_thrust else "up - up == 0.0"
        self._qp = _ExactQP(
            self._P,
            self._A_con,
            self._l0,
            self._u0,
            self._shift,
            self._u1_max,
            gains,
            up_check,
        )
        # The single-run fast path with the set-point held over the horizon: OSQP's screen,
        # or the closed form's move alone (same operations as du_free); the general step
        # (:meth:`_general_move`) for preview and for what the screen leaves.
        self._screened = self.solver == "osqp"
        if self.preview:
            self._screen = None
        elif self._screened:
            self._screen = self._qp.screen
        else:
            self._screen = _compile(
                f"def law(z_d, dz, dzd, z, up):\n    return {self._qp.du0_source}", "law"
            )

    def _new_solver(self, q: np.ndarray, lo: np.ndarray, hi: np.ndarray):
        import osqp
        import scipy.sparse as sparse

        solver = osqp.OSQP()
        solver.setup(
            sparse.triu(sparse.csc_matrix(self._P), format="csc"),
            q,
            sparse.csc_matrix(self._A_con),
            lo,
            hi,
            **self.osqp_settings,
        )
        return solver

    # ------------------------------------------------------------------ run state
    def reset(self, batch_size: int | None = None) -> None:
        """Start a run (``batch_size`` None) or a batch of ``batch_size`` runs.

        Sets the previous input to the hover thrust m g, forgets the previous measurement
        (the first call uses Δx_m = 0), zeroes the failure counters and, for ``solver="osqp"``,
        sets up one fresh OSQP instance per run.
        """
        if batch_size is not None:
            batch_size = _require_int(
                "batch_size", batch_size, 1, "must be None or an integer >= 1"
            )
        self.batch_size = batch_size
        self._reset_measurements(batch_size)
        self._first = True
        hover = self._hover
        if batch_size is None:
            self._u_prev: Scalar = hover
            self._z_prev: Scalar = 0.0
            self._zd_prev: Scalar = 0.0
            self._status: Scalar = STATUS_UNSOLVED
            self._du: Scalar = 0.0
            self.solver_failures: Scalar = 0
            self.solver_inaccurate: Scalar = 0
        else:
            self._u_prev = np.full(batch_size, hover)
            self._z_prev = np.zeros(batch_size)
            self._zd_prev = np.zeros(batch_size)
            self._status = np.full(batch_size, STATUS_UNSOLVED)
            self._du = np.zeros(batch_size)
            self.solver_failures = np.zeros(batch_size, dtype=int)
            self.solver_inaccurate = np.zeros(batch_size, dtype=int)
        runs = 1 if batch_size is None else batch_size
        self._active: list[tuple | None] = [None] * runs
        # Each run's OSQP instance is set up when it is first needed (:meth:`_solver`): most
        # runs never need one, the exact active-set check deciding every sample, and a setup
        # costs ~1.6 ms (a Monte Carlo campaign of the report made 272). A solver set up
        # then is the one set up here, since nothing was solved in between.
        self._solvers: list[Any] = [None] * runs if self.solver == "osqp" else []

    def _solver(self, i: int) -> _SolverHandle:
        """Run ``i``'s OSQP instance, set up (as :meth:`reset` leaves it) on first use."""
        handle = self._solvers[i]
        if handle is None:
            hover = self._hover
            q0 = np.zeros(self.design.Nc)
            lo = self._l0 - hover * self._shift
            hi = self._u0 - hover * self._shift
            handle = self._solvers[i] = _SolverHandle(self._new_solver(q0, lo, hi))
        return handle

    def set_preview(self, reference: Callable[[np.ndarray], Any] | None) -> None:
        """Give the reference used over the horizon when ``preview=True``.

        ``reference(times)`` takes an array of times (s, shape (Np,)) and returns
        (z_d, ż_d, z̈_d) or z_d alone; z_d of shape (Np,) (the same for every run) or, for a
        batch, (Np, N). The engine calls this once before a run; with ``preview=False`` it is
        stored and unused.
        """
        require(
            reference is None or callable(reference),
            "reference",
            reference,
            "must be a callable of the time array, or None",
        )
        self._reference_preview = reference

    def _preview_refs(self, t: float) -> np.ndarray:
        if self._reference_preview is None:
            raise RuntimeError("MPC(preview=True) needs set_preview(reference) before the run")
        times = t + self.design.dt * np.arange(1, self.design.Np + 1)
        out = self._reference_preview(times)
        z_d = np.asarray(out[0] if isinstance(out, tuple | list) else out, dtype=float)
        if z_d.ndim == 1:
            z_d = np.broadcast_to(z_d, (self.design.Np,))
        return z_d

    # ------------------------------------------------------------------ the law
    def altitude_thrust(
        self,
        t: float,
        z: Scalar,
        z_dot: Scalar,
        phi: Scalar,
        theta: Scalar,
        z_d: Scalar,
        z_d_dot: Scalar,
        z_d_ddot: Scalar,
    ) -> Scalar:
        """Collective thrust U1, N, from the MPC move of this sample (eq. (20)).

        Floats (one run) or arrays of shape (N,) (a batch), as set by :meth:`reset`.
        φ, θ and the reference derivatives are not used (hover design, set-point held over
        the horizon unless ``preview``). A non-finite measurement is held (sensor faults,
        :mod:`quadanalysis.controllers.base`).
        """
        z, z_dot, phi, theta = self._measured(z, z_dot, phi, theta, z_d, z_d_dot)
        if self.batch_size is not None:
            return self._batch_step(t, z, z_dot, z_d)
        if self._first:
            dz = dzd = 0.0
            self._first = False
        else:
            dz = z - self._z_prev
            dzd = z_dot - self._zd_prev
        self._z_prev = z
        self._zd_prev = z_dot
        u_prev = self._u_prev
        screen = self._screen
        if screen is None:
            du = self._general_move(t, z_d, dz, dzd, z, u_prev)
        else:
            du = screen(z_d, dz, dzd, z, u_prev)
            if du is None:
                du = self._general_move(t, z_d, dz, dzd, z, u_prev)
            elif self._screened:
                # The unconstrained optimum satisfies every constraint, so it is the QP's
                # optimum (KKT, all multipliers zero) and du the closed form's move: no solve.
                self._active[0] = None
                self._status = STATUS_SOLVED
        dmax = self.du_max
        if dmax is not None:
            if du > dmax:
                du = dmax
            elif du < -dmax:
                du = -dmax
        u1 = u_prev + du
        if self.constrain_thrust:  # comparisons keep a NaN a NaN
            if u1 < 0.0:
                u1 = 0.0
            elif u1 > self._u1_max:
                u1 = self._u1_max
        self._du = u1 - u_prev
        self._u_prev = u1
        return u1

    def _general_move(
        self, t: float, z_d: float, dz: float, dzd: float, z: float, u_prev: float
    ) -> float:
        """The move of one run's sample (N) when :meth:`altitude_thrust`'s screen did not
        settle it: preview, the closed-form solver, a constrained QP or a sample the solver
        cannot take (non-finite move or previous input); updates the status and counters."""
        if self.preview:
            rs = self._preview_refs(t)
            if rs.ndim != 1:
                raise ValueError(f"preview reference has shape {rs.shape}; expected (Np,)")
            du_free = float(self._preview_gain @ (rs * self.design.Rs_bar)) - (
                self._k0 * dz + self._k1 * dzd + self._k2 * z
            )
        else:
            rs = None
            du_free = self._ky * z_d - (self._k0 * dz + self._k1 * dzd + self._k2 * z)
        if self.solver == "osqp":
            du = du_free
            # l <= u holds by construction when U1_prev is finite and inside the thrust bounds
            # (u - l is the constant U1_max or 2 du_max); a NaN would make NaN bounds.
            if self.constrain_thrust:
                ok = 0.0 <= u_prev <= self._u1_max
            else:
                ok = math.isfinite(u_prev)
            if ok and math.isfinite(du_free):
                if rs is None:  # the screen found the unconstrained optimum infeasible
                    q = self._q_of(z_d, dz, dzd, z)
                else:
                    q = tuple(
                        (
                            self._phi_t2 @ (rs * self.design.Rs_bar)
                            + self._Gx @ np.array((dz, dzd, z))
                        ).tolist()
                    )
                    if self._qp.free_feasible(*q, du_free, u_prev):
                        q = None
                if q is None:  # the unconstrained optimum is feasible: it is the optimum
                    self._active[0] = None
                    status = STATUS_SOLVED
                else:
                    status, move = self._constrained_step(0, q, u_prev)
                    if move is not None:
                        du = move
            else:
                status = STATUS_UNSOLVED
            if status == STATUS_SOLVED_INACCURATE:
                self.solver_inaccurate += 1
            elif status != STATUS_SOLVED:
                self.solver_failures += 1
            self._status = status
        else:
            du = du_free
        return du

    def _constrained_step(self, i: int, q: tuple, u_prev: float) -> tuple[int, float | None]:
        """(status, first move) of run ``i`` when the unconstrained optimum is infeasible.

        The move is exact (KKT-checked) with status solved, OSQP's own with status solved
        inaccurate when no active set passes the check, or None on a solver failure (the
        caller then applies the clipped closed form).
        """
        qp = self._qp
        # Active sets that usually hold, cheapest first (each a KKT check of a few µs, where
        # OSQP from a warm start far from the optimum takes tens): the previous sample's, then
        # the constraints the unconstrained optimum violates, and the sets one change away.
        previous = self._active[i]
        if previous is not None:
            x = qp.on_set(previous, q, u_prev)
            if x is not None:
                return STATUS_SOLVED, x[0]
        for active in qp.candidates(previous, q, u_prev):
            x = qp.on_set(active, q, u_prev)
            if x is not None:
                self._active[i] = active
                return STATUS_SOLVED, x[0]
        status, xo, yo = self._solver(i).solve(
            np.array(q), self._l0 - u_prev * self._shift, self._u0 - u_prev * self._shift
        )
        if status not in (STATUS_SOLVED, STATUS_SOLVED_INACCURATE):
            self._active[i] = None
            return status, None
        found = qp.from_osqp(xo, yo, q, u_prev)
        if found is not None:
            self._active[i] = found[1]
            return STATUS_SOLVED, found[0][0]
        self._active[i] = None
        return STATUS_SOLVED_INACCURATE, float(xo[0])

    def _batch_step(self, t: float, z: np.ndarray, z_dot: np.ndarray, z_d: np.ndarray):
        z = np.asarray(z, dtype=float)
        z_dot = np.asarray(z_dot, dtype=float)
        z_d = np.broadcast_to(np.asarray(z_d, dtype=float), z.shape)
        n = self.batch_size
        if z.shape != (n,):
            raise ValueError(f"batch of {n} runs expects arrays of shape ({n},), got {z.shape}")
        if self._first:
            dz = np.zeros(n)
            dzd = np.zeros(n)
            self._first = False
        else:
            dz = z - self._z_prev
            dzd = z_dot - self._zd_prev
        self._z_prev = z.copy()
        self._zd_prev = z_dot.copy()
        u_prev = self._u_prev
        d = self.design
        # Same floating-point operations as the single-run path, so that a batch reproduces
        # N single runs bit for bit (OSQP is deterministic given identical data).
        feedback = self._k0 * dz + self._k1 * dzd + self._k2 * z
        if self.preview:
            rs = self._preview_refs(t)
            rs = np.ascontiguousarray(
                (np.broadcast_to(rs.reshape(d.Np, -1), (d.Np, n)) * d.Rs_bar[:, None]).T
            )
            du_free = rs @ self._preview_gain - feedback
        else:
            rs = None
            du_free = self._ky * z_d - feedback
        du = du_free.copy()
        if self.solver == "osqp":
            status = np.full(n, STATUS_UNSOLVED)
            if self.constrain_thrust:
                in_bounds = (u_prev >= 0.0) & (u_prev <= self._u1_max)
            else:
                in_bounds = np.isfinite(u_prev)
            ok = np.isfinite(du_free) & in_bounds
            qp = self._qp
            # The single-run arithmetic, elementwise over the runs (so a batch reproduces N
            # single runs bit for bit): q, the unconstrained optimum, its feasibility.
            with np.errstate(invalid="ignore"):
                if rs is None:
                    feasible = ok & qp.screen_mask(z_d, dz, dzd, z, du_free, u_prev)
                    # q only when some run needs the QP (none on the paper's 1 m step)
                    q = self._q_of(z_d, dz, dzd, z) if (ok & ~feasible).any() else ()
                else:
                    q_rows = np.array(
                        [
                            (self._phi_t2 @ rs[i] + self._Gx @ np.array((dz[i], dzd[i], z[i])))
                            for i in range(n)
                        ]
                    ).reshape(n, d.Nc)
                    q = [q_rows[:, j] for j in range(d.Nc)]
                    feasible = ok & qp.free_mask(*q, du_free, u_prev)
            status[feasible] = STATUS_SOLVED
            for i in np.flatnonzero(feasible).tolist():
                self._active[i] = None
            for i in np.flatnonzero(ok & ~feasible).tolist():
                status[i], move = self._constrained_step(
                    i, tuple(float(v[i]) for v in q), float(u_prev[i])
                )
                if move is not None:
                    du[i] = move
            self.solver_inaccurate += status == STATUS_SOLVED_INACCURATE
            self.solver_failures += (status != STATUS_SOLVED) & (status != STATUS_SOLVED_INACCURATE)
            self._status = status
        if self.du_max is not None:
            du = np.clip(du, -self.du_max, self.du_max)  # NaN stays NaN
        u1 = u_prev + du
        if self.constrain_thrust:
            u1 = np.clip(u1, 0.0, self._u1_max)
        self._du = u1 - u_prev
        self._u_prev = u1
        return u1

    # ------------------------------------------------------------------ reporting
    def signals(self) -> dict[str, Scalar]:
        """Last sample's applied move ``delta_U1`` (N) and, for OSQP, ``solver_status``.

        ``solver_status`` is OSQP's ``status_val`` (1 solved, 2 solved inaccurate, others
        failures, see ``osqp.SolverStatus``); 11 (unsolved) before the first call or when
        the solver was not called (a non-finite move or previous input).
        """
        out: dict[str, Scalar] = {"delta_U1": self._du}
        if self.solver == "osqp":
            out["solver_status"] = self._status
        return out

    def settings(self) -> dict[str, Any]:
        """Parameters as plain data (for reports and JSON)."""
        d = self.design
        return {
            "name": self.name,
            "Np": d.Np,
            "Nc": d.Nc,
            "r_w": d.r_w,
            "dt": d.dt,
            "sample_time": d.dt,
            "dt_mode": self.dt_mode,
            "alpha": d.alpha,
            "constraints": {
                "thrust": [0.0, self._u1_max] if self.constrain_thrust else None,
                "du_max": self.du_max,
            },
            "preview": self.preview,
            "solver": self.solver,
            "condition_number": d.condition_number,
            "K_y": d.K_y,
            "K_mpc": [float(v) for v in d.K_mpc],
        }


class _ExactQP:
    """The condensed MPC QP of one design, solved exactly; OSQP only finds the active set.

    ``min ½ ΔÛᵀ P ΔÛ + qᵀ ΔÛ  s.t.  l0 - U1_prev·shift <= A ΔÛ <= u0 - U1_prev·shift``,
    strictly convex (P = 2H). Three steps, cheapest first:

    1. The unconstrained optimum ΔÛ* = -P⁻¹q = H⁻¹Φᵀ(R̄_s r - F x) (its first entry from the
       design's gains K_y, K_mpc, so that an unconstrained sample gives the closed form
       exactly). If it satisfies every constraint it *is* the QP's unique optimum (KKT with
       all multipliers zero): no solver call. With the held set-point, ``screen``
       computes it from the closed-form gain rows without forming q (q is formed only when
       the screen fails); with preview, ``free_feasible`` from q.
    2. The active set of the run's previous sample (constraints bind in runs of samples): the
       equality-constrained optimum on that set is the QP's optimum exactly when it is primal
       feasible and its multipliers have the right signs (the KKT conditions, sufficient for
       a convex QP).
    3. Otherwise OSQP (warm-started); its duals (or failing them its primal activity) give
       the active set, which step 2's check turns into the exact optimum. When no candidate
       passes (OSQP stopped far from the optimum), OSQP's move is used and the solve is
       counted as inaccurate.

    The arithmetic of each step is generated once as straight-line Python with the matrices'
    entries as literals (zeros left out): for Nc = 3, numpy's per-call overhead or loops over
    tuples would cost several times the arithmetic. The same expressions evaluate on floats
    (one run) and on (N,) arrays (a batch), so that a batch reproduces single runs exactly.
    """

    def __init__(
        self,
        P: np.ndarray,
        A: np.ndarray,
        l0,
        u0,
        shift,
        scale: float,
        gains: np.ndarray,
        up_check: str,
    ) -> None:
        self.nc = P.shape[0]
        self._p = np.array(P, dtype=float)
        self._a = np.array(A, dtype=float)
        self.rows = [[float(v) for v in row] for row in A]
        self.l0 = [float(v) for v in l0]
        self.u0 = [float(v) for v in u0]
        self.shift = [float(v) for v in shift]
        # Far below OSQP's own tolerance, far above rounding on the N scale.
        self.primal_tol = 1e-9 * max(1.0, scale)
        self._cache: dict[tuple, Any] = {}
        neg_p_inv = (-np.linalg.inv(P)).tolist()
        q = [f"q{j}" for j in range(self.nc)]
        x = ["du0"] + [_dot(neg_p_inv[j], q) for j in range(1, self.nc)]
        lines = [f"x{j} = {x[j]}" for j in range(self.nc)]
        args = ", ".join([*q, "du0", "up"])
        scalar = [f"def free_feasible({args}):", *("    " + ln for ln in lines)]
        vector = [f"def free_mask({args}):", *("    " + ln for ln in lines), "    ok = True"]
        for check in self._row_checks([f"x{j}" for j in range(self.nc)]):
            scalar.append(f"    if not ({check}):\n        return False")
            vector.append(f"    ok = ok & ({check})")
        scalar.append("    return True")
        vector.append("    return ok")
        self.free_feasible = _compile("\n".join(scalar), "free_feasible")
        self.free_mask = _compile("\n".join(vector), "free_mask")
        self._generate_screen(gains, up_check)
        # Which rows the unconstrained optimum -P⁻¹q violates, as an active-set guess.
        full = [_dot(neg_p_inv[j], q) for j in range(self.nc)]
        guess = [f"def violations({', '.join([*q, 'up'])}):"]
        guess += [f"    x{j} = {full[j]}" for j in range(self.nc)]
        guess.append("    out = []")
        for i, (row, lo, hi, sh) in enumerate(
            zip(self.rows, self.l0, self.u0, self.shift, strict=True)
        ):
            value = _dot(row, [f"x{j}" for j in range(self.nc)])
            if sh != 0.0:
                value = f"{value} + up * {sh!r}"
            guess.append(f"    v = {value}")
            guess.append(f"    if v > {hi!r}:\n        out.append(({i}, 1))")
            guess.append(f"    elif v < {lo!r}:\n        out.append(({i}, -1))")
        guess.append("    return tuple(out)")
        self.violations = _compile("\n".join(guess), "violations")

    def _generate_screen(self, gains: np.ndarray, up_check: str) -> None:
        """Generate ``screen`` (one run) and ``screen_mask`` (a batch): the hot path of a
        sample with the set-point held over the horizon.

        ``screen(z_d, dz, dzd, z, up)`` returns the first move ΔÛ*_0 (N) when U1_prev passes
        ``up_check`` and the unconstrained optimum ΔÛ* satisfies every constraint (then it is
        the QP's unique optimum, KKT with all multipliers zero), else None.
        ``screen_mask(z_d, dz, dzd, z, du0, up)`` is the same feasibility test elementwise
        (the batch checks U1_prev and du0 itself), with the same arithmetic, so that a batch
        decides every sample as the single run does.

        ΔÛ*_j comes straight from the closed-form gains, gains[j] · (z_d, Δz, Δż, z) with
        gains[j] = (K_y,j, -K_mpc,j): half the operations of forming q and then -P⁻¹q, and
        ΔÛ*_0 is the law's own move (same operations as ``MPC.altitude_thrust``'s du_free,
        so an unconstrained sample gives the closed form exactly). Row values share their
        common prefix (U1_prev + ΔÛ_0 + ... + ΔÛ_j is the previous row's value + ΔÛ_j, the
        same floating-point operations as writing the sum out). When no constraint row
        bounds ΔÛ_0 alone, an explicit check keeps a non-finite move out.
        """
        nc = self.nc
        g = [[float(v) for v in row] for row in gains]
        k = g[0]
        # the operations of du_free in MPC.altitude_thrust, in its order
        du0 = f"({k[0]!r}) * z_d - (({-k[1]!r}) * dz + ({-k[2]!r}) * dzd + ({-k[3]!r}) * z)"
        self.du0_source = du0
        body = [f"    x0 = {du0}"]
        if nc > 1:
            # K_y,j multiplies z_d and (the last column of F being R̄_s) -z: one product
            body.append("    e = z_d - z")
            body += [f"    x{j} = {_dot(g[j][:3], ['e', 'dz', 'dzd'])}" for j in range(1, nc)]
        values, bounds = self._row_values([f"x{j}" for j in range(nc)])
        # a row on ΔÛ_0 alone with finite bounds fails on a NaN or infinite ΔÛ_0 (U1_prev is
        # finite once up_check passed): the closed form's non-finite move is then kept out
        bounded = any(
            row[0] != 0.0 and not any(row[1:]) and math.isfinite(lo) and math.isfinite(hi)
            for row, lo, hi in zip(self.rows, self.l0, self.u0, strict=True)
        )
        tol = self.primal_tol
        scalar = [
            "def screen(z_d, dz, dzd, z, up):",
            f"    if not ({up_check}):",
            "        return None",
        ]
        scalar += body
        vector = ["def screen_mask(z_d, dz, dzd, z, du0, up):", "    x0 = du0", *body[1:]]
        vector.append("    ok = True")
        if not bounded:
            scalar.append("    if not (x0 - x0 == 0.0):\n        return None")
        for (name, expr), (lo, hi) in zip(values, bounds, strict=True):
            scalar.append(f"    {name} = {expr}")
            scalar.append(f"    if not ({lo - tol!r} <= {name} <= {hi + tol!r}):")
            scalar.append("        return None")
            vector.append(f"    {name} = {expr}")
            vector.append(f"    ok = ok & ({lo - tol!r} <= {name}) & ({name} <= {hi + tol!r})")
        scalar.append("    return x0")
        vector.append("    return ok")
        self.screen = _compile("\n".join(scalar), "screen")
        self.screen_mask = _compile("\n".join(vector), "screen_mask")

    def _row_values(self, x: list[str]) -> tuple[list[tuple[str, str]], list[tuple[float, float]]]:
        """(name, expression) of each constraint row's value U1_prev·shift + Σ a·x, and its
        (lower, upper) bound; a row that extends an earlier one's terms reuses its value."""
        values: list[tuple[str, str]] = []
        terms_of: list[list[str]] = []
        for i, (row, sh) in enumerate(zip(self.rows, self.shift, strict=True)):
            terms = [] if sh == 0.0 else ["up" if sh == 1.0 else f"up * ({sh!r})"]
            terms += [
                n if a == 1.0 else f"({a!r}) * {n}" for a, n in zip(row, x, strict=True) if a != 0.0
            ]
            expr = " + ".join(terms) if terms else "0.0"
            # the longest earlier row whose terms start this row's: left-to-right addition
            # makes prefix + rest the same operations as the whole sum
            best = max(
                (r for r in range(i) if 0 < len(terms_of[r]) < len(terms)
                 and terms[: len(terms_of[r])] == terms_of[r]),
                key=lambda r: len(terms_of[r]),
                default=None,
            )  # fmt: skip
            if best is not None:
                expr = " + ".join([f"v{best}", *terms[len(terms_of[best]) :]])
            values.append((f"v{i}", expr))
            terms_of.append(terms)
        return values, list(zip(self.l0, self.u0, strict=True))

    def _row_checks(self, x: list[str]) -> list[str]:
        tol = self.primal_tol
        checks = []
        for row, lo, hi, sh in zip(self.rows, self.l0, self.u0, self.shift, strict=True):
            value = _dot(row, x)
            if sh != 0.0:
                value = f"{value} + up * {sh!r}"
            v = f"({value})"
            checks.append(f"({lo - tol!r} <= {v}) & ({v} <= {hi + tol!r})")
        return checks

    def candidates(self, previous: tuple | None, q: tuple, u_prev: float) -> list[tuple]:
        """Active sets to try before OSQP when ``previous`` (the last sample's, tried
        first by the caller) fails, in order, each once: the rows the unconstrained optimum
        violates (each at the bound it crosses), their union with ``previous``, and
        ``previous`` with one row dropped.

        A wrong guess costs one KKT check and is rejected by it, so the order only changes
        the speed, never the move.
        """
        violated = self.violations(*q, u_prev)
        out: list[tuple] = []
        if violated:
            out.append(violated)
        if previous is not None:
            if violated:
                rows = {i for i, _ in previous}
                union = tuple(sorted(previous + tuple(v for v in violated if v[0] not in rows)))
                out.append(union)
            for drop in range(len(previous)):
                smaller = previous[:drop] + previous[drop + 1 :]
                if smaller:
                    out.append(smaller)
        seen: set[tuple] = {previous} if previous is not None else set()
        unique = []
        for active in out:
            if active not in seen and len(active) <= self.nc:
                seen.add(active)
                unique.append(active)
        return unique

    def on_set(self, active: tuple, q: tuple, u_prev: float) -> tuple | None:
        """The QP's optimum if ``active`` ((row, +1 upper / -1 lower), ...) is its active set
        (checked by KKT), else None."""
        solve = self._cache.get(active)
        if solve is None:
            solve = self._cache[active] = self._generate(active)
        if solve is False:
            return None
        return solve(*q, u_prev)

    def _generate(self, active: tuple) -> Any:
        nc, k = self.nc, len(active)
        rows = self._a[[i for i, _ in active]]
        kkt = np.zeros((nc + k, nc + k))
        kkt[:nc, :nc] = self._p
        kkt[:nc, nc:] = rows.T
        kkt[nc:, :nc] = rows
        if not np.linalg.cond(kkt) < 1e14:  # dependent rows: not a valid active set
            return False
        inverse = np.linalg.inv(kkt)
        q = [f"q{j}" for j in range(nc)]
        b = [f"b{m}" for m in range(k)]
        lines = [f"def on_set({', '.join(q)}, up):"]
        for m, (i, side) in enumerate(active):
            bound = self.u0[i] if side > 0 else self.l0[i]
            sh = self.shift[i]
            lines.append(f"    b{m} = {bound!r}" + (f" - up * {sh!r}" if sh != 0.0 else ""))
        # [x; λ] = K⁻¹ [-q; b]
        for j in range(nc):
            coef = [-v for v in inverse[j, :nc]] + list(inverse[j, nc:])
            lines.append(f"    x{j} = {_dot(coef, q + b)}")
        # max() of one argument would iterate it: Nc = 1 has one q
        largest = ", ".join(f"abs({n})" for n in q)
        lines.append(f"    s = 1e-9 * (1.0 + {f'max({largest})' if nc > 1 else largest})")
        for m, (_, side) in enumerate(active):
            coef = [-v for v in inverse[nc + m, :nc]] + list(inverse[nc + m, nc:])
            lam = _dot(coef, q + b)
            wrong = f"({lam}) < -s" if side > 0 else f"({lam}) > s"
            lines.append(f"    if {wrong}:\n        return None")
        for check in self._row_checks([f"x{j}" for j in range(nc)]):
            lines.append(f"    if not ({check}):\n        return None")
        lines.append(f"    return ({', '.join(f'x{j}' for j in range(nc))},)")
        return _compile("\n".join(lines), "on_set")

    def from_osqp(self, x: np.ndarray, y: np.ndarray, q: tuple, u_prev: float):
        """(exact optimum, its active set) from OSQP's primal-dual point, or None."""
        ys = y.tolist()
        ymax = max((abs(v) for v in ys), default=0.0)
        tol = 1e-6 * max(ymax, 1e-12)
        by_dual = tuple((i, 1 if v > 0 else -1) for i, v in enumerate(ys) if abs(v) > tol)
        if by_dual:
            found = self.on_set(by_dual, q, u_prev)
            if found is not None:
                return found, by_dual
        xs = x.tolist()
        by_primal = []
        for i, (row, lo, hi, sh) in enumerate(
            zip(self.rows, self.l0, self.u0, self.shift, strict=True)
        ):
            value = sum(a * b for a, b in zip(row, xs, strict=True)) + u_prev * sh
            if abs(value - hi) <= 1e-6 * max(1.0, abs(hi)):
                by_primal.append((i, 1))
            elif abs(value - lo) <= 1e-6 * max(1.0, abs(lo)):
                by_primal.append((i, -1))
        primal = tuple(by_primal)
        if primal and primal != by_dual:
            found = self.on_set(primal, q, u_prev)
            if found is not None:
                return found, primal
        return None


def _dot(coefficients: Any, names: list[str]) -> str:
    """Source of Σ c·name with the coefficients as exact literals, zeros left out."""
    terms = [f"({float(c)!r}) * {n}" for c, n in zip(coefficients, names, strict=True) if c != 0.0]
    return " + ".join(terms) if terms else "0.0"


def _compile(source: str, name: str) -> Any:
    namespace: dict[str, Any] = {}
    exec(compile(source, f"<mpc {name}>", "exec"), namespace)  # noqa: S102 - generated above
    return namespace[name]


class _SolverHandle:
    """One OSQP instance with a lean update/solve path.

    The public ``OSQP.update``/``OSQP.solve`` wrappers cost about 25 µs per step in Python
    (infinity clipping, a namespace built from every info field, a warning on
    ``raise_error=None``); the compiled solver object they wrap does the same work in about
    8 µs here. It is used when present (osqp 1.x exposes it as ``OSQP._solver`` with
    ``update_data_vec``, ``solve``, ``info.status_val`` and ``solution.x``); otherwise the
    public API is used. Bounds are finite, so the wrapper's infinity clipping is not needed.
    """

    __slots__ = ("osqp", "_fast", "_raw")

    def __init__(self, solver: Any, *, fast: bool | None = None) -> None:
        self.osqp = solver
        raw = getattr(solver, "_solver", None)
        usable = raw is not None and all(
            hasattr(raw, a) for a in ("update_data_vec", "solve", "info", "solution")
        )
        self._fast = usable if fast is None else (fast and usable)
        self._raw = raw

    def solve(
        self, q: np.ndarray, lo: np.ndarray, hi: np.ndarray
    ) -> tuple[int, np.ndarray, np.ndarray]:
        """Update q, l, u and solve warm-started; return (status_val, moves x, duals y).

        The caller guarantees l <= u (OSQP would otherwise keep the old bounds and report
        solved): the bounds are l0 - U1_prev·shift and u0 - U1_prev·shift with u0 - l0 >= 0
        (checked once in ``_precompute``), so a finite U1_prev inside the thrust bounds is
        enough, and that is what :meth:`MPC.altitude_thrust` checks before calling.
        """
        if self._fast:
            raw = self._raw
            if lo.size:
                raw.update_data_vec(q=q, l=lo, u=hi)
            else:
                raw.update_data_vec(q=q, l=None, u=None)
            raw.solve()
            solution = raw.solution
            # Copies: the solver reuses its solution buffers on the next solve.
            return int(raw.info.status_val), np.array(solution.x), np.array(solution.y)
        if lo.size:
            self.osqp.update(q=q, l=lo, u=hi)
        else:
            self.osqp.update(q=q)
        res = self.osqp.solve(raise_error=False)
        return int(res.info.status_val), np.array(res.x), np.array(res.y)
