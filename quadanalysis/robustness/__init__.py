"""Robustness studies (issue 7): does the SMC of eq. (21) deserve the paper's "most robust"?

One job per module:

* :mod:`~quadanalysis.robustness.settings` — the ``[robustness]`` config section.
* :mod:`~quadanalysis.robustness.plants` — off-nominal plants (mass, thrust factor, forces,
  gusts, motor lag; a 6-DOF plant with a roll-torque pulse).
* :mod:`~quadanalysis.robustness.wrappers` — measurement noise, output delay, multi-rate.
* :mod:`~quadanalysis.robustness.campaign` — seeded Monte-Carlo draws (one stream per draw)
  and batch statistics.
* :mod:`~quadanalysis.robustness.chunks` — a campaign as chunks: pure functions of (settings,
  draw indices) returning per-draw metrics; exact aggregation; the per-effect breakdown.
* :mod:`~quadanalysis.robustness.executors` — this process, local processes, Dask distributed.
* :mod:`~quadanalysis.robustness.checkpoint` — finished chunks in memory or in a checkpoint
  directory (atomic files, resume).
* :mod:`~quadanalysis.robustness.sweeps` — one-parameter sweeps, PID stability bounds.
* :mod:`~quadanalysis.robustness.coupled` — the altitude laws on the 6-DOF model.
* :mod:`~quadanalysis.robustness.summary` — :func:`run_campaign`, :func:`robustness_summary`,
  the verdict and :func:`format_campaign`.
"""

from quadanalysis.robustness.settings import EFFECTS, RobustnessSettings, robustness_settings
from quadanalysis.robustness.summary import (
    format_campaign,
    robustness_summary,
    robustness_verdict,
    run_campaign,
)

__all__ = [
    "EFFECTS",
    "RobustnessSettings",
    "robustness_settings",
    "run_campaign",
    "robustness_summary",
    "robustness_verdict",
    "format_campaign",
]
