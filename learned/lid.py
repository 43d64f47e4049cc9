"""The LID policy (Li et al. 2022): a pre-trained language model as the policy's trunk.

Reading order of ``encode``, one decision step:

1. goal and history token ids -> embeddings (the LM's own table unless a segment uses a learned
   table; through a fixed vocabulary permutation for the random-string variant);
2. each observed node -> mean of its class-name token embeddings, ++ Linear(state multi-hot),
   ++ MLP(centre, offset to agent, size), projected to the LM width;
3. ``[goal | history | nodes]``, packed without padding gaps, as ``inputs_embeds`` (with an
   attention mask) through the LM;
4. masked mean pooling -> the context vector: over every real position (``pooling="mean"``,
   LID's reading) or over the observation nodes' outputs only (``pooling="observation"``, see
   ``LIDConfig.pooling`` for why a causal backbone needs it);
5. verb head on the context; object heads attend from the context over the LM outputs at the node
   positions, invisible nodes masked out (``learned/heads.py``).

Any Hugging Face model that takes ``inputs_embeds`` and ``attention_mask`` works as the trunk:
GPT-2 (the paper's), or the BERT-style MiniLM that ships with a PyPI package here. A GPT-2 runs
through the compact forward of ``learned/gpt2.py`` on the HF module's own weights (the same
numbers, on real tokens only, without padding), and computes the goal and history that steps
share only once: for a packed batch (``collate(pack=True)``) and, during evaluation, across an
episode's steps (``encode_cached``); ``learned/packing.py`` explains why the numbers are the
same. Any other model keeps the Hugging Face forward.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from learned.backbones import build_backbone, parse_backbone
from learned.encoders import InputEncoder, gather_positions, masked_mean, pack_segments
from learned.features import Batch, FeatureConfig, Vocab
from learned.packing import PrefixCache, flat_index, is_causal, packed_forward
from learned.policy import Policy
from symplan.errors import InputError


@dataclass(frozen=True)
class LIDConfig:
    backbone: str = "gpt2"  # hub name, local directory, or built-in "tiny-gpt2"/"small-gpt2[:k=v]"
    init: str = "pretrained"  # or "scratch": same architecture, fresh weights
    text_vocab_size: int = 0  # the tokenizer's size (set when the policy is created)
    learned_encodings: tuple[str, ...] = ()  # subset of goal, history, observation
    random_string_seed: int | None = None  # set: permute the token vocabulary with this seed
    state_width: int = 128
    position_width: int = 128
    # Which outputs the context vector averages. "mean": every real position, as LID describes
    # it (and what a policy saved before this field existed was trained with). "observation":
    # the node outputs only. In a causal LM (GPT-2) a goal or history token cannot attend to
    # what comes after it, so its output is the same at every step of an episode (goal) or of
    # a history block: those positions are most of the sequence, and their mean drowns what
    # changes between steps. Only the node outputs, the last segment, have read the goal, the
    # history and the observation; averaging them is still masked mean pooling, over the
    # positions that carry the step (docs/learned.md has the measurements).
    pooling: str = "mean"
    # Bidirectional transformer layers over the LM's node outputs, before the heads (0: none,
    # what a policy saved before this field existed has). The household lists rooms, then
    # furniture, then items; in a causal LM a piece of furniture therefore cannot attend to
    # the items on or in it, so the key the object head scores for "walk to the counter"
    # cannot say what lies on the counter. One such layer lets every node read every other.
    node_layers: int = 0

    def __post_init__(self) -> None:
        if self.pooling not in POOLING:
            raise InputError(f"unknown LID pooling {self.pooling!r}; expected one of "
                             f"{', '.join(POOLING)}")
        if self.node_layers < 0:
            raise InputError(f"node_layers must be 0 or more, found {self.node_layers}")


POOLING = ("mean", "observation")


def _without_key_bias_grad(grad: torch.Tensor, width: int) -> torch.Tensor:
    """The gradient of an attention ``in_proj_bias`` (query, key, value) with the key part 0."""
    grad = grad.clone()
    grad[width:2 * width] = 0.0
    return grad


def max_positions(model: nn.Module) -> int | None:
    config = model.config
    for name in ("n_positions", "max_position_embeddings"):
        value = getattr(config, name, None)
        if isinstance(value, int):
            return value
    return None


def _on_tokens_supported(layer: nn.TransformerEncoderLayer) -> bool:
    """Whether ``_node_layers_on_tokens`` computes what this layer does: the configuration
    ``LIDPolicy`` builds (pre-norm, erf GELU, no dropout or only outside training, one packed
    input projection with biases)."""
    attn = layer.self_attn
    no_dropout = not layer.training or all(
        p == 0.0 for p in (layer.dropout.p, layer.dropout1.p, layer.dropout2.p, attn.dropout))
    return (layer.norm_first and layer.activation is F.gelu and no_dropout
            and attn.batch_first and attn._qkv_same_embed_dim and attn.in_proj_bias is not None
            and attn.bias_k is None and not attn.add_zero_attn)


def _node_layers_on_tokens(layers: nn.ModuleList, node_hidden: torch.Tensor,
                           mask: torch.Tensor) -> torch.Tensor:
    """``nn.TransformerEncoderLayer``\\ s (pre-norm) over each row's real nodes, on their own
    weights: the linear layers, layer norms and GELU run on the real nodes only, as one flat
    ``[nodes, width]`` tensor (a quarter of the padded rows' slots are padding), and only
    attention is padded, each row's keys masked to its real nodes. Padded slots come back 0, as
    from the module path (``tests/learned/test_learned_gpt2.py`` compares the two)."""
    rows, width = mask.shape
    d = node_hidden.shape[-1]
    if rows * width == 0:
        return node_hidden
    real = mask.reshape(-1)
    slots = torch.nonzero(real).squeeze(-1)  # each real node's slot in [rows * width]
    # Row r's slot j: its node's place among the real ones (0 for padding, masked as a key).
    table = flat_index(mask, 0)
    bias = torch.zeros(rows, 1, 1, width, dtype=node_hidden.dtype, device=node_hidden.device)
    bias = bias.masked_fill(~mask[:, None, None, :], torch.finfo(node_hidden.dtype).min)
    x = node_hidden.reshape(-1, d).index_select(0, slots)
    for layer in layers:
        attn = layer.self_attn
        h = attn.num_heads
        a = F.layer_norm(x, (d,), layer.norm1.weight, layer.norm1.bias, layer.norm1.eps)
        qkv = F.linear(a, attn.in_proj_weight, attn.in_proj_bias)
        q, k, v = qkv.index_select(0, table.reshape(-1)).view(rows, width, 3, h, d // h).permute(
            2, 0, 3, 1, 4)
        o = F.scaled_dot_product_attention(q, k, v, attn_mask=bias)
        o = o.transpose(1, 2).reshape(rows * width, d).index_select(0, slots)
        x = x + F.linear(o, attn.out_proj.weight, attn.out_proj.bias)
        a = F.layer_norm(x, (d,), layer.norm2.weight, layer.norm2.bias, layer.norm2.eps)
        x = x + layer.linear2(F.gelu(layer.linear1(a)))
    out = node_hidden.new_zeros(rows * width, d)
    out = out.index_copy(0, slots, x)
    return out.view(rows, width, d)


class LIDPolicy(Policy):
    family = "lid"
    config_class = LIDConfig

    def __init__(self, config: LIDConfig, vocab: Vocab, features: FeatureConfig,
                 backbone: nn.Module) -> None:
        super().__init__(config, vocab, features)
        self.backbone = backbone
        width = int(backbone.config.hidden_size)
        limit = max_positions(backbone)
        longest = features.max_goal_tokens + features.max_history_tokens * features.use_history \
            + features.max_nodes
        if limit is not None and longest > limit:
            raise InputError(f"feature limits allow sequences of {longest} positions, but "
                             f"backbone {config.backbone!r} has only {limit}")
        self.encoder = InputEncoder(
            config.text_vocab_size, width, len(vocab.states),
            learned=config.learned_encodings, random_string_seed=config.random_string_seed,
            state_width=config.state_width, position_width=config.position_width)
        self.heads = self.make_heads(width, width)
        # Made after the heads, so that the other weights are initialised as without it.
        self.node_layers = nn.ModuleList(
            nn.TransformerEncoderLayer(width, max(1, width // 64), 2 * width, dropout=0.0,
                                       activation="gelu", batch_first=True, norm_first=True)
            for _ in range(config.node_layers))
        for layer in self.node_layers:
            # The key bias adds the same amount to every score of a query, which the softmax
            # ignores: its exact gradient is zero, and AdamW would turn rounding noise in it
            # into full-size steps (runs with different --procs would then drift apart).
            layer.self_attn.in_proj_bias.register_hook(
                functools.partial(_without_key_bias_grad, width=width))
        # The compact GPT-2 forward; False forces the Hugging Face one (the tests compare them).
        self.compact = is_causal(backbone)
        # The node layers on real nodes only; False forces the torch module on padded rows.
        self.compact_node_layers = True

    @classmethod
    def create(cls, config: LIDConfig, vocab: Vocab, features: FeatureConfig) -> LIDPolicy:
        """A policy for training: pretrained or scratch backbone as the config says."""
        backbone = build_backbone(parse_backbone(config.backbone), config.init,
                                  config.text_vocab_size)
        return cls(config, vocab, features, backbone)

    @classmethod
    def build_for_loading(cls, config: LIDConfig, vocab: Vocab, features: FeatureConfig,
                          directory: Path) -> LIDPolicy:
        from transformers import AutoConfig, AutoModel

        backbone = AutoModel.from_config(AutoConfig.from_pretrained(str(directory / "backbone")))
        return cls(config, vocab, features, backbone)

    def save_extra(self, directory: Path) -> None:
        self.backbone.config.save_pretrained(str(directory / "backbone"))

    def encode(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
        goal, history, nodes = self.encoder(batch, self.backbone.get_input_embeddings())
        if self.compact:
            # Steps sharing goal and history (a packed batch) compute that prefix once.
            hist = (history, batch.history_mask) if self.features.use_history else (None, None)
            context, node_hidden = packed_forward(self.backbone, goal, batch.goal_mask, *hist,
                                                  nodes, batch.node_mask, batch.layout,
                                                  prefix_outputs=self._reads_prefix)
            return self._readout(context, node_hidden, batch)
        segments = [goal, nodes]
        masks = [batch.goal_mask, batch.node_mask]
        if self.features.use_history:
            segments.insert(1, history)
            masks.insert(1, batch.history_mask)
        inputs, mask, positions = pack_segments(segments, masks)
        hidden = self.backbone(inputs_embeds=inputs, attention_mask=mask.long()).last_hidden_state
        node_hidden = gather_positions(hidden, positions[-1])
        return self._readout(masked_mean(hidden, mask, dim=1), node_hidden, batch)

    def _readout(self, mean: torch.Tensor | None, node_hidden: torch.Tensor, batch: Batch
                 ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(context, node features)`` from the LM's mean over every position and its node
        outputs, as ``config.pooling`` and ``config.node_layers`` say."""
        if self.node_layers and self.compact_node_layers and all(
                _on_tokens_supported(layer) for layer in self.node_layers):
            node_hidden = _node_layers_on_tokens(self.node_layers, node_hidden, batch.node_mask)
        elif self.node_layers:
            mask = batch.node_mask
            # A row without a visible node attends to its (zero) first slot, not to nothing.
            ignore = ~(mask | ~mask.any(1, keepdim=True) & (torch.arange(
                mask.shape[1], device=mask.device) == 0))
            for layer in self.node_layers:
                node_hidden = layer(node_hidden, src_key_padding_mask=ignore)
            node_hidden = node_hidden.masked_fill(~mask.unsqueeze(-1), 0.0)
        if self.config.pooling == "observation":
            return masked_mean(node_hidden, batch.node_mask, dim=1), node_hidden
        return mean, node_hidden

    @property
    def _reads_prefix(self) -> bool:
        """Whether the context reads the goal and history outputs (only the mean pooling does;
        otherwise the compact forward computes just their keys and values in the last layer)."""
        return self.config.pooling == "mean"

    def new_cache(self) -> PrefixCache | None:
        return PrefixCache(prefix_outputs=self._reads_prefix) if self.compact else None

    def encode_cached(self, batch: Batch, cache: PrefixCache, keys: list
                      ) -> tuple[torch.Tensor, torch.Tensor]:
        """``encode`` with each row's goal and history outputs kept in ``cache`` under its key
        (one per live episode), so a step computes only what changed since the last one."""
        table = self.backbone.get_input_embeddings()

        def embed(segment: str, ids: list[int]) -> torch.Tensor:
            return self.encoder.lookup(segment, torch.tensor(ids, device=table.weight.device),
                                       table)

        goal_len = batch.goal_mask.sum(1).tolist()
        goals = [row[:n] for row, n in zip(batch.goal_ids.tolist(), goal_len, strict=True)]
        if self.features.use_history:
            hist_len = batch.history_mask.sum(1).tolist()
            histories = [row[:n] for row, n in zip(batch.history_ids.tolist(), hist_len,
                                                   strict=True)]
        else:
            histories = [[] for _ in goals]
        nodes = self.encoder.encode_nodes(batch, table)
        context, node_hidden = cache.step(self.backbone, keys, goals, histories, embed, nodes,
                                          batch.node_mask)
        return self._readout(context, node_hidden, batch)
