"""Evaluation statistics: success rate, goal-condition success, oracle-length-weighted success.

Definitions (one episode i, one evaluation seed):

- success ``S_i`` in {0, 1}: every goal condition holds when the episode ends.
- goal-condition success, pooled as TEACh computes it: ``sum_i sat_i / sum_i total_i`` over the
  episodes of the seed (a counting goal ``INSIDE(plate, dishwasher):2`` is two conditions). Pooling
  weights long goals more than a per-episode mean would; that is the published convention.
- oracle-weighted success, SPL with plan lengths for path lengths:
  ``mean_i S_i * L*_i / max(L*_i, L_i)``, ``L*_i`` the full-observability oracle plan length and
  ``L_i`` the number of steps the policy executed (a failed, infeasible step counts: it took time).
  An unknown oracle length (-1: the oracle planner gave up, or it was not computed because the
  episode failed and its weight is irrelevant) weighs a success as 1.

Across evaluation seeds the table reports the mean of the per-seed values and a 95% percentile
bootstrap interval of that mean (seeds resampled with replacement), so the interval describes the
spread that a rerun with other seeds would show. Pure numpy: tested without the learned extra.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from symplan.atomic import write_text_atomic

# The paper's four evaluation splits: what ``--split all`` and the reproduction evaluate.
SPLITS = ("normal", "abnormal-init", "zero-shot", "abnormal-zero-shot")
# Splits of 2-3 predicate goals (``domains/household/splits.json``), for policies trained on
# ``train-short``: short enough that minutes of training on a CPU learn them.
SHORT_SPLITS = ("normal-short", "zero-shot-short")
EVAL_SPLITS = SPLITS + SHORT_SPLITS  # every split a policy can be evaluated on
METRICS = ("success_rate", "goal_condition_success", "oracle_weighted_success")
METRIC_LABELS = {
    "success_rate": "SR",
    "goal_condition_success": "GC",
    "oracle_weighted_success": "SPL",
}


@dataclass(frozen=True)
class EpisodeOutcome:
    """What one rollout produced; everything the statistics need, nothing the policy needs."""

    split: str
    seed: int
    episode: int
    success: bool
    conditions_satisfied: int
    conditions_total: int
    steps: int  # actions executed, failed ones included
    oracle_length: int  # full-observability oracle plan length; -1: unknown / not needed
    failed_steps: int = 0

    def to_dict(self) -> dict:
        return asdict(self)


def seed_metrics(episodes: Sequence[EpisodeOutcome]) -> dict[str, float]:
    """SR, pooled GC and oracle-weighted success of one seed's episodes."""
    if not episodes:
        raise ValueError("no episodes to score")
    success = np.array([e.success for e in episodes], dtype=float)
    sat = sum(e.conditions_satisfied for e in episodes)
    total = sum(e.conditions_total for e in episodes)
    weights = np.array([e.oracle_length / max(e.oracle_length, e.steps) if e.oracle_length > 0
                        else 1.0 for e in episodes])
    return {
        "success_rate": float(success.mean()),
        "goal_condition_success": float(sat / total) if total else float("nan"),
        "oracle_weighted_success": float((success * weights).mean()),
    }


def bootstrap_interval(values: Sequence[float], rng: np.random.Generator,
                       resamples: int = 10_000, level: float = 0.95) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of ``values``.

    One value gives a degenerate interval (the value itself): there is no spread to resample.
    """
    x = np.asarray(values, dtype=float)
    if x.size == 0:
        raise ValueError("no values to bootstrap")
    if x.size == 1:
        return float(x[0]), float(x[0])
    means = x[rng.integers(0, x.size, size=(resamples, x.size))].mean(axis=1)
    alpha = (1.0 - level) / 2.0
    low, high = np.quantile(means, [alpha, 1.0 - alpha])
    return float(low), float(high)


@dataclass(frozen=True)
class MetricSummary:
    mean: float
    low: float
    high: float
    per_seed: tuple[float, ...]

    def to_dict(self) -> dict:
        return {"mean": self.mean, "ci95": [self.low, self.high], "per_seed": list(self.per_seed)}


def summarise(episodes: Iterable[EpisodeOutcome], bootstrap_seed: int = 0,
              resamples: int = 10_000) -> dict[str, dict[str, MetricSummary]]:
    """``{split: {metric: MetricSummary}}`` over the seeds present in each split."""
    by_split: dict[str, dict[int, list[EpisodeOutcome]]] = {}
    for e in episodes:
        by_split.setdefault(e.split, {}).setdefault(e.seed, []).append(e)
    out: dict[str, dict[str, MetricSummary]] = {}
    for split in sorted(by_split):
        seeds = sorted(by_split[split])
        per_seed = [seed_metrics(by_split[split][s]) for s in seeds]
        out[split] = {}
        for k, metric in enumerate(METRICS):
            values = [m[metric] for m in per_seed]
            # One generator per (split, metric) so adding a split never changes another's interval.
            rng = np.random.default_rng([bootstrap_seed, _stable_hash(split), k])
            low, high = bootstrap_interval(values, rng, resamples)
            out[split][metric] = MetricSummary(float(np.mean(values)), low, high, tuple(values))
    return out


def _stable_hash(text: str) -> int:
    """A hash that does not change between interpreter runs (``hash`` of str does)."""
    h = 0
    for ch in text.encode():
        h = (h * 131 + ch) % (2**31 - 1)
    return h


def summary_to_json(summary: dict[str, dict[str, MetricSummary]]) -> dict:
    return {split: {m: s.to_dict() for m, s in metrics.items()}
            for split, metrics in summary.items()}


def _pct(x: float) -> str:
    return "n/a" if math.isnan(x) else f"{100 * x:.1f}"


def markdown_table(rows: dict[str, dict[str, dict[str, MetricSummary]]],
                   metrics: Sequence[str] = METRICS) -> str:
    """One row per (policy, split): mean and [95% interval], in percent."""
    header = "| policy | split | " + " | ".join(f"{METRIC_LABELS[m]} % [95% CI]"
                                             for m in metrics) + " | seeds |"
    lines = [header, "|" + " --- |" * (3 + len(metrics))]
    for policy, summary in rows.items():
        for split, per_metric in summary.items():
            cells = [f"{_pct(s.mean)} [{_pct(s.low)}, {_pct(s.high)}]"
                     for s in (per_metric[m] for m in metrics)]
            n_seeds = len(next(iter(per_metric.values())).per_seed)
            lines.append(f"| {policy} | {split} | " + " | ".join(cells) + f" | {n_seeds} |")
    return "\n".join(lines) + "\n"


def write_outcomes(path: Path, outcomes: Iterable[EpisodeOutcome]) -> None:
    write_text_atomic(path, "".join(json.dumps(o.to_dict()) + "\n" for o in outcomes))


def load_outcomes(eval_dir: str | Path) -> list[EpisodeOutcome]:
    """Every ``<split>/episodes.jsonl`` under an evaluation directory."""
    outcomes = []
    for path in sorted(Path(eval_dir).glob("*/episodes.jsonl")):
        for n, line in enumerate(path.read_text().splitlines(), 1):
            if line.strip():
                try:
                    outcomes.append(EpisodeOutcome(**json.loads(line)))
                except (json.JSONDecodeError, TypeError) as err:
                    from symplan.errors import InputError

                    raise InputError(f"not an episode outcome: {err}", str(path), n) from None
    return outcomes
