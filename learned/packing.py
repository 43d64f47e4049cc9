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
   where its own history ends (the rows cut into a few blocks of similar lengths, which pad
   less: ``_attention_groups``).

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
def flat_index(mask: torch.Tensor, offset: int) -> torch.Tensor:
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
                   nodes: torch.Tensor, node_mask: torch.Tensor, layout: PackedLayout | None,
                   prefix_outputs: bool = True) -> tuple[torch.Tensor | None, torch.Tensor]:
    """``(context [S, d], node outputs [S, N, d])`` for the steps of ``layout`` (None: every step
    its own unit), equal to the per-step forward of ``[goal | history | nodes]`` with masked
    mean pooling.

    ``prefix_outputs`` False: the context (the mean, which reads the goal and history outputs)
    is not wanted and comes back None; the last layer then computes only the prefix tokens'
    keys and values (``gpt2.forward``'s ``first_output``), the node outputs are the same.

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
    parts = [(flat_index(goal_mask, 0), goal_len)]
    if history is not None:
        history_mask = history_mask[rep]
        parts.append((flat_index(history_mask, chunks[0].shape[0]), history_mask.sum(1)))
        chunks.append(history[rep][history_mask])
    n_prefix = sum(c.shape[0] for c in chunks)
    chunks.append(nodes[node_mask])
    embeds = torch.cat(chunks)
    prefix, prefix_len = _concat(parts)  # [U, P] token indices of each unit's prefix
    count = node_mask.sum(1)
    node_index = flat_index(node_mask, n_prefix)
    ends = goal_len[unit] + reads  # the prefix length each step reads
    sequence, length = _concat([(prefix[unit], ends), (node_index, count)])

    positions = torch.empty(embeds.shape[0], dtype=torch.long, device=device)
    slot = torch.arange(prefix.shape[1], device=device).expand_as(prefix)
    in_prefix = slot < prefix_len[:, None]
    positions[prefix[in_prefix]] = slot[in_prefix]
    node_slot = torch.arange(node_mask.shape[1], device=device)[None, :]
    positions[node_index[node_mask]] = (ends[:, None] + node_slot).expand_as(node_mask)[node_mask]
    blocks = [causal_block(prefix, prefix_len, torch.zeros_like(prefix_len), dtype=embeds.dtype)]
    for rows in _attention_groups(count.tolist(), length.tolist()):
        rows_t = torch.tensor(rows, device=device)
        width = max(1, int(length[rows_t].max()))
        blocks.append(causal_block(sequence[rows_t, :width], length[rows_t], ends[rows_t],
                                   dtype=embeds.dtype))
    graph = TokenGraph.of(blocks, len(embeds))
    first = 0 if prefix_outputs else n_prefix
    hidden, _ = forward(backbone, shape, embeds, positions, graph, first_output=first)
    node_hidden = hidden.new_zeros(nodes.shape[:2] + (hidden.shape[-1],))
    node_hidden[node_mask] = hidden[n_prefix - first:]
    if not prefix_outputs:
        return None, node_hidden

    visible = (slot[:1] < ends[:, None]).unsqueeze(-1).to(hidden.dtype)  # [S, P, 1]
    prefix_sum = (hidden[prefix][unit] * visible).sum(1)
    total = prefix_sum + node_hidden.sum(1)
    context = total / (ends + count).clamp(min=1).unsqueeze(-1).to(hidden.dtype)
    return context, node_hidden


# -- evaluation: the prefix cached across the steps of an episode ------------------------------
def _attention_groups(queries: Sequence[int], keys: Sequence[int], block_cost: int = 4096,
                      depth: int = 2) -> list[list[int]]:
    """The rows of one forward's suffix (or cached step) split into attention blocks, to cut
    padding.

    A block pads every row to its widest queries and keys, and attention costs about its padded
    area, ``rows x max queries x max keys``: a step mixes rows that start afresh (the whole
    goal and history as queries) with rows adding a few nodes to a long cached past, so one
    block spends about half its attention on padding. Rows are sorted by key count and cut
    where the two sides' padded areas (plus ``block_cost``, a block's fixed cost in the same
    units) sum least, each side again up to ``depth`` times. Which rows share a block does not
    change any row's result."""
    order = sorted(range(len(keys)), key=lambda i: -keys[i])

    def area(rows: list[int]) -> int:
        return len(rows) * max(queries[i] for i in rows) * keys[rows[0]] + block_cost

    def split(rows: list[int], depth: int) -> list[list[int]]:
        if depth == 0 or len(rows) < 2:
            return [rows]
        best, cut = area(rows), 0
        q_after = [0] * (len(rows) + 1)  # q_after[i]: max queries of rows[i:]
        for i in range(len(rows) - 1, -1, -1):
            q_after[i] = max(q_after[i + 1], queries[rows[i]])
        q_before = 0
        for i in range(1, len(rows)):
            q_before = max(q_before, queries[rows[i - 1]])
            cost = (i * q_before * keys[rows[0]] + (len(rows) - i) * q_after[i]
                    * keys[rows[i]] + 2 * block_cost)
            if cost < best:
                best, cut = cost, i
        if cut == 0:
            return [rows]
        return split(rows[:cut], depth - 1) + split(rows[cut:], depth - 1)

    return split(order, depth)


@dataclass
class _Entry:
    """One slot's prefix: its first ``length`` rows of ``past`` (per layer, keys and values
    ``[capacity, 2 * width]``) and ``hidden`` (outputs ``[capacity, d]``; None where the cache
    keeps no prefix outputs) are its tokens'.

    The buffers grow by doubling and a step writes only its new rows in place: re-concatenating
    the whole prefix per layer at every step cost as much as copying it, at every step."""

    goal_ids: tuple[int, ...]
    history_ids: tuple[int, ...]
    past: Past
    hidden: torch.Tensor | None
    length: int = 0

    def write(self, k: int, kv: Past, hidden: torch.Tensor | None) -> None:
        """Keep the first ``k`` rows and append ``kv`` (per layer) and ``hidden`` after them."""
        end = k + kv[0].shape[0]
        if end > self.past[0].shape[0]:
            size = max(end, 2 * self.past[0].shape[0])
            self.past = [_grown(p[:k], size) for p in self.past]
            if self.hidden is not None:
                self.hidden = _grown(self.hidden[:k], size)
        for buffer, new in zip(self.past, kv, strict=True):
            buffer[k:end] = new
        if self.hidden is not None:
            self.hidden[k:end] = hidden
        self.length = end


def _grown(rows: torch.Tensor, size: int) -> torch.Tensor:
    """A ``[size, ...]`` buffer starting with ``rows``."""
    out = rows.new_empty((size,) + rows.shape[1:])
    out[:rows.shape[0]] = rows
    return out


Embed = Callable[[str, list[int]], torch.Tensor]  # (segment, token ids) -> [n, d]


def _row_sequences(kept: torch.Tensor, fresh: torch.Tensor, count: torch.Tensor, n_past: int
                   ) -> tuple[torch.Tensor, torch.Tensor]:
    """Where each row of a cached step lies in the key pool, and its new tokens' positions.

    The pool is every row's kept past (``kept [R]`` rows each, row after row), then every row's
    new prefix tokens (``fresh``), then every row's nodes (``count``). Returns ``table [R, W]``,
    row ``r``'s sequence of pool indices (its past, its new prefix, its nodes; zero after its
    end), and the position ids ``[n_new + n_nodes]`` of this forward's tokens, in that order.
    Built with tensor ops: lists of ranges cost more than the attention they index."""
    device = kept.device
    rows = kept.shape[0]
    past_at = kept.cumsum(0) - kept
    fresh_at = n_past + fresh.cumsum(0) - fresh
    n_new = int(fresh.sum())
    node_at = n_past + n_new + count.cumsum(0) - count
    lengths = kept + fresh + count
    width = max(1, int(lengths.max())) if rows else 1
    slot = torch.arange(width, device=device)[None, :]
    k, a = kept[:, None], (kept + fresh)[:, None]
    table = torch.where(slot < k, past_at[:, None] + slot,
                        torch.where(slot < a, fresh_at[:, None] + slot - k,
                                    node_at[:, None] + slot - a))
    table = torch.where(slot < lengths[:, None], table, torch.zeros_like(table))
    row = torch.arange(rows, device=device)
    of_new = row.repeat_interleave(fresh)
    of_node = row.repeat_interleave(count)
    new_pos = torch.arange(n_new, device=device) - (fresh_at - n_past)[of_new] + kept[of_new]
    node_pos = (torch.arange(of_node.shape[0], device=device)
                - (node_at - n_past - n_new)[of_node] + (kept + fresh)[of_node])
    return table, torch.cat([new_pos, node_pos])


def _embed_rows(embed: Embed, rows: Sequence[Sequence[tuple[str, Sequence[int]]]]
                ) -> tuple[list[torch.Tensor], list[int]]:
    """The embeddings of each row's ``(segment, token ids)`` parts, row after row (as pieces
    to concatenate), and each row's token count, from one ``embed`` call per segment: a call
    per row and part cost more than the lookups it made."""
    ids: dict[str, list[int]] = {}
    where = []  # per non-empty part: its segment and its slice of that segment's ids
    fresh = []
    for parts in rows:
        n = 0
        for segment, part in parts:
            if part:
                pool = ids.setdefault(segment, [])
                where.append((segment, len(pool), len(pool) + len(part)))
                pool.extend(part)
                n += len(part)
        fresh.append(n)
    tables = {segment: embed(segment, pool) for segment, pool in ids.items()}
    return [tables[segment][a:b] for segment, a, b in where], fresh


class PrefixCache:
    """Per-episode keys, values and outputs of ``[goal | history]`` for a causal backbone.

    ``rollout`` keys each live episode by a slot; a step whose goal and history extend what the
    slot holds computes only the new history tokens (in the same forward as its nodes), one
    that does not (a block ended, a sliding window moved) recomputes its history on top of the
    cached goal, and a new goal starts the slot afresh. The results are those of the uncached
    forward (tested).

    ``prefix_outputs`` False (a policy whose context reads the node outputs alone): the cache
    keeps only keys and values, the last layer computes no output for the prefix tokens, and
    ``step`` returns no context.
    """

    def __init__(self, prefix_outputs: bool = True) -> None:
        self.entries: dict[object, _Entry] = {}
        self.prefix_outputs = prefix_outputs

    def clear(self, key: object) -> None:
        self.entries.pop(key, None)

    def step(self, backbone: nn.Module, keys: Sequence[object],
             goal_ids: Sequence[Sequence[int]], history_ids: Sequence[Sequence[int]],
             embed: Embed, nodes: torch.Tensor, node_mask: torch.Tensor
             ) -> tuple[torch.Tensor | None, torch.Tensor]:
        """``(context, node outputs)`` of each row's ``[goal | history | nodes]``, one forward
        for all rows; each slot's entry is then brought up to its (goal, history). The context
        is None without ``prefix_outputs``."""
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
            new_parts.append(ids)
        prefix_new, fresh = _embed_rows(embed, new_parts)
        n_new = sum(fresh)
        embeds = torch.cat([*prefix_new, nodes[node_mask]])
        past_rows = [i for i, k in enumerate(kept) if k]
        past = None
        if past_rows:
            past = [[bases[i].past[layer][:kept[i]] for i in past_rows]
                    for layer in range(shape.n_layer)]
        n_past = sum(kept)
        kept_t, fresh_t, count_t = (torch.tensor(v, device=device) for v in (kept, fresh, count))
        table, positions = _row_sequences(kept_t, fresh_t, count_t, n_past)
        lengths = kept_t + fresh_t + count_t
        blocks = []
        for rows in _attention_groups([x + y for x, y in zip(fresh, count, strict=True)],
                                      [x + y + z for x, y, z in zip(kept, fresh, count,
                                                                    strict=True)]):
            rows_t = torch.tensor(rows, device=device)
            width = max(1, int(lengths[rows_t].max()))
            blocks.append(causal_block(table[rows_t, :width], lengths[rows_t], kept_t[rows_t],
                                       n_past, embeds.dtype))
        outputs = self.prefix_outputs
        hidden, kv = forward(backbone, shape, embeds, positions,
                             TokenGraph.of(blocks, embeds.shape[0]), past, keep_kv=True,
                             first_output=0 if outputs else n_new)
        prefix_sums, a_at = [], 0
        for i, (key, goal, history) in enumerate(zip(keys, goal_ids, history_ids, strict=True)):
            k, a, base = kept[i], fresh[i], bases[i]
            if base is None:
                base = _Entry(tuple(goal), (), [new.new_empty(0, new.shape[1]) for new in kv],
                              hidden.new_empty(0, hidden.shape[1]) if outputs else None)
                self.entries[key] = base
            if a or k < base.length or base.history_ids != tuple(history):
                base.write(k, [new[a_at:a_at + a] for new in kv],
                           hidden[a_at:a_at + a] if outputs else None)
                base.history_ids = tuple(history)
            if outputs:
                prefix_sums.append(base.hidden[:base.length].sum(0))
            a_at += a
        node_hidden = hidden.new_zeros(nodes.shape[:2] + (hidden.shape[-1],))
        node_hidden[node_mask] = hidden[n_new:] if outputs else hidden
        if not outputs:
            return None, node_hidden
        total = torch.stack(prefix_sums) + node_hidden.sum(1)
        return total / lengths.clamp(min=1).unsqueeze(-1).to(total.dtype), node_hidden
