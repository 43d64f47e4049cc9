"""The evaluation cache's faster step (attention split into blocks by size, per-slot buffers
written in place, one embedding call per segment) still gives the Hugging Face forward's
numbers, on a step mix that forms several attention blocks and regrows and truncates slots."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")
transformers = pytest.importorskip("transformers")

from learned.packing import PrefixCache, _attention_groups  # noqa: E402

TOL = 1e-5


def test_attention_groups_cover_every_row_once_and_cut_padding():
    # One row starting afresh (long queries, long keys) among rows adding nodes to a past.
    queries = [90] + [31] * 20 + [35] * 5
    keys = [90] + [150] * 20 + [60] * 5
    groups = _attention_groups(queries, keys)
    assert sorted(i for g in groups for i in g) == list(range(len(keys)))
    assert len(groups) > 1

    def area(g):
        return len(g) * max(queries[i] for i in g) * max(keys[i] for i in g)

    assert sum(area(g) for g in groups) < area(list(range(len(keys))))
    assert _attention_groups([3], [5]) == [[0]]


def _reference(model, table, goal, history, nodes):
    """Per-row HF forward of ``[goal | history | nodes]``: masked mean and node outputs."""
    x = torch.cat([table(torch.tensor(goal + history, dtype=torch.long)), nodes])[None]
    hidden = model(inputs_embeds=x).last_hidden_state[0]
    return hidden.mean(0), hidden[len(goal) + len(history):]


def test_cached_steps_equal_the_hf_forward_across_growth_resets_and_new_goals():
    config = transformers.GPT2Config(n_layer=2, n_embd=32, n_head=2, n_positions=256,
                                     vocab_size=50)
    torch.manual_seed(0)
    model = transformers.GPT2Model(config).eval()
    table = torch.nn.Embedding(50, 32)
    gen = torch.Generator().manual_seed(1)

    def embed(segment, ids):
        return table(torch.tensor(ids, dtype=torch.long))

    slots = 8
    goals = [[int(t) for t in torch.randint(0, 50, (6 + s,), generator=gen)] for s in range(slots)]
    histories: list[list[int]] = [[] for _ in range(slots)]
    cache = PrefixCache()
    with torch.no_grad():
        for t in range(9):
            for s in range(slots):
                if t == 4 and s == 2:  # a block ends: the history restarts (not an extension)
                    histories[s] = []
                elif t == 6 and s == 5:  # the slot moves on to a new episode (a new goal)
                    goals[s] = [int(x) for x in torch.randint(0, 50, (4,), generator=gen)]
                    histories[s] = []
                    cache.clear(s)
                elif s % 3 != 1:  # some slots' actions are refused: their history stays
                    grow = torch.randint(1, 12, (1,), generator=gen).item()
                    histories[s] += [int(x) for x in torch.randint(0, 50, (grow,),
                                                                   generator=gen)]
            counts = [1 + (3 * s + t) % 7 for s in range(slots)]
            width = max(counts)
            nodes = torch.randn(slots, width, 32, generator=gen)
            mask = torch.arange(width)[None, :] < torch.tensor(counts)[:, None]
            context, node_out = cache.step(model, list(range(slots)), goals, histories, embed,
                                           nodes, mask)
            for s in range(slots):
                ref_c, ref_n = _reference(model, table, goals[s], histories[s],
                                          nodes[s, :counts[s]])
                assert (context[s] - ref_c).abs().max() < TOL
                assert (node_out[s, :counts[s]] - ref_n).abs().max() < TOL
