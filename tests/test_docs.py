"""The docs: the config reference lists exactly what the loader accepts, its allowed values are
the loader's rules, and every example in the docstrings and the user guide runs."""

from __future__ import annotations

import doctest
import importlib
import io
import pkgutil
import re
from dataclasses import fields
from pathlib import Path

import pytest

import quadanalysis
from quadanalysis.settings import ConfigError, parse_settings
from quadanalysis.settings.reference import (
    ConfigKey,
    config_keys,
    config_reference_rst,
    config_reference_text,
    config_sections,
)

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"


# ------------------------------------------------------------- reference against the loader
def _allowed_by_loader(toml: str) -> list[str]:
    """The names the loader lists in its "unknown" error for ``toml`` (black box: what
    validation accepts, read from validation itself)."""
    with pytest.raises(ConfigError) as refused:
        parse_settings(toml)
    match = re.search(r"is unknown \(allowed: ([^)]*)\)", str(refused.value))
    assert match, str(refused.value)
    return match.group(1).split(", ")


def test_the_reference_has_the_loaders_sections() -> None:
    accepted = _allowed_by_loader("[no_such_section]\n")
    assert sorted(config_sections()) == sorted(accepted)


@pytest.mark.parametrize("section", config_sections())
def test_the_reference_lists_every_key_the_loader_accepts_and_no_other(section: str) -> None:
    accepted = _allowed_by_loader(f"[{section}]\nno_such_key = 1\n")
    listed = [key.key for key in config_keys(section)]
    assert len(listed) == len(set(listed))
    assert sorted(listed) == sorted(accepted)


def test_every_settings_field_carries_unit_help_and_allowed() -> None:
    from quadanalysis.controllers.registry import REGISTRY
    from quadanalysis.settings import ReportSettings, SimulationSettings
    from quadanalysis.settings.robustness import RobustnessSettings

    classes = [SimulationSettings, ReportSettings, RobustnessSettings]
    classes += [spec.settings_class for spec in REGISTRY.values()]
    for cls in classes:
        for f in fields(cls):
            if f.metadata.get("config", True) is False:
                continue
            assert set(f.metadata) >= {"unit", "help", "allowed"}, (cls.__name__, f.name)
            assert f.metadata["help"] and f.metadata["allowed"], (cls.__name__, f.name)


def test_reference_defaults_are_what_the_loader_gives_for_an_empty_config() -> None:
    settings = parse_settings("")
    for key in config_keys():
        if key.section == "vehicle":
            if key.key == "preset":
                assert settings.vehicle_preset == key.default
            elif key.default is not None:
                assert getattr(settings.vehicle, key.key) == key.default, key
            continue
        holder = {
            "simulation": settings.simulation,
            "report": settings.report,
            "robustness": settings.robustness,
            "limits": settings.limits,
        }.get(key.section) or settings.controllers[key.section]
        assert getattr(holder, key.key) == key.default, key


# ------------------------------------------------------------ allowed text against the rules
def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return value if value in ("inf", "-inf") else f'"{value}"'
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return repr(value)


_RANGE = r"\[low, high\] with low <= high \(or one number\)(?:; both ends (>=?) (\S+))?"
_BOUND = (
    r"(?:a finite number )?(>=?) (\S+?)(, inf allowed)?"
    r"(, a whole multiple of \[simulation\] plant_step)?(; or \"paper\")?"
)


def _probes(key: ConfigKey) -> tuple[list, list]:
    """Values the key's ``allowed`` text admits and values it refuses, at its edges."""
    text = key.allowed
    good: list = [] if key.default is None else [key.default]
    bad: list = []
    defaults = {k.key: k.default for k in config_keys(key.section)}
    if m := re.fullmatch(r"one of (.*)", text):
        good += re.findall(r'"([^"]+)"', m.group(1))
        bad += ["no-such-choice", 1]
    elif text == "true or false":
        good += [True, False]
        bad += ["yes", 1]
    elif m := re.fullmatch(r"true, false or (.*)", text):
        good += [True, False, *re.findall(r'"([^"]+)"', m.group(1))]
        bad += ["yes", 1]
    elif m := re.fullmatch(r"a list of (.*)", text):
        names = re.findall(r'"([^"]+)"', m.group(1))
        good += [names[:1], names]
        bad += [["no-such-effect"], "mass"]
    elif text == "a non-empty list of angles in [0, 80)":
        good += [[0.0, 79.5]]
        bad += [[], [80.0], [-1.0]]
    elif m := re.fullmatch(_RANGE, text):
        good += [0.25, [0.0, 0.5]]
        bad += [[0.5, 0.0], ["a", "b"]]
        if m.group(1):
            edge = float(m.group(2))
            (good if m.group(1) == ">=" else bad).append([edge, edge + 0.5])
            bad.append([edge - 0.5, edge + 0.5])
    elif text == 'an integer >= 1 or "auto"':
        good += [1, 3, "auto"]
        bad += [0, 1.5, "x"]
    elif text == '"local" or tcp://host[:port]':
        good += ["local", "tcp://127.0.0.1:8786", "tcp://localhost"]
        bad += ["http://x", "tcp://h:0", 1]
    elif text == "a directory path":
        good += ["runs/campaign"]
        bad += ["", 1]
    elif text == "a directory holding campaign.json":
        import tempfile

        finished = Path(tempfile.mkdtemp())
        (finished / "campaign.json").write_text("{}")
        good += [str(finished)]
        bad += ["", 1, str(finished / "nowhere")]
    elif m := re.fullmatch(r"an integer >= (\w+)", text):
        edge = int(defaults[m.group(1)]) if m.group(1) in defaults else int(m.group(1))
        good += [edge]
        bad += [edge - 1, edge + 0.5]
    elif m := re.fullmatch(r"in \((\S+), (\S+)\)", text):
        low, high = float(m.group(1)), float(m.group(2))
        good += [(low + high) / 2]
        bad += [low, high]
    elif text == "a finite number":
        good += [-3.5, 0.0]
        bad += ["inf", "x"]
    elif text.startswith("a finite number > 0 that divides each sample time"):
        good += [0.0005]  # divides 1 ms, 10 ms and 50 ms
        bad += [0.0, -0.001, 0.0007, "inf"]
    elif text == "> m g":
        good += [20.0]
        bad += [6.0, "inf"]  # the OS4's m g is 6.3765 N
    elif m := re.fullmatch(_BOUND, text):
        relation, edge = m.group(1), float(m.group(2))
        if m.group(4):  # a sample time: the edge and a value off the 1 ms plant step
            good += [0.002]
            bad += [edge, 0.0015]
        elif relation == ">=":
            good += [edge]
            bad += [edge - 0.5]
        else:
            good += [edge + 0.5]
            bad += [edge, edge - 1.0]
        (good if m.group(3) else bad).append("inf")
        if m.group(5):
            good.append("paper")
        bad.append("x")
    elif text.startswith("a size >= 1 MB"):
        good += ["16 GiB", 2000000000]
        bad += [1000, "16 parsecs", True]
    elif text == "a number of plant steps >= 1000":
        good += [1000000.0, 50000000000.0]
        bad += [999, "x"]
    else:
        pytest.fail(f"[{key.section}] {key.key}: allowed text {text!r} is not in the vocabulary")
    return good, bad


@pytest.mark.parametrize("key", config_keys(), ids=lambda k: f"{k.section}.{k.key}")
def test_the_allowed_text_is_what_the_loader_accepts(key: ConfigKey) -> None:
    good, bad = _probes(key)
    assert good and bad
    for value in good:
        parse_settings(f"[{key.section}]\n{key.key} = {_toml(value)}\n")
    for value in bad:
        with pytest.raises(ConfigError) as refused:
            parse_settings(f"[{key.section}]\n{key.key} = {_toml(value)}\n")
        assert f"[{key.section}] {key.key}" in str(refused.value), (value, str(refused.value))


def test_reference_texts_name_every_key() -> None:
    rst = config_reference_rst()
    text = config_reference_text()
    for section in config_sections():
        assert f"[{section}]\n" + "-" * (len(section) + 2) in rst
        assert f"[{section}]  " in text
    for key in config_keys():
        assert f"``{key.key}``" in rst and f"``{key.default_text}``" in rst
    # no raw "|" (a reStructuredText substitution) and no unescaped "*" (emphasis)
    assert not re.search(r"(?<!\\)[|*]", rst.replace("* - ", "").replace("- ``", ""))


def test_the_docs_page_includes_the_generated_reference() -> None:
    page = (DOCS / "config.rst").read_text(encoding="utf-8")
    assert "_generated/config_reference.rst" in page
    conf = (DOCS / "conf.py").read_text(encoding="utf-8")
    assert "config_reference_rst" in conf


# ------------------------------------------------------------------------------- doctests
def _package_modules() -> list[str]:
    names = ["quadanalysis"]
    for info in pkgutil.walk_packages(quadanalysis.__path__, "quadanalysis."):
        if not info.name.endswith("__main__"):  # importing it runs the command
            names.append(info.name)
    return sorted(names)


MODULES = _package_modules()
FLAGS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


def _run(tests: list[doctest.DocTest]) -> tuple[int, int, str]:
    out = io.StringIO()
    runner = doctest.DocTestRunner(optionflags=FLAGS)
    for test in tests:
        runner.run(test, out=out.write)
    return runner.failures, runner.tries, out.getvalue()


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_run(name: str) -> None:
    module = importlib.import_module(name)
    tests = doctest.DocTestFinder(exclude_empty=True).find(module, name)
    failures, _, report = _run(tests)
    assert failures == 0, report


def test_the_public_modules_have_examples() -> None:
    with_examples = []
    for name in MODULES:
        tests = doctest.DocTestFinder(exclude_empty=True).find(importlib.import_module(name))
        if any(test.examples for test in tests):
            with_examples.append(name)
    for name in (
        "quadanalysis.formatting",
        "quadanalysis.params",
        "quadanalysis.linear",
        "quadanalysis.references",
        "quadanalysis.settings",
        "quadanalysis.settings.reference",
        "quadanalysis.scenarios",
        "quadanalysis.controllers",
        "quadanalysis.cli",
        "quadanalysis.cli_format",
    ):
        assert name in with_examples, name


@pytest.mark.parametrize("page", ["guide.rst", "index.rst"])
def test_guide_examples_run(page: str) -> None:
    path = DOCS / page
    text = path.read_text(encoding="utf-8")
    parser = doctest.DocTestParser()
    test = parser.get_doctest(text, {}, page, str(path), 0)
    failures, tries, report = _run([test])
    assert failures == 0, report
    if page == "guide.rst":
        assert tries >= 10  # the guide is mostly runnable examples


# ------------------------------------------------------------------------------ the pages
API_GROUPS = ("model", "controllers", "simulation", "stability", "robustness", "study",
              "report", "cli")  # fmt: skip


def test_every_module_is_on_exactly_one_api_page() -> None:
    documented: dict[str, str] = {}
    for group in API_GROUPS:
        page = (DOCS / "api" / f"{group}.rst").read_text(encoding="utf-8")
        for name in re.findall(r"^\.\. automodule:: (\S+)$", page, flags=re.M):
            assert name not in documented, (name, documented.get(name), group)
            documented[name] = group
    index = (DOCS / "index.rst").read_text(encoding="utf-8")
    for group in API_GROUPS:
        assert f"api/{group}" in index
    expected = {name for name in MODULES if name != "quadanalysis"}
    assert set(documented) == expected


def test_every_command_has_its_help_on_the_cli_page() -> None:
    from quadanalysis.cli import build_parser

    page = (DOCS / "cli.rst").read_text(encoding="utf-8")
    parser = build_parser()
    (commands,) = [a for a in parser._actions if isinstance(getattr(a, "choices", None), dict)]
    for name in commands.choices:
        assert f"_generated/help_{name}.txt" in page, name


def test_make_docs_installs_the_docs_extra_and_builds_strictly() -> None:
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    extra = " ".join(project["project"]["optional-dependencies"]["docs"])
    assert "sphinx" in extra and "numpydoc" in extra
    makefile = (ROOT / "Makefile").read_text(encoding="utf-8")
    assert re.search(r"^docs: ", makefile, flags=re.M)
    assert ".[test,docs]" in makefile and "sphinx -b html" in makefile and " -W " in makefile
    ignored = (ROOT / ".gitignore").read_text(encoding="utf-8").split()
    assert "docs/_build/" in ignored and "docs/_generated/" in ignored
