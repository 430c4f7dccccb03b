"""The learned agent's training stage (``navpipe relpose-agent``): behaviour cloning on stored oracle episodes,
then DAgger, over the frozen relative-pose network.

Checkpoint 0 is the behaviour-cloned agent: ``epochs`` passes over every step of ``datasets`` (their
``info.oracle_action`` labels). DAgger iteration k (Ross et al. 2011) plays ``dagger_episodes`` training-scene
episodes with checkpoint k-1, the oracle acting instead with probability ``beta0 * decay^(k-1)``, into the run's
own dataset (``<run>/dagger``, with the oracle's action stored at every step); the agent then takes
``dagger_epochs`` passes over everything so far, the oracle's episodes and the run's own, and is checkpoint k.

The network is frozen (:mod:`pipeline.relpose.agent` says why), so every stored step's inputs are computed once,
and a pass over 185k steps takes seconds: the cost is the encoding and the DAgger episodes. ``logs.jsonl``
holds one line per checkpoint: steps learned from, the training loss, the held-out label accuracy and NLL on
``validation_dataset`` (the oracle in test scenes: a signal that needs no episode played), and wall time.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from safetensors.torch import load_file, save_file
from tqdm import tqdm

from pipeline.actors.collect import CollectConfig, collect
from pipeline.allocator import keep_freed_blocks
from pipeline.checkpoints.files import checkpoint_dir, load_agent, save_checkpoint
from pipeline.config import ConfigError, save_config, to_dict
from pipeline.errors import NavpipeError
from pipeline.models.relpose import RelPoseNet
from pipeline.models.relpose_agent import RelPoseAgent
from pipeline.relpose.agent import FIELDS, LabelledSteps, context_dim, labelled_steps
from pipeline.relpose.train import CPU_TASK
from pipeline.store import RolloutDataset, dataset_root


@dataclass(frozen=True)
class AgentConfig:
    """One run of the learned agent over a frozen relative-pose network."""

    estimator: str = "models/imagenav"  # a relative-pose checkpoint (RelPoseNet), frozen
    datasets: tuple[str, ...] = ("datasets/imagenav_oracle_v2",)  # oracle episodes in training scenes
    validation_dataset: str = "datasets/imagenav_oracle_test"  # oracle episodes in test scenes: label accuracy
    max_episodes: int = 0  # per dataset; 0: all
    # The stored steps' inputs, once computed, are kept here (keyed by the shards, the network and the memory)
    # and read back by later runs: encoding 185k stored steps takes ~13 minutes on 2 cores. None: not kept.
    steps_cache: str | None = "cache/relpose_agent"
    memory: float = 0.9  # the goal memory's rate (GoalMemory), as the controller's
    view_channels: int = 8  # column features kept per column
    hidden: int = 256
    epochs: int = 6  # behaviour cloning: passes over the oracle's steps
    batch_size: int = 512
    learning_rate: float = 1e-3
    weight_decay: float = 1e-4
    dagger_iterations: int = 3
    dagger_episodes: int = 200  # episodes each DAgger iteration plays
    dagger_epochs: int = 2  # passes over the aggregate after each DAgger iteration
    beta0: float = 0.5  # DAgger: the oracle's share of actions at iteration 1
    decay: float = 0.5
    actors: int = 2
    seed: int = 0
    threads: int = 2
    env: str = "imagenav"
    env_config: dict[str, Any] = field(default_factory=lambda: dict(CPU_TASK))

    def __post_init__(self) -> None:
        checks = [
            (len(self.datasets) > 0, "datasets is empty: name at least one dataset of ImageNav oracle episodes"),
            (self.epochs >= 1, f"epochs={self.epochs} must be at least 1"),
            (self.batch_size >= 1, f"batch_size={self.batch_size} must be at least 1"),
            (self.dagger_iterations >= 0, f"dagger_iterations={self.dagger_iterations} must be >= 0"),
            (self.dagger_episodes >= 1, f"dagger_episodes={self.dagger_episodes} must be at least 1"),
            (0.0 <= self.beta0 <= 1.0 and 0.0 <= self.decay <= 1.0, "beta0 and decay must lie in [0, 1]"),
            (0.0 <= self.memory < 1.0, f"memory={self.memory} must lie in [0, 1)"),
        ]
        for ok, message in checks:
            if not ok:
                raise ConfigError(message)

    def beta(self, iteration: int) -> float:
        """The oracle's share of actions in DAgger iteration ``iteration`` (1, 2, ...)."""
        return self.beta0 * self.decay ** (iteration - 1)


def load_estimator(path: str | Path) -> tuple[RelPoseNet, dict[str, Any]]:
    """The frozen relative-pose network of a checkpoint, and its constructor arguments."""
    net, ckpt = load_agent(path)
    if ckpt.meta.get("agent") != "RelPoseNet":
        raise NavpipeError(f"estimator={path} holds a {ckpt.meta.get('agent')}, not a relative-pose network")
    return net.requires_grad_(False).eval(), dict(ckpt.meta["agent_kwargs"])


STEPS_FORMAT = "relpose-agent-steps-v1"  # raise when the inputs' layout (context_vector) changes


def dataset_steps(
    net: RelPoseNet,
    root: str | Path,
    memory: float,
    max_episodes: int = 0,
    show_progress: bool = False,
    cache: str | Path | None = None,
    **filters: Any,
) -> LabelledSteps:
    """The labelled steps of a dataset's episodes (the first ``max_episodes`` in shard order; 0: all), streamed:
    decoded panoramas are held a few episodes at a time. With ``cache``, read from there when the same steps were
    computed before (the same shards, network and memory), else computed and written there."""
    ds = RolloutDataset.open(dataset_root(root))
    missing = [f for f in FIELDS if f not in ds.schema.names]
    if missing:
        raise NavpipeError(f"dataset {root} stores no {missing}: the agent learns from ImageNav episodes")
    shards = ds.shards(**filters)
    path = None
    if cache is not None:
        key = {
            "format": STEPS_FORMAT, "network": _network_digest(net), "memory": memory, "max_episodes": max_episodes,
            "shards": [(r.shard_id, r.format, dict(r.files)) for r in shards],
        }  # fmt: skip
        digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:20]
        path = Path(cache) / f"{Path(root).name}-{digest}.safetensors"
        if path.exists():
            return _load_steps(path)
    episodes = itertools.islice(ds.episodes(fields=FIELDS, **filters), max_episodes or None)
    total = min(max_episodes or math.inf, sum(r.episodes for r in shards))
    episodes = iter(
        tqdm(episodes, total=total, desc=f"encoding {Path(root).name}", unit="ep", disable=not show_progress)
    )
    first = next(episodes, None)
    if first is None:
        raise NavpipeError(f"dataset {root} holds no episodes for the agent to learn from; collect some first")
    steps = labelled_steps(net, itertools.chain([first], episodes), memory)
    if path is not None:
        _save_steps(steps, path)
    return steps


def _network_digest(net: RelPoseNet) -> str:
    """A digest of the network's weights: cached inputs of another network are never read."""
    h = hashlib.sha256()
    for name, value in sorted(net.state_dict().items()):
        h.update(name.encode())
        h.update(value.detach().contiguous().numpy().tobytes())
    return h.hexdigest()


def _save_steps(steps: LabelledSteps, path: Path) -> None:
    """Write atomically: a killed run leaves no half-written cache file to be read later."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tensors = {"columns": steps.columns, "context": torch.from_numpy(steps.context),
               "labels": torch.from_numpy(steps.labels), "episode": torch.from_numpy(steps.episode)}  # fmt: skip
    save_file({k: v.contiguous() for k, v in tensors.items()}, tmp)
    os.replace(tmp, path)


def _load_steps(path: Path) -> LabelledSteps:
    t = load_file(path)
    return LabelledSteps(t["columns"], t["context"].numpy(), t["labels"].numpy(), t["episode"].numpy())


def _passes(
    agent: RelPoseAgent,
    opt: torch.optim.Optimizer,
    steps: LabelledSteps,
    epochs: int,
    cfg: AgentConfig,
    rng: np.random.Generator,
) -> float:
    """``epochs`` passes over ``steps`` in random minibatches; the last pass's mean loss."""
    agent.train()
    context = torch.from_numpy(steps.context)
    labels = torch.from_numpy(steps.labels)
    losses: list[float] = []
    for _ in range(epochs):
        losses = []
        order = torch.from_numpy(rng.permutation(len(steps)))
        for batch in order.split(cfg.batch_size):
            loss = F.cross_entropy(agent(steps.columns[batch], context[batch]), labels[batch])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
    return float(np.mean(losses))


@torch.no_grad()
def label_metrics(agent: RelPoseAgent, steps: LabelledSteps | None) -> dict[str, float]:
    """Held-out label accuracy and NLL (``agent/val_accuracy``, ``agent/val_nll``)."""
    if steps is None:
        return {}
    agent.eval()
    logits = torch.cat([agent(steps.columns[i : i + 4096], torch.from_numpy(steps.context[i : i + 4096]))
                        for i in range(0, len(steps), 4096)])  # fmt: skip
    labels = torch.from_numpy(steps.labels)
    return {
        "agent/val_accuracy": float((logits.argmax(-1) == labels).float().mean()),
        "agent/val_nll": float(F.cross_entropy(logits, labels)),
    }


def train_agent(cfg: AgentConfig, run: Path, show_progress: bool = True) -> Path:
    """Behaviour cloning, then ``dagger_iterations`` of DAgger; returns the last checkpoint's folder."""
    run = Path(run)
    if (run / "logs.jsonl").exists():
        raise NavpipeError(f"{run} already holds an agent run; pass another --run")
    torch.set_num_threads(cfg.threads)
    keep_freed_blocks()  # encoding chunks of a few hundred panoramas: reuse the blocks, do not remap them
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    start = time.monotonic()
    net, relpose_kwargs = load_estimator(cfg.estimator)  # read and check every input before writing
    data = LabelledSteps.join(
        [
            dataset_steps(net, root, cfg.memory, cfg.max_episodes, show_progress, cfg.steps_cache)
            for root in cfg.datasets
        ]
    )
    held_out = (
        dataset_steps(net, cfg.validation_dataset, cfg.memory, show_progress=show_progress, cache=cfg.steps_cache)
        if cfg.validation_dataset
        else None
    )
    run.mkdir(parents=True, exist_ok=True)
    save_config(cfg, run / "config.yaml")
    agent = RelPoseAgent(relpose_kwargs, context_dim(net), cfg.view_channels, cfg.hidden)
    agent.relpose.load_state_dict(net.state_dict())
    opt = torch.optim.AdamW([p for p in agent.parameters() if p.requires_grad], lr=cfg.learning_rate,
                            weight_decay=cfg.weight_decay)  # fmt: skip
    log = (run / "logs.jsonl").open("a")

    def checkpoint(version: int, loss: float, extra: dict[str, Any]) -> Path:
        line = {"version": version, "steps": len(data), "loss": round(loss, 4), **label_metrics(agent, held_out),
                **extra, "wall_s": round(time.monotonic() - start, 1)}  # fmt: skip
        log.write(json.dumps(line) + "\n")
        log.flush()
        if show_progress:
            print(json.dumps(line), flush=True)
        return save_checkpoint(run, version, agent, config=to_dict(cfg), frames=len(data), extra={"metrics": line})

    last = checkpoint(0, _passes(agent, opt, data, cfg.epochs, cfg, rng), {"dagger/beta": 1.0})
    for k in range(1, cfg.dagger_iterations + 1):
        collect(
            CollectConfig(
                env=cfg.env, policy=str(checkpoint_dir(run, k - 1)), episodes=cfg.dagger_episodes,
                first_index=(k - 1) * cfg.dagger_episodes, actors=min(cfg.actors, cfg.dagger_episodes),
                formats=("mcap",), out=str(run / "dagger"), split="train", seed=cfg.seed + 1000,
                episodes_per_shard=cfg.dagger_episodes, env_config=dict(cfg.env_config), oracle_mix=cfg.beta(k),
            ),
            show_progress=show_progress,
        )  # fmt: skip
        played = dataset_steps(net, run / "dagger", cfg.memory, policy_version=[k - 1])
        data = LabelledSteps.join([data, played])
        loss = _passes(agent, opt, data, cfg.dagger_epochs, cfg, rng)
        last = checkpoint(k, loss, {"dagger/beta": cfg.beta(k), "dagger/played_steps": len(played)})
    log.close()
    return last
