"""``navpipe train``: on-policy PPO through the store, one iteration at a time, resumable at any point.

A run folder holds ``config.yaml``, ``dataset/`` (the run's rollout store), ``checkpoints/`` and ``logs.jsonl``
(plus TensorBoard events under ``tb/``). Iteration k:

1. actors play checkpoint k into ``dataset/`` through the same code path as ``navpipe collect``: the
   ``episodes_per_iteration`` episodes of the iteration's own block of seed indices (a resumed iteration
   plays exactly the indices of its block that are missing, so it ends with the same episodes);
2. the learner reads only those shards (or, with ``max_policy_lag`` > 0, shards of versions k-lag..k, whose
   stored behaviour log-probs keep the PPO ratio right), updates, and writes checkpoint k+1 atomically;
3. one JSONL line records losses, SR/SPL by difficulty of the iteration's episodes, frames and rates.

Killed anywhere, ``navpipe train --resume RUN`` restarts from the latest checkpoint: committed shards of the
current version are kept and the missing ones refilled, an evaluation the kill interrupted is redone, and
nothing is played or learned twice (imitation reads the labelled shards recorded in ``imitation_shards.json``
when the run started, whatever was added to their datasets since). The run folder is train's alone: one trainer at
a time holds its ``run.lock`` (pipeline/checkpoints/run_folder.py), and under it a start clears the temporaries of
killed checkpoint writes.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from pipeline.actors.actor import contiguous_runs
from pipeline.actors.collect import CollectConfig, collect
from pipeline.actors.envs import env_entry, resolve_env_config
from pipeline.algos.imitation import (
    FROZEN_SHARDS,
    EpisodeCache,
    LabelShard,
    label_shards,
    labelled_frames,
    load_frozen_shards,
    open_label_datasets,
    save_frozen_shards,
    shard_batches,
    validation_episodes,
)
from pipeline.algos.tasks import IMAGENAV_VIEWS
from pipeline.algos.trainer import Learner
from pipeline.checkpoints.files import checkpoint_dir, load_agent, load_trainer_state, save_checkpoint
from pipeline.checkpoints.folders import latest_checkpoint
from pipeline.checkpoints.run_folder import (
    append_log,
    check_new_run,
    check_owner,
    held_run,
    run_lock,
    tensorboard,
    unlogged_record,
)
from pipeline.config import from_dict, read_yaml_mapping, save_config, to_dict
from pipeline.errors import NavpipeError
from pipeline.metrics import episode_summary
from pipeline.store import RolloutDataset, covered_seed_indices
from pipeline.store.manifest import is_dataset
from pipeline.training.agents import build_agent, check_init_agent
from pipeline.training.background import BackgroundCollection
from pipeline.training.config import TrainConfig
from pipeline.training.evaluate import evaluate_checkpoint

STAGE = "train"


def check_new_train_run(root: Path) -> None:
    """Refuse a new run in a folder another stage owns or that holds a train run: its checkpoints, or the config
    a start wrote before its first checkpoint (a second start would rewrite the first's record)."""
    check_new_run(root, STAGE)
    if (root / "config.yaml").exists():
        raise NavpipeError(f"{root} already holds a run; continue it with --resume {root} or pick a new --run")


class Run:
    """One training run folder: config, dataset, checkpoints, logs."""

    def __init__(self, root: Path, cfg: TrainConfig):
        self.root = root
        self.cfg = cfg
        entry = env_entry(cfg.env)
        # An env with a split trains on training scenes and evaluates on held-out ones.
        self.train_split, self.eval_split = entry.train_split, entry.eval_split
        self.entry = entry
        # What the training actors are given in the first phase (collect resolves it again); evaluation gets
        # env_config alone.
        self.train_env_values = self.train_env_values_for(0)
        self.train_env_config = resolve_env_config(entry, self.train_env_values, self.train_split)
        self.image_size = int(self.train_env_config.get("resolution", 64))
        self._cache: EpisodeCache | None = None  # imitation.in_memory: decoded labelled episodes
        self.dataset_root = root / "dataset"

    @classmethod
    def create(cls, root: str | Path, cfg: TrainConfig) -> Run:
        """A new run folder; every input is checked first, so bad input leaves nothing that blocks a rerun. The
        folder is claimed for train under its lock before its config is written."""
        root = Path(root)
        check_new_train_run(root)
        run = cls(root, cfg)
        run.label_datasets(run.initial_agent())
        with run_lock(root, STAGE):
            check_new_train_run(root)  # again, now that no one else can write
            save_config(cfg, root / "config.yaml")
        return run

    @classmethod
    def resume(cls, root: str | Path) -> Run:
        root = Path(root)
        check_owner(root, STAGE)
        if not (root / "config.yaml").is_file():
            raise NavpipeError(f"{root} is not a training run (no config.yaml); start one with navpipe train")
        cfg = from_dict(TrainConfig, read_yaml_mapping(root / "config.yaml"))
        return cls(root, cfg)

    # ---------------------------------------------------------------------------------------------- inputs
    def initial_agent(self) -> torch.nn.Module:
        """The agent checkpoint 0 holds: ``init_from``'s, checked to fit this run's env, or a new one."""
        if not self.cfg.init_from:
            return build_agent(self.cfg, self.image_size)
        agent = load_agent(self.cfg.init_from)[0]
        check_init_agent(agent, self.cfg.init_from, self.cfg.env, self.image_size)
        return agent

    def label_datasets(self, agent: torch.nn.Module) -> list[RolloutDataset]:
        """The labelled datasets imitation reads beside the run's own (none for PPO), each checked to fit the
        run's env and ``agent``; a ``validation_dataset`` is checked the same way."""
        cfg = self.cfg
        if cfg.algo == "ppo":
            return []
        size = getattr(agent, "kwargs", {}).get("image_size")
        if cfg.imitation.validation_dataset:
            open_label_datasets((cfg.imitation.validation_dataset,), self.entry.gym_id, size)
        # BC reads its named datasets; DAgger reads them too (if any) beside its own aggregate.
        if cfg.algo == "dagger" and not cfg.imitation.datasets:
            return []
        return open_label_datasets(cfg.imitation.datasets, self.entry.gym_id, size)

    def frozen_label_shards(self, labels: list[RolloutDataset], fresh: bool) -> list[LabelShard]:
        """The shards of ``labels`` the run learns from: chosen when it starts and recorded in the run folder,
        so episodes added to those datasets later cannot change a resumed iteration (DAgger's own dataset grows
        by design and is read afresh each iteration). A run begun before this record existed fixes them now."""
        if not labels:
            return []
        path = self.root / FROZEN_SHARDS
        if not fresh and path.is_file():
            return load_frozen_shards(path, labels)
        shards = label_shards(labels, self.cfg.imitation.max_episodes)
        save_frozen_shards(path, shards)
        return shards

    # ---------------------------------------------------------------------------------------------- phases
    def phase_for(self, version: int) -> int:
        """Index of the curriculum phase iteration ``version`` belongs to (0 without a curriculum)."""
        return max((k for k, phase in enumerate(self.cfg.curriculum) if phase.start <= version), default=0)

    def train_env_values_for(self, version: int) -> dict[str, Any]:
        """The env values the training actors play iteration ``version`` with."""
        phase = self.cfg.curriculum[self.phase_for(version)].env if self.cfg.curriculum else {}
        return {**self.cfg.env_config, **self.cfg.train_env_overrides, **phase}

    def train_env_config_for(self, version: int) -> dict[str, Any]:
        """The resolved env config of iteration ``version``'s training episodes."""
        if not self.cfg.curriculum:
            return self.train_env_config
        return resolve_env_config(self.entry, self.train_env_values_for(version), self.train_split)

    def dataset_for(self, version: int) -> Path:
        """The dataset of iteration ``version``'s episodes: one per curriculum phase."""
        k = self.phase_for(version)
        return self.dataset_root if k == 0 else self.root / f"dataset-phase{k}"

    # ---------------------------------------------------------------------------------------------- steps
    def seed_block(self, version: int) -> range:
        """The seed indices iteration ``version`` plays: a fixed block, whatever was killed and resumed before."""
        n = self.cfg.episodes_per_iteration
        return range(version * n, (version + 1) * n)

    def player(self, version: int) -> int:
        """The checkpoint version that plays iteration ``version``'s block: itself, or with ``overlap`` the one
        before it (iteration 0 has no earlier checkpoint and plays checkpoint 0 before anything is learned)."""
        return max(version - 1, 0) if self.cfg.overlap else version

    def missing_seed_indices(self, version: int) -> list[int]:
        """Indices of the iteration's block that no committed shard holds (all of them before it starts)."""
        block = self.seed_block(version)
        if not is_dataset(self.dataset_for(version)):
            return list(block)
        ds = RolloutDataset.open(self.dataset_for(version))
        covered = covered_seed_indices(ds, self.cfg.seed)
        missing = [i for i in block if i not in covered]
        player = self.player(version)
        have = sum(  # from the manifest: a shard's seed indices lie within the block of the collect that wrote it
            r.episodes
            for r in ds.shards(policy_version=player)
            if block.start <= r.seed_index_start and r.seed_index_end <= block.stop
        )
        if have + len(missing) != len(block):
            raise NavpipeError(
                f"{self.dataset_for(version)}: iteration {version} should hold seed indices "
                f"{block.start}..{block.stop - 1} played by policy version {player}, but holds {have} episodes of "
                f"that version and lacks "
                f"{len(missing)} of those indices (an older navpipe's resume filled it with other seeds); "
                "this run cannot be resumed exactly: start a new one"
            )
        return missing

    def collect_for(self, version: int, checkpoint: Path) -> None:
        """Play the iteration's seed block with ``checkpoint`` (its player's): all of it, or after a kill exactly
        the indices still missing."""
        missing = self.missing_seed_indices(version)
        if not missing:
            return
        learner_threads = torch.get_num_threads()
        if self.cfg.actors == 1 and not self.cfg.overlap:
            torch.set_num_threads(1)  # acting beside the renderer: one thread, see pipeline/checkpoints/policy.py
        try:
            for first, count in contiguous_runs(missing):
                self._collect(checkpoint, version, first, count)
        finally:
            torch.set_num_threads(learner_threads)

    def _collect(self, checkpoint: Path, version: int, first: int, count: int) -> None:
        collect(
            CollectConfig(
                env=self.cfg.env,
                policy=str(checkpoint),
                episodes=count,
                first_index=first,
                actors=1 if self.cfg.actors == 1 else min(self.cfg.actors, count),
                # overlap: spawned actors, so collection runs on its own core while this process learns
                in_process=self.cfg.actors == 1 and self.cfg.ray is None and not self.cfg.overlap,
                ray=self.cfg.ray,
                envs_per_actor=self.cfg.envs_per_actor,
                formats=self.cfg.formats,
                out=str(self.dataset_for(version)),
                split=self.train_split,
                seed=self.cfg.seed,  # one seed for the run; each iteration has its own indices, none repeats
                episodes_per_shard=self.cfg.episodes_per_iteration,
                env_config=self.train_env_values_for(version),
                oracle_mix=self.cfg.dagger.beta(version) if self.cfg.algo == "dagger" else 0.0,
            ),
            show_progress=False,
        )

    def episodes_for(self, version: int, fields: list[str] | None = None) -> list:
        """The episodes iteration ``version`` learns from: those its players stored for it and, with
        ``max_policy_lag``, the iterations before (with ``overlap`` by seed block: a player also writes the next
        block meanwhile)."""
        versions = list(range(max(0, version - self.cfg.max_policy_lag), version + 1))
        roots = sorted(root for root in {self.dataset_for(v) for v in versions} if is_dataset(root))
        players = sorted({self.player(v) for v in versions})
        blocks = range(self.seed_block(versions[0]).start, self.seed_block(version).stop)
        episodes = [
            ep
            for root in roots
            for ep in RolloutDataset.open(root).episodes(policy_version=players, fields=fields)
            if not self.cfg.overlap or int(ep.meta["seed_index"]) in blocks
        ]
        # In seed order, not shard order: a refilled iteration's shards split its block differently, and
        # episodes finish out of order within a shard; the minibatches must not depend on either.
        return sorted(episodes, key=lambda ep: (int(ep.meta["seed"]), int(ep.meta["seed_index"])))

    def eval_due(self, version: int) -> bool:
        """Whether checkpoint ``version`` is evaluated: every ``eval_every`` iterations and at the end."""
        cfg = self.cfg
        return bool(cfg.eval_episodes) and (
            version == cfg.iterations or (cfg.eval_every > 0 and version % cfg.eval_every == 0)
        )

    def _finished_evaluation(self, out: Path) -> dict[str, Any] | None:
        """The results of an evaluation that completed before a kill (results.json is written last)."""
        try:
            result = json.loads((out / "results.json").read_text())
        except (OSError, ValueError):
            return None
        if not isinstance(result, dict) or result.get("episodes") != self.cfg.eval_episodes:
            return None
        return result if isinstance(result.get("summary"), dict) else None

    def evaluate(self, checkpoint: Path, version: int) -> dict[str, float]:
        """Held-out evaluation of ``checkpoint``; one a kill interrupted is redone whole (same seeds, same
        episodes), never appended to."""
        out = self.root / "eval" / f"v{version:06d}"
        result = self._finished_evaluation(out)
        if result is not None:
            return {f"eval/{k}": v for k, v in result["summary"].items()}
        shutil.rmtree(out, ignore_errors=True)  # safe under the run lock: no live writer of ours is left
        result = evaluate_checkpoint(
            checkpoint,
            out,
            env=self.cfg.env,
            split=self.eval_split,
            episodes=self.cfg.eval_episodes,
            actors=self.cfg.actors,
            env_config=self.cfg.env_config,
            seed=self.cfg.seed,
        )
        return {f"eval/{k}": v for k, v in result["summary"].items()}

    def log(self, record: dict[str, Any], writer) -> None:
        append_log(self.root, record, writer, step_key="frames_total", counters=("iteration", "version"))

    def train(self, show_progress: bool = True) -> Path:
        """Run (or go on with) the iterations up to ``cfg.iterations``; returns the latest checkpoint."""
        with held_run(self.root, STAGE):
            return self._train(show_progress)

    def _train(self, show_progress: bool) -> Path:
        cfg = self.cfg
        torch.set_num_threads(cfg.threads)
        checkpoint = latest_checkpoint(self.root)
        if checkpoint is None:
            agent = self.initial_agent()
            # before checkpoint 0: bad input must leave no run behind
            frozen = self.frozen_label_shards(self.label_datasets(agent), fresh=True)
            learner = self.make_learner(agent)
            checkpoint = self.write_checkpoint(0, agent, config=to_dict(cfg), trainer_state=learner.trainer_state())
            frames_total = 0
        else:
            agent, ckpt = load_agent(checkpoint)
            frozen = self.frozen_label_shards(self.label_datasets(agent), fresh=False)
            learner = self.make_learner(agent)
            state = load_trainer_state(checkpoint)
            if state is not None:
                learner.load_trainer_state(state)
            frames_total = int(ckpt.meta.get("frames", 0))
        version = int(checkpoint.name.split("_")[-1])
        writer = self._tensorboard()
        self._recover_log(checkpoint, writer)
        bar = tqdm(total=cfg.iterations, initial=version, desc="train", unit="it", disable=not show_progress)
        held_out = validation_episodes(cfg.imitation, self.entry.gym_id) if cfg.algo in ("bc", "dagger") else []
        ahead: BackgroundCollection | None = None  # overlap: the next block, played while this one is learned
        while version < cfg.iterations:
            t0 = time.perf_counter()
            player = self.player(version)  # the checkpoint version whose episodes this iteration learns from
            if cfg.algo == "bc":  # offline: nothing is collected, the labelled datasets are read instead
                t1, episodes = t0, []
                stats = self._imitate(learner, frozen, version)
                record = {"labelled_frames": labelled_frames(frozen)}
            elif cfg.algo == "dagger":  # play the mixture into the store, then clone everything stored so far
                self.collect_for(version, checkpoint)
                t1 = time.perf_counter()
                episodes = self.episodes_for(version, fields=["action"])
                aggregate = [*frozen, *label_shards(self._own_datasets(version))]
                stats = self._imitate(learner, aggregate, version)
                record = {
                    "dagger/beta": cfg.dagger.beta(version),
                    "labelled_frames": labelled_frames(aggregate),
                    **episode_summary(episodes),
                }
            else:
                if ahead is not None:  # overlap: the block the last iteration started playing in the background
                    ahead.wait()
                    ahead = None
                # All of the block, or what a kill left missing (with overlap: none, unless this run resumed)
                self.collect_for(version, checkpoint_dir(self.root, player))
                if cfg.overlap and version + 1 < cfg.iterations:
                    ahead = BackgroundCollection(self.collect_for, version + 1, checkpoint_dir(self.root, version))
                t1 = time.perf_counter()
                episodes = self.episodes_for(version)
                # Rewards are recomputed with the env values the episodes were played with (a phase may change).
                learner.env_config = self.train_env_config_for(version)
                stats = learner.update(episodes, value_only=version < cfg.value_warmup_iterations)
                played = [ep for ep in episodes if int(ep.meta.get("policy_version", version)) == player]
                record = {
                    "policy_lag": version - min(int(ep.meta.get("policy_version", version)) for ep in episodes),
                    **({"curriculum/phase": self.phase_for(version)} if cfg.curriculum else {}),
                    **({"value_warmup": 1} if version < cfg.value_warmup_iterations else {}),
                    **episode_summary(played),
                }
            t2 = time.perf_counter()
            if held_out:  # after the clock: validation is not learning time
                record.update(learner.imitation_validation(held_out))
            frames_total += stats["frames"]
            played_frames = sum(len(ep) for ep in episodes if int(ep.meta.get("policy_version", version)) == player)
            record = {
                "iteration": version,
                "version": version + 1,
                "frames_total": frames_total,
                "episodes": len(episodes),
                **stats,
                **record,
                "learn_s": t2 - t1,
                "learn_fps": stats["frames"] / max(t2 - t1, 1e-9),
                # BC collects nothing: no collection figures then
                **({"collect_s": t1 - t0, "collect_fps": played_frames / max(t1 - t0, 1e-9)} if episodes else {}),
            }
            # The record rides in the checkpoint, so a kill between checkpoint and log loses no line on resume.
            checkpoint = self.write_checkpoint(
                version + 1,
                agent,
                config=to_dict(cfg),
                frames=frames_total,
                trainer_state=learner.trainer_state(),
                extra={"log": record},
            )
            version += 1
            if self.eval_due(version):
                record.update(self.evaluate(checkpoint, version))
            self.log(record, writer)
            bar.update(1)
            bar.set_postfix(sr=f"{record.get('sr/overall', 0):.2f}", fps=f"{record.get('collect_fps', 0):.0f}")
        bar.close()
        if writer is not None:
            writer.close()
        return checkpoint

    def make_learner(self, agent: torch.nn.Module) -> Learner:
        """The run's learner (a torchrun run's DistributedRun makes a DistributedLearner instead)."""
        return Learner(agent, self.cfg, self.train_env_config, self.cfg.env)

    def write_checkpoint(self, version: int, agent: torch.nn.Module, **fields: Any) -> Path:
        """Write checkpoint ``version`` (a torchrun run writes it on rank 0 only)."""
        return save_checkpoint(self.root, version, agent, **fields)

    def _own_datasets(self, version: int) -> list[RolloutDataset]:
        """The run's datasets holding iterations up to ``version`` (one per curriculum phase)."""
        roots = sorted({self.dataset_for(v) for v in range(version + 1)})
        return [RolloutDataset.open(root) for root in roots if is_dataset(root)]

    def _imitate(self, learner: Learner, shards: list[LabelShard], version: int) -> dict[str, float]:
        """One behaviour-cloning iteration: ``imitation.steps_per_iteration`` steps on stored oracle episodes."""
        im = self.cfg.imitation
        if im.in_memory and self._cache is None:
            self._cache = EpisodeCache()
        steps = [
            learner.imitation_step(batch.episodes, batch.pairs, im.action_weight, im.aux_weight)
            for batch in shard_batches(shards, im, self.cfg.seed, version, IMAGENAV_VIEWS, self._cache)
        ]
        out = {k: float(np.mean([s[k] for s in steps])) for k in steps[0] if k != "frames"}
        return {**out, "frames": sum(s["frames"] for s in steps)}

    def _recover_log(self, checkpoint: Path, writer) -> None:
        """Log the latest checkpoint's record if a kill came between writing it and logging it, redoing the
        evaluation it was due (a kill during an evaluation would otherwise lose it for good)."""
        record = unlogged_record(self.root)
        if record is None:
            return
        if self.eval_due(int(record["version"])):
            record = {**record, **self.evaluate(checkpoint, int(record["version"]))}
        self.log(record, writer)

    def _tensorboard(self):
        return tensorboard(self.root)
