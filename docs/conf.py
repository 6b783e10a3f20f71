"""Sphinx configuration: the API reference (autodoc + numpydoc), the user guide and the config
reference, which is generated here from the settings dataclasses on every build."""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
sys.path.insert(0, str(DOCS.parent))

import quadanalysis  # noqa: E402

project = "quadanalysis"
author = "quadanalysis contributors"
copyright = "quadanalysis contributors"  # noqa: A001 - the name Sphinx reads
release = quadanalysis.__version__
version = release

extensions = ["sphinx.ext.autodoc", "sphinx.ext.viewcode", "numpydoc"]
exclude_patterns = ["_build"]
html_theme = "alabaster"
html_static_path: list[str] = []
html_title = f"quadanalysis {release}"

autodoc_default_options = {"member-order": "bysource"}
autodoc_typehints = "none"  # the numpydoc sections say the types, with units
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_validation_checks: set[str] = set()


def _generate(app) -> None:
    """Write the pages generated from the code: the config reference and each command's help
    (at a fixed width, so that the page does not depend on the terminal that built it)."""
    from quadanalysis.cli import build_parser
    from quadanalysis.settings.reference import config_reference_rst

    out = DOCS / "_generated"
    out.mkdir(exist_ok=True)
    (out / "config_reference.rst").write_text(config_reference_rst() + "\n", encoding="utf-8")
    previous = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "92"
    try:
        parser = build_parser()
        (out / "help_quadanalysis.txt").write_text(parser.format_help(), encoding="utf-8")
        commands = next(a for a in parser._actions if getattr(a, "choices", None) and
                        isinstance(a.choices, dict))  # fmt: skip
        for name, sub in commands.choices.items():
            (out / f"help_{name}.txt").write_text(sub.format_help(), encoding="utf-8")
    finally:
        if previous is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = previous


_LITERAL = re.compile(r"(``.*?``)")


def _escape_bars(app, what, name, obj, options, lines: list[str]) -> None:
    """Our docstrings write |x| for an absolute value, which reStructuredText would read as a
    substitution: escape each bar outside literals, examples and literal blocks."""
    in_block, block_indent = False, 0
    for i, line in enumerate(lines):
        stripped = line.lstrip()
        indent = len(line) - len(stripped)
        if in_block and stripped and indent <= block_indent:
            in_block = False
        if in_block or stripped.startswith((">>>", "...")) or "|" not in line:
            if line.rstrip().endswith("::"):
                in_block, block_indent = True, indent
            continue
        parts = _LITERAL.split(line)
        lines[i] = "".join(
            part if part.startswith("``") else part.replace("|", "\\|") for part in parts
        )
        if line.rstrip().endswith("::"):
            in_block, block_indent = True, indent


def setup(app) -> None:
    app.connect("builder-inited", _generate)
    # before numpydoc (priority 500) turns the sections into reStructuredText
    app.connect("autodoc-process-docstring", _escape_bars, priority=400)
