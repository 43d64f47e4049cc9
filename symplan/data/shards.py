"""Sharded Parquet on disk: atomic shard files, the manifest, and readers.

A collection survives being killed at any instant because nothing is ever visible half-written:
each shard file is written to a temporary name in the same directory and ``os.replace``-d into
place, and the manifest, which alone says which shards are complete, is replaced the same way
after both files of a shard are in place. A file whose shard the manifest does not list is
leftover from a killed run and is simply written again on ``--resume``.
"""

from __future__ import annotations

import io
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from symplan.atomic import write_bytes_atomic
from symplan.data.records import EPISODE_SCHEMA, SCHEMA_VERSION, STEP_SCHEMA
from symplan.errors import InputError

MANIFEST = "manifest.json"
EPISODES_DIR = "episodes"
STEPS_DIR = "steps"
COMPRESSION = "zstd"
# Settings that must match for --resume to continue a collection.
SETTINGS = ("domain", "split", "episodes", "seed", "shard_size", "max_steps", "planner",
            "units_per_plan", "world_model", "ground", "render")


def shard_name(shard: int) -> str:
    return f"part-{shard:05d}.parquet"


def parquet_bytes(table: pa.Table) -> bytes:
    """A table as Parquet file contents (built in a worker, written by the driver)."""
    sink = io.BytesIO()
    pq.write_table(table, sink, compression=COMPRESSION)
    return sink.getvalue()


@dataclass
class Manifest:
    """``manifest.json``: the settings of a collection and its completed shards."""

    domain: str
    split: str
    episodes: int
    seed: int
    shard_size: int
    max_steps: int
    planner: str
    units_per_plan: int | None
    world_model: str
    symplan_version: str = ""
    ground: bool = False  # grounded in the geometry (collect-expert --ground)
    render: str = ""  # "WxH" of the egocentric frames (--render), "" for none
    completed: list[int] = field(default_factory=list)
    # Per completed shard: [episodes, successes, steps], for the summary of a resumed run.
    totals: dict[str, list[int]] = field(default_factory=dict)
    schema: str = SCHEMA_VERSION

    @property
    def num_shards(self) -> int:
        return -(-self.episodes // self.shard_size)

    @property
    def finished(self) -> bool:
        return len(self.completed) == self.num_shards

    def shard_range(self, shard: int) -> range:
        start = shard * self.shard_size
        return range(start, min(start + self.shard_size, self.episodes))

    def settings(self) -> dict:
        return {k: getattr(self, k) for k in SETTINGS}

    def to_json(self) -> str:
        data = asdict(self)
        data["completed"] = sorted(self.completed)
        data["num_shards"] = self.num_shards
        data["finished"] = self.finished
        return json.dumps(data, indent=1, sort_keys=True) + "\n"

    def save(self, out: Path) -> None:
        write_bytes_atomic(Path(out) / MANIFEST, self.to_json().encode())

    @classmethod
    def load(cls, out: Path) -> Manifest:
        path = Path(out) / MANIFEST
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise InputError("no manifest.json: not a symplan collection", file=str(path)) \
                from None
        except json.JSONDecodeError as err:
            raise InputError(f"invalid JSON: {err.msg}", file=str(path), line=err.lineno,
                             column=err.colno) from None
        if not isinstance(data, dict) or data.get("schema") != SCHEMA_VERSION:
            raise InputError(f"expected \"schema\": \"{SCHEMA_VERSION}\"", file=str(path))
        data.pop("num_shards", None)
        data.pop("finished", None)
        try:
            return cls(**data)
        except TypeError as err:
            raise InputError(f"unexpected manifest fields: {err}", file=str(path)) from None


def write_shard(out: Path, shard: int, episodes: bytes, steps: bytes) -> None:
    """Both files of a shard, each atomically (steps first: episodes name the complete ones)."""
    write_bytes_atomic(Path(out) / STEPS_DIR / shard_name(shard), steps)
    write_bytes_atomic(Path(out) / EPISODES_DIR / shard_name(shard), episodes)


def remove_leftovers(out: Path, manifest: Manifest) -> list[Path]:
    """Delete temporary files and shard files the manifest does not list (a killed run's)."""
    done = {shard_name(s) for s in manifest.completed}
    removed = []
    for sub in (EPISODES_DIR, STEPS_DIR):
        folder = Path(out) / sub
        if not folder.is_dir():
            continue
        for path in folder.iterdir():
            if path.name.endswith(".tmp") or (path.suffix == ".parquet" and path.name not in done):
                path.unlink()
                removed.append(path)
    return removed


def read_episodes(out: str | Path) -> pa.Table:
    """The episodes of every completed shard, in episode order."""
    return _read(Path(out), EPISODES_DIR, EPISODE_SCHEMA)


def read_steps(out: str | Path, columns: list[str] | None = None) -> pa.Table:
    """The steps of every completed shard, in (episode, step) order."""
    return _read(Path(out), STEPS_DIR, STEP_SCHEMA, columns)


def _read(out: Path, sub: str, schema: pa.Schema, columns: list[str] | None = None) -> pa.Table:
    manifest = Manifest.load(out)
    tables = []
    for shard in sorted(manifest.completed):
        path = out / sub / shard_name(shard)
        try:
            tables.append(pq.read_table(path, columns=columns))
        except (OSError, pa.ArrowInvalid) as err:
            raise InputError(f"cannot read shard: {err}", file=str(path)) from None
    if not tables:
        wanted = schema if columns is None else pa.schema([schema.field(c) for c in columns])
        return wanted.empty_table()
    return pa.concat_tables(tables)
