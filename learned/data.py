"""Streaming behaviour-cloning batches from collect-expert Parquet shards.

Never loads a dataset whole: the Parquet footers give every row group's size, and an epoch is
planned from those alone. Row groups are shuffled (seed, epoch), grouped into windows of about
``window_rows`` rows, and each window's rows are shuffled (seed, epoch, window) and cut into
batches. Only the window being read is in memory.

The resulting global batch order is a function of (data, seed, epoch, batch size, window size)
alone. That makes two things exact rather than approximate:

- resume: starting an epoch at batch ``b`` yields exactly the batches an uninterrupted run would
  have seen from ``b`` on, without reading the ones before;
- worker sharding: with K DataLoader workers, worker k builds batches ``b0+k, b0+k+K, ...``; the
  DataLoader's round-robin over workers then reproduces the single-process order, so results do not
  depend on the number of workers;
- data parallelism: with ``part=(rank, parts)`` every training process walks the same batches and
  keeps a contiguous share of each, cut where the estimated work balances (``share_bounds``), so
  the processes together see exactly the batch one process would.

The column layout read here is the one ``docs/dataset.md`` documents; ``row_to_step`` is the one
place that knows it.
"""

from __future__ import annotations

import contextlib
import gc
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import torch
from torch.utils.data import IterableDataset, get_worker_info

from learned.features import (
    Batch,
    FeatureConfig,
    Featurizer,
    StepInput,
    Vocab,
    collate,
    step_from_view,
)
from learned.templates import class_of, parse_action, parse_goal
from symplan.errors import InputError

STEP_COLUMNS = ("goal", "history", "obs_nodes", "obs_edges", "agent_position", "action_verb",
                "action_objects", "valid")
REQUIRED = ("goal", "obs_nodes", "action_verb", "action_objects")
EPISODE_COLUMNS = ("episode_id", "step")  # read only when batching by episode


# -- reading one row ---------------------------------------------------------------------------
def row_to_step(row: dict, history_window: int | None = None,
                features: FeatureConfig | None = None) -> StepInput:
    """One ``steps`` row (as ``Table.to_pylist`` gives it) -> the policy's view of that step.

    Only the actions the step can read are parsed: those ``features`` keeps in view, else the
    last ``history_window`` (all when both are None). A step the simulator refused (``valid``
    false) keeps its place in the stream but carries no label: imitating the expert's rare
    mistakes would teach nothing.
    """
    valid = row.get("valid", True) is not False
    history = row.get("history") or ()
    offset = 0
    if features is not None:
        offset = features.history_start(len(history))
        history = history[offset:]
    elif history_window is not None:
        history = history[-history_window:] if history_window > 0 else ()
    return step_from_view(
        row["goal"], row["obs_nodes"], row.get("obs_edges") or (),
        (parse_action(a) for a in history),
        agent_position=row.get("agent_position"),
        action_verb=row["action_verb"] if valid else None,
        action_objects=row.get("action_objects") or () if valid else (),
        history_offset=offset)


# -- the shards --------------------------------------------------------------------------------
def step_files(root: str | Path) -> list[Path]:
    """``ROOT/steps/*.parquet`` (a collect-expert output) or ``ROOT/*.parquet``, sorted."""
    root = Path(root)
    if not root.exists():
        raise InputError(f"no dataset directory {root}", str(root))
    steps = root / "steps"
    files = sorted((steps if steps.is_dir() else root).glob("*.parquet"))
    files = [f for f in files if not f.name.startswith(".")]  # writers' temporary files
    if not files:
        raise InputError(f"no Parquet shards under {steps if steps.is_dir() else root}",
                         str(root))
    return files


@dataclass(frozen=True)
class RowGroup:
    file: int
    index: int
    rows: int


def row_groups(files: Sequence[Path]) -> list[RowGroup]:
    groups = []
    for i, f in enumerate(files):
        try:
            meta = pq.ParquetFile(f).metadata
        except (pa.ArrowInvalid, OSError) as err:
            raise InputError(f"not a readable Parquet file: {err}", str(f)) from None
        groups += [RowGroup(i, g, meta.row_group(g).num_rows) for g in range(meta.num_row_groups)
                   if meta.row_group(g).num_rows > 0]
    return groups


def scan_vocab(root: str | Path) -> tuple[Vocab, set[str], int]:
    """Verbs with their arity, node states and classes, and the row count, column by column.

    Reads only the ``action`` and ``nodes`` columns, one row group at a time.
    """
    verbs: dict[str, int] = {}
    states: set[str] = set()
    classes: set[str] = set()
    rows = 0
    for f in step_files(root):
        pf = pq.ParquetFile(f)
        for g in range(pf.metadata.num_row_groups):
            _check_columns(pf, f)
            table = pf.read_row_group(g, columns=["goal", "action_verb", "action_objects",
                                                  "obs_nodes"])
            rows += table.num_rows
            arity = pc.list_value_length(table.column("action_objects"))
            for verb, n in zip(table.column("action_verb").to_pylist(), arity.to_pylist(),
                               strict=True):
                verbs[verb.lower()] = max(verbs.get(verb.lower(), 0), n or 0)
            nodes = pc.list_flatten(table.column("obs_nodes"))
            nodes = nodes.filter(pc.not_equal(pc.struct_field(nodes, "category"), "agent"))
            classes.update(pc.unique(pc.struct_field(nodes, "class_name")).to_pylist())
            node_states = pc.list_flatten(pc.struct_field(nodes, "states"))
            states.update(s.lower() for s in pc.unique(node_states).to_pylist() if s)
            for goal in pc.unique(table.column("goal")).to_pylist():
                for pred in parse_goal(goal, str(f)):
                    classes.update(pred.args)
    classes = {class_of(c) for c in classes if c}
    if not verbs:
        raise InputError(f"dataset {root} has no steps", str(root))
    return Vocab.from_counts(verbs, states), classes, rows


def _check_columns(pf: pq.ParquetFile, path: Path) -> set[str]:
    names = set(pf.schema_arrow.names)
    missing = [c for c in REQUIRED if c not in names]
    if missing:
        raise InputError(f"steps shard lacks columns {missing} (the layout is in "
                         "docs/dataset.md)", str(path))
    return names


# -- the stream --------------------------------------------------------------------------------
@dataclass(frozen=True)
class Window:
    groups: tuple[RowGroup, ...]
    rows: int
    first_batch: int  # global index of this window's first batch in the epoch
    batches: int


class ParquetSteps(IterableDataset):
    """Batches of encoded steps, streamed in the deterministic order described above."""

    def __init__(self, root: str | Path, featurizer: Featurizer, batch_size: int, seed: int,
                 window_rows: int = 16384, bucket_batches: int = 16,
                 extra_columns: Sequence[str] = (), episode_chunk: int = 0,
                 part: tuple[int, int] = (0, 1)) -> None:
        super().__init__()
        if batch_size < 1:
            raise ValueError("batch_size must be positive")
        if not 0 <= part[0] < part[1]:
            raise ValueError(f"part must be (rank, parts) with 0 <= rank < parts, got {part}")
        self.files = step_files(root)
        self.groups = row_groups(self.files)
        if not self.groups:
            raise InputError(f"dataset {root} has no rows", str(root))
        self.featurizer = featurizer
        self.batch_size = batch_size
        self.seed = seed
        self.window_rows = window_rows
        self.bucket_batches = bucket_batches
        self.epoch = 0
        self.start_batch = 0
        self.rows = sum(g.rows for g in self.groups)
        self.episode_chunk = episode_chunk
        self.part = part
        extra = (*extra_columns, *(EPISODE_COLUMNS if episode_chunk > 0 else ()))
        self.columns = (*STEP_COLUMNS, *extra)

    def set_position(self, epoch: int, start_batch: int = 0) -> None:
        """Where the next iteration starts (each DataLoader iteration copies this)."""
        self.epoch = epoch
        self.start_batch = start_batch

    def plan(self, epoch: int) -> list[Window]:
        rng = np.random.default_rng([self.seed, epoch])
        order = rng.permutation(len(self.groups))
        windows: list[Window] = []
        current: list[RowGroup] = []
        first = 0

        def close() -> None:
            nonlocal first, current
            rows = sum(g.rows for g in current)
            batches = math.ceil(rows / self.batch_size)
            windows.append(Window(tuple(current), rows, first, batches))
            first += batches
            current = []

        for i in order:
            current.append(self.groups[int(i)])
            if sum(g.rows for g in current) >= self.window_rows:
                close()
        if current:
            close()
        return windows

    def batches_in_epoch(self, epoch: int) -> int:
        windows = self.plan(epoch)
        return windows[-1].first_batch + windows[-1].batches

    def _read_window(self, window: Window) -> pa.Table:
        tables = []
        for g in window.groups:
            pf = pq.ParquetFile(self.files[g.file])
            names = _check_columns(pf, self.files[g.file])
            tables.append(pf.read_row_group(g.index, columns=[c for c in self.columns
                                                               if c in names]))
        return pa.concat_tables(tables, promote_options="default")

    def iter_rows(self, epoch: int, start_batch: int = 0, worker: int = 0,
                  workers: int = 1) -> Iterator[list[dict]]:
        """The raw rows of batches ``start_batch + worker + k * workers`` of ``epoch`` (with
        ``part``, this process's share of each: possibly empty)."""
        rank, parts = self.part
        for w_index, window in enumerate(self.plan(epoch)):
            end = window.first_batch + window.batches
            mine = [b for b in range(max(start_batch, window.first_batch), end)
                    if (b - start_batch) % workers == worker]
            if not mine:
                continue
            table = self._read_window(window)
            batches = self._window_batches(table, np.random.default_rng([self.seed, epoch,
                                                                         w_index]))
            if parts > 1:
                run, prefix, nodes = self._share_keys(table)
            for b in mine:
                rows = batches[b - window.first_batch]
                if parts > 1:
                    bounds = share_bounds(run[rows], prefix[rows], nodes[rows], parts)
                    rows = rows[bounds[rank]:bounds[rank + 1]]
                yield _pylist_rows(table.take(pa.array(rows, type=pa.int64())))

    def _share_keys(self, table: pa.Table) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per row of a window: its run (rows sharing a prefix: an episode's chunk, else the
        row alone), and the work estimates of its goal and history and of its nodes."""
        if self.episode_chunk > 0 and all(c in table.column_names for c in EPISODE_COLUMNS):
            episode = pc.dictionary_encode(table.column("episode_id")).combine_chunks()
            episode = episode.indices.to_numpy(zero_copy_only=False).astype(np.int64)
            step = table.column("step").to_numpy(zero_copy_only=False).astype(np.int64)
            run = episode * (int(step.max(initial=0)) // self.episode_chunk + 1) \
                + step // self.episode_chunk
        else:
            run = np.arange(table.num_rows, dtype=np.int64)
        nodes = pc.list_value_length(table.column("obs_nodes")).to_numpy(zero_copy_only=False)
        nodes = nodes.astype(np.int64)
        return run, self._length_estimate(table) - nodes, nodes

    def _window_batches(self, table: pa.Table, rng: np.random.Generator) -> list[np.ndarray]:
        """The window's rows shuffled and cut into batches, similar lengths batched together.

        Each segment is padded to the longest in its batch, so mixing a two-predicate goal with
        a ten-predicate one wastes most of the compute on padding. Within buckets of
        ``bucket_batches`` batches the shuffled rows are sorted by a length estimate read from
        the columns (goal predicates, history actions, nodes) and the batches' order is then
        shuffled again: the batch count and the determinism are unchanged.

        With ``episode_chunk`` > 0 the shuffled unit is a run of that many consecutive steps of
        one episode (steps ``k*C .. k*C+C-1``) rather than a step, so a batch holds a few such
        runs whose goal and history a causal LM computes once (``learned/packing.py``).
        """
        if self.episode_chunk > 0:
            return self._chunk_batches(table, rng)
        perm = rng.permutation(table.num_rows)
        size = self.batch_size
        if self.bucket_batches > 1:
            length = self._length_estimate(table)[perm]
            chunk = size * self.bucket_batches
            perm = np.concatenate([p[np.argsort(length[i:i + chunk], kind="stable")]
                                   for i, p in ((i, perm[i:i + chunk])
                                                for i in range(0, len(perm), chunk))])
        batches = [perm[i:i + size] for i in range(0, len(perm), size)]
        order = rng.permutation(len(batches))
        return [batches[i] for i in order]

    def _chunk_batches(self, table: pa.Table, rng: np.random.Generator) -> list[np.ndarray]:
        missing = [c for c in EPISODE_COLUMNS if c not in table.column_names]
        if missing:
            raise InputError(f"batching by episode needs the columns {missing} (docs/dataset.md)")
        episode = pc.dictionary_encode(table.column("episode_id")).combine_chunks()
        episode = episode.indices.to_numpy(zero_copy_only=False).astype(np.int64)
        step = table.column("step").to_numpy(zero_copy_only=False).astype(np.int64)
        chunk = step // self.episode_chunk
        order = np.lexsort((step, chunk, episode))  # rows by (episode, chunk, step)
        keys = np.stack([episode[order], chunk[order]], 1)
        cut = np.flatnonzero(np.any(keys[1:] != keys[:-1], axis=1)) + 1
        runs = np.split(order, cut)
        if self.bucket_batches > 1:  # similar lengths together, as for steps
            length = self._length_estimate(table)
            per_run = np.array([length[r].mean() for r in runs])
            shuffled = rng.permutation(len(runs))
            bucket = max(1, self.batch_size * self.bucket_batches // self.episode_chunk)
            shuffled = np.concatenate([p[np.argsort(per_run[p], kind="stable")]
                                       for p in (shuffled[i:i + bucket]
                                                 for i in range(0, len(shuffled), bucket))])
        else:
            shuffled = rng.permutation(len(runs))
        flat = np.concatenate([runs[i] for i in shuffled])
        size = self.batch_size
        batches = [flat[i:i + size] for i in range(0, len(flat), size)]
        batch_order = rng.permutation(len(batches))
        return [batches[i] for i in batch_order]

    def _length_estimate(self, table: pa.Table) -> np.ndarray:
        features = self.featurizer.config
        goal = pc.add(pc.count_substring(table.column("goal"), ";"), 1).to_numpy(
            zero_copy_only=False)
        nodes = pc.list_value_length(table.column("obs_nodes")).to_numpy(zero_copy_only=False)
        estimate = goal.astype(np.int64) * 7 + nodes
        if features.use_history and "history" in table.column_names:
            history = pc.list_value_length(table.column("history")).to_numpy(
                zero_copy_only=False)
            estimate += np.minimum(history, max(0, features.history_window)) * 6
        return estimate

    def iter_batches(self, epoch: int, start_batch: int = 0, worker: int = 0,
                     workers: int = 1) -> Iterator[Batch | None]:
        """Those batches encoded and padded; None for an empty share (``part``: a batch too
        small to give every process work), which keeps every process on the same batch count."""
        vocab = self.featurizer.vocab
        features = self.featurizer.config
        pack = self.episode_chunk > 0
        for rows in self.iter_rows(epoch, start_batch, worker, workers):
            if not rows:
                yield None
                continue
            encoded = self.featurizer.encode_all([row_to_step(r, features=features) for r in rows])
            yield collate(encoded, len(vocab.states), vocab.max_arity, pack=pack)

    def __iter__(self) -> Iterator[Batch]:
        info = get_worker_info()
        worker, workers = (info.id, info.num_workers) if info is not None else (0, 1)
        if info is not None:
            torch.set_num_threads(1)  # the trainer's process owns the cores' math libraries
        return self.iter_batches(self.epoch, self.start_batch, worker, workers)


@contextlib.contextmanager
def collector_paused() -> Iterator[None]:
    """Python's cycle collector off for a block that builds many short-lived objects.

    Thousands of small dicts and lists alive at once (a batch's observation rows, an
    evaluation step's observations) trigger collections that traverse every object of the
    process (the model, the tokenizer, ...): converting a batch's rows spent two thirds of its
    time there. Such objects hold no cycles (reference counting frees them), and the collector
    runs again after the block, as it was."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def _pylist_rows(table: pa.Table) -> list[dict]:
    """``table.to_pylist()``, without the cycle collector's traversals."""
    with collector_paused():
        return table.to_pylist()


def share_bounds(run: np.ndarray, prefix: np.ndarray, nodes: np.ndarray, parts: int
                 ) -> list[int]:
    """Where to cut a batch's rows into ``parts`` contiguous shares of about equal work.

    A share's work is its rows' nodes plus, per run (consecutive rows of one ``run``, which a
    causal LM computes one prefix for), the longest prefix among its rows there. A cut inside a
    run makes both sides compute that run's prefix, so it is chosen only where it balances the
    shares better than every cut between runs. ``[0, c_1, ..., len(rows)]``; a share may be
    empty.
    """
    run, prefix, nodes = run.tolist(), prefix.tolist(), nodes.tolist()
    n = len(run)

    def sweep(rows: range) -> list[int]:
        """The work of the first k of ``rows``, for every k (a batch is a few dozen rows)."""
        works, total, current, top = [0], 0, None, 0
        for i in rows:
            if run[i] != current:
                current, top = run[i], prefix[i]
                total += prefix[i]
            elif prefix[i] > top:
                total, top = total + prefix[i] - top, prefix[i]
            total += nodes[i]
            works.append(total)
        return works

    bounds = [0]
    for r in range(1, parts):
        a, later = bounds[-1], parts - r  # shares still to cut after this one
        this = sweep(range(a, n))  # this[k]: rows a .. a+k-1
        rest = sweep(range(n - 1, a - 1, -1))  # rest[k]: the last k rows
        # The worse of this share's work and the mean of the shares after it.
        cost = [max(this[k], rest[n - a - k] / later) for k in range(n - a + 1)]
        bounds.append(a + cost.index(min(cost)))
    bounds.append(n)
    return bounds
