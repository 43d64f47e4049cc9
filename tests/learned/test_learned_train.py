"""Training and evaluation end to end on the toy world; exact resume; the CLI."""

from __future__ import annotations

import csv
import json

import pytest
import toyworld
from run_files import checkpoint_weights, log_rows

torch = pytest.importorskip("torch")
pytest.importorskip("transformers")

from learned.evaluate import evaluate_run, rollout  # noqa: E402
from learned.features import FeatureConfig  # noqa: E402
from learned.metrics import EpisodeOutcome, summarise, summary_to_json  # noqa: E402
from learned.policy import load_policy  # noqa: E402
from learned.train import TrainConfig, train  # noqa: E402

TINY = "tiny-gpt2:n_layer=1,n_embd=32,n_head=2"


def toy_env(split):
    return toyworld.ToyEnv(split)


def _losses(run):
    with (run / "log.csv").open() as f:
        return [float(r["loss"]) for r in csv.DictReader(f) if r["split"] == "train"]


def test_short_training_lowers_the_loss_and_beats_a_random_policy(tmp_path, toy_data):
    config = TrainConfig(policy="mlp-n", data=str(toy_data), out=str(tmp_path / "run"),
                         backbone="tiny-gpt2", batch_size=16, lr=2e-3, warmup_steps=10,
                         max_steps=300, log_every=20, checkpoint_every=1000, tensorboard=False)
    result = train(config)
    assert result.status == "finished" and result.step == 300
    losses = _losses(tmp_path / "run")
    assert sum(losses[-3:]) / 3 < 0.5 * losses[0]
    scores = {}
    for name in ("setup", "policy"):  # the untrained initialisation is the random policy
        policy, tokenizer = load_policy(tmp_path / "run" / name)
        outcomes = rollout(policy, tokenizer, toy_env, "normal", 10, [0, 1])
        scores[name] = sum(o.success for o in outcomes) / len(outcomes)
    assert scores["setup"] <= 0.05
    assert scores["policy"] >= 0.25, scores


# Shuffled steps, and batches of episode runs whose shared prefix GPT-2 computes once.
@pytest.mark.parametrize("packing", [{}, {"episode_chunk": 3, "features": FeatureConfig(
    history_mode="blocks", history_window=6)}], ids=["steps", "episode-runs"])
def test_resume_gives_the_same_result_as_an_uninterrupted_run(tmp_path, packing):
    data = toyworld.write_dataset(tmp_path / "data", episodes=5, shards=2, row_group_rows=8)

    def config(out, **kw):
        return TrainConfig(policy="lid-scratch", data=str(data), out=str(out), backbone=TINY,
                           batch_size=8, max_steps=12, warmup_steps=2, log_every=1,
                           checkpoint_every=4, window_rows=16, tensorboard=False,
                           **packing, **kw)

    whole = train(config(tmp_path / "whole"))
    calls = {"n": 0}

    def stop_at_5():
        calls["n"] += 1
        return calls["n"] == 5

    cut = train(config(tmp_path / "first"), should_stop=stop_at_5)
    assert cut.status == "interrupted" and cut.step == 5
    (tmp_path / "first").rename(tmp_path / "cut")  # a run directory may move between sessions
    resumed = train(config(tmp_path / "cut"), resume=True)
    assert whole.status == resumed.status == "finished" and resumed.step == 12
    a, b = checkpoint_weights(tmp_path / "whole"), checkpoint_weights(tmp_path / "cut")
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    assert log_rows(tmp_path / "whole") == log_rows(tmp_path / "cut")
    # The run crossed an epoch boundary (the toy set has fewer than 12 batches).
    assert {"0", "1"} <= {r["epoch"] for r in log_rows(tmp_path / "whole")}
    # A resume with different settings is refused rather than silently mixed.
    from symplan.errors import InputError

    with pytest.raises(InputError, match="batch_size"):
        train(TrainConfig(**{**config(tmp_path / "cut").__dict__, "batch_size": 4}),
              resume=True)


def test_cli_train_evaluate_and_reports(tmp_path, toy_data, capsys):
    from symplan.cli import main

    run = tmp_path / "run"
    argv = ["train", "--policy", "lid-scratch", "--backbone", TINY, "--data", str(toy_data),
            "--out", str(run), "--steps", "4", "--batch-size", "8", "--log-every", "2",
            "--val-data", str(toy_data), "--val-every", "2", "--quiet"]
    assert main(argv) == 0
    assert "trained lid-scratch for 4 steps" in capsys.readouterr().out
    assert (run / "policy" / "model.safetensors").is_file()
    assert any(p.name.startswith("events.out.tfevents") for p in (run / "tb").iterdir())
    with (run / "log.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [(r["step"], r["split"]) for r in rows] == [("2", "train"), ("2", "val"),
                                                        ("4", "train"), ("4", "val")]
    assert all(float(r["loss"]) > 0 for r in rows)
    assert main(argv) == 31  # the run exists: refuse to overwrite it
    assert "pass --resume" in capsys.readouterr().err
    assert main([*argv, "--resume"]) == 0  # already complete: nothing to redo
    assert main(["train", "--policy", "nope", "--data", str(toy_data), "--out",
                 str(tmp_path / "x")]) == 31
    assert main(["evaluate", str(tmp_path / "x"), "--split", "normal"]) == 31
    assert main(["evaluate", str(tmp_path / "x"), "--split", "normal-short"]) == 31  # known
    from learned.metrics import SHORT_SPLITS, SPLITS
    from symplan.commands import evaluate as command  # keeps its own copy: no learned import

    assert (command.SPLITS, command.SHORT_SPLITS) == (SPLITS, SHORT_SPLITS)
    assert main(["evaluate", str(run), "--split", "sideways"]) == 36

    result = evaluate_run(run, "normal", episodes=4, seeds=2, make_env=toy_env)
    out = run / "eval"
    for name in ("results.md", "results.json", "splits.png", "learning_curve.png",
                 "normal/episodes.jsonl", "normal/summary.json"):
        assert (out / name).is_file(), name
    episodes = [EpisodeOutcome(**json.loads(line))
                for line in (out / "normal" / "episodes.jsonl").read_text().splitlines()]
    assert len(episodes) == 8 and {e.seed for e in episodes} == {0, 1}
    assert all(e.steps <= 70 and e.conditions_total >= 1 for e in episodes)
    assert json.loads((out / "results.json").read_text()) == json.loads(json.dumps(
        summary_to_json(summarise(episodes))))
    assert "| run | normal |" in (out / "results.md").read_text()
    assert result.episodes_per_s > 0


def test_rollouts_in_the_household_env(tmp_path, toy_data):
    """The real env: tasks from the split's stream, infeasible actions are failed steps."""
    pytest.importorskip("symplan.envs")
    from learned.evaluate import household_env_factory
    from symplan.envs import HouseholdEnv

    config = TrainConfig(policy="mlp-1", data=str(toy_data), out=str(tmp_path / "run"),
                         backbone="tiny-gpt2", batch_size=8, max_steps=2, tensorboard=False)
    train(config)
    policy, tokenizer = load_policy(tmp_path / "run" / "policy")
    outcomes = rollout(policy, tokenizer, household_env_factory(limit=6), "zero-shot", 2, [3])
    assert [(o.split, o.seed, o.episode) for o in outcomes] == [("zero-shot", 3, 0),
                                                                 ("zero-shot", 3, 1)]
    env = HouseholdEnv(split="zero-shot")
    for o in outcomes:
        assert o.steps == 6 and 0 <= o.failed_steps <= 6
        task = env.sampler.task("zero-shot", o.episode, 3)
        _, info = env.reset(options={"task": task})
        assert o.conditions_total == sum(p.count for p in env.goal.predicates)
        assert 0 <= o.conditions_satisfied <= o.conditions_total
