"""The paper's claims (sections 4-5) as data, judged against our numbers.

``paper_results/claims.toml`` lists every statement of the paper's sections 4 and 5 with the
quantitative criteria we judge it by. This module loads and validates that file
(:func:`load_claims`), evaluates the criteria against a results dict built by the report
(:func:`evaluate_claims`) and computes the few per-run metrics the criteria need beyond
:mod:`quadanalysis.metrics` (:func:`extra_metrics`).

The criterion language
----------------------
A criterion is one comparison, written in a tiny language that is tokenized and parsed here by
hand; nothing is ever passed to ``eval``. Grammar (EBNF)::

    criterion  = operand comparator operand { comparator operand } [ tolerance ] ;
    comparator = "<" | "<=" | ">" | ">=" | "==" | "!=" | "~=" ;
    tolerance  = "within" number [ "%" ] ;
    operand    = number | "true" | "false" | path | function "(" operand { "," operand } ")" ;
    function   = "abs" | "min" | "max" ;
    path       = word { "." ( word | integer | "*" ) } ;
    word       = letter { letter | digit | "_" | "-" } ;

* A path is a dotted key path into the results dict; an integer segment indexes a list
  (negative counts from the end); ``*`` maps over every element of a list (or value of a
  dict) and may only appear inside ``min``/``max``, which flatten lists (a path whose value
  is a list of numbers may also be given to ``min``/``max`` directly). Words may contain
  ``-`` (``open-loop``) but never start with ``_`` (no dunder can be named).
* Chains compare pairwise, ``0 < a < 5`` meaning ``0 < a and a < 5``.
* ``a ~= b within 5%`` holds when ``|a - b| <= 0.05 |b|`` (relative to the right-hand side,
  the paper's value); ``a ~= b within 0.1`` when ``|a - b| <= 0.1``. ``~=`` needs ``within``,
  ``within`` needs a single ``~=``.
* Booleans in the results compare with the literals ``true``/``false`` through ``==`` and
  ``!=`` only; ordering a boolean, or comparing a boolean with a number, is a type error.
* A criterion must read at least one path.

Evaluation never raises on the results: a missing key, a NaN, a non-number or a type error
makes the criterion "not evaluated" with a reason that names the path. A claim's verdict is
"reproduced" when every evaluated criterion passes, "not reproduced" when none passes,
"partly" otherwise, and "not evaluated" when no criterion could be evaluated.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path as FilePath
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from quadanalysis.formatting import format_number
from quadanalysis.table1 import paper_results_dir

__all__ = [
    "VERDICTS",
    "CLAIM_FIELDS",
    "Criterion",
    "Claim",
    "parse_criterion",
    "load_claims",
    "evaluate_criterion",
    "evaluate_claims",
    "verdict_counts",
    "extra_metrics",
    "oscillation_count",
    "corner_error_ratio",
]

#: The possible verdicts of a claim, in report order.
VERDICTS: tuple[str, ...] = ("reproduced", "partly", "not reproduced", "not evaluated")
#: The fields every ``[[claim]]`` table has (and no others).
CLAIM_FIELDS: tuple[str, ...] = (
    "id",
    "quote",
    "section",
    "figures",
    "criteria",
    "criterion_text",
    "explanation",
)
_SECTIONS = ("4", "5")
_FIGURES = range(1, 10)  # the paper has Figures 1 to 9
_ID_RE = re.compile(r"^[a-z0-9]+(?:-[a-z0-9]+)*$")
_FUNCTIONS = {"abs": (1, 1), "min": (1, None), "max": (1, None)}
_KEYWORDS = {"true", "false", "within"} | set(_FUNCTIONS)
_COMPARATORS = ("<=", ">=", "==", "!=", "~=", "<", ">")

# --------------------------------------------------------------------------------------------
# tokenizer and parser
# --------------------------------------------------------------------------------------------

_WORD = r"[A-Za-z][A-Za-z0-9_\-]*"
_TOKEN_RE = re.compile(
    rf"""
    (?P<space>\s+)
  | (?P<path>{_WORD}(?:\.(?:{_WORD}|-?\d+|\*))*)
  | (?P<number>-?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)
  | (?P<op><=|>=|==|!=|~=|<|>)
  | (?P<punct>[(),%])
    """,
    re.VERBOSE,
)


@dataclass(frozen=True)
class _Token:
    kind: str  # "path", "word" (keyword), "number", "op", "punct", "end"
    text: str
    pos: int


class _ParseError(ValueError):
    """A criterion that does not follow the grammar (message without the claim context)."""


def _tokenize(text: str) -> list[_Token]:
    tokens: list[_Token] = []
    pos = 0
    while pos < len(text):
        match = _TOKEN_RE.match(text, pos)
        if match is None:
            raise _ParseError(f"unexpected character {text[pos]!r} at position {pos}")
        kind = match.lastgroup or ""
        value = match.group()
        if kind == "path" and value in _KEYWORDS:
            kind = "word"
        if kind != "space":
            tokens.append(_Token(kind, value, pos))
        pos = match.end()
    tokens.append(_Token("end", "", len(text)))
    return tokens


@dataclass(frozen=True)
class _Literal:
    value: float | bool


@dataclass(frozen=True)
class _Path:
    text: str
    segments: tuple[str | int, ...]

    @property
    def wildcard(self) -> bool:
        return "*" in self.segments


@dataclass(frozen=True)
class _Call:
    name: str
    args: tuple[_Node, ...]


_Node = _Literal | _Path | _Call


@dataclass(frozen=True)
class _Comparison:
    operands: tuple[_Node, ...]
    ops: tuple[str, ...]
    tolerance: float | None = None
    relative: bool = False


class _Parser:
    def __init__(self, text: str) -> None:
        self.text = text
        self.tokens = _tokenize(text)
        self.i = 0

    def peek(self) -> _Token:
        return self.tokens[self.i]

    def take(self) -> _Token:
        token = self.tokens[self.i]
        self.i += 1
        return token

    def expect(self, kind: str, text: str | None = None) -> _Token:
        token = self.take()
        if token.kind != kind or (text is not None and token.text != text):
            want = repr(text) if text is not None else kind
            got = repr(token.text) if token.text else "end of text"
            raise _ParseError(f"expected {want} at position {token.pos}, got {got}")
        return token

    def operand(self) -> _Node:
        token = self.take()
        if token.kind == "number":
            return _Literal(float(token.text))
        if token.kind == "word" and token.text in ("true", "false"):
            return _Literal(token.text == "true")
        if token.kind == "word" and token.text in _FUNCTIONS:
            self.expect("punct", "(")
            args = [self.operand()]
            while self.peek().text == ",":
                self.take()
                args.append(self.operand())
            self.expect("punct", ")")
            low, high = _FUNCTIONS[token.text]
            if len(args) < low or (high is not None and len(args) > high):
                raise _ParseError(f"{token.text}() takes {low} argument, got {len(args)}")
            if token.text == "abs" and isinstance(args[0], _Path) and args[0].wildcard:
                raise _ParseError("abs() takes one value, not a '*' path")
            return _Call(token.text, tuple(args))
        if token.kind == "path":
            if self.peek().text == "(":
                raise _ParseError(
                    f"unknown function {token.text!r} (allowed: {', '.join(_FUNCTIONS)})"
                )
            segments: list[str | int] = []
            for part in token.text.split("."):
                segments.append(int(part) if re.fullmatch(r"-?\d+", part) else part)
            return _Path(token.text, tuple(segments))
        got = repr(token.text) if token.text else "end of text"
        raise _ParseError(f"expected a number, true/false, a path or a function, got {got}")

    def criterion(self) -> _Comparison:
        operands = [self.operand()]
        ops: list[str] = []
        while self.peek().kind == "op":
            ops.append(self.take().text)
            operands.append(self.operand())
        if not ops:
            raise _ParseError("a criterion must compare two values (no comparator found)")
        tolerance: float | None = None
        relative = False
        if self.peek().kind == "word" and self.peek().text == "within":
            self.take()
            number = self.expect("number")
            tolerance = float(number.text)
            if not tolerance >= 0.0 or not math.isfinite(tolerance):
                raise _ParseError(f"within needs a finite tolerance >= 0, got {number.text}")
            if self.peek().text == "%":
                self.take()
                relative = True
                tolerance /= 100.0
        end = self.peek()
        if end.kind != "end":
            raise _ParseError(f"unexpected {end.text!r} at position {end.pos}")
        if "~=" in ops and (len(ops) != 1 or tolerance is None):
            raise _ParseError("'~=' must be the only comparator and needs 'within X' or 'X%'")
        if tolerance is not None and ops != ["~="]:
            raise _ParseError("'within' applies to a single '~=' comparison only")
        for node in operands:
            if isinstance(node, _Path) and node.wildcard:
                raise _ParseError(f"path {node.text!r} with '*' must be inside min() or max()")
        if not any(_paths(node) for node in operands):
            raise _ParseError("a criterion must read at least one result path")
        return _Comparison(tuple(operands), tuple(ops), tolerance, relative)


def _paths(node: _Node) -> list[_Path]:
    if isinstance(node, _Path):
        return [node]
    if isinstance(node, _Call):
        return [p for arg in node.args for p in _paths(arg)]
    return []


@dataclass(frozen=True)
class Criterion:
    """One parsed criterion.

    Attributes
    ----------
    text : str
        The expression as written in ``claims.toml``.
    paths : tuple of str
        The result key paths it reads, in order of appearance.
    """

    text: str
    _tree: _Comparison

    @property
    def paths(self) -> tuple[str, ...]:
        return tuple(p.text for node in self._tree.operands for p in _paths(node))


def parse_criterion(text: str) -> Criterion:
    """Parse one criterion of the language described in the module docstring.

    Parameters
    ----------
    text : str
        The expression, e.g. ``"scenarios.step.smc.metrics.overshoot_pct <= 1.0"``.

    Returns
    -------
    Criterion

    Raises
    ------
    ValueError
        If ``text`` is not a string or does not follow the grammar; the message is one line.
    """
    if not isinstance(text, str):
        raise ValueError(f"a criterion must be a string, got {type(text).__name__}")
    try:
        tree = _Parser(text).criterion()
    except _ParseError as err:
        raise ValueError(f"cannot parse {_one_line(text)!r}: {err}") from None
    return Criterion(text, tree)


# --------------------------------------------------------------------------------------------
# claims file
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Claim:
    """One statement of the paper with the criteria we judge it by.

    Attributes
    ----------
    id : str
        Stable kebab-case identifier.
    quote : str
        The statement, verbatim from the paper (``...`` marks an elision).
    section : {"4", "5"}
    figures : tuple of int
        Paper figure numbers it refers to.
    criteria : tuple of Criterion
    criterion_text : str
        How we judge it, in plain language, with our thresholds.
    explanation : str
        Why it might not reproduce (a hypothesis, never a computed value).
    """

    id: str
    quote: str
    section: str
    figures: tuple[int, ...]
    criteria: tuple[Criterion, ...]
    criterion_text: str
    explanation: str


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _claim_error(source: str, claim_id: str, field: str, message: str) -> ValueError:
    return ValueError(_one_line(f"{source}: claim {claim_id!r}, field {field!r}: {message}"))


def _validate_claim(raw: Any, index: int, source: str) -> Claim:
    label = f"#{index + 1}"
    if not isinstance(raw, Mapping):
        raise _claim_error(source, label, "claim", "must be a table")
    claim_id = raw.get("id")
    if isinstance(claim_id, str) and claim_id:
        label = claim_id
    for key in raw:
        if key not in CLAIM_FIELDS:
            raise _claim_error(
                source, label, str(key), f"unknown field (allowed: {', '.join(CLAIM_FIELDS)})"
            )
    for key in CLAIM_FIELDS:
        if key not in raw:
            raise _claim_error(source, label, key, "missing")
    if not isinstance(claim_id, str) or not _ID_RE.match(claim_id):
        raise _claim_error(source, label, "id", f"must be a kebab-case string, got {claim_id!r}")
    for key in ("quote", "criterion_text", "explanation"):
        value = raw[key]
        if not isinstance(value, str) or not value.strip():
            raise _claim_error(source, label, key, "must be a non-empty string")
    if raw["section"] not in _SECTIONS:
        raise _claim_error(source, label, "section", f"must be '4' or '5', got {raw['section']!r}")
    figures = raw["figures"]
    if not isinstance(figures, list) or not all(
        isinstance(f, int) and not isinstance(f, bool) and f in _FIGURES for f in figures
    ):
        raise _claim_error(
            source, label, "figures", f"must be a list of figure numbers 1-9, got {figures!r}"
        )
    criteria_raw = raw["criteria"]
    if not isinstance(criteria_raw, list) or not criteria_raw:
        raise _claim_error(source, label, "criteria", "must be a non-empty list of strings")
    criteria: list[Criterion] = []
    for k, text in enumerate(criteria_raw):
        try:
            criteria.append(parse_criterion(text))
        except ValueError as err:
            raise _claim_error(source, label, f"criteria[{k}]", str(err)) from None
    return Claim(
        id=claim_id,
        quote=raw["quote"],
        section=raw["section"],
        figures=tuple(figures),
        criteria=tuple(criteria),
        criterion_text=raw["criterion_text"],
        explanation=raw["explanation"],
    )


def load_claims(path: str | FilePath | None = None) -> list[Claim]:
    """Load and validate the claims file.

    Parameters
    ----------
    path : str or path-like, optional
        A claims TOML file; default ``paper_results/claims.toml``
        (:func:`quadanalysis.table1.paper_results_dir`).

    Returns
    -------
    list of Claim
        In file order.

    Raises
    ------
    ValueError
        One line naming the claim id and the field: an unknown or missing field, a wrong
        type, a duplicate id or a criterion that does not parse; also for invalid TOML or
        unknown top-level keys.
    """
    file = FilePath(path) if path is not None else paper_results_dir() / "claims.toml"
    source = file.name
    try:
        with open(file, "rb") as handle:
            data = tomllib.load(handle)
    except tomllib.TOMLDecodeError as err:
        raise ValueError(_one_line(f"{source}: invalid TOML: {err}")) from None
    unknown = [key for key in data if key != "claim"]
    if unknown:
        raise ValueError(f"{source}: unknown top-level key {unknown[0]!r} (only [[claim]])")
    raw_claims = data.get("claim", [])
    if not isinstance(raw_claims, list) or not raw_claims:
        raise ValueError(f"{source}: no [[claim]] tables")
    claims: list[Claim] = []
    seen: set[str] = set()
    for index, raw in enumerate(raw_claims):
        claim = _validate_claim(raw, index, source)
        if claim.id in seen:
            raise _claim_error(source, claim.id, "id", "duplicate id")
        seen.add(claim.id)
        claims.append(claim)
    return claims


# --------------------------------------------------------------------------------------------
# evaluation
# --------------------------------------------------------------------------------------------


class _NotEvaluated(Exception):
    """Raised inside evaluation to mark a criterion "not evaluated" (never escapes)."""


_MISSING = object()


def _lookup(results: Any, path: _Path) -> Any:
    """The value at ``path`` (a list for a ``*`` path); _NotEvaluated naming a missing key."""
    current: list[Any] = [results]
    walked: list[str] = []
    for segment in path.segments:
        walked_text = ".".join(walked) or "<results>"
        nxt: list[Any] = []
        for value in current:
            if segment == "*":
                if isinstance(value, Mapping):
                    nxt.extend(value.values())
                elif isinstance(value, list | tuple):
                    nxt.extend(value)
                else:
                    raise _NotEvaluated(f"{walked_text} is not a list or table, cannot apply '*'")
                continue
            if isinstance(value, Mapping):
                item = value.get(str(segment), _MISSING)
            elif isinstance(value, list | tuple) and isinstance(segment, int):
                item = value[segment] if -len(value) <= segment < len(value) else _MISSING
            else:
                item = _MISSING
            if item is _MISSING:
                raise _NotEvaluated(f"missing key {'.'.join([*walked, str(segment)])!r}")
            nxt.append(item)
        current = nxt
        walked.append(str(segment))
    return current if path.wildcard else current[0]


def _scalar(value: Any, where: str) -> float | bool:
    """A number or bool from a results value; _NotEvaluated for anything else or NaN."""
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | float | np.integer | np.floating):
        number = float(value)
        if math.isnan(number):
            raise _NotEvaluated(f"{where} is NaN")
        return number
    if isinstance(value, np.ndarray) and value.ndim == 0:
        return _scalar(value.item(), where)
    raise _NotEvaluated(f"{where} is not a number (got {type(value).__name__})")


def _numbers(values: Sequence[float | bool], where: str) -> list[float]:
    out: list[float] = []
    for value in values:
        if isinstance(value, bool):
            raise _NotEvaluated(f"{where} is a boolean, expected a number")
        out.append(float(value))
    return out


def _value(node: _Node, results: Any, found: dict[str, Any]) -> float | bool:
    if isinstance(node, _Literal):
        return node.value
    if isinstance(node, _Path):
        value = _scalar(_lookup(results, node), node.text)
        found[node.text] = value
        return value
    flat: list[float | bool] = []
    for arg in node.args:
        if not isinstance(arg, _Path):
            flat.append(_value(arg, results, found))
            continue
        looked_up = _lookup(results, arg)
        if node.name != "abs" and isinstance(looked_up, list | tuple):
            if not looked_up:
                raise _NotEvaluated(f"{arg.text!r} matches no value")
            values = [_scalar(item, f"an element of {arg.text!r}") for item in looked_up]
            found[arg.text] = values
            flat.extend(values)
        else:
            value = _scalar(looked_up, arg.text)
            found[arg.text] = value
            flat.append(value)
    numbers = _numbers(flat, f"an argument of {node.name}()")
    if node.name == "abs":
        return abs(numbers[0])
    return min(numbers) if node.name == "min" else max(numbers)


def _compare(left: float | bool, op: str, right: float | bool, expression: str) -> bool:
    if isinstance(left, bool) or isinstance(right, bool):
        if not (isinstance(left, bool) and isinstance(right, bool)):
            raise _NotEvaluated(f"cannot compare a boolean with a number in {expression!r}")
        if op not in ("==", "!="):
            raise _NotEvaluated(f"booleans compare only with == or != in {expression!r}")
    if op == "<":
        return left < right
    if op == "<=":
        return left <= right
    if op == ">":
        return left > right
    if op == ">=":
        return left >= right
    if op == "==":
        return left == right
    return left != right


def _fmt(value: Any) -> str:
    """A literal or measured value in a criterion's phrase: booleans as the criteria language
    writes them (true/false), numbers through the package's one formatter (3 significant
    digits, ascii: the phrase reads like the expression it renders)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    if isinstance(value, int | float):
        return format_number(value, 3, style="ascii")
    return str(value)


def _short(path: str) -> str:
    """``scenarios.step.smc.metrics.overshoot_pct`` → ``step.smc.overshoot_pct``."""
    parts = path.split(".")
    if len(parts) == 5 and parts[0] == "scenarios" and parts[3] in ("metrics", "settings"):
        return ".".join([parts[1], parts[2], parts[4]])
    if len(parts) == 4 and parts[0] == "scenarios":
        return ".".join(parts[1:])
    return path


def _render(node: _Node) -> str:
    if isinstance(node, _Literal):
        return _fmt(node.value)
    if isinstance(node, _Path):
        return _short(node.text)
    return f"{node.name}({', '.join(_render(a) for a in node.args)})"


def evaluate_criterion(criterion: Criterion, results: Mapping[str, Any]) -> dict[str, Any]:
    """Evaluate one criterion against a results dict; never raises on the results.

    Parameters
    ----------
    criterion : Criterion
    results : mapping
        The results dict (layout in the module docstring of :mod:`quadanalysis.report`).

    Returns
    -------
    dict
        ``expression`` (str), ``status`` ("pass", "fail" or "not evaluated"), ``reason``
        (str or None; why it was not evaluated), ``values`` (each path read → the value
        found, a list for a ``*`` path), ``operands`` (value of each operand, None where not
        found), ``left`` and ``right`` (first and last operand), ``difference`` and
        ``allowed`` (``|left - right|`` and the tolerance in the unit of ``right``, for
        ``~=`` only) and ``summary`` (one phrase with the numbers, 3 significant figures).
    """
    tree = criterion._tree
    found: dict[str, Any] = {}
    operands: list[Any] = []
    out: dict[str, Any] = {
        "expression": criterion.text,
        "status": "not evaluated",
        "reason": None,
        "values": found,
        "operands": operands,
        "left": None,
        "right": None,
        "difference": None,
        "allowed": None,
    }
    try:
        for node in tree.operands:
            operands.append(_value(node, results, found))
        ok = True
        if tree.ops == ("~=",):
            left, right = _numbers(operands, f"an operand of {criterion.text!r}")
            allowed = tree.tolerance * abs(right) if tree.relative else tree.tolerance
            difference = abs(left - right)
            out["difference"], out["allowed"] = difference, allowed
            ok = difference <= allowed  # type: ignore[operator]
        else:
            for k, op in enumerate(tree.ops):
                ok = ok and _compare(operands[k], op, operands[k + 1], criterion.text)
        out["status"] = "pass" if ok else "fail"
    except _NotEvaluated as why:
        out["reason"] = str(why)
    out["operands"] = operands + [None] * (len(tree.operands) - len(operands))
    out["left"], out["right"] = out["operands"][0], out["operands"][-1]
    out["summary"] = _summary(tree, out)
    return out


def _summary(tree: _Comparison, out: dict[str, Any]) -> str:
    """One phrase: the expression with each measured value in parentheses, and the status."""
    pieces: list[str] = []
    for k, node in enumerate(tree.operands):
        text = _render(node)
        value = out["operands"][k]
        if not isinstance(node, _Literal) and value is not None:
            text += f" ({_fmt(value)})"
        if k < len(tree.ops):
            text += f" {tree.ops[k]}"
        pieces.append(text)
    phrase = " ".join(pieces)
    if tree.tolerance is not None:
        tol = f"{_fmt(100 * tree.tolerance)}%" if tree.relative else _fmt(tree.tolerance)
        phrase += f" within {tol}"
        if out["difference"] is not None:
            right = out["operands"][-1]
            rel = f", {_fmt(100 * out['difference'] / abs(right))}%" if right else ""
            phrase += f" (off by {_fmt(out['difference'])}{rel})"
    if out["status"] == "not evaluated":
        return f"{phrase}: not evaluated, {out['reason']}"
    return f"{phrase}: {out['status']}"


def _verdict(statuses: Sequence[str]) -> str:
    evaluated = [s for s in statuses if s != "not evaluated"]
    if not evaluated:
        return "not evaluated"
    passed = sum(s == "pass" for s in evaluated)
    if passed == len(evaluated):
        return "reproduced"
    if passed == 0:
        return "not reproduced"
    return "partly"


_LATEX_REPLACEMENTS = ((r"\times", "×"), (r"\cdot", "·"), ("^4", "⁴"), ("^{4}", "⁴"))


def display_quote(quote: str) -> str:
    """The quote as a reader sees it: the paper's inline LaTeX (``$2.04 \times 10^4$``)
    turned into text ("2.04 × 10⁴"). The verbatim quote stays in ``quote_source``."""
    text = quote
    for pattern, replacement in _LATEX_REPLACEMENTS:
        text = text.replace(pattern, replacement)
    text = text.replace("$", "")
    return " ".join(text.split())


def evaluate_claims(
    results: Mapping[str, Any], claims: Sequence[Claim] | None = None
) -> list[dict[str, Any]]:
    """Judge every claim against ``results``.

    Parameters
    ----------
    results : mapping
        ``{"scenarios": {scenario: {controller: {"diverged", "metrics", "settings"}}},
        "stability": {...}, "table1": {...}, "robustness": {...}, ...}``; any part may be
        missing (the criteria reading it are then "not evaluated").
    claims : sequence of Claim, optional
        Default :func:`load_claims` ().

    Returns
    -------
    list of dict
        Per claim, in file order: ``id``, ``quote``, ``section``, ``figures`` (list),
        ``criterion_text``, ``criteria`` (list of :func:`evaluate_criterion` dicts),
        ``verdict`` (one of :data:`VERDICTS`: "reproduced" when every evaluated criterion
        passes, "not reproduced" when none does, "partly" otherwise, "not evaluated" when
        none could be evaluated), ``complete`` (True when every criterion could be
        evaluated), ``evidence`` (one generated sentence with the measured
        numbers, 3 significant figures), ``explanation`` (the file's hypothesis) and
        ``show_explanation`` (True for "not reproduced" and "partly").
    """
    claims = load_claims() if claims is None else claims
    out: list[dict[str, Any]] = []
    for claim in claims:
        criteria = [evaluate_criterion(c, results) for c in claim.criteria]
        verdict = _verdict([c["status"] for c in criteria])
        out.append(
            {
                "id": claim.id,
                "quote": display_quote(claim.quote),
                "quote_source": claim.quote,
                "section": claim.section,
                "figures": list(claim.figures),
                "criterion_text": claim.criterion_text,
                "criteria": criteria,
                "verdict": verdict,
                "complete": all(c["status"] != "not evaluated" for c in criteria),
                "evidence": "Measured: " + "; ".join(c["summary"] for c in criteria) + ".",
                "explanation": claim.explanation,
                "show_explanation": verdict in ("not reproduced", "partly"),
            }
        )
    return out


def verdict_counts(evaluated: Sequence[Mapping[str, Any]]) -> dict[str, int]:
    """Number of claims per verdict, every verdict of :data:`VERDICTS` present (maybe 0).

    Raises
    ------
    ValueError
        If an entry has a verdict outside :data:`VERDICTS`.
    """
    counts = dict.fromkeys(VERDICTS, 0)
    for entry in evaluated:
        verdict = entry.get("verdict")
        if verdict not in counts:
            raise ValueError(f"claim {entry.get('id')!r} has an unknown verdict {verdict!r}")
        counts[verdict] += 1
    return counts


# --------------------------------------------------------------------------------------------
# extra per-run metrics
# --------------------------------------------------------------------------------------------

#: Deadband of :func:`oscillation_count`, as a fraction of the manoeuvre's span.
OSCILLATION_DEADBAND = 1e-3
#: Settling band used to start counting on a step, as a fraction of the step.
OSCILLATION_BAND = 0.02
#: Half-width of the window around each trapezoid corner, s.
CORNER_WINDOW = 1.0


def _signals(t: ArrayLike, y: ArrayLike, y_ref: ArrayLike) -> tuple[np.ndarray, ...]:
    tt = np.asarray(t, dtype=float)
    yy = np.asarray(y, dtype=float)
    rr = np.asarray(y_ref, dtype=float)
    if tt.ndim != 1 or tt.size < 2 or yy.shape != tt.shape or rr.shape != tt.shape:
        raise ValueError(
            f"t, altitude and altitude_ref must be 1-D of one length >= 2, got shapes "
            f"{tt.shape}, {yy.shape}, {rr.shape}"
        )
    if not np.all(np.isfinite(tt)) or np.any(np.diff(tt) <= 0.0):
        raise ValueError("t must be finite and strictly increasing")
    return tt, yy, rr


def _span(y: np.ndarray, y_ref: np.ndarray) -> float:
    """Extent of the manoeuvre: range of the reference together with the initial output."""
    values = np.append(y_ref, y[0])
    return float(np.max(values) - np.min(values))


def _sign_changes(e: np.ndarray, deadband: float) -> int:
    """Sign changes of ``e`` with hysteresis: only excursions beyond ±deadband count."""
    signs = np.sign(e[np.abs(e) > deadband])
    return int(np.count_nonzero(signs[1:] != signs[:-1]))


def oscillation_count(
    t: ArrayLike,
    altitude: ArrayLike,
    altitude_ref: ArrayLike,
    kind: str,
    *,
    deadband: float = OSCILLATION_DEADBAND,
    band: float = OSCILLATION_BAND,
) -> int | float:
    """Number of sign changes of the tracking error ``e = altitude - altitude_ref``.

    Parameters
    ----------
    t : array_like, shape (K,)
        Sample times, s, strictly increasing.
    altitude, altitude_ref : array_like, shape (K,)
        Altitude h and its reference, m.
    kind : {"step", "tracking"}
        ``"step"``: count from the first sample at which ``|e|`` is within ``band`` times the
        step (the first entry into the settling band), so the approach itself is not
        counted; a response with one overshoot then decaying scores 1. ``"tracking"``:
        count over the whole run (a lagging response that never crosses its reference
        scores 0; an overshoot after each corner of a trapezoid scores one per corner).
    deadband : float, optional
        Fraction of the span (range of the reference and the initial altitude: the step
        size, or the trapezoid's height) that an excursion must exceed to count: the error
        must go from above ``+deadband*span`` to below ``-deadband*span`` or back. Keeps
        sub-millimetre chattering and numerical noise out of the count.
    band : float, optional
        Settling band for ``kind="step"``, fraction of the step.

    Returns
    -------
    int or float
        The count; NaN (float) if a sample is non-finite, the span is 0, or (step) the error
        never enters the band.
    """
    tt, yy, rr = _signals(t, altitude, altitude_ref)
    if kind not in ("step", "tracking"):
        raise ValueError(f"kind must be 'step' or 'tracking', got {kind!r}")
    if not (np.all(np.isfinite(yy)) and np.all(np.isfinite(rr))):
        return math.nan
    span = _span(yy, rr)
    if span == 0.0:
        return math.nan
    e = yy - rr
    if kind == "step":
        inside = np.flatnonzero(np.abs(e) <= band * span)
        if inside.size == 0:
            return math.nan
        e = e[inside[0] :]
    return _sign_changes(e, deadband * span)


def corner_error_ratio(
    t: ArrayLike,
    altitude: ArrayLike,
    altitude_ref: ArrayLike,
    corners: Sequence[float],
    *,
    window: float = CORNER_WINDOW,
) -> dict[str, float]:
    """How much larger the tracking error is near the corners of a reference than elsewhere.

    Parameters
    ----------
    t : array_like, shape (K,)
        Sample times, s, strictly increasing.
    altitude, altitude_ref : array_like, shape (K,)
        Altitude and its reference, m.
    corners : sequence of float
        Times at which the reference changes direction or speed, s.
    window : float, optional
        Half-width of the window around each corner, s (> 0).

    Returns
    -------
    dict
        ``corner_max_abs_error`` (m): max ``|e|`` over samples within ``window`` of a corner;
        ``off_corner_max_abs_error`` (m): max ``|e|`` over every other sample;
        ``corner_error_ratio``: their ratio (inf when the error elsewhere is exactly 0 and
        not at the corners; NaN when both are 0, when a window or its complement holds no
        sample, or a sample is non-finite).
    """
    tt, yy, rr = _signals(t, altitude, altitude_ref)
    if not window > 0.0:
        raise ValueError(f"window must be > 0, got {window!r}")
    nan = {
        "corner_max_abs_error": math.nan,
        "off_corner_max_abs_error": math.nan,
        "corner_error_ratio": math.nan,
    }
    if not (np.all(np.isfinite(yy)) and np.all(np.isfinite(rr))) or not corners:
        return nan
    near = np.zeros(tt.shape, dtype=bool)
    for tc in corners:
        near |= np.abs(tt - float(tc)) <= window
    if not near.any() or near.all():
        return nan
    err = np.abs(yy - rr)
    at, off = float(np.max(err[near])), float(np.max(err[~near]))
    if off == 0.0:
        ratio = math.inf if at > 0.0 else math.nan
    else:
        ratio = at / off
    return {
        "corner_max_abs_error": at,
        "off_corner_max_abs_error": off,
        "corner_error_ratio": ratio,
    }


def extra_metrics(
    t: ArrayLike, altitude: ArrayLike, altitude_ref: ArrayLike, scenario_name: str
) -> dict[str, float]:
    """The per-run metrics the claims read beyond :func:`quadanalysis.metrics.response_metrics`.

    Parameters
    ----------
    t : array_like, shape (K,)
        Sample times, s (``SimulationResult.t``).
    altitude, altitude_ref : array_like, shape (K,)
        Altitude h and its reference, m (``SimulationResult.altitude``/``altitude_ref``).
    scenario_name : str
        A scenario of :data:`quadanalysis.scenarios.SCENARIOS` (its kind decides how
        oscillations are counted; its reference's ``corner_times``, if any, give the corners).

    Returns
    -------
    dict
        ``oscillation_count`` (:func:`oscillation_count` with the default deadband of 0.1 %
        of the span and, for a step, counted from the first entry into the 2 % band),
        ``error_sign_changes`` (the same count with no deadband: includes chattering),
        ``corner_max_abs_error``, ``off_corner_max_abs_error``, ``corner_error_ratio``
        (:func:`corner_error_ratio` with ±1 s windows; NaN for a scenario without corners).
        All floats.
    """
    from quadanalysis.scenarios import get_scenario

    spec = get_scenario(scenario_name)
    kind = "step" if spec.kind == "step" else "tracking"
    out = {
        "oscillation_count": float(oscillation_count(t, altitude, altitude_ref, kind)),
        "error_sign_changes": float(
            oscillation_count(t, altitude, altitude_ref, kind, deadband=0.0)
        ),
    }
    corners = getattr(spec.reference, "corner_times", None)
    if corners:
        out.update(corner_error_ratio(t, altitude, altitude_ref, corners))
    else:
        _signals(t, altitude, altitude_ref)
        out.update(
            corner_max_abs_error=math.nan,
            off_corner_max_abs_error=math.nan,
            corner_error_ratio=math.nan,
        )
    return out
