"""``symplan train``: behaviour-clone a learned policy on collect-expert Parquet shards."""

from __future__ import annotations

import argparse
import signal
import sys

from symplan.errors import ExitCode, missing_extra

EXIT_CODES_HELP = """exit codes:
  0   trained (or the run was already complete)
  31  bad data, run directory or backbone (the message names the file or option)
  36  usage error, or the learned extra is not installed
  130 interrupted: a checkpoint was written; rerun the same command with --resume

example:
  symplan train --policy lid-scratch --backbone small-gpt2 --data data/train --seed 0 --out runs/s0
"""



def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "train", help="train a learned policy (LID and baselines) by behaviour cloning",
        description="Behaviour cloning on expert steps: cross-entropy on the verb and its "
        "objects, AdamW, checkpoints and exact resume. POLICY is one of the LID comparison's "
        "variants (lid, lid-scratch, lid-nohist, lid-scratch-nohist, lid-random-string, "
        "lid-learned-goal|history|obs|all, mlp-n, mlp-1, lstm).",
        epilog=EXIT_CODES_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policy", default="lid", help="policy variant (default: lid)")
    p.add_argument("--data", required=True, help="collect-expert output directory (or shards)")
    p.add_argument("--backbone", default=None,
                   help="hub name or local directory for AutoModel.from_pretrained, or a "
                   "built-in config: tiny-gpt2, small-gpt2[:n_layer=2,n_embd=128] (default: "
                   "gpt2 for lid variants; for mlp/lstm baselines, which only borrow its "
                   "tokenizer, the built-in word-level one)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="run directory")
    p.add_argument("--steps", type=int, default=2000, help="optimiser steps (default 2000)")
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument("--lr", type=float, default=None, help="peak learning rate (default: 1e-4 "
                   "for LID variants, 1e-3 for baselines)")
    p.add_argument("--weight-decay", type=float, default=0.01)
    p.add_argument("--warmup", type=int, default=100, help="warm-up steps")
    p.add_argument("--checkpoint-every", type=int, default=250)
    p.add_argument("--log-every", type=int, default=10)
    p.add_argument("--val-data", default=None, help="held-out steps for validation curves")
    p.add_argument("--val-every", type=int, default=250)
    p.add_argument("--workers", type=int, default=0, help="DataLoader worker processes")
    p.add_argument("--history-window", type=int, default=None,
                   help="most recent actions rendered as history (default 10)")
    p.add_argument("--history-mode", choices=("sliding", "blocks"), default=None,
                   help="sliding: the last --history-window actions (default); blocks: the "
                   "actions since the previous block of half the window began, so a causal LM "
                   "shares one history among a block's steps (docs/learned.md)")
    p.add_argument("--episode-chunk", type=int, default=0,
                   help="batch runs of N consecutive steps of an episode (0: shuffled steps); "
                   "a GPT-2 backbone then computes each run's goal and history once")
    p.add_argument("--max-nodes", type=int, default=None, help="observation nodes kept (64)")
    p.add_argument("--threads", type=int, default=None,
                   help="torch intra-op threads of a one-process run (with --procs > 1 every "
                   "process runs one)")
    p.add_argument("--procs", type=int, default=1,
                   help="data-parallel training processes, each computing a share of every "
                   "batch (default 1); the update is the one-process update up to float "
                   "rounding, dropout draws differ, so a --resume must keep the number")
    p.add_argument("--no-tensorboard", action="store_true", help="CSV log only")
    p.add_argument("--resume", action="store_true", help="continue the run in --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    try:
        from tqdm import tqdm

        from learned.backbones import prepare_runtime
        from learned.features import FeatureConfig
        from learned.train import TrainConfig, train
    except ModuleNotFoundError as err:
        raise missing_extra("symplan train", "learned", err) from None
    import dataclasses

    prepare_runtime(args.threads)
    features = FeatureConfig()
    if args.history_window is not None:
        features = dataclasses.replace(features, history_window=args.history_window)
    if args.history_mode is not None:
        features = dataclasses.replace(features, history_mode=args.history_mode)
    if args.max_nodes is not None:
        features = dataclasses.replace(features, max_nodes=args.max_nodes)
    from learned.variants import get_variant

    backbone = args.backbone
    if backbone is None:
        backbone = "gpt2" if get_variant(args.policy).uses_backbone else "tiny-gpt2"
    config = TrainConfig(
        policy=args.policy, data=args.data, out=args.out, backbone=backbone,
        seed=args.seed, batch_size=args.batch_size, lr=args.lr, weight_decay=args.weight_decay,
        warmup_steps=args.warmup, max_steps=args.steps, checkpoint_every=args.checkpoint_every,
        log_every=args.log_every, val_data=args.val_data, val_every=args.val_every,
        workers=args.workers, episode_chunk=args.episode_chunk, procs=args.procs,
        tensorboard=not args.no_tensorboard, features=features)

    stop = {"requested": False}

    def request_stop(signum, frame) -> None:
        # First signal: finish the step, checkpoint, return. A second one: stop at once.
        if stop["requested"]:
            raise KeyboardInterrupt
        stop["requested"] = True

    previous = {s: signal.signal(s, request_stop) for s in (signal.SIGINT, signal.SIGTERM)}
    bar = tqdm(total=config.max_steps, unit="step", disable=args.quiet, file=sys.stderr)

    def progress(step: int, total: int, row: dict) -> None:
        bar.n = step
        bar.set_postfix(loss=f"{row['loss']:.3f}", obj=f"{row['object_acc']:.2f}",
                        sps=f"{row['samples_per_s']:.0f}", refresh=False)
        bar.refresh()

    try:
        result = train(config, resume=args.resume, progress=progress,
                       should_stop=lambda: stop["requested"])
    finally:
        bar.close()
        for s, handler in previous.items():
            signal.signal(s, handler)
    if result.status == "interrupted":
        print(f"symplan train: interrupted at step {result.step}; checkpoint written. Continue "
              f"with the same command plus --resume", file=sys.stderr)
        return int(ExitCode.INTERRUPTED)
    if result.steps_run == 0:
        print(f"run {result.run} is already complete ({result.step} steps); policy in "
              f"{result.run / 'policy'}")
        return 0
    print(f"trained {config.policy} for {result.step} steps: final loss {result.last_loss:.4f}, "
          f"{result.samples_per_s:.0f} samples/s; policy in {result.run / 'policy'}")
    if result.target_missing:
        print(f"note: {result.target_missing} training steps named an object that was not "
              "visible; their object loss was skipped", file=sys.stderr)
    return 0
