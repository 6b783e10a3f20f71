"""CPU time of rendering the report's figures (layout, PNG, SVG), this tree against a base
revision's ``quadanalysis/figures/style.py``, interleaved in one process.

The figures of the default study are drawn once (this tree's drawing code) and pickled; every
repeat unpickles a fresh copy for each candidate and renders all of them with that
candidate's :func:`~quadanalysis.figures.style.figure_bytes`, the candidates in a rotating
order, so that a machine whose load drifts affects all alike. The base's ``style.py`` is read
with ``git show`` and loaded as a module of its own (it imports only matplotlib, numpy and
Pillow). Besides the base and this tree, ablations of this tree switch its render memo off in
parts (:func:`quadanalysis.figures.style._render_memo`). Every candidate's PNG and SVG bytes
are compared with the base's, for every figure and repeat.

The garbage collector is set as the report's workers set it
(:func:`quadanalysis.collector.tune_for_build`). CPU time is the process's
(``time.process_time``); the load average is printed before and after.

Usage: ``python bench/bench_render.py [--base REV] [--repeats N] [--study PICKLE]
[--json PATH]`` (not part of ``make bench``).
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import importlib.util
import json
import os
import pickle
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

STYLE_PATH = "quadanalysis/figures/style.py"


def base_style(revision: str) -> ModuleType:
    """``style.py`` of ``revision``, loaded as the module ``base_style``."""
    source = subprocess.run(
        ["git", "-C", str(ROOT), "show", f"{revision}:{STYLE_PATH}"],
        capture_output=True,
        check=True,
        text=True,
    ).stdout
    spec = importlib.util.spec_from_loader("base_style", loader=None)
    module = importlib.util.module_from_spec(spec)
    # registered first: its dataclasses look their module up in sys.modules as they are made
    sys.modules[spec.name] = module
    exec(compile(source, f"{revision}:{STYLE_PATH}", "exec"), module.__dict__)
    return module


def draw_figures(study_path: str | None) -> tuple[list[str], bytes]:
    """The keys of the default study's figures and the pickled list of them, drawn."""
    from quadanalysis.figures import style
    from quadanalysis.figures.study_figures import plan_figures

    if study_path:
        with open(study_path, "rb") as stream:
            study = pickle.load(stream)
    else:
        from quadanalysis.settings import load_settings
        from quadanalysis.study import run_study

        study = run_study(load_settings(None))
    keys, figures = [], []
    for planned in plan_figures(study):
        if planned.draw is None:
            continue
        with style.style_context():
            figures.append(planned.draw())
        keys.append(planned.key)
    return keys, pickle.dumps(figures)


class Candidate:
    """One way of rendering: a style module, with some of its render memo switched off."""

    def __init__(self, name: str, module: ModuleType, off: tuple[str, ...] = ()) -> None:
        self.name, self.module, self.off = name, module, off
        self.totals: list[float] = []
        self.phases: dict[str, list[float]] = {"layout": [], "png": [], "svg": []}

    @contextlib.contextmanager
    def configured(self):
        """The module with the parts in ``off`` replaced by no-ops, and phase timers."""
        module = self.module
        saved = {name: getattr(module, name) for name in ("_lay_out", "_png", *self.off)}
        clock = {"layout": 0.0, "png": 0.0}

        def timed(name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
            def wrapper(*args: Any, **kwargs: Any) -> Any:
                start = time.process_time()
                try:
                    return fn(*args, **kwargs)
                finally:
                    clock[name] += time.process_time() - start

            return wrapper

        try:
            module._lay_out = timed("layout", saved["_lay_out"])
            module._png = timed("png", saved["_png"])
            for name in self.off:
                setattr(module, name, lambda *args, **kwargs: contextlib.nullcontext())
            yield clock
        finally:
            for name, value in saved.items():
                setattr(module, name, value)

    def render(self, keys: list[str], blob: bytes) -> dict[str, dict[str, bytes]]:
        figures = pickle.loads(blob)
        gc.collect()
        with self.configured() as clock:
            start = time.process_time()
            pairs = zip(keys, figures, strict=True)
            out = {key: self.module.figure_bytes(fig) for key, fig in pairs}
            total = time.process_time() - start
        self.totals.append(total)
        self.phases["layout"].append(clock["layout"])
        self.phases["png"].append(clock["png"] - clock["layout"])  # draw and encoding
        self.phases["svg"].append(total - clock["png"])
        return out


def load_average() -> str:
    """The 1, 5 and 15 minute load averages."""
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "unknown"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--base", default="main", help="revision to compare with (main)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--study", default=None, help="a pickled Study (else: run_study)")
    parser.add_argument("--json", default=None, help="write the measurements here")
    parser.add_argument("--no-ablations", action="store_true", help="base and tree only")
    parser.add_argument("--keep-differences", default=None, help="write differing files here")
    parser.add_argument("--only", default=None, help="candidates (comma-separated indices)")
    args = parser.parse_args(argv)

    from quadanalysis.collector import tune_for_build
    from quadanalysis.figures import style

    keys, blob = draw_figures(args.study)
    base = base_style(args.base)
    candidates = [Candidate(f"base ({args.base})", base), Candidate("this tree", style)]
    if not args.no_ablations:
        candidates += [
            Candidate("tree, no tick memo", style, ("_tick_memo",)),
            Candidate("tree, no text memo", style, ("_text_layout_memo",)),
            Candidate("tree, no memo", style, ("_render_memo",)),
        ]
    if args.only:
        candidates = [candidates[int(i)] for i in args.only.split(",")]
    tune_for_build()
    print(f"{len(keys)} figures; load average before: {load_average()}", flush=True)
    for candidate in candidates:  # warm-up: fonts, caches, imports
        candidate.render(keys[:3], pickle.dumps(pickle.loads(blob)[:3]))
        candidate.totals.clear()
        for values in candidate.phases.values():
            values.clear()
    differences = 0
    for repeat in range(args.repeats):
        order = candidates[repeat % len(candidates) :] + candidates[: repeat % len(candidates)]
        results = {}
        for candidate in order:
            results[candidate.name] = candidate.render(keys, blob)
        reference = results[candidates[0].name]
        for name, out in results.items():
            for key in keys:
                for kind in ("png", "svg"):
                    if out[key][kind] != reference[key][kind]:
                        differences += 1
                        print(f"DIFFERENT: {name} {key}.{kind}")
                        if args.keep_differences:
                            where = Path(args.keep_differences)
                            where.mkdir(parents=True, exist_ok=True)
                            stem = f"{repeat}-{key}"
                            (where / f"{stem}-ref.{kind}").write_bytes(reference[key][kind])
                            (where / f"{stem}-{name.replace(' ', '_')}.{kind}").write_bytes(
                                out[key][kind]
                            )
        print(
            f"repeat {repeat + 1}: "
            + ", ".join(f"{c.name} {c.totals[-1]:.2f} s" for c in candidates),
            flush=True,
        )
    print(f"load average after: {load_average()}")
    base_median = statistics.median(candidates[0].totals)
    rows = {}
    for candidate in candidates:
        ratios = [t / b for t, b in zip(candidate.totals, candidates[0].totals, strict=True)]
        rows[candidate.name] = {
            "cpu_s": candidate.totals,
            "median_s": statistics.median(candidate.totals),
            "phases_median_s": {k: statistics.median(v) for k, v in candidate.phases.items()},
            "ratio_to_base_median": statistics.median(ratios),
        }
        phases = rows[candidate.name]["phases_median_s"]
        print(
            f"{candidate.name:24s} median {statistics.median(candidate.totals):6.2f} s CPU "
            f"(min {min(candidate.totals):.2f}, max {max(candidate.totals):.2f}); "
            f"layout {phases['layout']:.2f}, PNG {phases['png']:.2f}, SVG {phases['svg']:.2f}; "
            f"per-repeat ratio to base {statistics.median(ratios):.3f} "
            f"({statistics.median(candidate.totals) / base_median - 1:+.1%} on the medians)"
        )
    print(f"bytes differing from the base: {differences} (of {len(keys) * 2} files a candidate)")
    if args.json:
        record = {"figures": len(keys), "repeats": args.repeats, "differences": differences,
                  "candidates": rows, "pid": os.getpid()}  # fmt: skip
        Path(args.json).write_text(json.dumps(record, indent=2))
    return 1 if differences else 0


if __name__ == "__main__":
    sys.exit(main())
