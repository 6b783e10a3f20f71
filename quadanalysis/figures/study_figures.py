"""Which figures a report has, and how each is drawn from a :class:`~quadanalysis.study.Study`.

The paper's figures keep the paper's numbers (:data:`FIGURE_MANIFEST`, Fig. 3 … Fig. 9: always
the paper's three controllers); our own figures are numbered S (scenario overlays of every
registered controller, then the step and trapezoid of each controller beyond the paper), A
(stability evidence) and R (robustness). A missing figure never renumbers the rest.

:func:`plan_figures` only decides what to draw and returns a drawing function per figure; the
figures themselves take results and evidence from the study and compute nothing.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from matplotlib.figure import Figure

from quadanalysis.controllers.registry import REGISTRY
from quadanalysis.figures import paper_figures as pf
from quadanalysis.figures.robustness_figures import robustness_figures
from quadanalysis.figures.stability_figures import stability_figures
from quadanalysis.scenarios import SCENARIOS
from quadanalysis.study import Study, error_text

__all__ = [
    "FigureSpec",
    "FIGURE_MANIFEST",
    "SUPPLEMENTARY_FIGURES",
    "ROBUSTNESS_FIGURE_TITLES",
    "PlannedFigure",
    "controller_figures",
    "plan_figures",
]


@dataclass(frozen=True)
class FigureSpec:
    """One entry of the fixed figure manifest.

    Attributes
    ----------
    key : str
        Stable file stem (``fig3`` … ``fig9``, ``overlay-step`` …).
    label : str
        Number as printed ("Fig. 3", "Fig. S1").
    caption : str
        The paper's caption (for Figs 3-9) or ours.
    scenario : str
    controller : str or None
    paper_says : str
        What the paper's section 5 says about it (a quote), "" for our own figures.
    """

    key: str
    label: str
    caption: str
    scenario: str
    controller: str | None
    paper_says: str = ""


#: The paper's figures, numbered as in the paper. A missing figure never renumbers the rest.
FIGURE_MANIFEST: tuple[FigureSpec, ...] = (
    FigureSpec(
        "fig3", "Fig. 3", "Open loop system response", "open-loop", None,
        "The open loop response of the system derived in (18) is shown in Figure 3 which "
        "clearly indicates the highly unstable & nonlinear dynamics as well as the correctness "
        "of the derived system model.",
    ),
    FigureSpec(
        "fig4", "Fig. 4", "System response with PID", "step", "pid",
        "PID controller takes more time to reach steady state value as compared to the other "
        "controllers.",
    ),
    FigureSpec(
        "fig5", "Fig. 5", "System response with MPC", "step", "mpc",
        "There is a bit oscillatory response in the initial period with the MPC controller and "
        "then settles down quickly as compared to system response implemented with PID "
        "controller. […] MPC controller provides the future moves of the controller based on "
        "the current and past data and hence depicted the system response shown in Figure 5 "
        "which is settling down after some initial overshoot which is very small.",
    ),
    FigureSpec(
        "fig6", "Fig. 6", "System response with SMC", "step", "smc",
        "The response of the system indicates that system settles down without any "
        "oscillations and smoothly with SMC controller […] SMC among all three controllers is "
        "more robust as shown by its response given in Figure 6.",
    ),
    FigureSpec(
        "fig7", "Fig. 7", "Reference Trajectory by PID", "trapezoid", "pid",
        "Figure 7 shows the performance of PID controller for following the reference "
        "trajectory as it is oscillatory when the direction of the trajectory is changing.",
    ),
    FigureSpec(
        "fig8", "Fig. 8", "Reference Trajectory by MPC", "trapezoid", "mpc",
        "MPC has much better performance in following the trajectory with minimum oscillatory "
        "response when the reference trajectory is being changed but having a bit delay as "
        "shown in Figure 8.",
    ),
    FigureSpec(
        "fig9", "Fig. 9", "Reference Trajectory by SMC", "trapezoid", "smc",
        "As compared to both PID and MPC controller, SMC has proved its robustness and its "
        "ability to deal with un-certainties, the way it is following the reference trajectory "
        "shown in Figure 9. SMC response having negligible oscillations and having minimum "
        "delay as compared to MPC.",
    ),
)  # fmt: skip

#: Our own figures (not in the paper), with stable names.
SUPPLEMENTARY_FIGURES: tuple[FigureSpec, ...] = (
    FigureSpec("overlay-step", "Fig. S1", "Every controller on the 1 m step", "step", None),
    FigureSpec(
        "overlay-trapezoid", "Fig. S2", "Every controller on the trapezoid", "trapezoid", None
    ),  # fmt: skip
    FigureSpec("overlay-sine", "Fig. S3", "Every controller on the sinusoid", "sine", None),
)


def controller_figures() -> tuple[FigureSpec, ...]:
    """The step and trapezoid figures of every controller beyond the paper (Fig. S4 on)."""
    specs = []
    number = len(SUPPLEMENTARY_FIGURES) + 1
    for name, spec in REGISTRY.items():
        if spec.in_paper:
            continue
        for scenario, what in (("step", "the 1 m step"), ("trapezoid", "the trapezoid")):
            specs.append(
                FigureSpec(
                    f"{name}-{scenario}",
                    f"Fig. S{number}",
                    f"{spec.label} on {what} (a baseline beyond the paper)",
                    scenario,
                    name,
                )
            )
            number += 1
    return tuple(specs)


#: Captions of the robustness figures (by the names robustness_figures() gives them).
ROBUSTNESS_FIGURE_TITLES: dict[str, str] = {
    "monte_carlo": "Monte-Carlo distributions of the step metrics under uncertainty",
    "sweeps": "one-parameter sweeps: where each controller first fails",
    "stability_bounds": "PID instability onset in simulation against the analytic bounds",
    "coupled": "the altitude laws on the coupled 6-DOF model from initial tilts",
}


@dataclass(frozen=True)
class PlannedFigure:
    """One figure of the report: its number and caption, and how to draw it.

    ``draw`` is None when the computation it needs failed (``error`` says which).
    """

    key: str
    label: str
    caption: str
    draw: Callable[[], Figure] | None
    notes: tuple[str, ...] = field(default=())
    error: str | None = None


def _missing(spec: FigureSpec, cause: str | None) -> PlannedFigure:
    return PlannedFigure(
        spec.key,
        spec.label,
        f"{spec.label}. {spec.caption}",
        None,
        error=f"not drawn: its computation failed ({cause})",
    )


def _run_figure(study: Study, spec: FigureSpec) -> PlannedFigure:
    run = study.runs[spec.scenario][spec.controller]
    if run.result is None:
        return _missing(spec, run.record.error)
    number = spec.label.split()[-1]
    number = int(number) if number.isdigit() else number
    maker = pf.step_figure if SCENARIOS[spec.scenario].kind == "step" else pf.tracking_figure
    note = pf.chatter_note(run.result)
    return PlannedFigure(
        spec.key,
        spec.label,
        f"{spec.label}. {spec.caption}",
        lambda r=run.result, n=number: maker(r, n),
        (note,) if note else (),
    )


def _group(key: str, what: str, draw: Callable, evidence: object, planned: list) -> dict:
    """The figures ``draw(evidence)`` returns; on failure, one failed entry instead."""
    try:
        return dict(draw(evidence))
    except Exception as error:  # shown as FAILED in the report, never a crash
        planned.append(PlannedFigure(key, what, what, None, error=error_text(error)))
        return {}


def plan_figures(study: Study) -> list[PlannedFigure]:
    """Every figure of the report for ``study``, in order of appearance."""
    planned: list[PlannedFigure] = []
    for spec in FIGURE_MANIFEST:
        if spec.scenario == "open-loop":
            if study.open_loop is None:
                planned.append(_missing(spec, study.sections["open_loop"]["error"]))
            else:
                runs = study.open_loop
                planned.append(
                    PlannedFigure(
                        spec.key,
                        spec.label,
                        f"{spec.label}. {spec.caption}",
                        lambda runs=runs: pf.figure3(runs),
                    )
                )
            continue
        planned.append(_run_figure(study, spec))
    for spec in SUPPLEMENTARY_FIGURES:
        group = {name: run.result for name, run in study.runs[spec.scenario].items()}
        notes = tuple(n for n in (pf.chatter_note(r) for r in group.values() if r) if n)
        planned.append(
            PlannedFigure(
                spec.key,
                spec.label,
                f"{spec.label}. {spec.caption}",
                lambda g=group, s=spec.scenario: pf.overlay_figure(g, s),
                notes,
            )
        )
    planned.extend(_run_figure(study, spec) for spec in controller_figures())
    if study.stability is not None:
        drawn = _group("stability-figures", "stability figures", stability_figures,
                       study.stability, planned)  # fmt: skip
        for index, (name, figure) in enumerate(drawn.items(), 1):
            label = f"Fig. A{index}"
            planned.append(
                PlannedFigure(
                    f"stability-{name}".replace("_", "-"),
                    label,
                    f"{label}. Stability evidence: {name.replace('_', ' ')}",
                    lambda f=figure: f,
                )
            )
    if study.robustness is not None:
        drawn = _group("robustness-figures", "robustness figures", robustness_figures,
                       study.robustness, planned)  # fmt: skip
        for index, (name, figure) in enumerate(drawn.items(), 1):
            label = f"Fig. R{index}"
            title = ROBUSTNESS_FIGURE_TITLES.get(name, name.replace("_", " "))
            planned.append(
                PlannedFigure(
                    f"robustness-{name}".replace("_", "-"),
                    label,
                    f"{label}. Robustness: {title}",
                    lambda f=figure: f,
                )
            )
    return planned
