"""The trained models shipped under models/: small, loadable without pickle, carded, and able to act."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from pipeline.checkpoints.files import load_agent
from pipeline.checkpoints.policy import load_policy
from pipeline.envs.icemaze.env import IceMazeConfig, IceMazeEnv

ICEMAZE = Path(__file__).resolve().parents[1] / "models" / "icemaze"


def test_icemaze_model_is_small_pickle_free_and_carded():
    files = {p.name for p in ICEMAZE.iterdir()}
    assert {"meta.json", "model.safetensors", "README.md", "results.json"} <= files
    assert not [f for f in files if f.endswith((".pt", ".pth", ".pkl", ".bin"))], files  # nothing pickled
    assert sum(p.stat().st_size for p in ICEMAZE.iterdir()) <= 5 * 2**20
    card = (ICEMAZE / "README.md").read_text()
    assert "navpipe train" in card and "navpipe eval --checkpoint models/icemaze" in card
    summary = json.loads((ICEMAZE / "results.json").read_text())["summary"]
    assert {"sr/icy_left", "sr/icy_right", "sr/overall"} <= set(summary)


def test_icemaze_model_loads_and_acts_in_the_env():
    agent, ckpt = load_agent(ICEMAZE)
    env_config = ckpt.meta["config"]["env_config"]
    env = IceMazeEnv(IceMazeConfig(**env_config))
    try:
        obs, _ = env.reset(seed=0)
        policy = load_policy(ICEMAZE, env.observation_space, env.action_space, 1)
        policy.reset(0, seed=0)
        batched = {k: np.asarray(v)[None] for k, v in obs.items()}
        out = policy.act(batched, [{}])
        assert out.actions.shape == (1, 3) and np.isfinite(out.actions).all() and np.isfinite(out.log_probs).all()
        assert sum(p.numel() for p in agent.parameters()) > 0 and not any(
            torch.isnan(p).any() for p in agent.parameters()
        )
    finally:
        env.close()


MODELS = Path(__file__).resolve().parents[1] / "models"
IMAGENAV = MODELS / "imagenav_relpose"  # the relative-pose network and its controller (ImageNav-v1)
SHIPPED = MODELS / "imagenav"  # the learned agent over that network, BC + DAgger + PPO on the full task
IMAGENAV_V0 = MODELS / "imagenav_dagger_v0"  # the imitation agent of ImageNav-v0, kept as a baseline


@pytest.mark.parametrize(
    "folder,trained_by",
    [(IMAGENAV, "navpipe relpose"), (IMAGENAV_V0, "navpipe train"), (SHIPPED, "navpipe relpose-agent")],
)
def test_imagenav_models_are_small_pickle_free_and_carded(folder, trained_by):
    files = {p.name for p in folder.iterdir()}
    assert {"meta.json", "model.safetensors", "README.md", "results.json"} <= files
    assert not [f for f in files if f.endswith((".pt", ".pth", ".pkl", ".bin"))], files
    assert sum(p.stat().st_size for p in folder.iterdir()) <= 10 * 2**20  # a shipped model stays under 10 MiB
    card = (folder / "README.md").read_text()
    assert trained_by in card and f"navpipe eval --checkpoint models/{folder.name}" in card
    summary = json.loads((folder / "results.json").read_text())["summary"]
    assert {"sr/easy", "spl/easy", "sr/overall"} <= set(summary)


def test_the_imagenav_model_is_the_relpose_controller_and_acts_in_the_env():
    from pipeline.envs.imagenav.env import ImageNavEnv

    net, ckpt = load_agent(IMAGENAV)
    assert ckpt.meta["agent"] == "RelPoseNet" and net.kwargs["fusion"] == "correlation"
    env = ImageNavEnv({**ckpt.meta["config"]["env_config"], "split": "test"})
    try:
        obs, info = env.reset(seed=0)
        policy = load_policy(IMAGENAV, env.observation_space, env.action_space, 1)
        policy.reset(0, seed=0)
        out = policy.act({k: np.asarray(v)[None] for k, v in obs.items()}, [info])
        assert out.actions.shape == (1,) and 0 <= int(out.actions[0]) < 4 and np.isfinite(out.log_probs).all()
    finally:
        env.close()


def test_the_v0_imitation_agent_still_loads_and_acts():
    from pipeline.envs.imagenav.env import ImageNavEnv

    agent, ckpt = load_agent(IMAGENAV_V0)
    env = ImageNavEnv({**ckpt.meta["config"]["env_config"], "split": "test"})
    try:
        obs, _ = env.reset(seed=0)
        policy = load_policy(IMAGENAV_V0, env.observation_space, env.action_space, 1)
        policy.reset(0, seed=0)
        out = policy.act({k: np.asarray(v)[None] for k, v in obs.items()}, [{}])
        assert out.actions.shape == (1,) and 0 <= int(out.actions[0]) < 4 and np.isfinite(out.log_probs).all()
        assert agent.kwargs["goal_fusion"] in ("late", "mid")
    finally:
        env.close()


def test_navpipe_eval_plays_the_shipped_imagenav_model_on_other_episodes(tmp_path):
    """`navpipe eval --checkpoint models/imagenav_relpose protocol=training ... difficulty=medium`: under the training
    protocol trailing env fields change the evaluation's env (here an EASY-trained agent on MEDIUM episodes), and
    the result names them."""
    from pipeline.cli import main
    from pipeline.store import RolloutDataset

    out = tmp_path / "medium"
    code = main(["eval", "--checkpoint", str(IMAGENAV), "--episodes", "2", "--actors", "1", "--seed", "3",
                 "--out", str(out), "protocol=training", "difficulty=medium", "max_steps=5"])  # fmt: skip
    assert code == 0
    ds = RolloutDataset.open(out / "dataset")
    assert ds.manifest.env_config["difficulty"] == "medium" and ds.manifest.env_config["max_steps"] == 5
    assert json.loads((out / "results.json").read_text())["episodes"] == 2


def test_the_shipped_imagenav_model_is_the_learned_agent_and_acts_in_the_env():
    """models/imagenav: a RelPoseAgent with its frozen network inside, playing sampled actions (as PPO trained
    it), loaded without pickle from its own folder."""
    from pipeline.checkpoints.policy import load_policy
    from pipeline.envs.imagenav.env import ImageNavEnv
    from pipeline.models import RelPoseAgent

    agent, ckpt = load_agent(SHIPPED)
    assert type(agent) is RelPoseAgent and agent.critic is not None and ckpt.meta["config"]["sample_actions"]
    env = ImageNavEnv({"resolution": int(agent.kwargs["relpose"]["image_size"]), "split": "test"})
    try:
        obs, info = env.reset(seed=0)
        policy = load_policy(SHIPPED, env.observation_space, env.action_space, 1)
        policy.reset(0, 1, 0)
        out = policy.act({k: np.asarray(v)[None] for k, v in obs.items()}, [info])
        assert out.actions.shape == (1,) and 0 <= int(out.actions[0]) < 4 and np.isfinite(out.log_probs).all()
    finally:
        env.close()
