"""``navpipe train`` end to end on the CPU-scale ImageNav config, against the bound its measured parts set.

Run: MUJOCO_GL=egl .venv/bin/python bench/bench_train.py [--iterations 4] [--variants today native ...]
     [--config configs/train/cpu_row4_baseline.yaml] [--overrides model.stop_logit_bias=-4] [--json out.json]

Each variant is one fresh training run (``eval_episodes=0``: no evaluation inside the clock) in a temporary
folder, as a subprocess of its own, one after another. From its ``logs.jsonl``, iteration 0 (imports, GL
context, first scene compiles) left out:

- *end to end*: stored frames / (collect s + learn s), the loop's own rate;
- *wall*: all frames / the whole command's wall clock, start-up and iteration 0 included;
- *collect* and *learn*: each phase's frames/s as the run logged it (with ``overlap``, collect s is only the
  time the loop waited for its block: the rest was played during the previous update).

The bound: with the two cores shared perfectly (collection overlapped with learning, no idle core), a frame
costs its env step on one core plus its learner share; ``bound = 2 / (1 / env_1core + 1 / learn_1thread)``,
where ``env_1core`` is the native vector env's panoramic steps/s in one process (``bench_warp``'s env case, on
the variant's settings, measured in this same invocation) and ``learn_1thread`` the learner's frames/s on one
thread, read from a run with ``threads=1`` (of the same ``precision``: the ``-bf16`` variants have their own).
The synchronous loop (collect, then learn) cannot reach it: its own
bound is ``1 / (1 / collect + 1 / learn)``, which it meets by construction.

Every variant runs with ``OMP_WAIT_POLICY=PASSIVE`` (navpipe's default) but the ``-2active`` ones, whose
learner takes both cores' threads with ``ACTIVE`` beside the spawned actor, its augmentation on both
(``augment_threads=all``); their bound is the same one.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
ROOT = Path(__file__).resolve().parents[1]

# The -2active variants' learner: 2 spinning threads, its augmentation on both (pipeline/threads.py).
OVERLAP_LOW_2ACTIVE = [
    "actors=1",
    "envs_per_actor=8",
    "env_config.geom_detail=low",
    "overlap=true",
    "threads=2",
    "augment_threads=all",
]
# name -> (overrides of the config, what bench_warp's env case measures for the bound: renderer, worlds)
VARIANTS: dict[str, tuple[list[str], tuple[str, int]]] = {
    # the config as it is: 2 spawned actors of 2 worlds each (40-51 frames/s end to end without the native env
    # and low detail)
    "today": ([], ("gl", 2)),
    # one actor in the learner's process, 8 worlds of the native vector env, one batched policy forward
    "native": (["actors=1", "envs_per_actor=8"], ("gl", 8)),
    # the same with GL's low geom detail
    "native-low": (["actors=1", "envs_per_actor=8", "env_config.geom_detail=low"], ("gl-low", 8)),
    # two spawned actors of 8 worlds each, low geom detail
    "2actors-low": (["actors=2", "envs_per_actor=8", "env_config.geom_detail=low"], ("gl-low", 8)),
    # collection overlapped with learning: a spawned actor plays block k+1 with checkpoint k while the learner
    # (one thread: the other core is the actor's) updates on block k
    "overlap-low": (
        ["actors=1", "envs_per_actor=8", "env_config.geom_detail=low", "overlap=true", "threads=1"],
        ("gl-low", 8),
    ),
    # the learner on one thread (for the bound's learn_1thread)
    "native-low-1thread": (["actors=1", "envs_per_actor=8", "env_config.geom_detail=low", "threads=1"], ("gl-low", 8)),
    # overlap with the learner's encoder convolutions in bfloat16 (precision=bf16), and its 1-thread learner
    "overlap-low-bf16": (
        ["actors=1", "envs_per_actor=8", "env_config.geom_detail=low", "overlap=true", "threads=1", "precision=bf16"],
        ("gl-low", 8),
    ),
    "native-low-1thread-bf16": (
        ["actors=1", "envs_per_actor=8", "env_config.geom_detail=low", "threads=1", "precision=bf16"],
        ("gl-low", 8),
    ),
    # overlap with the learner on 2 threads that spin (OMP_WAIT_POLICY=ACTIVE) beside the actor, its augmentation
    # on both (augment_threads=all): the learner alone updates fastest that way, at the price of a core its idle
    # thread keeps busy
    "overlap-low-2active": (OVERLAP_LOW_2ACTIVE, ("gl-low", 8)),
    "overlap-low-2active-bf16": ([*OVERLAP_LOW_2ACTIVE, "precision=bf16"], ("gl-low", 8)),
}
BF16 = "-bf16"  # variants whose learner runs precision=bf16: their bound takes the bf16 1-thread learner
ACTIVE = "-2active"  # variants whose processes run with OMP_WAIT_POLICY=ACTIVE (every other one: PASSIVE)


def wait_policy(name: str) -> str:
    """The OMP_WAIT_POLICY a variant's training command starts with."""
    return "ACTIVE" if ACTIVE in name else "PASSIVE"


def run_variant(
    config: str, overrides: list[str], iterations: int, episodes: int, out: Path, policy: str = "PASSIVE"
) -> dict:
    """One training run as a subprocess (OpenMP's wait policy ``policy``); its per-iteration records and the
    command's wall clock."""
    argv = [sys.executable, "-m", "pipeline.cli", "train", "--config", config, "--run", str(out)]
    argv += [f"iterations={iterations}", f"episodes_per_iteration={episodes}", "eval_episodes=0", *overrides]
    env = {**os.environ, "OMP_WAIT_POLICY": policy}
    start = time.perf_counter()
    subprocess.run(argv, cwd=ROOT, env=env, check=True, capture_output=True, text=True)
    wall = time.perf_counter() - start
    records = [json.loads(line) for line in (out / "logs.jsonl").read_text().splitlines()]
    return {"records": records, "wall": wall}


def summarize(result: dict) -> dict:
    """Rates over iterations 1.. (iteration 0 warms up), and over the whole command."""
    steady = result["records"][1:] or result["records"]
    frames = sum(r["frames"] for r in steady)
    collect = sum(r["collect_s"] for r in steady)
    learn = sum(r["learn_s"] for r in steady)
    return {
        "frames_per_iteration": frames / len(steady),
        "end_to_end": frames / (collect + learn),
        "wall": sum(r["frames"] for r in result["records"]) / result["wall"],
        "collect": frames / collect,
        "learn": frames / learn,
        "collect_share": collect / (collect + learn),
    }


def env_rate(renderer: str, worlds: int, seconds: float) -> float:
    """The native vector env's panoramic steps/s in this process (bench_warp's env case, CPU-scale rooms)."""
    sys.path.insert(0, str(ROOT / "bench"))
    from bench_warp import measure

    return measure("env", renderer, worlds, 1, seconds, "cpu", 64, (2, 3))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="configs/train/cpu_row4_baseline.yaml")
    parser.add_argument("--iterations", type=int, default=4)
    parser.add_argument("--episodes", type=int, default=32, help="episodes_per_iteration")
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--env-seconds", type=float, default=3.0)
    parser.add_argument("--overrides", nargs="*", default=[], help="more key=value for every variant")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    print(
        f"# navpipe train end to end, {time.strftime('%Y-%m-%d %H:%M')}, {platform.node()}, {os.cpu_count()} CPUs, "
        f"{args.config} {' '.join(args.overrides)}, {args.iterations} iterations x {args.episodes} episodes, "
        "iteration 0 left out"
    )
    print("| variant | frames/iteration | collect frames/s | learn frames/s | collect share | end to end | wall |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.variants:
            overrides, _ = VARIANTS[name]
            result = run_variant(
                args.config,
                [*args.overrides, *overrides],
                args.iterations,
                args.episodes,
                Path(tmp) / name,
                wait_policy(name),
            )
            s = rows[name] = summarize(result)
            print(
                f"| {name} | {s['frames_per_iteration']:.0f} | {s['collect']:.1f} | {s['learn']:.1f} | "
                f"{s['collect_share']:.2f} | {s['end_to_end']:.1f} | {s['wall']:.1f} |",
                flush=True,
            )
    one_thread = {
        precision: rows[name]["learn"]
        for precision, name in (("fp32", "native-low-1thread"), ("bf16", "native-low-1thread" + BF16))
        if name in rows
    }
    if one_thread:
        print("\n| variant | env steps/s, 1 core | learner frames/s, 1 thread | overlap bound | end to end / bound |")
        print("|---|---:|---:|---:|---:|")
        for name, s in rows.items():
            if (precision := "bf16" if name.endswith(BF16) else "fp32") not in one_thread:
                continue  # no 1-thread learner of this precision was run
            renderer, worlds = VARIANTS[name][1]
            env = env_rate(renderer, worlds, args.env_seconds)
            learn = one_thread[precision]
            bound = 2 / (1 / env + 1 / learn)
            s.update(env_1core=env, bound=bound)
            print(f"| {name} | {env:.1f} | {learn:.1f} | {bound:.1f} | {s['end_to_end'] / bound:.2f} |")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
