"""Provenance of a study: package versions, git revision, build date, config hash."""

from __future__ import annotations

import datetime as _dt
import importlib.metadata
import os
import platform
import subprocess
from pathlib import Path
from typing import Any

from quadanalysis.settings import Settings

__all__ = ["PACKAGES", "ProvenanceError", "provenance", "source_date_epoch"]

PACKAGES: tuple[str, ...] = (
    "control", "numpy", "scipy", "osqp", "matplotlib", "jinja2", "weasyprint",
)  # fmt: skip


class ProvenanceError(ValueError):
    """An environment variable the build reads is invalid (the message names it)."""


def _package_versions() -> dict[str, str]:
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def _git(*args: str) -> str | None:
    root = Path(__file__).resolve().parent.parent
    try:
        done = subprocess.run(
            ["git", *args], cwd=root, capture_output=True, text=True, timeout=10, check=False
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def source_date_epoch() -> int:
    """``SOURCE_DATE_EPOCH`` if set, else the commit time of HEAD, else 0 (s since 1970)."""
    text = os.environ.get("SOURCE_DATE_EPOCH", "").strip()
    if text:
        try:
            return int(text)
        except ValueError:
            raise ProvenanceError(
                f"SOURCE_DATE_EPOCH={text!r} is invalid: must be an integer (seconds since 1970)"
            ) from None
    committed = _git("log", "-1", "--format=%ct")
    return int(committed) if committed and committed.isdigit() else 0


def provenance(settings: Settings) -> dict[str, Any]:
    """What produced a study: versions, revision, build date, the config and its hash."""
    from quadanalysis import __version__

    epoch = source_date_epoch()
    date = _dt.datetime.fromtimestamp(epoch, tz=_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    revision = _git("rev-parse", "HEAD") or "unknown"
    status = _git("status", "--porcelain", "--untracked-files=no")
    return {
        "quadanalysis_version": __version__,
        "packages": _package_versions(),
        "python": platform.python_version(),
        "git_revision": revision,
        "git_dirty": None if status is None else bool(status),
        "source_date_epoch": epoch,
        "build_date": date,
        "config_hash": settings.hash,
        "config_path": settings.path,
        "config_text": settings.source,
        "vehicle_preset": settings.vehicle_preset,
    }
