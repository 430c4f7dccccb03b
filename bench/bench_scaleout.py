"""Scale-out benchmark: K Ray actors against K local actor processes, and the learner on 1 and 2 ranks.

1. Collection frames/s: one collection (IceMaze without images by default, the adaptive oracle, K actors, MCAP
   shards) run three ways: K local actor processes (``collect``'s default); K Ray actors on a local Ray cluster
   started once before any timing (the cluster a user already runs), new for the collection ("cold"); and the
   same with the idle actors of the previous collection reused ("warm", what the training loop gets from its
   second iteration on). The figure is ``collect``'s own: frames over the seconds from the first actor start to
   the last commit, so actor start-up counts on both sides. Cases run interleaved, round-robin with the order
   reversed on odd rounds, and each is the median over ``--rounds``; overhead = 1 - Ray / local.
2. Learner frames/s: read the iteration's episodes and run one PPO update (small_cnn, 4 epochs, 2 minibatches)
   on a fixed synthetic ImageNav episode set, on 1 process (the plain Learner) with 1 and 2 torch threads and on
   2 torchrun ranks (gloo, 127.0.0.1) of 1 thread each. Frames counts stored frames per update; each case is
   a fresh process, an untimed warm-up update, then the median of ``--rounds``.

    .venv/bin/python bench/bench_scaleout.py        # ~2-3 minutes on 2 CPU cores under load
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")  # the benchmark's Ray cluster: loopback only
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # as the CLI sets it (docs/BENCHMARKS.md, Learner)

from pipeline.actors.collect import CollectConfig, collect  # noqa: E402
from pipeline.actors.ray_actors import ray_cluster, release_idle_actors  # noqa: E402

LEARNER_CASES = (("1 process, 1 thread", 1, 1), ("1 process, 2 threads", 1, 2), ("2 ranks x 1 thread", 2, 1))


def collect_once(args, out: Path, ray: str | None) -> float:
    """Frames/s of one collection into a new dataset ``out``."""
    env_config = {"max_steps": args.max_steps}
    if args.env == "icemaze":
        env_config["render_images"] = False
    cfg = CollectConfig(
        env=args.env,
        policy="oracle",
        episodes=args.episodes,
        actors=args.actors,
        formats=("mcap",),
        out=str(out),
        episodes_per_shard=args.episodes_per_shard,
        env_config=env_config,
        ray=ray,
    )
    return collect(cfg, show_progress=False).frames_per_s


def collection_table(args, scratch: Path) -> dict[str, float]:
    """Median frames/s per case: local processes, Ray cold, Ray warm (interleaved rounds)."""
    results: dict[str, list[float]] = {"local processes": [], "Ray actors, cold": [], "Ray actors, warm": []}
    with ray_cluster("local", num_cpus=args.actors):
        for k in range(args.rounds):
            order = ["local processes", "Ray actors, cold", "Ray actors, warm"]
            for case in order if k % 2 == 0 else ["Ray actors, cold", "Ray actors, warm", "local processes"]:
                if case == "Ray actors, cold":
                    release_idle_actors()
                out = scratch / f"collect-{k}-{case.split()[0].lower()}-{case.split()[-1]}"
                results[case].append(collect_once(args, out, None if case == "local processes" else "local"))
                print(f"  round {k}: {case}: {results[case][-1]:.1f} frames/s", file=sys.stderr)
    return {case: statistics.median(values) for case, values in results.items()}


def make_episodes(args, root: Path) -> None:
    """The learner cases' fixed episode set: synthetic ImageNav, oracle, one MCAP shard per actor."""
    collect(
        CollectConfig(
            env="synthetic",
            policy="oracle",
            episodes=args.learner_episodes,
            actors=2,
            formats=("mcap",),
            out=str(root),
            split="train",
            episodes_per_shard=args.learner_episodes,
            env_config={"resolution": args.resolution, "max_steps": args.learner_max_steps},
        ),
        show_progress=False,
    )


def learner_worker(root: Path, rounds: int) -> None:
    """One learner case in this process (a torchrun rank when WORLD_SIZE > 1); rank 0 prints its JSON."""
    from pipeline.algos.trainer import Learner
    from pipeline.store import RolloutDataset
    from pipeline.training.loop import TrainConfig, build_agent
    from pipeline.training.ranks import torchrun_ranks, torchrun_world_size

    ds = RolloutDataset.open(root)
    env_config = ds.manifest.env_config
    cfg = TrainConfig(seed=0)
    agent = build_agent(cfg, int(env_config["resolution"]))
    if torchrun_world_size() == 1:

        def read_all() -> list:
            return sorted(ds.episodes(policy_version=[0]), key=lambda ep: int(ep.meta["seed_index"]))

        print(json.dumps(_time_updates(Learner(agent, cfg, env_config), read_all, rounds)))
        return
    from pipeline.training.ddp import DistributedLearner
    from pipeline.training.rank_episodes import global_episodes, read_share

    with torchrun_ranks() as ranks:

        def read_mine() -> list:
            return global_episodes(ranks, read_share([ds], [0], ranks.rank, ranks.world))

        timings = _time_updates(DistributedLearner(agent, cfg, env_config, "imagenav", ranks), read_mine, rounds)
        if ranks.main:
            print(json.dumps(timings))


def _time_updates(learner, read, rounds: int) -> dict[str, float]:
    """One untimed warm-up update, then ``rounds`` timed ones of read + update; median frames/s."""
    import torch

    learner.update(read())
    fps = []
    for _ in range(rounds):
        start = time.perf_counter()
        stats = learner.update(read())
        fps.append(stats["frames"] / (time.perf_counter() - start))
    return {"frames_per_s": statistics.median(fps), "frames": stats["frames"], "threads": torch.get_num_threads()}


def learner_table(args, scratch: Path) -> dict[str, float]:
    root = scratch / "learner-episodes"
    make_episodes(args, root)
    out: dict[str, float] = {}
    for label, ranks, threads in LEARNER_CASES:
        env = {**os.environ, "OMP_NUM_THREADS": str(threads), "GLOO_SOCKET_IFNAME": "lo"}
        worker = [str(Path(__file__).resolve()), "--learner-worker", str(root), "--rounds", str(args.rounds)]
        if ranks > 1:
            torchrun = str(Path(sys.executable).with_name("torchrun"))
            cmd = [torchrun, "--standalone", "--nproc-per-node", str(ranks), *worker]
        else:
            cmd = [sys.executable, *worker]
        done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
        if done.returncode != 0:
            raise SystemExit(f"learner case {label!r} failed:\n{done.stdout}\n{done.stderr}")
        result = json.loads(done.stdout.strip().splitlines()[-1])
        out[label] = result["frames_per_s"]
        print(f"  {label}: {out[label]:.0f} frames/s ({result['frames']} frames/update)", file=sys.stderr)
    return out


def report(args, collection: dict[str, float], learner: dict[str, float], load: tuple, seconds: float) -> None:
    local = collection["local processes"]
    print(f"\nScale-out benchmark: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs; load average")
    print(f"{load[0]:.2f} at start, {os.getloadavg()[0]:.2f} at end; {seconds:.0f} s in all.\n")
    print(
        f"Collection: {args.env} oracle, {args.episodes} episodes of <= {args.max_steps} steps, {args.actors} actors,"
    )
    print(f"MCAP shards of {args.episodes_per_shard}; median of {args.rounds} interleaved rounds.\n")
    print("| actors | frames/s | vs local processes |")
    print("|---|---|---|")
    for case, fps in collection.items():
        print(f"| {args.actors} {case} | {fps:.1f} | {fps / local:.3f} (overhead {1 - fps / local:+.1%}) |")
    print(f"\nLearner: read + one PPO update, small_cnn, {args.learner_episodes} synthetic ImageNav episodes at")
    print(f"{args.resolution} px; median of {args.rounds} updates after a warm-up.\n")
    base = learner[LEARNER_CASES[0][0]]
    print("| learner | frames/s | vs 1 process, 1 thread |")
    print("|---|---|---|")
    for label, fps in learner.items():
        print(f"| {label} | {fps:.0f} | {fps / base:.2f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="icemaze", choices=["icemaze", "imagenav", "synthetic"])
    parser.add_argument("--actors", type=int, default=2)
    parser.add_argument("--episodes", type=int, default=24)
    parser.add_argument("--max-steps", type=int, default=25)
    parser.add_argument("--episodes-per-shard", type=int, default=4)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--learner-episodes", type=int, default=8)
    parser.add_argument("--learner-max-steps", type=int, default=30)
    parser.add_argument("--resolution", type=int, default=64, choices=[64, 128])
    parser.add_argument("--learner-worker", metavar="DATASET", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.learner_worker:
        learner_worker(Path(args.learner_worker), args.rounds)
        return
    load, start = os.getloadavg(), time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bench-scaleout-") as scratch:
        print("collection:", file=sys.stderr)
        collection = collection_table(args, Path(scratch))
        print("learner:", file=sys.stderr)
        learner = learner_table(args, Path(scratch))
    report(args, collection, learner, load, time.perf_counter() - start)


if __name__ == "__main__":
    main()
