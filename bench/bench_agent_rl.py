"""The agent's PPO fine-tuning loop over the frozen relative-pose network, end to end: frames per second of a real
``navpipe relpose-agent`` PPO run (collect with the sampling checkpoint, then the update), against its bound.

Acting and learning run one after the other, so the loop's bound is ``1 / (1/act + 1/learn)`` at the rates each part
reached in the same iteration; end to end is the iteration's whole wall time, and ``fraction of bound`` says how
much the loop loses to everything else (the held-out label metrics, the checkpoint write). Each PPO iteration's line
in ``logs.jsonl`` records its ``collect_fps``, ``learn_fps`` and ``fps``; this bench runs a short PPO run from an
imitation checkpoint and tabulates them, or, with ``--run``, tabulates an existing run's.

  MUJOCO_GL=egl .venv/bin/python bench/bench_agent_rl.py --init runs/agent_full/checkpoints/ckpt_000003
  MUJOCO_GL=egl .venv/bin/python bench/bench_agent_rl.py --run runs/agent_full_ppo_sparse
  MUJOCO_GL=egl .venv/bin/python bench/bench_agent_rl.py --init models/imagenav --paths reference fast

``--paths`` runs the same short run once per acting path, one after the other in this process, so their ratio is
measured on one machine in one run: ``reference`` renders at full tessellation with llvmpipe's worker threads (one
per core, Mesa's default), as actors did before; ``fast`` renders at ``geom_detail: low`` in the calling thread
(``LP_NUM_THREADS=0``, navpipe's default now).

"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
from pathlib import Path

# What each acting path sets: the env's tessellation and llvmpipe's render threads (the actors inherit it).
PATHS = {"reference": ("full", str(os.cpu_count() or 1)), "fast": ("low", "0")}


def run_short(
    init: str, iterations: int, episodes: int, actors: int, envs_per_actor: int = 1, path: str = "fast"
) -> Path:
    """A PPO run of ``iterations`` from ``init`` on the full task, in a temporary folder, on acting ``path``."""
    from pipeline.training.relpose_agent import AgentConfig, train_agent

    detail, threads = PATHS[path]
    os.environ["LP_NUM_THREADS"] = threads

    root = Path(tempfile.mkdtemp(prefix="bench_agent_rl-")) / "run"
    cfg = AgentConfig(
        init_from=init, datasets=(), validation_dataset="", dagger_iterations=0, ppo_iterations=iterations,
        ppo_episodes=episodes, critic_warmup=0, sample_actions=True, actors=actors, envs_per_actor=envs_per_actor,
        steps_cache=None,
        env_config={"resolution": 64, "difficulty": "any", "max_steps": 500, "scene_split": "v2",
                    "geom_detail": detail},
    )  # fmt: skip
    train_agent(cfg, root, show_progress=False)
    return root


def table(run: Path) -> str:
    """One row per PPO iteration whose block this process played, and their medians. End to end is the
    iteration's whole wall time (``wall_s`` from the previous checkpoint to this one: collection, update, the
    held-out label metrics and the checkpoint write); the bound is acting and learning alone, back to back."""
    lines = [json.loads(x) for x in (run / "logs.jsonl").read_text().splitlines()]
    out = ["| checkpoint | frames | act fps | learn fps | bound | end-to-end fps | fraction of bound |",
           "|---:|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
    rows = []
    for before, x in zip(lines, lines[1:], strict=False):
        played = "collect_fps" in x and x["ppo/frames"] / x["collect_fps"] >= 1.0  # under a second: not played here
        if not played or x["version"] != before["version"] + 1:
            continue
        bound = 1 / (1 / x["collect_fps"] + 1 / x["learn_fps"])
        end_to_end = x["ppo/frames"] / (x["wall_s"] - before["wall_s"])
        rows.append((x["collect_fps"], x["learn_fps"], bound, end_to_end, end_to_end / bound))
        out.append(f"| {x['version']} | {x['ppo/frames']} | {rows[-1][0]:.0f} | {rows[-1][1]:.0f} | {bound:.0f} | "
                   f"{end_to_end:.0f} | {rows[-1][4]:.2f} |")  # fmt: skip
    if rows:
        med = [statistics.median(r[k] for r in rows) for k in range(5)]
        out.append(f"| median | | {med[0]:.0f} | {med[1]:.0f} | {med[2]:.0f} | {med[3]:.0f} | {med[4]:.2f} |")
    return "\n".join(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", help="tabulate this PPO run's logs instead of running one")
    parser.add_argument("--init", default="runs/agent_full/checkpoints/ckpt_000003")
    parser.add_argument("--iterations", type=int, default=2)
    parser.add_argument("--episodes", type=int, default=16)
    parser.add_argument("--actors", type=int, default=2)
    parser.add_argument("--envs-per-actor", type=int, default=1, help="sub-envs of each actor's vector env")
    parser.add_argument("--paths", nargs="+", choices=list(PATHS), default=["fast"], help="acting paths, in turn")
    args = parser.parse_args()
    if args.run:
        print(f"PPO fine-tuning over the frozen network, {args.run}\n")
        print(table(Path(args.run)))
        return
    for path in args.paths:
        run = run_short(args.init, args.iterations, args.episodes, args.actors, args.envs_per_actor, path)
        print(
            f"PPO fine-tuning over the frozen network, acting path {path} (geom_detail {PATHS[path][0]}, "
            f"LP_NUM_THREADS={PATHS[path][1]}), {run}\n"
        )
        print(table(run), "\n", flush=True)


if __name__ == "__main__":
    main()
