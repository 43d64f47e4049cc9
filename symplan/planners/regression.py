"""Regression (backward) search over subgoal sets, in the manner of HSPr.

A search node is a subgoal set: positive facts ``P`` that must hold and negative facts ``N`` that
must not, both int bit sets (one dict key ``P | N << num_facts``). Regressing ``(P, N)`` through an
operator ``o`` is allowed when ``o`` achieves part of it (adds a fact of ``P`` or deletes one of
``N``) and contradicts none of it (deletes nothing in ``P``, adds nothing in ``N``); the result is
``P' = (P - add) | pre`` and ``N' = (N - del) | neg_pre``. A node is solved when ``P`` holds in the
initial state and no fact of ``N`` does; the operators along the path, read from that node back to
the goal, are the plan in forward order.

Why backward: the heuristic can be computed once. Every fact's relaxed cost from the initial state
(hadd, or hmax) is computed a single time; a subgoal set then costs the sum (max) of its facts, and
that sum is updated incrementally per regression step, so no node pays for a relaxed exploration.
The price is that regression reaches sets no real state satisfies; known mutexes (``Task.mutexes``)
prune those. Only the facts an operator brings in can create a mutex pair (the rest of the set was
checked when it was created), so the check is one AND against the OR of those facts' mutex masks.

Existential and counting goals (``Task.goal_groups``) are handled by choosing bindings: each
group needs ``count`` options with distinct keys, and the groups are bound jointly, cheapest
consistent combination first (summed relaxed option costs; see ``RegressionSpace.goal_choices``).
If the search from that choice fails, the next-cheapest combination is tried, up to
``max_binding_choices`` combinations.

Greedy search breaks ties on h by the size of the subgoal set, and a found plan goes through
greedy action elimination (``drop_redundant``), which strips the detours greedy search leaves in.

Status semantics: search from a choice that runs out of nodes proves that choice unreachable (the
pruning is sound: mutexes are invariants, and relaxed-unreachable facts are never regressed into).
UNSOLVABLE therefore means every binding combination was tried and exhausted; EXHAUSTED means the
combinations were cut off at ``max_binding_choices`` (or ``max_expansions`` was hit).
"""

from __future__ import annotations

import heapq
import time
from dataclasses import replace
from itertools import count

from symplan.planners.base import Planner, plan_result
from symplan.planners.heuristics import (
    INF,
    RelaxedExploration,
    fact_costs_and_supporters,
    relaxed_plan,
    state_facts,
)
from symplan.planners.result import SearchResult, SearchStats, Status
from symplan.task import Task, mask_of

MODES = ("greedy", "wastar")
BINDING_POOL = 4  # plans > 1: rank this many times max_binding_choices bindings by relaxed plan
_MAX_BINDING_NODES = 200_000  # bound on the partial bindings the goal-group search expands
H2_MAX_OPERATORS = 30_000  # beyond this h^2 may take seconds; rely on the task's own mutexes
H2_PROBE_EXPANSIONS = 2000  # h2="auto": search this long with the task's mutexes before h^2


class RegressionPlanner(Planner):
    """HSPr-style backward search.

    ``mode``: "greedy" (best-first on h) or "wastar" (f = g + weight * h).
    ``heuristic``: "add" (hadd fact costs, default) or "max" (hmax fact costs).
    ``max_binding_choices``: how many binding combinations of the goal groups to try.
    ``max_expansions``: bound on the search of each combination (EXHAUSTED when it is hit).
    ``h2``: whether to add h^2 mutexes (``symplan.mutex.h2_analysis``) to the task's own, for
    tasks up to ``H2_MAX_OPERATORS`` operators. The grounder's invariant mutexes miss pairs such as
    satellite's "power available on s" vs "instrument of s powered on", and each missing pair lets
    regression explore sets no state satisfies. h^2 costs up to a few tenths of a second, more
    than many searches need, so "auto" (default) first searches with the task's own mutexes for
    ``H2_PROBE_EXPANSIONS`` expansions and computes h^2 only if that did not settle the task.
    ``plans``: solve from up to this many binding choices and return the shortest plan (the
    first on ties). The cheapest binding by relaxed cost is not always the one with the
    shortest plan (an item in a closed cabinet next to one on an open shelf), and searches from
    the next choices cost milliseconds where grounding costs a second; default 1, the first.
    """

    name = "regression"

    def __init__(self, mode: str = "greedy", weight: float = 5.0, heuristic: str = "add",
                 max_binding_choices: int = 8, max_expansions: int | None = None,
                 h2: bool | str = "auto", plans: int = 1) -> None:
        if mode not in MODES:
            raise ValueError(f"unknown regression mode {mode!r}; expected one of {MODES}")
        if heuristic not in ("add", "max"):
            raise ValueError(f"unknown heuristic {heuristic!r} for regression; expected add or max")
        self.mode = mode
        self.weight = float(weight)
        self.heuristic = heuristic
        self.max_binding_choices = max(1, int(max_binding_choices))
        self.max_expansions = max_expansions
        if h2 not in (True, False, "auto"):
            raise ValueError(f"h2 must be True, False or 'auto', not {h2!r}")
        self.h2 = h2
        self.plans = max(1, int(plans))

    def describe(self) -> str:
        opts = [self.mode, self.heuristic]
        if self.mode == "wastar":
            opts.append(f"w={self.weight:g}")
        return f"regression({', '.join(opts)})"

    def _search(self, task: Task, deadline: float | None, stats: SearchStats) -> SearchResult:
        use_h2 = self.h2 is not False and len(task.operators) <= H2_MAX_OPERATORS
        if use_h2 and self.h2 == "auto":
            cap = H2_PROBE_EXPANSIONS
            if self.max_expansions is not None and self.max_expansions <= cap:
                cap, use_h2 = self.max_expansions, False  # the probe is the whole budget
            result, capped = self._regress(task, None, deadline, stats, cap)
            if not capped or not use_h2:
                return result
        reachable = None
        if use_h2:
            from symplan.mutex import h2_analysis

            reachable, pairs = h2_analysis(task)
            task = replace(task, mutexes=task.mutexes | pairs)
        return self._regress(task, reachable, deadline, stats, self.max_expansions)[0]

    def _regress(self, task: Task, reachable: int | None, deadline: float | None,
                 stats: SearchStats, max_expansions: int | None) -> tuple[SearchResult, bool]:
        """Search from each binding choice in turn; also say whether ``max_expansions`` cut
        any attempt short."""
        space = RegressionSpace(task, additive=self.heuristic == "add", reachable=reachable)
        limit = self.max_binding_choices * (BINDING_POOL if self.plans > 1 else 1)
        choices, complete = space.goal_choices(limit)
        if self.plans > 1:
            # Summed fact costs rank the bindings but miss shared trips (two items from the one
            # cabinet opened anyway); among a wider pool, try first those whose relaxed plan is
            # cheapest, the summed-cost order breaking ties.
            choices.sort(key=lambda choice: space.relaxed_plan_cost(choice[0]))
        if not choices:
            # No consistent, relaxed-reachable way to pick the goal: proven unsolvable if the
            # enumeration was complete.
            return SearchResult(Status.UNSOLVABLE if complete else Status.EXHAUSTED), False
        stats.initial_h = space.h(*choices[0])
        cut_short = capped = False
        best: list[int] | None = None
        solved = 0
        for k, (pos, neg) in enumerate(choices):
            attempt_deadline = deadline
            if deadline is not None and k + 1 < len(choices):
                # Leave time for the other choices: an attempt may use half of what is left.
                attempt_deadline = time.perf_counter() + (deadline - time.perf_counter()) / 2
            status, plan = self._search_from(space, pos, neg, attempt_deadline, stats,
                                             max_expansions)
            if status is Status.SOLVED:
                plan = drop_redundant(task, plan)
                if best is None or len(plan) < len(best):
                    best = plan
                solved += 1
                if solved >= self.plans:
                    break
                continue
            if status is Status.TIMEOUT:
                if deadline is not None and time.perf_counter() >= deadline:
                    break
                cut_short = True
            elif status is Status.EXHAUSTED:
                cut_short = capped = True
        if best is not None:
            return plan_result(task, best), False
        if deadline is not None and time.perf_counter() >= deadline:
            return SearchResult(Status.TIMEOUT), capped
        if cut_short:
            timed_out = deadline is not None and time.perf_counter() >= deadline
            return SearchResult(Status.TIMEOUT if timed_out else Status.EXHAUSTED), capped
        return SearchResult(Status.UNSOLVABLE if complete else Status.EXHAUSTED), False

    def _search_from(self, space: RegressionSpace, pos: int, neg: int, deadline: float | None,
                     stats: SearchStats, max_expansions: int | None
                     ) -> tuple[Status, list[int]]:
        """Best-first regression from the subgoal set (pos, neg); returns (status, plan)."""
        n = space.num_facts
        init = space.init
        greedy = self.mode == "greedy"
        weight = self.weight
        additive = space.additive
        cost = space.cost
        achievers, deleters = space.achievers, space.deleters
        op_data = space.op_data
        init_mask = init
        h_of = space.h

        root_key = pos | neg << n
        if not pos & ~init and not neg & init:
            return Status.SOLVED, []
        h0 = h_of(pos, neg)
        if h0 == INF:
            return Status.UNSOLVABLE, []
        tie = count()
        parents: dict[int, tuple[int, int]] = {root_key: (-1, -1)}
        best_g = {root_key: 0}
        open_list = [(h0 if greedy else weight * h0, 0, next(tie), 0, h0, pos, neg)]
        push, pop = heapq.heappush, heapq.heappop
        expansions_here = 0
        while open_list:
            _, _, _, g, h, pos, neg = pop(open_list)
            key = pos | neg << n
            if best_g[key] != g:
                continue  # reached again more cheaply after this entry was queued
            if not greedy and not pos & ~init_mask and not neg & init_mask:
                return Status.SOLVED, _plan_from(parents, key)
            if max_expansions is not None and expansions_here >= max_expansions:
                return Status.EXHAUSTED, []
            expansions_here += 1
            stats.expanded += 1
            if expansions_here & 63 == 0:
                if deadline is not None and time.perf_counter() >= deadline:
                    return Status.TIMEOUT, []
            # The operators that achieve part of (pos, neg), each once, less those whose kill
            # mask meets pos: they delete a subgoal or bring in a precondition mutex with one.
            relevant: set[int] = set()
            for f in state_facts(pos):
                relevant.update([i for kill, i in achievers[f] if not pos & kill])
            if neg:
                for f in state_facts(neg):
                    relevant.update([i for kill, i in deleters[f] if not pos & kill])
            for i in relevant:  # int sets iterate in a fixed order: deterministic
                am, dm, pm, nm, c, pre, add = op_data[i]
                if neg & am:
                    continue  # the operator would add a fact the subgoal forbids
                rest = pos & ~am
                new_pos = rest | pm
                new_neg = (neg & ~dm) | nm
                if new_pos & new_neg:
                    stats.pruned += 1
                    continue
                new_key = new_pos | new_neg << n
                new_g = g + c
                old = best_g.get(new_key)
                if old is not None and (greedy or old <= new_g):
                    stats.pruned += 1
                    continue
                stats.generated += 1
                best_g[new_key] = new_g
                parents[new_key] = (key, i)
                if greedy and not new_pos & ~init_mask and not new_neg & init_mask:
                    return Status.SOLVED, _plan_from(parents, new_key)
                if additive:
                    new_h = h
                    for f in add:
                        if pos >> f & 1:
                            new_h -= cost[f]
                    for f in pre:
                        if not rest >> f & 1:
                            new_h += cost[f]
                    if neg != new_neg:
                        new_h += ((new_neg & init).bit_count() - (neg & init).bit_count())
                else:
                    new_h = h_of(new_pos, new_neg)
                stats.evaluated += 1
                prio = new_h if greedy else new_g + weight * new_h
                # Ties (plateaus are wide in regression) go to the smaller subgoal set: it
                # is closer to a set the initial state satisfies, and fewer facts leave less
                # room for the spurious combinations regression is prone to.
                size = new_pos.bit_count() + new_neg.bit_count()
                push(open_list, (prio, size, next(tie), new_g, new_h, new_pos, new_neg))
        return Status.UNSOLVABLE, []


def drop_redundant(task: Task, plan: list[int]) -> list[int]:
    """The plan with the actions it can do without removed (greedy action elimination).

    Greedy regression commits to the first path it finds, and on a plateau that path often
    carries detours: an object picked up and put back, a door opened twice. For each action in
    turn, the plan is replayed without it, also skipping every later action that is then no
    longer applicable (so a pick-up and its put-back go together); the shorter plan is kept
    when it still reaches the goal. The result is a valid plan, never longer.
    """
    ops = task.operators
    plan = list(plan)
    k = 0
    while k < len(plan):
        state = task.init
        for i in plan[:k]:
            state = ops[i].apply(state)
        kept = plan[:k]
        for i in plan[k + 1:]:
            if ops[i].applicable(state):
                state = ops[i].apply(state)
                kept.append(i)
        if task.is_goal(state):
            plan = kept  # retry the same position: it now holds the next action
        else:
            k += 1
    return plan


def _plan_from(parents: dict[int, tuple[int, int]], key: int) -> list[int]:
    """Operators from the solved node back to the goal: that is already forward order."""
    plan = []
    parent, op = parents[key]
    while parent != -1:
        plan.append(op)
        parent, op = parents[parent]
    return plan


class RegressionSpace:
    """The per-task tables of the regression search: fact costs, operator data, achiever index."""

    def __init__(self, task: Task, additive: bool, reachable: int | None = None) -> None:
        """``reachable``: a bit set of the facts a stronger analysis (h^2) found reachable; the
        others are treated as unreachable, like those the relaxation never reaches."""
        self.task = task
        self.additive = additive
        n = self.num_facts = len(task.facts)
        self.init = task.init
        exploration = RelaxedExploration(task)
        costs, self.supporter = fact_costs_and_supporters(task, task.init, additive, exploration)
        self.exploration = exploration
        self.cost = costs
        self.unreachable = mask_of(f for f in range(n) if costs[f] == INF)
        if reachable is not None:
            self.unreachable |= ((1 << n) - 1) & ~reachable
        mutex = [0] * n
        for f, g in task.mutexes:
            mutex[f] |= 1 << g
            mutex[g] |= 1 << f
        self.mutex = mutex
        # Per operator: (add, del, pre, neg_pre masks, cost, pre facts, add facts). Operators
        # that can never be applied are left out:
        # relaxed-unreachable, mutex or contradictory preconditions.
        self.op_data: list[tuple | None] = []
        # Per fact: (kill mask, operator) for the operators adding (deleting) it.
        achievers: list[list[tuple[int, int]]] = [[] for _ in range(n)]
        deleters: list[list[tuple[int, int]]] = [[] for _ in range(n)]
        unreachable = self.unreachable
        op_data = self.op_data
        for i, (op, pre) in enumerate(zip(task.operators, exploration.op_pre, strict=True)):
            mutex_pre = 0
            for f in pre:
                mutex_pre |= mutex[f]
            pre_mask = op.pre_mask
            if pre_mask & unreachable or pre_mask & mutex_pre or pre_mask & op.neg_mask:
                op_data.append(None)
                continue
            add = set(op.add)
            op_data.append((op.add_mask, op.del_mask, pre_mask, op.neg_mask, op.cost, pre,
                            tuple(sorted(add))))
            # Regressing P through the operator is impossible iff P meets this mask: it deletes
            # a fact of P, or a precondition is mutex with a fact of P the operator leaves alone.
            kill = op.del_mask | (mutex_pre & ~op.add_mask)
            entry = (kill, i)
            for f in add:
                achievers[f].append(entry)
            for f in set(op.delete).difference(add):
                deleters[f].append(entry)
        self.achievers = [tuple(a) for a in achievers]
        self.deleters = [tuple(d) for d in deleters]
        # hmax of a set is its highest fact level: walk the levels from the top.
        levels: dict[int, int] = {}
        for f, c in enumerate(costs):
            if c != INF:
                levels[c] = levels.get(c, 0) | 1 << f
        self.levels = sorted(levels.items(), reverse=True)

    def h(self, pos: int, neg: int) -> float:
        """The subgoal set's heuristic value: its facts' summed (or max) costs, plus one per
        negative subgoal that is true initially (it needs at least one operator to delete it)."""
        if pos & self.unreachable:
            return INF
        extra = (neg & self.init).bit_count()
        if self.additive:
            cost = self.cost
            return sum(cost[f] for f in state_facts(pos)) + extra
        for level, mask in self.levels:
            if pos & mask:
                return max(level, 1 if extra else 0)
        return 1 if extra else 0

    def relaxed_plan_cost(self, pos: int) -> float:
        """The cost of a relaxed plan from the initial state to every fact of ``pos``."""
        if pos & self.unreachable:
            return INF
        return relaxed_plan(self.exploration, self.supporter, state_facts(pos))[0]

    def consistent(self, pos: int, neg: int) -> bool:
        """No fact both required and forbidden, no known mutex pair, nothing unreachable."""
        if pos & neg or pos & self.unreachable:
            return False
        mutex = self.mutex
        return not any(pos & mutex[f] for f in state_facts(pos))

    def goal_choices(self, limit: int) -> tuple[list[tuple[int, int]], bool]:
        """Root subgoal sets, cheapest binding combination first, and whether the list holds
        every consistent combination (so that exhausting them all proves unsolvability).

        The groups are bound jointly, not one by one: counting goals over the same objects
        (three glasses in the sink, two in the dishwasher) have the same cheapest options, and
        those picks are mutex with each other. Ranking each group alone and taking the product
        then starts with thousands of inconsistent combinations. Instead a best-first search
        over partial bindings (each group's options in cost order, each taken or skipped)
        checks consistency as options are added and pops complete bindings in order of their
        summed option costs; the bound on the rest is admissible, so the order is exact.
        """
        task = self.task
        base_pos, base_neg = mask_of(task.goal), mask_of(task.neg_goal)
        if not self.consistent(base_pos, base_neg):
            return [], True
        mutex = self.mutex
        groups = []  # per group: (count, ranked options as (cost, mask, mutex mask, key))
        for group in task.goal_groups:
            if group.count <= 0:
                continue
            ranked = []
            for i, option in enumerate(group.options):
                mask = mask_of(option)
                if not self.consistent(base_pos | mask, base_neg):
                    continue
                option_mutex = 0
                for f in option:
                    option_mutex |= mutex[f]
                ranked.append((sum(self.cost[f] for f in set(option)), i, mask, option_mutex,
                               group.keys[i]))
            ranked.sort()
            if len({option[4] for option in ranked}) < group.count:
                return [], True  # not enough distinct keys left: no binding exists
            groups.append((group.count, [(v, m, om, key) for v, _, m, om, key in ranked]))
        if not groups:
            return [(base_pos, base_neg)], True
        # rest[g]: the least cost of groups g.. ignoring consistency (cheapest option per key).
        rest = [0.0] * (len(groups) + 1)
        for g in range(len(groups) - 1, -1, -1):
            need, ranked = groups[g]
            seen: set[str] = set()
            cheapest = []
            for value, _, _, key in ranked:
                if key not in seen:
                    seen.add(key)
                    cheapest.append(value)
            rest[g] = rest[g + 1] + sum(cheapest[:need])
        base_mutex = 0
        for f in state_facts(base_pos):
            base_mutex |= mutex[f]
        # A node: (bound, -options bound so far, tie, cost so far, group, next option, picked in
        # group, keys, pos, mutex). Options often cost the same, and on equal bounds the node
        # with more options bound goes first: depth-first on ties, not breadth-first.
        tie = count()
        queue = [(rest[0], 0, next(tie), 0.0, 0, 0, 0, frozenset(), base_pos, base_mutex)]
        out: list[tuple[int, int]] = []
        pops = 0
        while queue:
            _, depth, _, g_cost, gi, j, picked, keys, pos, mu = heapq.heappop(queue)
            if gi == len(groups):
                out.append((pos, base_neg))
                if len(out) >= limit:
                    return out, False
                continue
            pops += 1
            if pops > _MAX_BINDING_NODES:
                return out, False
            need, ranked = groups[gi]
            left = need - picked
            if len(ranked) - j < left:
                continue
            value, mask, option_mutex, key = ranked[j]
            if key not in keys and not mask & mu and not option_mutex & pos:
                g2 = g_cost + value
                if left == 1:
                    node = (g2 + rest[gi + 1], depth - 1, next(tie), g2, gi + 1, 0, 0,
                            frozenset(), pos | mask, mu | option_mutex)
                else:
                    node = (g2 + (left - 1) * value + rest[gi + 1], depth - 1, next(tie), g2,
                            gi, j + 1, picked + 1, keys | {key}, pos | mask, mu | option_mutex)
                heapq.heappush(queue, node)
            if j + 1 < len(ranked):  # skip option j: the rest cost at least option j + 1's
                bound = g_cost + left * ranked[j + 1][0] + rest[gi + 1]
                heapq.heappush(queue, (bound, depth, next(tie), g_cost, gi, j + 1, picked, keys,
                                       pos, mu))
        return out, True
