"""The paper's five patterns (a)-(e) of Sec. 5 as named combinations of a
network weight law and an obstacle potential.

Weight laws are named by their equation numbers: "7", "19", "20", "21".
Obstacle potentials:

* "circular": (22) with w = 1,
* "angle":    (22) with w from (24),
* "elliptic": (25) with w from (24).
"""

from __future__ import annotations

from dataclasses import dataclass

POTENTIALS = ("circular", "angle", "elliptic")


@dataclass(frozen=True)
class Pattern:
    key: str
    name: str
    weight: str
    potential: str

    @property
    def label(self) -> str:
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
    """The laws a run uses: the pattern it was named after, and the weight law
    and obstacle potential actually in force (a scenario may override either)."""

    pattern: str
    weight: str
    potential: str

    @property
    def label(self) -> str:
        p = PATTERNS[self.pattern]
        base = p.label
        if (self.weight, self.potential) != (p.weight, p.potential):
            base += " (custom)"
        return base

    @property
    def description(self) -> str:
        pot = {
            "circular": "(22) with w = 1",
            "angle": "(22) with w from (24)",
            "elliptic": "(25) with w from (24)",
        }[self.potential]
        return f"weights ({self.weight}), obstacle potential {pot}"


def resolve_laws(pattern: str, weight: str = "pattern", potential: str = "pattern") -> Laws:
    """The laws of ``pattern``, with ``weight``/``potential`` overriding when not "pattern"."""
    p = PATTERNS[pattern]
    return Laws(
        pattern=pattern,
        weight=p.weight if weight == "pattern" else weight,
        potential=p.potential if potential == "pattern" else potential,
    )
