"""The learner through the store: log-prob replay, reward recomputation, PPO+SSL updates, resume after kill."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from pipeline.algos.rewards import imagenav_rewards
from pipeline.algos.trainer import Learner
from pipeline.checkpoints.files import load_agent
from pipeline.config import ConfigError, load_config
from pipeline.store import RolloutDataset
from pipeline.training.loop import Run, TrainConfig

TINY = [
    "episodes_per_iteration=4",
    "actors=1",
    "envs_per_actor=2",
    "model.hidden_size=32",
    "eval_episodes=0",
    "env_config.max_steps=12",
    "env_config.difficulty=easy",
    "env_config.layout={max_rooms: 3}",
]


def tiny_run(root: Path, *overrides: str) -> Run:
    return Run.create(root, load_config(TrainConfig, overrides=[*TINY, *overrides]))


@pytest.fixture(scope="module", params=["episodic", "inconsistent"])
def one_iteration(request, tmp_path_factory):
    """A run that played checkpoint 0 for one iteration (and learned from it)."""
    run = tiny_run(tmp_path_factory.mktemp(request.param) / "run", "iterations=1", f"augment.mode={request.param}")
    run.train(show_progress=False)
    return run


def test_learner_recomputes_the_stored_log_probs(one_iteration):
    """docs/ARCHITECTURE.md section 5: the learner, loading the behaviour checkpoint, gets policy.log_prob to 1e-5."""
    run = one_iteration
    episodes = list(RolloutDataset.open(run.dataset_root).episodes(policy_version=0))
    assert len(episodes) == 4 and sum(len(e) for e in episodes) > 4
    agent, ckpt = load_agent(run.root / "checkpoints" / "ckpt_000000")
    assert ckpt.version == 0
    recomputed, stored, mask = Learner(agent, run.cfg, run.train_env_config).recompute_log_probs(episodes)
    diff = (recomputed - stored).abs()[mask]
    assert diff.max().item() < 1e-5, diff.max().item()


def test_bf16_precision_recomputes_the_stored_log_probs_to_bf16_rounding(one_iteration):
    """precision=bf16 runs the encoder's convolutions in bfloat16: the log-probs move off the stored float32
    ones (so it is really on), but only by rounding; an unknown precision is a config error."""
    run = one_iteration
    episodes = list(RolloutDataset.open(run.dataset_root).episodes(policy_version=0))
    agent, _ = load_agent(run.root / "checkpoints" / "ckpt_000000")
    cfg = load_config(TrainConfig, overrides=[*TINY, "precision=bf16"])
    learner = Learner(agent, cfg, run.train_env_config)
    assert learner.agent.encoder.compute_dtype is torch.bfloat16
    recomputed, stored, mask = learner.recompute_log_probs(episodes)
    diff = (recomputed - stored).abs()[mask]
    assert 0 < diff.max().item() < 0.05, diff.max().item()
    assert load_agent(run.root / "checkpoints" / "ckpt_000000")[0].encoder.compute_dtype is None  # not stored
    with pytest.raises(ConfigError, match="precision='fp16' is not one of"):
        load_config(TrainConfig, overrides=[*TINY, "precision=fp16"])


def test_rewards_recomputed_from_info_match_the_env(one_iteration):
    run = one_iteration
    for episode in RolloutDataset.open(run.dataset_root).episodes():
        dense = imagenav_rewards(episode, "dense", run.train_env_config)
        np.testing.assert_allclose(dense, episode.data["next.reward"].reshape(-1), atol=1e-5)
        sparse = imagenav_rewards(episode, "sparse", run.train_env_config)
        success = episode.next_info("success").reshape(-1)
        np.testing.assert_allclose(sparse, np.where(success, 2.49, -0.01), atol=1e-6)


def test_one_iteration_wrote_checkpoint_and_log(one_iteration):
    run = one_iteration
    lines = [json.loads(line) for line in (run.root / "logs.jsonl").read_text().splitlines()]
    assert [r["version"] for r in lines] == [1]
    record = lines[0]
    for key in ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction", "explained_variance"):
        assert key in record and np.isfinite(record[key]) or key == "explained_variance"
    assert record["entropy"] == pytest.approx(np.log(4), abs=0.05)  # a fresh policy is near uniform
    actions = np.concatenate([ep.data["action"].reshape(-1) for ep in RolloutDataset.open(run.dataset_root).episodes()])
    shares = [record[f"actions/{a}"] for a in ("stop", "forward", "turn_left", "turn_right")]
    np.testing.assert_allclose(shares, np.bincount(actions, minlength=4) / actions.size)
    if "forward/collided" in record:  # a move is at most one 0.25 m step, towards or away from the goal
        assert 0.0 <= record["forward/collided"] <= 1.0
        assert -0.25 - 1e-3 <= record["forward/geodesic_change"] <= 0.25 + 1e-3
    assert (run.root / "checkpoints" / "ckpt_000001" / "model.safetensors").is_file()


def test_train_env_overrides_reach_the_actors_but_not_the_evaluation(tmp_path):
    run = tiny_run(
        tmp_path / "run",
        "iterations=1",
        "eval_episodes=2",
        "model.stop_logit_bias=-2",
        "train_env_overrides={start_distance: [0.5, 1.4]}",
    )
    run.train(show_progress=False)
    trained = list(RolloutDataset.open(run.dataset_root).episodes())
    assert trained and {ep.meta["difficulty"] for ep in trained} == {"near"}
    assert all(0.5 - 1e-3 <= ep.meta["geodesic_start_distance"] <= 1.4 + 1e-3 for ep in trained)
    evaluated = list(RolloutDataset.open(run.root / "eval" / "v000001" / "dataset").episodes())
    assert len(evaluated) == 2 and {ep.meta["difficulty"] for ep in evaluated} == {"easy"}
    assert load_agent(run.root)[0].kwargs["stop_logit_bias"] == -2


def test_ssl_and_blind_updates(tmp_path, one_iteration):
    episodes = list(RolloutDataset.open(one_iteration.dataset_root).episodes())
    for overrides, check in (
        (["ssl.enabled=true", "ssl.batch_size=8"], lambda s: 0.0 <= s["ssl_accuracy"] <= 1.0 and s["ssl_loss"] > 0),
        (["model.blind=true"], lambda s: np.isfinite(s["policy_loss"])),
    ):
        cfg = load_config(TrainConfig, overrides=[*TINY, *overrides])
        run = Run(tmp_path, cfg)
        from pipeline.training.loop import build_agent

        agent = build_agent(cfg, run.image_size)
        before = [p.detach().clone() for p in agent.parameters()]
        stats = Learner(agent, cfg, run.train_env_config).update(episodes)
        assert check(stats), stats
        assert any(not torch.equal(a, b) for a, b in zip(before, agent.parameters(), strict=True))


@pytest.mark.parametrize(
    "overrides, field",
    [
        (["episodes_per_iteration=1"], "num_minibatches"),
        (["ppo.clip_coef=-1"], "clip_coef"),
        (["augment.mode=sometimes"], "augment.mode"),
        (["no_such=1"], "no_such"),
    ],
)
def test_bad_train_config(overrides, field):
    with pytest.raises(ConfigError, match=field):
        load_config(TrainConfig, overrides=overrides)


def kill_after_first_update_then_resume(run_dir: Path, overrides: list[str]) -> None:
    """``navpipe train --run run_dir overrides``, SIGKILLed (with its actors) once checkpoint 1 exists, then
    ``--resume`` to the end; fails if either command does."""
    cmd = [sys.executable, "-m", "pipeline.cli", "train", "--quiet", "--run", str(run_dir), *overrides]
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.time() + 240
    while not (run_dir / "checkpoints" / "ckpt_000001").exists():
        assert proc.poll() is None, proc.stderr.read().decode()
        assert time.time() < deadline, "first checkpoint never appeared"
        time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    result = subprocess.run(
        [sys.executable, "-m", "pipeline.cli", "train", "--quiet", "--resume", str(run_dir)],
        capture_output=True,
        text=True,
        timeout=400,
    )
    assert result.returncode == 0, result.stderr


def test_resume_after_kill(tmp_path):
    """SIGKILL the trainer after its first update; --resume finishes with nothing lost or duplicated."""
    run_dir = tmp_path / "run"
    kill_after_first_update_then_resume(run_dir, ["iterations=3", *TINY])
    versions = [json.loads(line)["version"] for line in (run_dir / "logs.jsonl").read_text().splitlines()]
    assert versions == [1, 2, 3]
    ds = RolloutDataset.open(run_dir / "dataset")
    for version in range(3):
        assert ds.counts(policy_version=version)["episodes"] == 4, version
    ids = [(e.meta["seed"], e.meta["seed_index"]) for e in ds.episodes(fields=["action"])]
    assert len(ids) == len(set(ids)) == 12


def test_icemaze_learner_recomputes_the_stored_log_probs(tmp_path):
    """The same replay check for the IceMaze agent (LSTM, Gaussian actions stored unclipped)."""
    run = Run.create(
        tmp_path / "ice",
        load_config(
            TrainConfig,
            overrides=[
                "env=icemaze",
                "reward=progress",
                "iterations=1",
                "episodes_per_iteration=2",
                "actors=1",
                "envs_per_actor=2",
                "model.hidden_size=32",
                "eval_episodes=0",
                "env_config.max_steps=6",
            ],
        ),
    )
    run.train(show_progress=False)
    episodes = list(RolloutDataset.open(run.dataset_root).episodes(policy_version=0))
    agent, _ = load_agent(run.root / "checkpoints" / "ckpt_000000")
    recomputed, stored, mask = Learner(agent, run.cfg, run.train_env_config, "icemaze").recompute_log_probs(episodes)
    assert mask.sum() == 12
    assert (recomputed - stored).abs()[mask].max().item() < 1e-5
    record = json.loads((run.root / "logs.jsonl").read_text().splitlines()[0])
    assert -2.0 <= record["mean_reward"] <= 1.0  # progress reward: +1 or -2 per step (the seed's reward 2)
    assert "sr/overall" in record and "sr/icy_left" in record or "sr/icy_right" in record
