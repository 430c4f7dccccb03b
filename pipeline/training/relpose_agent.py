"""The learned agent's training stage (``navpipe relpose-agent``): behaviour cloning on stored oracle episodes,
then DAgger, over the frozen relative-pose network.

Checkpoint 0 is the behaviour-cloned agent: ``epochs`` passes over every step of ``datasets`` (their
``info.oracle_action`` labels). DAgger iteration k (Ross et al. 2011) plays ``dagger_episodes`` training-scene
episodes with checkpoint k-1, the oracle acting instead with probability ``dagger.beta(k-1)`` (the schedule
``navpipe train algo=dagger`` uses: :class:`pipeline.algos.imitation.DaggerConfig`), into the run's own dataset
(``<run>/dagger``, with the oracle's action stored at every step); the agent then takes ``dagger_epochs`` passes over
everything so far, the oracle's episodes and the run's own in seed order, and is checkpoint k.

The run folder keeps train's promises (pipeline/checkpoints/run_folder.py): one owner under ``run.lock``, every
input checked before anything is written, each checkpoint written before its log line, and ``--resume`` going on
from the latest checkpoint exactly (its optimizer and generators in ``trainer.pt``; a DAgger iteration a kill
interrupted plays only the seed indices no shard holds).

The network is frozen (:mod:`pipeline.relpose.agent` says why), so every stored step's inputs are computed once,
and a pass over 185k steps takes seconds: the cost is the encoding and the DAgger episodes. ``logs.jsonl``
holds one line per checkpoint: steps learned from, the training loss, the held-out label accuracy and NLL on
``validation_dataset`` (the oracle in test scenes: a signal that needs no episode played), and wall time.
"""

from __future__ import annotations

import dataclasses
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
from safetensors import SafetensorError, safe_open
from safetensors.torch import load_file, save_file
from tqdm import tqdm

from pipeline.actors.actor import contiguous_runs
from pipeline.actors.collect import CollectConfig, collect
from pipeline.algos.configs import DaggerConfig, SSLTrainConfig
from pipeline.algos.ppo import PPOConfig
from pipeline.algos.ssl import MomentumContrast
from pipeline.allocator import keep_freed_blocks
from pipeline.checkpoints.files import checkpoint_dir, load_agent, load_checkpoint, save_checkpoint
from pipeline.checkpoints.folders import latest_checkpoint, read_meta
from pipeline.checkpoints.run_folder import (
    append_log,
    check_new_run,
    check_resumable,
    exact_state,
    held_run,
    restore_state,
    tensorboard,
    unlogged_record,
)
from pipeline.config import ConfigError, save_config, to_dict
from pipeline.errors import NavpipeError
from pipeline.models.relpose import RelPoseNet
from pipeline.models.relpose_agent import RelPoseAgent
from pipeline.relpose.agent import (
    GOALS,
    ConfidentMemory,
    LabelledSteps,
    Memory,
    context_dim,
    fields_for,
    labelled_steps,
    memory_rate,
    with_trail,
)
from pipeline.relpose.confidence import ErrorModel
from pipeline.relpose.memory import Motion
from pipeline.shipped import local_or_shipped
from pipeline.store import RolloutDataset, covered_seed_indices, dataset_root
from pipeline.store.manifest import is_dataset
from pipeline.store.readers import read_record
from pipeline.training.relpose import CPU_TASK
from pipeline.training.relpose_agent_ppo import RL_FIELDS, ppo_update, rollout
from pipeline.training.relpose_agent_ssl import column_contrast, column_ssl


@dataclass(frozen=True)
class ConfidentMemoryConfig:
    """The confidence-weighted goal memory (pipeline/relpose/memory.py:ConfidentGoalMemory) instead of the
    fixed-rate one: each estimate weighed by the errors that ``error_model`` (a JSON table fitted on held-out pairs
    of training scenes by experiments/goal_memory_bands.py) expects of it, and the agent reads how sure it is."""

    error_model: str | None = None  # None: the fixed-rate memory (``memory``)
    drift: float = 0.05  # metres a step the fused goal's uncertainty grows by
    gate: float = 13.8  # squared Mahalanobis distance past which an estimate replaces the goal or is dropped

    def __post_init__(self) -> None:
        if self.drift < 0 or self.gate <= 0:
            raise ConfigError(f"confident_memory.drift={self.drift} must be >= 0 and gate={self.gate} positive")


@dataclass(frozen=True)
class AgentConfig:
    """One run of the learned agent over a frozen relative-pose network."""

    estimator: str = "models/imagenav_relpose"  # a relative-pose checkpoint (RelPoseNet), frozen
    datasets: tuple[str, ...] = ("datasets/imagenav_oracle_v2",)  # oracle episodes in training scenes
    validation_dataset: str = "datasets/imagenav_oracle_test"  # oracle episodes in test scenes: label accuracy
    max_episodes: int = 0  # per dataset; 0: all
    # The stored steps' inputs, once computed, are kept here (keyed by the shards, the network and the memory)
    # and read back by later runs: encoding 185k stored steps takes ~13 minutes on 2 cores. None: not kept.
    steps_cache: str | None = "cache/relpose_agent"
    memory: float = 0.9  # the goal memory's rate (GoalMemory), as the controller's
    confident_memory: ConfidentMemoryConfig = field(default_factory=ConfidentMemoryConfig)
    # Where the agent's goal comes from: "estimate", the frozen network's read-out; "true", the env's true
    # bearing and distance (privileged, like PointNav's GPS and compass: separates estimation from navigation).
    goal: str = "estimate"
    # Read the Trail too (pipeline/relpose/memory.py): where the agent has been, how often it was blocked and what
    # it did lately, the memory that tells a wall it keeps walking into or a loop it keeps walking.
    trail: bool = False
    view_channels: int = 8  # column features kept per column
    hidden: int = 256
    epochs: int = 6  # behaviour cloning: passes over the oracle's steps
    batch_size: int = 512
    learning_rate: float = 1e-3
    weight_decay: float = 1e-4
    dagger_iterations: int = 3
    dagger_episodes: int = 200  # episodes each DAgger iteration plays
    dagger_epochs: int = 2  # passes over the aggregate after each DAgger iteration
    # The oracle's share of actions in the episodes checkpoint k plays: max(beta_min, beta0 * decay**k).
    dagger: DaggerConfig = field(default_factory=lambda: DaggerConfig(beta0=0.5, decay=0.5))
    # Start from this RelPoseAgent checkpoint (an imitation run's) instead of behaviour cloning: checkpoint 0
    # holds its weights, and the run goes on with DAgger and/or PPO. Its frozen network must be ``estimator``.
    # One trained without the trail may start a run with trail=true: the trail's inputs start at zero weight, so
    # checkpoint 0 acts as it did, and only the run's own training (PPO's reward) teaches the agent to use them.
    init_from: str | None = None
    # PPO fine-tuning after DAgger: each iteration plays ppo_episodes with the latest checkpoint (sampled
    # actions) into <run>/ppo, then one PPO update on them with rewards recomputed from stored info.
    ppo_iterations: int = 0
    ppo_episodes: int = 32
    reward: str = "sparse"  # ImageNav's dense (eq. 2) or sparse (eq. 3) reward, recomputed from stored info
    critic_warmup: int = 1  # the first PPO iterations update the critic only, so early advantages are sane
    ppo: PPOConfig = field(default_factory=lambda: PPOConfig(learning_rate=3e-4, num_minibatches=4))
    # The paper's self-supervised loss beside PPO (Table 1 rows 6 and 8), on the agent's column map, the one visual
    # layer it trains (pipeline/training/relpose_agent_ssl.py); off by default.
    ssl: SSLTrainConfig = field(default_factory=SSLTrainConfig)
    # PPO (and the self-supervised loss) tune the agent's own copy of the network's last encoder block and column
    # map, over the frozen trunk (pipeline/models/relpose_agent.py:TunedTop); the goal's read-out stays frozen.
    # It starts as the network's, from an imitation agent (init_from), so only PPO's iterations train it.
    tune_top: bool = False
    # Play sampled actions instead of the argmax: PPO's behaviour policy (its ratio needs the probabilities of
    # what was sampled). Required with ppo_iterations > 0.
    sample_actions: bool = False
    actors: int = 2
    # Sub-envs of each actor's vector env (DAgger's and PPO's episodes): one batched forward of the frozen network
    # and the agent covers them, the same episodes played.
    envs_per_actor: int = 1
    seed: int = 0
    threads: int = 2
    env: str = "imagenav"
    env_config: dict[str, Any] = field(default_factory=lambda: dict(CPU_TASK))

    def __post_init__(self) -> None:
        checks = [
            (
                len(self.datasets) > 0 or (self.init_from is not None and not self.dagger_iterations),
                "datasets is empty: name at least one dataset of ImageNav oracle episodes",
            ),
            (self.ppo_iterations >= 0, f"ppo_iterations={self.ppo_iterations} must be >= 0"),
            (self.ppo_episodes >= 1, f"ppo_episodes={self.ppo_episodes} must be at least 1"),
            (self.critic_warmup >= 0, f"critic_warmup={self.critic_warmup} must be >= 0"),
            (self.reward in ("dense", "sparse"), f"reward={self.reward!r} is not one of ['dense', 'sparse']"),
            (
                not self.tune_top or bool(self.init_from and not self.dagger_iterations and self.ppo_iterations),
                "tune_top=true needs init_from, dagger_iterations=0 and ppo_iterations > 0: PPO tunes the top of an "
                "imitation agent",
            ),
            (
                not self.ssl.enabled or self.ppo_iterations > 0,
                "ssl.enabled=true needs ppo_iterations > 0: the self-supervised loss runs beside PPO's updates",
            ),
            (
                self.sample_actions or not self.ppo_iterations,
                "ppo_iterations > 0 needs sample_actions=true: PPO learns from the probabilities of sampled actions",
            ),
            (self.epochs >= 1, f"epochs={self.epochs} must be at least 1"),
            (self.batch_size >= 1, f"batch_size={self.batch_size} must be at least 1"),
            (self.dagger_iterations >= 0, f"dagger_iterations={self.dagger_iterations} must be >= 0"),
            (self.dagger_episodes >= 1, f"dagger_episodes={self.dagger_episodes} must be at least 1"),
            (0.0 <= self.memory < 1.0, f"memory={self.memory} must lie in [0, 1)"),
            (self.goal in GOALS, f"goal={self.goal!r} is not one of {list(GOALS)}"),
            (self.view_channels >= 1, f"view_channels={self.view_channels} must be at least 1"),
            (self.hidden >= 1, f"hidden={self.hidden} must be at least 1"),
            (self.learning_rate > 0, f"learning_rate={self.learning_rate} must be positive (default 1e-3)"),
            (self.weight_decay >= 0, f"weight_decay={self.weight_decay} must be >= 0"),
            (self.max_episodes >= 0, f"max_episodes={self.max_episodes} must be >= 0 (0: all)"),
            (self.dagger_epochs >= 1, f"dagger_epochs={self.dagger_epochs} must be at least 1"),
            (self.threads >= 1, f"threads={self.threads} must be at least 1"),
            (self.actors >= 1, f"actors={self.actors} must be at least 1 (DAgger's actor processes)"),
            (self.envs_per_actor >= 1, f"envs_per_actor={self.envs_per_actor} must be at least 1"),
        ]
        for ok, message in checks:
            if not ok:
                raise ConfigError(message)


def agent_memory(cfg: AgentConfig) -> Memory:
    """The goal memory the run's agent reads: a :class:`ConfidentMemory` over the error model the config names,
    else the fixed rate ``memory``."""
    settings = cfg.confident_memory
    if settings.error_model is None:
        return cfg.memory
    path = local_or_shipped(settings.error_model, "models")  # the shipped network's model from any folder
    try:
        model = ErrorModel.from_dict(json.loads(path.read_text()))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise NavpipeError(f"confident_memory.error_model={path} is not an error model ({exc}); write one with "
                           "experiments/goal_memory_bands.py --model-out") from None  # fmt: skip
    return ConfidentMemory(model, settings.drift, settings.gate)


def load_estimator(path: str | Path) -> tuple[RelPoseNet, dict[str, Any]]:
    """The frozen relative-pose network of a checkpoint, and its constructor arguments."""
    net, ckpt = load_agent(path)
    if ckpt.meta.get("agent") != "RelPoseNet":
        raise NavpipeError(f"estimator={path} holds a {ckpt.meta.get('agent')}, not a relative-pose network")
    return net.requires_grad_(False).eval(), dict(ckpt.meta["agent_kwargs"])


STEPS_FORMAT = "relpose-agent-steps-v2"  # raise when the inputs' layout (context_vector) changes


def dataset_steps(
    net: RelPoseNet,
    root: str | Path,
    memory: Memory,
    max_episodes: int = 0,
    show_progress: bool = False,
    cache: str | Path | None = None,
    goal: str = "estimate",
    trail: bool = False,
    **filters: Any,
) -> LabelledSteps:
    """The labelled steps of a dataset's episodes (the first ``max_episodes`` in seed order; 0: all), streamed:
    decoded panoramas are held a few episodes at a time. With ``cache``, read from there when the same steps were
    computed before (the same shards, network, memory and goal source), else computed and written there. The
    cache holds the inputs without the trail, which ``trail`` adds from them (:func:`with_trail`)."""
    ds = RolloutDataset.open(dataset_root(root))
    fields = fields_for(goal)
    missing = [f for f in fields if f not in ds.schema.names]
    if missing:
        raise NavpipeError(f"dataset {root} stores no {missing}: the agent learns from ImageNav episodes")
    # In seed order: a DAgger iteration a kill interrupted is refilled into other shards, and the passes' order
    # must not depend on how its block was split (one actor writes its seed indices in order).
    shards = sorted(ds.shards(**filters), key=lambda r: (r.seed, r.seed_index_start))
    motion = Motion.for_memory(ds.manifest.env_config, memory_rate(memory), REPLAYED)
    path, key = None, None
    if cache is not None:
        kept = memory.to_dict() if isinstance(memory, ConfidentMemory) else memory
        key = {
            "format": STEPS_FORMAT, "network": _network_digest(net), "memory": kept, "max_episodes": max_episodes,
            "goal": goal, "shards": [(r.shard_id, r.format, dict(r.files)) for r in shards],
            **({"motion": dataclasses.asdict(motion)} if motion != Motion() else {}),  # the default: older keys
        }  # fmt: skip
        digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:20]
        path = Path(cache) / f"{Path(root).name}-{digest}.safetensors"
        if path.is_dir():  # said before the steps are encoded, not after
            raise NavpipeError(f"the steps cache {path} is a folder; remove it, or pass another steps_cache "
                               "(null: keep none)")  # fmt: skip
        cached = _load_steps(path, key) if path.exists() else None
        if cached is not None:
            return with_trail(net, cached, motion) if trail else cached
    episodes = (ep for record in shards for ep in read_record(ds.root, record, ds.schema, fields))
    episodes = itertools.islice(episodes, max_episodes or None)
    total = min(max_episodes or math.inf, sum(r.episodes for r in shards))
    episodes = iter(
        tqdm(episodes, total=total, desc=f"encoding {Path(root).name}", unit="ep", disable=not show_progress)
    )
    first = next(episodes, None)
    if first is None:
        raise NavpipeError(f"dataset {root} holds no episodes for the agent to learn from; collect some first")
    steps = labelled_steps(net, itertools.chain([first], episodes), memory, goal=goal, motion=motion)
    if path is not None:
        _save_steps(steps, path, key)
    return with_trail(net, steps, motion) if trail else steps


def _network_digest(net: RelPoseNet) -> str:
    """A digest of the network's weights: cached inputs of another network are never read."""
    h = hashlib.sha256()
    for name, value in sorted(net.state_dict().items()):
        h.update(name.encode())
        h.update(value.detach().contiguous().numpy().tobytes())
    return h.hexdigest()


def _tensor_digest(tensors: dict[str, torch.Tensor]) -> str:
    """sha256 over every tensor's name, dtype, shape and bytes, in name order."""
    h = hashlib.sha256()
    for name in sorted(tensors):
        t = tensors[name].contiguous()
        h.update(f"{name}:{t.dtype}:{tuple(t.shape)}".encode())
        h.update(t.view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return h.hexdigest()


def _save_steps(steps: LabelledSteps, path: Path, key: dict[str, Any]) -> None:
    """Write atomically, with the key the file answers and a checksum of its tensors in its metadata, so a
    reader can tell a damaged or misplaced file from the right one. A killed run leaves no half-written file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tensors = {"columns": steps.columns, "context": torch.from_numpy(steps.context),
               "labels": torch.from_numpy(steps.labels), "episode": torch.from_numpy(steps.episode)}  # fmt: skip
    tensors = {k: v.contiguous() for k, v in tensors.items()}
    metadata = {"key": json.dumps(key, sort_keys=True), "sha256": _tensor_digest(tensors)}
    try:
        save_file(tensors, tmp, metadata=metadata)
        os.replace(tmp, path)
    except OSError as exc:
        raise NavpipeError(f"cannot write the steps cache {path} ({exc.strerror or exc}); remove what stands "
                           "there, or pass another steps_cache (null: keep none)") from None  # fmt: skip
    finally:
        tmp.unlink(missing_ok=True)


def _load_steps(path: Path, key: dict[str, Any]) -> LabelledSteps | None:
    """The cached steps, if the file holds what it claims: it reads whole, its key is this one and its tensors
    match their checksum. Otherwise None, after one line saying why (the caller recomputes and rewrites it)."""
    try:
        with safe_open(path, "pt") as f:
            metadata = f.metadata() or {}
        t = load_file(path)
        problem = None
        if metadata.get("key") != json.dumps(key, sort_keys=True):
            problem = "it was computed for other shards, another network or other settings"
        elif metadata.get("sha256") != _tensor_digest(t):
            problem = "its tensors do not match their checksum"
        elif set(t) != {"columns", "context", "labels", "episode"}:
            problem = f"it holds {sorted(t)}"
    except (OSError, SafetensorError, ValueError, RuntimeError) as exc:
        problem = f"it cannot be read ({exc})"
    if problem is not None:
        print(f"relpose-agent: the steps cache {path} is not usable ({problem}); computing the steps again")
        return None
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
    """Held-out label accuracy and NLL (``agent/val_accuracy``, ``agent/val_nll``); none for an agent with a tuned
    top, which reads its own column features, not the frozen network's that the held-out steps hold."""
    if steps is None or agent.top is not None:
        return {}
    agent.eval()
    logits = torch.cat([agent(steps.columns[i : i + 4096], torch.from_numpy(steps.context[i : i + 4096]))
                        for i in range(0, len(steps), 4096)])  # fmt: skip
    labels = torch.from_numpy(steps.labels)
    return {
        "agent/val_accuracy": float((logits.argmax(-1) == labels).float().mean()),
        "agent/val_nll": float(F.cross_entropy(logits, labels)),
    }


STAGE = "relpose-agent"
REPLAYED = "the relpose agent's memory"  # who dead-reckons stored episodes (Motion.for_memory)
DAGGER_SEED_OFFSET = 1000  # DAgger's episodes are seeded cfg.seed + this: never the oracle datasets' seeds


def check_inputs(cfg: AgentConfig) -> tuple[RelPoseNet, dict[str, Any]]:
    """The frozen network, after every input that can be checked without computing anything: the datasets
    exist, hold ImageNav steps with oracle labels at the network's view size, and DAgger's env config is one the
    env accepts. Nothing is written before this passes."""
    from pipeline.actors.envs import env_entry, resolve_env_config

    net, relpose_kwargs = load_estimator(cfg.estimator)
    agent_memory(cfg)  # a named error model that does not load is refused here
    check_steps_cache(cfg.steps_cache)
    size = int(relpose_kwargs.get("image_size", 64))
    for root in [*cfg.datasets, *([cfg.validation_dataset] if cfg.validation_dataset else [])]:
        ds = RolloutDataset.open(dataset_root(root))
        missing = [f for f in fields_for(cfg.goal) if f not in ds.schema.names]
        if missing:
            raise NavpipeError(f"dataset {root} stores no {missing}: the agent learns from ImageNav episodes")
        read = root == cfg.validation_dataset or cfg.init_from is None or cfg.dagger_iterations
        if read and not sum(record.episodes for record in ds.shards()):
            raise NavpipeError(f"dataset {root} holds no episodes for the agent to learn from; collect some first")
        Motion.for_memory(ds.manifest.env_config, memory_rate(agent_memory(cfg)), REPLAYED)
        stored = int(ds.manifest.env_config.get("resolution", size))
        if stored != size:
            raise NavpipeError(f"dataset {root} holds {stored} px views but the estimator reads {size} px ones; "
                               "pass datasets rendered at the estimator's size")  # fmt: skip
    if cfg.init_from is not None:
        init = load_checkpoint(cfg.init_from)
        if init.meta.get("agent") != "RelPoseAgent":
            raise NavpipeError(f"init_from={cfg.init_from} holds a {init.meta.get('agent')}, not a RelPoseAgent")
        frozen = {k.removeprefix("relpose."): v for k, v in init.state_dict.items() if k.startswith("relpose.")}
        if any(not torch.equal(frozen[k], v) for k, v in net.state_dict().items() if k in frozen):
            raise NavpipeError(f"init_from={cfg.init_from} was trained over another network than "
                               f"estimator={cfg.estimator}; pass the estimator it was trained over")  # fmt: skip
        if bool(init.meta["agent_kwargs"].get("tuned_top", False)) and not cfg.tune_top:
            raise NavpipeError(f"init_from={cfg.init_from} has a tuned encoder top, which this run's agent would "
                               "not read; set tune_top=true")  # fmt: skip
        if bool(init.meta.get("config", {}).get("trail", False)) and not cfg.trail:
            raise NavpipeError(f"init_from={cfg.init_from} was trained with trail=true, which this run's agent "
                               "would not read; set trail=true")  # fmt: skip
        memory = agent_memory(cfg)
        kept = memory.to_dict() if isinstance(memory, ConfidentMemory) else None
        if init.meta["agent_kwargs"].get("memory") != kept:
            raise NavpipeError(f"init_from={cfg.init_from} reads another goal memory than this run's; set "
                               "confident_memory as the run that trained it did")  # fmt: skip
        for key in ("view_channels", "hidden"):
            if init.meta["agent_kwargs"].get(key) != getattr(cfg, key):
                raise NavpipeError(f"init_from={cfg.init_from} has {key}={init.meta['agent_kwargs'].get(key)}; "
                                   f"set {key}={init.meta['agent_kwargs'].get(key)}")  # fmt: skip
    if cfg.dagger_iterations or cfg.ppo_iterations:
        env_config = resolve_env_config(env_entry(cfg.env), cfg.env_config, "train")
        if int(env_config.get("resolution", size)) != size:
            raise NavpipeError(f"env_config.resolution={env_config.get('resolution')} but the estimator reads "
                               f"{size} px views; set env_config.resolution={size}")  # fmt: skip
    return net, relpose_kwargs


def check_steps_cache(cache: str | None) -> None:
    """Refuse a ``steps_cache`` that cannot be a folder (it, or a folder above it, is a file) before the run
    folder is made, instead of after the steps are encoded."""
    if cache is None:
        return
    for path in (Path(cache), *Path(cache).parents):
        if path.exists():
            if not path.is_dir():
                raise NavpipeError(f"steps_cache={cache}: {path} is a file, not a folder; pass a folder for the "
                                   "cached steps (or steps_cache=null to keep none)")  # fmt: skip
            return


def load_run_config(run: Path) -> AgentConfig:
    """The config a run was started with (``--resume`` goes on with it)."""
    from pipeline.config import from_dict, read_yaml_mapping

    check_resumable(run, STAGE)
    return from_dict(AgentConfig, read_yaml_mapping(Path(run) / "config.yaml"))


def train_agent(cfg: AgentConfig, run: Path, show_progress: bool = True, resume: bool = False) -> Path:
    """Behaviour cloning, then ``dagger_iterations`` of DAgger; returns the last checkpoint's folder. With
    ``resume``, go on from the run's latest checkpoint exactly as a run never killed."""
    run = Path(run)
    (check_resumable if resume else check_new_run)(run, STAGE)
    net, relpose_kwargs = check_inputs(cfg)
    with held_run(run, STAGE):  # makes the folder, and takes it back if nothing is written
        (check_resumable if resume else check_new_run)(run, STAGE)  # again, now that no one else can write
        last = latest_checkpoint(run)
        if last is not None and read_meta(last).get("version") == cfg.dagger_iterations + cfg.ppo_iterations:
            print(f"{run} is complete (checkpoint {last.name}); nothing to do")
            return last
        torch.set_num_threads(cfg.threads)
        keep_freed_blocks()  # encoding chunks of a few hundred panoramas: reuse the blocks, do not remap them
        memory = agent_memory(cfg)
        oracle = LabelledSteps.join(
            [dataset_steps(net, root, memory, cfg.max_episodes, show_progress, cfg.steps_cache, cfg.goal, cfg.trail)
             for root in cfg.datasets]
        ) if cfg.datasets and (cfg.init_from is None or cfg.dagger_iterations) else None  # fmt: skip
        held_out = (
            dataset_steps(
                net,
                cfg.validation_dataset,
                memory,
                show_progress=show_progress,
                cache=cfg.steps_cache,
                goal=cfg.goal,
                trail=cfg.trail,
            )
            if cfg.validation_dataset
            else None
        )
        if not resume:
            save_config(cfg, run / "config.yaml")
        return _train(cfg, run, net, relpose_kwargs, oracle, held_out, show_progress)


def _start(
    cfg: AgentConfig, run: Path, net: RelPoseNet, relpose_kwargs: dict[str, Any]
) -> tuple[RelPoseAgent, MomentumContrast | None, torch.optim.Optimizer, np.random.Generator, int, float]:
    """A new agent, its SSL modules (None without ``ssl.enabled``), optimizer and generator, or those of the
    latest checkpoint; its version (-1: none yet) and the run's wall time so far."""
    torch.manual_seed(cfg.seed)
    memory = agent_memory(cfg)
    confident = isinstance(memory, ConfidentMemory)
    agent = RelPoseAgent(relpose_kwargs, context_dim(net, cfg.trail, confident), cfg.view_channels, cfg.hidden,
                         critic=cfg.ppo_iterations > 0, tuned_top=cfg.tune_top,
                         memory=memory.to_dict() if confident else None)  # fmt: skip
    agent.relpose.load_state_dict(net.state_dict())
    if agent.top is not None:  # the network's own, until the init's (if it has one) or PPO's replace it
        agent.top.start_from(net.encoder)
    if cfg.init_from is not None:  # the imitation run's actor; a critic it lacks starts fresh
        agent.load_actor(load_checkpoint(cfg.init_from).state_dict)
    contrast = column_contrast(agent, cfg.ssl) if cfg.ssl.enabled else None  # its EMA branch: the init's map
    rng = np.random.default_rng(cfg.seed)
    last = latest_checkpoint(run)
    if last is None:
        return agent, contrast, optimizer(agent, cfg, 0, contrast), rng, -1, 0.0
    version = int(read_meta(last)["version"])
    opt = optimizer(agent, cfg, version, contrast)
    saved = restore_state(last, agent, opt, rng)
    if contrast is not None:
        contrast.load_state_dict(saved["ssl"])
    return agent, contrast, opt, rng, version, float(saved["wall_s"])


def optimizer(
    agent: RelPoseAgent, cfg: AgentConfig, version: int, contrast: MomentumContrast | None = None
) -> torch.optim.Optimizer:
    """The optimizer that wrote checkpoint ``version``: imitation's AdamW over the actor up to the last DAgger
    checkpoint, PPO's Adam over actor and critic (and the SSL projection, with ``contrast``) after it."""
    if version <= cfg.dagger_iterations:
        return torch.optim.AdamW(agent.actor_parameters(), lr=cfg.learning_rate, weight_decay=cfg.weight_decay)
    params = [p for p in agent.parameters() if p.requires_grad]
    params += list(contrast.projection.parameters()) if contrast is not None else []
    return torch.optim.Adam(params, lr=cfg.ppo.learning_rate, eps=cfg.ppo.adam_eps)


PPO_SEED_OFFSET = 2000  # PPO's episodes: seeds of their own, never DAgger's or the oracle datasets'


def _block(cfg: AgentConfig, k: int, phase: str) -> range:
    """The seed indices checkpoint k's iteration plays in ``phase``, whatever was killed and resumed before."""
    if phase == "dagger":
        return range((k - 1) * cfg.dagger_episodes, k * cfg.dagger_episodes)
    p = k - cfg.dagger_iterations
    return range((p - 1) * cfg.ppo_episodes, p * cfg.ppo_episodes)


def _play(cfg: AgentConfig, run: Path, k: int, phase: str, show_progress: bool) -> int:
    """Iteration ``k``'s episodes, played by checkpoint k-1 into ``<run>/<phase>``: DAgger's with the oracle's
    share ``dagger.beta(k-1)``, PPO's alone. Its whole block, or after a kill exactly the seed indices no shard
    holds; returns how many episodes it played."""
    root = run / phase
    seed = cfg.seed + (DAGGER_SEED_OFFSET if phase == "dagger" else PPO_SEED_OFFSET)
    covered = covered_seed_indices(RolloutDataset.open(root), seed) if is_dataset(root) else set()
    missing = [i for i in _block(cfg, k, phase) if i not in covered]
    per_shard = cfg.dagger_episodes if phase == "dagger" else cfg.ppo_episodes
    mix = cfg.dagger.beta(k - 1) if phase == "dagger" else 0.0
    for first, count in contiguous_runs(missing):
        collect(
            CollectConfig(
                env=cfg.env, policy=str(checkpoint_dir(run, k - 1)), episodes=count, first_index=first,
                actors=min(cfg.actors, count), envs_per_actor=cfg.envs_per_actor, formats=("mcap",),
                out=str(root), split="train", seed=seed,
                episodes_per_shard=per_shard, env_config=dict(cfg.env_config), oracle_mix=mix,
            ),
            show_progress=show_progress,
        )  # fmt: skip
    return len(missing)


def _ppo_episodes(run: Path, cfg: AgentConfig, k: int) -> list:
    """The episodes checkpoint k-1 played for PPO iteration k, in seed order, with what the update reads."""
    ds = RolloutDataset.open(run / "ppo")
    fields = [*fields_for(cfg.goal), *RL_FIELDS]
    shards = sorted(ds.shards(policy_version=[k - 1]), key=lambda r: (r.seed, r.seed_index_start))
    return [ep for record in shards for ep in read_record(ds.root, record, ds.schema, fields)]


def _train(
    cfg: AgentConfig,
    run: Path,
    net: RelPoseNet,
    relpose_kwargs: dict[str, Any],
    oracle: LabelledSteps | None,
    held_out: LabelledSteps | None,
    show_progress: bool,
) -> Path:
    """BC (checkpoint 0), then the DAgger iterations, from a fresh start or the latest checkpoint."""
    agent, contrast, opt, rng, version, wall_before = _start(cfg, run, net, relpose_kwargs)
    started = time.monotonic() - wall_before
    writer = tensorboard(run)
    recorded = unlogged_record(run)
    if recorded is not None:
        append_log(run, recorded, writer)
    # What the passes after checkpoint `version` learn from: the oracle's steps, then each iteration's so far.
    dagger_done = range(1, min(version, cfg.dagger_iterations) + 1)
    parts = [*([oracle] if oracle is not None else []), *(_played(net, run, cfg, v) for v in dagger_done)]
    data = LabelledSteps.join(parts) if parts else None
    total = cfg.dagger_iterations + cfg.ppo_iterations + 1
    bar = tqdm(total=total, initial=version + 1, desc=STAGE, unit="ckpt", disable=not show_progress)

    def checkpoint(k: int, loss: float, extra: dict[str, Any]) -> Path:
        steps = len(data) if data is not None else 0
        line = {"version": k, "steps": steps, "loss": round(loss, 4), **label_metrics(agent, held_out),
                **extra, "wall_s": round(time.monotonic() - started, 1)}  # fmt: skip
        state = {**exact_state(opt, rng), "wall_s": line["wall_s"]}
        if contrast is not None:
            state["ssl"] = contrast.state_dict()
        path = save_checkpoint(run, k, agent, config=to_dict(cfg), frames=steps, trainer_state=state,
                               extra={"metrics": line, "log": line})  # fmt: skip
        append_log(run, line, writer)
        bar.update(1)
        if show_progress:
            tqdm.write(json.dumps(line))
        return path

    last = latest_checkpoint(run)
    if version < 0 and cfg.init_from is not None:
        last = checkpoint(0, 0.0, {"init_from": cfg.init_from})
    elif version < 0:
        last = checkpoint(0, _passes(agent, opt, data, cfg.epochs, cfg, rng), {"dagger/beta": 1.0})
    for k in range(max(version, 0) + 1, cfg.dagger_iterations + 1):
        _play(cfg, run, k, "dagger", show_progress)
        played = _played(net, run, cfg, k)
        data = LabelledSteps.join([data, played]) if data is not None else played
        loss = _passes(agent, opt, data, cfg.dagger_epochs, cfg, rng)
        last = checkpoint(k, loss, {"dagger/beta": cfg.dagger.beta(k - 1), "dagger/played_steps": len(played)})
    fresh_ppo_optimizer = version <= cfg.dagger_iterations  # the optimizer in hand is imitation's
    for k in range(max(version, cfg.dagger_iterations) + 1, cfg.dagger_iterations + cfg.ppo_iterations + 1):
        if fresh_ppo_optimizer:
            opt, fresh_ppo_optimizer = optimizer(agent, cfg, k, contrast), False
        t0 = time.monotonic()
        played = _play(cfg, run, k, "ppo", show_progress)
        t1 = time.monotonic()
        episodes = _ppo_episodes(run, cfg, k)
        memory = agent_memory(cfg)
        motion = Motion.for_memory(cfg.env_config, memory_rate(memory), REPLAYED)
        steps = labelled_steps(net, episodes, memory, goal=cfg.goal, motion=motion, trail=cfg.trail)
        r = rollout(steps, episodes, cfg.reward, cfg.env_config, agent)
        gen = torch.Generator().manual_seed(int(rng.integers(2**62)))
        warmup = k - cfg.dagger_iterations <= cfg.critic_warmup
        size = int(relpose_kwargs.get("image_size", 64))
        ssl = None if contrast is None or warmup else column_ssl(contrast, net, episodes, cfg.ssl, size)
        stats = ppo_update(agent, opt, r, cfg.ppo, gen, value_only=warmup, ssl=ssl)
        t2 = time.monotonic()
        frames = sum(r.lengths)
        success = np.mean([bool(ep.meta.get("success")) for ep in episodes])
        # Rates of this process's work: a block a killed run had already played has no collection time here.
        rates = {"learn_fps": frames / max(t2 - t1, 1e-9)}
        if played == cfg.ppo_episodes:
            rates.update(collect_fps=frames / max(t1 - t0, 1e-9), fps=frames / max(t2 - t0, 1e-9))
        last = checkpoint(k, stats["ppo/pg_loss"], {**stats, "ppo/frames": frames, "sr": float(success),
                          "spl": float(np.mean([ep.meta.get("spl", 0.0) for ep in episodes])), **rates})  # fmt: skip
        del episodes, r, ssl
    bar.close()
    if writer is not None:
        writer.close()
    return last


def _played(net: RelPoseNet, run: Path, cfg: AgentConfig, k: int) -> LabelledSteps:
    """The labelled steps DAgger iteration ``k`` played (checkpoint k-1's episodes), in seed order."""
    return dataset_steps(net, run / "dagger", agent_memory(cfg), goal=cfg.goal, trail=cfg.trail, policy_version=[k - 1])
