"""``symplan evaluate RUN``: roll a trained policy out in the household env and score it."""

from __future__ import annotations

import argparse
import sys

from symplan.errors import UsageError, missing_extra

EXIT_CODES_HELP = """exit codes:
  0   evaluated; results in RUN/eval/ (results.md, results.json, splits.png, learning_curve.png)
  31  no trained policy in RUN, or a bad saved policy (the message names the file)
  36  usage error, or the learned extra is not installed
  130 interrupted (Ctrl-C): the workers are stopped and the split's files are not written

example (one worker process per usable CPU unless --workers says otherwise):
  symplan evaluate runs/s0 --split zero-shot --episodes 100 --seeds 5
"""
SPLITS = ("normal", "abnormal-init", "zero-shot", "abnormal-zero-shot")  # what 'all' means
# 2-3 predicate goals, for policies trained on train-short (learned.metrics.SHORT_SPLITS).
SHORT_SPLITS = ("normal-short", "zero-shot-short")



def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "evaluate", help="evaluate a trained policy: SR, GC and oracle-weighted success",
        description="Roll RUN's policy out in the household env (70-action limit; an infeasible "
        "action is a failed step) and report per split: success rate, goal-condition success "
        "(pooled over episodes), success weighted by oracle plan length over executed length; "
        "mean and 95% bootstrap interval over seeds.",
        epilog=EXIT_CODES_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dir", metavar="RUN",
                   help="training run directory (or a saved policy directory)")
    p.add_argument("--split", default="normal",
                   help=f"one of {', '.join(SPLITS + SHORT_SPLITS)}, a comma-separated list, "
                   f"or 'all' ({', '.join(SPLITS)})")
    p.add_argument("--episodes", type=int, default=100, help="episodes per seed (default 100)")
    p.add_argument("--seeds", type=int, default=5, help="evaluation seeds (default 5)")
    p.add_argument("--limit", type=int, default=70, help="action limit per episode (default 70)")
    p.add_argument("--parallel", type=int, default=64,
                   help="episodes stepped together, per worker (default 64)")
    p.add_argument("--threads", type=int, default=None,
                   help="torch intra-op threads (with --workers 1)")
    p.add_argument("--workers", type=int, default=None,
                   help="processes rolling out disjoint episodes, one torch thread each "
                   "(default: the usable CPUs, at most the episodes; the results do not "
                   "depend on it)")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    splits = SPLITS if args.split == "all" else tuple(s.strip() for s in args.split.split(","))
    for option in ("workers", "parallel"):
        if getattr(args, option) is not None and getattr(args, option) < 1:
            raise UsageError(f"--{option} must be at least 1, got {getattr(args, option)}",
                             f"--{option}")
    unknown = [s for s in splits if s not in SPLITS + SHORT_SPLITS]
    if unknown:
        raise UsageError(f"unknown split {unknown[0]!r}; expected one of "
                         f"{', '.join(SPLITS + SHORT_SPLITS)} "
                          "or 'all'", "--split")
    try:
        from tqdm import tqdm

        from learned.backbones import prepare_runtime
        from learned.evaluate import evaluate_run
        from learned.rollout_workers import usable_workers
    except ModuleNotFoundError as err:
        raise missing_extra("symplan evaluate", "learned", err) from None
    prepare_runtime(args.threads)
    workers = args.workers if args.workers is not None else usable_workers(
        args.episodes * args.seeds)
    result = None
    for split in splits:
        bar = tqdm(total=args.episodes * args.seeds, unit="episode", desc=split,
                   disable=args.quiet, file=sys.stderr)

        def progress(done: int, total: int, bar=bar) -> None:
            bar.update(done - bar.n)

        try:
            result = evaluate_run(args.run_dir, split, args.episodes, args.seeds, limit=args.limit,
                                  parallel=args.parallel, progress=progress,
                                  workers=workers)
        finally:
            bar.close()
    assert result is not None
    if args.json:
        print((result.directory / "results.json").read_text(), end="")
    else:
        print((result.directory / "results.md").read_text(), end="")
        print(f"({result.episodes_per_s:.1f} episodes/s; files in {result.directory})")
    return 0
