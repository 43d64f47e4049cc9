"""The named policies of the LID comparison, each a family plus settings.

=====================  ====================================================================
name                   what it is
=====================  ====================================================================
lid                    LM (ft): pretrained backbone, fine-tuned, with history
lid-scratch            LM (scratch): the same architecture, freshly initialised
lid-nohist             LM (ft) without the history segment
lid-scratch-nohist     LM (scratch) without the history segment
lid-random-string      LM (ft) reading a fixed permutation of the token vocabulary
lid-learned-goal       LM (ft), goal tokens through a fresh learned table
lid-learned-history    ... history tokens through a fresh learned table
lid-learned-obs        ... observation class names through a fresh learned table
lid-learned-all        ... all three
mlp-n                  segment means concatenated, MLP trunk
mlp-1                  segment means averaged, MLP trunk
lstm                   LSTM over the LID input sequence
=====================  ====================================================================
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from learned.features import FeatureConfig, Vocab
from learned.policy import Policy, family_class
from symplan.errors import InputError

RANDOM_STRING_SEED = 2022  # fixed: every random-string run reads the same nonsense


@dataclass(frozen=True)
class Variant:
    family: str
    settings: dict = field(default_factory=dict)
    use_history: bool = True
    uses_backbone: bool = True  # False: the backbone only lends its tokenizer
    default_lr: float = 1e-4


# Every LID variant reads its context from the node outputs and lets the nodes attend to one
# another before the heads (``LIDConfig.pooling``/``node_layers``; docs/learned.md has the
# measurements): with LID's plain mean over every position, a causal scratch GPT-2 stayed at
# the majority verb on household data.
LID_READOUT = {"pooling": "observation", "node_layers": 1}


def _lid(init: str = "pretrained", history: bool = True, **settings) -> Variant:
    return Variant("lid", {"init": init, **LID_READOUT, **settings}, use_history=history)


VARIANTS: dict[str, Variant] = {
    "lid": _lid(),
    "lid-scratch": _lid("scratch"),
    "lid-nohist": _lid(history=False),
    "lid-scratch-nohist": _lid("scratch", history=False),
    "lid-random-string": _lid(random_string_seed=RANDOM_STRING_SEED),
    "lid-learned-goal": _lid(learned_encodings=("goal",)),
    "lid-learned-history": _lid(learned_encodings=("history",)),
    "lid-learned-obs": _lid(learned_encodings=("observation",)),
    "lid-learned-all": _lid(learned_encodings=("goal", "history", "observation")),
    "mlp-n": Variant("mlp", {"combine": "concat"}, uses_backbone=False, default_lr=1e-3),
    "mlp-1": Variant("mlp", {"combine": "mean"}, uses_backbone=False, default_lr=1e-3),
    "lstm": Variant("lstm", {}, uses_backbone=False, default_lr=1e-3),
}


def get_variant(name: str) -> Variant:
    if name not in VARIANTS:
        raise InputError(f"unknown policy {name!r}; expected one of {', '.join(VARIANTS)}",
                         "--policy")
    return VARIANTS[name]


def variant_features(name: str, base: FeatureConfig) -> FeatureConfig:
    return dataclasses.replace(base, use_history=get_variant(name).use_history)


def build_policy(name: str, backbone: str, text_vocab_size: int, vocab: Vocab,
                 features: FeatureConfig, overrides: dict | None = None) -> Policy:
    """A freshly initialised policy (seed torch's global RNG before calling)."""
    variant = get_variant(name)
    cls = family_class(variant.family)
    settings = {**variant.settings, **(overrides or {}), "text_vocab_size": text_vocab_size}
    if variant.uses_backbone:
        settings["backbone"] = backbone
    fields = {f.name for f in dataclasses.fields(cls.config_class)}
    unknown = set(settings) - fields
    if unknown:
        raise InputError(f"policy {name!r} has no settings {sorted(unknown)}")
    config = cls.config_class(**settings)
    features = variant_features(name, features)
    if hasattr(cls, "create"):
        return cls.create(config, vocab, features)
    return cls(config, vocab, features)
