"""The series a figure plots, as the figure plots them, and as CSV for download.

The run figures do not plot every 1 ms sample: smooth signals are decimated to about
:data:`MAX_POINTS` points, and a chattering thrust is drawn as its :data:`CHATTER_WINDOW`
moving average with the min-max envelope over the same windows. The functions here make those
series once; the plotting functions (:mod:`quadanalysis.figures.paper_figures`) and the CSV
files (:func:`csv_bytes`) both use them, so a downloaded ``figN.csv`` holds exactly what
``figN`` shows.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from quadanalysis.run_metrics import is_chattering

__all__ = [
    "CHATTER_WINDOW",
    "MAX_POINTS",
    "stride",
    "decimated",
    "envelope",
    "run_series",
    "open_loop_series",
    "csv_bytes",
]

#: Window of the moving average / envelope used for a chattering thrust, s.
CHATTER_WINDOW = 0.05
#: Points per curve kept for plotting (smooth signals are decimated to about this many).
MAX_POINTS = 2500


def stride(n: int) -> int:
    """Every how many samples a curve of ``n`` samples keeps one."""
    return max(1, math.ceil(n / MAX_POINTS))


def decimated(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``t`` and ``y`` decimated to about :data:`MAX_POINTS` points."""
    step = stride(t.size)
    return t[::step], y[::step]


def envelope(
    t: np.ndarray, u: np.ndarray, record_step: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Block statistics of ``u`` over consecutive :data:`CHATTER_WINDOW` windows.

    Returns
    -------
    times, low, high, mean : ndarray
        Window centres (s) and each window's min, max and mean (NaN for a window with a
        non-finite sample).
    """
    window = max(1, round(CHATTER_WINDOW / record_step))
    n_blocks = u.size // window
    if n_blocks < 2:
        return t, u, u, u
    blocks = u[: n_blocks * window].reshape(n_blocks, window)
    times = t[: n_blocks * window].reshape(n_blocks, window).mean(axis=1)
    with np.errstate(all="ignore"):
        valid = np.isfinite(blocks).all(axis=1)
        low = np.where(valid, blocks.min(axis=1), np.nan)
        high = np.where(valid, blocks.max(axis=1), np.nan)
        mean = np.where(valid, blocks.mean(axis=1), np.nan)
    return times, low, high, mean


def run_series(result: Any, with_error: bool) -> dict[str, Any]:
    """The series of one closed-loop run as its figure plots them.

    Parameters
    ----------
    result : SimulationResult
    with_error : bool
        Include the tracking error h − h_d (the tracking figures).

    Returns
    -------
    dict
        ``t`` (decimated record times, s), ``h``, ``h_d`` (m), ``error`` (h − h_d, m; with
        ``with_error``), ``u1`` (N, the applied thrust at the decimated times, for a smooth
        thrust), and for a chattering one ``u1_times`` (window centres, s), ``u1_mean``,
        ``u1_min``, ``u1_max`` (N); ``chattering`` (bool).
    """
    t = np.asarray(result.t, dtype=float)
    h = np.asarray(result.altitude, dtype=float)
    h_d = np.asarray(result.altitude_ref, dtype=float)
    u1 = np.asarray(result.u1, dtype=float)
    step = stride(t.size)
    out: dict[str, Any] = {"t": t[::step], "h": h[::step], "h_d": h_d[::step]}
    if with_error:
        out["error"] = (h - h_d)[::step]
    out["chattering"] = is_chattering(result)
    if out["chattering"]:
        times, low, high, mean = envelope(t, u1, float(result.record_step))
        out.update(u1_times=times, u1_mean=mean, u1_min=low, u1_max=high)
    else:
        out["u1"] = u1[::step]
    return out


def open_loop_series(result: Any) -> dict[str, np.ndarray]:
    """``t`` (s), ``h`` (m) and the climb rate ``climb`` (−ż, m/s) of an open-loop run,
    decimated."""
    t = np.asarray(result.t, dtype=float)
    step = stride(t.size)
    return {
        "t": t[::step],
        "h": np.asarray(result.altitude, dtype=float)[::step],
        "climb": -np.asarray(result.z_dot, dtype=float)[::step],
    }


_NAMES = {
    "h": "h (m)",
    "h_d": "h_d (m)",
    "error": "h - h_d (m)",
    "u1": "U1 (N)",
    "u1_mean": f"U1 {CHATTER_WINDOW * 1000:.0f} ms mean (N)",
    "u1_min": f"U1 {CHATTER_WINDOW * 1000:.0f} ms min (N)",
    "u1_max": f"U1 {CHATTER_WINDOW * 1000:.0f} ms max (N)",
    "climb": "-z_dot (m/s)",
}


def _columns(prefix: str, series: Mapping[str, Any]) -> list[tuple[str, np.ndarray]]:
    columns = [(f"{prefix}t (s)", np.asarray(series["t"]))]
    for key in ("h", "h_d", "error", "u1", "climb"):
        if key in series:
            columns.append((f"{prefix}{_NAMES[key]}", np.asarray(series[key])))
    if "u1_times" in series:
        columns.append((f"{prefix}t of U1 window centre (s)", np.asarray(series["u1_times"])))
        for key in ("u1_mean", "u1_min", "u1_max"):
            columns.append((f"{prefix}{_NAMES[key]}", np.asarray(series[key])))
    return columns


def _text(value: float) -> str:
    if not math.isfinite(value):
        return ""
    return format(value, ".10g")


def csv_bytes(series: Sequence[tuple[str, Mapping[str, Any]]]) -> bytes:
    """The series of a figure as one CSV file (UTF-8, one header row, ``,`` separated).

    Parameters
    ----------
    series : sequence of (name, series)
        Each curve set the figure draws, by name ("PID", "free fall (U1 = 0)"): the dicts of
        :func:`run_series` or :func:`open_loop_series`. Each column header carries the name
        and the unit; a shorter column ends in empty cells. Non-finite values (after a
        divergence) are empty cells too.

    Returns
    -------
    bytes
    """
    columns: list[tuple[str, np.ndarray]] = []
    for name, data in series:
        prefix = f"{name}: " if name else ""
        columns.extend(_columns(prefix, data))
    lines = [",".join(_quote(name) for name, _ in columns)]
    lines.extend(_rows([np.asarray(c, dtype=float).ravel() for _, c in columns]))
    return ("\n".join(lines) + "\n").encode("utf-8")


def _rows(columns: list[np.ndarray]) -> list[str]:
    """The CSV rows of ``columns`` (a shorter column ends in empty cells).

    A row whose every cell is a finite number is formatted by one ``%`` operation
    (``"%.10g"`` is ``format(v, ".10g")``: the same conversion), the others cell by cell
    (:func:`_text`): a cell at a time was ~0.4 s of the report's main process.
    """
    count = max((c.size for c in columns), default=0)
    if not columns or count == 0:
        return []
    table = np.full((count, len(columns)), np.nan)
    for index, column in enumerate(columns):
        table[: column.size, index] = column
    complete = np.isfinite(table).all(axis=1).tolist()
    row_format = ",".join(["%.10g"] * len(columns))
    return [
        row_format % tuple(row) if whole else ",".join(map(_text, row))
        for row, whole in zip(table.tolist(), complete, strict=True)
    ]


def _quote(name: str) -> str:
    return f'"{name}"' if ("," in name or '"' in name) else name
