"""The LID reproduction as one resumable job: collect, train variants x seeds, evaluate, compare.

Stages, each skipped when its output is already complete (so a killed reproduction, rerun with
the same settings, continues where it stopped)::

    OUT/reproduce.json              the settings (a rerun must match them)
    OUT/data/train, OUT/data/val    expert collections (resumable shard by shard)
    OUT/runs/<variant>/seed<k>/     one training run (``learned.train``) and its eval/ directory
    OUT/oracle/<split>.json         oracle plan lengths, shared by every run's evaluation
    OUT/timings.json                measured wall and CPU seconds of every stage that ran
    RESULTS/                        comparison.md/json, contrasts.json, summary.md and figures

A run is complete when ``RUN/policy/`` exists; an evaluation when ``RUN/eval/<split>/summary.json``
has the requested episodes and seeds (a run trained now is evaluated again). Everything is written
atomically by the stages themselves.

Why one job per (variant, seed) holding its training *and* its four evaluations: a run's
``eval/results.*`` are regenerated from all its splits after each one, so two processes must not
evaluate the same run at once. Jobs are ordered seed-major (every variant's seed 0 first), so a
reproduction cut short still has a complete table with fewer seeds; the report is refreshed after
every finished seed round.

Jobs run in ``workers`` spawned processes of ``threads`` torch threads each: on a small CPU two
one-thread processes do more than one two-thread process, and every result depends only on the
settings, not on the number of workers.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import signal
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from learned.metrics import EVAL_SPLITS, METRIC_LABELS, METRICS, SPLITS, markdown_table
from learned.variants import VARIANTS, get_variant
from symplan.atomic import write_text_atomic
from symplan.errors import InputError

LID_FAMILY = "lid"
# Settings a rerun may change without changing any result (a finished reproduction may move).
RERUN_MAY_CHANGE = {"out", "workers", "threads", "collect_workers", "results"}
# (label, a, b): the contrasts the summary reports as differences a - b with a 95% interval.
CONTRASTS = (
    ("pretraining (LM ft - LM scratch)", "lid", "lid-scratch"),
    ("pretraining without history", "lid-nohist", "lid-scratch-nohist"),
    ("pretrained vs learned encodings", "lid", "lid-learned-all"),
    ("natural vs random strings", "lid", "lid-random-string"),
)
QUICK_BACKBONE = "tiny-gpt2:n_layer=1,n_embd=32,n_head=2"


@dataclass(frozen=True)
class ReproConfig:
    """Everything that determines a reproduction's results (plus how many processes run it).

    The defaults are sized for about an hour on a 2-core CPU (docs/reproduction.md): the LID
    variants read through the first layer of the pretrained MiniLM and get few optimiser steps.
    """

    out: str
    results: str | None = None  # None: OUT/results
    variants: tuple[str, ...] = tuple(VARIANTS)
    seeds: int = 3
    splits: tuple[str, ...] = SPLITS
    train_split: str = "train"  # "train-short" with the -short evaluation splits
    train_episodes: int = 400
    val_episodes: int = 40
    collect_seed: int = 0
    backbone: str = "minilm:layers=1"  # the LID family's backbone
    baseline_backbone: str = "tiny-gpt2"  # the MLP/LSTM baselines only borrow its tokenizer
    lid_steps: int = 80
    mlp_steps: int = 600
    lstm_steps: int = 200
    batch_size: int = 8
    history_window: int = 4  # actions rendered as history (docs default 10: ~30% longer input)
    lid_lr: float | None = 5e-4  # None: the variant's default (1e-4, for long schedules)
    eval_episodes: int = 4  # per split and evaluation seed
    eval_seeds: int = 1
    workers: int = 2
    threads: int = 1
    collect_workers: int = 2

    @classmethod
    def quick(cls, out: str, **changes) -> ReproConfig:
        """A seconds-long run through the same code path (tests, smoke checks)."""
        settings = dict(variants=("lid-scratch", "mlp-n"), seeds=2, splits=("normal", "zero-shot"),
                        train_episodes=6, val_episodes=2, backbone=QUICK_BACKBONE,
                        lid_steps=4, mlp_steps=4, lstm_steps=4, batch_size=8, eval_episodes=2,
                        workers=1, collect_workers=1)
        return cls(out=out, **{**settings, **changes})

    @property
    def results_dir(self) -> Path:
        return Path(self.results) if self.results else Path(self.out) / "results"

    def steps_for(self, variant: str) -> int:
        family = get_variant(variant).family
        return {"lid": self.lid_steps, "mlp": self.mlp_steps, "lstm": self.lstm_steps}[family]

    def to_json(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Job:
    """One (variant, training seed): train, then evaluate each split. Picklable."""

    variant: str
    seed: int
    train: object  # learned.train.TrainConfig
    splits: tuple[str, ...]
    eval_episodes: int
    eval_seeds: int
    oracle_dir: str

    @property
    def key(self) -> str:
        return f"{self.variant}/seed{self.seed}"

    @property
    def run(self) -> Path:
        return Path(self.train.out)


@dataclass
class ReproResult:
    results: Path
    status: str  # "finished" or "interrupted"
    runs_done: int
    runs_total: int
    skipped_variants: dict[str, str] = field(default_factory=dict)
    wall_s: float = 0.0


# (stage, key, done, total): stage is collect, train, evaluate, job or report.
Progress = Callable[[str, str, int, int], None]


# -- settings ----------------------------------------------------------------------------------
def validate_config(config: ReproConfig) -> None:
    for name in config.variants:
        get_variant(name)
    from symplan.world.tasks import load_splits

    if config.train_split not in load_splits():
        raise InputError(f"unknown training split {config.train_split!r}; expected one of "
                         f"{', '.join(load_splits())}", "--train-split")
    unknown = [s for s in config.splits if s not in EVAL_SPLITS]
    if unknown:
        raise InputError(f"unknown split {unknown[0]!r}; expected one of {', '.join(EVAL_SPLITS)}",
                         "--splits")
    positive = ("seeds", "train_episodes", "history_window", "lid_steps", "mlp_steps",
                "lstm_steps", "batch_size", "eval_episodes", "eval_seeds", "workers", "threads",
                "collect_workers")
    for name in positive:
        if getattr(config, name) < 1:
            raise InputError(f"--{name.replace('_', '-')} must be at least 1")
    if config.val_episodes < 0:
        raise InputError("--val-episodes must not be negative")
    if not config.variants or not config.splits:
        raise InputError("nothing to reproduce: no variants or no splits")


def runnable_variants(config: ReproConfig) -> tuple[list[str], dict[str, str]]:
    """Variants this backbone can train, and why the others are skipped.

    A built-in GPT-2 config has no weights, so the variants that fine-tune pretrained weights
    cannot run on it: they are reported as skipped rather than silently trained from scratch.
    """
    from learned.backbones import parse_backbone

    builtin = parse_backbone(config.backbone).builtin
    keep, skipped = [], {}
    for name in config.variants:
        variant = get_variant(name)
        if builtin and variant.uses_backbone and variant.settings.get("init") == "pretrained":
            skipped[name] = (f"backbone {config.backbone!r} is a built-in config without "
                             "pretrained weights")
        else:
            keep.append(name)
    return keep, skipped


def _check_rerun(out: Path, config: ReproConfig) -> None:
    path = out / "reproduce.json"
    current = json.loads(json.dumps(config.to_json()))  # tuples as lists, like the saved file
    if not path.is_file():
        out.mkdir(parents=True, exist_ok=True)
        write_text_atomic(path, json.dumps(current, indent=2) + "\n")
        return
    try:
        saved = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise InputError(f"unreadable reproduction settings: {err}", str(path)) from None
    # A setting added since the directory was made reads as its default there.
    defaults = json.loads(json.dumps(ReproConfig(out=config.out).to_json()))
    differ = sorted(k for k in current if k not in RERUN_MAY_CHANGE
                    and saved.get(k, defaults[k]) != current.get(k))
    if differ:
        raise InputError("this directory holds a reproduction with other settings: "
                         + ", ".join(f"{k}={saved.get(k, defaults[k])!r} (now {current.get(k)!r})"
                                     for k in differ)
                         + "; rerun with the same settings to continue it, or choose another "
                         "--out", str(path))


def make_jobs(config: ReproConfig, variants: Sequence[str]) -> list[Job]:
    """Seed-major: every variant's seed 0, then every variant's seed 1, ..."""
    from learned.features import FeatureConfig
    from learned.train import TrainConfig

    out = Path(config.out)
    features = FeatureConfig(history_window=config.history_window)
    val = str(out / "data" / "val") if config.val_episodes else None
    jobs = []
    for seed in range(config.seeds):
        for name in variants:
            variant = get_variant(name)
            steps = config.steps_for(name)
            backbone = config.backbone if variant.uses_backbone else config.baseline_backbone
            lr = config.lid_lr if variant.family == LID_FAMILY else None
            train = TrainConfig(
                policy=name, data=str(out / "data" / "train"),
                out=str(out / "runs" / name / f"seed{seed}"), backbone=backbone, seed=seed,
                batch_size=config.batch_size, lr=lr, warmup_steps=max(1, steps // 10),
                max_steps=steps, checkpoint_every=max(10, steps // 4),
                log_every=max(1, min(10, steps // 20)), val_data=val,
                val_every=max(1, steps // 4), val_batches=4, workers=0, features=features)
            jobs.append(Job(name, seed, train, config.splits, config.eval_episodes,
                            config.eval_seeds, str(out / "oracle")))
    return jobs


# -- completeness ------------------------------------------------------------------------------
def run_trained(run: Path) -> bool:
    return (run / "policy" / "policy.json").is_file()


def split_evaluated(run: Path, split: str, episodes: int, seeds: int) -> bool:
    """The split's summary exists with these episodes and seeds (``run_job`` re-evaluates every
    split of a run it has just trained, so a summary never outlives its policy)."""
    summary = run / "eval" / split / "summary.json"
    if not (summary.is_file() and run_trained(run)):
        return False
    try:
        data = json.loads(summary.read_text())
    except json.JSONDecodeError:
        return False
    return data.get("episodes") == episodes and data.get("seeds") == seeds


def job_complete(job: Job) -> bool:
    return run_trained(job.run) and all(
        split_evaluated(job.run, s, job.eval_episodes, job.eval_seeds) for s in job.splits)


# -- the job (in a worker process, or in-process with one worker) ------------------------------
def run_job(job: Job, report: Callable[[tuple], None],
            should_stop: Callable[[], bool]) -> dict:
    """Train (or finish training) and evaluate one run; returns its stage timings."""
    from learned.evaluate import evaluate_run
    from learned.train import train

    timings: dict[str, dict] = {}
    trained_now = not run_trained(job.run)
    if trained_now:
        wall, cpu = time.perf_counter(), time.process_time()
        result = train(job.train, resume=(job.run / "train.json").is_file(),
                       progress=lambda step, total, row: report(("train", job.key, step, total)),
                       should_stop=should_stop)
        timings["train"] = {"wall_s": time.perf_counter() - wall,
                            "cpu_s": time.process_time() - cpu, "steps": result.steps_run,
                            "samples_per_s": result.samples_per_s}
        if result.status != "finished":
            return {"status": "interrupted", "timings": timings}
        (job.run / "checkpoint.pt").unlink(missing_ok=True)  # policy/ is the finished run
    for split in job.splits:
        if not trained_now and split_evaluated(job.run, split, job.eval_episodes,
                                               job.eval_seeds):
            continue
        if should_stop():
            return {"status": "interrupted", "timings": timings}
        wall, cpu = time.perf_counter(), time.process_time()
        result = evaluate_run(job.run, split, job.eval_episodes, job.eval_seeds,
                              progress=lambda d, t, s=split: report(("evaluate",
                                                                     f"{job.key}/{s}", d, t)),
                              oracle_cache=Path(job.oracle_dir) / f"{split}.json")
        timings[f"eval/{split}"] = {"wall_s": time.perf_counter() - wall,
                                    "cpu_s": time.process_time() - cpu,
                                    "episodes": len(result.outcomes),
                                    "episodes_per_s": result.episodes_per_s}
    return {"status": "finished", "timings": timings}


def _worker_init(threads: int) -> None:
    # The parent decides when to stop (it sets the shared event); a terminal's Ctrl-C reaches
    # every process of the group and must not kill a worker in the middle of a checkpoint.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from learned.backbones import prepare_runtime

    prepare_runtime(threads)


def _pool_job(job: Job, queue, stop) -> dict:
    return run_job(job, queue.put, stop.is_set)


# -- collection --------------------------------------------------------------------------------
def collect_data(config: ReproConfig, progress: Progress | None, timings: dict) -> None:
    from symplan.data.collection import CollectConfig, collect
    from symplan.data.executors import make_executor
    from symplan.data.shards import MANIFEST, Manifest

    out = Path(config.out) / "data"
    wanted = [("train", config.train_episodes, config.collect_seed)]
    if config.val_episodes:
        # Held-out episodes of the training distribution (another seed): validation curves.
        wanted.append(("val", config.val_episodes, config.collect_seed + 1))
    for name, episodes, seed in wanted:
        target = out / name
        if (target / MANIFEST).is_file() and Manifest.load(target).finished:
            continue
        collect_config = CollectConfig(split=config.train_split, episodes=episodes, seed=seed,
                                       shard_size=max(1, min(100, -(-episodes // 4))))
        executor = make_executor(config.collect_workers)
        wall, cpu = time.perf_counter(), time.process_time()
        try:
            summary = collect(collect_config, target, executor, resume=True,
                              progress=(lambda d, t, n=name: progress("collect", n, d, t))
                              if progress else None)
        finally:
            shutdown = getattr(executor, "shutdown", None) or getattr(executor, "close", None)
            if shutdown is not None:
                shutdown()
        timings[f"collect/{name}"] = {"wall_s": time.perf_counter() - wall,
                                      "cpu_s": time.process_time() - cpu + summary.cpu_seconds,
                                      "episodes": summary.new_episodes,
                                      "steps": summary.new_steps}


# -- the whole reproduction --------------------------------------------------------------------
def reproduce(config: ReproConfig, progress: Progress | None = None,
              should_stop: Callable[[], bool] | None = None,
              command: str | None = None) -> ReproResult:
    """Run (or continue) the reproduction in ``config.out``; write the report to RESULTS.

    ``should_stop`` is polled while jobs run; once it returns True, running trainings write a
    checkpoint and return, no new stage starts, and the result's status is "interrupted".
    ``command`` is the command line recorded in the summary.
    """
    validate_config(config)
    from learned.backbones import parse_backbone

    parse_backbone(config.backbone)  # a bad backbone fails before any work
    out = Path(config.out)
    _check_rerun(out, config)
    stop = should_stop or (lambda: False)
    started = time.perf_counter()
    timings = load_timings(out)
    invocation = {"started": _now(), "command": command, "workers": config.workers,
                  "threads": config.threads, "load_before": _loadavg()}

    variants, skipped = runnable_variants(config)
    jobs = make_jobs(config, variants)
    status = "finished"
    try:
        collect_data(config, progress, timings["stages"])
        save_timings(out, timings)
        todo = [j for j in jobs if not job_complete(j)]
        done_keys = {j.key for j in jobs if j not in todo}
        if progress:
            progress("job", "", len(done_keys), len(jobs))

        def finished(job: Job, outcome: dict) -> None:
            for stage, t in outcome["timings"].items():
                kind, _, split = stage.partition("/")
                key = f"{kind}/{job.key}" + (f"/{split}" if split else "")
                if kind == "train" and key in timings["stages"]:  # a resumed run: add up
                    before = timings["stages"][key]
                    t = {**t, **{k: before.get(k, 0) + t[k] for k in ("wall_s", "cpu_s",
                                                                      "steps")}}
                timings["stages"][key] = t
            save_timings(out, timings)
            if outcome["status"] == "finished":
                done_keys.add(job.key)
                if progress:
                    progress("job", job.key, len(done_keys), len(jobs))
                round_done = all(j.key in done_keys for j in jobs if j.seed == job.seed)
                if round_done and len(done_keys) < len(jobs):  # the last one is reported below
                    _report(config, jobs, done_keys, skipped, timings, progress)

        if todo and not stop():
            if config.workers == 1:
                status = _run_serial(todo, progress, stop, finished)
            else:
                status = _run_pool(config, todo, progress, stop, finished)
        elif todo:
            status = "interrupted"
    finally:
        invocation["wall_s"] = time.perf_counter() - started
        invocation["load_after"] = _loadavg()
        timings["invocations"].append(invocation)
        save_timings(out, timings)
    done = [j for j in jobs if job_complete(j)]
    if done:
        _report(config, jobs, {j.key for j in done}, skipped, timings, progress)
    return ReproResult(config.results_dir, status, len(done), len(jobs), skipped,
                       time.perf_counter() - started)


def _run_serial(todo: list[Job], progress: Progress | None, stop: Callable[[], bool],
                finished: Callable[[Job, dict], None]) -> str:
    def report(event: tuple) -> None:
        if progress:
            progress(*event)

    for job in todo:
        outcome = run_job(job, report, stop)
        finished(job, outcome)
        if outcome["status"] != "finished" or stop():
            return "interrupted"
    return "finished"


def _run_pool(config: ReproConfig, todo: list[Job], progress: Progress | None,
              stop: Callable[[], bool], finished: Callable[[Job, dict], None]) -> str:
    import multiprocessing as mp
    import queue as queue_module
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    # spawn, not fork: the parent has imported torch, whose thread pools do not survive a fork.
    context = mp.get_context("spawn")
    interrupted = False
    with context.Manager() as manager:
        events, stop_event = manager.Queue(), manager.Event()
        with ProcessPoolExecutor(min(config.workers, len(todo)), mp_context=context,
                                 initializer=_worker_init, initargs=(config.threads,)) as pool:
            pending = {pool.submit(_pool_job, job, events, stop_event): job for job in todo}
            try:
                while pending:
                    ready, _ = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
                    _drain(events, progress, queue_module)
                    if stop() and not stop_event.is_set():
                        stop_event.set()  # running jobs checkpoint and return
                        for future in pending:
                            future.cancel()  # queued ones never start
                    for future in ready:
                        job = pending.pop(future)
                        if future.cancelled():
                            interrupted = True
                            continue
                        outcome = future.result()  # a worker's exception surfaces here
                        interrupted |= outcome["status"] != "finished"
                        finished(job, outcome)
                    for future in [f for f in pending if f.cancelled()]:
                        pending.pop(future)
                        interrupted = True
            except BaseException:
                stop_event.set()
                for future in pending:
                    future.cancel()
                raise
            finally:
                _drain(events, progress, queue_module)
        interrupted |= stop_event.is_set()
    return "interrupted" if interrupted else "finished"


def _drain(events, progress: Progress | None, queue_module) -> None:
    while True:
        try:
            event = events.get_nowait()
        except (queue_module.Empty, OSError, EOFError):
            return
        if progress:
            progress(*event)


# -- timings -----------------------------------------------------------------------------------
def load_timings(out: Path) -> dict:
    path = out / "timings.json"
    if path.is_file():
        try:
            data = json.loads(path.read_text())
            if isinstance(data.get("stages"), dict) and isinstance(data.get("invocations"), list):
                return data
        except json.JSONDecodeError:
            pass  # a timing log is not worth failing a reproduction for; start a new one
    return {"machine": machine_description(), "stages": {}, "invocations": []}


def save_timings(out: Path, timings: dict) -> None:
    write_text_atomic(out / "timings.json", json.dumps(timings, indent=1, sort_keys=True) + "\n")


def machine_description() -> dict:
    cpu = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        import torch

        torch_version = torch.__version__
    except ImportError:
        torch_version = "not installed"
    return {"cpu": cpu, "cores": os.cpu_count(), "platform": platform.platform(),
            "python": platform.python_version(), "torch": torch_version}


def _loadavg() -> list[float] | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def _now() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")


def stage_totals(timings: dict) -> dict[str, dict[str, float]]:
    """Wall and CPU seconds summed per stage kind (collect, train per family, eval per split)."""
    totals: dict[str, dict[str, float]] = {}
    for key, t in timings["stages"].items():
        parts = key.split("/")
        if parts[0] == "train":
            kind = f"train {get_variant(parts[1]).family}" if parts[1] in VARIANTS else "train"
        elif parts[0] == "eval":
            kind = f"evaluate {parts[-1]}"
        else:
            kind = parts[0]
        row = totals.setdefault(kind, {"wall_s": 0.0, "cpu_s": 0.0, "count": 0})
        row["wall_s"] += t.get("wall_s", 0.0)
        row["cpu_s"] += t.get("cpu_s", 0.0)
        row["count"] += 1
    return totals


# -- the report --------------------------------------------------------------------------------
def difference_interval(a: Sequence[float], b: Sequence[float], rng: np.random.Generator,
                        resamples: int = 10_000) -> tuple[float, float, float]:
    """Mean(a) - mean(b) and a 95% percentile bootstrap interval (seeds resampled per arm)."""
    x, y = np.asarray(a, float), np.asarray(b, float)
    diffs = (x[rng.integers(0, x.size, (resamples, x.size))].mean(1)
             - y[rng.integers(0, y.size, (resamples, y.size))].mean(1))
    low, high = np.quantile(diffs, [0.025, 0.975])
    return float(x.mean() - y.mean()), float(low), float(high)


def contrasts(table: dict, bootstrap_seed: int = 0) -> list[dict]:
    """The CONTRASTS present in ``table``, per split and metric, as differences of means."""
    rows = []
    for k, (label, a, b) in enumerate(CONTRASTS):
        if a not in table or b not in table:
            continue
        for split in EVAL_SPLITS:
            if split not in table[a] or split not in table[b]:
                continue
            for m, metric in enumerate(METRICS):
                rng = np.random.default_rng([bootstrap_seed, k, EVAL_SPLITS.index(split), m])
                diff, low, high = difference_interval(table[a][split][metric].per_seed,
                                                      table[b][split][metric].per_seed, rng)
                rows.append({"contrast": label, "a": a, "b": b, "split": split,
                             "metric": metric, "difference": diff, "ci95": [low, high]})
    return rows


VALIDATION_FIELDS = ("loss", "verb_acc", "object_acc")


def validation_summary(runs: dict[str, list[Path]], bootstrap_seed: int = 0) -> dict:
    """Each variant's last validation row (loss, verb and object accuracy), over its seeds.

    At a small budget success rates sit near zero for every policy, and the held-out loss is
    where a difference in how fast the policies learn shows first.
    """
    from learned.metrics import bootstrap_interval
    from learned.plots import read_log

    out: dict[str, dict] = {}
    for k, (variant, dirs) in enumerate(runs.items()):
        rows = []
        for run in dirs:
            log = run / "log.csv"
            val = [r for r in read_log(log) if r["split"] == "val"] if log.is_file() else []
            if val:
                rows.append(val[-1])
        if not rows:
            continue
        out[variant] = {"step": int(rows[0]["step"])}
        for m, name in enumerate(VALIDATION_FIELDS):
            values = [float(r[name]) for r in rows if r[name] not in ("", "nan")]
            if values:
                rng = np.random.default_rng([bootstrap_seed, k, m])
                low, high = bootstrap_interval(values, rng)
                out[variant][name] = {"mean": float(np.mean(values)), "ci95": [low, high],
                                      "per_seed": values}
    return out


def verdict(low: float, high: float) -> str:
    if low > 0:
        return "helps"
    if high < 0:
        return "hurts"
    return "no detectable difference"


def _report(config: ReproConfig, jobs: Sequence[Job], done_keys: set[str],
            skipped: dict[str, str], timings: dict, progress: Progress | None) -> None:
    """Comparison table, contrasts, figures and summary.md over the complete runs."""
    from learned.plots import learning_curves, split_bars
    from learned.report import compare_runs

    runs: dict[str, list[Path]] = {}
    for job in jobs:
        if job.key in done_keys:
            runs.setdefault(job.variant, []).append(job.run)
    if not runs:
        return
    results = config.results_dir
    table = compare_runs(runs, results)
    # compare_runs draws one curve per run; with a dozen variants x seeds (and step counts that
    # differ by family) its legend buries the figure, so the learning curves shown are each
    # variant's first seed, one figure per group; learning_curves.png is the LM ft/scratch one.
    groups = {"lm": ("lid", "lid-scratch", "lid-nohist", "lid-scratch-nohist"),
              "encodings": ("lid", "lid-random-string", "lid-learned-goal",
                            "lid-learned-history", "lid-learned-obs", "lid-learned-all"),
              "baselines": ("lid", "lid-scratch", "mlp-n", "mlp-1", "lstm")}
    figures = ["splits.png"]
    for group, members in groups.items():
        subset = {v: table[v] for v in members if v in table}
        if len(subset) >= 2:
            split_bars(subset, results / f"splits_{group}.png")
            figures.append(f"splits_{group}.png")
    first_logs = {v: dirs[0] / "log.csv" for v, dirs in runs.items()
                  if (dirs[0] / "log.csv").is_file()}
    lm_logs = {v: first_logs[v] for v in groups["lm"] if v in first_logs}
    learning_curves(lm_logs if len(lm_logs) >= 2 else first_logs, results / "learning_curves.png")
    figures.append("learning_curves.png")
    for group in ("encodings", "baselines"):
        logs = {v: first_logs[v] for v in groups[group] if v in first_logs}
        if len(logs) >= 2:
            learning_curves(logs, results / f"learning_curves_{group}.png")
            figures.append(f"learning_curves_{group}.png")
    rows = contrasts(table)
    validation = validation_summary(runs)
    write_text_atomic(results / "contrasts.json", json.dumps(rows, indent=2) + "\n")
    write_text_atomic(results / "validation.json", json.dumps(validation, indent=2) + "\n")
    write_text_atomic(results / "summary.md",
                      summary_markdown(config, table, rows, runs, len(jobs), skipped, timings,
                                       figures, validation))
    if progress:
        progress("report", str(results), len(done_keys), len(jobs))


def _pct(x: float) -> str:
    return f"{100 * x:+.1f}"


def summary_markdown(config: ReproConfig, table: dict, rows: list[dict],
                     runs: dict[str, list[Path]], total_runs: int, skipped: dict[str, str],
                     timings: dict, figures: Sequence[str], validation: dict | None = None
                     ) -> str:
    done = sum(len(v) for v in runs.values())
    machine = timings.get("machine", {})
    lines = ["# LID reproduction: results", ""]
    invocations = [i for i in timings["invocations"] if i.get("command")]
    if invocations:
        lines += ["Invocations (a rerun continues or only re-reports):", "", "```"]
        lines += [f"# {i['started']}, {i.get('wall_s', 0):.0f} s, load {i.get('load_before')}\n"
                  f"{i['command']}" for i in invocations] + ["```", ""]
    lines += [f"Runs complete: {done} of {total_runs} (variants x training seeds); report "
              f"written {_now()}.", ""]
    if skipped:
        lines += ["Skipped variants:", ""] + [f"- `{v}`: {why}" for v, why in skipped.items()]
        lines += [""]
    lines += ["## Settings", "", "| setting | value |", "| --- | --- |"]
    for key, value in config.to_json().items():
        if key not in ("out", "results"):
            shown = ", ".join(map(str, value)) if isinstance(value, tuple | list) else value
            lines.append(f"| {key} | `{shown}` |")
    lines += ["", f"Machine: {machine.get('cpu', '?')}, {machine.get('cores', '?')} cores, "
              f"torch {machine.get('torch', '?')}, Python {machine.get('python', '?')}.", ""]
    lines += ["## Wall time", "", "| stage | count | wall s | CPU s |",
              "| --- | ---: | ---: | ---: |"]
    for kind, t in sorted(stage_totals(timings).items()):
        lines.append(f"| {kind} | {t['count']} | {t['wall_s']:.0f} | {t['cpu_s']:.0f} |")
    total = sum(i.get("wall_s", 0.0) for i in timings["invocations"])
    lines += ["", f"Total wall time over {len(timings['invocations'])} invocation(s): "
              f"{total:.0f} s ({total / 60:.1f} min). Stages run in parallel workers, so their "
              "wall times add up to more than the total; CPU s is the worker's own process time.",
              ""]
    lines += ["## Table", "", "Mean over training seeds and 95% bootstrap interval over them; "
              "each run's value pools its evaluation episodes.", "",
              markdown_table(table), ""]
    if rows:
        lines += ["## Contrasts", "", "Difference of means (percentage points) with a 95% "
                  "bootstrap interval, training seeds resampled in each arm.", "",
                  "| contrast | split | " + " | ".join(METRIC_LABELS[m] for m in METRICS) + " |",
                  "| --- | --- |" + " --- |" * len(METRICS)]
        by_key: dict[tuple[str, str], dict[str, dict]] = {}
        for r in rows:
            by_key.setdefault((r["contrast"], r["split"]), {})[r["metric"]] = r
        for (label, split), cells in by_key.items():
            lines.append(f"| {label} | {split} | " + " | ".join(
                f"{_pct(c['difference'])} [{_pct(c['ci95'][0])}, {_pct(c['ci95'][1])}]"
                for c in (cells[m] for m in METRICS)) + " |")
        lines += [""]
        first = CONTRASTS[0][0]
        zero_shot = [r for r in rows if r["contrast"] == first and "zero-shot" in r["split"]
                     and r["metric"] == "success_rate"]
        if zero_shot:
            lines += ["Does pretraining help on the zero-shot splits (success rate, LM ft - LM "
                      "scratch)? " + "; ".join(
                          f"{r['split']}: {verdict(*r['ci95'])} ({_pct(r['difference'])} points, "
                          f"95% interval [{_pct(r['ci95'][0])}, {_pct(r['ci95'][1])}])"
                          for r in zero_shot) + ".", ""]
    if validation:
        lines += ["## Held-out loss", "", "Each variant's last validation row (held-out expert "
                  "steps, teacher forcing): mean over training seeds [95% bootstrap interval].",
                  "", "| policy | step | loss | verb accuracy % | first-object accuracy % |",
                  "| --- | ---: | --- | --- | --- |"]
        for variant, v in validation.items():
            cells = []
            for name in VALIDATION_FIELDS:
                c = v.get(name)
                scale, fmt = (1, ".3f") if name == "loss" else (100, ".1f")
                cells.append(f"{scale * c['mean']:{fmt}} [{scale * c['ci95'][0]:{fmt}}, "
                             f"{scale * c['ci95'][1]:{fmt}}]" if c else "n/a")
            lines.append(f"| {variant} | {v['step']} | " + " | ".join(cells) + " |")
        lines += [""]
    lines += ["## Figures", ""] + [f"![{name}]({name})" for name in figures] + [""]
    return "\n".join(lines)


def replace(config: ReproConfig, **changes) -> ReproConfig:
    """``dataclasses.replace`` that ignores None values (unset command-line options)."""
    return dataclasses.replace(config, **{k: v for k, v in changes.items() if v is not None})
