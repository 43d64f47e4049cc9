"""Household tasks (layout, placement seed, mode, goal) as values and files, and the splits.

A task is fully reproducible from its fields: the layout and the placement seed and mode give the
initial state (``HouseholdWorld.initial_state``), the goal text the goal. Task files are JSON
(one object) or JSON Lines (one task per line):

    {"scene": 3, "seed": 7, "mode": "normal",
     "goal": "INSIDE(plate, dishwasher):2; CLOSE(dishwasher)"}

A split (``splits.json``) says which pool, placement mode, layouts and seed range its tasks come
from. Task ``i`` of a split is drawn from ``default_rng([seed, crc32(split), i])``, so any episode
of a large collection can be regenerated alone, in any order, on any worker.
"""

from __future__ import annotations

import json
import zlib
from collections import Counter
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from symplan.atomic import write_text_atomic
from symplan.errors import InputError, MissingFileError
from symplan.world.catalogue import Catalogue, load_catalogue
from symplan.world.datafiles import HOUSEHOLD_DIR, FieldChecker, read_json
from symplan.world.goals import Goal, GoalPredicate, load_pools, parse_goal, sample_goal
from symplan.world.placement import MODES
from symplan.world.scene import load_scene
from symplan.world.scripted import scripted_plan_fits
from symplan.world.simulator import HouseholdWorld
from symplan.world.state import WorldState

SPLITS_SCHEMA = "symplan-household-splits/1"
TASK_FIELDS = {"scene", "seed", "mode", "goal", "objects", "split"}
GOAL_STREAM = 1  # the goal rng of a task is default_rng([seed, GOAL_STREAM])


@dataclass(frozen=True)
class HouseholdTask:
    scene: int | str  # a layout index, or the path of a layout file
    seed: int
    goal: str
    mode: str = "normal"
    objects: int | None = None  # number of items; None: the catalogue's per-class counts
    split: str | None = None

    def to_dict(self) -> dict:
        return {k: v for k, v in asdict(self).items() if v is not None}


@dataclass(frozen=True)
class Split:
    name: str
    pool: str
    mode: str
    scenes: tuple[int, ...]
    seeds: tuple[int, int]  # [start, stop)
    predicates: tuple[int, int]
    multiplicity: tuple[int, int]
    # Redraw goals whose scripted plan (an upper bound on the shortest) is longer than this.
    max_plan_length: int | None = None


def load_splits(root: str | Path = HOUSEHOLD_DIR) -> dict[str, Split]:
    path = Path(root) / "splits.json"
    data, text = read_json(path)
    top = FieldChecker(path, text, "splits")
    if not isinstance(data, dict) or top.get(data, "schema", "str") != SPLITS_SCHEMA:
        raise top.error("schema", f"expected \"{SPLITS_SCHEMA}\"")
    pools = load_pools(root)
    splits = {}
    for name, entry in top.get(data, "splits", "object").items():
        check = FieldChecker(path, text, f"split '{name}'", anchor=f'"{name}"')
        if not isinstance(entry, dict):
            raise check.error(None, "expected an object")
        check.reject_unknown(entry, {"pool", "mode", "scenes", "seeds", "predicates",
                                     "multiplicity", "max_plan_length"})
        pool = check.get(entry, "pool", "str")
        if pool not in pools:
            raise check.error("pool", f"unknown pool '{pool}' (have {', '.join(pools)})")
        mode = check.get(entry, "mode", "str")
        if mode not in MODES:
            raise check.error("mode", f"expected one of {', '.join(MODES)}")
        pairs = {}
        for key in ("seeds", "predicates", "multiplicity"):
            v = check.get(entry, key, "list")
            if len(v) != 2 or not all(isinstance(x, int) for x in v) or not 0 <= v[0] <= v[1]:
                raise check.error(key, f"expected [low, high] integers, got {v}")
            pairs[key] = (v[0], v[1])
        if pairs["seeds"][0] == pairs["seeds"][1] or pairs["predicates"][0] < 1 \
                or pairs["multiplicity"][0] < 1:
            raise check.error(None, "empty seed range, or predicates/multiplicity below 1")
        scenes = check.get(entry, "scenes", "list")
        if not scenes or not all(isinstance(s, int) for s in scenes):
            raise check.error("scenes", "expected a non-empty list of scene indices")
        max_len = check.get(entry, "max_plan_length", "posint", None)
        splits[name] = Split(name, pool, mode, tuple(scenes), pairs["seeds"],
                             pairs["predicates"], pairs["multiplicity"], max_len)
    return splits


def task_from_dict(data: object, file: str | None = None, line: int | None = None
                   ) -> HouseholdTask:
    def error(message: str) -> InputError:
        return InputError(message, file=file or "<task>", line=line)

    if not isinstance(data, dict):
        raise error("a task is a JSON object with scene, seed and goal")
    unknown = set(data) - TASK_FIELDS
    if unknown:
        raise error(f"unknown task field '{sorted(unknown)[0]}' "
                    f"(expected {', '.join(sorted(TASK_FIELDS))})")
    for key in ("scene", "seed", "goal"):
        if key not in data:
            raise error(f"task field '{key}' is missing")
    if not isinstance(data["scene"], (int, str)) or isinstance(data["scene"], bool):
        raise error(f"task field 'scene': expected a scene index or a layout file, "
                    f"got {data['scene']!r}")
    if not isinstance(data["seed"], int) or isinstance(data["seed"], bool) or data["seed"] < 0:
        raise error(f"task field 'seed': expected an integer >= 0, got {data['seed']!r}")
    if not isinstance(data["goal"], str):
        raise error("task field 'goal': expected goal text")
    mode = data.get("mode", "normal")
    if mode not in MODES:
        raise error(f"task field 'mode': expected one of {', '.join(MODES)}, got {mode!r}")
    objects = data.get("objects")
    if objects is not None and (not isinstance(objects, int) or objects < 0):
        raise error(f"task field 'objects': expected an integer >= 0, got {objects!r}")
    parse_goal(data["goal"], file=file, line=line)  # fail here, with the column, not later
    return HouseholdTask(data["scene"], data["seed"], data["goal"], mode, objects,
                         data.get("split"))


def load_tasks(path: str | Path) -> list[HouseholdTask]:
    """The tasks of a ``.json`` (one task, or a list) or ``.jsonl`` (one per line) file."""
    path = Path(path)
    if path.suffix == ".jsonl":
        try:
            lines = path.read_text(encoding="utf-8").splitlines()
        except FileNotFoundError:
            raise MissingFileError(path) from None
        except OSError as err:
            raise MissingFileError(path, err.strerror or "cannot be read") from None
        tasks = []
        for n, text in enumerate(lines, 1):
            if not text.strip():
                continue
            try:
                data = json.loads(text)
            except json.JSONDecodeError as err:
                raise InputError(f"invalid JSON: {err.msg}", file=str(path), line=n,
                                 column=err.colno) from None
            tasks.append(task_from_dict(data, str(path), n))
        return tasks
    data, _ = read_json(path)
    entries = data if isinstance(data, list) else [data]
    return [task_from_dict(d, str(path)) for d in entries]


def save_tasks(path: str | Path, tasks: list[HouseholdTask]) -> None:
    """Write tasks atomically: JSON Lines for ``.jsonl``, else one JSON object (or a list)."""
    path = Path(path)
    if path.suffix == ".jsonl":
        text = "".join(json.dumps(t.to_dict()) + "\n" for t in tasks)
    else:
        value = tasks[0].to_dict() if len(tasks) == 1 else [t.to_dict() for t in tasks]
        text = json.dumps(value, indent=2) + "\n"
    write_text_atomic(path, text)


class TaskSampler:
    """Draws tasks of the splits; keeps one ``HouseholdWorld`` per layout, so draws are cheap."""

    def __init__(self, root: str | Path = HOUSEHOLD_DIR, catalogue: Catalogue | None = None
                 ) -> None:
        self.root = Path(root)
        self.catalogue = catalogue or load_catalogue(self.root)
        self.splits = load_splits(self.root)
        self.pools = load_pools(self.root)
        self._worlds: dict[int | str, HouseholdWorld] = {}
        # The last initial state built: drawing a task builds it (the goal is drawn from it)
        # and ``initial_state`` of that task, right after in ``env.reset``, needs it again.
        self._last_state: tuple[tuple, WorldState] | None = None

    def world(self, scene: int | str) -> HouseholdWorld:
        if scene not in self._worlds:
            self._worlds[scene] = HouseholdWorld(load_scene(scene, self.root, self.catalogue),
                                                 self.root)
        return self._worlds[scene]

    def prepare(self, split: str) -> None:
        """Load every layout ``split`` draws from now: processes forked afterwards (rollout
        workers) then share them instead of each loading its own."""
        for scene in self.split(split).scenes:
            self.world(scene)

    def split(self, name: str) -> Split:
        if name not in self.splits:
            raise InputError(f"unknown split '{name}' (have {', '.join(self.splits)})")
        return self.splits[name]

    def task(self, split: str, index: int, seed: int = 0) -> HouseholdTask:
        """Task ``index`` of ``split`` in the collection with ``seed``: the same on every call."""
        stream = zlib.crc32(split.encode())
        return self.sample(split, np.random.default_rng([seed, stream, index]))

    def sample(self, split: str, rng: np.random.Generator) -> HouseholdTask:
        s = self.split(split)
        scene = s.scenes[int(rng.integers(len(s.scenes)))]
        placement_seed = int(rng.integers(s.seeds[0], s.seeds[1]))
        return self.task_for(split, scene, placement_seed)

    def task_for(self, split: str, scene: int, seed: int, objects: int | None = None
                 ) -> HouseholdTask:
        """The task of ``split`` on this layout and placement seed; the goal is drawn from it."""
        s = self.split(split)
        world = self.world(scene)
        state = self._initial_state(world, scene, seed, s.mode, objects)
        goal = self.sample_goal(world, state, self.pools[s.pool], s.predicates, s.multiplicity,
                                np.random.default_rng([seed, GOAL_STREAM]), s.max_plan_length)
        return HouseholdTask(scene, seed, str(goal), s.mode, objects, split)

    @staticmethod
    def sample_goal(world: HouseholdWorld, state: WorldState, pool: tuple[GoalPredicate, ...],
                    predicates: tuple[int, int], multiplicity: tuple[int, int],
                    rng: np.random.Generator, max_plan_length: int | None = None) -> Goal:
        """A goal from ``pool`` that this state's items and the layout's targets can satisfy,
        that does not hold yet, and (with ``max_plan_length``) whose scripted plan is that short."""
        available = Counter(cls for _, cls in state.items)
        present = {f.cls.name for f in world.scene.furniture}
        room = {}
        for cls in present:
            piece = world.scene.first_of_class(cls)
            if piece is not None and piece.cls.is_holder:
                room[cls] = piece.capacity

        def reject(goal: Goal) -> bool:
            if world.is_goal(state, goal):
                return True
            return max_plan_length is not None and \
                not scripted_plan_fits(world, state, goal, max_plan_length)

        return sample_goal(pool, rng, predicates, multiplicity, available, room, present,
                           satisfied=reject)

    def initial_state(self, task: HouseholdTask) -> tuple[HouseholdWorld, WorldState, Goal]:
        """The world, initial state and parsed goal a task stands for."""
        world = self.world(task.scene)
        goal = parse_goal(task.goal)
        return world, self._initial_state(world, task.scene, task.seed, task.mode,
                                          task.objects), goal

    def _initial_state(self, world: HouseholdWorld, scene: int | str, seed: int, mode: str,
                       objects: int | None) -> WorldState:
        key = (scene, seed, mode, objects)
        if self._last_state is None or self._last_state[0] != key:
            self._last_state = (key, world.initial_state(seed, mode, objects))
        return self._last_state[1]
