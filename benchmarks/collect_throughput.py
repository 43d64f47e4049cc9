"""collect-expert throughput: trajectories per second with 1 and 2 local workers.

Each run is a complete collection into a fresh directory, timed from the call to ``collect``
to its return, so worker start-up (imports, loading layouts, grounding each layout once) is in
the figure; a run is long enough (``--episodes``) for that to matter little, and the table also
shows the start-up cost measured on its own so the projection for 80,000 episodes is honest.
The median of ``--repeats`` runs is reported. CPU seconds per episode come from the shards'
compute times, which a busy machine inflates less than wall time.

    python benchmarks/collect_throughput.py --episodes 400 --repeats 3
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from symplan.data import CollectConfig, collect, make_executor  # noqa: E402
from symplan.data.collection import ShardWorker  # noqa: E402
from symplan.world.expert import ExpertConfig  # noqa: E402

TARGET_EPISODES = 80_000


def one_run(config: CollectConfig, workers: int) -> tuple[float, int, int, int, float]:
    """(wall seconds, episodes, successes, steps, worker CPU seconds) of one fresh collection."""
    out = Path(tempfile.mkdtemp(prefix="symplan-bench-")) / "data"
    try:
        start = time.perf_counter()
        summary = collect(config, out, make_executor(workers))
        wall = time.perf_counter() - start
        return wall, summary.episodes, summary.successes, summary.steps, summary.cpu_seconds
    finally:
        shutil.rmtree(out.parent, ignore_errors=True)


def startup_seconds(config: CollectConfig) -> tuple[float, float]:
    """(wall, CPU) seconds one worker spends before its first episode: building its runner and
    the planning context of every layout (each layout is grounded once, on first use)."""
    start, cpu = time.perf_counter(), time.process_time()
    worker = ShardWorker(config)
    scenes = set()
    for index in range(200):
        task = worker.runner.env.sampler.task(config.split, index, config.seed)
        if task.scene not in scenes:
            scenes.add(task.scene)
            context = worker.runner.context(task.scene)
            context.task(*_first_problem(worker, task))
    return time.perf_counter() - start, time.process_time() - cpu


def _first_problem(worker: ShardWorker, task) -> tuple:
    """A planning problem of the task, so that the layout's universe gets grounded."""
    from symplan.world.expert import GoalSpec, choose_chunk

    world, state, goal = worker.runner.env.sampler.initial_state(task)
    chunk = choose_chunk(world, state, GoalSpec.of(world, goal), 2)
    return state, chunk.items, chunk.places, chunk.spec


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=400)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--split", default="train")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--shard-size", type=int, default=50)
    parser.add_argument("--planner", default="regression")
    args = parser.parse_args()

    config = CollectConfig(split=args.split, episodes=args.episodes, seed=0,
                           shard_size=args.shard_size,
                           expert=ExpertConfig(planner=args.planner))
    setup, setup_cpu = startup_seconds(config)
    print(f"# collect-expert throughput: split {args.split}, {args.episodes} episodes per run, "
          f"median of {args.repeats} runs, planner {args.planner}, {os.cpu_count()} CPUs")
    print(f"# worker start-up (imports excluded; layouts grounded): {setup:.1f} s wall, "
          f"{setup_cpu:.1f} s CPU")
    print()
    print("| workers | wall s (median) | trajectories/s | steps/s | success | "
          f"projected {TARGET_EPISODES:,} episodes | worker CPU ms/episode | "
          "without start-up |")
    print("| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for workers in args.workers:
        runs = [one_run(config, workers) for _ in range(args.repeats)]
        wall = statistics.median(r[0] for r in runs)
        episodes, successes, steps = runs[0][1:4]
        cpu = statistics.median(r[4] for r in runs)
        rate = episodes / wall
        steady = episodes / max(wall - setup, 1e-9)
        projected = setup + TARGET_EPISODES / steady
        print(f"| {workers} | {wall:.1f} | {rate:.2f} | {steps / wall:.0f} | "
              f"{successes / episodes:.3f} | {projected / 60:.0f} min | "
              f"{cpu / episodes * 1000:.1f} | "
              f"{(cpu - workers * setup_cpu) / episodes * 1000:.1f} |")
    print()
    print("# worker CPU ms/episode includes each worker's one-off start-up (grounding every "
          "layout); 'without start-up' subtracts it. On idle cores, trajectories/s ~ workers x "
          "1000 / (that figure).")
    return 0


if __name__ == "__main__":
    sys.exit(main())
