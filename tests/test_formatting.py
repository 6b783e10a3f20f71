"""The one number formatter (quadanalysis.formatting) and the formatters that delegate to it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadanalysis import formatting
from quadanalysis.formatting import (
    format_complex_pairs,
    format_number,
    format_quantity,
    format_range,
    format_table,
)


@pytest.mark.parametrize(
    ("value", "digits", "unicode", "ascii"),
    [
        (None, 4, "—", "n/a"),
        (float("nan"), 4, "—", "n/a"),
        (np.float64("nan"), 4, "—", "n/a"),
        (float("inf"), 4, "∞", "inf"),
        (-math.inf, 4, "−∞", "-inf"),
        (0.0, 4, "0", "0"),
        (-0.0, 4, "0", "0"),
        (8.85, 4, "8.85", "8.85"),
        (18.0, 4, "18", "18"),
        (80, 4, "80", "80"),
        (123456789, 2, "123456789", "123456789"),  # integers are exact
        (np.int64(7), 4, "7", "7"),
        (-0.0024904605, 3, "−0.00249", "-0.00249"),
        (1.3807e-9, 4, "1.381e-9", "1.381e-9"),
        (23508.69, 3, "2.35e4", "2.35e4"),
        (-23512.7, 4, "−2.351e4", "-2.351e4"),
        (1.0e100, 4, "1e100", "1e100"),
        (np.float32(0.5), 4, "0.5", "0.5"),
        (True, 4, "yes", "yes"),
        (np.bool_(False), 4, "no", "no"),
        ("text", 4, "text", "text"),
    ],
)
def test_format_number(value, digits, unicode, ascii) -> None:
    assert format_number(value, digits) == unicode
    assert format_number(value, digits, style="ascii") == ascii


@pytest.mark.parametrize("value", [1.5e-7, -3.25e12, 0.000123456, 98765.4321, -1.0])
def test_ascii_numbers_parse_back(value: float) -> None:
    """A number copied from a terminal is a number again (same 4 significant digits)."""
    text = format_number(value, style="ascii")
    assert float(text) == pytest.approx(value, rel=5e-4)
    assert "+" not in text and "e0" not in text and "e-0" not in text


def test_bad_style_or_digits_are_refused() -> None:
    with pytest.raises(ValueError, match="style='html'"):
        format_number(1.0, style="html")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="digits=0"):
        format_number(1.0, 0)


def test_format_quantity() -> None:
    assert format_quantity(77.4961, "deg", style="ascii") == "77.5 deg"
    assert format_quantity(8.334, "%", 2) == "8.3 %"
    assert format_quantity(None, "s", style="ascii") == "n/a"  # no unit on a missing value
    assert format_quantity(float("nan"), "s") == "—"
    assert format_quantity(True, "s") == "yes"
    assert format_quantity(3.0, "") == "3"


def test_format_complex_pairs() -> None:
    pairs = [[0.5846, -0.2795], [0.5846, 0.2795], [0.9487, 0.0]]
    assert format_complex_pairs(pairs, style="ascii") == "0.5846 +/- 0.2795j, 0.9487"
    assert format_complex_pairs(pairs) == "0.5846 ± 0.2795j, 0.9487"
    # not a conjugate of its neighbour: each written with its own sign
    assert format_complex_pairs([[-1.0, 2.0], [-3.0, -1.0]]) == "−1 + 2j, −3 − 1j"
    assert format_complex_pairs([[-1.0, 2.0], [-3.0, -1.0]], style="ascii") == "-1 + 2j, -3 - 1j"
    assert format_complex_pairs([[0.0, None]]) == "0"
    assert format_complex_pairs([]) == "—"
    assert format_complex_pairs(None, style="ascii") == "n/a"


def test_format_range() -> None:
    assert format_range(0.02395, None, style="ascii") == "[0.02395, inf)"
    assert format_range(None, 2.0) == "(−∞, 2]"
    assert format_range(4.28, 13.3, 3, unit="s") == "[4.28, 13.3] s"


# --------------------------------------------------------------------------------- tables
def _column_starts(header_line: str, cells: list[str]) -> list[int]:
    starts, position = [], 0
    for cell in cells:
        position = header_line.index(cell, position)
        starts.append(position)
        position += len(cell)
    return starts


cell_text = st.text(
    alphabet=st.characters(min_codepoint=33, max_codepoint=126), min_size=1, max_size=40
)


@settings(max_examples=60, deadline=None)
@given(
    st.integers(min_value=1, max_value=5).flatmap(
        lambda n: st.tuples(
            st.lists(cell_text, min_size=n, max_size=n),
            st.lists(st.lists(cell_text, min_size=n, max_size=n), min_size=1, max_size=8),
        )
    )
)
def test_table_columns_start_at_the_same_position_on_every_line(data) -> None:
    """Measured, not assumed: every cell of column j begins where the header's cell j begins,
    whatever the widths (cells up to 40 characters, headers shorter or longer)."""
    header, rows = data
    # unique header words so that the header positions can be found by search
    header = [f"h{j}{cell}" for j, cell in enumerate(header)]
    lines = format_table(rows, header=header).splitlines()
    assert len(lines) == len(rows) + 2
    starts = _column_starts(lines[0], header)
    for row, line in zip(rows, lines[2:], strict=True):
        for start, cell in zip(starts, row, strict=True):
            assert line[start : start + len(cell)] == cell, (line, cell, start)
            assert start == 0 or line[start - 1] == " "
    underline = lines[1].split()
    assert [len(u) for u in underline] == [
        max(len(h), *(len(r[j]) for r in rows)) for j, h in enumerate(header)
    ]
    assert all(not line.endswith(" ") for line in lines)


def test_table_right_alignment_and_numbers() -> None:
    text = format_table([("a", 1.5), ("bbbb", -12345.678)], header=("k", "v"), align="lr")
    lines = text.splitlines()
    assert lines[2].endswith("1.5") and lines[3].endswith("-1.235e4")
    assert len(lines[2]) == len(lines[3])  # right-aligned: the numbers end together
    assert format_table([]) == ""
    assert format_table([("x",)], indent=4) == "    x"


def test_table_refuses_ragged_rows_and_bad_alignment() -> None:
    with pytest.raises(ValueError, match="has 1 cells; expected 2"):
        format_table([("a", "b"), ("c",)])
    with pytest.raises(ValueError, match="align='x'"):
        format_table([("a",)], align="x")


# -------------------------------------------------------------------- the five, delegating
SAMPLES = [None, float("nan"), math.inf, -math.inf, 0.0, 8.85, -0.0024904605, 1.3807e-9,
           23508.69, -23512.7, 80, True, False]  # fmt: skip


def test_report_format_number_is_the_one_formatter() -> None:
    from quadanalysis import report

    for value in SAMPLES:
        assert report.format_number(value) == format_number(value), value
        assert report.format_number(value, 2) == format_number(value, 2), value


def test_report_value_text_writes_poles_through_the_one_formatter() -> None:
    from quadanalysis import report

    poles = [[-1.5, 2.25], [-1.5, -2.25], [-23508.69, 0.0]]
    assert report.value_text(poles, "closed_loop_poles") == format_complex_pairs(poles)
    assert report.value_text(poles, "closed_loop_poles") == "−1.5 ± 2.25j, −2.351e4"


def test_cli_numbers_are_the_one_formatter_in_ascii() -> None:
    from quadanalysis import cli_format

    for value in SAMPLES:
        assert cli_format._num(value) == format_number(value, style="ascii"), value
    pairs = [[0.5846, 0.2795], [0.5846, -0.2795]]
    assert cli_format._pair_text(pairs) == format_complex_pairs(pairs, style="ascii")


def test_claims_and_references_use_the_one_formatter() -> None:
    from quadanalysis import paper, references

    for value in SAMPLES:
        if isinstance(value, bool) or value is None:
            continue  # the criteria language writes true/false; None is never measured
        assert paper._fmt(value) == format_number(value, 3, style="ascii"), value
        assert references._fmt(value) == format_number(value, 6, style="ascii"), value
    assert paper._fmt(True) == "true" and paper._fmt([1.0, 23508.69]) == "[1, 2.35e4]"
    assert references.Step(-1.5e-7).describe().count("-1.5e-7 m") == 1


def test_robustness_has_no_formatter_of_its_own() -> None:
    from quadanalysis.robustness import summary

    assert not hasattr(summary, "_fmt")
    assert formatting.format_number is format_number
