"""Reading a training run's files back in tests (test_learned_train, test_learned_parallel)."""

from __future__ import annotations

import csv

import torch

TIMING_COLUMNS = ("samples_per_s", "elapsed_s")  # wall-clock columns: differ between runs


def checkpoint_weights(run) -> dict:
    return torch.load(run / "checkpoint.pt", weights_only=False)["model"]


def log_rows(run) -> list[dict]:
    """``log.csv`` without its timing columns."""
    with (run / "log.csv").open() as f:
        return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS}
                for r in csv.DictReader(f)]
