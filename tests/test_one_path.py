"""One way through the house: one DAgger schedule, one PPO epoch loop, one list of checkpointable classes, one
formula for the goal's bearing and distance."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.algos.configs import DaggerConfig


def test_every_dagger_loop_reads_one_schedule():
    """navpipe train's DAgger and relpose-agent's both take DaggerConfig: the episodes checkpoint k plays let
    the oracle act with max(beta_min, beta0 * decay**k), counted from checkpoint 0 in both."""
    from pipeline.training.config import TrainConfig
    from pipeline.training.relpose_agent import AgentConfig

    assert type(TrainConfig().dagger) is DaggerConfig and type(AgentConfig().dagger) is DaggerConfig
    agent = AgentConfig().dagger
    assert [agent.beta(k) for k in range(3)] == [0.5, 0.25, 0.125]  # checkpoints 0, 1, 2 play iterations 1, 2, 3


def test_the_ddp_learner_has_no_epoch_loop_of_its_own():
    from pipeline.algos.trainer import Learner
    from pipeline.training.ddp import DistributedLearner

    assert "update" in Learner.__dict__ and "update" not in DistributedLearner.__dict__
    assert {"_own_rollouts", "_step", "_batch_stats"} <= set(DistributedLearner.__dict__)


def test_one_list_of_checkpointable_classes():
    from pipeline.checkpoints import files
    from pipeline.models import AGENT_CLASSES, IceMazeAgent, ImageNavAgent, RelPoseAgent, RelPoseNet

    assert files._agent_classes() is AGENT_CLASSES
    assert set(AGENT_CLASSES.values()) == {ImageNavAgent, IceMazeAgent, RelPoseNet, RelPoseAgent}


def test_pair_labels_are_the_envs_goal_labels_to_the_bit():
    """The relative-pose labels of stored pose pairs are rules.goal_in_agent_frame's (Python's atan2 and
    hypot, which rules.py explains stored labels need), not a second numpy formula."""
    from pipeline.envs.imagenav.rules import goal_in_agent_frame
    from pipeline.relpose.geometry import relative_pose

    rng = np.random.default_rng(3)
    a = np.column_stack([rng.uniform(0, 10, 500), rng.uniform(0, 10, 500), rng.uniform(-np.pi, np.pi, 500)])
    b = np.column_stack([rng.uniform(0, 10, 500), rng.uniform(0, 10, 500), rng.uniform(-np.pi, np.pi, 500)])
    bearing, distance, _ = relative_pose(a, b)
    want_distance, want_bearing = goal_in_agent_frame(a, b)
    np.testing.assert_array_equal(bearing, want_bearing)
    np.testing.assert_array_equal(distance, want_distance)


def test_the_image_size_is_resolution_in_every_stage_config():
    """One name for a view's pixels: the env's, the relative-pose run's and the probe set's field is
    ``resolution``; a run config stored under the former relpose name still loads, and both names together are
    refused. A grid's metres per cell is ``cell_size``, never ``resolution``."""
    import dataclasses

    import pytest

    from pipeline.config import ConfigError, from_dict
    from pipeline.envs.imagenav.apartment import Apartment
    from pipeline.envs.imagenav.config import ImageNavConfig
    from pipeline.envs.imagenav.world_grids import WorldGrids
    from pipeline.training.relpose import RelPoseConfig
    from probes import ProbeJobConfig
    from probes.dataset import ProbeDataConfig

    for cls in (ImageNavConfig, RelPoseConfig, ProbeDataConfig):
        names = {f.name for f in dataclasses.fields(cls)}
        assert "resolution" in names and "image_size" not in names, cls
    assert "image_size" not in {f.name for f in dataclasses.fields(ProbeJobConfig)}
    assert from_dict(RelPoseConfig, {"image_size": 32}).resolution == 32  # a config stored before the rename
    with pytest.raises(ConfigError, match="former name of resolution"):
        from_dict(RelPoseConfig, {"image_size": 32, "resolution": 32})
    assert not hasattr(Apartment, "resolution") and hasattr(Apartment, "cell_size")
    assert WorldGrids(1, 0.05).cell_size == 0.05 and not hasattr(WorldGrids(1, 0.05), "resolution")


def test_the_controller_and_the_agent_dead_reckon_with_the_envs_motion():
    """The turn and step the goal memory integrates are the env's (its config, given through ``bind_env``), not
    copies; an env that slides along walls, where a blocked step moves by an amount no action tells, is refused;
    a stored controller config that copied the env's defaults still loads, another value is refused."""
    import math

    import pytest

    from pipeline.config import ConfigError, from_dict
    from pipeline.envs.imagenav.actions import MOVE_FORWARD, TURN_LEFT
    from pipeline.errors import NavpipeError
    from pipeline.relpose.controller import ControllerConfig, TruePosePolicy
    from pipeline.relpose.memory import GoalMemory, Motion

    assert Motion.of({}) == Motion(10.0, 0.25, False)
    motion = Motion.of({"turn_degrees": 15, "forward_step": 0.5, "slide": False})
    memory = GoalMemory(0.9, motion)
    memory.move(TURN_LEFT, False)
    memory.move(MOVE_FORWARD, False)
    memory.move(MOVE_FORWARD, True)  # blocked: stays put
    np.testing.assert_allclose(memory.pose, [0.5 * math.cos(math.radians(15)), 0.5 * math.sin(math.radians(15)),
                                             math.radians(15)])  # fmt: skip

    policy = TruePosePolicy(2)
    policy.bind_env({"turn_degrees": 15.0})
    assert all(c.memory.turn == math.radians(15) for c in policy.controllers)
    with pytest.raises(NavpipeError, match="slide=true"):
        policy.bind_env({"slide": True})
    TruePosePolicy(1, ControllerConfig(memory=0.0)).bind_env({"slide": True})  # no dead reckoning: fine

    stored = {"memory": 0.9, "turn_degrees": 10.0, "forward_step": 0.25}  # as shipped checkpoints' meta holds
    assert from_dict(ControllerConfig, stored) == ControllerConfig(memory=0.9)
    with pytest.raises(ConfigError, match="turn_degrees is no longer set here"):
        from_dict(ControllerConfig, {"turn_degrees": 15.0})


def test_the_actors_bind_a_policy_to_the_env_config_they_play():
    """``make_policy`` hands its env config to a named policy at once, and a checkpoint policy on loading."""
    from types import SimpleNamespace

    import pytest

    from pipeline.actors.envs import env_entry, make_policy
    from pipeline.actors.policies import CheckpointPolicy, register_checkpoint_loader
    from pipeline.errors import NavpipeError

    envs = SimpleNamespace(num_envs=1, single_observation_space=None, single_action_space=None)
    with pytest.raises(NavpipeError, match="slide=true"):
        make_policy("pose-controller", env_entry("imagenav"), envs, env_config={"slide": True})

    bound = []
    fake = SimpleNamespace(name="fake", version=0, bind_env=bound.append)
    register_checkpoint_loader(lambda *args: fake)
    try:
        policy = CheckpointPolicy(Path(__file__), None, None, 1, {"turn_degrees": 15.0})
        assert policy.policy is fake and bound == [{"turn_degrees": 15.0}]
    finally:
        register_checkpoint_loader(None)


def test_every_checkpointable_model_records_its_whole_signature():
    """``self.kwargs`` is the constructor's signature, bound once (defaults included), not a list typed beside
    it: every class a checkpoint holds records every argument, and rebuilding from the record gives the same
    parameters."""
    import inspect

    import torch

    from pipeline.models import AGENT_CLASSES

    small = {"RelPoseNet": {"image_size": 16, "dim": 8, "width": 8, "hidden": 8},
             "RelPoseAgent": {"relpose": {"image_size": 16, "dim": 8, "width": 8, "hidden": 8}, "context_dim": 5},
             "ImageNavAgent": {"hidden_size": 8}, "IceMazeAgent": {"hidden_size": 8}}  # fmt: skip
    for name, cls in AGENT_CLASSES.items():
        torch.manual_seed(0)
        model = cls(**small[name])
        params = list(inspect.signature(cls.__init__).parameters)[1:]
        assert list(model.kwargs) == params, name
        rebuilt = cls(**model.kwargs)
        assert {k: v.shape for k, v in rebuilt.state_dict().items()} == {
            k: v.shape for k, v in model.state_dict().items()
        }, name


def test_the_single_env_goes_through_the_worlds_grids(monkeypatch):
    """The single env is the vector env's world of N = 1: both build their info with one function
    (:func:`world_infos`, room labels from :class:`WorldGrids`) and keep scenes in one cache class; a scene's
    own labels are the grids' labels."""
    from pipeline.envs.imagenav import env as single
    from pipeline.envs.imagenav import vector
    from pipeline.envs.imagenav.env import ImageNavEnv, SceneCache
    from pipeline.envs.imagenav.vector import ImageNavVectorEnv

    calls = []

    def counted(module):
        real = module.world_infos

        def wrapper(grids, *args, **kwargs):
            calls.append((module.__name__, grids.num_worlds))
            return real(grids, *args, **kwargs)

        monkeypatch.setattr(module, "world_infos", wrapper)

    counted(single)
    counted(vector)
    config = {"resolution": 16, "max_steps": 5}
    env, venv = ImageNavEnv(config), ImageNavVectorEnv(2, config)
    try:
        _, info = env.reset(seed=3)
        env.step(0)
        venv.reset(seed=3)
        venv.step(np.zeros(2, np.int64))
        assert isinstance(env._scenes, SceneCache) and isinstance(venv._scenes, SceneCache)
        x, y, yaw = info["pose"]
        np.testing.assert_array_equal(env.scene.view_room_types(x, y, yaw), info["room_type"])
        np.testing.assert_array_equal(env.grids.view_room_types(info["pose"][None])[0], info["room_type"])
    finally:
        env.close()
        venv.close()
    assert ("pipeline.envs.imagenav.env", 1) in calls and ("pipeline.envs.imagenav.vector", 2) in calls


def test_the_synthetic_stand_in_is_an_env_that_plays_by_imagenavs_rules():
    """The render-free stand-in lives with the envs and takes its step, turn, success, reward and SPL from
    ImageNav's rules: every reward of an oracle episode is the rules' reward of its stored distances."""
    from pipeline.envs.imagenav import rules
    from pipeline.envs.synthetic import SyntheticConfig, SyntheticImageNavEnv

    for reward in ("dense", "sparse"):
        env = SyntheticImageNavEnv(SyntheticConfig(reward=reward, max_steps=80))
        _, info = env.reset(seed=5)
        done, rewards, expected = False, [], []
        while not done:
            before = info["geodesic_distance"]
            _, r, terminated, truncated, info = env.step(info["oracle_action"])
            done = terminated or truncated
            rewards.append(r)
            expected.append(rules.rewards(env.rules, np.array([info["success"]]), np.array([before]),
                                          np.array([info["geodesic_distance"]]))[0])  # fmt: skip
        assert info["success"] and info["spl"] > 0.9, reward
        np.testing.assert_array_equal(rewards, expected)
        assert env.rules.forward_step == 0.25 and env.rules.turn_degrees == 10.0


def test_train_eval_and_probe_refuse_bad_input_before_torch_loads():
    """A misspelled key or a bad value is refused from torch-free configs (``algos/configs.py``,
    ``checkpoints/folders.py``, ``probes/config.py``): the command exits 2 without having imported torch."""
    import subprocess
    import sys

    code = "import sys; from pipeline.cli import main; rc = main(sys.argv[1:]); print(rc, 'torch' in sys.modules)"
    cases = [
        ["train", "ppo.learning_rat=1e-4"],
        ["train", "ppo.learning_rate=-1"],
        ["eval", "--checkpoint", "models/imagenav", "max_steps=100"],  # a task field under the standard protocol
        ["probe", "--random-init", "probe.epochs=0"],
    ]
    for argv in cases:
        out = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True, timeout=120)
        assert out.stdout.split() == ["2", "False"], (argv, out.stdout, out.stderr[-500:])
