"""Prefix sharing for causal backbones: packed training batches and the evaluation cache give
the per-step forward's numbers; history modes; batching by episode."""

from __future__ import annotations

import dataclasses

import pytest
import toyworld

torch = pytest.importorskip("torch")
pytest.importorskip("transformers")

from learned.data import ParquetSteps, row_to_step  # noqa: E402
from learned.features import FeatureConfig, Featurizer, TextEncoder, collate  # noqa: E402
from learned.packing import pack_layout  # noqa: E402
from learned.templates import PastAction  # noqa: E402
from learned.variants import build_policy  # noqa: E402

GPT2 = "tiny-gpt2:n_layer=2,n_embd=32,n_head=2"
TOL = 1e-5


def _episode_steps(toy_data, features, tokenizer, vocab, limit=60):
    """Encoded steps in data order (episodes one after another, steps in order)."""
    import pyarrow.parquet as pq

    from learned.data import step_files

    rows = pq.read_table(step_files(toy_data)[0]).to_pylist()[:limit]
    featurizer = Featurizer(TextEncoder(tokenizer), vocab, features)
    return rows, [featurizer.encode(row_to_step(r, features=features)) for r in rows]


def _policy(toy_setup, features, variant="lid-scratch", backbone=GPT2):
    vocab, _, tokenizer = toy_setup
    torch.manual_seed(0)
    return build_policy(variant, backbone, len(tokenizer), vocab, features).eval()


def _assert_same(a, b, node_mask):
    (c0, n0), (c1, n1) = a, b
    assert (c0 - c1).abs().max() < TOL
    assert ((n0 - n1).abs() * node_mask[..., None]).max() < TOL


# Sliding windows share only the goal; blocks share history too; a tiny token budget truncates
# histories (the oldest tokens cut), which must only reduce sharing, never change a number.
@pytest.mark.parametrize("features", [
    FeatureConfig(), FeatureConfig(history_mode="blocks"),
    FeatureConfig(history_mode="blocks", history_window=6, max_history_tokens=9),
    FeatureConfig(use_history=False)], ids=["sliding", "blocks", "truncated", "nohist"])
def test_packed_batch_equals_the_per_step_forward(toy_data, toy_setup, features):
    vocab, _, tokenizer = toy_setup
    _, steps = _episode_steps(toy_data, features, tokenizer, vocab)
    plain = collate(steps, len(vocab.states), vocab.max_arity)
    packed = collate(steps, len(vocab.states), vocab.max_arity, pack=True)
    assert packed.layout.units < len(steps)  # something is shared
    if features.history_mode == "blocks" and features.max_history_tokens > 9:
        assert packed.layout.units * 2 < len(steps)
    policy = _policy(toy_setup, features)
    with torch.no_grad():
        _assert_same(policy.encode(plain), policy.encode(packed), plain.node_mask)
        a, b = policy(plain), policy(packed)
    assert (a.verb - b.verb).abs().max() < TOL
    for x, y in zip(a.objects, b.objects, strict=True):
        visible = plain.node_mask
        assert ((x - y).abs()[visible]).max() < TOL
    # Training mode differs only by dropout; the gradients flow through the shared prefix.
    policy.train()
    loss, _ = policy.loss(packed)
    loss.backward()
    assert all(p.grad is not None for p in policy.backbone.parameters() if p.requires_grad
               and p.ndim > 1 and p.shape[0] != policy.backbone.config.n_positions)


def test_evaluation_cache_equals_the_per_step_forward(toy_data, toy_setup):
    """Episodes stepped in lock-step with a prefix cache per slot, histories growing, windows
    moving and a slot switching episodes: every step's output equals the uncached one."""
    vocab, _, tokenizer = toy_setup
    for features in (FeatureConfig(history_window=4), FeatureConfig(history_mode="blocks",
                                                                    history_window=4)):
        rows, steps = _episode_steps(toy_data, features, tokenizer, vocab, limit=80)
        policy = _policy(toy_setup, features)
        episodes: dict[str, list[int]] = {}
        for i, r in enumerate(rows):
            episodes.setdefault(r["episode_id"], []).append(i)
        lanes = [[], []]  # two slots, each running episodes one after another
        for k, idx in enumerate(episodes.values()):
            lanes[k % 2].extend(idx)
        cache = policy.new_cache()
        assert cache is not None
        with torch.no_grad():
            for t in range(min(len(lane) for lane in lanes)):
                part = [steps[lane[t]] for lane in lanes]
                batch = collate(part, len(vocab.states), vocab.max_arity)
                _assert_same(policy.encode(batch), policy.encode_cached(batch, cache, [0, 1]),
                             batch.node_mask)


def test_bidirectional_backbones_keep_the_per_step_forward(toy_data, toy_setup, tmp_path):
    """A BERT-style model lets the goal see the observation: nothing is shared, the layout is
    ignored and there is no evaluation cache."""
    from transformers import BertConfig, BertModel

    vocab, _, tokenizer = toy_setup
    BertModel(BertConfig(vocab_size=len(tokenizer), hidden_size=32, num_hidden_layers=1,
                         num_attention_heads=2, intermediate_size=64)).save_pretrained(
        tmp_path / "bert")
    features = FeatureConfig(history_mode="blocks")
    policy = _policy(toy_setup, features, "lid", str(tmp_path / "bert"))
    assert policy.new_cache() is None
    _, steps = _episode_steps(toy_data, features, tokenizer, vocab, limit=20)
    plain = collate(steps, len(vocab.states), vocab.max_arity)
    packed = collate(steps, len(vocab.states), vocab.max_arity, pack=True)
    with torch.no_grad():
        a, b = policy.encode(plain), policy.encode(packed)
    assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])


def test_history_modes():
    acts = [PastAction("walk", (f"room{i}",)) for i in range(9)]
    sliding = FeatureConfig(history_window=4)
    blocks = FeatureConfig(history_window=4, history_mode="blocks")  # blocks of 2 actions
    assert [sliding.history_start(n) for n in range(9)] == [0, 0, 0, 0, 0, 1, 2, 3, 4]
    assert [blocks.history_start(n) for n in range(9)] == [0, 0, 0, 0, 2, 2, 4, 4, 6]
    assert sliding.history_text(acts[:2]) == "I have walked to the room0, I have walked to the " \
        "room1."
    assert blocks.history_text(acts[:2]) == "I have walked to the room0. I have walked to the " \
        "room1."
    # Within a block each history is the previous one plus a sentence: token prefixes.
    assert blocks.history_text(acts[:5]).startswith(blocks.history_text(acts[:4]))
    # Left-out actions (history_offset) are accounted for.
    assert blocks.history_text(acts[4:7], offset=4) == blocks.history_text(acts[:7])
    assert FeatureConfig.from_json({"history_window": 3}).history_mode == "sliding"
    from symplan.errors import InputError

    with pytest.raises(InputError, match="history mode"):
        FeatureConfig(history_mode="tumbling")


def test_pack_layout_groups_consecutive_prefixes():
    layout = pack_layout([[1, 2], [1, 2], [1, 2], [3], [1, 2]],
                         [[], [5], [5, 6], [5], [5, 7]])
    assert layout.unit == [0, 0, 0, 1, 2]
    assert layout.history_ids == [[5, 6], [5], [5, 7]]
    assert layout.history == [0, 1, 2, 1, 2]


def test_episode_batches_cover_every_row_once_in_runs(tmp_path, toy_setup):
    vocab, _, tokenizer = toy_setup
    data = toyworld.write_dataset(tmp_path / "data", episodes=12, shards=2, row_group_rows=16)
    features = FeatureConfig(history_mode="blocks", history_window=6)
    featurizer = Featurizer(TextEncoder(tokenizer), vocab, features)

    def make(**kw):
        return ParquetSteps(data, featurizer, 8, seed=3, window_rows=40, episode_chunk=3, **kw)

    ds = make()
    seen = []
    for rows in ds.iter_rows(0):
        keys = [(r["episode_id"], r["step"]) for r in rows]
        seen += keys
        # Consecutive rows of one episode chunk are consecutive steps.
        for (e0, s0), (e1, s1) in zip(keys, keys[1:], strict=False):
            if e0 == e1 and s0 // 3 == s1 // 3:
                assert s1 == s0 + 1
    assert len(seen) == len(set(seen)) == ds.rows
    assert len(list(ds.iter_rows(0))) == ds.batches_in_epoch(0)  # planned from footers alone
    again = [[(r["episode_id"], r["step"]) for r in rows] for rows in make().iter_rows(0)]
    assert [k for b in again for k in b] == seen
    tail = [[(r["episode_id"], r["step"]) for r in rows] for rows in make().iter_rows(0, 5)]
    assert [k for b in tail for k in b] == [k for b in again[5:] for k in b]
    batch = next(iter(ds.iter_batches(0)))
    assert batch.layout is not None and batch.layout.units < batch.size
    assert dataclasses.replace(features).history_block == 3


def test_cached_rollouts_match_uncached_ones(toy_setup):
    from learned.evaluate import rollout

    _, _, tokenizer = toy_setup
    policy = _policy(toy_setup, FeatureConfig(history_mode="blocks", history_window=4))
    runs = [rollout(policy, tokenizer, toyworld.ToyEnv, "normal", 6, [0, 1], limit=12,
                    parallel=4, use_cache=c) for c in (True, False)]
    assert runs[0] == runs[1]
    assert sum(o.steps for o in runs[0]) > 12 * 4  # long enough for windows to move
