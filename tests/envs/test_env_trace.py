"""The env and the task streams against a trace recorded before they were made faster.

``golden_trace.json`` was written by ``record()`` below from the code before the evaluation
speed-ups (refused actions no longer recompute the observation, ``goal_counts`` keys only the
goal's targets, the scripted-plan rejection is sketched without the simulator and stops once a
plan is too long): per step, a digest of everything ``step`` returns (observation arrays and
texts, reward, flags, info), and the tasks the splits draw. Any change in what the env or the
sampler produces fails here, at the first step that differs. Regenerate only for an intended
change of behaviour:
``python tests/envs/test_env_trace.py``.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

GOLDEN = Path(__file__).with_name("golden_trace.json")
SPLITS = ("normal", "abnormal-init", "zero-shot", "abnormal-zero-shot", "train")
VERBS = ("walk", "grab", "open", "close", "putin", "putback", "switchon", "switchoff")


def _digest(obs: dict, reward: float, terminated: bool, truncated: bool, info: dict) -> str:
    graph = obs["graph"]
    parts = [obs["goal"], json.dumps(list(obs["node_ids"])),
             json.dumps(list(obs["node_classes"])),
             graph.nodes.astype(np.float32).tobytes().hex(), graph.edges.tobytes().hex(),
             graph.edge_links.tobytes().hex(),
             obs["agent_position"].astype(np.float32).tobytes().hex(),
             repr(float(reward)), repr(bool(terminated)), repr(bool(truncated)),
             json.dumps(info, sort_keys=True, default=str)]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:16]


def episode_trace(split: str, index: int, steps: int = 40) -> list[str]:
    """Digests of reset and of ``steps`` random actions (most refused, some not), seeded."""
    from symplan.envs import HouseholdEnv

    env = HouseholdEnv(split=split)
    rng = np.random.default_rng([index, 5])
    obs, info = env.reset(seed=index, options={"task": env.sampler.task(split, index, 1)})
    out = [_digest(obs, 0.0, False, False, info)]
    for _ in range(steps):
        ids = list(obs["node_ids"])
        verb = VERBS[int(rng.integers(len(VERBS)))]
        if rng.random() < 0.4:  # walks and grabs are accepted often: states change
            verb = ("walk", "grab", "open")[int(rng.integers(3))]
        args = [ids[int(rng.integers(len(ids)))] for _ in range(2 if verb in ("putin",
                                                                               "putback") else 1)]
        obs, reward, terminated, truncated, info = env.step(f"({verb} {' '.join(args)})")
        out.append(_digest(obs, reward, terminated, truncated, info))
        if terminated or truncated:
            break
    return out


def task_stream(split: str, count: int = 12) -> list[dict]:
    from symplan.world.tasks import TaskSampler

    sampler = TaskSampler()
    return [sampler.task(split, i, seed).to_dict() for seed in (0, 3) for i in range(count)]


def record() -> dict:
    return {"episodes": {f"{split}/{i}": episode_trace(split, i) for split in SPLITS[:4]
                         for i in range(3)},
            "tasks": {split: task_stream(split) for split in SPLITS}}


def test_env_steps_match_the_recorded_trace():
    golden = json.loads(GOLDEN.read_text())["episodes"]
    for name, expected in golden.items():
        split, index = name.split("/")
        got = episode_trace(split, int(index))
        for step, (a, b) in enumerate(zip(got, expected, strict=True)):
            assert a == b, f"{name}: step {step} differs from the recorded trace"


def test_task_streams_match_the_recorded_ones():
    golden = json.loads(GOLDEN.read_text())["tasks"]
    for split, expected in golden.items():
        assert task_stream(split) == expected, split


if __name__ == "__main__":
    GOLDEN.write_text(json.dumps(record(), indent=1) + "\n")


def test_the_sketched_script_takes_the_actions_of_the_simulated_one(monkeypatch):
    """The rejection check's sketch (no simulator) against ``scripted_plan``, on every
    candidate goal that task sampling considers for a few tasks of each split."""
    import symplan.world.tasks as tasks
    from symplan.world.scripted import _scripted, _Sketch, scripted_plan

    seen = []
    real_fits = tasks.scripted_plan_fits

    def recording(world, state, goal, limit):
        seen.append((world, state, goal))
        return real_fits(world, state, goal, limit)

    monkeypatch.setattr(tasks, "scripted_plan_fits", recording)
    sampler = tasks.TaskSampler()
    for split in SPLITS:
        for index in range(4):
            sampler.task(split, index, 2)
    assert len(seen) >= 100
    for world, state, goal in seen:
        real = [tuple(a.strip("()").split()) for a in scripted_plan(world, state, goal)]
        sketch = [tuple(a.strip("()").split())
                  for a in _scripted(world, state, goal, None, _Sketch)]
        assert len(real) == len(sketch)
        assert all(r[:len(k)] == k for r, k in zip(real, sketch, strict=True)), goal
        for limit in (len(real) - 1, len(real)):
            assert real_fits(world, state, goal, limit) == (len(real) <= limit)
