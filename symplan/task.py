"""The grounded task: what the planners search, with facts as small integers.

A state is a Python ``int`` used as a bit set (bit ``i`` set means fact ``i`` holds). Ints are
immutable, hash in one step, and the set operations a planner needs (subset test, apply an operator)
are single machine-level bit operations over a few words, which makes them the fastest compact state
value plain Python offers.

Operators keep both forms of their conditions and effects: bit masks for applying and testing
states, and tuples of fact indices for the heuristics, which walk facts one at a time.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field


def mask_of(facts: Iterable[int]) -> int:
    """The bit set holding exactly ``facts``."""
    m = 0
    for f in facts:
        m |= 1 << f
    return m


def facts_of(mask: int) -> Iterator[int]:
    """The fact indices set in ``mask``, in increasing order."""
    while mask:
        low = mask & -mask
        yield low.bit_length() - 1
        mask ^= low


@dataclass(frozen=True)
class Operator:
    """A ground action. ``name`` is its PDDL form, e.g. ``"(stack a b)"``."""

    name: str
    pre: tuple[int, ...]
    neg_pre: tuple[int, ...]
    add: tuple[int, ...]
    delete: tuple[int, ...]
    cost: int = 1
    pre_mask: int = field(init=False, repr=False, compare=False)
    neg_mask: int = field(init=False, repr=False, compare=False)
    add_mask: int = field(init=False, repr=False, compare=False)
    del_mask: int = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "pre_mask", mask_of(self.pre))
        object.__setattr__(self, "neg_mask", mask_of(self.neg_pre))
        # An atom both added and deleted ends up true (PDDL semantics: delete first, then add).
        object.__setattr__(self, "add_mask", mask_of(self.add))
        object.__setattr__(self, "del_mask", mask_of(self.delete) & ~mask_of(self.add))

    def renumbered(self, new: dict[int, int]) -> Operator:
        """This operator with each fact ``f`` renamed ``new[f]``: what cutting a task down to
        some of its facts needs, built without the dataclass constructor (a cut makes
        thousands of these and the generic ``__init__`` costs several times more)."""
        get = new.__getitem__
        pre, neg = tuple(map(get, self.pre)), tuple(map(get, self.neg_pre))
        add, delete = tuple(map(get, self.add)), tuple(map(get, self.delete))
        add_mask = mask_of(add)
        op = object.__new__(Operator)
        op.__dict__.update(name=self.name, pre=pre, neg_pre=neg, add=add, delete=delete,
                           cost=self.cost, pre_mask=mask_of(pre), neg_mask=mask_of(neg),
                           add_mask=add_mask, del_mask=mask_of(delete) & ~add_mask)
        return op

    def applicable(self, state: int) -> bool:
        return state & self.pre_mask == self.pre_mask and not state & self.neg_mask

    def apply(self, state: int) -> int:
        return (state & ~self.del_mask) | self.add_mask


@dataclass(frozen=True)
class GoalGroup:
    """A disjunctive goal: at least ``count`` of ``options`` hold, with pairwise distinct keys.

    An existential goal is a group with ``count == 1`` whose options are its bindings; a
    counting goal ``at least N ?x`` is a group with ``count == N`` whose options are keyed by the
    object bound to ``?x``. Each option is a tuple of facts that must all hold (static parts
    already folded away).
    """

    count: int
    options: tuple[tuple[int, ...], ...]
    keys: tuple[str, ...]
    description: str = ""

    def satisfied(self, state: int) -> bool:
        keys = set()
        for key, option in zip(self.keys, self.options, strict=True):
            if key not in keys and all(state >> f & 1 for f in option):
                keys.add(key)
                if len(keys) >= self.count:
                    return True
        return self.count <= 0


@dataclass(frozen=True)
class Task:
    """A grounded STRIPS task with optional disjunctive goal groups and known mutexes."""

    name: str
    facts: tuple[str, ...]  # fact index -> PDDL text, e.g. "(on a b)"
    init: int
    goal: tuple[int, ...]  # facts that must hold
    operators: tuple[Operator, ...]
    neg_goal: tuple[int, ...] = ()  # facts that must not hold
    goal_groups: tuple[GoalGroup, ...] = ()
    # Pairs (f, g), f < g, that never hold together in a reachable state.
    mutexes: frozenset[tuple[int, int]] = frozenset()
    # Groups of facts of which at most one holds in any reachable state (for pruning and printing).
    mutex_groups: tuple[tuple[int, ...], ...] = ()
    goal_mask: int = field(init=False, repr=False, compare=False)
    neg_goal_mask: int = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "goal_mask", mask_of(self.goal))
        object.__setattr__(self, "neg_goal_mask", mask_of(self.neg_goal))

    def is_goal(self, state: int) -> bool:
        if state & self.goal_mask != self.goal_mask or state & self.neg_goal_mask:
            return False
        return all(g.satisfied(state) for g in self.goal_groups)

    def fact_names(self, state: int) -> list[str]:
        return [self.facts[f] for f in facts_of(state)]

    def fact_index(self) -> dict[str, int]:
        return {name: i for i, name in enumerate(self.facts)}
