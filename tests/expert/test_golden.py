"""Speed-ups must not change the data: fixed tasks give exactly the recorded episodes.

``golden_episodes.json`` holds tasks of every split and, per task, a digest of everything a
collection records about its episode (expert actions, oracle plan, replans, every observation
in both its dict and its Gymnasium form, rewards, progress), taken before the expert, planner,
simulator and env were optimised. The tasks are stored explicitly, so the test does not depend
on the task sampler. Regenerate (only after an intended change of behaviour) with

    python tests/expert/test_golden.py --record
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from symplan.envs import HouseholdEnv
from symplan.world import TaskSampler
from symplan.world.expert import Expert, ExpertConfig, oracle_plan, short_action
from symplan.world.tasks import task_from_dict

GOLDEN = Path(__file__).with_name("golden_episodes.json")
CONFIG = ExpertConfig()
SPLIT_TASKS = {"train": 16, "normal": 4, "abnormal-init": 4, "zero-shot": 4,
               "abnormal-zero-shot": 4}


class Runner:
    """The episode loop of ``symplan.data.collection.EpisodeRunner``, on a given task."""

    def __init__(self, sampler: TaskSampler) -> None:
        self.env = HouseholdEnv("train", sampler=sampler)
        self.contexts: dict = {}
        self.classes = {p.args[0] for pool in sampler.pools.values() for p in pool
                        if p.relation in ("INSIDE", "ON")}

    def digest(self, task, index: int) -> str:
        env = self.env
        _, info = env.reset(seed=index, options={"task": task})
        world, goal = env.world, env.goal
        if task.scene not in self.contexts:
            self.contexts[task.scene] = CONFIG.context(world, self.classes)
        context = self.contexts[task.scene]
        oracle = oracle_plan(world, env.state, goal, CONFIG, context)
        expert = Expert(world, goal, env.state.items, CONFIG, context,
                        np.random.default_rng([0, index]))
        h = hashlib.sha256()
        h.update(json.dumps([oracle.solved, oracle.plan, info["observation"]]).encode())
        valid = True
        while not info["success"] and env.steps < CONFIG.max_steps:
            action = expert.act(env.observation, valid)
            if action is None:
                break
            obs, reward, terminated, truncated, info = env.step(short_action(action))
            valid = info["action_valid"]
            graph = obs["graph"]
            h.update(json.dumps([action, valid, info["action"], reward, info["goal_progress"],
                                 info["observation"], list(obs["node_ids"]),
                                 list(obs["node_classes"])]).encode())
            for array in (graph.nodes, graph.edges, graph.edge_links, obs["agent_position"]):
                h.update(array.tobytes())
            if terminated or truncated:
                break
        h.update(json.dumps([info["success"], expert.replans, env.steps]).encode())
        return h.hexdigest()


def record() -> None:
    sampler = TaskSampler()
    runner = Runner(sampler)
    entries = []
    for split, n in SPLIT_TASKS.items():
        for i in range(n):
            task = sampler.task(split, i, seed=0)
            entries.append({"task": task.to_dict(), "index": i,
                            "digest": runner.digest(task, i)})
    GOLDEN.write_text(json.dumps(entries, indent=1) + "\n")


@pytest.fixture(scope="module")
def golden() -> list[dict]:
    return json.loads(GOLDEN.read_text())


def test_fixed_tasks_give_the_recorded_episodes(golden):
    runner = Runner(TaskSampler())
    changed = [entry["task"] for entry in golden
               if runner.digest(task_from_dict(entry["task"]), entry["index"]) != entry["digest"]]
    assert not changed, f"{len(changed)} of {len(golden)} episodes changed, e.g. {changed[0]}"


if __name__ == "__main__" and "--record" in sys.argv:
    record()
