"""From one decision step (goal, history, partial observation) to padded tensors.

A ``StepInput`` is the neutral form both the Parquet rows (training) and the environment's
observations (evaluation) are converted into, so the policy sees the same features in both. The
``Featurizer`` turns it into token ids and node features (``EncodedStep``) and ``collate`` pads a
list of those into a ``Batch``, padding each segment only to the longest in the batch.

Layout of the sequence a policy reads: ``[goal tokens | history tokens | observation nodes]``, each
segment padded separately, so the nodes always sit at the end and the object head finds them
without a gather.
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field

import numpy as np
import torch

from learned.packing import PackedLayout, pack_layout
from learned.templates import PastAction, action_sentence, goal_text, history_text
from symplan.errors import InputError

IGNORE = -100  # target value that the losses skip (F.cross_entropy's ignore_index)
POSITION_DIM = 9  # centre (3), offset to the agent (3), bounding-box size (3)
DERIVED_STATES = ("held", "near")  # relations to the agent, appended to the state multi-hot


@dataclass(slots=True)
class Node:
    """One visible node of the observation graph (sequences as read: tuples or lists)."""

    id: str
    cls: str
    states: Sequence[str] = ()
    center: Sequence[float] = (0.0, 0.0, 0.0)
    size: Sequence[float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class StepInput:
    """Everything the policy may look at before choosing one action (plus the expert's choice)."""

    goal: str  # LID notation: "INSIDE(plate, dishwasher):2; CLOSE(dishwasher)"
    history: tuple[PastAction, ...]
    nodes: tuple[Node, ...]
    agent_position: Sequence[float] | None = None
    held: frozenset[str] = frozenset()
    near: frozenset[str] = frozenset()
    action_verb: str | None = None  # the expert's action, for training
    action_objects: tuple[str, ...] = ()
    history_offset: int = 0  # earlier actions left out of ``history`` (already out of view)


@dataclass
class Vocab:
    """The closed sets a policy predicts over or multi-hot encodes; saved with the policy."""

    verbs: list[str]
    verb_arity: list[int]  # how many objects each verb takes (walk: 1, putin: 2)
    states: list[str]  # node states, DERIVED_STATES last

    @property
    def max_arity(self) -> int:
        return max(self.verb_arity, default=0)

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict) -> Vocab:
        return cls(list(data["verbs"]), [int(a) for a in data["verb_arity"]], list(data["states"]))

    @classmethod
    def from_counts(cls, verb_arity: dict[str, int], states: Iterable[str]) -> Vocab:
        """Sorted, so two scans of the same data give the same vocabulary."""
        verbs = sorted(verb_arity)
        plain = sorted(set(states) - set(DERIVED_STATES))
        return cls(verbs, [verb_arity[v] for v in verbs], plain + list(DERIVED_STATES))


@dataclass(frozen=True)
class FeatureConfig:
    """Length limits: they bound the transformer's sequence and hence its cost."""

    history_window: int = 10  # most recent actions rendered as history
    max_goal_tokens: int = 96
    max_history_tokens: int = 128  # the oldest tokens are cut first
    max_nodes: int = 64  # the nodes farthest from the agent are dropped first
    max_name_tokens: int = 6
    use_history: bool = True
    # "sliding": the last ``history_window`` actions, one sentence ("A, B, C."), as LID reads it.
    # "blocks": every action since the start of the previous block of ``history_window // 2``
    # actions (between half the window and one less than the window once that many are done),
    # one sentence per action ("A. B. C."). Consecutive steps inside a block then read
    # histories that are token prefixes of one another, which is what lets a causal LM compute
    # a block's goal and history once for all its steps (``learned/packing.py``).
    history_mode: str = "sliding"

    def __post_init__(self) -> None:
        if self.history_mode not in HISTORY_MODES:
            raise InputError(f"unknown history mode {self.history_mode!r}; expected one of "
                             f"{', '.join(HISTORY_MODES)}", "--history-mode")

    @property
    def history_block(self) -> int:
        return max(1, self.history_window // 2)

    def history_start(self, done: int) -> int:
        """Index of the oldest of ``done`` past actions that a step reads."""
        if not self.use_history or self.history_window <= 0:
            return done
        if self.history_mode == "blocks":
            block = self.history_block
            return max(0, (done // block - 1) * block)
        return max(0, done - self.history_window)

    def history_text(self, actions: Sequence[PastAction], offset: int = 0) -> str:
        """The text of the actions a step reads, given the ``actions`` done so far after the
        first ``offset`` (which a caller may leave out once they are out of view)."""
        visible = actions[max(0, self.history_start(offset + len(actions)) - offset):]
        if self.history_mode == "blocks":
            return " ".join(action_sentence(a) + "." for a in visible)
        return history_text(visible)

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict) -> FeatureConfig:
        """Tolerates files written before a field existed (its default is the old behaviour)."""
        return cls(**data)


HISTORY_MODES = ("sliding", "blocks")


class TextEncoder:
    """Text -> token ids through a Hugging Face tokenizer, memoised.

    Goals, histories and class names repeat across steps, so a per-instance cache makes
    tokenisation nearly free after the first batches. It is picklable (DataLoader workers).
    """

    def __init__(self, tokenizer, cache_size: int = 200_000) -> None:
        self.tokenizer = tokenizer
        self.cache_size = cache_size
        self._cache: dict[str, list[int]] = {}

    @property
    def vocab_size(self) -> int:
        return len(self.tokenizer)

    def encode(self, text: str) -> list[int]:
        ids = self._cache.get(text)
        if ids is None:
            ids = list(self.tokenizer(text, add_special_tokens=False)["input_ids"])
            self._remember(text, ids)
        return ids

    def encode_many(self, texts: Sequence[str]) -> list[list[int]]:
        """``[encode(t) for t in texts]``, the texts not yet cached tokenised in one call.

        A fast (Rust) tokenizer is called through its backend, which is what ``tokenizer(text)``
        runs too, minus a millisecond of Python per call: the same ids (tested)."""
        missing = list(dict.fromkeys(t for t in texts if t not in self._cache))
        if missing:
            backend = getattr(self.tokenizer, "_tokenizer", None)
            if backend is not None and getattr(self.tokenizer, "is_fast", False):
                found = [e.ids for e in backend.encode_batch(missing, add_special_tokens=False)]
            else:
                found = self.tokenizer(missing, add_special_tokens=False)["input_ids"]
            for text, ids in zip(missing, found, strict=True):
                self._remember(text, list(ids))
        return [self._cache[t] if t in self._cache else self.encode(t) for t in texts]

    def _remember(self, text: str, ids: list[int]) -> None:
        if len(self._cache) >= self.cache_size:
            self._cache.clear()
        self._cache[text] = ids


@dataclass
class EncodedStep:
    goal_ids: list[int]
    history_ids: list[int]
    name_ids: list[list[int]]
    states: np.ndarray  # [nodes, states] float32 multi-hot
    positions: np.ndarray  # [nodes, POSITION_DIM] float32
    node_ids: list[str]
    verb: int = IGNORE
    objects: tuple[int, ...] = ()  # indices into node_ids, IGNORE where missing
    target_missing: bool = False  # the expert acted on a node that is not visible


class Featurizer:
    def __init__(self, text: TextEncoder, vocab: Vocab, config: FeatureConfig) -> None:
        self.text = text
        self.vocab = vocab
        self.config = config
        self._verb_index = {v: i for i, v in enumerate(vocab.verbs)}
        self._state_index = {s: i for i, s in enumerate(vocab.states)}
        self._goal_cache: dict[str, str] = {}
        self._name_cache: dict[str, list[int]] = {}

    def _goal(self, goal: str) -> str:
        sentence = self._goal_cache.get(goal)
        if sentence is None:
            sentence = goal_text(goal)
            self._goal_cache[goal] = sentence
        return sentence

    def _name(self, cls: str) -> list[int]:
        ids = self._name_cache.get(cls)
        if ids is None:
            ids = self.text.encode(cls.replace("_", " "))[: self.config.max_name_tokens] or [0]
            self._name_cache[cls] = ids
        return ids

    def _select_nodes(self, step: StepInput) -> list[Node]:
        nodes = list(step.nodes)
        if len(nodes) <= self.config.max_nodes:
            return nodes
        # A position may be an array (the env's): its truth value would be ambiguous.
        position = step.agent_position
        agent = np.asarray(position if position is not None and len(position)
                           else (0.0, 0.0, 0.0))
        # Keep held objects first, then the nearest; preserve the observation's order after.
        def priority(item: tuple[int, Node]) -> tuple[int, float]:
            n = item[1]
            distance = float(np.linalg.norm(np.asarray(n.center) - agent))
            return (0 if n.id in step.held else 1, distance)
        kept = sorted(enumerate(nodes), key=priority)[: self.config.max_nodes]
        return [n for _, n in sorted(kept, key=lambda item: item[0])]

    def encode_all(self, steps: Sequence[StepInput]) -> list[EncodedStep]:
        """``[encode(s) for s in steps]``, with the batch's new texts tokenised in one call."""
        cfg = self.config
        goals = [self._goal(s.goal) for s in steps]
        histories = [cfg.history_text(s.history, s.history_offset)
                     if cfg.use_history and s.history else None for s in steps]
        self.text.encode_many(goals + [h for h in histories if h is not None])
        return [self.encode(s, g, h) for s, g, h in zip(steps, goals, histories, strict=True)]

    def encode(self, step: StepInput, goal: str | None = None,
               history: str | None = None) -> EncodedStep:
        """``goal``/``history``: the step's goal sentence and history text, if already made."""
        cfg = self.config
        goal_ids = self.text.encode(goal or self._goal(step.goal))[: cfg.max_goal_tokens]
        history_ids: list[int] = []
        if cfg.use_history and step.history:
            if history is None:
                history = cfg.history_text(step.history, step.history_offset)
            history_ids = self.text.encode(history)[-cfg.max_history_tokens:]
        nodes = self._select_nodes(step)
        states = np.zeros((len(nodes), len(self.vocab.states)), dtype=np.float32)
        positions = np.zeros((len(nodes), POSITION_DIM), dtype=np.float32)
        held_col = self._state_index["held"]
        near_col = self._state_index["near"]
        name_ids = []
        for i, n in enumerate(nodes):
            name_ids.append(self._name(n.cls))
            for s in n.states:
                col = self._state_index.get(s.lower())
                if col is not None:
                    states[i, col] = 1.0
            if n.id in step.held:
                states[i, held_col] = 1.0
            if n.id in step.near:
                states[i, near_col] = 1.0
        if nodes:
            centers = np.asarray([n.center for n in nodes], dtype=np.float32)
            positions[:, 0:3] = centers
            if step.agent_position is not None:
                positions[:, 3:6] = centers - np.asarray(step.agent_position, dtype=np.float32)
            positions[:, 6:9] = np.asarray([n.size for n in nodes], dtype=np.float32)
            finite = np.isfinite(positions)
            if not finite.all():  # what np.nan_to_num(posinf=0, neginf=0) does, 20x cheaper
                positions[~finite] = 0.0
        node_ids = [n.id for n in nodes]
        encoded = EncodedStep(goal_ids, history_ids, name_ids, states, positions, node_ids)
        if step.action_verb is not None:
            verb = self._verb_index.get(step.action_verb.lower())
            if verb is None:
                raise InputError(f"action verb {step.action_verb!r} is not in the policy's "
                                 f"vocabulary {self.vocab.verbs}")
            encoded.verb = verb
            where = {nid: i for i, nid in enumerate(node_ids)}
            objects = [where.get(o, IGNORE) for o in step.action_objects]
            encoded.target_missing = any(o == IGNORE for o in objects)
            objects += [IGNORE] * (self.vocab.max_arity - len(objects))
            encoded.objects = tuple(objects[: self.vocab.max_arity])
        return encoded


@dataclass
class Batch:
    """Padded tensors for a batch of steps; masks are True where there is data."""

    goal_ids: torch.Tensor  # [B, G] long
    goal_mask: torch.Tensor  # [B, G] bool
    history_ids: torch.Tensor  # [B, H] long (H may be 0)
    history_mask: torch.Tensor  # [B, H] bool
    name_ids: torch.Tensor  # [B, N, T] long
    name_mask: torch.Tensor  # [B, N, T] bool
    states: torch.Tensor  # [B, N, S] float
    positions: torch.Tensor  # [B, N, POSITION_DIM] float
    node_mask: torch.Tensor  # [B, N] bool: the visible nodes
    verb: torch.Tensor  # [B] long targets (IGNORE if none)
    objects: torch.Tensor  # [B, max_arity] long targets (IGNORE if none)
    node_ids: list[list[str]] = field(default_factory=list)
    target_missing: int = 0  # steps whose expert action names a node that is not visible
    layout: PackedLayout | None = None  # steps sharing goal and history (``collate(pack=True)``)

    @property
    def size(self) -> int:
        return int(self.goal_ids.shape[0])

    def to(self, device: torch.device | str) -> Batch:
        moved = {k: (v.to(device) if isinstance(v, torch.Tensor) else v)
                 for k, v in self.__dict__.items()}
        return Batch(**moved)


def _pad_1d(rows: Sequence[Sequence[int]], pad: int = 0) -> tuple[np.ndarray, np.ndarray]:
    width = max((len(r) for r in rows), default=0)
    ids = np.full((len(rows), width), pad, dtype=np.int64)
    mask = np.zeros((len(rows), width), dtype=bool)
    for i, r in enumerate(rows):
        ids[i, : len(r)] = r
        mask[i, : len(r)] = True
    return ids, mask


def _fill_names(steps: Sequence[EncodedStep], name_ids: np.ndarray, name_mask: np.ndarray
                ) -> None:
    """``name_ids[i, j, :len(ids)] = ids`` for node ``j``'s name tokens in step ``i`` (and the
    mask), as one scatter over every token of the batch instead of one per node."""
    counts = [len(s.name_ids) for s in steps]
    names = [ids for s in steps for ids in s.name_ids]
    lengths = np.fromiter(map(len, names), dtype=np.int64, count=len(names))
    total = int(lengths.sum())
    if not total:
        return
    starts = np.cumsum(counts) - counts
    node_row = np.repeat(np.arange(len(steps)), counts)
    node_col = np.arange(len(names)) - np.repeat(starts, counts)
    token_node = np.repeat(np.arange(len(names)), lengths)
    token_pos = np.arange(total) - np.repeat(np.cumsum(lengths) - lengths, lengths)
    flat = np.fromiter(itertools.chain.from_iterable(names), dtype=np.int64, count=total)
    rows, cols = node_row[token_node], node_col[token_node]
    name_ids[rows, cols, token_pos] = flat
    name_mask[rows, cols, token_pos] = True


def collate(steps: Sequence[EncodedStep], n_states: int, max_arity: int,
            pack: bool = False) -> Batch:
    """Pad a list of encoded steps; every batch has at least one node slot.

    ``pack``: also record which consecutive steps share their goal and history prefix, so a
    causal backbone computes that prefix once (``learned/packing.py``); the tensors are the same.
    """
    b = len(steps)
    goal_ids, goal_mask = _pad_1d([s.goal_ids for s in steps])
    history_ids, history_mask = _pad_1d([s.history_ids for s in steps])
    n = max(1, max(len(s.node_ids) for s in steps))
    t = max(1, max((len(x) for s in steps for x in s.name_ids), default=1))
    name_ids = np.zeros((b, n, t), dtype=np.int64)
    name_mask = np.zeros((b, n, t), dtype=bool)
    states = np.zeros((b, n, n_states), dtype=np.float32)
    positions = np.zeros((b, n, POSITION_DIM), dtype=np.float32)
    node_mask = np.zeros((b, n), dtype=bool)
    verb = np.full((b,), IGNORE, dtype=np.int64)
    objects = np.full((b, max(1, max_arity)), IGNORE, dtype=np.int64)
    _fill_names(steps, name_ids, name_mask)
    for i, s in enumerate(steps):
        k = len(s.node_ids)
        if k:
            states[i, :k] = s.states
            positions[i, :k] = s.positions
        node_mask[i, :k] = True
        verb[i] = s.verb
        if s.objects:
            objects[i, : len(s.objects)] = s.objects
    return Batch(
        goal_ids=torch.from_numpy(goal_ids), goal_mask=torch.from_numpy(goal_mask),
        history_ids=torch.from_numpy(history_ids), history_mask=torch.from_numpy(history_mask),
        name_ids=torch.from_numpy(name_ids), name_mask=torch.from_numpy(name_mask),
        states=torch.from_numpy(states), positions=torch.from_numpy(positions),
        node_mask=torch.from_numpy(node_mask), verb=torch.from_numpy(verb),
        objects=torch.from_numpy(objects), node_ids=[s.node_ids for s in steps],
        target_missing=sum(s.target_missing for s in steps),
        layout=pack_layout([s.goal_ids for s in steps], [s.history_ids for s in steps])
        if pack else None)


AGENT_CATEGORY = "agent"
_ZERO3 = (0.0, 0.0, 0.0)
HOLD_RELATIONS = ("HOLDS_RH", "HOLDS_LH")


def _agent_flags(agent_id: str | None, edges: Iterable[tuple[str, str, str]]
                 ) -> tuple[frozenset[str], frozenset[str]]:
    """The ids the agent holds and is close to, from (source, relation, target) edges: both
    observation forms (dicts and the world's objects) read the agent's edges this way."""
    held, near = set(), set()
    if agent_id is not None:
        for source, relation, target in edges:
            if source == agent_id:
                other = target
            elif target == agent_id:
                other = source
            else:
                continue
            if relation in HOLD_RELATIONS:
                held.add(other)
            elif relation == "CLOSE":
                near.add(other)
    return frozenset(held), frozenset(near)


def step_from_view(goal: str, nodes: Sequence[dict], edges: Sequence[dict],
                   history: Iterable[PastAction], agent_position: Sequence[float] | None = None,
                   action_verb: str | None = None, action_objects: Sequence[str] = (),
                   history_offset: int = 0) -> StepInput:
    """The documented observation dicts (``Observation.to_dict()``, the ``obs_nodes`` and
    ``obs_edges`` columns) -> the policy's view.

    The agent's own node is not a node the policy can act on; it becomes the reference point of
    the positions instead, and its HOLDS/CLOSE edges become the ``held``/``near`` flags.
    """
    agent_id = None
    kept = []
    for n in nodes:
        if n.get("category") == AGENT_CATEGORY:
            agent_id = n["id"]
            if agent_position is None:
                agent_position = n.get("center")
            continue
        kept.append(Node(n["id"], n["class_name"], n.get("states") or (),
                         n.get("center") or _ZERO3, n.get("size") or _ZERO3))
    held, near = _agent_flags(agent_id, ((e["source"], e["relation"], e["target"])
                                         for e in edges))
    return StepInput(goal=goal, history=tuple(history), nodes=tuple(kept),
                     agent_position=agent_position, held=held, near=near,
                     action_verb=action_verb, action_objects=tuple(action_objects),
                     history_offset=history_offset)


WorldNodeCache = dict  # id(world node) -> (world node, its policy Node or None (the agent), centre)
NODE_CACHE_SIZE = 50_000


def step_from_observation(goal: str, observation, history: Iterable[PastAction],
                          agent_position: Sequence[float] | None = None,
                          cache: WorldNodeCache | None = None) -> StepInput:
    """``step_from_view`` on the world's ``Observation`` itself (``symplan.world.observation``:
    nodes with ``fields``, edges with ``source``/``relation``/``target``) instead of its dicts
    (``Observation.to_dict()``): the same step (tested), without the dicts that the env would
    build for it at every step.

    ``cache``: a dict kept across steps; the world hands out the same node objects for what
    did not change, so most of a step's nodes were converted at an earlier step. An entry
    keeps its world node alive, so its id cannot be reused meanwhile."""
    agent_id = None
    kept = []
    if cache is not None and len(cache) > NODE_CACHE_SIZE:
        cache.clear()
    for n in observation.nodes:
        entry = cache.get(id(n)) if cache is not None else None
        if entry is None or entry[0] is not n:
            node_id, cls, category, states, center, size, _ = n.fields
            policy_node = None if category == AGENT_CATEGORY else Node(
                node_id, cls, states or (), center or _ZERO3, size or _ZERO3)
            entry = (n, policy_node, center)
            if cache is not None:
                cache[id(n)] = entry
        if entry[1] is None:
            agent_id = n.id
            if agent_position is None:
                agent_position = entry[2]
            continue
        kept.append(entry[1])
    held, near = _agent_flags(agent_id, ((e.source, e.relation, e.target)
                                         for e in observation.edges))
    return StepInput(goal=goal, history=tuple(history), nodes=tuple(kept),
                     agent_position=agent_position, held=held, near=near)


def describe(step: StepInput) -> str:
    """A JSON line of what the policy sees, for debugging a dataset or a rollout."""
    return json.dumps({
        "goal": goal_text(step.goal),
        "history": history_text(step.history),
        "nodes": [f"{n.id}:{n.cls}{list(n.states)}" for n in step.nodes],
        "action": [step.action_verb, *step.action_objects],
    })
