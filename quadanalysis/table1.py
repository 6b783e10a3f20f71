"""The paper's Table 1 (controller parameters) and section 4 condition number, read from
``paper_results/table1.toml``.

The file is data typed from the paper, never computed. It sits at the top of the repository
(the package is installed in editable mode by the Makefile); ``QUADANALYSIS_PAPER_RESULTS``
points elsewhere if the package is installed another way.
"""

from __future__ import annotations

import os
import tomllib
from functools import cache
from pathlib import Path
from typing import Any

__all__ = ["paper_results_dir", "load_table1", "table1_defaults"]


#: Points at another ``paper_results/``.
ENV = "QUADANALYSIS_PAPER_RESULTS"
_ENV_BYTES = os.fsencode(ENV)


def paper_results_dir() -> Path:
    """Directory holding the paper's published values (``paper_results/``)."""
    override = os.environ.get(ENV)
    if override:
        return Path(override)
    return _default_dir()


def _overridden() -> bool:
    """Whether ``QUADANALYSIS_PAPER_RESULTS`` is set and not empty.

    Every controller built asks (through :func:`table1_defaults`). ``os.environ.get`` of an
    unset name raises and catches two KeyErrors, which cost, cold, a twentieth of a compiled
    20 s run; on POSIX the mapping's own dict (what ``os.environ`` reads and writes, also
    under ``monkeypatch.setenv``) answers with one lookup.
    """
    data = getattr(os.environ, "_data", None)
    if os.name == "posix" and type(data) is dict:
        return bool(data.get(_ENV_BYTES))
    return bool(os.environ.get(ENV))


def _table1_path() -> str:
    if _overridden():
        return str(paper_results_dir() / "table1.toml")
    return _default_table1()


@cache
def _default_table1() -> str:
    return str(_default_dir() / "table1.toml")


@cache
def _default_dir() -> Path:
    # resolve() walks the path with a system call per component: every controller built
    # reads Table 1, and this was a third of building one
    return Path(__file__).resolve().parent.parent / "paper_results"


@cache
def _load(path: str) -> dict[str, Any]:
    with open(path, "rb") as handle:
        return tomllib.load(handle)


def load_table1() -> dict[str, Any]:
    """The whole of ``table1.toml`` as a dict (a fresh copy each call)."""
    data = _load(_table1_path())
    return {key: dict(value) if isinstance(value, dict) else value for key, value in data.items()}


def table1_defaults(controller: str) -> dict[str, float]:
    """Table 1 parameters of ``controller`` (a section of ``table1.toml``: pid, mpc, smc)."""
    # the parsed file itself (cached), not load_table1's copy of every section: every
    # controller built reads its defaults here
    table = _load(_table1_path())
    if isinstance(controller, str) and controller in table and controller not in _NOT_CONTROLLERS:
        return dict(table[controller])
    sections = [key for key in table if key not in _NOT_CONTROLLERS]
    raise ValueError(
        f"controller={controller!r} has no Table 1 entry (allowed: {', '.join(sections)})"
    )


#: Sections of ``table1.toml`` that are not a controller's parameters.
_NOT_CONTROLLERS = ("paper_name", "stability")
