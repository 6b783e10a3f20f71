"""The plotted series and their CSV (quadanalysis.figures.figure_data)."""

from __future__ import annotations

import csv
import io
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from quadanalysis.figures.figure_data import MAX_POINTS, csv_bytes, envelope, stride


def test_stride_keeps_about_max_points():
    assert stride(10) == 1
    n = 30001
    assert math.ceil(n / stride(n)) <= MAX_POINTS


def test_envelope_is_the_block_statistics():
    t = np.arange(200) * 1e-3
    u = np.where(np.arange(200) % 2 == 0, 1.0, -1.0)
    times, low, high, mean = envelope(t, u, 1e-3)
    assert len(times) == 4  # 50 ms windows of 1 ms samples
    assert np.all(low == -1.0) and np.all(high == 1.0) and np.allclose(mean, 0.0)
    assert times[0] == np.mean(t[:50])


def test_csv_columns_units_and_empty_cells():
    a = {"t": np.array([0.0, 1.0, 2.0]), "h": np.array([0.0, np.nan, 1.0])}
    b = {"t": np.array([0.0, 0.5]), "h": np.array([2.0, 3.0]), "u1": np.array([6.0, 7.0])}
    rows = list(csv.reader(io.StringIO(csv_bytes([("PID", a), ("run, 2", b)]).decode())))
    assert rows[0] == ["PID: t (s)", "PID: h (m)", "run, 2: t (s)", "run, 2: h (m)",
                       "run, 2: U1 (N)"]  # fmt: skip
    assert rows[1] == ["0", "0", "0", "2", "6"]
    assert rows[2] == ["1", "", "0.5", "3", "7"]  # NaN (after a divergence): an empty cell
    assert rows[3] == ["2", "1", "", "", ""]  # the shorter series ends in empty cells


@settings(max_examples=50, deadline=None)
@given(
    lengths=st.lists(st.integers(0, 30), min_size=1, max_size=4),
    seed=st.integers(0, 2**32 - 1),
)
def test_csv_equals_the_cells_written_one_by_one(lengths, seed):
    """Each cell is the value's 10 significant digits (Python's ``.10g``), empty for a
    non-finite value or past the end of a shorter series: the csv module's writer, fed the
    cells one by one, gives the same text."""
    rng = np.random.default_rng(seed)
    series = []
    for index, length in enumerate(lengths):
        values = rng.standard_normal(length) * 10.0 ** rng.integers(-12, 12, length)
        values[rng.random(length) < 0.1] = rng.choice([np.nan, np.inf, -np.inf])
        series.append((f"run {index}", {"t": np.arange(length) * 0.1, "h": values}))
    columns = [(f"{name}: {label}", data[key]) for name, data in series
               for key, label in (("t", "t (s)"), ("h", "h (m)"))]  # fmt: skip
    expected = io.StringIO()
    writer = csv.writer(expected, lineterminator="\n")
    writer.writerow([name for name, _ in columns])
    for i in range(max(lengths)):
        writer.writerow([format(float(c[i]), ".10g") if i < c.size and np.isfinite(c[i]) else ""
                         for _, c in columns])  # fmt: skip
    assert csv_bytes(series).decode("utf-8") == expected.getvalue()


@settings(max_examples=300, deadline=None)
@given(values=st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=1, max_size=6))
def test_a_finite_row_is_the_cells_formatted_one_by_one(values):
    """The one-operation row (``%.10g``) of any finite floats (subnormals, -0.0, the
    extremes) is each cell's ``format(v, ".10g")`` joined."""
    series = [(f"c{i}", {"t": np.array([v])}) for i, v in enumerate(values)]
    row = csv_bytes(series).decode("utf-8").splitlines()[1]
    assert row == ",".join(format(v, ".10g") for v in values)
