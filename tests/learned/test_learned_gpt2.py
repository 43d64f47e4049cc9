"""The compact GPT-2 forward (``learned/gpt2.py``) gives the Hugging Face ``GPT2Model``'s
numbers: on raw embeddings, through the LID policy (per step, packed, cached), and in its
gradients."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("transformers")

from learned.features import FeatureConfig, Featurizer, TextEncoder, collate  # noqa: E402
from learned.gpt2 import GPT2Shape, TokenGraph, causal_block, dropout, forward  # noqa: E402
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


def test_first_output_changes_no_output_it_returns():
    """``first_output``: the last layer computes only keys and values for the earlier tokens.
    Three blocks cover every case: a causal block of early tokens only (skipped), a biased block
    of late queries over early keys, and a causal block of late tokens only; then the same with
    a block mixing early and late queries. The late outputs and every gradient they send back
    (to the embeddings and the weights) are those of the full forward."""
    model = _gpt2(activation_function="gelu")
    shape = GPT2Shape.of(model)
    prefix = torch.tensor([[0, 1, 2, 3, 4], [5, 6, 7, 0, 0]])
    prefix_len = torch.tensor([5, 3])
    suffix = torch.tensor([[0, 1, 2, 8, 9, 10], [5, 6, 11, 12, 0, 0]])
    suffix_len, reads = torch.tensor([6, 4]), torch.tensor([3, 2])
    alone = torch.tensor([[13, 14, 15]])
    n, first = 16, 8
    positions = torch.tensor([0, 1, 2, 3, 4, 0, 1, 2, 3, 4, 5, 2, 3, 0, 1, 2])
    graphs = [[causal_block(prefix, prefix_len, torch.zeros(2, dtype=torch.long)),
               causal_block(suffix, suffix_len, reads),
               causal_block(alone, torch.tensor([3]), torch.zeros(1, dtype=torch.long))],
              [causal_block(torch.cat([prefix, torch.tensor([[8, 9, 10], [0, 0, 0]])], 1),
                            torch.tensor([8, 3]), torch.zeros(2, dtype=torch.long)),
               causal_block(torch.tensor([[5, 6, 11, 12]]), torch.tensor([4]), torch.tensor([2])),
               causal_block(alone, torch.tensor([3]), torch.zeros(1, dtype=torch.long))]]
    torch.manual_seed(1)
    embeds = torch.randn(n, 32)
    weight = torch.randn(n - first, 32)
    for blocks in graphs:
        graph = TokenGraph.of(blocks, n)
        results = []
        for f in (0, first):
            model.zero_grad()
            x = embeds.clone().requires_grad_()
            hidden, _ = forward(model, shape, x, positions, graph, first_output=f)
            late = hidden[first - f:]
            (late * weight).sum().backward()
            results.append((late.detach(), x.grad,
                            {k: p.grad.clone() for k, p in model.named_parameters()
                             if p.grad is not None}))
        (h0, g0, p0), (h1, g1, p1) = results
        assert (h0 - h1).abs().max() < TOL and (g0 - g1).abs().max() < TOL
        assert p0.keys() == p1.keys()
        for k in p0:
            assert (p0[k] - p1[k]).abs().max() < TOL, k


def test_dropout_keeps_one_minus_p_scaled():
    """The dropout of the compact forward: F.dropout's distribution, seeded by torch's RNG."""
    x = torch.ones(400_000)
    torch.manual_seed(3)
    y = dropout(x, 0.1, True)
    kept = y != 0
    assert abs(float(kept.float().mean()) - 0.9) < 3e-3
    assert torch.allclose(y[kept], torch.full_like(y[kept], 1 / 0.9))
    torch.manual_seed(3)
    assert torch.equal(dropout(x, 0.1, True), y)
    assert dropout(x, 0.1, False) is x and dropout(x, 0.0, True) is x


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


def test_node_layers_on_tokens_equal_the_module():
    """The node layers on real nodes only (``learned/lid.py``) against
    ``nn.TransformerEncoderLayer`` on padded rows, one row without any node: outputs (padding
    0) and the gradients of the input and of every weight, in training mode."""
    from torch import nn

    from learned.lid import _node_layers_on_tokens, _on_tokens_supported

    torch.manual_seed(0)
    width = 32
    layers = nn.ModuleList(
        nn.TransformerEncoderLayer(width, 2, 2 * width, dropout=0.0, activation="gelu",
                                   batch_first=True, norm_first=True) for _ in range(2)).train()
    assert all(_on_tokens_supported(layer) for layer in layers)
    mask = torch.arange(7)[None, :] < torch.tensor([7, 3, 0, 5])[:, None]
    nodes = torch.randn(4, 7, width) * mask[..., None]
    weight = torch.randn(4, 7, width)

    def run(on_tokens):
        layers.zero_grad()
        x = nodes.clone().requires_grad_()
        if on_tokens:
            out = _node_layers_on_tokens(layers, x, mask)
        else:
            ignore = ~(mask | ~mask.any(1, keepdim=True) & (torch.arange(7) == 0))
            out = x
            for layer in layers:
                out = layer(out, src_key_padding_mask=ignore)
            out = out.masked_fill(~mask.unsqueeze(-1), 0.0)
        (out * weight).sum().backward()
        return out.detach(), x.grad, {k: p.grad.clone() for k, p in layers.named_parameters()}

    (o0, g0, p0), (o1, g1, p1) = run(False), run(True)
    assert (o0 - o1).abs().max() < TOL and (g0 - g1).abs().max() < TOL
    assert not o1[~mask].any()
    for k in p0:
        assert (p0[k] - p1[k]).abs().max() < TOL, k
    assert not _on_tokens_supported(nn.TransformerEncoderLayer(width, 2, dropout=0.1).train())


def _steps(toy_data, toy_setup, features, limit=48):
    import pyarrow.parquet as pq

    from learned.data import row_to_step, step_files

    vocab, _, tokenizer = toy_setup
    rows = pq.read_table(step_files(toy_data)[0]).to_pylist()[:limit]
    featurizer = Featurizer(TextEncoder(tokenizer), vocab, features)
    return [featurizer.encode(row_to_step(r, features=features)) for r in rows]


# The variants' readout (the node outputs, after a node layer) and the older mean over every
# position, which reads the goal and history outputs too.
MEAN_READOUT = {"pooling": "mean", "node_layers": 0}


@pytest.mark.parametrize(("features", "readout"), [
    (FeatureConfig(), None), (FeatureConfig(history_mode="blocks"), None),
    (FeatureConfig(use_history=False), None), (FeatureConfig(history_mode="blocks"), MEAN_READOUT)],
    ids=["sliding", "blocks", "nohist", "blocks-mean"])
def test_policy_compact_equals_hugging_face(toy_data, toy_setup, features, readout):
    """The LID policy's context, node outputs and logits, and the loss gradients, per step and
    packed, against the same policy run through the Hugging Face forward and the torch node
    layers on padded rows."""
    vocab, _, tokenizer = toy_setup
    steps = _steps(toy_data, toy_setup, features)
    torch.manual_seed(0)
    policy = build_policy("lid-scratch", "tiny-gpt2:n_layer=2,n_embd=32,n_head=2",
                          len(tokenizer), vocab, features, overrides=readout).eval()
    assert policy.compact
    plain = collate(steps, len(vocab.states), vocab.max_arity)
    packed = collate(steps, len(vocab.states), vocab.max_arity, pack=True)

    def run(batch, compact):
        policy.compact = policy.compact_node_layers = compact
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


@pytest.mark.parametrize("readout", [None, MEAN_READOUT], ids=["nodes", "mean"])
def test_cached_evaluation_equals_hugging_face(toy_data, toy_setup, readout):
    """Two slots stepping through episodes with the compact prefix cache give the Hugging Face
    per-step forward's numbers at every step."""
    vocab, _, tokenizer = toy_setup
    features = FeatureConfig(history_mode="blocks", history_window=4)
    steps = _steps(toy_data, toy_setup, features, limit=40)
    torch.manual_seed(0)
    policy = build_policy("lid-scratch", "tiny-gpt2:n_layer=2,n_embd=32,n_head=2",
                          len(tokenizer), vocab, features, overrides=readout).eval()
    cache = policy.new_cache()
    with torch.no_grad():
        for t in range(0, len(steps) - 1, 2):
            batch = collate(steps[t:t + 2], len(vocab.states), vocab.max_arity)
            policy.compact = policy.compact_node_layers = False
            expected = policy.encode(batch)
            policy.compact = policy.compact_node_layers = True
            got = policy.encode_cached(batch, cache, [0, 1])
            assert (got[0] - expected[0]).abs().max() < TOL
            assert ((got[1] - expected[1]).abs() * batch.node_mask[..., None]).max() < TOL
