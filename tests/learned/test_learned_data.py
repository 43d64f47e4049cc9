"""The streaming Parquet dataset: exact coverage, determinism, resume, workers, bounded reads."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("transformers")

from learned.data import ParquetSteps, row_groups, scan_vocab, step_files  # noqa: E402
from learned.features import FeatureConfig, Featurizer, TextEncoder  # noqa: E402
from symplan.errors import InputError  # noqa: E402


def _dataset(toy_data, toy_setup, seed=0, batch_size=16, window_rows=100):
    vocab, _, tokenizer = toy_setup
    featurizer = Featurizer(TextEncoder(tokenizer), vocab, FeatureConfig())
    return ParquetSteps(toy_data, featurizer, batch_size, seed, window_rows=window_rows,
                        extra_columns=("episode_id", "step"))


def _keys(ds, epoch=0, start=0, worker=0, workers=1):
    return [[(r["episode_id"], r["step"]) for r in rows]
            for rows in ds.iter_rows(epoch, start, worker, workers)]


def test_every_row_exactly_once_and_deterministic(toy_data, toy_setup):
    ds = _dataset(toy_data, toy_setup)
    batches = _keys(ds)
    flat = [k for b in batches for k in b]
    assert len(flat) == ds.rows == len(set(flat))
    assert len(batches) == ds.batches_in_epoch(0)
    assert _keys(_dataset(toy_data, toy_setup)) == batches
    assert _keys(ds, epoch=1) != batches
    assert _keys(_dataset(toy_data, toy_setup, seed=1)) != batches
    # Shuffled across episodes, not read in file order.
    assert flat[:20] != sorted(flat[:20])


def test_resume_and_workers_reproduce_the_single_process_order(toy_data, toy_setup):
    ds = _dataset(toy_data, toy_setup)
    full = _keys(ds)
    assert _keys(ds, start=7) == full[7:]
    for workers in (2, 3):
        shards = [_keys(ds, 0, 5, w, workers) for w in range(workers)]
        merged = [shards[i % workers][i // workers] for i in range(len(full) - 5)]
        assert merged == full[5:]


def test_dataloader_workers_match_in_process_batches(toy_data, toy_setup):
    from torch.utils.data import DataLoader

    ds = _dataset(toy_data, toy_setup)
    ds.set_position(0, 3)
    alone = list(ds.iter_batches(0, 3))
    loader = DataLoader(ds, batch_size=None, num_workers=2, multiprocessing_context="fork")
    together = list(loader)
    assert len(together) == len(alone)
    for a, b in zip(alone, together, strict=True):
        assert torch.equal(a.goal_ids, b.goal_ids) and torch.equal(a.objects, b.objects)
        assert a.node_ids == b.node_ids


def test_reads_are_bounded_by_the_window(toy_data, toy_setup, monkeypatch):
    ds = _dataset(toy_data, toy_setup, window_rows=100)
    largest_group = max(g.rows for g in row_groups(step_files(toy_data)))
    seen = []
    original = ParquetSteps._read_window

    def spy(self, window):
        table = original(self, window)
        seen.append(table.num_rows)
        return table

    monkeypatch.setattr(ParquetSteps, "_read_window", spy)
    sum(1 for _ in ds.iter_rows(0))
    assert len(seen) > 3 and max(seen) < 100 + largest_group < ds.rows


def test_vocabulary_scan(toy_data):
    vocab, classes, rows = scan_vocab(toy_data)
    assert vocab.verbs == ["close", "grab", "open", "putin", "switchon", "walk"]
    assert dict(zip(vocab.verbs, vocab.verb_arity, strict=True))["putin"] == 2
    assert vocab.states[-2:] == ["held", "near"] and "open" in vocab.states
    assert {"plate", "dishwasher", "kitchen"} <= classes and rows > 0


def test_bad_dataset_paths(tmp_path, toy_setup):
    with pytest.raises(InputError, match="no dataset directory"):
        step_files(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no Parquet shards"):
        step_files(tmp_path / "empty")
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "part-0.parquet").write_text("not parquet")
    with pytest.raises(InputError) as err:
        row_groups(step_files(tmp_path / "bad"))
    assert "part-0.parquet" in str(err.value)


def test_batched_featurisation_equals_one_step_at_a_time(toy_data, toy_setup):
    """``encode_all`` (one tokenizer call per batch, through the fast tokenizer's backend) gives
    what ``encode`` and ``tokenizer(text)`` give, for the word-level and the MiniLM tokenizer."""
    import pyarrow.parquet as pq

    from learned.backbones import minilm_path
    from learned.data import row_to_step

    vocab, _, tokenizer = toy_setup
    rows = pq.read_table(step_files(toy_data)[0]).to_pylist()[:40]
    tokenizers = [tokenizer]
    if minilm_path() is not None:
        from transformers import AutoTokenizer

        tokenizers.append(AutoTokenizer.from_pretrained(str(minilm_path())))
    for tok in tokenizers:
        for features in (FeatureConfig(), FeatureConfig(history_mode="blocks")):
            steps = [row_to_step(r, features=features) for r in rows]
            one = Featurizer(TextEncoder(tok), vocab, features)
            many = Featurizer(TextEncoder(tok), vocab, features)
            expected, got = [one.encode(s) for s in steps], many.encode_all(steps)
            for a, b in zip(expected, got, strict=True):
                assert (a.goal_ids, a.history_ids, a.name_ids, a.node_ids, a.verb, a.objects) \
                    == (b.goal_ids, b.history_ids, b.name_ids, b.node_ids, b.verb, b.objects)
                assert (a.states == b.states).all() and (a.positions == b.positions).all()
        texts = ["I have walked to the kitchen.", "put two plates inside the dishwasher", ""]
        assert TextEncoder(tok).encode_many(texts) == [
            list(tok(t, add_special_tokens=False)["input_ids"]) for t in texts]
