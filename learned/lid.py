"""The LID policy (Li et al. 2022): a pre-trained language model as the policy's trunk.

Reading order of ``encode``, one decision step:

1. goal and history token ids -> embeddings (the LM's own table unless a segment uses a learned
   table; through a fixed vocabulary permutation for the random-string variant);
2. each observed node -> mean of its class-name token embeddings, ++ Linear(state multi-hot),
   ++ MLP(centre, offset to agent, size), projected to the LM width;
3. ``[goal | history | nodes]``, packed without padding gaps, as ``inputs_embeds`` (with an
   attention mask) through the LM;
4. masked mean pooling over every real position -> the context vector;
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

from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn

from learned.backbones import build_backbone, parse_backbone
from learned.encoders import InputEncoder, gather_positions, masked_mean, pack_segments
from learned.features import Batch, FeatureConfig, Vocab
from learned.packing import PrefixCache, is_causal, packed_forward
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


def max_positions(model: nn.Module) -> int | None:
    config = model.config
    for name in ("n_positions", "max_position_embeddings"):
        value = getattr(config, name, None)
        if isinstance(value, int):
            return value
    return None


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
        # The compact GPT-2 forward; False forces the Hugging Face one (the tests compare them).
        self.compact = is_causal(backbone)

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
            return packed_forward(self.backbone, goal, batch.goal_mask, *hist, nodes,
                                  batch.node_mask, batch.layout)
        segments = [goal, nodes]
        masks = [batch.goal_mask, batch.node_mask]
        if self.features.use_history:
            segments.insert(1, history)
            masks.insert(1, batch.history_mask)
        inputs, mask, positions = pack_segments(segments, masks)
        hidden = self.backbone(inputs_embeds=inputs, attention_mask=mask.long()).last_hidden_state
        context = masked_mean(hidden, mask, dim=1)
        return context, gather_positions(hidden, positions[-1])

    def new_cache(self) -> PrefixCache | None:
        return PrefixCache() if self.compact else None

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
        return cache.step(self.backbone, keys, goals, histories, embed, nodes, batch.node_mask)
