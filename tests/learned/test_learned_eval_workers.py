"""Evaluation throughput features: per-episode random streams, rollout workers, reused encodings.

The outcomes of an evaluation must not depend on how it is run: how many episodes step together
(``parallel``), how many processes share them (``workers``), whether a refused action's
encoding is reused; an interrupted multi-process evaluation leaves no process and no output.
"""

from __future__ import annotations

import json
import multiprocessing
import os

import pytest
import toyworld

torch = pytest.importorskip("torch")
pytest.importorskip("transformers")


def _lid(toy_setup, **features):
    from learned.features import FeatureConfig
    from learned.variants import build_policy

    vocab, _, tokenizer = toy_setup
    torch.manual_seed(0)
    # untrained: it fails often, so the resampling and the reused encodings are exercised
    return build_policy("lid-scratch", "tiny-gpt2:n_layer=1,n_embd=32,n_head=2", len(tokenizer),
                        vocab, FeatureConfig(history_mode="blocks", history_window=4, **features))


def test_outcomes_do_not_depend_on_parallel_workers_or_reuse(toy_setup):
    from learned.evaluate import rollout

    tokenizer = toy_setup[2]
    policy = _lid(toy_setup)

    def run(**kw):
        return rollout(policy, tokenizer, toyworld.ToyEnv, "normal", 7, [0, 1], limit=15, **kw)

    base = run(parallel=4)
    assert sum(o.failed_steps for o in base) > 20  # resampling is exercised
    assert run(parallel=1) == base
    assert run(parallel=4, reuse=False) == base
    assert run(parallel=3, workers=2) == base
    assert run(parallel=4, workers=3, use_cache=False) == base
    assert [(o.seed, o.episode) for o in base] == [(s, e) for s in (0, 1) for e in range(7)]


def test_household_outcomes_are_the_same_with_two_workers(toy_setup, household_lid):
    from learned.evaluate import household_env_factory, rollout

    tokenizer = toy_setup[2]
    policy = household_lid(0)
    runs = [rollout(policy, tokenizer, household_env_factory(12), "normal", 3, [0], limit=12,
                    parallel=p, workers=w) for p, w in ((3, 1), (2, 2))]
    assert runs[0] == runs[1]
    assert all(o.steps == 12 or o.success for o in runs[0])


def test_inverse_cdf_draws_follow_the_distribution_and_skip_impossible_entries():
    from learned.heads import inverse_cdf

    probs = torch.tensor([[0.0, 0.2, 0.0, 0.8, 0.0]]).repeat(4000, 1)
    u = torch.from_numpy(__import__("numpy").random.default_rng(0).random(4000))
    picks = inverse_cdf(probs, u)
    assert set(picks.tolist()) == {1, 3}
    assert abs((picks == 1).double().mean().item() - 0.2) < 0.03
    edge = inverse_cdf(torch.tensor([[0.5, 0.5, 0.0], [1.0, 0.0, 0.0]]),
                       torch.tensor([1.0 - 1e-17, 0.999999999]))
    assert edge.tolist() == [1, 0]


class _Boom(toyworld.ToyEnv):
    def step(self, action):
        if self.steps == 3:
            raise ValueError("the env broke")
        return super().step(action)


class _Exit(toyworld.ToyEnv):
    """Ends its (worker) process mid-episode, the way a crash or an OOM kill would."""

    code = 0

    def step(self, action):
        if self.steps == 2:
            os._exit(self.code)
        return super().step(action)


class _Exit3(_Exit):
    code = 3


def test_a_failing_worker_is_reported_and_an_interrupt_leaves_no_process(toy_setup):
    from learned.evaluate import rollout

    tokenizer = toy_setup[2]
    policy = _lid(toy_setup)
    # Child processes of this thread (Linux): earlier tests of the session may have left
    # some of their own (a Ray node, say); none may be added by the evaluations below.
    children = f"/proc/{os.getpid()}/task/{os.getpid()}/children"

    def child_pids() -> set[str]:
        if not os.path.exists(children):
            return set()
        with open(children) as f:
            return set(f.read().split())

    before = child_pids()
    with pytest.raises(RuntimeError, match="the env broke"):
        rollout(policy, tokenizer, _Boom, "normal", 4, [0], limit=10, workers=2)
    assert multiprocessing.active_children() == []
    for env, message in ((_Exit3, "died .exit code 3"), (_Exit, "exited before finishing")):
        with pytest.raises(RuntimeError, match=message):
            rollout(policy, tokenizer, env, "normal", 4, [0], limit=10, workers=2)
        assert multiprocessing.active_children() == []

    def interrupt(done, total):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        rollout(policy, tokenizer, toyworld.ToyEnv, "normal", 8, [0], limit=10, workers=2,
                progress=interrupt)
    assert multiprocessing.active_children() == []
    assert child_pids() <= before


def test_evaluate_run_with_workers_writes_the_same_files(tmp_path, toy_setup):
    from learned.evaluate import evaluate_run
    from learned.policy import save_policy
    from symplan.cli import main

    tokenizer = toy_setup[2]
    save_policy(_lid(toy_setup), tmp_path / "run" / "policy", tokenizer)
    run = tmp_path / "run"
    written = []
    for workers in (1, 2):
        evaluate_run(run, "normal", episodes=5, seeds=2, make_env=toyworld.ToyEnv, limit=12,
                     workers=workers)
        written.append([json.loads(line) for line in
                        (run / "eval" / "normal" / "episodes.jsonl").read_text().splitlines()])
    assert written[0] == written[1] and len(written[0]) == 10

    def interrupt(done, total):
        raise KeyboardInterrupt

    other = tmp_path / "other"
    save_policy(_lid(toy_setup), other / "policy", tokenizer)
    with pytest.raises(KeyboardInterrupt):
        evaluate_run(other, "normal", episodes=6, seeds=1, make_env=toyworld.ToyEnv, limit=12,
                     workers=2, progress=interrupt)
    assert not (other / "eval" / "normal").exists()  # nothing partial
    assert main(["evaluate", str(run), "--workers", "0"]) == 36


def test_oracle_lengths_with_kept_planning_contexts_equal_fresh_ones():
    """Evaluation keeps one planning context per layout for the oracle: same lengths."""
    from learned.evaluate import household_oracle
    from symplan.envs import HouseholdEnv
    from symplan.world.tasks import TaskSampler

    sampler = TaskSampler()
    envs = [HouseholdEnv("normal", sampler=sampler) for _ in range(2)]
    contexts: dict = {}
    kept, fresh = [], []
    for placement in range(3):  # one layout: the kept context serves all three
        task = sampler.task_for("normal", 2, 1_000_000 + placement)
        for env in envs:
            env.reset(options={"task": task})
        kept.append(household_oracle(envs[0], contexts)())
        fresh.append(household_oracle(envs[1])())
    assert kept == fresh and all(n > 0 for n in kept)
