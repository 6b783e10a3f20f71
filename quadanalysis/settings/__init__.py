"""Settings: a TOML config file validated once into one typed, frozen :class:`Settings`.

Example::

    [vehicle]
    preset = "os4-ii"     # or any field of QuadParams: m = 1.0
    [pid]
    Kp = 10.0
    [mpc]
    dt = "paper"          # the sample time whose Hessian condition number is the paper's 2.04e4
    [smc]
    switching = "tanh"
    boundary_layer = 0.05
    [simulation]
    plant_step = 0.001

Every command loads its config through :func:`load_settings`, which checks the whole file —
every section, the controllers' values (by building each controller once: their constructors
hold the rules), and the cross-field rules below — before any work is done and before anything
is written. A value any command would refuse is refused by all, with the same one line
naming ``[section] key``, the value and what is allowed (:class:`ConfigError`).

Cross-field rules (here and nowhere else):

* Each controller's sample time, and ``[robustness] sample_time``, is a whole multiple of
  ``[simulation] plant_step`` — except a *derived* sample time (``[mpc] dt = "paper"``,
  Δt ≈ 0.04826 s), for which the run path picks the largest plant step not above the
  configured one that divides it.
* Weights and gains the theory needs positive: ``[mpc] r_w > 0`` (the Hessian
  ΦᵀΦ + r_w I of eq. (20) is singular for Nc > rank Φ otherwise), ``[smc] Ka > 0`` (finite-time
  reaching, eq. (25)).
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import tomllib
from collections.abc import Iterator, Mapping
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from quadanalysis.budget import Limits, limits_from, mpc_design_part
from quadanalysis.controllers.registry import CONTROLLER_NAMES, REGISTRY, build_controller
from quadanalysis.model import KINEMATICS
from quadanalysis.params import PRESETS, QuadParams
from quadanalysis.settings.errors import ConfigError
from quadanalysis.settings.robustness import RobustnessSettings, robustness_settings

__all__ = [
    "ConfigError",
    "check_study",
    "pid_bounds_problem",
    "Limits",
    "MAX_CONFIG_BYTES",
    "ReportSettings",
    "RobustnessSettings",
    "Settings",
    "SimulationSettings",
    "SIMULATION_KEYS",
    "load_settings",
    "parse_settings",
]


def _setting(unit: str, help: str, allowed: str) -> dict[str, str]:
    """Field metadata read by the config reference (:mod:`quadanalysis.settings.reference`)."""
    return {"unit": unit, "help": help, "allowed": allowed}


_DIVIDES_SAMPLE_TIMES = (
    "a finite number > 0 that divides each sample time ([pid], [smc], [lqr], [mpc] dt "
    "and [robustness] sample_time)"
)


@dataclass(frozen=True, eq=False)  # compared as a mapping, as the older dict was
class SimulationSettings(Mapping):
    """``[simulation]``: engine settings.

    A read-only mapping too (``settings.simulation["plant_step"]``), as the older
    ``Config.simulation`` dict was.

    Attributes
    ----------
    plant_step : float
        RK4 step of the plant, s.
    divergence_bound : float
        |z − z_d| beyond which a run is diverged, m (inf: only a non-finite state).
    saturate : bool
        Clamp 0 ≤ U1 ≤ U1_max (the paper's figures run without).
    kinematics : {"paper", "exact"}
        Attitude kinematics of the 6-DOF model (:mod:`quadanalysis.model`): the paper's
        small-angle reading (Euler-angle rates = body rates) or the exact ZYX map.
    """

    plant_step: float = field(
        default=1e-3, metadata=_setting("s", "RK4 step of the plant", _DIVIDES_SAMPLE_TIMES)
    )
    divergence_bound: float = field(
        default=100.0,
        metadata=_setting(
            "m",
            "|z - z_d| beyond which a run is diverged (inf: only a non-finite state)",
            "> 0, inf allowed",
        ),
    )
    saturate: bool = field(
        default=False,
        metadata=_setting(
            "", "clamp 0 <= U1 <= U1_max (the paper's figures run without)", "true or false"
        ),
    )
    kinematics: str = field(
        default="paper",
        metadata=_setting(
            "",
            "attitude kinematics of the 6-DOF runs: the paper's (Euler-angle rates as body "
            "rates) or the exact ZYX map",
            "one of " + ", ".join(f'"{k}"' for k in KINEMATICS),
        ),
    )

    def __getitem__(self, key: str) -> Any:
        if key not in self._keys():
            raise KeyError(key)
        return getattr(self, key)

    def __iter__(self) -> Iterator[str]:
        return iter(self._keys())

    def __len__(self) -> int:
        return len(self._keys())

    @classmethod
    def _keys(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))


#: Simulation settings and their defaults (the keys of ``[simulation]``).
SIMULATION_KEYS: dict[str, Any] = asdict(SimulationSettings())


@dataclass(frozen=True)
class ReportSettings:
    """``[report]``.

    Attributes
    ----------
    robustness : bool
        Include the robustness study (the slowest part of the build).
    crosscheck : {"auto", True, False}
        Include the independent cross-check against RotorPy (appendix): "auto" when the
        optional extra ``xval`` is installed.
    campaign : str or None
        A checkpoint directory of a finished ``quadanalysis robustness --checkpoint DIR``
        campaign whose result the report shows instead of computing its own
        ``report_samples`` draws (a path relative to the config file's directory, stored
        resolved). It must hold a finished campaign (``campaign.json``); the report checks that
        it was computed with this config's settings.
    """

    robustness: bool = field(
        default=True,
        metadata=_setting(
            "", "include the robustness study (the slowest part of the build)", "true or false"
        ),
    )
    crosscheck: bool | str = field(
        default="auto",
        metadata=_setting(
            "",
            'include the cross-check against RotorPy ("auto": when the xval extra is installed)',
            'true, false or "auto"',
        ),
    )
    campaign: str | None = field(
        default=None,
        metadata=_setting(
            "",
            "checkpoint directory of a finished quadanalysis robustness campaign to show "
            "instead of computing report_samples draws (relative to the config file)",
            "a directory holding campaign.json",
        ),
    )


def _default_controllers() -> dict[str, Any]:
    return {name: spec.settings_class() for name, spec in REGISTRY.items()}


@dataclass(frozen=True)
class Settings:
    """One validated configuration: everything a command needs, checked once.

    Attributes
    ----------
    vehicle : QuadParams
        The vehicle (preset and overrides applied).
    vehicle_preset : str
    simulation : SimulationSettings
    controllers : dict
        Controller name → its settings dataclass (registry order).
    report : ReportSettings
    robustness : RobustnessSettings
    limits : Limits
        The resource budget (``[limits]``, overridden by the environment;
        :mod:`quadanalysis.budget`).
    source : str
        The TOML text ("" for the defaults), for provenance.
    path : str or None
    """

    vehicle: QuadParams = field(default_factory=QuadParams)
    vehicle_preset: str = "os4"
    simulation: SimulationSettings = field(default_factory=SimulationSettings)
    controllers: dict[str, Any] = field(default_factory=_default_controllers)
    report: ReportSettings = field(default_factory=ReportSettings)
    robustness: RobustnessSettings = field(default_factory=RobustnessSettings)
    limits: Limits = field(default_factory=Limits)
    source: str = ""
    path: str | None = None
    #: The keys each section set explicitly, as read (for provenance and error blame).
    given: dict[str, dict[str, Any]] = field(default_factory=dict, compare=False, repr=False)

    @property
    def hash(self) -> str:
        """SHA-256 of the config text (of "" for the defaults), first 16 hex digits."""
        return hashlib.sha256(self.source.encode("utf-8")).hexdigest()[:16]

    def controller_settings(self, name: str) -> Any:
        """The settings dataclass of controller ``name``."""
        return self.controllers[name]

    def controller_overrides(self, name: str) -> dict[str, Any]:
        """The keys of ``[name]`` the config file set (a copy)."""
        return dict(self.given.get(name, {}))

    def make_controller(self, name: str, **extra: Any):
        """A new controller ``name`` with this vehicle and settings (``extra`` overrides).

        Runs should get their controllers from :class:`quadanalysis.runs.Runner`, which
        builds each distinct setting once.
        """
        return build_controller(name, self.vehicle, self.controllers[name], **extra)

    def section(self, name: str) -> dict[str, Any]:
        """The keys of section ``[name]`` as the file gave them (a copy)."""
        return dict(self.given.get(name, {}))

    @property
    def sections(self) -> dict[str, dict[str, Any]]:
        return {k: dict(v) for k, v in self.given.items() if k in ("robustness", "report")}


def _unknown(where: str, key: str, allowed: tuple[str, ...] | list[str]) -> ConfigError:
    return ConfigError(
        f"config key {where}{key} is unknown (allowed: {', '.join(sorted(allowed))})"
    )


def _keyed(section: str, prefix: str, error: Exception) -> str:
    """The owner's message with its "vehicle parameter m=..." lead-in replaced by
    "config key [vehicle] m=...", so the line names the key as it is written in the file."""
    message = " ".join(str(error).split())
    if message.startswith(prefix):
        return f"config key [{section}] {message[len(prefix) :]}"
    return f"config [{section}]: {message}"


def _vehicle(data: dict[str, Any]) -> tuple[QuadParams, str]:
    vehicle_data = dict(data)
    preset = vehicle_data.pop("preset", "os4")
    if not isinstance(preset, str) or preset not in PRESETS:
        raise ConfigError(
            f"config key [vehicle] preset={preset!r} is invalid (allowed: {', '.join(PRESETS)})"
        )
    field_names = tuple(f.name for f in fields(QuadParams))
    for key in vehicle_data:
        if key not in field_names:
            raise _unknown("[vehicle] ", key, (*field_names, "preset"))
    base = QuadParams.preset(preset)
    try:
        vehicle = base.with_changes(**vehicle_data) if vehicle_data else base
    except ValueError as error:
        raise ConfigError(_keyed("vehicle", "vehicle parameter ", error)) from None
    return vehicle, preset


#: Smallest plant step, s: below it a sample time's ratio to it loses its meaning in double
#: precision (and any run would exceed the resource budget by far anyway).
MIN_PLANT_STEP = 1e-12


def _simulation(data: dict[str, Any]) -> SimulationSettings:
    values: dict[str, Any] = {}
    for key, value in data.items():
        if key not in SIMULATION_KEYS:
            raise _unknown("[simulation] ", key, tuple(SIMULATION_KEYS))
        expected = type(SIMULATION_KEYS[key])
        if key == "kinematics":
            if value not in KINEMATICS:
                allowed = ", ".join(repr(k) for k in KINEMATICS)
                raise ConfigError(
                    f"config key [simulation] kinematics={value!r} is invalid (allowed: {allowed})"
                )
            values[key] = value
            continue
        if expected is bool:
            ok = isinstance(value, bool)
        else:
            ok = isinstance(value, int | float) and not isinstance(value, bool) and value > 0
            # inf is a valid divergence bound (never diverge on the error), not a valid step
            ok = ok and (math.isfinite(value) or key == "divergence_bound")
        if ok and key == "plant_step" and value < MIN_PLANT_STEP:
            raise ConfigError(
                f"config key [simulation] plant_step={value!r} is invalid: must be at least "
                f"{MIN_PLANT_STEP:g} s (sample times are whole multiples of it)"
            )
        if not ok:
            kind = "a number > 0" if key == "divergence_bound" else "a finite number > 0"
            kind = "true or false" if expected is bool else kind
            raise ConfigError(f"config key [simulation] {key}={value!r} is invalid: must be {kind}")
        values[key] = value if expected is bool else float(value)
    return SimulationSettings(**values)


#: The file a finished campaign's checkpoint directory holds (``quadanalysis.robustness.
#: checkpoint.CAMPAIGN_FILE``; named here too because settings come before the analyses).
_CAMPAIGN_FILE = "campaign.json"


def _report_campaign(value: Any, path: str | None) -> str:
    """``[report] campaign``, resolved against the config file's directory and checked to hold
    a finished campaign."""
    if not (isinstance(value, str) and value.strip()):
        raise ConfigError(
            f"config key [report] campaign={value!r} is invalid: must be the checkpoint "
            "directory of a finished campaign (a non-empty string)"
        )
    directory = Path(value).expanduser()
    if not directory.is_absolute() and path is not None:
        directory = Path(path).resolve().parent / directory
    if not (directory / _CAMPAIGN_FILE).is_file():
        raise ConfigError(
            f"config key [report] campaign={value!r} is invalid: {str(directory)!r} holds no "
            f"finished campaign (no {_CAMPAIGN_FILE}; run quadanalysis robustness --checkpoint "
            "DIR to the end first)"
        )
    return str(directory.resolve())


def _report(data: dict[str, Any], path: str | None = None) -> ReportSettings:
    allowed = tuple(f.name for f in fields(ReportSettings))
    data = dict(data)
    for key, value in list(data.items()):
        if key not in allowed:
            raise _unknown("[report] ", key, allowed)
        if key == "campaign":
            data[key] = _report_campaign(value, path)
            continue
        if key == "crosscheck" and value == "auto":
            continue
        if key == "crosscheck" and not isinstance(value, bool):
            raise ConfigError(
                f"config key [report] crosscheck={value!r} is invalid: must be true, false or "
                '"auto"'
            )
        if not isinstance(value, bool):
            raise ConfigError(
                f"config key [report] {key}={value!r} is invalid: must be true or false"
            )
    return ReportSettings(**data)


#: Values the theory needs strictly positive, beyond what the constructors check:
#: (controller, key) → reason.
_POSITIVE_BY_THEORY: dict[tuple[str, str], str] = {
    ("mpc", "r_w"): "must be > 0 (the Hessian of eq. (20) needs a positive move weight)",
    ("smc", "Ka"): "must be > 0 (finite-time reaching, eq. (25), needs a switching gain)",
}


#: Largest magnitude of a controller's number (gains, weights, times, bounds) and of its sample
#: time, s. Far beyond any sensible design, and small enough that the analyses (margins,
#: Riccati, Hessian, Lyapunov) stay finite: at 1e308 they meet inf and NaN.
MAX_CONTROLLER_VALUE = 1e6
MAX_SAMPLE_TIME = 10.0


def _check_magnitudes(name: str, data: dict[str, Any]) -> None:
    for key, value in data.items():
        if key in ("Np", "Nc") or not isinstance(value, int | float) or isinstance(value, bool):
            continue  # horizons: the resource budget decides; other types: the constructor
        if isinstance(value, float) and math.isnan(value):
            continue  # the constructor names it ("must be a finite number")
        bound = MAX_SAMPLE_TIME if key == "dt" else MAX_CONTROLLER_VALUE
        if not abs(value) <= bound:  # ints of any size compare exactly
            unit = " s" if key == "dt" else ""
            raise ConfigError(
                f"config key [{name}] {key}={value!r} is invalid: must be at most {bound:g}{unit} "
                "in magnitude (beyond it the stability analyses overflow)"
            )


def _controller(name: str, data: dict[str, Any], vehicle: QuadParams) -> tuple[Any, float, bool]:
    """The settings dataclass of ``[name]``, its controller's sample time (s) and whether that
    sample time is derived rather than given."""
    spec = REGISTRY[name]
    allowed = spec.settings_keys
    for key in data:
        if key not in allowed:
            raise _unknown(f"[{name}] ", key, allowed)
    _check_magnitudes(name, data)
    for (controller, key), reason in _POSITIVE_BY_THEORY.items():
        value = data.get(key)
        if controller == name and isinstance(value, int | float) and not value > 0:
            raise ConfigError(f"config key [{name}] {key}={value!r} is invalid: {reason}")
    settings = spec.settings_class(**data)
    for (controller, key), reason in _POSITIVE_BY_THEORY.items():
        value = getattr(settings, key, None)
        if controller == name and isinstance(value, int | float) and not value > 0:
            raise ConfigError(f"config key [{name}] {key}={value!r} is invalid: {reason}")
    try:
        law = build_controller(name, vehicle, settings)
    except ValueError as error:
        raise ConfigError(_keyed(name, "controller parameter ", error)) from None
    derived = isinstance(getattr(settings, "dt", None), str)
    return settings, float(law.sample_time), derived


def _whole_multiple(long: float, short: float) -> bool:
    ratio = long / short
    return round(ratio) >= 1 and abs(ratio - round(ratio)) <= 1e-9 * max(ratio, 1.0)


def _check_sample_times(
    sample_times: dict[str, tuple[float, bool]],
    simulation: SimulationSettings,
    robustness: RobustnessSettings,
    given: dict[str, dict[str, Any]],
) -> None:
    step = simulation.plant_step
    step_given = "plant_step" in given.get("simulation", {})
    for name, (sample_time, derived) in sample_times.items():
        if derived or _whole_multiple(sample_time, step):
            continue
        if step_given and "dt" not in given.get(name, {}):
            raise ConfigError(
                f"config key [simulation] plant_step={step!r} is invalid: the [{name}] sample "
                f"time dt={sample_time:g} s must be a whole multiple of it"
            )
        raise ConfigError(
            f"config key [{name}] dt={sample_time!r} is invalid: must be a whole multiple of "
            f"[simulation] plant_step={step!r} s"
        )
    if robustness.sample_time is not None and not _whole_multiple(robustness.sample_time, step):
        raise ConfigError(
            f"config key [robustness] sample_time={robustness.sample_time!r} is invalid: must "
            f"be a whole multiple of [simulation] plant_step={step!r} s"
        )


#: Largest config file read, bytes (a config is a few hundred bytes; beyond this it is not one).
MAX_CONFIG_BYTES = 1_000_000

#: Largest SOURCE_DATE_EPOCH: the end of year 9999 (what dates can be written for).
_MAX_EPOCH = 253402300799

_BOM = "\ufeff"


def _check_environment() -> None:
    """Environment variables any command reads, checked with the config (same exit, same
    line): ``SOURCE_DATE_EPOCH`` (the build date of the report and the PDF)."""
    text = os.environ.get("SOURCE_DATE_EPOCH", "").strip()
    if not text and "SOURCE_DATE_EPOCH" in os.environ:
        # blank means unset here; numpy.f2py, which scipy imports, would fail on it
        # (int("")) with a traceback, so the rest of the process sees it unset
        del os.environ["SOURCE_DATE_EPOCH"]
    if text and not (text.isdigit() and int(text) <= _MAX_EPOCH):
        raise ConfigError(
            f"environment variable SOURCE_DATE_EPOCH={os.environ['SOURCE_DATE_EPOCH']!r} is "
            f"invalid: must be an integer number of seconds since 1970-01-01 (0 to "
            f"{_MAX_EPOCH}), or unset"
        )


def _loads(text: str) -> dict[str, Any]:
    if text.startswith(_BOM):
        raise ConfigError(
            "config starts with a UTF-8 byte-order mark (BOM), which TOML does not allow: "
            "save the file as UTF-8 without BOM"
        )
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"config is not valid TOML: {error}") from None
    except RecursionError:
        raise ConfigError(f"config {_deepest_value(text)} is nested too deeply") from None


def _deepest_value(text: str) -> str:
    """``key [section] name`` of the line whose value opens the most brackets (for the
    message of a config too deeply nested to parse)."""
    section, best, depth = "", "", -1
    for line in text.splitlines():
        stripped = line.strip()
        header = re.fullmatch(r"\[\s*([A-Za-z0-9_.-]+)\s*\]", stripped)
        if header:
            section = header.group(1)
            continue
        key, sep, value = stripped.partition("=")
        if not sep:
            continue
        opened = len(value) - len(value.lstrip(" [{\t"))
        if opened > depth:
            best, depth = f"[{section}] {key.strip()}" if section else key.strip(), opened
    return f"key {best}" if best else "value"


def _check_mpc_size(data: dict[str, Any], limits: Limits) -> None:
    """Refuse MPC horizons whose matrices exceed the budget before they are allocated."""
    from quadanalysis.budget import Estimate, shortfall
    from quadanalysis.table1 import table1_defaults

    section = data.get("mpc", {})
    defaults = table1_defaults("mpc")
    horizons = {}
    for key in ("Np", "Nc"):
        value = section.get(key, defaults[key])
        if not isinstance(value, int) or isinstance(value, bool):
            return  # the constructor's own check names it
        horizons[key] = min(value, 2**63)
    big = max(horizons["Np"], horizons["Nc"])
    part = mpc_design_part(big, horizons["Nc"], [])
    found = shortfall(Estimate("config", [part]), limits)
    if found is None:
        return
    given = [f"{key}={section[key]!r}" for key in ("Np", "Nc") if key in section]
    raise ConfigError(f"config key [mpc] {', '.join(given)} is invalid: the MPC's prediction "
                      f"matrices {found[1]}")  # fmt: skip


def pid_bounds_problem(settings: Settings) -> str | None:
    """Why the PID stability-bound sweeps of ``[robustness] stability_check`` cannot run with
    ``settings`` (one line naming the keys), or None.

    The sweeps look for the mass and the motor lag at which the PID loop
    m s³ + Kd s² + Kp s + Ki turns unstable; those bounds exist only if the nominal loop is
    stable with integral action (Routh: Kp, Ki, Kd > 0 and Kp Kd > Ki m). Other gains are
    fine for a simulation (it diverges, exit status 1) and for the stability evidence (which
    says unstable), so only the studies that run the sweeps check this: the ``robustness``
    command and the report's robustness section (:func:`check_study`).
    """
    if not settings.robustness.stability_check or "pid" not in settings.controllers:
        return None
    pid = settings.controllers["pid"]
    kp, ki, kd, m = float(pid.Kp), float(pid.Ki), float(pid.Kd), settings.vehicle.m
    if kp > 0 and ki > 0 and kd > 0 and kp * kd > ki * m:
        return None
    given = settings.given
    named = [f"{k}={given['pid'][k]!r}" for k in ("Kp", "Ki", "Kd") if k in given.get("pid", {})]
    if named:
        what = f"config key [pid] {', '.join(named)} is invalid"
    else:
        what = f"config key [vehicle] m={given.get('vehicle', {}).get('m', m)!r} is invalid"
    return (
        f"{what} for [robustness] stability_check: the PID loop m s^3 + Kd s^2 + Kp s + Ki with "
        f"Kp={kp:g}, Ki={ki:g}, Kd={kd:g}, m={m:g} is not stable with integral action (needs "
        f"Kp, Ki, Kd > 0 and Kp*Kd > Ki*m: {kp * kd:.4g} vs {ki * m:.4g}), so it has no "
        "stability bounds to find; set [robustness] stability_check = false to study these gains"
    )


def check_study(settings: Settings, command: str) -> None:
    """Refuse, before any work, settings that ``command`` cannot study (ConfigError).

    ``robustness``, and ``report`` with ``[report] robustness``, need
    :func:`pid_bounds_problem` to be None.
    """
    if command == "robustness" or (command == "report" and settings.report.robustness):
        problem = pid_bounds_problem(settings)
        if problem is not None:
            raise ConfigError(problem)


def parse_settings(text: str, path: str | None = None) -> Settings:
    r"""Validate TOML text into :class:`Settings` (every section, every rule).

    Parameters
    ----------
    text : str
        TOML.
    path : str, optional
        Where it was read from (provenance only).

    Returns
    -------
    Settings

    Raises
    ------
    ConfigError
        One line naming ``[section] key`` (or the environment variable), the value and what
        is allowed. The resource budget (``[limits]``, :mod:`quadanalysis.budget`) is read
        first, and sizes it refuses are refused before anything is allocated.

    Examples
    --------
    >>> settings = parse_settings('[vehicle]\npreset = "os4-ii"\n[pid]\nKp = 10.0\n')
    >>> settings.vehicle.m, settings.controllers["pid"].Kp, settings.controllers["pid"].Ki
    (0.53, 10.0, 1.65)
    >>> parse_settings("[pid]\nKp = -1.0\n")
    Traceback (most recent call last):
    ...
    quadanalysis.settings.errors.ConfigError: config key [pid] Kp=-1.0 is invalid: must be >= 0
    """
    _check_environment()
    data = _loads(text)
    allowed_sections = (
        "vehicle", "simulation", *CONTROLLER_NAMES, "robustness", "report", "limits",
    )  # fmt: skip
    for key, value in data.items():
        if key not in allowed_sections:
            raise _unknown("", key, allowed_sections)
        if not isinstance(value, dict):
            raise ConfigError(f"config key {key} must be a table ([{key}]), got {value!r}")
    given = {name: dict(section) for name, section in data.items()}

    limits = limits_from(data.get("limits", {}))
    vehicle, preset = _vehicle(data.get("vehicle", {}))
    simulation = _simulation(data.get("simulation", {}))
    _check_mpc_size(data, limits)
    controllers: dict[str, Any] = {}
    sample_times: dict[str, tuple[float, bool]] = {}
    for name in CONTROLLER_NAMES:
        settings, sample_time, derived = _controller(name, data.get(name, {}), vehicle)
        controllers[name] = settings
        sample_times[name] = (sample_time, derived)
    robustness = robustness_settings(dict(data.get("robustness", {})))
    report = _report(data.get("report", {}), path)
    _check_sample_times(sample_times, simulation, robustness, given)
    return Settings(
        vehicle=vehicle,
        vehicle_preset=preset,
        simulation=simulation,
        controllers=controllers,
        report=report,
        robustness=robustness,
        limits=limits,
        source=text,
        path=path,
        given=given,
    )


def load_settings(path: str | Path | None) -> Settings:
    """Read and validate a TOML config file; ``None`` gives the defaults (the paper's set-up).

    The file must be UTF-8 without a byte-order mark and at most :data:`MAX_CONFIG_BYTES`.
    """
    if path is None:
        return parse_settings("")
    path = Path(path)
    try:
        with open(path, "rb") as stream:
            raw = stream.read(MAX_CONFIG_BYTES + 1)
    except OSError as error:
        raise ConfigError(f"config file {str(path)!r} cannot be read: {error.strerror}") from None
    if len(raw) > MAX_CONFIG_BYTES:
        raise ConfigError(
            f"config file {str(path)!r} is larger than {MAX_CONFIG_BYTES} bytes: not a config"
        )
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError(f"config file {str(path)!r} is not UTF-8 text") from None
    # universal newlines, as read_text gave before
    text = text.replace("\r\n", "\n").replace("\r", "\n")
    return parse_settings(text, str(path))
