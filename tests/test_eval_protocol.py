"""``navpipe eval``'s standard protocol: the shipped test set under the task's rules, whatever a checkpoint
trained on; one row per episode in results.json; Table 1 with 95% intervals."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pipeline.cli import main
from pipeline.envs.imagenav.episodes import read_episode_set
from pipeline.metrics import episode_summary, mean_interval, table1_markdown, wilson_interval
from pipeline.store import RolloutDataset

IMAGENAV = Path(__file__).resolve().parents[1] / "models" / "imagenav_relpose"
TEST_V1 = Path(__file__).resolve().parents[1] / "pipeline" / "data" / "imagenav_test_v1.json.gz"


def test_the_default_eval_of_a_small_task_checkpoint_plays_500_step_test_v1_episodes(tmp_path):
    """models/imagenav_relpose trained on 100-step episodes in 2-3 room apartments; its default evaluation plays the
    test set's own episodes (in order, one per seed index, over two actors) under the paper's rules."""
    trained = json.loads((IMAGENAV / "meta.json").read_text())["config"]["env_config"]
    assert trained["max_steps"] == 100 and trained["layout"]["max_rooms"] == 3  # the small task, as shipped
    out = tmp_path / "eval"
    assert main(["eval", "--checkpoint", str(IMAGENAV), "--episodes", "4", "--out", str(out), "--quiet"]) == 0
    played = RolloutDataset.open(out / "dataset").manifest.env_config
    assert played["max_steps"] == 500 and played["episode_set"] == "test-v1" and played["split"] == "test"
    assert "layout" not in played or played["layout"]["max_rooms"] == 8, played.get("layout")
    assert played["resolution"] == trained["resolution"]  # how the policy sees stays the checkpoint's
    result = json.loads((out / "results.json").read_text())
    shipped, _ = read_episode_set(TEST_V1)
    rows = result["per_episode"]
    assert [r["episode_id"] for r in rows] == [e.episode_id for e in shipped[:4]]
    assert [r["seed_index"] for r in rows] == [0, 1, 2, 3]
    assert result["protocol"] == "standard" and "test-v1" in result["played"]


def test_results_json_keeps_a_row_per_episode_with_its_outcome(tmp_path):
    out = tmp_path / "random"
    argv = ["eval", "--policy", "random", "--episodes", "3", "--out", str(out), "--quiet", "geom_detail=low"]
    assert main(argv) == 0
    result = json.loads((out / "results.json").read_text())
    episodes = sorted(RolloutDataset.open(out / "dataset").episodes(), key=lambda e: e.meta["seed_index"])
    assert len(result["per_episode"]) == 3
    for row, ep in zip(result["per_episode"], episodes, strict=True):
        assert set(row) >= {"scene_id", "difficulty", "success", "spl", "steps", "outcome", "blocked_share"}
        assert row["steps"] == len(ep) and row["scene_id"] == ep.meta["scene_id"]
        assert row["blocked_share"] == pytest.approx(ep.next_info("collided").mean())
        ended = "timed_out" if ep.meta["truncated"] else ("success" if ep.meta["success"] else "stopped_too_far")
        assert row["outcome"] == ended and row["success"] == (ended == "success")
        if ended == "timed_out":
            assert row["steps"] == 500
    assert sum(result["outcomes"].values()) == 3
    table = (out / "table.md").read_text()
    assert "standard protocol" in table and "(0.00-" in table  # SR 0 of 3 still has an interval above 0


def test_the_training_protocol_plays_the_checkpoints_own_config(tmp_path):
    out = tmp_path / "own"
    argv = ["eval", "--checkpoint", str(IMAGENAV), "--episodes", "2", "--actors", "1", "--out", str(out), "--quiet",
            "protocol=training", "max_steps=5"]  # fmt: skip
    assert main(argv) == 0
    played = RolloutDataset.open(out / "dataset").manifest.env_config
    assert played["max_steps"] == 5 and played.get("episode_set") is None and played["layout"]["max_rooms"] == 3


@pytest.mark.parametrize("item", ["max_steps=100", "difficulty=easy", "layout.max_rooms=3", "episode_set=x"])
def test_the_standard_protocol_refuses_changing_the_task_in_one_line(capsys, tmp_path, item):
    out = tmp_path / "e"
    assert main(["eval", "--checkpoint", str(IMAGENAV), "--out", str(out), item]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "protocol=training" in err and "standard protocol" in err
    assert not out.exists()


def test_eval_refuses_more_episodes_than_the_set_holds_and_an_out_inside_a_dataset(capsys, tmp_path):
    assert main(["eval", "--policy", "random", "--episodes", "421", "--out", str(tmp_path / "e")]) == 2
    assert "at most 420" in capsys.readouterr().err
    ds = tmp_path / "ds"
    assert main(["collect", "--env", "synthetic", "--episodes", "1", "--actors", "1", "--out", str(ds)]) == 0
    before = sorted(p.name for p in ds.iterdir())
    assert main(["eval", "--policy", "random", "--env", "synthetic", "--out", str(ds / "eval")]) == 2
    assert "inside the dataset" in capsys.readouterr().err
    assert sorted(p.name for p in ds.iterdir()) == before


def test_eval_writes_outside_models_by_default():
    from pipeline.cli.eval import EvalConfig, default_out

    assert default_out("models/imagenav", EvalConfig()) == "runs/eval/imagenav-standard-seed0"
    assert default_out("runs/a/checkpoints/ckpt_000006", EvalConfig(seed=3)) == "runs/eval/a-ckpt_000006-standard-seed3"


def test_intervals_are_the_wilson_score_and_the_normal_mean():
    low, high = wilson_interval(81, 100)  # the textbook figures for 81/100
    assert low == pytest.approx(0.7222, abs=1e-3) and high == pytest.approx(0.8749, abs=1e-3)
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(0, 10)[1] > 0.2
    values = np.array([0.0, 0.5, 1.0, 0.5])
    low, high = mean_interval(values)
    assert (low + high) / 2 == pytest.approx(0.5) and high - low == pytest.approx(
        2 * 1.96 * values.std(ddof=1) / 2, 1e-3
    )


def test_the_table_prints_each_cell_with_its_interval():
    class Ep:
        def __init__(self, difficulty: str, success: bool) -> None:
            self.meta = {"difficulty": difficulty, "success": success, "spl": 0.5 * success, "steps": 3}
            self.data: dict = {}

        def __len__(self) -> int:
            return 3

    summary = episode_summary([Ep("easy", True)] * 3 + [Ep("hard", False)] * 2)
    table = table1_markdown({"x": summary})
    assert "| x | 1.00 (0.44-1.00) |" in table and "HARD SR" in table
    assert summary["episodes/hard"] == 2 and summary["sr_high/hard"] > 0.5


@pytest.mark.parametrize("vector", ["native", "sync"])
def test_goal_swap_shows_another_episodes_goal_and_judges_the_own_one(vector):
    """The goal-swap control: episode j of the set shows episode j+k's goal panorama; success, distances and
    the oracle still follow episode j's own goal. The native and the single env agree."""
    from pipeline.actors.envs import ENVS, make_vector_env
    from pipeline.envs.imagenav.env import ImageNavEnv

    small = {"resolution": 16, "split": "test", "episode_set": "test-v1", "geom_detail": "low"}
    shipped, _ = read_episode_set(TEST_V1)
    envs = make_vector_env(ENVS["imagenav"], {**small, "goal_swap": 200}, 1, vector)
    plain = ImageNavEnv(small)
    try:
        obs, info = envs.reset(seed=[0], options={"episode_index": 3})
        assert info["episode_id"][0] == shipped[3].episode_id
        own, _ = plain.reset(seed=0, options={"episode_index": 3})
        other, _ = plain.reset(seed=0, options={"episode_index": 203})
        assert shipped[203].scene_id != shipped[3].scene_id
        np.testing.assert_array_equal(obs["goal"][0], other["goal"])
        assert not np.array_equal(obs["goal"][0], own["goal"])
        assert list(info["goal_pose"][0]) == pytest.approx(list(shipped[3].goal))
    finally:
        envs.close()
        plain.close()


def test_goal_swap_without_an_episode_set_is_refused():
    from pipeline.config import ConfigError
    from pipeline.envs.imagenav.config import ImageNavConfig

    with pytest.raises(ConfigError, match="goal_swap=5 swaps goals within an episode set"):
        ImageNavConfig(goal_swap=5)
