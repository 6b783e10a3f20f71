"""Which figures a report has, and how each is drawn from a :class:`~quadanalysis.study.Study`.

The paper's figures keep the paper's numbers (:data:`FIGURE_MANIFEST`, Fig. 3 … Fig. 9: always
the paper's three controllers); their companions with 0 ≤ U1 ≤ U1_max are Fig. L4 … L9
(:data:`LIMITED_MANIFEST`, files ``fig4_limited`` …); our own figures are numbered S (the
scorecard overlay, scenario overlays of every registered controller, then the step and
trapezoid of each controller beyond the paper), A (stability evidence) and R (robustness), each
series in the order the report shows them. A missing figure never renumbers the rest.

:func:`plan_figures` only decides what to draw and returns, per figure, a recipe (a
:class:`~quadanalysis.figures.style.FigureRecipe`: a module-level drawing function and the
results or evidence it plots, picklable, with the figure's size declared) and, for the figures
of runs, a CSV of the plotted series. It builds no figure: the report's worker processes build
and render most of them from their recipes, and the PDF is laid out from the declared sizes
meanwhile. The figures themselves take results and evidence from the study and compute
nothing.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from matplotlib.figure import Figure

from quadanalysis.controllers.registry import PAPER_CONTROLLERS, REGISTRY
from quadanalysis.figures import paper_figures as pf
from quadanalysis.figures.figure_data import csv_bytes, open_loop_series, run_series
from quadanalysis.figures.robustness_figures import robustness_figure_recipes
from quadanalysis.figures.stability_figures import stability_figure_recipes
from quadanalysis.figures.style import FigureRecipe, png_pixels
from quadanalysis.scenarios import SCENARIOS
from quadanalysis.study import Study, error_text

__all__ = [
    "FigureSpec",
    "FIGURE_MANIFEST",
    "LIMITED_MANIFEST",
    "SCORECARD_FIGURE",
    "SUPPLEMENTARY_FIGURES",
    "ROBUSTNESS_FIGURE_TITLES",
    "STABILITY_FIGURE_TITLES",
    "PlannedFigure",
    "controller_figures",
    "plan_figures",
    "TRAPEZOID_TRANSIENT",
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

#: The companions of Figs 4-9 with 0 ≤ U1 ≤ U1_max (the practical SMC beside the paper's).
LIMITED_MANIFEST: tuple[FigureSpec, ...] = tuple(
    FigureSpec(
        f"{spec.key}_limited",
        spec.label.replace("Fig. ", "Fig. L"),
        f"{spec.caption}, with the thrust held to 0 ≤ U1 ≤ U1_max",
        spec.scenario,
        spec.controller,
    )
    for spec in FIGURE_MANIFEST
    if spec.controller is not None
)

#: The scorecard's overlay (first in the report).
SCORECARD_FIGURE = FigureSpec(
    "scorecard", "Fig. S1",
    "The paper's three controllers on the step and on the trapezoid, zoomed to the transients",
    "step", None,
)  # fmt: skip

#: Our own figures (not in the paper), with stable names.
SUPPLEMENTARY_FIGURES: tuple[FigureSpec, ...] = (
    FigureSpec("overlay-step", "Fig. S2", "Every controller on the 1 m step", "step", None),
    FigureSpec(
        "overlay-trapezoid", "Fig. S3", "Every controller on the trapezoid", "trapezoid", None
    ),  # fmt: skip
    FigureSpec("overlay-sine", "Fig. S4", "Every controller on the sinusoid", "sine", None),
)

#: The time window of the scorecard's trapezoid panel: from just before the climb starts to
#: the end of the MPC's catching up after the first corner, as offsets from the climb's start
#: and from the first corner, s.
TRAPEZOID_TRANSIENT = (-1.0, 3.0)


def controller_figures() -> tuple[FigureSpec, ...]:
    """The step and trapezoid figures of every controller beyond the paper (Fig. S5 on)."""
    specs = []
    number = len(SUPPLEMENTARY_FIGURES) + 2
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


#: Captions of the stability figures, in the order the report shows them (A1, A2, ...).
STABILITY_FIGURE_TITLES: dict[str, str] = {
    "root_locus": "root locus of the PID loop k·L(s)",
    "bode": "Bode plot of the PID loop with its margins",
    "nyquist": "Nyquist plot of the PID loop",
    "mpc_lyapunov": "MPC: the Lyapunov function and the optimal cost along the step",
    "smc_lyapunov": "SMC: V = s²/2 in the reaching phase, with the exact time and the bound",
    "pole_zero": "closed-loop poles and zeros of the three laws",
}

#: Captions of the robustness figures (by the names robustness_figures() gives them).
ROBUSTNESS_FIGURE_TITLES: dict[str, str] = {
    "monte_carlo": "Monte-Carlo distributions of the step metrics under uncertainty",
    "sweeps": "one-parameter sweeps: where each controller first fails",
    "stability_bounds": "PID instability onset in simulation against the analytic bounds",
    "coupled": "the altitude laws on the coupled 6-DOF model from initial tilts",
}


@dataclass(frozen=True)
class PlannedFigure:
    """One figure of the report: its number and caption, how to draw it, and (for figures of
    runs) the CSV of what it plots.

    ``draw`` builds the figure when called (with no arguments); :func:`plan_figures` gives a
    :class:`~quadanalysis.figures.style.FigureRecipe`, which pickles and declares its size. It
    is None when the computation it needs failed (``error`` says which).
    """

    key: str
    label: str
    caption: str
    draw: Callable[[], Figure] | None
    notes: tuple[str, ...] = field(default=())
    error: str | None = None
    table: Callable[[], bytes] | None = None

    @property
    def size(self) -> tuple[float, float] | None:
        """The figure's width and height, in, known without building it (None for a ``draw``
        that declares none: it is known once the figure is built)."""
        return getattr(self.draw, "size", None) if self.draw is not None else None

    @property
    def png_size(self) -> tuple[int, int] | None:
        """The pixel size of the figure's PNG (:func:`~quadanalysis.figures.style.png_pixels`
        of :attr:`size`), or None where the size is not declared."""
        size = self.size
        return png_pixels(size) if size is not None else None


def _missing(spec: FigureSpec, cause: str | None) -> PlannedFigure:
    return PlannedFigure(
        spec.key,
        spec.label,
        f"{spec.label}. {spec.caption}",
        None,
        error=f"not drawn: its computation failed ({cause})",
    )


def _settling(study: Study, scenario: str, names: Any, limited: bool = False) -> list[Any]:
    runs = study.limited.get(scenario, {}) if limited and study.limited else study.runs[scenario]
    return [runs[n].record.metrics.get("settling_time") if n in runs else None for n in names]


def _view_note(view: tuple[float, float] | None, duration: float, key: str) -> str | None:
    if view is None or view[1] >= duration:
        return None
    return (
        f"Time axis fitted to the transient: t = {view[0]:g}–{view[1]:g} s of the "
        f"{duration:g} s run (the whole run is in {key}.csv)."
    )


def _run_figure(study: Study, spec: FigureSpec) -> PlannedFigure:
    run = study.runs[spec.scenario][spec.controller]
    if run.result is None:
        return _missing(spec, run.record.error)
    number = spec.label.split()[-1]
    number = int(number) if number.isdigit() else number
    scenario = SCENARIOS[spec.scenario]
    step = scenario.kind == "step"
    maker = pf.step_figure if step else pf.tracking_figure
    limits = run.record.physical_limits
    view = pf.transient_view(_settling(study, spec.scenario, [spec.controller]),
                             scenario.duration) if step else None  # fmt: skip
    label = REGISTRY[spec.controller].label if spec.controller in REGISTRY else spec.controller
    notes = tuple(n for n in (
        pf.chatter_note(run.result), pf.limits_note(limits, label),
        _view_note(view, scenario.duration, spec.key),
    ) if n)  # fmt: skip
    return PlannedFigure(
        spec.key,
        spec.label,
        f"{spec.label}. {spec.caption}",
        FigureRecipe(maker, (run.result, number), {"view": view, "limits": limits}),
        notes,
        table=lambda r=run.result, name=label, s=step: csv_bytes([(name, run_series(r, not s))]),
    )


def _limited_figure(study: Study, spec: FigureSpec) -> PlannedFigure:
    group = (study.limited or {}).get(spec.scenario, {})
    run = group.get(spec.controller)
    if run is None or run.result is None:
        return _missing(spec, run.record.error if run is not None else "not computed")
    scenario = SCENARIOS[spec.scenario]
    step = scenario.kind == "step"
    maker = pf.step_figure if step else pf.tracking_figure
    variant = (study.limited_practical or {}) if spec.controller == "smc" else {}
    extra_run = group.get(variant.get("name", ""))
    extra = []
    label = REGISTRY[spec.controller].label
    name = label
    if extra_run is not None and extra_run.result is not None:
        name = f"{label} {run.result.controller_settings.get('switching', '')}".strip()
        extra = [(extra_run.result, f"{label} {variant['switching']} (φ = "
                  f"{variant['boundary_layer']:g} m/s)")]  # fmt: skip
    names = [spec.controller] + ([variant["name"]] if extra else [])
    view = pf.transient_view(_settling(study, spec.scenario, names, limited=True),
                             scenario.duration) if step else None  # fmt: skip
    number = spec.label.split()[-1]
    title = f"Fig. {number}: {spec.caption}"
    notes = [f"The same scenario as Fig. {number[1:]} with 0 ≤ U1 ≤ U1_max = "
             f"{run.result.params.U1_max:.3g} N (the MPC's QP constrained alike)."]  # fmt: skip
    if extra:
        notes.append(
            "Beside the paper's sgn law (solid), its practical form with tanh(s/φ) switching "
            "(dashed), the same colour: one controller."
        )
    notes += [n for n in (pf.chatter_note(run.result), _view_note(view, scenario.duration,
                                                                  spec.key)) if n]  # fmt: skip
    pairs = [(name, run.result)] + [(e[1], e[0]) for e in extra]
    return PlannedFigure(
        spec.key,
        spec.label,
        f"{spec.label}. {spec.caption}",
        FigureRecipe(
            maker,
            (run.result, None),
            {
                "view": view,
                "extra": tuple(extra),
                "title": title,
                "show_limits": True,
                "name": name,
            },
        ),
        tuple(notes),
        table=lambda p=tuple(pairs), s=step: csv_bytes(
            [(label, run_series(r, not s)) for label, r in p]
        ),  # fmt: skip
    )


def _scorecard_figure(study: Study) -> PlannedFigure:
    step_runs = {n: study.runs["step"][n].result for n in PAPER_CONTROLLERS}
    trapezoid_runs = {n: study.runs["trapezoid"][n].result for n in PAPER_CONTROLLERS}
    step_view = pf.transient_view(_settling(study, "step", PAPER_CONTROLLERS),
                                  SCENARIOS["step"].duration)  # fmt: skip
    reference = SCENARIOS["trapezoid"].reference
    corners = list(getattr(reference, "corner_times", None) or [0.0, 0.0])
    trapezoid_view = (max(0.0, corners[0] + TRAPEZOID_TRANSIENT[0]),
                      corners[1] + TRAPEZOID_TRANSIENT[1])  # fmt: skip
    spec = SCORECARD_FIGURE
    return PlannedFigure(
        spec.key,
        spec.label,
        f"{spec.label}. {spec.caption}",
        FigureRecipe(pf.scorecard_figure, (step_runs, trapezoid_runs, step_view, trapezoid_view)),
        (
            f"Without thrust limits, as the paper's runs; the step is shown for "
            f"t = 0–{step_view[1]:g} s of {SCENARIOS['step'].duration:g} s, the trapezoid for "
            f"t = {trapezoid_view[0]:g}–{trapezoid_view[1]:g} s (the climb and its first "
            "corner).",
        ),  # fmt: skip
    )


def _group(key: str, what: str, recipes: Callable, evidence: object, planned: list) -> dict:
    """The figure recipes ``recipes(evidence)`` returns; on failure, one failed entry instead
    (a recipe that fails when its figure is built fails that figure alone)."""
    try:
        return dict(recipes(evidence))
    except Exception as error:  # shown as FAILED in the report, never a crash
        planned.append(PlannedFigure(key, what, what, None, error=error_text(error)))
        return {}


def _overlay(study: Study, spec: FigureSpec) -> PlannedFigure:
    group = {name: run.result for name, run in study.runs[spec.scenario].items()}
    notes = [n for n in (pf.chatter_note(r) for r in group.values() if r) if n]
    limits = pf.limits_notes(
        (run.record.physical_limits, REGISTRY[name].label)
        for name, run in study.runs[spec.scenario].items()
    )
    notes += [limits] if limits else []
    scenario = SCENARIOS[spec.scenario]
    view = None
    if scenario.kind == "step":
        view = pf.transient_view(_settling(study, spec.scenario, list(group)), scenario.duration)
        note = _view_note(view, scenario.duration, spec.key)
        notes += [note] if note else []
    labels = {name: REGISTRY[name].label for name in group}
    return PlannedFigure(
        spec.key,
        spec.label,
        f"{spec.label}. {spec.caption}",
        FigureRecipe(pf.overlay_figure, (group, spec.scenario), {"view": view}),
        tuple(notes),
        table=lambda g=group: csv_bytes(
            [(labels[n], run_series(r, True)) for n, r in g.items() if r is not None]
        ),
    )


def plan_figures(study: Study) -> list[PlannedFigure]:
    """Every figure of the report for ``study``, in order of appearance."""
    planned: list[PlannedFigure] = [_scorecard_figure(study)]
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
                        FigureRecipe(pf.figure3, (runs,)),
                        table=lambda runs=runs: csv_bytes(
                            [(label, open_loop_series(r)) for label, r in runs.items()]),
                    )
                )  # fmt: skip
            continue
        planned.append(_run_figure(study, spec))
    planned.extend(_limited_figure(study, spec) for spec in LIMITED_MANIFEST)
    planned.extend(_overlay(study, spec) for spec in SUPPLEMENTARY_FIGURES)
    planned.extend(_run_figure(study, spec) for spec in controller_figures())
    if study.stability is not None:
        recipes = _group("stability-figures", "stability figures", stability_figure_recipes,
                         study.stability, planned)  # fmt: skip
        order = [n for n in STABILITY_FIGURE_TITLES if n in recipes] + [
            n for n in recipes if n not in STABILITY_FIGURE_TITLES]  # fmt: skip
        for index, name in enumerate(order, 1):
            label = f"Fig. A{index}"
            title = STABILITY_FIGURE_TITLES.get(name, name.replace("_", " "))
            planned.append(
                PlannedFigure(
                    f"stability-{name}".replace("_", "-"),
                    label,
                    f"{label}. Stability evidence: {title}",
                    recipes[name],
                )
            )
    if study.robustness is not None:
        recipes = _group("robustness-figures", "robustness figures", robustness_figure_recipes,
                         study.robustness, planned)  # fmt: skip
        for index, (name, recipe) in enumerate(recipes.items(), 1):
            label = f"Fig. R{index}"
            title = ROBUSTNESS_FIGURE_TITLES.get(name, name.replace("_", " "))
            planned.append(
                PlannedFigure(
                    f"robustness-{name}".replace("_", "-"),
                    label,
                    f"{label}. Robustness: {title}",
                    recipe,
                )
            )
    return planned
