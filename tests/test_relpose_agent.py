"""The learned agent over a frozen relative-pose network: the inputs it is trained on at stored steps are the ones
it acts on live, its memory is the controller's, and its training stage clones and then runs DAgger."""

import dataclasses
import json
import os
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from pipeline.actors.collect import CollectConfig, collect
from pipeline.algos.configs import SSLTrainConfig
from pipeline.checkpoints.files import load_agent, save_checkpoint
from pipeline.config import ConfigError
from pipeline.envs.imagenav.actions import MOVE_FORWARD, TURN_LEFT
from pipeline.errors import NavpipeError
from pipeline.models.relpose import RelPoseNet
from pipeline.models.relpose_agent import RelPoseAgent
from pipeline.relpose.agent import CONFIDENCE_DIM, FIELDS, ConfidentMemory, context_dim, fields_for, labelled_steps
from pipeline.relpose.confidence import ErrorModel
from pipeline.relpose.geometry import angle_to_column
from pipeline.relpose.memory import TRAIL_DIM
from pipeline.relpose.pairs import VIEWS
from pipeline.store import RolloutDataset
from pipeline.training.relpose_agent import AgentConfig, train_agent

TINY = {"resolution": 16, "difficulty": "easy", "max_steps": 12, "layout": {"min_rooms": 1, "max_rooms": 1}}
NET = {"image_size": 16, "dim": 16, "width": 8, "hidden": 8, "distance_bins": 8}


# A hand-made error model: sharper bearings err less, further estimates more.
ERRORS = ErrorModel((0.3, 0.6), (1.5,), ((1.2, 1.4), (0.5, 0.7), (0.1, 0.2)), ((1.0, 2.0), (0.5, 1.0), (0.2, 0.5)))


def _error_model_file(root) -> str:
    path = root / "error_model.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(ERRORS.to_dict()))
    return str(path)


def net_dim(agent: RelPoseAgent) -> int:
    """The frozen network's feature channels (the agent's column input)."""
    return agent.view.in_channels


def _estimator(root) -> str:
    torch.manual_seed(0)
    return str(save_checkpoint(root, 0, RelPoseNet(**NET), config={}))


def _collect(out, policy: str, episodes: int, seed: int = 0, oracle_mix: float = 0.0) -> RolloutDataset:
    cfg = CollectConfig(env="imagenav", policy=policy, episodes=episodes, actors=1, in_process=True, out=str(out),
                        formats=("mcap",), env_config=TINY, seed=seed, oracle_mix=oracle_mix)  # fmt: skip
    collect(cfg, show_progress=False)
    return RolloutDataset.open(out)


@pytest.mark.parametrize(
    ("goal", "trail", "confident"),
    [("estimate", False, False), ("true", False, False), ("estimate", True, False), ("estimate", True, True)],
)
def test_the_inputs_computed_at_stored_steps_are_the_ones_the_agent_acted_on_live(tmp_path, goal, trail, confident):
    torch.manual_seed(0)
    net = RelPoseNet(**NET)
    memory = ConfidentMemory(ERRORS) if confident else 0.9
    agent = RelPoseAgent(NET, context_dim(net, trail, confident), view_channels=4, hidden=16,
                         memory=memory.to_dict() if confident else None)  # fmt: skip
    agent.relpose.load_state_dict(net.state_dict())
    ckpt = save_checkpoint(tmp_path / "agent", 0, agent, config={"memory": 0.9, "goal": goal, "trail": trail})
    # The agent plays (argmax) half its steps, the oracle the others: the memory must follow the executed action.
    ds = _collect(tmp_path / "played", str(ckpt), episodes=3, oracle_mix=0.5)
    episodes = list(ds.episodes(fields=[*fields_for(goal), "policy.log_prob"]))
    steps = labelled_steps(agent.relpose, episodes, memory=memory, goal=goal, trail=trail)
    assert steps.context.shape[1] == context_dim(net, trail, confident)
    if confident:  # the confidence inputs vary along the episodes, so the check below sees them
        first = context_dim(net)
        assert np.ptp(steps.context[:, first : first + CONFIDENCE_DIM], axis=0).max() > 0.01
    if trail:  # the trail's features vary along the episodes (else the check below would not see them)
        assert np.ptp(steps.context[:, context_dim(net) :], axis=0).max() > 0.1
    if goal == "true":  # the privileged read-out is one-hot at the stored true bearing's column
        bearing = np.concatenate([ep.data["info.goal_bearing"].reshape(-1) for ep in episodes])
        column = np.floor(angle_to_column(bearing, net.columns) + 0.5).astype(int) % net.columns
        np.testing.assert_array_equal(steps.context[:, : net.columns].argmax(1), column)
    assert len(steps) == sum(len(ep) for ep in episodes) > 10
    with torch.no_grad():
        logits = agent(steps.columns, torch.from_numpy(steps.context))
    log_probs = torch.log_softmax(logits, -1).numpy()
    acted = np.concatenate([ep.data["action"].reshape(-1) for ep in episodes]).astype(np.int64)
    stored = np.concatenate([ep.data["policy.log_prob"].reshape(-1) for ep in episodes])
    mine = np.flatnonzero(stored != 0)  # steps the agent chose (the oracle's store log-prob 0)
    assert mine.size > 0 and (mine.size < len(acted))
    np.testing.assert_array_equal(logits.argmax(-1).numpy()[mine], acted[mine])
    # fp16 columns: a panorama encoded alone or in a batch may round to a neighbouring half
    np.testing.assert_allclose(log_probs[mine, acted[mine]], stored[mine], atol=1e-3)


def test_the_context_holds_the_previous_action_and_the_blocked_flag_of_each_step(tmp_path):
    ds = _collect(tmp_path / "oracle", "oracle", episodes=2)
    episodes = list(ds.episodes(fields=FIELDS))
    net = RelPoseNet(**NET)
    steps = labelled_steps(net, episodes, memory=0.9)
    k = net.columns + net.distance_bins + 6
    previous = steps.context[:, k : k + 5].argmax(1) - 1
    first = np.concatenate([[True], np.diff(steps.episode) != 0])
    acted = np.concatenate([ep.data["action"].reshape(-1) for ep in episodes])
    np.testing.assert_array_equal(previous[first], -1)
    np.testing.assert_array_equal(previous[~first], np.concatenate([[-1], acted[:-1]])[~first])
    hit = np.concatenate([ep.data["info.collided"].reshape(-1) for ep in episodes]).astype(np.float32)
    np.testing.assert_array_equal(steps.context[:, -1], hit)
    np.testing.assert_array_equal(steps.labels, np.concatenate([ep.data["info.oracle_action"].reshape(-1)
                                                                for ep in episodes]))  # fmt: skip


def test_the_trail_counts_where_the_agent_has_been_around_it_and_how_often_it_was_blocked():
    from pipeline.relpose.memory import Trail

    trail, scale = Trail(), np.log1p(Trail.CAP)
    np.testing.assert_array_equal(trail.step(-1, False), np.zeros(TRAIL_DIM))  # the first step: nothing yet
    for _ in range(4):
        features = trail.step(MOVE_FORWARD, False)  # 1 m straight ahead, past 0, 0.25, 0.5 and 0.75 m
    sectors, here, blocked, actions = features[:8], features[8], features[9], features[10:]
    np.testing.assert_allclose(sectors, np.eye(8)[4] * np.log1p(3) / scale, rtol=1e-6)  # behind it: 0 to 0.5 m
    np.testing.assert_allclose(here, np.log1p(1) / scale, rtol=1e-6)  # 0.75 m: within half a metre
    assert blocked == 0 and actions[MOVE_FORWARD] == pytest.approx(1 - 0.8**4) and actions.sum() == actions[1]
    features = trail.step(MOVE_FORWARD, True)  # blocked: stays at 1 m, beside its last position
    np.testing.assert_allclose(features[8], np.log1p(2) / scale, rtol=1e-6)
    assert features[9] == pytest.approx(0.2)
    for _ in range(18):  # a half turn: what lay behind now lies ahead
        features = trail.step(TURN_LEFT, False)
    assert features[:8].argmax() == 0 and features[TRAIL_DIM - 4 + TURN_LEFT] > 0.9
    trail.reset()
    np.testing.assert_array_equal(trail.step(-1, False), np.zeros(TRAIL_DIM))


@pytest.mark.parametrize("trail", [False, True])
def test_training_clones_the_oracle_then_plays_dagger_into_the_runs_own_dataset(tmp_path, trail):
    _collect(tmp_path / "oracle", "oracle", episodes=6)
    _collect(tmp_path / "held_out", "oracle", episodes=2, seed=5)
    cfg = AgentConfig(estimator=_estimator(tmp_path / "estimator"), datasets=(str(tmp_path / "oracle"),),
                      validation_dataset=str(tmp_path / "held_out"), epochs=30, batch_size=32, hidden=32,
                      dagger_iterations=1, dagger_episodes=2, actors=1, threads=1, env_config=TINY,
                      steps_cache=str(tmp_path / "cache"), trail=trail)  # fmt: skip
    last = train_agent(cfg, tmp_path / "run", show_progress=False)
    lines = [json.loads(x) for x in (tmp_path / "run" / "logs.jsonl").read_text().splitlines()]
    assert [line["version"] for line in lines] == [0, 1]
    assert lines[0]["loss"] < 0.9 * np.log(4)  # 30 passes over the oracle's steps learn more than the prior
    assert lines[1]["steps"] == lines[0]["steps"] + lines[1]["dagger/played_steps"]
    assert 0.0 <= lines[1]["agent/val_accuracy"] <= 1.0
    dagger = RolloutDataset.open(tmp_path / "run" / "dagger")
    assert [r.policy_version for r in dagger.shards()] == [0]
    assert sum(1 for _ in dagger.episodes()) == 2
    agent, _ = load_agent(last)
    assert type(agent) is RelPoseAgent
    frozen = load_agent(cfg.estimator)[0].state_dict()
    assert all(torch.equal(frozen[k], v) for k, v in agent.relpose.state_dict().items())  # the network stays frozen
    assert agent.mlp[0].in_features == cfg.view_channels * agent.relpose.columns + context_dim(agent.relpose, trail)
    other = dataclasses.replace(cfg, init_from=str(last), datasets=(), dagger_iterations=0, trail=not trail)
    if trail:  # an agent that reads the trail cannot start one that does not
        with pytest.raises(NavpipeError, match="trained with trail=true"):
            train_agent(other, tmp_path / "other", show_progress=False)
        assert not (tmp_path / "other").exists()
        return
    # One that does not may start one that does: the trail's inputs start at zero weight, the same actions.
    widened, _ = load_agent(train_agent(other, tmp_path / "other", show_progress=False))
    columns, context = torch.randn(5, net_dim(agent), agent.relpose.columns), torch.rand(5, context_dim(agent.relpose))
    trail_inputs = torch.rand(5, TRAIL_DIM)
    with torch.no_grad():
        torch.testing.assert_close(widened(columns, torch.cat([context, trail_inputs], 1)), agent(columns, context))


def test_stored_steps_are_encoded_once_and_read_back_for_the_same_shards_and_network(tmp_path, monkeypatch):
    import pipeline.training.relpose_agent as stage

    ds = _collect(tmp_path / "oracle", "oracle", episodes=2)
    net = RelPoseNet(**NET)
    first = stage.dataset_steps(net, ds.root, 0.9, cache=tmp_path / "cache")
    assert len(list((tmp_path / "cache").glob("*.safetensors"))) == 1

    def no_encoding(*args, **kwargs):
        raise AssertionError("encoded again")

    monkeypatch.setattr(stage, "labelled_steps", no_encoding)
    again = stage.dataset_steps(net, ds.root, 0.9, cache=tmp_path / "cache")
    assert torch.equal(first.columns, again.columns)
    for a, b in ((first.context, again.context), (first.labels, again.labels), (first.episode, again.episode)):
        np.testing.assert_array_equal(a, b)
    other = RelPoseNet(**NET)  # other weights, or another memory: the cache is not theirs
    for args in ((other, ds.root, 0.9), (net, ds.root, 0.5)):
        with pytest.raises(AssertionError, match="encoded again"):
            stage.dataset_steps(*args, cache=tmp_path / "cache")


def test_an_estimator_that_is_not_a_relative_pose_network_is_refused_before_anything_is_written(tmp_path):
    net = RelPoseNet(**NET)
    agent = RelPoseAgent(NET, context_dim(net))
    cfg = AgentConfig(estimator=str(save_checkpoint(tmp_path / "a", 0, agent)), datasets=("nowhere",))
    with pytest.raises(NavpipeError, match="not a relative-pose network"):
        train_agent(cfg, tmp_path / "run", show_progress=False)
    assert not (tmp_path / "run").exists()


# ------------------------------------------------------------------------------- the run folder's promises
def _agent_cfg(tmp_path, **fields) -> AgentConfig:
    if not (tmp_path / "oracle").exists():
        _collect(tmp_path / "oracle", "oracle", episodes=4)
        _collect(tmp_path / "held_out", "oracle", episodes=2, seed=5)
    base = dict(estimator=_estimator(tmp_path / "estimator"), datasets=(str(tmp_path / "oracle"),),
                validation_dataset=str(tmp_path / "held_out"), epochs=3, batch_size=16, hidden=16,
                dagger_iterations=2, dagger_episodes=2, actors=1, threads=1, env_config=TINY,
                steps_cache=str(tmp_path / "cache"))  # fmt: skip
    return AgentConfig(**{**base, **fields})


def _weights(run) -> dict[str, bytes]:
    return {p.name: (p / "model.safetensors").read_bytes() for p in sorted((run / "checkpoints").glob("ckpt_*"))}


def _train_killed(monkeypatch, cfg: AgentConfig, run, first_index: int, store_one: bool = False) -> None:
    """Train ``cfg`` into ``run``, killed when collection reaches the block of seed index ``first_index``: at
    its start, or with ``store_one`` after it stored one of the block's episodes."""
    import pipeline.training.relpose_agent as stage

    real = stage.collect

    def kill(c, show_progress=False):
        if c.first_index == first_index:
            if store_one:
                real(dataclasses.replace(c, episodes=1, episodes_per_shard=1), show_progress)
            raise KeyboardInterrupt
        real(c, show_progress)

    monkeypatch.setattr(stage, "collect", kill)
    with pytest.raises(KeyboardInterrupt):
        train_agent(cfg, run, show_progress=False)
    monkeypatch.undo()


def test_an_agent_run_killed_during_dagger_resumes_to_the_unkilled_runs_checkpoints(tmp_path, monkeypatch):
    from pipeline.cli import main

    cfg = _agent_cfg(tmp_path)
    train_agent(cfg, tmp_path / "unkilled", show_progress=False)
    _train_killed(monkeypatch, cfg, tmp_path / "killed", 2, store_one=True)  # iteration 2 stores one of its two
    assert sorted(_weights(tmp_path / "killed")) == ["ckpt_000000", "ckpt_000001"]
    assert main(["relpose-agent", "--resume", str(tmp_path / "killed"), "--quiet"]) == 0
    assert _weights(tmp_path / "killed") == _weights(tmp_path / "unkilled")
    dagger = RolloutDataset.open(tmp_path / "killed" / "dagger")
    indices = sorted(i for r in dagger.shards() for i in range(r.seed_index_start, r.seed_index_end))
    assert indices == [0, 1, 2, 3], "the refill played other seed indices"
    strip = ("wall_s",)
    lines = [{k: v for k, v in json.loads(x).items() if k not in strip}
             for x in (tmp_path / "killed" / "logs.jsonl").read_text().splitlines()]  # fmt: skip
    want = [{k: v for k, v in json.loads(x).items() if k not in strip}
            for x in (tmp_path / "unkilled" / "logs.jsonl").read_text().splitlines()]  # fmt: skip
    assert lines == want
    assert (tmp_path / "killed" / "tb").is_dir()


def test_two_agent_runs_in_one_folder_the_second_is_refused_naming_the_holder(tmp_path):
    from pipeline.checkpoints.run_folder import run_lock

    cfg = _agent_cfg(tmp_path, dagger_iterations=0)
    (tmp_path / "run").mkdir()
    held = pytest.raises(NavpipeError, match=f"another navpipe relpose-agent \\(pid {os.getpid()}\\)")
    with run_lock(tmp_path / "run", "relpose-agent"), held:
        train_agent(cfg, tmp_path / "run", show_progress=False)
    assert not (tmp_path / "run" / "config.yaml").exists()


@pytest.mark.parametrize(
    "item", ["view_channels=0", "learning_rate=-1", "max_episodes=-1", "hidden=0", "actors=0", "env_config.bogus=1",
             "resolution=32"],
)  # fmt: skip
def test_bad_agent_input_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, item):
    from pipeline.cli import main

    cfg = _agent_cfg(tmp_path)
    argv = ["relpose-agent", "--run", str(tmp_path / "run"), "--quiet", f"estimator={cfg.estimator}",
            f"datasets=[{cfg.datasets[0]}]", f"validation_dataset={cfg.validation_dataset}", "dagger_iterations=1",
            "env_config.resolution=16", item]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("damage", ["truncate", "flip", "swap"])
def test_a_damaged_or_misplaced_steps_cache_is_recomputed_and_said(tmp_path, capsys, damage):
    import pipeline.training.relpose_agent as stage

    one = _collect(tmp_path / "one", "oracle", episodes=2)
    two = _collect(tmp_path / "two", "oracle", episodes=2, seed=9)
    net = RelPoseNet(**NET)
    clean = stage.dataset_steps(net, one.root, 0.9, cache=tmp_path / "cache")
    (path,) = (tmp_path / "cache").glob("one-*.safetensors")
    data = bytearray(path.read_bytes())
    if damage == "truncate":
        path.write_bytes(bytes(data[: len(data) // 2]))
    elif damage == "flip":
        data[-10] ^= 0xFF
        data[-200] ^= 0xFF
        path.write_bytes(bytes(data))
    else:  # another dataset's cache file under this one's name
        stage.dataset_steps(net, two.root, 0.9, cache=tmp_path / "other")
        (other,) = (tmp_path / "other").glob("two-*.safetensors")
        path.write_bytes(other.read_bytes())
    capsys.readouterr()
    again = stage.dataset_steps(net, one.root, 0.9, cache=tmp_path / "cache")
    assert "computing the steps again" in capsys.readouterr().out
    assert torch.equal(clean.columns, again.columns)
    np.testing.assert_array_equal(clean.labels, again.labels)
    third = stage.dataset_steps(net, one.root, 0.9, cache=tmp_path / "cache")  # rewritten: read back quietly
    assert "computing" not in capsys.readouterr().out and torch.equal(third.columns, clean.columns)


# --------------------------------------------------------------------------------------- PPO fine-tuning
@pytest.mark.parametrize("confident", [False, True])
def test_ppo_fine_tuning_from_an_imitation_checkpoint_resumes_exactly(tmp_path, monkeypatch, confident):
    """PPO from a cloned agent (init_from): the critic warms up first, the actor then moves, the recomputed
    behaviour log-probs match the stored ones before the update, and a kill mid-collection resumes to the same
    checkpoints; with the fixed-rate memory and with the confident one."""
    import pipeline.training.relpose_agent as stage
    from pipeline.cli import main
    from pipeline.training.relpose_agent import ConfidentMemoryConfig, agent_memory
    from pipeline.training.relpose_agent_ppo import rollout

    memory = ConfidentMemoryConfig(_error_model_file(tmp_path) if confident else None)
    imitation = train_agent(_agent_cfg(tmp_path, dagger_iterations=0, confident_memory=memory), tmp_path / "bc",
                            show_progress=False)  # fmt: skip
    cfg = _agent_cfg(tmp_path, init_from=str(imitation), dagger_iterations=0, datasets=(), ppo_iterations=2,
                     ppo_episodes=2, sample_actions=True, critic_warmup=1, reward="dense",
                     confident_memory=memory)  # fmt: skip
    if confident:  # an imitation agent of the other memory cannot start it
        other = dataclasses.replace(cfg, confident_memory=ConfidentMemoryConfig())
        with pytest.raises(NavpipeError, match="another goal memory"):
            train_agent(other, tmp_path / "other", show_progress=False)
        assert not (tmp_path / "other").exists()
    train_agent(cfg, tmp_path / "unkilled", show_progress=False)
    lines = [json.loads(x) for x in (tmp_path / "unkilled" / "logs.jsonl").read_text().splitlines()]
    assert [line["version"] for line in lines] == [0, 1, 2]
    assert lines[1]["ppo/value_only"] == 1.0 and lines[2]["ppo/value_only"] == 0.0
    w = _weights(tmp_path / "unkilled")
    actor = [k for k in load_agent(tmp_path / "unkilled" / "checkpoints" / "ckpt_000001")[0].state_dict() if "mlp" in k]
    first, second = (
        load_agent(tmp_path / "unkilled" / "checkpoints" / f"ckpt_00000{i}")[0].state_dict() for i in (1, 2)
    )
    start = load_agent(imitation)[0].state_dict()
    assert all(torch.equal(first[k], start[k]) for k in actor), "the warm-up moved the actor"
    assert any(not torch.equal(second[k], first[k]) for k in actor), "PPO never moved the actor"

    # The learner's inputs at stored steps give the behaviour log-probs the actor stored
    episodes = stage._ppo_episodes(tmp_path / "unkilled", cfg, 1)
    agent, _ = load_agent(tmp_path / "unkilled" / "checkpoints" / "ckpt_000000")
    r = rollout(labelled_steps(agent.relpose, episodes, agent_memory(cfg)), episodes, "dense", cfg.env_config)
    with torch.no_grad():
        log_probs = torch.log_softmax(agent(r.steps.columns, torch.from_numpy(r.steps.context)), -1)
    np.testing.assert_allclose(log_probs.gather(1, r.actions[:, None])[:, 0], r.old_log_probs, atol=1e-3)

    _train_killed(monkeypatch, cfg, tmp_path / "killed", 2, store_one=True)  # in the second PPO block
    assert main(["relpose-agent", "--resume", str(tmp_path / "killed"), "--quiet"]) == 0
    assert _weights(tmp_path / "killed") == w


def test_ppo_without_sampled_actions_is_refused():
    with pytest.raises(ConfigError, match="needs sample_actions=true"):
        AgentConfig(ppo_iterations=1)


def test_a_vector_env_of_no_sub_envs_is_refused():
    with pytest.raises(ConfigError, match="envs_per_actor=0 must be at least 1"):
        AgentConfig(envs_per_actor=0)


# ------------------------------------------------------------------------------------------ SSL beside PPO
def test_ssl_strips_are_laid_out_as_the_network_reads_them_and_train_only_the_column_map():
    """The augmented views go back into the strip the policy's features come from, and the loss's gradient
    reaches the agent's column map and the projection, never the frozen network or the action MLP."""
    from pipeline.relpose.geometry import to_strip
    from pipeline.training.relpose_agent_ssl import column_contrast, column_ssl, strips, tuned

    views = np.random.default_rng(0).integers(0, 255, (3, 16, 16, 4, 3), dtype=np.uint8)  # (B, H, W, 4, 3)
    views = np.moveaxis(views, 3, 1)  # (B, 4, H, W, 3)
    expected = to_strip(views)  # (B, H, 4W, 3)
    got = strips(torch.from_numpy(views).permute(0, 1, 4, 2, 3))
    np.testing.assert_array_equal(got.permute(0, 2, 3, 1).numpy(), expected)

    torch.manual_seed(0)
    net = RelPoseNet(**NET)
    agent = RelPoseAgent(NET, context_dim(net), view_channels=4, hidden=8, critic=True)
    agent.relpose.load_state_dict(net.state_dict())
    cfg = SSLTrainConfig(enabled=True, batch_size=4)
    contrast = column_contrast(agent, cfg)
    episodes = [SimpleNamespace(data={v: views[:, k] for k, v in enumerate(VIEWS)})]
    ssl = column_ssl(contrast, net, episodes, cfg, image_size=16)
    out = ssl.loss(agent, torch.arange(3), torch.Generator().manual_seed(0))
    out.loss.backward()
    grads = {name for name, p in [*agent.named_parameters(), *contrast.named_parameters()] if p.grad is not None}
    assert grads == {"view.weight", "view.bias", *(f"projection.net.{i}.{w}" for i in (0, 2) for w in ("weight",
                     "bias"))}  # fmt: skip
    before = contrast.target_encoder.weight.clone()
    with torch.no_grad():
        agent.view.weight.add_(1.0)
    contrast.update_target(tuned(agent))
    moved = contrast.target_encoder.weight - before
    torch.testing.assert_close(moved, torch.full_like(moved, 1.0 - cfg.momentum))  # the EMA step, m = 0.999


@pytest.mark.parametrize("tune_top", [False, True])
def test_ppo_with_ssl_logs_the_contrast_after_the_warm_up_and_resumes_exactly(tmp_path, monkeypatch, tune_top):
    """SSL runs in the updates that move the actor, its projection and EMA branch are in the trainer state, and a
    run killed after an SSL update resumes to the unkilled run's checkpoints. With a tuned top, PPO and SSL move
    it, and the learner's columns at stored steps are the ones the moved top acted on."""
    import pipeline.training.relpose_agent as stage
    from pipeline.cli import main
    from pipeline.training.relpose_agent_ppo import rollout

    imitation = train_agent(_agent_cfg(tmp_path, dagger_iterations=0), tmp_path / "bc", show_progress=False)
    cfg = _agent_cfg(tmp_path, init_from=str(imitation), dagger_iterations=0, datasets=(), ppo_iterations=3,
                     ppo_episodes=2, sample_actions=True, critic_warmup=1, reward="sparse", tune_top=tune_top,
                     ssl=SSLTrainConfig(enabled=True, batch_size=4))  # fmt: skip
    train_agent(cfg, tmp_path / "unkilled", show_progress=False)
    lines = [json.loads(x) for x in (tmp_path / "unkilled" / "logs.jsonl").read_text().splitlines()]
    assert "ppo/ssl_loss" not in lines[1] and all(0 < line["ppo/ssl_loss"] < 10 for line in lines[2:])
    start, moved, last = (load_agent(tmp_path / "unkilled" / "checkpoints" / f"ckpt_00000{i}")[0] for i in (1, 2, 3))
    assert not torch.equal(start.view.weight, last.view.weight), "neither PPO nor SSL moved the column map"
    if tune_top:
        assert not torch.equal(start.top.columns.weight, last.top.columns.weight), "the top was not tuned"
        assert "agent/val_accuracy" not in lines[2]  # the held-out steps hold the frozen network's columns
    episodes = stage._ppo_episodes(tmp_path / "unkilled", cfg, 3)  # played by checkpoint 2, after an update
    r = rollout(labelled_steps(moved.relpose, episodes, 0.9), episodes, "sparse", cfg.env_config, moved)
    with torch.no_grad():
        logits = moved(r.columns(moved, torch.arange(len(r.actions))), torch.from_numpy(r.steps.context))
    log_probs = torch.log_softmax(logits, -1).gather(1, r.actions[:, None])[:, 0]
    np.testing.assert_allclose(log_probs, r.old_log_probs, atol=1e-3)
    _train_killed(monkeypatch, cfg, tmp_path / "killed", 4)  # at the third PPO block, after an SSL update
    assert main(["relpose-agent", "--resume", str(tmp_path / "killed"), "--quiet"]) == 0
    assert _weights(tmp_path / "killed") == _weights(tmp_path / "unkilled")


def test_a_tuned_top_without_an_imitation_init_or_with_dagger_is_refused():
    with pytest.raises(ConfigError, match="tune_top=true needs init_from, dagger_iterations=0"):
        AgentConfig(tune_top=True, ppo_iterations=1, sample_actions=True)


def test_ssl_without_ppo_is_refused():
    with pytest.raises(ConfigError, match="ssl.enabled=true needs ppo_iterations > 0"):
        AgentConfig(ssl=SSLTrainConfig(enabled=True))
