"""The compact GPT-2 forward (``learned/gpt2.py``) gives the Hugging Face ``GPT2Model``'s
numbers: on raw embeddings, through the LID policy (per step, packed, cached), and in its
gradients."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("transformers")

from learned.features import FeatureConfig, Featurizer, TextEncoder, collate  # noqa: E402
from learned.gpt2 import GPT2Shape, TokenGraph, causal_block, forward  # noqa: E402
from learned.variants import build_policy  # noqa: E402

TOL = 1e-5


def _gpt2(**settings):
    from transformers import GPT2Config, GPT2Model

    torch.manual_seed(0)
    config = GPT2Config(vocab_size=50, n_positions=64, n_embd=32, n_layer=2, n_head=4,
                        bos_token_id=None, eos_token_id=None, **settings)
    return GPT2Model(config).eval()


@pytest.mark.parametrize("settings", [
    {}, {"activation_function": "gelu"},
    {"scale_attn_by_inverse_layer_idx": True, "reorder_and_upcast_attn": True}],
    ids=["gpt2", "erf-gelu", "scaled"])
def test_compact_forward_equals_gpt2model(settings):
    """Ragged rows, right-padded for HF and flat for the compact forward: same outputs."""
    model = _gpt2(**settings)
    shape = GPT2Shape.of(model)
    assert shape is not None
    lengths = torch.tensor([7, 3, 11, 1])
    embeds = torch.randn(4, 11, 32)
    mask = torch.arange(11)[None, :] < lengths[:, None]
    with torch.no_grad():
        expected = model(inputs_embeds=embeds, attention_mask=mask.long()).last_hidden_state
        flat = embeds[mask]
        index = mask.reshape(-1).cumsum(0).view(mask.shape) - 1
        block = causal_block(torch.where(mask, index, 0), lengths, torch.zeros_like(lengths))
        positions = torch.arange(11).expand(4, -1)[mask]
        hidden, _ = forward(model, shape, flat, positions, TokenGraph.of([block], len(flat)))
    assert (hidden - expected[mask]).abs().max() < TOL


def test_other_models_are_not_compact(tmp_path):
    from transformers import BertConfig, BertModel, GPT2Config, GPT2LMHeadModel

    bert = BertModel(BertConfig(vocab_size=20, hidden_size=16, num_hidden_layers=1,
                                num_attention_heads=2, intermediate_size=32))
    assert GPT2Shape.of(bert) is None
    lm = GPT2LMHeadModel(GPT2Config(vocab_size=20, n_embd=16, n_layer=1, n_head=2))
    assert GPT2Shape.of(lm) is None and GPT2Shape.of(lm.transformer) is not None


def test_every_token_must_query_once():
    block = causal_block(torch.tensor([[0, 1]]), torch.tensor([2]), torch.tensor([0]))
    with pytest.raises(ValueError, match="exactly one"):
        TokenGraph.of([block], 3)


def _steps(toy_data, toy_setup, features, limit=48):
    import pyarrow.parquet as pq

    from learned.data import row_to_step, step_files

    vocab, _, tokenizer = toy_setup
    rows = pq.read_table(step_files(toy_data)[0]).to_pylist()[:limit]
    featurizer = Featurizer(TextEncoder(tokenizer), vocab, features)
    return [featurizer.encode(row_to_step(r, features=features)) for r in rows]


@pytest.mark.parametrize("features", [
    FeatureConfig(), FeatureConfig(history_mode="blocks"), FeatureConfig(use_history=False)],
    ids=["sliding", "blocks", "nohist"])
def test_policy_compact_equals_hugging_face(toy_data, toy_setup, features):
    """The LID policy's context, node outputs and logits, and the loss gradients, per step and
    packed, against the same policy run through the Hugging Face forward."""
    vocab, _, tokenizer = toy_setup
    steps = _steps(toy_data, toy_setup, features)
    torch.manual_seed(0)
    policy = build_policy("lid-scratch", "tiny-gpt2:n_layer=2,n_embd=32,n_head=2",
                          len(tokenizer), vocab, features).eval()
    assert policy.compact
    plain = collate(steps, len(vocab.states), vocab.max_arity)
    packed = collate(steps, len(vocab.states), vocab.max_arity, pack=True)

    def run(batch, compact):
        policy.compact = compact
        policy.zero_grad()
        loss, _ = policy.loss(batch)
        loss.backward()
        context, nodes = policy.encode(batch)
        grads = {n: p.grad.clone() for n, p in policy.named_parameters() if p.grad is not None}
        return context.detach(), nodes.detach(), grads

    reference = run(plain, False)
    for batch in (plain, packed):
        context, nodes, grads = run(batch, True)
        assert (context - reference[0]).abs().max() < TOL
        assert ((nodes - reference[1]).abs() * plain.node_mask[..., None]).max() < TOL
        assert grads.keys() == reference[2].keys()
        for name, g in grads.items():
            assert (g - reference[2][name]).abs().max() < TOL, name


def test_cached_evaluation_equals_hugging_face(toy_data, toy_setup):
    """Two slots stepping through episodes with the compact prefix cache give the Hugging Face
    per-step forward's numbers at every step."""
    vocab, _, tokenizer = toy_setup
    features = FeatureConfig(history_mode="blocks", history_window=4)
    steps = _steps(toy_data, toy_setup, features, limit=40)
    torch.manual_seed(0)
    policy = build_policy("lid-scratch", "tiny-gpt2:n_layer=2,n_embd=32,n_head=2",
                          len(tokenizer), vocab, features).eval()
    cache = policy.new_cache()
    with torch.no_grad():
        for t in range(0, len(steps) - 1, 2):
            batch = collate(steps[t:t + 2], len(vocab.states), vocab.max_arity)
            policy.compact = False
            expected = policy.encode(batch)
            policy.compact = True
            got = policy.encode_cached(batch, cache, [0, 1])
            assert (got[0] - expected[0]).abs().max() < TOL
            assert ((got[1] - expected[1]).abs() * batch.node_mask[..., None]).max() < TOL
