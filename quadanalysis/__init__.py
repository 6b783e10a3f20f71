"""quadanalysis: reproduce and check a PID/MPC/SMC quadcopter altitude-control study.

Importing the package loads nothing heavy: ``QuadParams`` (numpy) is loaded on first use, so
that the command line starts, and handles signals, within milliseconds; plotting and PDF
libraries are imported by the modules that need them (``figures``, ``report``).
"""

from typing import Any

__version__ = "0.1.0"
__all__ = ["QuadParams", "__version__"]


def __getattr__(name: str) -> Any:
    if name == "QuadParams":
        from quadanalysis.params import QuadParams

        return QuadParams
    raise AttributeError(f"module 'quadanalysis' has no attribute {name!r}")
