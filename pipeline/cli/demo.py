"""The README's main job on small defaults, every stage through the same commands a user types:

1. collect ImageNav episodes with the oracle and the random policy (LeRobot v3 + MCAP shards), validate them;
2. train PPO + SSL for a few iterations from stored shards (configs/train/demo.yaml), evaluate on test episodes;
3. probe the trained encoder and a randomly initialised one on rendered room types (a small probe set);
4. write the report (learning curves, Table 1, Table 2, sample episode maps, IceMaze paths).

About 1.5 minutes on an idle 2-core CPU (8 under heavy load). Everything lands under --out (default
outputs/demo); the datasets it collects go to datasets/demo-oracle and datasets/demo-random.
"""

from __future__ import annotations

import argparse
import shutil
import time
from pathlib import Path

NAME = "demo"
HELP = "run the whole pipeline on small defaults: collect -> train -> eval -> probe -> report (make demo)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="outputs/demo", help="output folder (default outputs/demo)")
    parser.add_argument("--fresh", action="store_true", help="delete an earlier demo's outputs and datasets first")
    parser.add_argument("overrides", nargs="*", help=argparse.SUPPRESS)  # refused in run: no config


def _stage(title: str) -> float:
    print(f"\n=== {title} ===", flush=True)
    return time.perf_counter()


def run(args: argparse.Namespace) -> int:
    from pipeline.cli import main as navpipe
    from pipeline.cli import refuse_overrides
    from pipeline.errors import NavpipeError

    refuse_overrides(NAME, args.overrides)
    out = Path(args.out)
    datasets = {"oracle": Path("datasets/demo-oracle"), "random": Path("datasets/demo-random")}
    run_dir = out / "run"
    if args.fresh:
        for path in (out, *datasets.values()):
            shutil.rmtree(path, ignore_errors=True)
    if (run_dir / "checkpoints" / "latest").exists():
        raise NavpipeError(f"{out} holds an earlier demo; pass --fresh to redo it or --out to keep both")
    started = time.perf_counter()

    def step(*argv: str) -> None:
        print("$ navpipe " + " ".join(argv), flush=True)
        code = navpipe(list(argv))
        if code:
            raise NavpipeError(f"`navpipe {' '.join(argv)}` failed (exit {code}); see its message above")

    _stage("1/5 collect: oracle and random policies into LeRobot v3 + MCAP shards")
    for policy, path in datasets.items():
        if not path.exists():
            step("collect", "--env", "imagenav", "--policy", policy, "--episodes", "8", "--actors", "2",
                 "--format", "lerobot,mcap", "--out", str(path), "--split", "train", "resolution=64")  # fmt: skip
        step("validate", str(path))
    _stage("2/5 train: PPO + SSL from stored shards (configs/train/demo.yaml)")
    step("train", "--config", "configs/train/demo.yaml", "--run", str(run_dir))
    _stage("3/5 eval: held-out test episodes")
    step("eval", "--checkpoint", str(run_dir), "--episodes", "20", "--out", str(run_dir / "eval" / "final"))
    _stage("4/5 probe: frozen encoders, linear room-type classifiers")
    step("probe", "--config", "configs/probe/smoke.yaml", "--checkpoint", f"demo={run_dir}", "--random-init",
         "--out", str(out / "probe"), "--baseline", "randomly initialised")  # fmt: skip
    _stage("5/5 report")
    step("report", str(run_dir), "--probes", str(out / "probe"), "--icemaze", "--out", str(out / "report"))
    minutes = (time.perf_counter() - started) / 60
    print(f"\nDone in {minutes:.1f} min. Results:")
    print(f"  report:      {out / 'report' / 'report.md'}")
    print(f"  eval table:  {run_dir / 'eval' / 'final' / 'table.md'}")
    print(f"  probe table: {out / 'probe' / 'table.md'}")
    print(f"  datasets:    {', '.join(str(p) for p in datasets.values())}, {run_dir / 'dataset'}")
    return 0
