"""All stability evidence of one set of settings, computed once, as typed evidence and as
strict-JSON data."""

from __future__ import annotations

from typing import Any

from quadanalysis.controllers.registry import REGISTRY
from quadanalysis.runs import Runner
from quadanalysis.settings import Settings
from quadanalysis.stability.evidence import StabilityEvidence, runner_for, to_jsonable
from quadanalysis.stability.open_loop import open_loop_stability

__all__ = ["StabilityAnalyses", "stability_analyses", "stability_evidence", "stability_summary"]

#: The older name of :class:`StabilityEvidence`.
StabilityAnalyses = StabilityEvidence


def stability_evidence(
    config: Settings | None = None, *, runner: Runner | None = None
) -> StabilityEvidence:
    """Run every stability analysis once: the open loop, then each registered controller's
    analyser (registry order).

    Parameters
    ----------
    config : Settings, optional
        Default: the paper's set-up.
    runner : Runner, optional
        Shares controllers with the rest of a study.

    Returns
    -------
    StabilityEvidence
    """
    runner = runner_for(config, runner)
    controllers = {}
    for name, spec in REGISTRY.items():
        evidence = spec.analyse(runner)
        if evidence is not None:
            controllers[name] = evidence
    return StabilityEvidence(
        settings=runner.settings,
        open_loop=open_loop_stability(runner.settings.vehicle),
        controllers=controllers,
    )


#: The older name of :func:`stability_evidence`.
stability_analyses = stability_evidence


def stability_summary(
    config: Settings | None = None,
    include_series: bool = False,
    analyses: StabilityEvidence | None = None,
) -> dict[str, Any]:
    """All the stability evidence as plain, strict-JSON data.

    Parameters
    ----------
    config : Settings, optional
        Default: the paper's set-up.
    include_series : bool
        Add the V(k) (MPC) and V(t) (SMC) series for plotting.
    analyses : StabilityEvidence, optional
        Reuse computed evidence (then ``config`` is ignored).

    Returns
    -------
    dict
        ``vehicle``, ``mass_kg``, ``open_loop`` and one section per controller, each with a
        ``verdict`` sentence.
    """
    evidence = stability_evidence(config) if analyses is None else analyses
    return to_jsonable(evidence.to_dict(include_series))
