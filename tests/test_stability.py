"""Stability summary (public JSON contract), table, figures, open loop, MPC conditioning and
V(k), SMC boundary layer and the generic margin machinery."""

from __future__ import annotations

import json
import math
import re

import control
import numpy as np
import pytest
from matplotlib.figure import Figure

from quadanalysis.config import load_config, parse_config
from quadanalysis.controllers.mpc import mpc_matrices
from quadanalysis.figures import stability_figures as figures
from quadanalysis.formatting import format_number
from quadanalysis.params import QuadParams
from quadanalysis.stability import (
    format_stability_table,
    loop_margins,
    open_loop_stability,
    stability_analyses,
    stability_summary,
    stable_gain_intervals,
    to_jsonable,
)
from quadanalysis.table1 import load_table1

CONTRACT = {
    "pid": [
        "phase_margin_deg",
        "gain_crossover_rad_s",
        "phase_crossover_rad_s",
        "gain_margin_upper_db",
        "gain_margin_lower_db",
        "disk_margin",
        "sensitivity_peak",
        "closed_loop_poles",
        "stable_gain_range",
    ],
    "mpc": [
        "hessian_condition_number",
        "paper_condition_number",
        "dt",
        "closed_loop_eigenvalues",
        "spectral_radius",
        "lyapunov_min_eigenvalue",
    ],
    "smc": [
        "sliding_pole",
        "reaching_time_exact",
        "reaching_time_lyapunov_bound",
        "reaching_time_measured",
        "lyapunov_decrease_holds",
    ],
    "open_loop": ["poles"],
}


@pytest.fixture(scope="module")
def analyses():
    return stability_analyses(load_config(None))


@pytest.fixture(scope="module")
def summary(analyses):
    return stability_summary(analyses=analyses, include_series=True)


def test_summary_has_contract_keys_and_is_strict_json(summary):
    for part, keys in CONTRACT.items():
        for key in keys:
            assert key in summary[part], f"{part}.{key} missing"
    text = json.dumps(summary, allow_nan=False)
    assert json.loads(text) == summary
    pid = summary["pid"]
    assert pid["gain_margin_upper_db"] is None
    assert pid["gain_margin_upper_reason"].startswith("infinite")
    assert pid["stable_gain_range"][1] is None
    assert pid["gain_margin_upper_reason"] == (
        "infinite: phase never crosses -180 deg above the gain crossover (no phase crossover "
        "with |L| < 1)"
    )
    assert pid["sensitivity_peak_frequency_rad_s"] is None  # sup |S| = 1 as w -> inf
    assert pid["sensitivity_peak_frequency_reason"].startswith("extremum approached")
    for key in ("closed_loop_poles",):
        assert all(len(pair) == 2 for pair in pid[key])
    assert all(len(pair) == 2 for pair in summary["mpc"]["closed_loop_eigenvalues"])
    assert all(len(pair) == 2 for pair in summary["open_loop"]["poles"])


def test_summary_is_one_computation(summary, analyses):
    """Summary values are the analysis objects' values (no recomputation that could drift)."""
    m = analyses.pid.margins
    pid = summary["pid"]
    assert pid["phase_margin_deg"] == m.phase_margin_deg
    assert pid["gain_margin_lower_db"] == m.gain_margin_lower_db
    assert pid["disk_margin"] == m.disk_margin
    poles = sorted(m.closed_loop_poles, key=lambda p: (p.real, p.imag))
    assert pid["closed_loop_poles"] == [[p.real, p.imag] for p in poles]
    assert summary["mpc"]["spectral_radius"] == analyses.mpc.loop.spectral_radius
    assert summary["smc"]["reaching_time_measured"] == analyses.smc.reaching_time_measured


def test_paper_condition_number_is_read_not_typed(summary):
    paper = float(load_table1()["stability"]["condition_number"])
    mpc = summary["mpc"]
    assert mpc["paper_condition_number"] == paper
    rows = {round(r["dt"], 12): r for r in mpc["conditioning"]["over_dt"]}
    assert rows[round(mpc["paper_dt"], 12)]["condition_number"] == pytest.approx(paper, rel=1e-8)
    # Hessian condition number at the configured dt is the design's, checked from scratch
    design = mpc_matrices(QuadParams(), mpc["dt"], mpc["Np"], mpc["Nc"], mpc["r_w"])
    h = design.Phi.T @ design.Phi + mpc["r_w"] * np.eye(mpc["Nc"])
    eig = np.linalg.eigvalsh(h)
    assert mpc["hessian_condition_number"] == pytest.approx(eig[-1] / eig[0], rel=1e-9)


def test_conditioning_tables(summary):
    over_dt = summary["mpc"]["conditioning"]["over_dt"]
    dts = [r["dt"] for r in over_dt]
    conds = [r["condition_number"] for r in over_dt]
    assert dts == sorted(dts)
    assert all(b > a for a, b in zip(conds, conds[1:], strict=False))  # grows with dt²/m
    over_alpha = summary["mpc"]["conditioning"]["over_alpha"]
    assert over_alpha[0]["alpha"] == 1.0
    conds = [r["condition_number"] for r in over_alpha]
    assert all(b < a for a, b in zip(conds, conds[1:], strict=False))  # weighting improves it
    by_alpha = {r["alpha"]: r for r in over_alpha}
    assert by_alpha[1.05]["condition_number"] == pytest.approx(90.0, rel=0.02)  # DESIGN.md
    for row in over_alpha:
        assert row["stable"] == (row["spectral_radius"] < 1.0)


def test_mpc_lyapunov_along_step_run(analyses, summary):
    traj = analyses.mpc.trajectory
    assert traj is not None
    # exact decrease law of the linear closed loop: V(k+1) − V(k) = −x̃ᵀ Q x̃
    assert np.allclose(traj["dV"], traj["dV_expected"], rtol=1e-6, atol=1e-12)
    assert np.all(traj["dV"] < 0.0) or np.all(traj["dV"][traj["V"][:-1] > 1e-15] < 0.0)
    assert summary["mpc"]["lyapunov_trajectory_monotone"]
    # the augmented state ends at the set-point equilibrium
    assert np.all(np.abs(traj["x"][-1]) < 1e-6)
    assert "terminal constraint" in summary["mpc"]["eq22_note"]
    assert len(summary["mpc"]["series"]["V"]) == traj["V"].size


def test_open_loop_poles():
    result = open_loop_stability(QuadParams())
    assert result["poles"] == [[0.0, 0.0], [0.0, 0.0]]
    assert len(result["full_poles"]) == 12 and all(p == [0.0, 0.0] for p in result["full_poles"])
    assert result["hover_geometric_multiplicity"] == 1  # one Jordan block: z grows like t²
    assert not result["asymptotically_stable"] and not result["marginally_stable"]
    assert result["drift_per_newton_m_s2"] == pytest.approx(1 / (2 * 0.65))
    assert "not asymptotically" in result["verdict"]


@pytest.mark.parametrize("phi", [0.1, 0.5])
def test_boundary_layer_poles_and_margins(phi):
    config = parse_config(f'[smc]\nswitching = "sat"\nboundary_layer = {phi}\n')
    summary = stability_summary(config)
    smc = summary["smc"]
    Ka, Kb, c = smc["Ka"], smc["Kb"], smc["c"]
    lam = Kb + Ka / phi
    assert smc["boundary_layer_lambda"] == pytest.approx(lam)
    poles = sorted(p[0] for p in smc["boundary_layer_poles"])
    assert poles == pytest.approx(sorted([-c, -lam]), rel=1e-9)
    layer = smc["boundary_layer_margins"]
    # second order with a zero: both gain margins infinite, PM closed form
    assert layer["gain_margin_upper_db"] is None and layer["gain_margin_lower_db"] is None
    w = np.roots([1.0, 0.0, -((lam + c) ** 2), 0.0, -((lam * c) ** 2)])
    w = max(w.real[abs(w.imag) < 1e-9])  # roots in ω of ω⁴ − (λ+c)²ω² − (λc)²
    pm = 180.0 + math.degrees(math.atan2(-(lam + c) * w, -lam * c))
    assert layer["gain_crossover_rad_s"] == pytest.approx(w, rel=1e-9)
    assert layer["phase_margin_deg"] == pytest.approx(pm, abs=1e-8)
    assert smc["sliding_pole"] == -c


def test_finite_upper_margin_loop():
    """K/(s(s+1)(s+2)): Routh gives 0 < K < 6 at ω = √2; lower margin infinite."""
    loop = control.tf([1.5], [1.0, 3.0, 2.0, 0.0])
    margins = loop_margins(loop)
    assert margins.stable_gain_range[0] == 0.0
    assert margins.stable_gain_range[1] == pytest.approx(4.0)
    assert margins.gain_margin_upper_db == pytest.approx(20 * math.log10(4.0))
    assert margins.gain_margin_upper_crossover_rad_s == pytest.approx(math.sqrt(2))
    assert margins.gain_margin_lower_db is None
    assert margins.reasons["gain_margin_lower_db"].startswith("infinite")
    gm, pm, *_ = control.stability_margins(loop)
    assert gm == pytest.approx(4.0)
    assert margins.phase_margin_deg == pytest.approx(pm, abs=1e-6)
    data = to_jsonable(margins.to_dict())
    json.dumps(data, allow_nan=False)
    assert data["stable_gain_range"] == [0.0, pytest.approx(4.0)]


def test_stable_gain_intervals_multiple():
    """An open-loop unstable plant stabilized in two separate gain intervals (zeros at
    −0.3 ± 3j, one pole at +0.37): both found, checked against brute-force root computation."""
    num, den = np.array([1.0, 0.6, 9.09]), np.array([1.0, 3.43, 3.28, 0.14, -0.7])
    intervals = stable_gain_intervals(control.tf(num, den))
    assert len(intervals) == 2
    assert intervals[0]["k_low"] == pytest.approx(0.7 / 9.09)  # D(0) + k N(0) = 0
    assert intervals[0]["omega_low"] == 0.0 and intervals[1]["k_high"] == math.inf
    for k in np.logspace(-3, 3, 601):
        brute = bool(np.all(np.roots(np.polyadd(den, k * num)).real < 0))
        inside = any(i["k_low"] < k < i["k_high"] for i in intervals)
        assert brute == inside, k
    margins = loop_margins(control.tf(num, den))
    assert not margins.stable and margins.stable_gain_range is None  # k = 1 in neither


def test_to_jsonable_maps_non_finite_and_complex():
    data = to_jsonable({"a": np.float64(np.inf), "b": 1 + 2j, "c": np.array([1.0, np.nan])})
    assert data == {"a": None, "b": [1.0, 2.0], "c": [1.0, None]}


def test_table_shows_summary_numbers(summary):
    table = format_stability_table(summary)
    pid, mpc, smc = summary["pid"], summary["mpc"], summary["smc"]
    for value in (
        pid["phase_margin_deg"],
        pid["gain_margin_lower_db"],
        pid["gain_crossover_rad_s"],
        pid["phase_crossover_rad_s"],
        pid["disk_margin"],
        mpc["spectral_radius"],
        mpc["hessian_condition_number"],
        mpc["paper_condition_number"],
        mpc["lyapunov_min_eigenvalue"],
        smc["reaching_time_exact"],
        smc["reaching_time_lyapunov_bound"],
        smc["reaching_time_measured"],
    ):
        # the package's one formatter, as a terminal shows it
        assert format_number(value, style="ascii") in table
    line = next(row for row in table.splitlines() if "gain margin upper" in row)
    assert line.split()[-2:] == ["inf", "dB"]
    for verdict in (pid["verdict"], mpc["verdict"], smc["verdict"]):
        assert verdict in table


def _by_gid(fig: Figure, gid: str):
    return [a for ax in fig.axes for a in ax.get_children() if a.get_gid() == gid]


def test_root_locus_figure_marks_k1_and_limit(analyses):
    fig = figures.root_locus_figure(analyses.pid.root_locus)
    assert isinstance(fig, Figure)
    (marker,) = _by_gid(fig, "k1-marker")
    points = np.sort_complex(marker.get_xdata() + 1j * marker.get_ydata())
    assert np.allclose(points, np.sort_complex(analyses.pid.margins.closed_loop_poles))
    (limit,) = _by_gid(fig, "k-low-marker")
    # at k_low two poles sit on the imaginary axis at ±j√(Ki/Kd)
    wpc = math.sqrt(analyses.pid.Ki / analyses.pid.Kd)
    ys = sorted(limit.get_ydata()[np.abs(limit.get_xdata()) < 1e-6])
    assert ys == pytest.approx([-wpc, wpc], rel=1e-6)
    assert len(_by_gid(fig, "locus")) == 3


def test_bode_figure_marks_margins(analyses):
    fig = figures.bode_figure(analyses.pid)
    m = analyses.pid.margins
    (pm,) = _by_gid(fig, "phase-margin")
    assert pm.get_xdata()[0] == pytest.approx(m.gain_crossover_rad_s)
    assert np.diff(pm.get_ydata())[0] == pytest.approx(m.phase_margin_deg)
    (gm,) = _by_gid(fig, "gain-margin-lower")
    assert gm.get_xdata()[0] == pytest.approx(math.sqrt(analyses.pid.Ki / analyses.pid.Kd))
    assert gm.get_ydata()[1] == pytest.approx(-m.gain_margin_lower_db)
    assert not _by_gid(fig, "gain-margin-upper")  # infinite: not drawn
    # the plotted phase crosses −180° at the phase crossover
    phase = analyses.pid.phase_deg
    crossing = np.interp(-180.0, phase, analyses.pid.omega)
    assert crossing == pytest.approx(m.phase_crossover_rad_s, rel=1e-2)


def test_nyquist_and_pole_zero_figures(analyses):
    fig = figures.nyquist_figure(analyses.pid)
    assert len(_by_gid(fig, "critical-point")) == 2
    gm = _by_gid(fig, "gain-margin-lower")[0]
    assert gm.get_xdata()[0] == pytest.approx(-1.0 / analyses.pid.margins.stable_gain_range[0])
    assert _by_gid(fig, "ms-circle")
    fig = figures.pole_zero_figure(analyses.pid, analyses.smc, analyses.mpc)
    assert len(fig.axes) == 3
    assert _by_gid(fig, "unit-circle")
    (mpc_poles,) = _by_gid(fig, "poles-mpc")
    radius = np.max(np.hypot(mpc_poles.get_xdata(), mpc_poles.get_ydata()))
    assert radius == pytest.approx(analyses.mpc.loop.spectral_radius)


@pytest.mark.parametrize("draw", ["bode_figure", "nyquist_figure"])
def test_figure_texts_write_negative_numbers_with_a_minus_sign(analyses, draw):
    fig = getattr(figures, draw)(analyses.pid)
    texts = [t.get_text() for t in fig.findobj(lambda a: hasattr(a, "get_text"))]
    texts += [line.get_label() for ax in fig.axes for line in ax.get_lines()]
    assert any("\u2212" in text for text in texts)  # the negative margins are there
    assert not [text for text in texts if re.search(r"(?<![\w.])-\d", text)]


def test_lyapunov_figures(analyses):
    fig = figures.mpc_lyapunov_figure(analyses.mpc)
    assert _by_gid(fig, "lyapunov-V") and _by_gid(fig, "value-function")
    fig = figures.smc_lyapunov_figure(analyses.smc)
    (exact,) = _by_gid(fig, "reaching-exact")
    assert exact.get_xdata()[0] == pytest.approx(analyses.smc.reaching_time_exact)
    (bound,) = _by_gid(fig, "reaching-bound")
    smc = analyses.smc
    assert bound.get_xdata()[0] == pytest.approx(abs(smc.s0) / smc.Ka)
    assert _by_gid(fig, "reaching-measured") and _by_gid(fig, "lyapunov-V")


def test_stability_figures_entry_point(analyses):
    figs = figures.stability_figures(analyses)
    assert set(figs) == {
        "root_locus",
        "bode",
        "nyquist",
        "pole_zero",
        "mpc_lyapunov",
        "smc_lyapunov",
    }
    assert all(isinstance(f, Figure) for f in figs.values())


def test_mpc_paper_dt_and_overweighted_design():
    """dt = "paper" reproduces 2.04e4 and still gets V(k) (plant step shrunk to divide Δt);
    α = 1.2 over-weights: the unconstrained closed loop leaves the unit circle and the same
    functions say so."""
    paper = float(load_table1()["stability"]["condition_number"])
    mpc = stability_summary(parse_config('[mpc]\ndt = "paper"\n'))["mpc"]
    assert mpc["hessian_condition_number"] == pytest.approx(paper, rel=1e-9)
    assert mpc["dt"] == pytest.approx(mpc["paper_dt"])
    assert mpc["lyapunov_trajectory_monotone"] and mpc["lyapunov_trajectory_max_error"] < 1e-9
    heavy = stability_summary(parse_config("[mpc]\nalpha = 1.2\n"))["mpc"]
    radius = max(math.hypot(re, im) for re, im in heavy["closed_loop_eigenvalues"])
    assert heavy["spectral_radius"] == pytest.approx(radius) and radius > 1.0
    assert not heavy["stable"] and not heavy["lyapunov_positive_definite"]
    assert heavy["lyapunov_min_eigenvalue"] < 0.0
    assert "UNSTABLE" in heavy["verdict"]
