"""Stability evidence the paper's section 4 asserts (DESIGN.md section 7), one job a module:

* :mod:`~quadanalysis.stability.loops` — generic loop mathematics: exact margins of rational
  SISO loops, stabilizing gain ranges, root-locus data;
* :mod:`~quadanalysis.stability.open_loop` — poles of the open-loop linearizations;
* :mod:`~quadanalysis.stability.pid`, :mod:`~quadanalysis.stability.mpc`,
  :mod:`~quadanalysis.stability.smc` — each law's evidence;
* :mod:`~quadanalysis.stability.evidence` — the evidence type and strict-JSON conversion;
* :mod:`~quadanalysis.stability.summary` — every analysis run once, for a study.

Everything here computes; :mod:`quadanalysis.figures.stability_figures` only plots the evidence
(compute separate from plotting, as python-control's ``root_locus_map`` / ``root_locus_plot``).
Text tables for the terminal live with the command line (:mod:`quadanalysis.cli_format`).
"""

from typing import Any

from quadanalysis.stability.evidence import Evidence, StabilityEvidence, to_jsonable
from quadanalysis.stability.loops import (
    DEFAULT_OMEGA,
    LoopMargins,
    RootLocusData,
    loop_margins,
    reason_key,
    root_locus_data,
    stable_gain_intervals,
)
from quadanalysis.stability.mpc import (
    DiscreteLoopStability,
    MPCStability,
    discrete_closed_loop_stability,
    discrete_lyapunov,
    mpc_conditioning_table,
    mpc_evidence,
    mpc_lyapunov_trajectory,
    mpc_stability,
)
from quadanalysis.stability.open_loop import open_loop_stability
from quadanalysis.stability.pid import PIDStability, pid_evidence, pid_loop, pid_stability
from quadanalysis.stability.smc import (
    SMCStability,
    boundary_layer_loop,
    smc_evidence,
    smc_stability,
)
from quadanalysis.stability.summary import (
    StabilityAnalyses,
    stability_analyses,
    stability_evidence,
    stability_summary,
)

__all__ = [
    "DEFAULT_OMEGA",
    "DiscreteLoopStability",
    "Evidence",
    "LoopMargins",
    "MPCStability",
    "PIDStability",
    "RootLocusData",
    "SMCStability",
    "StabilityAnalyses",
    "StabilityEvidence",
    "boundary_layer_loop",
    "discrete_closed_loop_stability",
    "discrete_lyapunov",
    "format_stability_table",
    "loop_margins",
    "mpc_conditioning_table",
    "mpc_evidence",
    "mpc_lyapunov_trajectory",
    "mpc_stability",
    "open_loop_stability",
    "pid_evidence",
    "pid_loop",
    "pid_stability",
    "reason_key",
    "root_locus_data",
    "smc_evidence",
    "smc_stability",
    "stability_analyses",
    "stability_evidence",
    "stable_gain_intervals",
    "stability_summary",
    "to_jsonable",
]


def __getattr__(name: str) -> Any:
    # The text table moved to the command line's formatting module; the old name still works.
    if name == "format_stability_table":
        from quadanalysis.cli_format import format_stability_table

        return format_stability_table
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
