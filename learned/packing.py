"""Computing the shared goal and history of many decision steps once, exactly, in a causal LM.

A step's sequence is ``[goal | history | observation nodes]``. In a causal model (GPT-2) a
token's output depends only on the tokens before it, so steps whose goals are equal and whose
histories are token prefixes of one another share the outputs *and* the attention keys and
values of that common prefix. One forward of the compact GPT-2 (``learned/gpt2.py``), whose
tokens are a flat list and whose attention is given per group of queries, then gives every
step exactly what its own forward pass would have given. It has two attention blocks:

1. **prefix**: one row per *unit* (steps sharing a goal and a history that extends theirs),
   ``[goal | the unit's longest history]``, causal as usual;
2. **suffix**: one row per step, its observation nodes as queries, seeing the unit's prefix up
   to the end of *its own* history and its own earlier nodes, with position ids continuing
   where its own history ends.

Only real tokens go through the linear layers: nothing is padded but the attention rows.

The context vector is then the mean over the prefix outputs the step would see plus its node
outputs. Within one episode every step shares the goal, and with ``history_mode="blocks"``
(``learned/features.py``) the steps of a block share the history too, so training on batches of
consecutive steps and evaluating with a per-episode cache of the prefix (``PrefixCache``) compute
the goal once per episode and each history action about once, instead of once per step.

Only for causal backbones the compact forward reproduces (a Hugging Face ``GPT2Model``): a
bidirectional model (BERT/MiniLM) lets the goal attend to the observation, so nothing is shared
and ``learned/lid.py`` keeps the Hugging Face per-step forward for it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
from torch import nn

from learned.gpt2 import GPT2Shape, Past, TokenGraph, causal_block, forward


def is_causal(backbone: nn.Module) -> bool:
    """A backbone whose goal and history can be shared: one the compact GPT-2 reproduces."""
    return GPT2Shape.of(backbone) is not None


@dataclass
class PackedLayout:
    """Which steps of a batch share a prefix: ``unit[i]`` is step i's unit, ``history[i]`` how
    many of the unit's history tokens it reads."""

    goal_ids: list[list[int]]  # per unit
    history_ids: list[list[int]]  # per unit: the longest history among its steps
    unit: list[int]  # per step
    history: list[int]  # per step

    @property
    def units(self) -> int:
        return len(self.goal_ids)


def pack_layout(goal_ids: Sequence[Sequence[int]], history_ids: Sequence[Sequence[int]]
                ) -> PackedLayout:
    """Group consecutive steps whose goal is equal and whose histories are prefixes of one
    another (the steps of an episode's block, in data order); any other step starts a unit.

    Decided on token ids alone, so sharing is exact whatever produced them (a truncated or
    sliding history simply shares less).
    """
    layout = PackedLayout([], [], [], [])
    for goal, history in zip(goal_ids, history_ids, strict=True):
        goal, history = list(goal), list(history)
        if layout.units:
            u = layout.units - 1
            ug, uh = layout.goal_ids[u], layout.history_ids[u]
            n = min(len(uh), len(history))
            if ug == goal and uh[:n] == history[:n]:
                if len(history) > len(uh):
                    layout.history_ids[u] = history
                layout.unit.append(u)
                layout.history.append(len(history))
                continue
        layout.goal_ids.append(goal)
        layout.history_ids.append(history)
        layout.unit.append(layout.units - 1)
        layout.history.append(len(history))
    return layout


# -- flat tokens ------------------------------------------------------------------------------
def _flat_index(mask: torch.Tensor, offset: int) -> torch.Tensor:
    """``[R, L]``: each real slot's place in ``x[mask]`` (row-major), plus ``offset``; 0 for
    padding. Masks here are front-aligned: a row's real slots come first."""
    index = mask.reshape(-1).cumsum(0).view(mask.shape) - 1 + offset
    return torch.where(mask, index, torch.zeros_like(index))


def _concat(parts: Sequence[tuple[torch.Tensor, torch.Tensor]]
            ) -> tuple[torch.Tensor, torch.Tensor]:
    """Row-wise concatenation of front-aligned index lists ``(index [R, L_i], length [R])``:
    ``(index [R, L], length [R])``, each row's parts one after another without gaps."""
    lengths = torch.stack([n for _, n in parts]).sum(0)
    rows = lengths.shape[0]
    width = int(lengths.max()) if rows else 0
    out = torch.zeros(rows, width + 1, dtype=torch.long, device=lengths.device)
    offset = torch.zeros_like(lengths)
    for index, n in parts:
        slot = torch.arange(index.shape[1], device=index.device).expand(rows, -1)
        place = torch.where(slot < n[:, None], offset[:, None] + slot, torch.full_like(slot, width))
        out.scatter_(1, place, index)
        offset = offset + n
    return out[:, :width], lengths


def packed_forward(backbone: nn.Module, goal: torch.Tensor, goal_mask: torch.Tensor,
                   history: torch.Tensor | None, history_mask: torch.Tensor | None,
                   nodes: torch.Tensor, node_mask: torch.Tensor, layout: PackedLayout | None
                   ) -> tuple[torch.Tensor, torch.Tensor]:
    """``(context [S, d], node outputs [S, N, d])`` for the steps of ``layout`` (None: every step
    its own unit), equal to the per-step forward of ``[goal | history | nodes]`` with masked
    mean pooling.

    ``goal``/``history`` are per-step embeddings ``[S, G|H, d]`` (a unit's rows are taken from
    its step with the longest history); ``nodes`` ``[S, N, d]`` with ``node_mask`` (each step's
    real nodes first).
    """
    shape = GPT2Shape.of(backbone)
    device = nodes.device
    steps = nodes.shape[0]
    if layout is None:
        unit = torch.arange(steps, device=device)
        rep = unit
        reads = history_mask.sum(1) if history is not None else torch.zeros_like(unit)
    else:
        unit = torch.tensor(layout.unit, device=device)
        reads = torch.tensor(layout.history, device=device)
        # Each unit's representative step: the one reading the most history.
        first: dict[int, int] = {}
        for i, u in enumerate(layout.unit):
            if u not in first or layout.history[i] > layout.history[first[u]]:
                first[u] = i
        rep = torch.tensor([first[u] for u in range(layout.units)], device=device)
        if history is None:
            reads = torch.zeros_like(reads)
    # The flat tokens: the units' goal tokens, their history tokens, every step's nodes.
    goal_mask = goal_mask[rep]
    chunks = [goal[rep][goal_mask]]
    goal_len = goal_mask.sum(1)
    parts = [(_flat_index(goal_mask, 0), goal_len)]
    if history is not None:
        history_mask = history_mask[rep]
        parts.append((_flat_index(history_mask, chunks[0].shape[0]), history_mask.sum(1)))
        chunks.append(history[rep][history_mask])
    n_prefix = sum(c.shape[0] for c in chunks)
    chunks.append(nodes[node_mask])
    embeds = torch.cat(chunks)
    prefix, prefix_len = _concat(parts)  # [U, P] token indices of each unit's prefix
    count = node_mask.sum(1)
    node_index = _flat_index(node_mask, n_prefix)
    ends = goal_len[unit] + reads  # the prefix length each step reads
    sequence, length = _concat([(prefix[unit], ends), (node_index, count)])

    positions = torch.empty(embeds.shape[0], dtype=torch.long, device=device)
    slot = torch.arange(prefix.shape[1], device=device).expand_as(prefix)
    in_prefix = slot < prefix_len[:, None]
    positions[prefix[in_prefix]] = slot[in_prefix]
    node_slot = torch.arange(node_mask.shape[1], device=device)[None, :]
    positions[node_index[node_mask]] = (ends[:, None] + node_slot).expand_as(node_mask)[node_mask]
    blocks = [causal_block(prefix, prefix_len, torch.zeros_like(prefix_len), dtype=embeds.dtype),
              causal_block(sequence, length, ends, dtype=embeds.dtype)]
    hidden, _ = forward(backbone, shape, embeds, positions, TokenGraph.of(blocks, len(embeds)))

    visible = (slot[:1] < ends[:, None]).unsqueeze(-1).to(hidden.dtype)  # [S, P, 1]
    prefix_sum = (hidden[prefix][unit] * visible).sum(1)
    node_hidden = hidden.new_zeros(nodes.shape[:2] + (hidden.shape[-1],))
    node_hidden[node_mask] = hidden[n_prefix:]
    total = prefix_sum + node_hidden.sum(1)
    context = total / (ends + count).clamp(min=1).unsqueeze(-1).to(hidden.dtype)
    return context, node_hidden


# -- evaluation: the prefix cached across the steps of an episode ------------------------------
@dataclass
class _Entry:
    goal_ids: tuple[int, ...]
    history_ids: tuple[int, ...]
    past: Past  # per layer, keys and values [P, 2 * width] of the prefix
    hidden: torch.Tensor  # [P, d] outputs of the prefix


Embed = Callable[[str, list[int]], torch.Tensor]  # (segment, token ids) -> [n, d]


class PrefixCache:
    """Per-episode keys, values and outputs of ``[goal | history]`` for a causal backbone.

    ``rollout`` keys each live episode by a slot; a step whose goal and history extend what the
    slot holds computes only the new history tokens (in the same forward as its nodes), one
    that does not (a block ended, a sliding window moved) recomputes its history on top of the
    cached goal, and a new goal starts the slot afresh. The results are those of the uncached
    forward (tested).
    """

    def __init__(self) -> None:
        self.entries: dict[object, _Entry] = {}

    def clear(self, key: object) -> None:
        self.entries.pop(key, None)

    def step(self, backbone: nn.Module, keys: Sequence[object],
             goal_ids: Sequence[Sequence[int]], history_ids: Sequence[Sequence[int]],
             embed: Embed, nodes: torch.Tensor, node_mask: torch.Tensor
             ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(context, node outputs)`` of each row's ``[goal | history | nodes]``, one forward
        for all rows; each slot's entry is then brought up to its (goal, history)."""
        shape = GPT2Shape.of(backbone)
        device = nodes.device
        count = node_mask.sum(1).tolist()
        new_parts, kept, bases = [], [], []
        for key, goal, history in zip(keys, goal_ids, history_ids, strict=True):
            goal, history = tuple(goal), tuple(history)
            entry = self.entries.get(key)
            if entry is not None and entry.goal_ids == goal:
                h = entry.history_ids
                if history[:len(h)] == h:
                    kept.append(len(goal) + len(h))
                    ids = [("history", history[len(h):])]
                else:
                    kept.append(len(goal))
                    ids = [("history", history)]
            else:
                entry = None
                kept.append(0)
                ids = [("goal", goal), ("history", history)]
            bases.append(entry)
            new_parts.append([embed(seg, list(x)) for seg, x in ids if x])
        fresh = [sum(p.shape[0] for p in parts) for parts in new_parts]
        n_new = sum(fresh)
        prefix_new = [p for parts in new_parts for p in parts]
        embeds = torch.cat([*prefix_new, nodes[node_mask]])
        past_rows = [i for i, k in enumerate(kept) if k]
        past = None
        if past_rows:
            past = [torch.cat([bases[i].past[layer][:kept[i]] for i in past_rows])
                    for layer in range(shape.n_layer)]
        n_past = sum(kept)
        # Each row's sequence in the key pool: its kept past, its new prefix tokens, its nodes.
        sequences, positions = [], []
        p_at, a_at, n_at = 0, n_past, n_past + n_new
        for k, a, c in zip(kept, fresh, count, strict=True):
            sequences.append([*range(p_at, p_at + k), *range(a_at, a_at + a),
                              *range(n_at, n_at + c)])
            positions.extend(range(k, k + a + c)[:a])
            p_at, a_at, n_at = p_at + k, a_at + a, n_at + c
        for k, a, c in zip(kept, fresh, count, strict=True):
            positions.extend(range(k + a, k + a + c))
        width = max(1, max(len(s) for s in sequences))
        table = torch.tensor([s + [0] * (width - len(s)) for s in sequences], device=device)
        lengths = torch.tensor([len(s) for s in sequences], device=device)
        block = causal_block(table, lengths, torch.tensor(kept, device=device), n_past,
                             embeds.dtype)
        hidden, kv = forward(backbone, shape, embeds,
                             torch.tensor(positions, device=device),
                             TokenGraph.of([block], embeds.shape[0]), past, keep_kv=True)
        prefix_sums, a_at = [], 0
        for i, (key, goal, history) in enumerate(zip(keys, goal_ids, history_ids, strict=True)):
            k, a, base = kept[i], fresh[i], bases[i]
            if a or base is None or k < base.hidden.shape[0] or \
                    base.history_ids != tuple(history):
                layers = [torch.cat([base.past[j][:k], new[a_at:a_at + a]]) if k
                          else new[a_at:a_at + a].contiguous() for j, new in enumerate(kv)]
                out = hidden[a_at:a_at + a]
                entry_hidden = torch.cat([base.hidden[:k], out]) if k else out
                self.entries[key] = _Entry(tuple(goal), tuple(history), layers, entry_hidden)
            prefix_sums.append(self.entries[key].hidden.sum(0))
            a_at += a
        node_hidden = hidden.new_zeros(nodes.shape[:2] + (hidden.shape[-1],))
        node_hidden[node_mask] = hidden[n_new:]
        total = torch.stack(prefix_sums) + node_hidden.sum(1)
        lengths = torch.tensor([k + a + c for k, a, c in zip(kept, fresh, count, strict=True)],
                               device=device)
        return total / lengths.clamp(min=1).unsqueeze(-1).to(total.dtype), node_hidden
