"""Settings dataclasses of the paper's three laws: the keys of ``[pid]``, ``[mpc]`` and
``[smc]``, with the paper's Table 1 values as defaults (``paper_results/table1.toml``).

Each field is a keyword of the controller's constructor; values are checked by building the
controller (its constructor holds the rules), once, when the settings are loaded. ``None``
means the constructor's own default.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from quadanalysis.table1 import table1_defaults

__all__ = ["PIDSettings", "MPCSettings", "SMCSettings"]


def _table1(controller: str, key: str):
    return field(default_factory=lambda: table1_defaults(controller)[key])


@dataclass(frozen=True)
class PIDSettings:
    """``[pid]``: gains (Table 1) and sample time of eq. (19).

    Attributes
    ----------
    Kp, Ki, Kd : float
        N/m, N/(m·s), N·s/m.
    dt : float
        Sample time, s.
    derivative_filter : float or None
        Low-pass time constant on ė, s (None: none, as the paper).
    anti_windup : {None, "clamping", "back-calculation"}
    tracking_time : float or None
        Back-calculation time constant, s.
    """

    Kp: float = _table1("pid", "Kp")
    Ki: float = _table1("pid", "Ki")
    Kd: float = _table1("pid", "Kd")
    dt: float = 1e-3
    derivative_filter: float | None = None
    anti_windup: str | None = None
    tracking_time: float | None = None


@dataclass(frozen=True)
class MPCSettings:
    """``[mpc]``: horizons and weight (Table 1), sample time and options of eq. (20).

    Attributes
    ----------
    Np, Nc : int
        Prediction and control horizons, samples.
    r_w : float
        Move weight (> 0).
    dt : float or "paper"
        Sample time, s; "paper" is the Δt whose Hessian condition number is the paper's
        2.04e4.
    alpha : float
        Exponential weighting (1: none).
    du_max : float or None
        Bound on |ΔU1| per sample, N.
    preview : bool
        Future reference over the horizon (beyond the paper).
    constrain_thrust : bool or None
        Thrust bounds in the QP; None: follow the run's thrust limits (the run path decides).
    solver : {"osqp", "closed-form"}
    """

    Np: int = _table1("mpc", "Np")
    Nc: int = _table1("mpc", "Nc")
    r_w: float = _table1("mpc", "r_w")
    dt: float | str = 0.05
    alpha: float = 1.0
    du_max: float | None = None
    preview: bool = False
    constrain_thrust: bool | None = None
    solver: str = "osqp"


@dataclass(frozen=True)
class SMCSettings:
    """``[smc]``: gains (Table 1), switching function and sample time of eq. (21).

    Attributes
    ----------
    Ka : float
        Switching gain, m/s² (> 0: finite-time reaching needs it).
    Kb, c : float
        1/s.
    switching : {"sgn", "sat", "tanh"}
    boundary_layer : float
        φ, m/s.
    dt : float
        Sample time, s.
    min_tilt_cosine : float
    tilt_guard : str
    """

    Ka: float = _table1("smc", "Ka")
    Kb: float = _table1("smc", "Kb")
    c: float = _table1("smc", "c")
    switching: str = "sgn"
    boundary_layer: float = 0.1
    dt: float = 1e-3
    min_tilt_cosine: float = 0.1
    tilt_guard: str = "clamp"
