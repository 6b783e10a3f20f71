"""Importing this module loads the hover kernels (from numba's disk cache, or compiles them).

The report's workers are forked from a server that imports
:data:`quadanalysis.interrupts.REPORT_WORKER_MODULES`, this module among them, so every worker
starts with the kernels its runs use already loaded: each loaded them itself before, about
0.6 s of CPU a worker. :func:`quadanalysis.compiled.warm_up` runs the serial kernels on empty
input and only compiles the threaded one, so no numba thread exists in the server when it
forks. Nothing is loaded where the compiled path is off (numba missing, ``QUADANALYSIS_JIT=0``)
or its setting is invalid (the command names that itself); a worker whose environment turns
the path off simply does not use them.
"""

from __future__ import annotations

from quadanalysis import compiled

__all__: list[str] = []

try:
    if compiled.enabled():
        compiled.warm_up()
except Exception:  # never the server's failure: a worker then loads the kernels itself
    pass
