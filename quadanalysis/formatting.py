"""The one number formatter: every number the package writes as text goes through here.

The report (HTML and PDF), the command line's tables, the claims' phrases and the references'
descriptions all call :func:`format_number`, so one value reads the same everywhere: the same
significant digits, exponents, infinities, booleans and missing values. What differs is only
the character set, chosen by ``style``:

``"unicode"`` (the report)
    true minus sign "−", "∞", and "—" for a missing value.
``"ascii"`` (terminals, logs, one-line descriptions)
    "-", "inf", and "n/a" for a missing value, so that a number copied from a terminal
    parses as a number again.

Examples
--------
>>> format_number(0.0024904605)
'0.00249'
>>> format_number(-23512.7, style="ascii")
'-2.351e4'
>>> format_number(float("inf"))
'∞'
>>> format_number(None, style="ascii")
'n/a'
>>> format_quantity(77.4961, "deg", style="ascii")
'77.5 deg'
>>> print(format_table([("PID", "1.02"), ("MPC", "3.8")], header=("controller", "t_s [s]")))
controller  t_s [s]
----------  -------
PID         1.02
MPC         3.8
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np

__all__ = [
    "Style",
    "MISSING",
    "format_number",
    "format_quantity",
    "format_complex_pairs",
    "format_range",
    "format_table",
    "reason_key",
]

Style = Literal["unicode", "ascii"]

#: Text of a missing value (None, NaN) per style.
MISSING: dict[str, str] = {"unicode": "—", "ascii": "n/a"}

_MINUS = {"unicode": "−", "ascii": "-"}
_INFINITY = {"unicode": "∞", "ascii": "inf"}


def _check_style(style: str) -> None:
    if style not in MISSING:
        raise ValueError(f"style={style!r} is unknown (allowed: {', '.join(MISSING)})")


def _is_bool(value: Any) -> bool:
    # numpy booleans are no Python bool, but read as yes/no all the same
    return isinstance(value, bool | np.bool_)


def format_number(value: Any, digits: int = 4, *, style: Style = "unicode") -> str:
    """Text of one value: ``digits`` significant digits for floats.

    Parameters
    ----------
    value : float, int, bool, None, str or a numpy scalar
        The value. Strings are returned unchanged.
    digits : int
        Significant digits of a float (integers are always exact).
    style : {"unicode", "ascii"}
        Character set (module docstring).

    Returns
    -------
    str
        ``True``/``False`` → "yes"/"no"; integers exactly; None and NaN → the missing text;
        ±inf → "∞"/"−∞" (ascii "inf"/"-inf"); zero → "0"; other floats in Python's ``g``
        format with a compact exponent (``1.381e-9``, ``2.351e4``), negative numbers with the
        style's minus.

    Raises
    ------
    ValueError
        For an unknown ``style`` or ``digits`` < 1.

    Examples
    --------
    >>> format_number(8.85), format_number(18.0), format_number(80), format_number(True)
    ('8.85', '18', '80', 'yes')
    >>> format_number(1.3807e-9), format_number(23508.69, 3)
    ('1.381e-9', '2.35e4')
    >>> format_number(-0.5, style="ascii"), format_number(-0.5)
    ('-0.5', '−0.5')
    >>> format_number(2.0 / 3.0, 3)
    '0.667'
    """
    _check_style(style)
    if not (isinstance(digits, int) and digits >= 1):
        raise ValueError(f"digits={digits!r} is invalid: must be an integer >= 1")
    if value is None:
        return MISSING[style]
    if _is_bool(value):
        return "yes" if value else "no"
    if isinstance(value, numbers.Integral):
        text = str(int(value))
    elif isinstance(value, numbers.Real):
        value = float(value)
        if math.isnan(value):
            return MISSING[style]
        if math.isinf(value):
            return _INFINITY[style] if value > 0 else _MINUS[style] + _INFINITY[style]
        if value == 0.0:
            return "0"  # also for −0.0: a sign on zero only confuses a table
        text = format(value, f".{digits}g")
        mantissa, _, exponent = text.partition("e")
        if exponent:  # 2.35e4, 1.381e-9: no "+" and no leading zeros to read past
            text = f"{mantissa}e{int(exponent)}"
    else:
        return str(value)
    return _MINUS[style] + text[1:] if text.startswith("-") else text


def format_quantity(value: Any, unit: str, digits: int = 4, *, style: Style = "unicode") -> str:
    """A value with its unit: ``"0.8098 s"``; a missing value carries no unit.

    Parameters
    ----------
    value : float, int, bool, None or str
    unit : str
        SI unit text ("" for none: the number alone; "%" is written "8.3 %").
    digits : int
    style : {"unicode", "ascii"}

    Returns
    -------
    str

    Examples
    --------
    >>> format_quantity(8.334, "%", 2, style="ascii"), format_quantity(None, "s", style="ascii")
    ('8.3 %', 'n/a')
    """
    text = format_number(value, digits, style=style)
    missing = value is None or (isinstance(value, float) and math.isnan(value))
    if missing or not unit or _is_bool(value):
        return text
    return f"{text} {unit}"


def format_complex_pairs(
    pairs: Sequence[Sequence[float]] | None, digits: int = 4, *, style: Style = "unicode"
) -> str:
    """Poles, zeros or eigenvalues given as ``[re, im]`` pairs, comma-separated.

    A conjugate pair next to each other is written once, ``a ± bj``; a real value alone.

    Parameters
    ----------
    pairs : sequence of (float, float) or None
    digits : int
    style : {"unicode", "ascii"}
        ``"ascii"`` writes "+/-" for "±".

    Returns
    -------
    str
        The missing text for None or an empty list.

    Examples
    --------
    >>> format_complex_pairs([[0.5846, 0.2795], [0.5846, -0.2795], [0.9487, 0.0]], style="ascii")
    '0.5846 +/- 0.2795j, 0.9487'
    >>> format_complex_pairs([[-1.0, 2.0]])
    '−1 + 2j'
    """
    _check_style(style)
    if not pairs:
        return MISSING[style]
    plus_minus = "±" if style == "unicode" else "+/-"
    parts: list[str] = []
    index = 0
    values = [(float(re), 0.0 if im is None else float(im)) for re, im in pairs]
    while index < len(values):
        re_part, im_part = values[index]
        real = format_number(re_part, digits, style=style)
        if im_part == 0.0:
            parts.append(real)
            index += 1
            continue
        imag = format_number(abs(im_part), digits, style=style)
        following = values[index + 1] if index + 1 < len(values) else None
        if (
            following is not None
            and math.isclose(following[0], re_part)
            and math.isclose(following[1], -im_part)
        ):
            parts.append(f"{real} {plus_minus} {imag}j")
            index += 2
            continue
        sign = "+" if im_part > 0 else _MINUS[style]
        parts.append(f"{real} {sign} {imag}j")
        index += 1
    return ", ".join(parts)


def format_range(
    low: Any, high: Any, digits: int = 4, *, style: Style = "unicode", unit: str = ""
) -> str:
    """An interval ``[low, high]`` (a None end is unbounded: ∞ or −∞).

    Examples
    --------
    >>> format_range(0.02395, None, style="ascii")
    '[0.02395, inf)'
    >>> format_range(4.28, 13.3, 3, unit="s")
    '[4.28, 13.3] s'
    """
    left = "(" if low is None else "["
    right = ")" if high is None else "]"
    low_text = format_number(-math.inf if low is None else low, digits, style=style)
    high_text = format_number(math.inf if high is None else high, digits, style=style)
    text = f"{left}{low_text}, {high_text}{right}"
    return f"{text} {unit}" if unit else text


def format_table(
    rows: Sequence[Sequence[Any]],
    header: Sequence[str] | None = None,
    *,
    align: str | None = None,
    gap: int = 2,
    indent: int = 0,
) -> str:
    """A plain-text table whose columns line up whatever the width of their cells.

    Every column is as wide as its widest cell (header included), so column ``j`` starts at
    the same position on every line. Cells that are not strings go through
    :func:`format_number` (ascii style).

    Parameters
    ----------
    rows : sequence of sequences
        The cells, one sequence per line, all of the header's length.
    header : sequence of str, optional
        Column titles, underlined with dashes.
    align : str, optional
        One letter per column, ``"l"`` (left, the default) or ``"r"`` (right).
    gap : int
        Spaces between columns.
    indent : int
        Spaces before every line.

    Returns
    -------
    str
        The lines joined by newlines, no trailing spaces.

    Raises
    ------
    ValueError
        If a row's length differs from the others' or ``align`` has a wrong length or letter.
    """
    cells = [
        [c if isinstance(c, str) else format_number(c, style="ascii") for c in row] for row in rows
    ]
    if header is not None:
        cells.insert(0, list(header))
    if not cells:
        return ""
    count = len(cells[0])
    for row in cells:
        if len(row) != count:
            raise ValueError(f"table row {row!r} has {len(row)} cells; expected {count}")
    align = align or "l" * count
    if len(align) != count or set(align) - {"l", "r"}:
        raise ValueError(f"align={align!r} is invalid: one of 'l' or 'r' per column ({count})")
    widths = [max(len(row[j]) for row in cells) for j in range(count)]

    def line(row: Sequence[str]) -> str:
        parts = [
            cell.rjust(widths[j]) if align[j] == "r" else cell.ljust(widths[j])
            for j, cell in enumerate(row)
        ]
        return (" " * indent + (" " * gap).join(parts)).rstrip()

    lines = [line(row) for row in cells]
    if header is not None:
        lines.insert(1, line(["-" * w for w in widths]))
    return "\n".join(lines)


def reason_key(key: str) -> str:
    """JSON key of the reason why ``key`` is None: the key without its unit suffix plus
    ``_reason`` (``gain_margin_upper_db`` → ``gain_margin_upper_reason``)."""
    for suffix in ("_db", "_deg", "_rad_s"):
        if key.endswith(suffix):
            key = key.removesuffix(suffix)
            break
    return f"{key}_reason"
