"""The household world state: the fluent PDDL facts, the items of the episode, and item slots.

Facts are tuples like ``("in", "plate_1", "cabinet_1")`` rather than ``Atom`` objects because the
simulator and the belief update test membership millions of times and tuples hash fastest. Static
facts (``adjacent``, ``is-container``...) belong to the scene and are not repeated here.

``slots`` says where on or in its holder each item sits (an index into the holder's slot grid,
see ``placement.slot_position``). It gives observations real coordinates but is not part of the
symbolic state, so two states compare equal exactly when their facts do.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from functools import cached_property

Fact = tuple[str, ...]
HANDS = ("right", "left")  # the order a free hand is chosen in



def index_facts(facts, place: str, where: dict[str, str], relation: dict[str, str],
                held: dict[str, str]) -> str:
    """Record ``facts`` in the lookup tables of ``WorldState._index`` (item -> holder, item ->
    "on"/"inside", hand -> item); returns the agent's place. Shared by the full build and the
    simulator's incremental update, so the two can never read facts differently."""
    for f in facts:
        head = f[0]
        if head == "in":
            where[f[1]] = f[2]
        elif head == "on" or head == "inside":
            relation[f[1]] = head
        elif head == "holding":
            held[f[1]] = f[2]
        elif head == "agent-at":
            place = f[1]
    return place

@dataclass(frozen=True)
class WorldState:
    facts: frozenset[Fact]
    items: tuple[tuple[str, str], ...]  # (item id, class name), fixed for an episode
    slots: Mapping[str, int] = field(default_factory=dict, compare=False, hash=False)

    def holds(self, *fact: str) -> bool:
        return fact in self.facts

    @cached_property
    def _index(self) -> tuple[str, dict[str, str], dict[str, str], dict[str, str]]:
        """(agent place, item -> holder, item -> "on"/"inside", hand -> item), built once."""
        where: dict[str, str] = {}
        relation: dict[str, str] = {}
        held: dict[str, str] = {}
        place = index_facts(self.facts, "", where, relation, held)
        return place, where, relation, held

    def agent_place(self) -> str:
        place = self._index[0]
        if not place:
            raise ValueError("state has no agent-at fact")
        return place

    def holder_of(self, item: str) -> str | None:
        """The furniture the item is on or in; None while held."""
        return self._index[1].get(item)

    def relation_of(self, item: str) -> str | None:
        """"on" or "inside" (or None while held)."""
        return self._index[2].get(item)

    def placed(self) -> Iterator[tuple[str, str, str]]:
        """``(item, "on"/"inside", holder)`` for every item on or in a piece of furniture."""
        where = self._index[1]
        return ((item, rel, where[item]) for item, rel in self._index[2].items())

    def held(self) -> dict[str, str]:
        """Hand -> item it holds."""
        return dict(self._index[3])

    def free_hands(self) -> list[str]:
        return [h for h in HANDS if ("free", h) in self.facts]

    def contents(self, holder: str) -> list[str]:
        return sorted(i for i, h in self._index[1].items() if h == holder)

    def item_class(self) -> dict[str, str]:
        return dict(self.items)

    def facts_of(self, predicate: str) -> Iterator[Fact]:
        return (f for f in self.facts if f[0] == predicate)
