"""Is CPU-scale ImageNav learnable by this agent from a few thousand frames when the actions are given?

A diagnostic for the RL runs of docs/RESULTS.md, not a method of the paper: behaviour cloning of the oracle
(geodesic follower) with the exact agent, encoder, augmentation and setting of ``configs/train/cpu_row5_episodic.yaml``.
The oracle plays ``--episodes`` training episodes into a temporary MCAP dataset; the agent is trained with
cross-entropy on the oracle's actions over whole episodes (GRU state from episode start, episodic weak
augmentation replayed from the stored seeds, Adam), then plays ``--eval-episodes`` held-out test episodes with
sampled actions, as ``navpipe eval`` does. If the cloned agent navigates, the CNN + GRU can see and use what
the task needs at 64 px, and what the PPO runs lack is the exploration that would find those actions.

    MUJOCO_GL=egl OMP_WAIT_POLICY=PASSIVE .venv/bin/python experiments/imitation_check.py [--episodes 400 --epochs 6]
"""

from __future__ import annotations

import argparse
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
import yaml
from tqdm import tqdm

import pipeline  # noqa: F401
from pipeline.actors.collect import CollectConfig, collect
from pipeline.algos.tasks import ImageNavTask
from pipeline.algos.trainer import to_rollouts
from pipeline.checkpoints.files import save_checkpoint
from pipeline.models import ImageNavAgent
from pipeline.store import RolloutDataset
from pipeline.training.evaluate import evaluate_checkpoint

CONFIG = Path(__file__).resolve().parent.parent / "configs" / "train" / "cpu_row5_episodic.yaml"


def clone(agent, task, episodes, env_config, epochs: int, batch: int, lr: float, seed: int) -> list[float]:
    """Cross-entropy on the oracle's actions; returns the training accuracy of each epoch."""
    optimizer = torch.optim.Adam(agent.parameters(), lr=lr, eps=1e-5)
    rng = np.random.default_rng(seed)
    accuracies = []
    for _ in tqdm(range(epochs), desc="clone", unit="epoch"):
        correct = total = 0
        order = rng.permutation(len(episodes))
        for start in range(0, len(order), batch):
            chunk = [episodes[i] for i in order[start : start + batch]]
            r = to_rollouts(task, chunk, "sparse", env_config)
            prepared = task.prepare(r.inputs, r.mask, r.aug_seeds)
            out = task.forward(agent, prepared, r.actions, r.mask, torch.arange(len(chunk)))
            logits, target = out.logits[r.mask], r.actions[r.mask]
            loss = torch.nn.functional.cross_entropy(logits, target)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(agent.parameters(), 0.5)
            optimizer.step()
            correct += int((logits.argmax(-1) == target).sum())
            total += int(target.numel())
        accuracies.append(correct / total)
    return accuracies


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=400, help="oracle training episodes")
    parser.add_argument("--epochs", type=int, default=6)
    parser.add_argument("--batch", type=int, default=16, help="episodes per gradient step")
    parser.add_argument("--lr", type=float, default=3e-4)
    parser.add_argument("--eval-episodes", type=int, default=100)
    parser.add_argument("--out", help="keep the datasets and checkpoint here (default: a temporary folder)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    cfg = yaml.safe_load(CONFIG.read_text())
    env_config, model = cfg["env_config"], cfg["model"]
    root = Path(args.out or tempfile.mkdtemp(prefix="imitation-check-"))

    t0 = time.perf_counter()
    collect(
        CollectConfig(
            env="imagenav",
            policy="oracle",
            episodes=args.episodes,
            actors=1,
            in_process=True,
            formats=("mcap",),
            out=str(root / "oracle"),
            split="train",
            seed=0,
            env_config=env_config,
        ),
        show_progress=True,
    )
    episodes = list(RolloutDataset.open(root / "oracle").episodes())
    frames = sum(len(ep) for ep in episodes)
    t1 = time.perf_counter()

    torch.manual_seed(0)
    size = int(env_config["resolution"])
    agent = ImageNavAgent(encoder=model["encoder"], image_size=size, hidden_size=model["hidden_size"])
    task = ImageNavTask({"mode": "episodic"}, size)
    accuracies = clone(agent, task, episodes, env_config, args.epochs, args.batch, args.lr, seed=0)
    agent.eval()
    t2 = time.perf_counter()

    ckpt = save_checkpoint(root / "run", 1, agent, config={"augment": {"mode": "episodic"}}, frames=frames)
    result = evaluate_checkpoint(
        ckpt, root / "eval", episodes=args.eval_episodes, actors=1, env_config=env_config, split="test", seed=0
    )
    t3 = time.perf_counter()
    s = result["summary"]
    print(f"\n{platform.node()}, {time.strftime('%Y-%m-%d')}: {CONFIG.name} setting, data and checkpoint in {root}\n")
    print("| oracle episodes | frames | epochs | train accuracy (last epoch) | held-out episodes | SR | SPL |")
    print("|---:|---:|---:|---:|---:|---:|---:|")
    print(
        f"| {len(episodes)} | {frames} | {args.epochs} | {accuracies[-1]:.3f} | {result['episodes']} | "
        f"{s['sr/overall']:.3f} | {s['spl/overall']:.3f} |"
    )
    print(f"\naccuracy by epoch: {', '.join(f'{a:.3f}' for a in accuracies)}")
    print(f"minutes: collect {(t1 - t0) / 60:.1f}, clone {(t2 - t1) / 60:.1f}, evaluate {(t3 - t2) / 60:.1f}")


if __name__ == "__main__":
    main()
