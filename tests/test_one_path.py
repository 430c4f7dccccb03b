"""One way through the house: one DAgger schedule, one PPO epoch loop, one list of checkpointable classes, one
formula for the goal's bearing and distance."""

from __future__ import annotations

import numpy as np

from pipeline.algos.imitation import DaggerConfig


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
