"""Every figure of a report, as the report draws it: text at least 8 pt in print, legends off
the data, one colour per controller, step plots fitted to their transient, the root locus dense
where its branches turn, and each figure's CSV holding what it plots; each figure planned as a
recipe that declares its size, builds nothing until drawn and renders on a worker as here.

The light study of the suite's shared report build (the report's code path: ``plan_figures``).
"""

from __future__ import annotations

import collections
import concurrent.futures
import csv
import dataclasses
import functools
import io
import multiprocessing
import pickle
import re
from pathlib import Path

import numpy as np
import pytest
from matplotlib.collections import Collection
from matplotlib.colors import to_hex
from matplotlib.legend import Legend
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle
from matplotlib.text import Text

from quadanalysis import report
from quadanalysis.controllers.registry import REGISTRY
from quadanalysis.figures import paper_figures as pf
from quadanalysis.figures import robustness_figures as rf
from quadanalysis.figures import stability_figures as sf
from quadanalysis.figures.study_figures import plan_figures
from quadanalysis.figures.style import FigureRecipe, figure_bytes, png_size, style_context
from quadanalysis.report_pdf import png_size_of
from quadanalysis.scenarios import SCENARIOS

CSS = Path(__file__).resolve().parent.parent / "templates" / "style.css"
MM_PER_INCH = 25.4
A4_WIDTH_MM = 210.0


@pytest.fixture(scope="module")
def study(light_report):
    """The light study: the one the suite's shared report build computed (conftest.py)."""
    return light_report.study


@pytest.fixture(scope="module")
def drawn(study):
    planned = plan_figures(study)
    out = {}
    with style_context():
        for p in planned:
            assert p.draw is not None, (p.key, p.error)
            fig = p.draw()
            fig.canvas.draw()  # run the layout: legends and text take their final places
            out[p.key] = (p, fig)
    return out


def _print_width_in() -> float:
    """The text width of the printed page, from the stylesheet: A4 less the @page margins
    (the print body has no padding)."""
    css = CSS.read_text(encoding="utf-8")
    page = re.search(r"@page\s*\{[^@]*?size:\s*A4;\s*margin:\s*([^;]+);", css, re.S)
    assert page, "no A4 @page margin in style.css"
    parts = [float(x.rstrip("m")) for x in page.group(1).split()]
    right, left = (parts[1], parts[3]) if len(parts) == 4 else (parts[1], parts[1])
    printing = css[css.index("@media print") :]
    assert re.search(r"body\s*\{[^}]*padding:\s*0;", printing), "print body keeps a padding"
    return (A4_WIDTH_MM - left - right) / MM_PER_INCH


def test_figures_print_at_full_width_in_the_stylesheet():
    css = CSS.read_text(encoding="utf-8")
    assert re.search(r"figure img\s*\{\s*width:\s*100%", css)
    # nothing shrinks a figure below the text width (the compact / wide classes are gone)
    assert not re.search(r"figure img\s*\{\s*width:\s*(?!100%)\d", css)
    assert ".compact" not in css and ".wide" not in css


def test_text_is_at_least_8_pt_in_print(drawn):
    width = _print_width_in()
    for key, (_planned, fig) in drawn.items():
        scale = min(1.0, width / fig.get_size_inches()[0]) if fig.get_size_inches()[0] > width \
            else width / fig.get_size_inches()[0]  # fmt: skip
        sizes = [
            t.get_fontsize() for t in fig.findobj(Text) if t.get_visible() and t.get_text().strip()
        ]
        assert sizes, key
        assert min(sizes) * scale >= 8.0 - 1e-9, (key, min(sizes), scale)


def _data_points(fig) -> list[np.ndarray]:
    points = []
    for ax in fig.axes:
        box = ax.get_window_extent()
        for line in ax.get_lines():
            xy = np.column_stack([line.get_xdata(orig=False), line.get_ydata(orig=False)])
            xy = xy[np.all(np.isfinite(xy.astype(float)), axis=1)].astype(float)
            if xy.size == 0:
                continue
            display = line.get_transform().transform(xy)
            inside = (
                (display[:, 0] >= box.x0) & (display[:, 0] <= box.x1)
                & (display[:, 1] >= box.y0) & (display[:, 1] <= box.y1)
            )  # fmt: skip
            points.append(display[inside])
        for collection in ax.collections:
            for path in collection.get_paths():
                display = collection.get_transform().transform(path.vertices)
                display = display[np.all(np.isfinite(display), axis=1)]
                inside = (
                    (display[:, 0] >= box.x0) & (display[:, 0] <= box.x1)
                    & (display[:, 1] >= box.y0) & (display[:, 1] <= box.y1)
                )  # fmt: skip
                points.append(display[inside])
    return points


def test_legends_are_off_the_data(drawn):
    for key, (_planned, fig) in drawn.items():
        legends = [a for a in fig.findobj(Legend)]
        for legend in legends:
            box = legend.get_window_extent()
            for points in _data_points(fig):
                inside = (
                    (points[:, 0] > box.x0) & (points[:, 0] < box.x1)
                    & (points[:, 1] > box.y0) & (points[:, 1] < box.y1)
                )  # fmt: skip
                assert not inside.any(), f"{key}: the legend covers data"


def _figure_text(fig) -> str:
    texts = [t.get_text() for t in fig.findobj(Text)]
    for legend in fig.findobj(Legend):
        texts += [t.get_text() for t in legend.get_texts()]
    return " ".join(texts)


def test_one_colour_per_controller(drawn):
    colours = {spec.colour: spec.label for spec in REGISTRY.values()}
    labels = {spec.label: spec.colour for spec in REGISTRY.values()}
    for key, (_planned, fig) in drawn.items():
        text = _figure_text(fig)
        for artist in fig.findobj(lambda a: isinstance(a, Line2D | Collection | Rectangle)):
            if isinstance(artist, Line2D):
                colour = to_hex(artist.get_color())
            elif isinstance(artist, Collection):
                face = artist.get_facecolor()
                if len(face) == 0:
                    continue
                colour = to_hex(face[0][:3])
            else:
                colour = to_hex(artist.get_facecolor()[:3])
            label = str(artist.get_label())
            if colour in colours:
                # a controller's colour means that controller, named somewhere on the figure
                assert colours[colour] in text, (key, colour, label)
            first = label.split(" ")[0]
            if first in labels and not label.startswith("_"):
                # and a line named after a controller has that controller's colour
                assert colour == labels[first], (key, label, colour)


def test_step_figures_are_fitted_to_their_transient(study, drawn):
    for spec_key, controller in (("fig4", "pid"), ("fig5", "mpc"), ("fig6", "smc")):
        _planned, fig = drawn[spec_key]
        settling = study.runs["step"][controller].record.metrics["settling_time"]
        view = pf.transient_view([settling], SCENARIOS["step"].duration)
        for ax in fig.axes:
            assert ax.get_xlim() == pytest.approx(view)
        assert view[0] < settling < view[1] <= SCENARIOS["step"].duration
    # the SMC settles in about a second: its window is far shorter than the 20 s run
    assert drawn["fig6"][1].axes[0].get_xlim()[1] <= 5.0
    planned = drawn["fig6"][0]
    assert any("fitted to the transient" in n for n in planned.notes)


def test_root_locus_is_dense_where_branches_turn(study):
    data = study.stability.controllers["pid"].root_locus
    loci = np.asarray(data.loci)
    steps = np.abs(np.diff(loci, axis=0))
    # the breakaway point: where two branches meet on the real axis (N D' − N' D = 0)
    from quadanalysis.stability.loops import _turning_gains

    (cluster,) = _turning_gains(study.stability.controllers["pid"].margins.loop)
    k_b = float(np.median(cluster))
    at = int(np.argmin(np.abs(data.gains - k_b)))
    near = slice(max(0, at - 40), at + 40)
    span = float(np.max(np.abs(np.concatenate([data.open_loop_poles, data.operating_poles]))))
    # no step of any branch near the turn is longer than 1 % of the plotted region
    assert steps[near].max() < 0.01 * span


def _csv_columns(data: bytes) -> dict[str, list[str]]:
    rows = list(csv.reader(io.StringIO(data.decode("utf-8"))))
    return {name: [row[i] for row in rows[1:]] for i, name in enumerate(rows[0])}


def test_csv_holds_the_plotted_series(drawn):
    planned, fig = drawn["fig7"]
    columns = _csv_columns(planned.table())
    altitude_ax = fig.axes[0]
    line = next(x for x in altitude_ax.get_lines() if x.get_label() == "PID altitude h")
    assert np.allclose([float(v) for v in columns["PID: h (m)"]], line.get_ydata())
    assert np.allclose([float(v) for v in columns["PID: t (s)"]], line.get_xdata())
    error = next(x for x in fig.axes[1].get_lines() if x.get_label() == "PID h − h_d")
    assert np.allclose([float(v) for v in columns["PID: h - h_d (m)"]], error.get_ydata())
    # the chattering SMC thrust: the CSV has the 50 ms mean the figure draws
    planned, fig = drawn["fig6"]
    columns = _csv_columns(planned.table())
    mean = next(x for x in fig.axes[1].get_lines() if "mean" in x.get_label())
    assert np.allclose([float(v) for v in columns["SMC: U1 50 ms mean (N)"] if v],
                       mean.get_ydata()[np.isfinite(mean.get_ydata())])  # fmt: skip


def test_physical_limits_flagged_on_figure_and_caption(drawn):
    planned, fig = drawn["fig6"]
    thrust_title = fig.axes[-1].get_title()
    assert "beyond the rotors' limits" in thrust_title and "U1 < 0" in thrust_title
    assert any(n.startswith("Beyond physical limits") for n in planned.notes)
    planned, fig = drawn["fig5"]  # the MPC stays inside: no flag
    assert "beyond" not in fig.axes[-1].get_title()
    assert not any(n.startswith("Beyond physical limits") for n in planned.notes)
    planned, fig = drawn["fig6_limited"]
    labels = [line.get_label() for line in fig.axes[0].get_lines()]
    assert any("tanh" in label for label in labels)  # the practical SMC beside the paper's


# ------------------------------------------------------------------ recipes and their sizes


def test_every_figure_declares_the_size_it_is_built_at(drawn):
    for key, (planned, fig) in drawn.items():
        assert isinstance(planned.draw, FigureRecipe), key
        assert planned.size == tuple(fig.get_size_inches()), key
        assert planned.png_size == png_size(fig), key


def test_the_declared_sizes_are_those_of_the_report_s_pngs(light_report, study):
    images = light_report.collected[1]
    planned = plan_figures(study)
    assert {p.key for p in planned} == set(images)
    for p in planned:
        assert png_size_of(images[p.key]["png"]) == p.png_size, p.key


def test_every_recipe_renders_on_a_worker_as_in_this_process(light_report, study):
    """Each recipe, pickled to another process and built and rendered there by the report's
    worker function, gives the bytes of its figure built and rendered here (and the bytes of
    the report's build).

    Every recipe goes through the round trip; one figure of each drawing function is built
    on both sides (the others differ only in their data, which the round trip carries): the
    29 figures twice were the suite's longest test.
    """
    planned = plan_figures(study)
    for p in planned:  # whole through a round trip: the function by name, the same size
        copy = pickle.loads(pickle.dumps(p.draw))
        assert copy.draw is p.draw.draw and copy.size == p.size, p.key
    first_of_each: dict = {}
    for p in planned:
        first_of_each.setdefault(p.draw.draw, p)
    chosen = list(first_of_each.values())
    assert len(chosen) >= 10  # the paper's, the limited, the overlays, stability, robustness
    # one worker, rendering while this process renders the same figures
    spawn = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(1, mp_context=spawn) as pool:
        there = {p.key: pool.submit(report._draw_figure_worker, p.draw) for p in chosen}
        for p in chosen:
            here = figure_bytes(p.draw())
            assert there[p.key].result(timeout=600) == here, p.key
            assert {k: light_report.collected[1][p.key][k] for k in here} == here, p.key


class _Deferred(concurrent.futures.Executor):
    """Keeps what is submitted, runs nothing (the figures' workers, stood in for)."""

    def __init__(self) -> None:
        self.calls: list[tuple] = []

    def submit(self, fn, /, *args, **kwargs):
        self.calls.append((fn, args))
        return concurrent.futures.Future()


def test_planning_twice_builds_each_stability_and_robustness_figure_at_most_once(
    study, monkeypatch
):
    """The report plans the figures twice (before the robustness campaign and after it): no
    figure is built by planning, none here when it goes to a worker, and each stability and
    robustness figure once, by the worker that renders it."""
    built: collections.Counter = collections.Counter()
    for module, names in (
        (sf, ("root_locus_figure", "bode_figure", "nyquist_figure", "mpc_lyapunov_figure",
              "smc_lyapunov_figure", "pole_zero_figure")),
        (rf, ("monte_carlo_figure", "sweep_figure", "stability_bound_figure", "coupled_figure")),
    ):  # fmt: skip
        for name in names:
            original = getattr(module, name)

            @functools.wraps(original)  # keeps its declared size
            def counting(*args, _original=original, _name=name, **kwargs):
                built[_name] += 1
                return _original(*args, **kwargs)

            monkeypatch.setattr(module, name, counting)
    executor = _Deferred()
    rendering = report._FigureRendering(executor, 2, lambda: 0)  # the workers free
    before = plan_figures(dataclasses.replace(study, robustness=None))
    rendering.draw(before, here=True)
    after = plan_figures(study)
    rendering.draw(after)
    assert not built  # neither planning nor sending built a figure here
    keys = [p.key for p in after if p.key.startswith(("stability-", "robustness-"))]
    assert len(keys) == 10 and all(p.key in rendering.entries for p in after)
    assert [fn for fn, _ in executor.calls] == [report._draw_figure_worker] * len(after)
    for _fn, (recipe,) in executor.calls:
        recipe()  # as each worker builds its figure
    assert built == collections.Counter({name: 1 for name in built}) and len(built) == 10
