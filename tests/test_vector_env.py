"""The native ImageNav vector env against Gymnasium's vector API and against a SyncVectorEnv of single envs:
spaces, seeding, autoreset, and the same episodes, rewards, info and images step by step."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

import pipeline  # noqa: F401  (registers the envs)
from pipeline.config import ConfigError
from pipeline.envs import IMAGENAV_ID
from pipeline.envs.imagenav.actions import STOP
from pipeline.envs.imagenav.vector import ImageNavVectorEnv
from pipeline.envs.warp_rendering import warp_available

SMALL = {"resolution": 16}
needs_warp = pytest.mark.skipif(not warp_available(), reason="mujoco-warp / warp-lang not importable")


def _native(num_envs: int, config: dict, **kwargs) -> ImageNavVectorEnv:
    return gym.make_vec(IMAGENAV_ID, num_envs, vectorization_mode="vector_entry_point", config=config, **kwargs)


def _sync(num_envs: int, config: dict) -> gym.vector.SyncVectorEnv:
    return gym.vector.SyncVectorEnv([lambda: gym.make(IMAGENAV_ID, config=config) for _ in range(num_envs)])


def _assert_same_info(native: dict, sync: dict) -> None:
    assert set(native) == set(sync), set(native) ^ set(sync)
    for key, value in sync.items():
        if value.dtype == object:
            assert list(native[key]) == list(value), key
        else:
            assert native[key].dtype == value.dtype, (key, native[key].dtype, value.dtype)
            np.testing.assert_array_equal(native[key], value, err_msg=key)


def _play_both(config: dict, num_envs: int, steps: int, seed: int) -> int:
    """Step both vector envs with the same random actions; every output must be equal. Returns episodes ended."""
    native, sync = _native(num_envs, config), _sync(num_envs, config)
    (obs_n, info_n), (obs_s, info_s) = native.reset(seed=seed), sync.reset(seed=seed)
    _assert_same_info(info_n, info_s)
    for key in ("rgb", "goal"):
        np.testing.assert_array_equal(obs_n[key], obs_s[key])
    rng, ended = np.random.default_rng(seed), 0
    for _ in range(steps):
        actions = rng.choice(4, size=num_envs, p=[0.05, 0.55, 0.2, 0.2])
        out_n, out_s = native.step(actions), sync.step(actions)
        for key in ("rgb", "goal"):
            np.testing.assert_array_equal(out_n[0][key], out_s[0][key])
        for j in (1, 2, 3):
            np.testing.assert_array_equal(out_n[j], out_s[j])
        _assert_same_info(out_n[4], out_s[4])
        ended += int(out_n[2].sum() + out_n[3].sum())
    native.close()
    sync.close()
    return ended


def test_spaces_and_metadata_follow_the_vector_api():
    envs = _native(3, SMALL)
    single = gym.make(IMAGENAV_ID, config=SMALL)
    assert isinstance(envs.unwrapped, ImageNavVectorEnv) and envs.num_envs == 3
    assert envs.single_observation_space == single.observation_space
    assert envs.observation_space == batch_space(single.observation_space, 3)
    assert envs.action_space == batch_space(single.action_space, 3)
    assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    obs, info = envs.reset(seed=0)
    assert envs.observation_space.contains(obs)
    assert obs["rgb"].shape == (3, 4, 16, 16, 3) and obs["rgb"].dtype == np.uint8
    assert info["_pose"].all() and info["pose"].shape == (3, 3)
    envs.close()
    single.close()


def test_same_episodes_rewards_info_and_images_as_single_envs():
    """Random walks with STOP: autoresets included, everything equal to a SyncVectorEnv, step by step."""
    assert _play_both({**SMALL, "reward": "dense"}, num_envs=3, steps=120, seed=5) >= 3


def test_same_as_single_envs_with_sliding_sparse_reward_and_the_test_set():
    config = {**SMALL, "slide": True, "reward": "sparse", "split": "test", "episode_set": "test-v1", "max_steps": 40}
    assert _play_both(config, num_envs=2, steps=90, seed=2) >= 2


def test_next_step_autoreset_starts_a_new_episode_on_the_following_step():
    envs = _native(2, SMALL)
    _, info = envs.reset(seed=1)
    first_ids = list(info["episode_id"])
    _, reward, terminated, _, info = envs.step(np.array([STOP, 1]))
    assert terminated.tolist() == [True, False] and info["steps"].tolist() == [1, 1]
    obs, reward, terminated, truncated, info = envs.step(np.array([1, 1]))  # world 0's action is ignored
    assert reward[0] == 0.0 and not terminated[0] and not truncated[0]
    assert info["steps"].tolist() == [0, 2] and info["episode_id"][0] != first_ids[0]
    assert info["episode_id"][1] == first_ids[1]
    envs.close()


def test_disabled_autoreset_resets_only_the_masked_worlds():
    envs = _native(3, SMALL, autoreset_mode="disabled")
    _, info = envs.reset(seed=4)
    before = info["pose"].copy()
    envs.step(np.array([1, STOP, 1]))
    with pytest.raises(RuntimeError, match="reset_mask"):
        envs.step(np.array([1, 1, 1]))
    mask = np.array([False, True, False])
    _, info = envs.reset(seed=[None, 99, None], options={"reset_mask": mask})
    assert info["_pose"].tolist() == mask.tolist() and info["steps"].tolist() == [1, 0, 1]
    assert not np.array_equal(info["pose"][0], before[0])  # world 0 kept the pose its step gave it
    envs.step(np.array([2, 2, 2]))
    envs.close()


def test_seeding_same_seed_same_episodes_other_seed_others():
    def episode_ids(seed):
        envs = _native(3, SMALL)
        obs, info = envs.reset(seed=seed)
        envs.close()
        return list(info["episode_id"]), obs["goal"]

    ids, goals = episode_ids(7)
    again, goals_again = episode_ids(7)
    assert ids == again and np.array_equal(goals, goals_again)
    assert episode_ids(8)[0] != ids
    assert len(set(ids)) == 3  # sub-env i is seeded with seed + i


def test_bad_input_names_the_fix():
    envs = _native(2, SMALL)
    envs.reset(seed=0)
    with pytest.raises(ValueError, match="MOVE_FORWARD"):
        envs.step(np.array([0, 7]))
    with pytest.raises(ValueError, match="seeds"):
        envs.reset(seed=[1, 2, 3])
    envs.close()
    with pytest.raises(ConfigError, match="same_step"):
        _native(2, SMALL, autoreset_mode="same_step")


@needs_warp
def test_warp_vector_env_matches_single_warp_envs_and_gives_tensors():
    import torch

    assert _play_both({**SMALL, "renderer": "warp"}, num_envs=3, steps=25, seed=3) >= 0
    envs = _native(2, {**SMALL, "renderer": "warp"}, tensors=True)
    obs, _ = envs.reset(seed=3)
    plain = _native(2, {**SMALL, "renderer": "warp"})
    ref, _ = plain.reset(seed=3)
    assert isinstance(obs["rgb"], torch.Tensor) and obs["rgb"].dtype == torch.uint8
    np.testing.assert_array_equal(obs["rgb"].numpy(), ref["rgb"])
    np.testing.assert_array_equal(obs["goal"].numpy(), ref["goal"])
    envs.close()
    plain.close()
