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
"""

from __future__ import annotations

import csv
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
from learned.heads import action_loss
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
    with torch.no_grad():
        v = batch.verb != IGNORE
        verb_acc = (logits.verb.argmax(-1)[v] == batch.verb[v]).float().mean()
        o = batch.objects[:, 0] != IGNORE
        obj_acc = (logits.objects[0].argmax(-1)[o] == batch.objects[o, 0]).float().mean() \
            if o.any() else torch.tensor(float("nan"))
    return {"loss": loss}, {**{k: float(x) for k, x in parts.items()},
                            "verb_acc": float(verb_acc), "object_acc": float(obj_acc)}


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
    written and the function returns with status "interrupted".
    """
    if config.max_steps < 1 or config.batch_size < 1:
        raise InputError("max_steps and batch_size must be positive")
    if config.episode_chunk < 0:
        raise InputError("episode_chunk must be 0 (shuffled steps) or positive", "--episode-chunk")
    torch.use_deterministic_algorithms(True, warn_only=True)
    policy, tokenizer, resumed = prepare_run(config, resume)
    run = Path(config.out)
    variant = get_variant(config.policy)
    lr = config.lr if config.lr is not None else variant.default_lr
    decay = [p for n, p in policy.named_parameters() if p.ndim >= 2 and "embedding" not in n
             and "wte" not in n and "wpe" not in n]
    no_decay = [p for n, p in policy.named_parameters() if not (p.ndim >= 2 and "embedding"
                not in n and "wte" not in n and "wpe" not in n)]
    optimizer = torch.optim.AdamW([{"params": decay, "weight_decay": config.weight_decay},
                                   {"params": no_decay, "weight_decay": 0.0}], lr=lr,
                                  foreach=True)  # the same update, a quarter faster on a CPU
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
        torch.set_rng_state(state["rng"])
        step, epoch, batch_in_epoch = state["step"], state["epoch"], state["batch_in_epoch"]
        window = state["log_window"]
    else:
        # Training's RNG stream starts here, the same way in a fresh run and in one resumed
        # before its first checkpoint (whose weights come from setup/).
        torch.manual_seed(config.seed)

    first_step = step
    featurizer = Featurizer(TextEncoder(tokenizer), policy.vocab, policy.features)
    dataset = ParquetSteps(config.data, featurizer, config.batch_size, config.seed,
                           config.window_rows, episode_chunk=config.episode_chunk)
    val_set = None
    if config.val_data:
        val_set = ParquetSteps(config.val_data, featurizer, config.batch_size, config.seed,
                               config.window_rows, episode_chunk=config.episode_chunk)
    log = RunLog(run, step if resumed else None, config.tensorboard)

    def checkpoint() -> None:
        buf = io.BytesIO()
        torch.save({"model": policy.state_dict(), "optimizer": optimizer.state_dict(),
                    "schedule": schedule.state_dict(), "rng": torch.get_rng_state(),
                    "step": step, "epoch": epoch, "batch_in_epoch": batch_in_epoch,
                    "log_window": window}, buf)
        write_bytes_atomic(checkpoint_path, buf.getvalue())

    status, last_loss, rate = "finished", float("nan"), 0.0
    started = window_start = time.perf_counter()
    window_samples = 0
    missing = 0
    policy.train()
    try:
        while step < config.max_steps:
            dataset.set_position(epoch, batch_in_epoch)
            for batch in _loader(dataset, config.workers, config.seed):
                loss, parts = batch_accuracy(policy, batch)
                optimizer.zero_grad(set_to_none=True)
                loss["loss"].backward()
                if config.grad_clip > 0:
                    torch.nn.utils.clip_grad_norm_(policy.parameters(), config.grad_clip)
                optimizer.step()
                schedule.step()
                step += 1
                batch_in_epoch += 1
                window_samples += batch.size
                missing += batch.target_missing
                window.add(parts)
                if step % config.log_every == 0 or step == config.max_steps:
                    now = time.perf_counter()
                    rate = window_samples / max(1e-9, now - window_start)
                    window_start, window_samples = now, 0
                    row = {"step": step, "epoch": epoch, "split": "train", **window.mean(),
                           "lr": schedule.get_last_lr()[0], "samples_per_s": rate,
                           "elapsed_s": now - started}
                    window = LogWindow()
                    last_loss = row.get("loss", float("nan"))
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
                if should_stop is not None and should_stop():
                    checkpoint()
                    status = "interrupted"
                    break
            else:
                epoch, batch_in_epoch = epoch + 1, 0
                continue
            break
    finally:
        log.close()
    if status == "finished":
        save_policy(policy, run / "policy", tokenizer,
                    {"variant": config.policy, "step": step, "seed": config.seed,
                     "backbone": config.backbone})
    return TrainResult(run, step, status, last_loss, rate, missing, step - first_step)


def load_train_config(run: str | Path) -> TrainConfig:
    path = Path(run) / "train.json"
    if not path.is_file():
        raise InputError(f"not a training run directory (no {path.name})", str(path))
    try:
        return TrainConfig.from_json(json.loads(path.read_text()))
    except (json.JSONDecodeError, TypeError) as err:
        raise InputError(f"unreadable training config: {err}", str(path)) from None

