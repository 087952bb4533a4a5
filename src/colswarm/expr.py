"""Numbers a user types: ``"pi/3"``, ``"2*pi/3"``, ``"-pi/6"``, ``"(1 + 2) * 0.5"``.

A small, safe grammar, read with :mod:`ast` and a whitelist (never ``eval``):
number literals (``3``, ``0.5``, ``1e-3``), the name ``pi``, the binary
operators ``+ - * /``, unary ``+``/``-`` and parentheses.  Anything else (other
names, calls, ``**``, attributes, strings ...) is refused.  The value is what
Python computes for the same expression with ``math.pi``, operation by
operation, so ``number("pi/3") == math.pi / 3`` exactly.

>>> import math
>>> number("pi/3") == math.pi / 3
True
>>> number("-pi/6") == -math.pi / 6
True
>>> number("2*pi/3") == 2 * math.pi / 3
True
"""

from __future__ import annotations

import ast
import math
import operator
from typing import Any

#: longer text is refused before it is parsed (a typed value is short)
MAX_LENGTH = 200
NAMES = {"pi": math.pi}
_BIN: dict[type, Any] = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul,
        ast.Div: operator.truediv}
_UN: dict[type, Any] = {ast.USub: operator.neg, ast.UAdd: operator.pos}
GRAMMAR = "numbers, pi, + - * / and parentheses"


#: the longest error message (a longer one keeps its head and its tail)
MAX_MESSAGE = 2000


def one_line(text: str) -> str:
    """``text`` as one printable line: every character that is not printable (a
    newline, a tab, a control or format character, a lone surrogate of a
    non-UTF-8 file name) written as its escape, and a text longer than
    MAX_MESSAGE shortened in the middle.  What every error message of
    colswarm's readers goes through.

    >>> one_line("a\\nb\\udcff")
    'a\\\\nb\\\\udcff'
    """
    text = str(text)
    if not text.isprintable():
        text = "".join(c if c.isprintable() else
                       ascii(c)[1:-1] if ord(c) > 0xFF or c in "\n\r\t" else f"\\x{ord(c):02x}"
                       for c in text)
    if len(text) > MAX_MESSAGE:
        text = text[: MAX_MESSAGE - 500] + " ... " + text[-495:]
    return text


class ExprError(ValueError):
    """Text that is not an expression of the grammar; the message is one line."""

    def __init__(self, message: object = "") -> None:
        super().__init__(one_line(str(message)))


def _eval(node: ast.AST) -> float | int:
    if isinstance(node, ast.Constant) and type(node.value) in (int, float):
        value: float | int = node.value  # type: ignore[assignment]
        return value
    if isinstance(node, ast.Name) and node.id in NAMES:
        return NAMES[node.id]
    if isinstance(node, ast.BinOp) and type(node.op) in _BIN:
        left, right = _eval(node.left), _eval(node.right)
        try:
            return _BIN[type(node.op)](left, right)  # type: ignore[no-any-return]
        except ZeroDivisionError:
            raise ExprError("division by zero") from None
    if isinstance(node, ast.UnaryOp) and type(node.op) in _UN:
        return _UN[type(node.op)](_eval(node.operand))  # type: ignore[no-any-return, operator]
    if isinstance(node, ast.Name):
        raise ExprError(f"unknown name {node.id!r} (only pi)")
    raise ExprError(f"{ast.unparse(node)!r} is not allowed (only {GRAMMAR})")


def number(text: str) -> float:
    """The finite float an expression of the grammar stands for.

    Parameters
    ----------
    text : str
        e.g. ``"pi/3"``; surrounding spaces are ignored.

    Returns
    -------
    float

    Raises
    ------
    ExprError
        with a one-line reason, for text outside the grammar, a division by
        zero, or a value that is not finite.

    Examples
    --------
    >>> import math
    >>> from colswarm.expr import number
    >>> number("pi/3") == math.pi / 3, number(" (1 + 2) * 0.5 "), number("1e-3")
    (True, 1.5, 0.001)
    >>> number("2**10")
    Traceback (most recent call last):
    ...
    colswarm.expr.ExprError: '2 ** 10' is not allowed (only numbers, pi, + - * / and parentheses)
    """
    if not isinstance(text, str):
        raise ExprError(f"must be a string, got {type(text).__name__}")
    if len(text) > MAX_LENGTH:
        raise ExprError(f"longer than {MAX_LENGTH} characters")
    if not text.strip():
        raise ExprError("an empty expression")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except (SyntaxError, ValueError, RecursionError, MemoryError):  # a NUL, a lone surrogate
        raise ExprError(f"{text!r} does not parse") from None
    try:
        value = float(_eval(tree.body))
    except OverflowError:
        raise ExprError(f"{text!r} is too large") from None
    except RecursionError:
        raise ExprError(f"{text!r} is nested too deeply") from None
    if not math.isfinite(value):
        raise ExprError(f"{text!r} is not finite")
    return value


def maybe_number(value: Any) -> Any:
    """``number(value)`` for a string, the value itself otherwise."""
    return number(value) if isinstance(value, str) else value


__all__ = ["GRAMMAR", "MAX_LENGTH", "MAX_MESSAGE", "ExprError", "maybe_number", "number", "one_line"]
