"""A Python script run in a fresh interpreter, for what only shows as a process ends (its
exit, its last output)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path


def run_script(directory: Path, source: str, timeout: float) -> subprocess.CompletedProcess:
    """``source`` written to ``directory`` and run with this interpreter and this process's
    import path; its output captured as text."""
    script = directory / "script.py"
    script.write_text(source)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    return subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          env=env, timeout=timeout)  # fmt: skip
