"""A resumed BC run learns from the labelled shards it started with, whatever was added to its datasets since.

IceMaze without images keeps these fast; the kill is a KeyboardInterrupt right after checkpoint 1 is logged.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import torch

from pipeline.actors.collect import CollectConfig, collect
from pipeline.checkpoints.files import load_agent
from pipeline.config import load_config
from pipeline.errors import NavpipeError
from pipeline.training.loop import Run, TrainConfig

ICE = {"max_steps": 8, "render_images": False}
ICE_BC = [
    "env=icemaze", "algo=bc", "eval_episodes=0", "iterations=2", "env_config.max_steps=8",
    "env_config.render_images=false", "model.hidden_size=32", "model.use_images=false",
    "model.action_head=bounded", "imitation.steps_per_iteration=2", "imitation.batch_episodes=2",
]  # fmt: skip


def add_oracle_episodes(root: Path, first: int, count: int) -> None:
    """``count`` IceMaze oracle episodes from seed index ``first`` into ``root``, two a shard."""
    cfg = CollectConfig(
        env="icemaze", policy="oracle", episodes=count, first_index=first, actors=1, in_process=True,
        out=str(root), episodes_per_shard=2, env_config=ICE, formats=("mcap",),
    )  # fmt: skip
    collect(cfg, show_progress=False)


def killed_after_first_iteration(root: Path, cfg: TrainConfig, monkeypatch) -> None:
    """Train ``cfg`` in ``root`` and stop it as a kill would, once checkpoint 1 is written and logged."""
    real_log = Run.log

    def log_then_kill(self: Run, record: dict, writer) -> None:
        real_log(self, record, writer)
        raise KeyboardInterrupt

    monkeypatch.setattr(Run, "log", log_then_kill)
    with pytest.raises(KeyboardInterrupt):
        Run.create(root, cfg).train(show_progress=False)
    monkeypatch.undo()


def assert_same_weights(a: Path, b: Path) -> None:
    want, _ = load_agent(a)
    got, _ = load_agent(b)
    for name, value in want.state_dict().items():
        torch.testing.assert_close(got.state_dict()[name], value, atol=1e-6, rtol=0, msg=f"{name} differs")


def test_bc_resume_reads_the_shards_it_started_with(tmp_path, monkeypatch):
    labels = tmp_path / "oracle"
    add_oracle_episodes(labels, 0, 4)
    cfg = load_config(TrainConfig, overrides=[*ICE_BC, f"imitation.datasets=[{labels}]"])
    unkilled = Run.create(tmp_path / "unkilled", cfg)
    unkilled.train(show_progress=False)

    killed = tmp_path / "killed"
    killed_after_first_iteration(killed, cfg, monkeypatch)
    add_oracle_episodes(labels, 4, 2)  # the dataset grows while the run is down
    Run.resume(killed).train(show_progress=False)

    assert_same_weights(unkilled.root / "checkpoints" / "ckpt_000002", killed / "checkpoints" / "ckpt_000002")
    logs = [json.loads(line) for line in (killed / "logs.jsonl").read_text().splitlines()]
    assert [r["labelled_frames"] for r in logs] == [r["labelled_frames"] for r in logs[:1]] * 2
    frozen = json.loads((killed / "imitation_shards.json").read_text())
    assert [e["episodes"] for e in frozen] == [2, 2] and all(e["files"] for e in frozen)


def test_bc_resume_refuses_a_shard_that_is_gone(tmp_path, monkeypatch):
    labels = tmp_path / "oracle"
    add_oracle_episodes(labels, 0, 4)
    cfg = load_config(TrainConfig, overrides=[*ICE_BC, f"imitation.datasets=[{labels}]"])
    killed_after_first_iteration(tmp_path / "run", cfg, monkeypatch)
    first = json.loads((tmp_path / "run" / "imitation_shards.json").read_text())[0]["shard_id"]
    shutil.rmtree(labels)
    add_oracle_episodes(labels, 2, 2)  # recollected: the shard of indices 0..1 is no longer there
    with pytest.raises(NavpipeError, match=f"shard {first} .* is gone since this run started") as info:
        Run.resume(tmp_path / "run").train(show_progress=False)
    assert "\n" not in str(info.value) and "start a new run" in str(info.value)
