"""Delete-relaxation heuristics: hmax, hadd and hFF (with preferred operators).

All three share one exploration of the relaxed task from a state: a generalised Dijkstra over facts
in which an operator fires once its last precondition is reached. Everything that does not depend on
the state is built once per task (per-operator precondition counts, fact -> operators lists), so one
evaluation only touches the facts and operators that become reachable, never a scan of all
operators. Costs are integers, so the priority queue is a list of buckets indexed by cost: with unit
costs this is a breadth-first sweep of the relaxed planning graph, without heap tuples.

The relaxation ignores delete effects and negative preconditions (an operator whose positive
preconditions are reachable is taken to be applicable). Both only make the relaxed task easier, so
``inf`` (relaxed unreachability) is still a proof that the goal is unreachable from the state, which
the searches rely on to report UNSOLVABLE. Negative goals are ignored for the same reason.

Goal groups (existential and counting goals, see ``symplan.task.GoalGroup``) are valued from the
fact costs: an option costs the sum (hadd/hFF) or max (hmax) of its facts, and a group with
``count == N`` costs the sum of its ``N`` cheapest options with pairwise distinct keys (hadd/hFF),
or the largest of those N option costs, i.e. the N-th cheapest (hmax, which stays admissible).
hFF extracts the relaxed plan for exactly those chosen options.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

from symplan.task import GoalGroup, Task

INF = float("inf")
_UNREACHED = 1 << 62  # integer stand-in for infinity inside the exploration (fast int compares)


def state_facts(state: int) -> list[int]:
    """The indices of the bits set in ``state``.

    ``bin`` and ``str.find`` run in C, so this costs one call per set bit instead of several big-int
    operations per bit; it is the fastest way plain Python has to walk a wide bit set.
    """
    text = bin(state)[:1:-1]  # least significant bit first, without the "0b" prefix
    out = []
    i = text.find("1")
    while i >= 0:
        out.append(i)
        i = text.find("1", i + 1)
    return out


def group_choice(group: GoalGroup, option_cost: Sequence[int | float],
                 additive: bool) -> tuple[float, list[int]]:
    """Value a goal group from its options' costs; return (cost, indices of the chosen options).

    Per key only its cheapest option can be part of a cheapest choice, so the choice is the
    ``count`` cheapest keys. Ties are broken by option order, which keeps the result deterministic.
    """
    if group.count <= 0:
        return 0, []
    best: dict[str, int] = {}
    for i, (key, c) in enumerate(zip(group.keys, option_cost, strict=True)):
        if c >= _UNREACHED:
            continue
        j = best.get(key)
        if j is None or c < option_cost[j]:
            best[key] = i
    if len(best) < group.count:
        return INF, []
    chosen = sorted(best.values(), key=lambda i: (option_cost[i], i))[: group.count]
    costs = [option_cost[i] for i in chosen]
    return (sum(costs) if additive else max(costs)), chosen


class RelaxedExploration:
    """The per-task tables every relaxed heuristic uses, and the exploration itself.

    ``explore(state, additive)`` returns ``(cost, supporter)``: per fact its hadd (``additive``) or
    hmax cost from ``state`` (``_UNREACHED`` if unreachable, or not reached before the exploration
    could stop), and the task operator that gave it that cost (-1 for facts true in ``state``).

    The relaxation only sees an operator's positive preconditions, cost and add effects, so
    operators that agree on preconditions and cost are merged into one *relaxed operator* adding
    the union of their effects (each effect remembers the first task operator adding it). In
    satellite, for instance, all ``turn_to s ?new d`` share the precondition ``pointing s d``.
    Relaxed operators with one precondition fire as soon as it settles, without a counter.
    """

    def __init__(self, task: Task) -> None:
        self.task = task
        n = self.num_facts = len(task.facts)
        # Per task operator: its preconditions, sorted and without repeats (the regression
        # planner's tables reuse them), and its cost, for relaxed plan extraction.
        self.op_pre = [tuple(sorted(set(op.pre))) for op in task.operators]
        self.op_cost = [op.cost for op in task.operators]
        merged: dict[tuple[tuple[int, ...], int], dict[int, int]] = {}
        for index, op in enumerate(task.operators):
            effects = merged.setdefault((self.op_pre[index], op.cost), {})
            for g in op.add:
                effects.setdefault(g, index)
        pres = list(merged)
        self.rop_cost = [c for _, c in pres]
        # Per relaxed operator: ((fact, task operator), ...) for its add effects.
        self.rop_effects = [tuple(sorted(merged[key].items())) for key in pres]
        self.pre_count = [len(p) for p, _ in pres]
        # Single-precondition operators fire as soon as their fact settles, so per fact their
        # effects are pooled by cost: ((cost, ((fact, task operator), ...)), ...), one pool per
        # cost (a single one with unit costs), each fact only in its cheapest pool.
        unary: list[dict[int, tuple[int, int]]] = [{} for _ in range(n)]
        counted: list[list[int]] = [[] for _ in range(n)]
        for i, (pre, c) in enumerate(pres):
            if len(pre) == 1:
                best = unary[pre[0]]
                for g, op in self.rop_effects[i]:
                    if g not in best or c < best[g][0]:
                        best[g] = (c, op)
            else:
                for f in pre:
                    counted[f].append(i)
        self.unary_effects = []
        for best in unary:
            pools: dict[int, list[tuple[int, int]]] = {}
            for g, (c, op) in sorted(best.items()):
                pools.setdefault(c, []).append((g, op))
            self.unary_effects.append(tuple((c, tuple(e)) for c, e in sorted(pools.items())))
        self.counted_ops = [tuple(x) for x in counted]
        self.free_ops = tuple(i for i, (p, _) in enumerate(pres) if not p)
        # Facts whose cost the goal needs; the exploration stops once all of them are settled.
        relevant = set(task.goal)
        for g in task.goal_groups:
            for option in g.options:
                relevant.update(option)
        self.goal_relevant = [False] * n
        for f in relevant:
            self.goal_relevant[f] = True
        self.num_relevant = len(relevant)

    def explore(self, state: int, additive: bool, stop_early: bool = True
                ) -> tuple[list[int], list[int]]:
        n = self.num_facts
        cost = [_UNREACHED] * n
        supporter = [-1] * n
        unsat = self.pre_count.copy()
        acc = [0] * len(unsat)  # hadd: summed costs of the settled preconditions
        unary_effects, counted_ops = self.unary_effects, self.counted_ops
        effects, rop_cost = self.rop_effects, self.rop_cost
        relevant = self.goal_relevant
        left = self.num_relevant if stop_early else -1

        level0 = state_facts(state)
        for f in level0:
            cost[f] = 0
        buckets: list[list[int]] = [level0]
        for i in self.free_ops:
            c = rop_cost[i]
            while len(buckets) <= c:
                buckets.append([])
            for g, op in effects[i]:
                if c < cost[g]:
                    cost[g] = c
                    supporter[g] = op
                    buckets[c].append(g)

        level = 0
        num_buckets = len(buckets)
        while level < num_buckets and left:
            bucket = buckets[level]
            k = 0
            while k < len(bucket):  # zero-cost operators may append to the bucket being swept
                f = bucket[k]
                k += 1
                if cost[f] != level:
                    continue  # a stale entry: f was later reached more cheaply
                if relevant[f]:
                    left -= 1
                    if not left:
                        break
                for c, pool in unary_effects[f]:
                    c += level
                    for g, op in pool:
                        if c < cost[g]:
                            cost[g] = c
                            supporter[g] = op
                            while num_buckets <= c:
                                buckets.append([])
                                num_buckets += 1
                            buckets[c].append(g)
                for i in counted_ops[f]:
                    u = unsat[i] - 1
                    unsat[i] = u
                    if additive:
                        if u:
                            acc[i] += level
                            continue
                        c = acc[i] + level + rop_cost[i]
                    elif u:
                        continue
                    else:  # hmax: the last precondition settled is the most expensive one
                        c = level + rop_cost[i]
                    for g, op in effects[i]:
                        if c < cost[g]:
                            cost[g] = c
                            supporter[g] = op
                            while num_buckets <= c:
                                buckets.append([])
                                num_buckets += 1
                            buckets[c].append(g)
            level += 1
        return cost, supporter

    def goal_parts(self, cost: list[int], additive: bool) -> tuple[float, list[int]]:
        """The goal's value from fact costs, and the facts a relaxed plan must reach."""
        task = self.task
        targets = list(task.goal)
        total: float = 0
        for f in targets:
            c = cost[f]
            if c >= _UNREACHED:
                return INF, []
            if additive:
                total += c
            elif c > total:
                total = c
        for group in task.goal_groups:
            option_cost = []
            for option in group.options:
                cs = [cost[f] for f in option]
                oc = (sum(cs) if additive else max(cs, default=0)) if cs else 0
                option_cost.append(_UNREACHED if any(c >= _UNREACHED for c in cs) else oc)
            value, chosen = group_choice(group, option_cost, additive)
            if value == INF:
                return INF, []
            total = total + value if additive else max(total, value)
            for i in chosen:
                targets.extend(group.options[i])
        return total, targets


class Heuristic:
    """Base of the forward heuristics: ``h(state)`` is a number, ``inf`` for a proven dead end."""

    name = ""
    admissible = False

    def __init__(self, task: Task) -> None:
        self.task = task
        self.exploration = RelaxedExploration(task)

    def __call__(self, state: int) -> float:
        raise NotImplementedError

    def with_preferred(self, state: int) -> tuple[float, list[int]]:
        """``(h, preferred operator indices)``; heuristics without preferred operators give none."""
        return self(state), []


class HMax(Heuristic):
    """hmax: the cost of the most expensive goal fact in the relaxation. Admissible."""

    name = "max"
    admissible = True

    def __call__(self, state: int) -> float:
        cost, _ = self.exploration.explore(state, additive=False)
        return self.exploration.goal_parts(cost, additive=False)[0]


class HAdd(Heuristic):
    """hadd: the sum of the goal facts' relaxed costs, each computed as if independent."""

    name = "add"

    def __call__(self, state: int) -> float:
        cost, _ = self.exploration.explore(state, additive=True)
        return self.exploration.goal_parts(cost, additive=True)[0]


class HFF(Heuristic):
    """hFF: the cost of a relaxed plan extracted along hadd's best supporters.

    The preferred operators are the relaxed plan's operators that are applicable in the state
    (negative preconditions included, so each one really yields a successor).
    """

    name = "ff"

    def __init__(self, task: Task) -> None:
        super().__init__(task)
        self._masks = [(op.pre_mask, op.neg_mask) for op in task.operators]

    def __call__(self, state: int) -> float:
        return self._evaluate(state, want_preferred=False)[0]

    def with_preferred(self, state: int) -> tuple[float, list[int]]:
        return self._evaluate(state, want_preferred=True)

    def _evaluate(self, state: int, want_preferred: bool) -> tuple[float, list[int]]:
        ex = self.exploration
        cost, supporter = ex.explore(state, additive=True)
        value, targets = ex.goal_parts(cost, additive=True)
        if value == INF:
            return INF, []
        h, marked = relaxed_plan(ex, supporter, targets)
        if not want_preferred:
            return h, []
        masks = self._masks
        preferred = []
        for i in sorted(marked):
            pre, neg = masks[i]
            if state & pre == pre and not state & neg:
                preferred.append(i)
        return h, preferred


def relaxed_plan(exploration: RelaxedExploration, supporter: Sequence[int],
                 targets: Iterable[int]) -> tuple[float, set[int]]:
    """``(cost, operators)`` of the relaxed plan for ``targets`` along ``supporter``.

    Unlike a sum of fact costs it counts an operator shared by several targets once, which is
    what tells apart goal bindings that share a trip (open the stove once, for two items).
    """
    op_pre, op_cost = exploration.op_pre, exploration.op_cost
    marked: set[int] = set()
    seen: set[int] = set()
    # A reached fact has a supporter unless it holds in the state (zero-cost operators
    # reach facts at cost 0 too, so the cost alone does not say that).
    stack = [f for f in targets if supporter[f] >= 0]
    h = 0
    while stack:
        f = stack.pop()
        if f in seen:
            continue
        seen.add(f)
        i = supporter[f]
        if i in marked:
            continue
        marked.add(i)
        h += op_cost[i]
        for p in op_pre[i]:
            if supporter[p] >= 0 and p not in seen:
                stack.append(p)
    return h, marked


HEURISTICS: dict[str, type[Heuristic]] = {"max": HMax, "add": HAdd, "ff": HFF}


def make_heuristic(name: str, task: Task) -> Heuristic:
    """The heuristic named ``name`` ("ff", "add" or "max") for ``task``."""
    try:
        return HEURISTICS[name](task)
    except KeyError:
        known = sorted(HEURISTICS)
        raise ValueError(f"unknown heuristic {name!r}; expected one of {known}") from None


def fact_costs(task: Task, state: int, additive: bool,
               exploration: RelaxedExploration | None = None) -> list[float]:
    """Every fact's relaxed cost from ``state`` (hadd if ``additive``, else hmax; ``inf`` if
    unreachable), computed to the fixpoint. The regression planner's one forward computation.
    ``exploration``: the task's tables, if the caller has them already."""
    return fact_costs_and_supporters(task, state, additive, exploration)[0]


def fact_costs_and_supporters(task: Task, state: int, additive: bool,
                              exploration: RelaxedExploration | None = None
                              ) -> tuple[list[float], list[int]]:
    """``fact_costs`` and, per fact, the operator that gave it its cost (-1: none)."""
    exploration = exploration or RelaxedExploration(task)
    cost, supporter = exploration.explore(state, additive, stop_early=False)
    return [INF if c >= _UNREACHED else c for c in cost], supporter
