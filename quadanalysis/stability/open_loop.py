"""Open-loop poles of the hover and 12-state linearizations (the paper's "highly unstable"
plant, Fig 3)."""

from __future__ import annotations

from typing import Any

import numpy as np

from quadanalysis.linear import full_system, hover_system
from quadanalysis.params import QuadParams
from quadanalysis.stability.loops import (
    _pairs,
)


# --------------------------------------------------------------------------- open loop
def open_loop_stability(params: QuadParams) -> dict[str, Any]:
    """Poles of the hover linearization (eq. (18)) and of the 12-state linearization at hover.

    Parameters
    ----------
    params : QuadParams

    Returns
    -------
    dict
        ``poles`` (hover model, [re, im] pairs, rad/s), ``full_poles`` (12-state),
        ``geometric_multiplicity`` of the eigenvalue 0 for each, ``asymptotically_stable``,
        ``marginally_stable`` (False: Jordan blocks, polynomial growth), the free drift
        ``drift_per_newton_m_s2`` = 1/(2 m) (z − z0 = −δU1·t²/(2 m) under a thrust imbalance
        δU1, N) and a ``verdict`` sentence.
    """
    hover = hover_system(params, "z")
    full = full_system(params)
    result: dict[str, Any] = {}
    for key, system in (("poles", hover), ("full_poles", full)):
        a = np.asarray(system.A, dtype=float)
        eig = np.linalg.eigvals(a)
        result[key] = _pairs(eig)
        zero = np.abs(eig) < 1e-9
        geometric = int(a.shape[0] - np.linalg.matrix_rank(a)) if zero.any() else 0
        result[f"{'hover' if key == 'poles' else 'full'}_zero_pole_count"] = int(zero.sum())
        result[f"{'hover' if key == 'poles' else 'full'}_geometric_multiplicity"] = geometric
    eig_all = np.concatenate([np.linalg.eigvals(hover.A), np.linalg.eigvals(full.A)])
    result["asymptotically_stable"] = bool(np.all(eig_all.real < 0.0))
    result["marginally_stable"] = bool(
        np.all(eig_all.real <= 0.0)
        and result["hover_geometric_multiplicity"] == result["hover_zero_pole_count"]
        and result["full_geometric_multiplicity"] == result["full_zero_pole_count"]
    )
    result["drift_per_newton_m_s2"] = 1.0 / (2.0 * params.m)
    result["verdict"] = (
        "Open loop is a double integrator: both hover poles (and all 12 poles of the full "
        "linearization) are at s = 0 with Jordan blocks, so it is not asymptotically (nor "
        "marginally) stable; any thrust imbalance dU1 gives z - z0 = -dU1 t^2/(2 m), "
        f"{result['drift_per_newton_m_s2']:.4g} m/s^2 per newton, unbounded."
    )
    return result
