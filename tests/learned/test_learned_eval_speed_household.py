"""Evaluation speed-ups in the household env compute what the plain path computes.

The rollout steps a household env through ``HouseholdEnv.advance`` (no Gymnasium observation
or info dicts) and reads the world's ``Observation`` through ``step_from_observation``; these
tests hold that to the same transitions as ``step``, the same policy inputs as the dicts give,
and the same episodes, action for action, as a rollout through ``step``. Also: the frozen heap
is given back, and ``symplan evaluate``'s default worker count changes no result.
"""

from __future__ import annotations

import gc
import json

import gymnasium as gym
import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("transformers")

VERBS = ("walk", "grab", "open", "close", "putin", "putback", "switchon", "switchoff")


def _random_actions(env, obs_ids, rng):
    verb = VERBS[int(rng.integers(len(VERBS)))]
    if rng.random() < 0.5:  # walks and grabs are accepted often: states change
        verb = ("walk", "grab", "open")[int(rng.integers(3))]
    ids = list(obs_ids)
    args = [ids[int(rng.integers(len(ids)))] for _ in range(2 if verb in ("putin", "putback")
                                                             else 1)]
    return f"({verb} {' '.join(args)})"


def test_advance_makes_the_transitions_step_makes():
    from symplan.envs import HouseholdEnv
    from symplan.envs.household import agent_position, encode_observation
    from symplan.world.tasks import TaskSampler

    sampler = TaskSampler()
    for split, index in (("normal", 0), ("abnormal-init", 1), ("zero-shot", 2)):
        plain, lean = (HouseholdEnv(split, max_steps=30, sampler=sampler) for _ in range(2))
        task = sampler.task(split, index, 4)
        obs, _ = plain.reset(seed=index, options={"task": task})
        lean.reset(seed=index, options={"task": task})
        rng = np.random.default_rng([index, 9])
        accepted = 0
        for step in range(30):
            action = _random_actions(plain, obs["node_ids"], rng)
            obs, _, terminated, truncated, info = plain.step(action)
            valid, lean_terminated, lean_truncated = lean.advance(action)
            accepted += valid
            assert (valid, lean_terminated, lean_truncated) == (
                info["action_valid"], terminated, truncated), (split, step)
            assert lean.state == plain.state and lean.observation == plain.observation
            assert (lean.success, lean.progress, lean.steps) == (
                info["success"], info["goal_progress"], info["step"])
            assert np.array_equal(lean.agent_position, obs["agent_position"])
            assert np.array_equal(agent_position(lean.observation), obs["agent_position"])
            if step % 7 == 3:  # a step after advances returns the current observation
                again = lean.step("(walk nowhere_1)")
                plain.step("(walk nowhere_1)")
                fresh = encode_observation(plain.observation, plain.goal_text)
                assert np.array_equal(again[0]["graph"].nodes, fresh["graph"].nodes)
                assert again[0]["node_ids"] == fresh["node_ids"]
            if terminated or truncated:
                break
        assert accepted >= 5, split  # states did change


def _encoded_equal(a, b) -> None:
    assert (a.goal_ids, a.history_ids, a.name_ids, a.node_ids) == (
        b.goal_ids, b.history_ids, b.name_ids, b.node_ids)
    assert np.array_equal(a.states, b.states) and np.array_equal(a.positions, b.positions)
    assert a.states.dtype == b.states.dtype and a.positions.dtype == b.positions.dtype


def test_step_from_observation_gives_the_inputs_the_dicts_give(toy_setup):
    from learned.features import (
        FeatureConfig,
        Featurizer,
        TextEncoder,
        Vocab,
        step_from_observation,
        step_from_view,
    )
    from learned.templates import PastAction
    from symplan.envs import HouseholdEnv
    from symplan.envs.household import observation_dict

    tokenizer = toy_setup[2]
    vocab = Vocab.from_counts({"walk": 1, "grab": 1, "putin": 2}, ["open", "closed", "on", "off"])
    featurizer = Featurizer(TextEncoder(tokenizer), vocab, FeatureConfig(max_nodes=12))
    env = HouseholdEnv("normal", max_steps=40)
    cache: dict = {}
    rng = np.random.default_rng(3)
    history: list[PastAction] = []
    held = 0
    for episode in range(2):
        obs, _ = env.reset(seed=episode, options={"task": episode})
        for _ in range(40):
            view = observation_dict(env.observation)
            for position in (obs["agent_position"], None):
                fast = step_from_observation(env.goal_text, env.observation, history,
                                             position, cache)
                slow = step_from_view(env.goal_text, view["nodes"], view["edges"], history,
                                      position)
                assert (fast.held, fast.near, fast.history) == (slow.held, slow.near,
                                                                slow.history)
                assert np.array_equal(np.asarray(fast.agent_position, dtype=np.float32),
                                      np.asarray(slow.agent_position, dtype=np.float32))
                _encoded_equal(featurizer.encode(fast), featurizer.encode(slow))
            held += bool(fast.held)
            action = _random_actions(env, obs["node_ids"], rng)
            obs, _, terminated, truncated, info = env.step(action)
            if info["action_valid"]:
                history.append(PastAction(action.strip("()").split()[0], ()))
            if terminated or truncated:
                break
    assert held and len(cache) > 10  # held items and reused nodes were exercised


class _StepOnly(gym.Wrapper):
    """The env seen through the Gymnasium API alone (a wrapper does not pass ``advance``)."""

    @property
    def sampler(self):
        return self.env.sampler


def _traced(factory, trace: dict):
    """Envs of ``factory`` recording every action sent, per (reset seed, task)."""
    def make(split):
        env = factory(split)
        base = env.unwrapped
        reset, step, advance = base.reset, base.step, base.advance

        def on_reset(*, seed=None, options=None):
            out = reset(seed=seed, options=options)
            base.log = trace.setdefault((seed, json.dumps(base.task.to_dict(), sort_keys=True)),
                                        [])
            return out

        def on_step(action):
            base.log.append(action)
            return step(action)

        def on_advance(action):
            base.log.append(action)
            return advance(action)

        base.reset, base.step, base.advance = on_reset, on_step, on_advance
        return env
    return make


def test_lean_rollout_takes_the_actions_of_the_step_api(toy_setup, household_lid):
    from learned.evaluate import household_env_factory, rollout

    tokenizer = toy_setup[2]
    policy = household_lid(1)
    factory = household_env_factory(20)
    traces, runs = [], []
    for wrap in (lambda env: env, _StepOnly):
        trace: dict = {}
        make = _traced(factory, trace)
        runs.append(rollout(policy, tokenizer, lambda split, w=wrap, m=make: w(m(split)),
                            "normal", 4, [0, 1], limit=20, parallel=3))
        traces.append(trace)
    assert runs[0] == runs[1] and traces[0] == traces[1]
    assert len(traces[0]) == 8 and sum(map(len, traces[0].values())) > 100
    assert sum(o.failed_steps for o in runs[0]) > 10  # refusals and redraws exercised
    assert sum(o.steps - o.failed_steps for o in runs[0]) > 10  # and accepted actions


def test_heap_frozen_gives_the_heap_back_and_leaves_an_outer_freeze_alone():
    from learned.evaluate import heap_frozen

    assert gc.get_freeze_count() == 0
    with heap_frozen():
        assert gc.get_freeze_count() > 0
        inner = gc.get_freeze_count()
        with heap_frozen():
            assert gc.get_freeze_count() == inner
        assert gc.get_freeze_count() == inner
    assert gc.get_freeze_count() == 0


def test_default_workers_are_the_usable_cpus_and_change_no_result(tmp_path, monkeypatch,
                                                                  toy_setup, household_lid):
    import os

    import learned.evaluate as evaluate
    from learned.policy import save_policy
    from learned.rollout_workers import usable_workers
    from symplan.cli import main

    cpus = len(os.sched_getaffinity(0))
    assert usable_workers(1000) == cpus and usable_workers(1) == 1
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1, 2})
    assert usable_workers(1000) == 3 and usable_workers(2) == 2

    tokenizer = toy_setup[2]
    policy = household_lid(0)
    save_policy(policy, tmp_path / "run" / "policy", tokenizer)
    asked = []
    real = evaluate.evaluate_run

    def spy(*args, **kwargs):
        asked.append(kwargs["workers"])
        return real(*args, **kwargs)

    monkeypatch.setattr(evaluate, "evaluate_run", spy)
    written = []
    for extra in ([], ["--workers", "1"]):
        assert main(["evaluate", str(tmp_path / "run"), "--episodes", "3", "--seeds", "1",
                     "--limit", "8", "--quiet", *extra]) == 0
        written.append((tmp_path / "run" / "eval" / "normal" / "episodes.jsonl").read_text())
    assert asked == [3, 1]  # the default: three usable CPUs, three episodes
    assert written[0] == written[1] and len(written[0].splitlines()) == 3
