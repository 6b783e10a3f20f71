"""The paper's scenarios, named in one place (DESIGN.md section 6).

The paper gives no times; these are ours:

* ``open-loop`` (Fig 3): the hover model from rest with constant U1 — free fall (U1 = 0) and
  ±10 % of the hover thrust — for 5 s.
* ``step`` (Figs 4-6): a 1 m climb (z_d = −1 m from t = 0) over 20 s.
* ``trapezoid`` (Figs 7-9): 0 → 5 m of altitude at 1 m/s from t = 2 s, 10 s hold, back down at
  1 m/s (corners at 2, 7, 17, 22 s), 30 s in all.
* ``sine`` (a second tracking case): altitude 1 − cos(2π t/10) m (0 to 2 m, period 10 s), which
  starts at rest on the reference, 30 s.

Sample times are the controllers' own (PID and SMC 1 ms, quasi-continuous like the paper's
Simulink model; MPC 0.05 s); the plant step is 1 ms. The paper's figures run without thrust
limits; every scenario runs with them too (``saturate=True``).

This module only *defines* the scenarios; :mod:`quadanalysis.runs` runs them (the one run
path) and :mod:`quadanalysis.run_metrics` measures the runs. The older functions
``run_scenario``, ``run_open_loop``, ``open_loop_runs``, ``result_metrics`` and
``plant_step_for`` are still importable from here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from quadanalysis.references import Reference, Sinusoid, Step, Trapezoid

__all__ = [
    "Scenario",
    "SCENARIOS",
    "SCENARIO_NAMES",
    "OPEN_LOOP_THRUST_FRACTIONS",
    "get_scenario",
]


@dataclass(frozen=True)
class Scenario:
    """A named closed-loop or open-loop experiment.

    Attributes
    ----------
    name : str
    duration : float
        s.
    reference : Reference
        z_d (m, down) and its derivatives.
    kind : {"step", "tracking", "open-loop"}
        Which metrics apply.
    figures : dict
        Paper figure number per controller ("pid" → 4, ...).
    description : str
    """

    name: str
    duration: float
    reference: Reference
    kind: str
    figures: dict[str, int]
    description: str

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "duration": self.duration,
            "reference": self.reference.to_dict(),
            "kind": self.kind,
            "figures": dict(self.figures),
            "description": self.description,
        }


SCENARIOS: dict[str, Scenario] = {
    "step": Scenario(
        name="step",
        duration=20.0,
        reference=Step(final=-1.0),
        kind="step",
        figures={"pid": 4, "mpc": 5, "smc": 6},
        description="1 m climb from hover at rest, 20 s (Figs 4-6)",
    ),
    "trapezoid": Scenario(
        name="trapezoid",
        duration=30.0,
        reference=Trapezoid(target=-5.0, rate=1.0, t_start=2.0, hold=10.0),
        kind="tracking",
        figures={"pid": 7, "mpc": 8, "smc": 9},
        description="0 to 5 m at 1 m/s, 10 s hold, back down at 1 m/s, 30 s (Figs 7-9)",
    ),
    "sine": Scenario(
        name="sine",
        duration=30.0,
        reference=Sinusoid(amplitude=1.0, period=10.0, offset=-1.0, phase=math.pi / 2),
        kind="tracking",
        figures={},
        description="altitude 1 - cos(2 pi t / 10 s) m, 30 s (a second tracking case)",
    ),
    "open-loop": Scenario(
        name="open-loop",
        duration=5.0,
        reference=Step(final=0.0),
        kind="open-loop",
        figures={"open-loop": 3},
        description="hover model from rest with constant thrust, 5 s (Fig 3)",
    ),
}
SCENARIO_NAMES: tuple[str, ...] = tuple(SCENARIOS)

#: U1 as a fraction of the hover thrust m g for the Fig 3 runs (free fall, −10 %, +10 %).
OPEN_LOOP_THRUST_FRACTIONS: dict[str, float] = {
    "free fall (U1 = 0)": 0.0,
    "U1 = 0.9 m g": 0.9,
    "U1 = 1.1 m g": 1.1,
}


def get_scenario(name: str) -> Scenario:
    """The scenario called ``name``; ValueError naming the allowed ones otherwise.

    Examples
    --------
    >>> step = get_scenario("step")
    >>> step.duration, step.kind, step.reference(0.0)
    (20.0, 'step', (-1.0, 0.0, 0.0))
    >>> get_scenario("ramp")
    Traceback (most recent call last):
    ...
    ValueError: scenario='ramp' is unknown (allowed: step, trapezoid, sine, open-loop)
    """
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ValueError(
            f"scenario={name!r} is unknown (allowed: {', '.join(SCENARIO_NAMES)})"
        ) from None


#: Older names, kept working: they live in the run path and the run metrics now.
_MOVED = {
    "run_scenario": "quadanalysis.runs",
    "run_open_loop": "quadanalysis.runs",
    "open_loop_runs": "quadanalysis.runs",
    "plant_step_for": "quadanalysis.runs",
    "result_metrics": "quadanalysis.run_metrics",
    "LAG_SEARCH_STEP": "quadanalysis.run_metrics",
    "MAX_LAG": "quadanalysis.run_metrics",
}


def __getattr__(name: str) -> Any:
    if name in _MOVED:
        import importlib

        return getattr(importlib.import_module(_MOVED[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
