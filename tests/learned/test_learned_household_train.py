"""Behaviour cloning learns the household: a short run on the short-goal splits.

On the full splits (2-10 predicates, 26 expert actions) minutes of CPU training leave a policy
near the untrained one's success rate (docs/learned.md). On ``train-short`` / ``normal-short``
(2-3 predicates, about 14 expert actions; the same layouts, pools and placement modes) the same
code, collected, trained and rolled out as ``symplan collect-expert``, ``symplan train`` and
``symplan evaluate`` do, succeeds far more often than the untrained policy: the household
itself, not the toy world, with layout 7 and the evaluation placements held out.
"""

from __future__ import annotations

import csv
import os

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("transformers")

from learned.evaluate import household_env_factory, rollout  # noqa: E402
from learned.features import FeatureConfig  # noqa: E402
from learned.policy import load_policy  # noqa: E402
from learned.train import TrainConfig, train  # noqa: E402
from symplan.data.collection import CollectConfig, collect  # noqa: E402

EPISODES = 2000  # train-short expert episodes (about 28k steps; 25 s to collect)
BACKBONE = "small-gpt2:n_layer=2,n_embd=128,n_head=4"
STEPS = 3000
EVAL_EPISODES = 100
# Measured: the trained policy succeeds in 31 of these 100 episodes (26 of the first 50), the
# untrained one in none; the bound leaves room for float differences between machines.
SUCCESS_AT_LEAST = 0.15


def _losses(run):
    with (run / "log.csv").open() as f:
        return [float(r["loss"]) for r in csv.DictReader(f) if r["split"] == "train"]


# About 4 minutes on two idle cores (96k training samples), the suite's longest test; 9 at
# a load average of 4.
@pytest.mark.timeout(1200)
def test_a_short_run_on_household_data_beats_the_untrained_policy(tmp_path):
    data = tmp_path / "data"
    collect(CollectConfig(split="train-short", episodes=EPISODES, seed=0, shard_size=500), data)
    run = tmp_path / "run"
    # Two one-thread processes where there are two cores: half the wall time. (A run is
    # reproducible for a given number of processes: one process draws other dropout masks.)
    procs = 2 if (os.cpu_count() or 1) >= 2 else 1
    result = train(TrainConfig(
        policy="lid-scratch", data=str(data), out=str(run), backbone=BACKBONE, seed=0,
        batch_size=32, lr=1e-3, max_steps=STEPS, log_every=100, checkpoint_every=10**6,
        tensorboard=False, episode_chunk=5, features=FeatureConfig(history_mode="blocks"),
        procs=procs))
    assert result.status == "finished" and result.step == STEPS
    losses = _losses(run)
    assert sum(losses[-3:]) / 3 < 0.5 * losses[0], losses
    rates = {}
    for name in ("setup", "policy"):  # "setup": the run's initialisation, a random policy
        policy, tokenizer = load_policy(run / name)
        outcomes = rollout(policy, tokenizer, household_env_factory(), "normal-short",
                           EVAL_EPISODES, [0])
        rates[name] = sum(o.success for o in outcomes) / len(outcomes)
    assert rates["setup"] <= 0.03, rates
    assert rates["policy"] >= SUCCESS_AT_LEAST, rates
