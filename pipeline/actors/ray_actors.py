"""Actors as Ray actors (``navpipe collect --ray``, ``navpipe train ray=...``): the cluster plays, the driver commits.

Each Ray actor plays :class:`ActorTask` blocks with the same ``play`` as a local actor process, into a staging
dataset of its own (``pipeline/actors/staging.py``); the driver, the one process that writes the manifest,
adopts every complete shard it finds there. An actor reserves one CPU, or one GPU for an env on the Warp
renderer (``ray_gpus`` sets another share), so Ray runs at most one per CPU (GPU) of the cluster; blocks beyond
what the cluster holds wait for a free actor.

A killed actor (its process, or its node) is replaced: the driver adopts what the dead attempt committed, drops
its open shard with its staging folder, and starts a new attempt on exactly the block's seed indices that no
adopted shard holds, so the collection ends with the requested episodes, each once. A block whose actor dies
``max_replacements`` times, or whose ``play`` raises (bad input, a broken env: replaying would fail again), is
reported like a failed local actor: its committed shards are kept, and running collect again plays the seed
indices it left unplayed before appending.

Ray ends the actors of a dead driver only a while after it died, so each actor checks the driver is alive before
every step and shard (``check_parent``: the driver's pid on its host, its staging manifest elsewhere) and stops.

Idle actors are kept for the next collection of the same ``ray_cluster`` block (the training loop collects
every iteration), so imports and the process's caches stay warm, as with ``in_process`` locally; each task
still makes its own env and policy.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import sys
import time
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from tqdm import tqdm

from pipeline.actors.actor import ActorTask, contiguous_runs, play
from pipeline.actors.staging import Staging, adopt, discard, open_staging
from pipeline.errors import NavpipeError
from pipeline.store.dataset import RolloutDataset

POLL_S = 0.5  # how often the driver adopts newly committed shards and looks for finished or dead actors
# Ray's switch for single-node clusters: a cluster started for one command binds to loopback only.
LOOPBACK_ONLY = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"


class PlayActor:
    """The Ray actor: plays one task at a time in its own worker process, and stays up between tasks."""

    def play(self, task: ActorTask) -> int:
        """Frames played; the shards go to ``task.root`` (a staging dataset) exactly as a local actor's would."""
        return play(task)

    def pid(self) -> int:
        return os.getpid()


def check_ray_address(address: str | None) -> None:
    """Refuse an empty address early, with the three forms it can take."""
    if address is not None and not str(address).strip():
        raise NavpipeError("--ray needs local (a cluster for this command), auto (the running one) or HOST:PORT")


@dataclass
class _Pool:
    """Live Ray actors of one resource shape: idle ones are reused, at most ``limit`` exist at once."""

    options: dict[str, Any]
    limit: int
    idle: list[Any] = dataclasses.field(default_factory=list)
    live: int = 0

    def take(self) -> Any | None:
        """An idle actor, a new one while the cluster has room for it, or None (the task waits)."""
        import ray

        if self.idle:
            return self.idle.pop()
        if self.live >= self.limit:
            return None
        self.live += 1
        return ray.remote(PlayActor).options(**self.options).remote()

    def give(self, actor: Any) -> None:
        self.idle.append(actor)

    def drop(self, actor: Any) -> None:
        """Forget a dead (or given-up) actor and make sure Ray ends it."""
        import ray

        self.live -= 1
        with contextlib.suppress(Exception):
            ray.kill(actor, no_restart=True)

    def close(self) -> None:
        for actor in self.idle:
            self.drop(actor)
        self.idle.clear()


# Pools of the open ray_cluster block, by resource shape; None outside one (each collection then ends its actors).
_session_pools: dict[tuple, _Pool] | None = None


@contextlib.contextmanager
def ray_cluster(address: str, num_cpus: int | None = None) -> Iterator[None]:
    """Be connected to Ray for the block: ``local`` starts a cluster for this command (on loopback, with at least
    ``num_cpus`` CPUs), ``auto`` joins the running one (``RAY_ADDRESS``, or the one ``ray start`` left on this
    node), anything else is a head node's ``HOST:PORT``. A connection already open, by an enclosing block or by
    the caller's own ``ray.init``, is reused and left open."""
    global _session_pools
    check_ray_address(address)
    if address == "local":
        os.environ.setdefault(LOOPBACK_ONLY, "0")  # read when ray is imported, below
    import ray

    if ray.is_initialized():
        yield
        return
    kwargs: dict[str, Any] = {"include_dashboard": False, "logging_level": logging.WARNING}
    if address == "local":
        kwargs["num_cpus"] = max(os.cpu_count() or 1, num_cpus or 0)
    try:
        ray.init(address=address, **kwargs)
    except (ConnectionError, TimeoutError, ValueError) as exc:
        raise NavpipeError(
            f"--ray {address}: cannot connect to a Ray cluster ({exc}); start one with `ray start --head` on the "
            "head node and pass its HOST:PORT (or auto on a node of it), or pass --ray local; a cluster with token "
            "authentication also needs RAY_AUTH_MODE=token and its token here (Ray's token-auth docs)"
        ) from None
    _session_pools = {}
    try:
        yield
    finally:
        for pool in _session_pools.values():
            pool.close()
        _session_pools = None
        ray.shutdown()


def release_idle_actors() -> None:
    """End the idle actors the open ``ray_cluster`` block keeps, so the next collection starts new ones (a
    benchmark's cold start)."""
    for pool in (_session_pools or {}).values():
        pool.close()


def actor_gpus(gpus: float, env_config: dict[str, Any], cluster: dict[str, float]) -> float:
    """GPUs one actor reserves (0: one CPU instead): ``gpus`` when given; else one GPU for an env on the Warp
    renderer when the cluster has GPUs (Ray gives each actor its own, through CUDA_VISIBLE_DEVICES)."""
    if gpus:
        return gpus
    return 1.0 if env_config.get("renderer") == "warp" and cluster.get("GPU", 0.0) >= 1 else 0.0


def _pool_for(gpus: float, env_config: dict[str, Any]) -> tuple[_Pool, bool]:
    """The pool of actors of this shape (the session's, if a ray_cluster block is open) and whether we own it."""
    import ray

    cluster = ray.cluster_resources()
    gpus = actor_gpus(gpus, env_config, cluster)
    if gpus:
        options, have, unit = {"num_cpus": 0, "num_gpus": gpus, "max_restarts": 0}, "GPU", gpus
    else:
        options, have, unit = {"num_cpus": 1, "max_restarts": 0}, "CPU", 1.0
    total = float(cluster.get(have, 0.0))
    if total < unit:
        raise NavpipeError(
            f"the Ray cluster has {total:g} {have}s and an actor needs {unit:g}; "
            + ("add GPU nodes or set ray_gpus=0" if gpus else "add nodes with CPUs")
        )
    key = tuple(sorted(options.items()))
    if _session_pools is None:
        return _Pool(options, int(total // unit)), True
    if key not in _session_pools:
        _session_pools[key] = _Pool(options, int(total // unit))
    return _session_pools[key], False


def _task_message(exc: Exception) -> str:
    """What a failed ``play`` said: a NavpipeError's one line, or Ray's traceback of anything else."""
    cause = getattr(exc, "cause", None)
    return str(cause) if isinstance(cause, NavpipeError) else str(exc)


@dataclass
class _Attempt:
    actor: Any  # the Ray actor handle playing it
    staging: Staging
    deaths: int  # attempts of this block that died before this one


class _Driver:
    """Hands blocks to actors, adopts their shards, replaces dead actors; the totals count adopted work only."""

    def __init__(self, ds: RolloutDataset, pool: _Pool, max_replacements: int, bar: tqdm) -> None:
        self.ds, self.pool, self.max_replacements, self.bar = ds, pool, max_replacements, bar
        self.waiting: deque[tuple[ActorTask, int]] = deque()  # (task, deaths before it)
        self.running: dict[Any, _Attempt] = {}  # object ref of play() -> attempt
        self.attempts: dict[int, int] = {}  # actor number -> attempts started
        self.episodes = self.frames = 0
        self.failures: dict[int, str] = {}

    def start_waiting(self) -> None:
        while self.waiting:
            actor = self.pool.take()
            if actor is None:
                return
            task, deaths = self.waiting.popleft()
            attempt = self.attempts.get(task.actor, 0)
            self.attempts[task.actor] = attempt + 1
            staging = open_staging(self.ds, task, attempt)
            self.running[actor.play.remote(staging.task)] = _Attempt(actor, staging, deaths)

    def poll(self) -> None:
        """Adopt what running actors committed since the last poll (the progress bar counts adopted episodes)."""
        for attempt in self.running.values():
            self.bar.update(adopt(attempt.staging))

    def finish(self, ref: Any) -> None:
        """One play() returned, raised, or lost its actor: adopt its last shards, then settle the block."""
        import ray
        from ray.exceptions import RayActorError, RayTaskError

        attempt = self.running.pop(ref)
        task = attempt.staging.task
        try:
            frames = ray.get(ref)
        except RayActorError as exc:  # the process or its node died: replace it
            self.pool.drop(attempt.actor)
            self._settle_dead(attempt, str(exc).strip().splitlines()[0] if str(exc).strip() else "no message")
        except RayTaskError as exc:  # play() raised: replaying the block would fail the same way
            self.pool.give(attempt.actor)
            self._settle_partial(attempt)
            self.failures[task.actor] = _task_message(exc)
        else:
            self.pool.give(attempt.actor)
            self.bar.update(adopt(attempt.staging))
            missing = attempt.staging.missing() if task.formats else []
            if missing:
                self.failures[task.actor] = (
                    f"finished, but its staging dataset lacks seed indices {missing[0]}..{missing[-1]}"
                )
            self.episodes += attempt.staging.episodes if task.formats else task.episodes
            self.frames += attempt.staging.frames if task.formats else frames
        finally:
            discard(attempt.staging)

    def _settle_partial(self, attempt: _Attempt) -> None:
        self.bar.update(adopt(attempt.staging))
        self.episodes += attempt.staging.episodes
        self.frames += attempt.staging.frames

    def _settle_dead(self, attempt: _Attempt, reason: str) -> None:
        self._settle_partial(attempt)
        missing = attempt.staging.missing()
        if not missing:
            return
        task = attempt.staging.task
        if attempt.deaths >= self.max_replacements:
            self.failures[task.actor] = (
                f"its Ray actor died {attempt.deaths + 1} times (last: {reason}); seed indices "
                f"{missing[0]}..{missing[-1]} were not played"
            )
            return
        tqdm.write(
            f"collect: actor {task.actor}'s Ray actor died ({reason}); its uncommitted shard is dropped and seed "
            f"indices {missing[0]}..{missing[-1]} go to a new one",
            file=sys.stderr,
        )
        for first, count in contiguous_runs(missing):  # to the front: a replacement goes before blocks not yet started
            self.waiting.appendleft((dataclasses.replace(task, first_index=first, episodes=count), attempt.deaths + 1))

    def abort(self) -> None:
        """Interrupted: end every running actor; adopted shards stay, staged ones go."""
        for attempt in self.running.values():
            self.pool.drop(attempt.actor)
            discard(attempt.staging)
        self.running.clear()


def run_ray_actors(
    ds: RolloutDataset,
    tasks: list[ActorTask],
    total: int,
    show_progress: bool,
    gpus: float = 0.0,
    max_replacements: int = 3,
) -> tuple[int, int, dict[int, str]]:
    """Play ``tasks`` on Ray actors into ``ds``; returns (episodes, frames, failures) as the local path does.

    Call it inside a ``ray_cluster`` block. Episodes and frames count adopted shards (a dead attempt's uncommitted
    episodes are not counted; with the store off, each finished block counts whole).
    """
    import ray

    pool, owned = _pool_for(gpus, tasks[0].env_config if tasks else {})
    bar = tqdm(total=total, unit="ep", desc="collect (ray)", disable=not show_progress, dynamic_ncols=True)
    driver = _Driver(ds, pool, max_replacements, bar)
    driver.waiting.extend((task, 0) for task in tasks)
    start = time.perf_counter()
    try:
        driver.start_waiting()
        while driver.running:
            ready, _ = ray.wait(list(driver.running), num_returns=len(driver.running), timeout=POLL_S)
            driver.poll()
            for ref in ready:
                driver.finish(ref)
            driver.start_waiting()
            bar.set_postfix_str(f"{bar.n / (time.perf_counter() - start):.2f} ep/s, {len(driver.running)} actors")
        if driver.waiting:  # every actor of the pool is lost to us: nothing can play the rest
            raise NavpipeError(f"no Ray actor could be started for {len(driver.waiting)} blocks; is the cluster up?")
    except BaseException:
        driver.abort()
        raise
    finally:
        bar.close()
        if owned:
            pool.close()
    return driver.episodes, driver.frames, driver.failures
