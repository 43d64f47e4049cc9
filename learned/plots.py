"""Figures for a comparison: per-split bars with 95% intervals, and learning curves.

Uses matplotlib's object API (``Figure`` + the Agg canvas), never ``pyplot``: no global figure
state, no display needed.
"""

from __future__ import annotations

import csv
from collections.abc import Mapping
from pathlib import Path

from learned.metrics import EVAL_SPLITS, METRIC_LABELS, METRICS, MetricSummary


def _figure(width: float, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    fig.savefig(tmp, dpi=120)
    tmp.replace(path)
    return path


def split_bars(rows: Mapping[str, Mapping[str, Mapping[str, MetricSummary]]], path: str | Path,
               metrics: tuple[str, ...] = METRICS) -> Path:
    """One panel per metric; per split a group of bars (one per policy), with 95% intervals."""
    import numpy as np

    policies = list(rows)
    present = {s for summary in rows.values() for s in summary}
    splits = [s for s in EVAL_SPLITS if s in present] + sorted(present - set(EVAL_SPLITS))
    fig = _figure(4.2 * len(metrics), 3.6)
    axes = fig.subplots(1, len(metrics), squeeze=False)[0]
    width = 0.8 / max(1, len(policies))
    x = np.arange(len(splits))
    for ax, metric in zip(axes, metrics, strict=True):
        for k, policy in enumerate(policies):
            means, low, high = [], [], []
            for split in splits:
                s = rows[policy].get(split, {}).get(metric)
                m = s.mean if s else float("nan")
                means.append(100 * m)
                low.append(100 * (m - s.low) if s else 0.0)
                high.append(100 * (s.high - m) if s else 0.0)
            ax.bar(x + (k - (len(policies) - 1) / 2) * width, means, width, yerr=[low, high],
                   capsize=2, label=policy)
        ax.set_xticks(x, splits, rotation=20)
        ax.set_ylim(0, 100)
        ax.set_ylabel(f"{METRIC_LABELS[metric]} (%)")
        ax.set_title(METRIC_LABELS[metric])
    axes[0].legend(fontsize="small")
    return _save(fig, Path(path))


def read_log(path: str | Path) -> list[dict]:
    with Path(path).open(newline="") as f:
        return list(csv.DictReader(f))


def learning_curves(logs: Mapping[str, str | Path], path: str | Path) -> Path:
    """Training (and validation) loss and first-object accuracy against step, one line per run."""
    fig = _figure(9.0, 3.4)
    loss_ax, acc_ax = fig.subplots(1, 2)
    for label, log_path in logs.items():
        rows = read_log(log_path)
        for split, style in (("train", "-"), ("val", "--")):
            picked = [r for r in rows if r["split"] == split and r["loss"] not in ("", "nan")]
            if not picked:
                continue
            steps = [int(r["step"]) for r in picked]
            loss_ax.plot(steps, [float(r["loss"]) for r in picked], style, label=f"{label} {split}")
            acc_ax.plot(steps, [float(r["object_acc"] or "nan") for r in picked], style,
                        label=f"{label} {split}")
    loss_ax.set_xlabel("step")
    loss_ax.set_ylabel("loss (verb + objects)")
    loss_ax.set_yscale("log")
    acc_ax.set_xlabel("step")
    acc_ax.set_ylabel("first-object accuracy")
    acc_ax.set_ylim(0, 1)
    loss_ax.legend(fontsize="x-small")
    return _save(fig, Path(path))
