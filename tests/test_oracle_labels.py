"""The free dense labels every ImageNav step stores: the oracle's action and the goal's distance and bearing."""

from __future__ import annotations

import math

import numpy as np
from test_store import make_dataset  # tests/ is on sys.path (rootdir conftest, no package)

from pipeline.envs.imagenav import ImageNavEnv
from pipeline.envs.imagenav.scripted import GeodesicFollower, RandomWalker
from pipeline.store import validate_dataset


def test_oracle_action_is_the_followers_action_at_every_step_of_any_policy():
    """Labels come from the follower at the current pose even while another policy (a random walker) acts."""
    env = ImageNavEnv({"resolution": 16, "difficulty": "easy", "layout": {"max_rooms": 3}})
    follower, walker = GeodesicFollower(env), RandomWalker(seed=3, probs=(0.02, 0.5, 0.24, 0.24))
    try:
        checked = 0
        for seed in range(3):
            _, info = env.reset(seed=seed)
            done = False
            while not done:
                assert info["oracle_action"] == follower.act()
                x, y, yaw = info["pose"]
                gx, gy = info["goal_pose"][:2]
                assert math.isclose(info["goal_distance"], math.hypot(gx - x, gy - y), rel_tol=1e-9)
                turn = info["goal_bearing"]
                assert -math.pi <= turn < math.pi
                assert math.isclose(math.cos(yaw + turn), (gx - x) / info["goal_distance"], abs_tol=1e-9)
                _, _, terminated, truncated, info = env.step(walker.act())
                done, checked = terminated or truncated, checked + 1
        assert checked > 10
    finally:
        env.close()


def test_labels_are_stored_in_both_formats_and_validate(tmp_path):
    ds = make_dataset(tmp_path / "ds", episodes=2)
    for name in ("info.oracle_action", "info.goal_distance", "info.goal_bearing"):
        assert name in ds.schema.names
    lerobot, mcap = list(ds.episodes(format="lerobot")), list(ds.episodes(format="mcap"))
    for a, b in zip(lerobot, mcap, strict=True):
        assert np.array_equal(a.data["info.oracle_action"], b.data["info.oracle_action"])
        assert set(np.unique(a.data["info.oracle_action"])) <= {0, 1, 2, 3}
    assert validate_dataset(ds.root).ok
