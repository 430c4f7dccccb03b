"""The relative-pose controller: given the true pose it reaches the goal in a tiny scene; its rules act as named."""

import math

import numpy as np

from pipeline.envs.imagenav.actions import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from pipeline.envs.imagenav.env import ImageNavEnv
from pipeline.relpose.controller import ControllerConfig, PoseController, TruePosePolicy
from pipeline.relpose.memory import Motion

TINY = {"resolution": 8, "difficulty": "easy", "max_steps": 60, "layout": {"min_rooms": 1, "max_rooms": 1}}


def test_the_controller_given_the_true_pose_reaches_the_goal_in_a_one_room_scene():
    env = ImageNavEnv(TINY)
    policy = TruePosePolicy(1)
    successes = 0
    for episode in range(6):
        obs, info = env.reset(seed=episode)
        policy.reset(0, episode)
        done = False
        while not done:
            batched = {k: np.asarray(v)[None] for k, v in obs.items()}
            action = int(policy.act(batched, [info]).actions[0])
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        successes += bool(info["success"])
    env.close()
    assert successes >= 5, successes  # one room: no detours, the straight line is the path


def test_the_rules_turn_toward_walk_stop_and_escape():
    c = PoseController(
        ControllerConfig(turn_threshold_deg=15, stop_distance=0.8, escape_turns=2, escape_steps=1, memory=0.0)
    )
    assert c.act(math.radians(40), 2.0, False) == TURN_LEFT
    assert c.act(math.radians(-40), 2.0, False) == TURN_RIGHT
    assert c.act(math.radians(5), 2.0, False) == MOVE_FORWARD
    # Blocked: turn away (the goal's side first), walk, then steer by the estimate again.
    assert [c.act(math.radians(5), 2.0, i == 0) for i in range(3)] == [TURN_LEFT, TURN_LEFT, MOVE_FORWARD]
    assert c.act(math.radians(-40), 2.0, False) == TURN_RIGHT
    assert c.act(0.0, 0.5, False) == STOP


def test_the_true_pose_controller_is_a_policy_collect_stores(tmp_path):
    from pipeline.actors.collect import CollectConfig, collect
    from pipeline.store import RolloutDataset

    out = tmp_path / "pose"
    cfg = CollectConfig(env="imagenav", policy="pose-controller", episodes=2, actors=1, in_process=True,
                        out=str(out), formats=("mcap",), env_config=TINY)  # fmt: skip
    collect(cfg, show_progress=False)
    ds = RolloutDataset.open(out)
    assert [r.policy for r in ds.shards()] == ["pose-controller"]
    assert sum(1 for _ in ds.episodes()) == 2


def test_memory_keeps_the_goal_through_a_bad_estimate_and_follows_the_agents_own_turns():
    c = PoseController(ControllerConfig(turn_threshold_deg=15, memory=0.9), Motion(turn_degrees=10, forward_step=0.25))
    assert c.act(math.radians(40), 2.0, False) == TURN_LEFT
    assert c.act(math.radians(30), 2.0, False) == TURN_LEFT  # the same goal, seen after the turn
    # One estimate pointing behind the agent does not turn it around: the fused goal is still ahead-left.
    assert c.act(math.radians(-170), 2.0, False) == TURN_LEFT
    # Dead reckoning: estimates that agree with the agent's own turns keep the fused goal where it was.
    c2 = PoseController(ControllerConfig(turn_threshold_deg=15, memory=0.9), Motion(turn_degrees=10))
    c2.act(math.radians(40), 2.0, False)  # turns left 10 degrees
    first = c2.memory.goal.copy()
    c2.act(math.radians(30), 2.0, False)  # the same goal, 10 degrees less to the left
    np.testing.assert_allclose(c2.memory.goal, first, atol=1e-9)
    np.testing.assert_allclose(first, [2 * math.cos(math.radians(40)), 2 * math.sin(math.radians(40))])
