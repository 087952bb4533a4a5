"""The paper's five patterns (a)-(e) of Sec. 5 as named combinations of a
network weight law and an obstacle potential.

Weight laws are named by their equation numbers: "7", "19", "20", "21".
Obstacle potentials:

* "circular": (22) with w = 1,
* "angle":    (22) with w from (24),
* "elliptic": (25) with w from (24).

The laws themselves, with their properties, are colswarm.laws.table.
"""

from __future__ import annotations

from dataclasses import dataclass

from .laws.table import POTENTIAL_NAMES
from .laws.table import POTENTIALS as _POTENTIAL_LAWS
from .laws.user import is_reference

#: the obstacle potentials' names (the laws themselves: colswarm.laws.table.POTENTIALS)
POTENTIALS = POTENTIAL_NAMES


@dataclass(frozen=True)
class Pattern:
    """One of the paper's five patterns (a)-(e): a weight law and an obstacle potential.

    The values of ``colswarm.PATTERNS``, by key.

    Attributes
    ----------
    key : str
        "a" .. "e".
    name : str
        The paper's name ("conventional", ..., "proposed 1 + 2").
    weight : str
        The network weight law by equation number: "7", "19", "20" or "21".
    potential : str
        The obstacle potential: "circular", "angle" or "elliptic".

    Examples
    --------
    >>> from colswarm import PATTERNS
    >>> list(PATTERNS)
    ['a', 'b', 'c', 'd', 'e']
    >>> PATTERNS["e"]
    Pattern(key='e', name='proposed 1 + 2', weight='21', potential='elliptic')
    """

    key: str
    name: str
    weight: str
    potential: str

    @property
    def label(self) -> str:
        """The legend label, "(key) name".

        Examples
        --------
        >>> from colswarm import PATTERNS
        >>> PATTERNS["a"].label
        '(a) conventional'
        """
        return f"({self.key}) {self.name}"


PATTERNS: dict[str, Pattern] = {
    "a": Pattern("a", "conventional", "7", "circular"),
    "b": Pattern("b", "previous 1", "19", "circular"),
    "c": Pattern("c", "previous 2", "20", "circular"),
    "d": Pattern("d", "proposed 1", "21", "angle"),
    "e": Pattern("e", "proposed 1 + 2", "21", "elliptic"),
}


@dataclass(frozen=True)
class Laws:
    """The laws a run uses: its pattern, and the weight law and obstacle potential in force.

    A scenario may override either (``control.weight``,
    ``control.potential``); ``Scenario.laws()`` and ``RunResult.laws``.

    Attributes
    ----------
    pattern : str
        The key of the pattern the run was named after ("a" .. "e").
    weight : str
        The weight law in force, by equation number ("7", "19", "20", "21").
    potential : str
        The obstacle potential in force ("circular", "angle", "elliptic").

    Examples
    --------
    >>> from colswarm import load_scenario
    >>> sc = load_scenario("scenarios/stability.toml")
    >>> sc.laws("d")
    Laws(pattern='d', weight='21', potential='angle')
    >>> sc.with_overrides({"control.weight": "7"}).laws("d").label
    '(d) proposed 1 (custom)'
    """

    pattern: str
    weight: str
    potential: str

    @property
    def label(self) -> str:
        """The pattern's label, with " (custom)" if the laws differ from the pattern's.

        Examples
        --------
        >>> from colswarm.patterns import Laws
        >>> Laws("e", "21", "elliptic").label, Laws("e", "7", "elliptic").label
        ('(e) proposed 1 + 2', '(e) proposed 1 + 2 (custom)')
        >>> Laws("e", "/home/me/mylaws.py:smooth", "elliptic").label
        'own: mylaws.py:smooth'
        """
        p = PATTERNS[self.pattern]
        base = p.label
        if self.user:  # your own laws: by their names
            return "own: " + " + ".join(short_name(law) for law in (self.weight, self.potential)
                                        if is_reference(law))
        if (self.weight, self.potential) != (p.weight, p.potential):
            base += " (custom)"
        return base

    @property
    def description(self) -> str:
        """The laws in words, by the paper's equation numbers.

        Examples
        --------
        >>> from colswarm.patterns import Laws
        >>> Laws("a", "7", "circular").description
        'weights (7), obstacle potential (22) with w = 1'
        """
        weight = short_name(self.weight) if is_reference(self.weight) else f"({self.weight})"
        potential = (f"{short_name(self.potential)} (your own)" if is_reference(self.potential)
                     else _POTENTIAL_LAWS[self.potential].description)
        return f"weights {weight}, obstacle potential {potential}"

    @property
    def user(self) -> bool:
        """Whether either law is your own (colswarm.laws.user).

        Examples
        --------
        >>> from colswarm.patterns import Laws
        >>> Laws("e", "mylaws.py:smooth", "elliptic").user, Laws("e", "21", "elliptic").user
        (True, False)
        """
        return is_reference(self.weight) or is_reference(self.potential)


def short_name(reference: str) -> str:
    """A user law's reference without the folder of its file: "mylaws.py:smooth".

    >>> short_name("/home/me/study/mylaws.py:smooth"), short_name("pkg.laws:smooth")
    ('mylaws.py:smooth', 'pkg.laws:smooth')
    """
    target, _, name = reference.rpartition(":")
    if target.endswith(".py"):
        target = target.replace("\\", "/").rsplit("/", 1)[-1]
    return f"{target}:{name}"


def __getattr__(name: str) -> object:
    """``resolve_laws`` moved to colswarm.config (it raises ScenarioError): the old
    name works for one release, with a DeprecationWarning."""
    if name == "resolve_laws":
        import importlib
        import warnings

        # (by name: a deprecated alias, not a dependency of this module)
        config = importlib.import_module("colswarm.config")

        warnings.warn("colswarm.patterns.resolve_laws moved to colswarm.config.resolve_laws; "
                      "the old name goes in the next release", DeprecationWarning, stacklevel=2)
        return config.resolve_laws
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
