"""Settings dataclasses of the paper's three laws: the keys of ``[pid]``, ``[mpc]`` and
``[smc]``, with the paper's Table 1 values as defaults (``paper_results/table1.toml``).

Each field is a keyword of the controller's constructor; values are checked by building the
controller (its constructor holds the rules), once, when the settings are loaded. ``None``
means the constructor's own default (the key is left out of the file).

Each field's metadata gives its ``unit``, a one-line ``help`` and the ``allowed`` values, for the
config reference and ``quadanalysis list config``; a test probes the loader with values at the
edges of ``allowed``, so the text and the rules cannot drift apart.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from quadanalysis.table1 import table1_defaults

__all__ = ["PIDSettings", "MPCSettings", "SMCSettings"]


def _meta(unit: str, help: str, allowed: str) -> dict[str, str]:
    return {"unit": unit, "help": help, "allowed": allowed}


def _table1(controller: str, key: str, unit: str, help: str, allowed: str):
    return field(
        default_factory=lambda: table1_defaults(controller)[key],
        metadata=_meta(unit, help + " (Table 1)", allowed),
    )


_SAMPLE_TIME = "> 0, a whole multiple of [simulation] plant_step"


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

    Kp: float = _table1("pid", "Kp", "N/m", "proportional gain", ">= 0")
    Ki: float = _table1("pid", "Ki", "N/(m s)", "integral gain", ">= 0")
    Kd: float = _table1("pid", "Kd", "N s/m", "derivative gain", ">= 0")
    dt: float = field(default=1e-3, metadata=_meta("s", "sample time", _SAMPLE_TIME))
    derivative_filter: float | None = field(
        default=None,
        metadata=_meta("s", "low-pass time constant on the error rate (unset: none)", "> 0"),
    )
    anti_windup: str | None = field(
        default=None,
        metadata=_meta(
            "",
            "integrator anti-windup (unset: none, as the paper)",
            'one of "clamping", "back-calculation"',
        ),
    )
    tracking_time: float | None = field(
        default=None,
        metadata=_meta("s", "back-calculation time constant (unset: sqrt(Kd/Ki))", "> 0"),
    )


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

    Np: int = _table1("mpc", "Np", "samples", "prediction horizon N_p", "an integer >= Nc")
    Nc: int = _table1("mpc", "Nc", "samples", "control horizon N_c", "an integer >= 1")
    r_w: float = _table1("mpc", "r_w", "m^2/N^2", "move weight on (dU1)^2", "> 0")
    dt: float | str = field(
        default=0.05,
        metadata=_meta(
            "s",
            'sample time; "paper": the dt whose Hessian condition number is 2.04e4',
            _SAMPLE_TIME + '; or "paper"',
        ),
    )
    alpha: float = field(
        default=1.0, metadata=_meta("1", "exponential weighting (1: none)", ">= 1")
    )
    du_max: float | None = field(
        default=None, metadata=_meta("N", "bound on |dU1| per sample (unset: none)", "> 0")
    )
    preview: bool = field(
        default=False,
        metadata=_meta("", "use the future reference over the horizon", "true or false"),
    )
    constrain_thrust: bool | None = field(
        default=None,
        metadata=_meta(
            "",
            "thrust bounds in the QP (unset: follow the run's thrust limits)",
            "true or false",
        ),
    )
    solver: str = field(
        default="osqp",
        metadata=_meta("", "QP solver of each move", 'one of "osqp", "closed-form"'),
    )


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

    Ka: float = _table1("smc", "Ka", "m/s^2", "switching gain", "> 0")
    Kb: float = _table1("smc", "Kb", "1/s", "proportional reaching gain", ">= 0")
    c: float = _table1("smc", "c", "1/s", "sliding-surface slope", "> 0")
    switching: str = field(
        default="sgn",
        metadata=_meta("", "switching function (sgn: the paper's)", 'one of "sgn", "sat", "tanh"'),
    )
    boundary_layer: float = field(
        default=0.1, metadata=_meta("m/s", "boundary-layer width phi of sat and tanh", "> 0")
    )
    dt: float = field(default=1e-3, metadata=_meta("s", "sample time", _SAMPLE_TIME))
    min_tilt_cosine: float = field(
        default=0.1, metadata=_meta("1", "smallest cos(phi) cos(theta) divided by", "in (0, 1)")
    )
    tilt_guard: str = field(
        default="clamp",
        metadata=_meta(
            "",
            "below min_tilt_cosine: clamp the divisor, or stop with an error",
            'one of "clamp", "error"',
        ),
    )
