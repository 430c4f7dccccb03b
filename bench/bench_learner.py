"""Learner benchmark: frames/s of ``Learner.update``, reading from shards vs memory, episodic vs per-frame augmentation.

One fixed set of stored episodes (synthetic ImageNav, oracle policy, 4x64x64 panoramas, written once with
``collect`` into a temporary dataset in both store formats) feeds every case. A case is one whole
``Learner.update``: rewards recomputed, weak augmentation replayed, the value pass, all PPO epochs of
minibatches, SSL when on. Frames/s counts frames of stored experience per update, not frames x epochs.

1. Frames/s for PPO and PPO+SSL with the CPU default encoder ``small_cnn`` (all episodes; in float32, and with
   ``precision=bf16``, the encoder's convolutions in bfloat16) and the paper's ``resnet18_half`` (the first
   ``--resnet-episodes`` episodes: it is ~17x slower on these CPUs).
2. Shards vs memory: (a) ``RolloutDataset.open``, read the episodes of one format, ``update``; (b) ``update`` on
   the same episodes already in memory. Ratio = (b) time / (a) time, i.e. shard-fed frames/s over memory-fed
   frames/s; target >= 0.95, per format. The three share one learner and run back to back ``--trio-passes``
   times a round, since the read is a few percent of an update and single updates vary by ~20% under load; the
   last column, memory update / (memory update + median read), is the same ratio with the update's noise
   taken out. The shards were just written, so they sit in the page cache: this measures decoding, not disk.
3. Episodic vs per-frame ("inconsistent") weak augmentation: the whole small_cnn PPO update in either mode.
4. Torch threads and OpenMP's wait policy: the same small update in fresh processes with 2 threads and OpenMP's
   default waiting, 2 threads with ``OMP_WAIT_POLICY=passive``, and 1 thread.
5. The network's ceiling: small_cnn PPO and PPO+SSL with both augmentations replaced by the identity (the
   images only turned to floats; the draws still made), i.e. what the update would reach if augmenting were
   free. The difference to table 1's rows is what the augmentations cost.

Why passive by default: on a 2-core machine shared with other jobs, 2 threads whose OpenMP default waiting
spins at barriers while the other core runs someone else's job made a small update 17x slower than passive
waiting and 21x slower than one thread (table 4; docs/BENCHMARKS.md, "Learner").
The main tables therefore run with ``OMP_WAIT_POLICY=passive`` (the script re-executes itself with it set;
``--omp-wait-policy inherit`` keeps the environment as it is).

The synthetic env stands in for ImageNav with the same stored fields and no rendering (random ImageNav
episodes last ~4 steps, as STOP is 1 of 4 actions; the oracle's last ~35 here). Every other case has its own
learner, built from the same seed. All cases run interleaved, round-robin (reversed on odd rounds), after an
untimed warm-up update on the two shortest episodes, so load from other jobs hits both sides of each ratio
alike; figures are medians over ``--rounds`` rounds, wall clock and, beside it, the process's CPU time.

    .venv/bin/python bench/bench_learner.py            # ~5-6 minutes on 2 CPU cores under load
    .venv/bin/python bench/bench_learner.py --device cuda   # the same cases with the learner on the GPU

``--device`` is the learner's ``device`` field (cpu, cuda, cuda:N, auto); episodes are read and collated on the
CPU either way, as in training. On CUDA every update ends in ``.item()`` calls, so its wall time includes the GPU's
work; CPU s then counts only the host side.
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
from dataclasses import dataclass, field
from pathlib import Path

import torch

from pipeline.actors.collect import CollectConfig, collect
from pipeline.actors.envs import env_entry, resolve_env_config
from pipeline.algos.augment import StrongAugment, to_float_image
from pipeline.algos.configs import AugmentConfig, ModelConfig, SSLTrainConfig
from pipeline.algos.trainer import Learner, resolve_device
from pipeline.store import Episode, RolloutDataset
from pipeline.store.manifest import is_dataset
from pipeline.training.loop import TrainConfig, build_agent

FORMATS = ("lerobot", "mcap")
THREAD_VARIANTS = (  # (label, torch threads, OMP_WAIT_POLICY or None for OpenMP's default)
    ("2 threads, OpenMP default wait policy", 2, None),
    ("2 threads, OMP_WAIT_POLICY=passive", 2, "PASSIVE"),
    ("1 thread", 1, None),
)


@dataclass
class Case:
    label: str
    encoder: str
    ssl: bool
    mode: str  # weak augmentation mode
    source: str  # "memory" or a store format
    episodes: list[Episode]  # what the update gets (shard cases read the same episodes from the shards)
    precision: str = "fp32"  # the learner's precision: bf16 runs the encoder's convolutions in bfloat16
    augmented: bool = True  # False: table 5, the SSL augmentation the identity too (with mode "none")
    learner: Learner | None = None
    runs: list[tuple[float, float, float]] = field(default_factory=list)  # (read s, wall s, cpu s)
    frames: int = 0


def env_config_of(args) -> dict:
    return resolve_env_config(
        env_entry("synthetic"), {"resolution": args.resolution, "max_steps": args.max_steps}, "train"
    )


def make_dataset(root: Path, args) -> None:
    """Collect the fixed episode set once, both formats (unless ``root`` already holds it)."""
    if is_dataset(root):
        return
    collect(
        CollectConfig(
            env="synthetic",
            policy="oracle",
            episodes=args.episodes,
            actors=2,
            formats=FORMATS,
            out=str(root),
            split="train",
            seed=0,
            episodes_per_shard=args.episodes,
            env_config={"resolution": args.resolution, "max_steps": args.max_steps},
        ),
        show_progress=False,
    )


class Unaugmented(StrongAugment):
    """Table 5's SSL augmentation: the draws are made as usual, the images come back unchanged (as floats)."""

    def apply(self, images: torch.Tensor, params, mask: torch.Tensor | None = None) -> torch.Tensor:
        return to_float_image(images)


def threads_for_wait_policy() -> str:
    """The learner's ``augment_threads`` that suits the OpenMP wait policy this process started with: one
    thread where idle threads sleep (PASSIVE), all where they spin (pipeline/threads.py)."""
    return "one" if os.environ.get("OMP_WAIT_POLICY", "").strip().upper() == "PASSIVE" else "all"


def make_learner(
    encoder: str,
    ssl: bool,
    mode: str,
    env_config: dict,
    image_size: int,
    device: str,
    precision: str = "fp32",
    augmented: bool = True,
    augment_threads: str | None = None,
) -> Learner:
    """A learner for one case; ``augmented=False`` (table 5's, with weak ``mode`` "none") makes its SSL
    augmentation :class:`Unaugmented` as well. ``augment_threads`` None: the one that suits this process's
    OpenMP wait policy (:func:`threads_for_wait_policy`), so each row of the thread table runs its best."""
    cfg = TrainConfig(
        model=ModelConfig(encoder=encoder),
        augment=AugmentConfig(mode=mode),
        ssl=SSLTrainConfig(enabled=ssl),
        seed=0,
        device=device,
        precision=precision,
        augment_threads=augment_threads or threads_for_wait_policy(),
    )
    learner = Learner(build_agent(cfg, image_size), cfg, env_config)
    if ssl and not augmented:
        learner.ssl_augment = Unaugmented(mode="inconsistent", image_size=image_size)
    return learner


def shortest(episodes: list[Episode], n: int) -> list[Episode]:
    return sorted(episodes, key=len)[:n]


def run_case(case: Case, root: Path, warmup: list[Episode] | None = None) -> tuple[float, float, float, int]:
    """(read s, wall s, cpu s, frames) of one update; shard cases open the dataset and read the episodes first."""
    wall, cpu = time.perf_counter(), time.process_time()
    episodes = case.episodes
    if case.source != "memory":
        episodes = list(RolloutDataset.open(root).episodes(format=case.source))
    episodes = warmup or episodes
    read = time.perf_counter() - wall
    stats = case.learner.update(episodes)
    return read, time.perf_counter() - wall, time.process_time() - cpu, int(stats["frames"])


def interleaved(order: list[Case], root: Path, warmup: list[Episode], rounds: int, log) -> None:
    """Warm every case up, then ``rounds`` rounds of ``order`` (a case may appear more than once)."""
    for case in order:
        run_case(case, root, warmup)
    for r in range(rounds):
        for case in order if r % 2 == 0 else order[::-1]:
            read, wall, cpu, case.frames = run_case(case, root)
            case.runs.append((read, wall, cpu))
            rate = case.frames / wall
            log(f"  round {r} {case.label:<34} {wall:7.2f} s wall {cpu:7.2f} s cpu {rate:7.1f} frames/s")


def probe(args) -> None:
    """Child process of table 4: time ``--probe-repeats`` updates of small_cnn PPO, print one JSON line."""
    torch.set_num_threads(args.threads)
    episodes = list(RolloutDataset.open(args.probe).episodes(format="mcap"))
    learner = make_learner("small_cnn", False, "episodic", env_config_of(args), args.resolution, args.device)
    learner.update(shortest(episodes, 2))
    chosen = shortest(episodes, args.probe_episodes)
    walls, cpus = [], []
    for _ in range(args.probe_repeats):
        wall, cpu = time.perf_counter(), time.process_time()
        stats = learner.update(chosen)
        walls.append(time.perf_counter() - wall)
        cpus.append(time.process_time() - cpu)
    print(json.dumps({"wall": walls, "cpu": cpus, "frames": int(stats["frames"])}))


def thread_table(root: Path, args, log) -> list[tuple[str, dict]]:
    rows = []
    for label, threads, policy in THREAD_VARIANTS:
        env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
        if policy is not None:
            env["OMP_WAIT_POLICY"] = policy
        argv = [sys.executable, __file__, "--probe", str(root), "--threads", str(threads)]
        argv += ["--probe-episodes", str(args.probe_episodes), "--probe-repeats", str(args.probe_repeats)]
        argv += ["--resolution", str(args.resolution), "--max-steps", str(args.max_steps), "--device", args.device]
        out = subprocess.run(argv, env=env, check=True, capture_output=True, text=True).stdout
        result = json.loads(out.strip().splitlines()[-1])
        log(f"  {label:<40} wall {result['wall']} cpu {result['cpu']}")
        rows.append((label, result))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=2, help="torch intra-op threads (the machine has 2 cores)")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved timed rounds; medians are reported")
    parser.add_argument("--episodes", type=int, default=8, help="stored episodes in the fixed set")
    parser.add_argument("--max-steps", type=int, default=64, help="episode length cap (synthetic env)")
    parser.add_argument("--resolution", type=int, default=64)
    parser.add_argument("--device", default="cpu", help="the learner's device: cpu, cuda, cuda:N or auto")
    parser.add_argument("--resnet-episodes", type=int, default=2, help="episodes of the set used for resnet18_half")
    parser.add_argument("--trio-passes", type=int, default=2, help="table 2: memory/shard passes per round")
    parser.add_argument("--omp-wait-policy", default="passive", choices=("passive", "active", "inherit"))
    parser.add_argument("--probe-episodes", type=int, default=3, help="table 4: the shortest episodes of the set")
    parser.add_argument("--probe-repeats", type=int, default=3, help="table 4: timed updates per process")
    parser.add_argument("--no-thread-table", action="store_true", help="skip table 4")
    parser.add_argument("--dataset", type=Path, default=None, help="keep the dataset here (reused if present)")
    parser.add_argument("--probe", type=Path, default=None, help=argparse.SUPPRESS)  # table 4's child processes
    parser.add_argument("--quiet", action="store_true", help="no per-round lines")
    args = parser.parse_args()
    if args.probe is not None:
        probe(args)
        return
    resolve_device(args.device)  # a device this machine lacks fails here, before the dataset is made
    policy = args.omp_wait_policy.upper()
    if args.omp_wait_policy != "inherit" and os.environ.get("OMP_WAIT_POLICY", "").upper() != policy:
        # OpenMP reads its wait policy when the library loads, which ``import torch`` has done: start again.
        os.execve(sys.executable, [sys.executable, *sys.argv], {**os.environ, "OMP_WAIT_POLICY": policy})
    torch.set_num_threads(args.threads)
    import lerobot.datasets.lerobot_dataset  # noqa: F401  (import once, outside every timed region)

    log = (lambda _: None) if args.quiet else (lambda line: print(line, flush=True))
    load_start = os.getloadavg()[0]
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bench-learner-") as tmp:
        root = args.dataset or Path(tmp) / "dataset"
        make_dataset(root, args)
        env_config = env_config_of(args)
        memory = list(RolloutDataset.open(root).episodes(format="mcap"))
        lengths = [len(ep) for ep in memory]
        made = time.perf_counter() - start
        log(f"dataset: {len(memory)} episodes, {sum(lengths)} frames {lengths}, ready in {made:.0f} s")
        few = memory[: args.resnet_episodes]
        cases = [
            Case("small_cnn PPO, memory", "small_cnn", False, "episodic", "memory", memory),
            *(Case(f"small_cnn PPO, {f} shards", "small_cnn", False, "episodic", f, memory) for f in FORMATS),
            # Table 1's own PPO learner, run like every other case; the trio's memory row is a second, independent
            # measurement of the same update (132.7 against 153.4 frames/s in one run on this VM).
            Case("small_cnn PPO", "small_cnn", False, "episodic", "memory", memory),
            Case("small_cnn PPO, inconsistent aug", "small_cnn", False, "inconsistent", "memory", memory),
            Case("small_cnn PPO+SSL", "small_cnn", True, "episodic", "memory", memory),
            Case("small_cnn PPO, bf16", "small_cnn", False, "episodic", "memory", memory, "bf16"),
            Case("small_cnn PPO+SSL, bf16", "small_cnn", True, "episodic", "memory", memory, "bf16"),
            Case("small_cnn PPO, no augmentation", "small_cnn", False, "none", "memory", memory, augmented=False),
            Case("small_cnn PPO+SSL, no augmentation", "small_cnn", True, "none", "memory", memory, augmented=False),
            Case("resnet18_half PPO", "resnet18_half", False, "episodic", "memory", few),
            Case("resnet18_half PPO+SSL", "resnet18_half", True, "episodic", "memory", few),
        ]
        for case in cases:
            case.learner = make_learner(
                case.encoder,
                case.ssl,
                case.mode,
                env_config,
                args.resolution,
                args.device,
                case.precision,
                case.augmented,
            )
        # Table 2's memory and shard cases share one learner, so only where the episodes come from differs,
        # and run back to back ``--trio-passes`` times a round: the read is a few percent of an update.
        trio = cases[: 1 + len(FORMATS)]
        for case in trio[1:]:
            case.learner = trio[0].learner
        interleaved(trio * args.trio_passes + cases[len(trio) :], root, shortest(memory, 2), args.rounds, log)
        threads = [] if args.no_thread_table else thread_table(root, args, log)
    total_s = time.perf_counter() - start
    report(cases, threads, args, load_start, total_s)


def device_name(spec: str) -> str:
    """The learner's resolved device for the tables, with the GPU's name on CUDA (the numbers depend on it)."""
    device = resolve_device(spec)
    return f"{device} ({torch.cuda.get_device_name(device)})" if device.type == "cuda" else str(device)


def report(cases: list[Case], threads: list, args, load_start: float, total_s: float) -> None:
    by = {case.label: case for case in cases}

    def wall(label: str) -> float:
        return statistics.median(w for _, w, _ in by[label].runs)

    def cpu(label: str) -> float:
        return statistics.median(c for _, _, c in by[label].runs)

    machine = platform.processor() or platform.machine()
    device = device_name(args.device)
    print()
    print(
        f"# bench_learner: learner on {device}, torch {torch.__version__}, {args.threads} threads, OMP_WAIT_POLICY="
        f"{os.environ.get('OMP_WAIT_POLICY', 'unset')}, {machine}, {os.cpu_count()} CPUs, load average "
        f"{load_start:.1f} at start, {os.getloadavg()[0]:.1f} at end; medians of {args.rounds} interleaved rounds; "
        f"{total_s:.0f} s in all"
    )
    print()
    px = f"4x{args.resolution}x{args.resolution}"
    print(
        f"| encoder ({px} panoramas) | loss | episodes | frames | update s (wall) | frames/s | CPU s | frames/CPU s "
        "| device |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|---|")
    for label, loss in (
        ("small_cnn PPO", "PPO"),
        ("small_cnn PPO+SSL", "PPO+SSL"),
        ("small_cnn PPO, bf16", "PPO, precision=bf16"),
        ("small_cnn PPO+SSL, bf16", "PPO+SSL, precision=bf16"),
        ("resnet18_half PPO", "PPO"),
        ("resnet18_half PPO+SSL", "PPO+SSL"),
    ):
        c, w, u = by[label], wall(label), cpu(label)
        row = f"| {c.encoder} | {loss} | {len(c.episodes)} | {c.frames} | {w:.2f} | {c.frames / w:.1f} | {u:.2f} |"
        print(f"{row} {c.frames / u:.1f} | {device} |")

    mem = "small_cnn PPO, memory"
    base, base_cpu, n = wall(mem), cpu(mem), by[mem].frames
    print()
    print(
        "| small_cnn PPO fed from | read s | read + update s | frames/s | ratio to memory (target >= 0.95) "
        "| per pass | memory / (memory + read) |"
    )
    print("|---|---:|---:|---:|---:|---|---:|")
    print(f"| memory | - | {base:.2f} | {n / base:.1f} | 1.000 | | |")
    for fmt in FORMATS:
        label = f"small_cnn PPO, {fmt} shards"
        read, w = statistics.median(r for r, _, _ in by[label].runs), wall(label)
        pairs = zip(by[mem].runs, by[label].runs, strict=True)
        per_pass = ", ".join(f"{m[1] / s[1]:.2f}" for m, s in pairs)
        print(
            f"| {fmt} shards | {read:.2f} | {w:.2f} | {n / w:.1f} | {base / w:.3f} | {per_pass} | "
            f"{base / (base + read):.3f} |"
        )

    print()
    print("| small_cnn PPO, weak augmentation | update s (wall) | frames/s | wall vs episodic | CPU s | CPU vs epis. |")
    print("|---|---:|---:|---:|---:|---:|")
    inc, inc_cpu = wall("small_cnn PPO, inconsistent aug"), cpu("small_cnn PPO, inconsistent aug")
    base, base_cpu = wall("small_cnn PPO"), cpu("small_cnn PPO")
    print(f"| episodic (one draw per episode) | {base:.2f} | {n / base:.1f} | 1.00 | {base_cpu:.2f} | 1.00 |")
    print(
        f"| inconsistent (a draw per frame) | {inc:.2f} | {n / inc:.1f} | {inc / base:.2f} | {inc_cpu:.2f} | "
        f"{inc_cpu / base_cpu:.2f} |"
    )

    print()
    print(
        "| small_cnn | with the augmentations: frames/s | without (ceiling): frames/s | augmentations' share "
        "of the update |"
    )
    print("|---|---:|---:|---:|")
    for loss, label in (("PPO", "small_cnn PPO"), ("PPO+SSL", "small_cnn PPO+SSL")):
        free = f"small_cnn {loss}, no augmentation"
        print(f"| {loss} | {n / wall(label):.1f} | {n / wall(free):.1f} | {1 - wall(free) / wall(label):.2f} |")

    if threads:
        print()
        frames = threads[0][1]["frames"]
        print(f"| small_cnn PPO in a fresh process ({frames} frames) | update s (wall) | frames/s | CPU s |")
        print("|---|---:|---:|---:|")
        for label, result in threads:
            w, u = statistics.median(result["wall"]), statistics.median(result["cpu"])
            print(f"| {label} | {w:.2f} | {result['frames'] / w:.1f} | {u:.2f} |")


if __name__ == "__main__":
    main()
