"""ImageNav's rules live in one module (pipeline/envs/imagenav/rules.py): the single env, the native vector env,
the scripted follower and the learner's reward recomputation all call it, so changing a rule changes all of them,
and a reward the learner recomputes from a stored episode is the env's own under any reward config."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import pipeline  # noqa: F401  (registers the envs)
from pipeline.actors.actor import ActorTask, play
from pipeline.actors.collect import _probe_schema
from pipeline.actors.envs import env_entry, resolve_env_config
from pipeline.algos.rewards import imagenav_rewards
from pipeline.envs import IMAGENAV_ID
from pipeline.envs.imagenav import rules
from pipeline.envs.imagenav.actions import MOVE_FORWARD, STOP
from pipeline.envs.imagenav.env import EpisodeSource, ImageNavEnv
from pipeline.envs.imagenav.scripted import GeodesicFollower
from pipeline.envs.imagenav.vector import ImageNavVectorEnv
from pipeline.store import Episode, RolloutDataset
from pipeline.store.manifest import config_hash

SMALL = {"resolution": 16, "difficulty": "easy", "layout": {"max_rooms": 3}}


def _vector(num_envs: int, config: dict) -> ImageNavVectorEnv:
    return gym.make_vec(IMAGENAV_ID, num_envs, vectorization_mode="vector_entry_point", config=config)


def test_one_reward_rule_pays_the_env_the_vector_env_and_the_learner(monkeypatch):
    """A changed reward rule reaches all three: nothing else computes ImageNav's reward."""
    original = rules.rewards
    monkeypatch.setattr(rules, "rewards", lambda *args, **kwargs: original(*args, **kwargs) + 100.0)
    env, vec = ImageNavEnv(SMALL), _vector(2, SMALL)
    try:
        env.reset(seed=0)
        _, reward, *_ = env.step(MOVE_FORWARD)
        assert reward > 90.0
        vec.reset(seed=0)
        _, rewards, *_ = vec.step(np.array([MOVE_FORWARD, STOP]))
        assert (rewards > 90.0).all()
    finally:
        env.close()
        vec.close()
    episode = Episode(
        data={"info.success": np.array([[False]]), "info.geodesic_distance": np.array([[2.0]])},
        meta={"steps": 1, "final_info": {"success": False, "geodesic_distance": 1.75}},
    )
    assert imagenav_rewards(episode, "dense", {})[0] > 90.0


def test_one_follower_rule_labels_both_envs_and_drives_the_scripted_follower(monkeypatch):
    monkeypatch.setattr(rules, "follower_actions", lambda grids, pose, cfg, stop_distance=None: np.full(len(pose), 3))
    env, vec = ImageNavEnv(SMALL), _vector(3, SMALL)
    try:
        _, info = env.reset(seed=1)
        assert info["oracle_action"] == 3 and GeodesicFollower(env).act() == 3
        _, info = vec.reset(seed=1)
        assert info["oracle_action"].tolist() == [3, 3, 3]
    finally:
        env.close()
        vec.close()


def test_one_collision_rule_blocks_both_envs(monkeypatch):
    """With every segment blocked, a forward step collides and leaves the pose, in either env."""
    monkeypatch.setattr(rules, "segment_free", lambda grids, x0, y0, x1, y1, w: np.zeros(len(x0), bool))
    env, vec = ImageNavEnv(SMALL), _vector(2, SMALL)
    try:
        _, before = env.reset(seed=2)
        *_, info = env.step(MOVE_FORWARD)
        assert info["collided"] and np.array_equal(info["pose"], before["pose"])
        _, before = vec.reset(seed=2)
        *_, info = vec.step(np.array([MOVE_FORWARD, MOVE_FORWARD]))
        assert info["collided"].all() and np.array_equal(info["pose"], before["pose"])
    finally:
        env.close()
        vec.close()


def test_both_envs_draw_episodes_through_the_public_episode_source(monkeypatch):
    """The vector env's worlds draw with :class:`EpisodeSource` (no reach into the single env's privates) and
    draw exactly what single envs seeded the same way draw."""
    calls = []
    original = EpisodeSource.next

    def counted(self, options, rng):
        calls.append(self)
        return original(self, options, rng)

    monkeypatch.setattr(EpisodeSource, "next", counted)
    vec = _vector(3, SMALL)
    _, info = vec.reset(seed=4)
    vec.close()
    assert len(calls) == 3 and len({id(source) for source in calls}) == 3
    singles = []
    for i in range(3):
        env = ImageNavEnv(SMALL)
        singles.append(env.reset(seed=4 + i)[1]["episode_id"])
        env.close()
    assert len(calls) == 6 and list(info["episode_id"]) == singles
    assert not hasattr(ImageNavEnv, "_next_episode")


@pytest.fixture(scope="module")
def stored_oracle_episodes(tmp_path_factory):
    """Episodes the actor loop played (native vector env, oracle policy) under a non-default reward config,
    read back from the store, with the resolved env config the learner gets."""
    entry = env_entry("imagenav")
    values = {**SMALL, "max_steps": 60, "success_reward": 4.0, "slack_reward": -0.2, "split": "train"}
    env_config = resolve_env_config(entry, values, "train")
    root = tmp_path_factory.mktemp("rules") / "ds"
    ds = RolloutDataset.open_for_append(root, entry.gym_id, env_config, _probe_schema(entry, env_config))
    task = ActorTask(
        actor=0,
        env="imagenav",
        env_config=env_config,
        env_config_hash=config_hash(env_config),
        policy="oracle",
        root=str(root),
        formats=("mcap",),
        seed=0,
        first_index=0,
        episodes=2,
        num_envs=2,
        episodes_per_shard=2,
    )
    play(task)
    return list(ds.refresh().episodes()), env_config


def test_learner_recomputes_the_envs_reward_under_a_non_default_reward_config(stored_oracle_episodes):
    episodes, env_config = stored_oracle_episodes
    successes = 0
    for episode in episodes:
        stored = episode.data["next.reward"].reshape(-1)
        np.testing.assert_allclose(imagenav_rewards(episode, "dense", env_config), stored, atol=1e-5)
        success = episode.next_info("success").reshape(-1)
        sparse = imagenav_rewards(episode, "sparse", env_config)
        np.testing.assert_allclose(sparse, np.where(success, 3.8, -0.2), atol=1e-6)
        successes += int(success.any())
    assert successes >= 1  # the oracle reaches easy goals, so the success term is exercised


def test_rewards_follow_the_papers_equations_with_the_configs_constants():
    """Eq. 2 and 3 with ImageNavConfig's constants; a world that takes no action (NO_ACTION) neither ends nor is
    truncated, keeps its pose and earns nothing."""
    env = ImageNavEnv(SMALL)
    cfg = env.config
    success, before, after = np.array([True, False]), np.array([1.0, 3.0]), np.array([0.75, 3.25])
    dense = rules.rewards(cfg, success, before, after)
    np.testing.assert_allclose(dense, [2.5 - 0.01 + 0.25, -0.01 - 0.25])
    np.testing.assert_allclose(rules.rewards(cfg, success, before, after, kind="sparse"), [2.49, -0.01])
    acted = np.array([rules.NO_ACTION, STOP])
    outcome = rules.outcome(acted, np.array([0.5, 0.5]), np.array([500, 3]), cfg)
    assert outcome.terminated.tolist() == [False, True] and outcome.success.tolist() == [False, True]
    assert outcome.truncated.tolist() == [False, False]
    try:
        _, info = env.reset(seed=3)
        pose, distance = info["pose"][None], np.array([info["geodesic_distance"]])
        out = rules.step(env.grids, pose, distance, np.array([cfg.max_steps]), np.array([rules.NO_ACTION]), cfg)
        assert out.reward.tolist() == [0.0] and np.array_equal(out.pose, pose)
        assert not out.outcome.terminated[0] and not out.outcome.truncated[0]
    finally:
        env.close()
