"""What the agent believes about the places of the items it has not seen, from what it has seen.

The agent knows the layout (rooms, furniture, which holders can be opened) and the episode's
inventory (item ids and classes, as VirtualHome's belief module does), but not where the items
are. For every item the belief holds either a *known* place, the one it was last seen at (only the
agent moves things, so a seen item stays where it was seen), or a distribution over the holders
it fits in:

- prior: a mixture of the catalogue's ``normal`` placement rule (uniform over the holders of the
  item's normal classes) and "anything anywhere it fits" (uniform over every holder that fits),
  with ``abnormal_weight`` the prior probability that the home ignores the rules;
- the mixture weight is inferred: where an item is first seen is where the placement put it
  (only the agent moves things, and only things it has seen), so each sighting multiplies the
  likelihood of each rule. A plate found in the fridge makes the home abnormal within a sighting
  or two, and the search then stops favouring cabinets;
- update: every observation that shows the contents of a holder (a surface or an open container
  in the agent's room) rules that holder out for every item not seen in it. An opened container
  seen empty of plates therefore drops out of every unseen plate's distribution.

Furniture states are tracked the same way: every openable starts closed and every appliance off
(the placement's rule), and each observation of a piece overrides what was believed.

``most_likely_state`` and ``sample_state`` turn the belief into a ``WorldState`` to plan in. An
unseen item is put *in* its holder without an ``on``/``inside`` fact: the planner can plan to
fetch it from there, but it never counts an unseen item as already satisfying a goal.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from symplan.world.observation import Observation
from symplan.world.placement import fits_in
from symplan.world.simulator import HouseholdWorld, InfeasibleAction
from symplan.world.state import HANDS, Fact, WorldState

DEFAULT_ABNORMAL_WEIGHT = 0.2
NORMAL_SLACK = 0.02  # in a normal home, the mass on non-normal holders (full normal ones)
NEAR_TIE = 0.5  # holders at least this fraction as probable as the likeliest count as ties
FURNITURE_VERBS = ("open", "close", "switchon", "switchoff")
# Piece id -> {observed states (("CLOSED", "OFF"), ...): the piece's fluent facts in them};
# each piece's first entry is its state at the start of an episode.
Configurations = dict[str, dict[tuple[str, ...], frozenset[Fact]]]


def furniture_configurations(world: HouseholdWorld) -> Configurations:
    """Every state each piece of furniture can be in, as observed states and as facts.

    Found by trying the furniture actions from the placement's initial configuration in the
    simulator, so the belief never hard-codes how the domain encodes "open" or "running".
    """
    init = world.initial_state(0)
    out: Configurations = {}
    for piece in world.scene.furniture:
        fid = piece.id
        base = frozenset(f for f in init.facts if len(f) == 2 and f[1] == fid)
        start = WorldState(base | {("agent-at", fid)} | {("free", h) for h in HANDS}, ())
        seen = {base: _states_of(world, start, fid)}
        frontier = [start]
        while frontier:
            state = frontier.pop()
            for verb in FURNITURE_VERBS:
                try:
                    nxt = world.apply(state, (verb, fid))
                except InfeasibleAction:
                    continue
                facts = frozenset(f for f in nxt.facts if f[0] != "agent-at" and f[0] != "free")
                if facts not in seen:
                    seen[facts] = _states_of(world, nxt, fid)
                    frontier.append(nxt)
        out[fid] = {states: facts for facts, states in seen.items()}
    return out


def _states_of(world: HouseholdWorld, state: WorldState, fid: str) -> tuple[str, ...]:
    return world.observe(state).node(fid).states


class Known(NamedTuple):
    """A place an item was seen at: ``holder`` and ``relation`` ("on"/"inside"), or a hand.
    (A named tuple: the belief builds and compares these for every item in view, every step.)"""

    holder: str | None
    relation: str | None = None
    hand: str | None = None


@dataclass
class BeliefChange:
    """What one observation changed: items whose place became known (or unknown), pieces whose
    state changed, holders newly ruled out for every unseen item."""

    items: set[str] = field(default_factory=set)
    furniture: set[str] = field(default_factory=set)
    ruled_out: set[str] = field(default_factory=set)

    def __bool__(self) -> bool:
        return bool(self.items or self.furniture or self.ruled_out)

    def affects(self, items: Iterable[str], places: Iterable[str], unseen: set[str]) -> bool:
        """Whether a plan over ``items`` and ``places`` may be affected."""
        items = set(items)
        return bool(self.items & items or self.furniture & set(places)
                    or (self.ruled_out and items & unseen))


class Belief:
    """The agent's belief over one episode; ``update`` it with every observation.

    ``update`` says what changed (a ``BeliefChange``), so a caller can tell cheaply whether its
    plan needs checking against the new belief; ``version`` counts the updates that changed
    anything.
    """

    def __init__(self, world: HouseholdWorld, items: Iterable[tuple[str, str]],
                 abnormal_weight: float = DEFAULT_ABNORMAL_WEIGHT,
                 configurations: Configurations | None = None,
                 priors: dict[str, tuple[np.ndarray, np.ndarray]] | None = None) -> None:
        if not 0.0 < abnormal_weight < 1.0:
            raise ValueError(f"abnormal_weight must be in (0, 1), got {abnormal_weight}")
        if configurations is None:
            configurations = furniture_configurations(world)
        scene = world.scene
        self.scene = scene
        self.items = tuple(items)
        self.item_class = dict(self.items)
        self.abnormal_weight = abnormal_weight
        self.holders = tuple(h.id for h in scene.holders())
        self._holder_index = {h: k for k, h in enumerate(self.holders)}
        self._room_of = {f.id: f.room for f in scene.furniture}
        self.configurations = configurations
        # What each piece is believed to be: its observed states and the facts they stand for.
        self.furniture_states = {f: next(iter(c)) for f, c in configurations.items()}
        self.known: dict[str, Known] = {}
        self.sighted: set[str] = set()  # items seen at least once (their first place is evidence)
        self.agent_place = ""
        self.version = 0
        # Per class, the placement distributions under the two rules. They depend on the layout
        # only: ``priors`` (a dict the caller keeps per layout, filled here) shares them between
        # episodes, and nothing modifies them: ruled-out holders are kept apart.
        self._rules = {} if priors is None else priors
        for cls in set(self.item_class.values()):
            if cls not in self._rules:
                self._rules[cls] = self._placement_rules(cls)
        self.ruled_out = np.zeros(len(self.holders), dtype=bool)
        # log P(what was seen | normal home), log P(... | abnormal home), prior included.
        self._log_mode = np.log([1.0 - abnormal_weight, abnormal_weight])
        # Derived values, dropped whenever an update changes the belief.
        self._cache: dict[str, np.ndarray] = {}  # class -> posterior
        self._likely: dict[tuple[str, str], str] = {}  # (class, agent place) -> holder
        self._furniture_facts: frozenset[Fact] | None = None

    def _placement_rules(self, cls_name: str) -> tuple[np.ndarray, np.ndarray]:
        """(P(holder | normal home), P(holder | abnormal home)) for an item of this class."""
        cls = self.scene.catalogue[cls_name]
        pieces = self.scene.holders()
        fit = np.array([fits_in(cls, h) for h in pieces], dtype=float)
        if not fit.any():
            fit = np.ones(len(pieces))
        normal = fit * np.array([h.cls.name in cls.normal for h in pieces], dtype=float)
        anywhere = fit / fit.sum()
        if not normal.any():
            return anywhere, anywhere
        # The placement falls back to other holders only when the normal ones are full.
        return (1.0 - NORMAL_SLACK) * normal / normal.sum() + NORMAL_SLACK * anywhere, anywhere

    @property
    def p_abnormal(self) -> float:
        """The probability, given what was seen, that this home ignores the placement rules."""
        a, b = self._log_mode
        return float(1.0 / (1.0 + np.exp(a - b)))

    # ---------------------------------------------------------------- queries
    def distribution(self, item: str) -> dict[str, float]:
        """Holder id -> probability for an unseen item; a seen item's place has probability 1."""
        known = self.known.get(item)
        if known is not None:
            return {known.holder: 1.0} if known.holder is not None else {}
        w = self._posterior(item)
        return {self.holders[k]: float(w[k]) for k in np.flatnonzero(w)}

    def _posterior(self, item: str) -> np.ndarray:
        cls = self.item_class[item]
        cached = self._cache.get(cls)
        if cached is not None:
            return cached
        normal, anywhere = self._rules[cls]
        pa = self.p_abnormal
        w = np.where(self.ruled_out, 0.0, (1.0 - pa) * normal + pa * anywhere)
        total = w.sum()
        if total <= 0.0:
            # Every holder the item fits in has been seen without it: it must have been moved
            # unseen. Fall back to the holders not yet looked into.
            w = (~self.ruled_out).astype(float)
            total = w.sum()
            if total <= 0.0:
                w, total = np.ones(len(self.holders)), float(len(self.holders))
        w = w / total
        self._cache[cls] = w
        return w

    def possible_holders(self, cls: str) -> set[str]:
        """The holders an unseen item of ``cls`` may be in (posterior mass above zero)."""
        unseen = next((i for i in self.unseen() if self.item_class[i] == cls), None)
        if unseen is None:
            return set()
        return {self.holders[k] for k in np.flatnonzero(self._posterior(unseen))}

    def unseen(self) -> list[str]:
        return [i for i, _ in self.items if i not in self.known]

    def likely_holder(self, item: str) -> str:
        """The holder to expect an unseen item in: among the holders nearly as probable as the
        likeliest (within ``NEAR_TIE``), the cheapest to look into, then the more probable,
        then file order.

        In a home that ignores the rules every holder is about equally likely, and looking into
        them in order of probability alone sends the agent opening cabinets while the item lies
        on a table next door, which entering that room would have shown. Cost counts the actions
        that bring a holder into view: entering its room shows its surfaces; a closed container
        needs a walk to it and an open.
        """
        known = self.known.get(item)
        if known is not None and known.holder is not None:
            return known.holder
        key = (self.item_class[item], self.agent_place)
        if key not in self._likely:
            self._likely[key] = self._likeliest(item)
        return self._likely[key]

    def _likeliest(self, item: str) -> str:
        w = self._posterior(item)
        near = np.flatnonzero(w >= NEAR_TIE * w.max())
        if len(near) == 1:
            return self.holders[int(near[0])]
        here = self._room_of.get(self.agent_place, self.agent_place)

        def cost(k: int) -> tuple[int, float, int]:
            holder = self.holders[k]
            closed = "CLOSED" in self.furniture_states.get(holder, ())
            steps = (2 if closed else 1) if self._room_of[holder] == here else \
                (3 if closed else 1)
            return (steps, -float(w[k]), int(k))

        return self.holders[int(min(near, key=cost))]

    # ---------------------------------------------------------------- updates
    def update(self, obs: Observation) -> BeliefChange:
        """Take in one observation; what it changed (false when nothing did)."""
        change = BeliefChange()
        self.agent_place = obs.agent_place
        seen_at: dict[str, Known] = {}
        relation: dict[str, tuple[str, str]] = {}
        for e in obs.edges:
            if e.relation in ("ON", "INSIDE") and e.target in self._holder_index \
                    and e.source in self.item_class:
                relation[e.source] = (e.target, "on" if e.relation == "ON" else "inside")
            elif e.relation in ("HOLDS_RH", "HOLDS_LH") and e.source == "agent":
                hand = HANDS[0] if e.relation == "HOLDS_RH" else HANDS[1]
                seen_at[e.target] = Known(None, None, hand)
        for item, (holder, rel) in relation.items():
            seen_at[item] = Known(holder, rel)
        looked_into: list[str] = []
        for node in obs.nodes:
            if node.category != "furniture":
                continue
            fid = node.id
            states = tuple(node.states)
            if states != self.furniture_states.get(fid, states) \
                    and states in self.configurations[fid]:
                self.furniture_states[fid] = states
                change.furniture.add(fid)
            if fid in self._holder_index and "CLOSED" not in states:
                looked_into.append(fid)
        for item, place in seen_at.items():
            if item not in self.sighted:
                self.sighted.add(item)
                if place.holder is not None:  # where the placement put it: evidence on the rule
                    normal, anywhere = self._rules[self.item_class[item]]
                    k = self._holder_index[place.holder]
                    self._log_mode += np.log([max(normal[k], 1e-12), max(anywhere[k], 1e-12)])
            if self.known.get(item) != place:
                self.known[item] = place
                change.items.add(item)
        if looked_into:
            opened = set(looked_into)
            gone = [item for item, place in self.known.items()
                    if place.holder in opened and item not in seen_at]
            for item in gone:
                del self.known[item]  # it was here and is not: it moved unseen
                change.items.add(item)
        for fid in looked_into:
            k = self._holder_index[fid]
            if not self.ruled_out[k]:
                self.ruled_out[k] = True
                change.ruled_out.add(fid)
        if change:
            self.version += 1
            self._cache.clear()
            self._likely.clear()
            self._furniture_facts = None
        return change

    # --------------------------------------------------------------- worlds
    def most_likely_state(self, items: Iterable[str] | None = None) -> WorldState:
        """The world the belief finds most probable (each unseen item at its likeliest holder).

        ``items`` restricts the state to those items (the ones a plan needs); default all.
        """
        return self.state(items, self.likely_holder)

    def sample_state(self, rng: np.random.Generator, items: Iterable[str] | None = None
                     ) -> WorldState:
        """A world drawn from the belief: each unseen item's holder drawn independently."""
        return self.state(items, lambda item: self.sample_holder(item, rng))

    def sample_holder(self, item: str, rng: np.random.Generator) -> str:
        """A holder for an unseen item, drawn from its posterior."""
        w = self._posterior(item)
        return self.holders[int(rng.choice(len(w), p=w))]

    def state(self, items: Iterable[str] | None, holder_of: Callable[[str], str]
              ) -> WorldState:
        """The world with the known places, the observed furniture states, and each unseen item
        in ``holder_of(item)``; restricted to ``items`` (default all)."""
        chosen = [i for i, _ in self.items] if items is None else list(items)
        facts: set[Fact] = {("agent-at", self.agent_place)}
        held_hands = set()
        for item in chosen:
            known = self.known.get(item)
            if known is not None and known.hand is not None:
                facts.add(("holding", known.hand, item))
                held_hands.add(known.hand)
            elif known is not None:
                facts.add(("in", item, known.holder))
                facts.add((known.relation, item, known.holder))
            else:
                facts.add(("in", item, holder_of(item)))
        for known in self.known.values():  # a held item occupies its hand in any case
            if known.hand is not None:
                held_hands.add(known.hand)
        facts.update(("free", h) for h in HANDS if h not in held_hands)
        if self._furniture_facts is None:
            self._furniture_facts = frozenset().union(
                *(self.configurations[fid][states]
                  for fid, states in self.furniture_states.items()))
        facts |= self._furniture_facts
        kept = tuple((i, self.item_class[i]) for i in chosen)
        return WorldState(frozenset(facts), kept)
