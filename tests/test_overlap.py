"""``overlap: true``: iteration k+1's block is played by checkpoint k while the learner updates on block k."""

from __future__ import annotations

import json

import pytest
from test_learner import kill_after_first_update_then_resume  # tests/ is on sys.path (rootdir conftest)

from pipeline.config import ConfigError, load_config
from pipeline.store import RolloutDataset
from pipeline.training.loop import Run, TrainConfig

TINY = [
    "episodes_per_iteration=4",
    "actors=1",
    "envs_per_actor=2",
    "threads=1",
    "model.hidden_size=32",
    "eval_episodes=0",
    "env_config.max_steps=12",
    "env_config.difficulty=easy",
    "env_config.layout={max_rooms: 3}",
    "overlap=true",
]


def played_by(run_dir) -> dict[int, set[int]]:
    """Seed block -> the policy versions that played its episodes."""
    out: dict[int, set[int]] = {}
    for ep in RolloutDataset.open(run_dir / "dataset").episodes(fields=["action"]):
        out.setdefault(int(ep.meta["seed_index"]) // 4, set()).add(int(ep.meta["policy_version"]))
    return out


def test_each_block_is_played_by_the_checkpoint_before_it_and_learned_once(tmp_path):
    run = Run.create(tmp_path / "run", load_config(TrainConfig, overrides=[*TINY, "iterations=3"]))
    run.train(show_progress=False)
    assert played_by(run.root) == {0: {0}, 1: {0}, 2: {1}}  # no block 3: the last iteration starts nothing
    logs = [json.loads(line) for line in (run.root / "logs.jsonl").read_text().splitlines()]
    assert [r["policy_lag"] for r in logs] == [0, 1, 1]
    assert [r["episodes"] for r in logs] == [4, 4, 4]  # block k only, though block k+1 was being written
    ds = RolloutDataset.open(run.root / "dataset")
    assert sum(len(ep) for ep in ds.episodes(fields=["action"])) == sum(r["frames"] for r in logs)


def test_resume_after_kill_refills_with_the_same_players(tmp_path):
    """SIGKILL while checkpoint 1 exists and block 2 may be half played; --resume ends as an unkilled run."""
    run_dir = tmp_path / "run"
    kill_after_first_update_then_resume(run_dir, ["iterations=4", *TINY])
    versions = [json.loads(line)["version"] for line in (run_dir / "logs.jsonl").read_text().splitlines()]
    assert versions == [1, 2, 3, 4]
    assert played_by(run_dir) == {0: {0}, 1: {0}, 2: {1}, 3: {2}}
    ids = [(e.meta["seed"], e.meta["seed_index"]) for e in RolloutDataset.open(run_dir / "dataset").episodes()]
    assert len(ids) == len(set(ids)) == 16


def test_overlap_is_ppo_on_local_actors():
    for bad in (["algo=bc", "imitation.datasets=[x]"], ["ray=local"]):
        with pytest.raises(ConfigError, match="overlap"):
            load_config(TrainConfig, overrides=["overlap=true", *bad])
