"""What the report's worker processes run, made ready once in the server they are forked from.

The ``forkserver`` server (:func:`quadanalysis.interrupts.start_forkserver`) imports this
module while the command imports the report: each worker forked from it then starts with

- the modules it runs imported (:mod:`quadanalysis.report`, :mod:`quadanalysis.sensitivity`);
- the serial numba kernels of the robustness campaign loaded from the disk cache (about
  0.7 s a worker otherwise, before the campaign's first run). Not the threaded kernel:
  loading it starts numba's thread pool, which a forked child cannot use;
- the heap frozen and the collector's thresholds raised (:mod:`quadanalysis.collector`).

Importing it has these effects on purpose; nothing else imports it.
"""

from __future__ import annotations

import quadanalysis.report  # noqa: F401
import quadanalysis.sensitivity  # noqa: F401
from quadanalysis import compiled
from quadanalysis.collector import tune_for_build


def _load_kernels() -> None:
    try:
        if not compiled.enabled():
            return
        from quadanalysis.compiled import hover, sixdof, uncertain

        hover.warm_up(threaded=False)
        uncertain.warm_up()
        sixdof.warm_up()
    except Exception:  # noqa: BLE001 - a worker then compiles on first use, as without this;
        # an exception here would end the server (it passes over ImportError only)
        pass


_load_kernels()
tune_for_build()
