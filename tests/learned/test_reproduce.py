"""The reproduction driver end to end at its quick size: outputs, resume, determinism, CLI."""

from __future__ import annotations

import json

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("transformers")
pytest.importorskip("matplotlib")

from learned.reproduce import (  # noqa: E402
    ReproConfig,
    difference_interval,
    reproduce,
    runnable_variants,
    verdict,
)
from symplan.cli import main  # noqa: E402
from symplan.errors import InputError  # noqa: E402

VARIANTS = ("lid-scratch", "mlp-n")


def _quick(out, **changes):
    # One evaluation split keeps the test short (each evaluation also draws its run's figures).
    return ReproConfig.quick(str(out), **{"eval_episodes": 1, "splits": ("zero-shot",),
                                          **changes})


def _mtimes(root):
    """Every file of the data and the runs (the report and the timing log are rewritten)."""
    return {p: p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file()
            and p.relative_to(root).parts[0] not in ("results", "timings.json")}


def test_quick_reproduction_writes_the_report_and_resumes_without_redoing_work(tmp_path):
    out = tmp_path / "repro"
    events = []
    result = reproduce(_quick(out), progress=lambda *e: events.append(e))
    assert result.status == "finished" and (result.runs_done, result.runs_total) == (4, 4)
    results = out / "results"
    for name in ("comparison.md", "comparison.json", "contrasts.json", "summary.md",
                 "splits.png", "learning_curves.png"):
        assert (results / name).stat().st_size > 0, name
    table = json.loads((results / "comparison.json").read_text())
    assert set(table) == set(VARIANTS)
    for variant in VARIANTS:
        assert set(table[variant]) == {"zero-shot"}
        sr = table[variant]["zero-shot"]["success_rate"]
        assert len(sr["per_seed"]) == 2 and sr["ci95"][0] <= sr["mean"] <= sr["ci95"][1]
    summary = (results / "summary.md").read_text()
    assert "| lid-scratch | zero-shot |" in summary and "![splits.png](splits.png)" in summary
    assert {e[0] for e in events} >= {"collect", "train", "evaluate", "job", "report"}
    timings = json.loads((out / "timings.json").read_text())
    assert {"collect/train", "train/mlp-n/seed1", "eval/lid-scratch/seed0/zero-shot"} \
        <= set(timings["stages"])

    # A rerun with the same settings redoes nothing: no stage reports progress, no run file
    # changes, and the report is regenerated from the finished runs.
    before = _mtimes(out)
    (results / "comparison.md").unlink()
    events.clear()
    again = reproduce(_quick(out), progress=lambda *e: events.append(e))
    assert again.status == "finished" and again.runs_done == 4
    assert not [e for e in events if e[0] in ("collect", "train", "evaluate")]
    assert _mtimes(out) == before
    assert (results / "comparison.md").is_file()
    assert len(json.loads((out / "timings.json").read_text())["invocations"]) == 2

    # Losing one evaluation (a kill mid-way) redoes exactly that stage, with the same outcome,
    # here through the worker pool: results do not depend on --workers.
    episodes = out / "runs" / "mlp-n" / "seed1" / "eval" / "zero-shot" / "episodes.jsonl"
    expected = episodes.read_text()
    (episodes.parent / "summary.json").unlink()
    events.clear()
    third = reproduce(_quick(out, workers=2), progress=lambda *e: events.append(e))
    assert third.status == "finished"
    assert {e[1] for e in events if e[0] in ("train", "evaluate")} == {"mlp-n/seed1/zero-shot"}
    assert episodes.read_text() == expected
    assert json.loads((results / "comparison.json").read_text()) == table


def test_an_interrupted_reproduction_continues_where_it_stopped(tmp_path):
    out = tmp_path / "repro"
    config = _quick(out, variants=("mlp-n",), seeds=1, train_episodes=2, val_episodes=0)
    polls = {"n": 0}

    def stop_after_a_few_steps() -> bool:
        polls["n"] += 1
        return polls["n"] > 2

    first = reproduce(config, should_stop=stop_after_a_few_steps)
    assert first.status == "interrupted" and first.runs_done == 0
    run = out / "runs" / "mlp-n" / "seed0"
    assert (run / "checkpoint.pt").is_file() and not (run / "policy").exists()
    second = reproduce(config)
    assert second.status == "finished" and second.runs_done == 1
    assert (run / "policy" / "policy.json").is_file() and not (run / "checkpoint.pt").exists()


def test_a_rerun_with_other_settings_is_refused(tmp_path):
    out = tmp_path / "repro"
    (out).mkdir()
    (out / "reproduce.json").write_text(json.dumps(_quick(out, seeds=5).to_json()))
    with pytest.raises(InputError, match="seeds=5"):
        reproduce(_quick(out))


def test_a_short_goal_reproduction_collects_train_short_and_scores_the_short_splits(tmp_path):
    out = tmp_path / "repro"
    config = _quick(out, variants=("mlp-n",), seeds=1, train_episodes=2, val_episodes=0,
                    train_split="train-short", splits=("normal-short",))
    assert reproduce(config).status == "finished"
    assert json.loads((out / "data" / "train" / "manifest.json").read_text())["split"] \
        == "train-short"
    table = json.loads((out / "results" / "comparison.json").read_text())
    assert list(table["mlp-n"]) == ["normal-short"]
    # A directory made before the setting existed has no train_split: it reads as "train".
    saved = _quick(tmp_path / "old").to_json()
    del saved["train_split"]
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "reproduce.json").write_text(json.dumps(saved))
    with pytest.raises(InputError, match="train_split='train' \\(now 'train-short'\\)"):
        reproduce(_quick(tmp_path / "old", train_split="train-short"))
    with pytest.raises(InputError, match="unknown training split 'nope'"):
        reproduce(_quick(tmp_path / "x", train_split="nope"))


def test_the_cli_scores_a_train_short_reproduction_on_the_short_splits(tmp_path):
    out = tmp_path / "r"
    assert main(["reproduce-lid", "--out", str(out), "--quick", "--train-split", "train-short",
                 "--variants", "mlp-n", "--seeds", "1", "--episodes", "1", "--quiet"]) == 0
    saved = json.loads((out / "reproduce.json").read_text())
    assert saved["train_split"] == "train-short"
    assert saved["splits"] == ["normal-short", "zero-shot-short"]


def test_builtin_backbones_skip_the_variants_that_need_pretrained_weights(tmp_path):
    keep, skipped = runnable_variants(ReproConfig(str(tmp_path), backbone="small-gpt2"))
    assert set(skipped) == {"lid", "lid-nohist", "lid-random-string", "lid-learned-goal",
                            "lid-learned-history", "lid-learned-obs", "lid-learned-all"}
    assert keep == ["lid-scratch", "lid-scratch-nohist", "mlp-n", "mlp-1", "lstm"]


def test_difference_interval_and_verdict():
    import numpy as np

    rng = np.random.default_rng(0)
    diff, low, high = difference_interval([0.6, 0.7, 0.8], [0.1, 0.2, 0.3], rng)
    assert diff == pytest.approx(0.5) and 0.3 < low < 0.5 < high < 0.7
    assert verdict(low, high) == "helps" and verdict(-0.2, 0.1) == "no detectable difference"
    assert verdict(-0.3, -0.1) == "hurts"


def test_cli_rejects_unknown_variants_with_the_input_exit_code(tmp_path, capsys):
    code = main(["reproduce-lid", "--out", str(tmp_path / "r"), "--quick", "--variants",
                 "lid,nonsense"])
    assert code == 31
    assert "unknown policy 'nonsense'" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()
