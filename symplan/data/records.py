"""Episode and step rows and their Arrow schemas: the dataset format of docs/dataset.md.

The schemas are spelled out field by field (rather than inferred from the first rows) so that
every shard of a collection has exactly the same types, whatever its rows happen to hold, and so
that a reader can rely on the document without running symplan.
"""

from __future__ import annotations

from collections.abc import Sequence

import pyarrow as pa

from symplan.world.goals import Goal
from symplan.world.observation import Observation

SCHEMA_VERSION = "symplan-expert-dataset/1"

_STR_LIST = pa.list_(pa.string())
_VEC3 = pa.list_(pa.float32())

GOAL_PREDICATE = pa.struct([("relation", pa.string()), ("args", _STR_LIST),
                            ("count", pa.int32())])
NODE = pa.struct([("id", pa.string()), ("class_name", pa.string()), ("category", pa.string()),
                  ("states", _STR_LIST), ("center", _VEC3), ("size", _VEC3),
                  ("yaw", pa.float32())])
EDGE = pa.struct([("source", pa.string()), ("relation", pa.string()), ("target", pa.string())])

EPISODE_SCHEMA = pa.schema([
    ("episode_id", pa.string()),
    ("episode_index", pa.int64()),
    ("split", pa.string()),
    ("scene", pa.int32()),
    ("mode", pa.string()),
    ("seed", pa.int64()),
    ("goal", pa.string()),
    ("goal_predicates", pa.list_(GOAL_PREDICATE)),
    ("goal_units", pa.int32()),
    ("num_objects", pa.int32()),
    ("success", pa.bool_()),
    ("num_steps", pa.int32()),
    ("goal_progress", pa.float64()),
    ("expert_actions", _STR_LIST),
    ("oracle_plan", _STR_LIST),
    ("oracle_plan_length", pa.int32()),
    ("replans", pa.int32()),
    ("invalid_actions", pa.int32()),
    ("stop_reason", pa.string()),
])

STEP_SCHEMA = pa.schema([
    ("episode_id", pa.string()),
    ("episode_index", pa.int64()),
    ("step", pa.int32()),
    ("goal", pa.string()),
    ("agent_room", pa.string()),
    ("agent_place", pa.string()),
    ("agent_position", _VEC3),
    ("obs_nodes", pa.list_(NODE)),
    ("obs_edges", pa.list_(EDGE)),
    ("action_text", pa.string()),
    ("action_pddl", pa.string()),
    ("action_verb", pa.string()),
    ("action_objects", _STR_LIST),
    ("action_classes", _STR_LIST),
    ("history", _STR_LIST),
    ("valid", pa.bool_()),
    ("reward", pa.float32()),
    ("goal_progress", pa.float32()),
])


def episode_id(split: str, seed: int, index: int) -> str:
    return f"{split}-s{seed}-{index:07d}"


def observation_columns(obs: Observation, view: dict | None = None) -> dict:
    """The observation part of a step row: ``Observation.to_dict()``'s fields plus the
    agent's position. Nodes and edges are given as tuples of plain values in the order of
    the ``NODE`` and ``EDGE`` struct fields (``Node.fields``, ``Edge.fields``), which the Arrow
    conversion takes as it takes the dicts; made once per node object, they cost a shard
    nothing per step and, unlike dicts, the garbage collector need not scan them while a
    shard's rows pile up. ``view`` is accepted for callers that pass the dict form; the
    columns do not depend on it."""
    agent = next((n for n in obs.nodes if n.category == "agent"), None)
    position = (float(agent.center[0]), float(agent.center[1]), 0.0) if agent else (0.0,) * 3
    return {"agent_room": obs.agent_room, "agent_place": obs.agent_place,
            "agent_position": position, "obs_nodes": tuple(n.fields for n in obs.nodes),
            "obs_edges": tuple(e.fields for e in obs.edges)}


def goal_predicates(goal: Goal) -> list[dict]:
    return [{"relation": p.relation, "args": list(p.args), "count": p.count}
            for p in goal.predicates]


def table(rows: Sequence[dict], schema: pa.Schema) -> pa.Table:
    """Rows (dicts keyed by the schema's field names) as a table of exactly ``schema``.

    Built column by column: the same table as ``pa.Table.from_pylist``, in about two thirds
    of the time (that one first regroups the rows by key in Python). A field a row lacks is
    null, as with ``from_pylist``."""
    rows = list(rows)
    return pa.Table.from_arrays([pa.array([r.get(f.name) for r in rows], type=f.type)
                                 for f in schema], schema=schema)
