"""``navpipe train``: on-policy PPO through the store, one iteration at a time, resumable at any point.

A run folder holds ``config.yaml``, ``dataset/`` (the run's rollout store), ``checkpoints/`` and ``logs.jsonl``
(plus TensorBoard events under ``tb/``). Iteration k:

1. actors play checkpoint k into ``dataset/`` through the same code path as ``navpipe collect``, until the
   dataset holds ``episodes_per_iteration`` episodes of policy version k (so a resumed iteration tops up);
2. the learner reads only those shards (or, with ``max_policy_lag`` > 0, shards of versions k-lag..k, whose
   stored behaviour log-probs keep the PPO ratio right), updates, and writes checkpoint k+1 atomically;
3. one JSONL line records losses, SR/SPL by difficulty of the iteration's episodes, frames and rates.

Killed anywhere, ``navpipe train --resume RUN`` restarts from the latest checkpoint: committed shards of the
current version are kept and topped up, nothing is played or learned twice.
"""

from __future__ import annotations

import json
import os
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from tqdm import tqdm

from pipeline.actors.collect import CollectConfig, collect
from pipeline.actors.envs import env_entry, resolve_env_config
from pipeline.config import ConfigError, from_dict, save_config, to_dict
from pipeline.errors import NavpipeError
from pipeline.learn.checkpoint import latest_checkpoint, load_agent, load_trainer_state, save_checkpoint
from pipeline.learn.trainer import Learner, LearnerConfig
from pipeline.store import RolloutDataset


@dataclass(frozen=True)
class TrainConfig(LearnerConfig):
    """A training run. Defaults are a small CPU-scale ImageNav run; configs/train/ holds the paper's rows."""

    env: Literal["imagenav", "icemaze"] = "imagenav"
    env_config: dict[str, Any] = field(default_factory=dict)  # fields of ImageNavConfig (split is set per use)
    # Env fields only the training actors use, over env_config: e.g. {start_distance: [1.0, 3.0]} trains on a
    # wider band of goal distances while evaluation keeps env_config's (the held-out task stays the same).
    train_env_overrides: dict[str, Any] = field(default_factory=dict)
    iterations: int = 10
    episodes_per_iteration: int = 16
    actors: int = 2  # actor processes (one per core here); 1 plays in the learner's own process
    envs_per_actor: int = 2
    formats: tuple[str, ...] = ("mcap",)
    max_policy_lag: int = 0  # 0: synchronous on-policy; >0 also learns from shards up to this many versions old
    eval_every: int = 5  # iterations between evaluations on held-out test episodes (0: only at the end)
    eval_episodes: int = 24
    threads: int = 2  # torch threads for the learner

    def __post_init__(self) -> None:
        for name in ("iterations", "episodes_per_iteration", "actors", "envs_per_actor", "threads"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name}={getattr(self, name)} must be >= 1")
        if self.episodes_per_iteration < self.ppo.num_minibatches:
            raise ConfigError(
                f"episodes_per_iteration={self.episodes_per_iteration} is below ppo.num_minibatches="
                f"{self.ppo.num_minibatches}; minibatches are sets of whole episodes"
            )
        if self.max_policy_lag < 0 or self.eval_every < 0 or self.eval_episodes < 0:
            raise ConfigError("max_policy_lag, eval_every and eval_episodes must be >= 0")


def build_agent(cfg: TrainConfig, image_size: int) -> torch.nn.Module:
    from pipeline.models import IceMazeAgent, ImageNavAgent

    torch.manual_seed(cfg.seed)  # initial weights are part of "same seed, same run"
    m = cfg.model
    if cfg.env == "icemaze":
        return IceMazeAgent(
            hidden_size=m.hidden_size, critic=m.critic, value_head=m.value_head, init_log_std=m.init_log_std
        )
    return ImageNavAgent(
        encoder=m.encoder,
        image_size=image_size,
        hidden_size=m.hidden_size,
        blind=m.blind,
        value_head=m.value_head,
        stop_logit_bias=m.stop_logit_bias,
    )


def episode_summary(episodes: list) -> dict[str, float]:
    """SR / SPL overall and by difficulty (ImageNav) or icy hallway (IceMaze), plus episode length."""
    by: dict[str, list[tuple[float, float]]] = defaultdict(list)
    steps = []
    for ep in episodes:
        success = ep.meta.get("success", ep.meta.get("termination") == "goal")
        row = (float(success), float(ep.meta.get("spl", 0.0)))
        group = ep.meta.get("difficulty", f"icy_{ep.meta['icy_hallway']}" if "icy_hallway" in ep.meta else "all")
        by[str(group)].append(row)
        by["overall"].append(row)
        steps.append(len(ep))
    out: dict[str, float] = {"episode_length": float(np.mean(steps)) if steps else 0.0}
    for name, rows in by.items():
        arr = np.asarray(rows)
        out[f"sr/{name}"], out[f"spl/{name}"] = float(arr[:, 0].mean()), float(arr[:, 1].mean())
    if episodes and "info.geodesic_distance" in episodes[0].data:
        out.update(imagenav_action_stats(episodes))
    return out


IMAGENAV_ACTIONS = ("stop", "forward", "turn_left", "turn_right")  # action indices of pipeline.envs.imagenav


def imagenav_action_stats(episodes: list) -> dict[str, float]:
    """How the policy acts, which moves before SR does: the share of each action, the share of forward steps
    that hit a wall, and the mean geodesic change per forward step (-0.25 m: always straight at the goal)."""
    actions = np.concatenate([ep.data["action"].reshape(-1) for ep in episodes]).astype(int)
    change = np.concatenate(
        [(ep.next_info("geodesic_distance") - ep.data["info.geodesic_distance"]).reshape(-1) for ep in episodes]
    )
    collided = np.concatenate([ep.next_info("collided").reshape(-1) for ep in episodes]).astype(bool)
    out = {f"actions/{name}": float(np.mean(actions == k)) for k, name in enumerate(IMAGENAV_ACTIONS)}
    forward = actions == IMAGENAV_ACTIONS.index("forward")
    if forward.any():
        out["forward/collided"] = float(collided[forward].mean())
        out["forward/geodesic_change"] = float(change[forward].mean())
    return out


class Run:
    """One training run folder: config, dataset, checkpoints, logs."""

    def __init__(self, root: Path, cfg: TrainConfig):
        self.root = root
        self.cfg = cfg
        entry = env_entry(cfg.env)
        # ImageNav trains on training scenes and evaluates on held-out ones; IceMaze has one maze, no split.
        self.train_split = "train" if cfg.env == "imagenav" else None
        self.eval_split = "test" if cfg.env == "imagenav" else None
        # What the training actors are given (collect resolves it again); evaluation gets env_config alone.
        self.train_env_values = {**cfg.env_config, **cfg.train_env_overrides}
        self.train_env_config = resolve_env_config(entry, self.train_env_values, self.train_split)
        self.image_size = int(self.train_env_config.get("resolution", 64))
        self.dataset_root = root / "dataset"

    @classmethod
    def create(cls, root: str | Path, cfg: TrainConfig) -> Run:
        root = Path(root)
        if (root / "checkpoints" / "latest").exists():
            raise NavpipeError(f"{root} already holds a run; continue it with --resume {root} or pick a new --run")
        try:
            root.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise NavpipeError(f"cannot create run folder {root}: {exc.strerror}; pick a writable --run") from None
        save_config(cfg, root / "config.yaml")
        return cls(root, cfg)

    @classmethod
    def resume(cls, root: str | Path) -> Run:
        import yaml

        root = Path(root)
        if not (root / "config.yaml").is_file():
            raise NavpipeError(f"{root} is not a training run (no config.yaml); start one with navpipe train")
        cfg = from_dict(TrainConfig, yaml.safe_load((root / "config.yaml").read_text()))
        return cls(root, cfg)

    # ---------------------------------------------------------------------------------------------- steps
    def collect_for(self, version: int, checkpoint: Path) -> None:
        """Top up the dataset to ``episodes_per_iteration`` episodes of policy ``version``."""
        have = 0
        if (self.dataset_root / "manifest.json").exists():
            have = RolloutDataset.open(self.dataset_root).counts(policy_version=version)["episodes"]
        need = self.cfg.episodes_per_iteration - have
        if need <= 0:
            return
        learner_threads = torch.get_num_threads()
        if self.cfg.actors == 1:
            torch.set_num_threads(1)  # acting beside the renderer: one thread, see pipeline/learn/policy.py
        try:
            self._collect(version, checkpoint, need)
        finally:
            torch.set_num_threads(learner_threads)

    def _collect(self, version: int, checkpoint: Path, need: int) -> None:
        collect(
            CollectConfig(
                env=self.cfg.env,
                policy=str(checkpoint),
                episodes=need,
                actors=1 if self.cfg.actors == 1 else min(self.cfg.actors, need),
                in_process=self.cfg.actors == 1,
                envs_per_actor=self.cfg.envs_per_actor,
                formats=self.cfg.formats,
                out=str(self.dataset_root),
                split=self.train_split,
                seed=self.cfg.seed,  # one seed for the run: indices continue, so no episode repeats
                episodes_per_shard=self.cfg.episodes_per_iteration,
                env_config=self.train_env_values,
            ),
            show_progress=False,
        )

    def episodes_for(self, version: int) -> list:
        ds = RolloutDataset.open(self.dataset_root)
        versions = list(range(max(0, version - self.cfg.max_policy_lag), version + 1))
        return list(ds.episodes(policy_version=versions))

    def evaluate(self, checkpoint: Path, version: int) -> dict[str, float]:
        from pipeline.learn.evaluate import evaluate_checkpoint

        result = evaluate_checkpoint(
            checkpoint,
            self.root / "eval" / f"v{version:06d}",
            env=self.cfg.env,
            split=self.eval_split,
            episodes=self.cfg.eval_episodes,
            actors=self.cfg.actors,
            env_config=self.cfg.env_config,
            seed=self.cfg.seed,
        )
        return {f"eval/{k}": v for k, v in result["summary"].items()}

    def log(self, record: dict[str, Any], writer) -> None:
        with open(self.root / "logs.jsonl", "a") as f:
            f.write(json.dumps(record) + "\n")
            f.flush()
            os.fsync(f.fileno())
        if writer is not None:
            for key, value in record.items():
                if isinstance(value, int | float) and key not in ("iteration", "version"):
                    writer.add_scalar(key, value, record["frames_total"])

    # ---------------------------------------------------------------------------------------------- loop
    def train(self, show_progress: bool = True) -> Path:
        cfg = self.cfg
        torch.set_num_threads(cfg.threads)
        checkpoint = latest_checkpoint(self.root)
        if checkpoint is None:
            agent = build_agent(cfg, self.image_size)
            learner = Learner(agent, cfg, self.train_env_config, cfg.env)
            checkpoint = save_checkpoint(
                self.root, 0, agent, config=to_dict(cfg), trainer_state=learner.trainer_state()
            )
            frames_total = 0
        else:
            agent, ckpt = load_agent(checkpoint)
            learner = Learner(agent, cfg, self.train_env_config, cfg.env)
            state = load_trainer_state(checkpoint)
            if state is not None:
                learner.load_trainer_state(state)
            frames_total = int(ckpt.meta.get("frames", 0))
        version = int(checkpoint.name.split("_")[-1])
        writer = self._tensorboard()
        self._recover_log(checkpoint, writer)
        bar = tqdm(total=cfg.iterations, initial=version, desc="train", unit="it", disable=not show_progress)
        while version < cfg.iterations:
            t0 = time.perf_counter()
            self.collect_for(version, checkpoint)
            t1 = time.perf_counter()
            episodes = self.episodes_for(version)
            stats = learner.update(episodes)
            t2 = time.perf_counter()
            frames_total += stats["frames"]
            record = {
                "iteration": version,
                "version": version + 1,
                "frames_total": frames_total,
                "episodes": len(episodes),
                "policy_lag": version - min(int(ep.meta.get("policy_version", version)) for ep in episodes),
                **stats,
                **episode_summary([ep for ep in episodes if int(ep.meta.get("policy_version", version)) == version]),
                "collect_s": t1 - t0,
                "learn_s": t2 - t1,
                "collect_fps": stats["frames"] / max(t1 - t0, 1e-9),
                "learn_fps": stats["frames"] / max(t2 - t1, 1e-9),
            }
            # The record rides in the checkpoint, so a kill between checkpoint and log loses no line on resume.
            checkpoint = save_checkpoint(
                self.root,
                version + 1,
                agent,
                config=to_dict(cfg),
                frames=frames_total,
                trainer_state=learner.trainer_state(),
                extra={"log": record},
            )
            version += 1
            if cfg.eval_episodes and (version == cfg.iterations or (cfg.eval_every and version % cfg.eval_every == 0)):
                record.update(self.evaluate(checkpoint, version))
            self.log(record, writer)
            bar.update(1)
            bar.set_postfix(sr=f"{record.get('sr/overall', 0):.2f}", fps=f"{record['collect_fps']:.0f}")
        bar.close()
        if writer is not None:
            writer.close()
        return checkpoint

    def _recover_log(self, checkpoint: Path, writer) -> None:
        """Append the latest checkpoint's record if a kill came between writing it and logging it."""
        meta = json.loads((checkpoint / "meta.json").read_text())
        if "log" not in meta:
            return
        logged = set()
        if (self.root / "logs.jsonl").is_file():
            logged = {json.loads(line)["version"] for line in (self.root / "logs.jsonl").read_text().splitlines()}
        if meta["log"]["version"] not in logged:
            self.log(meta["log"], writer)

    def _tensorboard(self):
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:  # tensorboard is a dependency, but logs.jsonl is the record either way
            return None
        return SummaryWriter(str(self.root / "tb"))
