"""A hand-written household solver: fetch-and-deliver, two items per trip, doors handled.

Not a planner (no search, no optimality): it follows the obvious script a person would, and every
step goes through ``HouseholdWorld.apply``, so its output is a valid plan by construction. It
exists to prove solvability fast (tests check every split with it), as a plan-length baseline for
the planners, and as a fallback for callers that must never fail on a solvable task.
"""

from __future__ import annotations

from symplan.world.goals import Goal, GoalPredicate
from symplan.world.simulator import GroundAction, HouseholdWorld, InfeasibleAction
from symplan.world.state import HANDS, WorldState


class _TooLong(Exception):
    """The plan has grown past the length the caller asked about."""


class _Script:
    def __init__(self, world: HouseholdWorld, state: WorldState,
                 budget: int | None = None) -> None:
        self.world = world
        self.state = state
        self.plan: list[GroundAction] = []
        self.budget = budget  # the most actions wanted; one more raises _TooLong

    def _check_budget(self) -> None:
        if self.budget is not None and len(self.plan) >= self.budget:
            raise _TooLong

    def do(self, action: tuple[str, ...]) -> None:
        self._check_budget()
        full = self.world.complete(self.state, action)
        self.state = self.world.apply(self.state, full)
        self.plan.append(full)

    def go(self, place: str) -> None:
        world, here = self.world, self.state.agent_place()
        if here == place:
            return
        if world.room_of(here) != world.room_of(place):
            self.do(("walk", world.room_of(place)))
        if self.state.agent_place() != place:
            self.do(("walk", place))

    def make_accessible(self, holder: str) -> None:
        if ("closed", holder) in self.state.facts:
            self.go(holder)
            if ("switched-on", holder) in self.state.facts:
                self.do(("switchoff", holder))
            self.do(("open", holder))

    def fetch(self, item: str) -> None:
        holder = self.state.holder_of(item)
        if holder is None:
            return  # already in a hand
        self.go(holder)
        self.make_accessible(holder)
        self.do(("grab", item))

    def deliver(self, item: str, target: str, relation: str) -> None:
        self.go(target)
        if relation == "inside":
            self.make_accessible(target)
            self.do(("putin", item, target))
        else:
            self.do(("putback", item, target))

    def set_down(self, item: str) -> None:
        """Put an unneeded held item on a surface of the current room (or the first one)."""
        room = self.world.agent_room(self.state)
        surfaces = [f for f in self.world.scene.furniture if f.cls.surface]
        here = [f for f in surfaces if f.room == room] or surfaces
        self.deliver(item, here[0].id, "on")


class _Light:
    """The few facts the script reads (the agent's place, item holders, hands, closed and
    switched-on furniture), updated in place instead of through a new ``WorldState`` per
    action; it answers the script's questions the way a ``WorldState`` does."""

    def __init__(self, state: WorldState) -> None:
        place, where, _, held = state._index
        self.place = place
        self.where = dict(where)
        self.hands = dict(held)  # hand -> item
        self.facts = {f for f in state.facts if f[0] in ("closed", "switched-on")}

    def agent_place(self) -> str:
        return self.place

    def holder_of(self, item: str) -> str | None:
        return self.where.get(item)

    def free_hands(self) -> list[str]:
        return [h for h in HANDS if h not in self.hands]

    def held(self) -> dict[str, str]:
        return dict(self.hands)


class _Sketch(_Script):
    """The script's moves on a ``_Light`` state, without the simulator: the same actions (the
    script only takes actions whose effects it knows), unvalidated, about 15x cheaper each.
    Used to recognise plans that are too long; one that fits is replayed for real."""

    def __init__(self, world: HouseholdWorld, state: WorldState,
                 budget: int | None = None) -> None:
        super().__init__(world, state, budget)
        self.state = _Light(state)

    def do(self, action: tuple[str, ...]) -> None:
        self._check_budget()
        s, verb, args = self.state, action[0], action[1:]
        if verb == "walk":
            s.place = args[0]
        elif verb == "grab":
            s.hands[s.free_hands()[0]] = args[0]
            del s.where[args[0]]
        elif verb in ("putin", "putback"):
            del s.hands[next(h for h, i in s.hands.items() if i == args[0])]
            s.where[args[0]] = args[1]
        elif verb in ("open", "close"):
            (s.facts.discard if verb == "open" else s.facts.add)(("closed", args[0]))
        elif verb in ("switchon", "switchoff"):
            (s.facts.add if verb == "switchon" else s.facts.discard)(("switched-on", args[0]))
        else:
            raise AssertionError(f"the sketch does not know {verb}")  # a bug in this module
        self.plan.append(action)


def scripted_plan(world: HouseholdWorld, state: WorldState, goal: Goal) -> list[str]:
    """A valid plan from ``state`` to ``goal`` as PDDL action strings.

    Raises ``InfeasibleAction`` when the scene lacks the objects the goal counts.
    """
    return _scripted(world, state, goal, None)


def scripted_plan_fits(world: HouseholdWorld, state: WorldState, goal: Goal,
                       max_length: int) -> bool:
    """``len(scripted_plan(world, state, goal)) <= max_length``, without finishing a plan
    that is already longer: the script stops at its ``max_length + 1``-th action. Task
    sampling rejects most candidate goals this way (their plans run 50% past the limit).

    The script runs as a sketch first (``_Sketch``: its moves without the simulator); only a
    plan that fits is replayed through ``HouseholdWorld.apply``, which checks every action as
    ``scripted_plan`` does. Same answer (tested: sketch and plan have the same actions).
    """
    try:
        _scripted(world, state, goal, max_length, _Sketch)
        _scripted(world, state, goal, max_length, _Script)
    except _TooLong:
        return False
    return True


def _scripted(world: HouseholdWorld, state: WorldState, goal: Goal, budget: int | None,
              kind: type[_Script] = _Script) -> list[str]:
    script = kind(world, state, budget)
    classes = world.object_types(state)
    relations = [p for p in goal.predicates if p.relation in ("INSIDE", "ON")]
    # Items already counting towards a predicate stay where they are.
    locked: set[str] = set()
    pending: list[tuple[GoalPredicate, str, str]] = []  # (predicate, target, relation)
    for pred in relations:
        target, rel = world.target_of(pred), "inside" if pred.relation == "INSIDE" else "on"
        there = sorted(f[1] for f in state.facts
                       if f[0] == rel and f[2] == target and classes.get(f[1]) == pred.args[0]
                       and f[1] not in locked)[:pred.count]
        locked.update(there)
        pending.extend((pred, target, rel) for _ in range(pred.count - len(there)))
    # Choose the items to move, per unit, from those not locked.
    chosen: list[tuple[str, str, str]] = []  # (item, target, relation)
    used = set(locked)
    for pred, target, rel in pending:
        held = [i for i in state.held().values() if classes[i] == pred.args[0] and i not in used]
        free = sorted(i for i, c in state.items if c == pred.args[0] and i not in used)
        candidates = held + [i for i in free if i not in held]
        if not candidates:
            raise InfeasibleAction(str(pred), f"the scene has too few {pred.args[0]} objects")
        used.add(candidates[0])
        chosen.append((candidates[0], target, rel))
    wanted = {item for item, _, _ in chosen}
    for item in list(state.held().values()):
        if item not in wanted:
            script.set_down(item)
    # Held items first; then two per trip, the second sharing the first's target or source.
    chosen.sort(key=lambda c: (c[0] not in state.held().values(), c[1], c[0]))
    while chosen:
        first = chosen.pop(0)
        script.fetch(first[0])
        batch = [first]
        if chosen and script.state.free_hands():
            source = script.state.holder_of
            origin = state.holder_of(first[0])
            partner = next((c for c in chosen if c[1] == first[1]), None) or next(
                (c for c in chosen if source(c[0]) is not None and source(c[0]) == origin), None)
            if partner is not None:
                chosen.remove(partner)
                script.fetch(partner[0])
                batch.append(partner)
        for item, target, rel in batch:
            script.deliver(item, target, rel)
    for pred in goal.predicates:
        target = world.target_of(pred)
        if pred.relation == "CLOSE" and ("closed", target) not in script.state.facts:
            script.go(target)
            script.do(("close", target))
    for pred in goal.predicates:
        target = world.target_of(pred)
        if pred.relation == "TURNON" and ("switched-on", target) not in script.state.facts:
            script.go(target)
            if ("closed", target) not in script.state.facts:
                script.do(("close", target))
            script.do(("switchon", target))
    if kind is _Script and not world.is_goal(script.state, goal):
        raise AssertionError(f"scripted plan misses {goal}")  # a bug in this script
    return ["(" + " ".join(a) + ")" for a in script.plan]
