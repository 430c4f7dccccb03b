"""Actors on ImageNav's native vector env: the same stored episodes as on a SyncVectorEnv of single envs, the
oracle read from the env's info, and one batched policy forward that samples what per-world forwards would."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.actors.collect import CollectConfig, collect
from pipeline.actors.envs import env_entry, make_policy, make_vector_env
from pipeline.actors.policies import InfoOraclePolicy
from pipeline.checkpoints.files import save_checkpoint
from pipeline.checkpoints.policy import load_policy
from pipeline.config import ConfigError, load_config
from pipeline.store import RolloutDataset
from pipeline.training.loop import TrainConfig, build_agent

TASK = {"resolution": 64, "difficulty": "easy", "max_steps": 12, "layout": {"min_rooms": 2, "max_rooms": 3}}


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    """A randomly initialised ImageNav agent at 64 px: a stochastic policy with a GRU."""
    cfg = load_config(TrainConfig, overrides=["model.hidden_size=32"])
    root = tmp_path_factory.mktemp("ckpt")
    return save_checkpoint(root, 0, build_agent(cfg, 64), config={"augment": {"mode": "episodic"}})


def stored(root) -> list[dict]:
    """Every stored episode's metadata and fields, in seed order."""
    episodes = sorted(RolloutDataset.open(root).episodes(), key=lambda ep: int(ep.meta["seed_index"]))
    return [{"meta": ep.meta, **ep.data} for ep in episodes]


def play(tmp_path, name: str, policy: str, vector_env: str) -> list[dict]:
    cfg = CollectConfig(
        env="imagenav", policy=policy, episodes=5, actors=1, in_process=True, envs_per_actor=3,
        out=str(tmp_path / name), episodes_per_shard=5, env_config=TASK, formats=("mcap",), seed=4,
        vector_env=vector_env,
    )  # fmt: skip
    collect(cfg, show_progress=False)
    return stored(cfg.out)


@pytest.mark.parametrize("policy", ["oracle", "random", "checkpoint"])
def test_native_and_sync_actors_store_the_same_episodes(tmp_path, checkpoint, policy):
    spec = str(checkpoint) if policy == "checkpoint" else policy
    native, sync = play(tmp_path, "native", spec, "native"), play(tmp_path, "sync", spec, "sync")
    assert len(native) == len(sync) == 5
    for a, b in zip(native, sync, strict=True):
        assert {k: v for k, v in a["meta"].items() if k != "actor"} == {
            k: v for k, v in b["meta"].items() if k != "actor"
        }
        assert a.keys() == b.keys()
        for key in a:
            if key == "meta":
                continue
            if key in ("policy.log_prob", "policy.value"):  # one batched forward against three: float rounding
                np.testing.assert_allclose(a[key], b[key], atol=1e-5, err_msg=key)
            else:
                np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_the_oracle_comes_from_the_info_on_both_vector_envs():
    entry = env_entry("imagenav")
    for kind in ("native", "sync"):
        envs = make_vector_env(entry, TASK, 2, kind)
        try:
            policy = make_policy("oracle", entry, envs)
            assert isinstance(policy, InfoOraclePolicy)
            obs, infos = envs.reset(seed=[1, 2])
            out = policy.act(obs, [{"oracle_action": a} for a in infos["oracle_action"]])
            assert out.actions.tolist() == infos["oracle_action"].tolist() and not out.log_probs.any()
        finally:
            envs.close()
    with pytest.raises(ConfigError, match="vector_env"):
        CollectConfig(vector_env="async")


def test_one_batched_forward_samples_what_one_forward_per_world_does(checkpoint):
    """Three worlds in one forward against three policies of one world each, fed the same observations."""
    entry = env_entry("imagenav")
    envs = make_vector_env(entry, TASK, 3)
    try:
        space, act_space = envs.single_observation_space, envs.single_action_space
        batched = load_policy(checkpoint, space, act_space, 3)
        singles = [load_policy(checkpoint, space, act_space, 1) for _ in range(3)]
        for i in range(3):
            batched.reset(i, 10 + i, 20 + i)
            singles[i].reset(0, 10 + i, 20 + i)
        obs, _ = envs.reset(seed=[5, 6, 7])
        rng = np.random.default_rng(0)
        for _ in range(6):
            out = batched.act(obs, [{}] * 3)
            for i, single in enumerate(singles):
                one = single.act({k: v[i : i + 1] for k, v in obs.items()}, [{}])
                assert one.actions[0] == out.actions[i]
                np.testing.assert_allclose(one.log_probs[0], out.log_probs[i], atol=1e-5)
                np.testing.assert_allclose(one.values[0], out.values[i], atol=1e-5)
            obs, *_ = envs.step(rng.integers(1, 4, size=3))  # no STOP: every world keeps playing
    finally:
        envs.close()
