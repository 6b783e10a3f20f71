"""The ``quadanalysis`` command.

Sub-commands: ``simulate``, ``report``, ``stability``, ``robustness`` and ``list``;
``quadanalysis --version``. Each option's help states its meaning, unit, allowed values and
default, taken from the registry, the scenarios and the settings' field metadata, the same
sources the checks use. Bad input (a flag, a config key or value, a controller parameter, a
flag that does not apply to the chosen controller, an option given twice) gives one line on
stderr naming the field, the value and what is allowed, and exit status 2, with nothing
written.

Examples
--------
>>> main(["simulate", "--controller", "pid", "--thrust", "5"])
2
>>> args = build_parser().parse_args(["simulate", "--controller", "smc", "--duration", "5"])
>>> args.controller, args.duration, args.scenario
('smc', 5.0, None)
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from typing import Any, NoReturn

__all__ = ["main", "run", "build_parser", "EXAMPLES", "LISTINGS"]

EXIT_USAGE = 2


class UsageError(Exception):
    """Bad input from the command line or a config file (exit status 2)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, not the usage block
        raise UsageError(message)


# ------------------------------------------------------------------------------ value checks
class _Check:
    """An option's value check: its ``allowed`` text is what the help prints and what the error
    line says, so the two cannot disagree."""

    def __init__(self, allowed: str, convert: Callable[[str], Any], name: str) -> None:
        self.allowed = allowed
        self._convert = convert
        self.__name__ = name  # argparse names the type in some messages

    def __call__(self, text: str) -> Any:
        try:
            return self._convert(text)
        except (ValueError, TypeError):
            raise argparse.ArgumentTypeError(
                f"{text!r} is invalid: must be {self.allowed}"
            ) from None


def _finite(text: str, *, positive: bool) -> float:
    value = float(text)
    if not math.isfinite(value) or (positive and value <= 0):
        raise ValueError(text)
    return value


_POSITIVE_NUMBER = _Check(
    "a finite number > 0", lambda text: _finite(text, positive=True), "positive number"
)
_FINITE_NUMBER = _Check("a finite number", lambda text: _finite(text, positive=False), "number")


def _positive_integer(text: str) -> int:
    value = int(text)
    if value < 1:
        raise ValueError(text)
    return value


_POSITIVE_INT = _Check("an integer >= 1", _positive_integer, "positive integer")


def _setting_check(section: str, key: str) -> _Check:
    """The check of a flag that sets config key ``[section] key``: the value is read as TOML and
    validated by the config's own rules, and ``allowed`` is that key's metadata."""
    entry = _setting(section, key)

    def convert(text: str) -> Any:
        import tomllib

        from quadanalysis.settings import ConfigError, parse_settings

        try:
            value = tomllib.loads(f"value = {text}")["value"]
        except tomllib.TOMLDecodeError:
            raise ValueError(text) from None
        try:
            parse_settings(f"[{section}]\n{key} = {text}\n")
        except ConfigError:
            raise ValueError(text) from None
        return value

    return _Check(entry.allowed, convert, f"[{section}] {key}")


def _setting(section: str, key: str) -> Any:
    """The config reference entry of ``[section] key`` (help text, unit, default)."""
    from quadanalysis.settings.reference import config_keys

    (entry,) = [k for k in config_keys(section) if k.key == key]
    return entry


class _Once(argparse.Action):
    """Store an option's value, refusing the option a second time: argparse would otherwise
    keep the last value and drop the first without a word."""

    def __call__(self, parser, namespace, values, option_string=None) -> None:  # type: ignore[override]
        seen = vars(namespace).setdefault("_given_once", {})
        if self.dest in seen and seen[self.dest] != values:
            raise argparse.ArgumentError(
                self, f"given twice ({seen[self.dest]!r} and {values!r}); give it once"
            )
        seen[self.dest] = values
        setattr(namespace, self.dest, values)


# ------------------------------------------------------------------------------------ parser
class _HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Option help wrapped at the terminal's width; description and examples (the epilog)
    kept as written."""

    def __init__(self, prog: str) -> None:
        super().__init__(prog, max_help_position=28)

    def _split_lines(self, text: str, width: int) -> list[str]:
        import textwrap

        lines = textwrap.wrap(" ".join(text.split()), width, break_on_hyphens=False)
        # A wrapped line starting with "-" would read as a new option: pull a word down to it.
        for i in range(1, len(lines)):
            if lines[i].startswith("-") and " " in lines[i - 1]:
                head, word = lines[i - 1].rsplit(" ", 1)
                lines[i - 1], lines[i] = head, f"{word} {lines[i]}"
        return lines


def _wrapped(text: str) -> str:
    """A description paragraph for the raw formatter."""
    import textwrap

    return textwrap.fill(text, 78, break_on_hyphens=False)


def _help(
    meaning: str,
    *,
    default: str,
    unit: str | None = None,
    allowed: str | None = None,
) -> str:
    """One option's help: meaning, unit, allowed values, default (each stated once)."""
    parts = [meaning.rstrip(".") + "."]
    if unit:
        parts.append(f"Unit: {unit}.")
    if allowed:
        parts.append(f"Allowed: {allowed}.")
    parts.append(default.rstrip(".") + ".")
    # argparse expands %-formats in help texts
    return " ".join(parts).replace("%", "%%")


def _examples(*lines: str) -> str:
    return "examples:\n" + "\n".join(f"  {line}" for line in lines)


#: Examples printed at the end of each sub-command's help (a test parses every one).
EXAMPLES: dict[str, tuple[str, ...]] = {
    "simulate": (
        "quadanalysis simulate --controller smc --scenario trapezoid",
        "quadanalysis simulate --controller mpc --saturate --csv mpc.csv",
        "quadanalysis simulate --controller pid --duration 10 --config my.toml --json",
        "quadanalysis simulate --controller open-loop --thrust 6.3765 --duration 2",
    ),
    "report": (
        "quadanalysis report",
        "quadanalysis report --config my.toml --out my-report --format html --quiet",
    ),
    "stability": (
        "quadanalysis stability",
        "quadanalysis stability --config my.toml --json",
    ),
    "robustness": (
        "quadanalysis robustness --samples 200",
        "quadanalysis robustness --config my.toml --json --quiet",
    ),
    "list": (
        "quadanalysis list controllers",
        "quadanalysis list presets",
        "quadanalysis list config",
    ),
}

_CONFIG_HELP = _help(
    "TOML config file: vehicle, simulation, controller, robustness and report settings, all "
    "checked before any work (every key: 'quadanalysis list config')",
    default="Default: none, the built-in settings (the paper's Table 1 on the OS4 vehicle)",
)


def _version() -> str:
    """The installed distribution's version (the package's own when run from a source tree)."""
    from importlib import metadata

    try:
        return metadata.version("quadanalysis")
    except metadata.PackageNotFoundError:
        from quadanalysis import __version__

        return __version__


def _add_config(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", metavar="FILE", default=None, action=_Once, help=_CONFIG_HELP)


def _add_json(parser: argparse.ArgumentParser, instead_of: str) -> None:
    parser.add_argument(
        "--json",
        action="store_true",
        help=_help(
            f"Print strict JSON on stdout instead of {instead_of} (no NaN or Infinity: a "
            "missing value is null)",
            default="Default: off",
        ),
    )


def _add_simulate(commands: Any) -> None:
    from quadanalysis.controllers.registry import CONTROLLER_NAMES, REGISTRY
    from quadanalysis.formatting import format_number
    from quadanalysis.params import QuadParams
    from quadanalysis.scenarios import SCENARIO_NAMES, SCENARIOS

    sim = commands.add_parser(
        "simulate",
        help="simulate one closed or open loop",
        description=_wrapped(
            "Simulate one controller on one scenario (or the open loop) and print "
            "its metrics with their units."
        ),
        epilog=_examples(*EXAMPLES["simulate"]),
        formatter_class=_HelpFormatter,
    )
    laws = "; ".join(f"{name}: {spec.description}" for name, spec in REGISTRY.items())
    sim.add_argument(
        "--controller",
        required=True,
        choices=(*CONTROLLER_NAMES, "open-loop"),
        action=_Once,
        help=_help(
            f"The altitude law to run ({laws}; open-loop: no controller, the constant thrust "
            "--thrust)",
            default="Required",
        ),
    )
    scenarios = "; ".join(
        f"{name}: {spec.description}" for name, spec in SCENARIOS.items() if name != "open-loop"
    )
    sim.add_argument(
        "--scenario",
        choices=SCENARIO_NAMES,
        default=None,
        action=_Once,
        help=_help(
            f"The reference to follow ({scenarios}; open-loop: "
            f"{SCENARIOS['open-loop'].description}, with --controller open-loop only)",
            default="Default: step with a controller, open-loop with --controller open-loop",
        ),
    )
    sim.add_argument(
        "--thrust",
        metavar="U1",
        type=_FINITE_NUMBER,
        default=None,
        action=_Once,
        help=_help(
            "Constant collective thrust of --controller open-loop (hover: m g, "
            f"{format_number(QuadParams().hover_thrust, style='ascii')} N for the default "
            "vehicle); refused with a controller",
            unit="N",
            allowed=_FINITE_NUMBER.allowed,
            default="Required with --controller open-loop; no default",
        ),
    )
    durations = ", ".join(f"{name} {spec.duration:g} s" for name, spec in SCENARIOS.items())
    sim.add_argument(
        "--duration",
        metavar="T",
        type=_POSITIVE_NUMBER,
        default=None,
        action=_Once,
        help=_help(
            "Length of the run",
            unit="s",
            allowed=_POSITIVE_NUMBER.allowed,
            default=f"Default: the scenario's ({durations})",
        ),
    )
    _add_config(sim)
    saturate = _setting("simulation", "saturate")
    sim.add_argument(
        "--saturate",
        action="store_true",
        help=_help(
            f"Set [simulation] saturate = true: {saturate.help}",
            default=f"Default: [simulation] saturate of the config ({saturate.default_text})",
        ),
    )
    sim.add_argument(
        "--csv",
        metavar="FILE",
        default=None,
        action=_Once,
        help=_help(
            "Also write the time series (t, z, z_dot, altitude, z_ref, U1, ...) to this CSV file",
            default="Default: none, no file written",
        ),
    )
    _add_json(sim, "the table")


def _add_report(commands: Any) -> None:
    rep = commands.add_parser(
        "report",
        help="build the reproduction report",
        description=_wrapped(
            "Compute the whole study once and render the report (HTML and PDF), "
            "results.json and the figures."
        ),
        epilog=_examples(*EXAMPLES["report"]),
        formatter_class=_HelpFormatter,
    )
    _add_config(rep)
    rep.add_argument(
        "--out",
        metavar="DIR",
        default="reports",
        action=_Once,
        help=_help(
            "Output directory (created if missing; its report files are replaced as a whole)",
            default="Default: reports",
        ),
    )
    rep.add_argument(
        "--format",
        choices=("html", "pdf", "both"),
        default="both",
        action=_Once,
        help=_help(
            "Which documents to render (results.json and the figures are always written)",
            default="Default: both",
        ),
    )
    rep.add_argument(
        "--quiet",
        action="store_true",
        help=_help(
            "No progress lines and no closing message (progress is shown on a terminal only)",
            default="Default: off",
        ),
    )


def _add_stability(commands: Any) -> None:
    stab = commands.add_parser(
        "stability",
        help="stability evidence (margins, Lyapunov)",
        description=_wrapped(
            "Print the stability evidence of every controller: poles, gain, phase and "
            "disk margins, Lyapunov checks, MPC conditioning, each with its unit."
        ),
        epilog=_examples(*EXAMPLES["stability"]),
        formatter_class=_HelpFormatter,
    )
    _add_config(stab)
    _add_json(stab, "the table")


def _add_robustness(commands: Any) -> None:
    rob = commands.add_parser(
        "robustness",
        help="Monte-Carlo robustness campaign",
        description=_wrapped(
            "Run the robustness campaign (seeded Monte-Carlo draws, one-parameter "
            "sweeps, coupled 6-DOF runs) and print its tables and verdict."
        ),
        epilog=_examples(*EXAMPLES["robustness"]),
        formatter_class=_HelpFormatter,
    )
    _add_config(rob)
    samples = _setting("robustness", "samples")
    check = _setting_check("robustness", "samples")
    rob.add_argument(
        "--samples",
        metavar="N",
        type=check,
        default=None,
        action=_Once,
        help=_help(
            "Monte-Carlo draws per controller (overrides [robustness] samples)",
            unit=samples.unit,
            allowed=check.allowed,
            default=f"Default: [robustness] samples of the config ({samples.default_text})",
        ),
    )
    _add_json(rob, "the tables")
    rob.add_argument(
        "--quiet",
        action="store_true",
        help=_help(
            "No progress bars on stderr (shown on a terminal only; --json implies --quiet)",
            default="Default: off",
        ),
    )
    rob.add_argument(
        "--workers",
        metavar="N",
        type=_POSITIVE_INT,
        default=None,
        action=_Once,
        help=_help(
            "Local worker processes for the Monte-Carlo chunks, or the size of --scheduler "
            "local (1: this process; overrides [robustness] workers)",
            unit="processes",
            allowed=_POSITIVE_INT.allowed,
            default="Default: this process up to 1000 draws, else one process per core",
        ),
    )
    rob.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        default=None,
        action=_Once,
        help=_help(
            'A Dask distributed scheduler for the chunks, or "local" for a LocalCluster on '
            "127.0.0.1 (needs the optional extra distributed; overrides [robustness] scheduler)",
            allowed='"local" or tcp://host[:port]',
            default="Default: none",
        ),
    )
    rob.add_argument(
        "--checkpoint",
        metavar="DIR",
        default=None,
        action=_Once,
        help=_help(
            "Keep every finished chunk in DIR; the same command resumes a killed campaign "
            "(overrides [robustness] checkpoint)",
            default="Default: none",
        ),
    )
    rob.add_argument(
        "--chunk-size",
        metavar="K",
        type=_POSITIVE_INT,
        default=None,
        action=_Once,
        help=_help(
            "Draws per chunk (overrides [robustness] chunk_size)",
            unit="draws",
            allowed=_POSITIVE_INT.allowed,
            default="Default: 250, at least 100, fewer for small campaigns",
        ),
    )


#: What ``quadanalysis list`` lists.
LISTINGS: dict[str, str] = {
    "controllers": "every controller, its config section and whether the paper has it",
    "presets": "every vehicle preset and the source of its values",
    "scenarios": "every scenario, its duration and what it is",
    "config": "every config key with its default, unit and allowed values",
}


def _add_list(commands: Any) -> None:
    listing = commands.add_parser(
        "list",
        help="list controllers, presets, scenarios or config keys",
        description="List what the other commands accept.\n\n"
        + "\n".join(f"  {name:<12} {text}" for name, text in LISTINGS.items()),
        epilog=_examples(*EXAMPLES["list"]),
        formatter_class=_HelpFormatter,
    )
    listing.add_argument("what", choices=tuple(LISTINGS), help="what to list (required)")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for documentation and tests)."""
    parser = _Parser(
        prog="quadanalysis",
        formatter_class=_HelpFormatter,
        description="Reproduce and check the PID/MPC/SMC quadcopter altitude-control study.",
        epilog="Run 'quadanalysis COMMAND --help' for a command's options, defaults and examples.",
        # an abbreviated flag (--dur) would be taken for the one it starts, silently
        allow_abbrev=False,
    )
    parser.add_argument(
        "--version",
        action="version",
        version=f"quadanalysis {_version()}",
        help="print the version",
    )
    commands = parser.add_subparsers(
        dest="command", required=True, parser_class=_Parser, metavar="COMMAND"
    )
    _add_simulate(commands)
    _add_report(commands)
    _add_stability(commands)
    _add_robustness(commands)
    _add_list(commands)
    for sub in commands.choices.values():
        sub.allow_abbrev = False
    return parser


def _progress(quiet: bool) -> Callable[[str], None] | None:
    """Progress lines on stderr, only when attached to a terminal and not --quiet."""
    if quiet or not sys.stderr.isatty():
        return None

    in_bar = False
    start = time.monotonic()

    def report(step: str) -> None:
        nonlocal in_bar
        elapsed = f"[{time.monotonic() - start:5.1f} s]"
        if step.endswith("%"):  # a progress bar: redraw it in place
            sys.stderr.write(f"\rquadanalysis: {elapsed} {step}")
            in_bar = not step.endswith("100 %")
            if not in_bar:
                sys.stderr.write("\n")
        else:
            sys.stderr.write(("\n" if in_bar else "") + f"quadanalysis: {elapsed} {step} ...\n")
            in_bar = False
        sys.stderr.flush()

    return report


def _load(path: str | None):
    """Load and validate the whole config (every section, every rule) before any work, so a
    bad value fails here with the same line from every command."""
    from quadanalysis.settings import load_settings

    return load_settings(path)


def _check_simulate_flags(args: argparse.Namespace) -> None:
    """Refuse a flag that does not apply to the chosen controller: none is dropped silently."""
    if args.controller == "open-loop":
        if args.scenario not in (None, "open-loop"):
            raise UsageError(
                f"--scenario={args.scenario} needs a controller; --controller open-loop runs "
                "the open-loop scenario only"
            )
        if args.thrust is None:
            raise UsageError("--thrust U1 (N) is required with --controller open-loop")
    else:
        if args.thrust is not None:
            raise UsageError(
                f"--thrust={args.thrust:g} applies to --controller open-loop only, not to "
                f"--controller {args.controller}"
            )
        if args.scenario == "open-loop":
            raise UsageError(
                f"--scenario=open-loop runs with --controller open-loop only, not with "
                f"--controller {args.controller} (allowed: step, trapezoid, sine)"
            )


def _warn(message: str) -> None:
    print(f"quadanalysis: warning: {message}", file=sys.stderr)


def _command_simulate(args: argparse.Namespace) -> int:
    # Each command loads and checks everything it can before importing the heavy modules
    # (python-control, matplotlib): a refusal takes a fraction of a second.
    _check_simulate_flags(args)
    settings = _load(args.config)
    to_stdout = args.csv == "-"
    if to_stdout and args.json:
        raise UsageError("--csv - and --json both write to stdout; give --csv a file path")
    if args.csv is not None and not to_stdout:
        _check_output_file("--csv", args.csv)  # '' included: refused, not ignored
    _check_budget(
        "simulate",
        settings,
        controller=args.controller,
        scenario=args.scenario,
        duration=args.duration,
        csv=bool(args.csv),
    )
    from quadanalysis.cli_format import format_simulation
    from quadanalysis.run_metrics import result_metrics
    from quadanalysis.runs import Runner
    from quadanalysis.scenarios import get_scenario
    from quadanalysis.simulate import dumps_strict

    runner = Runner(settings)
    saturate = True if args.saturate else None
    if args.controller == "open-loop":
        if "divergence_bound" in settings.section("simulation"):
            _warn(
                "[simulation] divergence_bound does not apply to --controller open-loop: only "
                "a non-finite state counts as divergence there"
            )
        result = runner.open_loop(args.thrust, args.duration, saturate=saturate, jit=False)
        metrics: dict[str, Any] = {
            "final_z": float(result.z[-1]),
            "final_z_dot": float(result.z_dot[-1]),
            "peak_thrust": float(result.peak_thrust),
        }
    else:
        spec = get_scenario(args.scenario or "step")
        # one run: the Python engine is faster than importing the compiled kernels
        result = runner.run(
            args.controller, spec, duration=args.duration, saturate=saturate, jit=False
        )
        metrics = result_metrics(result, spec.kind)
    payload = {
        "controller": result.controller,
        "scenario": result.scenario,
        "diverged": bool(result.diverged),
        "divergence_time": result.divergence_time,
        "metrics": metrics,
        "solver_failures": result.solver_failures,
        "measurement_faults": result.measurement_faults,
        "controller_settings": result.controller_settings,
        "vehicle": settings.vehicle.to_dict(),
        "config_hash": settings.hash,
    }
    text = dumps_strict(payload)
    if to_stdout:
        # the CSV is the whole of stdout; the outcome is in the exit status
        sys.stdout.write(result.csv_text())
        sys.stdout.flush()
        return 1 if result.diverged else 0
    if args.csv:
        from quadanalysis.publish import write_output_file

        write_output_file("--csv", args.csv, result.csv_text().encode("utf-8"))
    print(text if args.json else format_simulation(payload))
    return 1 if result.diverged else 0


def _check_output_file(flag: str, path: str) -> None:
    """Refuse an output path that cannot be written, before any work: its directory must
    exist and a file must really be creatable in it (``os.access`` says yes to root)."""
    from quadanalysis.publish import check_output_file

    try:
        check_output_file(flag, path)
    except ValueError as error:
        raise UsageError(str(error)) from None


def _check_budget(command: str, settings: Any, **options: Any) -> None:
    """Refuse, before allocating anything, settings the command cannot study, and work whose
    estimate exceeds the resource budget."""
    from quadanalysis.budget import check_command
    from quadanalysis.settings import check_study

    check_study(settings, command)
    check_command(command, settings, **options)


def _command_report(args: argparse.Namespace) -> int:
    config = _load(args.config)
    _check_budget("report", config)
    from quadanalysis.interrupts import REPORT_WORKER_MODULES, start_forkserver, stop_forkserver

    formats = ("html", "pdf") if args.format == "both" else (args.format,)
    try:
        # the report's workers are forked from this server: it imports what they run while
        # this process imports the report. Inside the try: an interrupt during that import
        # must stop the server too, not leave it importing (and loading kernels) alone.
        start_forkserver(REPORT_WORKER_MODULES)
        from quadanalysis.report import ReportError, build_report

        try:
            outcome = build_report(
                config, args.out, formats=formats, progress=_progress(args.quiet)
            )
        except ReportError as error:
            # PDFBackendError: the HTML, results.json and figures are written; the message
            # says what to install.
            print(f"quadanalysis: error: {_one_line(error)}", file=sys.stderr)
            return 1
    finally:
        stop_forkserver()
    failed = list(outcome["failed_sections"]) + list(outcome["failed_figures"])
    if failed:
        print(
            f"quadanalysis: report written to {args.out}/ with FAILED parts: {', '.join(failed)}",
            file=sys.stderr,
        )
        return 1
    if not args.quiet:
        print(f"report written to {args.out}/")
    return 0


def _command_stability(args: argparse.Namespace) -> int:
    settings = _load(args.config)
    _check_budget("stability", settings)
    from quadanalysis.cli_format import format_stability_table
    from quadanalysis.simulate import dumps_strict
    from quadanalysis.stability import stability_summary

    summary = stability_summary(settings)
    print(dumps_strict(summary) if args.json else format_stability_table(summary))
    return 0


def _command_robustness(args: argparse.Namespace) -> int:
    config = _load(args.config)
    _check_budget("robustness", config, samples=args.samples)
    from quadanalysis import robustness
    from quadanalysis.cli_format import format_campaign_table
    from quadanalysis.robustness.summary import format_campaign_notes
    from quadanalysis.simulate import dumps_strict

    campaign = robustness.run_campaign(
        config,
        samples=args.samples,
        progress=_progress(args.quiet or args.json),
        workers=args.workers,
        scheduler=args.scheduler,
        checkpoint=args.checkpoint,
        chunk_size=args.chunk_size,
    )
    if args.json:
        print(dumps_strict(campaign))
    else:
        print(format_campaign_table(campaign))
        print(format_campaign_notes(campaign))
    if campaign["failures"]:
        where = "; ".join(
            f"part {f['part']}" if "part" in f else f"draws {f['draws'][0]}-{f['draws'][1]}"
            for f in campaign["failures"]
        )
        print(
            f"quadanalysis: {len(campaign['failures'])} task(s) of the campaign failed ({where}); "
            f"statistics over {campaign['completed_samples']} of {campaign['samples']} draws",
            file=sys.stderr,
        )
        return 1
    return 0


def _command_list(args: argparse.Namespace) -> int:
    from quadanalysis import cli_format

    print(
        {
            "controllers": cli_format.format_controllers,
            "presets": cli_format.format_presets,
            "scenarios": cli_format.format_scenarios,
            "config": cli_format.format_config_keys,
        }[args.what]()
    )
    return 0


_COMMANDS = {
    "list": _command_list,
    "simulate": _command_simulate,
    "report": _command_report,
    "stability": _command_stability,
    "robustness": _command_robustness,
}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status.

    0 success; 1 a diverged run, a failed report part or an error writing output; 2 bad
    input (a flag, a config value, a resource estimate over the budget, an unusable output
    path); 128 + N on signal N (130 SIGINT, 143 SIGTERM, 129 SIGHUP), after the clean-up;
    141 when stdout is a pipe closed by its reader (``| head``), quietly.
    Every error is one line on stderr. Warnings (numpy, matplotlib) are collected: they never
    appear with an error or under ``--quiet`` / ``--json``; otherwise they are listed after
    the output, one line each.
    """
    _one_blas_thread()
    from quadanalysis.interrupts import Interrupted, handle_signals, raise_if_interrupted

    caught: list[warnings.WarningMessage] = []
    quiet = True
    status = EXIT_USAGE
    try:
        with handle_signals(), warnings.catch_warnings(record=True) as caught:
            status, quiet = _run(argv)
            raise_if_interrupted()  # one dropped on the way (in a finalizer) ends it here
    except Interrupted as interrupt:
        _error_line(f"interrupted by {interrupt.name}")
        _keep_the_interrupted_work(interrupt)
        _leave_to_the_system()
        return interrupt.exit_status
    except KeyboardInterrupt as interrupt:  # raised by something else than our handler
        _error_line("interrupted")
        _keep_the_interrupted_work(interrupt)
        _leave_to_the_system()
        return 130
    except BrokenPipeError:
        _silence_stdout()
        return EXIT_BROKEN_PIPE
    if status in (0, 1) and not quiet:
        _show_warnings(caught)
    return status


EXIT_BROKEN_PIPE = 141  # 128 + SIGPIPE, what a shell reports for a tool cut off by `head`


def run() -> NoReturn:
    """The ``quadanalysis`` program (and ``python -m quadanalysis``): :func:`main`, then exit
    with its status, the heap left to the operating system.

    The interpreter's last collection at exit walks every object still alive: after a
    report, with matplotlib's, weasyprint's and the study's objects in memory, that took
    about 1.2 s of the command's wall time, after its work and its output were done (0.1 s
    with the heap frozen). Nothing the command leaves needs a finalizer by then: its files
    are published, its workers reaped. :func:`main` itself leaves the collector alone when it
    ends as usual (it is called many times in one process by tests and scripts).
    """
    status = main()
    if not _flush_output():
        status = EXIT_BROKEN_PIPE
    if _INTERRUPTED_WORK:
        # The interrupt's one line is printed: the work it cut short, kept alive until now
        # (_keep_the_interrupted_work), is released as the interpreter exits, and a finalizer
        # of it that fails then (a suspended generator closed half-way) printed its traceback
        # after the line.
        sys.unraisablehook = _ignore_at_the_interrupted_exit
    _leave_to_the_system()
    sys.exit(status)


def _ignore_at_the_interrupted_exit(unraisable: Any) -> None:
    """``sys.unraisablehook`` of a program an interrupt ended (:func:`run`): nothing more is
    printed."""


def _flush_output() -> bool:
    """Flush stdout and stderr before the exit; False if stdout is a pipe its reader closed
    (then quietly pointed at /dev/null, as :func:`main` does)."""
    flushed = True
    try:
        sys.stdout.flush()
    except BrokenPipeError:
        _silence_stdout()
        flushed = False
    except ValueError:  # closed by the caller
        pass
    try:
        sys.stderr.flush()
    except (BrokenPipeError, ValueError):
        pass
    return flushed


#: The last interrupt's exception (:func:`_keep_the_interrupted_work`).
_INTERRUPTED_WORK: list[BaseException] = []


def _keep_the_interrupted_work(interrupt: BaseException) -> None:
    """Keep ``interrupt``, and so the frames of the work it cut short, alive until the exit.

    Released at the end of the handler, those frames' objects are finalized then, after the
    command's one line: llvmlite's, of a module numba was compiling when the signal came, were
    half-built (a ``PassBuilder`` whose ``__init__`` the interrupt ended) and printed an
    AttributeError's traceback from ``__del__`` (seen once in about 30 runs). At the exit
    llvmlite's finalizers do nothing. Only the last interrupt is kept, for callers that run
    :func:`main` many times in one process.
    """
    _INTERRUPTED_WORK[:] = [interrupt]


def _leave_to_the_system() -> None:
    """Keep the objects alive now out of the collection the interpreter runs as it exits, so
    that the operating system reclaims them (after an interrupt, and at the end of
    :func:`run`).

    The command has ended its workers mid-task and restored its output by then. Objects tied
    to those workers (the pools' queues and pipes, their threads' locks) can block for ever
    in a finalizer that collection calls: a SIGTERM during the report's robustness campaign
    left the command "Garbage-collecting" with no Python frame left, after it had printed its
    line, in about one run of six.
    """
    import gc

    gc.freeze()


#: The BLAS thread count of the commands (and of the worker processes they start) unless the
#: environment sets one.
BLAS_THREADS = "1"


def _one_blas_thread() -> None:
    """Run numpy's and scipy's BLAS (OpenBLAS) on one thread unless ``OPENBLAS_NUM_THREADS``
    says otherwise.

    The commands' linear algebra is on matrices of a few rows (state-space models, MPC and LQR
    designs, margins, the stability bounds' matrix exponentials), where a second BLAS thread
    only adds waiting for it, and the report and the campaigns already run one process per
    core: a 3×3 ``scipy.linalg.expm`` took 11.8 ms with OpenBLAS's default two threads on the
    loaded 2-core machine and 0.055 ms with one (the report's files byte-identical either
    way). Read by OpenBLAS when numpy loads it, so set only if numpy is not loaded yet (the
    command called in a process that has it keeps what it has). numba's threads
    (``NUMBA_NUM_THREADS``) are not affected.
    """
    if "numpy" not in sys.modules:
        os.environ.setdefault("OPENBLAS_NUM_THREADS", BLAS_THREADS)


def _run(argv: Sequence[str] | None) -> tuple[int, bool]:
    """The command's exit status, and whether warnings must stay unshown."""
    from quadanalysis.config import ConfigError
    from quadanalysis.controllers.base import ControllerConfigError
    from quadanalysis.simulate import SimulationError

    quiet = True
    try:
        args = build_parser().parse_args(argv)
        quiet = bool(getattr(args, "quiet", False) or getattr(args, "json", False))
        quiet = quiet or getattr(args, "csv", None) == "-"
        status = _COMMANDS[args.command](args)
        sys.stdout.flush()  # a closed pipe shows here, inside the handlers below
        return status, quiet
    except (UsageError, ConfigError, ControllerConfigError, SimulationError) as error:
        _error_line(f"error: {_one_line(error)}")
    except ValueError as error:
        # Validation errors of the library (parameters, references, output paths).
        _error_line(f"error: {_one_line(error)}")
    except MemoryError:
        _error_line(
            "error: out of memory; the settings need more than this machine gives "
            "(see 'Resource budget' in README.md: lower the sizes, or the budget)"
        )
    except RecursionError:
        _error_line("error: input nested too deeply")
    except OSError as error:
        if isinstance(error, BrokenPipeError):
            raise
        where = f" ({error.filename})" if error.filename else ""
        _error_line(f"error: {error.strerror or error}{where}")
        return 1, True
    return EXIT_USAGE, True


def _error_line(text: str) -> None:
    try:
        print(f"quadanalysis: {text}", file=sys.stderr, flush=True)
    except (OSError, ValueError):  # stderr closed: nothing more can be said
        pass


def _silence_stdout() -> None:
    """Point stdout at /dev/null so that the interpreter's final flush does not complain."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass


def _show_warnings(caught: list[warnings.WarningMessage], limit: int = 5) -> None:
    seen: list[str] = []
    for item in caught:
        text = f"{item.category.__name__}: {_one_line(item.message)}"
        if text not in seen:
            seen.append(text)
    for text in seen[:limit]:
        _error_line(f"warning: {text}")
    if len(seen) > limit:
        _error_line(f"warning: and {len(seen) - limit} more")


def _one_line(error: BaseException) -> str:
    return " ".join(str(error).split())


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
