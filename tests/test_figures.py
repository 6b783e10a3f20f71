"""Figures: structure, honest marking of diverged runs and chattering, deterministic bytes, and
a PNG's pixel size known from the figure's size alone."""

from __future__ import annotations

import io

import matplotlib
import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from quadanalysis.config import load_config
from quadanalysis.figures.paper_figures import (
    ALTITUDE_LABEL,
    CLIMB_RATE_LABEL,
    THRUST_LABEL,
    chatter_note,
    figure3,
    is_chattering,
    overlay_figure,
    step_figure,
    tracking_figure,
)
from quadanalysis.figures.style import (
    PNG_DPI,
    FigureRecipe,
    figure_bytes,
    png_pixels,
    png_size,
    save_figure,
    sized,
)
from quadanalysis.scenarios import open_loop_runs, run_scenario


@pytest.fixture(scope="module")
def config():
    return load_config(None)


@pytest.fixture(scope="module")
def step_runs(config):
    return {name: run_scenario("step", name, config) for name in ("pid", "smc")}


@pytest.fixture(scope="module")
def diverged_run(config):
    # Routh: m s^3 + Kd s^2 + Kp s + Ki is unstable when Kd Kp < m Ki.
    result = run_scenario("step", "pid", config, Kp=0.5, Kd=0.5, Ki=50.0)
    assert result.diverged
    return result


def _texts(fig: Figure) -> list[str]:
    out = [t.get_text() for t in fig.texts]
    for ax in fig.axes:
        out.extend(t.get_text() for t in ax.texts)
    return out


def test_no_pyplot_global_state(config, step_runs):
    import sys

    before = "matplotlib.pyplot" in sys.modules
    fig = step_figure(step_runs["pid"], 4)
    figure_bytes(fig)
    assert isinstance(fig, Figure)
    if not before:
        assert "matplotlib.pyplot" not in sys.modules
    assert matplotlib.get_backend().lower() != "tkagg"


def test_figure3_panels_and_labels(config):
    runs = open_loop_runs(config)
    fig = figure3(runs)
    assert len(fig.axes) == 2
    displacement, velocity = fig.axes
    assert displacement.get_ylabel() == ALTITUDE_LABEL and "up" in ALTITUDE_LABEL
    assert "−z" in displacement.get_ylabel()
    assert velocity.get_ylabel() == CLIMB_RATE_LABEL and "−ż" in CLIMB_RATE_LABEL
    assert len(displacement.get_lines()) == len(runs) == 3
    assert len(velocity.get_lines()) == 3
    # altitude is plotted upward: free fall must go negative, 1.1 m g must climb
    lines = {line.get_label(): line for line in displacement.get_lines()}
    fall = lines["free fall (U1 = 0)"].get_ydata()
    climb = lines["U1 = 1.1 m g"].get_ydata()
    assert np.nanmin(fall) < -50 and np.nanmax(climb) > 5


def test_step_figure_structure(step_runs):
    result = step_runs["pid"]
    fig = step_figure(result, 4)
    assert len(fig.axes) == 2
    altitude_ax, thrust_ax = fig.axes
    assert altitude_ax.get_ylabel() == ALTITUDE_LABEL
    assert thrust_ax.get_ylabel() == THRUST_LABEL
    labels = [line.get_label() for line in altitude_ax.get_lines()]
    assert "reference h_d" in labels and len(labels) == 2
    # reference drawn as altitude: ends at +1 m for a 1 m climb (z_d = -1)
    ref = next(line for line in altitude_ax.get_lines() if line.get_label() == "reference h_d")
    assert ref.get_ydata()[-1] == pytest.approx(1.0)
    # hover thrust line at m g
    hover = [line for line in thrust_ax.get_lines() if line.get_label().startswith("hover")]
    assert len(hover) == 1
    assert hover[0].get_ydata()[0] == pytest.approx(result.params.hover_thrust)
    assert "Fig. 4" in fig._suptitle.get_text()
    assert not any("DIVERGED" in t for t in _texts(fig))


def test_tracking_figure_has_error_panel(config):
    result = run_scenario("trapezoid", "pid", config)
    fig = tracking_figure(result, 7)
    assert len(fig.axes) == 3
    assert "error" in fig.axes[1].get_ylabel()
    error_line = fig.axes[1].get_lines()[0]
    expected = result.altitude - result.altitude_ref
    assert np.nanmax(np.abs(error_line.get_ydata())) == pytest.approx(
        np.nanmax(np.abs(expected[:: max(1, len(expected) // 2500 + 1)])), rel=0.2
    )


def test_diverged_run_is_marked(diverged_run):
    fig = step_figure(diverged_run, 4)
    texts = [t for t in _texts(fig) if "DIVERGED" in t]
    assert len(texts) == 1
    assert f"{diverged_run.divergence_time:.3g}" in texts[0]
    # the curve stops at the divergence: no finite point after it
    line = next(x for x in fig.axes[0].get_lines() if "altitude h" in x.get_label())
    t, y = line.get_xdata(), line.get_ydata()
    assert np.all(~np.isfinite(y[t > diverged_run.divergence_time + 1e-9]))
    # a red vertical line at the divergence time on every panel
    for ax in fig.axes:
        assert any(
            np.allclose(line.get_xdata(), diverged_run.divergence_time) for line in ax.get_lines()
        )


def test_overlay_marks_diverged_and_missing(step_runs, diverged_run):
    fig = overlay_figure({"pid": diverged_run, "mpc": None, "smc": step_runs["smc"]}, "step")
    assert len(fig.axes) == 3
    texts = _texts(fig)
    assert any("PID DIVERGED" in t for t in texts)
    assert "missing: MPC" in fig._suptitle.get_text()


def test_smc_chatter_drawn_as_envelope(step_runs):
    smc, pid = step_runs["smc"], step_runs["pid"]
    assert is_chattering(smc) and not is_chattering(pid)
    assert "moving average" in chatter_note(smc) and chatter_note(pid) is None
    fig = step_figure(smc, 6)
    thrust_ax = fig.axes[1]
    assert len(thrust_ax.collections) == 1  # the shaded min-max envelope
    mean = next(x for x in thrust_ax.get_lines() if "mean" in x.get_label())
    # the 50 ms mean stays near hover thrust after the transient, unlike the raw ±11.7 N switching
    late = mean.get_ydata()[mean.get_xdata() > 5.0]
    assert np.all(np.abs(late - smc.params.hover_thrust) < 1.0)
    assert len(mean.get_xdata()) < 1000


def test_save_figure_deterministic(tmp_path, step_runs):
    first = save_figure(step_figure(step_runs["smc"], 6), tmp_path / "a", "fig6")
    second = save_figure(step_figure(step_runs["smc"], 6), tmp_path / "b", "fig6")
    for kind in ("svg", "png"):
        assert first[kind].read_bytes() == second[kind].read_bytes()
        assert first[kind].read_bytes() == first[f"{kind}_bytes"]
    svg = first["svg_bytes"]
    assert b"<dc:date>" not in svg and b"Matplotlib" not in svg.split(b"<g id")[0]
    assert b"Software" not in first["png_bytes"][:200]
    assert first["png_bytes"].startswith(b"\x89PNG")


def test_save_figure_rejects_bad_stem(tmp_path, step_runs):
    with pytest.raises(ValueError, match="stem"):
        save_figure(step_figure(step_runs["pid"]), tmp_path, "../x")


def test_png_renders_thrust_visible(step_runs):
    """The PNG is a real picture: its pixels are not all white."""
    from PIL import Image

    data = figure_bytes(step_figure(step_runs["smc"], 6))["png"]
    image = np.asarray(Image.open(io.BytesIO(data)).convert("L"))
    assert image.shape[0] > 400 and (image < 128).mean() > 0.005


def _limits(below: float, above: float) -> dict:
    return {"within_limits": below == above == 0.0, "time_below_zero": below,
            "time_above_u1_max": above, "min_u1": -13.66, "max_u1": 54.48, "u1_max": 12.75,
            "time_negative_rotor_speed_squared": below, "duration": 20.0}  # fmt: skip


def test_limits_notes_name_every_run_beyond_the_limits_in_one_sentence():
    from quadanalysis.figures.paper_figures import limits_note, limits_notes

    runs = [(_limits(0.0, 0.042), "PID"), (_limits(0.0, 0.0), "MPC"), (_limits(9.95, 9.98), "SMC")]
    note = limits_notes(runs)
    assert note.count("Beyond physical limits") == 1 and note.count("fixed-pitch") == 1
    assert note.index("the PID run asks the rotors for more than U1_max") < note.index(
        "the SMC run asks the rotors for negative thrust (down to −13.7 N) for 9.95 s and more"
    )
    assert "MPC" not in note and note.endswith("0 ≤ U1 ≤ U1_max.")
    assert limits_notes([(_limits(0.0, 0.0), "MPC"), (None, "LQR")]) is None
    # one run: the sentence it always had
    assert limits_note(*runs[2]) == limits_notes(runs[2:])


#: Figure sizes, in: any, and those a whole number of pixels (or a rounding error off one) at
#: the PNG's dpi, where truncating and rounding part ways.
_INCHES = st.one_of(
    st.floats(0.01, 60.0, allow_nan=False),
    st.integers(1, 9000).map(lambda pixels: pixels / PNG_DPI),
    st.integers(1, 9000).map(lambda pixels: (pixels - 1e-9) / PNG_DPI),
)


@settings(max_examples=300, deadline=None)
@given(width=_INCHES, height=_INCHES)
@example(width=7.0, height=4.52)  # 677.99999999999994 pixels: the canvas makes it 678
@example(width=7.0, height=6.6)
def test_png_pixels_is_the_canvas_s_size_at_the_png_dpi(width, height):
    fig = Figure(figsize=(width, height), dpi=PNG_DPI)
    expected = FigureCanvasAgg(fig).get_width_height(physical=True)
    assert png_pixels((width, height)) == expected
    shown = Figure(figsize=(width, height))  # at the screen's dpi: png_size is at the PNG's
    assert png_size(shown) == expected


@sized(3.0, 1.5)
def _sized_figure(title: str) -> Figure:
    fig = Figure(figsize=_sized_figure.figure_size)
    fig.suptitle(title)
    return fig


def test_a_recipe_builds_its_figure_when_called_at_the_size_it_declares():
    recipe = FigureRecipe(_sized_figure, ("a title",))
    assert recipe.size == (3.0, 1.5)
    fig = recipe()
    assert fig.get_suptitle() == "a title"
    assert tuple(fig.get_size_inches()) == recipe.size
    assert FigureRecipe(lambda: Figure()).size is None  # a function that declares none


# ------------------------------------------- report figures, remembered render vs matplotlib's


@pytest.fixture(scope="module")
def stability():
    from quadanalysis.stability import stability_analyses

    return stability_analyses(load_config(None))


#: Report figures of each kind: shared time axes with limit lines and a legend below (step),
#: an envelope (SMC), three panels and a missing run (overlay), large open-loop values
#: (figure 3), log frequency axes (Bode), three root-locus-like panels (pole-zero).
REPORT_KINDS = ("step", "smc-envelope", "overlay", "figure3", "bode", "pole-zero")


def _report_figure(kind, config, step_runs, stability) -> Figure:
    from quadanalysis.figures import stability_figures

    if kind == "step":
        return step_figure(step_runs["pid"], 4)
    if kind == "smc-envelope":
        return step_figure(step_runs["smc"], 6)
    if kind == "overlay":
        return overlay_figure({"pid": step_runs["pid"], "mpc": None, "smc": step_runs["smc"]},
                              "step")  # fmt: skip
    if kind == "figure3":
        return figure3(open_loop_runs(config))
    if kind == "bode":
        return stability_figures.bode_figure(stability.pid)
    return stability_figures.pole_zero_figure(stability.pid, stability.smc, stability.mpc)


@pytest.mark.parametrize("kind", REPORT_KINDS)
def test_report_figure_renders_with_the_memo_as_on_matplotlibs_path(
    kind, config, step_runs, stability, monkeypatch
):
    """The render memo (quadanalysis.figures.style._render_memo) gives the bytes matplotlib's
    own path gives, for each kind of report figure (each built afresh for each render)."""
    from quadanalysis.figures import style

    with monkeypatch.context() as patch:
        patch.setattr(style, "RENDER_MEMO", False)
        plain = figure_bytes(_report_figure(kind, config, step_runs, stability))
    assert figure_bytes(_report_figure(kind, config, step_runs, stability)) == plain
