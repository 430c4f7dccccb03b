"""Behaviour cloning from stored oracle episodes, and PPO fine-tuning from a checkpoint with a critic warm-up."""

from __future__ import annotations

import json
from collections import Counter

import numpy as np
import pytest
import torch

from pipeline.actors.collect import CollectConfig, collect
from pipeline.algos.imitation import (
    EpisodeCache,
    ImitationConfig,
    imitation_batches,
    label_shards,
    labelled_frames,
    open_label_datasets,
    with_labels,
)
from pipeline.algos.trainer import Learner
from pipeline.checkpoints.files import load_agent
from pipeline.config import ConfigError, load_config
from pipeline.store import Episode, RolloutDataset
from pipeline.training.loop import Run, TrainConfig, build_agent

ICE = {"max_steps": 8, "render_images": False}
SMALL_MODEL = ["model.hidden_size=32", "model.use_images=false", "model.action_head=bounded"]


@pytest.fixture(scope="module")
def oracle_dataset(tmp_path_factory):
    """6 IceMaze episodes of the adaptive scripted policy (the env's oracle), 8 steps at most."""
    root = tmp_path_factory.mktemp("bc") / "oracle"
    cfg = CollectConfig(
        env="icemaze", policy="oracle", episodes=6, actors=1, in_process=True, out=str(root),
        episodes_per_shard=2, env_config=ICE, formats=("mcap",),
    )  # fmt: skip
    collect(cfg, show_progress=False)
    return root


def bc_run(root, dataset, *overrides):
    cfg = load_config(
        TrainConfig,
        overrides=[
            "env=icemaze", "algo=bc", "eval_episodes=0", "env_config.max_steps=8",
            "env_config.render_images=false", f"imitation.datasets=[{dataset}]", "ppo.learning_rate=1e-3",
            *SMALL_MODEL, *overrides,
        ],
    )  # fmt: skip
    return Run.create(root, cfg)


def test_bc_run_lowers_the_nll_of_the_oracle_actions_and_collects_nothing(tmp_path, oracle_dataset):
    run = bc_run(
        tmp_path / "run", oracle_dataset, "iterations=4", "imitation.steps_per_iteration=8", "ppo.learning_rate=1e-2"
    )
    run.train(show_progress=False)
    logs = [json.loads(line) for line in (run.root / "logs.jsonl").read_text().splitlines()]
    nll = [r["bc/nll"] for r in logs]
    assert all(b < a for a, b in zip(nll, nll[1:], strict=False)) and nll[-1] < nll[0] - 0.5, nll
    assert all(r["frames"] > 0 and r["episodes"] == 0 for r in logs)
    assert not (run.root / "dataset").exists()  # offline: no actor ran


def test_imitation_batches_are_seeded_per_iteration(oracle_dataset):
    ds = open_label_datasets((str(oracle_dataset),), "navpipe/IceMaze-v0")
    cfg = ImitationConfig(steps_per_iteration=4, batch_episodes=4, shuffle_buffer=3)

    def ids(iteration):
        return [[int(ep.meta["seed_index"]) for ep in g.episodes] for g in imitation_batches(ds, cfg, 0, iteration)]

    first = ids(0)
    assert first == ids(0) and first != ids(1)
    assert len(first) == 4 and all(len(g) == 4 for g in first)
    drawn = Counter(i for g in first for i in g)  # 16 draws over 6 episodes: every pass holds each one once
    assert len(drawn) == 6 and set(drawn.values()) <= {2, 3}
    with pytest.raises(ConfigError, match="imitation.datasets"):
        open_label_datasets((), "navpipe/IceMaze-v0")


def test_max_episodes_reads_the_first_whole_shards_only(oracle_dataset):
    ds = open_label_datasets((str(oracle_dataset),), "navpipe/IceMaze-v0")  # 3 shards of 2 episodes
    first = sorted(r.shard_id for r in ds[0].shards())[:2]
    assert [r.shard_id for _, r in label_shards(ds, 5)] == first  # 2 whole shards fit in 5 episodes, not 3
    assert labelled_frames(label_shards(ds, 4)) < labelled_frames(label_shards(ds)) == ds[0].counts()["frames"]
    for cache in (None, EpisodeCache()):
        cfg = ImitationConfig(steps_per_iteration=3, batch_episodes=4, max_episodes=4, in_memory=cache is not None)
        drawn = {int(ep.meta["seed_index"]) for it in (0, 1) for b in imitation_batches(ds, cfg, 0, it, (), cache)
                 for ep in b.episodes}  # fmt: skip
        held = {
            int(ep.meta["seed_index"]) for _, r in label_shards(ds, 4) for ep in ds[0].episodes(shard_ids=[r.shard_id])
        }
        assert drawn == held and len(held) == 4
    with pytest.raises(ConfigError, match="smaller than any whole shard"):
        label_shards(ds, 1)
    with pytest.raises(ConfigError, match="DAgger reads every episode"):
        load_config(
            TrainConfig, overrides=["algo=dagger", "imitation.label=info.oracle_action", "imitation.max_episodes=4"]
        )


def test_bc_fits_a_separable_toy():
    """Commands that are a function of the goal delta's sign: cloning learns the rule on held-out inputs."""
    torch.manual_seed(0)
    cfg = load_config(TrainConfig, overrides=["env=icemaze", "reward=progress", "ppo.learning_rate=3e-3", *SMALL_MODEL])
    agent = build_agent(cfg, 64)
    learner = Learner(agent, cfg, {"goal_radius": 0.5}, "icemaze")
    rng = np.random.default_rng(0)

    def episode(n_steps: int = 6) -> Episode:
        goal = rng.normal(0, 2, (n_steps, 2)).astype(np.float32)
        action = np.stack([0.5 * np.sign(goal[:, 0]), np.zeros(n_steps), 0.8 * np.sign(goal[:, 1])], 1)
        data = {
            "observation.images.rgb": np.zeros((n_steps, 60, 80, 3), np.uint8),
            "observation.depth": np.zeros((n_steps, 45, 80), np.float32),
            "observation.occupancy": np.zeros((n_steps, 100, 100), np.uint8),
            "observation.goal_delta": goal,
            "observation.imu": np.zeros((n_steps, 7), np.float32),
            "action": action.astype(np.float32),
            "next.reward": np.zeros((n_steps, 1), np.float32),
            "next.terminated": np.zeros((n_steps, 1), bool),
            "next.truncated": np.eye(1, n_steps, n_steps - 1, dtype=bool).T,
            "next.done": np.eye(1, n_steps, n_steps - 1, dtype=bool).T,
            "policy.log_prob": np.zeros((n_steps, 1), np.float32),
            "policy.value": np.zeros((n_steps, 1), np.float32),
            "info.distance_to_goal": np.ones((n_steps, 1), np.float32),
            "info.moved": np.ones((n_steps, 1), bool),
        }
        return Episode(data=data, meta={"steps": n_steps, "final_info": {"distance_to_goal": 1.0, "moved": True}})

    train = [episode() for _ in range(16)]
    first = learner.imitation_step(train[:8])["bc/nll"]
    for step in range(100):
        last = learner.imitation_step(train[(step % 2) * 8 : (step % 2) * 8 + 8])["bc/nll"]
    assert last < first - 1.0, (first, last)
    test = episode(20)
    obs = {
        "rgb": torch.zeros(20, 3, 60, 80, dtype=torch.uint8),
        "depth": torch.zeros(20, 1, 45, 80),
        "occupancy": torch.zeros(20, 100, 100, dtype=torch.uint8),
        "goal_delta": torch.from_numpy(test.data["observation.goal_delta"]),
        "imu": torch.zeros(20, 7),
    }
    with torch.no_grad():
        out = agent.act(obs, agent.initial_state(20), torch.ones(20, dtype=torch.bool), deterministic=True)
    want = test.data["action"]
    assert np.mean(np.sign(out.action[:, [0, 2]].numpy()) == np.sign(want[:, [0, 2]])) > 0.9


def test_init_from_and_the_value_warmup_leave_the_policy_as_cloned(tmp_path, oracle_dataset):
    cloned = bc_run(tmp_path / "bc", oracle_dataset, "iterations=1", "imitation.steps_per_iteration=2")
    source = cloned.train(show_progress=False)
    cfg = load_config(
        TrainConfig,
        overrides=[
            "env=icemaze", "reward=progress", "iterations=1", "episodes_per_iteration=2", "actors=1",
            "envs_per_actor=2", "eval_episodes=0", "env_config.max_steps=8", "env_config.render_images=false",
            *SMALL_MODEL, f"init_from={source}", "value_warmup_iterations=1", "ppo.policy_learning_rate=1e-5",
        ],
    )  # fmt: skip
    run = Run.create(tmp_path / "ppo", cfg)
    run.train(show_progress=False)
    before, _ = load_agent(source)
    start, _ = load_agent(run.root / "checkpoints" / "ckpt_000000")
    after, _ = load_agent(run.root / "checkpoints" / "ckpt_000001")
    for (name, a), b, c in zip(
        before.state_dict().items(), start.state_dict().values(), after.state_dict().values(), strict=True
    ):
        assert torch.equal(a, b), name  # init_from copied every weight
        if name.startswith("value_head."):
            continue
        assert torch.equal(a, c), f"{name} changed during the value-only warm-up"
    trained = after.state_dict()
    assert any(not torch.equal(a, trained[n]) for n, a in before.state_dict().items() if n.startswith("value_head."))
    record = json.loads((run.root / "logs.jsonl").read_text().splitlines()[0])
    assert record["value_warmup"] == 1
    assert RolloutDataset.open(run.dataset_root).counts()["episodes"] == 2


def test_bc_can_imitate_the_stored_oracle_labels_of_a_random_policys_episodes(tmp_path):
    """imitation.label=info.oracle_action: ImageNav episodes of the random policy carry the oracle's action at
    every step; cloning those labels (not the random actions) drives their NLL down."""
    data = tmp_path / "random"
    collect(
        CollectConfig(
            env="imagenav", policy="random", episodes=4, actors=1, in_process=True, out=str(data),
            formats=("mcap",), split="train",
            env_config={"max_steps": 12, "difficulty": "easy", "layout": {"max_rooms": 3}},
        ),
        show_progress=False,
    )  # fmt: skip
    episodes = list(RolloutDataset.open(data).episodes())
    labels = with_labels(episodes, "info.oracle_action")
    assert all(np.array_equal(a.data["action"].ravel(), e.data["info.oracle_action"].ravel())
               for a, e in zip(labels, episodes, strict=True))  # fmt: skip
    assert any(not np.array_equal(e.data["action"], a.data["action"]) for a, e in zip(labels, episodes, strict=True))
    cfg = load_config(
        TrainConfig,
        overrides=["model.hidden_size=32", "ppo.learning_rate=3e-3"],
    )
    learner = Learner(build_agent(cfg, 64), cfg, {}, "imagenav")
    first = learner.imitation_step(labels)["bc/nll"]
    for _ in range(15):
        last = learner.imitation_step(labels)["bc/nll"]
    assert last < first - 0.3, (first, last)
    with pytest.raises(ConfigError, match="imitation.label"):
        ImitationConfig(label="reward")
