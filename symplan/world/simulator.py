"""The symbolic household simulator: ``domain.pddl`` interpreted directly over a ``WorldState``.

There is one definition of what an action does, the PDDL action schemata. ``apply`` binds a
schema's parameters, tests its preconditions against the state and the scene's static facts, and
applies its delete and add effects, so the simulator and every planner that reads the same domain
can never disagree. What is household-specific here is only what PDDL cannot say: the reason an
action fails (in words an agent or a person can act on), completing VirtualHome-style short
actions (``grab plate_1``: from where, with which hand), observations and coordinates.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from symplan.errors import InputError, SymplanError
from symplan.pddl.model import Atom, CountGoal, Domain, GoalItem, Literal, Problem, TypedName
from symplan.pddl.parser import load_domain
from symplan.world.catalogue import Catalogue
from symplan.world.datafiles import HOUSEHOLD_DIR
from symplan.world.goals import Goal, GoalPredicate, check_goal, load_pools
from symplan.world.observation import AGENT_CLASS, AGENT_ID, Edge, Node, Observation
from symplan.world.placement import sample_placement, slot_position
from symplan.world.scene import Scene
from symplan.world.state import HANDS, Fact, WorldState, index_facts

GroundAction = tuple[str, ...]  # ("grab", "plate_1", "cabinet_1", "right")

# How many leading arguments of each verb an agent names (VirtualHome style); the rest are
# bookkeeping the simulator fills in (see HouseholdWorld.complete).
VISIBLE_ARGS = {"walk": 1, "grab": 1, "putin": 2, "putback": 2, "open": 1, "close": 1,
                "switchon": 1, "switchoff": 1}
AGENT_SIZE = (0.5, 0.5, 1.8)
NODE_CACHE = 100_000  # observation nodes kept per world (rebuilt from scratch beyond)
ACTION_CACHE = 100_000  # parsed and bound actions kept per world


class InfeasibleAction(SymplanError):
    """The action cannot be executed in this state; ``reason`` says why in plain words."""

    def __init__(self, action: Sequence[str] | str, reason: str) -> None:
        self.action = action if isinstance(action, str) else action_text(action)
        self.reason = reason
        super().__init__(f"{self.action}: {reason}")


def action_text(action: Sequence[str]) -> str:
    return "(" + " ".join(action) + ")"


def parse_action(action: str | Sequence[str]) -> GroundAction:
    """``"(grab plate_1 cabinet_1 right)"``, ``"grab plate_1"`` or a tuple -> lower-case tuple."""
    if isinstance(action, str):
        text = action.strip()
        if text.startswith("(") and text.endswith(")"):
            text = text[1:-1]
        parts = tuple(p.lower() for p in text.split())
    else:
        parts = tuple(str(p).lower() for p in action)
    if not parts:
        raise InfeasibleAction(str(action), "empty action")
    return parts


def load_household_domain(catalogue: Catalogue, root: str | Path = HOUSEHOLD_DIR) -> Domain:
    """``domain.pddl`` with a type for every catalogue class it does not declare yet."""
    path = Path(root) / "domain.pddl"
    domain = load_domain(path)
    declared = dict(domain.types)
    extra = []
    for cls in catalogue.classes:
        if cls.name in declared:
            if declared[cls.name] != cls.kind:
                raise InputError(f"type '{cls.name}' is declared under '{declared[cls.name]}' "
                                 f"but the catalogue ({cls.source}) makes it a {cls.kind}",
                                 file=str(path))
        else:
            extra.append((cls.name, cls.kind))
    return replace(domain, types=domain.types + tuple(extra)) if extra else domain


@dataclass(frozen=True)
class _Schema:
    """An action schema with its arguments resolved to parameter positions or constants."""

    name: str
    params: tuple[str, ...]
    types: tuple[str, ...]
    pre: tuple[tuple[str, tuple[int | str, ...], bool], ...]
    add: tuple[tuple[str, tuple[int | str, ...]], ...]
    delete: tuple[tuple[str, tuple[int | str, ...]], ...]


def _compile(action, constants: set[str]) -> _Schema:
    index = {p.name: i for i, p in enumerate(action.parameters)}

    def spec(args: Iterable[str]) -> tuple[int | str, ...]:
        return tuple(index[a] if a in index else a for a in args)

    return _Schema(
        action.name,
        tuple(p.name for p in action.parameters),
        tuple(p.type for p in action.parameters),
        tuple((lit.atom.predicate, spec(lit.atom.args), lit.positive)
              for lit in action.precondition),
        tuple((a.predicate, spec(a.args)) for a in action.add_effects),
        tuple((a.predicate, spec(a.args)) for a in action.del_effects),
    )


def _bind(spec: tuple[int | str, ...], args: Sequence[str]) -> tuple[str, ...]:
    return tuple(args[a] if isinstance(a, int) else a for a in spec)


def _updated_index(state: WorldState, deleted: set[Fact], added: set[Fact]):
    """The successor's ``WorldState._index`` from the parent's and the effects, so that a step
    costs what its effects cost, not a scan of every fact."""
    place, where, relation, held = state._index
    where, relation, held = dict(where), dict(relation), dict(held)
    for f in deleted:
        if f in added:
            continue
        head = f[0]
        if head == "in":
            where.pop(f[1], None)
        elif head == "on" or head == "inside":
            relation.pop(f[1], None)
        elif head == "holding":
            held.pop(f[1], None)
        elif head == "agent-at" and place == f[1]:
            place = ""
    place = index_facts(added, place, where, relation, held)
    return place, where, relation, held


class HouseholdWorld:
    """One layout, its domain and its static facts; stateless otherwise (states are values)."""

    def __init__(self, scene: Scene, root: str | Path = HOUSEHOLD_DIR,
                 domain: Domain | None = None) -> None:
        self.scene = scene
        self.catalogue = scene.catalogue
        self.domain = domain or load_household_domain(scene.catalogue, root)
        constants = {c.name for c in self.domain.constants}
        self._schemas = {a.name: _compile(a, constants) for a in self.domain.actions}
        changed = {e.predicate for a in self.domain.actions
                   for e in (*a.add_effects, *a.del_effects)}
        self.static_predicates = frozenset(p.name for p in self.domain.predicates) - changed
        self._ancestors = {t: set(self.domain.supertypes(t)) for t, _ in self.domain.types}
        self._fixed_types: dict[str, str] = {c.name: c.type for c in self.domain.constants}
        for room in scene.rooms:
            self._fixed_types[room.id] = "room"
        for piece in scene.furniture:
            self._fixed_types[piece.id] = piece.cls.name
        self.statics = frozenset(self._static_facts())
        self._hands_and_rooms = {r.id for r in scene.rooms} | constants
        # Item classes the goal pools name: a placement with a given object count has them first.
        pools_file = Path(root) / "goal_pools.json"
        pools = load_pools(root).values() if pools_file.is_file() else ()
        self.goal_classes = tuple(dict.fromkeys(
            p.args[0] for pool in pools for p in pool if p.relation in ("INSIDE", "ON")))
        self._cached_items: tuple | None = None
        self._cached_types: dict[str, str] = {}
        # What observations repeat: the room nodes never change, a piece of furniture's node
        # only with its states and an item's node only with where it sits, so each is built
        # once per world (observe runs after every step of every episode).
        self._room_nodes = tuple(self._room_node(r) for r in scene.rooms)
        self._room_ids = frozenset(r.id for r in scene.rooms)
        self._furniture_of_room = {r.id: tuple(f for f in scene.furniture if f.room == r.id)
                                   for r in scene.rooms}
        self._furniture_ids_of_room = {r: frozenset(f.id for f in pieces)
                                       for r, pieces in self._furniture_of_room.items()}
        self._node_cache: dict[tuple, Node] = {}
        self._edge_cache: dict[tuple, Edge] = {}
        self._parsed: dict[str | tuple, GroundAction] = {}
        self._goal_keys: dict[Goal, tuple] = {}  # goal_counts: (look-up keys, targets)
        self._grounded: dict[GroundAction, tuple] = {}

    # ----------------------------------------------------------------- states
    def initial_state(self, seed: int | np.random.Generator = 0, mode: str = "normal",
                      n_items: int | None = None) -> WorldState:
        """A seeded placement (see ``placement.sample_placement``); ``n_items`` fixes the number
        of items, the goal-pool classes coming first."""
        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        return sample_placement(self.scene, rng, mode, n_items, self.goal_classes)

    def _static_facts(self) -> Iterable[Fact]:
        scene = self.scene
        places_by_room = {r.id: [r.id] + [f.id for f in scene.furniture_in(r.id)]
                          for r in scene.rooms}
        rooms = [r.id for r in scene.rooms]
        for members in places_by_room.values():
            for a in members:
                for b in members:
                    if a != b and not scene.is_room(b):
                        yield ("adjacent", a, b)
                for r in rooms:
                    if r != a:
                        yield ("adjacent", a, r)
        for piece in scene.furniture:
            c = piece.cls
            for flag, pred in ((c.container, "is-container"), (c.surface, "is-surface"),
                               (c.openable, "openable"), (c.switchable, "switchable")):
                if flag:
                    yield (pred, piece.id)

    def object_types(self, state: WorldState) -> dict[str, str]:
        """Object name -> its most specific type, for the scene and this state's items."""
        if state.items is not self._cached_items:
            types = dict(self._fixed_types)
            types.update(state.items)
            self._cached_items, self._cached_types = state.items, types
        return self._cached_types

    def holds(self, state: WorldState, fact: Fact) -> bool:
        return fact in state.facts or fact in self.statics

    # ---------------------------------------------------------------- actions
    def complete(self, state: WorldState, action: str | Sequence[str]) -> GroundAction:
        """Fill in the bookkeeping arguments of a short action like ``("grab", "plate_1")``.

        walk X: to X, from where the agent is (walking to an item means walking to the furniture
        it is on or in); grab I: from I's holder, with the first free hand (right, then left);
        putin/putback I H: with the hand that holds I. A full action is returned unchanged.
        """
        act = self._parse(action)
        verb, args = act[0], list(act[1:])
        schema = self._schemas.get(verb)
        if schema is None:
            raise InfeasibleAction(act, f"unknown action '{verb}' (expected one of "
                                        f"{', '.join(self._schemas)})")
        if len(args) >= len(schema.params):
            return act
        if len(args) != VISIBLE_ARGS.get(verb, len(schema.params)):
            raise InfeasibleAction(act, f"{verb} takes {VISIBLE_ARGS[verb]} object(s)")
        types = self.object_types(state)
        for a in args:
            if a not in types:
                raise InfeasibleAction(act, f"there is no object '{a}'")
        if verb == "walk":
            target = args[0]
            if types[target] in self._ancestors and "item" in self._ancestors[types[target]]:
                holder = state.holder_of(target)
                if holder is None:
                    raise InfeasibleAction(act, f"{target} is in the agent's hand already")
                target = holder
            return ("walk", target, state.agent_place())
        if verb == "grab":
            item = args[0]
            holder = state.holder_of(item)
            if holder is None:
                raise InfeasibleAction(act, f"{item} is already held" if item in
                                       state.held().values() else f"{item} cannot be grabbed")
            free = state.free_hands()
            if not free:
                raise InfeasibleAction(act, "both hands are full; put something down first")
            return ("grab", item, holder, free[0])
        if verb in ("putin", "putback"):
            item = args[0]
            hands = [h for h, i in state.held().items() if i == item]
            if not hands:
                raise InfeasibleAction(act, f"the agent does not hold {item}; grab it first")
            return (verb, item, args[1], hands[0])
        return act

    def _parse(self, action: str | Sequence[str]) -> GroundAction:
        """``parse_action``, remembered for action texts and tuples (plans repeat the same
        few)."""
        if not isinstance(action, (str, tuple)):
            return parse_action(action)
        act = self._parsed.get(action)
        if act is None:
            if len(self._parsed) > ACTION_CACHE:
                self._parsed.clear()
            act = self._parsed[action] = parse_action(action)
        return act

    def _ground(self, act: GroundAction) -> tuple | None:
        """(schema, preconditions as (fact, positive), deleted facts, added facts) of a full
        action, bound once per action; None for an unknown verb or a wrong argument count."""
        ground = self._grounded.get(act)
        if ground is None:
            schema = self._schemas.get(act[0])
            args = act[1:]
            if schema is None or len(args) != len(schema.params):
                return None
            ground = (schema,
                      tuple(((p, *_bind(sp, args)), positive) for p, sp, positive in schema.pre),
                      frozenset((p, *_bind(sp, args)) for p, sp in schema.delete),
                      frozenset((p, *_bind(sp, args)) for p, sp in schema.add))
            if len(self._grounded) > ACTION_CACHE:
                self._grounded.clear()
            self._grounded[act] = ground
        return ground

    def why_not(self, state: WorldState, action: str | Sequence[str]) -> str | None:
        """None if the full action is applicable, else the reason it is not."""
        act = self._parse(action)
        return self._why_not(state, act, self._ground(act))

    def _why_not(self, state: WorldState, act: GroundAction, ground: tuple | None) -> str | None:
        if ground is None:
            schema = self._schemas.get(act[0])
            if schema is None:
                return f"unknown action '{act[0]}'"
            return (f"{act[0]} takes {len(schema.params)} arguments "
                    f"({' '.join(schema.params)}), got {len(act) - 1}")
        schema, pre = ground[0], ground[1]
        types = self.object_types(state)
        ancestors = self._ancestors
        for arg, wanted in zip(act[1:], schema.types, strict=True):
            have = types.get(arg)
            if have is None:
                return f"there is no object '{arg}'"
            if wanted not in ancestors.get(have, {have, "object"}):
                return f"{arg} is a {have}, not a {wanted}"
        facts, statics = state.facts, self.statics
        for fact, positive in pre:
            if (fact in facts or fact in statics) != positive:
                return self._reason(state, act[0], fact, positive)
        return None

    def apply(self, state: WorldState, action: str | Sequence[str]) -> WorldState:
        """The successor state; raises ``InfeasibleAction`` with the reason if not applicable.

        Short VirtualHome-style actions (``"walk fridge_1"``, ``("grab", "plate_1")``) are
        completed first (see ``complete``).
        """
        act = self.complete(state, action)
        ground = self._ground(act)
        reason = self._why_not(state, act, ground)
        if reason is not None:
            raise InfeasibleAction(act, reason)
        _, _, deleted, added = ground
        facts = (state.facts - deleted) | added
        slots = dict(state.slots)
        for fact in deleted:
            if fact[0] == "in" and fact not in added:
                slots.pop(fact[1], None)
        for fact in added:
            if fact[0] == "in" and fact not in state.facts:
                taken = {slots[i] for i in state.contents(fact[2]) if i in slots}
                slot = 0
                while slot in taken:
                    slot += 1
                slots[fact[1]] = slot
        successor = WorldState(frozenset(facts), state.items, slots)
        successor.__dict__["_index"] = _updated_index(state, deleted, added)
        return successor

    def applicable_actions(self, state: WorldState) -> list[GroundAction]:
        """Every full ground action applicable in ``state``, in a deterministic order.

        Found by matching the schemata's positive preconditions against the facts (a lifted
        successor generator), so it costs what the agent's surroundings cost, not the scene.
        """
        by_pred: dict[str, list[Fact]] = {}
        for fact in (*state.facts, *self.statics):
            by_pred.setdefault(fact[0], []).append(fact)
        types = self.object_types(state)
        result: list[GroundAction] = []
        for schema in self._schemas.values():
            positives = [(p, s) for p, s, pos in schema.pre if pos]
            bindings: list[dict[int, str]] = [{}]
            for pred, spec in positives:
                nxt = []
                for binding in bindings:
                    for fact in by_pred.get(pred, ()):
                        b = dict(binding)
                        ok = True
                        for value, arg in zip(fact[1:], spec, strict=True):
                            if isinstance(arg, str):
                                ok = value == arg
                            elif arg in b:
                                ok = b[arg] == value
                            else:
                                b[arg] = value
                            if not ok:
                                break
                        if ok:
                            nxt.append(b)
                bindings = nxt
            for binding in bindings:
                if len(binding) != len(schema.params):
                    continue  # a parameter only in negative preconditions: not in this domain
                act = (schema.name, *(binding[i] for i in range(len(schema.params))))
                typed = all(types.get(a) is not None and t in self._ancestors.get(types[a], ())
                            for a, t in zip(act[1:], schema.types, strict=True))
                if typed and self.why_not(state, act) is None:
                    result.append(act)
        return sorted(set(result))

    def _reason(self, state: WorldState, verb: str, fact: Fact, positive: bool) -> str:
        pred, args = fact[0], fact[1:]
        where = state.agent_place()
        if pred == "agent-at":
            return f"the agent is at {where}, not at {args[0]}; walk to {args[0]} first"
        if pred == "adjacent":
            src, dst = args
            if src == dst:
                return f"the agent is at {dst} already"
            return f"{dst} is in another room; walk to {self.room_of(dst)} first"
        if pred == "in":
            holder = state.holder_of(args[0])
            return (f"{args[0]} is not at {args[1]}" +
                    (f" (it is at {holder})" if holder else " (it is in a hand)"))
        if pred == "accessible":
            if self.holds(state, ("closed", args[0])):
                return f"{args[0]} is closed; open it first"
            return f"{args[0]} holds nothing"
        if pred == "free":
            return f"the {args[0]} hand is holding {state.held().get(args[0])}"
        if pred == "holding":
            return f"the {args[0]} hand does not hold {args[1]}"
        if pred == "is-container":
            return f"{args[0]} is not a container (use putback for surfaces)"
        if pred == "is-surface":
            return f"{args[0]} is not a surface (use putin for containers)"
        if pred == "openable":
            return f"{args[0]} cannot be opened or closed"
        if pred == "switchable":
            return f"{args[0]} has no switch"
        if pred == "closed":
            if verb == "switchon":
                return f"{args[0]} is open; close it before switching it on"
            return f"{args[0]} is open already"
        if pred == "idle":
            if verb == "open":
                return f"{args[0]} is running; switch it off before opening it"
            return f"{args[0]} is on already"
        if pred == "switched-on":
            return f"{args[0]} is off already"
        return f"precondition {'' if positive else 'not '}({' '.join(fact)}) does not hold"

    def room_of(self, place: str) -> str:
        """The room a place (room or furniture id) is in."""
        if self.scene.is_room(place):
            return place
        return self.scene.piece(place).room

    # ------------------------------------------------------------------ goals
    def goal_items(self, goal: Goal) -> tuple[GoalItem, ...]:
        """The PDDL goal: one ``CountGoal`` per INSIDE/ON predicate, a literal per CLOSE/TURNON.

        A target class means the scene's first piece of that class (``Scene.first_of_class``).
        """
        check_goal(goal, self.catalogue)
        items: list[GoalItem] = []
        for pred in goal.predicates:
            target = self.target_of(pred)
            if pred.relation in ("INSIDE", "ON"):
                rel = "inside" if pred.relation == "INSIDE" else "on"
                var = TypedName("?x", pred.args[0])
                items.append(CountGoal(pred.count, var,
                                       (Literal(Atom(rel, ("?x", target))),)))
            elif pred.relation == "CLOSE":
                items.append(Literal(Atom("closed", (target,))))
            else:
                items.append(Literal(Atom("switched-on", (target,))))
        return tuple(items)

    def target_of(self, pred: GoalPredicate) -> str:
        """The object a goal predicate's last class names: the layout's first of that class."""
        cls = pred.args[-1]
        piece = self.scene.first_of_class(cls)
        if piece is None:
            raise InputError(f"{pred}: scene {self.scene.index} has no {cls}", file="<goal>",
                             line=1, column=pred.column)
        return piece.id

    def predicate_progress(self, state: WorldState, pred: GoalPredicate) -> int:
        """How many of the predicate's units hold (at most its multiplicity)."""
        target = self.target_of(pred)
        if pred.relation == "CLOSE":
            return int(("closed", target) in state.facts)
        if pred.relation == "TURNON":
            return int(("switched-on", target) in state.facts)
        rel = "inside" if pred.relation == "INSIDE" else "on"
        classes = self.object_types(state)
        n = sum(1 for f in state.facts
                if f[0] == rel and f[2] == target and classes.get(f[1]) == pred.args[0])
        return min(n, pred.count)

    def goal_counts(self, state: WorldState, goal: Goal) -> list[int]:
        """``predicate_progress`` of every goal predicate, from one pass over the facts (the
        env asks after every step)."""
        found = self._goal_keys.get(goal)
        if found is None:  # per predicate: (fact, None) for CLOSE/TURNON, else (None, key)
            keys = []
            for pred in goal.predicates:
                target = self.target_of(pred)
                if pred.relation == "CLOSE":
                    keys.append((("closed", target), None))
                elif pred.relation == "TURNON":
                    keys.append((("switched-on", target), None))
                else:
                    rel = "inside" if pred.relation == "INSIDE" else "on"
                    keys.append((None, (rel, target, pred.args[0])))
            if len(self._goal_keys) > NODE_CACHE:
                self._goal_keys.clear()
            targets = frozenset(key[1] for _, key in keys if key is not None)
            found = self._goal_keys[goal] = (keys, targets)
        keys, targets = found
        classes = self.object_types(state)
        # Only the items on or in a goal target can count: the others are not even keyed.
        _, where, relation, _ = state._index
        placed: dict[tuple[str | None, str, str | None], int] = {}
        for item, holder in where.items():
            if holder in targets:
                key = (relation.get(item), holder, classes.get(item))
                placed[key] = placed.get(key, 0) + 1
        facts = state.facts
        return [int(fact in facts) if fact is not None else min(placed.get(key, 0), pred.count)
                for (fact, key), pred in zip(keys, goal.predicates, strict=True)]

    def goal_progress(self, state: WorldState, goal: Goal) -> float:
        """Fraction of goal units satisfied: INSIDE(plate, sink):2 with one plate there is 1/2."""
        done = sum(self.goal_counts(state, goal))
        return done / goal.units if goal.units else 1.0

    def is_goal(self, state: WorldState, goal: Goal) -> bool:
        return all(n == p.count for n, p in zip(self.goal_counts(state, goal), goal.predicates,
                                                strict=True))

    def to_problem(self, state: WorldState, goal: Goal, name: str | None = None,
                   prune: bool = False) -> Problem:
        """The full-observability planning problem from ``state`` to ``goal``.

        ``prune`` keeps only the objects a plan can need (``relevant_objects``): far smaller
        problems with the same solvability, for callers that plan often (the expert).
        """
        check_goal(goal, self.catalogue)
        keep = self.relevant_objects(state, goal) if prune else None
        objects = [TypedName(r.id, "room") for r in self.scene.rooms]
        objects += [TypedName(f.id, f.cls.name) for f in self.scene.furniture
                    if keep is None or f.id in keep]
        objects += [TypedName(i, c) for i, c in state.items if keep is None or i in keep]
        facts = (*self.statics, *state.facts)
        if keep is not None:
            known = keep | self._hands_and_rooms
            facts = tuple(f for f in facts if all(a in known for a in f[1:]))
        init = tuple(sorted(Atom(f[0], f[1:]) for f in facts))
        return Problem(name or f"household-scene{self.scene.index}", self.domain, tuple(objects),
                       init, self.goal_items(goal),
                       meta={"scene": self.scene.index, "scene_file": self.scene.path,
                             "goal": str(goal), "pruned": prune})

    def relevant_objects(self, state: WorldState, goal: Goal) -> set[str]:
        """Items and furniture a plan for ``goal`` can need; rooms and hands are always kept.

        Items of the classes the goal counts, items in hand (they occupy a hand), the goal's
        targets, the furniture those items are on or in, and the agent's place. Dropping the
        rest loses no solution: another item never blocks anything (the domain has no
        capacities), and an item set down to free a hand can go back where it came from.
        """
        check_goal(goal, self.catalogue)
        classes = {p.args[0] for p in goal.predicates if p.relation in ("INSIDE", "ON")}
        keep = {self.target_of(p) for p in goal.predicates}
        held = set(state.held().values())
        for item, cls in state.items:
            if cls in classes or item in held:
                keep.add(item)
        for f in state.facts:
            if f[0] == "in" and f[1] in keep:
                keep.add(f[2])
        place = state.agent_place()
        if not self.scene.is_room(place):
            keep.add(place)
        return keep

    # ----------------------------------------------------------- observations
    def agent_room(self, state: WorldState) -> str:
        return self.room_of(state.agent_place())

    def agent_position(self, state: WorldState) -> tuple[float, float, float]:
        place = state.agent_place()
        if self.scene.is_room(place):
            x, y = self.scene.room(place).center
            return (x, y, 0.0)
        return self.scene.piece(place).standing_point()

    def item_position(self, state: WorldState, item: str) -> tuple[float, float, float]:
        """The item's centre: its slot on or in its holder, or in front of the agent's hand."""
        cls = self.catalogue[self.object_types(state)[item]]
        holder = state.holder_of(item)
        if holder is None:
            hand = next(h for h, i in state.held().items() if i == item)
            x, y, _ = self.agent_position(state)
            offset = 0.25 if hand == HANDS[0] else -0.25
            return (round(x, 4), round(y + offset, 4), 1.0)
        piece = self.scene.piece(holder)
        return slot_position(piece, state.slots.get(item, 0), cls.size,
                             state.relation_of(item) or "on")

    def visible(self, state: WorldState) -> set[str]:
        """Ids of the rooms, the current room's furniture, its items not in a closed container,
        the held items and the agent."""
        room = self.agent_room(state)
        seen = set(self._room_ids)
        seen.update(f.id for f in self._furniture_of_room.get(room, ()))
        seen.update(self._visible_items(state, room))
        seen.add(AGENT_ID)
        return seen

    def _visible_items(self, state: WorldState, room: str) -> set[str]:
        """The items in ``room`` not inside a closed container, and the held ones."""
        _, where, _, held = state._index
        here = self._furniture_ids_of_room.get(room, frozenset())
        facts = state.facts
        shut = {h for h in here if ("closed", h) in facts}
        items = {i for i, h in where.items() if h in here and h not in shut}
        items.update(held.values())
        return items

    def _room_node(self, r) -> Node:
        w, d = r.max[0] - r.min[0], r.max[1] - r.min[1]
        h = self.scene.wall_height
        return Node(r.id, r.cls, "room", (), (r.center[0], r.center[1], h / 2), (w, d, h))

    def _cached_node(self, key: tuple, build) -> Node:
        node = self._node_cache.get(key)
        if node is None:
            if len(self._node_cache) > NODE_CACHE:
                self._node_cache.clear()
            node = self._node_cache[key] = build()
        return node

    def _edge(self, source: str, relation: str, target: str) -> Edge:
        """The one ``Edge`` object for these fields (edges repeat from step to step, and a
        dict look-up costs a fraction of building a frozen dataclass)."""
        key = (source, relation, target)
        edge = self._edge_cache.get(key)
        if edge is None:
            if len(self._edge_cache) > NODE_CACHE:
                self._edge_cache.clear()
            edge = self._edge_cache[key] = Edge(source, relation, target)
        return edge

    def observe(self, state: WorldState) -> Observation:
        place = state.agent_place()
        room = place if place in self._room_ids else self.scene.piece(place).room
        types = self.object_types(state)
        catalogue = self.catalogue
        scene = self.scene
        facts = state.facts
        cache = self._node_cache
        edge = self._edge
        nodes: list[Node] = list(self._room_nodes)
        for piece in self._furniture_of_room.get(room, ()):
            pid = piece.id
            cls = piece.cls
            states = []
            if cls.openable:
                states.append("CLOSED" if ("closed", pid) in facts else "OPEN")
            if cls.switchable:
                states.append("ON" if ("switched-on", pid) in facts else "OFF")
            states = tuple(states)
            node = cache.get(("furniture", pid, states))
            if node is None:
                node = self._cached_node(("furniture", pid, states), lambda piece=piece,
                                         states=states: Node(piece.id, piece.cls.name,
                                                             "furniture", states, piece.center,
                                                             piece.size, piece.yaw))
            nodes.append(node)
        _, where_of, relation_of, held = state._index
        items = sorted(self._visible_items(state, room))
        where = [(item, where_of.get(item)) for item in items]
        slots = state.slots
        for item, holder in where:
            cls = catalogue[types[item]]
            if holder is None:  # in a hand: placed by the agent's position and the hand
                hand = next(h for h, i in held.items() if i == item)
                key = ("held", item, cls.name, place, hand)
                node = cache.get(key)
                if node is None:
                    position = self.item_position(state, item)
                    node = self._cached_node(key, lambda item=item, cls=cls, p=position: Node(
                        item, cls.name, "item", (), p, cls.size, 0.0))
                nodes.append(node)
                continue
            slot, rel = slots.get(item, 0), relation_of.get(item) or "on"
            key = ("item", item, cls.name, holder, slot, rel)
            node = cache.get(key)
            if node is None:
                node = self._cached_node(key, lambda item=item, cls=cls, holder=holder,
                                         slot=slot, rel=rel: Node(
                    item, cls.name, "item", (),
                    slot_position(scene.piece(holder), slot, cls.size, rel), cls.size,
                    scene.piece(holder).yaw))
            nodes.append(node)
        x, y, _ = self.agent_position(state)
        nodes.append(self._cached_node(("agent", place), lambda: Node(
            AGENT_ID, AGENT_CLASS, "agent", (), (x, y, AGENT_SIZE[2] / 2), AGENT_SIZE)))
        edges: list[Edge] = [edge(AGENT_ID, "INSIDE", room)]
        for piece in self._furniture_of_room.get(room, ()):
            edges.append(edge(piece.id, "INSIDE", room))
        for item, holder in where:
            if holder is None:
                continue
            edges.append(edge(item, "INSIDE", room))
            rel = relation_of.get(item)
            edges.append(edge(item, "INSIDE" if rel == "inside" else "ON", holder))
        if place not in self._room_ids:
            edges.append(edge(AGENT_ID, "CLOSE", place))
            for item, holder in where:
                if holder == place:
                    edges.append(edge(AGENT_ID, "CLOSE", item))
        for hand, item in sorted(held.items()):
            edges.append(edge(AGENT_ID, "HOLDS_RH" if hand == HANDS[0] else "HOLDS_LH", item))
        return Observation(room, place, tuple(nodes), tuple(edges))

    def _states(self, state: WorldState, piece_id: str) -> tuple[str, ...]:
        cls = self.scene.piece(piece_id).cls
        out = []
        if cls.openable:
            out.append("CLOSED" if ("closed", piece_id) in state.facts else "OPEN")
        if cls.switchable:
            out.append("ON" if ("switched-on", piece_id) in state.facts else "OFF")
        return tuple(out)
