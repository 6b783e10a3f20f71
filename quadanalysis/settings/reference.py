"""The config reference: every key the loader accepts, generated from the settings themselves.

Each key's default comes from its settings dataclass (or :class:`~quadanalysis.params.QuadParams`
for ``[vehicle]``), and its unit, meaning and allowed values from the dataclass field's metadata
(``unit``, ``help``, ``allowed``). The docs' config reference page and
``quadanalysis list config`` are both written from :func:`config_keys`, so they list exactly
what :func:`quadanalysis.settings.parse_settings` accepts.

Examples
--------
>>> [key.key for key in config_keys("report")]
['robustness', 'crosscheck', 'campaign']
>>> key = config_keys("pid")[0]
>>> key.key, key.default_text, key.unit, key.allowed
('Kp', '8.85', 'N/m', '>= 0')
>>> config_sections()[:3]
('vehicle', 'simulation', 'pid')
"""

from __future__ import annotations

from dataclasses import MISSING, dataclass, fields
from typing import Any

__all__ = [
    "ConfigKey",
    "config_sections",
    "config_keys",
    "config_reference_rst",
    "config_reference_text",
]

#: TOML type of each settings field's annotation.
_TOML_TYPES: dict[str, str] = {
    "float": "number",
    "int": "integer",
    "bool": "boolean",
    "str": "string",
    "float | None": "number",
    "int | None": "integer or string",
    "str | None": "string",
    "bool | None": "boolean",
    "float | str": "number or string",
    "bool | str": "boolean or string",
    "tuple[float, float]": "[number, number]",
    "tuple[float, ...]": "list of numbers",
    "tuple[str, ...]": "list of strings",
}

#: What ``QuadParams`` accepts for each field (its ``__post_init__`` holds the rules).
_VEHICLE_ALLOWED: dict[str, str] = {
    "m": "> 0",
    "g": "> 0",
    "l": "> 0",
    "Ixx": "> 0",
    "Iyy": "> 0",
    "Izz": "> 0",
    "Jr": ">= 0",
    "b": "> 0",
    "d": "> 0",
    "U1_max": "> m g",
}


@dataclass(frozen=True)
class ConfigKey:
    """One key of one config section.

    Attributes
    ----------
    section : str
        The section, ``[section]`` in the file.
    key : str
    type : str
        Its TOML type ("number", "integer", "boolean", "string", "[number, number]", ...).
    default : Any
        The value used when the key is left out; None: unset (the help says what then).
    unit : str
        SI unit ("1": dimensionless; "": not a quantity).
    allowed : str
        What the loader accepts.
    help : str
        One line on what it does.
    """

    section: str
    key: str
    type: str
    default: Any
    unit: str
    allowed: str
    help: str

    @property
    def default_text(self) -> str:
        """The default as it would be written in TOML ("unset" for None)."""
        return _toml(self.default)


def _toml(value: Any) -> str:
    if value is None:
        return "unset"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return repr(value) if isinstance(value, float) else str(value)


def config_sections() -> tuple[str, ...]:
    """The sections of a config file, in the loader's order: ``vehicle``, ``simulation``, one
    per registered controller, ``robustness``, ``report``, ``limits``."""
    from quadanalysis.controllers.registry import CONTROLLER_NAMES

    return ("vehicle", "simulation", *CONTROLLER_NAMES, "robustness", "report", "limits")


def section_description(section: str) -> str:
    """One line on what a section holds."""
    from quadanalysis.controllers.registry import REGISTRY

    if section in REGISTRY:
        return f"{REGISTRY[section].label}: {REGISTRY[section].description}"
    return {
        "vehicle": "vehicle parameters: a preset, then any field of it overridden",
        "simulation": "the simulation engine",
        "robustness": "robustness studies: Monte-Carlo draws, sweeps, coupled 6-DOF runs",
        "report": "what the report includes",
        "limits": "the resource budget every command checks before it allocates",
    }[section]


def _toml_type(annotation: Any) -> str:
    text = annotation if isinstance(annotation, str) else getattr(annotation, "__name__", "")
    try:
        return _TOML_TYPES[text]
    except KeyError:
        raise TypeError(f"settings field type {text!r} has no TOML type in the reference") from None


def _dataclass_keys(section: str, cls: type) -> list[ConfigKey]:
    defaults = cls()
    keys = []
    for f in fields(cls):
        if f.metadata.get("config", True) is False:
            continue
        if not {"unit", "help", "allowed"} <= set(f.metadata):
            raise TypeError(f"settings field [{section}] {f.name} has no unit/help/allowed")
        keys.append(
            ConfigKey(
                section=section,
                key=f.name,
                type=_toml_type(f.type),
                default=getattr(defaults, f.name),
                unit=f.metadata["unit"],
                allowed=f.metadata["allowed"],
                help=f.metadata["help"],
            )
        )
    return keys


def _vehicle_keys() -> list[ConfigKey]:
    from quadanalysis.params import PARAMETER_UNITS, PRESETS, QuadParams

    keys = [
        ConfigKey(
            section="vehicle",
            key="preset",
            type="string",
            default="os4",
            unit="",
            allowed="one of " + ", ".join(f'"{name}"' for name in PRESETS),
            help="named parameter set (quadanalysis list presets); the keys below override it",
        )
    ]
    for f in fields(QuadParams):
        meaning, unit = PARAMETER_UNITS[f.name]
        default = None if f.default is MISSING else f.default
        help_text = meaning + (" (unset: 2 m g)" if f.name == "U1_max" else "")
        keys.append(
            ConfigKey(
                section="vehicle",
                key=f.name,
                type="number",
                default=default,
                unit=unit,
                allowed=_VEHICLE_ALLOWED[f.name],
                help=help_text + "; default: the preset's",
            )
        )
    return keys


def config_keys(section: str | None = None) -> tuple[ConfigKey, ...]:
    """Every key the loader accepts (of one section, or of all in the loader's order).

    Parameters
    ----------
    section : str, optional
        One of :func:`config_sections`.

    Returns
    -------
    tuple of ConfigKey

    Raises
    ------
    ValueError
        For an unknown section.
    """
    from quadanalysis.controllers.registry import REGISTRY
    from quadanalysis.settings import ReportSettings, SimulationSettings
    from quadanalysis.settings.robustness import RobustnessSettings

    sections = config_sections()
    if section is not None and section not in sections:
        raise ValueError(f"section={section!r} is unknown (allowed: {', '.join(sections)})")
    out: list[ConfigKey] = []
    for name in sections if section is None else (section,):
        if name == "vehicle":
            out += _vehicle_keys()
        elif name == "simulation":
            out += _dataclass_keys(name, SimulationSettings)
        elif name == "robustness":
            out += _dataclass_keys(name, RobustnessSettings)
        elif name == "report":
            out += _dataclass_keys(name, ReportSettings)
        elif name == "limits":
            out += _limits_keys()
        else:
            out += _dataclass_keys(name, REGISTRY[name].settings_class)
    return tuple(out)


def _limits_keys() -> list[ConfigKey]:
    """``[limits]`` (:mod:`quadanalysis.budget`: the environment variables override it)."""
    from quadanalysis.budget import (
        DEFAULT_MEMORY_BUDGET,
        DEFAULT_WORK_BUDGET,
        MEMORY_VARIABLE,
        WORK_VARIABLE,
    )

    return [
        ConfigKey(
            "limits",
            "memory",
            "number or string",
            DEFAULT_MEMORY_BUDGET,
            "B",
            'a size >= 1 MB (bytes, or a string such as "16 GiB")',
            f"memory a command may plan to use; {MEMORY_VARIABLE} overrides it",
        ),
        ConfigKey(
            "limits",
            "work",
            "number",
            DEFAULT_WORK_BUDGET,
            "plant steps",
            "a number of plant steps >= 1000",
            f"plant steps (summed over runs) a command may plan; {WORK_VARIABLE} overrides it",
        ),
    ]


def config_reference_text() -> str:
    """The reference as aligned plain text, one table per section
    (``quadanalysis list config``)."""
    from quadanalysis.formatting import format_table

    blocks = []
    for section in config_sections():
        rows = [(k.key, k.default_text, k.unit, k.allowed, k.help) for k in config_keys(section)]
        table = format_table(
            rows, header=("key", "default", "unit", "allowed", "meaning"), indent=2
        )
        blocks.append(f"[{section}]  {section_description(section)}\n{table}")
    return "\n\n".join(blocks)


def _rst(text: str) -> str:
    """Text safe in a reStructuredText table cell (``|z|`` is not a substitution)."""
    for char in ("\\", "*", "|", "`"):
        text = text.replace(char, "\\" + char)
    return text


def config_reference_rst() -> str:
    """The reference as reStructuredText: one section and one table per config section."""
    lines = [
        "Every key that ``quadanalysis.settings.load_settings`` accepts, and no other: this page",
        "is generated from the settings dataclasses when the docs are built. Every key is",
        "optional; a key left out takes its default. Unit ``1`` is dimensionless.",
        "",
    ]
    for section in config_sections():
        title = f"[{section}]"
        lines += [title, "-" * len(title), "", _rst(section_description(section)) + ".", ""]
        lines += [
            ".. list-table::",
            "   :header-rows: 1",
            "   :widths: 18 14 10 28 30",
            "",
            "   * - key",
            "     - default",
            "     - unit",
            "     - allowed",
            "     - meaning",
        ]
        for k in config_keys(section):
            lines += [
                f"   * - ``{k.key}``",
                f"     - ``{k.default_text}``",
                f"     - {_rst(k.unit) or '—'}",
                f"     - {_rst(k.allowed)}",
                f"     - {_rst(k.help)} ({k.type})",
            ]
        lines.append("")
    return "\n".join(lines)
