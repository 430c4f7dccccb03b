"""One actor process: its own vector env, its own policy, its own shards.

The actor plays the episodes whose seed indices it was given, writes each finished episode to one shard per
format, and commits a shard every ``episodes_per_shard`` episodes (and at the end). Episode ``j`` of seed ``s``
is seeded from ``SeedSequence([s, j])``: the env seed, the policy seed and the augmentation seed all derive
from it, so an episode is the same whichever actor or sub-env plays it. Sub-envs left idle once the actor's
episodes are all assigned keep stepping (a vector env steps all) but nothing of theirs is stored.
"""

from __future__ import annotations

import ctypes
import fcntl
import os
import signal
import socket
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import IO, Any

import numpy as np

from pipeline.actors.envs import env_entry, make_policy, make_vector_env
from pipeline.errors import NavpipeError
from pipeline.policy import Policy
from pipeline.store.dataset import RolloutDataset
from pipeline.store.episode import EpisodeRecorder, to_jsonable
from pipeline.store.manifest import MANIFEST_NAME
from pipeline.store.shards import PendingShard, ShardInfo, commit_together, pid_alive


@dataclass(frozen=True)
class ActorTask:
    """Everything an actor process needs (plain values: it crosses a spawn boundary)."""

    actor: int
    env: str
    env_config: dict[str, Any]
    env_config_hash: str
    policy: str
    root: str
    # The formats each shard is stored in; empty plays the same episodes and stores nothing (no recorder, no
    # shard), which is what the store's cost is measured against.
    formats: tuple[str, ...]
    seed: int
    first_index: int  # this actor plays seed indices [first_index, first_index + episodes)
    episodes: int
    num_envs: int
    episodes_per_shard: int
    parent_pid: int = 0  # the collector of a spawned actor (0: played in the collector's own process)
    oracle_mix: float = 0.0  # DAgger: the oracle acts with this probability at each step (MixturePolicy)
    vector_env: str = "native"  # the env's own vector env where it has one, or "sync" (make_vector_env)
    # A Ray actor's driver (no parent of it): its pid and host. Ray ends an orphaned actor only ~1.5 s after its
    # driver died, so the actor itself checks, lest it write into a staging folder the next collect clears.
    driver_pid: int = 0
    driver_host: str = ""


ACTORS_LOCK = "actors.lock"  # every live actor process holds a shared lock on root/ACTORS_LOCK


class CollectorGone(NavpipeError):
    """The collector that started this actor died: nothing more may be committed (another may be starting)."""


def check_parent(task: ActorTask) -> None:
    """Stop an orphaned actor before it starts, and before its next step, shard or commit (covers non-Linux, the
    prctl start-up race, and Ray actors, whose driver is no parent of theirs)."""
    if task.parent_pid and os.getppid() != task.parent_pid:
        raise CollectorGone(f"actor {task.actor}: its collector (pid {task.parent_pid}) died; stopping")
    if task.driver_pid and not driver_alive(task):
        raise CollectorGone(f"actor {task.actor}: its driver (pid {task.driver_pid}) is gone; stopping")


def driver_alive(task: ActorTask) -> bool:
    """On the driver's host, its pid tells; on any other node, its staging manifest, which the driver made and
    which the driver (giving up an attempt) or the next collect (clearing a dead driver's staging) removes."""
    if task.driver_host == socket.gethostname() and not pid_alive(task.driver_pid):
        return False
    return os.path.isfile(os.path.join(task.root, MANIFEST_NAME))


def die_with_parent() -> None:
    """Ask Linux to SIGKILL this process when its parent thread dies (``PR_SET_PDEATHSIG``).

    An actor killed this way leaves at worst a temporary shard of a dead pid, which the next collect removes.
    The signal follows the *thread* that started the actor: collect starts actors from the calling thread.
    """
    if not sys.platform.startswith("linux"):
        return
    pr_set_pdeathsig = 1
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(pr_set_pdeathsig, int(signal.SIGKILL), 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG) failed")


def hold_actor_lock(root: str) -> IO[str]:
    """A shared lock on ``root/actors.lock``, held while the returned file is open (the kernel drops it at exit).

    A collector takes this lock exclusively before it starts actors, so it refuses to start while an actor
    of an earlier (killed) collection still runs.
    """
    handle = open(os.path.join(root, ACTORS_LOCK), "a")  # noqa: SIM115 (the caller closes it: `with`)
    fcntl.flock(handle.fileno(), fcntl.LOCK_SH)
    return handle


def contiguous_runs(indices: list[int]) -> list[tuple[int, int]]:
    """(first, count) of each run of consecutive values in sorted ``indices``: one collection (or
    replacement actor) per run of missing seed indices."""
    runs: list[tuple[int, int]] = []
    for index in indices:
        if runs and runs[-1][0] + runs[-1][1] == index:
            runs[-1] = (runs[-1][0], runs[-1][1] + 1)
        else:
            runs.append((index, 1))
    return runs


def episode_seeds(seed: int, index: int) -> tuple[int, int, int]:
    """(env, policy, augmentation) seeds of episode ``index`` of a collection seeded ``seed``."""
    env_seed, policy_seed, aug_seed = np.random.SeedSequence([seed, index]).generate_state(3)
    return int(env_seed), int(policy_seed), int(aug_seed)


def unbatch_info(infos: dict[str, Any], n: int) -> list[dict[str, Any]]:
    """Gymnasium's batched info dict (values plus ``_key`` masks) back into one dict per sub-env."""
    out: list[dict[str, Any]] = [{} for _ in range(n)]
    for key, values in infos.items():
        if key.startswith("_"):
            continue
        mask = infos.get(f"_{key}", np.ones(n, bool))
        for i in range(n):
            if mask[i]:
                out[i][key] = values[i]
    return out


def _sub_obs(obs: dict[str, np.ndarray], i: int) -> dict[str, np.ndarray]:
    return {k: v[i] for k, v in obs.items()}


class _ShardSet:
    """The open shards of one actor (one per format), rotated every ``episodes_per_shard`` episodes."""

    def __init__(self, ds: RolloutDataset, task: ActorTask, policy_name: str, policy_version: int) -> None:
        self.ds, self.task = ds, task
        self.policy_name, self.policy_version = policy_name, policy_version
        self.count = 0
        self.open: list[PendingShard] = []

    def _start(self) -> None:
        t = self.task
        check_parent(t)
        info = ShardInfo(
            shard_id=f"s{t.seed}-i{t.first_index:06d}-{self.count:03d}",
            env_id=self.ds.manifest.env_id,
            env_config_hash=t.env_config_hash,
            split=str(t.env_config.get("split", "")),
            policy=self.policy_name,
            policy_version=self.policy_version,
            seed=t.seed,
            actor=t.actor,
        )
        self.open = [self.ds.new_shard(fmt, info) for fmt in t.formats]
        self.count += 1

    def add(self, episode) -> None:
        if not self.task.formats:
            return
        if not self.open:
            self._start()
        for shard in self.open:
            shard.add_episode(episode)
        if self.open[0].episodes >= self.task.episodes_per_shard:
            self.commit()

    def commit(self) -> None:
        """All formats of the shard in one manifest update, so a kill never lists one without the other."""
        if self.open:
            check_parent(self.task)
            commit_together(self.ds.root, self.open)
        self.open = []

    def abort(self) -> None:
        for shard in self.open:
            shard.abort()
        self.open = []


@dataclass
class _SubEnv:
    """What one sub-env of the vector env is playing."""

    index: int | None = None  # the seed index of its episode; None once idle (it steps, nothing is stored)
    recorder: EpisodeRecorder | None = None  # None when idle or when the store is off
    steps: int = 0  # steps of the current episode so far

    @property
    def playing(self) -> bool:
        return self.index is not None


class _EpisodeDealer:
    """Deals the actor's seed indices ``[first_index, first_index + episodes)`` to sub-envs, in order."""

    def __init__(self, task: ActorTask, ds: RolloutDataset, policy: Policy) -> None:
        self.task, self.ds, self.policy = task, ds, policy
        self.next_index = task.first_index
        self.stop_index = task.first_index + task.episodes

    def deal(self, i: int, sub: _SubEnv) -> int:
        """Start sub-env ``i``'s next episode (or leave it idle once all are dealt); the env seed to reset it with.

        Resets the policy's per-episode state of sub-env ``i`` from the episode's seeds, and opens the recorder.
        """
        sub.steps = 0
        if self.next_index >= self.stop_index:
            sub.index, sub.recorder = None, None
            return 0
        task, policy = self.task, self.policy
        index = self.next_index
        self.next_index += 1
        env_seed, policy_seed, aug_seed = episode_seeds(task.seed, index)
        sub.index = index
        policy.reset(i, policy_seed, aug_seed)
        sub.recorder = None
        if task.formats:  # no formats: play only (ActorTask.formats)
            meta = {
                "seed": task.seed,
                "seed_index": index,
                "env_seed": env_seed,
                "policy_seed": policy_seed,
                "augmentation_seed": aug_seed,
                "policy": policy.name,
                "policy_version": policy.version,
                "actor": task.actor,
            }
            sub.recorder = EpisodeRecorder(self.ds.schema, meta)
        return env_seed

    def began(self, sub: _SubEnv, reset_info: dict[str, Any]) -> None:
        """Copy the episode metadata the env's reset info gives (episode id, scene, start and goal...)."""
        if sub.recorder is not None:
            info = {k: to_jsonable(reset_info[k]) for k in self.ds.schema.episode_info if k in reset_info}
            sub.recorder.meta.update(info)


def _episode_indices(subs: list[_SubEnv]) -> list[int]:
    """Each sub-env's seed index, the episode it plays of a fixed episode set (0 for an idle one: it plays
    unrecorded)."""
    return [0 if sub.index is None else sub.index for sub in subs]


def reset_worlds(
    envs: Any, seeds: list[int], mask: np.ndarray | None, episode_indices: list[int] | None
) -> tuple[Any, list[dict[str, Any]]]:
    """Reset the worlds of ``mask`` (all if None) with their seeds; the observations and each world's info.

    With ``episode_indices`` (an env playing a fixed episode set), world i plays the set's episode
    ``episode_indices[i]``, so seed index j is episode j whichever actor and world plays it. Gymnasium's vector
    reset hands every world the same options, so each world then gets a reset of its own.
    """
    n = envs.num_envs
    if episode_indices is None:
        options = None if mask is None else {"reset_mask": mask}
        obs, batched = envs.reset(seed=seeds, options=options)
        return obs, unbatch_info(batched, n)
    worlds = [int(i) for i in (range(n) if mask is None else np.flatnonzero(mask))]
    infos: list[dict[str, Any]] = [{} for _ in range(n)]
    obs = None
    for k, i in enumerate(worlds):
        options: dict[str, Any] = {"episode_index": int(episode_indices[i])}
        if k or mask is not None:  # a first reset starts every world (here on world i's episode), then each anew
            options["reset_mask"] = np.arange(n) == i
        obs, batched = envs.reset(seed=seeds, options=options)
        infos[i] = unbatch_info(batched, n)[i]
    return obs, infos


def play(task: ActorTask, progress: Any = None, on_played: Callable[[float], None] | None = None) -> int:
    """Play and store the actor's episodes; returns the number of frames played (= stored, with formats).

    The alignment rule (docs/ARCHITECTURE.md section 4): the observation a step stores is the one the policy
    acted on, and the info stored with it is the one that came with that observation, from ``reset`` or from the
    previous ``step``. So ``obs`` and ``infos`` always travel together; when a sub-env's episode ends, its final
    step info goes into the episode's outcome and the info of its reset takes its place beside the reset
    observation.

    ``progress``, a queue, gets ``("episode", actor, steps)`` for every finished episode. ``on_played``, if
    given, is called once with the seconds from the first reset to the last commit: the part the store can slow
    down, without the env's construction and closing (bench/bench_store.py compares it with and without
    ``task.formats``).
    """
    check_parent(task)
    entry = env_entry(task.env)
    ds = RolloutDataset.open(task.root)
    envs = make_vector_env(entry, task.env_config, task.num_envs, task.vector_env)
    policy = make_policy(task.policy, entry, envs, task.oracle_mix, task.env_config)
    shards = _ShardSet(ds, task, policy.name, policy.version)
    dealer = _EpisodeDealer(task, ds, policy)
    n = envs.num_envs
    subs = [_SubEnv() for _ in range(n)]
    frames = 0
    started = time.perf_counter()
    try:
        fixed = entry.plays_episode_set(task.env_config)
        seeds = [dealer.deal(i, sub) for i, sub in enumerate(subs)]
        obs, infos = reset_worlds(envs, seeds, None, _episode_indices(subs) if fixed else None)
        for sub, info in zip(subs, infos, strict=True):
            dealer.began(sub, info)
        while any(sub.playing for sub in subs):
            check_parent(task)
            out = policy.act(obs, infos)
            next_obs, rewards, terms, truncs, batched = envs.step(out.actions)
            next_infos = unbatch_info(batched, n)
            done = np.logical_or(terms, truncs)
            for i, sub in enumerate(subs):
                if not sub.playing:
                    continue
                sub.steps += 1
                if sub.recorder is not None:
                    sub.recorder.add_step(
                        _sub_obs(obs, i),
                        infos[i],
                        out.actions[i],
                        float(out.log_probs[i]),
                        float(out.values[i]),
                        policy.version,
                        float(rewards[i]),
                        bool(terms[i]),
                        bool(truncs[i]),
                    )
                if done[i]:
                    if sub.recorder is not None:
                        shards.add(sub.recorder.finish(next_infos[i]))
                    frames += sub.steps
                    if progress is not None:
                        progress.put(("episode", task.actor, sub.steps))
            if done.any():
                seeds = [dealer.deal(i, sub) if done[i] else 0 for i, sub in enumerate(subs)]
                next_obs, reset_infos = reset_worlds(envs, seeds, done, _episode_indices(subs) if fixed else None)
                for i in np.flatnonzero(done):
                    next_infos[i] = reset_infos[i]
                    dealer.began(subs[i], reset_infos[i])
            obs, infos = next_obs, next_infos
        shards.commit()
        if on_played is not None:
            on_played(time.perf_counter() - started)
    except BaseException:
        shards.abort()
        raise
    finally:
        envs.close()
    return frames


def actor_main(tasks: list[ActorTask], progress: Any) -> None:
    """Process entry point: bind to the collector, play the tasks in turn (one per contiguous block of seed
    indices: a collect filling holes gives an actor several), then report ``done`` or the error on the queue."""
    actor = tasks[0].actor
    frames = 0
    try:
        die_with_parent()
        with hold_actor_lock(tasks[0].root):
            for task in tasks:
                check_parent(task)  # the collector may have died before prctl took effect
                frames += play(task, progress)
    except BaseException as exc:  # reported to the parent, which prints one clear message
        message = str(exc) if isinstance(exc, NavpipeError) else traceback.format_exc()
        progress.put(("error", actor, message))
        raise SystemExit(1) from None
    progress.put(("done", actor, frames))
