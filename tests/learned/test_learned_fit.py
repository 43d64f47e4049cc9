"""The LID policy can fit household expert data: the readout fix of issue 5.

With LID's plain mean over every position, a causal scratch GPT-2 predicted the majority verb
for the whole of a short run on household steps (about 43% of them); reading the context from
the node outputs, after one bidirectional layer over the nodes (``LIDConfig.pooling`` and
``node_layers``, the LID variants' default), it fits them. Also: both forwards of the new
readout agree, and a policy saved before the fields existed loads with the readout it was
trained with.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("transformers")

from learned.backbones import load_tokenizer, parse_backbone  # noqa: E402
from learned.data import row_to_step, scan_vocab, step_files  # noqa: E402
from learned.features import IGNORE, FeatureConfig, Featurizer, TextEncoder, collate  # noqa: E402
from learned.lid import LIDConfig  # noqa: E402
from learned.policy import load_policy, save_policy  # noqa: E402
from learned.variants import build_policy  # noqa: E402
from symplan.errors import InputError  # noqa: E402

BACKBONE = "tiny-gpt2:n_layer=2,n_embd=64,n_head=2"
FEATURES = FeatureConfig(history_mode="blocks")


@pytest.fixture(scope="module")
def household(tmp_path_factory):
    """Eight expert episodes of the household train split (about 240 steps, 2 s to collect)."""
    from symplan.data.collection import CollectConfig, collect

    out = tmp_path_factory.mktemp("household") / "data"
    collect(CollectConfig(split="train", episodes=8, seed=0, shard_size=8), out)
    vocab, classes, _ = scan_vocab(out)
    tokenizer = load_tokenizer(parse_backbone(BACKBONE), classes)
    import pyarrow.parquet as pq

    rows = [r for f in step_files(out) for r in pq.read_table(f).to_pylist()]
    return out, vocab, tokenizer, rows


def _policy(household, **overrides):
    _, vocab, tokenizer, _ = household
    torch.manual_seed(0)
    return build_policy("lid-scratch", BACKBONE, len(tokenizer), vocab, FEATURES, overrides)


def _steps(household, policy):
    _, vocab, tokenizer, rows = household
    featurizer = Featurizer(TextEncoder(tokenizer), vocab, policy.features)
    return featurizer.encode_all([row_to_step(r, features=policy.features) for r in rows])


def test_lid_fits_household_steps(household):
    """15 epochs of shuffled batches: the verb is learned, not stuck at the majority verb.

    The old readout (``pooling="mean", node_layers=0``) ends this run at 46% verb accuracy
    (43% for 10 epochs: the majority verb); the default reaches 85% (docs/learned.md)."""
    _, vocab, _, _ = household
    policy = _policy(household)
    assert (policy.config.pooling, policy.config.node_layers) == ("observation", 1)
    steps = _steps(household, policy)
    n_states, arity = len(vocab.states), vocab.max_arity
    optimizer = torch.optim.AdamW(policy.parameters(), lr=2e-3, weight_decay=0.01)
    rng = np.random.default_rng(0)
    policy.train()
    for _ in range(15):
        order = rng.permutation(len(steps))
        for i in range(0, len(order), 32):
            loss, _ = policy.loss(collate([steps[j] for j in order[i:i + 32]], n_states, arity))
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(policy.parameters(), 1.0)
            optimizer.step()
    policy.eval()
    batch = collate(steps, n_states, arity)
    with torch.no_grad():
        logits = policy(batch)
    majority = np.bincount(batch.verb.numpy()).max() / batch.size
    verb_acc = float((logits.verb.argmax(-1) == batch.verb).float().mean())
    labelled = batch.objects[:, 0] != IGNORE
    object_acc = float((logits.objects[0].argmax(-1)[labelled]
                        == batch.objects[labelled, 0]).float().mean())
    assert majority < 0.5
    assert verb_acc > 0.6, verb_acc
    assert object_acc > 0.75, object_acc


def test_readout_forwards_agree(household):
    """The compact (packed) GPT-2 forward and the Hugging Face one give the same readout."""
    _, vocab, _, _ = household
    policy = _policy(household).eval()
    steps = _steps(household, policy)[:40]
    plain = collate(steps, len(vocab.states), vocab.max_arity)
    packed = collate(steps, len(vocab.states), vocab.max_arity, pack=True)
    with torch.no_grad():
        context, nodes = policy.encode(packed)
        policy.compact = False
        hf_context, hf_nodes = policy.encode(plain)
    assert (context - hf_context).abs().max() < 1e-5
    assert ((nodes - hf_nodes).abs() * plain.node_mask[..., None]).max() < 1e-5


def test_saved_policies_keep_their_readout(household, tmp_path):
    """A policy.json without the readout fields (saved before they existed) rebuilds LID's
    plain mean with no node layers, the architecture its weights belong to; weights of one
    architecture never load silently into the other; an unknown pooling is refused."""
    _, _, tokenizer, _ = household
    old = _policy(household, pooling="mean", node_layers=0)
    save_policy(old, tmp_path / "old", tokenizer)
    meta_path = tmp_path / "old" / "policy.json"
    meta = json.loads(meta_path.read_text())
    for name in ("pooling", "node_layers"):
        del meta["config"][name]
    meta_path.write_text(json.dumps(meta))
    loaded, _ = load_policy(tmp_path / "old")
    assert (loaded.config.pooling, loaded.config.node_layers) == ("mean", 0)
    # The weights of a policy with a node layer under a config without one: a clear error.
    new = _policy(household)
    save_policy(new, tmp_path / "new", tokenizer)
    meta_path = tmp_path / "new" / "policy.json"
    meta = json.loads(meta_path.read_text())
    meta["config"]["node_layers"] = 0
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(InputError, match="node_layers"):
        load_policy(tmp_path / "new")
    with pytest.raises(InputError, match="pooling"):
        dataclasses.replace(LIDConfig(), pooling="max")
