"""DAgger (the mixture policy, the beta schedule, the aggregate loop) and the levers for learning more per
stored frame: frame-level batches, panorama pairs with relative-pose labels, mid-level goal fusion."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from pipeline.actors.collect import CollectConfig, collect
from pipeline.actors.policies import MixturePolicy, PolicyOutput
from pipeline.algos.configs import DaggerConfig
from pipeline.algos.imitation import (
    EpisodeCache,
    ImitationConfig,
    imitation_batches,
    open_label_datasets,
    panorama_pairs,
    relative_goal,
    subsample_frames,
)
from pipeline.algos.tasks import IMAGENAV_VIEWS
from pipeline.algos.trainer import Learner
from pipeline.config import ConfigError, load_config
from pipeline.envs.imagenav.oracle import goal_in_agent_frame
from pipeline.models import ImageNavAgent
from pipeline.store import RolloutDataset
from pipeline.training.loop import Run, TrainConfig, build_agent

ENV = {"max_steps": 10, "difficulty": "easy", "layout": {"max_rooms": 3}}


class Constant:
    """A stand-in policy that always plays ``action`` with log-prob ``log_prob``."""

    def __init__(self, action: int, log_prob: float, name: str = "const") -> None:
        self.action, self.log_prob, self.name, self.version, self.resets = action, log_prob, name, 3, []

    def reset(self, env_index: int, seed: int, augmentation_seed: int = 0) -> None:
        self.resets.append((env_index, seed))

    def act(self, obs, infos) -> PolicyOutput:
        n = len(infos)
        return PolicyOutput(np.full(n, self.action), np.full(n, self.log_prob, np.float32), np.ones(n, np.float32))


def mixture_actions(beta: float, seed: int, steps: int = 200) -> np.ndarray:
    mix = MixturePolicy(Constant(1, -1.5), Constant(0, 0.0, "oracle"), beta, num_envs=2)
    mix.reset(0, seed)
    mix.reset(1, seed + 1)
    return np.stack([mix.act({}, [{}, {}]).actions for _ in range(steps)])


def test_beta_schedule_is_geometric_with_a_floor_and_checked():
    cfg = DaggerConfig(beta0=1.0, decay=0.5, beta_min=0.1)
    assert [cfg.beta(k) for k in range(5)] == [1.0, 0.5, 0.25, 0.125, 0.1]
    assert DaggerConfig(beta0=0.8, decay=1.0).beta(7) == 0.8
    with pytest.raises(ConfigError, match="must lie in"):
        DaggerConfig(decay=1.5)
    with pytest.raises(ConfigError, match="info.oracle_action"):
        load_config(TrainConfig, overrides=["algo=dagger"])


def test_mixture_lets_the_oracle_act_with_probability_beta_from_the_episode_seed():
    assert (mixture_actions(1.0, 0) == 0).all() and (mixture_actions(0.0, 0) == 1).all()
    share = (mixture_actions(0.3, 0, steps=2000) == 0).mean()
    assert abs(share - 0.3) < 0.03, share
    assert np.array_equal(mixture_actions(0.5, 4), mixture_actions(0.5, 4))  # the episode's seed decides
    assert not np.array_equal(mixture_actions(0.5, 4), mixture_actions(0.5, 5))
    mix = MixturePolicy(Constant(1, -1.5), Constant(0, 0.0), 0.5, num_envs=1)
    mix.reset(0, 9)
    out = [mix.act({}, [{}]) for _ in range(50)]
    for o in out:  # the acting component's log-prob, the learner's value
        assert o.log_probs[0] == (0.0 if o.actions[0] == 0 else -1.5) and o.values[0] == 1.0
    assert mix.version == 3 and "oracle@0.5" in mix.name
    with pytest.raises(Exception, match="probability"):
        MixturePolicy(Constant(1, 0), Constant(0, 0), 1.5, 1)


def test_collect_oracle_mix_stores_mixed_actions_and_the_oracle_labels(tmp_path):
    def play(mix: float):
        out = tmp_path / f"mix{mix}"
        collect(
            CollectConfig(env="imagenav", policy="random", oracle_mix=mix, episodes=3, actors=1, in_process=True,
                          out=str(out), formats=("mcap",), split="train", env_config=ENV),
            show_progress=False,
        )  # fmt: skip
        eps = list(RolloutDataset.open(out).episodes(fields=["action", "info.oracle_action"]))
        acted = np.concatenate([e.data["action"].ravel() for e in eps])
        label = np.concatenate([e.data["info.oracle_action"].ravel() for e in eps])
        return eps, acted, label

    eps, acted, label = play(1.0)  # the oracle always acts: every action is its label
    assert np.array_equal(acted, label) and "oracle@1" in eps[0].meta["policy"]
    _, acted, label = play(0.5)
    assert 0 < np.mean(acted == label) < 1
    with pytest.raises(ConfigError, match="oracle alone"):
        CollectConfig(policy="oracle", oracle_mix=0.5)


def test_dagger_run_aggregates_the_store_and_follows_the_schedule(tmp_path):
    cfg = load_config(
        TrainConfig,
        overrides=[
            "algo=dagger", "imitation.label=info.oracle_action", "iterations=2", "episodes_per_iteration=2",
            "actors=1", "envs_per_actor=1", "eval_episodes=0", "model.hidden_size=32", "dagger.beta0=0.5",
            "imitation.steps_per_iteration=2", "imitation.batch_episodes=2",
            *[f"env_config.{k}={json.dumps(v)}" for k, v in ENV.items()],
        ],
    )  # fmt: skip
    run = Run.create(tmp_path / "run", cfg)
    run.train(show_progress=False)
    logs = [json.loads(line) for line in (run.root / "logs.jsonl").read_text().splitlines()]
    assert [r["dagger/beta"] for r in logs] == [0.5, 0.25]
    ds = RolloutDataset.open(run.dataset_root)
    assert ds.counts()["episodes"] == 4
    assert logs[1]["labelled_frames"] == ds.counts()["frames"] > logs[0]["labelled_frames"]  # the aggregate grew
    assert {e.meta["policy"].split("+")[-1] for e in ds.episodes(fields=["action"])} == {"oracle@0.5", "oracle@0.25"}


@pytest.fixture(scope="module")
def oracle_episodes(tmp_path_factory):
    out = tmp_path_factory.mktemp("pairs") / "oracle"
    collect(
        CollectConfig(env="imagenav", policy="oracle", episodes=3, actors=1, in_process=True, out=str(out),
                      formats=("mcap",), split="train", env_config=ENV),
        show_progress=False,
    )  # fmt: skip
    return list(RolloutDataset.open(out).episodes())


def test_relative_goal_matches_the_envs_own_goal_labels(oracle_episodes):
    for ep in oracle_episodes:
        goal = np.asarray(ep.meta["goal_pose"])
        distance, bearing = relative_goal(ep.data["observation.state"].astype(np.float64), goal)
        np.testing.assert_allclose(distance, ep.data["info.goal_distance"].ravel(), atol=1e-4)
        np.testing.assert_allclose(np.cos(bearing), np.cos(ep.data["info.goal_bearing"].ravel()), atol=1e-4)
    d, b = goal_in_agent_frame((0.0, 0.0, math.pi / 2), (0.0, 2.0))
    assert relative_goal(np.array([[0.0, 0.0, math.pi / 2]]), np.array([0.0, 2.0]))[0][0] == pytest.approx(d)


def test_frames_and_pairs_keep_labels_aligned_and_goals_constant(oracle_episodes):
    rng = np.random.default_rng(0)
    ep = max(oracle_episodes, key=len)
    (sub,) = subsample_frames([ep], 3, rng)
    assert len(sub) == 3 and sub.data["action"].shape[0] == 3
    rows = [int(np.flatnonzero((ep.data["observation.state"] == s).all(1))[0]) for s in sub.data["observation.state"]]
    assert rows == sorted(rows) and np.array_equal(sub.data["action"], ep.data["action"][rows])
    assert sub.data["observation.images.goal_0"].strides[0] == 0  # still one goal per episode
    (pair,) = panorama_pairs([ep], 4, IMAGENAV_VIEWS, rng)
    goal = pair.data["observation.images.goal_0"][0]
    b = [t for t in range(len(ep)) if np.array_equal(ep.data["observation.images.rgb_0"][t], goal)]
    assert b, "the pair's goal is one of the episode's own panoramas"
    target = ep.data["observation.state"][b[0]].astype(np.float64)
    distance, _ = relative_goal(pair.data["observation.state"].astype(np.float64), target)
    np.testing.assert_allclose(pair.data["info.goal_distance"].ravel(), distance, atol=1e-5)
    with pytest.raises(ConfigError, match="aux_weight"):
        ImitationConfig(pairs_per_episode=2)
    with pytest.raises(ConfigError, match="memory=none"):
        load_config(TrainConfig, overrides=["algo=bc", "imitation.frames_per_episode=4"])


def test_frame_level_bc_with_aux_and_pairs_lowers_both_losses(oracle_episodes):
    cfg = load_config(
        TrainConfig,
        overrides=["model.hidden_size=32", "model.memory=none", "model.goal_fusion=mid", "model.aux_head=true",
                   "ppo.learning_rate=3e-3", "augment.mode=none"],
    )  # fmt: skip
    learner = Learner(build_agent(cfg, 64), cfg, {}, "imagenav")
    rng = np.random.default_rng(0)
    pairs = panorama_pairs(oracle_episodes, 6, IMAGENAV_VIEWS, rng)
    first = learner.imitation_step(oracle_episodes, pairs, 1.0, 1.0)
    steps = [learner.imitation_step(oracle_episodes, pairs, 1.0, 1.0) for _ in range(40)]
    # The pair loss oscillates at this learning rate before it falls: compare the last 5 steps' mean.
    last = {k: float(np.mean([m[k] for m in steps[-5:]])) for k in ("bc/nll", "bc/pair_aux")}
    assert last["bc/nll"] < first["bc/nll"] - 0.3 and last["bc/pair_aux"] < first["bc/pair_aux"], (first, last)
    with pytest.raises(ConfigError, match="aux_head"):
        plain = load_config(TrainConfig, overrides=["model.hidden_size=32"])
        Learner(build_agent(plain, 64), plain, {}, "imagenav").imitation_step(oracle_episodes, (), 1.0, 1.0)


@pytest.mark.parametrize("memory,prev_action", [("gru", False), ("none", False), ("none", True), ("gru", True)])
def test_mid_fusion_agent_steps_as_it_is_replayed_and_ignores_the_goal_view_order(memory, prev_action):
    torch.manual_seed(0)
    agent = ImageNavAgent(hidden_size=32, goal_fusion="mid", memory=memory, aux_head=True, prev_action=prev_action)
    agent.eval()
    torch.nn.init.normal_(agent.actor.weight, std=1.0)  # logits of order 1, so the comparisons below mean something
    b, t = 2, 5
    obs = torch.randint(0, 255, (b, t, 4, 3, 64, 64), dtype=torch.uint8)
    goal = torch.randint(0, 255, (b, 4, 3, 64, 64), dtype=torch.uint8)
    mask = torch.ones(b, t, dtype=torch.bool)
    generator = torch.Generator().manual_seed(0)
    with torch.no_grad():
        g = agent.encode_goal(goal)
        hidden, actions, log_probs = agent.initial_state(b), [], []
        prev = torch.full((b,), 3)  # a stale action from "another episode": the start must reset it
        for k in range(t):  # the actor's path: one step at a time, the state carried
            out = agent.act(obs[:, k], g, hidden, torch.full((b,), k == 0), generator=generator, prev_action=prev)
            hidden, prev = out.hidden, out.action
            actions.append(out.action)
            log_probs.append(out.log_prob)
        actions = torch.stack(actions, 1)
        replay = agent.evaluate_actions(obs, g, actions, mask)  # the learner's path: whole episodes
        rolled = agent.evaluate_actions(obs, agent.encode_goal(goal.roll(1, dims=1)), actions, mask)
    assert g.shape == (b, agent.goal_dim) and replay.aux.shape == (b, t, 3)
    torch.testing.assert_close(replay.log_prob, torch.stack(log_probs, 1), atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(rolled.logits, replay.logits, atol=1e-5, rtol=1e-5)  # goal views in any order
    with pytest.raises(ConfigError, match="goal_fusion"):
        ImageNavAgent(goal_fusion="early")
    if prev_action:  # the previous action is an input: changing it changes the policy
        other = agent.evaluate_actions(obs, g, actions, mask, prev_actions=torch.zeros_like(actions))
        assert not torch.allclose(other.logits[:, 1:], replay.logits[:, 1:])


def test_in_memory_batches_are_seeded_and_the_cache_picks_up_new_shards(tmp_path):
    out = tmp_path / "oracle"

    def add(episodes: int) -> None:
        collect(
            CollectConfig(env="imagenav", policy="oracle", episodes=episodes, actors=1, in_process=True, out=str(out),
                          formats=("mcap",), split="train", episodes_per_shard=2, env_config=ENV),
            show_progress=False,
        )  # fmt: skip

    add(2)
    cfg = ImitationConfig(steps_per_iteration=3, batch_episodes=2, in_memory=True)
    cache = EpisodeCache()
    ds = open_label_datasets((str(out),), "navpipe/ImageNav-v1")

    def ids(iteration: int) -> list[list[int]]:
        batches = imitation_batches(ds, cfg, 0, iteration, IMAGENAV_VIEWS, cache)
        return [[int(ep.meta["seed_index"]) for ep in b.episodes] for b in batches]

    assert ids(0) == ids(0) and sorted(i for g in ids(0)[:1] for i in g) == [0, 1]
    add(2)  # DAgger's aggregate grows: the next iteration's batches draw from the new shard too
    ds = open_label_datasets((str(out),), "navpipe/ImageNav-v1")
    assert {i for g in ids(1) for i in g} == {0, 1, 2, 3} and len(cache.episodes()) == 4
    small = load_config(TrainConfig, overrides=["model.hidden_size=32"])
    val = Learner(build_agent(small, 64), small, {}, "imagenav").imitation_validation(cache.episodes(), 3)
    # An untrained agent's near-uniform policy: accuracy is some share, the NLL that of 4 equal actions.
    assert 0.0 <= val["bc/val_accuracy"] <= 1.0 and val["bc/val_nll"] == pytest.approx(np.log(4), abs=0.05)


def test_a_prev_action_policy_in_the_mixture_sees_the_action_the_env_took():
    class Recorder(Constant):
        def __init__(self) -> None:
            super().__init__(1, -1.0)
            self.told: list[int] = []

        def executed(self, actions) -> None:
            self.told.append(int(actions[0]))

    learner = Recorder()
    mix = MixturePolicy(learner, Constant(0, 0.0), 0.5, num_envs=1)
    mix.reset(0, 3)
    taken = [int(mix.act({}, [{}]).actions[0]) for _ in range(20)]
    assert learner.told == taken and set(taken) == {0, 1}
