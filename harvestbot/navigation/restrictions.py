"""Planning restrictions on nodes and edges, as LCAS topological_navigation writes them.

A restriction is a boolean expression over atoms with ``&`` (and), ``|`` (or), ``~`` (not) and
parentheses, e.g. ``robot_short``, ``robot_short | robot_tall``, ``'True'``, ``~allowedside_a``.
An atom is ``<condition>_<value>``. We evaluate them the way LCAS's restrictions manager does
(restrictions_manager.py + restrictions_impl.py) for a robot of a known type:

- ``True`` / ``False`` (also the empty string, meaning True);
- ``robot_<type>``: true when ``<type>`` is the configured robot type (case-insensitive);
- ``task_<name>``: true unless a task is given and differs (LCAS's default evaluation is True);
- ``obstacleFree_<m>``: a runtime condition, true at planning time;
- any other condition: false, as LCAS sets unimplemented conditions to False.

The node or edge is admissible for the robot when its expression is true.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

_TOKEN = re.compile(r"\s*(?:(?P<op>[&|~()])|(?P<atom>[A-Za-z0-9_.\-]+))")

#: Conditions that are evaluated at run time by LCAS; at planning time they hold.
RUNTIME_CONDITIONS = frozenset({"obstaclefree"})


def normalise_robot_type(robot_type: str) -> str:
    """``robot_short`` and ``short`` name the same type; returns ``short`` (lower case)."""
    t = robot_type.strip().lower()
    return t[len("robot_") :] if t.startswith("robot_") else t


@dataclass(frozen=True, slots=True)
class _Atom:
    name: str


@dataclass(frozen=True, slots=True)
class _Not:
    arg: _Expr


@dataclass(frozen=True, slots=True)
class _BinOp:
    op: str
    left: _Expr
    right: _Expr


_Expr = _Atom | _Not | _BinOp


class RestrictionSyntaxError(ValueError):
    """A restriction expression that cannot be parsed."""


class _Parser:
    """Recursive descent: or := and ('|' and)*; and := unary ('&' unary)*; unary := '~' unary |
    '(' or ')' | atom."""

    def __init__(self, text: str) -> None:
        self.text = text
        self.tokens: list[tuple[str, str]] = []
        pos = 0
        stripped = text.rstrip()
        while pos < len(stripped):
            m = _TOKEN.match(stripped, pos)
            if m is None or m.end() == pos:
                raise RestrictionSyntaxError(
                    f"unexpected character {stripped[pos:].lstrip()[:1]!r} in restriction {text!r}"
                )
            kind = "op" if m.group("op") else "atom"
            self.tokens.append((kind, m.group(kind)))
            pos = m.end()
        self.i = 0

    def parse(self) -> _Expr:
        if not self.tokens:
            return _Atom("True")
        expr = self._or()
        if self.i != len(self.tokens):
            raise RestrictionSyntaxError(
                f"unexpected {self.tokens[self.i][1]!r} in restriction {self.text!r}"
            )
        return expr

    def _peek(self) -> str | None:
        return self.tokens[self.i][1] if self.i < len(self.tokens) else None

    def _or(self) -> _Expr:
        left = self._and()
        while self._peek() == "|":
            self.i += 1
            left = _BinOp("|", left, self._and())
        return left

    def _and(self) -> _Expr:
        left = self._unary()
        while self._peek() == "&":
            self.i += 1
            left = _BinOp("&", left, self._unary())
        return left

    def _unary(self) -> _Expr:
        if self.i >= len(self.tokens):
            raise RestrictionSyntaxError(f"restriction {self.text!r} ends too early")
        kind, value = self.tokens[self.i]
        self.i += 1
        if value == "~":
            return _Not(self._unary())
        if value == "(":
            inner = self._or()
            if self._peek() != ")":
                raise RestrictionSyntaxError(f"missing ')' in restriction {self.text!r}")
            self.i += 1
            return inner
        if kind == "atom":
            return _Atom(value)
        raise RestrictionSyntaxError(f"unexpected {value!r} in restriction {self.text!r}")


def _atom_value(name: str, robot_type: str, task: str | None) -> bool:
    low = name.lower()
    if low == "true":
        return True
    if low == "false":
        return False
    condition, _, value = low.partition("_")
    if condition == "robot":
        return value == robot_type
    if condition == "task":
        return task is None or value == task.lower()
    return condition in RUNTIME_CONDITIONS


def _evaluate(expr: _Expr, robot_type: str, task: str | None) -> bool:
    if isinstance(expr, _Atom):
        return _atom_value(expr.name, robot_type, task)
    if isinstance(expr, _Not):
        return not _evaluate(expr.arg, robot_type, task)
    left = _evaluate(expr.left, robot_type, task)
    if expr.op == "&":
        return left and _evaluate(expr.right, robot_type, task)
    return left or _evaluate(expr.right, robot_type, task)


def _atoms(expr: _Expr) -> list[str]:
    if isinstance(expr, _Atom):
        return [expr.name]
    if isinstance(expr, _Not):
        return _atoms(expr.arg)
    return _atoms(expr.left) + _atoms(expr.right)


@dataclass(frozen=True, slots=True)
class Restriction:
    """A parsed restriction expression; ``text`` is what the map file says."""

    text: str
    expr: _Expr

    @property
    def unrestricted(self) -> bool:
        """True for the plain ``True`` restriction."""
        return isinstance(self.expr, _Atom) and self.expr.name.lower() == "true"

    def allows(self, robot_type: str, task: str | None = None) -> bool:
        """True when a robot of ``robot_type`` (``short`` or ``robot_short``) may use it."""
        return _evaluate(self.expr, normalise_robot_type(robot_type), task)

    def atoms(self) -> list[str]:
        """The atom names in the expression (for reports)."""
        return _atoms(self.expr)


_CACHE: dict[str, Restriction] = {}


def parse_restriction(value: object) -> Restriction:
    """Parse a restriction as found in a map file (a string, a bool, or None for True).

    Raises RestrictionSyntaxError for a malformed expression.
    """
    if value is None or value is True:
        text = "True"
    elif value is False:
        text = "False"
    elif isinstance(value, str):
        text = value.strip().strip("'\"").strip() or "True"
    else:
        raise RestrictionSyntaxError(f"a restriction must be a string, got {value!r}")
    cached = _CACHE.get(text)
    if cached is None:
        cached = Restriction(text, _Parser(text).parse())
        _CACHE[text] = cached
    return cached
