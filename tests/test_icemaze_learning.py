"""The IceMaze learning options: bounded actions, feed-forward memory, observation normalisation,
a curriculum schedule, and the log-prob replay with all of them on."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from pipeline.algos.trainer import Learner
from pipeline.checkpoints.files import load_agent, save_checkpoint
from pipeline.config import ConfigError, load_config
from pipeline.envs.icemaze import robot
from pipeline.models.icemaze_agent import COMMAND_HIGH, IceMazeAgent
from pipeline.models.normalization import RunningNorm
from pipeline.store import RolloutDataset
from pipeline.training.loop import Run, TrainConfig

SMALL = {"hidden_size": 16, "branch_dim": 8}


def fake_obs(n: int, t: int | None = None, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    lead = (n,) if t is None else (n, t)
    return {
        "rgb": torch.randint(0, 255, (*lead, 3, 60, 80), generator=g, dtype=torch.uint8),
        "depth": torch.rand(*lead, 1, 45, 80, generator=g) * 10,
        "occupancy": torch.randint(0, 255, (*lead, 100, 100), generator=g, dtype=torch.uint8),
        "goal_delta": torch.randn(*lead, 2, generator=g) * 3,
        "imu": torch.randn(*lead, 7, generator=g),
    }


def test_command_box_matches_the_env():
    assert np.allclose(COMMAND_HIGH, robot.COMMAND_HIGH) and np.allclose(robot.COMMAND_LOW, -robot.COMMAND_HIGH)


def test_bounded_head_keeps_the_mean_in_the_box_with_one_state_independent_std():
    agent = IceMazeAgent(**SMALL, action_head="bounded", init_log_std=-1.2)
    with torch.no_grad():
        agent.actor.weight.mul_(1e4)  # saturate the mean
    obs = fake_obs(2, 5)
    out = agent.evaluate_actions(obs, torch.zeros(2, 5, 3), torch.ones(2, 5, dtype=torch.bool))
    high = torch.tensor(COMMAND_HIGH)
    assert (out.mean.abs() <= high + 1e-6).all() and (out.mean.abs() > 0.9 * high).any()
    assert torch.allclose(out.log_std, torch.full_like(out.log_std, -1.2))


@torch.no_grad()
def test_one_batched_act_samples_what_one_act_per_row_does():
    """The actors' single forward for N envs, each row drawing from its own generator, gives each row the
    action, log-prob, value and LSTM state that acting on that row alone gives (what the actors did before)."""
    torch.manual_seed(0)
    agent = IceMazeAgent(**SMALL)
    obs, start = fake_obs(3, seed=4), torch.tensor([True, False, True])
    hidden = tuple(torch.randn(1, 3, 16, generator=torch.Generator().manual_seed(k)) for k in (1, 2))
    batched = agent.act(obs, hidden, start, generator=[torch.Generator().manual_seed(10 + i) for i in range(3)])
    for i in range(3):
        row = agent.act(
            {k: v[i : i + 1] for k, v in obs.items()},
            (hidden[0][:, i : i + 1], hidden[1][:, i : i + 1]),
            start[i : i + 1],
            generator=torch.Generator().manual_seed(10 + i),
        )
        torch.testing.assert_close(batched.action[i], row.action[0], atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(batched.log_prob[i], row.log_prob[0], atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(batched.value[i], row.value[0], atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(batched.hidden[0][:, i], row.hidden[0][:, 0], atol=1e-5, rtol=1e-5)
    with pytest.raises(ValueError, match="2 generators for 3 rows"):
        agent.act(obs, hidden, start, generator=[torch.Generator(), torch.Generator()])


def test_feedforward_memory_forgets_earlier_steps():
    """memory=none: the output at step t depends on step t only, unlike the LSTM's."""
    obs = fake_obs(1, 4)
    actions, mask = torch.zeros(1, 4, 3), torch.ones(1, 4, dtype=torch.bool)
    for memory, forgets in (("none", True), ("lstm", False)):
        torch.manual_seed(0)
        agent = IceMazeAgent(**SMALL, memory=memory)
        whole = agent.evaluate_actions(obs, actions, mask).value[0, -1]
        last = agent.evaluate_actions({k: v[:, -1:] for k, v in obs.items()}, actions[:, :1], mask[:, :1]).value[0, 0]
        assert torch.isclose(whole, last, atol=1e-6).item() is forgets, memory


def test_running_norm_merges_batches_like_one():
    norm = RunningNorm(3)
    x = torch.randn(500, 3, dtype=torch.float64) * torch.tensor([1.0, 5.0, 0.1]) + 7
    for part in x.split([100, 17, 383]):
        norm.update(part)
    assert torch.allclose(norm.mean, x.mean(0)) and torch.allclose(norm.var, x.var(0, unbiased=False))
    assert torch.allclose(norm(x.float()).mean(0), torch.zeros(3), atol=1e-4)
    assert RunningNorm(3, enabled=False)(x).equal(x)


def test_normalisation_statistics_travel_in_the_checkpoint(tmp_path):
    agent = IceMazeAgent(**SMALL, obs_norm=True, use_images=False)
    obs = fake_obs(3, 6)
    agent.update_obs_norm(obs, torch.ones(3, 6, dtype=torch.bool))
    assert agent.obs_norm.count == 18
    path = save_checkpoint(tmp_path, 1, agent)
    loaded, _ = load_agent(path)
    assert torch.equal(loaded.obs_norm.mean, agent.obs_norm.mean) and loaded.obs_norm.count == 18
    single = {k: v[:, 0] for k, v in obs.items()}
    hidden = agent.initial_state(3)
    a = agent.act(single, hidden, torch.ones(3, dtype=torch.bool), deterministic=True)
    b = loaded.act(single, hidden, torch.ones(3, dtype=torch.bool), deterministic=True)
    assert torch.equal(a.action, b.action)


def test_curriculum_phases_must_start_at_zero_and_increase():
    for bad in ([{"start": 2}], [{"start": 0}, {"start": 0}]):
        with pytest.raises(ConfigError, match="curriculum starts"):
            load_config(TrainConfig, overrides=[f"curriculum={json.dumps(bad)}"])


ICE_RUN = [
    "env=icemaze",
    "reward=progress",
    "episodes_per_iteration=2",
    "actors=1",
    "envs_per_actor=2",
    "eval_episodes=0",
    "env_config.max_steps=5",
    "env_config.render_images=false",
    "model.hidden_size=32",
]
OPTIONS = ["model.memory=none", "model.action_head=bounded", "model.obs_norm=true", "model.use_images=false"]


def test_curriculum_schedule_and_replay_with_every_option(tmp_path):
    """Two phases (a fixed layout, then the swap): each writes its own dataset with its env values, the log names the
    phase, the normalisation statistics move between checkpoints, and the learner still recomputes the stored
    log-probs of each checkpoint's episodes to 1e-5."""
    curriculum = [
        {"start": 0, "name": "fixed", "env": {"swap_probability": 0.0}},
        {"start": 1, "name": "swap", "env": {}},
    ]
    cfg = load_config(
        TrainConfig, overrides=[*ICE_RUN, *OPTIONS, "iterations=2", f"curriculum={json.dumps(curriculum)}"]
    )
    run = Run.create(tmp_path / "run", cfg)
    run.train(show_progress=False)
    logs = [json.loads(line) for line in (run.root / "logs.jsonl").read_text().splitlines()]
    assert [r["curriculum/phase"] for r in logs] == [0, 1]
    dry, ice = RolloutDataset.open(run.root / "dataset"), RolloutDataset.open(run.root / "dataset-phase1")
    assert dry.manifest.env_config["swap_probability"] == 0.0 and ice.manifest.env_config["swap_probability"] == 0.5
    assert dry.counts()["episodes"] == ice.counts()["episodes"] == 2
    stats = []
    for version, ds in ((0, dry), (1, ice)):
        agent, _ = load_agent(run.root / "checkpoints" / f"ckpt_{version:06d}")
        stats.append(agent.obs_norm.count.item())
        episodes = list(ds.episodes(policy_version=version))
        learner = Learner(agent, run.cfg, run.train_env_config_for(version), "icemaze")
        recomputed, stored, mask = learner.recompute_log_probs(episodes)
        assert (recomputed - stored).abs()[mask].max().item() < 1e-5
    assert stats[0] == 0 and stats[1] == sum(len(ep) for ep in dry.episodes())


def test_reverse_curriculum_starts_and_the_dry_maze():
    from pipeline.envs.icemaze.env import IceMazeConfig, IceMazeEnv
    from pipeline.envs.icemaze.maze import MazeLayout, point_on_route

    layout = MazeLayout()
    assert point_on_route(layout, "right", 1.0)[:2] == layout.start[:2]
    assert point_on_route(layout, "left", 0.0)[:2] == layout.goal
    near = IceMazeEnv(IceMazeConfig(render_images=False, start_from_goal=(0.0, 0.2), ice=False))
    seed_start = IceMazeEnv(IceMazeConfig(render_images=False))
    try:
        starts = [near.reset(seed=s)[1]["distance_to_goal"] for s in range(6)]
        assert max(starts) < 0.2 * 13.25 + 0.3  # within 20% of the left route (13.25 m), plus the jitter
        assert starts == [near.reset(seed=s)[1]["distance_to_goal"] for s in range(6)]  # same seed, same start
        assert seed_start.reset(seed=0)[1]["distance_to_goal"] > 6.0
        assert all(near.model.geom_friction[g, 0] == near.config.ground_friction for g in near._ramp_geoms["right"])
    finally:
        near.close()
        seed_start.close()
    with pytest.raises(ConfigError, match="start_from_goal"):
        IceMazeConfig(start_from_goal=(0.5, 0.2))


def test_a_bare_off_in_yaml_switches_the_command_filter_off():
    """YAML reads `command_filter: off` as false; the env's on/off field takes it back, from a file or the CLI."""
    cfg = load_config(TrainConfig, overrides=["env=icemaze", "env_config.command_filter=off"])
    from pipeline.actors.envs import env_entry, resolve_env_config

    assert resolve_env_config(env_entry("icemaze"), cfg.env_config, None)["command_filter"] == "off"
