"""The belief-replanning expert and the full-observability oracle plan.

The expert acts under partial observability: it keeps a ``Belief`` over where the unseen items
are, plans with a symplan planner (the regression planner by default) in the belief's most likely
world (or a sampled one), executes the plan one action at a time, and replans only when an
observation contradicts the plan: when the belief changed and the rest of the plan no longer
works in the new most likely world (a container it meant to take a plate from turned out to hold
none), or when an action failed.

Why plans cover a few goal units at a time (``units_per_plan``, default 2, one per hand): a LID
goal has up to ~20 units and the agent knows little about the world at the start, so a plan for
the whole goal is mostly guesswork that the first opened cabinet invalidates, and planning for
the whole goal costs far more than the small problems that a plan for the next one or two items
needs. The expert picks the next units greedily (the cheapest item to fetch for a predicate that
still has a deficit, then one that shares its source or target), and the planner decides the
actions, the hands and the order. ``units_per_plan=None`` plans for the whole goal at once.

Planning problems are kept small: only the items the next units need (and those already
satisfying predicates of the same classes, which must stay), their holders, the targets and the
rooms involved. Grounding would still cost more than the search, so each layout is grounded
once (``Universe``) and each problem's task is cut from that grounding (``Cut``, cached by object
set and goal, its initial state filled in per call).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from symplan.errors import ExitCode, SymplanError
from symplan.grounding import ground
from symplan.pddl.model import Atom, CountGoal, GoalItem, Literal, Problem, TypedName
from symplan.planners import get_planner
from symplan.planners.base import Planner
from symplan.task import GoalGroup, Task
from symplan.world.belief import DEFAULT_ABNORMAL_WEIGHT, Belief, furniture_configurations
from symplan.world.goals import Goal
from symplan.world.observation import Observation
from symplan.world.placement import fits_in
from symplan.world.simulator import VISIBLE_ARGS, HouseholdWorld, InfeasibleAction, parse_action
from symplan.world.state import HANDS, Fact, WorldState

MAX_STEPS = 70
CUT_CACHE = 512  # universe cuts kept per layout (replans often revisit an object set)
WORLD_MODELS = ("likely", "sample")


class ExpertError(SymplanError):
    """The expert could not plan for a task it should be able to solve (a bug, not bad input)."""

    exit_code = ExitCode.INTERNAL_ERROR


@dataclass(frozen=True)
class ExpertConfig:
    """How the expert plans and acts.

    ``planner`` runs first on every problem with at most ``max_expansions`` expansions (a bound
    in work, not time, so that the data never depends on how loaded the machine is); when it
    gives up, ``fallback`` (if any) plans the same task. ``time_limit`` is only a safety net.
    """

    planner: str = "regression"
    planner_options: tuple[tuple[str, object], ...] = ()
    max_expansions: int | None = 1000
    fallback: str | None = "gbfs"
    max_steps: int = MAX_STEPS
    units_per_plan: int | None = 2
    world_model: str = "likely"  # plan in the most likely world, or in one sampled from it
    abnormal_weight: float = DEFAULT_ABNORMAL_WEIGHT
    time_limit: float = 10.0  # seconds per planner call

    def __post_init__(self) -> None:
        if self.world_model not in WORLD_MODELS:
            raise ValueError(f"world_model must be one of {WORLD_MODELS}, got {self.world_model!r}")
        if self.units_per_plan is not None and self.units_per_plan < 1:
            raise ValueError("units_per_plan must be >= 1 or None")

    def make_planner(self) -> Planner:
        options = dict(self.planner_options)
        if self.max_expansions is not None:
            options.setdefault("max_expansions", self.max_expansions)
        return get_planner(self.planner, **options)

    def make_fallback(self) -> Planner | None:
        return get_planner(self.fallback) if self.fallback else None

    def context(self, world: HouseholdWorld, classes: Iterable[str] | None = None
                ) -> PlanningContext:
        """A planning context for one layout (keep it: it grounds the layout once). ``classes``:
        the item classes goals will name (default: every item class)."""
        return PlanningContext(world, self.make_planner(), self.time_limit, self.make_fallback(),
                               classes)


def short_action(action: str | Sequence[str]) -> str:
    """The VirtualHome-style form an agent names: ``(putin plate_1 dishwasher_1 right)`` ->
    ``(putin plate_1 dishwasher_1)``."""
    act = parse_action(action)
    n = VISIBLE_ARGS.get(act[0], len(act) - 1)
    return "(" + " ".join(act[: n + 1]) + ")"


# --------------------------------------------------------------------------- goals in world terms
@dataclass(frozen=True)
class Placement:
    """An INSIDE/ON goal predicate resolved to the scene: ``count`` items of ``cls`` ``relation``
    ``target``."""

    relation: str  # "inside" or "on"
    cls: str
    target: str
    count: int


@dataclass(frozen=True)
class GoalSpec:
    placements: tuple[Placement, ...]
    states: tuple[Fact, ...]  # ("closed", x) and ("switched-on", x)

    @classmethod
    def of(cls, world: HouseholdWorld, goal: Goal) -> GoalSpec:
        placements, states = [], []
        for item in world.goal_items(goal):
            if isinstance(item, CountGoal):
                atom = item.body[0].atom
                placements.append(Placement(atom.predicate, item.variable.type, atom.args[1],
                                            item.count))
            else:
                states.append((item.atom.predicate, *item.atom.args))
        return cls(tuple(placements), tuple(states))

    def satisfying(self, state: WorldState, classes: dict[str, str]) -> list[list[str]]:
        """Per placement, the items that satisfy it in ``state`` (sorted)."""
        if not self.placements:
            return []
        # One pass over the items' places (the state's index), not one over all facts per
        # placement: this runs for every plan check and every chunk choice.
        wanted = {(p.relation, p.target, p.cls): [] for p in self.placements}
        for item, rel, holder in state.placed():
            found = wanted.get((rel, holder, classes.get(item)))
            if found is not None:
                found.append(item)
        return [sorted(wanted[(p.relation, p.target, p.cls)]) for p in self.placements]

    def holds(self, state: WorldState, classes: dict[str, str]) -> bool:
        sat = self.satisfying(state, classes)
        return all(len(s) >= p.count for s, p in zip(sat, self.placements, strict=True)) and \
            all(f in state.facts for f in self.states)


def goal_items_of(spec: GoalSpec) -> tuple[GoalItem, ...]:
    items: list[GoalItem] = []
    for p in spec.placements:
        items.append(CountGoal(p.count, TypedName("?x", p.cls),
                               (Literal(Atom(p.relation, ("?x", p.target))),)))
    items.extend(Literal(Atom(f[0], f[1:])) for f in spec.states)
    return tuple(items)


# --------------------------------------------------------------------------- planning
class Universe:
    """The layout grounded once, with a universe of item ids, and cut down to each problem.

    Grounding costs far more than searching the small problems the expert poses (tens of
    milliseconds against one or two), and it would be repeated for every replan. Instead the
    layout is grounded once, with every room, every piece of furniture and items ``cls_1 ..
    cls_n`` of the classes asked for, without relevance pruning; a problem over a subset of those
    objects is then the operators whose arguments all lie in the subset, its facts renumbered,
    its goal groups built from fact names, and the universe's mutexes (pairs and groups)
    restricted to it.
    That is the task grounding the problem would give (every operator over these objects is
    relaxed-reachable from any household state), at a fraction of the cost.
    """

    def __init__(self, world: HouseholdWorld, items: Sequence[tuple[str, str]]) -> None:
        self.world = world
        self.items = dict(items)
        scene = world.scene
        start = world.initial_state(0, n_items=0)
        facts: set[Fact] = set(start.facts)
        holders = scene.holders()
        for item, cls in self.items.items():
            holder = next((h for h in holders if fits_in(scene.catalogue[cls], h)), holders[0])
            facts.add(("in", item, holder.id))
            facts.add(("inside" if holder.cls.container else "on", item, holder.id))
        objects = [TypedName(r.id, "room") for r in scene.rooms]
        objects += [TypedName(f.id, f.cls.name) for f in scene.furniture]
        objects += [TypedName(i, c) for i, c in sorted(self.items.items())]
        init = tuple(sorted(Atom(f[0], f[1:]) for f in (*world.statics, *facts)))
        self.task = ground(Problem(f"universe-s{scene.index}", world.domain, tuple(objects),
                                   init, ()), relevance=False)
        self.index = self.task.fact_index()
        # Each fact's mutex partners of a higher index: the grounder's pairs include ones no
        # mutex group holds (those it derives from implications, e.g. "(in x a)" with
        # "(inside x b)"), so a cut takes its pairs from here, not from the groups alone.
        self.partners: dict[int, list[int]] = {}
        for a, b in self.task.mutexes:
            self.partners.setdefault(a, []).append(b)
        # The mutex groups each fact is in: a cut visits only the groups of its own facts.
        self.groups_of: dict[int, list[int]] = {}
        for g, group in enumerate(self.task.mutex_groups):
            for f in group:
                self.groups_of.setdefault(f, []).append(g)
        self.constant = {str(a) for a in init}  # may be folded away when nothing changes them
        self.static = world.static_predicates
        # Operators by an item they move, or (those that move none) by a place they name:
        # a problem's operators are found from its few items and places, not from all.
        self.op_args: list[frozenset[str]] = []
        self.ops_of: dict[str, list[int]] = {}
        for k, op in enumerate(self.task.operators):
            args = frozenset(op.name[1:-1].split()[1:]) - set(HANDS)
            self.op_args.append(args)
            moved = [a for a in args if a in self.items]
            for a in moved or args:
                self.ops_of.setdefault(a, []).append(k)

    def covers(self, items: Iterable[str]) -> bool:
        return all(i in self.items for i in items)

    def cut(self, objects: frozenset[str], spec: GoalSpec, items: Sequence[str]) -> Cut | None:
        """The task over ``objects`` with the goal ``spec`` (its initial state still empty);
        None if the goal names a fact the universe lacks."""
        ops = self.task.operators
        op_args = self.op_args
        chosen = sorted({k for o in objects for k in self.ops_of.get(o, ())
                         if op_args[k] <= objects})
        goal_old: list[int] = []
        for f in spec.states:
            i = self.index.get("(" + " ".join(f) + ")")
            if i is None:
                return None
            goal_old.append(i)
        group_parts = []
        for p in spec.placements:
            opts = [(item, self.index.get(f"({p.relation} {item} {p.target})"))
                    for item in items if self.items.get(item) == p.cls]
            group_parts.append((p, [(item, i) for item, i in opts if i is not None]))
        used = set(goal_old)
        for k in chosen:
            op = ops[k]
            used.update(op.pre, op.neg_pre, op.add, op.delete)
        for _, opts in group_parts:
            used.update(i for _, i in opts)
        order = sorted(used)
        new = {old: n for n, old in enumerate(order)}
        names = self.task.facts
        operators = tuple([ops[k].renumbered(new) for k in chosen])
        groups = tuple(
            GoalGroup(p.count, tuple((new[i],) for _, i in opts), tuple(item for item, _ in opts),
                      f"(at-least {p.count} (?x - {p.cls}) ({p.relation} ?x {p.target}))")
            for p, opts in group_parts)
        mutex_groups = []
        all_groups = self.task.mutex_groups
        groups_of = self.groups_of
        for g in sorted({g for f in order for g in groups_of.get(f, ())}):
            part = tuple([new[f] for f in all_groups[g] if f in new])
            if len(part) > 1:
                mutex_groups.append(part)
        partners = self.partners
        pairs = frozenset([(new[a], new[b]) for a in order for b in partners.get(a, ())
                           if b in new]
                          + [(a, b) if a < b else (b, a) for g in mutex_groups
                             for x, a in enumerate(g) for b in g[x + 1:]])
        fact_names = tuple(names[f] for f in order)
        task = Task(f"household-s{self.world.scene.index}", fact_names, 0,
                    tuple(sorted(new[i] for i in goal_old)), operators, (), groups, pairs,
                    tuple(mutex_groups))
        return Cut(task, {name: n for n, name in enumerate(fact_names)})

    def known_fact(self, text: str) -> bool:
        """Whether a fact the cut does not hold is one the universe knows (so irrelevant to the
        cut's operators) or holds in every state (folded away by grounding)."""
        return text in self.index or text in self.constant


@dataclass(frozen=True)
class Cut:
    """A universe task restricted to some objects and a goal; ``with_init`` completes it."""

    task: Task
    index: dict[str, int]

    def with_init(self, facts: Iterable[Fact], universe: Universe) -> Task | None:
        init = 0
        for fact in facts:
            text = "(" + " ".join(fact) + ")"
            i = self.index.get(text)
            if i is None:
                if universe.known_fact(text):
                    continue
                return None
            init |= 1 << i
        return replace(self.task, init=init)


class PlanningContext:
    """Builds small problems over one world and plans them.

    Grounded tasks come from a ``Universe`` of the layout (grounded on first use and regrown
    when an item id outside it appears), so replanning never grounds from scratch; a problem the
    universe cannot express is grounded directly.
    """

    def __init__(self, world: HouseholdWorld, planner: Planner, time_limit: float | None,
                 fallback: Planner | None = None, classes: Iterable[str] | None = None) -> None:
        self.world = world
        catalogue = world.scene.catalogue
        self.classes = set(classes) if classes is not None else \
            {c.name for c in catalogue.items()}
        self.planner = planner
        self.fallback = fallback
        self.time_limit = time_limit
        self.universe: Universe | None = None
        self._static_by_object: dict[str, list[Fact]] = {}
        for fact in world.statics:
            self._static_by_object.setdefault(fact[1], []).append(fact)
        self.configurations = furniture_configurations(world)
        self.priors: dict = {}  # the belief's placement rules by class, shared by episodes
        self._cuts: OrderedDict[tuple, Cut] = OrderedDict()
        self.calls = 0
        self.fallbacks = 0  # calls the first planner gave up on
        self.groundings = 0

    def problem(self, state: WorldState, items: Iterable[str], places: Iterable[str],
                spec: GoalSpec) -> Problem:
        """The problem over ``items`` and ``places`` (rooms and furniture) only."""
        scene = self.world.scene
        classes = state.item_class()
        item_ids = sorted(set(items))
        place_ids = set(places)
        keep = set(item_ids) | place_ids | set(HANDS)
        objects = [TypedName(p, "room") for p in sorted(place_ids) if scene.is_room(p)]
        objects += [TypedName(p, scene.piece(p).cls.name) for p in sorted(place_ids)
                    if not scene.is_room(p)]
        objects += [TypedName(i, classes[i]) for i in item_ids]
        facts = [f for f in state.facts if all(a in keep for a in f[1:])]
        for p in sorted(place_ids):
            facts.extend(f for f in self._static_by_object.get(p, ())
                         if all(a in keep for a in f[1:]))
        init = tuple(sorted(Atom(f[0], f[1:]) for f in set(facts)))
        return Problem(f"household-s{scene.index}", self.world.domain, tuple(objects), init,
                       goal_items_of(spec))

    def _universe_for(self, items: Sequence[str], classes: dict[str, str]) -> Universe:
        if self.universe is None or not self.universe.covers(items):
            # The goal classes at their catalogue's largest count, so that one grounding
            # serves all episodes of the layout; other classes or larger ids (tasks with an
            # object count) regrow it.
            wanted = dict(self.universe.items) if self.universe is not None else {}
            catalogue = self.world.scene.catalogue
            tops = {c: catalogue[c].count[1] for c in self.classes}
            for item in items:
                cls = classes[item]
                self.classes.add(cls)
                tops[cls] = max(tops.get(cls, 0), catalogue[cls].count[1], _id_number(item))
            for cls, top in tops.items():
                for k in range(1, top + 1):
                    wanted.setdefault(f"{cls}_{k}", cls)
            self.groundings += 1
            self.universe = Universe(self.world, sorted(wanted.items()))
            self._cuts.clear()
        return self.universe

    def task(self, state: WorldState, items: Sequence[str], places: Iterable[str],
             spec: GoalSpec) -> Task:
        """The grounded task from ``state`` to ``spec`` over ``items`` and ``places``."""
        classes = state.item_class()
        universe = self._universe_for(items, classes)
        objects = frozenset(items) | frozenset(places)
        key = (objects, spec)
        cut = self._cuts.get(key)
        if cut is None:
            cut = universe.cut(objects, spec, sorted(items))
            if cut is not None:
                self._cuts[key] = cut
                if len(self._cuts) > CUT_CACHE:
                    self._cuts.popitem(last=False)
        else:
            self._cuts.move_to_end(key)
        keep = objects | set(HANDS)
        facts = (f for f in state.facts if all(a in keep for a in f[1:]))
        task = cut.with_init(facts, universe) if cut is not None else None
        if task is None:
            self.groundings += 1
            task = ground(self.problem(state, items, places, spec))
        return task

    def plan(self, state: WorldState, items: Sequence[str], places: Iterable[str],
             spec: GoalSpec) -> list[str] | None:
        """A plan from ``state`` to ``spec`` over ``items`` and ``places`` (operator names),
        None if the planner (and the fallback) found none."""
        self.calls += 1
        task = self.task(state, items, places, spec)
        result = self.planner.solve(task, time_limit=self.time_limit)
        if not result.solved and self.fallback is not None:
            self.fallbacks += 1
            result = self.fallback.solve(task, time_limit=self.time_limit)
        return list(result.plan) if result.solved else None


def _id_number(item: str) -> int:
    tail = item.rsplit("_", 1)[-1]
    return int(tail) if tail.isdigit() else 0


def simulate(world: HouseholdWorld, state: WorldState, plan: Sequence[str]) -> WorldState | None:
    """The state after ``plan``, or None if one of its actions fails."""
    try:
        for action in plan:
            state = world.apply(state, action)
    except InfeasibleAction:
        return None
    return state


# --------------------------------------------------------------------------- choosing what next
@dataclass
class Chunk:
    """The next sub-goal the expert plans for, with the objects its problem holds."""

    spec: GoalSpec
    items: tuple[str, ...]
    places: tuple[str, ...]
    final: bool  # no placement deficit is left after it


def choose_chunk(world: HouseholdWorld, state: WorldState, spec: GoalSpec,
                 units: int | None, uncertain: set[str] = frozenset(),
                 unseen_sources: Callable[[str], set[str]] | None = None) -> Chunk | None:
    """The next few goal units to plan for in ``state`` (None: the goal holds).

    ``uncertain`` names items whose place is a guess (costlier to fetch); ``unseen_sources(cls)``
    the holders an unseen item of the class may still be in. Items already satisfying a
    placement of a chosen class stay in the problem with the count that keeps them.
    """
    classes = state.item_class()
    sat = spec.satisfying(state, classes)
    locked: set[str] = set()
    counts = []
    for s, p in zip(sat, spec.placements, strict=True):
        locked.update(s[: p.count])
        counts.append(min(len(s), p.count))
    deficits = [p.count - c for p, c in zip(spec.placements, counts, strict=True)]
    held = {i: h for h, i in state.held().items()}
    agent = state.agent_place()
    room_of = _room_lookup(world)
    here = room_of(agent)
    closed = {f[1] for f in state.facts if f[0] == "closed"}

    def walk_cost(place: str) -> float:
        if place == agent:
            return 0.0
        return 1.0 if room_of(place) == here else 2.0

    def fetch_cost(item: str) -> float:
        if item in held:
            return 0.0
        holder = state.holder_of(item) or agent
        c = walk_cost(holder) + (1.0 if holder in closed else 0.0) + 1.0
        return c + (2.0 if item in uncertain else 0.0)

    budget = sum(deficits) if units is None else units
    chosen: list[tuple[int, str]] = []
    used: set[str] = set()
    remaining = list(deficits)
    # Held items that some placement can use go first: they already fill a hand.
    for item in sorted(held):
        for k, p in enumerate(spec.placements):
            if remaining[k] > 0 and classes[item] == p.cls and item not in locked:
                chosen.append((k, item))
                used.add(item)
                remaining[k] -= 1
                break
    while len(chosen) < budget and any(r > 0 for r in remaining):
        sources = {state.holder_of(i) for _, i in chosen}
        targets = {spec.placements[k].target for k, _ in chosen}
        best: tuple[float, int, str] | None = None
        for k, p in enumerate(spec.placements):
            if remaining[k] <= 0:
                continue
            deliver = walk_cost(p.target) + (1.0 if p.target in closed else 0.0)
            if p.target in targets:
                deliver = 0.0
            for item, cls in state.items:
                if cls != p.cls or item in locked or item in used:
                    continue
                c = fetch_cost(item) + deliver
                if state.holder_of(item) in sources:
                    c -= 1.0
                if best is None or (c, k, item) < best:
                    best = (c, k, item)
        if best is None:
            break  # no free item left for the remaining deficits
        _, k, item = best
        chosen.append((k, item))
        used.add(item)
        remaining[k] -= 1

    extra = [0] * len(spec.placements)
    for k, _ in chosen:
        extra[k] += 1
    chosen_classes = {spec.placements[k].cls for k, _ in chosen}
    final = not any(r > 0 for r in remaining)
    placements = []
    items = {i for _, i in chosen} | set(held)
    for k, p in enumerate(spec.placements):
        if p.cls in chosen_classes and counts[k] + extra[k] > 0:
            placements.append(replace(p, count=counts[k] + extra[k]))
            items.update(sat[k][: p.count])
    # A state goal (CLOSE, TURNON) joins the last chunk, or a chunk that delivers into its
    # furniture when nothing later needs that furniture open: no remaining placement targets
    # it and no item still to fetch is expected in it. Joining earlier makes the planner walk
    # back to it now and reopen it later.
    needed_classes = {p.cls for k, p in enumerate(spec.placements) if remaining[k] > 0}
    open_needed = {p.target for k, p in enumerate(spec.placements) if remaining[k] > 0}
    open_needed.update(state.holder_of(i) for i, c in state.items
                       if c in needed_classes and i not in used and i not in locked)
    if unseen_sources is not None:
        for cls in needed_classes | {classes[i] for _, i in chosen if i in uncertain}:
            if any(c == cls and i in uncertain for i, c in state.items):
                open_needed.update(unseen_sources(cls))
    targets_now = {spec.placements[k].target for k, _ in chosen}
    states = tuple(f for f in spec.states
                   if f[1] not in open_needed and (final or f[1] in targets_now))
    if not placements and all(f in state.facts for f in states) and final:
        return None
    places = {p.target for p in placements} | {f[1] for f in states} | {agent}
    places.update(h for i in items if (h := state.holder_of(i)) is not None)
    places.update({room_of(p) for p in places})
    return Chunk(GoalSpec(tuple(placements), states), tuple(sorted(items)),
                 tuple(sorted(places)), final)


def _room_lookup(world: HouseholdWorld) -> Callable[[str], str]:
    scene = world.scene
    rooms = {f.id: f.room for f in scene.furniture}
    return lambda place: rooms.get(place, place)


# --------------------------------------------------------------------------- the oracle
@dataclass
class OraclePlan:
    plan: list[str]
    solved: bool
    planner_calls: int


def oracle_plan(world: HouseholdWorld, state: WorldState, goal: Goal,
                config: ExpertConfig = ExpertConfig(), context: PlanningContext | None = None
                ) -> OraclePlan:
    """The full-observability plan from ``state`` to ``goal``, planned the way the expert plans
    (``units_per_plan`` goal units per planner call) but with every item's place known."""
    context = context or config.context(world)
    spec = GoalSpec.of(world, goal)
    plan: list[str] = []
    calls = 0
    classes = state.item_class()
    for _ in range(sum(p.count for p in spec.placements) + 2):
        chunk = choose_chunk(world, state, spec, config.units_per_plan)
        if chunk is None:
            break
        calls += 1
        part = context.plan(state, chunk.items, chunk.places, chunk.spec)
        after = simulate(world, state, part) if part is not None else None
        if after is None or not chunk.spec.holds(after, classes):
            return OraclePlan(plan, False, calls)
        plan.extend(part)
        state = after
    return OraclePlan(plan, spec.holds(state, classes), calls)


# --------------------------------------------------------------------------- the expert
class Expert:
    """A policy for one episode: ``act(observation)`` -> the next action.

    The expert knows the layout, the goal and the episode's inventory (item ids and classes),
    never where unseen items are. Actions come back in the full PDDL form; ``short_action`` gives
    what an agent would name. With ``world_model="sample"`` it plans in a world drawn with
    ``rng`` and keeps that guess for each unseen item until an observation rules it out.
    """

    def __init__(self, world: HouseholdWorld, goal: Goal, items: Sequence[tuple[str, str]],
                 config: ExpertConfig = ExpertConfig(), context: PlanningContext | None = None,
                 rng: np.random.Generator | None = None) -> None:
        self.world = world
        self.config = config
        self.spec = GoalSpec.of(world, goal)
        self.items = tuple(items)
        self.context = context or config.context(world)
        self.belief = Belief(world, self.items, config.abnormal_weight,
                             self.context.configurations, self.context.priors)
        self.rng = rng or np.random.default_rng(0)
        self._guess: dict[str, str] = {}  # sampled world: unseen item -> the holder guessed
        self.plan: list[str] = []
        self.chunk: Chunk | None = None
        self.replans = 0
        self.failed = False

    def _planning_state(self, items: Iterable[str] | None = None) -> WorldState:
        """The world to plan in: the most likely one, or the sampled guess (items whose guessed
        holder has been ruled out are guessed again)."""
        if self.config.world_model == "likely":
            return self.belief.most_likely_state(items)

        def guess(item: str) -> str:
            holder = self._guess.get(item)
            if holder is None or self.belief.distribution(item).get(holder, 0.0) <= 0.0:
                holder = self._guess[item] = self.belief.sample_holder(item, self.rng)
            return holder

        return self.belief.state(items, guess)

    def act(self, obs: Observation, last_valid: bool = True) -> str | None:
        """The next action after seeing ``obs``; None when the goal is believed reached (or no
        plan exists)."""
        change = self.belief.update(obs)
        if not last_valid:
            self.plan = []
        elif self.plan and self.chunk is not None and change.affects(
                self.chunk.items, self.chunk.places, set(self.belief.unseen())) \
                and not self._plan_still_works():
            self.plan = []
        while not self.plan:
            if not self._new_plan():
                return None
        return self.plan.pop(0)

    def _plan_still_works(self) -> bool:
        chunk = self.chunk
        if chunk is None:
            return False
        state = self._planning_state(chunk.items)
        after = simulate(self.world, state, self.plan)
        return after is not None and chunk.spec.holds(after, self.belief.item_class)

    def _new_plan(self) -> bool:
        state = self._planning_state()
        chunk = choose_chunk(self.world, state, self.spec, self.config.units_per_plan,
                             set(self.belief.unseen()), self.belief.possible_holders)
        if chunk is None:
            self.chunk = None
            return False
        local = self._planning_state(chunk.items)
        self.replans += 1
        plan = self.context.plan(local, chunk.items, chunk.places, chunk.spec)
        if not plan:
            # None: the planner found nothing; []: nothing left that the belief can achieve
            # (a deficit with no item of its class left to fetch). Either way the expert stops.
            self.failed = plan is None
            self.chunk = None
            return False
        after = simulate(self.world, local, plan)
        if after is None or not chunk.spec.holds(after, self.belief.item_class):
            raise ExpertError(f"the planner returned a plan that does not reach "
                              f"{chunk.spec} in the simulator: {plan}")
        self.chunk = chunk
        self.plan = plan
        return True
