"""Data-parallel training (``--procs``): the same update as one process, exact resume, batch
shares that add up to the batch, and no process left behind."""

from __future__ import annotations

import csv
import multiprocessing

import numpy as np
import pytest
import toyworld
from run_files import checkpoint_weights, log_rows

torch = pytest.importorskip("torch")
pytest.importorskip("transformers")

from learned import backbones  # noqa: E402
from learned.data import ParquetSteps, share_bounds  # noqa: E402
from learned.features import FeatureConfig, Featurizer, TextEncoder  # noqa: E402
from learned.parallel import ShardGroup, TrainingProcesses  # noqa: E402
from learned.train import TrainConfig, train  # noqa: E402
from symplan.errors import InputError  # noqa: E402

TINY = "tiny-gpt2:n_layer=1,n_embd=32,n_head=2"
PACKED = {"episode_chunk": 3, "features": FeatureConfig(history_mode="blocks", history_window=6)}


@pytest.fixture(scope="module")
def small_data(tmp_path_factory):
    return toyworld.write_dataset(tmp_path_factory.mktemp("par") / "data", episodes=5, shards=2,
                                  row_group_rows=8)


def _config(data, out, **kw):
    settings = {"policy": "lid-scratch", "data": str(data), "out": str(out), "backbone": TINY,
                "batch_size": 8, "max_steps": 6, "warmup_steps": 2, "log_every": 1,
                "checkpoint_every": 4, "window_rows": 16, "tensorboard": False, **PACKED}
    return TrainConfig(**{**settings, **kw})


def test_shares_balance_the_work_and_add_up_to_the_batch(small_data, toy_setup):
    run = np.array([4, 4, 4, 9, 9, 2, 7, 7, 7, 7])
    prefix = np.array([10, 12, 12, 5, 5, 30, 8, 8, 8, 9])
    nodes = np.full(10, 3)
    bounds = share_bounds(run, prefix, nodes, 2)
    assert bounds[0] == 0 and bounds[-1] == 10
    assert bounds[1] == 5  # work 21+11 | 33+21: the best balance of 86, between runs
    # A long run is cut where that balances better, though both sides then compute its prefix:
    # 21+10 | 3+10 + 6+10 beats 34 | 16.
    assert share_bounds(np.array([1] * 8 + [2] * 2), np.full(10, 10), nodes, 2) == [0, 7, 10]
    assert share_bounds(run[:1], prefix[:1], nodes[:1], 3)[-1] == 1
    assert share_bounds(run[:0], prefix[:0], nodes[:0], 2) == [0, 0, 0]

    vocab, _, tokenizer = toy_setup
    featurizer = Featurizer(TextEncoder(tokenizer), vocab, PACKED["features"])

    def rows(part):
        ds = ParquetSteps(small_data, featurizer, 8, seed=0, window_rows=16, episode_chunk=3,
                          part=part)
        return list(ds.iter_rows(0))

    whole = rows((0, 1))
    halves = [rows((0, 2)), rows((1, 2))]
    assert len(halves[0]) == len(halves[1]) == len(whole)  # every rank sees every batch
    key = ("episode_id", "step")
    for b, batch in enumerate(whole):
        assert [tuple(r[k] for k in key) for r in halves[0][b] + halves[1][b]] == \
            [tuple(r[k] for k in key) for r in batch]
    with pytest.raises(ValueError, match="rank"):
        ParquetSteps(small_data, featurizer, 8, seed=0, part=(2, 2))


def test_two_processes_take_the_one_process_update(tmp_path, small_data, monkeypatch):
    # Without dropout the two runs compute the same function: only float summation order
    # differs (the processes' gradients are added, not computed in one matrix product).
    monkeypatch.setitem(backbones.BUILTIN_SPEED, "resid_pdrop", 0.0)
    monkeypatch.setitem(backbones.BUILTIN_SPEED, "embd_pdrop", 0.0)
    one = train(_config(small_data, tmp_path / "one"))
    two = train(_config(small_data, tmp_path / "two", procs=2))
    assert one.step == two.step == 6 and one.samples_run == two.samples_run > 6 * 4
    a, b = checkpoint_weights(tmp_path / "one"), checkpoint_weights(tmp_path / "two")
    for k in a:
        if k == "heads.key.bias":
            # Its exact gradient is 0 (a shift of every node's score), so AdamW normalises
            # rounding noise into full-size steps of either sign: not comparable.
            continue
        assert torch.allclose(a[k], b[k], rtol=0, atol=2e-6), k
    for r1, r2 in zip(log_rows(tmp_path / "one"), log_rows(tmp_path / "two"), strict=True):
        assert r1["step"] == r2["step"]
        for k in ("loss", "verb_loss", "object1_loss", "verb_acc", "object_acc"):
            assert float(r1[k]) == pytest.approx(float(r2[k]), rel=1e-5, abs=1e-6), k
    assert multiprocessing.active_children() == []


def test_parallel_resume_gives_the_same_result_as_an_uninterrupted_run(tmp_path, small_data):
    """With dropout: each rank has its own stream, saved in the checkpoint."""
    whole = train(_config(small_data, tmp_path / "whole", procs=2, max_steps=10))
    calls = {"n": 0}

    def stop_at_3():
        calls["n"] += 1
        return calls["n"] == 3

    cut = train(_config(small_data, tmp_path / "cut", procs=2, max_steps=10),
                should_stop=stop_at_3)
    assert cut.status == "interrupted" and cut.step == 3
    assert multiprocessing.active_children() == []
    assert len(torch.load(tmp_path / "cut" / "checkpoint.pt", weights_only=False)
               ["rank_rngs"]) == 1
    with pytest.raises(InputError, match="procs"):
        train(_config(small_data, tmp_path / "cut", max_steps=10), resume=True)
    resumed = train(_config(small_data, tmp_path / "cut", procs=2, max_steps=10, workers=1),
                    resume=True)
    assert whole.status == resumed.status == "finished" and resumed.step == 10
    a, b = checkpoint_weights(tmp_path / "whole"), checkpoint_weights(tmp_path / "cut")
    for k in a:
        assert torch.equal(a[k], b[k]), k
    assert log_rows(tmp_path / "whole") == log_rows(tmp_path / "cut")
    assert (tmp_path / "cut" / "policy" / "model.safetensors").is_file()


def _sum_ranks(group: ShardGroup) -> None:
    total = group.sum(torch.full((5,), float(group.rank + 1)))
    assert torch.equal(total, torch.full((5,), 6.0))
    assert group.gather(torch.tensor([float(group.rank)])).flatten().tolist() == [0, 1, 2]
    if group.rank == 2:
        raise InputError("bad shard on rank 2", "somefile.parquet")
    group.sum(torch.zeros(1))  # rank 2 never arrives: the barrier breaks


def test_a_failing_process_stops_the_others_and_its_error_surfaces():
    with pytest.raises(InputError, match="bad shard on rank 2"):
        with TrainingProcesses(3, 8, _sum_ranks) as group:
            _sum_ranks(group)
    assert multiprocessing.active_children() == []


def test_cli_trains_with_two_processes_and_validates_on_rank_0(tmp_path, small_data, capsys):
    from symplan.cli import main

    run = tmp_path / "run"
    argv = ["train", "--policy", "lid-scratch", "--backbone", TINY, "--data", str(small_data),
            "--out", str(run), "--steps", "4", "--batch-size", "8", "--log-every", "2",
            "--val-data", str(small_data), "--val-every", "2", "--procs", "2",
            "--history-mode", "blocks", "--history-window", "6", "--episode-chunk", "3",
            "--no-tensorboard", "--quiet"]
    assert main(argv) == 0
    assert "trained lid-scratch for 4 steps" in capsys.readouterr().out
    with (run / "log.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [(r["step"], r["split"]) for r in rows] == [("2", "train"), ("2", "val"),
                                                        ("4", "train"), ("4", "val")]
    assert (run / "policy" / "model.safetensors").is_file()
    assert main(["train", "--policy", "lid-scratch", "--backbone", TINY, "--data",
                 str(small_data), "--out", str(tmp_path / "zero"), "--procs", "0"]) == 31
    assert "procs must be at least 1" in capsys.readouterr().err
    assert not (tmp_path / "zero").exists()
    assert multiprocessing.active_children() == []
