"""The fast acting path of the ImageNav agent: frames rendered at ``geom_detail: low`` in the calling thread give the
policy the inputs that full tessellation gives, within the stated tolerance, and the agent over the frozen network
acts the same batched over a vector env's worlds as one world at a time."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from pipeline.actors.collect import CollectConfig, collect
from pipeline.checkpoints.files import load_agent, save_checkpoint
from pipeline.envs.imagenav.actions import STOP
from pipeline.models.relpose import RelPoseNet
from pipeline.models.relpose_agent import RelPoseAgent
from pipeline.relpose.agent import ConfidentMemory, context_dim, fields_for, labelled_steps
from pipeline.relpose.confidence import ErrorModel
from pipeline.store import RolloutDataset

# The standard task's rules and view size, in small apartments and short episodes.
TASK = {"resolution": 64, "difficulty": "easy", "max_steps": 40, "layout": {"min_rooms": 2, "max_rooms": 3}}


def _oracle(out, detail: str) -> list:
    cfg = CollectConfig(env="imagenav", policy="oracle", episodes=4, actors=1, in_process=True, out=str(out),
                        formats=("mcap",), env_config={**TASK, "geom_detail": detail}, seed=3)  # fmt: skip
    collect(cfg, show_progress=False)
    ds = RolloutDataset.open(out)
    return sorted(
        ds.episodes(fields=[*fields_for("estimate"), "observation.state"]), key=lambda e: e.meta["seed_index"]
    )


@pytest.mark.parametrize(("given", "used"), [(None, "0"), ("2", "2")])
def test_navpipe_renders_in_the_calling_thread_unless_told_otherwise(given, used):
    env = {k: v for k, v in os.environ.items() if k != "LP_NUM_THREADS"}
    if given is not None:
        env["LP_NUM_THREADS"] = given
    code = "import os, pipeline; print(os.environ['LP_NUM_THREADS'])"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == used


def test_low_detail_frames_give_the_shipped_network_the_inputs_full_detail_gives(tmp_path):
    """The same oracle paths (same seeds) stored at both tessellations: the shipped network's estimate of the goal
    agrees to within 1 degree on 90% of the frames and 0.1 m of distance on 99%; the rare large bearing
    differences are a two-peaked distribution whose stronger peak flips (the tolerance in docs/BENCHMARKS.md)."""
    net, _ = load_agent("models/imagenav_relpose")
    full, low = _oracle(tmp_path / "full", "full"), _oracle(tmp_path / "low", "low")
    for a, b in zip(full, low, strict=True):
        np.testing.assert_array_equal(a.data["observation.state"], b.data["observation.state"])
    sf, sl = labelled_steps(net, full, 0.9), labelled_steps(net, low, 0.9)
    np.testing.assert_array_equal(sf.labels, sl.labels)
    n, k = net.columns, net.distance_bins
    bearing = [np.arctan2(s.context[:, n + k + 1], s.context[:, n + k]) for s in (sf, sl)]
    gap = np.degrees(np.abs((bearing[0] - bearing[1] + np.pi) % (2 * np.pi) - np.pi))
    distance = np.abs(sf.context[:, n + k + 2] - sl.context[:, n + k + 2]) * net.max_distance
    assert len(gap) > 60
    assert np.quantile(gap, 0.9) < 1.0 and np.quantile(distance, 0.99) < 0.1
    features = (sf.columns.float() - sl.columns.float()).abs().mean() / sf.columns.float().abs().mean()
    assert float(features) < 0.03


@pytest.mark.parametrize("confident", [False, True])
def test_the_agent_acts_the_same_batched_over_worlds_as_one_world_at_a_time(tmp_path, confident):
    """Sampled actions from each episode's own generator: three worlds in one forward store the same actions,
    fused goals and log-probs (to float rounding) as one world at a time, for the same seeds."""
    torch.manual_seed(0)
    net = RelPoseNet(image_size=64, dim=16, width=8, hidden=8, distance_bins=8)
    errors = ErrorModel((0.5,), (1.5,), ((1.0, 1.2), (0.2, 0.3)), ((0.5, 1.5), (0.2, 0.6)))
    memory = ConfidentMemory(errors) if confident else None
    agent = RelPoseAgent(dict(net.kwargs), context_dim(net, confident=confident), view_channels=4,
                         hidden=16, memory=memory.to_dict() if memory else None)  # fmt: skip
    agent.relpose.load_state_dict(net.state_dict())
    with torch.no_grad():
        agent.mlp[-1].bias[STOP] = -4.0  # seldom STOP: episodes long enough for the memory to matter
    ckpt = save_checkpoint(tmp_path / "agent", 0, agent, config={"memory": 0.9, "sample_actions": True})
    played = {}
    for worlds in (1, 3):
        out = tmp_path / f"worlds{worlds}"
        cfg = CollectConfig(env="imagenav", policy=str(ckpt), episodes=5, actors=1, in_process=True, out=str(out),
                            envs_per_actor=worlds, formats=("mcap",), env_config={**TASK, "geom_detail": "low"},
                            seed=7, episodes_per_shard=5)  # fmt: skip
        collect(cfg, show_progress=False)
        episodes = RolloutDataset.open(out).episodes(fields=["action", "policy.log_prob"])
        played[worlds] = sorted(episodes, key=lambda e: e.meta["seed_index"])
    for one, batched in zip(played[1], played[3], strict=True):
        np.testing.assert_array_equal(one.data["action"], batched.data["action"])
        np.testing.assert_allclose(one.data["policy.log_prob"], batched.data["policy.log_prob"], atol=1e-4)
    assert sum(len(e) for e in played[1]) > 60
