"""The ``quadanalysis`` command.

Sub-commands: ``simulate``, ``report``, ``stability``, ``robustness``. Bad input (a flag, a
config key or value, a controller parameter) gives one line on stderr naming the field, the
value and what is allowed, and exit status 2, with nothing written.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import warnings
from collections.abc import Callable, Sequence
from typing import Any, NoReturn

__all__ = ["main", "build_parser"]

EXIT_USAGE = 2


class UsageError(Exception):
    """Bad input from the command line or a config file (exit status 2)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, not the usage block
        raise UsageError(message)


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be a finite number > 0")
    return value


def _finite_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} must be finite")
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} must be an integer >= 1")
    return value


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for documentation and tests)."""
    from quadanalysis.scenarios import SCENARIO_NAMES

    parser = _Parser(
        prog="quadanalysis",
        description="Reproduce and check the PID/MPC/SMC quadcopter altitude-control study.",
    )
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    sim = commands.add_parser("simulate", help="simulate one closed or open loop")
    from quadanalysis.controllers.registry import CONTROLLER_NAMES

    sim.add_argument("--controller", required=True, choices=(*CONTROLLER_NAMES, "open-loop"))
    sim.add_argument(
        "--scenario",
        choices=SCENARIO_NAMES,
        default=None,
        help="default: step for controllers, open-loop for --controller open-loop",
    )
    sim.add_argument(
        "--thrust",
        type=_finite_float,
        default=None,
        help="constant U1 in N for --controller open-loop",
    )
    sim.add_argument("--duration", type=_positive_float, default=None, help="s")
    sim.add_argument("--config", default=None, help="TOML config file")
    sim.add_argument("--saturate", action="store_true", help="clamp 0 <= U1 <= U1_max")
    sim.add_argument("--csv", default=None, help="write the time series to this CSV file")
    sim.add_argument("--json", action="store_true", help="print strict JSON to stdout")

    rep = commands.add_parser("report", help="build the reproduction report")
    rep.add_argument("--config", default=None)
    rep.add_argument("--out", default="reports", help="output directory (default reports/)")
    rep.add_argument("--format", choices=("html", "pdf", "both"), default="both")
    rep.add_argument("--quiet", action="store_true", help="no progress messages")

    stab = commands.add_parser("stability", help="stability evidence (margins, Lyapunov)")
    stab.add_argument("--config", default=None)
    stab.add_argument("--json", action="store_true")

    rob = commands.add_parser("robustness", help="Monte-Carlo robustness campaign")
    rob.add_argument("--config", default=None)
    rob.add_argument("--samples", type=_positive_int, default=None)
    rob.add_argument("--json", action="store_true")
    rob.add_argument("--quiet", action="store_true")
    return parser


def _progress(quiet: bool) -> Callable[[str], None] | None:
    """Progress lines on stderr, only when attached to a terminal and not --quiet."""
    if quiet or not sys.stderr.isatty():
        return None

    in_bar = False

    def report(step: str) -> None:
        nonlocal in_bar
        if step.endswith("%"):  # a progress bar: redraw it in place
            sys.stderr.write(f"\rquadanalysis: {step}")
            in_bar = not step.endswith("100 %")
            if not in_bar:
                sys.stderr.write("\n")
        else:
            sys.stderr.write(("\n" if in_bar else "") + f"quadanalysis: {step} ...\n")
            in_bar = False
        sys.stderr.flush()

    return report


def _load(path: str | None):
    """Load and validate the whole config (every section, every rule) before any work, so a
    bad value fails here with the same line from every command."""
    from quadanalysis.settings import load_settings

    return load_settings(path)


def _command_simulate(args: argparse.Namespace) -> int:
    # Each command loads and checks everything it can before importing the heavy modules
    # (python-control, matplotlib): a refusal takes a fraction of a second.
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
    from quadanalysis.run_metrics import result_metrics
    from quadanalysis.runs import Runner
    from quadanalysis.scenarios import get_scenario
    from quadanalysis.simulate import dumps_strict

    runner = Runner(settings)
    saturate = True if args.saturate else None
    if args.controller == "open-loop":
        if args.scenario not in (None, "open-loop"):
            raise UsageError(
                f"--scenario={args.scenario} needs a controller; --controller open-loop runs "
                "the open-loop scenario only"
            )
        if args.thrust is None:
            raise UsageError("--thrust U1 (N) is required with --controller open-loop")
        result = runner.open_loop(args.thrust, args.duration, saturate=saturate)
        metrics: dict[str, Any] = {
            "final_z": float(result.z[-1]),
            "final_z_dot": float(result.z_dot[-1]),
            "peak_thrust": float(result.peak_thrust),
        }
    else:
        if args.thrust is not None:
            raise UsageError(
                f"--thrust={args.thrust:g} applies to --controller open-loop only, not to "
                f"--controller {args.controller}"
            )
        scenario = args.scenario or "step"
        if scenario == "open-loop":
            raise UsageError("--scenario=open-loop runs with --controller open-loop")
        spec = get_scenario(scenario)
        result = runner.run(args.controller, spec, duration=args.duration, saturate=saturate)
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
    if args.json:
        print(text)
    else:
        state = f"DIVERGED at t = {result.divergence_time:.3f} s" if result.diverged else "ok"
        print(f"{result.controller} on {result.scenario}: {state}")
        for key, value in metrics.items():
            missing = value is None or (isinstance(value, float) and math.isnan(value))
            print(f"  {key:26s} {'n/a' if missing else f'{value:.6g}'}")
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
    from quadanalysis.report import ReportError, build_report

    formats = ("html", "pdf") if args.format == "both" else (args.format,)
    try:
        outcome = build_report(config, args.out, formats=formats, progress=_progress(args.quiet))
    except ReportError as error:
        # PDFBackendError: the HTML, results.json and figures are written; the message says
        # what to install.
        print(f"quadanalysis: error: {_one_line(error)}", file=sys.stderr)
        return 1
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
    from quadanalysis.simulate import dumps_strict

    campaign = robustness.run_campaign(
        config, samples=args.samples, progress=_progress(args.quiet or args.json)
    )
    print(dumps_strict(campaign) if args.json else robustness.format_campaign(campaign))
    return 0


_COMMANDS = {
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
    from quadanalysis.interrupts import Interrupted, handle_signals

    caught: list[warnings.WarningMessage] = []
    quiet = True
    status = EXIT_USAGE
    try:
        with handle_signals(), warnings.catch_warnings(record=True) as caught:
            status, quiet = _run(argv)
    except Interrupted as interrupt:
        _error_line(f"interrupted by {interrupt.name}")
        return interrupt.exit_status
    except KeyboardInterrupt:  # raised by something else than our handler
        _error_line("interrupted")
        return 130
    except BrokenPipeError:
        _silence_stdout()
        return EXIT_BROKEN_PIPE
    if status in (0, 1) and not quiet:
        _show_warnings(caught)
    return status


EXIT_BROKEN_PIPE = 141  # 128 + SIGPIPE, what a shell reports for a tool cut off by `head`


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
