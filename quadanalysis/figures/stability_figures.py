"""Figures of the stability evidence (DESIGN.md section 7), plotting only.

Every function takes objects computed by :mod:`quadanalysis.stability` and returns a
:class:`matplotlib.figure.Figure` built without ``pyplot`` (Agg canvas, fixed style from
:mod:`quadanalysis.figures.style`). The marked artists carry a ``gid`` (for example
``"k1-marker"`` on the root locus) so that tests and the report can find them.

:func:`stability_figures` is the report's entry point: it draws every figure of one
:class:`~quadanalysis.stability.StabilityEvidence` (computed once by the study).
"""

from __future__ import annotations

import math

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from quadanalysis.controllers.registry import REGISTRY
from quadanalysis.figures.style import (
    FIGURE_WIDTH,
    FigureRecipe,
    figure_legend,
    new_figure,
    sized,
    style_context,
)
from quadanalysis.stability import (
    MPCStability,
    PIDStability,
    RootLocusData,
    SMCStability,
    StabilityEvidence,
)

__all__ = [
    "root_locus_figure",
    "bode_figure",
    "nyquist_figure",
    "pole_zero_figure",
    "mpc_lyapunov_figure",
    "smc_lyapunov_figure",
    "stability_figure_recipes",
    "stability_figures",
]

_POLE = {"marker": "x", "color": "black", "markersize": 8, "linestyle": "none"}
_ZERO = {
    "marker": "o",
    "markerfacecolor": "none",
    "color": "black",
    "markersize": 7,
    "linestyle": "none",
}
# markers and limits in colours no controller uses; each loop in its controller's colour
_MARK = "#000000"
_LIMIT = "#ff7f0e"
_PID = REGISTRY["pid"].colour
_MPC = REGISTRY["mpc"].colour
_SMC = REGISTRY["smc"].colour


def _minus(number: str) -> str:
    """A formatted number with the typographic minus sign (as on the axes), not a hyphen."""
    return number.replace("-", "\u2212")


def _axis_lines(ax: Axes) -> None:
    ax.axhline(0.0, color="0.5", linewidth=0.8)
    ax.axvline(0.0, color="0.5", linewidth=0.8)


@sized(FIGURE_WIDTH, 5.0)
def root_locus_figure(data: RootLocusData, title: str | None = None) -> Figure:
    """Root locus of k·L with the Table 1 point k = 1 and the stability limits marked.

    Parameters
    ----------
    data : RootLocusData
        From :func:`quadanalysis.stability.root_locus_data`.
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
        Artists with gid ``"locus"`` (branches), ``"open-loop-poles"``, ``"open-loop-zeros"``,
        ``"k1-marker"`` (closed-loop poles at k = 1), ``"k-low-marker"`` /
        ``"k-high-marker"`` (poles on the imaginary axis at the limits).
    """
    with style_context():
        fig = new_figure(*root_locus_figure.figure_size)
        ax = fig.add_subplot()
        _axis_lines(ax)
        loci = np.asarray(data.loci)
        for branch in range(loci.shape[1]):
            (line,) = ax.plot(
                loci[:, branch].real,
                loci[:, branch].imag,
                color=_PID,
                linewidth=1.2,
                label="PID closed-loop poles, k from 10⁻⁴ to 10³" if branch == 0 else None,
            )
            line.set_gid("locus")
        (poles,) = ax.plot(
            data.open_loop_poles.real, data.open_loop_poles.imag, label="open-loop poles", **_POLE
        )
        poles.set_gid("open-loop-poles")
        if data.open_loop_zeros.size:
            (zeros,) = ax.plot(
                data.open_loop_zeros.real,
                data.open_loop_zeros.imag,
                label="open-loop zeros",
                **_ZERO,
            )
            zeros.set_gid("open-loop-zeros")
        (k1,) = ax.plot(
            data.operating_poles.real,
            data.operating_poles.imag,
            marker="s",
            color=_MARK,
            markersize=7,
            linestyle="none",
            label="k = 1 (Table 1 gains)",
        )
        k1.set_gid("k1-marker")
        text = "stable for all k" if data.stable_gain_range is None else None
        if data.stable_gain_range is not None:
            k_low, k_high = data.stable_gain_range
            high = "∞" if k_high == math.inf else f"{k_high:.4g}"
            text = f"stable for {k_low:.4g} < k < {high}"
            for key, k in (("low", k_low), ("high", k_high)):
                if key in data.boundary_poles:
                    points = data.boundary_poles[key]
                    (mark,) = ax.plot(
                        points.real,
                        points.imag,
                        marker="D",
                        color=_LIMIT,
                        markersize=6,
                        linestyle="none",
                        label=f"k = {k:.4g} (stability limit)",
                    )
                    mark.set_gid(f"k-{key}-marker")
        else:
            text = "k = 1 is unstable"
        features = np.concatenate(
            [data.operating_poles, data.open_loop_zeros, data.open_loop_poles]
            + list(data.boundary_poles.values())
        )
        span = max(1.0, float(np.max(np.abs(features)))) * 1.3
        ax.set_xlim(-span, 0.35 * span)
        ax.set_ylim(-0.7 * span, 0.7 * span)
        ax.set_xlabel("real part (1/s)")
        ax.set_ylabel("imaginary part (rad/s)")
        ax.set_title(title or f"Root locus of k·L(s); {text}")
        figure_legend(fig, ncols=2)
    return fig


@sized(FIGURE_WIDTH, 5.6)
def bode_figure(pid: PIDStability, title: str | None = None) -> Figure:
    """Bode plot of L(jω) with the gain and phase crossovers and the margins marked.

    Parameters
    ----------
    pid : PIDStability
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
        Two axes (magnitude in dB, phase in deg); artists with gid ``"bode-magnitude"``,
        ``"bode-phase"``, ``"phase-margin"`` (at the gain crossover), ``"gain-margin-lower"``
        / ``"gain-margin-upper"`` (at the phase crossovers of finite margins).
    """
    m = pid.margins
    with style_context():
        fig = new_figure(*bode_figure.figure_size)
        mag, pha = fig.subplots(2, 1, sharex=True)
        (line,) = mag.semilogx(pid.omega, pid.magnitude_db, color=_PID, label="PID loop L(jω)")
        line.set_gid("bode-magnitude")
        mag.axhline(0.0, color="0.4", linewidth=0.8, linestyle="--")
        (line,) = pha.semilogx(pid.omega, pid.phase_deg, color=_PID)
        line.set_gid("bode-phase")
        pha.axhline(-180.0, color="0.4", linewidth=0.8, linestyle="--")
        if m.gain_crossover_rad_s is not None and m.phase_margin_deg is not None:
            w = m.gain_crossover_rad_s
            for ax in (mag, pha):
                ax.axvline(w, color=_MARK, linewidth=0.8, linestyle=":")
            (pm,) = pha.plot(
                [w, w],
                [-180.0, -180.0 + m.phase_margin_deg],
                color=_MARK,
                linewidth=2.5,
                label=f"phase margin {m.phase_margin_deg:.1f}° at {w:.3g} rad/s",
            )
            pm.set_gid("phase-margin")
        for side, db, w in (
            ("lower", m.gain_margin_lower_db, m.gain_margin_lower_crossover_rad_s),
            ("upper", m.gain_margin_upper_db, m.gain_margin_upper_crossover_rad_s),
        ):
            if db is None or w is None or w <= 0.0:
                continue
            for ax in (mag, pha):
                ax.axvline(w, color=_LIMIT, linewidth=0.8, linestyle=":")
            # at the phase crossover |L| = 1/k, i.e. −db in dB: the bar spans 0 dB to |L|
            (gm,) = mag.plot(
                [w, w],
                [0.0, -db],
                color=_LIMIT,
                linewidth=2.5,
                label=f"{side} gain margin {_minus(f'{db:+.1f}')} dB at {w:.3g} rad/s",
            )
            gm.set_gid(f"gain-margin-{side}")
        if m.gain_margin_upper_db is None and m.stable:
            mag.plot([], [], " ", label="upper gain margin: infinite")
        mag.set_ylabel("|L(jω)| (dB)")
        pha.set_ylabel("∠L(jω) (deg)")
        pha.set_xlabel("frequency ω (rad/s)")
        figure_legend(fig, ncols=2)
        mag.set_title(
            title or f"Bode plot of the PID loop (Kp {pid.Kp:g}, Ki {pid.Ki:g}, Kd {pid.Kd:g})"
        )
    return fig


@sized(FIGURE_WIDTH, 4.2)
def nyquist_figure(pid: PIDStability, title: str | None = None) -> Figure:
    """Nyquist curve of L with −1, the lower gain margin crossing and the 1/Ms circle.

    Parameters
    ----------
    pid : PIDStability
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
        Two axes: a wide view (showing the real-axis crossing −1/k_low) and a zoom around −1.
        Artists with gid ``"nyquist"``, ``"critical-point"``, ``"gain-margin-lower"``,
        ``"ms-circle"``, ``"unit-circle"``.
    """
    m = pid.margins
    curve = np.asarray(pid.nyquist_curve)
    with style_context():
        fig = new_figure(*nyquist_figure.figure_size)
        wide, zoom = fig.subplots(1, 2)
        theta = np.linspace(0.0, 2.0 * np.pi, 361)
        crossing = None
        if m.stable_gain_range is not None and m.stable_gain_range[0] > 0.0:
            crossing = -1.0 / m.stable_gain_range[0]
        for ax in (wide, zoom):
            _axis_lines(ax)
            (line,) = ax.plot(curve.real, curve.imag, color=_PID, label="PID L(jω), ω > 0")
            line.set_gid("nyquist")
            ax.plot(curve.real, -curve.imag, color=_PID, linestyle="--", linewidth=0.9,
                    label="mirror, ω < 0")  # fmt: skip
            (crit,) = ax.plot([-1.0], [0.0], marker="+", color=_LIMIT, markersize=12,
                              markeredgewidth=2, linestyle="none", label="−1")  # fmt: skip
            crit.set_gid("critical-point")
            if crossing is not None:
                (gm,) = ax.plot(
                    [crossing],
                    [0.0],
                    marker="D",
                    color=_LIMIT,
                    linestyle="none",
                    label=f"−1/k_low = {_minus(f'{crossing:.3g}')} (lower gain margin)",
                )
                gm.set_gid("gain-margin-lower")
            ax.set_xlabel("Re L")
            ax.set_ylabel("Im L")
        if m.sensitivity_peak is not None:
            radius = 1.0 / m.sensitivity_peak
            (circle,) = zoom.plot(
                -1.0 + radius * np.cos(theta),
                radius * np.sin(theta),
                color=_LIMIT,
                linewidth=0.8,
                label=f"|1 + L| = 1/Ms (Ms = {m.sensitivity_peak:.3g})",
            )
            circle.set_gid("ms-circle")
        (unit,) = zoom.plot(np.cos(theta), np.sin(theta), color="0.5", linewidth=0.7,
                            linestyle=":", label="|L| = 1")  # fmt: skip
        unit.set_gid("unit-circle")
        extent = 1.6 * abs(crossing) if crossing is not None else 5.0
        wide.set_xlim(-extent, 0.4 * extent)
        wide.set_ylim(-0.7 * extent, 0.7 * extent)
        zoom.set_xlim(-3.0, 1.5)
        zoom.set_ylim(-2.25, 2.25)
        zoom.set_aspect("equal", adjustable="box")
        wide.set_title(title or f"Nyquist: {m.nyquist_encirclements} encirclements of −1")
        zoom.set_title("zoom around −1")
        figure_legend(fig, ncols=3)
    return fig


@sized(FIGURE_WIDTH, 3.4)
def pole_zero_figure(pid: PIDStability, smc: SMCStability, mpc: MPCStability) -> Figure:
    """Closed-loop pole-zero maps: PID (continuous), SMC boundary layer (continuous), MPC
    (discrete, with the unit circle).

    Parameters
    ----------
    pid : PIDStability
    smc : SMCStability
    mpc : MPCStability

    Returns
    -------
    matplotlib.figure.Figure
        Three axes; poles have gid ``"poles-pid"``, ``"poles-smc"``, ``"poles-mpc"``, the
        unit circle ``"unit-circle"``.
    """
    panels = (
        ("pid", "PID, T(s)", pid.margins.closed_loop_poles, pid.margins.closed_loop_zeros),
        (
            "smc",
            f"SMC ({smc.switching}): the loop near s = 0",
            smc.law_margins.closed_loop_poles,
            smc.law_margins.closed_loop_zeros,
        ),
        ("mpc", f"MPC, Δt = {mpc.design.dt:.3g} s", mpc.loop.eigenvalues, mpc.closed_loop_zeros),
    )
    with style_context():
        fig = new_figure(*pole_zero_figure.figure_size)
        axes = fig.subplots(1, 3)
        for ax, (key, title, poles, zeros) in zip(axes, panels, strict=True):
            _axis_lines(ax)
            poles = np.asarray(poles, dtype=complex)
            zeros = np.asarray(zeros, dtype=complex)
            colour = {"pid": _PID, "smc": _SMC, "mpc": _MPC}[key]
            (p,) = ax.plot(poles.real, poles.imag, label="poles", **{**_POLE, "color": colour})
            p.set_gid(f"poles-{key}")
            if zeros.size:
                (z,) = ax.plot(zeros.real, zeros.imag, label="zeros", **{**_ZERO, "color": colour})
                z.set_gid(f"zeros-{key}")
            if key == "mpc":
                theta = np.linspace(0.0, 2.0 * np.pi, 361)
                (unit,) = ax.plot(np.cos(theta), np.sin(theta), color="0.4", linewidth=0.8,
                                  label="unit circle")  # fmt: skip
                unit.set_gid("unit-circle")
                ax.set_aspect("equal", adjustable="datalim")
                ax.set_xlabel("Re z")
                ax.set_ylabel("Im z")
                ax.set_title(f"{title}\nρ = {mpc.loop.spectral_radius:.4f}")
            else:
                values = np.concatenate([poles, zeros])
                span = max(1.0, float(np.max(np.abs(values)))) * 1.2
                ax.set_xlim(-span, 0.25 * span)
                ax.set_ylim(-0.5 * span, 0.5 * span)
                ax.set_xlabel("Re s (1/s)")
                ax.set_ylabel("Im s (rad/s)")
                ax.set_title(title)
        figure_legend(fig, ncols=3)
    return fig


@sized(FIGURE_WIDTH, 4.0)
def mpc_lyapunov_figure(mpc: MPCStability) -> Figure:
    """V(k) = x̃ᵀ P x̃ along the MPC step run, with the optimal cost J*(k) of eq. (20).

    Parameters
    ----------
    mpc : MPCStability
        With a ``trajectory`` (``mpc_stability(simulate_step=True)``).

    Returns
    -------
    matplotlib.figure.Figure
        Artists with gid ``"lyapunov-V"`` and ``"value-function"``.
    """
    if mpc.trajectory is None:
        raise ValueError("mpc has no simulated trajectory: use mpc_stability(simulate_step=True)")
    traj = mpc.trajectory
    with style_context():
        fig = new_figure(*mpc_lyapunov_figure.figure_size)
        ax = fig.add_subplot()
        positive = traj["V"] > 0.0
        (v,) = ax.semilogy(traj["k"][positive], traj["V"][positive], color=_MPC,
                           label="V(k) = x̃ᵀPx̃ (discrete Lyapunov, Q = I)")  # fmt: skip
        v.set_gid("lyapunov-V")
        jv = traj["value_function"]
        (j,) = ax.semilogy(traj["k"][jv > 0], jv[jv > 0], color="black", linestyle="--",
                           label="J*(k), optimal cost of eq. (20)")  # fmt: skip
        j.set_gid("value-function")
        ax.set_xlabel(f"sample k (Δt = {mpc.design.dt:.3g} s)")
        ax.set_ylabel("V, J* (m², log scale)")
        ax.set_title("MPC step: Lyapunov function along the closed loop")
        figure_legend(fig, ncols=2)
    return fig


@sized(FIGURE_WIDTH, 4.0)
def smc_lyapunov_figure(smc: SMCStability) -> Figure:
    """V(t) = s²/2 along the SMC step run against the comparison solution and the reaching
    times (bound and measured).

    Parameters
    ----------
    smc : SMCStability

    Returns
    -------
    matplotlib.figure.Figure
        Artists with gid ``"lyapunov-V"``, ``"comparison"``, ``"reaching-bound"``,
        ``"reaching-measured"``.
    """
    with style_context():
        fig = new_figure(*smc_lyapunov_figure.figure_size)
        ax = fig.add_subplot()
        horizon = 1.2 * max(smc.reaching_time_lyapunov_bound, smc.reaching_time_exact)
        end = min(smc.t.size, int(np.searchsorted(smc.t, horizon)) + 1)
        (v,) = ax.plot(smc.t[:end], smc.V[:end], color=_SMC, label="V = s²/2 (simulated)")
        v.set_gid("lyapunov-V")
        (c,) = ax.plot(smc.t[:end], smc.V_comparison[:end], color="black", linestyle="--",
                       linewidth=1.0, label="ṡ = −Kb s − Ka sgn s from s0")  # fmt: skip
        c.set_gid("comparison")
        exact = ax.axvline(smc.reaching_time_exact, color=_LIMIT, linestyle=":",
                           label=f"exact nominal time ln(1 + Kb|s0|/Ka)/Kb = "
                           f"{smc.reaching_time_exact:.4f} s")  # fmt: skip
        exact.set_gid("reaching-exact")
        bound = ax.axvline(smc.reaching_time_lyapunov_bound, color="0.35", linestyle="--",
                           label=f"Lyapunov bound |s0|/Ka = "
                           f"{smc.reaching_time_lyapunov_bound:.4f} s")  # fmt: skip
        bound.set_gid("reaching-bound")
        if smc.reaching_time_measured is not None:
            measured = ax.axvline(smc.reaching_time_measured, color="black", linestyle="-.",
                                  label=f"measured {smc.reaching_time_measured:.4f} s")  # fmt: skip
            measured.set_gid("reaching-measured")
        ax.set_xlabel("time t (s)")
        ax.set_ylabel("V = s²/2 (m²/s²)")
        ax.set_title(f"SMC reaching phase ({smc.switching}): V̇ ≤ −Ka|s| until s = 0")
        figure_legend(fig, ncols=2)
    return fig


def stability_figure_recipes(evidence: StabilityEvidence) -> dict[str, FigureRecipe]:
    """How to draw every stability figure of ``evidence``, keyed by a stable name; nothing is
    drawn (each recipe builds its figure when called, on whichever process renders it).

    Parameters
    ----------
    evidence : StabilityEvidence
        From :func:`quadanalysis.stability.stability_evidence`.

    Returns
    -------
    dict of str to FigureRecipe
        ``root_locus``, ``bode``, ``nyquist``, ``mpc_lyapunov``, ``smc_lyapunov``,
        ``pole_zero`` (those whose controller has evidence), in the report's order.
    """
    pid = evidence.controllers.get("pid")
    mpc = evidence.controllers.get("mpc")
    smc = evidence.controllers.get("smc")
    out: dict[str, FigureRecipe] = {}
    # in the order the report shows them, which numbers them; each recipe holds only the
    # evidence its figure plots (what a worker is sent)
    if pid is not None:
        out["root_locus"] = FigureRecipe(root_locus_figure, (pid.root_locus,))
        out["bode"] = FigureRecipe(bode_figure, (pid,))
        out["nyquist"] = FigureRecipe(nyquist_figure, (pid,))
    if mpc is not None:
        out["mpc_lyapunov"] = FigureRecipe(mpc_lyapunov_figure, (mpc,))
    if smc is not None:
        out["smc_lyapunov"] = FigureRecipe(smc_lyapunov_figure, (smc,))
    if pid is not None and smc is not None and mpc is not None:
        out["pole_zero"] = FigureRecipe(pole_zero_figure, (pid, smc, mpc))
    return out


def stability_figures(evidence: StabilityEvidence) -> dict[str, Figure]:
    """Every stability figure of ``evidence``, keyed by a stable name, built now.

    Parameters
    ----------
    evidence : StabilityEvidence
        From :func:`quadanalysis.stability.stability_evidence`.

    Returns
    -------
    dict of str to Figure
        The figures of :func:`stability_figure_recipes`, in its order.
    """
    return {name: recipe() for name, recipe in stability_figure_recipes(evidence).items()}
