"""The household world as a Gymnasium environment: partial observations in, text actions out.

One episode is one task (layout, placement, goal). ``reset(seed=, options={"task": ...,
"split": ...})`` starts it: ``options["task"]`` is a ``HouseholdTask``, a task dict (``{"scene":
3, "seed": 7, "goal": "INSIDE(plate, sink)"}``) or an index into the split's task stream;
without it a task of ``options["split"]`` (default: the env's split) is drawn from the env's
seeded generator. ``step(action)`` takes an action as text, short (``"(grab plate_1)"``) or full
(``"(grab plate_1 cabinet_2 right)"``); an action the world refuses is a failed step (state
unchanged, reward 0, ``info["action_valid"] = False`` and the reason), never an exception.

Observation (a ``spaces.Dict``):

- ``goal``: the goal text (``spaces.Text``);
- ``graph``: a ``spaces.Graph`` whose nodes are the visible objects with ``NODE_FEATURES``
  float features (category one-hot, OPEN/CLOSED/ON/OFF flags, centre xyz, size xyz, yaw) and
  whose edges are the relations among them (``EDGE_RELATIONS`` index), in ``node_ids`` order;
- ``node_ids``, ``node_classes``: the nodes' ids and class names (``spaces.Sequence`` of Text);
- ``agent_position``: x, y, z in metres.

``info`` holds ``success``, ``goal_progress`` (fraction of goal units satisfied),
``observation`` (the same view as a plain dict, ``Observation.to_dict()``), ``action_valid``,
``reason`` (why an action failed, else ""), ``action`` (the executed full action) and ``task``.
The reward is the change in goal progress, so an episode's rewards sum to its final progress.
"""

from __future__ import annotations

import string
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from symplan.world.datafiles import HOUSEHOLD_DIR
from symplan.world.goals import Goal
from symplan.world.observation import Node, Observation
from symplan.world.simulator import HouseholdWorld, InfeasibleAction, action_text
from symplan.world.state import WorldState
from symplan.world.tasks import HouseholdTask, TaskSampler, task_from_dict

ENV_ID = "symplan/Household-v0"
MAX_STEPS = 70
CATEGORIES = ("room", "furniture", "item", "agent")
STATE_FLAGS = ("OPEN", "CLOSED", "ON", "OFF")
EDGE_RELATIONS = ("INSIDE", "ON", "CLOSE", "HOLDS_RH", "HOLDS_LH")
NODE_FEATURES = len(CATEGORIES) + len(STATE_FLAGS) + 7  # + centre(3), size(3), yaw
ID_CHARSET = string.ascii_lowercase + string.digits + "_"
GOAL_CHARSET = string.ascii_letters + string.digits + "(),:; _"
ACTION_CHARSET = string.ascii_letters + string.digits + "() _-"
MAX_TEXT = 1024
NODE_CACHE_SIZE = 50_000  # encoded nodes an env keeps (see _cached)
BOUND = 1000.0  # metres: the bound of every coordinate and size feature (layouts are far smaller)


_CATEGORY_FLAGS = {c: tuple(float(c == k) for k in CATEGORIES) for c in CATEGORIES}
_STATE_INDEX = {s: k for k, s in enumerate(STATE_FLAGS)}
_RELATION_INDEX = {r: k for k, r in enumerate(EDGE_RELATIONS)}


NodeCache = dict  # id(node) -> (node, its encoded form): see encode_observation


def _cached(cache: NodeCache | None, nodes: tuple[Node, ...], build) -> list:
    """``build(node)`` for every node, remembered per node object. The world hands out the
    same node objects for what has not changed (``HouseholdWorld.observe``), so most nodes of a
    step were encoded at an earlier step. An entry keeps its node alive, so the id cannot be
    reused meanwhile."""
    if cache is None:
        return [build(n) for n in nodes]
    if len(cache) > NODE_CACHE_SIZE:
        cache.clear()
    out = []
    get = cache.get
    for n in nodes:
        entry = get(id(n))
        if entry is None or entry[0] is not n:
            entry = cache[id(n)] = (n, build(n))
        out.append(entry[1])
    return out


def _feature_row(n: Node) -> bytes:
    """The node's feature row as float32 bytes: a step's matrix is then one join away."""
    flags = [0.0] * len(STATE_FLAGS)
    for s in n.states:
        if s in _STATE_INDEX:
            flags[_STATE_INDEX[s]] = 1.0
    row = (*_CATEGORY_FLAGS[n.category], *flags, *n.center, *n.size, n.yaw)
    return np.array(row, dtype=np.float32).tobytes()


def encode_observation(obs: Observation, goal_text: str, cache: NodeCache | None = None
                       ) -> dict[str, Any]:
    """The Gymnasium form of an observation (see the module docstring). ``cache``: a dict
    the caller keeps across steps to reuse the feature rows of unchanged nodes."""
    nodes = obs.nodes
    index = {n.id: k for k, n in enumerate(nodes)}
    rows = b"".join(_cached(cache, nodes, _feature_row))
    feats = np.frombuffer(bytearray(rows), dtype=np.float32).reshape(len(nodes), NODE_FEATURES)
    links, kinds = [], []
    for e in obs.edges:
        source, target = index.get(e.source), index.get(e.target)
        if source is not None and target is not None:
            links += (source, target)
            kinds.append(_RELATION_INDEX[e.relation])
    links = np.array(links, dtype=np.int64).reshape(-1, 2)
    kinds = np.array(kinds, dtype=np.int64)
    return {
        "goal": goal_text,
        "graph": spaces.GraphInstance(feats, kinds, links),
        "node_ids": tuple(index),
        "node_classes": tuple(n.class_name for n in nodes),
        "agent_position": agent_position(obs),
    }


def agent_position(obs: Observation) -> np.ndarray:
    """The observation's ``agent_position``: the agent node's x, y and 0, float32."""
    agent = next((n.center for n in obs.nodes if n.category == "agent"), (0.0, 0.0, 0.0))
    return np.array([agent[0], agent[1], 0.0], dtype=np.float32)


def _copied(obs: dict[str, Any]) -> dict[str, Any]:
    """A copy of an ``encode_observation`` result that shares no mutable array with it."""
    graph = obs["graph"]
    return {**obs, "graph": spaces.GraphInstance(graph.nodes.copy(), graph.edges.copy(),
                                                 graph.edge_links.copy()),
            "agent_position": obs["agent_position"].copy()}


def observation_dict(obs: Observation) -> dict[str, Any]:
    """The same dict as ``Observation.to_dict()``, built field by field: ``dataclasses.asdict``
    deep-copies every value and would cost more than the whole step. Every call returns new
    dicts and lists (a caller may change them)."""
    nodes = [{"id": i, "class_name": c, "category": k, "states": list(st), "center": list(xyz),
              "size": list(size), "yaw": yaw}
             for i, c, k, st, xyz, size, yaw in (n.fields for n in obs.nodes)]
    return {
        "agent_room": obs.agent_room,
        "agent_place": obs.agent_place,
        "nodes": nodes,
        "edges": [{"source": e.source, "relation": e.relation, "target": e.target}
                  for e in obs.edges],
    }


class HouseholdEnv(gym.Env):
    metadata = {"render_modes": ["ansi"], "render_fps": 4}

    def __init__(self, split: str = "train", max_steps: int = MAX_STEPS,
                 root: str | Path = HOUSEHOLD_DIR, sampler: TaskSampler | None = None,
                 render_mode: str | None = None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}")
        self.sampler = sampler or TaskSampler(root)
        self.sampler.split(split)  # unknown split: InputError now, not at reset
        self.split = split
        self.max_steps = max_steps
        self.render_mode = render_mode
        box = spaces.Box(-BOUND, BOUND, shape=(NODE_FEATURES,), dtype=np.float32)
        self.observation_space = spaces.Dict({
            "goal": spaces.Text(MAX_TEXT, min_length=0, charset=GOAL_CHARSET),
            "graph": spaces.Graph(node_space=box, edge_space=spaces.Discrete(len(EDGE_RELATIONS))),
            "node_ids": spaces.Sequence(spaces.Text(64, min_length=1, charset=ID_CHARSET)),
            "node_classes": spaces.Sequence(spaces.Text(64, min_length=1, charset=ID_CHARSET)),
            "agent_position": spaces.Box(-BOUND, BOUND, shape=(3,), dtype=np.float32),
        })
        self.action_space = spaces.Text(128, min_length=1, charset=ACTION_CHARSET)
        self.task: HouseholdTask | None = None
        self.world: HouseholdWorld | None = None
        self.state: WorldState | None = None
        self.goal: Goal | None = None
        self.goal_text = ""
        self.observation: Observation | None = None
        self.steps = 0
        self.progress = 0.0
        # Node feature rows, reused across steps and episodes.
        self._node_cache: NodeCache = {}
        # The current observation in Gymnasium form (None: not built since the state moved)
        # and whether the goal holds, kept for the steps that change nothing; callers get
        # copies (they may change what they get).
        self._obs: dict[str, Any] | None = None
        self._success = False

    # ------------------------------------------------------------------ API
    def reset(self, *, seed: int | None = None, options: dict | None = None
              ) -> tuple[dict, dict]:
        super().reset(seed=seed)
        options = options or {}
        split = options.get("split", self.split)
        self.task = self._resolve_task(options.get("task"), split)
        self._task_dict = self.task.to_dict()
        self.world, self.state, self.goal = self.sampler.initial_state(self.task)
        self.goal_text = str(self.goal)
        self.steps = 0
        self.progress = self.world.goal_progress(self.state, self.goal)
        self.observation = self.world.observe(self.state)
        self._success = success = self.world.is_goal(self.state, self.goal)
        self._obs = encode_observation(self.observation, self.goal_text, self._node_cache)
        return _copied(self._obs), self._info(success, True, "", "")

    def step(self, action: Any) -> tuple[dict, float, bool, bool, dict]:
        before = self.progress
        valid, reason, executed, terminated, truncated = self._advance(action)
        if self._obs is None:
            self._obs = encode_observation(self.observation, self.goal_text, self._node_cache)
        info = self._info(self._success, valid, reason, executed)
        return (_copied(self._obs), self.progress - before, terminated, truncated, info)

    def advance(self, action: Any) -> tuple[bool, bool, bool]:
        """``step`` without building what it returns: ``(action_valid, terminated,
        truncated)``, the rest read off the env (``observation``, ``progress``, ``success``,
        ``steps``). The same transition as ``step`` (tested). For a caller that reads the
        world's ``Observation`` itself, as the policy evaluation does
        (``learned/evaluate.py``): the Gymnasium observation and the info dict, which it
        would not read, cost two thirds as much as the world's own work of a step."""
        valid, _, _, terminated, truncated = self._advance(action)
        return valid, terminated, truncated

    @property
    def success(self) -> bool:
        """Whether the goal holds in the current state."""
        return self._success

    @property
    def agent_position(self) -> np.ndarray:
        """The current observation's ``agent_position`` (see the module docstring)."""
        return agent_position(self.observation)

    def _advance(self, action: Any) -> tuple[bool, str, str, bool, bool]:
        """Apply ``action``: (valid, reason, executed, terminated, truncated). A state change
        leaves the Gymnasium observation to ``step`` (``_obs`` None until it is built)."""
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        valid, reason, executed = True, "", ""
        try:
            full = self.world.complete(self.state, action if not isinstance(action, bytes)
                                       else action.decode())
            self.state = self.world.apply(self.state, full)
            executed = action_text(full)
        except InfeasibleAction as err:
            valid, reason = False, err.reason
        self.steps += 1
        if valid:
            counts = self.world.goal_counts(self.state, self.goal)
            units = self.goal.units
            self.progress = sum(counts) / units if units else 1.0
            self._success = all(n == p.count
                                for n, p in zip(counts, self.goal.predicates, strict=True))
            self.observation = self.world.observe(self.state)
            self._obs = None
        # else: a refused action left the state as it was, and with it the goal's progress and
        # the observation (states are values): nothing to recompute.
        success = self._success
        return valid, reason, executed, success, not success and self.steps >= self.max_steps

    def render(self) -> str | None:
        if self.render_mode != "ansi" or self.observation is None:
            return None
        obs = self.observation
        lines = [f"goal: {self.goal_text}  progress: {self.progress:.2f}  step: {self.steps}",
                 f"agent at {obs.agent_place} in {obs.agent_room}"]
        for n in obs.nodes:
            if n.category in ("furniture", "item"):
                states = f" [{' '.join(n.states)}]" if n.states else ""
                lines.append(f"  {n.id}{states}")
        lines.extend(f"  {e.source} {e.relation} {e.target}" for e in obs.edges
                     if e.relation != "INSIDE" or not self.world.scene.is_room(e.target))
        return "\n".join(lines)

    # -------------------------------------------------------------- helpers
    def _resolve_task(self, task: Any, split: str) -> HouseholdTask:
        if isinstance(task, HouseholdTask):
            return task
        if isinstance(task, dict):
            return task_from_dict(task)
        if isinstance(task, (int, np.integer)) and not isinstance(task, bool):
            return self.sampler.task(split, int(task))
        if task is not None:
            raise TypeError("options['task'] must be a HouseholdTask, a task dict or an index, "
                            f"got {type(task).__name__}")
        return self.sampler.sample(split, self.np_random)

    def _info(self, success: bool, valid: bool, reason: str, executed: str) -> dict:
        return {
            "success": success,
            "goal_progress": self.progress,
            "observation": observation_dict(self.observation),
            "action_valid": valid,
            "reason": reason,
            "action": executed,
            "task": dict(self._task_dict),
            "step": self.steps,
        }
