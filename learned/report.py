"""A comparison across policies and training seeds, from evaluated run directories.

The reproduction is a loop of ``train`` and ``evaluate_run`` calls; this module turns the run
directories it leaves into the table and figures. For each policy, each run (one training seed)
contributes one value per split and metric, computed over all its evaluation episodes; the table
shows the mean over training seeds with a 95% bootstrap interval over them, so the interval
reflects what retraining with another seed would change.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping, Sequence
from pathlib import Path

from learned.metrics import (
    EVAL_SPLITS,
    MetricSummary,
    load_outcomes,
    markdown_table,
    summarise,
    summary_to_json,
)
from learned.plots import learning_curves, split_bars
from symplan.atomic import write_text_atomic
from symplan.errors import InputError


def _eval_dir(run: Path) -> Path:
    eval_dir = run / "eval"
    if not eval_dir.is_dir():
        raise InputError(f"run {run} has not been evaluated (no {eval_dir})", str(run))
    return eval_dir


def compare_runs(runs: Mapping[str, Sequence[str | Path]], out: str | Path,
                 bootstrap_seed: int = 0) -> dict[str, dict[str, dict[str, MetricSummary]]]:
    """``runs``: policy label -> its run directories (one per training seed).

    Writes ``OUT/comparison.md``, ``comparison.json``, ``splits.png`` and ``learning_curves.png``
    and returns ``{policy: {split: {metric: MetricSummary}}}``.
    """
    out = Path(out)
    table: dict[str, dict[str, dict[str, MetricSummary]]] = {}
    logs = {}
    for label, dirs in runs.items():
        outcomes = []
        for k, run in enumerate(Path(d) for d in dirs):
            # Relabel the seed as the training seed: evaluation episodes are pooled per run.
            outcomes += [dataclasses.replace(o, seed=k) for o in load_outcomes(_eval_dir(run))]
            if (run / "log.csv").is_file():
                logs[f"{label} #{k}" if len(dirs) > 1 else label] = run / "log.csv"
        if not outcomes:
            raise InputError(f"no evaluated episodes for policy {label!r}")
        summary = summarise(outcomes, bootstrap_seed)
        table[label] = {s: summary[s] for s in EVAL_SPLITS if s in summary}
    write_text_atomic(out / "comparison.md", markdown_table(table))
    write_text_atomic(out / "comparison.json",
                json.dumps({p: summary_to_json(s) for p, s in table.items()}, indent=2) + "\n")
    split_bars(table, out / "splits.png")
    if logs:
        learning_curves(logs, out / "learning_curves.png")
    return table
