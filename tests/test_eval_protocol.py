"""``navpipe eval``'s standard protocol: the shipped test set under the task's rules, whatever a checkpoint
trained on; one row per episode in results.json; Table 1 with 95% intervals."""

from __future__ import annotations

import hashlib
import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import binomtest

from pipeline.cli import main
from pipeline.envs.imagenav.benchmark import stratified_subset
from pipeline.envs.imagenav.episodes import read_episode_set
from pipeline.metrics import episode_summary, mean_interval, table1_markdown, wilson_interval
from pipeline.store import RolloutDataset

ROOT = Path(__file__).resolve().parents[1]
IMAGENAV = ROOT / "models" / "imagenav_relpose"
TEST_V1 = ROOT / "pipeline" / "data" / "imagenav_test_v1.json.gz"


def test_the_default_eval_of_a_small_task_checkpoint_plays_500_step_test_v1_episodes(tmp_path):
    """models/imagenav_relpose trained on 100-step episodes in 2-3 room apartments; its default evaluation plays the
    test set's own episodes (4 of them: a stratified subset, one per seed index, over two actors) under the paper's
    rules, and records its verified weights."""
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
    subset = list(stratified_subset("test-v1", 4, 0))
    assert result["subset"] == {"episodes": 4, "of": 420, "seed": 0, "indices": subset}
    assert [r["episode_id"] for r in rows] == [shipped[i].episode_id for i in subset]
    assert [r["seed_index"] for r in rows] == [0, 1, 2, 3]
    assert result["protocol"] == "standard" and "test-v1" in result["played"]
    assert result["weights"]["verified"] is True
    assert "UNVERIFIED" not in (out / "table.md").read_text()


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


@pytest.mark.parametrize(("k", "n"), [(81, 100), (0, 10), (10, 10), (3, 7), (1, 1), (140, 420)])
def test_the_sr_interval_is_scipys_wilson_interval(k, n):
    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    assert wilson_interval(k, n) == (ci.low, ci.high)


def test_the_sr_interval_has_the_textbook_figures():
    low, high = wilson_interval(81, 100)  # the textbook figures for 81/100
    assert low == pytest.approx(0.7222, abs=1e-3) and high == pytest.approx(0.8749, abs=1e-3)
    assert wilson_interval(0, 10) == (0.0, pytest.approx(0.2775, abs=1e-4))
    assert wilson_interval(0, 0) == (0.0, 1.0)


@pytest.mark.parametrize("values", [[0.0] * 5, [0.6] * 5, [1.0] * 3, [0.7], [0.0, 0.0], []])
def test_the_spl_interval_of_a_small_set_stays_an_interval_inside_0_1(values):
    low, high = mean_interval(np.array(values))
    assert 0.0 <= low < high <= 1.0 and high - low > 0.2
    if values:
        assert low <= np.mean(values) <= high


def test_the_spl_interval_of_a_large_set_is_the_normal_one():
    values = np.random.default_rng(0).uniform(0, 1, 420) * (np.arange(420) % 5 < 3)
    half = 1.96 * values.std(ddof=1) / np.sqrt(len(values))
    low, high = mean_interval(values)
    assert low == pytest.approx(values.mean() - half, abs=2e-3) and high == pytest.approx(
        values.mean() + half, abs=2e-3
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
    assert "0.50 (0.50-0.50)" not in table and summary["spl_high/hard"] > 0.2  # every SPL alike: still an interval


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


def test_a_12_episode_subset_of_test_v1_has_its_difficulty_mix_over_scenes_and_follows_the_seed():
    shipped, _ = read_episode_set(TEST_V1)
    subset = stratified_subset("test-v1", 12, seed=0)
    assert Counter(shipped[i].difficulty for i in subset) == {"easy": 4, "medium": 4, "hard": 4}
    assert len({shipped[i].scene_id for i in subset}) >= 3 and len(set(subset)) == 12
    assert stratified_subset("test-v1", 12, seed=0) == subset
    assert stratified_subset("test-v1", 12, seed=1) != subset
    assert Counter(shipped[i].difficulty for i in stratified_subset("test-v1", 100, seed=0)) == {
        "easy": 34, "medium": 33, "hard": 33,
    }  # fmt: skip


def test_eval_plays_the_whole_set_in_order_and_fewer_episodes_as_a_subset():
    from pipeline.actors.envs import env_entry
    from pipeline.envs.imagenav.benchmark import standard_env_config
    from pipeline.training.evaluate import episode_subset

    entry, played = env_entry("imagenav"), standard_env_config({})
    assert episode_subset(entry, played, 420, seed=0) is None  # seed index j plays episode j
    assert episode_subset(entry, played, 12, seed=3) == list(stratified_subset("test-v1", 12, seed=3))
    assert episode_subset(entry, {}, 12, seed=3) is None  # drawn episodes: no set to take a subset of


@pytest.mark.parametrize("vector", ["native", "sync"])
def test_seed_index_j_plays_the_subsets_jth_episode_of_the_set(vector):
    from pipeline.actors.envs import ENVS, make_vector_env

    shipped, _ = read_episode_set(TEST_V1)
    small = {"resolution": 16, "split": "test", "episode_set": "test-v1", "geom_detail": "low"}
    envs = make_vector_env(ENVS["imagenav"], {**small, "episode_subset": [7, 250, 419]}, 1, vector)
    try:
        for j, index in enumerate([7, 250, 419]):
            _, info = envs.reset(seed=[0], options={"episode_index": j})
            assert info["episode_id"][0] == shipped[index].episode_id
    finally:
        envs.close()


def test_a_config_without_a_subset_resolves_as_before_and_a_bad_subset_is_refused_in_one_line():
    from pipeline.actors.envs import env_entry, resolve_env_config
    from pipeline.config import ConfigError
    from pipeline.envs.imagenav.config import ImageNavConfig
    from pipeline.envs.imagenav.env import ImageNavEnv

    assert "episode_subset" not in resolve_env_config(env_entry("imagenav"), {"episode_set": "test-v1"}, "test")
    with pytest.raises(ConfigError, match="set episode_set too"):
        ImageNavConfig(episode_subset=(1, 2))
    with pytest.raises(ConfigError, match="distinct"):
        ImageNavConfig(episode_set="test-v1", episode_subset=(1, 1))
    with pytest.raises(ConfigError, match="holds 420") as info:
        ImageNavEnv({"resolution": 16, "split": "test", "episode_set": "test-v1", "episode_subset": [3, 420]})
    assert "\n" not in str(info.value)


def test_eval_refuses_a_subset_given_in_the_env_config_in_one_line(capsys, tmp_path):
    out = tmp_path / "e"
    assert main(["eval", "--policy", "random", "--out", str(out), "episode_subset=[1,2]"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--episodes and --seed" in err and not out.exists()


def test_a_12_episode_eval_names_its_stratified_subset_in_results_and_table(tmp_path):
    out = tmp_path / "subset"
    argv = ["eval", "--policy", "random", "--episodes", "12", "--seed", "5", "--out", str(out), "--quiet",
            "geom_detail=low", "resolution=16"]  # fmt: skip
    assert main(argv) == 0
    result = json.loads((out / "results.json").read_text())
    shipped, _ = read_episode_set(TEST_V1)
    subset = list(stratified_subset("test-v1", 12, seed=5))
    assert result["subset"] == {"episodes": 12, "of": 420, "seed": 5, "indices": subset}
    rows = result["per_episode"]
    assert [(r["episode_id"], r["scene_id"], r["difficulty"]) for r in rows] == [
        (shipped[i].episode_id, shipped[i].scene_id, shipped[i].difficulty) for i in subset
    ]
    assert Counter(r["difficulty"] for r in rows) == {"easy": 4, "medium": 4, "hard": 4}
    assert len({r["scene_id"] for r in rows}) >= 3
    caption = (out / "table.md").read_text().splitlines()[0]
    assert "stratified subset: 12 of its 420 episodes" in caption and "seed 5" in caption
    assert result["weights"] is None and "UNVERIFIED" not in caption  # a named policy has no weights


def test_an_eval_of_unverified_weights_says_so_in_results_and_table(
    tmp_path, monkeypatch, capsys, unverifiable_weights
):
    from pipeline.checkpoints.files import ACCEPT_UNVERIFIED

    copy = unverifiable_weights  # garbled weights: nothing can tell without the checksum
    monkeypatch.setenv(ACCEPT_UNVERIFIED, "1")
    out = tmp_path / "e"
    argv = ["eval", "--checkpoint", str(copy), "--episodes", "1", "--actors", "1", "--out", str(out), "--quiet"]
    assert main(argv) == 0
    result = json.loads((out / "results.json").read_text())
    assert result["weights"]["verified"] is False
    assert result["weights"]["sha256"] == hashlib.sha256((copy / "model.safetensors").read_bytes()).hexdigest()
    first = (out / "table.md").read_text().splitlines()[0]
    assert "UNVERIFIED WEIGHTS" in first and ACCEPT_UNVERIFIED in first
    assert "UNVERIFIED WEIGHTS" in capsys.readouterr().out
