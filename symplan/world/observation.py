"""The agent's partial view after each step, as a plain graph that serialises to JSON or Parquet.

What the agent sees (as in VirtualHome's partial graph): every room, the furniture of its current
room, the items there that are not inside a closed container, what it holds, and itself. Edges
relate visible nodes only: ``INSIDE`` (item in container, anything in its room), ``ON`` (item on a
surface), ``CLOSE`` (the agent and what it stands at, and the items there), ``HOLDS_RH`` /
``HOLDS_LH`` (agent holds an item in its right / left hand).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

AGENT_ID = "agent"
AGENT_CLASS = "character"


@dataclass(frozen=True)
class Node:
    id: str
    class_name: str
    category: str  # "room", "furniture", "item" or "agent"
    states: tuple[str, ...]  # OPEN/CLOSED for openables, ON/OFF for switchables
    center: tuple[float, float, float]
    size: tuple[float, float, float]
    yaw: float = 0.0

    @cached_property
    def fields(self) -> tuple:
        """The fields as plain values in ``to_dict`` order (floats, tuples for lists), made
        once per node: the world reuses node objects, and a tuple of plain values is what a
        Parquet struct column takes without the garbage collector ever having to track it."""
        return (self.id, self.class_name, self.category, tuple(self.states),
                tuple(float(v) for v in self.center), tuple(float(v) for v in self.size),
                float(self.yaw))


@dataclass(frozen=True)
class Edge:
    source: str
    relation: str  # INSIDE, ON, CLOSE, HOLDS_RH, HOLDS_LH
    target: str

    @cached_property
    def fields(self) -> tuple[str, str, str]:
        """(source, relation, target), made once per edge object (see ``Node.fields``)."""
        return (self.source, self.relation, self.target)


@dataclass(frozen=True)
class Observation:
    agent_room: str
    agent_place: str  # the room or furniture id the agent is at
    nodes: tuple[Node, ...]
    edges: tuple[Edge, ...]

    def node(self, node_id: str) -> Node:
        for n in self.nodes:
            if n.id == node_id:
                return n
        raise KeyError(node_id)

    def ids(self) -> set[str]:
        return {n.id for n in self.nodes}

    def has_edge(self, source: str, relation: str, target: str) -> bool:
        return Edge(source, relation, target) in self.edges

    def to_dict(self) -> dict:
        """Only str, float and lists of them: what ``json.dumps`` and a Parquet struct column take.

        Node fields: id, class_name, category, states (list of str), center and size (lists of
        3 floats), yaw; edge fields: source, relation, target.
        """
        return {
            "agent_room": self.agent_room,
            "agent_place": self.agent_place,
            "nodes": [_node_dict(n) for n in self.nodes],
            "edges": [{"source": e.source, "relation": e.relation, "target": e.target}
                      for e in self.edges],
        }

    @classmethod
    def from_dict(cls, data: dict) -> Observation:
        nodes = tuple(Node(n["id"], n["class_name"], n["category"], tuple(n["states"]),
                           tuple(n["center"]), tuple(n["size"]), float(n.get("yaw", 0.0)))
                      for n in data["nodes"])
        edges = tuple(Edge(e["source"], e["relation"], e["target"]) for e in data["edges"])
        return cls(data["agent_room"], data["agent_place"], nodes, edges)


def _node_dict(n: Node) -> dict:
    return {"id": n.id, "class_name": n.class_name, "category": n.category,
            "states": list(n.states), "center": [float(v) for v in n.center],
            "size": [float(v) for v in n.size], "yaw": float(n.yaw)}
