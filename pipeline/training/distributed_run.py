"""``navpipe train`` under torchrun: R learner ranks on one run folder, rank 0 its only writer.

Rank 0 holds the run lock, drives each iteration's collection (local actor processes, or Ray actors with
``ray=...``), writes checkpoints, logs and TensorBoard events, and runs the evaluations; the other ranks wait for
it at each of those steps (:meth:`Ranks.on_main`), and an error on rank 0 stops them all with its message. Every
rank reads its own part of the iteration's episodes (``rank_episodes.py``) and all of them run the update
(``ddp.py``). So the run folder, its dataset included, must be on storage every node sees at the same path.

Every rank starts from the latest checkpoint (weights, optimiser, generator), so ``--resume`` goes on under
torchrun exactly as on one process. torchrun's own restarts (``--max-restarts``) rerun the same command line: a
start whose run folder already holds this very config continues it, as ``--resume`` would.

What does not train on ranks is refused on every rank before any of them joins or writes (:func:`check_ranked`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import re
from pathlib import Path

import torch

from pipeline.actors.ray_actors import ray_cluster
from pipeline.checkpoints.run_folder import held_run
from pipeline.config import ConfigError, from_dict, read_yaml_mapping, to_dict
from pipeline.store import RolloutDataset
from pipeline.store.manifest import is_dataset
from pipeline.training.ddp import DistributedLearner
from pipeline.training.loop import Run, TrainConfig
from pipeline.training.rank_episodes import global_episodes, read_share
from pipeline.training.ranks import Ranks, torchrun_ranks, torchrun_world_size


def check_ranked(cfg: TrainConfig, world: int) -> None:
    """Refuse, in one line, a config that cannot train on ``world`` ranks; every other option trains as on one
    process (tests/test_torchrun.py)."""
    if cfg.algo != "ppo":  # behaviour cloning's steps have no rank-summed form (DistributedLearner)
        raise ConfigError(f"algo={cfg.algo} trains on one process: launch it without torchrun")
    if cfg.overlap:  # the background collection would reach rank 0's collectives from a second thread
        raise ConfigError("overlap=true trains on one process: launch it without torchrun, or set overlap=false")
    if re.fullmatch(r"cuda:\d+", cfg.device):
        raise ConfigError(
            f"device={cfg.device}: under torchrun each rank takes the GPU of its LOCAL_RANK; set device=cuda or "
            "device=auto"
        )
    if cfg.episodes_per_iteration < world:
        raise ConfigError(
            f"episodes_per_iteration={cfg.episodes_per_iteration} is below the {world} ranks: each rank learns "
            "from whole episodes of its own; collect more per iteration or start fewer ranks"
        )


class DistributedRun(Run):
    """A :class:`Run` whose learner is spread over torchrun's ranks; rank 0 does everything else."""

    def __init__(self, root: Path, cfg: TrainConfig, ranks: Ranks) -> None:
        check_ranked(cfg, ranks.world)
        super().__init__(root, cfg)
        self.ranks = ranks

    def train(self, show_progress: bool = True) -> Path:
        """Rank 0 takes the run lock (held to the end) and clears killed writes; then every rank trains."""
        with contextlib.ExitStack() as held:

            def lock() -> None:
                held.enter_context(held_run(self.root, "train"))

            self.ranks.on_main(lock)
            return self._train(show_progress and self.ranks.main)

    # ---------------------------------------------------------------------------------- rank 0's work
    def make_learner(self, agent: torch.nn.Module) -> DistributedLearner:
        return DistributedLearner(agent, self.cfg, self.train_env_config, self.cfg.env, self.ranks)

    def write_checkpoint(self, version: int, agent: torch.nn.Module, **fields) -> Path:
        write = super().write_checkpoint
        return self.ranks.on_main(lambda: write(version, agent, **fields))

    def collect_for(self, version: int, checkpoint: Path) -> None:
        collect = super().collect_for
        self.ranks.on_main(lambda: collect(version, checkpoint))

    def evaluate(self, checkpoint: Path, version: int) -> dict[str, float]:
        evaluate = super().evaluate
        return self.ranks.on_main(lambda: evaluate(checkpoint, version))

    def log(self, record: dict, writer) -> None:
        if self.ranks.main:
            super().log(record, writer)

    def _tensorboard(self):
        return super()._tensorboard() if self.ranks.main else None

    def _recover_log(self, checkpoint: Path, writer) -> None:
        recover = super()._recover_log
        self.ranks.on_main(lambda: recover(checkpoint, writer))

    # ---------------------------------------------------------------------------------- every rank's work
    def episodes_for(self, version: int, fields: list[str] | None = None) -> list:
        """The iteration's episodes in seed order, as on one process: this rank's share decoded, the rest stubs."""
        versions = list(range(max(0, version - self.cfg.max_policy_lag), version + 1))
        roots = sorted(root for root in {self.dataset_for(v) for v in versions} if is_dataset(root))
        datasets = [RolloutDataset.open(root) for root in roots]
        local = read_share(datasets, versions, self.ranks.rank, self.ranks.world, fields)
        return global_episodes(self.ranks, local)


def _restarted_with(root: Path, cfg: TrainConfig) -> bool:
    """Whether torchrun restarted this command on a run it had started: same folder, same config."""
    if int(os.environ.get("TORCHELASTIC_RESTART_COUNT", "0")) < 1 or not (root / "config.yaml").is_file():
        return False
    return to_dict(from_dict(TrainConfig, read_yaml_mapping(root / "config.yaml"))) == to_dict(cfg)


def open_run(root: Path, cfg: TrainConfig | None, ranks: Ranks) -> DistributedRun:
    """The run every rank trains: ``cfg`` None resumes ``root``; otherwise rank 0 creates it first."""
    if cfg is None:
        run = Run.resume(root)
        return DistributedRun(run.root, run.cfg, ranks)

    def create() -> None:
        if not _restarted_with(root, cfg):
            Run.create(root, cfg)

    ranks.on_main(create)
    return DistributedRun(root, cfg, ranks)


def train_on_ranks(root: Path, cfg: TrainConfig | None, ray: str | None, show_progress: bool) -> tuple[bool, Path]:
    """``navpipe train`` on this rank; returns (whether this is rank 0, the latest checkpoint)."""
    check_ranked(cfg if cfg is not None else Run.resume(root).cfg, torchrun_world_size())
    with torchrun_ranks() as ranks:
        run = open_run(root, cfg, ranks)
        if ray is not None:
            run.cfg = dataclasses.replace(run.cfg, ray=ray)
        actors = ray_cluster(run.cfg.ray, run.cfg.actors) if run.cfg.ray and ranks.main else contextlib.nullcontext()
        with actors:
            return ranks.main, run.train(show_progress=show_progress)
