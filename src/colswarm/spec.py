"""The field machinery of colswarm's input files: ``Spec`` (what a field
accepts), ``_f`` (a dataclass field with its Spec), ``_checked`` (a section
made in Python, checked) and ``build_table`` (a TOML table into a frozen
dataclass, refusing unknown and missing keys).

The scenario schema (colswarm.config), the sweep file
(colswarm.experiments.sweep) and the study file (colswarm.experiments.tune)
declare their tables with it, so that a bad value of any of them is the same
one-line ScenarioError, ``<field>: must be <rule>, got <value>``, and each
schema is documented from the same Specs (``schema_rows``).  colswarm.config
re-exports every name.
"""

from __future__ import annotations

import math
import re
import reprlib
from dataclasses import MISSING, dataclass, field, fields, replace
from typing import Any

import numpy as np

from .expr import GRAMMAR, ExprError, number, one_line

#: array kinds of Spec: their lengths
_ARRAYS = {"vec2": 2, "vec4": 4}
#: kinds of Spec checked only for their type (and their nouns)
_OPAQUE = {"bool": "true or false", "table": "a table", "any": "any value"}
MAX_WAYPOINTS = 1000


class ScenarioError(ValueError):
    """A scenario (file, override or parameter combination) that cannot be run.

    The message is one line, ``<source>: <field>: <rule>``, and names the
    field and the rule it breaks (the command line prints it and exits with
    code 2).

    Examples
    --------
    >>> from colswarm import ScenarioError, load_scenario
    >>> sc = load_scenario("scenarios/stability.toml")
    >>> try:
    ...     sc.with_overrides({"control.eps": -1.0})
    ... except ScenarioError as e:
    ...     print(e)
    override: control.eps: must be a finite number > 0 and < 1, got -1.0
    """

    def __init__(self, message: object = "") -> None:
        # one line whatever a file or a value holds (newlines, control characters,
        # undecodable file names), and bounded in length
        super().__init__(one_line(str(message)))


# the documented name (tracebacks, doctests, pickles): colswarm.config re-exports it
ScenarioError.__module__ = "colswarm.config"


@dataclass(frozen=True)
class Spec:
    """What a field accepts: its kind, its range or other rules, and its doc.

    Kinds: "int", "float" (also an expression string), "number" (an int or a
    float, kept as it is), "str", "bool", "vec2", "vec4", "points", "table" (a
    TOML table, checked by whoever reads it), "list" (of ``item``s) and "any".
    ``check`` returns the value as its plain Python type (a list as a tuple) or
    raises a one-line ScenarioError ``<name>: must be <rule>, got <value>``; an
    item of a list is named ``<name>[i]``."""

    kind: str
    doc: str
    ge: float | None = None  # >=
    gt: float | None = None  # >
    le: float | None = None  # <=
    lt: float | None = None  # <
    choices: tuple[str, ...] | None = None
    #: "degrees" for an angle in degrees: no expression with pi (radians) taken
    unit: str | None = None
    #: kind "list": the Spec of each item, and whether the list may be empty,
    #: may hold a value twice, and its most items (a "str": its most characters)
    item: Spec | None = None
    nonempty: bool = False
    distinct: bool = False
    most: int | None = None
    #: a "str" must match this regular expression (whole)
    match: str | None = None
    #: what the rule says the field must be, instead of the kind's noun ("a
    #: table of dotted fields", "a name of letters, digits and _ . + -")
    noun: str | None = None
    #: a "str" with choices may also be a value matching this regular
    #: expression (whole), which the rule calls ``also_noun`` (a user law's
    #: "file.py:function" beside the built-in laws' names)
    also: str | None = None
    also_noun: str | None = None
    #: fixed once a Simulation has built its world (the field places robots or
    #: obstacles in the engine): Simulation.set refuses to change it mid-run
    fixed: bool = False

    def rule(self) -> str:
        parts = []
        if self.choices:
            return "one of " + ", ".join(repr(c) for c in self.choices) + (
                f" or {self.also_noun}" if self.also_noun else "")
        if self.kind in _OPAQUE:
            return self.noun or _OPAQUE[self.kind]
        if self.kind == "list":
            assert self.item is not None
            return self.noun or (f"a{' non-empty' if self.nonempty else 'n'} array of "
                                 f"{'distinct ' if self.distinct else ''}values, each "
                                 f"{self.item.rule()}"
                                 + (f" (at most {self.most})" if self.most else ""))
        if self.noun:
            return self.noun

        def bound(x: float) -> str:  # an integer's bound in full (<= 10000000, not 1e+07)
            return str(int(x)) if self.kind == "int" and float(x).is_integer() else f"{x:g}"

        if self.gt is not None:
            parts.append(f"> {bound(self.gt)}")
        if self.ge is not None:
            parts.append(f">= {bound(self.ge)}")
        if self.lt is not None:
            parts.append(f"< {bound(self.lt)}")
        if self.le is not None:
            parts.append(f"<= {bound(self.le)}")
        if self.kind == "points":
            each = "finite numbers" + (" " + " and ".join(parts) if parts else "")
            return f"an array of 1 to {MAX_WAYPOINTS} [x, y] points of {each}"
        if self.kind in _ARRAYS:
            each = "finite numbers" + (" " + " and ".join(parts) if parts else "")
            return f"an array of {_ARRAYS[self.kind]} {each}"
        noun = {"int": "an integer", "float": "a finite number", "str": "a string",
                "number": "a finite number"}[self.kind]
        if self.kind == "str" and self.most is not None:
            noun += f" of at most {self.most} characters"
        if self.unit:
            noun += f" of {self.unit}"
        return noun + (" " + " and ".join(parts) if parts else "")

    def check(self, name: str, value: Any) -> Any:
        """Return the value converted to its type, or raise ScenarioError.  A float
        field also takes an expression string ("pi/3", colswarm.expr)."""
        value = _plain(value)
        if self.kind in _OPAQUE or self.kind == "list":
            return self._check_other(name, value)
        if self.kind == "points":
            if not isinstance(value, (list, tuple)) or not 1 <= len(value) <= MAX_WAYPOINTS:
                raise ScenarioError(f"{name}: must be {self.rule()}, got {_show(value)}")
            point = replace(self, kind="vec2")
            return tuple(point.check(f"{name}[{i}]", v) for i, v in enumerate(value))
        if self.kind in _ARRAYS:
            size = _ARRAYS[self.kind]
            if not isinstance(value, (list, tuple)) or len(value) != size:
                raise ScenarioError(f"{name}: must be {self.rule()}, got {_show(value)}")
            each = replace(self, kind="float")
            return tuple(each.check(f"{name}[{i}]", v) for i, v in enumerate(value))
        if self.kind == "float" and isinstance(value, str):
            if self.unit == "degrees" and "pi" in value.lower():
                raise ScenarioError(f"{name}: must be {self.rule()}, got {_brief(value)}: pi is for "
                                    "radians (control.theta_s); write the angle in degrees "
                                    "(pi/3 -> 60)")
            try:
                value = number(value)
            except ExprError as e:
                raise ScenarioError(f"{name}: must be {self.rule()} or an expression of "
                                    f"{GRAMMAR}: {e}") from None
        if self.kind == "str":
            ok = isinstance(value, str)
        elif self.kind == "int":
            ok = isinstance(value, int) and not isinstance(value, bool)
        else:
            ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        if not ok:
            hint = ""
            if self.kind == "str" and self.choices and isinstance(value, (int, float)) and \
                    not isinstance(value, bool) and _number_name(value) in self.choices:
                hint = f" (a name, not a number: write it as the string \"{_number_name(value)}\")"
            raise ScenarioError(f"{name}: must be {self.rule()}, got {_show(value)}{hint}")
        if self.kind == "number":  # an int stays an int, a float a float
            try:
                finite = math.isfinite(value)
            except OverflowError:
                finite = False
            if not finite or (isinstance(value, int) and abs(value) > MAX_INT):
                raise ScenarioError(f"{name}: must be {self.rule()}, got {_show(value)}, "
                                    "beyond the range of a double or a 64-bit integer")
            value = int(value) if isinstance(value, int) else float(value)
        elif self.kind == "float":
            try:
                value = float(value)
            except OverflowError:  # an integer beyond the doubles (10**400)
                raise ScenarioError(f"{name}: must be {self.rule()}, got {_show(value)}, "
                                    "beyond the range of a double") from None
            if not math.isfinite(value):
                raise ScenarioError(f"{name}: must be {self.rule()}, got {value}")
        elif self.kind == "int":
            value = int(value)  # a subclass of int as a plain int
            if abs(value) > MAX_INT:
                raise ScenarioError(f"{name}: must be {self.rule()}, got {_show(value)}, beyond "
                                    f"the 64-bit integers (|value| <= 2**63 - 1)")
        elif self.kind == "str":
            value = str(value)  # a subclass of str (numpy.str_) as a plain str
            if (self.most is not None and len(value) > self.most) or (
                    self.match is not None and not re.fullmatch(self.match, value)):
                raise ScenarioError(f"{name}: must be {self.rule()}, got {_brief(value)}")
        if self.choices is not None and value not in self.choices and not (
                self.also is not None and isinstance(value, str)
                and re.fullmatch(self.also, value)):
            raise ScenarioError(f"{name}: must be {self.rule()}, got {_brief(value)}")
        bad = (
            (self.ge is not None and value < self.ge)
            or (self.gt is not None and value <= self.gt)
            or (self.le is not None and value > self.le)
            or (self.lt is not None and value >= self.lt)
        )
        if bad:
            raise ScenarioError(f"{name}: must be {self.rule()}, got {_brief(value)}")
        return value

    def _check_other(self, name: str, value: Any) -> Any:
        """check() of the kinds "bool", "table", "any" and "list"."""
        if self.kind == "any":
            return value
        if self.kind == "list" and isinstance(value, tuple):
            value = list(value)  # as a frozen table holds it (a tuple)
        ok = {"bool": bool, "table": dict, "list": list}[self.kind]
        if not isinstance(value, ok) or (self.nonempty and not value):
            raise ScenarioError(f"{name}: must be {self.rule()}, got {_show(value)}")
        if self.kind != "list":
            return value
        assert self.item is not None and isinstance(value, list)
        if self.most is not None and len(value) > self.most:
            raise ScenarioError(f"{name}: must be {self.rule()}, got {len(value)} values")
        out = [self.item.check(f"{name}[{i}]", v) for i, v in enumerate(value)]  # as a tuple
        if self.distinct:
            seen: set[str] = set()
            for v in out:
                key = f"{type(v).__name__}:{v!r}"  # 1 and 1.0 and true are not the same
                if key in seen:
                    raise ScenarioError(f"{name}: {_brief(v)} is given twice: give each value "
                                        "once")
                seen.add(key)
        return tuple(out)


#: an integer field holds a 64-bit integer at most (numpy's seeds, counts and
#: indices are int64)
MAX_INT = 2**63 - 1


def _plain(value: Any) -> Any:
    """A numpy scalar as the Python number it holds (float32 -> float, int64 ->
    int, bool_ -> bool, str_ -> str), a numpy array as a list; anything else as
    it is (so that the Python API takes what numpy computes)."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


class _Repr(reprlib.Repr):
    """repr bounded in length and depth (a value of a hostile file may be a
    string of megabytes, an integer of thousands of digits, nested deeply)."""

    def __init__(self) -> None:
        super().__init__()
        self.maxlevel, self.maxlist, self.maxtuple, self.maxdict = 2, 4, 4, 4
        self.maxstring, self.maxother, self.maxlong = 40, 40, 40

    def repr_int(self, x: int, level: int) -> str:
        if x.bit_length() > 128:  # repr of more than 4300 digits raises
            n = int((x.bit_length() - 1) * 0.30102999566398120)  # 10**n <= |x|, nearly
            if x.bit_length() < 100_000:
                n += abs(x) >= 10 ** (n + 1)
                return f"{'-' if x < 0 else ''}<{n + 1} digits>"
            return f"{'-' if x < 0 else ''}<about {n + 1} digits>"
        return super().repr_int(x, level)

    def repr_instance(self, x: Any, level: int) -> str:
        try:
            return super().repr_instance(x, level)
        except Exception:  # noqa: BLE001 - a value whose repr fails is named by its type
            return f"<{type(x).__name__}>"


_REPR = _Repr()


def _brief(value: Any) -> str:
    """repr(value), bounded in length and depth."""
    try:
        return _REPR.repr(value)
    except RecursionError:
        return f"<a {type(value).__name__} nested too deeply>"


def _show(value: Any) -> str:
    kind = {bool: "boolean", str: "string", int: "integer", float: "number", list: "array",
            tuple: "array", dict: "table"}.get(type(value), type(value).__name__)
    return f"{kind} {_brief(value)}"


def _number_name(value: float) -> str:
    """21 and 21.0 as the name "21" (the weight laws are named by equation numbers)."""
    if isinstance(value, int):
        return str(value)
    return str(int(value)) if math.isfinite(value) and value.is_integer() else repr(value)


def _f(default: Any, kind: str, doc: str, omit_default: bool = False, **rules: Any) -> Any:
    return field(default=default, metadata={"spec": Spec(kind, doc, **rules),
                                            "omit_default": omit_default})


def _checked(obj: Any, where: str) -> None:
    """Every field of a section checked by its Spec and held as the plain Python
    value it converts to (a section made directly or by dataclasses.replace,
    not read from a file: numpy numbers are taken, a wrong type or range is a
    ScenarioError naming ``where.<field>``)."""
    for f in fields(obj):
        value = getattr(obj, f.name)
        if type(value) is type(f.default) and value == f.default:
            continue  # a default is valid (and an empty path or vertices is one)
        checked = f.metadata["spec"].check(f"{where}.{f.name}", value)
        if checked is not value:
            object.__setattr__(obj, f.name, checked)



def build_table(cls: type, data: Any, where: str, what: str = "a table") -> Any:
    """The dataclass ``cls`` of the TOML table ``data``, every key checked by its
    field's Spec: a ScenarioError naming ``where.<key>`` for an unknown key, a
    missing one (a field without a default) or a value its Spec refuses.
    ``where`` "" names the keys alone (a file's top-level table); ``what`` is
    the noun of the error when ``data`` is no table."""
    if not isinstance(data, dict):
        raise ScenarioError(f"{where or 'the file'}: must be {what}, got {_show(data)}")
    known = {f.name: f for f in fields(cls)}
    dot = f"{where}." if where else ""
    for key in data:
        if key not in known:
            shown = key if len(str(key)) <= 100 else str(key)[:97] + "..."
            raise ScenarioError(f"{dot}{shown}: unknown key (allowed: {', '.join(known)})")
    kwargs = {}
    for name, f in known.items():
        spec: Spec = f.metadata["spec"]
        if name in data:
            kwargs[name] = spec.check(f"{dot}{name}", data[name])
        elif f.default is MISSING:
            raise ScenarioError(f"{dot}{name}: missing (must be {spec.rule()})")
    return cls(**kwargs)


_build_section = build_table


def schema_rows(sections: list[tuple[str, type]]) -> list[str]:
    """The markdown table of the fields of ``sections`` ((prefix, dataclass)
    pairs; prefix "" for a file's top-level keys): field, type and rule,
    default, meaning."""
    rows = ["| field | type and rule | default | meaning |", "|---|---|---|---|"]
    for key, cls in sections:
        for f in fields(cls):
            spec: Spec = f.metadata["spec"]
            default = "required" if f.default is MISSING else repr(f.default)
            name = f"{key}.{f.name}" if key else f.name
            doc = spec.doc + (" (fixed once a Simulation is built)" if spec.fixed else "")
            rows.append(f"| `{name}` | {spec.rule()} | {default} | {doc} |")
    return rows



def _spec(cls: type, name: str) -> Spec:
    """The Spec of field ``name`` of a section class."""
    spec: Spec = next(f for f in fields(cls) if f.name == name).metadata["spec"]
    return spec


