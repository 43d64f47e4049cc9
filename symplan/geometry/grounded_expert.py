"""Planning around what the geometry refused: replanning after geometric failures.

A symbolic plan assumes that any item fits anywhere and that every piece of furniture can be
reached. The scene disagrees now and then: a shelf is full (``no_space``), a grasp or a stance
cannot be found (``unreachable``, ``grasp``, ``place``), a door would hit something
(``blocked``). The executor says so and moves nothing (``GroundedExecutor.step``), and the
symbolic side has to plan again *knowing* it, or it would propose the same action again.

``GeometricConstraints`` is that knowledge for one episode. A failure of a sampling stage
(IK, grasps, stances, motions) is first retried once, since the executor's generator has moved
on and the next samples differ (another approach); a repeated failure, or a full holder, turns
into an *exclusion*: ground operators the planner may no longer use.

- A placement that found no space excludes putting that item there, with either hand or verb
  (``(putin milk_1 fridge_1 ...)``), and so for every item of its class (same shape), for as
  long as the holder keeps everything it held then: taking something out may make room.
  One that found no motion (out of reach) is first excluded for that hand only, and, if the
  other hand holds something, only while it does:
  the planner then puts the other hand's item down first, or uses the other hand; a second
  round of failures excludes the placement for either hand.
- A grab excludes that grab with that hand (with both hands free, the other hand's softly:
  another item is tried first), for as long as the holder keeps its contents: taking another
  item out may open the way (a second round of failures makes it permanent; once three items
  of a holder failed, nothing more is grabbed from it).
- A walk that failed because the item in hand cannot be carried (``carry``) excludes every walk
  from there while the item is held: it has to be put down and grasped anew.
- Other walk failures hold while the doors open then stay open: loaded, every walk to that
  piece while the load is held; empty-handed, the route, then the piece once walks to it
  failed from ``WALK_ORIGINS`` places; walks from one place that failed to as many others
  exclude every walk from there (the robot cannot leave as it is).
- Anything else excludes the exact action (that door).

After the first exclusion, replans close what they leave open (``close_behind``): an open
door is what most often stops the robot from coming back to a piece.

Planning around exclusions (``plan_around``) removes the excluded operators from the grounded
task, so the planner finds another item, hand, destination or route: chunk by chunk as the
oracle plans, then for the whole goal, then without the soft exclusions. When nothing is left
(the goal's own target is full), it plans to clear the holder: take out an item the goal does
not need there (one in the way of a failed grab first), after which the placement is allowed
again.

Two users: ``solve_grounded`` carries out a full-observability plan (``symplan solve ...
--ground``), and ``GroundedExpert`` wraps the belief-replanning ``Expert`` (world/expert.py)
without changing it: its planning context filters the excluded operators, and when the chunked
expert finds nothing around them it plans for the whole goal in the belief's most likely world.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from symplan.grounding import ground
from symplan.pddl.model import Atom, Literal
from symplan.planners import get_planner
from symplan.task import Task
from symplan.world.expert import Expert, ExpertConfig, PlanningContext, oracle_plan, simulate
from symplan.world.goals import Goal
from symplan.world.observation import Observation
from symplan.world.simulator import HouseholdWorld, InfeasibleAction, parse_action
from symplan.world.state import WorldState

# Failure kinds of a sampling stage: worth one more try with fresh samples.
RETRY_KINDS = frozenset({"unreachable", "grasp", "place", "blocked", "motion", "robot_in_way",
                         "carry"})
# Failure kinds that are a statement about the scene: excluded at once.
EXCLUDE_KINDS = frozenset({"no_space", "hands"})
PLACING = ("putin", "putback")
MAX_CLEAR_CANDIDATES = 4  # items tried, in id order, when clearing a full holder
PERMANENT_AFTER = 2  # rounds of tries after which a failed grab stays excluded
GIVE_UP_HOLDER = 3  # distinct items whose grabs failed before a holder is given up
WALK_ORIGINS = 2  # places from which empty-handed walks to a piece failed before it is given up


@dataclass(frozen=True)
class Exclusion:
    """Ground operators the planner may not use: those starting with ``pattern``.

    ``holder``/``contents`` (placements only): the exclusion holds while ``holder`` still holds
    every item of ``contents``, the items it held when the placement failed.
    """

    pattern: tuple[str, ...]  # "*" matches any argument
    kind: str
    reason: str
    holder: str | None = None
    contents: frozenset[str] = frozenset()
    holding: frozenset[str] = frozenset()  # active only while all of these are in hand
    doors: frozenset[str] = frozenset()  # active only while all of these pieces stay open
    soft: bool = False  # a preference: dropped when no plan avoids it (``plan_around``)

    def matches(self, act: Sequence[str]) -> bool:
        if len(act) < len(self.pattern):
            return False
        return all(p == "*" or p == a for p, a in zip(self.pattern, act, strict=False))

    def active(self, state: WorldState | None) -> bool:
        if state is None:
            return True
        if self.holding and not self.holding <= set(state.held().values()):
            return False
        if self.doors and any(("closed", d) in state.facts for d in self.doors):
            return False
        if self.holder is None:
            return True
        held = set(state.held().values())
        # An item the state does not hold at all (a planning state cut down to a few items)
        # counts as still there; one in hand or elsewhere has been taken out.
        return all(state.holder_of(i) in (self.holder, None) and i not in held
                   for i in self.contents)

    def __str__(self) -> str:
        text = "(" + " ".join(self.pattern) + " ...)"
        if self.holding:
            text += f" while holding {', '.join(sorted(self.holding))}"
        if self.doors:
            text += f" while {', '.join(sorted(self.doors))} open"
        return text + (" unless nothing else works" if self.soft else "")


@dataclass
class GeometricConstraints:
    """What the geometry refused in one episode, and what the planner must therefore avoid."""

    retries: int = 1  # extra tries of a failed sampling stage before it is excluded
    # After the first exclusion, replans close every open piece before walking away from it
    # (``close_behind``): an open door is what most often keeps the robot from coming back.
    close_behind: bool = True
    # With both hands free, a failed grab leaves the other hand only as a last resort.
    other_hand_last: bool = True
    # Pieces with a door or lid (``openables(world)``); None: any open (accessible) piece.
    openable: frozenset[str] | None = None
    closing: bool = False  # close_behind is in force (an exclusion was made)
    exclusions: list[Exclusion] = field(default_factory=list)
    failures: list[tuple[str, str, str]] = field(default_factory=list)  # (action, kind, reason)
    attempts: Counter = field(default_factory=Counter)
    # Item -> the items in its way where a grab of it failed (as the scene said): cleared first.
    blockers: dict[str, list[str]] = field(default_factory=dict)

    def record(self, action: str, kind: str, reason: str, state: WorldState) -> str:
        """Take in a geometric failure of ``action`` (full PDDL form) in ``state``; returns the
        decision: ``"retry"`` (try the same action again) or ``"exclude"`` (replan without it).
        """
        self.failures.append((action, kind, reason))
        self.attempts[action] += 1
        if kind not in EXCLUDE_KINDS and self.attempts[action] <= self.retries:
            return "retry"
        self.closing = self.close_behind
        act = parse_action(action)
        verb = act[0]
        # Open doors may be what a walk ran into: its exclusion lasts while they stay open.
        doors = frozenset(f[1] for f in state.facts if f[0] == "accessible"
                          and (self.openable is None or f[1] in self.openable))
        if verb in PLACING:
            item, holder, hand = act[1], act[2], act[3]
            contents = frozenset(state.contents(holder))
            if kind == "no_space":
                # No room for it there, whichever hand or verb puts it: nor for any item of
                # its class (they share its shape), or the plan would fetch one after another.
                cls = state.item_class().get(item)
                alike = [i for i, c in state.items if c == cls] or [item]
                for other in sorted(alike, key=lambda i: i != item):
                    for v in PLACING:
                        self._add(Exclusion((v, other, holder), kind, reason, holder,
                                            contents))
            elif kind in EXCLUDE_KINDS or self._placement_rounds(item, holder) >= \
                    PERMANENT_AFTER:
                # No hand got it there twice: whichever hand or verb puts it.
                for v in PLACING:
                    self._add(Exclusion((v, item, holder), kind, reason, holder, contents))
            else:
                # Out of reach for this hand as the hands are loaded now: the other hand's
                # load in the way, or this hand's side. With the other hand emptied first
                # (``plan_around`` does that), or from the other hand, it may reach.
                other = frozenset(i for h, i in state.held().items() if h != hand)
                loads = frozenset(state.held().values()) if other else frozenset()
                for v in PLACING:
                    self._add(Exclusion((v, item, holder, hand), kind, reason, holder,
                                        contents, holding=loads))
        elif verb == "walk" and kind == "carry" and state.held():
            # What is in hand cannot be carried as it is held: no walk from here will do until
            # it is put down (and grasped anew), whatever the destination.
            self._add(Exclusion(("walk", "*", act[2]), kind, reason,
                                holding=frozenset(state.held().values())))
        elif verb == "walk" and len(self._walks_from(act[2])) >= WALK_ORIGINS:
            # Refused to several places from here: the robot cannot leave where it stands
            # (an open door beside it, or its load). Every walk from here, while the doors
            # stay open and (if it holds something) while it holds this: closing, or putting
            # something down here, is then the way out.
            self._add(Exclusion(("walk", "*", act[2]), kind,
                                f"{reason} (to {len(self._walks_from(act[2]))} places)",
                                holding=frozenset(state.held().values()), doors=doors))
        elif verb == "walk" and state.held():
            # No stance in front of the destination (or no drive into one) for the robot as it
            # is loaded: what it carries widens its footprint, and coming from elsewhere
            # changes nothing. Every walk there is excluded while it holds this, so the plan
            # puts something down first (``plan_around``), or goes there with other loads.
            self._add(Exclusion(("walk", act[1]), kind, reason,
                                holding=frozenset(state.held().values()), doors=doors))
        elif verb == "walk" and len(self._walks_to(act[1])) >= WALK_ORIGINS:
            # Empty-handed, and refused from several places: the destination itself (while
            # the doors stay as they are).
            self._add(Exclusion(("walk", act[1]), kind,
                                f"{reason} (from {len(self._walks_to(act[1]))} places)",
                                doors=doors))
        elif verb == "walk" and self.attempts[action] < PERMANENT_AFTER * (self.retries + 1):
            # This route, while the doors that are open stay open: closing one may clear it.
            self._add(Exclusion(act, kind, reason, doors=doors))
        elif verb == "grab":
            # This grab, with this hand. With both hands free the other hand is only a last
            # resort (a soft exclusion: another item first): the robot takes a stance for the
            # hand it uses, so the other hand rarely fares better (on the benchmark tasks, 7 of
            # 7 items that failed with one hand failed with the other). As for a placement,
            # taking something else out of the holder may open the way, until it has failed
            # ``PERMANENT_AFTER`` rounds.
            item, holder, hand = act[1], act[2], act[3]
            contents = frozenset(state.contents(holder))
            if self.attempts[action] >= PERMANENT_AFTER * (self.retries + 1):
                # (rounds of this hand: the other hand's first round is no second round)
                self._add(Exclusion(act, kind, reason))
            else:
                self._add(Exclusion(act, kind, reason, holder, contents))
            other = "left" if hand == "right" else "right"
            if self.other_hand_last and not any(h != hand for h in state.held()) and self.allows(
                    (verb, item, holder, other), state):
                self._add(Exclusion((verb, item, holder, other), kind,
                                    f"{reason} (with the {hand} hand)", holder, contents,
                                    soft=True))
            failed_items = {e.pattern[1] for e in self.exclusions
                            if e.pattern[0] == "grab" and e.pattern[2] == holder}
            if len(failed_items) >= GIVE_UP_HOLDER:
                # Nothing in there can be reached: stop trying item after item.
                self._add(Exclusion(("grab", "*", holder), kind,
                                    f"{len(failed_items)} items of {holder} out of reach"))
        elif kind == "hands":
            # No free hand for it: excluded while the hands hold what they hold now
            # (``update`` forgets it once something is put down), so the planner frees one.
            self._add(Exclusion(act, kind, reason, holding=frozenset(state.held().values())))
        else:
            # Exactly this action: a walk from elsewhere, or the same door after the agent
            # came back from another stance, may still work.
            self._add(Exclusion(act, kind, reason))
        return "exclude"

    def _walks_from(self, origin: str) -> set[str]:
        """The places to which a walk from ``origin`` failed (its tries all used)."""
        walks = (parse_action(a) for a, n in self.attempts.items() if n > self.retries)
        return {act[1] for act in walks if act[0] == "walk" and act[2] == origin}

    def _walks_to(self, destination: str) -> set[str]:
        """The places from which a walk to ``destination`` failed (its tries all used)."""
        walks = (parse_action(a) for a, n in self.attempts.items() if n > self.retries)
        return {act[2] for act in walks if act[0] == "walk" and act[1] == destination}

    def _placement_rounds(self, item: str, holder: str) -> int:
        """Rounds of tries (a try and its retries) that placing ``item`` in ``holder`` has
        failed, with either hand or verb."""
        placements = ((parse_action(a), n) for a, n in self.attempts.items())
        tries = sum(n for act, n in placements
                    if act[0] in PLACING and tuple(act[1:3]) == (item, holder))
        return tries // (self.retries + 1)

    def _add(self, exclusion: Exclusion) -> None:
        self.exclusions = [e for e in self.exclusions if e.pattern != exclusion.pattern]
        self.exclusions.append(exclusion)

    def update(self, state: WorldState) -> None:
        """Forget exclusions about carrying items that are no longer all in hand: once put
        down, an item is grasped anew and may be carried."""
        held = set(state.held().values())
        self.exclusions = [e for e in self.exclusions if e.holding <= held]

    def active(self, state: WorldState | None = None, soft: bool = True) -> list[Exclusion]:
        return [e for e in self.exclusions if e.active(state) and (soft or not e.soft)]

    def allows(self, action: str | Sequence[str], state: WorldState | None = None,
               soft: bool = True) -> bool:
        act = parse_action(action)
        return not any(e.matches(act) for e in self.active(state, soft))

    def filter(self, task: Task, state: WorldState | None = None, soft: bool = True) -> Task:
        """``task`` without the operators an active exclusion names (``soft``: the soft ones
        too)."""
        active = self.active(state, soft)
        if not active:
            return task
        kept = tuple(op for op in task.operators
                     if not any(e.matches(parse_action(op.name)) for e in active))
        return replace(task, operators=kept) if len(kept) != len(task.operators) else task


# ------------------------------------------------------------------------------ planning


@dataclass
class RecoveryPlan:
    """A plan around the exclusions: for the goal, or (``clears``) to take an item out of a
    full holder first."""

    plan: list[str]
    clears: tuple[str, str] | None = None  # (item, holder)
    puts_down: str | None = None  # an item put down first: it cannot be carried as held,
    frees_hand: bool = False  # ... or (True) it loads the hand a placement needs free

    def describe(self) -> str:
        if self.puts_down:
            why = "free a hand" if self.frees_hand else "grasp it anew"
            return f"put {self.puts_down} down to {why} ({len(self.plan)} actions)"
        if self.clears:
            return f"clear {self.clears[1]}: take {self.clears[0]} out ({len(self.plan)} actions)"
        return f"{len(self.plan)} actions"


def plan_around(world: HouseholdWorld, state: WorldState, goal: Goal,
                constraints: GeometricConstraints, planner: str = "regression",
                time_limit: float | None = 30.0, context: PlanningContext | None = None,
                **planner_options) -> RecoveryPlan | None:
    """A plan from ``state`` for ``goal`` that uses no excluded operator; None if none exists.

    Planned as the oracle plans (a few goal units at a time) first, then the pruned problem
    (the goal's classes, holders and targets), then every object (an item may have to go
    somewhere the goal does not name); the same without the soft exclusions if nothing avoids
    them; then, if a full holder (or one whose item could not be grasped) blocks the goal, a
    plan that takes one of its other items out. An item in hand that cannot be carried is
    put down first. Once ``constraints`` are ``closing``, the plan closes what it leaves open
    (``close_behind``). ``context``: the layout's planning context for the chunked plans
    (keep one across the replans of a run: it grounds the layout once).
    """
    recovery = _plan_around(world, state, goal, constraints, planner, time_limit, context,
                            **planner_options)
    if recovery is not None and constraints.closing:
        recovery.plan = close_behind(world, state, recovery.plan, constraints)
    return recovery


def close_behind(world: HouseholdWorld, state: WorldState, plan: Sequence[str],
                 constraints: GeometricConstraints | None = None) -> list[str]:
    """``plan`` with every open piece closed before the agent walks away from it, and opened
    again when the plan later takes something out of it or puts something in.

    Why: on scene 1 a walk back to the kitchen cabinet left open fails from every place (its
    open leaves stand where the robot would) and succeeds once it is closed; a robot in front
    of an open oven may not drive off at all. Closing costs an action and needs no free hand.
    The plan's own ``open``/``close`` of a piece already so are dropped. Actions an active
    exclusion forbids are not added (the piece stays open, or the plan is kept as it was);
    the result is checked step by step, and ``plan`` comes back unchanged if it is not valid.
    """
    def allowed(action: str, at: WorldState) -> bool:
        return world.why_not(at, action) is None and (
            constraints is None or constraints.allows(action, at))

    openable = constraints.openable if constraints is not None else None
    out: list[str] = []
    now = state
    try:
        for action in plan:
            act = parse_action(action)
            verb = act[0]
            if verb in ("open", "close") and (("accessible", act[1]) in now.facts) == (
                    verb == "open"):
                continue  # already so
            if verb == "walk" and ("accessible", act[2]) in now.facts and (
                    openable is None or act[2] in openable):
                close = f"(close {act[2]})"
                if allowed(close, now):
                    out.append(close)
                    now = world.apply(now, close)
            elif verb in ("grab", "putin") and ("closed", act[2]) in now.facts:
                reopen = f"(open {act[2]})"
                if not allowed(reopen, now):
                    return list(plan)
                out.append(reopen)
                now = world.apply(now, reopen)
            out.append(action)
            now = world.apply(now, action)
    except InfeasibleAction:
        return list(plan)
    return out


def _plan_around(world: HouseholdWorld, state: WorldState, goal: Goal,
                 constraints: GeometricConstraints, planner: str = "regression",
                 time_limit: float | None = 30.0, context: PlanningContext | None = None,
                 **planner_options) -> RecoveryPlan | None:
    search = get_planner(planner, **planner_options)

    def solve(task: Task, soft: bool = True) -> list[str] | None:
        result = search.solve(constraints.filter(task, state, soft), time_limit=time_limit)
        return list(result.plan) if result.solved else None

    if world.is_goal(state, goal):
        return RecoveryPlan([])
    constraints.update(state)
    loaded = [e for e in constraints.active(state) if e.holding]
    if loaded:
        # Excluded only as the hands are loaded now: what is in hand cannot be carried away
        # from here as held, or a placement did not reach past the other hand's load. Put an
        # item down first (the one carried, or the other hand's), then plan again.
        exclusion = loaded[0]
        placing = exclusion.pattern[0] in PLACING
        down_first = exclusion.holding - {exclusion.pattern[1]} if placing else \
            exclusion.holding
        full = world.to_problem(state, goal, prune=False)
        held = {i: h for h, i in state.held().items()}
        for item in sorted(down_first):
            down = replace(full, goal=(Literal(Atom("holding", (held[item], item)),
                                               positive=False),))
            plan = solve(ground(down))
            if plan:
                if placing:
                    plan += _then_place(world, state, plan, exclusion)
                return RecoveryPlan(plan, puts_down=item, frees_hand=placing)
        return None
    context = context or ExpertConfig(planner=planner).context(world)
    for soft in (True, False):
        if not soft and not any(e.soft for e in constraints.active(state)):
            break
        # Nothing avoids the preferences (second round): the last resort they held back (the
        # other hand). First planned the way the oracle plans, a few goal units at a time
        # (short plans, found fast), then for the whole goal at once.
        chunked = oracle_plan(world, state, goal,
                              context=ConstrainedContext(context, constraints, soft))
        if chunked.solved:
            return RecoveryPlan(chunked.plan)
        for prune in (True, False):
            plan = solve(ground(world.to_problem(state, goal, prune=prune)), soft)
            if plan is not None:
                return RecoveryPlan(plan)
    full = world.to_problem(state, goal, prune=False)
    needed = _goal_needs(world, state, goal)
    active = constraints.active(state)
    stuck = {e.pattern[1] for e in active if e.pattern[0] == "grab"}
    holders = dict.fromkeys(e.holder for e in active if e.holder)
    for holder in holders:
        # Items in the way of one that could not be grasped first (nearest first), then the
        # rest in id order.
        in_way = [b for i in stuck for b in constraints.blockers.get(i, ())]
        contents = state.contents(holder)
        ordered = [*dict.fromkeys(b for b in in_way if b in contents), *contents]
        candidates = [i for i in dict.fromkeys(ordered)
                      if (i, holder) not in needed and i not in stuck]
        for item in candidates[:MAX_CLEAR_CANDIDATES]:
            clear = replace(full, goal=(Literal(Atom("in", (item, holder)), positive=False),))
            plan = solve(ground(clear))
            if plan:
                return RecoveryPlan(plan, (item, holder))
    return None


def _then_place(world: HouseholdWorld, state: WorldState, plan: list[str],
                exclusion: Exclusion) -> list[str]:
    """The placement that failed with the other hand loaded, to be tried again right after
    ``plan`` has put that load down (if it leaves the agent where the placement is made):
    a later plan for the goal might load that hand again first."""
    after = simulate(world, state, plan)
    if after is None:
        return []
    for verb in PLACING:
        action = "(" + " ".join((verb, *exclusion.pattern[1:])) + ")"
        try:
            if world.why_not(after, action) is None:
                return [action]
        except InfeasibleAction:
            continue
    return []


def _goal_needs(world: HouseholdWorld, state: WorldState, goal: Goal) -> set[tuple[str, str]]:
    """(item, holder) pairs that count for a placement of ``goal`` now: not to be cleared."""
    classes = state.item_class()
    needed = set()
    for p in goal.predicates:
        if p.relation not in ("INSIDE", "ON"):
            continue
        target = world.target_of(p)
        for item in state.contents(target):
            if classes.get(item) == p.args[0]:
                needed.add((item, target))
    return needed


# ------------------------------------------------------------------------------ solve --ground


@dataclass
class GroundedSolve:
    """What ``solve_grounded`` did: every attempt (failures included) and the outcome."""

    steps: list  # GroundedStep per attempt, in order
    executed: list[str]  # actions carried out, in order: the plan that was actually run
    final_state: WorldState
    success: bool
    replans: int
    # "success", "no_plan", "max_replans", "max_actions", "symbolic: ...", "disagreement: ..."
    stop_reason: str
    constraints: GeometricConstraints
    wall_time: float = 0.0

    @property
    def failures(self) -> int:
        return sum(not s.ok for s in self.steps)


def solve_grounded(world: HouseholdWorld, state: WorldState, goal: Goal, plan: Sequence[str],
                   executor, planner: str = "regression", max_replans: int = 10,
                   max_actions: int = 300, retries: int = 1, time_limit: float | None = 30.0,
                   on_step: Callable[[object, str | None], None] | None = None,
                   on_replan: Callable[[RecoveryPlan | None], None] | None = None,
                   **planner_options) -> GroundedSolve:
    """Carry out ``plan`` with ``executor`` (a ``GroundedExecutor`` of ``state``), replanning
    around geometric failures until ``goal`` holds.

    ``on_step(step, decision)`` is called after every attempt (``decision`` is None on success,
    else "retry" or "exclude"); ``on_replan(recovery)`` after every replan (None: no plan).
    """
    t0 = time.perf_counter()
    constraints = GeometricConstraints(retries, openable=openables(world))
    context = ExpertConfig(planner=planner).context(world)  # one grounding for every replan
    todo = list(plan)
    steps, executed = [], []
    replans = 0
    stop = ""
    while True:
        if not todo:
            if world.is_goal(state, goal):
                stop = "success"
                break
            if replans >= max_replans:
                stop = "max_replans"
                break
            replans += 1
            recovery = plan_around(world, state, goal, constraints, planner, time_limit,
                                   context, **planner_options)
            if on_replan is not None:
                on_replan(recovery)
            if recovery is None or not recovery.plan:
                stop = "no_plan"
                break
            todo = list(recovery.plan)  # (the recovery, as reported, stays whole)
        if len(steps) >= max_actions:
            stop = "max_actions"
            break
        action = todo[0]
        # The rest of the plan lets a grab pick a grasp for where the item goes next.
        step, state = executor.step(state, action, upcoming=todo[1:],
                                    retry=constraints.attempts[action] > 0)
        steps.append(step)
        if step.ok:
            executed.append(step.action)
            todo.pop(0)
            constraints.update(state)
            if on_step is not None:
                on_step(step, None)
            if step.disagreements:
                # The scene is not what the symbolic state says: nothing after this, the
                # goal included, could be trusted.
                stop = "disagreement: " + "; ".join(step.disagreements)
                break
            continue
        if step.kind in ("symbolic", "state"):
            # The plan itself is wrong here: a planner or simulator bug, not geometry.
            if on_step is not None:
                on_step(step, None)
            stop = f"{step.kind}: {step.reason}"
            break
        if step.action.startswith("(grab "):
            _note_blockers(constraints, executor, parse_action(step.action))
        decision = constraints.record(step.action, step.kind, step.reason, state)
        if on_step is not None:
            on_step(step, decision)
        if decision == "exclude":
            todo = []  # replan from here, around the exclusion
    return GroundedSolve(steps, executed, state, stop == "success", replans, stop, constraints,
                         time.perf_counter() - t0)


def _note_blockers(constraints: GeometricConstraints, executor, act: Sequence[str]) -> None:
    """Ask the scene which items stand in the way of the one a grab failed to take (an
    executor without a scene, such as a scripted one, tells nothing)."""
    geo = getattr(executor, "geo", None)
    if geo is None:
        return
    from symplan.geometry.primitives import in_the_way

    try:
        constraints.blockers[act[1]] = in_the_way(geo, act[1], act[2])
    except (KeyError, ValueError):
        pass  # not in the scene as a grab expects it


# ------------------------------------------------------------------------------ the expert


class ConstrainedContext:
    """A ``PlanningContext`` whose plans avoid the excluded operators (everything else, caches
    and counters included, is the wrapped context's, so episodes still share one grounding)."""

    def __init__(self, inner: PlanningContext, constraints: GeometricConstraints,
                 soft: bool = True) -> None:
        self.inner = inner
        self.constraints = constraints
        self.soft = soft  # whether soft exclusions (preferences) hold too

    def __getattr__(self, name: str):
        return getattr(self.inner, name)

    def plan(self, state: WorldState, items, places, spec) -> list[str] | None:
        inner = self.inner
        if not self.constraints.active(state, self.soft):
            return inner.plan(state, items, places, spec)
        inner.calls += 1
        task = self.constraints.filter(inner.task(state, items, places, spec), state, self.soft)
        result = inner.planner.solve(task, time_limit=inner.time_limit)
        if not result.solved and inner.fallback is not None:
            inner.fallbacks += 1
            result = inner.fallback.solve(task, time_limit=inner.time_limit)
        return list(result.plan) if result.solved else None


class GroundedExpert:
    """The belief-replanning expert for an agent whose actions go through the geometry.

    ``act(obs, last_valid)`` as ``Expert.act``; after an action failed in the scene, call
    ``failed(step, state)`` with the ``GroundedStep`` and the (unchanged) true state: the expert
    then retries the action once or replans around it. It replans only then, or when the
    wrapped expert would (an observation contradicting its plan), never every step.
    """

    def __init__(self, world: HouseholdWorld, goal: Goal, items: Sequence[tuple[str, str]],
                 config: ExpertConfig | None = None, context: PlanningContext | None = None,
                 rng: np.random.Generator | None = None, retries: int = 1) -> None:
        config = config or ExpertConfig()
        self.world = world
        self.goal = goal
        self.config = config
        # (closing behind and the other hand as a last resort are for full observability:
        # an expert that still explores spends the actions they cost on finding items)
        self.constraints = GeometricConstraints(retries, close_behind=False,
                                                other_hand_last=False,
                                                openable=openables(world))
        self.context = ConstrainedContext(context or config.context(world), self.constraints)
        self.expert = Expert(world, goal, items, config, self.context, rng)
        self._retry: str | None = None
        self._replan = False
        self._whole: list[str] | None = None  # whole-goal plan once the chunked expert gave up
        self.geometric_replans = 0  # replans caused by an exclusion
        self.whole_goal_plans = 0

    @property
    def replans(self) -> int:
        return self.expert.replans + self.whole_goal_plans

    @property
    def belief(self):
        return self.expert.belief

    def failed(self, step, state: WorldState) -> str:
        """A geometric failure of ``step.action`` in ``state``; the decision taken."""
        decision = self.constraints.record(step.action, step.kind, step.reason or "", state)
        if decision == "retry":
            self._retry = step.action
        else:
            self._replan = True
            self.geometric_replans += 1
        return decision

    def act(self, obs: Observation, last_valid: bool = True) -> str | None:
        if self._retry is not None:
            action, self._retry = self._retry, None
            return action
        valid = last_valid and not self._replan
        self._replan = False
        if self._whole is None:
            action = self.expert.act(obs, valid)
            if action is not None or not self.constraints.exclusions:
                return action
            self._whole = []  # the chunks cannot get around the exclusions: plan the goal
            valid = False
        else:
            self.expert.belief.update(obs)
        return self._act_whole(valid)

    def _act_whole(self, valid: bool) -> str | None:
        state = self.expert.belief.most_likely_state()
        before = len(self.constraints.exclusions)
        self.constraints.update(state)
        if len(self.constraints.exclusions) != before:
            valid = False  # an item was put down: plan again with what is now allowed
        if self._whole and valid and simulate(self.world, state, self._whole) is None:
            valid = False  # an observation broke the plan
        if not self._whole or not valid:
            self.whole_goal_plans += 1
            recovery = plan_around(self.world, state, self.goal, self.constraints,
                                   self.config.planner, self.config.time_limit)
            if recovery is None or not recovery.plan:
                self._whole = []
                return None
            self._whole = list(recovery.plan)
        return self._whole.pop(0)


def openables(world: HouseholdWorld) -> frozenset[str]:
    """The pieces of ``world``'s scene that have a door or lid."""
    return frozenset(f[1] for f in world.statics if f[0] == "openable")


def complete_action(world: HouseholdWorld, state: WorldState, action: str) -> str:
    """The full PDDL form of ``action`` in ``state`` (unchanged when it cannot be completed)."""
    try:
        return "(" + " ".join(world.complete(state, action)) + ")"
    except InfeasibleAction:
        return action
