"""Resource budget: estimate the memory and the work a command's settings imply, and refuse
them *before* allocating anything when they exceed the budget.

Every command estimates, from its settings and flags alone, the memory it will hold at its
peak (records of the runs it keeps, batch results, the MPC's prediction matrices, OSQP
instances) and its work (simulated plant steps, summed over all runs, with an MPC sample
counted by the size of its QP). Over the budget it stops with exit status 2 and one line
naming the field that drives the estimate, its value, the estimate and the bound:

    quadanalysis: error: simulate --duration=1e+09 s needs about 1.0 TB of memory (1e+12
    plant steps of 0.001 s, every one recorded), over the memory budget of 8 GiB; ...

Budget (defaults fit a 2-core, 24 GB machine with room for the rest of it):

* memory: :data:`DEFAULT_MEMORY_BUDGET` (8 GiB), and never more than the process may still
  allocate under an address-space limit (``ulimit -v``, ``RLIMIT_AS``) or a cgroup memory
  limit (``memory.max``);
* work: :data:`DEFAULT_WORK_BUDGET` (1e10 plant steps, hours of computing).

Raise (or lower) them in the config, or for one command with the environment (which wins)::

    [limits]
    memory = "16 GiB"     # a number of bytes, or a string with B, kB, MB, GB, TB, KiB ... TiB
    work = 5e10           # plant steps

    QUADANALYSIS_MEMORY_BUDGET="16 GiB" QUADANALYSIS_WORK_BUDGET=5e10 quadanalysis robustness ...

The estimates are deliberately simple (the constants below were measured on a 2-core Xeon):
they are within a small factor of the real peak, far below the budget for every default
command (the report needs about 0.5 GB and 5e7 plant steps) and far above it for settings
that could never finish. :func:`guard_simulation` is the engine's last line: it refuses one
simulation whose records cannot fit in this machine's memory at all, whatever the budget.
"""

from __future__ import annotations

import math
import os
import re
import resource
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

__all__ = [
    "BudgetError",
    "DEFAULT_MEMORY_BUDGET",
    "DEFAULT_WORK_BUDGET",
    "Estimate",
    "Limits",
    "MEMORY_VARIABLE",
    "Part",
    "WORK_VARIABLE",
    "available_memory",
    "check",
    "check_command",
    "shortfall",
    "estimate_command",
    "format_bytes",
    "guard_simulation",
    "limits_from",
    "mpc_design_part",
    "parse_size",
]

GIB = 1024**3

#: Default memory budget, bytes.
DEFAULT_MEMORY_BUDGET = 8 * GIB
#: Default work budget, plant steps (summed over all runs; an MPC sample counts as its QP).
DEFAULT_WORK_BUDGET = 1e10
#: Environment variables that override ``[limits] memory`` and ``[limits] work``.
MEMORY_VARIABLE = "QUADANALYSIS_MEMORY_BUDGET"
WORK_VARIABLE = "QUADANALYSIS_WORK_BUDGET"

# Measured costs (bytes, plant-step units).
#: A single run records every plant step in Python lists, then arrays, then metrics.
SINGLE_RUN_BYTES_PER_RECORD = 1000.0
#: What a kept single run holds per record afterwards (arrays of state, input, reference).
KEPT_BYTES_PER_RECORD = 120.0
#: CSV text of one record, built as lines and then joined.
CSV_BYTES_PER_RECORD = 600.0
#: A batch keeps state, input, commanded thrust and signals per run and record (float64),
#: and the campaign's metrics make a few (N, K) copies.
BATCH_BYTES_PER_RUN_RECORD = 8.0 * 16
#: One OSQP instance of the default MPC (a batch builds one per run).
OSQP_INSTANCE_BYTES = 40_000.0
#: Rendering the report's figures, PDF and HTML.
REPORT_RENDERING_BYTES = 250e6
#: Seconds per plant step, for the "about ... here" in messages only.
SECONDS_PER_STEP_SINGLE = 5e-6
SECONDS_PER_STEP_BATCHED = 4e-7

_UNITS = {
    "": 1, "b": 1,
    "k": 1e3, "kb": 1e3, "m": 1e6, "mb": 1e6, "g": 1e9, "gb": 1e9, "t": 1e12, "tb": 1e12,
    "kib": 1024, "mib": 1024**2, "gib": 1024**3, "tib": 1024**4,
}  # fmt: skip


class BudgetError(ValueError):
    """The estimate of a command exceeds the resource budget (exit status 2)."""


def _config_error(message: str) -> ValueError:
    # imported here: the settings package imports this module
    from quadanalysis.settings.errors import ConfigError

    return ConfigError(message)


def parse_size(value: Any, where: str) -> int:
    """Bytes from a number or a string with a unit ("8 GiB", "512MB", "1e9").

    Raises
    ------
    ConfigError
        Naming ``where`` (``[limits] memory`` or the environment variable).
    """
    if isinstance(value, bool):
        value = None
    if isinstance(value, int | float):
        number = float(value)
    elif isinstance(value, str):
        match = re.fullmatch(r"\s*([0-9.eE+-]+)\s*([A-Za-z]*)\s*", value)
        unit = match.group(2).lower() if match else None
        try:
            number = float(match.group(1)) * _UNITS[unit] if match else math.nan
        except (KeyError, ValueError):
            number = math.nan
    else:
        number = math.nan
    if not (math.isfinite(number) and number >= 1e6):
        raise _config_error(
            f"{where}={value!r} is invalid: must be a size of at least 1 MB, as a number of "
            'bytes or a string such as "16 GiB" (units B, kB, MB, GB, TB, KiB, MiB, GiB, TiB)'
        )
    return int(number)


def _parse_work(value: Any, where: str) -> float:
    number = math.nan
    if isinstance(value, int | float) and not isinstance(value, bool):
        number = float(value)
    elif isinstance(value, str):
        try:
            number = float(value)
        except ValueError:
            pass
    if not (math.isfinite(number) and number >= 1e3):
        raise _config_error(
            f"{where}={value!r} is invalid: must be a number of plant steps >= 1000 (e.g. 5e10)"
        )
    return number


@dataclass(frozen=True)
class Limits:
    """The resource budget in force (``[limits]`` of the config, the environment, defaults).

    Attributes
    ----------
    memory : int
        Bytes.
    work : float
        Plant steps.
    memory_source, work_source : str
        Where each came from ("default", "[limits] memory", the variable's name).
    """

    memory: int = DEFAULT_MEMORY_BUDGET
    work: float = DEFAULT_WORK_BUDGET
    memory_source: str = "default"
    work_source: str = "default"

    def to_dict(self) -> dict[str, Any]:
        return {"memory": self.memory, "work": self.work}


def limits_from(
    section: Mapping[str, Any] | None, environ: Mapping[str, str] | None = None
) -> Limits:
    """Validate ``[limits]`` and the environment variables into :class:`Limits`.

    Raises
    ------
    ConfigError
        An unknown key, or a bad value (naming the key or the variable).
    """
    section = dict(section or {})
    environ = os.environ if environ is None else environ
    for key in section:
        if key not in ("memory", "work"):
            raise _config_error(f"config key [limits] {key} is unknown (allowed: memory, work)")
    memory, memory_source = DEFAULT_MEMORY_BUDGET, "default"
    work, work_source = DEFAULT_WORK_BUDGET, "default"
    if "memory" in section:
        memory = parse_size(section["memory"], "config key [limits] memory")
        memory_source = "[limits] memory"
    if "work" in section:
        work = _parse_work(section["work"], "config key [limits] work")
        work_source = "[limits] work"
    if environ.get(MEMORY_VARIABLE, "").strip():
        memory = parse_size(environ[MEMORY_VARIABLE], MEMORY_VARIABLE)
        memory_source = MEMORY_VARIABLE
    if environ.get(WORK_VARIABLE, "").strip():
        work = _parse_work(environ[WORK_VARIABLE], WORK_VARIABLE)
        work_source = WORK_VARIABLE
    return Limits(memory, work, memory_source, work_source)


def format_bytes(value: float) -> str:
    """Text such as "8 GiB" or "1.2 TB" (powers of 1024 for whole GiB, else of 1000)."""
    if not math.isfinite(value):
        return "an unbounded amount"
    if GIB <= value < 1024 * GIB and value % GIB == 0:
        return f"{int(value // GIB)} GiB"
    for unit, size in (("PB", 1e15), ("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if value >= size:
            number = value / size
            return f"{number:.3g} {unit}" if number < 1000 else f"{value:.2g} B"
    return f"{value:.0f} B"


def _vm_size() -> float:
    try:
        with open("/proc/self/status", encoding="ascii") as stream:
            for line in stream:
                if line.startswith("VmSize:"):
                    return float(line.split()[1]) * 1024
    except OSError:
        pass
    return 0.0


def _cgroup_room() -> float:
    try:
        with open("/proc/self/cgroup", encoding="ascii") as stream:
            relative = stream.read().strip().split("\n")[0].split(":", 2)[-1]
        base = f"/sys/fs/cgroup{relative}".rstrip("/")
        with open(f"{base}/memory.max", encoding="ascii") as stream:
            text = stream.read().strip()
        if text == "max":
            return math.inf
        with open(f"{base}/memory.current", encoding="ascii") as stream:
            used = float(stream.read().strip())
        return max(float(text) - used, 0.0)
    except (OSError, ValueError, IndexError):
        return math.inf


def available_memory() -> tuple[float, str]:
    """What this process may still allocate, bytes, and what limits it (inf if nothing)."""
    room, why = math.inf, ""
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft not in (resource.RLIM_INFINITY, -1) and soft > 0:
        room, why = max(soft - _vm_size(), 0.0), "what the address-space limit, ulimit -v, leaves"
    cgroup = _cgroup_room()
    if cgroup < room:
        room, why = cgroup, "what the cgroup memory limit leaves"
    return room, why


# --------------------------------------------------------------------------------------------
# estimates
# --------------------------------------------------------------------------------------------


@dataclass
class Part:
    """One part of a command's work: a set of runs, or the MPC's matrices.

    Attributes
    ----------
    label : str
        What it is ("the 20 s step run", "the Monte-Carlo runs").
    memory : float
        Bytes held at its peak.
    work : float
        Plant steps.
    fields : list of (name, value, unit)
        The settings and flags that drive it, the given ones first.
    kept : bool
        Its memory stays held while the later parts run (the study keeps its runs).
    """

    label: str
    memory: float
    work: float
    fields: list[tuple[str, Any, str]] = field(default_factory=list)
    kept: bool = True
    detail: str = ""


@dataclass
class Estimate:
    """A command's estimate: its parts and their totals."""

    command: str
    parts: list[Part]
    base_memory: float = 0.0

    @property
    def memory(self) -> float:
        """Peak bytes: everything kept, plus the largest transient part."""
        kept = sum(p.memory for p in self.parts if p.kept)
        transient = max((p.memory for p in self.parts if not p.kept), default=0.0)
        return self.base_memory + kept + transient

    @property
    def work(self) -> float:
        return sum(p.work for p in self.parts)


def _field_text(fields: list[tuple[str, Any, str]]) -> str:
    if not fields:
        return ""
    shown = []
    for name, value, unit in fields:
        value_text = f"{value:g}" if isinstance(value, float) else str(value)
        shown.append(f"{name}={value_text}{(' ' + unit) if unit else ''}")
    return " and ".join(shown)


def shortfall(estimate: Estimate, limits: Limits) -> tuple[Part, str] | None:
    """None if ``estimate`` fits ``limits`` (and the memory left), else the part that weighs
    most and the reason: "needs about ... of memory (...), over the memory budget of ..."."""
    room, room_why = available_memory()
    memory_bound, memory_why = float(limits.memory), _budget_source(limits.memory_source)
    if room < memory_bound:
        memory_bound, memory_why = room, room_why
    if estimate.memory > memory_bound:
        part = max(estimate.parts, key=lambda p: p.memory)
        return part, (
            f"would need about {format_bytes(estimate.memory)} of memory{_detail(part)}, over the "
            f"memory budget of {format_bytes(memory_bound)} ({memory_why}); "
            f"{_advice('memory', memory_why)}"
        )
    if estimate.work > limits.work:
        part = max(estimate.parts, key=lambda p: p.work)
        hours = part.work * SECONDS_PER_STEP_BATCHED / 3600.0
        return part, (
            f"would need about {estimate.work:.2g} plant steps of work (at least {hours:.2g} h of "
            f"computing), over the work budget of {limits.work:.2g} "
            f"({_budget_source(limits.work_source)}); {_advice('work', '')}"
        )
    return None


def check(estimate: Estimate, limits: Limits) -> None:
    """Raise :class:`BudgetError` if ``estimate`` exceeds ``limits`` (or the memory left).

    The message names the part that weighs most and the fields that drive it.
    """
    found = shortfall(estimate, limits)
    if found is not None:
        part, reason = found
        raise BudgetError(f"{_lead(estimate, part)} {reason}")


def _lead(estimate: Estimate, part: Part) -> str:
    fields = _field_text(part.fields)
    where = f" {part.label}" if part.label else ""
    return f"{estimate.command}: {fields}:{where}" if fields else f"{estimate.command}:{where}"


def _detail(part: Part) -> str:
    return f" ({part.detail})" if part.detail else ""


def _budget_source(source: str) -> str:
    if source == "default":
        return "the default"
    return source if source.startswith("QUADANALYSIS_") else f"config key {source}"


def _advice(kind: str, why: str) -> str:
    variable = MEMORY_VARIABLE if kind == "memory" else WORK_VARIABLE
    if why.startswith("what "):
        return "lower the sizes, or give the process more memory"
    return f"lower the sizes, or raise the budget ([limits] {kind} in the config, or {variable})"


def _steps(duration: float, step: float) -> float:
    return math.ceil(duration / step - 1e-9) if duration / step < 1e18 else duration / step


def controller_sample_cost(name: str, options: Any) -> float:
    """Work of one controller sample, plant steps (an MPC sample costs its QP)."""
    if name != "mpc":
        return 1.0
    nc = _int(getattr(options, "Nc", 3), 3)
    np_ = _int(getattr(options, "Np", 80), 80)
    cost = 4.0 + nc * nc / 2.0
    if getattr(options, "preview", False):
        cost += np_
    return cost


def _int(value: Any, default: int) -> int:
    return int(value) if isinstance(value, int) and not isinstance(value, bool) else default


def mpc_design_part(
    Np: Any, Nc: Any, fields: list[tuple[str, Any, str]], copies: float = 1.0
) -> Part:
    """The MPC's matrices: F, Φ, H⁻¹Φᵀ and their copies (8·(5 Np·Nc + 12 Np) B), the
    Hessian, the constraint rows, their sparse forms and an OSQP factorisation (150 Nc² B);
    building Φ row by row is Np steps of work. ``copies`` OSQP instances (one per batch run).
    """
    np_, nc = _int(Np, 80), _int(Nc, 3)
    memory = 8.0 * (5.0 * np_ * nc + 12.0 * np_) + 150.0 * nc * nc
    memory += max(copies - 1.0, 0.0) * (OSQP_INSTANCE_BYTES + 150.0 * nc * nc)
    detail = f"prediction matrices of {float(np_) * nc:.3g} entries"
    return Part("the MPC's prediction matrices", memory, float(np_) + float(nc) ** 3 / 1e3,
                fields, detail=detail)  # fmt: skip


def single_run_part(
    label: str,
    duration: float,
    plant_step: float,
    sample_time: float,
    sample_cost: float,
    fields: list[tuple[str, Any, str]],
    *,
    kept: bool = True,
    extra_per_record: float = 0.0,
) -> Part:
    """One run recorded at every plant step (the CLI's ``simulate`` and the study's runs)."""
    steps = _steps(duration, plant_step)
    records = steps + 1
    samples = duration / max(sample_time, plant_step)
    per_record = (KEPT_BYTES_PER_RECORD if kept else SINGLE_RUN_BYTES_PER_RECORD) + extra_per_record
    detail = f"{steps:.3g} plant steps of {plant_step:g} s, every one recorded"
    return Part(label, records * per_record, steps + samples * sample_cost, fields, kept,
                detail)  # fmt: skip


def batch_part(
    label: str,
    runs: float,
    duration: float,
    plant_step: float,
    record_step: float,
    cost_per_step: float,
    fields: list[tuple[str, Any, str]],
) -> Part:
    """A batch of ``runs`` runs recorded every ``record_step`` (campaigns)."""
    steps = _steps(duration, plant_step)
    records = _steps(duration, max(record_step, plant_step)) + 1
    memory = runs * records * BATCH_BYTES_PER_RUN_RECORD
    detail = f"{runs:.3g} runs of {steps:.3g} plant steps, {records:.3g} records each"
    return Part(label, memory, runs * steps * cost_per_step, fields, True, detail)


# --------------------------------------------------------------------------------------------
# commands
# --------------------------------------------------------------------------------------------


def _given(settings: Any, section: str, key: str) -> bool:
    return key in settings.given.get(section, {})


def _sample_time(settings: Any, name: str) -> float:
    dt = getattr(settings.controllers[name], "dt", None)
    return float(dt) if isinstance(dt, int | float) and not isinstance(dt, bool) else 0.05


def _run_fields(
    settings: Any, name: str | None, duration_flag: tuple[str, Any, str] | None
) -> list[tuple[str, Any, str]]:
    fields = [duration_flag] if duration_flag else []
    if _given(settings, "simulation", "plant_step"):
        fields.append(("[simulation] plant_step", settings.simulation.plant_step, "s"))
    if name and name in settings.controllers and _given(settings, name, "dt"):
        fields.append((f"[{name}] dt", settings.given[name]["dt"], "s"))
    return fields


def _plant_step(settings: Any, name: str | None) -> float:
    step = float(settings.simulation.plant_step)
    if name is None:
        return step
    # as quadanalysis.runs.plant_step_for (not imported: it loads python-control, seconds)
    sample_time = _sample_time(settings, name)
    ratio = sample_time / step
    if round(ratio) >= 1 and abs(ratio - round(ratio)) <= 1e-9 * max(ratio, 1.0):
        return step
    return sample_time / math.ceil(ratio)


def _controller_run(settings: Any, name: str, label: str, duration: float,
                    duration_flag: tuple[str, Any, str] | None, *, kept: bool = True,
                    extra: float = 0.0) -> Part:  # fmt: skip
    options = settings.controllers[name]
    return single_run_part(
        label,
        duration,
        _plant_step(settings, name),
        _sample_time(settings, name),
        controller_sample_cost(name, options),
        _run_fields(settings, name, duration_flag),
        kept=kept,
        extra_per_record=extra,
    )


def _mpc_parts(settings: Any, copies: float = 1.0) -> list[Part]:
    if "mpc" not in settings.controllers:
        return []
    options = settings.controllers["mpc"]
    fields = [(f"[mpc] {k}", settings.given["mpc"][k], "") for k in ("Np", "Nc")
              if _given(settings, "mpc", k)]  # fmt: skip
    part = mpc_design_part(getattr(options, "Np", 80), getattr(options, "Nc", 3), fields, copies)
    part.kept = True
    return [part]


def _campaign_parts(settings: Any, samples: int, samples_field: tuple[str, Any, str]) -> list[Part]:
    from quadanalysis.controllers.registry import CONTROLLER_NAMES

    rs = settings.robustness
    step = float(settings.simulation.plant_step)
    common = []
    for key, unit in (("duration", "s"), ("record_step", "s"), ("sample_time", "s")):
        if _given(settings, "robustness", key):
            common.append((f"[robustness] {key}", getattr(rs, key), unit))
    if _given(settings, "simulation", "plant_step"):
        common.append(("[simulation] plant_step", step, "s"))
    n = len(CONTROLLER_NAMES)
    cost = (
        sum(
            1.0
            + controller_sample_cost(c, settings.controllers[c]) * step / _sample_time(settings, c)
            for c in CONTROLLER_NAMES
        )
        / n
    )
    monte_carlo = batch_part(
        "the Monte-Carlo runs",
        float(samples) * n,
        rs.duration,
        step,
        rs.record_step,
        cost,
        [samples_field, *common],
    )
    # The draws run in chunks (quadanalysis.robustness.chunks): a process holds one chunk's
    # traces at a time (at most 2000 draws by default) and keeps per-draw metrics only, about
    # 40 bytes a draw plus 55 a draw and controller.
    chunk = float(min(samples, rs.chunk_size or 2000))
    monte_carlo.memory = monte_carlo.memory * chunk / float(samples)
    parts = [
        monte_carlo,
        Part("the per-draw metrics", float(samples) * (40 + 55 * n), 0.0, [samples_field]),
    ]
    sweep_field = ("[robustness] sweep_points", rs.sweep_points, "")
    sweep_fields = [sweep_field] if _given(settings, "robustness", "sweep_points") else []
    parts.append(
        batch_part(
            "the sweeps",
            float(rs.sweep_points) * 4 * n,
            rs.duration,
            step,
            rs.record_step,
            cost,
            [*sweep_fields, *common] or [sweep_field],
        )  # fmt: skip
    )
    coupled_fields = [(f"[robustness] {k}", getattr(rs, k), u)
                      for k, u in (("coupled_duration", "s"), ("coupled_tilts_deg", "deg"))
                      if _given(settings, "robustness", k)]  # fmt: skip
    if _given(settings, "simulation", "plant_step"):
        coupled_fields.append(("[simulation] plant_step", step, "s"))
    cases = (len(rs.coupled_tilts_deg) + 2) * n
    coupled = batch_part("the coupled 6-DOF runs", float(cases), rs.coupled_duration, step, step,
                         3.0, coupled_fields)  # fmt: skip
    coupled.memory *= 2.0  # 12 states instead of 2-3
    parts.append(coupled)
    if rs.stability_check:
        # fixed grids: 21 masses over 300 s at 20 ms, 21 lags over 60 s at 5 ms
        parts.append(batch_part("the PID stability bounds", 21, 300.0, 0.02, 0.1, 1.0, []))
        parts.append(batch_part("the PID stability bounds", 21, 60.0, 0.005, 0.01, 1.0, []))
    # one OSQP instance per run of the chunk in progress (the chunks run one at a time)
    parts.extend(_mpc_parts(settings, copies=chunk))
    return parts


def estimate_command(command: str, settings: Any, **options: Any) -> Estimate:
    """The estimate of ``command`` (simulate, report, stability, robustness) with ``settings``.

    Parameters
    ----------
    command : str
    settings : Settings
    **options
        simulate: ``controller``, ``scenario``, ``duration``, ``csv``; robustness:
        ``samples``.
    """
    from quadanalysis.controllers.registry import CONTROLLER_NAMES
    from quadanalysis.scenarios import SCENARIOS, get_scenario

    parts: list[Part] = []
    if command == "simulate":
        name = options.get("controller")
        duration = options.get("duration")
        flag = ("--duration", float(duration), "s") if duration is not None else None
        extra = CSV_BYTES_PER_RECORD if options.get("csv") else 0.0
        if name in (None, "open-loop"):
            spec = SCENARIOS["open-loop"]
            run_duration = spec.duration if duration is None else float(duration)
            step = float(settings.simulation.plant_step)
            parts.append(single_run_part("the open-loop run", run_duration, step, step, 1.0,
                                         _run_fields(settings, None, flag), kept=False,
                                         extra_per_record=extra))  # fmt: skip
        else:
            spec = get_scenario(options.get("scenario") or "step")
            run_duration = spec.duration if duration is None else float(duration)
            label = f"the {run_duration:g} s {spec.name} run"
            parts.append(_controller_run(settings, name, label, run_duration, flag, kept=False,
                                         extra=extra))  # fmt: skip
            if name == "mpc":
                parts.extend(_mpc_parts(settings))
    elif command in ("report", "stability"):
        # the study's RUN_SCENARIOS (quadanalysis.study loads python-control: not imported)
        scenarios = ("step", "trapezoid", "sine") if command == "report" else ("step",)
        for name in CONTROLLER_NAMES:
            for scenario in scenarios:
                spec = get_scenario(scenario)
                label = f"the {spec.duration:g} s {scenario} runs"
                parts.append(_controller_run(settings, name, label, spec.duration, None))
            # the largest run is recorded in full before it is reduced to what is kept
            spec = get_scenario(scenarios[-1])
            parts.append(_controller_run(settings, name, f"the {spec.duration:g} s "
                                         f"{spec.name} runs", spec.duration, None,
                                         kept=False))  # fmt: skip
        parts.extend(_mpc_parts(settings))
        if command == "report":
            open_loop = SCENARIOS["open-loop"]
            step = float(settings.simulation.plant_step)
            parts.append(single_run_part("the open-loop runs", 3 * open_loop.duration, step, step,
                                         1.0, _run_fields(settings, None, None)))  # fmt: skip
            if settings.report.robustness:
                samples = settings.robustness.report_samples
                given = _given(settings, "robustness", "report_samples")
                field_ = ("[robustness] report_samples", samples, "")
                parts.extend(_campaign_parts(settings, samples, field_))
                del given
    elif command == "robustness":
        samples = options.get("samples")
        if samples is not None:
            field_ = ("--samples", int(samples), "")
        else:
            samples = settings.robustness.samples
            field_ = ("[robustness] samples", samples, "")
        parts.extend(_campaign_parts(settings, int(samples), field_))
    else:
        raise ValueError(f"command={command!r} is unknown")
    base = REPORT_RENDERING_BYTES if command == "report" else 0.0
    return Estimate(command, parts, base)


def check_command(command: str, settings: Any, **options: Any) -> Estimate:
    """Estimate ``command`` and refuse it (:class:`BudgetError`) when over the budget."""
    estimate = estimate_command(command, settings, **options)
    check(estimate, getattr(settings, "limits", None) or Limits())
    return estimate


#: Records this small are not checked against the memory left (64 MiB).
_ALWAYS_FITS = 64.0 * 2**20


def guard_simulation(
    n_steps: int, record_every: int, batch_size: int | None, n_states: int,
    names: tuple[str, str, str],
) -> None:  # fmt: skip
    """Refuse one simulation whose records cannot fit in this machine's memory at all.

    The engine's last line (the commands check the budget before): raises ``MemoryError``'s
    polite form, a :class:`BudgetError`, naming ``duration``, ``plant_step`` and
    ``record_step`` as the caller gave them (``names``), instead of letting numpy try.
    """
    records = n_steps // record_every + 1
    runs = 1 if batch_size is None else batch_size
    per = SINGLE_RUN_BYTES_PER_RECORD if batch_size is None else 8.0 * (n_states + 8)
    need = float(records) * runs * per
    if need <= _ALWAYS_FITS:
        # reading the limits costs more than a short compiled run
        return
    room, why = available_memory()
    try:
        physical = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        physical = math.inf
    if physical < room:
        room, why = float(physical), "this machine's memory"  # fmt: skip
    if need > room:
        duration, plant_step, record_step = names
        raise BudgetError(
            f"{duration}, {plant_step} and {record_step} give {records:.3g} records"
            f"{'' if batch_size is None else f' of {runs} runs'}, about {format_bytes(need)}, "
            f"more than {why} ({format_bytes(room)})"
        )
