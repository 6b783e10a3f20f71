"""The ``quadanalysis`` command.

Sub-commands: ``simulate``, ``report``, ``stability``, ``robustness``. Bad input (a flag, a
config key or value, a controller parameter) gives one line on stderr naming the field, the
value and what is allowed, and exit status 2, with nothing written.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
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


def _command_simulate(args: argparse.Namespace) -> int:
    from quadanalysis.run_metrics import result_metrics
    from quadanalysis.runs import Runner
    from quadanalysis.scenarios import get_scenario
    from quadanalysis.simulate import dumps_strict

    settings = _load(args.config)
    if args.csv:
        _check_output_file("--csv", args.csv)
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
        "controller_settings": result.controller_settings,
        "vehicle": settings.vehicle.to_dict(),
        "config_hash": settings.hash,
    }
    text = dumps_strict(payload)
    if args.csv:
        result.to_csv(args.csv)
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
    """Refuse an output path that cannot be written, before any work is done."""
    from pathlib import Path

    target = Path(path)
    if target.is_dir():
        raise UsageError(f"{flag}={path!r} is a directory; give a file path")
    parent = target.parent if str(target.parent) else Path(".")
    if parent.exists() and not parent.is_dir():
        raise UsageError(f"{flag}={path!r}: {str(parent)!r} is not a directory")


def _command_report(args: argparse.Namespace) -> int:
    from quadanalysis.report import ReportError, build_report

    config = _load(args.config)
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
    from quadanalysis.cli_format import format_stability_table
    from quadanalysis.simulate import dumps_strict
    from quadanalysis.stability import stability_summary

    summary = stability_summary(_load(args.config))
    print(dumps_strict(summary) if args.json else format_stability_table(summary))
    return 0


def _command_robustness(args: argparse.Namespace) -> int:
    from quadanalysis import robustness
    from quadanalysis.simulate import dumps_strict

    config = _load(args.config)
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
    """Entry point; returns the exit status."""
    from quadanalysis.config import ConfigError
    from quadanalysis.controllers.base import ControllerConfigError
    from quadanalysis.simulate import SimulationError

    try:
        args = build_parser().parse_args(argv)
        return _COMMANDS[args.command](args)
    except (UsageError, ConfigError, ControllerConfigError, SimulationError) as error:
        print(f"quadanalysis: error: {_one_line(error)}", file=sys.stderr)
        return EXIT_USAGE
    except ValueError as error:
        # Validation errors of the library (parameters, references, output paths).
        print(f"quadanalysis: error: {_one_line(error)}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("quadanalysis: interrupted", file=sys.stderr)
        return 130


def _one_line(error: BaseException) -> str:
    return " ".join(str(error).split())


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
