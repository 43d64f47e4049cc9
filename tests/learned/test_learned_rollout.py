"""Evaluation decoding: after a rejected action the policy's next draws avoid what was rejected."""

from __future__ import annotations

import pytest
import toyworld

pytest.importorskip("torch")


class RecordingEnv(toyworld.ToyEnv):
    """The toy env, keeping every action it was given and whether the world accepted it."""

    def __init__(self, split: str = "normal", max_steps: int = 70) -> None:
        super().__init__(split, max_steps)
        self.log: list[tuple[str, bool]] = []

    def reset(self, *, seed=None, options=None):
        self.log.append(("<reset>", True))
        return super().reset(seed=seed, options=options)

    def step(self, action: str):
        out = super().step(action)
        self.log.append((action, bool(out[4].get("action_valid", True))))
        return out


def test_a_rejected_action_is_not_retried_before_the_state_changes(toy_setup):
    import torch

    from learned.evaluate import rollout
    from learned.features import FeatureConfig
    from learned.variants import build_policy

    vocab, _, tokenizer = toy_setup
    torch.manual_seed(0)
    # untrained: its confident mistakes are exactly what the redraws are for
    policy = build_policy("mlp-n", "tiny-gpt2", len(tokenizer), vocab, FeatureConfig())
    envs: list[RecordingEnv] = []

    def make(split):
        envs.append(RecordingEnv(split))
        return envs[-1]

    outcomes = rollout(policy, tokenizer, make, "normal", 8, [0], limit=30, parallel=4)
    assert sum(o.failed_steps for o in outcomes) > 0  # the test exercises rejections
    for env in envs:
        rejected: set[str] = set()
        for action, valid in env.log:
            if action == "<reset>" or valid:
                rejected.clear()
                continue
            assert action not in rejected, f"{action} retried in the state that rejected it"
            rejected.add(action)
    again = rollout(policy, tokenizer, toyworld.ToyEnv, "normal", 8, [0], limit=30, parallel=4)
    assert again == outcomes  # still deterministic
