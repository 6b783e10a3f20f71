"""How the verdicts depend on the assumptions we had to make: the claims judged again with the
MPC sample time, the vehicle preset or the SMC switching function changed, one at a time.

The paper states neither its MPC sample time, nor its vehicle, nor how its sgn switching was
sampled; our choices (:data:`DEFAULTS`: Δt = 0.05 s, the OS4, sgn) are assumptions. Each
variant recomputes only what it changes — the step and trapezoid runs of the controllers whose
setting differs, their stability evidence, and for a new vehicle everything the claims read —
and re-evaluates the claims on the study's results with those parts replaced. The robustness
campaign is not rerun for a variant (it would cost more than the rest of the report), so the
claims that read it are shown as not rerun, never as flips.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Mapping
from dataclasses import replace
from typing import Any

from quadanalysis.controllers.registry import PAPER_CONTROLLERS, REGISTRY
from quadanalysis.paper import evaluate_claims
from quadanalysis.params import QuadParams
from quadanalysis.runs import Runner
from quadanalysis.settings import Settings
from quadanalysis.verdicts import verdicts_differ

__all__ = [
    "DIMENSIONS",
    "Variant",
    "variants",
    "variant_job",
    "merge_variant",
    "run_variants",
    "sensitivity_table",
]

#: The assumptions varied: dimension → (what it is, its values).
DIMENSIONS: dict[str, tuple[str, tuple[Any, ...]]] = {
    "mpc_dt": ("MPC sample time Δt", (0.02, 0.05, "paper")),
    "preset": ("vehicle preset", ("os4", "os4-ii", "luukkonen-2011")),
    "switching": ("SMC switching function", ("sgn", "sat", "tanh")),
}

#: The scenarios the claims read.
_SCENARIOS = ("step", "trapezoid")


class Variant(dict):
    """One variant: ``dimension``, ``value``, ``label`` and ``controllers`` (those it changes;
    all for a vehicle)."""


def _current(settings: Settings, dimension: str) -> Any:
    if dimension == "mpc_dt":
        return settings.controllers["mpc"].dt
    if dimension == "preset":
        return settings.vehicle_preset
    return settings.controllers["smc"].switching


def _label(dimension: str, value: Any) -> str:
    if dimension == "mpc_dt":
        return "Δt = “paper”" if value == "paper" else f"Δt = {value:g} s"
    return str(value)


def variants(settings: Settings) -> list[Variant]:
    """Every variant of :data:`DIMENSIONS` that differs from ``settings``."""
    out = []
    for dimension, (_what, values) in DIMENSIONS.items():
        for value in values:
            if value == _current(settings, dimension):
                continue
            controllers = {"mpc_dt": ("mpc",), "switching": ("smc",)}.get(
                dimension, PAPER_CONTROLLERS
            )
            out.append(Variant(dimension=dimension, value=value, label=_label(dimension, value),
                               controllers=tuple(controllers)))  # fmt: skip
    return out


def _settings(settings: Settings, variant: Mapping[str, Any]) -> Settings:
    dimension, value = variant["dimension"], variant["value"]
    if dimension == "preset":
        return replace(settings, vehicle=QuadParams.preset(value), vehicle_preset=value)
    name, key = ("mpc", "dt") if dimension == "mpc_dt" else ("smc", "switching")
    controllers = dict(settings.controllers)
    controllers[name] = replace(controllers[name], **{key: value})
    return replace(settings, controllers=controllers)


def variant_job(settings: Settings, variant: Mapping[str, Any]) -> dict[str, Any]:
    """What one variant changes in the study's results (picklable: runs in a worker).

    Returns
    -------
    dict
        ``scenarios`` (step and trapezoid records of the changed controllers),
        ``stability`` (their evidence, and the open loop for a new vehicle), and for a new
        vehicle ``open_loop`` (the free fall) and ``parameters``.
    """
    from quadanalysis.stability.loops import loop_margins
    from quadanalysis.stability.open_loop import open_loop_stability
    from quadanalysis.stability.pid import pid_loop
    from quadanalysis.study import _open_loop_entry, _parameters, _record

    changed = _settings(settings, variant)
    runner = Runner(changed)
    out: dict[str, Any] = {"scenarios": {s: {} for s in _SCENARIOS}, "stability": {}}
    for name in variant["controllers"]:
        for scenario in _SCENARIOS:
            try:
                out["scenarios"][scenario][name] = _record(runner.run(name, scenario)).to_dict()
            except Exception as error:  # a variant that cannot run is shown, never a crash
                out["scenarios"][scenario][name] = {"status": "failed", "error": str(error)}
        if name == "pid":
            # the claims read the PID loop's stability and poles only: its margins, without
            # the root locus, Bode and Nyquist data the figures need
            law = runner.controller("pid")
            margins = loop_margins(pid_loop(changed.vehicle, law.Kp, law.Ki, law.Kd))
            out["stability"][name] = margins.to_dict()
            continue
        evidence = REGISTRY[name].analyse(runner)
        if evidence is not None:
            out["stability"][name] = evidence.to_dict()
    if variant["dimension"] == "preset":
        from quadanalysis.stability.evidence import to_jsonable

        out["stability"]["open_loop"] = to_jsonable(open_loop_stability(changed.vehicle))
        out["stability"]["mass_kg"] = changed.vehicle.m
        fall = runner.open_loop(0.0)
        out["open_loop"] = {"free_fall": _open_loop_entry("free fall", fall)}
        out["parameters"] = _parameters(changed)
    from quadanalysis.stability.evidence import to_jsonable

    return to_jsonable(out)


def merge_variant(data: Mapping[str, Any], part: Mapping[str, Any]) -> dict[str, Any]:
    """The study's results with what a variant changed put in (robustness left out)."""
    merged = copy.deepcopy({k: v for k, v in data.items() if k not in ("claims", "robustness")})
    for scenario, group in part.get("scenarios", {}).items():
        merged.setdefault("scenarios", {}).setdefault(scenario, {}).update(group)
    stability = merged.get("stability") or {}
    stability.update(part.get("stability", {}))
    merged["stability"] = stability
    if "open_loop" in part:
        merged["open_loop"] = {**(merged.get("open_loop") or {}), **part["open_loop"]}
    if "parameters" in part:
        merged["parameters"] = part["parameters"]
    merged["robustness"] = None
    return merged


def _reads_robustness(claim: Mapping[str, Any]) -> bool:
    return any("robustness." in criterion["expression"] for criterion in claim["criteria"])


def sensitivity_table(
    settings: Settings,
    data: Mapping[str, Any],
    claims: list[dict[str, Any]],
    parts: Mapping[str, Mapping[str, Any]],
) -> dict[str, Any]:
    """The verdict of every claim under every variant, with the flips.

    Parameters
    ----------
    settings : Settings
        The study's.
    data : mapping
        The study's results (``results.json`` without the figures).
    claims : list of dict
        The study's claims (:func:`quadanalysis.paper.evaluate_claims`).
    parts : mapping
        Variant label → :func:`variant_job` result.

    Returns
    -------
    dict
        ``dimensions`` (dimension → {what, values: [{label, value, default}]}), ``rows`` (per
        claim: ``id``, ``quote``, ``default`` (its verdict), ``cells`` (variant label →
        verdict, or None when not rerun), ``flips`` (variant labels where the verdict
        differs from the default)), ``flips`` (count), ``not_rerun`` (claim ids that read
        the robustness study) and ``notes`` (variant label → what failed, if anything).
    """
    by_variant: dict[str, dict[str, dict[str, Any]]] = {}
    notes: dict[str, str] = {}
    for label, part in parts.items():
        if "error" in part:
            notes[label] = part["error"]
            continue
        evaluated = evaluate_claims(merge_variant(data, part))
        by_variant[label] = {c["id"]: c for c in evaluated}
    dimensions: dict[str, Any] = {}
    for dimension, (what, values) in DIMENSIONS.items():
        current = _current(settings, dimension)
        dimensions[dimension] = {
            "what": what,
            "values": [
                {"label": _label(dimension, v), "value": v, "default": v == current} for v in values
            ]
            + (
                []
                if current in values
                else [{"label": _label(dimension, current), "value": current, "default": True}]
            ),
        }
    rows = []
    not_rerun = []
    total = 0
    for claim in claims:
        skip = _reads_robustness(claim)
        if skip:
            not_rerun.append(claim["id"])
        cells: dict[str, Any] = {}
        evidence: dict[str, str] = {}
        for dimension in dimensions.values():
            for value in dimension["values"]:
                label = value["label"]
                if value["default"]:
                    cells[label] = claim["verdict"]
                elif skip or label not in by_variant:
                    cells[label] = None
                else:
                    other = by_variant[label][claim["id"]]
                    cells[label] = other["verdict"]
                    if verdicts_differ(claim["verdict"], other["verdict"]):
                        evidence[label] = other["evidence"]
        flips = sorted(evidence, key=list(cells).index)
        total += len(flips)
        rows.append({"id": claim["id"], "quote": claim["quote"], "default": claim["verdict"],
                     "cells": cells, "flips": flips, "evidence": evidence})  # fmt: skip
    return {"dimensions": dimensions, "rows": rows, "flips": total, "not_rerun": not_rerun,
            "notes": notes}  # fmt: skip


def run_variants(
    settings: Settings, submit: Callable[..., Any] | None = None
) -> dict[str, Callable[[], dict[str, Any]]]:
    """Start every variant: with ``submit`` (an executor's) on the workers, else lazily here.

    Returns
    -------
    dict
        Variant label → a function returning its :func:`variant_job` result (or
        ``{"error": ...}``).
    """
    out: dict[str, Callable[[], dict[str, Any]]] = {}
    for variant in variants(settings):
        if submit is not None:
            future = submit(variant_job, settings, dict(variant))
            out[variant["label"]] = lambda f=future: _safe(f.result)
        else:
            out[variant["label"]] = lambda v=dict(variant): _safe(lambda: variant_job(settings, v))
    return out


def _safe(compute: Callable[[], dict[str, Any]]) -> dict[str, Any]:
    try:
        return compute()
    except Exception as error:  # shown as a note beside the table
        return {"error": f"{type(error).__name__}: {error}"}
