"""Shared fixtures: a small toy-world expert dataset and the tokenizer/vocabulary over it."""

from __future__ import annotations

import pytest
import toyworld


@pytest.fixture(scope="session")
def toy_data(tmp_path_factory):
    return toyworld.write_dataset(tmp_path_factory.mktemp("toy") / "data", episodes=120, seed=0)


@pytest.fixture(scope="session")
def toy_setup(toy_data):
    """(vocab, classes, tokenizer) for the toy dataset."""
    pytest.importorskip("torch")
    pytest.importorskip("transformers")
    from learned.backbones import word_tokenizer
    from learned.data import scan_vocab

    vocab, classes, _ = scan_vocab(toy_data)
    return vocab, classes, word_tokenizer(classes)


@pytest.fixture(scope="session")
def household_lid(toy_setup):
    """``make(seed)``: a tiny untrained LID scratch policy (block history) over the household
    verbs, on the toy tokenizer, its weights drawn under ``seed``; for rollout tests in the
    household env, where what matters is that it acts, not that it acts well."""
    import torch

    from learned.features import FeatureConfig, Vocab
    from learned.variants import build_policy

    tokenizer = toy_setup[2]
    vocab = Vocab.from_counts({"walk": 1, "grab": 1, "putin": 2, "open": 1, "close": 1},
                              ["open", "closed"])

    def make(seed: int):
        torch.manual_seed(seed)
        return build_policy("lid-scratch", "tiny-gpt2:n_layer=1,n_embd=32,n_head=2",
                            len(tokenizer), vocab, FeatureConfig(history_mode="blocks"))

    return make


@pytest.fixture(scope="session")
def toy_batch(toy_data, toy_setup):
    from learned.data import ParquetSteps
    from learned.features import FeatureConfig, Featurizer, TextEncoder

    vocab, _, tokenizer = toy_setup
    featurizer = Featurizer(TextEncoder(tokenizer), vocab, FeatureConfig())
    return next(iter(ParquetSteps(toy_data, featurizer, 16, seed=0).iter_batches(0)))


@pytest.fixture(scope="session", autouse=True)
def _one_torch_thread():
    """One intra-op thread: the tests' tensors are tiny, and on a shared 2-core machine OpenMP's
    spinning threads cost far more than they save."""
    try:
        import torch
    except ImportError:
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
