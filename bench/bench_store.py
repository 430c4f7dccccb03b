"""Rollout store benchmark: collection overhead per format, reading through the batch iterator, write cost.

1. Collect: one actor (``pipeline.actors.actor.play``, in this process) plays the same ImageNav episodes (same
   seeds, oracle policy, 4x64x64 views) with the store off, with LeRobot and with MCAP, interleaved over
   ``--rounds`` so machine noise hits all three alike; steps/s from first reset to last commit. Target: store
   on >= 90% of store off, per format.
2. Read: the stored episodes through ``RolloutDataset.batches`` (observation + goal panoramas, 8 image fields),
   pinned to one core, repeated ``--read-passes`` times, with the shard checksums verified before decoding (the
   default) and without, interleaved. Target: >= 2000 frames/s per format.
3. Write: the same episodes written again by each shard writer alone (add_episode + commit): MB/s on disk,
   bytes per frame.

    MUJOCO_GL=egl .venv/bin/python bench/bench_store.py            # ~3 minutes on 2 CPU cores
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from pipeline.actors.actor import ActorTask, play
from pipeline.actors.collect import _probe_schema
from pipeline.actors.envs import env_entry, resolve_env_config
from pipeline.store import RolloutDataset, ShardInfo
from pipeline.store.manifest import config_hash

FORMATS = ("lerobot", "mcap")
IMAGE_FIELDS = [f"observation.images.{k}_{i}" for k in ("rgb", "goal") for i in range(4)]


def new_dataset(root: Path, env: str, env_config: dict) -> RolloutDataset:
    entry = env_entry(env)
    return RolloutDataset.open_for_append(root, entry.gym_id, env_config, _probe_schema(entry, env_config))


def timed_play(root: Path, env: str, env_config: dict, formats: tuple[str, ...], args) -> tuple[int, float]:
    """Play ``args.episodes`` episodes (seed 0) into a fresh dataset; (frames, seconds of playing)."""
    new_dataset(root, env, env_config)
    task = ActorTask(
        actor=0,
        env=env,
        env_config=env_config,
        env_config_hash=config_hash(env_config),
        policy=args.policy,
        root=str(root),
        formats=formats,
        seed=0,
        first_index=0,
        episodes=args.episodes,
        num_envs=1,
        episodes_per_shard=args.episodes,
    )
    seconds: list[float] = []
    frames = play(task, on_played=seconds.append)
    return frames, seconds[0]


def bench_collect(work: Path, env: str, env_config: dict, args) -> dict[str, list[float]]:
    rates: dict[str, list[float]] = {"off": [], **{f: [] for f in FORMATS}}
    timed_play(work / "warmup", env, env_config, (), argparse.Namespace(**{**vars(args), "episodes": 1}))
    for r in range(args.rounds):
        for name in ("off", *FORMATS):
            formats = () if name == "off" else (name,)
            frames, seconds = timed_play(work / f"collect-{name}-{r}", env, env_config, formats, args)
            rates[name].append(frames / seconds)
            print(f"  round {r} {name:>8}: {frames} frames, {frames / seconds:6.1f} steps/s", flush=True)
    return rates


def bench_read(root: Path, fmt: str, passes: int) -> tuple[float, float]:
    """Frames/s through the batch iterator, observation + goal panoramas, one core: (checksums verified
    before each shard is decoded, the default; not verified), passes interleaved so load hits both alike."""
    ds = RolloutDataset.open(root)
    frames, seconds = {True: 0, False: 0}, {True: 0.0, False: 0.0}
    for i in range(2 * passes):
        verify = i % 2 == 0
        start = time.perf_counter()
        for batch in ds.batches(4, fields=IMAGE_FIELDS, format=fmt, verify=verify):
            frames[verify] += batch.frames
        seconds[verify] += time.perf_counter() - start
    return frames[True] / seconds[True], frames[False] / seconds[False]


def bench_write(source: Path, work: Path, fmt: str, env: str, env_config: dict) -> tuple[float, float, float]:
    """(MB/s, bytes/frame, frames/s) of one shard writer writing the source episodes again."""
    src = RolloutDataset.open(source)
    episodes = list(src.episodes())
    ds = new_dataset(work / f"write-{fmt}", env, env_config)
    info = ShardInfo("bench", ds.manifest.env_id, "", "train", "oracle", 0, 0, 0)
    start = time.perf_counter()
    shard = ds.new_shard(fmt, info)
    for ep in episodes:
        shard.add_episode(ep)
    record = shard.commit()
    seconds = time.perf_counter() - start
    return record.bytes / seconds / 1e6, record.bytes / record.frames, record.frames / seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="imagenav")
    parser.add_argument("--policy", default="oracle")
    parser.add_argument("--episodes", type=int, default=4, help="episodes per collect run")
    parser.add_argument("--rounds", type=int, default=2, help="interleaved rounds of off / lerobot / mcap")
    parser.add_argument("--resolution", type=int, default=64)
    parser.add_argument("--read-passes", type=int, default=5)
    args = parser.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    import lerobot.datasets.lerobot_dataset  # noqa: F401  (import once, outside every timed region)

    env_config = resolve_env_config(env_entry(args.env), {"resolution": args.resolution}, "train")
    with tempfile.TemporaryDirectory(prefix="bench-store-") as tmp:
        work = Path(tmp)
        print(f"collect: {args.env} {args.resolution}px, policy {args.policy}, {args.episodes} episodes per run")
        rates = bench_collect(work, args.env, env_config, args)
        source = work / "collect-lerobot-0"
        mcap_source = work / "collect-mcap-0"
        writes = {
            fmt: bench_write(source if fmt == "lerobot" else mcap_source, work, fmt, args.env, env_config)
            for fmt in FORMATS
        }
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # reading: one core
        cv2.setNumThreads(1)
        reads = {fmt: bench_read(work / f"write-{fmt}", fmt, args.read_passes) for fmt in FORMATS}
    off = statistics.median(rates["off"])
    print()
    cpu = platform.processor() or platform.machine()
    print(f"machine: {cpu}, {os.cpu_count()} CPUs, python {platform.python_version()}")
    columns = [("steps/s", 9), ("vs off", 8), ("read fr/s", 11), ("unverified", 12), ("write MB/s", 12)]
    print(
        f"{'format':<9}"
        + "".join(f"{name:>{width}}" for name, width in columns)
        + f"{'bytes/frame':>13}"
        + f"{'writer fr/s':>13}"
    )
    print(f"{'off':<9}{off:>9.1f}{1.0:>8.2f}{'':>11}{'':>12}{'':>12}{'':>13}{'':>13}")
    for fmt in FORMATS:
        on = statistics.median(rates[fmt])
        mbs, bpf, wfps = writes[fmt]
        verified, unverified = reads[fmt]
        print(
            f"{fmt:<9}{on:>9.1f}{on / off:>8.2f}{verified:>11.0f}{unverified:>12.0f}{mbs:>12.2f}{bpf:>13.0f}"
            f"{wfps:>13.0f}"
        )


if __name__ == "__main__":
    np.set_printoptions(precision=3)
    main()
