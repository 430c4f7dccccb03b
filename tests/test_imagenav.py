"""ImageNav env: determinism, difficulty bins, SR/SPL definitions, collisions, room labels, errors, API checks."""

import math

import gymnasium as gym
import numpy as np
import pytest

import pipeline  # noqa: F401  (registers the envs)
from pipeline.config import ConfigError
from pipeline.envs import IMAGENAV_ID
from pipeline.envs.imagenav.apartment import generate_apartment
from pipeline.envs.imagenav.env import (
    MOVE_FORWARD,
    ROOM_TYPES,
    STOP,
    TURN_LEFT,
    ImageNavConfig,
    ImageNavEnv,
    load_apartment,
    make_config,
)
from pipeline.envs.imagenav.episodes import DIFFICULTIES, EpisodeSpec, read_episode_set
from pipeline.envs.imagenav.scripted import GeodesicFollower, RandomWalker

SMALL = {"resolution": 16}


@pytest.fixture(scope="module")
def env():
    e = ImageNavEnv(SMALL)
    yield e
    e.close()


def _free_run(env: ImageNavEnv, scene_id: int, length: float):
    """A start (x, y) with a straight free run of ``length`` metres along +x, found on the navigable grid."""
    apt = load_apartment(env.config.scene_seed, scene_id, env.config.layout)
    nav = apt.navigable_grid(env.config.agent_radius)
    n = int(length / apt.cell_size) + 2
    rows, cols = np.nonzero(nav)
    for r, c in zip(rows, cols, strict=True):
        if c + n < nav.shape[1] and nav[r, c : c + n].all():
            x, y = apt.to_world(r, c)
            return float(x), float(y)
    raise AssertionError("no free straight run found")


def _episode(scene_id, start, goal, d0, split="train"):
    return EpisodeSpec("hand-made", scene_id, split, "easy", start, goal, d0, 0)


def test_vocabulary_has_eight_room_types():
    assert len(ROOM_TYPES) >= 8
    assert {"kitchen", "bedroom", "bathroom", "living_room", "dining_room", "office", "hallway"} <= set(ROOM_TYPES)


def test_same_seed_same_scene():
    a, b = generate_apartment(123), generate_apartment(123)
    assert a.geoms == b.geoms and a.rooms == b.rooms and a.doors == b.doors
    assert generate_apartment(124).geoms != a.geoms
    assert 3 <= len(a.rooms) <= 8


def test_scenes_have_typed_furniture():
    """Every room carries the signature furniture of its type (what makes a type recognisable)."""
    signature = {"kitchen": "stove", "bedroom": "bed", "bathroom": "toilet", "living_room": "sofa"}
    for scene_id in range(6):
        apt = load_apartment(0, scene_id, ImageNavConfig().layout)
        for room in apt.rooms:
            names = {item.name for item in apt.furniture if item.room == room.id}
            if room.type in signature:
                assert signature[room.type] in names, (scene_id, room.type, names)


def test_same_seed_same_episode_and_observation_bytes():
    e1, e2 = ImageNavEnv(SMALL), ImageNavEnv(SMALL)
    try:
        o1, i1 = e1.reset(seed=7)
        o2, i2 = e2.reset(seed=7)
        assert i1["episode_id"] == i2["episode_id"]
        assert o1["rgb"].tobytes() == o2["rgb"].tobytes() and o1["goal"].tobytes() == o2["goal"].tobytes()
        for action in [1, 2, 1, 3, 1, 1]:
            o1, *_ = e1.step(action)
            o2, *_ = e2.step(action)
            assert o1["rgb"].tobytes() == o2["rgb"].tobytes()
        o3, i3 = e1.reset(seed=8)
        assert i3["episode_id"] != i1["episode_id"]
    finally:
        e1.close()
        e2.close()


@pytest.mark.parametrize("difficulty", list(DIFFICULTIES))
def test_difficulty_bins_are_respected(env, difficulty):
    lo, hi = DIFFICULTIES[difficulty]
    for seed in range(5):
        _, info = env.reset(seed=seed, options={"difficulty": difficulty})
        assert info["difficulty"] == difficulty
        assert lo <= info["geodesic_start_distance"] <= hi
        assert info["geodesic_distance"] == pytest.approx(info["geodesic_start_distance"], abs=1e-3)


def test_success_and_spl_on_hand_made_trajectories(env):
    x, y = _free_run(env, 0, 3.0)
    goal = (x + 2.0, y, 0.0)
    ep = _episode(0, (x, y, 0.0), goal, 2.0)
    # Straight at the goal for 1.25 m, then STOP 0.75 m away: success, path 1.25 < d0 so SPL = 1.
    env.reset(options={"episode": ep})
    for _ in range(5):
        env.step(MOVE_FORWARD)
    _, reward, terminated, truncated, info = env.step(STOP)
    assert terminated and not truncated and info["success"]
    assert info["path_length"] == pytest.approx(1.25)
    assert info["spl"] == pytest.approx(1.0)
    # A detour: 2 m forward, turn around (18 x 10 deg), 1 m back: 3 m walked, success, SPL = d0 / 3.
    env.reset(options={"episode": ep})
    for _ in range(8):
        env.step(MOVE_FORWARD)
    for _ in range(18):
        env.step(TURN_LEFT)
    for _ in range(4):
        env.step(MOVE_FORWARD)
    _, reward, terminated, _, info = env.step(STOP)
    assert info["success"] and info["path_length"] == pytest.approx(3.0)
    assert info["spl"] == pytest.approx(2.0 / 3.0, rel=1e-6)
    assert reward == pytest.approx(2.5 - 0.01 - (info["geodesic_distance"] - 1.0), abs=0.06)
    # STOP right away, 2 m from the goal: failure, SPL 0, and the sparse reward is just the slack.
    sparse = ImageNavEnv({**SMALL, "reward": "sparse"})
    sparse.reset(options={"episode": ep})
    _, reward, terminated, _, info = sparse.step(STOP)
    assert terminated and not info["success"] and info["spl"] == 0.0
    assert reward == pytest.approx(-0.01)
    sparse.close()


def test_dense_reward_is_minus_geodesic_change(env):
    x, y = _free_run(env, 0, 3.0)
    env.reset(options={"episode": _episode(0, (x, y, 0.0), (x + 2.5, y, 0.0), 2.5)})
    before = env.geodesic(x, y)
    _, reward, *_, info = env.step(MOVE_FORWARD)
    assert reward == pytest.approx(-(info["geodesic_distance"] - before) - 0.01)
    assert info["geodesic_distance"] == pytest.approx(before - 0.25, abs=0.06)


def test_walking_into_a_wall_leaves_the_pose_unchanged(env):
    env.reset(seed=0)
    apt, nav = env.apartment, env.navigable
    rows, cols = np.nonzero(nav)
    # A navigable cell with a wall or furniture within one forward step along +x.
    for r, c in zip(rows, cols, strict=True):
        if c + 3 < nav.shape[1] and not nav[r, c + 3]:
            break
    x, y = (float(v) for v in apt.to_world(r, c))
    env.reset(options={"episode": _episode(env.episode.scene_id, (x, y, 0.0), env.episode.goal, 2.0)})
    _, _, _, _, info = env.step(MOVE_FORWARD)
    assert info["collided"]
    np.testing.assert_array_equal(info["pose"], [x, y, 0.0])
    assert info["path_length"] == 0.0


def test_sliding_option_moves_along_the_wall():
    env = ImageNavEnv({**SMALL, "slide": True})
    env.reset(seed=0)
    nav, apt = env.navigable, env.apartment
    rows, cols = np.nonzero(nav)
    for r, c in zip(rows, cols, strict=True):  # wall ahead (+x) but free to the side (+y)
        if c + 3 < nav.shape[1] and not nav[r, c + 3] and r + 6 < nav.shape[0] and nav[r : r + 6, c].all():
            break
    x, y = (float(v) for v in apt.to_world(r, c))
    yaw = math.radians(30)
    env.reset(options={"episode": _episode(env.episode.scene_id, (x, y, yaw), env.episode.goal, 2.0)})
    _, _, _, _, info = env.step(MOVE_FORWARD)
    assert info["collided"] and info["pose"][1] > y and info["pose"][0] == pytest.approx(x)
    env.close()


def test_room_label_is_the_room_the_view_looks_into(env):
    """Facing a doorway from one room, the centre view is labelled with the room beyond it."""
    env.reset(seed=0)
    apt = env.apartment
    for door in apt.doors:
        a, b = (apt.rooms[i] for i in door.rooms)
        if a.type == b.type:
            continue
        # Stand 1 m inside room a, on the line through the door centre, looking at the door.
        if door.horizontal:
            side = -1.0 if abs(a.y1 - door.coord) < 1e-6 else 1.0
            x, y, yaw = door.at, door.coord + side * 1.0, math.atan2(-side, 0.0)
        else:
            side = -1.0 if abs(a.x1 - door.coord) < 1e-6 else 1.0
            x, y, yaw = door.coord + side * 1.0, door.at, math.atan2(0.0, -side)
        if not env.is_free(x, y):
            continue
        env.reset(options={"episode": _episode(env.episode.scene_id, (x, y, yaw), env.episode.goal, 2.0)})
        _, _, _, _, info = env.step(TURN_LEFT)
        env.reset(options={"episode": _episode(env.episode.scene_id, (x, y, yaw), env.episode.goal, 2.0)})
        labels = env.scene.view_room_types(x, y, yaw)
        assert ROOM_TYPES[labels[0]] == b.type  # through the doorway
        assert apt.room_at(x, y) == a.id
        return
    pytest.skip("scene 0 has no doorway between rooms of different types")


def test_start_distance_band_replaces_the_difficulty_and_labels_by_bin():
    e = ImageNavEnv({**SMALL, "difficulty": "easy", "start_distance": [0.5, 2.0], "layout": {"max_rooms": 3}})
    labels = set()
    for seed in range(12):
        _, info = e.reset(seed=seed)
        d = info["geodesic_start_distance"]
        assert 0.5 - 1e-3 <= d <= 2.0 + 1e-3
        assert info["difficulty"] == ("near" if d < DIFFICULTIES["easy"][0] else "easy")
        labels.add(info["difficulty"])
    e.close()
    assert labels == {"near", "easy"}  # both sides of 1.5 m were drawn


@pytest.mark.parametrize("band", [[2.0, 1.0], [1.0], [-1.0, 2.0]])
def test_bad_start_distance_band_is_refused(band):
    with pytest.raises(ConfigError, match="start_distance"):
        ImageNavConfig(start_distance=band)


@pytest.mark.parametrize(
    "overrides, field",
    [
        ({"agent_radius": -0.1}, "agent_radius"),
        ({"difficulty": "extreme"}, "difficulty"),
        ({"resolution": 0}, "resolution"),
        ({"reward": "shaped"}, "reward"),
        ({"layout": {"min_rooms": 5, "max_rooms": 3}}, "min_rooms"),
        ({"no_such_key": 1}, "no_such_key"),
    ],
)
def test_bad_config_values_get_clear_errors(overrides, field):
    with pytest.raises(ConfigError, match=field):
        ImageNavEnv(overrides)


def test_check_env_passes():
    from gymnasium.utils.env_checker import check_env

    env = gym.make(IMAGENAV_ID, config=SMALL)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("vector", ["sync", "async"])
def test_vector_envs(vector):
    # "pipeline:" makes a spawned worker import the package (and so register the env) before making it.
    fns = [lambda: gym.make(f"pipeline:{IMAGENAV_ID}", config=SMALL) for _ in range(2)]
    venv = gym.vector.SyncVectorEnv(fns) if vector == "sync" else gym.vector.AsyncVectorEnv(fns, context="spawn")
    obs, info = venv.reset(seed=3)
    assert obs["rgb"].shape == (2, 4, 16, 16, 3) and obs["goal"].dtype == np.uint8
    for _ in range(3):
        obs, reward, terminated, truncated, info = venv.step(np.array([1, 2]))
    assert reward.shape == (2,) and info["room_type"].shape == (2, 4)
    venv.close()


def test_truncation_at_max_steps():
    env = ImageNavEnv({**SMALL, "max_steps": 5})
    env.reset(seed=1)
    for t in range(5):
        _, _, terminated, truncated, _ = env.step(TURN_LEFT)
        assert not terminated and truncated == (t == 4)
    env.close()


def test_oracle_on_test_episodes():
    """A quick slice of the shipped test set (the whole set runs in the slow test below)."""
    env = ImageNavEnv({**SMALL, "split": "test", "episode_set": "test-v1"})
    episodes, _ = read_episode_set("pipeline/data/imagenav_test_v1.json.gz")
    results = _run_oracle(env, [e for e in episodes if e.episode_id.endswith(("-000", "-001"))][:24])
    env.close()
    for difficulty, (sr, spl) in results.items():
        assert sr >= 0.95 and spl >= 0.85, (difficulty, sr, spl)


@pytest.mark.slow
def test_oracle_on_the_whole_test_set():
    env = ImageNavEnv({**SMALL, "split": "test", "episode_set": "test-v1"})
    episodes, _ = read_episode_set("pipeline/data/imagenav_test_v1.json.gz")
    results = _run_oracle(env, episodes)
    env.close()
    for difficulty, (sr, spl) in results.items():
        assert sr >= 0.95 and spl >= 0.85, (difficulty, sr, spl)


def _run_oracle(env, episodes):
    policy = GeodesicFollower(env)
    by_difficulty: dict[str, list] = {}
    for ep in episodes:
        env.reset(options={"episode": ep})
        done = False
        while not done:
            _, _, terminated, truncated, info = env.step(policy.act())
            done = terminated or truncated
        by_difficulty.setdefault(ep.difficulty, []).append((info["success"], info["spl"]))
    return {d: tuple(np.mean(v, axis=0)) for d, v in by_difficulty.items()}


def test_random_policy_is_seeded():
    a, b = RandomWalker(seed=1), RandomWalker(seed=1)
    assert [a.act() for _ in range(20)] == [b.act() for _ in range(20)]
    assert RandomWalker().log_prob(0) == pytest.approx(math.log(0.25))


def test_shipped_episode_set_matches_the_generator():
    from pipeline.envs.imagenav.episode_sets import generate_episode_set

    shipped, meta = read_episode_set("pipeline/data/imagenav_test_v1.json.gz")
    config = ImageNavConfig(num_test_scenes=1)  # only the first test scene, to stay fast
    regenerated = generate_episode_set(config, "test", meta["per_difficulty"], meta["seed"])
    assert regenerated == [e for e in shipped if e.scene_id == config.num_train_scenes]


def test_episode_set_with_another_config_is_refused():
    with pytest.raises(ConfigError, match="agent_radius"):
        ImageNavEnv({**SMALL, "split": "test", "episode_set": "test-v1", "agent_radius": 0.25})


def test_topdown_map_colours_rooms_by_type(env):
    from pipeline.envs.imagenav.rooms import MAP_COLOURS
    from pipeline.envs.imagenav.topdown import topdown_raster

    env.reset(seed=0)
    apt = env.apartment
    image = topdown_raster(apt)
    assert image.shape == (*apt.shape, 3) and image.dtype == np.uint8
    room = apt.rooms[0]
    r, c = apt.to_cell(room.x0 + 0.1, room.y0 + 0.1)  # a corner cell: wall-adjacent floor, no furniture there
    r, c = apt.to_cell(room.x0 + 0.08, room.y1 - 0.08)
    colour = (np.array(MAP_COLOURS[room.type]) * 255).astype(np.uint8)
    assert (image[apt.room_grid == room.id] == colour).all(axis=1).mean() > 0.4
    assert (image[apt.wall_grid] == 40).all()


def test_geodesic_field_of_a_pocket_smaller_than_the_start_circle():
    """A goal in a navigable pocket of a few cells (seen in scene_split v2's 2000 apartments): fast marching has
    no level set to start from there, so the pocket's distances are the straight-line ones."""
    from pipeline.envs.imagenav.geodesic import GeodesicField

    grid = np.zeros((20, 20), bool)
    grid[5:7, 5:7] = True  # a 2x2 pocket
    grid[10:18, 2:18] = True  # a room elsewhere, not reachable from the pocket
    field = GeodesicField(grid, (0.3, 0.3), 0.05)
    assert field(0.3, 0.3) == pytest.approx(np.hypot(0.025, 0.025), abs=1e-9)
    assert np.isfinite(field.distance[grid[:, :] & (np.arange(20)[:, None] < 8)]).all()
    assert np.isinf(field.distance[12, 10])


def test_fields_added_later_leave_the_resolved_config_at_their_old_meaning():
    """scene_split and renderer came after datasets were written: at v1 / gl a resolved config is what it was
    before (so an old dataset's compatibility hash still matches), and other values are kept."""
    from pipeline.actors.envs import env_entry, resolve_env_config

    entry = env_entry("imagenav")
    plain = resolve_env_config(entry, {"resolution": 64}, "train")
    assert not {"scene_split", "renderer", "geom_detail"} & plain.keys() and plain["resolution"] == 64
    assert resolve_env_config(entry, {"scene_split": "v2"}, "train")["scene_split"] == "v2"
    assert resolve_env_config(entry, {"geom_detail": "low"}, "train")["geom_detail"] == "low"
    assert make_config(plain).scene_split == "v1" and make_config(plain).renderer == "gl"
    assert make_config(plain).geom_detail == "full"


def test_low_geom_detail_renders_nearly_the_same_panoramas():
    """Coarser tessellation of boxes and cylinders (GL only): the same episode, nearly the same pixels."""
    envs = {d: ImageNavEnv({"resolution": 64, "geom_detail": d, "layout": {"max_rooms": 3}}) for d in ("full", "low")}
    try:
        obs = {d: env.reset(seed=3)[0] for d, env in envs.items()}
        diffs = [np.abs(obs["full"]["rgb"].astype(int) - obs["low"]["rgb"].astype(int))]
        for action in (2, 2, 1, 3, 1):
            steps = {d: env.step(action)[0] for d, env in envs.items()}
            diffs.append(np.abs(steps["full"]["rgb"].astype(int) - steps["low"]["rgb"].astype(int)))
        diff = np.stack(diffs)
        assert diff.mean() < 1.0 and (diff.max(-1) > 32).mean() < 0.02, (diff.mean(), (diff.max(-1) > 32).mean())
        assert diff.any()  # it is another tessellation, not the same one
    finally:
        for env in envs.values():
            env.close()
    with pytest.raises(ConfigError, match="geom_detail"):
        make_config({"geom_detail": "ultra"})
