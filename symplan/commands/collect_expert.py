"""``symplan collect-expert household``: expert episodes as sharded Parquet (docs/dataset.md)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from symplan.errors import ExitCode, InputError

EXIT_CODES_HELP = """exit codes:
  0    every episode collected (the summary is printed)
  30   internal error (a worker failed; completed shards are kept, rerun with --resume)
  31   bad settings, or --out holds something else / a collection with other settings
  36   usage error, or --ground without the geometry extra
  130  interrupted (Ctrl-C): completed shards are kept, rerun the same command with --resume
"""


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "collect-expert",
        help="run the belief-replanning expert on sampled tasks, write Parquet shards",
        description="Collect expert episodes on tasks of a split and write them as sharded "
        "Parquet under OUT (episodes/, steps/, manifest.json; schema in docs/dataset.md). "
        "Episode i uses task i of the split for --seed, so the data does not depend on "
        "--workers or --ray.",
        epilog=EXIT_CODES_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("domain", choices=("household",), help="the domain (household)")
    p.add_argument("--split", default="train",
                   help="a split of the domain's splits.json: train, normal, abnormal-init, "
                   "zero-shot, abnormal-zero-shot, or the short-goal train-short, normal-short, "
                   "zero-shot-short (default train)")
    p.add_argument("--episodes", type=int, required=True, help="number of episodes")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--seed", type=int, default=0, help="collection seed (default 0)")
    p.add_argument("--workers", type=int, default=1, help="local worker processes (default 1)")
    p.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="run on the Ray cluster at ADDRESS (auto, HOST:PORT, ray://..., local)")
    p.add_argument("--resume", action="store_true",
                   help="continue the collection in --out (same settings)")
    p.add_argument("--shard-size", type=int, default=None,
                   help="episodes per shard (default 100)")
    p.add_argument("--max-steps", type=int, default=None, help="actions per episode (default 70)")
    p.add_argument("--planner", default="regression",
                   choices=("regression", "gbfs", "astar", "wastar"))
    p.add_argument("--units-per-plan", type=int, default=2,
                   help="goal units the expert plans for at a time; 0 plans for the whole goal")
    p.add_argument("--world-model", default="likely", choices=("likely", "sample"),
                   help="plan in the belief's most likely world or in a sampled one")
    p.add_argument("--ground", action="store_true",
                   help="carry every action out with the robot in the PyBullet scene, replan "
                   "after geometric failures, and add the grounded columns (base path, arm "
                   "trajectory, object and robot poses; docs/dataset.md)")
    p.add_argument("--render", default=None, metavar="SIZE",
                   help="with --ground: add egocentric RGB and depth frames of SIZE pixels "
                   "(128, or WIDTHxHEIGHT like 128x96) as PNG bytes")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from symplan.data.collection import DEFAULT_SHARD_SIZE, CollectConfig, collect
    from symplan.data.executors import make_executor
    from symplan.world.expert import MAX_STEPS, ExpertConfig
    from symplan.world.tasks import load_splits

    if args.episodes < 1:
        raise InputError("--episodes must be at least 1", file="<command line>")
    if args.workers < 1:
        raise InputError("--workers must be at least 1", file="<command line>")
    if args.split not in load_splits():
        raise InputError(f"unknown split '{args.split}' (have {', '.join(load_splits())})",
                         file="<command line>")
    max_steps = args.max_steps if args.max_steps is not None else MAX_STEPS
    if max_steps < 1:
        raise InputError("--max-steps must be at least 1", file="<command line>")
    shard_size = args.shard_size if args.shard_size is not None else DEFAULT_SHARD_SIZE
    if shard_size < 1:
        raise InputError("--shard-size must be at least 1", file="<command line>")
    expert = ExpertConfig(planner=args.planner, max_steps=max_steps,
                          units_per_plan=args.units_per_plan or None,
                          world_model=args.world_model)
    render = parse_render_size(args.render) if args.render is not None else None
    if render is not None and not args.ground:
        raise InputError("--render needs --ground", file="<command line>")
    if args.ground:
        try:
            import symplan.geometry.grounded_expert  # noqa: F401
        except ModuleNotFoundError as err:
            print(f"symplan: error: --ground needs the geometry extra "
                  f"(pip install 'symplan[geometry]'): {err}", file=sys.stderr)
            return int(ExitCode.USAGE_ERROR)
    config = CollectConfig(split=args.split, episodes=args.episodes, seed=args.seed,
                           shard_size=shard_size, expert=expert, ground=args.ground,
                           render=render)
    executor = make_executor(args.workers, args.ray)
    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=args.episodes, unit="ep", desc=f"collect {args.split}",
                   file=sys.stderr, dynamic_ncols=True)

    def progress(done: int, total: int) -> None:
        if bar is not None:
            bar.n = done
            bar.refresh()

    try:
        summary = collect(config, args.out, executor, resume=args.resume, progress=progress)
    except KeyboardInterrupt:
        if bar is not None:
            bar.close()
        print(f"symplan: interrupted; completed shards are kept in {args.out}. Rerun the same "
              "command with --resume to finish.", file=sys.stderr)
        return int(ExitCode.INTERRUPTED)
    finally:
        if bar is not None:
            bar.close()
        shutdown = getattr(executor, "shutdown", None)
        if shutdown is not None:
            shutdown()
    print(f"episodes: {summary.episodes} ({summary.new_episodes} new, "
          f"{summary.skipped_shards} shards already done)")
    print(f"success rate: {summary.success_rate:.4f} ({summary.successes}/{summary.episodes})")
    print(f"steps: {summary.steps}")
    print(f"wall time: {summary.seconds:.1f} s  trajectories/s: "
          f"{summary.trajectories_per_second:.2f}  steps/s: {summary.steps_per_second:.1f}")
    print(f"output: {args.out}")
    return int(ExitCode.SOLVED)


def parse_render_size(text: str) -> tuple[int, int]:
    """``128`` -> (128, 128); ``128x96`` -> (128, 96) (width x height)."""
    try:
        parts = [int(v) for v in text.lower().split("x")]
    except ValueError:
        parts = []
    if len(parts) == 1:
        parts = parts * 2
    if len(parts) != 2 or not all(8 <= v <= 2048 for v in parts):
        raise InputError(f"--render expects SIZE or WIDTHxHEIGHT between 8 and 2048, got "
                         f"'{text}'", file="<command line>")
    return parts[0], parts[1]
