"""The scripted reference policies: adapting reaches the goal >= 90% over both layouts, a fixed hallway
about half the time over random layouts. Slow: each episode is 30-80 steps of real physics."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.envs.icemaze import IceMazeEnv
from pipeline.envs.icemaze.scripted import AdaptiveHallwayPolicy, FixedHallwayPolicy, run_episode, steer

EPISODES = 30


@pytest.fixture(scope="module")
def env() -> IceMazeEnv:
    env = IceMazeEnv(render_images=False)  # the scripted policies steer by info["pose"], not by images
    yield env
    env.close()


def test_steer_turns_towards_walks_at_and_backs_up_to_targets():
    ahead = steer(np.array([0.0, 0.0, 0.0]), (2.0, 0.0), cruise=0.4)
    np.testing.assert_allclose(ahead, [0.4, 0.0, 0.0], atol=1e-6)
    left = steer(np.array([0.0, 0.0, 0.0]), (0.0, 2.0), cruise=0.4)
    assert left[0] == 0.0 and left[2] > 0.9
    behind = steer(np.array([0.0, 0.0, 0.0]), (-2.0, 0.1), cruise=0.4)
    assert behind[0] < -0.3


@pytest.mark.slow
def test_adaptive_policy_reaches_the_goal_in_both_layouts(env):
    policy = AdaptiveHallwayPolicy(env.layout)
    results = [
        run_episode(env, policy, seed, {"icy_hallway": icy})
        for seed in range(EPISODES // 2)
        for icy in ("left", "right")
    ]
    rate = np.mean([r.success for r in results])
    assert rate >= 0.9, [(r.seed, r.icy_hallway, r.termination) for r in results if not r.success]
    # When the nearer (right) hallway is icy it must turn back, which costs steps.
    steps = {
        icy: np.mean([r.steps for r in results if r.icy_hallway == icy and r.success]) for icy in ("left", "right")
    }
    assert steps["right"] > steps["left"] + 20


@pytest.mark.slow
def test_fixed_hallway_policy_succeeds_about_half_the_time(env):
    policy = FixedHallwayPolicy(env.layout, hallway="right")
    results = [run_episode(env, policy, seed) for seed in range(100, 100 + EPISODES)]
    rate = np.mean([r.success for r in results])
    # Its hallway is dry in a Binomial(30, 0.5) number of layouts: 99% of the time 27-73% (these seeds give 30%).
    assert 0.25 <= rate <= 0.75
    # It succeeds exactly when its hallway is dry, and otherwise ends stuck (or fallen) at the icy ramp.
    for r in results:
        assert r.success == (r.icy_hallway == "left"), (r.seed, r.icy_hallway, r.termination)
        if not r.success:
            assert r.termination in ("stuck", "fell")
