"""Behaviour cloning: cross-entropy on the expert's verb and objects, AdamW, resumable.

A run directory holds everything needed to continue or evaluate it::

    RUN/train.json       the TrainConfig (a resume must match it)
    RUN/setup/           the policy as initialised, with tokenizer and vocabulary
    RUN/checkpoint.pt    latest weights, optimiser, schedule, RNG and data position (atomic)
    RUN/log.csv          one row per logged step (and validation rows), the learning curves
    RUN/tb/              the same scalars as TensorBoard events
    RUN/policy/          the trained policy (``learned.policy.load_policy``)

Resuming is exact: the checkpoint restores the weights, the optimiser moments, the schedule, the
torch RNG (dropout) and the data position, and the data order does not depend on where a run
was cut (``learned/data.py``), so an interrupted-and-resumed run ends with the same weights as an
uninterrupted one.

With ``procs`` > 1 the run is data-parallel (``learned/parallel.py``): every process takes a share
of each batch, normalises its loss by the whole batch's label counts and adds its gradient to the
others', so the update is the one-process update up to the order of float additions. Dropout draws
differ (one stream per process), so a run is reproducible for a given ``procs``, not across them;
a resume must keep it.
"""

from __future__ import annotations

import csv
import functools
import io
import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch
from torch.utils.data import DataLoader

from learned.backbones import load_tokenizer, parse_backbone
from learned.data import ParquetSteps, scan_vocab
from learned.features import IGNORE, Batch, FeatureConfig, Featurizer, TextEncoder
from learned.heads import ActionLogits, action_loss
from learned.parallel import RNG_BYTES, ShardGroup, TrainingProcesses, rank_seed
from learned.policy import Policy, load_policy, save_policy
from learned.variants import build_policy, get_variant, variant_features
from symplan.atomic import write_bytes_atomic
from symplan.errors import InputError

LOG_FIELDS = ("step", "epoch", "split", "loss", "verb_loss", "object1_loss", "object2_loss",
              "verb_acc", "object_acc", "lr", "samples_per_s", "elapsed_s")
# Settings a resume may change without changing the result.
# "out": a run directory may be moved or copied and resumed where it now is.
RESUME_MAY_CHANGE = {"out", "max_steps", "workers", "log_every", "checkpoint_every",
                     "tensorboard"}


@dataclass
class TrainConfig:
    policy: str
    data: str
    out: str
    backbone: str = "gpt2"
    seed: int = 0
    batch_size: int = 32
    lr: float | None = None  # None: the variant's default
    weight_decay: float = 0.01
    warmup_steps: int = 100
    max_steps: int = 2000
    grad_clip: float = 1.0
    checkpoint_every: int = 250
    log_every: int = 10
    val_data: str | None = None
    val_every: int = 250
    val_batches: int = 20
    workers: int = 0
    window_rows: int = 16384
    # > 0: batches are runs of this many consecutive steps of an episode instead of shuffled
    # steps, so a causal LM computes each run's goal and history once (``learned/packing.py``;
    # the numbers are those of the per-step forward). Best with ``history_mode="blocks"`` and
    # the run as long as its block (history_window // 2). 0: shuffled steps.
    episode_chunk: int = 0
    # Training processes, one torch thread each, each computing a share of every batch
    # (``learned/parallel.py``). 1: one process, the caller's thread settings.
    procs: int = 1
    tensorboard: bool = True
    features: FeatureConfig = field(default_factory=FeatureConfig)
    policy_settings: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        data = asdict(self)
        data["features"] = self.features.to_json()
        return data

    @classmethod
    def from_json(cls, data: dict) -> TrainConfig:
        data = dict(data)
        data["features"] = FeatureConfig.from_json(data.get("features", {}))
        return cls(**data)


@dataclass
class TrainResult:
    run: Path
    step: int
    status: str  # "finished" or "interrupted"
    last_loss: float
    samples_per_s: float
    target_missing: int = 0
    steps_run: int = 0  # optimiser steps taken by this call (0: the run was already complete)
    samples_run: int = 0  # training samples in those steps
    loop_s: float = 0.0  # wall seconds of those steps (data, forward, backward, update, logs)
    cpu_s: float = 0.0  # CPU seconds of every training process over those steps


Progress = Callable[[int, int, dict], None]


def lr_factor(step: int, warmup: int, total: int) -> float:
    """Linear warm-up, then cosine decay to a tenth of the peak at ``total``."""
    if warmup > 0 and step < warmup:
        return (step + 1) / warmup
    progress = min(1.0, (step - warmup) / max(1, total - warmup))
    return 0.1 + 0.9 * 0.5 * (1.0 + math.cos(math.pi * progress))


def batch_accuracy(policy: Policy, batch: Batch) -> tuple[dict[str, torch.Tensor], dict]:
    """Loss parts plus teacher-forced verb and first-object accuracy."""
    logits = policy(batch)
    loss, parts = action_loss(logits, batch.verb, batch.objects)
    verb_hits, object_hits = _hits(logits, batch)
    object_labels = int((batch.objects[:, 0] != IGNORE).sum())
    return {"loss": loss}, {
        **{k: float(x) for k, x in parts.items()},
        "verb_acc": verb_hits / max(1, int((batch.verb != IGNORE).sum())),
        "object_acc": object_hits / object_labels if object_labels else float("nan")}


@torch.no_grad()
def _hits(logits: ActionLogits, batch: Batch) -> tuple[int, int]:
    """Teacher-forced hits: verbs, and first objects where the expert named one."""
    v = batch.verb != IGNORE
    o = batch.objects[:, 0] != IGNORE
    return (int((logits.verb.argmax(-1)[v] == batch.verb[v]).sum()),
            int((logits.objects[0].argmax(-1)[o] == batch.objects[o, 0]).sum()))


@dataclass
class LogWindow:
    """Running sums of the loss parts since the last log row (NaN parts are skipped)."""

    sums: dict = field(default_factory=dict)
    counts: dict = field(default_factory=dict)

    def add(self, parts: dict) -> None:
        for k, v in parts.items():
            if not math.isnan(v):
                self.sums[k] = self.sums.get(k, 0.0) + v
                self.counts[k] = self.counts.get(k, 0) + 1

    def mean(self) -> dict:
        return {k: self.sums[k] / self.counts[k] for k in self.sums}


class RunLog:
    """CSV plus TensorBoard; on resume the rows after the checkpoint are dropped from both."""

    def __init__(self, run: Path, resume_step: int | None, tensorboard: bool) -> None:
        self.path = run / "log.csv"
        rows: list[dict] = []
        if resume_step is not None and self.path.exists():
            with self.path.open(newline="") as f:
                rows = [r for r in csv.DictReader(f) if int(r["step"]) <= resume_step]
        self._rows = rows
        self._write()
        self.writer = None
        if tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError:  # the learned extra without tensorboard: CSV only
                SummaryWriter = None
            if SummaryWriter is not None:
                self.writer = SummaryWriter(str(run / "tb"),
                                            purge_step=resume_step + 1 if resume_step else None)

    def _write(self) -> None:
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=LOG_FIELDS, lineterminator="\n")
        w.writeheader()
        w.writerows(self._rows)
        write_bytes_atomic(self.path, buf.getvalue().encode())

    def add(self, row: dict) -> None:
        row = {k: row.get(k, "") for k in LOG_FIELDS}
        self._rows.append(row)
        with self.path.open("a", newline="") as f:
            csv.DictWriter(f, fieldnames=LOG_FIELDS, lineterminator="\n").writerow(row)
        if self.writer is not None:
            for k in LOG_FIELDS[3:]:
                value = row[k]
                if isinstance(value, float) and not math.isnan(value):
                    self.writer.add_scalar(f"{row['split']}/{k}", value, int(row["step"]))

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


def _check_resume(run: Path, config: TrainConfig) -> None:
    # Through the dataclass, so that settings added since the run was started count as their
    # defaults (the behaviour the run had).
    saved = json.loads((run / "train.json").read_text())
    try:
        saved = TrainConfig.from_json(saved).to_json()
    except (TypeError, InputError):
        pass  # settings this version does not know: compared as written, so they differ
    current = config.to_json()
    differ = sorted(k for k in current if k not in RESUME_MAY_CHANGE
                    and saved.get(k) != current.get(k))
    if differ:
        raise InputError(f"--resume with settings that differ from the run's: "
                         f"{', '.join(differ)} (saved: "
                         f"{', '.join(f'{k}={saved.get(k)!r}' for k in differ)})",
                         str(run / "train.json"))


def prepare_run(config: TrainConfig, resume: bool) -> tuple[Policy, object, bool]:
    """Create the run directory (or reopen it); returns (policy, tokenizer, resumed)."""
    run = Path(config.out)
    has_run = (run / "train.json").exists()
    if has_run and not resume:
        raise InputError(f"run directory {run} already holds a run; pass --resume to continue "
                         "it, or choose another --out", str(run))
    if has_run:
        _check_resume(run, config)
        if (run / "setup" / "policy.json").exists():
            policy, tokenizer = load_policy(run / "setup")
            return policy.train(), tokenizer, True
        # Killed before setup was written: start over with the same settings.
    get_variant(config.policy)  # an unknown name fails before the data scan
    vocab, classes, _ = scan_vocab(config.data)
    spec = parse_backbone(config.backbone)
    tokenizer = load_tokenizer(spec, classes)
    torch.manual_seed(config.seed)
    policy = build_policy(config.policy, config.backbone, len(tokenizer), vocab,
                          variant_features(config.policy, config.features),
                          config.policy_settings)
    run.mkdir(parents=True, exist_ok=True)
    save_policy(policy, run / "setup", tokenizer, {"variant": config.policy})
    write_bytes_atomic(run / "train.json", (json.dumps(config.to_json(), indent=2) + "\n").encode())
    return policy.train(), tokenizer, False


def _loader(dataset: ParquetSteps, workers: int, seed: int) -> DataLoader:
    # Our own generator: creating an iterator must not draw from the global RNG, or a resumed
    # run's dropout masks would differ from an uninterrupted run's.
    return DataLoader(dataset, batch_size=None, num_workers=workers,
                      generator=torch.Generator().manual_seed(seed),
                      multiprocessing_context="fork" if workers else None)


def validate(policy: Policy, dataset: ParquetSteps, batches: int) -> dict:
    """Mean loss parts over the first ``batches`` batches of the held-out set (fixed order)."""
    policy.eval()
    window = LogWindow()
    with torch.no_grad():
        for i, batch in enumerate(dataset.iter_batches(0)):
            if i >= batches:
                break
            window.add(batch_accuracy(policy, batch)[1])
    policy.train()
    return window.mean()


def train(config: TrainConfig, resume: bool = False, progress: Progress | None = None,
          should_stop: Callable[[], bool] | None = None) -> TrainResult:
    """Train (or continue) the run ``config.out``; returns when done or when asked to stop.

    ``should_stop`` is polled between optimiser steps; when it returns True a checkpoint is
    written and the function returns with status "interrupted". With ``config.procs`` > 1 the
    other processes are started here and gone when it returns (or raises); this process is
    rank 0, the only one that writes, and runs one torch thread meanwhile.
    """
    if config.max_steps < 1 or config.batch_size < 1:
        raise InputError("max_steps and batch_size must be positive")
    if config.episode_chunk < 0:
        raise InputError("episode_chunk must be 0 (shuffled steps) or positive", "--episode-chunk")
    if config.procs < 1:
        raise InputError("procs must be at least 1", "--procs")
    torch.use_deterministic_algorithms(True, warn_only=True)
    policy, tokenizer, resumed = prepare_run(config, resume)
    if config.procs == 1:
        return _train_rank(config, policy, tokenizer, resumed, None, progress, should_stop)
    params = list(policy.parameters())
    capacity = max(sum(p.numel() for p in params) + len(params) + _stats_size(policy),
                   config.procs * RNG_BYTES)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # one thread per process: the same arithmetic on every rank
    try:
        follow = functools.partial(_train_rank, config, policy, tokenizer, resumed)
        with TrainingProcesses(config.procs, capacity, follow) as group:
            return _train_rank(config, policy, tokenizer, resumed, group, progress, should_stop)
    finally:
        torch.set_num_threads(threads)


def _optimizer(config: TrainConfig, policy: Policy) -> torch.optim.AdamW:
    lr = config.lr if config.lr is not None else get_variant(config.policy).default_lr
    decay = [p for n, p in policy.named_parameters() if p.ndim >= 2 and "embedding" not in n
             and "wte" not in n and "wpe" not in n]
    no_decay = [p for n, p in policy.named_parameters() if not (p.ndim >= 2 and "embedding"
                not in n and "wte" not in n and "wpe" not in n)]
    # foreach: the same update as the per-tensor loop, a quarter faster on a CPU. Data-parallel
    # runs, where every process repeats the update on a share of the samples, take the fused
    # kernel, 2.7x faster again (the same update up to float rounding; one process keeps
    # foreach, so its runs stay what they were).
    kernel = {"fused": True} if config.procs > 1 else {"foreach": True}
    return torch.optim.AdamW([{"params": decay, "weight_decay": config.weight_decay},
                              {"params": no_decay, "weight_decay": 0.0}], lr=lr, **kernel)


def _train_rank(config: TrainConfig, policy: Policy, tokenizer, resumed: bool,
                group: ShardGroup | None, progress: Progress | None = None,
                should_stop: Callable[[], bool] | None = None) -> TrainResult:
    """The training loop of one process: the only one (``group`` None) or a rank of
    ``config.procs``. Every rank takes the same steps on its share of each batch and takes
    part in each checkpoint; only rank 0 logs, validates and writes."""
    run = Path(config.out)
    lead = group is None or group.rank == 0
    optimizer = _optimizer(config, policy)
    schedule = torch.optim.lr_scheduler.LambdaLR(
        optimizer, lambda s: lr_factor(s, config.warmup_steps, config.max_steps))

    step, epoch, batch_in_epoch = 0, 0, 0
    window = LogWindow()  # the steps since the last log row, averaged into it
    checkpoint_path = run / "checkpoint.pt"
    if resumed and checkpoint_path.exists():
        state = torch.load(checkpoint_path, weights_only=False)
        policy.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        schedule.load_state_dict(state["schedule"])
        torch.set_rng_state(state["rng"] if lead else state["rank_rngs"][group.rank - 1])
        step, epoch, batch_in_epoch = state["step"], state["epoch"], state["batch_in_epoch"]
        window = state["log_window"]
    else:
        # Training's RNG stream starts here, the same way in a fresh run and in one resumed
        # before its first checkpoint (whose weights come from setup/).
        torch.manual_seed(rank_seed(config.seed, group.rank) if group else config.seed)

    first_step = step
    part = (group.rank, group.procs) if group else (0, 1)
    featurizer = Featurizer(TextEncoder(tokenizer), policy.vocab, policy.features)
    dataset = ParquetSteps(config.data, featurizer, config.batch_size, config.seed,
                           config.window_rows, episode_chunk=config.episode_chunk, part=part)
    val_set = None
    if config.val_data and lead:
        val_set = ParquetSteps(config.val_data, featurizer, config.batch_size, config.seed,
                               config.window_rows, episode_chunk=config.episode_chunk)
    log = RunLog(run, step if resumed else None, config.tensorboard) if lead else None

    def checkpoint() -> None:
        rank_rngs = None
        if group is not None:  # every rank's dropout stream, for an exact resume
            states = group.gather(torch.get_rng_state().float())
            rank_rngs = [states[r].to(torch.uint8) for r in range(1, group.procs)]
        if not lead:
            return
        buf = io.BytesIO()
        state = {"model": policy.state_dict(), "optimizer": optimizer.state_dict(),
                 "schedule": schedule.state_dict(), "rng": torch.get_rng_state(),
                 "step": step, "epoch": epoch, "batch_in_epoch": batch_in_epoch,
                 "log_window": window}
        if rank_rngs is not None:
            state["rank_rngs"] = rank_rngs
        torch.save(state, buf)
        write_bytes_atomic(checkpoint_path, buf.getvalue())

    status, last_loss, rate = "finished", float("nan"), 0.0
    started = window_start = time.perf_counter()
    cpu_start = time.process_time()
    cpu = window_cpu = 0.0  # CPU seconds of every process since the loop started
    window_samples = samples_run = 0
    missing = 0
    params = list(policy.parameters())
    policy.train()
    try:
        while step < config.max_steps:
            dataset.set_position(epoch, batch_in_epoch)
            for batch in _loader(dataset, config.workers, config.seed):
                stopping = False
                if group is None:
                    loss, parts = batch_accuracy(policy, batch)
                    optimizer.zero_grad(set_to_none=True)
                    loss["loss"].backward()
                    samples, batch_missing = batch.size, batch.target_missing
                    cpu = time.process_time() - cpu_start
                else:
                    ask = lead and should_stop is not None and should_stop()
                    optimizer.zero_grad(set_to_none=True)
                    parts, samples, batch_missing, stopping, cpu = _shared_step(
                        policy, params, batch, group, ask, time.process_time() - cpu_start)
                if config.grad_clip > 0:
                    torch.nn.utils.clip_grad_norm_(policy.parameters(), config.grad_clip)
                optimizer.step()
                schedule.step()
                step += 1
                batch_in_epoch += 1
                window_samples += samples
                samples_run += samples
                missing += batch_missing
                window.add(parts)
                if step % config.log_every == 0 or step == config.max_steps:
                    now = time.perf_counter()
                    rate = window_samples / max(1e-9, now - window_start)
                    row = {"step": step, "epoch": epoch, "split": "train", **window.mean(),
                           "lr": schedule.get_last_lr()[0], "samples_per_s": rate,
                           "elapsed_s": now - started,
                           # not in log.csv: for benchmarks reading the progress rows
                           "samples": window_samples, "window_s": now - window_start,
                           "cpu_s": cpu - window_cpu}
                    window_start, window_samples, window_cpu = now, 0, cpu
                    window = LogWindow()
                    last_loss = row.get("loss", float("nan"))
                    if log is not None:
                        log.add(row)
                    if progress is not None:
                        progress(step, config.max_steps, row)
                if val_set is not None and (step % config.val_every == 0
                                            or step == config.max_steps):
                    log.add({"step": step, "epoch": epoch, "split": "val",
                             **validate(policy, val_set, config.val_batches)})
                if step % config.checkpoint_every == 0 or step == config.max_steps:
                    checkpoint()
                if step >= config.max_steps:
                    break
                if group is None:
                    stopping = should_stop is not None and should_stop()
                if stopping:
                    checkpoint()
                    status = "interrupted"
                    break
            else:
                epoch, batch_in_epoch = epoch + 1, 0
                continue
            break
    finally:
        if log is not None:
            log.close()
    loop_s = time.perf_counter() - started
    if status == "finished" and lead:
        save_policy(policy, run / "policy", tokenizer,
                    {"variant": config.policy, "step": step, "seed": config.seed,
                     "backbone": config.backbone})
    return TrainResult(run, step, status, last_loss, rate, missing, step - first_step,
                       samples_run, loop_s, cpu)


# -- one data-parallel step ---------------------------------------------------------------------
# After the gradients, the shared sum carries: per object slot its loss sum, then the verb loss
# sum, verb and object hits, rank 0's stop request and each rank's CPU seconds.
def _slots(policy: Policy) -> int:
    return max(1, policy.vocab.max_arity)


def _stats_size(policy: Policy) -> int:
    return _slots(policy) + 5


def _label_counts(batch: Batch | None, slots: int) -> torch.Tensor:
    """``[samples, verb labels, labels of each object slot (as the loss counts them: earlier
    slots known), first-object labels (as the accuracy counts them), steps missing a target]``."""
    counts = torch.zeros(slots + 4)
    if batch is None:
        return counts
    counts[0] = batch.size
    counts[1] = (batch.verb != IGNORE).sum()
    known = torch.ones_like(batch.verb, dtype=torch.bool)
    for k in range(slots):
        labelled = known & (batch.objects[:, k] != IGNORE)
        counts[2 + k] = labelled.sum()
        known = labelled
    counts[2 + slots] = (batch.objects[:, 0] != IGNORE).sum()
    counts[3 + slots] = batch.target_missing
    return counts


def _shared_step(policy: Policy, params: list[torch.Tensor], batch: Batch | None,
                 group: ShardGroup, stop: bool, cpu: float
                 ) -> tuple[dict, int, int, bool, float]:
    """Forward and backward on this rank's share (``batch``; None: an empty share), then every
    rank's gradients summed into ``p.grad``. Returns the whole batch's loss parts, samples,
    steps missing a target, rank 0's stop request and the CPU seconds of all ranks."""
    slots = _slots(policy)
    counts = group.sum(_label_counts(batch, slots))
    verb_labels, slot_labels = counts[1], counts[2:2 + slots]
    stats = torch.zeros(_stats_size(policy))
    if batch is not None:
        # Each loss term over the whole batch's label count: the ranks' terms add up to it.
        logits = policy(batch)
        loss, share = action_loss(logits, batch.verb, batch.objects, counts[1:2 + slots])
        loss.backward()
        stats[0] = share["verb_loss"]
        for k in range(slots):
            stats[1 + k] = share.get(f"object{k + 1}_loss", 0.0)
        stats[slots + 1], stats[slots + 2] = _hits(logits, batch)
    stats[slots + 3] = float(stop)
    stats[slots + 4] = cpu
    grads = [p.grad.reshape(-1) if p.grad is not None else p.new_zeros(p.numel())
             for p in params]
    has_grad = torch.tensor([p.grad is not None for p in params], dtype=torch.float32)
    total = group.sum(torch.cat([*grads, has_grad, stats]))
    at = 0
    flags = total[-len(params) - len(stats):-len(stats)]
    for p, flag in zip(params, flags.tolist(), strict=True):
        # A parameter no rank reached keeps no gradient, as in one process (AdamW skips it).
        p.grad = total[at:at + p.numel()].view_as(p) if flag > 0 else None
        at += p.numel()
    stats = total[-len(stats):].tolist()
    parts = {"verb_loss": stats[0]}
    loss = parts["verb_loss"]
    for k in range(slots):
        if slot_labels[k] > 0:
            parts[f"object{k + 1}_loss"] = stats[1 + k]
            loss += parts[f"object{k + 1}_loss"]
    parts["loss"] = loss
    parts["verb_acc"] = stats[slots + 1] / max(1.0, float(verb_labels))
    object_labels = float(counts[2 + slots])
    parts["object_acc"] = stats[slots + 2] / object_labels if object_labels else float("nan")
    return (parts, int(counts[0]), int(counts[3 + slots]), stats[slots + 3] > 0,
            stats[slots + 4])


def load_train_config(run: str | Path) -> TrainConfig:
    path = Path(run) / "train.json"
    if not path.is_file():
        raise InputError(f"not a training run directory (no {path.name})", str(path))
    try:
        return TrainConfig.from_json(json.loads(path.read_text()))
    except (json.JSONDecodeError, TypeError) as err:
        raise InputError(f"unreadable training config: {err}", str(path)) from None

