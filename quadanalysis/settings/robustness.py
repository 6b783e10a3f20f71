"""The ``[robustness]`` config section: keys, defaults, validation.

Every key is optional. Unknown keys and bad values raise :class:`~quadanalysis.config.ConfigError`
(a ``ValueError``) naming the key, e.g. ``config key [robustness] foo is unknown (allowed: …)``.

Uncertainty and disturbance models (the controller keeps its nominal model, the plant differs):

=====================  ==============  ==========================================================
key                    default         meaning
=====================  ==============  ==========================================================
samples                1000            Monte-Carlo draws per controller for the CLI
                                       (``quadanalysis robustness``)
report_samples         200             draws used by :func:`robustness_summary` for the report
                                       (Monte-Carlo part about 5-9 s for the three controllers
                                       on the shared 2-core machine; see bench_robustness.py)
seed                   20240607        the campaign's seed: draw i's parameters and noise come
                                       from ``numpy.random.SeedSequence(seed, spawn_key=(i, k))``
effects                all             effects switched on: any of ``mass``, ``thrust_factor``,
                                       ``disturbance``, ``gust``, ``motor_lag``, ``noise``,
                                       ``delay``, ``saturation``
mass_range             [-0.3, 0.3]     actual mass m' = m (1 + δ), δ uniform in the range
thrust_factor_range    [-0.1, 0.1]     b_true/b_nominal = 1 + δ: U1_actual = (1 + δ) U1
disturbance_force      [-1.0, 1.0]     constant vertical force, N, uniform (positive down, added
                                       to m z̈)
gust_amplitude         [-2.0, 2.0]     peak of a (1 − cos) gust force, N, uniform
gust_start             5.0             gust onset, s
gust_period            1.0             gust duration, s: F(t) = A/2 (1 − cos(2π (t − t0)/T))
motor_lag              [0.0, 0.05]     first-order motor time constant τ, s, uniform
                                       (Ṫ = (U1 − T)/τ, T the applied thrust)
noise_z                0.01            std of the white measurement noise on z, m
noise_z_dot            0.05            std of the noise on ż, m/s
delay_samples          0               controller output applied this many samples late
sample_time            (own)           PID and SMC sample time, s (MPC keeps its design Δt)
saturate               true            0 ≤ U1 ≤ U1_max (nominal vehicle's limit)
=====================  ==============  ==========================================================

Criteria and scenario: ``settle_band`` (0.02, fraction of the step), ``overshoot_limit_pct``
(20, %), ``duration`` (20 s), ``step_height`` (1 m climb), ``record_step`` (0.01 s).

Sweeps (one parameter at a time, every other effect off except saturation): ``sweep_points``
(16), ``mass_sweep`` ([-0.5, 1.0], relative), ``disturbance_sweep`` ([0, 7.5] N),
``motor_lag_sweep`` ([0, 0.3] s), ``noise_sweep`` ([0, 15], a factor on (noise_z,
noise_z_dot)); ``stability_check`` (true): the PID stability-bound sweeps.

Execution (how a campaign runs; none of them changes a number, so none is part of the settings
hash a checkpoint records, nor of :meth:`RobustnessSettings.to_dict`):

=====================  ==============  ==========================================================
key                    default         meaning
=====================  ==============  ==========================================================
workers                "auto"          local worker processes; "auto": this process for up to
                                       ``AUTO_IN_PROCESS_SAMPLES`` draws, else one per core; 1
                                       runs in this process
scheduler              (none)          a Dask distributed scheduler, ``"tcp://host:8786"``, or
                                       ``"local"`` for a LocalCluster on 127.0.0.1 (needs the
                                       optional extra ``distributed``)
chunk_size             "auto"          draws per chunk (the unit of work, of progress and of a
                                       checkpoint)
checkpoint             (none)          directory for finished chunks; the same command resumes
=====================  ==============  ==========================================================

Coupled 6-DOF: ``coupled_tilts_deg`` ([10, 20, 30], initial roll), ``coupled_duration`` (5 s),
``torque_disturbance`` (0.5 N·m roll torque), ``torque_start`` (1 s), ``torque_duration``
(0.1 s), ``attitude_natural_frequency`` (10 rad/s), ``attitude_damping`` (0.7).
"""

from __future__ import annotations

import math
import re
from dataclasses import asdict, dataclass, field, fields
from typing import Any

from quadanalysis.settings.errors import ConfigError

__all__ = [
    "AUTO_IN_PROCESS_SAMPLES",
    "EFFECTS",
    "EXECUTION_KEYS",
    "RobustnessSettings",
    "check_scheduler",
    "robustness_settings",
]

#: Keys of ``[robustness]`` that choose how a campaign runs, never what it computes.
EXECUTION_KEYS: tuple[str, ...] = ("workers", "scheduler", "chunk_size", "checkpoint")

#: Largest campaign that ``workers = "auto"`` runs in this process (draws per controller):
#: below it, starting worker processes costs more than it saves.
AUTO_IN_PROCESS_SAMPLES = 1000

#: Names of the effects that ``effects`` switches.
EFFECTS: tuple[str, ...] = (
    "mass",
    "thrust_factor",
    "disturbance",
    "gust",
    "motor_lag",
    "noise",
    "delay",
    "saturation",
)


def _setting(unit: str, help: str, allowed: str) -> dict[str, str]:
    """Field metadata read by the config reference (:mod:`quadanalysis.settings.reference`)."""
    return {"unit": unit, "help": help, "allowed": allowed}


@dataclass(frozen=True)
class RobustnessSettings:
    """Validated ``[robustness]`` settings (module docstring for the meaning and units)."""

    samples: int = field(
        default=1000,
        metadata=_setting(
            "draws",
            "Monte-Carlo draws per controller for quadanalysis robustness",
            "an integer >= 1",
        ),
    )
    report_samples: int = field(
        default=200,
        metadata=_setting(
            "draws", "Monte-Carlo draws per controller in the report", "an integer >= 1"
        ),
    )
    seed: int = field(
        default=20240607,
        metadata=_setting(
            "", "seed: draw i uses SeedSequence(seed, spawn_key=(i, k))", "an integer >= 0"
        ),
    )
    effects: tuple[str, ...] = field(
        default=EFFECTS,
        metadata=_setting(
            "",
            "effects switched on",
            "a list of " + ", ".join(f'"{effect}"' for effect in EFFECTS),
        ),
    )
    mass_range: tuple[float, float] = field(
        default=(-0.3, 0.3),
        metadata=_setting(
            "1",
            "actual mass m (1 + delta), delta uniform in the range",
            "[low, high] with low <= high (or one number); both ends > -1",
        ),
    )
    thrust_factor_range: tuple[float, float] = field(
        default=(-0.1, 0.1),
        metadata=_setting(
            "1",
            "thrust factor b_true/b = 1 + delta, delta uniform in the range",
            "[low, high] with low <= high (or one number); both ends > -1",
        ),
    )
    disturbance_force: tuple[float, float] = field(
        default=(-1.0, 1.0),
        metadata=_setting(
            "N",
            "constant vertical force, uniform (positive down)",
            "[low, high] with low <= high (or one number)",
        ),
    )
    gust_amplitude: tuple[float, float] = field(
        default=(-2.0, 2.0),
        metadata=_setting(
            "N",
            "peak of a (1 - cos) gust force, uniform",
            "[low, high] with low <= high (or one number)",
        ),
    )
    gust_start: float = field(
        default=5.0,
        metadata=_setting("s", "gust onset", "a finite number >= 0"),
    )
    gust_period: float = field(
        default=1.0,
        metadata=_setting("s", "gust duration", "a finite number > 0"),
    )
    motor_lag: tuple[float, float] = field(
        default=(0.0, 0.05),
        metadata=_setting(
            "s",
            "first-order motor time constant, uniform",
            "[low, high] with low <= high (or one number); both ends >= 0",
        ),
    )
    noise_z: float = field(
        default=0.01,
        metadata=_setting("m", "std of the white measurement noise on z", "a finite number >= 0"),
    )
    noise_z_dot: float = field(
        default=0.05,
        metadata=_setting("m/s", "std of the measurement noise on z_dot", "a finite number >= 0"),
    )
    delay_samples: int = field(
        default=0,
        metadata=_setting(
            "samples", "controller output applied this many samples late", "an integer >= 0"
        ),
    )
    sample_time: float | None = field(
        default=None,
        metadata=_setting(
            "s",
            "PID, SMC and LQR sample time (unset: their own; the MPC keeps its design dt)",
            "a finite number > 0, a whole multiple of [simulation] plant_step",
        ),
    )
    saturate: bool = field(
        default=True,
        metadata=_setting(
            "", "clamp 0 <= U1 <= U1_max (the nominal vehicle's limit)", "true or false"
        ),
    )
    settle_band: float = field(
        default=0.02,
        metadata=_setting("1", "settling band, fraction of the step", "in (0, 1)"),
    )
    overshoot_limit_pct: float = field(
        default=20.0,
        metadata=_setting("%", "largest overshoot of a successful draw", "a finite number >= 0"),
    )
    duration: float = field(
        default=20.0,
        metadata=_setting("s", "length of each run", "a finite number > 0"),
    )
    step_height: float = field(
        default=1.0,
        metadata=_setting("m", "climb of the step", "a finite number > 0"),
    )
    record_step: float = field(
        default=0.01,
        metadata=_setting("s", "record interval of the runs", "a finite number > 0"),
    )
    sweep_points: int = field(
        default=16,
        metadata=_setting("points", "values per one-parameter sweep", "an integer >= 2"),
    )
    mass_sweep: tuple[float, float] = field(
        default=(-0.5, 1.0),
        metadata=_setting(
            "1",
            "mass deviation m'/m - 1 swept",
            "[low, high] with low <= high (or one number); both ends > -1",
        ),
    )
    disturbance_sweep: tuple[float, float] = field(
        default=(0.0, 7.5),
        metadata=_setting(
            "N", "constant force swept", "[low, high] with low <= high (or one number)"
        ),
    )
    motor_lag_sweep: tuple[float, float] = field(
        default=(0.0, 0.3),
        metadata=_setting(
            "s",
            "motor time constant swept",
            "[low, high] with low <= high (or one number); both ends >= 0",
        ),
    )
    noise_sweep: tuple[float, float] = field(
        default=(0.0, 15.0),
        metadata=_setting(
            "1",
            "factor on (noise_z, noise_z_dot) swept",
            "[low, high] with low <= high (or one number); both ends >= 0",
        ),
    )
    stability_check: bool = field(
        default=True,
        metadata=_setting("", "run the PID stability-bound sweeps", "true or false"),
    )
    coupled_tilts_deg: tuple[float, ...] = field(
        default=(10.0, 20.0, 30.0),
        metadata=_setting(
            "deg",
            "initial roll angles of the coupled 6-DOF runs",
            "a non-empty list of angles in [0, 80)",
        ),
    )
    coupled_duration: float = field(
        default=5.0,
        metadata=_setting("s", "length of each coupled run", "a finite number > 0"),
    )
    torque_disturbance: float = field(
        default=0.5,
        metadata=_setting("N m", "roll-torque pulse of the coupled runs", "a finite number"),
    )
    torque_start: float = field(
        default=1.0,
        metadata=_setting("s", "start of the torque pulse", "a finite number >= 0"),
    )
    torque_duration: float = field(
        default=0.1,
        metadata=_setting("s", "length of the torque pulse", "a finite number > 0"),
    )
    attitude_natural_frequency: float = field(
        default=10.0,
        metadata=_setting(
            "rad/s", "natural frequency of the attitude loops", "a finite number > 0"
        ),
    )
    attitude_damping: float = field(
        default=0.7,
        metadata=_setting("1", "damping ratio of the attitude loops", "a finite number >= 0"),
    )
    workers: int | None = field(
        default=None,
        metadata=_setting(
            "processes",
            "local worker processes of a campaign, or the size of a local Dask cluster (unset: "
            "this process up to 1000 draws, else one per core; 1: this process)",
            'an integer >= 1 or "auto"',
        ),
    )
    scheduler: str | None = field(
        default=None,
        metadata=_setting(
            "",
            "Dask distributed scheduler for a campaign's chunks (unset: none; needs the "
            "optional extra distributed)",
            '"local" or tcp://host[:port]',
        ),
    )
    chunk_size: int | None = field(
        default=None,
        metadata=_setting(
            "draws",
            "draws per chunk of a campaign (unset: 250, at least 100, fewer for small campaigns)",
            'an integer >= 1 or "auto"',
        ),
    )
    checkpoint: str | None = field(
        default=None,
        metadata=_setting(
            "",
            "directory for a campaign's finished chunks; the same command resumes (unset: none)",
            "a directory path",
        ),
    )
    # not a config key: what a caller attaches to the settings
    extra: dict[str, Any] = field(
        default_factory=dict, compare=False, repr=False, metadata={"config": False}
    )

    def enabled(self, effect: str) -> bool:
        """Whether ``effect`` (one of :data:`EFFECTS`) is switched on."""
        return effect in self.effects

    def to_dict(self, *, execution: bool = False) -> dict[str, Any]:
        """Plain data (lists for tuples), for JSON.

        ``execution=True`` keeps the :data:`EXECUTION_KEYS` (left out by default: they do not
        change any number, so a campaign's output does not depend on them).
        """
        out = asdict(self)
        out.pop("extra")
        if not execution:
            for key in EXECUTION_KEYS:
                out.pop(key)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in out.items()}


_RANGE_KEYS = {
    "mass_range": (-1.0, False),
    "thrust_factor_range": (-1.0, False),
    "disturbance_force": (None, False),
    "gust_amplitude": (None, False),
    "motor_lag": (0.0, True),
    "mass_sweep": (-1.0, False),
    "disturbance_sweep": (None, False),
    "motor_lag_sweep": (0.0, True),
    "noise_sweep": (0.0, True),
}
_INT_KEYS = {"samples": 1, "report_samples": 1, "seed": 0, "delay_samples": 0, "sweep_points": 2}
_BOOL_KEYS = ("saturate", "stability_check")
_POSITIVE_KEYS = (
    "gust_period",
    "duration",
    "step_height",
    "record_step",
    "coupled_duration",
    "torque_duration",
    "attitude_natural_frequency",
    "sample_time",
)
_NON_NEGATIVE_KEYS = (
    "gust_start",
    "noise_z",
    "noise_z_dot",
    "overshoot_limit_pct",
    "torque_start",
    "attitude_damping",
)
_ANY_NUMBER_KEYS = ("torque_disturbance",)


def _bad(key: str, value: Any, allowed: str) -> ConfigError:
    return ConfigError(f"config key [robustness] {key}={value!r} is invalid: {allowed}")


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _range(key: str, value: Any, minimum: float | None, inclusive: bool) -> tuple[float, float]:
    if _is_number(value):
        value = [value, value]
    ok = isinstance(value, list | tuple) and len(value) == 2 and all(map(_is_number, value))
    if not ok or value[0] > value[1]:
        raise _bad(key, value, "must be [low, high] with finite numbers, low <= high")
    low, high = float(value[0]), float(value[1])
    if minimum is not None and (low < minimum if inclusive else low <= minimum):
        relation = ">=" if inclusive else ">"
        raise _bad(key, value, f"both ends must be {relation} {minimum:g}")
    return low, high


_SCHEDULER = re.compile(r"^(tcp|tls)://(\[[0-9a-fA-F:.]+\]|[A-Za-z0-9_.-]+)(:[0-9]{1,5})?/?$")


def check_scheduler(value: Any) -> str | None:
    """Why ``value`` is not a scheduler address (None when it is one).

    Allowed: ``"local"`` (a LocalCluster on this machine) or ``tcp://host[:port]`` /
    ``tls://host[:port]`` (an existing Dask distributed scheduler; port 8786 by default).
    """
    if value == "local":
        return None
    match = _SCHEDULER.match(value) if isinstance(value, str) else None
    if match and (match.group(3) is None or 1 <= int(match.group(3)[1:]) <= 65535):
        return None
    return 'must be "local" or a scheduler address tcp://host[:port]'


def robustness_settings(source: Any = None) -> RobustnessSettings:
    """Validate the ``[robustness]`` section of a config (or a dict of its keys).

    Parameters
    ----------
    source : Settings, RobustnessSettings, dict or None
        Loaded :class:`~quadanalysis.settings.Settings` (its validated ``robustness``), the
        section itself as a dict, or None for the defaults.

    Returns
    -------
    RobustnessSettings

    Raises
    ------
    ConfigError
        For an unknown key or a bad value; the message names the key.
    """
    if source is None:
        data: dict[str, Any] = {}
    elif isinstance(source, RobustnessSettings):
        return source
    elif isinstance(getattr(source, "robustness", None), RobustnessSettings):
        return source.robustness
    elif isinstance(source, dict):
        data = dict(source)
    else:
        raise TypeError("source must be Settings, RobustnessSettings, a dict or None")
    allowed = tuple(f.name for f in fields(RobustnessSettings) if f.name != "extra")
    values: dict[str, Any] = {}
    for key, value in data.items():
        if key not in allowed:
            raise ConfigError(
                f"config key [robustness] {key} is unknown (allowed: {', '.join(sorted(allowed))})"
            )
        if key in _RANGE_KEYS:
            values[key] = _range(key, value, *_RANGE_KEYS[key])
        elif key in _INT_KEYS:
            if not (isinstance(value, int) and not isinstance(value, bool)):
                raise _bad(key, value, f"must be an integer >= {_INT_KEYS[key]}")
            if value < _INT_KEYS[key]:
                raise _bad(key, value, f"must be an integer >= {_INT_KEYS[key]}")
            values[key] = int(value)
        elif key in _BOOL_KEYS:
            if not isinstance(value, bool):
                raise _bad(key, value, "must be true or false")
            values[key] = value
        elif key in _POSITIVE_KEYS:
            if not (_is_number(value) and value > 0):
                raise _bad(key, value, "must be a finite number > 0")
            values[key] = float(value)
        elif key in _NON_NEGATIVE_KEYS:
            if not (_is_number(value) and value >= 0):
                raise _bad(key, value, "must be a finite number >= 0")
            values[key] = float(value)
        elif key in _ANY_NUMBER_KEYS:
            if not _is_number(value):
                raise _bad(key, value, "must be a finite number")
            values[key] = float(value)
        elif key == "settle_band":
            if not (_is_number(value) and 0 < value < 1):
                raise _bad(key, value, "must be a number in (0, 1)")
            values[key] = float(value)
        elif key == "effects":
            ok = isinstance(value, list | tuple) and all(isinstance(v, str) for v in value)
            if not ok or any(v not in EFFECTS for v in value):
                raise _bad(key, value, f"must be a list of effect names ({', '.join(EFFECTS)})")
            values[key] = tuple(v for v in EFFECTS if v in value)
        elif key in ("workers", "chunk_size"):
            if value == "auto":
                continue
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= 1):
                raise _bad(key, value, 'must be an integer >= 1 or "auto"')
            values[key] = int(value)
        elif key == "scheduler":
            reason = check_scheduler(value)
            if reason is not None:
                raise _bad(key, value, reason)
            values[key] = value
        elif key == "checkpoint":
            if not (isinstance(value, str) and value.strip()):
                raise _bad(key, value, "must be a directory path (a non-empty string)")
            values[key] = value
        elif key == "coupled_tilts_deg":
            ok = isinstance(value, list | tuple) and len(value) >= 1
            if not ok or not all(_is_number(v) and 0 <= v < 80 for v in value):
                raise _bad(key, value, "must be a non-empty list of angles in [0, 80) degrees")
            values[key] = tuple(float(v) for v in value)
        else:  # pragma: no cover - every field is classified above
            raise AssertionError(key)
    return RobustnessSettings(**values)
