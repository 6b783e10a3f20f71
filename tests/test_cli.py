"""The quadanalysis command: outputs, strict JSON, and one-line errors with exit status 2."""

from __future__ import annotations

import csv
import json
import re
import subprocess
import sys

import numpy as np
import pytest

from quadanalysis.cli import main

METRIC_KEYS = {
    "rise_time",
    "settling_time",
    "overshoot_pct",
    "iae",
    "ise",
    "itae",
    "rmse",
    "max_abs_error",
    "lag",
    "peak_thrust",
    "control_total_variation",
}


def _strict(text: str):
    def refuse(token):
        raise ValueError(f"non-strict JSON token {token}")

    return json.loads(text, parse_constant=refuse)


def run(capsys, *argv: str) -> tuple[int, str, str]:
    status = main(list(argv))
    captured = capsys.readouterr()
    return status, captured.out, captured.err


@pytest.mark.parametrize("controller", ["pid", "mpc", "smc"])
def test_simulate_json_is_strict_and_complete(capsys, controller: str) -> None:
    status, out, _ = run(
        capsys, "simulate", "--controller", controller, "--scenario", "step", "--json"
    )
    assert status == 0
    payload = _strict(out)
    assert payload["controller"] == controller
    assert payload["scenario"] == "step"
    assert payload["diverged"] is False
    assert METRIC_KEYS <= set(payload["metrics"])
    assert payload["metrics"]["lag"] is None  # a step has no lag: null, not NaN


def test_simulate_csv_columns(capsys, tmp_path) -> None:
    path = tmp_path / "smc.csv"
    status, _, _ = run(
        capsys, "simulate", "--controller", "smc", "--scenario", "trapezoid", "--csv", str(path)
    )
    assert status == 0
    with open(path, newline="") as handle:
        rows = list(csv.reader(handle))
    header = rows[0]
    for column in ("t", "z", "z_dot", "altitude", "z_ref", "U1", "s"):
        assert column in header
    data = np.array(rows[1:], dtype=float)
    assert data.shape[0] == 30001
    np.testing.assert_allclose(data[:, header.index("altitude")], -data[:, header.index("z")])


def test_mpc_csv_has_solver_status(capsys, tmp_path) -> None:
    path = tmp_path / "mpc.csv"
    assert main(["simulate", "--controller", "mpc", "--csv", str(path), "--saturate"]) == 0
    header = path.read_text().splitlines()[0].split(",")
    assert "solver_status" in header


def test_open_loop_free_fall(capsys) -> None:
    status, out, _ = run(
        capsys,
        "simulate",
        "--controller",
        "open-loop",
        "--thrust",
        "0",
        "--duration",
        "2",
        "--json",
    )
    assert status == 0
    payload = _strict(out)
    assert payload["metrics"]["final_z"] == pytest.approx(0.5 * 9.81 * 4.0, rel=1e-9)


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["simulate", "--controller", "dmc"], "--controller"),
        (["simulate", "--controller", "pid", "--scenario", "loop"], "--scenario"),
        (["simulate", "--controller", "open-loop"], "--thrust"),
        (["simulate", "--controller", "pid", "--duration", "-1"], "--duration"),
        (["simulate", "--controller", "pid", "--config", "/no/such/file.toml"], "config file"),
        (["report", "--format", "docx"], "--format"),
    ],
)
def test_bad_flags_are_one_line_errors(capsys, argv, needle) -> None:
    status, out, err = run(capsys, *argv)
    assert status == 2
    assert out == ""
    assert len(err.strip().splitlines()) == 1
    assert needle in err
    assert "Traceback" not in err


@pytest.mark.parametrize(
    ("toml", "needle"),
    [
        ("[vehicle]\nmass = 1.0\n", "[vehicle] mass"),
        ("[vehicle]\nm = -1.0\n", "m=-1.0"),
        ("[pid]\nKp = -3.0\n", "Kp=-3.0"),
        ("[mpc]\nNc = 0\n", "Nc=0"),
        ("[mpc]\nNc = 90\n", "Nc=90"),
        ("[mpc]\ndt = 0.0\n", "dt=0.0"),
        ("[mpc]\nr_w = -0.1\n", "r_w=-0.1"),
        ('[smc]\nswitching = "tanh"\nboundary_layer = 0.0\n', "boundary_layer=0.0"),
        ("[gains]\nKp = 1\n", "gains"),
        ('[simulation]\nplant_step = "fast"\n', "plant_step"),
    ],
)
def test_bad_config_is_a_one_line_error_and_writes_nothing(capsys, tmp_path, toml, needle):
    config = tmp_path / "bad.toml"
    config.write_text(toml)
    target = tmp_path / "out.csv"
    status, out, err = run(
        capsys, "simulate", "--controller", "pid", "--config", str(config), "--csv", str(target)
    )
    assert status == 2
    assert needle in err
    assert len(err.strip().splitlines()) == 1
    assert not target.exists()


def test_failed_run_keeps_a_previous_csv(capsys, tmp_path) -> None:
    target = tmp_path / "out.csv"
    target.write_text("previous\n")
    config = tmp_path / "bad.toml"
    config.write_text("[pid]\nKd = -1\n")
    assert (
        main(["simulate", "--controller", "pid", "--config", str(config), "--csv", str(target)])
        == 2
    )
    assert target.read_text() == "previous\n"
    assert main(["simulate", "--controller", "pid", "--csv", str(tmp_path)]) == 2


def test_config_override_changes_the_run(capsys, tmp_path) -> None:
    config = tmp_path / "heavy.toml"
    config.write_text('[vehicle]\npreset = "os4-ii"\nm = 1.0\n[pid]\nKp = 12.0\n')
    status, out, _ = run(
        capsys, "simulate", "--controller", "pid", "--config", str(config), "--json"
    )
    payload = _strict(out)
    assert status == 0
    assert payload["vehicle"]["m"] == 1.0
    assert payload["vehicle"]["l"] == pytest.approx(0.232)
    assert payload["controller_settings"]["Kp"] == 12.0
    # The heavier vehicle needs more hover thrust.
    assert payload["metrics"]["peak_thrust"] > 1.0 * 9.81


def test_diverging_run_is_reported_with_nonzero_status(capsys, tmp_path) -> None:
    config = tmp_path / "unstable.toml"
    config.write_text("[pid]\nKp = 0.1\nKi = 5.0\nKd = 0.1\n")  # Kd Kp < m Ki: unstable
    status, out, _ = run(
        capsys, "simulate", "--controller", "pid", "--config", str(config), "--json"
    )
    payload = _strict(out)
    assert payload["diverged"] is True
    assert payload["divergence_time"] > 0
    assert status == 1


def test_python_dash_m_entry_point() -> None:
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "quadanalysis",
            "simulate",
            "--controller",
            "open-loop",
            "--thrust",
            "6.3765",
            "--duration",
            "1",
            "--json",
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    payload = _strict(done.stdout)
    assert abs(payload["metrics"]["final_z"]) < 1e-9  # m g = 0.65 · 9.81 = 6.3765: hover


def test_report_exit_statuses(capsys, tmp_path, monkeypatch) -> None:
    """The CLI maps the report's outcomes: bad --out → 2; PDF backend missing → 1 with the
    install advice; failed sections → 1 naming them; success → 0."""
    from quadanalysis import report

    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    assert main(["report", "--out", str(blocker), "--quiet"]) == 2
    assert "a-file" in capsys.readouterr().err

    def no_pdf(config, out_dir, formats, progress):
        raise report.PDFBackendError("weasyprint cannot load Pango: apt-get install libpango")

    monkeypatch.setattr(report, "build_report", no_pdf)
    assert main(["report", "--out", str(tmp_path / "r"), "--quiet"]) == 1
    assert "apt-get install libpango" in capsys.readouterr().err

    def partial(config, out_dir, formats, progress):
        return {"out_dir": out_dir, "files": [], "failed_sections": ["stability"],
                "failed_figures": []}  # fmt: skip

    monkeypatch.setattr(report, "build_report", partial)
    assert main(["report", "--out", str(tmp_path / "r"), "--quiet"]) == 1
    assert "FAILED parts: stability" in capsys.readouterr().err

    def fine(config, out_dir, formats, progress):
        assert formats == ("html",)
        return {"out_dir": out_dir, "files": [], "failed_sections": [], "failed_figures": []}

    monkeypatch.setattr(report, "build_report", fine)
    assert main(["report", "--out", str(tmp_path / "r"), "--format", "html", "--quiet"]) == 0


def test_stability_json_is_the_summary_and_the_table_shows_it(capsys) -> None:
    from quadanalysis.report import format_number
    from quadanalysis.stability import stability_summary

    status, out, _ = run(capsys, "stability", "--json")
    assert status == 0
    payload = _strict(out)
    for key in (
        "phase_margin_deg", "gain_crossover_rad_s", "phase_crossover_rad_s",
        "gain_margin_upper_db", "gain_margin_lower_db", "disk_margin", "sensitivity_peak",
        "closed_loop_poles", "stable_gain_range",
    ):  # fmt: skip
        assert key in payload["pid"]
    assert payload["pid"]["gain_margin_upper_db"] is None
    assert payload["pid"]["gain_margin_upper_reason"]
    direct = json.loads(json.dumps(stability_summary(None), allow_nan=False))
    assert payload == direct  # one computation: the CLI adds nothing and loses nothing
    status, table, _ = run(capsys, "stability")
    assert status == 0
    pm = payload["pid"]["phase_margin_deg"]
    assert f"{pm:.4g}"[:4] in table or format_number(pm)[:4] in table


def test_robustness_command(capsys, tmp_path) -> None:
    config = tmp_path / "quick.toml"
    config.write_text("[robustness]\nsweep_points = 2\ncoupled_tilts_deg = [10.0]\n")
    status, out, _ = run(capsys, "robustness", "--config", str(config), "--samples", "4",
                         "--json")  # fmt: skip
    assert status == 0
    payload = _strict(out)
    assert payload["samples"] == 4
    for controller in ("pid", "mpc", "smc"):
        assert 0.0 <= payload["summary"][controller]["success_rate"] <= 1.0
    assert isinstance(payload["verdict"]["smc_most_robust"], bool)
    bad = tmp_path / "bad.toml"
    bad.write_text("[robustness]\nsamples = -3\n")
    status, out, err = run(capsys, "robustness", "--config", str(bad))
    assert status == 2 and "samples" in err and len(err.strip().splitlines()) == 1
    status, _, err = run(capsys, "robustness", "--samples", "0")
    assert status == 2 and "--samples" in err


def test_progress_is_quiet_off_a_terminal(capsys, monkeypatch) -> None:
    from quadanalysis import cli

    monkeypatch.setattr(sys.stderr, "isatty", lambda: False, raising=False)
    assert cli._progress(quiet=False) is None
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    assert cli._progress(quiet=True) is None
    reporter = cli._progress(quiet=False)
    reporter("simulate pid on step")
    assert "simulate pid on step" in capsys.readouterr().err


def test_bad_robustness_key_fails_every_command_before_any_work(capsys, tmp_path) -> None:
    config = tmp_path / "bad.toml"
    config.write_text("[robustness]\nsamplez = 10\n")
    out = tmp_path / "report"
    status, _, err = run(capsys, "report", "--config", str(config), "--out", str(out))
    assert status == 2 and "samplez" in err
    assert not out.exists()


def test_progress_bars_redraw_in_place(capsys, monkeypatch) -> None:
    from quadanalysis import cli

    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    reporter = cli._progress(quiet=False)
    reporter("campaign pid: [------]   0 %")
    reporter("campaign pid: [###---]  50 %")
    reporter("campaign pid: [######] 100 %")
    reporter("coupled")
    err = capsys.readouterr().err
    assert err.count("\r") == 3
    # each stage line carries the time since the command started
    assert re.search(r"100 %\nquadanalysis: \[ *\d+\.\d s\] coupled \.\.\.\n$", err), err


# --------------------------------------------------------------------------- one validation
BAD_CONFIGS = {
    "plant step not dividing the PID/SMC sample time": (
        "[simulation]\nplant_step = 0.0007\n",
        "[simulation] plant_step=0.0007",
    ),
    "zero MPC move weight": ("[mpc]\nr_w = 0\n", "[mpc] r_w=0"),
    "zero SMC switching gain": ("[smc]\nKa = 0\nKb = 0\n", "[smc] Ka=0"),
    "robustness sample time off the plant step": (
        "[robustness]\nsample_time = 0.0015\n",
        "[robustness] sample_time=0.0015",
    ),
    "unknown robustness key": ("[robustness]\nruns = 3\n", "[robustness] runs"),
    "non-boolean report switch": ('[report]\nrobustness = "yes"\n', "[report] robustness"),
    "negative mass": ("[vehicle]\nm = -1.0\n", "[vehicle] m"),
    "LQR without a thrust weight": ("[lqr]\nr = 0\n", "[lqr] r=0"),
    "LQR sample time off the plant step": ("[lqr]\ndt = 0.0105\n", "[lqr] dt=0.0105"),
    "unknown MPC solver": ('[mpc]\nsolver = "cvx"\n', "[mpc] solver"),
}


@pytest.mark.parametrize("case", sorted(BAD_CONFIGS))
def test_every_command_refuses_a_bad_config_with_the_same_line(capsys, tmp_path, case):
    text, named = BAD_CONFIGS[case]
    config = tmp_path / "bad.toml"
    config.write_text(text)
    out = tmp_path / "out"
    lines = set()
    for argv in (
        ["simulate", "--controller", "pid", "--duration", "1"],
        ["stability"],
        ["robustness", "--samples", "2"],
        ["report", "--out", str(out), "--format", "html", "--quiet"],
    ):
        status, stdout, err = run(capsys, *argv, "--config", str(config))
        assert status == 2, (argv, err)
        assert stdout == "" and len(err.splitlines()) == 1, (argv, err)
        lines.add(err)
    assert len(lines) == 1, lines
    assert named in lines.pop()
    assert not out.exists()


@pytest.mark.parametrize("duration", ["5", "10", "20.5", "33"])
def test_mpc_constraints_do_not_depend_on_the_duration(capsys, duration):
    status, out, _ = run(capsys, "simulate", "--controller", "mpc", "--json")
    assert status == 0
    default = _strict(out)["controller_settings"]["constraints"]
    status, out, _ = run(
        capsys, "simulate", "--controller", "mpc", "--duration", duration, "--json"
    )
    assert status == 0
    assert _strict(out)["controller_settings"]["constraints"] == default
    assert default["thrust"] is None  # the paper's figures run without thrust limits
    status, out, _ = run(capsys, "simulate", "--controller", "mpc", "--saturate", "--json")
    assert _strict(out)["controller_settings"]["constraints"]["thrust"] is not None


@pytest.mark.parametrize("duration", ["5", "10", "20.5"])
def test_mpc_paper_sample_time_runs_for_any_duration(capsys, tmp_path, duration):
    config = tmp_path / "paper.toml"
    config.write_text('[mpc]\ndt = "paper"\n')
    status, out, err = run(
        capsys, "simulate", "--controller", "mpc", "--duration", duration,
        "--config", str(config), "--json",
    )  # fmt: skip
    assert status == 0, err
    payload = _strict(out)
    assert payload["controller_settings"]["dt_mode"] == "paper"
    dt = payload["controller_settings"]["sample_time"]
    assert abs(dt - 0.04826) < 1e-4


def test_lqr_simulates_with_the_contract_keys(capsys):
    status, out, _ = run(capsys, "simulate", "--controller", "lqr", "--scenario", "step", "--json")
    assert status == 0
    payload = _strict(out)
    assert payload["controller"] == "lqr" and payload["scenario"] == "step"
    assert METRIC_KEYS <= set(payload["metrics"])
    assert 0.0 < payload["metrics"]["settling_time"] < 20.0
    assert payload["controller_settings"]["sample_time"] == 0.01


def test_thrust_flag_is_refused_for_a_controller(capsys):
    status, out, err = run(capsys, "simulate", "--controller", "pid", "--thrust", "5")
    assert status == 2 and out == ""
    assert "--thrust" in err and "open-loop" in err and len(err.splitlines()) == 1


# ------------------------------------------------------------------ help, version, listings
HELP_COMMANDS = ("simulate", "report", "stability", "robustness", "list")


def _help_text(capsys, *argv: str) -> str:
    with pytest.raises(SystemExit) as stop:
        main([*argv, "--help"])
    assert stop.value.code == 0
    return capsys.readouterr().out


def _sub_parsers():
    import argparse

    from quadanalysis.cli import build_parser

    parser = build_parser()
    (commands,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return commands.choices


def _options(command: str):
    return [a for a in _sub_parsers()[command]._actions if a.option_strings and a.dest != "help"]


@pytest.mark.parametrize("command", HELP_COMMANDS)
def test_every_option_states_its_default_and_numbers_their_unit(capsys, command) -> None:
    """The help text of each option (as printed) says what its default is, or that it is
    required; an option taking a number says its unit and what is allowed."""
    from quadanalysis.cli import _Check

    text = _help_text(capsys, command)
    blocks = re.split(r"\n(?=  -)", text.split("\n\nexamples:")[0])
    for action in _options(command):
        flag = action.option_strings[0]
        (block,) = [b for b in blocks if re.match(rf"\s+{flag}\b", b)]
        block = " ".join(block.split())
        assert re.search(r"Default: |Required", block), (flag, block)
        if isinstance(action.type, _Check):
            assert re.search(r"Unit: \S+", block), (flag, block)
            assert f"Allowed: {action.type.allowed}." in block, (flag, block)
        for choice in action.choices or ():
            assert choice in block, (flag, choice)


@pytest.mark.parametrize("command", HELP_COMMANDS)
def test_help_ends_with_examples_that_parse_and_pass_the_flag_checks(capsys, command) -> None:
    import shlex

    from quadanalysis.cli import EXAMPLES, _check_simulate_flags, build_parser

    text = _help_text(capsys, command)
    examples = text.split("examples:\n")[1].strip().splitlines()
    assert [line.strip() for line in examples] == list(EXAMPLES[command])
    for line in EXAMPLES[command]:
        argv = shlex.split(line)
        assert argv[0] == "quadanalysis"
        args = build_parser().parse_args(argv[1:])
        assert args.command == command
        if command == "simulate":
            _check_simulate_flags(args)


def test_help_as_the_acceptance_reader_sees_it(capsys) -> None:
    """Each option with a value (``--opt VALUE``) has "default" or "required" in its block,
    read the way a reader of the raw help would (blocks start at an indented dash)."""
    for command in ("simulate", "report", "stability", "robustness"):
        text = _help_text(capsys, command)
        for block in re.split(r"\n(?=\s+-)", text):
            match = re.match(r"\s+(?:-\w, )?(--[a-z-]+)(\s+[A-Z_{][^\s]*)?", block)
            if not match or match.group(1) == "--help" or not match.group(2):
                continue
            assert re.search(r"default|required", block, flags=re.I), (command, block)


def test_help_and_validation_share_their_source(capsys) -> None:
    """--samples: allowed values, unit and default come from [robustness] samples, and the flag
    is checked by the config's own rule; --saturate's default is [simulation] saturate's."""
    from dataclasses import fields

    from quadanalysis.settings import SimulationSettings
    from quadanalysis.settings.robustness import RobustnessSettings

    (samples,) = [f for f in fields(RobustnessSettings) if f.name == "samples"]
    text = " ".join(_help_text(capsys, "robustness").split())
    assert f"Allowed: {samples.metadata['allowed']}." in text
    assert f"Unit: {samples.metadata['unit']}." in text
    assert f"({samples.default})" in text
    for bad in ("0", "1.5", "-2", "many"):
        status, _, err = run(capsys, "robustness", "--samples", bad)
        assert status == 2 and f"must be {samples.metadata['allowed']}" in err, err
    (saturate,) = [f for f in fields(SimulationSettings) if f.name == "saturate"]
    text = " ".join(_help_text(capsys, "simulate").split())
    assert f"[simulation] saturate of the config ({str(saturate.default).lower()})" in text
    assert saturate.metadata["help"] in text


def test_version(capsys) -> None:
    from importlib import metadata

    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out.strip() == f"quadanalysis {metadata.version('quadanalysis')}"
    done = subprocess.run(
        [sys.executable, "-m", "quadanalysis", "--version"], capture_output=True, text=True
    )
    assert done.returncode == 0 and re.fullmatch(r"quadanalysis \d+\.\d+\S*\n", done.stdout)


@pytest.mark.parametrize(
    ("what", "needles"),
    [
        ("controllers", ["pid", "mpc", "smc", "lqr", "open-loop", "beyond the paper"]),
        ("presets", ["os4", "os4-ii", "luukkonen-2011", "Aalto University 2011"]),
        ("scenarios", ["step", "trapezoid", "sine", "open-loop", "20 s", "30 s"]),
        ("config", ["[vehicle]", "[robustness]", "plant_step", "samples", "Kp"]),
    ],
)
def test_list(capsys, what, needles) -> None:
    status, out, err = run(capsys, "list", what)
    assert status == 0 and err == ""
    for needle in needles:
        assert needle in out, needle


def test_list_refuses_an_unknown_listing(capsys) -> None:
    status, out, err = run(capsys, "list", "gains")
    assert status == 2 and out == "" and "gains" in err and "controllers" in err


# ------------------------------------------------------------------------ no silent flags
@pytest.mark.parametrize(
    ("argv", "needles"),
    [
        (["simulate", "--controller", "lqr", "--thrust", "6"], ["--thrust=6", "open-loop only"]),
        (["simulate", "--controller", "mpc", "--scenario", "open-loop"], ["--scenario=open-loop"]),
        (
            ["simulate", "--controller", "open-loop", "--thrust", "1", "--scenario", "sine"],
            ["--scenario=sine", "needs a controller"],
        ),
        (
            ["simulate", "--controller", "pid", "--duration", "5", "--duration", "6"],
            ["given twice"],
        ),
        (["simulate", "--controller", "pid", "--controller", "smc"], ["--controller", "twice"]),
        (["report", "--out", "a", "--out", "b"], ["--out", "given twice"]),
        (["simulate", "--controller", "pid", "--dur", "5"], ["--dur"]),  # no abbreviations
        (["robustness", "--sample", "5"], ["--sample"]),
        (["stability", "--samples", "5"], ["--samples"]),  # a flag of another command
        (["report", "--json"], ["--json"]),
    ],
)
def test_a_flag_that_does_not_apply_is_refused(capsys, argv, needles) -> None:
    status, out, err = run(capsys, *argv)
    assert status == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    for needle in needles:
        assert needle in err, (needle, err)


def test_a_repeated_flag_with_the_same_value_is_accepted(capsys) -> None:
    status, out, _ = run(
        capsys, "simulate", "--controller", "open-loop", "--controller", "open-loop",
        "--thrust", "0", "--duration", "1", "--json",
    )  # fmt: skip
    assert status == 0 and _strict(out)["controller"] == "open-loop"


def test_a_config_key_that_open_loop_does_not_use_is_warned_about(capsys, tmp_path) -> None:
    config = tmp_path / "bound.toml"
    config.write_text("[simulation]\ndivergence_bound = 5.0\n")
    status, out, err = run(
        capsys, "simulate", "--controller", "open-loop", "--thrust", "0", "--duration", "2",
        "--config", str(config), "--json",
    )  # fmt: skip
    assert status == 0 and _strict(out)["diverged"] is False  # it fell 19.6 m > 5 m all the same
    assert err.startswith("quadanalysis: warning: [simulation] divergence_bound")
    assert len(err.splitlines()) == 1
    status, _, err = run(
        capsys, "simulate", "--controller", "pid", "--duration", "1", "--config", str(config)
    )
    assert status == 0 and err == ""  # it applies to a controller: no warning


def test_human_simulate_output_has_a_unit_on_every_value(capsys) -> None:
    from quadanalysis.cli_format import METRIC_INFO

    status, out, _ = run(capsys, "simulate", "--controller", "smc", "--duration", "3")
    assert status == 0
    lines = out.splitlines()
    assert lines[0] == "smc on step: ok"
    rows = [line.split() for line in lines[4:]]
    for row in rows:
        key, value = row[0], row[1]
        unit = METRIC_INFO[key][0]
        if value != "n/a":
            assert " ".join(row[2 : 2 + len(unit.split())]) == unit, row


def test_the_readme_shows_every_option_and_listing() -> None:
    from pathlib import Path

    readme = (Path(__file__).resolve().parent.parent / "README.md").read_text(encoding="utf-8")
    section = readme.split("## Command line\n")[1].split("\n## ")[0]
    for command in ("simulate", "report", "stability", "robustness"):
        usage = [line for line in section.splitlines() if f"quadanalysis {command}" in line]
        assert usage, command
        for action in _options(command):
            assert action.option_strings[0] in section, (command, action.option_strings[0])
    for needle in ("--version", "list {controllers,presets,scenarios,config}", "make docs"):
        assert needle in section, needle
    robustness = [line for line in section.splitlines() if "quadanalysis robustness" in line]
    assert "--quiet" in robustness[0]


_BLAS_PROBE = (
    "import os, sys, threading\n"
    "from quadanalysis.cli import main\n"
    "status = main(['list', 'presets'])\n"
    "import numpy\n"
    "numpy.dot(numpy.ones((64, 64)), numpy.ones((64, 64)))  # the BLAS loaded and used\n"
    "# the command's signal watcher, which its end waits for only 1 s, may still be leaving\n"
    "# on a loaded machine: the count is of the threads that are not Python's\n"
    "for thread in threading.enumerate():\n"
    "    if thread is not threading.main_thread():\n"
    "        thread.join(30)\n"
    "tasks = len(os.listdir('/proc/self/task')) if os.path.isdir('/proc/self/task') else -1\n"
    "print(os.environ.get('OPENBLAS_NUM_THREADS'), tasks, file=sys.stderr)\n"
)


def _blas_probe(env_value: str | None) -> tuple[str, int]:
    import os

    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    if env_value is not None:
        env["OPENBLAS_NUM_THREADS"] = env_value
    done = subprocess.run([sys.executable, "-c", _BLAS_PROBE], capture_output=True, text=True,
                          env=env)  # fmt: skip
    assert done.returncode == 0, done.stderr
    value, tasks = done.stderr.strip().splitlines()[-1].split()
    return value, int(tasks)


def test_the_commands_run_their_blas_on_one_thread_unless_told_otherwise() -> None:
    value, tasks = _blas_probe(None)
    assert value == "1"
    if tasks >= 0:  # Linux: OpenBLAS started no thread of its own
        assert tasks == 1
    value, tasks = _blas_probe("2")  # the user's own setting is kept
    assert value == "2"
    if tasks >= 0:
        assert tasks >= 2


def test_a_process_with_numpy_loaded_keeps_its_blas_threads(monkeypatch, capsys) -> None:
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    assert main(["list", "presets"]) == 0
    import os

    # numpy was loaded here before: setting the variable now would change nothing but the
    # environment of the processes started later
    assert "OPENBLAS_NUM_THREADS" not in os.environ


def test_after_an_interrupt_the_heap_is_left_out_of_the_exit_collection(monkeypatch, capsys):
    """The objects alive when a signal ended the command are frozen: the interpreter's last
    collection does not call their finalizers (tied to ended workers, they could block)."""
    import gc
    import signal

    import quadanalysis.cli as cli
    from quadanalysis.interrupts import Interrupted

    def interrupted(argv):
        raise Interrupted(signal.SIGTERM)

    monkeypatch.setattr(cli, "_run", interrupted)
    gc.unfreeze()
    try:
        assert main(["list", "presets"]) == 143
        assert gc.get_freeze_count() > 0
    finally:
        gc.unfreeze()
    assert capsys.readouterr().err.splitlines() == ["quadanalysis: interrupted by SIGTERM"]
    # a command that ends as usual leaves the collector as it was
    monkeypatch.undo()
    assert main(["list", "presets"]) == 0
    assert gc.get_freeze_count() == 0


def test_the_program_exits_with_mains_status_its_heap_left_out_of_the_exit_collection(
    monkeypatch,
):
    """``run`` (the console script and ``python -m quadanalysis``) ends the process with the
    status of ``main``, the heap frozen: the interpreter's last collection, about 1.2 s after
    a report, is left to the operating system."""
    import gc

    import quadanalysis.cli as cli

    monkeypatch.setattr(cli, "main", lambda: 3)
    gc.unfreeze()
    try:
        with pytest.raises(SystemExit) as ended:
            cli.run()
        assert ended.value.code == 3
        assert gc.get_freeze_count() > 0
    finally:
        gc.unfreeze()


def test_the_console_script_and_python_m_run_the_program():
    import tomllib
    from pathlib import Path

    project = tomllib.loads((Path(__file__).parent.parent / "pyproject.toml").read_text())
    assert project["project"]["scripts"]["quadanalysis"] == "quadanalysis.cli:run"
    # the interpreter's exit, seen from an exit handler registered before the command runs
    code = (
        "import atexit, gc, runpy\n"
        "atexit.register(lambda: print('frozen at exit:', gc.get_freeze_count() > 0))\n"
        "runpy.run_module('quadanalysis', run_name='__main__')\n"
    )
    done = subprocess.run([sys.executable, "-c", code, "list", "presets"], capture_output=True,
                          text=True, timeout=120, check=False)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[0].startswith("preset")
    assert done.stdout.splitlines()[-1] == "frozen at exit: True"
    assert done.stderr == ""


def test_the_program_reports_a_pipe_closed_at_its_last_flush(monkeypatch):
    import gc

    import quadanalysis.cli as cli

    class ClosedPipe:
        def flush(self):
            raise BrokenPipeError

        def fileno(self):
            raise ValueError  # no descriptor to point at /dev/null

    monkeypatch.setattr(cli, "main", lambda: 0)
    monkeypatch.setattr(cli.sys, "stdout", ClosedPipe())
    try:
        with pytest.raises(SystemExit) as ended:
            cli.run()
    finally:
        gc.unfreeze()
    assert ended.value.code == cli.EXIT_BROKEN_PIPE


_INTERRUPTED_WITH_A_SUSPENDED_GENERATOR = """
import signal
import quadanalysis.cli as cli
from quadanalysis.interrupts import Interrupted

def parse():
    try:
        yield 1
        yield 2
    finally:
        raise RuntimeError("closed half-way")

def interrupted(argv):
    work = parse()
    next(work)  # suspended, alive in this frame when the interrupt comes
    raise Interrupted(signal.SIGTERM)

cli._run = interrupted
cli.run()
"""


def test_a_finalizer_of_the_interrupted_work_prints_nothing_after_the_line(tmp_path):
    # The interrupt's frames are released as the interpreter exits; a generator they held,
    # closed then, raised in its clean-up and printed a traceback after the command's line.
    from script_runs import run_script

    done = run_script(tmp_path, _INTERRUPTED_WITH_A_SUSPENDED_GENERATOR, timeout=60)
    assert done.returncode == 143
    assert done.stderr == "quadanalysis: interrupted by SIGTERM\n"
