"""Evaluation in the real household env: envs sharing one ``TaskSampler`` (what
``household_env_factory`` makes) roll out exactly as envs that each load their own."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("transformers")


def test_shared_task_sampler_rolls_out_like_separate_ones(toy_setup):
    from learned.evaluate import household_env_factory, rollout
    from learned.features import FeatureConfig, Vocab
    from learned.variants import build_policy
    from symplan.envs import HouseholdEnv

    _, _, tokenizer = toy_setup
    vocab = Vocab.from_counts({"walk": 1, "grab": 1, "putin": 2, "open": 1, "close": 1},
                              ["open", "closed"])
    torch.manual_seed(0)
    policy = build_policy("lid-scratch", "tiny-gpt2:n_layer=1,n_embd=32,n_head=2",
                          len(tokenizer), vocab, FeatureConfig(history_mode="blocks"))

    def separate(split):
        return HouseholdEnv(split=split, max_steps=6)

    runs = [rollout(policy, tokenizer, factory, "normal", 3, [0], limit=6, parallel=2)
            for factory in (household_env_factory(6), separate)]
    assert runs[0] == runs[1]
    assert len(runs[0]) == 3 and all(o.steps == 6 or o.success for o in runs[0])
