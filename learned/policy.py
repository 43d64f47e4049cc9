"""The interface every policy family implements, and saving/loading a trained policy.

A family (``lid``, ``mlp``, ``lstm``) is one module with a config dataclass and a ``Policy``
subclass that only says how to turn a ``Batch`` into a context vector and per-node features;
encoders, heads, loss and decoding are shared, so the families differ exactly where the paper's
comparison says they do.

A saved policy is a directory any later process can rebuild without the training data or the
original backbone path::

    policy.json        family, config, vocabulary, feature limits
    model.safetensors  every weight (the language model's included)
    tokenizer/         the tokenizer the text was encoded with
    backbone/          the language model's config (families with one)
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, ClassVar

import torch
from torch import nn

from learned.features import Batch, FeatureConfig, Vocab
from learned.heads import ActionHeads, ActionLogits, Decision, action_loss
from symplan.errors import InputError

# family name -> "module:class"; strings so that importing this module imports no family.
FAMILIES = {
    "lid": "learned.lid:LIDPolicy",
    "mlp": "learned.baselines_mlp:MLPPolicy",
    "lstm": "learned.baselines_lstm:LSTMPolicy",
}
POLICY_FORMAT = 1


def family_class(name: str) -> type[Policy]:
    if name not in FAMILIES:
        raise InputError(f"unknown policy family {name!r}; expected one of {sorted(FAMILIES)}")
    module, cls = FAMILIES[name].split(":")
    return getattr(importlib.import_module(module), cls)


class Policy(nn.Module):
    family: ClassVar[str]
    config_class: ClassVar[type]

    def __init__(self, config: Any, vocab: Vocab, features: FeatureConfig) -> None:
        super().__init__()
        self.config = config
        self.vocab = vocab
        self.features = features

    def make_heads(self, width: int, node_width: int) -> ActionHeads:
        return ActionHeads(width, node_width, self.vocab.verb_arity)

    # -- what a family provides -------------------------------------------------------------
    def encode(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
        """``(context [B, W], node features [B, N, W'])``."""
        raise NotImplementedError

    def save_extra(self, directory: Path) -> None:
        """Files beyond the weights that rebuilding the architecture needs."""

    @classmethod
    def build_for_loading(cls, config: Any, vocab: Vocab, features: FeatureConfig,
                          directory: Path) -> Policy:
        """The architecture with untrained weights; ``load_policy`` fills them in."""
        return cls(config, vocab, features)

    # -- shared -----------------------------------------------------------------------------
    def forward(self, batch: Batch) -> ActionLogits:
        context, nodes = self.encode(batch)
        return self.heads(context, nodes, batch.node_mask, batch.verb, batch.objects)

    def loss(self, batch: Batch) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        return action_loss(self(batch), batch.verb, batch.objects)

    def new_cache(self) -> Any:
        """A cache of per-episode work for ``act(cache=...)``, or None if the family has none."""
        return None

    def encode_cached(self, batch: Batch, cache: Any, keys: list
                      ) -> tuple[torch.Tensor, torch.Tensor]:
        raise NotImplementedError

    @torch.no_grad()
    def act(self, batch: Batch, sample: torch.Tensor | None = None,
            generator: torch.Generator | None = None, cache: Any = None,
            keys: list | None = None) -> Decision:
        """Greedy actions; rows where ``sample`` is True are drawn from the policy instead.

        ``cache`` (from ``new_cache``) with one key per row (per live episode) lets a family
        reuse what it computed for that episode's earlier steps; the decision is the same.
        """
        if cache is not None:
            context, nodes = self.encode_cached(batch, cache, keys)
        else:
            context, nodes = self.encode(batch)
        return self.heads.decode(context, nodes, batch.node_mask, sample, generator)


def config_to_json(config: Any) -> dict:
    return {k: (list(v) if isinstance(v, tuple) else v)
            for k, v in dataclasses.asdict(config).items()}


def config_from_json(cls: type, data: dict) -> Any:
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(data) - set(fields)
    if unknown:
        raise InputError(f"unknown {cls.__name__} fields {sorted(unknown)}")
    values = {k: (tuple(v) if isinstance(v, list) else v) for k, v in data.items()}
    return cls(**values)


def save_policy(policy: Policy, directory: str | Path, tokenizer, extra: dict | None = None
                ) -> Path:
    """Write the policy directory atomically: a reader sees the old one or the new one, whole."""
    from safetensors.torch import save_model

    directory = Path(directory)
    directory.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=directory.parent, prefix=f".{directory.name}."))
    try:
        meta = {
            "format": POLICY_FORMAT,
            "family": policy.family,
            "config": config_to_json(policy.config),
            "vocab": policy.vocab.to_json(),
            "features": policy.features.to_json(),
            **(extra or {}),
        }
        (tmp / "policy.json").write_text(json.dumps(meta, indent=2) + "\n")
        save_model(policy, str(tmp / "model.safetensors"))
        tokenizer.save_pretrained(str(tmp / "tokenizer"))
        policy.save_extra(tmp)
        if directory.exists():
            old = directory.with_name(f".{directory.name}.old")
            shutil.rmtree(old, ignore_errors=True)
            os.replace(directory, old)
            os.replace(tmp, directory)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, directory)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return directory


def read_policy_meta(directory: str | Path) -> dict:
    path = Path(directory) / "policy.json"
    if not path.is_file():
        raise InputError(f"no saved policy here (expected {path})", str(path))
    try:
        meta = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise InputError(f"policy file is not valid JSON: {err.msg}", str(path), err.lineno,
                         err.colno) from err
    if meta.get("format") != POLICY_FORMAT:
        raise InputError(f"policy format {meta.get('format')!r}, expected {POLICY_FORMAT}",
                         str(path))
    return meta


def load_policy(directory: str | Path) -> tuple[Policy, Any]:
    """``(policy in eval mode, tokenizer)`` from a directory written by ``save_policy``."""
    from safetensors.torch import load_model
    from transformers import AutoTokenizer

    directory = Path(directory)
    meta = read_policy_meta(directory)
    cls = family_class(meta["family"])
    config = config_from_json(cls.config_class, meta["config"])
    vocab = Vocab.from_json(meta["vocab"])
    features = FeatureConfig.from_json(meta["features"])
    policy = cls.build_for_loading(config, vocab, features, directory)
    weights = directory / "model.safetensors"
    try:
        load_model(policy, str(weights))
    except RuntimeError as err:  # missing or unexpected tensors: another architecture's weights
        raise InputError(f"the weights do not fit the architecture policy.json describes "
                         f"(saved by another version?): {err}", str(weights)) from None
    tokenizer = AutoTokenizer.from_pretrained(str(directory / "tokenizer"))
    return policy.eval(), tokenizer
