"""collect-expert --ground [--render SIZE]: the grounded columns, frames that decode, resume,
and the expert replanning around geometric failures."""

from __future__ import annotations

import io
import json

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

pytest.importorskip("pybullet")

from PIL import Image  # noqa: E402

from symplan.cli import main  # noqa: E402
from symplan.data import CollectConfig, collect, read_episodes, read_steps  # noqa: E402
from symplan.data.collection import GROUND_EPISODE_FIELDS, GROUND_STEP_FIELDS  # noqa: E402
from symplan.geometry.executor import GroundedStep  # noqa: E402
from symplan.world.expert import ExpertConfig  # noqa: E402
from symplan.world.simulator import parse_action  # noqa: E402

ARGS = ["collect-expert", "household", "--episodes", "1", "--seed", "0", "--max-steps", "4",
        "--ground", "--render", "64x48", "--no-progress"]


@pytest.fixture(scope="module")
def grounded(tmp_path_factory):
    out = tmp_path_factory.mktemp("grounded") / "data"
    assert main([*ARGS, "--out", str(out)]) == 0
    return out


def test_grounded_columns_have_consistent_shapes_and_frames_decode(grounded):
    config = CollectConfig(episodes=1, seed=0, expert=ExpertConfig(max_steps=4), ground=True,
                           render=(64, 48))
    episode_schema, step_schema = config.schemas()
    assert pq.read_schema(grounded / "steps" / "part-00000.parquet").remove_metadata() \
        == step_schema
    assert pq.read_schema(grounded / "episodes" / "part-00000.parquet").remove_metadata() \
        == episode_schema
    steps = pd.read_parquet(grounded / "steps")  # plain pandas, no symplan types
    episodes = pd.read_parquet(grounded / "episodes")
    assert len(steps) == episodes.num_steps[0] >= 1
    for field in GROUND_STEP_FIELDS:
        assert field.name in steps.columns
    for field in GROUND_EPISODE_FIELDS:
        assert field.name in episodes.columns
    n_objects = episodes.num_objects[0]
    for _, row in steps.iterrows():
        base = np.stack(row.base_path) if len(row.base_path) else np.zeros((0, 3))
        arm = np.stack(row.arm_trajectory) if len(row.arm_trajectory) else np.zeros((0, 8))
        assert base.shape[1] == 3 and arm.shape[1] == 8
        assert set(np.unique(arm[:, 0])) <= {0.0, 1.0}  # the hand column
        poses = np.stack(row.object_poses)
        assert poses.shape == (n_objects, 7) == (len(row.object_ids), 7)
        assert np.allclose(np.linalg.norm(poses[:, 3:], axis=1), 1.0, atol=1e-3)  # quaternions
        assert len(row.robot_base) == 3 and len(row.robot_arms) == 14
        rgb = np.asarray(Image.open(io.BytesIO(row.frame_rgb)))
        depth = np.asarray(Image.open(io.BytesIO(row.frame_depth)))
        assert rgb.shape == (48, 64, 3) and rgb.dtype == np.uint8
        assert depth.shape == (48, 64) and depth.dtype == np.uint16
        assert 0 < depth.min() and depth.max() <= 8000  # millimetres within the camera range
        if row.ground_ok:
            assert row.valid and row.ground_failure == "" and row.ground_decision == ""
            assert list(row.ground_disagreements) == []  # symbolic state == geometry
            if row.action_verb == "walk":
                assert len(base) >= 1
            if row.action_verb in ("grab", "putin", "putback", "open", "close"):
                assert len(arm) >= 1
        else:
            assert not row.valid and row.ground_failure and row.ground_reason
            assert row.ground_decision in ("retry", "exclude")
    ok = steps[steps.ground_ok]
    walks = ok[ok.action_verb == "walk"]
    assert len(walks) >= 1  # the robot moved: its base ends where the walk's path ends
    last = walks.iloc[-1]
    assert np.allclose(np.stack(last.base_path)[-1][:2], last.robot_base[:2], atol=1e-3)
    manifest = json.loads((grounded / "manifest.json").read_text())
    assert manifest["ground"] is True and manifest["render"] == "64x48"
    datasets = pytest.importorskip("datasets")
    data = datasets.load_dataset("parquet", data_files=str(grounded / "steps" / "*.parquet"),
                                 split="train")
    assert data.num_rows == len(steps) and "frame_rgb" in data.column_names


def test_resume_keeps_the_grounded_collection_and_refuses_other_settings(grounded, capsys):
    before = read_steps(grounded)
    assert main([*ARGS, "--out", str(grounded), "--resume"]) == 0
    assert "0 new" in capsys.readouterr().out
    assert read_steps(grounded).equals(before)
    other = [a for a in ARGS if a not in ("--render", "64x48")]
    assert main([*other, "--out", str(grounded), "--resume"]) == 31
    assert "render='64x48' vs ''" in capsys.readouterr().err


def test_render_needs_ground_and_a_valid_size(tmp_path):
    assert main(["collect-expert", "household", "--episodes", "1", "--out",
                 str(tmp_path / "a"), "--render", "64"]) == 31
    assert main(["collect-expert", "household", "--episodes", "1", "--out",
                 str(tmp_path / "b"), "--ground", "--render", "big"]) == 31
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


class FirstGrabsFail:
    """Stands in for ``GroundedExecutor`` (symbolic simulator only): the first item the expert
    tries to grab is unreachable, every time; everything else works."""

    def __init__(self, world, state, seed=0, **_) -> None:
        self.world = world
        self.victim: str | None = None
        self.poses = {i: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0] for i, _ in state.items}

    def step(self, state, action, upcoming=(), retry=False):
        act = self.world.complete(state, action)
        text = "(" + " ".join(act) + ")"
        if act[0] == "grab":
            self.victim = self.victim or act[1]
            if act[1] == self.victim:
                return GroundedStep(text, False, f"no stance reaches {act[1]}", "unreachable",
                                    object_poses=self.poses), state
        if self.world.why_not(state, act) is not None:
            return GroundedStep(text, False, "precondition", "symbolic"), state
        return GroundedStep(text, True, object_poses=self.poses), self.world.apply(state, act)

    def close(self) -> None:
        pass


def test_expert_retries_then_replans_around_an_unreachable_item(tmp_path, monkeypatch):
    import symplan.geometry.executor as executor_module

    monkeypatch.setattr(executor_module, "GroundedExecutor", FirstGrabsFail)
    config = CollectConfig(split="train", episodes=2, seed=3, ground=True)
    collect(config, tmp_path / "data")
    episodes = read_episodes(tmp_path / "data").to_pandas()
    steps = read_steps(tmp_path / "data").to_pandas()
    # Episode 0 gets around it with another item. Episode 1 needs all three chickens on the
    # table and the first one is always out of reach: the expert clears the fridge once to
    # open the way, tries again, and then gives up on it for good.
    assert list(episodes.success) == [True, False]
    for _, ep in episodes.iterrows():
        rows = steps[steps.episode_id == ep.episode_id]
        failed = rows[~rows.ground_ok]
        victim = parse_action(failed.action_pddl.iloc[0])[1]
        assert {parse_action(a)[1] for a in failed.action_pddl} == {victim}
        # per hand: one retry with fresh samples, then that grab is excluded
        assert list(failed.ground_decision[:4]) == ["retry", "exclude"] * 2
        assert failed.action_pddl.nunique() == 2 and ep.ground_failures == len(failed)
        assert ep.invalid_actions == len(failed) and ep.num_steps == len(rows)
        assert len(ep.ground_exclusions) == 2 and ep.ground_replans >= 2
        last = rows[rows.step > failed.step.max()]
        assert not any(a.startswith(f"(grab {victim} ") for a in last.action_pddl)
    first, second = (steps[steps.episode_index == k] for k in (0, 1))
    assert (~first.ground_ok).sum() == 4  # avoided once both hands failed
    tries = (~second.ground_ok).sum()
    assert 4 < tries <= 8  # tried again after clearing, but not forever
