"""Tests of quadanalysis.config: TOML run configuration, strict validation, no writes."""

from __future__ import annotations

import math
import os

import pytest

from quadanalysis.config import SIMULATION_KEYS, Config, ConfigError, load_config, parse_config
from quadanalysis.params import QuadParams


def test_default_config_is_the_paper_setup():
    config = load_config(None)
    assert isinstance(config, Config)
    assert config.vehicle == QuadParams()
    assert config.vehicle_preset == "os4"
    assert config.simulation == SIMULATION_KEYS
    assert config.controller_overrides("pid") == {}
    assert config.source == "" and config.path is None
    assert config.hash == parse_config("").hash and len(config.hash) == 16


def test_preset_and_override_apply():
    config = parse_config('[vehicle]\npreset = "os4-ii"\n')
    assert config.vehicle == QuadParams.preset("os4-ii")
    assert config.vehicle_preset == "os4-ii"
    heavy = parse_config('[vehicle]\npreset = "os4-ii"\nm = 1.0\n')
    assert heavy.vehicle.m == 1.0
    assert heavy.vehicle.l == QuadParams.preset("os4-ii").l  # the rest stays the preset's
    assert heavy.vehicle.U1_max == pytest.approx(2.0 * 1.0 * 9.81)  # default limit follows m
    assert parse_config("[vehicle]\nm = 1.0\n").vehicle == QuadParams(m=1.0)
    assert parse_config("[vehicle]\nm = 1\n").vehicle.m == 1.0  # TOML integers are numbers
    assert heavy.hash != config.hash


def test_controller_and_simulation_sections_apply():
    config = parse_config(
        '[pid]\nKp = 10.0\n[smc]\nswitching = "tanh"\nboundary_layer = 0.05\n'
        "[simulation]\nplant_step = 0.0005\nsaturate = true\ndivergence_bound = inf\n"
    )
    assert config.controller_overrides("pid") == {"Kp": 10.0}
    pid = config.make_controller("pid")
    assert pid.Kp == 10.0 and pid.params == config.vehicle
    smc = config.make_controller("smc")
    assert smc.switching == "tanh" and smc.boundary_layer == 0.05
    assert config.simulation["plant_step"] == 0.0005
    assert config.simulation["saturate"] is True
    assert config.simulation["divergence_bound"] == math.inf


def test_every_section_is_validated_on_load():
    # [robustness] and [report] are checked with the rest, so no command starts on a bad key
    with pytest.raises(ConfigError, match=r"\[robustness\] runs is unknown"):
        parse_config("[robustness]\nruns = 10\n")
    config = parse_config("[robustness]\nsamples = 10\n[report]\nrobustness = false\n")
    assert config.section("robustness") == {"samples": 10}
    assert config.robustness.samples == 10
    assert config.report.robustness is False


@pytest.mark.parametrize(
    ("text", "named"),
    [
        ("[vehicles]\nm = 1.0\n", "vehicles"),
        ("vehicle = 3\n", "vehicle"),
        ("[vehicle]\nmass = 1.0\n", "[vehicle] mass"),
        ("[pid]\nKq = 1.0\n", "[pid] Kq"),
        ("[simulation]\nstep = 0.001\n", "[simulation] step"),
    ],
)
def test_unknown_section_or_key_names_it(text, named):
    with pytest.raises(ConfigError) as info:
        parse_config(text)
    message = str(info.value)
    assert named in message
    assert "\n" not in message


@pytest.mark.parametrize(
    ("text", "named"),
    [
        ('[vehicle]\npreset = "os5"\n', "[vehicle] preset='os5'"),
        ("[vehicle]\npreset = [1]\n", "[vehicle] preset=[1]"),
        ("[vehicle]\nm = -1.0\n", "[vehicle] m=-1.0"),
        ("[vehicle]\nm = 0\n", "[vehicle] m=0.0"),
        ("[vehicle]\nIxx = nan\n", "[vehicle] Ixx=nan"),
        ("[vehicle]\nl = -inf\n", "[vehicle] l=-inf"),
        ('[vehicle]\ng = "9.81"\n', "[vehicle] g='9.81'"),
        ("[vehicle]\nU1_max = 5.0\n", "[vehicle] U1_max=5.0"),
        ("[pid]\nKp = -1.0\n", "[pid] Kp=-1.0"),
        ('[smc]\nswitching = "sign"\n', "[smc] switching='sign'"),
        ("[simulation]\nplant_step = -0.001\n", "[simulation] plant_step=-0.001"),
        ("[simulation]\nplant_step = inf\n", "[simulation] plant_step=inf"),
        ("[simulation]\ndivergence_bound = nan\n", "[simulation] divergence_bound=nan"),
        ('[simulation]\nsaturate = "yes"\n', "[simulation] saturate='yes'"),
        ("[simulation]\nsaturate = 1\n", "[simulation] saturate=1"),
    ],
)
def test_bad_value_names_the_key_and_value(text, named):
    with pytest.raises(ConfigError) as info:
        parse_config(text)
    message = str(info.value)
    assert named in message
    assert "\n" not in message


def test_invalid_toml_and_unreadable_file(tmp_path):
    with pytest.raises(ConfigError, match="TOML"):
        parse_config("[vehicle\n")
    missing = tmp_path / "absent.toml"
    with pytest.raises(ConfigError, match="absent.toml"):
        load_config(missing)
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ConfigError, match="UTF-8"):
        load_config(binary)
    assert issubclass(ConfigError, ValueError)


def _snapshot(root):
    return {
        os.path.join(dirpath, name): os.stat(os.path.join(dirpath, name)).st_mtime_ns
        for dirpath, dirnames, filenames in os.walk(root)
        for name in filenames + dirnames
    }


def test_loading_reads_a_file_and_writes_nothing(tmp_path, monkeypatch):
    path = tmp_path / "run.toml"
    text = '[vehicle]\npreset = "luukkonen-2011"\n[pid]\nKd = 4.0\n'
    path.write_text(text, encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    before = _snapshot(tmp_path)
    config = load_config(path)
    load_config(str(path))
    with pytest.raises(ConfigError):
        parse_config("[vehicle]\nm = -1\n")
    assert _snapshot(tmp_path) == before
    assert config.vehicle == QuadParams.preset("luukkonen-2011")
    assert config.controller_overrides("pid") == {"Kd": 4.0}
    assert config.source == text and config.path == str(path)
    assert path.read_text(encoding="utf-8") == text


def test_report_section_is_validated():
    from quadanalysis.config import ConfigError, parse_config

    assert parse_config("[report]\nrobustness = false\n").section("report") == {"robustness": False}
    with pytest.raises(ConfigError, match=r"\[report\] pages is unknown"):
        parse_config("[report]\npages = 3\n")
    with pytest.raises(ConfigError, match=r"\[report\] robustness='no'"):
        parse_config("[report]\nrobustness = 'no'\n")


@pytest.mark.parametrize("mode", ["paper", "exact"])
def test_kinematics_setting(mode):
    assert parse_config(f'[simulation]\nkinematics = "{mode}"\n').simulation.kinematics == mode
    assert parse_config("").simulation.kinematics == "paper"


@pytest.mark.parametrize("value", ['"small-angle"', "1", "true"])
def test_kinematics_setting_refused(value):
    with pytest.raises(ConfigError, match=r"\[simulation\] kinematics=.* is invalid \(allowed"):
        parse_config(f"[simulation]\nkinematics = {value}\n")


@pytest.mark.parametrize("value", ['"auto"', "true", "false"])
def test_crosscheck_setting(value):
    expected = {"true": True, "false": False}.get(value, "auto")
    assert parse_config(f"[report]\ncrosscheck = {value}\n").report.crosscheck == expected


def test_crosscheck_setting_refused():
    with pytest.raises(ConfigError, match=r"\[report\] crosscheck='yes' is invalid"):
        parse_config('[report]\ncrosscheck = "yes"\n')
