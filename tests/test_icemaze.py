"""IceMaze env: gait tracking, the icy ramp, invisibility, layout swaps, termination, rewards,
config; the command filter, trunk-level feedback, the vectorised gait and images off."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import pipeline  # noqa: F401  (registers the envs)
from pipeline.config import ConfigError
from pipeline.envs import ICEMAZE_ID
from pipeline.envs.icemaze import IceMazeConfig, IceMazeEnv, rewards, robot
from pipeline.envs.icemaze.command_filter import CommandFilter
from pipeline.envs.icemaze.env import yaw_of

# Small sensors: these tests are about physics and rules, and rendering is most of a step's cost otherwise.
CHEAP = dict(rgb_height=12, rgb_width=16, depth_height=9, depth_width=16, lidar_channels=4, lidar_azimuths=36)
SOUTH = -math.pi / 2


@pytest.fixture(scope="module")
def env() -> IceMazeEnv:
    env = IceMazeEnv(**CHEAP)
    yield env
    env.close()


def walk(env: IceMazeEnv, command: list[float], steps: int, **reset_options) -> list[dict]:
    """Reset at ``start_pose`` (and layout), hold ``command`` for ``steps`` steps, return the infos (reset's first)."""
    _, info = env.reset(seed=0, options=reset_options)
    infos = [info]
    for _ in range(steps):
        _, _, terminated, truncated, info = env.step(np.array(command, dtype=np.float32))
        infos.append(info)
        if terminated or truncated:
            break
    return infos


# ------------------------------------------------------------------------------------------------------- gait
@pytest.mark.parametrize("vx", [0.2, 0.4, 0.6])
def test_gait_tracks_forward_speed_on_flat_ground(env, vx):
    # Bottom hall, facing east: 6 m of flat dry floor. The first 2 steps (1.5 s) are the gait spinning up.
    infos = walk(env, [vx, 0.0, 0.0], 7, start_pose=(0.6, 0.75, 0.0))
    poses = np.array([i["pose"] for i in infos])
    seconds = (len(poses) - 3) * env.config.control_dt
    heading = poses[2, 2]
    forward = (poses[-1, :2] - poses[2, :2]) @ [math.cos(heading), math.sin(heading)] / seconds
    assert forward == pytest.approx(vx, rel=0.2), f"commanded {vx} m/s, walked {forward:.3f} m/s"
    assert not any(i["fell"] for i in infos)
    up = env.data.xmat[env.model.body("robot").id].reshape(3, 3)[2, 2]
    assert up > math.cos(math.radians(10)), "body should stay upright (tilt < 10 degrees)"


@pytest.mark.parametrize("yaw_rate", [0.8, -0.8])
def test_gait_tracks_yaw_rate_in_sign_and_size(env, yaw_rate):
    infos = walk(env, [0.0, 0.0, yaw_rate], 5, start_pose=(3.0, 0.75, 0.0))
    yaws = np.unwrap([i["pose"][2] for i in infos])
    rate = (yaws[-1] - yaws[1]) / ((len(yaws) - 2) * env.config.control_dt)
    assert np.sign(rate) == np.sign(yaw_rate)
    assert 0.6 * abs(yaw_rate) < abs(rate) < 1.4 * abs(yaw_rate), f"commanded {yaw_rate}, turned {rate:.3f} rad/s"
    assert not infos[-1]["fell"]


# ------------------------------------------------------------------------------------------------------- ramps
RAMP_T = 16  # steps (12 s): a forward command must cross the dry ramp within this


def ramp_trial(env: IceMazeEnv, icy_hallway: str, steps: int) -> tuple[bool, list[dict]]:
    """Walk forward down the right hallway from above its ramp; whether the robot got past the ramp's far foot."""
    low, high = env.layout.ramp_span()
    x = env.layout.hallway_x["right"]
    infos = walk(env, [0.5, 0.0, 0.0], steps, icy_hallway=icy_hallway, start_pose=(x, high + 0.6, SOUTH))
    passed = any(i["pose"][1] < low - 0.2 for i in infos)
    return passed, infos


def test_dry_ramp_is_crossed_within_T_and_icy_ramp_not_in_3T(env):
    dry_passed, dry = ramp_trial(env, icy_hallway="left", steps=RAMP_T)
    assert dry_passed, f"dry ramp not crossed in {RAMP_T} steps; got to y={dry[-1]['pose'][1]:.2f}"
    assert not any(i["on_ice"] for i in dry)

    icy_passed, icy = ramp_trial(env, icy_hallway="right", steps=3 * RAMP_T)
    lowest = min(i["pose"][1] for i in icy)
    assert not icy_passed, f"the robot climbed the icy ramp (reached y={lowest:.2f})"
    assert lowest > env.layout.ramp_center_y, "it should not even reach the ridge"
    assert any(i["on_ice"] for i in icy)


def test_ramps_are_invisible_in_rgb():
    """Both ramps render with exactly the floor's pixels; only depth sees them (and not which one is icy)."""
    env = IceMazeEnv(rgb_height=120, rgb_width=160, render_mode="rgb_array")
    x = env.layout.hallway_x["right"]
    obs_icy, _ = env.reset(seed=0, options={"icy_hallway": "right", "start_pose": (x, 6.4, SOUTH)})
    top_icy = env.render()
    obs_dry, _ = env.reset(seed=0, options={"icy_hallway": "left", "start_pose": (x, 6.4, SOUTH)})
    np.testing.assert_array_equal(obs_icy["rgb"], obs_dry["rgb"])
    np.testing.assert_array_equal(top_icy, env.render())

    ramps = np.concatenate(list(env._ramp_geoms.values()))
    env.model.geom_group[ramps] = 3  # a group the renderer does not draw: the same scene without ramps
    hidden = env._camera_images()[0]
    top_hidden = env.render()
    env.close()

    np.testing.assert_array_equal(top_icy, top_hidden)  # from above, not one pixel differs
    floor = np.unique(hidden[-20:].reshape(-1, 3), axis=0)
    assert len(floor) == 1, "the floor in front of the robot should be one flat colour"
    changed = np.any(obs_icy["rgb"] != hidden, axis=-1)
    # The 2.6 cm ridge hides a sliver of the wall foot behind it; whatever the ramp covers is drawn in floor colour.
    assert changed.mean() < 0.03
    assert np.all(obs_icy["rgb"][changed] == floor[0])


# ------------------------------------------------------------------------------------------------------- layout
def test_icy_hallway_swaps_with_probability_half_and_is_reproducible():
    env = IceMazeEnv(**CHEAP)
    env.reset(seed=123)
    layouts = [env.reset()[1]["icy_hallway"] for _ in range(200)]
    swaps = np.mean([a != b for a, b in zip(layouts, layouts[1:], strict=False)])
    assert 0.4 < swaps < 0.6, f"swap frequency {swaps:.2f}"
    assert 0.35 < np.mean([h == "left" for h in layouts]) < 0.65

    other = IceMazeEnv(**CHEAP)
    by_seed = [env.reset(seed=s)[1]["icy_hallway"] for s in range(40)]
    assert by_seed == [other.reset(seed=s)[1]["icy_hallway"] for s in range(40)]
    other.close()
    assert 8 < by_seed.count("left") < 32

    env.reset(seed=5)
    again = [env.reset()[1]["icy_hallway"] for _ in range(20)]
    env.reset(seed=5)
    assert again == [env.reset()[1]["icy_hallway"] for _ in range(20)]

    for forced in ("left", "right"):
        assert env.reset(options={"icy_hallway": forced})[1]["icy_hallway"] == forced
    env.close()


def test_same_seed_same_episode():
    a, b = IceMazeEnv(**CHEAP), IceMazeEnv(**CHEAP)
    obs_a, _ = a.reset(seed=7)
    obs_b, _ = b.reset(seed=7)
    for _ in range(3):
        action = np.array([0.4, 0.1, 0.3], dtype=np.float32)
        obs_a, r_a, *_, info_a = a.step(action)
        obs_b, r_b, *_, info_b = b.step(action)
    for key in obs_a:
        np.testing.assert_array_equal(obs_a[key], obs_b[key])
    np.testing.assert_array_equal(info_a["pose"], info_b["pose"])
    assert r_a == r_b


# ------------------------------------------------------------------------------------------------------- rules
def test_no_motion_for_20_steps_terminates_as_stuck(env):
    # Facing the central block's wall in the top hall and walking into it.
    infos = walk(env, [0.4, 0.0, 0.0], 30, start_pose=(3.0, 6.9, SOUTH))
    assert infos[-1]["termination"] == "stuck"
    assert len(infos) - 1 == env.config.stuck_steps, "the 20th step without motion ends it, not later"
    assert all(i["termination"] == "" for i in infos[:-1])


def test_goal_terminates_and_time_limit_truncates():
    env = IceMazeEnv(**CHEAP, max_steps=3)
    gx, gy = env.layout.goal
    _, info = env.reset(seed=0, options={"start_pose": (gx - 0.9, gy, 0.0)})
    _, reward, terminated, truncated, info = env.step(np.array([0.6, 0.0, 0.0], dtype=np.float32))
    for _ in range(2):
        if terminated:
            break
        _, reward, terminated, truncated, info = env.step(np.array([0.6, 0.0, 0.0], dtype=np.float32))
    assert terminated and not truncated and info["termination"] == "goal"
    assert info["distance_to_goal"] <= env.config.goal_radius

    env.reset(seed=0)
    for _ in range(3):
        _, _, terminated, truncated, info = env.step(np.zeros(3, dtype=np.float32))
    assert truncated and not terminated and info["termination"] == "time_limit"
    assert set(info) == {"distance_to_goal", "on_ice", "moved", "icy_hallway", "fell", "termination", "pose"}
    env.close()


# ------------------------------------------------------------------------------------------------------- rewards
def test_sparse_reward_values():
    # Seed reward 1: +1 at the goal, -2 stationary, 0 otherwise.
    distances = [5.0, 4.5, 4.5, 4.6, 0.4]
    moved = [True, False, True, True]
    np.testing.assert_array_equal(rewards.sparse(distances, moved, goal_radius=0.5), [0, -2, 0, 1])
    np.testing.assert_array_equal(rewards.sparse([1.0, 0.3], [False], goal_radius=0.5), [1])


def test_progress_reward_values():
    # Seed reward 2: +1 if the distance decreased, -2 otherwise (equal counts as not decreased).
    np.testing.assert_array_equal(rewards.progress([5.0, 4.0, 4.0, 4.5, 3.0]), [1, -2, -2, 1])


def test_min_distance_reward_values():
    # Seed reward 3: +1 for a new minimum, -2 if the distance increased, 0 otherwise (e.g. recovering lost ground).
    np.testing.assert_array_equal(rewards.min_distance([5.0, 4.0, 4.5, 4.2, 4.2, 3.9, 3.9]), [1, -2, 0, 0, 1, 0])


def test_env_reward_matches_recomputation_from_info():
    for name in ("sparse", "progress", "min_distance"):
        env = IceMazeEnv(**CHEAP, reward=name)
        _, info = env.reset(seed=3)
        distances, moved, got = [info["distance_to_goal"]], [], []
        for action in ([0.5, 0, 0], [0, 0, 0], [-0.5, 0, 0.5], [0.5, 0, -0.5]):
            _, reward, _, _, info = env.step(np.array(action, dtype=np.float32))
            distances.append(info["distance_to_goal"])
            moved.append(info["moved"])
            got.append(reward)
        np.testing.assert_array_equal(got, rewards.seed_rewards(name, distances, moved, env.config.goal_radius))
        env.close()


# ------------------------------------------------------------------------------------------------------- config
@pytest.mark.parametrize(
    ("override", "field"),
    [
        ({"rgb_height": 0}, "rgb_height"),
        ({"control_dt": 0.7512}, "control_dt"),
        ({"reward": "dense"}, "reward"),
        ({"swap_probability": 1.5}, "swap_probability"),
        ({"ice_friction": 2.0}, "ice_friction"),
        ({"goal_radius": -1}, "goal_radius"),
        ({"max_steps": "many"}, "max_steps"),
        ({"no_such_key": 1}, "no_such_key"),
        ({"command_filter": "maybe"}, "command_filter"),
        ({"command_rate_limit": [1.0, 0.0, 2.0]}, "command_rate_limit"),
        ({"command_rate_limit": [1.0, 2.0]}, "command_rate_limit"),
        ({"command_time_constant": -0.1}, "command_time_constant"),
    ],
)
def test_bad_config_values_get_a_clear_error(override, field):
    with pytest.raises(ConfigError, match=field):
        IceMazeEnv(**override)


def test_config_from_dataclass_dict_and_overrides():
    assert IceMazeEnv(IceMazeConfig(max_steps=9), max_steps=11).config.max_steps == 11
    assert IceMazeEnv({"reward": "sparse"}).config.reward == "sparse"
    assert gym.make(ICEMAZE_ID, rgb_height=30).unwrapped.config.rgb_height == 30


# ------------------------------------------------------------------------------------------------------- API
def test_observation_matches_the_issue():
    env = IceMazeEnv()
    obs, info = env.reset(seed=0)
    assert obs["rgb"].shape == (60, 80, 3) and obs["rgb"].dtype == np.uint8
    assert obs["depth"].shape == (45, 80) and obs["depth"].dtype == np.float32
    assert obs["occupancy"].shape == (100, 100)
    grid = obs["occupancy"]
    assert (grid == 255).any() and (grid == 0).any() and (grid == 128).any()
    # The robot starts 0.75 m from the central block's wall, which it faces: occupied cells just ahead.
    assert (grid[40:50, 45:55] == 255).any()
    np.testing.assert_allclose(obs["goal_delta"], np.subtract(env.layout.goal, info["pose"][:2]), atol=1e-5)
    assert obs["imu"][6] == pytest.approx(yaw_of(env.data.qpos[3:7]), abs=1e-5)
    assert abs(obs["imu"][2] - 9.81) < 2.0, "standing still, the accelerometer reads gravity"
    assert 0.2 < obs["depth"].min() < 1.0
    env.close()


def test_passes_gymnasium_env_checker():
    for render_mode in (None, "rgb_array"):
        env = gym.make(ICEMAZE_ID, render_mode=render_mode).unwrapped
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            check_env(env, skip_render_check=False)
        env.close()


def test_sync_and_async_vector_envs():
    # The class, not the id: a fresh worker has not imported pipeline, so the id is not registered there.
    make = [lambda: IceMazeEnv(**CHEAP) for _ in range(2)]
    # This process has rendered already, and Mesa's EGL deadlocks in a forked child: start workers fresh.
    single = IceMazeEnv(**CHEAP)
    expected = [single.reset(seed=s)[1]["icy_hallway"] for s in (1, 2)]
    single.close()
    for vec in (gym.vector.SyncVectorEnv(make), gym.vector.AsyncVectorEnv(make, context="forkserver")):
        obs, info = vec.reset(seed=[1, 2])
        assert obs["rgb"].shape == (2, 12, 16, 3)
        obs, reward, terminated, truncated, info = vec.step(np.tile([0.3, 0.0, 0.0], (2, 1)).astype(np.float32))
        assert reward.shape == (2,) and info["pose"].shape == (2, 3)
        assert list(info["icy_hallway"]) == expected
        vec.close()


# ------------------------------------------------------------------------------------------------ command filter
TICK = 0.01  # s, one gait tick at the default 100 Hz
HOLD = np.full(75, TICK)  # the ticks of one 0.75 s control step


def default_filter() -> CommandFilter:
    cfg = IceMazeConfig()
    return CommandFilter(cfg.command_time_constant, np.array(cfg.command_rate_limit))


def settling_ticks(size: float, rate: float, tau: float, within: float) -> int:
    """Ticks a step of ``size`` takes to get within ``within * size``: the ramp at ``rate``, then the decay."""
    keep = math.exp(-TICK / tau)
    band = rate * TICK / (1 - keep)
    ramp = max(0, math.ceil((size - band) / (rate * TICK)))
    left = size - ramp * rate * TICK
    return ramp + max(0, math.ceil(math.log(within * size / left) / math.log(keep)))


def test_command_filter_step_rises_monotonically_within_rate_limit_and_settles_on_time():
    f = default_filter()
    target = robot.COMMAND_HIGH.copy()  # the largest step there is: standing to full speed in all three
    out = f.run(target, np.full(150, TICK))
    steps = np.diff(np.vstack([np.zeros(3), out]), axis=0)
    assert np.all(steps >= -1e-12), "a step response must rise monotonically"
    assert np.all(out <= target + 1e-12), "and never overshoot"
    assert np.all(np.abs(steps) <= f.rate_limit * TICK + 1e-12), "rate limit"
    for i in range(3):
        expected = settling_ticks(target[i], f.rate_limit[i], f.time_constant, within=0.05)
        inside = np.abs(out[:, i] - target[i]) <= 0.05 * target[i]
        assert int(np.argmax(inside)) + 1 == expected, f"component {i}: within 5% after {expected} ticks"
    # A full-speed forward step is ~94% there by the end of its own 0.75 s step, and within 2% after 1.5 s.
    assert out[74, 0] > 0.9 * target[0] and out[149, 0] > 0.98 * target[0]


def test_command_filter_small_steps_are_a_first_order_low_pass():
    f = default_filter()
    out = f.run(np.array([0.05, 0.0, 0.0]), HOLD)  # below the rate limit's reach: pure exponential
    t = np.arange(1, 76) * TICK
    np.testing.assert_allclose(out[:, 0], 0.05 * (1 - np.exp(-t / f.time_constant)), rtol=1e-9)


def test_command_filter_closed_form_matches_tick_by_tick_and_off_passes_through():
    rng = np.random.default_rng(0)
    fast, slow = default_filter(), default_filter()
    for _ in range(20):
        target = rng.uniform(robot.COMMAND_LOW, robot.COMMAND_HIGH)
        np.testing.assert_allclose(fast.run(target, HOLD), slow.run_reference(target, HOLD), atol=1e-12)
    off = CommandFilter(0.2, np.ones(3), enabled=False)
    np.testing.assert_array_equal(off.run(np.array([0.6, -0.3, 1.0]), HOLD)[0], [0.6, -0.3, 1.0])


def test_env_filters_commands_and_off_hands_them_straight_to_the_gait():
    step = np.array([0.6, 0.0, -1.0], dtype=np.float32)
    on, off = IceMazeEnv(**CHEAP, render_images=False), IceMazeEnv(**CHEAP, render_images=False, command_filter="off")
    for env in (on, off):
        env.reset(seed=0)
        env.step(step)
    expected = default_filter().run(step, HOLD)[-1]
    np.testing.assert_allclose(on.command_filter.value, expected)
    np.testing.assert_allclose(off.command_filter.value, step, rtol=1e-6)
    on.reset(seed=0)
    np.testing.assert_array_equal(on.command_filter.value, 0.0)  # a reset starts standing still again
    on.close()
    off.close()


def test_filtered_episode_is_deterministic_after_any_history():
    """Filter, gait and drift correction are all reset: an env that ran before replays a fresh env's episode."""
    rng = np.random.default_rng(1)
    actions = rng.normal([0.3, 0.0, 0.0], 0.5, size=(6, 3)).astype(np.float32)
    used, fresh = IceMazeEnv(**CHEAP), IceMazeEnv(**CHEAP)
    used.reset(seed=3)
    for action in actions[::-1]:
        used.step(action)
    runs = []
    for env in (used, fresh):
        obs, _ = env.reset(seed=7)
        for action in actions:
            obs, reward, _, _, info = env.step(action)
        runs.append((obs, reward, info["pose"]))
        env.close()
    (obs_a, r_a, pose_a), (obs_b, r_b, pose_b) = runs
    for key in obs_a:
        np.testing.assert_array_equal(obs_a[key], obs_b[key])
    np.testing.assert_array_equal(pose_a, pose_b)
    assert r_a == r_b


def test_noisy_commands_do_not_tip_the_robot():
    """I.i.d. command noise of std 0.5 on all three components, as an exploring policy sends."""
    env = IceMazeEnv(**CHEAP, render_images=False)
    rng = np.random.default_rng(0)
    for episode in range(3):
        env.reset(seed=episode)
        for _ in range(25):
            _, _, terminated, _, info = env.step(np.array([0.3, 0.0, 0.0]) + 0.5 * rng.standard_normal(3))
            assert not info["fell"], f"episode {episode} fell at {info['pose']}"
            if terminated:
                break
    env.close()


# ------------------------------------------------------------------------------------------------ gait
def test_gait_plan_over_a_control_step_equals_planning_tick_by_tick():
    rng = np.random.default_rng(0)
    whole, ticks = robot.TrotGait(), robot.TrotGait()
    for _ in range(4):  # several control steps: the stance/swing state carries over between them
        commands = rng.uniform(robot.COMMAND_LOW, robot.COMMAND_HIGH, size=(75, 3))
        planned = whole.plan(commands, HOLD)
        one_by_one = np.vstack([ticks.plan(c[None], HOLD[:1]) for c in commands])
        np.testing.assert_allclose(planned, one_by_one, atol=1e-12)
    np.testing.assert_allclose(whole.offset, ticks.offset, atol=1e-12)


def test_level_feedback_lengthens_the_legs_on_the_low_side():
    """Nose down: front feet go lower (longer legs), rear feet higher; rolled left-down: the left legs extend."""
    ones = np.ones(12)
    nose_down = robot.level_feedback(np.array([-0.1, 0.0]), np.zeros(2), ones).reshape(4, 3)[:, 0]
    front = np.array([robot._SIDE[leg][0] > 0 for leg in robot.LEGS])
    assert np.all(nose_down[front] < 0) and np.all(nose_down[~front] > 0)
    left_down = robot.level_feedback(np.array([0.0, -0.1]), np.zeros(2), ones).reshape(4, 3)[:, 0]
    left = np.array([robot._SIDE[leg][1] > 0 for leg in robot.LEGS])
    assert np.all(left_down[left] < 0) and np.all(left_down[~left] > 0)
    capped = robot.level_feedback(np.array([-1.0, 0.0]), np.zeros(2), ones)
    assert np.abs(capped).max() == pytest.approx(robot.LEVEL_MAX_DZ)


# ------------------------------------------------------------------------------------------------ images off
def test_images_off_keeps_the_spaces_passes_the_checker_and_renders_nothing():
    on, off = IceMazeEnv(**CHEAP), IceMazeEnv(**CHEAP, render_images=False)
    assert off.observation_space == on.observation_space
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(off, skip_render_check=True)
    obs_on, _ = on.reset(seed=2)
    obs_off, _ = off.reset(seed=2)
    for _ in range(2):
        obs_on, *_ = on.step(np.array([0.4, 0.0, 0.2], dtype=np.float32))
        obs_off, *_ = off.step(np.array([0.4, 0.0, 0.2], dtype=np.float32))
    assert not off._renderers, "images off must not make a GL context"
    assert off.observation_space.contains(obs_off)
    assert not obs_off["rgb"].any() and not obs_off["depth"].any()
    for key in ("occupancy", "goal_delta", "imu"):  # everything else is the same episode
        np.testing.assert_array_equal(obs_off[key], obs_on[key])
    on.close()
    off.close()


def test_images_off_observations_convert_for_the_learner_and_store():
    import torch

    from pipeline.algos.tasks import icemaze_inputs
    from pipeline.models.icemaze_agent import IceMazeAgent
    from pipeline.store.schema import build_schema

    on, off = IceMazeEnv(**CHEAP), IceMazeEnv(render_images=False)
    _, info_on = on.reset(seed=0)
    obs, info = off.reset(seed=0)
    schema_on = build_schema(ICEMAZE_ID, on.observation_space, on.action_space, info_on)
    schema_off = build_schema(ICEMAZE_ID, off.observation_space, off.action_space, info)
    names = [f.name for f in schema_off.features]
    assert names == [f.name for f in schema_on.features] and "observation.images.rgb" in names

    batch = {k: np.stack([v, v]) for k, v in obs.items()}  # (N, ...) as an actor's vector env gives
    inputs = icemaze_inputs(batch)
    assert inputs["rgb"].shape == (2, 3, 60, 80) and inputs["depth"].shape == (2, 1, 45, 80)
    agent = IceMazeAgent()
    out = agent.act(inputs, agent.initial_state(2), torch.ones(2, dtype=torch.bool))
    assert out.action.shape == (2, 3) and torch.isfinite(out.action).all()
    on.close()
    off.close()
