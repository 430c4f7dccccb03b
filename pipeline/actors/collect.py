"""``collect``: K actor processes fill one dataset; the parent checks inputs, shows progress, reports.

Everything that can be wrong with the input (env, policy, formats, output folder, a dataset of another env or
config) is checked in the parent before any process starts, so bad input touches nothing: a checkpoint policy
is loaded and acts once on a probe reset of the env there. The parent holds
``collect.lock`` for the whole run (one collection per dataset at a time) and, under it, repairs what a crashed
earlier run left: it removes temporary and unlisted shards (a dead Ray driver's staging folders among them) and
replaces a shard that lacks one of the dataset's formats. Without ``first_index`` it then plays the indices of
its seed that no shard holds (holes a killed collection left) before appending after the highest one.

Actors die with their collector (``PR_SET_PDEATHSIG``, and a parent check before every step and commit), and
each holds a shared lock on ``actors.lock`` while it plays: a collector refuses to start while an actor of an
earlier, killed collector still holds it, so no seed index can be played and stored twice.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import fcntl
import multiprocessing as mp
import os
import queue
import re
import socket
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gymnasium.vector.utils import concatenate, create_empty_array
from tqdm import tqdm

from pipeline.actors.actor import ACTORS_LOCK, ActorTask, actor_main, contiguous_runs, play
from pipeline.actors.envs import (
    VECTOR_ENVS,
    check_policy_spec,
    env_entry,
    is_named_policy,
    make_env,
    resolve_env_config,
)
from pipeline.actors.policies import CheckpointPolicy
from pipeline.config import ConfigError, save_config
from pipeline.errors import NavpipeError
from pipeline.store.dataset import (
    RolloutDataset,
    covered_seed_indices,
    dataset_root,
    incomplete_shards,
    seed_holes,
)
from pipeline.store.manifest import FORMATS, ShardRecord, StoreError, config_hash, locked
from pipeline.store.schema import build_schema
from pipeline.store.shards import drop_shards, remove_untrusted


@dataclass
class CollectConfig:
    """What ``navpipe collect`` runs; every field can come from configs/collect/*.yaml or key=value."""

    env: str = "imagenav"  # imagenav | icemaze | synthetic (render-free stand-in, for tests and benches)
    policy: str = "random"  # random | oracle | path to a checkpoint
    episodes: int = 8
    actors: int = 2  # actor processes; each runs its own vector env and writes its own shards
    envs_per_actor: int = 1  # sub-envs of each actor's vector env (a batched policy forward covers them)
    # "native": the env's own vector env where it registers one (ImageNav's: arrays over worlds, one render call
    # per scene, the same episodes); "sync": a Gymnasium SyncVectorEnv of single envs.
    vector_env: str = "native"
    formats: tuple[str, ...] = ("lerobot", "mcap")  # one or both; every shard is stored in each
    out: str = "imagenav"  # dataset folder; a bare name means datasets/<name>
    split: str | None = None  # train | test; None keeps the env config's own
    seed: int = 0
    # First seed index to play (indices first_index .. first_index + episodes - 1); None plays the seed's
    # indices that no shard holds (holes of a killed collection), then continues after the highest stored one.
    # The trainer's resume sets it to refill exactly the seed block a kill left missing.
    first_index: int | None = None
    episodes_per_shard: int = 16
    env_config: dict[str, Any] = field(default_factory=dict)  # fields of the env's config dataclass
    # Play the single actor in this process (no spawn, warm imports, GL context and scene caches): what the
    # trainer's loop uses, where spawning an actor per iteration cost more than the iteration's rendering.
    in_process: bool = False
    # DAgger's mixture (pipeline/actors/policies.py MixturePolicy): at every step the env's oracle acts with this
    # probability instead of ``policy``. 0: ``policy`` alone.
    oracle_mix: float = 0.0
    # Actors as Ray actors (pipeline/actors/ray_actors.py): "local" starts a Ray cluster for this command, "auto"
    # joins the running one, HOST:PORT is a head node. None: local actor processes. The dataset folder must be
    # at the same path on every node; the driver (this process) is the only writer of its manifest.
    ray: str | None = None
    # GPUs each Ray actor reserves instead of one CPU; 0: one GPU for env_config.renderer=warp on a cluster with
    # GPUs, one CPU otherwise.
    ray_gpus: float = 0.0
    ray_replacements: int = 3  # times a block's Ray actor may die and be replaced before the block fails

    def __post_init__(self) -> None:
        unknown = [f for f in self.formats if f not in FORMATS]
        if unknown or not self.formats:
            what = f"unknown {unknown}" if unknown else "a collect stores its episodes in at least one"
            raise ConfigError(f"formats={list(self.formats)}: {what}; pick from {list(FORMATS)}")
        for name in ("episodes", "actors", "envs_per_actor", "episodes_per_shard"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name}={getattr(self, name)} must be >= 1")
        if self.vector_env not in VECTOR_ENVS:
            raise ConfigError(f"vector_env={self.vector_env!r} must be one of {list(VECTOR_ENVS)}")
        if self.in_process and self.actors != 1:
            raise ConfigError(f"in_process=true runs one actor in this process; set actors=1 (got {self.actors})")
        if self.first_index is not None and self.first_index < 0:
            raise ConfigError(f"first_index={self.first_index} must be >= 0")
        if not 0.0 <= self.oracle_mix <= 1.0:
            raise ConfigError(f"oracle_mix={self.oracle_mix} must be a probability in [0, 1]")
        if self.oracle_mix and self.policy == "oracle":
            raise ConfigError("oracle_mix mixes the oracle into another policy; --policy oracle is the oracle alone")
        if self.split not in (None, "train", "val", "test"):
            raise ConfigError(f"split={self.split!r} must be train, val or test")
        if self.ray is not None and (self.in_process or not self.ray.strip()):
            raise ConfigError(f"ray={self.ray!r}: give local, auto or HOST:PORT, and no in_process=true with it")
        if self.ray_gpus < 0 or self.ray_replacements < 0:
            raise ConfigError(f"ray_gpus={self.ray_gpus} and ray_replacements={self.ray_replacements} must be >= 0")


@dataclass
class CollectResult:
    root: Path
    episodes: int
    frames: int
    seconds: float
    failures: dict[int, str]

    @property
    def frames_per_s(self) -> float:
        return self.frames / max(self.seconds, 1e-9)


def _probe_schema(entry, env_config: dict[str, Any], policy: str | None = None):
    """Build the schema from one real env: its spaces and the info of one reset.

    Given a checkpoint ``policy``, also load it and let it act once on that reset, so a file that is no
    checkpoint, or one of another env, fails here, in the collector, before the dataset folder is touched.
    """
    env = make_env(entry, env_config)
    try:
        obs, info = env.reset(seed=0)
        if policy is not None and not is_named_policy(policy):
            _try_checkpoint_policy(policy, entry, env_config, env, obs, info)
        return build_schema(entry.gym_id, env.observation_space, env.action_space, info)
    finally:
        env.close()


def _try_checkpoint_policy(
    spec: str, entry, env_config: dict[str, Any], env, obs: dict[str, Any], info: dict[str, Any]
) -> None:
    """Load the checkpoint as the actors will and act on one observation; NavpipeError if it does not fit."""
    policy = CheckpointPolicy(Path(spec), env.observation_space, env.action_space, 1, env_config)
    batched = concatenate(env.observation_space, [obs], create_empty_array(env.observation_space, 1))
    try:
        policy.reset(0, 0, 0)
        policy.act(batched, [info])
    except NavpipeError:
        raise
    except Exception as exc:  # a shape or key mismatch deep in the agent: name the cause, not the frame
        raise NavpipeError(
            f"--policy {spec} does not fit env {entry.name} ({type(exc).__name__}: {exc}); pass a checkpoint "
            f"trained on {entry.name}, or random / oracle"
        ) from None


def _split_work(total: int, actors: int) -> list[tuple[int, int]]:
    """(offset, count) per actor: contiguous blocks as equal as possible."""
    base, extra = divmod(total, actors)
    out, offset = [], 0
    for k in range(actors):
        count = base + (1 if k < extra else 0)
        out.append((offset, count))
        offset += count
    return [w for w in out if w[1] > 0]


def _check_formats(ds: RolloutDataset, cfg: CollectConfig) -> None:
    """Every shard of a dataset is stored in the dataset's formats: a reader choosing one must see all episodes."""
    if ds.manifest.shards and set(cfg.formats) != set(ds.formats):
        raise StoreError(
            f"{ds.root} stores its shards as {','.join(ds.formats)}; collect into it with "
            f"--format {','.join(ds.formats)}, or into another --out"
        )


def _overlaps(record: ShardRecord, start: int, stop: int) -> bool:
    return record.seed_index_start < stop and start < record.seed_index_end


def _replace_incomplete(ds: RolloutDataset, cfg: CollectConfig) -> None:
    """Drop the seed's shards that lack one of the dataset's formats (a kill between their formats' commits):
    their seed indices become holes, which this collect plays again into every format. With ``first_index``
    only those within its block: the others' indices would not be played again."""
    incomplete = incomplete_shards(ds)
    ids = {
        r.shard_id
        for r in ds.manifest.shards
        if r.shard_id in incomplete
        and r.seed == cfg.seed
        and (cfg.first_index is None or _overlaps(r, cfg.first_index, cfg.first_index + cfg.episodes))
    }
    for record in drop_shards(ds.root, ids) if ids else []:
        print(
            f"collect: shard {record.shard_id} lacked one of {', '.join(ds.formats)}; it is replaced, and seed "
            f"indices {record.seed_index_start}..{record.seed_index_end - 1} are played again",
            file=sys.stderr,
        )
    ds.refresh()


def _seed_indices(ds: RolloutDataset, cfg: CollectConfig) -> list[int]:
    """The seed indices this collection plays: an explicit block (refused if the dataset holds any of it), or
    the seed's holes first and then the indices after its highest stored one."""
    if cfg.first_index is None:
        holes = seed_holes(ds, cfg.seed)[: cfg.episodes]
        start = ds.next_seed_index(cfg.seed)
        return holes + list(range(start, start + cfg.episodes - len(holes)))
    wanted = set(range(cfg.first_index, cfg.first_index + cfg.episodes))
    taken = sorted(wanted & covered_seed_indices(ds, cfg.seed))
    if taken:
        raise StoreError(
            f"{ds.root} already holds seed indices {taken[0]}..{taken[-1]} of seed {cfg.seed}; pick another "
            "first_index, or leave it unset to fill the missing ones and continue after the stored ones"
        )
    return sorted(wanted)


def plan_tasks(
    cfg: CollectConfig, indices: list[int], make: Callable[[int, int, int], ActorTask]
) -> list[list[ActorTask]]:
    """Per actor, its tasks: an equal share of ``indices``, one task (``make(actor, first, count)``) per
    contiguous run of it, since an actor's shard ids and seeds follow from a block's first index."""
    plans = []
    for actor, (offset, count) in enumerate(_split_work(len(indices), cfg.actors)):
        runs = contiguous_runs(indices[offset : offset + count])
        plans.append([make(actor, first, n) for first, n in runs])
    return plans


def check_no_live_actors(root: Path) -> None:
    """Refuse while actors of an earlier collector still run: they hold ``actors.lock`` shared until they exit.

    Called under ``collect.lock``, so no other collector can start actors between this check and ours.
    """
    with open(root / ACTORS_LOCK, "a") as f:
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise StoreError(
                f"actors of an earlier collection into {root} still run (they hold {root / ACTORS_LOCK}); "
                f"wait for them to exit, or stop them (`fuser -v {root / ACTORS_LOCK}` lists them), then retry"
            ) from None
        fcntl.flock(f.fileno(), fcntl.LOCK_UN)


def _actor_process(tasks: list[ActorTask], progress: Any) -> None:
    """``actor_main``, with the env's modules imported first. A module that keeps an exception of its import
    (PyOpenGL keeps its accelerator's ImportError) keeps every frame above it alive; imported inside ``play``,
    that is play's, whose shards then outlive the failure to the interpreter's teardown, where a full disk's
    unflushed LeRobot metadata makes pyarrow abort with a C++ check on the collect's stderr."""
    with contextlib.suppress(Exception):  # play reports an env that cannot be imported
        env_entry(tasks[0].env).config_class()
    actor_main(tasks, progress)


def _run_actors(plans: list[list[ActorTask]], total: int, show_progress: bool) -> tuple[int, int, dict[int, str]]:
    """Start one actor process (spawn) per plan, follow their progress, collect their errors."""
    ctx = mp.get_context("spawn")
    progress = ctx.Queue()
    procs = {
        ts[0].actor: ctx.Process(target=_actor_process, args=(ts, progress), name=f"navpipe-actor-{ts[0].actor}")
        for ts in plans
    }
    for p in procs.values():
        p.start()
    episodes = frames = 0
    failures: dict[int, str] = {}
    finished: set[int] = set()
    start = time.perf_counter()
    bar = tqdm(total=total, unit="ep", desc="collect", disable=not show_progress, dynamic_ncols=True)
    try:
        while len(finished) < len(procs):
            try:
                kind, actor, value = progress.get(timeout=0.5)
            except queue.Empty:
                for k, p in procs.items():
                    if k not in finished and not p.is_alive() and progress.empty():
                        failures[k] = f"actor {k} died (exit code {p.exitcode}) before finishing its episodes"
                        finished.add(k)
                continue
            if kind == "episode":
                episodes, frames = episodes + 1, frames + value
                elapsed = time.perf_counter() - start
                bar.set_postfix_str(f"{episodes / elapsed:.2f} ep/s, {frames / elapsed:.0f} frames/s")
                bar.update(1)
            elif kind == "error":
                failures[actor] = value
                finished.add(actor)
            elif kind == "done":
                finished.add(actor)
    except KeyboardInterrupt:
        for p in procs.values():
            p.terminate()
        raise
    finally:
        bar.close()
        for p in procs.values():
            p.join()
    return episodes, frames, failures


def _run_ray(
    cfg: CollectConfig, ds: RolloutDataset, tasks: list[ActorTask], show_progress: bool
) -> tuple[int, int, dict[int, str]]:
    """The tasks on Ray actors (absolute paths: a Ray worker's working folder is not ours); each actor checks
    this driver is alive before it writes, as Ray ends an orphaned actor only a while after its driver died."""
    from pipeline.actors.ray_actors import ray_cluster, run_ray_actors

    policy = cfg.policy if is_named_policy(cfg.policy) else str(Path(cfg.policy).resolve())
    driver = {"parent_pid": 0, "driver_pid": os.getpid(), "driver_host": socket.gethostname()}
    tasks = [dataclasses.replace(t, policy=policy, **driver) for t in tasks]
    with ray_cluster(cfg.ray, num_cpus=cfg.actors):
        return run_ray_actors(ds, tasks, cfg.episodes, show_progress, cfg.ray_gpus, cfg.ray_replacements)


# A line of an actor's traceback for a full disk: Python's "OSError: [Errno 28] No space left on device: '<path>'",
# or pyarrow's "OSError: [Errno 28] Error writing bytes to file. Detail: [errno 28] ...", which names no path.
_DISK_FULL = re.compile(rf"^OSError: \[Errno {errno.ENOSPC}\] [^\n]*?(?:: '([^'\n]*)')?$", re.MULTILINE)


def disk_full(path: str | os.PathLike[str]) -> NavpipeError:
    """The one-line failure of a collect that ran out of disk: the fix is space, then the same command."""
    return NavpipeError(
        f"the disk is full writing {path}; free space, then run the same collect again (it fills the missing episodes)"
    )


def _disk_full_path(failures: dict[int, str], shards: Path) -> str | None:
    """The path a failed actor could not write for lack of space (``shards``, the folder it wrote in, where its
    error named none), if that is why one failed."""
    found = (m for msg in failures.values() if (m := _DISK_FULL.search(msg)))
    return next((m.group(1) or str(shards) for m in found), None)


def _play_in_process(tasks: list[ActorTask], shards: Path) -> int:
    """The tasks in this process; errors propagate (play() aborts its pending shards first), a full disk as one
    line."""
    try:
        return sum(play(t) for t in tasks)
    except OSError as exc:
        if exc.errno != errno.ENOSPC:
            raise
        raise disk_full(exc.filename or shards) from None


def collect(cfg: CollectConfig, show_progress: bool = True) -> CollectResult:
    """Run a collection into ``cfg.out``; raises NavpipeError with one clear message on bad input or failure."""
    entry = env_entry(cfg.env)
    check_policy_spec(cfg.policy)
    env_config = resolve_env_config(entry, cfg.env_config, cfg.split)
    root = dataset_root(cfg.out)
    schema = _probe_schema(entry, env_config, cfg.policy)
    ds = RolloutDataset.open_for_append(root, entry.gym_id, env_config, schema)
    with locked(root, "collect.lock", blocking=False):
        check_no_live_actors(root)
        remove_untrusted(root)
        ds.refresh()
        _check_formats(ds, cfg)
        _replace_incomplete(ds, cfg)
        indices = _seed_indices(ds, cfg)
        save_config(cfg, root / "runs" / f"collect-s{cfg.seed}-i{indices[0]:06d}.yaml")

        def make(actor: int, first: int, count: int) -> ActorTask:
            return ActorTask(
                actor=actor,
                env=cfg.env,
                env_config=env_config,
                env_config_hash=config_hash(env_config),
                policy=cfg.policy,
                root=str(root),
                formats=tuple(cfg.formats),
                seed=cfg.seed,
                first_index=first,
                episodes=count,
                num_envs=cfg.envs_per_actor,
                episodes_per_shard=cfg.episodes_per_shard,
                parent_pid=0 if cfg.in_process else os.getpid(),
                oracle_mix=cfg.oracle_mix,
                vector_env=cfg.vector_env,
            )

        plans = plan_tasks(cfg, indices, make)
        tasks = [t for ts in plans for t in ts]
        start = time.perf_counter()
        if cfg.in_process:
            frames = _play_in_process(tasks, root / "shards")
            episodes, failures = len(indices), {}
        elif cfg.ray is not None:
            episodes, frames, failures = _run_ray(cfg, ds, tasks, show_progress)
        else:
            episodes, frames, failures = _run_actors(plans, cfg.episodes, show_progress)
        seconds = time.perf_counter() - start
    if failures and (path := _disk_full_path(failures, root / "shards")) is not None:
        raise disk_full(path)
    if failures:
        lines = "\n".join(f"  actor {k}: {msg.strip()}" for k, msg in sorted(failures.items()))
        raise NavpipeError(
            f"{len(failures)} of {len(plans)} actors failed; shards they committed are kept, the rest was "
            f"dropped, and running collect again (without first_index) plays the missing seed indices first, "
            f"then appends:\n{lines}"
        )
    return CollectResult(root=root, episodes=episodes, frames=frames, seconds=seconds, failures=failures)
