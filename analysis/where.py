"""A small, safe filter language for `rolldeck ls --where` (no Python eval).

Grammar (keywords case-insensitive)::

    expr    := and ("or" and)*
    and     := not ("and" not)*
    not     := "not" not | cmp
    cmp     := operand (("==" | "=" | "!=" | "<" | "<=" | ">" | ">=") operand)?
    operand := NUMBER | 'string' | "string" | true | false | null | COLUMN | "(" expr ")"

A bare column must be boolean (`success`). Comparisons with a missing value (null, e.g.
the reward of an incomplete episode) are unknown, and an unknown row is not selected
(SQL's three-valued logic).
"""

from __future__ import annotations

import operator
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from analysis.errors import AnalysisError

_TOKEN = re.compile(
    r"\s*(?:(?P<num>-?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?)|(?P<str>'[^']*'|\"[^\"]*\")"
    r"|(?P<op>==|!=|<=|>=|=|<|>|\(|\))|(?P<name>[A-Za-z_][A-Za-z0-9_./:]*))"
)
_OPS: dict[str, Callable[[Any, Any], bool]] = {
    "==": operator.eq, "=": operator.eq, "!=": operator.ne,
    "<": operator.lt, "<=": operator.le, ">": operator.gt, ">=": operator.ge,
}  # fmt: skip
_KEYWORDS = {"and", "or", "not", "true", "false", "null"}


class FilterSyntaxError(AnalysisError):
    """A `--where` expression that does not parse or names an unknown column."""


@dataclass(frozen=True)
class Node:
    """One node of a parsed filter: ("const", v), ("col", name), (op, left, right), ("not", x)."""

    kind: str
    args: tuple[Any, ...]


def _tokens(text: str) -> list[tuple[str, str]]:
    out, pos = [], 0
    text = text.rstrip()
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if not m or m.end() == pos:
            raise FilterSyntaxError(f"--where: cannot read {text[pos:].strip()!r} (at {pos})")
        kind = m.lastgroup or ""
        value = m.group(kind)
        if kind == "name" and value.lower() in _KEYWORDS:
            kind, value = "kw", value.lower()
        out.append((kind, value))
        pos = m.end()
    return out


class _Parser:
    def __init__(self, text: str, columns: set[str]) -> None:
        self.text, self.columns = text, columns
        self.toks = _tokens(text)
        self.i = 0

    def peek(self) -> tuple[str, str] | None:
        return self.toks[self.i] if self.i < len(self.toks) else None

    def take(self) -> tuple[str, str]:
        tok = self.peek()
        if tok is None:
            raise FilterSyntaxError(f"--where: {self.text!r} ends too early")
        self.i += 1
        return tok

    def parse(self) -> Node:
        if not self.toks:
            raise FilterSyntaxError("--where: empty expression")
        node = self.expr()
        if self.peek() is not None:
            raise FilterSyntaxError(f"--where: unexpected {self.peek()[1]!r} in {self.text!r}")  # type: ignore[index]
        return node

    def expr(self) -> Node:
        node = self.conj()
        while self.peek() == ("kw", "or"):
            self.take()
            node = Node("or", (node, self.conj()))
        return node

    def conj(self) -> Node:
        node = self.neg()
        while self.peek() == ("kw", "and"):
            self.take()
            node = Node("and", (node, self.neg()))
        return node

    def neg(self) -> Node:
        if self.peek() == ("kw", "not"):
            self.take()
            return Node("not", (self.neg(),))
        return self.cmp()

    def cmp(self) -> Node:
        left = self.operand()
        tok = self.peek()
        if tok and tok[0] == "op" and tok[1] in _OPS:
            self.take()
            return Node(tok[1], (left, self.operand()))
        return left

    def operand(self) -> Node:
        kind, value = self.take()
        if kind == "num":
            return Node("const", (float(value) if any(c in value for c in ".eE") else int(value),))
        if kind == "str":
            return Node("const", (value[1:-1],))
        if kind == "kw" and value in ("true", "false", "null"):
            return Node("const", ({"true": True, "false": False, "null": None}[value],))
        if kind == "name":
            if value not in self.columns:
                raise FilterSyntaxError(
                    f"--where: unknown column {value!r}; columns are {', '.join(sorted(self.columns))}"
                )
            return Node("col", (value,))
        if (kind, value) == ("op", "("):
            node = self.expr()
            if self.take() != ("op", ")"):
                raise FilterSyntaxError(f"--where: missing ')' in {self.text!r}")
            return node
        raise FilterSyntaxError(f"--where: unexpected {value!r} in {self.text!r}")


def parse(text: str, columns: set[str]) -> Node:
    """Parses a filter; every column it names must be in `columns`."""
    return _Parser(text, columns).parse()


def _value(node: Node, row: dict[str, Any]) -> Any:
    if node.kind == "const":
        return node.args[0]
    if node.kind == "col":
        return row.get(node.args[0])
    return _truth(node, row)


def _truth(node: Node, row: dict[str, Any]) -> bool | None:
    kind = node.kind
    if kind == "col":
        v = row.get(node.args[0])
        if v is not None and not isinstance(v, bool):
            raise FilterSyntaxError(
                f"--where: column {node.args[0]!r} is not true/false; compare it (e.g. {node.args[0]} > 0)"
            )
        return v
    if kind == "const":
        v = node.args[0]
        if v is not None and not isinstance(v, bool):
            raise FilterSyntaxError(f"--where: {v!r} is not a condition")
        return v
    if kind == "not":
        v = _truth(node.args[0], row)
        return None if v is None else not v
    if kind in ("and", "or"):
        a, b = _truth(node.args[0], row), _truth(node.args[1], row)
        if kind == "and":
            return False if a is False or b is False else (None if a is None or b is None else True)
        return True if a is True or b is True else (None if a is None or b is None else False)
    a, b = _value(node.args[0], row), _value(node.args[1], row)
    if a is None or b is None:
        return None
    try:
        return bool(_OPS[kind](a, b))
    except TypeError as err:
        raise FilterSyntaxError(f"--where: cannot compare {a!r} {kind} {b!r}") from err


def select(rows: list[dict[str, Any]], text: str) -> list[dict[str, Any]]:
    """The rows for which the filter is true (unknown counts as false)."""
    columns = {k for r in rows for k in r}
    node = parse(text, columns)
    return [r for r in rows if _truth(node, r) is True]
