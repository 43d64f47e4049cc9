"""A compact GPT-2 forward over a flat list of tokens, for the LID policy's causal backbone.

Why not just call the Hugging Face ``GPT2Model``: the policy's sequences are short, ragged and
share prefixes (``learned/packing.py``), and the padded ``[batch, length, width]`` layout the HF
module needs makes a 2-layer, 128-wide model spend most of its time on padding, on building 4D
masks and on per-call module overhead. Here every linear layer, layer norm, GELU and dropout
runs on the real tokens only, ``[T, width]``, and attention alone is told who sees whom:

- the tokens of one forward are a flat tensor, in any order; ``positions [T]`` are their GPT-2
  position ids;
- attention runs in ``AttentionBlock``\\ s, padded groups of query tokens each with its own key
  list, which may include keys and values computed by an earlier forward (``past``: the
  evaluation cache); ``causal_block`` builds the one kind the policy needs, "this sequence,
  causally, queries from slot ``start`` on".

The weights are the HF module's own parameters, read in place (``backbone.h[i].attn.c_attn``
...), so checkpoints, ``from_pretrained`` and fine-tuning are untouched and the two forwards
can be compared on one model (``tests/learned/test_learned_gpt2.py``: equal within 1e-5).
``GPT2Shape.of`` says whether a backbone is a GPT-2 this forward reproduces; anything else
keeps the HF forward.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn


@dataclass(frozen=True)
class GPT2Shape:
    """What the forward needs from a GPT-2 config (the weights come from the module)."""

    n_layer: int
    n_head: int
    n_embd: int
    layer_norm_epsilon: float
    embd_pdrop: float
    resid_pdrop: float
    attn_pdrop: float
    scale_attn_weights: bool = True
    scale_attn_by_inverse_layer_idx: bool = False

    @property
    def head_dim(self) -> int:
        return self.n_embd // self.n_head

    def scaling(self, layer: int) -> float:
        scale = self.head_dim ** -0.5 if self.scale_attn_weights else 1.0
        if self.scale_attn_by_inverse_layer_idx:
            scale /= float(layer + 1)
        return scale

    @classmethod
    def of(cls, backbone: nn.Module) -> GPT2Shape | None:
        """The shape of a Hugging Face ``GPT2Model``, or None for any other model."""
        try:
            from transformers import GPT2Model
        except ImportError:  # pragma: no cover - transformers is a dependency of learned/
            return None
        config = getattr(backbone, "config", None)
        if type(backbone) is not GPT2Model or config is None or config.add_cross_attention:
            return None
        if getattr(config, "pruned_heads", None):
            return None
        return cls(int(config.n_layer), int(config.n_head), int(config.n_embd),
                   float(config.layer_norm_epsilon), float(config.embd_pdrop),
                   float(config.resid_pdrop), float(config.attn_pdrop),
                   bool(config.scale_attn_weights),
                   bool(config.scale_attn_by_inverse_layer_idx))


@dataclass
class AttentionBlock:
    """``G`` padded rows of queries: row ``g``'s ``Q`` query tokens (``queries``, indices of
    this forward's tokens) attend to its ``K`` keys (``keys``, indices into the key pool: the
    ``past`` tokens first, then this forward's) where ``bias`` is 0; it is the dtype's minimum
    elsewhere. ``bias`` None: plain causal attention over ``keys == queries`` (rows of whole
    sequences, padded at the end), which the fused kernel does without reading a mask and
    skipping the upper triangle. ``real`` marks the query slots that are tokens."""

    queries: torch.Tensor  # [G, Q] long
    keys: torch.Tensor  # [G, K] long
    bias: torch.Tensor | None  # [G, 1, Q, K] float, added to the attention scores
    real: torch.Tensor  # [G, Q] bool


def causal_block(sequences: torch.Tensor, lengths: torch.Tensor, start: torch.Tensor,
                 n_past: int = 0, dtype: torch.dtype = torch.float32) -> AttentionBlock:
    """Row ``g`` is a causal sequence of key-pool indices ``sequences[g, :lengths[g]]``; its
    slots from ``start[g]`` on are this forward's tokens and query, each seeing the slots up to
    itself. Slots before ``start`` are keys only (a shared prefix, or cached past tokens)."""
    device = sequences.device
    g, width = sequences.shape
    if n_past == 0 and not bool(start.any()):
        # Whole sequences: causal alone keeps every real query off the padding at the end.
        real = torch.arange(width, device=device)[None, :] < lengths[:, None]
        index = torch.where(real, sequences, torch.zeros_like(sequences))
        if width == 0:
            index, real = index.new_zeros(g, 1), real.new_zeros(g, 1)
        return AttentionBlock(index, index, None, real)
    count = lengths - start
    q = max(1, int(count.max())) if g else 1
    step = torch.arange(q, device=device)
    slot = start[:, None] + step[None, :]  # [G, Q] the query's place in its sequence
    real = step[None, :] < count[:, None]
    slot = torch.where(real, slot, torch.zeros_like(slot))
    queries = torch.where(real, sequences.gather(1, slot.clamp(max=max(0, width - 1))) - n_past,
                          torch.zeros_like(slot))
    key_slot = torch.arange(width, device=device)
    allowed = (key_slot[None, None, :] <= slot[:, :, None]) \
        & (key_slot[None, :] < lengths[:, None])[:, None, :]
    keys = torch.where(key_slot[None, :] < lengths[:, None], sequences,
                       torch.zeros_like(sequences))
    bias = torch.zeros(allowed.shape, dtype=dtype, device=device)
    bias = bias.masked_fill(~allowed, torch.finfo(dtype).min)
    return AttentionBlock(queries, keys, bias[:, None], real)


@dataclass
class TokenGraph:
    """The attention blocks of one forward and, for each of its ``T`` tokens, the row of the
    blocks' concatenated query slots that holds its output (every token queries exactly once)."""

    blocks: list[AttentionBlock]
    order: torch.Tensor  # [T] long

    @classmethod
    def of(cls, blocks: list[AttentionBlock], n_tokens: int) -> TokenGraph:
        device = blocks[0].queries.device
        order = torch.full((n_tokens,), -1, dtype=torch.long, device=device)
        offset = 0
        for b in blocks:
            flat = torch.nonzero(b.real.reshape(-1)).squeeze(-1)
            order[b.queries.reshape(-1)[flat]] = flat + offset
            offset += b.real.numel()
        if n_tokens and int(order.min()) < 0:
            raise ValueError("every token must be a query of exactly one attention block")
        return cls(blocks, order)


Past = list[torch.Tensor]  # per layer: keys and values side by side, [P, 2 * width]
# Per layer, pieces of a past (rows of one Past each, in key-pool order): the key pool is
# concatenated once from them and this forward's keys and values, not copied twice.
PastPieces = list[list[torch.Tensor]]


def dropout(x: torch.Tensor, p: float, training: bool) -> torch.Tensor:
    """``F.dropout``'s distribution (keep with probability ``1 - p``, scale by ``1 / (1 - p)``)
    from one uniform 31-bit integer per element (``random_`` on int32: ``[0, 2^31)``): torch's
    CPU Bernoulli sampler costs twice as much, a float draw a fifth more."""
    if not training or p <= 0.0:
        return x
    keep = torch.empty_like(x, dtype=torch.int32).random_() >= round(p * 2 ** 31)
    return x * (keep * (1.0 / (1.0 - p)))


def gather(x: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """The rows ``x[index]`` (any shape of ``index``, flattened): ``index_select``, which on
    CPU copies rows about twice as fast as advanced indexing does."""
    return x.index_select(0, index.reshape(-1))


def _key_pool(past: torch.Tensor | list[torch.Tensor], kv: torch.Tensor) -> torch.Tensor:
    """One layer's key pool: its ``past`` (a tensor, or pieces of one) then ``kv``."""
    pieces = [past] if isinstance(past, torch.Tensor) else past
    return torch.cat([*pieces, kv])


def _last_layer_plan(graph: TokenGraph, first: int
                     ) -> tuple[list[int], torch.Tensor, bool]:
    """For a last layer whose outputs are needed only from token ``first`` on: the blocks to
    run (those with a query token from ``first`` on), where each of those tokens' outputs lie
    in the concatenation of these blocks' query slots, and whether these blocks query only such
    tokens (then no query of an earlier token is computed at all)."""
    keep, only_late, offsets, kept_offsets = [], True, [], []
    start = kept = 0
    for i, b in enumerate(graph.blocks):
        offsets.append(start)
        kept_offsets.append(kept)
        start += b.real.numel()
        late = b.real & (b.queries >= first)
        if bool(late.any()):
            keep.append(i)
            kept += b.real.numel()
            only_late = only_late and bool(torch.equal(late, b.real))
    device = graph.order.device
    offset = torch.tensor(offsets, device=device)
    shift = torch.tensor(kept_offsets, device=device) - offset
    order = graph.order[first:]
    # The block of each slot: the last one starting at or before it (skipped blocks hold none).
    block = torch.bucketize(order, offset, right=True) - 1
    return keep, order + shift[block], only_late


def forward(backbone: nn.Module, shape: GPT2Shape, embeds: torch.Tensor,
            positions: torch.Tensor, graph: TokenGraph, past: Past | PastPieces | None = None,
            keep_kv: bool = False, first_output: int = 0
            ) -> tuple[torch.Tensor, Past | None]:
    """``GPT2Model(inputs_embeds=...)`` on flat tokens ``embeds [T, d]``: the final hidden
    states of tokens ``first_output:`` (``[T - first_output, d]``) and, with ``keep_kv``, each
    layer's keys and values of all these tokens (``past`` of a later forward: the key pool is
    ``past`` then these tokens; ``past`` may also give each layer's as pieces, ``PastPieces``).

    ``first_output``: the tokens before it are read only through their keys and values by
    later tokens (a shared prefix under a readout of the nodes alone), so the last layer
    computes just their keys and values: no query, attention, projection, MLP or final
    layer norm. The outputs that are returned are the same as without it.

    Dropout (embedding, residual, attention weights) follows ``backbone.training`` with the
    config's rates, as in the HF module."""
    training = backbone.training
    h, hd, d = shape.n_head, shape.head_dim, shape.n_embd
    x = embeds + backbone.wpe(positions)
    x = dropout(x, shape.embd_pdrop, training)
    kept: Past = []
    last = len(backbone.h) - 1
    for layer, block in enumerate(backbone.h):
        attn = block.attn
        blocks, order, first = graph.blocks, graph.order, 0
        a = F.layer_norm(x, (d,), block.ln_1.weight, block.ln_1.bias, block.ln_1.eps)
        if layer == last and first_output > 0:
            keep, order, only_late = _last_layer_plan(graph, first_output)
            blocks = [graph.blocks[i] for i in keep]
            # Without a block that queries an early token, those tokens need only K and V.
            first = first_output if only_late else 0
        if first:
            w, bias = attn.c_attn.weight, attn.c_attn.bias
            late = torch.addmm(bias, a[first:], w)  # [T - first, 3d]
            kv = torch.cat([torch.addmm(bias[d:], a[:first], w[:, d:]), late[:, d:]])
            q_all = late[:, :d]
        else:
            qkv = torch.addmm(attn.c_attn.bias, a, attn.c_attn.weight)  # [T, 3d]
            kv, q_all = qkv[:, d:], qkv[:, :d]
        if keep_kv:
            kept.append(kv)
        kv_pool = _key_pool(past[layer], kv) if past is not None else kv
        outs = []
        for b in blocks:
            rows, width = b.queries.shape
            if b.bias is None and not first:  # keys are the queries: one gather
                qb, kb, vb = gather(qkv, b.queries).view(rows, width, 3, h, hd).permute(
                    2, 0, 3, 1, 4)
            else:
                # Padding slots hold index 0; clamped, they stay in range of the late queries.
                queries = (b.queries - first).clamp(min=0) if first else b.queries
                qb = gather(q_all, queries).view(rows, width, h, hd).transpose(1, 2)
                keys = b.queries if b.bias is None else b.keys  # no bias: no past either
                kb, vb = gather(kv_pool, keys).view(rows, -1, 2, h, hd).permute(
                    2, 0, 3, 1, 4)
            ob = F.scaled_dot_product_attention(
                qb, kb, vb, attn_mask=b.bias, is_causal=b.bias is None,
                dropout_p=shape.attn_pdrop if training else 0.0, scale=shape.scaling(layer))
            outs.append(ob.transpose(1, 2).reshape(rows * width, d))
        if layer == last and first_output > 0:
            x = x[first_output:]
        a = gather(outs[0] if len(outs) == 1 else torch.cat(outs), order)
        a = torch.addmm(attn.c_proj.bias, a, attn.c_proj.weight)
        x = x + dropout(a, shape.resid_pdrop, training)
        mlp = block.mlp
        a = F.layer_norm(x, (d,), block.ln_2.weight, block.ln_2.bias, block.ln_2.eps)
        a = mlp.act(torch.addmm(mlp.c_fc.bias, a, mlp.c_fc.weight))
        a = torch.addmm(mlp.c_proj.bias, a, mlp.c_proj.weight)
        x = x + dropout(a, shape.resid_pdrop, training)
    ln = backbone.ln_f
    return F.layer_norm(x, (d,), ln.weight, ln.bias, ln.eps), (kept if keep_kv else None)
