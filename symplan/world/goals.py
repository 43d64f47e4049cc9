"""Household goals in the LID syntax: ``INSIDE(plate, dishwasher):2; CLOSE(dishwasher)``.

A goal is a set of predicates over *classes*, each with a multiplicity: ``INSIDE(plate,
dishwasher):2`` asks for any two plates inside the dishwasher. That is exactly a counting goal
(``CountGoal``), which is why the planner, not the task author, picks the plates. ``CLOSE(x)``
means x is in the closed state, ``TURNON(x)`` that it is switched on.

The pools and the sampler live here too: a sampled goal is only ever one the scene can satisfy
(enough objects of each class, targets with room for them), so every task is solvable.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from symplan.errors import InputError
from symplan.world.catalogue import Catalogue
from symplan.world.datafiles import HOUSEHOLD_DIR, FieldChecker, read_json

POOLS_SCHEMA = "symplan-household-goal-pools/1"
# Relation -> number of arguments. Binary relations take (item class, holder class).
RELATIONS = {"INSIDE": 2, "ON": 2, "CLOSE": 1, "TURNON": 1}
STATE_RELATIONS = ("CLOSE", "TURNON")  # multiplicity is always 1
MAX_MULTIPLICITY = 1000

_TOKEN = re.compile(r"\s*(?:(?P<word>[A-Za-z][A-Za-z0-9_]*)|(?P<int>[0-9]+)|(?P<punct>[(),:;])"
                    r"|(?P<bad>\S))")


@dataclass(frozen=True, order=True)
class GoalPredicate:
    relation: str  # INSIDE, ON, CLOSE, TURNON
    args: tuple[str, ...]  # class names
    count: int = 1
    column: int = field(default=0, compare=False, repr=False)  # where it started in the text

    @property
    def key(self) -> tuple[str, tuple[str, ...]]:
        """The predicate without its multiplicity (what pools list)."""
        return (self.relation, self.args)

    def __str__(self) -> str:
        text = f"{self.relation}({', '.join(self.args)})"
        return text if self.count == 1 else f"{text}:{self.count}"


@dataclass(frozen=True)
class Goal:
    predicates: tuple[GoalPredicate, ...]

    def __str__(self) -> str:
        return format_goal(self)

    @property
    def units(self) -> int:
        """Goal conditions counted one per unit: INSIDE(plate, sink):2 is two."""
        return sum(p.count for p in self.predicates)


def format_goal(goal: Goal) -> str:
    """The canonical text: predicates in the goal's order, ``; ``-separated, ``:1`` omitted."""
    return "; ".join(str(p) for p in goal.predicates)


def parse_goal(text: str, file: str | None = None, line: int | None = None) -> Goal:
    """Parse LID goal text. Errors carry the 1-based column of the offending character."""
    tokens = _tokenize(text, file, line)
    preds: list[GoalPredicate] = []
    pos = 0

    def error(message: str, at: int) -> InputError:
        column = tokens[at][2] if at < len(tokens) else len(text) + 1
        return InputError(message, file=file or "<goal>", line=line or 1, column=column)

    def expect(kind: str, value: str | None, what: str) -> tuple[str, str, int]:
        nonlocal pos
        if pos >= len(tokens):
            raise error(f"expected {what}, found the end of the goal", pos)
        tok = tokens[pos]
        if tok[0] != kind or (value is not None and tok[1] != value):
            raise error(f"expected {what}, found '{tok[1]}'", pos)
        pos += 1
        return tok

    if not tokens:
        raise error("empty goal: expected predicates like INSIDE(plate, dishwasher):2", 0)
    while pos < len(tokens):
        rel_index = pos
        rel_tok = expect("word", None, "a relation (INSIDE, ON, CLOSE, TURNON)")
        relation = rel_tok[1].upper()
        if relation not in RELATIONS:
            raise error(f"unknown relation '{rel_tok[1]}' (expected INSIDE, ON, CLOSE or TURNON)",
                        pos - 1)
        expect("punct", "(", "'('")
        args = [expect("word", None, "a class name")[1]]
        while pos < len(tokens) and tokens[pos][1] == ",":
            pos += 1
            args.append(expect("word", None, "a class name")[1])
        close_at = pos
        expect("punct", ")", "',' or ')'")
        if len(args) != RELATIONS[relation]:
            raise error(f"{relation} takes {RELATIONS[relation]} argument(s), got {len(args)}",
                        close_at)
        for a in args:
            if a != a.lower():
                raise error(f"class names are lower-case, got '{a}'", close_at)
        count = 1
        if pos < len(tokens) and tokens[pos][1] == ":":
            pos += 1
            count_tok = expect("int", None, "a multiplicity (a positive integer)")
            count = int(count_tok[1])
            if not 1 <= count <= MAX_MULTIPLICITY:
                raise error(f"multiplicity must be between 1 and {MAX_MULTIPLICITY}", pos - 1)
            if relation in STATE_RELATIONS and count != 1:
                raise error(f"{relation} is a state; its multiplicity can only be 1", pos - 1)
        pred = GoalPredicate(relation, tuple(args), count, column=rel_tok[2])
        if any(p.key == pred.key for p in preds):
            raise error(f"{relation}({', '.join(args)}) appears twice; give one multiplicity",
                        rel_index)
        preds.append(pred)
        if pos < len(tokens):
            expect("punct", ";", "';' between predicates")
    return Goal(tuple(preds))


def _tokenize(text: str, file: str | None, line: int | None) -> list[tuple[str, str, int]]:
    tokens = []
    for m in _TOKEN.finditer(text):
        kind = m.lastgroup
        if kind is None:
            continue
        if kind == "bad":
            raise InputError(f"unexpected character '{m.group(kind)}'", file=file or "<goal>",
                             line=line or 1, column=m.start(kind) + 1)
        tokens.append((kind, m.group(kind), m.start(kind) + 1))
    return tokens


def check_goal(goal: Goal, catalogue: Catalogue, file: str | None = None) -> None:
    """Each argument must be a class that can take part: INSIDE(item, container), ON(item,
    surface), CLOSE(openable), TURNON(switchable)."""

    def error(pred: GoalPredicate, message: str) -> InputError:
        return InputError(f"{pred}: {message}", file=file or "<goal>", line=1, column=pred.column)

    for pred in goal.predicates:
        for a in pred.args:
            if a not in catalogue:
                raise error(pred, f"unknown class '{a}'")
        if pred.relation in ("INSIDE", "ON"):
            item, holder = (catalogue[a] for a in pred.args)
            if not item.is_item:
                raise error(pred, f"'{item.name}' is furniture, not an item")
            wanted = "container" if pred.relation == "INSIDE" else "surface"
            if not getattr(holder, wanted):
                raise error(pred, f"'{holder.name}' is not a {wanted}")
        elif pred.relation == "CLOSE" and not catalogue[pred.args[0]].openable:
            raise error(pred, f"'{pred.args[0]}' cannot be opened or closed")
        elif pred.relation == "TURNON" and not catalogue[pred.args[0]].switchable:
            raise error(pred, f"'{pred.args[0]}' has no switch")


def load_pools(root: str | Path = HOUSEHOLD_DIR) -> dict[str, tuple[GoalPredicate, ...]]:
    """The goal pools of ``root/goal_pools.json`` by name, each predicate with multiplicity 1."""
    path = Path(root) / "goal_pools.json"
    data, text = read_json(path)
    check = FieldChecker(path, text, "goal pools")
    if not isinstance(data, dict):
        raise check.error(None, "expected a JSON object")
    if check.get(data, "schema", "str") != POOLS_SCHEMA:
        raise check.error("schema", f"expected \"{POOLS_SCHEMA}\"")
    pools = {}
    for name, entries in check.get(data, "pools", "object").items():
        line = text.count("\n", 0, max(text.find(f'"{name}"'), 0)) + 1
        preds = []
        for entry in entries:
            goal = parse_goal(entry, file=str(path), line=line)
            if len(goal.predicates) != 1 or goal.predicates[0].count != 1:
                raise check.error(name, f"each pool entry is one predicate, got '{entry}'")
            preds.append(goal.predicates[0])
        pools[name] = tuple(preds)
    return pools


def sample_goal(pool: Sequence[GoalPredicate], rng: np.random.Generator,
                predicates: tuple[int, int], multiplicity: tuple[int, int],
                available: Mapping[str, int], room: Mapping[str, int], present: set[str],
                satisfied: Callable[[Goal], bool] | None = None, tries: int = 50) -> Goal:
    """A goal of ``predicates`` [min, max] distinct pool predicates that the scene can satisfy.

    ``available`` maps item classes to how many the scene holds and ``room`` target classes to
    how many items they can take (``present``: the furniture classes the scene has); the
    multiplicities drawn for one item class (or one target) never add up to more. A goal for
    which ``satisfied`` (better: "reject") returns True, such as one that already holds in the
    initial state or whose plan is too long, is redrawn. Deterministic in ``rng``.

    The number of predicates is drawn first, uniformly, and a rejected goal is redrawn with
    that same number (other predicates, other multiplicities): redrawing the number as well
    would let the rejections (which hit large goals more often) skew the sizes toward small
    goals. Only when ``tries`` draws of one size all fail (the scene cannot hold that many) is
    the size drawn again.
    """
    lo, hi = predicates
    for _ in range(tries):
        want = int(rng.integers(lo, hi + 1))
        for _ in range(tries):
            chosen = _draw_predicates(pool, rng, want, multiplicity, available, room, present)
            if len(chosen) < want:
                continue
            goal = Goal(tuple(chosen))
            if satisfied is None or not satisfied(goal):
                return goal
    raise InputError(f"cannot draw a goal of {lo}-{hi} predicates that this scene can satisfy "
                     f"and that is not rejected (after {tries} tries per size)")


def _draw_predicates(pool: Sequence[GoalPredicate], rng: np.random.Generator, want: int,
                     multiplicity: tuple[int, int], available: Mapping[str, int],
                     room: Mapping[str, int], present: set[str]) -> list[GoalPredicate]:
    """Up to ``want`` distinct pool predicates in random order, with random multiplicities
    clipped to what the scene has room and items for (fewer if the pool runs out)."""
    order = rng.permutation(len(pool))
    used_items: dict[str, int] = {}
    used_room: dict[str, int] = {}
    chosen: list[GoalPredicate] = []
    for idx in order:
        if len(chosen) == want:
            break
        pred = pool[int(idx)]
        if pred.relation in STATE_RELATIONS:
            if pred.args[0] in present:
                chosen.append(pred)
            continue
        item, target = pred.args
        m = int(rng.integers(multiplicity[0], multiplicity[1] + 1))
        m = min(m, available.get(item, 0) - used_items.get(item, 0),
                room.get(target, 0) - used_room.get(target, 0))
        if m < 1:
            continue
        used_items[item] = used_items.get(item, 0) + m
        used_room[target] = used_room.get(target, 0) + m
        chosen.append(GoalPredicate(pred.relation, pred.args, m))
    return chosen
