"""``navpipe train --resume`` is exact: it refills the missing seed block and redoes a lost evaluation.

Kills are simulated at the exact point that matters (a dataset holding one
actor's part of an iteration; an exception inside the final evaluation), so the tests are deterministic.
"""

from __future__ import annotations

import dataclasses
import fcntl
import json
import os
import shutil
import subprocess
import time
from pathlib import Path

import pytest
import torch
from test_learner import TINY as LEARNER_TINY  # tests/ is on sys.path (rootdir conftest, no package)

from pipeline.actors.actor import ActorTask, play
from pipeline.actors.collect import _probe_schema
from pipeline.actors.envs import env_entry
from pipeline.checkpoints.files import load_agent
from pipeline.config import load_config
from pipeline.errors import NavpipeError
from pipeline.store import RolloutDataset
from pipeline.store.manifest import config_hash
from pipeline.store.shards import _pid_alive
from pipeline.training import evaluate as evaluate_module
from pipeline.training import loop
from pipeline.training.loop import Run, TrainConfig

TINY = ["iterations=1", *LEARNER_TINY]  # the learner tests' tiny ImageNav run, one iteration


def _seed_indices(root: Path, version: int) -> list[int]:
    ds = RolloutDataset.open(root)
    return sorted(ep.meta["seed_index"] for ep in ds.episodes(policy_version=version, fields=["action"]))


def _store_part_of_iteration(run: Run, checkpoint: Path, first: int, count: int) -> None:
    """What a killed multi-actor iteration leaves: actor 1 committed seed indices [first, first+count), actor 0
    nothing."""
    entry = env_entry(run.cfg.env)
    config = run.train_env_config
    RolloutDataset.open_for_append(run.dataset_root, entry.gym_id, config, _probe_schema(entry, config))
    task = ActorTask(
        actor=1,
        env=run.cfg.env,
        env_config=config,
        env_config_hash=config_hash(config),
        policy=str(checkpoint),
        root=str(run.dataset_root),
        formats=tuple(run.cfg.formats),
        seed=run.cfg.seed,
        first_index=first,
        episodes=count,
        num_envs=run.cfg.envs_per_actor,
        episodes_per_shard=run.cfg.episodes_per_iteration,
    )
    play(task)


def test_resume_refills_exactly_the_missing_seed_block(tmp_path):
    unkilled = Run.create(tmp_path / "unkilled", load_config(TrainConfig, overrides=TINY))
    unkilled.train(show_progress=False)

    # The killed run: checkpoint 0 written, one actor's half of iteration 0 committed, the other's not.
    killed = tmp_path / "killed"
    (killed / "checkpoints").mkdir(parents=True)
    shutil.copy(unkilled.root / "config.yaml", killed / "config.yaml")
    shutil.copytree(unkilled.root / "checkpoints" / "ckpt_000000", killed / "checkpoints" / "ckpt_000000")
    (killed / "checkpoints" / "latest").write_text("ckpt_000000")
    run = Run.resume(killed)
    _store_part_of_iteration(run, killed / "checkpoints" / "ckpt_000000", first=2, count=2)
    assert _seed_indices(run.dataset_root, 0) == [2, 3]

    Run.resume(killed).train(show_progress=False)
    assert _seed_indices(run.dataset_root, 0) == [0, 1, 2, 3], "the top-up played other seeds"
    want, _ = load_agent(unkilled.root / "checkpoints" / "ckpt_000001")
    got, _ = load_agent(killed / "checkpoints" / "ckpt_000001")
    for name, value in want.state_dict().items():
        assert torch.equal(value, got.state_dict()[name]), f"{name} differs from the unkilled run"


def test_resume_redoes_a_final_evaluation_killed_half_way(tmp_path, monkeypatch):
    run = Run.create(tmp_path / "run", load_config(TrainConfig, overrides=[*TINY, "eval_episodes=2"]))
    real, real_collect = evaluate_module.evaluate_checkpoint, evaluate_module.collect

    def in_process(cfg, show_progress=False):  # evaluations play in this process: no actor start-up to wait for
        return real_collect(dataclasses.replace(cfg, actors=1, in_process=True), show_progress)

    monkeypatch.setattr(evaluate_module, "collect", in_process)

    def killed_half_way(checkpoint, out, **kwargs):
        real(checkpoint, out, **{**kwargs, "episodes": 1})  # one of two episodes stored, then the kill
        (Path(out) / "results.json").unlink()
        raise KeyboardInterrupt

    monkeypatch.setattr(evaluate_module, "evaluate_checkpoint", killed_half_way)
    monkeypatch.setattr(loop, "evaluate_checkpoint", killed_half_way, raising=False)
    with pytest.raises(KeyboardInterrupt):
        run.train(show_progress=False)
    assert not (run.root / "logs.jsonl").exists() or not (run.root / "logs.jsonl").read_text().strip()
    monkeypatch.undo()
    monkeypatch.setattr(evaluate_module, "collect", in_process)

    Run.resume(run.root).train(show_progress=False)
    records = [json.loads(line) for line in (run.root / "logs.jsonl").read_text().splitlines()]
    assert [r["version"] for r in records] == [1]
    assert "eval/sr/overall" in records[0] and "eval/spl/overall" in records[0], sorted(records[0])
    # Redone from scratch, not appended to the half-written one: exactly episodes 0 and 1 of the test seed.
    assert _seed_indices(run.root / "eval" / "v000001" / "dataset", 1) == [0, 1]


def test_checkpoint_leftovers_of_killed_writers_are_removed_and_one_trainer_per_run(tmp_path):
    from pipeline.checkpoints.files import save_checkpoint
    from pipeline.training.loop import build_agent

    run = Run.create(tmp_path / "run", load_config(TrainConfig, overrides=TINY))
    save_checkpoint(run.root, 1, build_agent(run.cfg, run.image_size))  # the run is done: train only tidies up
    folder = run.root / "checkpoints"
    (folder / ".tmp-ckpt_000002-4242").mkdir()  # a checkpoint write killed before its rename
    (folder / ".tmp-ckpt_000002-4242" / "model.safetensors").write_bytes(b"half")
    (folder / ".latest-4242").write_text("ckpt_000002")  # killed before replacing `latest`
    with open(run.root / "train.lock", "a") as other:  # another trainer holds the run
        fcntl.flock(other.fileno(), fcntl.LOCK_EX)
        with pytest.raises(NavpipeError, match="another navpipe train"):
            Run.resume(run.root).train(show_progress=False)
    assert (folder / ".tmp-ckpt_000002-4242").exists(), "a live trainer's temporaries were touched"
    Run.resume(run.root).train(show_progress=False)
    assert sorted(p.name for p in folder.iterdir()) == ["ckpt_000001", "latest"]


def test_zombie_writers_count_as_dead(tmp_path):
    child = subprocess.Popen(["true"])
    try:
        for _ in range(200):  # wait until it has exited (and is a zombie: nobody has waited for it yet)
            stat = Path(f"/proc/{child.pid}/stat").read_text()
            if stat.rsplit(")", 1)[1].split()[0] == "Z":
                break
            time.sleep(0.01)
        assert not _pid_alive(child.pid), "a zombie is not a live writer"
    finally:
        child.wait()
    assert _pid_alive(os.getpid())


def test_collect_refills_a_gap_and_refuses_stored_indices(tmp_path):
    """The refill the resume relies on: an explicit first_index plays exactly that block, never a stored one."""
    from pipeline.actors import CollectConfig, collect

    def block(first: int, episodes: int) -> CollectConfig:
        return CollectConfig(
            env="synthetic",
            policy="random",
            episodes=episodes,
            first_index=first,
            actors=1,
            in_process=True,
            formats=("mcap",),
            out=str(tmp_path / "ds"),
            env_config={"resolution": 8, "max_steps": 5},
        )

    collect(block(2, 2), show_progress=False)  # what one actor of a killed iteration committed
    collect(block(0, 2), show_progress=False)  # the refill of the other's part
    with pytest.raises(NavpipeError, match="already holds seed indices 3..3"):
        collect(block(3, 2), show_progress=False)
    ds = RolloutDataset.open(tmp_path / "ds")
    assert sorted(ep.meta["seed_index"] for ep in ds.episodes(fields=["action"])) == [0, 1, 2, 3]
    collect(dataclasses.replace(block(0, 1), first_index=None), show_progress=False)  # unset: continues
    assert RolloutDataset.open(tmp_path / "ds").next_seed_index(0) == 5
