"""Computing the shared goal and history of many decision steps once, exactly, in a causal LM.

A step's sequence is ``[goal | history | observation nodes]``. In a causal model (GPT-2) a
token's output depends only on the tokens before it, so steps whose goals are equal and whose
histories are token prefixes of one another share the outputs *and* the attention keys and
values of that common prefix. Two forward passes then give every step exactly what its own
forward pass would have given:

1. **prefix**: one row per *unit* (steps sharing a goal and a history that extends theirs),
   ``[goal | the unit's longest history]``, causal as usual; its keys and values are kept;
2. **suffix**: one row per step, its observation nodes, attending to the prefix keys and
   values up to the end of *its own* history (a 4D mask) and to its earlier nodes, with position
   ids continuing where its own history ends.

The context vector is then the mean over the prefix outputs the step would see plus its node
outputs. Within one episode every step shares the goal, and with ``history_mode="blocks"``
(``learned/features.py``) the steps of a block share the history too, so training on batches of
consecutive steps and evaluating with a per-episode cache of the prefix (``PrefixCache``) compute
the goal once per episode and each history action about once, instead of once per step.

Only for causal backbones: a bidirectional model (BERT/MiniLM) lets the goal attend to the
observation, so nothing is shared and ``learned/lid.py`` keeps the per-step forward for it.
"""

from __future__ import annotations

import inspect
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import nn

CAUSAL_MODEL_TYPES = ("gpt2",)  # learned absolute positions, causal attention, nothing else


def is_causal(backbone: nn.Module) -> bool:
    return getattr(backbone.config, "model_type", None) in CAUSAL_MODEL_TYPES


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


# -- the two forward passes --------------------------------------------------------------------
def _cache_keyword(backbone: nn.Module) -> str:
    """``cache`` in transformers 5, ``past_key_values`` before."""
    names = inspect.signature(backbone.forward).parameters
    return "cache" if "cache" in names else "past_key_values"


def run_prefix(backbone: nn.Module, embeds: torch.Tensor, mask: torch.Tensor
               ) -> tuple[torch.Tensor, list[tuple[torch.Tensor, torch.Tensor]]]:
    """Causal forward of left-aligned rows ``[R, P, d]`` (``mask`` True on real positions);
    returns the outputs and each layer's keys and values ``[R, heads, P, head_dim]``."""
    out = backbone(inputs_embeds=embeds, attention_mask=mask.long(), use_cache=True)
    cache = getattr(out, "cache", None) or out.past_key_values
    return out.last_hidden_state, [(layer.keys, layer.values) for layer in cache.layers]


def continue_rows(backbone: nn.Module, past: list[tuple[torch.Tensor, torch.Tensor]],
                  past_visible: torch.Tensor, embeds: torch.Tensor, start: torch.Tensor
                  ) -> tuple[torch.Tensor, list[tuple[torch.Tensor, torch.Tensor]]]:
    """One sequence per row: row ``r``'s tokens see the past where ``past_visible[r]`` and
    their own row causally, with position ids from ``start[r]``."""
    rows, q = embeds.shape[:2]
    p = past_visible.shape[1]
    causal = torch.ones(q, q, dtype=torch.bool, device=embeds.device).tril()
    mask = torch.cat([past_visible[:, None, :].expand(rows, q, p),
                      causal.expand(rows, q, q)], dim=2)
    positions = start[:, None] + torch.arange(q, device=embeds.device)[None, :]
    return run_suffix(backbone, past, mask, positions, embeds)


def run_suffix(backbone: nn.Module, past: list[tuple[torch.Tensor, torch.Tensor]],
               mask: torch.Tensor, positions: torch.Tensor, embeds: torch.Tensor
               ) -> tuple[torch.Tensor, list[tuple[torch.Tensor, torch.Tensor]]]:
    """Rows ``embeds [R, Q, d]`` continuing a prefix whose keys and values are ``past`` (``P``
    positions): ``mask [R, Q, P + Q]`` says which past and own positions each query attends
    to, ``positions [R, Q]`` are the position ids. Returns the outputs and the new tokens'
    keys and values."""
    from transformers import DynamicCache

    p = past[0][0].shape[2]
    cache = DynamicCache(config=backbone.config)
    for layer, (k, v) in enumerate(past):
        cache.update(k, v, layer)
    out = backbone(inputs_embeds=embeds, attention_mask=mask[:, None], position_ids=positions,
                   use_cache=True, **{_cache_keyword(backbone): cache})
    return out.last_hidden_state, [(layer.keys[:, :, p:], layer.values[:, :, p:])
                                   for layer in cache.layers]


def packed_forward(backbone: nn.Module, goal: torch.Tensor, goal_mask: torch.Tensor,
                   history: torch.Tensor | None, history_mask: torch.Tensor | None,
                   nodes: torch.Tensor, node_mask: torch.Tensor, layout: PackedLayout
                   ) -> tuple[torch.Tensor, torch.Tensor]:
    """``(context [S, d], node outputs [S, N, d])`` for the steps of ``layout``, equal to the
    per-step forward of ``[goal | history | nodes]`` with masked mean pooling.

    ``goal``/``history`` are per-step embeddings ``[S, G|H, d]`` (a unit's rows are taken from
    its step with the longest history); ``nodes`` ``[S, N, d]`` with ``node_mask`` (each step's
    real nodes first). The suffix pass puts all nodes of a unit's steps in one row, so a batch
    pads per unit rather than to its largest observation.
    """
    from learned.encoders import pack_segments

    device = nodes.device
    unit = torch.tensor(layout.unit, device=device)
    reads = torch.tensor(layout.history, device=device)
    # Each unit's representative step: the one reading the most history.
    first: dict[int, int] = {}
    for i, u in enumerate(layout.unit):
        if u not in first or layout.history[i] > layout.history[first[u]]:
            first[u] = i
    rep = torch.tensor([first[u] for u in range(layout.units)], device=device)
    segments, masks = [goal[rep]], [goal_mask[rep]]
    if history is not None:
        segments.append(history[rep])
        masks.append(history_mask[rep])
    prefix, prefix_mask, _ = pack_segments(segments, masks)
    goal_len = masks[0].sum(1)
    hidden, past = run_prefix(backbone, prefix, prefix_mask)
    p = prefix.shape[1]
    ends = goal_len[unit] + reads  # the prefix length each step reads
    visible = torch.arange(p, device=device)[None, :] < ends[:, None]  # [S, P]

    # Suffix rows: the nodes of one unit's steps one after another, as many steps per row as
    # fit in the batch's largest observation: small observations share a row instead of each
    # being padded to the largest, and a query's attention spans few positions it may not see.
    count = node_mask.sum(1)  # [S]
    capacity = max(1, int(count.max()) if len(count) else 1)
    row_of, offset_of, row_unit, fill = [], [], [], []
    current: dict[int, int] = {}  # unit -> its row being filled
    for u, k in zip(layout.unit, count.tolist(), strict=True):
        row_id = current.get(u)
        if row_id is None or fill[row_id] + k > capacity:
            row_id = len(fill)
            current[u] = row_id
            fill.append(0)
            row_unit.append(u)
        row_of.append(row_id)
        offset_of.append(fill[row_id])
        fill[row_id] += k
    q = max(1, max(fill))
    r = len(fill)
    row_of_t = torch.tensor(row_of, device=device)
    offset = torch.tensor(offset_of, device=device)
    step_of = torch.repeat_interleave(torch.arange(len(count), device=device), count)
    node_of = torch.arange(int(count.sum()), device=device) - torch.repeat_interleave(
        torch.cumsum(count, 0) - count, count)
    row, col = row_of_t[step_of], offset[step_of] + node_of
    embeds = nodes.new_zeros(r, q, nodes.shape[-1])
    embeds = embeds.index_put((row, col), nodes[step_of, node_of])
    sid = torch.full((r, q), -1, device=device).index_put((row, col), step_of)
    nid = torch.zeros((r, q), dtype=torch.long, device=device).index_put((row, col), node_of)
    same = (sid[:, :, None] == sid[:, None, :]) & (nid[:, None, :] <= nid[:, :, None])
    same = same | torch.eye(q, dtype=torch.bool, device=device)  # padding sees itself
    real = sid >= 0
    past_vis = visible[sid.clamp(min=0)] & real[:, :, None]  # [R, Q, P]
    positions = torch.where(real, ends[sid.clamp(min=0)] + nid, torch.zeros_like(nid))
    units_of_rows = torch.tensor(row_unit, device=device)
    row_past = [(k[units_of_rows], v[units_of_rows]) for k, v in past]
    out, _ = run_suffix(backbone, row_past, torch.cat([past_vis, same], 2), positions, embeds)
    node_hidden = nodes.new_zeros(nodes.shape[:2] + (out.shape[-1],))
    node_hidden = node_hidden.index_put((step_of, node_of), out[row, col])
    m = visible.unsqueeze(-1).to(hidden.dtype)
    total = (hidden[unit] * m).sum(1) + node_hidden.sum(1)
    context = total / (ends + count).clamp(min=1).unsqueeze(-1).to(hidden.dtype)
    return context, node_hidden


# -- evaluation: the prefix cached across the steps of an episode ------------------------------
@dataclass
class _Entry:
    goal_ids: tuple[int, ...]
    history_ids: tuple[int, ...]
    past: list[tuple[torch.Tensor, torch.Tensor]]  # per layer [heads, P, head_dim]
    hidden: torch.Tensor  # [P, d] outputs of the prefix


class PrefixCache:
    """Per-episode keys, values and outputs of ``[goal | history]`` for a causal backbone.

    ``rollout`` keys each live episode by a slot; a step whose goal and history extend what the
    slot holds computes only the new history tokens, one that does not (a sliding window moved,
    a block ended) recomputes its history on top of the cached goal, and a new goal starts the
    slot afresh. The results are those of the uncached forward (tested).
    """

    def __init__(self) -> None:
        self.entries: dict[object, _Entry] = {}

    def clear(self, key: object) -> None:
        self.entries.pop(key, None)

    def prefixes(self, backbone: nn.Module, keys: Sequence[object],
                 goal_ids: Sequence[Sequence[int]], history_ids: Sequence[Sequence[int]],
                 embed: callable) -> list[_Entry]:
        """Bring each slot's entry up to (goal, history) with one batched forward for all
        slots that need new tokens; ``embed(segment, ids) -> [n, d]``."""
        work = []  # (key, base entry or None, goal, history, kept prefix length, new ids)
        for key, goal, history in zip(keys, goal_ids, history_ids, strict=True):
            goal, history = tuple(goal), tuple(history)
            entry = self.entries.get(key)
            if entry is not None and entry.goal_ids == goal:
                h = entry.history_ids
                if history[:len(h)] == h:
                    if len(history) > len(h):
                        work.append((key, entry, goal, history, len(goal) + len(h),
                                     ("history", history[len(h):])))
                    continue
                work.append((key, entry, goal, history, len(goal), ("history", history)))
            else:
                work.append((key, None, goal, history, 0, ("goal", goal), ("history", history)))
        if work:
            self._extend(backbone, work, embed)
        return [self.entries[k] for k in keys]

    def _extend(self, backbone: nn.Module, work: list, embed: callable) -> None:
        rows = []
        for item in work:
            parts = [embed(seg, list(ids)) for seg, ids in item[5:] if ids]
            rows.append(torch.cat(parts) if parts else None)
        weight = next(backbone.parameters())
        q = max(1, max(r.shape[0] if r is not None else 0 for r in rows))
        p = max(item[4] for item in work)
        n_rows = len(work)
        embeds = weight.new_zeros(n_rows, q, int(backbone.config.hidden_size))
        new_len = []
        for i, r in enumerate(rows):
            n = 0 if r is None else r.shape[0]
            if n:
                embeds[i, :n] = r
            new_len.append(n)
        template = self._layer_shapes(backbone)
        past = []
        for layer, (heads, head_dim) in enumerate(template):
            k = embeds.new_zeros(n_rows, heads, p, head_dim)
            v = embeds.new_zeros(n_rows, heads, p, head_dim)
            for i, item in enumerate(work):
                kept = item[4]
                if kept:
                    k[i, :, :kept] = item[1].past[layer][0][:, :kept]
                    v[i, :, :kept] = item[1].past[layer][1][:, :kept]
            past.append((k, v))
        kept = torch.tensor([item[4] for item in work], device=embeds.device)
        visible = torch.arange(p, device=embeds.device)[None, :] < kept[:, None]
        hidden, new = continue_rows(backbone, past, visible, embeds, kept)
        for i, (key, base, goal, history, keep, *_) in enumerate(work):
            n = new_len[i]
            layers = []
            for layer in range(len(template)):
                old_k = base.past[layer][0][:, :keep] if keep else new[layer][0][i, :, :0]
                old_v = base.past[layer][1][:, :keep] if keep else new[layer][1][i, :, :0]
                layers.append((torch.cat([old_k, new[layer][0][i, :, :n]], 1),
                               torch.cat([old_v, new[layer][1][i, :, :n]], 1)))
            old_h = base.hidden[:keep] if keep else hidden[i, :0]
            self.entries[key] = _Entry(goal, history, layers,
                                       torch.cat([old_h, hidden[i, :n]], 0))

    @staticmethod
    def _layer_shapes(backbone: nn.Module) -> list[tuple[int, int]]:
        config = backbone.config
        heads = int(config.num_attention_heads)
        return [(heads, int(config.hidden_size) // heads)] * int(config.num_hidden_layers)

    def step(self, backbone: nn.Module, entries: Sequence[_Entry], nodes: torch.Tensor,
             node_mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(context, node outputs)`` of each entry's prefix followed by its nodes."""
        device = nodes.device
        rows = len(entries)
        lengths = torch.tensor([e.hidden.shape[0] for e in entries], device=device)
        p = int(lengths.max()) if rows else 0
        past = []
        for layer in range(len(entries[0].past)):
            k0 = entries[0].past[layer][0]
            k = k0.new_zeros(rows, k0.shape[0], p, k0.shape[2])
            v = k0.new_zeros(rows, k0.shape[0], p, k0.shape[2])
            for i, e in enumerate(entries):
                n = e.hidden.shape[0]
                k[i, :, :n] = e.past[layer][0]
                v[i, :, :n] = e.past[layer][1]
            past.append((k, v))
        visible = torch.arange(p, device=device)[None, :] < lengths[:, None]
        node_hidden, _ = continue_rows(backbone, past, visible, nodes, lengths)
        prefix_sum = torch.stack([e.hidden.sum(0) for e in entries])
        total = prefix_sum + (node_hidden * node_mask.unsqueeze(-1)).sum(1)
        count = lengths + node_mask.sum(1)
        return total / count.clamp(min=1).unsqueeze(-1).to(total.dtype), node_hidden
