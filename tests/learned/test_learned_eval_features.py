"""Featurisation made cheaper for evaluation produces exactly the tensors it did.

``collate`` scatters every name token of a batch at once and ``Featurizer.encode`` replaces
non-finite positions without ``np.nan_to_num``; both are checked against the straightforward
per-node construction they replaced (training reads the same tensors).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")


def _reference_names(steps, n: int, t: int) -> tuple[np.ndarray, np.ndarray]:
    ids = np.zeros((len(steps), n, t), dtype=np.int64)
    mask = np.zeros((len(steps), n, t), dtype=bool)
    for i, s in enumerate(steps):
        for j, name in enumerate(s.name_ids):
            ids[i, j, :len(name)] = name
            mask[i, j, :len(name)] = True
    return ids, mask


def test_collate_scatters_names_as_the_per_node_loop_did(toy_setup):
    import toyworld

    from learned.features import (
        EncodedStep,
        FeatureConfig,
        Featurizer,
        TextEncoder,
        collate,
        step_from_view,
    )

    vocab, _, tokenizer = toy_setup
    featurizer = Featurizer(TextEncoder(tokenizer), vocab, FeatureConfig())
    views = [toyworld.ToyWorld(np.random.default_rng([3, e])).observation() for e in range(6)]
    real = featurizer.encode_all([step_from_view("INSIDE(plate, dishwasher)", v["nodes"],
                                                 v["edges"], ()) for v in views])
    rng = np.random.default_rng(0)
    crafted = []
    for k in (0, 3, 1, 5):  # ragged: no node, empty and long names
        names = [[int(x) for x in rng.integers(1, 50, int(rng.integers(0, 4)))] for _ in range(k)]
        crafted.append(EncodedStep([1], [], names, np.zeros((k, len(vocab.states)), np.float32),
                                   np.zeros((k, 9), np.float32), [f"n{j}" for j in range(k)]))
    for steps in (real, crafted, real + crafted):
        batch = collate(steps, len(vocab.states), vocab.max_arity)
        ids, mask = _reference_names(steps, batch.name_ids.shape[1], batch.name_ids.shape[2])
        assert np.array_equal(batch.name_ids.numpy(), ids)
        assert np.array_equal(batch.name_mask.numpy(), mask)
    assert collate(real, len(vocab.states), vocab.max_arity).name_mask.sum() > 10
    empty = collate(crafted[:1], len(vocab.states), vocab.max_arity)
    assert not empty.name_mask.any() and empty.name_ids.shape == (1, 1, 1)


def test_non_finite_positions_become_zero_as_before(toy_setup):
    from learned.features import FeatureConfig, Featurizer, Node, StepInput, TextEncoder

    vocab, _, tokenizer = toy_setup
    featurizer = Featurizer(TextEncoder(tokenizer), vocab, FeatureConfig())
    nodes = (Node("plate_1", "plate", ("CLOSED",), (1.0, math.inf, 0.5), (0.2, 0.2, 0.1)),
             Node("sofa_1", "sofa", (), (math.nan, 2.0, -math.inf), (2.0, 0.9, 0.8)))
    step = StepInput("INSIDE(plate, dishwasher)", (), nodes, agent_position=(0.5, 0.5, 0.0))
    got = featurizer.encode(step).positions
    raw = np.zeros_like(got)
    centers = np.asarray([n.center for n in nodes], dtype=np.float32)
    raw[:, 0:3] = centers
    raw[:, 3:6] = centers - np.asarray(step.agent_position, dtype=np.float32)
    raw[:, 6:9] = np.asarray([n.size for n in nodes], dtype=np.float32)
    assert np.array_equal(got, np.nan_to_num(raw, posinf=0.0, neginf=0.0))
    assert np.isfinite(got).all() and got[0, 0] == 1.0
