"""val-v1, the validation twin of test-v1: other scenes, the same rules and mix, played by `protocol=validation`."""

from __future__ import annotations

from collections import Counter

import pytest

from pipeline.config import ConfigError
from pipeline.envs.imagenav import benchmark
from pipeline.envs.imagenav.config import SCENE_SPLITS, ImageNavConfig
from pipeline.envs.imagenav.env import ImageNavEnv, read_episode_set, resolve_episode_set


def _episodes(name: str):
    episodes, meta = read_episode_set(resolve_episode_set(name))
    return episodes, meta


def test_val_v1_shares_no_scene_with_test_v1_or_any_training_split():
    val, val_meta = _episodes("val-v1")
    test, _ = _episodes("test-v1")
    val_scenes = {e.scene_id for e in val}
    assert val_scenes == set(ImageNavConfig().scene_ids("val")) == set(val_meta["scene_ids"])
    assert not val_scenes & {e.scene_id for e in test}
    for version in SCENE_SPLITS:
        training = set(ImageNavConfig(scene_split=version).scene_ids("train"))
        assert not val_scenes & training, version
    assert {e.split for e in val} == {"val"}


def test_val_v1_has_test_v1s_size_layout_and_difficulty_mix():
    val, val_meta = _episodes("val-v1")
    test, test_meta = _episodes("test-v1")
    assert len(val) == len(test) == 420
    assert Counter(e.difficulty for e in val) == Counter(e.difficulty for e in test)
    assert val_meta["layout"] == test_meta["layout"] and val_meta["per_difficulty"] == test_meta["per_difficulty"]
    assert {e.episode_id for e in val}.isdisjoint(e.episode_id for e in test)


def test_the_validation_protocol_plays_val_v1_under_the_standard_rules():
    run = {"resolution": 32, "max_steps": 100, "difficulty": "easy", "geom_detail": "low"}
    played = benchmark.standard_env_config(run, benchmark.VALIDATION_SET)
    standard = benchmark.standard_env_config(run)
    assert played["episode_set"] == "val-v1" and played["split"] == "val"
    assert {k: v for k, v in played.items() if k not in ("episode_set", "split")} == {
        k: v for k, v in standard.items() if k not in ("episode_set", "split")
    }
    env = ImageNavEnv(played)
    _, info = env.reset(seed=0, options={"episode_index": 3})
    assert info["episode_id"] == _episodes("val-v1")[0][3].episode_id
    env.close()


def test_too_many_training_scenes_to_leave_the_validation_block_alone_are_refused():
    with pytest.raises(ConfigError, match="validation scenes"):
        ImageNavConfig(num_train_scenes=99_000, num_test_scenes=14, scene_split="v2")
