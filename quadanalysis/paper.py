"""The paper's claims (sections 4-5) as data, judged against our numbers.

``paper_results/claims.toml`` lists every statement of the paper's sections 4 and 5, split into
the *parts* a compound sentence makes, each with the quantitative criteria we judge it by and
the reason for every threshold. This module loads and validates that file
(:func:`load_claims`), evaluates the criteria against a study's results (:func:`evaluate_claims`;
the verdict scale is :mod:`quadanalysis.verdicts`), fills the file's text templates with the
numbers of the run (:func:`render_text`) and computes the few per-run metrics the criteria need
beyond :mod:`quadanalysis.metrics` (:func:`extra_metrics`).

The criterion language
----------------------
A criterion is one comparison, written in a tiny language that is tokenized and parsed here by
hand; nothing is ever passed to ``eval``. Grammar (EBNF)::

    criterion  = expr comparator expr { comparator expr } [ tolerance ] ;
    comparator = "<" | "<=" | ">" | ">=" | "==" | "!=" | "~=" ;
    tolerance  = "within" number [ "%" ] ;
    expr       = term { ( "+" | "-" ) term } ;
    term       = factor { ( "*" | "/" ) factor } ;
    factor     = operand | "(" expr ")" ;
    operand    = number | "true" | "false" | path | function "(" expr { "," expr } ")" ;
    function   = "abs" | "min" | "max" ;
    path       = word { "." ( word | integer | "*" [ "[" word "]" ] ) } ;
    word       = letter { letter | digit | "_" | "-" } ;

* A path is a dotted key path into the results dict; an integer segment indexes a list
  (negative counts from the end); ``*`` maps over every element of a list (or value of a
  dict) and may only appear inside ``min``/``max``, which flatten lists (a path whose value
  is a list of numbers may also be given to ``min``/``max`` directly). ``*[key]`` keeps only
  the elements whose ``key`` is true (``over_alpha.*[stable]``: the stable designs only).
  Words may contain ``-`` (``open-loop``) but never start with ``_`` (no dunder can be named).
* Arithmetic needs spaces around its operators (``a - 1``; ``a-1`` is one word). It applies to
  numbers only; a division by zero makes the criterion "not evaluated".
* Chains compare pairwise, ``0 < a < 5`` meaning ``0 < a and a < 5``.
* ``a ~= b within 5%`` holds when ``|a - b| <= 0.05 |b|`` (relative to the right-hand side,
  the paper's value); ``a ~= b within 0.1`` when ``|a - b| <= 0.1``. ``~=`` needs ``within``,
  ``within`` needs a single ``~=``.
* Booleans in the results compare with the literals ``true``/``false`` through ``==`` and
  ``!=`` only; ordering a boolean, or comparing a boolean with a number, is a type error.
* A criterion must read at least one path.

Evaluation never raises on the results: a missing key, a NaN, a non-number or a type error
makes the criterion "not evaluated" with a reason that names the path.

Text templates
--------------
The ``says``, ``how``, ``threshold``, ``untestable``, ``measured`` and ``explanation`` texts of
the claims file are jinja2 templates (sandboxed, strict) filled from the results of the run, so
that no number or setting is typed into them: ``{{ st.mpc.dt|num }} s`` prints the MPC sample
time of this run. :func:`template_context` lists the names they can use.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path as FilePath
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from quadanalysis.controllers.registry import REGISTRY
from quadanalysis.formatting import format_number
from quadanalysis.table1 import paper_results_dir
from quadanalysis.verdicts import (
    VERDICTS,
    claim_verdict,
    part_result,
    verdict_counts,
)

__all__ = [
    "VERDICTS",
    "CLAIM_FIELDS",
    "PART_FIELDS",
    "Criterion",
    "Part",
    "Claim",
    "parse_criterion",
    "load_claims",
    "evaluate_criterion",
    "evaluate_claims",
    "render_text",
    "template_context",
    "prose_number",
    "verdict_counts",
    "extra_metrics",
    "oscillation_count",
    "corner_error_ratio",
]

#: The fields a ``[[claim]]`` table has (``part`` is its array of ``[[claim.part]]`` tables).
CLAIM_FIELDS: tuple[str, ...] = ("id", "quote", "section", "figures", "explanation", "part")
#: The fields a ``[[claim.part]]`` table may have. ``says`` always; then either ``criteria``
#: and ``how`` (and ``threshold`` when a criterion holds a number), or ``untestable``.
PART_FIELDS: tuple[str, ...] = ("says", "criteria", "how", "threshold", "untestable", "measured")
_SECTIONS = ("4", "5")
_FIGURES = range(1, 10)  # the paper has Figures 1 to 9
_ID_RE = re.compile(r"^[a-z0-9]+(?:-[a-z0-9]+)*$")
_FUNCTIONS = {"abs": (1, 1), "min": (1, None), "max": (1, None)}
_KEYWORDS = {"true", "false", "within"} | set(_FUNCTIONS)
_COMPARATORS = ("<=", ">=", "==", "!=", "~=", "<", ">")
_ARITHMETIC = ("+", "-", "*", "/")

# --------------------------------------------------------------------------------------------
# tokenizer and parser
# --------------------------------------------------------------------------------------------

_WORD = r"[A-Za-z][A-Za-z0-9_\-]*"
_SEGMENT = rf"(?:{_WORD}|-?\d+|\*(?:\[{_WORD}\])?)"
_TOKEN_RE = re.compile(
    rf"""
    (?P<space>\s+)
  | (?P<path>{_WORD}(?:\.{_SEGMENT})*)
  | (?P<number>-?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)
  | (?P<op><=|>=|==|!=|~=|<|>)
  | (?P<arith>[+\-*/](?=\s))
  | (?P<punct>[(),%])
    """,
    re.VERBOSE,
)


@dataclass(frozen=True)
class _Token:
    kind: str  # "path", "word" (keyword), "number", "op", "arith", "punct", "end"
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
        return any(isinstance(s, str) and s.startswith("*") for s in self.segments)


@dataclass(frozen=True)
class _Call:
    name: str
    args: tuple[_Node, ...]


@dataclass(frozen=True)
class _BinOp:
    op: str
    left: _Node
    right: _Node


_Node = _Literal | _Path | _Call | _BinOp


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

    def expr(self) -> _Node:
        node = self.term()
        while self.peek().kind == "arith" and self.peek().text in "+-":
            op = self.take().text
            node = _BinOp(op, node, self.term())
        return node

    def term(self) -> _Node:
        node = self.factor()
        while self.peek().kind == "arith" and self.peek().text in "*/":
            op = self.take().text
            node = _BinOp(op, node, self.factor())
        return node

    def factor(self) -> _Node:
        if self.peek().kind == "punct" and self.peek().text == "(":
            self.take()
            node = self.expr()
            self.expect("punct", ")")
            return node
        return self.operand()

    def operand(self) -> _Node:
        token = self.take()
        if token.kind == "number":
            return _Literal(float(token.text))
        if token.kind == "word" and token.text in ("true", "false"):
            return _Literal(token.text == "true")
        if token.kind == "word" and token.text in _FUNCTIONS:
            self.expect("punct", "(")
            args = [self.expr()]
            while self.peek().text == ",":
                self.take()
                args.append(self.expr())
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
        operands = [self.expr()]
        ops: list[str] = []
        while self.peek().kind == "op":
            ops.append(self.take().text)
            operands.append(self.expr())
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
            for path in _bare_wildcards(node):
                raise _ParseError(f"path {path.text!r} with '*' must be inside min() or max()")
        if not any(_paths(node) for node in operands):
            raise _ParseError("a criterion must read at least one result path")
        return _Comparison(tuple(operands), tuple(ops), tolerance, relative)


def _paths(node: _Node) -> list[_Path]:
    if isinstance(node, _Path):
        return [node]
    if isinstance(node, _Call):
        return [p for arg in node.args for p in _paths(arg)]
    if isinstance(node, _BinOp):
        return _paths(node.left) + _paths(node.right)
    return []


def _bare_wildcards(node: _Node) -> list[_Path]:
    """'*' paths outside min()/max() (not allowed: a comparison needs one value)."""
    if isinstance(node, _Path):
        return [node] if node.wildcard else []
    if isinstance(node, _BinOp):
        return _bare_wildcards(node.left) + _bare_wildcards(node.right)
    if isinstance(node, _Call) and node.name == "abs":
        return [p for arg in node.args for p in _bare_wildcards(arg)]
    if isinstance(node, _Call):
        # min()/max() take a '*' path as a direct argument only
        return [p for arg in node.args if not isinstance(arg, _Path) for p in _bare_wildcards(arg)]
    return []


def _literals(node: _Node) -> list[float]:
    """The numbers written into a criterion (thresholds that need a stated reason)."""
    if isinstance(node, _Literal):
        return [] if isinstance(node.value, bool) else [float(node.value)]
    if isinstance(node, _Call):
        return [x for arg in node.args for x in _literals(arg)]
    if isinstance(node, _BinOp):
        return _literals(node.left) + _literals(node.right)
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

    @property
    def numbers(self) -> tuple[float, ...]:
        """The numbers written into it, and the tolerance of a ``~=`` (thresholds)."""
        found = [x for node in self._tree.operands for x in _literals(node)]
        if self._tree.tolerance is not None:
            found.append(self._tree.tolerance)
        return tuple(found)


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
class Part:
    """One statement of a (possibly compound) claim, with how it is judged.

    Attributes
    ----------
    says : str
        What this part of the claim states, in a few words (template).
    criteria : tuple of Criterion
        Empty for a part the paper gives nothing to measure by.
    how : str
        How it is judged, in plain language (template).
    threshold : str
        The reason for every number in its criteria (template); "" when there is none.
    untestable : str
        Why it cannot be tested (template), for a part without criteria; "" otherwise.
    measured : str
        The evidence as the reader sees it (template); "" to have it generated from the
        criteria.
    """

    says: str
    criteria: tuple[Criterion, ...] = ()
    how: str = ""
    threshold: str = ""
    untestable: str = ""
    measured: str = ""

    @property
    def testable(self) -> bool:
        return bool(self.criteria)


@dataclass(frozen=True)
class Claim:
    """One statement of the paper, its parts and the explanation of the outcome.

    Attributes
    ----------
    id : str
        Stable kebab-case identifier.
    quote : str
        The statement, verbatim from the paper (``...`` marks an elision).
    section : {"4", "5"}
    figures : tuple of int
        Paper figure numbers it refers to.
    parts : tuple of Part
    explanation : str
        What our run shows beyond the verdict and why it might not reproduce (template: every
        number in it comes from the run).
    """

    id: str
    quote: str
    section: str
    figures: tuple[int, ...]
    parts: tuple[Part, ...]
    explanation: str
    criteria: tuple[Criterion, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "criteria", tuple(c for p in self.parts for c in p.criteria))


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _claim_error(source: str, claim_id: str, field: str, message: str) -> ValueError:
    return ValueError(_one_line(f"{source}: claim {claim_id!r}, field {field!r}: {message}"))


def _text_field(raw: Mapping[str, Any], key: str, source: str, label: str, where: str) -> str:
    value = raw.get(key, "")
    if not isinstance(value, str):
        raise _claim_error(source, label, where, "must be a string")
    return value


def _validate_part(raw: Any, index: int, source: str, label: str) -> Part:
    where = f"part[{index}]"
    if not isinstance(raw, Mapping):
        raise _claim_error(source, label, where, "must be a table")
    for key in raw:
        if key not in PART_FIELDS:
            raise _claim_error(
                source, label, f"{where}.{key}",
                f"unknown field (allowed: {', '.join(PART_FIELDS)})",
            )  # fmt: skip
    texts = {key: _text_field(raw, key, source, label, f"{where}.{key}")
             for key in PART_FIELDS if key != "criteria"}  # fmt: skip
    if not texts["says"].strip():
        raise _claim_error(source, label, f"{where}.says", "must be a non-empty string")
    if "criteria" not in raw:
        if not texts["untestable"].strip():
            raise _claim_error(
                source, label, f"{where}.criteria",
                "missing (a part without criteria needs 'untestable': why it cannot be tested)",
            )  # fmt: skip
        for key in ("how", "threshold", "measured"):
            if texts[key]:
                raise _claim_error(source, label, f"{where}.{key}", "a part without criteria "
                                   "has no " + key)  # fmt: skip
        return Part(says=texts["says"], untestable=texts["untestable"])
    if texts["untestable"]:
        raise _claim_error(source, label, f"{where}.untestable",
                           "a part with criteria is testable")  # fmt: skip
    criteria_raw = raw["criteria"]
    if not isinstance(criteria_raw, list) or not criteria_raw:
        raise _claim_error(source, label, f"{where}.criteria",
                           "must be a non-empty list of strings")  # fmt: skip
    criteria: list[Criterion] = []
    for k, text in enumerate(criteria_raw):
        try:
            criteria.append(parse_criterion(text))
        except ValueError as err:
            raise _claim_error(source, label, f"{where}.criteria[{k}]", str(err)) from None
    if not texts["how"].strip():
        raise _claim_error(source, label, f"{where}.how",
                           "must say how the part is judged")  # fmt: skip
    if any(c.numbers for c in criteria) and not texts["threshold"].strip():
        raise _claim_error(
            source, label, f"{where}.threshold",
            "missing: a criterion holds a number, and every threshold needs its reason",
        )  # fmt: skip
    return Part(says=texts["says"], criteria=tuple(criteria), how=texts["how"],
                threshold=texts["threshold"], measured=texts["measured"])  # fmt: skip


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
    for key in ("quote", "explanation"):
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
    parts_raw = raw["part"]
    if not isinstance(parts_raw, list) or not parts_raw:
        raise _claim_error(source, label, "part", "must be one or more [[claim.part]] tables")
    parts = tuple(_validate_part(p, k, source, label) for k, p in enumerate(parts_raw))
    return Claim(
        id=claim_id,
        quote=raw["quote"],
        section=raw["section"],
        figures=tuple(figures),
        parts=parts,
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
        type, a duplicate id, a criterion that does not parse, a threshold without its
        reason; also for invalid TOML or unknown top-level keys.
    """
    file = FilePath(path) if path is not None else paper_results_dir() / "claims.toml"
    with open(file, "rb") as handle:
        content = handle.read()
    # a study judges the claims several times (its own, the limited runs', each sensitivity
    # variant's): the file is parsed and checked once per content
    known = _LOADED_CLAIMS.get((str(file), content))
    if known is None:
        known = _LOADED_CLAIMS[(str(file), content)] = tuple(_parse_claims(content, file.name))
    return list(known)


#: Claims files parsed so far: (path, content) → the claims (frozen dataclasses, shared).
_LOADED_CLAIMS: dict[tuple[str, bytes], tuple[Claim, ...]] = {}


def _parse_claims(content: bytes, source: str) -> list[Claim]:
    try:
        data = tomllib.loads(content.decode("utf-8"))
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


def _keep(value: Any, key: str | None) -> bool:
    return key is None or (isinstance(value, Mapping) and value.get(key) is True)


def _lookup(results: Any, path: _Path) -> Any:
    """The value at ``path`` (a list for a ``*`` path); _NotEvaluated naming a missing key."""
    current: list[Any] = [results]
    walked: list[str] = []
    for segment in path.segments:
        walked_text = ".".join(walked) or "<results>"
        nxt: list[Any] = []
        for value in current:
            if isinstance(segment, str) and segment.startswith("*"):
                only = segment[2:-1] if segment != "*" else None
                if isinstance(value, Mapping):
                    nxt.extend(v for v in value.values() if _keep(v, only))
                elif isinstance(value, list | tuple):
                    nxt.extend(v for v in value if _keep(v, only))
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
    if value is None:
        raise _NotEvaluated(f"{where} is not defined in this run (null)")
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
    if isinstance(node, _BinOp):
        left, right = _numbers(
            [_value(node.left, results, found), _value(node.right, results, found)],
            f"an operand of '{node.op}'",
        )
        if node.op == "+":
            return left + right
        if node.op == "-":
            return left - right
        if node.op == "*":
            return left * right
        if right == 0.0:
            raise _NotEvaluated("division by zero")
        return left / right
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
    if isinstance(node, _BinOp):
        return f"({_render(node.left)} {node.op} {_render(node.right)})"
    return f"{node.name}({', '.join(_render(a) for a in node.args)})"


def evaluate_criterion(criterion: Criterion, results: Mapping[str, Any]) -> dict[str, Any]:
    """Evaluate one criterion against a results dict; never raises on the results.

    Parameters
    ----------
    criterion : Criterion
    results : mapping
        The results dict (``results.json``).

    Returns
    -------
    dict
        ``expression`` (str), ``status`` ("pass", "fail" or "not evaluated"), ``reason``
        (str or None; why it was not evaluated), ``values`` (each path read → the value
        found, a list for a ``*`` path), ``operands`` (value of each operand, None where not
        found), ``left`` and ``right`` (first and last operand), ``difference`` and
        ``allowed`` (``|left - right|`` and the tolerance in the unit of ``right``, for
        ``~=`` only), ``summary`` (one phrase with the numbers, 3 significant figures,
        naming the result paths) and ``text`` (the same for a reader: quantities named in
        words, no paths).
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
    out["text"] = _reader_text(tree, out, results)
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


# --------------------------------------------------------------------------------------------
# the reader's text: quantities in words, numbers in prose
# --------------------------------------------------------------------------------------------

_SUPERSCRIPTS = str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻")


def prose_number(value: Any, digits: int = 3) -> str:
    """A number as running text prints it: ``digits`` significant figures, a true minus sign,
    powers of ten as ``2.35 × 10⁴``; booleans as yes/no; None and NaN as "—".

    Parameters
    ----------
    value : float, int, bool, str or None
    digits : int
        Significant figures.

    Returns
    -------
    str
    """
    if value is None:
        return "—"
    if isinstance(value, bool | np.bool_):
        return "yes" if value else "no"
    if isinstance(value, str):
        return value
    if isinstance(value, int | np.integer):
        return str(int(value)).replace("-", "−")
    number = float(value)
    if math.isnan(number):
        return "—"
    if math.isinf(number):
        return "∞" if number > 0 else "−∞"
    if number == 0.0:
        return "0"
    rounded = float(f"{number:.{digits}g}")  # the exponent after rounding: 9.996 → 10.0
    exponent = math.floor(math.log10(abs(rounded)))
    if -3 <= exponent < 4:
        text = _trim(f"{rounded:.{max(digits - 1 - exponent, 0)}f}")
    else:
        mantissa = _trim(f"{rounded / 10.0**exponent:.{max(digits - 1, 0)}f}")
        text = f"{mantissa} × 10{str(exponent).translate(_SUPERSCRIPTS)}"
    return text.replace("-", "−")


def _trim(text: str) -> str:
    """Trailing zeros of a decimal fraction dropped: "1.50" → "1.5", "2.00" → "2"."""
    return text.rstrip("0").rstrip(".") if "." in text else text


_OP_WORDS = {"<": "<", "<=": "≤", ">": ">", ">=": "≥", "==": "=", "!=": "≠", "~=": "≈"}

#: Metric names and units as the reader sees them.
METRIC_NAMES: dict[str, tuple[str, str]] = {
    "rise_time": ("rise time", "s"),
    "settling_time": ("settling time", "s"),
    "overshoot_pct": ("overshoot", "%"),
    "final_error": ("final error h − h_d", "m"),
    "steady_state_error": ("reference minus mean output over the last 5 %", "m"),
    "rmse": ("RMS error", "m"),
    "rmse_after_lag": ("RMS error once its lag is removed", "m"),
    "max_abs_error": ("largest |h − h_d|", "m"),
    "lag": ("lag", "s"),
    "oscillation_count": ("error sign changes", ""),
    "error_sign_changes": ("error sign changes (no deadband)", ""),
    "corner_error_ratio": ("corner-to-elsewhere error ratio", ""),
    "corner_max_abs_error": ("largest error near the corners", "m"),
    "peak_thrust": ("peak U1", "N"),
    "success_rate": ("Monte-Carlo success rate", ""),
}

_STABILITY_NAMES: dict[str, tuple[str, str]] = {
    "spectral_radius": ("closed-loop spectral radius ρ", ""),
    "lyapunov_min_eigenvalue": ("smallest eigenvalue of the Lyapunov matrix P", ""),
    "hessian_condition_number": ("Hessian condition number", ""),
    "paper_dt": ("sample time at which the condition number is the paper's", "s"),
    "dt": ("sample time", "s"),
    "lyapunov_decrease_holds": ("V̇ ≤ −Ka|s| until reaching, nominal plant", ""),
    "mismatch_check_holds": ("V̇ ≤ −η|s| on the perturbed plants inside the bound", ""),
    "mismatch_check_fails_beyond": ("the check fails on a plant beyond the bound", ""),
    "reaching_time_measured": ("measured reaching time", "s"),
    "reaching_time_exact": ("exact nominal reaching time", "s"),
    "reaching_time_lyapunov_bound": ("Lyapunov bound |s0|/Ka", "s"),
    "value_function_monotone": ("optimal cost J* non-increasing", ""),
    "stable": ("closed loop stable", ""),
    "asymptotically_stable": ("asymptotically stable", ""),
    "marginally_stable": ("marginally stable", ""),
}


def _label(path: str) -> tuple[str, str]:
    """A path in words, and the unit of its value."""
    parts = path.split(".")
    names = {n: s.label for n, s in REGISTRY.items()}
    if parts[0] == "scenario_definitions" and len(parts) >= 3:
        if parts[-1] == "duration":
            return f"the {parts[1]}'s duration", "s"
        return f"the {parts[1]}'s {parts[-1].replace('_', ' ')}", "m"
    if parts[0] == "scenarios" and len(parts) >= 4:
        who = names.get(parts[2], parts[2])
        if parts[3] == "diverged":
            return f"{who} diverged on the {parts[1]}", ""
        if parts[3] == "controller_step":
            return f"{who} sample time", "s"
        if parts[3] == "metrics" and len(parts) == 5:
            name, unit = METRIC_NAMES.get(parts[4], (parts[4].replace("_", " "), ""))
            return f"{who} {name} on the {parts[1]}", unit
        if parts[3] == "settings" and len(parts) == 5:
            return f"{who} {parts[4]}", ""
    if parts[0] == "table1" and len(parts) == 3:
        if parts[1] == "stability":
            return "the paper's condition number", ""
        return f"Table 1 {parts[2]}", ""
    if parts[0] == "stability" and len(parts) >= 3:
        if parts[1] == "mpc" and "over_alpha" in parts:
            return "condition number of the stable weighted designs (α > 1)", ""
        who = "open loop" if parts[1] == "open_loop" else names.get(parts[1], parts[1])
        name, unit = _STABILITY_NAMES.get(parts[-1], (parts[-1].replace("_", " "), ""))
        return f"{who} {name}", unit
    if parts[0] == "robustness":
        if parts[1:] == ["verdict", "smc_most_robust"]:
            return "the robustness study finds SMC the most robust", ""
        if parts[1] == "summary" and len(parts) >= 4:
            who = names.get(parts[2], parts[2])
            name, unit = METRIC_NAMES.get(parts[3], (parts[3].replace("_", " "), ""))
            stat = {"p95": " (95th percentile)", "median": " (median)"}.get(parts[-1], "")
            if stat:
                name = f"Monte-Carlo {name}"
            return f"{who} {name}{stat}", unit
    if parts[0] == "open_loop" and len(parts) == 3:
        what = {"final_altitude": "final altitude",
                "expected_final_altitude": "closed-form (U1/m − g) t²/2"}  # fmt: skip
        return f"free fall {what.get(parts[2], parts[2].replace('_', ' '))}", "m"
    return " ".join(p.replace("_", " ") for p in parts[-2:]), ""


def _with_unit(value: Any, unit: str) -> str:
    text = prose_number(value)
    if unit and isinstance(value, int | float) and not isinstance(value, bool):
        return f"{text} %" if unit == "%" else f"{text} {unit}"
    return text


def _describe(node: _Node, value: Any) -> str:
    """An operand in words with its value."""
    if isinstance(node, _Literal):
        return prose_number(node.value)
    if isinstance(node, _Path):
        name, unit = _label(node.text)
        return f"{name} {_with_unit(value, unit)}" if value is not None else name
    if isinstance(node, _Call):
        inner = [_label(a.text)[0] if isinstance(a, _Path) else _render(a) for a in node.args]
        units = [_label(a.text)[1] for a in node.args if isinstance(a, _Path)]
        unit = units[0] if units else ""
        word = {"min": "the smallest of", "max": "the largest of", "abs": "|"}[node.name]
        if node.name == "abs":
            text = f"|{inner[0]}|"
        elif len(inner) == 1:
            text = f"{word.replace(' of', '')} {inner[0]}"
        else:
            text = f"{word} {', '.join(inner[:-1])} and {inner[-1]}"
        return f"{text} {_with_unit(value, unit)}" if value is not None else text
    # arithmetic: a threshold derived from the run (2 % of the step); the part's "how" says
    # how, the reader sees its value
    paths = _paths(node)
    unit = _label(paths[0].text)[1] if paths else ""
    return _with_unit(value, unit) if value is not None else _render(node)


_MARKS = {"pass": "✓", "fail": "✗", "not evaluated": "?"}


def _reader_text(tree: _Comparison, out: dict[str, Any], results: Any) -> str:
    operands = tree.operands
    if (
        len(tree.ops) == 1
        and tree.ops[0] in ("==", "!=")
        and any(isinstance(n, _Literal) and isinstance(n.value, bool) for n in operands)
    ):
        # "MPC diverged on the step: no ✓" rather than "... no = no"
        k = 0 if not isinstance(operands[0], _Literal) else 1
        name = _describe(operands[k], None)
        value = out["operands"][k]
        if out["status"] == "not evaluated":
            return f"{name}: cannot be evaluated ({out['reason']})"
        return f"{name}: {prose_number(value)} {_MARKS[out['status']]}"
    pieces = []
    for k, node in enumerate(operands):
        pieces.append(_describe(node, out["operands"][k]))
        if k < len(tree.ops):
            pieces.append(_OP_WORDS[tree.ops[k]])
    phrase = " ".join(pieces)
    if tree.tolerance is not None:
        tol = f"{prose_number(100 * tree.tolerance)} %" if tree.relative else prose_number(
            tree.tolerance)  # fmt: skip
        phrase += f" within {tol}"
        if out["difference"] is not None and out["right"]:
            off = 100 * out["difference"] / abs(out["right"])
            phrase += f" (off by {prose_number(off)} %)"
    if out["status"] == "not evaluated":
        return f"{phrase}: cannot be evaluated ({out['reason']})"
    return f"{phrase} {_MARKS[out['status']]}"


# --------------------------------------------------------------------------------------------
# text templates
# --------------------------------------------------------------------------------------------


def _template_env() -> Any:
    from jinja2 import StrictUndefined
    from jinja2.sandbox import ImmutableSandboxedEnvironment

    env = ImmutableSandboxedEnvironment(
        undefined=StrictUndefined, autoescape=False, keep_trailing_newline=False
    )
    env.filters["num"] = lambda v, digits=3: prose_number(v, digits)
    env.filters["pct"] = lambda v, digits=3: prose_number(100.0 * v, digits) + " %"
    env.filters["plain"] = lambda v: str(v).replace("_", " ")
    env.filters["label"] = lambda v: REGISTRY[v].label if v in REGISTRY else str(v)
    env.filters["words"] = _words
    env.filters["lookup"] = lambda keys, mapping: [mapping.get(k, k) for k in keys or []]
    env.filters["log10"] = lambda v: math.log10(v) if v and v > 0 else math.nan
    env.filters["dominant"] = _dominant
    return env


def _dominant(pairs: Any) -> list[float]:
    """The [re, im] pair of largest modulus (the dominant eigenvalue), with im ≥ 0."""
    pairs = [p for p in pairs or [] if isinstance(p, list | tuple) and len(p) == 2]
    if not pairs:
        return [math.nan, 0.0]
    re_part, im_part = max(pairs, key=lambda p: (math.hypot(p[0], p[1]), p[1]))
    return [float(re_part), abs(float(im_part))]


_ENV: Any = None
_COMPILED: dict[str, Any] = {}


def _words(items: Any) -> str:
    """["a", "b", "c"] → "a, b and c"."""
    items = [str(i).replace("_", " ") for i in (items or [])]
    if not items:
        return "none"
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def template_context(results: Mapping[str, Any]) -> dict[str, Any]:
    """The names the claims file's text templates can use.

    ``r`` is the whole results dict; shortcuts: ``m`` (scenario → controller → metrics),
    ``run`` (scenario → controller → the run's entry), ``st`` (stability), ``rb``
    (robustness, None when not computed), ``sd`` (scenario definitions), ``ctl``
    (controllers: labels, colours), ``vehicle`` (preset and parameters), ``hover`` (m g, N),
    ``step`` / ``trapezoid`` (the scenarios' numbers: ``step.height``, ``step.duration``,
    ``trapezoid.height``, ``.rate``, ``.hold``, ``.t_start``, ``.duration``), ``defs`` (the
    metrics' definitions: windows, deadbands) and ``limited`` (the runs with thrust limits).
    """

    def mapping(value: Any) -> Mapping[str, Any]:
        return value if isinstance(value, Mapping) else {}

    scenarios = mapping(results.get("scenarios"))
    runs = {s: dict(g) for s, g in scenarios.items() if isinstance(g, Mapping)}
    metrics = {s: {c: (e.get("metrics") or {}) for c, e in g.items() if isinstance(e, Mapping)}
               for s, g in runs.items()}  # fmt: skip
    definitions = mapping(results.get("scenario_definitions"))
    parameters = mapping(results.get("parameters"))
    values = {row["name"]: row["value"] for row in parameters.get("rows", [])}
    derived = mapping(parameters.get("derived"))

    def scenario_numbers(name: str) -> dict[str, Any]:
        spec = definitions.get(name) or {}
        ref = spec.get("reference") or {}
        out = {"duration": spec.get("duration")}
        if ref.get("type") == "Step":
            out["height"] = abs(ref.get("final", 0.0) - ref.get("initial", 0.0))
        if ref.get("type") == "Trapezoid":
            out.update(height=abs(ref.get("target", 0.0) - ref.get("initial", 0.0)),
                       rate=ref.get("rate"), hold=ref.get("hold"),
                       t_start=ref.get("t_start"))  # fmt: skip
        return out

    return {
        "r": results,
        "m": metrics,
        "run": runs,
        "st": results.get("stability") or {},
        "rb": results.get("robustness"),
        "sd": definitions,
        "ctl": results.get("controllers") or {},
        "vehicle": {"preset": (results.get("provenance") or {}).get("vehicle_preset"), **values},
        "hover": derived.get("hover_thrust"),
        "step": scenario_numbers("step"),
        "trapezoid": scenario_numbers("trapezoid"),
        "defs": results.get("metric_definitions") or {},
        "limited": results.get("limited") or {},
    }


def render_text(template: str, context: Mapping[str, Any]) -> tuple[str, str | None]:
    """Fill one text template of the claims file.

    Parameters
    ----------
    template : str
        jinja2 text (``{{ st.mpc.dt|num }} s``).
    context : mapping
        From :func:`template_context` (plus the claim's own parts and verdict).

    Returns
    -------
    text : str
        The filled text, whitespace normalised; when a name it reads is missing in this run,
        the text says so instead.
    error : str or None
        Why it could not be filled (None when it was).
    """
    global _ENV
    if not template:
        return "", None
    if _ENV is None:
        _ENV = _template_env()
    try:
        compiled = _COMPILED.get(template)
        if compiled is None:
            # compiling is the costly part, and every study evaluates the claims several times
            compiled = _COMPILED[template] = _ENV.from_string(template)
        text = compiled.render(**context)
    except Exception as error:  # a name missing in this run: say so, never crash the report
        message = _one_line(str(error)) or type(error).__name__
        return f"(not available in this run: {message})", message
    return _one_line(text), None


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
        ``results.json`` as the study builds it (``scenarios``, ``stability``, ``table1``,
        ``robustness``, ...); any part may be missing (the criteria reading it are then "not
        evaluated", the parts not testable).
    claims : sequence of Claim, optional
        Default :func:`load_claims` ().

    Returns
    -------
    list of dict
        Per claim, in file order: ``id``, ``quote`` (LaTeX turned into text),
        ``quote_source``, ``section``, ``figures`` (list), ``parts`` (each: ``says``,
        ``result`` (:data:`quadanalysis.verdicts.PART_RESULTS`), ``how``, ``threshold``,
        ``untestable``, ``measured``, ``criteria`` (:func:`evaluate_criterion` dicts)),
        ``criteria`` (every part's, flattened), ``criterion_text`` (the parts' ``how``
        joined), ``verdict`` (:data:`quadanalysis.verdicts.VERDICTS`), ``complete`` (every
        criterion could be evaluated), ``evidence`` (one sentence with the measured numbers,
        in words), ``explanation`` (the filled template), ``show_explanation`` (the
        verdict is not "reproduced") and ``text_errors`` (templates that could not be
        filled, empty normally).
    """
    claims = load_claims() if claims is None else claims
    context = template_context(results)
    out: list[dict[str, Any]] = []
    for claim in claims:
        errors: list[str] = []

        def fill(template: str, local: Mapping[str, Any], errors: list[str] = errors) -> str:
            text, error = render_text(template, local)
            if error is not None:
                errors.append(error)
            return text

        parts = []
        for part in claim.parts:
            criteria = [evaluate_criterion(c, results) for c in part.criteria]
            result = part_result([c["status"] for c in criteria], part.testable)
            local = {**context, "criteria": criteria, "result": result}
            measured = fill(part.measured, local) if part.measured else "; ".join(
                c["text"] for c in criteria)  # fmt: skip
            parts.append(
                {
                    "says": fill(part.says, local),
                    "result": result,
                    "how": fill(part.how, local),
                    "threshold": fill(part.threshold, local),
                    "untestable": fill(part.untestable, local),
                    "measured": measured,
                    "criteria": criteria,
                }
            )
        verdict = claim_verdict([p["result"] for p in parts])
        flat = [c for p in parts for c in p["criteria"]]
        local = {**context, "parts": parts, "verdict": verdict}
        evidence = "; ".join(
            f"{p['says']}: {p['result']}" + (f" ({p['measured']})" if p["measured"] else "")
            for p in parts
        )
        out.append(
            {
                "id": claim.id,
                "quote": display_quote(claim.quote),
                "quote_source": claim.quote,
                "section": claim.section,
                "figures": list(claim.figures),
                "parts": parts,
                "criteria": flat,
                "criterion_text": " ".join(p["how"] for p in parts if p["how"]),
                "verdict": verdict,
                "complete": all(c["status"] != "not evaluated" for c in flat),
                "evidence": evidence + ".",
                "explanation": fill(claim.explanation, local),
                "show_explanation": verdict != "reproduced",
                "text_errors": errors,
            }
        )
    return out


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
