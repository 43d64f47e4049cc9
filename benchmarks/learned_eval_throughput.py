"""Evaluation episodes/s in the household env, by rollout workers, for the GPT-2 2x128 LID policy.

Usage::

    python benchmarks/learned_eval_throughput.py --data /tmp/hh --workers 1,2
    python benchmarks/learned_eval_throughput.py --data /tmp/hh --run runs/scratch-s0 --workers 2
    python benchmarks/learned_eval_throughput.py --data /tmp/hh --root /tmp/old-checkout  # before

Cases: "untrained" is LID scratch, ``small-gpt2:n_layer=2,n_embd=128,n_head=4``, block history
(the packed training configuration), freshly initialised under seed 0: it never finishes an
episode, so every episode runs to the 70-action limit (the worst case the target is quoted
for; most of its actions are refused, and a refused action is cheaper than an accepted one,
see ``docs/benchmarks.md``). ``--run`` adds a trained policy, which finishes episodes early.

Each timing runs ``--episodes`` episodes of ``--split`` (evaluation seed = the repeat's index,
so the repeats meet different tasks and two trees meet the same ones; the layouts load during
the first repeat, which the median leaves out) through
``learned.evaluate.rollout``, exactly what ``symplan evaluate`` runs, task sampling included.
Printed per case and worker count: medians over ``--repeats`` of episodes per wall second,
episodes per CPU second (this process and its workers, all threads) and decisions per wall
second, with the mean steps and refused fraction. ``--root`` imports the code from another
checkout (``git archive HEAD | tar -x -C DIR``) for before/after runs; a tree without rollout
workers runs ``--workers 1`` only.

``--profile``: instead, one rollout per case (one worker, ``--episodes`` episodes of seed 0,
after one untimed episode that loads the layouts) with the CPU time of this thread spent in
each stage of a decision, per decision: the transformer forward, the node layers, the node
encoder, the cache's bookkeeping, the heads, the env's step and its parts, featurisation,
task sampling and the oracle. A stage's time includes the stages it calls (indented).
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import resource
import statistics
import sys
import time
from pathlib import Path

SMALL = "small-gpt2:n_layer=2,n_embd=128,n_head=4"


def cpu_seconds() -> float:
    """CPU time of this process and of its waited-for children (the rollout workers)."""
    own, kids = (resource.getrusage(w) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN))
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def time_rollouts(rollout, policy, tokenizer, factory, split: str, episodes: int, parallel: int,
                  workers: int, repeats: int) -> dict[str, float]:
    extra = {"workers": workers} if workers > 1 else {}
    rates, cpu_rates, step_rates, steps, refused = [], [], [], [], []
    for r in range(repeats):
        start, cpu = time.perf_counter(), cpu_seconds()
        outcomes = rollout(policy, tokenizer, factory, split, episodes, [r],
                           parallel=parallel, **extra)
        wall, used = time.perf_counter() - start, cpu_seconds() - cpu
        n_steps = sum(o.steps for o in outcomes)
        rates.append(len(outcomes) / wall)
        cpu_rates.append(len(outcomes) / used)
        step_rates.append(n_steps / wall)
        steps.append(n_steps / len(outcomes))
        refused.append(sum(o.failed_steps for o in outcomes) / max(1, n_steps))
    return {"eps": statistics.median(rates), "cpu": statistics.median(cpu_rates),
            "steps_s": statistics.median(step_rates), "steps": statistics.mean(steps),
            "refused": statistics.mean(refused)}


# (label, module, attribute path): the stages ``--profile`` times, parents before children.
STAGES = (
    ("policy encoding (all)", "learned.lid", "LIDPolicy.encode_cached"),
    ("  GPT-2 forward + cache", "learned.packing", "PrefixCache.step"),
    ("    GPT-2 forward", "learned.packing", "forward"),
    ("  node layers + pooling", "learned.lid", "LIDPolicy._readout"),
    ("  node encoder", "learned.encoders", "InputEncoder.encode_nodes"),
    ("heads (decode, redraws)", "learned.heads", "ActionHeads.decode"),
    ("env step (all)", "symplan.envs.household", "HouseholdEnv.advance"),
    ("env step (all, step API)", "symplan.envs.household", "HouseholdEnv.step"),
    ("  observe", "symplan.world.simulator", "HouseholdWorld.observe"),
    ("  apply", "symplan.world.simulator", "HouseholdWorld.apply"),
    ("  complete the action", "symplan.world.simulator", "HouseholdWorld.complete"),
    ("  goal counts", "symplan.world.simulator", "HouseholdWorld.goal_counts"),
    ("  Gymnasium observation", "symplan.envs.household", "encode_observation"),
    ("  info observation dict", "symplan.envs.household", "observation_dict"),
    ("featurise: observation -> step", "learned.evaluate", "step_from_observation"),
    ("featurise: dicts -> step", "learned.evaluate", "step_from_view"),
    ("featurise: tokens, node arrays", "learned.features", "Featurizer.encode_all"),
    ("featurise: collate", "learned.evaluate", "collate"),
    ("task sampling", "symplan.world.tasks", "TaskSampler.task"),
    ("env reset", "symplan.envs.household", "HouseholdEnv.reset"),
    ("oracle plans (successes)", "symplan.world.expert", "oracle_plan"),
)


def profile_rollout(rollout, policy, tokenizer, factory, split: str, episodes: int,
                    parallel: int) -> tuple[list[tuple[str, float]], float, int]:
    """Thread CPU seconds per stage (``STAGES``), the rollout's total and its decision count."""
    import importlib

    spent: dict[str, float] = {}
    undo = []
    for label, module_name, path in STAGES:
        owner = importlib.import_module(module_name)
        *outer, name = path.split(".")
        for part in outer:
            owner = getattr(owner, part, None)
        if owner is None or not callable(getattr(owner, name, None)):
            continue  # not in this tree
        original = getattr(owner, name)
        spent[label] = 0.0

        def timed(*args, _f=original, _label=label, **kwargs):
            start = time.thread_time()
            try:
                return _f(*args, **kwargs)
            finally:
                spent[_label] += time.thread_time() - start

        setattr(owner, name, timed)
        undo.append((owner, name, original))
    try:
        rollout(policy, tokenizer, factory, split, 1, [99], parallel=1)  # layouts load
        for label in spent:
            spent[label] = 0.0
        start = time.thread_time()
        outcomes = rollout(policy, tokenizer, factory, split, episodes, [0], parallel=parallel)
        total = time.thread_time() - start
    finally:
        for owner, name, original in reversed(undo):
            setattr(owner, name, original)
    rows = [(label, seconds) for label, seconds in spent.items() if seconds > 0]
    return rows, total, sum(o.steps for o in outcomes)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", required=True, help="a collect-expert output directory "
                        "(its vocabulary builds the untrained policy)")
    parser.add_argument("--run", default=None, help="also time this trained run's policy")
    parser.add_argument("--split", default="normal")
    parser.add_argument("--episodes", type=int, default=32, help="episodes per timing")
    parser.add_argument("--parallel", type=int, default=32, help="episodes stepped together")
    parser.add_argument("--workers", default="1,2", help="comma-separated worker counts")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (workers: 1)")
    parser.add_argument("--root", default=None, help="import the code from this checkout")
    parser.add_argument("--profile", action="store_true",
                        help="print CPU time per decision by stage instead (one worker)")
    args = parser.parse_args()
    root = Path(args.root).resolve() if args.root else Path(__file__).resolve().parent.parent
    sys.path.insert(0, str(root))

    import torch
    from transformers.utils import logging as hf_logging

    from learned.backbones import load_tokenizer, parse_backbone
    from learned.data import scan_vocab
    from learned.evaluate import household_env_factory, policy_dir, rollout
    from learned.features import FeatureConfig
    from learned.policy import load_policy
    from learned.variants import build_policy, variant_features

    hf_logging.set_verbosity_error()
    torch.set_num_threads(args.threads)
    has_workers = "workers" in inspect.signature(rollout).parameters
    counts = [int(w) for w in args.workers.split(",") if has_workers or int(w) == 1]
    vocab, classes, _ = scan_vocab(args.data)
    tokenizer = load_tokenizer(parse_backbone(SMALL), classes)
    torch.manual_seed(0)
    features = dataclasses.replace(variant_features("lid-scratch", FeatureConfig()),
                                   history_mode="blocks")
    cases = [("LID scratch 2x128, untrained (70-step worst case)",
              build_policy("lid-scratch", SMALL, len(tokenizer), vocab, features), tokenizer)]
    if args.run:
        trained, trained_tokenizer = load_policy(policy_dir(args.run))
        cases.append((f"trained: {args.run}", trained, trained_tokenizer))
    if args.profile:
        for label, policy, tok in cases:
            policy.eval()
            rows, total, steps = profile_rollout(rollout, policy, tok, household_env_factory(),
                                                 args.split, args.episodes, args.parallel)
            print(f"\n{label}: {steps} decisions, {1000 * total / steps:.2f} ms of CPU each "
                  f"(code: {root})\n")
            print("| stage | ms per decision | share |")
            print("| --- | ---: | ---: |")
            for stage, seconds in rows:
                print(f"| {stage} | {1000 * seconds / steps:.3f} | {seconds / total:.0%} |")
        return
    print(f"code: {root}; split {args.split}, {args.episodes} episodes x {args.repeats} "
          f"repeats, parallel {args.parallel}, torch threads {torch.get_num_threads()}\n")
    print("| policy | workers | episodes/s | episodes per CPU-s | decisions/s | steps/episode "
          "| refused |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for label, policy, tok in cases:
        policy.eval()
        factory = household_env_factory()  # one per case: the layouts load in the first repeat
        for workers in counts:
            t = time_rollouts(rollout, policy, tok, factory, args.split,
                              args.episodes, args.parallel, workers, args.repeats)
            print(f"| {label} | {workers} | {t['eps']:.1f} | {t['cpu']:.1f} | "
                  f"{t['steps_s']:.0f} | {t['steps']:.1f} | {t['refused']:.0%} |", flush=True)


if __name__ == "__main__":
    main()
