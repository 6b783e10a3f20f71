"""Stability evidence of the MPC (eq. (20), eq. (22)): closed-loop eigenvalues, discrete
Lyapunov matrix, Hessian conditioning, V(k) along a simulated step."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from quadanalysis.controllers.mpc import (
    MPCDesign,
    dt_for_condition_number,
    mpc_matrices,
    paper_condition_number,
)
from quadanalysis.formatting import format_number
from quadanalysis.params import QuadParams
from quadanalysis.runs import Runner
from quadanalysis.scenarios import get_scenario
from quadanalysis.settings import Settings
from quadanalysis.simulate import SimulationResult
from quadanalysis.stability.evidence import runner_for as _runner
from quadanalysis.stability.loops import (
    _pairs,
)


# --------------------------------------------------------------------------- MPC
def discrete_lyapunov(a: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Solution P of aᵀ P a − P = −q by the Kronecker form (I − aᵀ⊗aᵀ) vec P = vec q.

    Parameters
    ----------
    a : ndarray (n, n)
        Closed-loop matrix.
    q : ndarray (n, n)
        Symmetric weight.

    Returns
    -------
    ndarray (n, n)
        Symmetric P, unique when no two eigenvalues of ``a`` satisfy λi λj = 1; otherwise
        (for example an eigenvalue at 1) the equation has no unique solution and P is all NaN.
    """
    a = np.asarray(a, dtype=float)
    q = np.asarray(q, dtype=float)
    n = a.shape[0]
    lhs = np.eye(n * n) - np.kron(a.T, a.T)
    if np.linalg.cond(lhs) > 1e12:
        return np.full((n, n), np.nan)
    p = np.linalg.solve(lhs, q.reshape(-1)).reshape(n, n)
    return 0.5 * (p + p.T)


@dataclass(frozen=True, eq=False)
class DiscreteLoopStability:
    """Stability of x(k+1) = (A − B K) x(k).

    Attributes
    ----------
    closed_loop_matrix : ndarray (n, n)
    eigenvalues : ndarray complex (n,)
    spectral_radius : float
    stable : bool
        spectral radius < 1.
    Q, P : ndarray (n, n)
        Lyapunov weight and the solution of (A − BK)ᵀ P (A − BK) − P = −Q.
    lyapunov_eigenvalues : ndarray (n,)
        Eigenvalues of P (all > 0 ⟺ P > 0, which for Q > 0 is equivalent to stability).
    lyapunov_residual : float
        ‖Aclᵀ P Acl − P + Q‖_F / ‖Q‖_F (NaN when there is no unique P).
    """

    closed_loop_matrix: np.ndarray
    eigenvalues: np.ndarray
    spectral_radius: float
    stable: bool
    Q: np.ndarray
    P: np.ndarray
    lyapunov_eigenvalues: np.ndarray
    lyapunov_residual: float

    @property
    def lyapunov_min_eigenvalue(self) -> float:
        """Smallest eigenvalue of P (NaN when the Lyapunov equation has no unique solution)."""
        return float(np.min(self.lyapunov_eigenvalues))

    @property
    def positive_definite(self) -> bool:
        return bool(self.lyapunov_min_eigenvalue > 0.0)


def discrete_closed_loop_stability(
    A: np.ndarray, B: np.ndarray, K: np.ndarray, Q: np.ndarray | None = None
) -> DiscreteLoopStability:
    """Eigenvalues, spectral radius and Lyapunov matrix of A − B K for any gain K.

    Parameters
    ----------
    A : ndarray (n, n)
    B : ndarray (n, m)
    K : ndarray (m, n) or (n,)
    Q : ndarray (n, n), optional
        Lyapunov weight (default identity).

    Returns
    -------
    DiscreteLoopStability
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    K = np.asarray(K, dtype=float).reshape(B.shape[1], A.shape[0])
    Q = np.eye(A.shape[0]) if Q is None else np.asarray(Q, dtype=float)
    acl = A - B @ K
    eig = np.linalg.eigvals(acl)
    radius = float(np.max(np.abs(eig)))
    p = discrete_lyapunov(acl, Q)
    residual = float(np.linalg.norm(acl.T @ p @ acl - p + Q) / np.linalg.norm(Q))
    solvable = bool(np.all(np.isfinite(p)))
    return DiscreteLoopStability(
        closed_loop_matrix=acl,
        eigenvalues=eig,
        spectral_radius=radius,
        stable=radius < 1.0,
        Q=Q,
        P=p,
        lyapunov_eigenvalues=np.linalg.eigvalsh(p) if solvable else np.full(A.shape[0], np.nan),
        lyapunov_residual=residual,
    )


def mpc_conditioning_table(
    params: QuadParams,
    Np: int,
    Nc: int,
    r_w: float,
    dt: float,
    dts: list[float] | None = None,
    alphas: list[float] | None = None,
) -> dict[str, list[dict[str, Any]]]:
    """Hessian condition number (section 4) over the sample time Δt and over the exponential
    weight α.

    Parameters
    ----------
    params : QuadParams
    Np, Nc, r_w : int, int, float
        Horizons (samples) and move weight (m²/N²).
    dt : float
        Sample time of the α table, s.
    dts : list of float, optional
        Δt values, s (default 0.01, 0.02, the paper's Δt, 0.05, 0.1 and ``dt``).
    alphas : list of float, optional
        α values (default 1, 1.01, 1.02, 1.05, 1.1, 1.2).

    Returns
    -------
    dict
        ``over_dt`` and ``over_alpha``: rows with ``dt`` (s), ``dt2_over_m`` (s²/kg),
        ``alpha``, ``condition_number``, ``spectral_radius`` of that design's closed loop and
        ``stable``.
    """
    if dts is None:
        paper_dt = dt_for_condition_number(params, paper_condition_number(), Np, Nc, r_w)
        dts = sorted({0.01, 0.02, paper_dt, 0.05, 0.1, float(dt)})
    if alphas is None:
        alphas = [1.0, 1.01, 1.02, 1.05, 1.1, 1.2]

    def row(step: float, alpha: float) -> dict[str, Any]:
        design = mpc_matrices(params, step, Np, Nc, r_w, alpha)
        radius = float(np.max(np.abs(design.closed_loop_eigenvalues)))
        return {
            "dt": float(step),
            "dt2_over_m": float(step * step / params.m),
            "alpha": float(alpha),
            "condition_number": float(design.condition_number),
            "spectral_radius": radius,
            "stable": radius < 1.0,
        }

    return {
        "over_dt": [row(step, 1.0) for step in dts],
        "over_alpha": [row(dt, alpha) for alpha in alphas],
    }


def mpc_lyapunov_trajectory(
    result: SimulationResult, design: MPCDesign, P: np.ndarray, Q: np.ndarray
) -> dict[str, np.ndarray]:
    """V(k) = x̃ᵀ P x̃ of the augmented state along a simulated MPC run with a constant set-point.

    x̃(k) = [Δz(k), Δż(k), z(k) − r] is the augmented state of section 3.2 shifted to the
    equilibrium [0, 0, r] (K_y equals the last entry of K_mpc, so that point is an
    equilibrium of x(k+1) = (A − B K_mpc) x(k) + B K_y r).

    Parameters
    ----------
    result : SimulationResult
        Single run, recorded at a step that divides the MPC sample time.
    design : MPCDesign
    P, Q : ndarray (3, 3)
        Lyapunov solution and weight of the closed loop.

    Returns
    -------
    dict of ndarray
        ``k`` (samples), ``t`` (s), ``x`` (K, 3), ``V``, ``dV`` = V(k+1) − V(k) and
        ``dV_expected`` = −x̃(k)ᵀ Q x̃(k) (equal while no constraint is active), and
        ``value_function`` J*(k), the optimal cost of eq. (20) at each sample.
    """
    stride = int(round(design.dt / result.record_step))
    index = np.arange(0, result.t.size, stride)
    z = np.asarray(result.z)[index]
    zd = np.asarray(result.z_dot)[index]
    r = float(result.z_ref[-1])
    dz = np.concatenate([[0.0], np.diff(z)])
    dzd = np.concatenate([[0.0], np.diff(zd)])
    x_real = np.column_stack([dz, dzd, z])
    x = np.column_stack([dz, dzd, z - r])
    v = np.einsum("ki,ij,kj->k", x, P, x)
    expected = -np.einsum("ki,ij,kj->k", x, Q, x)[:-1]
    h = design.hessian
    free = design.Rs_bar[None, :] * r - x_real @ design.F.T  # (K, Np)
    du = np.linalg.solve(h, design.Phi.T @ free.T).T
    err = free - du @ design.Phi.T
    value = np.sum(err * err, axis=1) + design.r_w * np.sum(du * du, axis=1)
    return {
        "k": np.arange(index.size),
        "t": result.t[index],
        "x": x,
        "V": v,
        "dV": np.diff(v),
        "dV_expected": expected,
        "value_function": value,
    }


@dataclass(frozen=True, eq=False)
class MPCStability:
    """Stability evidence of the MPC design (section 3.2, eq. (22)).

    Attributes
    ----------
    design : MPCDesign
    loop : DiscreteLoopStability
        Of A − B·(gain_scale·K_mpc).
    gain_scale : float
    paper_condition_number : float
        Read from ``paper_results/table1.toml``.
    paper_dt : float
        Δt whose Hessian has the paper's condition number with α = 1 (the paper's cost), s.
    conditioning : dict
        :func:`mpc_conditioning_table`.
    closed_loop_zeros : ndarray complex
        Zeros of the reference → z closed loop (A − BK, B K_y, C).
    trajectory : dict or None
        :func:`mpc_lyapunov_trajectory` of the step run (None when not simulated).
    """

    design: MPCDesign
    loop: DiscreteLoopStability
    gain_scale: float
    paper_condition_number: float
    paper_dt: float
    conditioning: dict[str, list[dict[str, Any]]]
    closed_loop_zeros: np.ndarray
    trajectory: dict[str, np.ndarray] | None

    def to_dict(self, include_series: bool = False) -> dict[str, Any]:
        d, loop = self.design, self.loop
        out: dict[str, Any] = {
            "dt": d.dt,
            "Np": d.Np,
            "Nc": d.Nc,
            "r_w": d.r_w,
            "alpha": d.alpha,
            "gain_scale": self.gain_scale,
            "K_mpc": [float(v) for v in d.K_mpc],
            "K_y": float(d.K_y),
            "hessian_condition_number": float(d.condition_number),
            "paper_condition_number": self.paper_condition_number,
            "paper_dt": self.paper_dt,
            "condition_number_ratio_to_paper": float(
                d.condition_number / self.paper_condition_number
            ),
            "closed_loop_eigenvalues": _pairs(loop.eigenvalues),
            "closed_loop_zeros": _pairs(self.closed_loop_zeros),
            "spectral_radius": loop.spectral_radius,
            "stable": loop.stable,
            "lyapunov_Q": loop.Q.tolist(),
            "lyapunov_P": loop.P.tolist(),
            "lyapunov_min_eigenvalue": loop.lyapunov_min_eigenvalue,
            "lyapunov_positive_definite": loop.positive_definite,
            "lyapunov_residual": loop.lyapunov_residual,
            "conditioning": self.conditioning,
            "eq22_note": (
                "Eq. (22) is the receding-horizon argument of the paper's refs [16, 17]: the "
                "optimal cost is a Lyapunov function only with a terminal constraint (x(k+Np) "
                "= 0 or a terminal set and cost), which the paper does not state. Stability is "
                "shown here instead by the eigenvalues of A - B K_mpc and by V = x'Px with P "
                "from the discrete Lyapunov equation."
            ),
        }
        traj = self.trajectory
        if traj is not None:
            scale = max(1.0, float(np.max(np.abs(traj["V"]))))
            out["lyapunov_trajectory_monotone"] = bool(np.all(traj["dV"] <= 1e-12 * scale))
            out["lyapunov_trajectory_max_error"] = float(
                np.max(np.abs(traj["dV"] - traj["dV_expected"])) if traj["dV"].size else 0.0
            )
            jv = traj["value_function"]
            out["value_function_monotone"] = bool(
                np.all(np.diff(jv) <= 1e-12 * max(1.0, float(np.max(jv))))
            )
            if include_series:
                out["series"] = {
                    "k": traj["k"].tolist(),
                    "V": traj["V"].tolist(),
                    "value_function": jv.tolist(),
                }
        radius = loop.spectral_radius
        out["verdict"] = (
            f"MPC unconstrained closed loop {'stable' if loop.stable else 'UNSTABLE'}: "
            f"spectral radius {radius:.4f}; P "
            f"{'> 0' if loop.positive_definite else 'not positive definite'} "
            f"(min eigenvalue {loop.lyapunov_min_eigenvalue:.4g}); Hessian condition number "
            f"{format_number(d.condition_number, 3, style='ascii')} at dt = {d.dt:g} s against "
            f"the paper's {format_number(self.paper_condition_number, 3, style='ascii')} "
            f"(reached at dt = {self.paper_dt:.4g} s)."
        )
        return out


def _mpc_step_run(runner: Runner, controller: Any) -> SimulationResult:
    """The 1 m climb of the step scenario under the MPC, recorded at its sample times, through
    the run path; the duration is the scenario's rounded up to whole samples."""
    spec = get_scenario("step")
    dt = controller.sample_time
    samples = math.ceil(spec.duration / dt - 1e-9)
    return runner.run(controller, spec, duration=samples * dt, record_step=dt)


def mpc_stability(
    config: Settings | None = None,
    *,
    runner: Runner | None = None,
    gain_scale: float = 1.0,
    K: np.ndarray | None = None,
    Q: np.ndarray | None = None,
    simulate_step: bool = True,
) -> MPCStability:
    """Eigenvalues, spectral radius, Lyapunov matrix, conditioning and V(k) of the MPC.

    Parameters
    ----------
    config : Settings, optional
        Vehicle and MPC settings (defaults: the paper's Table 1, Δt = 0.05 s).
    runner : Runner, optional
        Builds the controller and runs the step (default: a new one for ``config``).
    gain_scale : float
        Multiplies K_mpc in the closed loop A − B·(gain_scale·K_mpc) (1 = the design); a
        destabilization test uses it.
    K : ndarray (3,), optional
        An arbitrary state gain replacing K_mpc.
    Q : ndarray (3, 3), optional
        Lyapunov weight (default identity).
    simulate_step : bool
        Run the step scenario and evaluate V(k) along it (only at gain_scale 1, K None and a
        stable closed loop).

    Returns
    -------
    MPCStability
    """
    runner = _runner(config, runner)
    config = runner.settings
    controller = runner.controller("mpc")
    design = controller.design
    gain = np.asarray(design.K_mpc if K is None else K, dtype=float) * gain_scale
    loop = discrete_closed_loop_stability(design.A, design.B, gain, Q)
    import control

    system = control.ss(loop.closed_loop_matrix, design.B * design.K_y, design.C, 0.0, design.dt)
    zeros = np.asarray(system.zeros(), dtype=complex)
    paper = paper_condition_number()
    # the paper's number is for its unweighted cost (alpha = 1, section 4)
    paper_dt = dt_for_condition_number(config.vehicle, paper, design.Np, design.Nc, design.r_w)
    conditioning = mpc_conditioning_table(
        config.vehicle, design.Np, design.Nc, design.r_w, design.dt
    )
    trajectory = None
    if simulate_step and K is None and gain_scale == 1.0 and loop.stable:
        result = _mpc_step_run(runner, controller)
        trajectory = mpc_lyapunov_trajectory(result, design, loop.P, loop.Q)
    return MPCStability(
        design=design,
        loop=loop,
        gain_scale=float(gain_scale),
        paper_condition_number=paper,
        paper_dt=paper_dt,
        conditioning=conditioning,
        closed_loop_zeros=zeros,
        trajectory=trajectory,
    )


def mpc_evidence(runner: Runner, name: str = "mpc") -> MPCStability:
    """The registry's MPC analyser: :func:`mpc_stability` on ``runner``'s settings."""
    return mpc_stability(runner=runner)
